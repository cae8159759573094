//! The charts drawn and read back: pixels, PNG files, layouts.

use crate::Rgb;
use crate::bar_chart::{bar_chart_png, draw_bar_chart, fit_label};
use crate::canvas::Canvas;
use crate::chart_parts::{
    LEGEND_MARK_WIDTH, WHITE, format_value, label_height, nice_axis, nice_step, ticks_within,
    value_decimals,
};
use crate::font::{DESCENDER_DROP, glyph, text_height, text_width};
use crate::line_chart::{draw_line_chart, line_chart_png};
use crate::timeline::{Span, class_runs, draw_timeline, timeline_png};
use std::fs::File;
use std::io;
use std::path::Path;

use super::*;

const BLACK: Rgb = [0, 0, 0];
const RED: Rgb = [255, 0, 0];

fn count(canvas: &Canvas, colour: Rgb) -> usize {
    canvas.pixels().iter().filter(|&&p| p == colour).count()
}

/// A path in the temp directory, unique to this process and test.
fn temp_png(name: &str) -> std::path::PathBuf {
    std::env::temp_dir().join(format!("evgest-plot-{}-{name}.png", std::process::id()))
}

/// Decodes a PNG file: width, height and RGB bytes.
fn decode(path: &Path) -> (u32, u32, Vec<u8>) {
    let file = io::BufReader::new(File::open(path).unwrap());
    let mut reader = png::Decoder::new(file).read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert_eq!(info.color_type, png::ColorType::Rgb);
    assert_eq!(info.bit_depth, png::BitDepth::Eight);
    buf.truncate(info.buffer_size());
    (info.width, info.height, buf)
}

fn distinct_colours(rgb: &[u8]) -> usize {
    let mut colours: Vec<&[u8]> = rgb.chunks_exact(3).collect();
    colours.sort_unstable();
    colours.dedup();
    colours.len()
}

#[test]
fn every_printable_glyph_but_space_has_pixels() {
    for c in '!'..='~' {
        assert!(glyph(c).iter().any(|&row| row != 0), "{c:?} is blank");
        assert!(glyph(c).iter().all(|&row| row < 32), "{c:?} is over 5 wide");
    }
    assert_eq!(glyph(' '), &[0; 7]);
}

#[test]
fn a_glyph_renders_pixels_and_a_space_renders_none() {
    let mut canvas = Canvas::new(20, 20, WHITE);
    canvas.text(2, 2, "A", BLACK, 1);
    // 'A' has 18 set bits.
    assert_eq!(count(&canvas, BLACK), 18);
    assert_eq!(canvas.pixel(3, 2), Some(BLACK), "the top of the A");
    assert_eq!(canvas.pixel(2, 2), Some(WHITE), "the A's rounded corner");

    let mut scaled = Canvas::new(20, 20, WHITE);
    scaled.text(0, 0, "A", BLACK, 2);
    assert_eq!(count(&scaled, BLACK), 72);

    let mut blank = Canvas::new(20, 20, WHITE);
    blank.text(2, 2, " ", BLACK, 3);
    assert_eq!(count(&blank, BLACK), 0);
}

#[test]
fn an_unknown_character_draws_a_box() {
    let mut canvas = Canvas::new(10, 10, WHITE);
    canvas.text(1, 1, "é", BLACK, 1);
    assert_eq!(canvas.pixel(1, 1), Some(BLACK));
    assert_eq!(canvas.pixel(5, 7), Some(BLACK));
    assert_eq!(canvas.pixel(3, 4), Some(WHITE), "the box is hollow");
    assert_eq!(count(&canvas, BLACK), 5 + 5 + 5 * 2);
}

#[test]
fn text_width_counts_cells_without_a_trailing_gap() {
    assert_eq!(text_width("", 2), 0);
    assert_eq!(text_width("A", 1), 5);
    assert_eq!(text_width("AB", 1), 11);
    assert_eq!(text_width("AB", 2), 22);
    assert_eq!(text_width("é!", 1), 11, "one cell per char, not per byte");
    assert_eq!(text_height(3), 21);
}

