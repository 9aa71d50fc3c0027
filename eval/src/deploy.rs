//! The simulator side of CSA for the state protocols: exact-reset probes over a task's
//! deployments ([`TaskProbes`], a `csa_core::ProbeSource`) and closed-loop episodes of the
//! scripted solver with a correction deployed ([`run_episode`]).

use std::collections::BTreeMap;

use csa_core::ident::dynamics::TransitionPair;
use csa_core::mask::Mask;
use csa_core::probe::{
    ClosedLoopPlant, DynamicsChart, DynamicsCoords, ObsPair, PlantStatus, ProbeSource,
};
use csa_core::{Correction, CsaError, ObsCorrection, ResolvedSpec};
use mujoco::{Model, Snapshot};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use rand::{Rng, RngCore};
use std::sync::Arc;
use tasks::controller::{Controller, EE_POS_LIMIT, EE_ROT_LIMIT};
use tasks::kinematics::{ARM_DOF, ArmChain, pose_error};
use tasks::sensor::SensorCamera;
use tasks::{ControlMode, EnvOptions, ShiftedEnv, TaskError, TaskState};

use crate::perception::{Perception, StatePerception};

/// Length of the arm part of a `pd_ee_delta_pose` command that the policy factor remaps:
/// the TCP translation (the rotation and gripper entries pass through).
pub const ARM_DIM: usize = 3;

/// Leading `pd_ee_delta_pose` entries the dynamics correction may change: the TCP
/// translation and rotation. The gripper entry is the solver's open/close choice and passes
/// through.
pub const CORRECTED_DIM: usize = 6;

/// Length of the joint-space `z` ([`flatten_joints`]): the arm's joint positions, the
/// gripper opening, the joints' motion over one control step.
pub const JOINT_STATE_DIM: usize = 2 * ARM_DOF + 1;

/// The space the operators of a state protocol work in, chosen by the controller and the
/// dynamics operator's coordinates ([`DynamicsCoords`]): what `z` is, which leading command
/// entries the policy remap covers, what the dynamics operator's actions are and which of
/// their entries the correction may change. The operators and their fits are the same in
/// every space; only the coordinates differ.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CommandSpace {
    /// `pd_ee_delta_pose` (every cube protocol, `peg-pose7`): `z` is [`flatten`]'s TCP state;
    /// the remap covers the TCP translation ([`ARM_DIM`]), the correction the translation
    /// and rotation ([`CORRECTED_DIM`]).
    Tcp,
    /// `pd_ee_delta_pose` commands with the dynamics operator in the drive's coordinates
    /// ([`DynamicsCoords::Drive`]): `z` is [`flatten_joints`]'s joint state, and the
    /// operator's action is the joint targets the controller's IK makes of the command at
    /// `z`, then the gripper entry. The remap covers the TCP translation, as in `Tcp`; the
    /// correction covers the seven joint targets, and a corrected target goes back to a TCP
    /// delta through forward kinematics ([`CommandSpace::command_of`]). A drive-gain error is
    /// exactly a change of the targets' coefficient here, as in `Joint`, where in `Tcp` it is
    /// a configuration-dependent pull that an affine model of the TCP state bends. The solve
    /// is free in seven targets and a TCP delta has six entries, so the part of a correction
    /// along the arm's null space is lost on the way back (the controller's IK picks its
    /// own); the validation probes step the command actually sent, so the `(ridge, mix)`
    /// choice sees that loss.
    TcpDrive,
    /// `pd_joint_pos` (`peg-joint8`) and `pd_joint_delta_pos` (no protocol uses it): `z` is
    /// [`flatten_joints`]'s joint state; the remap and the correction cover the seven arm
    /// joint entries (the gripper entry passes through both).
    Joint,
}

impl CommandSpace {
    /// The space of a controller's commands, with the dynamics operator in `coords`. In
    /// joint space the commands are the drive's setpoints already, so both coordinates are
    /// the same there.
    pub fn of(mode: ControlMode, coords: DynamicsCoords) -> CommandSpace {
        match (mode, coords) {
            (ControlMode::PdEeDeltaPose, DynamicsCoords::Command) => CommandSpace::Tcp,
            (ControlMode::PdEeDeltaPose, DynamicsCoords::Drive) => CommandSpace::TcpDrive,
            (ControlMode::PdJointPos | ControlMode::PdJointDeltaPos, _) => CommandSpace::Joint,
        }
    }

    /// `z` of a task state in this space.
    pub fn flatten(self, state: &TaskState) -> Vec<f64> {
        match self {
            CommandSpace::Tcp => flatten(state),
            CommandSpace::TcpDrive | CommandSpace::Joint => flatten_joints(state),
        }
    }

    /// Length of `z`.
    pub fn state_dim(self) -> usize {
        match self {
            CommandSpace::Tcp => STATE_DIM,
            CommandSpace::TcpDrive | CommandSpace::Joint => JOINT_STATE_DIM,
        }
    }

    /// Leading command entries the policy remap covers.
    pub fn arm_dim(self) -> usize {
        match self {
            CommandSpace::Tcp | CommandSpace::TcpDrive => ARM_DIM,
            CommandSpace::Joint => ARM_DOF,
        }
    }

