//! Fitting the cycle model to cycles measured on the GAP8 simulator (GVSoC): per layer, the
//! counts the kernels' loops run ([`KERNEL_TERMS`]) and the DMA calls made, against the
//! measured cycles less the DMA waits the event simulation predicts, by least squares on
//! relative residuals (Householder QR). The waits depend on the compute time, so the fit alternates
//! between the two until it settles. `network_run`'s own cycles (the frame in and the result
//! out) are fitted from the frames' totals.
//!
//! Each measured run records the coefficients its plan was made with (`planned_with`): the fit
//! re-plans with those, so it sees the very tiles, cores and transfers that were measured.

use std::path::Path;

use frontnet_ir::plan::{Engine, Step};
use serde::Deserialize;

use crate::cost::fit::Residual;
use crate::cost::operating_point::operating_point;
use crate::cost::{CostParams, KERNEL_TERMS, Simulator, TERMS, kernel_features, kernel_shape};
use crate::error::{CompileError, Result};
use crate::front::{ImportOptions, load_model};
use crate::target::Target;
use crate::tiler::{PlanOptions, Policy};

/// The built-in GVSoC measurements of the GAP8 target.
pub const GAP8_GVSOC_CYCLES: &str = include_str!("../../targets/gap8-gvsoc-cycles.json");

/// How many parameters the fit sets: the kernel terms, then the DMA calls' core time.
const N_FITTED: usize = TERMS + 2;
/// Where the DMA starts' and waits' counts sit among a layer's features.
const DMA_START: usize = TERMS;
const DMA_WAIT: usize = TERMS + 1;

/// The fitted parameters: the kernel terms, then the DMA calls' core time.
pub const FITTED: [&str; N_FITTED] = {
    let mut all = ["cluster_dma_start_sw_cycles"; N_FITTED];
    let mut i = 0;
    while i < KERNEL_TERMS.len() {
        all[i] = KERNEL_TERMS[i];
        i += 1;
    }
    all[DMA_WAIT] = "cluster_dma_wait_sw_cycles";
    all
};

#[derive(Deserialize)]
struct Measurements {
    /// Clocks the measurements ran at, MHz.
    fc_mhz: f64,
    cl_mhz: f64,
    runs: Vec<Run>,
}

#[derive(Deserialize, Clone)]
pub struct Run {
    /// The model, relative to the project root.
    pub model: String,
    /// "default" or "dory".
    pub policy: String,
    #[serde(default)]
    pub l1_budget: Option<u32>,
    /// The L2 budget the emitted plan had (with `-o` the compiler re-plans with the measured
    /// code reserve, so this is not always the default's).
    #[serde(default)]
    pub l2_budget: Option<u32>,
    /// The [`FITTED`] parameters the measured plan was made with.
    pub planned_with: std::collections::BTreeMap<String, f64>,
    /// `network_cycles` of the emitted GAP8 main (the run less the checksums; built without them).
    pub network_cycles: f64,
    pub layers: Vec<MeasuredLayer>,
}

#[derive(Deserialize, Clone)]
pub struct MeasuredLayer {
    pub name: String,
    pub cycles: f64,
}

impl Run {
    pub fn label(&self) -> String {
        let l1 = self.l1_budget.map(|b| format!(" L1 {b}")).unwrap_or_default();
        format!("{} {}{l1}", self.model, self.policy)
    }

    fn options(&self) -> Result<PlanOptions> {
        let policy = match self.policy.as_str() {
            "default" => Policy::Default,
            "dory" => Policy::Dory,
            other => return Err(CompileError::file("measurements", format!("unknown policy '{other}'"))),
        };
        Ok(PlanOptions { policy, l1_budget: self.l1_budget, l2_budget: self.l2_budget, ..Default::default() })
    }
}

#[derive(Clone, Debug)]
pub struct CycleFit {
    /// Values in [`FITTED`] order, then `udma_setup_fc_cycles`, `frame_cycles`,
    /// `frame_cycles_per_io_byte`.
    pub values: Vec<(String, f64)>,
    /// Per measured layer and per frame: cycles measured and estimated.
    pub layers: Vec<Residual>,
    pub frames: Vec<Residual>,
}

