//! Axes ticked only where told: the centres of categories (bar plots, grids, heatmaps) and
//! integer epochs.

use plotters::coord::ranged1d::{KeyPointHint, NoDefaultFormatting, ValueFormatter};
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

/// Font size of every tick label.
pub const TICK_FONT: u32 = 14;

/// A continuous axis ticked where it is told (the centres of categories, integer epochs), and
/// nowhere else.
#[derive(Clone)]
pub(super) struct Ticked {
    range: RangedCoordf64,
    ticks: Vec<f64>,
}

impl Ticked {
    pub(super) fn new(lo: f64, hi: f64, ticks: Vec<f64>) -> Self {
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
pub(super) fn categorical(n: usize) -> Ticked {
    Ticked::new(0.0, n.max(1) as f64, (0..n).map(|i| i as f64 + 0.5).collect())
}

/// The label of the category centred at `x` (empty anywhere else).
pub(super) fn category_at(labels: &[String], x: f64) -> String {
    let k = (x - 0.5).round();
    if (x - 0.5 - k).abs() > 1e-6 || k < 0.0 {
        return String::new();
    }
    labels.get(k as usize).cloned().unwrap_or_default()
}

/// A chart on a [`Ticked`] x axis and a continuous y axis (line and bar plots).
pub(super) type TickedChart<'a, DB> = ChartContext<'a, DB, Cartesian2d<Ticked, RangedCoordf64>>;

/// The series' legend as a box inside the plot at `pos` (line plots, bar plots with
/// `BarLegend::Inside`).
pub(super) fn draw_legend_box<'a, DB: DrawingBackend + 'a>(
    chart: &mut TickedChart<'a, DB>,
    pos: &SeriesLabelPosition,
) -> anyhow::Result<()> {
    chart
        .configure_series_labels()
        .position(pos.clone())
        .label_font(("sans-serif", 14))
        .background_style(WHITE.mix(0.7))
        .border_style(BLACK.mix(0.4))
        .draw()
        .map_err(super::err)?;
    Ok(())
}
