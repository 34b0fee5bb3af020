//! QDQ ONNX (QuantizeLinear/DequantizeLinear pairs around float ops, as
//! `onnxruntime.quantization.quantize_static` and PyTorch's quantized export write them)
//! rewritten into NEMO's integer form, which the importer then reads like any NEMO export.
//!
//! Every activation is a quantized tensor `real = s·(q − z)`; int8 activations are carried as
//! uint8 with `z + 128` (the same reals). An op reading dequantized inputs and feeding one
//! `QuantizeLinear` (through an optional `Relu`/`Clip`) is the integer op on `q` with the real
//! requantization `y_q = round(M·acc + O) + z_y` turned into DORY's fixed point: `κ = round(M·2^d)`
//! and `λ = round(O·2^d) + z_y·2^d + 2^(d−1)`, written as `Mul(κ) → Add(λ) → Div(2^d) → Floor →
//! Clip`. `d` gives the largest multiplier 16 significant bits, so the fixed point is within a
//! few thousandths of an output step of the real scale; rounding ties go up where onnxruntime
//! rounds them to even.

use std::collections::{BTreeMap, BTreeSet};

use super::proto::{AttrValue, AttributeProto, ModelProto, NodeProto, Numbers, TensorProto};
use super::{Dequant, attrs};
use crate::error::{CompileError, Result};
use frontnet_runtime_host::round_half_even;

/// Significant bits of the largest fixed-point multiplier of a layer.
const MULTIPLIER_BITS: i32 = 16;

/// The rewritten model, the output's dequantization and what the import should say.
pub(super) struct Lowered {
    pub model: ModelProto,
    pub dequant: Option<Dequant>,
    pub notes: Vec<String>,
}

/// A quantized activation: `real = scale·(q − zero)`, `q` in 0..=255 (int8 shifted by 128).
#[derive(Clone, Copy, Debug, PartialEq)]
struct QParams {
    scale: f64,
    zero: i64,
}

/// A dequantized constant: integer values, one scale and zero point or one per `axis` slice.
#[derive(Clone, Debug)]
struct QConst {
    dims: Vec<usize>,
    values: Vec<i64>,
    scales: Vec<f64>,
    zeros: Vec<i64>,
    axis: usize,
}

impl QConst {
    /// The real value of element `i`.
    fn real(&self, i: usize) -> f64 {
        let k = self.channel_of(i);
        self.scales[k.min(self.scales.len() - 1)] * (self.values[i] - self.zeros[k.min(self.zeros.len() - 1)]) as f64
    }

    fn channel_of(&self, i: usize) -> usize {
        if self.scales.len() == 1 {
            return 0;
        }
        let inner: usize = self.dims.iter().skip(self.axis + 1).product();
        (i / inner.max(1)) % self.dims.get(self.axis).copied().unwrap_or(1).max(1)
    }
}

fn qdq_err(node: &NodeProto, message: impl Into<String>) -> CompileError {
    CompileError::OnnxNode {
        node: if node.name.is_empty() {
            format!("(output '{}')", node.outputs.first().map_or("", |o| o))
        } else {
            format!("'{}'", node.name)
        },
        op: node.op_type.clone(),
        message: message.into(),
    }
}

/// Whether the model is in QDQ form.
pub(super) fn is_qdq(model: &ModelProto) -> bool {
    model.graph.nodes.iter().any(|n| matches!(n.op_type.as_str(), "QuantizeLinear" | "DequantizeLinear"))
}

struct Rewriter<'m> {
    model: &'m ModelProto,
    opset: i64,
    consts: BTreeMap<String, TensorProto>,
    consumers: BTreeMap<String, Vec<usize>>,
    qconsts: BTreeMap<String, QConst>,
    qparams: BTreeMap<String, QParams>,
    done: BTreeSet<usize>,
    nodes: Vec<NodeProto>,
    inits: Vec<TensorProto>,
    /// The output's dequantization and the output it was found at.
    dequant: Option<(Dequant, String)>,
    notes: Vec<String>,
}

