//! ManiSkill 3.0.1's rewards for the four tasks, evaluated on a state of our simulation:
//! `sparse` (the success flag), `dense` and `normalized_dense` (dense over its maximum).
//!
//! Each task's dense reward is ManiSkill's `compute_dense_reward`, term by term, from
//! `mani_skill/envs/tasks/tabletop/{pick_cube,stack_cube,push_cube,peg_insertion_side}.py`
//! of ManiSkill 3.0.1 (the PyPI wheel `mani_skill-3.0.1`; the repository is
//! `haosulab/ManiSkill`, now `mani-skill/ManiSkill`). The success flag that the rewards
//! read is ManiSkill 3.0.1's `evaluate`, which differs from our task's in one place:
//! PegInsertionSide's depth test is one-sided there (`-0.015 <= x`, issue #1391), two-sided
//! in [`crate::PegInsertionSide`]. [`ManiskillInfo::success`] is 3.0.1's.
//!
//! What ManiSkill computes from its PhysX state and we from ours: the TCP pose (our forward
//! kinematics of the arm joints), `is_grasping` (contact forces of the last step or forward:
//! [`Sim::finger_forces`]), object and arm velocities.
//!
//! It does not step anything and knows no trajectory file ([`crate::maniskill`] replays
//! those).

use mujoco::{GeomId, Model};
use nalgebra::{Isometry3, Point3, Translation3, Vector3};
use serde::{Deserialize, Serialize};

use crate::TaskError;
use crate::sim::{FreeBody, Sim};
use crate::state::isometry;

/// ManiSkill's reward modes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RewardMode {
    /// 1 on success, else 0.
    Sparse,
    /// The staged dense reward, at most [`ManiskillReward::max_dense`].
    Dense,
    /// The dense reward over its maximum, in [0, 1].
    NormalizedDense,
}

impl RewardMode {
    pub const ALL: [RewardMode; 3] = [
        RewardMode::Sparse,
        RewardMode::Dense,
        RewardMode::NormalizedDense,
    ];

    /// ManiSkill's name.
    pub fn name(self) -> &'static str {
        match self {
            RewardMode::Sparse => "sparse",
            RewardMode::Dense => "dense",
            RewardMode::NormalizedDense => "normalized_dense",
        }
    }

    pub fn from_name(name: &str) -> Option<RewardMode> {
        RewardMode::ALL.into_iter().find(|m| m.name() == name)
    }
}

/// ManiSkill's `Panda.is_grasping` default angle (degrees); PegInsertionSide's reward asks 20.
const GRASP_MAX_ANGLE: f64 = 85.0;
const PEG_GRASP_MAX_ANGLE: f64 = 20.0;
const GRASP_MIN_FORCE: f64 = 0.5;
/// PegInsertionSide's hole clearance (ManiSkill's `_clearance`).
const PEG_CLEARANCE: f64 = 0.003;
/// The Panda's full gripper opening, `qlimits[-1, 1] · 2` (StackCube's `gripper_width`).
const GRIPPER_WIDTH: f64 = 0.08;

#[derive(Debug, Clone)]
enum Kind {
    PickCube { cube: FreeBody },
    StackCube { a: FreeBody, b: FreeBody },
    PushCube { cube: FreeBody },
    Peg { peg: FreeBody, peg_geom: GeomId },
}

/// One state's ManiSkill 3.0.1 evaluation: its success flag, the task's grasp flag and the
/// dense reward with its named terms.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ManiskillInfo {
    pub success: bool,
    /// `is_grasped` (PickCube, `is_cubeA_grasped`, the peg's with 20°; false for PushCube).
    pub is_grasped: bool,
    pub dense: f64,
    /// The terms the dense reward was built from, in ManiSkill's order.
    pub terms: Vec<(&'static str, f64)>,
}

/// ManiSkill's rewards of one task on our scene.
#[derive(Debug, Clone)]
pub struct ManiskillReward {
    task: &'static str,
    kind: Kind,
}

fn flag(b: bool) -> f64 {
    f64::from(u8::from(b))
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    (Vector3::from(a) - Vector3::from(b)).norm()
}

