//! Scripted finite-state solvers, one per task, that act on the task state `z` only and emit
//! actions in any of the controllers' action spaces.
//!
//! Every solver drives the TCP (pointing straight down, with a chosen yaw) toward a phase's
//! target pose through a [`Mover`]: a proportional step toward the target, capped per
//! control step, which is then expressed as a `pd_ee_delta_pose` action, or converted by IK
//! into `pd_joint_delta_pos` / `pd_joint_pos`. Phase changes depend on the state alone, so a
//! solver behaves the same whatever the mode, and it is deterministic.
//!
//! The solvers do not plan around obstacles; the tasks need only straight moves above the
//! table.

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};

use crate::controller::{ControlMode, EE_POS_LIMIT, EE_ROT_LIMIT, JOINT_DELTA_LIMIT};
use crate::kinematics::{ARM_DOF, ArmChain, IkConfig, down_rotation, wrap_angle};
use crate::state::TaskState;

/// The phase a solver is in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Phase {
    /// Move above the object (or behind it, for pushing) with the gripper ready.
    Approach,
    /// Go down to the grasp (or push) height.
    Descend,
    /// Close the gripper and wait for the fingers to settle.
    Grasp,
    /// Raise the held object.
    Lift,
    /// Carry the object over its destination.
    Move,
    /// Lower the held object onto its support.
    Place,
    /// Push the object along the table.
    Push,
    /// Line the held object up in front of its destination (and correct what slipped).
    Align,
    /// Slide the held object into its destination.
    Insert,
    /// Open the gripper.
    Release,
    /// Move the open gripper away.
    Retreat,
    /// Keep still at the end.
    Hold,
}

impl Phase {
    /// Lower-case name, for logs and tables.
    pub fn name(self) -> &'static str {
        match self {
            Phase::Approach => "approach",
            Phase::Descend => "descend",
            Phase::Grasp => "grasp",
            Phase::Lift => "lift",
            Phase::Move => "move",
            Phase::Place => "place",
            Phase::Push => "push",
            Phase::Align => "align",
            Phase::Insert => "insert",
            Phase::Release => "release",
            Phase::Retreat => "retreat",
            Phase::Hold => "hold",
        }
    }
}

/// A scripted controller for one task.
pub trait Solver: Send + std::fmt::Debug {
    /// Forgets the episode (back to the first phase).
    fn reset(&mut self);
    /// The action for this control step, in [`Solver::mode`]'s action space.
    fn act(&mut self, state: &TaskState) -> Vec<f64>;
    /// The current phase.
    fn phase(&self) -> Phase;
    /// The action space the solver emits.
    fn mode(&self) -> ControlMode;
    /// A copy in the same phase, which acts as this one would from here on: for rolling the
    /// controller forward on another simulation (`eval::ceiling`'s bounded search) without
    /// moving this one. `None` for a solver that cannot be copied (a learned policy behind
    /// a foreign runtime).
    fn fork(&self) -> Option<Box<dyn Solver>> {
        None
    }
}

/// Gripper command for "open".
pub const OPEN: f64 = 1.0;
/// Gripper command for "closed".
pub const CLOSE: f64 = -1.0;

/// Turns a desired TCP pose into an action of one control mode.
#[derive(Debug, Clone)]
pub struct Mover {
    mode: ControlMode,
    chain: ArmChain,
    ik: IkConfig,
    /// Fraction of the remaining position error commanded per step.
    pub gain: f64,
    /// Cap on the commanded translation per step (m), at most 0.1.
    pub max_step: f64,
    /// Fraction of the remaining rotation error commanded per step.
    pub rot_gain: f64,
    /// Largest joint change a step may ask for (rad); just under the PD saturation.
    pub max_joint_step: f64,
}

impl Mover {
    pub fn new(mode: ControlMode, chain: ArmChain) -> Mover {
        Mover {
            mode,
            chain,
            ik: IkConfig::default(),
            gain: 1.5,
            max_step: EE_POS_LIMIT,
            rot_gain: 1.5,
            max_joint_step: 0.09,
        }
    }

    pub fn mode(&self) -> ControlMode {
        self.mode
    }

    /// The arm kinematics the mover plans with.
    pub fn chain(&self) -> &ArmChain {
        &self.chain
    }

    /// The action that moves the TCP toward `target` with a downward orientation of `yaw`
    /// (see [`down_rotation`]), with gripper command `gripper` in [−1, 1]. `max_step`
    /// overrides the per-step translation cap for this call.
    pub fn action(
        &self,
        state: &TaskState,
        target: Vector3<f64>,
        yaw: f64,
        gripper: f64,
        max_step: Option<f64>,
    ) -> Vec<f64> {
        self.action_to_pose(state, target, down_rotation(yaw), gripper, max_step)
    }

