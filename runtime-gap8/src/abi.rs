//! The kernel ABI: the facts of *our kernels* (not of the chip, which are the target file's)
//! that the tiler, the plan validator, the cost model, both backends and the kernels must
//! agree on — the blocks the inner kernels compute, the scratch they need, the limits of their
//! exact arithmetic and the preconditions of each requantization mode. Defined here once: the
//! tiler sizes buffers and picks modes with these functions, the validator proves a plan's
//! calls against them, the Rust kernels index by them, and the C backend writes the constants
//! into the generated `fn_abi.h` the C kernels include.

/// Output channels one pass of the inner kernel computes (the 4 of PULP-NN's 4x2 kernel).
pub const COUT_BLOCK: u32 = 4;
/// Output pixels one pass computes (its 2): each core gathers this many im2col columns.
pub const PIXEL_BLOCK: u32 = 2;
/// Conv pixels of a fused 2x2 pool window: a fused call's cores gather this many columns each
/// (the window's two pixel pairs), so that every channel block reuses them.
pub const FUSED_POOL_PIXEL_BLOCK: u32 = 4;
/// L1 bytes of one output channel's requantization window (two int32) in the im2col buffer.
pub const WINDOW_BYTES_PER_CHANNEL: u32 = 8;
/// Taps per output up to which a 2x2/2 max-pool is fused on the accumulators (the portable
/// build's direct kernel keeps its four accumulators per channel in registers).
pub const FUSED_POOL_MAX_TAPS: u32 = 64;
/// 8-bit products summed in 32 bits stay exact up to this many terms (255 · 128 · n < 2³¹):
/// the im2col path and the linear kernel's 32-bit dot products need no more.
pub const MAX_EXACT_TERMS: u32 = 65_793;
/// 8-bit MACs one core's SIMD dot product (XpulpV2 `pv.sdotsp.b`, one a cycle) does: the inner
/// kernels' peak is the cores times this (the report's reference for a layer's MAC/cycle).
pub const SIMD_MACS_PER_CORE_CYCLE: u32 = 4;
/// Transfers the platform layers (C and Rust) track in flight at once.
pub const MAX_IN_FLIGHT: u32 = 8;

/// `n` rounded up to whole 32-bit words.
pub const fn round4(n: u32) -> u32 {
    (n + 3) & !3
}

/// Where the parts of a conv call's im2col buffer lie, as offsets from its start: the columns
/// ([`Columns`]: each core's own, or one per pixel shared by all), then (when a weight row is
/// not whole words) the call's weight rows padded to words, then (window mode) the channels'
/// requantization windows.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Im2colLayout {
    /// Bytes from one core's columns to the next's (shared columns: from one pixel's column to
    /// the next's).
    pub per_core: u32,
    pub packed_weights: u32,
    pub windows: u32,
    /// Bytes of the whole buffer.
    pub bytes: u32,
}

/// The im2col columns a conv call's buffer holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Columns {
    /// Each of `cores` cores `each` columns of its own ([`im2col_columns`]).
    PerCore { cores: u32, each: u32 },
    /// One column for each of the call's `pixels` conv pixels, built once and read by every
    /// core (the grid split).
    Shared { pixels: u32 },
}

/// How a call's cores share an im2col conv: the numbers `ConvArgs::split` and the C kernels'
/// `split` field carry.
#[repr(u32)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum CoreSplit {
    /// Runs of pixel pairs, all channels; each core its own columns.
    #[default]
    Pixels = 0,
    /// Runs of 4-channel blocks of every pixel; each core its own columns of every pixel.
    Channels = 1,
    /// Every pixel's column built once (a share by each core), then runs of the
    /// (pixel pair, channel block) grid.
    Grid = 2,
}

/// The im2col buffer of a conv call with `taps` taps per output (`k_h·k_w·cin`) for `out_c`
/// output channels, holding `columns`, with the window table when `windows`. Saturating: a
/// plan file's figures may be anything, and a saturated size never fits.
pub const fn im2col_layout(taps: u32, columns: Columns, out_c: u32, windows: bool) -> Im2colLayout {
    let padded = round4(if taps > u32::MAX - 3 { u32::MAX - 3 } else { taps });
    let (per_core, packed_weights) = match columns {
        Columns::PerCore { cores, each } => {
            let per_core = each.saturating_mul(padded);
            (per_core, cores.saturating_mul(per_core))
        }
        Columns::Shared { pixels } => (padded, pixels.saturating_mul(padded)),
    };
    let weight_copy = if padded == taps { 0 } else { out_c.saturating_mul(padded) };
    let window_start = packed_weights.saturating_add(weight_copy);
    let table = if windows { out_c.saturating_mul(WINDOW_BYTES_PER_CHANNEL) } else { 0 };
    Im2colLayout { per_core, packed_weights, windows: window_start, bytes: window_start.saturating_add(table) }
}