/// One measured run, planned as it was measured.
struct Planned {
    run: Run,
    plan: frontnet_ir::plan::DeployPlan,
    io_bytes: u64,
}

fn plan_runs(target: &Target, text: &str, root: &Path) -> Result<(Vec<Planned>, f64, f64)> {
    let m: Measurements = serde_json::from_str(text)
        .map_err(|e| CompileError::file("cycle measurements", format!("invalid JSON: {e}")))?;
    let mut planned = Vec::new();
    for run in m.runs {
        let graph = load_model(&root.join(&run.model), &ImportOptions::default())?;
        let with = target.with_values(run.planned_with.iter().map(|(k, v)| (k.as_str(), *v)))?;
        let plan = crate::compile::compile(
            &graph,
            &with,
            &run.options()?,
            Some(&frontnet_backends::c::CBackend::default()),
            Default::default(),
        )?;
        if plan.layers.len() != run.layers.len() {
            return Err(CompileError::file(
                "cycle measurements",
                format!("{}: {} layers measured, the plan has {}", run.label(), run.layers.len(), plan.layers.len()),
            ));
        }
        let io_bytes = crate::cost::estimate::frame_io_bytes(&plan);
        planned.push(Planned { run, plan, io_bytes });
    }
    Ok((planned, m.fc_mhz, m.cl_mhz))
}

/// The model path of the measurements' first run (relative to the folder they were made in).
pub fn first_model(text: &str) -> Result<String> {
    let m: Measurements = serde_json::from_str(text)
        .map_err(|e| CompileError::file("cycle measurements", format!("invalid JSON: {e}")))?;
    m.runs.first().map(|r| r.model.clone()).ok_or_else(|| CompileError::file("cycle measurements", "no run"))
}

/// Fits the cycle model of `target` to the measurements (`text`, models relative to `root`).
pub fn fit_cycles(target: &Target, text: &str, root: &Path) -> Result<CycleFit> {
    let (planned, fc_mhz, cl_mhz) = plan_runs(target, text, root)?;
    let op = operating_point(target, fc_mhz, cl_mhz)?;
    let base = CostParams::from_target(target)?.at(&op);
    // Per layer: the feature counts (kernel terms, DMA starts, DMA waits) and the measurement.
    let mut rows: Vec<([f64; N_FITTED], f64, usize, usize)> = Vec::new();
    for (r, p) in planned.iter().enumerate() {
        for (l, (lp, m)) in p.plan.layers.iter().zip(&p.run.layers).enumerate() {
            let shape = kernel_shape(lp);
            let mut x = [0.0; N_FITTED];
            for step in &lp.steps {
                match step {
                    Step::Kernel(call) => {
                        for (a, b) in x.iter_mut().zip(kernel_features(&shape, call)) {
                            *a += b;
                        }
                    }
                    Step::Start(t) if t.engine == Engine::ClusterDma => x[DMA_START] += 1.0,
                    Step::Wait(_) => x[DMA_WAIT] += 1.0,
                    _ => {}
                }
            }
            rows.push((x, m.cycles, r, l));
        }
    }
    // Terms no measured layer exercises keep the target's values.
    let used: Vec<usize> = (0..N_FITTED).filter(|&j| rows.iter().any(|(x, ..)| x[j] > 0.0)).collect();
    let prior: Vec<f64> = FITTED.iter().map(|k| crate::target::value(target, k)).collect::<Result<_>>()?;
    // A HyperRAM request's fixed cost (FC cycles: the FC serves the cluster's request) enters
    // only through the simulated waits, so it is chosen from a grid by the residuals.
    let mut best: Option<(f64, f64, Vec<f64>)> = None;
    for setup in UDMA_SETUP_GRID {
        let base = CostParams { udma_setup_fc_cycles: setup, ..base.clone() };
        let mut theta = prior.clone();
        for _ in 0..8 {
            // Waits as the event simulation has them with the current coefficients.
            let waits = waits_per_layer(&planned, &with_theta(&base, &theta));
            theta = solve_nonnegative(&rows, &waits, &used, &theta)?;
        }
        let params = with_theta(&base, &theta);
        let sse: f64 = layer_cycles(&planned, &params)
            .iter()
            .zip(&rows)
            .map(|(e, (_, m, ..))| ((e - m) / m.max(1.0)).powi(2))
            .sum();
        if best.as_ref().is_none_or(|(b, ..)| sse < *b) {
            best = Some((sse, setup, theta));
        }
    }
    let Some((_, udma_setup, theta)) = best else {
        return Err(CompileError::file("cycle measurements", "no fit"));
    };
    // network_run besides its layers: frames' measured totals less their measured layers.
    let frame_rows: Vec<(f64, f64)> = planned
        .iter()
        .map(|p| (p.io_bytes as f64, p.run.network_cycles - p.run.layers.iter().map(|l| l.cycles).sum::<f64>()))
        .collect();
    let (frame, per_byte) = fit_line(&frame_rows);
    let mut values: Vec<(String, f64)> = FITTED.iter().zip(&theta).map(|(k, v)| (k.to_string(), *v)).collect();
    values.push(("udma_setup_fc_cycles".into(), udma_setup));
    values.push(("frame_cycles".into(), frame));
    values.push(("frame_cycles_per_io_byte".into(), per_byte));
    let fitted = target.with_values(values.iter().map(|(k, v)| (k.as_str(), round(*v))))?;
    let (layers, frames) = residuals_with(&fitted, &planned, &op)?;
    Ok(CycleFit { values, layers, frames })
}

