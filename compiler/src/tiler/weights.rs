//! Weights: each weighted layer's constants as one block (weights, κ, λ, bias, each 4-byte
//! aligned), their widths, and where the blocks live — resident in L2 when everything fits,
//! else in L3 streamed through one or two L2 slots.

use frontnet_ir::Graph;
use frontnet_ir::plan::{Addr, BufferInfo, Copy3d, Engine, Level, Preload, Step, Transfer, WeightsHome};

use super::layers::LayerSpec;
use super::lower;
use super::schedule::{Ids, has_weights};
use crate::error::Result;
use crate::tiler::Policy;

/// Bytes a κ / λ / bias constant is stored in: its dtype's, narrowed to 4 when every value fits
/// an `i32` (DORY bundles carry int64 parameters that seldom need it, and word parameters take the
/// kernels' 32-bit requantization paths).
pub(super) fn elem_bytes(graph: &Graph, t: &Option<String>) -> Result<u32> {
    let Some(n) = t else { return Ok(0) };
    let tensor = graph.tensor(n)?;
    let bytes = tensor.dtype.size_bytes() as u32;
    let fits_word = || tensor.int_data().is_ok_and(|d| d.iter().all(|v| i32::try_from(*v).is_ok()));
    Ok(if bytes > 4 && fits_word() { 4 } else { bytes })
}

/// A constant of a weight block: tensor, element bytes, offset in the block.
pub(super) type BlockPart = (String, u32, u32);

