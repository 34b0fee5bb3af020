//! Fitting the power model's coefficients to measured operating points with least squares
//! (Householder QR). The cycle estimate gives each point's share of busy and waiting cluster time;
//! the measurements give powers and energies. Residuals are reported per measurement, and the
//! cycle estimate's frame times against the measured ones.

use std::path::Path;

use serde::Deserialize;

use crate::cost::estimate::estimate;
use crate::cost::operating_point::operating_point;
use crate::error::{CompileError, Result};
use crate::front::{ImportOptions, load_model};
use crate::target::Target;
use crate::tiler::{PlanOptions, Policy};

/// The built-in GAP8 calibration points.
pub const GAP8_CALIBRATION: &str = include_str!("../../targets/gap8-calibration.json");

#[derive(Deserialize)]
struct Calibration {
    points: Vec<Point>,
}

#[derive(Deserialize, Clone)]
struct Point {
    model: String,
    fc_mhz: f64,
    cl_mhz: f64,
    fps: Option<f64>,
    total_mw: Option<f64>,
    fc_mw: Option<f64>,
    fc_uj: Option<f64>,
    cl_uj: Option<f64>,
    what: String,
}

/// One measured quantity and what the fitted model predicts for it.
#[derive(Clone, Debug)]
pub struct Residual {
    pub what: String,
    pub measured: f64,
    pub predicted: f64,
}

impl Residual {
    pub fn relative(&self) -> f64 {
        (self.predicted - self.measured) / self.measured
    }
}

#[derive(Clone, Debug)]
pub struct FitResult {
    /// mW/(MHz·V²) and mW at 1 V: FC switching, FC leakage, cluster switching, cluster leakage.
    pub fc_dynamic: f64,
    pub fc_leakage: f64,
    pub cl_dynamic: f64,
    pub cl_leakage: f64,
    pub power: Vec<Residual>,
    /// Frame time (ms) measured against the cycle estimate's.
    pub timing: Vec<Residual>,
}

