//! A whole conv layer on uint8 HWC bytes: the dot-product tiles of 4 output pixels against the
//! packed weights of 16 channels at a time — int16 tiles reading each window's rows in place
//! from a padded int16 copy of the input, uint8 (VNNI) tiles and width-dilated convs from an
//! im2col copy (grouped convs: one pixel and one row at a time) — then `κ·acc + λ` and the
//! layer's requantization, optionally followed by its fused max-pool.

use frontnet_ir::op::Requant;
use frontnet_ir::plan::{ConvKernel, Kernel, PoolWindow};

use super::dot::{BLOCK, DotImpl, Job, LANES, PIXELS, Window};
use super::ops::max_pool;

/// How `κ·acc + λ` is computed: in 64 bits with κ in 32 (the common case, which vectorises),
/// in 64 bits, or in 128 — whichever the layer's extreme accumulators need.
#[derive(Clone, Debug)]
enum Affine64 {
    /// Everything in 32 bits: every channel's extreme `κ·acc + λ` fits int32.
    All32 {
        kappa: Vec<i32>,
        lambda: Vec<i32>,
        min: i32,
        max: i32,
    },
    /// The chip's window form (`abi::window_fits` for every channel): the accumulator clamped
    /// to the channel's window, then `lo + ((κ·acc + λ − lo·2^d) mod 2³² >> d)` — exact, and in
    /// 32-bit lanes where the 64-bit form needs emulated shifts.
    Window {
        lo_acc: Vec<i32>,
        hi_acc: Vec<i32>,
        kappa: Vec<u32>,
        /// λ − lo·2^d, modulo 2³².
        lambda: Vec<u32>,
        lo: u32,
        shift: u32,
    },
    Kappa32(Vec<i32>),
    Yes,
    No,
}

#[derive(Clone, Debug)]
pub struct Conv {
    in_hwc: [usize; 3],
    /// The conv's own output (before a fused pool).
    conv_hwc: [usize; 3],
    kernel: [usize; 2],
    stride: [usize; 2],
    dilation: [usize; 2],
    /// top, left, bottom, right.
    pads: [usize; 4],
    cin_g: usize,
    cout_g: usize,
    /// kh·kw·cin_g, and that rounded up to whole dot-product lanes.
    k_len: usize,
    k_pad: usize,
    /// `[cout][k_pad]`, the weights as int16 in (ky, kx, ci) order (grouped convs).
    weights: Vec<i16>,
    /// Ungrouped convs: the weights packed for `DotImpl::tile`, `k_even` per channel, channels
    /// padded with zeros to whole blocks (with `rows`, each window row padded to `row_padded`).
    packed: Vec<i16>,
    k_even: usize,
    /// Ungrouped int16 convs whose window rows are contiguous in the input (no width
    /// dilation): the tiles read the patches in place from a padded copy of the input.
    rows: Option<InPlace>,
    /// Ungrouped convs when the dot product has uint8 tiles: the weights packed in fours for
    /// `DotImpl::tile_u8`, `k_quad` per channel (then `packed` is empty).
    quads: Vec<i8>,
    k_quad: usize,
    kappa: Vec<i64>,
    lambda: Vec<i64>,
    requant: Requant,
    affine: Affine64,
    pool: Option<PoolWindow>,
    pub out_hwc: [usize; 3],
}

