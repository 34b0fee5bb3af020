//! A minimal protobuf decoder for the parts of the ONNX schema an importer needs
//! (ModelProto → GraphProto → NodeProto / TensorProto / ValueInfoProto / AttributeProto).
//!
//! Field numbers follow `onnx/onnx.proto`. Unknown fields are skipped, as protobuf requires;
//! malformed input (truncated varints, lengths past the end, group wire types) is an error that
//! says which message was being read.

use std::fmt;

#[derive(Debug)]
pub struct ProtoError(pub String);

impl fmt::Display for ProtoError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

type Result<T> = std::result::Result<T, ProtoError>;

/// One field of a message: its number and payload.
pub(crate) enum Field<'a> {
    Varint(u64),
    Fixed64([u8; 8]),
    Bytes(&'a [u8]),
    Fixed32([u8; 4]),
}

/// A protobuf wire-format reader (also used for Foxglove's protobuf messages).
pub(crate) struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
    what: &'static str,
}

impl<'a> Reader<'a> {
    pub(crate) fn new(buf: &'a [u8], what: &'static str) -> Self {
        Reader { buf, pos: 0, what }
    }

    fn err(&self, m: &str) -> ProtoError {
        ProtoError(format!("malformed {} at byte {}: {m}", self.what, self.pos))
    }

    fn varint(&mut self) -> Result<u64> {
        let mut value = 0u64;
        for shift in (0..64).step_by(7) {
            let byte = *self.buf.get(self.pos).ok_or_else(|| self.err("truncated varint"))?;
            self.pos += 1;
            value |= ((byte & 0x7f) as u64) << shift;
            if byte & 0x80 == 0 {
                return Ok(value);
            }
        }
        Err(self.err("varint longer than 10 bytes"))
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8]> {
        let end = self
            .pos
            .checked_add(n)
            .filter(|&e| e <= self.buf.len())
            .ok_or_else(|| self.err("length runs past the end"))?;
        let s = &self.buf[self.pos..end];
        self.pos = end;
        Ok(s)
    }

    pub(crate) fn next(&mut self) -> Result<Option<(u32, Field<'a>)>> {
        if self.pos >= self.buf.len() {
            return Ok(None);
        }
        let key = self.varint()?;
        let number = u32::try_from(key >> 3).map_err(|_| self.err("field number too large"))?;
        let field = match key & 7 {
            0 => Field::Varint(self.varint()?),
            1 => Field::Fixed64(self.take(8)?.try_into().map_err(|_| self.err("short fixed64"))?),
            2 => {
                let len = usize::try_from(self.varint()?).map_err(|_| self.err("length too large"))?;
                Field::Bytes(self.take(len)?)
            }
            5 => Field::Fixed32(self.take(4)?.try_into().map_err(|_| self.err("short fixed32"))?),
            w => return Err(self.err(&format!("unsupported wire type {w}"))),
        };
        Ok(Some((number, field)))
    }
}

fn string(f: &Field, what: &str) -> Result<String> {
    match f {
        Field::Bytes(b) => String::from_utf8(b.to_vec()).map_err(|_| ProtoError(format!("{what} is not UTF-8"))),
        _ => Err(ProtoError(format!("{what}: expected a string"))),
    }
}

fn varint(f: &Field, what: &str) -> Result<u64> {
    match f {
        Field::Varint(v) => Ok(*v),
        _ => Err(ProtoError(format!("{what}: expected a varint"))),
    }
}

/// Appends a repeated varint field, packed or not.
fn repeated_varint(f: &Field, out: &mut Vec<i64>, what: &'static str) -> Result<()> {
    match f {
        Field::Varint(v) => out.push(*v as i64),
        Field::Bytes(b) => {
            let mut r = Reader::new(b, what);
            while r.pos < b.len() {
                out.push(r.varint()? as i64);
            }
        }
        _ => return Err(ProtoError(format!("{what}: expected varints"))),
    }
    Ok(())
}

/// Appends a repeated fixed-width field (float, double), packed or not.
fn repeated_fixed<const N: usize>(f: &Field, out: &mut Vec<[u8; N]>, what: &str) -> Result<()> {
    let bytes: &[u8] = match f {
        Field::Fixed32(b) => b,
        Field::Fixed64(b) => b,
        Field::Bytes(b) => b,
        Field::Varint(_) => return Err(ProtoError(format!("{what}: unexpected varint"))),
    };
    if !bytes.len().is_multiple_of(N) {
        return Err(ProtoError(format!("{what}: length {} is not a multiple of {N}", bytes.len())));
    }
    for c in bytes.chunks_exact(N) {
        let mut item = [0u8; N];
        item.copy_from_slice(c);
        out.push(item);
    }
    Ok(())
}

