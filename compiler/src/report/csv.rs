//! Rows as CSV (RFC 4180): one header row of the rows' JSON key names, nested objects flattened
//! as `outer.inner`, number arrays (shapes, tiles) as `96x160x1`, absent values empty.

use std::fmt;

use serde::Serialize;
use serde::de::{Deserialize, Deserializer, MapAccess, SeqAccess, Visitor};

use crate::error::{CompileError, Result};

/// A JSON value whose objects keep their keys in the order they were written (serde_json's own
/// `Value` sorts them), so the columns follow the struct's field order.
enum Value {
    Scalar(String),
    Array(Vec<Value>),
    Object(Vec<(String, Value)>),
}

impl<'de> Deserialize<'de> for Value {
    fn deserialize<D: Deserializer<'de>>(d: D) -> std::result::Result<Value, D::Error> {
        d.deserialize_any(ValueVisitor)
    }
}

struct ValueVisitor;

impl<'de> Visitor<'de> for ValueVisitor {
    type Value = Value;

    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("a JSON value")
    }
    fn visit_unit<E>(self) -> std::result::Result<Value, E> {
        Ok(Value::Scalar(String::new()))
    }
    fn visit_bool<E>(self, v: bool) -> std::result::Result<Value, E> {
        Ok(Value::Scalar(v.to_string()))
    }
    fn visit_i64<E>(self, v: i64) -> std::result::Result<Value, E> {
        Ok(Value::Scalar(v.to_string()))
    }
    fn visit_u64<E>(self, v: u64) -> std::result::Result<Value, E> {
        Ok(Value::Scalar(v.to_string()))
    }
    fn visit_f64<E>(self, v: f64) -> std::result::Result<Value, E> {
        // As serde_json writes it, so CSV and JSON show the same digits.
        Ok(Value::Scalar(serde_json::Number::from_f64(v).map_or(String::new(), |n| n.to_string())))
    }
    fn visit_str<E>(self, v: &str) -> std::result::Result<Value, E> {
        Ok(Value::Scalar(v.to_string()))
    }
    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> std::result::Result<Value, A::Error> {
        let mut items = Vec::new();
        while let Some(v) = seq.next_element()? {
            items.push(v);
        }
        Ok(Value::Array(items))
    }
    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> std::result::Result<Value, A::Error> {
        let mut entries = Vec::new();
        while let Some((k, v)) = map.next_entry::<String, Value>()? {
            entries.push((k, v));
        }
        Ok(Value::Object(entries))
    }
}

/// One row's cells: (column, text).
type Cells = Vec<(String, String)>;

/// `rows` as CSV text, the columns in the order the first row that has them names them.
pub fn to_csv<T: Serialize>(rows: &[T]) -> Result<String> {
    let flat = rows.iter().map(cells_of).collect::<Result<Vec<Cells>>>()?;
    Ok(write_table(&flat))
}

/// The report's layers as CSV, then a `total` row with the whole model's figures — the only
/// row that has them (the L2 code reserve, the peak L2, the frame's cycles, time and energy).
pub fn report_csv(r: &super::Report) -> Result<String> {
    let mut flat = r.layers.iter().map(cells_of).collect::<Result<Vec<Cells>>>()?;
    // The code reserve is the model's, not a layer's: it is shown once, in the total row.
    for cells in &mut flat {
        for (k, v) in cells.iter_mut() {
            if k == "l2_bytes.code" {
                v.clear();
            }
        }
    }
    flat.push(total_row(r));
    Ok(write_table(&flat))
}

fn total_row(r: &super::Report) -> Cells {
    let sum = |f: &dyn Fn(&super::LayerRow) -> u64| r.layers.iter().map(f).sum::<u64>().to_string();
    let deployed = |f: &dyn Fn(&super::DeployRow) -> u64| {
        r.layers.iter().filter_map(|l| l.deploy.as_ref()).map(f).sum::<u64>().to_string()
    };
    let number = |x: f64| serde_json::Number::from_f64(x).map_or(String::new(), |n| n.to_string());
    let t = &r.totals.model;
    let mut cells: Cells = vec![
        ("name".into(), "total".into()),
        ("macs".into(), t.macs.to_string()),
        ("params".into(), t.params.to_string()),
        ("activation_bytes".into(), sum(&|l| l.activation_bytes)),
        ("requant_bytes".into(), sum(&|l| l.requant_bytes)),
    ];
    if let Some(d) = &r.totals.deploy {
        cells.extend([
            ("tiles".into(), d.l1_tiles.to_string()),
            ("l1_bytes".into(), d.l1.used.to_string()),
            ("l2_bytes.code".into(), d.code_reserve_bytes.to_string()),
            ("l2_bytes.total".into(), d.peak_l2_bytes.to_string()),
            ("l3_bytes".into(), d.l3.used.to_string()),
            ("dma_in_bytes".into(), deployed(&|l| l.dma_in_bytes)),
            ("dma_out_bytes".into(), deployed(&|l| l.dma_out_bytes)),
            ("udma_bytes".into(), d.l3_traffic_bytes.to_string()),
            ("cycles".into(), d.cycles.to_string()),
            ("latency_ms".into(), number(d.latency_ms)),
            ("mac_per_cycle".into(), number(if d.cycles > 0 { t.macs as f64 / d.cycles as f64 } else { 0.0 })),
            ("frame_percent".into(), "100".into()),
            ("compute_cycles".into(), deployed(&|l| l.compute_cycles)),
            ("dma_wait_cycles".into(), deployed(&|l| l.dma_wait_cycles)),
            ("udma_wait_cycles".into(), deployed(&|l| l.udma_wait_cycles)),
            ("energy_uj".into(), number(d.energy_mj * 1000.0)),
        ]);
    }
    cells
}

