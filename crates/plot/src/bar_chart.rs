//! Bar charts: one labelled value per bar (per-class scores), labels shrunk to fit.

use crate::canvas::Canvas;
use crate::chart_parts::{
    AXIS, CHART_WIDTH, INK, LABEL_SCALE, WHITE, draw_title, draw_y_label, draw_y_ticks,
    format_value, label_height, map_to_px, nice_axis, text_centred, value_decimals,
};
use crate::font::text_width;
use crate::palette_colour;
use std::io;
use std::path::Path;

pub(crate) const BAR_CHART_HEIGHT: u32 = 600;

/// Draws one bar per entry (palette order), its label under the axis and its value
/// above it (below, for a negative bar). The y axis always includes 0. A label too wide
/// for its slot is drawn smaller, then cut with "..". Non-finite values draw no bar and
/// read "n/a". The image is 1200 × 600 pixels.
pub fn bar_chart_png(
    path: &Path,
    title: &str,
    y_label: &str,
    bars: &[(&str, f64)],
) -> io::Result<()> {
    draw_bar_chart(title, y_label, bars).save_png(path)
}

pub(crate) fn draw_bar_chart(title: &str, y_label: &str, bars: &[(&str, f64)]) -> Canvas {
    let finite = || bars.iter().map(|&(_, v)| v).filter(|v| v.is_finite());
    let (lo, hi) = finite().fold((0.0_f64, 0.0_f64), |(lo, hi), v| (lo.min(v), hi.max(v)));
    let (lo, hi) = if lo == hi { (0.0, 1.0) } else { (lo, hi) };
    // Headroom for the value labels above (or below) the longest bars.
    let pad = (hi - lo) * 0.08;
    let (lo, hi) = (
        if lo < 0.0 { lo - pad } else { lo },
        if hi > 0.0 { hi + pad } else { hi },
    );
    let ((y_lo, y_hi), y_ticks) = nice_axis(lo, hi, 8);

    let y_label_space = if y_label.is_empty() {
        0
    } else {
        label_height() + 14
    };
    let plot_left = 16 + y_label_space + y_ticks.widest_label() + 12;
    let plot_right = CHART_WIDTH as i32 - 30;
    let plot_top = 60;
    let plot_bottom = BAR_CHART_HEIGHT as i32 - 50;

    let mut canvas = Canvas::new(CHART_WIDTH, BAR_CHART_HEIGHT, WHITE);
    draw_title(&mut canvas, title);
    let to_y = |y: f64| map_to_px(y, (y_lo, y_hi), (plot_bottom, plot_top));
    draw_y_ticks(&mut canvas, &y_ticks, to_y, plot_left, plot_right);

    let decimals = value_decimals(finite().fold(0.0, |m: f64, v| m.max(v.abs())));
    let slot = (plot_right - plot_left) as f64 / bars.len().max(1) as f64;
    let bar_width = ((slot * 0.6).round() as i32).max(1);
    let zero = to_y(0.0);
    for (i, &(name, value)) in bars.iter().enumerate() {
        let centre = plot_left + (slot * (i as f64 + 0.5)).round() as i32;
        let left = centre - bar_width / 2;
        let value_text = format_value(value, decimals);
        if value.is_finite() {
            let top = to_y(value);
            let (y0, y1) = (top.min(zero), top.max(zero));
            canvas.fill_rect(left, y0, bar_width, (y1 - y0).max(1), palette_colour(i));
            let text_y = if value < 0.0 {
                y1 + 6
            } else {
                y0 - 6 - label_height()
            };
            text_centred(&mut canvas, centre, text_y, &value_text, INK, LABEL_SCALE);
        } else {
            let text_y = zero - 6 - label_height();
            text_centred(&mut canvas, centre, text_y, &value_text, AXIS, LABEL_SCALE);
        }
        let available = (slot as i32 - 8).max(1);
        let (label, scale) = fit_label(name, available);
        text_centred(&mut canvas, centre, plot_bottom + 12, &label, INK, scale);
    }

    canvas.hline(plot_left, plot_right, zero, AXIS);
    canvas.vline(plot_left, plot_top, plot_bottom, AXIS);
    draw_y_label(&mut canvas, y_label, plot_top, plot_bottom);
    canvas
}

/// `label` at the label scale if it fits `available` pixels, else at scale 1, else cut
/// and ended with "..".
pub(crate) fn fit_label(label: &str, available: i32) -> (String, u32) {
    for scale in [LABEL_SCALE, 1] {
        if text_width(label, scale) as i32 <= available {
            return (label.to_string(), scale);
        }
    }
    let mut cut: String = label.to_string();
    while !cut.is_empty() && text_width(&format!("{cut}.."), 1) as i32 > available {
        cut.pop();
    }
    (format!("{cut}.."), 1)
}
