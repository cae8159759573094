//! Line charts: series of (x, y) points against a common x axis (training curves,
//! latencies over time), with markers on short series.

use crate::canvas::Canvas;
use crate::chart_parts::{
    AXIS, CHART_WIDTH, GRID, INK, LABEL_SCALE, LEGEND_LINE, LEGEND_TOP, LegendEntry, LegendMark,
    WHITE, data_extent, draw_legend, draw_title, draw_y_label, draw_y_ticks, label_height,
    label_width, legend_layout, legend_lines, map_to_px, nice_axis, readable_ticks, text_centred,
    text_right,
};
use crate::palette_colour;
use std::io;
use std::path::Path;

pub(crate) const LINE_CHART_HEIGHT: u32 = 700;
/// Series with at most this many points get a marker at every point, so that sparse
/// curves (a few evaluations) show where the measurements are.
pub(crate) const MARKER_MAX_POINTS: usize = 40;

/// Draws each series as a coloured polyline (palette order) on auto-scaled axes, with
/// dashed horizontal reference lines (e.g. the paper's accuracy) labelled at their right
/// end, and a legend of both. The y axis starts at 0 when every value is ≥ 0. Non-finite
/// points are skipped and break the line. The image is 1200 × 700 pixels, taller when the
/// legend wraps.
pub fn line_chart_png(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[(&str, Vec<(f64, f64)>)],
    hlines: &[(&str, f64)],
) -> io::Result<()> {
    draw_line_chart(title, x_label, y_label, series, hlines).save_png(path)
}

pub(crate) fn draw_line_chart(
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[(&str, Vec<(f64, f64)>)],
    hlines: &[(&str, f64)],
) -> Canvas {
    let points = || series.iter().flat_map(|(_, p)| p.iter());
    let (x_min, x_max) = data_extent(points().map(|&(x, _)| x));
    let y_values = points()
        .map(|&(_, y)| y)
        .chain(hlines.iter().map(|&(_, y)| y));
    let (mut y_min, y_max) = data_extent(y_values.clone());
    if y_values.filter(|v| v.is_finite()).all(|v| v >= 0.0) {
        y_min = 0.0;
    }

    let hline_colour = |i: usize| palette_colour(series.len() + i);
    let mut legend: Vec<LegendEntry> = series
        .iter()
        .enumerate()
        .map(|(i, (name, _))| LegendEntry {
            label: name,
            colour: palette_colour(i),
            mark: LegendMark::Line,
        })
        .collect();
    legend.extend(hlines.iter().enumerate().map(|(i, (name, _))| LegendEntry {
        label: name,
        colour: hline_colour(i),
        mark: LegendMark::Dashed,
    }));

    // The y ticks come first: their labels decide the left margin. Eight intervals suit
    // the plot's ~550 pixels of height.
    let ((y_lo, y_hi), y_ticks) = nice_axis(y_min, y_max, 8);
    let y_label_space = if y_label.is_empty() {
        0
    } else {
        label_height() + 14
    };
    let plot_left = 16 + y_label_space + y_ticks.widest_label() + 12;
    let plot_right = CHART_WIDTH as i32 - 30;
    let layout = legend_layout(&legend, plot_right - plot_left);
    let plot_top = LEGEND_TOP + legend_lines(&layout).max(1) * LEGEND_LINE + 16;
    let height = LINE_CHART_HEIGHT as i32 + (legend_lines(&layout) - 1).max(0) * LEGEND_LINE;
    let plot_bottom = height - 70;

    let mut canvas = Canvas::new(CHART_WIDTH, height as u32, WHITE);
    draw_title(&mut canvas, title);
    draw_legend(&mut canvas, &legend, &layout, plot_left, LEGEND_TOP);

    let ((x_lo, x_hi), x_ticks) = readable_ticks(x_min, x_max, plot_right - plot_left, true);
    let to_x = |x: f64| map_to_px(x, (x_lo, x_hi), (plot_left, plot_right));
    let to_y = |y: f64| map_to_px(y, (y_lo, y_hi), (plot_bottom, plot_top));

    for &x in &x_ticks.values {
        let px = to_x(x);
        canvas.vline(px, plot_top, plot_bottom, GRID);
        canvas.vline(px, plot_bottom, plot_bottom + 6, AXIS);
        let label = x_ticks.label(x);
        text_centred(&mut canvas, px, plot_bottom + 10, &label, INK, LABEL_SCALE);
    }
    draw_y_ticks(&mut canvas, &y_ticks, to_y, plot_left, plot_right);
    canvas.stroke_rect(
        plot_left,
        plot_top,
        plot_right - plot_left + 1,
        plot_bottom - plot_top + 1,
        AXIS,
    );

    for (i, (_, y)) in hlines.iter().enumerate() {
        if !y.is_finite() {
            continue;
        }
        let py = to_y(*y);
        let colour = hline_colour(i);
        for dy in [0, 1] {
            canvas.dashed_hline(plot_left + 1, plot_right - 1, py + dy - 1, 10, 6, colour);
        }
    }

    for (i, (_, points)) in series.iter().enumerate() {
        let colour = palette_colour(i);
        let mut previous: Option<(i32, i32)> = None;
        for &(x, y) in points {
            if !(x.is_finite() && y.is_finite()) {
                previous = None;
                continue;
            }
            let p = (to_x(x), to_y(y));
            if let Some(q) = previous {
                canvas.thick_line(q.0, q.1, p.0, p.1, 2, colour);
            } else if points.len() == 1 {
                canvas.thick_line(p.0, p.1, p.0, p.1, 2, colour);
            }
            if points.len() <= MARKER_MAX_POINTS {
                canvas.fill_rect(p.0 - 3, p.1 - 3, 7, 7, colour);
            }
            previous = Some(p);
        }
    }

    // Reference-line labels go last, on a white patch, so that curves crossing them
    // cannot make them unreadable.
    for (i, (name, y)) in hlines.iter().enumerate() {
        if !y.is_finite() {
            continue;
        }
        let (w, h) = (label_width(name), label_height());
        // Above the dashes, with room for descenders between text and line.
        let (right, top) = (plot_right - 8, to_y(*y) - 8 - h);
        canvas.fill_rect(right - w - 4, top - 3, w + 8, h + 8, WHITE);
        text_right(&mut canvas, right, top, name, hline_colour(i), LABEL_SCALE);
    }

    let centre = (plot_left + plot_right) / 2;
    text_centred(
        &mut canvas,
        centre,
        plot_bottom + 36,
        x_label,
        INK,
        LABEL_SCALE,
    );
    draw_y_label(&mut canvas, y_label, plot_top, plot_bottom);
    canvas
}
