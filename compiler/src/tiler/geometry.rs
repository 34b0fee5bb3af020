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

/// A tile's extent along one spatial axis: outputs `[o0, o0 + len)`, the inputs they read
/// `[i0, i0 + in_len)` and the zero padding before and after those.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Span {
    o0: u32,
    len: u32,
    i0: u32,
    in_len: u32,
    pads: [u32; 2],
}

impl Span {
    /// Whether two spans give the kernel the same work (they differ only in position).
    fn same_work(&self, other: &Span) -> bool {
        (self.len, self.in_len, self.pads) == (other.len, other.in_len, other.pads)
    }
}

/// The spans of tiles of `step` outputs along spatial axis `axis` (0 rows, 1 columns).
fn spans(spec: &LayerSpec, axis: usize, step: u32) -> Vec<Span> {
    let n = spec.out_shape[axis];
    (0..n)
        .step_by(step.max(1) as usize)
        .map(|o0| {
            let len = step.min(n - o0);
            let Some((k, s, d, p)) = window(spec) else {
                return Span { o0, len, i0: o0, in_len: len, pads: [0; 2] };
            };
            // With a fused pool the conv must produce the rows the pool reads.
            let (a, b) = match &spec.op {
                LayerOp::Conv { pool: Some(pl), .. } => {
                    pooled_span(o0, o0 + len, pl.kernel[axis] as u32, pl.stride[axis] as u32, spec.mid_shape[axis])
                }
                _ => (o0, o0 + len),
            };
            let (lo, hi, before, after) = window_span(a, b, k[axis], s[axis], d[axis], p[axis], spec.in_shape[axis]);
            Span { o0, len, i0: lo, in_len: hi - lo, pads: [before, after] }
        })
        .collect()
}

/// The channel blocks of tiles of `step` output channels: (first channel, channels).
fn channel_blocks(spec: &LayerSpec, step: u32) -> impl Iterator<Item = (u32, u32)> {
    let oc = spec.out_shape[2];
    (0..oc.div_ceil(step.max(1))).map(move |b| (b * step, step.min(oc - b * step)))
}

/// The tile of channel block `block` (channels `[c0, c0 + c)`) over spans `r` and `q`.
fn tile_of(spec: &LayerSpec, block: u32, (c0, c): (u32, u32), r: &Span, q: &Span) -> Tile {
    let (in_c0, in_c) = if channelwise(spec) { (c0, c) } else { (0, spec.in_shape[2]) };
    Tile {
        out: Region { h0: r.o0, w0: q.o0, c0, h: r.len, w: q.len, c },
        input: Region { h0: r.i0, w0: q.i0, c0: in_c0, h: r.in_len, w: q.in_len, c: in_c },
        pads: [r.pads[0], q.pads[0], r.pads[1], q.pads[1]],
        block,
    }
}

/// Every tile of the layer for tile sizes `t`, channel blocks outermost, then rows, then columns.
pub(super) fn tiles(spec: &LayerSpec, t: TileShape) -> Vec<Tile> {
    let (rows, cols) = (spans(spec, 0, t.h), spans(spec, 1, t.w));
    let mut out = Vec::with_capacity(rows.len() * cols.len());
    for (b, block) in channel_blocks(spec, t.c).enumerate() {
        for r in &rows {
            for q in &cols {
                out.push(tile_of(spec, b as u32, block, r, q));
            }
        }
    }
    out
}

/// The number of tiles of size `t`.
pub(super) fn tile_count(spec: &LayerSpec, t: TileShape) -> u64 {
    let [oh, ow, oc] = spec.out_shape;
    let n = |size: u32, step: u32| u64::from(size.div_ceil(step.max(1)));
    n(oh, t.h) * n(ow, t.w) * n(oc, t.c)
}

/// The tiles of size `t` that differ in their work (extents and pads, not position), each with
/// how many tiles do that work: what a per-tile cost summed over [`tiles`] needs, in a few
/// items whatever the tile count.
pub(super) fn tile_classes(spec: &LayerSpec, t: TileShape) -> Vec<(u64, Tile)> {
    let classes = |spans: Vec<Span>| {
        let mut v: Vec<(u64, Span)> = Vec::new();
        for s in spans {
            match v.iter_mut().find(|(_, c)| c.same_work(&s)) {
                Some((n, _)) => *n += 1,
                None => v.push((1, s)),
            }
        }
        v
    };
    let (rows, cols) = (classes(spans(spec, 0, t.h)), classes(spans(spec, 1, t.w)));
    let mut blocks: Vec<(u64, u32, (u32, u32))> = Vec::new();
    for (b, block) in channel_blocks(spec, t.c).enumerate() {
        match blocks.iter_mut().find(|(_, _, c)| c.1 == block.1) {
            Some((n, _, _)) => *n += 1,
            None => blocks.push((1, b as u32, block)),
        }
    }
    let mut out = Vec::with_capacity(blocks.len() * rows.len() * cols.len());
    for (nb, b, block) in &blocks {
        for (nr, r) in &rows {
            for (nq, q) in &cols {
                out.push((nb * nr * nq, tile_of(spec, *b, *block, r, q)));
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
