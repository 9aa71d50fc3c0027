//! Scripted StackCube: grasp cube A from above, lift it, carry it over cube B, lower it until
//! it rests on B, open the gripper and move the hand up. Success needs A on B, A static and
//! A no longer grasped.

use nalgebra::{UnitQuaternion, Vector3};

use crate::controller::ControlMode;
use crate::sim::Sim;
use crate::solver::{
    CLOSE, GraspPlan, Mover, OPEN, Phase, Solver, distance, reach_rotation, rotation_error,
};
use crate::state::TaskState;

const APPROACH_HEIGHT: f64 = 0.05;
/// Height of A's bottom above B's top face while carrying (m).
const CARRY_CLEARANCE: f64 = 0.03;
/// Cube edge (m).
const CUBE_SIZE: f64 = 0.04;
const CLOSE_STEPS: usize = 4;
const OPEN_STEPS: usize = 3;

/// The StackCube state machine.
#[derive(Debug, Clone)]
pub struct StackCubeSolver {
    mover: Mover,
    phase: Phase,
    phase_steps: usize,
    grasp: Option<GraspPlan>,
    carry_rot: Option<UnitQuaternion<f64>>,
    release_tcp: Option<Vector3<f64>>,
}

impl StackCubeSolver {
    pub fn new(mode: ControlMode, sim: &Sim) -> StackCubeSolver {
        StackCubeSolver {
            mover: Mover::new(mode, sim.arm_chain()),
            phase: Phase::Approach,
            phase_steps: 0,
            grasp: None,
            carry_rot: None,
            release_tcp: None,
        }
    }

    fn enter(&mut self, phase: Phase) {
        self.phase = phase;
        self.phase_steps = 0;
    }
}

impl Solver for StackCubeSolver {
    fn fork(&self) -> Option<Box<dyn Solver>> {
        Some(Box::new(self.clone()))
    }

    fn reset(&mut self) {
        self.enter(Phase::Approach);
        self.grasp = None;
        self.carry_rot = None;
        self.release_tcp = None;
    }

    fn phase(&self) -> Phase {
        self.phase
    }

    fn mode(&self) -> ControlMode {
        self.mover.mode()
    }

    fn act(&mut self, state: &TaskState) -> Vec<f64> {
        let (Some(a), Some(b)) = (state.object("cubeA"), state.object("cubeB")) else {
            return self.mover.action(
                state,
                Vector3::from(state.tcp_pos),
                state.tcp_yaw,
                OPEN,
                None,
            );
        };
        let a_pos = Vector3::from(a.pos);
        let b_pos = Vector3::from(b.pos);
        let tcp = Vector3::from(state.tcp_pos);
        let replan = match &self.grasp {
            None => true,
            Some(plan) => self.phase == Phase::Approach && plan.is_stale(a_pos),
        };
        if replan {
            self.grasp = Some(GraspPlan::new(
                self.mover.chain(),
                state,
                a_pos,
                a.yaw,
                APPROACH_HEIGHT,
                &[b.pos],
            ));
        }
        let grasp_rot = self
            .grasp
            .map_or_else(UnitQuaternion::identity, |g| g.rotation);
        // Where the TCP must be to put A's centre at `a_target`, given the current grasp offset.
        let carry = |a_target: Vector3<f64>| a_target + (tcp - a_pos);
        let hover = b_pos + Vector3::new(0.0, 0.0, CUBE_SIZE + CARRY_CLEARANCE);
        let on_b = b_pos + Vector3::new(0.0, 0.0, CUBE_SIZE);
        self.phase_steps += 1;
        loop {
            let rot = match self.phase {
                Phase::Approach | Phase::Descend | Phase::Grasp => grasp_rot,
                _ => self.carry_rot.unwrap_or(grasp_rot),
            };
            let (target, gripper, cap) = match self.phase {
                Phase::Approach => {
                    let target = a_pos + Vector3::new(0.0, 0.0, APPROACH_HEIGHT);
                    if distance(state.tcp_pos, target) < 0.015
                        && rotation_error(state, &grasp_rot) < 0.2
                    {
                        self.enter(Phase::Descend);
                        continue;
                    }
                    (target, OPEN, None)
                }
                Phase::Descend => {
                    let aligned = rotation_error(state, &grasp_rot) < 0.05;
                    if (distance(state.tcp_pos, a_pos) < 0.007 && aligned) || self.phase_steps > 20
                    {
                        self.enter(Phase::Grasp);
                        continue;
                    }
                    (a_pos, OPEN, None)
                }
                Phase::Grasp => {
                    if self.phase_steps > CLOSE_STEPS {
                        // Plan the carry orientation once, from the grasp: straight down if B
                        // can be reached so, else tilted as little as needed.
                        let offset = tcp - a_pos;
                        let yaw = self.grasp.map_or(state.tcp_yaw, |g| g.yaw);
                        let rot = reach_rotation(
                            self.mover.chain(),
                            &state.arm_qpos,
                            yaw,
                            &[hover + offset, on_b + offset],
                        );
                        // Keep the grasp orientation if it is already tilted for A.
                        self.carry_rot = Some(
                            if rot.angle_to(&crate::kinematics::down_rotation(yaw)) < 1e-9 {
                                grasp_rot
                            } else {
                                rot
                            },
                        );
                        self.enter(Phase::Lift);
                        continue;
                    }
                    (a_pos, CLOSE, None)
                }
                Phase::Lift => {
                    let lift_z = hover.z;
                    // Clear of B's top by 1.5 cm is enough to start moving over.
                    if a_pos.z >= lift_z - CARRY_CLEARANCE + 0.015 {
                        self.enter(Phase::Move);
                        continue;
                    }
                    (carry(Vector3::new(a_pos.x, a_pos.y, lift_z)), CLOSE, None)
                }
                Phase::Move => {
                    let xy_err = (a_pos.xy() - b_pos.xy()).norm();
                    // Place corrects the remaining xy error on the way down.
                    if xy_err < 0.008 && (a_pos.z - hover.z).abs() < 0.015 {
                        self.enter(Phase::Place);
                        continue;
                    }
                    (carry(hover), CLOSE, None)
                }
                Phase::Place => {
                    let resting =
                        (a_pos.z - on_b.z).abs() < 0.003 && (a_pos.xy() - b_pos.xy()).norm() < 0.01;
                    if resting || self.phase_steps > 12 {
                        self.enter(Phase::Release);
                        continue;
                    }
                    (carry(on_b), CLOSE, Some(0.03))
                }
                Phase::Release => {
                    let hold = *self.release_tcp.get_or_insert(tcp);
                    if self.phase_steps > OPEN_STEPS {
                        self.enter(Phase::Retreat);
                        continue;
                    }
                    (hold, OPEN, None)
                }
                Phase::Retreat | Phase::Hold => {
                    let hold = self.release_tcp.unwrap_or(tcp);
                    (hold + Vector3::new(0.0, 0.0, 0.05), OPEN, Some(0.03))
                }
                _ => (tcp, OPEN, None),
            };
            return self.mover.action_to_pose(state, target, rot, gripper, cap);
        }
    }
}
