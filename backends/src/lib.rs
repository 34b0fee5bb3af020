//! Code emitters of frontnet-compile.
//!
//! Each backend is a plain module that walks a [`DeployPlan`](frontnet_ir::plan::DeployPlan)
//! and writes sources; adding a backend never touches another. `c` emits C that runs the plan
//! (its transfers and kernel calls, in order) on the runtime-gap8 C kernels over PMSIS: with the
//! GAP SDK on the chip, and against its own PMSIS shim on the host and under QEMU.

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
