//! The plan executor: runs a DeployPlan on simulated L1/L2/L3 byte arrays exactly as the chip
//! would — each transfer a copy that lands when it is waited for, each kernel on L1 tiles — and
//! checks that every access is in bounds and that nothing touches bytes a transfer in flight is
//! still reading or writing. A violation is an error naming the layer, the tile and the address.

mod kernels;
mod memory;

use std::collections::BTreeMap;

use frontnet_ir::DType;
use frontnet_ir::plan::{Addr, DeployPlan, Engine, Kernel, KernelCall, LayerPlan, Level, Step};

use crate::activation::{Activation, Values};
use crate::error::{Result, RuntimeError};
use frontnet_ir::ranges::Ranges;
use memory::Memories;

/// The outputs of a plan run.
#[derive(Clone, Debug)]
pub struct PlanTrace {
    /// Each layer's output as it sits in L2 after the layer: (producing node, value).
    pub layers: Vec<(String, Activation)>,
    /// The network's integer output.
    pub output: Activation,
    pub transfers: u64,
    pub kernel_calls: u64,
}

struct InFlight {
    id: u32,
    src: Ranges,
    dst: Ranges,
    dst_addr: Addr,
    copy: frontnet_ir::plan::Copy3d,
    data: Vec<u8>,
}

struct Exec<'p> {
    plan: &'p DeployPlan,
    mem: Memories,
    inflight: Vec<InFlight>,
    transfers: u64,
    kernels: u64,
}

fn level_name(l: Level) -> &'static str {
    match l {
        Level::L1 => "L1",
        Level::L2 => "L2",
        Level::L3 => "L3",
    }
}

