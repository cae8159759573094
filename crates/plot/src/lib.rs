//! Charts as PNG files, drawn without a plotting stack: prediction timelines, curves, bars.
//!
//! Experiments and reports need a few figures (predicted labels against the ground truth
//! over time, as in Fig. 6 of Vico et al.; training curves; per-class scores) on machines
//! that have no Python, no fonts and no system graphics libraries. A raster [`Canvas`] with
//! an embedded 5×7 bitmap font covers that: every chart is made of filled rectangles,
//! Bresenham lines and integer-scaled glyphs, so the output is exact, the same on every
//! machine, and needs nothing but the `png` crate to write.
//!
//! The chart functions ([`timeline_png`], [`line_chart_png`], [`bar_chart_png`]) have fixed
//! layouts sized for reading at 100 % on a screen or in a PDF; callers choose data and
//! labels, not pixels. For anything else, draw on a [`Canvas`] directly.
//!
//! ```
//! use evgest_plot::{Canvas, palette_colour};
//!
//! let mut canvas = Canvas::new(40, 20, [255, 255, 255]);
//! canvas.fill_rect(5, 5, 10, 10, palette_colour(0));
//! assert_eq!(canvas.pixel(6, 6), Some(palette_colour(0)));
//! let mut png = Vec::new();
//! canvas.encode_png(&mut png).unwrap();
//! assert!(png.starts_with(b"\x89PNG"));
//! ```

#![deny(missing_docs)]

/// An 8-bit RGB colour.
pub type Rgb = [u8; 3];

/// Well-separated categorical colours (the first eight of matplotlib's tab10, with its
/// grey swapped for cyan so that no class looks like the chart's greys). Class `i` uses
/// `PALETTE[i % 8]`; the first four (blue, orange, green, red) are evgest's four gestures.
pub const PALETTE: [Rgb; 8] = [
    [0x1f, 0x77, 0xb4], // blue
    [0xff, 0x7f, 0x0e], // orange
    [0x2c, 0xa0, 0x2c], // green
    [0xd6, 0x27, 0x28], // red
    [0x94, 0x67, 0xbd], // purple
    [0x8c, 0x56, 0x4b], // brown
    [0xe3, 0x77, 0xc2], // pink
    [0x17, 0xbe, 0xcf], // cyan
];

/// The palette colour for class or series `index`; wraps after eight.
pub fn palette_colour(index: usize) -> Rgb {
    PALETTE[index % PALETTE.len()]
}

mod bar_chart;
mod canvas;
mod chart_parts;
mod font;
mod line_chart;
#[cfg(test)]
mod tests;
mod timeline;

pub use bar_chart::bar_chart_png;
pub use canvas::Canvas;
pub use font::{text_height, text_width};
pub use line_chart::line_chart_png;
pub use timeline::{Span, labels_over_rate_png, timeline_png};
