//! The light layers on uint8 HWC bytes: pools, add, requantization, and the linear layer.
//! Their arithmetic is the golden interpreter's (exact, in 128 bits where it may be wide);
//! they are a few percent of a frame, so only the loops are tightened.

use frontnet_ir::PoolAttrs;
use frontnet_ir::plan::{AddKernel, Affine, AvgPoolKernel, LinearKernel, PoolWindow};

use super::dot::{DotImpl, LANES};
use crate::kernels_common::pool;

/// Pooling as the golden interpreter pools (padding skipped, `reduce(window, full size)`),
/// written into `out`.
fn pooled(x: &[u8], in_hwc: [usize; 3], p: &PoolWindow, out: &mut [u8], reduce: impl Fn(&[u8], usize) -> u8) {
    let u = |v: u32| v as usize;
    let attrs = PoolAttrs { kernel: p.kernel.map(u), stride: p.stride.map(u), pads: p.pads.map(u) };
    for (o, v) in out.iter_mut().zip(pool(x, in_hwc, &attrs, reduce)) {
        *o = v;
    }
}

pub fn max_pool(x: &[u8], in_hwc: [usize; 3], p: &PoolWindow, out_hwc: [usize; 3], out: &mut [u8]) {
    // Windows without padding, the common case, take the direct path.
    let [kh, kw] = p.kernel.map(|v| v as usize);
    let [sh, sw] = p.stride.map(|v| v as usize);
    let [h, w, c] = in_hwc;
    let [ho, wo, _] = out_hwc;
    let unpadded = ho > 0 && wo > 0 && p.pads == [0; 4] && (ho - 1) * sh + kh <= h && (wo - 1) * sw + kw <= w;
    if !unpadded {
        pooled(x, in_hwc, p, out, |win, _| win.iter().copied().max().unwrap_or(0));
        return;
    }
    for oy in 0..ho {
        for ox in 0..wo {
            let dst = &mut out[(oy * wo + ox) * c..][..c];
            dst.fill(0);
            for ky in 0..kh {
                for kx in 0..kw {
                    let src = &x[((oy * sh + ky) * w + ox * sw + kx) * c..][..c];
                    for (d, &s) in dst.iter_mut().zip(src) {
                        *d = (*d).max(s);
                    }
                }
            }
        }
    }
}

pub fn avg_pool(x: &[u8], in_hwc: [usize; 3], a: &AvgPoolKernel, out: &mut [u8]) {
    pooled(x, in_hwc, &a.window, out, |win, full| {
        let count = if a.count_include_pad { full } else { win.len() }.max(1) as i128;
        let sum: i128 = win.iter().map(|&v| i128::from(v)).sum();
        a.requant.apply((sum * i128::from(a.mul)).div_euclid(count) + i128::from(a.add)) as u8
    });
}

pub fn add(a: &[u8], b: &[u8], k: &AddKernel, out: &mut [u8]) {
    for ((o, &p), &q) in out.iter_mut().zip(a).zip(b) {
        *o = k.apply(p, q) as u8;
    }
}

pub fn requant(x: &[u8], r: &Affine, out: &mut [u8]) {
    // 256 possible inputs: a table.
    let table: Vec<u8> =
        (0..=255u8).map(|v| r.requant.apply(i128::from(v) * i128::from(r.mul) + i128::from(r.add)) as u8).collect();
    for (o, &v) in out.iter_mut().zip(x) {
        *o = table[usize::from(v)];
    }
}

#[derive(Clone, Debug)]
pub struct Linear {
    pub inputs: usize,
    k_pad: usize,
    /// `[outputs][k_pad]` int16.
    weights: Vec<i16>,
    bias: Vec<i64>,
    kernel: LinearKernel,
    pub outputs: usize,
}

impl Linear {
    pub(crate) fn new(kernel: &LinearKernel, weights: &[i8], bias: Vec<i64>) -> Result<Linear, String> {
        let inputs = kernel.inputs as usize;
        if inputs == 0 || !weights.len().is_multiple_of(inputs) {
            return Err(format!("{} weights for {inputs} inputs", weights.len()));
        }
        let outputs = weights.len() / inputs;
        if bias.len() != outputs {
            return Err(format!("{} biases for {outputs} outputs", bias.len()));
        }
        if 255i128 * 128 * inputs as i128 >= i128::from(i32::MAX) {
            return Err(format!("{inputs} inputs may overflow an int32 accumulator"));
        }
        let k_pad = inputs.div_ceil(LANES) * LANES;
        let mut padded = vec![0i16; outputs * k_pad];
        for (row, src) in padded.chunks_exact_mut(k_pad).zip(weights.chunks_exact(inputs)) {
            for (d, &s) in row.iter_mut().zip(src) {
                *d = i16::from(s);
            }
        }
        Ok(Linear { inputs, k_pad, weights: padded, bias, kernel: kernel.clone(), outputs })
    }

    /// Bytes per output value: 1 requantized, 4 as int32.
    pub fn out_elem(&self) -> usize {
        if self.kernel.fused.is_some() { 1 } else { 4 }
    }

    /// `out` gets the outputs as the kernels store them; an accumulator beyond int32 is an
    /// error naming the output, as on the chip it would wrap.
    pub(crate) fn run(&self, dot: DotImpl, x: &[u8], out: &mut [u8], patch: &mut Vec<i16>) -> Result<(), String> {
        patch.clear();
        patch.extend(x[..self.inputs].iter().map(|&v| i16::from(v)));
        patch.resize(self.k_pad, 0);
        for o in 0..self.outputs {
            let dot = dot.dot1(patch, &self.weights[o * self.k_pad..(o + 1) * self.k_pad]);
            let acc = i64::from(dot) + self.bias[o];
            let acc = i32::try_from(acc).map_err(|_| format!("output {o}: accumulator {acc} overflows int32"))?;
            match &self.kernel.fused {
                Some(f) => {
                    out[o] = f.requant.apply(i128::from(acc) * i128::from(f.mul) + i128::from(f.add)) as u8;
                }
                None => out[o * 4..o * 4 + 4].copy_from_slice(&acc.to_le_bytes()),
            }
        }
        Ok(())
    }
}
