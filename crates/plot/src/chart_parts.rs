//! What every chart is made of besides its data: colours and text sizes, the title, the
//! legend (wrapped to the chart's width), axes with readable ticks and value labels.

use crate::Rgb;
use crate::canvas::Canvas;
use crate::font::{text_height, text_width};
use std::io;

pub(crate) const WHITE: Rgb = [255, 255, 255];
pub(crate) const INK: Rgb = [33, 33, 33];
pub(crate) const AXIS: Rgb = [90, 90, 90];
pub(crate) const GRID: Rgb = [228, 228, 228];
/// Band background where a timeline row has no span.
pub(crate) const EMPTY_BAND: Rgb = [242, 242, 242];

/// Text sizes: titles, then everything else (tick labels, legends, axis names). Scale 2
/// makes a 10×14-pixel glyph, the smallest that stays readable in a scaled-down figure.
pub(crate) const TITLE_SCALE: u32 = 3;
pub(crate) const LABEL_SCALE: u32 = 2;
pub(crate) const TITLE_TOP: i32 = 14;
pub(crate) const LEGEND_TOP: i32 = 50;
pub(crate) const LEGEND_LINE: i32 = 24;

/// Chart width; every chart uses it so figures line up in a report.
pub(crate) const CHART_WIDTH: u32 = 1200;

pub(crate) fn label_width(text: &str) -> i32 {
    text_width(text, LABEL_SCALE) as i32
}

pub(crate) fn label_height() -> i32 {
    text_height(LABEL_SCALE) as i32
}

/// Draws `text` horizontally centred on `cx`, kept inside the canvas when it fits.
pub(crate) fn text_centred(
    canvas: &mut Canvas,
    cx: i32,
    y: i32,
    text: &str,
    colour: Rgb,
    scale: u32,
) {
    let w = text_width(text, scale) as i32;
    let max_left = canvas.width() as i32 - w;
    let left = (cx - w / 2).min(max_left).max(0);
    canvas.text(left, y, text, colour, scale);
}

/// Draws `text` so that it ends at `right`.
pub(crate) fn text_right(
    canvas: &mut Canvas,
    right: i32,
    y: i32,
    text: &str,
    colour: Rgb,
    scale: u32,
) {
    canvas.text(
        right - text_width(text, scale) as i32,
        y,
        text,
        colour,
        scale,
    );
}

pub(crate) fn draw_title(canvas: &mut Canvas, title: &str) {
    let cx = canvas.width() as i32 / 2;
    text_centred(canvas, cx, TITLE_TOP, title, INK, TITLE_SCALE);
}

/// White or black, whichever reads better on `background` (by Rec. 601 luma).
pub(crate) fn contrasting_ink(background: Rgb) -> Rgb {
    let [r, g, b] = background.map(f64::from);
    if 0.299 * r + 0.587 * g + 0.114 * b > 150.0 {
        INK
    } else {
        WHITE
    }
}

/// Maps `v` from the data interval `d0..d1` onto the pixel interval `p0..p1`. Results are
/// clamped far outside any canvas, so that wild values cannot overflow later arithmetic.
pub(crate) fn map_to_px(v: f64, (d0, d1): (f64, f64), (p0, p1): (i32, i32)) -> i32 {
    let p = p0 as f64 + (v - d0) / (d1 - d0) * (p1 - p0) as f64;
    p.round().clamp(-1.0e6, 1.0e6) as i32
}

/// How a legend entry shows its series.
#[derive(Clone, Copy)]
pub(crate) enum LegendMark {
    Swatch,
    Line,
    Dashed,
}

pub(crate) struct LegendEntry<'a> {
    pub(crate) label: &'a str,
    pub(crate) colour: Rgb,
    pub(crate) mark: LegendMark,
}

pub(crate) const LEGEND_MARK_WIDTH: i32 = 28;
pub(crate) const LEGEND_MARK_GAP: i32 = 8;
pub(crate) const LEGEND_ENTRY_GAP: i32 = 28;

