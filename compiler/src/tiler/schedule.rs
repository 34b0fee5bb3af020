//! One layer's L1 layout and its ordered steps: DMA transfers L2 ↔ L1 and kernel calls per
//! tile, double-buffered (transfers for tile t+1 run during tile t's kernel, output t is
//! written back while t+1 computes) or single-buffered and blocking (DORY's GAP8 target).

use frontnet_ir::plan::{
    Addr, Copy3d, Engine, Kernel, KernelCall, Level, Region, Step, TileShape, Transfer, WorkSplit,
};
use frontnet_runtime_gap8::abi;

use super::geometry::{Tile, channelwise, fused_conv_extent, max_input_extent, tiles};
use super::layers::{LayerOp, LayerSpec};

/// L2 addresses a layer reads and writes.
#[derive(Clone, Debug, Default)]
pub(super) struct L2Side {
    pub inputs: Vec<u32>,
    pub output: u32,
    pub weights: Option<u32>,
    pub kappa: Option<u32>,
    /// λ of a conv, or the bias of a linear layer.
    pub lambda: Option<u32>,
    /// L3 addresses of inputs / the output spilled to L3 (their tiles pass through L2 staging).
    pub inputs_l3: Vec<Option<u32>>,
    pub output_l3: Option<u32>,
    /// L2 staging slots per spilled input, and for a spilled output.
    pub in_stage: Vec<Vec<u32>>,
    pub out_stage: Vec<u32>,
}

/// How a layer's L1 is laid out for tile size `t` (offsets from 0, 4-byte aligned).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub(super) struct L1Layout {
    pub slots: u32,
    pub weight_slots: u32,
    /// Per input (two for an add): `slots` input slots.
    pub inputs: Vec<Vec<u32>>,
    pub outputs: Vec<u32>,
    pub weights: Vec<u32>,
    pub kappa: Vec<u32>,
    pub lambda: Vec<u32>,
    pub scratch: Option<u32>,
    pub im2col: Option<u32>,
    /// Bytes of each kind of buffer (one slot), for reports and errors.
    pub in_bytes: u32,
    pub out_bytes: u32,
    pub weight_bytes: u32,
    pub param_slot_bytes: u32,
    pub scratch_bytes: u32,
    pub im2col_bytes: u32,
    /// Cores the layer's kernels run on.
    pub cores: u32,
    /// The convs' cores share one set of im2col columns (`WorkSplit::Grid`).
    pub grid: bool,
    pub total: u32,
}

fn align4(x: u32) -> u32 {
    x.div_ceil(4) * 4
}

/// Weight bytes per output channel.
pub(super) fn weights_per_channel(spec: &LayerSpec) -> u32 {
    match &spec.kernel {
        Kernel::Conv(c) => c.weights_per_channel,
        Kernel::Linear(l) => l.inputs,
        _ => 0,
    }
}

pub(super) fn has_weights(spec: &LayerSpec) -> bool {
    matches!(spec.op, LayerOp::Conv { .. } | LayerOp::Linear)
}

/// The cores a layer runs on, whether its conv requantizes through windows (their table
/// lives in the im2col buffer) and whether its cores share the im2col columns (the grid split).
#[derive(Clone, Copy, Debug)]
pub(super) struct CoreUse {
    pub cores: u32,
    pub windows: bool,
    pub grid: bool,
}

/// The sizes of a layer's L1 buffers for tile size `t`: what the search compares, made
/// without placing them (the layout below places them in this order, each 4-byte aligned).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub(super) struct L1Sizes {
    pub slots: u32,
    pub weight_slots: u32,
    /// Inputs (two for an add), each with `slots` buffers.
    pub inputs: u32,
    pub in_bytes: u32,
    pub out_bytes: u32,
    pub weight_bytes: u32,
    pub param_slot_bytes: u32,
    pub kappa: bool,
    pub lambda: bool,
    pub scratch_bytes: Option<u32>,
    pub im2col_bytes: Option<u32>,
    pub cores: u32,
    pub grid: bool,
    pub total: u32,
}

