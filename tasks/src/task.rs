//! The `Task` trait (what one task file implements), the plain-data task state `z` and
//! evaluation, the registry, and [`Env`], the gym-like wrapper that owns a scene, a task and a
//! controller.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use mujoco::{Model, Snapshot};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::TaskError;
use crate::controller::{ControlMode, Controller, JointTargets};
use crate::kinematics::ARM_DOF;
use crate::sim::Sim;
use crate::solver::Solver;

/// Geom group of goal markers that ManiSkill hides from sensor images (PickCube's goal
/// sphere). `mujoco::RenderOptions::default()` leaves it off; turn it on to show the marker
/// (the human render, or a protocol that makes the goal visible).
pub const HIDDEN_MARKER_GROUP: usize = 5;

/// The seeded generator every task samples its episode from.
pub type EpisodeRng = ChaCha8Rng;

/// One object's pose in the task state.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectState {
    /// The body name in the scene (`"cube"`, `"cubeA"`, ...).
    pub name: &'static str,
    /// Centre position, world frame (m).
    pub pos: [f64; 3],
    /// Orientation, wxyz.
    pub quat: [f64; 4],
    /// Rotation about world z of the object's x axis (rad).
    pub yaw: f64,
}

/// `z`: the task state a controller acts on, in plain numbers (DESIGN §3).
///
/// Robot entries are proprioception (never shifted); `objects` and `goal` are what
/// perception `E` estimates and what an observation shift perturbs.
#[derive(Debug, Clone, PartialEq)]
pub struct TaskState {
    /// TCP position, world frame.
    pub tcp_pos: [f64; 3],
    /// TCP orientation, wxyz.
    pub tcp_quat: [f64; 4],
    /// Rotation about world z of the TCP x axis (rad).
    pub tcp_yaw: f64,
    /// Finger positions (left, right) in m; the opening is their sum.
    pub fingers: [f64; 2],
    pub arm_qpos: [f64; ARM_DOF],
    pub arm_qvel: [f64; ARM_DOF],
    /// TCP velocity, world frame: linear (m/s) then angular (rad/s), `J(q) q̇` of the arm
    /// chain.
    pub tcp_vel: [f64; 6],
    /// The task's objects, in the task's fixed order.
    pub objects: Vec<ObjectState>,
    /// The goal position, for tasks that have one.
    pub goal: Option<[f64; 3]>,
    /// Control steps since the last reset.
    pub elapsed_steps: usize,
}

impl TaskState {
    /// The object with this name.
    pub fn object(&self, name: &str) -> Option<&ObjectState> {
        self.objects.iter().find(|o| o.name == name)
    }

    /// Gripper opening (m), 0 to 0.08.
    pub fn gripper_opening(&self) -> f64 {
        self.fingers[0] + self.fingers[1]
    }
}

/// The outcome of a task's success test, with the quantities it was decided on.
#[derive(Debug, Clone, PartialEq)]
pub struct Evaluation {
    pub success: bool,
    /// Whether the robot grasps the task's main object (ManiSkill's `is_grasped`).
    pub is_grasped: bool,
    /// Named quantities behind `success`, in a fixed order per task.
    pub metrics: Vec<(&'static str, f64)>,
}

impl Evaluation {
    /// A named metric.
    pub fn metric(&self, name: &str) -> Option<f64> {
        self.metrics
            .iter()
            .find(|(n, _)| *n == name)
            .map(|&(_, v)| v)
    }
}

/// The result of one control step.
#[derive(Debug, Clone, PartialEq)]
pub struct StepOutcome {
    pub evaluation: Evaluation,
    /// ManiSkill's sparse reward: 1 on success, else 0.
    pub reward: f64,
    /// `success` (ManiSkill terminates on success).
    pub terminated: bool,
    /// The episode reached `max_episode_steps`.
    pub truncated: bool,
    pub elapsed_steps: usize,
}

/// Which Panda configuration a task starts from (ManiSkill's robot uid).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RobotVariant {
    /// `panda`: rest joint 7 = +π/4, fingers close along world y.
    Panda,
    /// `panda_wristcam`: rest joint 7 = −π/4, fingers close along world x.
    PandaWristcam,
}

