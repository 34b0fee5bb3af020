//! The cost estimate: cycles of a layer's steps on the target, by a small event simulation of
//! the plan (one cluster DMA engine, one µDMA engine, the cores). The tiler minimises it and the
//! report prints it, so both always agree. Compute cycles per kernel call follow the published
//! PULP-NN models of the target file (see docs/cost-model.md).

use std::collections::BTreeMap;

use frontnet_ir::plan::{Copy3d, Engine, KernelCall, LayerKind, LayerPlan, Step};
use frontnet_ir::{Graph, Op};

use crate::error::Result;
use crate::target::Target;

/// Target parameters the estimate uses.
#[derive(Clone, Debug)]
pub struct CostParams {
    pub cores: u32,
    pub dma_bytes_per_cycle: f64,
    pub dma_fixed_cycles: f64,
    pub dma_cycles_per_run: f64,
    pub udma_bytes_per_fc_cycle: f64,
    pub udma_setup_fc_cycles: f64,
    pub fc_mhz: f64,
    pub cluster_mhz: f64,
    pub tile_overhead_cycles: f64,
    /// Core time to program and to wait for a cluster-DMA transfer (SDK calls).
    pub dma_start_sw_cycles: f64,
    pub dma_wait_sw_cycles: f64,
    pub linear_mac_per_cycle_per_core: f64,
    pub pool_cycles_per_output_per_tap: f64,
}

impl CostParams {
    pub fn from_target(t: &Target) -> Result<Self> {
        Ok(CostParams {
            cores: t.int("cores")?.max(1),
            dma_bytes_per_cycle: t.get("cluster_dma_bytes_per_cycle")?.max(1e-9),
            dma_fixed_cycles: t.get("cluster_dma_fixed_cycles")?,
            dma_cycles_per_run: t.get("cluster_dma_cycles_per_run")?,
            udma_bytes_per_fc_cycle: t.get("udma_bytes_per_fc_cycle")?.max(1e-9),
            udma_setup_fc_cycles: t.get("udma_setup_fc_cycles")?,
            fc_mhz: t.get("fc_mhz")?.max(1e-9),
            cluster_mhz: t.get("cluster_mhz")?.max(1e-9),
            tile_overhead_cycles: t.get("tile_overhead_cycles")?,
            dma_start_sw_cycles: t.get("cluster_dma_start_sw_cycles")?,
            dma_wait_sw_cycles: t.get("cluster_dma_wait_sw_cycles")?,
            linear_mac_per_cycle_per_core: t.get("linear_mac_per_cycle_per_core")?.max(1e-9),
            pool_cycles_per_output_per_tap: t.get("pool_cycles_per_output_per_tap")?,
        })
    }

    /// The parameters at an operating point (µDMA time depends on the FC clock).
    pub fn at(mut self, op: &crate::operating_point::OperatingPoint) -> Self {
        self.fc_mhz = op.fc_mhz.max(1e-9);
        self.cluster_mhz = op.cl_mhz.max(1e-9);
        self
    }

    /// Cluster cycles of one transfer.
    pub fn transfer_cycles(&self, engine: Engine, copy: &Copy3d) -> f64 {
        match engine {
            Engine::ClusterDma => {
                self.dma_fixed_cycles
                    + self.dma_cycles_per_run * copy.runs() as f64
                    + copy.bytes() as f64 / self.dma_bytes_per_cycle
            }
            // µDMA time is in FC cycles: a slow FC starves a fast cluster.
            Engine::MicroDma => {
                (self.udma_setup_fc_cycles + copy.bytes() as f64 / self.udma_bytes_per_fc_cycle) * self.cluster_mhz
                    / self.fc_mhz
            }
        }
    }
}