    /// Leading entries of the dynamics operator's action the correction may change.
    pub fn corrected_dim(self) -> usize {
        match self {
            CommandSpace::Tcp => CORRECTED_DIM,
            CommandSpace::TcpDrive | CommandSpace::Joint => ARM_DOF,
        }
    }

    /// Leading command entries that move the arm (the rest is the gripper's).
    pub fn arm_command_dim(self) -> usize {
        match self {
            CommandSpace::Tcp | CommandSpace::TcpDrive => CORRECTED_DIM,
            CommandSpace::Joint => ARM_DOF,
        }
    }

    /// The dynamics operator's action for `command` at `z` (this space's): the command
    /// itself, except in `TcpDrive`, where it is the joint targets `controller` makes of
    /// the command from the joints in `z` (the controller clips the translation per entry
    /// and the rotation by its norm), then the gripper entry, clipped as the controller
    /// clips it.
    pub fn dynamics_action(self, controller: &Controller, z: &[f64], command: &[f64]) -> Vec<f64> {
        if self != CommandSpace::TcpDrive {
            return command.to_vec();
        }
        // A command the controller refuses (a non-finite entry) stays unusable, so the
        // corrected command is too and the step that sends it reports the error.
        let Ok(targets) = controller.clone().targets(command, &joints_of(z)) else {
            return vec![f64::NAN; ARM_DOF + 1];
        };
        let mut action = targets.arm.to_vec();
        action.push(command[CORRECTED_DIM].clamp(-1.0, 1.0));
        action
    }

    /// The command that realizes the dynamics action `action` at `z`: the action itself,
    /// except in `TcpDrive`, where it is the TCP delta from the pose of the joints in `z` to
    /// the pose of the joint targets in `action` (forward kinematics, in units of the
    /// controller's bounds, which clip it), then the gripper entry.
    pub fn command_of(self, controller: &Controller, z: &[f64], action: &[f64]) -> Vec<f64> {
        if self != CommandSpace::TcpDrive {
            return action.to_vec();
        }
        let delta = tcp_delta_between(controller.chain(), &joints_of(action), &joints_of(z));
        let mut command = Vec::with_capacity(CORRECTED_DIM + 1);
        command.extend_from_slice(&delta);
        command.push(action[ARM_DOF]);
        command
    }
}

/// The `pd_ee_delta_pose` TCP delta, in units of the controller's bounds and unclipped, that
/// moves the TCP from the pose of joints `current` to that of joints `target`: the
/// forward-kinematics pose error turned from the world's axes into the robot root's, which
/// the controller moves along. The drive's coordinates and the exact inverse both use it.
pub fn tcp_delta_between(
    chain: &ArmChain,
    target: &[f64; ARM_DOF],
    current: &[f64; ARM_DOF],
) -> [f64; CORRECTED_DIM] {
    let error = pose_error(&chain.fk(target), &chain.fk(current));
    let to_root = chain.base.rotation.inverse();
    let translation = to_root * error.fixed_rows::<3>(0).into_owned();
    let rotation = to_root * error.fixed_rows::<3>(3).into_owned();
    let mut delta = [0.0; CORRECTED_DIM];
    for i in 0..3 {
        delta[i] = translation[i] / EE_POS_LIMIT;
        delta[i + 3] = rotation[i] / EE_ROT_LIMIT;
    }
    delta
}

/// The leading seven entries of `v` (the joints of a joint-space `z`, or joint targets).
fn joints_of(v: &[f64]) -> [f64; ARM_DOF] {
    let mut q = [0.0; ARM_DOF];
    q.copy_from_slice(&v[..ARM_DOF]);
    q
}

/// The joint-space `z` (`peg-joint8`): the arm's seven joint positions, the gripper
/// opening, and the joints' velocities times the control step (rad), the motion over one
/// step at the current speed, on the scale of the positions. It is the state a joint
/// position drive acts on: each joint's next position depends on its target, its position
/// and, because the drive lags, its velocity. A drive-gain error is exactly a change of the
/// target's coefficient in that response, which an affine model of `z` carries.
pub fn flatten_joints(state: &TaskState) -> Vec<f64> {
    let mut z = Vec::with_capacity(JOINT_STATE_DIM);
    z.extend_from_slice(&state.arm_qpos);
    z.push(state.gripper_opening());
    z.extend(state.arm_qvel.iter().map(|v| v * tasks::sim::CONTROL_DT));
    z
}

/// Entries of `z` before the gripper opening: TCP position, then its orientation.
const TCP_DIM: usize = 6;

/// Length of `z`: the TCP pose, the gripper opening and the TCP's motion over one control
/// step.
pub const STATE_DIM: usize = TCP_DIM + 1 + 6;

