//! `fit-power` and `fit-cycles`: the target file's fitted coefficients.

use std::path::{Path, PathBuf};

use clap::Args;
use frontnet_compiler::CompileError;

use crate::common::{file_or, write_atomically};

/// The folder `probe` (a relative path) is found under: the current one, else the source tree
/// this binary was built from; neither holding it is an error naming the flag to pass.
fn project_folder(probe: &str, flag: &str) -> Result<PathBuf, CompileError> {
    let source_tree = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    [PathBuf::from("."), source_tree.clone()].into_iter().find(|d| d.join(probe).is_file()).ok_or_else(|| {
        CompileError::file(
            probe,
            format!("is neither under the current folder nor under {}: pass {flag}", source_tree.display()),
        )
    })
}

#[derive(Args)]
pub struct FitPower {
    /// Folder with the calibration models as <model>/model.json (default: ./examples, else the
    /// examples folder of the source tree this binary was built from).
    #[arg(long, value_name = "DIR")]
    examples: Option<PathBuf>,
    /// Calibration points (JSON; default: the built-in GAP8 points of docs/gap8.md).
    #[arg(long, value_name = "FILE")]
    calibration: Option<PathBuf>,
    /// Target description to start from (default: the built-in gap8).
    #[arg(long, value_name = "FILE")]
    target_file: Option<PathBuf>,
    /// Write the target file with the fitted coefficients here.
    #[arg(long, value_name = "FILE")]
    write: Option<PathBuf>,
}

impl FitPower {
    /// Refits the power model.
    pub fn run(self) -> Result<(), CompileError> {
        let Self { examples, calibration, target_file, write } = self;
        use frontnet_compiler::cost::fit;
        let examples = match examples {
            Some(dir) => dir,
            None => {
                project_folder("examples/frontnet-80x32/model.json", "--examples DIR (the project's examples folder)")?
                    .join("examples")
            }
        };
        let target_text = file_or(&target_file, frontnet_compiler::target::GAP8_JSON)?;
        let target = frontnet_compiler::target::parse(&target_text, "target")?;
        let cal = file_or(&calibration, fit::GAP8_CALIBRATION)?;
        let r = fit::fit_power(&target, &cal, &examples)?;
        println!("power model P = k*f*V^2 + L*V^gamma per domain, least squares on relative residuals:");
        println!("  FC      k = {:.6} mW/(MHz*V^2)   L = {:.4} mW at 1 V", r.fc_dynamic, r.fc_leakage);
        println!("  cluster k = {:.6} mW/(MHz*V^2)   L = {:.4} mW at 1 V", r.cl_dynamic, r.cl_leakage);
        println!("{:<70} {:>10} {:>10} {:>8}", "measurement", "measured", "model", "error");
        for x in r.power.iter().chain(&r.timing) {
            println!("{:<70} {:>10.3} {:>10.3} {:>7.1}%", x.what, x.measured, x.predicted, 100.0 * x.relative());
        }
        if let Some(out) = write {
            // The target file it read is the one it rewrites: that is the point.
            write_atomically(&out, &fit::with_coefficients(&target_text, &r)?, &[])?;
            eprintln!("wrote {}", out.display());
        }
        Ok(())
    }
}

#[derive(Args)]
pub struct FitCycles {
    /// Measured cycles (JSON; default: the built-in GVSoC measurements,
    /// compiler/targets/gap8-gvsoc-cycles.json).
    #[arg(long, value_name = "FILE")]
    measurements: Option<PathBuf>,
    /// Folder the runs' model paths are relative to (default: the current folder if they are
    /// there, else the source tree this binary was built from).
    #[arg(long, value_name = "DIR")]
    root: Option<PathBuf>,
    /// Target description to start from (default: the built-in gap8).
    #[arg(long, value_name = "FILE")]
    target_file: Option<PathBuf>,
    /// Write the target file with the fitted coefficients here.
    #[arg(long, value_name = "FILE")]
    write: Option<PathBuf>,
}

impl FitCycles {
    /// Refits the cycle model.
    pub fn run(self) -> Result<(), CompileError> {
        let Self { measurements, root, target_file, write } = self;
        use frontnet_compiler::cost::fit_cycles;
        let target_text = file_or(&target_file, frontnet_compiler::target::GAP8_JSON)?;
        let target = frontnet_compiler::target::parse(&target_text, "target")?;
        let text = file_or(&measurements, fit_cycles::GAP8_GVSOC_CYCLES)?;
        let root = match root {
            Some(dir) => dir,
            None => project_folder(
                fit_cycles::first_model(&text)?.as_str(),
                "--root DIR (the folder the measurements' model paths are relative to)",
            )?,
        };
        let r = fit_cycles::fit_cycles(&target, &text, &root)?;
        println!("cycle model, least squares on relative residuals (cluster cycles):");
        for (k, v) in &r.values {
            println!("  {k:<34} {v:>12.4}");
        }
        print!("{}", fit_cycles::render_residuals(&r.layers, &r.frames));
        if let Some(out) = write {
            write_atomically(&out, &fit_cycles::with_values(&target_text, &r)?, &[])?;
            eprintln!("wrote {}", out.display());
        }
        Ok(())
    }
}
