//! Range analysis for 32-bit requantization: whether a conv's `κ·acc + λ` fits an `i32` for
//! every input its activation type allows. The kernels then skip the 64-bit multiply, add and
//! shift per output (DORY's 32-bit batch-norm without its overflows: decided per layer, from the
//! weights, never assumed).

use frontnet_ir::Graph;

use super::layers::{LayerOp, LayerSpec};
use crate::error::Result;

/// True when every output channel's `κ·acc + λ` lies in `i32` for all inputs in the input
/// tensor's range (padding taps count as zeros).
pub fn requant_fits_i32(graph: &Graph, spec: &LayerSpec) -> Result<bool> {
    let LayerOp::Conv { .. } = spec.op else { return Ok(false) };
    let (Some(w), Some(k), Some(l)) = (&spec.weights, &spec.kappa, &spec.lambda) else { return Ok(false) };
    let Some(input) = spec.inputs.first() else { return Ok(false) };
    let Some((x_lo, x_hi)) = graph.tensor(input)?.dtype.int_range() else { return Ok(false) };
    let (weights, kappa, lambda) =
        (graph.tensor(w)?.int_data()?, graph.tensor(k)?.int_data()?, graph.tensor(l)?.int_data()?);
    let cout = kappa.len();
    if cout == 0 || lambda.len() != cout || weights.len() % cout != 0 {
        return Ok(false);
    }
    let per_channel = weights.len() / cout;
    Ok(weights.chunks(per_channel).zip(kappa.iter().zip(lambda)).all(|(row, (&k, &l))| {
        let (lo, hi) = accumulator_range(row, x_lo, x_hi);
        let fits = |acc: i128| i32::try_from(k as i128 * acc + l as i128).is_ok();
        fits(lo) && fits(hi)
    }))
}

/// The accumulator's extremes over inputs in `[x_lo, x_hi]`, each tap possibly a zero of the
/// padding.
fn accumulator_range(row: &[i64], x_lo: i64, x_hi: i64) -> (i128, i128) {
    row.iter().fold((0i128, 0i128), |(lo, hi), &w| {
        let ends = [0, w as i128 * x_lo as i128, w as i128 * x_hi as i128];
        (lo + ends.iter().min().copied().unwrap_or(0), hi + ends.iter().max().copied().unwrap_or(0))
    })
}

#[cfg(test)]
mod tests {
    use super::accumulator_range;

    #[test]
    fn the_accumulator_range_covers_padding_and_both_signs() {
        assert_eq!(accumulator_range(&[2, -3], 0, 255), (-765, 510));
        // A tap in the padding reads 0 even when the activations cannot.
        assert_eq!(accumulator_range(&[1], 10, 20), (0, 20));
    }
}
