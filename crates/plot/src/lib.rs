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

#![warn(missing_docs)]

use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::Path;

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

// ---------------------------------------------------------------------------------------
// Font
// ---------------------------------------------------------------------------------------

/// Glyph cell: 5 pixels wide, 7 tall; one blank column separates characters.
const GLYPH_WIDTH: u32 = 5;
const GLYPH_HEIGHT: u32 = 7;
const GLYPH_ADVANCE: u32 = GLYPH_WIDTH + 1;

/// Drawn for any character outside printable ASCII, so that unsupported text shows up as
/// visibly wrong instead of silently vanishing.
const UNKNOWN_GLYPH: [u8; 7] = [
    0b11111, 0b10001, 0b10001, 0b10001, 0b10001, 0b10001, 0b11111,
];

/// Printable ASCII 32..=126, one glyph per character, one byte per row from the top; bit 4
/// is the leftmost column. Capitals and digits fill the 7 rows; lower case has a 5-row
/// x-height, and the glyphs of g, p, q and y are drawn [`DESCENDER_DROP`] rows lower so
/// that their tails hang below the line (squeezed into 7 rows they read as 9, P and 4).
#[rustfmt::skip]
const FONT: [[u8; 7]; 95] = [
    [0b00000, 0b00000, 0b00000, 0b00000, 0b00000, 0b00000, 0b00000], // ' '
    [0b00100, 0b00100, 0b00100, 0b00100, 0b00100, 0b00000, 0b00100], // '!'
    [0b01010, 0b01010, 0b01010, 0b00000, 0b00000, 0b00000, 0b00000], // '"'
    [0b01010, 0b01010, 0b11111, 0b01010, 0b11111, 0b01010, 0b01010], // '#'
    [0b00100, 0b01111, 0b10100, 0b01110, 0b00101, 0b11110, 0b00100], // '$'
    [0b11000, 0b11001, 0b00010, 0b00100, 0b01000, 0b10011, 0b00011], // '%'
    [0b01100, 0b10010, 0b10100, 0b01000, 0b10101, 0b10010, 0b01101], // '&'
    [0b00100, 0b00100, 0b01000, 0b00000, 0b00000, 0b00000, 0b00000], // '\''
    [0b00010, 0b00100, 0b01000, 0b01000, 0b01000, 0b00100, 0b00010], // '('
    [0b01000, 0b00100, 0b00010, 0b00010, 0b00010, 0b00100, 0b01000], // ')'
    [0b00000, 0b00100, 0b10101, 0b01110, 0b10101, 0b00100, 0b00000], // '*'
    [0b00000, 0b00100, 0b00100, 0b11111, 0b00100, 0b00100, 0b00000], // '+'
    [0b00000, 0b00000, 0b00000, 0b00000, 0b01100, 0b00100, 0b01000], // ','
    [0b00000, 0b00000, 0b00000, 0b11111, 0b00000, 0b00000, 0b00000], // '-'
    [0b00000, 0b00000, 0b00000, 0b00000, 0b00000, 0b01100, 0b01100], // '.'
    [0b00000, 0b00001, 0b00010, 0b00100, 0b01000, 0b10000, 0b00000], // '/'
    [0b01110, 0b10001, 0b10011, 0b10101, 0b11001, 0b10001, 0b01110], // '0'
    [0b00100, 0b01100, 0b00100, 0b00100, 0b00100, 0b00100, 0b01110], // '1'
    [0b01110, 0b10001, 0b00001, 0b00010, 0b00100, 0b01000, 0b11111], // '2'
    [0b11111, 0b00010, 0b00100, 0b00010, 0b00001, 0b10001, 0b01110], // '3'
    [0b00010, 0b00110, 0b01010, 0b10010, 0b11111, 0b00010, 0b00010], // '4'
    [0b11111, 0b10000, 0b11110, 0b00001, 0b00001, 0b10001, 0b01110], // '5'
    [0b00110, 0b01000, 0b10000, 0b11110, 0b10001, 0b10001, 0b01110], // '6'
    [0b11111, 0b00001, 0b00010, 0b00100, 0b01000, 0b01000, 0b01000], // '7'
    [0b01110, 0b10001, 0b10001, 0b01110, 0b10001, 0b10001, 0b01110], // '8'
    [0b01110, 0b10001, 0b10001, 0b01111, 0b00001, 0b00010, 0b01100], // '9'
    [0b00000, 0b01100, 0b01100, 0b00000, 0b01100, 0b01100, 0b00000], // ':'
    [0b00000, 0b01100, 0b01100, 0b00000, 0b01100, 0b00100, 0b01000], // ';'
    [0b00010, 0b00100, 0b01000, 0b10000, 0b01000, 0b00100, 0b00010], // '<'
    [0b00000, 0b00000, 0b11111, 0b00000, 0b11111, 0b00000, 0b00000], // '='
    [0b01000, 0b00100, 0b00010, 0b00001, 0b00010, 0b00100, 0b01000], // '>'
    [0b01110, 0b10001, 0b00001, 0b00010, 0b00100, 0b00000, 0b00100], // '?'
    [0b01110, 0b10001, 0b00001, 0b01101, 0b10101, 0b10101, 0b01110], // '@'
    [0b01110, 0b10001, 0b10001, 0b10001, 0b11111, 0b10001, 0b10001], // 'A'
    [0b11110, 0b10001, 0b10001, 0b11110, 0b10001, 0b10001, 0b11110], // 'B'
    [0b01110, 0b10001, 0b10000, 0b10000, 0b10000, 0b10001, 0b01110], // 'C'
    [0b11100, 0b10010, 0b10001, 0b10001, 0b10001, 0b10010, 0b11100], // 'D'
    [0b11111, 0b10000, 0b10000, 0b11110, 0b10000, 0b10000, 0b11111], // 'E'
    [0b11111, 0b10000, 0b10000, 0b11110, 0b10000, 0b10000, 0b10000], // 'F'
    [0b01110, 0b10001, 0b10000, 0b10111, 0b10001, 0b10001, 0b01111], // 'G'
    [0b10001, 0b10001, 0b10001, 0b11111, 0b10001, 0b10001, 0b10001], // 'H'
    [0b01110, 0b00100, 0b00100, 0b00100, 0b00100, 0b00100, 0b01110], // 'I'
    [0b00111, 0b00010, 0b00010, 0b00010, 0b00010, 0b10010, 0b01100], // 'J'
    [0b10001, 0b10010, 0b10100, 0b11000, 0b10100, 0b10010, 0b10001], // 'K'
    [0b10000, 0b10000, 0b10000, 0b10000, 0b10000, 0b10000, 0b11111], // 'L'
    [0b10001, 0b11011, 0b10101, 0b10101, 0b10001, 0b10001, 0b10001], // 'M'
    [0b10001, 0b10001, 0b11001, 0b10101, 0b10011, 0b10001, 0b10001], // 'N'
    [0b01110, 0b10001, 0b10001, 0b10001, 0b10001, 0b10001, 0b01110], // 'O'
    [0b11110, 0b10001, 0b10001, 0b11110, 0b10000, 0b10000, 0b10000], // 'P'
    [0b01110, 0b10001, 0b10001, 0b10001, 0b10101, 0b10010, 0b01101], // 'Q'
    [0b11110, 0b10001, 0b10001, 0b11110, 0b10100, 0b10010, 0b10001], // 'R'
    [0b01111, 0b10000, 0b10000, 0b01110, 0b00001, 0b00001, 0b11110], // 'S'
    [0b11111, 0b00100, 0b00100, 0b00100, 0b00100, 0b00100, 0b00100], // 'T'
    [0b10001, 0b10001, 0b10001, 0b10001, 0b10001, 0b10001, 0b01110], // 'U'
    [0b10001, 0b10001, 0b10001, 0b10001, 0b10001, 0b01010, 0b00100], // 'V'
    [0b10001, 0b10001, 0b10001, 0b10101, 0b10101, 0b10101, 0b01010], // 'W'
    [0b10001, 0b10001, 0b01010, 0b00100, 0b01010, 0b10001, 0b10001], // 'X'
    [0b10001, 0b10001, 0b10001, 0b01010, 0b00100, 0b00100, 0b00100], // 'Y'
    [0b11111, 0b00001, 0b00010, 0b00100, 0b01000, 0b10000, 0b11111], // 'Z'
    [0b01110, 0b01000, 0b01000, 0b01000, 0b01000, 0b01000, 0b01110], // '['
    [0b00000, 0b10000, 0b01000, 0b00100, 0b00010, 0b00001, 0b00000], // '\\'
    [0b01110, 0b00010, 0b00010, 0b00010, 0b00010, 0b00010, 0b01110], // ']'
    [0b00100, 0b01010, 0b10001, 0b00000, 0b00000, 0b00000, 0b00000], // '^'
    [0b00000, 0b00000, 0b00000, 0b00000, 0b00000, 0b00000, 0b11111], // '_'
    [0b01000, 0b00100, 0b00010, 0b00000, 0b00000, 0b00000, 0b00000], // '`'
    [0b00000, 0b00000, 0b01110, 0b00001, 0b01111, 0b10001, 0b01111], // 'a'
    [0b10000, 0b10000, 0b10110, 0b11001, 0b10001, 0b10001, 0b11110], // 'b'
    [0b00000, 0b00000, 0b01110, 0b10000, 0b10000, 0b10001, 0b01110], // 'c'
    [0b00001, 0b00001, 0b01101, 0b10011, 0b10001, 0b10001, 0b01111], // 'd'
    [0b00000, 0b00000, 0b01110, 0b10001, 0b11111, 0b10000, 0b01110], // 'e'
    [0b00110, 0b01001, 0b01000, 0b11100, 0b01000, 0b01000, 0b01000], // 'f'
    [0b01111, 0b10001, 0b10001, 0b10001, 0b01111, 0b00001, 0b01110], // 'g' (dropped)
    [0b10000, 0b10000, 0b10110, 0b11001, 0b10001, 0b10001, 0b10001], // 'h'
    [0b00100, 0b00000, 0b01100, 0b00100, 0b00100, 0b00100, 0b01110], // 'i'
    [0b00010, 0b00000, 0b00110, 0b00010, 0b00010, 0b10010, 0b01100], // 'j'
    [0b10000, 0b10000, 0b10010, 0b10100, 0b11000, 0b10100, 0b10010], // 'k'
    [0b01100, 0b00100, 0b00100, 0b00100, 0b00100, 0b00100, 0b01110], // 'l'
    [0b00000, 0b00000, 0b11010, 0b10101, 0b10101, 0b10001, 0b10001], // 'm'
    [0b00000, 0b00000, 0b10110, 0b11001, 0b10001, 0b10001, 0b10001], // 'n'
    [0b00000, 0b00000, 0b01110, 0b10001, 0b10001, 0b10001, 0b01110], // 'o'
    [0b11110, 0b10001, 0b10001, 0b10001, 0b11110, 0b10000, 0b10000], // 'p' (dropped)
    [0b01111, 0b10001, 0b10001, 0b10001, 0b01111, 0b00001, 0b00001], // 'q' (dropped)
    [0b00000, 0b00000, 0b10110, 0b11001, 0b10000, 0b10000, 0b10000], // 'r'
    [0b00000, 0b00000, 0b01110, 0b10000, 0b01110, 0b00001, 0b11110], // 's'
    [0b01000, 0b01000, 0b11100, 0b01000, 0b01000, 0b01001, 0b00110], // 't'
    [0b00000, 0b00000, 0b10001, 0b10001, 0b10001, 0b10011, 0b01101], // 'u'
    [0b00000, 0b00000, 0b10001, 0b10001, 0b10001, 0b01010, 0b00100], // 'v'
    [0b00000, 0b00000, 0b10001, 0b10001, 0b10101, 0b10101, 0b01010], // 'w'
    [0b00000, 0b00000, 0b10001, 0b01010, 0b00100, 0b01010, 0b10001], // 'x'
    [0b10001, 0b10001, 0b10001, 0b10001, 0b01111, 0b00001, 0b01110], // 'y' (dropped)
    [0b00000, 0b00000, 0b11111, 0b00010, 0b00100, 0b01000, 0b11111], // 'z'
    [0b00010, 0b00100, 0b00100, 0b01000, 0b00100, 0b00100, 0b00010], // '{'
    [0b00100, 0b00100, 0b00100, 0b00100, 0b00100, 0b00100, 0b00100], // '|'
    [0b01000, 0b00100, 0b00100, 0b00010, 0b00100, 0b00100, 0b01000], // '}'
    [0b00000, 0b00000, 0b01000, 0b10101, 0b00010, 0b00000, 0b00000], // '~'
];

