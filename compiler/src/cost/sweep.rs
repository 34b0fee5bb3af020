//! The operating-point sweep: FC and cluster clocks in steps over their ranges, the lowest VDD
//! for each pair, and frame rate, power and energy per frame at each (the paper's heat map).

use std::fmt::Write;

use frontnet_ir::plan::DeployPlan;
use serde::Serialize;

use crate::cost::estimate::estimate;
use crate::cost::operating_point::{max_mhz, operating_point};
use crate::error::{CompileError, Result};

#[derive(Clone, Copy, Debug, Serialize, PartialEq)]
pub struct SweepPoint {
    pub fc_mhz: f64,
    pub cl_mhz: f64,
    pub vdd_mv: u32,
    pub fps: f64,
    pub power_mw: f64,
    pub energy_mj: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct Sweep {
    pub points: Vec<SweepPoint>,
    pub best_energy: SweepPoint,
    pub peak_throughput: SweepPoint,
    pub min_power: SweepPoint,
}

/// At most this many operating points are estimated (each is a whole-plan estimate).
const MAX_POINTS: f64 = 10_000.0;

/// Every pair of `step`-MHz clocks from `step` up to the maxima at the highest VDD.
pub fn sweep(plan: &DeployPlan, step: f64) -> Result<Sweep> {
    let target = &plan.target_file;
    let (fc_max, cl_max) = max_mhz(target, target.figures.vdd_max_mv)?;
    let count = |s: f64| (fc_max / s + 1e-9).floor() * (cl_max / s + 1e-9).floor();
    if !step.is_finite() || step <= 0.0 || step > fc_max.min(cl_max) + 1e-9 || count(step) > MAX_POINTS {
        let smallest = ((fc_max * cl_max / MAX_POINTS).sqrt() * 10.0).ceil() / 10.0;
        return Err(CompileError::file(
            "--step",
            format!(
                "{step} MHz: must be between {smallest} and {} MHz (every pair of clocks up to FC {fc_max} / cluster {cl_max} MHz is estimated, at most {MAX_POINTS} pairs)",
                fc_max.min(cl_max)
            ),
        ));
    }
    let mut points = Vec::new();
    let mut fc = step;
    while fc <= fc_max + 1e-9 {
        let mut cl = step;
        while cl <= cl_max + 1e-9 {
            let op = operating_point(target, fc, cl)?;
            let e = estimate(plan, &op)?;
            points.push(SweepPoint {
                fc_mhz: fc,
                cl_mhz: cl,
                vdd_mv: op.vdd_mv,
                fps: e.fps,
                power_mw: e.power_mw,
                energy_mj: e.energy.total_uj() / 1000.0,
            });
            cl += step;
        }
        fc += step;
    }
    let pick = |better: &dyn Fn(&SweepPoint, &SweepPoint) -> bool| {
        points.iter().copied().fold(points[0], |best, p| if better(&p, &best) { p } else { best })
    };
    Ok(Sweep {
        best_energy: pick(&|p, b| p.energy_mj < b.energy_mj),
        peak_throughput: pick(&|p, b| {
            p.fps > b.fps + 1e-9 || ((p.fps - b.fps).abs() <= 1e-9 && p.power_mw < b.power_mw)
        }),
        min_power: pick(&|p, b| p.power_mw < b.power_mw),
        points,
    })
}

pub fn render_text(s: &Sweep, model: &str) -> String {
    let mut out = String::new();
    let mut cls: Vec<f64> = s.points.iter().map(|p| p.cl_mhz).collect();
    cls.sort_by(f64::total_cmp);
    cls.dedup();
    let mut fcs: Vec<f64> = s.points.iter().map(|p| p.fc_mhz).collect();
    fcs.sort_by(f64::total_cmp);
    fcs.dedup();
    let _ = writeln!(
        out,
        "{model}: energy per frame (mJ); rows FC MHz, columns cluster MHz; * best energy, ^ peak throughput"
    );
    let _ = write!(out, "{:>7}", "FC\\CL");
    for c in &cls {
        let _ = write!(out, "{c:>8}");
    }
    let _ = writeln!(out);
    for f in &fcs {
        let _ = write!(out, "{f:>7}");
        for c in &cls {
            let p = s.points.iter().find(|p| p.fc_mhz == *f && p.cl_mhz == *c);
            let mark = |q: &SweepPoint| {
                if q == &s.best_energy {
                    "*"
                } else if q == &s.peak_throughput {
                    "^"
                } else {
                    " "
                }
            };
            match p {
                Some(p) => {
                    let _ = write!(out, "{:>7.3}{}", p.energy_mj, mark(p));
                }
                None => {
                    let _ = write!(out, "{:>8}", "-");
                }
            }
        }
        let _ = writeln!(out);
    }
    for (what, p) in
        [("best energy", &s.best_energy), ("peak throughput", &s.peak_throughput), ("minimum power", &s.min_power)]
    {
        let _ = writeln!(
            out,
            "{what:<16} FC {:>5} MHz  cluster {:>5} MHz  {} mV  {:>7.1} frame/s  {:>7.2} mW  {:.3} mJ/frame",
            p.fc_mhz, p.cl_mhz, p.vdd_mv, p.fps, p.power_mw, p.energy_mj
        );
    }
    out
}
