//! Deployable corrections and the arms of DESIGN §5.
//!
//! A [`Correction`] is plain data that `eval` runs in closed loop: per step it gives the
//! pixel offset to apply to perception, the corrected command, and the dynamics action
//! correction it contains. An [`Arm`] is a correction with its key and coordinates.

use std::fmt;
use std::str::FromStr;

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

use crate::algebra::{Coords, Generators, Params};
use crate::coords::{DynamicsChart, DynamicsCoords};
use crate::error::{CsaError, Result};
use crate::ident::actuator::AxisCurves;
use crate::ident::appearance::Appearance;
use crate::ident::delay::DelayEstimate;
use crate::ident::dynamics::{ActionCorrector, DynamicsModel, LeadModel, RidgeMixChoice};
use crate::ident::frame::Frame;
use crate::ident::horizon::{self, CommandMap};
use crate::ident::policy::PolicyInverse;
use crate::ident::view::Rigid;
use crate::image::Image;
use crate::mask::{Factor, Mask, Module};

/// A controller in the closed loop: the plant's perceived state and the (delay-led) `z` in,
/// a command out.
pub type Controller<'a, S> = dyn FnMut(&S, &[f64]) -> Vec<f64> + 'a;

/// The perception side of a correction.
#[derive(Debug, Clone, PartialEq)]
pub struct ObsCorrection {
    /// Added to a perceived pixel (or the image content) to undo the translation.
    pub pixel_offset: [f64; 2],
    /// The estimated appearance map, undone on images before translating; `None` to leave
    /// pixel values alone.
    pub appearance: Option<Appearance>,
    /// The estimated motion of perceived points (a moved camera), undone on each point
    /// after the pixel offset and back-projection; `None` to leave points alone.
    pub motion: Option<Rigid>,
}

impl ObsCorrection {
    pub fn identity() -> ObsCorrection {
        ObsCorrection {
            pixel_offset: [0.0, 0.0],
            appearance: None,
            motion: None,
        }
    }

    /// Undoes the motion on a perceived point (after [`ObsCorrection::correct_pixel`] and
    /// back-projection).
    pub fn correct_point(&self, point: [f64; 3]) -> [f64; 3] {
        self.motion.map_or(point, |m| m.invert(point))
    }

    /// Undoes the motion's turn about the vertical on a perceived yaw (an object seen
    /// through a turned camera turns with it).
    pub fn correct_yaw(&self, yaw: f64) -> f64 {
        self.motion.map_or(yaw, |m| {
            let r = m.matrix();
            yaw - r[(1, 0)].atan2(r[(0, 0)])
        })
    }

    /// Undoes the translation on a perceived pixel.
    pub fn correct_pixel(&self, pixel: [f64; 2]) -> [f64; 2] {
        [
            pixel[0] + self.pixel_offset[0],
            pixel[1] + self.pixel_offset[1],
        ]
    }

    /// Undoes appearance, then translation, on a shifted image.
    pub fn correct_image(&self, image: &Image) -> Result<Image> {
        let unlit = match &self.appearance {
            Some(app) => app.invert(image)?,
            None => image.clone(),
        };
        if self.pixel_offset == [0.0, 0.0] {
            return Ok(unlit);
        }
        Ok(unlit.translated(self.pixel_offset[0], self.pixel_offset[1]))
    }
}

/// Order of the two command-side operators: each acts on the stream the one before it
/// produced.
///
/// The deployment remaps a command, then queues it for `k` steps, then executes it; since
/// a remap is memoryless, `k` steps later the robot executes `g(c_{t−k})` whichever way the
/// two are stacked. The correction's dynamics block is the residual action correction and,
/// with a delay, the lead ([`DelayLead`]), which rolls the source model through the actions
/// it saw go by. What it sees is what the order says:
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CommandOrder {
    /// Dynamics block first, on the controller's intended action `u`, then the policy
    /// inverse maps the result to the command `ĝ⁻¹(a)`. The lead remembers `u`, which is
    /// what the deployment will execute (`g(ĝ⁻¹(u)) ≈ u`): the delay-aware order, and the
    /// default.
    DynThenPol,
    /// Policy inverse first, `ĝ⁻¹(u)`, then the dynamics block on the inverted command. The
    /// lead remembers the commands it sends, `ĝ⁻¹(u)`, and rolls the source model with them
    /// as if they were executed: it places the delay after the remap is undone, which is
    /// wrong by the remap.
    PolThenDyn,
}

