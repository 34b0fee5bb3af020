//! Float convolution and linear layers as im2col + GEMM on matrixmultiply (BLIS-style blocking,
//! AVX/FMA kernels chosen at run time): the fast float reference. The plain loops of
//! `kernels_common` stay as the oracle these are tested against.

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
    let mut c = vec![0.0f32; ho * wo * cout_g];
    for g in 0..a.group {
        let cols = im2col(x, dims, a, g, [ho, wo]);
        times_transposed(&cols, &weights[g * cout_g * k..(g + 1) * cout_g * k], [ho * wo, k, cout_g], &mut c);
        for p in 0..ho * wo {
            for j in 0..cout_g {
                let co = g * cout_g + j;
                out[p * cout + co] = c[p * cout_g + j] + bias.map_or(0.0, |b| b[co]);
            }
        }
    }
    out
}

/// `y = W·x + b` with `W` `[Out × In]` row-major.
pub fn linear(x: &[f32], weights: &[f32], outs: usize, bias: Option<&[f32]>) -> Vec<f32> {
    let mut y = vec![0.0f32; outs];
    // y as a 1×Out row: x (1×In) times Wᵀ.
    times_transposed(x, weights, [1, x.len(), outs], &mut y);
    y.iter().enumerate().map(|(o, v)| v + bias.map_or(0.0, |b| b[o])).collect()
}

/// `c = a · bᵀ` for `a` `[m × k]`, `b` `[n × k]` and `c` `[m × n]`, all row-major.
fn times_transposed(a: &[f32], b: &[f32], [m, k, n]: [usize; 3], c: &mut [f32]) {
    assert!(a.len() >= m * k && b.len() >= n * k && c.len() >= m * n, "GEMM operands shorter than their shapes");
    let stride = |v: usize| isize::try_from(v).expect("a matrix dimension fits isize");
    #[allow(unsafe_code)]
    // SAFETY: the pointers come from slices at least as long as the strided extents read (a:
    // m·k, b: n·k) and written (c: m·n, rows of n, no two elements alike), checked above; c is
    // not aliased by a or b (a unique borrow).
    unsafe {
        matrixmultiply::sgemm(
            m,
            k,
            n,
            1.0,
            a.as_ptr(),
            stride(k),
            1,
            b.as_ptr(),
            1,
            stride(k),
            0.0,
            c.as_mut_ptr(),
            stride(n),
            1,
        );
    }
}