/// The columns of a call split `split` on `cores` cores, `each` columns a core when they are
/// its own ([`im2col_columns`]), `pixels` conv pixels in the call.
pub const fn columns_of(split: CoreSplit, cores: u32, each: u32, pixels: u32) -> Columns {
    match split {
        CoreSplit::Grid => Columns::Shared { pixels },
        CoreSplit::Pixels | CoreSplit::Channels => Columns::PerCore { cores, each },
    }
}

/// Whether a call may take the grid split: its columns are a pair's (not a fused pool's four).
pub const fn grid_applies(each: u32) -> bool {
    each == PIXEL_BLOCK
}

/// Whether a conv can take the im2col path: one group (every output reads every input channel)
/// and a 32-bit accumulator that stays exact.
pub const fn im2col_applies(groups: u32, taps: u32) -> bool {
    groups == 1 && taps <= MAX_EXACT_TERMS
}

/// Whether a conv's max-pool (kernel and stride, `[k_h, k_w, s_h, s_w]`) is fused on the
/// accumulators — each window's largest accumulator requantized once — instead of pooling
/// the conv's tile afterwards (the same values either way: the requantization is monotonic).
pub const fn pool_fused_on_accumulators(pool: [u32; 4], taps: u32) -> bool {
    pool[0] == 2 && pool[1] == 2 && pool[2] == 2 && pool[3] == 2 && taps <= FUSED_POOL_MAX_TAPS
}

/// The im2col columns each core of a conv call gathers: a fused pool's window, else a pair.
pub const fn im2col_columns(pool: Option<[u32; 4]>, taps: u32) -> u32 {
    match pool {
        Some(p) if pool_fused_on_accumulators(p, taps) => FUSED_POOL_PIXEL_BLOCK,
        _ => PIXEL_BLOCK,
    }
}

/// The extremes of `Σ w·x` over inputs in `[x_lo, x_hi]` for one output's weights, each tap
/// possibly a zero of the padding.
pub fn accumulator_range(weights: impl IntoIterator<Item = i64>, x_lo: i64, x_hi: i64) -> (i128, i128) {
    weights.into_iter().fold((0i128, 0i128), |(lo, hi), w| {
        let (a, b) = (w as i128 * x_lo as i128, w as i128 * x_hi as i128);
        (lo + a.min(b).min(0), hi + a.max(b).max(0))
    })
}

/// `κ·acc + λ` at both ends of `[acc_lo, acc_hi]` fits an `i32` (then everywhere between).
pub fn affine_fits_i32(k: i64, l: i64, (acc_lo, acc_hi): (i128, i128)) -> bool {
    let fits = |acc: i128| i32::try_from(k as i128 * acc + l as i128).is_ok();
    fits(acc_lo) && fits(acc_hi)
}

/// `κ·acc + λ` at both ends of `[acc_lo, acc_hi]` fits an `i64`.
pub fn affine_fits_i64(k: i64, l: i64, (acc_lo, acc_hi): (i128, i128)) -> bool {
    let fits = |acc: i128| i64::try_from(k as i128 * acc + l as i128).is_ok();
    fits(acc_lo) && fits(acc_hi)
}

/// The shifts the split form (the 64-bit value in 32-bit halves) and the window form compute.
pub const fn shift_in_halves(shift: u32) -> bool {
    shift >= 1 && shift <= 31
}

/// Whether one channel's window arithmetic is exact: κ ≠ 0 and |κ| ≤ 2^d (the clamped ends
/// still give the saturated outputs), outputs within ±255, `(hi − lo)·2^d + |κ|` below 2³²,
/// and both window ends (as the kernels find them) inside `i32`.
pub fn window_fits(k: i64, l: i64, lo: i64, hi: i64, shift: u32) -> bool {
    if !shift_in_halves(shift) || !(-255..=255).contains(&lo) || !(-255..=255).contains(&hi) || lo > hi || k == 0 {
        return false;
    }
    let (k, l, step) = (k as i128, l as i128, 1i128 << shift);
    let span = (hi as i128 - lo as i128) * step;
    let (end_lo, end_hi) = window_ends(k, l, lo as i128, hi as i128, step);
    k.abs() <= step && span + k.abs() < 1i128 << 32 && i32::try_from(end_lo).is_ok() && i32::try_from(end_hi).is_ok()
}

/// The window `[lo_acc, hi_acc]` of one channel as the kernels compute it (`Window::of`).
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

