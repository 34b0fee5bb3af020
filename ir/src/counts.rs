//! MAC and parameter counts per node, as the Frontnet paper counts them.

use std::collections::BTreeSet;

use crate::error::Result;
use crate::graph::{Graph, Node};
use crate::op::Op;
use crate::plan::ModelTotals;

/// What a node costs in arithmetic and storage.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct NodeCounts {
    /// Multiply-accumulates of convolutions and linear layers (pooling, adds: 0).
    pub macs: u64,
    /// Weights and linear biases, in elements (batch-norm and requantization excluded).
    pub params: u64,
    /// Bytes of batch-norm / requantization parameters (κ, λ, BN statistics) as stored.
    pub requant_bytes: u64,
}

pub fn node_counts(graph: &Graph, node: &Node) -> Result<NodeCounts> {
    let elements = |i: usize| -> Result<u64> {
        match node.inputs.get(i) {
            Some(n) if !n.is_empty() => Ok(graph.tensor(n)?.elements() as u64),
            _ => Ok(0),
        }
    };
    let bytes = |i: usize| -> Result<u64> {
        match node.inputs.get(i) {
            Some(n) if !n.is_empty() => Ok(graph.tensor(n)?.size_bytes() as u64),
            _ => Ok(0),
        }
    };
    let out_elements = match node.outputs.first() {
        Some(o) => graph.tensor(o)?.elements() as u64,
        None => 0,
    };
    Ok(match &node.op {
        Op::Conv(_) | Op::QConv { .. } => {
            let w = graph.tensor(&node.inputs[1])?;
            // Each output element takes Kh·Kw·Cin/group MACs.
            let per_output = crate::tensor::element_count(&w.shape[1..]) as u64;
            let bias = if matches!(node.op, Op::Conv(_)) { elements(2)? } else { 0 };
            let requant = if matches!(node.op, Op::QConv { .. }) { bytes(2)? + bytes(3)? } else { 0 };
            NodeCounts {
                macs: out_elements.saturating_mul(per_output),
                params: elements(1)? + bias,
                requant_bytes: requant,
            }
        }
        Op::Linear | Op::QLinear { .. } => {
            NodeCounts { macs: elements(1)?, params: elements(1)? + elements(2)?, requant_bytes: 0 }
        }
        // NEMO keeps the last layer's bias in float, added after dequantization: still a
        // parameter of that layer (unless the layer carries an integer bias of its own).
        Op::Dequantize { offset, .. } if offset.iter().any(|&o| o != 0.0) && !fed_by_biased_linear(graph, node) => {
            NodeCounts { params: offset.len() as u64, ..Default::default() }
        }
        Op::QRequant { .. } => NodeCounts { requant_bytes: bytes(1)? + bytes(2)?, ..Default::default() },
        Op::BatchNormalization { .. } => {
            NodeCounts { requant_bytes: (1..=4).map(bytes).sum::<Result<u64>>()?, ..Default::default() }
        }
        _ => NodeCounts::default(),
    })
}

fn fed_by_biased_linear(graph: &Graph, node: &Node) -> bool {
    let Some(input) = node.inputs.first() else { return false };
    graph.nodes.iter().any(|n| {
        n.outputs.contains(input)
            && matches!(n.op, Op::QLinear { .. })
            && n.inputs.get(2).is_some_and(|b| !b.is_empty())
    })
}

/// Nodes whose output is not a buffer of its own: fused epilogues' producers (a conv whose only
/// reader is its BatchNorm/ReLU), views, and everything from `Dequantize` on (host side).
pub fn unbuffered(graph: &Graph) -> BTreeSet<usize> {
    let consumers = graph.consumers();
    let mut skip = BTreeSet::new();
    let mut host_side: BTreeSet<&str> = BTreeSet::new();
    for (i, node) in graph.nodes.iter().enumerate() {
        let after_dequant =
            matches!(node.op, Op::Dequantize { .. }) || node.inputs.iter().any(|t| host_side.contains(t.as_str()));
        if after_dequant {
            host_side.extend(node.outputs.iter().map(String::as_str));
            skip.insert(i);
            continue;
        }
        let users = consumers.get(node.outputs[0].as_str()).map(Vec::as_slice).unwrap_or(&[]);
        let fused = matches!(users, [u] if matches!(graph.nodes[*u].op, Op::BatchNormalization { .. } | Op::Relu | Op::Clip { .. }))
            && !graph.outputs.contains(&node.outputs[0]);
        if fused || node.op.is_view() {
            skip.insert(i);
        }
    }
    skip
}

/// The model's totals over every node. `memory_bytes` is the Frontnet paper's "straightforward"
/// footprint: the input, every weight and bias, every activation buffer and the output, one byte
/// per element.
pub fn model_totals(graph: &Graph) -> Result<ModelTotals> {
    let skip = unbuffered(graph);
    let mut t =
        ModelTotals { macs: 0, params: 0, memory_bytes: 0, requant_bytes: 0, input_bytes: 0, activation_bytes: 0 };
    for name in &graph.inputs {
        t.input_bytes += graph.tensor(name)?.elements() as u64;
    }
    for idx in graph.topological_order()? {
        let node = &graph.nodes[idx];
        if node.op.is_view() {
            continue;
        }
        let c = node_counts(graph, node)?;
        t.macs += c.macs;
        t.params += c.params;
        t.requant_bytes += c.requant_bytes;
        if !skip.contains(&idx) {
            let out = graph.tensor(&node.outputs[0])?;
            t.activation_bytes += out.size_bytes() as u64;
            t.memory_bytes += out.elements() as u64;
        }
    }
    t.memory_bytes += t.input_bytes + t.params;
    Ok(t)
}