/// How far the descender glyphs sit below the others, in font rows.
const DESCENDER_DROP: u32 = 2;

/// Rows to shift `c`'s glyph down: [`DESCENDER_DROP`] for g, p, q, y, else 0.
fn glyph_drop(c: char) -> u32 {
    if matches!(c, 'g' | 'p' | 'q' | 'y') {
        DESCENDER_DROP
    } else {
        0
    }
}

fn glyph(c: char) -> &'static [u8; 7] {
    match c {
        ' '..='~' => &FONT[c as usize - ' ' as usize],
        _ => &UNKNOWN_GLYPH,
    }
}

/// Width in pixels of `text` drawn at `scale` (every character, known or not, takes one
/// cell; there is no trailing gap).
pub fn text_width(text: &str, scale: u32) -> u32 {
    let chars = text.chars().count() as u32;
    (chars * GLYPH_ADVANCE).saturating_sub(1) * scale
}

/// Height in pixels of a line of text at `scale`: that of capitals and digits, which is
/// what layout centres on. The tails of g, p, q and y reach `2 * scale` pixels lower.
pub fn text_height(scale: u32) -> u32 {
    GLYPH_HEIGHT * scale
}

// ---------------------------------------------------------------------------------------
// Canvas
// ---------------------------------------------------------------------------------------