/// The L1 buffer sizes for tile size `t`, `slots` activation buffers each, one im2col buffer
/// per core.
pub(super) fn l1_sizes(spec: &LayerSpec, t: TileShape, slots: u32, param_bytes: u32, cu: CoreUse) -> L1Sizes {
    let CoreUse { cores, windows, grid } = cu;
    let blocks = spec.out_shape[2].div_ceil(t.c);
    let weight_slots = if has_weights(spec) { if blocks > 1 { slots } else { 1 } } else { 0 };
    let [rows, cols] = max_input_extent(spec, t);
    let in_c = if channelwise(spec) { t.c } else { spec.in_shape[2] };
    let kappa = matches!(spec.op, LayerOp::Conv { .. });
    let lambda = kappa || spec.bias.is_some();
    let mut z = L1Sizes {
        slots,
        weight_slots,
        inputs: spec.inputs.len() as u32,
        in_bytes: match spec.op {
            LayerOp::Linear => spec.in_shape.iter().product(),
            _ => rows * cols * in_c,
        },
        out_bytes: t.h * t.w * t.c * spec.out_elem,
        weight_bytes: t.c * weights_per_channel(spec),
        param_slot_bytes: if lambda { t.c * param_bytes } else { 0 },
        kappa,
        lambda,
        scratch_bytes: fused_conv_extent(spec, t).map(|[r, c]| r * c * t.c),
        // The kernel ABI's buffer for the tile's channels (calls of fewer channels use less).
        im2col_bytes: match &spec.kernel {
            Kernel::Conv(c) if c.im2col => {
                let [rows, cols] = fused_conv_extent(spec, t).unwrap_or([t.h, t.w]);
                let split = if grid { abi::CoreSplit::Grid } else { abi::CoreSplit::Pixels };
                let columns = abi::columns_of(split, cores, c.im2col_columns(), rows * cols);
                Some(abi::im2col_layout(c.weights_per_channel, columns, t.c, windows).bytes)
            }
            _ => None,
        },
        cores,
        grid,
        total: 0,
    };
    let params = (u32::from(z.kappa) + u32::from(z.lambda)) * weight_slots * align4(z.param_slot_bytes);
    z.total = z.inputs * slots * align4(z.in_bytes)
        + slots * align4(z.out_bytes)
        + weight_slots * align4(z.weight_bytes)
        + params
        + z.scratch_bytes.map_or(0, align4)
        + z.im2col_bytes.map_or(0, align4);
    z
}

/// The L1 layout for tile size `t`: the buffers of [`l1_sizes`] placed one after another.
pub(super) fn l1_layout(spec: &LayerSpec, t: TileShape, slots: u32, param_bytes: u32, cu: CoreUse) -> L1Layout {
    let z = l1_sizes(spec, t, slots, param_bytes, cu);
    let mut l = L1Layout {
        slots,
        weight_slots: z.weight_slots,
        cores: z.cores,
        grid: z.grid,
        in_bytes: z.in_bytes,
        out_bytes: z.out_bytes,
        weight_bytes: z.weight_bytes,
        param_slot_bytes: z.param_slot_bytes,
        scratch_bytes: z.scratch_bytes.unwrap_or(0),
        im2col_bytes: z.im2col_bytes.unwrap_or(0),
        ..Default::default()
    };
    let mut at = 0u32;
    let mut take = |bytes: u32| {
        let a = at;
        at += align4(bytes);
        a
    };
    for _ in 0..z.inputs {
        let v: Vec<u32> = (0..slots).map(|_| take(z.in_bytes)).collect();
        l.inputs.push(v);
    }
    l.outputs = (0..slots).map(|_| take(z.out_bytes)).collect();
    l.weights = (0..z.weight_slots).map(|_| take(z.weight_bytes)).collect();
    if z.kappa {
        l.kappa = (0..z.weight_slots).map(|_| take(z.param_slot_bytes)).collect();
    }
    if z.lambda {
        l.lambda = (0..z.weight_slots).map(|_| take(z.param_slot_bytes)).collect();
    }
    l.scratch = z.scratch_bytes.map(&mut take);
    l.im2col = z.im2col_bytes.map(&mut take);
    l.total = at;
    debug_assert_eq!(l.total, z.total, "{}: the sizes' total is the layout's", spec.name);
    l
}

