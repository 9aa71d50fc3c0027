//! Protocol-level identification: draw exact-reset probes, fit the single-factor operators,
//! the oracle, and few-shot coordinates.
//!
//! Every entry point that fits or tunes a CSA operator takes a [`TrainMask`], so the
//! held-out mixes cannot reach them. The oracle and the few-shot estimate are the two
//! disclosed exceptions: the oracle is an upper bound fitted on the mix, and few-shot
//! estimation probes the deployment it will correct, without being told its mask.

use nalgebra::{DMatrix, DVector};
use rand::RngCore;
use serde::{Deserialize, Serialize};

use crate::algebra::{Coords, ObsParams, Params};
use crate::arms::{OracleFit, SingleFits};
use crate::error::{CsaError, Result};
use crate::ident::appearance::Appearance;
use crate::ident::delay::{CommandSequence, DelayEstimate, estimate_delay};
use crate::ident::dynamics::{DynamicsModel, RidgeMixChoice, TransitionPair, select_ridge_mix};
use crate::ident::pixel::{PhaseCorrelation, estimate_point_translation, estimate_translation};
use crate::ident::policy::{DEFAULT_CONDITION_LIMIT, PolicyRemap};
use crate::image::Image;
use crate::mask::{Factor, Mask, TrainMask};
use crate::probe::{DeployedProbe, Deployment, ObsPair, ProbeSource};

/// Probe counts and fit settings, one value per protocol config (serde, so it can live in
/// a protocol's TOML; missing keys take the defaults).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct IdentifyConfig {
    /// Observation probes (image or pixel pairs), spread over the probe states.
    pub n_obs_probes: usize,
    /// Open-loop command sequences for the policy remap and the delay.
    pub n_command_sequences: usize,
    /// Steps per command sequence; must exceed `max_delay` by at least the arm dimension.
    pub sequence_len: usize,
    /// Longest delay considered.
    pub max_delay: usize,
    /// Transition pairs for the dynamics models (train plus validation).
    pub n_transition_probes: usize,
    /// Fraction of transition pairs held out to select `(ridge, mix)`.
    pub val_fraction: f64,
    /// Ridge of the model fit itself (small: it only keeps the Gram matrix definite).
    pub model_ridge: f64,
    /// Candidate ridges of the action solve.
    pub ridges: Vec<f64>,
    /// Candidate mixes, smallest first (ties go to doing less).
    pub mixes: Vec<f64>,
    pub condition_limit: f64,
    pub phase: PhaseCorrelation,
    /// Fit appearance gain/offset on image probes (else translation only).
    pub fit_appearance: bool,
    /// Transition probes for few-shot coordinate estimation.
    pub n_fewshot_transitions: usize,
    /// Observation probes for few-shot coordinate estimation.
    pub n_fewshot_obs: usize,
}

impl Default for IdentifyConfig {
    fn default() -> Self {
        IdentifyConfig {
            n_obs_probes: 4,
            n_command_sequences: 8,
            sequence_len: 12,
            max_delay: 4,
            n_transition_probes: 96,
            val_fraction: 0.25,
            model_ridge: 1e-6,
            ridges: vec![1e-4, 1e-2, 1.0],
            mixes: vec![0.0, 0.25, 0.5, 0.75, 1.0],
            condition_limit: DEFAULT_CONDITION_LIMIT,
            phase: PhaseCorrelation::default(),
            fit_appearance: true,
            n_fewshot_transitions: 8,
            n_fewshot_obs: 1,
        }
    }
}

/// Translation and appearance from one observation pair (images are aligned before the
/// appearance fit, and a margin as wide as the shift is skipped).
pub fn fit_observation(pair: &ObsPair, config: &IdentifyConfig) -> Result<ObsParams> {
    match pair {
        ObsPair::Pixels { source, shifted } => Ok(ObsParams {
            translation: estimate_point_translation(source, shifted)?,
            appearance: Appearance::identity(0),
        }),
        ObsPair::Images { source, shifted } => fit_image_pair(source, shifted, config),
    }
}