/// A weighted layer's constants as stored, and the block's size.
pub(super) fn weight_block(graph: &Graph, spec: &LayerSpec, param_bytes: u32) -> Result<(Vec<BlockPart>, u32)> {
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

/// Where the weight blocks live and what they take of L2.
pub(super) struct WeightPlacement {
    /// Each layer's block (its parts, bytes), if it has weights.
    pub blocks: Vec<Option<(Vec<BlockPart>, u32)>>,
    pub home: WeightsHome,
    /// L2 slots streamed blocks pass through (0 when resident).
    pub staging_slots: u32,
    pub max_block: u32,
    /// L2 bytes the weights take: the resident blocks, or the staging slots.
    pub l2_bytes: u32,
}

/// The blocks, and their home: L2 when they fit beside the activations (`arena` B) under the
/// default policy, else L3 with two L2 slots (the next layer's block arrives during this one)
/// when they fit beside the smallest activation footprint (`min_arena`), else one.
pub(super) fn place_weights(
    graph: &Graph,
    specs: &[LayerSpec],
    param_bytes: &[u32],
    policy: Policy,
    l2: u32,
    arena: u32,
    min_arena: u32,
) -> Result<WeightPlacement> {
    let mut blocks = Vec::new();
    for (i, s) in specs.iter().enumerate() {
        blocks.push(if has_weights(s) { Some(weight_block(graph, s, param_bytes[i])?) } else { None });
    }
    let resident: u32 = blocks.iter().flatten().map(|(_, size)| size).sum();
    let max_block: u32 = blocks.iter().flatten().map(|(_, size)| *size).max().unwrap_or(0);
    let home = match policy {
        Policy::Default if resident + arena <= l2 => WeightsHome::L2,
        _ => WeightsHome::L3,
    };
    let staging_slots = match (home, policy) {
        (WeightsHome::L2, _) => 0,
        (WeightsHome::L3, Policy::Default) if 2 * max_block + min_arena <= l2 => 2,
        (WeightsHome::L3, _) => 1,
    };
    let l2_bytes = if home == WeightsHome::L2 { resident } else { staging_slots * max_block };
    Ok(WeightPlacement { blocks, home, staging_slots, max_block, l2_bytes })
}

/// The blocks laid out from offset 0 of their level.
pub(super) struct BlockLayout {
    pub preloads: Vec<Preload>,
    pub buffers: Vec<BufferInfo>,
    /// Each layer's block offset, if it has one.
    pub offsets: Vec<Option<u32>>,
    /// The bytes the blocks span.
    pub bytes: u32,
}

pub(super) fn lay_out_blocks(graph: &Graph, specs: &[LayerSpec], w: &WeightPlacement) -> Result<BlockLayout> {
    let (mut preloads, mut buffers) = (Vec::new(), Vec::new());
    let mut block_addr: Vec<Option<u32>> = vec![None; specs.len()];
    let mut at = 0u32;
    let level = if w.home == WeightsHome::L2 { Level::L2 } else { Level::L3 };
    for (i, blk) in w.blocks.iter().enumerate() {
        let Some((parts, size)) = blk else { continue };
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
    Ok(BlockLayout { preloads, buffers, offsets: block_addr, bytes: at })
}

/// Where each layer reads its weights in L2, and the µDMA copies that bring streamed blocks from
/// L3 into their slots: before the layer and waited for (one slot, or DORY's policy), or — two
/// slots — the next weighted layer's block prefetched while this one runs.
pub(super) struct WeightStream<'a> {
    w: &'a WeightPlacement,
    offsets: &'a [Option<u32>],
    policy: Policy,
    weighted: Vec<usize>,
    inflight: Option<u32>,
}

impl<'a> WeightStream<'a> {
    pub(super) fn new(w: &'a WeightPlacement, offsets: &'a [Option<u32>], policy: Policy) -> Self {
        let weighted = (0..w.blocks.len()).filter(|&i| w.blocks[i].is_some()).collect();
        WeightStream { w, offsets, policy, weighted, inflight: None }
    }

    fn slot(&self, i: usize) -> u32 {
        self.weighted.iter().position(|&k| k == i).unwrap_or(0) as u32 % self.w.staging_slots.max(1)
    }

    /// The L2 address of constant `name` of layer `i` while the layer runs.
    pub(super) fn part(&self, i: usize, name: &Option<String>) -> Option<u32> {
        let (parts, _) = self.w.blocks[i].as_ref()?;
        let base = match self.w.home {
            WeightsHome::L2 => self.offsets[i].unwrap_or(0),
            WeightsHome::L3 => self.slot(i) * self.w.max_block,
        };
        let n = name.as_ref()?;
        parts.iter().find(|p| &p.0 == n).map(|p| base + p.2)
    }

    fn copy(&self, ids: &mut Ids, i: usize) -> Step {
        let size = self.w.blocks[i].as_ref().map_or(0, |b| b.1);
        Step::Start(Transfer {
            id: ids.fresh(),
            engine: Engine::MicroDma,
            src: Addr { level: Level::L3, offset: self.offsets[i].unwrap_or(0) },
            dst: Addr { level: Level::L2, offset: self.slot(i) * self.w.max_block },
            copy: Copy3d::linear(size),
        })
    }

    /// Steps before the first layer: the first block's prefetch, with two slots.
    pub(super) fn prologue(&mut self, ids: &mut Ids) -> Vec<Step> {
        if self.w.home != WeightsHome::L3 || self.w.staging_slots != 2 {
            return Vec::new();
        }
        let Some(&first) = self.weighted.first() else { return Vec::new() };
        let s = self.copy(ids, first);
        if let Step::Start(t) = &s {
            self.inflight = Some(t.id);
        }
        vec![s]
    }

    /// Steps at the start of layer `i`: its block's copy and wait, or the wait for its prefetch
    /// and the next weighted layer's prefetch.
    pub(super) fn before_layer(&mut self, ids: &mut Ids, i: usize) -> Vec<Step> {
        let mut steps = Vec::new();
        if self.w.home != WeightsHome::L3 || self.w.blocks[i].is_none() {
            return steps;
        }
        match (self.policy, self.w.staging_slots) {
            (Policy::Dory, _) | (_, 1) => {
                let s = self.copy(ids, i);
                let id = if let Step::Start(t) = &s { t.id } else { 0 };
                steps.push(s);
                steps.push(Step::Wait(id));
            }
            _ => {
                if let Some(id) = self.inflight.take() {
                    steps.push(Step::Wait(id));
                }
                if let Some(&next) = self.weighted.iter().find(|&&k| k > i) {
                    let s = self.copy(ids, next);
                    if let Step::Start(t) = &s {
                        self.inflight = Some(t.id);
                    }
                    steps.push(s);
                }
            }
        }
        steps
    }
}
