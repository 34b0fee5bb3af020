//! The graph IR of frontnet-compile.
//!
//! One ONNX-like graph serves float networks (as PyTorch exports them) and integer-deployable
//! networks (as NEMO/DORY deploy them). Conventions, fixed for every importer and consumer:
//! - batch size 1, dropped from shapes;
//! - spatial activations are `[H, W, C]` (HWC, channel fastest), vectors are `[N]`;
//! - conv weights are `[Cout][Kh][Kw][Cin / group]`, linear weights `[Out][In]`, with `In`
//!   running over the HWC-flattened input;
//! - integer activations are carried as `i64` values whose range the dtype fixes.

pub mod counts;
pub mod dtype;
pub mod error;
pub mod graph;
pub mod json;
pub mod op;
pub mod plan;
pub mod plan_valid;
pub mod ranges;
pub mod shape;
pub mod target;
pub mod tensor;
pub mod validate;

pub use dtype::DType;
pub use error::IrError;
pub use graph::{Graph, Node};
pub use op::{ConvAttrs, Op, PoolAttrs, Requant};
pub use tensor::{Tensor, TensorData};