impl CommandOrder {
    pub fn key(self) -> &'static str {
        match self {
            CommandOrder::DynThenPol => "dyn_then_pol",
            CommandOrder::PolThenDyn => "pol_then_dyn",
        }
    }
}

/// Delay compensation: act on the state predicted `steps` steps ahead by `model`, through
/// the actions still in flight (as the dynamics block saw them; [`CommandOrder`]). The
/// residual action correction then acts at that predicted state, where its action will
/// execute.
#[derive(Debug, Clone, PartialEq)]
pub struct DelayLead {
    pub steps: usize,
    pub model: LeadModel,
}

impl DelayLead {
    fn new(steps: usize, model: &LeadModel) -> DelayLead {
        DelayLead {
            steps,
            model: model.clone(),
        }
    }

    /// Entries of one action in flight.
    fn action_dim(&self) -> Option<usize> {
        match &self.model {
            LeadModel::Rolled(model) => Some(model.action_dim()),
            LeadModel::Direct(model) => Some(model.action_dim() / self.steps.max(1)),
            LeadModel::Simulator => None,
        }
    }
}

/// The command the dynamics corrector makes of the command `u` sent at `z`: with a horizon
/// above 1, the first command of its plan within the chart's bound ([`horizon::correct`]);
/// else `u` in the operator's coordinates (`chart`), corrected there by the one-step
/// solve, and back, where an unchanged action leaves the command as it was sent.
pub fn dynamics_command(
    corrector: &ActionCorrector,
    z: &[f64],
    u: &[f64],
    chart: &dyn DynamicsChart,
) -> Vec<f64> {
    if corrector.horizon() > 1 {
        let (bound, tracked) = (chart.command_bound(), chart.tracked_rows(z));
        let map = CommandMap {
            dynamics_action: &|at, c| chart.dynamics_action(at, c),
            bound: &bound,
            tracked: &tracked,
        };
        if let Some(command) = horizon::correct(corrector, z, u, &map) {
            return command;
        }
    }
    let action = chart.dynamics_action(z, u);
    let solved = corrector.correct(z, &action);
    if solved == action {
        u.to_vec()
    } else {
        chart.command_of(z, &solved)
    }
}

/// A deployable correction.
#[derive(Debug, Clone, PartialEq)]
pub struct Correction {
    pub obs: ObsCorrection,
    /// Inverse of the estimated policy remap; `None` for no policy correction.
    pub policy: Option<PolicyInverse>,
    /// Closed-loop action correction; `None` for no dynamics correction.
    pub dynamics: Option<ActionCorrector>,
    /// Delay compensation; `None` for no lead.
    pub delay_lead: Option<DelayLead>,
    pub order: CommandOrder,
    /// The coordinates `dynamics` was fitted in; the plant perceives `z` in them and maps
    /// its actions to commands ([`crate::coords::DynamicsChart`]).
    pub coords: DynamicsCoords,
}

/// Per-episode state of a correction: the intended actions still in flight.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeState {
    /// A handful of actions (the delay's steps): a `Vec` whose front is removed is as cheap
    /// as a ring, and it lends them out as one slice.
    in_flight: Vec<Vec<f64>>,
}

impl EpisodeState {
    /// The actions in flight, the next to execute first.
    pub fn in_flight(&self) -> &[Vec<f64>] {
        &self.in_flight
    }
}

/// What a correction produces for one control step.
#[derive(Debug, Clone, PartialEq)]
pub struct Corrected {
    /// The perception offset in force (also in [`Correction::obs`]).
    pub pixel_offset: [f64; 2],
    /// The command to send.
    pub command: Vec<f64>,
    /// The dynamics part `mix · (a* − a)`, zero without dynamics correction.
    pub action_correction: Vec<f64>,
}

impl Correction {
    /// No correction at all (zero shot).
    pub fn identity() -> Correction {
        Correction {
            obs: ObsCorrection::identity(),
            policy: None,
            dynamics: None,
            delay_lead: None,
            order: CommandOrder::DynThenPol,
            coords: DynamicsCoords::Command,
        }
    }