impl RobotVariant {
    /// ManiSkill's noise-free rest configuration (7 arm joints + 2 fingers).
    pub fn rest_qpos(self) -> [f64; ARM_DOF + 2] {
        use std::f64::consts::PI;
        let j7 = match self {
            RobotVariant::Panda => PI / 4.0,
            RobotVariant::PandaWristcam => -PI / 4.0,
        };
        [
            0.0,
            PI / 8.0,
            0.0,
            -5.0 * PI / 8.0,
            0.0,
            3.0 * PI / 4.0,
            j7,
            0.04,
            0.04,
        ]
    }
}

/// A task: its scene, episode sampling and success test. One file per task implements it.
pub trait Task: Send + std::fmt::Debug {
    /// The registered name, e.g. `"PickCube-v1"`.
    fn name(&self) -> &'static str;

    /// Episode length (ManiSkill's `max_episode_steps`).
    fn max_episode_steps(&self) -> usize;

    /// The robot configuration family the task starts from.
    fn robot_variant(&self) -> RobotVariant;

    /// Places objects and goals for a new episode. The robot has already been put at its
    /// (noisy) rest pose; the data is forwarded afterwards by the caller.
    fn initialize_episode(&mut self, sim: &mut Sim, rng: &mut EpisodeRng) -> Result<(), TaskError>;

    /// The current objects (in a fixed order) and goal.
    fn objects(&self, sim: &Sim) -> (Vec<ObjectState>, Option<[f64; 3]>);

    /// The success test on the current state.
    fn evaluate(&self, sim: &Sim) -> Evaluation;
}

/// Checks that a scene has exactly one mocap body (`what`, the task's goal) and a `goal` site.
pub(crate) fn require_goal(model: &Model, task: &str, what: &str) -> Result<(), TaskError> {
    if model.nmocap() != 1 {
        return Err(TaskError::BadScene {
            file: model.origin().to_path_buf(),
            reason: format!(
                "{task} expects exactly one mocap body ({what}), found {}",
                model.nmocap()
            ),
        });
    }
    model.site_id("goal")?;
    Ok(())
}

/// One registry entry.
#[derive(Debug, Clone, Copy)]
pub struct TaskEntry {
    pub name: &'static str,
    /// Scene file, relative to [`assets_dir`].
    pub scene: &'static str,
    /// Builds the task for a loaded scene (resolving its names).
    pub build: fn(&Model) -> Result<Box<dyn Task>, TaskError>,
    /// Builds the task's scripted solver for a control mode.
    pub solver: fn(ControlMode, &Sim) -> Box<dyn Solver>,
    /// Control steps the scripted solver is given per episode (its documented budget; the
    /// task's own `max_episode_steps` is ManiSkill's and may be shorter).
    pub solver_budget: usize,
}

impl TaskEntry {
    /// Loads the task's scene as its robot variant: the scenes carry the `panda_wristcam`
    /// robot, and for the plain `panda` (ManiSkill's panda_v2, which PickCube and PushCube
    /// use) the wrist camera mount's 0.564 kg and collision box are removed on the loaded
    /// model (see `assets/panda.xml`).
    pub fn load_model(&self) -> Result<Model, TaskError> {
        let mut model = Model::from_xml_file(assets_dir().join(self.scene))?;
        if (self.build)(&model)?.robot_variant() == RobotVariant::Panda {
            strip_wrist_camera(&mut model)?;
        }
        Ok(model)
    }
}

/// The `panda_wristcam` robot's camera body.
pub const WRIST_CAMERA_BODY: &str = "camera_link";

