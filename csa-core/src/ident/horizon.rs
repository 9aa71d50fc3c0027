//! The horizon correction: where one bounded action cannot undo a step's drift, a sequence
//! of them can. At each control step it plans the next `H` commands so that the *shifted*
//! model's rollout tracks the *source* model's prediction of what the controller intends,
//! with every command of the plan within the deployment's bound, sends the first, and
//! plans again at the next step (receding horizon; the controller stays in the loop).
//!
//! - **Intended trajectory.** The source model rolled from `z` through the controller's
//!   command `u` held: the same command sent again at each predicted state (for a TCP
//!   delta, the same delta from wherever the TCP is predicted to be), each read in the
//!   operator's coordinates by the chart ([`CommandMap::dynamics_action`]).
//! - **Plan.** It chooses the commands themselves, `c₀ … c_{H−1}` (their leading, bounded
//!   entries), not the operator's actions: in the drive's coordinates an action has seven
//!   joint targets and a command six TCP entries, and the part of an action along the
//!   arm's null space is never executed, so a plan in actions would count on motion no
//!   command makes. The chart is linearized at `(z, u)` (by central differences about the
//!   zero command, so the controller's clip does not flatten it, and one-sided in `z`):
//!   `aₖ ≈ a(z, u) + K (cₖ − u) + K_z (ẑₖ − z)`, which makes the shifted rollout affine in
//!   the commands. The commands minimize `Σₖ ‖W (ẑₖ − rₖ)‖² + ridge Σₖ ‖K (cₖ − u)‖²`, where
//!   `ẑ` is the shifted model's rollout, `r` the intended one and `W` what the chart says is
//!   tracked ([`CommandMap::tracked`]: the TCP's pose and motion in the drive's
//!   coordinates, `z` itself elsewhere); with `W` the identity, the one-step operator's
//!   objective, in its units, summed over the horizon.
//! - **Bound.** Each planned command entry stays within the deployment's bound
//!   (`|cᵢ| ≤ bound[i]`, [`CommandMap::bound`]): a box, solved by a fixed number of ADMM
//!   iterations (OSQP's splitting), so the same inputs give the same bits.
//! - The first planned command is mixed toward the controller's, `u + mix (c₀ − u)`.
//!
//! `H = 1` is the one-step operator itself ([`correct`] leaves it to its caller,
//! `crate::arms::dynamics_command`, which solves it in the operator's coordinates as before),
//! so every configuration without a horizon resolves to the same bytes.

use nalgebra::{DMatrix, DVector};

use crate::ident::dynamics::ActionCorrector;

/// The operator's action of a command sent at a state (a chart's `dynamics_action`).
pub type ActionOf<'a> = dyn Fn(&[f64], &[f64]) -> Vec<f64> + 'a;

/// How commands read in the dynamics operator's coordinates and what bounds them (a
/// plant's chart).
pub struct CommandMap<'a> {
    /// The operator's action of a command sent at a state.
    pub dynamics_action: &'a ActionOf<'a>,
    /// The bound on each leading command entry the plan chooses, `|cᵢ| ≤ bound[i]`
    /// (infinite for an unbounded entry); empty: the plan chooses the leading
    /// [`ActionCorrector::free`] entries, unbounded.
    pub bound: &'a [f64],
    /// The rows of the linear map of `z` whose values the plan tracks (each of `z`'s
    /// length); empty: `z` itself.
    pub tracked: &'a [Vec<f64>],
}

impl std::fmt::Debug for CommandMap<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CommandMap")
            .field("bound", &self.bound)
            .finish_non_exhaustive()
    }
}

/// ADMM iterations per plan: a fixed count, so a plan is bit-reproducible
/// (`a_bounded_plan_where_the_bound_is_slack_is_the_unbounded_one` measures how close it
/// comes).
pub const ADMM_ITERATIONS: usize = 200;
const RHO: f64 = 0.1;
const SIGMA: f64 = 1e-6;
const RELAXATION: f64 = 1.6;
/// The finite-difference steps of the chart's linearization: about the zero command, half
/// the bound either way (a chart's IK stops within its tolerance, 0.1 mm and 1 mrad for the
/// Panda's, so a smaller step reads its tolerance instead of its slope: at 1e-5 the slope
/// read is 0); and 1e-2 of each entry of `z`, for the same reason.
const COMMAND_STEP: f64 = 0.5;
const STATE_STEP: f64 = 1e-2;