fn cells_of<T: Serialize>(row: &T) -> Result<Cells> {
    let err = |e: serde_json::Error| CompileError::Onnx(format!("cannot serialise a row: {e}"));
    let text = serde_json::to_string(row).map_err(err)?;
    let v: Value = serde_json::from_str(&text).map_err(err)?;
    let mut cells = Vec::new();
    flatten("", &v, &mut cells);
    Ok(cells)
}

/// Rows of cells as CSV, the columns in the order the first row that has them names them.
fn write_table(flat: &[Cells]) -> String {
    let mut columns: Vec<String> = Vec::new();
    for cells in flat {
        for (k, _) in cells {
            if !columns.contains(k) {
                columns.push(k.clone());
            }
        }
    }
    let mut out = String::new();
    line(&columns, &mut out);
    for cells in flat {
        let row: Vec<String> = columns
            .iter()
            .map(|c| cells.iter().find(|(k, _)| k == c).map_or(String::new(), |(_, v)| v.clone()))
            .collect();
        line(&row, &mut out);
    }
    out
}

fn flatten(prefix: &str, v: &Value, out: &mut Vec<(String, String)>) {
    match v {
        Value::Object(m) => {
            for (k, x) in m {
                let key = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
                flatten(&key, x, out);
            }
        }
        Value::Array(a) => {
            // Shapes as `HxWxC`; lists of names (a layer's producers) separated by `;`.
            let parts: Vec<String> = a.iter().map(scalar).collect();
            let numbers = parts.iter().all(|p| p.parse::<f64>().is_ok());
            out.push((prefix.to_string(), parts.join(if numbers { "x" } else { ";" })));
        }
        Value::Scalar(s) => out.push((prefix.to_string(), s.clone())),
    }
}

/// An array element: scalars as they are, nested structures as compact JSON-like text.
fn scalar(v: &Value) -> String {
    match v {
        Value::Scalar(s) => s.clone(),
        Value::Array(a) => format!("[{}]", a.iter().map(scalar).collect::<Vec<_>>().join(" ")),
        Value::Object(m) => {
            format!("{{{}}}", m.iter().map(|(k, v)| format!("{k}: {}", scalar(v))).collect::<Vec<_>>().join(" "))
        }
    }
}

fn line(cells: &[String], out: &mut String) {
    let quoted: Vec<String> = cells
        .iter()
        .map(|c| if c.contains([',', '"', '\n', '\r']) { format!("\"{}\"", c.replace('"', "\"\"")) } else { c.clone() })
        .collect();
    out.push_str(&quoted.join(","));
    out.push_str("\r\n");
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Serialize)]
    struct Inner {
        a: u32,
        b: &'static str,
    }

    #[derive(Serialize)]
    struct Row {
        name: &'static str,
        shape: Vec<u32>,
        inner: Inner,
        #[serde(skip_serializing_if = "Option::is_none")]
        extra: Option<f64>,
    }

    #[test]
    fn flattens_quotes_and_fills_missing_columns() {
        let rows = [
            Row { name: "conv", shape: vec![96, 160, 1], inner: Inner { a: 1, b: "x,y" }, extra: None },
            Row { name: "fc \"1\"", shape: vec![4], inner: Inner { a: 2, b: "z" }, extra: Some(0.5) },
        ];
        assert_eq!(
            to_csv(&rows).unwrap(),
            "name,shape,inner.a,inner.b,extra\r\nconv,96x160x1,1,\"x,y\",\r\n\"fc \"\"1\"\"\",4,2,z,0.5\r\n"
        );
    }
}
