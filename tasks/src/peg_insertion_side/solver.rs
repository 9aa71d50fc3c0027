//! PegInsertionSide's scripted solution: ManiSkill's waypoints (grasp, reach, descend, close,
//! align, pre-insert, three refinements, insert), planned by our own [`planner`] one segment
//! at a time from the state the previous one reached, and replayed in either controller:
//!
//! - `pd_joint_pos` (**joint8**): each step sends the planned joint targets and the gripper;
//! - `pd_ee_delta_pose` (**pose7**): each step converts the planned joint targets online to
//!   the TCP pose they reach (forward kinematics) and sends the delta from the measured TCP
//!   pose, the paper's "online joint→EE convert".
//!
//! Where ours departs from ManiSkill's script, and why:
//! - the grasp is the OBB grasp's (approach from above, closing across the peg, TCP x along
//!   the peg), L/2 + 0.01 towards the tail; of the two TCP yaws along the peg, the one nearer
//!   the current yaw whose grasp and insertion poses IK reaches;
//! - after closing, a 5 cm lift and a stand-off 5 cm before the pre-insert pose, so the peg
//!   leaves the table first and enters the line of the hole straight; the planner checks
//!   each transit against the box ([`planner::segment_penetration`]);
//! - the segments that end where the peg is measured (descend, align, refinements) hold
//!   their last target until the arm is still, so the next one is planned from rest;
//! - the insertion ends with the head at the hole frame's origin instead of 5 cm past the
//!   nominal pose, since success is two-sided in depth (±1.5 cm).
//!
//! [`planner`]: super::planner

use nalgebra::{Isometry3, Translation3, Vector3};

use super::planner::{self, BoxWithHole, Limits, Plan, Segment, TrajectoryError};
use crate::controller::{ControlMode, EE_POS_LIMIT, EE_ROT_LIMIT};
use crate::kinematics::{ARM_DOF, ArmChain, IkConfig, down_rotation, wrap_angle};
use crate::sim::Sim;
use crate::solver::{CLOSE, OPEN, Phase, Solver, reach_tilt};
use crate::state::{TaskState, isometry};
use crate::task::RobotVariant;

/// Height of the reach pose above the grasp (m).
const REACH_HEIGHT: f64 = 0.05;
/// The lift after closing (m).
const LIFT_HEIGHT: f64 = 0.05;
/// How far before the pre-insert pose, along the hole axis, the transit ends (m).
const STANDOFF: f64 = 0.05;
/// Where the insertion ends: the head's depth in the hole frame (m).
const INSERT_END: f64 = 0.0;
/// ManiSkill's pre-insert distance beyond the peg length (m).
const PRE_INSERT_GAP: f64 = 0.01;
/// Refinements of the pre-insert pose on the measured peg (ManiSkill's 3).
const REFINEMENTS: usize = 3;
/// Steps the gripper is closed for before the lift (ManiSkill's `close_gripper`: 6).
const CLOSE_STEPS: usize = 6;
/// A settling hold ends when every arm joint is slower than this (rad/s) ...
const STILL_QVEL: f64 = 0.02;
/// ... or after this many steps.
const MAX_SETTLE_STEPS: usize = 10;
/// Lowest grasp height of the TCP (m): below it the fingertips would press on the table.
const MIN_GRASP_HEIGHT: f64 = 0.017;

/// The `panda_wristcam` rest configuration's arm joints, a last IK seed for free-space moves.
fn rest() -> [f64; ARM_DOF] {
    let q = RobotVariant::PandaWristcam.rest_qpos();
    std::array::from_fn(|i| q[i])
}

/// Where the script is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Stage {
    Reach,
    Descend,
    Close,
    Lift,
    Transit,
    PreInsert,
    Refine(usize),
    Insert,
    Done,
}

impl Stage {
    fn phase(self) -> Phase {
        match self {
            Stage::Reach => Phase::Approach,
            Stage::Descend => Phase::Descend,
            Stage::Close => Phase::Grasp,
            Stage::Lift => Phase::Lift,
            Stage::Transit => Phase::Move,
            Stage::PreInsert | Stage::Refine(_) => Phase::Align,
            Stage::Insert => Phase::Insert,
            Stage::Done => Phase::Hold,
        }
    }

    /// Whether the stage moves through free space, where the path need not be straight.
    fn free_space(self) -> bool {
        matches!(self, Stage::Reach | Stage::Lift | Stage::Transit)
    }

