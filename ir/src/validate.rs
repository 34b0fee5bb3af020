//! Graph validation: every tensor defined once, acyclic, constants sound, shapes consistent.

use std::collections::{BTreeMap, BTreeSet};

use crate::error::{IrError, Result};
use crate::graph::Graph;
use crate::shape::infer_node;

/// Checks the whole graph; the first problem found is returned, naming the node or tensor.
pub fn validate(graph: &Graph) -> Result<()> {
    check_tensors(graph)?;
    check_definitions(graph)?;
    let order = graph.topological_order()?;
    for idx in order {
        let node = &graph.nodes[idx];
        check_int8_weights(graph, node)?;
        let inferred = infer_node(graph, node)?;
        for (name, (dtype, shape)) in node.outputs.iter().zip(inferred) {
            let t = graph.tensor(name)?;
            if t.shape != shape || t.dtype != dtype {
                return Err(IrError::node(
                    &node.name,
                    format!(
                        "output '{name}' is declared {} {:?} but the {} computes {dtype} {shape:?}",
                        t.dtype,
                        t.shape,
                        node.op.name()
                    ),
                ));
            }
        }
    }
    Ok(())
}

/// The integer conv and linear layers run on int8 weights (the kernels store them as bytes): a
/// value outside [-128, 127] would be truncated by every deployment while the golden
/// interpreter used it whole.
fn check_int8_weights(graph: &Graph, node: &crate::graph::Node) -> Result<()> {
    if !matches!(node.op, crate::op::Op::QConv { .. } | crate::op::Op::QLinear { .. }) {
        return Ok(());
    }
    let Some(name) = node.inputs.get(1) else { return Ok(()) };
    let Ok(t) = graph.tensor(name) else { return Ok(()) };
    let Some(values) = t.data.as_ref().and_then(|d| d.as_int()) else { return Ok(()) };
    if let Some((i, v)) = values.iter().enumerate().find(|(_, v)| i8::try_from(**v).is_err()) {
        return Err(IrError::node(
            &node.name,
            format!("weight '{name}'[{i}] = {v} is outside int8 [-128, 127], which the integer kernels store"),
        ));
    }
    Ok(())
}

/// The largest tensor a graph may hold (2^31 B): plans address bytes in 32 bits.
pub const MAX_TENSOR_BYTES: u64 = 1 << 31;

fn check_tensors(graph: &Graph) -> Result<()> {
    for (key, t) in &graph.tensors {
        if key != &t.name {
            return Err(IrError::tensor(key, format!("is stored under a different name '{}'", t.name)));
        }
        if key.is_empty() {
            return Err(IrError::Graph("a tensor has an empty name".into()));
        }
        // Sizes are counted in usize and addressed in u32: a shape past 2^31 bytes is refused
        // before anything multiplies it out.
        let bytes = t.shape.iter().try_fold(t.dtype.size_bytes() as u64, |n, &d| n.checked_mul(d as u64));
        if bytes.is_none_or(|b| b > MAX_TENSOR_BYTES) {
            return Err(IrError::tensor(
                key,
                format!("shape {:?} is larger than the {MAX_TENSOR_BYTES} B a tensor may take", t.shape),
            ));
        }
        t.check_data()?;
    }
    Ok(())
}

fn check_definitions(graph: &Graph) -> Result<()> {
    if graph.inputs.is_empty() {
        return Err(IrError::Graph("the graph has no inputs".into()));
    }
    if graph.outputs.is_empty() {
        return Err(IrError::Graph("the graph has no outputs".into()));
    }
    let mut node_names = BTreeSet::new();
    let mut defined: BTreeMap<&str, String> = BTreeMap::new();
    for name in &graph.inputs {
        let t = graph.tensor(name)?;
        if t.is_constant() {
            return Err(IrError::tensor(name, "is a graph input but carries constant data"));
        }
        if defined.insert(name, "the graph input".into()).is_some() {
            return Err(IrError::tensor(name, "is listed twice as a graph input"));
        }
    }
    for node in &graph.nodes {
        if node.name.is_empty() {
            return Err(IrError::Graph(format!("a {} node has an empty name", node.op.name())));
        }
        if !node_names.insert(node.name.as_str()) {
            return Err(IrError::node(&node.name, "node name is used twice"));
        }
        for out in &node.outputs {
            let t = graph
                .tensor(out)
                .map_err(|_| IrError::node(&node.name, format!("output '{out}' is not declared in tensors")))?;
            if t.is_constant() {
                return Err(IrError::node(&node.name, format!("output '{out}' is a constant")));
            }
            if let Some(prev) = defined.insert(out, format!("node '{}'", node.name)) {
                return Err(IrError::node(&node.name, format!("output '{out}' is already defined by {prev}")));
            }
        }
    }
    for node in &graph.nodes {
        for inp in node.inputs.iter().filter(|n| !n.is_empty()) {
            let t = graph.tensor(inp).map_err(|_| {
                IrError::node(&node.name, format!("input '{inp}' is not declared (missing initializer?)"))
            })?;
            if !t.is_constant() && !defined.contains_key(inp.as_str()) {
                return Err(IrError::node(
                    &node.name,
                    format!("input '{inp}' is neither a graph input, a constant nor a node output"),
                ));
            }
        }
    }
    for (k, out) in graph.outputs.iter().enumerate() {
        if graph.outputs[..k].contains(out) {
            return Err(IrError::tensor(out, "is listed twice among the graph outputs"));
        }
        graph.tensor(out)?;
        if !defined.contains_key(out.as_str()) {
            return Err(IrError::tensor(out, "is a graph output but nothing computes it"));
        }
    }
    Ok(())
}
