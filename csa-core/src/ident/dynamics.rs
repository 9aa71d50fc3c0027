//! The affine one-step dynamics model `z' ≈ M [z; a; 1]`, its ridge fit, the generator
//! `G = M_shift − M_source`, and the closed-loop action correction.

use faer::Side;
use faer::prelude::Solve;
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use crate::error::{CsaError, Result};

/// One probe: the same restored state and action stepped in the source and in the shifted
/// simulation.
#[derive(Debug, Clone, PartialEq)]
pub struct TransitionPair {
    /// Index of the probe state (snapshot) this pair was taken from, so a validation step
    /// can restore it again.
    pub state: usize,
    pub z: Vec<f64>,
    pub action: Vec<f64>,
    pub z_next_source: Vec<f64>,
    pub z_next_shifted: Vec<f64>,
}

/// What a delay lead predicts the state after the commands in flight with
/// (`crate::identify::lead_model` fits the models; `identify.direct_lead`,
/// `identify.simulator_lead` choose the form).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum LeadModel {
    /// A one-step source model, rolled through the commands in flight one by one.
    Rolled(DynamicsModel),
    /// A model whose action is the commands in flight one after the other and whose next
    /// state is the state after all of them.
    Direct(DynamicsModel),
    /// The source simulator itself, restored at what the deployment perceives and stepped
    /// through the commands in flight (the plant's [`crate::probe::ClosedLoopPlant::simulate_lead`]):
    /// it leads the objects too. Nothing is fitted.
    Simulator,
}

/// `z' = M [z; a; 1]` with `M` of shape `state_dim × (state_dim + action_dim + 1)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "ModelRows", into = "ModelRows")]
pub struct DynamicsModel {
    m: DMatrix<f64>,
    state_dim: usize,
    action_dim: usize,
}

/// A model's serialized form: its dimensions and `M` row by row.
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ModelRows {
    state_dim: usize,
    action_dim: usize,
    m: Vec<Vec<f64>>,
}

impl From<DynamicsModel> for ModelRows {
    fn from(model: DynamicsModel) -> Self {
        ModelRows {
            state_dim: model.state_dim,
            action_dim: model.action_dim,
            m: model
                .m
                .row_iter()
                .map(|row| row.iter().copied().collect())
                .collect(),
        }
    }
}

impl TryFrom<ModelRows> for DynamicsModel {
    type Error = CsaError;

    fn try_from(rows: ModelRows) -> Result<Self> {
        let cols = rows.state_dim + rows.action_dim + 1;
        if let Some((r, row)) = rows.m.iter().enumerate().find(|(_, row)| row.len() != cols) {
            return Err(CsaError::DimensionMismatch {
                field: format!("m[{r}]"),
                expected: cols,
                found: row.len(),
            });
        }
        let m = DMatrix::from_fn(rows.m.len(), cols, |i, j| rows.m[i][j]);
        DynamicsModel::from_matrix(m, rows.state_dim, rows.action_dim)
    }
}

impl DynamicsModel {
    /// Wraps a matrix, checking its shape.
    pub fn from_matrix(m: DMatrix<f64>, state_dim: usize, action_dim: usize) -> Result<Self> {
        if m.nrows() != state_dim {
            return Err(CsaError::ShapeMismatch {
                what: "dynamics model rows".into(),
                expected: state_dim,
                found: m.nrows(),
            });
        }
        if m.ncols() != state_dim + action_dim + 1 {
            return Err(CsaError::ShapeMismatch {
                what: "dynamics model columns".into(),
                expected: state_dim + action_dim + 1,
                found: m.ncols(),
            });
        }
        Ok(DynamicsModel {
            m,
            state_dim,
            action_dim,
        })
    }

    /// Builds `M = [A B c]` from its blocks.
    pub fn from_blocks(a: &DMatrix<f64>, b: &DMatrix<f64>, c: &DVector<f64>) -> Result<Self> {
        let (dz, da) = (a.nrows(), b.ncols());
        let mut m = DMatrix::zeros(dz, dz + da + 1);
        if a.ncols() != dz || b.nrows() != dz || c.len() != dz {
            return Err(CsaError::ShapeMismatch {
                what: "dynamics model blocks".into(),
                expected: dz,
                found: a.ncols().max(b.nrows()).max(c.len()),
            });
        }
        m.view_mut((0, 0), (dz, dz)).copy_from(a);
        m.view_mut((0, dz), (dz, da)).copy_from(b);
        m.set_column(dz + da, c);
        DynamicsModel::from_matrix(m, dz, da)
    }

