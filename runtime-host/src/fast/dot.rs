//! The dot products under every conv and linear layer, into int32: conv tiles of `PIXELS`
//! patches against blocks of `BLOCK` channels (int16 values packed in pairs, or uint8 × int8
//! in fours), and row dot products for the linear layer and grouped convs. Lengths are padded
//! with zeros, and the callers proved at build time that no sum leaves int32.
//!
//! Chosen at run time on x86-64: with AVX-VNNI the conv tiles are uint8 × int8 `vpdpbusd`
//! (four exact products a lane); with AVX2, int16 `vpmaddwd` (also what AVX-VNNI machines
//! use for the rows); everywhere else a portable loop
//! of the same arithmetic. All are exact, so they agree bit for bit. `dispatch` compiles a
//! layer's loops inside the chosen instruction set's target-feature function.
#![allow(unsafe_code)]

/// Row lengths are padded to this many int16 values.
pub const LANES: usize = 16;

/// Which implementation this machine runs, chosen once.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DotImpl {
    Portable,
    #[cfg(target_arch = "x86_64")]
    Avx2,
    /// AVX2 with AVX-VNNI's `vpdpbusd` in the conv tiles (uint8 × int8).
    #[cfg(target_arch = "x86_64")]
    AvxVnni,
}

impl DotImpl {
    pub fn detect() -> Self {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            if std::arch::is_x86_feature_detected!("avxvnni") {
                return DotImpl::AvxVnni;
            }
            return DotImpl::Avx2;
        }
        DotImpl::Portable
    }

    /// Every implementation this CPU runs (to compare them).
    pub fn available() -> Vec<DotImpl> {
        let mut v = vec![DotImpl::Portable];
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2") {
                v.push(DotImpl::Avx2);
            }
            if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("avxvnni") {
                v.push(DotImpl::AvxVnni);
            }
        }
        v
    }

    pub fn name(self) -> &'static str {
        match self {
            DotImpl::Portable => "portable",
            #[cfg(target_arch = "x86_64")]
            DotImpl::Avx2 => "avx2",
            #[cfg(target_arch = "x86_64")]
            DotImpl::AvxVnni => "avx-vnni",
        }
    }

    /// `x · w[r]` for the four rows `w[0..4]`, each `x.len()` long.
    #[inline]
    pub fn dot4(self, x: &[i16], w: [&[i16]; 4]) -> [i32; 4] {
        debug_assert!(x.len().is_multiple_of(LANES) && w.iter().all(|r| r.len() == x.len()));
        match self {
            DotImpl::Portable => dot4_portable(x, w),
            // SAFETY: `detect` saw AVX2 on this CPU before choosing `Avx2`.
            #[cfg(target_arch = "x86_64")]
            DotImpl::Avx2 | DotImpl::AvxVnni => unsafe { avx2::dot4(x, w) },
        }
    }

    /// `x · w`.
    #[inline]
    pub fn dot1(self, x: &[i16], w: &[i16]) -> i32 {
        debug_assert!(x.len().is_multiple_of(LANES) && w.len() == x.len());
        match self {
            DotImpl::Portable => dot1_portable(x, w),
            // SAFETY: as in `dot4`.
            #[cfg(target_arch = "x86_64")]
            DotImpl::Avx2 | DotImpl::AvxVnni => unsafe { avx2::dot1(x, w) },
        }
    }
}

/// Work that `DotImpl::dispatch` compiles once per instruction set. Implementations mark `run`
/// `#[inline(always)]` so that it is compiled inside each target-feature function.
pub trait Job {
    type Out;
    fn run(self) -> Self::Out;
}

/// Output pixels a tile kernel computes together, and output channels per block.
pub const PIXELS: usize = 4;
pub const BLOCK: usize = 8;

impl DotImpl {
    /// Runs `job` compiled for this implementation's instruction set: under `Avx2`, the code
    /// its `run` inlines (im2col conversions, requantization loops) is vectorised with AVX2.
    #[inline(always)]
    pub fn dispatch<J: Job>(self, f: J) -> J::Out {
        match self {
            DotImpl::Portable => f.run(),
            // SAFETY: `detect` saw AVX2 on this CPU before choosing `Avx2`.
            #[cfg(target_arch = "x86_64")]
            DotImpl::Avx2 => unsafe { avx2::with(f) },
            // SAFETY: `detect` saw AVX2 and AVX-VNNI before choosing `AvxVnni`.
            #[cfg(target_arch = "x86_64")]
            DotImpl::AvxVnni => unsafe { avx2::with_vnni(f) },
        }
    }