/// How the cores share a conv tile: the grid when the layout shares the columns, else the
/// im2col kernel's channel blocks or the conv's own pixels (before a fused pool).
fn work_split(spec: &LayerSpec, out: &Region, cores: u32, grid: bool) -> WorkSplit {
    match &spec.kernel {
        Kernel::Conv(c) if c.im2col && grid => WorkSplit::Grid,
        Kernel::Conv(c) if c.im2col => {
            let [rows, cols] =
                fused_conv_extent(spec, TileShape { h: out.h, w: out.w, c: out.c }).unwrap_or([out.h, out.w]);
            WorkSplit::for_conv(rows * cols, out.c, cores, abi::COUT_BLOCK)
        }
        _ => WorkSplit::Pixels,
    }
}

/// The L1 slots a tile's call uses: of its input (each input's), weights and output buffers.
#[derive(Clone, Copy, Debug)]
pub(super) struct Slots {
    pub input: usize,
    pub weights: usize,
    pub output: usize,
}

/// The work of a tile's kernel call on `cores` — its regions, pads and how the cores share it
/// — on no buffers yet: what the cost model reads of a call, so the tile search can bound a
/// tiling's cycles before laying out its L1.
pub(super) fn tile_work(spec: &LayerSpec, tile: &Tile, cores: u32, grid: bool) -> KernelCall {
    KernelCall {
        layer: 0,
        tile: 0,
        out: tile.out,
        input: tile.input,
        pads: tile.pads,
        in_addr: Vec::new(),
        out_addr: 0,
        weights_addr: None,
        kappa_addr: None,
        lambda_addr: None,
        scratch_addr: None,
        im2col_addr: None,
        im2col_bytes: 0,
        split: work_split(spec, &tile.out, cores, grid),
    }
}

/// The kernel call of tile number `index` of a layer: its work on the buffers of `slots`.
pub(super) fn kernel_call(
    spec: &LayerSpec,
    layer: u32,
    index: u32,
    tile: &Tile,
    layout: &L1Layout,
    slots: Slots,
) -> KernelCall {
    KernelCall {
        layer,
        tile: index,
        in_addr: layout.inputs.iter().map(|s| s[slots.input]).collect(),
        out_addr: layout.outputs[slots.output],
        weights_addr: layout.weights.get(slots.weights).copied(),
        kappa_addr: layout.kappa.get(slots.weights).copied(),
        lambda_addr: layout.lambda.get(slots.weights).copied(),
        scratch_addr: layout.scratch,
        im2col_addr: layout.im2col,
        im2col_bytes: layout.im2col_bytes,
        ..tile_work(spec, tile, layout.cores, layout.grid)
    }
}

/// The copy of `region` between a dense HWC tensor of `shape` (elements of `elem` bytes) and a
/// dense tile buffer, as runs of contiguous bytes.
pub(super) fn region_copy(shape: [u32; 3], region: &Region, elem: u32) -> (u32, Copy3d) {
    let [_, w, c] = shape;
    let offset = ((region.h0 * w + region.w0) * c + region.c0) * elem;
    let run = region.c * elem;
    let copy = if region.c == c && region.w == w {
        Copy3d::linear(region.h * w * c * elem)
    } else if region.c == c {
        let row = region.w * c * elem;
        Copy3d {
            len: row,
            n1: region.h,
            src_stride1: w * c * elem,
            dst_stride1: row,
            n2: 1,
            src_stride2: 0,
            dst_stride2: 0,
        }
    } else {
        Copy3d {
            len: run,
            n1: region.w,
            src_stride1: c * elem,
            dst_stride1: run,
            n2: region.h,
            src_stride2: w * c * elem,
            dst_stride2: region.w * run,
        }
    };
    (offset, copy)
}

