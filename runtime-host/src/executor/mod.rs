//! The plan executor: runs a DeployPlan on simulated L1/L2/L3 byte arrays exactly as the chip
//! would — each transfer a copy that lands when it is waited for, each kernel on L1 tiles. The
//! plan validator runs first (every access in bounds, nothing read before it is written or
//! while a transfer in flight uses it); a violation is an error naming the layer, the step and
//! the address.

mod kernels;
mod memory;

use frontnet_ir::DType;
use frontnet_ir::plan::{Addr, DeployPlan, Level, Step};

use crate::activation::{Activation, Values};
use crate::error::{Result, RuntimeError};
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

    /// A transfer reads its source when it starts (the validator proved nothing writes it before
    /// the wait) and lands at its wait.
    fn start(&mut self, t: &frontnet_ir::plan::Transfer) {
        let m = self.mem.level(t.src.level);
        let mut data = Vec::with_capacity(t.copy.bytes() as usize);
        for (s, e) in ordered_runs(t.src.offset, &t.copy, true) {
            data.extend_from_slice(&m[s as usize..e as usize]);
        }
        self.inflight.push(InFlight { id: t.id, dst_addr: t.dst, copy: t.copy, data });
        self.transfers += 1;
    }

    fn wait(&mut self, id: u32) {
        let Some(pos) = self.inflight.iter().position(|f| f.id == id) else { return };
        let f = self.inflight.remove(pos);
        let m = self.mem.level_mut(f.dst_addr.level);
        let mut at = 0usize;
        for (s, e) in ordered_runs(f.dst_addr.offset, &f.copy, false) {
            let n = (e - s) as usize;
            m[s as usize..e as usize].copy_from_slice(&f.data[at..at + n]);
            at += n;
        }
    }

    fn kernel(&mut self, layer_index: usize, call: &frontnet_ir::plan::KernelCall) -> Result<()> {
        let lp = &self.plan.layers[layer_index];
        kernels::run_kernel(
            &lp.kernel,
            lp.param_bytes,
            lp.requant == frontnet_ir::plan::RequantMode::Narrow,
            lp.output.dtype.size_bytes() as u32,
            &mut self.mem.l1,
            call,
        )
        .map_err(|m| self.fail(&lp.name, Some(call.tile), m))?;
        self.kernels += 1;
        Ok(())
    }

    fn steps(&mut self, layer_index: Option<usize>, steps: &[Step]) -> Result<()> {
        for s in steps {
            match s {
                Step::Start(t) => self.start(t),
                Step::Wait(id) => self.wait(*id),
                Step::Kernel(call) => {
                    if let Some(i) = layer_index {
                        self.kernel(i, call)?;
                    }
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

/// Runs `plan` on `input` (the network's uint8 input, HWC).
pub fn execute(plan: &DeployPlan, input: &Activation) -> Result<PlanTrace> {
    frontnet_ir::plan_valid::validate(plan)?;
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

    ex.steps(None, &plan.prologue)?;
    let mut layers = Vec::new();
    for (i, lp) in plan.layers.iter().enumerate() {
        ex.steps(Some(i), &lp.steps)?;
        let buf = plan
            .buffer(lp.l2.output_buffer)
            .ok_or_else(|| RuntimeError::node(&lp.name, format!("no buffer {}", lp.l2.output_buffer)))?;
        let tensor = buf.name.as_str();
        let m = ex.mem.level(buf.addr.level);
        let bytes =
            m.get(buf.addr.offset as usize..(buf.addr.offset as usize + buf.bytes as usize)).ok_or_else(|| {
                RuntimeError::node(&lp.name, format!("buffer '{tensor}' lies beyond {}", level_name(buf.addr.level)))
            })?;
        let shape = lp.output.shape.iter().map(|&d| d as usize).collect();
        layers.push((lp.name.clone(), decode(bytes, lp.output.dtype, shape)));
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
