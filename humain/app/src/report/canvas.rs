//! A small RGB canvas for figures: lines, filled circles and rectangles, and text from an
//! 8x8 bitmap font. Clipped everywhere, so callers may draw partly outside.

use crate::{Error, Result};
use font8x8::legacy::BASIC_LEGACY;
use image::{Rgb, RgbImage};
use std::path::Path;

pub type Color = [u8; 3];

pub const WHITE: Color = [255, 255, 255];
pub const BLACK: Color = [0, 0, 0];
pub const GREY: Color = [160, 160, 160];
pub const LIGHT_GREY: Color = [225, 225, 225];
/// A palette that stays distinguishable for the usual handful of series.
pub const PALETTE: [Color; 8] = [
    [31, 119, 180],
    [214, 39, 40],
    [44, 160, 44],
    [255, 127, 14],
    [148, 103, 189],
    [140, 86, 75],
    [227, 119, 194],
    [23, 190, 207],
];

pub struct Canvas {
    pub img: RgbImage,
    /// Drawing is limited to this rectangle [x0, x1) x [y0, y1) (the whole canvas unless
    /// set), so a panel can be drawn without spilling into its neighbours.
    pub clip: (i64, i64, i64, i64),
}

impl Canvas {
    pub fn new(w: u32, h: u32, bg: Color) -> Canvas {
        Canvas {
            img: RgbImage::from_pixel(w, h, Rgb(bg)),
            clip: (0, 0, w as i64, h as i64),
        }
    }
    /// Drawing anywhere again.
    pub fn unclip(&mut self) {
        self.clip = (0, 0, self.width(), self.height());
    }
    /// The drawable rectangle: the clip within the canvas.
    fn bounds(&self) -> (i64, i64, i64, i64) {
        let (x0, y0, x1, y1) = self.clip;
        (
            x0.max(0),
            y0.max(0),
            x1.min(self.width()),
            y1.min(self.height()),
        )
    }
    pub fn width(&self) -> i64 {
        self.img.width() as i64
    }
    pub fn height(&self) -> i64 {
        self.img.height() as i64
    }
    pub fn put(&mut self, x: i64, y: i64, c: Color) {
        let (bx0, by0, bx1, by1) = self.bounds();
        if x >= bx0 && y >= by0 && x < bx1 && y < by1 {
            self.img.put_pixel(x as u32, y as u32, Rgb(c));
        }
    }
    pub fn fill_rect(&mut self, x0: i64, y0: i64, x1: i64, y1: i64, c: Color) {
        let (bx0, by0, bx1, by1) = self.bounds();
        for y in y0.max(by0)..y1.min(by1) {
            for x in x0.max(bx0)..x1.min(bx1) {
                self.img.put_pixel(x as u32, y as u32, Rgb(c));
            }
        }
    }
    /// A line `thick` pixels wide (Bresenham with a square brush).
    pub fn line(&mut self, (x0, y0): (f64, f64), (x1, y1): (f64, f64), thick: i64, c: Color) {
        if !(x0.is_finite() && y0.is_finite() && x1.is_finite() && y1.is_finite()) {
            return;
        }
        let n = ((x1 - x0).abs().max((y1 - y0).abs()).ceil() as i64).clamp(1, 100_000);
        let r = (thick - 1) / 2;
        for i in 0..=n {
            let t = i as f64 / n as f64;
            let (x, y) = (
                (x0 + (x1 - x0) * t).round() as i64,
                (y0 + (y1 - y0) * t).round() as i64,
            );
            self.fill_rect(x - r, y - r, x - r + thick, y - r + thick, c);
        }
    }
    pub fn circle(&mut self, cx: f64, cy: f64, radius: f64, c: Color) {
        let (x0, x1) = ((cx - radius).floor() as i64, (cx + radius).ceil() as i64);
        let (y0, y1) = ((cy - radius).floor() as i64, (cy + radius).ceil() as i64);
        for y in y0..=y1 {
            for x in x0..=x1 {
                let (dx, dy) = (x as f64 - cx, y as f64 - cy);
                if dx * dx + dy * dy <= radius * radius {
                    self.put(x, y, c);
                }
            }
        }
    }
    /// Text with its top-left corner at (x, y); `scale` multiplies the 8x8 glyphs.
    pub fn text(&mut self, x: i64, y: i64, s: &str, scale: i64, c: Color) {
        for (i, ch) in s.chars().enumerate() {
            let glyph = BASIC_LEGACY
                .get(ch as usize)
                .copied()
                .unwrap_or(BASIC_LEGACY['?' as usize]);
            for (row, bits) in glyph.iter().enumerate() {
                for col in 0..8 {
                    if bits & (1 << col) != 0 {
                        let px = x + (i as i64 * 8 + col) * scale;
                        let py = y + row as i64 * scale;
                        self.fill_rect(px, py, px + scale, py + scale, c);
                    }
                }
            }
        }
    }
    pub fn text_width(s: &str, scale: i64) -> i64 {
        s.chars().count() as i64 * 8 * scale
    }
    /// Copies an RGB8 image of w x h in with its top-left corner at (x, y), each pixel
    /// drawn as a `scale` x `scale` square.
    pub fn blit_scaled(&mut self, x: i64, y: i64, rgb: &[u8], w: usize, h: usize, scale: i64) {
        for sy in 0..h {
            for sx in 0..w {
                let o = (sy * w + sx) * 3;
                let (px, py) = (x + sx as i64 * scale, y + sy as i64 * scale);
                let c = [rgb[o], rgb[o + 1], rgb[o + 2]];
                self.fill_rect(px, py, px + scale, py + scale, c);
            }
        }
    }
    /// Writes the PNG atomically (a temporary file renamed over `path`): a crash leaves the
    /// old file or the new one, and a symlink at `path` is replaced, not written through.
    pub fn save_png(&self, path: &Path) -> Result<()> {
        let mut png = std::io::Cursor::new(Vec::new());
        self.img
            .write_to(&mut png, image::ImageFormat::Png)
            .map_err(|e| Error::format(path, format!("cannot encode the PNG: {e}")))?;
        humain_nn::safetensors::write_atomic(path, png.get_ref())?;
        Ok(())
    }
}
