//! Target descriptions: memory sizes, DMA and compute parameters, each with a unit and a source,
//! read from a JSON data file (`targets/gap8.json` is built in; `--target-file` overrides it).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::error::{CompileError, Result};

/// The built-in GAP8 description.
pub const GAP8_JSON: &str = include_str!("../targets/gap8.json");

#[derive(Clone, Debug, Serialize, Deserialize)]
struct Parameter {
    value: f64,
    unit: String,
    source: String,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
struct TargetFile {
    name: String,
    #[serde(default)]
    description: String,
    parameters: BTreeMap<String, Parameter>,
}

/// A target: named parameters with units and sources.
#[derive(Clone, Debug)]
pub struct Target {
    pub name: String,
    pub description: String,
    params: BTreeMap<String, Parameter>,
}

impl Target {
    pub fn parse(text: &str, origin: &str) -> Result<Target> {
        let f: TargetFile =
            serde_json::from_str(text).map_err(|e| CompileError::file(origin, format!("invalid target file: {e}")))?;
        for (k, p) in &f.parameters {
            if !p.value.is_finite() || p.value < 0.0 {
                return Err(CompileError::file(
                    origin,
                    format!("parameter '{k}' = {} must be finite and non-negative", p.value),
                ));
            }
            if p.unit.is_empty() || p.source.is_empty() {
                return Err(CompileError::file(origin, format!("parameter '{k}' needs a unit and a source")));
            }
        }
        let t = Target { name: f.name, description: f.description, params: f.parameters };
        // The cycle model's terms are listed once, with the model (cost::KERNEL_TERMS).
        for key in REQUIRED.iter().chain(&crate::cost::KERNEL_TERMS) {
            t.get(key).map_err(|e| CompileError::file(origin, e.to_string()))?;
        }
        Ok(t)
    }

    /// The description as a target file's JSON (what `parse` reads back).
    pub fn to_json(&self) -> serde_json::Value {
        let f = TargetFile {
            name: self.name.clone(),
            description: self.description.clone(),
            parameters: self.params.clone(),
        };
        serde_json::to_value(f).unwrap_or(serde_json::Value::Null)
    }

    /// The built-in target of that name.
    pub fn builtin(name: &str) -> Result<Target> {
        match name {
            "gap8" => Target::parse(GAP8_JSON, "built-in gap8 target"),
            other => Err(CompileError::file(other, "unknown target (built in: gap8; or give --target-file)")),
        }
    }

    pub fn get(&self, key: &str) -> Result<f64> {
        self.params
            .get(key)
            .map(|p| p.value)
            .ok_or_else(|| CompileError::file(&self.name, format!("target lacks parameter '{key}'")))
    }

    /// A parameter that is a whole number of bytes, cycles or cores.
    pub fn int(&self, key: &str) -> Result<u32> {
        let v = self.get(key)?;
        if v.fract() != 0.0 || v > u32::MAX as f64 {
            return Err(CompileError::file(&self.name, format!("parameter '{key}' = {v} must be a whole number")));
        }
        Ok(v as u32)
    }

    /// The same target with some parameters' values replaced (units and sources kept); an unknown
    /// key is an error.
    pub fn with_values<'a>(&self, values: impl IntoIterator<Item = (&'a str, f64)>) -> Result<Target> {
        let mut t = self.clone();
        for (key, value) in values {
            let p = t
                .params
                .get_mut(key)
                .ok_or_else(|| CompileError::file(&self.name, format!("target lacks parameter '{key}'")))?;
            if !value.is_finite() || value < 0.0 {
                return Err(CompileError::file(
                    &self.name,
                    format!("parameter '{key}' = {value} must be finite and non-negative"),
                ));
            }
            p.value = value;
        }
        Ok(t)
    }

    /// `(value, unit, source)` of every parameter, for reports.
    pub fn describe(&self) -> impl Iterator<Item = (&str, f64, &str, &str)> {
        self.params.iter().map(|(k, p)| (k.as_str(), p.value, p.unit.as_str(), p.source.as_str()))
    }
}

/// Parameters the tiler and the cost estimate read.
const REQUIRED: [&str; 26] = [
    "l1_base_bytes",
    "master_stack_bytes",
    "slave_stack_bytes",
    "dory_master_stack_bytes",
    "dory_slave_stack_bytes",
    "l2_bytes",
    "l2_boot_rom_bytes",
    "code_reserve_bytes",
    "app_runtime_bytes",
    "dory_l2_base_bytes",
    "dory_code_reserve_bytes",
    "l3_bytes",
    "cores",
    "cluster_dma_bytes_per_cycle",
    "cluster_dma_fixed_cycles",
    "cluster_dma_cycles_per_run",
    "udma_bytes_per_fc_cycle",
    "udma_setup_fc_cycles",
    "fc_mhz",
    "cluster_mhz",
    "clock_min_mhz",
    "requant_window_max_taps",
    "cluster_dma_start_sw_cycles",
    "cluster_dma_wait_sw_cycles",
    "frame_cycles",
    "frame_cycles_per_io_byte",
];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtin_gap8_parses_with_units_and_sources() {
        let t = Target::builtin("gap8").unwrap();
        assert_eq!(t.int("l2_bytes").unwrap(), 524_288);
        assert!(t.describe().all(|(_, _, unit, source)| !unit.is_empty() && !source.is_empty()));
        assert!(Target::builtin("gap9").is_err());
        assert!(Target::parse("{\"name\": \"x\", \"parameters\": {}}", "f").is_err());
    }
}
