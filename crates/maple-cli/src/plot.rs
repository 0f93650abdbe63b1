//! Small reusable plotting: multi-panel figures of line plots (mean curves with shaded bands,
//! dashed reference lines, step lines), grouped bar plots (whiskers, the points each bar
//! summarises, marks over chosen bars), labelled grids and heatmaps, each written as SVG and PNG.
//! The x axis of a bar plot and both axes of a grid or heatmap are categorical: one tick per
//! category, at its centre, labelled with it; a line plot's x axis is continuous.
//!
//! Built on `plotters` without system fonts: the PNG backend draws text with DejaVu Sans,
//! embedded in the binary (`assets/DejaVuSans.ttf`, Bitstream Vera licence beside it), so a
//! fresh machine needs no fontconfig; the SVG names the `sans-serif` family and leaves
//! rendering to the viewer.

use anyhow::{Context, Result, anyhow};
use plotters::coord::Shift;
use plotters::coord::ranged1d::{KeyPointHint, NoDefaultFormatting, ValueFormatter};
use plotters::coord::types::RangedCoordf64;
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
    /// A continuous integer x axis (time steps, epochs): ticks at every integer up to 11 of
    /// them, at a round integer step (1, 2, 5 × 10^k) beyond, never between integers.
    pub integer_x: bool,
}

/// One bar: its height (a mean, say), an optional whisker (± that much: a standard error) and
/// the values it summarises, drawn as points over it (the seeds).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Bar {
    /// Height.
    pub height: f64,
    /// Half-length of the whisker; `None` = no whisker.
    pub whisker: Option<f64>,
    /// Values drawn as points over the bar.
    pub points: Vec<f64>,
}

impl Bar {
    /// A bar with no whisker and no points.
    pub fn plain(height: f64) -> Self {
        Bar { height, ..Bar::default() }
    }
}

/// One member of every group of a bar plot: a legend entry and its bar in each category.
#[derive(Clone, Debug)]
pub struct BarMember {
    /// Legend entry.
    pub name: String,
    /// Colour.
    pub color: Rgb,
    /// Its bar per category; `None` = nothing to draw there (a cell never run).
    pub bars: Vec<Option<Bar>>,
}

impl BarMember {
    /// Plain bars of the given heights, one per category.
    pub fn plain(name: impl Into<String>, color: Rgb, heights: &[f64]) -> Self {
        BarMember {
            name: name.into(),
            color,
            bars: heights.iter().map(|&h| Some(Bar::plain(h))).collect(),
        }
    }
}

/// How a bar mark is drawn.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MarkShape {
    /// A filled black triangle.
    Triangle,
    /// A black cross.
    Cross,
}

/// A marker drawn above chosen bars, with its own legend entry (the best setting, say).
#[derive(Clone, Debug)]
pub struct BarMark {
    /// Legend entry.
    pub name: String,
    /// Shape.
    pub shape: MarkShape,
    /// The bars it marks: `(member, category)`.
    pub at: Vec<(usize, usize)>,
}

/// Where a bar plot's legend goes.
#[derive(Clone, Debug)]
pub enum BarLegend {
    /// Inside the plotting area.
    Inside(LegendPos),
    /// In a column of this many pixels right of the plot (clear of the bars).
    Right(u32),
}

/// Grouped bars: one group per category (a categorical x axis: one tick per category, labelled
/// with it), one bar per member.
#[derive(Clone, Debug)]
pub struct BarPlot {
    /// Panel title.
    pub title: String,
    /// X-axis label (empty = none).
    pub x_label: String,
    /// Y-axis label.
    pub y_label: String,
    /// Category names (x axis), in drawing order.
    pub categories: Vec<String>,
    /// The members (the bars of each group, in order).
    pub members: Vec<BarMember>,
    /// Markers over chosen bars.
    pub marks: Vec<BarMark>,
    /// Legend placement.
    pub legend: BarLegend,
}

/// One cell of a heatmap: the value its colour shows and the lines written in it.
#[derive(Clone, Debug, PartialEq)]
pub struct HeatCell {
    /// The value (colours the cell on the panel's scale).
    pub value: f64,
    /// Lines of text, top to bottom.
    pub lines: Vec<String>,
    /// Drawn with a thick black border.
    pub outline: bool,
}

