//! The integer arithmetic every kernel shares: requantization in its four exact forms, the
//! little-endian parameter reads, the cores' shares of a loop. The same operations, bit for bit,
//! as the C kernels (`runtime-gap8/c/fn_kernels.c`) and the golden interpreter.

use crate::args::Requant;

/// `clamp(v >> shift, lo, hi)`, the shift arithmetic (floor); a shift past 63 is the sign's.
#[inline(always)]
pub fn requantize(v: i64, r: &Requant) -> i64 {
    let s = v >> r.shift.min(63);
    s.clamp(r.lo, r.hi.max(r.lo))
}

/// A requantization's bounds as 32-bit values: clamping a 32-bit value to bounds saturated to
/// 32 bits gives what clamping to the wide bounds gives.
#[derive(Clone, Copy)]
pub struct Rq32 {
    pub shift: u32,
    pub lo: i32,
    /// `hi - lo`.
    pub range: u32,
}

impl Rq32 {
    pub fn of(r: &Requant) -> Rq32 {
        let lo = r.lo.clamp(i64::from(i32::MIN), i64::from(i32::MAX));
        let hi = r.hi.clamp(lo, i64::from(i32::MAX));
        Rq32 { shift: r.shift & 31, lo: lo as i32, range: (hi - lo) as u32 }
    }
}

/// `clamp(v >> shift, lo, hi)` in 32 bits: one unsigned compare when v lands inside.
#[inline(always)]
pub fn requantize32(v: i32, r: Rq32) -> i32 {
    let s = v >> r.shift;
    let d = (s as u32).wrapping_sub(r.lo as u32);
    if d > r.range { if s < r.lo { r.lo } else { (r.lo as u32).wrapping_add(r.range) as i32 } } else { s }
}

/// `clamp((k·acc + l) >> shift, lo, hi)` with the 64-bit value in 32-bit halves, for shifts of 1
/// to 31: the low word of the shifted value, and the high word only to tell whether it left the
/// 32-bit range (then it saturates by its sign).
#[inline(always)]
pub fn requantize_split(k: i32, acc: i32, l: i32, r: Rq32) -> i32 {
    let v = i64::from(k) * i64::from(acc) + i64::from(l);
    let (lo, hi) = (v as u32, ((v as u64) >> 32) as u32);
    let top = (hi as i32) >> r.shift;
    let low = ((lo >> r.shift) | (hi << (32 - r.shift))) as i32;
    if top != (low >> 31) {
        return if top < 0 { r.lo } else { (r.lo as u32).wrapping_add(r.range) as i32 };
    }
    requantize32(low, Rq32 { shift: 0, ..r })
}

/// One output channel's requantization window `[lo_acc, hi_acc]`: the accumulators at which the
/// output first reaches its two saturated values. Clamped into it, `κ·acc + λ - (lo << shift)`
/// lies in `[0, 2³²)` (the plan checked `|κ| ≤ 2^shift` and the output range), so its 32-bit
/// wrap-around value is exact and one logical shift gives the output.
#[derive(Clone, Copy, Default)]
pub struct Window {
    pub lo_acc: i32,
    pub hi_acc: i32,
}

fn floor_div(n: i64, d: i64) -> i64 {
    let q = n.wrapping_div(d);
    if n.wrapping_rem(d) != 0 && ((n < 0) != (d < 0)) { q - 1 } else { q }
}

/// The plan keeps every window inside int32; saturating only keeps a bad plan defined.
fn saturate32(v: i64) -> i32 {
    v.clamp(i64::from(i32::MIN), i64::from(i32::MAX)) as i32
}

impl Window {
    /// For κ > 0 the output is lo up to the largest acc with `κ·acc + λ < (lo + 1)·2^shift` and
    /// hi from the smallest with `κ·acc + λ ≥ hi·2^shift`; mirrored for κ < 0 (the plan has no
    /// κ = 0 in this mode; a zero κ gets an empty window and is never read).
    pub fn of(k: i64, l: i64, r: &Requant) -> Window {
        if k == 0 {
            return Window { lo_acc: 0, hi_acc: 0 };
        }
        let step = 1i64 << r.shift.min(62);
        let top = r.hi.wrapping_mul(step).wrapping_sub(l);
        let bottom = (r.lo.wrapping_add(1)).wrapping_mul(step).wrapping_sub(l);
        if k > 0 {
            Window { lo_acc: saturate32(-floor_div(-bottom, k) - 1), hi_acc: saturate32(-floor_div(-top, k)) }
        } else {
            Window { lo_acc: saturate32(floor_div(top, k)), hi_acc: saturate32(floor_div(bottom, k) + 1) }
        }
    }

