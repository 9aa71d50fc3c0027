//! Appearance gain and offset per channel, by least squares on pixel values.

use serde::{Deserialize, Serialize};

use crate::error::{CsaError, Result};
use crate::image::Image;

/// Per-channel affine appearance map: `out_c = gain_c · in_c + offset_c`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Appearance {
    pub gain: Vec<f64>,
    pub offset: Vec<f64>,
}

impl Appearance {
    /// The unchanged appearance for `channels` channels.
    pub fn identity(channels: usize) -> Appearance {
        Appearance {
            gain: vec![1.0; channels],
            offset: vec![0.0; channels],
        }
    }

    /// Number of channels.
    pub fn channels(&self) -> usize {
        self.gain.len()
    }

    /// Applies the map to an image with the same number of channels.
    pub fn apply(&self, img: &Image) -> Result<Image> {
        self.check_channels(img)?;
        Ok(img.map(|v, c| (self.gain[c] * f64::from(v) + self.offset[c]) as f32))
    }

    /// Undoes the map: `in_c = (out_c − offset_c) / gain_c`.
    pub fn invert(&self, img: &Image) -> Result<Image> {
        self.check_channels(img)?;
        Ok(img.map(|v, c| ((f64::from(v) - self.offset[c]) / self.gain[c]) as f32))
    }

    fn check_channels(&self, img: &Image) -> Result<()> {
        if img.channels() != self.channels() {
            return Err(CsaError::ShapeMismatch {
                what: "appearance channels".into(),
                expected: self.channels(),
                found: img.channels(),
            });
        }
        Ok(())
    }

    /// Least-squares fit of `shifted = gain · source + offset` per channel, over the pixels
    /// at least `margin` from the border (where a translation brought in new content).
    ///
    /// The images must be aligned; [`super::fit_observation`] aligns them first.
    pub fn fit(source: &Image, shifted: &Image, margin: usize) -> Result<Appearance> {
        source.same_shape(shifted, "appearance fit")?;
        let (w, h) = (source.width(), source.height());
        if 2 * margin >= w || 2 * margin >= h {
            return Err(CsaError::InvalidArgument {
                name: "margin".into(),
                reason: format!("margin {margin} leaves no pixels in a {w}x{h} image"),
            });
        }
        let channels = source.channels();
        let mut gain = Vec::with_capacity(channels);
        let mut offset = Vec::with_capacity(channels);
        for c in 0..channels {
            let (mut n, mut sx, mut sy, mut sxx, mut sxy) = (0.0, 0.0, 0.0, 0.0, 0.0);
            for y in margin..h - margin {
                for x in margin..w - margin {
                    let a = f64::from(source.get(x, y, c));
                    let b = f64::from(shifted.get(x, y, c));
                    n += 1.0;
                    sx += a;
                    sy += b;
                    sxx += a * a;
                    sxy += a * b;
                }
            }
            let var = sxx - sx * sx / n;
            if var.is_nan() || var <= 1e-12 * n {
                return Err(CsaError::SingularSystem {
                    what: format!("appearance fit: channel {c} of the source is flat"),
                });
            }
            let g = (sxy - sx * sy / n) / var;
            gain.push(g);
            offset.push((sy - g * sx) / n);
        }
        Ok(Appearance { gain, offset })
    }

    /// Fit by matching per-channel mean and standard deviation over the interior:
    /// `gain = std(shifted) / std(source)`, `offset = mean(shifted) − gain · mean(source)`.
    ///
    /// For images that are aligned only to the nearest pixel: a sub-pixel remainder
    /// decorrelates fine texture, which biases the least-squares slope toward zero, but it
    /// barely changes the value distribution over the same region. Assumes a positive gain.
    pub fn fit_moments(source: &Image, shifted: &Image, margin: usize) -> Result<Appearance> {
        source.same_shape(shifted, "appearance fit")?;
        let (w, h) = (source.width(), source.height());
        if 2 * margin >= w || 2 * margin >= h {
            return Err(CsaError::InvalidArgument {
                name: "margin".into(),
                reason: format!("margin {margin} leaves no pixels in a {w}x{h} image"),
            });
        }
        let moments = |img: &Image, c: usize| {
            let (mut n, mut s, mut ss) = (0.0, 0.0, 0.0);
            for y in margin..h - margin {
                for x in margin..w - margin {
                    let v = f64::from(img.get(x, y, c));
                    n += 1.0;
                    s += v;
                    ss += v * v;
                }
            }
            let mean = s / n;
            (mean, (ss / n - mean * mean).max(0.0).sqrt())
        };
        let channels = source.channels();
        let mut gain = Vec::with_capacity(channels);
        let mut offset = Vec::with_capacity(channels);
        for c in 0..channels {
            let (mx, sx) = moments(source, c);
            let (my, sy) = moments(shifted, c);
            if sx.is_nan() || sx <= 1e-12 {
                return Err(CsaError::SingularSystem {
                    what: format!("appearance fit: channel {c} of the source is flat"),
                });
            }
            let g = sy / sx;
            gain.push(g);
            offset.push(my - g * mx);
        }
        Ok(Appearance { gain, offset })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::Texture;

    #[test]
    fn recovers_gain_and_offset_per_channel() {
        let source = Texture::new(3).image(24, 20, 3, 0.0, 0.0);
        let truth = Appearance {
            gain: vec![1.2, 0.9, 1.05],
            offset: vec![0.1, -0.05, 0.0],
        };
        let shifted = truth.apply(&source).unwrap();
        let fit = Appearance::fit(&source, &shifted, 0).unwrap();
        let moments = Appearance::fit_moments(&source, &shifted, 0).unwrap();
        for c in 0..3 {
            assert!(
                (moments.gain[c] - truth.gain[c]).abs() < 1e-5,
                "{moments:?}"
            );
            assert!(
                (moments.offset[c] - truth.offset[c]).abs() < 1e-5,
                "{moments:?}"
            );
            assert!((fit.gain[c] - truth.gain[c]).abs() < 1e-5, "{fit:?}");
            assert!((fit.offset[c] - truth.offset[c]).abs() < 1e-5, "{fit:?}");
        }
        let back = fit.invert(&shifted).unwrap();
        for (a, b) in back.data().iter().zip(source.data()) {
            assert!((a - b).abs() < 1e-4);
        }
    }

    #[test]
    fn flat_source_and_oversized_margin_are_refused() {
        let flat = Image::new(8, 8, 1, vec![0.5; 64]).unwrap();
        assert!(matches!(
            Appearance::fit(&flat, &flat, 0),
            Err(CsaError::SingularSystem { .. })
        ));
        assert!(matches!(
            Appearance::fit(&flat, &flat, 4),
            Err(CsaError::InvalidArgument { .. })
        ));
    }
}