/// A heatmap over two categorical axes: a cell per (row, column), its colour the value on a
/// light-to-dark scale over the panel's values.
#[derive(Clone, Debug)]
pub struct Heatmap {
    /// Panel title.
    pub title: String,
    /// X-axis label (under the column labels).
    pub x_label: String,
    /// Y-axis label (left of the row labels; empty = none).
    pub y_label: String,
    /// Column labels (bottom), left to right.
    pub cols: Vec<String>,
    /// Row labels (left), top to bottom.
    pub rows: Vec<String>,
    /// `cells[row][col]`; `None` = nothing there (drawn grey with a dash).
    pub cells: Vec<Vec<Option<HeatCell>>>,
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
    /// A heatmap.
    Heatmap(Heatmap),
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
            top.titled(&self.title, title_font(&top, &self.title)).map_err(err)?;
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
                Panel::Heatmap(p) => draw_heatmap(area, p)?,
            }
        }
        Ok(())
    }
}

/// The figure title's font: 24 px, smaller (down to 12) where the title would not fit the width.
fn title_font<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, title: &str) -> FontDesc<'static> {
    let room = area.dim_in_pixel().0.saturating_sub(16);
    (12..=24)
        .rev()
        .map(|size| ("sans-serif", size).into_font())
        .find(|f| {
            let style: TextStyle = f.clone().into();
            area.estimate_text_size(title, &style).is_ok_and(|(w, _)| w <= room)
        })
        .unwrap_or_else(|| ("sans-serif", 12).into_font())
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

/// Ticks of a continuous integer axis (epochs, time steps): every integer of `[x0, x1]` up to
/// 11 of them, else the multiples of the smallest step of 1, 2, 5 × 10^k that leaves at most 11.
fn integer_ticks(x0: f64, x1: f64) -> Vec<f64> {
    let (lo, hi) = (x0.ceil(), x1.floor());
    if !(lo.is_finite() && hi.is_finite()) || hi < lo {
        return Vec::new();
    }
    let mut steps = (0..60).flat_map(|k| [1.0, 2.0, 5.0].map(|m| m * 10f64.powi(k)));
    let step = steps.find(|s| (hi - lo) / s <= 10.0).unwrap_or((hi - lo).max(1.0));
    let first = (lo / step).ceil() * step;
    (0..).map(|k| first + k as f64 * step).take_while(|x| *x <= hi).collect()
}