impl Conv {
    /// The layer from its kernel, shapes and constants (weights int8, κ and λ one per channel).
    pub fn new(
        k: &ConvKernel,
        in_hwc: [usize; 3],
        out_hwc: [usize; 3],
        weights: &[i8],
        kappa: Vec<i64>,
        lambda: Vec<i64>,
        dot: DotImpl,
    ) -> Result<Conv, String> {
        let kernel_attrs = Kernel::Conv(k.clone());
        let u = |v: u32| v as usize;
        let pads = k.pads.map(u);
        let ho = u(kernel_attrs.conv_extent(0, in_hwc[0] as u32, k.pads[0] + k.pads[2]));
        let wo = u(kernel_attrs.conv_extent(1, in_hwc[1] as u32, k.pads[1] + k.pads[3]));
        let (cin_g, cout_g) = (u(k.cin_per_group), u(k.cout_per_group));
        let cout = u(k.groups) * cout_g;
        if cin_g == 0 || cout_g == 0 || u(k.groups) * cin_g != in_hwc[2] {
            return Err(format!("{} groups of {cin_g} input channels for an input of {:?}", k.groups, in_hwc));
        }
        let [kh, kw] = k.kernel.map(u);
        let k_len = kh * kw * cin_g;
        if k_len == 0 {
            return Err(format!("a {kh}x{kw} kernel over {cin_g} channels"));
        }
        let k_pad = k_len.div_ceil(LANES) * LANES;
        if weights.len() != cout * k_len || kappa.len() != cout || lambda.len() != cout {
            return Err(format!(
                "{} weights, {} kappa, {} lambda for {cout} channels of {k_len}",
                weights.len(),
                kappa.len(),
                lambda.len()
            ));
        }
        // int32 accumulation is exact while 255·128·k_len stays below 2^31.
        let acc_max = 255i128 * 128 * k_len as i128;
        if acc_max >= i128::from(i32::MAX) {
            return Err(format!("{k_len} products per output may overflow an int32 accumulator"));
        }
        let worst = |v: &[i64]| v.iter().map(|x| i128::from(*x).abs()).max().unwrap_or(0);
        let affine = if let Some(all32) = all_32_bits(weights, k_len, &kappa, &lambda, &k.requant) {
            all32
        } else if let Some(window) = window_form(&kappa, &lambda, &k.requant) {
            window
        } else if worst(&kappa) * acc_max + worst(&lambda) < i128::from(i64::MAX) {
            match kappa.iter().map(|&k| i32::try_from(k)).collect::<Result<Vec<i32>, _>>() {
                Ok(k32) => Affine64::Kappa32(k32),
                Err(_) => Affine64::Yes,
            }
        } else {
            Affine64::No
        };
        let mut padded = if k.groups == 1 { Vec::new() } else { vec![0i16; cout * k_pad] };
        for (row, src) in padded.chunks_exact_mut(k_pad).zip(weights.chunks_exact(k_len)) {
            for (d, &s) in row.iter_mut().zip(src) {
                *d = i16::from(s);
            }
        }
        let blocks = cout.div_ceil(BLOCK);

        // Weights of `per_channel` values a channel in groups of `group`, tap i (in (ky, kx, ci)
        // order) where `rows` puts it, channels padded to whole blocks.
        fn pack<T: Copy + Default>(
            weights: &[i8],
            k_len: usize,
            blocks: usize,
            (per_channel, group): (usize, usize),
            rows: Option<InPlace>,
            value: impl Fn(i8) -> T,
        ) -> Vec<T> {
            let mut out = vec![T::default(); blocks * per_channel * BLOCK];
            for (co, src) in weights.chunks_exact(k_len).enumerate() {
                let (b, lane) = (co / BLOCK, co % BLOCK);
                for (i, &v) in src.iter().enumerate() {
                    let i = rows.map_or(i, |r| i / r.row * r.row_padded + i % r.row);
                    out[(b * per_channel / group + i / group) * group * BLOCK + group * lane + i % group] = value(v);
                }
            }
            out
        }
        let per_channel =
            |rows: Option<InPlace>, group: usize| rows.map_or(k_len.div_ceil(group) * group, |r| kh * r.row_padded);
        let (mut packed, mut quads, mut rows) = (Vec::new(), Vec::new(), None);
        let (mut k_even, mut k_quad) = (0, 0);
        if k.groups == 1 && dot.has_u8_tiles() {
            k_quad = per_channel(None, 4);
            quads = pack(weights, k_len, blocks, (k_quad, 4), None, |v| v);
        } else if k.groups == 1 {
            // Window rows that are runs of the input (no width dilation) are read in place,
            // each padded to whole pairs.
            rows = (k.dilation[1] == 1).then(|| InPlace::new(kw * cin_g, in_hwc, pads));
            k_even = per_channel(rows, 2);
            packed = pack(weights, k_len, blocks, (k_even, 2), rows, i16::from);
        }
        let conv_hwc = [ho, wo, cout];
        let pool = k.pool;
        if pool.is_some() && out_hwc[2] != cout {
            return Err(format!("the conv computes {cout} channels, its pool's output has {}", out_hwc[2]));
        }
        if pool.is_none() && out_hwc != conv_hwc {
            return Err(format!("the conv computes {conv_hwc:?}, the layer's output is {out_hwc:?}"));
        }
        Ok(Conv {
            in_hwc,
            conv_hwc,
            kernel: [kh, kw],
            stride: k.stride.map(u),
            dilation: k.dilation.map(u),
            pads,
            cin_g,
            cout_g,
            k_len,
            k_pad,
            weights: padded,
            packed,
            k_even,
            rows,
            quads,
            k_quad,
            kappa,
            lambda,
            requant: k.requant.clone(),
            affine,
            pool,
            out_hwc,
        })
    }

