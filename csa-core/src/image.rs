//! A plain `f32` image: the currency between renderers and the observation fits.

use crate::error::{CsaError, Result};

/// A row-major image with interleaved channels: `data[(y * width + x) * channels + c]`.
///
/// Grey images have one channel; RGB three. Values are whatever the renderer produced
/// (0..1 or 0..255); the fits do not assume a range.
#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    width: usize,
    height: usize,
    channels: usize,
    data: Vec<f32>,
}

impl Image {
    /// Wraps `data`, checking that its length is `width · height · channels`.
    pub fn new(width: usize, height: usize, channels: usize, data: Vec<f32>) -> Result<Image> {
        if width == 0 || height == 0 || channels == 0 {
            return Err(CsaError::InvalidArgument {
                name: "image".into(),
                reason: format!("empty image {width}x{height}x{channels}"),
            });
        }
        let expected = width * height * channels;
        if data.len() != expected {
            return Err(CsaError::ShapeMismatch {
                what: format!("image data for {width}x{height}x{channels}"),
                expected,
                found: data.len(),
            });
        }
        Ok(Image {
            width,
            height,
            channels,
            data,
        })
    }

    /// An image whose pixel `(x, y, c)` is `f(x, y, c)`.
    pub fn from_fn(
        width: usize,
        height: usize,
        channels: usize,
        mut f: impl FnMut(usize, usize, usize) -> f32,
    ) -> Result<Image> {
        let mut data = Vec::with_capacity(width * height * channels);
        for y in 0..height {
            for x in 0..width {
                for c in 0..channels {
                    data.push(f(x, y, c));
                }
            }
        }
        Image::new(width, height, channels, data)
    }

    pub fn width(&self) -> usize {
        self.width
    }

    pub fn height(&self) -> usize {
        self.height
    }

    pub fn channels(&self) -> usize {
        self.channels
    }

    /// The raw interleaved values.
    pub fn data(&self) -> &[f32] {
        &self.data
    }

    /// The value at `(x, y)` in channel `c`.
    pub fn get(&self, x: usize, y: usize, c: usize) -> f32 {
        self.data[(y * self.width + x) * self.channels + c]
    }

    /// Bilinear sample at a real position, clamped to the border.
    pub fn sample(&self, x: f64, y: f64, c: usize) -> f32 {
        let max_x = (self.width - 1) as f64;
        let max_y = (self.height - 1) as f64;
        let x = x.clamp(0.0, max_x);
        let y = y.clamp(0.0, max_y);
        let x0 = x.floor() as usize;
        let y0 = y.floor() as usize;
        let x1 = (x0 + 1).min(self.width - 1);
        let y1 = (y0 + 1).min(self.height - 1);
        let fx = (x - x0 as f64) as f32;
        let fy = (y - y0 as f64) as f32;
        let top = self.get(x0, y0, c) * (1.0 - fx) + self.get(x1, y0, c) * fx;
        let bottom = self.get(x0, y1, c) * (1.0 - fx) + self.get(x1, y1, c) * fx;
        top * (1.0 - fy) + bottom * fy
    }

    /// The image with its content moved by `(dx, dy)` pixels (bilinear, border clamped):
    /// `out(x, y) = self(x − dx, y − dy)`.
    pub fn translated(&self, dx: f64, dy: f64) -> Image {
        let mut data = Vec::with_capacity(self.data.len());
        for y in 0..self.height {
            for x in 0..self.width {
                for c in 0..self.channels {
                    data.push(self.sample(x as f64 - dx, y as f64 - dy, c));
                }
            }
        }
        Image { data, ..*self }
    }

    /// Applies `f(value, channel)` to every value.
    pub fn map(&self, mut f: impl FnMut(f32, usize) -> f32) -> Image {
        let channels = self.channels;
        let data = self
            .data
            .iter()
            .enumerate()
            .map(|(i, v)| f(*v, i % channels))
            .collect();
        Image { data, ..*self }
    }

    pub(crate) fn same_shape(&self, other: &Image, what: &str) -> Result<()> {
        if (self.width, self.height, self.channels) != (other.width, other.height, other.channels) {
            return Err(CsaError::ShapeMismatch {
                what: format!(
                    "{what}: images {}x{}x{} and {}x{}x{}",
                    self.width,
                    self.height,
                    self.channels,
                    other.width,
                    other.height,
                    other.channels
                ),
                expected: self.data.len(),
                found: other.data.len(),
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn new_checks_length() {
        assert!(matches!(
            Image::new(2, 2, 3, vec![0.0; 11]),
            Err(CsaError::ShapeMismatch {
                expected: 12,
                found: 11,
                ..
            })
        ));
        assert!(matches!(
            Image::new(0, 2, 1, vec![]),
            Err(CsaError::InvalidArgument { .. })
        ));
    }

    #[test]
    fn integer_translation_moves_content() {
        let img = Image::from_fn(8, 6, 1, |x, y, _| (x + 10 * y) as f32).unwrap();
        let moved = img.translated(2.0, 1.0);
        assert_eq!(moved.get(5, 4, 0), img.get(3, 3, 0));
    }
}
