//! `plan`: the plan file.

use std::path::PathBuf;

use clap::Args;
use frontnet_compiler::CompileError;
use frontnet_compiler::front::load_model_or_plan;

use crate::common::{DeployArgs, ImportArgs, planned, warn_reserve, write_atomically};

#[derive(Args)]
pub struct Plan {
    /// .onnx (NEMO integer), model.json or DORY bundle manifest.json
    model: PathBuf,
    /// Where to write plan.json.
    #[arg(short, long)]
    output: PathBuf,
    #[command(flatten)]
    import: ImportArgs,
    #[command(flatten)]
    deploy: DeployArgs,
}

impl Plan {
    /// Writes the plan file.
    pub fn run(self) -> Result<(), CompileError> {
        let Self { model, output, import, deploy } = self;
        frontnet_compiler::output::check_file_output(&output, &[&model])?;
        let loaded = load_model_or_plan(&model, &import.options())?;
        let plan = planned(loaded, &deploy, "gap8")?;
        warn_reserve(&plan);
        write_atomically(&output, &frontnet_ir::plan::to_plan_json(&plan), &[&model])?;
        eprintln!("wrote {} ({} layers, policy {})", output.display(), plan.layers.len(), plan.policy.name());
        Ok(())
    }
}