#[test]
fn text_stays_inside_its_measured_box() {
    let text = "Wg|~";
    let mut canvas = Canvas::new(60, 30, WHITE);
    canvas.text(5, 5, text, BLACK, 2);
    // Descenders hang below the measured height.
    let w = text_width(text, 2) as i32;
    let h = (text_height(2) + 2 * DESCENDER_DROP) as i32;
    for y in 0..30 {
        for x in 0..60 {
            let inside = (5..5 + w).contains(&x) && (5..5 + h).contains(&y);
            if !inside {
                assert_eq!(canvas.pixel(x, y), Some(WHITE), "({x}, {y})");
            }
        }
    }
}

#[test]
fn upright_text_is_the_text_turned_anticlockwise() {
    let mut flat = Canvas::new(12, 12, WHITE);
    flat.text(0, 0, "L", BLACK, 1);
    let mut up = Canvas::new(12, 12, WHITE);
    up.text_up(0, 0, "L", BLACK, 1);
    let w = text_width("L", 1) as i32;
    for y in 0..7 {
        for x in 0..w {
            assert_eq!(flat.pixel(x, y), up.pixel(y, w - 1 - x), "({x}, {y})");
        }
    }
    assert_eq!(count(&flat, BLACK), count(&up, BLACK));
}

#[test]
fn fill_rect_clips_to_the_canvas() {
    let mut canvas = Canvas::new(10, 8, WHITE);
    canvas.fill_rect(-5, -5, 8, 7, RED);
    for y in 0..8 {
        for x in 0..10 {
            let expected = if x < 3 && y < 2 { RED } else { WHITE };
            assert_eq!(canvas.pixel(x, y), Some(expected), "({x}, {y})");
        }
    }
    canvas.fill_rect(8, 6, 100, 100, RED);
    assert_eq!(count(&canvas, RED), 6 + 4);
    canvas.fill_rect(i32::MAX - 1, i32::MAX - 1, i32::MAX, i32::MAX, BLACK);
    canvas.fill_rect(i32::MIN, i32::MIN, i32::MAX, i32::MAX, BLACK);
    canvas.fill_rect(2, 2, -3, 4, BLACK);
    canvas.fill_rect(2, 2, 0, 4, BLACK);
    assert_eq!(count(&canvas, BLACK), 0);
    assert_eq!(canvas.pixel(10, 0), None);
    assert_eq!(canvas.pixel(-1, 0), None);
}

#[test]
fn hlines_vlines_and_dashes_include_both_ends() {
    let mut canvas = Canvas::new(10, 10, WHITE);
    canvas.hline(7, 2, 1, RED);
    assert_eq!(count(&canvas, RED), 6);
    canvas.vline(0, -100, 100, BLACK);
    assert_eq!(count(&canvas, BLACK), 10);

    let mut dashed = Canvas::new(20, 1, WHITE);
    dashed.dashed_hline(0, 19, 0, 3, 2, RED);
    let pattern: String = (0..20)
        .map(|x| {
            if dashed.pixel(x, 0) == Some(RED) {
                '#'
            } else {
                '.'
            }
        })
        .collect();
    assert_eq!(pattern, "###..###..###..###..");
    dashed.dashed_hline(i32::MIN, i32::MAX, 0, 3, 2, BLACK);
}

#[test]
fn lines_are_bresenham_and_clipped() {
    let mut canvas = Canvas::new(10, 10, WHITE);
    canvas.line(0, 0, 9, 9, RED);
    assert_eq!(count(&canvas, RED), 10);
    assert!((0..10).all(|i| canvas.pixel(i, i) == Some(RED)));

    // A shallow line: one pixel per column, y stepping by the rounded slope.
    let mut shallow = Canvas::new(10, 4, WHITE);
    shallow.line(0, 0, 8, 2, RED);
    assert_eq!(count(&shallow, RED), 9);
    assert_eq!(shallow.pixel(4, 1), Some(RED));
    assert_eq!(shallow.pixel(8, 2), Some(RED));

    // Far outside on both ends: only the visible row, fast.
    let mut clipped = Canvas::new(10, 10, WHITE);
    clipped.line(-1_000_000, 5, 1_000_000, 5, RED);
    assert_eq!(count(&clipped, RED), 10);
    assert!((0..10).all(|x| clipped.pixel(x, 5) == Some(RED)));
    clipped.line(i32::MIN, i32::MIN, i32::MAX, i32::MAX, BLACK);
    assert!(count(&clipped, BLACK) >= 9);
    let mut missed = Canvas::new(10, 10, WHITE);
    missed.line(-50, -5, 50, -1, RED);
    missed.thick_line(20, 0, 30, 9, 3, RED);
    assert_eq!(count(&missed, RED), 0);
}