/// Places legend entries left to right, wrapping at `max_width`: each entry's x offset
/// and line number. Charts lay out the legend before allocating the canvas, because the
/// number of lines decides where the plot starts.
pub(crate) fn legend_layout(entries: &[LegendEntry], max_width: i32) -> Vec<(i32, i32)> {
    let mut placed = Vec::with_capacity(entries.len());
    let (mut x, mut line) = (0, 0);
    for entry in entries {
        let w = LEGEND_MARK_WIDTH + LEGEND_MARK_GAP + label_width(entry.label);
        if x > 0 && x + w > max_width {
            x = 0;
            line += 1;
        }
        placed.push((x, line));
        x += w + LEGEND_ENTRY_GAP;
    }
    placed
}

pub(crate) fn legend_lines(layout: &[(i32, i32)]) -> i32 {
    layout.last().map_or(0, |&(_, line)| line + 1)
}

pub(crate) fn draw_legend(
    canvas: &mut Canvas,
    entries: &[LegendEntry],
    layout: &[(i32, i32)],
    left: i32,
    top: i32,
) {
    let h = label_height();
    for (entry, &(dx, line)) in entries.iter().zip(layout) {
        let x = left + dx;
        let y = top + line * LEGEND_LINE;
        let mid = y + h / 2;
        match entry.mark {
            LegendMark::Swatch => {
                canvas.fill_rect(x, y, LEGEND_MARK_WIDTH, h, entry.colour);
            }
            LegendMark::Line => {
                canvas.fill_rect(x, mid - 1, LEGEND_MARK_WIDTH, 3, entry.colour);
            }
            LegendMark::Dashed => {
                for dy in [-1, 0] {
                    let right = x + LEGEND_MARK_WIDTH - 1;
                    canvas.dashed_hline(x, right, mid + dy, 6, 5, entry.colour);
                }
            }
        }
        let text_x = x + LEGEND_MARK_WIDTH + LEGEND_MARK_GAP;
        canvas.text(text_x, y, entry.label, INK, LABEL_SCALE);
    }
}

/// Tick positions on a "nice" step (1, 2 or 5 times a power of ten), with the number of
/// decimals that labels on that step need.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Ticks {
    pub(crate) step: f64,
    pub(crate) decimals: usize,
    pub(crate) values: Vec<f64>,
}

impl Ticks {
    pub(crate) fn label(&self, v: f64) -> String {
        let s = format!("{:.*}", self.decimals, v);
        // A tick just below zero formats as "-0" or "-0.0"; that is zero.
        if s.starts_with('-') && s[1..].chars().all(|c| c == '0' || c == '.') {
            s[1..].to_string()
        } else {
            s
        }
    }

    pub(crate) fn widest_label(&self) -> i32 {
        self.values
            .iter()
            .map(|&v| label_width(&self.label(v)))
            .max()
            .unwrap_or(0)
    }
}

/// The nice step for about `target` intervals over `range` (> 0), and its decimals.
pub(crate) fn nice_step(range: f64, target: usize) -> (f64, usize) {
    let raw = range / target.max(1) as f64;
    let exponent = raw.log10().floor() as i32;
    let normalised = raw / 10f64.powi(exponent);
    let (multiple, exponent) = match normalised {
        n if n <= 1.0 => (1.0, exponent),
        n if n <= 2.0 => (2.0, exponent),
        n if n <= 5.0 => (5.0, exponent),
        _ => (1.0, exponent + 1),
    };
    let decimals = (-exponent).max(0) as usize;
    (multiple * 10f64.powi(exponent), decimals)
}

