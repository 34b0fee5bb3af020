//! Measured cycles joined to the report by layer name: the JSON the emitted GAP8 main prints
//! (on GVSoC or the board: `"layers": [{"name", "cycles", ...}]`, `"network_cycles"`), beside
//! the estimate, with the estimate's error.

use serde::Serialize;

use super::Report;
use crate::error::{CompileError, Result};

/// One layer's measured cycles and the estimate's error against them, % (estimate − measured).
#[derive(Clone, Debug, Serialize)]
pub struct MeasuredLayer {
    pub name: String,
    pub estimated_cycles: u64,
    pub measured_cycles: Option<u64>,
    pub error_percent: Option<f64>,
}

/// The measurement a report was joined with.
#[derive(Clone, Debug, Serialize)]
pub struct Measured {
    /// The file the cycles came from.
    pub source: String,
    pub layers: Vec<MeasuredLayer>,
    /// The frame's network cycles as measured (`network_cycles`, else the layers' sum) and the
    /// estimate's error against them.
    pub cycles: u64,
    pub estimated_cycles: u64,
    pub error_percent: Option<f64>,
}

fn error_percent(estimated: u64, measured: u64) -> Option<f64> {
    (measured > 0).then(|| 100.0 * (estimated as f64 - measured as f64) / measured as f64)
}

/// Joins `text` (the result JSON from `source`) to the report's layers by name. A layer the
/// report does not have is an error naming it (a result of another model or plan); a report
/// layer the file lacks keeps its estimate alone.
pub fn join(r: &mut Report, source: &str, text: &str) -> Result<()> {
    let bad = |m: String| CompileError::file(source, m);
    let v: serde_json::Value = serde_json::from_str(text).map_err(|e| bad(format!("not JSON: {e}")))?;
    let layers = v.get("layers").and_then(|l| l.as_array()).ok_or_else(|| {
        bad("no \"layers\" array: expected the emitted main's result JSON ({\"layers\": [{\"name\", \"cycles\"}, ...]})".into())
    })?;
    let mut measured: Vec<(String, u64)> = Vec::with_capacity(layers.len());
    for (i, l) in layers.iter().enumerate() {
        let name =
            l.get("name").and_then(|n| n.as_str()).ok_or_else(|| bad(format!("layers[{i}]: no \"name\" string")))?;
        let cycles = l
            .get("cycles")
            .and_then(|c| c.as_u64())
            .ok_or_else(|| bad(format!("layers[{i}] '{name}': no \"cycles\" count")))?;
        if !r.layers.iter().any(|row| row.name == name) {
            let known: Vec<&str> = r.layers.iter().map(|row| row.name.as_str()).collect();
            return Err(bad(format!(
                "layers[{i}] '{name}' is not a layer of this deployment (its layers: {}): a result of another model or plan?",
                known.join(", ")
            )));
        }
        if measured.iter().any(|(n, _)| n == name) {
            return Err(bad(format!("layers[{i}] '{name}' is measured twice")));
        }
        measured.push((name.to_string(), cycles));
    }
    let Some(totals) = &r.totals.deploy else {
        return Err(bad("the model is not deployed (a float model): there are no estimated cycles to join".into()));
    };
    let mut rows = Vec::with_capacity(r.layers.len());
    for l in &r.layers {
        let estimated = l.deploy.as_ref().map_or(0, |d| d.cycles);
        let m = measured.iter().find(|(n, _)| *n == l.name).map(|&(_, c)| c);
        rows.push(MeasuredLayer {
            name: l.name.clone(),
            estimated_cycles: estimated,
            measured_cycles: m,
            error_percent: m.and_then(|m| error_percent(estimated, m)),
        });
    }
    let cycles = match v.get("network_cycles") {
        None => measured.iter().map(|(_, c)| c).sum(),
        Some(c) => c.as_u64().ok_or_else(|| bad("\"network_cycles\" is not a count".into()))?,
    };
    let missing: Vec<&str> = rows.iter().filter(|l| l.measured_cycles.is_none()).map(|l| l.name.as_str()).collect();
    if !missing.is_empty() {
        r.notes.push(format!("not in {source}, estimated only: {}", missing.join(", ")));
    }
    r.measured = Some(Measured {
        source: source.to_string(),
        layers: rows,
        cycles,
        estimated_cycles: totals.cycles,
        error_percent: error_percent(totals.cycles, cycles),
    });
    Ok(())
}