#[test]
fn save_png_round_trips_through_the_png_crate() {
    let mut canvas = Canvas::new(7, 5, [10, 20, 30]);
    canvas.fill_rect(1, 1, 3, 2, RED);
    canvas.set_pixel(6, 4, [1, 2, 3]);
    let path = temp_png("round-trip");
    canvas.save_png(&path).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    assert_eq!(
        &bytes[..8],
        &[0x89, b'P', b'N', b'G', b'\r', b'\n', 0x1a, b'\n']
    );
    let (w, h, rgb) = decode(&path);
    std::fs::remove_file(&path).unwrap();
    assert_eq!((w, h), (7, 5));
    assert_eq!(rgb, canvas.pixels().as_flattened());
}

#[test]
fn a_zero_sized_canvas_is_an_error_not_a_panic() {
    let path = temp_png("empty");
    let err = Canvas::new(0, 3, WHITE).save_png(&path).unwrap_err();
    assert_eq!(err.kind(), io::ErrorKind::InvalidInput);
    let _ = std::fs::remove_file(&path);
}

#[test]
fn nice_ticks_land_on_round_numbers() {
    let ticks = ticks_within(0.0, 9.5, 10);
    assert_eq!(ticks.step, 1.0);
    assert_eq!(ticks.values.len(), 10);
    assert_eq!(ticks.label(9.0), "9");

    let ticks = ticks_within(0.0, 0.3, 3);
    assert_eq!(ticks.decimals, 1);
    let labels: Vec<String> = ticks.values.iter().map(|&v| ticks.label(v)).collect();
    assert_eq!(labels, ["0.0", "0.1", "0.2", "0.3"]);

    let ((lo, hi), ticks) = nice_axis(0.13, 0.87, 8);
    assert_eq!((lo, hi), (0.1, 0.9));
    assert_eq!(ticks.values.len(), 9);
    assert_eq!(ticks.label(-1e-17), "0.0");

    assert_eq!(nice_step(120.0, 10), (20.0, 0));
    let (step, decimals) = nice_step(0.04, 8);
    assert!(
        (step - 0.005).abs() < 1e-15 && decimals == 3,
        "{step} {decimals}"
    );
}

#[test]
fn bar_values_share_three_significant_digits_of_the_largest() {
    assert_eq!(value_decimals(0.981), 3);
    assert_eq!(value_decimals(95.23), 1);
    assert_eq!(value_decimals(-1234.4), 0);
    assert_eq!(value_decimals(0.0), 0);
    assert_eq!(format_value(0.9305, 3), "0.930");
    assert_eq!(format_value(-0.25, 3), "-0.250");
    assert_eq!(format_value(1234.4, 0), "1234");
    assert_eq!(format_value(f64::NAN, 2), "n/a");
}

#[test]
fn touching_spans_of_one_class_are_named_once() {
    let span = |t_start, t_end, class| Span {
        t_start,
        t_end,
        class,
    };
    let runs = class_runs(&[span(0.2, 0.4, 1), span(0.0, 0.2, 1), span(0.4, 0.6, 2)]);
    assert_eq!(runs, [span(0.0, 0.4, 1), span(0.4, 0.6, 2)]);
}

fn gesture_classes() -> Vec<String> {
    ["idle", "pick", "place", "screw"]
        .map(String::from)
        .to_vec()
}