impl Exec<'_> {
    fn fail(&self, layer: &str, tile: Option<u32>, msg: String) -> RuntimeError {
        let at = tile.map_or(String::new(), |t| format!(", tile {t}"));
        RuntimeError::node(format!("{layer}{at}"), msg)
    }

    fn check_bounds(&self, layer: &str, tile: Option<u32>, r: &Ranges, what: &str) -> Result<()> {
        let level = r.level.unwrap_or(Level::L1);
        let size = self.mem.level(level).len() as u64;
        if r.end() > size {
            return Err(self.fail(
                layer,
                tile,
                format!("{what} reaches {}[{}] beyond its {size} B", level_name(level), r.end() - 1),
            ));
        }
        Ok(())
    }

    fn start(&mut self, layer: &str, t: &frontnet_ir::plan::Transfer) -> Result<()> {
        let src = Ranges::of_copy(t.src, &t.copy, true);
        let dst = Ranges::of_copy(t.dst, &t.copy, false);
        let what = format!("transfer {}", t.id);
        self.check_bounds(layer, None, &src, &what)?;
        self.check_bounds(layer, None, &dst, &what)?;
        match (t.engine, t.src.level, t.dst.level) {
            (Engine::ClusterDma, Level::L2, Level::L1) | (Engine::ClusterDma, Level::L1, Level::L2) => {}
            (Engine::MicroDma, Level::L3, Level::L2) | (Engine::MicroDma, Level::L2, Level::L3) => {}
            (e, s, d) => {
                return Err(self.fail(
                    layer,
                    None,
                    format!("{what}: {e:?} cannot copy {} → {}", level_name(s), level_name(d)),
                ));
            }
        }
        for f in &self.inflight {
            let hit = dst.overlap(&f.dst).or(dst.overlap(&f.src)).or(src.overlap(&f.dst));
            if let Some(a) = hit {
                let level = level_name(dst.level.unwrap_or(Level::L1));
                return Err(self.fail(
                    layer,
                    None,
                    format!("hazard: {what} touches {level}[{a}] while transfer {} is in flight", f.id),
                ));
            }
        }
        // The data is read now (nobody may write the source until the wait: checked).
        let m = self.mem.level(t.src.level);
        let mut data = Vec::with_capacity(t.copy.bytes() as usize);
        for (s, e) in ordered_runs(t.src.offset, &t.copy, true) {
            data.extend_from_slice(&m[s as usize..e as usize]);
        }
        self.inflight.push(InFlight { id: t.id, src, dst, dst_addr: t.dst, copy: t.copy, data });
        self.transfers += 1;
        Ok(())
    }

    fn wait(&mut self, layer: &str, id: u32) -> Result<()> {
        let pos = self
            .inflight
            .iter()
            .position(|f| f.id == id)
            .ok_or_else(|| self.fail(layer, None, format!("waits for transfer {id}, which is not in flight")))?;
        let f = self.inflight.remove(pos);
        let m = self.mem.level_mut(f.dst_addr.level);
        let mut at = 0usize;
        for (s, e) in ordered_runs(f.dst_addr.offset, &f.copy, false) {
            let n = (e - s) as usize;
            m[s as usize..e as usize].copy_from_slice(&f.data[at..at + n]);
            at += n;
        }
        Ok(())
    }

    fn kernel(&mut self, layer_index: usize, call: &frontnet_ir::plan::KernelCall) -> Result<()> {
        let lp = &self.plan.layers[layer_index];
        let out_elem = lp.output.dtype.size_bytes() as u32;
        // What the kernel reads and writes in L1.
        let span = |at: u32, n: u32| Ranges::new(Level::L1, vec![(at as u64, at as u64 + n as u64)]);
        let mut reads = Vec::new();
        let in_bytes = call.input.bytes();
        for &a in &call.in_addr {
            reads.push(span(a, in_bytes));
        }
        let wpc = match call.weights_addr {
            Some(_) => weights_per_channel(lp),
            None => 0,
        };
        if let Some(a) = call.weights_addr {
            reads.push(span(a, call.out.c * wpc));
        }
        for a in [call.kappa_addr, call.lambda_addr].into_iter().flatten() {
            reads.push(span(a, call.out.c * lp.param_bytes));
        }
        let mut writes = vec![span(call.out_addr, call.out.bytes() * out_elem)];
        if let Some(a) = call.scratch_addr {
            writes.push(span(a, scratch_bytes(lp, call)));
        }
        if let Some(a) = call.im2col_addr {
            writes.push(span(a, call.im2col_bytes));
        }
        for r in reads.iter().chain(&writes) {
            self.check_bounds(&lp.name, Some(call.tile), r, "kernel access")?;
        }
        for f in &self.inflight {
            for r in &reads {
                if let Some(a) = r.overlap(&f.dst) {
                    return Err(self.fail(
                        &lp.name,
                        Some(call.tile),
                        format!("hazard: the kernel reads L1[{a}] before transfer {} has landed", f.id),
                    ));
                }
            }
            for w in &writes {
                if let Some(a) = w.overlap(&f.dst).or(w.overlap(&f.src)) {
                    return Err(self.fail(
                        &lp.name,
                        Some(call.tile),
                        format!("hazard: the kernel writes L1[{a}] while transfer {} uses it", f.id),
                    ));
                }
            }
        }
        kernels::run_kernel(
            &lp.kernel,
            lp.param_bytes,
            lp.requant == frontnet_ir::plan::RequantMode::Narrow,
            out_elem,
            &mut self.mem.l1,
            call,
        )
        .map_err(|m| self.fail(&lp.name, Some(call.tile), m))?;
        self.kernels += 1;
        Ok(())
    }

    fn steps(&mut self, layer: &str, layer_index: Option<usize>, steps: &[Step]) -> Result<()> {
        for s in steps {
            match s {
                Step::Start(t) => self.start(layer, t)?,
                Step::Wait(id) => self.wait(layer, *id)?,
                Step::Kernel(call) => {
                    let li =
                        layer_index.ok_or_else(|| self.fail(layer, None, "a kernel call outside a layer".into()))?;
                    if call.layer as usize != li {
                        return Err(self.fail(
                            layer,
                            Some(call.tile),
                            format!("kernel call of layer {} inside layer {li}", call.layer),
                        ));
                    }
                    self.kernel(li, call)?;
                }
            }
        }
        Ok(())
    }
}

/// The runs of a copy in issue order (block by block, run by run).
fn ordered_runs(offset: u32, c: &frontnet_ir::plan::Copy3d, src: bool) -> Vec<(u64, u64)> {
    let (s1, s2) = if src { (c.src_stride1, c.src_stride2) } else { (c.dst_stride1, c.dst_stride2) };
    let mut v = Vec::with_capacity(c.runs() as usize);
    for j in 0..c.n2 as u64 {
        for i in 0..c.n1 as u64 {
            let s = offset as u64 + j * s2 as u64 + i * s1 as u64;
            v.push((s, s + c.len as u64));
        }
    }
    v
}