    /// Its bytes in the window table (two little-endian int32).
    pub fn to_bytes(self) -> [u8; 8] {
        let (a, b) = (self.lo_acc.to_le_bytes(), self.hi_acc.to_le_bytes());
        [a[0], a[1], a[2], a[3], b[0], b[1], b[2], b[3]]
    }

    pub fn from_bytes(b: [u8; 8]) -> Window {
        Window {
            lo_acc: i32::from_le_bytes([b[0], b[1], b[2], b[3]]),
            hi_acc: i32::from_le_bytes([b[4], b[5], b[6], b[7]]),
        }
    }

    /// The output byte of `acc` for a channel with `k` and `l` less `lo << shift`.
    #[inline(always)]
    pub fn out(self, acc: i32, k: u32, l: u32, r: Rq32) -> u8 {
        let a = acc.max(self.lo_acc).min(self.hi_acc);
        (r.lo as u32).wrapping_add(k.wrapping_mul(a as u32).wrapping_add(l) >> r.shift) as u8
    }
}

/// A parameter (κ, λ, bias) of `width` bytes (1, 4 or 8), little endian, at `at`.
#[inline(always)]
pub fn read_int(mem: &[u8], at: usize, width: u32) -> i64 {
    match width {
        1 => i64::from(mem[at] as i8),
        4 => i64::from(read_i32(mem, at)),
        _ => {
            let mut b = [0u8; 8];
            b.copy_from_slice(&mem[at..at + 8]);
            i64::from_le_bytes(b)
        }
    }
}

/// A little-endian int32 at `at`: one word load where it is aligned (the tiler aligns every L1
/// buffer to 4 bytes, so κ, λ and biases are), bytes otherwise.
#[inline(always)]
pub fn read_i32(mem: &[u8], at: usize) -> i32 {
    let b = &mem[at..at + 4];
    super::dot::aligned_word(b).map_or_else(|| i32::from_le_bytes([b[0], b[1], b[2], b[3]]), |w| w as i32)
}

/// Core `core`'s share `[lo, hi)` of `n` items on `team` cores: contiguous chunks, the last ones
/// possibly short.
#[inline(always)]
pub fn share(n: u32, core: u32, team: u32) -> (u32, u32) {
    let chunk = n.div_ceil(team.max(1));
    let lo = (core * chunk).min(n);
    (lo, (lo + chunk).min(n))
}

/// The floor of `n / d` for d > 0.
pub fn floor_div_pos(n: i64, d: i64) -> i64 {
    if n >= 0 { n / d } else { -((-n + d - 1) / d) }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The narrow, split and window forms against the 64-bit one, over many values.
    #[test]
    fn the_exact_forms_agree_with_64_bit_requantization() {
        let mut seed = 0x1234_5678_9abc_def0u64;
        let mut next = || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            seed
        };
        for _ in 0..20_000 {
            let shift = (next() % 31 + 1) as u32;
            let r = Requant { shift, lo: 0, hi: 255 };
            let q = Rq32::of(&r);
            let k = (next() as i32) >> (next() % 32);
            let l = (next() as i32) >> (next() % 32);
            let acc = (next() as i32) >> (next() % 32);
            let wide = requantize(i64::from(k) * i64::from(acc) + i64::from(l), &r) as i32;
            assert_eq!(requantize_split(k, acc, l, q), wide, "k {k} acc {acc} l {l} shift {shift}");
            // The plan's preconditions of the window mode: |κ| ≤ 2^shift, (range + 1)·2^shift ≤ 2³².
            if k != 0 && i64::from(k).abs() <= 1i64 << shift && 256i64 << shift <= 1i64 << 32 {
                let w = Window::of(i64::from(k), i64::from(l), &r);
                let lo_shifted = (q.lo as u32) << q.shift;
                assert_eq!(i32::from(w.out(acc, k as u32, (l as u32).wrapping_sub(lo_shifted), q)), wide);
            }
            let narrow = i64::from(k) * i64::from(acc) + i64::from(l);
            if let Ok(n) = i32::try_from(narrow) {
                assert_eq!(requantize32(n, q), wide);
            }
        }
    }
}