/// Swaps the roles of source and destination strides (for L1 → L2 writes).
fn reversed(c: Copy3d) -> Copy3d {
    Copy3d {
        src_stride1: c.dst_stride1,
        dst_stride1: c.src_stride1,
        src_stride2: c.dst_stride2,
        dst_stride2: c.src_stride2,
        ..c
    }
}

/// Allocates transfer ids across the whole plan.
#[derive(Clone, Debug, Default)]
pub(super) struct Ids(pub u32);

impl Ids {
    pub(super) fn fresh(&mut self) -> u32 {
        self.0 += 1;
        self.0
    }
}

fn cluster(id: u32, src: Addr, dst: Addr, copy: Copy3d) -> Step {
    Step::Start(Transfer { id, engine: Engine::ClusterDma, src, dst, copy })
}

fn l2(offset: u32) -> Addr {
    Addr { level: Level::L2, offset }
}

fn l3(offset: u32) -> Addr {
    Addr { level: Level::L3, offset }
}

fn l1(offset: u32) -> Addr {
    Addr { level: Level::L1, offset }
}

/// Tracks what each L1 slot holds, so a tile whose input or weights are already there loads
/// nothing.
struct Loader<'a> {
    spec: &'a LayerSpec,
    tiles: &'a [Tile],
    layout: &'a L1Layout,
    side: &'a L2Side,
    param_bytes: u32,
    in_slot_key: Vec<Option<Region>>,
    w_slot_block: Vec<Option<u32>>,
    in_slot_of: Vec<usize>,
    w_slot_of: Vec<usize>,
}

impl Loader<'_> {
    /// Starts the transfers tile `k` needs (the previous tile being `prev`); their ids.
    fn issue(&mut self, k: usize, prev: Option<usize>, steps: &mut Vec<Step>, ids: &mut Ids) -> Vec<u32> {
        let tile = self.tiles[k];
        let mut started = Vec::new();
        // Input: reuse a slot that already holds this region, else the slot the previous tile
        // does not use (its kernel has finished).
        let slot = match self.in_slot_key.iter().position(|r| *r == Some(tile.input)) {
            Some(s) => s,
            None => {
                let s = match prev {
                    Some(p) if self.layout.slots > 1 => 1 - self.in_slot_of[p],
                    _ => 0,
                };
                for (i, base) in self.side.inputs.iter().enumerate() {
                    let (off, copy) = region_copy(self.spec.in_shape, &tile.input, 1);
                    let id = ids.fresh();
                    match self.side.inputs_l3.get(i).copied().flatten() {
                        // Spilled: L3 → L2 staging (blocking µDMA), then staging → L1.
                        Some(base3) => {
                            let stage = self.side.in_stage[i][s];
                            let up = ids.fresh();
                            steps.push(Step::Start(Transfer {
                                id: up,
                                engine: Engine::MicroDma,
                                src: l3(base3 + off),
                                dst: l2(stage),
                                copy,
                            }));
                            steps.push(Step::Wait(up));
                            steps.push(cluster(
                                id,
                                l2(stage),
                                l1(self.layout.inputs[i][s]),
                                Copy3d::linear(copy.bytes() as u32),
                            ));
                        }
                        None => steps.push(cluster(id, l2(base + off), l1(self.layout.inputs[i][s]), copy)),
                    }
                    started.push(id);
                }
                self.in_slot_key[s] = Some(tile.input);
                s
            }
        };
        self.in_slot_of[k] = slot;
        if self.layout.weight_slots == 0 {
            return started;
        }
        let ws = match self.w_slot_block.iter().position(|b| *b == Some(tile.block)) {
            Some(s) => s,
            None => {
                let s = match prev {
                    Some(p) if self.layout.weight_slots > 1 => 1 - self.w_slot_of[p],
                    _ => 0,
                };
                let c0 = tile.out.c0;
                let c = tile.out.c;
                let wpc = weights_per_channel(self.spec);
                let mut load = |src: Option<u32>, per: u32, dst: Option<&u32>, steps: &mut Vec<Step>| {
                    if let (Some(base), Some(&dst)) = (src, dst) {
                        let id = ids.fresh();
                        steps.push(cluster(id, l2(base + c0 * per), l1(dst), Copy3d::linear(c * per)));
                        started.push(id);
                    }
                };
                load(self.side.weights, wpc, self.layout.weights.get(s), steps);
                load(self.side.kappa, self.param_bytes, self.layout.kappa.get(s), steps);
                load(self.side.lambda, self.param_bytes, self.layout.lambda.get(s), steps);
                self.w_slot_block[s] = Some(tile.block);
                s
            }
        };
        self.w_slot_of[k] = ws;
        started
    }
}

