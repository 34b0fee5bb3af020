//! Tile search: for each layer, the output tile and core count of the lowest estimated cycles
//! whose L1 layout fits the budget. The estimate of a candidate does not depend on where its
//! buffers live in L2, so tiles are chosen before any placement.

use frontnet_ir::plan::{Budgets, Kernel, TileShape};

use super::err;
use super::geometry;
use super::layers::{LayerOp, LayerSpec};
use super::schedule::{CoreUse, Ids, L1Layout, L1Sizes, L2Side, l1_layout, l1_sizes, layer_steps, tile_work};
use crate::cost::{CostParams, kernel_cycles, simulate};
use crate::error::{CompileError, Result};
use crate::target::Target;

/// The search's bounds: every axis of up to `EXHAUSTIVE_AXIS` elements is split every balanced way;
/// longer axes into 1..=32 parts and then part counts growing by a quarter (about 55 values up to
/// 2^32); at most `MAX_CANDIDATES` tile sizes per layer (each axis thinned evenly beyond that), and no
/// tile size that needs more than `MAX_TILES` tiles. So the search is bounded whatever the shapes.
pub(super) const EXHAUSTIVE_AXIS: u32 = 1024;
pub(super) const MAX_CANDIDATES: usize = 2048;
pub(super) const MAX_TILES: u64 = 8_192;

/// Distinct values of `ceil(n / k)`: the tile sizes that split `n` into `k` balanced parts (for
/// every `k` up to `EXHAUSTIVE_AXIS` elements, else a geometric sample of `k`), largest first.
fn balanced(n: u32) -> Vec<u32> {
    let mut parts: Vec<u32> = if n <= EXHAUSTIVE_AXIS {
        (1..=n).collect()
    } else {
        let mut p: Vec<u32> = (1..=32).collect();
        let mut k = 32u64;
        while k < u64::from(n) {
            k = (k + k / 4).min(u64::from(n));
            p.push(k as u32);
        }
        p
    };
    parts.dedup();
    let mut v: Vec<u32> = parts.into_iter().map(|k| n.div_ceil(k.max(1))).collect();
    v.dedup();
    v
}

/// Every `step`-th value (and the last), so that `v` has at most `keep` values.
fn thin(v: Vec<u32>, keep: usize) -> Vec<u32> {
    if v.len() <= keep {
        return v;
    }
    let step = v.len().div_ceil(keep.max(1));
    let last = v[v.len() - 1];
    let mut out: Vec<u32> = v.into_iter().step_by(step).collect();
    if out.last() != Some(&last) {
        out.push(last);
    }
    out
}

/// Candidate tile sizes of a layer (within the search's bounds, above).
fn candidates(spec: &LayerSpec, cout_block: u32) -> Vec<TileShape> {
    let [oh, ow, oc] = spec.out_shape;
    let cs: Vec<u32> = match &spec.kernel {
        Kernel::Conv(c) if c.groups > 1 && !c.depthwise => vec![oc],
        Kernel::Conv(_) | Kernel::Linear(_) => {
            let mut v: Vec<u32> =
                balanced(oc).into_iter().map(|c| (c.div_ceil(cout_block) * cout_block).min(oc)).collect();
            v.sort_unstable_by(|a, b| b.cmp(a));
            v.dedup();
            v
        }
        _ => balanced(oc),
    };
    let (mut hs, mut ws, mut cs) = (balanced(oh), balanced(ow), cs);
    // Thin the longest axis list until the product is within bounds.
    while hs.len() * ws.len() * cs.len() > MAX_CANDIDATES {
        let longest = [hs.len(), ws.len(), cs.len()].into_iter().max().unwrap_or(1);
        let keep = (longest * 3 / 4).max(1);
        if hs.len() == longest {
            hs = thin(hs, keep);
        } else if ws.len() == longest {
            ws = thin(ws, keep);
        } else {
            cs = thin(cs, keep);
        }
    }
    let tiles = |t: &TileShape| {
        u64::from(oh.div_ceil(t.h.max(1))) * u64::from(ow.div_ceil(t.w.max(1))) * u64::from(oc.div_ceil(t.c.max(1)))
    };
    let mut out = Vec::new();
    for &c in &cs {
        for &h in &hs {
            for &w in &ws {
                let t = TileShape { h, w, c };
                if tiles(&t) <= MAX_TILES {
                    out.push(t);
                }
            }
        }
    }
    out
}