pub(super) fn lower(model: &ModelProto, opset: i64) -> Result<Lowered> {
    let g = &model.graph;
    let mut r = Rewriter::new(model, opset);
    for i in 0..g.nodes.len() {
        if !r.done.contains(&i) {
            r.node(i)?;
        }
    }
    let mut out = model.clone();
    out.graph.nodes = r.nodes;
    out.graph.initializers.extend(r.inits);
    Ok(Lowered { model: out, dequant: r.dequant.map(|(d, _)| d), notes: r.notes })
}

impl<'m> Rewriter<'m> {
    /// A rewriter of `model`: its constants (initializers and Constant nodes) and each value's
    /// readers known.
    fn new(model: &'m ModelProto, opset: i64) -> Self {
        let g = &model.graph;
        let mut r = Rewriter {
            model,
            opset,
            consts: g.initializers.iter().map(|t| (t.name.clone(), t.clone())).collect(),
            consumers: BTreeMap::new(),
            qconsts: BTreeMap::new(),
            qparams: BTreeMap::new(),
            done: BTreeSet::new(),
            nodes: Vec::new(),
            inits: Vec::new(),
            dequant: None,
            notes: Vec::new(),
        };
        for (i, n) in g.nodes.iter().enumerate() {
            for inp in &n.inputs {
                r.consumers.entry(inp.clone()).or_default().push(i);
            }
            if n.op_type == "Constant"
                && let Some(AttrValue::Tensor(t)) = attrs::find(n, "value")
                && let Some(out) = n.outputs.first()
            {
                r.consts.insert(out.clone(), TensorProto { name: out.clone(), ..t.clone() });
            }
        }
        r
    }
}

