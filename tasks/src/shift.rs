//! Applying a resolved ShiftSpec to a running task (DESIGN §3): the observation shift on the
//! camera-projected object centres, the policy remap between controller and actuators, and
//! the dynamics edits on the task's own model copy plus a constant action-delay queue.
//!
//! [`ShiftedEnv`] is one deployment: an [`Env`] built on a (possibly edited) copy of the
//! scene, with the perception and action-interface shifts around it. The source deployment
//! is the same type with no factor active, so probes and closed-loop runs treat both alike.

use std::collections::VecDeque;
use std::sync::Arc;

use csa_core::ident::frame::{self, CommandFrame, Frame};
use csa_core::ident::view::ViewPoint;
use csa_core::{ObsCorrection, ResolvedSpec};
use mujoco::{CameraProjection, Model, Snapshot};

use crate::TaskError;
use crate::controller::ControlMode;
use crate::env::{Env, EnvOptions};
use crate::registry::task_entry;
use crate::state::{StepOutcome, TaskState};

/// The camera whose pixels the observation shift moves (ManiSkill's sensor camera).
pub const PERCEPTION_CAMERA: &str = "base_camera";
/// The image size of that camera (ManiSkill's 128 × 128).
pub const PERCEPTION_SIZE: usize = 128;
/// Height of the table's top, the `table_top` plane of every scene (`assets/table_scene.xml`):
/// a camera moved to or below it would be inside the table.
pub const TABLE_TOP_Z: f64 = 0.0;

/// One deployment of a task under a resolved ShiftSpec.
#[derive(Debug)]
pub struct ShiftedEnv {
    env: Env,
    spec: ResolvedSpec,
    /// The perception camera where perception believes it is (the scene's).
    camera: CameraProjection,
    /// Where it really is: `camera` moved by the observation's extrinsic shift, else
    /// `camera` itself.
    sensor: CameraProjection,
    /// Remapped commands still in flight (delay), the next to execute first: part of the
    /// deployment's state, captured and restored with the simulation
    /// ([`ShiftedEnv::capture`]). An episode starts with zero actions in it.
    queue: VecDeque<Vec<f64>>,
    /// The scene before any dynamics shift edited a copy of it, for [`ShiftedEnv::source_env`].
    source: Arc<Model>,
}

/// The whole state of a deployment at one control step: the simulation and the commands
/// still in flight. Restoring it and sending the same commands replays bit for bit.
#[derive(Debug, Clone, PartialEq)]
pub struct DeploymentSnapshot {
    pub sim: Snapshot,
    pub elapsed_steps: usize,
    /// The delay queue, next to execute first.
    pub in_flight: Vec<Vec<f64>>,
}

/// Multiplies the object parameters a ShiftSpec names (mass, friction) on an owned copy of
/// the scene. The arm's drive is not in the model: [`shift_drive`] edits it.
fn shifted_model(model: &Model, env: &Env, spec: &ResolvedSpec) -> Result<Model, TaskError> {
    let mut copy = model.try_clone()?;
    if let Some(d) = &spec.dynamics {
        let (objects, _) = env.task().objects(env.sim());
        for object in &objects {
            let body = copy.body_id(object.name)?;
            copy.body_mass_mut()[body.index()] *= d.object_mass;
            let inertia = &mut copy.body_inertia_mut()[body.index()];
            inertia.iter_mut().for_each(|i| *i *= d.object_mass);
            for g in copy.body_geoms(body).into_iter().map(|g| g.index()) {
                copy.geom_friction_mut()[g][0] *= d.object_friction;
            }
        }
        copy.recompute_constants()?;
    }
    Ok(copy)
}

/// Applies a ShiftSpec's arm factors to the PhysX-law drive (`tasks::sim::ArmDrive`):
/// `actuator_gain` scales the setpoint (`kp·(g·q* − q)`, so each joint settles at `g` times
/// its target: a miscalibrated drive) and `joint_damping` multiplies the drive's damping,
/// which acts inside the force clamp as PhysX's does.
pub fn shift_drive(drive: &mut crate::sim::ArmDrive, spec: &ResolvedSpec) {
    if let Some(d) = &spec.dynamics {
        drive
            .target_gain
            .iter_mut()
            .for_each(|g| *g *= d.actuator_gain);
        drive.damping.iter_mut().for_each(|c| *c *= d.joint_damping);
    }
}

