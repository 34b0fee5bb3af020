//! Convolution tiles on L1, split over the layer's cores. As PULP-NN does (and the C kernels):
//! each core gathers two output pixels' receptive fields into its im2col columns, then a 4x2
//! kernel dots them with four output channels' weight rows at a time. Depthwise and grouped
//! convs take direct loops. A fused 2x2/2 max-pool is taken on the accumulators (one
//! requantization per pooled output; its cores gather the window's four columns), with a direct
//! 4-pixel × 4-channel kernel for one-channel 5x5/2 windows; every path gives the same bits.

use super::arith::{Rq32, Window, read_i32, requantize, requantize_split, requantize32, share};
use super::dot::{dot, dot_4x1, dot_4x2};
use super::{i32_at, int_at};
use crate::abi::{self, round4};
use crate::args::{ConvArgs, CoreSplit, PoolArgs, Requant, RequantMode};
use crate::shared::SharedL1;

/// How `fn conv` runs a call: its forks, in order.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ConvPath {
    /// im2col + 4x2 kernel (after `prepare` when set), then the pool kernel on the scratch tile
    /// if the conv has one.
    Im2col { prepare: bool },
    /// The 2x2/2 pool fused on the accumulators (after `prepare` when set).
    FusedPool { prepare: bool },
    /// Direct loops, then the pool kernel if any.
    Rows,
}

pub fn out_h(a: &ConvArgs) -> u32 {
    (a.in_h + a.pads[0] + a.pads[2] - ((a.k_h - 1) * a.d_h + 1)) / a.s_h + 1
}

pub fn out_w(a: &ConvArgs) -> u32 {
    (a.in_w + a.pads[1] + a.pads[3] - ((a.k_w - 1) * a.d_w + 1)) / a.s_w + 1
}

/// Taps of one output pixel (one group).
fn taps(a: &ConvArgs) -> u32 {
    a.k_h * a.k_w * a.in_c
}

/// The forks the plan's path takes in this build (the plan decided im2col or direct loops;
/// `Network::new` checked the path's preconditions).
pub fn path(a: &ConvArgs) -> ConvPath {
    if !a.uses_im2col {
        return ConvPath::Rows;
    }
    let n = taps(a);
    let prepare = n != round4(n) || a.requant_mode == RequantMode::Window || a.split == CoreSplit::Grid;
    match a.pool {
        Some(p) if abi::pool_fused_on_accumulators(p.shape(), n) => ConvPath::FusedPool { prepare },
        _ => ConvPath::Im2col { prepare },
    }
}

/// The im2col buffer's parts (`abi::im2col_layout`, placed by the lowering): each core's two
/// columns, then (when a weight row is not whole words) the tile's weights with every row
/// padded, then the window table.
fn packed_weights(a: &ConvArgs) -> usize {
    a.im2col_weights as usize
}

fn window_table(a: &ConvArgs) -> usize {
    a.im2col_windows as usize
}

/// Core `core`'s im2col columns.
fn columns(a: &ConvArgs, core: u32) -> usize {
    (a.im2col + core * a.im2col_core_bytes) as usize
}

/// What a call does before its im2col kernel, split by output channel: the weight rows padded
/// to whole words when they are not, the requantization windows; and for a grid split, split by
/// pixel, every pixel's column (the buffer the grid's cores all read).
pub fn prepare(a: &ConvArgs, team: u32, core: u32, l1: &SharedL1<'_>) {
    if a.split == CoreSplit::Grid {
        let (wo, n4) = (out_w(a), round4(taps(a)));
        let g = Geometry::of(a);
        let (lo, hi) = share(out_h(a) * wo, core, team);
        for i in lo..hi {
            column(a, &g, l1, i / wo, i % wo, a.im2col as usize + (i * n4) as usize, n4);
        }
    }
    let (n, n4) = (taps(a), round4(taps(a)));
    let (nu, n4u) = (n as usize, n4 as usize);
    let (src, dst) = (a.weights as usize, packed_weights(a));
    let table = window_table(a);
    let windows = a.requant_mode == RequantMode::Window;
    let (lo, hi) = share(a.out_c, core, team);
    for co in lo as usize..hi as usize {
        if n != n4 {
            l1.copy(src + co * nu, dst + co * n4u, nu);
            l1.write(dst + co * n4u + nu, n4u - nu).fill(0);
        }
        if windows {
            let k = i32_at(l1, a.kappa as usize + 4 * co);
            let l = i32_at(l1, a.lambda as usize + 4 * co);
            let w = Window::of(i64::from(k), i64::from(l), &a.rq);
            l1.write(table + 8 * co, 8).copy_from_slice(&w.to_bytes());
        }
    }
}