impl Rewriter<'_> {
    fn node(&mut self, i: usize) -> Result<()> {
        let node = &self.model.graph.nodes[i];
        let needs = match node.op_type.as_str() {
            "QuantizeLinear" | "DequantizeLinear" | "Conv" | "Gemm" | "MatMul" | "Add" => 2,
            "Constant" => 0,
            _ => 1,
        };
        if node.inputs.iter().take(needs).filter(|n| !n.is_empty()).count() < needs || node.outputs.is_empty() {
            return Err(qdq_err(node, format!("needs {needs} input(s) and an output")));
        }
        match node.op_type.as_str() {
            "Constant" => self.nodes.push(node.clone()),
            "DequantizeLinear" if self.consts.contains_key(&node.inputs[0]) => {
                let c = self.dequantized_constant(node)?;
                self.qconsts.insert(node.outputs[0].clone(), c);
            }
            "DequantizeLinear" => {
                let q = *self.qparams.get(&node.inputs[0]).ok_or_else(|| {
                    qdq_err(
                        node,
                        format!(
                            "dequantizes '{}', which no QuantizeLinear this importer lowered wrote",
                            node.inputs[0]
                        ),
                    )
                })?;
                let out = node.outputs[0].clone();
                if self.model.graph.outputs.iter().any(|o| o.name == out) {
                    let d = Dequant { scale: vec![q.scale as f32], offset: vec![(-(q.zero as f64) * q.scale) as f32] };
                    self.set_dequant(node, d, &out)?;
                }
                self.qparams.insert(out.clone(), q);
                self.push_identity(&node.inputs[0], &out);
            }
            "QuantizeLinear" => {
                let x = &node.inputs[0];
                if !self.model.graph.inputs.iter().any(|v| &v.name == x) {
                    return Err(qdq_err(
                        node,
                        format!(
                            "quantizes '{x}', which is neither the graph input nor the output of an op this importer lowers (Conv, Gemm, MatMul, MaxPool, AveragePool, GlobalAveragePool, Add, Flatten, Reshape, Relu, Clip)"
                        ),
                    ));
                }
                let q = self.activation_params(node)?;
                self.notes.push(format!(
                    "the deployed input is QuantizeLinear({x}) as uint8: real = {:e}·(q − {}){}",
                    q.scale,
                    q.zero,
                    if self.is_signed(node) { " (the model's int8 values + 128)" } else { "" }
                ));
                self.qparams.insert(node.outputs[0].clone(), q);
                self.push_identity(x, &node.outputs[0]);
            }
            "Conv" | "Gemm" | "MatMul" => self.weighted(i)?,
            "MaxPool" | "AveragePool" | "GlobalAveragePool" | "Flatten" | "Reshape" | "Relu" | "Clip" => {
                self.single_input(i)?
            }
            "Add" if node.inputs.iter().all(|n| self.qparams.contains_key(n)) => self.add(i)?,
            _ => {
                if let Some(x) =
                    node.inputs.iter().find(|n| self.qparams.contains_key(*n) || self.qconsts.contains_key(*n))
                {
                    return Err(qdq_err(
                        node,
                        format!(
                            "reads the quantized '{x}': this op is not lowered from QDQ form (Conv, Gemm, MatMul, MaxPool, AveragePool, GlobalAveragePool, Add, Flatten, Reshape, Relu, Clip are)"
                        ),
                    ));
                }
                self.nodes.push(node.clone());
            }
        }
        Ok(())
    }

    fn push_identity(&mut self, from: &str, to: &str) {
        self.nodes.push(NodeProto {
            inputs: vec![from.to_string()],
            outputs: vec![to.to_string()],
            name: String::new(),
            op_type: "Identity".into(),
            domain: String::new(),
            attributes: Vec::new(),
        });
    }

    fn numbers(&self, node: &NodeProto, name: &str) -> Result<(Vec<usize>, Numbers, i32)> {
        let t = self.consts.get(name).ok_or_else(|| qdq_err(node, format!("'{name}' must be a constant")))?;
        let nums = t.numbers().map_err(|e| qdq_err(node, e.0))?;
        Ok((t.dims.iter().map(|&d| d.max(0) as usize).collect(), nums, t.data_type))
    }

    fn is_signed(&self, node: &NodeProto) -> bool {
        node.inputs.get(2).filter(|z| !z.is_empty()).and_then(|z| self.consts.get(z)).is_some_and(|t| t.data_type == 3)
    }

    /// Scale and zero point of a QuantizeLinear/DequantizeLinear on an activation (per tensor).
    fn activation_params(&self, node: &NodeProto) -> Result<QParams> {
        let (_, scale, _) = self.numbers(node, &node.inputs[1])?;
        let scale = scale.to_f64();
        let zero = match node.inputs.get(2).filter(|z| !z.is_empty()) {
            Some(z) => self.numbers(node, z)?,
            None => (vec![], Numbers::Int(vec![0]), 2),
        };
        let (zeros, ztype) = (zero.1.to_f64(), zero.2);
        let ([s], [z]) = (scale.as_slice(), zeros.as_slice()) else {
            return Err(qdq_err(node, "a per-axis scale on an activation is not supported (one scale and zero point)"));
        };
        if !(s.is_finite() && *s > 0.0) {
            return Err(qdq_err(node, format!("scale {s} must be positive and finite")));
        }
        let zero = match ztype {
            2 => *z as i64,
            3 => *z as i64 + 128,
            t => {
                return Err(qdq_err(
                    node,
                    format!("zero point of data type {t}: uint8 or int8 activations are supported"),
                ));
            }
        };
        Ok(QParams { scale: *s, zero })
    }

    fn dequantized_constant(&self, node: &NodeProto) -> Result<QConst> {
        let (dims, values, _) = self.numbers(node, &node.inputs[0])?;
        let values = match values {
            Numbers::Int(v) => v,
            Numbers::Float(_) => return Err(qdq_err(node, "dequantizes a float constant")),
        };
        let (_, scales, _) = self.numbers(node, &node.inputs[1])?;
        let zeros = match node.inputs.get(2).filter(|z| !z.is_empty()) {
            Some(z) => self.numbers(node, z)?.1.to_f64().iter().map(|&v| v as i64).collect(),
            None => vec![0],
        };
        let axis = attrs::int(node, "axis").map_err(|m| qdq_err(node, m))?.unwrap_or(1);
        let axis = if axis < 0 { axis + dims.len() as i64 } else { axis }.max(0) as usize;
        let scales = scales.to_f64();
        let per = dims.get(axis).copied().unwrap_or(1);
        if scales.is_empty()
            || !(scales.len() == 1 || scales.len() == per)
            || !(zeros.len() == 1 || zeros.len() == scales.len())
        {
            return Err(qdq_err(
                node,
                format!("{} scales and {} zero points for dims {dims:?} along axis {axis}", scales.len(), zeros.len()),
            ));
        }
        if scales.iter().any(|s| !s.is_finite()) {
            return Err(qdq_err(node, "a scale is not finite"));
        }
        Ok(QConst { dims, values, scales, zeros, axis })
    }

    /// The QuantizeLinear that closes an op's output, through an optional Relu/Clip: its node,
    /// its parameters and the clamp the Relu/Clip adds (in quantized steps).
    fn closing(&mut self, i: usize) -> Result<(usize, QParams, (i64, i64))> {
        let node = &self.model.graph.nodes[i];
        let mut at = node.outputs[0].clone();
        let mut bounds = (f64::NEG_INFINITY, f64::INFINITY);
        loop {
            let users = self.consumers.get(&at).cloned().unwrap_or_default();
            let &[u] = users.as_slice() else {
                return Err(qdq_err(
                    node,
                    format!("its output '{at}' must feed one QuantizeLinear (through an optional Relu or Clip)"),
                ));
            };
            let user = &self.model.graph.nodes[u];
            if user.outputs.is_empty() {
                return Err(qdq_err(user, "has no output"));
            }
            match user.op_type.as_str() {
                "Relu" => bounds.0 = bounds.0.max(0.0),
                "Clip" => {
                    let (lo, hi) = self.clip_bounds(user)?;
                    bounds = (bounds.0.max(lo), bounds.1.min(hi));
                }
                "QuantizeLinear" => {
                    let q = self.activation_params(user)?;
                    self.done.insert(u);
                    let step =
                        |v: f64| if v.is_finite() { Some(q.zero + round_half_even(v / q.scale) as i64) } else { None };
                    let lo = step(bounds.0).map_or(0, |v| v.clamp(0, 255));
                    let hi = step(bounds.1).map_or(255, |v| v.clamp(0, 255));
                    return Ok((u, q, (lo, hi.max(lo))));
                }
                _ => {
                    return Err(qdq_err(
                        node,
                        format!("its output feeds {} '{}', not a QuantizeLinear", user.op_type, user.name),
                    ));
                }
            }
            self.done.insert(u);
            at = user.outputs[0].clone();
        }
    }

    fn clip_bounds(&self, node: &NodeProto) -> Result<(f64, f64)> {
        if self.opset < 11 {
            let get =
                |n: &str, d: f64| attrs::float(node, n).map(|v| v.map_or(d, f64::from)).map_err(|m| qdq_err(node, m));
            return Ok((get("min", f64::NEG_INFINITY)?, get("max", f64::INFINITY)?));
        }
        let get = |k: usize, d: f64| -> Result<f64> {
            match node.inputs.get(k).filter(|n| !n.is_empty()) {
                Some(n) => Ok(self.numbers(node, n)?.1.to_f64().first().copied().unwrap_or(d)),
                None => Ok(d),
            }
        };
        Ok((get(1, f64::NEG_INFINITY)?, get(2, f64::INFINITY)?))
    }

    fn input_params(&self, node: &NodeProto, k: usize) -> Result<QParams> {
        let name = &node.inputs[k];
        self.qparams
            .get(name)
            .copied()
            .ok_or_else(|| qdq_err(node, format!("input '{name}' is not a dequantized activation")))
    }

    fn constant(&mut self, base: &str, what: &str, dims: Vec<i64>, values: Vec<i64>) -> String {
        let name = format!("{base}.qdq_{what}");
        self.inits.push(TensorProto {
            name: name.clone(),
            dims,
            data_type: 7,
            int64_data: values,
            ..Default::default()
        });
        name
    }

    fn op(&mut self, op_type: &str, inputs: Vec<String>, output: String, attributes: Vec<AttributeProto>) {
        self.nodes.push(NodeProto {
            inputs,
            outputs: vec![output],
            name: String::new(),
            op_type: op_type.into(),
            domain: String::new(),
            attributes,
        });
    }

    /// `y_q = clamp(round(M[c]·v + O[c]) + z, lo, hi)` on `v` (per channel `c` of `channels`
    /// on axis 1 of an `rank`-D tensor, or one value), as `Mul → Add → Div → Floor → Clip`
    /// ending at `output`.
    #[allow(clippy::too_many_arguments)]
    fn requant_chain(
        &mut self,
        v: String,
        m: &[f64],
        o: &[f64],
        zero: i64,
        clamp: (i64, i64),
        rank: usize,
        output: &str,
    ) {
        let largest = m.iter().fold(0f64, |a, &x| a.max(x.abs()));
        let d = if largest > 0.0 { (MULTIPLIER_BITS - 1 - largest.log2().floor() as i32).clamp(1, 48) } else { 1 };
        let step = (1i64 << d) as f64;
        let kappa: Vec<i64> = m.iter().map(|&x| (x * step).round() as i64).collect();
        let lambda: Vec<i64> = o
            .iter()
            .map(|&x| ((x * step).round() as i64).saturating_add(zero << d).saturating_add(1i64 << (d - 1)))
            .collect();
        let dims = |n: usize| -> Vec<i64> {
            if n == 1 {
                vec![1]
            } else {
                let mut d = vec![1, n as i64];
                d.resize(rank.max(2), 1);
                d
            }
        };
        let base = output.to_string();
        let (kd, ld) = (dims(kappa.len()), dims(lambda.len()));
        let k = self.constant(&base, "kappa", kd, kappa);
        let l = self.constant(&base, "lambda", ld, lambda);
        let div = self.constant(&base, "shift", vec![1], vec![1i64 << d]);
        let (a, b, c, f) = (
            format!("{base}.qdq_mul"),
            format!("{base}.qdq_add"),
            format!("{base}.qdq_div"),
            format!("{base}.qdq_floor"),
        );
        self.op("Mul", vec![v, k], a.clone(), vec![]);
        self.op("Add", vec![a, l], b.clone(), vec![]);
        self.op("Div", vec![b, div], c.clone(), vec![]);
        self.op("Floor", vec![c], f.clone(), vec![]);
        self.clip(f, output, clamp);
    }

    fn clip(&mut self, input: String, output: &str, (lo, hi): (i64, i64)) {
        if self.opset >= 11 {
            let lo_t = self.float_constant(output, "min", lo as f32);
            let hi_t = self.float_constant(output, "max", hi as f32);
            self.op("Clip", vec![input, lo_t, hi_t], output.to_string(), vec![]);
        } else {
            let attr = |name: &str, v: i64| AttributeProto { name: name.into(), value: AttrValue::Float(v as f32) };
            self.op("Clip", vec![input], output.to_string(), vec![attr("min", lo), attr("max", hi)]);
        }
    }

    fn float_constant(&mut self, base: &str, what: &str, v: f32) -> String {
        let name = format!("{base}.qdq_{what}");
        self.inits.push(TensorProto {
            name: name.clone(),
            dims: vec![],
            data_type: 1,
            raw_data: v.to_le_bytes().to_vec(),
            ..Default::default()
        });
        name
    }

    /// Conv, Gemm, MatMul: the integer op on the quantized input and weights, then the chain.
    fn weighted(&mut self, i: usize) -> Result<()> {
        let node = self.model.graph.nodes[i].clone();
        let x = self.input_params(&node, 0)?;
        let w_name = node.inputs.get(1).cloned().unwrap_or_default();
        let w = self
            .qconsts
            .get(&w_name)
            .cloned()
            .ok_or_else(|| qdq_err(&node, format!("weight '{w_name}' is not a DequantizeLinear of a constant")))?;
        if w.zeros.iter().any(|&z| z != 0) {
            return Err(qdq_err(
                &node,
                format!("weight '{w_name}' has a nonzero zero point: symmetric int8 weights are supported"),
            ));
        }
        if w.values.iter().any(|&v| !(-128..=127).contains(&v)) {
            return Err(qdq_err(&node, format!("weight '{w_name}' holds values outside int8")));
        }
        // Output channels and the weight elements of each; a conv's pads must not meet a nonzero
        // input zero point (the kernels pad with the value 0, not with the zero point).
        let conv = node.op_type == "Conv";
        let trans_b = attrs::int(&node, "transB").map_err(|m| qdq_err(&node, m))?.unwrap_or(0) != 0;
        let (outs, out_axis) = match (conv, node.op_type.as_str(), trans_b) {
            (true, _, _) => (w.dims.first().copied().unwrap_or(1), 0),
            (false, "Gemm", true) => (w.dims.first().copied().unwrap_or(1), 0),
            _ => (w.dims.get(1).copied().unwrap_or(1), 1),
        };
        if w.scales.len() > 1 && w.axis != out_axis {
            return Err(qdq_err(
                &node,
                format!("weight scales along axis {} (per output channel is axis {out_axis})", w.axis),
            ));
        }
        if conv
            && x.zero != 0
            && attrs::ints(&node, "pads").map_err(|m| qdq_err(&node, m))?.is_some_and(|p| p.iter().any(|&v| v != 0))
        {
            return Err(qdq_err(
                &node,
                format!(
                    "pads an input whose zero point is {}: the kernels pad with 0, which is the real value 0 only for a zero point of 0",
                    x.zero
                ),
            ));
        }
        let inner = w.values.len() / outs.max(1);
        // Saturating: a weight tensor that is not int8 is refused later, by name, not overflowed here.
        let channel_sum = |c: usize| -> i64 {
            let add = |a: i64, v: &i64| a.saturating_add(*v);
            if out_axis == 0 {
                w.values[c * inner..(c + 1) * inner].iter().fold(0, add)
            } else {
                w.values.iter().skip(c).step_by(outs.max(1)).fold(0, add)
            }
        };
        let w_scale = |c: usize| w.scales[if w.scales.len() == 1 { 0 } else { c }];
        let bias: Vec<f64> = match node.inputs.get(2).filter(|b| !b.is_empty()) {
            Some(b) => match self.qconsts.get(b) {
                Some(q) => (0..q.values.len()).map(|k| q.real(k)).collect(),
                None => self.numbers(&node, b)?.1.to_f64(),
            },
            None => vec![0.0; outs],
        };
        if bias.len() != outs {
            return Err(qdq_err(&node, format!("bias has {} values for {outs} outputs", bias.len())));
        }
        // The integer op: quantized weights, no bias (it goes into λ).
        let w_int = format!("{w_name}.qdq_int8");
        self.inits.push(TensorProto {
            name: w_int.clone(),
            dims: w.dims.iter().map(|&d| d as i64).collect(),
            data_type: 7,
            int64_data: w.values.clone(),
            ..Default::default()
        });
        let acc = format!("{}.qdq_acc", node.outputs[0]);
        self.nodes.push(NodeProto {
            inputs: vec![node.inputs[0].clone(), w_int],
            outputs: vec![acc.clone()],
            ..node.clone()
        });
        let real_of_acc = |c: usize| x.scale * w_scale(c);
        let Ok((q_node, y, clamp)) = self.closing(i) else {
            return self.float_output(&node, &acc, outs, x, &channel_sum, &real_of_acc, &bias);
        };
        let m: Vec<f64> = (0..outs).map(|c| real_of_acc(c) / y.scale).collect();
        let o: Vec<f64> =
            (0..outs).map(|c| (bias[c] - real_of_acc(c) * (x.zero as f64 * channel_sum(c) as f64)) / y.scale).collect();
        let out = self.model.graph.nodes[q_node].outputs[0].clone();
        self.requant_chain(acc, &m, &o, y.zero, clamp, if conv { 4 } else { 2 }, &out);
        self.qparams.insert(out, y);
        Ok(())
    }

    /// A linear layer whose output stays float (no QuantizeLinear after it): the int32
    /// accumulator, dequantized per output with the zero point's share and the bias as offset.
    #[allow(clippy::too_many_arguments)]
    fn float_output(
        &mut self,
        node: &NodeProto,
        acc: &str,
        outs: usize,
        x: QParams,
        channel_sum: &dyn Fn(usize) -> i64,
        real_of_acc: &dyn Fn(usize) -> f64,
        bias: &[f64],
    ) -> Result<()> {
        let out = node.outputs[0].clone();
        if node.op_type == "Conv" || !self.model.graph.outputs.iter().any(|o| o.name == out) {
            return Err(qdq_err(
                node,
                "its output must feed one QuantizeLinear (only a final Gemm/MatMul may stay float)",
            ));
        }
        self.push_identity(acc, &out);
        self.notes.push(format!("'{out}' is the int32 accumulator, dequantized per output"));
        let scale: Vec<f32> = (0..outs).map(|c| real_of_acc(c) as f32).collect();
        let offset: Vec<f32> =
            (0..outs).map(|c| (bias[c] - real_of_acc(c) * (x.zero as f64 * channel_sum(c) as f64)) as f32).collect();
        self.set_dequant(node, Dequant { scale, offset }, &out)
    }

    /// The one dequantization of the integer output (several outputs must agree).
    fn set_dequant(&mut self, node: &NodeProto, d: Dequant, out: &str) -> Result<()> {
        if let Some((other, name)) = &self.dequant
            && *other != d
        {
            return Err(qdq_err(
                node,
                format!(
                    "outputs '{name}' and '{out}' are dequantized differently: one integer output with one dequantization is deployed"
                ),
            ));
        }
        self.dequant = Some((d, out.to_string()));
        Ok(())
    }

    /// Pooling, views and Relu/Clip on one quantized input: the op on `q` (views and max-pool
    /// keep the parameters), then the chain when the output's parameters or clamp differ.
    fn single_input(&mut self, i: usize) -> Result<()> {
        let node = self.model.graph.nodes[i].clone();
        let x = self.input_params(&node, 0)?;
        let op = node.op_type.as_str();
        let mut own = (f64::NEG_INFINITY, f64::INFINITY);
        match op {
            "Relu" => own.0 = 0.0,
            "Clip" => own = self.clip_bounds(&node)?,
            "AveragePool" if x.zero != 0 => {
                let pads = attrs::ints(&node, "pads")
                    .map_err(|m| qdq_err(&node, m))?
                    .is_some_and(|p| p.iter().any(|&v| v != 0));
                let include = attrs::int(&node, "count_include_pad").map_err(|m| qdq_err(&node, m))?.unwrap_or(0) != 0;
                if pads && include {
                    return Err(qdq_err(
                        &node,
                        format!("counts padding of an input whose zero point is {}: the kernels pad with 0", x.zero),
                    ));
                }
            }
            _ => {}
        }
        let (q_node, y, (lo, hi)) = self.closing(i)?;
        let out = self.model.graph.nodes[q_node].outputs[0].clone();
        let step = |v: f64| if v.is_finite() { Some(y.zero + round_half_even(v / y.scale) as i64) } else { None };
        let clamp = (lo.max(step(own.0).unwrap_or(0)), hi.min(step(own.1).unwrap_or(255)));
        let mid = if matches!(op, "Relu" | "Clip") {
            node.inputs[0].clone()
        } else {
            let mid = format!("{out}.qdq_{}", op.to_lowercase());
            self.nodes.push(NodeProto { outputs: vec![mid.clone()], ..node.clone() });
            mid
        };
        let keeps = y == x && clamp == (0, 255) && matches!(op, "MaxPool" | "Flatten" | "Reshape");
        if keeps {
            self.push_identity(&mid, &out);
        } else {
            let m = x.scale / y.scale;
            let rank = if matches!(op, "Flatten") { 2 } else { 4 };
            self.requant_chain(mid, &[m], &[-m * x.zero as f64], y.zero, (clamp.0, clamp.1.max(clamp.0)), rank, &out);
        }
        self.qparams.insert(out, y);
        Ok(())
    }

    /// `y = s_a·(a − z_a) + s_b·(b − z_b)`: each input scaled by an integer, summed, then an
    /// offset and the shift.
    fn add(&mut self, i: usize) -> Result<()> {
        let node = self.model.graph.nodes[i].clone();
        let (a, b) = (self.input_params(&node, 0)?, self.input_params(&node, 1)?);
        let (q_node, y, clamp) = self.closing(i)?;
        let out = self.model.graph.nodes[q_node].outputs[0].clone();
        let (ma, mb) = (a.scale / y.scale, b.scale / y.scale);
        let d = (MULTIPLIER_BITS - 1 - ma.max(mb).log2().floor() as i32).clamp(1, 48);
        let step = (1i64 << d) as f64;
        let (ka, kb) = ((ma * step).round() as i64, (mb * step).round() as i64);
        let offset = ((-(ma * a.zero as f64 + mb * b.zero as f64) * step).round() as i64)
            .saturating_add(y.zero << d)
            .saturating_add(1i64 << (d - 1));
        let ca = self.constant(&out, "scale_a", vec![1], vec![ka]);
        let cb = self.constant(&out, "scale_b", vec![1], vec![kb]);
        let (ta, tb, sum) = (format!("{out}.qdq_a"), format!("{out}.qdq_b"), format!("{out}.qdq_sum"));
        self.op("Mul", vec![node.inputs[0].clone(), ca], ta.clone(), vec![]);
        self.op("Mul", vec![node.inputs[1].clone(), cb], tb.clone(), vec![]);
        self.op("Add", vec![ta, tb], sum.clone(), vec![]);
        let off = self.constant(&out, "offset", vec![1], vec![offset]);
        let div = self.constant(&out, "shift", vec![1], vec![1i64 << d]);
        let (p, q, f) = (format!("{out}.qdq_plus"), format!("{out}.qdq_div"), format!("{out}.qdq_floor"));
        self.op("Add", vec![sum, off], p.clone(), vec![]);
        self.op("Div", vec![p, div], q.clone(), vec![]);
        self.op("Floor", vec![q], f.clone(), vec![]);
        self.clip(f, &out, clamp);
        self.qparams.insert(out, y);
        Ok(())
    }
}

