//! # PegInsertionSide-v1
//!
//! **Description.** Pick up the peg lying on the table and insert its orange head sideways
//! into the box's square hole, which leaves 3 mm of clearance. Robot: `panda_wristcam`.
//! `max_episode_steps` = 100.
//!
//! **Reconfiguration** (every episode, as ManiSkill rebuilds this scene on every reset;
//! drawn from the seed alone, on its own stream): peg half-length L ~ U[0.085, 0.125],
//! half-width r ~ U[0.015, 0.025], hole centre c = 0.5·(L − r)·U[−1, 1]² in the box's local
//! (y, z), hole half-width r + 0.003. [`PegInsertionSide::configure`] writes them into the
//! simulation's model copy: geom sizes, positions and bounding radii, the peg's mass (its
//! density, as the loaded model has it, times the new volume) and inertia.
//!
//! **Randomization** (the episode stream): peg xy ~ x U[−0.1, 0.1], y U[−0.3, 0], z = r,
//! yaw ~ U[π/2 − π/3, π/2 + π/3]; box centre xy ~ x U[−0.05, 0.05], y U[0.2, 0.4], z = L,
//! yaw ~ U[π/2 − π/8, π/2 + π/8]. Robot rest joints (joint 7 = −π/4) + N(0, 0.02), fingers
//! open.
//!
//! **Frames.** The hole pose is the box pose ∘ (0, c_y, c_z) (the scene's box body *is* the
//! hole frame); the goal pose of the peg centre is hole ∘ (−L, 0, 0), so at the goal the
//! head (the peg frame's (+L, 0, 0)) is at the hole frame's origin, mid-depth.
//!
//! **Success.** The head in the hole frame, p = hole⁻¹ · head: −0.015 ≤ p_x ≤ 0.015 (the
//! two-sided bound of mani-skill/ManiSkill#1391, which the stored upstream copy has),
//! |p_y| ≤ r + 0.003 and |p_z| ≤ r + 0.003. No grasp or static check. The metrics carry p.

use mujoco::{GeomId, Model};
use nalgebra::{Isometry3, Translation3, Vector3};
use rand::{Rng, SeedableRng};

use crate::TaskError;
use crate::sim::{FreeBody, Sim};
use crate::state::{Evaluation, ObjectState, isometry, wxyz, yaw_of_quat, yaw_quat};
use crate::task::{EpisodeRng, RobotVariant, Task, TaskEntry};

mod planner;
mod solver;

pub use planner::{Limits, Plan, Segment, TrajectoryError, plan_joint_segment, plan_segment};
pub use solver::PegSolver;

/// The registry entry.
pub(crate) const ENTRY: TaskEntry = TaskEntry {
    name: "PegInsertionSide-v1",
    scene: "peg_insertion_side.xml",
    build: PegInsertionSide::build,
    solver: |mode, sim| Box::new(PegSolver::new(mode, sim)) as Box<dyn crate::solver::Solver>,
    solver_budget: 200,
    phase_rule: None,
};

/// Clearance between the peg and the hole on each side (m).
pub const CLEARANCE: f64 = 0.003;
/// Success bound on the head's depth in the hole frame, each way (m).
pub const INSERT_DEPTH_TOLERANCE: f64 = 0.015;

/// One episode's scene sizes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PegSizes {
    /// Peg half-length L (m); the box is a cube of half extent L.
    pub half_length: f64,
    /// Peg half-width r (m).
    pub half_width: f64,
    /// Hole centre (y, z) in the box's frame (m).
    pub hole_offset: [f64; 2],
}