    /// As [`Mover::action`], toward an arbitrary TCP orientation.
    pub fn action_to_pose(
        &self,
        state: &TaskState,
        target: Vector3<f64>,
        target_rot: UnitQuaternion<f64>,
        gripper: f64,
        max_step: Option<f64>,
    ) -> Vec<f64> {
        let cap = max_step.unwrap_or(self.max_step).min(EE_POS_LIMIT);
        let cur_pos = Vector3::from(state.tcp_pos);
        let q = state.tcp_quat;
        let cur_rot = UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3]));
        let mut dp = (target - cur_pos) * self.gain;
        // Per-axis cap, as the controller clips each axis.
        let largest = dp.amax();
        if largest > cap {
            dp *= cap / largest;
        }
        let mut dr = (target_rot * cur_rot.inverse()).scaled_axis() * self.rot_gain;
        if dr.norm() > EE_ROT_LIMIT {
            dr *= EE_ROT_LIMIT / dr.norm();
        }
        // The PD drives saturate at 100 N·m, i.e. at a 0.1 rad error: a step that asks one
        // joint for more than that moves the joints out of proportion and the TCP off its line.
        // So the step is shrunk until no joint is asked for more than `max_joint_step`.
        // Near the edge of the workspace the full step may be out of reach while the target
        // (reached with a different orientation) is not: then translate less and keep turning.
        let q0 = state.arm_qpos;
        let mut solved = None;
        for fraction in [1.0, 0.5, 0.25, 0.1, 0.0] {
            let waypoint = Isometry3::from_parts(
                Translation3::from(cur_pos + dp * fraction),
                UnitQuaternion::from_scaled_axis(dr) * cur_rot,
            );
            if let Some(q_wp) = self.chain.ik(&waypoint, &q0, &self.ik) {
                solved = Some((q_wp, fraction));
                break;
            }
        }
        let (dq, scale) = match solved {
            Some((q_wp, fraction)) => {
                dp *= fraction;
                let dq: [f64; ARM_DOF] = std::array::from_fn(|i| q_wp[i] - q0[i]);
                let largest = dq.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
                (
                    dq,
                    if largest > self.max_joint_step {
                        self.max_joint_step / largest
                    } else {
                        1.0
                    },
                )
            }
            None => ([0.0; ARM_DOF], 0.0),
        };
        match self.mode {
            ControlMode::PdEeDeltaPose => {
                let p = dp * scale / EE_POS_LIMIT;
                let r = dr * scale / EE_ROT_LIMIT;
                vec![p.x, p.y, p.z, r.x, r.y, r.z, gripper]
            }
            ControlMode::PdJointDeltaPos => {
                let mut out: Vec<f64> = dq
                    .iter()
                    .map(|d| (d * scale / JOINT_DELTA_LIMIT).clamp(-1.0, 1.0))
                    .collect();
                out.push(gripper);
                out
            }
            ControlMode::PdJointPos => {
                let mut out: Vec<f64> = (0..ARM_DOF).map(|i| q0[i] + dq[i] * scale).collect();
                out.push(gripper);
                out
            }
        }
    }
}

/// The downward grasp yaw for a box with yaw `object_yaw` (square in plan view, so any
/// quarter turn works) nearest the TCP's current yaw `tcp_yaw`.
pub fn grasp_yaw(object_yaw: f64, tcp_yaw: f64) -> f64 {
    let quarter = std::f64::consts::FRAC_PI_2;
    let k = (wrap_angle(tcp_yaw - object_yaw) / quarter).round();
    tcp_yaw + wrap_angle(object_yaw + k * quarter - tcp_yaw)
}

/// Neighbour half-diagonal (2.8 cm) plus finger half-width plus margin (m).
const FINGER_CLEARANCE: f64 = 0.045;

/// The quarter-turn grasp yaws of a square-footprint object within ±135° of the TCP's yaw,
/// nearest first, each with the clearance between its open fingers (±5 cm along the closing
/// axis, the TCP y axis) and the nearest neighbouring object centre.
pub fn grasp_yaw_candidates(
    object: [f64; 3],
    object_yaw: f64,
    tcp_yaw: f64,
    neighbours: &[[f64; 3]],
) -> Vec<(f64, f64)> {
    const FINGER_REACH: f64 = 0.05;
    let quarter = std::f64::consts::FRAC_PI_2;
    let nearest = grasp_yaw(object_yaw, tcp_yaw);
    let mut candidates: Vec<f64> = (-2..=2)
        .map(|k| nearest + f64::from(k) * quarter)
        .filter(|y| (y - tcp_yaw).abs() <= 2.4)
        .collect();
    candidates.sort_by(|a, b| (a - tcp_yaw).abs().total_cmp(&(b - tcp_yaw).abs()));
    candidates
        .into_iter()
        .map(|yaw| {
            let (s, c) = yaw.sin_cos();
            let mut worst = f64::INFINITY;
            for side in [-1.0, 1.0] {
                let fx = object[0] + side * FINGER_REACH * s;
                let fy = object[1] - side * FINGER_REACH * c;
                for n in neighbours {
                    worst = worst.min((n[0] - fx).hypot(n[1] - fy));
                }
            }
            (yaw, worst)
        })
        .collect()
}

