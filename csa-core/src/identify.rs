//! Protocol-level identification: draw exact-reset probes, fit the single-factor operators,
//! the oracle, and few-shot coordinates.
//!
//! Every entry point that fits or tunes a CSA operator takes a [`TrainMask`], so the
//! held-out mixes cannot reach them. The oracle and the few-shot estimate are the two
//! disclosed exceptions: the oracle is an upper bound fitted on the mix, and few-shot
//! estimation probes the deployment it will correct, without being told its mask.

use crate::profile::span;
use nalgebra::DVector;
use rand::RngCore;
use serde::{Deserialize, Serialize};

use crate::algebra::{Coords, ObsParams, Params};
use crate::arms::{OracleFit, SingleFits};
use crate::error::{CsaError, Result};
use crate::ident::actuator::AxisCurves;
use crate::ident::appearance::Appearance;
use crate::ident::delay::{CommandSequence, DelayEstimate, estimate_delay};
use crate::ident::dynamics::{DynamicsModel, RidgeMixChoice, TransitionPair, select_ridge_mix};
use crate::ident::pixel::{PhaseCorrelation, estimate_point_translation, estimate_translation};
use crate::ident::policy::{DEFAULT_CONDITION_LIMIT, InterfaceFit, PolicyRemap};
use crate::image::Image;
use crate::mask::{Factor, Mask, TrainMask};
use crate::probe::{DeployedProbe, Deployment, DynamicsCoords, ObsPair, ProbeSource};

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
    /// Open-loop command sequences for few-shot coordinate estimation.
    pub n_fewshot_sequences: usize,
    /// The policy operator's class: 0 is the paper's affine remap alone; `K` ≥ 2 adds a
    /// monotone curve per arm entry at `K` knots on `[-1, 1]` after it
    /// ([`crate::ident::actuator::AxisCurves`]), which an actuator deadzone or saturation
    /// needs. Fitted on the same command probes, in singles, few-shot and oracle alike.
    #[serde(skip_serializing_if = "is_zero")]
    pub actuator_knots: usize,
}

