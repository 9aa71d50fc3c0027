//! The view class: a rigid motion of perceived points, for a moved sensor camera (camera
//! extrinsics), with or without a pixel translation before it.
//!
//! A state protocol perceives an object by projecting its centre into the camera that is
//! really there and back-projecting the pixel, at the depth measured there, through the camera
//! perception believes is there. With the camera moved, every perceived point is a rigid
//! motion `T(p) = R p + t` of the true one; with a pixel shift `s` as well, it is
//! `T(p) + J s`, where `J` is the back-projection's derivative in the pixel at that depth
//! (linear, since depth is held). A pixel translation alone can only approximate `T`: its
//! error grows with the turn and with the spread of depths (parallax).
//!
//! [`fit_view`] fits `(s, T)` by Gauss-Newton on paired points ([`ViewPoint`]): `s` alone
//! (the paper's class, on points rather than pixels), `T` alone (the extrinsic family's own
//! parameters), or both (the whole module in the view class, for the oracle and few-shot).

use nalgebra::{DMatrix, DVector, Matrix3, Rotation3, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::{CsaError, Result};

/// A rigid motion `p ↦ R p + t`, `R` as a rotation vector (axis times angle, radians): the
/// parameters add in the additive algebra, and a single's motion scaled by `θ` is the same
/// turn by `θ` of its angle.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Rigid {
    pub rotation: [f64; 3],
    pub translation: [f64; 3],
}

impl Rigid {
    pub const IDENTITY: Rigid = Rigid {
        rotation: [0.0; 3],
        translation: [0.0; 3],
    };

    /// The six parameters, rotation first.
    pub fn to_flat(self) -> [f64; 6] {
        let [a, b, c] = self.rotation;
        let [x, y, z] = self.translation;
        [a, b, c, x, y, z]
    }

    pub fn from_flat(flat: &[f64]) -> Rigid {
        Rigid {
            rotation: [flat[0], flat[1], flat[2]],
            translation: [flat[3], flat[4], flat[5]],
        }
    }

    pub fn matrix(&self) -> Matrix3<f64> {
        Rotation3::new(Vector3::from(self.rotation)).into_inner()
    }

    /// `R p + t`.
    pub fn apply(&self, p: [f64; 3]) -> [f64; 3] {
        let q = self.matrix() * Vector3::from(p) + Vector3::from(self.translation);
        [q.x, q.y, q.z]
    }

    /// `Rᵀ (q − t)`: the point this motion sends to `q`.
    pub fn invert(&self, q: [f64; 3]) -> [f64; 3] {
        let p = self.matrix().transpose() * (Vector3::from(q) - Vector3::from(self.translation));
        [p.x, p.y, p.z]
    }

    pub fn is_identity(&self) -> bool {
        *self == Rigid::IDENTITY
    }
}

/// One object seen in a probe state: where it truly is, where the shifted deployment
/// perceives it (no correction), and how that perceived point moves per pixel of
/// correction before back-projection (`∂q / ∂pixel`, 3 × 2, at the depth measured).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ViewPoint {
    pub truth: [f64; 3],
    pub perceived: [f64; 3],
    pub pixel_jacobian: [[f64; 2]; 3],
}

/// Which parameters a view fit may use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ViewParams {
    pub translation: bool,
    pub rigid: bool,
}

/// Gauss-Newton iterations of [`fit_view`]: each solves the translations exactly for the
/// current turn, and the turn converges quadratically from the identity for the turns
/// validation allows (at most 45 degrees about any axis).
const ITERATIONS: usize = 30;

