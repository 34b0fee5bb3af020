//! Errors of the IR: each names the node, tensor or field at fault and what was expected.

use thiserror::Error;

#[derive(Debug, Error)]
pub enum IrError {
    #[error("node '{node}': {message}")]
    Node { node: String, message: String },
    #[error("tensor '{tensor}': {message}")]
    Tensor { tensor: String, message: String },
    #[error("graph: {0}")]
    Graph(String),
    #[error("model.json: {0}")]
    Json(String),
}

impl IrError {
    pub fn node(node: impl Into<String>, message: impl Into<String>) -> Self {
        IrError::Node { node: node.into(), message: message.into() }
    }
    pub fn tensor(tensor: impl Into<String>, message: impl Into<String>) -> Self {
        IrError::Tensor { tensor: tensor.into(), message: message.into() }
    }
}

pub type Result<T> = std::result::Result<T, IrError>;
