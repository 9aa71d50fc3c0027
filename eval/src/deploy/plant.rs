//! Closed-loop episodes with a correction deployed: a deployment as csa-core's
//! `ClosedLoopPlant` ([`TaskPlant`]), the controllers that act in it ([`MakeController`]),
//! and [`run_episode`] and its variants, every one through csa-core's closed loop and
//! [`record_episode`], which can also keep each step (the BC kinds' demonstrations).

use csa_core::ident::frame::Frame;
use csa_core::probe::{ClosedLoopPlant, DynamicsChart, DynamicsCoords, PlantStatus};
use csa_core::{Correction, CsaError, ObsCorrection};
use rand::Rng;
use tasks::controller::Controller;
use tasks::{ShiftedEnv, TaskError, TaskState};

use super::space::{CommandSpace, bound_command, unflatten};
use crate::perception::{Perception, StatePerception};

/// How one closed-loop episode ended.
#[derive(Debug, Clone, PartialEq)]
pub struct Episode {
    pub success: bool,
    pub steps: usize,
    /// Why the physics failed, if it did (the episode counts as a failure).
    pub diverged: Option<String>,
    /// Mean norm of the dynamics action correction.
    pub mean_action_correction: f64,
}

/// A task deployment as csa-core's closed-loop plant. It perceives the whole task state,
/// which the solver acts on, and `z`, its space's flatten ([`CommandSpace::flatten`], in the
/// deployed correction's coordinates). A MuJoCo error ends the episode as a
/// failure and is kept, rather than ending the run.
pub(super) struct TaskPlant<'a> {
    pub(super) env: &'a mut ShiftedEnv,
    /// The space of the deployed correction: its `z` and its dynamics chart.
    pub(super) space: CommandSpace,
    /// The deployed correction's coordinates, which `space` is made for.
    pub(super) coords: DynamicsCoords,
    pub(super) perception: &'a mut dyn Perception,
    pub(super) diverged: Option<String>,
    /// When recording: each executed step's uncorrected perception and command.
    pub(super) record: Option<Vec<(TaskState, Vec<f64>)>>,
    /// This step's uncorrected perception, until the step's command arrives.
    pub(super) raw: Option<TaskState>,
    /// Execution noise ([`Recording::noise`]) and its stream.
    pub(super) noise: f64,
    pub(super) noise_rng: Option<rand_chacha::ChaCha8Rng>,
    /// The source simulator a simulator lead steps ([`ClosedLoopPlant::simulate_lead`]).
    pub(super) source_lead: SourceLead,
}

impl ClosedLoopPlant for TaskPlant<'_> {
    type Error = TaskError;
    type State = TaskState;

    fn reset(&mut self, episode_seed: u64) -> Result<(), TaskError> {
        self.perception.start_episode();
        self.env.reset(episode_seed).map(|_| ())
    }

    fn perceive(&mut self, correction: &ObsCorrection) -> Result<(Vec<f64>, TaskState), TaskError> {
        let state = self.perception.perceive(self.env, correction)?;
        if self.record.is_some() {
            // The deployment's own observation, whatever perception the loop uses.
            self.raw = Some(
                self.env
                    .perceive_state(self.env.env().state(), &ObsCorrection::identity()),
            );
        }
        Ok((self.space.flatten(&state), state))
    }

    fn step(&mut self, command: &[f64]) -> Result<PlantStatus, TaskError> {
        if let (Some(record), Some(raw)) = (self.record.as_mut(), self.raw.take()) {
            record.push((raw, command.to_vec()));
        }
        let mut noisy;
        let command = match self.noise_rng.as_mut() {
            Some(rng) if self.noise > 0.0 => {
                noisy = command.to_vec();
                let half = self.noise * 3f64.sqrt();
                let moved = self.space.arm_command_dim();
                for a in noisy.iter_mut().take(moved) {
                    *a += rng.random_range(-half..=half);
                }
                // Only the entries the noise moved are bounded; the rest go as commanded.
                bound_command(self.env.env(), &mut noisy, moved);
                &noisy[..]
            }
            _ => command,
        };
        let stepping = csa_core::profile::span("physics step");
        let stepped = self.env.step(command);
        drop(stepping);
        match stepped {
            Ok((outcome, _)) => Ok(PlantStatus {
                done: outcome.terminated,
                success: outcome.evaluation.success,
            }),
            Err(TaskError::Mujoco(err)) => {
                self.diverged = Some(err.to_string());
                Ok(PlantStatus {
                    done: true,
                    success: false,
                })
            }
            Err(err) => Err(err),
        }
    }

    fn chart(&self) -> &dyn DynamicsChart {
        self
    }

    fn dynamics_coords(&self) -> DynamicsCoords {
        self.coords
    }

    /// [`SourceLead::lead`] at the deployment's current state.
    fn simulate_lead(
        &mut self,
        perceived: &TaskState,
        in_flight: &[Vec<f64>],
    ) -> Result<Option<(Vec<f64>, TaskState)>, TaskError> {
        let sim = mujoco::Snapshot::capture(self.env.env().sim().data());
        let elapsed = self.env.env().elapsed_steps();
        let led = self
            .source_lead
            .lead(self.env, &sim, elapsed, perceived, in_flight)?;
        Ok(Some((self.space.flatten(&led), led)))
    }
}