impl PegSizes {
    /// The sizes of episode `seed`, from a stream of their own (ManiSkill's batched episode
    /// rng), so that the poses' stream is the same whatever the sizes.
    pub fn sample(seed: u64) -> PegSizes {
        // A fixed odd constant keeps this stream apart from the episode's own (`seed`).
        let mut rng = EpisodeRng::seed_from_u64(seed ^ 0x9E37_79B9_7F4A_7C15);
        let half_length = rng.random_range(0.085..0.125);
        let half_width = rng.random_range(0.015..0.025);
        let reach = 0.5 * (half_length - half_width);
        let hole_offset = [
            reach * rng.random_range(-1.0..1.0),
            reach * rng.random_range(-1.0..1.0),
        ];
        PegSizes {
            half_length,
            half_width,
            hole_offset,
        }
    }

    /// The hole's half-width r + 0.003 (m).
    pub fn hole_half_width(&self) -> f64 {
        self.half_width + CLEARANCE
    }

    /// The four slabs (half sizes, centre) in the hole frame: top, bottom, left, right.
    fn slabs(&self) -> [([f64; 3], [f64; 3]); 4] {
        let l = self.half_length;
        let h = self.hole_half_width();
        let [cy, cz] = self.hole_offset;
        // In the box's own frame, then moved into the hole frame (minus the offset).
        let boxed = [
            ([l, l, 0.5 * (l - cz - h)], [0.0, 0.0, 0.5 * (l + cz + h)]),
            ([l, l, 0.5 * (l + cz - h)], [0.0, 0.0, 0.5 * (-l + cz - h)]),
            ([l, 0.5 * (l - cy - h), h], [0.0, 0.5 * (l + cy + h), cz]),
            ([l, 0.5 * (l + cy - h), h], [0.0, 0.5 * (-l + cy - h), cz]),
        ];
        boxed.map(|(size, c)| (size, [c[0], c[1] - cy, c[2] - cz]))
    }
}

/// PegInsertionSide-v1.
#[derive(Debug, Clone)]
pub struct PegInsertionSide {
    peg: FreeBody,
    peg_geom: GeomId,
    head_geom: GeomId,
    tail_geom: GeomId,
    slab_geoms: [GeomId; 4],
    /// The loaded model's peg density (kg/m³): its mass over its volume, so that an object
    /// mass shift on the model copy carries over to every episode's size.
    density: f64,
    /// The sizes the model copy has now (set by [`Task::configure`]). The box's pose is
    /// not kept here but read from the mocap body, so that a restored snapshot brings it.
    sizes: PegSizes,
}

impl PegInsertionSide {
    pub fn build(model: &Model) -> Result<Box<dyn Task>, TaskError> {
        crate::task::require_mocap(model, "PegInsertionSide-v1", "the box with the hole")?;
        let peg = FreeBody::resolve(model, "peg", "peg_joint")?;
        let peg_geom = model.geom_id("peg")?;
        let size = model.geom_size()[peg_geom.index()];
        let volume = 8.0 * size[0] * size[1] * size[2];
        let mass = model.body_mass()[peg.body.index()];
        if !(volume > 0.0 && mass > 0.0) {
            return Err(TaskError::BadScene {
                file: model.origin().to_path_buf(),
                reason: format!("the peg needs a positive size and mass, has {size:?}, {mass} kg"),
            });
        }
        let slab_geoms = [
            model.geom_id("box_top")?,
            model.geom_id("box_bottom")?,
            model.geom_id("box_left")?,
            model.geom_id("box_right")?,
        ];
        let l = size[0];
        Ok(Box::new(PegInsertionSide {
            peg,
            peg_geom,
            head_geom: model.geom_id("peg_head")?,
            tail_geom: model.geom_id("peg_tail")?,
            slab_geoms,
            density: mass / volume,
            sizes: PegSizes {
                half_length: l,
                half_width: size[1],
                hole_offset: [0.0, 0.0],
            },
        }))
    }

    /// The current episode's sizes.
    pub fn sizes(&self) -> PegSizes {
        self.sizes
    }

    /// The hole's pose (world): the box's mocap body, whose frame is the hole's.
    pub fn hole_pose(&self, sim: &Sim) -> Isometry3<f64> {
        let data = sim.data();
        isometry(data.mocap_pos()[0], data.mocap_quat()[0])
    }

