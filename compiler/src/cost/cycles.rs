//! The cost estimate: cycles of a layer's steps on the target, by a small event simulation of
//! the plan (one cluster DMA engine, one µDMA engine, the cores). The tiler minimises it and the
//! report prints it, so both always agree. A kernel call's cycles are the counts its loops run
//! times per-term coefficients fitted to GVSoC measurements (see docs/cost-model.md).

use frontnet_ir::plan::{Copy3d, Engine, Kernel, KernelCall, LayerPlan, RequantMode, Step, WorkSplit};
use frontnet_runtime_gap8::abi;

use crate::error::Result;
use crate::target::Target;

/// The kernel model's coefficients, in cluster cycles, each the target-file key of one
/// [`KernelFeatures`] term (fitted to GVSoC measurements by `frontnet-compile fit-cycles`).
pub const KERNEL_TERMS: [&str; TERMS] = [
    "conv_cycles_per_mac_word",
    "conv_cycles_per_group",
    "conv_cycles_per_split_group",
    "conv_cycles_per_wide_group",
    "conv_cycles_per_pair",
    "conv_cycles_per_column_row",
    "conv_cycles_per_column_word",
    "conv_cycles_per_direct_mac",
    "conv_prepare_cycles_per_channel",
    "pool_cycles_per_tap",
    "linear_cycles_per_word",
    "elementwise_cycles_per_byte",
    "kernel_call_cycles",
    "conv_cycles_per_quad_word",
    "conv_cycles_per_quad_group",
    "conv_cycles_per_quad",
];

/// How many terms the kernel model has.
pub const TERMS: usize = 16;

/// Target parameters the estimate uses.
#[derive(Clone, Debug)]
pub struct CostParams {
    pub cores: u32,
    pub dma_bytes_per_cycle: f64,
    pub dma_fixed_cycles: f64,
    pub dma_cycles_per_run: f64,
    /// The most bytes one cluster-DMA command moves: longer rows go in pieces, each a run.
    pub dma_max_command_bytes: u32,
    pub udma_bytes_per_fc_cycle: f64,
    pub udma_setup_fc_cycles: f64,
    pub fc_mhz: f64,
    pub cluster_mhz: f64,
    /// Core time to program and to wait for a cluster-DMA transfer (SDK calls).
    pub dma_start_sw_cycles: f64,
    pub dma_wait_sw_cycles: f64,
    /// The kernel model, in [`KERNEL_TERMS`] order.
    pub kernel: [f64; TERMS],
    /// `network_run` besides its layers: a fixed part and one per byte of frame and result
    /// (they cross L2 through L1 by DMA).
    pub frame_cycles: f64,
    pub frame_cycles_per_io_byte: f64,
}

impl CostParams {
    pub fn from_target(t: &Target) -> Result<Self> {
        let mut kernel = [0.0; TERMS];
        for (k, name) in kernel.iter_mut().zip(KERNEL_TERMS) {
            *k = crate::target::value(t, name)?;
        }
        Ok(CostParams {
            cores: t.figures.cores.max(1),
            dma_bytes_per_cycle: t.figures.cluster_dma_bytes_per_cycle.max(1e-9),
            dma_fixed_cycles: t.figures.cluster_dma_fixed_cycles,
            dma_cycles_per_run: t.figures.cluster_dma_cycles_per_run,
            dma_max_command_bytes: t.figures.cluster_dma_max_command_bytes,
            udma_bytes_per_fc_cycle: t.figures.udma_bytes_per_fc_cycle.max(1e-9),
            udma_setup_fc_cycles: t.figures.udma_setup_fc_cycles,
            fc_mhz: t.figures.fc_mhz.max(1e-9),
            cluster_mhz: t.figures.cluster_mhz.max(1e-9),
            dma_start_sw_cycles: t.figures.cluster_dma_start_sw_cycles,
            dma_wait_sw_cycles: t.figures.cluster_dma_wait_sw_cycles,
            kernel,
            frame_cycles: t.figures.frame_cycles,
            frame_cycles_per_io_byte: t.figures.frame_cycles_per_io_byte,
        })
    }

