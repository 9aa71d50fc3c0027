//! Exact-reset probes over a task's deployments ([`TaskProbes`], a `csa_core::ProbeSource`):
//! states stored along source solver episodes (`tasks::run_episode_observed`, the one
//! scripted episode loop), restored into the source and each deployment.

use std::collections::BTreeMap;

use super::space::{CommandSpace, bound_command};
use csa_core::ResolvedSpec;
use csa_core::ident::dynamics::TransitionPair;
use csa_core::ident::frame::Frame;
use csa_core::mask::Mask;
use csa_core::probe::{
    DynamicsChart, DynamicsCoords, Executed, ObsPair, ProbeSource, TrackCorrection, Tracked,
};
use mujoco::{Model, Snapshot};
use rand::{Rng, RngCore};
use std::sync::Arc;
use tasks::sensor::SensorCamera;
use tasks::{EnvOptions, ShiftedEnv, TaskError};

/// The source deployment: no factor active.
pub fn source_spec() -> ResolvedSpec {
    ResolvedSpec {
        observation: None,
        policy: None,
        actuator: None,
        frame: None,
        dynamics: None,
    }
}

/// One stored probe state: a snapshot along a source solver trajectory, with what the
/// solver did there.
#[derive(Debug, Clone)]
struct ProbeState {
    /// The episode the state was captured in: a task whose scene changes between episodes
    /// (PegInsertionSide's sizes) is configured for it before the state is restored.
    episode: u64,
    snapshot: Snapshot,
    elapsed_steps: usize,
    solver_action: Vec<f64>,
    /// The solver's commands on the steps before this state, oldest first (at most
    /// [`HISTORY`]): what a delayed deployment restored here has in flight.
    history: Vec<Vec<f64>>,
    /// The solver's commands from this state on, its own first (at most [`HISTORY`]): the
    /// command windows a direct delay lead is fitted on.
    next: Vec<Vec<f64>>,
    /// The TCP's rotation relative to the root here, the command frame of a deployment that
    /// reads commands in the TCP's frame (the same in every deployment restored here).
    frame: Frame,
}

/// How many of the solver's earlier commands a probe state keeps; longer than any delay
/// a ShiftSpec may ask for with a useful step budget.
const HISTORY: usize = 16;

/// Source commands a probe state keeps after it: the longest tracking probe
/// ([`ProbeSource::track`]), and so the longest horizon a correction may be chosen on.
pub const TRACKED_COMMANDS: usize = HISTORY;

/// Exact-reset probes of one task under one seed's resolved ShiftSpec: the source and one
/// deployment per mask, built on demand, all restored to the same stored states.
#[derive(Debug)]
pub struct TaskProbes {
    task: String,
    /// The source scene every deployment is built on (dynamics edits go to copies).
    scene: Arc<Model>,
    options: EnvOptions,
    spec: ResolvedSpec,
    pub(super) source: ShiftedEnv,
    deployments: BTreeMap<String, ShiftedEnv>,
    states: Vec<ProbeState>,
    /// Standard deviation of the noise added to each entry of the solver's command.
    noise: f64,
    /// The noise of the policy fit's command sequences, when wider than `noise`
    /// ([`TaskProbes::with_command_noise`]).
    command_noise: Option<f64>,
    /// With it, observation probes are rendered frames ([`TaskProbes::render_observations`]);
    /// without, projected pixels.
    camera: Option<SensorCamera>,
    /// The coordinates of the transition pairs ([`TaskProbes::in_coords`]).
    coords: DynamicsCoords,
}

