//! The tiler: from an integer graph and a target to a [`DeployPlan`] — layers (with conv+pool
//! fusion), L1 tiles chosen by the cost estimate, L2/L3 placement of weights and activations,
//! and the ordered DMA transfers and kernel calls.

pub mod arena;
pub mod geometry;
pub mod layers;
pub mod lower;
pub mod requant_mode;
pub mod schedule;

use frontnet_ir::plan::{
    Addr, Budgets, BufferInfo, Copy3d, DeployPlan, Engine, LayerL2, LayerPlan, Level, Preload, ReserveSource, Step,
    TileShape, Transfer, WeightsHome,
};
use frontnet_ir::{Graph, Op};

use crate::cost::{CostParams, kernel_cycles, simulate};
use crate::error::{CompileError, Result};
use crate::target::Target;
use layers::{LayerOp, LayerSpec, layers_of};
use schedule::{CoreUse, Ids, L1Layout, L2Side, has_weights, l1_layout, layer_steps};

pub use frontnet_ir::plan::Policy;

#[derive(Clone, Debug, Default)]
pub struct PlanOptions {
    pub policy: Policy,
    pub l1_budget: Option<u32>,
    pub l2_budget: Option<u32>,
    pub code_reserve: Option<u32>,
}

/// The memory budgets for a policy, with the user's overrides.
pub fn budgets(t: &Target, o: &PlanOptions) -> Result<Budgets> {
    let cores = t.int("cores")?;
    let (l1, code, l2_base) = match o.policy {
        Policy::Default => (
            t.int("l1_base_bytes")?
                .saturating_sub(t.int("master_stack_bytes")? + (cores - 1) * t.int("slave_stack_bytes")?),
            t.int("code_reserve_bytes")?,
            // A flash-booted image must leave the boot ROM's top of L2 free.
            t.int("l2_bytes")?.saturating_sub(t.int("l2_boot_rom_bytes")?),
        ),
        Policy::Dory => (
            t.int("l1_base_bytes")?
                .saturating_sub(t.int("dory_master_stack_bytes")? + (cores - 1) * t.int("dory_slave_stack_bytes")?),
            t.int("dory_code_reserve_bytes")?,
            t.int("dory_l2_base_bytes")?,
        ),
    };
    let code = o.code_reserve.unwrap_or(code);
    if o.l2_budget.is_none() && code >= l2_base {
        return Err(CompileError::file(
            "--code-reserve",
            format!("{code} B leaves no L2 for the network: the L2 the policy plans in is {l2_base} B"),
        ));
    }
    let l2 = o.l2_budget.unwrap_or(l2_base.saturating_sub(code));
    Ok(Budgets { l1: o.l1_budget.unwrap_or(l1), l2, l3: t.int("l3_bytes")?, code_reserve: code })
}

fn err(layer: &str, message: impl Into<String>) -> CompileError {
    CompileError::Plan { layer: layer.to_string(), message: message.into() }
}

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

struct Chosen {
    tile: TileShape,
    cores: u32,
    layout: L1Layout,
}

