//! The quantizer: a float graph (Conv/BN/ReLU/pool/Add/Linear, as imported from PyTorch ONNX)
//! plus quantization parameters → an integer-deployable graph with NEMO's semantics.
//!
//! Every ReLU becomes a PACT activation: uint8 at scale `α/255`. A conv (with its bias) and its
//! batch-norm and ReLU become one `QConv` whose κ and λ are NEMO's 12-bit batch-norm integers
//! multiplied by the PACT multiplier `M`, with shift `log2 D` (see [`nemo`]). Max/average
//! pooling keep their input's scale. A residual Add followed by a ReLU becomes a `QAdd` that
//! brings both inputs to the ReLU's scale with the same `M`/`D` rule. The final linear layer
//! gives the int32 accumulator; its float bias is added after dequantization, as NEMO's
//! QExport does.

pub mod calibrate;
pub mod error_table;
pub mod nemo;
pub mod params;

use std::collections::{BTreeMap, BTreeSet};

use frontnet_ir::{DType, Graph, Node, Op, PoolAttrs, Requant, Tensor};

use crate::error::{CompileError, Result};
use nemo::{pact_eps, pact_requantizer, quantize_bn, quantize_weights};
use params::{QuantParams, WeightSpec, module_of};

/// How far the formula's κ/λ may be from NEMO's stored integers (float32 rounding in NEMO's
/// own computation; see the reference data's README).
pub const KAPPA_TOLERANCE: i64 = 1;
pub const LAMBDA_TOLERANCE: i64 = 2;

/// An integer tensor of the quantized graph and the float tensor it approximates.
#[derive(Clone, Debug)]
pub struct Correspondence {
    pub layer: String,
    pub int_tensor: String,
    pub float_tensor: String,
    pub eps: f64,
    /// Added after scaling (the final layer's float bias).
    pub offset: Vec<f64>,
}

/// How the formula's batch-norm integers compare with NEMO's stored ones.
#[derive(Clone, Debug)]
pub struct BnAgreement {
    pub module: String,
    pub kappa_max_diff: i64,
    pub kappa_mismatches: usize,
    pub lambda_max_diff: i64,
}

#[derive(Clone, Debug)]
pub struct Quantized {
    pub graph: Graph,
    pub correspondences: Vec<Correspondence>,
    pub bn_agreement: Vec<BnAgreement>,
}

/// A conv or linear layer's quantized weights and what goes with them.
struct WeightedLayer {
    x: QValue,
    module: String,
    shape: Vec<usize>,
    weights: nemo::QuantizedWeights,
    eps_acc: f32,
    outs: usize,
    bias: Vec<f32>,
}

/// A materialized integer activation and its scale.
#[derive(Clone, Debug)]
struct QValue {
    ir: String,
    eps: f32,
}

struct Quantizer<'a> {
    float: &'a Graph,
    params: &'a QuantParams,
    use_reference_bn: bool,
    consumers: BTreeMap<&'a str, Vec<usize>>,
    absorbed: BTreeSet<usize>,
    values: BTreeMap<String, QValue>,
    out: Graph,
    result: Vec<Correspondence>,
    bn_agreement: Vec<BnAgreement>,
    dequantized: bool,
}

/// Quantizes `float`. With `use_reference_bn`, NEMO's stored batch-norm integers (when the
/// parameters carry them and the formula agrees within tolerance) replace the formula's, for a
/// network bit-exact with NEMO's.
pub fn quantize(float: &Graph, params: &QuantParams, use_reference_bn: bool) -> Result<Quantized> {
    if float.is_integer() {
        return Err(CompileError::Quantize {
            layer: float.name.clone(),
            message: "the model is already integer".into(),
        });
    }
    params.check_against(float)?;
    let mut q = Quantizer {
        float,
        params,
        use_reference_bn,
        consumers: float.consumers(),
        absorbed: BTreeSet::new(),
        values: BTreeMap::new(),
        out: Graph { name: float.name.clone(), metadata: float.metadata.clone(), ..Default::default() },
        result: Vec::new(),
        bn_agreement: Vec::new(),
        dequantized: false,
    };
    q.out.metadata.insert("quantized_from".into(), params.source.clone());
    q.out.metadata.remove("import_notes");
    for name in &float.inputs {
        let t = float.tensor(name)?;
        q.out.add_tensor(Tensor::activation(name, DType::U8, t.shape.clone()));
        q.out.inputs.push(name.clone());
        q.values.insert(name.clone(), QValue { ir: name.clone(), eps: params.input_eps });
    }
    for idx in float.topological_order()? {
        if !q.absorbed.contains(&idx) {
            q.node(idx)?;
        }
    }
    for o in &float.outputs {
        let v = q.values.get(o).cloned().ok_or_else(|| q.err(o, "graph output was not quantized"))?;
        q.out.outputs.push(v.ir);
    }
    q.out.remove_unused_tensors();
    frontnet_ir::validate::validate(&q.out)?;
    Ok(Quantized { graph: q.out, correspondences: q.result, bn_agreement: q.bn_agreement })
}