#[test]
fn timeline_png_is_a_png_of_the_documented_size() {
    let spans = |classes: &[usize]| -> Vec<Span> {
        classes
            .iter()
            .enumerate()
            .map(|(i, &class)| Span {
                t_start: i as f64 * 0.5,
                t_end: (i + 1) as f64 * 0.5,
                class,
            })
            .collect()
    };
    let rows = [
        ("prediction", spans(&[0, 0, 1, 1, 1, 2, 2, 3, 3, 3])),
        ("ground truth", spans(&[0, 0, 0, 1, 1, 2, 2, 2, 3, 3])),
    ];
    let path = temp_png("timeline");
    timeline_png(&path, "Timeline", &gesture_classes(), &rows, 0.0, 5.0).unwrap();
    let (w, h, rgb) = decode(&path);
    std::fs::remove_file(&path).unwrap();
    assert_eq!((w, h), (1200, 120 + 90 * 2));
    assert!(distinct_colours(&rgb) > 5);
    let has = |c: Rgb| rgb.chunks_exact(3).any(|p| p == c);
    assert!(PALETTE[..4].iter().all(|&c| has(c)), "every class is drawn");
}

#[test]
fn timeline_rejects_an_empty_time_range_and_survives_odd_spans() {
    let classes = gesture_classes();
    let err = draw_timeline("t", &classes, &[], 1.0, 1.0).unwrap_err();
    assert_eq!(err.kind(), io::ErrorKind::InvalidInput);
    assert!(draw_timeline("t", &classes, &[], 0.0, f64::NAN).is_err());

    let odd = vec![
        Span {
            t_start: -10.0,
            t_end: 0.5,
            class: 0,
        },
        Span {
            t_start: 0.7,
            t_end: 0.6,
            class: 1,
        },
        Span {
            t_start: f64::NAN,
            t_end: 1.0,
            class: 2,
        },
        Span {
            t_start: 0.9,
            t_end: 99.0,
            class: 17,
        },
    ];
    let canvas = draw_timeline("t", &classes, &[("p", odd)], 0.0, 1.0).unwrap();
    assert_eq!(canvas.height(), 120 + 90);
    // Beyond its legend swatch, class 0 is drawn, class 2 (NaN start) is not, and the
    // empty class-1 span leaves class 17 (the same colour) as the only one drawn.
    let swatch = (LEGEND_MARK_WIDTH * label_height()) as usize;
    assert!(count(&canvas, PALETTE[0]) > swatch);
    assert_eq!(count(&canvas, PALETTE[2]), swatch);
    assert!(count(&canvas, palette_colour(17)) > swatch);

    // A legend too wide for one line wraps and makes the image taller.
    let many: Vec<String> = (0..12).map(|i| format!("gesture number {i}")).collect();
    let canvas = draw_timeline("t", &many, &[], 0.0, 1.0).unwrap();
    assert!(canvas.height() > 120);
}

#[test]
fn line_chart_png_is_a_png_of_the_documented_size() {
    let loss: Vec<(f64, f64)> = (0..50)
        .map(|e| (e as f64, 1.5 / (1.0 + e as f64 * 0.2)))
        .collect();
    let accuracy: Vec<(f64, f64)> = (0..50)
        .map(|e| (e as f64, 0.95 - 0.6 / (1.0 + e as f64 * 0.3)))
        .collect();
    let path = temp_png("line-chart");
    line_chart_png(
        &path,
        "Training",
        "epoch",
        "value",
        &[("loss", loss), ("accuracy", accuracy)],
        &[("paper: 0.94", 0.94)],
    )
    .unwrap();
    let (w, h, rgb) = decode(&path);
    std::fs::remove_file(&path).unwrap();
    assert_eq!((w, h), (1200, 700));
    assert!(distinct_colours(&rgb) > 3);
    let has = |c: Rgb| rgb.chunks_exact(3).any(|p| p == c);
    assert!(has(PALETTE[0]) && has(PALETTE[1]) && has(PALETTE[2]));
}

#[test]
fn line_chart_copes_with_empty_flat_and_broken_series() {
    let canvas = draw_line_chart("", "", "", &[], &[]);
    assert_eq!((canvas.width(), canvas.height()), (1200, 700));
    let flat = vec![
        (1.0, 3.0),
        (2.0, 3.0),
        (f64::NAN, 1.0),
        (3.0, f64::INFINITY),
        (4.0, 3.0),
    ];
    let negative = vec![(0.0, -2.0), (1e9, 5.0)];
    let canvas = draw_line_chart(
        "t",
        "x",
        "y",
        &[("a", flat), ("b", negative)],
        &[("h", -1.0)],
    );
    assert!(count(&canvas, PALETTE[0]) > 0);
    assert!(count(&canvas, PALETTE[1]) > 0);
}

