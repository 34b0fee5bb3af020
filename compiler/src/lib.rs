//! frontnet-compile: importers, passes, the quantizer and reports over the frontnet IR.

pub mod compile;
pub mod cost;
pub mod csv;
pub mod emit;
pub mod energy;
pub mod error;
pub mod estimate;
pub mod fit;
pub mod fit_cycles;
pub mod import;
pub mod load;
pub mod operating_point;
pub mod passes;
pub mod quantize;
pub mod report;
pub mod run;
pub mod sweep;
pub mod target;
pub mod tiler;

pub use error::{CompileError, Result};