/// An RGB raster, row-major from the top-left. Every drawing call clips to the canvas, so
/// chart code can draw at computed coordinates without bounds checks of its own.
///
/// Coordinates are `i32` so that shapes may start left of or above the canvas.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Canvas {
    width: u32,
    height: u32,
    pixels: Vec<Rgb>,
}

impl Canvas {
    pub fn new(width: u32, height: u32, background: Rgb) -> Canvas {
        Canvas {
            width,
            height,
            pixels: vec![background; width as usize * height as usize],
        }
    }

    pub fn width(&self) -> u32 {
        self.width
    }

    pub fn height(&self) -> u32 {
        self.height
    }

    /// All pixels, row-major from the top-left.
    pub fn pixels(&self) -> &[Rgb] {
        &self.pixels
    }

    /// The pixel at (x, y), or `None` outside the canvas.
    pub fn pixel(&self, x: i32, y: i32) -> Option<Rgb> {
        self.index(x as i64, y as i64).map(|i| self.pixels[i])
    }

    pub fn set_pixel(&mut self, x: i32, y: i32, colour: Rgb) {
        self.set_pixel_wide(x as i64, y as i64, colour);
    }

    fn index(&self, x: i64, y: i64) -> Option<usize> {
        let inside = (0..self.width as i64).contains(&x) && (0..self.height as i64).contains(&y);
        inside.then(|| y as usize * self.width as usize + x as usize)
    }