/// The command to send for the controller's command `u` at `z` with a horizon above 1: the
/// first command of the plan ([`plan`]), mixed. `None` for a horizon of 1 (the one-step
/// operator's, which its caller applies in the operator's coordinates) and where the chart
/// cannot map a state of the plan (its IK refused one).
pub fn correct(
    corrector: &ActionCorrector,
    z: &[f64],
    u: &[f64],
    map: &CommandMap,
) -> Option<Vec<f64>> {
    if corrector.horizon() <= 1 {
        return None;
    }
    if corrector.mix() == 0.0 {
        return Some(u.to_vec());
    }
    let first = plan(corrector, z, u, map);
    if first.iter().any(|v| !v.is_finite()) {
        return None;
    }
    Some(
        u.iter()
            .zip(&first)
            .map(|(ui, ci)| ui + corrector.mix() * (ci - ui))
            .collect(),
    )
}

/// The first command of the bounded plan over `corrector.horizon()` steps at `z`, for the
/// controller's command `u` (its entries past the planned ones are kept).
pub fn plan(corrector: &ActionCorrector, z: &[f64], u: &[f64], map: &CommandMap) -> Vec<f64> {
    let _span = crate::profile::span("horizon plan");
    let (source, shifted) = (corrector.source(), corrector.shifted());
    let (n, m, f, h) = (
        shifted.state_dim(),
        shifted.action_dim(),
        corrector.free(),
        corrector.horizon(),
    );
    let d = if map.bound.is_empty() {
        f
    } else {
        map.bound.len()
    };
    let z0 = &z[..n];
    let action = |z: &[f64], c: &[f64]| -> Vec<f64> { (map.dynamics_action)(z, c) };
    // The intended trajectory: the controller's command held, through the source model.
    let a0 = action(z0, u);
    let mut reference: Vec<f64> = Vec::with_capacity(n * h);
    let mut zs = source.predict(z0, &a0);
    reference.extend_from_slice(&zs);
    for _ in 1..h {
        zs = source.predict(&zs, &action(&zs, u));
        reference.extend_from_slice(&zs);
    }
    // The chart at (z, u): a ≈ a₀ + K (c − u) + K_z (ẑ − z), over the free action entries.
    let mut k = DMatrix::<f64>::zeros(f, d);
    let mut centre = u.to_vec();
    centre[..d].fill(0.0);
    for i in 0..d {
        let (mut up, mut down) = (centre.clone(), centre.clone());
        up[i] += COMMAND_STEP;
        down[i] -= COMMAND_STEP;
        let (au, ad) = (action(z0, &up), action(z0, &down));
        for r in 0..f {
            k[(r, i)] = (au[r] - ad[r]) / (2.0 * COMMAND_STEP);
        }
    }
    let mut kz = DMatrix::<f64>::zeros(f, n);
    for j in 0..n {
        let mut moved = z0.to_vec();
        moved[j] += STATE_STEP;
        let am = action(&moved, u);
        for r in 0..f {
            kz[(r, j)] = (am[r] - a0[r]) / STATE_STEP;
        }
    }
    // The shifted rollout in the commands: ẑₖ₊₁ = A' ẑₖ + B' cₖ + e, A' = A + B_f K_z,
    // B' = B_f K, e = B_f (a₀ − K u − K_z z) + B_fixed a₀,fixed + offset.
    let mat = shifted.matrix();
    let b_free = mat.view((0, n), (n, f)).into_owned();
    let a_closed = mat.view((0, 0), (n, n)).into_owned() + &b_free * &kz;
    let b_command = &b_free * &k;
    let u_planned = DVector::from_column_slice(&u[..d]);
    let z_start = DVector::from_column_slice(z0);
    let e = &b_free * (DVector::from_column_slice(&a0[..f]) - &k * &u_planned - &kz * &z_start)
        + mat.view((0, n + f), (n, m - f)) * DVector::from_column_slice(&a0[f..m])
        + mat.column(n + m);
    let mut phi = DMatrix::<f64>::zeros(n * h, d * h);
    let mut g = DVector::<f64>::zeros(n * h);
    let mut state = z_start;
    for step in 0..h {
        state = &a_closed * &state + &e;
        g.rows_mut(n * step, n).copy_from(&state);
        for j in 0..step {
            let previous = phi.view((n * (step - 1), d * j), (n, d)).into_owned();
            phi.view_mut((n * step, d * j), (n, d))
                .copy_from(&(&a_closed * previous));
        }
        phi.view_mut((n * step, d * step), (n, d))
            .copy_from(&b_command);
    }
    let reference = DVector::from_vec(reference);
    // What is tracked: `W ẑ` against `W r`, step by step.
    let (phi, gap) = if map.tracked.is_empty() {
        (phi, &g - &reference)
    } else {
        let w = DMatrix::from_fn(map.tracked.len(), n, |r, c| map.tracked[r][c]);
        let w = block_diagonal(&w, h);
        (&w * phi, w * (&g - &reference))
    };
    let nominal = DVector::from_iterator(d * h, (0..h).flat_map(|_| u[..d].to_vec()));
    let regularizer = k.transpose() * &k * corrector.ridge();
    let mut p = phi.transpose() * &phi;
    for step in 0..h {
        let mut block = p.view_mut((d * step, d * step), (d, d));
        block += &regularizer;
    }
    let mut q = phi.transpose() * gap;
    let pull = &regularizer * &u_planned;
    for step in 0..h {
        let mut block = q.rows_mut(d * step, d);
        block -= &pull;
    }
    let bounded = map.bound.iter().any(|b| b.is_finite());
    let x = if bounded {
        let bound = DVector::from_iterator(d * h, (0..h).flat_map(|_| map.bound.to_vec()));
        admm_box(&p, &q, &(-&bound), &bound, &nominal)
    } else {
        match p.cholesky() {
            Some(chol) => chol.solve(&(-&q)),
            None => return vec![f64::NAN; u.len()],
        }
    };
    let mut first = u.to_vec();
    first[..d].copy_from_slice(x.rows(0, d).as_slice());
    first
}

