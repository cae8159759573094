//! Timelines: labelled spans over time in bands, one row per series (the ground truth
//! against predictions, as in Fig. 6 of Vico et al.), and a session's labels over its event
//! rate.

use crate::canvas::Canvas;
use crate::chart_parts::{
    AXIS, CHART_WIDTH, EMPTY_BAND, GRID, INK, LABEL_SCALE, LEGEND_LINE, LEGEND_TOP, LegendEntry,
    LegendMark, WHITE, contrasting_ink, draw_legend, draw_title, invalid_input, label_height,
    label_width, legend_layout, legend_lines, map_to_px, readable_ticks, text_centred, text_right,
};
use crate::line_chart::draw_line_chart;
use crate::palette_colour;
use std::io;
use std::path::Path;

/// A labelled interval of a timeline row: class `class` (an index into the chart's class
/// names and the palette) from `t_start` to `t_end`, in seconds.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Span {
    /// Where it starts, s.
    pub t_start: f64,
    /// Where it ends, s (after `t_start`).
    pub t_end: f64,
    /// The class: an index into the chart's class names and the palette.
    pub class: usize,
}

pub(crate) const TIMELINE_ROW_PITCH: i32 = 90;
pub(crate) const TIMELINE_BAND_HEIGHT: i32 = 60;
/// Below the last band: axis, ticks, tick labels and the axis name.
pub(crate) const TIMELINE_BOTTOM: i32 = 66;

/// Draws labels over time, one band per row, as in Fig. 6 of Vico et al.: e.g. a
/// "prediction" row above a "ground truth" row, each span filled with its class colour and
/// named inside when it is wide enough, with a time axis in seconds and a legend of
/// `classes`. Time outside `t_min..t_max` is cut off; parts of a row with no span stay
/// light grey. The image is 1200 × (120 + 90·rows) pixels, taller when the legend wraps.
///
/// Consecutive spans of one class that touch are named once, so per-window spans need no
/// merging first. Fails with `InvalidInput` unless `t_min < t_max`, both finite.
pub fn timeline_png(
    path: &Path,
    title: &str,
    classes: &[String],
    rows: &[(&str, Vec<Span>)],
    t_min: f64,
    t_max: f64,
) -> io::Result<()> {
    draw_timeline(title, classes, rows, t_min, t_max)?.save_png(path)
}

pub(crate) fn draw_timeline(
    title: &str,
    classes: &[String],
    rows: &[(&str, Vec<Span>)],
    t_min: f64,
    t_max: f64,
) -> io::Result<Canvas> {
    if !(t_min.is_finite() && t_max.is_finite() && t_min < t_max) {
        return Err(invalid_input(format!(
            "timeline: need finite t_min < t_max, got {t_min}..{t_max}"
        )));
    }
    let name_width = rows.iter().map(|(name, _)| label_width(name)).max();
    let band_left = (20 + name_width.unwrap_or(0) + 16).max(100);
    let band_right = CHART_WIDTH as i32 - 30;

    let legend: Vec<LegendEntry> = classes
        .iter()
        .enumerate()
        .map(|(i, name)| LegendEntry {
            label: name,
            colour: palette_colour(i),
            mark: LegendMark::Swatch,
        })
        .collect();
    let layout = legend_layout(&legend, band_right - band_left);
    let bands_top = LEGEND_TOP + legend_lines(&layout).max(1) * LEGEND_LINE + 10;
    let bands_bottom = bands_top + rows.len() as i32 * TIMELINE_ROW_PITCH
        - (TIMELINE_ROW_PITCH - TIMELINE_BAND_HEIGHT).min(rows.len() as i32 * TIMELINE_ROW_PITCH);
    let height = bands_bottom + TIMELINE_BOTTOM;

    let mut canvas = Canvas::new(CHART_WIDTH, height as u32, WHITE);
    draw_title(&mut canvas, title);
    draw_legend(&mut canvas, &legend, &layout, band_left, LEGEND_TOP);

    let to_x = |t: f64| map_to_px(t, (t_min, t_max), (band_left, band_right));
    let (_, ticks) = readable_ticks(t_min, t_max, band_right - band_left, false);
    // Grid lines first: the bands cover them, so they show only in the gaps between rows,
    // where they help to line the rows up.
    for &t in &ticks.values {
        canvas.vline(to_x(t), bands_top, bands_bottom, GRID);
    }

    for (row, (name, spans)) in rows.iter().enumerate() {
        let top = bands_top + row as i32 * TIMELINE_ROW_PITCH;
        canvas.fill_rect(
            band_left,
            top,
            band_right - band_left,
            TIMELINE_BAND_HEIGHT,
            EMPTY_BAND,
        );
        let visible: Vec<Span> = spans
            .iter()
            .filter(|s| s.t_start.is_finite() && s.t_end.is_finite())
            .map(|s| Span {
                t_start: s.t_start.max(t_min),
                t_end: s.t_end.min(t_max),
                class: s.class,
            })
            .filter(|s| s.t_end > s.t_start)
            .collect();
        for span in &visible {
            let (x0, x1) = (to_x(span.t_start), to_x(span.t_end));
            // At least one pixel, so that a short span is never invisible.
            let w = (x1 - x0).max(1);
            canvas.fill_rect(x0, top, w, TIMELINE_BAND_HEIGHT, palette_colour(span.class));
        }
        for run in class_runs(&visible) {
            let Some(name) = classes.get(run.class) else {
                continue;
            };
            let (x0, x1) = (to_x(run.t_start), to_x(run.t_end));
            if label_width(name) + 12 <= x1 - x0 {
                let ink = contrasting_ink(palette_colour(run.class));
                let y = top + (TIMELINE_BAND_HEIGHT - label_height()) / 2;
                text_centred(&mut canvas, (x0 + x1) / 2, y, name, ink, LABEL_SCALE);
            }
        }
        canvas.stroke_rect(
            band_left,
            top,
            band_right - band_left,
            TIMELINE_BAND_HEIGHT,
            AXIS,
        );
        let name_y = top + (TIMELINE_BAND_HEIGHT - label_height()) / 2;
        text_right(&mut canvas, band_left - 12, name_y, name, INK, LABEL_SCALE);
    }

    let axis_y = bands_bottom + 6;
    canvas.hline(band_left, band_right, axis_y, AXIS);
    for &t in &ticks.values {
        let x = to_x(t);
        canvas.vline(x, axis_y, axis_y + 6, AXIS);
        text_centred(
            &mut canvas,
            x,
            axis_y + 10,
            &ticks.label(t),
            INK,
            LABEL_SCALE,
        );
    }
    let centre = (band_left + band_right) / 2;
    text_centred(
        &mut canvas,
        centre,
        axis_y + 32,
        "time (s)",
        INK,
        LABEL_SCALE,
    );
    Ok(canvas)
}