    pub fn conv_hwc(&self) -> [usize; 3] {
        self.conv_hwc
    }

    /// Bytes of the conv's own output when a pool follows it (the scratch it needs).
    pub fn scratch_bytes(&self) -> usize {
        if self.pool.is_some() { self.conv_hwc.iter().product() } else { 0 }
    }

    #[inline(always)]
    fn requantize(&self, co: usize, acc: i32) -> u8 {
        let r = &self.requant;
        let v = match &self.affine {
            Affine64::All32 { kappa, lambda, min, max } => {
                let v = kappa[co].wrapping_mul(acc).wrapping_add(lambda[co]);
                i64::from((v >> r.shift.min(31)).clamp(*min, *max))
            }
            Affine64::Window { lo_acc, hi_acc, kappa, lambda, lo, shift } => {
                let a = acc.max(lo_acc[co]).min(hi_acc[co]) as u32;
                return lo.wrapping_add(kappa[co].wrapping_mul(a).wrapping_add(lambda[co]) >> shift) as u8;
            }
            Affine64::Kappa32(k) => {
                let v = i64::from(k[co]) * i64::from(acc) + self.lambda[co];
                (v >> r.shift.min(63)).clamp(r.min, r.max)
            }
            Affine64::Yes => {
                let v = self.kappa[co] * i64::from(acc) + self.lambda[co];
                (v >> r.shift.min(63)).clamp(r.min, r.max)
            }
            Affine64::No => r.apply(i128::from(self.kappa[co]) * i128::from(acc) + i128::from(self.lambda[co])),
        };
        // Stored as the kernels store it: the low byte (an int8 output as two's complement).
        v as u8
    }

    /// Channels `co0..co0 + out.len()` from their accumulators; one loop the compiler
    /// vectorises when κ fits 32 bits.
    #[inline(always)]
    fn requantize_run(&self, co0: usize, acc: &[i32], out: &mut [u8]) {
        let n = out.len();
        match &self.affine {
            Affine64::All32 { kappa, lambda, min, max } => {
                let shift = self.requant.shift.min(31);
                let (k, l, acc) = (&kappa[co0..co0 + n], &lambda[co0..co0 + n], &acc[..n]);
                for i in 0..n {
                    // Exact: the channel's extremes were checked to fit (wrapping only spares
                    // the overflow checks the compiler cannot drop).
                    let v = k[i].wrapping_mul(acc[i]).wrapping_add(l[i]);
                    out[i] = (v >> shift).clamp(*min, *max) as u8;
                }
            }
            Affine64::Window { lo_acc, hi_acc, kappa, lambda, lo, shift } => {
                let r = co0..co0 + n;
                let bounds = lo_acc[r.clone()].iter().zip(&hi_acc[r.clone()]);
                let params = kappa[r.clone()].iter().zip(&lambda[r]);
                // Zipped, so that no index is checked and the loop vectorises.
                for ((o, &a), ((&a_lo, &a_hi), (&k, &l))) in out.iter_mut().zip(acc).zip(bounds.zip(params)) {
                    let a = a.max(a_lo).min(a_hi) as u32;
                    *o = lo.wrapping_add(k.wrapping_mul(a).wrapping_add(l) >> shift) as u8;
                }
            }
            Affine64::Kappa32(k) => {
                let r = &self.requant;
                let shift = r.shift.min(63);
                let (k, l, acc) = (&k[co0..co0 + n], &self.lambda[co0..co0 + n], &acc[..n]);
                for i in 0..n {
                    let v = i64::from(k[i]) * i64::from(acc[i]) + l[i];
                    out[i] = (v >> shift).clamp(r.min, r.max) as u8;
                }
            }
            _ => {
                for (i, o) in out.iter_mut().enumerate() {
                    *o = self.requantize(co0 + i, acc[i]);
                }
            }
        }
    }