/// Per-layer and per-frame residuals of `target`'s estimate on the measured runs.
pub fn residuals(target: &Target, text: &str, root: &Path) -> Result<(Vec<Residual>, Vec<Residual>)> {
    let (planned, fc_mhz, cl_mhz) = plan_runs(target, text, root)?;
    let op = operating_point(target, fc_mhz, cl_mhz)?;
    residuals_with(target, &planned, &op)
}

fn residuals_with(
    target: &Target,
    planned: &[Planned],
    op: &crate::cost::operating_point::OperatingPoint,
) -> Result<(Vec<Residual>, Vec<Residual>)> {
    let (mut layers, mut frames) = (Vec::new(), Vec::new());
    for p in planned {
        let est = crate::cost::estimate::estimate_under(&p.plan, target, op)?;
        for (e, m) in est.layers.iter().zip(&p.run.layers) {
            layers.push(Residual {
                what: format!("{} {}", p.run.label(), m.name),
                measured: m.cycles,
                predicted: e.timeline.cycles,
            });
        }
        frames.push(Residual { what: p.run.label(), measured: p.run.network_cycles, predicted: est.cycles });
    }
    Ok((layers, frames))
}

fn with_theta(base: &CostParams, theta: &[f64]) -> CostParams {
    let mut p = base.clone();
    p.kernel.copy_from_slice(&theta[..TERMS]);
    p.dma_start_sw_cycles = theta[DMA_START];
    p.dma_wait_sw_cycles = theta[DMA_WAIT];
    p
}

/// The candidates for a HyperRAM request's fixed cost, FC cycles.
const UDMA_SETUP_GRID: [f64; 8] = [80.0, 250.0, 500.0, 1000.0, 2000.0, 3000.0, 4000.0, 6000.0];

/// Each layer's timeline in the event simulation with `params`.
fn timelines(planned: &[Planned], params: &CostParams) -> Vec<crate::cost::Timeline> {
    let mut out = Vec::new();
    for p in planned {
        let mut sim = Simulator::default();
        sim.run(params, &p.plan.prologue, |_| 0.0);
        for lp in &p.plan.layers {
            let shape = kernel_shape(lp);
            out.push(sim.run(params, &lp.steps, |call| crate::cost::kernel_cycles(params, &shape, call)));
        }
    }
    out
}

