//! Behaviour cloning as the controller (DESIGN §6, the `bc-*` protocols): the policy's input
//! read from the perceived task state, the demonstrations it is trained on, and the policy
//! behind the [`Solver`] interface so that every arm deploys its corrections around it
//! unchanged.
//!
//! - **Input** ([`features`]): the TCP position, its orientation (the rotation matrix's x and
//!   z columns), the gripper opening, the cube's centre and its offset from the TCP, the cube's
//!   yaw relative to the TCP's folded to (−π/4, π/4] (the cube's fourfold symmetry), the goal
//!   and the cube's offset to it: [`FEATURES`] numbers. With the *phase scaffold* a one-hot of
//!   the phase follows ([`PHASES`]), and the phase is the task's [`TaskEntry::phase_rule`]
//!   on the same perceived state, in training and in deployment alike, so the policy never
//!   reads the solver's internal state.
//! - **Output**: the `pd_ee_delta_pose` command (7 numbers), clipped to [−1, 1] as the
//!   controller clips it.
//! - **Demonstrations** ([`collect`]): scripted episodes on a deployment, each step's
//!   perceived state (before any observation correction: the deployment's own observation
//!   space), the solver's phase and the command sent to the deployment (after any correction:
//!   its command space; before the optional execution noise, so the label is what the solver
//!   asked for). Only successful episodes are kept.
//!
//! [`TaskEntry::phase_rule`]: tasks::TaskEntry

use std::collections::HashMap;
use std::f64::consts::FRAC_PI_2;
use std::sync::{Arc, Mutex, OnceLock};

use csa_core::Correction;
use models::{Dataset, Policy};
use nalgebra::{Quaternion, UnitQuaternion};
use tasks::solver::{Phase, Solver};
use tasks::{ControlMode, ShiftedEnv, TaskState};

use crate::EvalError;
use crate::deploy::{MakeController, RecordedStep, Recording, Scripted, record_episode};
use crate::perception::{Perception, StatePerception};
use rand::SeedableRng;

/// Numbers [`features`] gives.
pub const FEATURES: usize = 23;
/// The phases of the scaffold's one-hot, in order (PickCube's FSM).
pub const PHASES: [Phase; 6] = [
    Phase::Approach,
    Phase::Descend,
    Phase::Grasp,
    Phase::Lift,
    Phase::Move,
    Phase::Hold,
];
/// The command's width (`pd_ee_delta_pose`: translation, rotation, gripper).
pub const COMMAND: usize = 7;

/// The policy input without the phase (module docs). A state without a cube or goal reads
/// them at the TCP.
pub fn features(state: &TaskState) -> [f64; FEATURES] {
    let tcp = state.tcp_pos;
    let q = state.tcp_quat;
    let rot = UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3]));
    let m = rot.to_rotation_matrix();
    let (cube, cube_yaw) = state
        .object("cube")
        .map_or((tcp, state.tcp_yaw), |c| (c.pos, c.yaw));
    let goal = state.goal.unwrap_or(cube);
    let rel = cube_yaw - state.tcp_yaw;
    let folded = rel - FRAC_PI_2 * (rel / FRAC_PI_2).round();
    let mut out = [0.0; FEATURES];
    let mut k = 0;
    let mut put = |v: f64| {
        out[k] = v;
        k += 1;
    };
    tcp.iter().for_each(|&v| put(v));
    for col in [0, 2] {
        (0..3).for_each(|r| put(m[(r, col)]));
    }
    put(state.gripper_opening());
    cube.iter().for_each(|&v| put(v));
    (0..3).for_each(|i| put(cube[i] - tcp[i]));
    put(folded);
    goal.iter().for_each(|&v| put(v));
    (0..3).for_each(|i| put(goal[i] - cube[i]));
    out
}

/// The one-hot of `phase` over [`PHASES`] (all zero for a phase outside them).
pub fn one_hot(phase: Phase) -> [f64; PHASES.len()] {
    PHASES.map(|p| f64::from(u8::from(p == phase)))
}

/// The policy's whole input: [`features`], then the scaffold's one-hot when it has one.
pub fn input(state: &TaskState, phase: Option<Phase>) -> Vec<f64> {
    let mut x = features(state).to_vec();
    if let Some(p) = phase {
        x.extend(one_hot(p));
    }
    x
}

/// How the policy's phase input is read.
pub type PhaseRule = fn(&TaskState) -> Phase;

/// A trained policy (or several, averaged) as a controller maker.
#[derive(Debug, Clone)]
pub struct BcController {
    heads: Arc<Vec<Policy>>,
    /// The phase rule when the policy has the phase scaffold.
    rule: Option<PhaseRule>,
}

impl BcController {
    /// One policy, or the mean of several heads' outputs (the single-head average); every
    /// head must take [`input`] with or without the scaffold as `rule` says.
    pub fn new(heads: Vec<Policy>, rule: Option<PhaseRule>) -> Result<BcController, EvalError> {
        let width = FEATURES + rule.map_or(0, |_| PHASES.len());
        if heads.is_empty() {
            return Err(EvalError::Bc(
                "a BC controller needs at least one policy".into(),
            ));
        }
        for (k, head) in heads.iter().enumerate() {
            let meta = head.meta();
            if meta.input_dim != width || meta.output_dim != COMMAND {
                return Err(EvalError::Bc(format!(
                    "policy {k} takes {} inputs and gives {} outputs; a controller {} the phase \
                     scaffold gives {width} inputs and takes {COMMAND} outputs (train and deploy \
                     with the same `phase_scaffold`)",
                    meta.input_dim,
                    meta.output_dim,
                    if rule.is_some() { "with" } else { "without" }
                )));
            }
        }
        Ok(BcController {
            heads: Arc::new(heads),
            rule,
        })
    }

