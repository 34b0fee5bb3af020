//! The DeployPlan: where every byte lives and when it moves, for one integer graph on one
//! target. Built by the compiler's tiler; read — and only read — by the cost model, the report,
//! the backends and the plan executor, so none of them can disagree about a tile, an address or
//! a transfer.
//!
//! Memory levels: L1 (cluster scratchpad), L2 (SoC memory), L3 (off-chip HyperRAM). Addresses
//! are byte offsets into each level's usable region. Activations are HWC uint8 (int32 for a
//! final linear layer); weights OHWI int8; κ/λ little-endian signed integers of `param_bytes`.

use serde::{Deserialize, Serialize};

use crate::DType;
use crate::op::Requant;

#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub enum Level {
    L1,
    L2,
    L3,
}

/// A byte address in one memory level.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Addr {
    pub level: Level,
    pub offset: u32,
}

/// A strided 3-D copy: `n2` blocks of `n1` runs of `len` contiguous bytes. Run `i`, block `j`
/// starts at `offset + j·stride2 + i·stride1` on each side (DORY's 3-D DMA shape).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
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

    /// Bytes from the destination offset to the end of the last run written.
    pub fn dst_span(&self) -> u64 {
        if self.bytes() == 0 {
            return 0;
        }
        u64::from(self.n2 - 1) * u64::from(self.dst_stride2)
            + u64::from(self.n1 - 1) * u64::from(self.dst_stride1)
            + u64::from(self.len)
    }

    /// Number of contiguous runs (the DMA's per-row cost).
    pub fn runs(&self) -> u64 {
        self.n1 as u64 * self.n2 as u64
    }

    /// The engine commands a platform layer issues for this copy when one command moves at most
    /// `max` bytes (runtime-gap8's rule): a block's rows in one 2-D command when they are
    /// contiguous on the near side (`near_stride1`) and fit, else a command per row, a row
    /// longer than `max` in pieces. Their sizes, in issue order.
    pub fn command_sizes(&self, max: u32, near_stride1: u32) -> Vec<u32> {
        let max = max.max(1);
        if self.len == 0 {
            return Vec::new();
        }
        let whole_block = near_stride1 == self.len && u64::from(self.len) * u64::from(self.n1) <= u64::from(max);
        let mut sizes = Vec::new();
        for _ in 0..self.n2 {
            if whole_block {
                sizes.push(self.len * self.n1);
                continue;
            }
            for _ in 0..self.n1 {
                let mut left = self.len;
                while left > 0 {
                    let piece = left.min(max);
                    sizes.push(piece);
                    left -= piece;
                }
            }
        }
        sizes
    }

    /// Contiguous runs once rows longer than `max` are split into pieces (the DMA's per-run
    /// cost counts pieces).
    pub fn pieces(&self, max: u32) -> u64 {
        self.runs() * u64::from(self.len.div_ceil(max.max(1)).max(1))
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
#[serde(deny_unknown_fields)]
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
#[serde(deny_unknown_fields)]
pub struct Region {
    pub h0: u32,
    pub w0: u32,
    pub c0: u32,
    pub h: u32,
    pub w: u32,
    pub c: u32,
}

impl Region {
    /// Saturating: a region from a plan file may claim any size (and then fails the bounds).
    pub fn bytes(&self) -> u32 {
        self.h.saturating_mul(self.w).saturating_mul(self.c)
    }
}

/// One kernel call on L1 data.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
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
    pub im2col_addr: Option<u32>,
    pub im2col_bytes: u32,
    /// How a convolution's work is shared by the cores.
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
    /// The tile's im2col columns built once, every pixel's into one buffer all cores read (each
    /// core builds a share), then each core a contiguous run of the (pixel pair, channel block)
    /// grid: for tiles of few pixels and few channels, where neither run alone keeps the cores
    /// busy. The buffer holds a column per conv pixel, not two per core.
    Grid,
}

