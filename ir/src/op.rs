//! Operators and their typed attributes.
//!
//! Inputs are positional (as in ONNX); each variant documents its inputs and output.

use serde::{Deserialize, Serialize};

/// Convolution geometry. `pads` are `[top, left, bottom, right]`.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ConvAttrs {
    pub kernel: [usize; 2],
    pub stride: [usize; 2],
    pub pads: [usize; 4],
    #[serde(default = "one_one")]
    pub dilation: [usize; 2],
    #[serde(default = "one")]
    pub group: usize,
}

/// Pooling window. `pads` are `[top, left, bottom, right]`.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct PoolAttrs {
    pub kernel: [usize; 2],
    pub stride: [usize; 2],
    #[serde(default)]
    pub pads: [usize; 4],
}

/// The integer requantization that closes an integer layer:
/// `y = clamp((v) >> shift, min, max)` where `v` is the layer's 64-bit pre-activation
/// (for example `κ·acc + λ`). The shift is arithmetic (floor).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Requant {
    pub shift: u32,
    pub min: i64,
    pub max: i64,
}

impl Requant {
    /// `clamp(v >> shift, min, max)` on an exact pre-activation.
    pub fn apply(&self, v: i128) -> i64 {
        (v >> self.shift).clamp(self.min as i128, self.max as i128) as i64
    }
}

fn one() -> usize {
    1
}
fn one_one() -> [usize; 2] {
    [1, 1]
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "op")]
pub enum Op {
    // ---- float (and layout) operators -------------------------------------------------------
    /// inputs: x `[H,W,Cin]`, w `[Cout,Kh,Kw,Cin/group]`, optional bias `[Cout]` → `[Ho,Wo,Cout]`.
    Conv(ConvAttrs),
    /// inputs: x, scale, bias, mean, var (each `[C]`); `y = (x-mean)/sqrt(var+eps)*scale+bias`.
    BatchNormalization {
        epsilon: f32,
    },
    Relu,
    /// `y = min(max(x, min), max)`.
    Clip {
        min: f32,
        max: f32,
    },
    MaxPool(PoolAttrs),
    /// Float tensors only (integer average pooling is `QAvgPool`).
    AveragePool {
        #[serde(flatten)]
        pool: PoolAttrs,
        #[serde(default)]
        count_include_pad: bool,
    },
    /// `[H,W,C]` → `[1,1,C]`, float tensors only.
    GlobalAveragePool,
    /// Element-wise sum of two tensors of the same shape (float graphs).
    Add,
    /// inputs: x (any shape, read flat), w `[Out,In]`, optional bias `[Out]` → `[Out]`.
    /// Gemm and MatMul with a constant right-hand side import as this.
    Linear,
    /// `[H,W,C]` → `[H·W·C]` in HWC order: a view, no data moves.
    Flatten,
    /// A view with a new shape of the same element count.
    Reshape {
        shape: Vec<usize>,
    },
    /// Constant padding, `pads` `[top, left, bottom, right]`.
    Pad {
        pads: [usize; 4],
        value: f32,
    },
    /// Identity at inference.
    Dropout,
    /// Elements `start..start + len` of the last axis (an output head of a shared linear layer:
    /// ONNX `Gather`, `Slice` or `Split` along it). Any dtype.
    Slice {
        start: usize,
        len: usize,
    },
    Sigmoid,
    /// A QDQ model's QuantizeLinear → DequantizeLinear on a float tensor (the reference its
    /// integer lowering is compared with): `y = (clamp(round_half_even(x / scale) + zero, 0, 255)
    /// − zero) · scale`, the zero point in uint8 steps (int8 ones + 128).
    QuantDequant {
        scale: f32,
        zero: i64,
    },
    /// Over the last axis.
    Softmax,
    /// Over the last axis.
    LogSoftmax,

