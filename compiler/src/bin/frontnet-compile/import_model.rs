//! `import`: any model to model.json.

use std::path::PathBuf;

use clap::Args;
use frontnet_compiler::CompileError;
use frontnet_compiler::front::load_model;

use crate::common::{ImportArgs, write_atomically};

#[derive(Args)]
pub struct Import {
    /// .onnx (float, NEMO integer or QDQ), model.json or DORY bundle manifest.json
    input: PathBuf,
    /// Where to write model.json.
    #[arg(short, long)]
    output: PathBuf,
    /// QDQ models: the frame (any `run` input) on which each quantized tensor of the integer
    /// lowering is compared with the model as onnxruntime executes it. Default: a fixed
    /// pseudo-random frame.
    #[arg(long)]
    compare_input: Option<PathBuf>,
    #[command(flatten)]
    import: ImportArgs,
}

impl Import {
    /// Writes the model.json (after comparing a QDQ lowering with onnxruntime).
    pub fn run(self) -> Result<(), CompileError> {
        let Self { input, output, compare_input, import } = self;
        frontnet_compiler::output::check_file_output(&output, &[&input])?;
        let graph = load_model(&input, &import.options())?;
        if let Some(reference) = frontnet_compiler::front::load_qdq_reference(&input)? {
            use frontnet_compiler::front::qdq_compare;
            let (frame, what) = match &compare_input {
                Some(f) => (
                    frontnet_runtime_host::input::load_input(f, graph.tensor(&graph.inputs[0])?)?,
                    f.display().to_string(),
                ),
                None => (qdq_compare::default_frame(&graph)?, "a fixed pseudo-random frame".to_string()),
            };
            let differences = qdq_compare::compare(&graph, &reference, &frame)?;
            eprint!("{}", qdq_compare::render(&differences, &what));
        } else if compare_input.is_some() {
            return Err(CompileError::file(input.display(), "--compare-input is for QDQ models only"));
        }
        write_atomically(&output, &frontnet_ir::json::to_json(&graph)?, &[&input])?;
        eprintln!("wrote {} ({} nodes, {} tensors)", output.display(), graph.nodes.len(), graph.tensors.len());
        Ok(())
    }
}
