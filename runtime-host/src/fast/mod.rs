//! The fast host runtime: a DeployPlan's layers run whole (no tiles, no DMA) on uint8 HWC
//! bytes with SIMD dot products (dot.rs), for replaying recordings at thousands of frames per
//! second. It reads only the plan — its kernels, shapes and constant images — and computes the
//! integers the plan executor and the golden interpreter compute; `tests/` check it against both.

mod conv;
mod dot;
mod ops;

use std::collections::BTreeMap;

use frontnet_ir::DType;
use frontnet_ir::plan::{DeployPlan, Kernel, LayerPlan, Level, Step, WeightsHome};

pub use dot::DotImpl;

use crate::activation::{Activation, Values};
use crate::error::{Result, RuntimeError};

/// One layer ready to run.
#[derive(Clone, Debug)]
enum Layer {
    Conv(Box<conv::Conv>),
    MaxPool(frontnet_ir::plan::PoolWindow),
    AvgPool(frontnet_ir::plan::AvgPoolKernel),
    Add(frontnet_ir::plan::AddKernel),
    Requant(frontnet_ir::plan::Affine),
    Linear(ops::Linear),
}

#[derive(Clone, Debug)]
struct Step1 {
    name: String,
    layer: Layer,
    inputs: Vec<usize>,
    output: usize,
    in_hwc: [usize; 3],
    out_hwc: [usize; 3],
}

/// A tensor whose byte sum a run reports: the graph node producing it and its shape.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Checked {
    pub node: String,
    pub shape: Vec<usize>,
}

/// A plan compiled for the host.
#[derive(Clone, Debug)]
pub struct FastNet {
    steps: Vec<Step1>,
    /// Bytes of each tensor slot; slot 0 is the network input.
    slot_bytes: Vec<usize>,
    input_bytes: usize,
    output: (usize, DType, Vec<usize>),
    /// The reported tensors: per layer, a fused conv's own output (then) the layer's output.
    pub checked: Vec<Checked>,
    /// Index in `checked` of each plan layer's output.
    pub layer_output: Vec<usize>,
    dot: DotImpl,
}

/// Buffers one thread reuses frame after frame.
#[derive(Clone, Debug, Default)]
pub struct State {
    slots: Vec<Vec<u8>>,
    scratch: Vec<u8>,
    patches: conv::Patches,
    /// Byte sums of `FastNet::checked` after the last run.
    pub sums: Vec<u32>,
}

/// The constants as the plan stores them, and where streamed blocks land in L2.
struct Images<'p> {
    plan: &'p DeployPlan,
    l2: Vec<u8>,
    l3: Vec<u8>,
}