#[allow(clippy::too_many_arguments)]
fn choose_tile(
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

/// Bytes a κ / λ / bias constant is stored in: its dtype's, narrowed to 4 when every value fits
/// an `i32` (DORY bundles carry int64 parameters that seldom need it, and word parameters take the
/// kernels' 32-bit requantization paths).
fn elem_bytes(graph: &Graph, t: &Option<String>) -> Result<u32> {
    let Some(n) = t else { return Ok(0) };
    let tensor = graph.tensor(n)?;
    let bytes = tensor.dtype.size_bytes() as u32;
    let fits_word = || tensor.int_data().is_ok_and(|d| d.iter().all(|v| i32::try_from(*v).is_ok()));
    Ok(if bytes > 4 && fits_word() { 4 } else { bytes })
}

/// A constant of a weight block: tensor, element bytes, offset in the block.
type BlockPart = (String, u32, u32);

/// A weighted layer's constants as stored, and the block's size.
fn weight_block(graph: &Graph, spec: &LayerSpec, param_bytes: u32) -> Result<(Vec<BlockPart>, u32)> {
    let mut parts = Vec::new();
    let mut at = 0u32;
    let mut add = |name: &Option<String>, elem: u32| -> Result<()> {
        if let Some(n) = name {
            let count = graph.tensor(n)?.elements() as u32;
            parts.push((n.clone(), elem, at));
            at += (count * elem).div_ceil(4) * 4;
        }
        Ok(())
    };
    add(&spec.weights, 1)?;
    add(&spec.kappa, param_bytes)?;
    add(&spec.lambda, param_bytes)?;
    add(&spec.bias, param_bytes)?;
    Ok((parts, at))
}

/// Builds the deployment plan of an integer graph.
/// L2 bytes a layer needs to stage tiles of spilled (L3) activations: two input slots per
/// spilled input, two output slots if its output is spilled.
fn staging_bytes(spec: &LayerSpec, layout: &L1Layout, spilled: &std::collections::BTreeSet<String>) -> u32 {
    let ins = spec.inputs.iter().filter(|t| spilled.contains(*t)).count() as u32;
    let out = u32::from(spilled.contains(&spec.output));
    layout.slots * (ins * layout.in_bytes.div_ceil(4) * 4 + out * layout.out_bytes.div_ceil(4) * 4)
}

/// Builds the deployment plan of an integer graph.
pub fn build_plan(graph: &Graph, target: &Target, opts: &PlanOptions) -> Result<DeployPlan> {
    // The plan runs the graph with its requantization shifts reduced (exact; see the pass).
    let mut reduced = graph.clone();
    crate::passes::run(&mut reduced, crate::passes::BEFORE_TILING)?;
    let graph = &reduced;
    let float_input = graph.inputs.iter().any(|i| graph.tensors.get(i).is_none_or(|t| t.dtype.is_float()));
    if float_input
        || graph.nodes.iter().any(|n| matches!(n.op, Op::Conv(_) | Op::Linear | Op::BatchNormalization { .. }))
    {
        return Err(err(&graph.name, "the model is a float network: quantize it first (frontnet-compile quantize)"));
    }
    let b = budgets(target, opts)?;
    let cost = CostParams::from_target(target)?;
    let double = opts.policy == Policy::Default;
    let specs = layers_of(graph, opts.policy == Policy::Default)?;
    if specs.is_empty() {
        return Err(err(&graph.name, "has no deployable layer"));
    }
    // A tensor larger than L2 and L3 together cannot be placed: say so before tiling it.
    for s in &specs {
        for t in s.inputs.iter().chain(std::iter::once(&s.output)) {
            let bytes = graph.tensor(t)?.size_bytes() as u64;
            if bytes > u64::from(b.l2) + u64::from(b.l3) {
                return Err(err(
                    &s.name,
                    format!(
                        "tensor '{t}' takes {bytes} B, more than the L2 and L3 budgets together ({} B)",
                        u64::from(b.l2) + u64::from(b.l3)
                    ),
                ));
            }
        }
    }
    let n = specs.len() as i64;
    // κ, λ and bias widths per layer.
    let mut param_bytes = Vec::new();
    for s in &specs {
        let pb =
            elem_bytes(graph, &s.kappa)?.max(elem_bytes(graph, &s.lambda)?).max(elem_bytes(graph, &s.bias)?).max(4);
        param_bytes.push(pb);
    }

    // Requantization modes (a window table takes L1), then tiles: their cost does not depend
    // on where the buffers are.
    let window_max_taps = target.int("requant_window_max_taps")?;
    let modes = specs
        .iter()
        .zip(&param_bytes)
        .map(|(s, &pb)| requant_mode::requant_mode(graph, s, pb, window_max_taps))
        .collect::<Result<Vec<_>>>()?;
    let mut chosen = Vec::new();
    for (i, spec) in specs.iter().enumerate() {
        let has = |t: &Option<String>| t.as_ref().map(|_| 0u32);
        let probe = L2Side {
            inputs: vec![0; spec.inputs.len()],
            output: 0,
            weights: has(&spec.weights),
            kappa: has(&spec.kappa),
            lambda: has(&spec.lambda).or(has(&spec.bias)),
            ..Default::default()
        };
        let windows = modes[i] == frontnet_ir::plan::RequantMode::Window;
        chosen.push(choose_tile(spec, i as u32, &probe, &b, double, param_bytes[i], windows, target, &cost)?);
    }

    // Activations: the network input and every layer's output, placed by lifetime.
    let input_name = specs[0].inputs[0].clone();
    let mut requests = vec![arena::Request {
        name: input_name.clone(),
        bytes: graph.tensor(&input_name)?.size_bytes() as u32,
        first: -1,
        last: -1,
    }];
    for (i, s) in specs.iter().enumerate() {
        requests.push(arena::Request {
            name: s.output.clone(),
            bytes: graph.tensor(&s.output)?.size_bytes() as u32,
            first: i as i64,
            last: i as i64,
        });
    }
    for (i, s) in specs.iter().enumerate() {
        for inp in &s.inputs {
            let r = requests
                .iter_mut()
                .find(|r| &r.name == inp)
                .ok_or_else(|| err(&s.name, format!("reads '{inp}', which no layer produces")))?;
            r.last = r.last.max(i as i64);
        }
    }
    let final_output = specs[specs.len() - 1].output.clone();
    if let Some(r) = requests.iter_mut().find(|r| r.name == final_output) {
        r.last = n;
    }

    // Weights: resident in L2 if everything fits, else streamed from L3.
    let mut blocks = Vec::new();
    for (i, s) in specs.iter().enumerate() {
        blocks.push(if has_weights(s) { Some(weight_block(graph, s, param_bytes[i])?) } else { None });
    }
    let resident_bytes: u32 = blocks.iter().flatten().map(|(_, size)| size).sum();
    let max_block: u32 = blocks.iter().flatten().map(|(_, size)| *size).max().unwrap_or(0);
    let (_, full_arena) = arena::place(&requests);
    let home = match opts.policy {
        Policy::Default if resident_bytes + full_arena <= b.l2 => WeightsHome::L2,
        _ => WeightsHome::L3,
    };
    // Streamed weights: two L2 slots (the next layer's block arrives during this layer) when
    // they fit next to the smallest activation footprint, else one (copied before each layer).
    let min_arena = requests.iter().map(|r| r.bytes).max().unwrap_or(0).min(full_arena);
    let staging_slots = match (home, opts.policy) {
        (WeightsHome::L2, _) => 0,
        (WeightsHome::L3, Policy::Default) if 2 * max_block + min_arena <= b.l2 => 2,
        (WeightsHome::L3, _) => 1,
    };
    let weights_l2 = if home == WeightsHome::L2 { resident_bytes } else { staging_slots * max_block };

    // Activations that do not fit L2 spill to L3, largest first; layers that touch them stage
    // their tiles through L2.
    let mut spilled: std::collections::BTreeSet<String> = std::collections::BTreeSet::new();
    let (mut l2_requests, mut act_offsets, mut arena_bytes, mut staging);
    loop {
        l2_requests = requests.iter().filter(|r| !spilled.contains(&r.name)).cloned().collect::<Vec<_>>();
        (act_offsets, arena_bytes) = arena::place(&l2_requests);
        staging = specs.iter().zip(&chosen).map(|(s, c)| staging_bytes(s, &c.layout, &spilled)).max().unwrap_or(0);
        if weights_l2 + staging + arena_bytes <= b.l2 {
            break;
        }
        let Some(next) =
            l2_requests.iter().max_by(|a, b| a.bytes.cmp(&b.bytes).then_with(|| b.name.cmp(&a.name))).cloned()
        else {
            return Err(err(
                &graph.name,
                format!(
                    "needs {} B of L2 for weights{} and {staging} B of staging even with every activation in L3, but the L2 budget is {} B",
                    weights_l2,
                    if home == WeightsHome::L3 { " staging" } else { "" },
                    b.l2
                ),
            ));
        };
        spilled.insert(next.name.clone());
    }
    let l2_used = weights_l2 + staging + arena_bytes;
    let staging_base = weights_l2;
    let arena_base = weights_l2 + staging;
    let act_addr =
        |name: &str| -> u32 { l2_requests.iter().position(|r| r.name == name).map_or(0, |i| act_offsets[i]) };

    let mut preloads = Vec::new();
    let mut buffers = Vec::new();
    let mut block_addr: Vec<Option<u32>> = vec![None; specs.len()];
    let mut at = 0u32;
    for (i, blk) in blocks.iter().enumerate() {
        let Some((parts, size)) = blk else { continue };
        let level = if home == WeightsHome::L2 { Level::L2 } else { Level::L3 };
        for (tensor, elem, off) in parts {
            preloads.push(Preload {
                addr: Addr { level, offset: at + off },
                tensor: tensor.clone(),
                elem_bytes: *elem,
                bytes: lower::constant_bytes(graph, tensor, *elem)?,
            });
        }
        buffers.push(BufferInfo {
            name: format!("{}.weights", specs[i].name),
            addr: Addr { level, offset: at },
            bytes: *size,
        });
        block_addr[i] = Some(at);
        at += size;
    }
    let weights_l3 = if home == WeightsHome::L3 { at } else { 0 };
    // Spilled activations after the weights in L3 (each its own bytes: L3 is plentiful).
    let mut l3_at = weights_l3;
    let mut l3_addr: std::collections::BTreeMap<String, u32> = std::collections::BTreeMap::new();
    for r in requests.iter().filter(|r| spilled.contains(&r.name)) {
        l3_addr.insert(r.name.clone(), l3_at);
        buffers.push(BufferInfo {
            name: r.name.clone(),
            addr: Addr { level: Level::L3, offset: l3_at },
            bytes: r.bytes,
        });
        l3_at += r.bytes.div_ceil(4) * 4;
    }
    let l3_used = l3_at;
    if l3_used > b.l3 {
        return Err(err(&graph.name, format!("needs {l3_used} B of L3, which has {} B", b.l3)));
    }
    for (r, off) in l2_requests.iter().zip(&act_offsets) {
        buffers.push(BufferInfo {
            name: r.name.clone(),
            addr: Addr { level: Level::L2, offset: arena_base + off },
            bytes: r.bytes,
        });
    }
    let mut ids = Ids::default();
    let mut prologue = Vec::new();
    let weighted: Vec<usize> = (0..specs.len()).filter(|&i| blocks[i].is_some()).collect();
    let slot_of =
        |i: usize| -> u32 { weighted.iter().position(|&w| w == i).unwrap_or(0) as u32 % staging_slots.max(1) };
    let udma = |ids: &mut Ids, i: usize| -> Step {
        let (_, size) = blocks[i].as_ref().map(|b| (0, b.1)).unwrap_or((0, 0));
        Step::Start(Transfer {
            id: ids.fresh(),
            engine: Engine::MicroDma,
            src: Addr { level: Level::L3, offset: block_addr[i].unwrap_or(0) },
            dst: Addr { level: Level::L2, offset: slot_of(i) * max_block },
            copy: Copy3d::linear(size),
        })
    };
    let mut inflight_weights: Option<u32> = None;
    if home == WeightsHome::L3
        && staging_slots == 2
        && let Some(&first) = weighted.first()
    {
        let s = udma(&mut ids, first);
        if let Step::Start(t) = &s {
            inflight_weights = Some(t.id);
        }
        prologue.push(s);
    }

    let mut layers = Vec::new();
    let mut l1_used = 0u32;
    for (i, spec) in specs.iter().enumerate() {
        let pb = param_bytes[i];
        let wbase = match (home, blocks[i].as_ref()) {
            (_, None) => None,
            (WeightsHome::L2, Some(_)) => block_addr[i],
            (WeightsHome::L3, Some(_)) => Some(slot_of(i) * max_block),
        };
        let part = |name: &Option<String>| -> Option<u32> {
            let (parts, _) = blocks[i].as_ref()?;
            let n = name.as_ref()?;
            parts.iter().find(|p| &p.0 == n).map(|p| wbase.unwrap_or(0) + p.2)
        };
        let chosen = &chosen[i];
        // Staging slots in L2 for tiles of spilled activations.
        let mut stage_at = staging_base;
        let mut stage = |bytes: u32| -> Vec<u32> {
            (0..chosen.layout.slots)
                .map(|_| {
                    let a = stage_at;
                    stage_at += bytes.div_ceil(4) * 4;
                    a
                })
                .collect()
        };
        let in_stage: Vec<Vec<u32>> = spec
            .inputs
            .iter()
            .map(|t| if spilled.contains(t) { stage(chosen.layout.in_bytes) } else { vec![] })
            .collect();
        let out_stage = if spilled.contains(&spec.output) { stage(chosen.layout.out_bytes) } else { vec![] };
        let side = L2Side {
            inputs: spec.inputs.iter().map(|t| arena_base + act_addr(t)).collect(),
            output: arena_base + act_addr(&spec.output),
            weights: part(&spec.weights),
            kappa: part(&spec.kappa),
            lambda: part(&spec.lambda).or(part(&spec.bias)),
            inputs_l3: spec.inputs.iter().map(|t| l3_addr.get(t).copied()).collect(),
            output_l3: l3_addr.get(&spec.output).copied(),
            in_stage,
            out_stage,
        };
        let mut steps = Vec::new();
        if home == WeightsHome::L3 && blocks[i].is_some() {
            match (opts.policy, staging_slots) {
                (Policy::Dory, _) | (_, 1) => {
                    let s = udma(&mut ids, i);
                    let id = if let Step::Start(t) = &s { t.id } else { 0 };
                    steps.push(s);
                    steps.push(Step::Wait(id));
                }
                _ => {
                    if let Some(id) = inflight_weights.take() {
                        steps.push(Step::Wait(id));
                    }
                    // Prefetch the next weighted layer's block into the other slot.
                    if let Some(&next) = weighted.iter().find(|&&w| w > i) {
                        let s = udma(&mut ids, next);
                        if let Step::Start(t) = &s {
                            inflight_weights = Some(t.id);
                        }
                        steps.push(s);
                    }
                }
            }
        }
        steps.extend(layer_steps(spec, i as u32, chosen.tile, &chosen.layout, &side, pb, double, &mut ids));
        l1_used = l1_used.max(chosen.layout.total);
        let counts = lower::layer_counts(graph, &spec.nodes)?;
        layers.push(LayerPlan {
            name: spec.name.clone(),
            op: lower::op_label(graph, &spec.nodes),
            kernel: spec.kernel.clone(),
            output: layers::layer_output(graph, &spec.output)?,
            macs: counts[0],
            params: counts[1],
            requant_bytes: counts[2],
            in_shape: spec.in_shape,
            out_shape: spec.out_shape,
            tile: chosen.tile,
            tiles: geometry::tiles(spec, chosen.tile).len() as u32,
            buffering: chosen.layout.slots,
            cores: chosen.cores,
            weights_home: blocks[i].as_ref().map(|_| home),
            weight_bytes: blocks[i].as_ref().map_or(0, |b| b.1),
            param_bytes: pb,
            requant: modes[i],
            l2: LayerL2 {
                input_tensors: spec.inputs.clone(),
                output_tensor: spec.output.clone(),
                inputs: side.inputs.clone(),
                output: side.output,
                weights: side.weights,
                kappa: side.kappa,
                lambda: side.lambda,
            },
            l1_bytes: chosen.layout.total,
            steps,
        });
    }
    let last = &specs[specs.len() - 1];
    Ok(DeployPlan {
        model: graph.name.clone(),
        target: target.name.clone(),
        policy: opts.policy,
        budgets: b,
        code: frontnet_ir::plan::CodeInfo {
            reserve_from: if opts.code_reserve.is_some() { ReserveSource::Given } else { ReserveSource::Target },
            measured: None,
            needed_reserve: None,
        },
        io: lower::io_of(graph, &last.output)?,
        totals: frontnet_ir::counts::model_totals(graph)?,
        input: match l3_addr.get(&input_name) {
            Some(&a) => Addr { level: Level::L3, offset: a },
            None => Addr { level: Level::L2, offset: arena_base + act_addr(&input_name) },
        },
        output: match l3_addr.get(&last.output) {
            Some(&a) => Addr { level: Level::L3, offset: a },
            None => Addr { level: Level::L2, offset: arena_base + act_addr(&last.output) },
        },
        output_bytes: graph.tensor(&last.output)?.size_bytes() as u32,
        used: [l1_used, l2_used, l3_used],
        preloads,
        buffers,
        layers,
        prologue,
        max_command_bytes: target.int("cluster_dma_max_command_bytes")?,
        target_file: target.to_json(),
    })
}