impl ShiftedEnv {
    /// The task `name` deployed under `spec` (already masked to the active factors).
    pub fn make(
        name: &str,
        options: EnvOptions,
        spec: &ResolvedSpec,
    ) -> Result<ShiftedEnv, TaskError> {
        let entry = task_entry(name)?;
        let source = Arc::new(entry.load_model_as(options.robot)?);
        ShiftedEnv::with_source(name, source, options, spec)
    }

    /// The task `name` deployed under `spec`, on an already loaded source scene: many
    /// deployments share one load, and a dynamics shift edits a copy of `source`, never
    /// `source` itself.
    pub fn with_source(
        name: &str,
        source: Arc<Model>,
        options: EnvOptions,
        spec: &ResolvedSpec,
    ) -> Result<ShiftedEnv, TaskError> {
        let source_env = Env::with_model(name, source.clone(), options.clone())?;
        let model = if spec.dynamics.is_some() {
            Arc::new(shifted_model(&source, &source_env, spec)?)
        } else {
            source.clone()
        };
        let mut env = Env::with_model(name, model.clone(), options)?;
        if spec.frame == Some(CommandFrame::Tcp) && env.control_mode() != ControlMode::PdEeDeltaPose
        {
            return Err(TaskError::UnsupportedShift {
                field: "policy.frame".into(),
                reason: format!(
                    "a TCP frame turns the TCP translation of pd_ee_delta_pose commands; {} \
                     commands have none",
                    env.control_mode().name()
                ),
            });
        }
        if spec.frame == Some(CommandFrame::Tcp)
            && spec.dynamics.as_ref().is_some_and(|d| d.delay > 0)
        {
            // A delayed command is turned where it was sent; a restored queue would need the
            // frames of the states before the restore, which no snapshot keeps.
            return Err(TaskError::UnsupportedShift {
                field: "policy.frame".into(),
                reason: "a TCP frame under an action delay (dynamics.delay) is not supported: \
                         the commands in flight at a restored state would be turned by the \
                         wrong frame"
                    .into(),
            });
        }
        shift_drive(env.sim_mut().drive_mut(), spec);
        // Poses are derived quantities: an episode start computes them.
        env.reset(0)?;
        let camera = CameraProjection::of(
            env.sim().data(),
            model.camera_id(PERCEPTION_CAMERA)?,
            PERCEPTION_SIZE,
            PERCEPTION_SIZE,
        );
        let sensor = match spec.observation.as_ref().and_then(|o| o.extrinsic) {
            Some(e) => camera.moved(e.translation, e.local_rotation()),
            None => camera.clone(),
        };
        let mut shifted = ShiftedEnv {
            env,
            spec: spec.clone(),
            camera,
            sensor,
            queue: VecDeque::new(),
            source,
        };
        shifted.clear_queue();
        Ok(shifted)
    }

    pub fn env(&self) -> &Env {
        &self.env
    }

    /// The task on the source scene with this deployment's options, unshifted and reset:
    /// the source simulator that a simulator delay lead restores at a deployment's state
    /// ([`Env::restore`], [`Env::place_objects`]) and steps.
    pub fn source_env(&self) -> Result<Env, TaskError> {
        let mut env = Env::with_model(
            self.env.name(),
            self.source.clone(),
            self.env.options().clone(),
        )?;
        env.reset(0)?;
        Ok(env)
    }

    pub fn env_mut(&mut self) -> &mut Env {
        &mut self.env
    }

    pub fn spec(&self) -> &ResolvedSpec {
        &self.spec
    }

    /// The perception camera where perception believes it is.
    pub fn camera(&self) -> &CameraProjection {
        &self.camera
    }

