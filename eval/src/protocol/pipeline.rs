//! The per-seed pipeline every kind built on the residual probes runs (DESIGN §4–§7): the
//! seed's scene, sampled ShiftSpec and perception, the exact-reset probes along source
//! solver trajectories, the single-factor fits, the singles' table, and per held-out mix the
//! arms in closed loop, into the seed's result. A kind adds its hooks around it (its own
//! per-mix arms, a controller, a perception); the few-shot estimate and the oracle are
//! probed from their own streams.

use std::cell::RefCell;
use std::sync::Arc;

use csa_core::arms::{self, Arm, CommandOrder, OracleFit};
use csa_core::identify::{
    DynamicsFit, FewShotEstimate, SingleFit, assemble_singles, estimate_coordinates,
    identify_dynamics, identify_oracle, identify_single, identify_singles_per_stream,
};
use csa_core::ordered::command_distance;
use csa_core::profile::span;
use csa_core::{
    ArmKind, Correction, Deployment, Factor, Mask, Module, ResolvedSpec, SingleFits, TrainMask,
};
use mujoco::Model;
use tasks::ShiftedEnv;

use super::Protocol;
use super::config::ResidualConfig;
use super::extras::{localization_kept_key, localization_key, perception_extras};
use super::memo::Memo;
pub(super) use super::scoring::{Scored, deployment_key, score};
use super::streams::{Purpose, episode_seeds, rng};
use crate::EvalError;
use crate::deploy::{MakeController, Scripted, TaskProbes, open_loop_commands, record_source};
use crate::perception::{Perception, Sensing, StatePerception, VisionPerception};
use crate::rules::{SingleScores, SinglesTable};
use crate::summary::{SeedResult, record_singles};

/// The probe and identification settings every kind's table carries.
pub(super) fn settings(protocol: &Protocol) -> &ResidualConfig {
    protocol.settings().residual()
}

/// One seed's shared work: the scene (loaded once), the sampled spec, the probes and the
/// singles' fits. Kinds built on the residual protocols' probes (IGA) share it.
pub(super) struct Fitted {
    scene: Arc<Model>,
    pub(super) resolved: ResolvedSpec,
    /// How the controller perceives the objects in every closed loop of the seed.
    pub(super) perception: Box<dyn Perception>,
    /// The sensor cameras it reads and what for (none for the state perception).
    pub(super) sensing: Option<Sensing>,
    pub(super) probes: TaskProbes,
    pub(super) fits: SingleFits,
    pub(super) episodes: Vec<u64>,
    /// What acts in every closed loop of the seed: the scripted solver, or a learned policy
    /// (the BC kinds). The probes and fits always run the scripted solver.
    pub(super) controller: Arc<dyn MakeController>,
}

/// The sampled ShiftSpec and the single-factor fits of one seed of a residual-probe
/// protocol, exactly as its runs fit them (for diagnostics such as
/// `eval/examples/dynamics_gap.rs`).
pub fn seed_fits(protocol: &Protocol, seed: u64) -> Result<(ResolvedSpec, SingleFits), EvalError> {
    let fitted = Fitted::new(protocol, seed)?;
    Ok((fitted.resolved, fitted.fits))
}

/// [`seed_fits`] with the seed's probes they were fitted on, for diagnostics that probe the
/// seed's deployments further (`eval/examples/frame_spread.rs`).
pub fn seed_probes(protocol: &Protocol, seed: u64) -> Result<(TaskProbes, SingleFits), EvalError> {
    let fitted = Fitted::new(protocol, seed)?;
    Ok((fitted.probes, fitted.fits))
}

/// A kind's own arms on one mix: given the singles' fits and a scorer that runs a correction
/// on the mix's deployment and episodes, their scorings.
pub(super) type MoreArms<'a> = dyn FnMut(
        &SingleFits,
        &mut dyn FnMut(&Correction) -> Result<Arc<Scored>, EvalError>,
    ) -> Result<Vec<(ArmKind, Arc<Scored>)>, EvalError>
    + 'a;

/// The declared-commutative pair whose open-loop stress every kind measures
/// ([`Fitted::open_loop_stress`]; the paper's decision requires it within
/// [`crate::rules::MAX_COMMUTATIVE_DISTANCE`]): observation × policy.
pub const COMMUTATIVE_PAIR: (&str, Mask) = ("commutative", Mask::OBS_POLICY);