#[test]
fn bar_chart_png_is_a_png_of_the_documented_size() {
    let path = temp_png("bar-chart");
    let bars = [
        ("idle", 0.97),
        ("pick", 0.91),
        ("place", 0.88),
        ("screw", f64::NAN),
        ("loss", -0.2),
    ];
    bar_chart_png(&path, "Per-class accuracy", "accuracy", &bars).unwrap();
    let (w, h, rgb) = decode(&path);
    std::fs::remove_file(&path).unwrap();
    assert_eq!((w, h), (1200, 600));
    let has = |c: Rgb| rgb.chunks_exact(3).any(|p| p == c);
    assert!(has(PALETTE[0]) && has(PALETTE[4]) && !has(PALETTE[3]));
    let canvas = draw_bar_chart("", "", &[]);
    assert_eq!(canvas.height(), 600);
}

#[test]
fn long_bar_labels_shrink_then_are_cut() {
    assert_eq!(fit_label("idle", 100), ("idle".to_string(), 2));
    assert_eq!(fit_label("idle", 30), ("idle".to_string(), 1));
    let (cut, scale) = fit_label("a very long label", 40);
    assert_eq!(scale, 1);
    assert!(cut.ends_with("..") && text_width(&cut, 1) <= 40, "{cut}");
}

/// Renders one of each chart into `$TMPDIR/plot-examples` for a person to look at:
/// `cargo test --release -p evgest-plot tests::render_examples -- --ignored`.
#[test]
#[ignore = "writes example images for inspection"]
fn render_examples() {
    let dir = std::env::temp_dir().join("plot-examples");
    std::fs::create_dir_all(&dir).unwrap();
    let classes = gesture_classes();
    // Ground truth: the four bundled recordings back to back (9.5 s); the prediction
    // is a window classification every 0.2 s that lags and wobbles at boundaries.
    let truth = vec![
        Span {
            t_start: 0.0,
            t_end: 2.0,
            class: 0,
        },
        Span {
            t_start: 2.0,
            t_end: 4.5,
            class: 1,
        },
        Span {
            t_start: 4.5,
            t_end: 7.0,
            class: 2,
        },
        Span {
            t_start: 7.0,
            t_end: 9.5,
            class: 3,
        },
    ];
    let prediction: Vec<Span> = (0..40)
        .map(|i| {
            let t = 1.5 + i as f64 * 0.2;
            let class = match t {
                t if t < 2.4 => 0,
                t if t < 4.0 => 1,
                t if t < 4.2 => 2,
                t if t < 4.8 => 1,
                t if t < 7.4 => 2,
                _ => 3,
            };
            Span {
                t_start: t,
                t_end: t + 0.2,
                class,
            }
        })
        .collect();
    let rows = [("prediction", prediction), ("ground truth", truth)];
    timeline_png(
        &dir.join("timeline.png"),
        "Predictions on the EDAT24 examples (stride 2)",
        &classes,
        &rows,
        0.0,
        9.5,
    )
    .unwrap();

    let epochs = 0..60;
    let curve = |f: fn(f64) -> f64| epochs.clone().map(|e| (e as f64, f(e as f64))).collect();
    line_chart_png(
        &dir.join("line-chart.png"),
        "Training curves",
        "epoch",
        "accuracy / loss",
        &[
            ("train loss", curve(|e| 1.4 * (-e / 12.0).exp() + 0.05)),
            ("val accuracy", curve(|e| 0.95 - 0.7 * (-e / 8.0).exp())),
            ("train accuracy", curve(|e| 0.99 - 0.75 * (-e / 6.0).exp())),
        ],
        &[("paper (94 %)", 0.94)],
    )
    .unwrap();

    bar_chart_png(
        &dir.join("bar-chart.png"),
        "Per-class F1 on the test split",
        "F1 score",
        &[
            ("idle", 0.981),
            ("pick", 0.912),
            ("place", 0.874),
            ("screw", 0.955),
            ("mean", 0.9305),
        ],
    )
    .unwrap();
}
