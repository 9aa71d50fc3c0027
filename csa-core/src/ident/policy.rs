//! The policy remap `executed = A u + b` on the arm part of a command: fit and inverse.

use faer::Mat;
use faer::prelude::SolveLstsq;
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use crate::error::{CsaError, Result};
use crate::ident::actuator::AxisCurves;
use crate::ident::frame::{self, Frame};

/// Default bound on `cond(Â)` for an inverse: beyond it `Â⁻¹` amplifies probe noise into
/// commands far outside anything the controller would ask for.
pub const DEFAULT_CONDITION_LIMIT: f64 = 1e4;

/// An affine map of the first `dim()` entries of a command; further entries (the gripper)
/// pass through unchanged.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "RemapRows", into = "RemapRows")]
pub struct PolicyRemap {
    pub a: DMatrix<f64>,
    pub b: DVector<f64>,
}

/// Row-major form for config and results files.
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct RemapRows {
    a: Vec<Vec<f64>>,
    b: Vec<f64>,
}

impl From<PolicyRemap> for RemapRows {
    fn from(remap: PolicyRemap) -> Self {
        RemapRows {
            a: remap
                .a
                .row_iter()
                .map(|row| row.iter().copied().collect())
                .collect(),
            b: remap.b.iter().copied().collect(),
        }
    }
}

impl TryFrom<RemapRows> for PolicyRemap {
    type Error = CsaError;

    fn try_from(rows: RemapRows) -> Result<Self> {
        let dim = rows.b.len();
        if rows.a.len() != dim {
            return Err(CsaError::DimensionMismatch {
                field: "a".into(),
                expected: dim,
                found: rows.a.len(),
            });
        }
        for (r, row) in rows.a.iter().enumerate() {
            if row.len() != dim {
                return Err(CsaError::DimensionMismatch {
                    field: format!("a[{r}]"),
                    expected: dim,
                    found: row.len(),
                });
            }
        }
        Ok(PolicyRemap {
            a: DMatrix::from_fn(dim, dim, |i, j| rows.a[i][j]),
            b: DVector::from_vec(rows.b),
        })
    }
}

impl PolicyRemap {
    /// The source interface: `A = I`, `b = 0`.
    pub fn identity(dim: usize) -> PolicyRemap {
        PolicyRemap {
            a: DMatrix::identity(dim, dim),
            b: DVector::zeros(dim),
        }
    }

    /// Number of command entries the remap acts on.
    pub fn dim(&self) -> usize {
        self.b.len()
    }

    /// `A u + b` on the arm part of `u`.
    pub fn apply(&self, u: &[f64]) -> Vec<f64> {
        apply_affine(&self.a, &self.b, u)
    }

    /// `σ_max / σ_min` of `A` (infinite when singular).
    pub fn condition_number(&self) -> f64 {
        if self.dim() == 0 {
            return 1.0;
        }
        let sv = self.a.singular_values();
        let max = sv.max();
        let min = sv.min();
        if min <= 0.0 { f64::INFINITY } else { max / min }
    }

    /// Least-squares fit of `executed ≈ A u + b` from pairs, using the first `dim` entries
    /// of each vector. Exact (to rounding) when the pairs are noise-free and span the space.
    pub fn fit(commanded: &[Vec<f64>], executed: &[Vec<f64>], dim: usize) -> Result<PolicyRemap> {
        if commanded.len() != executed.len() {
            return Err(CsaError::ShapeMismatch {
                what: "policy fit: executed commands".into(),
                expected: commanded.len(),
                found: executed.len(),
            });
        }
        let n = commanded.len();
        if n < dim + 1 {
            return Err(CsaError::NotEnoughData {
                what: "policy fit".into(),
                needed: dim + 1,
                found: n,
            });
        }
        for (i, (u, e)) in commanded.iter().zip(executed).enumerate() {
            if u.len() < dim || e.len() < dim {
                return Err(CsaError::ShapeMismatch {
                    what: format!("policy fit: command pair {i}"),
                    expected: dim,
                    found: u.len().min(e.len()),
                });
            }
        }
        let x = Mat::from_fn(
            n,
            dim + 1,
            |i, j| if j < dim { commanded[i][j] } else { 1.0 },
        );
        let y = Mat::from_fn(n, dim, |i, j| executed[i][j]);
        let sv = x.singular_values().map_err(|_| CsaError::SingularSystem {
            what: "policy fit".into(),
        })?;
        let (max, min) = (sv[0], sv[sv.len() - 1]);
        // Commands that do not span the arm space leave some of A undetermined.
        if min.is_nan() || min <= max * 1e-10 {
            return Err(CsaError::SingularSystem {
                what: "policy fit: probe commands do not span the command space".into(),
            });
        }
        let w = x.qr().solve_lstsq(&y);
        Ok(PolicyRemap {
            a: DMatrix::from_fn(dim, dim, |i, j| w[(j, i)]),
            b: DVector::from_fn(dim, |i, _| w[(dim, i)]),
        })
    }