    /// One output pixel's receptive field for group `g` as int16 (padding reads 0).
    #[inline(always)]
    fn im2col<T: Copy + Default + From<u8>>(&self, x: &[u8], oy: usize, ox: usize, g: usize, patch: &mut [T]) {
        let [h, w, c] = self.in_hwc;
        let [kh, kw] = self.kernel;
        let cin = self.cin_g;
        let c0 = g * cin;
        let mut at = 0;
        let x0 = (ox * self.stride[1]).checked_sub(self.pads[1]);
        // A row of the window inside the input is one run of kw·c bytes (ungrouped, undilated).
        let whole_rows = cin == c && self.dilation[1] == 1 && x0.is_some_and(|x0| x0 + kw <= w);
        for ky in 0..kh {
            let iy = (oy * self.stride[0] + ky * self.dilation[0]).checked_sub(self.pads[0]).filter(|&i| i < h);
            if let (true, Some(iy), Some(x0)) = (whole_rows, iy, x0) {
                let n = kw * cin;
                for (d, &s) in patch[at..at + n].iter_mut().zip(&x[(iy * w + x0) * c..][..n]) {
                    *d = T::from(s);
                }
                at += n;
                continue;
            }
            for kx in 0..kw {
                let ix = (ox * self.stride[1] + kx * self.dilation[1]).checked_sub(self.pads[1]).filter(|&i| i < w);
                let dst = &mut patch[at..at + cin];
                match (iy, ix) {
                    (Some(iy), Some(ix)) => {
                        let src = &x[(iy * w + ix) * c + c0..][..cin];
                        for (d, &s) in dst.iter_mut().zip(src) {
                            *d = T::from(s);
                        }
                    }
                    _ => dst.fill(T::default()),
                }
                at += cin;
            }
        }
    }

    /// Runs the layer: `x` is its input, `out` its output, `scratch` the pre-pool output.
    /// Returns the byte sum of the conv's own output when a pool follows (else 0).
    pub fn run(&self, dot: DotImpl, x: &[u8], out: &mut [u8], scratch: &mut [u8], patches: &mut Patches) -> u32 {
        let dst: &mut [u8] = if self.pool.is_some() { scratch } else { out };
        let kind = if let Some(r) = &self.rows {
            Kind::InPlace(r)
        } else if !self.quads.is_empty() {
            Kind::TilesU8
        } else if !self.packed.is_empty() {
            Kind::Tiles
        } else {
            Kind::Grouped
        };
        dot.dispatch(ConvJob { conv: self, dot, x, dst, patches, kind });
        match &self.pool {
            Some(p) => {
                let sum = frontnet_runtime_gap8::byte_sum(scratch);
                max_pool(scratch, self.conv_hwc, p, self.out_hwc, out);
                sum
            }
            None => 0,
        }
    }

    /// An ungrouped conv, `PIXELS` output pixels at a time against blocks of channels, on
    /// int16 or uint8 patches (as the weights were packed).
    #[inline(always)]
    fn run_tiles_body<T: PatchValue>(&self, dot: DotImpl, x: &[u8], dst: &mut [u8], patch: &mut Vec<T>) {
        let u8_tiles = std::mem::size_of::<T>() == 1;
        let wo = self.conv_hwc[1];
        let pixels = self.conv_hwc[0] * wo;
        let k = if u8_tiles { self.k_quad } else { self.k_even };
        patch.clear();
        patch.resize(PIXELS * k, T::default());
        for q0 in (0..pixels).step_by(PIXELS) {
            let n = PIXELS.min(pixels - q0);
            for p in 0..n {
                let q = q0 + p;
                self.im2col(x, q / wo, q % wo, 0, &mut patch[p * k..p * k + self.k_len]);
            }
            self.tile_blocks(q0, n, dst, |b, nb, acc| T::tile(self, dot, patch, k, b, nb, acc));
        }
    }

