//! Pixel translation by phase correlation with upsampled-DFT sub-pixel refinement.
//!
//! The coarse peak of the normalized cross-power spectrum gives the integer shift; the
//! inverse DFT is then evaluated on a fine grid around it (the matrix-multiply DFT of
//! Guizar-Sicairos et al. 2008), which is unbiased for sub-pixel shifts, unlike a parabola
//! through the coarse peak.

use std::f64::consts::PI;

use rustfft::FftPlanner;
use rustfft::num_complex::Complex64;

use crate::error::{CsaError, Result};
use crate::image::Image;

/// Knobs of [`estimate_translation`].
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PhaseCorrelation {
    /// Fine-grid points per pixel in the refinement (resolution `1/upsample` px).
    pub upsample: usize,
    /// Multiply by a Hann window first, so content entering and leaving at the borders of a
    /// non-circular shift does not produce a spurious peak at zero.
    pub window: bool,
    /// Added to each bin's magnitude before normalizing, as a fraction of the mean
    /// magnitude: 0 is pure phase correlation.
    pub whitening_floor: f64,
}

impl Default for PhaseCorrelation {
    fn default() -> Self {
        PhaseCorrelation {
            upsample: 50,
            window: true,
            whitening_floor: 0.1,
        }
    }
}

/// An estimated translation: `shifted(x) ≈ source(x − (dx, dy))`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Translation {
    pub dx: f64,
    pub dy: f64,
    /// Height of the correlation peak, 1 for a perfect circular shift; low values mean the
    /// images barely match.
    pub peak: f64,
}

/// 2-D FFT of a real `height × width` grid, rows then columns, in place.
fn fft2(
    data: &mut [Complex64],
    width: usize,
    height: usize,
    planner: &mut FftPlanner<f64>,
    inverse: bool,
) {
    let row_fft = if inverse {
        planner.plan_fft_inverse(width)
    } else {
        planner.plan_fft_forward(width)
    };
    for row in data.chunks_exact_mut(width) {
        row_fft.process(row);
    }
    let col_fft = if inverse {
        planner.plan_fft_inverse(height)
    } else {
        planner.plan_fft_forward(height)
    };
    let mut column = vec![Complex64::new(0.0, 0.0); height];
    for x in 0..width {
        for y in 0..height {
            column[y] = data[y * width + x];
        }
        col_fft.process(&mut column);
        for y in 0..height {
            data[y * width + x] = column[y];
        }
    }
}

fn hann(n: usize, i: usize) -> f64 {
    if n <= 1 {
        1.0
    } else {
        0.5 - 0.5 * (2.0 * PI * i as f64 / (n - 1) as f64).cos()
    }
}

/// Spectrum of one channel after removing its mean and optionally windowing.
fn channel_spectrum(
    img: &Image,
    c: usize,
    window: bool,
    planner: &mut FftPlanner<f64>,
) -> Vec<Complex64> {
    let (w, h) = (img.width(), img.height());
    let mut mean = 0.0;
    for y in 0..h {
        for x in 0..w {
            mean += f64::from(img.get(x, y, c));
        }
    }
    mean /= (w * h) as f64;
    let mut data = Vec::with_capacity(w * h);
    for y in 0..h {
        for x in 0..w {
            let weight = if window { hann(w, x) * hann(h, y) } else { 1.0 };
            data.push(Complex64::new(
                (f64::from(img.get(x, y, c)) - mean) * weight,
                0.0,
            ));
        }
    }
    fft2(&mut data, w, h, planner, false);
    data
}

/// Signed frequency of DFT bin `k` of `n`.
fn signed_freq(k: usize, n: usize) -> f64 {
    if k > n / 2 {
        k as f64 - n as f64
    } else {
        k as f64
    }
}