fn draw_line<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, p: &LinePlot) -> Result<()> {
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

/// Font size of every tick label.
pub const TICK_FONT: u32 = 14;

/// A continuous axis ticked where it is told (the centres of categories, integer epochs), and
/// nowhere else.
#[derive(Clone)]
struct Ticked {
    range: RangedCoordf64,
    ticks: Vec<f64>,
}

impl Ticked {
    fn new(lo: f64, hi: f64, ticks: Vec<f64>) -> Self {
        Ticked { range: (lo..hi).into(), ticks }
    }
}

impl Ranged for Ticked {
    type FormatOption = NoDefaultFormatting;
    type ValueType = f64;

    fn map(&self, value: &f64, limit: (i32, i32)) -> i32 {
        self.range.map(value, limit)
    }

    fn key_points<Hint: KeyPointHint>(&self, hint: Hint) -> Vec<f64> {
        // The ticks are the bold points; no light mesh lines between them.
        if hint.weight().allow_light_points() { Vec::new() } else { self.ticks.clone() }
    }

    fn range(&self) -> std::ops::Range<f64> {
        self.range.range()
    }
}

impl ValueFormatter<f64> for Ticked {
    fn format(value: &f64) -> String {
        RangedCoordf64::format(value)
    }
}

/// A categorical axis of `n` categories: the range `0..n`, category `i` centred at `i + 0.5`,
/// with one tick at each centre and none between (no value that was not given gets a tick).
fn categorical(n: usize) -> Ticked {
    Ticked::new(0.0, n.max(1) as f64, (0..n).map(|i| i as f64 + 0.5).collect())
}

/// The label of the category centred at `x` (empty anywhere else).
fn category_at(labels: &[String], x: f64) -> String {
    let k = (x - 0.5).round();
    if (x - 0.5 - k).abs() > 1e-6 || k < 0.0 {
        return String::new();
    }
    labels.get(k as usize).cloned().unwrap_or_default()
}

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

fn draw_bars<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, p: &BarPlot) -> Result<()> {
    let (plot_area, side) = match &p.legend {
        BarLegend::Right(w) => {
            let width = area.dim_in_pixel().0;
            let (a, b) = area.split_horizontally(width.saturating_sub(*w));
            (a, Some(b))
        }
        BarLegend::Inside(_) => (area.clone(), None),
    };
    let (lo, hi) = bar_range(p);
    let n = p.categories.len();
    let mut chart = ChartBuilder::on(&plot_area)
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
    let w = 0.8 / p.members.len().max(1) as f64;
    let centre = |j: usize, i: usize| i as f64 + 0.1 + (j as f64 + 0.46) * w;
    for (j, member) in p.members.iter().enumerate() {
        let color = member.color;
        let bars: Vec<(usize, &Bar)> =
            member.bars.iter().enumerate().filter_map(|(i, b)| Some((i, b.as_ref()?))).collect();
        let anno = chart
            .draw_series(bars.iter().map(|&(i, b)| {
                let x = i as f64 + 0.1 + j as f64 * w;
                Rectangle::new([(x, 0.0), (x + w * 0.92, b.height)], color.filled())
            }))
            .map_err(err)?;
        if matches!(p.legend, BarLegend::Inside(_)) {
            anno.label(&member.name).legend(move |(x, y)| {
                Rectangle::new([(x, y - 5), (x + 14, y + 5)], color.filled())
            });
        }
        for &(i, b) in &bars {
            let x = centre(j, i);
            if let Some(e) = b.whisker.filter(|e| e.is_finite()) {
                let (y0, y1, cap) = (b.height - e, b.height + e, w * 0.2);
                let style = BLACK.stroke_width(2);
                chart
                    .draw_series([
                        PathElement::new(vec![(x, y0), (x, y1)], style),
                        PathElement::new(vec![(x - cap, y0), (x + cap, y0)], style),
                        PathElement::new(vec![(x - cap, y1), (x + cap, y1)], style),
                    ])
                    .map_err(err)?;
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
    }
    // Marks stack above their bar: a bar marked twice (best and loosest) shows both.
    let lift = (hi - lo) * 0.05;
    let mut stacked: Vec<(usize, usize)> = Vec::new();
    for mark in &p.marks {
        for &(j, i) in &mark.at {
            let Some(b) = p.members.get(j).and_then(|m| m.bars.get(i)).and_then(Option::as_ref)
            else {
                continue;
            };
            let below = stacked.iter().filter(|&&x| x == (j, i)).count() as f64;
            stacked.push((j, i));
            let at = (centre(j, i), bar_top(b) + lift * (1.0 + 1.2 * below));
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
    match (&p.legend, side) {
        (BarLegend::Inside(pos), _) => {
            chart
                .configure_series_labels()
                .position(pos.clone())
                .label_font(("sans-serif", 14))
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK.mix(0.4))
                .draw()
                .map_err(err)?;
        }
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

fn draw_grid<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, g: &Grid) -> Result<()> {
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

fn draw_heatmap<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, h: &Heatmap) -> Result<()> {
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

/// The tick labels of an SVG that [`Figure::save`] wrote, in drawing order: `(x axes, y axes)`.
/// Tests read figures back with it: a tick label is a text of the tick font, centred under a
/// tick (x) or right-aligned beside one (y); titles, legends and cell texts are not.
#[cfg(test)]
pub fn svg_tick_labels(svg: &str) -> (Vec<String>, Vec<String>) {
    let size = format!("font-size=\"{}\"", f64::from(TICK_FONT) / 1.24);
    let unescape = |t: &str| {
        t.replace("&lt;", "<").replace("&gt;", ">").replace("&quot;", "\"").replace("&amp;", "&")
    };
    let (mut xs, mut ys) = (Vec::new(), Vec::new());
    for piece in svg.split("<text ").skip(1) {
        let Some((attrs, rest)) = piece.split_once('>') else { continue };
        let text = unescape(rest.split("</text>").next().unwrap_or("").trim());
        if !attrs.contains(&size) {
            continue;
        }
        if attrs.contains("text-anchor=\"middle\"") && attrs.contains("dy=\"0.76em\"") {
            xs.push(text);
        } else if attrs.contains("text-anchor=\"end\"") && attrs.contains("dy=\"0.5ex\"") {
            ys.push(text);
        }
    }
    (xs, ys)
}

#[cfg(test)]
mod tests;
