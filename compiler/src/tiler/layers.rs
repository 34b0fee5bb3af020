//! From an integer graph to the list of deployable layers: convolutions with their fused
//! max-pool (default policy), pooling, adds, linear layers with their fused requantization.
//! Views (Flatten, Reshape, Dropout) alias their input's buffer; `Dequantize` and float
//! post-processing run on the host after the plan.

use std::collections::BTreeMap;

use frontnet_ir::plan::{AddKernel, Affine, AvgPoolKernel, ConvKernel, Kernel, LayerOutput, LinearKernel, PoolWindow};
use frontnet_ir::{ConvAttrs, DType, Graph, Node, Op, PoolAttrs, Requant};

use crate::error::{CompileError, Result};

/// A deployable layer and the geometry the tiler needs.
#[derive(Clone, Debug)]
pub(super) struct LayerSpec {
    pub name: String,
    /// The graph nodes the layer runs, in order (a conv and its fused pool, ...).
    pub nodes: Vec<String>,
    /// The lowered kernel: every attribute the backends and the executor read.
    pub kernel: Kernel,
    /// Activation tensors read (after resolving views) and written.
    pub inputs: Vec<String>,
    pub output: String,
    pub in_shape: [u32; 3],
    /// Shape of the conv's own output before a fused pool (= `out_shape` otherwise).
    pub mid_shape: [u32; 3],
    pub out_shape: [u32; 3],
    pub op: LayerOp,
    /// Constant tensors: weights, κ, λ (conv) or weights, bias (linear).
    pub weights: Option<String>,
    pub kappa: Option<String>,
    pub lambda: Option<String>,
    pub bias: Option<String>,
    /// Bytes per element of the output (1, or 4 for an int32 accumulator).
    pub out_elem: u32,
}

#[derive(Clone, Debug)]
pub(super) enum LayerOp {
    Conv { conv: ConvAttrs, pool: Option<PoolAttrs> },
    Pool(PoolAttrs),
    Elementwise,
    Linear,
}

fn window(p: &PoolAttrs) -> PoolWindow {
    let u = |v: usize| v as u32;
    PoolWindow { kernel: p.kernel.map(u), stride: p.stride.map(u), pads: p.pads.map(u) }
}

/// A conv lowered: the group split and the kernel that runs it decided here, once.
fn conv_kernel(a: &ConvAttrs, requant: &Requant, cin: u32, cout: u32, pool: Option<&PoolAttrs>) -> ConvKernel {
    let u = |v: usize| v as u32;
    let groups = a.group.max(1) as u32;
    let (cin_per_group, cout_per_group) = (cin / groups, (cout / groups).max(1));
    ConvKernel {
        kernel: a.kernel.map(u),
        stride: a.stride.map(u),
        dilation: a.dilation.map(u),
        pads: a.pads.map(u),
        groups,
        cin_per_group,
        cout_per_group,
        depthwise: groups > 1 && cin_per_group == 1 && cout == groups,
        im2col: groups == 1,
        weights_per_channel: u(a.kernel[0] * a.kernel[1]) * cin_per_group,
        requant: requant.clone(),
        pool: pool.map(window),
    }
}

fn identity_requant() -> Requant {
    Requant { shift: 0, min: 0, max: 0 }
}

/// The layer's output as the graph names and types it.
pub(super) fn layer_output(graph: &Graph, tensor: &str) -> Result<LayerOutput> {
    let t = graph.tensor(tensor)?;
    let node = graph.nodes.iter().find(|n| n.outputs.iter().any(|o| o == tensor)).map_or(tensor, |n| n.name.as_str());
    Ok(LayerOutput { node: node.to_string(), shape: t.shape.iter().map(|&d| d as u32).collect(), dtype: t.dtype })
}

fn shape3(s: &[usize]) -> [u32; 3] {
    match *s {
        [h, w, c] => [h as u32, w as u32, c as u32],
        [n] => [1, 1, n as u32],
        _ => [1, 1, s.iter().product::<usize>() as u32],
    }
}

