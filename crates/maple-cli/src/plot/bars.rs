//! Grouped bar plots: whiskers, the points each bar summarises, marks over chosen bars, a
//! side legend.

use anyhow::Result;
use plotters::coord::Shift;
use plotters::prelude::*;

use super::axes::{TICK_FONT, TickedChart, categorical, category_at, draw_legend_box};
use super::{Bar, BarLegend, BarMember, BarPlot, MarkShape, Rgb, err};

/// The y range of a bar plot: zero, every bar, whisker and point, with room above for marks.
fn bar_range(p: &BarPlot) -> (f64, f64) {
    let (mut lo, mut hi) = (0.0f64, 0.0f64);
    for b in p.members.iter().flat_map(|m| m.bars.iter().flatten()) {
        let e = b.whisker.unwrap_or(0.0);
        for v in [b.height - e, b.height + e].into_iter().chain(b.points.iter().copied()) {
            if v.is_finite() {
                lo = lo.min(v);
                hi = hi.max(v);
            }
        }
    }
    let span = (hi - lo).max(1e-6);
    let below = if lo < 0.0 { span * 0.05 } else { 0.0 };
    let above = span * (0.08 + 0.07 * p.marks.len().min(2) as f64);
    (lo - below, hi + above)
}

/// The top of what a bar draws: its height, whisker and points.
fn bar_top(b: &Bar) -> f64 {
    let e = b.whisker.unwrap_or(0.0).max(0.0);
    b.points.iter().copied().filter(|v| v.is_finite()).fold(b.height + e, f64::max)
}

/// A glyph of a legend: a colour swatch or a mark's shape.
#[derive(Clone, Copy)]
enum Glyph {
    Swatch(Rgb),
    Mark(MarkShape),
}

/// Draws `shape` centred at pixel `(x, y)` of `area`.
fn draw_mark_px<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    shape: MarkShape,
    (x, y): (i32, i32),
) -> Result<()> {
    match shape {
        MarkShape::Triangle => area.draw(&TriangleMarker::new((x, y), 7, BLACK.filled())),
        MarkShape::Cross => area.draw(&Cross::new((x, y), 5, BLACK.stroke_width(2))),
    }
    .map_err(err)
}

/// A legend in its own column: a glyph and a name per entry, top to bottom.
fn draw_side_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    entries: &[(String, Glyph)],
) -> Result<()> {
    let font = ("sans-serif", 13).into_font();
    for (k, (name, glyph)) in entries.iter().enumerate() {
        let y = 48 + 20 * k as i32;
        match glyph {
            Glyph::Swatch(c) => {
                area.draw(&Rectangle::new([(4, y - 5), (18, y + 5)], c.filled())).map_err(err)?
            }
            Glyph::Mark(m) => draw_mark_px(area, *m, (11, y))?,
        }
        area.draw(&Text::new(name.clone(), (24, y - 7), font.clone())).map_err(err)?;
    }
    Ok(())
}

/// Draws a grouped bar plot: the axes, then per member its bars, whiskers and points, the
/// marks above their bars, and the legend (inside the plot or in a column on the right).
pub(super) fn draw_bars<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    p: &BarPlot,
) -> Result<()> {
    let (plot_area, side) = match &p.legend {
        BarLegend::Right(w) => {
            let width = area.dim_in_pixel().0;
            let (a, b) = area.split_horizontally(width.saturating_sub(*w));
            (a, Some(b))
        }
        BarLegend::Inside(_) => (area.clone(), None),
    };
    let (lo, hi) = bar_range(p);
    let mut chart = bar_axes(&plot_area, p, (lo, hi))?;
    let slots = Slots { w: 0.8 / p.members.len().max(1) as f64 };
    for (j, member) in p.members.iter().enumerate() {
        draw_member(&mut chart, p, slots, j, member)?;
    }
    // Marks stack above their bar: a bar marked twice (best and loosest) shows both.
    draw_marks(&mut chart, p, slots, (hi - lo) * 0.05)?;
    match (&p.legend, side) {
        (BarLegend::Inside(pos), _) => draw_legend_box(&mut chart, pos)?,
        (BarLegend::Right(_), Some(side)) => {
            let mut entries: Vec<(String, Glyph)> =
                p.members.iter().map(|m| (m.name.clone(), Glyph::Swatch(m.color))).collect();
            entries.extend(p.marks.iter().map(|m| (m.name.clone(), Glyph::Mark(m.shape))));
            draw_side_legend(&side, &entries)?;
        }
        (BarLegend::Right(_), None) => {}
    }
    Ok(())
}

/// Where the bars sit: in category `i`, member `j`'s bar is `w` wide, the group's members side
/// by side over the category's middle 80 %.
#[derive(Clone, Copy)]
struct Slots {
    w: f64,
}

impl Slots {
    /// The left edge of member `j`'s bar in category `i`.
    fn left(self, j: usize, i: usize) -> f64 {
        i as f64 + 0.1 + j as f64 * self.w
    }

