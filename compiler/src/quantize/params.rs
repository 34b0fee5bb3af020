//! What the quantizer needs besides the float graph: per-layer weight ranges and bit widths,
//! per-activation clipping values (PACT α), and optionally NEMO's own batch-norm integers.
//! They come from a QAT parameter file ([`from_qat_file`]) or from calibration
//! (`super::calibrate`).

use std::collections::{BTreeMap, BTreeSet};

use frontnet_ir::{Graph, Node, Op};
use serde_json::Value;

use crate::error::{CompileError, Result};

#[derive(Clone, Debug, PartialEq)]
pub struct WeightSpec {
    pub bits: u32,
    /// Weights are quantized over `[−alpha, beta]`.
    pub alpha: f32,
    pub beta: f32,
}

#[derive(Clone, Debug, PartialEq)]
pub struct ActSpec {
    pub bits: u32,
    /// PACT clipping value: activations live in `[0, alpha]`.
    pub alpha: f32,
}

#[derive(Clone, Debug, Default)]
pub struct QuantParams {
    /// Scale of the network input (1.0: raw 0..255 pixels).
    pub input_eps: f32,
    /// Per conv/linear module.
    pub weights: BTreeMap<String, WeightSpec>,
    /// Weight bits for modules without an entry (calibration); `None`: a missing entry is an error.
    pub default_weight_bits: Option<u32>,
    /// Per ReLU module.
    pub acts: BTreeMap<String, ActSpec>,
    /// NEMO's stored κ/λ integers per batch-norm module, when the QAT file carries them.
    pub bn_reference: BTreeMap<String, (Vec<i64>, Vec<i64>)>,
    /// Where the parameters came from, for the model's metadata.
    pub source: String,
}

/// The PyTorch module a node belongs to: from its weight's initializer name
/// (`layer1.conv1.weight` → `layer1.conv1`) or from its ONNX node name
/// (`/layer1/relu1/Relu` → `layer1.relu1`).
pub fn module_of(graph: &Graph, node: &Node) -> String {
    let from_param = match node.op {
        Op::Conv(_) | Op::Linear | Op::BatchNormalization { .. } => {
            node.inputs.get(1).and_then(|w| w.strip_suffix(".weight")).map(str::to_string)
        }
        _ => None,
    };
    from_param.filter(|m| graph.tensors.contains_key(&format!("{m}.weight"))).unwrap_or_else(|| {
        let trimmed = node.name.trim_start_matches('/');
        match trimmed.rsplit_once('/') {
            Some((path, _op)) => path.replace('/', "."),
            None => trimmed.to_string(),
        }
    })
}

fn num(v: &Value, at: &str, key: &str, path: &str) -> Result<f32> {
    v.get(key)
        .and_then(Value::as_f64)
        .map(|x| x as f32)
        .filter(|x| x.is_finite())
        .ok_or_else(|| CompileError::file(path, format!("{at}: '{key}' must be a finite number")))
}

fn bits(v: &Value, at: &str, key: &str, path: &str, allowed: std::ops::RangeInclusive<u32>) -> Result<u32> {
    let b = v
        .get(key)
        .and_then(Value::as_u64)
        .ok_or_else(|| CompileError::file(path, format!("{at}: '{key}' must be an integer")))?;
    let b = u32::try_from(b).unwrap_or(u32::MAX);
    if !allowed.contains(&b) {
        return Err(CompileError::file(path, format!("{at}: {key} = {b} is out of range {allowed:?}")));
    }
    Ok(b)
}

fn ints(v: &Value) -> Option<Vec<i64>> {
    v.as_array()?.iter().map(|x| x.as_f64().filter(|f| f.fract() == 0.0).map(|f| f as i64)).collect()
}

