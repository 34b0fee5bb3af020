//! What a backend writes for each step of a DeployPlan: the kernels' arguments, the transfers,
//! and the layers that group them. Plain data (`Copy`, no pointers), so an emitted crate holds
//! them as `static` tables and the runtime checks them once, in `Network::new`.

pub use crate::abi::CoreSplit;

/// A memory level of the plan: L1 the cluster scratchpad, L2 the SoC memory, L3 the HyperRAM.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Level {
    L1 = 0,
    L2 = 1,
    L3 = 2,
}

/// A byte offset into a level.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Addr {
    pub level: Level,
    pub offset: u32,
}

/// A strided 3-D copy (laid out as the C runtime's `fn_copy3d`): `n2` blocks of `n1` runs of `len` bytes; run `i` of block `j` at
/// `offset + j·stride2 + i·stride1` on each side.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(C)]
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
    /// One past the last byte the copy touches from `offset` on the source (`src`) or
    /// destination side; 0 for an empty copy.
    pub fn extent(&self, src: bool) -> u64 {
        if self.len == 0 || self.n1 == 0 || self.n2 == 0 {
            return 0;
        }
        let (s1, s2) = if src { (self.src_stride1, self.src_stride2) } else { (self.dst_stride1, self.dst_stride2) };
        u64::from(self.n2 - 1) * u64::from(s2) + u64::from(self.n1 - 1) * u64::from(s1) + u64::from(self.len)
    }
}

/// One transfer of the plan: `copy` from `src` to `dst`, waited for by `id`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Transfer {
    pub id: u32,
    pub src: Addr,
    pub dst: Addr,
    pub copy: Copy3d,
}

/// `clamp(v >> shift, lo, hi)`, the shift arithmetic (floor).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Requant {
    pub shift: u32,
    pub lo: i64,
    pub hi: i64,
}

/// How a conv requantizes (the plan's RequantMode); every mode gives the same values.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RequantMode {
    /// 32-bit `κ·acc + λ`, proved to fit.
    Narrow,
    /// The accumulator clamped to per-channel windows, then 32-bit wrap-around arithmetic.
    Window,
    /// The 64-bit value in 32-bit halves (shifts 1 to 31).
    Split,
    /// 64-bit arithmetic.
    Wide,
}

/// A max-pool window fused after a conv (no padding).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PoolWindow {
    pub k_h: u32,
    pub k_w: u32,
    pub s_h: u32,
    pub s_w: u32,
}

impl PoolWindow {
    /// `[k_h, k_w, s_h, s_w]`, as the kernel ABI's pool rules take it.
    pub const fn shape(&self) -> [u32; 4] {
        [self.k_h, self.k_w, self.s_h, self.s_w]
    }
}

impl ConvArgs {
    /// The im2col columns each core gathers (`abi::im2col_columns`).
    pub const fn im2col_columns(&self) -> u32 {
        let taps = self.k_h.saturating_mul(self.k_w).saturating_mul(self.in_c);
        crate::abi::im2col_columns(
            match self.pool {
                Some(p) => Some(p.shape()),
                None => None,
            },
            taps,
        )
    }

    /// The call's im2col buffer as the kernel ABI lays it out on `team` cores, for a conv tile
    /// of `pixels` pixels (before a fused pool).
    pub const fn im2col_layout(&self, team: u32, pixels: u32) -> crate::abi::Im2colLayout {
        let taps = self.k_h.saturating_mul(self.k_w).saturating_mul(self.in_c);
        let columns = crate::abi::columns_of(self.split, team, self.im2col_columns(), pixels);
        crate::abi::im2col_layout(taps, columns, self.out_c, matches!(self.requant_mode, RequantMode::Window))
    }
}

/// One tile of a convolution, optionally followed by a fused max-pool. Offsets are into L1.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ConvArgs {
    pub input: u32,
    pub out: u32,
    pub weights: u32,
    pub kappa: u32,
    pub lambda: u32,
    /// A fused pool's conv tile.
    pub scratch: u32,
    /// Two word-padded columns per core, then the padded weights and the window table.
    pub im2col: u32,
    pub im2col_bytes: u32,
    /// The buffer's parts as `abi::im2col_layout` places them (the lowering computes them once):
    /// one core's columns' bytes, and the L1 offsets of the padded weights and of the windows.
    pub im2col_core_bytes: u32,
    pub im2col_weights: u32,
    pub im2col_windows: u32,
    pub in_h: u32,
    pub in_w: u32,
    pub in_c: u32,
    /// `[top, left, bottom, right]`.
    pub pads: [u32; 4],
    pub k_h: u32,
    pub k_w: u32,
    pub s_h: u32,
    pub s_w: u32,
    pub d_h: u32,
    pub d_w: u32,
    pub cin_g: u32,
    pub cout_g: u32,
    pub depthwise: bool,
    /// The tile's first output channel in the layer, and its channel count.
    pub out_c0: u32,
    pub out_c: u32,
    pub param_bytes: u32,
    pub rq: Requant,
    pub requant_mode: RequantMode,
    /// How the cores share the im2col path's work.
    pub split: CoreSplit,
    /// The plan runs the im2col kernel (else the direct loops); `Network::new` checks that
    /// the call meets the path's preconditions (`abi::im2col_applies`, the buffer's bytes).
    pub uses_im2col: bool,
    pub pool: Option<PoolWindow>,
    /// The tile's output (after the pool, if any).
    pub out_h: u32,
    pub out_w: u32,
}

