//! Code emitters of frontnet-compile.
//!
//! Each backend is a plain module that walks a [`DeployPlan`](frontnet_ir::plan::DeployPlan)
//! and writes sources; adding a backend never touches another. `c` emits portable C that runs
//! the plan (its transfers and kernel calls, in order) on the runtime-gap8 C kernels; today it
//! builds and runs on the host, the GAP8 (PMSIS) platform layer comes next.

pub mod c;

use thiserror::Error;

#[derive(Debug, Error)]
pub enum BackendError {
    #[error("C backend, layer '{layer}': {message}")]
    Layer { layer: String, message: String },
    #[error("C backend: {0}")]
    Plan(String),
}

pub type Result<T> = std::result::Result<T, BackendError>;
