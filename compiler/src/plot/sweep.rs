//! The operating-point figures. energy.svg: energy per frame over the FC × cluster clock grid
//! (each point at the lowest VDD that runs it), the best point marked — the paper's energy
//! figure. throughput.svg: frames per second against power at every point, with lines of equal
//! energy per frame (fps = P / E).

use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::{SIZE, colour, draw_err, label, legend};
use crate::cost::sweep::{Sweep, SweepPoint};
use crate::error::{CompileError, Result};

/// A perceptually ordered colour for `t` in 0..=1 (dark blue → green → yellow).
fn heat(t: f64) -> RGBColor {
    const STOPS: [(f64, f64, f64); 5] =
        [(68.0, 1.0, 84.0), (59.0, 82.0, 139.0), (33.0, 145.0, 140.0), (94.0, 201.0, 98.0), (253.0, 231.0, 37.0)];
    let t = t.clamp(0.0, 1.0) * (STOPS.len() - 1) as f64;
    let (i, f) = ((t.floor() as usize).min(STOPS.len() - 2), t - t.floor().min((STOPS.len() - 2) as f64));
    let mix = |a: f64, b: f64| (a + (b - a) * f).round() as u8;
    let (a, b) = (STOPS[i], STOPS[i + 1]);
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// The smallest gap between distinct values (the sweep's clock step); one value alone gets a
/// cell a tenth of its size.
fn step(values: impl Iterator<Item = f64>) -> f64 {
    let mut v: Vec<f64> = values.collect();
    v.sort_by(f64::total_cmp);
    v.dedup();
    let gap = v.windows(2).map(|w| w[1] - w[0]).fold(f64::INFINITY, f64::min);
    if gap.is_finite() && gap > 0.0 { gap } else { v.last().map_or(1.0, |x| (x / 10.0).max(1e-3)) }
}

fn check(s: &Sweep, figure: &str) -> Result<()> {
    if s.points.is_empty() {
        return Err(CompileError::file(figure, "the sweep has no operating points"));
    }
    Ok(())
}

pub fn energy(s: &Sweep, model: &str) -> Result<String> {
    check(s, "energy.svg")?;
    let err = draw_err("energy.svg");
    let (dfc, dcl) = (step(s.points.iter().map(|p| p.fc_mhz)), step(s.points.iter().map(|p| p.cl_mhz)));
    let max_fc = s.points.iter().map(|p| p.fc_mhz).fold(0.0, f64::max) + dfc;
    let max_cl = s.points.iter().map(|p| p.cl_mhz).fold(0.0, f64::max) + dcl;
    let lo = s.points.iter().map(|p| p.energy_mj).fold(f64::INFINITY, f64::min);
    let hi = s.points.iter().map(|p| p.energy_mj).fold(0.0, f64::max);
    // A log scale from the best point: the useful region near it spreads over the colours
    // instead of sharing the darkest one with every point within a few percent.
    let t = |e: f64| if hi > lo && lo > 0.0 { (e / lo).ln() / (hi / lo).ln() } else { 0.0 };
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(&err)?;
        let (main, bar) = root.split_horizontally(SIZE.0 - 130);
        let b = &s.best_energy;
        let title = format!(
            "{}: energy per frame (mJ); best {:.3} mJ at FC {:.0} / cluster {:.0} MHz, {} mV",
            label(model),
            b.energy_mj,
            b.fc_mhz,
            b.cl_mhz,
            b.vdd_mv
        );
        // Cell coordinates: clock / step, so that the axis ticks fall on the grid's clocks (a
        // 25 MHz step is not one of the 1-2-5 steps an axis picks by itself).
        let (cx, cy) = (|mhz: f64| mhz / dfc, |mhz: f64| mhz / dcl);
        let (cols, rows) = (cx(max_fc) - 1.0, cy(max_cl) - 1.0);
        let mut chart = ChartBuilder::on(&main)
            .caption(title, ("sans-serif", 17))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            // Two rows of headroom above the grid for the legend.
            .build_cartesian_2d(0.5f64..cols + 0.5, 0.5f64..rows + 2.5)
            .map_err(&err)?;
        let tick = |v: f64, step: f64| {
            if (v - v.round()).abs() < 1e-6 && v > 0.0 { format!("{:.0}", v * step) } else { String::new() }
        };
        chart
            .configure_mesh()
            .disable_mesh()
            .x_labels(cols as usize + 1)
            .y_labels(rows as usize + 3)
            .x_label_formatter(&|v| tick(*v, dfc))
            .y_label_formatter(&|v| if *v <= rows + 0.5 { tick(*v, dcl) } else { String::new() })
            .x_desc("FC clock (MHz)")
            .y_desc("cluster clock (MHz)")
            .draw()
            .map_err(&err)?;
        chart
            .draw_series(s.points.iter().map(|p| {
                let (x, y) = (cx(p.fc_mhz), cy(p.cl_mhz));
                Rectangle::new([(x - 0.5, y - 0.5), (x + 0.5, y + 0.5)], heat(t(p.energy_mj)).filled())
            }))
            .map_err(&err)?;
        // Each cell's value, dark on the light end of the scale and light on the dark end, where
        // the cells are large enough to hold it.
        if cols <= 16.0 && rows <= 12.0 {
            let values = s.points.iter().map(|p| {
                let ink = if t(p.energy_mj) > 0.6 { BLACK } else { WHITE };
                let style = ("sans-serif", 11).into_font().color(&ink).pos(Pos::new(HPos::Center, VPos::Center));
                Text::new(format!("{:.2}", p.energy_mj), (cx(p.fc_mhz), cy(p.cl_mhz) - 0.25), style)
            });
            chart.draw_series(values).map_err(&err)?;
        }
        // The three points the sweep names.
        let (f, p) = (&s.peak_throughput, &s.min_power);
        chart
            .draw_series([Circle::new((cx(b.fc_mhz), cy(b.cl_mhz)), 9, RED.stroke_width(3))])
            .map_err(&err)?
            .label(format!("least energy: {:.3} mJ", b.energy_mj))
            .legend(|(x, y)| Circle::new((x + 5, y), 5, RED.stroke_width(2)));
        chart
            .draw_series([TriangleMarker::new((cx(f.fc_mhz), cy(f.cl_mhz)), 9, colour(5).stroke_width(3))])
            .map_err(&err)?
            .label(format!("peak throughput: {:.1} frame/s", f.fps))
            .legend(|(x, y)| TriangleMarker::new((x + 5, y), 5, colour(5).stroke_width(2)));
        chart
            .draw_series([Cross::new((cx(p.fc_mhz), cy(p.cl_mhz)), 7, WHITE.stroke_width(3))])
            .map_err(&err)?
            .label(format!("least power: {:.1} mW", p.power_mw))
            .legend(|(x, y)| Cross::new((x + 5, y), 4, BLACK.stroke_width(2)));
        legend(&mut chart, SeriesLabelPosition::UpperLeft).map_err(&err)?;
        // The colour bar.
        let mut scale = ChartBuilder::on(&bar)
            .margin_top(40)
            .margin_bottom(52)
            .margin_right(10)
            .y_label_area_size(70)
            .build_cartesian_2d(0f64..1.0, (lo..hi.max(lo * 1.001 + 1e-9)).log_scale())
            .map_err(&err)?;
        scale
            .configure_mesh()
            .disable_mesh()
            .disable_x_axis()
            .y_desc("mJ")
            .label_style(("sans-serif", 13))
            .axis_desc_style(("sans-serif", 14))
            .y_labels(10)
            .y_label_formatter(&|v| format!("{v:.2}"))
            .draw()
            .map_err(&err)?;
        let levels = 64;
        scale
            .draw_series((0..levels).map(|i| {
                let (a, b) = (i as f64 / levels as f64, (i + 1) as f64 / levels as f64);
                let e = |f: f64| lo * (hi / lo).powf(f);
                Rectangle::new([(0.0, e(a)), (1.0, e(b))], heat((a + b) / 2.0).filled())
            }))
            .map_err(&err)?;
        root.present().map_err(&err)?;
    }
    Ok(svg)
}

