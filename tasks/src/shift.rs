//! Applying a resolved ShiftSpec to a running task (DESIGN §3): the observation shift on the
//! camera-projected object centres, the policy remap between controller and actuators, and
//! the dynamics edits on the task's own model copy plus a constant action-delay queue.
//!
//! [`ShiftedEnv`] is one deployment: an [`Env`] built on a (possibly edited) copy of the
//! scene, with the perception and action-interface shifts around it. The source deployment
//! is the same type with no factor active, so probes and closed-loop runs treat both alike.

use std::collections::VecDeque;
use std::sync::Arc;

use csa_core::ResolvedSpec;
use mujoco::{CameraProjection, Model, Snapshot};

use crate::TaskError;
use crate::env::{Env, EnvOptions};
use crate::registry::task_entry;
use crate::state::{StepOutcome, TaskState};

/// The camera whose pixels the observation shift moves (ManiSkill's sensor camera).
pub const PERCEPTION_CAMERA: &str = "base_camera";
/// The image size of that camera (ManiSkill's 128 × 128).
pub const PERCEPTION_SIZE: usize = 128;

/// One deployment of a task under a resolved ShiftSpec.
#[derive(Debug)]
pub struct ShiftedEnv {
    env: Env,
    spec: ResolvedSpec,
    camera: CameraProjection,
    /// Executed arm commands still in flight (delay); starts with zero actions.
    queue: VecDeque<Vec<f64>>,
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
        let source = Arc::new(entry.load_model()?);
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
            source
        };
        let mut env = Env::with_model(name, model.clone(), options)?;
        shift_drive(env.sim_mut().drive_mut(), spec);
        // Poses are derived quantities: an episode start computes them.
        env.reset(0)?;
        let camera = CameraProjection::of(
            env.sim().data(),
            model.camera_id(PERCEPTION_CAMERA)?,
            PERCEPTION_SIZE,
            PERCEPTION_SIZE,
        );
        let mut shifted = ShiftedEnv {
            env,
            spec: spec.clone(),
            camera,
            queue: VecDeque::new(),
        };
        shifted.clear_queue();
        Ok(shifted)
    }

    pub fn env(&self) -> &Env {
        &self.env
    }

    pub fn env_mut(&mut self) -> &mut Env {
        &mut self.env
    }

    pub fn spec(&self) -> &ResolvedSpec {
        &self.spec
    }

    pub fn camera(&self) -> &CameraProjection {
        &self.camera
    }

    fn delay(&self) -> usize {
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

    /// The true task state (privileged; for scoring and proprioception).
    pub fn true_state(&self) -> TaskState {
        self.env.state()
    }

    /// Pixel of each object's true centre in the perception camera, after the deployment's
    /// observation shift (the content moves by `(dx, dy)`).
    pub fn object_pixels(&self, state: &TaskState) -> Vec<[f64; 2]> {
        let shift = self.spec.observation.as_ref().map_or([0.0; 2], |o| o.pixel);
        state
            .objects
            .iter()
            .map(|o| {
                let (px, _) = self.camera.project(o.pos);
                [px[0] + shift[0], px[1] + shift[1]]
            })
            .collect()
    }

    /// The state the controller perceives (DESIGN §3, state protocols): each object's true
    /// centre is projected into the perception camera, moved by the observation shift and by
    /// `pixel_correction`, and back-projected at its true depth. Proprioception is unshifted.
    pub fn perceive(&self, pixel_correction: [f64; 2]) -> TaskState {
        let mut state = self.env.state();
        let shift = self.spec.observation.as_ref().map_or([0.0; 2], |o| o.pixel);
        for object in &mut state.objects {
            let (px, depth) = self.camera.project(object.pos);
            let moved = [
                px[0] + shift[0] + pixel_correction[0],
                px[1] + shift[1] + pixel_correction[1],
            ];
            object.pos = self.camera.back_project(moved, depth);
        }
        state
    }

    /// The command the actuators execute for controller command `command` this step: the
    /// policy remap on the arm part, then the delay queue. Returns it without stepping.
    fn executed(&mut self, command: &[f64]) -> Vec<f64> {
        let remapped = match &self.spec.policy {
            Some(remap) => remap.apply(command),
            None => command.to_vec(),
        };
        if self.delay() == 0 {
            return remapped;
        }
        self.queue.push_back(remapped);
        self.queue
            .pop_front()
            .expect("the queue holds `delay` entries")
    }

    /// One control step of the deployment; returns the outcome and the executed command.
    pub fn step(&mut self, command: &[f64]) -> Result<(StepOutcome, Vec<f64>), TaskError> {
        let executed = self.executed(command);
        let outcome = self.env.step(&executed)?;
        Ok((outcome, executed))
    }
}
