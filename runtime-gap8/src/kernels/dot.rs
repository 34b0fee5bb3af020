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
    // Encoded with .insn (funct7 0b1000011 with the .b size bits, funct3 0b001, the PULP SIMD
    // opcode 0x57) so that any RV32 assembler takes it.
    #[allow(unsafe_code)]
    unsafe {
        core::arch::asm!(
            ".insn r 0x57, 1, 0x4e, {acc}, {x}, {w}",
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

/// The word at `at` of a byte slice (misaligned words are fine on the GAP8 cores).
#[inline(always)]
pub fn word(s: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([s[at], s[at + 1], s[at + 2], s[at + 3]])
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
    let (p, q) = (&p[..n4], &q[..n4]);
    let (w0, w1, w2, w3) = (&w[..n4], &w[n4..2 * n4], &w[2 * n4..3 * n4], &w[3 * n4..4 * n4]);
    let (mut s0, mut s1, mut s2, mut s3, mut t0, mut t1, mut t2, mut t3) = (0i32, 0, 0, 0, 0, 0, 0, 0);
    let rows = p.chunks_exact(4).zip(q.chunks_exact(4)).zip(w0.chunks_exact(4).zip(w1.chunks_exact(4)));
    let rows = rows.zip(w2.chunks_exact(4).zip(w3.chunks_exact(4)));
    for (((x, y), (a0, a1)), (a2, a3)) in rows {
        if cfg!(feature = "xpulpv2") {
            let (x, y) = (word(x, 0), word(y, 0));
            let (a0, a1, a2, a3) = (word(a0, 0), word(a1, 0), word(a2, 0), word(a3, 0));
            s0 = sdotusp4(s0, x, a0);
            s1 = sdotusp4(s1, x, a1);
            s2 = sdotusp4(s2, x, a2);
            s3 = sdotusp4(s3, x, a3);
            t0 = sdotusp4(t0, y, a0);
            t1 = sdotusp4(t1, y, a1);
            t2 = sdotusp4(t2, y, a2);
            t3 = sdotusp4(t3, y, a3);
        } else {
            // Byte products, each activation and weight loaded once per 8 MACs.
            for b in 0..4 {
                let (xv, yv) = (i32::from(x[b]), i32::from(y[b]));
                let (v0, v1, v2, v3) =
                    (i32::from(a0[b] as i8), i32::from(a1[b] as i8), i32::from(a2[b] as i8), i32::from(a3[b] as i8));
                s0 += xv * v0;
                s1 += xv * v1;
                s2 += xv * v2;
                s3 += xv * v3;
                t0 += yv * v0;
                t1 += yv * v1;
                t2 += yv * v2;
                t3 += yv * v3;
            }
        }
    }
    [s0, s1, s2, s3, t0, t1, t2, t3]
}

/// A lone last pixel: one column against four weight rows (`[p·w0, .., p·w3, 0, 0, 0, 0]`).
#[inline(always)]
pub fn dot_4x1(p: &[u8], w: &[u8], n4: usize) -> [i32; 8] {
    let p = &p[..n4];
    let (w0, w1, w2, w3) = (&w[..n4], &w[n4..2 * n4], &w[2 * n4..3 * n4], &w[3 * n4..4 * n4]);
    let (mut s0, mut s1, mut s2, mut s3) = (0i32, 0, 0, 0);
    for (i, &xb) in p.iter().enumerate() {
        let x = i32::from(xb);
        s0 += x * i32::from(w0[i] as i8);
        s1 += x * i32::from(w1[i] as i8);
        s2 += x * i32::from(w2[i] as i8);
        s3 += x * i32::from(w3[i] as i8);
    }
    [s0, s1, s2, s3, 0, 0, 0, 0]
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
