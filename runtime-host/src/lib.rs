//! Host runtime: the golden interpreter and the file formats around it.
//!
//! The golden interpreter runs an IR graph straight, one node after another, with the plainest
//! loops that express each op's semantics (NEMO/DORY integer semantics for integer graphs).
//! It ignores any deployment plan on purpose: it is the oracle plans are checked against.

pub mod activation;
pub mod dump;
pub mod error;
pub mod executor;
mod gemm;
pub mod golden;
pub mod input;
mod kernels_common;
mod kernels_float;
pub use kernels_float::round_half_even;
pub mod fast;
pub mod files;
mod kernels_int;

pub use activation::{Activation, Values};
pub use error::RuntimeError;
pub use golden::{LayerResult, RunOptions, Trace, run, run_with};
pub use kernels_common::FloatKernels;