/// The layers of `graph`, in execution order. `fuse_pool`: fold a max-pool into the conv
/// before it (its pads must be zero and it must be the conv's only reader).
pub(super) fn layers_of(graph: &Graph, fuse_pool: bool) -> Result<Vec<LayerSpec>> {
    let order = graph.topological_order()?;
    let consumers = graph.consumers();
    let mut alias: BTreeMap<String, String> = BTreeMap::new();
    let resolve = |alias: &BTreeMap<String, String>, t: &str| -> String {
        let mut t = t.to_string();
        while let Some(a) = alias.get(&t) {
            t = a.clone();
        }
        t
    };
    let mut fused: Vec<bool> = vec![false; graph.nodes.len()];
    let mut out = Vec::new();
    let sole_reader = |node: &Node| -> Option<usize> {
        match consumers.get(node.outputs[0].as_str()).map(Vec::as_slice) {
            Some(&[r]) if !graph.outputs.contains(&node.outputs[0]) => Some(r),
            _ => None,
        }
    };
    for idx in order {
        if fused[idx] {
            continue;
        }
        let node = &graph.nodes[idx];
        let shape = |t: &str| -> Result<[u32; 3]> { Ok(shape3(&graph.tensor(t)?.shape)) };
        let unsupported = |what: &str| CompileError::Plan {
            layer: node.name.clone(),
            message: format!(
                "{what} cannot be deployed: the tiler handles integer graphs (QConv, MaxPool, QAvgPool, QAdd, QLinear, QRequant)"
            ),
        };
        let input = node.inputs.first().map(|t| resolve(&alias, t)).unwrap_or_default();
        let mut spec = LayerSpec {
            name: node.name.clone(),
            nodes: vec![node.name.clone()],
            kernel: Kernel::Requant(Affine { mul: 1, add: 0, requant: identity_requant() }),
            inputs: vec![input.clone()],
            output: node.outputs[0].clone(),
            in_shape: [0; 3],
            mid_shape: [0; 3],
            out_shape: shape(&node.outputs[0])?,
            op: LayerOp::Elementwise,
            weights: None,
            kappa: None,
            lambda: None,
            bias: None,
            out_elem: graph.tensor(&node.outputs[0])?.dtype.size_bytes() as u32,
        };
        if !input.is_empty() {
            spec.in_shape = shape(&input)?;
        }
        spec.mid_shape = spec.out_shape;
        match &node.op {
            Op::Flatten | Op::Reshape { .. } | Op::Dropout => {
                alias.insert(node.outputs[0].clone(), input);
                continue;
            }
            Op::Dequantize { .. } | Op::Sigmoid | Op::Softmax | Op::LogSoftmax => continue,
            // Output heads of the dequantized output (the host's post-processing).
            Op::Slice { .. } if graph.tensor(&node.inputs[0])?.dtype.is_float() => continue,
            Op::QConv { conv, requant } => {
                // A pad as wide as the window leaves outputs that read nothing but padding: the
                // tiles' input regions would be empty, which the kernels do not take.
                let span = |axis: usize| (conv.kernel[axis] - 1) * conv.dilation[axis] + 1;
                if conv.pads.iter().enumerate().any(|(i, &p)| p >= span(i % 2)) {
                    return Err(CompileError::Plan {
                        layer: node.name.clone(),
                        message: format!(
                            "pads {:?} as wide as the {}x{} window are not deployed (outputs of padding alone)",
                            conv.pads,
                            span(0),
                            span(1)
                        ),
                    });
                }
                let mut pool = None;
                if fuse_pool
                    && let Some(r) = sole_reader(node)
                    && let Op::MaxPool(p) = &graph.nodes[r].op
                    && p.pads == [0; 4]
                {
                    pool = Some(p.clone());
                    spec.nodes.push(graph.nodes[r].name.clone());
                    fused[r] = true;
                    spec.output = graph.nodes[r].outputs[0].clone();
                    spec.out_shape = shape(&spec.output)?;
                }
                spec.kernel =
                    Kernel::Conv(conv_kernel(conv, requant, spec.in_shape[2], spec.mid_shape[2], pool.as_ref()));
                spec.op = LayerOp::Conv { conv: conv.clone(), pool };
                spec.weights = Some(node.inputs[1].clone());
                spec.kappa = Some(node.inputs[2].clone());
                spec.lambda = Some(node.inputs[3].clone());
            }
            Op::MaxPool(p) => {
                spec.kernel = Kernel::MaxPool(window(p));
                spec.op = LayerOp::Pool(p.clone());
            }
            Op::QAvgPool { pool, count_include_pad, mul, add, requant } => {
                spec.kernel = Kernel::AvgPool(AvgPoolKernel {
                    window: window(pool),
                    count_include_pad: *count_include_pad,
                    mul: *mul,
                    add: *add,
                    requant: requant.clone(),
                });
                spec.op = LayerOp::Pool(pool.clone());
            }
            Op::QAdd { mul_a, mul_b, requant, .. } => {
                // A requantization the add alone feeds is its second stage.
                let mut then = None;
                if let Some(r) = sole_reader(node)
                    && let Op::QRequant { mul, add, requant } = &graph.nodes[r].op
                    && graph.nodes[r].inputs.len() == 1
                {
                    then = Some(Affine { mul: *mul, add: *add, requant: requant.clone() });
                    spec.nodes.push(graph.nodes[r].name.clone());
                    fused[r] = true;
                    spec.output = graph.nodes[r].outputs[0].clone();
                    spec.out_elem = graph.tensor(&spec.output)?.dtype.size_bytes() as u32;
                }
                spec.kernel = Kernel::Add(AddKernel { mul_a: *mul_a, mul_b: *mul_b, requant: requant.clone(), then });
                spec.inputs.push(resolve(&alias, &node.inputs[1]));
            }
            Op::QRequant { .. } if node.inputs.len() > 1 => {
                return Err(CompileError::Plan {
                    layer: node.name.clone(),
                    message: format!(
                        "a per-channel QRequant of the {} {:?} tensor '{input}' cannot be deployed: it runs after an \
                         int32 QLinear it alone reads, or on a uint8 [H, W, C] activation, with κ and λ within 64 bits",
                        graph.tensor(&input)?.dtype,
                        graph.tensor(&input)?.shape
                    ),
                });
            }
            Op::QRequant { mul, add, requant } => {
                spec.kernel = Kernel::Requant(Affine { mul: *mul, add: *add, requant: requant.clone() });
            }
            // An int32 linear layer and the per-channel requantization it alone feeds (folded by
            // the `channel_requant` pass: no bias, mul 1, add 0) are a 1×1 convolution.
            Op::QLinear { requant: None }
                if node.inputs.len() == 2
                    && let Some(r) = sole_reader(node)
                    && let Op::QRequant { mul: 1, add: 0, requant } = &graph.nodes[r].op
                    && graph.nodes[r].inputs.len() == 3 =>
            {
                let reader = &graph.nodes[r];
                spec.nodes.push(reader.name.clone());
                fused[r] = true;
                spec.output = reader.outputs[0].clone();
                spec.in_shape = [1, 1, spec.in_shape.iter().product()];
                spec.out_shape = shape(&spec.output)?;
                spec.mid_shape = spec.out_shape;
                spec.out_elem = graph.tensor(&spec.output)?.dtype.size_bytes() as u32;
                let conv = ConvAttrs { kernel: [1, 1], stride: [1, 1], pads: [0; 4], dilation: [1, 1], group: 1 };
                spec.kernel = Kernel::Conv(conv_kernel(&conv, requant, spec.in_shape[2], spec.out_shape[2], None));
                spec.op = LayerOp::Conv { conv, pool: None };
                spec.weights = Some(node.inputs[1].clone());
                spec.kappa = Some(reader.inputs[1].clone());
                spec.lambda = Some(reader.inputs[2].clone());
            }
            Op::QLinear { requant: own } => {
                // The node's own requantization is the kernel's with `mul` 1 and `add` 0; only
                // an int32 accumulator takes a following QRequant into the layer.
                let mut fused_requant = own.clone().map(|requant| Affine { mul: 1, add: 0, requant });
                if own.is_none()
                    && let Some(r) = sole_reader(node)
                    && let Op::QRequant { mul, add, requant } = &graph.nodes[r].op
                    && graph.nodes[r].inputs.len() == 1
                {
                    fused_requant = Some(Affine { mul: *mul, add: *add, requant: requant.clone() });
                    spec.nodes.push(graph.nodes[r].name.clone());
                    fused[r] = true;
                    spec.output = graph.nodes[r].outputs[0].clone();
                    spec.out_shape = shape(&spec.output)?;
                    spec.out_elem = graph.tensor(&spec.output)?.dtype.size_bytes() as u32;
                }
                spec.kernel =
                    Kernel::Linear(LinearKernel { inputs: spec.in_shape.iter().product(), fused: fused_requant });
                spec.op = LayerOp::Linear;
                spec.in_shape = [1, 1, spec.in_shape.iter().product()];
                spec.weights = Some(node.inputs[1].clone());
                spec.bias = node.inputs.get(2).filter(|b| !b.is_empty()).cloned();
            }
            other => return Err(unsupported(other.name())),
        }
        // Requantized outputs are 8-bit: only a linear layer without requantization writes its
        // int32 accumulator.
        let out_dtype = graph.tensor(&spec.output)?.dtype;
        let wide_accumulator = matches!(&spec.kernel, Kernel::Linear(l) if l.fused.is_none());
        if out_dtype != DType::U8 && !(wide_accumulator && out_dtype == DType::I32) {
            return Err(CompileError::Plan {
                layer: node.name.clone(),
                message: format!(
                    "writes a {out_dtype} tensor '{}': a requantized layer writes uint8 activations (its clamp range \
                     must lie in 0..=255)",
                    spec.output
                ),
            });
        }
        // The kernels read unsigned bytes: a signed or wider input would be misread.
        for input in &spec.inputs {
            let in_dtype = graph.tensor(input)?.dtype;
            if in_dtype != DType::U8 {
                return Err(CompileError::Plan {
                    layer: node.name.clone(),
                    message: format!("reads a {in_dtype} tensor '{input}': deployed layers read uint8 activations"),
                });
            }
        }
        out.push(spec);
    }
    Ok(out)
}