/// What a conv's outputs need for requantization, gathered once per call.
struct ConvRq {
    mode: RequantMode,
    kappa: usize,
    lambda: usize,
    param_bytes: u32,
    windows: usize,
    r32: Rq32,
    /// `lo << shift`, modulo 2³².
    lo_shifted: u32,
    wide: Requant,
}

impl ConvRq {
    fn of(a: &ConvArgs) -> ConvRq {
        let r32 = Rq32::of(&a.rq);
        ConvRq {
            mode: a.requant_mode,
            kappa: a.kappa as usize,
            lambda: a.lambda as usize,
            param_bytes: a.param_bytes,
            windows: window_table(a),
            r32,
            lo_shifted: (r32.lo as u32) << r32.shift,
            wide: a.rq,
        }
    }

    /// Whether the requantization of channels `co .. co + group` decreases with the accumulator
    /// (κ < 0); four word loads when κ is 32-bit.
    #[inline(always)]
    fn falls4(&self, l1: &SharedL1<'_>, co: usize, group: usize) -> [bool; 4] {
        if self.param_bytes == 4 {
            return words::<4>(l1, self.kappa + 4 * co, group).map(|k| k < 0);
        }
        let pb = self.param_bytes as usize;
        core::array::from_fn(|j| j < group && int_at(l1, self.kappa + (co + j) * pb, self.param_bytes) < 0)
    }

    /// The outputs of channels `co .. co + group` from their accumulators: one pixel's at
    /// `out + j` from `acc[j]`, and (`second` set) the next pixel's at `out + second + j` from
    /// `acc[4 + j]`. The mode is tested once per group, the parameters read as four words.
    #[inline(always)]
    fn store(&self, l1: &SharedL1<'_>, out: usize, second: Option<usize>, co: usize, group: usize, acc: &[i32; 8]) {
        let r = self.r32;
        // One pixel's outputs, then the second's, from `y(channel, acc)`.
        #[inline(always)]
        fn pixels(
            l1: &SharedL1<'_>,
            (out, second, group): (usize, Option<usize>, usize),
            acc: &[i32; 8],
            y: impl Fn(usize, i32) -> u8,
        ) {
            write_group(l1, out, group, |j| y(j, acc[j]));
            if let Some(s) = second {
                write_group(l1, out + s, group, |j| y(j, acc[4 + j]));
            }
        }
        let at = (out, second, group);
        match self.mode {
            RequantMode::Narrow => {
                let (k, l) = (words::<4>(l1, self.kappa + 4 * co, group), words::<4>(l1, self.lambda + 4 * co, group));
                pixels(l1, at, acc, |j, a| {
                    requantize32((k[j] as u32).wrapping_mul(a as u32).wrapping_add(l[j] as u32) as i32, r) as u8
                });
            }
            RequantMode::Window => {
                let (k, l) = (words::<4>(l1, self.kappa + 4 * co, group), words::<4>(l1, self.lambda + 4 * co, group));
                // The table's (lo_acc, hi_acc) pairs of the group, as words.
                let t: [i32; 8] = words(l1, self.windows + 8 * co, 2 * group);
                let w: [Window; 4] = core::array::from_fn(|j| Window { lo_acc: t[2 * j], hi_acc: t[2 * j + 1] });
                let lo = self.lo_shifted;
                pixels(l1, at, acc, |j, a| w[j].out(a, k[j] as u32, (l[j] as u32).wrapping_sub(lo), r));
            }
            RequantMode::Split => {
                let (k, l) = (words::<4>(l1, self.kappa + 4 * co, group), words::<4>(l1, self.lambda + 4 * co, group));
                pixels(l1, at, acc, |j, a| requantize_split(k[j], a, l[j], r) as u8);
            }
            RequantMode::Wide => {
                let pb = self.param_bytes;
                let kl: [(i64, i64); 4] = core::array::from_fn(|j| {
                    let c = (co + j.min(group - 1)) * pb as usize;
                    (int_at(l1, self.kappa + c, pb), int_at(l1, self.lambda + c, pb))
                });
                pixels(l1, at, acc, |j, a| requantize(kl[j].0 * i64::from(a) + kl[j].1, &self.wide) as u8);
            }
        }
    }
}

