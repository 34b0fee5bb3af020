//! ONNX importer: float models as PyTorch exports them, and NEMO's integer-deployable models
//! (the format DORY consumes). Both become one IR graph in HWC layout.
//!
//! Integer graphs are recognised by dataflow, not node order: after each integer layer
//! (Conv, Gemm, pooling, Add) the importer follows the chain of element-wise ops with constant
//! operands (`Mul`, `Add`, `Cast`, `Div`, `Floor`, `Clip`, in any order NEMO writes them) and
//! folds it into one requantization, see [`chain`].

mod attrs;
mod chain;
pub mod layout;
pub mod proto;
mod qdq;

use std::collections::{BTreeMap, BTreeSet};

use frontnet_ir::{ConvAttrs, DType, Graph, Node, Op, PoolAttrs, Requant, Tensor};

use crate::error::{CompileError, Result};
use proto::{NodeProto, Numbers};

/// How the integer output is turned into float values (`y = int · scale + offset`).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Dequant {
    pub scale: Vec<f32>,
    pub offset: Vec<f32>,
}

#[derive(Clone, Debug, Default)]
pub struct OnnxOptions {
    /// Dequantization of an integer graph's output (e.g. from QExport's `output_dequant.txt`).
    pub dequant: Option<Dequant>,
    /// Drop the integer bias of the final Gemm of an integer graph. NEMO 0.0.7 writes the float
    /// bias rounded to an integer there while QExport adds the float bias after dequantization;
    /// with this option `output_int` is NEMO's pure accumulator.
    pub drop_final_gemm_bias: bool,
}

/// A constant known at import time: initializers, Constant nodes and folded shape arithmetic.
#[derive(Clone, Debug)]
struct Const {
    dims: Vec<usize>,
    nums: Numbers,
}

/// How an ONNX activation maps onto its IR tensor.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Layout {
    /// ONNX `[1, C, H, W]` ↔ IR `[H, W, C]`.
    Spatial,
    /// ONNX `[1, N]` ↔ IR `[N]`.
    Vector,
    /// ONNX `[1, C·H·W]` in CHW order ↔ IR `[H·W·C]` in HWC order.
    FlatChw { c: usize, h: usize, w: usize },
}

#[derive(Clone, Debug)]
struct Value {
    ir: String,
    layout: Layout,
}

/// Part of a `[1, N]` activation along axis 1, cut by ONNX node `node`.
#[derive(Clone, Debug)]
struct Pick {
    src: String,
    start: usize,
    len: usize,
    node: usize,
}

struct Importer<'m> {
    nodes: &'m [NodeProto],
    opset: i64,
    integer: bool,
    opts: &'m OnnxOptions,
    consts: BTreeMap<String, Const>,
    values: BTreeMap<String, Value>,
    consumers: BTreeMap<String, Vec<usize>>,
    absorbed: BTreeSet<usize>,
    /// `Gather`/`Slice`/`Split` outputs of a `[1, N]` activation: (source, start, length). A
    /// full split in order that only the graph outputs read is the source itself; any other
    /// becomes a `Slice` of the dequantized output when something reads it.
    picks: BTreeMap<String, Pick>,
    graph: Graph,
    layer_index: usize,
    /// The integer value dequantized (ONNX name) and its float value: there is one switch.
    dequantized: Option<(String, Value)>,
    notes: Vec<String>,
    /// ONNX graph outputs: a chain never folds past one.
    output_names: BTreeSet<String>,
    /// Reading a QDQ model's float reference (its QuantDequant nodes).
    reference: bool,
}

/// Imports an ONNX model from its bytes.
/// Inputs an operator needs at least (the ONNX operator spec's required ones), for those the
/// importer reads by position.
fn required_inputs(op: &str) -> usize {
    match op {
        "BatchNormalization" => 5,
        "Conv" | "Gemm" | "MatMul" | "Add" | "Mul" | "Div" | "Sub" | "Gather" => 2,
        "Relu" | "Clip" | "Sigmoid" | "Softmax" | "LogSoftmax" | "MaxPool" | "AveragePool" | "GlobalAveragePool"
        | "Flatten" | "Reshape" | "Pad" | "Dropout" | "Identity" | "Squeeze" | "Unsqueeze" | "Shape" | "Cast"
        | "Floor" | "Concat" | "Slice" | "Split" => 1,
        _ => 0,
    }
}

/// A node with fewer inputs than its operator requires (or a required one left empty) is an
/// error naming it, before anything reads them by position.
fn check_arity(node: &NodeProto) -> Result<()> {
    let need = required_inputs(&node.op_type);
    let given = node.inputs.iter().take(need).filter(|n| !n.is_empty()).count();
    if given < need {
        return Err(CompileError::OnnxNode {
            node: node.name.clone(),
            op: node.op_type.clone(),
            message: format!("needs {need} input(s), has {given}"),
        });
    }
    Ok(())
}

pub fn import_onnx(bytes: &[u8], name: &str, opts: &OnnxOptions) -> Result<Graph> {
    let model = proto::parse_model(bytes).map_err(|e| CompileError::Onnx(format!("{e} (is this an ONNX file?)")))?;
    let opset = model.opsets.iter().find(|(d, _)| d.is_empty() || d == "ai.onnx").map_or(1, |(_, v)| *v);
    if qdq::is_qdq(&model) {
        // QDQ form: rewritten into NEMO's integer form, read as such.
        let lowered = qdq::lower(&model, opset)?;
        let opts = OnnxOptions { dequant: lowered.dequant.or_else(|| opts.dequant.clone()), ..opts.clone() };
        let mut graph = import_model(&lowered.model, name, &opts, opset, false)?;
        graph.metadata.insert("importer".into(), "onnx (QDQ, lowered to NEMO's integer form)".into());
        if !lowered.notes.is_empty() {
            let notes = graph.metadata.get("import_notes").map(|n| format!("; {n}")).unwrap_or_default();
            graph.metadata.insert("import_notes".into(), format!("{}{notes}", lowered.notes.join("; ")));
        }
        return Ok(graph);
    }
    import_model(&model, name, opts, opset, false)
}

/// A QDQ model as onnxruntime executes it (float ops between QuantizeLinear → DequantizeLinear,
/// rounding half to even): the float graph its integer lowering is compared with. None for a
/// model that is not in QDQ form.
pub fn import_qdq_reference(bytes: &[u8], name: &str) -> Result<Option<Graph>> {
    let model = proto::parse_model(bytes).map_err(|e| CompileError::Onnx(format!("{e} (is this an ONNX file?)")))?;
    if !qdq::is_qdq(&model) {
        return Ok(None);
    }
    let opset = model.opsets.iter().find(|(d, _)| d.is_empty() || d == "ai.onnx").map_or(1, |(_, v)| *v);
    let reference = qdq::reference(&model)?;
    import_model(&reference, name, &OnnxOptions::default(), opset, true).map(Some)
}

/// `reference`: the graph is [`qdq::reference`]'s, whose QuantDequant nodes only it may hold.
fn import_model(
    model: &proto::ModelProto,
    name: &str,
    opts: &OnnxOptions,
    opset: i64,
    reference: bool,
) -> Result<Graph> {
    let g = &model.graph;
    if g.nodes.is_empty() {
        return Err(CompileError::Onnx("the graph has no nodes".into()));
    }
    let mut imp = Importer {
        nodes: &g.nodes,
        opset,
        integer: false,
        opts,
        consts: BTreeMap::new(),
        values: BTreeMap::new(),
        consumers: BTreeMap::new(),
        absorbed: BTreeSet::new(),
        picks: BTreeMap::new(),
        graph: Graph { name: name.to_string(), ..Default::default() },
        layer_index: 0,
        dequantized: None,
        notes: Vec::new(),
        output_names: g.outputs.iter().map(|o| o.name.clone()).collect(),
        reference,
    };
    for init in &g.initializers {
        let nums = init.numbers().map_err(|e| CompileError::Onnx(e.to_string()))?;
        imp.consts.insert(init.name.clone(), Const { dims: init.dims.iter().map(|&d| d as usize).collect(), nums });
    }
    for (i, node) in g.nodes.iter().enumerate() {
        check_arity(node)?;
        for inp in &node.inputs {
            imp.consumers.entry(inp.clone()).or_default().push(i);
        }
        if node.op_type == "Constant" {
            imp.constant_node(i)?;
        }
    }
    imp.integer = imp.detect_integer()?;
    let inputs: Vec<_> = g.inputs.iter().filter(|v| !imp.consts.contains_key(&v.name)).collect();
    if inputs.len() != 1 {
        return Err(CompileError::Onnx(format!(
            "expected exactly one graph input (the image), found {}",
            inputs.len()
        )));
    }
    imp.graph_input(inputs[0])?;
    for i in 0..g.nodes.len() {
        if !imp.absorbed.contains(&i) {
            imp.node(i)?;
        }
    }
    let outputs: Vec<String> = g.outputs.iter().map(|o| o.name.clone()).collect();
    imp.graph_outputs(&outputs)?;
    imp.finish(&model.producer_name)
}