    pub fn matrix(&self) -> &DMatrix<f64> {
        &self.m
    }

    pub fn state_dim(&self) -> usize {
        self.state_dim
    }

    pub fn action_dim(&self) -> usize {
        self.action_dim
    }

    /// The action block `∂z'/∂a`.
    pub fn action_block(&self) -> DMatrix<f64> {
        self.m.columns(self.state_dim, self.action_dim).into_owned()
    }

    /// `M [z; a; 1]`.
    pub fn predict(&self, z: &[f64], a: &[f64]) -> Vec<f64> {
        let (dz, da) = (self.state_dim, self.action_dim);
        (0..dz)
            .map(|i| {
                let mut acc = self.m[(i, dz + da)];
                for (j, zj) in z.iter().enumerate().take(dz) {
                    acc += self.m[(i, j)] * zj;
                }
                for (j, aj) in a.iter().enumerate().take(da) {
                    acc += self.m[(i, dz + j)] * aj;
                }
                acc
            })
            .collect()
    }

    /// Ridge fit `min Σ ‖z' − M x‖² + ridge ‖M‖²` over samples `(z, a, z')`, `x = [z; a; 1]`.
    ///
    /// The Gram matrix is accumulated in a fixed order (bit-reproducible whatever faer's
    /// thread count) and solved with a faer Cholesky.
    pub fn fit_ridge<'a>(
        samples: impl IntoIterator<Item = (&'a [f64], &'a [f64], &'a [f64])>,
        state_dim: usize,
        action_dim: usize,
        ridge: f64,
    ) -> Result<DynamicsModel> {
        if !(ridge >= 0.0 && ridge.is_finite()) {
            return Err(CsaError::InvalidArgument {
                name: "ridge".into(),
                reason: format!("must be finite and non-negative, got {ridge}"),
            });
        }
        let p = state_dim + action_dim + 1;
        let mut gram = faer::Mat::<f64>::zeros(p, p);
        let mut cross = faer::Mat::<f64>::zeros(p, state_dim);
        let mut x = vec![0.0; p];
        let mut n = 0usize;
        for (i, (z, a, z_next)) in samples.into_iter().enumerate() {
            for (what, len, expected) in [
                ("state", z.len(), state_dim),
                ("action", a.len(), action_dim),
                ("next state", z_next.len(), state_dim),
            ] {
                if len != expected {
                    return Err(CsaError::ShapeMismatch {
                        what: format!("dynamics fit: {what} of sample {i}"),
                        expected,
                        found: len,
                    });
                }
            }
            x[..state_dim].copy_from_slice(z);
            x[state_dim..state_dim + action_dim].copy_from_slice(a);
            x[p - 1] = 1.0;
            for r in 0..p {
                for c in 0..p {
                    gram[(r, c)] += x[r] * x[c];
                }
                for c in 0..state_dim {
                    cross[(r, c)] += x[r] * z_next[c];
                }
            }
            n += 1;
        }
        if n == 0 {
            return Err(CsaError::NotEnoughData {
                what: "dynamics fit".into(),
                needed: 1,
                found: 0,
            });
        }
        for r in 0..p {
            gram[(r, r)] += ridge;
        }
        let llt = gram
            .llt(Side::Lower)
            .map_err(|_| CsaError::SingularSystem {
                what: format!(
                    "dynamics fit on {n} samples with ridge {ridge} (need {p} independent samples \
                 or a positive ridge)"
                ),
            })?;
        let w = llt.solve(&cross);
        let m = DMatrix::from_fn(state_dim, p, |i, j| w[(j, i)]);
        DynamicsModel::from_matrix(m, state_dim, action_dim)
    }

    /// Fits the source model from the source halves of probe pairs.
    pub fn fit_source(pairs: &[TransitionPair], ridge: f64) -> Result<DynamicsModel> {
        let (dz, da) = pair_dims(pairs)?;
        Self::fit_ridge(
            pairs
                .iter()
                .map(|p| (&p.z[..], &p.action[..], &p.z_next_source[..])),
            dz,
            da,
            ridge,
        )
    }