/// What the compute estimate needs of a layer's op.
#[derive(Clone, Debug, Default)]
pub struct KernelShape {
    pub kind: KernelClass,
    /// Cores the layer's kernels run on.
    pub cores: u32,
    pub kernel: [u32; 2],
    pub stride: [u32; 2],
    pub cin_per_group: u32,
    pub pool_kernel: Option<[u32; 2]>,
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum KernelClass {
    #[default]
    Conv,
    Depthwise,
    Pool,
    Elementwise,
    Linear,
}

/// The kernel shape of a planned layer, from the graph's nodes.
pub fn kernel_shape(graph: &Graph, layer: &LayerPlan) -> KernelShape {
    KernelShape { cores: layer.cores.max(1), ..kernel_shape_of_op(graph, layer) }
}

fn kernel_shape_of_op(graph: &Graph, layer: &LayerPlan) -> KernelShape {
    let node = |n: &str| graph.nodes.iter().find(|x| x.name == n);
    let u = |a: [usize; 2]| [a[0] as u32, a[1] as u32];
    match &layer.kind {
        LayerKind::Conv { conv, pool } => {
            let pool_kernel = pool.as_deref().and_then(node).and_then(|p| match &p.op {
                Op::MaxPool(pa) => Some(u(pa.kernel)),
                _ => None,
            });
            match node(conv).map(|n| &n.op) {
                Some(Op::QConv { conv: a, .. }) => {
                    let cin_g = layer.in_shape[2] / a.group.max(1) as u32;
                    let depthwise = a.group > 1 && cin_g == 1;
                    KernelShape {
                        kind: if depthwise { KernelClass::Depthwise } else { KernelClass::Conv },
                        kernel: u(a.kernel),
                        stride: u(a.stride),
                        cin_per_group: cin_g,
                        pool_kernel,
                        ..Default::default()
                    }
                }
                _ => KernelShape::default(),
            }
        }
        LayerKind::MaxPool { node: n } | LayerKind::AvgPool { node: n } => {
            let kernel = match node(n).map(|x| &x.op) {
                Some(Op::MaxPool(p)) | Some(Op::QAvgPool { pool: p, .. }) => u(p.kernel),
                _ => [1, 1],
            };
            KernelShape { kind: KernelClass::Pool, kernel, ..Default::default() }
        }
        LayerKind::Add { .. } | LayerKind::Requant { .. } => {
            KernelShape { kind: KernelClass::Elementwise, ..Default::default() }
        }
        LayerKind::Linear { .. } => KernelShape {
            kind: KernelClass::Linear,
            cin_per_group: layer.in_shape.iter().product(),
            ..Default::default()
        },
    }
}

/// Cluster cycles of one kernel call.
pub fn kernel_cycles(p: &CostParams, k: &KernelShape, call: &KernelCall) -> f64 {
    let cores = k.cores.clamp(1, p.cores) as f64;
    let out = &call.out;
    // The measured pooling rate is on all cores; fewer cores take proportionally longer.
    let pool_cost =
        |outputs: f64, taps: f64| outputs * taps * p.pool_cycles_per_output_per_tap / 4.0 * p.cores as f64 / cores;
    match k.kind {
        KernelClass::Conv | KernelClass::Depthwise => {
            // The conv's own output extent (before a fused pool).
            let (ho, wo) = match k.pool_kernel {
                Some(_) => (
                    (call.input.h + call.pads[0] + call.pads[2] - k.kernel[0]) / k.stride[0].max(1) + 1,
                    (call.input.w + call.pads[1] + call.pads[3] - k.kernel[1]) / k.stride[1].max(1) + 1,
                ),
                None => (out.h, out.w),
            };
            let taps = (k.kernel[0] * k.kernel[1]) as f64;
            let conv = if k.kind == KernelClass::Depthwise {
                // One MAC per cycle per core, channels split over the cores (assumption).
                (out.c as f64 / cores).ceil() * (ho * wo) as f64 * taps
            } else {
                // MATCH's model of the PULP-NN 4x2 kernel, split over output rows.
                let k2c = taps * k.cin_per_group as f64;
                (ho as f64 / cores).ceil()
                    * (wo as f64 / 2.0).ceil()
                    * (2.0 * k2c + (out.c as f64 / 4.0).ceil() * (15.0 + 14.0 * (k2c / 4.0).ceil()))
            };
            let pool =
                k.pool_kernel.map_or(0.0, |pk| pool_cost((out.h * out.w * out.c) as f64, (pk[0] * pk[1]) as f64));
            conv + pool
        }
        KernelClass::Pool => pool_cost((out.h * out.w * out.c) as f64, (k.kernel[0] * k.kernel[1]) as f64),
        KernelClass::Elementwise => pool_cost((out.h * out.w * out.c) as f64, 1.0),
        KernelClass::Linear => {
            let macs = k.cin_per_group as f64 * out.c as f64;
            macs / (p.linear_mac_per_cycle_per_core * cores.min(out.c as f64).max(1.0))
        }
    }
}

/// The simulated timeline of a list of steps.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Timeline {
    /// Cluster cycles from the first step to the last completion.
    pub cycles: f64,
    /// Cycles the cores spent computing (kernel calls and their per-tile overhead).
    pub compute_cycles: f64,
    /// Cycles the cores spent waiting for transfers.
    pub wait_cycles: f64,
    /// Of `wait_cycles`, the cycles spent waiting for the µDMA (L3).
    pub udma_wait_cycles: f64,
    pub dma_bytes: u64,
    pub udma_bytes: u64,
}