    /// Output pixels `q0 .. q0 + n` of every channel: `tile(b, nb, acc)` fills the sums of
    /// channel blocks `b .. b + nb` (two at a time), then they are requantized into `dst`.
    #[inline(always)]
    fn tile_blocks(&self, q0: usize, n: usize, dst: &mut [u8], mut tile: impl FnMut(usize, usize, &mut [i32])) {
        let cout = self.conv_hwc[2];
        let blocks = cout.div_ceil(BLOCK);
        let mut acc = [0i32; PIXELS * 2 * BLOCK];
        for b in (0..blocks).step_by(2) {
            let nb = 2.min(blocks - b);
            tile(b, nb, &mut acc);
            let (co0, width) = (b * BLOCK, (nb * BLOCK).min(cout - b * BLOCK));
            for p in 0..n {
                let pixel = &mut dst[(q0 + p) * cout + co0..][..width];
                self.requantize_run(co0, &acc[p * nb * BLOCK..], pixel);
            }
        }
    }

    /// An ungrouped conv on int16 tiles that read each window's rows where they lie in a
    /// padded int16 copy of the input (`padded`): no im2col.
    #[inline(always)]
    fn run_in_place_body(&self, dot: DotImpl, r: &InPlace, x: &[u8], dst: &mut [u8], padded: &mut Vec<i16>) {
        let [h, w, c] = self.in_hwc;
        let [_, wp, _] = r.padded_hwc;
        padded.clear();
        padded.resize(r.padded_hwc.iter().product(), 0);
        for iy in 0..h {
            let row = &mut padded[((iy + self.pads[0]) * wp + self.pads[1]) * c..][..w * c];
            for (d, &s) in row.iter_mut().zip(&x[iy * w * c..][..w * c]) {
                *d = i16::from(s);
            }
        }
        let wo = self.conv_hwc[1];
        let pixels = self.conv_hwc[0] * wo;
        let (s0, s1) = (self.stride[0], self.stride[1]);
        for q0 in (0..pixels).step_by(PIXELS) {
            let n = PIXELS.min(pixels - q0);
            // A short last tile repeats its last pixel (the extra sums are not stored).
            let base = |p: usize| {
                let q = q0 + p.min(n - 1);
                ((q / wo * s0) * wp + q % wo * s1) * c
            };
            let window = Window {
                bases: std::array::from_fn(base),
                rows: self.kernel[0],
                row_groups: r.row_padded / 2,
                row_stride: self.dilation[0] * wp * c,
            };
            self.tile_blocks(q0, n, dst, |b, nb, acc| {
                let w = &self.packed[b * self.k_even * BLOCK..];
                if nb == 2 {
                    dot.tile_window::<2>(padded, &window, w, acc)
                } else {
                    dot.tile_window::<1>(padded, &window, w, acc)
                }
            });
        }
    }

    #[inline(always)]
    fn run_grouped_body(&self, dot: DotImpl, x: &[u8], dst: &mut [u8], patch: &mut Vec<i16>) {
        patch.clear();
        patch.resize(self.k_pad, 0);
        let [ho, wo, cout] = self.conv_hwc;
        let groups = cout / self.cout_g;
        for oy in 0..ho {
            for ox in 0..wo {
                let pixel = &mut dst[(oy * wo + ox) * cout..][..cout];
                for g in 0..groups {
                    self.im2col(x, oy, ox, g, &mut patch[..self.k_len]);
                    self.channels(dot, patch, g * self.cout_g, (g + 1) * self.cout_g, pixel);
                }
            }
        }
    }

