//! What the plan carries of the graph, lowered once: each layer's operator label and counts,
//! the constants' bytes as stored, and the network's I/O block (input, integer output, its
//! dequantization and the host post-processing). After this nothing reads the graph.

use frontnet_ir::counts::node_counts;
use frontnet_ir::plan::{Dequantize, Head, Io, PostOp};
use frontnet_ir::{Graph, Op, TensorData};

use crate::error::{CompileError, Result};

/// `QConv+MaxPool`: the operators of the nodes a layer runs.
pub(super) fn op_label(graph: &Graph, nodes: &[String]) -> String {
    nodes
        .iter()
        .filter_map(|n| graph.nodes.iter().find(|x| &x.name == n))
        .map(|n| n.op.name())
        .collect::<Vec<_>>()
        .join("+")
}

/// MACs, parameters and requantization bytes of the nodes a layer runs.
pub(super) fn layer_counts(graph: &Graph, nodes: &[String]) -> Result<[u64; 3]> {
    let mut c = [0u64; 3];
    for n in nodes {
        if let Some(node) = graph.nodes.iter().find(|x| &x.name == n) {
            let k = node_counts(graph, node)?;
            c[0] += k.macs;
            c[1] += k.params;
            c[2] += k.requant_bytes;
        }
    }
    Ok(c)
}

/// A constant's values as stored: `elem_bytes` little-endian bytes each.
pub(super) fn constant_bytes(graph: &Graph, tensor: &str, elem_bytes: u32) -> Result<Vec<u8>> {
    let t = graph.tensor(tensor)?;
    let Some(TensorData::Int(v)) = &t.data else {
        return Err(CompileError::Plan { layer: tensor.into(), message: "a constant without integer data".into() });
    };
    Ok(match elem_bytes {
        1 => v.iter().map(|&x| x as u8).collect(),
        4 => v.iter().flat_map(|&x| (x as i32).to_le_bytes()).collect(),
        _ => v.iter().flat_map(|&x| x.to_le_bytes()).collect(),
    })
}

/// The float operations after the output's `Dequantize`, in order.
fn post_ops(graph: &Graph) -> Result<Vec<PostOp>> {
    let Some(mut at) = graph.nodes.iter().find(|n| matches!(n.op, Op::Dequantize { .. })) else {
        return Ok(Vec::new());
    };
    let mut ops = Vec::new();
    while let Some(next) = graph.nodes.iter().find(|n| n.inputs.first() == at.outputs.first()) {
        ops.push(match next.op {
            Op::Sigmoid => PostOp::Sigmoid,
            Op::Softmax => PostOp::Softmax,
            Op::LogSoftmax => PostOp::LogSoftmax,
            ref other => {
                return Err(CompileError::Plan {
                    layer: next.name.clone(),
                    message: format!(
                        "{} after the output's dequantization is not deployed (Sigmoid, Softmax, LogSoftmax are)",
                        other.name()
                    ),
                });
            }
        });
        at = next;
    }
    Ok(ops)
}

/// The network's I/O block; `output` is the tensor the last layer writes.
pub(super) fn io_of(graph: &Graph, output: &str) -> Result<Io> {
    let input_name = graph
        .inputs
        .first()
        .ok_or_else(|| CompileError::Plan { layer: graph.name.clone(), message: "the graph has no input".into() })?;
    // The layers run to the tensor the last one writes: that must be what the graph returns
    // (a graph returning its input, or a tensor beside the chain, is not this network).
    if let Some(declared) = graph.integer_output()
        && declared != output
    {
        return Err(CompileError::Plan {
            layer: graph.name.clone(),
            message: format!(
                "the graph's integer output is '{declared}', but the deployed layers end with '{output}' \
                 (every node must lead to the output)"
            ),
        });
    }
    let (x, y) = (graph.tensor(input_name)?, graph.tensor(output)?);
    let dims = |s: &[usize]| s.iter().map(|&d| d as u32).collect::<Vec<u32>>();
    let dequantize = graph.nodes.iter().find_map(|n| match &n.op {
        Op::Dequantize { scale, offset } => Some(Dequantize { scale: scale.clone(), offset: offset.clone() }),
        _ => None,
    });
    let heads = heads_of(graph, output)?;
    Ok(Io {
        input_name: input_name.clone(),
        input_shape: dims(&x.shape),
        input_dtype: x.dtype,
        input_bytes: x.size_bytes() as u32,
        output_name: output.to_string(),
        output_shape: dims(&y.shape),
        output_dtype: y.dtype,
        output_count: y.elements() as u32,
        dequantize,
        post: if heads.is_empty() { post_ops(graph)? } else { Vec::new() },
        heads,
    })
}

/// The graph's outputs as heads of the integer output `output` when there are several or one is
/// a slice: each `[Dequantize →] [Slice →] (Sigmoid | Softmax | LogSoftmax)*`. None otherwise.
fn heads_of(graph: &Graph, output: &str) -> Result<Vec<Head>> {
    let producers = graph.producers();
    let sliced = graph.nodes.iter().any(|n| matches!(n.op, Op::Slice { .. }));
    if graph.outputs.len() < 2 && !sliced {
        return Ok(Vec::new());
    }
    let count = graph.tensor(output)?.elements();
    if graph.tensor(output)?.shape.len() != 1 {
        return Err(CompileError::Plan {
            layer: graph.name.clone(),
            message: format!("several outputs split the integer output '{output}', which must then be a vector"),
        });
    }
    let mut heads = Vec::new();
    for name in &graph.outputs {
        let (mut post, mut at, mut range) = (Vec::new(), name.as_str(), (0, count));
        // Walking back from the output: post-processing, then at most one slice, then the one
        // dequantization (the plan's), each at most once and in that order.
        let (mut seen_slice, mut seen_dequantize) = (false, false);
        while at != output {
            let Some(&i) = producers.get(at) else { break };
            let node = &graph.nodes[i];
            let first_dequantize = graph.nodes.iter().position(|n| matches!(n.op, Op::Dequantize { .. }));
            match node.op {
                Op::Sigmoid if !seen_slice && !seen_dequantize => post.push(PostOp::Sigmoid),
                Op::Softmax if !seen_slice && !seen_dequantize => post.push(PostOp::Softmax),
                Op::LogSoftmax if !seen_slice && !seen_dequantize => post.push(PostOp::LogSoftmax),
                Op::Slice { start, len } if !seen_slice && !seen_dequantize => {
                    seen_slice = true;
                    range = (start, len);
                }
                Op::Dequantize { .. } if !seen_dequantize && first_dequantize == Some(i) => seen_dequantize = true,
                _ => break,
            }
            at = node.inputs.first().map_or("", String::as_str);
        }
        let dequantized = graph.nodes.iter().any(|n| matches!(n.op, Op::Dequantize { .. }));
        if at != output || dequantized != seen_dequantize {
            return Err(CompileError::Plan {
                layer: name.clone(),
                message: format!(
                    "graph output '{name}' is not the integer output '{output}' dequantized, sliced and post-processed \
                     (Dequantize → Slice → Sigmoid/Softmax/LogSoftmax): only those run after the deployed layers"
                ),
            });
        }
        post.reverse();
        heads.push(Head { name: name.clone(), start: range.0 as u32, count: range.1 as u32, post });
    }
    Ok(heads)
}