/// `count` (up to N) little-endian int32 values from `at` (the rest 0): word loads and one
/// bounds check for a whole group.
#[inline(always)]
fn words<const N: usize>(l1: &SharedL1<'_>, at: usize, count: usize) -> [i32; N] {
    if count >= N {
        // The whole group: one slice of a length known here, so the word loads need no checks.
        let b = l1.read(at, 4 * N);
        return core::array::from_fn(|j| read_i32(b, 4 * j));
    }
    let b = l1.read(at, 4 * count);
    core::array::from_fn(|j| if j < count { read_i32(b, 4 * j) } else { 0 })
}

/// Output bytes `out .. out + group` from `y(j)`, with one bounds check.
#[inline(always)]
fn write_group(l1: &SharedL1<'_>, out: usize, group: usize, y: impl Fn(usize) -> u8) {
    for (j, b) in l1.write(out, group).iter_mut().enumerate() {
        *b = y(j);
    }
}

/// Which output pixels' windows lie wholly inside the tile (oy in `oy_lo..=oy_hi`, ox in
/// `ox_lo..=ox_hi`; empty when lo > hi), with the input's row bytes, a kernel row's bytes and
/// the input bytes between kernel rows.
struct Geometry {
    oy_lo: u32,
    oy_hi: u32,
    ox_lo: u32,
    ox_hi: u32,
    in_row: u32,
    row: u32,
    stride: u32,
}

impl Geometry {
    fn of(a: &ConvArgs) -> Geometry {
        let first = |pad: u32, s: u32| pad.div_ceil(s);
        // The last output index whose window ends inside n, if any.
        let last = |n: u32, pad: u32, span: u32, s: u32| (n + pad > span).then(|| (n + pad - span - 1) / s);
        let h = last(a.in_h, a.pads[0], (a.k_h - 1) * a.d_h, a.s_h);
        let w = last(a.in_w, a.pads[1], (a.k_w - 1) * a.d_w, a.s_w);
        let mut g = Geometry {
            oy_lo: first(a.pads[0], a.s_h),
            oy_hi: h.unwrap_or(0),
            ox_lo: first(a.pads[1], a.s_w),
            ox_hi: w.unwrap_or(0),
            in_row: a.in_w * a.in_c,
            row: a.k_w * a.in_c,
            stride: a.d_h * a.in_w * a.in_c,
        };
        // Dilated rows are not one run: those windows take the general path.
        if h.is_none() || w.is_none() || a.d_w != 1 {
            (g.oy_lo, g.oy_hi) = (1, 0);
        }
        g
    }

    fn inside(&self, oy: u32, ox: u32) -> bool {
        oy >= self.oy_lo && oy <= self.oy_hi && ox >= self.ox_lo && ox <= self.ox_hi
    }
}

