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

use crate::algebra::{Coords, ObsParams, Params, SingleBlock};
use crate::arms::{OracleFit, SingleFits, dynamics_command};
use crate::error::{CsaError, Result};
use crate::ident::actuator::AxisCurves;
use crate::ident::appearance::Appearance;
use crate::ident::delay::{CommandSequence, DelayEstimate, estimate_delay};
pub use crate::ident::dynamics::LeadModel;
use crate::ident::dynamics::{
    ActionCorrector, DynamicsModel, RidgeMixChoice, TransitionPair, select_ridge_mix,
};
use crate::ident::frame::{self, Frame};
use crate::ident::pixel::{PhaseCorrelation, estimate_point_translation, estimate_translation};
use crate::ident::policy::{DEFAULT_CONDITION_LIMIT, InterfaceFit, PolicyRemap};
use crate::ident::view::{Rigid, ViewParams, ViewPoint, fit_view};
use crate::image::Image;
use crate::mask::{Factor, Mask, Module, TrainMask};
use crate::probe::{
    DeployedProbe, Deployment, DynamicsChart, DynamicsCoords, ObsPair, ProbeSource,
};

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
    /// The observation operator's class: `false` is the paper's pixel translation alone;
    /// `true` adds a rigid motion of the perceived points after it
    /// ([`crate::ident::view`]), which a moved camera (`observation.extrinsic`) needs.
    /// Fitted on the same observation probes, in singles, few-shot and oracle alike.
    #[serde(skip_serializing_if = "is_false")]
    pub camera_motion: bool,
    /// The frame class of the policy operator: `false` is the paper's (commands read in one
    /// frame); `true` adds a weight on the frame the interface's output is read in, the
    /// TCP's at the state each command is sent in ([`crate::ident::frame`]), which a
    /// deployment that reads commands in the TCP's frame (`policy.frame`) needs. Fitted on
    /// the same command probes, in singles, few-shot and oracle alike.
    #[serde(skip_serializing_if = "is_false")]
    pub command_frame: bool,
    /// The delay lead's form: `false` rolls a one-step source model through the commands in
    /// flight ([`lead_model`]); `true` fits one prediction from `z` and all of them together
    /// on command windows of the source's own episodes ([`ProbeSource::lead_window`]), so
    /// no one-step error compounds. Shared by singles, few-shot and oracle alike.
    #[serde(skip_serializing_if = "is_false")]
    pub direct_lead: bool,
    /// The delay lead as the source simulator itself ([`LeadModel::Simulator`]): restored
    /// at what the deployment perceives (the robot's own state, each object at rest where it
    /// is perceived) and stepped through the commands in flight, so that it leads the
    /// objects the robot is about to touch as well as the robot; nothing is fitted, and it
    /// leads in any coordinates. Excludes `direct_lead`. Shared by singles, few-shot and
    /// oracle alike.
    #[serde(skip_serializing_if = "is_false")]
    pub simulator_lead: bool,
    /// The dynamics operator's horizon candidates ([`crate::ident::horizon`]): `[1]`, the
    /// one-step operator, by default. With more, the correction plans that many steps
    /// within the deployment's bound, and the horizon is chosen after `(ridge, mix)` on
    /// tracking probes from the validation states ([`ProbeSource::track`]), each as long as
    /// the longest candidate; ties go to the earlier candidate, so list 1 first to prefer
    /// doing less. Shared by singles, few-shot and oracle alike.
    #[serde(skip_serializing_if = "is_one_step")]
    pub horizons: Vec<usize>,
}

fn is_one_step(horizons: &Vec<usize>) -> bool {
    horizons.as_slice() == [1]
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

fn is_false(b: &bool) -> bool {
    !*b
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
            camera_motion: false,
            command_frame: false,
            direct_lead: false,
            simulator_lead: false,
            horizons: vec![1],
        }
    }
}

