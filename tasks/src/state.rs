//! The plain-data task state `z` a controller acts on, the success evaluation and one step's
//! outcome. Tasks, solvers, the environment and everything downstream depend on it; it
//! depends on nothing of the crate but the arm's size.

use crate::kinematics::ARM_DOF;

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
    /// Half extents of the object's box along its own axes (m), ManiSkill's `half_size`
    /// state entries: 0.02 for the cubes; for PegInsertionSide's box, whose pose is the
    /// hole's frame, the hole's (half depth L, half-width r + 0.003 twice).
    pub half_size: [f64; 3],
    /// The gripper (a finger or the hand) touches it: contact, as a touch sensor reports.
    pub touching: bool,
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

/// A world pose from a position and a wxyz quaternion.
pub fn isometry(p: [f64; 3], q: [f64; 4]) -> nalgebra::Isometry3<f64> {
    nalgebra::Isometry3::from_parts(
        nalgebra::Translation3::new(p[0], p[1], p[2]),
        nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            q[0], q[1], q[2], q[3],
        )),
    )
}

/// A pose's wxyz quaternion.
pub fn wxyz(rotation: &nalgebra::UnitQuaternion<f64>) -> [f64; 4] {
    let q = rotation.quaternion();
    [q.w, q.i, q.j, q.k]
}