impl WorkSplit {
    /// The kernels' number for the split (the lowering writes it into the call's arguments).
    pub const fn core_split(self) -> frontnet_runtime_gap8::abi::CoreSplit {
        use frontnet_runtime_gap8::abi::CoreSplit;
        match self {
            WorkSplit::Pixels => CoreSplit::Pixels,
            WorkSplit::Channels => CoreSplit::Channels,
            WorkSplit::Grid => CoreSplit::Grid,
        }
    }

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

/// A pooling window: kernel, stride and the layer's zero padding `[top, left, bottom, right]`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoolWindow {
    pub kernel: [u32; 2],
    pub stride: [u32; 2],
    pub pads: [u32; 4],
}

impl PoolWindow {
    /// `[k_h, k_w, s_h, s_w]`, as the kernel ABI's pool rules take it.
    pub const fn shape(&self) -> [u32; 4] {
        [self.kernel[0], self.kernel[1], self.stride[0], self.stride[1]]
    }
}

/// `clamp((mul·x + add) >> shift, min, max)` on each element.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Affine {
    pub mul: i64,
    pub add: i64,
    pub requant: Requant,
}

/// A convolution, every attribute decided: `out = clamp((κ[c]·acc + λ[c]) >> shift, min, max)`
/// with κ and λ per output channel (`param_bytes` each, in L1 at the call's addresses), then the
/// fused max-pool if any.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConvKernel {
    pub kernel: [u32; 2],
    pub stride: [u32; 2],
    pub dilation: [u32; 2],
    /// The layer's zero padding `[top, left, bottom, right]` (each call has its tile's own).
    pub pads: [u32; 4],
    pub groups: u32,
    pub cin_per_group: u32,
    pub cout_per_group: u32,
    /// One input channel per group and one output channel per input channel.
    pub depthwise: bool,
    /// Whether the dense im2col + 4x2 kernel runs (one group), or the direct loops.
    pub im2col: bool,
    /// Weight bytes of one output channel (`k_h·k_w·cin_per_group`, OHWI).
    pub weights_per_channel: u32,
    pub requant: Requant,
    pub pool: Option<PoolWindow>,
}

impl ConvKernel {
    /// The im2col columns each core gathers (`abi::im2col_columns`).
    pub fn im2col_columns(&self) -> u32 {
        frontnet_runtime_gap8::abi::im2col_columns(self.pool.map(|p| p.shape()), self.weights_per_channel)
    }
}

/// An average pool: `clamp((floor(Σ window · mul / count) + add) >> shift, min, max)`, `count`
/// the taps inside the input unless `count_include_pad`.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AvgPoolKernel {
    pub window: PoolWindow,
    pub count_include_pad: bool,
    pub mul: i64,
    pub add: i64,
    pub requant: Requant,
}

/// `s = clamp((mul_a·a + mul_b·b) >> shift, min, max)` element by element, then `then` on `s`
/// if the layer has a second requantization (NEMO's residual add: `Add → Div(2^k) → Floor`,
/// then `Mul(M) → Div(2^d) → Clip`, two floors that one shift cannot replace).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AddKernel {
    pub mul_a: i64,
    pub mul_b: i64,
    pub requant: Requant,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub then: Option<Affine>,
}

impl AddKernel {
    /// One output value from two input bytes.
    pub fn apply(&self, a: u8, b: u8) -> i64 {
        let s = self.requant.apply(i128::from(a) * i128::from(self.mul_a) + i128::from(b) * i128::from(self.mul_b));
        match &self.then {
            Some(t) => t.requant.apply(i128::from(s) * i128::from(t.mul) + i128::from(t.add)),
            None => s,
        }
    }
}

/// A linear layer over the HWC-flattened input: `acc = W·x + bias` (bias `param_bytes` each
/// when the call has one), then the fused requantization, else `acc` as int32.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinearKernel {
    pub inputs: u32,
    /// The requantization of the accumulator: the linear node's own (as `mul` 1, `add` 0) or a
    /// following `QRequant` fused into the layer; `None` for an int32 output.
    pub fused: Option<Affine>,
}