    /// The inverse `u' = A⁻¹(u − b)`, refused when `cond(A)` exceeds `condition_limit`.
    pub fn inverse(&self, condition_limit: f64) -> Result<PolicyInverse> {
        let condition = self.condition_number();
        if !(condition.is_finite() && condition <= condition_limit) {
            return Err(CsaError::NotInvertible {
                field: "policy remap".into(),
                reason: format!("condition number {condition:.3e} exceeds {condition_limit:e}"),
            });
        }
        let a_inv = self
            .a
            .clone()
            .try_inverse()
            .ok_or_else(|| CsaError::NotInvertible {
                field: "policy remap".into(),
                reason: "matrix is singular".into(),
            })?;
        let b = -(&a_inv * &self.b);
        Ok(PolicyInverse {
            remap: PolicyRemap { a: a_inv, b },
            curves: None,
            frame: None,
        })
    }

    /// Largest absolute entry difference to `other` (same dimension assumed).
    pub fn max_abs_diff(&self, other: &PolicyRemap) -> f64 {
        let da = (&self.a - &other.a).abs().max();
        let db = (&self.b - &other.b).abs().max();
        da.max(db)
    }
}

/// The inverse of a [`PolicyRemap`], itself an affine map `A⁻¹ u − A⁻¹ b`, and with the
/// actuator class, of the curves that follow it ([`PolicyInverse::after_curves`]), and with
/// the frame class, of the frame they are read in ([`PolicyInverse::after_frame`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicyInverse {
    remap: PolicyRemap,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    curves: Option<AxisCurves>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    frame: Option<FrameInverse>,
}

/// The frame block's part of an inverse: its weight and the condition limit of its solve.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FrameInverse {
    pub weight: f64,
    pub condition_limit: f64,
}

impl PolicyInverse {
    /// `A⁻¹(c⁻¹(B_w(z)⁻¹ u) − b)` on the arm part of `u` (`c⁻¹` only with curves, `B_w⁻¹`
    /// only with a frame weight, read at `frame`, the command frame of the state the command
    /// is sent in; [`crate::coords::DynamicsChart::command_frame`]).
    pub fn apply(&self, u: &[f64], frame: &Frame) -> Vec<f64> {
        let unframed;
        let u = match &self.frame {
            Some(f) => {
                unframed = frame::invert(f.weight, frame, u, f.condition_limit);
                &unframed[..]
            }
            None => u,
        };
        match &self.curves {
            Some(curves) => self.remap.apply(&curves.invert(u)),
            None => self.remap.apply(u),
        }
    }

    /// The inverse of `c(A u + b)`: this one after inverting `curves` (left out when they
    /// are the identity, so the linear class computes exactly what it did alone).
    pub fn after_curves(self, curves: &AxisCurves) -> PolicyInverse {
        PolicyInverse {
            curves: (!curves.is_identity()).then(|| curves.clone()),
            ..self
        }
    }

    /// The inverse of `B_w(z) c(A u + b)`: this one after undoing the frame block's weight
    /// (left out at weight 0, the root's frame, so a block without a frame computes exactly
    /// what it did before the class existed).
    pub fn after_frame(self, weight: Option<f64>, condition_limit: f64) -> PolicyInverse {
        PolicyInverse {
            frame: weight.filter(|w| *w != 0.0).map(|weight| FrameInverse {
                weight,
                condition_limit,
            }),
            ..self
        }
    }

    /// Whether [`PolicyInverse::apply`] reads the command frame it is given (only with a
    /// frame weight other than 0; otherwise any frame will do).
    pub fn reads_frame(&self) -> bool {
        self.frame.is_some()
    }

    /// The affine part of the inverse (all of it without curves or a frame).
    pub fn as_remap(&self) -> &PolicyRemap {
        &self.remap
    }
}

/// The policy block fitted from command probes: the affine remap, in the actuator class the
/// curves that follow it, and in the frame class the weight of the frame they are read in
/// ([`crate::ident::frame`]; `None` outside that class).
#[derive(Debug, Clone, PartialEq)]
pub struct InterfaceFit {
    pub remap: PolicyRemap,
    pub curves: AxisCurves,
    pub frame: Option<f64>,
}

