//! An RGB8 image with line drawing, blending and text.

use std::path::Path;

/// An RGB colour.
pub type Rgb = [u8; 3];

/// A row-major RGB8 image.
#[derive(Debug, Clone, PartialEq)]
pub struct Canvas {
    pub width: u32,
    pub height: u32,
    pub pixels: Vec<Rgb>,
}

impl Canvas {
    /// A canvas filled with `fill`.
    pub fn new(width: u32, height: u32, fill: Rgb) -> Self {
        Canvas {
            width,
            height,
            pixels: vec![fill; width as usize * height as usize],
        }
    }

    fn index(&self, x: i64, y: i64) -> Option<usize> {
        (x >= 0 && y >= 0 && x < self.width as i64 && y < self.height as i64)
            .then(|| y as usize * self.width as usize + x as usize)
    }

    /// Set one pixel (ignored outside the image).
    pub fn put(&mut self, x: i64, y: i64, c: Rgb) {
        if let Some(i) = self.index(x, y) {
            self.pixels[i] = c;
        }
    }

    /// Blend one pixel towards `c` by `alpha` in `[0, 1]`.
    pub fn blend(&mut self, x: i64, y: i64, c: Rgb, alpha: f32) {
        if let Some(i) = self.index(x, y) {
            let p = &mut self.pixels[i];
            for k in 0..3 {
                p[k] = (p[k] as f32 * (1.0 - alpha) + c[k] as f32 * alpha).round() as u8;
            }
        }
    }

    /// A line of the given thickness (pixels) between two points in pixel coordinates.
    pub fn line(&mut self, a: (f32, f32), b: (f32, f32), c: Rgb, thickness: u32) {
        let (dx, dy) = (b.0 - a.0, b.1 - a.1);
        let steps = dx.abs().max(dy.abs()).ceil().clamp(1.0, 20_000.0) as usize;
        let r = thickness as i64 / 2;
        for s in 0..=steps {
            let t = s as f32 / steps as f32;
            let (x, y) = ((a.0 + t * dx).round() as i64, (a.1 + t * dy).round() as i64);
            for oy in -r..=r {
                for ox in -r..=r {
                    self.put(x + ox, y + oy, c);
                }
            }
        }
    }

    /// An axis-aligned rectangle outline.
    pub fn rect(&mut self, x0: f32, y0: f32, x1: f32, y1: f32, c: Rgb, thickness: u32) {
        self.line((x0, y0), (x1, y0), c, thickness);
        self.line((x1, y0), (x1, y1), c, thickness);
        self.line((x1, y1), (x0, y1), c, thickness);
        self.line((x0, y1), (x0, y0), c, thickness);
    }

    /// Text in the 5×7 font scaled by `scale`, top-left at `(x, y)`, on a dark backing box.
    pub fn text(&mut self, x: i64, y: i64, s: &str, c: Rgb, scale: u32) {
        let scale = scale.max(1) as i64;
        let w = s.chars().count() as i64 * 6 * scale;
        for yy in y - scale..y + 8 * scale {
            for xx in x - scale..x + w {
                self.blend(xx, yy, [0, 0, 0], 0.55);
            }
        }
        for (i, ch) in s.chars().enumerate() {
            let glyph = super::font::glyph(ch);
            for (row, bits) in glyph.iter().enumerate() {
                for col in 0..5 {
                    if bits & (0x10 >> col) != 0 {
                        for sy in 0..scale {
                            for sx in 0..scale {
                                self.put(
                                    x + (i as i64 * 6 + col) * scale + sx,
                                    y + row as i64 * scale + sy,
                                    c,
                                );
                            }
                        }
                    }
                }
            }
        }
    }

    /// Place `other` with its top-left corner at `(x, y)`.
    pub fn paste(&mut self, other: &Canvas, x: i64, y: i64) {
        for oy in 0..other.height as i64 {
            for ox in 0..other.width as i64 {
                let c = other.pixels[(oy * other.width as i64 + ox) as usize];
                self.put(x + ox, y + oy, c);
            }
        }
    }

    /// Write as an 8-bit RGB PNG.
    ///
    /// # Errors
    /// The file cannot be created or encoded.
    pub fn save_png(&self, path: &Path) -> Result<(), super::VizError> {
        let bytes: Vec<u8> = self.pixels.iter().flatten().copied().collect();
        image::save_buffer(
            path,
            &bytes,
            self.width,
            self.height,
            image::ColorType::Rgb8,
        )
        .map_err(|e| super::VizError {
            path: path.to_path_buf(),
            why: e.to_string(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_hit_their_end_points_and_clip_outside() {
        let mut c = Canvas::new(20, 10, [0, 0, 0]);
        c.line((1.0, 1.0), (18.0, 8.0), [255, 0, 0], 1);
        c.line((-50.0, 5.0), (100.0, 5.0), [0, 255, 0], 1);
        assert_eq!(c.pixels[20 + 1], [255, 0, 0]);
        assert_eq!(c.pixels[8 * 20 + 18], [255, 0, 0]);
        assert!((0..20).all(|x| c.pixels[5 * 20 + x] == [0, 255, 0]));
    }

    #[test]
    fn text_draws_pixels() {
        let mut c = Canvas::new(40, 12, [0, 0, 0]);
        c.text(2, 2, "A1", [255, 255, 255], 1);
        let lit = c.pixels.iter().filter(|p| **p == [255, 255, 255]).count();
        assert!(lit > 10, "{lit}");
    }
}