    /// A conv tile: `PIXELS` patches (`patches[p·k..][..k]`, `k` even) against `NB` blocks of
    /// `BLOCK` output channels packed pairwise (`w[(b·k/2 + j)·2·BLOCK + 2·lane + i]` is weight
    /// `2j + i` of channel `lane` of block `b`); `acc[(p·NB + b)·BLOCK + lane]` gets the sums.
    #[inline]
    pub fn tile<const NB: usize>(self, patches: &[i16], k: usize, w: &[i16], acc: &mut [i32]) {
        let window = Window { bases: std::array::from_fn(|p| p * k), rows: 1, row_groups: k / 2, row_stride: 0 };
        self.tile_window::<NB>(patches, &window, w, acc);
    }

    /// As `tile`, each pixel's patch read where it lies in `x` (a padded int16 copy of the
    /// input, see [`Window`]) instead of from an im2col copy; `k` is `2 · rows · row_groups`.
    #[inline]
    pub fn tile_window<const NB: usize>(self, x: &[i16], window: &Window, w: &[i16], acc: &mut [i32]) {
        match self {
            DotImpl::Portable => tile_portable::<NB, 2, _, _>(x, window, w, acc),
            // SAFETY: `detect` saw AVX2 on this CPU before choosing `Avx2`.
            #[cfg(target_arch = "x86_64")]
            DotImpl::Avx2 => unsafe { avx2::tile::<NB>(x, window, w, acc) },
            // SAFETY: `detect` saw AVX2 (and AVX-VNNI) before choosing either. With AVX-VNNI
            // the convs take the uint8 tiles; this one serves what asks for int16.
            #[cfg(target_arch = "x86_64")]
            DotImpl::AvxVnni => unsafe { avx2::tile::<NB>(x, window, w, acc) },
        }
    }
}

/// Where a tile's `PIXELS` patches lie in the values it reads: pixel `p`'s patch is `rows`
/// runs of `row_groups` groups (pairs for int16, fours for uint8), the first at `bases[p]`,
/// each `row_stride` values after the one before; the weights hold the groups in that order.
/// An im2col copy is one row per pixel; a padded input copy is the window's rows in place.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Window {
    pub bases: [usize; PIXELS],
    pub rows: usize,
    pub row_groups: usize,
    pub row_stride: usize,
}

impl Window {
    /// Values per patch, for groups of `group`.
    fn k(&self, group: usize) -> usize {
        self.rows * self.row_groups * group
    }

    /// Whether every patch lies inside `len` values (what the vector loads rely on).
    fn inside(&self, len: usize, group: usize) -> bool {
        let last_row = self.rows.saturating_sub(1).saturating_mul(self.row_stride);
        let span = last_row.saturating_add(self.row_groups * group);
        self.rows > 0 && self.bases.iter().all(|&b| b.saturating_add(span) <= len)
    }
}

impl DotImpl {
    /// Whether conv tiles run on uint8 patches and int8 weights (`tile_u8`): AVX-VNNI's
    /// `vpdpbusd` sums four exact products per lane. AVX2 alone has no exact u8×i8 product
    /// (`vpmaddubsw` saturates; where no pair of weights can saturate it, it measured no faster
    /// than the int16 tiles here), so it keeps the int16 tiles.
    pub fn has_u8_tiles(self) -> bool {
        match self {
            DotImpl::Portable => false,
            #[cfg(target_arch = "x86_64")]
            DotImpl::Avx2 => false,
            #[cfg(target_arch = "x86_64")]
            DotImpl::AvxVnni => true,
        }
    }

    /// As `tile`, on uint8 patches (`k` a multiple of 4) against int8 weights packed in fours
    /// (`w[(b·k/4 + j)·4·BLOCK + 4·lane + i]` is weight `4j + i` of channel `lane` of block `b`).
    #[inline]
    pub fn tile_u8<const NB: usize>(self, patches: &[u8], k: usize, w: &[i8], acc: &mut [i32]) {
        let window = Window { bases: std::array::from_fn(|p| p * k), rows: 1, row_groups: k / 4, row_stride: 0 };
        match self {
            // SAFETY: `detect` saw AVX2 and AVX-VNNI before choosing `AvxVnni`.
            #[cfg(target_arch = "x86_64")]
            DotImpl::AvxVnni => unsafe { avx2::tile_u8::<NB>(patches, &window, w, acc) },
            _ => tile_portable::<NB, 4, _, _>(patches, &window, w, acc),
        }
    }
}