impl Images<'_> {
    fn new(plan: &DeployPlan) -> Result<Images<'_>> {
        let mut img = Images { plan, l2: Vec::new(), l3: Vec::new() };
        for p in &plan.preloads {
            let m = match p.addr.level {
                Level::L2 => &mut img.l2,
                Level::L3 => &mut img.l3,
                Level::L1 => return Err(RuntimeError::node(&p.tensor, "a constant preloaded into L1")),
            };
            let end = p.addr.offset as usize + p.bytes.len();
            if m.len() < end {
                m.resize(end, 0);
            }
            m[p.addr.offset as usize..end].copy_from_slice(&p.bytes);
        }
        Ok(img)
    }

    /// `len` bytes that layer `lp` reads at L2 address `at` while it runs: in the L2 image, or,
    /// for weights streamed from L3, in the L3 bytes of the last transfer before or in the layer
    /// that lands on them (the plan's own copy, found by address).
    fn read(&self, lp: &LayerPlan, at: u32, len: usize) -> Result<&[u8]> {
        let fail = |m: String| RuntimeError::node(&lp.name, m);
        let (image, from) = match lp.weights_home {
            Some(WeightsHome::L3) => {
                let index = self.plan.layers.iter().position(|l| std::ptr::eq(l, lp)).unwrap_or(0);
                let steps = self.plan.prologue.iter().chain(self.plan.layers[..=index].iter().flat_map(|l| &l.steps));
                let (end, linear) =
                    (u64::from(at) + len as u64, |c: &frontnet_ir::plan::Copy3d| c.n1 == 1 && c.n2 == 1);
                let src = steps
                    .filter_map(|s| match s {
                        Step::Start(t)
                            if t.src.level == Level::L3
                                && t.dst.level == Level::L2
                                && linear(&t.copy)
                                && t.dst.offset <= at
                                && end <= u64::from(t.dst.offset) + u64::from(t.copy.len) =>
                        {
                            Some(t.src.offset + (at - t.dst.offset))
                        }
                        _ => None,
                    })
                    .next_back()
                    .ok_or_else(|| fail(format!("no transfer from L3 lands on L2[{at}..{end}]")))?;
                (&self.l3, src as usize)
            }
            _ => (&self.l2, at as usize),
        };
        image.get(from..from + len).ok_or_else(|| fail(format!("constants at {from}+{len} lie beyond their image")))
    }

    fn ints(&self, lp: &LayerPlan, at: Option<u32>, n: usize, what: &str) -> Result<Vec<i64>> {
        let at = at.ok_or_else(|| RuntimeError::node(&lp.name, format!("the layer has no {what}")))?;
        let width = lp.param_bytes as usize;
        let bytes = self.read(lp, at, n * width)?;
        Ok(match width {
            4 => bytes.chunks_exact(4).map(|c| i64::from(i32::from_le_bytes([c[0], c[1], c[2], c[3]]))).collect(),
            8 => bytes
                .chunks_exact(8)
                .map(|c| i64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]))
                .collect(),
            w => return Err(RuntimeError::node(&lp.name, format!("{what} of {w} bytes each"))),
        })
    }

    fn weights(&self, lp: &LayerPlan, n: usize) -> Result<Vec<i8>> {
        let at = lp.l2.weights.ok_or_else(|| RuntimeError::node(&lp.name, "the layer has no weights"))?;
        Ok(self.read(lp, at, n)?.iter().map(|&b| b as i8).collect())
    }
}

impl FastNet {
    /// Compiles `plan` for this machine (the best dot product its CPU has).
    pub fn new(plan: &DeployPlan) -> Result<FastNet> {
        FastNet::with_dot(plan, DotImpl::detect())
    }