    /// Whether the stage ends by holding until the arm is still.
    fn settles(self) -> bool {
        matches!(self, Stage::Descend | Stage::PreInsert | Stage::Refine(_))
    }
}

/// What the script knows of the episode once it has seen the first state.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Episode {
    grasp: Isometry3<f64>,
    peg_half: [f64; 3],
    hole: Isometry3<f64>,
    obstacle: BoxWithHole,
}

/// The PegInsertionSide solver (see the module docs).
#[derive(Debug, Clone)]
pub struct PegSolver {
    mode: ControlMode,
    chain: ArmChain,
    limits: Limits,
    stage: Stage,
    episode: Option<Episode>,
    plan: Plan,
    /// Next target of the current segment.
    cursor: usize,
    /// Steps held in the current stage after its motion (settling, or the gripper closing).
    held: usize,
    /// The joint targets last sent.
    command: Option<[f64; ARM_DOF]>,
    gripper: f64,
    /// The peg in the TCP frame, measured after the grasp.
    peg_in_tcp: Option<Isometry3<f64>>,
    /// The commanded pre-insert TCP pose, refined on the measured peg.
    pre_insert: Option<Isometry3<f64>>,
    failure: Option<TrajectoryError>,
    /// The deepest the planned transit takes the peg into the box or the table (m).
    transit_penetration: Option<f64>,
}

impl PegSolver {
    pub fn new(mode: ControlMode, sim: &Sim) -> PegSolver {
        PegSolver::with_limits(mode, sim.arm_chain(), Limits::default())
    }

    /// A solver for an arm chain and trajectory limits of one's choice.
    pub fn with_limits(mode: ControlMode, chain: ArmChain, limits: Limits) -> PegSolver {
        PegSolver {
            mode,
            chain,
            limits,
            stage: Stage::Reach,
            episode: None,
            plan: Plan::default(),
            cursor: 0,
            held: 0,
            command: None,
            gripper: OPEN,
            peg_in_tcp: None,
            pre_insert: None,
            failure: None,
            transit_penetration: None,
        }
    }

    /// The segments planned so far this episode.
    pub fn plan(&self) -> &Plan {
        &self.plan
    }

    /// Why the script stopped early, if it did.
    pub fn failure(&self) -> Option<&TrajectoryError> {
        self.failure.as_ref()
    }

    /// The deepest the planned transit takes the peg into the box or the table (m; ≤ 0 is
    /// clear), once it is planned.
    pub fn transit_penetration(&self) -> Option<f64> {
        self.transit_penetration
    }

    fn current_segment(&self) -> Option<&Segment> {
        self.plan.segments.last().map(|(_, s)| s)
    }

    /// Reads the episode from the first state: the grasp, the sizes and the hole.
    fn start(&self, state: &TaskState) -> Episode {
        let peg = state
            .object("peg")
            .expect("PegInsertionSide's state has the peg");
        let hole_obj = state
            .object("box_with_hole")
            .expect("PegInsertionSide's state has the box");
        let peg_pose = isometry(peg.pos, peg.quat);
        let hole = isometry(hole_obj.pos, hole_obj.quat);
        let [l, _, _] = peg.half_size;
        let axis = peg_pose.rotation * Vector3::x();
        let along = Vector3::new(axis.x, axis.y, 0.0).normalize();
        let centre = peg_pose.translation.vector - along * (0.5 * l + 0.01);
        let grasp_at = Vector3::new(centre.x, centre.y, peg.pos[2].max(MIN_GRASP_HEIGHT));
        let peg_yaw = along.y.atan2(along.x);
        // The two TCP yaws along the peg, the nearer the current yaw first.
        let mut yaws = [peg_yaw, peg_yaw + std::f64::consts::PI];
        yaws.sort_by(|a, b| {
            wrap_angle(a - state.tcp_yaw)
                .abs()
                .total_cmp(&wrap_angle(b - state.tcp_yaw).abs())
        });
        let ik = IkConfig::default();
        let goal_yaw_change = |yaw: f64| {
            let hole_axis = hole.rotation * Vector3::x();
            wrap_angle(hole_axis.y.atan2(hole_axis.x) - peg_yaw) + yaw
        };
        // Straight down if IK reaches the reach and grasp poses so, else tilted about the
        // closing axis with the fingertips leaning away from the base (far pegs; the cube
        // solvers' `reach_tilt`); the insertion pose must be reachable too.
        let reach_at = grasp_at + Vector3::new(0.0, 0.0, REACH_HEIGHT);
        let mut chosen = None;
        for yaw in yaws {
            let Some((_, rotation)) =
                reach_tilt(&self.chain, &state.arm_qpos, yaw, &[reach_at, grasp_at])
            else {
                continue;
            };
            let grasp = Isometry3::from_parts(Translation3::from(grasp_at), rotation);
            let insert_yaw = goal_yaw_change(yaw);
            let insert = Isometry3::from_parts(
                Translation3::from(hole.translation.vector),
                down_rotation(insert_yaw),
            );
            let q_grasp = self.chain.ik(&grasp, &state.arm_qpos, &ik);
            let reachable = q_grasp.is_some_and(|q| self.chain.ik(&insert, &q, &ik).is_some());
            if reachable {
                chosen = Some(grasp);
                break;
            }
        }
        let grasp = chosen.unwrap_or_else(|| {
            Isometry3::from_parts(Translation3::from(grasp_at), down_rotation(yaws[0]))
        });
        // The state gives the hole's frame, not the box's centre (the hole's offset in the
        // box is not observed), so the obstacle is the cube of half extent L around the hole
        // frame: the true box near the channel, which is where a transit can touch it.
        let obstacle = BoxWithHole {
            pose: hole,
            half_length: l,
            hole: hole_obj.half_size[1],
            hole_center: [0.0, 0.0],
        };
        Episode {
            grasp,
            peg_half: peg.half_size,
            hole,
            obstacle,
        }
    }

