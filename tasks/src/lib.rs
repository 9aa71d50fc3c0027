//! Manipulation tasks on MuJoCo 2.2.2, re-creating ManiSkill3's tabletop tasks.
//!
//! What it has:
//! - MJCF scenes in `assets/` (the Panda with its wrist camera, the table, the objects) for
//!   StackCube-v1, PickCube-v1, PushCube-v1 and PegInsertionSide-v1; see `assets/table_scene.xml` for the physics
//!   settings and why; [`TaskEntry::load_model`] loads a scene as the task's robot variant
//!   (`panda_wristcam` or the camera-less `panda`, as in ManiSkill);
//! - [`Sim`]: one scene in simulation, with ManiSkill's PhysX joint drive computed in code
//!   ([`sim::ArmDrive`]: the whole P + D force clamped per 10 ms, solved implicitly in
//!   sub-iterations), gravity-only compensation, 20 Hz control over 200 Hz physics, and
//!   contact-force grasp detection;
//! - [`Controller`]: ManiSkill's `pd_joint_delta_pos`, `pd_joint_pos` and `pd_ee_delta_pose`
//!   action semantics (see [`controller`] for the rotation convention);
//! - the plain-data task state ([`state`]), the [`Task`] trait ([`task`]), one folder per
//!   task (the task, its scripted solver and its registry entry), the [`registry`], and
//!   [`Env`] with gym-like `reset(seed)` / `step(action)` and the one scripted episode loop
//!   ([`env`]); the same seed reproduces an episode bit for bit. Modules depend one way:
//!   `state` ← `solver` ← `task` ← the task folders ← `registry` ← `env`;
//! - scripted [`solver`]s, one per task, acting on the task state `z` only, each with a
//!   fixed episode budget in its [`TaskEntry`] (StackCube 120, PickCube 80, PushCube 60,
//!   PegInsertionSide 200 control steps; ManiSkill's `max_episode_steps` is 50 for the cube
//!   tasks and 100 for the peg, and the solvers' success within it is reported by
//!   `examples/solve.rs` as well); PegInsertionSide's solver plans its own motions
//!   (`peg_insertion_side::planner`: straight TCP paths through the arm's IK, timed under
//!   joint velocity and acceleration limits) and replays them in any controller.
//!
//! - [`sensor`]: a deployment's perception camera, rendered with the observation shift applied
//!   to its frames (RGB, depth and segmentation together), for the vision protocols.
//!
//! - [`reward`]: ManiSkill 3.0.1's `sparse`, `dense` and `normalized_dense` rewards of the
//!   four tasks on a state of our simulation (the environment's own step reward stays the
//!   success flag);
//! - [`maniskill`]: ManiSkill's trajectory files (`trajectory.h5` + `.json`) read, and
//!   replayed open loop from their recorded initial states, with the gap to ManiSkill's
//!   recorded states and rewards in a typed report.
//!
//! What it does not do: fit or compose shift operators (`csa-core`), localize objects from
//! images (`vision`), run protocols (`eval`).

pub mod controller;
pub mod env;
mod error;
pub mod kinematics;
pub mod maniskill;
mod peg_insertion_side;
mod pick_cube;
mod push_cube;
pub mod registry;
pub mod reward;
pub mod sensor;
pub mod shift;
pub mod sim;
pub mod solver;
mod stack_cube;
pub mod state;
pub mod task;

pub use controller::{ControlMode, Controller, JointTargets, RotationConvention};
pub use env::{Env, EnvOptions, EpisodeResult, StepEvent, run_episode, run_episode_observed};
pub use error::{TaskError, TrajectoryFileError, TrajectoryProblem};
pub use mujoco::CameraProjection;
pub use peg_insertion_side::{
    Limits, PegInsertionSide, PegSizes, PegSolver, Plan, Segment, TrajectoryError,
    plan_joint_segment, plan_segment,
};
pub use pick_cube::{PickCube, PickCubeSolver};
pub use push_cube::{PushCube, PushCubeSolver};
pub use registry::{registry, task_entry};
pub use shift::{DeploymentSnapshot, ShiftedEnv};
pub use sim::Sim;
pub use stack_cube::{StackCube, StackCubeSolver};
pub use state::{Evaluation, ObjectState, StepOutcome, TaskState};
pub use task::{RobotVariant, Task, TaskEntry, assets_dir};