/// The bound and the simulation sum the same kernel cycles in other orders: a bound this close
/// to the best is simulated rather than trusted.
const BOUND_SLACK: f64 = 1e-9;

/// A lower bound of the simulated cycles of the tiles of `classes` (a tile size's
/// [`geometry::tile_classes`]) on `cores`: every tile's kernel call and the start of its output
/// transfer, which the cores spend whatever the DMA does.
fn cycles_bound(
    spec: &LayerSpec,
    classes: &[(u64, geometry::Tile)],
    cu: CoreUse,
    cost: &CostParams,
    shape: &crate::cost::KernelShape,
) -> f64 {
    classes
        .iter()
        .map(|(n, tile)| {
            let call = tile_work(spec, tile, cu.cores, cu.grid);
            *n as f64 * (kernel_cycles(cost, shape, &call) + cost.dma_start_sw_cycles)
        })
        .sum()
}

/// A layer's tiling: output tile, cores, L1 layout, and whether its tiles are double-buffered.
pub(super) struct Chosen {
    pub tile: TileShape,
    pub cores: u32,
    pub layout: L1Layout,
    pub double: bool,
}

/// The tile (and cores) of the lowest estimated cycles whose L1 layout fits the budget.
#[allow(clippy::too_many_arguments)]
pub(super) fn choose_tile(
    spec: &LayerSpec,
    index: u32,
    side: &L2Side,
    budgets: &Budgets,
    double: bool,
    param_bytes: u32,
    windows: bool,
    target: &Target,
    cost: &CostParams,
) -> Result<std::result::Result<Chosen, L1Miss>> {
    let slots = if double { 2 } else { 1 };
    let all_cores = target.figures.cores;
    let cout_block = frontnet_runtime_gap8::abi::COUT_BLOCK;
    type Key = (f64, u32, std::cmp::Reverse<(u32, u32, u32, u32)>, bool);
    let mut best: Option<(Key, TileShape, L1Layout)> = None;
    let mut smallest: Option<L1Sizes> = None;
    // Convolutions may run on fewer cores to need fewer im2col buffers, or on all cores sharing
    // one set of columns (the grid split, when its cores gather pairs); DORY's policy: all
    // cores, each its own columns.
    let own = |cores| CoreUse { cores, windows, grid: false };
    let core_options: Vec<CoreUse> = match (&spec.op, &spec.kernel, double) {
        (LayerOp::Conv { .. }, kernel, true) => {
            let mut options: Vec<CoreUse> =
                std::iter::successors(Some(all_cores), |c| (*c > 1).then_some(c / 2)).map(own).collect();
            if let Kernel::Conv(c) = kernel
                && c.im2col
                && frontnet_runtime_gap8::abi::grid_applies(c.im2col_columns())
            {
                options.push(CoreUse { cores: all_cores, windows, grid: true });
            }
            options
        }
        _ => vec![own(all_cores)],
    };
    // Every fitting candidate with a lower bound of its cycles (its kernels alone), then the
    // full simulation in the bound's order until no bound can beat the best: the choice is the
    // exhaustive search's, the key below being a total order whatever the visiting order.
    let mut fitting = Vec::new();
    for t in candidates(spec, cout_block) {
        // The tiles' work is the same on any number of cores: classified once per tile size.
        let mut classes = None;
        for &cu in &core_options {
            let sizes = l1_sizes(spec, t, slots, param_bytes, cu);
            if smallest.as_ref().is_none_or(|s| sizes.total < s.total) {
                smallest = Some(sizes);
            }
            if sizes.total > budgets.l1 {
                continue;
            }
            let classes = classes.get_or_insert_with(|| geometry::tile_classes(spec, t));
            let shape = kernel_shape_of(spec, cu.cores);
            fitting.push((cycles_bound(spec, classes, cu, cost, &shape), t, cu, shape));
        }
    }
    fitting.sort_by(|a, b| a.0.total_cmp(&b.0));
    for (bound, t, cu, shape) in fitting {
        if best.as_ref().is_some_and(|b| bound * (1.0 - BOUND_SLACK) > b.0.0) {
            break;
        }
        let layout = l1_layout(spec, t, slots, param_bytes, cu);
        let mut ids = Ids::default();
        let steps = layer_steps(spec, index, t, &layout, side, param_bytes, double, &mut ids);
        let cycles = simulate(cost, &steps, |call| kernel_cycles(cost, &shape, call)).cycles;
        debug_assert!(bound <= cycles * (1.0 + BOUND_SLACK), "{} bound {bound} above {cycles}", spec.name);
        let n = geometry::tile_count(spec, t) as u32;
        // Ties: fewer tiles, more cores, larger tiles, own columns before shared.
        let key = (cycles, n, std::cmp::Reverse((cu.cores, t.c, t.h, t.w)), cu.grid);
        if best.as_ref().is_none_or(|(b, ..)| key < *b) {
            best = Some((key, t, layout));
        }
    }
    match best {
        Some((_, tile, layout)) => Ok(Ok(Chosen { tile, cores: layout.cores, layout, double })),
        None => {
            let s = smallest.unwrap_or_default();
            let parts = [
                ("input tiles", s.in_bytes * s.slots * spec.inputs.len() as u32),
                ("output tiles", s.out_bytes * s.slots),
                ("weight tiles", s.weight_bytes * s.weight_slots),
                ("kappa/lambda", s.param_slot_bytes * 2 * s.weight_slots),
                ("im2col buffers", s.im2col_bytes.unwrap_or(0)),
                ("fused-pool scratch", s.scratch_bytes.unwrap_or(0)),
            ];
            let (what, bytes) = parts.iter().max_by_key(|p| p.1).copied().unwrap_or(("buffers", 0));
            Ok(Err(L1Miss { layer: spec.name.clone(), budget: budgets.l1, needed: s.total, what, bytes }))
        }
    }
}