/// A max or average pool tile.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PoolArgs {
    pub input: u32,
    pub out: u32,
    pub in_h: u32,
    pub in_w: u32,
    pub in_c: u32,
    pub out_h: u32,
    pub out_w: u32,
    pub pads: [u32; 4],
    pub k_h: u32,
    pub k_w: u32,
    pub s_h: u32,
    pub s_w: u32,
    pub average: bool,
    pub count_include_pad: bool,
    /// Average: `clamp((floor(Σ·mul / count) + add) >> shift, lo, hi)`.
    pub mul: i64,
    pub add: i64,
    pub rq: Requant,
}

/// A second requantization `clamp((s·mul + add) >> shift, lo, hi)`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Affine {
    pub mul: i64,
    pub add: i64,
    pub rq: Requant,
}

/// `clamp((mul_a·a + mul_b·b) >> shift, lo, hi)` element-wise, then `then` if any.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct AddArgs {
    pub a: u32,
    pub b: u32,
    pub out: u32,
    pub n: u32,
    pub mul_a: i64,
    pub mul_b: i64,
    pub rq: Requant,
    pub then: Option<Affine>,
}

/// `clamp((x·mul + add) >> shift, lo, hi)` element-wise.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RequantArgs {
    pub input: u32,
    pub out: u32,
    pub n: u32,
    pub affine: Affine,
}

/// A fully connected layer: `Σ w·x + bias` over `n_in` inputs, requantized by `fused` or
/// written as int32 (little endian).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LinearArgs {
    pub input: u32,
    pub out: u32,
    pub weights: u32,
    /// The bias's L1 offset, if the layer has one.
    pub bias: Option<u32>,
    pub n_in: u32,
    pub out_c: u32,
    pub param_bytes: u32,
    pub fused: Option<Affine>,
}

/// One step of the plan, in order.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Step {
    Start(Transfer),
    Wait(u32),
    Conv(ConvArgs),
    Pool(PoolArgs),
    Add(AddArgs),
    Requant(RequantArgs),
    Linear(LinearArgs),
}

/// A bytes region of a level: a layer's output, the network's input or output.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Region {
    pub addr: Addr,
    pub bytes: u32,
}

/// A layer: its steps (transfers and kernel calls) on `cores` cluster cores, and where its
/// output lands (for the per-layer checksums).
#[derive(Clone, Copy, Debug)]
pub struct Layer {
    /// The graph node producing the output (checksums are reported under it).
    pub name: &'static str,
    /// The output's shape as the graph has it (1 to 4 dimensions).
    pub shape: &'static [u32],
    pub cores: u32,
    pub steps: &'static [Step],
    pub output: Region,
}

/// A float post-processing step of the dequantized output, over rows of `row` values.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Post {
    Sigmoid,
    Softmax { row: u32 },
    LogSoftmax { row: u32 },
}

/// One of the model's outputs when it has several: values `start .. start + count` of the
/// dequantized output, post-processed by `post`.
#[derive(Clone, Copy, Debug)]
pub struct Head {
    pub name: &'static str,
    pub start: u32,
    pub count: u32,
    pub post: &'static [Post],
}

/// The integer output and how it becomes floats: `value[i] = output[i]·scale[i % len] +
/// offset[i % len]`, then `post` (or, with heads, each head's run and its own post).
#[derive(Clone, Copy, Debug)]
pub struct OutputDesc {
    pub count: u32,
    pub int32: bool,
    pub scale: &'static [f32],
    pub offset: &'static [f32],
    pub post: &'static [Post],
    pub heads: &'static [Head],
}

/// A whole network as the runtime runs it.
#[derive(Clone, Copy, Debug)]
pub struct NetworkDesc {
    pub model: &'static str,
    /// Bytes of L1 the plan uses (the platform provides at least these), L2's, L3's.
    pub l1_bytes: u32,
    pub l2_bytes: u32,
    pub l3_bytes: u32,
    /// Constants copied into L1 before the first frame: (offset, bytes).
    pub l1_constants: &'static [(u32, &'static [u8])],
    pub input: Region,
    pub output: Region,
    /// Steps before the first layer (the first L3 weight copy).
    pub prologue: &'static [Step],
    pub layers: &'static [Layer],
    pub output_desc: OutputDesc,
    /// The most bytes one cluster-DMA command and one HyperRAM request may move.
    pub max_command_bytes: u32,
    pub ram_max_command_bytes: u32,
}
