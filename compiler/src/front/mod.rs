//! The front end: loading a model from any supported file — model.json, ONNX (float, NEMO
//! integer or QDQ), a DORY weight bundle manifest — or a plan file; one module per input format, each
//! producing an `ir::Graph`.

pub mod dequant;
pub mod dory_bundle;
pub mod onnx;
pub mod qdq_compare;

use std::path::Path;

use frontnet_ir::Graph;

use crate::error::{CompileError, Result};
use dequant::parse_output_dequant;
use dory_bundle::import_dory_bundle;
use onnx::{OnnxOptions, import_onnx};

/// Import settings that the CLI exposes as flags.
#[derive(Clone, Debug, Default)]
pub struct ImportOptions {
    /// QExport `output_dequant.txt` giving the output's scale and offset.
    pub dequant_file: Option<std::path::PathBuf>,
    /// NEMO's intent for the final Gemm bias (see `OnnxOptions::drop_final_gemm_bias`).
    pub nemo_fc_bias: bool,
}

fn read(path: &Path) -> Result<Vec<u8>> {
    use frontnet_runtime_host::files::{MODEL_FILE_LIMIT, read_regular};
    read_regular(path, MODEL_FILE_LIMIT).map_err(|e| CompileError::file(path.display(), e))
}

/// The model's name: the file name without its extensions.
pub fn model_name(path: &Path) -> String {
    let file = path.file_name().and_then(|f| f.to_str()).unwrap_or("model");
    let stem = file.split('.').next().unwrap_or(file);
    if stem == "model" || stem == "manifest" {
        // examples/frontnet-160x32/model.json → frontnet-160x32
        if let Some(dir) = path.parent().and_then(|p| p.file_name()).and_then(|f| f.to_str()) {
            return dir.to_string();
        }
    }
    stem.to_string()
}

pub fn load_model(path: &Path, opts: &ImportOptions) -> Result<Graph> {
    let bytes = read(path)?;
    let name = model_name(path);
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
    match ext.as_str() {
        "onnx" => {
            let dequant = match &opts.dequant_file {
                Some(f) => {
                    let text = String::from_utf8_lossy(&read(f)?).into_owned();
                    Some(parse_output_dequant(&text, &f.display().to_string())?)
                }
                None => None,
            };
            if opts.nemo_fc_bias && dequant.is_none() {
                return Err(CompileError::file(
                    path.display(),
                    "--nemo-fc-bias needs --dequant FILE (the float bias lives there)",
                ));
            }
            let onnx_opts = OnnxOptions { dequant, drop_final_gemm_bias: opts.nemo_fc_bias };
            let mut g = import_onnx(&bytes, &name, &onnx_opts)
                .map_err(|e| CompileError::file(path.display(), e.to_string()))?;
            crate::passes::run(&mut g, crate::passes::AFTER_IMPORT)
                .map_err(|e| CompileError::file(path.display(), e.to_string()))?;
            Ok(g)
        }
        "json" => {
            // A model.json or bundle carries its own dequantization: the ONNX-only options would be
            // silently ignored.
            if opts.dequant_file.is_some() || opts.nemo_fc_bias {
                return Err(CompileError::file(
                    path.display(),
                    "--dequant and --nemo-fc-bias apply to NEMO ONNX imports; a model.json or DORY bundle carries its own dequantization",
                ));
            }
            let text = String::from_utf8(bytes).map_err(|_| CompileError::file(path.display(), "is not UTF-8 text"))?;
            if frontnet_ir::json::looks_like_model_json(&text) {
                return frontnet_ir::json::from_json(&text)
                    .map_err(|e| CompileError::file(path.display(), e.to_string()));
            }
            if text.contains("\"layers\"") && text.contains("\"layouts\"") {
                return import_dory_bundle(path, &text, name);
            }
            if frontnet_ir::plan::is_plan_json(&text) {
                return Err(CompileError::file(
                    path.display(),
                    "is a plan file (plan.json): this command takes a model (.onnx, model.json or a DORY manifest)",
                ));
            }
            Err(CompileError::file(
                path.display(),
                format!(
                    "is neither a model.json (no \"format\": \"{}\") nor a DORY bundle manifest",
                    frontnet_ir::json::FORMAT_ID
                ),
            ))
        }
        _ => Err(CompileError::file(
            path.display(),
            match ext.as_str() {
                "" => "has no extension: expected .onnx, model.json or a DORY manifest.json".to_string(),
                _ => format!("unknown model format '.{ext}': expected .onnx, model.json or a DORY manifest.json"),
            },
        )),
    }
}

/// A file a command after the tiler takes: a model, or a plan file made by `frontnet-compile plan`.
pub enum Loaded {
    Model(Graph),
    Plan(Box<frontnet_ir::plan::DeployPlan>),
}

/// Reads a model or a plan file; a plan file is validated before it is returned.
pub fn load_model_or_plan(path: &Path, opts: &ImportOptions) -> Result<Loaded> {
    let is_json = path.extension().and_then(|e| e.to_str()).is_some_and(|e| e.eq_ignore_ascii_case("json"));
    if is_json {
        let bytes = read(path)?;
        if let Ok(text) = std::str::from_utf8(&bytes)
            && frontnet_ir::plan::is_plan_json(text)
        {
            if opts.dequant_file.is_some() || opts.nemo_fc_bias {
                return Err(CompileError::file(
                    path.display(),
                    "--dequant and --nemo-fc-bias apply to NEMO ONNX imports, not to a plan file",
                ));
            }
            let plan = frontnet_ir::plan::from_plan_json(text)
                .map_err(|source| CompileError::PlanFile { path: path.display().to_string(), source })?;
            frontnet_ir::plan_valid::validate(&plan)
                .map_err(|source| CompileError::InvalidPlan { path: path.display().to_string(), source })?;
            return Ok(Loaded::Plan(Box::new(plan)));
        }
    }
    load_model(path, opts).map(Loaded::Model)
}

/// A QDQ `.onnx`'s reference graph (the model as onnxruntime executes it), or None for any
/// other model file.
pub fn load_qdq_reference(path: &Path) -> Result<Option<Graph>> {
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
    if ext != "onnx" {
        return Ok(None);
    }
    onnx::import_qdq_reference(&read(path)?, &model_name(path))
        .map_err(|e| CompileError::file(path.display(), e.to_string()))
}