/// A layer whose smallest tiling exceeds the L1 budget.
#[derive(Clone, Debug)]
pub(super) struct L1Miss {
    pub layer: String,
    pub budget: u32,
    pub needed: u32,
    what: &'static str,
    bytes: u32,
}

impl L1Miss {
    /// The error for the first layer that misses, naming the budget every layer fits in.
    pub(super) fn error(misses: &[L1Miss]) -> Option<CompileError> {
        let first = misses.first()?;
        let widest = misses.iter().max_by_key(|m| m.needed).unwrap_or(first);
        let whose = if widest.layer == first.layer {
            String::new()
        } else {
            format!("layer '{}' needs the most: ", widest.layer)
        };
        Some(err(
            &first.layer,
            format!(
                "does not fit the L1 budget of {} B: the smallest tiling needs {} B, most of it {} ({} B); \
                 {whose}the smallest L1 budget that fits is {} B",
                first.budget, first.needed, first.what, first.bytes, widest.needed
            ),
        ))
    }
}

/// The cost estimate's view of a layer being planned (its requantization mode not yet chosen).
fn kernel_shape_of(spec: &LayerSpec, cores: u32) -> crate::cost::KernelShape {
    crate::cost::shape_of_kernel(&spec.kernel, spec.in_shape, cores, Default::default())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_search_is_bounded_whatever_the_shapes() {
        // Axes up to EXHAUSTIVE_AXIS: every balanced split.
        assert_eq!(balanced(6), vec![6, 3, 2, 1]);
        assert_eq!(balanced(80).len(), 17);
        // Longer axes: a geometric sample, always including the whole axis and single rows.
        let big = balanced(u32::MAX);
        assert!(big.len() < 130 && big[0] == u32::MAX, "{} values", big.len());
        let mid = balanced(1_000_000);
        assert!(mid.len() < 100 && mid.contains(&1), "{mid:?}");
        // Thinning keeps the ends and at most `keep` (+ the last) values.
        let t = thin((1..=1000).rev().collect(), 10);
        assert!(t.len() <= 11 && t[0] == 1000 && *t.last().unwrap() == 1, "{t:?}");
    }
}
