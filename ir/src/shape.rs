//! Shape and dtype inference: what each node produces from what it reads.

use crate::dtype::DType;
use crate::error::{IrError, Result};
use crate::graph::{Graph, Node};
use crate::op::{ConvAttrs, Op, PoolAttrs, Requant};
use crate::tensor::Tensor;

/// Dtype and shape of a node's output.
pub type TypedShape = (DType, Vec<usize>);

/// Output size of a sliding window along one axis (floor mode), or `None` if it does not fit.
pub fn window_out(
    input: usize,
    pad_before: usize,
    pad_after: usize,
    kernel: usize,
    stride: usize,
    dilation: usize,
) -> Option<usize> {
    let span = dilation * (kernel - 1) + 1;
    let padded = input + pad_before + pad_after;
    (padded >= span && stride > 0).then(|| (padded - span) / stride + 1)
}

/// The narrowest activation dtype that holds a requantized range.
pub fn dtype_for_range(min: i64, max: i64) -> DType {
    if min >= 0 && max <= 255 {
        DType::U8
    } else if min >= -128 && max <= 127 {
        DType::I8
    } else if min >= i32::MIN as i64 && max <= i32::MAX as i64 {
        DType::I32
    } else {
        DType::I64
    }
}

struct Ctx<'a> {
    graph: &'a Graph,
    node: &'a Node,
}

impl<'a> Ctx<'a> {
    fn err(&self, message: impl Into<String>) -> IrError {
        IrError::node(&self.node.name, format!("({}) {}", self.node.op.name(), message.into()))
    }

