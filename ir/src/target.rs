//! A target description, typed: every figure a target file must give is a field of [`Figures`]
//! (whole numbers as `u32`, the rest `f64`), each with its unit and source kept for reports. A
//! plan embeds the target it was made for (`DeployPlan::target_file`) as this same type, read
//! back by the same checks, so the plan's readers take the target from the plan alone.
//!
//! The file (`compiler/targets/gap8.json` is the built-in one):
//! `{"name": …, "description": …, "parameters": {key: {"value", "unit", "source"}}}`.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

/// A target file that does not describe a target: where it came from, and what is wrong.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{origin}: {message}")]
pub struct TargetError {
    pub origin: String,
    pub message: String,
}

/// One figure as the file writes it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Parameter {
    pub value: f64,
    pub unit: String,
    pub source: String,
}

/// The file's layout.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TargetFile {
    pub name: String,
    #[serde(default)]
    pub description: String,
    pub parameters: BTreeMap<String, Parameter>,
}

/// A figure's Rust type: how a file's number becomes it and back.
trait FigureValue: Copy {
    fn from_value(key: &str, v: f64) -> Result<Self, String>;
    fn to_value(self) -> f64;
}

impl FigureValue for f64 {
    fn from_value(key: &str, v: f64) -> Result<f64, String> {
        if !v.is_finite() || v < 0.0 {
            return Err(format!("parameter '{key}' = {v} must be finite and non-negative"));
        }
        Ok(v)
    }

    fn to_value(self) -> f64 {
        self
    }
}

impl FigureValue for u32 {
    fn from_value(key: &str, v: f64) -> Result<u32, String> {
        let v = f64::from_value(key, v)?;
        if v.fract() != 0.0 || v > f64::from(u32::MAX) {
            return Err(format!("parameter '{key}' = {v} must be a whole number (bytes, cycles, cores, mV or pixels)"));
        }
        Ok(v as u32)
    }

    fn to_value(self) -> f64 {
        f64::from(self)
    }
}