/// The lines of `fn_abi.h`: the constants above as the C kernels read them.
pub fn c_header_lines() -> [(&'static str, u32, &'static str); 10] {
    [
        ("FN_COUT_BLOCK", COUT_BLOCK, "output channels per pass of the 4x2 kernel"),
        ("FN_PIXEL_BLOCK", PIXEL_BLOCK, "output pixels per pass: im2col columns per core"),
        ("FN_FUSED_POOL_PIXEL_BLOCK", FUSED_POOL_PIXEL_BLOCK, "im2col columns per core of a fused 2x2 pool"),
        ("FN_WINDOW_BYTES", WINDOW_BYTES_PER_CHANNEL, "L1 bytes of one channel's requantization window"),
        ("FN_FUSED_POOL_MAX_TAPS", FUSED_POOL_MAX_TAPS, "taps up to which a 2x2/2 pool is fused on the accumulators"),
        ("FN_MAX_EXACT_TERMS", MAX_EXACT_TERMS, "8-bit products a 32-bit sum holds exactly"),
        ("FN_MAX_IN_FLIGHT", MAX_IN_FLIGHT, "transfers the platform layer tracks at once"),
        ("FN_SPLIT_PIXELS", CoreSplit::Pixels as u32, "split: runs of pixel pairs, each core its own columns"),
        ("FN_SPLIT_CHANNELS", CoreSplit::Channels as u32, "split: runs of channel blocks of every pixel"),
        ("FN_SPLIT_GRID", CoreSplit::Grid as u32, "split: shared columns, runs of the (pair, block) grid"),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The window arithmetic (as `Window::out` runs it) against the exact 64-bit
    /// requantization, for every accumulator around both window ends, κ of both signs.
    #[test]
    fn the_window_arithmetic_is_exact_wherever_it_is_allowed() {
        let cases =
            [(98_304i64 >> 4, -1_234_567i64, 20u32), (-(75_776 >> 1), 3_000_000, 22), (1 << 20, 0, 20), (-1, 5, 1)];
        for (k, l, d) in cases {
            let (lo, hi) = (0i64, 255i64);
            assert!(window_fits(k, l, lo, hi, d), "case {k} {l} {d}");
            let (a, b) = window_ends(k as i128, l as i128, lo as i128, hi as i128, 1i128 << d);
            let (a, b) = (a as i64, b as i64);
            let around = |c: i64| c - 300..c + 300;
            for acc in around(a).chain(around(b)).chain(around(0)) {
                let exact = ((k * acc + l) >> d).clamp(lo, hi);
                let clamped = acc.max(a).min(b) as i32;
                let l_shifted = (l as u32).wrapping_sub((lo as u32) << d);
                let got = lo + ((k as u32).wrapping_mul(clamped as u32).wrapping_add(l_shifted) >> d) as i64;
                assert_eq!(got, exact, "k {k} l {l} d {d} acc {acc}");
            }
        }
    }

    #[test]
    fn the_accumulator_range_covers_padding_and_both_signs() {
        assert_eq!(accumulator_range([2, -3], 0, 255), (-765, 510));
        // A tap in the padding reads 0 even when the activations cannot.
        assert_eq!(accumulator_range([1], 10, 20), (0, 20));
    }

    #[test]
    fn windows_need_nonzero_kappa_within_one_step_and_outputs_within_32_bits() {
        assert!(window_fits(3 << 10, 7, 0, 255, 20) && window_fits(-5 << 10, -9, 0, 255, 20));
        assert!(!window_fits(0, 0, 0, 255, 20));
        assert!(!window_fits(1 << 21, 0, 0, 255, 20));
        assert!(!window_fits(1, 0, 0, 255, 25));
        // A tiny κ puts the window's ends beyond i32.
        assert!(!window_fits(1, 0, 0, 255, 24));
        assert!(!window_fits(1, 0, 0, 255, 0) && !window_fits(1, 0, 0, 255, 32));
    }

    #[test]
    fn the_im2col_buffer_holds_columns_padded_weights_and_windows() {
        // 27 taps pad to 28: 2 columns of 28 B on each of 8 cores, 16 rows of 28 B, 16 windows.
        let l = im2col_layout(27, Columns::PerCore { cores: 8, each: PIXEL_BLOCK }, 16, true);
        assert_eq!((l.per_core, l.packed_weights, l.windows, l.bytes), (56, 448, 448 + 448, 448 + 448 + 128));
        // Whole words: no weight copy; no windows.
        assert_eq!(im2col_layout(32, Columns::PerCore { cores: 2, each: PIXEL_BLOCK }, 16, false).bytes, 128);
        let huge = Columns::PerCore { cores: u32::MAX, each: PIXEL_BLOCK };
        assert_eq!(im2col_layout(u32::MAX, huge, u32::MAX, true).bytes, u32::MAX);
        // Shared columns: one per pixel, one column's bytes apart, whatever the cores.
        let shared = im2col_layout(27, Columns::Shared { pixels: 6 }, 16, false);
        assert_eq!((shared.per_core, shared.packed_weights, shared.bytes), (28, 168, 168 + 16 * 28));
        // A fused pool's cores gather the window's four columns.
        let fused = Columns::PerCore { cores: 8, each: im2col_columns(Some([2, 2, 2, 2]), 25) };
        assert_eq!(im2col_layout(25, fused, 32, false).per_core, 112);
        assert_eq!(im2col_columns(Some([3, 3, 2, 2]), 25), PIXEL_BLOCK);
        assert_eq!(im2col_columns(Some([2, 2, 2, 2]), FUSED_POOL_MAX_TAPS + 1), PIXEL_BLOCK);
    }
}
