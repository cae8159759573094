//! The raster every chart is drawn on: an RGB canvas that clips every call (rectangles,
//! lines, text across and upwards) and writes itself as PNG.

use crate::Rgb;
use crate::font::{GLYPH_ADVANCE, GLYPH_WIDTH, glyph, glyph_drop, text_width};
use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::Path;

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
    /// A `width` × `height` canvas filled with `background`.
    pub fn new(width: u32, height: u32, background: Rgb) -> Canvas {
        Canvas {
            width,
            height,
            pixels: vec![background; width as usize * height as usize],
        }
    }

    /// Its width in pixels.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Its height in pixels.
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

    /// Paints the pixel at (x, y); nothing outside the canvas.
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
    /// bounding box has its top-left corner at (x, y) and is [`text_height`](crate::text_height) wide (plus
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
pub(crate) fn png_error(e: png::EncodingError) -> io::Error {
    match e {
        png::EncodingError::IoError(e) => e,
        other => io::Error::new(io::ErrorKind::InvalidInput, other),
    }
}

/// Bresenham's line algorithm over all octants, both ends included.
pub(crate) fn bresenham(x0: i64, y0: i64, x1: i64, y1: i64, mut plot: impl FnMut(i64, i64)) {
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
pub(crate) fn clip_segment(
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
