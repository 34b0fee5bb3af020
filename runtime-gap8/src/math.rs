//! `exp` and `ln` in double precision for the dequantized outputs' Sigmoid / Softmax /
//! LogSoftmax (core has neither in `no_std`). Relative error under 1e-15 on the ranges they
//! see; off the run path.

const LN2: f64 = core::f64::consts::LN_2;
/// ln 2 in two parts (Cody and Waite), so that k·ln2 is exact in the range reduction.
const LN2_HI: f64 = 6.931_471_803_691_238e-1;
const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;

/// e^x: x = k·ln2 + r with |r| ≤ ln2/2, a degree-16 Taylor series of e^r, times 2^k.
pub fn exp(x: f64) -> f64 {
    if x.is_nan() {
        return x;
    }
    if x > 709.7 {
        return f64::INFINITY;
    }
    if x < -745.0 {
        return 0.0;
    }
    let k = (x / LN2 + if x < 0.0 { -0.5 } else { 0.5 }) as i64;
    let r = (x - k as f64 * LN2_HI) - k as f64 * LN2_LO;
    let (mut term, mut sum) = (1.0f64, 1.0f64);
    for n in 1..=16 {
        term *= r / n as f64;
        sum += term;
    }
    // 2^k in two steps, so that k down to -1074 stays representable.
    let half = k / 2;
    sum * pow2(half) * pow2(k - half)
}

/// 2^k for k in the normal range (|k| ≤ 1022).
fn pow2(k: i64) -> f64 {
    f64::from_bits(((k + 1023) as u64) << 52)
}

/// ln x for x > 0: x = m·2^e with m in [√½, √2), ln m = 2·atanh((m-1)/(m+1)) as a series.
pub fn ln(x: f64) -> f64 {
    if x.is_nan() || x < 0.0 {
        return f64::NAN;
    }
    if x == 0.0 {
        return f64::NEG_INFINITY;
    }
    if x.is_infinite() {
        return x;
    }
    let (mut m, mut e) = (x, 0i64);
    while m >= core::f64::consts::SQRT_2 {
        m /= 2.0;
        e += 1;
    }
    while m < core::f64::consts::FRAC_1_SQRT_2 {
        m *= 2.0;
        e -= 1;
    }
    let s = (m - 1.0) / (m + 1.0);
    let (s2, mut term, mut sum) = (s * s, s, 0.0f64);
    for n in 0..30 {
        sum += term / (2 * n + 1) as f64;
        term *= s2;
    }
    2.0 * sum + e as f64 * LN2
}

#[cfg(test)]
mod tests {
    extern crate std;

    #[test]
    fn exp_and_ln_match_the_platform_libm() {
        for i in -4000..4000 {
            let x = f64::from(i) / 97.0;
            let (ours, libm) = (super::exp(x), x.exp());
            assert!((ours - libm).abs() <= 4e-15 * libm, "exp({x}): {ours} vs {libm}");
            let y = (f64::from(i) / 50.0).exp();
            let (ours, libm) = (super::ln(y), y.ln());
            assert!((ours - libm).abs() <= 4e-15 * libm.abs().max(1.0), "ln({y}): {ours} vs {libm}");
        }
    }
}