/// What a layer computes: its kernel, lowered from the graph once by the compiler.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Kernel {
    Conv(ConvKernel),
    MaxPool(PoolWindow),
    AvgPool(AvgPoolKernel),
    Add(AddKernel),
    Requant(Affine),
    Linear(LinearKernel),
}

impl Kernel {
    /// The extent of a conv's own output (before a fused pool) over `n` input rows or columns
    /// with `pad` padding in total, along axis 0 (H) or 1 (W); 0 when the window does not fit.
    pub fn conv_extent(&self, axis: usize, n: u32, pad: u32) -> u32 {
        match self {
            Kernel::Conv(c) => {
                // In 64 bits: a plan file's attributes are any u32.
                let span = u64::from(c.kernel[axis].max(1) - 1) * u64::from(c.dilation[axis].max(1)) + 1;
                let extent = (u64::from(n) + u64::from(pad))
                    .checked_sub(span)
                    .map_or(0, |x| x / u64::from(c.stride[axis].max(1)) + 1);
                u32::try_from(extent).unwrap_or(u32::MAX)
            }
            _ => n,
        }
    }
}

/// The layer's output as the graph names and types it (for checksums, names and decoding).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LayerOutput {
    /// The graph node that produces it (DORY's and the golden interpreter's layer name).
    pub node: String,
    pub shape: Vec<u32>,
    pub dtype: DType,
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
#[serde(deny_unknown_fields)]
pub struct TileShape {
    pub h: u32,
    pub w: u32,
    pub c: u32,
}

/// The L2 side of a layer.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LayerL2 {
    /// The activations read (two for an add) and written, as indices into the plan's
    /// `buffers` (whose names are the tensors').
    pub input_buffers: Vec<u32>,
    pub output_buffer: u32,
    /// Where the kernel's weights / κ / λ are read from in L2 during this layer.
    pub weights: Option<u32>,
    pub kappa: Option<u32>,
    pub lambda: Option<u32>,
}

#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LayerPlan {
    /// The layer's one name (the report's, the executor's, the emitted code's): its output's
    /// node, the last of `nodes`.
    pub name: String,
    /// The graph nodes the layer runs, in order (a fused conv+pool: the conv, then the pool).
    pub nodes: Vec<String>,
    /// The graph operators the layer runs, e.g. `QConv+MaxPool`.
    pub op: String,
    pub kernel: Kernel,
    pub output: LayerOutput,
    /// MACs, parameters (weights and biases) and requantization bytes of the fused nodes.
    pub macs: u64,
    pub params: u64,
    pub requant_bytes: u64,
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
    pub requant: RequantMode,
    pub l2: LayerL2,
    /// L1 bytes the layer's buffers occupy at most.
    pub l1_bytes: u32,
    /// The ordered transfers and kernel calls.
    pub steps: Vec<Step>,
}

/// Data placed in a memory before the network runs (weights, κ, λ): its bytes as stored.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Preload {
    pub addr: Addr,
    /// The graph tensor it holds (a label).
    pub tensor: String,
    /// Bytes per element as stored (1 for int8 weights, 4 or 8 for κ/λ, little endian).
    pub elem_bytes: u32,
    #[serde(with = "hex_bytes")]
    pub bytes: Vec<u8>,
}

