//! Line plots: mean curves with shaded bands, dashed reference lines, a continuous x axis
//! (integer ticks for epochs).

use anyhow::Result;
use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

use super::axes::{TICK_FONT, Ticked};
use super::{LinePlot, Style, err};

fn data_range(p: &LinePlot) -> ((f64, f64), (f64, f64)) {
    let mut xs = (f64::INFINITY, f64::NEG_INFINITY);
    let mut ys = xs;
    let see = |r: &mut (f64, f64), v: f64| {
        if v.is_finite() {
            r.0 = r.0.min(v);
            r.1 = r.1.max(v);
        }
    };
    for s in &p.series {
        for &(x, y) in &s.points {
            see(&mut xs, x);
            see(&mut ys, y);
        }
        for &(lo, hi) in s.band.iter().flatten() {
            see(&mut ys, lo);
            see(&mut ys, hi);
        }
    }
    for r in &p.ref_lines {
        see(&mut ys, r.y);
    }
    if !xs.0.is_finite() {
        xs = (0.0, 1.0);
    }
    if !ys.0.is_finite() {
        ys = (0.0, 1.0);
    }
    if xs.1 <= xs.0 {
        xs.1 = xs.0 + 1.0;
    }
    let pad = ((ys.1 - ys.0) * 0.05).max(1e-6);
    let ys = p.y_range.unwrap_or((ys.0 - pad, ys.1 + pad));
    (xs, ys)
}

/// Ticks of a continuous integer axis (epochs, time steps): every integer of `[x0, x1]` up to
/// 11 of them, else the multiples of the smallest step of 1, 2, 5 × 10^k that leaves at most 11.
pub(super) fn integer_ticks(x0: f64, x1: f64) -> Vec<f64> {
    let (lo, hi) = (x0.ceil(), x1.floor());
    if !(lo.is_finite() && hi.is_finite()) || hi < lo {
        return Vec::new();
    }
    let mut steps = (0..60).flat_map(|k| [1.0, 2.0, 5.0].map(|m| m * 10f64.powi(k)));
    let step = steps.find(|s| (hi - lo) / s <= 10.0).unwrap_or((hi - lo).max(1.0));
    let first = (lo / step).ceil() * step;
    (0..).map(|k| first + k as f64 * step).take_while(|x| *x <= hi).collect()
}

pub(super) fn draw_line<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    p: &LinePlot,
) -> Result<()> {
    let ((x0, x1), (y0, y1)) = data_range(p);
    let ticks = if p.integer_x {
        integer_ticks(x0, x1)
    } else {
        RangedCoordf64::from(x0..x1).key_points(10usize)
    };
    let mut chart = ChartBuilder::on(area)
        .caption(&p.title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(Ticked::new(x0, x1, ticks), y0..y1)
        .map_err(err)?;
    let mut mesh = chart.configure_mesh();
    if p.integer_x {
        mesh.x_label_formatter(&|x| format!("{x:.0}"));
    }
    mesh.x_desc(&p.x_label)
        .y_desc(&p.y_label)
        .label_style(("sans-serif", TICK_FONT))
        .axis_desc_style(("sans-serif", 16))
        .light_line_style(WHITE.mix(0.0))
        .draw()
        .map_err(err)?;
    for s in &p.series {
        if let Some(band) = &s.band {
            let mut poly: Vec<(f64, f64)> =
                s.points.iter().zip(band).map(|(&(x, _), &(_, hi))| (x, hi)).collect();
            poly.extend(s.points.iter().zip(band).rev().map(|(&(x, _), &(lo, _))| (x, lo)));
            chart
                .draw_series(std::iter::once(Polygon::new(poly, s.color.mix(0.2).filled())))
                .map_err(err)?;
        }
    }
    for r in &p.ref_lines {
        let style = r.color.stroke_width(2);
        chart
            .draw_series(DashedLineSeries::new(vec![(x0, r.y), (x1, r.y)], 10, 6, style))
            .map_err(err)?
            .label(&r.name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
    }
    for s in &p.series {
        let style = s.color.stroke_width(if s.style == Style::Dashed { 2 } else { 4 });
        let pts: Vec<(f64, f64)> = match s.style {
            Style::Step => {
                let mut v = Vec::new();
                for w in s.points.windows(2) {
                    v.push(w[0]);
                    v.push((w[1].0, w[0].1));
                }
                v.extend(s.points.last());
                v
            }
            _ => s.points.clone(),
        };
        let anno = match s.style {
            Style::Dashed => chart.draw_series(DashedLineSeries::new(pts, 10, 6, style)),
            _ => chart.draw_series(LineSeries::new(pts, style)),
        }
        .map_err(err)?;
        // A series without a name (a marker line, say) gets no legend entry.
        if !s.name.is_empty() {
            anno.label(&s.name)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
        }
        if s.markers {
            chart
                .draw_series(
                    s.points.iter().map(|&(x, y)| Circle::new((x, y), 4, s.color.filled())),
                )
                .map_err(err)?;
        }
    }
    chart
        .configure_series_labels()
        .position(p.legend.clone())
        .label_font(("sans-serif", 14))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.4))
        .draw()
        .map_err(err)?;
    Ok(())
}
