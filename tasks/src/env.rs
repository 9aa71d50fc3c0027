//! [`Env`], the gym-like wrapper that owns a scene, a task and a controller, and the one
//! scripted episode loop ([`run_episode`]).

use std::sync::Arc;

use mujoco::{Model, Snapshot};
use rand::SeedableRng;

use crate::TaskError;
use crate::controller::{ControlMode, Controller, JointTargets};
use crate::kinematics::ARM_DOF;
use crate::registry::task_entry;
use crate::sim::Sim;
use crate::solver::{Phase, Solver};
use crate::state::{Evaluation, ObjectState, StepOutcome, TaskState};
use crate::task::{EpisodeRng, RobotVariant, Task, TaskEntry};

/// Options for [`Env::make`].
#[derive(Debug, Clone, PartialEq)]
pub struct EnvOptions {
    pub control_mode: ControlMode,
    /// Standard deviation of the Gaussian noise added to the rest joints (ManiSkill's
    /// `robot_init_qpos_noise`, 0.02 rad).
    pub robot_init_qpos_noise: f64,
    /// Overrides the task's `max_episode_steps`.
    pub max_episode_steps: Option<usize>,
    /// Overrides the task's robot (ManiSkill's `robot_uids`); the scene must be loaded as the
    /// same variant ([`TaskEntry::load_model_as`]).
    pub robot: Option<RobotVariant>,
}

impl Default for EnvOptions {
    fn default() -> Self {
        EnvOptions {
            control_mode: ControlMode::PdJointDeltaPos,
            robot_init_qpos_noise: 0.02,
            max_episode_steps: None,
            robot: None,
        }
    }
}

/// A task running in simulation, with gym-like `reset(seed)` / `step(action)`.
#[derive(Debug)]
pub struct Env {
    entry: &'static TaskEntry,
    sim: Sim,
    task: Box<dyn Task>,
    controller: Controller,
    options: EnvOptions,
    elapsed_steps: usize,
    seed: Option<u64>,
}