fn fit_image_pair(source: &Image, shifted: &Image, config: &IdentifyConfig) -> Result<ObsParams> {
    let t = estimate_translation(source, shifted, &config.phase)?;
    let appearance = if config.fit_appearance {
        // Integer alignment copies pixels exactly; resampling the sub-pixel remainder would
        // blur one image and bias the gain, so the remainder is left to a moment fit.
        let (ix, iy) = (t.dx.round(), t.dy.round());
        let aligned = shifted.translated(-ix, -iy);
        let margin = ix.abs().max(iy.abs()) as usize + 1;
        if (t.dx - ix).abs() < 1e-3 && (t.dy - iy).abs() < 1e-3 {
            Appearance::fit(source, &aligned, margin)?
        } else {
            Appearance::fit_moments(source, &aligned, margin)?
        }
    } else {
        Appearance::identity(0)
    };
    Ok(ObsParams {
        translation: [t.dx, t.dy],
        appearance,
    })
}

/// Spreads `n` probes over the probe states deterministically.
fn probe_states(n_states: usize, n: usize) -> Result<Vec<usize>> {
    if n_states == 0 {
        return Err(CsaError::NotEnoughData {
            what: "probe states".into(),
            needed: 1,
            found: 0,
        });
    }
    Ok((0..n).map(|i| i * n_states / n.max(1) % n_states).collect())
}

fn observe(probe: &mut dyn DeployedProbe, config: &IdentifyConfig, n: usize) -> Result<ObsParams> {
    let states = probe_states(probe.n_states(), n.max(1))?;
    let fits = states
        .iter()
        .map(|&s| {
            probe
                .observe_pair(s)
                .and_then(|pair| fit_observation(&pair, config))
        })
        .collect::<Result<Vec<_>>>()?;
    // Averaging probe fits is the least-squares estimate of a constant shift.
    let k = fits.len() as f64;
    let mut mean = fits[0].clone();
    mean.translation = [0, 1].map(|i| fits.iter().map(|f| f.translation[i]).sum::<f64>() / k);
    for c in 0..mean.appearance.channels() {
        mean.appearance.gain[c] = fits.iter().map(|f| f.appearance.gain[c]).sum::<f64>() / k;
        mean.appearance.offset[c] = fits.iter().map(|f| f.appearance.offset[c]).sum::<f64>() / k;
    }
    Ok(mean)
}

/// Policy remap and delay from open-loop command sequences.
fn interface(
    probe: &mut dyn DeployedProbe,
    config: &IdentifyConfig,
    rng: &mut dyn RngCore,
) -> Result<(PolicyRemap, DelayEstimate)> {
    let states = probe_states(probe.n_states(), config.n_command_sequences)?;
    let mut sequences = Vec::with_capacity(states.len());
    for &s in &states {
        let commanded: Vec<Vec<f64>> = (0..config.sequence_len)
            .map(|_| probe.probe_action(s, rng))
            .collect();
        let executed = probe.execute_sequence(s, &commanded)?;
        sequences.push(CommandSequence {
            commanded,
            executed,
        });
    }
    let dim = probe.arm_dim();
    let delay = estimate_delay(&sequences, dim, config.max_delay)?;
    let (mut commanded, mut executed) = (Vec::new(), Vec::new());
    for seq in &sequences {
        for t in delay.delay..seq.commanded.len() {
            commanded.push(seq.commanded[t - delay.delay].clone());
            executed.push(seq.executed[t].clone());
        }
    }
    Ok((PolicyRemap::fit(&commanded, &executed, dim)?, delay))
}

fn transitions(
    probe: &mut dyn DeployedProbe,
    n: usize,
    rng: &mut dyn RngCore,
) -> Result<Vec<TransitionPair>> {
    let states = probe_states(probe.n_states(), n)?;
    states
        .iter()
        .map(|&s| {
            let action = probe.probe_action(s, rng);
            probe.step_pair(s, &action)
        })
        .collect()
}

/// Source and shifted models with `(ridge, mix)` selected on held-out pairs. `to_command`
/// maps a corrected action to the command that realizes it (identity except for the
/// oracle, whose deployment also remaps commands).
fn dynamics(
    probe: &mut dyn DeployedProbe,
    pairs: Vec<TransitionPair>,
    config: &IdentifyConfig,
    to_command: &dyn Fn(&[f64]) -> Vec<f64>,
) -> Result<(DynamicsModel, DynamicsModel, RidgeMixChoice)> {
    let n_val = ((pairs.len() as f64) * config.val_fraction).round() as usize;
    if n_val == 0 || n_val >= pairs.len() {
        return Err(CsaError::InvalidArgument {
            name: "val_fraction".into(),
            reason: format!(
                "{} of {} transition probes leaves an empty train or validation split",
                config.val_fraction,
                pairs.len()
            ),
        });
    }
    // Interleaved split, so both halves cover the probe states.
    let stride = pairs.len() / n_val;
    let (mut train, mut val) = (Vec::new(), Vec::new());
    for (i, p) in pairs.into_iter().enumerate() {
        if i % stride == stride - 1 && val.len() < n_val {
            val.push(p);
        } else {
            train.push(p);
        }
    }
    let source = DynamicsModel::fit_source(&train, config.model_ridge)?;
    let shifted = DynamicsModel::fit_shifted(&train, config.model_ridge)?;
    let (_, choice) = select_ridge_mix(
        &source,
        &shifted,
        &val,
        &config.ridges,
        &config.mixes,
        &mut |pair, action| {
            Ok(probe
                .step_pair(pair.state, &to_command(action))?
                .z_next_shifted)
        },
    )?;
    Ok((source, shifted, choice))
}

