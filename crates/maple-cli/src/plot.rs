//! Small reusable plotting: multi-panel figures of line plots (mean curves with shaded bands,
//! dashed reference lines, step lines), grouped bar plots and labelled grids, each written as
//! SVG and PNG.
//!
//! Built on `plotters` without system fonts: the PNG backend draws text with DejaVu Sans,
//! embedded in the binary (`assets/DejaVuSans.ttf`, Bitstream Vera licence beside it), so a
//! fresh machine needs no fontconfig; the SVG names the `sans-serif` family and leaves
//! rendering to the viewer.

use anyhow::{Context, Result, anyhow};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;
use std::sync::Once;

/// A colour.
pub type Rgb = RGBColor;

/// The Tableau 10 palette, readable on white, for plots with many curves.
pub const TAB10: [Rgb; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// Its first six colours: the palette of the plots with a few curves.
pub const PALETTE: [Rgb; 6] = [TAB10[0], TAB10[1], TAB10[2], TAB10[3], TAB10[4], TAB10[5]];

/// A neutral grey for reference lines (data levels, bounds).
pub const GREY: Rgb = RGBColor(110, 110, 110);

/// How a series is drawn.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Style {
    /// Solid line through the points.
    Line,
    /// Dashed line through the points.
    Dashed,
    /// Piecewise-constant: holds each value until the next x (a step plot).
    #[allow(dead_code)] // part of the reusable API; `treasure` draws no step plot
    Step,
}

/// One curve.
#[derive(Clone, Debug)]
pub struct Series {
    /// Legend entry.
    pub name: String,
    /// Points `(x, y)`.
    pub points: Vec<(f64, f64)>,
    /// Optional shaded band `(lo, hi)` per point (e.g. mean ± standard error).
    pub band: Option<Vec<(f64, f64)>>,
    /// Colour.
    pub color: Rgb,
    /// Drawing style.
    pub style: Style,
    /// Draw a marker at every point.
    pub markers: bool,
}

impl Series {
    /// A solid line with no band.
    pub fn line(name: impl Into<String>, points: Vec<(f64, f64)>, color: Rgb) -> Self {
        Series { name: name.into(), points, band: None, color, style: Style::Line, markers: false }
    }
}

/// A horizontal dashed reference line.
#[derive(Clone, Debug)]
pub struct RefLine {
    /// Legend entry.
    pub name: String,
    /// Height.
    pub y: f64,
    /// Colour.
    pub color: Rgb,
}

/// Where the legend goes.
pub use plotters::chart::SeriesLabelPosition as LegendPos;

/// A line plot.
#[derive(Clone, Debug)]
pub struct LinePlot {
    /// Panel title.
    pub title: String,
    /// X-axis label.
    pub x_label: String,
    /// Y-axis label.
    pub y_label: String,
    /// Curves.
    pub series: Vec<Series>,
    /// Dashed horizontal references.
    pub ref_lines: Vec<RefLine>,
    /// Y range; `None` = from the data with 5% padding.
    pub y_range: Option<(f64, f64)>,
    /// Legend position.
    pub legend: LegendPos,
    /// Integer x ticks (e.g. time steps, epochs) instead of automatic ticks: at every integer up
    /// to 11 ticks, at a round integer step beyond.
    pub integer_x: bool,
}

/// Grouped bars: one group per category, one bar per member.
#[derive(Clone, Debug)]
pub struct BarPlot {
    /// Panel title.
    pub title: String,
    /// Y-axis label.
    pub y_label: String,
    /// Category names (x axis).
    pub categories: Vec<String>,
    /// `(name, colour, value per category)`.
    pub members: Vec<(String, Rgb, Vec<f64>)>,
    /// Legend position.
    pub legend: LegendPos,
}

/// A table of coloured, labelled cells (e.g. actions per step per policy).
#[derive(Clone, Debug)]
pub struct Grid {
    /// Panel title.
    pub title: String,
    /// Row labels (left).
    pub rows: Vec<String>,
    /// Column labels (bottom).
    pub cols: Vec<String>,
    /// X-axis label (under the column labels).
    pub x_label: String,
    /// `cells[row][col] = (text, fill)`.
    pub cells: Vec<Vec<(String, Rgb)>>,
}

/// One panel of a figure.
#[derive(Clone, Debug)]
pub enum Panel {
    /// A line plot.
    Line(LinePlot),
    /// A bar plot.
    Bars(BarPlot),
    /// A grid.
    Grid(Grid),
}