impl<'m> Importer<'m> {
    // ---- helpers ---------------------------------------------------------------------------

    fn label(&self, i: usize) -> String {
        let n = &self.nodes[i];
        if n.name.is_empty() {
            format!("#{i} (output '{}')", n.outputs.first().map_or("", String::as_str))
        } else {
            format!("'{}'", n.name)
        }
    }

    fn err(&self, i: usize, message: impl Into<String>) -> CompileError {
        CompileError::OnnxNode { node: self.label(i), op: self.nodes[i].op_type.clone(), message: message.into() }
    }

    fn attr<T>(&self, i: usize, r: std::result::Result<T, String>) -> Result<T> {
        r.map_err(|m| self.err(i, m))
    }

    fn value(&self, i: usize, name: &str) -> Result<Value> {
        if let Some(v) = self.values.get(name) {
            return Ok(v.clone());
        }
        if self.consts.contains_key(name) {
            return Err(self.err(i, format!("input '{name}' is a constant where an activation is expected")));
        }
        Err(self.err(
            i,
            format!("input '{name}' is not defined before this node (missing initializer, unsorted graph or a cycle)"),
        ))
    }

    fn constant(&self, i: usize, name: &str) -> Result<&Const> {
        self.consts.get(name).ok_or_else(|| {
            if self.values.contains_key(name) {
                self.err(i, format!("input '{name}' must be a constant (initializer), it is an activation"))
            } else {
                self.err(i, format!("input '{name}' is missing: no initializer or Constant defines it"))
            }
        })
    }