/// Byte images as lowercase hex strings in JSON.
mod hex_bytes {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(bytes: &[u8], s: S) -> Result<S::Ok, S::Error> {
        let mut text = String::with_capacity(bytes.len() * 2);
        for b in bytes {
            text.push(char::from(b"0123456789abcdef"[(b >> 4) as usize]));
            text.push(char::from(b"0123456789abcdef"[(b & 15) as usize]));
        }
        s.serialize_str(&text)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<u8>, D::Error> {
        let text = String::deserialize(d)?;
        let digit = |c: u8| match c {
            b'0'..=b'9' => Ok(c - b'0'),
            b'a'..=b'f' => Ok(c - b'a' + 10),
            b'A'..=b'F' => Ok(c - b'A' + 10),
            _ => Err(serde::de::Error::custom(format!("'{}' is not a hex digit", c as char))),
        };
        if text.len() % 2 != 0 {
            return Err(serde::de::Error::custom("a hex byte string has an odd number of digits"));
        }
        text.as_bytes().chunks_exact(2).map(|p| Ok(digit(p[0])? << 4 | digit(p[1])?)).collect()
    }
}

/// The deployment policy a plan was made under.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Policy {
    /// Conv+pool fusion, weights resident in L2 when they fit, double-buffered asynchronous DMA.
    #[default]
    Default,
    /// DORY's GAP8 board deployment: every layer's weights in L3 copied to L2 before the layer,
    /// single-buffered blocking L1 DMA, no conv+pool fusion, DORY's stacks and code reserve.
    Dory,
}

impl Policy {
    pub fn name(self) -> &'static str {
        match self {
            Policy::Default => "default",
            Policy::Dory => "dory",
        }
    }
}

/// Float operations the model applies on the host after dequantizing its output.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum PostOp {
    Sigmoid,
    /// Over rows of the output's last dimension.
    Softmax,
    LogSoftmax,
}

/// The network's input and output as a caller sees them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Io {
    /// The graph's input tensor: name, shape (HWC, or `[N]`), dtype; uint8 HWC bytes in memory.
    pub input_name: String,
    pub input_shape: Vec<u32>,
    pub input_dtype: DType,
    pub input_bytes: u32,
    /// The integer output: its shape, dtype (uint8 or int32 little endian) and element count.
    pub output_name: String,
    pub output_shape: Vec<u32>,
    pub output_dtype: DType,
    pub output_count: u32,
    /// The model's `Dequantize` of the output, if it has one; then `post` in order.
    pub dequantize: Option<Dequantize>,
    pub post: Vec<PostOp>,
    /// The graph's outputs when it has several (heads of one linear layer: steering and
    /// collision): each a run of the dequantized output vector and its own post-processing
    /// (`post` is then empty). Empty: the one output is the whole vector.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub heads: Vec<Head>,
}

/// One named output: values `start..start + count` of the dequantized output vector, then
/// `post` in order over that run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Head {
    pub name: String,
    pub start: u32,
    pub count: u32,
    pub post: Vec<PostOp>,
}

/// `value[i] = output[i]·scale[i] + offset[i]` (f32): one value for all elements, or one per
/// position on the output's last axis.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Dequantize {
    pub scale: Vec<f32>,
    pub offset: Vec<f32>,
}

/// Where a plan's L2 code reservation came from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ReserveSource {
    /// The target file's figure (or DORY's configuration under `--policy dory`).
    #[default]
    Target,
    /// `--code-reserve`.
    Given,
    /// The emitted objects' measured size plus the target's `app_runtime_bytes`.
    Measured,
    /// The backend's estimate of its code plus its model's largest error, plus the target's
    /// `app_runtime_bytes` (no compiler ran).
    Estimated,
}

/// Sections of the emitted network's objects as the backend measured them, bytes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CodeBytes {
    /// Code and read-only data.
    pub text: u64,
    /// Initialised data: mostly the L2 array's image (the L2-resident weights).
    pub data: u64,
    /// Zeroed data: the runtime's state.
    pub bss: u64,
}

/// The code the plan reserved L2 for: where the figure came from, the measured sections if
/// they were measured, and the reservation the measured code needs (it may exceed the figure
/// when the user gave one).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CodeInfo {
    pub reserve_from: ReserveSource,
    pub measured: Option<CodeBytes>,
    /// The backend's estimate of its code besides the plan's arrays (made without a compiler).
    #[serde(default)]
    pub estimate: Option<CodeEstimate>,
    pub needed_reserve: Option<u32>,
}