    /// Builds the correction that inverts the deployment described by `params`.
    ///
    /// `source_dynamics` is the source model whose behaviour the action correction restores;
    /// no dynamics correction is built when `params.dynamics` equals it. Both models live in
    /// `coords`. `choice` gives the correction's ridge, mix and horizon.
    #[allow(clippy::too_many_arguments)]
    pub fn from_params(
        params: &Params,
        source_dynamics: &DynamicsModel,
        choice: &RidgeMixChoice,
        corrected_dim: usize,
        condition_limit: f64,
        order: CommandOrder,
        coords: DynamicsCoords,
    ) -> Result<Correction> {
        let appearance = &params.obs.appearance;
        let identity_appearance = Appearance::identity(appearance.channels());
        let policy = if params.policy_is_identity() {
            None
        } else {
            Some(params.policy_inverse(condition_limit)?)
        };
        let dynamics = if &params.dynamics == source_dynamics {
            None
        } else {
            Some(
                ActionCorrector::with_free(
                    source_dynamics.clone(),
                    params.dynamics.clone(),
                    choice.ridge,
                    choice.mix,
                    corrected_dim,
                )?
                .with_horizon(choice.horizon)?,
            )
        };
        Ok(Correction {
            obs: ObsCorrection {
                pixel_offset: [-params.obs.translation[0], -params.obs.translation[1]],
                appearance: (appearance != &identity_appearance).then(|| appearance.clone()),
                motion: params.obs.rigid.filter(|r| !r.is_identity()),
            },
            policy,
            dynamics,
            delay_lead: None,
            order,
            coords,
        })
    }

    /// Fresh per-episode state; the in-flight queue starts with zero actions, as a
    /// deployment's does at an episode's start. A simulator lead's starts with empty ones,
    /// commands not sent yet, which the plant steps as the zero command
    /// ([`crate::probe::ClosedLoopPlant::simulate_lead`]): only the plant knows a command's
    /// length.
    pub fn start_episode(&self) -> EpisodeState {
        let in_flight = match &self.delay_lead {
            Some(lead) => {
                std::iter::repeat_n(vec![0.0; lead.action_dim().unwrap_or(0)], lead.steps).collect()
            }
            None => Vec::new(),
        };
        EpisodeState { in_flight }
    }

    /// Whether the lead is the source simulator ([`LeadModel::Simulator`]): then the loop
    /// asks the plant for the led state ([`crate::probe::ClosedLoopPlant::simulate_lead`])
    /// and acts on it with [`Correction::act_on`].
    pub fn simulates_lead(&self) -> bool {
        self.delay_lead
            .as_ref()
            .is_some_and(|l| l.model == LeadModel::Simulator)
    }

    /// The state the controller should act on: `z` itself, or with a delay lead, `z` rolled
    /// forward through the actions still in flight. A simulator lead has no model to roll:
    /// it is refused here (the loops ask the plant instead, [`Correction::simulates_lead`]).
    pub fn lead_state(&self, episode: &EpisodeState, z: &[f64]) -> Result<Vec<f64>> {
        let mut state = z.to_vec();
        match self.delay_lead.as_ref().map(|l| &l.model) {
            None => {}
            Some(LeadModel::Direct(model)) => {
                let in_flight: Vec<f64> = episode.in_flight.iter().flatten().copied().collect();
                let mut next = model.predict(&state, &in_flight);
                next.extend_from_slice(&state[next.len().min(state.len())..]);
                state = next;
            }
            Some(LeadModel::Rolled(model)) => {
                for action in &episode.in_flight {
                    let mut next = model.predict(&state, action);
                    // Entries beyond the model (if any) are carried unchanged.
                    next.extend_from_slice(&state[next.len().min(state.len())..]);
                    state = next;
                }
            }
            Some(LeadModel::Simulator) => {
                return Err(CsaError::InvalidArgument {
                    name: "identify.simulator_lead".into(),
                    reason: "a simulator lead steps the source simulator, which this \
                             deployment does not have: deploy it through a plant that \
                             simulates the lead (the Rust closed loop)"
                        .into(),
                });
            }
        }
        Ok(state)
    }