    // ---- integer-deployable operators --------------------------------------------------------
    /// Integer conv + batch-norm + requantized ReLU, fused as NEMO/DORY deploy it.
    /// inputs: x (u8) `[H,W,Cin]`, w (i8) `[Cout,Kh,Kw,Cin/group]`, kappa `[Cout]`, lambda `[Cout]`.
    /// `acc = Σ w·x` (zero padding), `y = clamp((κ·acc + λ) >> shift, min, max)`, 64-bit.
    QConv {
        #[serde(flatten)]
        conv: ConvAttrs,
        requant: Requant,
    },
    /// Integer fully-connected layer. inputs: x (read flat), w (i8) `[Out,In]`, optional bias.
    /// Without `requant` the output is the int32 accumulator `Σ w·x + bias`; with it
    /// `clamp((acc) >> shift, min, max)`.
    QLinear {
        #[serde(default, skip_serializing_if = "Option::is_none")]
        requant: Option<Requant>,
    },
    /// Integer average pooling with its requantization, as PULP-NN computes it:
    /// `y = clamp(((Σx · mul) div n + add) >> shift, min, max)`, `div` flooring, `n` the
    /// window size (`count_include_pad`) or the number of in-bounds taps. With `mul = 1`,
    /// `add = 0`, `shift = 0` this is `floor(mean)`. A global average pool is a window of the
    /// whole input.
    QAvgPool {
        #[serde(flatten)]
        pool: PoolAttrs,
        #[serde(default)]
        count_include_pad: bool,
        mul: i64,
        add: i64,
        requant: Requant,
    },
    /// Element-wise integer requantization: `y = clamp((x·mul + add) >> shift, min, max)`.
    /// With the optional inputs κ `[C]` and λ `[C]` (per channel of the last axis, e.g. a
    /// batch-norm after a linear layer) `y = clamp((κ·(x·mul + add) + λ) >> shift, min, max)`.
    QRequant {
        mul: i64,
        add: i64,
        requant: Requant,
    },
    /// Integer residual add: `y = clamp((a·mul_a + b·mul_b) >> shift, min, max)`.
    /// `saturate`: the source graph has no clip after the add (NEMO's residual add feeding a
    /// conv); the clamp to the activation's range is DORY's add kernel saturating, and a run
    /// reports the values it changed.
    QAdd {
        mul_a: i64,
        mul_b: i64,
        requant: Requant,
        #[serde(default, skip_serializing_if = "std::ops::Not::not")]
        saturate: bool,
    },
    /// Integer → float: `y[i] = x[i]·scale[i] + offset[i]` (one value each, or one per element
    /// of the last axis).
    Dequantize {
        scale: Vec<f32>,
        offset: Vec<f32>,
    },
}

/// The Dequantize parameter (`scale` or `offset`) of element `i` of a tensor whose last axis has
/// `last` elements: the single value, or the one of `i`'s position on the last axis.
pub fn dequant_param(values: &[f32], i: usize, last: usize) -> f32 {
    if values.len() == 1 { values[0] } else { values[i % last.max(1)] }
}

impl Op {
    /// Short operator name, as in reports and error messages.
    pub fn name(&self) -> &'static str {
        match self {
            Op::Conv(_) => "Conv",
            Op::BatchNormalization { .. } => "BatchNormalization",
            Op::Relu => "Relu",
            Op::Clip { .. } => "Clip",
            Op::MaxPool(_) => "MaxPool",
            Op::AveragePool { .. } => "AveragePool",
            Op::GlobalAveragePool => "GlobalAveragePool",
            Op::Add => "Add",
            Op::Linear => "Linear",
            Op::Flatten => "Flatten",
            Op::Reshape { .. } => "Reshape",
            Op::Pad { .. } => "Pad",
            Op::Dropout => "Dropout",
            Op::Slice { .. } => "Slice",
            Op::Sigmoid => "Sigmoid",
            Op::QuantDequant { .. } => "QuantDequant",
            Op::Softmax => "Softmax",
            Op::LogSoftmax => "LogSoftmax",
            Op::QConv { .. } => "QConv",
            Op::QLinear { .. } => "QLinear",
            Op::QAvgPool { .. } => "QAvgPool",
            Op::QRequant { .. } => "QRequant",
            Op::QAdd { .. } => "QAdd",
            Op::Dequantize { .. } => "Dequantize",
        }
    }

    /// Ops that only reinterpret their input (no buffer of their own on the target).
    pub fn is_view(&self) -> bool {
        matches!(self, Op::Flatten | Op::Reshape { .. } | Op::Dropout)
    }

    /// Ops of the integer-deployable form.
    pub fn is_integer(&self) -> bool {
        matches!(
            self,
            Op::QConv { .. } | Op::QLinear { .. } | Op::QAvgPool { .. } | Op::QRequant { .. } | Op::QAdd { .. }
        )
    }

    /// Number of inputs: (required, maximum).
    pub fn arity(&self) -> (usize, usize) {
        match self {
            Op::Conv(_) => (2, 3),
            Op::BatchNormalization { .. } => (5, 5),
            Op::Add | Op::QAdd { .. } => (2, 2),
            Op::Linear | Op::QLinear { .. } => (2, 3),
            Op::QConv { .. } => (4, 4),
            Op::QRequant { .. } => (1, 3),
            _ => (1, 1),
        }
    }
}