/// Observation parameters from a training mask's probes.
pub fn identify_observation<P: ProbeSource>(
    probe: &mut P,
    mask: TrainMask,
    config: &IdentifyConfig,
) -> Result<ObsParams> {
    observe(
        &mut Deployment::new(probe, mask.mask()),
        config,
        config.n_obs_probes,
    )
}

/// Policy remap (and the delay, which should be 0 here) from a training mask's probes.
pub fn identify_policy<P: ProbeSource>(
    probe: &mut P,
    mask: TrainMask,
    config: &IdentifyConfig,
    rng: &mut dyn RngCore,
) -> Result<(PolicyRemap, DelayEstimate)> {
    interface(&mut Deployment::new(probe, mask.mask()), config, rng)
}

/// The dynamics single: source and shifted models, the `(ridge, mix)` choice, and the delay.
#[derive(Debug, Clone, PartialEq)]
pub struct DynamicsFit {
    pub source: DynamicsModel,
    pub shifted: DynamicsModel,
    pub choice: RidgeMixChoice,
    pub delay: DelayEstimate,
}

/// Dynamics models from a training mask's probes.
pub fn identify_dynamics<P: ProbeSource>(
    probe: &mut P,
    mask: TrainMask,
    config: &IdentifyConfig,
    rng: &mut dyn RngCore,
) -> Result<DynamicsFit> {
    let mut deployed = Deployment::new(probe, mask.mask());
    let (_, delay) = interface(&mut deployed, config, rng)?;
    let pairs = transitions(&mut deployed, config.n_transition_probes, rng)?;
    let (source, shifted, choice) = dynamics(&mut deployed, pairs, config, &|a| a.to_vec())?;
    Ok(DynamicsFit {
        source,
        shifted,
        choice,
        delay,
    })
}

/// Fits all three single-factor operators and their generators.
///
/// Probes are drawn in a fixed order (obs, policy, dynamics) from `rng`, so a seed fixes
/// the result.
pub fn identify_singles<P: ProbeSource>(
    probe: &mut P,
    config: &IdentifyConfig,
    rng: &mut dyn RngCore,
) -> Result<SingleFits> {
    let obs = identify_observation(probe, TrainMask::single(Factor::Obs), config)?;
    let (policy, _) = identify_policy(probe, TrainMask::single(Factor::Policy), config, rng)?;
    let dynamics = identify_dynamics(probe, TrainMask::single(Factor::Dynamics), config, rng)?;
    let source = Params::source(obs.appearance.channels(), policy.dim(), dynamics.source);
    let generators = crate::algebra::Generators::new(source, obs, policy, dynamics.shifted)?;
    Ok(SingleFits {
        generators,
        dynamics_choice: dynamics.choice,
        delay: dynamics.delay,
        condition_limit: config.condition_limit,
    })
}

/// Fits the consistency mix (obs∘policy) directly, for [`crate::algebra::Generators::consistency`].
pub fn identify_train_mix<P: ProbeSource>(
    probe: &mut P,
    mask: TrainMask,
    fits: &SingleFits,
    config: &IdentifyConfig,
    rng: &mut dyn RngCore,
) -> Result<Params> {
    let mut deployed = Deployment::new(probe, mask.mask());
    let source = fits.generators.source().clone();
    let obs = if mask.mask().obs {
        observe(&mut deployed, config, config.n_obs_probes)?
    } else {
        source.obs.clone()
    };
    let policy = if mask.mask().policy {
        interface(&mut deployed, config, rng)?.0
    } else {
        source.policy.clone()
    };
    Ok(Params {
        obs,
        policy,
        ..source
    })
}