    fn set_pixel_wide(&mut self, x: i64, y: i64, colour: Rgb) {
        if let Some(i) = self.index(x, y) {
            self.pixels[i] = colour;
        }
    }

    /// Fills the `w`×`h` rectangle whose top-left corner is (x, y); the parts outside the
    /// canvas are skipped, and a zero or negative size draws nothing.
    pub fn fill_rect(&mut self, x: i32, y: i32, w: i32, h: i32, colour: Rgb) {
        let (x, y) = (x as i64, y as i64);
        self.fill_box(x, y, x + w as i64, y + h as i64, colour);
    }

    /// Fills x0..x1 × y0..y1 (ends exclusive). Works in i64 so that no corner overflows.
    fn fill_box(&mut self, x0: i64, y0: i64, x1: i64, y1: i64, colour: Rgb) {
        let x0 = x0.max(0);
        let y0 = y0.max(0);
        let x1 = x1.min(self.width as i64);
        let y1 = y1.min(self.height as i64);
        if x0 >= x1 || y0 >= y1 {
            return;
        }
        let stride = self.width as usize;
        for row in y0 as usize..y1 as usize {
            self.pixels[row * stride + x0 as usize..row * stride + x1 as usize].fill(colour);
        }
    }

    /// A one-pixel outline just inside the `w`×`h` rectangle at (x, y).
    pub fn stroke_rect(&mut self, x: i32, y: i32, w: i32, h: i32, colour: Rgb) {
        if w <= 0 || h <= 0 {
            return;
        }
        let (x, y, w, h) = (x as i64, y as i64, w as i64, h as i64);
        self.fill_box(x, y, x + w, y + 1, colour);
        self.fill_box(x, y + h - 1, x + w, y + h, colour);
        self.fill_box(x, y, x + 1, y + h, colour);
        self.fill_box(x + w - 1, y, x + w, y + h, colour);
    }

