//! Float convolution and linear layers as im2col + GEMM on faer: the fast float reference.
//! The plain loops of `kernels_common` stay as the oracle these are tested against.

use faer::{Accum, Mat, MatRef, Par};
use frontnet_ir::ConvAttrs;
use frontnet_ir::shape::window_out;

/// `[Ho·Wo, Kh·Kw·Cin/group]` patch matrix of one group, row-major, zero-padded, in the same
/// inner order as the OHWI weights (`kh`, `kw`, `ci`).
fn im2col(x: &[f32], [h, w, cin]: [usize; 3], a: &ConvAttrs, group: usize, [ho, wo]: [usize; 2]) -> Vec<f32> {
    let [kh, kw] = a.kernel;
    let cin_g = cin / a.group;
    let k = kh * kw * cin_g;
    let mut cols = vec![0.0f32; ho * wo * k];
    for oh in 0..ho {
        for ow in 0..wo {
            let row = &mut cols[(oh * wo + ow) * k..(oh * wo + ow + 1) * k];
            for ky in 0..kh {
                let Some(ih) = (oh * a.stride[0] + ky * a.dilation[0]).checked_sub(a.pads[0]).filter(|&i| i < h) else {
                    continue;
                };
                for kx in 0..kw {
                    let Some(iw) = (ow * a.stride[1] + kx * a.dilation[1]).checked_sub(a.pads[1]).filter(|&i| i < w)
                    else {
                        continue;
                    };
                    let src = (ih * w + iw) * cin + group * cin_g;
                    let dst = (ky * kw + kx) * cin_g;
                    row[dst..dst + cin_g].copy_from_slice(&x[src..src + cin_g]);
                }
            }
        }
    }
    cols
}

/// HWC convolution: for each group, `[Ho·Wo × K] · [K × Cout/group]`.
pub fn conv(
    x: &[f32],
    dims: [usize; 3],
    weights: &[f32],
    cout: usize,
    a: &ConvAttrs,
    bias: Option<&[f32]>,
) -> Vec<f32> {
    let [h, w, cin] = dims;
    let ho = window_out(h, a.pads[0], a.pads[2], a.kernel[0], a.stride[0], a.dilation[0]).unwrap_or(0);
    let wo = window_out(w, a.pads[1], a.pads[3], a.kernel[1], a.stride[1], a.dilation[1]).unwrap_or(0);
    let cin_g = cin / a.group;
    let cout_g = cout / a.group;
    let k = a.kernel[0] * a.kernel[1] * cin_g;
    let mut out = vec![0.0f32; ho * wo * cout];
    let mut c = Mat::<f32>::zeros(ho * wo, cout_g);
    for g in 0..a.group {
        let cols = im2col(x, dims, a, g, [ho, wo]);
        let lhs = MatRef::from_row_major_slice(&cols, ho * wo, k);
        let rhs = MatRef::from_row_major_slice(&weights[g * cout_g * k..(g + 1) * cout_g * k], cout_g, k).transpose();
        faer::linalg::matmul::matmul(c.as_mut(), Accum::Replace, lhs, rhs, 1.0, Par::Seq);
        for p in 0..ho * wo {
            for j in 0..cout_g {
                let co = g * cout_g + j;
                out[p * cout + co] = c[(p, j)] + bias.map_or(0.0, |b| b[co]);
            }
        }
    }
    out
}

/// `y = W·x + b` with `W` `[Out × In]` row-major.
pub fn linear(x: &[f32], weights: &[f32], outs: usize, bias: Option<&[f32]>) -> Vec<f32> {
    let lhs = MatRef::from_row_major_slice(weights, outs, x.len());
    let rhs = MatRef::from_column_major_slice(x, x.len(), 1);
    let mut c = Mat::<f32>::zeros(outs, 1);
    faer::linalg::matmul::matmul(c.as_mut(), Accum::Replace, lhs, rhs, 1.0, Par::Seq);
    (0..outs).map(|o| c[(o, 0)] + bias.map_or(0.0, |b| b[o])).collect()
}
