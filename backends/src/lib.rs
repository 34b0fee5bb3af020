//! Code emitters of frontnet-compile.
//!
//! A backend turns a [`DeployPlan`] into the files of a deployment and knows how its own code
//! is measured; every lowering decision is already in the plan, so a backend writes syntax
//! only, and adding one never touches another. `c` emits C that runs the plan (its transfers
//! and kernel calls, in order) on the runtime-gap8 C kernels over PMSIS: with the GAP SDK on
//! the chip, and against its own PMSIS shim on the host and under QEMU.

pub mod c;
pub mod lower;
pub mod rust;

use frontnet_ir::plan::{CodeBytes, CodeEstimate, DeployPlan};
use frontnet_ir::plan_valid::Valid;
use thiserror::Error;

#[derive(Debug, Error)]
pub enum BackendError {
    /// Both backends raise these; the caller names the backend and the folder.
    #[error("layer '{layer}': {message}")]
    Layer { layer: String, message: String },
    #[error("{0}")]
    Plan(String),
    /// The caller says it was the code-size measurement.
    #[error("{0}")]
    CodeSize(String),
}

pub type Result<T> = std::result::Result<T, BackendError>;

/// What the compile driver needs of a backend.
pub trait Backend {
    /// The name `--backend` takes.
    fn name(&self) -> &'static str;
    /// The deployment's files: (path relative to the output folder, contents), in a fixed order.
    fn emit(&self, plan: Valid<'_>) -> Result<Vec<(String, Vec<u8>)>>;
    /// The emitted code's sections as the chip's toolchain builds them; `Ok(None)` when that
    /// toolchain is not installed (or half installed: `missing_toolchain` says what is missing).
    fn measure_code(&self, plan: Valid<'_>) -> Result<Option<CodeBytes>>;
    /// What the measurement needs that is not installed, as the package to install (None: all
    /// there, or the backend measures nothing).
    fn missing_toolchain(&self) -> Option<String>;
    /// The emitted code's bytes besides the plan's arrays, estimated from the plan without a
    /// compiler (None: the backend has no model, and the target's figure stands).
    fn estimate_code(&self, plan: &DeployPlan) -> Option<CodeEstimate>;
    /// The bytes of measured sections besides the plan's arrays (the network objects hold the
    /// L2 array, whose size is the plan's own).
    fn code_besides_arrays(&self, code: &CodeBytes, plan: &DeployPlan) -> u64 {
        (code.text + code.data + code.bss).saturating_sub(u64::from(c::array_bytes(plan)[1]))
    }
    /// L2 bytes the application takes besides the plan's arrays, given its code's
    /// (`code_bytes`, measured or estimated) and the target's figure for the rest of a
    /// firmware (`app_runtime_bytes`).
    fn code_reserve(&self, code_bytes: u64, plan: &DeployPlan, app_runtime_bytes: u64) -> u64;
    /// Files an earlier emission into the same folder may hold that a plan may not write
    /// (removed when this one does not).
    fn optional_files(&self) -> &'static [&'static str];
}

/// A name (of the model, a layer, an output: data from the user's file) as it may stand inside
/// a comment of the generated C, Rust, make or Markdown: printable ASCII only, any other
/// character (a newline above all) as `?`, and no `*/` or `/*`, so that it can never end the
/// comment and become code, nor open one inside it (a warning, an error under -Werror).
pub(crate) fn comment_text(name: &str) -> String {
    let printable: String = name.chars().map(|c| if c.is_ascii_graphic() || c == ' ' { c } else { '?' }).collect();
    printable.replace("*/", "* /").replace("/*", "/ *")
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_name_in_a_comment_cannot_end_it() {
        assert_eq!(super::comment_text("layer1.conv1"), "layer1.conv1");
        assert_eq!(super::comment_text("a */ b\nc\r\td /* e"), "a * / b?c??d / * e");
        assert_eq!(super::comment_text("**/*/"), "** / * /");
        assert_eq!(super::comment_text("é"), "?");
    }
}
