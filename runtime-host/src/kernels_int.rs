//! Integer semantics of the deployable operators, exactly as NEMO and DORY define them:
//! accumulate in wide integers, requantize with an arithmetic (flooring) shift, clip.
//! Everything is computed in i128 so no model, however extreme, overflows silently.

use frontnet_ir::{Node, Op};

use crate::activation::{Activation, Values};
use crate::error::{Result, RuntimeError};
use crate::kernels_common::{conv_accumulate, pad, pool};
use crate::kernels_common::{input, spatial};

fn ints<'a>(node: &Node, a: &'a Activation) -> Result<&'a [i64]> {
    match &a.values {
        Values::Int(v) => Ok(v),
        Values::Float(_) => {
            Err(RuntimeError::node(&node.name, format!("{} expects integer values, got floats", node.op.name())))
        }
    }
}

/// `clamp(v >> shift, min, max)`, the shift arithmetic (floor).
/// How many outputs of a saturating `QAdd` the clamp changed (0 for every other node).
pub fn saturated(node: &Node, ins: &[Option<Activation>]) -> Result<usize> {
    let Op::QAdd { mul_a, mul_b, requant, saturate: true } = &node.op else { return Ok(0) };
    let (a, b) = (ints(node, input(node, ins, 0)?)?, ints(node, input(node, ins, 1)?)?);
    Ok(a.iter()
        .zip(b)
        .filter(|&(&p, &q)| {
            let v = (p as i128 * *mul_a as i128 + q as i128 * *mul_b as i128) >> requant.shift;
            v < requant.min as i128 || v > requant.max as i128
        })
        .count())
}

pub fn eval(node: &Node, ins: &[Option<Activation>]) -> Result<Values> {
    let x = input(node, ins, 0)?;
    let xv = ints(node, x)?;
    Ok(match &node.op {
        Op::QConv { conv, requant } => {
            let w = input(node, ins, 1)?;
            let kappa = ints(node, input(node, ins, 2)?)?;
            let lambda = ints(node, input(node, ins, 3)?)?;
            let (acc, [_, _, cout]) =
                conv_accumulate(xv, spatial(node, x)?, ints(node, w)?, w.shape[0], conv, |p, q| p as i128 * q as i128);
            Values::Int(
                acc.iter()
                    .enumerate()
                    .map(|(i, &a)| requant.apply(kappa[i % cout] as i128 * a + lambda[i % cout] as i128))
                    .collect(),
            )
        }
        Op::QLinear { requant } => {
            let w = input(node, ins, 1)?;
            let wv = ints(node, w)?;
            let bias = ins.get(2).and_then(Option::as_ref).map(|b| ints(node, b)).transpose()?;
            let n_in = xv.len();
            let mut out = Vec::with_capacity(w.shape[0]);
            for o in 0..w.shape[0] {
                let dot: i128 = wv[o * n_in..(o + 1) * n_in].iter().zip(xv).map(|(&p, &q)| p as i128 * q as i128).sum();
                let acc = dot + bias.map_or(0, |b| b[o] as i128);
                out.push(match requant {
                    Some(r) => r.apply(acc),
                    None => i32::try_from(acc).map_err(|_| {
                        RuntimeError::node(&node.name, format!("output {o}: accumulator {acc} overflows int32"))
                    })? as i64,
                });
            }
            Values::Int(out)
        }
        Op::QRequant { mul, add, requant } => {
            let affine = |v: i64| v as i128 * *mul as i128 + *add as i128;
            match (ins.get(1).and_then(Option::as_ref), ins.get(2).and_then(Option::as_ref)) {
                (Some(k), Some(l)) => {
                    let (k, l) = (ints(node, k)?, ints(node, l)?);
                    let c = k.len().max(1);
                    Values::Int(
                        xv.iter()
                            .enumerate()
                            .map(|(i, &v)| requant.apply(k[i % c] as i128 * affine(v) + l[i % c] as i128))
                            .collect(),
                    )
                }
                _ => Values::Int(xv.iter().map(|&v| requant.apply(affine(v))).collect()),
            }
        }
        Op::QAdd { mul_a, mul_b, requant, .. } => {
            let b = ints(node, input(node, ins, 1)?)?;
            Values::Int(
                xv.iter()
                    .zip(b)
                    .map(|(&p, &q)| requant.apply(p as i128 * *mul_a as i128 + q as i128 * *mul_b as i128))
                    .collect(),
            )
        }
        Op::MaxPool(p) => Values::Int(pool(xv, spatial(node, x)?, p, |win, _| win.iter().copied().max().unwrap_or(0))),
        Op::QAvgPool { pool: p, count_include_pad, mul, add, requant } => {
            Values::Int(pool(xv, spatial(node, x)?, p, |win, full| {
                let n = if *count_include_pad { full } else { win.len() }.max(1) as i128;
                let sum: i128 = win.iter().map(|&v| v as i128).sum();
                requant.apply((sum * *mul as i128).div_euclid(n) + *add as i128)
            }))
        }
        Op::Pad { pads, value } => Values::Int(pad(xv, spatial(node, x)?, *pads, *value as i64)),
        Op::Dequantize { scale, offset } => {
            let last = x.shape.last().copied().unwrap_or(1);
            let pick = |v: &[f32], i: usize| f64::from(frontnet_ir::op::dequant_param(v, i, last));
            Values::Float(
                xv.iter().enumerate().map(|(i, &v)| (v as f64 * pick(scale, i) + pick(offset, i)) as f32).collect(),
            )
        }
        other => {
            return Err(RuntimeError::node(&node.name, format!("{} has no integer implementation", other.name())));
        }
    })
}
