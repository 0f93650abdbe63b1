//! Line plots: mean curves with shaded bands, dashed reference lines, a continuous x axis
//! (integer ticks for epochs).

use anyhow::Result;
use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

use super::axes::{TICK_FONT, Ticked, TickedChart, draw_legend_box};
use super::{LinePlot, Series, Style, err};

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

/// Draws a line plot: the axes, then the bands, the reference lines, the series and the legend
/// (in that order, so lines lie over bands and the legend over everything).
pub(super) fn draw_line<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    p: &LinePlot,
) -> Result<()> {
    let ((x0, x1), (y0, y1)) = data_range(p);
    let mut chart = line_axes(area, p, (x0, x1), (y0, y1))?;
    draw_bands(&mut chart, p)?;
    draw_ref_lines(&mut chart, p, (x0, x1))?;
    for s in &p.series {
        draw_series(&mut chart, s)?;
    }
    draw_legend_box(&mut chart, &p.legend)
}

/// The chart with its caption, its axes (integer ticks for `integer_x`, else ten) and their
/// labels.
fn line_axes<'a, DB: DrawingBackend>(
    area: &'a DrawingArea<DB, Shift>,
    p: &LinePlot,
    (x0, x1): (f64, f64),
    (y0, y1): (f64, f64),
) -> Result<TickedChart<'a, DB>> {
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
    Ok(chart)
}

/// Every series' shaded band (upper edge forwards, lower edge back), under all lines.
fn draw_bands<DB: DrawingBackend>(chart: &mut TickedChart<'_, DB>, p: &LinePlot) -> Result<()> {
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
    Ok(())
}

/// The dashed horizontal reference lines across `[x0, x1]`, each with a legend entry.
fn draw_ref_lines<DB: DrawingBackend>(
    chart: &mut TickedChart<'_, DB>,
    p: &LinePlot,
    (x0, x1): (f64, f64),
) -> Result<()> {
    for r in &p.ref_lines {
        let style = r.color.stroke_width(2);
        chart
            .draw_series(DashedLineSeries::new(vec![(x0, r.y), (x1, r.y)], 10, 6, style))
            .map_err(err)?
            .label(&r.name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
    }
    Ok(())
}

/// One series: its line (solid, dashed or steps), its legend entry when named, its markers.
fn draw_series<DB: DrawingBackend>(chart: &mut TickedChart<'_, DB>, s: &Series) -> Result<()> {
    let style = s.color.stroke_width(if s.style == Style::Dashed { 2 } else { 4 });
    let pts = line_path(s);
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
            .draw_series(s.points.iter().map(|&(x, y)| Circle::new((x, y), 4, s.color.filled())))
            .map_err(err)?;
    }
    Ok(())
}

/// The points the line goes through: a step series holds each value until the next point.
fn line_path(s: &Series) -> Vec<(f64, f64)> {
    match s.style {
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
    }
}