    /// As `new`, with a chosen dot-product implementation (to compare them).
    pub fn with_dot(plan: &DeployPlan, dot: DotImpl) -> Result<FastNet> {
        // The plan executor's contract: a plan is validated before anything runs it.
        frontnet_ir::plan_valid::validate(plan)?;
        let images = Images::new(plan)?;
        // Each activation's slot, by its buffer's index in the plan.
        let mut slots: BTreeMap<u32, usize> = BTreeMap::new();
        if let Some(input) = plan.buffers.iter().position(|b| b.name == plan.io.input_name) {
            slots.insert(input as u32, 0);
        }
        let mut slot_bytes = vec![plan.io.input_bytes as usize];
        let (mut steps, mut checked, mut layer_output) = (Vec::new(), Vec::new(), Vec::new());
        for lp in &plan.layers {
            let fail = |m: String| RuntimeError::node(&lp.name, m);
            let inputs = lp
                .l2
                .input_buffers
                .iter()
                .map(|b| {
                    let t = plan.buffer_name(*b);
                    slots.get(b).copied().ok_or_else(|| fail(format!("reads '{t}' before any layer writes it")))
                })
                .collect::<Result<Vec<_>>>()?;
            let (in_hwc, out_hwc) = (lp.in_shape.map(|v| v as usize), lp.out_shape.map(|v| v as usize));
            let out_elems: usize = lp.output.shape.iter().map(|&d| d as usize).product();
            let layer = match &lp.kernel {
                Kernel::Conv(k) => {
                    let cout = (k.groups * k.cout_per_group) as usize;
                    let n = cout * (k.kernel[0] * k.kernel[1] * k.cin_per_group) as usize;
                    let c = conv::Conv::new(
                        k,
                        in_hwc,
                        out_hwc,
                        &images.weights(lp, n)?,
                        images.ints(lp, lp.l2.kappa, cout, "kappa")?,
                        images.ints(lp, lp.l2.lambda, cout, "lambda")?,
                        dot,
                    )
                    .map_err(fail)?;
                    if c.scratch_bytes() > 0 {
                        // The conv's own output, before the fused pool: its node's.
                        let conv = lp.nodes.first().unwrap_or(&lp.name).clone();
                        checked.push(Checked { node: conv, shape: c.conv_hwc().to_vec() });
                    }
                    Layer::Conv(Box::new(c))
                }
                Kernel::MaxPool(p) => Layer::MaxPool(*p),
                Kernel::AvgPool(a) => Layer::AvgPool(a.clone()),
                Kernel::Add(a) => {
                    if inputs.len() != 2 {
                        return Err(fail(format!("an add with {} inputs", inputs.len())));
                    }
                    Layer::Add(a.clone())
                }
                Kernel::Requant(r) => Layer::Requant(r.clone()),
                Kernel::Linear(k) => {
                    let w = images.weights(lp, out_elems * k.inputs as usize)?;
                    let bias = match lp.l2.lambda {
                        Some(_) => images.ints(lp, lp.l2.lambda, out_elems, "bias")?,
                        None => vec![0; out_elems],
                    };
                    Layer::Linear(ops::Linear::new(k, &w, bias).map_err(fail)?)
                }
            };
            let elem = match &layer {
                Layer::Linear(l) => l.out_elem(),
                _ => 1,
            };
            if lp.output.dtype.size_bytes() != elem {
                return Err(fail(format!("the kernel writes {elem} B per value, the output is {:?}", lp.output.dtype)));
            }
            // The kernels write `out_hwc` (pools keep the channels); the buffer holds the output.
            let window = match &layer {
                Layer::MaxPool(w) => Some(*w),
                Layer::AvgPool(a) => Some(a.window),
                Layer::Conv(_) => match &lp.kernel {
                    Kernel::Conv(k) => k.pool,
                    _ => None,
                },
                _ => None,
            };
            if window.is_some_and(|w| w.kernel.contains(&0)) {
                return Err(fail("a pool window of zero size".to_string()));
            }
            let pool = matches!(layer, Layer::MaxPool(_) | Layer::AvgPool(_));
            let linear = matches!(layer, Layer::Linear(_));
            if inputs.is_empty()
                || (!linear && out_hwc.iter().product::<usize>() != out_elems)
                || (pool && out_hwc[2] != in_hwc[2])
            {
                return Err(fail(format!(
                    "{} inputs, {in_hwc:?} → {out_hwc:?} for an output of {:?}",
                    inputs.len(),
                    lp.output.shape
                )));
            }
            let out_bytes = out_elems * elem;
            if let Some(&need) = inputs.iter().find(|&&s| slot_bytes[s] < in_bytes(&layer, in_hwc)) {
                return Err(fail(format!(
                    "its input holds {} B, the kernel reads {}",
                    slot_bytes[need],
                    in_bytes(&layer, in_hwc)
                )));
            }
            let output = slot_bytes.len();
            slot_bytes.push(out_bytes);
            slots.insert(lp.l2.output_buffer, output);
            layer_output.push(checked.len());
            checked.push(Checked {
                node: lp.output.node.clone(),
                shape: lp.output.shape.iter().map(|&d| d as usize).collect(),
            });
            steps.push(Step1 { name: lp.name.clone(), layer, inputs, output, in_hwc, out_hwc });
        }
        let last = plan.layers.last().ok_or_else(|| RuntimeError::node("plan", "has no layers"))?;
        let output = (slot_bytes.len() - 1, last.output.dtype, last.output.shape.iter().map(|&d| d as usize).collect());
        Ok(FastNet { steps, slot_bytes, input_bytes: plan.io.input_bytes as usize, output, checked, layer_output, dot })
    }