impl TaskProbes {
    /// Runs the source solver for the given episodes and keeps every `every`-th state.
    /// `scene` is the task's loaded scene, shared by the source and every deployment.
    pub fn collect(
        task: &str,
        scene: Arc<Model>,
        options: EnvOptions,
        spec: &ResolvedSpec,
        episode_seeds: &[u64],
        every: usize,
        noise: f64,
    ) -> Result<TaskProbes, TaskError> {
        let mut source =
            ShiftedEnv::with_source(task, scene.clone(), options.clone(), &source_spec())?;
        let mut states = Vec::new();
        let every = every.max(1);
        let budget = source.env().entry().solver_budget;
        for &seed in episode_seeds {
            let mut solver = source.env().solver();
            // The one scripted episode loop: the observer sees the state after the reset and
            // after each step; a stored state is the one before a step, completed with that
            // step's action when the next event brings it.
            let mut pending: Option<ProbeState> = None;
            let mut sent: Vec<Vec<f64>> = Vec::new();
            let first = states.len();
            tasks::run_episode_observed(
                source.env_mut(),
                solver.as_mut(),
                seed,
                budget,
                &mut |event| {
                    if let Some(mut state) = pending.take() {
                        state.solver_action = event.action.to_vec();
                        states.push(state);
                    }
                    if event.step > 0 {
                        sent.push(event.action.to_vec());
                    }
                    if event.step % every == 0 && event.step < budget {
                        pending = Some(ProbeState {
                            episode: seed,
                            snapshot: Snapshot::capture(event.env.sim().data()),
                            elapsed_steps: event.step,
                            solver_action: Vec::new(),
                            history: sent[sent.len().saturating_sub(HISTORY)..].to_vec(),
                            next: Vec::new(),
                            frame: event.env.sim().tcp_rotation_in_base(),
                        });
                    }
                    Ok(())
                },
            )?;
            // `sent[k]` is the command of step `k`.
            for state in &mut states[first..] {
                let from = state.elapsed_steps.min(sent.len());
                state.next = sent[from..(from + HISTORY).min(sent.len())].to_vec();
                debug_assert!(
                    state.next.first().is_none_or(|a| *a == state.solver_action),
                    "a state's first next command is its own"
                );
            }
        }
        Ok(TaskProbes {
            task: task.to_string(),
            scene,
            options,
            spec: spec.clone(),
            source,
            deployments: BTreeMap::new(),
            states,
            noise,
            command_noise: None,
            camera: None,
            coords: DynamicsCoords::Command,
        })
    }

    /// The solver's action at `state` plus uniform noise of standard deviation `noise` on
    /// every entry, bounded as the controller bounds a command.
    fn noisy_action(&self, state: usize, noise: f64, rng: &mut dyn RngCore) -> Vec<f64> {
        self.noisy(self.states[state].solver_action.clone(), noise, rng)
    }

    /// `action` plus uniform noise of standard deviation `noise` on every entry, bounded.
    fn noisy(&self, mut action: Vec<f64>, noise: f64, rng: &mut dyn RngCore) -> Vec<f64> {
        // Every entry is excited, rotation and gripper included: an entry the probes never
        // vary is collinear with the model's constant term, and the action solve would then
        // move it freely.
        for a in action.iter_mut() {
            // Uniform noise with the configured standard deviation (half-width σ√3).
            let half = noise * 3f64.sqrt();
            *a += rng.random_range(-half..=half);
        }
        let entries = action.len();
        bound_command(self.source.env(), &mut action, entries);
        action
    }

    /// Spreads the policy fit's command sequences with noise `noise` instead of the probes'
    /// own (an actuator curve needs commands over the whole range).
    pub fn with_command_noise(mut self, noise: Option<f64>) -> TaskProbes {
        self.command_noise = noise;
        self
    }

    /// The ShiftSpec whose masks the deployments apply.
    pub fn spec(&self) -> &ResolvedSpec {
        &self.spec
    }

    /// Makes the transition pairs' `z` and actions those of `coords` ([`CommandSpace::of`]).
    pub fn in_coords(mut self, coords: DynamicsCoords) -> TaskProbes {
        self.coords = coords;
        self
    }

    /// Makes observation probes rendered: the source's and the deployment's base-camera RGB
    /// at the restored state, the deployment's under its observation shift (the vision
    /// protocols' identification; DESIGN §4). The renderer lives on this thread.
    pub fn render_observations(&mut self) -> Result<(), TaskError> {
        self.camera = Some(SensorCamera::new(self.scene.clone(), true)?);
        Ok(())
    }

    /// The space of `z` and of the commands the operators act on: the controller's, with
    /// the dynamics in the configured coordinates.
    fn space(&self) -> CommandSpace {
        CommandSpace::of(self.options.control_mode, self.coords)
    }

    pub(super) fn deployment(&mut self, mask: Mask) -> Result<&mut ShiftedEnv, TaskError> {
        let key = mask.to_string();
        if !self.deployments.contains_key(&key) {
            let mut env = ShiftedEnv::with_source(
                &self.task,
                self.scene.clone(),
                self.options.clone(),
                &self.spec.masked(mask),
            )?;
            // Restoring needs an episode in progress; any seed starts one.
            env.reset(0)?;
            self.deployments.insert(key.clone(), env);
        }
        Ok(self.deployments.get_mut(&key).expect("inserted above"))
    }

