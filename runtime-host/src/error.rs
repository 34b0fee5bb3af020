use thiserror::Error;

#[derive(Debug, Error)]
pub enum RuntimeError {
    #[error("input '{path}': {message}")]
    Input { path: String, message: String },
    #[error("node '{node}': {message}")]
    Node { node: String, message: String },
    /// A plan the validator refuses (the runtimes take only valid plans).
    #[error("node 'plan': {0}")]
    InvalidPlan(#[from] frontnet_ir::plan_valid::InvalidPlan),
    #[error(transparent)]
    Ir(#[from] frontnet_ir::IrError),
}

impl RuntimeError {
    pub fn node(node: impl Into<String>, message: impl Into<String>) -> Self {
        RuntimeError::Node { node: node.into(), message: message.into() }
    }
    pub fn input(path: impl Into<String>, message: impl Into<String>) -> Self {
        RuntimeError::Input { path: path.into(), message: message.into() }
    }
}

pub type Result<T> = std::result::Result<T, RuntimeError>;
