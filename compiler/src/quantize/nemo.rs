//! NEMO's quantization rules (pytorch-nemo 0.0.7, as documented with the PULP-Frontnet
//! reference data), as pure functions.
//!
//! - weights: `eps_W = (α_W + β_W) / (2^bits − 1)`, `W_int = clamp(floor(W/eps_W + 0.5), lo, hi)`
//!   with `lo = −ceil(α_W/eps_W)`, `hi = floor(β_W/eps_W) + 1`;
//! - batch-norm: `κ = γ/sqrt(var + ε)`, `λ = β − κ·μ`, quantized with 12 bits:
//!   `eps_κ = 2·max|κ| / 4095`, `eps_λ = eps_κ · eps_in`, `κ_int = round(κ/eps_κ)`, `λ_int = round(λ/eps_λ)`;
//! - PACT activation (`α` clipping, unsigned `bits`): `eps_out = α / (2^bits − 1)`,
//!   `D = 2^ceil(log2(32·eps_out/eps_in))` capped at `2^24`, `M = round(D·eps_in/eps_out)`,
//!   `y = clamp((x·M) >> log2 D, 0, 2^bits − 1)`.
//!
//! Rounding is `floor(v + 0.5)` throughout. Everything is computed in float32, as NEMO does
//! on PyTorch tensors: in float64 the λ integers of Frontnet land up to 3 away from NEMO's,
//! in float32 within the ±1 (κ) / ±2 (λ) its own recomputation shows.

/// Batch-norm parameters are quantized to this many bits (NEMO's `kappa_bits`).
pub const BN_BITS: u32 = 12;
/// NEMO caps the requantization divisor at 2^24.
pub const MAX_LOG2_D: u32 = 24;

fn round_half_up(v: f32) -> f32 {
    (v + 0.5).floor()
}

/// A tensor of weights quantized per layer.
#[derive(Clone, Debug, PartialEq)]
pub struct QuantizedWeights {
    pub ints: Vec<i64>,
    pub eps: f32,
    pub range: (i64, i64),
}

/// Quantizes weights to `bits` levels over `[−alpha, beta]`.
pub(crate) fn quantize_weights(w: &[f32], alpha: f32, beta: f32, bits: u32) -> Result<QuantizedWeights, String> {
    if !(alpha.is_finite() && beta.is_finite()) || alpha < 0.0 || beta < 0.0 {
        return Err(format!("weight range α = {alpha}, β = {beta} must be finite and non-negative"));
    }
    if !(2..=8).contains(&bits) {
        return Err(format!("W_bits = {bits} is out of range (2..=8: weights are stored as int8)"));
    }
    let levels = ((1u32 << bits) - 1) as f32;
    let span = alpha + beta;
    if span == 0.0 {
        // An all-zero layer: any scale represents it.
        return Ok(QuantizedWeights { ints: vec![0; w.len()], eps: 1.0, range: (0, 0) });
    }
    let eps = span / levels;
    let lo = -(alpha / eps).ceil() as i64;
    let hi = (beta / eps).floor() as i64 + 1;
    if lo < -128 || hi > 127 {
        return Err(format!("weight levels {lo}..={hi} do not fit int8"));
    }
    let ints = w.iter().map(|&x| (round_half_up(x / eps) as i64).clamp(lo, hi)).collect();
    Ok(QuantizedWeights { ints, eps, range: (lo, hi) })
}

/// Batch-norm folded into integers: `y_int = κ_int·acc + λ_int` at scale `eps_out`.
#[derive(Clone, Debug, PartialEq)]
pub struct BnInts {
    pub kappa: Vec<i64>,
    pub lambda: Vec<i64>,
    pub eps_out: f32,
}

