//! The actuator family of the action interface and the operator class that models it.
//!
//! The shift ([`Actuator`]): after the affine remap, each arm entry `v` of a command goes
//! through the standard dead-zone nonlinearity of control (Tao and Kokotović, "Adaptive
//! control of plants with unknown dead-zones", IEEE TAC 39(1), 1994, with unit slope): `0`
//! when `|v| ≤ deadzone` (small commands are ignored), `v ∓ deadzone` beyond it, then a clip
//! to `±saturation` (large ones are cut). Neither is linear, so the paper's remap class
//! `A u + b` cannot invert it: its least-squares fit sees a deadzone as a smaller gain
//! (and a bias where the probes are one-sided), a saturation as a smaller one still.
//!
//! The class that can ([`AxisCurves`]): one monotone piecewise-linear curve per arm entry
//! at fixed knots on the normalized command range `[-1, 1]`, fitted on the single's command
//! probes (executed against the remap's output). Its inverse sends, for a wanted executed
//! value, the command the curve says executes it. What it cannot invert, by construction:
//! an executed value the interface never produces (one between 0 and the deadzone, one past
//! the saturation), a kink between two knots (it is interpolated), and any coupling between
//! entries (each entry has its own curve). The curves' values are plain parameters, so they
//! take part in the additive algebra like every other block.

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use crate::error::{CsaError, Result};

/// The actuator shift on the arm entries, one width and one limit per entry.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Actuator {
    /// Executed entries with `|v|` up to this are zero; larger ones lose this much.
    pub deadzone: Vec<f64>,
    /// Executed entries are clipped to `±saturation` (`f64::INFINITY`: no clip).
    pub saturation: Vec<f64>,
}

impl Actuator {
    /// Applies the deadzone, then the clip, to the first `deadzone.len()` entries.
    pub fn apply(&self, v: &[f64]) -> Vec<f64> {
        let mut out = v.to_vec();
        for (i, x) in out.iter_mut().enumerate().take(self.deadzone.len()) {
            let w = self.deadzone[i];
            *x = x.signum() * (x.abs() - w).max(0.0);
            let s = self.saturation[i];
            *x = x.clamp(-s, s);
        }
        out
    }
}

/// Per-entry monotone curves `v ↦ c_i(v)` at `knots` evenly spaced points of `[-1, 1]`
/// (linear between them, constant past the ends). No entries: the class is not in use.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AxisCurves {
    knots: usize,
    /// `values[i][k] = c_i(x_k)`.
    values: Vec<Vec<f64>>,
}

/// The ridge that pulls a knot few probes reach to the identity. A knot's own weight is the
/// sum of its squared hat weights over the probes, so this barely moves a well-covered knot
/// (7e-4 to 3.1e-3 of executed command with 400 probes, the test below) and keeps one that
/// two or three probes graze from a wild value
/// (revision 1 of stack-actuator: at 1e-6 such a knot took values past the command range on
/// calibration seed 0, `eval/examples/actuator_fit.rs`).
const CURVE_RIDGE: f64 = 0.05;

impl AxisCurves {
    /// No curves: the paper's linear class.
    pub fn none() -> AxisCurves {
        AxisCurves {
            knots: 0,
            values: Vec::new(),
        }
    }

    /// The identity curve on `entries` entries (`knots` ≥ 2), or none when `knots` is 0.
    pub fn identity(entries: usize, knots: usize) -> AxisCurves {
        if knots == 0 {
            return AxisCurves::none();
        }
        let grid = grid(knots);
        AxisCurves {
            knots,
            values: vec![grid; entries],
        }
    }

    /// Knots per curve (0 without curves).
    pub fn knots(&self) -> usize {
        self.knots
    }

    /// Entries with a curve.
    pub fn entries(&self) -> usize {
        self.values.len()
    }

    /// Whether every curve is the identity (true without curves).
    pub fn is_identity(&self) -> bool {
        let grid = grid(self.knots);
        self.values.iter().all(|v| *v == grid)
    }