    /// The perception camera where it is: moved by an extrinsic shift, else
    /// [`ShiftedEnv::camera`].
    pub fn sensor(&self) -> &CameraProjection {
        &self.sensor
    }

    /// The deployment's action delay in control steps.
    pub fn delay(&self) -> usize {
        self.spec.dynamics.as_ref().map_or(0, |d| d.delay)
    }

    fn clear_queue(&mut self) {
        let dim = self.env.control_mode().action_dim();
        self.queue = std::iter::repeat_n(vec![0.0; dim], self.delay()).collect();
    }

    /// Starts an episode; the delay queue starts with zero actions.
    pub fn reset(&mut self, seed: u64) -> Result<TaskState, TaskError> {
        self.clear_queue();
        self.env.reset(seed)
    }

    /// Puts the simulation back at a captured state with an empty (zero) delay queue.
    pub fn restore(&mut self, snapshot: &Snapshot, elapsed_steps: usize) -> Result<(), TaskError> {
        self.clear_queue();
        self.env.restore(snapshot, elapsed_steps)
    }

    /// Puts the simulation back at a captured state of *another* deployment (the source's,
    /// say) that had been sent `history` (oldest first) on the steps before it: the delay
    /// queue then holds the last `delay` of those commands, through this deployment's
    /// remap, as it would had this deployment been sent them. Missing ones are zero actions,
    /// as at an episode's start.
    pub fn restore_with_history(
        &mut self,
        snapshot: &Snapshot,
        elapsed_steps: usize,
        history: &[Vec<f64>],
    ) -> Result<(), TaskError> {
        self.clear_queue();
        let k = self.delay();
        let recent = &history[history.len().saturating_sub(k)..];
        let remapped: Vec<Vec<f64>> = recent.iter().map(|c| self.remapped(c)).collect();
        for (slot, command) in self.queue.iter_mut().skip(k - recent.len()).zip(remapped) {
            *slot = command;
        }
        self.env.restore(snapshot, elapsed_steps)
    }

    /// The deployment's whole state: the simulation and the commands in flight.
    pub fn capture(&self) -> DeploymentSnapshot {
        DeploymentSnapshot {
            sim: Snapshot::capture(self.env.sim().data()),
            elapsed_steps: self.env.elapsed_steps(),
            in_flight: self.queue.iter().cloned().collect(),
        }
    }

    /// Puts the deployment back at a state [`ShiftedEnv::capture`] took, queue included.
    pub fn restore_deployment(&mut self, snapshot: &DeploymentSnapshot) -> Result<(), TaskError> {
        if snapshot.in_flight.len() != self.delay() {
            return Err(TaskError::InFlightMismatch {
                found: snapshot.in_flight.len(),
                delay: self.delay(),
            });
        }
        self.env.restore(&snapshot.sim, snapshot.elapsed_steps)?;
        self.queue = snapshot.in_flight.iter().cloned().collect();
        Ok(())
    }

    /// The true task state (privileged; for scoring and proprioception).
    pub fn true_state(&self) -> TaskState {
        self.env.state()
    }

    /// Pixel of each object's true centre in the perception camera where it is, after the
    /// deployment's observation shift (the content moves by `(dx, dy)`).
    pub fn object_pixels(&self, state: &TaskState) -> Vec<[f64; 2]> {
        let shift = self.pixel_shift();
        state
            .objects
            .iter()
            .map(|o| {
                let (px, _) = self.sensor.project(o.pos);
                [px[0] + shift[0], px[1] + shift[1]]
            })
            .collect()
    }

    fn pixel_shift(&self) -> [f64; 2] {
        self.spec.observation.as_ref().map_or([0.0; 2], |o| o.pixel)
    }

    /// The state the controller perceives (DESIGN §3, state protocols): each object's true
    /// centre is projected into the perception camera where it is, moved by the observation
    /// shift and by the correction's pixel offset, back-projected at the depth measured
    /// there through the camera where perception believes it is, and then corrected for
    /// the camera's motion ([`ObsCorrection::correct_point`]). Proprioception is unshifted.
    pub fn perceive(&self, correction: &ObsCorrection) -> TaskState {
        self.perceive_state(self.env.state(), correction)
    }

