//! The 4-byte dot product `acc + Σ x[i]·w[i]` (x unsigned, w signed) at the heart of every
//! conv and linear kernel. With the `xpulpv2` feature on RISC-V it is the GAP8 cores'
//! `pv.sdotusp.b` instruction; with the feature elsewhere, an emulation of that instruction (so
//! the SIMD path's loops are tested on the host); without it the kernels take byte loops.

/// A word's four activations against four weights, added to `acc`.
#[cfg(all(feature = "xpulpv2", target_arch = "riscv32"))]
#[inline(always)]
pub fn sdotusp4(acc: i32, x: u32, w: u32) -> i32 {
    let mut acc = acc;
    // SAFETY: pv.sdotusp.b reads two registers and accumulates into a third; it touches no
    // memory. It exists on the GAP8 cluster cores (XpulpV2); the feature is for that chip only.
    // Encoded with .insn so that any RV32 assembler takes it: XpulpV2's SIMD opcode 0x57
    // (0b1010111), funct3 0b001 (byte vectors, vector-vector), funct7 0b1010100 (sdotusp), as the
    // GAP8 simulator's pulp_v2 ISA table decodes `pv.sdotusp.b rd, rs1, rs2` (rd accumulates,
    // rs1 the unsigned bytes, rs2 the signed).
    #[allow(unsafe_code)]
    unsafe {
        core::arch::asm!(
            ".insn r 0x57, 1, 0x54, {acc}, {x}, {w}",
            acc = inout(reg) acc,
            x = in(reg) x,
            w = in(reg) w,
            options(pure, nomem, nostack),
        );
    }
    acc
}

/// The instruction's semantics in portable Rust: the emulation the host runs the SIMD path on.
#[cfg(not(all(feature = "xpulpv2", target_arch = "riscv32")))]
#[inline(always)]
pub fn sdotusp4(acc: i32, x: u32, w: u32) -> i32 {
    let (x, w) = (x.to_le_bytes(), w.to_le_bytes());
    acc.wrapping_add(
        i32::from(x[0]) * i32::from(w[0] as i8)
            + i32::from(x[1]) * i32::from(w[1] as i8)
            + i32::from(x[2]) * i32::from(w[2] as i8)
            + i32::from(x[3]) * i32::from(w[3] as i8),
    )
}

/// `p` through an empty asm statement: the same address, but one the compiler cannot see
/// through, so loads from it are not hoisted above this point. The byte kernels pass their
/// pointers through it once a byte, as the C kernels put a compiler barrier there: without it
/// the 4x2 kernel's 24 loads and 32 products of a word are all scheduled first and the
/// accumulators spill to the stack (rv32imc has too few registers for both).
#[inline(always)]
fn opaque(p: *const u8) -> *const u8 {
    let mut p = p;
    // SAFETY: an empty asm statement that returns its input register unchanged (the pointer is
    // not dereferenced in it, so `nomem` holds). Miri, which runs no assembly, takes `p` as is.
    #[cfg(not(miri))]
    #[allow(unsafe_code, clippy::pointers_in_nomem_asm_block)]
    unsafe {
        core::arch::asm!("/* {0} */", inout(reg) p, options(nomem, nostack, preserves_flags));
    }
    p
}

/// Four accumulators through an empty asm statement: their sums are complete here, so the
/// compiler does not regroup a long run of products into trees that hold more values live than
/// there are registers (rv32imc; elsewhere nothing).
#[inline(always)]
fn settle(a: &mut i32, b: &mut i32, c: &mut i32, d: &mut i32) {
    // SAFETY: an empty asm statement that returns its input registers unchanged.
    #[cfg(target_arch = "riscv32")]
    #[allow(unsafe_code)]
    unsafe {
        core::arch::asm!(
            "/* {0} {1} {2} {3} */",
            inout(reg) * a,
            inout(reg) * b,
            inout(reg) * c,
            inout(reg) * d,
            options(nomem, nostack, preserves_flags)
        );
    }
    let _ = (a, b, c, d);
}

/// Byte `i` at `p`; the caller keeps `i` inside the slice `p` came from.
#[inline(always)]
fn at(p: *const u8, i: usize) -> i32 {
    // SAFETY: every caller reads bytes below the length it checked on the slice at entry.
    #[allow(unsafe_code)]
    unsafe {
        i32::from(*p.add(i))
    }
}

