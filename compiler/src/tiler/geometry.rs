//! Tile geometry: which output region a tile produces, which input region it reads, and the
//! zero padding at its borders.

use frontnet_ir::plan::{Kernel, Region, TileShape};

use super::layers::{LayerOp, LayerSpec};

/// One tile of a layer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) struct Tile {
    pub out: Region,
    pub input: Region,
    pub pads: [u32; 4],
    /// Index of the output-channel block (weights change with it).
    pub block: u32,
}

/// Input rows `[lo, hi)` and pads `(before, after)` for outputs `[a, b)` of a window of
/// `k` taps, stride `s`, dilation `d`, padding `p` over an input of `n`.
fn window_span(a: u32, b: u32, k: u32, s: u32, d: u32, p: u32, n: u32) -> (u32, u32, u32, u32) {
    let start = a as i64 * s as i64 - p as i64;
    let end = (b as i64 - 1) * s as i64 + (k as i64 - 1) * d as i64 - p as i64 + 1;
    let lo = start.max(0) as u32;
    let hi = (end.min(n as i64)).max(lo as i64) as u32;
    (lo, hi, (lo as i64 - start) as u32, (end - hi as i64).max(0) as u32)
}

/// A sliding window: kernel, stride, dilation, pads `[top, left, bottom, right]`.
type Window = ([u32; 2], [u32; 2], [u32; 2], [u32; 4]);

/// The window of a layer's main op (none for element-wise and linear layers).
fn window(spec: &LayerSpec) -> Option<Window> {
    let u = |a: [usize; 2]| [a[0] as u32, a[1] as u32];
    match &spec.op {
        LayerOp::Conv { conv, .. } => {
            Some((u(conv.kernel), u(conv.stride), u(conv.dilation), conv.pads.map(|p| p as u32)))
        }
        LayerOp::Pool(p) => Some((u(p.kernel), u(p.stride), [1, 1], p.pads.map(|p| p as u32))),
        _ => None,
    }
}

/// Whether input channels follow output channels one to one (depthwise conv, pools, adds).
pub(super) fn channelwise(spec: &LayerSpec) -> bool {
    match &spec.kernel {
        Kernel::Conv(c) => c.depthwise,
        Kernel::Linear(_) => false,
        Kernel::MaxPool(_) | Kernel::AvgPool(_) | Kernel::Add(_) | Kernel::Requant(_) => true,
    }
}

/// Conv-output rows `[a, b)` a fused pool needs for its outputs `[p0, p1)`.
fn pooled_span(p0: u32, p1: u32, k: u32, s: u32, n: u32) -> (u32, u32) {
    (p0 * s, ((p1 - 1) * s + k).min(n))
}

/// Every tile of the layer for tile sizes `t`, channel blocks outermost, then rows, then columns.
pub(super) fn tiles(spec: &LayerSpec, t: TileShape) -> Vec<Tile> {
    let [oh, ow, oc] = spec.out_shape;
    let [ih, iw, ic] = spec.in_shape;
    let mut out = Vec::new();
    let blocks = oc.div_ceil(t.c);
    for b in 0..blocks {
        let c0 = b * t.c;
        let c = t.c.min(oc - c0);
        for r0 in (0..oh).step_by(t.h as usize) {
            let h = t.h.min(oh - r0);
            for q0 in (0..ow).step_by(t.w as usize) {
                let w = t.w.min(ow - q0);
                let out_region = frontnet_ir::plan::Region { h0: r0, w0: q0, c0, h, w, c };
                let (in_c0, in_c) = if channelwise(spec) { (c0, c) } else { (0, ic) };
                let (input, pads) = match window(spec) {
                    None => (frontnet_ir::plan::Region { h0: r0, w0: q0, c0: in_c0, h, w, c: in_c }, [0; 4]),
                    Some((k, s, d, p)) => {
                        // With a fused pool the conv must produce the rows the pool reads.
                        let (ra, rb, qa, qb) = match &spec.op {
                            LayerOp::Conv { pool: Some(pl), .. } => {
                                let (ra, rb) = pooled_span(
                                    r0,
                                    r0 + h,
                                    pl.kernel[0] as u32,
                                    pl.stride[0] as u32,
                                    spec.mid_shape[0],
                                );
                                let (qa, qb) = pooled_span(
                                    q0,
                                    q0 + w,
                                    pl.kernel[1] as u32,
                                    pl.stride[1] as u32,
                                    spec.mid_shape[1],
                                );
                                (ra, rb, qa, qb)
                            }
                            _ => (r0, r0 + h, q0, q0 + w),
                        };
                        let (h_lo, h_hi, pt, pb) = window_span(ra, rb, k[0], s[0], d[0], p[0], ih);
                        let (w_lo, w_hi, pl, pr) = window_span(qa, qb, k[1], s[1], d[1], p[1], iw);
                        let region = frontnet_ir::plan::Region {
                            h0: h_lo,
                            w0: w_lo,
                            c0: in_c0,
                            h: h_hi - h_lo,
                            w: w_hi - w_lo,
                            c: in_c,
                        };
                        (region, [pt, pl, pb, pr])
                    }
                };
                out.push(Tile { out: out_region, input, pads, block: b });
            }
        }
    }
    out
}

/// The conv-output extent `[rows, cols]` a fused pool tile needs (its L1 scratch).
pub(super) fn fused_conv_extent(spec: &LayerSpec, t: TileShape) -> Option<[u32; 2]> {
    match &spec.op {
        LayerOp::Conv { pool: Some(pl), .. } => Some([
            (t.h - 1) * pl.stride[0] as u32 + pl.kernel[0] as u32,
            (t.w - 1) * pl.stride[1] as u32 + pl.kernel[1] as u32,
        ]),
        _ => None,
    }
}

/// The largest input region any tile of size `t` reads: `[rows, cols]`.
pub(super) fn max_input_extent(spec: &LayerSpec, t: TileShape) -> [u32; 2] {
    let (rows, cols) = match fused_conv_extent(spec, t) {
        Some([r, c]) => (r, c),
        None => (t.h, t.w),
    };
    match window(spec) {
        None => [rows, cols],
        Some((k, s, d, _)) => [
            ((rows - 1) * s[0] + (k[0] - 1) * d[0] + 1).min(spec.in_shape[0]),
            ((cols - 1) * s[1] + (k[1] - 1) * d[1] + 1).min(spec.in_shape[1]),
        ],
    }
}