/// Ticks on a nice step that lie within `min..=max` (which must be finite, max > min).
pub(crate) fn ticks_within(min: f64, max: f64, target: usize) -> Ticks {
    let (step, decimals) = nice_step(max - min, target);
    // A tolerance keeps ends that are multiples of the step up to rounding (0.3 / 0.1).
    let first = (min / step - 1e-9).ceil() as i64;
    let last = (max / step + 1e-9).floor() as i64;
    let values = (first..=last).map(|k| k as f64 * step).collect();
    Ticks {
        step,
        decimals,
        values,
    }
}

/// An axis range widened to whole steps, so that the first and last ticks sit on the plot
/// edges, and its ticks.
pub(crate) fn nice_axis(min: f64, max: f64, target: usize) -> ((f64, f64), Ticks) {
    let (step, _) = nice_step(max - min, target);
    let lo = (min / step + 1e-9).floor() * step;
    let hi = (max / step - 1e-9).ceil() * step;
    ((lo, hi), ticks_within(lo, hi, target))
}

/// The tightest nice ticks within `min..=max` whose labels, centred on the ticks, keep a
/// readable gap on an axis `pixels` wide.
pub(crate) fn readable_ticks(min: f64, max: f64, pixels: i32, widen: bool) -> ((f64, f64), Ticks) {
    let mut best = None;
    for target in (2..=10).rev() {
        let (range, ticks) = if widen {
            nice_axis(min, max, target)
        } else {
            ((min, max), ticks_within(min, max, target))
        };
        let px_per_step = ticks.step / (range.1 - range.0) * pixels as f64;
        let fits = px_per_step >= (ticks.widest_label() + 24) as f64;
        best = Some((range, ticks));
        if fits {
            break;
        }
    }
    best.expect("the target range is not empty")
}

/// The finite extent of `values`, widened when empty or a single value, so that every
/// axis has a positive span.
pub(crate) fn data_extent(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (min, max) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if min > max {
        (0.0, 1.0)
    } else if min == max {
        let pad = if min == 0.0 { 1.0 } else { min.abs() * 0.1 };
        (min - pad, max + pad)
    } else {
        (min, max)
    }
}

/// Decimals that give `largest` (the biggest magnitude among values shown side by side)
/// three significant digits: 0.981 → 3, 95.2 → 1, 1234 → 0. One count for every bar
/// keeps their labels comparable (0.930 beside 0.981, not 0.93).
pub(crate) fn value_decimals(largest: f64) -> usize {
    if !largest.is_finite() || largest == 0.0 {
        return 0;
    }
    (2 - largest.abs().log10().floor() as i32).clamp(0, 4) as usize
}

/// `v` with `decimals` decimals; "n/a" when not finite.
pub(crate) fn format_value(v: f64, decimals: usize) -> String {
    if v.is_finite() {
        format!("{v:.decimals$}")
    } else {
        "n/a".to_string()
    }
}

pub(crate) fn invalid_input(message: String) -> io::Error {
    io::Error::new(io::ErrorKind::InvalidInput, message)
}

/// Horizontal grid lines, tick marks and right-aligned labels of a y axis.
pub(crate) fn draw_y_ticks(
    canvas: &mut Canvas,
    ticks: &Ticks,
    to_y: impl Fn(f64) -> i32,
    plot_left: i32,
    plot_right: i32,
) {
    for &y in &ticks.values {
        let py = to_y(y);
        canvas.hline(plot_left, plot_right, py, GRID);
        canvas.hline(plot_left - 6, plot_left, py, AXIS);
        let label_y = py - label_height() / 2;
        text_right(
            canvas,
            plot_left - 10,
            label_y,
            &ticks.label(y),
            INK,
            LABEL_SCALE,
        );
    }
}

/// The y-axis name, reading upwards, centred on the plot's height at the left edge.
pub(crate) fn draw_y_label(canvas: &mut Canvas, y_label: &str, plot_top: i32, plot_bottom: i32) {
    let length = label_width(y_label);
    let top = ((plot_top + plot_bottom) / 2 - length / 2).max(0);
    canvas.text_up(16, top, y_label, INK, LABEL_SCALE);
}