    /// Restores the deployment `mask` at probe state `state`, with the solver's earlier
    /// commands in flight if it has a delay.
    /// Also gives the source the scene of the state's episode, so that a restore of the
    /// source (`restore_both`, `restore_lagged`) finds it configured.
    fn restore_deployment(&mut self, state: usize, mask: Mask) -> Result<(), TaskError> {
        let probe = &self.states[state];
        let (episode, snapshot, elapsed, history) = (
            probe.episode,
            probe.snapshot.clone(),
            probe.elapsed_steps,
            probe.history.clone(),
        );
        self.source.env_mut().configure(episode)?;
        let deployed = self.deployment(mask)?;
        deployed.env_mut().configure(episode)?;
        deployed.restore_with_history(&snapshot, elapsed, &history)
    }

    pub(super) fn restore_both(&mut self, state: usize, mask: Mask) -> Result<(), TaskError> {
        let (snapshot, elapsed) = (
            self.states[state].snapshot.clone(),
            self.states[state].elapsed_steps,
        );
        self.restore_deployment(state, mask)?;
        self.source.restore(&snapshot, elapsed)
    }

    /// Restores the deployment at `state`, sends it `command` on `lag` steps, and restores
    /// the source at the simulation state it reached (the source has no queue).
    fn restore_lagged(
        &mut self,
        state: usize,
        command: &[f64],
        lag: usize,
        mask: Mask,
    ) -> Result<(), TaskError> {
        if lag == 0 {
            return self.restore_both(state, mask);
        }
        self.restore_deployment(state, mask)?;
        let deployed = self.deployment(mask)?;
        for _ in 0..lag {
            deployed.step(command)?;
        }
        let reached = deployed.capture();
        self.source.restore(&reached.sim, reached.elapsed_steps)
    }
}

impl TaskProbes {
    /// The source's and the deployment `mask`'s RGB at the state both were restored to.
    fn render_pair(&mut self, camera: &mut SensorCamera, mask: Mask) -> Result<ObsPair, TaskError> {
        let source = rgb_image(camera.capture(&self.source)?);
        let deployed = self.deployment(mask)?;
        let shifted = rgb_image(camera.capture(deployed)?);
        let points = deployed.view_points(&deployed.true_state());
        Ok(ObsPair::Images {
            source,
            shifted,
            points,
        })
    }
}

/// A frame's RGB as csa-core's image, values in `[0, 1]`.
pub fn rgb_image(frame: &mujoco::Frame) -> csa_core::Image {
    csa_core::Image::new(
        frame.width,
        frame.height,
        3,
        frame.rgb.iter().map(|&v| f32::from(v) / 255.0).collect(),
    )
    .expect("a frame holds 3 · width · height bytes")
}

impl ProbeSource for TaskProbes {
    type Error = TaskError;

    fn n_states(&self) -> usize {
        self.states.len()
    }

    fn state_dim(&self) -> usize {
        self.space().state_dim()
    }

    fn action_dim(&self) -> usize {
        self.options.control_mode.action_dim()
    }

    fn arm_dim(&self) -> usize {
        self.space().arm_dim()
    }

    fn corrected_dim(&self) -> usize {
        self.space().corrected_dim()
    }

    fn dynamics_coords(&self) -> DynamicsCoords {
        self.coords
    }

    fn chart(&self) -> &dyn DynamicsChart {
        self
    }

    fn probe_action(&mut self, state: usize, rng: &mut dyn RngCore) -> Vec<f64> {
        self.noisy_action(state, self.noise, rng)
    }

    fn command_probe(&mut self, state: usize, rng: &mut dyn RngCore) -> Vec<f64> {
        let noise = self.command_noise.unwrap_or(self.noise);
        self.noisy_action(state, noise, rng)
    }

    fn nominal_action(&self, state: usize) -> Vec<f64> {
        self.states[state].solver_action.clone()
    }

    fn observe_pair(&mut self, state: usize, mask: Mask) -> Result<ObsPair, TaskError> {
        self.restore_both(state, mask)?;
        if let Some(mut camera) = self.camera.take() {
            let pair = self.render_pair(&mut camera, mask);
            self.camera = Some(camera);
            return pair;
        }
        let source = self.source.object_pixels(&self.source.true_state());
        let deployed = self.deployment(mask)?;
        let truth = deployed.true_state();
        let shifted = deployed.object_pixels(&truth);
        let points = deployed.view_points(&truth);
        Ok(ObsPair::Pixels {
            source,
            shifted,
            points,
        })
    }