/// A figure: panels laid out in `cols` columns, with an overall title.
#[derive(Clone, Debug)]
pub struct Figure {
    /// Overall title (empty = none).
    pub title: String,
    /// Panels, row-major.
    pub panels: Vec<Panel>,
    /// Columns of the layout.
    pub cols: usize,
    /// Size of one panel in pixels.
    pub panel_size: (u32, u32),
}

static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");
static REGISTER: Once = Once::new();

fn register_font() {
    REGISTER.call_once(|| {
        // The bytes are a valid TTF shipped with the crate; a failure would be a packaging bug,
        // and text would then be missing from PNGs only.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

fn err<E: std::fmt::Debug>(e: E) -> anyhow::Error {
    anyhow!("plotting failed: {e:?}")
}

impl Figure {
    /// Writes `stem.svg` and `stem.png`.
    pub fn save(&self, stem: &Path) -> Result<()> {
        register_font();
        let rows = self.panels.len().div_ceil(self.cols.max(1)) as u32;
        let title_h = if self.title.is_empty() { 0 } else { 40 };
        let size = (self.panel_size.0 * self.cols as u32, self.panel_size.1 * rows + title_h);
        let svg = stem.with_extension("svg");
        {
            let root = SVGBackend::new(&svg, size).into_drawing_area();
            self.draw(&root, rows, title_h)?;
            root.present().map_err(err).with_context(|| format!("writing {}", svg.display()))?;
        }
        let png = stem.with_extension("png");
        {
            let root = BitMapBackend::new(&png, size).into_drawing_area();
            self.draw(&root, rows, title_h)?;
            root.present().map_err(err).with_context(|| format!("writing {}", png.display()))?;
        }
        Ok(())
    }

    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
        rows: u32,
        title_h: u32,
    ) -> Result<()> {
        root.fill(&WHITE).map_err(err)?;
        let body = if title_h > 0 {
            let (top, body) = root.split_vertically(title_h);
            top.titled(&self.title, ("sans-serif", 24).into_font()).map_err(err)?;
            body
        } else {
            root.clone()
        };
        let areas = body.split_evenly((rows as usize, self.cols.max(1)));
        for (panel, area) in self.panels.iter().zip(areas.iter()) {
            match panel {
                Panel::Line(p) => draw_line(area, p)?,
                Panel::Bars(p) => draw_bars(area, p)?,
                Panel::Grid(p) => draw_grid(area, p)?,
            }
        }
        Ok(())
    }
}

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

fn draw_line<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, p: &LinePlot) -> Result<()> {
    let ((x0, x1), (y0, y1)) = data_range(p);
    let mut chart = ChartBuilder::on(area)
        .caption(&p.title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(err)?;
    let mut mesh = chart.configure_mesh();
    if p.integer_x {
        // At most 11 ticks: plotters then steps by 1, 2, 5, 10, … — integers for any range.
        let ticks = ((x1 - x0).round() as usize + 1).min(11);
        mesh.x_labels(ticks).x_label_formatter(&|x| format!("{x:.0}"));
    }
    mesh.x_desc(&p.x_label)
        .y_desc(&p.y_label)
        .label_style(("sans-serif", 14))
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

fn draw_bars<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, p: &BarPlot) -> Result<()> {
    let vals = p.members.iter().flat_map(|m| m.2.iter().copied());
    let (lo, hi) = vals.fold((0.0f64, 0.0f64), |(a, b), v| (a.min(v), b.max(v)));
    let pad = ((hi - lo) * 0.08).max(1e-6);
    let n = p.categories.len();
    let m = p.members.len().max(1);
    let mut chart = ChartBuilder::on(area)
        .caption(&p.title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..n as f64, (lo - pad)..(hi + pad))
        .map_err(err)?;
    let cats = p.categories.clone();
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(n * 2 + 1)
        .x_label_formatter(&move |x| {
            let k = (*x - 0.5).round();
            if (x - 0.5 - k).abs() < 1e-6 && k >= 0.0 && (k as usize) < cats.len() {
                cats[k as usize].clone()
            } else {
                String::new()
            }
        })
        .y_desc(&p.y_label)
        .label_style(("sans-serif", 14))
        .axis_desc_style(("sans-serif", 16))
        .draw()
        .map_err(err)?;
    let w = 0.8 / m as f64;
    for (j, (name, color, values)) in p.members.iter().enumerate() {
        let color = *color;
        chart
            .draw_series(values.iter().enumerate().map(|(i, &v)| {
                let x = i as f64 + 0.1 + j as f64 * w;
                Rectangle::new([(x, 0.0), (x + w * 0.92, v)], color.filled())
            }))
            .map_err(err)?
            .label(name)
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 14, y + 5)], color.filled()));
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