impl ManiskillReward {
    /// The rewards of task `name` (a registered name) on a loaded scene of it.
    pub fn new(name: &str, model: &Model) -> Result<ManiskillReward, TaskError> {
        let free = |body: &str| FreeBody::resolve(model, body, &format!("{body}_joint"));
        let (task, kind) = match name {
            "PickCube-v1" => (
                "PickCube-v1",
                Kind::PickCube {
                    cube: free("cube")?,
                },
            ),
            "StackCube-v1" => (
                "StackCube-v1",
                Kind::StackCube {
                    a: free("cubeA")?,
                    b: free("cubeB")?,
                },
            ),
            "PushCube-v1" => (
                "PushCube-v1",
                Kind::PushCube {
                    cube: free("cube")?,
                },
            ),
            "PegInsertionSide-v1" => (
                "PegInsertionSide-v1",
                Kind::Peg {
                    peg: free("peg")?,
                    peg_geom: model.geom_id("peg")?,
                },
            ),
            _ => {
                return Err(TaskError::UnknownTask {
                    name: name.to_string(),
                    known: "PickCube-v1, StackCube-v1, PushCube-v1, PegInsertionSide-v1"
                        .to_string(),
                });
            }
        };
        Ok(ManiskillReward { task, kind })
    }

    pub fn task(&self) -> &'static str {
        self.task
    }

    /// The dense reward's maximum, its value on success.
    pub fn max_dense(&self) -> f64 {
        match self.kind {
            Kind::PickCube { .. } => 5.0,
            Kind::StackCube { .. } => 8.0,
            Kind::PushCube { .. } => 4.0,
            Kind::Peg { .. } => 10.0,
        }
    }

    /// The reward of the current state in `mode`.
    pub fn reward(&self, sim: &Sim, mode: RewardMode) -> f64 {
        self.reward_of(&self.evaluate(sim), mode)
    }

    /// ManiSkill 3.0.1's `evaluate` and `compute_dense_reward` on the current state.
    pub fn evaluate(&self, sim: &Sim) -> ManiskillInfo {
        self.evaluate_with_grasp(sim, None)
    }

    /// [`Self::evaluate`] with the grasp flag given (`Some`) instead of measured from our
    /// contact forces: for a flag from elsewhere (a recording, a perception module), and to
    /// tell a reward that differs only by the grasp test, which reads contact forces that a
    /// recorded state does not carry, from one that differs in the geometry. PushCube has
    /// no grasp term.
    pub fn evaluate_with_grasp(&self, sim: &Sim, grasp: Option<bool>) -> ManiskillInfo {
        let tcp: [f64; 3] = sim.tcp_pose().translation.vector.into();
        let grasped = |body: &FreeBody, max_angle: f64| {
            grasp.unwrap_or_else(|| {
                sim.finger_forces(body.body)
                    .is_grasping(GRASP_MIN_FORCE, max_angle)
            })
        };
        match &self.kind {
            Kind::PickCube { cube } => pick_cube(sim, cube, tcp, grasped(cube, GRASP_MAX_ANGLE)),
            Kind::StackCube { a, b } => stack_cube(sim, a, b, tcp, grasped(a, GRASP_MAX_ANGLE)),
            Kind::PushCube { cube } => push_cube(sim, cube, tcp),
            Kind::Peg { peg, peg_geom } => {
                peg_insertion(sim, peg, *peg_geom, tcp, grasped(peg, PEG_GRASP_MAX_ANGLE))
            }
        }
    }

    /// The reward of `info` in `mode`.
    pub fn reward_of(&self, info: &ManiskillInfo, mode: RewardMode) -> f64 {
        match mode {
            RewardMode::Sparse => flag(info.success),
            RewardMode::Dense => info.dense,
            RewardMode::NormalizedDense => info.dense / self.max_dense(),
        }
    }
}

