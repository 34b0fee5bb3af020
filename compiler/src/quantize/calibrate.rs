//! Post-training calibration: run the float model over a folder of images and take each
//! ReLU's clipping value α from what it produced (the maximum, or a percentile).

use std::collections::BTreeMap;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};

use frontnet_ir::{Graph, Op};
use frontnet_runtime_host::input::load_input;
use frontnet_runtime_host::{FloatKernels, RunOptions, Values, run_with};

use super::params::{ActSpec, QuantParams, module_of};
use crate::error::{CompileError, Result};

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Method {
    /// α = the largest value seen.
    Max,
    /// α = this percentile (0 < p ≤ 100) of all values seen.
    Percentile(f64),
}

/// The inputs a folder holds: files with an input extension, sorted by name (deterministic).
pub fn images_in(dir: &Path) -> Result<Vec<PathBuf>> {
    let entries = std::fs::read_dir(dir)
        .map_err(|e| CompileError::file(dir.display(), format!("cannot read the folder: {e}")))?;
    // An entry the folder cannot list is an error, not a silently smaller calibration set.
    let paths = entries
        .map(|e| e.map(|e| e.path()))
        .collect::<std::io::Result<Vec<PathBuf>>>()
        .map_err(|e| CompileError::file(dir.display(), format!("cannot read the folder: {e}")))?;
    let mut files: Vec<PathBuf> = paths
        .into_iter()
        .filter(|p| {
            p.is_file()
                && p.extension()
                    .and_then(|e| e.to_str())
                    .is_some_and(|e| matches!(e.to_ascii_lowercase().as_str(), "pgm" | "npy" | "bin" | "txt"))
        })
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(CompileError::file(dir.display(), "holds no input images (.pgm, .npy, .bin or DORY .txt)"));
    }
    Ok(files)
}

/// A progress bar on stderr, drawn only when stderr is a terminal.
pub struct Progress {
    total: usize,
    label: &'static str,
    visible: bool,
}

impl Progress {
    pub fn new(total: usize, label: &'static str) -> Self {
        Progress { total, label, visible: std::io::stderr().is_terminal() }
    }

    pub fn step(&self, done: usize) {
        if self.visible {
            let width = 30;
            let filled = done * width / self.total.max(1);
            eprint!("\r{} [{}{}] {done}/{}", self.label, "#".repeat(filled), " ".repeat(width - filled), self.total);
            if done == self.total {
                eprintln!();
            }
        }
    }
}

/// Calibrates every ReLU of `graph` over the images of `dir`.
pub fn calibrate(graph: &Graph, dir: &Path, method: Method, weight_bits: u32) -> Result<QuantParams> {
    if let Method::Percentile(p) = method
        && !(p > 0.0 && p <= 100.0)
    {
        return Err(CompileError::file(dir.display(), format!("percentile {p} must be in (0, 100]")));
    }
    let files = images_in(dir)?;
    let input = graph.tensor(&graph.inputs[0])?;
    let relus: BTreeMap<String, String> = graph
        .nodes
        .iter()
        .filter(|n| matches!(n.op, Op::Relu | Op::Clip { .. }))
        .map(|n| (n.outputs[0].clone(), module_of(graph, n)))
        .collect();
    let mut seen: BTreeMap<&str, Vec<f32>> = BTreeMap::new();
    let progress = Progress::new(files.len(), "calibrating");
    for (i, file) in files.iter().enumerate() {
        let x = load_input(file, input)?;
        // The plain float64-accumulating loops: the same α on every machine (the float GEMM picks
        // SIMD kernels per CPU, and the last bits of its sums with them).
        let options = RunOptions { float_kernels: FloatKernels::Naive };
        let trace = run_with(graph, &[x], options).map_err(|e| CompileError::file(file.display(), e.to_string()))?;
        for layer in &trace.layers {
            let Some(module) = relus.get(&layer.output) else { continue };
            let Values::Float(v) = &layer.value.values else { continue };
            let acc = seen.entry(module.as_str()).or_default();
            match method {
                Method::Max => {
                    let m = v.iter().copied().fold(0.0f32, f32::max);
                    acc.truncate(0);
                    acc.push(m.max(acc.first().copied().unwrap_or(0.0)));
                }
                Method::Percentile(_) => acc.extend_from_slice(v),
            }
        }
        progress.step(i + 1);
    }
    let mut acts = BTreeMap::new();
    for (module, mut values) in seen {
        let alpha = match method {
            Method::Max => values.first().copied().unwrap_or(0.0),
            Method::Percentile(p) => {
                let k = (((p / 100.0) * values.len() as f64).ceil() as usize).clamp(1, values.len()) - 1;
                *values.select_nth_unstable_by(k, f32::total_cmp).1
            }
        };
        // A ReLU that never fired: any scale represents its zeros.
        let alpha = alpha.max(1e-6);
        acts.insert(module.to_string(), ActSpec { bits: 8, alpha });
    }
    let how = match method {
        Method::Max => "max".to_string(),
        Method::Percentile(p) => format!("{p} percentile"),
    };
    Ok(QuantParams {
        input_eps: 1.0,
        default_weight_bits: Some(weight_bits),
        acts,
        source: format!(
            "calibration ({how}) over {} images of {}",
            files.len(),
            dir.file_name().map_or(dir.display().to_string(), |f| f.to_string_lossy().into_owned())
        ),
        ..Default::default()
    })
}
