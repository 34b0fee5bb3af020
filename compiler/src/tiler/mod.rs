//! The tiler: from an integer graph and a target to a [`DeployPlan`] — layers (with conv+pool
//! fusion), L1 tiles chosen by the cost estimate, L2/L3 placement of weights and activations,
//! and the ordered DMA transfers and kernel calls.
// Its internals are the tiler's own: only `build_plan`, `PlanOptions`, `Policy` and the
// budget rule leave the module.
#![warn(unreachable_pub)]

mod activations;
mod arena;
mod geometry;
mod layers;
mod lower;
mod requant_mode;
mod schedule;
mod tiles;
mod weights;

use frontnet_ir::plan::{Addr, Budgets, BufferInfo, DeployPlan, LayerL2, LayerPlan, Level, ReserveSource, WeightsHome};
use frontnet_ir::{Graph, Op};

use crate::cost::CostParams;
use crate::error::{CompileError, Result};
use crate::passes::KernelForm;
use crate::target::Target;
use layers::{LayerSpec, layers_of};
use schedule::{Ids, L2Side, layer_steps};
use tiles::choose_tile;
use weights::elem_bytes;

pub use frontnet_ir::plan::Policy;

#[derive(Clone, Debug, Default)]
pub struct PlanOptions {
    pub policy: Policy,
    pub l1_budget: Option<u32>,
    pub l2_budget: Option<u32>,
    pub code_reserve: Option<u32>,
}

/// The L2 a policy plans in (code and arrays together), and what the boot ROM keeps of the
/// chip's L2 for it.
#[derive(Clone, Copy, Debug)]
pub struct L2PlanIn {
    pub boot_rom: u32,
    pub plan_in: u32,
}

/// The L2 `policy` plans in: the target's L2 less the top a flash-booted image must leave to
/// the boot ROM, or DORY's configured base under `--policy dory` (which keeps nothing apart).
pub fn l2_plan_in(t: &Target, policy: Policy) -> Result<L2PlanIn> {
    Ok(match policy {
        Policy::Default => {
            let boot_rom = t.figures.l2_boot_rom_bytes;
            L2PlanIn { boot_rom, plan_in: t.figures.l2_bytes.saturating_sub(boot_rom) }
        }
        Policy::Dory => L2PlanIn { boot_rom: 0, plan_in: t.figures.dory_l2_base_bytes },
    })
}

/// The memory budgets for a policy, with the user's overrides.
pub fn budgets(t: &Target, o: &PlanOptions) -> Result<Budgets> {
    let cores = t.figures.cores;
    let stacks = match o.policy {
        Policy::Default => [t.figures.master_stack_bytes, t.figures.slave_stack_bytes],
        Policy::Dory => [t.figures.dory_master_stack_bytes, t.figures.dory_slave_stack_bytes],
    };
    let l1 = t.figures.l1_base_bytes.saturating_sub(stacks[0] + (cores - 1) * stacks[1]);
    let code = match o.policy {
        Policy::Default => t.figures.code_reserve_bytes,
        Policy::Dory => t.figures.dory_code_reserve_bytes,
    };
    let l2_base = l2_plan_in(t, o.policy)?.plan_in;
    let code = o.code_reserve.unwrap_or(code);
    if o.l2_budget.is_none() && code >= l2_base {
        return Err(CompileError::file(
            "--code-reserve",
            format!("{code} B leaves no L2 for the network: the L2 the policy plans in is {l2_base} B"),
        ));
    }
    let l2 = o.l2_budget.unwrap_or(l2_base.saturating_sub(code));
    // A budget beyond the chip's memories plans what cannot run: refused with the physical figure.
    if let Some(b) = o.l1_budget.filter(|&b| b > l1) {
        return Err(CompileError::file(
            "--l1-budget",
            format!(
                "{b} B is more than the {} holds for data: its L1 of {} B less the {} policy's cluster stacks \
                 ({} B + {} x {} B) leaves {l1} B",
                t.name,
                t.figures.l1_base_bytes,
                o.policy.name(),
                stacks[0],
                cores - 1,
                stacks[1]
            ),
        ));
    }
    if let Some(b) = o.l2_budget.filter(|&b| b > l2_base) {
        return Err(CompileError::file(
            "--l2-budget",
            format!("{b} B is more than the L2 the {} policy plans in on the {}: {l2_base} B", o.policy.name(), t.name),
        ));
    }
    Ok(Budgets {
        l1: o.l1_budget.unwrap_or(l1),
        l2,
        l3: t.figures.l3_bytes,
        code_reserve: code,
        master_stack: stacks[0],
        slave_stack: stacks[1],
    })
}

