//! `model.json`: the IR serialised as JSON (see `docs/model-format.md`).
//!
//! Constant data is inline base64 of the little-endian bytes at the tensor's dtype width, so
//! a round trip is lossless and an int8 weight costs 1.33 bytes of JSON.

use std::collections::BTreeMap;

use base64::Engine;
use base64::engine::general_purpose::STANDARD as BASE64;
use serde::{Deserialize, Serialize};

use crate::dtype::DType;
use crate::error::{IrError, Result};
use crate::graph::{Graph, Node};
use crate::op::Op;
use crate::tensor::{Tensor, TensorData};
use crate::validate::validate;

/// The value of the `format` key that identifies a model.json.
pub const FORMAT_ID: &str = "frontnet-compile/model";
/// The model.json version this build reads and writes.
pub const FORMAT_VERSION: u32 = 1;

/// The file's top level. Nodes are read as raw JSON first (`N = serde_json::Value`) so that
/// a bad node can be named in the error.
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ModelFile<N, T = TensorEntry> {
    format: String,
    version: u32,
    name: String,
    #[serde(default)]
    metadata: BTreeMap<String, String>,
    inputs: Vec<String>,
    outputs: Vec<String>,
    tensors: Vec<T>,
    nodes: Vec<N>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct TensorEntry {
    name: String,
    dtype: DType,
    shape: Vec<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    data: Option<String>,
}

#[derive(Serialize, Deserialize)]
struct NodeEntry {
    name: String,
    #[serde(flatten)]
    op: Op,
    inputs: Vec<String>,
    outputs: Vec<String>,
}

fn encode(dtype: DType, data: &TensorData) -> String {
    let mut bytes = Vec::with_capacity(data.len() * dtype.size_bytes());
    match data {
        TensorData::Float(v) => v.iter().for_each(|x| bytes.extend_from_slice(&x.to_le_bytes())),
        TensorData::Int(v) => v.iter().for_each(|&x| match dtype {
            DType::U8 => bytes.push(x as u8),
            DType::I8 => bytes.push(x as i8 as u8),
            DType::I32 => bytes.extend_from_slice(&(x as i32).to_le_bytes()),
            _ => bytes.extend_from_slice(&x.to_le_bytes()),
        }),
    }
    BASE64.encode(bytes)
}

fn decode(t: &TensorEntry, text: &str) -> Result<TensorData> {
    let bytes = BASE64.decode(text).map_err(|e| IrError::tensor(&t.name, format!("data is not valid base64: {e}")))?;
    let width = t.dtype.size_bytes();
    let expected = crate::tensor::element_count(&t.shape).saturating_mul(width);
    if bytes.len() != expected {
        return Err(IrError::tensor(
            &t.name,
            format!("data has {} bytes, shape {:?} of {} needs {expected}", bytes.len(), t.shape, t.dtype),
        ));
    }
    let chunks = bytes.chunks_exact(width);
    Ok(match t.dtype {
        DType::F32 => TensorData::Float(chunks.map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect()),
        DType::U8 => TensorData::Int(bytes.iter().map(|&b| b as i64).collect()),
        DType::I8 => TensorData::Int(bytes.iter().map(|&b| b as i8 as i64).collect()),
        DType::I32 => TensorData::Int(chunks.map(|c| i32::from_le_bytes([c[0], c[1], c[2], c[3]]) as i64).collect()),
        DType::I64 => TensorData::Int(
            chunks.map(|c| i64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]])).collect(),
        ),
    })
}

/// The file's format and version are this build's.
fn check_header(format: &str, version: u32) -> Result<()> {
    if format != FORMAT_ID {
        return Err(IrError::Json(format!("key 'format' is '{format}', expected '{FORMAT_ID}'")));
    }
    if version != FORMAT_VERSION {
        return Err(IrError::Json(format!("key 'version' is {version}, this build reads version {FORMAT_VERSION}")));
    }
    Ok(())
}

/// The file read tensor entry by tensor entry, so that a malformed one is named.
fn named_entries(text: &str) -> Result<ModelFile<serde_json::Value>> {
    let raw: ModelFile<serde_json::Value, serde_json::Value> =
        serde_json::from_str(text).map_err(|e| IrError::Json(format!("{e}")))?;
    check_header(&raw.format, raw.version)?;
    let mut tensors = Vec::with_capacity(raw.tensors.len());
    for (i, value) in raw.tensors.into_iter().enumerate() {
        let label =
            value.get("name").and_then(|n| n.as_str()).map_or(format!("tensor #{i}"), |n| format!("tensor #{i} '{n}'"));
        tensors.push(serde_json::from_value(value).map_err(|e| IrError::Json(format!("{label}: {e}")))?);
    }
    let ModelFile { format, version, name, metadata, inputs, outputs, nodes, .. } = raw;
    Ok(ModelFile { format, version, name, metadata, inputs, outputs, tensors, nodes })
}