#[derive(Debug, Default, Clone)]
pub struct ModelProto {
    pub ir_version: i64,
    pub producer_name: String,
    pub opsets: Vec<(String, i64)>,
    pub graph: GraphProto,
}

#[derive(Debug, Default, Clone)]
pub struct GraphProto {
    pub name: String,
    pub nodes: Vec<NodeProto>,
    pub initializers: Vec<TensorProto>,
    pub inputs: Vec<ValueInfoProto>,
    pub outputs: Vec<ValueInfoProto>,
}

#[derive(Debug, Default, Clone)]
pub struct NodeProto {
    pub inputs: Vec<String>,
    pub outputs: Vec<String>,
    pub name: String,
    pub op_type: String,
    pub domain: String,
    pub attributes: Vec<AttributeProto>,
}

#[derive(Debug, Clone)]
pub enum AttrValue {
    Float(f32),
    Int(i64),
    String(String),
    Tensor(TensorProto),
    Floats(Vec<f32>),
    Ints(Vec<i64>),
    /// Graphs and other kinds this importer never needs.
    Other,
}

#[derive(Debug, Clone)]
pub struct AttributeProto {
    pub name: String,
    pub value: AttrValue,
}

#[derive(Debug, Default, Clone)]
pub struct TensorProto {
    pub name: String,
    pub dims: Vec<i64>,
    pub data_type: i32,
    pub float_data: Vec<[u8; 4]>,
    pub double_data: Vec<[u8; 8]>,
    pub int32_data: Vec<i64>,
    pub int64_data: Vec<i64>,
    pub raw_data: Vec<u8>,
    pub external: bool,
}

#[derive(Debug, Default, Clone)]
pub struct ValueInfoProto {
    pub name: String,
    pub elem_type: i32,
    /// `None` for symbolic dimensions.
    pub dims: Vec<Option<i64>>,
}

pub fn parse_model(buf: &[u8]) -> Result<ModelProto> {
    let mut m = ModelProto::default();
    let mut r = Reader::new(buf, "ModelProto");
    let mut saw_graph = false;
    while let Some((n, f)) = r.next()? {
        match n {
            1 => m.ir_version = varint(&f, "ModelProto.ir_version")? as i64,
            2 => m.producer_name = string(&f, "ModelProto.producer_name")?,
            7 => {
                let Field::Bytes(b) = f else {
                    return Err(ProtoError("ModelProto.graph: expected a message".into()));
                };
                m.graph = parse_graph(b)?;
                saw_graph = true;
            }
            8 => {
                let Field::Bytes(b) = f else {
                    return Err(ProtoError("ModelProto.opset_import: expected a message".into()));
                };
                let mut rr = Reader::new(b, "OperatorSetIdProto");
                let (mut domain, mut version) = (String::new(), 0);
                while let Some((n, f)) = rr.next()? {
                    match n {
                        1 => domain = string(&f, "opset domain")?,
                        2 => version = varint(&f, "opset version")? as i64,
                        _ => {}
                    }
                }
                m.opsets.push((domain, version));
            }
            _ => {}
        }
    }
    if !saw_graph {
        return Err(ProtoError("ModelProto has no graph (not an ONNX model, or truncated)".into()));
    }
    Ok(m)
}

fn message<'a>(f: &Field<'a>, what: &str) -> Result<&'a [u8]> {
    match f {
        Field::Bytes(b) => Ok(b),
        _ => Err(ProtoError(format!("{what}: expected a message"))),
    }
}

fn parse_graph(buf: &[u8]) -> Result<GraphProto> {
    let mut g = GraphProto::default();
    let mut r = Reader::new(buf, "GraphProto");
    while let Some((n, f)) = r.next()? {
        match n {
            1 => g.nodes.push(parse_node(message(&f, "GraphProto.node")?)?),
            2 => g.name = string(&f, "GraphProto.name")?,
            5 => g.initializers.push(parse_tensor(message(&f, "GraphProto.initializer")?)?),
            11 => g.inputs.push(parse_value_info(message(&f, "GraphProto.input")?)?),
            12 => g.outputs.push(parse_value_info(message(&f, "GraphProto.output")?)?),
            _ => {}
        }
    }
    Ok(g)
}

fn parse_node(buf: &[u8]) -> Result<NodeProto> {
    let mut node = NodeProto::default();
    let mut r = Reader::new(buf, "NodeProto");
    while let Some((n, f)) = r.next()? {
        match n {
            1 => node.inputs.push(string(&f, "NodeProto.input")?),
            2 => node.outputs.push(string(&f, "NodeProto.output")?),
            3 => node.name = string(&f, "NodeProto.name")?,
            4 => node.op_type = string(&f, "NodeProto.op_type")?,
            5 => node.attributes.push(parse_attribute(message(&f, "NodeProto.attribute")?)?),
            7 => node.domain = string(&f, "NodeProto.domain")?,
            _ => {}
        }
    }
    Ok(node)
}