pub(crate) fn model_err(model: &str, message: impl Into<String>) -> CompileError {
    CompileError::PlanModel { model: model.to_string(), message: message.into() }
}

pub(crate) fn err(layer: &str, message: impl Into<String>) -> CompileError {
    CompileError::Plan { layer: layer.to_string(), message: message.into() }
}

/// The graph's deployable layers, after checking that it is an integer network whose tensors
/// each fit the memories.
fn deployable_layers(graph: &Graph, opts: &PlanOptions, b: &Budgets) -> Result<Vec<LayerSpec>> {
    let float_input = graph.inputs.iter().any(|i| graph.tensors.get(i).is_none_or(|t| t.dtype.is_float()));
    if float_input
        || graph.nodes.iter().any(|n| matches!(n.op, Op::Conv(_) | Op::Linear | Op::BatchNormalization { .. }))
    {
        return Err(model_err(
            &graph.name,
            "the model is a float network: quantize it first (frontnet-compile quantize)",
        ));
    }
    let specs = layers_of(graph, opts.policy == Policy::Default)?;
    if specs.is_empty() {
        return Err(model_err(&graph.name, "it has no deployable layer"));
    }
    // A tensor larger than L2 and L3 together cannot be placed: say so before tiling it.
    let room = u64::from(b.l2) + u64::from(b.l3);
    for s in &specs {
        for t in s.inputs.iter().chain(std::iter::once(&s.output)) {
            let bytes = graph.tensor(t)?.size_bytes() as u64;
            if bytes > room {
                return Err(err(
                    &s.name,
                    format!("tensor '{t}' takes {bytes} B, more than the L2 and L3 budgets together ({room} B)"),
                ));
            }
        }
    }
    Ok(specs)
}

/// Builds the deployment plan of an integer graph (the compile driver, `compile::compile`, is
/// the product's one caller; tests call it directly): layers, their tiles, the weights' and the
/// activations' places, then the steps.
pub fn build_plan(graph: &Graph, target: &Target, opts: &PlanOptions) -> Result<DeployPlan> {
    let form = crate::passes::kernel_form(graph)?;
    Tiling::new(&form, target, opts)?.plan(opts)
}

/// A graph's layers and their tiles for a policy and L1 budget: the search, done once. Tiles do
/// not depend on L2, so plans for other L2 budgets or code reservations (the compile driver's
/// re-plans) share them.
pub struct Tiling<'a> {
    given: &'a Graph,
    /// The graph in the kernels' form (exact; see the passes).
    reduced: &'a Graph,
    target: &'a Target,
    policy: Policy,
    l1_budget: Option<u32>,
    specs: Vec<LayerSpec>,
    param_bytes: Vec<u32>,
    modes: Vec<frontnet_ir::plan::RequantMode>,
    chosen: Vec<tiles::Chosen>,
}

impl<'a> Tiling<'a> {
    /// The layers of `form` and their tiles under `opts` (its policy and L1 budget; its L2
    /// budget and code reservation only for the checks that name them first). The plan runs
    /// the graph in the kernels' form; counts and labels describe the graph as given.
    pub fn new(form: &'a KernelForm<'a>, target: &'a Target, opts: &PlanOptions) -> Result<Self> {
        let reduced = form.graph();
        let b = budgets(target, opts)?;
        let specs = deployable_layers(reduced, opts, &b)?;
        let (param_bytes, modes, chosen) = choose_tiles(reduced, &specs, target, opts.policy, &b)?;
        Ok(Tiling {
            given: form.given(),
            reduced,
            target,
            policy: opts.policy,
            l1_budget: opts.l1_budget,
            specs,
            param_bytes,
            modes,
            chosen,
        })
    }

    /// The plan of these tiles with `opts`' L2 budget and code reservation (its policy and L1
    /// budget must be the tiling's).
    pub fn plan(&self, opts: &PlanOptions) -> Result<DeployPlan> {
        assert!(
            opts.policy == self.policy && opts.l1_budget == self.l1_budget,
            "a tiling plans for its own policy and L1"
        );
        let b = budgets(self.target, opts)?;
        deployable_layers(self.reduced, opts, &b)?;
        place_and_schedule(self, opts, b)
    }
}