/// Estimates the content translation from `source` to `shifted`.
///
/// Multi-channel images add their cross-power spectra, so every channel votes. Phase
/// correlation discards spectral magnitude, which also makes it insensitive to an
/// appearance gain and offset.
pub fn estimate_translation(
    source: &Image,
    shifted: &Image,
    options: &PhaseCorrelation,
) -> Result<Translation> {
    source.same_shape(shifted, "phase correlation")?;
    if options.upsample == 0 {
        return Err(CsaError::InvalidArgument {
            name: "upsample".into(),
            reason: "must be at least 1".into(),
        });
    }
    let (w, h) = (source.width(), source.height());
    let mut planner = FftPlanner::new();
    let mut cross = vec![Complex64::new(0.0, 0.0); w * h];
    for c in 0..source.channels() {
        let fs = channel_spectrum(source, c, options.window, &mut planner);
        let ft = channel_spectrum(shifted, c, options.window, &mut planner);
        for ((acc, s), t) in cross.iter_mut().zip(&fs).zip(&ft) {
            *acc += t * s.conj();
        }
    }
    let scale = cross.iter().map(|z| z.norm()).fold(0.0, f64::max);
    if scale.is_nan() || scale <= 0.0 {
        return Err(CsaError::InvalidArgument {
            name: "image".into(),
            reason: "images have no texture to correlate".into(),
        });
    }
    // Pure phase correlation sets every bin to unit magnitude, so bins that hold only noise
    // (rendered scenes are far from white) would vote as loudly as real texture. A floor
    // relative to the mean magnitude down-weights them; any real, symmetric weighting keeps
    // the peak at the shift.
    let mean_norm = cross.iter().map(|z| z.norm()).sum::<f64>() / cross.len() as f64;
    let floor = options.whitening_floor * mean_norm + scale * 1e-12;
    for z in cross.iter_mut() {
        *z /= z.norm() + floor;
    }

    let mut corr = cross.clone();
    fft2(&mut corr, w, h, &mut planner, true);
    let n = (w * h) as f64;
    let (mut best, mut best_val) = (0, f64::NEG_INFINITY);
    for (i, z) in corr.iter().enumerate() {
        if z.re > best_val {
            best_val = z.re;
            best = i;
        }
    }
    let coarse_x = signed_freq(best % w, w);
    let coarse_y = signed_freq(best / w, h);

    // Upsampled DFT on [coarse − 1, coarse + 1] in each axis.
    let up = options.upsample as f64;
    let half = options.upsample as i64;
    let offsets: Vec<f64> = (-half..=half).map(|i| i as f64 / up).collect();
    let m = offsets.len();
    let kx: Vec<f64> = (0..w).map(|k| signed_freq(k, w)).collect();
    let ky: Vec<f64> = (0..h).map(|k| signed_freq(k, h)).collect();
    let ex: Vec<Complex64> = offsets
        .iter()
        .flat_map(|o| {
            let x = coarse_x + o;
            kx.iter()
                .map(move |k| Complex64::from_polar(1.0, 2.0 * PI * k * x / w as f64))
        })
        .collect();
    // partial[l][j] = Σ_k cross[l][k] · e^{2πi k x_j / W}
    let mut partial = vec![Complex64::new(0.0, 0.0); h * m];
    for l in 0..h {
        let row = &cross[l * w..(l + 1) * w];
        for j in 0..m {
            let e = &ex[j * w..(j + 1) * w];
            partial[l * m + j] = row.iter().zip(e).map(|(a, b)| a * b).sum();
        }
    }
    let mut fine = vec![0.0; m * m];
    for (i, o) in offsets.iter().enumerate() {
        let y = coarse_y + o;
        let ey: Vec<Complex64> = ky
            .iter()
            .map(|k| Complex64::from_polar(1.0, 2.0 * PI * k * y / h as f64))
            .collect();
        for j in 0..m {
            let mut acc = Complex64::new(0.0, 0.0);
            for l in 0..h {
                acc += ey[l] * partial[l * m + j];
            }
            fine[i * m + j] = acc.re / n;
        }
    }
    let (mut fi, mut fj, mut fine_best) = (0, 0, f64::NEG_INFINITY);
    for i in 0..m {
        for j in 0..m {
            if fine[i * m + j] > fine_best {
                fine_best = fine[i * m + j];
                fi = i;
                fj = j;
            }
        }
    }
    // A parabola through the fine neighbours takes the estimate below the grid step.
    let parabola = |lo: f64, mid: f64, hi: f64| {
        let denom = lo - 2.0 * mid + hi;
        if denom < 0.0 {
            0.5 * (lo - hi) / denom
        } else {
            0.0
        }
    };
    let sub_y = if fi > 0 && fi + 1 < m {
        parabola(fine[(fi - 1) * m + fj], fine_best, fine[(fi + 1) * m + fj])
    } else {
        0.0
    };
    let sub_x = if fj > 0 && fj + 1 < m {
        parabola(fine[fi * m + fj - 1], fine_best, fine[fi * m + fj + 1])
    } else {
        0.0
    };
    Ok(Translation {
        dx: coarse_x + offsets[fj] + sub_x / up,
        dy: coarse_y + offsets[fi] + sub_y / up,
        peak: fine_best,
    })
}

