//! The quantization error table: each quantized layer's dequantized output against the float
//! model's, over a set of inputs: mean absolute error and QSNR (signal-to-quantization-noise
//! ratio, dB), per layer and per network output.

use std::collections::BTreeMap;
use std::fmt::Write;
use std::path::PathBuf;

use frontnet_ir::Graph;
use frontnet_runtime_host::input::load_input;
use frontnet_runtime_host::run;
use serde::Serialize;

use super::Quantized;
use super::calibrate::Progress;
use crate::error::{CompileError, Result};

#[derive(Clone, Debug, Default, Serialize)]
pub struct ErrorRow {
    pub layer: String,
    pub mae: f64,
    pub max_abs: f64,
    pub qsnr_db: f64,
}

#[derive(Clone, Debug, Default, Serialize)]
pub struct ErrorTable {
    pub images: usize,
    pub layers: Vec<ErrorRow>,
    /// One row per element of the final output (x, y, z, phi for Frontnet).
    pub outputs: Vec<ErrorRow>,
}

#[derive(Default, Clone)]
struct Acc {
    abs: f64,
    max: f64,
    signal: f64,
    noise: f64,
    n: usize,
}

impl Acc {
    fn add(&mut self, float: f64, quant: f64) {
        let d = quant - float;
        self.abs += d.abs();
        self.max = self.max.max(d.abs());
        self.signal += float * float;
        self.noise += d * d;
        self.n += 1;
    }

    fn row(&self, layer: String) -> ErrorRow {
        let qsnr = if self.noise == 0.0 { f64::INFINITY } else { 10.0 * (self.signal / self.noise).log10() };
        ErrorRow { layer, mae: self.abs / self.n.max(1) as f64, max_abs: self.max, qsnr_db: qsnr }
    }
}

pub fn evaluate(float: &Graph, q: &Quantized, images: &[PathBuf]) -> Result<ErrorTable> {
    let mut per_layer: Vec<Acc> = vec![Acc::default(); q.correspondences.len()];
    let mut per_output: Vec<Acc> = Vec::new();
    let progress = Progress::new(images.len(), "evaluating");
    for (i, file) in images.iter().enumerate() {
        let ft = run(float, &[load_input(file, float.tensor(&float.inputs[0])?)?])?;
        let qt = run(&q.graph, &[load_input(file, q.graph.tensor(&q.graph.inputs[0])?)?])?;
        let fv: BTreeMap<&str, Vec<f64>> = ft.layers.iter().map(|l| (l.output.as_str(), l.value.to_f64())).collect();
        let qv: BTreeMap<&str, Vec<f64>> = qt.layers.iter().map(|l| (l.output.as_str(), l.value.to_f64())).collect();
        for (k, c) in q.correspondences.iter().enumerate() {
            let (Some(f), Some(v)) = (fv.get(c.float_tensor.as_str()), qv.get(c.int_tensor.as_str())) else {
                return Err(CompileError::file(file.display(), format!("layer '{}' has no value to compare", c.layer)));
            };
            let last = k + 1 == q.correspondences.len();
            if last && per_output.len() < f.len() {
                per_output.resize(f.len(), Acc::default());
            }
            // Float tensors are HWC like the integer ones (the importer converted both).
            for (j, (&fx, &qx)) in f.iter().zip(v).enumerate() {
                let deq = qx * c.eps + c.offset.get(j).copied().unwrap_or(0.0);
                per_layer[k].add(fx, deq);
                if last {
                    per_output[j].add(fx, deq);
                }
            }
        }
        progress.step(i + 1);
    }
    Ok(ErrorTable {
        images: images.len(),
        layers: per_layer.iter().zip(&q.correspondences).map(|(a, c)| a.row(c.layer.clone())).collect(),
        outputs: per_output.iter().enumerate().map(|(j, a)| a.row(format!("output {j}"))).collect(),
    })
}

pub fn render_text(t: &ErrorTable, output_labels: &[&str]) -> String {
    let mut out = String::new();
    let _ = writeln!(out, "quantization error over {} image(s): dequantized integer vs float", t.images);
    let _ = writeln!(out, "{:<24} {:>12} {:>12} {:>10}", "layer", "MAE", "max |err|", "QSNR dB");
    let line = |out: &mut String, r: &ErrorRow, name: &str| {
        let _ = writeln!(out, "{:<24} {:>12.6} {:>12.6} {:>10.2}", name, r.mae, r.max_abs, r.qsnr_db);
    };
    for r in &t.layers {
        line(&mut out, r, &r.layer);
    }
    let _ = writeln!(out, "per output:");
    for (j, r) in t.outputs.iter().enumerate() {
        line(&mut out, r, output_labels.get(j).copied().unwrap_or(&r.layer));
    }
    out
}