    /// One control step of the correction: the controller acts on the perceived state led
    /// through what is in flight ([`Correction::lead_state`]; `z` itself without a lead),
    /// and its command is corrected at that state ([`Correction::step`]). The closed loop
    /// and the open-loop replay both run this, or with a simulator lead
    /// [`Correction::act_on`] on the state the plant simulated.
    pub fn act<S>(
        &self,
        episode: &mut EpisodeState,
        z: &[f64],
        perceived: &S,
        controller: &mut Controller<'_, S>,
        chart: &dyn DynamicsChart,
    ) -> Result<Corrected> {
        let led = self.lead_state(episode, z)?;
        Ok(self.act_on(episode, &led, perceived, controller, chart))
    }

    /// One control step at a led state given whole: the controller acts on `seen` (whose
    /// flat form is `led`), and its command is corrected at `led` ([`Correction::step`]).
    pub fn act_on<S>(
        &self,
        episode: &mut EpisodeState,
        led: &[f64],
        seen: &S,
        controller: &mut Controller<'_, S>,
        chart: &dyn DynamicsChart,
    ) -> Corrected {
        let command = controller(seen, led);
        self.step(episode, led, &command, chart)
    }

    /// Corrects the controller's command `u` at state `at`, the one the command will execute
    /// in: the led state with a lead ([`Correction::lead_state`]), the perceived `z`
    /// without one. `chart` maps commands to the dynamics operator's actions and back, in
    /// [`Correction::coords`].
    pub fn step(
        &self,
        episode: &mut EpisodeState,
        at: &[f64],
        u: &[f64],
        chart: &dyn DynamicsChart,
    ) -> Corrected {
        let corrected = self.command_in_order(self.order, at, u, chart);
        if self.delay_lead.is_some() {
            // The lead model is the source model: it is rolled with what the dynamics
            // block saw.
            let seen = match self.order {
                CommandOrder::DynThenPol => u.to_vec(),
                CommandOrder::PolThenDyn => self.pol_invert(u, at, chart),
            };
            episode.in_flight.remove(0);
            episode.in_flight.push(seen);
        }
        corrected
    }

    /// The policy inverse of `a`, sent at `z` (whose command frame a frame class undoes).
    fn pol_invert(&self, a: &[f64], z: &[f64], chart: &dyn DynamicsChart) -> Vec<f64> {
        match &self.policy {
            Some(inverse) if inverse.reads_frame() => inverse.apply(a, &chart.command_frame(z)),
            Some(inverse) => inverse.apply(a, &Frame::identity()),
            None => a.to_vec(),
        }
    }

    fn command_in_order(
        &self,
        order: CommandOrder,
        z: &[f64],
        u: &[f64],
        chart: &dyn DynamicsChart,
    ) -> Corrected {
        let dyn_correct = |a: &[f64]| -> (Vec<f64>, Vec<f64>) {
            match &self.dynamics {
                Some(corrector) => {
                    let corrected = dynamics_command(corrector, z, a, chart);
                    let delta = corrected.iter().zip(a).map(|(c, x)| c - x).collect();
                    (corrected, delta)
                }
                None => (a.to_vec(), vec![0.0; a.len()]),
            }
        };
        let (command, action_correction) = match order {
            CommandOrder::DynThenPol => {
                let (a, delta) = dyn_correct(u);
                (self.pol_invert(&a, z, chart), delta)
            }
            CommandOrder::PolThenDyn => dyn_correct(&self.pol_invert(u, z, chart)),
        };
        Corrected {
            pixel_offset: self.obs.pixel_offset,
            command,
            action_correction,
        }
    }

    /// `‖command(dyn→pol) − command(pol→dyn)‖₂` at one state: the measured commutator of
    /// this correction's command-side operators.
    pub fn order_commutator(&self, z: &[f64], u: &[f64], chart: &dyn DynamicsChart) -> f64 {
        let a = self
            .command_in_order(CommandOrder::DynThenPol, z, u, chart)
            .command;
        let b = self
            .command_in_order(CommandOrder::PolThenDyn, z, u, chart)
            .command;
        a.iter()
            .zip(&b)
            .map(|(x, y)| (x - y).powi(2))
            .sum::<f64>()
            .sqrt()
    }
}