fn parse_attribute(buf: &[u8]) -> Result<AttributeProto> {
    let mut r = Reader::new(buf, "AttributeProto");
    let mut name = String::new();
    let (mut f_val, mut i_val, mut s_val, mut t_val) = (None, None, None, None);
    let (mut floats, mut ints) = (Vec::new(), Vec::new());
    let mut kind = 0u64;
    while let Some((n, f)) = r.next()? {
        match n {
            1 => name = string(&f, "AttributeProto.name")?,
            2 => {
                let mut v = Vec::new();
                repeated_fixed::<4>(&f, &mut v, "AttributeProto.f")?;
                f_val = v.first().map(|b| f32::from_le_bytes(*b));
            }
            3 => i_val = Some(varint(&f, "AttributeProto.i")? as i64),
            4 => s_val = Some(String::from_utf8_lossy(message(&f, "AttributeProto.s")?).into_owned()),
            5 => t_val = Some(parse_tensor(message(&f, "AttributeProto.t")?)?),
            7 => {
                let mut v = Vec::new();
                repeated_fixed::<4>(&f, &mut v, "AttributeProto.floats")?;
                floats.extend(v.into_iter().map(f32::from_le_bytes));
            }
            8 => repeated_varint(&f, &mut ints, "AttributeProto.ints")?,
            20 => kind = varint(&f, "AttributeProto.type")?,
            _ => {}
        }
    }
    // AttributeType: FLOAT=1, INT=2, STRING=3, TENSOR=4, GRAPH=5, FLOATS=6, INTS=7.
    // Old exporters omit `type`: fall back to whichever field is present.
    let value = match kind {
        1 => AttrValue::Float(f_val.unwrap_or(0.0)),
        2 => AttrValue::Int(i_val.unwrap_or(0)),
        3 => AttrValue::String(s_val.unwrap_or_default()),
        4 => t_val.map(AttrValue::Tensor).unwrap_or(AttrValue::Other),
        6 => AttrValue::Floats(floats),
        7 => AttrValue::Ints(ints),
        0 => {
            if let Some(t) = t_val {
                AttrValue::Tensor(t)
            } else if let Some(v) = f_val {
                AttrValue::Float(v)
            } else if let Some(v) = i_val {
                AttrValue::Int(v)
            } else if let Some(s) = s_val {
                AttrValue::String(s)
            } else if !floats.is_empty() {
                AttrValue::Floats(floats)
            } else {
                AttrValue::Ints(ints)
            }
        }
        _ => AttrValue::Other,
    };
    Ok(AttributeProto { name, value })
}

pub fn parse_tensor(buf: &[u8]) -> Result<TensorProto> {
    let mut t = TensorProto::default();
    let mut r = Reader::new(buf, "TensorProto");
    while let Some((n, f)) = r.next()? {
        match n {
            1 => repeated_varint(&f, &mut t.dims, "TensorProto.dims")?,
            2 => t.data_type = varint(&f, "TensorProto.data_type")? as i32,
            4 => repeated_fixed::<4>(&f, &mut t.float_data, "TensorProto.float_data")?,
            5 => repeated_varint(&f, &mut t.int32_data, "TensorProto.int32_data")?,
            7 => repeated_varint(&f, &mut t.int64_data, "TensorProto.int64_data")?,
            8 => t.name = string(&f, "TensorProto.name")?,
            9 => t.raw_data = message(&f, "TensorProto.raw_data")?.to_vec(),
            10 => repeated_fixed::<8>(&f, &mut t.double_data, "TensorProto.double_data")?,
            13 => t.external = true,
            14 => t.external |= varint(&f, "TensorProto.data_location")? == 1,
            _ => {}
        }
    }
    Ok(t)
}

