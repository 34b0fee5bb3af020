//! Structure-aware mutators for the fuzz targets and the stable mutation test: JSON documents
//! mutated value by value (numbers to edge values, strings to other names, arrays and objects
//! losing, duplicating or gaining members), protobuf messages (ONNX) field by field on the wire
//! format (varints to edge values, fields dropped, duplicated, truncated or spliced), and plain
//! bytes for everything else. Deterministic from the seed.

use serde_json::Value;

use crate::random_layers::Lcg;

impl Lcg {
    /// An index below `n` (`n` > 0).
    pub fn below(&mut self, n: usize) -> usize {
        self.int(0, n as i64 - 1) as usize
    }
}

/// One to three mutations of `bytes`, by structure when they parse as JSON or protobuf.
pub fn mutate(bytes: &[u8], seed: u64) -> Vec<u8> {
    let mut r = Lcg(seed ^ 0x6D75_7461_7465);
    let rounds = r.int(1, 3);
    let mut out = bytes.to_vec();
    for _ in 0..rounds {
        out = match r.int(0, 9) {
            // Mostly structure-aware; now and then raw bytes even for a structured input.
            0 => mutate_bytes(&out, &mut r),
            _ => {
                if let Some(m) = std::str::from_utf8(&out).ok().and_then(|t| mutate_json(t, &mut r)) {
                    m
                } else if let Some(m) = mutate_protobuf(&out, &mut r) {
                    m
                } else {
                    mutate_bytes(&out, &mut r)
                }
            }
        };
    }
    out
}

/// Edge values for a number in a model: limits of the integer types, zero, huge and tiny floats.
const EDGE_NUMBERS: [f64; 16] = [
    0.0,
    -1.0,
    1.0,
    2.0,
    127.0,
    128.0,
    255.0,
    256.0,
    65_536.0,
    2_147_483_647.0,
    2_147_483_648.0,
    4_294_967_296.0,
    1e18,
    -1e18,
    0.5,
    3e38,
];

fn mutate_json(text: &str, r: &mut Lcg) -> Option<Vec<u8>> {
    let mut doc: Value = serde_json::from_str(text).ok()?;
    let mut strings = Vec::new();
    collect_strings(&doc, &mut strings);
    let count = count_nodes(&doc);
    let target = r.below(count);
    let mut seen = 0;
    mutate_node(&mut doc, target, &mut seen, r, &strings);
    serde_json::to_vec(&doc).ok()
}

fn count_nodes(v: &Value) -> usize {
    1 + match v {
        Value::Array(a) => a.iter().map(count_nodes).sum(),
        Value::Object(o) => o.values().map(count_nodes).sum(),
        _ => 0,
    }
}

fn collect_strings(v: &Value, out: &mut Vec<String>) {
    match v {
        Value::String(s) if s.len() < 64 => out.push(s.clone()),
        Value::Array(a) => a.iter().for_each(|x| collect_strings(x, out)),
        Value::Object(o) => o.values().for_each(|x| collect_strings(x, out)),
        _ => {}
    }
}

/// Mutates the `target`-th node in pre-order; `seen` counts nodes visited so far.
fn mutate_node(v: &mut Value, target: usize, seen: &mut usize, r: &mut Lcg, strings: &[String]) -> bool {
    if *seen == target {
        mutate_value(v, r, strings);
        return true;
    }
    *seen += 1;
    match v {
        Value::Array(a) => a.iter_mut().any(|x| mutate_node(x, target, seen, r, strings)),
        Value::Object(o) => o.values_mut().any(|x| mutate_node(x, target, seen, r, strings)),
        _ => false,
    }
}

