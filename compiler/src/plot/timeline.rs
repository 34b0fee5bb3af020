//! timeline.svg: the frame as a Gantt chart, one row per layer on the cluster's time axis. Each
//! layer's span is split into the time its cores compute and the time they wait — for the
//! cluster DMA (L2↔L1) and for the µDMA (L3) — and a thin bar below shows how long each DMA
//! engine is busy with the layer's transfers (they overlap the compute when double-buffered).

use frontnet_ir::plan::{DeployPlan, Engine, Step};
use plotters::prelude::*;

use super::{SIZE, centred, colour, draw_err, label, legend};
use crate::cost::cycles::CostParams;
use crate::cost::estimate::PlanEstimate;
use crate::cost::operating_point::OperatingPoint;
use crate::error::Result;

pub fn figure(plan: &DeployPlan, est: &PlanEstimate, op: &OperatingPoint) -> Result<String> {
    let cost = CostParams::from_target(&plan.target_file)?.at(op);
    let ms = |cycles: f64| cycles / op.cl_mhz / 1000.0;
    // (name, start, compute, DMA wait, µDMA wait, DMA busy, µDMA busy), all ms.
    let mut rows = Vec::new();
    let mut at = ms(est.cycles - est.layers.iter().map(|l| l.timeline.cycles).sum::<f64>());
    for (lp, le) in plan.layers.iter().zip(&est.layers) {
        let t = &le.timeline;
        let busy = |engine: Engine| -> f64 {
            lp.steps
                .iter()
                .filter_map(|s| match s {
                    Step::Start(tr) if tr.engine == engine => Some(cost.transfer_cycles(engine, &tr.copy)),
                    _ => None,
                })
                .sum()
        };
        let (udma_wait, dma_wait) = (t.udma_wait_cycles, t.wait_cycles - t.udma_wait_cycles);
        rows.push((
            label(&lp.name),
            at,
            ms(t.cycles - t.wait_cycles),
            ms(dma_wait),
            ms(udma_wait),
            ms(busy(Engine::ClusterDma)),
            ms(busy(Engine::MicroDma)),
        ));
        at += ms(t.cycles);
    }
    let end = rows.iter().map(|r| r.1 + (r.2 + r.3 + r.4).max(r.5).max(r.6)).fold(at, f64::max).max(1e-6);
    let n = rows.len();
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
        // Each row says its time and how much of it the cores wait.
        let names: Vec<String> = rows
            .iter()
            .map(|r| {
                let total = r.2 + r.3 + r.4;
                let waiting = if total > 0.0 { 100.0 * (r.3 + r.4) / total } else { 0.0 };
                format!("{}  {:.2} ms, {waiting:.0} % wait", r.0, total)
            })
            .collect();
        chart
            .configure_mesh()
            .disable_y_mesh()
            .y_labels(2 * n + 1)
            .y_label_formatter(&|y| centred(&names, *y))
            .x_desc("ms")
            .draw()
            .map_err(&err)?;
        let parts = ["compute", "waiting for the cluster DMA", "waiting for the µDMA (L3)"];
        // A part no layer has (no L3 traffic, no DMA wait) is left out of the legend.
        let has = |k: usize| rows.iter().any(|r| [r.2, r.3, r.4, r.5, r.6][k] > 0.0);
        for (k, part) in parts.iter().enumerate().filter(|(k, _)| has(*k)) {
            let bars = rows.iter().enumerate().map(|(i, r)| {
                let segs = [r.2, r.3, r.4];
                let x0 = r.1 + segs[..k].iter().sum::<f64>();
                let y = i as f64;
                Rectangle::new([(x0, y + 0.12), (x0 + segs[k], y + 0.62)], colour(k).filled())
            });
            chart
                .draw_series(bars)
                .map_err(&err)?
                .label(*part)
                .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 10, y + 5)], colour(k).filled()));
        }
        for (k, (part, c)) in
            [("cluster DMA busy", 4), ("µDMA busy", 5)].into_iter().enumerate().filter(|(k, _)| has(3 + k))
        {
            let bars = rows.iter().enumerate().map(|(i, r)| {
                let (y, len) = (i as f64 + 0.68 + 0.12 * k as f64, if k == 0 { r.5 } else { r.6 });
                Rectangle::new([(r.1, y), (r.1 + len, y + 0.1)], colour(c).filled())
            });
            chart
                .draw_series(bars)
                .map_err(&err)?
                .label(part)
                .legend(move |(x, y)| Rectangle::new([(x, y - 2), (x + 10, y + 2)], colour(c).filled()));
        }
        // The layers run from the upper left to the lower right.
        legend(&mut chart, SeriesLabelPosition::LowerLeft).map_err(&err)?;
        root.present().map_err(&err)?;
    }
    Ok(svg)
}
