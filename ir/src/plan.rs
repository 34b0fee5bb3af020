//! The DeployPlan: where every byte lives and when it moves, for one integer graph on one
//! target. Built by the compiler's tiler; read — and only read — by the cost model, the report,
//! the backends and the plan executor, so none of them can disagree about a tile, an address or
//! a transfer.
//!
//! Memory levels: L1 (cluster scratchpad), L2 (SoC memory), L3 (off-chip HyperRAM). Addresses
//! are byte offsets into each level's usable region. Activations are HWC uint8 (int32 for a
//! final linear layer); weights OHWI int8; κ/λ little-endian signed integers of `param_bytes`.

use serde::{Deserialize, Serialize};

use crate::graph::Graph;

#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub enum Level {
    L1,
    L2,
    L3,
}

/// A byte address in one memory level.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Addr {
    pub level: Level,
    pub offset: u32,
}

/// A strided 3-D copy: `n2` blocks of `n1` runs of `len` contiguous bytes. Run `i`, block `j`
/// starts at `offset + j·stride2 + i·stride1` on each side (DORY's 3-D DMA shape).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Copy3d {
    pub len: u32,
    pub n1: u32,
    pub src_stride1: u32,
    pub dst_stride1: u32,
    pub n2: u32,
    pub src_stride2: u32,
    pub dst_stride2: u32,
}

impl Copy3d {
    /// One contiguous run.
    pub fn linear(len: u32) -> Self {
        Copy3d { len, n1: 1, src_stride1: 0, dst_stride1: 0, n2: 1, src_stride2: 0, dst_stride2: 0 }
    }

    pub fn bytes(&self) -> u64 {
        self.len as u64 * self.n1 as u64 * self.n2 as u64
    }

    /// Number of contiguous runs (the DMA's per-row cost).
    pub fn runs(&self) -> u64 {
        self.n1 as u64 * self.n2 as u64
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Engine {
    /// The cluster DMA, L2 ↔ L1.
    ClusterDma,
    /// The µDMA, L3 ↔ L2 (HyperBus).
    MicroDma,
}

#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Transfer {
    /// Unique within the plan; `Wait` names it.
    pub id: u32,
    pub engine: Engine,
    pub src: Addr,
    pub dst: Addr,
    pub copy: Copy3d,
}

/// A region of a tensor: origin and extent, HWC.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Region {
    pub h0: u32,
    pub w0: u32,
    pub c0: u32,
    pub h: u32,
    pub w: u32,
    pub c: u32,
}

impl Region {
    pub fn bytes(&self) -> u32 {
        self.h * self.w * self.c
    }
}

/// One kernel call on L1 data.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct KernelCall {
    /// Index into `DeployPlan::layers`.
    pub layer: u32,
    /// Tile index within the layer.
    pub tile: u32,
    /// The part of the layer's output this call produces.
    pub out: Region,
    /// The part of the (first) input it reads; borders beyond the tensor are `pads`.
    pub input: Region,
    /// Zero padding `[top, left, bottom, right]` around `input` for this tile.
    pub pads: [u32; 4],
    /// L1 addresses: inputs (one, or two for an add), output, weights, κ, λ, scratch.
    pub in_addr: Vec<u32>,
    pub out_addr: u32,
    pub weights_addr: Option<u32>,
    pub kappa_addr: Option<u32>,
    pub lambda_addr: Option<u32>,
    /// L1 buffer for a fused pool's conv output.
    pub scratch_addr: Option<u32>,
    /// L1 buffer for a conv's im2col columns (two output pixels per core), and its bytes.
    #[serde(default)]
    pub im2col_addr: Option<u32>,
    #[serde(default)]
    pub im2col_bytes: u32,
    /// How a convolution's work is shared by the cores.
    #[serde(default)]
    pub split: WorkSplit,
}

/// How a conv's `clamp((κ·acc + λ) >> d, lo, hi)` is computed; every mode gives the same values.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum RequantMode {
    /// In 32-bit arithmetic: `κ·acc + λ` proved to fit an `i32` for every possible input.
    Narrow,
    /// The accumulator clamped to each channel's window (thresholds found per tile), then
    /// 32-bit wrap-around arithmetic and a logical shift.
    Window,
    /// The 64-bit value in 32-bit halves (shifts of 1 to 31).
    Split,
    /// In 64-bit arithmetic.
    #[default]
    Wide,
}

/// How a conv kernel call's outputs are shared by the cores.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum WorkSplit {
    /// Each core a contiguous run of output pixel pairs (row-major over the tile, all
    /// channels): the inner kernel's two pixels, so no core repeats another's im2col.
    #[default]
    Pixels,
    /// Each core a contiguous run of output-channel blocks of every pixel: for tiles with
    /// fewer pixel pairs than cores; every core then builds every pixel's im2col column.
    Channels,
}

impl WorkSplit {
    /// The split for `pixels` output pixels of `channels` channels, `block` channels at a time
    /// on `cores`: channel blocks only when they at least halve the busiest core's share of
    /// inner-kernel passes (the repeated im2col and per-pixel work eat the rest; measured on
    /// GVSoC, see docs/cost-model.md).
    pub fn for_conv(pixels: u32, channels: u32, cores: u32, block: u32) -> WorkSplit {
        let cores = cores.max(1) as u64;
        let pairs = (pixels as u64).div_ceil(2);
        let blocks = (channels as u64).div_ceil(block.max(1) as u64);
        let by_pixels = pairs.div_ceil(cores) * blocks;
        let by_channels = pairs * blocks.div_ceil(cores);
        if 2 * by_channels <= by_pixels { WorkSplit::Channels } else { WorkSplit::Pixels }
    }
}