/// κ, λ and bias widths, requantization modes (a window table takes L1), then tiles: their
/// cost does not depend on where the buffers are.
#[allow(clippy::type_complexity)]
fn choose_tiles(
    graph: &Graph,
    specs: &[LayerSpec],
    target: &Target,
    policy: Policy,
    b: &Budgets,
) -> Result<(Vec<u32>, Vec<frontnet_ir::plan::RequantMode>, Vec<tiles::Chosen>)> {
    let double = policy == Policy::Default;
    let param_bytes = specs
        .iter()
        .map(|s| {
            Ok(elem_bytes(graph, &s.kappa)?.max(elem_bytes(graph, &s.lambda)?).max(elem_bytes(graph, &s.bias)?).max(4))
        })
        .collect::<Result<Vec<u32>>>()?;
    let window_max_taps = target.figures.requant_window_max_taps;
    let modes = specs
        .iter()
        .zip(&param_bytes)
        .map(|(s, &pb)| requant_mode::requant_mode(graph, s, pb, window_max_taps))
        .collect::<Result<Vec<_>>>()?;
    let cost = CostParams::from_target(target)?;
    let choose_layer = |i: usize| -> Result<std::result::Result<tiles::Chosen, tiles::L1Miss>> {
        let spec = &specs[i];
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
        // A layer whose double-buffered tiles cannot fit (a wide linear layer's weight rows)
        // is single-buffered: slower, as under --policy dory, but deployed.
        let choose = |double| choose_tile(spec, i as u32, &probe, b, double, param_bytes[i], windows, target, &cost);
        match choose(double)? {
            Err(_) if double => choose(false),
            found => Ok(found),
        }
    };
    // Every layer is tried, so that a refusal names the budget all of them fit in; the layers'
    // searches are independent, so they share the cores (the choice is each layer's own).
    let mut misses = Vec::new();
    let mut chosen = Vec::new();
    for found in in_parallel(specs.len(), choose_layer) {
        match found? {
            Ok(c) => chosen.push(c),
            Err(miss) => misses.push(miss),
        }
    }
    if let Some(e) = tiles::L1Miss::error(&misses) {
        return Err(e);
    }
    Ok((param_bytes, modes, chosen))
}

/// `f(0..n)` in order, computed on up to as many threads as the machine has cores.
fn in_parallel<T: Send>(n: usize, f: impl Fn(usize) -> T + Sync) -> Vec<T> {
    let threads = std::thread::available_parallelism().map_or(1, |c| c.get()).min(n);
    if threads <= 1 {
        return (0..n).map(f).collect();
    }
    let next = std::sync::atomic::AtomicUsize::new(0);
    let mut done: Vec<(usize, T)> = std::thread::scope(|s| {
        let workers: Vec<_> = (0..threads)
            .map(|_| {
                s.spawn(|| {
                    let mut mine = Vec::new();
                    loop {
                        let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                        if i >= n {
                            return mine;
                        }
                        mine.push((i, f(i)));
                    }
                })
            })
            .collect();
        workers.into_iter().flat_map(|w| w.join().unwrap_or_else(|p| std::panic::resume_unwind(p))).collect()
    });
    done.sort_by_key(|(i, _)| *i);
    done.into_iter().map(|(_, t)| t).collect()
}

/// The index of tensor `name`'s buffer.
fn buffer_index(buffers: &[BufferInfo], name: &str) -> Result<u32> {
    match buffers.iter().position(|b| b.name == name) {
        Some(i) => Ok(i as u32),
        None => Err(model_err(name, "an activation without a buffer (a tiler bug)")),
    }
}

