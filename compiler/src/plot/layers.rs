//! layers.svg: per layer, its MACs and its estimated cycles (log scale, side by side), and
//! below, the MACs it does per cycle.

use plotters::prelude::*;

use super::{centred, colour, draw_err, label, legend};
use crate::error::{CompileError, Result};
use crate::report::Report;

pub fn figure(report: &Report) -> Result<String> {
    let rows: Vec<_> = report
        .layers
        .iter()
        .filter_map(|l| Some((label(&l.name), l.macs, l.deploy.as_ref()?.cycles, l.deploy.as_ref()?.mac_per_cycle)))
        .collect();
    if rows.is_empty() {
        return Err(CompileError::file(&report.model, "the per-layer figure needs a deployed (integer) model"));
    }
    let n = rows.len();
    // Log axis from a third of the smallest bar; headroom above the tallest for the legend.
    let top = rows.iter().map(|r| r.1.max(r.2)).max().unwrap_or(1).max(1) as f64 * 20.0;
    let bottom = (rows.iter().map(|r| r.1.min(r.2)).min().unwrap_or(1).max(1) as f64 / 3.0).max(1.0);
    let best = rows.iter().map(|r| r.3).fold(0.0, f64::max).max(1e-3) * 1.15;
    let names: Vec<String> = rows.iter().map(|r| r.0.clone()).collect();
    let at_centre = |x: &f64| centred(&names, *x);
    let mut svg = String::new();
    let err = draw_err("layers.svg");
    {
        let root = SVGBackend::with_string(&mut svg, (960, 720)).into_drawing_area();
        root.fill(&WHITE).map_err(&err)?;
        let (upper, lower) = root.split_vertically(440);
        let mut chart = ChartBuilder::on(&upper)
            .caption(format!("{}: MACs and cycles per layer", label(&report.model)), ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d(0f64..n as f64, (bottom..top).log_scale())
            .map_err(&err)?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(2 * n + 1)
            .x_label_formatter(&at_centre)
            .y_label_formatter(&|v| format!("{v:.0e}"))
            .draw()
            .map_err(&err)?;
        for (k, part) in ["MACs", "cycles (estimate)"].iter().enumerate() {
            let bars = rows.iter().enumerate().map(|(i, r)| {
                let v = if k == 0 { r.1 } else { r.2 }.max(1) as f64;
                let x = i as f64 + 0.12 + 0.38 * k as f64;
                Rectangle::new([(x, bottom), (x + 0.38, v)], colour(k).filled())
            });
            chart
                .draw_series(bars)
                .map_err(&err)?
                .label(*part)
                .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 10, y + 5)], colour(k).filled()));
        }
        legend(&mut chart, SeriesLabelPosition::UpperRight).map_err(&err)?;

        let mut chart = ChartBuilder::on(&lower)
            .caption("MAC per cycle", ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(50)
            .y_label_area_size(70)
            .build_cartesian_2d(0f64..n as f64, 0f64..best)
            .map_err(&err)?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(2 * n + 1)
            .x_label_formatter(&at_centre)
            .draw()
            .map_err(&err)?;
        let bars = rows.iter().enumerate().map(|(i, r)| {
            let x = i as f64;
            Rectangle::new([(x + 0.2, 0.0), (x + 0.8, r.3)], colour(2).filled())
        });
        chart.draw_series(bars).map_err(&err)?;
        root.present().map_err(&err)?;
    }
    Ok(svg)
}
