//! What the float and integer kernels share: convolution and pooling windows over HWC tensors,
//! the node-input accessors, the choice of float kernels. Written for clarity, not speed: this
//! is the oracle.

use std::ops::AddAssign;

use frontnet_ir::shape::window_out;
use frontnet_ir::{ConvAttrs, Node, PoolAttrs};

use crate::activation::Activation;
use crate::error::{Result, RuntimeError};

/// Output `[Ho, Wo, Cout]` of a convolution, accumulated with `mac(x, w)` in type `A`.
/// Zero padding: taps outside the input contribute nothing.
pub fn conv_accumulate<T: Copy, A: Copy + Default + AddAssign>(
    x: &[T],
    [h, w, cin]: [usize; 3],
    weights: &[T],
    cout: usize,
    a: &ConvAttrs,
    mac: impl Fn(T, T) -> A,
) -> (Vec<A>, [usize; 3]) {
    let [kh, kw] = a.kernel;
    let cin_g = cin / a.group;
    let cout_g = cout / a.group;
    let ho = window_out(h, a.pads[0], a.pads[2], kh, a.stride[0], a.dilation[0]).unwrap_or(0);
    let wo = window_out(w, a.pads[1], a.pads[3], kw, a.stride[1], a.dilation[1]).unwrap_or(0);
    let mut out = vec![A::default(); ho * wo * cout];
    for oh in 0..ho {
        for ow in 0..wo {
            for co in 0..cout {
                let g = co / cout_g;
                let mut acc = A::default();
                for ky in 0..kh {
                    let Some(ih) = (oh * a.stride[0] + ky * a.dilation[0]).checked_sub(a.pads[0]).filter(|&i| i < h)
                    else {
                        continue;
                    };
                    for kx in 0..kw {
                        let Some(iw) =
                            (ow * a.stride[1] + kx * a.dilation[1]).checked_sub(a.pads[1]).filter(|&i| i < w)
                        else {
                            continue;
                        };
                        let x_base = (ih * w + iw) * cin + g * cin_g;
                        let w_base = ((co * kh + ky) * kw + kx) * cin_g;
                        for ci in 0..cin_g {
                            acc += mac(x[x_base + ci], weights[w_base + ci]);
                        }
                    }
                }
                out[(oh * wo + ow) * cout + co] = acc;
            }
        }
    }
    (out, [ho, wo, cout])
}

/// Applies `reduce(values in the window, window size including padding)` to every pooling
/// window of an HWC tensor. Padded positions are not passed to `reduce`.
pub fn pool<T: Copy, R>(x: &[T], [h, w, c]: [usize; 3], p: &PoolAttrs, reduce: impl Fn(&[T], usize) -> R) -> Vec<R> {
    let [kh, kw] = p.kernel;
    let ho = window_out(h, p.pads[0], p.pads[2], kh, p.stride[0], 1).unwrap_or(0);
    let wo = window_out(w, p.pads[1], p.pads[3], kw, p.stride[1], 1).unwrap_or(0);
    let mut out = Vec::with_capacity(ho * wo * c);
    let mut window = Vec::with_capacity(kh * kw);
    for oh in 0..ho {
        for ow in 0..wo {
            for ch in 0..c {
                window.clear();
                for ky in 0..kh {
                    let Some(ih) = (oh * p.stride[0] + ky).checked_sub(p.pads[0]).filter(|&i| i < h) else {
                        continue;
                    };
                    for kx in 0..kw {
                        let Some(iw) = (ow * p.stride[1] + kx).checked_sub(p.pads[1]).filter(|&i| i < w) else {
                            continue;
                        };
                        window.push(x[(ih * w + iw) * c + ch]);
                    }
                }
                out.push(reduce(&window, kh * kw));
            }
        }
    }
    out
}

/// Constant padding of an HWC tensor; `pads` are `[top, left, bottom, right]`.
pub fn pad<T: Copy>(x: &[T], [h, w, c]: [usize; 3], pads: [usize; 4], value: T) -> Vec<T> {
    let (ho, wo) = (h + pads[0] + pads[2], w + pads[1] + pads[3]);
    let mut out = vec![value; ho * wo * c];
    for ih in 0..h {
        for iw in 0..w {
            let src = (ih * w + iw) * c;
            let dst = ((ih + pads[0]) * wo + iw + pads[1]) * c;
            out[dst..dst + c].copy_from_slice(&x[src..src + c]);
        }
    }
    out
}

/// Mean over H and W of an HWC tensor, per channel, with `finish(sum, count)`.
pub fn global_pool<T: Copy, A: Copy + Default + AddAssign, R>(
    x: &[T],
    [h, w, c]: [usize; 3],
    widen: impl Fn(T) -> A,
    finish: impl Fn(A, usize) -> R,
) -> Vec<R> {
    (0..c)
        .map(|ch| {
            let mut sum = A::default();
            for i in 0..h * w {
                sum += widen(x[i * c + ch]);
            }
            finish(sum, h * w)
        })
        .collect()
}

/// How float convolutions and linear layers are computed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum FloatKernels {
    /// im2col + GEMM on matrixmultiply (float32 accumulation): the fast reference.
    #[default]
    Gemm,
    /// The plain loops (float64 accumulation): the oracle.
    Naive,
}

/// The `i`-th input, which validation guarantees exists.
pub(crate) fn input<'a>(node: &Node, ins: &'a [Option<Activation>], i: usize) -> Result<&'a Activation> {
    ins.get(i).and_then(Option::as_ref).ok_or_else(|| RuntimeError::node(&node.name, format!("missing input #{i}")))
}

pub(crate) fn spatial(node: &Node, a: &Activation) -> Result<[usize; 3]> {
    match a.shape.as_slice() {
        &[h, w, c] => Ok([h, w, c]),
        s => Err(RuntimeError::node(&node.name, format!("expected an [H, W, C] input, found {s:?}"))),
    }
}
