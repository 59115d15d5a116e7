//! The drawing surface of the plots: pixels, lines, markers and bitmap text, clipped to the image.

use image::{Rgb, RgbImage};

use super::font::glyph;
use super::{AXIS, Axes, CHAR_ADVANCE, GRID, LINE_WIDTH, TEXT, TEXT_SCALE, tick_label, ticks};

/// An image with the drawing operations the plot needs; everything is clipped to the image.
pub(super) struct Canvas(pub(super) RgbImage);

impl Canvas {
    pub(super) fn put(&mut self, x: i64, y: i64, colour: Rgb<u8>) {
        if let (Ok(x), Ok(y)) = (u32::try_from(x), u32::try_from(y))
            && x < self.0.width()
            && y < self.0.height()
        {
            self.0.put_pixel(x, y, colour);
        }
    }

    pub(super) fn fill_rect(&mut self, x: i64, y: i64, width: i64, height: i64, colour: Rgb<u8>) {
        for yy in y..y + height {
            for xx in x..x + width {
                self.put(xx, yy, colour);
            }
        }
    }

    /// A filled square of side `size` centred on `(x, y)`.
    pub(super) fn square(&mut self, x: i64, y: i64, size: i64, colour: Rgb<u8>) {
        self.fill_rect(x - size / 2, y - size / 2, size, size, colour);
    }

    /// A straight line `width` pixels wide; both end pixels are covered.
    pub(super) fn line(&mut self, (u0, v0): (f64, f64), (u1, v1): (f64, f64), width: i64, colour: Rgb<u8>) {
        // The plotted points lie inside the image, so the step count stays within its diagonal.
        let steps = (u1 - u0).abs().max((v1 - v0).abs()).ceil().min(4096.0) as i64;
        for k in 0..=steps {
            let f = if steps == 0 { 0.0 } else { k as f64 / steps as f64 };
            let (u, v) = (
                (u0 + f * (u1 - u0)).round() as i64,
                (v0 + f * (v1 - v0)).round() as i64,
            );
            self.fill_rect(u - width / 2, v - width / 2, width, width, colour);
        }
    }

    /// Lines between consecutive points; a `None` breaks the line, and a point with no neighbour is drawn as a
    /// square.
    pub(super) fn polyline(&mut self, points: &[Option<(f64, f64)>], colour: Rgb<u8>) {
        for (i, point) in points.iter().enumerate() {
            let Some(p) = *point else { continue };
            let previous = i.checked_sub(1).and_then(|j| points[j]);
            let next = points.get(i + 1).copied().flatten();
            match next {
                Some(q) => self.line(p, q, LINE_WIDTH, colour),
                None if previous.is_none() => self.square(p.0.round() as i64, p.1.round() as i64, 5, colour),
                None => {}
            }
        }
    }

    /// The grid at the ticks, the frame, and the tick labels (those of the x axis only if `x_labels`).
    pub(super) fn draw_axes(&mut self, axes: &Axes, x_labels: bool) {
        let (left, top, right, bottom) = (
            axes.left.round() as i64,
            axes.top.round() as i64,
            axes.right.round() as i64,
            axes.bottom.round() as i64,
        );
        let (x_ticks, x_step) = ticks(axes.x);
        for &value in &x_ticks {
            let u = axes.project(value, axes.y.lo).0.round() as i64;
            self.fill_rect(u, top, 1, bottom - top, GRID);
            if x_labels {
                self.fill_rect(u, bottom, 1, 6, AXIS);
                let label = tick_label(value, x_step);
                let w = text_width(&label);
                self.text(u - w / 2, bottom + 10, &label, TEXT);
            }
        }
        let (y_ticks, y_step) = ticks(axes.y);
        for &value in &y_ticks {
            let v = axes.project(axes.x.lo, value).1.round() as i64;
            self.fill_rect(left, v, right - left, 1, GRID);
            self.fill_rect(left - 6, v, 6, 1, AXIS);
            let label = tick_label(value, y_step);
            let w = text_width(&label);
            self.text(left - 10 - w, v - 7, &label, TEXT);
        }
        self.fill_rect(left, top, right - left + 1, 1, AXIS);
        self.fill_rect(left, bottom, right - left + 1, 1, AXIS);
        self.fill_rect(left, top, 1, bottom - top + 1, AXIS);
        self.fill_rect(right, top, 1, bottom - top + 1, AXIS);
    }

    /// `text` with its top-left corner at `(x, y)`.
    pub(super) fn text(&mut self, x: i64, y: i64, text: &str, colour: Rgb<u8>) {
        for (i, c) in text.chars().enumerate() {
            let rows = glyph(c);
            let x0 = x + i as i64 * CHAR_ADVANCE;
            for (row, bits) in rows.iter().enumerate() {
                for (column, bit) in bits.bytes().enumerate() {
                    if bit == b'#' {
                        self.fill_rect(
                            x0 + column as i64 * TEXT_SCALE,
                            y + row as i64 * TEXT_SCALE,
                            TEXT_SCALE,
                            TEXT_SCALE,
                            colour,
                        );
                    }
                }
            }
        }
    }

    /// `text` centred horizontally under the frame of `axes`, its top at `y`.
    pub(super) fn centred_text(&mut self, axes: Axes, y: i64, text: &str) {
        let centre = (0.5 * (axes.left + axes.right)).round() as i64;
        self.text(centre - text_width(text) / 2, y, text, TEXT);
    }
}

/// Width of `text` on the image, pixels.
fn text_width(text: &str) -> i64 {
    let n = text.chars().count() as i64;
    if n == 0 { 0 } else { n * CHAR_ADVANCE - TEXT_SCALE }
}