    /// The values, entry after entry.
    pub fn to_flat(&self) -> impl Iterator<Item = f64> + '_ {
        self.values.iter().flatten().copied()
    }

    /// Inverse of [`AxisCurves::to_flat`].
    pub fn from_flat(entries: usize, knots: usize, flat: &[f64]) -> AxisCurves {
        if knots == 0 {
            return AxisCurves::none();
        }
        AxisCurves {
            knots,
            values: (0..entries)
                .map(|i| flat[i * knots..(i + 1) * knots].to_vec())
                .collect(),
        }
    }

    /// Least-squares fit of `executed_i ≈ c_i(input_i)` on the first `entries` entries, the
    /// deviation from the identity ridge-regularized (a knot no input reaches stays the
    /// identity), then made non-decreasing by isotonic regression (pool adjacent violators,
    /// each knot weighted by its data) so it can be inverted.
    pub fn fit(
        inputs: &[Vec<f64>],
        executed: &[Vec<f64>],
        entries: usize,
        knots: usize,
    ) -> Result<AxisCurves> {
        if knots == 0 {
            return Ok(AxisCurves::none());
        }
        if knots < 2 {
            return Err(CsaError::InvalidArgument {
                name: "actuator_knots".into(),
                reason: format!("a curve needs at least 2 knots, got {knots}"),
            });
        }
        if inputs.len() != executed.len() {
            return Err(CsaError::ShapeMismatch {
                what: "actuator fit: executed commands".into(),
                expected: inputs.len(),
                found: executed.len(),
            });
        }
        let grid = grid(knots);
        let mut values = Vec::with_capacity(entries);
        for i in 0..entries {
            let mut gram = DMatrix::<f64>::identity(knots, knots) * CURVE_RIDGE;
            let mut rhs = DVector::<f64>::zeros(knots);
            for (x, y) in inputs.iter().zip(executed) {
                let (Some(&x), Some(&y)) = (x.get(i), y.get(i)) else {
                    return Err(CsaError::ShapeMismatch {
                        what: "actuator fit: command pair".into(),
                        expected: entries,
                        found: x.len().min(y.len()),
                    });
                };
                let (k, t) = segment(knots, x);
                // The identity curve reproduces x inside the range; the fit is of the rest.
                let residual = y - x.clamp(-1.0, 1.0);
                for (a, wa) in [(k, 1.0 - t), (k + 1, t)] {
                    rhs[a] += wa * residual;
                    for (b, wb) in [(k, 1.0 - t), (k + 1, t)] {
                        gram[(a, b)] += wa * wb;
                    }
                }
            }
            let weights: Vec<f64> = (0..knots).map(|k| gram[(k, k)]).collect();
            let deviation = gram
                .cholesky()
                .ok_or_else(|| CsaError::SingularSystem {
                    what: "actuator fit".into(),
                })?
                .solve(&rhs);
            let curve: Vec<f64> = grid
                .iter()
                .zip(deviation.iter())
                .map(|(g, d)| g + d)
                .collect();
            values.push(isotonic(&curve, &weights));
        }
        Ok(AxisCurves { knots, values })
    }

    /// `c_i(v_i)` on the entries with a curve; others pass through.
    pub fn apply(&self, v: &[f64]) -> Vec<f64> {
        let mut out = v.to_vec();
        for (x, curve) in out.iter_mut().zip(&self.values) {
            let (k, t) = segment(self.knots, *x);
            *x = (1.0 - t) * curve[k] + t * curve[k + 1];
        }
        out
    }

    /// For each entry, the input whose curve value is `v_i`: on a rising segment by
    /// interpolation; on a plateau at `v_i` (a deadzone at 0), the point of the plateau
    /// nearest `v_i` itself; below or above the curve's range, its end.
    pub fn invert(&self, v: &[f64]) -> Vec<f64> {
        // Called every control step: the knots are computed, not allocated.
        let mut out = v.to_vec();
        for (x, curve) in out.iter_mut().zip(&self.values) {
            *x = invert_curve(self.knots, curve, *x);
        }
        out
    }
}

/// The non-decreasing sequence nearest `values` in weighted least squares (pool adjacent
/// violators): a violating run is replaced by its weighted mean, so one wild value is pooled
/// with its neighbours instead of lifting every knot after it.
fn isotonic(values: &[f64], weights: &[f64]) -> Vec<f64> {
    // Blocks of (weighted mean, total weight, length).
    let mut blocks: Vec<(f64, f64, usize)> = Vec::with_capacity(values.len());
    for (&v, &w) in values.iter().zip(weights) {
        blocks.push((v, w, 1));
        while blocks.len() > 1 && blocks[blocks.len() - 2].0 > blocks[blocks.len() - 1].0 {
            let (v2, w2, n2) = blocks.pop().expect("two blocks");
            let (v1, w1, n1) = blocks.pop().expect("two blocks");
            blocks.push(((v1 * w1 + v2 * w2) / (w1 + w2), w1 + w2, n1 + n2));
        }
    }
    blocks
        .into_iter()
        .flat_map(|(v, _, n)| std::iter::repeat_n(v, n))
        .collect()
}