/// The extras key of a pair's open-loop stress: `stress_commutative_l2` (obs∘pol),
/// `stress_delay_l2` (policy × delay) are the mean over steps and stress episodes of
/// `‖c_dyn→pol − c_pol→dyn‖₂`; `..._max_l2` the largest step.
pub fn stress_key(pair: &str, what: &str) -> String {
    format!("stress_{pair}_{what}")
}

/// The perception a seed's closed loops use, and the matching observation probes.
#[derive(Debug, Clone, PartialEq)]
pub(super) enum Perceive {
    /// Projected pixels (the state protocols).
    State,
    /// Rendered frames, localized (the vision protocols), with these cameras.
    Vision(Sensing),
}

impl Fitted {
    pub(super) fn new(protocol: &Protocol, seed: u64) -> Result<Fitted, EvalError> {
        Fitted::sensing(protocol, seed, Perceive::State)
    }

    /// [`Fitted::new`] with the given perception: with [`Perceive::Vision`] the observation
    /// single is fitted on rendered frames and every closed loop localizes from renders.
    pub(super) fn sensing(
        protocol: &Protocol,
        seed: u64,
        perceive: Perceive,
    ) -> Result<Fitted, EvalError> {
        let c = settings(protocol);
        let scene = protocol.load_scene()?;
        let resolved = protocol.spec.sample(&mut rng(seed, Purpose::Spec))?;
        let collecting = span("probe collection");
        let mut probes = TaskProbes::collect(
            &protocol.common.task,
            scene.clone(),
            protocol.env_options(),
            &resolved,
            &episode_seeds(seed, Purpose::ProbeEpisodes, c.probe_episodes),
            c.probe_every,
            c.probe_noise,
        )?
        .with_command_noise(c.command_probe_noise)
        .in_coords(c.dynamics_coords);
        drop(collecting);
        let kept_sensing = match &perceive {
            Perceive::State => None,
            Perceive::Vision(sensing) => Some(sensing.clone()),
        };
        let perception: Box<dyn Perception> = match perceive {
            Perceive::State => Box::new(StatePerception),
            Perceive::Vision(sensing) => {
                let _rendering = span("observation probes: rendering");
                probes.render_observations()?;
                let source = ShiftedEnv::with_source(
                    &protocol.common.task,
                    scene.clone(),
                    protocol.env_options(),
                    &crate::deploy::source_spec(),
                )?;
                let objects = VisionPerception::task_objects(&source)?;
                Box::new(VisionPerception::with_sensing(
                    scene.clone(),
                    objects,
                    &sensing,
                )?)
            }
        };
        // The dynamics single's fit (the costly one) is made once per process for its inputs.
        let fitting = span("single-factor fits");
        // A dynamics single's fit, on its own stream, once per process for its inputs.
        let dynamics_single = |probes: &mut TaskProbes, factor: Factor| {
            let key = fit_key(
                protocol,
                &resolved,
                kept_sensing.as_ref(),
                seed,
                factor.mask(),
                "dynamics single",
            );
            let fit = DYNAMICS_FITS.get_or_compute(&key, || {
                identify_dynamics(
                    probes,
                    TrainMask::single(factor),
                    &c.identify,
                    &mut rng(seed, Purpose::Fit(factor)),
                )
            })?;
            Ok::<DynamicsFit, csa_core::CsaError>((*fit).clone())
        };
        let fits = if protocol.factors().is_paper() {
            // The paper's three: the observation and interface fits share one stream.
            identify_singles_per_stream(
                &mut probes,
                &c.identify,
                &mut rng(seed, Purpose::Fit(Factor::Policy)),
                |probes| dynamics_single(probes, Factor::Dynamics),
            )?
        } else {
            // One single per factor, each on its own stream; a module's families each fit
            // their own operator of the module's class.
            let mut singles = Vec::new();
            for &factor in protocol.factors().factors() {
                let fit = if factor.module() == Module::Dynamics {
                    SingleFit::Dynamics(dynamics_single(&mut probes, factor)?)
                } else {
                    identify_single(
                        &mut probes,
                        factor,
                        &c.identify,
                        &mut rng(seed, Purpose::Fit(factor)),
                    )?
                };
                singles.push((factor, fit));
            }
            assemble_singles(&probes, &c.identify, singles)?
        };
        drop(fitting);
        Ok(Fitted {
            scene,
            resolved,
            perception,
            sensing: kept_sensing,
            probes,
            fits,
            episodes: episode_seeds(seed, Purpose::Episodes, protocol.common.episodes_per_mix),
            controller: Arc::new(Scripted),
        })
    }