/// Output pixel (oy, ox)'s receptive field as the column at `col` of `n4` bytes, HWC order like
/// a weight row; taps in the padding and the tail past the taps are zeros.
fn column(a: &ConvArgs, g: &Geometry, l1: &SharedL1<'_>, oy: u32, ox: u32, col: usize, n4: u32) {
    let x = a.input as usize;
    if g.inside(oy, ox) {
        // Wholly inside: `k_h` runs of a kernel row, `stride` apart.
        let (row, stride) = (g.row as usize, g.stride as usize);
        let mut src = x + ((oy * a.s_h - a.pads[0]) * g.in_row + (ox * a.s_w - a.pads[1]) * a.in_c) as usize;
        let end = col + n4 as usize;
        l1.write(end - 4, 4).fill(0);
        let mut at = col;
        for _ in 0..a.k_h {
            copy_run(l1, src, at, row);
            src += stride;
            at += row;
        }
        return;
    }
    let (c, row) = (a.in_c as usize, (a.k_w * a.in_c) as usize);
    let c0 = (ox * a.s_w) as i32 - a.pads[1] as i32;
    let c1 = c0 + ((a.k_w - 1) * a.d_w) as i32;
    let inside_w = a.d_w == 1 && c0 >= 0 && c1 < a.in_w as i32;
    let mut at = col;
    for ky in 0..a.k_h {
        let r = (oy * a.s_h + ky * a.d_h) as i32 - a.pads[0] as i32;
        let inside_h = r >= 0 && r < a.in_h as i32;
        if inside_w && inside_h {
            copy_run(l1, x + ((r as u32 * a.in_w + c0 as u32) * a.in_c) as usize, at, row);
            at += row;
            continue;
        }
        for kx in 0..a.k_w {
            let cx = (ox * a.s_w + kx * a.d_w) as i32 - a.pads[1] as i32;
            if !inside_h || cx < 0 || cx >= a.in_w as i32 {
                l1.write(at, c).fill(0);
            } else {
                copy_run(l1, x + ((r as u32 * a.in_w + cx as u32) * a.in_c) as usize, at, c);
            }
            at += c;
        }
    }
    l1.write(at, col + n4 as usize - at).fill(0);
}

/// `n` bytes from `src` to `dst` within L1 (the regions never overlap).
#[inline(always)]
fn copy_run(l1: &SharedL1<'_>, src: usize, dst: usize, n: usize) {
    let (from, to) = (l1.read(src, n), l1.write(dst, n));
    if n <= 8 {
        // Bytes one by one: a short run is cheaper than the call to memcpy.
        for (d, s) in to.iter_mut().zip(from) {
            *d = *s;
        }
    } else {
        to.copy_from_slice(from);
    }
}

/// A dense conv by im2col + 4x2 kernel: core `core`'s pixel pairs (or 4-channel blocks, or
/// run of the grid's (pair, block) items on the columns `prepare` built).
pub fn im2col(a: &ConvArgs, team: u32, core: u32, l1: &SharedL1<'_>) {
    let (n, n4) = (taps(a), round4(taps(a)));
    let (ho, wo, oc) = (out_h(a), out_w(a), a.out_c);
    let w = if n == n4 { a.weights as usize } else { packed_weights(a) };
    let dst = if a.pool.is_some() { a.scratch } else { a.out } as usize;
    let blocks = Blocks { l1, rq: ConvRq::of(a), w, n4: n4 as usize, oc };
    let pixels = ho * wo;
    if a.split == CoreSplit::Grid {
        // Pair-major, so that a core's consecutive items mostly share their columns.
        let groups = oc.div_ceil(abi::COUT_BLOCK);
        let (lo, hi) = share(pixels.div_ceil(2) * groups, core, team);
        for item in lo..hi {
            let (pair, block) = (item / groups, item % groups);
            let i = 2 * pair;
            let p = a.im2col as usize + (i * n4) as usize;
            let co = block * abi::COUT_BLOCK;
            blocks.run(p, i + 1 < pixels, dst + (i * oc) as usize, co, (co + abi::COUT_BLOCK).min(oc));
        }
        return;
    }
    let p = columns(a, core);
    let q = p + n4 as usize;
    let (mut first, mut last, mut c_lo, mut c_hi) = (0, pixels, 0, oc);
    if a.split == CoreSplit::Channels {
        let block = abi::COUT_BLOCK;
        let (lo, hi) = share(oc.div_ceil(block), core, team);
        (c_lo, c_hi) = (lo * block, (hi * block).min(oc));
        if c_lo >= c_hi {
            last = 0;
        }
    } else {
        let (lo, hi) = share(pixels.div_ceil(2), core, team);
        (first, last) = (2 * lo, (2 * hi).min(pixels));
    }
    let g = Geometry::of(a);
    let (mut oy, mut ox) = (first.checked_div(wo).unwrap_or(0), first.checked_rem(wo).unwrap_or(0));
    let mut i = first;
    while i < last {
        // The pair's second pixel may start the next row.
        let (mut oy2, mut ox2) = (oy, ox + 1);
        if ox2 == wo {
            (oy2, ox2) = (oy + 1, 0);
        }
        let two = i + 1 < last;
        column(a, &g, l1, oy, ox, p, n4);
        if two {
            column(a, &g, l1, oy2, ox2, q, n4);
        }
        (oy, ox) = (oy2, ox2 + 1);
        if ox == wo {
            (oy, ox) = (oy + 1, 0);
        }
        blocks.run(p, two, dst + (i * oc) as usize, c_lo, c_hi);
        i += 2;
    }
}