    /// The goal pose of the peg's centre: hole ∘ (−L, 0, 0).
    pub fn goal_pose(&self, sim: &Sim) -> Isometry3<f64> {
        self.hole_pose(sim) * Translation3::new(-self.sizes.half_length, 0.0, 0.0)
    }

    fn peg_pose(&self, sim: &Sim) -> Isometry3<f64> {
        let (p, q) = sim.free_body_pose(&self.peg);
        isometry(p, q)
    }

    /// The success test for a peg at `peg` (world pose) against the hole at `hole`.
    pub fn evaluate_pose(
        &self,
        peg: &Isometry3<f64>,
        hole: &Isometry3<f64>,
    ) -> (bool, Vector3<f64>) {
        let head = peg * nalgebra::Point3::new(self.sizes.half_length, 0.0, 0.0);
        let p = hole.inverse() * head;
        let h = self.sizes.hole_half_width();
        let inside = p.x.abs() <= INSERT_DEPTH_TOLERANCE && p.y.abs() <= h && p.z.abs() <= h;
        (inside, p.coords)
    }

    /// Writes the sizes into the model: geoms, bounding radii, mass and inertia.
    fn write_sizes(&self, model: &mut Model, sizes: &PegSizes) {
        let (l, r) = (sizes.half_length, sizes.half_width);
        let mut set = |g: GeomId, size: [f64; 3], pos: [f64; 3]| {
            model.geom_size_mut()[g.index()] = size;
            model.geom_pos_mut()[g.index()] = pos;
            model.geom_rbound_mut()[g.index()] =
                (size[0] * size[0] + size[1] * size[1] + size[2] * size[2]).sqrt();
        };
        set(self.peg_geom, [l, r, r], [0.0; 3]);
        set(self.head_geom, [0.5 * l, r, r], [0.5 * l, 0.0, 0.0]);
        set(self.tail_geom, [0.5 * l, r, r], [-0.5 * l, 0.0, 0.0]);
        for (g, (size, pos)) in self.slab_geoms.iter().zip(sizes.slabs()) {
            set(*g, size, pos);
        }
        let mass = self.density * 8.0 * l * r * r;
        let body = self.peg.body.index();
        model.body_mass_mut()[body] = mass;
        // A solid box of half extents (a, b, c): I_x = m (b² + c²) / 3, and so on, about
        // the body's own axes: the inertial frame is set to the body frame first (the
        // compiler had put it on the principal axes sorted by moment, the long axis last).
        model.body_iquat_mut()[body] = [1.0, 0.0, 0.0, 0.0];
        model.body_inertia_mut()[body] = [
            mass * (r * r + r * r) / 3.0,
            mass * (l * l + r * r) / 3.0,
            mass * (l * l + r * r) / 3.0,
        ];
    }
}