    fn execute_sequence(
        &mut self,
        state: usize,
        commands: &[Vec<f64>],
        mask: Mask,
    ) -> Result<Executed, TaskError> {
        self.restore_both(state, mask)?;
        let reads_frames = self.space().reads_frames();
        let deployed = self.deployment(mask)?;
        let (mut executed, mut frames) = (Vec::new(), Vec::new());
        for c in commands {
            frames.push(if reads_frames {
                deployed.command_frame()
            } else {
                Frame::identity()
            });
            executed.push(deployed.step(c)?.1);
        }
        Ok(Executed {
            commands: executed,
            frames,
        })
    }

    fn command_frame(&self, state: usize) -> Frame {
        if self.space().reads_frames() {
            self.states[state].frame
        } else {
            Frame::identity()
        }
    }

    fn step_pair_commanded(
        &mut self,
        state: usize,
        action: &[f64],
        command: &[f64],
        lag: usize,
        mask: Mask,
    ) -> Result<TransitionPair, TaskError> {
        self.restore_lagged(state, command, lag, mask)?;
        let space = self.space();
        let z = space.flatten(&self.source.true_state());
        let recorded = space.dynamics_action(self.source.env().controller(), &z, action);
        self.source.step(action)?;
        let z_next_source = space.flatten(&self.source.true_state());
        let deployed = self.deployment(mask)?;
        deployed.step(command)?;
        let z_next_shifted = space.flatten(&deployed.true_state());
        Ok(TransitionPair {
            state,
            z,
            action: recorded,
            z_next_source,
            z_next_shifted,
        })
    }

    fn lead_window(
        &mut self,
        state: usize,
        steps: usize,
        rng: &mut dyn RngCore,
    ) -> Result<Option<TransitionPair>, TaskError> {
        if self.states[state].next.len() < steps {
            return Ok(None);
        }
        let commands: Vec<Vec<f64>> = self.states[state].next[..steps]
            .iter()
            .map(|a| self.noisy(a.clone(), self.noise, rng))
            .collect();
        let (episode, snapshot, elapsed) = {
            let probe = &self.states[state];
            (probe.episode, probe.snapshot.clone(), probe.elapsed_steps)
        };
        self.source.env_mut().configure(episode)?;
        self.source.restore(&snapshot, elapsed)?;
        let space = self.space();
        let z = space.flatten(&self.source.true_state());
        for command in &commands {
            self.source.step(command)?;
        }
        let after = space.flatten(&self.source.true_state());
        Ok(Some(TransitionPair {
            state,
            z,
            action: commands.concat(),
            z_next_source: after.clone(),
            z_next_shifted: after,
        }))
    }

    fn track(
        &mut self,
        state: usize,
        steps: usize,
        correct: &mut TrackCorrection<'_>,
        mask: Mask,
    ) -> Result<Option<Tracked>, TaskError> {
        if self.states[state].next.len() < steps {
            return Ok(None);
        }
        let commands = self.states[state].next[..steps].to_vec();
        self.restore_both(state, mask)?;
        let space = self.space();
        let (mut source, mut shifted) = (Vec::with_capacity(steps), Vec::with_capacity(steps));
        for command in &commands {
            self.source.step(command)?;
            source.push(space.flatten(&self.source.true_state()));
            let z = space.flatten(&self.deployment(mask)?.true_state());
            let sent = correct(&*self, &z, command);
            let deployed = self.deployment(mask)?;
            deployed.step(&sent)?;
            shifted.push(space.flatten(&deployed.true_state()));
        }
        Ok(Some(Tracked { source, shifted }))
    }

    fn step_shifted(
        &mut self,
        state: usize,
        command: &[f64],
        lag: usize,
        mask: Mask,
    ) -> Result<Vec<f64>, TaskError> {
        self.restore_deployment(state, mask)?;
        let space = self.space();
        let deployed = self.deployment(mask)?;
        for _ in 0..=lag {
            deployed.step(command)?;
        }
        Ok(space.flatten(&deployed.true_state()))
    }
}

impl DynamicsChart for TaskProbes {
    fn dynamics_action(&self, z: &[f64], command: &[f64]) -> Vec<f64> {
        self.space()
            .dynamics_action(self.source.env().controller(), z, command)
    }

    fn command_of(&self, z: &[f64], action: &[f64]) -> Vec<f64> {
        self.space()
            .command_of(self.source.env().controller(), z, action)
    }

    fn command_frame(&self, z: &[f64]) -> Frame {
        self.space()
            .command_frame(self.source.env().controller(), z)
    }

    fn command_bound(&self) -> Vec<f64> {
        self.space().command_bound()
    }

    fn tracked_rows(&self, z: &[f64]) -> Vec<Vec<f64>> {
        self.space().tracked_rows(self.source.env().controller(), z)
    }
}