pub fn throughput(s: &Sweep, model: &str) -> Result<String> {
    check(s, "throughput.svg")?;
    let err = draw_err("throughput.svg");
    let max_p = s.points.iter().map(|p| p.power_mw).fold(0.0, f64::max) * 1.05;
    let max_fps = s.points.iter().map(|p| p.fps).fold(0.0, f64::max) * 1.1;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(&err)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(format!("{}: throughput against power", label(model)), ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(0f64..max_p, 0f64..max_fps)
            .map_err(&err)?;
        chart.configure_mesh().x_desc("power (mW)").y_desc("frames per second").draw().map_err(&err)?;
        // Equal energy per frame: fps = P / E (mW over mJ).
        let best = s.best_energy.energy_mj;
        for (k, f) in [1.0, 1.25, 1.5, 2.0, 3.0].iter().enumerate() {
            let e = best * f;
            let end = max_p.min(max_fps * e);
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![(0.0, 0.0), (end, end / e)],
                    RGBColor(150, 150, 150).stroke_width(1),
                )))
                .map_err(&err)?;
            chart
                .draw_series(std::iter::once(Text::new(
                    format!("{e:.3} mJ"),
                    (end * 0.97, end / e * 0.97 - max_fps * 0.02 * k as f64),
                    ("sans-serif", 12)
                        .into_font()
                        .color(&RGBColor(110, 110, 110))
                        .pos(Pos::new(HPos::Right, VPos::Bottom)),
                )))
                .map_err(&err)?;
        }
        chart
            .draw_series(s.points.iter().map(|p| Circle::new((p.power_mw, p.fps), 2, colour(0).mix(0.5).filled())))
            .map_err(&err)?
            .label("operating points (FC × cluster clocks)")
            .legend(|(x, y)| Circle::new((x + 5, y), 3, colour(0).filled()));
        let marks: [(&SweepPoint, &str, usize); 3] = [
            (&s.best_energy, "least energy per frame", 5),
            (&s.peak_throughput, "highest throughput", 2),
            (&s.min_power, "least power", 1),
        ];
        for (p, what, c) in marks {
            chart
                .draw_series(std::iter::once(Circle::new((p.power_mw, p.fps), 6, colour(c).filled())))
                .map_err(&err)?
                .label(format!(
                    "{what}: {:.0} fps, {:.1} mW (FC {:.0} / cluster {:.0} MHz)",
                    p.fps, p.power_mw, p.fc_mhz, p.cl_mhz
                ))
                .legend(move |(x, y)| Circle::new((x + 5, y), 5, colour(c).filled()));
        }
        legend(&mut chart, SeriesLabelPosition::UpperLeft).map_err(&err)?;
        root.present().map_err(&err)?;
    }
    Ok(svg)
}