/// What the 4x2 kernel's passes over one pixel pair read: the weights (`n4` bytes a row), the
/// requantization, the tile's channels.
struct Blocks<'a, 'l> {
    l1: &'a SharedL1<'l>,
    rq: ConvRq,
    w: usize,
    n4: usize,
    oc: u32,
}

impl Blocks<'_, '_> {
    /// Channels `c_lo .. c_hi` of the pair whose first column is at `p` (the second follows it
    /// when `two`), outputs from `out` (the first pixel's channel 0).
    #[inline(always)]
    fn run(&self, p: usize, two: bool, out: usize, c_lo: u32, c_hi: u32) {
        let (l1, n4u, oc) = (self.l1, self.n4, self.oc);
        let second = if two { p + n4u } else { p };
        let mut co = c_lo;
        while co < c_hi {
            let group = (c_hi - co).min(4) as usize;
            let wrow = self.w + co as usize * n4u;
            let acc = if group == 4 {
                if !two && !cfg!(feature = "xpulpv2") {
                    dot_4x1(l1.read(p, n4u), l1.read(wrow, 4 * n4u), n4u)
                } else {
                    dot_4x2(l1.read(p, n4u), l1.read(second, n4u), l1.read(wrow, 4 * n4u), n4u)
                }
            } else {
                short_group(l1, p, second, wrow, n4u, group)
            };
            self.rq.store(l1, out + co as usize, two.then_some(oc as usize), co as usize, group, &acc);
            co += 4;
        }
    }
}

/// Columns `p` and `q` against the `group` (under 4) weight rows from `wrow`: the 4x2 kernel's
/// accumulators for a tile's last, short channel group.
fn short_group(l1: &SharedL1<'_>, p: usize, q: usize, wrow: usize, n4: usize, group: usize) -> [i32; 8] {
    let mut acc = [0i32; 8];
    let (x, y) = (l1.read(p, n4), l1.read(q, n4));
    for j in 0..group.min(4) {
        let row = l1.read(wrow + j * n4, n4);
        acc[j] = dot(x, row);
        acc[4 + j] = dot(y, row);
    }
    acc
}

/// The quad's 7x7 input patch for a one-channel 5x5/2 conv (rows `oy·2 - pad_t ..`, columns
/// `ox·2 - pad_l ..`), zeros where it leaves the tile, at `patch`.
fn quad_patch(a: &ConvArgs, l1: &SharedL1<'_>, oy: u32, ox: u32, inside: bool, patch: usize) {
    let x = a.input as usize;
    let (r0, c0) = ((oy * 2) as i32 - a.pads[0] as i32, (ox * 2) as i32 - a.pads[1] as i32);
    if inside {
        let src = x + (r0 as u32 * a.in_w + c0 as u32) as usize;
        for r in 0..7 {
            // A row as one 7-byte value: two bounds checks, not two a byte, and no memcpy call.
            let Some(&row) = l1.read(src + r * a.in_w as usize, 7).first_chunk::<7>() else { return };
            l1.write(patch + 7 * r, 7).copy_from_slice(&row);
        }
        return;
    }
    for r in 0..7i32 {
        let y = r0 + r;
        let row = l1.write(patch + 7 * r as usize, 7);
        for (c, out) in (0..7i32).zip(row.iter_mut()) {
            let z = c0 + c;
            let inside = y >= 0 && y < a.in_h as i32 && z >= 0 && z < a.in_w as i32;
            *out = if inside { l1.get(x + (y as u32 * a.in_w + z as u32) as usize) } else { 0 };
        }
    }
}

