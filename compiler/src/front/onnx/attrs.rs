//! Typed access to ONNX node attributes, with errors that name the node and attribute.

use super::proto::{AttrValue, NodeProto};

pub fn find<'a>(node: &'a NodeProto, name: &str) -> Option<&'a AttrValue> {
    node.attributes.iter().find(|a| a.name == name).map(|a| &a.value)
}

pub fn int(node: &NodeProto, name: &str) -> Result<Option<i64>, String> {
    match find(node, name) {
        None => Ok(None),
        Some(AttrValue::Int(v)) => Ok(Some(*v)),
        Some(_) => Err(format!("attribute '{name}' must be an integer")),
    }
}

pub fn float(node: &NodeProto, name: &str) -> Result<Option<f32>, String> {
    match find(node, name) {
        None => Ok(None),
        Some(AttrValue::Float(v)) => Ok(Some(*v)),
        Some(AttrValue::Int(v)) => Ok(Some(*v as f32)),
        Some(_) => Err(format!("attribute '{name}' must be a float")),
    }
}

pub fn ints(node: &NodeProto, name: &str) -> Result<Option<Vec<i64>>, String> {
    match find(node, name) {
        None => Ok(None),
        Some(AttrValue::Ints(v)) => Ok(Some(v.clone())),
        Some(AttrValue::Int(v)) => Ok(Some(vec![*v])),
        Some(_) => Err(format!("attribute '{name}' must be a list of integers")),
    }
}

pub fn string(node: &NodeProto, name: &str) -> Result<Option<String>, String> {
    match find(node, name) {
        None => Ok(None),
        Some(AttrValue::String(s)) => Ok(Some(s.clone())),
        Some(_) => Err(format!("attribute '{name}' must be a string")),
    }
}

/// A 2-D attribute pair (kernel, strides, dilations) with a default.
pub(crate) fn pair(node: &NodeProto, name: &str, default: usize) -> Result<[usize; 2], String> {
    match ints(node, name)? {
        None => Ok([default, default]),
        Some(v) if v.len() == 2 && v.iter().all(|&x| x > 0) => Ok([v[0] as usize, v[1] as usize]),
        // A 1-D op runs as 2-D with H = 1: its one value is the W axis'.
        Some(v) if v.len() == 1 && v[0] > 0 => Ok([1, v[0] as usize]),
        Some(v) => Err(format!("attribute '{name}' = {v:?}: expected one or two positive values (1-D or 2-D)")),
    }
}

/// ONNX 2-D `pads` `[top, left, bottom, right]`, checking `auto_pad`.
pub(crate) fn pads(node: &NodeProto) -> Result<[usize; 4], String> {
    match string(node, "auto_pad")?.as_deref() {
        None | Some("NOTSET") | Some("VALID") | Some("") => {}
        Some(other) => {
            return Err(format!("auto_pad '{other}' is not supported: export with explicit pads"));
        }
    }
    match ints(node, "pads")? {
        None => Ok([0; 4]),
        Some(v) if v.len() == 4 && v.iter().all(|&x| x >= 0) => {
            Ok([v[0] as usize, v[1] as usize, v[2] as usize, v[3] as usize])
        }
        // 1-D [begin, end] on the W axis (H = 1).
        Some(v) if v.len() == 2 && v.iter().all(|&x| x >= 0) => Ok([0, v[0] as usize, 0, v[1] as usize]),
        Some(v) => Err(format!("attribute 'pads' = {v:?}: expected two (1-D) or four (2-D) non-negative values")),
    }
}
