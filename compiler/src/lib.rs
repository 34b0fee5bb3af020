//! frontnet-compile: importers, passes, the quantizer and reports over the frontnet IR.

pub mod error;
pub mod import;
pub mod load;
pub mod passes;
pub mod quantize;
pub mod report;
pub mod run;

pub use error::{CompileError, Result};