/// Translation and appearance from one observation pair (images are aligned before the
/// appearance fit, and a margin as wide as the shift is skipped).
pub fn fit_observation(pair: &ObsPair, config: &IdentifyConfig) -> Result<ObsParams> {
    match pair {
        ObsPair::Pixels {
            source, shifted, ..
        } => Ok(ObsParams {
            translation: estimate_point_translation(source, shifted)?,
            appearance: Appearance::identity(0),
            rigid: None,
        }),
        ObsPair::Images {
            source, shifted, ..
        } => fit_image_pair(source, shifted, config),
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
        rigid: None,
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

fn observe(
    probe: &mut dyn DeployedProbe,
    config: &IdentifyConfig,
    n: usize,
    class: ViewClass,
) -> Result<ObsParams> {
    observe_both(probe, config, n, class).map(|(fit, _)| fit)
}

/// The observation fit in `class`, and the paper's (the pixel translation and appearance
/// on the same probes). Without `camera_motion` both are the paper's.
fn observe_both(
    probe: &mut dyn DeployedProbe,
    config: &IdentifyConfig,
    n: usize,
    class: ViewClass,
) -> Result<(ObsParams, ObsParams)> {
    let _span = span("observation probes and fit");
    let states = probe_states(probe.n_states(), n.max(1))?;
    let pairs = states
        .iter()
        .map(|&s| probe.observe_pair(s))
        .collect::<Result<Vec<_>>>()?;
    let fits = pairs
        .iter()
        .map(|pair| fit_observation(pair, config))
        .collect::<Result<Vec<_>>>()?;
    // Averaging probe fits is the least-squares estimate of a constant shift.
    let k = fits.len() as f64;
    let mut mean = fits[0].clone();
    mean.translation = [0, 1].map(|i| fits.iter().map(|f| f.translation[i]).sum::<f64>() / k);
    for c in 0..mean.appearance.channels() {
        mean.appearance.gain[c] = fits.iter().map(|f| f.appearance.gain[c]).sum::<f64>() / k;
        mean.appearance.offset[c] = fits.iter().map(|f| f.appearance.offset[c]).sum::<f64>() / k;
    }
    if !config.camera_motion {
        return Ok((mean.clone(), mean));
    }
    let paper = ObsParams {
        rigid: Some(Rigid::IDENTITY),
        ..mean
    };
    let points: Vec<ViewPoint> = pairs
        .iter()
        .flat_map(|pair| match pair {
            ObsPair::Pixels { points, .. } | ObsPair::Images { points, .. } => points.clone(),
        })
        .collect();
    let fit = match class {
        ViewClass::Pixel => paper.clone(),
        ViewClass::Motion | ViewClass::Whole => {
            let (translation, rigid) = fit_view(
                &points,
                ViewParams {
                    translation: class == ViewClass::Whole,
                    rigid: true,
                },
            )?;
            ObsParams {
                translation,
                // The camera family's single keeps no appearance: images from a moved camera
                // differ in content, not in light.
                appearance: if class == ViewClass::Motion {
                    Appearance::identity(paper.appearance.channels())
                } else {
                    paper.appearance.clone()
                },
                rigid: Some(rigid),
            }
        }
    };
    Ok((fit, paper))
}

/// Which parameters of the observation block a fit may use, as [`InterfaceClass`] for the
/// policy: each family in its own parameters, so two families of the module add without
/// one counting the other's shift. Only with `camera_motion`; otherwise every observation
/// fit is the paper's translation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ViewClass {
    /// The whole module: the pixel translation and the motion together.
    Whole,
    /// The pixel family: the translation alone (the paper's fit), the motion the identity.
    Pixel,
    /// The extrinsic family: the motion alone, the translation zero.
    Motion,
}

impl ViewClass {
    /// The class a factor's single is fitted in.
    pub fn of(factor: Factor) -> ViewClass {
        match factor {
            Factor::Pixel | Factor::Appearance => ViewClass::Pixel,
            Factor::Extrinsic => ViewClass::Motion,
            _ => ViewClass::Whole,
        }
    }
}

/// Policy remap (with the actuator class, its curves) and delay from open-loop command
/// sequences. The curves are fitted on the executed entries against the remap's output,
/// after the remap itself, so the linear class's remap is the same with or without them.
fn interface(
    probe: &mut dyn DeployedProbe,
    config: &IdentifyConfig,
    rng: &mut dyn RngCore,
) -> Result<(InterfaceFit, DelayEstimate)> {
    interface_in(probe, config, rng, InterfaceClass::Whole).map(|(fit, _, delay)| (fit, delay))
}

/// Which parameters of the policy block an interface fit may use: a factor's operator lives
/// in its own family's parameters, so two families of the module add without one counting the
/// other's shift.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InterfaceClass {
    /// The whole module (the paper's policy factor): the remap, then (with knots) curves
    /// fitted on the remap's output.
    Whole,
    /// The remap family: the remap alone, the curves at the identity.
    Remap,
    /// The actuator families (dead zone, saturation): the curves alone, on the commands as
    /// sent, the remap at the identity. Without knots (the paper's linear class) there are no
    /// curves, and the remap is the class's approximation of the family.
    Curves,
    /// The frame family: the frame's weight alone, the remap and curves at the identity.
    /// Without `command_frame` (the paper's class) the remap is the class's approximation of
    /// it, the average turn over the probe states.
    Frame,
}

impl InterfaceClass {
    /// The class a factor's single is fitted in.
    pub fn of(factor: Factor) -> InterfaceClass {
        match factor {
            Factor::Remap => InterfaceClass::Remap,
            Factor::Deadzone | Factor::Saturation => InterfaceClass::Curves,
            Factor::Frame => InterfaceClass::Frame,
            _ => InterfaceClass::Whole,
        }
    }
}

/// Commands, the arm commands executed when each took effect, and the command frame of the
/// state each was sent in.
struct CommandPairs {
    commanded: Vec<Vec<f64>>,
    executed: Vec<Vec<f64>>,
    frames: Vec<Frame>,
}

/// Open-loop command sequences from spread probe states: each command paired with the arm
/// command executed when it took effect (aligned by the delay they measure), and the delay.
fn command_pairs(
    probe: &mut dyn DeployedProbe,
    config: &IdentifyConfig,
    rng: &mut dyn RngCore,
) -> Result<(CommandPairs, DelayEstimate)> {
    let _span = span("command-sequence probes and remap fit");
    let states = probe_states(probe.n_states(), config.n_command_sequences)?;
    let mut sequences = Vec::with_capacity(states.len());
    let mut sent_in = Vec::with_capacity(states.len());
    for &s in &states {
        let commanded: Vec<Vec<f64>> = (0..config.sequence_len)
            .map(|_| probe.command_probe(s, rng))
            .collect();
        let executed = probe.execute_sequence(s, &commanded)?;
        sequences.push(CommandSequence {
            commanded,
            executed: executed.commands,
        });
        sent_in.push(executed.frames);
    }
    let dim = probe.arm_dim();
    let delay = estimate_delay(&sequences, dim, config.max_delay)?;
    let (mut commanded, mut executed, mut frames) = (Vec::new(), Vec::new(), Vec::new());
    for (seq, seq_frames) in sequences.iter().zip(&sent_in) {
        for t in delay.delay..seq.commanded.len() {
            commanded.push(seq.commanded[t - delay.delay].clone());
            executed.push(seq.executed[t].clone());
            frames.push(seq_frames[t - delay.delay]);
        }
    }
    let pairs = CommandPairs {
        commanded,
        executed,
        frames,
    };
    Ok((pairs, delay))
}

