//! Tile search: for each layer, the output tile and core count of the lowest estimated cycles
//! whose L1 layout fits the budget. The estimate of a candidate does not depend on where its
//! buffers live in L2, so tiles are chosen before any placement.

use frontnet_ir::plan::{Budgets, TileShape};

use super::err;
use super::geometry;
use super::layers::{LayerOp, LayerSpec};
use super::schedule::{CoreUse, Ids, L1Layout, L2Side, l1_layout, layer_steps};
use crate::cost::{CostParams, kernel_cycles, simulate};
use crate::error::Result;
use crate::target::Target;

/// Distinct values of `ceil(n / k)`: the tile sizes that split `n` into `k` balanced parts.
fn balanced(n: u32) -> Vec<u32> {
    let mut v: Vec<u32> = (1..=n).map(|k| n.div_ceil(k)).collect();
    v.dedup();
    v
}

/// Candidate tile sizes of a layer.
fn candidates(spec: &LayerSpec, cout_block: u32) -> Vec<TileShape> {
    let [oh, ow, oc] = spec.out_shape;
    let cs: Vec<u32> = match &spec.op {
        LayerOp::Conv { conv, .. } if conv.group > 1 && !geometry::channelwise(spec) => vec![oc],
        LayerOp::Conv { .. } | LayerOp::Linear => {
            let mut v: Vec<u32> =
                balanced(oc).into_iter().map(|c| (c.div_ceil(cout_block) * cout_block).min(oc)).collect();
            v.sort_unstable_by(|a, b| b.cmp(a));
            v.dedup();
            v
        }
        _ => balanced(oc),
    };
    let mut out = Vec::new();
    for &c in &cs {
        for &h in &balanced(oh) {
            for &w in &balanced(ow) {
                out.push(TileShape { h, w, c });
            }
        }
    }
    out
}

/// A layer's tiling: output tile, cores, L1 layout.
pub struct Chosen {
    pub tile: TileShape,
    pub cores: u32,
    pub layout: L1Layout,
}

/// The tile (and cores) of the lowest estimated cycles whose L1 layout fits the budget.
#[allow(clippy::too_many_arguments)]
pub fn choose_tile(
    spec: &LayerSpec,
    index: u32,
    side: &L2Side,
    budgets: &Budgets,
    double: bool,
    param_bytes: u32,
    windows: bool,
    target: &Target,
    cost: &CostParams,
) -> Result<Chosen> {
    let slots = if double { 2 } else { 1 };
    let all_cores = target.int("cores")?;
    let per_tap = target.int("im2col_bytes_per_core_per_tap")?;
    let cout_block = target.int("kernel_cout_block")?;
    let window_bytes = if windows { target.int("requant_window_bytes_per_channel")? } else { 0 };
    let mut best: Option<(f64, u32, TileShape, u32, L1Layout)> = None;
    let mut smallest: Option<L1Layout> = None;
    // Convolutions may run on fewer cores to need fewer im2col buffers (DORY's policy: all).
    let core_options: Vec<u32> = match (&spec.op, double) {
        (LayerOp::Conv { .. }, true) => std::iter::successors(Some(all_cores), |c| (*c > 1).then_some(c / 2)).collect(),
        _ => vec![all_cores],
    };
    for (t, cores) in candidates(spec, cout_block).into_iter().flat_map(|t| core_options.iter().map(move |&c| (t, c))) {
        let layout = l1_layout(
            spec,
            t,
            slots,
            param_bytes,
            CoreUse { cores, im2col_per_tap: per_tap, cout_block, window_bytes },
        );
        if smallest.as_ref().is_none_or(|s| layout.total < s.total) {
            smallest = Some(layout.clone());
        }
        if layout.total > budgets.l1 {
            continue;
        }
        let mut ids = Ids::default();
        let steps = layer_steps(spec, index, t, &layout, side, param_bytes, double, &mut ids);
        let shape = kernel_shape_of(spec, cores);
        let cycles = simulate(cost, &steps, |call| kernel_cycles(cost, &shape, call)).cycles;
        let n = geometry::tiles(spec, t).len() as u32;
        let key = (cycles, n, std::cmp::Reverse((cores, t.c, t.h, t.w)));
        let better = match &best {
            None => true,
            Some((bc, bn, bt, bcores, _)) => key < (*bc, *bn, std::cmp::Reverse((*bcores, bt.c, bt.h, bt.w))),
        };
        if better {
            best = Some((cycles, n, t, cores, layout));
        }
    }
    match best {
        Some((_, _, tile, cores, layout)) => Ok(Chosen { tile, cores, layout }),
        None => {
            let s = smallest.unwrap_or_default();
            let parts = [
                ("input tiles", s.in_bytes * s.slots * spec.inputs.len() as u32),
                ("output tiles", s.out_bytes * s.slots),
                ("weight tiles", s.weight_bytes * s.weight_slots),
                ("kappa/lambda", s.param_slot_bytes * 2 * s.weight_slots),
                ("im2col buffers", s.im2col_bytes),
                ("fused-pool scratch", s.scratch_bytes),
            ];
            let (what, bytes) = parts.iter().max_by_key(|p| p.1).copied().unwrap_or(("buffers", 0));
            Err(err(
                &spec.name,
                format!(
                    "does not fit the L1 budget of {} B: the smallest tiling needs {} B, most of it {what} ({bytes} B); \
                     the smallest L1 budget that fits is {} B",
                    budgets.l1, s.total, s.total
                ),
            ))
        }
    }
}

/// The cost estimate's view of a layer being planned (its requantization mode not yet chosen).
fn kernel_shape_of(spec: &LayerSpec, cores: u32) -> crate::cost::KernelShape {
    crate::cost::shape_of_kernel(&spec.kernel, spec.in_shape, cores, Default::default())
}
