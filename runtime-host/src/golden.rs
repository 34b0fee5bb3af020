//! The golden interpreter: runs a graph node by node in topological order.

use std::collections::BTreeMap;

use frontnet_ir::{Graph, Node, Op, TensorData};

use crate::activation::{Activation, Values};
use crate::error::{Result, RuntimeError};
use crate::kernels_common::FloatKernels;
use crate::{kernels_float, kernels_int};

/// The value one node produced.
#[derive(Clone, Debug)]
pub struct LayerResult {
    pub node: String,
    pub op: &'static str,
    pub output: String,
    pub value: Activation,
}

/// Everything a run produced, in execution order.
#[derive(Clone, Debug)]
pub struct Trace {
    pub layers: Vec<LayerResult>,
    /// The graph outputs, in the graph's order.
    pub outputs: Vec<Activation>,
    /// The last integer tensor before float post-processing, for integer graphs.
    pub output_int: Option<Activation>,
    /// What the run should tell its user: saturating adds whose clamp changed values.
    pub warnings: Vec<String>,
}

impl Trace {
    /// Layers as DORY numbers them: every node that computes (views such as Flatten skipped),
    /// up to and including the last integer layer for integer graphs.
    pub fn compute_layers(&self) -> impl Iterator<Item = &LayerResult> {
        self.layers.iter().filter(|l| !matches!(l.op, "Flatten" | "Reshape" | "Dropout"))
    }
}

fn constant(graph: &Graph, name: &str) -> Option<Activation> {
    let t = graph.tensors.get(name)?;
    let values = match t.data.as_ref()? {
        TensorData::Float(v) => Values::Float(v.to_vec()),
        TensorData::Int(v) => Values::Int(v.to_vec()),
    };
    Some(Activation { dtype: t.dtype, shape: t.shape.clone(), values })
}

#[derive(Clone, Copy, Debug, Default)]
pub struct RunOptions {
    pub float_kernels: FloatKernels,
}

/// Runs `graph` on `inputs` (one per graph input, in order).
pub fn run(graph: &Graph, inputs: &[Activation]) -> Result<Trace> {
    run_with(graph, inputs, RunOptions::default())
}

/// [`run`] with a choice of float kernels.
pub fn run_with(graph: &Graph, inputs: &[Activation], options: RunOptions) -> Result<Trace> {
    if inputs.len() != graph.inputs.len() {
        return Err(RuntimeError::input(
            "<inputs>",
            format!("the graph takes {} inputs, {} given", graph.inputs.len(), inputs.len()),
        ));
    }
    let mut values: BTreeMap<String, Activation> = BTreeMap::new();
    for (name, value) in graph.inputs.iter().zip(inputs) {
        let t = graph.tensor(name)?;
        if t.shape != value.shape || t.dtype.is_float() != matches!(value.values, Values::Float(_)) {
            return Err(RuntimeError::input(
                name,
                format!("expected {} {:?}, given {} {:?}", t.dtype, t.shape, value.dtype, value.shape),
            ));
        }
        values.insert(name.clone(), Activation { dtype: t.dtype, ..value.clone() });
    }
    let mut layers = Vec::with_capacity(graph.nodes.len());
    let mut warnings = Vec::new();
    for idx in graph.topological_order()? {
        let node = &graph.nodes[idx];
        let ins = node
            .inputs
            .iter()
            .map(|n| {
                if n.is_empty() {
                    return Ok(None);
                }
                values.get(n).cloned().or_else(|| constant(graph, n)).map(Some).ok_or_else(|| {
                    RuntimeError::node(&node.name, format!("input '{n}' has no value (not computed before this node)"))
                })
            })
            .collect::<Result<Vec<Option<Activation>>>>()?;
        let out_name = node.outputs.first().ok_or_else(|| RuntimeError::node(&node.name, "has no output"))?;
        let out_t = graph.tensor(out_name)?;
        let values_out = eval(node, &ins, options)?;
        let changed = kernels_int::saturated(node, &ins)?;
        if changed > 0 {
            warnings.push(format!(
                "layer '{}': the integer Add has no clip after it; saturating to the activations' range (as DORY's \
                 add kernel does) changed {changed} of {} values for this input",
                node.name,
                out_t.elements()
            ));
        }
        // A float overflow (a weight or input beyond f32's range) would print as `null`: name it.
        if let Values::Float(v) = &values_out
            && let Some(i) = v.iter().position(|x| !x.is_finite())
        {
            return Err(RuntimeError::node(
                &node.name,
                format!(
                    "{} computes {} at element {i}: the float arithmetic overflows (a weight or input too large for f32)",
                    node.op.name(),
                    v[i]
                ),
            ));
        }
        let value = Activation { dtype: out_t.dtype, shape: out_t.shape.clone(), values: values_out };
        if value.len() != out_t.elements() {
            return Err(RuntimeError::node(
                &node.name,
                format!("computed {} values, output shape {:?} holds {}", value.len(), out_t.shape, out_t.elements()),
            ));
        }
        layers.push(LayerResult {
            node: node.name.clone(),
            op: node.op.name(),
            output: out_name.clone(),
            value: value.clone(),
        });
        values.insert(out_name.clone(), value);
    }
    let outputs = graph
        .outputs
        .iter()
        .map(|o| values.get(o).cloned().ok_or_else(|| RuntimeError::node(o, "graph output was never computed")))
        .collect::<Result<Vec<_>>>()?;
    let output_int = graph.integer_output().and_then(|n| values.get(n).cloned());
    Ok(Trace { layers, outputs, output_int, warnings })
}

fn eval(node: &Node, ins: &[Option<Activation>], options: RunOptions) -> Result<Values> {
    let x = ins.first().and_then(Option::as_ref).ok_or_else(|| RuntimeError::node(&node.name, "has no first input"))?;
    let is_int = matches!(x.values, Values::Int(_));
    match &node.op {
        op if op.is_integer() || matches!(op, Op::Dequantize { .. }) => kernels_int::eval(node, ins),
        Op::MaxPool(_) | Op::Pad { .. } if is_int => kernels_int::eval(node, ins),
        Op::Flatten | Op::Reshape { .. } | Op::Dropout => Ok(x.values.clone()),
        Op::Slice { start, len } => {
            let last = x.shape.last().copied().unwrap_or(1).max(1);
            Ok(match &x.values {
                Values::Int(v) => Values::Int(slice_rows(v, last, *start, *len)),
                Values::Float(v) => Values::Float(slice_rows(v, last, *start, *len)),
            })
        }
        _ => kernels_float::eval(node, ins, options.float_kernels),
    }
}

/// Elements `start..start + len` of every row of `last` values (fewer where a row is short: the
/// caller's shape check names the mismatch).
fn slice_rows<T: Copy>(v: &[T], last: usize, start: usize, len: usize) -> Vec<T> {
    v.chunks(last).flat_map(|row| row.iter().skip(start).take(len).copied()).collect()
}
