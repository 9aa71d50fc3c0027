//! # PushCube-v1
//!
//! **Description.** Push the blue 4 cm cube into the red/white target region (radius 0.1 m)
//! on the table. Robot: `panda`. `max_episode_steps` = 50.
//!
//! **Randomization.** Cube centre xy ~ U[−0.1, 0.1]², z = 0.02, no rotation. The goal centre
//! is the cube's xy + (0.2, 0) (0.1 + goal radius), on the table (z = 0.001).
//! Robot rest joints + N(0, 0.02) noise, fingers open.
//!
//! **Success.** ‖cube xy − goal xy‖ < 0.1 (strict) **and** cube z < 0.025 (still on the
//! table). No grasp or static test.

use mujoco::Model;
use rand::Rng;

use crate::TaskError;
use crate::sim::{FreeBody, Sim};
use crate::state::{Evaluation, ObjectState, yaw_of_quat};
use crate::task::{EpisodeRng, RobotVariant, Task, TaskEntry};

mod solver;

pub use solver::PushCubeSolver;

/// The registry entry.
pub(crate) const ENTRY: TaskEntry = TaskEntry {
    name: "PushCube-v1",
    scene: "push_cube.xml",
    build: PushCube::build,
    solver: |mode, sim| Box::new(PushCubeSolver::new(mode, sim)) as Box<dyn crate::solver::Solver>,
    solver_budget: 60,
    phase_rule: None,
};

pub const CUBE_HALF_SIZE: f64 = 0.02;
/// Radius of the target region (m).
pub const GOAL_RADIUS: f64 = 0.1;
pub const SPAWN_HALF_SIZE: f64 = 0.1;
/// Height of the target region's base (m).
pub const GOAL_Z: f64 = 1e-3;

/// PushCube-v1.
#[derive(Debug, Clone)]
pub struct PushCube {
    cube: FreeBody,
}

impl PushCube {
    pub fn build(model: &Model) -> Result<Box<dyn Task>, TaskError> {
        crate::task::require_goal(model, "PushCube", "the goal region")?;
        Ok(Box::new(PushCube {
            cube: FreeBody::resolve(model, "cube", "cube_joint")?,
        }))
    }

    /// The goal region's centre, read from the simulation (the goal marker's mocap body), so
    /// a restored snapshot brings its own episode's goal with it.
    pub fn goal(sim: &Sim) -> [f64; 3] {
        sim.data().mocap_pos()[0]
    }
}

impl Task for PushCube {
    fn name(&self) -> &'static str {
        "PushCube-v1"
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
        sim.set_free_body_pose(&self.cube, [x, y, CUBE_HALF_SIZE], [1.0, 0.0, 0.0, 0.0]);
        sim.data_mut().mocap_pos_mut()[0] = [x + 0.1 + GOAL_RADIUS, y, GOAL_Z];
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
            Some(PushCube::goal(sim)),
        )
    }

    fn evaluate(&self, sim: &Sim) -> Evaluation {
        let (pos, _) = sim.free_body_pose(&self.cube);
        let goal = PushCube::goal(sim);
        let d = ((goal[0] - pos[0]).powi(2) + (goal[1] - pos[1]).powi(2)).sqrt();
        let is_obj_placed = d < GOAL_RADIUS;
        let on_table = pos[2] < CUBE_HALF_SIZE + 0.005;
        Evaluation {
            success: is_obj_placed && on_table,
            is_grasped: sim.is_grasping(self.cube.body),
            metrics: vec![
                ("obj_to_goal_xy_dist", d),
                ("is_obj_placed", f64::from(u8::from(is_obj_placed))),
                ("cube_z", pos[2]),
            ],
        }
    }
}