/// `pick_cube.py`: reach 1 − tanh(5‖cube − tcp‖), + grasped, + place·grasped with place =
/// 1 − tanh(5‖goal − cube‖), + static·placed with static = 1 − tanh(5‖q̇_arm‖); 5 on
/// success (placed within 0.025 and every arm |q̇| ≤ 0.2).
fn pick_cube(sim: &Sim, cube: &FreeBody, tcp: [f64; 3], is_grasped: bool) -> ManiskillInfo {
    let (pos, _) = sim.free_body_pose(cube);
    let goal = sim.data().mocap_pos()[0];
    let qvel = sim.arm_qvel();
    let obj_to_goal = dist(goal, pos);
    let is_obj_placed = obj_to_goal <= 0.025;
    let is_robot_static = qvel.iter().all(|v| v.abs() <= 0.2);
    let success = is_obj_placed && is_robot_static;
    let reaching = 1.0 - (5.0 * dist(pos, tcp)).tanh();
    let place = 1.0 - (5.0 * obj_to_goal).tanh();
    let qvel_norm = qvel.iter().map(|v| v * v).sum::<f64>().sqrt();
    let static_reward = 1.0 - (5.0 * qvel_norm).tanh();
    let mut dense = reaching
        + flag(is_grasped)
        + place * flag(is_grasped)
        + static_reward * flag(is_obj_placed);
    if success {
        dense = 5.0;
    }
    ManiskillInfo {
        success,
        is_grasped,
        dense,
        terms: vec![
            ("reaching", reaching),
            ("is_grasped", flag(is_grasped)),
            ("place", place),
            ("static", static_reward),
            ("is_obj_placed", flag(is_obj_placed)),
        ],
    }
}

/// `stack_cube.py`: 2(1 − tanh(5‖tcp − A‖)); if A is grasped 4 + (1 − tanh(5‖A − (B +
/// 0.04 ẑ)‖)); if A is on B 6 + (ungrasp + static)/2 with ungrasp = finger sum / 0.08 (1
/// when not grasped) and static = 1 − tanh(10‖v‖ + ‖ω‖); 8 on success.
fn stack_cube(
    sim: &Sim,
    a: &FreeBody,
    b: &FreeBody,
    tcp: [f64; 3],
    is_grasped: bool,
) -> ManiskillInfo {
    let (pa, _) = sim.free_body_pose(a);
    let (pb, _) = sim.free_body_pose(b);
    let half: f64 = 0.02;
    let xy = (pa[0] - pb[0]).hypot(pa[1] - pb[1]);
    let xy_flag = xy <= (2.0 * half * half).sqrt() + 0.005;
    let z_flag = ((pa[2] - pb[2]) - 2.0 * half).abs() <= 0.005;
    let on_b = xy_flag && z_flag;
    let (v, w) = sim.free_body_velocity(a);
    let is_static = v.norm() <= 1e-2 && w.norm() <= 0.5;
    let success = on_b && is_static && !is_grasped;
    let reaching = 2.0 * (1.0 - (5.0 * dist(tcp, pa)).tanh());
    let goal = [pb[0], pb[1], pb[2] + 2.0 * half];
    let place = 1.0 - (5.0 * dist(goal, pa)).tanh();
    let fingers = sim.finger_qpos();
    let ungrasp = if is_grasped {
        (fingers[0] + fingers[1]) / GRIPPER_WIDTH
    } else {
        1.0
    };
    let static_reward = 1.0 - (v.norm() * 10.0 + w.norm()).tanh();
    let mut dense = reaching;
    if is_grasped {
        dense = 4.0 + place;
    }
    if on_b {
        dense = 6.0 + (ungrasp + static_reward) / 2.0;
    }
    if success {
        dense = 8.0;
    }
    ManiskillInfo {
        success,
        is_grasped,
        dense,
        terms: vec![
            ("reaching", reaching),
            ("place", place),
            ("ungrasp", ungrasp),
            ("static", static_reward),
            ("is_cubeA_grasped", flag(is_grasped)),
            ("is_cubeA_on_cubeB", flag(on_b)),
        ],
    }
}

