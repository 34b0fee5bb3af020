//! Per-channel requantizations (a batch-norm after a linear layer, after a pool, after a conv
//! whose own requantization has no ReLU) rewritten into the conv form the kernels run:
//! `clamp((κ'·acc + λ') >> d, lo, hi)` with κ' and λ' per channel.
//!
//! - After an int32 linear layer it reads alone, `κ·((acc + b)·mul + add) + λ` is
//!   `(κ·mul)·acc + (κ·(mul·b + add) + λ)`: the QRequant gets those κ', λ' (mul 1, add 0) and
//!   the linear layer loses its bias, so the tiler runs the pair as one 1×1 convolution.
//! - On a uint8 `[H, W, C]` activation it becomes a depthwise 1×1 `QConv` with unit weights:
//!   the accumulator is the input itself, `κ·(x·mul + add) + λ = (κ·mul)·x + (κ·add + λ)`.
//!
//! Both are exact in integers. Constants that would overflow 64 bits leave the node as it is
//! (the tiler then names it).

use frontnet_ir::{ConvAttrs, DType, Graph, Op, Tensor};

use crate::error::Result;

pub fn run(graph: &mut Graph) -> Result<()> {
    for i in 0..graph.nodes.len() {
        let node = &graph.nodes[i];
        let Op::QRequant { mul, add, requant } = &node.op else { continue };
        let [x, kappa, lambda] = node.inputs.as_slice() else { continue };
        let (mul, add, requant) = (*mul, *add, requant.clone());
        let (kappa, lambda) = (graph.tensor(kappa)?.int_data()?.to_vec(), graph.tensor(lambda)?.int_data()?.to_vec());
        let x = x.clone();
        let channels = kappa.len();
        if channels == 0 || lambda.len() != channels {
            continue;
        }
        if let Some(linear) = sole_int32_linear(graph, &x, i) {
            let bias = match graph.nodes[linear].inputs.get(2).filter(|b| !b.is_empty()) {
                Some(b) => graph.tensor(b)?.int_data()?.to_vec(),
                None => vec![0; channels],
            };
            if bias.len() != channels {
                continue;
            }
            let offsets: Vec<i128> = bias.iter().map(|&b| i128::from(mul) * i128::from(b) + i128::from(add)).collect();
            let Some((k, l)) = folded(&kappa, &lambda, mul, &offsets) else { continue };
            let name = graph.nodes[i].name.clone();
            let (k, l) = (constant(graph, &name, "kappa", k), constant(graph, &name, "lambda", l));
            graph.nodes[linear].inputs.truncate(2);
            let node = &mut graph.nodes[i];
            node.op = Op::QRequant { mul: 1, add: 0, requant };
            node.inputs = vec![x, k, l];
            continue;
        }
        let t = graph.tensor(&x)?;
        if t.dtype != DType::U8 || t.shape.len() != 3 || t.shape[2] != channels {
            continue;
        }
        let Some((k, l)) = folded(&kappa, &lambda, mul, &[i128::from(add)]) else { continue };
        let name = graph.nodes[i].name.clone();
        let weights = graph.fresh_name(&format!("{name}.unit_weights"));
        graph.add_tensor(Tensor::constant_int(&weights, DType::I8, vec![channels, 1, 1, 1], vec![1; channels]));
        let (k, l) = (constant(graph, &name, "kappa", k), constant(graph, &name, "lambda", l));
        let conv = ConvAttrs { kernel: [1, 1], stride: [1, 1], pads: [0; 4], dilation: [1, 1], group: channels };
        let node = &mut graph.nodes[i];
        node.op = Op::QConv { conv, requant };
        node.inputs = vec![x, weights, k, l];
    }
    Ok(())
}

/// The int32 `QLinear` producing `x` when the QRequant `reader` is its only reader and `x` is
/// not a graph output.
fn sole_int32_linear(graph: &Graph, x: &str, reader: usize) -> Option<usize> {
    if graph.outputs.iter().any(|o| o == x) {
        return None;
    }
    let readers = graph.consumers().get(x).cloned().unwrap_or_default();
    let producer = *graph.producers().get(x)?;
    let sole = readers == [reader];
    (sole && matches!(graph.nodes[producer].op, Op::QLinear { requant: None })).then_some(producer)
}

/// κ' = κ·mul and λ' = κ·offset + λ per channel (`offset` one value or one per channel), if
/// every value fits 64 bits.
fn folded(kappa: &[i64], lambda: &[i64], mul: i64, offset: &[i128]) -> Option<(Vec<i64>, Vec<i64>)> {
    let mut k_out = Vec::with_capacity(kappa.len());
    let mut l_out = Vec::with_capacity(kappa.len());
    for (c, (&k, &l)) in kappa.iter().zip(lambda).enumerate() {
        let off = if offset.len() == 1 { offset[0] } else { *offset.get(c)? };
        let k = i128::from(k);
        k_out.push(i64::try_from(k.checked_mul(i128::from(mul))?).ok()?);
        l_out.push(i64::try_from(k.checked_mul(off)?.checked_add(i128::from(l))?).ok()?);
    }
    Some((k_out, l_out))
}

/// A new per-channel constant named after the node.
fn constant(graph: &mut Graph, node: &str, what: &str, values: Vec<i64>) -> String {
    let name = graph.fresh_name(&format!("{node}.{what}"));
    let dtype = DType::smallest_signed_for(&values).max(DType::I32);
    graph.add_tensor(Tensor::constant_int(&name, dtype, vec![values.len()], values));
    name
}

#[cfg(test)]
mod tests {
    use super::folded;

    /// The identity of the linear case, with the bias folded in: κ·((acc + b)·m + a) + λ.
    #[test]
    fn folding_mul_offset_and_bias_into_kappa_and_lambda_is_exact() {
        let (kappa, lambda, mul, add, bias) = ([3i64, -7], [100i64, -5], 5i64, -2i64, [11i64, -13]);
        let offsets: Vec<i128> = bias.iter().map(|&b| (mul * b + add) as i128).collect();
        let (k, l) = folded(&kappa, &lambda, mul, &offsets).unwrap();
        for acc in [-1000i64, -1, 0, 1, 777] {
            for c in 0..2 {
                assert_eq!(k[c] * acc + l[c], kappa[c] * ((acc + bias[c]) * mul + add) + lambda[c]);
            }
        }
        assert_eq!(folded(&[i64::MAX], &[0], 2, &[0]), None, "overflow leaves the node alone");
    }
}