/// Turns the `panda_wristcam` robot of a loaded scene into the plain `panda`: the camera
/// body keeps its frame (renders may still use it) but carries no mass and its geoms neither
/// collide nor show in the default render groups.
pub fn strip_wrist_camera(model: &mut Model) -> Result<(), TaskError> {
    let body = model.body_id(WRIST_CAMERA_BODY)?;
    model.body_mass_mut()[body.index()] = 0.0;
    model.body_inertia_mut()[body.index()] = [0.0; 3];
    for g in model.body_geoms(body).into_iter().map(|g| g.index()) {
        model.geom_contype_mut()[g] = 0;
        model.geom_conaffinity_mut()[g] = 0;
        model.geom_group_mut()[g] = 3;
    }
    model.recompute_constants()?;
    Ok(())
}

/// Every registered task.
pub fn registry() -> &'static [TaskEntry] {
    &crate::REGISTRY
}

/// Looks a task up by name.
pub fn task_entry(name: &str) -> Result<&'static TaskEntry, TaskError> {
    registry()
        .iter()
        .find(|e| e.name == name)
        .ok_or_else(|| TaskError::UnknownTask {
            name: name.to_string(),
            known: registry()
                .iter()
                .map(|e| e.name)
                .collect::<Vec<_>>()
                .join(", "),
        })
}

/// The folder holding the MJCF scenes.
pub fn assets_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("assets")
}

/// Options for [`Env::make`].
#[derive(Debug, Clone, PartialEq)]
pub struct EnvOptions {
    pub control_mode: ControlMode,
    /// Standard deviation of the Gaussian noise added to the rest joints (ManiSkill's
    /// `robot_init_qpos_noise`, 0.02 rad).
    pub robot_init_qpos_noise: f64,
    /// Overrides the task's `max_episode_steps`.
    pub max_episode_steps: Option<usize>,
}

impl Default for EnvOptions {
    fn default() -> Self {
        EnvOptions {
            control_mode: ControlMode::PdJointDeltaPos,
            robot_init_qpos_noise: 0.02,
            max_episode_steps: None,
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
        Env::with_model(name, Arc::new(entry.load_model()?), options)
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
        self.sim.data_mut().reset()?;
        let mut q = self.task.robot_variant().rest_qpos();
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

    /// Moves every object of the task to rest on the table out of the arm's reach (y ≥ 0.8 m),
    /// for replays that must not touch them.
    pub fn park_objects(&mut self) -> Result<(), TaskError> {
        if self.seed.is_none() {
            return Err(TaskError::NotReset);
        }
        let (objects, _) = self.task.objects(&self.sim);
        for (i, object) in objects.iter().enumerate() {
            let model = self.sim.model().clone();
            let body = model.body_id(object.name)?;
            let joint = (0..model.njnt())
                .find(|&j| model.jnt_bodyid()[j] as usize == body.index())
                .ok_or_else(|| TaskError::BadScene {
                    file: model.origin().to_path_buf(),
                    reason: format!("object `{}` has no joint", object.name),
                })?;
            let free = crate::sim::FreeBody {
                body,
                qpos_adr: model.jnt_qposadr()[joint] as usize,
                dof_adr: model.jnt_dofadr()[joint] as usize,
            };
            let z = object.pos[2];
            self.sim
                .set_free_body_pose(&free, [0.2, 0.8 + 0.1 * i as f64, z], object.quat);
        }
        self.sim.data_mut().forward()?;
        Ok(())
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

/// Yaw (rad) of a wxyz quaternion's x axis about world z.
pub fn yaw_of_quat(quat: [f64; 4]) -> f64 {
    let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
        quat[0], quat[1], quat[2], quat[3],
    ));
    crate::kinematics::yaw_of_x_axis(&q)
}

/// A wxyz quaternion for a rotation of `yaw` about world z.
pub fn yaw_quat(yaw: f64) -> [f64; 4] {
    let (s, c) = (0.5 * yaw).sin_cos();
    [c, 0.0, 0.0, s]
}
