//! `sweep`: frame rate, power and energy over the operating points.

use std::path::PathBuf;

use clap::Args;
use frontnet_compiler::CompileError;
use frontnet_compiler::front::load_model_or_plan;

use crate::common::{DeployArgs, ImportArgs, TableFormat, planned, to_json};

#[derive(Args)]
pub struct Sweep {
    /// An integer model (model.json, NEMO ONNX or a DORY bundle).
    model: PathBuf,
    /// Text, JSON, or CSV (one row per operating point).
    #[arg(long, value_enum, default_value_t = TableFormat::Text)]
    format: TableFormat,
    /// Clock step, MHz.
    #[arg(long, default_value_t = 25.0)]
    step: f64,
    /// Write energy.svg (energy per frame over the FC × cluster clocks, the best point
    /// marked) and throughput.svg (frames/s against power, lines of equal energy per frame)
    /// into this folder.
    #[arg(long, value_name = "DIR")]
    plot: Option<PathBuf>,
    #[command(flatten)]
    import: ImportArgs,
    #[command(flatten)]
    deploy: DeployArgs,
}

impl Sweep {
    /// Prints (and plots) the operating points.
    pub fn run(self) -> Result<(), CompileError> {
        let Self { model, format, step, plot, import, deploy } = self;
        if !(step > 0.0 && step.is_finite()) {
            return Err(CompileError::file("--step", format!("{step} must be a positive number of MHz")));
        }
        let loaded = load_model_or_plan(&model, &import.options())?;
        let plan = planned(loaded, &deploy, "gap8")?;
        let s = frontnet_compiler::cost::sweep::sweep(&plan, step)?;
        if let Some(dir) = &plot {
            let files = frontnet_compiler::plot::operating_points(&s, &plan.model, dir)?;
            eprintln!("wrote {} figures to {}", files.len(), dir.display());
        }
        match format {
            TableFormat::Json => println!("{}", to_json(&s)?),
            TableFormat::Csv => print!("{}", frontnet_compiler::report::csv::to_csv(&s.points)?),
            TableFormat::Text => print!("{}", frontnet_compiler::cost::sweep::render_text(&s, &plan.model)),
        }
        Ok(())
    }
}