/// `push_cube.py`: reach 1 − tanh(5‖cube − (0.025, 0, 0) − tcp‖); once within 0.01 of that
/// push pose, + place (1 − tanh(5‖cube − goal‖_xy)) and + place·(1 − tanh(5|z − 0.02|)); 4
/// on success (xy within 0.1 of the goal, z < 0.025).
fn push_cube(sim: &Sim, cube: &FreeBody, tcp: [f64; 3]) -> ManiskillInfo {
    let (pos, _) = sim.free_body_pose(cube);
    let goal = sim.data().mocap_pos()[0];
    let half = 0.02;
    let push = [pos[0] - half - 0.005, pos[1], pos[2]];
    let to_push = dist(push, tcp);
    let reaching = 1.0 - (5.0 * to_push).tanh();
    let reached = to_push < 0.01;
    let xy = (pos[0] - goal[0]).hypot(pos[1] - goal[1]);
    let place = 1.0 - (5.0 * xy).tanh();
    let z_reward = 1.0 - (5.0 * (pos[2] - half).abs()).tanh();
    let success = xy < 0.1 && pos[2] < half + 5e-3;
    let mut dense = reaching + place * flag(reached) + place * z_reward * flag(reached);
    if success {
        dense = 4.0;
    }
    ManiskillInfo {
        success,
        is_grasped: false,
        dense,
        terms: vec![
            ("reaching", reaching),
            ("reached", flag(reached)),
            ("place", place),
            ("z", z_reward),
        ],
    }
}

/// `peg_insertion_side.py`: reach 1 − tanh(4‖tcp − peg ∘ (−0.06, 0, 0)‖) plus grasped
/// (20°); plus 3(1 − tanh(0.5(d_head + d_peg) + 4.5 max(d_head, d_peg))) when grasped, with
/// the yz distances of head and centre from the goal line; plus 5(1 − tanh(5‖head in
/// hole‖)) when grasped and both yz distances are under 0.01; 10 on success (the head in
/// the hole frame at x ≥ −0.015, and |y|, |z| ≤ r + 0.003; 3.0.1 has no upper bound on x).
fn peg_insertion(
    sim: &Sim,
    peg: &FreeBody,
    peg_geom: GeomId,
    tcp: [f64; 3],
    is_grasped: bool,
) -> ManiskillInfo {
    let size = sim.model().geom_size()[peg_geom.index()];
    let (l, r) = (size[0], size[1]);
    let radius = r + PEG_CLEARANCE;
    let (pp, pq) = sim.free_body_pose(peg);
    let peg_pose = isometry(pp, pq);
    let data = sim.data();
    // Our mocap body is the hole's frame (ManiSkill's box ∘ hole offset).
    let hole: Isometry3<f64> = isometry(data.mocap_pos()[0], data.mocap_quat()[0]);
    let goal = hole * Translation3::new(-l, 0.0, 0.0);
    let head = peg_pose * Point3::new(l, 0.0, 0.0);
    let grip_target = peg_pose * Point3::new(-0.06, 0.0, 0.0);
    let reaching = 1.0 - (4.0 * (Vector3::from(tcp) - grip_target.coords).norm()).tanh();
    let head_in_goal = goal.inverse() * head;
    let peg_in_goal = goal.inverse() * Point3::from(peg_pose.translation.vector);
    let d_head = head_in_goal.y.hypot(head_in_goal.z);
    let d_peg = peg_in_goal.y.hypot(peg_in_goal.z);
    let pre_insertion = 3.0 * (1.0 - (0.5 * (d_head + d_peg) + 4.5 * d_head.max(d_peg)).tanh());
    let pre_inserted = d_head < 0.01 && d_peg < 0.01;
    let head_in_hole = hole.inverse() * head;
    let insertion = 5.0 * (1.0 - (5.0 * head_in_hole.coords.norm()).tanh());
    let success = -0.015 <= head_in_hole.x
        && head_in_hole.y.abs() <= radius
        && head_in_hole.z.abs() <= radius;
    let mut dense = reaching
        + flag(is_grasped)
        + pre_insertion * flag(is_grasped)
        + insertion * flag(is_grasped && pre_inserted);
    if success {
        dense = 10.0;
    }
    ManiskillInfo {
        success,
        is_grasped,
        dense,
        terms: vec![
            ("reaching", reaching),
            ("is_grasped", flag(is_grasped)),
            ("pre_insertion", pre_insertion),
            ("pre_inserted", flag(pre_inserted)),
            ("insertion", insertion),
        ],
    }
}