/// The arms of DESIGN §5, keyed as in `summary.json`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ArmKind {
    ZeroShot,
    BestSingle,
    ParamAverage,
    /// The policy single's operator alone, whatever the mix (the delay protocols' baseline).
    PolicyOnly,
    /// Every single's correction at once, whatever the mix (IGA's fixed baseline).
    FullUpdate,
    Compose,
    ComposeFewshot,
    /// Composition in the delay-aware order, dyn→pol ([`CommandOrder::DynThenPol`]).
    OrderedCompose,
    /// Composition in the other order, pol→dyn (the order ablation).
    OrderedComposePolDyn,
    /// IGA: the singles a source-calibrated threshold gate flags.
    Iga,
    /// IGA with the learned gate.
    IgaLearned,
    /// IGA routed by the true mask (the gate's upper bound).
    IgaOracleSparse,
    /// Composition with the observation inverse of the true shift instead of the fitted one
    /// (the vision protocols' reference for the observation fit).
    VisionOracleObs,
    /// Behaviour cloning on demonstrations pooled from the three single-factor deployments,
    /// deployed with no correction (a fair non-algebraic adaptation).
    BcPooledSingles,
    /// One BC head per single-factor deployment, their commands averaged, no correction (a
    /// fair non-algebraic adaptation).
    BcHeadAverage,
    /// The source BC policy finetuned on demonstrations from the held-out mix itself: it uses
    /// held-out labels, so it is a disclosed upper bound, never a baseline of a decision.
    BcTargetFinetune,
    OracleMixed,
    /// A BC policy trained from scratch on the held-out mix's demonstrations alone (the
    /// paper's "scratch"): held-out labels, so, like the finetune, a disclosed reference,
    /// never a baseline of a decision. Last, so the other arms keep their order.
    BcTargetScratch,
    /// Composition in the paper's classes (the actuator curves and the camera motion left
    /// out): what the paper's operators compose to on a family they cannot invert.
    ComposeLinear,
}

impl ArmKind {
    pub const ALL: [ArmKind; 19] = [
        ArmKind::ZeroShot,
        ArmKind::BestSingle,
        ArmKind::ParamAverage,
        ArmKind::PolicyOnly,
        ArmKind::FullUpdate,
        ArmKind::Compose,
        ArmKind::ComposeFewshot,
        ArmKind::OrderedCompose,
        ArmKind::OrderedComposePolDyn,
        ArmKind::Iga,
        ArmKind::IgaLearned,
        ArmKind::IgaOracleSparse,
        ArmKind::VisionOracleObs,
        ArmKind::BcPooledSingles,
        ArmKind::BcHeadAverage,
        ArmKind::BcTargetFinetune,
        ArmKind::OracleMixed,
        ArmKind::BcTargetScratch,
        ArmKind::ComposeLinear,
    ];

    /// The results key: `zero_shot`, `best_single`, ...
    pub fn key(self) -> &'static str {
        match self {
            ArmKind::ZeroShot => "zero_shot",
            ArmKind::BestSingle => "best_single",
            ArmKind::ParamAverage => "param_average",
            ArmKind::PolicyOnly => "policy_only",
            ArmKind::FullUpdate => "full_update",
            ArmKind::Compose => "compose",
            ArmKind::ComposeFewshot => "compose_fewshot",
            ArmKind::OrderedCompose => "ordered_compose",
            ArmKind::OrderedComposePolDyn => "ordered_compose_pol_dyn",
            ArmKind::Iga => "iga",
            ArmKind::IgaLearned => "iga_learned",
            ArmKind::IgaOracleSparse => "iga_oracle_sparse",
            ArmKind::VisionOracleObs => "vision_oracle_obs",
            ArmKind::BcPooledSingles => "bc_pooled_singles",
            ArmKind::BcHeadAverage => "bc_head_average",
            ArmKind::BcTargetFinetune => "bc_target_finetune",
            ArmKind::OracleMixed => "oracle_mixed",
            ArmKind::BcTargetScratch => "bc_target_scratch",
            ArmKind::ComposeLinear => "compose_linear",
        }
    }
}