    /// Output channels `lo..hi` of one pixel from its patch.
    fn channels(&self, dot: DotImpl, patch: &[i16], lo: usize, hi: usize, pixel: &mut [u8]) {
        let k = self.k_pad;
        let row = |co: usize| &self.weights[co * k..(co + 1) * k];
        let mut co = lo;
        while co + 4 <= hi {
            let acc = dot.dot4(patch, [row(co), row(co + 1), row(co + 2), row(co + 3)]);
            for (i, a) in acc.into_iter().enumerate() {
                pixel[co + i] = self.requantize(co + i, a);
            }
            co += 4;
        }
        while co < hi {
            pixel[co] = self.requantize(co, dot.dot1(patch, row(co)));
            co += 1;
        }
    }
}

/// A patch element: int16 for the pairwise tiles, uint8 for the fours; each runs its own tile
/// on blocks `b..b + nb` of the channels (`nb` 1 or 2) with the weights packed for it.
trait PatchValue: Copy + Default + From<u8> {
    fn tile(conv: &Conv, dot: DotImpl, patch: &[Self], k: usize, b: usize, nb: usize, acc: &mut [i32]);
}

impl PatchValue for i16 {
    #[inline(always)]
    fn tile(conv: &Conv, dot: DotImpl, patch: &[i16], k: usize, b: usize, nb: usize, acc: &mut [i32]) {
        let w = &conv.packed[b * k * BLOCK..];
        if nb == 2 { dot.tile::<2>(patch, k, w, acc) } else { dot.tile::<1>(patch, k, w, acc) }
    }
}

impl PatchValue for u8 {
    #[inline(always)]
    fn tile(conv: &Conv, dot: DotImpl, patch: &[u8], k: usize, b: usize, nb: usize, acc: &mut [i32]) {
        let w = &conv.quads[b * k * BLOCK..];
        if nb == 2 { dot.tile_u8::<2>(patch, k, w, acc) } else { dot.tile_u8::<1>(patch, k, w, acc) }
    }
}

/// im2col buffers (and the padded input copy of the in-place tiles) one thread reuses.
#[derive(Clone, Debug, Default)]
pub struct Patches {
    pub wide: Vec<i16>,
    pub bytes: Vec<u8>,
}

/// The in-place int16 tiles' geometry: a window row's `row` values (`kw·cin`), padded to
/// `row_padded` (whole pairs) in the packed weights; the padded input copy's shape (the conv's
/// pads around the input, and a spare column when an odd row's last pair reads past its end).
#[derive(Clone, Copy, Debug)]
struct InPlace {
    row: usize,
    row_padded: usize,
    padded_hwc: [usize; 3],
}

impl InPlace {
    fn new(row: usize, in_hwc: [usize; 3], pads: [usize; 4]) -> InPlace {
        let row_padded = row.div_ceil(2) * 2;
        let spare = usize::from(row_padded > row);
        let padded_hwc = [in_hwc[0] + pads[0] + pads[2], in_hwc[1] + pads[1] + pads[3] + spare, in_hwc[2]];
        InPlace { row, row_padded, padded_hwc }
    }
}

enum Kind<'a> {
    Tiles,
    TilesU8,
    InPlace(&'a InPlace),
    Grouped,
}

/// A conv's loops, to be compiled for the dot product's instruction set.
struct ConvJob<'a> {
    conv: &'a Conv,
    dot: DotImpl,
    x: &'a [u8],
    dst: &'a mut [u8],
    patches: &'a mut Patches,
    kind: Kind<'a>,
}

impl Job for ConvJob<'_> {
    type Out = ();
    #[inline(always)]
    fn run(self) {
        match self.kind {
            Kind::Tiles => self.conv.run_tiles_body(self.dot, self.x, self.dst, &mut self.patches.wide),
            Kind::TilesU8 => self.conv.run_tiles_body(self.dot, self.x, self.dst, &mut self.patches.bytes),
            Kind::InPlace(r) => self.conv.run_in_place_body(self.dot, r, self.x, self.dst, &mut self.patches.wide),
            Kind::Grouped => self.conv.run_grouped_body(self.dot, self.x, self.dst, &mut self.patches.wide),
        }
    }
}