    /// [`Fitted::new`] with `controller` acting in every closed loop of the seed.
    pub(super) fn new_by(
        protocol: &Protocol,
        seed: u64,
        controller: Arc<dyn MakeController>,
    ) -> Result<Fitted, EvalError> {
        let mut fitted = Fitted::new(protocol, seed)?;
        fitted.controller = controller;
        Ok(fitted)
    }

    /// The pixel translation the seed's ShiftSpec applies (read for references and scoring,
    /// never for a fit).
    pub(super) fn true_pixel(&self) -> [f64; 2] {
        self.resolved
            .observation
            .as_ref()
            .map_or([0.0; 2], |o| o.pixel)
    }

    /// The seed's deployment under `mask`, on the seed's scene.
    pub(super) fn deployment(
        &self,
        protocol: &Protocol,
        mask: Mask,
    ) -> Result<ShiftedEnv, EvalError> {
        Ok(ShiftedEnv::with_source(
            &protocol.common.task,
            self.scene.clone(),
            protocol.env_options(),
            &self.resolved.masked(mask),
        )?)
    }

    /// The oracle's fit on the mix `mask`, fitted once per process for its inputs
    /// ([`oracle_fit_once`]).
    pub(super) fn oracle_fit(
        &mut self,
        protocol: &Protocol,
        seed: u64,
        mask: Mask,
    ) -> Result<Arc<OracleFit>, EvalError> {
        oracle_fit_once(
            &mut self.probes,
            self.sensing.as_ref(),
            protocol,
            seed,
            mask,
        )
    }

    /// `correction` in closed loop on the seed's deployment under `mask` and episodes, with
    /// the seed's perception and controller ([`score`]: once per process for its inputs).
    pub(super) fn score_on(
        &mut self,
        protocol: &Protocol,
        mask: Mask,
        correction: &Correction,
    ) -> Result<Arc<Scored>, EvalError> {
        let mut env = self.deployment(protocol, mask)?;
        score(
            &self.deployment_key(protocol, mask),
            &mut env,
            self.perception.as_mut(),
            self.controller.as_ref(),
            correction,
            &self.episodes,
        )
    }

    /// What decides the seed's deployment under `mask` ([`scoring::deployment_key`]).
    pub(super) fn deployment_key(&self, protocol: &Protocol, mask: Mask) -> String {
        deployment_key(
            &protocol.common.task,
            &protocol.env_options(),
            &self.resolved.masked(mask),
        )
    }

    /// A seed's result with the seed-level extras every residual-probe kind reports: the
    /// dynamics choice, the improvement ratio and the single-factor table.
    pub(super) fn seed_result(
        &mut self,
        protocol: &Protocol,
        seed: u64,
    ) -> Result<SeedResult, EvalError> {
        let mut result = SeedResult {
            seed,
            success: Default::default(),
            diverged: Vec::new(),
            extras: Default::default(),
            episodes: Default::default(),
        };
        let choice = &self.fits.dynamics_choice;
        result.extras.insert("ridge".into(), choice.ridge);
        result.extras.insert("mix".into(), choice.mix);
        let removed = if choice.uncorrected_error > 0.0 {
            1.0 - choice.val_error / choice.uncorrected_error
        } else {
            0.0
        };
        result
            .extras
            .insert("residual_improvement_ratio".into(), removed);
        let singles = self.singles(protocol, &mut result.diverged)?;
        record_singles(&mut result.extras, &singles);
        let episodes = protocol.settings().stress_episodes();
        // The pair is the perception and interface factors: the paper's obs∘policy, or
        // with families, every family of those two modules.
        let factors = protocol.factors();
        let both: Vec<Factor> = factors
            .of_module(Module::Obs)
            .chain(factors.of_module(Module::Policy))
            .collect();
        let pair = (COMMUTATIVE_PAIR.0, Mask::of(&both));
        self.open_loop_stress(protocol, &[pair], episodes, &mut result)?;
        Ok(result)
    }