    /// The parameters at an operating point (µDMA time depends on the FC clock).
    pub fn at(mut self, op: &crate::cost::operating_point::OperatingPoint) -> Self {
        self.fc_mhz = op.fc_mhz.max(1e-9);
        self.cluster_mhz = op.cl_mhz.max(1e-9);
        self
    }

    /// Cluster cycles of one transfer.
    pub fn transfer_cycles(&self, engine: Engine, copy: &Copy3d) -> f64 {
        match engine {
            Engine::ClusterDma => {
                self.dma_fixed_cycles
                    + self.dma_cycles_per_run * copy.pieces(self.dma_max_command_bytes) as f64
                    + copy.bytes() as f64 / self.dma_bytes_per_cycle
            }
            // µDMA time is in FC cycles: a slow FC starves a fast cluster.
            Engine::MicroDma => {
                (self.udma_setup_fc_cycles + copy.bytes() as f64 / self.udma_bytes_per_fc_cycle) * self.cluster_mhz
                    / self.fc_mhz
            }
        }
    }

    /// `network_run`'s cycles outside its layers for a frame of `io_bytes` in and out.
    pub fn frame_overhead(&self, io_bytes: u64) -> f64 {
        self.frame_cycles + self.frame_cycles_per_io_byte * io_bytes as f64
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
    pub dilation: [u32; 2],
    pub cin_per_group: u32,
    /// A fused pool's `[k_h, k_w, s_h, s_w]`.
    pub pool: Option<[u32; 4]>,
    /// How a conv requantizes (the plan's choice).
    pub requant: RequantMode,
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum KernelClass {
    /// A dense convolution: the im2col + 4x2 kernel.
    #[default]
    Conv,
    /// Grouped and depthwise convolutions: the direct loops.
    Grouped,
    Pool,
    Elementwise,
    Linear,
}

/// The kernel shape of a planned layer, from its lowered kernel.
pub fn kernel_shape(layer: &LayerPlan) -> KernelShape {
    shape_of_kernel(&layer.kernel, layer.in_shape, layer.cores, layer.requant)
}

/// The kernel shape of `kernel` reading inputs of `in_shape` on `cores` cores.
pub fn shape_of_kernel(kernel: &Kernel, in_shape: [u32; 3], cores: u32, requant: RequantMode) -> KernelShape {
    let base = KernelShape { cores: cores.max(1), requant, ..Default::default() };
    match kernel {
        Kernel::Conv(c) => KernelShape {
            kind: if c.im2col { KernelClass::Conv } else { KernelClass::Grouped },
            kernel: c.kernel,
            stride: c.stride,
            dilation: c.dilation,
            cin_per_group: c.cin_per_group,
            pool: c.pool.map(|p| p.shape()),
            ..base
        },
        Kernel::MaxPool(w) => KernelShape { kind: KernelClass::Pool, kernel: w.kernel, ..base },
        Kernel::AvgPool(a) => KernelShape { kind: KernelClass::Pool, kernel: a.window.kernel, ..base },
        Kernel::Add(_) | Kernel::Requant(_) => KernelShape { kind: KernelClass::Elementwise, ..base },
        Kernel::Linear(_) => {
            KernelShape { kind: KernelClass::Linear, cin_per_group: in_shape.iter().product(), ..base }
        }
    }
}

/// The work of one kernel call on its busiest core, term by term ([`KERNEL_TERMS`] order): the
/// counts the kernels' loops run (fn_kernels.c), so that cycles are their dot product with the
/// fitted coefficients.
pub fn kernel_features(k: &KernelShape, call: &KernelCall) -> [f64; TERMS] {
    let cores = k.cores.max(1) as u64;
    let out = &call.out;
    let mut f = [0.0; TERMS];
    f[12] = 1.0;
    // The busiest core's share of n items split into contiguous chunks.
    let share = |n: u64| n.div_ceil(cores) as f64;
    // Pooling splits output rows (on the chip four channels a word; the coefficient has it).
    let pool = |taps: u64| share(out.h as u64) * (out.w as u64 * out.c as u64 * taps) as f64;
    match k.kind {
        KernelClass::Conv | KernelClass::Grouped => {
            // The conv's own output extent (before a fused pool).
            let extent = |n: u32, pad: u32, kk: u32, s: u32, d: u32| {
                (n + pad).saturating_sub((kk.max(1) - 1) * d.max(1) + 1) / s.max(1) + 1
            };
            let ho = extent(call.input.h, call.pads[0] + call.pads[2], k.kernel[0], k.stride[0], k.dilation[0]);
            let wo = extent(call.input.w, call.pads[1] + call.pads[3], k.kernel[1], k.stride[1], k.dilation[1]);
            let taps = (k.kernel[0] * k.kernel[1] * k.cin_per_group) as u64;
            let fused = k.pool.is_some_and(|p| abi::pool_fused_on_accumulators(p, taps as u32));
            if k.kind == KernelClass::Conv && fused {
                // A pool fused on the accumulators: each core's pooled outputs ("quads": the
                // window's four columns, then the 4x4 kernel and one requantization per block).
                let words = taps.div_ceil(4) as f64;
                let quads = share(out.h as u64 * out.w as u64);
                let groups = (out.c as u64).div_ceil(4) as f64;
                f[13] = quads * groups * words;
                f[14] = quads * groups;
                f[15] = quads;
                f[5] = quads * 4.0 * k.kernel[0] as f64;
                f[6] = quads * 4.0 * words;
                if !taps.is_multiple_of(4) || k.requant == RequantMode::Window {
                    f[8] = share(out.c as u64);
                }
                return f;
            }
            if k.kind == KernelClass::Conv {
                let words = taps.div_ceil(4) as f64;
                let pixels = ho as u64 * wo as u64;
                let pairs = pixels.div_ceil(2);
                let groups = (out.c as u64).div_ceil(4);
                // The busiest core's 4x2 passes, pixel pairs it starts, and columns it builds.
                let (passes, pairs_c, columns) = match call.split {
                    WorkSplit::Pixels => (share(pairs) * groups as f64, share(pairs), share(pairs) * 2.0),
                    WorkSplit::Channels => (pairs as f64 * share(groups), pairs as f64, pairs as f64 * 2.0),
                    // Each item a pass of its own; the columns built once, a share by each core.
                    WorkSplit::Grid => (share(pairs * groups), share(pairs * groups), share(pixels)),
                };
                f[0] = passes * words;
                f[1] = passes;
                match k.requant {
                    RequantMode::Split => f[2] = passes,
                    RequantMode::Wide => f[3] = passes,
                    RequantMode::Narrow | RequantMode::Window => {}
                }
                f[4] = pairs_c;
                f[5] = columns * k.kernel[0] as f64;
                f[6] = columns * words;
                let prepare = !taps.is_multiple_of(4) || k.requant == RequantMode::Window;
                if prepare {
                    f[8] = share(out.c as u64);
                }
                if call.split == WorkSplit::Grid && !prepare {
                    // The columns' own fork.
                    f[12] += 1.0;
                }
            } else {
                f[7] = share(ho as u64) * (wo as u64 * out.c as u64 * taps) as f64;
            }
            if let Some(pk) = k.pool {
                f[9] = pool((pk[0] * pk[1]) as u64);
                f[12] += 1.0;
            }
        }
        KernelClass::Pool => f[9] = pool((k.kernel[0] * k.kernel[1]) as u64),
        KernelClass::Elementwise => f[11] = share(out.bytes() as u64),
        KernelClass::Linear => f[10] = share(out.c as u64) * (k.cin_per_group as u64).div_ceil(4) as f64,
    }
    f
}

/// Cluster cycles of one kernel call.
pub fn kernel_cycles(p: &CostParams, k: &KernelShape, call: &KernelCall) -> f64 {
    kernel_features(k, call).iter().zip(&p.kernel).map(|(x, c)| x * c).sum()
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
    done: std::collections::HashMap<u32, (f64, usize), std::hash::BuildHasherDefault<IdHasher>>,
    /// What happened when, if asked for (the timeline figure; the tiler's search keeps none).
    trace: Option<Vec<Span>>,
}

/// Who is busy in a [`Span`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Lane {
    /// The cores, running kernels or programming transfers.
    Compute,
    /// The cores, waiting for a cluster-DMA transfer.
    DmaWait,
    /// The cores, waiting for a µDMA (L3) transfer.
    UdmaWait,
    /// An engine moving a transfer.
    ClusterDma,
    MicroDma,
}

/// An interval of the simulated frame, in cluster cycles.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Span {
    pub lane: Lane,
    pub begin: f64,
    pub end: f64,
}