    /// A horizontal line from x0 to x1 (both included, either order).
    pub fn hline(&mut self, x0: i32, x1: i32, y: i32, colour: Rgb) {
        let (a, b) = (x0.min(x1) as i64, x0.max(x1) as i64);
        self.fill_box(a, y as i64, b + 1, y as i64 + 1, colour);
    }

    /// A vertical line from y0 to y1 (both included, either order).
    pub fn vline(&mut self, x: i32, y0: i32, y1: i32, colour: Rgb) {
        let (a, b) = (y0.min(y1) as i64, y0.max(y1) as i64);
        self.fill_box(x as i64, a, x as i64 + 1, b + 1, colour);
    }

    /// A horizontal line of `dash`-pixel dashes separated by `gap` pixels, starting with a
    /// dash at the left end.
    pub fn dashed_hline(&mut self, x0: i32, x1: i32, y: i32, dash: u32, gap: u32, colour: Rgb) {
        let (a, b) = (x0.min(x1) as i64, x0.max(x1) as i64);
        let (dash, period) = (dash.max(1) as i64, dash.max(1) as i64 + gap as i64);
        // Start at the first dash that reaches the canvas, so that a far-off start costs
        // nothing.
        let mut x = if a < 0 { a + (-a / period) * period } else { a };
        while x <= b && x < self.width as i64 {
            self.fill_box(x, y as i64, (x + dash).min(b + 1), y as i64 + 1, colour);
            x += period;
        }
    }

    /// A one-pixel Bresenham line from (x0, y0) to (x1, y1), both ends included.
    pub fn line(&mut self, x0: i32, y0: i32, x1: i32, y1: i32, colour: Rgb) {
        self.for_each_line_point(x0, y0, x1, y1, 0, |canvas, x, y| {
            canvas.set_pixel_wide(x, y, colour)
        });
    }

    /// A Bresenham line drawn with a square `thickness`×`thickness` brush centred on it.
    pub fn thick_line(&mut self, x0: i32, y0: i32, x1: i32, y1: i32, thickness: u32, colour: Rgb) {
        let t = thickness.max(1) as i64;
        let before = (t - 1) / 2;
        self.for_each_line_point(x0, y0, x1, y1, t, |canvas, x, y| {
            canvas.fill_box(
                x - before,
                y - before,
                x - before + t,
                y - before + t,
                colour,
            )
        });
    }

    /// Walks the Bresenham points of the line, first clipped to the canvas grown by
    /// `margin` so that lines running far outside (or between huge coordinates) cost only
    /// their visible part. A line that is not clipped gets exactly the textbook pixels.
    fn for_each_line_point(
        &mut self,
        x0: i32,
        y0: i32,
        x1: i32,
        y1: i32,
        margin: i64,
        mut plot: impl FnMut(&mut Canvas, i64, i64),
    ) {
        let lo = -margin;
        let (hi_x, hi_y) = (
            self.width as i64 - 1 + margin,
            self.height as i64 - 1 + margin,
        );
        let inside =
            |x: i32, y: i32| (lo..=hi_x).contains(&(x as i64)) && (lo..=hi_y).contains(&(y as i64));
        let (x0, y0, x1, y1) = if inside(x0, y0) && inside(x1, y1) {
            (x0 as i64, y0 as i64, x1 as i64, y1 as i64)
        } else {
            let bounds = (lo as f64, lo as f64, hi_x as f64, hi_y as f64);
            let ends = (x0 as f64, y0 as f64, x1 as f64, y1 as f64);
            let Some((ax, ay, bx, by)) = clip_segment(ends, bounds) else {
                return;
            };
            let r = |v: f64| v.round() as i64;
            (r(ax), r(ay), r(bx), r(by))
        };
        bresenham(x0, y0, x1, y1, |x, y| plot(self, x, y));
    }