/// Reads a QAT parameter file (the `frontnet-*.qat.json` format): `layers` with `W_bits`,
/// `W_alpha`, `W_beta` for convolutions and linear layers, `x_bits` and `alpha` for PACT
/// activations, and `nemo_integer.kappa/lamda` for batch-norms.
pub fn from_qat_file(path: &std::path::Path) -> Result<QuantParams> {
    let shown = path.display().to_string();
    let bytes = frontnet_runtime_host::files::read_regular(path, frontnet_runtime_host::files::MODEL_FILE_LIMIT)
        .map_err(|e| CompileError::file(&shown, e))?;
    let text = String::from_utf8(bytes).map_err(|_| CompileError::file(&shown, "is not UTF-8 text"))?;
    let v: Value = serde_json::from_str(&text).map_err(|e| CompileError::file(&shown, format!("invalid JSON: {e}")))?;
    let layers =
        v.get("layers").and_then(Value::as_array).ok_or_else(|| CompileError::file(&shown, "no 'layers' array"))?;
    let input_eps = v.get("input").and_then(|i| i.get("eps_in")).and_then(Value::as_f64).unwrap_or(1.0) as f32;
    // The file name, not the path: the model's metadata must not depend on where it was built.
    let file = path.file_name().map_or(shown.clone(), |f| f.to_string_lossy().into_owned());
    let mut p = QuantParams { input_eps, source: format!("QAT parameters {file}"), ..Default::default() };
    for (i, l) in layers.iter().enumerate() {
        let name = l
            .get("name")
            .and_then(Value::as_str)
            .ok_or_else(|| CompileError::file(&shown, format!("layer #{i} has no 'name'")))?;
        let at = format!("layer '{name}'");
        if l.get("W_bits").is_some() {
            let spec = WeightSpec {
                bits: bits(l, &at, "W_bits", &shown, 2..=8)?,
                alpha: num(l, &at, "W_alpha", &shown)?,
                beta: num(l, &at, "W_beta", &shown)?,
            };
            if spec.alpha < 0.0 || spec.beta < 0.0 {
                return Err(CompileError::file(&shown, format!("{at}: W_alpha and W_beta must be non-negative")));
            }
            p.weights.insert(name.to_string(), spec);
        } else if l.get("x_bits").is_some() {
            let spec = ActSpec { bits: bits(l, &at, "x_bits", &shown, 8..=8)?, alpha: num(l, &at, "alpha", &shown)? };
            if spec.alpha <= 0.0 {
                return Err(CompileError::file(&shown, format!("{at}: alpha must be positive")));
            }
            p.acts.insert(name.to_string(), spec);
        } else if let Some(ni) = l.get("nemo_integer").filter(|_| l.get("running_var").is_some())
            && let (Some(k), Some(lam)) = (ni.get("kappa").and_then(ints), ni.get("lamda").and_then(ints))
        {
            p.bn_reference.insert(name.to_string(), (k, lam));
        }
    }
    Ok(p)
}

impl QuantParams {
    /// Checks that the file and the model describe the same layers: every conv/linear and ReLU of
    /// the model has parameters, and every parameter entry names a layer of the model.
    pub fn check_against(&self, graph: &Graph) -> Result<()> {
        let mut wanted_w = BTreeSet::new();
        let mut wanted_a = BTreeSet::new();
        let mut bns = BTreeSet::new();
        for node in &graph.nodes {
            match node.op {
                Op::Conv(_) | Op::Linear => drop(wanted_w.insert(module_of(graph, node))),
                Op::Relu | Op::Clip { .. } => drop(wanted_a.insert(module_of(graph, node))),
                Op::BatchNormalization { .. } => drop(bns.insert(module_of(graph, node))),
                _ => {}
            }
        }
        let err = |m: String| CompileError::Quantize { layer: self.source.clone(), message: m };
        if self.default_weight_bits.is_none()
            && let Some(m) = wanted_w.iter().find(|m| !self.weights.contains_key(*m))
        {
            return Err(err(format!(
                "has no weight parameters (W_bits, W_alpha, W_beta) for layer '{m}' of the model"
            )));
        }
        if let Some(m) = wanted_a.iter().find(|m| !self.acts.contains_key(*m)) {
            return Err(err(format!("has no activation parameters (x_bits, alpha) for ReLU '{m}' of the model")));
        }
        let known: BTreeSet<&String> = wanted_w.iter().chain(&wanted_a).chain(&bns).collect();
        let stray: Vec<&String> = self
            .weights
            .keys()
            .chain(self.acts.keys())
            .chain(self.bn_reference.keys())
            .filter(|k| !known.contains(k))
            .collect();
        if !stray.is_empty() {
            let model: Vec<&String> = known.into_iter().collect();
            return Err(err(format!(
                "names layers the model does not have: {stray:?} (the model's layers: {model:?})"
            )));
        }
        Ok(())
    }
}