/// Transfer ids are small distinct integers: they hash to themselves (the tiler simulates
/// every candidate tiling, so this map is the search's inner loop; nothing iterates it).
#[derive(Default)]
struct IdHasher(u64);

impl std::hash::Hasher for IdHasher {
    fn finish(&self) -> u64 {
        self.0
    }
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = (self.0 << 8) | u64::from(b);
        }
    }
    fn write_u32(&mut self, v: u32) {
        // Spread the low bits over the table: hashbrown picks buckets from the top 7 bits too.
        self.0 = u64::from(v).wrapping_mul(0x9e37_79b9_7f4a_7c15);
    }
}

impl Simulator {
    /// A simulator that records every interval (`take_trace`).
    pub fn traced() -> Simulator {
        Simulator { trace: Some(Vec::new()), ..Simulator::default() }
    }

    /// The intervals recorded since the last call (none unless [`Simulator::traced`]).
    pub fn take_trace(&mut self) -> Vec<Span> {
        self.trace.as_mut().map(std::mem::take).unwrap_or_default()
    }

    fn record(&mut self, lane: Lane, begin: f64, end: f64) {
        if let Some(t) = &mut self.trace
            && end > begin
        {
            t.push(Span { lane, begin, end });
        }
    }

    /// Runs `steps`; the timeline covers the cores' time from the first step to the last.
    pub fn run(&mut self, p: &CostParams, steps: &[Step], kernel: impl Fn(&KernelCall) -> f64) -> Timeline {
        let start = self.now;
        let mut t = Timeline::default();
        self.done.reserve(steps.iter().filter(|s| matches!(s, Step::Start(_))).count());
        for step in steps {
            match step {
                Step::Start(tr) => {
                    let e = match tr.engine {
                        Engine::ClusterDma => {
                            t.dma_bytes += tr.copy.bytes();
                            // The cores program the transfer before it can start.
                            self.record(Lane::Compute, self.now, self.now + p.dma_start_sw_cycles);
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
                    let lane = if e == 0 { Lane::ClusterDma } else { Lane::MicroDma };
                    self.record(lane, begin, self.engine_free[e]);
                }
                Step::Wait(id) => {
                    let (until, engine) = self.done.get(id).copied().unwrap_or((self.now, 0));
                    if engine == 0 {
                        self.record(Lane::Compute, self.now, self.now + p.dma_wait_sw_cycles);
                        self.now += p.dma_wait_sw_cycles;
                        t.compute_cycles += p.dma_wait_sw_cycles;
                    }
                    if until > self.now {
                        t.wait_cycles += until - self.now;
                        if engine == 1 {
                            t.udma_wait_cycles += until - self.now;
                        }
                        self.record(if engine == 1 { Lane::UdmaWait } else { Lane::DmaWait }, self.now, until);
                        self.now = until;
                    }
                }
                Step::Kernel(call) => {
                    let c = kernel(call);
                    t.compute_cycles += c;
                    self.record(Lane::Compute, self.now, self.now + c);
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