/// One tap (ky, kx) of the 5x5/2 quad: four channels' weights (25 apart) against the quad's four
/// pixels, read from the 7x7 patch — pixel (0, 0)'s window at the patch's corner, (0, 1)'s two
/// bytes on, (1, 0)'s two rows down. Expanded per tap, so every offset is a constant and the 16
/// accumulators stay in registers.
macro_rules! quad_taps {
    ($x:ident, $w:ident, $a:ident; $(($ky:literal, $kx:literal)),*) => {$({
        const T: usize = $ky * 5 + $kx;
        const AT: usize = $ky * 7 + $kx;
        super::dot::quad_tap(&mut $x, &mut $w, T, [AT, AT + 2, AT + 14, AT + 16], &mut $a);
    })*};
}

/// The 5x5/2 one-channel conv's 2x2 quad of pixels × 4 channels from its 7x7 patch: acc[4c + j]
/// is channel c of pixel j (00, 01, 10, 11).
#[inline(always)]
fn quad_5x5s2(x: &[u8], w: &[u8]) -> [i32; 16] {
    let (Some(x), Some(w)) = (x.first_chunk::<49>(), w.first_chunk::<100>()) else { return [0; 16] };
    let (mut x, mut w) = (x.as_ptr(), w.as_ptr());
    let mut a = [0i32; 16];
    quad_taps!(x, w, a;
        (0, 0), (0, 1), (0, 2), (0, 3), (0, 4), (1, 0), (1, 1), (1, 2), (1, 3), (1, 4),
        (2, 0), (2, 1), (2, 2), (2, 3), (2, 4), (3, 0), (3, 1), (3, 2), (3, 3), (3, 4),
        (4, 0), (4, 1), (4, 2), (4, 3), (4, 4));
    a
}

/// A conv with its 2x2/2 max-pool fused: each pool window's four conv pixels accumulate
/// together and only the pooled accumulator is requantized. The requantization is monotonic in
/// the accumulator (non-decreasing for κ ≥ 0, else non-increasing), so requantizing the
/// window's largest (smallest) accumulator gives the largest output, bit for bit.
pub fn fused_pool(a: &ConvArgs, team: u32, core: u32, l1: &SharedL1<'_>) {
    let (n, n4) = (taps(a), round4(taps(a)));
    let (nu, n4u, oc) = (n as usize, n4 as usize, a.out_c);
    let w_raw = a.weights as usize;
    let w = if n == n4 { a.weights as usize } else { packed_weights(a) };
    let p = columns(a, core);
    let q = p + n4u;
    let rq = ConvRq::of(a);
    let g = Geometry::of(a);
    let direct =
        a.in_c == 1 && a.k_h == 5 && a.k_w == 5 && a.s_h == 2 && a.s_w == 2 && a.d_h == 1 && a.d_w == 1 && 2 * n4 >= 49;
    let (lo, hi) = share(a.out_h * a.out_w, core, team);
    for i in lo..hi {
        let (py, px) = (i / a.out_w, i % a.out_w);
        let (oy, ox) = (2 * py, 2 * px);
        let out = (a.out + i * oc) as usize;
        if direct {
            let inside_all = g.inside(oy, ox) && g.inside(oy + 1, ox + 1);
            quad_patch(a, l1, oy, ox, inside_all, p);
        }
        let mut co = 0;
        while co < oc {
            let group = (oc - co).min(4) as usize;
            let cu = co as usize;
            let acc = if direct && group == 4 {
                quad_5x5s2(l1.read(p, 49), l1.read(w_raw + cu * nu, 100))
            } else {
                // The four pixels through the columns, two at a time (pixel j in row j / 2).
                let mut acc = [0i32; 16];
                for j in [0usize, 2] {
                    let y = oy + j as u32 / 2;
                    column(a, &g, l1, y, ox, p, n4);
                    column(a, &g, l1, y, ox + 1, q, n4);
                    let wrow = w + cu * n4u;
                    let pair = if group == 4 {
                        dot_4x2(l1.read(p, n4u), l1.read(q, n4u), l1.read(wrow, 4 * n4u), n4u)
                    } else {
                        short_group(l1, p, q, wrow, n4u, group)
                    };
                    for c in 0..group {
                        acc[4 * c + j] = pair[c];
                        acc[4 * c + j + 1] = pair[4 + c];
                    }
                }
                acc
            };
            let falls = rq.falls4(l1, cu, group);
            let pooled: [i32; 8] = core::array::from_fn(|c| {
                let v = [acc[(4 * c) % 16], acc[(4 * c + 1) % 16], acc[(4 * c + 2) % 16], acc[(4 * c + 3) % 16]];
                match (c < group, falls[c % 4]) {
                    (false, _) => 0,
                    (true, true) => v[0].min(v[1]).min(v[2]).min(v[3]),
                    (true, false) => v[0].max(v[1]).max(v[2]).max(v[3]),
                }
            });
            rq.store(l1, out + cu, None, cu, group, &pooled);
            co += 4;
        }
    }
}