/// An event simulation of a plan: the cores run steps in order; each engine serves its
/// transfers one after another; `Wait` blocks the cores until that transfer is done.
/// State carries across calls, so a µDMA started in one layer overlaps the next.
#[derive(Clone, Debug, Default)]
pub struct Simulator {
    now: f64,
    engine_free: [f64; 2],
    /// Completion time and engine of every started transfer.
    done: BTreeMap<u32, (f64, usize)>,
}

impl Simulator {
    /// Runs `steps`; the timeline covers the cores' time from the first step to the last.
    pub fn run(&mut self, p: &CostParams, steps: &[Step], kernel: impl Fn(&KernelCall) -> f64) -> Timeline {
        let start = self.now;
        let mut t = Timeline::default();
        for step in steps {
            match step {
                Step::Start(tr) => {
                    let e = match tr.engine {
                        Engine::ClusterDma => {
                            t.dma_bytes += tr.copy.bytes();
                            // The cores program the transfer before it can start.
                            self.now += p.dma_start_sw_cycles;
                            t.compute_cycles += p.dma_start_sw_cycles;
                            0
                        }
                        Engine::MicroDma => {
                            t.udma_bytes += tr.copy.bytes();
                            1
                        }
                    };
                    let begin = self.now.max(self.engine_free[e]);
                    self.engine_free[e] = begin + p.transfer_cycles(tr.engine, &tr.copy);
                    self.done.insert(tr.id, (self.engine_free[e], e));
                }
                Step::Wait(id) => {
                    let (until, engine) = self.done.get(id).copied().unwrap_or((self.now, 0));
                    if engine == 0 {
                        self.now += p.dma_wait_sw_cycles;
                        t.compute_cycles += p.dma_wait_sw_cycles;
                    }
                    if until > self.now {
                        t.wait_cycles += until - self.now;
                        if engine == 1 {
                            t.udma_wait_cycles += until - self.now;
                        }
                        self.now = until;
                    }
                }
                Step::Kernel(call) => {
                    let c = kernel(call) + p.tile_overhead_cycles;
                    t.compute_cycles += c;
                    self.now += c;
                }
            }
        }
        t.cycles = self.now - start;
        t
    }
}

/// Simulates `steps` alone, from idle engines.
pub fn simulate(p: &CostParams, steps: &[Step], kernel: impl Fn(&KernelCall) -> f64) -> Timeline {
    Simulator::default().run(p, steps, kernel)
}