    /// The commutator stress's open-loop half (DESIGN §7) for each named pair of factors: on
    /// the seed's first `episodes` evaluation episodes as the source solver runs them, the
    /// L2 distance per step between the command streams that the two orders of ordered
    /// composition send on the pair's deployment. Recorded as [`stress_key`]`(pair, "l2")`
    /// (mean over steps and episodes) and `(pair, "max_l2")` (the largest step).
    pub(super) fn open_loop_stress(
        &mut self,
        protocol: &Protocol,
        pairs: &[(&str, Mask)],
        episodes: usize,
        result: &mut SeedResult,
    ) -> Result<(), EvalError> {
        let _stress = span("commutator stress (open loop)");
        let mut source = self.deployment(protocol, Mask::SOURCE)?;
        let recorded = self.episodes[..episodes.min(self.episodes.len())]
            .iter()
            .map(|&e| record_source(source.env_mut(), e))
            .collect::<Result<Vec<_>, _>>()?;
        for &(pair, mask) in pairs {
            let env = self.deployment(protocol, mask)?;
            let (mut mean, mut max) = (0.0, 0.0f64);
            for states in &recorded {
                let [a, b] = [CommandOrder::DynThenPol, CommandOrder::PolThenDyn].map(|order| {
                    arms::ordered_compose(&self.fits, mask, order)
                        .and_then(|arm| open_loop_commands(&env, states, &arm.correction))
                });
                let d = command_distance(&a?, &b?);
                mean += d.mean_command_l2 / recorded.len() as f64;
                max = max.max(d.max_command_l2);
            }
            result.extras.insert(stress_key(pair, "l2"), mean);
            result.extras.insert(stress_key(pair, "max_l2"), max);
        }
        Ok(())
    }

    /// Every residual arm on each held-out mix of `mixes`, with no arms of the kind's own.
    pub(super) fn run_mixes(
        &mut self,
        protocol: &Protocol,
        seed: u64,
        mixes: &[Mask],
        result: &mut SeedResult,
    ) -> Result<(), EvalError> {
        for &mask in mixes {
            self.run_mix(protocol, seed, mask, result, &mut |_, _| Ok(Vec::new()))?;
        }
        Ok(())
    }

