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
use plotters::prelude::*;
use std::path::Path;
use std::sync::Once;

mod axes;
mod bars;
mod line;
mod tables;

#[cfg(test)]
use axes::TICK_FONT;
use bars::draw_bars;
use line::draw_line;
use tables::{draw_grid, draw_heatmap};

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

/// Its nine colours but grey, for curves drawn beside grey reference lines (the data level, an
/// anchor curve).
pub const CURVES: [Rgb; 9] =
    [TAB10[0], TAB10[1], TAB10[2], TAB10[3], TAB10[4], TAB10[5], TAB10[6], TAB10[8], TAB10[9]];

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
