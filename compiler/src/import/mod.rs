//! Importers: one module per input format, all producing an `ir::Graph`.

pub mod dequant;
pub mod dory_bundle;
pub mod onnx;