/// Weight bytes of one output channel.
fn weights_per_channel(lp: &LayerPlan) -> u32 {
    match &lp.kernel {
        Kernel::Conv(c) => c.weights_per_channel,
        Kernel::Linear(l) => l.inputs,
        _ => 0,
    }
}

/// Bytes of a fused pool's conv tile: the conv output of the call's padded input.
fn scratch_bytes(lp: &LayerPlan, call: &KernelCall) -> u32 {
    let k = &lp.kernel;
    k.conv_extent(0, call.input.h, call.pads[0] + call.pads[2])
        * k.conv_extent(1, call.input.w, call.pads[1] + call.pads[3])
        * call.out.c
}

/// Runs `plan` on `input` (the network's uint8 input, HWC).
pub fn execute(plan: &DeployPlan, input: &Activation) -> Result<PlanTrace> {
    let b = plan.budgets;
    let mut ex = Exec {
        plan,
        mem: Memories {
            l1: vec![0; b.l1 as usize],
            l2: vec![0; b.l2 as usize],
            l3: vec![0; plan.used[2].max(1) as usize],
        },
        inflight: Vec::new(),
        transfers: 0,
        kernels: 0,
    };
    // Constants where the plan put them.
    for p in &plan.preloads {
        let bytes = &p.bytes;
        let m = ex.mem.level_mut(p.addr.level);
        let end = p.addr.offset as usize + bytes.len();
        if end > m.len() {
            return Err(RuntimeError::node(
                &p.tensor,
                format!("preload reaches {}[{end}] beyond its {} B", level_name(p.addr.level), m.len()),
            ));
        }
        m[p.addr.offset as usize..end].copy_from_slice(bytes);
    }
    let Values::Int(x) = &input.values else {
        return Err(RuntimeError::input("<input>", "the plan takes an integer input"));
    };
    let at = plan.input.offset as usize;
    let input_bytes: Vec<u8> = x.iter().map(|&v| v as u8).collect();
    let end = at + input_bytes.len();
    let m = ex.mem.level_mut(plan.input.level);
    if end > m.len() {
        return Err(RuntimeError::input(
            "<input>",
            format!("the input does not fit {} at {at}", level_name(plan.input.level)),
        ));
    }
    m[at..end].copy_from_slice(&input_bytes);

    ex.steps("prologue", None, &plan.prologue)?;
    let mut layers = Vec::new();
    let buffers: BTreeMap<&str, &frontnet_ir::plan::BufferInfo> =
        plan.buffers.iter().map(|b| (b.name.as_str(), b)).collect();
    for (i, lp) in plan.layers.iter().enumerate() {
        ex.steps(&lp.name, Some(i), &lp.steps)?;
        let tensor = lp.l2.output_tensor.as_str();
        let buf =
            buffers.get(tensor).ok_or_else(|| RuntimeError::node(&lp.name, format!("no L2 buffer for '{tensor}'")))?;
        let m = ex.mem.level(buf.addr.level);
        let bytes =
            m.get(buf.addr.offset as usize..(buf.addr.offset as usize + buf.bytes as usize)).ok_or_else(|| {
                RuntimeError::node(&lp.name, format!("buffer '{tensor}' lies beyond {}", level_name(buf.addr.level)))
            })?;
        let shape = lp.output.shape.iter().map(|&d| d as usize).collect();
        layers.push((lp.output.node.clone(), decode(bytes, lp.output.dtype, shape)));
    }
    if let Some(f) = ex.inflight.first() {
        return Err(RuntimeError::node("plan end", format!("transfer {} was started but never waited for", f.id)));
    }
    let output = layers.last().map(|l| l.1.clone()).ok_or_else(|| RuntimeError::node("plan", "has no layers"))?;
    Ok(PlanTrace { layers, output, transfers: ex.transfers, kernel_calls: ex.kernels })
}

fn decode(bytes: &[u8], dtype: DType, shape: Vec<usize>) -> Activation {
    let values = match dtype.size_bytes() {
        1 if dtype == DType::I8 => bytes.iter().map(|&b| b as i8 as i64).collect(),
        1 => bytes.iter().map(|&b| b as i64).collect(),
        4 => bytes.chunks_exact(4).map(|c| i32::from_le_bytes([c[0], c[1], c[2], c[3]]) as i64).collect(),
        _ => bytes
            .chunks_exact(8)
            .map(|c| i64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]))
            .collect(),
    };
    Activation { dtype, shape, values: Values::Int(values) }
}