    /// Every residual arm on the held-out mix `mask`, then the kind's `more` arms on the same
    /// deployment and episodes, recorded into `result`.
    pub(super) fn run_mix(
        &mut self,
        protocol: &Protocol,
        seed: u64,
        mask: Mask,
        result: &mut SeedResult,
        more: &mut MoreArms<'_>,
    ) -> Result<(), EvalError> {
        let mut env = self.deployment(protocol, mask)?;
        let episodes = self.episodes.clone();
        let diverged = &mut result.diverged;
        // Every scoring of the mix, in order.
        let log: RefCell<Vec<Arc<Scored>>> = RefCell::new(Vec::new());
        let deployment = self.deployment_key(protocol, mask);
        let perception = &mut self.perception;
        let controller = self.controller.clone();
        let mut score = |correction: &Correction| -> Result<Arc<Scored>, EvalError> {
            let scored = score(
                &deployment,
                &mut env,
                perception.as_mut(),
                controller.as_ref(),
                correction,
                &episodes,
            )?;
            diverged.extend(scored.diverged.iter().cloned());
            log.borrow_mut().push(scored.clone());
            Ok(scored)
        };
        // An arm's scoring: the best of the scorings since the last arm (best single scores
        // every candidate and keeps the first best; the others score once).
        let mut seen = 0;
        let mut chosen = |log: &RefCell<Vec<Arc<Scored>>>| -> Arc<Scored> {
            let log = log.borrow();
            let best = log[seen..]
                .iter()
                .fold(None::<&Arc<Scored>>, |best, e| match best {
                    Some(b) if b.success >= e.success => Some(b),
                    _ => Some(e),
                })
                .cloned()
                .expect("every arm scores at least once");
            seen = log.len();
            best
        };
        let mut scored: Vec<(ArmKind, Arc<Scored>)> = Vec::new();
        let looping = span(closed_loop(ArmKind::ZeroShot));
        score(&Correction::identity())?;
        scored.push((ArmKind::ZeroShot, chosen(&log)));
        drop(looping);
        let looping = span(closed_loop(ArmKind::BestSingle));
        arms::best_single(
            &self.fits,
            &mut |candidate: &Arm| -> Result<f64, EvalError> {
                Ok(score(&candidate.correction)?.success)
            },
        )?;
        drop(looping);
        scored.push((ArmKind::BestSingle, chosen(&log)));
        let average = arms::param_average(&self.fits)?;
        let looping = span(closed_loop(ArmKind::ParamAverage));
        score(&average.correction)?;
        scored.push((ArmKind::ParamAverage, chosen(&log)));
        drop(looping);
        let composed = arms::compose(&self.fits, mask)?;
        let looping = span(closed_loop(ArmKind::Compose));
        score(&composed.correction)?;
        scored.push((ArmKind::Compose, chosen(&log)));
        drop(looping);

        // The few-shot estimate and the oracle probe the deployed mix itself, each with its
        // own stream for this mix.
        let estimate = fewshot_estimate(&mut self.probes, &self.fits, protocol, seed, mask)?;
        let fewshot = arms::compose_fewshot(&self.fits, estimate.theta)?;
        let looping = span(closed_loop(ArmKind::ComposeFewshot));
        score(&fewshot.correction)?;
        scored.push((ArmKind::ComposeFewshot, chosen(&log)));
        drop(looping);
        let oracle_fit = oracle_fit_once(
            &mut self.probes,
            self.sensing.as_ref(),
            protocol,
            seed,
            mask,
        )?;
        let oracle_mix = oracle_fit.dynamics_choice.mix;
        let oracle = arms::oracle_mixed(&oracle_fit)?;
        let looping = span(closed_loop(ArmKind::OracleMixed));
        score(&oracle.correction)?;
        scored.push((ArmKind::OracleMixed, chosen(&log)));
        drop(looping);
        {
            let _own = span("the kind's own arms (fits and closed loops)");
            scored.extend(more(&self.fits, &mut score)?);
        }

        for (arm, scored) in scored {
            result.record(arm, mask, scored.success, &scored.episodes);
            let stats = scored.stats;
            // Only a perception that estimates (vision) has anything to report.
            if let Some(error) = stats.mean_error() {
                result
                    .extras
                    .insert(localization_key(arm, mask), 100.0 * error);
                result.extras.insert(
                    localization_kept_key(arm, mask),
                    stats.kept as f64 / stats.estimates as f64,
                );
            }
            if let Some(sensing) = &self.sensing {
                result
                    .extras
                    .extend(perception_extras(&stats, sensing, &format!("{arm}_{mask}")));
            }
        }
        for factor in self.fits.generators.factors() {
            result.extras.insert(
                format!("fewshot_theta_{factor}_{mask}"),
                estimate.theta.get(factor),
            );
        }
        result
            .extras
            .insert(format!("oracle_mix_{mask}"), oracle_mix);
        Ok(())
    }

    /// Zero shot and the single's own inverse on each single-factor deployment.
    pub(super) fn singles(
        &mut self,
        protocol: &Protocol,
        diverged: &mut Vec<String>,
    ) -> Result<SinglesTable, EvalError> {
        let _singles = span("closed loops: singles (zero shot, own inverse)");
        let mut table = Vec::new();
        for &factor in protocol.factors().factors() {
            let mut env = self.deployment(protocol, factor.mask())?;
            let deployment = self.deployment_key(protocol, factor.mask());
            let own = arms::single(&self.fits, factor)?;
            let mut rate = |correction: &Correction| -> Result<f64, EvalError> {
                let scored = score(
                    &deployment,
                    &mut env,
                    self.perception.as_mut(),
                    self.controller.as_ref(),
                    correction,
                    &self.episodes,
                )?;
                diverged.extend(scored.diverged.iter().cloned());
                Ok(scored.success)
            };
            let zero_shot = rate(&Correction::identity())?;
            let own_inverse = rate(&own.correction)?;
            table.push((
                factor,
                SingleScores {
                    zero_shot,
                    own_inverse,
                },
            ));
        }
        Ok(table)
    }
}

/// The few-shot coordinates on the mix `mask`, probed from its own stream.
pub(super) fn fewshot_estimate(
    probes: &mut TaskProbes,
    fits: &SingleFits,
    protocol: &Protocol,
    seed: u64,
    mask: Mask,
) -> Result<FewShotEstimate, EvalError> {
    let _probing = span("few-shot probing and estimate");
    Ok(estimate_coordinates(
        &mut Deployment::new(probes, mask),
        fits,
        &settings(protocol).identify,
        &mut rng(seed, Purpose::FewShot(mask)),
    )?)
}