/// The policy coordinates of `factors` whose composed interface (each family's curves after
/// the remaps, [`Generators::phi`]) best reproduces what the deployment executed, by
/// Gauss-Newton from zero on the executed entries, and the rows of its last linearization
/// (`(∂e/∂θ_f.., measured deviation)`, whose least-squares solution is the estimate).
fn interface_coordinates(
    generators: &crate::algebra::Generators,
    factors: &[Factor],
    pairs: &CommandPairs,
) -> (Vec<f64>, Vec<(Vec<f64>, f64)>) {
    let CommandPairs {
        commanded,
        executed,
        frames,
    } = pairs;
    let predict = |theta: &[f64]| -> Vec<Vec<f64>> {
        let mut coords = Coords::ZERO;
        for (f, t) in factors.iter().zip(theta) {
            coords.set(*f, *t);
        }
        let params = generators.phi(coords);
        let block = InterfaceFit {
            remap: params.policy,
            curves: params.actuator,
            frame: params.frame,
        };
        commanded
            .iter()
            .zip(frames)
            .map(|(u, r)| block.execute(u, r))
            .collect()
    };
    const STEP: f64 = 1e-4;
    let k = factors.len();
    let mut theta = vec![0.0; k];
    let mut rows = Vec::new();
    for _ in 0..20 {
        let at = predict(&theta);
        let columns: Vec<Vec<Vec<f64>>> = (0..k)
            .map(|f| {
                let mut moved = theta.clone();
                moved[f] += STEP;
                predict(&moved)
            })
            .collect();
        rows.clear();
        for (i, e) in executed.iter().enumerate() {
            for (j, &y) in e.iter().enumerate().take(at[i].len()) {
                let g: Vec<f64> = (0..k)
                    .map(|f| (columns[f][i][j] - at[i][j]) / STEP)
                    .collect();
                let linear: f64 = g.iter().zip(&theta).map(|(gi, t)| gi * t).sum();
                rows.push((g, y - at[i][j] + linear));
            }
        }
        let next = block_coordinates(&rows, k);
        let moved = next
            .iter()
            .zip(&theta)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        theta = next;
        if moved < 1e-9 {
            break;
        }
    }
    (theta, rows)
}

/// [`interface`] in `class`, with the remap the paper's linear class fits on the same
/// sequences (what `compose_linear` deploys for an actuator or frame family) and the delay.
/// With `command_frame` every fit carries a frame weight (0 for the families that turn
/// nothing, so the blocks share one layout).
fn interface_in(
    probe: &mut dyn DeployedProbe,
    config: &IdentifyConfig,
    rng: &mut dyn RngCore,
    class: InterfaceClass,
) -> Result<(InterfaceFit, PolicyRemap, DelayEstimate)> {
    let (pairs, delay) = command_pairs(probe, config, rng)?;
    let CommandPairs {
        commanded,
        executed,
        frames,
    } = &pairs;
    let dim = probe.arm_dim();
    let linear = PolicyRemap::fit(commanded, executed, dim)?;
    let knots = config.actuator_knots;
    let unframed = config.command_frame.then_some(0.0);
    let fit = match class {
        InterfaceClass::Whole if config.command_frame => {
            framed_interface(&pairs, dim, knots, config.condition_limit)?
        }
        InterfaceClass::Whole => {
            let curves = if knots > 0 {
                let inputs: Vec<Vec<f64>> = commanded.iter().map(|u| linear.apply(u)).collect();
                AxisCurves::fit(&inputs, executed, dim, knots)?
            } else {
                AxisCurves::none()
            };
            InterfaceFit {
                remap: linear.clone(),
                curves,
                frame: None,
            }
        }
        InterfaceClass::Remap => InterfaceFit {
            remap: linear.clone(),
            curves: AxisCurves::identity(dim, knots),
            frame: unframed,
        },
        InterfaceClass::Curves if knots > 0 => InterfaceFit {
            remap: PolicyRemap::identity(dim),
            curves: AxisCurves::fit(commanded, executed, dim, knots)?,
            frame: unframed,
        },
        InterfaceClass::Frame if config.command_frame => InterfaceFit {
            remap: PolicyRemap::identity(dim),
            curves: AxisCurves::identity(dim, knots),
            frame: Some(frame::fit_weight(commanded, executed, frames)?),
        },
        InterfaceClass::Curves | InterfaceClass::Frame => InterfaceFit {
            remap: linear.clone(),
            curves: AxisCurves::identity(dim, knots),
            frame: unframed,
        },
    };
    Ok((fit, linear, delay))
}

/// The whole policy block in the frame class: for each candidate weight `w`, the executed
/// translations are turned back by `B_w` and the remap (and with knots the curves after it)
/// fitted on them; the weight whose block best reproduces what was executed wins. A grid
/// over `[0, 1]` in steps of 0.05, then a golden-section search within one step of the best
/// point (ties go to the smaller weight, the root's frame).
fn framed_interface(
    pairs: &CommandPairs,
    dim: usize,
    knots: usize,
    condition_limit: f64,
) -> Result<InterfaceFit> {
    let CommandPairs {
        commanded,
        executed,
        frames,
    } = pairs;
    let fit_at = |w: f64| -> Result<(InterfaceFit, f64)> {
        let unturned: Vec<Vec<f64>> = executed
            .iter()
            .zip(frames)
            .map(|(e, r)| frame::invert(w, r, e, condition_limit))
            .collect();
        let remap = PolicyRemap::fit(commanded, &unturned, dim)?;
        let curves = if knots > 0 {
            let inputs: Vec<Vec<f64>> = commanded.iter().map(|u| remap.apply(u)).collect();
            AxisCurves::fit(&inputs, &unturned, dim, knots)?
        } else {
            AxisCurves::none()
        };
        let fit = InterfaceFit {
            remap,
            curves,
            frame: Some(w),
        };
        let mut residual = 0.0;
        for ((u, e), r) in commanded.iter().zip(executed).zip(frames) {
            let predicted = fit.execute(u, r);
            residual += (0..dim).map(|j| (predicted[j] - e[j]).powi(2)).sum::<f64>();
        }
        Ok((fit, residual))
    };
    const STEP: f64 = 0.05;
    let mut best: Option<(f64, InterfaceFit, f64)> = None;
    for i in 0..=20 {
        let w = i as f64 * STEP;
        let (fit, r) = fit_at(w)?;
        if best.as_ref().is_none_or(|(_, _, b)| r < *b) {
            best = Some((w, fit, r));
        }
    }
    let (w0, grid_fit, r0) = best.expect("the grid has points");
    // Golden section on [w0 − STEP, w0 + STEP], keeping the grid point unless it is beaten.
    let ratio = (5f64.sqrt() - 1.0) / 2.0;
    let (mut a, mut b) = (w0 - STEP, w0 + STEP);
    let (mut c, mut d) = (b - ratio * (b - a), a + ratio * (b - a));
    let (mut fc, mut fd) = (fit_at(c)?.1, fit_at(d)?.1);
    for _ in 0..40 {
        if fc <= fd {
            b = d;
            d = c;
            fd = fc;
            c = b - ratio * (b - a);
            fc = fit_at(c)?.1;
        } else {
            a = c;
            c = d;
            fc = fd;
            d = a + ratio * (b - a);
            fd = fit_at(d)?.1;
        }
    }
    let (refined, r) = fit_at(0.5 * (a + b))?;
    Ok(if r < r0 { refined } else { grid_fit })
}