impl fmt::Display for ArmKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.key())
    }
}

impl FromStr for ArmKind {
    type Err = CsaError;
    fn from_str(s: &str) -> Result<ArmKind> {
        ArmKind::ALL
            .into_iter()
            .find(|k| k.key() == s)
            .ok_or_else(|| CsaError::InvalidArgument {
                name: "arm".into(),
                reason: format!(
                    "unknown arm `{s}`; expected one of {}",
                    ArmKind::ALL.map(ArmKind::key).join(", ")
                ),
            })
    }
}

/// A correction ready to deploy, with what it is for reports.
#[derive(Debug, Clone, PartialEq)]
pub struct Arm {
    pub kind: ArmKind,
    /// Generator coordinates, for arms built from the algebra.
    pub theta: Option<Coords>,
    /// For best single: the factor chosen.
    pub single: Option<Factor>,
    pub correction: Correction,
}

/// Everything fitted from the single-factor probes of one seed.
#[derive(Debug, Clone, PartialEq)]
pub struct SingleFits {
    pub generators: Generators,
    /// Per actuator family fitted as curves alone and per frame family fitted as a weight
    /// alone (its remap the identity), the remap the paper's linear class fits on the same
    /// probes: what [`compose_linear`] puts in place of its curves or weight. Empty for the paper's three factors, whose policy single's remap is the
    /// linear class's already.
    pub linear_policy: Vec<(Factor, crate::ident::policy::PolicyRemap)>,
    /// Per observation factor fitted with the camera's motion (`identify.camera_motion`),
    /// what the paper's pixel translation on the same probes adds to its translation: what
    /// [`compose_linear`] deploys in place of its motion. Empty in the paper's class.
    pub paper_obs: Vec<(Factor, [f64; 2])>,
    /// `(ridge, mix)` chosen on the dynamics single's validation probes.
    pub dynamics_choice: RidgeMixChoice,
    /// Action delay found in the dynamics single (with the dynamics split into families, in
    /// the single of [`SingleFits::delay_factor`]).
    pub delay: DelayEstimate,
    /// The dynamics family whose single measured `delay`, when the dynamics module is split
    /// into families and one of them measured a delay; `None` for the whole module.
    pub delay_factor: Option<Factor>,
    /// The model its lead predicts with (`crate::identify::lead_model`); fitted exactly when
    /// `delay` is above 0.
    pub lead_model: Option<LeadModel>,
    /// Leading action entries the dynamics correction may change.
    pub corrected_dim: usize,
    /// Condition-number limit for policy inverses.
    pub condition_limit: f64,
    /// The coordinates of the dynamics models.
    pub coords: DynamicsCoords,
}

impl SingleFits {
    /// The correction for `Φ_θ`, without delay lead.
    pub fn correction(&self, theta: Coords, order: CommandOrder) -> Result<Correction> {
        self.correction_of(&self.generators.phi(theta), order)
    }

    /// The correction that inverts `params` (fitted on this seed's source), without lead.
    fn correction_of(&self, params: &Params, order: CommandOrder) -> Result<Correction> {
        Correction::from_params(
            params,
            &self.generators.source().dynamics,
            &self.dynamics_choice,
            self.corrected_dim,
            self.condition_limit,
            order,
            self.coords,
        )
    }

    /// Whether a correction on `mask` carries the delay lead: when the mask has the factor
    /// whose single measured the delay (the dynamics module, or its delay family).
    pub fn leads(&self, mask: Mask) -> bool {
        match self.delay_factor {
            Some(factor) => mask.contains(factor),
            None => mask.touches(Module::Dynamics),
        }
    }

    /// The lead that compensates the dynamics single's measured delay; `None` without one.
    pub fn delay_lead(&self) -> Option<DelayLead> {
        self.lead_model
            .as_ref()
            .map(|lead| DelayLead::new(self.delay.delay, lead))
    }

    fn arm(&self, kind: ArmKind, theta: Coords) -> Result<Arm> {
        Ok(Arm {
            kind,
            theta: Some(theta),
            single: None,
            correction: self.correction(theta, CommandOrder::DynThenPol)?,
        })
    }
}