    pub fn dot(&self) -> DotImpl {
        self.dot
    }

    /// The pre-pool scratch the largest fused conv needs.
    fn state_scratch(&self) -> usize {
        let scratch = self.steps.iter().map(|s| match &s.layer {
            Layer::Conv(c) => c.scratch_bytes(),
            _ => 0,
        });
        scratch.max().unwrap_or(0)
    }

    /// Fresh buffers for one thread.
    pub fn state(&self) -> State {
        State {
            slots: self.slot_bytes.iter().map(|&n| vec![0; n]).collect(),
            scratch: vec![0; self.state_scratch()],
            patches: conv::Patches::default(),
            sums: vec![0; self.checked.len()],
        }
    }

    /// Runs one frame (`input`: the network's uint8 HWC bytes); returns the integer output.
    /// `state.sums` then holds the byte sums of `checked`.
    pub fn run(&self, state: &mut State, input: &[u8]) -> Result<Activation> {
        if input.len() != self.input_bytes {
            return Err(RuntimeError::input(
                "<input>",
                format!("{} bytes for an input of {}", input.len(), self.input_bytes),
            ));
        }
        // A state made for another network is remade (its buffers would not fit).
        let fits = state.slots.len() == self.slot_bytes.len()
            && state.slots.iter().zip(&self.slot_bytes).all(|(s, &n)| s.len() == n)
            && state.sums.len() == self.checked.len()
            && state.scratch.len() == self.state_scratch();
        if !fits {
            *state = self.state();
        }
        state.slots[0].copy_from_slice(input);
        let mut check = 0;
        for s in &self.steps {
            let mut out = std::mem::take(&mut state.slots[s.output]);
            let x = &state.slots[s.inputs[0]];
            match &s.layer {
                Layer::Conv(c) => {
                    let pre = c.run(self.dot, x, &mut out, &mut state.scratch, &mut state.patches);
                    if c.scratch_bytes() > 0 {
                        state.sums[check] = pre;
                        check += 1;
                    }
                }
                Layer::MaxPool(p) => ops::max_pool(x, s.in_hwc, p, s.out_hwc, &mut out),
                Layer::AvgPool(a) => ops::avg_pool(x, s.in_hwc, a, &mut out),
                Layer::Add(a) => ops::add(x, &state.slots[s.inputs[1]], a, &mut out),
                Layer::Requant(r) => ops::requant(x, r, &mut out),
                Layer::Linear(l) => {
                    l.run(self.dot, x, &mut out, &mut state.patches.wide).map_err(|m| RuntimeError::node(&s.name, m))?
                }
            }
            state.sums[check] = frontnet_runtime_gap8::byte_sum(&out);
            check += 1;
            state.slots[s.output] = out;
        }
        let (slot, dtype, shape) = &self.output;
        Ok(decode(&state.slots[*slot], *dtype, shape.clone()))
    }
}

/// Bytes a layer's (first) input must hold.
fn in_bytes(layer: &Layer, in_hwc: [usize; 3]) -> usize {
    match layer {
        Layer::Linear(l) => l.inputs,
        _ => in_hwc.iter().product(),
    }
}

fn decode(bytes: &[u8], dtype: DType, shape: Vec<usize>) -> Activation {
    let values = match dtype.size_bytes() {
        1 if dtype == DType::I8 => bytes.iter().map(|&b| i64::from(b as i8)).collect(),
        1 => bytes.iter().map(|&b| i64::from(b)).collect(),
        _ => bytes.chunks_exact(4).map(|c| i64::from(i32::from_le_bytes([c[0], c[1], c[2], c[3]]))).collect(),
    };
    Activation { dtype, shape, values: Values::Int(values) }
}