/// The weights' and activations' places in L2 and L3 for the chosen tiles, then the steps.
fn place_and_schedule(tiling: &Tiling<'_>, opts: &PlanOptions, b: Budgets) -> Result<DeployPlan> {
    let Tiling { given, reduced: graph, target, specs, param_bytes, modes, chosen, .. } = tiling;
    let (given, target) = (*given, *target);
    // Weights resident in L2 if they fit beside every activation, else streamed from L3; then
    // the activations, spilled to L3 while L2 is short.
    let requests = activations::requests(graph, specs)?;
    let (_, full_arena) = arena::place(&requests);
    let min_arena = requests.iter().map(|r| r.bytes).max().unwrap_or(0).min(full_arena);
    let w = weights::place_weights(graph, specs, param_bytes, opts.policy, b.l2, full_arena, min_arena)?;
    let home = w.home;
    let acts = activations::place_activations(
        &graph.name,
        &requests,
        specs,
        chosen,
        w.l2_bytes,
        home == WeightsHome::L3,
        b.l2,
    )?;
    let l2_used = w.l2_bytes + acts.staging + acts.arena_bytes;
    let (staging_base, arena_base) = (w.l2_bytes, w.l2_bytes + acts.staging);
    let weights::BlockLayout { preloads, mut buffers, offsets: block_addr, bytes: block_bytes } =
        weights::lay_out_blocks(graph, specs, &w)?;
    let weights_l3 = if home == WeightsHome::L3 { block_bytes } else { 0 };
    let (act_buffers, l3_addr, l3_used) = activations::lay_out(&requests, &acts, weights_l3, arena_base);
    buffers.extend(act_buffers);
    if l3_used > b.l3 {
        return Err(model_err(&graph.name, format!("it needs {l3_used} B of L3, which has {} B", b.l3)));
    }
    let input_name = specs[0].inputs[0].clone();
    let mut ids = Ids::default();
    let mut stream = weights::WeightStream::new(&w, &block_addr, opts.policy);
    let prologue = stream.prologue(&mut ids);
    let mut layers = Vec::new();
    let mut l1_used = 0u32;
    for (i, spec) in specs.iter().enumerate() {
        let pb = param_bytes[i];
        let chosen = &chosen[i];
        let side = activations::l2_side(spec, &chosen.layout, &acts, arena_base, staging_base, &l3_addr, |name| {
            stream.part(i, name)
        });
        let mut steps = stream.before_layer(&mut ids, i);
        steps.extend(layer_steps(spec, i as u32, chosen.tile, &chosen.layout, &side, pb, chosen.double, &mut ids));
        l1_used = l1_used.max(chosen.layout.total);
        let output = layers::layer_output(graph, &spec.output)?;
        let counts = lower::layer_counts(given, &spec.nodes)?;
        layers.push(LayerPlan {
            // One name per layer everywhere: its output's node, which the golden interpreter,
            // DORY's checksums, the executor and the emitted code name its result by (a fused
            // conv+pool is its pool; `op` says what it fuses).
            name: output.node.clone(),
            nodes: spec.nodes.clone(),
            op: lower::op_label(given, &spec.nodes),
            kernel: spec.kernel.clone(),
            output,
            macs: counts[0],
            params: counts[1],
            requant_bytes: counts[2],
            in_shape: spec.in_shape,
            out_shape: spec.out_shape,
            tile: chosen.tile,
            tiles: geometry::tiles(spec, chosen.tile).len() as u32,
            buffering: chosen.layout.slots,
            cores: chosen.cores,
            weights_home: w.blocks[i].as_ref().map(|_| home),
            weight_bytes: w.blocks[i].as_ref().map_or(0, |b| b.1),
            param_bytes: pb,
            requant: modes[i],
            l2: LayerL2 {
                input_buffers: spec.inputs.iter().map(|t| buffer_index(&buffers, t)).collect::<Result<_>>()?,
                output_buffer: buffer_index(&buffers, &spec.output)?,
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
        policy: opts.policy,
        budgets: b,
        code: frontnet_ir::plan::CodeInfo {
            reserve_from: if opts.code_reserve.is_some() { ReserveSource::Given } else { ReserveSource::Target },
            measured: None,
            estimate: None,
            needed_reserve: None,
        },
        io: lower::io_of(graph, &last.output)?,
        totals: frontnet_ir::counts::model_totals(given)?,
        input: match l3_addr.get(&input_name) {
            Some(&a) => Addr { level: Level::L3, offset: a },
            None => Addr { level: Level::L2, offset: arena_base + acts.offset(&input_name) },
        },
        output: match l3_addr.get(&last.output) {
            Some(&a) => Addr { level: Level::L3, offset: a },
            None => Addr { level: Level::L2, offset: arena_base + acts.offset(&last.output) },
        },
        output_bytes: graph.tensor(&last.output)?.size_bytes() as u32,
        used: [l1_used, l2_used, l3_used],
        preloads,
        buffers,
        layers,
        prologue,
        target_file: target.clone(),
    })
}
