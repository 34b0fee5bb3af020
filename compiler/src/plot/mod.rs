//! The Frontnet paper's figures as SVG (plotters' SVG backend; the same input gives the same
//! bytes): `--plot DIR` writes the memory pressure, timeline and per-layer figures of a
//! deployment, `sweep --plot DIR` the energy heat map and the throughput/power figure.

mod layers;
mod memory;
mod sweep;
mod timeline;

use std::path::{Path, PathBuf};

use frontnet_ir::plan::DeployPlan;
use plotters::prelude::*;

use crate::cost::operating_point::OperatingPoint;
use crate::error::{CompileError, Result};
use crate::report::Report;

/// Figure size in pixels.
const SIZE: (u32, u32) = (960, 540);

/// The palette (colour-blind safe, after Okabe and Ito).
const COLOURS: [(u8, u8, u8); 7] =
    [(0, 114, 178), (230, 159, 0), (0, 158, 115), (204, 121, 167), (86, 180, 233), (213, 94, 0), (240, 228, 66)];

fn colour(i: usize) -> plotters::style::RGBColor {
    let (r, g, b) = COLOURS[i % COLOURS.len()];
    plotters::style::RGBColor(r, g, b)
}

/// A label safe inside SVG text (plotters writes it as given).
fn label(s: &str) -> String {
    s.chars().map(|c| if matches!(c, '<' | '>' | '&' | '"' | '\'') { '_' } else { c }).collect()
}

fn draw_err<E: std::fmt::Debug>(figure: &str) -> impl Fn(E) -> CompileError + '_ {
    move |e| CompileError::file(figure, format!("drawing failed: {e:?}"))
}

/// The axis label at `v`: bar `i`'s name at `i + 0.5` (the ticks fall every half bar), nothing
/// elsewhere.
fn centred(names: &[String], v: f64) -> String {
    let i = v.floor() as usize;
    if (v - v.floor() - 0.5).abs() < 0.01 { names.get(i).cloned().unwrap_or_default() } else { String::new() }
}

/// The legend of `chart`'s labelled series, boxed, at `at`.
fn legend<'a, DB: DrawingBackend + 'a, X: Ranged, Y: Ranged>(
    chart: &mut ChartContext<'a, DB, Cartesian2d<X, Y>>,
    at: SeriesLabelPosition,
) -> std::result::Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    chart.configure_series_labels().background_style(WHITE.mix(0.9)).border_style(BLACK).position(at).draw()
}

/// Writes `svg` as `dir/name` (the folder is made if missing).
fn write(dir: &Path, name: &str, svg: &str) -> Result<PathBuf> {
    std::fs::create_dir_all(dir).map_err(|e| CompileError::file(dir.display(), format!("cannot create: {e}")))?;
    let path = dir.join(name);
    std::fs::write(&path, svg).map_err(|e| CompileError::file(path.display(), format!("cannot write: {e}")))?;
    Ok(path)
}

/// memory.svg, timeline.svg and layers.svg of a deployment, by file name.
pub fn deployment_svgs(plan: &DeployPlan, report: &Report, op: &OperatingPoint) -> Result<Vec<(&'static str, String)>> {
    let est = crate::cost::estimate::estimate(plan, op)?;
    Ok(vec![
        ("memory.svg", memory::figure(report)?),
        ("timeline.svg", timeline::figure(plan, &est, op)?),
        ("layers.svg", layers::figure(report)?),
    ])
}

/// Writes [`deployment_svgs`] into `dir`.
pub fn deployment(plan: &DeployPlan, report: &Report, op: &OperatingPoint, dir: &Path) -> Result<Vec<PathBuf>> {
    deployment_svgs(plan, report, op)?.iter().map(|(name, svg)| write(dir, name, svg)).collect()
}

/// energy.svg and throughput.svg of an operating-point sweep.
pub fn operating_points(s: &crate::cost::sweep::Sweep, model: &str, dir: &Path) -> Result<Vec<PathBuf>> {
    Ok(vec![
        write(dir, "energy.svg", &sweep::energy(s, model)?)?,
        write(dir, "throughput.svg", &sweep::throughput(s, model)?)?,
    ])
}