/// One standard normal sample (Box–Muller), so that the noise does not depend on a
/// distribution crate's algorithm.
fn standard_normal(rng: &mut EpisodeRng) -> f64 {
    use rand::Rng;
    let u1: f64 = 1.0 - rng.random::<f64>(); // (0, 1]
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

impl Env {
    /// Loads the named task's scene.
    pub fn make(name: &str, options: EnvOptions) -> Result<Env, TaskError> {
        let entry = task_entry(name)?;
        Env::with_model(name, Arc::new(entry.load_model_as(options.robot)?), options)
    }

    /// A task on an already loaded (possibly edited) copy of its scene.
    pub fn with_model(
        name: &str,
        model: Arc<Model>,
        options: EnvOptions,
    ) -> Result<Env, TaskError> {
        let entry = task_entry(name)?;
        let task = (entry.build)(&model)?;
        let sim = Sim::new(model)?;
        let controller = Controller::new(options.control_mode, sim.arm_chain());
        Ok(Env {
            entry,
            sim,
            task,
            controller,
            options,
            elapsed_steps: 0,
            seed: None,
        })
    }

    pub fn name(&self) -> &'static str {
        self.entry.name
    }

    pub fn entry(&self) -> &'static TaskEntry {
        self.entry
    }

    /// The options the task was made with.
    pub fn options(&self) -> &EnvOptions {
        &self.options
    }

    pub fn sim(&self) -> &Sim {
        &self.sim
    }

    /// The simulation, for exact snapshot restores and parameter probes.
    pub fn sim_mut(&mut self) -> &mut Sim {
        &mut self.sim
    }

    pub fn task(&self) -> &dyn Task {
        self.task.as_ref()
    }

    pub fn controller(&self) -> &Controller {
        &self.controller
    }

    pub fn control_mode(&self) -> ControlMode {
        self.controller.mode()
    }

    pub fn set_control_mode(&mut self, mode: ControlMode) {
        self.controller.set_mode(mode);
        self.options.control_mode = mode;
    }

    /// Reads `pd_ee_delta_pose` rotations in `rotation`'s convention from now on (ManiSkill's
    /// for a policy or a recording made there; the scripted solver commands in ours, which
    /// [`RotationConvention::rewrite`] converts).
    pub fn set_rotation_convention(&mut self, rotation: crate::RotationConvention) {
        self.controller = self.controller.clone().with_rotation_convention(rotation);
    }

    /// The robot this environment runs: the options' override, else the task's default.
    pub fn robot_variant(&self) -> RobotVariant {
        self.options
            .robot
            .unwrap_or_else(|| self.task.robot_variant())
    }

    pub fn max_episode_steps(&self) -> usize {
        self.options
            .max_episode_steps
            .unwrap_or_else(|| self.task.max_episode_steps())
    }

    pub fn elapsed_steps(&self) -> usize {
        self.elapsed_steps
    }

    /// The seed of the current episode.
    pub fn seed(&self) -> Option<u64> {
        self.seed
    }

    /// The scripted solver of this task for the active control mode.
    pub fn solver(&self) -> Box<dyn Solver> {
        (self.entry.solver)(self.controller.mode(), &self.sim)
    }

    /// Starts an episode. The same seed gives the same initial state, bit for bit.
    pub fn reset(&mut self, seed: u64) -> Result<TaskState, TaskError> {
        let mut rng = EpisodeRng::seed_from_u64(seed);
        self.configure(seed)?;
        self.sim.data_mut().reset()?;
        let mut q = self.robot_variant().rest_qpos();
        for v in q.iter_mut() {
            *v += self.options.robot_init_qpos_noise * standard_normal(&mut rng);
        }
        q[ARM_DOF] = 0.04;
        q[ARM_DOF + 1] = 0.04;
        let chain = self.sim.arm_chain();
        let mut arm: [f64; ARM_DOF] = q[..ARM_DOF].try_into().expect("7 arm joints");
        chain.clamp(&mut arm);
        q[..ARM_DOF].copy_from_slice(&arm);
        self.sim.set_robot_qpos(&q);
        self.sim.set_targets(&JointTargets { arm, gripper: 0.04 });
        self.task.initialize_episode(&mut self.sim, &mut rng)?;
        self.sim.data_mut().forward()?;
        self.elapsed_steps = 0;
        self.seed = Some(seed);
        Ok(self.state())
    }

    /// Gives the scene episode `seed`'s parameters (the task's [`Task::configure`], e.g.
    /// PegInsertionSide's sizes) without starting the episode: what a restore of a state
    /// captured in that episode needs first. A no-op for tasks whose scene never changes.
    pub fn configure(&mut self, seed: u64) -> Result<(), TaskError> {
        self.task.configure(&mut self.sim, seed)
    }

    /// Applies one action for one control period and evaluates.
    pub fn step(&mut self, action: &[f64]) -> Result<StepOutcome, TaskError> {
        if self.seed.is_none() {
            return Err(TaskError::NotReset);
        }
        let targets = self.controller.targets(action, &self.sim.arm_qpos())?;
        self.step_targets(&targets)
    }

    /// Holds explicit joint targets for one control period and evaluates (for planners and
    /// action-interface shifts applied after the controller).
    pub fn step_targets(&mut self, targets: &JointTargets) -> Result<StepOutcome, TaskError> {
        if self.seed.is_none() {
            return Err(TaskError::NotReset);
        }
        self.sim.control_step(targets)?;
        self.elapsed_steps += 1;
        let evaluation = self.task.evaluate(&self.sim);
        let success = evaluation.success;
        Ok(StepOutcome {
            reward: if success { 1.0 } else { 0.0 },
            terminated: success,
            truncated: self.elapsed_steps >= self.max_episode_steps(),
            elapsed_steps: self.elapsed_steps,
            evaluation,
        })
    }

    /// Puts the simulation back at `snapshot` (taken during an episode of this task) as if
    /// `elapsed_steps` control steps had run. Derived quantities are recomputed without
    /// touching the solver warm start, so the continuation is bit-identical.
    pub fn restore(&mut self, snapshot: &Snapshot, elapsed_steps: usize) -> Result<(), TaskError> {
        if self.seed.is_none() {
            return Err(TaskError::NotReset);
        }
        snapshot.restore(self.sim.data_mut())?;
        self.sim.data_mut().forward()?;
        self.elapsed_steps = elapsed_steps;
        Ok(())
    }

    /// Puts the robot at `q` (7 arm joints + 2 fingers) at rest, holding it there, during an
    /// episode (for replaying recorded responses from their start configuration).
    pub fn place_robot(&mut self, q: &[f64; ARM_DOF + 2]) -> Result<(), TaskError> {
        if self.seed.is_none() {
            return Err(TaskError::NotReset);
        }
        self.sim.set_robot_qpos(q);
        let arm: [f64; ARM_DOF] = q[..ARM_DOF].try_into().expect("7 arm joints");
        self.sim.set_targets(&JointTargets {
            arm,
            gripper: q[ARM_DOF],
        });
        self.sim.data_mut().forward()?;
        Ok(())
    }

    /// Moves every free object of the task to rest on the table out of the arm's reach
    /// (y ≥ 0.8 m), for replays that must not touch them. Kinematic (mocap) objects stay
    /// where the task put them: PegInsertionSide's box is then within reach.
    pub fn park_objects(&mut self) -> Result<(), TaskError> {
        if self.seed.is_none() {
            return Err(TaskError::NotReset);
        }
        let (objects, _) = self.task.objects(&self.sim);
        for (i, (object, free)) in objects.iter().zip(self.free_bodies()?).enumerate() {
            if let Some(free) = free {
                let z = object.pos[2];
                self.sim
                    .set_free_body_pose(&free, [0.2, 0.8 + 0.1 * i as f64, z], object.quat);
            }
        }
        self.sim.data_mut().forward()?;
        Ok(())
    }

    /// Puts every free object of the task at rest at the pose `objects` gives it (the
    /// task's objects in their order, as a perceived [`TaskState`] holds them), leaving the
    /// robot as it is: a simulator restored from what a deployment perceives. Kinematic
    /// (mocap) objects stay where the task put them.
    pub fn place_objects(&mut self, objects: &[ObjectState]) -> Result<(), TaskError> {
        if self.seed.is_none() {
            return Err(TaskError::NotReset);
        }
        for (object, free) in objects.iter().zip(self.free_bodies()?) {
            if let Some(free) = free {
                self.sim.set_free_body_pose(&free, object.pos, object.quat);
            }
        }
        self.sim.data_mut().forward()?;
        Ok(())
    }

    /// The free joint of each of the task's objects, in the task's order; `None` for a
    /// kinematic (mocap) object.
    fn free_bodies(&self) -> Result<Vec<Option<crate::sim::FreeBody>>, TaskError> {
        let model = self.sim.model();
        let (objects, _) = self.task.objects(&self.sim);
        objects
            .iter()
            .map(|object| {
                let body = model.body_id(object.name)?;
                if model.body_mocapid()[body.index()] >= 0 {
                    return Ok(None);
                }
                let joint = (0..model.njnt())
                    .find(|&j| model.jnt_bodyid()[j] as usize == body.index())
                    .ok_or_else(|| TaskError::BadScene {
                        file: model.origin().to_path_buf(),
                        reason: format!("object `{}` has no joint", object.name),
                    })?;
                Ok(Some(crate::sim::FreeBody {
                    body,
                    qpos_adr: model.jnt_qposadr()[joint] as usize,
                    dof_adr: model.jnt_dofadr()[joint] as usize,
                }))
            })
            .collect()
    }

    /// The TCP's world-frame twist (linear, angular) from the arm joints' velocities.
    fn tcp_velocity(&self) -> [f64; 6] {
        let (_, jacobian) = self.controller.chain().fk_jacobian(&self.sim.arm_qpos());
        let qvel = nalgebra::SVector::<f64, ARM_DOF>::from(self.sim.arm_qvel());
        (jacobian * qvel).into()
    }

    /// The current task state `z`.
    pub fn state(&self) -> TaskState {
        let tcp = self.sim.tcp_pose();
        let q = tcp.rotation.quaternion();
        let (objects, goal) = self.task.objects(&self.sim);
        TaskState {
            tcp_pos: tcp.translation.vector.into(),
            tcp_quat: [q.w, q.i, q.j, q.k],
            tcp_yaw: crate::kinematics::yaw_of_x_axis(&tcp.rotation),
            fingers: self.sim.finger_qpos(),
            arm_qpos: self.sim.arm_qpos(),
            arm_qvel: self.sim.arm_qvel(),
            tcp_vel: self.tcp_velocity(),
            objects,
            goal,
            elapsed_steps: self.elapsed_steps,
        }
    }

    /// The success test on the current state.
    pub fn evaluate(&self) -> Evaluation {
        self.task.evaluate(&self.sim)
    }
}