/// `n` transition pairs spread over the probe states: a probe action `a` in the source and
/// `to_command(a)` in the deployment (the identity, or a measured remap's inverse that
/// cancels that remap so the pair shows the rest), aligned by the measured delay `lag`
/// (the command is sent `lag` steps ahead, so the pair's step executes it).
fn transitions(
    probe: &mut dyn DeployedProbe,
    n: usize,
    rng: &mut dyn RngCore,
    to_command: &dyn Fn(&[f64], &Frame) -> Vec<f64>,
    lag: usize,
) -> Result<Vec<TransitionPair>> {
    let _span = span("transition probes");
    let states = probe_states(probe.n_states(), n)?;
    states
        .iter()
        .map(|&s| {
            let action = probe.probe_action(s, rng);
            let command = to_command(&action, &probe.command_frame(s));
            probe.step_pair_commanded(s, &action, &command, lag)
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
    to_command: &dyn Fn(&[f64], &Frame) -> Vec<f64>,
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
    let (_, mut choice) = select_ridge_mix(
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
            let command = to_command(&command, &probe.command_frame(pair.state));
            probe.step_shifted(pair.state, &command, lag)
        },
    )?;
    if !is_one_step(&config.horizons) {
        let states: Vec<usize> = val.iter().map(|p| p.state).collect();
        choose_horizon(
            probe,
            &source,
            &shifted,
            &mut choice,
            &states,
            config,
            to_command,
            lag,
        )?;
    }
    Ok((source, shifted, choice))
}

/// Tracking probes a horizon is chosen on must cover at least this many validation states.
pub const MIN_TRACKED_STATES: usize = 4;

/// Chooses the horizon among `config.horizons` at the chosen `(ridge, mix)`: from each
/// validation state, the deployment is sent the source controller's own next commands,
/// each corrected at the deployment's state as a correction of that horizon corrects it,
/// and the summed squared distance of its states from the source's, which is sent the
/// same commands uncorrected, is averaged over the states ([`ProbeSource::track`]). Every
/// candidate is tracked over the longest candidate's steps.
#[allow(clippy::too_many_arguments)]
fn choose_horizon(
    probe: &mut dyn DeployedProbe,
    source: &DynamicsModel,
    shifted: &DynamicsModel,
    choice: &mut RidgeMixChoice,
    states: &[usize],
    config: &IdentifyConfig,
    to_command: &dyn Fn(&[f64], &Frame) -> Vec<f64>,
    lag: usize,
) -> Result<()> {
    let _span = span("horizon selection");
    for &h in &config.horizons {
        crate::ident::dynamics::check_horizon(h)?;
    }
    if lag > 0 {
        return Err(CsaError::InvalidArgument {
            name: "identify.horizons".into(),
            reason: format!(
                "a delay of {lag} steps was measured, and a horizon correction with a delay \
                 lead is not built (its plan would start at the led state, which the \
                 tracking probes do not lead); list only 1"
            ),
        });
    }
    let steps = config.horizons.iter().copied().max().unwrap_or(1);
    let mut states = states.to_vec();
    states.dedup();
    let mut grid = Vec::with_capacity(config.horizons.len());
    for &horizon in &config.horizons {
        let corrector = ActionCorrector::with_free(
            source.clone(),
            shifted.clone(),
            choice.ridge,
            choice.mix,
            probe.corrected_dim(),
        )?
        .with_horizon(horizon)?;
        let (mut total, mut tracked) = (0.0, 0usize);
        for &state in &states {
            let mut correct = |chart: &dyn DynamicsChart, z: &[f64], u: &[f64]| {
                let command = dynamics_command(&corrector, z, u, chart);
                to_command(&command, &chart.command_frame(z))
            };
            if let Some(run) = probe.track(state, steps, &mut correct)? {
                total += run
                    .source
                    .iter()
                    .zip(&run.shifted)
                    .map(|(a, b)| a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f64>())
                    .sum::<f64>();
                tracked += 1;
            }
        }
        if tracked < MIN_TRACKED_STATES {
            return Err(CsaError::NotEnoughData {
                what: format!(
                    "identify.horizons: validation states followed by {steps} source commands \
                     to track"
                ),
                needed: MIN_TRACKED_STATES,
                found: tracked,
            });
        }
        grid.push((horizon, total / tracked as f64));
    }
    choice.horizon = least_error(&grid).expect("horizons are non-empty");
    choice.horizon_grid = grid;
    Ok(())
}

/// The horizon of a `(horizon, error)` grid with the least error, ties to the earlier.
fn least_error(grid: &[(usize, f64)]) -> Option<usize> {
    grid.iter()
        .fold(None::<(usize, f64)>, |best, &(h, e)| match best {
            Some((_, b)) if b <= e => best,
            _ => Some((h, e)),
        })
        .map(|(h, _)| h)
}

/// Observation parameters from a training mask's probes, in the whole module's class.
pub fn identify_observation<P: ProbeSource>(
    probe: &mut P,
    mask: TrainMask,
    config: &IdentifyConfig,
) -> Result<ObsParams> {
    observe(
        &mut Deployment::new(probe, mask.mask()),
        config,
        config.n_obs_probes,
        ViewClass::Whole,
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
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DynamicsFit {
    pub source: DynamicsModel,
    pub shifted: DynamicsModel,
    pub choice: RidgeMixChoice,
    pub delay: DelayEstimate,
    /// The model a delay lead predicts with ([`lead_model`]); `None` without a delay.
    pub lead_model: Option<LeadModel>,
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
///
/// With `config.simulator_lead` nothing is fitted: the lead is the source simulator
/// ([`LeadModel::Simulator`]).
///
/// With `config.direct_lead` it is instead fitted for the whole prediction through `lag`
/// commands at once, on [`LEAD_WINDOWS_PER_STATE`] noisy command windows from each probe
/// state ([`ProbeSource::lead_window`]).
pub fn lead_model(
    probe: &mut dyn DeployedProbe,
    probed: &[TransitionPair],
    config: &IdentifyConfig,
    lag: usize,
    rng: &mut dyn RngCore,
) -> Result<LeadModel> {
    if config.simulator_lead {
        return Ok(LeadModel::Simulator);
    }
    if config.direct_lead {
        let mut windows = Vec::new();
        for s in 0..probe.n_states() {
            for _ in 0..LEAD_WINDOWS_PER_STATE {
                if let Some(window) = probe.lead_window(s, lag, rng)? {
                    windows.push(window);
                }
            }
        }
        // An affine map of `z` and `lag` commands, with room to spare.
        let needed = 2 * (probe.state_dim() + lag * probe.action_dim() + 1);
        if windows.len() < needed {
            return Err(CsaError::NotEnoughData {
                what: format!(
                    "identify.direct_lead: command windows of {lag} steps from the probe states"
                ),
                needed,
                found: windows.len(),
            });
        }
        return Ok(LeadModel::Direct(DynamicsModel::fit_source(
            &windows, LEAD_RIDGE,
        )?));
    }
    let mut pairs = (0..probe.n_states())
        .map(|s| {
            let action = probe.nominal_action(s);
            probe.step_pair(s, &action)
        })
        .collect::<Result<Vec<_>>>()?;
    pairs.extend_from_slice(probed);
    Ok(LeadModel::Rolled(DynamicsModel::fit_source(
        &pairs, LEAD_RIDGE,
    )?))
}

/// Noisy command windows a direct lead draws from each probe state: the probe states are
/// every few steps of a handful of episodes, too few rows alone for an affine map of `z` and
/// several commands.
pub const LEAD_WINDOWS_PER_STATE: usize = 8;

/// The lead model's ridge: only enough to keep the Gram matrix definite. The ridge is on
/// unscaled features, and the velocity entries of `z` are millimetres per step, so a firmer
/// one shrinks exactly the coefficients a prediction needs: on StackCube seed 4
/// (`eval/examples/delay_lead.rs`), the lead model's one-step TCP error along source
/// episodes is 2.8 mm of 9.0 mm moved at 1e-6 and 5.0 mm at the residual configs' 1e-2, and
/// the delay single's own inverse 4 / 4 against 2 / 4.
pub const LEAD_RIDGE: f64 = 1e-6;

/// A fitted delay lead rolls the perceived `z` forward through the commands in flight with a
/// source model of commands; in the drive's coordinates the pairs' actions are the drive's,
/// so no lead model can be fitted from them. The simulator lead steps the commands
/// themselves, in any coordinates.
fn no_lead_in_drive_coordinates(
    probe: &dyn DeployedProbe,
    lag: usize,
    config: &IdentifyConfig,
) -> Result<()> {
    if lag > 0 && probe.dynamics_coords() == DynamicsCoords::Drive && !config.simulator_lead {
        return Err(CsaError::InvalidArgument {
            name: "delay".into(),
            reason: format!(
                "a delay of {lag} steps was measured, and a fitted delay lead needs the \
                 dynamics in command coordinates, not the drive's (or set \
                 identify.simulator_lead = true)"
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
    no_lead_in_drive_coordinates(&deployed, lag, config)?;
    let pairs = transitions(
        &mut deployed,
        config.n_transition_probes,
        rng,
        &|a, _| a.to_vec(),
        lag,
    )?;
    let lead_model = if lag > 0 {
        Some(lead_model(&mut deployed, &pairs, config, lag, rng)?)
    } else {
        None
    };
    let (source, shifted, choice) =
        dynamics(&mut deployed, pairs, config, &|a, _| a.to_vec(), lag)?;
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
    let obs = observe_single_obs(probe, config)?;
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
    let obs = observe_single_obs(probe, config)?;
    let (policy, _) =
        identify_policy(probe, TrainMask::single(Factor::Policy), config, policy_rng)?;
    let dynamics = dynamics(probe)?;
    single_fits(probe, config, obs, policy, dynamics)
}

/// The observation module's single in its class, and the paper's on the same probes.
fn observe_single_obs<P: ProbeSource>(
    probe: &mut P,
    config: &IdentifyConfig,
) -> Result<(ObsParams, ObsParams)> {
    observe_both(
        &mut Deployment::new(probe, Factor::Obs.mask()),
        config,
        config.n_obs_probes,
        ViewClass::Whole,
    )
}

fn single_fits<P: ProbeSource>(
    probe: &P,
    config: &IdentifyConfig,
    (fit, paper): (ObsParams, ObsParams),
    policy: InterfaceFit,
    dynamics: DynamicsFit,
) -> Result<SingleFits> {
    assemble_singles(
        probe,
        config,
        vec![
            (Factor::Obs, SingleFit::Obs { fit, paper }),
            (
                Factor::Policy,
                SingleFit::Policy {
                    linear: policy.remap.clone(),
                    fit: policy,
                },
            ),
            (Factor::Dynamics, SingleFit::Dynamics(dynamics)),
        ],
    )
}

/// What one single-factor deployment's probes fit: its module's block.
#[derive(Debug, Clone, PartialEq)]
pub enum SingleFit {
    /// The perception in the factor's class, and the paper's translation on the same probes.
    Obs {
        fit: ObsParams,
        paper: ObsParams,
    },
    /// The interface in the factor's class, and the paper's linear remap on the same probes.
    Policy {
        fit: InterfaceFit,
        linear: PolicyRemap,
    },
    Dynamics(DynamicsFit),
}

/// Fits `factor`'s operator on its single-factor deployment, in its module's class
/// ([`identify_observation`], [`identify_policy`], [`identify_dynamics`]).
pub fn identify_single<P: ProbeSource>(
    probe: &mut P,
    factor: Factor,
    config: &IdentifyConfig,
    rng: &mut dyn RngCore,
) -> Result<SingleFit> {
    let mask = TrainMask::single(factor);
    Ok(match factor.module() {
        Module::Obs => {
            let (fit, paper) = observe_both(
                &mut Deployment::new(probe, mask.mask()),
                config,
                config.n_obs_probes,
                ViewClass::of(factor),
            )?;
            SingleFit::Obs { fit, paper }
        }
        Module::Policy => {
            let (fit, linear, _) = interface_in(
                &mut Deployment::new(probe, mask.mask()),
                config,
                rng,
                InterfaceClass::of(factor),
            )?;
            SingleFit::Policy { fit, linear }
        }
        Module::Dynamics => SingleFit::Dynamics(identify_dynamics(probe, mask, config, rng)?),
    })
}

/// The generators and the dynamics correction's settings from each factor's single fit, in
/// the protocol's factor order.
///
/// The source parameters are the identity in perception and the interface, and the first
/// dynamics single's source model. With one dynamics factor, its `(ridge, mix)` choice, delay
/// and lead are the fits'; with the dynamics split into families, `(ridge, mix)` is the grid
/// point with the least validation error summed over their singles (each single's own
/// validation probes; ties to the earlier grid point), and the delay is the one a family's
/// single measured (the delay family's), else none. A protocol needs a dynamics factor.
pub fn assemble_singles<P: ProbeSource>(
    probe: &P,
    config: &IdentifyConfig,
    singles: Vec<(Factor, SingleFit)>,
) -> Result<SingleFits> {
    let dynamics: Vec<(Factor, &DynamicsFit)> = singles
        .iter()
        .filter_map(|(f, s)| match s {
            SingleFit::Dynamics(d) => Some((*f, d)),
            _ => None,
        })
        .collect();
    let Some(&(_, first)) = dynamics.first() else {
        return Err(CsaError::InvalidArgument {
            name: "factors".into(),
            reason: "the correction's dynamics block needs a dynamics factor (the module or \
                     one of its families)"
                .into(),
        });
    };
    let channels = singles
        .iter()
        .find_map(|(_, s)| match s {
            SingleFit::Obs { fit, .. } => Some(fit.appearance.channels()),
            _ => None,
        })
        .unwrap_or(0);
    let (arm_dim, knots) = singles
        .iter()
        .find_map(|(_, s)| match s {
            SingleFit::Policy { fit, .. } => Some((fit.remap.dim(), fit.curves.knots())),
            _ => None,
        })
        .unwrap_or((probe.arm_dim(), 0));
    let mut source = Params::source(channels, arm_dim, knots, first.source.clone());
    // With the camera's motion in the class, every observation fit carries one.
    if singles
        .iter()
        .any(|(_, s)| matches!(s, SingleFit::Obs { fit, .. } if fit.rigid.is_some()))
    {
        source.obs.rigid = Some(Rigid::IDENTITY);
    }
    // With the frame in the class, every policy fit carries a weight.
    if singles
        .iter()
        .any(|(_, s)| matches!(s, SingleFit::Policy { fit, .. } if fit.frame.is_some()))
    {
        source.frame = Some(0.0);
    }
    let choice = if dynamics.len() == 1 {
        first.choice.clone()
    } else {
        joint_choice(&dynamics)?
    };
    let (delay_factor, delay_fit) = match dynamics.iter().find(|(_, d)| d.delay.delay > 0) {
        Some(&(f, d)) if dynamics.len() > 1 => (Some(f), d),
        Some(&(_, d)) => (None, d),
        None => (None, first),
    };
    let (delay, lead_model) = (delay_fit.delay.clone(), delay_fit.lead_model.clone());
    // The linear class's remap of each family whose own class has none (the actuator
    // families' curves, the frame family's weight), for `compose_linear`.
    let linear_policy = singles
        .iter()
        .filter_map(|(f, s)| match s {
            SingleFit::Policy { fit, linear }
                if (InterfaceClass::of(*f) == InterfaceClass::Curves && fit.curves.knots() > 0)
                    || (InterfaceClass::of(*f) == InterfaceClass::Frame && fit.frame.is_some()) =>
            {
                Some((*f, linear.clone()))
            }
            _ => None,
        })
        .collect();
    // What the paper's translation adds in place of each observation fit with a motion.
    let paper_obs = singles
        .iter()
        .filter_map(|(f, s)| match s {
            SingleFit::Obs { fit, paper } if fit != paper => Some((
                *f,
                [0, 1].map(|i| paper.translation[i] - fit.translation[i]),
            )),
            _ => None,
        })
        .collect();
    let blocks = singles
        .into_iter()
        .map(|(f, s)| {
            let block = match s {
                SingleFit::Obs { fit, .. } => SingleBlock::Obs(fit),
                SingleFit::Policy { fit, .. } => SingleBlock::Policy(fit),
                SingleFit::Dynamics(d) => SingleBlock::Dynamics {
                    shifted: d.shifted,
                    source: d.source,
                },
            };
            (f, block)
        })
        .collect();
    let generators = crate::algebra::Generators::of_singles(source, blocks)?;
    Ok(SingleFits {
        linear_policy,
        paper_obs,
        generators,
        dynamics_choice: choice,
        delay,
        delay_factor,
        lead_model,
        corrected_dim: probe.corrected_dim(),
        condition_limit: config.condition_limit,
        coords: probe.dynamics_coords(),
    })
}

/// The `(ridge, mix)` grid point with the least validation error summed over several
/// dynamics singles' grids (the same grid in each; ties to the earlier point).
fn joint_choice(dynamics: &[(Factor, &DynamicsFit)]) -> Result<RidgeMixChoice> {
    let grid = &dynamics[0].1.choice.grid;
    let mut best: Option<(usize, f64)> = None;
    for (i, &(ridge, mix, _)) in grid.iter().enumerate() {
        let mut total = 0.0;
        for (factor, d) in dynamics {
            match d.choice.grid.get(i) {
                Some(&(r, m, e)) if r == ridge && m == mix => total += e,
                _ => {
                    return Err(CsaError::InvalidArgument {
                        name: format!("single `{factor}`"),
                        reason: "its (ridge, mix) grid differs from the other dynamics \
                                 singles'"
                            .into(),
                    });
                }
            }
        }
        if best.is_none_or(|(_, e)| total < e) {
            best = Some((i, total));
        }
    }
    let (i, _) = best.ok_or_else(|| CsaError::InvalidArgument {
        name: "ridges".into(),
        reason: "the selection grid is empty".into(),
    })?;
    let n = dynamics.len() as f64;
    let mean =
        |pick: &dyn Fn(&DynamicsFit) -> f64| dynamics.iter().map(|(_, d)| pick(d)).sum::<f64>() / n;
    // The horizon with the least tracking error summed over the singles' horizon grids
    // (each tracked at its own single's `(ridge, mix)`; the same candidates in each).
    let horizons = &dynamics[0].1.choice.horizon_grid;
    if dynamics.iter().any(|(_, d)| {
        d.choice
            .horizon_grid
            .iter()
            .map(|g| g.0)
            .ne(horizons.iter().map(|g| g.0))
    }) {
        return Err(CsaError::InvalidArgument {
            name: "identify.horizons".into(),
            reason: "the dynamics singles' horizon candidates differ".into(),
        });
    }
    let horizon_grid: Vec<(usize, f64)> = horizons
        .iter()
        .enumerate()
        .map(|(j, &(h, _))| (h, mean(&|d| d.choice.horizon_grid[j].1)))
        .collect();
    let horizon = least_error(&horizon_grid).unwrap_or(1);
    Ok(RidgeMixChoice {
        ridge: grid[i].0,
        mix: grid[i].1,
        val_error: mean(&|d| d.choice.grid[i].2),
        uncorrected_error: mean(&|d| d.choice.uncorrected_error),
        grid: grid
            .iter()
            .enumerate()
            .map(|(j, &(r, m, _))| (r, m, mean(&|d| d.choice.grid[j].2)))
            .collect(),
        horizon,
        horizon_grid,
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
    let obs = if mask.mask().touches(Module::Obs) {
        observe(&mut deployed, config, config.n_obs_probes, ViewClass::Whole)?
    } else {
        source.obs.clone()
    };
    let policy = if mask.mask().touches(Module::Policy) {
        interface(&mut deployed, config, rng)?.0
    } else {
        InterfaceFit {
            remap: source.policy.clone(),
            curves: source.actuator.clone(),
            frame: source.frame,
        }
    };
    Ok(Params {
        obs,
        policy: policy.remap,
        actuator: policy.curves,
        frame: policy.frame,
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
    let obs = observe(deployed, config, config.n_obs_probes, ViewClass::Whole)?;
    let (policy, delay) = interface(deployed, config, rng)?;
    let inverse = policy.inverse(config.condition_limit)?;
    let lag = delay.delay;
    no_lead_in_drive_coordinates(deployed, lag, config)?;
    let pairs = transitions(
        deployed,
        config.n_transition_probes,
        rng,
        &|a, r| inverse.apply(a, r),
        lag,
    )?;
    // Validation steps must send the command that executes the corrected action.
    let lead_model = if lag > 0 {
        Some(lead_model(deployed, &pairs, config, lag, rng)?)
    } else {
        None
    };
    let (source, shifted, choice) =
        dynamics(deployed, pairs, config, &|a, r| inverse.apply(a, r), lag)?;
    Ok(OracleFit {
        params: Params {
            obs,
            policy: policy.remap,
            actuator: policy.curves,
            frame: policy.frame,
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
    // `(generator entries, measured deviation)` rows, one block per module: a row has one
    // generator entry per factor of that module the protocol uses.
    let factors = generators.factors();
    let of_module = |m: Module| -> Vec<Factor> {
        factors
            .iter()
            .copied()
            .filter(|f| f.module() == m)
            .collect()
    };
    let block_rows = |measured: &Params, module: Module| -> Result<Vec<(Vec<f64>, f64)>> {
        let found = measured.layout();
        if found != layout {
            return Err(CsaError::ShapeMismatch {
                what: format!("few-shot {} parameters", module.table()),
                expected: layout.len(),
                found: found.len(),
            });
        }
        let range = layout.block(module);
        let gs: Vec<&[f64]> = of_module(module)
            .into_iter()
            .map(|f| {
                &generators
                    .generator(f)
                    .expect("a factor of the set")
                    .delta()[range.clone()]
            })
            .collect();
        let m = &measured.to_flat()[range.clone()];
        let s0 = &source.to_flat()[range];
        Ok((0..m.len())
            .map(|i| (gs.iter().map(|g| g[i]).collect(), m[i] - s0[i]))
            .collect())
    };

    let obs_rows = if config.n_fewshot_obs > 0 && !of_module(Module::Obs).is_empty() {
        let obs = observe(deployed, config, config.n_fewshot_obs, ViewClass::Whole)?;
        block_rows(
            &Params {
                obs,
                ..source.clone()
            },
            Module::Obs,
        )?
    } else {
        Vec::new()
    };

    let mut cancel = None;
    // The delay the command probe measured aligns the transitions, as in the single's fit.
    let mut lag = 0;
    let policy_factors = of_module(Module::Policy);
    // With the interface split into families, each family's coordinate is read in its own
    // parameters: the coordinates whose composed interface reproduces what the mix executed.
    let mut policy_theta = None;
    let pol_rows = if config.n_fewshot_sequences > 0 && policy_factors.iter().any(|f| f.is_family())
    {
        let few = IdentifyConfig {
            n_command_sequences: config.n_fewshot_sequences,
            ..config.clone()
        };
        let (pairs, delay) = command_pairs(deployed, &few, rng)?;
        lag = delay.delay;
        let (theta, rows) = interface_coordinates(generators, &policy_factors, &pairs);
        let mut coords = Coords::ZERO;
        for (f, t) in policy_factors.iter().zip(&theta) {
            coords.set(*f, *t);
        }
        cancel = Some(
            generators
                .phi(coords)
                .policy_inverse(fits.condition_limit)?,
        );
        policy_theta = Some(theta);
        rows
    } else if config.n_fewshot_sequences > 0 && !policy_factors.is_empty() {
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
                frame: policy.frame,
                ..source.clone()
            },
            Module::Policy,
        )?
    } else {
        Vec::new()
    };

    let g_dyn = of_module(Module::Dynamics)
        .into_iter()
        .map(|f| {
            generators
                .single(f)
                .dynamics
                .generator_from(&source.dynamics)
        })
        .collect::<Result<Vec<_>>>()?;
    let pairs = transitions(
        deployed,
        config.n_fewshot_transitions,
        rng,
        &|a, r| {
            cancel
                .as_ref()
                .map_or_else(|| a.to_vec(), |inv| inv.apply(a, r))
        },
        lag,
    )?;
    let mut dyn_rows = Vec::new();
    for p in &pairs {
        let x = DVector::from_iterator(
            p.z.len() + p.action.len() + 1,
            p.z.iter().chain(&p.action).copied().chain([1.0]),
        );
        let predicted: Vec<DVector<f64>> = g_dyn.iter().map(|g| g * &x).collect();
        for i in 0..p.z.len() {
            dyn_rows.push((
                predicted.iter().map(|q| q[i]).collect(),
                p.z_next_shifted[i] - p.z_next_source[i],
            ));
        }
    }

    // Each block's least-squares coordinates; the residual is over all blocks, each scaled
    // by its generators' norm so pixels, remap entries and state units count alike.
    let (mut res, mut norm) = (0.0, 0.0);
    let mut theta = Coords::ZERO;
    for (module, rows) in [
        (Module::Obs, &obs_rows),
        (Module::Policy, &pol_rows),
        (Module::Dynamics, &dyn_rows),
    ] {
        let cols = of_module(module);
        let fitted = match (&policy_theta, module) {
            (Some(theta), Module::Policy) => theta.clone(),
            _ => block_coordinates(rows, cols.len()),
        };
        let w = weight(rows.iter().flat_map(|(g, _)| g.iter().copied()));
        for (g, y) in rows.iter() {
            let predicted: f64 = g.iter().zip(&fitted).map(|(gi, t)| t * gi).sum();
            res += ((y - predicted) * w).powi(2);
            norm += (y * w).powi(2);
        }
        for (f, t) in cols.into_iter().zip(fitted) {
            theta.set(f, t);
        }
    }
    Ok(FewShotEstimate {
        theta,
        relative_residual: if norm > 0.0 { (res / norm).sqrt() } else { 0.0 },
    })
}

/// Least-squares coordinates of `k` generator columns against the measured deviations (a
/// column with no signal, or no rows at all, gets 0). One column is `Σ g y / Σ g g`.
fn block_coordinates(rows: &[(Vec<f64>, f64)], k: usize) -> Vec<f64> {
    if k == 1 {
        let gg: f64 = rows.iter().map(|(g, _)| g[0] * g[0]).sum();
        let theta = if gg > 0.0 {
            rows.iter().map(|(g, y)| g[0] * y).sum::<f64>() / gg
        } else {
            0.0
        };
        return vec![theta];
    }
    let mut gram = nalgebra::DMatrix::<f64>::zeros(k, k);
    let mut rhs = DVector::<f64>::zeros(k);
    for (g, y) in rows {
        for i in 0..k {
            rhs[i] += g[i] * y;
            for j in 0..k {
                gram[(i, j)] += g[i] * g[j];
            }
        }
    }
    // Columns without signal are left at 0 and out of the solve.
    let live: Vec<usize> = (0..k).filter(|&i| gram[(i, i)] > 0.0).collect();
    let mut out = vec![0.0; k];
    if live.is_empty() {
        return out;
    }
    let sub = nalgebra::DMatrix::from_fn(live.len(), live.len(), |i, j| gram[(live[i], live[j])]);
    let b = DVector::from_fn(live.len(), |i, _| rhs[live[i]]);
    if let Ok(solved) = sub.svd(true, true).solve(&b, 1e-12) {
        for (i, &c) in live.iter().enumerate() {
            out[c] = solved[i];
        }
    }
    out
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

    /// The error of the dynamics single's fit with `config` on the synthetic world with no
    /// shift at all.
    fn dynamics_fit_error(config: &IdentifyConfig) -> CsaError {
        let mut world = crate::synthetic::ReachWorld::new(
            crate::spec::ResolvedSpec {
                observation: None,
                policy: None,
                actuator: None,
                frame: None,
                dynamics: None,
            },
            crate::synthetic::ObsMode::Pixels,
            0,
        );
        let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(0);
        identify_dynamics(
            &mut world,
            TrainMask::single(Factor::Dynamics),
            config,
            &mut rng,
        )
        .unwrap_err()
    }

    /// A horizon is chosen on tracking probes; a source that keeps no commands to track
    /// (the synthetic world) has none, and a horizon of 0 cannot run: both are refused by
    /// `identify.horizons`.
    #[test]
    fn horizons_on_a_source_that_keeps_no_commands_are_refused_by_name() {
        for (horizons, reason) in [(vec![1, 3], "to track"), (vec![0, 1], "at least 1")] {
            let config = IdentifyConfig {
                horizons,
                ..Default::default()
            };
            let err = dynamics_fit_error(&config).to_string();
            assert!(
                err.contains("identify.horizons") && err.contains(reason),
                "{err}"
            );
        }
    }

    #[test]
    fn an_empty_validation_split_is_refused() {
        let err = dynamics_fit_error(&IdentifyConfig {
            val_fraction: 0.0,
            ..Default::default()
        });
        assert!(
            matches!(err, CsaError::InvalidArgument { ref name, .. } if name == "val_fraction"),
            "{err:?}"
        );
    }
}