/// Joins spans of one class that follow each other without a gap (in time order), so that
/// a class shown by many short spans is named once.
pub(crate) fn class_runs(spans: &[Span]) -> Vec<Span> {
    let mut sorted = spans.to_vec();
    sorted.sort_by(|a, b| a.t_start.total_cmp(&b.t_start));
    let mut runs: Vec<Span> = Vec::new();
    for span in sorted {
        match runs.last_mut() {
            Some(last) if last.class == span.class && span.t_start <= last.t_end + 1e-9 => {
                last.t_end = last.t_end.max(span.t_end);
            }
            _ => runs.push(span),
        }
    }
    runs
}

/// The labels of a recording under its event rate, to check them by eye: a line chart of
/// `rate` (events per second over time, seconds) above a timeline row of `labels`, both
/// 1200 pixels wide over the same time range. A label that starts before the burst of
/// events it names, or ends long after it, shows as a band beside the rate's hump.
pub fn labels_over_rate_png(
    path: &Path,
    title: &str,
    classes: &[String],
    labels: &[Span],
    rate: &[(f64, f64)],
) -> io::Result<()> {
    let t_max = rate
        .iter()
        .map(|p| p.0)
        .chain(labels.iter().map(|s| s.t_end))
        .fold(0.0f64, f64::max)
        .ceil();
    let t_min = rate
        .iter()
        .map(|p| p.0)
        .chain(labels.iter().map(|s| s.t_start))
        .fold(f64::INFINITY, f64::min)
        .min(0.0);
    let top = draw_line_chart(
        title,
        "time (s)",
        "events/s",
        &[("event rate", rate.to_vec())],
        &[],
    );
    let bottom = draw_timeline(
        "",
        classes,
        &[("labels", labels.to_vec())],
        t_min,
        t_max.max(t_min + 1e-3),
    )?;
    let mut out = Canvas::new(
        top.width().max(bottom.width()),
        top.height() + bottom.height(),
        [255, 255, 255],
    );
    for (canvas, y0) in [(&top, 0), (&bottom, top.height())] {
        for y in 0..canvas.height() {
            for x in 0..canvas.width() {
                let c = canvas.pixels()[(y * canvas.width() + x) as usize];
                out.set_pixel(x as i32, (y0 + y) as i32, c);
            }
        }
    }
    out.save_png(path)
}