    fn input(&self, i: usize) -> Result<&'a Tensor> {
        let name = self.node.inputs.get(i).ok_or_else(|| self.err(format!("missing input #{i}")))?;
        self.graph.tensor(name).map_err(|_| self.err(format!("input #{i} '{name}' is not a tensor of the graph")))
    }

    fn optional_input(&self, i: usize) -> Result<Option<&'a Tensor>> {
        match self.node.inputs.get(i) {
            None => Ok(None),
            Some(n) if n.is_empty() => Ok(None),
            Some(_) => self.input(i).map(Some),
        }
    }

    fn spatial(&self, i: usize) -> Result<(&'a Tensor, [usize; 3])> {
        let t = self.input(i)?;
        match t.shape.as_slice() {
            &[h, w, c] => Ok((t, [h, w, c])),
            s => Err(self.err(format!("input '{}' must be [H, W, C], found {s:?}", t.name))),
        }
    }

    fn expect_shape(&self, t: &Tensor, what: &str, expected: &[usize]) -> Result<()> {
        if t.shape != expected {
            return Err(self.err(format!("{what} '{}' must have shape {expected:?}, found {:?}", t.name, t.shape)));
        }
        Ok(())
    }

    fn expect_float(&self, t: &Tensor) -> Result<()> {
        if !t.dtype.is_float() {
            return Err(self.err(format!("input '{}' must be f32, found {}", t.name, t.dtype)));
        }
        Ok(())
    }

    fn expect_int(&self, t: &Tensor) -> Result<()> {
        if t.dtype.is_float() {
            return Err(self.err(format!("input '{}' must be an integer tensor, found f32", t.name)));
        }
        Ok(())
    }

    fn expect_constant(&self, t: &Tensor, what: &str) -> Result<()> {
        if !t.is_constant() {
            return Err(self.err(format!("{what} '{}' must be a constant (initializer)", t.name)));
        }
        Ok(())
    }

    fn conv(&self, a: &ConvAttrs) -> Result<[usize; 4]> {
        let (_, [h, w, cin]) = self.spatial(0)?;
        let wt = self.input(1)?;
        self.expect_constant(wt, "weight")?;
        check_geometry(self, &a.kernel, &a.stride, &a.dilation, &a.pads)?;
        if a.group == 0 || cin % a.group != 0 {
            return Err(self.err(format!("group {} must divide the {cin} input channels", a.group)));
        }
        let &[cout, kh, kw, cin_g] = wt.shape.as_slice() else {
            return Err(
                self.err(format!("weight '{}' must be [Cout, Kh, Kw, Cin/group], found {:?}", wt.name, wt.shape))
            );
        };
        if [kh, kw] != a.kernel || cin_g != cin / a.group {
            return Err(self.err(format!(
                "weight '{}' has shape {:?}, expected [Cout, {}, {}, {}] for kernel {:?}, {cin} input channels, group {}",
                wt.name, wt.shape, a.kernel[0], a.kernel[1], cin / a.group, a.kernel, a.group
            )));
        }
        if cout % a.group != 0 {
            return Err(self.err(format!("group {} must divide the {cout} output channels", a.group)));
        }
        let ho = window_out(h, a.pads[0], a.pads[2], kh, a.stride[0], a.dilation[0]);
        let wo = window_out(w, a.pads[1], a.pads[3], kw, a.stride[1], a.dilation[1]);
        match (ho, wo) {
            (Some(ho), Some(wo)) => Ok([ho, wo, cout, cin]),
            _ => Err(self.err(format!("kernel {:?} does not fit the {h}x{w} input with pads {:?}", a.kernel, a.pads))),
        }
    }

    fn pool(&self, p: &PoolAttrs) -> Result<Vec<usize>> {
        let (_, [h, w, c]) = self.spatial(0)?;
        check_geometry(self, &p.kernel, &p.stride, &[1, 1], &p.pads)?;
        if p.pads[0] >= p.kernel[0] || p.pads[2] >= p.kernel[0] || p.pads[1] >= p.kernel[1] || p.pads[3] >= p.kernel[1]
        {
            return Err(self.err(format!("pads {:?} must be smaller than the kernel {:?}", p.pads, p.kernel)));
        }
        let ho = window_out(h, p.pads[0], p.pads[2], p.kernel[0], p.stride[0], 1);
        let wo = window_out(w, p.pads[1], p.pads[3], p.kernel[1], p.stride[1], 1);
        match (ho, wo) {
            (Some(ho), Some(wo)) => Ok(vec![ho, wo, c]),
            _ => Err(self.err(format!("kernel {:?} does not fit the {h}x{w} input", p.kernel))),
        }
    }

    fn per_channel(&self, i: usize, what: &str, channels: usize) -> Result<()> {
        let t = self.input(i)?;
        self.expect_constant(t, what)?;
        self.expect_shape(t, what, &[channels])
    }

    fn requant(&self, r: &Requant) -> Result<DType> {
        if r.min > r.max {
            return Err(self.err(format!("requant min {} is greater than max {}", r.min, r.max)));
        }
        if r.shift > 62 {
            return Err(self.err(format!("requant shift {} exceeds 62", r.shift)));
        }
        Ok(dtype_for_range(r.min, r.max))
    }
}

/// The largest kernel, stride, dilation or pad a window may have (the deployed kernels take
/// them as 16-bit and 32-bit values; no real network comes near).
pub const MAX_WINDOW: usize = 65_535;

fn check_geometry(
    cx: &Ctx,
    kernel: &[usize; 2],
    stride: &[usize; 2],
    dilation: &[usize; 2],
    pads: &[usize; 4],
) -> Result<()> {
    if kernel.contains(&0) || stride.contains(&0) || dilation.contains(&0) {
        return Err(cx.err(format!("kernel {kernel:?}, stride {stride:?} and dilation {dilation:?} must be positive")));
    }
    if kernel.iter().chain(stride).chain(dilation).chain(pads).any(|&v| v > MAX_WINDOW) {
        return Err(cx.err(format!(
            "kernel {kernel:?}, stride {stride:?}, dilation {dilation:?} and pads {pads:?} must each be at most {MAX_WINDOW}"
        )));
    }
    Ok(())
}