/// Mean displacement of matched points, for state protocols where the shift acts on
/// projected pixels rather than rendered images.
pub fn estimate_point_translation(source: &[[f64; 2]], shifted: &[[f64; 2]]) -> Result<[f64; 2]> {
    if source.len() != shifted.len() {
        return Err(CsaError::ShapeMismatch {
            what: "point translation: shifted points".into(),
            expected: source.len(),
            found: shifted.len(),
        });
    }
    if source.is_empty() {
        return Err(CsaError::NotEnoughData {
            what: "point translation".into(),
            needed: 1,
            found: 0,
        });
    }
    let n = source.len() as f64;
    let mut d = [0.0, 0.0];
    for (s, t) in source.iter().zip(shifted) {
        d[0] += (t[0] - s[0]) / n;
        d[1] += (t[1] - s[1]) / n;
    }
    Ok(d)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::{Texture, add_noise};

    #[test]
    fn recovers_subpixel_shift_within_a_tenth_of_a_pixel_with_noise() {
        let texture = Texture::new(11);
        let source = add_noise(&texture.image(64, 64, 1, 0.0, 0.0), 0.2, 1);
        for (dx, dy) in [(3.3, -2.7), (-5.55, 0.4), (0.0, 7.25)] {
            let shifted = add_noise(&texture.image(64, 64, 1, dx, dy), 0.2, 2);
            let t = estimate_translation(&source, &shifted, &PhaseCorrelation::default()).unwrap();
            assert!(
                (t.dx - dx).abs() < 0.1 && (t.dy - dy).abs() < 0.1,
                "({dx}, {dy}) -> {t:?}"
            );
        }
    }

    #[test]
    fn exact_on_circular_integer_shift_of_rgb() {
        let texture = Texture::new(5);
        let source = texture.image(32, 32, 3, 0.0, 0.0);
        let shifted = Image::from_fn(32, 32, 3, |x, y, c| {
            source.get((x + 32 - 4) % 32, (y + 32 - 29) % 32, c)
        })
        .unwrap();
        let options = PhaseCorrelation {
            window: false,
            whitening_floor: 0.0,
            ..Default::default()
        };
        let t = estimate_translation(&source, &shifted, &options).unwrap();
        assert!(
            (t.dx - 4.0).abs() < 1e-6 && (t.dy + 3.0).abs() < 1e-6,
            "{t:?}"
        );
        assert!(t.peak > 0.99);
    }

    #[test]
    fn flat_images_are_refused() {
        let flat = Image::new(8, 8, 1, vec![1.0; 64]).unwrap();
        assert!(matches!(
            estimate_translation(&flat, &flat, &PhaseCorrelation::default()),
            Err(CsaError::InvalidArgument { .. })
        ));
    }

    #[test]
    fn point_translation_is_the_mean_offset() {
        let d = estimate_point_translation(&[[0.0, 0.0], [2.0, 1.0]], &[[1.0, -1.0], [3.0, 0.0]])
            .unwrap();
        assert_eq!(d, [1.0, -1.0]);
    }
}