/// No correction.
pub fn zero_shot() -> Arm {
    Arm {
        kind: ArmKind::ZeroShot,
        theta: None,
        single: None,
        correction: Correction::identity(),
    }
}

/// One single-factor operator, as a best-single candidate and as the single's own inverse:
/// all that was identified for it. For the dynamics single that is its residual and, when
/// it measured a delay, the delay lead too.
pub fn single(fits: &SingleFits, factor: Factor) -> Result<Arm> {
    let mut arm = fits.arm(ArmKind::BestSingle, factor.mask().into())?;
    arm.single = Some(factor);
    if fits.leads(factor.mask()) {
        arm.correction.delay_lead = fits.delay_lead();
    }
    Ok(arm)
}

/// The single-factor operator that scores best on the deployed mix (an optimistic
/// baseline: the choice looks at the mix). `score` runs an arm and returns its success;
/// ties go to the earlier factor in the protocol's order (obs, policy, dynamics for the
/// paper's three). The scores come back per factor, in that order. The scorer's error type
/// is the caller's, so its errors come back unchanged.
pub fn best_single<E: From<CsaError>>(
    fits: &SingleFits,
    score: &mut dyn FnMut(&Arm) -> std::result::Result<f64, E>,
) -> std::result::Result<(Arm, Vec<(Factor, f64)>), E> {
    let mut scores = Vec::new();
    let mut best: Option<(Arm, f64)> = None;
    for factor in fits.generators.factors() {
        let arm = single(fits, factor)?;
        let s = score(&arm)?;
        scores.push((factor, s));
        if best.as_ref().is_none_or(|(_, b)| s > *b) {
            best = Some((arm, s));
        }
    }
    Ok((best.expect("a protocol has factors").0, scores))
}

/// The average of the single-factor parameter sets, whatever the mix.
pub fn param_average(fits: &SingleFits) -> Result<Arm> {
    fits.arm(
        ArmKind::ParamAverage,
        Coords::average(&fits.generators.factors()),
    )
}

/// `M_source + Σ m_i G_i` with the true mask.
pub fn compose(fits: &SingleFits, mask: Mask) -> Result<Arm> {
    fits.arm(ArmKind::Compose, mask.into())
}

/// [`compose`] in the paper's classes: the policy block's actuator curves replaced by the
/// identity (its remap is fitted first and alone, so it is the one the linear class fits on
/// the same probes), its frame weight by the root's frame, and the observation block's camera motion by the pixel translation the
/// paper's class fits on the same probes. Without curves or a motion it is [`compose`].
pub fn compose_linear(fits: &SingleFits, mask: Mask) -> Result<Arm> {
    let theta: Coords = mask.into();
    let mut params = fits.generators.phi(theta);
    params.actuator = AxisCurves::identity(params.actuator.entries(), params.actuator.knots());
    // A frame family takes the linear class's remap (below) in place of its weight.
    params.frame = params.frame.map(|_| 0.0);
    // An observation factor fitted with a camera motion takes the paper's translation.
    if params.obs.rigid.is_some() {
        params.obs.rigid = Some(Rigid::IDENTITY);
    }
    for (factor, extra) in &fits.paper_obs {
        if mask.contains(*factor) {
            params.obs.translation[0] += extra[0];
            params.obs.translation[1] += extra[1];
        }
    }
    // An actuator family fitted as curves alone, or a frame family as a weight, takes the
    // linear class's remap instead.
    for (factor, linear) in &fits.linear_policy {
        if mask.contains(*factor) {
            params.policy.a += &linear.a - DMatrix::<f64>::identity(linear.dim(), linear.dim());
            params.policy.b += &linear.b;
        }
    }
    Ok(Arm {
        kind: ArmKind::ComposeLinear,
        theta: Some(theta),
        single: None,
        correction: fits.correction_of(&params, CommandOrder::DynThenPol)?,
    })
}