    /// Fits the shifted model from the shifted halves of probe pairs.
    pub fn fit_shifted(pairs: &[TransitionPair], ridge: f64) -> Result<DynamicsModel> {
        let (dz, da) = pair_dims(pairs)?;
        Self::fit_ridge(
            pairs
                .iter()
                .map(|p| (&p.z[..], &p.action[..], &p.z_next_shifted[..])),
            dz,
            da,
            ridge,
        )
    }

    /// The generator `G = M_shift − M_source` (`self` is the shifted model).
    pub fn generator_from(&self, source: &DynamicsModel) -> Result<DMatrix<f64>> {
        self.same_dims(source)?;
        Ok(&self.m - &source.m)
    }

    /// `M + θ G`.
    pub fn shifted_by(&self, theta: f64, generator: &DMatrix<f64>) -> Result<DynamicsModel> {
        if generator.shape() != self.m.shape() {
            return Err(CsaError::ShapeMismatch {
                what: "dynamics generator columns".into(),
                expected: self.m.ncols(),
                found: generator.ncols(),
            });
        }
        Ok(DynamicsModel {
            m: &self.m + generator * theta,
            ..*self
        })
    }

    fn same_dims(&self, other: &DynamicsModel) -> Result<()> {
        if (self.state_dim, self.action_dim) != (other.state_dim, other.action_dim) {
            return Err(CsaError::ShapeMismatch {
                what: "dynamics models of different dimensions".into(),
                expected: self.m.ncols(),
                found: other.m.ncols(),
            });
        }
        Ok(())
    }
}

fn pair_dims(pairs: &[TransitionPair]) -> Result<(usize, usize)> {
    let first = pairs.first().ok_or_else(|| CsaError::NotEnoughData {
        what: "dynamics fit".into(),
        needed: 1,
        found: 0,
    })?;
    Ok((first.z.len(), first.action.len()))
}

/// The closed-loop action correction between a source and a shifted model.
///
/// At each step the source target is `t = M_source [z; a; 1]`; `a*` minimizes
/// `‖M_shift [z; a*; 1] − t‖² + ridge ‖a* − a‖²` (the ridge pulls toward the nominal action,
/// so a large ridge means no correction), and `a + mix (a* − a)` is deployed.
///
/// The solve ranges over the leading `free` action entries only; the others keep their
/// nominal values. A deployment names them ([`crate::ProbeSource::corrected_dim`]): for a
/// robot arm, the motion entries, not the gripper's open/close choice.
#[derive(Debug, Clone, PartialEq)]
pub struct ActionCorrector {
    source: DynamicsModel,
    shifted: DynamicsModel,
    ridge: f64,
    mix: f64,
    free: usize,
    /// Steps a correction plans ahead ([`crate::ident::horizon`]); 1, the one-step solve
    /// here, unless [`ActionCorrector::with_horizon`] says otherwise.
    horizon: usize,
    /// `B_fᵀ`, the transposed free columns of the shifted action block.
    free_block_t: DMatrix<f64>,
    /// `(B_fᵀ B_f + ridge I)⁻¹`, fixed per corrector, so a step is two small products.
    normal_inverse: DMatrix<f64>,
}

impl ActionCorrector {
    /// Builds a corrector free to change every action entry; fails when the action block is
    /// rank deficient and `ridge` is 0.
    pub fn new(
        source: DynamicsModel,
        shifted: DynamicsModel,
        ridge: f64,
        mix: f64,
    ) -> Result<ActionCorrector> {
        let free = shifted.action_dim;
        ActionCorrector::with_free(source, shifted, ridge, mix, free)
    }

    /// Builds a corrector that changes only the leading `free` action entries.
    pub fn with_free(
        source: DynamicsModel,
        shifted: DynamicsModel,
        ridge: f64,
        mix: f64,
        free: usize,
    ) -> Result<ActionCorrector> {
        source.same_dims(&shifted)?;
        if free == 0 || free > shifted.action_dim {
            return Err(CsaError::InvalidArgument {
                name: "corrected action entries".into(),
                reason: format!(
                    "{free} of {} action entries; need between 1 and all",
                    shifted.action_dim
                ),
            });
        }
        for (name, value) in [("ridge", ridge), ("mix", mix)] {
            if !(value >= 0.0 && value.is_finite()) {
                return Err(CsaError::InvalidArgument {
                    name: name.into(),
                    reason: format!("must be finite and non-negative, got {value}"),
                });
            }
        }
        let b = shifted.action_block().columns(0, free).into_owned();
        let free_block_t = b.transpose();
        let mut normal = &free_block_t * &b;
        for i in 0..normal.nrows() {
            normal[(i, i)] += ridge;
        }
        let normal_inverse =
            normal
                .cholesky()
                .map(|c| c.inverse())
                .ok_or_else(|| CsaError::SingularSystem {
                    what: format!("action correction with ridge {ridge}"),
                })?;
        Ok(ActionCorrector {
            source,
            shifted,
            ridge,
            mix,
            free,
            horizon: 1,
            free_block_t,
            normal_inverse,
        })
    }