    fn input_name(&self, i: usize, k: usize) -> Option<&'m str> {
        self.nodes[i].inputs.get(k).map(String::as_str).filter(|s| !s.is_empty())
    }

    fn ir_shape(&self, v: &Value) -> Vec<usize> {
        self.graph.tensors.get(&v.ir).map(|t| t.shape.clone()).unwrap_or_default()
    }

    /// The ONNX (NCHW) dims of an activation.
    fn onnx_dims(&self, v: &Value) -> Vec<usize> {
        let s = self.ir_shape(v);
        match (v.layout, s.as_slice()) {
            (Layout::Spatial, &[h, w, c]) => vec![1, c, h, w],
            _ => vec![1, frontnet_ir::tensor::element_count(&s)],
        }
    }

    fn single_output(&self, i: usize) -> Result<&'m str> {
        match self.nodes[i].outputs.as_slice() {
            [o] => Ok(o),
            [o, ..] if matches!(self.nodes[i].op_type.as_str(), "Dropout" | "MaxPool" | "BatchNormalization") => Ok(o),
            _ => Err(self.err(i, "expected exactly one output")),
        }
    }

    /// A fresh IR node name: the ONNX name when it has one, else `layer{N}_{Op}`.
    fn node_name(&mut self, i: usize, op: &Op) -> String {
        let onnx = &self.nodes[i].name;
        let name = if !onnx.is_empty() && !self.graph.nodes.iter().any(|n| &n.name == onnx) {
            onnx.clone()
        } else {
            format!("layer{}_{}", self.layer_index, op.name())
        };
        if !op.is_view() {
            self.layer_index += 1;
        }
        name
    }

    /// Adds an IR node and its output activation (shape filled in by inference right away).
    fn emit(&mut self, i: usize, op: Op, inputs: Vec<String>, onnx_out: &str, layout: Layout) -> Result<Value> {
        let name = self.node_name(i, &op);
        let out = self.graph.fresh_name(onnx_out);
        let node = Node { name, op, inputs, outputs: vec![out.clone()] };
        let inferred = frontnet_ir::shape::infer_node(&self.graph, &node).map_err(|e| self.err(i, e.to_string()))?;
        let (dtype, shape) = inferred.into_iter().next().ok_or_else(|| self.err(i, "no output inferred"))?;
        self.graph.add_tensor(Tensor::activation(&out, dtype, shape));
        self.graph.nodes.push(node);
        let v = Value { ir: out, layout };
        self.values.insert(onnx_out.to_string(), v.clone());
        Ok(v)
    }

    /// Adds a constant tensor to the IR (once per name).
    fn add_const(&mut self, name: &str, tensor: Tensor) -> String {
        if !self.graph.tensors.contains_key(name) {
            self.graph.add_tensor(Tensor { name: name.to_string(), ..tensor });
        }
        name.to_string()
    }

    // ---- set-up ----------------------------------------------------------------------------

    fn constant_node(&mut self, i: usize) -> Result<()> {
        let node = &self.nodes[i];
        let out = self.single_output(i)?.to_string();
        let c = match attrs::find(node, "value") {
            Some(proto::AttrValue::Tensor(t)) => Const {
                dims: t.dims.iter().map(|&d| d as usize).collect(),
                nums: t.numbers().map_err(|e| self.err(i, e.to_string()))?,
            },
            Some(proto::AttrValue::Float(f)) => Const { dims: vec![], nums: Numbers::Float(vec![*f as f64]) },
            Some(proto::AttrValue::Int(v)) => Const { dims: vec![], nums: Numbers::Int(vec![*v]) },
            Some(proto::AttrValue::Ints(v)) => Const { dims: vec![v.len()], nums: Numbers::Int(v.clone()) },
            Some(proto::AttrValue::Floats(v)) => {
                Const { dims: vec![v.len()], nums: Numbers::Float(v.iter().map(|&x| x as f64).collect()) }
            }
            _ => return Err(self.err(i, "Constant without a supported 'value' attribute")),
        };
        self.consts.insert(out, c);
        self.absorbed.insert(i);
        Ok(())
    }

    /// Integer-deployable (NEMO) when no BatchNormalization is left and every conv/linear weight
    /// holds integers.
    /// Whether the graph is integer-deployable (NEMO's integer export: every Conv/Gemm/MatMul
    /// weight an integer, no batch-norm). Integer chains (`Floor`, `Cast`) around a weight that
    /// is not an integer are an error naming that weight.
    fn detect_integer(&self) -> Result<bool> {
        let mut weights = 0;
        let mut fractional = None;
        for (i, node) in self.nodes.iter().enumerate() {
            match node.op_type.as_str() {
                "BatchNormalization" => return Ok(false),
                "Conv" | "Gemm" | "MatMul" => {
                    let Some((name, c)) = node.inputs.get(1).and_then(|w| self.consts.get(w).map(|c| (w, c))) else {
                        continue;
                    };
                    weights += 1;
                    let values = c.nums.to_f64();
                    if let Some(k) = values.iter().position(|v| v.fract() != 0.0) {
                        fractional.get_or_insert((i, name.clone(), k, values[k]));
                    }
                }
                _ => {}
            }
        }
        let chains = self.nodes.iter().any(|n| matches!(n.op_type.as_str(), "Floor" | "Cast"));
        match fractional {
            Some((i, name, k, v)) if chains => Err(self.err(
                i,
                format!(
                    "weight initializer '{name}' element {k} = {v} is not an integer, in a graph with NEMO's integer \
                     requantization chains (Floor/Cast): an integer-deployable export has integer weights"
                ),
            )),
            Some(_) => Ok(false),
            None => Ok(weights > 0),
        }
    }

    fn graph_input(&mut self, v: &proto::ValueInfoProto) -> Result<()> {
        let dims: Vec<usize> = v.dims.iter().map(|d| d.unwrap_or(1).max(1) as usize).collect();
        let (shape, layout) = match dims.as_slice() {
            &[1, c, h, w] => (vec![h, w, c], Layout::Spatial),
            // A 1-D signal [1, C, L] runs as an image of one row.
            &[1, c, l] => (vec![1, l, c], Layout::Spatial),
            &[1, n] => (vec![n], Layout::Vector),
            other => {
                return Err(CompileError::Onnx(format!(
                    "graph input '{}' has dims {other:?}: expected [1, C, H, W], [1, C, L] or [1, N] (batch 1)",
                    v.name
                )));
            }
        };
        let dtype = if self.integer { DType::U8 } else { DType::F32 };
        self.graph.add_tensor(Tensor::activation(&v.name, dtype, shape));
        self.graph.inputs.push(v.name.clone());
        self.values.insert(v.name.clone(), Value { ir: v.name.clone(), layout });
        Ok(())
    }

    // ---- per node --------------------------------------------------------------------------

    fn node(&mut self, i: usize) -> Result<()> {
        let node = &self.nodes[i];
        let op = node.op_type.as_str();
        if self.reference && node.domain == qdq::REFERENCE_DOMAIN && op == "QuantDequant" {
            let x = self.value(i, &node.inputs[0])?;
            let scale = self.attr(i, attrs::float(node, "scale"))?.unwrap_or(1.0);
            let zero = self.attr(i, attrs::int(node, "zero"))?.unwrap_or(0);
            let out = self.single_output(i)?;
            let layout = x.layout;
            self.emit(i, Op::QuantDequant { scale, zero }, vec![x.ir], out, layout)?;
            return Ok(());
        }
        if !node.domain.is_empty() && node.domain != "ai.onnx" {
            return Err(self
                .err(i, format!("operator domain '{}' is not supported (only the default ONNX domain)", node.domain)));
        }
        // Shape arithmetic on constants folds away (old PyTorch flatten: Shape→Gather→Unsqueeze→Concat→Reshape).
        let all_const = !node.inputs.is_empty()
            && node.inputs.iter().filter(|n| !n.is_empty()).all(|n| self.consts.contains_key(n));
        if op == "Shape"
            || (all_const
                && matches!(op, "Gather" | "Unsqueeze" | "Squeeze" | "Concat" | "Cast" | "Identity" | "Floor"))
        {
            return self.fold_constant(i);
        }
        match op {
            "Conv" => self.conv(i),
            "Gemm" | "MatMul" => self.linear(i),
            "MaxPool" | "AveragePool" | "GlobalAveragePool" => self.pool(i),
            "Add" => self.add(i),
            "Mul" if self.integer => self.integer_mul(i),
            "BatchNormalization" => self.batch_norm(i),
            "Relu" | "Sigmoid" | "Softmax" | "LogSoftmax" | "Clip" => self.elementwise(i),
            "Flatten" | "Reshape" => self.flatten(i),
            "Pad" => self.pad(i),
            "Dropout" | "Identity" => {
                let x = self.value(i, &node.inputs[0])?;
                let out = self.single_output(i)?;
                if op == "Dropout" {
                    let layout = x.layout;
                    self.emit(i, Op::Dropout, vec![x.ir], out, layout)?;
                } else {
                    self.values.insert(out.to_string(), x);
                }
                Ok(())
            }
            "Gather" => self.gather_activation(i),
            "Slice" => self.slice_activation(i),
            "Split" => self.split_activation(i),
            "Unsqueeze" | "Squeeze" => {
                let src = &node.inputs[0];
                match self.picks.get(src).cloned() {
                    Some(pick) => {
                        self.picks.insert(self.single_output(i)?.to_string(), pick);
                        Ok(())
                    }
                    None => Err(self.err(i, "Unsqueeze/Squeeze of an activation is only supported on the final output split")),
                }
            }
            "Cast" | "Floor" | "Div" if self.integer => self.standalone_requant(i),
            other => Err(self.err(
                i,
                format!(
                    "operator '{other}' is not supported{} (supported: Conv, BatchNormalization, Relu, Clip, MaxPool, AveragePool, \
                     GlobalAveragePool, Add, Gemm, MatMul, Flatten, Reshape, Pad, Dropout, Sigmoid, Softmax, LogSoftmax, and NEMO's \
                     integer chains)",
                    if self.integer { " in an integer-deployable graph" } else { " in a float graph" }
                ),
            )),
        }
    }

    fn fold_constant(&mut self, i: usize) -> Result<()> {
        let node = &self.nodes[i];
        let out = self.single_output(i)?.to_string();
        let c = match node.op_type.as_str() {
            "Shape" => {
                let x = self.value(i, &node.inputs[0])?;
                let dims = self.onnx_dims(&x);
                Const { dims: vec![dims.len()], nums: Numbers::Int(dims.iter().map(|&d| d as i64).collect()) }
            }
            "Identity" | "Cast" | "Floor" => {
                let mut c = self.constant(i, &node.inputs[0])?.clone();
                let to_int = node.op_type == "Floor"
                    || (node.op_type == "Cast"
                        && !matches!(self.attr(i, attrs::int(node, "to"))?, Some(1) | Some(10) | Some(11)));
                if to_int {
                    c.nums = Numbers::Int(
                        c.nums
                            .to_f64()
                            .iter()
                            .map(|&v| if node.op_type == "Floor" { v.floor() } else { v.trunc() } as i64)
                            .collect(),
                    );
                }
                c
            }
            "Gather" => {
                let data = self.constant(i, &node.inputs[0])?.clone();
                let idx = self.constant(i, &node.inputs[1])?.clone();
                if data.dims.len() != 1 {
                    return Err(self.err(
                        i,
                        format!("Gather on a constant of rank {} is not supported (rank 1 only)", data.dims.len()),
                    ));
                }
                let vals = data.nums.to_f64();
                let picked = idx
                    .nums
                    .to_f64()
                    .iter()
                    .map(|&k| {
                        let k = if k < 0.0 { k + vals.len() as f64 } else { k } as usize;
                        vals.get(k)
                            .copied()
                            .ok_or_else(|| self.err(i, format!("index {k} out of range {}", vals.len())))
                    })
                    .collect::<Result<Vec<f64>>>()?;
                Const { dims: idx.dims.clone(), nums: numbers_like(&data.nums, picked) }
            }
            "Unsqueeze" | "Squeeze" => {
                let c = self.constant(i, &node.inputs[0])?.clone();
                let n = c.nums.len();
                let dims = if node.op_type == "Unsqueeze" {
                    if c.dims.is_empty() { vec![1] } else { c.dims.clone() }
                } else {
                    vec![n]
                };
                let dims = if node.op_type == "Unsqueeze" && c.dims.is_empty() {
                    dims
                } else if n == 1 {
                    vec![1]
                } else {
                    dims
                };
                Const { dims, nums: c.nums }
            }
            "Concat" => {
                let mut all = Vec::new();
                let mut int = true;
                for name in node.inputs.iter().filter(|n| !n.is_empty()) {
                    let c = self.constant(i, name)?;
                    if c.dims.len() > 1 {
                        return Err(self.err(i, "Concat of constants is only supported for 1-D shape vectors"));
                    }
                    int &= matches!(c.nums, Numbers::Int(_));
                    all.extend(c.nums.to_f64());
                }
                let nums =
                    if int { Numbers::Int(all.iter().map(|&v| v as i64).collect()) } else { Numbers::Float(all) };
                Const { dims: vec![nums.len()], nums }
            }
            other => return Err(self.err(i, format!("cannot fold constant '{other}'"))),
        };
        self.consts.insert(out, c);
        Ok(())
    }

    fn conv_attrs(&self, i: usize, w_dims: &[usize]) -> Result<ConvAttrs> {
        let node = &self.nodes[i];
        let kernel = match self.attr(i, attrs::ints(node, "kernel_shape"))? {
            Some(_) => self.attr(i, attrs::pair(node, "kernel_shape", 1))?,
            None => [w_dims[2], w_dims[3]],
        };
        let group = self.attr(i, attrs::int(node, "group"))?.unwrap_or(1);
        if group < 1 {
            return Err(self.err(i, format!("group {group} must be positive")));
        }
        Ok(ConvAttrs {
            kernel,
            stride: self.attr(i, attrs::pair(node, "strides", 1))?,
            pads: self.attr(i, attrs::pads(node))?,
            dilation: self.attr(i, attrs::pair(node, "dilations", 1))?,
            group: group as usize,
        })
    }

    fn conv(&mut self, i: usize) -> Result<()> {
        let node = &self.nodes[i];
        let x = self.value(i, &node.inputs[0])?;
        if x.layout != Layout::Spatial {
            return Err(self.err(i, "Conv input must be a [1, C, H, W] activation"));
        }
        let w_name = self.input_name(i, 1).ok_or_else(|| self.err(i, "missing weight input"))?;
        let mut w = self.constant(i, w_name)?.clone();
        // A 1-D conv's [O, I, K] weights are a 2-D conv's of one row.
        if let &[o, ci, k] = w.dims.as_slice() {
            w.dims = vec![o, ci, 1, k];
        }
        let &[o, ci, kh, kw] = w.dims.as_slice() else {
            return Err(self.err(
                i,
                format!(
                    "weight '{w_name}' has dims {:?}: only 1-D and 2-D convolutions ([O, I, K], [O, I, Kh, Kw]) are supported",
                    w.dims
                ),
            ));
        };
        let attrs = self.conv_attrs(i, &w.dims)?;
        let bias = self.input_name(i, 2).map(|b| self.constant(i, b).cloned()).transpose()?;
        let out = self.single_output(i)?;
        if !self.integer {
            let wt = self.add_const(
                w_name,
                Tensor::constant_f32(
                    w_name,
                    vec![o, kh, kw, ci],
                    layout::oihw_to_ohwi(&to_f32(&w.nums), [o, ci, kh, kw]),
                ),
            );
            let mut inputs = vec![x.ir, wt];
            if let (Some(b), Some(bn)) = (bias, self.input_name(i, 2)) {
                inputs.push(self.add_const(bn, Tensor::constant_f32(bn, vec![o], to_f32(&b.nums))));
            }
            self.emit(i, Op::Conv(attrs), inputs, out, Layout::Spatial)?;
            return Ok(());
        }
        let w_int = integers(&w.nums).map_err(|m| self.err(i, format!("weight '{w_name}': {m}")))?;
        let wt = self.add_const(
            w_name,
            Tensor::constant_int(
                w_name,
                DType::smallest_signed_for(&w_int),
                vec![o, kh, kw, ci],
                layout::oihw_to_ohwi(&w_int, [o, ci, kh, kw]),
            ),
        );
        let chain = self.fold_chain(out, o)?;
        if !chain.is_requant() {
            return Err(self
                .err(i, "integer Conv must be followed by a requantization chain (Mul/Add → Div → Clip), found none"));
        }
        let bias_int = bias.map(|b| integers(&b.nums)).transpose().map_err(|m| self.err(i, format!("bias: {m}")))?;
        let (kappa, lambda) = chain.per_channel_affine(o, bias_int.as_deref()).map_err(|m| self.err(i, m))?;
        let base = self.nodes[i].name.clone();
        let base = if base.is_empty() { format!("layer{}_QConv", self.layer_index) } else { base };
        let k = self.add_const(
            &format!("{base}.kappa"),
            Tensor::constant_int("", DType::smallest_signed_for(&kappa).max(DType::I32), vec![o], kappa),
        );
        let l = self.add_const(
            &format!("{base}.lambda"),
            Tensor::constant_int("", DType::smallest_signed_for(&lambda).max(DType::I32), vec![o], lambda),
        );
        let requant = chain.requant();
        self.absorb(&chain);
        let end = chain.end.clone();
        self.emit(i, Op::QConv { conv: attrs, requant }, vec![x.ir, wt, k, l], &end, Layout::Spatial)?;
        Ok(())
    }

    fn linear(&mut self, i: usize) -> Result<()> {
        let node = &self.nodes[i];
        let x = self.value(i, &node.inputs[0])?;
        let w_name = self.input_name(i, 1).ok_or_else(|| self.err(i, "missing weight input"))?;
        let w = self.constant(i, w_name)?.clone();
        let &[r, c] = w.dims.as_slice() else {
            return Err(self.err(i, format!("weight '{w_name}' has dims {:?}, expected a matrix", w.dims)));
        };
        let (outs, ins, wv) = if node.op_type == "Gemm" {
            if self.attr(i, attrs::int(node, "transA"))?.unwrap_or(0) != 0 {
                return Err(self.err(i, "transA = 1 is not supported"));
            }
            for (a, default) in [("alpha", 1.0), ("beta", 1.0)] {
                let v = self.attr(i, attrs::float(node, a))?.unwrap_or(default);
                if v != 1.0 {
                    return Err(self.err(i, format!("{a} = {v} is not supported (only 1.0)")));
                }
            }
            if self.attr(i, attrs::int(node, "transB"))?.unwrap_or(0) != 0 {
                (r, c, w.nums.to_f64())
            } else {
                (c, r, layout::transpose(&w.nums.to_f64(), r, c))
            }
        } else {
            (c, r, layout::transpose(&w.nums.to_f64(), r, c))
        };
        let x_elems = frontnet_ir::tensor::element_count(&self.ir_shape(&x));
        if ins != x_elems {
            return Err(self.err(i, format!("weight '{w_name}' takes {ins} inputs, the input has {x_elems} elements")));
        }
        let wv = match x.layout {
            Layout::FlatChw { c, h, w } => layout::chw_columns_to_hwc(&wv, outs, [c, h, w]),
            Layout::Spatial if self.ir_shape(&x)[..2] != [1, 1] => {
                return Err(self.err(i, "Gemm/MatMul on a spatial activation needs a Flatten before it"));
            }
            _ => wv,
        };
        let bias_name = self.input_name(i, 2);
        let bias = bias_name.map(|b| self.constant(i, b).cloned()).transpose()?;
        if let Some(b) = &bias
            && b.nums.len() != outs
        {
            return Err(
                self.err(i, format!("bias has {} values, expected {outs} (per-output bias only)", b.nums.len()))
            );
        }
        let out = self.single_output(i)?;
        let w_ir = w_name.to_string();
        if !self.integer {
            let wt = self
                .add_const(&w_ir, Tensor::constant_f32("", vec![outs, ins], wv.iter().map(|&v| v as f32).collect()));
            let mut inputs = vec![x.ir, wt];
            if let (Some(b), Some(bn)) = (bias, bias_name) {
                inputs.push(self.add_const(bn, Tensor::constant_f32("", vec![outs], to_f32(&b.nums))));
            }
            self.emit(i, Op::Linear, inputs, out, Layout::Vector)?;
            return Ok(());
        }
        let w_int = integers(&Numbers::Float(wv)).map_err(|m| self.err(i, format!("weight '{w_name}': {m}")))?;
        let wt =
            self.add_const(&w_ir, Tensor::constant_int("", DType::smallest_signed_for(&w_int), vec![outs, ins], w_int));
        let mut inputs = vec![x.ir, wt];
        if let (Some(b), Some(bn)) = (bias, bias_name) {
            let b_int = integers(&b.nums).map_err(|m| self.err(i, format!("bias '{bn}': {m}")))?;
            let is_final = self.is_final_integer_layer(out);
            if self.opts.drop_final_gemm_bias && is_final {
                self.notes.push(format!("dropped the rounded integer bias {b_int:?} of the final Gemm (NEMO's float bias goes to dequantization)"));
            } else {
                inputs.push(self.add_const(
                    bn,
                    Tensor::constant_int("", DType::smallest_signed_for(&b_int).max(DType::I32), vec![outs], b_int),
                ));
            }
        }
        let acc = self.emit(i, Op::QLinear { requant: None }, inputs, out, Layout::Vector)?;
        self.requant_after(i, out, acc, outs)
    }

    /// Whether nothing but float post-processing and the output split follow this tensor.
    fn is_final_integer_layer(&self, onnx_out: &str) -> bool {
        let mut frontier = vec![onnx_out.to_string()];
        // A malformed graph may feed a node its own output: visit each value once.
        let mut seen = BTreeSet::new();
        while let Some(t) = frontier.pop() {
            if !seen.insert(t.clone()) {
                continue;
            }
            for &c in self.consumers.get(&t).map(Vec::as_slice).unwrap_or(&[]) {
                let n = &self.nodes[c];
                if !matches!(
                    n.op_type.as_str(),
                    "Gather"
                        | "Slice"
                        | "Split"
                        | "Unsqueeze"
                        | "Squeeze"
                        | "Sigmoid"
                        | "Softmax"
                        | "LogSoftmax"
                        | "Identity"
                        | "Dropout"
                        | "Flatten"
                        | "Reshape"
                        | "Concat"
                ) {
                    return false;
                }
                frontier.extend(n.outputs.iter().cloned());
            }
        }
        true
    }

    /// After an integer layer without its own requantization (Gemm, pooling): fold a following
    /// chain into a `QRequant` node, if there is one.
    fn requant_after(&mut self, i: usize, onnx_out: &str, v: Value, channels: usize) -> Result<()> {
        let chain = self.fold_chain(onnx_out, channels)?;
        if !chain.is_requant() {
            return Ok(());
        }
        self.requant_chain(i, chain, v, channels)
    }

    /// The `QRequant` of a folded chain on value `v` (none for Cast/Floor alone).
    fn requant_chain(&mut self, i: usize, chain: chain::Chain, v: Value, channels: usize) -> Result<()> {
        if chain.is_identity() {
            self.absorb(&chain);
            self.values.insert(chain.end.clone(), v);
            return Ok(());
        }
        let mut requant = chain.requant();
        self.absorb(&chain);
        let end = chain.end.clone();
        let layout = v.layout;
        let op_inputs = match chain.scalar_affine() {
            Ok((mul, add)) => {
                if chain.clip.is_none() {
                    requant = self.bounded(requant, &[(v.ir.clone(), mul)], add);
                }
                (Op::QRequant { mul, add, requant }, vec![v.ir])
            }
            // Per-channel (a batch-norm after a linear layer): κ and λ as tensors.
            Err(_) => {
                let (kappa, lambda) = chain.per_channel_affine(channels, None).map_err(|m| self.err(i, m))?;
                let base = format!("{}.requant", v.ir);
                let k = self.add_const(
                    &format!("{base}.kappa"),
                    Tensor::constant_int("", DType::smallest_signed_for(&kappa).max(DType::I32), vec![channels], kappa),
                );
                let l = self.add_const(
                    &format!("{base}.lambda"),
                    Tensor::constant_int(
                        "",
                        DType::smallest_signed_for(&lambda).max(DType::I32),
                        vec![channels],
                        lambda,
                    ),
                );
                (Op::QRequant { mul: 1, add: 0, requant }, vec![v.ir, k, l])
            }
        };
        self.emit(i, op_inputs.0, op_inputs.1, &end, layout)?;
        Ok(())
    }

    fn pool(&mut self, i: usize) -> Result<()> {
        let node = &self.nodes[i];
        let x = self.value(i, &node.inputs[0])?;
        if x.layout != Layout::Spatial {
            return Err(self.err(i, "pooling input must be a [1, C, H, W] activation"));
        }
        let [h, w, c] =
            <[usize; 3]>::try_from(self.ir_shape(&x)).map_err(|_| self.err(i, "input must be [1, C, H, W]"))?;
        let out = self.single_output(i)?;
        let (pool, count_include_pad) = if node.op_type == "GlobalAveragePool" {
            (PoolAttrs { kernel: [h, w], stride: [1, 1], pads: [0; 4] }, false)
        } else {
            if self.attr(i, attrs::int(node, "ceil_mode"))?.unwrap_or(0) != 0 {
                return Err(self.err(i, "ceil_mode = 1 is not supported"));
            }
            if self.attr(i, attrs::pair(node, "dilations", 1))? != [1, 1] {
                return Err(self.err(i, "dilated pooling is not supported"));
            }
            let pool = PoolAttrs {
                kernel: self.attr(i, attrs::pair(node, "kernel_shape", 0))?,
                stride: self.attr(i, attrs::pair(node, "strides", 1))?,
                pads: self.attr(i, attrs::pads(node))?,
            };
            if pool.kernel.contains(&0) {
                return Err(self.err(i, "missing kernel_shape"));
            }
            (pool, self.attr(i, attrs::int(node, "count_include_pad"))?.unwrap_or(0) != 0)
        };
        let op = match node.op_type.as_str() {
            "MaxPool" => Op::MaxPool(pool),
            "GlobalAveragePool" if !self.integer => Op::GlobalAveragePool,
            _ if !self.integer => Op::AveragePool { pool, count_include_pad },
            _ => return self.integer_avg_pool(i, x, pool, count_include_pad, c),
        };
        let v = self.emit(i, op, vec![x.ir], out, Layout::Spatial)?;
        if self.integer {
            self.requant_after(i, out, v, c)?;
        }
        Ok(())
    }

    /// Integer average pooling. `AveragePool → Mul(M) → Div(D) → Clip` folds into one
    /// `QAvgPool` computing `floor(Σx·M / n) >> log2 D`, which equals ONNX's
    /// `floor(mean·M / D)` exactly. When the mean is floored first (`AveragePool → Floor → …`)
    /// the pool floors and the rest becomes a separate requantization, as the ONNX says.
    fn integer_avg_pool(
        &mut self,
        i: usize,
        x: Value,
        pool: PoolAttrs,
        count_include_pad: bool,
        c: usize,
    ) -> Result<()> {
        let out = self.single_output(i)?;
        let floors_first = self.consumers.get(out).is_some_and(
            |u| matches!(u.as_slice(), [n] if matches!(self.nodes[*n].op_type.as_str(), "Floor" | "Cast")),
        );
        let in_range = self.graph.tensors.get(&x.ir).and_then(|t| t.dtype.int_range()).unwrap_or((0, 255));
        let plain = Requant { shift: 0, min: in_range.0, max: in_range.1 };
        let chain = if floors_first { None } else { Some(self.fold_chain(out, c)?).filter(|ch| ch.is_requant()) };
        let Some(chain) = chain else {
            let op = Op::QAvgPool { pool, count_include_pad, mul: 1, add: 0, requant: plain };
            let v = self.emit(i, op, vec![x.ir], out, Layout::Spatial)?;
            return self.requant_after(i, out, v, c);
        };
        let (mul, add) = chain.scalar_affine().map_err(|m| self.err(i, m))?;
        let requant =
            if chain.clip.is_some() { chain.requant() } else { Requant { shift: chain.shift.unwrap_or(0), ..plain } };
        self.absorb(&chain);
        let end = chain.end.clone();
        self.emit(i, Op::QAvgPool { pool, count_include_pad, mul, add, requant }, vec![x.ir], &end, Layout::Spatial)?;
        Ok(())
    }

    /// In integer graphs a `Mul` by a constant is either part of a chain (absorbed earlier) or
    /// scales one input of an integer Add (absorbed by [`Self::add`]).
    fn integer_mul(&mut self, i: usize) -> Result<()> {
        if self.add_input_scale(i).is_some() {
            return Ok(()); // the Add that reads it folds it
        }
        self.standalone_requant(i)
    }

    /// A requantization chain starting at node `i` itself, on an integer activation whose own
    /// layer's chain has closed (a batch-norm after a conv's clip or after a pool, the second
    /// stage after a residual add, a rescaling before a linear layer): found by dataflow, one
    /// `QRequant`.
    fn standalone_requant(&mut self, i: usize) -> Result<()> {
        let node = &self.nodes[i];
        let not_a_chain = |me: &Self| {
            me.err(
                i,
                "is not part of a requantization chain this importer recognises: expected it after an integer \
                 Conv/Gemm/pool/Add or on an integer activation (Mul(κ) → Add(λ) → Cast → Mul(M) → Div(2^d) → Cast → Clip)",
            )
        };
        let data: Vec<&String> =
            node.inputs.iter().filter(|n| !n.is_empty() && !self.consts.contains_key(*n)).collect();
        let [data] = data.as_slice() else { return Err(not_a_chain(self)) };
        let data = (*data).clone();
        let Some(v) = self.values.get(&data).cloned() else { return Err(not_a_chain(self)) };
        if self.graph.tensors.get(&v.ir).is_none_or(|t| t.dtype.is_float()) {
            return Err(not_a_chain(self));
        }
        let channels = self.ir_shape(&v).last().copied().unwrap_or(1);
        let chain = self.fold_chain_at(&data, channels, Some(i))?;
        if !chain.is_requant() {
            return Err(not_a_chain(self));
        }
        self.requant_chain(i, chain, v, channels)
    }

    /// If node `i` is `Mul(activation, scalar constant)` feeding only an Add of two activations:
    /// the activation and the scale.
    fn add_input_scale(&self, i: usize) -> Option<(String, i64)> {
        let node = &self.nodes[i];
        if node.op_type != "Mul" || node.inputs.len() != 2 {
            return None;
        }
        let (act, k) = if self.consts.contains_key(&node.inputs[1]) {
            (&node.inputs[0], &node.inputs[1])
        } else {
            (&node.inputs[1], &node.inputs[0])
        };
        let c = self.consts.get(k)?;
        let vals = c.nums.to_f64();
        if vals.len() != 1 || vals[0].fract() != 0.0 || self.consts.contains_key(act) {
            return None;
        }
        let users = self.consumers.get(node.outputs.first()?)?;
        let [user] = users.as_slice() else {
            return None;
        };
        let add = &self.nodes[*user];
        let both_activations = add.op_type == "Add" && add.inputs.iter().all(|n| !self.consts.contains_key(n));
        both_activations.then(|| (act.clone(), vals[0] as i64))
    }

    fn add(&mut self, i: usize) -> Result<()> {
        let node = &self.nodes[i];
        let constant_operand = node.inputs.iter().any(|n| self.consts.contains_key(n));
        if node.inputs.len() == 2 && constant_operand && self.integer {
            return self.standalone_requant(i);
        }
        if node.inputs.len() != 2 || constant_operand {
            return Err(self.err(i, "Add with a constant operand is only supported inside a requantization chain (after an integer layer) or as a conv/linear bias"));
        }
        let out = self.single_output(i)?;
        if !self.integer {
            let a = self.value(i, &node.inputs[0])?;
            let b = self.value(i, &node.inputs[1])?;
            let layout = a.layout;
            self.emit(i, Op::Add, vec![a.ir, b.ir], out, layout)?;
            return Ok(());
        }
        // Resolve each operand through an optional Mul(activation, scalar).
        let mut operands = Vec::new();
        for name in &node.inputs {
            let producer = self.nodes.iter().position(|n| n.outputs.iter().any(|o| o == name));
            let (act, mul) = match producer.and_then(|p| self.add_input_scale(p)) {
                Some((act, k)) => (act, k),
                None => (name.clone(), 1),
            };
            operands.push((self.value(i, &act)?, mul));
        }
        let channels = self.ir_shape(&operands[0].0).last().copied().unwrap_or(1);
        let chain = self.fold_chain(out, channels)?;
        let (cmul, cadd) = if chain.is_requant() { chain.scalar_affine().map_err(|m| self.err(i, m))? } else { (1, 0) };
        // With no requantization after it (NEMO's residual add feeding a conv), the sum
        // saturates to the activations' uint8 range, as DORY's add kernel computes it.
        let saturate = !chain.is_requant();
        let (a, b) = (operands[0].clone(), operands[1].clone());
        let requant = match (saturate, chain.clip) {
            (true, _) => Requant { shift: 0, min: 0, max: 255 },
            // A shift with no clip (a first stage before a second requantization): the clamp is
            // the sum's own range, so it changes nothing and the tensor gets its true width.
            (false, None) => {
                self.bounded(chain.requant(), &[(a.0.ir.clone(), a.1 * cmul), (b.0.ir.clone(), b.1 * cmul)], 0)
            }
            (false, Some(_)) => chain.requant(),
        };
        self.absorb(&chain);
        let end = if chain.is_requant() { chain.end.clone() } else { out.to_string() };
        let layout = a.0.layout;
        if cadd != 0 {
            // An offset before the shift (zero points): the sum exactly, then a second stage
            // adding the offset and shifting (the add kernel's two stages).
            let terms = [(a.0.ir.clone(), a.1 * cmul), (b.0.ir.clone(), b.1 * cmul)];
            let sum = self.bounded(Requant { shift: 0, min: i32::MIN as i64, max: i32::MAX as i64 }, &terms, 0);
            let op = Op::QAdd { mul_a: a.1 * cmul, mul_b: b.1 * cmul, requant: sum, saturate: false };
            let mid = format!("{end}.sum");
            let v = self.emit(i, op, vec![a.0.ir, b.0.ir], &mid, layout)?;
            self.emit(i, Op::QRequant { mul: 1, add: cadd, requant }, vec![v.ir], &end, layout)?;
            return Ok(());
        }
        let op = Op::QAdd { mul_a: a.1 * cmul, mul_b: b.1 * cmul, requant, saturate };
        self.emit(i, op, vec![a.0.ir, b.0.ir], &end, layout)?;
        Ok(())
    }

    /// `requant` with its clamp narrowed to the range `(Σ x·mul + add) >> shift` takes when
    /// each `x` stays in its tensor's integer range (a clamp that can change nothing).
    fn bounded(&self, requant: Requant, terms: &[(String, i64)], add: i64) -> Requant {
        let mut lo = i128::from(add);
        let mut hi = lo;
        for (tensor, mul) in terms {
            let Some((x_lo, x_hi)) = self.graph.tensors.get(tensor).and_then(|t| t.dtype.int_range()) else {
                return requant;
            };
            let ends = [i128::from(x_lo) * i128::from(*mul), i128::from(x_hi) * i128::from(*mul)];
            lo += ends[0].min(ends[1]);
            hi += ends[0].max(ends[1]);
        }
        let (lo, hi) = (lo >> requant.shift, hi >> requant.shift);
        let clamp = |v: i128| i64::try_from(v.clamp(requant.min.into(), requant.max.into())).unwrap_or(requant.max);
        Requant { min: clamp(lo), max: clamp(hi), ..requant }
    }

    fn batch_norm(&mut self, i: usize) -> Result<()> {
        let node = &self.nodes[i];
        let x = self.value(i, &node.inputs[0])?;
        let c = *self.ir_shape(&x).last().unwrap_or(&0);
        let mut inputs = vec![x.ir.clone()];
        for k in 1..=4 {
            let n = self.input_name(i, k).ok_or_else(|| self.err(i, format!("missing input #{k}")))?;
            let cst = self.constant(i, n)?.clone();
            if cst.nums.len() != c {
                return Err(
                    self.err(i, format!("parameter '{n}' has {} values, the input has {c} channels", cst.nums.len()))
                );
            }
            inputs.push(self.add_const(n, Tensor::constant_f32("", vec![c], to_f32(&cst.nums))));
        }
        let epsilon = self.attr(i, attrs::float(node, "epsilon"))?.unwrap_or(1e-5);
        let out = self.single_output(i)?;
        self.emit(i, Op::BatchNormalization { epsilon }, inputs, out, x.layout)?;
        Ok(())
    }

    fn elementwise(&mut self, i: usize) -> Result<()> {
        let node = &self.nodes[i];
        let mut x = self.activation(i, &node.inputs[0])?;
        let node = &self.nodes[i];
        let out = self.single_output(i)?;
        let is_int = self.graph.tensors.get(&x.ir).is_some_and(|t| !t.dtype.is_float());
        let op = match node.op_type.as_str() {
            "Relu" => Op::Relu,
            "Sigmoid" => Op::Sigmoid,
            "Softmax" | "LogSoftmax" => {
                let rank = self.onnx_dims(&x).len() as i64;
                let default = if self.opset >= 13 { -1 } else { 1 };
                let axis = self.attr(i, attrs::int(node, "axis"))?.unwrap_or(default);
                if axis != -1 && axis != rank - 1 {
                    return Err(self.err(i, format!("axis {axis} is not supported (only the last axis)")));
                }
                if node.op_type == "Softmax" { Op::Softmax } else { Op::LogSoftmax }
            }
            _ => {
                let (min, max) = self.clip_bounds(i)?;
                if min.is_nan() || max.is_nan() {
                    return Err(self.err(i, format!("Clip bounds [{min}, {max}]: a bound is NaN")));
                }
                // An infinite bound is no bound: the largest float, which model.json can hold.
                let bound = |v: f64| (v as f32).clamp(f32::MIN, f32::MAX);
                Op::Clip { min: bound(min), max: bound(max) }
            }
        };
        if is_int {
            if !matches!(op, Op::Sigmoid | Op::Softmax | Op::LogSoftmax) {
                return self.standalone_requant(i);
            }
            x = self.dequantize(i, x)?;
        }
        self.emit(i, op, vec![x.ir], out, x.layout)?;
        Ok(())
    }

    /// Clip bounds from attributes (opset < 11) or inputs.
    fn clip_bounds(&self, i: usize) -> Result<(f64, f64)> {
        let node = &self.nodes[i];
        if self.opset < 11 {
            let min = self.attr(i, attrs::float(node, "min"))?.map_or(f64::NEG_INFINITY, |v| v as f64);
            let max = self.attr(i, attrs::float(node, "max"))?.map_or(f64::INFINITY, |v| v as f64);
            return Ok((min, max));
        }
        let bound = |k: usize, default: f64| -> Result<f64> {
            match self.input_name(i, k) {
                None => Ok(default),
                Some(n) => self
                    .constant(i, n)?
                    .nums
                    .to_f64()
                    .first()
                    .copied()
                    .ok_or_else(|| self.err(i, format!("clip bound '{n}' is empty"))),
            }
        };
        Ok((bound(1, f64::NEG_INFINITY)?, bound(2, f64::INFINITY)?))
    }

    /// Inserts the Dequantize node between the integer network and float post-processing.
    fn dequantize(&mut self, i: usize, x: Value) -> Result<Value> {
        match &self.dequantized {
            Some((ir, v)) if *ir == x.ir => return Ok(v.clone()),
            Some(_) => return Err(self.err(i, "a second switch from integer to float values is not supported")),
            None => {}
        }
        let source = x.ir.clone();
        let d = self.opts.dequant.clone().unwrap_or(Dequant { scale: vec![1.0], offset: vec![0.0] });
        let name = self.graph.fresh_name(&format!("{}_dequantized", x.ir));
        let layout = x.layout;
        let node = Node {
            name: format!("dequantize_{}", x.ir),
            op: Op::Dequantize { scale: d.scale, offset: d.offset },
            inputs: vec![x.ir],
            outputs: vec![name.clone()],
        };
        let inferred = frontnet_ir::shape::infer_node(&self.graph, &node).map_err(|e| self.err(i, e.to_string()))?;
        let (dtype, shape) = inferred.into_iter().next().ok_or_else(|| self.err(i, "no output inferred"))?;
        self.graph.add_tensor(Tensor::activation(&name, dtype, shape));
        self.graph.nodes.push(node);
        let v = Value { ir: name, layout };
        self.dequantized = Some((source, v.clone()));
        Ok(v)
    }

    fn flatten(&mut self, i: usize) -> Result<()> {
        let node = &self.nodes[i];
        let x = self.value(i, &node.inputs[0])?;
        let out = self.single_output(i)?;
        let dims = self.onnx_dims(&x);
        if node.op_type == "Flatten" {
            let axis = self.attr(i, attrs::int(node, "axis"))?.unwrap_or(1);
            if axis != 1 {
                return Err(self.err(i, format!("axis {axis} is not supported (only 1: keep the batch)")));
            }
        } else {
            let shape_name = self.input_name(i, 1).ok_or_else(|| self.err(i, "missing shape input"))?;
            let target = self.constant(i, shape_name)?.nums.to_f64();
            let n = frontnet_ir::tensor::element_count(&dims);
            // [1, -1], [1, n], [-1, n], [0, -1] (0 keeps the batch) or [n], [-1]: a flatten.
            let whole = |v: f64| v == -1.0 || v == n as f64;
            let ok = match target.as_slice() {
                [b, r] => ((*b == 1.0 || *b == 0.0) && whole(*r)) || (*b == -1.0 && *r == n as f64),
                [r] => whole(*r),
                _ => false,
            };
            if !ok {
                return Err(self.err(
                    i,
                    format!(
                        "Reshape to {} is not supported: only flattening to [1, -1] / [1, {n}]",
                        short_list(&target)
                    ),
                ));
            }
        }
        let layout = match (x.layout, dims.as_slice()) {
            (Layout::Spatial, &[_, c, h, w]) if h * w > 1 && c > 1 => Layout::FlatChw { c, h, w },
            _ => Layout::Vector,
        };
        self.emit(i, Op::Flatten, vec![x.ir], out, layout)?;
        Ok(())
    }

    fn pad(&mut self, i: usize) -> Result<()> {
        let node = &self.nodes[i];
        let x = self.value(i, &node.inputs[0])?;
        let mode = self.attr(i, attrs::string(node, "mode"))?.unwrap_or_else(|| "constant".into());
        if mode != "constant" {
            return Err(self.err(i, format!("pad mode '{mode}' is not supported (constant only)")));
        }
        let (pads, value) = if self.opset < 11 {
            let pads = self.attr(i, attrs::ints(node, "pads"))?.ok_or_else(|| self.err(i, "missing pads"))?;
            (pads, self.attr(i, attrs::float(node, "value"))?.unwrap_or(0.0) as f64)
        } else {
            let p = self.input_name(i, 1).ok_or_else(|| self.err(i, "missing pads input"))?;
            let pads: Vec<i64> = self.constant(i, p)?.nums.to_f64().iter().map(|&v| v as i64).collect();
            let value = match self.input_name(i, 2) {
                Some(v) => self.constant(i, v)?.nums.to_f64().first().copied().unwrap_or(0.0),
                None => 0.0,
            };
            (pads, value)
        };
        // 4-D pads: [n_b, c_b, h_b, w_b, n_e, c_e, h_e, w_e].
        let &[nb, cb, hb, wb, ne, ce, he, we] = pads.as_slice() else {
            return Err(self.err(i, format!("pads {pads:?}: expected 8 values for a [1, C, H, W] tensor")));
        };
        if nb != 0 || cb != 0 || ne != 0 || ce != 0 || [hb, wb, he, we].iter().any(|&p| p < 0) {
            return Err(self.err(i, format!("pads {pads:?}: only non-negative spatial padding is supported")));
        }
        let out = self.single_output(i)?;
        let op = Op::Pad { pads: [hb as usize, wb as usize, he as usize, we as usize], value: value as f32 };
        self.emit(i, op, vec![x.ir], out, Layout::Spatial)?;
        Ok(())
    }

    /// The number of elements of the `[1, N]` activation a Gather/Slice/Split of node `i` cuts
    /// along `axis`.
    fn cut_source(&self, i: usize, axis: i64) -> Result<usize> {
        let node = &self.nodes[i];
        let x = self.value(i, &node.inputs[0])?;
        if x.layout != Layout::Vector || !(axis == 1 || axis == -1) {
            return Err(self.err(
                i,
                format!(
                    "{} on an activation is only supported along axis 1 of a [1, N] output (output heads), not axis \
                     {axis} of {:?}",
                    node.op_type,
                    self.onnx_dims(&x)
                ),
            ));
        }
        Ok(frontnet_ir::tensor::element_count(&self.ir_shape(&x)))
    }

    /// An index or bound along an axis of `n`: negative counts from the end; bounds clamp.
    fn along(v: f64, n: usize) -> usize {
        let v = if v < 0.0 { v + n as f64 } else { v };
        v.clamp(0.0, n as f64) as usize
    }

    /// A constant input's values (`k`-th input, opset ≥ 10 style) or an ints attribute.
    fn list(&self, i: usize, k: usize, attr: &str) -> Result<Option<Vec<f64>>> {
        if let Some(name) = self.input_name(i, k) {
            return Ok(Some(self.constant(i, name)?.nums.to_f64()));
        }
        Ok(self.attr(i, attrs::ints(&self.nodes[i], attr))?.map(|v| v.iter().map(|&a| a as f64).collect()))
    }

    fn pick(&mut self, i: usize, out: &str, start: usize, len: usize) {
        let src = self.nodes[i].inputs[0].clone();
        self.picks.insert(out.to_string(), Pick { src, start, len, node: i });
    }

    fn gather_activation(&mut self, i: usize) -> Result<()> {
        let axis = self.attr(i, attrs::int(&self.nodes[i], "axis"))?.unwrap_or(0);
        let n = self.cut_source(i, axis)?;
        let idx = self.list(i, 1, "")?.unwrap_or_default();
        let [k] = idx.as_slice() else {
            return Err(self.err(i, format!("Gather of {} indices: one index per output head is supported", idx.len())));
        };
        if *k < -(n as f64) || *k >= n as f64 || k.fract() != 0.0 {
            return Err(self.err(i, format!("index {k} is outside the {n} elements")));
        }
        let out = self.single_output(i)?;
        self.pick(i, out, Self::along(*k, n), 1);
        Ok(())
    }

    fn slice_activation(&mut self, i: usize) -> Result<()> {
        let axes = self.list(i, 3, "axes")?.unwrap_or_else(|| vec![0.0]);
        let [axis] = axes.as_slice() else {
            return Err(self.err(i, format!("Slice along axes {axes:?}: one axis (1) is supported")));
        };
        let n = self.cut_source(i, *axis as i64)?;
        let (starts, ends, steps) = (self.list(i, 1, "starts")?, self.list(i, 2, "ends")?, self.list(i, 4, "steps")?);
        let (Some([start]), Some([end])) = (starts.as_deref(), ends.as_deref()) else {
            return Err(self.err(i, "Slice of an output needs one start and one end (along axis 1)"));
        };
        if steps.as_deref().is_some_and(|s| s != [1.0]) {
            return Err(self.err(i, format!("steps {steps:?}: only step 1 is supported")));
        }
        let (start, end) = (Self::along(*start, n), Self::along(*end, n));
        if end <= start {
            return Err(self.err(i, format!("elements {start}..{end} of {n}: an empty slice")));
        }
        let out = self.single_output(i)?;
        self.pick(i, out, start, end - start);
        Ok(())
    }

    fn split_activation(&mut self, i: usize) -> Result<()> {
        let axis = self.attr(i, attrs::int(&self.nodes[i], "axis"))?.unwrap_or(0);
        let n = self.cut_source(i, axis)?;
        let outputs = self.nodes[i].outputs.clone();
        let sizes: Vec<usize> = match self.list(i, 1, "split")? {
            Some(v) => v.iter().map(|&v| v.max(0.0) as usize).collect(),
            // Equal parts, the last one smaller (opset 18's num_outputs rule).
            None => {
                let part = n.div_ceil(outputs.len().max(1));
                (0..outputs.len()).map(|k| part.min(n.saturating_sub(k * part))).collect()
            }
        };
        if sizes.len() != outputs.len() || sizes.iter().sum::<usize>() != n || sizes.contains(&0) {
            return Err(self.err(i, format!("split sizes {sizes:?} for {} outputs of {n} elements", outputs.len())));
        }
        let mut start = 0;
        for (out, len) in outputs.iter().zip(sizes) {
            self.pick(i, out, start, len);
            start += len;
        }
        Ok(())
    }

    /// An activation, or a pick materialized as a `Slice` of the dequantized output.
    fn activation(&mut self, i: usize, name: &str) -> Result<Value> {
        let Some(Pick { src, start, len, node: cut }) = self.picks.get(name).cloned() else {
            return self.value(i, name);
        };
        let mut v = self.value(cut, &src)?;
        if self.graph.tensors.get(&v.ir).is_some_and(|t| !t.dtype.is_float()) {
            v = self.dequantize(cut, v)?;
        }
        // The Gather, Slice or Split node names the slice.
        let op = Op::Slice { start, len };
        let node_name = self.node_name(cut, &op);
        let out = self.graph.fresh_name(name);
        let node = Node { name: node_name, op, inputs: vec![v.ir], outputs: vec![out.clone()] };
        let inferred = frontnet_ir::shape::infer_node(&self.graph, &node).map_err(|e| self.err(i, e.to_string()))?;
        let (dtype, shape) = inferred.into_iter().next().ok_or_else(|| self.err(i, "no output inferred"))?;
        self.graph.add_tensor(Tensor::activation(&out, dtype, shape));
        self.graph.nodes.push(node);
        let v = Value { ir: out, layout: Layout::Vector };
        self.values.insert(name.to_string(), v.clone());
        self.picks.remove(name);
        Ok(v)
    }

    fn graph_outputs(&mut self, outputs: &[String]) -> Result<()> {
        // Outputs that split one activation whole and in order, read by nothing else, are that
        // activation (e.g. a pose [1, 4] returned as x, y, z, phi).
        let picks: Vec<Option<&Pick>> = outputs.iter().map(|o| self.picks.get(o)).collect();
        let whole = picks.iter().all(Option::is_some) && !picks.is_empty() && {
            let src = picks[0].map(|p| p.src.clone()).unwrap_or_default();
            let n = self.values.get(&src).map(|v| frontnet_ir::tensor::element_count(&self.ir_shape(v)));
            let mut at = 0;
            let in_order = picks.iter().flatten().all(|p| {
                let ok = p.src == src && p.start == at;
                at += p.len;
                ok
            });
            in_order && Some(at) == n
        };
        let mut result = Vec::new();
        if whole {
            let src = picks[0].map(|p| p.src.clone()).unwrap_or_default();
            result.push(
                self.values
                    .get(&src)
                    .cloned()
                    .ok_or_else(|| CompileError::Onnx(format!("split source '{src}' is not an activation")))?,
            );
        } else {
            let last = self.nodes.len().saturating_sub(1);
            for o in outputs {
                if self.values.contains_key(o) || self.picks.contains_key(o) {
                    result.push(self.activation(last, o)?);
                } else {
                    return Err(CompileError::Onnx(format!(
                        "graph output '{o}' is not computed by any supported node"
                    )));
                }
            }
        }
        for mut v in result {
            let is_int = self.graph.tensors.get(&v.ir).is_some_and(|t| !t.dtype.is_float());
            if is_int {
                let last = self.nodes.len() - 1;
                v = self.dequantize(last, v)?;
            }
            if self.graph.outputs.contains(&v.ir) {
                return Err(CompileError::Onnx(format!("graph output '{}' is listed twice", v.ir)));
            }
            self.graph.outputs.push(v.ir);
        }
        Ok(())
    }

    fn finish(mut self, producer: &str) -> Result<Graph> {
        let g = &mut self.graph;
        g.metadata.insert(
            "importer".into(),
            if self.integer { "onnx (NEMO integer-deployable)" } else { "onnx (float)" }.into(),
        );
        g.metadata.insert("onnx_producer".into(), producer.into());
        g.metadata.insert("onnx_opset".into(), self.opset.to_string());
        if self.integer && self.opts.dequant.is_none() {
            self.notes.push("no dequantization given (--dequant): the float output equals the integer output".into());
        }
        if !self.notes.is_empty() {
            g.metadata.insert("import_notes".into(), self.notes.join("; "));
        }
        g.remove_unused_tensors();
        frontnet_ir::validate::validate(g)?;
        Ok(self.graph)
    }
}

