//! # PickCube-v1
//!
//! **Description.** Pick up the red 4 cm cube and hold it at the goal position (a green
//! sphere of radius 0.025 m, hidden from the sensor cameras). Robot: `panda`.
//! `max_episode_steps` = 50.
//!
//! **Randomization.** Cube centre xy ~ U[−0.1, 0.1]², z = 0.02, yaw ~ U[0, 2π) (no roll or
//! pitch). Goal xy ~ U[−0.1, 0.1]², drawn independently; goal z = 0.02 + U[0, 0.3].
//! Robot rest joints + N(0, 0.02) noise, fingers open.
//!
//! **Success.** ‖goal − cube centre‖ ≤ 0.025 **and** the arm is static (every arm joint
//! |qvel| ≤ 0.2 rad/s). Grasping is reported (`is_grasped`) but not required.

use mujoco::Model;
use rand::Rng;

use crate::TaskError;
use crate::sim::{FreeBody, Sim};
use crate::state::{Evaluation, ObjectState, yaw_of_quat, yaw_quat};
use crate::task::{EpisodeRng, RobotVariant, Task, TaskEntry};

mod solver;

pub use solver::PickCubeSolver;

/// The registry entry.
pub(crate) const ENTRY: TaskEntry = TaskEntry {
    name: "PickCube-v1",
    scene: "pick_cube.xml",
    build: PickCube::build,
    solver: |mode, sim| Box::new(PickCubeSolver::new(mode, sim)) as Box<dyn crate::solver::Solver>,
    solver_budget: 80,
    phase_rule: Some(solver::phase_rule),
};

/// Half the cube edge (m).
pub const CUBE_HALF_SIZE: f64 = 0.02;
/// Success radius around the goal (m).
pub const GOAL_THRESH: f64 = 0.025;
/// Half side of the square the cube and goal xy are drawn from (m).
pub const SPAWN_HALF_SIZE: f64 = 0.1;
/// Largest goal height above the cube's resting height (m).
pub const MAX_GOAL_HEIGHT: f64 = 0.3;

/// PickCube-v1.
#[derive(Debug, Clone)]
pub struct PickCube {
    cube: FreeBody,
}

impl PickCube {
    pub fn build(model: &Model) -> Result<Box<dyn Task>, TaskError> {
        crate::task::require_goal(model, "PickCube", "the goal")?;
        Ok(Box::new(PickCube {
            cube: FreeBody::resolve(model, "cube", "cube_joint")?,
        }))
    }

    /// The goal of the current episode, read from the simulation (the goal marker's mocap
    /// body), so a restored snapshot brings its own episode's goal with it.
    pub fn goal(sim: &Sim) -> [f64; 3] {
        sim.data().mocap_pos()[0]
    }
}

impl Task for PickCube {
    fn name(&self) -> &'static str {
        "PickCube-v1"
    }

    fn max_episode_steps(&self) -> usize {
        50
    }

    fn robot_variant(&self) -> RobotVariant {
        RobotVariant::Panda
    }

    fn initialize_episode(&mut self, sim: &mut Sim, rng: &mut EpisodeRng) -> Result<(), TaskError> {
        let h = SPAWN_HALF_SIZE;
        let x = rng.random_range(-h..h);
        let y = rng.random_range(-h..h);
        let yaw = rng.random_range(0.0..std::f64::consts::TAU);
        sim.set_free_body_pose(&self.cube, [x, y, CUBE_HALF_SIZE], yaw_quat(yaw));
        let gx = rng.random_range(-h..h);
        let gy = rng.random_range(-h..h);
        let gz = CUBE_HALF_SIZE + rng.random_range(0.0..MAX_GOAL_HEIGHT);
        sim.data_mut().mocap_pos_mut()[0] = [gx, gy, gz];
        Ok(())
    }

    fn objects(&self, sim: &Sim) -> (Vec<ObjectState>, Option<[f64; 3]>) {
        let (pos, quat) = sim.free_body_pose(&self.cube);
        (
            vec![ObjectState {
                name: "cube",
                pos,
                quat,
                yaw: yaw_of_quat(quat),
                half_size: [CUBE_HALF_SIZE; 3],
                touching: sim.touches_gripper(self.cube.body),
            }],
            Some(PickCube::goal(sim)),
        )
    }

    fn evaluate(&self, sim: &Sim) -> Evaluation {
        let (pos, _) = sim.free_body_pose(&self.cube);
        let goal = PickCube::goal(sim);
        let d: f64 = (0..3)
            .map(|i| (goal[i] - pos[i]).powi(2))
            .sum::<f64>()
            .sqrt();
        let max_qvel = sim.arm_qvel().iter().fold(0.0_f64, |m, v| m.max(v.abs()));
        let is_obj_placed = d <= GOAL_THRESH;
        let is_robot_static = max_qvel <= 0.2;
        Evaluation {
            success: is_obj_placed && is_robot_static,
            is_grasped: sim.is_grasping(self.cube.body),
            metrics: vec![
                ("obj_to_goal_dist", d),
                ("is_obj_placed", f64::from(u8::from(is_obj_placed))),
                ("max_arm_qvel", max_qvel),
                ("is_robot_static", f64::from(u8::from(is_robot_static))),
            ],
        }
    }
}
