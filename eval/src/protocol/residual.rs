//! The residual kind (paper Table I, DESIGN §4–§7) on the state stack: per seed, sample the
//! ShiftSpec, collect exact-reset probes along source solver trajectories, fit the
//! single-factor operators, and run every arm in closed loop on each held-out mix.

use std::cell::RefCell;
use std::fmt::Write as _;
use std::sync::Arc;

use csa_core::arms::{self, Arm, OracleFit};
use csa_core::identify::{
    FewShotEstimate, estimate_coordinates, identify_oracle, identify_singles_per_stream,
};
use csa_core::{
    ArmKind, Correction, Deployment, DynamicsCoords, Factor, Mask, ResolvedSpec, SingleFits,
};
use mujoco::Model;
use tasks::{ControlMode, ShiftedEnv};

use super::config::ResidualConfig;
use super::streams::{Purpose, episode_seeds, rng};
use super::{Kind, KindDoc, KindSettings, Protocol};
use crate::EvalError;
use crate::deploy::{CommandSpace, MakeController, Scripted, TaskProbes, run_episode_by};
use crate::perception::{Perception, PerceptionStats, Sensing, StatePerception, VisionPerception};
use crate::rules::{
    self, CALIBRATION_MAX_ZERO_SHOT, CALIBRATION_MIN_OWN_INVERSE, MAX_GAP_TO_ORACLE,
    MIN_GAIN_OVER_NON_COMPOSITIONAL, SingleScores, SinglesTable,
};
use crate::summary::{SeedResult, SingleArm, Summary, record_singles, single_key};

/// The residual kind.
#[derive(Debug, Clone, Copy)]
pub struct Residual;

/// The probe and identification settings every kind's table carries.
fn settings(protocol: &Protocol) -> &ResidualConfig {
    protocol.settings().residual()
}

pub(super) const ARMS: [ArmKind; 6] = [
    ArmKind::ZeroShot,
    ArmKind::BestSingle,
    ArmKind::ParamAverage,
    ArmKind::Compose,
    ArmKind::ComposeFewshot,
    ArmKind::OracleMixed,
];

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