    /// Draws `text` with its top-left corner at (x, y), each font pixel a `scale`×`scale`
    /// square. Characters outside printable ASCII draw as a box.
    pub fn text(&mut self, x: i32, y: i32, text: &str, colour: Rgb, scale: u32) {
        let s = scale as i64;
        for (i, c) in text.chars().enumerate() {
            let left = x as i64 + i as i64 * (GLYPH_ADVANCE as i64 * s);
            if left >= self.width as i64 {
                break;
            }
            let drop = glyph_drop(c) as i64;
            for (row, bits) in glyph(c).iter().enumerate() {
                let top = y as i64 + (row as i64 + drop) * s;
                for col in 0..GLYPH_WIDTH as i64 {
                    if bits & (0b10000 >> col) != 0 {
                        let l = left + col * s;
                        self.fill_box(l, top, l + s, top + s, colour);
                    }
                }
            }
        }
    }

    /// Draws `text` turned 90° anticlockwise (reading upwards), as for a y-axis label. Its
    /// bounding box has its top-left corner at (x, y) and is [`text_height`] wide (plus
    /// the descenders, on its right) and [`text_width`] tall.
    pub fn text_up(&mut self, x: i32, y: i32, text: &str, colour: Rgb, scale: u32) {
        let s = scale as i64;
        let bottom = y as i64 + text_width(text, scale) as i64;
        for (i, c) in text.chars().enumerate() {
            let along = i as i64 * (GLYPH_ADVANCE as i64 * s);
            let drop = glyph_drop(c) as i64;
            for (row, bits) in glyph(c).iter().enumerate() {
                let l = x as i64 + (row as i64 + drop) * s;
                for col in 0..GLYPH_WIDTH as i64 {
                    if bits & (0b10000 >> col) != 0 {
                        let b = bottom - along - col * s;
                        self.fill_box(l, b - s, l + s, b, colour);
                    }
                }
            }
        }
    }

    /// Writes the canvas as an 8-bit RGB PNG to `writer`.
    pub fn encode_png<W: Write>(&self, writer: W) -> io::Result<()> {
        let mut encoder = png::Encoder::new(writer, self.width, self.height);
        encoder.set_color(png::ColorType::Rgb);
        encoder.set_depth(png::BitDepth::Eight);
        let mut png_writer = encoder.write_header().map_err(png_error)?;
        png_writer
            .write_image_data(self.pixels.as_flattened())
            .map_err(png_error)?;
        png_writer.finish().map_err(png_error)
    }

    /// Writes the canvas as an 8-bit RGB PNG file (replacing any file at `path`; the
    /// directory must exist). A zero-sized canvas is an error: PNG cannot hold one.
    pub fn save_png(&self, path: impl AsRef<Path>) -> io::Result<()> {
        let mut file = BufWriter::new(File::create(path)?);
        self.encode_png(&mut file)?;
        // Flushing here, not in drop, so that a full disk is reported.
        file.flush()
    }
}

/// png's errors as io::Error: I/O failures keep their kind, the rest (e.g. a zero-sized
/// image) become `InvalidInput`, since only the caller's image can cause them.
fn png_error(e: png::EncodingError) -> io::Error {
    match e {
        png::EncodingError::IoError(e) => e,
        other => io::Error::new(io::ErrorKind::InvalidInput, other),
    }
}

/// Bresenham's line algorithm over all octants, both ends included.
fn bresenham(x0: i64, y0: i64, x1: i64, y1: i64, mut plot: impl FnMut(i64, i64)) {
    let dx = (x1 - x0).abs();
    let dy = -(y1 - y0).abs();
    let sx = if x0 < x1 { 1 } else { -1 };
    let sy = if y0 < y1 { 1 } else { -1 };
    let (mut x, mut y, mut err) = (x0, y0, dx + dy);
    loop {
        plot(x, y);
        if x == x1 && y == y1 {
            break;
        }
        let e2 = 2 * err;
        if e2 >= dy {
            err += dy;
            x += sx;
        }
        if e2 <= dx {
            err += dx;
            y += sy;
        }
    }
}