/// A conv tile in plain arithmetic: `group` consecutive values of each patch against the
/// `group` weights each lane holds for them (int16 in pairs, uint8 × int8 in fours).
fn tile_portable<const NB: usize, const GROUP: usize, X: Copy + Into<i32>, W: Copy + Into<i32>>(
    x: &[X],
    window: &Window,
    w: &[W],
    acc: &mut [i32],
) {
    let k = window.k(GROUP);
    for p in 0..PIXELS {
        for b in 0..NB {
            let wb = &w[b * k * BLOCK..(b + 1) * k * BLOCK];
            let mut sums = [0i32; BLOCK];
            for row in 0..window.rows {
                let at = window.bases[p] + row * window.row_stride;
                let values = &x[at..at + window.row_groups * GROUP];
                for (j, group) in values.chunks_exact(GROUP).enumerate() {
                    let jj = row * window.row_groups + j;
                    let wj = &wb[jj * GROUP * BLOCK..(jj + 1) * GROUP * BLOCK];
                    for (lane, s) in sums.iter_mut().enumerate() {
                        let t: i32 = (0..GROUP).map(|i| group[i].into() * wj[GROUP * lane + i].into()).sum();
                        *s = s.wrapping_add(t);
                    }
                }
            }
            acc[(p * NB + b) * BLOCK..][..BLOCK].copy_from_slice(&sums);
        }
    }
}

fn dot1_portable(x: &[i16], w: &[i16]) -> i32 {
    x.iter().zip(w).fold(0i32, |s, (&a, &b)| s.wrapping_add(i32::from(a) * i32::from(b)))
}