/// Fits the power coefficients of `target` to the calibration points, planning each model of
/// `examples/<model>/model.json` with `--policy dory`.
pub fn fit_power(target: &Target, calibration: &str, examples: &Path) -> Result<FitResult> {
    let cal: Calibration = serde_json::from_str(calibration)
        .map_err(|e| CompileError::file("calibration", format!("invalid JSON: {e}")))?;
    let gamma = target.figures.leakage_voltage_exponent;
    let rho = target.figures.cl_idle_dynamic_fraction;
    let mut rows: Vec<([f64; 4], f64, String)> = Vec::new();
    let mut timing = Vec::new();
    let mut contexts = Vec::new();
    for p in &cal.points {
        let path = examples.join(&p.model).join("model.json");
        let graph = load_model(&path, &ImportOptions::default())?;
        let opts = PlanOptions { policy: Policy::Dory, ..Default::default() };
        let plan = crate::compile::compile(
            &graph,
            target,
            &opts,
            Some(&frontnet_backends::c::CBackend::default()),
            Default::default(),
        )?;
        let op = operating_point(target, p.fc_mhz, p.cl_mhz)?;
        let est = estimate(&plan, &op)?;
        let busy: f64 = est.layers.iter().map(|l| l.timeline.compute_cycles).sum::<f64>() / est.cycles.max(1.0);
        let busy = busy.min(1.0);
        let v = op.vdd_mv as f64 / 1000.0;
        let (vg, v2) = (v.powf(gamma), v * v);
        let fc_row = [p.fc_mhz * v2, vg, 0.0, 0.0];
        let cl_row = [0.0, 0.0, p.cl_mhz * v2 * (busy + rho * (1.0 - busy)), vg];
        let at = format!("{} at FC {}/CL {} MHz", p.model, p.fc_mhz, p.cl_mhz);
        // The measured frame time, where the point gives one.
        let t_ms = p.fps.map(|f| 1000.0 / f).or(match (p.fc_uj, p.fc_mw) {
            (Some(e), Some(w)) => Some(e / w),
            _ => None,
        });
        if let Some(t) = t_ms {
            timing.push(Residual { what: format!("{at}: frame time ms"), measured: t, predicted: est.latency_ms });
        }
        if let Some(total) = p.total_mw {
            let r: [f64; 4] = std::array::from_fn(|k| fc_row[k] + cl_row[k]);
            rows.push((r, total, format!("{at}: total power mW")));
        }
        if let Some(w) = p.fc_mw {
            rows.push((fc_row, w, format!("{at}: FC power mW")));
        }
        if let (Some(e), Some(t)) = (p.cl_uj, t_ms) {
            rows.push((cl_row, e / t, format!("{at}: cluster power mW ({e} µJ over {t:.2} ms)")));
        }
        contexts.push(p.what.clone());
    }
    if rows.len() < 4 {
        return Err(CompileError::file(
            "calibration",
            format!("{} measurements cannot fix 4 coefficients", rows.len()),
        ));
    }
    // Relative residuals: every measurement weighs the same whatever its size.
    // Powers cannot be negative: solve, and while a coefficient comes out negative pin the most
    // negative one at zero and solve for the rest (an active-set non-negative least squares).
    let mut free: Vec<usize> = (0..4).collect();
    let mut c = [0.0f64; 4];
    while !free.is_empty() {
        let x = super::lstsq::solve(rows.len(), free.len(), |i, j| rows[i].0[free[j]] / rows[i].1, |_| 1.0);
        c = [0.0; 4];
        for (j, &k) in free.iter().enumerate() {
            c[k] = x[j];
        }
        match free.iter().copied().filter(|&k| c[k] < 0.0).min_by(|&p, &q| c[p].total_cmp(&c[q])) {
            Some(k) => {
                free.retain(|&f| f != k);
                c[k] = 0.0;
            }
            None => break,
        }
    }
    let power = rows
        .iter()
        .map(|(r, m, what)| Residual { what: what.clone(), measured: *m, predicted: (0..4).map(|j| r[j] * c[j]).sum() })
        .collect();
    Ok(FitResult { fc_dynamic: c[0], fc_leakage: c[1], cl_dynamic: c[2], cl_leakage: c[3], power, timing })
}

/// The target file text with the fitted coefficients written in (each with its provenance).
pub fn with_coefficients(target_json: &str, fit: &FitResult) -> Result<String> {
    let source = "fitted by `frontnet-compile fit-power` (least squares, relative residuals) to compiler/targets/gap8-calibration.json under --policy dory; see docs/cost-model.md";
    edit_parameters(target_json, |params| {
        for (key, value, unit) in [
            ("fc_dynamic_mw_per_mhz_v2", fit.fc_dynamic, "mW/(MHz*V^2)"),
            ("fc_leakage_mw_at_1v", fit.fc_leakage, "mW at 1 V, scaled by V^leakage_voltage_exponent"),
            ("cl_dynamic_mw_per_mhz_v2", fit.cl_dynamic, "mW/(MHz*V^2)"),
            ("cl_leakage_mw_at_1v", fit.cl_leakage, "mW at 1 V, scaled by V^leakage_voltage_exponent"),
        ] {
            let rounded = (value * 1e6).round() / 1e6;
            params.insert(key.into(), serde_json::json!({"value": rounded, "unit": unit, "source": source}));
        }
        Ok(())
    })
}

/// A target file's text with its `parameters` object changed by `edit`, pretty-printed.
pub(crate) fn edit_parameters(
    target_json: &str,
    edit: impl FnOnce(&mut serde_json::Map<String, serde_json::Value>) -> Result<()>,
) -> Result<String> {
    let mut v: serde_json::Value =
        serde_json::from_str(target_json).map_err(|e| CompileError::file("target", e.to_string()))?;
    let params = v
        .get_mut("parameters")
        .and_then(|p| p.as_object_mut())
        .ok_or_else(|| CompileError::file("target", "no parameters"))?;
    edit(params)?;
    let mut text = serde_json::to_string_pretty(&v).map_err(|e| CompileError::file("target", e.to_string()))?;
    text.push('\n');
    Ok(text)
}