    /// The centre of member `j`'s bar in category `i` (its whisker, points and marks).
    fn centre(self, j: usize, i: usize) -> f64 {
        i as f64 + 0.1 + (j as f64 + 0.46) * self.w
    }
}

/// The chart with its caption, one tick per category (labelled with it) and the axis labels.
fn bar_axes<'a, DB: DrawingBackend>(
    plot_area: &'a DrawingArea<DB, Shift>,
    p: &BarPlot,
    (lo, hi): (f64, f64),
) -> Result<TickedChart<'a, DB>> {
    let n = p.categories.len();
    let mut chart = ChartBuilder::on(plot_area)
        .caption(&p.title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(if p.x_label.is_empty() { 40 } else { 55 })
        .y_label_area_size(60)
        .build_cartesian_2d(categorical(n), lo..hi)
        .map_err(err)?;
    let cats = p.categories.clone();
    let fmt = move |x: &f64| category_at(&cats, *x);
    let mut mesh = chart.configure_mesh();
    mesh.disable_x_mesh()
        .light_line_style(WHITE.mix(0.0))
        .x_label_formatter(&fmt)
        .y_desc(&p.y_label)
        .label_style(("sans-serif", TICK_FONT))
        .axis_desc_style(("sans-serif", 16));
    if !p.x_label.is_empty() {
        mesh.x_desc(&p.x_label);
    }
    mesh.draw().map_err(err)?;
    Ok(chart)
}

/// Member `j`'s bars (with a legend entry when the legend is inside), then each bar's whisker
/// and points.
fn draw_member<DB: DrawingBackend>(
    chart: &mut TickedChart<'_, DB>,
    p: &BarPlot,
    slots: Slots,
    j: usize,
    member: &BarMember,
) -> Result<()> {
    let (color, w) = (member.color, slots.w);
    let bars: Vec<(usize, &Bar)> =
        member.bars.iter().enumerate().filter_map(|(i, b)| Some((i, b.as_ref()?))).collect();
    let anno = chart
        .draw_series(bars.iter().map(|&(i, b)| {
            let x = slots.left(j, i);
            Rectangle::new([(x, 0.0), (x + w * 0.92, b.height)], color.filled())
        }))
        .map_err(err)?;
    if matches!(p.legend, BarLegend::Inside(_)) {
        anno.label(&member.name)
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 14, y + 5)], color.filled()));
    }
    for &(i, b) in &bars {
        let x = slots.centre(j, i);
        if let Some(e) = b.whisker.filter(|e| e.is_finite()) {
            draw_whisker(chart, x, (b.height - e, b.height + e), w * 0.2)?;
        }
        let k = b.points.len();
        let spread = w * 0.5 / k.max(1) as f64;
        chart
            .draw_series(b.points.iter().enumerate().map(|(q, &v)| {
                let dx = (q as f64 - (k as f64 - 1.0) / 2.0) * spread;
                Circle::new((x + dx, v), 3, BLACK.mix(0.7).filled())
            }))
            .map_err(err)?;
    }
    Ok(())
}

/// A whisker at `x` from `y0` to `y1`, with caps `cap` wide either side.
fn draw_whisker<DB: DrawingBackend>(
    chart: &mut TickedChart<'_, DB>,
    x: f64,
    (y0, y1): (f64, f64),
    cap: f64,
) -> Result<()> {
    let style = BLACK.stroke_width(2);
    chart
        .draw_series([
            PathElement::new(vec![(x, y0), (x, y1)], style),
            PathElement::new(vec![(x - cap, y0), (x + cap, y0)], style),
            PathElement::new(vec![(x - cap, y1), (x + cap, y1)], style),
        ])
        .map_err(err)?;
    Ok(())
}

/// Every mark above the top of its bar, `lift` higher per mark already on that bar (marks of
/// missing bars are skipped).
fn draw_marks<DB: DrawingBackend>(
    chart: &mut TickedChart<'_, DB>,
    p: &BarPlot,
    slots: Slots,
    lift: f64,
) -> Result<()> {
    let mut stacked: Vec<(usize, usize)> = Vec::new();
    for mark in &p.marks {
        for &(j, i) in &mark.at {
            let Some(b) = p.members.get(j).and_then(|m| m.bars.get(i)).and_then(Option::as_ref)
            else {
                continue;
            };
            let below = stacked.iter().filter(|&&x| x == (j, i)).count() as f64;
            stacked.push((j, i));
            let at = (slots.centre(j, i), bar_top(b) + lift * (1.0 + 1.2 * below));
            match mark.shape {
                MarkShape::Triangle => {
                    chart.draw_series([TriangleMarker::new(at, 7, BLACK.filled())]).map_err(err)?
                }
                MarkShape::Cross => {
                    chart.draw_series([Cross::new(at, 5, BLACK.stroke_width(2))]).map_err(err)?
                }
            };
        }
    }
    Ok(())
}