/// Serialises a graph to model.json text (deterministic: tensors sorted by name).
pub fn to_json(graph: &Graph) -> Result<String> {
    let file = ModelFile {
        format: FORMAT_ID.into(),
        version: FORMAT_VERSION,
        name: graph.name.clone(),
        metadata: graph.metadata.clone(),
        inputs: graph.inputs.clone(),
        outputs: graph.outputs.clone(),
        tensors: graph
            .tensors
            .values()
            .map(|t| TensorEntry {
                name: t.name.clone(),
                dtype: t.dtype,
                shape: t.shape.clone(),
                data: t.data.as_ref().map(|d| encode(t.dtype, d)),
            })
            .collect(),
        nodes: graph
            .nodes
            .iter()
            .map(|n| NodeEntry {
                name: n.name.clone(),
                op: n.op.clone(),
                inputs: n.inputs.clone(),
                outputs: n.outputs.clone(),
            })
            .collect(),
    };
    render(&file)
}

/// Pretty layout with one tensor or node per line: readable, diff-friendly, and far smaller
/// than serde_json's one-number-per-line pretty printing.
fn render(file: &ModelFile<NodeEntry>) -> Result<String> {
    let compact = |v: &dyn erased::Ser| v.to_compact();
    let mut out = String::from("{\n");
    out.push_str(&format!("  \"format\": {},\n", compact(&file.format)?));
    out.push_str(&format!("  \"version\": {},\n", file.version));
    out.push_str(&format!("  \"name\": {},\n", compact(&file.name)?));
    out.push_str(&format!("  \"metadata\": {},\n", compact(&file.metadata)?));
    out.push_str(&format!("  \"inputs\": {},\n", compact(&file.inputs)?));
    out.push_str(&format!("  \"outputs\": {},\n", compact(&file.outputs)?));
    let list = |items: Vec<String>| format!("[\n    {}\n  ]", items.join(",\n    "));
    let tensors = file.tensors.iter().map(|t| compact(t)).collect::<Result<Vec<_>>>()?;
    let nodes = file.nodes.iter().map(|n| compact(n)).collect::<Result<Vec<_>>>()?;
    out.push_str(&format!("  \"tensors\": {},\n", list(tensors)));
    out.push_str(&format!("  \"nodes\": {}\n}}\n", list(nodes)));
    Ok(out)
}

mod erased {
    use crate::error::{IrError, Result};

    /// Object-safe "serialise compactly".
    pub trait Ser {
        fn to_compact(&self) -> Result<String>;
    }

    impl<T: serde::Serialize> Ser for T {
        fn to_compact(&self) -> Result<String> {
            serde_json::to_string(self).map_err(|e| IrError::Json(e.to_string()))
        }
    }
}

/// True when `text` looks like a model.json (has the format key), without parsing all of it.
pub fn looks_like_model_json(text: &str) -> bool {
    text.contains(FORMAT_ID)
}

/// Parses and validates model.json text.
pub fn from_json(text: &str) -> Result<Graph> {
    // The tensors straight into their entries (their data is most of the file); a file that
    // does not parse so is read again entry by entry, for an error that names the entry.
    let file = match serde_json::from_str::<ModelFile<serde_json::Value>>(text) {
        Ok(f) => f,
        Err(_) => named_entries(text)?,
    };
    check_header(&file.format, file.version)?;
    let mut tensors = BTreeMap::new();
    for entry in &file.tensors {
        let data = entry.data.as_deref().map(|d| decode(entry, d)).transpose()?;
        let t = Tensor { name: entry.name.clone(), dtype: entry.dtype, shape: entry.shape.clone(), data };
        if tensors.insert(entry.name.clone(), t).is_some() {
            return Err(IrError::tensor(&entry.name, "is listed twice in 'tensors'"));
        }
    }
    let mut nodes = Vec::with_capacity(file.nodes.len());
    for (i, value) in file.nodes.into_iter().enumerate() {
        let label =
            value.get("name").and_then(|n| n.as_str()).map_or(format!("node #{i}"), |n| format!("node #{i} '{n}'"));
        // serde would take a number as an enum variant's index ("op": 4 as the fifth operator).
        if !value.get("op").is_some_and(serde_json::Value::is_string) {
            return Err(IrError::Json(format!("{label}: 'op' must be an operator name (a string, e.g. \"QConv\")")));
        }
        let n: NodeEntry = serde_json::from_value(value).map_err(|e| IrError::Json(format!("{label}: {e}")))?;
        nodes.push(Node { name: n.name, op: n.op, inputs: n.inputs, outputs: n.outputs });
    }
    let graph =
        Graph { name: file.name, inputs: file.inputs, outputs: file.outputs, tensors, nodes, metadata: file.metadata };
    validate(&graph)?;
    Ok(graph)
}