/// Liang–Barsky: the part of segment `(x0, y0, x1, y1)` inside the box
/// `(xmin, ymin, xmax, ymax)`, or `None` if it misses the box.
fn clip_segment(
    (x0, y0, x1, y1): (f64, f64, f64, f64),
    (xmin, ymin, xmax, ymax): (f64, f64, f64, f64),
) -> Option<(f64, f64, f64, f64)> {
    let (dx, dy) = (x1 - x0, y1 - y0);
    let (mut t0, mut t1) = (0.0_f64, 1.0_f64);
    for (p, q) in [
        (-dx, x0 - xmin),
        (dx, xmax - x0),
        (-dy, y0 - ymin),
        (dy, ymax - y0),
    ] {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
        } else {
            let r = q / p;
            if p < 0.0 {
                if r > t1 {
                    return None;
                }
                t0 = t0.max(r);
            } else {
                if r < t0 {
                    return None;
                }
                t1 = t1.min(r);
            }
        }
    }
    Some((x0 + t0 * dx, y0 + t0 * dy, x0 + t1 * dx, y0 + t1 * dy))
}

// ---------------------------------------------------------------------------------------
// Chart pieces shared by every chart
// ---------------------------------------------------------------------------------------

const WHITE: Rgb = [255, 255, 255];
const INK: Rgb = [33, 33, 33];
const AXIS: Rgb = [90, 90, 90];
const GRID: Rgb = [228, 228, 228];
/// Band background where a timeline row has no span.
const EMPTY_BAND: Rgb = [242, 242, 242];

/// Text sizes: titles, then everything else (tick labels, legends, axis names). Scale 2
/// makes a 10×14-pixel glyph, the smallest that stays readable in a scaled-down figure.
const TITLE_SCALE: u32 = 3;
const LABEL_SCALE: u32 = 2;
const TITLE_TOP: i32 = 14;
const LEGEND_TOP: i32 = 50;
const LEGEND_LINE: i32 = 24;

/// Chart width; every chart uses it so figures line up in a report.
const CHART_WIDTH: u32 = 1200;

fn label_width(text: &str) -> i32 {
    text_width(text, LABEL_SCALE) as i32
}

fn label_height() -> i32 {
    text_height(LABEL_SCALE) as i32
}

/// Draws `text` horizontally centred on `cx`, kept inside the canvas when it fits.
fn text_centred(canvas: &mut Canvas, cx: i32, y: i32, text: &str, colour: Rgb, scale: u32) {
    let w = text_width(text, scale) as i32;
    let max_left = canvas.width() as i32 - w;
    let left = (cx - w / 2).min(max_left).max(0);
    canvas.text(left, y, text, colour, scale);
}

/// Draws `text` so that it ends at `right`.
fn text_right(canvas: &mut Canvas, right: i32, y: i32, text: &str, colour: Rgb, scale: u32) {
    canvas.text(
        right - text_width(text, scale) as i32,
        y,
        text,
        colour,
        scale,
    );
}

fn draw_title(canvas: &mut Canvas, title: &str) {
    let cx = canvas.width() as i32 / 2;
    text_centred(canvas, cx, TITLE_TOP, title, INK, TITLE_SCALE);
}

/// White or black, whichever reads better on `background` (by Rec. 601 luma).
fn contrasting_ink(background: Rgb) -> Rgb {
    let [r, g, b] = background.map(f64::from);
    if 0.299 * r + 0.587 * g + 0.114 * b > 150.0 {
        INK
    } else {
        WHITE
    }
}

/// Maps `v` from the data interval `d0..d1` onto the pixel interval `p0..p1`. Results are
/// clamped far outside any canvas, so that wild values cannot overflow later arithmetic.
fn map_to_px(v: f64, (d0, d1): (f64, f64), (p0, p1): (i32, i32)) -> i32 {
    let p = p0 as f64 + (v - d0) / (d1 - d0) * (p1 - p0) as f64;
    p.round().clamp(-1.0e6, 1.0e6) as i32
}

/// How a legend entry shows its series.
#[derive(Clone, Copy)]
enum LegendMark {
    Swatch,
    Line,
    Dashed,
}

struct LegendEntry<'a> {
    label: &'a str,
    colour: Rgb,
    mark: LegendMark,
}

const LEGEND_MARK_WIDTH: i32 = 28;
const LEGEND_MARK_GAP: i32 = 8;
const LEGEND_ENTRY_GAP: i32 = 28;

