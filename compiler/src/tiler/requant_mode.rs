//! How each conv's batch-norm and requantization `clamp((κ·acc + λ) >> d, lo, hi)` runs on the
//! target, decided once here from the layer's constants (the kernels obey the plan):
//! - `Narrow` when `κ·acc + λ` fits an `i32` for every input the activation type allows (range
//!   analysis of the weights; DORY's 32-bit batch-norm without its overflows);
//! - `Window` for layers with few taps per output, where the requantization is a large share of
//!   the work: each channel's accumulator is clamped to the window outside which the output
//!   saturates, and inside it the value minus `lo·2^d` lies in `[0, 2^32)`, so 32-bit
//!   wrap-around arithmetic and one logical shift are exact;
//! - `Split` (64-bit value in 32-bit halves) for shifts of 1 to 31, else `Wide`.

use frontnet_ir::Graph;
use frontnet_ir::plan::{Kernel, RequantMode};
use frontnet_runtime_gap8::abi;

use super::layers::LayerSpec;
use crate::error::Result;

/// The mode of `spec`'s requantization; `param_bytes` is the width of its κ/λ as planned and
/// `window_max_taps` the target's bound on taps per output for the window mode.
pub(super) fn requant_mode(
    graph: &Graph,
    spec: &LayerSpec,
    param_bytes: u32,
    window_max_taps: u32,
) -> Result<RequantMode> {
    let Kernel::Conv(c) = &spec.kernel else { return Ok(RequantMode::Wide) };
    let (Some(w), Some(k), Some(l)) = (&spec.weights, &spec.kappa, &spec.lambda) else {
        return Ok(RequantMode::Wide);
    };
    let Some(input) = spec.inputs.first() else { return Ok(RequantMode::Wide) };
    let requant = &c.requant;
    let (weights, kappa, lambda) =
        (graph.tensor(w)?.int_data()?, graph.tensor(k)?.int_data()?, graph.tensor(l)?.int_data()?);
    let cout = kappa.len();
    if cout == 0 || lambda.len() != cout || weights.len() % cout != 0 {
        return Ok(RequantMode::Wide);
    }
    if let Some((x_lo, x_hi)) = graph.tensor(input)?.dtype.int_range() {
        let per_channel = weights.len() / cout;
        let ranges: Vec<(i128, i128)> =
            weights.chunks(per_channel).map(|row| abi::accumulator_range(row.iter().copied(), x_lo, x_hi)).collect();
        // Every mode computes in at most 64 bits: constants beyond that no kernel computes exactly.
        for (co, ((&k, &l), &acc)) in kappa.iter().zip(lambda).zip(&ranges).enumerate() {
            if !abi::affine_fits_i64(k, l, acc) {
                return Err(super::err(
                    &spec.name,
                    format!(
                        "output channel {co}: κ {k}·acc + λ {l} leaves 64 bits for accumulators {}..={}: no requantization the kernels have computes it",
                        acc.0, acc.1
                    ),
                ));
            }
        }
        if param_bytes != 4 {
            return Ok(RequantMode::Wide);
        }
        if kappa.iter().zip(lambda).zip(&ranges).all(|((&k, &l), &acc)| abi::affine_fits_i32(k, l, acc)) {
            return Ok(RequantMode::Narrow);
        }
    }
    if param_bytes != 4 {
        return Ok(RequantMode::Wide);
    }
    let d = requant.shift;
    if !abi::shift_in_halves(d) {
        return Ok(RequantMode::Wide);
    }
    let windows_fit = kappa.iter().zip(lambda).all(|(&k, &l)| abi::window_fits(k, l, requant.min, requant.max, d));
    if c.im2col && c.weights_per_channel <= window_max_taps && windows_fit {
        return Ok(RequantMode::Window);
    }
    Ok(RequantMode::Split)
}