/// Infers the dtype and shape of every output of `node`.
pub fn infer_node(graph: &Graph, node: &Node) -> Result<Vec<TypedShape>> {
    let cx = Ctx { graph, node };
    let (min_in, max_in) = node.op.arity();
    if node.inputs.len() < min_in || node.inputs.len() > max_in {
        return Err(cx.err(format!("takes {min_in}..={max_in} inputs, has {}", node.inputs.len())));
    }
    if node.outputs.len() != 1 {
        return Err(cx.err(format!("must have exactly one output, has {}", node.outputs.len())));
    }
    let out = match &node.op {
        Op::Conv(a) => {
            cx.expect_float(cx.input(0)?)?;
            let [ho, wo, cout, _] = cx.conv(a)?;
            if cx.optional_input(2)?.is_some() {
                cx.per_channel(2, "bias", cout)?;
            }
            (DType::F32, vec![ho, wo, cout])
        }
        Op::QConv { conv, requant } => {
            cx.expect_int(cx.input(0)?)?;
            let [ho, wo, cout, _] = cx.conv(conv)?;
            cx.per_channel(2, "kappa", cout)?;
            cx.per_channel(3, "lambda", cout)?;
            (cx.requant(requant)?, vec![ho, wo, cout])
        }
        Op::BatchNormalization { epsilon } => {
            let x = cx.input(0)?;
            cx.expect_float(x)?;
            let c = *x.shape.last().ok_or_else(|| cx.err("input must have a channel axis"))?;
            for (i, what) in [(1, "scale"), (2, "bias"), (3, "mean"), (4, "var")] {
                cx.per_channel(i, what, c)?;
            }
            if !(epsilon.is_finite() && *epsilon >= 0.0) {
                return Err(cx.err(format!("epsilon {epsilon} must be finite and non-negative")));
            }
            (DType::F32, x.shape.clone())
        }
        Op::QuantDequant { scale, zero } => {
            let x = cx.input(0)?;
            cx.expect_float(x)?;
            if !(scale.is_finite() && *scale > 0.0 && (0..=255).contains(zero)) {
                return Err(
                    cx.err(format!("scale {scale} and zero point {zero}: a positive scale, a zero point in 0..=255"))
                );
            }
            (DType::F32, x.shape.clone())
        }
        Op::Relu | Op::Sigmoid | Op::Softmax | Op::LogSoftmax => {
            let x = cx.input(0)?;
            cx.expect_float(x)?;
            (DType::F32, x.shape.clone())
        }
        Op::Clip { min, max } => {
            let x = cx.input(0)?;
            cx.expect_float(x)?;
            if !(min.is_finite() && max.is_finite()) {
                return Err(cx.err(format!("bounds [{min}, {max}] must be finite (±3.4e38 for none)")));
            }
            if min > max {
                return Err(cx.err(format!("min {min} is greater than max {max}")));
            }
            (DType::F32, x.shape.clone())
        }
        Op::Dropout => {
            let x = cx.input(0)?;
            (x.dtype, x.shape.clone())
        }
        Op::Slice { start, len } => {
            let x = cx.input(0)?;
            let mut shape = x.shape.clone();
            let last = shape.last_mut().ok_or_else(|| cx.err("cannot slice a scalar"))?;
            if *len == 0 || start.checked_add(*len).is_none_or(|end| end > *last) {
                return Err(cx.err(format!(
                    "elements {start}..{} of a last axis of {}",
                    start.saturating_add(*len),
                    last
                )));
            }
            *last = *len;
            (x.dtype, shape)
        }
        Op::MaxPool(p) => (cx.input(0)?.dtype, cx.pool(p)?),
        Op::AveragePool { pool, .. } => {
            cx.expect_float(cx.input(0)?)?;
            (DType::F32, cx.pool(pool)?)
        }
        Op::GlobalAveragePool => {
            let (x, [_, _, c]) = cx.spatial(0)?;
            cx.expect_float(x)?;
            (DType::F32, vec![1, 1, c])
        }
        Op::QAvgPool { pool, requant, .. } => {
            cx.expect_int(cx.input(0)?)?;
            (cx.requant(requant)?, cx.pool(pool)?)
        }
        Op::Add => {
            let (a, b) = (cx.input(0)?, cx.input(1)?);
            cx.expect_float(a)?;
            cx.expect_float(b)?;
            cx.expect_shape(b, "second input", &a.shape)?;
            (DType::F32, a.shape.clone())
        }
        Op::QAdd { requant, .. } => {
            let (a, b) = (cx.input(0)?, cx.input(1)?);
            cx.expect_int(a)?;
            cx.expect_int(b)?;
            cx.expect_shape(b, "second input", &a.shape)?;
            (cx.requant(requant)?, a.shape.clone())
        }
        Op::Linear | Op::QLinear { .. } => {
            let x = cx.input(0)?;
            let w = cx.input(1)?;
            cx.expect_constant(w, "weight")?;
            let &[outs, ins] = w.shape.as_slice() else {
                return Err(cx.err(format!("weight '{}' must be [Out, In], found {:?}", w.name, w.shape)));
            };
            if ins != x.elements() {
                return Err(cx.err(format!(
                    "weight '{}' expects {ins} inputs, input '{}' {:?} has {}",
                    w.name,
                    x.name,
                    x.shape,
                    x.elements()
                )));
            }
            if cx.optional_input(2)?.is_some() {
                cx.per_channel(2, "bias", outs)?;
            }
            let dtype = match &node.op {
                Op::QLinear { requant: Some(r) } => {
                    cx.expect_int(x)?;
                    cx.requant(r)?
                }
                Op::QLinear { requant: None } => {
                    cx.expect_int(x)?;
                    DType::I32
                }
                _ => {
                    cx.expect_float(x)?;
                    DType::F32
                }
            };
            (dtype, vec![outs])
        }
        Op::Flatten => {
            let x = cx.input(0)?;
            (x.dtype, vec![x.elements()])
        }
        Op::Reshape { shape } => {
            let x = cx.input(0)?;
            if crate::tensor::element_count(shape) != x.elements() {
                return Err(cx.err(format!(
                    "shape {shape:?} does not hold the {} elements of {:?}",
                    x.elements(),
                    x.shape
                )));
            }
            (x.dtype, shape.clone())
        }
        Op::Pad { pads, value } => {
            let (x, [h, w, c]) = cx.spatial(0)?;
            if !value.is_finite() || (!x.dtype.is_float() && value.fract() != 0.0) {
                return Err(cx.err(format!("pad value {value} must be an integer on a {} tensor", x.dtype)));
            }
            if pads.iter().any(|&p| p > MAX_WINDOW) {
                return Err(cx.err(format!("pads {pads:?} must each be at most {MAX_WINDOW}")));
            }
            (x.dtype, vec![h + pads[0] + pads[2], w + pads[1] + pads[3], c])
        }
        Op::QRequant { requant, .. } => {
            let x = cx.input(0)?;
            cx.expect_int(x)?;
            if node.inputs.len() > 1 {
                if node.inputs.len() != 3 {
                    return Err(cx.err("takes κ and λ together, or neither"));
                }
                let c = x.shape.last().copied().unwrap_or(1);
                cx.per_channel(1, "kappa", c)?;
                cx.per_channel(2, "lambda", c)?;
            }
            (cx.requant(requant)?, x.shape.clone())
        }
        Op::Dequantize { scale, offset } => {
            let x = cx.input(0)?;
            cx.expect_int(x)?;
            let last = x.shape.last().copied().unwrap_or(1);
            for (what, v) in [("scale", scale), ("offset", offset)] {
                if v.len() != 1 && v.len() != last {
                    return Err(cx.err(format!("{what} has {} values, expected 1 or {last}", v.len())));
                }
                if v.iter().any(|x| !x.is_finite()) {
                    return Err(cx.err(format!("{what} values must be finite")));
                }
            }
            (DType::F32, x.shape.clone())
        }
    };
    Ok(vec![out])
}

/// Fills in the dtype and shape of every node output (creating the tensor entries if needed),
/// in topological order.
pub fn infer_shapes(graph: &mut Graph) -> Result<()> {
    for idx in graph.topological_order()? {
        let node = graph.nodes[idx].clone();
        let outs = infer_node(graph, &node)?;
        for (name, (dtype, shape)) in node.outputs.iter().zip(outs) {
            let entry = graph
                .tensors
                .entry(name.clone())
                .or_insert_with(|| Tensor::activation(name.clone(), dtype, shape.clone()));
            entry.dtype = dtype;
            entry.shape = shape;
        }
    }
    Ok(())
}
