//! Activations: the network input and every layer's output placed by lifetime in an L2 arena;
//! those that do not fit spill to L3, largest first, and the layers touching them stage their
//! tiles through L2.

use std::collections::{BTreeMap, BTreeSet};

use frontnet_ir::Graph;
use frontnet_ir::plan::{Addr, BufferInfo, Level};

use super::arena::{self, Request};
use super::layers::LayerSpec;
use super::schedule::{L1Layout, L2Side};
use super::tiles::Chosen;
use crate::error::{CompileError, Result};

/// The activation tensors with the layers that write (`first`) and last read (`last`) them:
/// the input before the first layer (-1), the output to the end (`specs.len()`).
pub(super) fn requests(graph: &Graph, specs: &[LayerSpec]) -> Result<Vec<Request>> {
    let input = specs[0].inputs[0].clone();
    let bytes = |t: &str| -> Result<u32> { Ok(graph.tensor(t)?.size_bytes() as u32) };
    let mut requests = vec![Request { name: input.clone(), bytes: bytes(&input)?, first: -1, last: -1 }];
    for (i, s) in specs.iter().enumerate() {
        requests.push(Request { name: s.output.clone(), bytes: bytes(&s.output)?, first: i as i64, last: i as i64 });
    }
    for (i, s) in specs.iter().enumerate() {
        for inp in &s.inputs {
            let r = requests.iter_mut().find(|r| &r.name == inp).ok_or_else(|| CompileError::Plan {
                layer: s.name.clone(),
                message: format!("reads '{inp}', which no layer produces"),
            })?;
            r.last = r.last.max(i as i64);
        }
    }
    let final_output = &specs[specs.len() - 1].output;
    if let Some(r) = requests.iter_mut().find(|r| &r.name == final_output) {
        r.last = specs.len() as i64;
    }
    Ok(requests)
}

/// L2 bytes a layer needs to stage tiles of spilled (L3) activations: two input slots per
/// spilled input, two output slots if its output is spilled.
pub(super) fn staging_bytes(spec: &LayerSpec, layout: &L1Layout, spilled: &BTreeSet<String>) -> u32 {
    let ins = spec.inputs.iter().filter(|t| spilled.contains(*t)).count() as u32;
    let out = u32::from(spilled.contains(&spec.output));
    layout.slots * (ins * layout.in_bytes.div_ceil(4) * 4 + out * layout.out_bytes.div_ceil(4) * 4)
}

/// Where every activation lives.
pub(super) struct ActivationMap {
    /// The activations kept in L2, their offsets in the arena, the arena's bytes.
    pub l2: Vec<Request>,
    pub offsets: Vec<u32>,
    pub arena_bytes: u32,
    /// The most L2 staging any layer needs for spilled activations.
    pub staging: u32,
    pub spilled: BTreeSet<String>,
}

impl ActivationMap {
    /// An L2 activation's offset in the arena (0 for one that is not in L2).
    pub(super) fn offset(&self, name: &str) -> u32 {
        self.l2.iter().position(|r| r.name == name).map_or(0, |i| self.offsets[i])
    }
}

/// Spills the largest activations to L3 until the arena, the staging and `weights_l2` fit `l2`.
pub(super) fn place_activations(
    model: &str,
    requests: &[Request],
    specs: &[LayerSpec],
    chosen: &[Chosen],
    weights_l2: u32,
    weights_streamed: bool,
    l2: u32,
) -> Result<ActivationMap> {
    let mut spilled = BTreeSet::new();
    loop {
        let kept: Vec<Request> = requests.iter().filter(|r| !spilled.contains(&r.name)).cloned().collect();
        let (offsets, arena_bytes) = arena::place(&kept);
        let staging = specs.iter().zip(chosen).map(|(s, c)| staging_bytes(s, &c.layout, &spilled)).max().unwrap_or(0);
        if weights_l2 + staging + arena_bytes <= l2 {
            return Ok(ActivationMap { l2: kept, offsets, arena_bytes, staging, spilled });
        }
        let Some(next) = kept.iter().max_by(|a, b| a.bytes.cmp(&b.bytes).then_with(|| b.name.cmp(&a.name))) else {
            return Err(CompileError::PlanModel {
                model: model.to_string(),
                message: format!(
                    "needs {weights_l2} B of L2 for weights{} and {staging} B of staging even with every activation in L3, but the L2 budget is {l2} B",
                    if weights_streamed { " staging" } else { "" },
                ),
            });
        };
        spilled.insert(next.name.clone());
    }
}

/// The activations' buffers — spilled ones in L3 from `l3_base` (each its own bytes: L3 is
/// plentiful), the rest in the L2 arena at `arena_base` — with the spilled ones' L3 offsets and
/// the L3 bytes used.
pub(super) fn lay_out(
    requests: &[Request],
    map: &ActivationMap,
    l3_base: u32,
    arena_base: u32,
) -> (Vec<BufferInfo>, BTreeMap<String, u32>, u32) {
    let mut buffers = Vec::new();
    let mut l3_addr = BTreeMap::new();
    let mut l3_at = l3_base;
    for r in requests.iter().filter(|r| map.spilled.contains(&r.name)) {
        l3_addr.insert(r.name.clone(), l3_at);
        buffers.push(BufferInfo {
            name: r.name.clone(),
            addr: Addr { level: Level::L3, offset: l3_at },
            bytes: r.bytes,
        });
        l3_at += r.bytes.div_ceil(4) * 4;
    }
    for (r, off) in map.l2.iter().zip(&map.offsets) {
        buffers.push(BufferInfo {
            name: r.name.clone(),
            addr: Addr { level: Level::L2, offset: arena_base + off },
            bytes: r.bytes,
        });
    }
    (buffers, l3_addr, l3_at)
}

/// What a layer's steps address in L2 and L3: its activations (spilled ones through staging
/// slots from `staging_base`, two per tile slot), and its constants (`part` of a constant's name).
pub(super) fn l2_side(
    spec: &LayerSpec,
    layout: &L1Layout,
    acts: &ActivationMap,
    arena_base: u32,
    staging_base: u32,
    l3_addr: &BTreeMap<String, u32>,
    part: impl Fn(&Option<String>) -> Option<u32>,
) -> L2Side {
    let mut stage_at = staging_base;
    let mut stage = |bytes: u32| -> Vec<u32> {
        (0..layout.slots)
            .map(|_| {
                let a = stage_at;
                stage_at += bytes.div_ceil(4) * 4;
                a
            })
            .collect()
    };
    let in_stage: Vec<Vec<u32>> =
        spec.inputs.iter().map(|t| if acts.spilled.contains(t) { stage(layout.in_bytes) } else { vec![] }).collect();
    let out_stage = if acts.spilled.contains(&spec.output) { stage(layout.out_bytes) } else { vec![] };
    L2Side {
        inputs: spec.inputs.iter().map(|t| arena_base + acts.offset(t)).collect(),
        output: arena_base + acts.offset(&spec.output),
        weights: part(&spec.weights),
        kappa: part(&spec.kappa),
        lambda: part(&spec.lambda).or(part(&spec.bias)),
        inputs_l3: spec.inputs.iter().map(|t| l3_addr.get(t).copied()).collect(),
        output_l3: l3_addr.get(&spec.output).copied(),
        in_stage,
        out_stage,
    }
}
