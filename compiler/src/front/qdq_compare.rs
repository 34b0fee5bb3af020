//! How far a QDQ model's integer lowering is from the model as onnxruntime executes it (float
//! ops between QuantizeLinear → DequantizeLinear, rounding half to even: the reference graph of
//! `onnx::import_qdq_reference`), tensor by tensor on one frame, in quantization steps.

use std::fmt::Write;

use frontnet_ir::{DType, Graph, Op};
use frontnet_runtime_host::{Activation, Values, round_half_even, run};

use crate::error::{CompileError, Result};

/// One quantized tensor both graphs compute.
#[derive(Clone, Debug, PartialEq)]
pub struct TensorDifference {
    pub tensor: String,
    pub values: usize,
    /// The largest |ours − reference| over the tensor, in its quantization steps.
    pub worst_steps: i64,
}

/// A frame for the comparison when the user gives none: fixed pseudo-random bytes.
pub fn default_frame(graph: &Graph) -> Result<Activation> {
    let input = graph.tensor(graph.inputs.first().map_or("", String::as_str))?;
    let mut state = 0x2545_f491u32;
    let values = (0..input.elements())
        .map(|_| {
            state ^= state << 13;
            state ^= state >> 17;
            state ^= state << 5;
            i64::from(state >> 24)
        })
        .collect();
    Ok(Activation { dtype: DType::U8, shape: input.shape.clone(), values: Values::Int(values) })
}

/// Runs the integer graph on `frame` (its uint8 input) and the reference on the same frame's
/// real values, and compares every quantized tensor they share by name.
pub fn compare(integer: &Graph, reference: &Graph, frame: &Activation) -> Result<Vec<TensorDifference>> {
    let err = |m: String| CompileError::Plan { layer: reference.name.clone(), message: m };
    let input = reference.inputs.first().ok_or_else(|| err("the reference has no input".into()))?;
    let first = reference
        .nodes
        .iter()
        .find_map(|n| match n.op {
            Op::QuantDequant { scale, zero } if n.inputs.first() == Some(input) => Some((scale, zero)),
            _ => None,
        })
        .ok_or_else(|| err(format!("the reference's input '{input}' is not quantized first")))?;
    let ints = frame.as_int().ok_or_else(|| err("the frame is not integer".into()))?;
    let real = ints.iter().map(|&q| ((q - first.1) as f64 * f64::from(first.0)) as f32).collect();
    let x = Activation { dtype: DType::F32, shape: frame.shape.clone(), values: Values::Float(real) };
    let ours = run(integer, std::slice::from_ref(frame))?;
    let theirs = run(reference, &[x])?;
    let mut out = Vec::new();
    for layer in &ours.layers {
        let Some(r) = theirs.layers.iter().find(|r| r.output == layer.output) else { continue };
        let Some(Op::QuantDequant { scale, zero }) = reference.nodes.iter().find(|n| n.name == r.node).map(|n| &n.op)
        else {
            continue;
        };
        let (Some(a), b) = (layer.value.as_int(), r.value.to_f64()) else { continue };
        let steps = |v: f64| round_half_even(v / f64::from(*scale)) as i64 + zero;
        let worst = a.iter().zip(&b).map(|(&q, &v)| (q - steps(v)).abs()).max().unwrap_or(0);
        out.push(TensorDifference { tensor: layer.output.clone(), values: a.len(), worst_steps: worst });
    }
    Ok(out)
}

/// The comparison as a table for people.
pub fn render(differences: &[TensorDifference], frame: &str) -> String {
    let mut s = format!("the integer lowering against the QDQ model as onnxruntime executes it, on {frame}:\n");
    let _ = writeln!(s, "{:<40} {:>8} {:>12}", "tensor", "values", "worst (LSB)");
    for d in differences {
        let _ = writeln!(s, "{:<40} {:>8} {:>12}", d.tensor, d.values, d.worst_steps);
    }
    s
}
