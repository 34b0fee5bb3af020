//! Errors of the compiler library. Each names the file, node or field at fault.

use thiserror::Error;

#[derive(Debug, Error)]
pub enum CompileError {
    #[error("{path}: {message}")]
    File { path: String, message: String },
    #[error("ONNX: {0}")]
    Onnx(String),
    #[error("ONNX node {node} ({op}): {message}")]
    OnnxNode { node: String, op: String, message: String },
    #[error("DORY bundle {path}: {message}")]
    Bundle { path: String, message: String },
    #[error("quantizer, layer '{layer}': {message}")]
    Quantize { layer: String, message: String },
    #[error("plan, layer '{layer}': {message}")]
    Plan { layer: String, message: String },
    /// A planning error of the whole model, not of one layer.
    #[error("plan of model '{model}': {message}")]
    PlanModel { model: String, message: String },
    /// A file that is not a plan file this build reads.
    #[error("{path}: {source}")]
    PlanFile {
        path: String,
        #[source]
        source: frontnet_ir::plan::PlanFileError,
    },
    /// A plan the validator refuses (`path`: the plan file, or "plan" for one made here).
    #[error("{path}: {source}")]
    InvalidPlan {
        path: String,
        #[source]
        source: frontnet_ir::plan_valid::InvalidPlan,
    },
    #[error(transparent)]
    Ir(#[from] frontnet_ir::IrError),
    #[error(transparent)]
    Runtime(#[from] frontnet_runtime_host::RuntimeError),
}

impl From<frontnet_ir::target::TargetError> for CompileError {
    fn from(e: frontnet_ir::target::TargetError) -> Self {
        CompileError::File { path: e.origin, message: e.message }
    }
}

impl CompileError {
    pub fn file(path: impl std::fmt::Display, message: impl Into<String>) -> Self {
        CompileError::File { path: path.to_string(), message: message.into() }
    }
}

pub type Result<T> = std::result::Result<T, CompileError>;