fn invert_curve(knots: usize, curve: &[f64], v: f64) -> f64 {
    let grid = |k: usize| knot(knots, k);
    let last = curve.len() - 1;
    if v <= curve[0] {
        return plateau(knots, curve, 0, v);
    }
    if v >= curve[last] {
        return plateau(knots, curve, last, v);
    }
    for k in 0..last {
        let (lo, hi) = (curve[k], curve[k + 1]);
        if v == lo {
            return plateau(knots, curve, k, v);
        }
        if lo < v && v < hi {
            let t = (v - lo) / (hi - lo);
            return grid(k) + t * (grid(k + 1) - grid(k));
        }
    }
    plateau(knots, curve, last, v)
}

/// The point nearest `v` of the run of knots around `k` whose value equals `curve[k]`.
fn plateau(knots: usize, curve: &[f64], k: usize, v: f64) -> f64 {
    let level = curve[k];
    let mut lo = k;
    while lo > 0 && curve[lo - 1] == level {
        lo -= 1;
    }
    let mut hi = k;
    while hi + 1 < curve.len() && curve[hi + 1] == level {
        hi += 1;
    }
    v.clamp(knot(knots, lo), knot(knots, hi))
}

/// The knots `x_k = -1 + 2k / (knots - 1)`.
fn grid(knots: usize) -> Vec<f64> {
    if knots < 2 {
        return vec![0.0; knots];
    }
    (0..knots).map(|k| knot(knots, k)).collect()
}

/// Knot `k` of [`grid`], the same arithmetic.
fn knot(knots: usize, k: usize) -> f64 {
    let h = 2.0 / (knots - 1) as f64;
    -1.0 + h * k as f64
}