fn draw_grid<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, g: &Grid) -> Result<()> {
    let (nr, nc) = (g.rows.len(), g.cols.len().max(1));
    let mut chart = ChartBuilder::on(area)
        .caption(&g.title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(175)
        .build_cartesian_2d(0.0..nc as f64, 0.0..nr as f64)
        .map_err(err)?;
    let (cols, rows) = (g.cols.clone(), g.rows.clone());
    let at = |labels: Vec<String>, x: f64, flip: bool| {
        let k = (x - 0.5).round();
        if (x - 0.5 - k).abs() > 1e-6 || k < 0.0 || k as usize >= labels.len() {
            return String::new();
        }
        let i = if flip { labels.len() - 1 - k as usize } else { k as usize };
        labels[i].clone()
    };
    chart
        .configure_mesh()
        .disable_mesh()
        .x_labels(nc * 2 + 1)
        .y_labels(nr * 2 + 1)
        .x_label_formatter(&move |x| at(cols.clone(), *x, false))
        .y_label_formatter(&move |y| at(rows.clone(), *y, true))
        .x_desc(&g.x_label)
        .label_style(("sans-serif", 15))
        .axis_desc_style(("sans-serif", 16))
        .draw()
        .map_err(err)?;
    for (r, row) in g.cells.iter().enumerate() {
        let y = (nr - 1 - r) as f64;
        for (c, (text, fill)) in row.iter().enumerate() {
            let x = c as f64;
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(x + 0.04, y + 0.08), (x + 0.96, y + 0.92)],
                    fill.filled(),
                )))
                .map_err(err)?;
            let style = ("sans-serif", 16).into_font().color(&WHITE).pos(
                plotters::style::text_anchor::Pos::new(
                    plotters::style::text_anchor::HPos::Center,
                    plotters::style::text_anchor::VPos::Center,
                ),
            );
            chart
                .draw_series(std::iter::once(Text::new(text.clone(), (x + 0.5, y + 0.5), style)))
                .map_err(err)?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_svg_and_png_for_every_panel_kind() {
        let dir = std::env::temp_dir().join(format!("maple-plot-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut s = Series::line("a", vec![(0.0, 1.0), (1.0, 2.0), (2.0, 1.5)], PALETTE[0]);
        s.band = Some(vec![(0.5, 1.5), (1.5, 2.5), (1.0, 2.0)]);
        let mut st = Series::line("b", vec![(0.0, 0.0), (1.0, 1.0), (2.0, 0.5)], PALETTE[1]);
        st.style = Style::Step;
        let fig = Figure {
            title: "test".into(),
            cols: 3,
            panel_size: (300, 240),
            panels: vec![
                Panel::Line(LinePlot {
                    title: "lines".into(),
                    x_label: "x".into(),
                    y_label: "y".into(),
                    series: vec![s, st],
                    ref_lines: vec![RefLine { name: "ref".into(), y: 2.2, color: PALETTE[2] }],
                    y_range: None,
                    legend: LegendPos::LowerRight,
                    integer_x: false,
                }),
                Panel::Bars(BarPlot {
                    title: "bars".into(),
                    y_label: "v".into(),
                    categories: vec!["p".into(), "q".into()],
                    members: vec![("m".into(), PALETTE[3], vec![1.0, -2.0])],
                    legend: LegendPos::UpperRight,
                }),
                Panel::Grid(Grid {
                    title: "grid".into(),
                    rows: vec!["r0".into()],
                    cols: vec!["0".into(), "1".into()],
                    x_label: "step".into(),
                    cells: vec![vec![("↑".into(), PALETTE[1]), ("→".into(), PALETTE[0])]],
                }),
            ],
        };
        fig.save(&dir.join("fig")).unwrap();
        let svg = std::fs::read_to_string(dir.join("fig.svg")).unwrap();
        assert!(svg.contains("lines") && svg.contains("bars"));
        let png = std::fs::read(dir.join("fig.png")).unwrap();
        assert_eq!(&png[1..4], b"PNG");
        std::fs::remove_dir_all(&dir).ok();
    }
}
