//! frontnet-compile, laid out by pipeline stage: the front end (importers and loading), passes,
//! the quantizer, the tiler, the compile driver, cost (cycles, energy, estimate, fits, sweep),
//! the report, the backends' folder writer and `run`; `main.rs` is the command line.

pub mod compile;
pub mod cost;
pub mod emit;
pub mod error;
pub mod front;
pub mod output;
pub mod passes;
pub mod plot;
pub mod quantize;
pub mod replay;
pub mod report;
pub mod run;
pub mod sha256;
pub mod target;
pub mod tiler;
pub mod uart;

pub use error::{CompileError, Result};