/// The oracle: every inverse fitted on the mixed deployment itself (an upper bound, not a
/// CSA arm). The dynamics model is fitted on the executed actions, so it models physics
/// only and composes with the fitted policy inverse.
pub fn identify_oracle(
    deployed: &mut dyn DeployedProbe,
    source_dynamics: &DynamicsModel,
    config: &IdentifyConfig,
    rng: &mut dyn RngCore,
) -> Result<OracleFit> {
    let obs = observe(deployed, config, config.n_obs_probes)?;
    let (policy, delay) = interface(deployed, config, rng)?;
    let inverse = policy.inverse(config.condition_limit)?;
    let mut pairs = transitions(deployed, config.n_transition_probes, rng)?;
    for p in &mut pairs {
        p.action = policy.apply(&p.action);
    }
    // Validation steps must send the command that executes the corrected action.
    let (_, shifted, choice) = dynamics(deployed, pairs, config, &|a| inverse.apply(a))?;
    Ok(OracleFit {
        params: Params {
            obs,
            policy,
            dynamics: shifted,
        },
        source_dynamics: source_dynamics.clone(),
        dynamics_choice: choice,
        delay,
        condition_limit: config.condition_limit,
    })
}

/// Few-shot coordinates and how well they explain the probes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FewShotEstimate {
    pub theta: Coords,
    /// `‖y − X θ‖ / ‖y‖` over all probe features.
    pub relative_residual: f64,
}

/// Estimates `θ̂` from a handful of probes of a deployment whose mask is not given: least
/// squares of the observed deviations from source on what the generators predict.
///
/// Observation rows: the observation parameters fitted on the pair, minus source, against
/// `θ_obs G_obs`. Transition rows: `z'_shift − z'_source` against the model of the deployed
/// chain, `(M_source + θ_dyn G_dyn) [z; g_θ(a); 1] − M_source [z; a; 1]` with
/// `g_θ(a) = a + θ_pol ((Â a + b̂) − a)`. That model is bilinear in `(θ_pol, θ_dyn)`,
/// because a remapped command is executed by the shifted dynamics; it is solved by
/// Gauss–Newton from `θ = 0`, whose first step is the purely additive estimate. Each row
/// block is weighted so pixels and state units count alike.
pub fn estimate_coordinates(
    deployed: &mut dyn DeployedProbe,
    fits: &SingleFits,
    config: &IdentifyConfig,
    rng: &mut dyn RngCore,
) -> Result<FewShotEstimate> {
    let generators = &fits.generators;
    let layout = generators.layout();
    let source = generators.source();

    // Observation block: linear in θ_obs.
    let mut obs_rows: Vec<(f64, f64)> = Vec::new();
    if config.n_fewshot_obs > 0 {
        let obs = observe(deployed, config, config.n_fewshot_obs)?;
        let measured = Params {
            obs,
            ..source.clone()
        };
        if measured.layout() == layout {
            let range = layout.block(Factor::Obs);
            let g = &generators.generator(Factor::Obs).delta()[range.clone()];
            let m = &measured.to_flat()[range.clone()];
            let s0 = &source.to_flat()[range];
            obs_rows = g
                .iter()
                .zip(m.iter().zip(s0))
                .map(|(gi, (mi, si))| (*gi, mi - si))
                .collect();
        }
    }
    let obs_weight = weight(obs_rows.iter().map(|(g, _)| *g));

    let pairs = transitions(deployed, config.n_fewshot_transitions, rng)?;
    let policy_single = generators.single(Factor::Policy).policy;
    let g_dyn = generators
        .single(Factor::Dynamics)
        .dynamics
        .generator_from(&source.dynamics)?;
    let pol_delta: Vec<DVector<f64>> = pairs
        .iter()
        .map(|p| {
            DVector::from_vec(policy_single.apply(&p.action))
                - DVector::from_column_slice(&p.action)
        })
        .collect();

    let mut theta = [0.0; 3];
    let mut trans_weight = None;
    let mut relative_residual = 0.0;
    for _ in 0..30 {
        let model = source.dynamics.shifted_by(theta[2], &g_dyn)?;
        let b_theta = model.action_block();
        let mut rows: Vec<([f64; 3], f64)> = Vec::new();
        for (p, delta) in pairs.iter().zip(&pol_delta) {
            let executed: Vec<f64> = p
                .action
                .iter()
                .zip(delta.iter())
                .map(|(a, d)| a + theta[1] * d)
                .collect();
            let predicted = model.predict(&p.z, &executed);
            let src = source.dynamics.predict(&p.z, &p.action);
            let d_pol = &b_theta * delta;
            let x = DVector::from_iterator(
                p.z.len() + executed.len() + 1,
                p.z.iter().chain(&executed).copied().chain([1.0]),
            );
            let d_dyn = &g_dyn * x;
            for i in 0..p.z.len() {
                let y = p.z_next_shifted[i] - p.z_next_source[i];
                rows.push(([0.0, d_pol[i], d_dyn[i]], y - (predicted[i] - src[i])));
            }
        }
        // Weights are fixed at the first iterate so the objective does not move.
        let w_t = *trans_weight
            .get_or_insert_with(|| weight(rows.iter().flat_map(|(j, _)| j.iter().copied())));
        let mut jtj = DMatrix::<f64>::zeros(3, 3);
        let mut jtr = DVector::<f64>::zeros(3);
        let (mut res, mut norm) = (0.0, 0.0);
        let obs_iter = obs_rows.iter().map(|(g, y)| {
            (
                [*g * obs_weight, 0.0, 0.0],
                (y - theta[0] * g) * obs_weight,
                y * obs_weight,
            )
        });
        let trans_iter = rows
            .iter()
            .zip(pairs.iter().flat_map(|p| {
                p.z_next_shifted
                    .iter()
                    .zip(&p.z_next_source)
                    .map(|(a, b)| a - b)
                    .collect::<Vec<_>>()
            }))
            .map(|((j, r), y)| (j.map(|v| v * w_t), r * w_t, y * w_t));
        for (j, r, y) in obs_iter.chain(trans_iter) {
            res += r * r;
            norm += y * y;
            for i in 0..3 {
                jtr[i] += j[i] * r;
                for k in 0..3 {
                    jtj[(i, k)] += j[i] * j[k];
                }
            }
        }
        relative_residual = if norm > 0.0 { (res / norm).sqrt() } else { 0.0 };
        // A generator that never shows in the probes (a zero factor) gets θ = 0.
        let trace = jtj.trace().max(1e-300);
        for i in 0..3 {
            jtj[(i, i)] += 1e-9 * trace;
        }
        let step = jtj
            .cholesky()
            .ok_or_else(|| CsaError::SingularSystem {
                what: "few-shot coordinates".into(),
            })?
            .solve(&jtr);
        for i in 0..3 {
            theta[i] += step[i];
        }
        if step.amax() < 1e-12 {
            break;
        }
    }
    Ok(FewShotEstimate {
        theta: Coords(theta),
        relative_residual,
    })
}

