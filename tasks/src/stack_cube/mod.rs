//! # StackCube-v1
//!
//! **Description.** Pick up the red cube A and stack it on the green cube B (both 4 cm,
//! dynamic). Robot: `panda_wristcam`. `max_episode_steps` = 50.
//!
//! **Randomization.** A shared offset xy₀ ~ U[−0.1, 0.1]². Each cube's xy is xy₀ plus a sample
//! of a uniform placement sampler over x ∈ [−0.1, 0.1], y ∈ [−0.2, 0.2]: A first, then B,
//! redrawn (at most 100 tries) until ‖B − A‖ > 2·(‖(0.02, 0.02)‖ + 0.001). Both at z = 0.02,
//! independent yaws ~ U[0, 2π). Robot rest joints (joint 7 = −π/4) + N(0, 0.02) noise,
//! fingers open.
//!
//! **Success.** All of: ‖(A − B)_xy‖ ≤ ‖(0.02, 0.02)‖ + 0.005; |(A − B)_z − 0.04| ≤ 0.005;
//! A static (‖v‖ ≤ 0.01 m/s and ‖ω‖ ≤ 0.5 rad/s); A not grasped.

use mujoco::Model;
use rand::Rng;

use crate::TaskError;
use crate::sim::{FreeBody, Sim};
use crate::state::{Evaluation, ObjectState, yaw_of_quat, yaw_quat};
use crate::task::{EpisodeRng, RobotVariant, Task, TaskEntry};

mod solver;

pub use solver::StackCubeSolver;

/// The registry entry.
pub(crate) const ENTRY: TaskEntry = TaskEntry {
    name: "StackCube-v1",
    scene: "stack_cube.xml",
    build: StackCube::build,
    solver: |mode, sim| Box::new(StackCubeSolver::new(mode, sim)) as Box<dyn crate::solver::Solver>,
    solver_budget: 120,
    phase_rule: None,
};

pub const CUBE_HALF_SIZE: f64 = 0.02;
/// Tries of the placement sampler before it keeps its last draw.
const MAX_PLACEMENT_TRIES: usize = 100;

/// StackCube-v1.
#[derive(Debug, Clone)]
pub struct StackCube {
    cube_a: FreeBody,
    cube_b: FreeBody,
}

impl StackCube {
    pub fn build(model: &Model) -> Result<Box<dyn Task>, TaskError> {
        Ok(Box::new(StackCube {
            cube_a: FreeBody::resolve(model, "cubeA", "cubeA_joint")?,
            cube_b: FreeBody::resolve(model, "cubeB", "cubeB_joint")?,
        }))
    }
}

/// The radius the placement sampler keeps between cube centres: ‖(h, h)‖ + 0.001.
fn placement_radius() -> f64 {
    CUBE_HALF_SIZE * std::f64::consts::SQRT_2 + 0.001
}

impl Task for StackCube {
    fn name(&self) -> &'static str {
        "StackCube-v1"
    }

    fn max_episode_steps(&self) -> usize {
        50
    }

    fn robot_variant(&self) -> RobotVariant {
        RobotVariant::PandaWristcam
    }

    fn initialize_episode(&mut self, sim: &mut Sim, rng: &mut EpisodeRng) -> Result<(), TaskError> {
        let x0: f64 = rng.random_range(-0.1..0.1);
        let y0: f64 = rng.random_range(-0.1..0.1);
        let sample = |rng: &mut EpisodeRng| -> [f64; 2] {
            [rng.random_range(-0.1..0.1), rng.random_range(-0.2..0.2)]
        };
        let a = sample(rng);
        let mut b = sample(rng);
        for _ in 1..MAX_PLACEMENT_TRIES {
            if (b[0] - a[0]).hypot(b[1] - a[1]) > 2.0 * placement_radius() {
                break;
            }
            b = sample(rng);
        }
        let yaw_a = rng.random_range(0.0..std::f64::consts::TAU);
        let yaw_b = rng.random_range(0.0..std::f64::consts::TAU);
        sim.set_free_body_pose(
            &self.cube_a,
            [x0 + a[0], y0 + a[1], CUBE_HALF_SIZE],
            yaw_quat(yaw_a),
        );
        sim.set_free_body_pose(
            &self.cube_b,
            [x0 + b[0], y0 + b[1], CUBE_HALF_SIZE],
            yaw_quat(yaw_b),
        );
        Ok(())
    }

    fn objects(&self, sim: &Sim) -> (Vec<ObjectState>, Option<[f64; 3]>) {
        let (pa, qa) = sim.free_body_pose(&self.cube_a);
        let (pb, qb) = sim.free_body_pose(&self.cube_b);
        (
            vec![
                ObjectState {
                    name: "cubeA",
                    pos: pa,
                    quat: qa,
                    yaw: yaw_of_quat(qa),
                    half_size: [CUBE_HALF_SIZE; 3],
                    touching: sim.touches_gripper(self.cube_a.body),
                },
                ObjectState {
                    name: "cubeB",
                    pos: pb,
                    quat: qb,
                    yaw: yaw_of_quat(qb),
                    half_size: [CUBE_HALF_SIZE; 3],
                    touching: sim.touches_gripper(self.cube_b.body),
                },
            ],
            None,
        )
    }

    fn evaluate(&self, sim: &Sim) -> Evaluation {
        let (pa, _) = sim.free_body_pose(&self.cube_a);
        let (pb, _) = sim.free_body_pose(&self.cube_b);
        let xy = (pa[0] - pb[0]).hypot(pa[1] - pb[1]);
        let dz = pa[2] - pb[2];
        let xy_ok = xy <= CUBE_HALF_SIZE * std::f64::consts::SQRT_2 + 0.005;
        let z_ok = (dz - 2.0 * CUBE_HALF_SIZE).abs() <= 0.005;
        let (v, w) = sim.free_body_velocity(&self.cube_a);
        let is_static = v.norm() <= 1e-2 && w.norm() <= 0.5;
        let is_grasped = sim.is_grasping(self.cube_a.body);
        Evaluation {
            success: xy_ok && z_ok && is_static && !is_grasped,
            is_grasped,
            metrics: vec![
                ("a_to_b_xy_dist", xy),
                ("a_to_b_dz", dz),
                ("is_cube_a_on_b", f64::from(u8::from(xy_ok && z_ok))),
                ("is_cube_a_static", f64::from(u8::from(is_static))),
            ],
        }
    }
}