/// The segment `[x_k, x_{k+1}]` holding `x` (clamped to the range) and the position in it.
fn segment(knots: usize, x: f64) -> (usize, f64) {
    let h = 2.0 / (knots - 1) as f64;
    let s = ((x.clamp(-1.0, 1.0) + 1.0) / h).min((knots - 1) as f64);
    let k = (s.floor() as usize).min(knots - 2);
    (k, s - k as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn probes(actuator: &Actuator, n: usize) -> (Vec<Vec<f64>>, Vec<Vec<f64>>) {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let inputs: Vec<Vec<f64>> = (0..n)
            .map(|_| (0..2).map(|_| rng.random_range(-1.0..1.0)).collect())
            .collect();
        let executed = inputs.iter().map(|u| actuator.apply(u)).collect();
        (inputs, executed)
    }

    #[test]
    fn a_deadzone_and_a_clip_zero_small_entries_and_cut_large_ones() {
        let a = Actuator {
            deadzone: vec![0.2, 0.0],
            saturation: vec![0.5, f64::INFINITY],
        };
        assert_eq!(a.apply(&[0.1, 0.1, 0.9]), vec![0.0, 0.1, 0.9]);
        let out = a.apply(&[-0.3, -2.0]);
        assert!((out[0] + 0.1).abs() < 1e-12 && out[1] == -2.0, "{out:?}");
        assert_eq!(a.apply(&[0.9, 0.0]), vec![0.5, 0.0]);
    }

    #[test]
    fn the_curves_invert_a_deadzone_up_to_the_command_bound() {
        // Width 0.2 falls on a knot of the 21-knot grid (spacing 0.1), so the curve can be
        // the dead zone itself and its inverse sends `v ± 0.2`, up to the ridge's pull towards
        // the identity (7e-4 to 3.1e-3 measured here, 400 probes, the most near the range's end, where
        // fewer probes fall; the bound 5e-3 leaves room for
        // another probe draw); a wanted value past 0.8 would need a command past the bound of
        // 1 and gets the bound.
        let a = Actuator {
            deadzone: vec![0.2, 0.2],
            saturation: vec![f64::INFINITY; 2],
        };
        let (u, e) = probes(&a, 400);
        let curves = AxisCurves::fit(&u, &e, 2, 21).unwrap();
        for want in [0.05, 0.3, -0.6, 0.8] {
            let got = a.apply(&curves.invert(&[want, want]));
            assert!((got[0] - want).abs() < 5e-3, "{want}: {got:?}");
        }
        assert_eq!(a.apply(&curves.invert(&[0.0, 0.0])), vec![0.0, 0.0]);
        let past = a.apply(&curves.invert(&[0.95, 0.95]))[0];
        assert!((past - 0.8).abs() < 5e-3, "{past}");
    }

    #[test]
    fn a_kink_between_knots_is_interpolated_so_the_inverse_is_close_not_exact() {
        let a = Actuator {
            deadzone: vec![0.25, 0.25],
            saturation: vec![f64::INFINITY; 2],
        };
        let (u, e) = probes(&a, 400);
        let curves = AxisCurves::fit(&u, &e, 2, 21).unwrap();
        let worst = (0..=70)
            .map(|i| {
                let want = 0.01 * i as f64;
                (a.apply(&curves.invert(&[want, want]))[0] - want).abs()
            })
            .fold(0.0, f64::max);
        // The segment [0.2, 0.3] holds the kink at 0.25; a line through it misses it by up
        // to a quarter of the segment's rise.
        assert!(worst > 1e-3 && worst < 0.05, "{worst}");
    }

    #[test]
    fn a_saturated_value_is_sent_as_the_end_of_the_range() {
        let a = Actuator {
            deadzone: vec![0.0; 2],
            saturation: vec![0.5; 2],
        };
        let (u, e) = probes(&a, 400);
        let curves = AxisCurves::fit(&u, &e, 2, 21).unwrap();
        let sent = curves.invert(&[0.8, 0.3]);
        assert_eq!(a.apply(&sent)[0], 0.5);
        // Within the ridge's pull, as above.
        assert!((a.apply(&sent)[1] - 0.3).abs() < 2e-3);
    }

    #[test]
    fn curves_round_trip_through_flat_values_and_start_as_the_identity() {
        let id = AxisCurves::identity(3, 5);
        assert!(id.is_identity());
        let out = id.apply(&[0.3, -0.4, 2.0, 7.0]);
        for (got, want) in out.iter().zip([0.3, -0.4, 1.0, 7.0]) {
            assert!((got - want).abs() < 1e-12, "{out:?}");
        }
        let flat: Vec<f64> = id.to_flat().collect();
        assert_eq!(AxisCurves::from_flat(3, 5, &flat), id);
        assert!(AxisCurves::none().is_identity());
        assert_eq!(AxisCurves::identity(3, 0), AxisCurves::none());
    }

    #[test]
    fn a_knot_no_probe_reaches_stays_the_identity() {
        let a = Actuator {
            deadzone: vec![0.3],
            saturation: vec![f64::INFINITY],
        };
        let inputs: Vec<Vec<f64>> = (0..50).map(|i| vec![-0.5 + 0.02 * i as f64]).collect();
        let executed: Vec<Vec<f64>> = inputs.iter().map(|u| a.apply(u)).collect();
        let curves = AxisCurves::fit(&inputs, &executed, 1, 11).unwrap();
        let c = curves.apply(&[0.9])[0];
        assert!((c - 0.9).abs() < 1e-3, "{c}");
    }

    #[test]
    fn one_wild_knot_is_pooled_with_its_neighbours_not_carried_to_the_end() {
        let values = [-1.0, 0.9, -0.5, 0.0, 0.5, 1.0];
        let weights = [1.0, 0.01, 1.0, 1.0, 1.0, 1.0];
        let fixed = isotonic(&values, &weights);
        assert!(fixed.windows(2).all(|w| w[0] <= w[1]), "{fixed:?}");
        // The light wild knot is pooled with the one after it, whose weight wins.
        assert!(
            (fixed[1] - fixed[2]).abs() < 1e-12 && fixed[2] < -0.45,
            "{fixed:?}"
        );
        assert_eq!(&fixed[3..], &values[3..]);
        assert_eq!(isotonic(&[0.0, 1.0], &[1.0, 1.0]), vec![0.0, 1.0]);
    }
}