/// `(s, T)` with `q_i ≈ T(p_i) + J_i s` over the points, least squares, using the parameters
/// `which` allows (the others stay at zero and the identity). Needs three points for a
/// motion, one for a translation alone, and points that determine every parameter allowed
/// (refused by name otherwise).
pub fn fit_view(points: &[ViewPoint], which: ViewParams) -> Result<([f64; 2], Rigid)> {
    let needed = if which.rigid { 3 } else { 1 };
    if points.len() < needed {
        return Err(CsaError::NotEnoughData {
            what: "view probe points (a camera motion is fitted on a state kind's projected \
                   object centres, `identify.camera_motion`)"
                .into(),
            needed,
            found: points.len(),
        });
    }
    let mut s = [0.0; 2];
    let mut r = Rotation3::identity();
    let mut t = Vector3::zeros();
    // Columns: s (2) if allowed, then δω (3) and t (3) if allowed.
    let ns = if which.translation { 2 } else { 0 };
    let nr = if which.rigid { 6 } else { 0 };
    let n = ns + nr;
    if n == 0 {
        return Ok((s, Rigid::IDENTITY));
    }
    for iteration in 0..ITERATIONS {
        let mut jac = DMatrix::<f64>::zeros(3 * points.len(), n);
        let mut res = DVector::<f64>::zeros(3 * points.len());
        for (i, p) in points.iter().enumerate() {
            let rp = r * Vector3::from(p.truth);
            let js = Vector3::from_fn(|k, _| {
                p.pixel_jacobian[k][0] * s[0] + p.pixel_jacobian[k][1] * s[1]
            });
            // Residual of the model against the perceived point.
            let e = rp + t + js - Vector3::from(p.perceived);
            for k in 0..3 {
                res[3 * i + k] = e[k];
                if which.translation {
                    jac[(3 * i + k, 0)] = p.pixel_jacobian[k][0];
                    jac[(3 * i + k, 1)] = p.pixel_jacobian[k][1];
                }
            }
            if which.rigid {
                // d(exp(δ) R p)/dδ at 0 is −[R p]×; d/dt is the identity.
                let skew = -rp.cross_matrix();
                for k in 0..3 {
                    for c in 0..3 {
                        jac[(3 * i + k, ns + c)] = skew[(k, c)];
                    }
                    jac[(3 * i + k, ns + 3 + k)] = 1.0;
                }
            }
        }
        let svd = jac.svd(true, true);
        // Points that do not fix every parameter (all on one line, or with a translation and
        // a pixel shift all at one depth) would give the minimum-norm answer silently.
        let largest = svd.singular_values.max();
        if iteration == 0 && svd.rank(1e-9 * largest.max(f64::MIN_POSITIVE)) < n {
            return Err(CsaError::SingularSystem {
                what: format!(
                    "view fit: the {} probe points do not determine the camera's motion (they \
                     lie on a line, or at one depth with a pixel shift besides); spread them \
                     with more observation probes (identify.n_obs_probes, n_fewshot_obs)",
                    points.len()
                ),
            });
        }
        let step = svd
            .solve(&(-&res), 1e-12)
            .map_err(|_| CsaError::SingularSystem {
                what: "view fit".into(),
            })?;
        if which.translation {
            s[0] += step[0];
            s[1] += step[1];
        }
        if which.rigid {
            let dw = Vector3::new(step[ns], step[ns + 1], step[ns + 2]);
            let turn = Rotation3::new(dw);
            r = turn * r;
            t += Vector3::new(step[ns + 3], step[ns + 4], step[ns + 5]);
        }
        if step.norm() < 1e-14 {
            break;
        }
    }
    let w = r.scaled_axis();
    Ok((
        s,
        Rigid {
            rotation: [w.x, w.y, w.z],
            translation: [t.x, t.y, t.z],
        },
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Points seen through a turned, moved camera and then a pixel shift: the motion alone
    /// fits `T` exactly when there is no pixel shift, and the whole class fits both.
    #[test]
    fn a_view_fit_recovers_the_motion_and_the_pixel_shift() {
        let truth_motion = Rigid {
            rotation: [0.02, -0.05, 0.08],
            translation: [0.03, -0.01, 0.02],
        };
        let s_true = [5.0, -3.0];
        let jac = |depth: f64| [[depth / 300.0, 0.0], [0.0, -depth / 300.0], [0.1, 0.05]];
        let make = |s: [f64; 2]| -> Vec<ViewPoint> {
            (0..8)
                .map(|i| {
                    let f = i as f64;
                    let truth = [0.1 * (f - 4.0), 0.05 * (f % 3.0), 0.02 * (f % 2.0)];
                    let depth = 0.5 + 0.05 * f;
                    let j = jac(depth);
                    let q = truth_motion.apply(truth);
                    let perceived = std::array::from_fn(|k| q[k] + j[k][0] * s[0] + j[k][1] * s[1]);
                    ViewPoint {
                        truth,
                        perceived,
                        pixel_jacobian: j,
                    }
                })
                .collect()
        };
        let rigid_only = ViewParams {
            translation: false,
            rigid: true,
        };
        let (s, t) = fit_view(&make([0.0; 2]), rigid_only).unwrap();
        assert_eq!(s, [0.0; 2]);
        for k in 0..3 {
            assert!(
                (t.rotation[k] - truth_motion.rotation[k]).abs() < 1e-10,
                "{t:?}"
            );
            assert!(
                (t.translation[k] - truth_motion.translation[k]).abs() < 1e-10,
                "{t:?}"
            );
        }
        let both = ViewParams {
            translation: true,
            rigid: true,
        };
        let (s, t) = fit_view(&make(s_true), both).unwrap();
        assert!(
            (s[0] - s_true[0]).abs() < 1e-8 && (s[1] - s_true[1]).abs() < 1e-8,
            "{s:?}"
        );
        let p = [0.2, 0.1, 0.03];
        let (a, b) = (t.apply(p), truth_motion.apply(p));
        for k in 0..3 {
            assert!((a[k] - b[k]).abs() < 1e-9, "{a:?} {b:?}");
        }
        // Inverting undoes applying.
        let back = t.invert(t.apply(p));
        assert!((0..3).all(|k| (back[k] - p[k]).abs() < 1e-12));
        // Points on one line leave the turn about that line free: refused, not guessed.
        let line: Vec<ViewPoint> = (0..5)
            .map(|i| {
                let truth = [0.1 * i as f64, 0.0, 0.0];
                ViewPoint {
                    truth,
                    perceived: truth_motion.apply(truth),
                    pixel_jacobian: jac(0.6),
                }
            })
            .collect();
        let err = fit_view(&line, rigid_only).unwrap_err();
        assert!(err.to_string().contains("n_obs_probes"), "{err}");
    }
}