/// A simulator lead (`identify.simulator_lead`): a source simulator, made from a
/// deployment's scene at its first use ([`ShiftedEnv::source_env`]), restored at the
/// deployment's robot with each object at rest where it was perceived, then stepped through
/// the commands in flight. Nothing the deployment hides is read: not the objects' true
/// poses or velocities, nor the commands in its queue (the correction's own record of what
/// it sent is stepped). The closed loop ([`TaskPlant`]), a recording's replay
/// ([`super::record::open_loop_commands`]) and the Python env lead through it.
#[derive(Debug, Default)]
pub struct SourceLead {
    twin: Option<tasks::Env>,
}

impl SourceLead {
    /// The led state from simulation state `sim` (the robot's own state; objects as
    /// `perceived` has them, at rest) after `in_flight`, the next to execute first; an empty
    /// command is one not sent yet, stepped as the zero command, as the deployment's queue
    /// starts.
    pub fn lead(
        &mut self,
        deployment: &ShiftedEnv,
        sim: &mujoco::Snapshot,
        elapsed_steps: usize,
        perceived: &TaskState,
        in_flight: &[Vec<f64>],
    ) -> Result<TaskState, TaskError> {
        let twin = match &mut self.twin {
            Some(twin) => twin,
            None => self.twin.insert(deployment.source_env()?),
        };
        twin.restore(sim, elapsed_steps)?;
        twin.place_objects(&perceived.objects)?;
        let zero = vec![0.0; twin.control_mode().action_dim()];
        for command in in_flight {
            twin.step(if command.is_empty() { &zero } else { command })?;
        }
        Ok(twin.state())
    }
}

impl DynamicsChart for TaskPlant<'_> {
    fn dynamics_action(&self, z: &[f64], command: &[f64]) -> Vec<f64> {
        self.space
            .dynamics_action(self.env.env().controller(), z, command)
    }

    fn command_of(&self, z: &[f64], action: &[f64]) -> Vec<f64> {
        self.space
            .command_of(self.env.env().controller(), z, action)
    }

    fn command_frame(&self, z: &[f64]) -> Frame {
        self.space.command_frame(self.env.env().controller(), z)
    }

    fn command_bound(&self) -> Vec<f64> {
        self.space.command_bound()
    }

    fn tracked_rows(&self, z: &[f64]) -> Vec<Vec<f64>> {
        self.space.tracked_rows(self.env.env().controller(), z)
    }
}

/// The chart of a space at a controller, for loops that have no plant.
pub(super) struct SpaceChart<'a> {
    pub(super) space: CommandSpace,
    pub(super) controller: &'a Controller,
}

impl DynamicsChart for SpaceChart<'_> {
    fn dynamics_action(&self, z: &[f64], command: &[f64]) -> Vec<f64> {
        self.space.dynamics_action(self.controller, z, command)
    }

    fn command_of(&self, z: &[f64], action: &[f64]) -> Vec<f64> {
        self.space.command_of(self.controller, z, action)
    }

    fn command_frame(&self, z: &[f64]) -> Frame {
        self.space.command_frame(self.controller, z)
    }

    fn command_bound(&self) -> Vec<f64> {
        self.space.command_bound()
    }

    fn tracked_rows(&self, z: &[f64]) -> Vec<Vec<f64>> {
        self.space.tracked_rows(self.controller, z)
    }
}

/// What acts in a closed loop: a controller made fresh for each episode, from the task's
/// environment (its control mode and arm). The scripted solver ([`Scripted`]) or a learned
/// policy (`eval::bc`) behind the same [`Solver`](tasks::solver::Solver) interface, so every
/// arm deploys its corrections around either.
pub trait MakeController: Send + Sync + std::fmt::Debug {
    fn make(&self, env: &tasks::Env) -> Box<dyn tasks::solver::Solver>;

    /// Everything that decides how its controllers act: two makers with the same key make
    /// controllers that act alike. `None` (the default): none can stand in for this one.
    fn key(&self) -> Option<String> {
        None
    }
}

/// The task's scripted solver.
#[derive(Debug, Clone, Copy, Default)]
pub struct Scripted;

impl MakeController for Scripted {
    fn make(&self, env: &tasks::Env) -> Box<dyn tasks::solver::Solver> {
        env.solver()
    }

    fn key(&self) -> Option<String> {
        Some("scripted".to_owned())
    }
}

/// Runs the task's scripted solver on `env` from `seed` with `correction` deployed, through
/// csa-core's closed loop ([`csa_core::probe::run_episode`]): each step the solver sees the
/// corrected perception (led through any delay), its command is corrected, and the
/// deployment executes it.
pub fn run_episode(
    env: &mut ShiftedEnv,
    correction: &Correction,
    seed: u64,
) -> Result<Episode, CsaError> {
    run_episode_with(env, &mut StatePerception, correction, seed)
}

