//! The per-layer report: shapes, MACs, parameters, activation and requantization bytes.
//!
//! `memory_bytes` is the Frontnet paper's "straightforward" footprint: the input, every conv
//! and linear weight and bias, every intermediate activation buffer and the output, one byte
//! per element. A conv's output that only feeds its own BatchNorm/ReLU epilogue is not a
//! buffer of its own (deployment fuses them), and float post-processing after `Dequantize`
//! runs on the host, so neither is counted.

use std::collections::BTreeSet;
use std::fmt::Write;

use frontnet_ir::counts::node_counts;
use frontnet_ir::{Graph, Op};
use serde::Serialize;

use crate::error::Result;

#[derive(Clone, Debug, Serialize)]
pub struct LayerRow {
    pub name: String,
    pub op: String,
    pub input_shape: Vec<usize>,
    pub output_shape: Vec<usize>,
    pub macs: u64,
    pub params: u64,
    /// Bytes of this node's output buffer as deployed (0 when fused into the next node).
    pub activation_bytes: u64,
    pub requant_bytes: u64,
}

#[derive(Clone, Debug, Serialize)]
pub struct Totals {
    pub macs: u64,
    pub params: u64,
    pub memory_bytes: u64,
    pub requant_bytes: u64,
    pub input_bytes: u64,
    pub activation_bytes: u64,
}

#[derive(Clone, Debug, Serialize)]
pub struct Report {
    pub model: String,
    pub target: String,
    pub totals: Totals,
    pub layers: Vec<LayerRow>,
}

/// Nodes whose output is not a buffer of its own: fused epilogues' producers, and everything
/// from `Dequantize` on.
fn unbuffered(graph: &Graph) -> BTreeSet<usize> {
    let consumers = graph.consumers();
    let mut skip = BTreeSet::new();
    let mut host_side: BTreeSet<&str> = BTreeSet::new();
    for (i, node) in graph.nodes.iter().enumerate() {
        let after_dequant =
            matches!(node.op, Op::Dequantize { .. }) || node.inputs.iter().any(|t| host_side.contains(t.as_str()));
        if after_dequant {
            host_side.extend(node.outputs.iter().map(String::as_str));
            skip.insert(i);
            continue;
        }
        let users = consumers.get(node.outputs[0].as_str()).map(Vec::as_slice).unwrap_or(&[]);
        let fused = matches!(users, [u] if matches!(graph.nodes[*u].op, Op::BatchNormalization { .. } | Op::Relu | Op::Clip { .. }))
            && !graph.outputs.contains(&node.outputs[0]);
        if fused || node.op.is_view() {
            skip.insert(i);
        }
    }
    skip
}

pub fn build(graph: &Graph, target: &str) -> Result<Report> {
    let skip = unbuffered(graph);
    let mut layers = Vec::new();
    let mut totals =
        Totals { macs: 0, params: 0, memory_bytes: 0, requant_bytes: 0, input_bytes: 0, activation_bytes: 0 };
    for name in &graph.inputs {
        let t = graph.tensor(name)?;
        totals.input_bytes += t.elements() as u64;
    }
    for idx in graph.topological_order()? {
        let node = &graph.nodes[idx];
        if node.op.is_view() {
            continue;
        }
        let counts = node_counts(graph, node)?;
        let x = graph.activation_inputs(node).next().map(|n| graph.tensor(n)).transpose()?;
        let out = graph.tensor(&node.outputs[0])?;
        let buffered = !skip.contains(&idx);
        let row = LayerRow {
            name: node.name.clone(),
            op: node.op.name().to_string(),
            input_shape: x.map(|t| t.shape.clone()).unwrap_or_default(),
            output_shape: out.shape.clone(),
            macs: counts.macs,
            params: counts.params,
            activation_bytes: if buffered { out.size_bytes() as u64 } else { 0 },
            requant_bytes: counts.requant_bytes,
        };
        totals.macs += row.macs;
        totals.params += row.params;
        totals.requant_bytes += row.requant_bytes;
        totals.activation_bytes += row.activation_bytes;
        if buffered {
            totals.memory_bytes += out.elements() as u64;
        }
        layers.push(row);
    }
    totals.memory_bytes += totals.input_bytes + totals.params;
    Ok(Report { model: graph.name.clone(), target: target.to_string(), totals, layers })
}

fn shape(s: &[usize]) -> String {
    s.iter().map(usize::to_string).collect::<Vec<_>>().join("x")
}

/// Three significant digits in the paper's style: 303396 → "3.03e5", 77972 → "7.80e4".
pub fn scientific(n: u64) -> String {
    if n == 0 {
        return "0".into();
    }
    let exp = (n as f64).log10().floor() as i32;
    let mantissa = n as f64 / 10f64.powi(exp);
    // Rounding can carry into the next power (9.996e4 → 10.00e4).
    if format!("{mantissa:.2}").starts_with("10") {
        format!("1.00e{}", exp + 1)
    } else {
        format!("{mantissa:.2}e{exp}")
    }
}

/// Groups digits by thousands: 14138880 → "14,138,880".
pub fn thousands(n: u64) -> String {
    let s = n.to_string();
    let mut out = String::new();
    for (i, ch) in s.chars().enumerate() {
        if i > 0 && (s.len() - i).is_multiple_of(3) {
            out.push(',');
        }
        out.push(ch);
    }
    out
}

pub fn render_text(r: &Report) -> String {
    let headers = ["layer", "op", "input (HxWxC)", "output (HxWxC)", "MACs", "params", "act bytes", "requant B"];
    let rows: Vec<[String; 8]> = r
        .layers
        .iter()
        .map(|l| {
            [
                l.name.clone(),
                l.op.clone(),
                shape(&l.input_shape),
                shape(&l.output_shape),
                thousands(l.macs),
                thousands(l.params),
                thousands(l.activation_bytes),
                thousands(l.requant_bytes),
            ]
        })
        .collect();
    let mut widths: Vec<usize> = headers.iter().map(|h| h.len()).collect();
    for row in &rows {
        for (w, cell) in widths.iter_mut().zip(row) {
            *w = (*w).max(cell.chars().count());
        }
    }
    let mut out = String::new();
    let _ = writeln!(out, "model {}  target {}", r.model, r.target);
    let line = |cells: &[String], out: &mut String| {
        let parts: Vec<String> = cells
            .iter()
            .zip(&widths)
            .enumerate()
            .map(|(i, (c, w))| if i < 4 { format!("{c:<w$}") } else { format!("{c:>w$}") })
            .collect();
        let _ = writeln!(out, "{}", parts.join("  ").trim_end());
    };
    line(&headers.map(String::from), &mut out);
    line(&widths.iter().map(|w| "-".repeat(*w)).collect::<Vec<_>>(), &mut out);
    for row in &rows {
        line(row, &mut out);
    }
    let t = &r.totals;
    let _ = writeln!(out);
    let _ = writeln!(out, "operations   {:>12} MAC  ({:.1} MMAC)", thousands(t.macs), t.macs as f64 / 1e6);
    let _ = writeln!(out, "parameters   {:>12}      ({})", thousands(t.params), scientific(t.params));
    let _ = writeln!(
        out,
        "memory       {:>12} B    ({:.0} kB: input + weights + every activation buffer, 1 byte per element)",
        thousands(t.memory_bytes),
        t.memory_bytes as f64 / 1e3
    );
    let _ = writeln!(
        out,
        "requant      {:>12} B    (batch-norm / requantization parameters, not in memory)",
        thousands(t.requant_bytes)
    );
    out
}