impl<'a> Quantizer<'a> {
    fn err(&self, layer: &str, message: impl Into<String>) -> CompileError {
        CompileError::Quantize { layer: layer.to_string(), message: message.into() }
    }

    fn node_ref(&self, idx: usize) -> &'a Node {
        &self.float.nodes[idx]
    }

    fn input(&self, node: &Node, k: usize) -> Result<QValue> {
        let name = node.inputs.get(k).ok_or_else(|| self.err(&node.name, format!("missing input #{k}")))?;
        self.values
            .get(name)
            .cloned()
            .ok_or_else(|| self.err(&node.name, format!("input '{name}' has no quantized value")))
    }

    fn floats(&self, node: &Node, k: usize) -> Result<Option<Vec<f32>>> {
        match node.inputs.get(k).filter(|n| !n.is_empty()) {
            None => Ok(None),
            Some(n) => Ok(Some(self.float.tensor(n)?.float_data()?.to_vec())),
        }
    }

    /// The single node reading `node`'s output, if it is one of `ops`.
    fn sole_reader(&self, node: &Node, ops: &[&str]) -> Option<usize> {
        let out = node.outputs.first()?;
        if self.float.outputs.contains(out) {
            return None;
        }
        match self.consumers.get(out.as_str()).map(Vec::as_slice) {
            Some(&[r]) if ops.contains(&self.float.nodes[r].op.name()) => Some(r),
            _ => None,
        }
    }

    fn emit(&mut self, name: &str, op: Op, inputs: Vec<String>, float_out: &str) -> Result<String> {
        let out = self.out.fresh_name(float_out);
        let node = Node { name: name.to_string(), op, inputs, outputs: vec![out.clone()] };
        let (dtype, shape) = frontnet_ir::shape::infer_node(&self.out, &node)?
            .into_iter()
            .next()
            .ok_or_else(|| self.err(name, "no output inferred"))?;
        self.out.add_tensor(Tensor::activation(&out, dtype, shape));
        self.out.nodes.push(node);
        Ok(out)
    }

    fn add_const(&mut self, name: String, dtype: DType, shape: Vec<usize>, data: Vec<i64>) -> String {
        self.out.add_tensor(Tensor::constant_int(&name, dtype, shape, data));
        name
    }

    fn record(&mut self, layer: &str, int_tensor: &str, float_tensor: &str, eps: f32) {
        self.result.push(Correspondence {
            layer: layer.to_string(),
            int_tensor: int_tensor.to_string(),
            float_tensor: float_tensor.to_string(),
            eps: eps as f64,
            offset: vec![],
        });
    }

    fn weight_spec(&self, module: &str, w: &[f32]) -> Result<WeightSpec> {
        if let Some(s) = self.params.weights.get(module) {
            return Ok(s.clone());
        }
        let bits = self.params.default_weight_bits.ok_or_else(|| self.err(module, "no weight parameters"))?;
        // Calibration: the layer's own range.
        let (lo, hi) = w.iter().fold((0.0f32, 0.0f32), |(lo, hi), &x| (lo.min(x), hi.max(x)));
        Ok(WeightSpec { bits, alpha: -lo, beta: hi })
    }

    fn node(&mut self, idx: usize) -> Result<()> {
        let node = self.node_ref(idx);
        match &node.op {
            Op::Conv(_) => self.conv_block(idx),
            Op::Linear => self.linear(idx),
            Op::MaxPool(p) => {
                let x = self.input(node, 0)?;
                let module = module_of(self.float, node);
                let out = self.emit(&module, Op::MaxPool(p.clone()), vec![x.ir], &node.outputs[0])?;
                self.record(&module, &out, &node.outputs[0], x.eps);
                self.values.insert(node.outputs[0].clone(), QValue { ir: out, eps: x.eps });
                Ok(())
            }
            Op::AveragePool { pool, count_include_pad } => self.avg_pool(node, pool.clone(), *count_include_pad),
            Op::GlobalAveragePool => {
                let x = self.input(node, 0)?;
                let s = &self.out.tensor(&x.ir)?.shape;
                let pool = PoolAttrs { kernel: [s[0], s[1]], stride: [1, 1], pads: [0; 4] };
                self.avg_pool(node, pool, false)
            }
            Op::Add => self.add(idx),
            Op::Flatten | Op::Reshape { .. } => {
                let x = self.input(node, 0)?;
                let out = self.emit(&node.name, node.op.clone(), vec![x.ir], &node.outputs[0])?;
                self.values.insert(node.outputs[0].clone(), QValue { ir: out, eps: x.eps });
                Ok(())
            }
            Op::Dropout => {
                let x = self.input(node, 0)?;
                self.values.insert(node.outputs[0].clone(), x);
                Ok(())
            }
            Op::Sigmoid | Op::Softmax | Op::LogSoftmax => {
                let x = self.values.get(&node.inputs[0]).cloned().ok_or_else(|| self.err(&node.name, "input not quantized"))?;
                if !self.dequantized {
                    return Err(self.err(&node.name, "float post-processing is only supported after the final linear layer"));
                }
                let out = self.emit(&node.name, node.op.clone(), vec![x.ir], &node.outputs[0])?;
                self.values.insert(node.outputs[0].clone(), QValue { ir: out, eps: 1.0 });
                Ok(())
            }
            other => Err(self.err(
                &node.name,
                format!(
                    "{} here is not supported by the quantizer: expected Conv → [BatchNormalization] → Relu blocks, pooling, \
                     Add → Relu, Flatten and a final Gemm",
                    other.name()
                ),
            )),
        }
    }

    /// The common part of a conv or linear layer: its input, quantized weights, the
    /// accumulator's scale and the float bias.
    fn weighted_layer(&self, node: &Node) -> Result<WeightedLayer> {
        let x = self.input(node, 0)?;
        let module = module_of(self.float, node);
        let wt = self.float.tensor(&node.inputs[1])?;
        let w = wt.float_data()?;
        let spec = self.weight_spec(&module, w)?;
        let weights = quantize_weights(w, spec.alpha, spec.beta, spec.bits).map_err(|m| self.err(&module, m))?;
        let outs = wt.shape[0];
        let bias = self.floats(node, 2)?.unwrap_or_else(|| vec![0.0; outs]);
        Ok(WeightedLayer { eps_acc: x.eps * weights.eps, x, module, shape: wt.shape.clone(), weights, outs, bias })
    }

    /// Conv → [BatchNormalization] → Relu, as one QConv.
    fn conv_block(&mut self, idx: usize) -> Result<()> {
        let conv = self.node_ref(idx);
        let Op::Conv(attrs) = &conv.op else { return Ok(()) };
        let WeightedLayer { x, module, shape, weights: wq, eps_acc, outs: cout, bias } = self.weighted_layer(conv)?;

        let bn_idx = self.sole_reader(conv, &["BatchNormalization"]);
        let (kappa, lambda, eps_bn, last) = match bn_idx {
            Some(bi) => {
                let bn = self.node_ref(bi);
                let Op::BatchNormalization { epsilon } = bn.op else { unreachable!("checked by sole_reader") };
                let p: Vec<Vec<f32>> =
                    (1..=4).map(|k| self.floats(bn, k).map(Option::unwrap_or_default)).collect::<Result<_>>()?;
                let (gamma, beta, mean, var) = (&p[0], &p[1], &p[2], &p[3]);
                let kr: Vec<f32> = (0..cout).map(|c| gamma[c] / (var[c] + epsilon).sqrt()).collect();
                // The conv bias passes through the batch-norm: λ' = β − κ·μ + κ·b.
                let lr: Vec<f32> = (0..cout).map(|c| beta[c] - kr[c] * mean[c] + kr[c] * bias[c]).collect();
                let bn_module = module_of(self.float, bn);
                let ints = quantize_bn(&kr, &lr, eps_acc).map_err(|m| self.err(&bn_module, m))?;
                let (k, l) = self.reconcile_bn(&bn_module, ints.kappa, ints.lambda)?;
                self.absorbed.insert(bi);
                (k, l, ints.eps_out, bn)
            }
            None => {
                let l: Vec<i64> = bias.iter().map(|b| (b / eps_acc + 0.5).floor() as i64).collect();
                (vec![1; cout], l, eps_acc, conv)
            }
        };
        let relu_idx = self
            .sole_reader(last, &["Relu", "Clip"])
            .ok_or_else(|| self.err(&module, "a convolution must be followed (after its batch-norm) by a ReLU: its PACT clipping gives the uint8 output scale"))?;
        let relu = self.node_ref(relu_idx);
        let act = self.act_spec(relu)?;
        let eps_out = pact_eps(act.alpha, act.bits);
        let r = pact_requantizer(eps_bn, eps_out).map_err(|m| self.err(&module, m))?;
        self.absorbed.insert(relu_idx);

        let base = relu.outputs[0].clone();
        let w_name = self.add_const(format!("{module}.weight"), DType::I8, shape, wq.ints);
        let scaled = |v: &[i64]| v.iter().map(|&a| a * r.mul).collect::<Vec<i64>>();
        let (ks, ls) = (scaled(&kappa), scaled(&lambda));
        let k_name =
            self.add_const(format!("{module}.kappa"), DType::smallest_signed_for(&ks).max(DType::I32), vec![cout], ks);
        let l_name =
            self.add_const(format!("{module}.lambda"), DType::smallest_signed_for(&ls).max(DType::I32), vec![cout], ls);
        let requant = Requant { shift: r.log2_d, min: 0, max: (1 << act.bits) - 1 };
        let op = Op::QConv { conv: attrs.clone(), requant };
        let out = self.emit(&module, op, vec![x.ir, w_name, k_name, l_name], &base)?;
        self.record(&module, &out, &base, eps_out);
        self.values.insert(base, QValue { ir: out, eps: eps_out });
        Ok(())
    }

    /// Uses NEMO's stored integers when asked and consistent; otherwise the formula's.
    fn reconcile_bn(&mut self, module: &str, kappa: Vec<i64>, lambda: Vec<i64>) -> Result<(Vec<i64>, Vec<i64>)> {
        let Some((rk, rl)) = self.params.bn_reference.get(module) else { return Ok((kappa, lambda)) };
        if rk.len() != kappa.len() || rl.len() != lambda.len() {
            return Err(self.err(
                module,
                format!("the QAT file has {} κ values, the model's batch-norm has {}", rk.len(), kappa.len()),
            ));
        }
        let max_diff = |a: &[i64], b: &[i64]| a.iter().zip(b).map(|(x, y)| (x - y).abs()).max().unwrap_or(0);
        let agreement = BnAgreement {
            module: module.to_string(),
            kappa_max_diff: max_diff(&kappa, rk),
            kappa_mismatches: kappa.iter().zip(rk).filter(|(a, b)| a != b).count(),
            lambda_max_diff: max_diff(&lambda, rl),
        };
        if agreement.kappa_max_diff > KAPPA_TOLERANCE || agreement.lambda_max_diff > LAMBDA_TOLERANCE {
            return Err(self.err(
                module,
                format!(
                    "NEMO's stored κ/λ differ from this model's batch-norm by up to {} / {} (more than the ±{KAPPA_TOLERANCE} / \
                     ±{LAMBDA_TOLERANCE} of float32 rounding): the QAT file does not belong to this model",
                    agreement.kappa_max_diff, agreement.lambda_max_diff
                ),
            ));
        }
        self.bn_agreement.push(agreement);
        Ok(if self.use_reference_bn { (rk.clone(), rl.clone()) } else { (kappa, lambda) })
    }

    fn act_spec(&self, relu: &Node) -> Result<params::ActSpec> {
        if let Op::Clip { min, .. } = relu.op
            && min != 0.0
        {
            return Err(self.err(&relu.name, format!("Clip with min {min} is not a ReLU (min must be 0)")));
        }
        let module = module_of(self.float, relu);
        self.params
            .acts
            .get(&module)
            .cloned()
            .ok_or_else(|| self.err(&module, "no activation parameters (alpha) for this ReLU"))
    }

    fn linear(&mut self, idx: usize) -> Result<()> {
        let fc = self.node_ref(idx);
        let WeightedLayer { x, module, shape, weights: wq, eps_acc, outs, bias } = self.weighted_layer(fc)?;
        let w_name = self.add_const(format!("{module}.weight"), DType::I8, shape, wq.ints);
        let float_out = fc.outputs[0].clone();
        if let Some(ri) = self.sole_reader(fc, &["Relu", "Clip"]) {
            // A hidden linear layer: integer bias at the accumulator's scale, then PACT.
            let relu = self.node_ref(ri);
            let act = self.act_spec(relu)?;
            let eps_out = pact_eps(act.alpha, act.bits);
            let r = pact_requantizer(eps_acc, eps_out).map_err(|m| self.err(&module, m))?;
            let b: Vec<i64> = bias.iter().map(|v| (v / eps_acc + 0.5).floor() as i64).collect();
            let b_name =
                self.add_const(format!("{module}.bias"), DType::smallest_signed_for(&b).max(DType::I32), vec![outs], b);
            let acc = self.emit(&module, Op::QLinear { requant: None }, vec![x.ir, w_name, b_name], &float_out)?;
            self.absorbed.insert(ri);
            let relu_out = relu.outputs[0].clone();
            let requant = Requant { shift: r.log2_d, min: 0, max: (1 << act.bits) - 1 };
            let out = self.emit(
                &format!("{module}.requant"),
                Op::QRequant { mul: r.mul, add: 0, requant },
                vec![acc],
                &relu_out,
            )?;
            self.record(&module, &out, &relu_out, eps_out);
            self.values.insert(relu_out, QValue { ir: out, eps: eps_out });
            return Ok(());
        }
        // The final layer: int32 accumulator, float bias after dequantization (NEMO/QExport).
        let acc = self.emit(&module, Op::QLinear { requant: None }, vec![x.ir, w_name], &float_out)?;
        let offset = if bias.iter().all(|&b| b == 0.0) { vec![0.0] } else { bias.clone() };
        let deq = Op::Dequantize { scale: vec![eps_acc], offset };
        let pose = self.emit("dequantize", deq, vec![acc.clone()], &format!("{float_out}_dequantized"))?;
        self.dequantized = true;
        self.result.push(Correspondence {
            layer: module.clone(),
            int_tensor: acc,
            float_tensor: float_out.clone(),
            eps: eps_acc as f64,
            offset: bias.iter().map(|&b| b as f64).collect(),
        });
        self.values.insert(float_out, QValue { ir: pose, eps: 1.0 });
        Ok(())
    }

    fn avg_pool(&mut self, node: &Node, pool: PoolAttrs, count_include_pad: bool) -> Result<()> {
        let x = self.input(node, 0)?;
        let requant = Requant { shift: 0, min: 0, max: 255 };
        let op = Op::QAvgPool { pool, count_include_pad, mul: 1, add: 0, requant };
        let module = module_of(self.float, node);
        let out = self.emit(&module, op, vec![x.ir], &node.outputs[0])?;
        self.record(&module, &out, &node.outputs[0], x.eps);
        self.values.insert(node.outputs[0].clone(), QValue { ir: out, eps: x.eps });
        Ok(())
    }

    /// Add → Relu: both inputs brought to the ReLU's scale, `y = (a·M_a + b·M_b) >> log2 D`.
    fn add(&mut self, idx: usize) -> Result<()> {
        let node = self.node_ref(idx);
        let (a, b) = (self.input(node, 0)?, self.input(node, 1)?);
        let ri = self.sole_reader(node, &["Relu", "Clip"]).ok_or_else(|| {
            self.err(&node.name, "a residual Add must be followed by a ReLU (its PACT clipping gives the output scale)")
        })?;
        let relu = self.node_ref(ri);
        let act = self.act_spec(relu)?;
        let eps_out = pact_eps(act.alpha, act.bits);
        // One D for both inputs, chosen for the finer one so both multipliers keep precision.
        let r = pact_requantizer(a.eps.min(b.eps), eps_out).map_err(|m| self.err(&node.name, m))?;
        let mul = |eps: f32| ((1u32 << r.log2_d) as f32 * eps / eps_out + 0.5).floor() as i64;
        let requant = Requant { shift: r.log2_d, min: 0, max: (1 << act.bits) - 1 };
        self.absorbed.insert(ri);
        let relu_out = relu.outputs[0].clone();
        let op = Op::QAdd { mul_a: mul(a.eps), mul_b: mul(b.eps), requant, saturate: false };
        let module = module_of(self.float, node);
        let out = self.emit(&module, op, vec![a.ir, b.ir], &relu_out)?;
        self.record(&module, &out, &relu_out, eps_out);
        self.values.insert(relu_out, QValue { ir: out, eps: eps_out });
        Ok(())
    }
}