/// Declares `Figures` (one typed field per figure), `FIGURES` (every key with what it is) and
/// the by-key reads and writes, from one list.
macro_rules! figures {
    ($($key:ident: $ty:ty, $what:literal;)*) => {
        /// Every figure of a target, typed.
        #[derive(Clone, Debug, PartialEq)]
        pub struct Figures {
            $(#[doc = $what] pub $key: $ty,)*
        }

        /// Every figure a target file must give, with what it is. A file lacking one, or naming
        /// one not here, is refused at parse, naming the key: a typo never falls back to a default.
        pub const FIGURES: &[(&str, &str)] = &[$((stringify!($key), $what),)*];

        impl Figures {
            fn read(values: &BTreeMap<String, f64>) -> Result<Figures, String> {
                let get = |key: &str, what: &str| {
                    values.get(key).copied().ok_or_else(|| format!("target lacks parameter '{key}' ({what})"))
                };
                Ok(Figures { $($key: FigureValue::from_value(stringify!($key), get(stringify!($key), $what)?)?,)* })
            }

            /// The figure named `key` as the file writes it; None for a key not in [`FIGURES`].
            pub fn value(&self, key: &str) -> Option<f64> {
                match key {
                    $(stringify!($key) => Some(FigureValue::to_value(self.$key)),)*
                    _ => None,
                }
            }

            fn set(&mut self, key: &str, v: f64) -> Result<(), String> {
                match key {
                    $(stringify!($key) => self.$key = FigureValue::from_value(key, v)?,)*
                    _ => return Err(format!("target lacks parameter '{key}'")),
                }
                Ok(())
            }
        }
    };
}

figures! {
    l1_bytes: u32, "the cluster's L1 (reported; budgets start from l1_base_bytes)";
    l1_base_bytes: u32, "the L1 the stacks are taken from";
    master_stack_bytes: u32, "the master core's stack";
    slave_stack_bytes: u32, "each worker core's stack";
    dory_master_stack_bytes: u32, "DORY's master stack (--policy dory)";
    dory_slave_stack_bytes: u32, "DORY's worker stacks (--policy dory)";
    l2_bytes: u32, "the SoC's L2";
    l2_boot_rom_bytes: u32, "the top of L2 the boot loader keeps while it copies the image";
    code_reserve_bytes: u32, "L2 kept for code when it is not measured";
    app_runtime_bytes: u32, "L2 a PMSIS application takes besides the network's objects";
    app_example_main_bytes: u32, "the example main's share of app_runtime_bytes (an application replaces it)";
    dory_l2_base_bytes: u32, "DORY's configured L2 (--policy dory)";
    dory_code_reserve_bytes: u32, "DORY's configured code reserve (--policy dory)";
    l3_bytes: u32, "the off-chip HyperRAM";
    cores: u32, "the cluster's cores";
    cluster_dma_bytes_per_cycle: f64, "the cluster DMA's bandwidth";
    cluster_dma_fixed_cycles: f64, "a cluster-DMA transfer's fixed latency";
    cluster_dma_cycles_per_run: f64, "a transfer's cost per contiguous run";
    cluster_dma_max_command_bytes: u32, "the most bytes one cluster-DMA command moves";
    cluster_dma_start_sw_cycles: f64, "core time to start a transfer";
    cluster_dma_wait_sw_cycles: f64, "core time to wait for one";
    ram_max_command_bytes: u32, "the most bytes one HyperRAM request moves";
    udma_bytes_per_fc_cycle: f64, "the HyperBus bandwidth";
    udma_setup_fc_cycles: f64, "a HyperRAM request's set-up";
    fc_mhz: f64, "the estimate's default FC clock";
    cluster_mhz: f64, "the estimate's default cluster clock";
    clock_min_mhz: f64, "the lowest clock the estimate takes";
    fc_max_mhz_at_vdd_min: f64, "the FC's top clock at the lowest supply";
    fc_max_mhz_per_mv: f64, "how the FC's top clock rises with the supply";
    cl_max_mhz_at_vdd_min: f64, "the cluster's top clock at the lowest supply";
    cl_max_mhz_per_mv: f64, "how the cluster's top clock rises with the supply";
    vdd_min_mv: u32, "the lowest supply";
    vdd_max_mv: u32, "the highest supply";
    vdd_step_mv: u32, "the supply's steps";
    fc_dynamic_mw_per_mhz_v2: f64, "the FC's dynamic power coefficient";
    fc_leakage_mw_at_1v: f64, "the FC's leakage at 1 V";
    cl_dynamic_mw_per_mhz_v2: f64, "the cluster's dynamic power coefficient";
    cl_leakage_mw_at_1v: f64, "the cluster's leakage at 1 V";
    cl_idle_dynamic_fraction: f64, "the cluster's dynamic power while its cores wait";
    leakage_voltage_exponent: f64, "how leakage scales with the supply";
    frame_cycles: f64, "a frame's cycles besides its layers";
    frame_cycles_per_io_byte: f64, "a frame's cycles per input and output byte";
    requant_window_max_taps: u32, "taps per output up to which a conv requantizes through windows";
    aideck_camera_px: u32, "the AI-deck camera's half-mode frame side";
    aideck_field_origin_px: u32, "where the application's field starts in that frame";
    aideck_field_side_px: u32, "the field's side";
    conv_cycles_per_mac_word: f64, "a cycle-model term: per 4x2-kernel word on the busiest core";
    conv_cycles_per_group: f64, "a cycle-model term: per (pixel pair x 4-channel group)";
    conv_cycles_per_split_group: f64, "a cycle-model term: per group requantized in 32-bit halves";
    conv_cycles_per_wide_group: f64, "a cycle-model term: per group requantized in 64 bits";
    conv_cycles_per_pair: f64, "a cycle-model term: per pixel pair";
    conv_cycles_per_column_row: f64, "a cycle-model term: per kernel row copied into a column";
    conv_cycles_per_column_word: f64, "a cycle-model term: per word copied into a column";
    conv_cycles_per_direct_mac: f64, "a cycle-model term: per MAC of the direct loops";
    conv_prepare_cycles_per_channel: f64, "a cycle-model term: per channel prepared";
    pool_cycles_per_tap: f64, "a cycle-model term: per pool window tap";
    linear_cycles_per_word: f64, "a cycle-model term: per linear weight word";
    elementwise_cycles_per_byte: f64, "a cycle-model term: per element-wise output byte";
    kernel_call_cycles: f64, "a cycle-model term: per kernel call";
    conv_cycles_per_quad_word: f64, "a cycle-model term: per fused-pool 4x4-kernel word";
    conv_cycles_per_quad_group: f64, "a cycle-model term: per fused-pool 4-channel block";
    conv_cycles_per_quad: f64, "a cycle-model term: per fused-pool output";
}

/// Keys earlier target files (and the plans embedding them) carry that are no longer target
/// figures: facts of the kernels, defined in runtime-gap8's `abi` module. Read and ignored.
const RETIRED: [&str; 4] =
    ["kernel_cout_block", "kernel_pixel_block", "im2col_bytes_per_core_per_tap", "requant_window_bytes_per_channel"];

/// A target: its figures, typed, and each figure's unit and source.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "TargetFile", into = "TargetFile")]
pub struct Target {
    pub name: String,
    pub description: String,
    pub figures: Figures,
    /// (unit, source) of every figure, by key.
    provenance: BTreeMap<String, (String, String)>,
}

impl Target {
    /// Reads a target file's text; `origin` names it in errors.
    pub fn parse(text: &str, origin: &str) -> Result<Target, TargetError> {
        let fail = |message: String| TargetError { origin: origin.to_string(), message };
        let file: TargetFile = serde_json::from_str(text).map_err(|e| fail(format!("invalid target file: {e}")))?;
        Target::from_file(file).map_err(fail)
    }

    fn from_file(file: TargetFile) -> Result<Target, String> {
        let mut values = BTreeMap::new();
        let mut provenance = BTreeMap::new();
        for (key, p) in file.parameters {
            if RETIRED.contains(&key.as_str()) {
                continue;
            }
            if !FIGURES.iter().any(|(k, _)| *k == key) {
                return Err(format!("unknown parameter '{key}' (a typo? target::FIGURES lists the known ones)"));
            }
            if p.unit.is_empty() || p.source.is_empty() {
                return Err(format!("parameter '{key}' needs a unit and a source"));
            }
            values.insert(key.clone(), p.value);
            provenance.insert(key, (p.unit, p.source));
        }
        let figures = Figures::read(&values)?;
        Ok(Target { name: file.name, description: file.description, figures, provenance })
    }

    /// The description as a target file's JSON (what `parse` reads back).
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::to_value(TargetFile::from(self.clone())).unwrap_or(serde_json::Value::Null)
    }

    /// The same target with some figures' values replaced (units and sources kept); an unknown
    /// key or a value its figure cannot hold is an error.
    pub fn with_values<'a>(&self, values: impl IntoIterator<Item = (&'a str, f64)>) -> Result<Target, TargetError> {
        let mut t = self.clone();
        for (key, value) in values {
            t.figures.set(key, value).map_err(|message| TargetError { origin: self.name.clone(), message })?;
        }
        Ok(t)
    }

    /// `(key, value, unit, source)` of every figure, for reports.
    pub fn describe(&self) -> impl Iterator<Item = (&str, f64, &str, &str)> {
        self.provenance.iter().map(|(k, (unit, source))| {
            (k.as_str(), self.figures.value(k).unwrap_or(f64::NAN), unit.as_str(), source.as_str())
        })
    }
}

