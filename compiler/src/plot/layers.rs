//! layers.svg: per layer, its share of the frame's estimated cycles (linear, each bar labelled
//! with its percentage), and below, the MACs it does per cycle against the cluster's SIMD peak
//! (cores × the 4-way `pv.sdotsp.b`) drawn as a line.

use frontnet_runtime_gap8::abi::SIMD_MACS_PER_CORE_CYCLE;
use plotters::prelude::*;

use super::{centred, colour, draw_err, label, legend};
use crate::error::{CompileError, Result};
use crate::report::Report;

pub fn figure(report: &Report) -> Result<String> {
    // (name, % of the frame, MAC/cycle, cores)
    let rows: Vec<_> = report
        .layers
        .iter()
        .filter_map(|l| {
            let d = l.deploy.as_ref()?;
            Some((label(&l.name), d.frame_percent, d.mac_per_cycle, d.cores))
        })
        .collect();
    if rows.is_empty() {
        return Err(CompileError::file(&report.model, "the per-layer figure needs a deployed (integer) model"));
    }
    let n = rows.len();
    let cores = rows.iter().map(|r| r.3).max().unwrap_or(1).max(1);
    let peak = f64::from(cores * SIMD_MACS_PER_CORE_CYCLE);
    // Headroom above the tallest bar for its label and the legend.
    let top_share = rows.iter().map(|r| r.1).fold(0.0, f64::max).max(1.0) * 1.25;
    let names: Vec<String> = rows.iter().map(|r| r.0.clone()).collect();
    let at_centre = |x: &f64| centred(&names, *x);
    let mut svg = String::new();
    let err = draw_err("layers.svg");
    {
        let root = SVGBackend::with_string(&mut svg, (960, 720)).into_drawing_area();
        root.fill(&WHITE).map_err(&err)?;
        let (upper, lower) = root.split_vertically(380);
        let mut chart = ChartBuilder::on(&upper)
            .caption(
                format!("{}: each layer's share of the frame (estimate)", label(&report.model)),
                ("sans-serif", 20),
            )
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d(0f64..n as f64, 0f64..top_share)
            .map_err(&err)?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(2 * n + 1)
            .x_label_formatter(&at_centre)
            .y_desc("% of the frame's cycles")
            .draw()
            .map_err(&err)?;
        let bars = rows.iter().enumerate().map(|(i, r)| {
            let x = i as f64;
            Rectangle::new([(x + 0.2, 0.0), (x + 0.8, r.1)], colour(0).filled())
        });
        chart.draw_series(bars).map_err(&err)?;
        let values = rows.iter().enumerate().map(|(i, r)| {
            Text::new(format!("{:.1} %", r.1), (i as f64 + 0.32, r.1 + top_share * 0.06), ("sans-serif", 14))
        });
        chart.draw_series(values).map_err(&err)?;

        let mut chart = ChartBuilder::on(&lower)
            .caption("MAC per cycle", ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(50)
            .y_label_area_size(70)
            .build_cartesian_2d(0f64..n as f64, 0f64..peak * 1.3)
            .map_err(&err)?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(2 * n + 1)
            .x_label_formatter(&at_centre)
            .y_desc("MAC / cluster cycle")
            .draw()
            .map_err(&err)?;
        let bars = rows.iter().enumerate().map(|(i, r)| {
            let x = i as f64;
            Rectangle::new([(x + 0.2, 0.0), (x + 0.8, r.2)], colour(2).filled())
        });
        chart
            .draw_series(bars)
            .map_err(&err)?
            .label("estimated")
            .legend(|(x, y)| Rectangle::new([(x, y - 5), (x + 10, y + 5)], colour(2).filled()));
        let values = rows
            .iter()
            .enumerate()
            .map(|(i, r)| Text::new(format!("{:.1}", r.2), (i as f64 + 0.38, r.2 + peak * 0.08), ("sans-serif", 14)));
        chart.draw_series(values).map_err(&err)?;
        chart
            .draw_series(std::iter::once(PathElement::new(vec![(0.0, peak), (n as f64, peak)], RED.stroke_width(2))))
            .map_err(&err)?
            .label(format!("SIMD peak: {cores} cores × {SIMD_MACS_PER_CORE_CYCLE} = {peak:.0}"))
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 10, y)], RED.stroke_width(2)));
        legend(&mut chart, SeriesLabelPosition::UpperRight).map_err(&err)?;
        root.present().map_err(&err)?;
    }
    Ok(svg)
}
