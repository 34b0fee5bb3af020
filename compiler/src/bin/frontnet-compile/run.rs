//! `run`: one frame on the golden interpreter, or on the plan executor.

use std::path::PathBuf;

use clap::Args;
use frontnet_compiler::front::{Loaded, load_model_or_plan};
use frontnet_compiler::{CompileError, run};

use crate::common::{DeployArgs, Format, ImportArgs, planned, to_json};

#[derive(Args)]
pub struct Run {
    /// .onnx, model.json or DORY bundle manifest.json
    model: PathBuf,
    /// Input: .pgm (P5), DORY input.txt, raw .bin (uint8, HWC) or .npy.
    #[arg(long)]
    input: PathBuf,
    /// Write every layer's activation here in DORY's golden format (out_layerN.txt).
    #[arg(long, value_name = "DIR")]
    dump_dir: Option<PathBuf>,
    #[arg(long, value_enum, default_value_t = Format::Text)]
    format: Format,
    /// Run the DeployPlan on the plan executor (simulated L1/L2/L3 and DMA, hazard checks)
    /// instead of the golden interpreter; the results must be the same bit for bit.
    #[arg(long)]
    plan: bool,
    #[command(flatten)]
    import: ImportArgs,
    #[command(flatten)]
    deploy: DeployArgs,
}

impl Run {
    /// Runs one frame and prints the result.
    pub fn run(self) -> Result<(), CompileError> {
        let Self { model, input, dump_dir, format, plan: on_plan, import, deploy } = self;
        let loaded = load_model_or_plan(&model, &import.options())?;
        if let (false, Loaded::Model(graph)) = (on_plan, &loaded) {
            return run_golden(graph, &model, &input, dump_dir.as_deref(), format);
        }
        let graph = match &loaded {
            Loaded::Model(g) => Some(g.clone()),
            Loaded::Plan(_) if dump_dir.is_some() => {
                return Err(CompileError::file(
                    model.display(),
                    "--dump-dir numbers layers as the golden interpreter does, which needs the model, not a plan file",
                ));
            }
            Loaded::Plan(_) => None,
        };
        let plan = planned(loaded, &deploy, "gap8")?;
        let planned = run::run_plan(plan, &input)?;
        let summary = run::summarize_planned(&planned);
        if let (Some(dir), Some(graph)) = (dump_dir, &graph) {
            let input_value = frontnet_runtime_host::input::load_input(&input, graph.tensor(&graph.inputs[0])?)?;
            let files = run::dump_planned(graph, &planned, &input_value, &dir, &[&model, &input])?;
            eprintln!("wrote {} files to {}", files.len(), dir.display());
        }
        eprintln!(
            "plan executor: {} layers, {} transfers, {} kernel calls, no hazard",
            planned.plan.layers.len(),
            planned.trace.transfers,
            planned.trace.kernel_calls
        );
        match format {
            Format::Json => println!("{}", to_json(&summary)?),
            Format::Text => print!("{}", run::render_text(&summary)),
        }
        Ok(())
    }
}

/// `run` on the golden interpreter.
fn run_golden(
    graph: &frontnet_ir::Graph,
    model: &std::path::Path,
    input: &std::path::Path,
    dump_dir: Option<&std::path::Path>,
    format: Format,
) -> Result<(), CompileError> {
    let trace = run::run_file(graph, input)?;
    for w in &trace.warnings {
        eprintln!("warning: {w}");
    }
    let summary = run::summarize(graph, &trace);
    if let Some(dir) = dump_dir {
        let input_value = frontnet_runtime_host::input::load_input(input, graph.tensor(&graph.inputs[0])?)?;
        let files = run::dump(graph, &trace, Some(&input_value), dir, &[model, input])?;
        eprintln!("wrote {} files to {}", files.len(), dir.display());
    }
    match format {
        Format::Json => println!("{}", to_json(&summary)?),
        Format::Text => print!("{}", run::render_text(&summary)),
    }
    Ok(())
}