    /// The same corrector planning `horizon` steps ahead ([`crate::ident::horizon`]); a
    /// horizon of 0 is refused.
    pub fn with_horizon(mut self, horizon: usize) -> Result<ActionCorrector> {
        check_horizon(horizon)?;
        self.horizon = horizon;
        Ok(self)
    }

    /// Steps a correction plans ahead (1: the one-step solve).
    pub fn horizon(&self) -> usize {
        self.horizon
    }

    pub fn ridge(&self) -> f64 {
        self.ridge
    }

    pub fn mix(&self) -> f64 {
        self.mix
    }

    /// How many leading action entries the correction may change.
    pub fn free(&self) -> usize {
        self.free
    }

    pub fn source(&self) -> &DynamicsModel {
        &self.source
    }

    pub fn shifted(&self) -> &DynamicsModel {
        &self.shifted
    }

    /// The action `a*` whose shifted prediction best matches the source target.
    pub fn solve(&self, z: &[f64], a: &[f64]) -> Vec<f64> {
        let target = DVector::from_vec(self.source.predict(z, a));
        let a_free = DVector::from_column_slice(&a[..self.free]);
        // Shifted prediction with the free entries zeroed and the others at their values.
        let mut fixed_only = a[..self.shifted.action_dim].to_vec();
        fixed_only[..self.free].fill(0.0);
        let fixed = DVector::from_vec(self.shifted.predict(z, &fixed_only));
        let rhs = &self.free_block_t * (target - fixed) + &a_free * self.ridge;
        let a_star = &self.normal_inverse * rhs;
        let mut out = a.to_vec();
        out[..self.free].copy_from_slice(a_star.as_slice());
        out
    }

    /// `a + mix (a* − a)`: the action to deploy.
    pub fn correct(&self, z: &[f64], a: &[f64]) -> Vec<f64> {
        if self.mix == 0.0 {
            return a.to_vec();
        }
        let a_star = self.solve(z, a);
        a.iter()
            .zip(&a_star)
            .map(|(ai, si)| ai + self.mix * (si - ai))
            .collect()
    }
}

/// Refuses a horizon that cannot run.
pub fn check_horizon(horizon: usize) -> Result<()> {
    if horizon == 0 {
        return Err(CsaError::InvalidArgument {
            name: "identify.horizons".into(),
            reason: "a horizon of 0 steps plans no action; every horizon must be at least 1 \
                     (1 is the one-step operator)"
                .into(),
        });
    }
    Ok(())
}

/// The `(ridge, mix)` chosen on validation probes, with the whole grid for reporting.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RidgeMixChoice {
    pub ridge: f64,
    pub mix: f64,
    /// Mean squared next-state mismatch to the source at the chosen values.
    pub val_error: f64,
    /// The same mismatch with no correction (`mix = 0`).
    pub uncorrected_error: f64,
    /// `(ridge, mix, val_error)` for every grid point, in grid order.
    pub grid: Vec<(f64, f64, f64)>,
    /// Steps the correction plans ahead ([`crate::ident::horizon`]): 1, the one-step
    /// operator, unless the config lists candidate horizons (`identify.horizons`); then
    /// the one with the least tracking error on validation probes at the chosen
    /// `(ridge, mix)`.
    #[serde(default = "one_step", skip_serializing_if = "is_one_step")]
    pub horizon: usize,
    /// `(horizon, tracking error)` for every candidate horizon, in the config's order;
    /// empty when 1 is the only candidate.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub horizon_grid: Vec<(usize, f64)>,
}

impl RidgeMixChoice {
    /// A choice of `(ridge, mix)` made without a grid, with the one-step operator.
    pub fn at(ridge: f64, mix: f64) -> RidgeMixChoice {
        RidgeMixChoice {
            ridge,
            mix,
            val_error: f64::NAN,
            uncorrected_error: f64::NAN,
            grid: Vec::new(),
            horizon: 1,
            horizon_grid: Vec::new(),
        }
    }
}