/// `kappa`/`lambda` are the real per-channel scale and offset (`κ = γ/σ`, `λ = β − κμ`);
/// `eps_in` is the accumulator's scale.
pub(crate) fn quantize_bn(kappa: &[f32], lambda: &[f32], eps_in: f32) -> Result<BnInts, String> {
    let max = kappa.iter().fold(0.0f32, |m, k| m.max(k.abs()));
    if !(max.is_finite() && max > 0.0) {
        return Err("batch-norm scale is zero or not finite in every channel".into());
    }
    let eps_kappa = 2.0 * max / ((1u32 << BN_BITS) - 1) as f32;
    let eps_lambda = eps_kappa * eps_in;
    let to_int = |v: f32, eps: f32| -> Result<i64, String> {
        let q = round_half_up(v / eps);
        if q.is_finite() && q.abs() < 9.0e15 {
            Ok(q as i64)
        } else {
            Err(format!("batch-norm value {v} does not quantize"))
        }
    };
    Ok(BnInts {
        kappa: kappa.iter().map(|&k| to_int(k, eps_kappa)).collect::<Result<_, _>>()?,
        lambda: lambda.iter().map(|&l| to_int(l, eps_lambda)).collect::<Result<_, _>>()?,
        eps_out: eps_lambda,
    })
}

/// PACT requantization from scale `eps_in` to `eps_out`: multiplier `M` and `log2 D`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Requantizer {
    pub mul: i64,
    pub log2_d: u32,
}

pub(crate) fn pact_requantizer(eps_in: f32, eps_out: f32) -> Result<Requantizer, String> {
    if !(eps_in > 0.0 && eps_out > 0.0 && eps_in.is_finite() && eps_out.is_finite()) {
        return Err(format!("scales eps_in = {eps_in}, eps_out = {eps_out} must be positive and finite"));
    }
    let log2_d = (32.0 * eps_out / eps_in).log2().ceil().clamp(0.0, MAX_LOG2_D as f32) as u32;
    let mul = round_half_up((1u32 << log2_d) as f32 * eps_in / eps_out) as i64;
    Ok(Requantizer { mul, log2_d })
}

/// The scale of an unsigned PACT activation with clipping value `alpha`.
pub fn pact_eps(alpha: f32, bits: u32) -> f32 {
    alpha / ((1u32 << bits) - 1) as f32
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frontnet_first_layer_matches_nemo() {
        // 160x32 `relu1` in frontnet-160x32.qat.json: eps_in 3.81378811198374e-07, alpha 34.0628…
        let r = pact_requantizer(3.813_788e-7, pact_eps(34.062_817, 8)).unwrap();
        assert_eq!(r, Requantizer { mul: 48, log2_d: 24 });
        let r = pact_requantizer(4.576_974e-7, 0.078_595_45).unwrap();
        assert_eq!(r, Requantizer { mul: 49, log2_d: 23 });
    }

    #[test]
    fn weights_use_the_asymmetric_range() {
        let q = quantize_weights(&[-0.5, 0.0, 0.26, 1.0], 0.5, 1.0, 3).unwrap();
        // eps = 1.5 / 7; lo = -ceil(0.5/eps) = -3, hi = floor(1/eps) + 1 = 5
        assert_eq!(q.range, (-3, 5));
        assert_eq!(q.ints, vec![-2, 0, 1, 5]);
        assert!(quantize_weights(&[0.0], 1.0, 1.0, 9).is_err());
        assert!(quantize_weights(&[0.0], f32::NAN, 1.0, 7).is_err());
    }

    #[test]
    fn bn_scale_is_12_bit() {
        let b = quantize_bn(&[2.0, -1.0], &[0.5, 0.0], 0.25).unwrap();
        let eps_k = 4.0f32 / 4095.0;
        // The largest |κ| always sits at 2047.5 steps: float32 noise decides 2047 or 2048.
        assert!(matches!(b.kappa[0], 2047 | 2048), "{:?}", b.kappa);
        assert_eq!(b.kappa[1], -1024); // -1023.75 steps
        assert_eq!(b.lambda[0], (0.5 / (eps_k * 0.25) + 0.5).floor() as i64);
        assert!(quantize_bn(&[0.0], &[1.0], 1.0).is_err());
    }
}
