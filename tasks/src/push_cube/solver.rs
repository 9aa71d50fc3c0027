//! Scripted PushCube: close the gripper, move above a point behind the cube on its line to
//! the goal (the −x side), descend to push height, push along that line (re-aimed every
//! step) until the cube's centre is 5 cm short of the goal centre, then hold; if the cube slips off the fingertips, lift, go behind it again and
//! resume. Success needs the cube within 0.1 m of the goal (xy) and still on the table.

use nalgebra::{UnitQuaternion, Vector3};

use crate::controller::ControlMode;
use crate::kinematics::down_rotation;
use crate::sim::Sim;
use crate::solver::{CLOSE, Mover, Phase, Solver, distance};
use crate::state::TaskState;

const CUBE_HALF: f64 = 0.02;
/// Half-depth of the closed fingertips along the push direction, pitch included (m).
const TIP_HALF_DEPTH: f64 = 0.012;
/// TCP height while pushing: fingertips from 1 cm to 3 cm above the table.
const PUSH_HEIGHT: f64 = 0.02;
/// TCP height when moving over the cube (tips clear its top face).
const SAFE_HEIGHT: f64 = 0.07;
/// Gap behind the cube before the push starts (m).
const PRE_PUSH_GAP: f64 = 0.02;
/// Largest TCP step while pushing (m per control step).
const PUSH_STEP: f64 = 0.05;
/// Where the push stops: the cube centre this far short of the goal centre along x (m),
/// well inside the 0.1 m success radius. Pushing all the way would take the TCP to
/// x ≈ 0.27, at the edge of the Panda's reach with the hand pointing down (ManiSkill's
/// solution stops the TCP at goal − 0.12 for the same reason).
const PUSH_SHORTFALL: f64 = 0.05;
/// Forward pitch of the hand while pushing (rad, about world y; negative tips the fingers
/// toward +x). With the hand vertical the TCP reaches x ≈ 0.185 at table height; pitched by
/// 20° it reaches x ≈ 0.24, which the far cubes need.
const PUSH_PITCH: f64 = -0.35;

/// The PushCube state machine.
#[derive(Debug, Clone)]
pub struct PushCubeSolver {
    mover: Mover,
    phase: Phase,
    phase_steps: usize,
}

impl PushCubeSolver {
    pub fn new(mode: ControlMode, sim: &Sim) -> PushCubeSolver {
        PushCubeSolver {
            mover: Mover::new(mode, sim.arm_chain()),
            phase: Phase::Grasp,
            phase_steps: 0,
        }
    }

    fn enter(&mut self, phase: Phase) {
        self.phase = phase;
        self.phase_steps = 0;
    }
}

impl Solver for PushCubeSolver {
    fn fork(&self) -> Option<Box<dyn Solver>> {
        Some(Box::new(self.clone()))
    }

    fn reset(&mut self) {
        self.enter(Phase::Grasp);
    }

    fn phase(&self) -> Phase {
        self.phase
    }

    fn mode(&self) -> ControlMode {
        self.mover.mode()
    }

    fn act(&mut self, state: &TaskState) -> Vec<f64> {
        // Keep the rest yaw, so the fingertips' flat faces point along world ±x, and pitch the
        // hand forward for reach.
        let rot =
            UnitQuaternion::from_axis_angle(&Vector3::y_axis(), PUSH_PITCH) * down_rotation(0.0);
        let Some(cube) = state.object("cube") else {
            return self.mover.action_to_pose(
                state,
                Vector3::from(state.tcp_pos),
                rot,
                CLOSE,
                None,
            );
        };
        let cube_pos = Vector3::from(cube.pos);
        let goal = Vector3::from(state.goal.unwrap_or(cube.pos));
        let contact_offset = CUBE_HALF + TIP_HALF_DEPTH;
        // Push along the line from the cube to the goal (+x at the start of an episode).
        let to_goal = (goal - cube_pos).xy();
        let remaining = to_goal.norm();
        let dir = if remaining > 1e-6 {
            to_goal / remaining
        } else {
            nalgebra::Vector2::x()
        };
        let along =
            |d: f64| Vector3::new(cube_pos.x - dir.x * d, cube_pos.y - dir.y * d, PUSH_HEIGHT);
        let pre_push = along(contact_offset + PRE_PUSH_GAP);
        let tcp = Vector3::from(state.tcp_pos);
        self.phase_steps += 1;
        loop {
            let (target, cap) = match self.phase {
                // The gripper closes while the arm already heads over the pre-push point.
                Phase::Grasp | Phase::Approach => {
                    let target = Vector3::new(pre_push.x, pre_push.y, SAFE_HEIGHT);
                    if self.phase == Phase::Grasp && self.phase_steps > 3 {
                        self.enter(Phase::Approach);
                        continue;
                    }
                    if self.phase == Phase::Approach && (tcp.xy() - target.xy()).norm() < 0.01 {
                        self.enter(Phase::Descend);
                        continue;
                    }
                    (target, None)
                }
                Phase::Descend => {
                    if distance(state.tcp_pos, pre_push) < 0.006 || self.phase_steps > 15 {
                        self.enter(Phase::Push);
                        continue;
                    }
                    (pre_push, None)
                }
                Phase::Push => {
                    // Aim just behind the cube's current centre on its line to the goal: an
                    // off-centre push turns the cube and walks it off the fingertips.
                    let rel = (cube_pos - tcp).xy();
                    let lateral = rel.x * dir.y - rel.y * dir.x;
                    let lost = lateral.abs() > 0.02 || rel.dot(&dir) < contact_offset - 0.01;
                    if remaining <= PUSH_SHORTFALL + 0.003 {
                        self.enter(Phase::Hold);
                        continue;
                    }
                    if lost {
                        self.enter(Phase::Retreat);
                        continue;
                    }
                    let ahead = (remaining - PUSH_SHORTFALL).min(PUSH_STEP);
                    (along(contact_offset - ahead), Some(PUSH_STEP))
                }
                Phase::Retreat => {
                    // Lost the cube: straight up, then approach again from behind it.
                    if tcp.z >= SAFE_HEIGHT - 0.01 {
                        self.enter(Phase::Approach);
                        continue;
                    }
                    (Vector3::new(tcp.x, tcp.y, SAFE_HEIGHT), None)
                }
                _ => (Vector3::new(tcp.x, tcp.y, PUSH_HEIGHT), None),
            };
            return self.mover.action_to_pose(state, target, rot, CLOSE, cap);
        }
    }
}