/// The domain of the reference's QuantizeLinear → DequantizeLinear nodes: the importer takes it
/// only from [`reference`], never from a user's file.
pub(super) const REFERENCE_DOMAIN: &str = "frontnet.qdq-reference";

/// The QDQ model as onnxruntime executes it, as a float model: dequantized constants folded to
/// their real values, each activation's QuantizeLinear → DequantizeLinear one `QuantDequant`
/// node (named by the QuantizeLinear's output, as the integer lowering names its tensors).
pub(super) fn reference(model: &ModelProto) -> Result<ModelProto> {
    let g = &model.graph;
    let mut r = Rewriter::new(model, 13);
    for node in &g.nodes {
        match node.op_type.as_str() {
            "DequantizeLinear" if node.inputs.first().is_some_and(|c| r.consts.contains_key(c)) => {
                let c = r.dequantized_constant(node)?;
                let real: Vec<f32> = (0..c.values.len()).map(|k| c.real(k) as f32).collect();
                let out = node.outputs.first().cloned().unwrap_or_default();
                r.inits.push(TensorProto {
                    name: out,
                    dims: c.dims.iter().map(|&d| d as i64).collect(),
                    data_type: 1,
                    raw_data: real.iter().flat_map(|v| v.to_le_bytes()).collect(),
                    ..Default::default()
                });
            }
            "QuantizeLinear" if node.inputs.len() >= 2 && !node.outputs.is_empty() => {
                let q = r.activation_params(node)?;
                let attributes = vec![
                    AttributeProto { name: "scale".into(), value: AttrValue::Float(q.scale as f32) },
                    AttributeProto { name: "zero".into(), value: AttrValue::Int(q.zero) },
                ];
                r.nodes.push(NodeProto {
                    inputs: vec![node.inputs[0].clone()],
                    outputs: vec![node.outputs[0].clone()],
                    name: node.name.clone(),
                    op_type: "QuantDequant".into(),
                    domain: REFERENCE_DOMAIN.into(),
                    attributes,
                });
            }
            "DequantizeLinear" if !node.inputs.is_empty() && !node.outputs.is_empty() => {
                r.push_identity(&node.inputs[0], &node.outputs[0]);
            }
            _ => r.nodes.push(node.clone()),
        }
    }
    let mut out = model.clone();
    out.graph.nodes = r.nodes;
    out.graph.initializers.extend(r.inits);
    Ok(out)
}