/// `1 / ‖column entries‖` of a row block, 1 for an empty or zero block.
fn weight(entries: impl Iterator<Item = f64>) -> f64 {
    let norm = entries.map(|v| v * v).sum::<f64>().sqrt();
    if norm > 0.0 { 1.0 / norm } else { 1.0 }
}

/// Convenience: few-shot coordinates on `probe` deployed with `mask`, the mask hidden from
/// the estimator behind [`Deployment`].
pub fn estimate_coordinates_on<P: ProbeSource>(
    probe: &mut P,
    mask: Mask,
    fits: &SingleFits,
    config: &IdentifyConfig,
    rng: &mut dyn RngCore,
) -> Result<FewShotEstimate> {
    estimate_coordinates(&mut Deployment::new(probe, mask), fits, config, rng)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn config_reads_partial_toml_and_rejects_unknown_keys() {
        let config: IdentifyConfig =
            toml::from_str("n_transition_probes = 32\n[phase]\nupsample = 10\n").unwrap();
        assert_eq!(config.n_transition_probes, 32);
        assert_eq!(config.phase.upsample, 10);
        assert_eq!(config.mixes, IdentifyConfig::default().mixes);
        let err = toml::from_str::<IdentifyConfig>("n_probes = 3\n").unwrap_err();
        assert!(err.to_string().contains("n_probes"), "{err}");
    }

    #[test]
    fn an_empty_validation_split_is_refused() {
        let mut world = crate::synthetic::ReachWorld::new(
            crate::spec::ResolvedSpec {
                observation: None,
                policy: None,
                dynamics: None,
            },
            crate::synthetic::ObsMode::Pixels,
            0,
        );
        let config = IdentifyConfig {
            val_fraction: 0.0,
            ..Default::default()
        };
        let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(0);
        let err = identify_dynamics(
            &mut world,
            TrainMask::single(Factor::Dynamics),
            &config,
            &mut rng,
        )
        .unwrap_err();
        assert!(
            matches!(err, CsaError::InvalidArgument { ref name, .. } if name == "val_fraction"),
            "{err:?}"
        );
    }
}