/// The steps of one layer. `double`: double-buffered and asynchronous; otherwise every
/// transfer is waited for right away.
#[allow(clippy::too_many_arguments)]
pub(super) fn layer_steps(
    spec: &LayerSpec,
    layer_index: u32,
    t: TileShape,
    layout: &L1Layout,
    side: &L2Side,
    param_bytes: u32,
    double: bool,
    ids: &mut Ids,
) -> Vec<Step> {
    let all = tiles(spec, t);
    let mut steps = Vec::new();
    let mut loader = Loader {
        spec,
        tiles: &all,
        layout,
        side,
        param_bytes,
        in_slot_key: vec![None; layout.slots as usize],
        w_slot_block: vec![None; layout.weight_slots as usize],
        in_slot_of: vec![0; all.len()],
        w_slot_of: vec![0; all.len()],
    };
    let mut pending_loads: Vec<Vec<u32>> = vec![Vec::new(); all.len()];
    let mut pending_out: Vec<Option<u32>> = vec![None; all.len()];
    pending_loads[0] = loader.issue(0, None, &mut steps, ids);
    for k in 0..all.len() {
        for id in std::mem::take(&mut pending_loads[k]) {
            steps.push(Step::Wait(id));
        }
        if double && k + 1 < all.len() {
            pending_loads[k + 1] = loader.issue(k + 1, Some(k), &mut steps, ids);
        }
        let out_slot = if layout.slots > 1 { k % 2 } else { 0 };
        // The output slot must have been written back before it is reused.
        let reuse = if layout.slots > 1 { k.checked_sub(2) } else { k.checked_sub(1) };
        if let Some(j) = reuse
            && let Some(id) = pending_out[j].take()
        {
            steps.push(Step::Wait(id));
        }
        let tile = &all[k];
        let ws = loader.w_slot_of[k];
        let slots = Slots { input: loader.in_slot_of[k], weights: ws, output: out_slot };
        steps.push(Step::Kernel(kernel_call(spec, layer_index, k as u32, tile, layout, slots)));
        let (off, copy) = region_copy(spec.out_shape, &tile.out, spec.out_elem);
        let id = ids.fresh();
        match side.output_l3 {
            // Spilled: L1 → L2 staging, then staging → L3 (the µDMA is what the slot waits for).
            Some(base3) => {
                let stage = side.out_stage[out_slot];
                steps.push(cluster(id, l1(layout.outputs[out_slot]), l2(stage), Copy3d::linear(copy.bytes() as u32)));
                steps.push(Step::Wait(id));
                let down = ids.fresh();
                steps.push(Step::Start(Transfer {
                    id: down,
                    engine: Engine::MicroDma,
                    src: l2(stage),
                    dst: l3(base3 + off),
                    copy: reversed(copy),
                }));
                pending_out[k] = Some(down);
            }
            None => {
                steps.push(cluster(id, l1(layout.outputs[out_slot]), l2(side.output + off), reversed(copy)));
                pending_out[k] = Some(id);
            }
        }
        if !double {
            // Blocking: write back, then fetch the next tile.
            if let Some(last) = pending_out[k].take() {
                steps.push(Step::Wait(last));
            }
            if k + 1 < all.len() {
                pending_loads[k + 1] = loader.issue(k + 1, Some(k), &mut steps, ids);
            }
        }
    }
    for id in pending_out.into_iter().flatten() {
        steps.push(Step::Wait(id));
    }
    steps
}
