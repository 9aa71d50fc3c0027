//! Per-arm statistics over seeds: mean, a seeded bootstrap percentile CI, and the Student-t
//! interval the paper reported.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// The minimum resample count DESIGN §7 asks for.
pub const MIN_BOOTSTRAP_RESAMPLES: usize = 10_000;

/// Mean and intervals of one arm's per-seed success rates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Interval {
    pub mean: f64,
    /// 95% bootstrap percentile interval of the mean over seeds.
    pub ci95_bootstrap: [f64; 2],
    /// 95% Student-t interval, `mean ± t(0.975, n−1) · s / √n`.
    pub ci95_t: [f64; 2],
}

pub fn mean(xs: &[f64]) -> f64 {
    if xs.is_empty() {
        f64::NAN
    } else {
        xs.iter().sum::<f64>() / xs.len() as f64
    }
}

/// Sample standard deviation (n − 1 in the denominator).
pub fn sample_sd(xs: &[f64]) -> f64 {
    if xs.len() < 2 {
        return 0.0;
    }
    let m = mean(xs);
    (xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (xs.len() - 1) as f64).sqrt()
}

/// Mean, bootstrap and t intervals of `per_seed`. The bootstrap draws `resamples` resamples
/// with replacement from a ChaCha8 stream seeded with `seed`, so it is reproducible.
pub fn interval(per_seed: &[f64], resamples: usize, seed: u64) -> Interval {
    let n = per_seed.len();
    let m = mean(per_seed);
    if n == 0 {
        return Interval {
            mean: m,
            ci95_bootstrap: [f64::NAN; 2],
            ci95_t: [f64::NAN; 2],
        };
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut means: Vec<f64> = (0..resamples.max(1))
        .map(|_| {
            (0..n)
                .map(|_| per_seed[rng.random_range(0..n)])
                .sum::<f64>()
                / n as f64
        })
        .collect();
    means.sort_by(f64::total_cmp);
    let ci95_bootstrap = [percentile(&means, 0.025), percentile(&means, 0.975)];
    let half = if n > 1 {
        student_t_quantile(0.975, (n - 1) as f64) * sample_sd(per_seed) / (n as f64).sqrt()
    } else {
        0.0
    };
    Interval {
        mean: m,
        ci95_bootstrap,
        ci95_t: [m - half, m + half],
    }
}

/// Linear-interpolated percentile of sorted values, `q` in [0, 1].
pub fn percentile(sorted: &[f64], q: f64) -> f64 {
    let pos = q * (sorted.len() - 1) as f64;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    sorted[lo] + (sorted[hi] - sorted[lo]) * (pos - lo as f64)
}

/// Quantile of Student's t distribution with `df` degrees of freedom, by bisection on the CDF.
pub fn student_t_quantile(p: f64, df: f64) -> f64 {
    let (mut lo, mut hi) = (-1e3, 1e3);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if student_t_cdf(mid, df) < p {
            lo = mid
        } else {
            hi = mid
        }
    }
    0.5 * (lo + hi)
}

/// CDF of Student's t through the regularized incomplete beta function.
pub fn student_t_cdf(t: f64, df: f64) -> f64 {
    let x = df / (df + t * t);
    let tail = 0.5 * regularized_incomplete_beta(0.5 * df, 0.5, x);
    if t >= 0.0 { 1.0 - tail } else { tail }
}

/// I_x(a, b) by the continued fraction (Lentz's method), using the symmetry relation where the
/// fraction converges slowly.
fn regularized_incomplete_beta(a: f64, b: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    if x >= 1.0 {
        return 1.0;
    }
    let ln_front = ln_gamma(a + b) - ln_gamma(a) - ln_gamma(b) + a * x.ln() + b * (1.0 - x).ln();
    if x < (a + 1.0) / (a + b + 2.0) {
        ln_front.exp() * beta_fraction(a, b, x) / a
    } else {
        1.0 - ln_front.exp() * beta_fraction(b, a, 1.0 - x) / b
    }
}

fn beta_fraction(a: f64, b: f64, x: f64) -> f64 {
    const TINY: f64 = 1e-300;
    let mut c = 1.0;
    let mut d = 1.0 - (a + b) * x / (a + 1.0);
    d = if d.abs() < TINY { TINY } else { d };
    d = 1.0 / d;
    let mut h = d;
    for m in 1..300 {
        let m = m as f64;
        for num in [
            m * (b - m) * x / ((a + 2.0 * m - 1.0) * (a + 2.0 * m)),
            -(a + m) * (a + b + m) * x / ((a + 2.0 * m) * (a + 2.0 * m + 1.0)),
        ] {
            d = 1.0 + num * d;
            d = if d.abs() < TINY { TINY } else { d };
            c = 1.0 + num / c;
            c = if c.abs() < TINY { TINY } else { c };
            d = 1.0 / d;
            h *= d * c;
        }
        if (d * c - 1.0).abs() < 1e-15 {
            break;
        }
    }
    h
}

/// ln Γ(x) by the Lanczos approximation (g = 7, n = 9).
fn ln_gamma(x: f64) -> f64 {
    const COEF: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        return (std::f64::consts::PI / (std::f64::consts::PI * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let t = x + 7.5;
    let series = COEF[1..]
        .iter()
        .enumerate()
        .fold(COEF[0], |acc, (i, c)| acc + c / (x + i as f64 + 1.0));
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + series.ln()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn t_quantiles_match_tables() {
        // Standard two-sided 95% critical values.
        for (df, expected) in [
            (1.0, 12.706),
            (2.0, 4.303),
            (9.0, 2.262),
            (8.0, 2.306),
            (29.0, 2.045),
            (1e6, 1.960),
        ] {
            let q = student_t_quantile(0.975, df);
            assert!((q - expected).abs() < 1e-3, "df {df}: {q} vs {expected}");
        }
    }

    #[test]
    fn bootstrap_is_seeded_and_brackets_the_mean() {
        let xs = [1.0, 0.0, 1.0, 1.0, 0.5, 0.0, 1.0, 1.0, 0.5, 1.0];
        let a = interval(&xs, MIN_BOOTSTRAP_RESAMPLES, 7);
        let b = interval(&xs, MIN_BOOTSTRAP_RESAMPLES, 7);
        assert_eq!(a, b);
        assert!(a.ci95_bootstrap[0] <= a.mean && a.mean <= a.ci95_bootstrap[1]);
        assert!(a.ci95_t[0] < a.mean && a.mean < a.ci95_t[1]);
        assert!(
            a.ci95_bootstrap[1] - a.ci95_bootstrap[0] > 0.1,
            "a spread sample has a wide interval"
        );
    }

    #[test]
    fn constant_samples_have_degenerate_intervals() {
        let i = interval(&[1.0; 10], MIN_BOOTSTRAP_RESAMPLES, 1);
        assert_eq!(i.ci95_bootstrap, [1.0, 1.0]);
        assert_eq!(i.ci95_t, [1.0, 1.0]);
    }
}