/// The flat task state `z` the fits work on (method revision 5): the robot's own state.
/// The TCP position (3), the TCP orientation (3: the world x and y components of the
/// gripper's approach axis, which are its tilt, and the yaw), the gripper opening, then the
/// TCP's velocity (linear, then angular) times the control step, i.e. how far it moves in
/// one step at its current speed (m, rad), so that it is on the scale of the pose entries.
///
/// The orientation is there because an arm-level dynamics shift moves it as much as the
/// position, and the solver waits for it (StackCube's closes the gripper once the TCP is
/// within 0.05 rad of the planned orientation, or after a 20-step timeout). Both
/// parts respond linearly to a `pd_ee_delta_pose` rotation to first order, whatever the
/// yaw: tilt by `r × axis`, yaw by `r_z`. The yaw is the task state's, in (−π, π]; on
/// every task the solvers keep it more than 0.3 rad from the wrap at ±π (tested).
///
/// The velocity is there because the drive lags (its damping-to-stiffness ratio is 0.1 s,
/// two control steps), so the next state depends on the motion already under way, and a
/// damping shift acts on nothing else. The objects are not in `z`: the dynamics
/// correction restores the robot's response, and the objects follow it through contact.
/// Revision 4's `z` (pose, gripper, object centres, no velocity) gave the gain single's
/// own inverse 0.67 on StackCube at ×0.97 where this one gives 1.00 (the robustness
/// sweeps in `docs/CSA_RESIDUAL.md`; `eval/examples/dynamics_features.rs` compares
/// feature sets).
pub fn flatten(state: &TaskState) -> Vec<f64> {
    let mut z = Vec::with_capacity(STATE_DIM);
    z.extend_from_slice(&state.tcp_pos);
    let [w, x, y, q_z] = state.tcp_quat;
    let axis = UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, q_z)) * Vector3::z();
    z.extend_from_slice(&[axis.x, axis.y, state.tcp_yaw]);
    z.push(state.gripper_opening());
    z.extend(state.tcp_vel.iter().map(|v| v * tasks::sim::CONTROL_DT));
    z
}

/// Writes a (predicted) flat state back into a task state: the TCP position, orientation,
/// gripper opening and velocity, and an object the gripper touches (holds or pushes)
/// translated with the TCP; the joints, the other objects and the goal stay as in `state`.
///
/// The delay lead uses it: the solver then acts on the TCP pose predicted for the step its
/// command will execute on. The orientation is rebuilt from the current one: first turned
/// about world z by the change of yaw, then by the shortest arc from its approach axis to
/// the predicted one (whose vertical component keeps the current sign), so tilt and yaw
/// match the prediction to first order. The joint positions stay current; the solvers read
/// them only to scale a step's size, not its direction.
pub fn unflatten(state: &TaskState, z: &[f64]) -> TaskState {
    let mut out = state.clone();
    out.tcp_pos.copy_from_slice(&z[..3]);
    // What the gripper touches (holds or pushes) moves with it.
    for object in out.objects.iter_mut().filter(|o| o.touching) {
        for ((p, led), now) in object.pos.iter_mut().zip(&z[..3]).zip(&state.tcp_pos) {
            *p += led - now;
        }
    }
    let [w, x, y, q_z] = state.tcp_quat;
    let current = UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, q_z));
    let turn = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), z[5] - state.tcp_yaw);
    let turned = turn * current;
    let axis = turned * Vector3::z();
    let (ax, ay) = (z[3], z[4]);
    let vertical = (1.0 - ax * ax - ay * ay).max(0.0).sqrt().copysign(axis.z);
    let target = Vector3::new(ax, ay, vertical);
    let tilt =
        UnitQuaternion::rotation_between(&axis, &target).unwrap_or_else(UnitQuaternion::identity);
    let led = tilt * turned;
    out.tcp_quat = [led.w, led.i, led.j, led.k];
    out.tcp_yaw = tasks::state::yaw_of_quat(out.tcp_quat);
    out.fingers = [0.5 * z[TCP_DIM], 0.5 * z[TCP_DIM]];
    for (v, zi) in out.tcp_vel.iter_mut().zip(&z[TCP_DIM + 1..STATE_DIM]) {
        *v = zi / tasks::sim::CONTROL_DT;
    }
    out
}