fn one_step() -> usize {
    1
}

fn is_one_step(horizon: &usize) -> bool {
    *horizon == 1
}

/// Steps a validation pair's state in the shifted system with another action and returns
/// the next state.
pub type NextStateProbe<'a> = dyn FnMut(&TransitionPair, &[f64]) -> Result<Vec<f64>> + 'a;

/// Picks `(ridge, mix)` by next-state match on validation pairs.
///
/// For each grid point and each validation pair, the corrected action is stepped in the
/// shifted system by `shifted_next(pair, action)` (an exact-reset probe in simulation) and
/// compared with the pair's source next state. Ties go to the earlier grid point, so list
/// small mixes first to prefer doing less.
pub fn select_ridge_mix(
    source: &DynamicsModel,
    shifted: &DynamicsModel,
    free: usize,
    val: &[TransitionPair],
    ridges: &[f64],
    mixes: &[f64],
    shifted_next: &mut NextStateProbe<'_>,
) -> Result<(ActionCorrector, RidgeMixChoice)> {
    if val.is_empty() {
        return Err(CsaError::NotEnoughData {
            what: "ridge/mix selection".into(),
            needed: 1,
            found: 0,
        });
    }
    if ridges.is_empty() || mixes.is_empty() {
        return Err(CsaError::InvalidArgument {
            name: if ridges.is_empty() { "ridges" } else { "mixes" }.into(),
            reason: "the selection grid is empty".into(),
        });
    }
    let mismatch = |next: &[f64], pair: &TransitionPair| -> f64 {
        next.iter()
            .zip(&pair.z_next_source)
            .map(|(x, y)| (x - y).powi(2))
            .sum::<f64>()
    };
    let uncorrected_error = val
        .iter()
        .map(|p| mismatch(&p.z_next_shifted, p))
        .sum::<f64>()
        / val.len() as f64;
    let mut grid = Vec::with_capacity(ridges.len() * mixes.len());
    let mut best: Option<(ActionCorrector, f64)> = None;
    for &ridge in ridges {
        for &mix in mixes {
            let building = crate::profile::span("corrector");
            let corrector =
                ActionCorrector::with_free(source.clone(), shifted.clone(), ridge, mix, free)?;
            drop(building);
            let mut total = 0.0;
            for pair in val {
                let solving = crate::profile::span("action solve");
                let action = corrector.correct(&pair.z, &pair.action);
                drop(solving);
                let _stepping = crate::profile::span("validation step");
                // An unchanged action was already stepped when the probe was taken.
                let next = if action == pair.action {
                    pair.z_next_shifted.clone()
                } else {
                    shifted_next(pair, &action)?
                };
                total += mismatch(&next, pair);
            }
            let err = total / val.len() as f64;
            grid.push((ridge, mix, err));
            if best.as_ref().is_none_or(|(_, e)| err < *e) {
                best = Some((corrector, err));
            }
        }
    }
    let (corrector, val_error) = best.expect("grid is non-empty");
    let choice = RidgeMixChoice {
        ridge: corrector.ridge,
        mix: corrector.mix,
        val_error,
        uncorrected_error,
        grid,
        horizon: 1,
        horizon_grid: Vec::new(),
    };
    Ok((corrector, choice))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::LinearSystem;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn pairs(system: &LinearSystem, n: usize, seed: u64) -> Vec<TransitionPair> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        system.random_pairs(n, 0.0, &mut rng)
    }

    #[test]
    fn recovers_the_generator_of_a_known_linear_system() {
        let system = LinearSystem::example();
        let data = pairs(&system, 60, 1);
        let source = DynamicsModel::fit_source(&data, 1e-10).unwrap();
        let shifted = DynamicsModel::fit_shifted(&data, 1e-10).unwrap();
        let g = shifted.generator_from(&source).unwrap();
        let truth = system.shifted.matrix() - system.source.matrix();
        assert!((g - truth).abs().max() < 1e-6);
    }

    #[test]
    fn full_mix_correction_is_the_least_squares_action() {
        let system = LinearSystem::example();
        let corrector =
            ActionCorrector::new(system.source.clone(), system.shifted.clone(), 0.0, 1.0).unwrap();
        let (z, a) = (vec![0.1, -0.2, 0.3, 0.0], vec![0.5, -0.4]);
        let corrected = corrector.correct(&z, &a);
        let target = DVector::from_vec(system.source.predict(&z, &a));
        let reached = DVector::from_vec(system.shifted.predict(&z, &corrected));
        let uncorrected = DVector::from_vec(system.shifted.predict(&z, &a));
        // Four states, two actions: no exact match, but the residual is orthogonal to the
        // shifted action block (the normal equations) and smaller than doing nothing.
        let normal = system.shifted.action_block().transpose() * (&reached - &target);
        assert!(normal.abs().max() < 1e-12, "{normal}");
        assert!((&reached - &target).norm() < 0.5 * (&uncorrected - &target).norm());
        let none =
            ActionCorrector::new(system.source.clone(), system.shifted.clone(), 0.0, 0.0).unwrap();
        assert_eq!(none.correct(&z, &a), a);
        let damped =
            ActionCorrector::new(system.source.clone(), system.shifted.clone(), 1e9, 1.0).unwrap();
        for (x, y) in damped.correct(&z, &a).iter().zip(&a) {
            assert!((x - y).abs() < 1e-6, "a huge ridge means no correction");
        }
    }

    #[test]
    fn a_corrector_with_fewer_free_entries_leaves_the_others_nominal() {
        let system = LinearSystem::example();
        let one =
            ActionCorrector::with_free(system.source.clone(), system.shifted.clone(), 0.0, 1.0, 1)
                .unwrap();
        assert_eq!(one.free(), 1);
        let (z, a) = (vec![0.1, -0.2, 0.3, 0.0], vec![0.5, -0.4]);
        let corrected = one.correct(&z, &a);
        assert_eq!(corrected[1], a[1], "the fixed entry passes through");
        // The free entry is the one-dimensional least-squares solve with the other fixed.
        let target = DVector::from_vec(system.source.predict(&z, &a));
        let b = system.shifted.action_block();
        let rest = DVector::from_vec(system.shifted.predict(&z, &[0.0, a[1]]));
        let col = b.column(0);
        let expected = col.dot(&(target - rest)) / col.dot(&col);
        assert!((corrected[0] - expected).abs() < 1e-12);
        for free in [0, 3] {
            assert!(matches!(
                ActionCorrector::with_free(
                    system.source.clone(),
                    system.shifted.clone(),
                    0.0,
                    1.0,
                    free
                ),
                Err(CsaError::InvalidArgument { .. })
            ));
        }
    }

    #[test]
    fn selection_prefers_correction_when_the_model_is_right() {
        let system = LinearSystem::example();
        let data = pairs(&system, 40, 2);
        let (corrector, choice) = select_ridge_mix(
            &system.source,
            &system.shifted,
            2,
            &data,
            &[1e-6, 1.0],
            &[0.0, 0.5, 1.0],
            &mut |pair, action| Ok(system.shifted.predict(&pair.z, action)),
        )
        .unwrap();
        assert_eq!(choice.mix, 1.0);
        assert_eq!(choice.ridge, 1e-6);
        assert_eq!(corrector.mix(), 1.0);
        assert!(
            choice.val_error < 0.5 * choice.uncorrected_error,
            "{choice:?}"
        );
        assert_eq!(choice.grid.len(), 6);
    }

    #[test]
    fn selection_picks_no_correction_when_the_model_is_wrong() {
        let system = LinearSystem::example();
        let data = pairs(&system, 40, 3);
        // A model that believes the action has the opposite effect.
        let wrong = system
            .source
            .shifted_by(
                -2.0,
                &DMatrix::from_fn(4, 7, |i, j| {
                    if (4..6).contains(&j) {
                        system.source.matrix()[(i, j)]
                    } else {
                        0.0
                    }
                }),
            )
            .unwrap();
        let (_, choice) = select_ridge_mix(
            &system.source,
            &wrong,
            2,
            &data,
            &[1e-6],
            &[0.0, 0.5, 1.0],
            &mut |pair, action| Ok(system.shifted.predict(&pair.z, action)),
        )
        .unwrap();
        assert_eq!(choice.mix, 0.0);
    }

    /// A lagged plant, as the arm drive is: a position that integrates a velocity, which
    /// relaxes toward the command at a rate set by the damping. The shift is a sagging,
    /// more damped drive (a setpoint gain, a pull toward zero and a slower relaxation), so
    /// its effect depends on the velocity. With the velocity in the state (revision 5's `z`)
    /// the affine class recovers the shifted plant exactly and the correction removes most
    /// of the one-step mismatch; on the position alone the same class cannot see what the
    /// shift does, and its correction leaves several times more.
    #[test]
    fn with_the_velocity_in_the_state_a_lagged_plant_is_recovered_and_corrected() {
        use rand::Rng;
        // Per axis: v' = ρ v + (1 − ρ) k (g u + s x), x' = x + h v'.
        let (h, k) = (0.05, 2.0);
        let step = |z: &[f64], u: &[f64], shifted: bool| -> Vec<f64> {
            let (rho, g, sag) = if shifted {
                (0.75, 0.9, -0.3)
            } else {
                (0.6, 1.0, 0.0)
            };
            let mut next = vec![0.0; 4];
            for i in 0..2 {
                let v = rho * z[2 + i] + (1.0 - rho) * k * (g * u[i] + sag * z[i]);
                next[2 + i] = v;
                next[i] = z[i] + h * v;
            }
            next
        };
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let pairs: Vec<TransitionPair> = (0..80)
            .map(|i| {
                let z: Vec<f64> = (0..4).map(|_| rng.random_range(-1.0..1.0)).collect();
                let action: Vec<f64> = (0..2).map(|_| rng.random_range(-1.0..1.0)).collect();
                TransitionPair {
                    state: i,
                    z_next_source: step(&z, &action, false),
                    z_next_shifted: step(&z, &action, true),
                    z,
                    action,
                }
            })
            .collect();
        let source = DynamicsModel::fit_source(&pairs, 1e-12).unwrap();
        let shifted = DynamicsModel::fit_shifted(&pairs, 1e-12).unwrap();
        let (z, a) = (vec![0.3, -0.2, 0.8, -0.6], vec![0.5, -0.7]);
        for (m, truth) in shifted.predict(&z, &a).iter().zip(step(&z, &a, true)) {
            assert!((m - truth).abs() < 1e-9, "the shifted plant is recovered");
        }
        let full = ActionCorrector::new(source, shifted, 0.0, 1.0).unwrap();
        let want = step(&z, &a, false);
        let mismatch = |u: &[f64]| -> f64 {
            let got = step(&z, u, true);
            (0..4)
                .map(|i| (got[i] - want[i]).powi(2))
                .sum::<f64>()
                .sqrt()
        };
        let (none, corrected) = (mismatch(&a), mismatch(&full.correct(&z, &a)));
        assert!(corrected < 0.1 * none, "{corrected} vs {none} uncorrected");

        let positions: Vec<TransitionPair> = pairs
            .iter()
            .map(|p| TransitionPair {
                state: p.state,
                z: p.z[..2].to_vec(),
                action: p.action.clone(),
                z_next_source: p.z_next_source[..2].to_vec(),
                z_next_shifted: p.z_next_shifted[..2].to_vec(),
            })
            .collect();
        let blind = ActionCorrector::new(
            DynamicsModel::fit_source(&positions, 1e-12).unwrap(),
            DynamicsModel::fit_shifted(&positions, 1e-12).unwrap(),
            0.0,
            1.0,
        )
        .unwrap();
        let blind_fixed = blind.correct(&z[..2], &a);
        assert!(
            mismatch(&blind_fixed) > 3.0 * corrected,
            "{} vs {corrected}",
            mismatch(&blind_fixed)
        );
    }

    #[test]
    fn bad_inputs_are_refused() {
        let system = LinearSystem::example();
        let data = pairs(&system, 3, 4);
        assert!(matches!(
            DynamicsModel::fit_source(&data, 0.0),
            Err(CsaError::SingularSystem { .. })
        ));
        assert!(matches!(
            DynamicsModel::fit_source(&[], 1.0),
            Err(CsaError::NotEnoughData { .. })
        ));
        assert!(matches!(
            DynamicsModel::fit_source(&data, -1.0),
            Err(CsaError::InvalidArgument { .. })
        ));
        assert!(matches!(
            ActionCorrector::new(system.source.clone(), system.shifted.clone(), 0.0, f64::NAN),
            Err(CsaError::InvalidArgument { .. })
        ));
        assert!(matches!(
            select_ridge_mix(
                &system.source,
                &system.shifted,
                2,
                &data,
                &[],
                &[1.0],
                &mut |_, _| Ok(vec![])
            ),
            Err(CsaError::InvalidArgument { .. })
        ));
    }
}