/// A backend's estimate of the bytes its code takes besides the plan's arrays, and the largest
/// error its model showed on the builds it was fitted to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CodeEstimate {
    pub bytes: u64,
    pub error_bytes: u64,
}

impl CodeEstimate {
    /// The bytes to reserve so that the code fits whatever the model's error.
    pub fn bound(&self) -> u64 {
        self.bytes + self.error_bytes
    }
}

/// The model's own totals (all nodes, before fusion), as the report prints them.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelTotals {
    pub macs: u64,
    pub params: u64,
    /// The Frontnet paper's footprint: input, weights, every activation buffer, 1 B per element.
    pub memory_bytes: u64,
    pub requant_bytes: u64,
    pub input_bytes: u64,
    pub activation_bytes: u64,
}

/// A named region of a memory, for reports and emitted code.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BufferInfo {
    pub name: String,
    pub addr: Addr,
    pub bytes: u32,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Budgets {
    pub l1: u32,
    pub l2: u32,
    pub l3: u32,
    /// L2 bytes kept for code (not part of `l2`).
    pub code_reserve: u32,
    /// The cluster stacks the L1 budget leaves room for: the master core's and each worker's
    /// (the emitted application asks the runtime for exactly these).
    pub master_stack: u32,
    pub slave_stack: u32,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DeployPlan {
    pub model: String,
    pub policy: Policy,
    pub budgets: Budgets,
    pub code: CodeInfo,
    pub io: Io,
    pub totals: ModelTotals,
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
    /// The target description the plan was made for (written as the target file: parameters
    /// with units and sources, read back with the same checks), so that its consumers need
    /// nothing else.
    pub target_file: crate::target::Target,
}

impl DeployPlan {
    /// The most bytes one cluster-DMA command may move, and one HyperRAM request (the plan's
    /// target's figures; the validator requires 4-byte multiples); a platform layer splits
    /// longer rows.
    pub fn max_command_bytes(&self) -> u32 {
        self.target_file.figures.cluster_dma_max_command_bytes
    }

    pub fn ram_max_command_bytes(&self) -> u32 {
        self.target_file.figures.ram_max_command_bytes
    }

    /// The buffer at `index` of `buffers` (a layer's `input_buffers`/`output_buffer`; in range
    /// in a validated plan).
    pub fn buffer(&self, index: u32) -> Option<&BufferInfo> {
        self.buffers.get(index as usize)
    }

    /// The tensor a layer's buffer index names ("" out of range).
    pub fn buffer_name(&self, index: u32) -> &str {
        self.buffer(index).map_or("", |b| b.name.as_str())
    }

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

    /// The bytes layer `i` copies from L3 into L2 for later layers (their weights prefetched
    /// while it runs), as its steps have them: µDMA transfers it starts and does not wait for.
    pub fn prefetched_during(&self, i: usize) -> u64 {
        let Some(layer) = self.layers.get(i) else { return 0 };
        let waited: std::collections::BTreeSet<u32> =
            layer.steps.iter().filter_map(|s| if let Step::Wait(id) = s { Some(*id) } else { None }).collect();
        layer
            .steps
            .iter()
            .filter_map(|s| match s {
                Step::Start(t)
                    if t.engine == Engine::MicroDma && t.dst.level == Level::L2 && !waited.contains(&t.id) =>
                {
                    Some(t.copy.bytes())
                }
                _ => None,
            })
            .sum()
    }

    /// The bytes of L3 the constants span from offset 0 (the C backend's flash file).
    pub fn l3_constant_bytes(&self) -> u64 {
        self.preloads
            .iter()
            .filter(|p| p.addr.level == Level::L3)
            .map(|p| u64::from(p.addr.offset) + p.bytes.len() as u64)
            .max()
            .unwrap_or(0)
    }
}

/// The `format` of a plan file.
pub const PLAN_FORMAT: &str = "frontnet-plan";
/// The plan file version this build reads and writes.
pub const PLAN_VERSION: u32 = 3;

#[derive(Serialize)]
struct PlanFileOut<'a> {
    format: &'static str,
    version: u32,
    #[serde(flatten)]
    plan: &'a DeployPlan,
}