/// Direct loops for what im2col does not cover (depthwise, grouped), split by output rows.
pub fn rows(a: &ConvArgs, team: u32, core: u32, l1: &SharedL1<'_>) {
    let (x, w) = (a.input as usize, a.weights as usize);
    let (ho, wo, pb) = (out_h(a), out_w(a), a.param_bytes);
    let dst = if a.pool.is_some() { a.scratch } else { a.out } as usize;
    let (lo, hi) = share(ho, core, team);
    for oy in lo..hi {
        for ox in 0..wo {
            for co in 0..a.out_c {
                let ci_base = if a.depthwise { co } else { ((a.out_c0 + co) / a.cout_g.max(1)) * a.cin_g };
                let mut acc = 0i64;
                for ky in 0..a.k_h {
                    let r = (oy * a.s_h + ky * a.d_h) as i32 - a.pads[0] as i32;
                    if r < 0 || r >= a.in_h as i32 {
                        continue;
                    }
                    for kx in 0..a.k_w {
                        let c = (ox * a.s_w + kx * a.d_w) as i32 - a.pads[1] as i32;
                        if c < 0 || c >= a.in_w as i32 {
                            continue;
                        }
                        let px = x + ((r as u32 * a.in_w + c as u32) * a.in_c + ci_base) as usize;
                        let pw = w + (((co * a.k_h + ky) * a.k_w + kx) * a.cin_g) as usize;
                        let n = a.cin_g as usize;
                        for (&x, &w) in l1.read(px, n).iter().zip(l1.read(pw, n)) {
                            acc += i64::from(x) * i64::from(w as i8);
                        }
                    }
                }
                let at = (co * pb) as usize;
                let v = int_at(l1, a.kappa as usize + at, pb) * acc + int_at(l1, a.lambda as usize + at, pb);
                l1.set(dst + ((oy * wo + ox) * a.out_c + co) as usize, requantize(v, &a.rq) as u8);
            }
        }
    }
}

/// The pool kernel over the conv tile in the scratch buffer, for a conv whose pool is not
/// fused.
pub fn pool_of(a: &ConvArgs) -> Option<PoolArgs> {
    let p = a.pool?;
    Some(PoolArgs {
        input: a.scratch,
        out: a.out,
        in_h: out_h(a),
        in_w: out_w(a),
        in_c: a.out_c,
        out_h: a.out_h,
        out_w: a.out_w,
        pads: [0; 4],
        k_h: p.k_h,
        k_w: p.k_w,
        s_h: p.s_h,
        s_w: p.s_w,
        average: false,
        count_include_pad: false,
        mul: 1,
        add: 0,
        rq: Requant { shift: 0, lo: 0, hi: 255 },
    })
}