    /// [`ShiftedEnv::perceive`] of a given true state (one recorded elsewhere, say).
    pub fn perceive_state(&self, mut state: TaskState, correction: &ObsCorrection) -> TaskState {
        for object in &mut state.objects {
            let seen = self.seen_at(object.pos, correction.pixel_offset);
            object.pos = correction.correct_point(seen);
        }
        state
    }

    /// Where perception puts a point at `world` with `offset` added to its pixel: projected
    /// into the camera where it is, moved by the observation shift and `offset`, and
    /// back-projected at the depth measured there through the camera where perception
    /// believes it is.
    fn seen_at(&self, world: [f64; 3], offset: [f64; 2]) -> [f64; 3] {
        let shift = self.pixel_shift();
        let (px, depth) = self.sensor.project(world);
        let moved = [px[0] + shift[0] + offset[0], px[1] + shift[1] + offset[1]];
        self.camera.back_project(moved, depth)
    }

    /// Each object of `state` as an observation probe sees it ([`ViewPoint`]): its true
    /// centre, where this deployment perceives it uncorrected, and that point's derivative
    /// in the pixel (the back-projection is linear in the pixel at a held depth, so a unit
    /// step is exact).
    pub fn view_points(&self, state: &TaskState) -> Vec<ViewPoint> {
        state
            .objects
            .iter()
            .map(|o| {
                let at = |du: f64, dv: f64| self.seen_at(o.pos, [du, dv]);
                let (q, qu, qv) = (at(0.0, 0.0), at(1.0, 0.0), at(0.0, 1.0));
                ViewPoint {
                    truth: o.pos,
                    perceived: q,
                    pixel_jacobian: std::array::from_fn(|k| [qu[k] - q[k], qv[k] - q[k]]),
                }
            })
            .collect()
    }

    /// The command the actuators execute for controller command `command` this step: the
    /// policy remap on the arm part, then the delay queue. Returns it without stepping.
    fn executed(&mut self, command: &[f64]) -> Vec<f64> {
        let remapped = self.remapped(command);
        if self.delay() == 0 {
            return remapped;
        }
        self.queue.push_back(remapped);
        self.queue
            .pop_front()
            .expect("the queue holds `delay` entries")
    }

    /// `command` through the deployment's policy remap (on the arm part), then its actuator
    /// deadzone and saturation when the spec has them, then, with a TCP frame, its
    /// translation turned from the TCP's frame into the root's at the current state (what
    /// the controller moves along).
    fn remapped(&self, command: &[f64]) -> Vec<f64> {
        let remapped = match &self.spec.policy {
            Some(remap) => remap.apply(command),
            None => command.to_vec(),
        };
        let actuated = match &self.spec.actuator {
            Some(actuator) => actuator.apply(&remapped),
            None => remapped,
        };
        match self.spec.frame {
            Some(CommandFrame::Tcp) => frame::apply(1.0, &self.command_frame(), &actuated),
            _ => actuated,
        }
    }

    /// The TCP's rotation relative to the robot root at the current joints: the frame a
    /// deployment with a TCP frame reads the translation in (forward kinematics, as the
    /// controller's own IK computes the TCP pose).
    pub fn command_frame(&self) -> Frame {
        self.env.sim().tcp_rotation_in_base()
    }

