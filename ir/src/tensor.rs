//! Named tensors: shape, dtype and, for constants, data.

use std::sync::Arc;

use crate::dtype::DType;
use crate::error::{IrError, Result};

/// Constant data. Integer dtypes hold `i64`s whose range the dtype fixes. Shared: a graph's
/// copy (the tiler plans a rewritten one beside the given one) does not copy its weights.
#[derive(Clone, Debug, PartialEq)]
pub enum TensorData {
    Float(Arc<[f32]>),
    Int(Arc<[i64]>),
}

impl TensorData {
    pub fn len(&self) -> usize {
        match self {
            TensorData::Float(v) => v.len(),
            TensorData::Int(v) => v.len(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn as_int(&self) -> Option<&[i64]> {
        match self {
            TensorData::Int(v) => Some(v),
            TensorData::Float(_) => None,
        }
    }

    pub fn as_float(&self) -> Option<&[f32]> {
        match self {
            TensorData::Float(v) => Some(v),
            TensorData::Int(_) => None,
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct Tensor {
    pub name: String,
    pub dtype: DType,
    pub shape: Vec<usize>,
    /// Present for constants (weights, requantization parameters), absent for activations.
    pub data: Option<TensorData>,
}

impl Tensor {
    /// An activation (no data) whose shape shape inference may fill in.
    pub fn activation(name: impl Into<String>, dtype: DType, shape: Vec<usize>) -> Self {
        Tensor { name: name.into(), dtype, shape, data: None }
    }

    pub fn constant_f32(name: impl Into<String>, shape: Vec<usize>, data: Vec<f32>) -> Self {
        Tensor { name: name.into(), dtype: DType::F32, shape, data: Some(TensorData::Float(data.into())) }
    }

    pub fn constant_int(name: impl Into<String>, dtype: DType, shape: Vec<usize>, data: Vec<i64>) -> Self {
        Tensor { name: name.into(), dtype, shape, data: Some(TensorData::Int(data.into())) }
    }

    pub fn elements(&self) -> usize {
        element_count(&self.shape)
    }

    pub fn size_bytes(&self) -> usize {
        self.elements().saturating_mul(self.dtype.size_bytes())
    }

    pub fn is_constant(&self) -> bool {
        self.data.is_some()
    }

    /// The integer data of a constant, or an error naming the tensor.
    pub fn int_data(&self) -> Result<&[i64]> {
        match &self.data {
            Some(TensorData::Int(v)) => Ok(v),
            _ => Err(IrError::tensor(
                &self.name,
                format!("expected integer constant data, found {}", self.describe_data()),
            )),
        }
    }

    /// The float data of a constant, or an error naming the tensor.
    pub fn float_data(&self) -> Result<&[f32]> {
        match &self.data {
            Some(TensorData::Float(v)) => Ok(v),
            _ => Err(IrError::tensor(
                &self.name,
                format!("expected float constant data, found {}", self.describe_data()),
            )),
        }
    }

    fn describe_data(&self) -> &'static str {
        match &self.data {
            None => "no data (an activation)",
            Some(TensorData::Float(_)) => "float data",
            Some(TensorData::Int(_)) => "integer data",
        }
    }

    /// Checks data length against the shape, dtype against the data kind, integer ranges and
    /// float finiteness.
    pub fn check_data(&self) -> Result<()> {
        let Some(data) = &self.data else {
            return Ok(());
        };
        if data.len() != self.elements() {
            return Err(IrError::tensor(
                &self.name,
                format!("shape {:?} needs {} elements, data has {}", self.shape, self.elements(), data.len()),
            ));
        }
        match data {
            TensorData::Float(v) => {
                if !self.dtype.is_float() {
                    return Err(IrError::tensor(&self.name, format!("dtype {} but float data", self.dtype)));
                }
                // A branch-free pass first (weights are many): the position only on a failure.
                let all_finite = v.iter().fold(true, |ok, x| ok & x.is_finite());
                if let Some(i) = v.iter().position(|x| !x.is_finite()).filter(|_| !all_finite) {
                    return Err(IrError::tensor(
                        &self.name,
                        format!("element {i} is {} (weights must be finite)", v[i]),
                    ));
                }
            }
            TensorData::Int(v) => {
                let Some((lo, hi)) = self.dtype.int_range() else {
                    return Err(IrError::tensor(&self.name, "dtype f32 but integer data"));
                };
                let in_range = v.iter().fold(true, |ok, &x| ok & (x >= lo) & (x <= hi));
                if let Some(i) = v.iter().position(|&x| x < lo || x > hi).filter(|_| !in_range) {
                    return Err(IrError::tensor(
                        &self.name,
                        format!("element {i} = {} is outside {} range {lo}..={hi}", v[i], self.dtype),
                    ));
                }
            }
        }
        Ok(())
    }
}

/// The number of elements of `shape`, saturating at `usize::MAX`: shapes come from files, and a
/// count that overflows is then simply too large for every limit checked against it.
pub fn element_count(shape: &[usize]) -> usize {
    shape.iter().try_fold(1usize, |n, &d| n.checked_mul(d)).unwrap_or(usize::MAX)
}