    /// Plans the motion of `stage` from `state`.
    fn plan_stage(&mut self, stage: Stage, state: &TaskState) -> Result<(), TrajectoryError> {
        let episode = self.episode.expect("planned after the start");
        let from = self.command.unwrap_or(state.arm_qpos);
        let l = episode.peg_half[0];
        let hole_axis = episode.hole.rotation * Vector3::x();
        let target = match stage {
            Stage::Reach => Some(Translation3::new(0.0, 0.0, REACH_HEIGHT) * episode.grasp),
            Stage::Descend => Some(episode.grasp),
            Stage::Lift => {
                let tcp = self.chain.fk(&state.arm_qpos);
                let peg = state.object("peg").expect("the peg");
                self.peg_in_tcp = Some(tcp.inverse() * isometry(peg.pos, peg.quat));
                Some(Translation3::new(0.0, 0.0, LIFT_HEIGHT) * self.chain.fk(&from))
            }
            Stage::Transit => {
                let peg_in_tcp = self.peg_in_tcp.expect("measured at the lift");
                let pre_peg = episode.hole * Translation3::new(-2.0 * l - PRE_INSERT_GAP, 0.0, 0.0);
                let pre = pre_peg * peg_in_tcp.inverse();
                self.pre_insert = Some(pre);
                // The stand-off, unless it is out of reach (a far box): then the pre-insert
                // pose itself.
                let standoff = Translation3::from(-STANDOFF * hole_axis) * pre;
                let ik = IkConfig {
                    max_iterations: 500,
                    ..IkConfig::default()
                };
                let reachable = [from, state.arm_qpos, rest()]
                    .iter()
                    .any(|seed| self.chain.ik(&standoff, seed, &ik).is_some());
                Some(if reachable { standoff } else { pre })
            }
            Stage::PreInsert => self.pre_insert,
            Stage::Refine(_) => {
                let peg = state.object("peg").expect("the peg");
                let desired = episode.hole * Translation3::new(-2.0 * l - PRE_INSERT_GAP, 0.0, 0.0);
                let correction = desired * isometry(peg.pos, peg.quat).inverse();
                let refined = correction * self.pre_insert.expect("set at the transit");
                self.pre_insert = Some(refined);
                Some(refined)
            }
            Stage::Insert => self
                .pre_insert
                .map(|pre| Translation3::from((l + PRE_INSERT_GAP + INSERT_END) * hole_axis) * pre),
            Stage::Close | Stage::Done => None,
        };
        if let Some(target) = target {
            let segment = match planner::plan_segment(&self.chain, &from, &target, self.limits) {
                Ok(segment) => segment,
                // A free-space move may leave the straight line; the moves that end at the
                // peg or in front of the hole may not.
                Err(_) if stage.free_space() => planner::plan_joint_segment(
                    &self.chain,
                    &from,
                    &target,
                    &[state.arm_qpos, rest()],
                    self.limits,
                )?,
                Err(e) => return Err(e),
            };
            if stage == Stage::Transit {
                let peg_in_tcp = self.peg_in_tcp.expect("measured at the lift");
                self.transit_penetration = Some(planner::segment_penetration(
                    &self.chain,
                    &segment,
                    &peg_in_tcp,
                    episode.peg_half,
                    &episode.obstacle,
                ));
            }
            self.plan.segments.push((stage.phase(), segment));
            self.cursor = 0;
        }
        self.held = 0;
        Ok(())
    }