/// Composition on `mask` with the observation inverse of the true pixel translation
/// `true_pixel` (what the ShiftSpec applied) in place of the fitted one: the vision
/// protocols' reference, which separates the observation fit's error from the rest. With no
/// observation factor in `mask` it is [`compose`].
pub fn vision_oracle_obs(fits: &SingleFits, mask: Mask, true_pixel: [f64; 2]) -> Result<Arm> {
    let mut arm = fits.arm(ArmKind::VisionOracleObs, mask.into())?;
    if mask.touches(Module::Obs) {
        // A moved camera's fitted motion stays: only the translation is the true one.
        arm.correction.obs = ObsCorrection {
            pixel_offset: [-true_pixel[0], -true_pixel[1]],
            appearance: None,
            motion: arm.correction.obs.motion,
        };
    }
    Ok(arm)
}

/// The single corrections of the modules in `flagged`, deployed together (`θ = flagged`):
/// IGA's routing (`kind` names which gate flagged them), and, with every module flagged,
/// the full update.
///
/// With additive generators this is composition at the flagged mask, so it equals
/// [`compose`] exactly when the gate is right; what IGA measures is what a wrong gate costs.
pub fn gated(fits: &SingleFits, flagged: Mask, kind: ArmKind) -> Result<Arm> {
    fits.arm(kind, flagged.into())
}

/// Composition with coordinates estimated from few probes of the deployment
/// ([`crate::identify::estimate_coordinates`]).
pub fn compose_fewshot(fits: &SingleFits, theta: Coords) -> Result<Arm> {
    fits.arm(ArmKind::ComposeFewshot, theta)
}

/// Composition in a declared command order: `Φ_θ` with the true mask (the dynamics
/// block's residual fitted on delay-aligned probes, so it models what an executed action
/// does), and, when the mask has dynamics and the dynamics single measured a delay, the
/// delay handled as a lead: an ordered operator with no additive coordinate. The kind is
/// [`ArmKind::OrderedCompose`] for dyn→pol and [`ArmKind::OrderedComposePolDyn`] for
/// pol→dyn. Without a delay both orders deploy what [`compose`] does, up to the order of
/// the residual and the policy inverse.
pub fn ordered_compose(fits: &SingleFits, mask: Mask, order: CommandOrder) -> Result<Arm> {
    let theta: Coords = mask.into();
    let mut correction = fits.correction(theta, order)?;
    if fits.leads(mask) {
        correction.delay_lead = fits.delay_lead();
    }
    Ok(Arm {
        kind: match order {
            CommandOrder::DynThenPol => ArmKind::OrderedCompose,
            CommandOrder::PolThenDyn => ArmKind::OrderedComposePolDyn,
        },
        theta: Some(theta),
        single: None,
        correction,
    })
}

/// The policy single's operator alone, whatever the mix.
pub fn policy_only(fits: &SingleFits) -> Result<Arm> {
    let mut arm = fits.arm(ArmKind::PolicyOnly, Factor::Policy.mask().into())?;
    arm.single = Some(Factor::Policy);
    Ok(arm)
}

/// Inverses fitted directly on a mixed deployment ([`crate::identify::identify_oracle`]).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct OracleFit {
    pub params: Params,
    pub source_dynamics: DynamicsModel,
    pub dynamics_choice: RidgeMixChoice,
    pub delay: DelayEstimate,
    /// The model its lead predicts with; fitted exactly when `delay` is above 0.
    pub lead_model: Option<LeadModel>,
    pub corrected_dim: usize,
    pub condition_limit: f64,
    pub coords: DynamicsCoords,
}

/// The upper bound: inverses fitted on the mixed deployment itself. Not deployable under
/// the CSA claim, because it uses the held-out mix.
///
/// With a delay in the mix it gets the delay lead as well as its dynamics residual, whose
/// mix was selected on one-step probes without the lead.
pub fn oracle_mixed(fit: &OracleFit) -> Result<Arm> {
    let mut correction = Correction::from_params(
        &fit.params,
        &fit.source_dynamics,
        &fit.dynamics_choice,
        fit.corrected_dim,
        fit.condition_limit,
        CommandOrder::DynThenPol,
        fit.coords,
    )?;
    if let Some(lead) = &fit.lead_model {
        correction.delay_lead = Some(DelayLead::new(fit.delay.delay, lead));
    }
    Ok(Arm {
        kind: ArmKind::OracleMixed,
        theta: None,
        single: None,
        correction,
    })
}