#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Step {
    /// Start a transfer (asynchronous until its `Wait`).
    Start(Transfer),
    /// Block until the transfer has completed.
    Wait(u32),
    /// Run a kernel on L1 data (all cores).
    Kernel(KernelCall),
}

/// What a layer computes, with the graph nodes it fuses.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum LayerKind {
    /// `QConv`, optionally followed by a fused `MaxPool` (then `pool` is its node).
    Conv {
        conv: String,
        pool: Option<String>,
    },
    MaxPool {
        node: String,
    },
    AvgPool {
        node: String,
    },
    Add {
        node: String,
    },
    /// `QLinear`, optionally followed by a fused `QRequant`.
    Linear {
        node: String,
        requant: Option<String>,
    },
    Requant {
        node: String,
    },
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum WeightsHome {
    /// Resident in L2 for the whole run.
    L2,
    /// In L3, copied to an L2 buffer for (or before) the layer.
    L3,
}

/// Tile sizes of a layer's output.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct TileShape {
    pub h: u32,
    pub w: u32,
    pub c: u32,
}

/// The L2 side of a layer.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct LayerL2 {
    /// Tensors read (two for an add) and written.
    pub input_tensors: Vec<String>,
    pub output_tensor: String,
    /// Input activations (two for an add).
    pub inputs: Vec<u32>,
    pub output: u32,
    /// Where the kernel's weights / κ / λ are read from in L2 during this layer.
    pub weights: Option<u32>,
    pub kappa: Option<u32>,
    pub lambda: Option<u32>,
}

#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct LayerPlan {
    pub name: String,
    pub kind: LayerKind,
    /// Shapes of the (first) input and of the output, HWC (`[1, 1, N]` for vectors).
    pub in_shape: [u32; 3],
    pub out_shape: [u32; 3],
    pub tile: TileShape,
    pub tiles: u32,
    /// Input/output/weight L1 slots (2: double-buffered, 1: single).
    pub buffering: u32,
    /// Cluster cores the kernels run on (fewer cores need fewer im2col buffers).
    pub cores: u32,
    pub weights_home: Option<WeightsHome>,
    /// Bytes of weights (+ κ, λ, bias) of this layer.
    pub weight_bytes: u32,
    /// Byte width of κ / λ / bias values.
    pub param_bytes: u32,
    /// How a conv's requantization runs on the target (the compiler's choice; see
    /// `compiler/src/tiler/requant_mode.rs`).
    #[serde(default)]
    pub requant: RequantMode,
    pub l2: LayerL2,
    /// L1 bytes the layer's buffers occupy at most.
    pub l1_bytes: u32,
    /// The ordered transfers and kernel calls.
    pub steps: Vec<Step>,
}

/// Data placed in a memory before the network runs (weights, κ, λ).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Preload {
    pub addr: Addr,
    /// Tensor of the graph.
    pub tensor: String,
    /// Bytes per element as stored (1 for int8 weights, 4 or 8 for κ/λ).
    pub elem_bytes: u32,
}

/// A named region of a memory, for reports and emitted code.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct BufferInfo {
    pub name: String,
    pub addr: Addr,
    pub bytes: u32,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Budgets {
    pub l1: u32,
    pub l2: u32,
    pub l3: u32,
    /// L2 bytes kept for code (not part of `l2`).
    pub code_reserve: u32,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DeployPlan {
    pub model: String,
    pub target: String,
    /// "default" or "dory".
    pub policy: String,
    pub budgets: Budgets,
    /// The integer graph the plan runs (kernel attributes and constants come from it).
    #[serde(skip)]
    pub graph: Graph,
    /// Where the network's input is written and its (integer) output read.
    pub input: Addr,
    pub output: Addr,
    pub output_bytes: u32,
    /// Highest byte used in each level (L1 over all layers).
    pub used: [u32; 3],
    pub preloads: Vec<Preload>,
    pub buffers: Vec<BufferInfo>,
    pub layers: Vec<LayerPlan>,
    /// Transfers before the first layer (e.g. the first layer's weights from L3).
    pub prologue: Vec<Step>,
    /// The most bytes one DMA or RAM command may move (the target's); a platform layer splits
    /// longer rows.
    pub max_command_bytes: u32,
}

impl DeployPlan {
    /// The most transfers started and not yet waited for at any point of a frame.
    pub fn max_in_flight(&self) -> usize {
        let mut in_flight = std::collections::BTreeSet::new();
        let mut most = 0;
        for step in self.prologue.iter().chain(self.layers.iter().flat_map(|l| &l.steps)) {
            match step {
                Step::Start(t) => {
                    in_flight.insert(t.id);
                    most = most.max(in_flight.len());
                }
                Step::Wait(id) => {
                    in_flight.remove(id);
                }
                Step::Kernel(_) => {}
            }
        }
        most
    }

    /// The bytes of L3 the constants span from offset 0 (the C backend's flash file).
    pub fn l3_constant_bytes(&self) -> u64 {
        self.preloads
            .iter()
            .filter(|p| p.addr.level == Level::L3)
            .map(|p| {
                let n = self.graph.tensors.get(&p.tensor).map_or(0, |t| t.elements() as u64);
                u64::from(p.addr.offset) + n * u64::from(p.elem_bytes)
            })
            .max()
            .unwrap_or(0)
    }
}
