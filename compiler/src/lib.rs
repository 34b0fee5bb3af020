//! frontnet-compile: importers, passes and reports over the frontnet IR.

pub mod error;
pub mod import;
pub mod passes;

pub use error::{CompileError, Result};
pub mod load;
pub mod report;
pub mod run;