/// The dynamics single's fits this process made.
static DYNAMICS_FITS: Memo<DynamicsFit> = Memo::new(
    "dynamics-fits",
    "dynamics single's fit reused",
    "dynamics single's fit read from another process",
);

/// The oracle's fits this process made.
static ORACLE_FITS: Memo<OracleFit> = Memo::new(
    "oracle-fits",
    "oracle's fit reused",
    "oracle's fit read from another process",
);

/// What [`DYNAMICS_FITS`] and [`ORACLE_FITS`] did so far, added up.
pub(super) fn fit_counts() -> super::memo::ReuseCounts {
    let (d, o) = (DYNAMICS_FITS.counts(), ORACLE_FITS.counts());
    super::memo::ReuseCounts {
        computed: d.computed + o.computed,
        reused: d.reused + o.reused,
        shared: d.shared + o.shared,
    }
}

/// What decides a fit on the deployment `mask` of `spec` for `protocol`'s seed `seed`:
/// that deployment, the probe and identification settings (which fix the probe states along
/// the source solver's episodes from the seed's stream, and the fit's own stream), and the
/// perception the observation probes are made for.
fn fit_key(
    protocol: &Protocol,
    spec: &ResolvedSpec,
    sensing: Option<&Sensing>,
    seed: u64,
    mask: Mask,
    what: &str,
) -> String {
    let c = settings(protocol);
    format!(
        "{what} on {mask}\n{}\n{c:?}\nseed {seed}\nsensing {sensing:?}",
        deployment_key(
            &protocol.common.task,
            &protocol.env_options(),
            &spec.masked(mask)
        ),
    )
}

/// The oracle's fit on the mix `mask` ([`oracle_fit`]), fitted once per process for its
/// inputs however many arms, kinds or sweep cells deploy it.
fn oracle_fit_once(
    probes: &mut TaskProbes,
    sensing: Option<&Sensing>,
    protocol: &Protocol,
    seed: u64,
    mask: Mask,
) -> Result<Arc<OracleFit>, EvalError> {
    let key = fit_key(protocol, probes.spec(), sensing, seed, mask, "oracle");
    ORACLE_FITS.get_or_compute(&key, || oracle_fit(probes, protocol, seed, mask))
}

/// The oracle's fit on the mix `mask`, probed from its own stream.
pub(super) fn oracle_fit(
    probes: &mut TaskProbes,
    protocol: &Protocol,
    seed: u64,
    mask: Mask,
) -> Result<OracleFit, EvalError> {
    let _probing = span("oracle probing and fit");
    Ok(identify_oracle(
        &mut Deployment::new(probes, mask),
        &settings(protocol).identify,
        &mut rng(seed, Purpose::Oracle(mask)),
    )?)
}

/// The profile phase of an arm's closed loops.
pub(super) fn closed_loop(arm: ArmKind) -> String {
    format!("closed loops: {arm}")
}

/// The residual kind's arms (paper Table I), which the kinds without arms of their own
/// (residual, peg) report.
pub const RESIDUAL_ARMS: [ArmKind; 6] = [
    ArmKind::ZeroShot,
    ArmKind::BestSingle,
    ArmKind::ParamAverage,
    ArmKind::Compose,
    ArmKind::ComposeFewshot,
    ArmKind::OracleMixed,
];

/// One seed with no hooks: the fits, then every residual arm on each mix of `mixes`, with
/// `controller` acting in every closed loop ([`Scripted`] for the protocol's own run; the
/// probes and fits are always the scripted solver's, `Kind::run_seed_by`).
pub(super) fn residual_seed(
    protocol: &Protocol,
    seed: u64,
    mixes: &[Mask],
    controller: Arc<dyn MakeController>,
) -> Result<SeedResult, EvalError> {
    let mut fitted = Fitted::new_by(protocol, seed, controller)?;
    let mut result = fitted.seed_result(protocol, seed)?;
    fitted.run_mixes(protocol, seed, mixes, &mut result)?;
    Ok(result)
}

/// One seed's single-factor table with no hooks.
pub(super) fn residual_singles(protocol: &Protocol, seed: u64) -> Result<SinglesTable, EvalError> {
    Fitted::new(protocol, seed)?.singles(protocol, &mut Vec::new())
}