fn dot4_portable(x: &[i16], w: [&[i16]; 4]) -> [i32; 4] {
    w.map(|row| dot1_portable(x, row))
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::{
        __m256i, _mm_add_epi32, _mm_cvtsi128_si32, _mm_shuffle_epi32, _mm256_add_epi32, _mm256_castsi256_si128,
        _mm256_dpbusd_avx_epi32, _mm256_extracti128_si256, _mm256_loadu_si256, _mm256_madd_epi16, _mm256_set1_epi32,
        _mm256_setzero_si256, _mm256_storeu_si256,
    };

    use super::{BLOCK, LANES, PIXELS, Window};

    /// SAFETY (callers): the CPU has AVX2.
    #[target_feature(enable = "avx2")]
    pub fn with<J: super::Job>(f: J) -> J::Out {
        f.run()
    }

    /// A conv tile (see `DotImpl::tile_window`): patches of `$x` where `window` puts them,
    /// weights of `$w`, `$group` of them to an int32 lane, `$madd(acc, x, w)` accumulating their
    /// products; one function per instruction set. Panics if a patch or the weights leave their
    /// slices (checked once, before the unchecked loads). SAFETY (callers): the CPU has `$features`.
    macro_rules! tile_with {
        ($name:ident, $features:literal, $x:ty, $w:ty, $group:literal, $madd:expr) => {
            #[target_feature(enable = $features)]
            pub fn $name<const NB: usize>(x: &[$x], window: &Window, w: &[$w], acc: &mut [i32]) {
                let k = window.k($group);
                assert!(window.inside(x.len(), $group), "a tile's patches leave its input");
                let w = &w[..NB * k * BLOCK];
                let (xp, wp) = (x.as_ptr(), w.as_ptr());
                let mut a = [[_mm256_setzero_si256(); NB]; PIXELS];
                for row in 0..window.rows {
                    let starts = window.bases.map(|b| b + row * window.row_stride);
                    for j in 0..window.row_groups {
                        let jj = row * window.row_groups + j;
                        let mut wv = [_mm256_setzero_si256(); NB];
                        for (b, v) in wv.iter_mut().enumerate() {
                            // SAFETY: (b·k/G + jj)·G·8 + 32 bytes ≤ NB·k·8 elements = w.len();
                            // the load is unaligned.
                            *v = unsafe { _mm256_loadu_si256(wp.add((b * k / $group + jj) * $group * BLOCK).cast()) };
                        }
                        for (r, &start) in a.iter_mut().zip(&starts) {
                            // The group's values as one int32, in every lane (one broadcast
                            // load). SAFETY: start + G·j + G ≤ x.len() (`inside`, checked
                            // above), 4 bytes; unaligned read.
                            let group = unsafe { std::ptr::read_unaligned(xp.add(start + $group * j).cast::<i32>()) };
                            let xv = _mm256_set1_epi32(group);
                            for (r, v) in r.iter_mut().zip(&wv) {
                                *r = $madd(*r, xv, *v);
                            }
                        }
                    }
                }
                let out = &mut acc[..PIXELS * NB * BLOCK];
                for (p, row) in a.iter().enumerate() {
                    for (b, v) in row.iter().enumerate() {
                        let dst = &mut out[(p * NB + b) * BLOCK..][..BLOCK];
                        // SAFETY: `dst` is 8 i32 (32 bytes); the store is unaligned.
                        unsafe { _mm256_storeu_si256(dst.as_mut_ptr().cast(), *v) };
                    }
                }
            }
        };
    }

    // int16 pairs: `vpmaddwd` then add.
    tile_with!(tile, "avx2", i16, i16, 2, |a, x, w| _mm256_add_epi32(a, _mm256_madd_epi16(x, w)));
    // uint8 × int8 fours: `vpdpbusd`, exact (no saturation) into int32.
    tile_with!(tile_u8, "avx2,avxvnni", u8, i8, 4, |a, x, w| _mm256_dpbusd_avx_epi32(a, x, w));

    /// SAFETY (callers): the CPU has AVX2 and AVX-VNNI.
    #[target_feature(enable = "avx2,avxvnni")]
    pub fn with_vnni<J: super::Job>(f: J) -> J::Out {
        f.run()
    }

    #[target_feature(enable = "avx2")]
    fn hsum(v: __m256i) -> i32 {
        let s = _mm_add_epi32(_mm256_castsi256_si128(v), _mm256_extracti128_si256::<1>(v));
        let s = _mm_add_epi32(s, _mm_shuffle_epi32::<0b01_00_11_10>(s));
        let s = _mm_add_epi32(s, _mm_shuffle_epi32::<0b10_11_00_01>(s));
        _mm_cvtsi128_si32(s)
    }

    /// 16 int16 values from `s[at..at + 16]` (`BLOCK` pairs).
    #[target_feature(enable = "avx2")]
    #[inline]
    fn load(s: &[i16], at: usize) -> __m256i {
        let chunk = &s[at..at + LANES];
        // SAFETY: `chunk` is 16 initialised i16 (32 bytes); the load is unaligned.
        unsafe { _mm256_loadu_si256(chunk.as_ptr().cast()) }
    }

    /// SAFETY (callers): the CPU has AVX2.
    #[target_feature(enable = "avx2")]
    pub fn dot4(x: &[i16], w: [&[i16]; 4]) -> [i32; 4] {
        let [w0, w1, w2, w3] = w;
        let n = x.len().min(w0.len()).min(w1.len()).min(w2.len()).min(w3.len());
        let (mut a0, mut a1, mut a2, mut a3) =
            (_mm256_setzero_si256(), _mm256_setzero_si256(), _mm256_setzero_si256(), _mm256_setzero_si256());
        let mut at = 0;
        while at + LANES <= n {
            let xv = load(x, at);
            a0 = _mm256_add_epi32(a0, _mm256_madd_epi16(xv, load(w0, at)));
            a1 = _mm256_add_epi32(a1, _mm256_madd_epi16(xv, load(w1, at)));
            a2 = _mm256_add_epi32(a2, _mm256_madd_epi16(xv, load(w2, at)));
            a3 = _mm256_add_epi32(a3, _mm256_madd_epi16(xv, load(w3, at)));
            at += LANES;
        }
        [hsum(a0), hsum(a1), hsum(a2), hsum(a3)]
    }

    /// SAFETY (callers): the CPU has AVX2.
    #[target_feature(enable = "avx2")]
    pub fn dot1(x: &[i16], w: &[i16]) -> i32 {
        let n = x.len().min(w.len());
        let mut a = _mm256_setzero_si256();
        let mut at = 0;
        while at + LANES <= n {
            a = _mm256_add_epi32(a, _mm256_madd_epi16(load(x, at), load(w, at)));
            at += LANES;
        }
        hsum(a)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The detected implementation against the portable one on extreme and mixed values.
    #[test]
    fn implementations_agree() {
        let n = 3 * LANES;
        let x: Vec<i16> = (0..n).map(|i| if i % 3 == 0 { 255 } else { (i * 37 % 256) as i16 }).collect();
        let rows: Vec<Vec<i16>> =
            (0..4).map(|r| (0..n).map(|i| ((i * 11 + r * 53) % 256) as i16 - 128).collect()).collect();
        let w = [&rows[0][..], &rows[1][..], &rows[2][..], &rows[3][..]];
        for imp in DotImpl::available() {
            let k = 2 * LANES;
            let patches: Vec<i16> = (0..PIXELS * k).map(|i| (i * 29 % 256) as i16).collect();
            let packed: Vec<i16> = (0..2 * k * BLOCK).map(|i| ((i * 13) % 256) as i16 - 128).collect();
            let (mut got, mut want) = ([0i32; PIXELS * 2 * BLOCK], [0i32; PIXELS * 2 * BLOCK]);
            imp.tile::<2>(&patches, k, &packed, &mut got);
            DotImpl::Portable.tile::<2>(&patches, k, &packed, &mut want);
            assert_eq!(got, want, "{}", imp.name());
        }
        for imp in DotImpl::available() {
            let k = 4 * LANES;
            let patches: Vec<u8> =
                (0..PIXELS * k).map(|i| if i % 5 == 0 { 255 } else { (i * 29 % 256) as u8 }).collect();
            let packed: Vec<i8> =
                (0..2 * k * BLOCK).map(|i| if i % 7 == 0 { -128 } else { ((i * 13) % 256) as u8 as i8 }).collect();
            let (mut got, mut want) = ([0i32; PIXELS * 2 * BLOCK], [0i32; PIXELS * 2 * BLOCK]);
            imp.tile_u8::<2>(&patches, k, &packed, &mut got);
            let window = Window { bases: std::array::from_fn(|p| p * k), rows: 1, row_groups: k / 4, row_stride: 0 };
            tile_portable::<2, 4, _, _>(&patches, &window, &packed, &mut want);
            assert_eq!(got, want, "{} u8", imp.name());
            // The same sums as the int16 tile on the same values, packed in pairs.
            let wide: Vec<i16> = patches.iter().map(|&v| i16::from(v)).collect();
            let mut pairs = vec![0i16; packed.len()];
            for b in 0..2 {
                for lane in 0..BLOCK {
                    for i in 0..k {
                        pairs[(b * k / 2 + i / 2) * 2 * BLOCK + 2 * lane + i % 2] =
                            i16::from(packed[(b * k / 4 + i / 4) * 4 * BLOCK + 4 * lane + i % 4]);
                    }
                }
            }
            DotImpl::Portable.tile::<2>(&wide, k, &pairs, &mut want);
            assert_eq!(got, want, "{} u8 against int16", imp.name());
        }
        let fast = DotImpl::detect();
        assert_eq!(fast.dot4(&x, w), DotImpl::Portable.dot4(&x, w));
        // Patches read in place: 3 rows of 3 pairs, 20 values apart, at scattered bases —
        // the same sums as the same values copied out as im2col patches.
        let input: Vec<i16> = (0..200).map(|i| if i % 11 == 0 { 255 } else { (i * 41 % 256) as i16 }).collect();
        let window = Window { bases: [0, 4, 30, 90], rows: 3, row_groups: 3, row_stride: 20 };
        let k = 18;
        let copied: Vec<i16> = window
            .bases
            .iter()
            .flat_map(|&b| (0..3).flat_map(move |r| b + 20 * r..b + 20 * r + 6))
            .map(|i| input[i])
            .collect();
        let packed: Vec<i16> =
            (0..2 * k * BLOCK).map(|i| if i % 9 == 0 { -128 } else { (i * 7 % 256) as i16 - 128 }).collect();
        let mut want = [0i32; PIXELS * 2 * BLOCK];
        DotImpl::Portable.tile::<2>(&copied, k, &packed, &mut want);
        for imp in DotImpl::available() {
            let mut got = [0i32; PIXELS * 2 * BLOCK];
            imp.tile_window::<2>(&input, &window, &packed, &mut got);
            assert_eq!(got, want, "{} in place", imp.name());
        }
        assert!(!Window { bases: [0, 0, 0, 160], ..window }.inside(input.len(), 2), "a patch past the input");
        assert_eq!(fast.dot1(&x, w[2]), DotImpl::Portable.dot1(&x, w[2]));
        let expect: i64 = x.iter().zip(w[1]).map(|(&a, &b)| i64::from(a) * i64::from(b)).sum();
        assert_eq!(i64::from(fast.dot4(&x, w)[1]), expect);
    }
}
