//! MAC and parameter counts per node, as the Frontnet paper counts them.

use crate::error::Result;
use crate::graph::{Graph, Node};
use crate::op::Op;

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
            let per_output: u64 = w.shape[1..].iter().product::<usize>() as u64;
            let bias = if matches!(node.op, Op::Conv(_)) { elements(2)? } else { 0 };
            let requant = if matches!(node.op, Op::QConv { .. }) { bytes(2)? + bytes(3)? } else { 0 };
            NodeCounts { macs: out_elements * per_output, params: elements(1)? + bias, requant_bytes: requant }
        }
        Op::Linear | Op::QLinear { .. } => {
            NodeCounts { macs: elements(1)?, params: elements(1)? + elements(2)?, requant_bytes: 0 }
        }
        // NEMO keeps the last layer's bias in float, added after dequantization: still a
        // parameter of that layer (unless the layer carries an integer bias of its own).
        Op::Dequantize { offset, .. } if offset.iter().any(|&o| o != 0.0) && !fed_by_biased_linear(graph, node) => {
            NodeCounts { params: offset.len() as u64, ..Default::default() }
        }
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