fn parse_value_info(buf: &[u8]) -> Result<ValueInfoProto> {
    let mut v = ValueInfoProto::default();
    let mut r = Reader::new(buf, "ValueInfoProto");
    while let Some((n, f)) = r.next()? {
        match n {
            1 => v.name = string(&f, "ValueInfoProto.name")?,
            2 => {
                // TypeProto.tensor_type (1) → elem_type (1), shape (2) → dim (1) → dim_value (1).
                let mut tr = Reader::new(message(&f, "ValueInfoProto.type")?, "TypeProto");
                while let Some((n, f)) = tr.next()? {
                    if n != 1 {
                        continue;
                    }
                    let mut tt = Reader::new(message(&f, "TypeProto.tensor_type")?, "TypeProto.Tensor");
                    while let Some((n, f)) = tt.next()? {
                        match n {
                            1 => v.elem_type = varint(&f, "elem_type")? as i32,
                            2 => {
                                let mut sr = Reader::new(message(&f, "TensorShapeProto")?, "TensorShapeProto");
                                while let Some((n, f)) = sr.next()? {
                                    if n != 1 {
                                        continue;
                                    }
                                    let mut dr = Reader::new(message(&f, "Dimension")?, "Dimension");
                                    let mut dim = None;
                                    while let Some((n, f)) = dr.next()? {
                                        if n == 1 {
                                            dim = Some(varint(&f, "dim_value")? as i64);
                                        }
                                    }
                                    v.dims.push(dim);
                                }
                            }
                            _ => {}
                        }
                    }
                }
            }
            _ => {}
        }
    }
    Ok(v)
}

/// Numeric contents of a tensor.
#[derive(Debug, Clone, PartialEq)]
pub enum Numbers {
    Float(Vec<f64>),
    Int(Vec<i64>),
}

impl Numbers {
    pub fn len(&self) -> usize {
        match self {
            Numbers::Float(v) => v.len(),
            Numbers::Int(v) => v.len(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn to_f64(&self) -> Vec<f64> {
        match self {
            Numbers::Float(v) => v.clone(),
            Numbers::Int(v) => v.iter().map(|&x| x as f64).collect(),
        }
    }
}

impl TensorProto {
    /// Decodes the values (raw_data or the typed fields) as numbers.
    pub fn numbers(&self) -> Result<Numbers> {
        let what = |m: &str| ProtoError(format!("initializer '{}': {m}", self.name));
        if self.external {
            return Err(what("data stored outside the .onnx file (external data) is not supported"));
        }
        let raw = &self.raw_data;
        let fixed = |n: usize| -> Result<std::slice::ChunksExact<'_, u8>> {
            if !raw.len().is_multiple_of(n) {
                return Err(what(&format!("raw_data length {} is not a multiple of {n}", raw.len())));
            }
            Ok(raw.chunks_exact(n))
        };
        // DataType: FLOAT=1 UINT8=2 INT8=3 UINT16=4 INT16=5 INT32=6 INT64=7 BOOL=9 DOUBLE=11 UINT32=12 UINT64=13.
        let out = match self.data_type {
            1 if !raw.is_empty() => {
                Numbers::Float(fixed(4)?.map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]) as f64).collect())
            }
            1 => Numbers::Float(self.float_data.iter().map(|b| f32::from_le_bytes(*b) as f64).collect()),
            11 if !raw.is_empty() => {
                Numbers::Float(fixed(8)?.map(|c| f64::from_le_bytes(c.try_into().unwrap_or([0; 8]))).collect())
            }
            11 => Numbers::Float(self.double_data.iter().map(|b| f64::from_le_bytes(*b)).collect()),
            2 | 9 if !raw.is_empty() => Numbers::Int(raw.iter().map(|&b| b as i64).collect()),
            3 if !raw.is_empty() => Numbers::Int(raw.iter().map(|&b| b as i8 as i64).collect()),
            4 if !raw.is_empty() => Numbers::Int(fixed(2)?.map(|c| u16::from_le_bytes([c[0], c[1]]) as i64).collect()),
            5 if !raw.is_empty() => Numbers::Int(fixed(2)?.map(|c| i16::from_le_bytes([c[0], c[1]]) as i64).collect()),
            6 if !raw.is_empty() => {
                Numbers::Int(fixed(4)?.map(|c| i32::from_le_bytes([c[0], c[1], c[2], c[3]]) as i64).collect())
            }
            12 if !raw.is_empty() => {
                Numbers::Int(fixed(4)?.map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]) as i64).collect())
            }
            7 | 13 if !raw.is_empty() => {
                Numbers::Int(fixed(8)?.map(|c| i64::from_le_bytes(c.try_into().unwrap_or([0; 8]))).collect())
            }
            2..=6 | 9 | 12 => Numbers::Int(self.int32_data.clone()),
            7 | 13 => Numbers::Int(self.int64_data.clone()),
            t => {
                return Err(what(&format!("data type {t} is not supported (float, double and integer types are)")));
            }
        };
        let expected = self.dims.iter().try_fold(1i64, |n, &d| n.checked_mul(d)).unwrap_or(i64::MAX);
        if self.dims.iter().any(|&d| d < 0) || out.len() as i64 != expected {
            return Err(what(&format!("dims {:?} need {expected} values, found {}", self.dims, out.len())));
        }
        Ok(out)
    }
}