    fn next_stage(stage: Stage) -> Stage {
        match stage {
            Stage::Reach => Stage::Descend,
            Stage::Descend => Stage::Close,
            Stage::Close => Stage::Lift,
            Stage::Lift => Stage::Transit,
            Stage::Transit => Stage::PreInsert,
            Stage::PreInsert => Stage::Refine(0),
            Stage::Refine(i) if i + 1 < REFINEMENTS => Stage::Refine(i + 1),
            Stage::Refine(_) => Stage::Insert,
            Stage::Insert | Stage::Done => Stage::Done,
        }
    }

    /// Whether the current stage is over at `state`.
    fn stage_over(&self, state: &TaskState) -> bool {
        match self.stage {
            Stage::Close => self.held >= CLOSE_STEPS,
            Stage::Done => false,
            stage => {
                let moving = self
                    .current_segment()
                    .is_some_and(|s| self.cursor < s.steps());
                if moving {
                    return false;
                }
                if !stage.settles() {
                    return true;
                }
                let still = state.arm_qvel.iter().all(|v| v.abs() < STILL_QVEL);
                still || self.held >= MAX_SETTLE_STEPS
            }
        }
    }

    /// The joint targets of this step.
    fn step_targets(&mut self, state: &TaskState) -> [f64; ARM_DOF] {
        if self.episode.is_none() {
            self.episode = Some(self.start(state));
            self.enter(Stage::Reach, state);
        }
        while self.stage != Stage::Done && self.stage_over(state) {
            let next = Self::next_stage(self.stage);
            self.enter(next, state);
        }
        self.gripper = match self.stage {
            Stage::Reach | Stage::Descend => OPEN,
            _ => CLOSE,
        };
        let moving = self
            .current_segment()
            .filter(|s| self.cursor < s.steps())
            .map(|s| s.targets[self.cursor]);
        let q = match moving {
            Some(q) => {
                self.cursor += 1;
                q
            }
            None => {
                self.held += 1;
                self.command.unwrap_or(state.arm_qpos)
            }
        };
        self.command = Some(q);
        q
    }

    fn enter(&mut self, stage: Stage, state: &TaskState) {
        self.stage = stage;
        if let Err(e) = self.plan_stage(stage, state) {
            self.fail(e);
        }
    }

    fn fail(&mut self, error: TrajectoryError) {
        self.failure = Some(error);
        self.stage = Stage::Done;
    }
}

impl Solver for PegSolver {
    fn fork(&self) -> Option<Box<dyn Solver>> {
        Some(Box::new(self.clone()))
    }

    fn reset(&mut self) {
        *self = PegSolver::with_limits(self.mode, self.chain.clone(), self.limits);
    }

    fn act(&mut self, state: &TaskState) -> Vec<f64> {
        let q = self.step_targets(state);
        match self.mode {
            ControlMode::PdJointPos => {
                let mut out = q.to_vec();
                out.push(self.gripper);
                out
            }
            ControlMode::PdEeDeltaPose => {
                // Online joint→EE conversion: the planned configuration's TCP pose, as a
                // delta from the measured one.
                // The controller reads both in the robot root frame's axes.
                let target = self.chain.fk(&q);
                let now = self.chain.fk(&state.arm_qpos);
                let root = self.chain.base.rotation.inverse();
                let dp = root * (target.translation.vector - now.translation.vector) / EE_POS_LIMIT;
                let dr =
                    root * (target.rotation * now.rotation.inverse()).scaled_axis() / EE_ROT_LIMIT;
                vec![dp.x, dp.y, dp.z, dr.x, dr.y, dr.z, self.gripper]
            }
            ControlMode::PdJointDeltaPos => {
                let mut out: Vec<f64> = (0..ARM_DOF)
                    .map(|i| {
                        ((q[i] - state.arm_qpos[i]) / crate::controller::JOINT_DELTA_LIMIT)
                            .clamp(-1.0, 1.0)
                    })
                    .collect();
                out.push(self.gripper);
                out
            }
        }
    }

    fn phase(&self) -> Phase {
        self.stage.phase()
    }

    fn mode(&self) -> ControlMode {
        self.mode
    }
}
