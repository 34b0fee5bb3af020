//! Element types of tensors.

use serde::{Deserialize, Serialize};

/// Element type. Integer types are stored as `i64` in memory; the dtype fixes the range and the
/// size in bytes on the target.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DType {
    F32,
    U8,
    I8,
    I32,
    I64,
}

impl DType {
    /// Bytes per element on the target and in model.json.
    pub fn size_bytes(self) -> usize {
        match self {
            DType::U8 | DType::I8 => 1,
            DType::F32 | DType::I32 => 4,
            DType::I64 => 8,
        }
    }

    pub fn is_float(self) -> bool {
        self == DType::F32
    }

    /// Inclusive value range of an integer dtype.
    pub fn int_range(self) -> Option<(i64, i64)> {
        match self {
            DType::U8 => Some((0, 255)),
            DType::I8 => Some((-128, 127)),
            DType::I32 => Some((i32::MIN as i64, i32::MAX as i64)),
            DType::I64 => Some((i64::MIN, i64::MAX)),
            DType::F32 => None,
        }
    }

    /// Smallest signed dtype among i8/i32/i64 that holds every value.
    pub fn smallest_signed_for(values: &[i64]) -> DType {
        let fits = |dt: DType| {
            let (lo, hi) = dt.int_range().unwrap_or((i64::MIN, i64::MAX));
            values.iter().all(|&v| v >= lo && v <= hi)
        };
        if fits(DType::I8) {
            DType::I8
        } else if fits(DType::I32) {
            DType::I32
        } else {
            DType::I64
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            DType::F32 => "f32",
            DType::U8 => "u8",
            DType::I8 => "i8",
            DType::I32 => "i32",
            DType::I64 => "i64",
        }
    }
}

impl std::fmt::Display for DType {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}