/// `h` copies of `block` along the diagonal.
fn block_diagonal(block: &DMatrix<f64>, h: usize) -> DMatrix<f64> {
    let (r, c) = block.shape();
    let mut out = DMatrix::zeros(r * h, c * h);
    for step in 0..h {
        out.view_mut((r * step, c * step), (r, c)).copy_from(block);
    }
    out
}

/// `min ½ xᵀP x + qᵀx` subject to `l ≤ x ≤ u`, by [`ADMM_ITERATIONS`] of OSQP's splitting
/// from `start`.
fn admm_box(
    p: &DMatrix<f64>,
    q: &DVector<f64>,
    lower: &DVector<f64>,
    upper: &DVector<f64>,
    start: &DVector<f64>,
) -> DVector<f64> {
    let mut kkt = p.clone();
    for i in 0..kkt.nrows() {
        kkt[(i, i)] += SIGMA + RHO;
    }
    let Some(inverse) = kkt.cholesky().map(|chol| chol.inverse()) else {
        return DVector::from_element(p.nrows(), f64::NAN);
    };
    let clamp = |v: DVector<f64>| -> DVector<f64> {
        DVector::from_iterator(
            v.len(),
            v.iter()
                .enumerate()
                .map(|(i, x)| x.clamp(lower[i], upper[i])),
        )
    };
    let mut x = start.clone();
    let mut zc = clamp(x.clone());
    let mut y = DVector::<f64>::zeros(x.len());
    for _ in 0..ADMM_ITERATIONS {
        let xt = &inverse * (&x * SIGMA - q + &zc * RHO - &y);
        x = &xt * RELAXATION + &x * (1.0 - RELAXATION);
        let relaxed = &xt * RELAXATION + &zc * (1.0 - RELAXATION);
        let next = clamp(&relaxed + &y / RHO);
        y += (&relaxed - &next) * RHO;
        zc = next;
    }
    // The box's side of the splitting: within the bound exactly.
    zc
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ident::dynamics::DynamicsModel;

    /// A unit mass on a line, `z = (position, velocity)`, pushed by a force `a` over one
    /// step of 0.1; the shifted plant's actuator is weaker by `gain`.
    fn mass(gain: f64) -> DynamicsModel {
        let dt = 0.1;
        let a = DMatrix::from_row_slice(2, 2, &[1.0, dt, 0.0, 1.0]);
        let b = DMatrix::from_row_slice(2, 1, &[0.5 * dt * dt * gain, dt * gain]);
        DynamicsModel::from_blocks(&a, &b, &DVector::zeros(2)).unwrap()
    }

    fn corrector(gain: f64, horizon: usize) -> ActionCorrector {
        ActionCorrector::new(mass(1.0), mass(gain), 1e-9, 1.0)
            .unwrap()
            .with_horizon(horizon)
            .unwrap()
    }

    fn identity_map(bound: &[f64]) -> CommandMap<'_> {
        CommandMap {
            dynamics_action: &|_, c| c.to_vec(),
            bound,
            tracked: &[],
        }
    }

    #[test]
    fn a_horizon_of_one_without_a_bound_is_the_one_step_solve() {
        let c = corrector(0.6, 1);
        let z = [0.3, -0.2];
        let a = [0.7];
        let planned = plan(&c, &z, &a, &identity_map(&[]));
        let solved = c.solve(&z, &a);
        assert!(
            (planned[0] - solved[0]).abs() < 1e-9,
            "{planned:?} {solved:?}"
        );
        // And with a horizon of 1, `correct` leaves the command to the one-step operator.
        assert_eq!(correct(&c, &z, &a, &identity_map(&[1.0])), None);
    }

    #[test]
    fn a_horizon_of_zero_is_refused_by_name() {
        let err = ActionCorrector::new(mass(1.0), mass(0.5), 1e-9, 1.0)
            .unwrap()
            .with_horizon(0)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("identify.horizons") && err.contains("at least 1"),
            "{err}"
        );
    }

    /// Where no planned command reaches the bound, the box is slack and the ADMM's plan is
    /// the unbounded least-squares plan, up to the ADMM's tolerance after its fixed count.
    /// Measured: the first commands differ by 6.9e-6 of the bound (`cargo test -p csa-core
    /// --lib horizon -- --nocapture`; 0.7 µm for a TCP translation); the bound, 1e-4,
    /// leaves room for other systems' conditioning and still catches a wrong splitting,
    /// which is off by the whole correction (here 0.07 of the bound).
    #[test]
    fn a_bounded_plan_where_the_bound_is_slack_is_the_unbounded_one() {
        let c = ActionCorrector::new(
            planar([1.0, 0.0, 0.0, 1.0]),
            planar([0.8, 0.0, 0.1, 0.9]),
            1e-6,
            1.0,
        )
        .unwrap()
        .with_horizon(4)
        .unwrap();
        let (z, u) = ([0.1, -0.2, 0.3, 0.0], [0.3, -0.2]);
        let bounded = plan(&c, &z, &u, &identity_map(&[1.0, 1.0]));
        let unbounded = plan(&c, &z, &u, &identity_map(&[]));
        let gap = bounded
            .iter()
            .zip(&unbounded)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        eprintln!("bounded {bounded:?}, unbounded {unbounded:?}, gap {gap:.1e}");
        assert!(
            unbounded.iter().all(|v| v.abs() < 0.9),
            "the bound binds: {unbounded:?}"
        );
        assert!(gap < 1e-4, "gap {gap:e}");
    }

    /// A point mass in the plane, `z = (x, y, vx, vy)`, pushed over one step of 0.1 by the
    /// force `actuator · a` (row-major 2 × 2).
    fn planar(actuator: [f64; 4]) -> DynamicsModel {
        let dt = 0.1;
        let a = DMatrix::from_row_slice(
            4,
            4,
            &[
                1.0, 0.0, dt, 0.0, 0.0, 1.0, 0.0, dt, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0,
            ],
        );
        let r = DMatrix::from_row_slice(2, 2, &actuator);
        let mut b = DMatrix::zeros(4, 2);
        b.view_mut((0, 0), (2, 2))
            .copy_from(&(&r * (0.5 * dt * dt)));
        b.view_mut((2, 0), (2, 2)).copy_from(&(&r * dt));
        DynamicsModel::from_blocks(&a, &b, &DVector::zeros(4)).unwrap()
    }

    /// Where the shifted actuator is weak along x and leaks into y, the one-step operator
    /// needs more than the bound along x and cancels the leak with the y entry; clipped
    /// entry by entry, its y entry cancels a leak that is no longer there. The plan stays
    /// within the bound at every step it sends, and over the steps it runs it tracks the
    /// source closer than the clipped one-step chain. Measured: 0.95 against 1.90 (`cargo
    /// test -p csa-core --lib horizon`); the bound, 0.8 of it, asks for a clear gain and
    /// leaves room for the ADMM's tolerance.
    #[test]
    fn a_bounded_plan_tracks_the_source_closer_than_the_clipped_one_step_chain() {
        let (source, shifted) = (planar([1.0, 0.0, 0.0, 1.0]), planar([0.5, 0.0, 0.5, 1.0]));
        let bound = [1.0, 1.0];
        // The controller pushes along x and a little along y, then lets the mass coast.
        let controller = |t: usize| if t < 8 { [0.9, 0.0] } else { [0.0, 0.0] };
        let run = |horizon: usize| -> f64 {
            let c = ActionCorrector::new(source.clone(), shifted.clone(), 1e-9, 1.0)
                .unwrap()
                .with_horizon(horizon)
                .unwrap();
            let (mut zs, mut zh) = (vec![0.0; 4], vec![0.0; 4]);
            let mut error = 0.0;
            for t in 0..12 {
                let u = controller(t);
                let map = identity_map(&bound);
                let sent = correct(&c, &zh, &u, &map).unwrap_or_else(|| c.correct(&zh, &u));
                let clipped: Vec<f64> = sent.iter().map(|v| v.clamp(-1.0, 1.0)).collect();
                if horizon > 1 {
                    for (s, k) in sent.iter().zip(&clipped) {
                        assert!((s - k).abs() < 1e-3, "step {t}: {sent:?} past the bound");
                    }
                }
                zs = source.predict(&zs, &u);
                zh = shifted.predict(&zh, &clipped);
                error += zh
                    .iter()
                    .zip(&zs)
                    .map(|(a, b)| (a - b).powi(2))
                    .sum::<f64>();
            }
            error
        };
        let (one_step, planned) = (run(1), run(4));
        assert!(
            planned < 0.8 * one_step,
            "horizon 4: {planned:.5} against the one-step chain's {one_step:.5}"
        );
    }
}