/// [`run_episode`] with the controller perceiving through `perception` (rendered frames in
/// the vision protocols).
pub fn run_episode_with(
    env: &mut ShiftedEnv,
    perception: &mut dyn Perception,
    correction: &Correction,
    seed: u64,
) -> Result<Episode, CsaError> {
    run_episode_by(env, perception, &Scripted, correction, seed)
}

/// [`run_episode_with`] with the controller `controller` makes instead of the scripted
/// solver.
pub fn run_episode_by(
    env: &mut ShiftedEnv,
    perception: &mut dyn Perception,
    controller: &dyn MakeController,
    correction: &Correction,
    seed: u64,
) -> Result<Episode, CsaError> {
    record_episode(env, perception, controller, correction, seed, None)
}

/// What a recorded episode keeps, and the execution noise it runs under.
#[derive(Debug)]
pub struct Recording<'a> {
    pub steps: &'a mut Vec<RecordedStep>,
    /// Uniform noise of this standard deviation is added to each motion entry (the first
    /// [`CommandSpace::arm_command_dim`]) of the command the deployment executes, while the step records the
    /// command without it: demonstrations that visit states off the solver's own path, each
    /// labelled with what the solver asked for there (DART's noise injection). 0 for none.
    pub noise: f64,
    pub rng: rand_chacha::ChaCha8Rng,
}

/// One step of a recorded episode: what the controller would have perceived with no
/// observation correction (the deployment's own observation space, through the
/// projected-pixel perception whatever the loop perceives through), the controller's phase
/// after acting, and the command sent to the deployment after every correction (before any
/// execution noise, [`Recording::noise`]).
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedStep {
    pub seen: TaskState,
    pub phase: tasks::solver::Phase,
    pub command: Vec<f64>,
}

/// [`run_episode_by`], keeping every step in `record` when given.
pub fn record_episode(
    env: &mut ShiftedEnv,
    perception: &mut dyn Perception,
    controller: &dyn MakeController,
    correction: &Correction,
    seed: u64,
    record: Option<&mut Recording<'_>>,
) -> Result<Episode, CsaError> {
    let mut solver = controller.make(env.env());
    // The solver's documented budget (the task file states it), not ManiSkill's 50 steps.
    let budget = env.env().entry().solver_budget;
    let recording = record.is_some();
    let noise = record.as_ref().map_or(0.0, |r| r.noise);
    let noise_rng = record.as_ref().map(|r| r.rng.clone());
    let space = CommandSpace::of(env.env().control_mode(), correction.coords);
    let mut plant = TaskPlant {
        env,
        space,
        coords: correction.coords,
        perception,
        diverged: None,
        record: recording.then(Vec::new),
        raw: None,
        noise,
        noise_rng,
        source_lead: SourceLead::default(),
    };
    let phases = std::cell::RefCell::new(Vec::new());
    let mut controller = |seen: &TaskState, led: &[f64]| {
        let command = act_led(solver.as_mut(), space, seen, led);
        if recording {
            phases.borrow_mut().push(solver.phase());
        }
        command
    };
    let outcome =
        csa_core::probe::run_episode(&mut plant, &mut controller, correction, seed, budget)?;
    if let (Some(out), Some(steps)) = (record, plant.record.take()) {
        let phases = phases.into_inner();
        // One phase per controller call and one step per executed command: every step the
        // loop takes calls the controller once, then steps once.
        debug_assert_eq!(steps.len(), phases.len());
        if let Some(rng) = plant.noise_rng.take() {
            out.rng = rng;
        }
        out.steps.extend(
            steps
                .into_iter()
                .zip(phases)
                .map(|((seen, command), phase)| RecordedStep {
                    seen,
                    phase,
                    command,
                }),
        );
    }
    Ok(Episode {
        success: outcome.success,
        steps: outcome.steps,
        diverged: plant.diverged,
        mean_action_correction: outcome.mean_action_correction,
    })
}

/// The solver's command at a perceived state: a led `z` (a fitted delay lead) moves the TCP
/// state the solver sees ([`unflatten`]); otherwise it acts on what was perceived, or on
/// what a simulator lead simulated, whose `z` is its own.
///
/// Only the TCP space has a fitted lead: the protocols in joint space and in the drive's
/// coordinates refuse a delay without the simulator lead (`protocol::probes::validate_probes_in`,
/// and csa-core's identification), so no lead model is ever fitted there.
pub(super) fn act_led(
    solver: &mut dyn tasks::solver::Solver,
    space: CommandSpace,
    seen: &TaskState,
    led: &[f64],
) -> Vec<f64> {
    if led == space.flatten(seen).as_slice() {
        return solver.act(seen);
    }
    assert_eq!(
        space,
        CommandSpace::Tcp,
        "a fitted delay lead on a joint-state z: validation refuses one there"
    );
    solver.act(&unflatten(seen, led))
}