/// The plan as a plan file (`plan.json`): `{"format": "frontnet-plan", "version": 2, ...}`,
/// deterministic (fields in declaration order, maps sorted).
pub fn to_plan_json(plan: &DeployPlan) -> String {
    let out = PlanFileOut { format: PLAN_FORMAT, version: PLAN_VERSION, plan };
    // serde_json fails only on a map with non-string keys, which the plan has none of (a
    // non-finite float is written as null, which the reader then refuses by name).
    let mut text = serde_json::to_string_pretty(&out).unwrap_or_default();
    text.push('\n');
    text
}

/// Whether `text` is a plan file (its top level says `"format": "frontnet-plan"`).
pub fn is_plan_json(text: &str) -> bool {
    #[derive(Deserialize)]
    struct Head {
        format: Option<String>,
    }
    serde_json::from_str::<Head>(text).is_ok_and(|h| h.format.as_deref() == Some(PLAN_FORMAT))
}

/// Why a text is not a plan file this build reads.
#[derive(Debug, thiserror::Error)]
pub enum PlanFileError {
    #[error("not JSON: {0}")]
    NotJson(#[source] serde_json::Error),
    #[error("a plan file is a JSON object")]
    NotAnObject,
    #[error("\"format\" is \"{0}\", expected \"{PLAN_FORMAT}\"")]
    OtherFormat(String),
    #[error("no \"format\": \"{PLAN_FORMAT}\" field: not a plan file")]
    NoFormat,
    #[error("\"version\" is {0}; this frontnet-compile reads version {PLAN_VERSION}")]
    OtherVersion(u64),
    #[error("no \"version\" number")]
    NoVersion,
    /// A field missing, unknown or of the wrong type (serde's message names it).
    #[error("invalid plan: {0}")]
    Invalid(#[source] serde_json::Error),
}

/// Reads a plan file: its format and version first, then the plan (no consistency checks:
/// see the validator). The top level is split into its fields' raw text and the plan parsed
/// from that straight into its types: no JSON tree of the whole file (which costs 10-85 times
/// the file's size for arrays of small numbers) is ever built.
pub fn from_plan_json(text: &str) -> Result<DeployPlan, PlanFileError> {
    use serde_json::value::RawValue;
    let whole: &RawValue = serde_json::from_str(text).map_err(PlanFileError::NotJson)?;
    if !whole.get().starts_with('{') {
        return Err(PlanFileError::NotAnObject);
    }
    let fields: std::collections::BTreeMap<String, &RawValue> =
        serde_json::from_str(whole.get()).map_err(PlanFileError::NotJson)?;
    let field = |name: &str| fields.get(name).and_then(|v| serde_json::from_str::<serde_json::Value>(v.get()).ok());
    match field("format").as_ref().and_then(|f| f.as_str()) {
        Some(PLAN_FORMAT) => {}
        Some(other) => return Err(PlanFileError::OtherFormat(other.to_string())),
        None => return Err(PlanFileError::NoFormat),
    }
    match field("version").and_then(|f| f.as_u64()) {
        Some(v) if v == u64::from(PLAN_VERSION) => {}
        Some(v) => return Err(PlanFileError::OtherVersion(v)),
        None => return Err(PlanFileError::NoVersion),
    }
    let mut plan = String::with_capacity(text.len());
    plan.push('{');
    for (name, value) in fields.iter().filter(|(n, _)| !matches!(n.as_str(), "format" | "version")) {
        if plan.len() > 1 {
            plan.push(',');
        }
        plan.push_str(&serde_json::Value::from(name.as_str()).to_string());
        plan.push(':');
        plan.push_str(value.get());
    }
    plan.push('}');
    serde_json::from_str(&plan).map_err(PlanFileError::Invalid)
}
