//! timeline.svg: the frame as a Gantt chart, one row per layer on the cluster's time axis, time
//! true: the plan's steps simulated as the estimate does, each interval drawn where it falls —
//! the cores computing or waiting (for the cluster DMA, L2↔L1, or the µDMA, L3), and below,
//! each DMA engine moving the layer's transfers (overlapping the compute when double-buffered).
//! Each row names the layer's time and the share its cores wait.

use frontnet_ir::plan::DeployPlan;
use plotters::prelude::*;

use super::{SIZE, centred, colour, draw_err, label, legend};
use crate::cost::cycles::{CostParams, Lane, Simulator, Span, kernel_cycles, kernel_shape};
use crate::cost::estimate::PlanEstimate;
use crate::cost::operating_point::OperatingPoint;
use crate::error::Result;

pub fn figure(plan: &DeployPlan, est: &PlanEstimate, op: &OperatingPoint) -> Result<String> {
    let cost = CostParams::from_target(&plan.target_file)?.at(op);
    let ms = |cycles: f64| cycles / op.cl_mhz / 1000.0;
    // The frame's own cycles (network_run besides its layers) come first.
    let base = est.cycles - est.layers.iter().map(|l| l.timeline.cycles).sum::<f64>();
    // The plan's steps again, recording when each engine and the cores do what (the estimate's
    // own simulation: the same times).
    let mut sim = Simulator::traced();
    sim.run(&cost, &plan.prologue, |_| 0.0);
    let mut spans = vec![merged(sim.take_trace())];
    for lp in &plan.layers {
        let shape = kernel_shape(lp);
        sim.run(&cost, &lp.steps, |call| kernel_cycles(&cost, &shape, call));
        spans.push(merged(sim.take_trace()));
    }
    // The prologue's transfers (weights from L3 before the first layer) drawn on its row.
    let prologue = spans.remove(0);
    if let Some(first) = spans.first_mut() {
        first.splice(0..0, prologue);
    }
    let names: Vec<String> = plan
        .layers
        .iter()
        .zip(&est.layers)
        .map(|(lp, le)| {
            let t = &le.timeline;
            let waiting = if t.cycles > 0.0 { 100.0 * t.wait_cycles / t.cycles } else { 0.0 };
            format!("{}  {:.2} ms, {waiting:.0} % wait", label(&lp.name), ms(t.cycles))
        })
        .collect();
    let end = spans.iter().flatten().map(|s| s.end).fold(0.0, f64::max);
    let end = ms(base + end).max(1e-6);
    let n = names.len();
    let mut svg = String::new();
    let err = draw_err("timeline.svg");
    {
        let root = SVGBackend::with_string(&mut svg, SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(&err)?;
        let title = format!(
            "{}: {:.2} ms per frame at FC {:.0} / cluster {:.0} MHz",
            label(&plan.model),
            est.latency_ms,
            op.fc_mhz,
            op.cl_mhz
        );
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(230)
            .build_cartesian_2d(0f64..end * 1.02, (n as f64)..0f64)
            .map_err(&err)?;
        chart
            .configure_mesh()
            .disable_y_mesh()
            .y_labels(2 * n + 1)
            .y_label_formatter(&|y| centred(&names, *y))
            .x_desc("ms")
            .draw()
            .map_err(&err)?;
        // Each lane: its legend, colour and place in a row (top, bottom as a share of the row).
        let lanes = [
            (Lane::Compute, "compute", 0, 0.12, 0.62),
            (Lane::DmaWait, "waiting for the cluster DMA", 1, 0.12, 0.62),
            (Lane::UdmaWait, "waiting for the µDMA (L3)", 2, 0.12, 0.62),
            (Lane::ClusterDma, "cluster DMA moving data", 4, 0.67, 0.77),
            (Lane::MicroDma, "µDMA moving data (L3)", 5, 0.80, 0.90),
        ];
        for (lane, name, c, top, bottom) in lanes {
            if !spans.iter().flatten().any(|s| s.lane == lane) {
                continue;
            }
            let bars = spans.iter().enumerate().flat_map(|(i, row)| {
                row.iter().filter(move |s| s.lane == lane).map(move |s| {
                    let y = i as f64;
                    Rectangle::new([(ms(base + s.begin), y + top), (ms(base + s.end), y + bottom)], colour(c).filled())
                })
            });
            chart
                .draw_series(bars)
                .map_err(&err)?
                .label(name)
                .legend(move |(x, y)| Rectangle::new([(x, y - 4), (x + 10, y + 4)], colour(c).filled()));
        }
        // The layers run from the upper left to the lower right.
        legend(&mut chart, SeriesLabelPosition::LowerLeft).map_err(&err)?;
        root.present().map_err(&err)?;
    }
    Ok(svg)
}

/// `spans` with each lane's touching intervals joined (a layer's kernel calls, one after
/// another, are one compute bar).
fn merged(mut spans: Vec<Span>) -> Vec<Span> {
    spans.sort_by(|a, b| (a.lane as u8).cmp(&(b.lane as u8)).then(a.begin.total_cmp(&b.begin)));
    let mut out: Vec<Span> = Vec::with_capacity(spans.len());
    for s in spans {
        match out.last_mut() {
            Some(last) if last.lane == s.lane && s.begin <= last.end + 1e-6 => last.end = last.end.max(s.end),
            _ => out.push(s),
        }
    }
    out
}