fn is_zero(n: &usize) -> bool {
    *n == 0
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
            ridges: vec![1e-8, 1e-6, 1e-4, 1e-2, 1.0],
            mixes: vec![0.0, 0.25, 0.5, 0.75, 1.0],
            condition_limit: DEFAULT_CONDITION_LIMIT,
            phase: PhaseCorrelation::default(),
            fit_appearance: true,
            n_fewshot_transitions: 8,
            n_fewshot_obs: 1,
            n_fewshot_sequences: 1,
            actuator_knots: 0,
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
    let _span = span("observation probes and fit");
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

/// Policy remap (with the actuator class, its curves) and delay from open-loop command
/// sequences. The curves are fitted on the executed entries against the remap's output,
/// after the remap itself, so the linear class's remap is the same with or without them.
fn interface(
    probe: &mut dyn DeployedProbe,
    config: &IdentifyConfig,
    rng: &mut dyn RngCore,
) -> Result<(InterfaceFit, DelayEstimate)> {
    let _span = span("command-sequence probes and remap fit");
    let states = probe_states(probe.n_states(), config.n_command_sequences)?;
    let mut sequences = Vec::with_capacity(states.len());
    for &s in &states {
        let commanded: Vec<Vec<f64>> = (0..config.sequence_len)
            .map(|_| probe.command_probe(s, rng))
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
    let remap = PolicyRemap::fit(&commanded, &executed, dim)?;
    let curves = if config.actuator_knots > 0 {
        let inputs: Vec<Vec<f64>> = commanded.iter().map(|u| remap.apply(u)).collect();
        AxisCurves::fit(&inputs, &executed, dim, config.actuator_knots)?
    } else {
        AxisCurves::none()
    };
    Ok((InterfaceFit { remap, curves }, delay))
}

/// `n` transition pairs spread over the probe states: a probe action `a` in the source and
/// `to_command(a)` in the deployment (the identity, or a measured remap's inverse that
/// cancels that remap so the pair shows the rest), aligned by the measured delay `lag`
/// (the command is sent `lag` steps ahead, so the pair's step executes it).
fn transitions(
    probe: &mut dyn DeployedProbe,
    n: usize,
    rng: &mut dyn RngCore,
    to_command: &dyn Fn(&[f64]) -> Vec<f64>,
    lag: usize,
) -> Result<Vec<TransitionPair>> {
    let _span = span("transition probes");
    let states = probe_states(probe.n_states(), n)?;
    states
        .iter()
        .map(|&s| {
            let action = probe.probe_action(s, rng);
            probe.step_pair_commanded(s, &action, &to_command(&action), lag)
        })
        .collect()
}

/// Source and shifted models with `(ridge, mix)` selected on held-out pairs. `to_command`
/// maps a corrected action to the command that realizes it (identity except for the
/// oracle, whose deployment also remaps commands); `lag` is the pairs' delay alignment.
fn dynamics(
    probe: &mut dyn DeployedProbe,
    pairs: Vec<TransitionPair>,
    config: &IdentifyConfig,
    to_command: &dyn Fn(&[f64]) -> Vec<f64>,
    lag: usize,
) -> Result<(DynamicsModel, DynamicsModel, RidgeMixChoice)> {
    let _span = span("dynamics models and (ridge, mix) selection");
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
        probe.corrected_dim(),
        &val,
        &config.ridges,
        &config.mixes,
        &mut |pair, action| {
            // The corrected action is in the pairs' coordinates; the deployment is sent the
            // command that realizes it.
            let command = probe.chart().command_of(&pair.z, action);
            probe.step_shifted(pair.state, &to_command(&command), lag)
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
) -> Result<(InterfaceFit, DelayEstimate)> {
    interface(&mut Deployment::new(probe, mask.mask()), config, rng)
}

/// The dynamics single: source and shifted models, the `(ridge, mix)` choice, the delay,
/// and with a delay, the lead's model.
#[derive(Debug, Clone, PartialEq)]
pub struct DynamicsFit {
    pub source: DynamicsModel,
    pub shifted: DynamicsModel,
    pub choice: RidgeMixChoice,
    pub delay: DelayEstimate,
    /// The model a delay lead predicts with ([`lead_model`]); `None` without a delay.
    pub lead_model: Option<DynamicsModel>,
}

/// The source model a delay lead predicts with: fitted on the source's response to the
/// source controller's own action ([`ProbeSource::nominal_action`]) at every probe state,
/// together with the source halves of the single's `probed` transitions.
///
/// A residual correction subtracts two models fitted on the same noisy probes, so their
/// shared errors cancel; a lead predicts with one model alone, so it is fitted mostly where
/// it will be used, on the controller's own actions, which a delay-led controller keeps
/// sending; the probed transitions vary the action where the controller's own would be a
/// function of the state. Its ridge is [`LEAD_RIDGE`], not the configs' `model_ridge`.
pub fn lead_model(
    probe: &mut dyn DeployedProbe,
    probed: &[TransitionPair],
) -> Result<DynamicsModel> {
    let mut pairs = (0..probe.n_states())
        .map(|s| {
            let action = probe.nominal_action(s);
            probe.step_pair(s, &action)
        })
        .collect::<Result<Vec<_>>>()?;
    pairs.extend_from_slice(probed);
    DynamicsModel::fit_source(&pairs, LEAD_RIDGE)
}

/// The lead model's ridge: only enough to keep the Gram matrix definite. The ridge is on
/// unscaled features, and the velocity entries of `z` are millimetres per step, so a firmer
/// one shrinks exactly the coefficients a prediction needs: on StackCube seed 4
/// (`eval/examples/delay_lead.rs`), the lead model's one-step TCP error along source
/// episodes is 2.8 mm of 9.0 mm moved at 1e-6 and 5.0 mm at the residual configs' 1e-2, and
/// the delay single's own inverse 4 / 4 against 2 / 4.
pub const LEAD_RIDGE: f64 = 1e-6;

/// A delay lead rolls the perceived `z` forward through the commands in flight with a source
/// model of commands; in the drive's coordinates the pairs' actions are the drive's, so no
/// lead model can be fitted from them.
fn no_lead_in_drive_coordinates(probe: &dyn DeployedProbe, lag: usize) -> Result<()> {
    if lag > 0 && probe.dynamics_coords() == DynamicsCoords::Drive {
        return Err(CsaError::InvalidArgument {
            name: "delay".into(),
            reason: format!(
                "a delay of {lag} steps was measured, and a delay lead needs the dynamics in \
                 command coordinates, not the drive's"
            ),
        });
    }
    Ok(())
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
    // With a delay, each transition is probed where its command executes.
    let lag = delay.delay;
    no_lead_in_drive_coordinates(&deployed, lag)?;
    let pairs = transitions(
        &mut deployed,
        config.n_transition_probes,
        rng,
        &|a| a.to_vec(),
        lag,
    )?;
    let lead_model = if lag > 0 {
        Some(lead_model(&mut deployed, &pairs)?)
    } else {
        None
    };
    let (source, shifted, choice) = dynamics(&mut deployed, pairs, config, &|a| a.to_vec(), lag)?;
    Ok(DynamicsFit {
        source,
        shifted,
        choice,
        delay,
        lead_model,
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
    single_fits(probe, config, obs, policy, dynamics)
}

/// [`identify_singles`] with one random stream per single's fit, so the draws one fit makes
/// never move another's (the observation fit draws nothing). The dynamics single's fit is
/// whatever `dynamics` returns for the probes: [`identify_dynamics`] on its own stream, or a
/// caller's earlier result for the same inputs.
pub fn identify_singles_per_stream<P: ProbeSource>(
    probe: &mut P,
    config: &IdentifyConfig,
    policy_rng: &mut dyn RngCore,
    dynamics: impl FnOnce(&mut P) -> Result<DynamicsFit>,
) -> Result<SingleFits> {
    let obs = identify_observation(probe, TrainMask::single(Factor::Obs), config)?;
    let (policy, _) =
        identify_policy(probe, TrainMask::single(Factor::Policy), config, policy_rng)?;
    let dynamics = dynamics(probe)?;
    single_fits(probe, config, obs, policy, dynamics)
}

fn single_fits<P: ProbeSource>(
    probe: &P,
    config: &IdentifyConfig,
    obs: ObsParams,
    policy: InterfaceFit,
    dynamics: DynamicsFit,
) -> Result<SingleFits> {
    let source = Params::source(
        obs.appearance.channels(),
        policy.remap.dim(),
        policy.curves.knots(),
        dynamics.source,
    );
    let generators = crate::algebra::Generators::new(source, obs, policy, dynamics.shifted)?;
    Ok(SingleFits {
        generators,
        dynamics_choice: dynamics.choice,
        delay: dynamics.delay,
        lead_model: dynamics.lead_model,
        corrected_dim: probe.corrected_dim(),
        condition_limit: config.condition_limit,
        coords: probe.dynamics_coords(),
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
        InterfaceFit {
            remap: source.policy.clone(),
            curves: source.actuator.clone(),
        }
    };
    Ok(Params {
        obs,
        policy: policy.remap,
        actuator: policy.curves,
        ..source
    })
}

/// The oracle: every inverse fitted on the mixed deployment itself (an upper bound, not a
/// CSA arm).
///
/// Its dynamics model lives in executed-action space, so it models physics only and
/// composes with the fitted policy inverse: each transition probe sends `ĝ⁻¹(a)` to the
/// deployment and `a` to the source, so the deployment executes about `a`, the same
/// actions the corrector will be asked about, and both halves of a pair answer the same
/// action. Its source model is fitted on the same pairs as its shifted one, as in the
/// dynamics single, so the errors the two models share cancel in the correction.
pub fn identify_oracle(
    deployed: &mut dyn DeployedProbe,
    config: &IdentifyConfig,
    rng: &mut dyn RngCore,
) -> Result<OracleFit> {
    let obs = observe(deployed, config, config.n_obs_probes)?;
    let (policy, delay) = interface(deployed, config, rng)?;
    let inverse = policy.inverse(config.condition_limit)?;
    let lag = delay.delay;
    no_lead_in_drive_coordinates(deployed, lag)?;
    let pairs = transitions(
        deployed,
        config.n_transition_probes,
        rng,
        &|a| inverse.apply(a),
        lag,
    )?;
    // Validation steps must send the command that executes the corrected action.
    let lead_model = if lag > 0 {
        Some(lead_model(deployed, &pairs)?)
    } else {
        None
    };
    let (source, shifted, choice) = dynamics(deployed, pairs, config, &|a| inverse.apply(a), lag)?;
    Ok(OracleFit {
        params: Params {
            obs,
            policy: policy.remap,
            actuator: policy.curves,
            dynamics: shifted,
        },
        source_dynamics: source,
        dynamics_choice: choice,
        delay,
        lead_model,
        corrected_dim: deployed.corrected_dim(),
        condition_limit: config.condition_limit,
        coords: deployed.dynamics_coords(),
    })
}

/// Few-shot coordinates and how well they explain the probes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FewShotEstimate {
    pub theta: Coords,
    /// `‖y − X θ‖ / ‖y‖` over all probe features, each block scaled by `1 / ‖its generator
    /// entries‖` so pixels, remap entries and state units count alike.
    pub relative_residual: f64,
}

/// Estimates `θ̂` from a handful of probes of a deployment whose mask is not given, one
/// coordinate per factor, each from its own probe channel by least squares of the measured
/// deviation from source on the factor's generator:
///
/// - `θ_obs`: the observation parameters fitted on `n_fewshot_obs` pairs, minus source,
///   against `G_obs`;
/// - `θ_pol`: the remap `ĝ` fitted on `n_fewshot_sequences` open-loop command sequences (the
///   readout of executed commands the policy single is fitted on), minus the identity,
///   against `G_pol`;
/// - `θ_dyn`: `n_fewshot_transitions` pairs that send `ĝ⁻¹(a)` to the deployment and `a` to
///   the source, so the measured remap is cancelled and `z'_shift − z'_source` shows the
///   dynamics alone, against `G_dyn [z; a; 1]`.
///
/// Cancelling `ĝ` is what keeps the coordinates apart: a remapped command excites the arm
/// where the affine model is least accurate, and that error would otherwise be read as a
/// dynamics shift. A channel with no probes gives its coordinate 0.
pub fn estimate_coordinates(
    deployed: &mut dyn DeployedProbe,
    fits: &SingleFits,
    config: &IdentifyConfig,
    rng: &mut dyn RngCore,
) -> Result<FewShotEstimate> {
    let generators = &fits.generators;
    let layout = generators.layout();
    let source = generators.source();
    if config.n_fewshot_transitions > 0 && config.n_fewshot_sequences == 0 {
        return Err(CsaError::InvalidArgument {
            name: "n_fewshot_sequences".into(),
            reason: "few-shot transitions need a command sequence to measure the remap they \
                     cancel; set it to at least 1"
                .into(),
        });
    }
    // `(generator entry, measured deviation)` rows, one block per factor.
    let block_rows = |measured: &Params, factor: Factor| -> Result<Vec<(f64, f64)>> {
        let found = measured.layout();
        if found != layout {
            return Err(CsaError::ShapeMismatch {
                what: format!("few-shot {} parameters", factor.short_name()),
                expected: layout.len(),
                found: found.len(),
            });
        }
        let range = layout.block(factor);
        let g = &generators.generator(factor).delta()[range.clone()];
        let m = &measured.to_flat()[range.clone()];
        let s0 = &source.to_flat()[range];
        Ok(g.iter()
            .zip(m.iter().zip(s0))
            .map(|(gi, (mi, si))| (*gi, mi - si))
            .collect())
    };

    let obs_rows = if config.n_fewshot_obs > 0 {
        let obs = observe(deployed, config, config.n_fewshot_obs)?;
        block_rows(
            &Params {
                obs,
                ..source.clone()
            },
            Factor::Obs,
        )?
    } else {
        Vec::new()
    };

    let mut cancel = None;
    // The delay the command probe measured aligns the transitions, as in the single's fit.
    let mut lag = 0;
    let pol_rows = if config.n_fewshot_sequences > 0 {
        let few = IdentifyConfig {
            n_command_sequences: config.n_fewshot_sequences,
            ..config.clone()
        };
        let (policy, delay) = interface(deployed, &few, rng)?;
        cancel = Some(policy.inverse(fits.condition_limit)?);
        lag = delay.delay;
        block_rows(
            &Params {
                policy: policy.remap,
                actuator: policy.curves,
                ..source.clone()
            },
            Factor::Policy,
        )?
    } else {
        Vec::new()
    };

    let g_dyn = generators
        .single(Factor::Dynamics)
        .dynamics
        .generator_from(&source.dynamics)?;
    let pairs = transitions(
        deployed,
        config.n_fewshot_transitions,
        rng,
        &|a| {
            cancel
                .as_ref()
                .map_or_else(|| a.to_vec(), |inv| inv.apply(a))
        },
        lag,
    )?;
    let mut dyn_rows = Vec::new();
    for p in &pairs {
        let x = DVector::from_iterator(
            p.z.len() + p.action.len() + 1,
            p.z.iter().chain(&p.action).copied().chain([1.0]),
        );
        let predicted = &g_dyn * x;
        for i in 0..p.z.len() {
            dyn_rows.push((predicted[i], p.z_next_shifted[i] - p.z_next_source[i]));
        }
    }

    // Each block's least-squares coordinate; the residual is over all blocks, each scaled
    // by its generator's norm so pixels, remap entries and state units count alike.
    let (mut res, mut norm) = (0.0, 0.0);
    let theta = [&obs_rows, &pol_rows, &dyn_rows].map(|rows| {
        let gg: f64 = rows.iter().map(|(g, _)| g * g).sum();
        let theta = if gg > 0.0 {
            rows.iter().map(|(g, y)| g * y).sum::<f64>() / gg
        } else {
            0.0
        };
        let w = weight(rows.iter().map(|(g, _)| *g));
        for (g, y) in rows.iter() {
            res += ((y - theta * g) * w).powi(2);
            norm += (y * w).powi(2);
        }
        theta
    });
    Ok(FewShotEstimate {
        theta: Coords(theta),
        relative_residual: if norm > 0.0 { (res / norm).sqrt() } else { 0.0 },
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
                actuator: None,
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