/// The cycles each layer waits for transfers.
fn waits_per_layer(planned: &[Planned], params: &CostParams) -> Vec<f64> {
    timelines(planned, params).iter().map(|t| t.wait_cycles).collect()
}

fn layer_cycles(planned: &[Planned], params: &CostParams) -> Vec<f64> {
    timelines(planned, params).iter().map(|t| t.cycles).collect()
}

/// Least squares on relative residuals over the `used` terms, dropping any term that comes out
/// negative and solving again (a cost is never negative). Unused terms keep `prior`.
fn solve_nonnegative(
    rows: &[([f64; N_FITTED], f64, usize, usize)],
    waits: &[f64],
    used: &[usize],
    prior: &[f64],
) -> Result<Vec<f64>> {
    let mut active: Vec<usize> = used.to_vec();
    loop {
        if active.is_empty() || rows.len() < active.len() {
            return Err(CompileError::file("cycle measurements", "too few measured layers for the fit"));
        }
        let sol = super::lstsq::solve(
            rows.len(),
            active.len(),
            |i, j| rows[i].0[active[j]] / rows[i].1.max(1.0),
            |i| (rows[i].1 - waits[i]) / rows[i].1.max(1.0),
        );
        let mut theta = prior.to_vec();
        for &j in used {
            theta[j] = 0.0;
        }
        for (k, &j) in active.iter().enumerate() {
            theta[j] = sol[k];
        }
        match active.iter().position(|&j| theta[j] < 0.0) {
            Some(k) => {
                active.remove(k);
            }
            None => return Ok(theta),
        }
    }
}

/// `y = a + b·x` by least squares (both kept non-negative).
fn fit_line(points: &[(f64, f64)]) -> (f64, f64) {
    let n = points.len() as f64;
    if n == 0.0 {
        return (0.0, 0.0);
    }
    let (sx, sy) = points.iter().fold((0.0, 0.0), |(a, b), (x, y)| (a + x, b + y));
    let (mx, my) = (sx / n, sy / n);
    let sxx: f64 = points.iter().map(|(x, _)| (x - mx) * (x - mx)).sum();
    let sxy: f64 = points.iter().map(|(x, y)| (x - mx) * (y - my)).sum();
    let b = if sxx > 0.0 { (sxy / sxx).max(0.0) } else { 0.0 };
    ((my - b * mx).max(0.0), b)
}

fn round(v: f64) -> f64 {
    (v * 1e4).round() / 1e4
}

/// The target file text with the fitted values written in (their units and sources kept).
pub fn with_values(target_json: &str, fit: &CycleFit) -> Result<String> {
    crate::cost::fit::edit_parameters(target_json, |params| {
        for (key, value) in &fit.values {
            let entry = params
                .get_mut(key)
                .and_then(|e| e.as_object_mut())
                .ok_or_else(|| CompileError::file("target", format!("no parameter '{key}'")))?;
            entry.insert("value".into(), serde_json::json!(round(*value)));
        }
        Ok(())
    })
}

/// The residual tables: every layer, every frame, and the worst of each.
pub fn render_residuals(layers: &[Residual], frames: &[Residual]) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    for (title, rows) in [("layer", layers), ("frame", frames)] {
        let _ = writeln!(s, "{:<72} {:>10} {:>10} {:>7}", title, "measured", "estimate", "error");
        for r in rows {
            let _ =
                writeln!(s, "{:<72} {:>10.0} {:>10.0} {:>6.1}%", r.what, r.measured, r.predicted, 100.0 * r.relative());
        }
        let worst = rows.iter().map(|r| r.relative().abs()).fold(0.0, f64::max);
        let mean = rows.iter().map(|r| r.relative().abs()).sum::<f64>() / rows.len().max(1) as f64;
        let _ = writeln!(s, "{title}s: mean |error| {:.1}%, worst {:.1}%\n", 100.0 * mean, 100.0 * worst);
    }
    s
}