impl TryFrom<TargetFile> for Target {
    type Error = String;

    /// Deserialized as a plan's `target_file` (a target file's own text goes through `parse`).
    fn try_from(file: TargetFile) -> Result<Target, String> {
        Target::from_file(file).map_err(|e| format!("target_file: {e}"))
    }
}

impl From<Target> for TargetFile {
    fn from(t: Target) -> TargetFile {
        let parameters = t
            .provenance
            .iter()
            .map(|(k, (unit, source))| {
                let value = t.figures.value(k).unwrap_or(f64::NAN);
                (k.clone(), Parameter { value, unit: unit.clone(), source: source.clone() })
            })
            .collect();
        TargetFile { name: t.name, description: t.description, parameters }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn file() -> serde_json::Value {
        let parameters: serde_json::Map<String, serde_json::Value> = FIGURES
            .iter()
            .map(|(k, _)| (k.to_string(), serde_json::json!({"value": 8.0, "unit": "u", "source": "s"})))
            .collect();
        serde_json::json!({"name": "t", "parameters": parameters})
    }

    #[test]
    fn a_file_with_every_figure_reads_back_the_same() {
        let t = Target::parse(&file().to_string(), "f").unwrap();
        assert_eq!(t.figures.cores, 8);
        assert_eq!(Target::parse(&t.to_json().to_string(), "g").unwrap(), t);
        let json: Target = serde_json::from_value(t.to_json()).unwrap();
        assert_eq!(json, t);
        assert_eq!(t.describe().count(), FIGURES.len());
    }

    #[test]
    fn bad_figures_are_refused_by_name() {
        let refused = |edit: &dyn Fn(&mut serde_json::Value), expect: &str| {
            let mut v = file();
            edit(&mut v);
            let e = Target::parse(&v.to_string(), "f").unwrap_err().to_string();
            assert!(e.starts_with("f: ") && e.contains(expect), "{e} lacks {expect}");
        };
        refused(&|v| v["parameters"]["coers"] = v["parameters"]["cores"].clone(), "unknown parameter 'coers'");
        refused(
            &|v| _ = v["parameters"].as_object_mut().unwrap().remove("cores"),
            "lacks parameter 'cores' (the cluster's cores)",
        );
        refused(
            &|v| v["parameters"]["cores"]["value"] = serde_json::json!(8.5),
            "'cores' = 8.5 must be a whole number",
        );
        refused(&|v| v["parameters"]["fc_mhz"]["value"] = serde_json::json!(-1.0), "must be finite and non-negative");
        refused(&|v| v["parameters"]["fc_mhz"]["unit"] = serde_json::json!(""), "needs a unit and a source");
        refused(&|v| v["parameters"]["fc_mhz"]["extra"] = serde_json::json!(1), "unknown field");
        let mut v = file();
        v["parameters"]["kernel_cout_block"] = v["parameters"]["cores"].clone();
        let t = Target::parse(&v.to_string(), "f").unwrap();
        assert!(t.describe().all(|(k, ..)| k != "kernel_cout_block"));
    }

    #[test]
    fn with_values_keeps_the_types() {
        let t = Target::parse(&file().to_string(), "f").unwrap();
        assert_eq!(t.with_values([("cores", 4.0)]).unwrap().figures.cores, 4);
        assert!(t.with_values([("cores", 4.5)]).is_err());
        assert!(t.with_values([("nope", 1.0)]).is_err());
    }
}
