//! `quantize`: a float model to the integer-deployable form.

use std::path::PathBuf;

use clap::{Args, ValueEnum};
use frontnet_compiler::CompileError;
use frontnet_compiler::front::{ImportOptions, load_model};

use crate::common::write_atomically;

#[derive(Clone, Copy, ValueEnum, PartialEq)]
enum CalibrationMethod {
    Max,
    Percentile,
}

#[derive(Args)]
#[command(group(clap::ArgGroup::new("source").required(true).args(["qat", "calibrate"])))]
pub struct Quantize {
    /// The float model: .onnx as PyTorch exports it, or a float model.json.
    model: PathBuf,
    /// QAT parameter file (PACT alphas, weight bits and ranges, NEMO's batch-norm integers).
    #[arg(long, value_name = "FILE")]
    qat: Option<PathBuf>,
    /// Calibrate activation ranges over the images in this folder (.pgm, .npy, .bin, .txt).
    #[arg(long, value_name = "DIR")]
    calibrate: Option<PathBuf>,
    /// Calibration statistic: the maximum, or a percentile (see --percentile).
    #[arg(long, value_enum, default_value_t = CalibrationMethod::Max)]
    method: CalibrationMethod,
    /// Percentile for --method percentile.
    #[arg(long, default_value_t = 99.99)]
    percentile: f64,
    /// Weight bits for calibration (QAT files give their own): 2..=8.
    #[arg(long, default_value_t = 7, value_parser = clap::value_parser!(u32).range(2..=8))]
    weight_bits: u32,
    /// Use the formula's batch-norm integers even when the QAT file carries NEMO's own
    /// (which differ by float32 rounding, at most ±1 in κ and ±2 in λ).
    #[arg(long)]
    formula_bn: bool,
    /// Images for the error table (default: the --calibrate folder).
    #[arg(long, value_name = "DIR")]
    eval: Option<PathBuf>,
    /// Where to write the integer model.json.
    #[arg(short, long)]
    output: PathBuf,
}

impl Quantize {
    /// Quantizes and writes the integer model.json, with its error table.
    pub fn run(self) -> Result<(), CompileError> {
        let Self { model, qat, calibrate, method, percentile, weight_bits, formula_bn, eval, output } = self;
        use frontnet_compiler::quantize::{self, calibrate as cal, error_table};
        let inputs: Vec<&std::path::Path> =
            [Some(&model), qat.as_ref()].into_iter().flatten().map(|p| p.as_path()).collect();
        frontnet_compiler::output::check_file_output(&output, &inputs)?;
        let float = load_model(&model, &ImportOptions::default())?;
        let params = match (&qat, &calibrate) {
            (Some(file), _) => quantize::params::from_qat_file(file)?,
            (None, Some(dir)) => {
                let m = match method {
                    CalibrationMethod::Max => cal::Method::Max,
                    CalibrationMethod::Percentile => cal::Method::Percentile(percentile),
                };
                cal::calibrate(&float, dir, m, weight_bits)?
            }
            (None, None) => unreachable!("clap requires --qat or --calibrate"),
        };
        let q = quantize::quantize(&float, &params, !formula_bn)?;
        for a in &q.bn_agreement {
            eprintln!(
                "{}: formula vs NEMO's stored integers: κ max |Δ| {} ({} values differ), λ max |Δ| {}{}",
                a.module,
                a.kappa_max_diff,
                a.kappa_mismatches,
                a.lambda_max_diff,
                if formula_bn { "" } else { " → using NEMO's" }
            );
        }
        if let Some(dir) = eval.as_ref().or(calibrate.as_ref()) {
            let images = cal::images_in(dir)?;
            let table = error_table::evaluate(&float, &q, &images)?;
            print!("{}", error_table::render_text(&table, &["x", "y", "z", "phi"]));
        } else {
            eprintln!("no --eval images: quantization error table skipped");
        }
        write_atomically(&output, &frontnet_ir::json::to_json(&q.graph)?, &inputs)?;
        eprintln!("wrote {} ({} nodes)", output.display(), q.graph.nodes.len());
        Ok(())
    }
}