/// Places legend entries left to right, wrapping at `max_width`: each entry's x offset
/// and line number. Charts lay out the legend before allocating the canvas, because the
/// number of lines decides where the plot starts.
fn legend_layout(entries: &[LegendEntry], max_width: i32) -> Vec<(i32, i32)> {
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

fn legend_lines(layout: &[(i32, i32)]) -> i32 {
    layout.last().map_or(0, |&(_, line)| line + 1)
}

fn draw_legend(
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
struct Ticks {
    step: f64,
    decimals: usize,
    values: Vec<f64>,
}

impl Ticks {
    fn label(&self, v: f64) -> String {
        let s = format!("{:.*}", self.decimals, v);
        // A tick just below zero formats as "-0" or "-0.0"; that is zero.
        if s.starts_with('-') && s[1..].chars().all(|c| c == '0' || c == '.') {
            s[1..].to_string()
        } else {
            s
        }
    }

    fn widest_label(&self) -> i32 {
        self.values
            .iter()
            .map(|&v| label_width(&self.label(v)))
            .max()
            .unwrap_or(0)
    }
}

/// The nice step for about `target` intervals over `range` (> 0), and its decimals.
fn nice_step(range: f64, target: usize) -> (f64, usize) {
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
fn ticks_within(min: f64, max: f64, target: usize) -> Ticks {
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
fn nice_axis(min: f64, max: f64, target: usize) -> ((f64, f64), Ticks) {
    let (step, _) = nice_step(max - min, target);
    let lo = (min / step + 1e-9).floor() * step;
    let hi = (max / step - 1e-9).ceil() * step;
    ((lo, hi), ticks_within(lo, hi, target))
}

/// The tightest nice ticks within `min..=max` whose labels, centred on the ticks, keep a
/// readable gap on an axis `pixels` wide.
fn readable_ticks(min: f64, max: f64, pixels: i32, widen: bool) -> ((f64, f64), Ticks) {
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
fn data_extent(values: impl Iterator<Item = f64>) -> (f64, f64) {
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
fn value_decimals(largest: f64) -> usize {
    if !largest.is_finite() || largest == 0.0 {
        return 0;
    }
    (2 - largest.abs().log10().floor() as i32).clamp(0, 4) as usize
}

/// `v` with `decimals` decimals; "n/a" when not finite.
fn format_value(v: f64, decimals: usize) -> String {
    if v.is_finite() {
        format!("{v:.decimals$}")
    } else {
        "n/a".to_string()
    }
}

fn invalid_input(message: String) -> io::Error {
    io::Error::new(io::ErrorKind::InvalidInput, message)
}

// ---------------------------------------------------------------------------------------
// Timeline
// ---------------------------------------------------------------------------------------

/// A labelled interval of a timeline row: class `class` (an index into the chart's class
/// names and the palette) from `t_start` to `t_end`, in seconds.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Span {
    pub t_start: f64,
    pub t_end: f64,
    pub class: usize,
}

const TIMELINE_ROW_PITCH: i32 = 90;
const TIMELINE_BAND_HEIGHT: i32 = 60;
/// Below the last band: axis, ticks, tick labels and the axis name.
const TIMELINE_BOTTOM: i32 = 66;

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

fn draw_timeline(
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
fn class_runs(spans: &[Span]) -> Vec<Span> {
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
                let c = canvas.pixels[(y * canvas.width() + x) as usize];
                out.set_pixel(x as i32, (y0 + y) as i32, c);
            }
        }
    }
    out.save_png(path)
}

// ---------------------------------------------------------------------------------------
// Line chart
// ---------------------------------------------------------------------------------------

const LINE_CHART_HEIGHT: u32 = 700;
/// Series with at most this many points get a marker at every point, so that sparse
/// curves (a few evaluations) show where the measurements are.
const MARKER_MAX_POINTS: usize = 40;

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

fn draw_line_chart(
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

/// Horizontal grid lines, tick marks and right-aligned labels of a y axis.
fn draw_y_ticks(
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
fn draw_y_label(canvas: &mut Canvas, y_label: &str, plot_top: i32, plot_bottom: i32) {
    let length = label_width(y_label);
    let top = ((plot_top + plot_bottom) / 2 - length / 2).max(0);
    canvas.text_up(16, top, y_label, INK, LABEL_SCALE);
}

// ---------------------------------------------------------------------------------------
// Bar chart
// ---------------------------------------------------------------------------------------

const BAR_CHART_HEIGHT: u32 = 600;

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

fn draw_bar_chart(title: &str, y_label: &str, bars: &[(&str, f64)]) -> Canvas {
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
fn fit_label(label: &str, available: i32) -> (String, u32) {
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

#[cfg(test)]
mod tests {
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
}