/// Tilts that [`reach_rotation`] tries, smallest first (rad).
const REACH_TILTS: [f64; 6] = [0.0, 0.15, 0.3, 0.45, 0.6, 0.75];

/// The smallest tilt (index into the tried tilts, and the orientation) with which IK reaches
/// every point of `points` with downward yaw `yaw`: straight down if possible, else tilted
/// about the TCP y axis (the closing axis stays level) so that the fingertips lean away from
/// the robot base. Far objects are out of reach of a vertical hand (about 0.8 m from the
/// base at table height); a tilt of 20° gains about 5 cm.
pub fn reach_tilt(
    chain: &ArmChain,
    q_seed: &[f64; ARM_DOF],
    yaw: f64,
    points: &[Vector3<f64>],
) -> Option<(usize, UnitQuaternion<f64>)> {
    let ik = IkConfig::default();
    let base = chain.base.translation.vector;
    let down = down_rotation(yaw);
    let x_axis = down * Vector3::x();
    let outward = points.first().map_or(1.0, |p| {
        if x_axis.xy().dot(&(p - base).xy()) >= 0.0 {
            1.0
        } else {
            -1.0
        }
    });
    REACH_TILTS.iter().enumerate().find_map(|(i, &tilt)| {
        let rot = down * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), outward * tilt);
        let mut q = *q_seed;
        let reachable = points.iter().all(|p| {
            match chain.ik(&Isometry3::from_parts(Translation3::from(*p), rot), &q, &ik) {
                Some(sol) => {
                    q = sol;
                    true
                }
                None => false,
            }
        });
        reachable.then_some((i, rot))
    })
}

/// [`reach_tilt`]'s orientation, or straight down if nothing reaches.
pub fn reach_rotation(
    chain: &ArmChain,
    q_seed: &[f64; ARM_DOF],
    yaw: f64,
    points: &[Vector3<f64>],
) -> UnitQuaternion<f64> {
    reach_tilt(chain, q_seed, yaw, points).map_or_else(|| down_rotation(yaw), |(_, rot)| rot)
}

/// Angle (rad) between the TCP's orientation and `target`.
pub fn rotation_error(state: &TaskState, target: &UnitQuaternion<f64>) -> f64 {
    let q = state.tcp_quat;
    UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3])).angle_to(target)
}

/// A grasp orientation chosen for one object position, kept while the object stays put.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GraspPlan {
    /// Where the object was when the plan was made.
    pub object: Vector3<f64>,
    pub yaw: f64,
    pub rotation: UnitQuaternion<f64>,
}

impl GraspPlan {
    /// Plans a top grasp of a 4 cm box at `object` with yaw `object_yaw`, approached from
    /// `approach_height` above, avoiding `neighbours`.
    pub fn new(
        chain: &ArmChain,
        state: &TaskState,
        object: Vector3<f64>,
        object_yaw: f64,
        approach_height: f64,
        neighbours: &[[f64; 3]],
    ) -> GraspPlan {
        // Prefer, in order: fingers clear of neighbours, the least tilt, the least turning.
        let above = object + Vector3::new(0.0, 0.0, approach_height);
        let candidates = grasp_yaw_candidates(object.into(), object_yaw, state.tcp_yaw, neighbours);
        // Key: (fingers blocked, tilt index, turning rank); smaller is better.
        type Choice = ((bool, usize, usize), f64, UnitQuaternion<f64>);
        let mut best: Option<Choice> = None;
        for (rank, &(yaw, clearance)) in candidates.iter().enumerate() {
            let blocked = clearance <= FINGER_CLEARANCE;
            let (tilt, rotation) = reach_tilt(chain, &state.arm_qpos, yaw, &[above, object])
                .unwrap_or((REACH_TILTS.len(), down_rotation(yaw)));
            let key = (blocked, tilt, rank);
            if best.as_ref().is_none_or(|(k, _, _)| key < *k) {
                best = Some((key, yaw, rotation));
            }
            if key == (false, 0, rank) {
                break;
            }
        }
        let (_, yaw, rotation) =
            best.unwrap_or(((true, 0, 0), state.tcp_yaw, down_rotation(state.tcp_yaw)));
        GraspPlan {
            object,
            yaw,
            rotation,
        }
    }

    /// Whether the object has moved enough since planning to plan again.
    pub fn is_stale(&self, object: Vector3<f64>) -> bool {
        (object - self.object).norm() > 0.01
    }
}

/// The position of the TCP's error to a target, for phase tests.
pub fn distance(a: [f64; 3], b: Vector3<f64>) -> f64 {
    (Vector3::from(a) - b).norm()
}