/// A value list for an error message: whole when short, else its start and its length (a
/// malformed model's shape input may be a whole tensor).
fn short_list(v: &[f64]) -> String {
    match v.len() {
        0..=8 => format!("{v:?}"),
        len => format!("{:?} … ({len} values)", &v[..8]),
    }
}

fn to_f32(n: &Numbers) -> Vec<f32> {
    n.to_f64().iter().map(|&v| v as f32).collect()
}

fn numbers_like(template: &Numbers, values: Vec<f64>) -> Numbers {
    match template {
        Numbers::Int(_) => Numbers::Int(values.iter().map(|&v| v as i64).collect()),
        Numbers::Float(_) => Numbers::Float(values),
    }
}

/// Integer values of a tensor that holds integers (as NEMO's float tensors do).
fn integers(n: &Numbers) -> std::result::Result<Vec<i64>, String> {
    match n {
        Numbers::Int(v) => Ok(v.clone()),
        Numbers::Float(v) => v
            .iter()
            .enumerate()
            .map(|(k, &x)| {
                if x.fract() == 0.0 && x.abs() < 9.0e15 {
                    Ok(x as i64)
                } else {
                    Err(format!(
                        "element {k} = {x} is not an integer (expected integer values in an integer-deployable graph)"
                    ))
                }
            })
            .collect(),
    }
}

#[cfg(test)]
mod message_tests {
    use super::short_list;

    #[test]
    fn long_lists_are_cut_in_messages() {
        assert_eq!(short_list(&[1.0, -1.0]), "[1.0, -1.0]");
        let long: Vec<f64> = (0..100_000).map(f64::from).collect();
        let m = short_list(&long);
        assert!(m.len() < 80 && m.contains("(100000 values)"), "{m}");
    }
}
