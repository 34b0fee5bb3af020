//! Float semantics of the IR's operators (ONNX semantics, HWC layout).

use frontnet_ir::{Node, Op};

use crate::activation::{Activation, Values};
use crate::error::{Result, RuntimeError};
use crate::gemm;
use crate::kernels_common::{FloatKernels, input, spatial};
use crate::kernels_common::{conv_accumulate, global_pool, pad, pool};

fn floats<'a>(node: &Node, a: &'a Activation) -> Result<&'a [f32]> {
    match &a.values {
        Values::Float(v) => Ok(v),
        Values::Int(_) => {
            Err(RuntimeError::node(&node.name, format!("{} expects float values, got integers", node.op.name())))
        }
    }
}

pub fn eval(node: &Node, ins: &[Option<Activation>], kernels: FloatKernels) -> Result<Values> {
    let x = input(node, ins, 0)?;
    let xv = floats(node, x)?;
    let map = |f: &dyn Fn(f32) -> f32| Values::Float(xv.iter().map(|&v| f(v)).collect());
    Ok(match &node.op {
        Op::Conv(a) => {
            let w = input(node, ins, 1)?;
            let wv = floats(node, w)?;
            let bias = ins.get(2).and_then(Option::as_ref).map(|b| floats(node, b)).transpose()?;
            let dims = spatial(node, x)?;
            if kernels == FloatKernels::Gemm {
                return Ok(Values::Float(gemm::conv(xv, dims, wv, w.shape[0], a, bias)));
            }
            let (acc, [_, _, cout]) = conv_accumulate(xv, dims, wv, w.shape[0], a, |p, q| p as f64 * q as f64);
            Values::Float(
                acc.iter().enumerate().map(|(i, &s)| (s + bias.map_or(0.0, |b| b[i % cout] as f64)) as f32).collect(),
            )
        }
        Op::BatchNormalization { epsilon } => {
            let p: Vec<&[f32]> =
                (1..=4).map(|i| input(node, ins, i).and_then(|a| floats(node, a))).collect::<Result<_>>()?;
            let (scale, bias, mean, var) = (p[0], p[1], p[2], p[3]);
            let c = scale.len();
            Values::Float(
                xv.iter()
                    .enumerate()
                    .map(|(i, &v)| {
                        let ch = i % c;
                        let inv_std = 1.0 / (var[ch] as f64 + *epsilon as f64).sqrt();
                        ((v as f64 - mean[ch] as f64) * inv_std * scale[ch] as f64 + bias[ch] as f64) as f32
                    })
                    .collect(),
            )
        }
        Op::Relu => map(&|v| v.max(0.0)),
        Op::Clip { min, max } => map(&|v| v.clamp(*min, *max)),
        Op::Sigmoid => map(&|v| (1.0 / (1.0 + (-(v as f64)).exp())) as f32),
        Op::QuantDequant { scale, zero } => map(&|v| {
            let s = f64::from(*scale);
            let q = (round_half_even(f64::from(v) / s) + *zero as f64).clamp(0.0, 255.0);
            ((q - *zero as f64) * s) as f32
        }),
        Op::Softmax | Op::LogSoftmax => {
            let last = x.shape.last().copied().unwrap_or(1).max(1);
            let mut out = Vec::with_capacity(xv.len());
            for row in xv.chunks(last) {
                let max = row.iter().fold(f64::NEG_INFINITY, |m, &v| m.max(v as f64));
                let sum: f64 = row.iter().map(|&v| (v as f64 - max).exp()).sum();
                out.extend(row.iter().map(|&v| {
                    let z = v as f64 - max;
                    (if matches!(node.op, Op::Softmax) { z.exp() / sum } else { z - sum.ln() }) as f32
                }));
            }
            Values::Float(out)
        }
        Op::MaxPool(p) => Values::Float(pool(xv, spatial(node, x)?, p, |win, _| {
            win.iter().copied().fold(f32::NEG_INFINITY, f32::max)
        })),
        Op::AveragePool { pool: p, count_include_pad } => Values::Float(pool(xv, spatial(node, x)?, p, |win, full| {
            let n = if *count_include_pad { full } else { win.len() };
            (win.iter().map(|&v| v as f64).sum::<f64>() / n as f64) as f32
        })),
        Op::GlobalAveragePool => {
            Values::Float(global_pool(xv, spatial(node, x)?, |v| v as f64, |s, n| (s / n as f64) as f32))
        }
        Op::Pad { pads, value } => Values::Float(pad(xv, spatial(node, x)?, *pads, *value)),
        Op::Add => {
            let b = floats(node, input(node, ins, 1)?)?;
            Values::Float(xv.iter().zip(b).map(|(p, q)| p + q).collect())
        }
        Op::Linear => {
            let w = input(node, ins, 1)?;
            let wv = floats(node, w)?;
            let bias = ins.get(2).and_then(Option::as_ref).map(|b| floats(node, b)).transpose()?;
            if kernels == FloatKernels::Gemm {
                return Ok(Values::Float(gemm::linear(xv, wv, w.shape[0], bias)));
            }
            let n_in = xv.len();
            Values::Float(
                (0..w.shape[0])
                    .map(|o| {
                        let dot: f64 =
                            wv[o * n_in..(o + 1) * n_in].iter().zip(xv).map(|(&p, &q)| p as f64 * q as f64).sum();
                        (dot + bias.map_or(0.0, |b| b[o] as f64)) as f32
                    })
                    .collect(),
            )
        }
        other => {
            return Err(RuntimeError::node(&node.name, format!("{} has no float implementation", other.name())));
        }
    })
}

/// Round half to even, as ONNX QuantizeLinear rounds.
pub fn round_half_even(v: f64) -> f64 {
    let r = v.round();
    if (v - v.trunc()).abs() == 0.5 && r % 2.0 != 0.0 { r - v.signum() } else { r }
}