/// The same, the byte signed (a weight).
#[inline(always)]
fn at_signed(p: *const u8, i: usize) -> i32 {
    // SAFETY: as for `at`.
    #[allow(unsafe_code)]
    unsafe {
        i32::from(*p.add(i) as i8)
    }
}

/// The first four bytes of `b` as a little-endian word, with one load, when they are 4-byte
/// aligned (None otherwise): safe Rust reads a byte slice a byte at a time on rv32imc.
#[inline(always)]
pub fn aligned_word(b: &[u8]) -> Option<u32> {
    let p = b.as_ptr();
    if b.len() < 4 || (p as usize) & 3 != 0 {
        return None;
    }
    // SAFETY: four bytes of `b` (checked), aligned for a u32 (checked); any bits are a u32.
    #[allow(unsafe_code)]
    Some(u32::from_le(unsafe { p.cast::<u32>().read() }))
}

/// The word at `at` of a byte slice: one load where it is aligned (columns and weight rows are
/// whole words from aligned buffers), bytes otherwise.
#[inline(always)]
pub fn word(s: &[u8], at: usize) -> u32 {
    let b = &s[at..at + 4];
    aligned_word(b).unwrap_or_else(|| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
}

/// `Σ x[i]·w[i]` over two equal-length rows, 32-bit (the caller keeps it exact).
#[inline(always)]
pub fn dot(x: &[u8], w: &[u8]) -> i32 {
    let n = x.len().min(w.len());
    let (x, w) = (&x[..n], &w[..n]);
    let mut acc = 0i32;
    let mut xs = x.chunks_exact(4);
    let mut ws = w.chunks_exact(4);
    for (a, b) in (&mut xs).zip(&mut ws) {
        if cfg!(feature = "xpulpv2") {
            acc = sdotusp4(acc, word(a, 0), word(b, 0));
        } else {
            for j in 0..4 {
                acc += i32::from(a[j]) * i32::from(b[j] as i8);
            }
        }
    }
    for (&a, &b) in xs.remainder().iter().zip(ws.remainder()) {
        acc += i32::from(a) * i32::from(b as i8);
    }
    acc
}

/// PULP-NN's 4x2 kernel: columns `p` and `q` (`n4` bytes, a multiple of 4) against the weight
/// rows `w[0..n4]`, `w[n4..2·n4]`, ... (four of them). `[p·w0, p·w1, p·w2, p·w3, q·w0, ..]`.
#[inline(always)]
pub fn dot_4x2(p: &[u8], q: &[u8], w: &[u8], n4: usize) -> [i32; 8] {
    let (p, q, w) = (&p[..n4], &q[..n4], &w[..4 * n4]);
    if cfg!(feature = "xpulpv2") {
        let (w0, w1, w2, w3) = (&w[..n4], &w[n4..2 * n4], &w[2 * n4..3 * n4], &w[3 * n4..]);
        let mut acc = [0i32; 8];
        let mut i = 0;
        while i + 4 <= n4 {
            let (x, y) = (word(p, i), word(q, i));
            let (a0, a1, a2, a3) = (word(w0, i), word(w1, i), word(w2, i), word(w3, i));
            acc[0] = sdotusp4(acc[0], x, a0);
            acc[1] = sdotusp4(acc[1], x, a1);
            acc[2] = sdotusp4(acc[2], x, a2);
            acc[3] = sdotusp4(acc[3], x, a3);
            acc[4] = sdotusp4(acc[4], y, a0);
            acc[5] = sdotusp4(acc[5], y, a1);
            acc[6] = sdotusp4(acc[6], y, a2);
            acc[7] = sdotusp4(acc[7], y, a3);
            i += 4;
        }
        return acc;
    }
    // Byte products, each activation and weight loaded once per 8 MACs, through pointers that
    // step once a word (all inside the slices checked above: i + b < n4).
    let (mut pp, mut qq) = (p.as_ptr(), q.as_ptr());
    let mut ws = [w.as_ptr(), w[n4..].as_ptr(), w[2 * n4..].as_ptr(), w[3 * n4..].as_ptr()];
    let (mut s0, mut s1, mut s2, mut s3, mut t0, mut t1, mut t2, mut t3) = (0i32, 0, 0, 0, 0, 0, 0, 0);
    let mut left = n4 / 4;
    while left > 0 {
        for b in 0..4 {
            (pp, qq) = (opaque(pp), opaque(qq));
            ws = ws.map(opaque);
            let (x, y) = (at(pp, b), at(qq, b));
            let (v0, v1, v2, v3) = (at_signed(ws[0], b), at_signed(ws[1], b), at_signed(ws[2], b), at_signed(ws[3], b));
            s0 += x * v0;
            s1 += x * v1;
            s2 += x * v2;
            s3 += x * v3;
            t0 += y * v0;
            t1 += y * v1;
            t2 += y * v2;
            t3 += y * v3;
        }
        pp = pp.wrapping_add(4);
        qq = qq.wrapping_add(4);
        ws = ws.map(|w| w.wrapping_add(4));
        left -= 1;
    }
    [s0, s1, s2, s3, t0, t1, t2, t3]
}

/// A lone last pixel: one column against four weight rows (`[p·w0, .., p·w3, 0, 0, 0, 0]`).
#[inline(always)]
pub fn dot_4x1(p: &[u8], w: &[u8], n4: usize) -> [i32; 8] {
    let (p, w) = (&p[..n4], &w[..4 * n4]);
    let mut pp = p.as_ptr();
    let mut ws = [w.as_ptr(), w[n4..].as_ptr(), w[2 * n4..].as_ptr(), w[3 * n4..].as_ptr()];
    let (mut s0, mut s1, mut s2, mut s3) = (0i32, 0, 0, 0);
    for _ in 0..n4 {
        pp = opaque(pp);
        ws = ws.map(opaque);
        let x = at(pp, 0);
        s0 += x * at_signed(ws[0], 0);
        s1 += x * at_signed(ws[1], 0);
        s2 += x * at_signed(ws[2], 0);
        s3 += x * at_signed(ws[3], 0);
        pp = pp.wrapping_add(1);
        ws = ws.map(|w| w.wrapping_add(1));
    }
    [s0, s1, s2, s3, 0, 0, 0, 0]
}

/// Tap `t` (of 25) of the 5x5/2 one-channel quad (see `conv::quad_5x5s2`): four channels'
/// weights (25 apart, at `*w`) against the bytes of the 7x7 patch (at `*x`) at offsets `xs`,
/// into `acc[4c + j]`. The weights are loaded at the tap, the pixels one at a time, as the C
/// kernel's barriers have it; the pointers pass through `opaque` in place (no copies).
#[inline(always)]
pub fn quad_tap(x: &mut *const u8, w: &mut *const u8, t: usize, xs: [usize; 4], acc: &mut [i32; 16]) {
    *w = opaque(*w);
    // t < 25: the caller's weights are 100 bytes.
    let t = t.min(24);
    let ws = [at_signed(*w, t), at_signed(*w, 25 + t), at_signed(*w, 50 + t), at_signed(*w, 75 + t)];
    for (j, off) in xs.into_iter().enumerate() {
        *x = opaque(*x);
        // Offsets below 49: the caller's patch is 49 bytes.
        let v = at(*x, off.min(48));
        let (mut a0, mut a1, mut a2, mut a3) =
            (acc[j] + v * ws[0], acc[4 + j] + v * ws[1], acc[8 + j] + v * ws[2], acc[12 + j] + v * ws[3]);
        settle(&mut a0, &mut a1, &mut a2, &mut a3);
        [acc[j], acc[4 + j], acc[8 + j], acc[12 + j]] = [a0, a1, a2, a3];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_kernels_agree_with_plain_sums() {
        let x: [u8; 12] = [0, 1, 2, 255, 128, 7, 9, 200, 3, 4, 5, 250];
        let w: [u8; 48] = core::array::from_fn(|i| (i as u8).wrapping_mul(37).wrapping_add(128));
        let plain = |a: &[u8], b: &[u8]| a.iter().zip(b).map(|(&a, &b)| i32::from(a) * i32::from(b as i8)).sum::<i32>();
        let y: [u8; 12] = core::array::from_fn(|i| x[11 - i]);
        let acc = dot_4x2(&x, &y, &w, 12);
        for r in 0..4 {
            assert_eq!(acc[r], plain(&x, &w[r * 12..r * 12 + 12]));
            assert_eq!(acc[4 + r], plain(&y, &w[r * 12..r * 12 + 12]));
            assert_eq!(dot_4x1(&x, &w, 12)[r], acc[r]);
        }
        assert_eq!(dot(&x[..11], &w[..11]), plain(&x[..11], &w[..11]));
        assert_eq!(sdotusp4(5, 0xff01_0203, 0x80ff_0102), 5 + 3 * 2 + 2 + (-1) + 255 * -128);
    }
}