    /// The command at a perceived state.
    pub fn command(&self, state: &TaskState) -> (Phase, Vec<f64>) {
        let phase = self.rule.map_or(Phase::Approach, |rule| rule(state));
        let x = input(state, self.rule.map(|_| phase));
        // The widths were checked when the controller was built, and a loaded policy's
        // normalization when it was read, so inference cannot fail on them.
        let mut out = Policy::predict_mean(&self.heads, &x)
            .expect("policy widths checked when the controller was built");
        out.iter_mut().for_each(|v| *v = v.clamp(-1.0, 1.0));
        (phase, out)
    }
}

impl MakeController for BcController {
    fn make(&self, env: &tasks::Env) -> Box<dyn Solver> {
        Box::new(BcSolver {
            controller: self.clone(),
            mode: env.controller().mode(),
            phase: Phase::Approach,
        })
    }
}

/// A policy acting as a solver for one episode.
#[derive(Debug)]
struct BcSolver {
    controller: BcController,
    mode: ControlMode,
    phase: Phase,
}

impl Solver for BcSolver {
    fn reset(&mut self) {
        self.phase = Phase::Approach;
    }

    fn act(&mut self, state: &TaskState) -> Vec<f64> {
        let (phase, command) = self.controller.command(state);
        self.phase = phase;
        command
    }

    fn phase(&self) -> Phase {
        self.phase
    }

    fn mode(&self) -> ControlMode {
        self.mode
    }
}

/// Demonstrations from one deployment.
#[derive(Debug, Clone, PartialEq)]
pub struct Demos {
    /// Every step of the successful episodes, in episode order.
    pub steps: Vec<RecordedStep>,
    pub episodes: usize,
    pub kept: usize,
}

impl Demos {
    /// The regression samples: [`input`] (the phase from `rule` when given) → the command.
    pub fn dataset(&self, rule: Option<PhaseRule>) -> Result<Dataset, EvalError> {
        let width = FEATURES + rule.map_or(0, |_| PHASES.len());
        let mut data = Dataset::new(width, COMMAND);
        for step in &self.steps {
            let x = input(&step.seen, rule.map(|r| r(&step.seen)));
            data.push(&x, &step.command)?;
        }
        Ok(data)
    }

    /// Share of steps on which `rule` gives the solver's own phase.
    pub fn phase_agreement(&self, rule: PhaseRule) -> f64 {
        let agree = self
            .steps
            .iter()
            .filter(|s| rule(&s.seen) == s.phase)
            .count();
        agree as f64 / self.steps.len().max(1) as f64
    }
}

/// Runs `controller` (the scripted solver, for demonstrations) with `correction` on `env`
/// over `episodes`, keeping the successful episodes' steps. The projected-pixel perception.
/// `noise` is [`Recording::noise`], drawn from a stream seeded by `noise_seed`.
pub fn collect(
    env: &mut ShiftedEnv,
    controller: &dyn MakeController,
    correction: &Correction,
    episodes: &[u64],
    noise: f64,
    noise_seed: u64,
) -> Result<Demos, EvalError> {
    let mut demos = Demos {
        steps: Vec::new(),
        episodes: episodes.len(),
        kept: 0,
    };
    let mut perception = StatePerception;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(noise_seed);
    for &seed in episodes {
        let mut steps = Vec::new();
        let mut recording = Recording {
            steps: &mut steps,
            noise,
            rng: rng.clone(),
        };
        let episode = record_episode(
            env,
            &mut perception as &mut dyn Perception,
            controller,
            correction,
            seed,
            Some(&mut recording),
        )?;
        rng = recording.rng;
        if episode.success {
            demos.kept += 1;
            demos.steps.extend(steps);
        }
    }
    Ok(demos)
}

/// [`collect`] with the scripted solver and no noise.
pub fn collect_scripted(
    env: &mut ShiftedEnv,
    correction: &Correction,
    episodes: &[u64],
) -> Result<Demos, EvalError> {
    collect(env, &Scripted, correction, episodes, 0.0, 0)
}

/// Success of `controller` on `env` with no correction over `episodes`.
pub fn success(
    env: &mut ShiftedEnv,
    controller: &dyn MakeController,
    episodes: &[u64],
) -> Result<f64, EvalError> {
    let mut wins = 0;
    for &seed in episodes {
        let episode = crate::deploy::run_episode_by(
            env,
            &mut StatePerception,
            controller,
            &Correction::identity(),
            seed,
        )?;
        wins += usize::from(episode.success);
    }
    Ok(wins as f64 / episodes.len().max(1) as f64)
}

/// A process-wide memo of values that cost a training run, keyed by the settings that
/// determine them: the seeds of a protocol then share one policy, trained once, and a
/// second seed asking while the first trains waits for it rather than training again.
pub fn memoized<T: Send + Sync + 'static>(
    key: &str,
    make: impl FnOnce() -> Result<T, EvalError>,
) -> Result<Arc<T>, EvalError> {
    type Memo = Mutex<HashMap<String, Arc<dyn std::any::Any + Send + Sync>>>;
    static MEMO: OnceLock<Memo> = OnceLock::new();
    let memo = MEMO.get_or_init(Default::default);
    let mut guard = memo.lock().unwrap_or_else(|p| p.into_inner());
    if let Some(hit) = guard.get(key)
        && let Ok(value) = hit.clone().downcast::<T>()
    {
        return Ok(value);
    }
    let value = Arc::new(make()?);
    guard.insert(key.to_string(), value.clone());
    Ok(value)
}
