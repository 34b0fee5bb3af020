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
        let mut params = f.parameters;
        params.retain(|k, _| !RETIRED.contains(&k.as_str()));
        let known = |k: &str| FIGURES.iter().any(|(f, _)| *f == k) || crate::cost::KERNEL_TERMS.contains(&k);
        if let Some(k) = params.keys().find(|k| !known(k)) {
            return Err(CompileError::file(
                origin,
                format!("unknown parameter '{k}' (a typo? target::FIGURES and cost::KERNEL_TERMS list the known ones)"),
            ));
        }
        let required =
            FIGURES.iter().copied().chain(crate::cost::KERNEL_TERMS.iter().map(|&k| (k, "a cycle-model term")));
        for (key, what) in required {
            if !params.contains_key(key) {
                return Err(CompileError::file(origin, format!("target lacks parameter '{key}' ({what})")));
            }
        }
        Ok(Target { name: f.name, description: f.description, params })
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

/// Every figure a target file must give (besides the cycle model's terms, listed with the model
/// in `cost::KERNEL_TERMS`), with what it is. A file lacking one, or naming one not here, is
/// refused at parse, naming the key: a typo never falls back to a default.
pub const FIGURES: [(&str, &str); 46] = [
    ("l1_bytes", "the cluster's L1 (reported; budgets start from l1_base_bytes)"),
    ("l1_base_bytes", "the L1 the stacks are taken from"),
    ("master_stack_bytes", "the master core's stack"),
    ("slave_stack_bytes", "each worker core's stack"),
    ("dory_master_stack_bytes", "DORY's master stack (--policy dory)"),
    ("dory_slave_stack_bytes", "DORY's worker stacks (--policy dory)"),
    ("l2_bytes", "the SoC's L2"),
    ("l2_boot_rom_bytes", "the top of L2 the boot loader keeps while it copies the image"),
    ("code_reserve_bytes", "L2 kept for code when it is not measured"),
    ("app_runtime_bytes", "L2 a PMSIS application takes besides the network's objects"),
    ("app_example_main_bytes", "the example main's share of app_runtime_bytes (an application replaces it)"),
    ("dory_l2_base_bytes", "DORY's configured L2 (--policy dory)"),
    ("dory_code_reserve_bytes", "DORY's configured code reserve (--policy dory)"),
    ("l3_bytes", "the off-chip HyperRAM"),
    ("cores", "the cluster's cores"),
    ("cluster_dma_bytes_per_cycle", "the cluster DMA's bandwidth"),
    ("cluster_dma_fixed_cycles", "a cluster-DMA transfer's fixed latency"),
    ("cluster_dma_cycles_per_run", "a transfer's cost per contiguous run"),
    ("cluster_dma_max_command_bytes", "the most bytes one cluster-DMA command moves"),
    ("cluster_dma_start_sw_cycles", "core time to start a transfer"),
    ("cluster_dma_wait_sw_cycles", "core time to wait for one"),
    ("ram_max_command_bytes", "the most bytes one HyperRAM request moves"),
    ("udma_bytes_per_fc_cycle", "the HyperBus bandwidth"),
    ("udma_setup_fc_cycles", "a HyperRAM request's set-up"),
    ("fc_mhz", "the estimate's default FC clock"),
    ("cluster_mhz", "the estimate's default cluster clock"),
    ("clock_min_mhz", "the lowest clock the estimate takes"),
    ("fc_max_mhz_at_vdd_min", "the FC's top clock at the lowest supply"),
    ("fc_max_mhz_per_mv", "how the FC's top clock rises with the supply"),
    ("cl_max_mhz_at_vdd_min", "the cluster's top clock at the lowest supply"),
    ("cl_max_mhz_per_mv", "how the cluster's top clock rises with the supply"),
    ("vdd_min_mv", "the lowest supply"),
    ("vdd_max_mv", "the highest supply"),
    ("vdd_step_mv", "the supply's steps"),
    ("fc_dynamic_mw_per_mhz_v2", "the FC's dynamic power coefficient"),
    ("fc_leakage_mw_at_1v", "the FC's leakage at 1 V"),
    ("cl_dynamic_mw_per_mhz_v2", "the cluster's dynamic power coefficient"),
    ("cl_leakage_mw_at_1v", "the cluster's leakage at 1 V"),
    ("cl_idle_dynamic_fraction", "the cluster's dynamic power while its cores wait"),
    ("leakage_voltage_exponent", "how leakage scales with the supply"),
    ("frame_cycles", "a frame's cycles besides its layers"),
    ("frame_cycles_per_io_byte", "a frame's cycles per input and output byte"),
    ("requant_window_max_taps", "taps per output up to which a conv requantizes through windows"),
    ("aideck_camera_px", "the AI-deck camera's half-mode frame side"),
    ("aideck_field_origin_px", "where the application's field starts in that frame"),
    ("aideck_field_side_px", "the field's side"),
];

/// Keys earlier target files (and the plans embedding them) carry that are no longer target
/// figures: facts of the kernels, defined in runtime-gap8's `abi` module. Read and ignored.
const RETIRED: [&str; 4] =
    ["kernel_cout_block", "kernel_pixel_block", "im2col_bytes_per_core_per_tap", "requant_window_bytes_per_channel"];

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
        // A typo is refused by name, a missing figure says what it is, a retired one is ignored.
        let mut v: serde_json::Value = serde_json::from_str(GAP8_JSON).unwrap();
        let cores = v["parameters"]["cores"].clone();
        v["parameters"]["coers"] = cores.clone();
        let e = Target::parse(&v.to_string(), "f").unwrap_err().to_string();
        assert!(e.contains("unknown parameter 'coers'"), "{e}");
        v["parameters"].as_object_mut().unwrap().remove("coers");
        v["parameters"].as_object_mut().unwrap().remove("cores");
        let e = Target::parse(&v.to_string(), "f").unwrap_err().to_string();
        assert!(e.contains("lacks parameter 'cores' (the cluster's cores)"), "{e}");
        v["parameters"]["cores"] = cores.clone();
        v["parameters"]["kernel_cout_block"] = cores;
        assert!(Target::parse(&v.to_string(), "f").unwrap().describe().all(|(k, ..)| k != "kernel_cout_block"));
    }
}
