//! Importer of DORY weight bundles: a `manifest.json` describing a chain of fused integer
//! layers, each with a raw little-endian weight blob in DORY's L3 layout
//! (conv: int8 `[Cout][Kh][Kw][Cin]`, then int64 κ`[Cout]`, int64 λ`[Cout]`;
//! linear: int8 `[Cout][Cin]` over the HWC-flattened input, then int32 bias`[Cout]`).

use std::path::Path;

use frontnet_ir::{ConvAttrs, DType, Graph, Node, Op, PoolAttrs, Requant, Tensor};
use serde_json::Value;

use crate::error::{CompileError, Result};

struct Ctx<'a> {
    path: &'a Path,
}

impl Ctx<'_> {
    fn err(&self, message: impl Into<String>) -> CompileError {
        CompileError::Bundle { path: self.path.display().to_string(), message: message.into() }
    }

    fn field<'v>(&self, v: &'v Value, at: &str, key: &str) -> Result<&'v Value> {
        v.get(key).ok_or_else(|| self.err(format!("{at}: missing field '{key}'")))
    }

    fn usize(&self, v: &Value, at: &str, key: &str) -> Result<usize> {
        self.field(v, at, key)?
            .as_u64()
            .map(|x| x as usize)
            .ok_or_else(|| self.err(format!("{at}: field '{key}' must be a non-negative integer")))
    }

    fn str<'v>(&self, v: &'v Value, at: &str, key: &str) -> Result<&'v str> {
        self.field(v, at, key)?.as_str().ok_or_else(|| self.err(format!("{at}: field '{key}' must be a string")))
    }

    fn dims(&self, v: &Value, at: &str, key: &str) -> Result<Vec<usize>> {
        let arr = self
            .field(v, at, key)?
            .as_array()
            .ok_or_else(|| self.err(format!("{at}: field '{key}' must be an array")))?;
        arr.iter()
            .map(|x| {
                x.as_u64()
                    .map(|d| d as usize)
                    .filter(|&d| d > 0)
                    .ok_or_else(|| self.err(format!("{at}: '{key}' entries must be positive integers")))
            })
            .collect()
    }

    fn blob(&self, layer: &Value, at: &str, expected_len: usize) -> Result<Vec<u8>> {
        let rel = self.str(layer, at, "weights")?;
        let file = self.path.parent().unwrap_or(Path::new(".")).join(rel);
        // No more than the layer needs (and a byte to tell a longer file), from a regular file.
        let bytes = frontnet_runtime_host::files::read_regular(&file, expected_len as u64 + 1)
            .map_err(|e| self.err(format!("{at}: weights '{}': {e}", file.display())))?;
        if bytes.len() != expected_len {
            return Err(self.err(format!(
                "{at}: weights '{rel}' have {} bytes, the layer's shape needs {expected_len}",
                bytes.len()
            )));
        }
        if let Some(sum) = layer.get("weights_byte_sum").and_then(Value::as_u64) {
            let actual = bytes.iter().map(|&b| b as u64).sum::<u64>();
            if actual != sum {
                return Err(self.err(format!(
                    "{at}: weights '{rel}' byte sum is {actual}, the manifest says {sum} (corrupt or wrong file)"
                )));
            }
        }
        Ok(bytes)
    }
}

fn le_i64(b: &[u8]) -> i64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(b);
    i64::from_le_bytes(a)
}

fn le_i32(b: &[u8]) -> i64 {
    i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as i64
}

