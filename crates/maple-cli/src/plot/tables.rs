//! Table-like panels: labelled grids and heatmaps, categorical on both axes.

use anyhow::Result;
use plotters::coord::Shift;
use plotters::prelude::*;

use super::axes::{TICK_FONT, Ticked, categorical, category_at};
use super::{Grid, Heatmap, Rgb, err};

/// The axes of a table-like panel: categorical columns (bottom) and rows (left, the first on
/// top), one tick per label.
fn draw_table_axes<DB: DrawingBackend>(
    chart: &mut ChartContext<'_, DB, Cartesian2d<Ticked, Ticked>>,
    cols: &[String],
    rows: &[String],
    (x_label, y_label): (&str, &str),
) -> Result<()> {
    let cols = cols.to_vec();
    let rows: Vec<String> = rows.iter().rev().cloned().collect();
    let fx = move |x: &f64| category_at(&cols, *x);
    let fy = move |y: &f64| category_at(&rows, *y);
    let mut mesh = chart.configure_mesh();
    mesh.disable_mesh()
        .x_label_formatter(&fx)
        .y_label_formatter(&fy)
        .x_desc(x_label)
        .label_style(("sans-serif", TICK_FONT))
        .axis_desc_style(("sans-serif", 16));
    if !y_label.is_empty() {
        mesh.y_desc(y_label);
    }
    mesh.draw().map_err(err)
}

fn centred(size: u32, color: &Rgb) -> TextStyle<'static> {
    use plotters::style::text_anchor::{HPos, Pos, VPos};
    ("sans-serif", size).into_font().color(color).pos(Pos::new(HPos::Center, VPos::Center))
}

pub(super) fn draw_grid<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, g: &Grid) -> Result<()> {
    let (nr, nc) = (g.rows.len(), g.cols.len());
    let mut chart = ChartBuilder::on(area)
        .caption(&g.title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(175)
        .build_cartesian_2d(categorical(nc), categorical(nr))
        .map_err(err)?;
    draw_table_axes(&mut chart, &g.cols, &g.rows, (&g.x_label, ""))?;
    for (r, row) in g.cells.iter().enumerate() {
        let y = nr.saturating_sub(r + 1) as f64;
        for (c, (text, fill)) in row.iter().enumerate() {
            let x = c as f64;
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(x + 0.04, y + 0.08), (x + 0.96, y + 0.92)],
                    fill.filled(),
                )))
                .map_err(err)?;
            chart
                .draw_series(std::iter::once(Text::new(
                    text.clone(),
                    (x + 0.5, y + 0.5),
                    centred(16, &WHITE),
                )))
                .map_err(err)?;
        }
    }
    Ok(())
}

/// Light (low) to dark (high) blue; the ink that reads on it.
fn heat_colour(t: f64) -> (Rgb, Rgb) {
    let t = if t.is_finite() { t.clamp(0.0, 1.0) } else { 0.0 };
    let (lo, hi) = ((239.0, 243.0, 255.0), (8.0, 69.0, 148.0));
    let mix = |a: f64, b: f64| (a + (b - a) * t).round() as u8;
    let fill = RGBColor(mix(lo.0, hi.0), mix(lo.1, hi.1), mix(lo.2, hi.2));
    (fill, if t > 0.55 { WHITE } else { BLACK })
}

pub(super) fn draw_heatmap<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    h: &Heatmap,
) -> Result<()> {
    let (nr, nc) = (h.rows.len(), h.cols.len());
    let longest = h.rows.iter().map(|r| r.chars().count()).max().unwrap_or(1) as u32;
    let mut chart = ChartBuilder::on(area)
        .caption(&h.title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(50)
        .y_label_area_size(30 + 8 * longest + if h.y_label.is_empty() { 0 } else { 24 })
        .build_cartesian_2d(categorical(nc), categorical(nr))
        .map_err(err)?;
    draw_table_axes(&mut chart, &h.cols, &h.rows, (&h.x_label, &h.y_label))?;
    let values = h.cells.iter().flatten().flatten().map(|c| c.value).filter(|v| v.is_finite());
    let (vmin, vmax) =
        values.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
    let row_px = chart.plotting_area().dim_in_pixel().1 as f64 / nr.max(1) as f64;
    let line = (17.0 / row_px.max(1.0)).min(0.3);
    for (r, row) in h.cells.iter().enumerate() {
        let y = nr.saturating_sub(r + 1) as f64;
        for (c, cell) in row.iter().enumerate() {
            let x = c as f64;
            let (fill, ink, lines, outline) = match cell {
                Some(cell) => {
                    let t = if vmax > vmin { (cell.value - vmin) / (vmax - vmin) } else { 0.5 };
                    let (fill, ink) = heat_colour(t);
                    (fill, ink, cell.lines.clone(), cell.outline)
                }
                None => (RGBColor(225, 225, 225), BLACK, vec!["–".to_string()], false),
            };
            let (x0, y0, x1, y1) = (x + 0.03, y + 0.05, x + 0.97, y + 0.95);
            chart
                .draw_series(std::iter::once(Rectangle::new([(x0, y0), (x1, y1)], fill.filled())))
                .map_err(err)?;
            if outline {
                chart
                    .draw_series(std::iter::once(Rectangle::new(
                        [(x0, y0), (x1, y1)],
                        BLACK.stroke_width(4),
                    )))
                    .map_err(err)?;
            }
            let k = lines.len() as f64;
            chart
                .draw_series(lines.into_iter().enumerate().map(|(q, text)| {
                    let dy = ((k - 1.0) / 2.0 - q as f64) * line;
                    Text::new(text, (x + 0.5, y + 0.5 + dy), centred(14, &ink))
                }))
                .map_err(err)?;
        }
    }
    Ok(())
}
