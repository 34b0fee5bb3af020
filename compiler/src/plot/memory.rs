//! memory.svg: what occupies L2 while each layer runs (the report's `l2_resident`), stacked up
//! to the highest byte in use then: code, the layer's weights, the other layers' weights that
//! stay in L2, the next layers' weights streamed in meanwhile, the live activations, and the
//! bytes reserved below that but holding none of them (the weight staging sized for the largest
//! layer, gaps between buffers). Two lines: the L2 budget the plan was made for (code reserve
//! plus the arrays' budget: the chip's L2 less what the boot ROM keeps, DORY's base or
//! `--l2-budget`) and the chip's L2. The tallest bar is the report's peak L2. One unit, kB = 1000 B, as the report. What stays
//! in L3 gets its own bar only when there is some.

use plotters::prelude::*;

use super::{SIZE, centred, colour, draw_err, label, legend};
use crate::error::{CompileError, Result};
use crate::report::Report;

/// One stacked part of a layer's L2.
type Part = fn(&crate::report::L2Resident) -> u64;

pub fn figure(report: &Report) -> Result<String> {
    let rows: Vec<_> = report.layers.iter().filter_map(|l| Some((l.name.as_str(), l.deploy.as_ref()?))).collect();
    let Some(deploy) = report.totals.deploy.as_ref().filter(|_| !rows.is_empty()) else {
        return Err(CompileError::file(&report.model, "the memory figure needs a deployed (integer) model"));
    };
    let kb = |b: u64| b as f64 / 1000.0;
    let l3_kb = kb(deploy.l3.used);
    // The L2 budget as the plan was made for it: the code's reservation plus the arrays' budget
    // (the chip's L2 less the boot ROM's share, DORY's base, or `--l2-budget`).
    let (plan_in, physical) = (kb(deploy.code_reserve_bytes + deploy.l2.given), kb(deploy.l2_physical_bytes));
    let parts: [(&str, Part); 6] = [
        ("code", |r| r.code),
        ("this layer's weights", |r| r.weights),
        ("other layers' weights (resident)", |r| r.weights_other),
        ("next layers' weights (from L3)", |r| r.weights_next),
        ("live activations", |r| r.activations),
        ("reserved, holding none of these", |r| r.other),
    ];
    // A part no layer has is left out of the stack and the legend.
    let shown: Vec<usize> =
        (0..parts.len()).filter(|&k| rows.iter().any(|(_, d)| (parts[k].1)(&d.l2_resident) > 0)).collect();
    let bars = rows.len() + usize::from(l3_kb > 0.0);
    let tallest = rows.iter().map(|(_, d)| kb(d.l2_resident.total)).fold(physical.max(l3_kb), f64::max);
    // Headroom above the top line for the legend.
    let top = tallest * 1.35;
    let mut svg = String::new();
    let err = draw_err("memory.svg");
    {
        let root = SVGBackend::with_string(&mut svg, SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(&err)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(format!("{}: L2 in use while each layer runs", label(&report.model)), ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(70)
            .y_label_area_size(60)
            .build_cartesian_2d(0f64..bars as f64, 0f64..top)
            .map_err(&err)?;
        let mut names: Vec<String> = rows.iter().map(|(name, _)| label(name)).collect();
        if l3_kb > 0.0 {
            names.push("L3".to_string());
        }
        chart
            .configure_mesh()
            .disable_x_mesh()
            // Ticks every half bar: the labels go on the bars' centres.
            .x_labels(2 * bars + 1)
            .x_label_formatter(&|x| centred(&names, *x))
            .y_desc("kB (1000 B)")
            .draw()
            .map_err(&err)?;
        for &k in &shown {
            let (part, value) = parts[k];
            let stack = rows.iter().enumerate().map(|(i, (_, d))| {
                let r = &d.l2_resident;
                let below: f64 = shown.iter().take_while(|&&j| j != k).map(|&j| kb((parts[j].1)(r))).sum();
                let x = i as f64;
                Rectangle::new([(x + 0.15, below), (x + 0.85, below + kb(value(r)))], colour(k).filled())
            });
            chart
                .draw_series(stack)
                .map_err(&err)?
                .label(part)
                .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 10, y + 5)], colour(k).filled()));
        }
        if l3_kb > 0.0 {
            let x = rows.len() as f64;
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(x + 0.15, 0.0), (x + 0.85, l3_kb)],
                    colour(6).mix(0.6).filled(),
                )))
                .map_err(&err)?
                .label(format!("L3 in use ({l3_kb:.0} kB)"))
                .legend(|(x, y)| Rectangle::new([(x, y - 5), (x + 10, y + 5)], colour(6).mix(0.6).filled()));
        }
        // The L2 the plan may fill (code included), dashed; the chip's L2, solid.
        let dashes = (0..2 * bars).map(|i| {
            let x0 = i as f64 / 2.0;
            PathElement::new(vec![(x0, plan_in), (x0 + 0.3, plan_in)], BLACK.stroke_width(2))
        });
        chart
            .draw_series(dashes)
            .map_err(&err)?
            .label(format!("L2 budget ({plan_in:.1} kB)"))
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 10, y)], BLACK.stroke_width(2)));
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![(0.0, physical), (bars as f64, physical)],
                RED.stroke_width(1),
            )))
            .map_err(&err)?
            .label(format!("physical L2 ({physical:.1} kB)"))
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 10, y)], RED.stroke_width(1)));
        legend(&mut chart, SeriesLabelPosition::UpperRight).map_err(&err)?;
        root.present().map_err(&err)?;
    }
    Ok(svg)
}