    /// One control step of the deployment; returns the outcome and the executed command.
    pub fn step(&mut self, command: &[f64]) -> Result<(StepOutcome, Vec<f64>), TaskError> {
        let executed = self.executed(command);
        let outcome = self.env.step(&executed)?;
        Ok((outcome, executed))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ControlMode;
    use csa_core::spec::ResolvedDynamics;

    fn delayed(delay: usize) -> ResolvedSpec {
        ResolvedSpec {
            observation: None,
            policy: Some(csa_core::ident::policy::PolicyRemap {
                a: nalgebra::DMatrix::from_row_slice(3, 3, &[0., -1., 0., 1., 0., 0., 0., 0., 1.]),
                b: nalgebra::DVector::from_vec(vec![0.01, 0.0, 0.0]),
            }),
            actuator: None,
            frame: None,
            dynamics: Some(ResolvedDynamics {
                object_mass: 1.0,
                object_friction: 1.0,
                joint_damping: 1.0,
                actuator_gain: 1.0,
                delay,
            }),
        }
    }

    fn command(t: usize) -> Vec<f64> {
        let s = t as f64;
        vec![
            0.3 * (0.7 * s).sin(),
            -0.2,
            0.1 * (0.3 * s).cos(),
            0.0,
            0.05,
            0.0,
            1.0,
        ]
    }

    fn bits(state: &TaskState) -> Vec<u64> {
        state
            .tcp_pos
            .iter()
            .chain(&state.arm_qpos)
            .chain(&state.arm_qvel)
            .chain(state.objects.iter().flat_map(|o| o.pos.iter()))
            .map(|x| x.to_bits())
            .collect()
    }

    /// A delayed deployment's snapshot is its simulation and its queue: restored mid-episode
    /// with commands in flight, the same commands replay the same bits, and the queue
    /// drains the commands sent before the capture first.
    #[test]
    fn a_restore_with_commands_in_flight_replays_bit_for_bit() {
        let options = EnvOptions {
            control_mode: ControlMode::PdEeDeltaPose,
            ..EnvOptions::default()
        };
        let mut env = ShiftedEnv::make("StackCube-v1", options, &delayed(2)).unwrap();
        env.reset(4).unwrap();
        for t in 0..5 {
            env.step(&command(t)).unwrap();
        }
        let snapshot = env.capture();
        assert_eq!(snapshot.in_flight.len(), 2);
        assert!(
            snapshot
                .in_flight
                .iter()
                .all(|c| c.iter().any(|x| *x != 0.0)),
            "the queue holds real commands"
        );
        let run = |env: &mut ShiftedEnv| -> (Vec<Vec<u64>>, Vec<Vec<f64>>) {
            let mut states = Vec::new();
            let mut executed = Vec::new();
            for t in 5..12 {
                let (_, e) = env.step(&command(t)).unwrap();
                executed.push(e);
                states.push(bits(&env.true_state()));
            }
            (states, executed)
        };
        let first = run(&mut env);
        // Elsewhere, then back.
        env.reset(9).unwrap();
        env.step(&command(40)).unwrap();
        env.restore_deployment(&snapshot).unwrap();
        let second = run(&mut env);
        assert_eq!(first.0, second.0);
        assert_eq!(first.1, second.1);
        assert_eq!(first.1[0], snapshot.in_flight[0]);
        assert_eq!(first.1[2], env.remapped(&command(5)));
        // A snapshot of another delay does not fit.
        let mut other = ShiftedEnv::make("StackCube-v1", EnvOptions::default(), &delayed(1));
        let other = other.as_mut().unwrap();
        other.reset(0).unwrap();
        assert!(matches!(
            other.restore_deployment(&snapshot),
            Err(TaskError::InFlightMismatch { found: 2, delay: 1 })
        ));
    }

    /// Restored from a source state with the commands sent before it, a delayed deployment
    /// first executes the last `delay` of them, remapped.
    #[test]
    fn a_restore_with_history_fills_the_queue_with_the_last_commands() {
        let options = EnvOptions {
            control_mode: ControlMode::PdEeDeltaPose,
            ..EnvOptions::default()
        };
        let mut env = ShiftedEnv::make("StackCube-v1", options, &delayed(3)).unwrap();
        env.reset(1).unwrap();
        let snapshot = Snapshot::capture(env.env().sim().data());
        let history: Vec<Vec<f64>> = (0..5).map(command).collect();
        env.restore_with_history(&snapshot, 0, &history).unwrap();
        let executed: Vec<Vec<f64>> = (0..4)
            .map(|t| env.step(&command(10 + t)).unwrap().1)
            .collect();
        assert_eq!(executed[0], env.remapped(&history[2]));
        assert_eq!(executed[2], env.remapped(&history[4]));
        assert_eq!(executed[3], env.remapped(&command(10)));
        // A short history leaves zero actions in front.
        env.restore_with_history(&snapshot, 0, &history[..1])
            .unwrap();
        let first = env.step(&command(0)).unwrap().1;
        assert!(first.iter().all(|x| *x == 0.0));
    }

    /// The actuator family acts after the remap, on the executed command the probes read.
    #[test]
    fn an_actuator_dead_zone_acts_after_the_remap_on_the_executed_command() {
        let options = EnvOptions {
            control_mode: ControlMode::PdEeDeltaPose,
            ..EnvOptions::default()
        };
        let mut spec = delayed(0);
        spec.actuator = Some(csa_core::ident::actuator::Actuator {
            deadzone: vec![0.2; 3],
            saturation: vec![f64::INFINITY; 3],
        });
        let mut env = ShiftedEnv::make("StackCube-v1", options, &spec).unwrap();
        env.reset(1).unwrap();
        let (_, executed) = env.step(&[0.1, 0.5, -0.3, 0.0, 0.0, 0.0, 1.0]).unwrap();
        // The remap turns (0.1, 0.5) to (-0.5 + 0.01, 0.1); the dead zone then takes 0.2 off
        // every translation entry and zeroes what is within it.
        let want = [-0.29, 0.0, -0.1, 0.0, 0.0, 0.0, 1.0];
        for (got, want) in executed.iter().zip(want) {
            assert!((got - want).abs() < 1e-12, "{executed:?}");
        }
    }

    /// With a TCP frame the controller moves along the translation read in the TCP's frame:
    /// the executed translation is the command turned by the TCP's rotation relative to the
    /// root where it was sent (after the remap), which turns as the gripper turns. Joint
    /// commands have no TCP translation, so a frame there is refused by name, as is a frame
    /// under a delay.
    #[test]
    fn a_tcp_frame_turns_the_translation_with_the_gripper() {
        let options = EnvOptions {
            control_mode: ControlMode::PdEeDeltaPose,
            ..EnvOptions::default()
        };
        let mut spec = delayed(0);
        spec.policy = None;
        spec.frame = Some(CommandFrame::Tcp);
        let mut env = ShiftedEnv::make("StackCube-v1", options.clone(), &spec).unwrap();
        env.reset(1).unwrap();
        // Turn the gripper about its axis for a few steps, then compare two frames.
        let turn = [0.0, 0.0, 0.0, 0.0, 0.0, 0.8, 1.0];
        let first = env.command_frame();
        for _ in 0..4 {
            env.step(&turn).unwrap();
        }
        let turned = env.command_frame();
        assert!((first - turned).abs().max() > 0.1, "{first} {turned}");
        let command = [0.3, -0.2, 0.1, 0.0, 0.0, 0.0, 1.0];
        let (_, executed) = env.step(&command).unwrap();
        let want = turned * nalgebra::Vector3::new(0.3, -0.2, 0.1);
        for i in 0..3 {
            assert!((executed[i] - want[i]).abs() < 1e-12, "{executed:?} {want}");
        }
        assert_eq!(executed[3..], command[3..]);
        // A gripper pointing down reads the vertical reversed.
        assert!(turned[(2, 2)] < -0.9, "{turned}");

        let joints = EnvOptions {
            control_mode: ControlMode::PdJointPos,
            ..EnvOptions::default()
        };
        let err = ShiftedEnv::make("StackCube-v1", joints, &spec).unwrap_err();
        assert!(err.to_string().contains("policy.frame"), "{err}");
        let mut delayed_frame = delayed(2);
        delayed_frame.frame = Some(CommandFrame::Tcp);
        let err = ShiftedEnv::make("StackCube-v1", options, &delayed_frame).unwrap_err();
        assert!(err.to_string().contains("dynamics.delay"), "{err}");
    }
}