impl Task for PegInsertionSide {
    fn name(&self) -> &'static str {
        "PegInsertionSide-v1"
    }

    fn max_episode_steps(&self) -> usize {
        100
    }

    fn robot_variant(&self) -> RobotVariant {
        RobotVariant::PandaWristcam
    }

    fn configure(&mut self, sim: &mut Sim, seed: u64) -> Result<(), TaskError> {
        let sizes = PegSizes::sample(seed);
        if sizes != self.sizes {
            sim.edit_model(|model| {
                self.write_sizes(model, &sizes);
                Ok(())
            })?;
            self.sizes = sizes;
        }
        Ok(())
    }

    fn initialize_episode(&mut self, sim: &mut Sim, rng: &mut EpisodeRng) -> Result<(), TaskError> {
        use std::f64::consts::FRAC_PI_2;
        let PegSizes {
            half_length: l,
            half_width: r,
            hole_offset: [cy, cz],
        } = self.sizes;
        let px = rng.random_range(-0.1..0.1);
        let py = rng.random_range(-0.3..0.0);
        let peg_yaw = rng.random_range(FRAC_PI_2 - FRAC_PI_2 / 1.5..FRAC_PI_2 + FRAC_PI_2 / 1.5);
        sim.set_free_body_pose(&self.peg, [px, py, r], yaw_quat(peg_yaw));
        let bx = rng.random_range(-0.05..0.05);
        let by = rng.random_range(0.2..0.4);
        let box_yaw = rng.random_range(FRAC_PI_2 - FRAC_PI_2 / 4.0..FRAC_PI_2 + FRAC_PI_2 / 4.0);
        let box_pose = isometry([bx, by, l], yaw_quat(box_yaw));
        let hole = box_pose * Translation3::new(0.0, cy, cz);
        let data = sim.data_mut();
        data.mocap_pos_mut()[0] = hole.translation.vector.into();
        data.mocap_quat_mut()[0] = wxyz(&hole.rotation);
        Ok(())
    }

    fn objects(&self, sim: &Sim) -> (Vec<ObjectState>, Option<[f64; 3]>) {
        let (pos, quat) = sim.free_body_pose(&self.peg);
        let (l, r, h) = (
            self.sizes.half_length,
            self.sizes.half_width,
            self.sizes.hole_half_width(),
        );
        let hole = self.hole_pose(sim);
        let hole_quat = wxyz(&hole.rotation);
        let goal = self.goal_pose(sim).translation.vector.into();
        (
            vec![
                ObjectState {
                    name: "peg",
                    pos,
                    quat,
                    yaw: yaw_of_quat(quat),
                    half_size: [l, r, r],
                    touching: sim.touches_gripper(self.peg.body),
                },
                ObjectState {
                    name: "box_with_hole",
                    pos: hole.translation.vector.into(),
                    quat: hole_quat,
                    yaw: yaw_of_quat(hole_quat),
                    half_size: [l, h, h],
                    touching: false,
                },
            ],
            Some(goal),
        )
    }

    fn evaluate(&self, sim: &Sim) -> Evaluation {
        let (success, p) = self.evaluate_pose(&self.peg_pose(sim), &self.hole_pose(sim));
        Evaluation {
            success,
            is_grasped: sim.is_grasping(self.peg.body),
            metrics: vec![
                ("head_in_hole_x", p.x),
                ("head_in_hole_y", p.y),
                ("head_in_hole_z", p.z),
            ],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_follow_the_facts_ranges_and_the_hole_stays_inside_the_box() {
        for seed in 0..500 {
            let s = PegSizes::sample(seed);
            assert!((0.085..0.125).contains(&s.half_length), "{s:?}");
            assert!((0.015..0.025).contains(&s.half_width), "{s:?}");
            let reach = 0.5 * (s.half_length - s.half_width);
            for c in s.hole_offset {
                assert!(c.abs() <= reach, "{s:?}");
                assert!(c.abs() + s.hole_half_width() < s.half_length, "{s:?}");
            }
            for (size, _) in s.slabs() {
                assert!(size.iter().all(|&v| v > 0.0), "{s:?}");
            }
        }
    }

    #[test]
    fn slabs_tile_the_box_around_the_hole() {
        let s = PegSizes {
            half_length: 0.1,
            half_width: 0.02,
            hole_offset: [0.01, -0.02],
        };
        // Box volume minus the hole channel equals the slabs' volume.
        let slabs: f64 = s
            .slabs()
            .iter()
            .map(|(h, _)| 8.0 * h[0] * h[1] * h[2])
            .sum();
        let hw = s.hole_half_width();
        let expected = 8.0 * 0.1f64.powi(3) - 2.0 * 0.1 * 4.0 * hw * hw;
        assert!((slabs - expected).abs() < 1e-12, "{slabs} vs {expected}");
        // The hole frame's origin is free: no slab contains it.
        for (h, c) in s.slabs() {
            let inside = (0..3).all(|i| c[i].abs() < h[i]);
            assert!(!inside, "slab {h:?} at {c:?} covers the hole centre");
        }
    }
}