fn mutate_value(v: &mut Value, r: &mut Lcg, strings: &[String]) {
    match v {
        Value::Number(n) => {
            let old = n.as_f64().unwrap_or(0.0);
            let new = match r.int(0, 4) {
                0 => old + 1.0,
                1 => -old,
                2 => old * 2.0 + 1.0,
                _ => EDGE_NUMBERS[r.below(EDGE_NUMBERS.len())],
            };
            *v = if new.fract() == 0.0 && new.abs() < 9e15 {
                Value::from(new as i64)
            } else {
                serde_json::Number::from_f64(new).map_or(Value::Null, Value::Number)
            };
        }
        Value::String(s) => {
            *v = match r.int(0, 3) {
                0 if !strings.is_empty() => Value::from(strings[r.below(strings.len())].clone()),
                1 => Value::from(""),
                2 => Value::from(s.chars().rev().collect::<String>()),
                _ => Value::from(format!("{s}_x")),
            }
        }
        Value::Array(a) => match r.int(0, 4) {
            0 if !a.is_empty() => {
                a.remove(r.below(a.len()));
            }
            1 if !a.is_empty() => {
                let i = r.below(a.len());
                a.insert(i, a[i].clone());
            }
            2 => a.clear(),
            3 if a.len() > 1 => {
                let (i, j) = (r.below(a.len()), r.below(a.len()));
                a.swap(i, j);
            }
            _ => a.push(Value::from(r.int(-2, 300))),
        },
        Value::Object(o) => {
            let keys: Vec<String> = o.keys().cloned().collect();
            match r.int(0, 3) {
                0 if !keys.is_empty() => {
                    o.remove(&keys[r.below(keys.len())]);
                }
                1 if !keys.is_empty() => {
                    o.insert(keys[r.below(keys.len())].clone(), Value::Null);
                }
                2 if !keys.is_empty() => {
                    let key = &keys[r.below(keys.len())];
                    let other = o[&keys[r.below(keys.len())]].clone();
                    o.insert(key.clone(), other);
                }
                _ => {
                    o.insert("unexpected".into(), Value::from(1));
                }
            }
        }
        Value::Bool(b) => *b = !*b,
        Value::Null => *v = Value::from(0),
    }
}

/// A protobuf field on the wire.
#[derive(Clone, Debug)]
enum Wire {
    Varint(u64),
    Fixed64([u8; 8]),
    /// A length-delimited field: its bytes, and its fields when they parse as a message.
    Bytes(Vec<u8>, Option<Vec<(u64, Wire)>>),
    Fixed32([u8; 4]),
}

fn read_varint(buf: &[u8], pos: &mut usize) -> Option<u64> {
    let mut v = 0u64;
    for shift in (0..64).step_by(7) {
        let b = *buf.get(*pos)?;
        *pos += 1;
        v |= u64::from(b & 0x7F) << shift;
        if b & 0x80 == 0 {
            return Some(v);
        }
    }
    None
}

fn parse_message(buf: &[u8], depth: usize) -> Option<Vec<(u64, Wire)>> {
    let mut fields = Vec::new();
    let mut pos = 0;
    while pos < buf.len() {
        let key = read_varint(buf, &mut pos)?;
        let (number, wire_type) = (key >> 3, key & 7);
        if number == 0 || number > 1000 {
            return None;
        }
        let field = match wire_type {
            0 => Wire::Varint(read_varint(buf, &mut pos)?),
            1 => Wire::Fixed64(buf.get(pos..pos + 8)?.try_into().ok().inspect(|_| pos += 8)?),
            2 => {
                let len = usize::try_from(read_varint(buf, &mut pos)?).ok()?;
                let bytes = buf.get(pos..pos.checked_add(len)?)?.to_vec();
                pos += len;
                let nested = if depth < 8 && !bytes.is_empty() { parse_message(&bytes, depth + 1) } else { None };
                Wire::Bytes(bytes, nested)
            }
            5 => Wire::Fixed32(buf.get(pos..pos + 4)?.try_into().ok().inspect(|_| pos += 4)?),
            _ => return None,
        };
        fields.push((number, field));
    }
    Some(fields)
}

fn write_varint(mut v: u64, out: &mut Vec<u8>) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

fn write_message(fields: &[(u64, Wire)], out: &mut Vec<u8>) {
    for (number, field) in fields {
        let wire_type = match field {
            Wire::Varint(_) => 0,
            Wire::Fixed64(_) => 1,
            Wire::Bytes(..) => 2,
            Wire::Fixed32(_) => 5,
        };
        write_varint(number << 3 | wire_type, out);
        match field {
            Wire::Varint(v) => write_varint(*v, out),
            Wire::Fixed64(b) => out.extend_from_slice(b),
            Wire::Fixed32(b) => out.extend_from_slice(b),
            Wire::Bytes(bytes, nested) => {
                let body = match nested {
                    Some(fields) => {
                        let mut b = Vec::new();
                        write_message(fields, &mut b);
                        b
                    }
                    None => bytes.clone(),
                };
                write_varint(body.len() as u64, out);
                out.extend_from_slice(&body);
            }
        }
    }
}

