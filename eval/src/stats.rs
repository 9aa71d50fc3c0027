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

impl Interval {
    /// `mean [lo, hi]` of the bootstrap interval, two decimals, signed (a difference) or not.
    pub fn markdown(&self, signed: bool) -> String {
        let [lo, hi] = self.ci95_bootstrap;
        if signed {
            format!("{:+.2} [{lo:+.2}, {hi:+.2}]", self.mean)
        } else {
            format!("{:.2} [{lo:.2}, {hi:.2}]", self.mean)
        }
    }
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

/// The exact (Clopper–Pearson) 95% interval of a success probability from `successes` of
/// `trials` independent episodes: the Beta quantiles `B(0.025; k, n−k+1)` and
/// `B(0.975; k+1, n−k)`, 0 and 1 at the ends. `successes` may be fractional (an observed
/// rate times an effective sample size); the Beta quantiles take it as it is. NaN for no
/// trials.
pub fn clopper_pearson(successes: f64, trials: usize) -> [f64; 2] {
    if trials == 0 {
        return [f64::NAN; 2];
    }
    let (k, n) = (successes, trials as f64);
    let lower = if k <= 0.0 {
        0.0
    } else {
        beta_quantile(0.025, k, n - k + 1.0)
    };
    let upper = if k >= n {
        1.0
    } else {
        beta_quantile(0.975, k + 1.0, n - k)
    };
    [lower, upper]
}

/// The `p` quantile of Beta(a, b), by bisection on its CDF.
fn beta_quantile(p: f64, a: f64, b: f64) -> f64 {
    let (mut lo, mut hi) = (0.0, 1.0);
    for _ in 0..100 {
        let mid = 0.5 * (lo + hi);
        if regularized_incomplete_beta(a, b, mid) < p {
            lo = mid
        } else {
            hi = mid
        }
    }
    0.5 * (lo + hi)
}

/// The 95% percentile interval of a two-level (hierarchical) bootstrap of the mean of
/// cluster means: each resample draws as many clusters (seeds) as there are, with
/// replacement, then within each drawn cluster as many of its units (start states) as it
/// has, with replacement, and takes the mean over clusters of the units' mean. A ChaCha8
/// stream seeded with `seed` makes it reproducible. Empty clusters are not allowed.
pub fn hierarchical_interval(clusters: &[Vec<f64>], resamples: usize, seed: u64) -> [f64; 2] {
    let n = clusters.len();
    if n == 0 || clusters.iter().any(Vec::is_empty) {
        return [f64::NAN; 2];
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut means: Vec<f64> = (0..resamples.max(1))
        .map(|_| {
            (0..n)
                .map(|_| {
                    let units = &clusters[rng.random_range(0..n)];
                    let m = units.len();
                    (0..m).map(|_| units[rng.random_range(0..m)]).sum::<f64>() / m as f64
                })
                .sum::<f64>()
                / n as f64
        })
        .collect();
    means.sort_by(f64::total_cmp);
    [percentile(&means, 0.025), percentile(&means, 0.975)]
}

/// The 95% bootstrap percentile interval of a ratio of means over seeds,
/// `mean(numerator) / mean(denominator)`, resampling seeds (pairs) with replacement from a
/// ChaCha8 stream seeded with `seed`. NaN when the pairs are empty or of unequal length.
pub fn ratio_interval(
    numerator: &[f64],
    denominator: &[f64],
    resamples: usize,
    seed: u64,
) -> [f64; 2] {
    let n = numerator.len();
    if n == 0 || denominator.len() != n {
        return [f64::NAN; 2];
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut ratios: Vec<f64> = (0..resamples.max(1))
        .map(|_| {
            let (mut a, mut b) = (0.0, 0.0);
            for _ in 0..n {
                let i = rng.random_range(0..n);
                a += numerator[i];
                b += denominator[i];
            }
            a / b
        })
        .collect();
    ratios.sort_by(f64::total_cmp);
    [percentile(&ratios, 0.025), percentile(&ratios, 0.975)]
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

    #[test]
    fn clopper_pearson_matches_its_closed_forms_and_tables() {
        // All successes: the lower end is 0.025^(1/n); none: the upper end is 1 − 0.025^(1/n).
        let [lo, hi] = clopper_pearson(40.0, 40);
        assert!((lo - 0.025f64.powf(1.0 / 40.0)).abs() < 1e-9, "{lo}");
        assert!((lo - 0.9119).abs() < 1e-4 && hi == 1.0);
        let [lo, hi] = clopper_pearson(0.0, 12);
        assert!(lo == 0.0 && (hi - (1.0 - 0.025f64.powf(1.0 / 12.0))).abs() < 1e-9);
        // 5 of 10: [0.1871, 0.8129] (the standard table value).
        let [lo, hi] = clopper_pearson(5.0, 10);
        assert!(
            (lo - 0.1871).abs() < 1e-4 && (hi - 0.8129).abs() < 1e-4,
            "{lo} {hi}"
        );
        // A fractional count lies between its integer neighbours' intervals and holds its rate.
        let [lo55, hi55] = clopper_pearson(5.5, 10);
        let [lo6, hi6] = clopper_pearson(6.0, 10);
        assert!(lo < lo55 && lo55 < lo6 && hi < hi55 && hi55 < hi6);
        assert!(lo55 < 0.55 && 0.55 < hi55);
        assert!(clopper_pearson(1.0, 0)[0].is_nan() && clopper_pearson(0.0, 0)[1].is_nan());
    }

    #[test]
    fn the_hierarchical_bootstrap_is_seeded_and_widens_with_spread_within_seeds() {
        let constant = vec![vec![1.0; 4]; 10];
        assert_eq!(hierarchical_interval(&constant, 2000, 3), [1.0, 1.0]);
        // Every seed has the same mean 0.5, so a seed-level bootstrap is a point; the
        // episodes within a seed still vary, and the two-level one sees it.
        let spread: Vec<Vec<f64>> = (0..10).map(|_| vec![0.0, 1.0, 0.0, 1.0]).collect();
        let seed_means: Vec<f64> = spread.iter().map(|c| mean(c)).collect();
        assert_eq!(interval(&seed_means, 2000, 3).ci95_bootstrap, [0.5, 0.5]);
        let h = hierarchical_interval(&spread, 2000, 3);
        assert_eq!(h, hierarchical_interval(&spread, 2000, 3));
        assert!(
            h[0] < 0.45 && h[1] > 0.55 && h[0] <= 0.5 && 0.5 <= h[1],
            "{h:?}"
        );
    }

    #[test]
    fn a_ratio_interval_brackets_the_ratio_of_means() {
        let num = [0.1, 0.2, 0.15, 0.3, 0.1];
        let den = [1.0, 1.2, 0.9, 1.1, 1.0];
        let r = mean(&num) / mean(&den);
        let [lo, hi] = ratio_interval(&num, &den, 4000, 1);
        assert!(lo < r && r < hi, "{lo} {r} {hi}");
        assert!(ratio_interval(&num, &den[..2], 10, 1)[0].is_nan());
    }
}
