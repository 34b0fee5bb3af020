//! Runtime values of tensors.

use frontnet_ir::DType;

#[derive(Clone, Debug, PartialEq)]
pub enum Values {
    Float(Vec<f32>),
    Int(Vec<i64>),
}

/// A tensor's value while the graph runs: HWC for spatial tensors, as in the IR.
#[derive(Clone, Debug, PartialEq)]
pub struct Activation {
    pub dtype: DType,
    pub shape: Vec<usize>,
    pub values: Values,
}

impl Activation {
    pub fn len(&self) -> usize {
        match &self.values {
            Values::Float(v) => v.len(),
            Values::Int(v) => v.len(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The values as f64 (integers exactly).
    pub fn to_f64(&self) -> Vec<f64> {
        match &self.values {
            Values::Float(v) => v.iter().map(|&x| x as f64).collect(),
            Values::Int(v) => v.iter().map(|&x| x as f64).collect(),
        }
    }

    pub fn as_int(&self) -> Option<&[i64]> {
        match &self.values {
            Values::Int(v) => Some(v),
            Values::Float(_) => None,
        }
    }

    /// The bytes of the tensor as the target stores it (little endian, dtype width).
    pub fn to_le_bytes(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(self.len() * self.dtype.size_bytes());
        match &self.values {
            Values::Float(v) => v.iter().for_each(|x| out.extend_from_slice(&x.to_le_bytes())),
            Values::Int(v) => v.iter().for_each(|&x| match self.dtype.size_bytes() {
                1 => out.push(x as u8),
                4 => out.extend_from_slice(&(x as i32).to_le_bytes()),
                _ => out.extend_from_slice(&x.to_le_bytes()),
            }),
        }
        out
    }

    /// DORY's checksum of the tensor's bytes.
    pub fn byte_sum(&self) -> u32 {
        frontnet_runtime_gap8::byte_sum(&self.to_le_bytes())
    }
}