/// The source deployment: no factor active.
pub fn source_spec() -> ResolvedSpec {
    ResolvedSpec {
        observation: None,
        policy: None,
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
}

/// How many of the solver's earlier commands a probe state keeps; longer than any delay
/// a ShiftSpec may ask for with a useful step budget.
const HISTORY: usize = 16;

/// Exact-reset probes of one task under one seed's resolved ShiftSpec: the source and one
/// deployment per mask, built on demand, all restored to the same stored states.
#[derive(Debug)]
pub struct TaskProbes {
    task: String,
    /// The source scene every deployment is built on (dynamics edits go to copies).
    scene: Arc<Model>,
    options: EnvOptions,
    spec: ResolvedSpec,
    source: ShiftedEnv,
    deployments: BTreeMap<String, ShiftedEnv>,
    states: Vec<ProbeState>,
    /// Standard deviation of the noise added to each entry of the solver's command.
    noise: f64,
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
        for &seed in episode_seeds {
            let mut solver = source.env().solver();
            let mut state = source.reset(seed)?;
            let mut sent: Vec<Vec<f64>> = Vec::new();
            for step in 0..source.env().entry().solver_budget {
                let action = solver.act(&state);
                if step % every.max(1) == 0 {
                    let snapshot = Snapshot::capture(source.env().sim().data());
                    states.push(ProbeState {
                        episode: seed,
                        snapshot,
                        elapsed_steps: step,
                        solver_action: action.clone(),
                        history: sent[sent.len().saturating_sub(HISTORY)..].to_vec(),
                    });
                }
                sent.push(action.clone());
                let (outcome, _) = source.step(&action)?;
                state = source.true_state();
                if outcome.terminated {
                    break;
                }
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
            camera: None,
            coords: DynamicsCoords::Command,
        })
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

    fn deployment(&mut self, mask: Mask) -> Result<&mut ShiftedEnv, TaskError> {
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

    fn restore_both(&mut self, state: usize, mask: Mask) -> Result<(), TaskError> {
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
        let shifted = rgb_image(camera.capture(self.deployment(mask)?)?);
        Ok(ObsPair::Images { source, shifted })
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
        let mut action = self.states[state].solver_action.clone();
        // Every entry is excited, rotation and gripper included: an entry the probes never
        // vary is collinear with the model's constant term, and the action solve would then
        // move it freely.
        for a in action.iter_mut() {
            // Uniform noise with the configured standard deviation (half-width σ√3).
            let half = self.noise * 3f64.sqrt();
            *a += rng.random_range(-half..=half);
        }
        let entries = action.len();
        bound_command(self.source.env(), &mut action, entries);
        action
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
        let shifted = deployed.object_pixels(&deployed.true_state());
        Ok(ObsPair::Pixels { source, shifted })
    }

    fn execute_sequence(
        &mut self,
        state: usize,
        commands: &[Vec<f64>],
        mask: Mask,
    ) -> Result<Vec<Vec<f64>>, TaskError> {
        self.restore_both(state, mask)?;
        let deployed = self.deployment(mask)?;
        commands
            .iter()
            .map(|c| deployed.step(c).map(|(_, executed)| executed))
            .collect()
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
}

/// Keeps the first `entries` entries of a (noisy) command inside what `env`'s controller
/// executes as given, so a probe's fit sees what the drive was sent: `pd_joint_pos` joint
/// targets within the arm's joint limits (the controller clamps them there), every other
/// entry within [-1, 1].
fn bound_command(env: &tasks::Env, command: &mut [f64], entries: usize) {
    let chain = env.controller().chain();
    let joint_targets = env.control_mode() == ControlMode::PdJointPos;
    for (i, a) in command.iter_mut().enumerate().take(entries) {
        let (lo, hi) = if joint_targets && i < ARM_DOF {
            (chain.lower[i], chain.upper[i])
        } else {
            (-1.0, 1.0)
        };
        *a = a.clamp(lo, hi);
    }
}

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
struct TaskPlant<'a> {
    env: &'a mut ShiftedEnv,
    /// The space of the deployed correction: its `z` and its dynamics chart.
    space: CommandSpace,
    /// The deployed correction's coordinates, which `space` is made for.
    coords: DynamicsCoords,
    perception: &'a mut dyn Perception,
    diverged: Option<String>,
    /// When recording: each executed step's uncorrected perception and command.
    record: Option<Vec<(TaskState, Vec<f64>)>>,
    /// This step's uncorrected perception, until the step's command arrives.
    raw: Option<TaskState>,
    /// Execution noise ([`Recording::noise`]) and its stream.
    noise: f64,
    noise_rng: Option<rand_chacha::ChaCha8Rng>,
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
            self.raw = Some(self.env.perceive_state(self.env.env().state(), [0.0, 0.0]));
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
        match self.env.step(command) {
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
}

/// The chart of a space at a controller, for loops that have no plant.
struct SpaceChart<'a> {
    space: CommandSpace,
    controller: &'a Controller,
}

impl DynamicsChart for SpaceChart<'_> {
    fn dynamics_action(&self, z: &[f64], command: &[f64]) -> Vec<f64> {
        self.space.dynamics_action(self.controller, z, command)
    }

    fn command_of(&self, z: &[f64], action: &[f64]) -> Vec<f64> {
        self.space.command_of(self.controller, z, action)
    }
}

/// What acts in a closed loop: a controller made fresh for each episode, from the task's
/// environment (its control mode and arm). The scripted solver ([`Scripted`]) or a learned
/// policy (`eval::bc`) behind the same [`Solver`](tasks::solver::Solver) interface, so every
/// arm deploys its corrections around either.
pub trait MakeController: Send + Sync + std::fmt::Debug {
    fn make(&self, env: &tasks::Env) -> Box<dyn tasks::solver::Solver>;
}

/// The task's scripted solver.
#[derive(Debug, Clone, Copy, Default)]
pub struct Scripted;

impl MakeController for Scripted {
    fn make(&self, env: &tasks::Env) -> Box<dyn tasks::solver::Solver> {
        env.solver()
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

/// The solver's command at a perceived state: a led `z` (a delay lead) moves the TCP state
/// the solver sees ([`unflatten`]); otherwise it acts on what was perceived.
///
/// Only the TCP space has a lead: the protocols in joint space and in the drive's
/// coordinates refuse a delay (`protocol::residual::validate_probes_in`, and csa-core's
/// identification), so no lead model is ever fitted there.
fn act_led(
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
        "a delay lead on a joint-state z: validation refuses a delay there"
    );
    solver.act(&unflatten(seen, led))
}

/// The true states of one source solver episode from `seed` (`tasks::run_episode_observed`,
/// the one scripted episode loop): the state before each of its steps.
pub fn record_source(env: &mut tasks::Env, seed: u64) -> Result<Vec<TaskState>, TaskError> {
    let mut solver = env.solver();
    let budget = env.entry().solver_budget;
    let mut states = Vec::new();
    tasks::run_episode_observed(env, solver.as_mut(), seed, budget, &mut |event| {
        states.push(event.env.state());
        Ok(())
    })?;
    // The last observation is the state after the last step, which no step starts from.
    states.pop();
    Ok(states)
}

/// The commands `correction` sends along `recorded` states, seen through `env`'s
/// perception (its observation shift, then the correction's), with a fresh solver in the
/// loop and nothing stepped ([`csa_core::ordered::open_loop_commands`]).
pub fn open_loop_commands(
    env: &ShiftedEnv,
    recorded: &[TaskState],
    correction: &Correction,
) -> Result<Vec<Vec<f64>>, CsaError> {
    let mut solver = env.env().solver();
    let space = CommandSpace::of(env.env().control_mode(), correction.coords);
    let mut controller = |seen: &TaskState, led: &[f64]| act_led(solver.as_mut(), space, seen, led);
    let mut perceive = |t: usize, obs: &ObsCorrection| -> Result<(Vec<f64>, TaskState), CsaError> {
        let seen = env.perceive_state(recorded[t].clone(), obs.pixel_offset);
        Ok((space.flatten(&seen), seen))
    };
    csa_core::ordered::open_loop_commands(
        recorded.len(),
        &mut perceive,
        &mut controller,
        correction,
        &SpaceChart {
            space,
            controller: env.env().controller(),
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    /// The yaw entry of `z` is used as a linear coordinate; along the solvers' trajectories
    /// it must stay clear of the ±π wrap.
    #[test]
    fn the_yaw_in_z_does_not_wrap_along_solver_trajectories() {
        for task in ["StackCube-v1", "PickCube-v1", "PushCube-v1"] {
            let mut env = ShiftedEnv::make(task, EnvOptions::default(), &source_spec()).unwrap();
            let mut widest: f64 = 0.0;
            for seed in 0..16 {
                let mut solver = env.env().solver();
                let mut state = env.reset(seed).unwrap();
                let home = flatten(&state)[5];
                for _ in 0..env.env().entry().solver_budget {
                    let yaw = flatten(&state)[5];
                    assert!(
                        yaw.abs() < PI - 0.3,
                        "{task} seed {seed}: yaw {yaw} near the wrap"
                    );
                    widest = widest.max((yaw - home).abs());
                    let (outcome, _) = env.step(&solver.act(&state)).unwrap();
                    state = env.true_state();
                    if outcome.terminated {
                        break;
                    }
                }
            }
            eprintln!("{task}: yaw within {widest:.2} rad of home");
        }
    }

    /// StackCube probes along one source episode (every `every`-th state), under a
    /// dynamics single with this gain and delay.
    fn stack_probes(gain: f64, delay: usize, every: usize) -> TaskProbes {
        let options = EnvOptions {
            control_mode: ControlMode::PdEeDeltaPose,
            ..EnvOptions::default()
        };
        let scene = Arc::new(
            tasks::task_entry("StackCube-v1")
                .unwrap()
                .load_model()
                .unwrap(),
        );
        let spec = ResolvedSpec {
            dynamics: Some(csa_core::spec::ResolvedDynamics {
                object_mass: 1.0,
                object_friction: 1.0,
                joint_damping: 1.0,
                actuator_gain: gain,
                delay,
            }),
            ..source_spec()
        };
        TaskProbes::collect("StackCube-v1", scene, options, &spec, &[5], every, 0.1).unwrap()
    }

    /// Validation steps use `step_shifted`, which steps only the deployment; it must give
    /// the same bits as the pair's shifted half, whatever was probed before, and with a
    /// delay-aligned lag too.
    #[test]
    fn a_shifted_only_step_equals_the_pairs_shifted_half() {
        let command = [0.3, -0.2, 0.1, 0.0, 0.05, 0.0, 1.0];
        for (delay, lag) in [(0, 0), (2, 2)] {
            let mut probes = stack_probes(0.97, delay, 10);
            for state in [3, 0, 3] {
                let pair = probes
                    .step_pair_commanded(state, &command, &command, lag, Mask::DYNAMICS)
                    .unwrap();
                let alone = probes
                    .step_shifted(state, &command, lag, Mask::DYNAMICS)
                    .unwrap();
                assert_eq!(alone, pair.z_next_shifted, "delay {delay}, state {state}");
            }
        }
    }

    /// The delay is read from command sequences sent from restored probe states, whose
    /// queues hold the solver's earlier commands; it comes out exact on the task.
    #[test]
    fn the_delay_is_identified_on_the_task_for_one_to_three_steps() {
        use csa_core::identify::{IdentifyConfig, identify_dynamics};
        use csa_core::{Factor, TrainMask};
        use rand::SeedableRng;
        for k in 1..=3 {
            let mut probes = stack_probes(1.0, k, 6);
            let config = IdentifyConfig {
                n_transition_probes: 16,
                ..IdentifyConfig::default()
            };
            let fit = identify_dynamics(
                &mut probes,
                TrainMask::single(Factor::Dynamics),
                &config,
                &mut rand_chacha::ChaCha8Rng::seed_from_u64(k as u64),
            )
            .unwrap();
            assert_eq!(fit.delay.delay, k, "{:?}", fit.delay);
            assert!(fit.lead_model.is_some(), "a delay gets a lead model");
        }
    }

    /// PegInsertionSide probes in `pd_joint_pos` (joint space) along one source episode,
    /// under a spec with `policy` and `gain`.
    fn peg_joint_probes(
        policy: Option<csa_core::ident::policy::PolicyRemap>,
        gain: f64,
    ) -> TaskProbes {
        let options = EnvOptions {
            control_mode: ControlMode::PdJointPos,
            ..EnvOptions::default()
        };
        let task = "PegInsertionSide-v1";
        let scene = Arc::new(tasks::task_entry(task).unwrap().load_model().unwrap());
        let spec = ResolvedSpec {
            policy,
            dynamics: Some(csa_core::spec::ResolvedDynamics {
                object_mass: 1.0,
                object_friction: 1.0,
                joint_damping: 1.0,
                actuator_gain: gain,
                delay: 0,
            }),
            ..source_spec()
        };
        TaskProbes::collect(task, scene, options, &spec, &[2], 3, 0.05).unwrap()
    }

    /// In `pd_joint_pos` the probes work in joint space: `z` is the joint state, and the
    /// policy fit recovers a remap of the seven joint targets exactly (it is noise-free).
    #[test]
    fn joint_space_probes_recover_a_joint_target_remap() {
        use csa_core::identify::{IdentifyConfig, identify_policy};
        use csa_core::{Factor, TrainMask};
        use rand::SeedableRng;
        let mut a = nalgebra::DMatrix::<f64>::identity(ARM_DOF, ARM_DOF);
        a[(0, 0)] = -1.0;
        a[(3, 1)] = 0.2;
        let b = nalgebra::DVector::from_vec(vec![0.0, 0.1, 0.0, -0.1, 0.0, 0.1, 0.0]);
        let truth = csa_core::ident::policy::PolicyRemap { a, b };
        let mut probes = peg_joint_probes(Some(truth.clone()), 1.0);
        assert_eq!(probes.state_dim(), JOINT_STATE_DIM);
        assert_eq!((probes.arm_dim(), probes.corrected_dim()), (7, 7));
        assert_eq!(probes.action_dim(), 8);
        let (fit, delay) = identify_policy(
            &mut probes,
            TrainMask::single(Factor::Policy),
            &IdentifyConfig::default(),
            &mut rand_chacha::ChaCha8Rng::seed_from_u64(1),
        )
        .unwrap();
        assert_eq!(delay.delay, 0);
        assert_eq!(fit.dim(), ARM_DOF);
        let worst = (&fit.a - &truth.a)
            .abs()
            .max()
            .max((&fit.b - &truth.b).abs().max());
        assert!(worst < 1e-9, "remap recovered to {worst:e}");
    }

    /// A drive-gain error in joint space: the exact inverse sends each joint target over
    /// the gain (`eval::ceiling`'s argument with the IK left out). The fitted dynamics
    /// single's correction of the solver's own commands at the probe states lands much
    /// nearer to it than the uncorrected command.
    #[test]
    fn a_joint_space_gain_error_is_corrected_toward_the_exact_inverse() {
        use csa_core::ident::dynamics::ActionCorrector;
        use csa_core::identify::{IdentifyConfig, identify_dynamics};
        use csa_core::{Factor, TrainMask};
        use rand::SeedableRng;
        let gain = 0.9875;
        let mut probes = peg_joint_probes(None, gain);
        let fit = identify_dynamics(
            &mut probes,
            TrainMask::single(Factor::Dynamics),
            &IdentifyConfig {
                n_transition_probes: 128,
                // As the joint-space protocols must (no delay is estimated there).
                max_delay: 0,
                ..IdentifyConfig::default()
            },
            &mut rand_chacha::ChaCha8Rng::seed_from_u64(2),
        )
        .unwrap();
        let corrector = ActionCorrector::with_free(
            fit.source,
            fit.shifted,
            fit.choice.ridge,
            fit.choice.mix,
            ARM_DOF,
        )
        .unwrap();
        let (mut need, mut gap) = (0.0, 0.0);
        for s in 0..probes.n_states() {
            let a = probes.nominal_action(s);
            let z = flatten_joints(&{
                probes.restore_both(s, Mask::DYNAMICS).unwrap();
                probes.source.true_state()
            });
            let ours = corrector.correct(&z, &a);
            for i in 0..ARM_DOF {
                need += (a[i] / gain - a[i]).abs();
                gap += (a[i] / gain - ours[i]).abs();
            }
            assert_eq!(
                ours[ARM_DOF], a[ARM_DOF],
                "the gripper entry passes through"
            );
        }
        eprintln!("|exact - a| {need:.4}, |exact - ours| {gap:.4} (summed over states, joints)");
        // Measured: gap 0.128 against need 2.287, a ratio of 0.056 (`cargo test --release -p
        // eval --lib a_joint_space_gain -- --nocapture`). The bound is 0.2: a fit that
        // removed less than 80% of the needed correction would not pass the singles.
        assert!(gap < 0.2 * need, "gap {gap} against need {need}");

        // In closed loop, through the plant's own `z`: the shift alone fails an episode
        // the correction inserts (episode 2, the probes' own, is one the source solves).
        let correction = Correction {
            dynamics: Some(corrector),
            ..Correction::identity()
        };
        let deployed = probes.deployment(Mask::DYNAMICS).unwrap();
        let zero = run_episode(deployed, &Correction::identity(), 2).unwrap();
        let ours = run_episode(deployed, &correction, 2).unwrap();
        assert!(!zero.success, "the gain error alone fails: {zero:?}");
        assert!(ours.success, "the correction inserts the peg: {ours:?}");
        assert!(ours.mean_action_correction > 0.0);
    }

    /// PushCube probes with a drive-gain error, in the drive's coordinates.
    fn push_drive_probes(gain: f64) -> TaskProbes {
        let options = EnvOptions {
            control_mode: ControlMode::PdEeDeltaPose,
            ..EnvOptions::default()
        };
        let task = "PushCube-v1";
        let scene = Arc::new(tasks::task_entry(task).unwrap().load_model().unwrap());
        let spec = ResolvedSpec {
            dynamics: Some(csa_core::spec::ResolvedDynamics {
                object_mass: 1.0,
                object_friction: 1.0,
                joint_damping: 1.0,
                actuator_gain: gain,
                delay: 0,
            }),
            ..source_spec()
        };
        TaskProbes::collect(task, scene, options, &spec, &[1, 2], 3, 0.1)
            .unwrap()
            .in_coords(DynamicsCoords::Drive)
    }

    /// In the drive's coordinates a TCP command becomes the joint targets the controller's
    /// IK makes of it, and a joint target goes back to the TCP delta that asks for it: the
    /// round trip returns the command (as the controller clips it), the gripper entry
    /// untouched, and the probes' `z` is the joint state.
    #[test]
    fn the_drive_chart_maps_a_tcp_command_to_joint_targets_and_back() {
        use rand::SeedableRng;
        let mut probes = push_drive_probes(1.0);
        assert_eq!(probes.state_dim(), JOINT_STATE_DIM);
        assert_eq!(
            (probes.arm_dim(), probes.corrected_dim()),
            (ARM_DIM, ARM_DOF)
        );
        assert_eq!(probes.dynamics_coords(), DynamicsCoords::Drive);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let (mut worst_p, mut worst_r) = (0.0f64, 0.0f64);
        for s in (0..probes.n_states()).step_by(4) {
            probes.restore_both(s, Mask::DYNAMICS).unwrap();
            let z = flatten_joints(&probes.source.true_state());
            let command: Vec<f64> = (0..7).map(|_| rng.random_range(-1.2..1.2)).collect();
            let action = probes.dynamics_action(&z, &command);
            assert_eq!(action.len(), ARM_DOF + 1);
            assert_eq!(action[ARM_DOF], command[6].clamp(-1.0, 1.0));
            let back = probes.command_of(&z, &action);
            let (dp, dr) = tasks::controller::ee_delta(&command);
            for i in 0..3 {
                worst_p = worst_p.max((back[i] - dp[i] / EE_POS_LIMIT).abs());
                worst_r = worst_r.max((back[i + 3] - dr[i] / EE_ROT_LIMIT).abs());
            }
            assert_eq!(back[6], action[ARM_DOF]);
        }
        eprintln!(
            "worst round-trip error {worst_p:e} position, {worst_r:e} rotation (in units of the bound)"
        );
        // Measured: 1.4e-4 in position and 6.1e-4 in rotation, i.e. 0.014 mm and 0.06 mrad
        // (`cargo test --release -p eval --lib the_drive_chart -- --nocapture`), on commands
        // up to the bound and past it, clipped as the controller clips them. The IK stops
        // within 0.1 mm and 1 mrad of its target (1e-3 and 1e-2 in these units), so those
        // are the bounds: far below the centimetres a gain correction moves.
        assert!(worst_p < 1e-3, "position round trip off by {worst_p}");
        assert!(worst_r < 1e-2, "rotation round trip off by {worst_r}");
    }

    /// The TCP delta between two joint configurations is along the robot root's axes, as the
    /// controller reads its command: with the base turned 90° about z, the joint targets the
    /// controller makes of a command give that command back, where the world-axis pose
    /// error would swap and flip its x and y entries.
    #[test]
    fn the_tcp_delta_between_joint_configurations_is_in_the_roots_axes() {
        use nalgebra::{Isometry3, Vector3};
        use tasks::controller::Controller;
        let base = Isometry3::new(Vector3::new(-0.615, 0.2, 0.0), Vector3::z() * (PI / 2.0));
        let chain = tasks::kinematics::ArmChain::panda(base);
        let mut controller = Controller::new(ControlMode::PdEeDeltaPose, chain.clone());
        let q = joints_of(&tasks::RobotVariant::Panda.rest_qpos());
        let command = [0.6, -0.3, 0.4, 0.2, -0.1, 0.3, 1.0];
        let target = controller.targets(&command, &q).unwrap().arm;
        let delta = tcp_delta_between(&chain, &target, &q);
        for i in 0..6 {
            // The IK's tolerance in these units (see the round trip above): 1e-3 and 1e-2.
            let tolerance = if i < 3 { 1e-3 } else { 1e-2 };
            assert!(
                (delta[i] - command[i]).abs() < tolerance,
                "entry {i}: {} against {}",
                delta[i],
                command[i]
            );
        }
    }

    /// A drive-gain error on PushCube at ×0.95, where revision 5's TCP-state model corrects
    /// a third of the episodes (`docs/CSA_RESIDUAL.md`): fitted in the drive's coordinates,
    /// the dynamics single's command lands much nearer the exact inverse (`eval::ceiling`)
    /// than the uncorrected command, and in closed loop it pushes the cube where the shift
    /// alone fails.
    #[test]
    fn in_drive_coordinates_a_tcp_gain_error_is_corrected_toward_the_exact_inverse() {
        use csa_core::identify::{IdentifyConfig, identify_singles};
        use rand::SeedableRng;
        let gain = 0.95;
        let mut probes = push_drive_probes(gain);
        let fits = identify_singles(
            &mut probes,
            &IdentifyConfig {
                max_delay: 0,
                ..IdentifyConfig::default()
            },
            &mut rand_chacha::ChaCha8Rng::seed_from_u64(2),
        )
        .unwrap();
        let correction = csa_core::arms::single(&fits, csa_core::Factor::Dynamics)
            .unwrap()
            .correction;
        assert_eq!(correction.coords, DynamicsCoords::Drive);
        let (mut need, mut gap) = (0.0, 0.0);
        for s in 0..probes.n_states() {
            let a = probes.nominal_action(s);
            probes.restore_both(s, Mask::DYNAMICS).unwrap();
            let state = probes.source.true_state();
            let z = flatten_joints(&state);
            let deployed = probes.deployment(Mask::DYNAMICS).unwrap();
            let exact = crate::ceiling::exact_inverse(deployed, &state, &a, gain, 1.0).unwrap();
            let ours = correction
                .step(&mut correction.start_episode(), &z, &a, &probes)
                .command;
            for i in 0..CORRECTED_DIM {
                need += (exact.action[i] - a[i].clamp(-1.0, 1.0)).abs();
                gap += (exact.action[i] - ours[i]).abs();
            }
            assert_eq!(ours[6], a[6], "the gripper entry passes through");
        }
        eprintln!("|exact - a| {need:.4}, |exact - ours| {gap:.4} (summed over states, entries)");
        // Measured: gap 2.15 against need 32.2, a ratio of 0.067 (`cargo test --release -p
        // eval --lib in_drive_coordinates -- --nocapture`). The bound is 0.2, as in joint
        // space: a fit that removed less than 80% of the needed correction would not pass
        // the singles.
        assert!(gap < 0.2 * need, "gap {gap} against need {need}");

        let deployed = probes.deployment(Mask::DYNAMICS).unwrap();
        let episode = 2;
        let zero = run_episode(deployed, &Correction::identity(), episode).unwrap();
        let ours = run_episode(deployed, &correction, episode).unwrap();
        assert!(!zero.success, "the gain error alone fails: {zero:?}");
        assert!(ours.success, "the correction pushes the cube: {ours:?}");
        assert!(ours.mean_action_correction > 0.0);
    }

    #[test]
    fn unflatten_writes_back_what_flatten_reads() {
        let mut env =
            ShiftedEnv::make("StackCube-v1", EnvOptions::default(), &source_spec()).unwrap();
        let state = env.reset(3).unwrap();
        let z = flatten(&state);
        assert_eq!(z.len(), STATE_DIM);
        // A small move of every entry: position, tilt, yaw, gripper, velocity.
        let moved: Vec<f64> = z.iter().map(|x| x + 0.01).collect();
        let back = unflatten(&state, &moved);
        let again = flatten(&back);
        for i in 0..STATE_DIM {
            // Tilt and yaw are matched to first order (the shortest arc after the yaw turn
            // moves the yaw by a product of small angles).
            let tolerance = if (3..TCP_DIM).contains(&i) {
                1e-3
            } else {
                1e-12
            };
            assert!(
                (again[i] - moved[i]).abs() < tolerance,
                "entry {i}: {} vs {}",
                again[i],
                moved[i]
            );
        }
        // Unmoved, it is the state itself.
        let same = flatten(&unflatten(&state, &z));
        for i in 0..STATE_DIM {
            assert!((same[i] - z[i]).abs() < 1e-12, "entry {i}");
        }
        assert_eq!(back.arm_qpos, state.arm_qpos);
        assert_eq!(back.objects, state.objects);
    }

    /// The velocity entries are the TCP's motion over one step at its current speed: after
    /// a move, they match the measured displacement over the next step to first order.
    #[test]
    fn the_velocity_entries_predict_the_next_displacement() {
        let options = EnvOptions {
            control_mode: ControlMode::PdEeDeltaPose,
            ..EnvOptions::default()
        };
        let mut env = ShiftedEnv::make("StackCube-v1", options, &source_spec()).unwrap();
        env.reset(1).unwrap();
        // Steady moves along +x, well inside the arm's reach.
        let action = [0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0];
        for _ in 0..2 {
            env.step(&action).unwrap();
        }
        let z = flatten(&env.true_state());
        env.step(&action).unwrap();
        let next = flatten(&env.true_state());
        let (predicted, moved) = (z[TCP_DIM + 1], next[0] - z[0]);
        assert!(predicted > 0.005, "the TCP moves along +x: {predicted}");
        assert!(
            (predicted - moved).abs() < 0.5 * moved.abs(),
            "{predicted} vs {moved}"
        );
    }
}