/// The graph of the bundle whose manifest at `path` reads `text`, named `name`.
pub fn import_dory_bundle(path: &Path, text: &str, name: String) -> Result<Graph> {
    let cx = Ctx { path };
    let m: Value = serde_json::from_str(text).map_err(|e| cx.err(format!("invalid JSON: {e}")))?;
    let input = cx.field(&m, "manifest", "input")?;
    let in_shape = cx.dims(input, "input", "shape_hwc")?;
    if in_shape.len() != 3 {
        return Err(cx.err(format!("input: shape_hwc {in_shape:?} must be [H, W, C]")));
    }
    let mut g = Graph { name, ..Default::default() };
    g.metadata.insert("importer".into(), "dory-bundle".into());
    g.add_tensor(Tensor::activation("input", DType::U8, in_shape.clone()));
    g.inputs.push("input".into());
    let layers = cx.field(&m, "manifest", "layers")?.as_array().ok_or_else(|| cx.err("'layers' must be an array"))?;
    let mut prev = "input".to_string();
    let mut prev_shape = in_shape;
    for (li, layer) in layers.iter().enumerate() {
        let at_owned = format!("layer #{li}");
        let name = layer.get("name").and_then(Value::as_str).unwrap_or(&at_owned).to_string();
        let at = format!("layer '{name}'");
        let in_hwc = cx.dims(layer, &at, "in_hwc")?;
        if in_hwc != prev_shape {
            return Err(cx.err(format!("{at}: in_hwc {in_hwc:?} does not match the previous output {prev_shape:?}")));
        }
        let op_kind = cx.str(layer, &at, "op")?;
        let (op, inputs) = match op_kind {
            "conv_bn_relu" => {
                let out = cx.dims(layer, &at, "out_hwc")?;
                let (k, s, p) =
                    (cx.usize(layer, &at, "kernel")?, cx.usize(layer, &at, "stride")?, cx.usize(layer, &at, "pad")?);
                let (cin, cout) =
                    (in_hwc[2], *out.get(2).ok_or_else(|| cx.err(format!("{at}: out_hwc must be [H, W, C]")))?);
                let shift = cx.usize(layer, &at, "out_shift")? as u32;
                let nw = cout * k * k * cin;
                let bytes = cx.blob(layer, &at, nw + 16 * cout)?;
                let w: Vec<i64> = bytes[..nw].iter().map(|&b| b as i8 as i64).collect();
                let kappa: Vec<i64> = bytes[nw..nw + 8 * cout].chunks_exact(8).map(le_i64).collect();
                let lambda: Vec<i64> = bytes[nw + 8 * cout..].chunks_exact(8).map(le_i64).collect();
                let names = [format!("{name}.weight"), format!("{name}.kappa"), format!("{name}.lambda")];
                g.add_tensor(Tensor::constant_int(&names[0], DType::I8, vec![cout, k, k, cin], w));
                g.add_tensor(Tensor::constant_int(&names[1], DType::I64, vec![cout], kappa));
                g.add_tensor(Tensor::constant_int(&names[2], DType::I64, vec![cout], lambda));
                let conv = ConvAttrs { kernel: [k, k], stride: [s, s], pads: [p; 4], dilation: [1, 1], group: 1 };
                let op = Op::QConv { conv, requant: Requant { shift, min: 0, max: 255 } };
                (op, vec![prev.clone(), names[0].clone(), names[1].clone(), names[2].clone()])
            }
            "maxpool" | "avgpool" => {
                let (k, s, p) =
                    (cx.usize(layer, &at, "kernel")?, cx.usize(layer, &at, "stride")?, cx.usize(layer, &at, "pad")?);
                let pool = PoolAttrs { kernel: [k, k], stride: [s, s], pads: [p; 4] };
                let op = if op_kind == "maxpool" {
                    Op::MaxPool(pool)
                } else {
                    Op::QAvgPool {
                        pool,
                        count_include_pad: false,
                        mul: 1,
                        add: 0,
                        requant: Requant { shift: 0, min: 0, max: 255 },
                    }
                };
                (op, vec![prev.clone()])
            }
            "linear_i32" => {
                let outs = cx.dims(layer, &at, "out")?.iter().product::<usize>();
                let ins: usize = in_hwc.iter().product();
                let bytes = cx.blob(layer, &at, outs * ins + 4 * outs)?;
                let w: Vec<i64> = bytes[..outs * ins].iter().map(|&b| b as i8 as i64).collect();
                let bias: Vec<i64> = bytes[outs * ins..].chunks_exact(4).map(le_i32).collect();
                let names = [format!("{name}.weight"), format!("{name}.bias")];
                g.add_tensor(Tensor::constant_int(&names[0], DType::I8, vec![outs, ins], w));
                g.add_tensor(Tensor::constant_int(&names[1], DType::I32, vec![outs], bias));
                (Op::QLinear { requant: None }, vec![prev.clone(), names[0].clone(), names[1].clone()])
            }
            other => {
                return Err(
                    cx.err(format!("{at}: op '{other}' is not supported (conv_bn_relu, maxpool, avgpool, linear_i32)"))
                );
            }
        };
        let node = Node { name: name.clone(), op, inputs, outputs: vec![name.clone()] };
        let (dtype, shape) = frontnet_ir::shape::infer_node(&g, &node)
            .map_err(|e| cx.err(format!("{at}: {e}")))?
            .into_iter()
            .next()
            .ok_or_else(|| cx.err(format!("{at}: no output")))?;
        if layer.get("out_hwc").is_some() {
            let declared = cx.dims(layer, &at, "out_hwc")?;
            if declared != shape {
                return Err(cx.err(format!("{at}: out_hwc {declared:?} but the layer computes {shape:?}")));
            }
        }
        g.add_tensor(Tensor::activation(&name, dtype, shape.clone()));
        g.nodes.push(node);
        prev = name;
        prev_shape = shape;
    }
    if g.nodes.is_empty() {
        return Err(cx.err("'layers' is empty"));
    }
    let scale: Vec<f32> = match m.get("output_dequant_eps").and_then(Value::as_array) {
        Some(v) => v
            .iter()
            .map(|x| x.as_f64().map(|f| f as f32).ok_or_else(|| cx.err("output_dequant_eps must hold numbers")))
            .collect::<Result<_>>()?,
        None => vec![1.0],
    };
    let out = format!("{prev}_dequantized");
    let node = Node {
        name: "dequantize".into(),
        op: Op::Dequantize { scale, offset: vec![0.0] },
        inputs: vec![prev.clone()],
        outputs: vec![out.clone()],
    };
    g.add_tensor(Tensor::activation(&out, DType::F32, prev_shape));
    g.nodes.push(node);
    g.outputs.push(out);
    frontnet_ir::validate::validate(&g).map_err(|e| cx.err(e.to_string()))?;
    Ok(g)
}
