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

use super::layers::LayerSpec;
use crate::error::Result;

/// The mode of `spec`'s requantization; `param_bytes` is the width of its κ/λ as planned and
/// `window_max_taps` the target's bound on taps per output for the window mode.
pub fn requant_mode(graph: &Graph, spec: &LayerSpec, param_bytes: u32, window_max_taps: u32) -> Result<RequantMode> {
    let Kernel::Conv(c) = &spec.kernel else { return Ok(RequantMode::Wide) };
    let (Some(w), Some(k), Some(l)) = (&spec.weights, &spec.kappa, &spec.lambda) else {
        return Ok(RequantMode::Wide);
    };
    let Some(input) = spec.inputs.first() else { return Ok(RequantMode::Wide) };
    let requant = &c.requant;
    if param_bytes != 4 {
        return Ok(RequantMode::Wide);
    }
    let (weights, kappa, lambda) =
        (graph.tensor(w)?.int_data()?, graph.tensor(k)?.int_data()?, graph.tensor(l)?.int_data()?);
    let cout = kappa.len();
    if cout == 0 || lambda.len() != cout || weights.len() % cout != 0 {
        return Ok(RequantMode::Wide);
    }
    if let Some((x_lo, x_hi)) = graph.tensor(input)?.dtype.int_range() {
        let per_channel = weights.len() / cout;
        let fits = weights.chunks(per_channel).zip(kappa.iter().zip(lambda)).all(|(row, (&k, &l))| {
            let (lo, hi) = accumulator_range(row, x_lo, x_hi);
            let fits = |acc: i128| i32::try_from(k as i128 * acc + l as i128).is_ok();
            fits(lo) && fits(hi)
        });
        if fits {
            return Ok(RequantMode::Narrow);
        }
    }
    let d = requant.shift;
    if !(1..=31).contains(&d) {
        return Ok(RequantMode::Wide);
    }
    if c.im2col && c.weights_per_channel <= window_max_taps && window_fits(kappa, lambda, requant.min, requant.max, d) {
        return Ok(RequantMode::Window);
    }
    Ok(RequantMode::Split)
}

/// Whether every channel's window arithmetic stays exact: κ ≠ 0 and |κ| ≤ 2^d (the clamped
/// ends still give the saturated outputs), `(hi − lo)·2^d + |κ|` below 2^32, and both window
/// ends (as the kernel finds them) inside `i32`.
fn window_fits(kappa: &[i64], lambda: &[i64], lo: i64, hi: i64, d: u32) -> bool {
    let step = 1i128 << d;
    let span = (hi as i128 - lo as i128) * step;
    let ends_fit = |k: i128, l: i128| {
        let (ends_lo, ends_hi) = window_ends(k, l, lo as i128, hi as i128, step);
        i32::try_from(ends_lo).is_ok() && i32::try_from(ends_hi).is_ok()
    };
    (-255..=255).contains(&lo)
        && (-255..=255).contains(&hi)
        && lo <= hi
        && kappa.len() == lambda.len()
        && kappa.iter().zip(lambda).all(|(&k, &l)| {
            let k = k as i128;
            k != 0 && k.abs() <= step && span + k.abs() < 1i128 << 32 && ends_fit(k, l as i128)
        })
}

/// The window `[lo_acc, hi_acc]` of one channel, as fn_kernels.c's `window_of` computes it.
fn window_ends(k: i128, l: i128, lo: i128, hi: i128, step: i128) -> (i128, i128) {
    let (top, bottom) = (hi * step - l, (lo + 1) * step - l);
    if k > 0 {
        (-(-bottom).div_euclid(k) - 1, -(-top).div_euclid(k))
    } else {
        (floor_div(top, k), floor_div(bottom, k) + 1)
    }
}

fn floor_div(n: i128, d: i128) -> i128 {
    let q = n / d;
    if n % d != 0 && ((n < 0) != (d < 0)) { q - 1 } else { q }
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
    use super::{accumulator_range, window_ends, window_fits};

    /// The kernel's window arithmetic (fn_kernels.c `window_out`) against the exact 64-bit
    /// requantization, for every accumulator around both window ends, κ of both signs.
    #[test]
    fn the_window_arithmetic_is_exact_wherever_the_plan_allows_it() {
        let cases =
            [(98_304i64 >> 4, -1_234_567i64, 20u32), (-(75_776 >> 1), 3_000_000, 22), (1 << 20, 0, 20), (-1, 5, 1)];
        for (k, l, d) in cases {
            let (lo, hi) = (0i64, 255i64);
            assert!(window_fits(&[k], &[l], lo, hi, d), "case {k} {l} {d}");
            let (a, b) = window_ends(k as i128, l as i128, lo as i128, hi as i128, 1i128 << d);
            let (a, b) = (a as i64, b as i64);
            let around = |c: i64| (c - 300..c + 300).collect::<Vec<_>>();
            for acc in around(a).into_iter().chain(around(b)).chain(around(0)) {
                let exact = ((k * acc + l) >> d).clamp(lo, hi);
                let clamped = acc.max(a).min(b) as i32; // p.max, then p.min, as the kernel does
                let l_shifted = (l as u32).wrapping_sub((lo as u32) << d);
                let got = lo + ((k as u32).wrapping_mul(clamped as u32).wrapping_add(l_shifted) >> d) as i64;
                assert_eq!(got, exact, "k {k} l {l} d {d} acc {acc}");
            }
        }
    }

    #[test]
    fn the_accumulator_range_covers_padding_and_both_signs() {
        assert_eq!(accumulator_range(&[2, -3], 0, 255), (-765, 510));
        // A tap in the padding reads 0 even when the activations cannot.
        assert_eq!(accumulator_range(&[1], 10, 20), (0, 20));
    }

    #[test]
    fn windows_need_nonzero_kappa_within_one_step_and_outputs_within_32_bits() {
        assert!(window_fits(&[3 << 10, -5 << 10], &[7, -9], 0, 255, 20));
        assert!(!window_fits(&[0, 5], &[0, 0], 0, 255, 20));
        assert!(!window_fits(&[1 << 21], &[0], 0, 255, 20));
        assert!(!window_fits(&[1], &[0], 0, 255, 25));
        // A tiny κ puts the window's ends beyond i32.
        assert!(!window_fits(&[1], &[0], 0, 255, 24));
    }
}