/// The window form, if every channel's κ, λ and the clamp meet its exactness conditions.
fn window_form(kappa: &[i64], lambda: &[i64], r: &Requant) -> Option<Affine64> {
    use frontnet_runtime_gap8::{abi, args, kernels::arith};
    if !kappa.iter().zip(lambda).all(|(&k, &l)| abi::window_fits(k, l, r.min, r.max, r.shift)) {
        return None;
    }
    let rq = args::Requant { shift: r.shift, lo: r.min, hi: r.max };
    let windows: Vec<arith::Window> = kappa.iter().zip(lambda).map(|(&k, &l)| arith::Window::of(k, l, &rq)).collect();
    let lo_shifted = (r.min as u32).wrapping_shl(r.shift);
    Some(Affine64::Window {
        lo_acc: windows.iter().map(|w| w.lo_acc).collect(),
        hi_acc: windows.iter().map(|w| w.hi_acc).collect(),
        kappa: kappa.iter().map(|&k| k as u32).collect(),
        lambda: lambda.iter().map(|&l| (l as u32).wrapping_sub(lo_shifted)).collect(),
        lo: r.min as u32,
        shift: r.shift,
    })
}

/// The 32-bit requantization, if every channel's `κ·acc + λ` stays in int32 over the range its
/// accumulator can reach with uint8 inputs (0..255 against its own weights) and the clamp
/// bounds are int32 too.
fn all_32_bits(weights: &[i8], k_len: usize, kappa: &[i64], lambda: &[i64], r: &Requant) -> Option<Affine64> {
    let fits = |v: i128| i32::try_from(v).is_ok();
    for ((row, &k), &l) in weights.chunks_exact(k_len).zip(kappa).zip(lambda) {
        let lo: i128 = row.iter().map(|&w| 255 * i128::from(w.min(0))).sum();
        let hi: i128 = row.iter().map(|&w| 255 * i128::from(w.max(0))).sum();
        let (k, l) = (i128::from(k), i128::from(l));
        if !(fits(k) && fits(l) && fits(k * lo + l) && fits(k * hi + l)) {
            return None;
        }
    }
    Some(Affine64::All32 {
        kappa: kappa.iter().map(|&k| k as i32).collect(),
        lambda: lambda.iter().map(|&l| l as i32).collect(),
        min: i32::try_from(r.min).ok()?,
        max: i32::try_from(r.max).ok()?,
    })
}

#[cfg(test)]
mod tests {
    use super::{Affine64, Requant, window_form};

    /// The window form against the exact requantization, for κ of both signs, uint8 and int8
    /// clamps, around both window ends and far outside them.
    #[test]
    fn the_window_form_is_the_exact_requantization() {
        let cases = [
            (
                vec![1_234i64, -3_000, 1 << 20],
                vec![-1_234_567i64, 3_000_000, 0],
                Requant { shift: 20, min: 0, max: 255 },
            ),
            (vec![77i64, -5], vec![9i64, -40], Requant { shift: 8, min: -128, max: 127 }),
        ];
        for (kappa, lambda, r) in cases {
            let Some(Affine64::Window { lo_acc, hi_acc, kappa: k32, lambda: l32, lo, shift }) =
                window_form(&kappa, &lambda, &r)
            else {
                panic!("the window form applies to {kappa:?} {lambda:?}");
            };
            for c in 0..kappa.len() {
                let around = |e: i32| (-300..300).map(move |d| e.saturating_add(d));
                let accs = around(lo_acc[c]).chain(around(hi_acc[c])).chain([i32::MIN, i32::MAX, 0]);
                for acc in accs {
                    let exact = r.apply(i128::from(kappa[c]) * i128::from(acc) + i128::from(lambda[c])) as u8;
                    let a = acc.max(lo_acc[c]).min(hi_acc[c]) as u32;
                    let got = lo.wrapping_add(k32[c].wrapping_mul(a).wrapping_add(l32[c]) >> shift) as u8;
                    assert_eq!(got, exact, "channel {c}, acc {acc}");
                }
            }
        }
        // A shift of 0 has no window form (the 64-bit path takes it).
        assert!(window_form(&[3], &[0], &Requant { shift: 0, min: 0, max: 255 }).is_none());
    }
}
