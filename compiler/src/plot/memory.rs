//! memory.svg: the paper's memory-pressure figure. Per layer, the L2 bytes it needs while it
//! runs, stacked: code, its weights, the next layer's weights (streamed in meanwhile), its input,
//! its output; the L2 the plan may fill as a dashed line (the report's `l2_plan_in_bytes`: the
//! chip's L2 less what the boot ROM keeps, or DORY's base); and, beside the layers, what stays
//! in L3.

use plotters::prelude::*;

use super::{SIZE, centred, colour, draw_err, label, legend};
use crate::error::{CompileError, Result};
use crate::report::Report;

pub fn figure(report: &Report) -> Result<String> {
    let rows: Vec<_> = report.layers.iter().filter_map(|l| Some((l.name.as_str(), l.deploy.as_ref()?))).collect();
    if rows.is_empty() {
        return Err(CompileError::file(&report.model, "the memory figure needs a deployed (integer) model"));
    }
    let deploy = report.totals.deploy.as_ref();
    let l3_kb = deploy.map_or(0.0, |d| d.l3.used as f64 / 1000.0);
    // kB = 1000 B, as the report prints bytes.
    let kb = |b: u64| b as f64 / 1000.0;
    let limit = deploy.map_or(0.0, |d| kb(d.l2_plan_in_bytes));
    // Headroom above the L2 line for the legend.
    let top = rows.iter().map(|(_, d)| kb(d.l2_bytes.total)).fold(limit.max(l3_kb), f64::max) * 1.45;
    let n = rows.len();
    let mut svg = String::new();
    let err = draw_err("memory.svg");
    {
        let root = SVGBackend::with_string(&mut svg, SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(&err)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(format!("{}: L2 per layer (kB)", label(&report.model)), ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(70)
            .y_label_area_size(60)
            .build_cartesian_2d(0f64..(n + 1) as f64, 0f64..top)
            .map_err(&err)?;
        let names: Vec<String> =
            rows.iter().map(|(name, _)| label(name)).chain(std::iter::once("L3".to_string())).collect();
        chart
            .configure_mesh()
            .disable_x_mesh()
            // Ticks every half bar: the labels go on the bars' centres.
            .x_labels(2 * (n + 1) + 1)
            .x_label_formatter(&|x| centred(&names, *x))
            .y_desc("kB")
            .draw()
            .map_err(&err)?;
        let parts = ["code", "weights", "next layer's weights", "input", "output"];
        for (k, part) in parts.iter().enumerate() {
            let bars = rows.iter().enumerate().map(|(i, (_, d))| {
                let b = &d.l2_bytes;
                let stack = [b.code, b.weights, b.weights_next, b.input, b.output];
                let below: f64 = stack[..k].iter().map(|&v| kb(v)).sum();
                let x = i as f64;
                Rectangle::new([(x + 0.15, below), (x + 0.85, below + kb(stack[k]))], colour(k).filled())
            });
            chart
                .draw_series(bars)
                .map_err(&err)?
                .label(*part)
                .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 10, y + 5)], colour(k).filled()));
        }
        let x = n as f64;
        chart
            .draw_series(std::iter::once(Rectangle::new(
                [(x + 0.15, 0.0), (x + 0.85, l3_kb)],
                colour(5).mix(0.6).filled(),
            )))
            .map_err(&err)?
            .label(format!("L3 ({l3_kb:.0} kB)"))
            .legend(|(x, y)| Rectangle::new([(x, y - 5), (x + 10, y + 5)], colour(5).mix(0.6).filled()));
        // The L2 the plan may fill (code included), dashed.
        let dashes = (0..(2 * (n + 1))).map(|i| {
            let x0 = i as f64 / 2.0;
            PathElement::new(vec![(x0, limit), (x0 + 0.3, limit)], BLACK.stroke_width(2))
        });
        chart
            .draw_series(dashes)
            .map_err(&err)?
            .label(format!("L2 to plan in ({limit:.0} kB)"))
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 10, y)], BLACK.stroke_width(2)));
        legend(&mut chart, SeriesLabelPosition::UpperRight).map_err(&err)?;
        root.present().map_err(&err)?;
    }
    Ok(svg)
}