/// A kind's own arms on one mix: given the singles' fits and a scorer that runs a correction
/// on the mix's deployment and episodes, their successes.
pub(super) type MoreArms<'a> = dyn FnMut(
        &SingleFits,
        &mut dyn FnMut(&Correction) -> Result<f64, EvalError>,
    ) -> Result<Vec<(ArmKind, f64)>, EvalError>
    + 'a;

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
        let mut probes = TaskProbes::collect(
            &protocol.common.task,
            scene.clone(),
            protocol.env_options(),
            &resolved,
            &episode_seeds(seed, Purpose::ProbeEpisodes, c.probe_episodes),
            c.probe_every,
            c.probe_noise,
        )?
        .in_coords(c.dynamics_coords);
        let kept_sensing = match &perceive {
            Perceive::State => None,
            Perceive::Vision(sensing) => Some(sensing.clone()),
        };
        let perception: Box<dyn Perception> = match perceive {
            Perceive::State => Box::new(StatePerception),
            Perceive::Vision(sensing) => {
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
        let fits = identify_singles_per_stream(
            &mut probes,
            &c.identify,
            &mut rng(seed, Purpose::Fit(Factor::Policy)),
            &mut rng(seed, Purpose::Fit(Factor::Dynamics)),
        )?;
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
        Ok(result)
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
        // Every scoring's success and what the perception measured in it, in order.
        let log: RefCell<Vec<(f64, PerceptionStats)>> = RefCell::new(Vec::new());
        let perception = &mut self.perception;
        let controller = self.controller.clone();
        let mut score = |correction: &Correction| -> Result<f64, EvalError> {
            let success = success_rate(
                &mut env,
                perception.as_mut(),
                controller.as_ref(),
                correction,
                &episodes,
                diverged,
            )?;
            log.borrow_mut().push((success, perception.take_stats()));
            Ok(success)
        };
        // Each arm's perception: the best of the scorings since the last arm (best single
        // scores every candidate and keeps the best; the others score once).
        let mut seen = 0;
        let mut sensed = |log: &RefCell<Vec<(f64, PerceptionStats)>>| -> PerceptionStats {
            let log = log.borrow();
            let best = log[seen..]
                .iter()
                .fold(None::<&(f64, PerceptionStats)>, |best, e| match best {
                    Some(b) if b.0 >= e.0 => Some(b),
                    _ => Some(e),
                })
                .map(|e| e.1)
                .unwrap_or_default();
            seen = log.len();
            best
        };
        let mut success = Vec::new();
        success.push((
            ArmKind::ZeroShot,
            score(&Correction::identity())?,
            sensed(&log),
        ));
        let (_, scores) = arms::best_single(&self.fits, &mut |candidate: &Arm| {
            score(&candidate.correction)
        })?;
        let best = scores.iter().copied().fold(0.0, f64::max);
        success.push((ArmKind::BestSingle, best, sensed(&log)));
        let average = arms::param_average(&self.fits)?;
        success.push((
            ArmKind::ParamAverage,
            score(&average.correction)?,
            sensed(&log),
        ));
        let composed = arms::compose(&self.fits, mask)?;
        success.push((ArmKind::Compose, score(&composed.correction)?, sensed(&log)));

        // The few-shot estimate and the oracle probe the deployed mix itself, each with its
        // own stream for this mix.
        let estimate = fewshot_estimate(&mut self.probes, &self.fits, protocol, seed, mask)?;
        let fewshot = arms::compose_fewshot(&self.fits, estimate.theta)?;
        success.push((
            ArmKind::ComposeFewshot,
            score(&fewshot.correction)?,
            sensed(&log),
        ));
        let oracle_fit = oracle_fit(&mut self.probes, protocol, seed, mask)?;
        let oracle = arms::oracle_mixed(&oracle_fit)?;
        success.push((
            ArmKind::OracleMixed,
            score(&oracle.correction)?,
            sensed(&log),
        ));
        let own = more(&self.fits, &mut score)?;
        // The kind's own arms score once each, in order.
        let rest: Vec<PerceptionStats> = log.borrow()[seen..].iter().map(|e| e.1).collect();
        for (k, (arm, value)) in own.into_iter().enumerate() {
            success.push((arm, value, rest.get(k).copied().unwrap_or_default()));
        }

        for (arm, value, stats) in success {
            result.record(arm, mask, value);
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
        for factor in Factor::ALL {
            result.extras.insert(
                format!("fewshot_theta_{factor}_{mask}"),
                estimate.theta.0[factor.index()],
            );
        }
        result
            .extras
            .insert(format!("oracle_mix_{mask}"), oracle_fit.dynamics_choice.mix);
        Ok(())
    }

    /// Zero shot and the single's own inverse on each single-factor deployment.
    pub(super) fn singles(
        &mut self,
        protocol: &Protocol,
        diverged: &mut Vec<String>,
    ) -> Result<SinglesTable, EvalError> {
        let mut table = Vec::new();
        for factor in Factor::ALL {
            let mut env = self.deployment(protocol, factor.mask())?;
            let perception = self.perception.as_mut();
            let controller = self.controller.as_ref();
            let zero_shot = success_rate(
                &mut env,
                perception,
                controller,
                &Correction::identity(),
                &self.episodes,
                diverged,
            )?;
            let own = arms::single(&self.fits, factor)?;
            let own_inverse = success_rate(
                &mut env,
                perception,
                controller,
                &own.correction,
                &self.episodes,
                diverged,
            )?;
            perception.take_stats();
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

/// One seed's deployment of a mix with the corrections of some arms, fitted exactly as the
/// protocol's runs fit them (what `csa rollout --config` records).
#[derive(Debug)]
pub struct DeployedArms {
    pub env: ShiftedEnv,
    pub corrections: Vec<(ArmKind, Correction)>,
    /// The seed's evaluation episodes.
    pub episodes: Vec<u64>,
    /// The perception of the protocol's closed loops.
    pub perception: Box<dyn Perception>,
}

/// The arms [`deployed_arms`] can build: those with one correction per mix.
pub const DEPLOYABLE: [ArmKind; 6] = [
    ArmKind::ZeroShot,
    ArmKind::ParamAverage,
    ArmKind::Compose,
    ArmKind::ComposeFewshot,
    ArmKind::VisionOracleObs,
    ArmKind::OracleMixed,
];

/// Fits seed `seed` of a protocol built on the residual probes and returns the deployment
/// of `mask` with each of `arms`' corrections. The mix must be one the protocol holds out.
pub fn deployed_arms(
    protocol: &Protocol,
    seed: u64,
    mask: Mask,
    arms_wanted: &[ArmKind],
) -> Result<DeployedArms, EvalError> {
    let kind = protocol.kind();
    if !kind.held_out().contains(&mask) {
        return Err(protocol.bad(
            "mix",
            format!(
                "{mask} is not one of this protocol's held-out mixes ({})",
                kind.held_out()
                    .iter()
                    .map(Mask::to_string)
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        ));
    }
    for arm in arms_wanted {
        if !DEPLOYABLE.contains(arm) || !kind.arms().contains(arm) {
            return Err(protocol.bad(
                "arm",
                format!(
                    "{arm} cannot be recorded for this protocol; choose from {}",
                    DEPLOYABLE
                        .iter()
                        .filter(|a| kind.arms().contains(a))
                        .map(|a| a.key())
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            ));
        }
    }
    let perceive = kind
        .sensing(protocol)
        .map_or(Perceive::State, Perceive::Vision);
    let mut fitted = Fitted::sensing(protocol, seed, perceive)?;
    let truth = fitted.true_pixel();
    let mut corrections = Vec::new();
    for &arm in arms_wanted {
        let correction = match arm {
            ArmKind::ZeroShot => Correction::identity(),
            ArmKind::ParamAverage => arms::param_average(&fitted.fits)?.correction,
            ArmKind::Compose => arms::compose(&fitted.fits, mask)?.correction,
            ArmKind::ComposeFewshot => {
                let estimate =
                    fewshot_estimate(&mut fitted.probes, &fitted.fits, protocol, seed, mask)?;
                arms::compose_fewshot(&fitted.fits, estimate.theta)?.correction
            }
            ArmKind::VisionOracleObs => {
                arms::vision_oracle_obs(&fitted.fits, mask, truth)?.correction
            }
            ArmKind::OracleMixed => {
                let oracle = oracle_fit(&mut fitted.probes, protocol, seed, mask)?;
                arms::oracle_mixed(&oracle)?.correction
            }
            _ => unreachable!("checked against DEPLOYABLE"),
        };
        corrections.push((arm, correction));
    }
    Ok(DeployedArms {
        env: fitted.deployment(protocol, mask)?,
        corrections,
        episodes: fitted.episodes.clone(),
        perception: fitted.perception,
    })
}

/// The few-shot coordinates on the mix `mask`, probed from its own stream.
fn fewshot_estimate(
    probes: &mut TaskProbes,
    fits: &SingleFits,
    protocol: &Protocol,
    seed: u64,
    mask: Mask,
) -> Result<FewShotEstimate, EvalError> {
    Ok(estimate_coordinates(
        &mut Deployment::new(probes, mask),
        fits,
        &settings(protocol).identify,
        &mut rng(seed, Purpose::FewShot(mask)),
    )?)
}

/// The oracle's fit on the mix `mask`, probed from its own stream.
pub(super) fn oracle_fit(
    probes: &mut TaskProbes,
    protocol: &Protocol,
    seed: u64,
    mask: Mask,
) -> Result<OracleFit, EvalError> {
    Ok(identify_oracle(
        &mut Deployment::new(probes, mask),
        &settings(protocol).identify,
        &mut rng(seed, Purpose::Oracle(mask)),
    )?)
}

/// The extras key of an arm's mean localization error (cm) on a mix.
pub fn localization_key(arm: ArmKind, mask: Mask) -> String {
    format!("localization_error_cm_{arm}_{mask}")
}

/// The extras key of the share of an arm's object estimates on a mix where the perception
/// kept its belief ([`PerceptionStats::kept`]).
pub fn localization_kept_key(arm: ArmKind, mask: Mask) -> String {
    format!("localization_kept_{arm}_{mask}")
}

/// The extras key of a goal statistic (`what`: `error_cm`, `kept`, `failure`, or
/// `from_<camera>`) of an arm on a mix, or of the source (`who` = `source`).
pub fn goal_key(what: &str, who: &str) -> String {
    format!("goal_{what}_{who}")
}

/// The extras key of the share of object estimates that camera `camera` localized, of an arm
/// on a mix or of the source.
pub fn localized_from_key(camera: &str, who: &str) -> String {
    format!("localization_from_{camera}_{who}")
}

/// The perception statistics beyond the object error and kept share, as extras suffixed
/// `who` (`<arm>_<mask>` or `source`): with several object cameras, the share of object
/// estimates each gave; with a localized goal, its error (cm), kept share, failure rate
/// (episodes in which no camera localized the marker) and the share each goal camera gave.
/// Nothing for one camera and no goal (stack-vision's perception).
pub(super) fn perception_extras(
    stats: &PerceptionStats,
    sensing: &Sensing,
    who: &str,
) -> Vec<(String, f64)> {
    let all = sensing.cameras();
    let index = |c: &String| all.iter().position(|a| a == c).expect("listed");
    let mut out = Vec::new();
    if sensing.object_cameras.len() > 1 && stats.estimates > 0 {
        for camera in &sensing.object_cameras {
            out.push((
                localized_from_key(camera, who),
                stats.by_camera[index(camera)] as f64 / stats.estimates as f64,
            ));
        }
    }
    if let Some(error) = stats.goal_mean_error() {
        let n = stats.goal_estimates as f64;
        out.push((goal_key("error_cm", who), 100.0 * error));
        out.push((goal_key("kept", who), stats.goal_kept as f64 / n));
        if let Some(rate) = stats.goal_failure_rate() {
            out.push((goal_key("failure", who), rate));
        }
        for camera in &sensing.goal_cameras {
            out.push((
                goal_key(&format!("from_{camera}"), who),
                stats.goal_by_camera[index(camera)] as f64 / n,
            ));
        }
    }
    out
}

/// The rules of every kind built on the residual probes: all three factors shifted, the
/// `pd_ee_delta_pose` controller, and probe settings (in the config's `table`) that give
/// probe states.
pub(super) fn validate_probes(protocol: &Protocol, table: &str) -> Result<(), EvalError> {
    if protocol.common.controller != ControlMode::PdEeDeltaPose {
        return Err(protocol.bad(
            "controller",
            "the state protocols remap TCP translations, so they need pd_ee_delta_pose",
        ));
    }
    validate_probes_in(protocol, table)
}

/// Why a protocol's dynamics `z` is the joint state, for the errors that follow from it.
fn joint_state_reason(protocol: &Protocol, table: &str) -> String {
    match CommandSpace::of(protocol.common.controller, DynamicsCoords::Command) {
        CommandSpace::Joint => format!("{} (joint-space commands)", protocol.common.controller),
        _ => format!("{table}.dynamics_coords = \"drive\" (the joint state)"),
    }
}

/// [`validate_probes`] for a kind whose operators work in whichever space its controller
/// commands ([`CommandSpace::of`]; the peg kind): the policy remap must cover that space's
/// arm entries; the joint space and the drive's coordinates (`dynamics_coords = "drive"`,
/// for `pd_ee_delta_pose` only) have no delay, configured or estimated (their `z` is the
/// joint state, which has no lead model, and a delay needs one); and each command sequence
/// is long enough to fit the remap at every lag the delay estimate tries.
pub(super) fn validate_probes_in(protocol: &Protocol, table: &str) -> Result<(), EvalError> {
    let c = settings(protocol);
    if c.dynamics_coords == DynamicsCoords::Drive
        && protocol.common.controller != ControlMode::PdEeDeltaPose
    {
        return Err(protocol.bad(
            &format!("{table}.dynamics_coords"),
            format!(
                "\"drive\" needs pd_ee_delta_pose commands: {} commands are the drive's \
                 setpoints already, so the dynamics works in them as it is",
                protocol.common.controller
            ),
        ));
    }
    let space = CommandSpace::of(protocol.common.controller, c.dynamics_coords);
    if let Some(policy) = &protocol.spec.policy {
        let dim = policy.dim();
        if dim != space.arm_dim() {
            let what = match space {
                CommandSpace::Tcp | CommandSpace::TcpDrive => "the TCP translation's 3 entries",
                CommandSpace::Joint => "the arm's 7 joint entries",
            };
            return Err(protocol.bad(
                "shift.policy",
                format!(
                    "the remap covers {dim} command entries, but {} commands remap {what}",
                    protocol.common.controller
                ),
            ));
        }
    }
    let identify = &c.identify;
    if space != CommandSpace::Tcp {
        let delayed = protocol
            .spec
            .dynamics
            .as_ref()
            .and_then(|d| d.delay.as_ref())
            .is_some_and(|delay| delay.bounds().1 > 0);
        if delayed {
            return Err(protocol.bad(
                "shift.dynamics.delay",
                format!(
                    "a delay needs a lead model of the TCP state, and {} has none",
                    joint_state_reason(protocol, table)
                ),
            ));
        }
        // A delay estimated where none is configured would fit a lead model too; and 7
        // remap entries leave few sequence steps per candidate lag for the estimate to
        // tell them apart.
        if identify.max_delay != 0 {
            return Err(protocol.bad(
                &format!("{table}.identify.max_delay"),
                format!(
                    "must be 0 because {} has no delay lead, so no delay may be estimated \
                     either (it is {})",
                    joint_state_reason(protocol, table),
                    identify.max_delay
                ),
            ));
        }
    }
    let needed = identify.max_delay + space.arm_dim() + 1;
    if identify.sequence_len < needed {
        return Err(protocol.bad(
            &format!("{table}.identify.sequence_len"),
            format!(
                "is {}, but fitting a {}-entry remap at every lag up to max_delay {} needs at \
                 least {needed} steps",
                identify.sequence_len,
                space.arm_dim(),
                identify.max_delay
            ),
        ));
    }
    if protocol.spec.mask() != Mask::ALL {
        return Err(protocol.bad(
            "shift",
            format!(
                "a residual protocol shifts all three factors, this one only {}",
                protocol.spec.mask()
            ),
        ));
    }
    for (field, value) in [
        (format!("{table}.probe_episodes"), c.probe_episodes),
        (format!("{table}.probe_every"), c.probe_every),
    ] {
        if value == 0 {
            return Err(protocol.bad(&field, "must be at least 1"));
        }
    }
    Ok(())
}

/// Success rate of `correction` on a deployment over the seed's episodes; diverged episodes
/// are failures and their reasons are kept.
pub(super) fn success_rate(
    env: &mut ShiftedEnv,
    perception: &mut dyn Perception,
    controller: &dyn MakeController,
    correction: &Correction,
    seeds: &[u64],
    diverged: &mut Vec<String>,
) -> Result<f64, EvalError> {
    let mut wins = 0;
    for &s in seeds {
        let episode = run_episode_by(env, perception, controller, correction, s)?;
        if let Some(reason) = episode.diverged {
            diverged.push(format!("episode {s}: {reason}"));
        }
        wins += usize::from(episode.success);
    }
    Ok(wins as f64 / seeds.len() as f64)
}

impl KindSettings for ResidualConfig {
    fn residual(&self) -> &ResidualConfig {
        self
    }

    fn residual_mut(&mut self) -> &mut ResidualConfig {
        self
    }
}

impl Kind for Residual {
    const NAME: &'static str = "residual";
    type Config = ResidualConfig;

    fn validate(&self, protocol: &Protocol, _: &ResidualConfig) -> Result<(), EvalError> {
        validate_probes(protocol, "residual")
    }

    fn arms(&self) -> &'static [ArmKind] {
        &ARMS
    }

    fn run_seed(
        &self,
        protocol: &Protocol,
        _: &ResidualConfig,
        seed: u64,
        mixes: &[Mask],
    ) -> Result<SeedResult, EvalError> {
        let mut fitted = Fitted::new(protocol, seed)?;
        let mut result = fitted.seed_result(protocol, seed)?;
        for &mask in mixes {
            fitted.run_mix(
                protocol,
                seed,
                mask,
                &mut result,
                &mut |_, _| Ok(Vec::new()),
            )?;
        }
        Ok(result)
    }

    fn singles(
        &self,
        protocol: &Protocol,
        _: &ResidualConfig,
        seed: u64,
    ) -> Result<SinglesTable, EvalError> {
        Fitted::new(protocol, seed)?.singles(protocol, &mut Vec::new())
    }

    fn doc(&self) -> KindDoc {
        let mut preamble = format!(
            "# Residual CSA: StackCube, PickCube, PushCube\n\n\
             Generated by `cargo xtask reproduce` from `results/<protocol>/main/summary.json`; do not edit.\n\
             Every number in the *ours* columns is measured by this code on MuJoCo 2.2.2; the *paper* column is\n\
             the paper's (ManiSkill, PhysX). Arms, statistics and the Go/No-Go rule are those of DESIGN §5–§7:\n\
             mean success over seeds, 95% bootstrap percentile CI over seed means, Student-t CI, GO when\n\
             compose is within {:.0} pp of the oracle and ≥ {:.0} pp above the best non-compositional arm.\n\n\
             The residual improvement ratio is the share of the one-step next-state mismatch between the\n\
             dynamics-shifted and the source simulation that the action correction removes on the dynamics\n\
             single's validation probes: 1 − error(corrected) / error(uncorrected), at the selected\n\
             `(ridge, mix)`.\n\n",
            100.0 * MAX_GAP_TO_ORACLE,
            100.0 * MIN_GAIN_OVER_NON_COMPOSITIONAL,
        );
        preamble += REVISIONS;
        preamble += DIFFERENCES;
        preamble += ROBUSTNESS;
        KindDoc {
            file: "CSA_RESIDUAL.md",
            preamble,
        }
    }

    fn doc_section(&self, summary: &Summary, protocol: &Protocol, _: &ResidualConfig) -> String {
        section(summary, protocol)
    }
}

/// The record DESIGN §3 asks for when a frozen choice changes: what changed, why, and what
/// had been seen. History, not results; every number in it was printed by the commands it
/// names.
const REVISIONS: &str = "\
## Revisions

- **Revision 1** (first session). Dynamics single: arm servo stiffness ×0.2 (kp and kv of every \
arm actuator). It failed the calibration rule: own inverse 0.70 / 0.23 / 0.00 on \
StackCube / PickCube / PushCube. The held-out results were run and seen (compose 0.70 / 0.23 / \
0.00, oracle 0.27 / 0.09 / 0.00, few-shot θ_pol 0.04–0.2).
- **Revision 2** (2026-12-13). Decided on single-factor and training-mask results only, then every \
protocol was rerun:
  - Dynamics single: arm actuator *gain* ×0.98 (`gainprm` only), so each joint settles at 98% of \
its target. The slowed servo of revision 1 carries lag from step to step that a one-step model \
of `z` cannot see: its fitted inverse over-drives the arm, while a fixed ×2 on the motion \
entries restores 7 of 8 StackCube episodes. A gain error is quasi-static. `csa calibrate --seeds \
0..6` on the three configs: dynamics zero shot 0.13 / 0.21 / 0.00, own inverse 0.96 / 1.00 / 1.00.
  - `z` gained the TCP orientation (approach-axis tilt and yaw), and the dynamics correction \
ranges over the TCP translation and rotation, not the gripper (`ProbeSource::corrected_dim`). \
Revision 1 corrected translation only, so an arm-level shift could still leave the gripper \
misaligned for the grasp.
  - Few-shot reads θ_pol from a command-sequence probe and θ_dyn from transitions sent through \
the measured remap's inverse. On the training masks θ̂ went from (0, 0.63–0.91, 0.02–0.53) on \
the policy single to (0, 1.00, 0.00).
  - The oracle probes its dynamics through its own remap's inverse, so its model is fitted where \
it is used, and both halves of a probe pair answer the same action.
- **Revision 3** (2026-12-13, after revision 2's held-out results were seen: compose 0.97 / 1.00 / \
0.89, oracle 0.88 / 0.93 / 0.73). The oracle's correction paired its shifted model, fitted on its \
own probes, with the source model of the singles, fitted on other probes, and its `(ridge, mix)` \
was selected with a third. It now uses the source model fitted on its own pairs, as the dynamics \
single does. Only the oracle's code changed; the other arms gave the same means as in \
revision 2, and the oracle rose to 0.97 / 1.00 / 0.89, which closed compose's lead over it. The \
ShiftSpec, seeds and settings are unchanged, and every protocol was rerun.
- **Revision 4** (2026-12-16: the physics and the random streams; decided on single-factor \
results only, then every protocol was rerun). \
(1) *Physics.* The arm drive is ManiSkill's PhysX law computed in code (`tasks::sim::ArmDrive`): \
the whole force `kp·(g·q* − q) − kd·q̇` is clamped per 10 ms and solved implicitly in \
sub-iterations; gravity compensation removes gravity only; PickCube and PushCube use the \
camera-less `panda`; Euler integration. Against recorded ManiSkill responses (`csa conformance`) \
the worst TCP error fell from 203 mm (issue 9's measurement of the old drive) to 2.4 mm. `actuator_gain` now scales the drive's setpoint \
and `joint_damping` its damping inside the clamp. \
(2) *Streams.* Revision 3 continued one random stream from the policy fit into the dynamics fit, \
then into each mix's few-shot estimate and oracle in turn, so a mix's oracle depended on the \
mixes before it. Every stream is now derived from the seed and its purpose (the dynamics fit, \
and the few-shot estimate and the oracle per mix); the sampled ShiftSpec, the probe and episode \
states and the policy fit keep revision 3's streams. \
(3) *PushCube's dynamics single.* Under the new physics, ×0.98 no longer met the calibration rule \
on the calibration seeds (own inverse mean 0.71). Re-chosen from singles alone (`csa calibrate`, \
seeds 0–5): ×0.9825 zero shot 0.00 / own inverse 0.96, ×0.985 0.00 / 1.00, ×0.9875 0.42 / 1.00, \
×0.99 0.79 / 1.00; ×0.985, the middle of that band, is frozen. StackCube (0.00 / 1.00) and \
PickCube (0.21 / 1.00) keep ×0.98. Seeds and the other settings are unchanged.
- **Revision 5** (2026-12-16: the dynamics operator across magnitudes; decided on single-factor \
results only, the robustness sweeps below, then every protocol was rerun). \
(1) *State.* `z` is the robot's own state: the TCP pose, the gripper opening and the TCP's \
velocity times the control step; the object centres left it. The drive lags (its \
damping-to-stiffness ratio is 0.1 s, two control steps), so the next state depends on the \
motion under way, which revision 4's `z` could not see; the objects' rows and columns added \
variance but no information the arm's rows lack (`eval/examples/dynamics_features.rs` compares \
feature sets). \
(2) *Ridge grid.* The action solve's candidate ridges gained 1e-8 and 1e-6 (they were 1e-4, \
1e-2, 1), so a validation split that wants the full least-squares action can choose it. \
(3) *Magnitudes.* Own inverse of the gain single, revision 4's method → revision 5's, seeds \
0–5 (`csa sweep`): StackCube ×0.96 0.50 → 0.96, ×0.97 0.67 → 1.00; PickCube ×0.95 0.12 → 0.92, \
×0.96 0.62 → 1.00; PushCube ×0.97 0.12 → 0.88, ×0.98 0.71 → 1.00. Each gain was re-chosen as \
the middle of its band where the rule holds: StackCube ×0.97 (band ×0.96–×0.98), PickCube \
×0.97 (band ×0.95–×0.98, middle ×0.965), PushCube ×0.98 (band ×0.975–×0.985). Seeds, episode \
counts, probe settings and the other factors are unchanged.
- **Revision 6** (2026-12-17 and 18: the dynamics operator in the drive's coordinates; decided \
on single-factor results only, the sweeps in `results/<protocol>/calibration/drive-coordinates.md`, \
then the three protocols were rerun with their robustness sweeps). \
(1) *Coordinates* (`residual.dynamics_coords = \"drive\"`). The dynamics operator is fitted and \
solved in the drive's coordinates: `z` is the joint state (the joint positions, the gripper \
opening and the joint velocities times the control step) and its action the joint targets the \
controller's IK makes of the TCP command, then the gripper entry; a corrected target goes back \
to a TCP delta through forward kinematics (`eval::deploy::CommandSpace::TcpDrive`). A setpoint \
gain multiplies those targets and a damping factor adds a torque linear in the joint \
velocities, so both are affine there, while in the TCP state they pull by amounts that bend \
with the arm's configuration. It is still an affine one-step model whose generator lives on the \
dynamics block and composes additively; the oracle and few-shot fit the same class in the same \
coordinates. \
(2) *Model ridge* 1e-2 → 1e-4. In these coordinates the velocity entries are about 1e-3 and the \
targets nearly collinear with the joints, so 1e-2 shrank the coefficients a damping correction \
needs (PushCube damping ×4 / ×6: 0.62 / 0.00 at 1e-2, 1.00 / 1.00 at 1e-4 and 1e-6; 1e-4 and 1e-6 \
differ by at most one episode in four per cell, 1e-4 ahead at the extremes). \
(3) *No delay estimated* (`identify.max_delay = 0`): the drive's `z` has no delay lead; a delay \
in these coordinates is refused by name. \
(4) *Magnitudes.* Own inverse, revision 5 → revision 6, seeds 0–5: StackCube gain ×0.94 / ×0.95 \
0.46 / 0.71 → 0.79 / 0.92, damping ×6 / ×8 0.58 / 0.33 → 0.75 / 0.62; PickCube ×0.92 / ×0.94 \
0.54 / 0.75 → 0.75 / 0.88, damping ×4 0.88 → 0.96; PushCube ×0.92 / ×0.95 / ×0.97 0.04 / 0.33 / \
0.88 → 0.92 / 1.00 / 1.00, damping ×4 / ×6 / ×8 0.79 / 0.08 / 0.00 → 1.00 / 1.00 / 0.96. PushCube's \
gain was re-chosen as the measured value nearest the middle of its new band (×0.92–×0.985): \
×0.95. PickCube's band is unchanged (×0.95–×0.98) and keeps ×0.97. StackCube's band widens from \
×0.96–×0.98 to ×0.95–×0.98, whose middle lies between ×0.96 and ×0.97, so it keeps ×0.97; it was \
rerun a day after the other two (2026-12-18), with its two phase diagrams. \
(5) *The other protocols* built on these probes (vision, PickCube L1 and P1, BC, IGA, and the \
delay protocols, whose delay lead needs the TCP state) keep revision 5's command coordinates \
until each is calibrated in these on its singles and rerun. peg-pose7's gain single was tried here \
and gained nothing (own inverse 0.75 / 0.83 / 0.92 / 0.96 at ×0.975 / ×0.98 / ×0.985 / ×0.99, \
against 0.62 / 0.83 / 0.96 / 1.00; `results/peg-pose7/calibration/drive-coordinates.md`), so it \
keeps the command's: peg-joint8, natively in joint coordinates, has the same band (×0.985–×0.99), \
so the peg's 3 mm clearance, not the coordinates, ends it. The code's `METHOD_REVISION` stays 5: the coordinates are a \
config setting, and a config without it computes the same bytes as before (checked on \
stack-residual's seed 0).

";

/// What the robustness sweeps of each section show, and why their bands end where they do.
/// Every number was printed by the commands it names, on seeds 0–5 (4 episodes each).
const ROBUSTNESS: &str = "\
## Dynamics robustness

Every held-out mix contains the dynamics factor, so every GO below rests on the dynamics \
single's own inverse. Each protocol's section ends with its robustness sweeps \
(`csa sweep --config configs/<protocol>.toml --planned`): each dynamics family alone, at each \
magnitude, on the single-factor deployments.

**The ceiling.** The drive is ManiSkill's PhysX law (stiffness 1000, damping 100, ±100 N·m per \
joint) behind `pd_ee_delta_pose`, whose action is bounded (0.1 m per position entry, 0.1 rad of \
rotation per step). A drive shift is undone exactly by an action whose IK target is \
`(q* + (d − 1)·c·q̇ / k) / g` for a setpoint gain `g` and a damping factor `d`: the drive then \
gets the source's setpoint and damping torque. This *exact inverse* knows the shift, so it is \
no arm; clipped to the action bound it is the ceiling of any one-step action correction. Its \
success, and the share of steps on which it needed more than the bound \
(`cargo run --release -p eval --example dynamics_gap -- CONFIG SEED GAIN DAMPING exact`, \
`eval::ceiling`). For a gain it is exact: on a StackCube episode it takes the one-step TCP error \
of ×0.95 from 11 mm to 0.03 mm. For damping it is first order (it cancels the extra damping \
torque at the step's initial velocity, and the velocity changes within the step): it removes \
about half the one-step error at ×4, so its damping rows are a floor under the ceiling:

| single | StackCube | PickCube | PushCube |
| --- | --- | --- | --- |
| gain ×0.96 | 1.00 (28%) | 1.00 (18%) | 1.00 (0%) |
| gain ×0.95 | 0.92 (43%) | 0.92 (30%) | 1.00 (0%) |
| gain ×0.94 | 0.79 (55%) | 0.88 (41%) | 1.00 (2%) |
| gain ×0.92 | 0.58 (77%) | 0.75 (62%) | 1.00 (30%) |
| gain ×0.90 | 0.17 (91%) | 0.46 (91%) | 0.38 (94%) |
| damping ×4 | 0.92 (51%) | 0.88 (44%) | 1.00 (37%) |
| damping ×6 | 0.79 (70%) | 0.62 (72%) | 1.00 (67%) |
| damping ×8 | 0.58 (80%) | 0.50 (84%) | 0.75 (84%) |
| damping ×12 | 0.33 (90%) | 0.12 (90%) | 0.12 (87%) |
| damping ×18 | 0.04 (94%) | — | — |

**The drive's coordinates (revision 6).** Own inverse of the dynamics single in revision 5's \
command coordinates → revision 6's drive coordinates (seeds 0–5; zero shot, which does not \
depend on them, beside; `results/<protocol>/calibration/drive-coordinates.md` has every cell \
and both ridges):

| single | StackCube zero | StackCube own | PickCube zero | PickCube own | PushCube zero | PushCube own |
| --- | --- | --- | --- | --- | --- | --- |
| gain ×0.90 | 0.00 | 0.00 → 0.12 | 0.00 | 0.17 → 0.42 | 0.00 | 0.04 → 0.58 |
| gain ×0.92 | 0.00 | 0.04 → 0.58 | 0.00 | 0.54 → 0.75 | 0.00 | 0.04 → 0.92 |
| gain ×0.94 | 0.00 | 0.46 → 0.79 | 0.00 | 0.75 → 0.88 | 0.00 | 0.08 → 1.00 |
| gain ×0.95 | 0.00 | 0.71 → 0.92 | 0.00 | 0.92 → 0.92 | 0.00 | 0.33 → 1.00 |
| gain ×0.96 | 0.00 | 0.96 → 1.00 | 0.00 | 1.00 → 1.00 | 0.00 | 0.50 → 1.00 |
| gain ×0.97 | 0.00 | 1.00 → 1.00 | 0.00 | 1.00 → 1.00 | 0.00 | 0.88 → 1.00 |
| gain ×0.98 | 0.00 | 1.00 → 1.00 | 0.21 | 1.00 → 1.00 | 0.00 | 1.00 → 1.00 |
| damping ×3 | 0.67 | 0.92 → 0.96 | 0.50 | 1.00 → 1.00 | 0.08 | 1.00 → 1.00 |
| damping ×4 | 0.42 | 0.92 → 0.92 | 0.21 | 0.88 → 0.96 | 0.00 | 0.79 → 1.00 |
| damping ×6 | 0.00 | 0.58 → 0.75 | 0.04 | 0.50 → 0.62 | 0.00 | 0.08 → 1.00 |
| damping ×8 | 0.00 | 0.33 → 0.62 | 0.00 | 0.21 → 0.54 | 0.00 | 0.00 → 0.96 |
| damping ×12 | 0.00 | 0.00 → 0.38 | 0.00 | 0.04 → 0.12 | 0.00 | 0.00 → 0.29 |
| damping ×18 | 0.00 | 0.00 → 0.00 | — | — | — | — |

Wherever the rule now fails, the drive's operator is within one episode in 24 of the clipped \
exact inverse above, or better: StackCube 0.79 / 0.58 / 0.12 at ×0.94 / ×0.92 / ×0.90 against 0.79 / 0.58 / \
0.17, PickCube 0.88 / 0.75 / 0.42 against 0.88 / 0.75 / 0.46, PushCube 0.58 at ×0.90 against \
0.38; damping StackCube 0.75 / 0.62 / 0.38 at ×6 / ×8 / ×12 against the first-order inverse's \
0.79 / 0.58 / 0.33, PickCube 0.62 / 0.54 / 0.12 against 0.62 / 0.50 / 0.12, PushCube 0.29 at ×12 \
against 0.12. (The clipped exact inverse is one action per step within the bound, not the best \
sequence of them, so an operator can pass it where the bound binds, as on PushCube at ×0.90.)

**Where the bands end, and why.** The sections below show each protocol's sweeps in the \
drive's coordinates (revision 6); revision 5's are the left-hand numbers of the table above.

- *Actuator gain.* Above ×0.98 (×0.99) the single does not hurt enough (zero shot 0.79–1.00). \
Below, StackCube's and PickCube's bands end where the ceiling does: under ×0.95 no action within \
the bound can give the drive the source's setpoint often enough (the ceiling is 0.79 / 0.88 at \
×0.94, with 55% / 41% of steps past the bound, and 0.17 / 0.46 at ×0.90), and in the drive's \
coordinates our operator reaches it. PushCube's moves are slow, so its ceiling stays at 1.00 down \
to ×0.92, and so does its band in the drive's coordinates (×0.92–×0.985; 0.92 at ×0.92); at \
×0.90 the bound binds on 94% of steps. In revision 5's coordinates PushCube's band was \
×0.975–×0.985 and StackCube's ended at ×0.96: an affine model of the TCP state does not carry \
the gain's configuration-dependent pull.
- *Joint damping* hurts (zero shot ≤ 0.30) from ×6 on StackCube, ×4 on PickCube and ×3 on \
PushCube; the sweeps reach at least three times that (×18 on StackCube, ×12 on PickCube and \
PushCube). In the drive's coordinates the rule holds on PickCube at ×4 (0.96) and on PushCube \
from ×3 to ×8 (1.00 to ×6, 0.96 at ×8). Beyond, and on StackCube wherever damping hurts, the operator is at the \
first-order inverse (see the paragraph above; within one episode in 24 at StackCube ×18, 0.00 \
against 0.04), whose damping torque of a moving arm needs more setpoint than the bound allows on \
70–94% of steps. That inverse is first order, so whether a longer-horizon correction could do \
better there is open.
- *Object mass and friction* hurt nowhere in the range swept (mass ×0.25–×10, friction \
×0.2–×2) except mass ×10 on StackCube and PickCube (zero shot 0.50 / 0.67, own inverse 0.58 / \
0.67), which is not enough to hurt by the rule, and which the dynamics correction hardly moves \
(two episodes in 24 on StackCube, none on PickCube): `z` holds the robot, not the objects. The drive carries a cube of any of these masses.

**Tried on the singles and not adopted** (revision 5's command coordinates; own inverse, seeds \
0–5; revision 5's is StackCube \
×0.92 / ×0.95 / ×0.97 0.04 / 0.71 / 1.00, damping ×4 / ×6 0.92 / 0.58; PushCube 0.04 / 0.33 / \
0.88, damping ×4 / ×6 0.79 / 0.08). Matching only the TCP position rows in the action solve: \
PushCube 0.04 / 0.42 / 0.96. A ridge on standardized features (scale-free, intercept not \
penalized), 1e-6 to 1e-2: PushCube 0.04–0.08 / 0.33–0.42 / 0.88. The arm's joint positions \
added to `z` with that ridge, the solve matching the pose and gripper rows: PushCube 0.17 / \
0.88 / 1.00, damping 0.88 / 0.83, but StackCube 0.17 / 0.42 / 0.96, damping 0.88 / 0.62, and \
PickCube ×0.95 0.92 → 0.88; with four times the probes, PushCube ×0.95 1.00 and StackCube ×0.95 \
0.33. The source's response to the solver's own (noise-free) action at every probe state \
added to the fits' training pairs, as the delay lead's model has it: PushCube 0.04 / 0.25 / \
0.88. Iterated identification (one round: probe states added along the dynamics single's own \
corrected closed loop on the probe episodes, then every fit again; an experiment not kept in \
the code): PushCube 0.12 / 0.42 / 0.92, damping ×4 / ×6 1.00 / 0.33, but StackCube ×0.95 \
0.71 → 0.54. No variant raised every task. What they shared is the action: every one kept the \
TCP command as the operator's action, so the shift stayed a state-dependent function of it. \
Revision 6 changed the action instead (the drive's targets) and raised every task.

";

/// Why our numbers can differ from the paper's; read beside the tables below.
const DIFFERENCES: &str = "\
## Where ours differ from the paper, and why we think so

- **Non-compositional arms are lower** (the paper's best single is 0.33 on StackCube and \
PickCube and 0.67 on PushCube; its StackCube zero shot is 0.33 too). Our calibration rule makes every single hurt on its \
own (zero shot ≤ 0.30), so each held-out mix holds at least two factors that each break the \
solver, and no single inverse or average can fix both. The paper's non-compositional arms \
succeeding on one mix in three suggests that one of its factors hardly hurt by itself.
- **The selected dynamics mix is near 1 on every task** (the paper: near 1 on StackCube, 0 on \
PickCube). Our dynamics single is a gain error of the drive, and with the velocity in `z` (and \
from revision 6, in the drive's coordinates) the one-step residual model corrects it well enough \
that the validation probes keep the whole correction.
- **The residual improvement ratio is higher** (the paper: 0.35 on StackCube), for the same reason: \
the one-step model explains most of this shift's next-state mismatch.
- Physics and controllers are ours on MuJoCo 2.2.2 (DESIGN §2–§3), not ManiSkill on PhysX, and the \
solver's step budgets are those the task files state, so success rates are not comparable to the \
second decimal.

";

fn fmt_opt(x: Option<f64>) -> String {
    x.map_or("—".to_string(), |v| format!("{v:.2}"))
}

/// Single-factor means over the first `n` seeds, per factor (`None` where a seed lacks one).
fn singles_over(summary: &Summary, n: usize) -> Vec<(Factor, Option<f64>, Option<f64>)> {
    let mean = |key: String| {
        summary
            .extras_per_seed
            .get(&key)
            .filter(|v| n > 0 && v.len() >= n)
            .map(|v| v[..n].iter().sum::<f64>() / n as f64)
    };
    Factor::ALL
        .into_iter()
        .map(|f| {
            (
                f,
                mean(single_key(f, SingleArm::ZeroShot)),
                mean(single_key(f, SingleArm::OwnInverse)),
            )
        })
        .collect()
}

fn rule_met(table: &[(Factor, Option<f64>, Option<f64>)]) -> bool {
    table.iter().all(|(_, z, o)| match (z, o) {
        (Some(zero_shot), Some(own_inverse)) => SingleScores {
            zero_shot: *zero_shot,
            own_inverse: *own_inverse,
        }
        .meets_rule(),
        _ => false,
    })
}

/// A single-factor mean, bold when it breaks the rule.
fn mark(value: Option<f64>, zero_shot: bool) -> String {
    match value {
        Some(v)
            if (zero_shot && !rules::single_hurts(v))
                || (!zero_shot && !rules::single_restored(v)) =>
        {
            format!("**{v:.2}**")
        }
        other => fmt_opt(other),
    }
}

/// The `[shift]` tables of the config file, comments included, for the frozen doc: from
/// `[shift]` to the next table that is not part of it.
fn shift_text(protocol: &Protocol) -> String {
    let Ok(text) = std::fs::read_to_string(&protocol.path) else {
        return protocol.spec.to_toml_string().unwrap_or_default();
    };
    let mut lines = Vec::new();
    let mut inside = false;
    for line in text.lines() {
        let trimmed = line.trim_start();
        if trimmed.starts_with('[') {
            inside = trimmed.starts_with("[shift]") || trimmed.starts_with("[shift.");
        }
        if inside {
            lines.push(line);
        }
    }
    // Comments after the last shift table introduce the table that follows it.
    while lines
        .last()
        .is_some_and(|l| l.trim().is_empty() || l.trim_start().starts_with('#'))
    {
        lines.pop();
    }
    lines.iter().map(|l| format!("{l}\n")).collect()
}

/// One protocol's section: the single-factor calibration table, the arm table with the
/// paper's numbers, and the decision.
pub(super) fn section(summary: &Summary, protocol: &Protocol) -> String {
    let paper = &protocol.paper;
    let mut out = String::new();
    let _ = writeln!(out, "## {}\n", summary.protocol);
    out += &calibration_part(summary, protocol);
    out += &arm_table(summary, protocol);
    let extra = |k: &str| summary.extras_mean.get(k).copied();
    if let (Some(c), Some(o)) = (
        summary.arms.get(&ArmKind::Compose),
        summary.arms.get(&ArmKind::OracleMixed),
    ) && c.success_mean > o.success_mean + MAX_GAP_TO_ORACLE
    {
        let _ = writeln!(
            out,
            "\nCompose beats the oracle by {:+.0} pp: the oracle, fitted directly on each mix, is not an upper bound here, so the \"within {:.0} pp of the oracle\" half of the rule is met trivially.",
            100.0 * (c.success_mean - o.success_mean),
            100.0 * MAX_GAP_TO_ORACLE
        );
    }
    let _ = writeln!(
        out,
        "\nDecision: **{}** (per-seed GO rate {:.2}; paper: GO). Selected dynamics mix, mean over seeds: {}; ridge: {}. Residual improvement ratio (share of the one-step next-state mismatch removed by the action correction on validation probes): {}. Diverged episodes: {}.\n\nPaper: {}.\n",
        if summary.go { "GO" } else { "NO-GO" },
        summary.go_rate,
        fmt_opt(extra("mix")),
        extra("ridge").map_or("—".to_string(), |r| format!("{r:.0e}")),
        fmt_opt(extra("residual_improvement_ratio")),
        summary.diverged_episodes,
        paper.notes
    );
    let per_seed: Vec<String> = summary
        .extras_per_seed
        .get("mix")
        .map(|v| v.iter().map(|m| format!("{m:.2}")).collect())
        .unwrap_or_default();
    let _ = writeln!(out, "Selected mix per seed: {}.\n", per_seed.join(", "));
    out
}

/// The calibration half of a section: the frozen ShiftSpec and the single-factor table, with
/// a warning when the rule was not met on the calibration seeds.
pub(super) fn calibration_part(summary: &Summary, protocol: &Protocol) -> String {
    let common = &protocol.common;
    let mut out = String::new();
    let all = singles_over(summary, summary.n_seeds);
    // Without recorded calibration seeds the rule is read on the whole run.
    let calibration_seeds = match common.calibration_seeds.min(summary.n_seeds) {
        0 => summary.n_seeds,
        n => n,
    };
    let calibration = singles_over(summary, calibration_seeds);
    let calibrated = rule_met(&calibration);
    let rule = rules::calibration_rule_text();
    if !calibrated {
        let _ = writeln!(
            out,
            "**Calibration rule not met** (see the single-factor table): DESIGN §3 requires every single to be hurt (≤ {CALIBRATION_MAX_ZERO_SHOT:.2}) and restored by its own inverse (≥ {CALIBRATION_MIN_OWN_INVERSE:.2}) before a ShiftSpec is frozen. This ShiftSpec was frozen anyway and the held-out results are reported as measured, but they do not carry the paper's claim.\n"
        );
    }
    let _ = writeln!(
        out,
        "ShiftSpec (frozen from the single-factor table below):\n\n```toml\n{}```\n",
        shift_text(protocol)
    );
    let _ = writeln!(
        out,
        "### Single-factor table (the rule: {rule})\n\nMeans over seeds; the calibration seeds are the ones the ShiftSpec was chosen on, the whole run re-measures the singles after freezing.\n"
    );
    let _ = writeln!(
        out,
        "| single | zero shot, calibration seeds {first}–{last} | own inverse, calibration seeds | zero shot, all {n} seeds | own inverse, all seeds |\n|---|---|---|---|---|",
        first = common.first_seed,
        last = common.first_seed + calibration_seeds as u64 - 1,
        n = summary.n_seeds
    );
    if common.calibration_seeds == 0 {
        let _ = writeln!(
            out,
            "\nThe config records no calibration seeds (`calibration_seeds`), so the first columns are the whole run too.\n"
        );
    }
    for ((factor, cal_zero, cal_own), (_, all_zero, all_own)) in calibration.iter().zip(&all) {
        let _ = writeln!(
            out,
            "| {factor} | {} | {} | {} | {} |",
            mark(*cal_zero, true),
            mark(*cal_own, false),
            mark(*all_zero, true),
            mark(*all_own, false),
        );
    }
    if calibrated && !rule_met(&all) {
        let _ = writeln!(
            out,
            "\nThe rule held on the calibration seeds but not over the whole run (marked **bold**); the ShiftSpec was not changed after.",
        );
    }

    out
}

/// The held-out arms' table, the paper's number beside ours.
pub(super) fn arm_table(summary: &Summary, protocol: &Protocol) -> String {
    let paper = &protocol.paper;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "\n### Held-out mixes ({} seeds here, {})\n",
        summary.n_seeds,
        paper.seeds_phrase()
    );
    let _ = writeln!(
        out,
        "| arm | ours | 95% bootstrap CI | 95% t CI | paper |\n|---|---|---|---|---|"
    );
    for (name, a) in &summary.arms {
        let _ = writeln!(
            out,
            "| {name} | {:.2} | [{:.2}, {:.2}] | [{:.2}, {:.2}] | {} |",
            a.success_mean,
            a.ci95_bootstrap[0],
            a.ci95_bootstrap[1],
            a.ci95_t[0],
            a.ci95_t[1],
            fmt_opt(paper.arms.get(name).copied())
        );
    }
    out
}