impl InterfaceFit {
    /// What the block executes for `u` sent in `frame`: `B_w(z) c(A u + b)` on the arm part
    /// (`c` only with curves, `B_w` only with a frame weight).
    pub fn execute(&self, u: &[f64], frame: &Frame) -> Vec<f64> {
        let passed = self.curves.apply(&self.remap.apply(u));
        match self.frame {
            Some(w) => frame::apply(w, frame, &passed),
            None => passed,
        }
    }

    /// The inverse of the whole block.
    pub fn inverse(&self, condition_limit: f64) -> Result<PolicyInverse> {
        Ok(self
            .remap
            .inverse(condition_limit)?
            .after_curves(&self.curves)
            .after_frame(self.frame, condition_limit))
    }
}

fn apply_affine(a: &DMatrix<f64>, b: &DVector<f64>, u: &[f64]) -> Vec<f64> {
    let dim = b.len();
    let mut out = u.to_vec();
    for i in 0..dim.min(u.len()) {
        let mut acc = b[i];
        for j in 0..dim.min(u.len()) {
            acc += a[(i, j)] * u[j];
        }
        out[i] = acc;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn true_remap() -> PolicyRemap {
        PolicyRemap {
            a: DMatrix::from_row_slice(3, 3, &[1.2, 0.1, 0.0, -0.2, 0.8, 0.05, 0.0, 0.3, 1.1]),
            b: DVector::from_vec(vec![0.01, -0.03, 0.02]),
        }
    }

    fn pairs(remap: &PolicyRemap, n: usize, seed: u64) -> (Vec<Vec<f64>>, Vec<Vec<f64>>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        // Four entries: three arm axes and a gripper that must pass through.
        let commanded: Vec<Vec<f64>> = (0..n)
            .map(|_| (0..4).map(|_| rng.random_range(-1.0..1.0)).collect())
            .collect();
        let executed = commanded.iter().map(|u| remap.apply(u)).collect();
        (commanded, executed)
    }

    #[test]
    fn recovers_a_and_b_to_1e_minus_6_without_noise() {
        let truth = true_remap();
        let (u, e) = pairs(&truth, 40, 3);
        let fit = PolicyRemap::fit(&u, &e, 3).unwrap();
        assert!(fit.max_abs_diff(&truth) < 1e-6, "{fit:?}");
    }

    #[test]
    fn inverse_undoes_the_remap_and_passes_the_gripper_through() {
        let truth = true_remap();
        let inv = truth.inverse(DEFAULT_CONDITION_LIMIT).unwrap();
        let u = [0.3, -0.7, 0.2, 0.9];
        let back = inv.apply(&truth.apply(&u), &Frame::identity());
        for (x, y) in back.iter().zip(u) {
            assert!((x - y).abs() < 1e-12);
        }
        assert_eq!(truth.apply(&u)[3], 0.9);
    }

    #[test]
    fn ill_conditioned_remap_is_refused() {
        let remap = PolicyRemap {
            a: DMatrix::from_diagonal(&DVector::from_vec(vec![1.0, 1e-6])),
            b: DVector::zeros(2),
        };
        match remap.inverse(DEFAULT_CONDITION_LIMIT) {
            Err(CsaError::NotInvertible { field, reason }) => {
                assert_eq!(field, "policy remap");
                assert!(reason.contains("condition number"), "{reason}");
            }
            other => panic!("expected NotInvertible, got {other:?}"),
        }
    }

    #[test]
    fn degenerate_probes_are_refused() {
        let u = vec![vec![1.0, 1.0]; 10];
        let e = u.clone();
        assert!(matches!(
            PolicyRemap::fit(&u, &e, 2),
            Err(CsaError::SingularSystem { .. })
        ));
        assert!(matches!(
            PolicyRemap::fit(&u[..2], &e[..2], 2),
            Err(CsaError::NotEnoughData {
                needed: 3,
                found: 2,
                ..
            })
        ));
        assert!(matches!(
            PolicyRemap::fit(&u, &e[..3], 2),
            Err(CsaError::ShapeMismatch { .. })
        ));
    }

    #[test]
    fn serde_uses_rows_and_checks_shape() {
        let truth = true_remap();
        let text = toml::to_string(&truth).unwrap();
        assert!(text.contains("a = [["), "{text}");
        let back: PolicyRemap = toml::from_str(&text).unwrap();
        assert_eq!(back, truth);
        let bad: std::result::Result<PolicyRemap, _> =
            toml::from_str("a = [[1.0]]\nb = [0.0, 1.0]\n");
        assert!(bad.is_err());
    }
}
