//! Target descriptions: memory sizes, DMA and compute parameters, each with a unit and a source,
//! read from a JSON data file (`targets/gap8.json` is built in; `--target-file` overrides it).
//! The type, its figures and their checks are `frontnet_ir::target`'s (a plan embeds the same
//! type); this module adds the built-in file.

pub use frontnet_ir::target::{FIGURES, Figures, Target, TargetError};

use crate::error::{CompileError, Result};

/// The built-in GAP8 description.
pub const GAP8_JSON: &str = include_str!("../targets/gap8.json");

/// The built-in target of that name.
pub fn builtin(name: &str) -> Result<Target> {
    match name {
        "gap8" => Ok(Target::parse(GAP8_JSON, "built-in gap8 target")?),
        other => Err(CompileError::file(other, "unknown target (built in: gap8; or give --target-file)")),
    }
}

/// The figure named `key` (a cycle-model term, a fitted figure); an unknown key is an error.
pub fn value(t: &Target, key: &str) -> Result<f64> {
    t.figures.value(key).ok_or_else(|| CompileError::file(&t.name, format!("target lacks parameter '{key}'")))
}

/// A target file's text.
pub fn parse(text: &str, origin: &str) -> Result<Target> {
    Ok(Target::parse(text, origin)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtin_gap8_parses_with_units_and_sources() {
        let t = builtin("gap8").unwrap();
        assert_eq!(t.figures.l2_bytes, 524_288);
        assert!(t.describe().all(|(_, _, unit, source)| !unit.is_empty() && !source.is_empty()));
        assert_eq!(t.describe().count(), FIGURES.len());
        assert!(builtin("gap9").is_err());
        assert!(parse("{\"name\": \"x\", \"parameters\": {}}", "f").is_err());
    }

    /// The cycle model reads its terms by key: each is a figure every target gives.
    #[test]
    fn every_cycle_model_term_is_a_figure() {
        let t = builtin("gap8").unwrap();
        for key in crate::cost::KERNEL_TERMS {
            assert!(t.figures.value(key).is_some(), "{key}");
        }
    }
}