fn count_fields(fields: &[(u64, Wire)]) -> usize {
    fields.iter().map(|(_, f)| 1 + if let Wire::Bytes(_, Some(n)) = f { count_fields(n) } else { 0 }).sum()
}

fn mutate_protobuf(bytes: &[u8], r: &mut Lcg) -> Option<Vec<u8>> {
    let mut fields = parse_message(bytes, 0)?;
    let total = count_fields(&fields);
    if total == 0 {
        return None;
    }
    let donor = pick_field(&fields, r.below(total), &mut 0)?;
    let target = r.below(total);
    mutate_field_at(&mut fields, target, &mut 0, r, &donor);
    let mut out = Vec::new();
    write_message(&fields, &mut out);
    Some(out)
}

fn pick_field(fields: &[(u64, Wire)], target: usize, seen: &mut usize) -> Option<(u64, Wire)> {
    for f in fields {
        if *seen == target {
            return Some(f.clone());
        }
        *seen += 1;
        if let Wire::Bytes(_, Some(n)) = &f.1
            && let Some(found) = pick_field(n, target, seen)
        {
            return Some(found);
        }
    }
    None
}

/// Mutates the `target`-th field in pre-order (in its parent's list, so it can be removed or
/// duplicated); `donor` is another field of the message to splice in.
fn mutate_field_at(
    fields: &mut Vec<(u64, Wire)>,
    target: usize,
    seen: &mut usize,
    r: &mut Lcg,
    donor: &(u64, Wire),
) -> bool {
    for i in 0..fields.len() {
        if *seen == target {
            match r.int(0, 5) {
                0 => {
                    fields.remove(i);
                }
                1 => {
                    let copy = fields[i].clone();
                    fields.insert(i, copy);
                }
                2 => fields.insert(i, donor.clone()),
                _ => mutate_wire(&mut fields[i].1, r),
            }
            return true;
        }
        *seen += 1;
        if let Wire::Bytes(_, Some(nested)) = &mut fields[i].1
            && mutate_field_at(nested, target, seen, r, donor)
        {
            return true;
        }
    }
    false
}

fn mutate_wire(field: &mut Wire, r: &mut Lcg) {
    const EDGE_VARINTS: [u64; 10] = [0, 1, 2, 3, 7, 127, 255, 1 << 31, 1 << 32, u64::MAX];
    match field {
        Wire::Varint(v) => {
            *v = match r.int(0, 2) {
                0 => v.wrapping_add(1),
                1 => v.wrapping_sub(1),
                _ => EDGE_VARINTS[r.below(EDGE_VARINTS.len())],
            }
        }
        Wire::Fixed32(b) => {
            *b = match r.int(0, 3) {
                0 => f32::NAN.to_le_bytes(),
                1 => f32::INFINITY.to_le_bytes(),
                2 => 3e38f32.to_le_bytes(),
                _ => (-f32::from_le_bytes(*b)).to_le_bytes(),
            }
        }
        Wire::Fixed64(b) => *b = f64::NAN.to_le_bytes(),
        Wire::Bytes(bytes, nested) => {
            // A nested message mutated as bytes is re-serialized from them.
            *nested = None;
            *bytes = mutate_bytes(bytes, r);
        }
    }
}

/// Byte-level mutations: flips, edge bytes, insertions, deletions, truncation.
pub fn mutate_bytes(bytes: &[u8], r: &mut Lcg) -> Vec<u8> {
    let mut out = bytes.to_vec();
    if out.is_empty() {
        out.push(r.int(0, 255) as u8);
        return out;
    }
    let at = r.below(out.len());
    match r.int(0, 5) {
        0 => out[at] ^= 1 << r.int(0, 7),
        1 => out[at] = [0, 0xFF, 0x7F, 0x80, b'-', b'9'][r.below(6)],
        2 => out.insert(at, r.int(0, 255) as u8),
        3 => {
            out.remove(at);
        }
        4 => out.truncate(at),
        _ => {
            let len = r.int(1, 8) as usize;
            let chunk: Vec<u8> = out[at..(at + len).min(out.len())].to_vec();
            let to = r.below(out.len());
            out.splice(to..to, chunk);
        }
    }
    out
}
