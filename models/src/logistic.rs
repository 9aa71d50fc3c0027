//! L2-regularized logistic regression, fitted by Newton's method (iteratively reweighted
//! least squares). Small and exact: the IGA gate has three features.

use nalgebra::{DMatrix, DVector};

use crate::ModelError;

/// `P(y = 1 | x) = σ(w₀ + Σ wⱼ xⱼ)`.
#[derive(Debug, Clone, PartialEq)]
pub struct LogisticRegression {
    /// Bias first, then one weight per feature.
    pub weights: Vec<f64>,
}

fn sigmoid(t: f64) -> f64 {
    1.0 / (1.0 + (-t).exp())
}

impl LogisticRegression {
    /// Minimizes `Σ −log P(yᵢ | xᵢ) + l2/2 ‖w‖²` (the bias included, so separable data still
    /// gives finite weights). Deterministic: a fixed number of Newton steps at most, sums in
    /// sample order.
    pub fn fit(x: &[Vec<f64>], y: &[bool], l2: f64) -> Result<LogisticRegression, ModelError> {
        let bad = |reason: String| ModelError::BadTrainingData {
            model: "logistic regression",
            reason,
        };
        if x.is_empty() || x.len() != y.len() {
            return Err(bad(format!("{} samples and {} labels", x.len(), y.len())));
        }
        if !(l2 > 0.0 && l2.is_finite()) {
            return Err(bad(format!("the L2 weight must be positive, got {l2}")));
        }
        let d = x[0].len() + 1;
        if let Some(i) = x.iter().position(|r| r.len() + 1 != d) {
            return Err(bad(format!(
                "sample {i} has {} features, sample 0 {}",
                x[i].len(),
                d - 1
            )));
        }
        if let Some(i) = x.iter().position(|r| r.iter().any(|v| !v.is_finite())) {
            return Err(bad(format!("sample {i} has a non-finite feature")));
        }
        let row =
            |r: &[f64]| DVector::from_iterator(d, std::iter::once(1.0).chain(r.iter().copied()));
        let mut w = DVector::zeros(d);
        for _ in 0..50 {
            let mut grad = &w * l2;
            let mut hess = DMatrix::identity(d, d) * l2;
            for (r, &label) in x.iter().zip(y) {
                let xi = row(r);
                let p = sigmoid(w.dot(&xi));
                grad += &xi * (p - f64::from(u8::from(label)));
                hess += &xi * xi.transpose() * (p * (1.0 - p));
            }
            let step = hess
                .cholesky()
                .ok_or_else(|| bad("the Newton system is not positive definite".into()))?
                .solve(&grad);
            w -= &step;
            if step.norm() < 1e-10 {
                break;
            }
        }
        Ok(LogisticRegression {
            weights: w.iter().copied().collect(),
        })
    }

    /// `P(y = 1 | x)`; `x` has as many features as the training samples.
    pub fn probability(&self, x: &[f64]) -> f64 {
        assert_eq!(x.len() + 1, self.weights.len(), "feature count");
        let t = self.weights[0]
            + self.weights[1..]
                .iter()
                .zip(x)
                .map(|(w, v)| w * v)
                .sum::<f64>();
        sigmoid(t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn it_recovers_the_weights_of_a_known_model() {
        // Labels drawn from σ(−1 + 2 x₁ − 3 x₂) on a grid, with a deterministic uniform draw.
        let (mut x, mut y) = (Vec::new(), Vec::new());
        let mut u = 0.123_f64;
        for i in 0..40 {
            for j in 0..40 {
                let f = vec![-2.0 + 0.1 * f64::from(i), -2.0 + 0.1 * f64::from(j)];
                let p = sigmoid(-1.0 + 2.0 * f[0] - 3.0 * f[1]);
                u = (u * 9301.0 + 0.49297).fract();
                y.push(u < p);
                x.push(f);
            }
        }
        let model = LogisticRegression::fit(&x, &y, 1e-3).unwrap();
        for (w, want) in model.weights.iter().zip([-1.0, 2.0, -3.0]) {
            assert!((w - want).abs() < 0.35, "{:?}", model.weights);
        }
    }

    #[test]
    fn separable_data_gives_finite_weights_and_bad_data_an_error() {
        let x = vec![vec![-1.0], vec![-0.5], vec![0.5], vec![1.0]];
        let y = vec![false, false, true, true];
        let model = LogisticRegression::fit(&x, &y, 1e-2).unwrap();
        assert!(model.weights.iter().all(|w| w.is_finite()));
        assert!(model.probability(&[1.0]) > 0.9 && model.probability(&[-1.0]) < 0.1);
        assert!(LogisticRegression::fit(&x, &y[..3], 1e-2).is_err());
        assert!(LogisticRegression::fit(&[vec![f64::NAN]], &[true], 1e-2).is_err());
    }
}