/// What one scripted episode achieved.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeResult {
    pub seed: u64,
    /// Whether the task's success test passed at some step within the budget.
    pub success: bool,
    /// The first control step (1-based) at which it passed.
    pub success_step: Option<usize>,
    /// Steps run.
    pub steps: usize,
    /// The solver's phase at the end.
    pub final_phase: Phase,
}

/// What [`run_episode_observed`] shows its observer: once after the reset (`step` 0, no
/// action, no outcome), then after every control step.
#[derive(Debug)]
pub struct StepEvent<'a> {
    /// Control steps run so far (1-based after a step).
    pub step: usize,
    /// The solver's phase when it chose `action` (after the reset: the first phase).
    pub phase: Phase,
    pub action: &'a [f64],
    pub outcome: Option<&'a StepOutcome>,
    /// The environment after the step.
    pub env: &'a Env,
}

/// Resets `env` with `seed` and runs `solver` until success or `budget` control steps
/// (ManiSkill ends an episode at its first success).
pub fn run_episode(
    env: &mut Env,
    solver: &mut dyn Solver,
    seed: u64,
    budget: usize,
) -> Result<EpisodeResult, TaskError> {
    run_episode_observed(env, solver, seed, budget, &mut |_| Ok(()))
}

/// [`run_episode`], calling `observe` after the reset and after every step (for recording
/// frames and trajectories); an observer error ends the episode with that error.
pub fn run_episode_observed(
    env: &mut Env,
    solver: &mut dyn Solver,
    seed: u64,
    budget: usize,
    observe: &mut dyn FnMut(&StepEvent<'_>) -> Result<(), TaskError>,
) -> Result<EpisodeResult, TaskError> {
    if solver.mode() != env.control_mode() {
        return Err(TaskError::ModeMismatch {
            solver: solver.mode().name(),
            env: env.control_mode().name(),
        });
    }
    let mut state = env.reset(seed)?;
    solver.reset();
    observe(&StepEvent {
        step: 0,
        phase: solver.phase(),
        action: &[],
        outcome: None,
        env,
    })?;
    let mut steps = 0;
    let mut success_step = None;
    while steps < budget {
        let action = solver.act(&state);
        let phase = solver.phase();
        let outcome = env.step(&action)?;
        steps += 1;
        state = env.state();
        observe(&StepEvent {
            step: steps,
            phase,
            action: &action,
            outcome: Some(&outcome),
            env,
        })?;
        if outcome.evaluation.success {
            success_step = Some(steps);
            break;
        }
    }
    Ok(EpisodeResult {
        seed,
        success: success_step.is_some(),
        success_step,
        steps,
        final_phase: solver.phase(),
    })
}
