//! Scripted PickCube: approach 5 cm above the cube with the grasp yaw, descend to its centre,
//! close, lift, carry the cube's centre to the goal and hold still there (success needs the
//! arm static, max |qvel| ≤ 0.2 rad/s).

use nalgebra::{UnitQuaternion, Vector3};

use crate::controller::ControlMode;
use crate::sim::Sim;
use crate::solver::{CLOSE, GraspPlan, Mover, OPEN, Phase, Solver, distance, rotation_error};
use crate::state::TaskState;

/// Height above the cube centre of the approach pose (ManiSkill's grasp ∘ (0, 0, −0.05)).
const APPROACH_HEIGHT: f64 = 0.05;
/// Lowest TCP height while carrying, so the cube clears the table.
const LIFT_HEIGHT: f64 = 0.06;
/// Control steps the gripper is given to close.
const CLOSE_STEPS: usize = 4;

/// The phase read from the state alone (a learned controller's phase input): the FSM's own
/// transition tests, without its step counters.
///
/// - The cube counts as held when the fingers are closed past the open width and the TCP is
///   within 2 cm of the cube's centre.
/// - Held: below the lift height it is [`Phase::Grasp`] while the fingers are still wider
///   than the cube (closing) and [`Phase::Lift`] after; at or above it, [`Phase::Hold`]
///   once the cube is within 5 mm of the goal, else [`Phase::Move`].
/// - Not held: [`Phase::Grasp`] within 7 mm of the cube's centre (where the FSM closes),
///   [`Phase::Descend`] within 1.5 cm of the cube's vertical and below the approach pose's
///   height plus 1.5 cm, else [`Phase::Approach`].
///
/// It ignores the FSM's orientation tests and its 20-step descend timeout, so it can
/// disagree with the FSM near a transition; `eval/tests/bc.rs` measures how often.
pub fn phase_rule(state: &TaskState) -> Phase {
    let Some(cube) = state.object("cube") else {
        return Phase::Approach;
    };
    let cube_pos = Vector3::from(cube.pos);
    let tcp = Vector3::from(state.tcp_pos);
    let opening = state.gripper_opening();
    let held = opening < HELD_OPENING && (tcp - cube_pos).norm() < HELD_DISTANCE;
    if held {
        if tcp.z < LIFT_HEIGHT - 0.01 {
            return if opening > 2.0 * cube.half_size[0] + CLOSING_MARGIN {
                Phase::Grasp
            } else {
                Phase::Lift
            };
        }
        let goal = state.goal.map_or(cube_pos, Vector3::from);
        return if (cube_pos - goal).norm() < 0.005 {
            Phase::Hold
        } else {
            Phase::Move
        };
    }
    if (tcp - cube_pos).norm() < 0.007 {
        return Phase::Grasp;
    }
    let horizontal = ((tcp.x - cube_pos.x).powi(2) + (tcp.y - cube_pos.y).powi(2)).sqrt();
    if horizontal < 0.015 && tcp.z < cube_pos.z + APPROACH_HEIGHT + 0.015 {
        Phase::Descend
    } else {
        Phase::Approach
    }
}

/// Finger opening (m) below which the gripper counts as closing or closed (open is 0.08).
const HELD_OPENING: f64 = 0.07;
/// Largest TCP-to-cube distance (m) at which a closed gripper holds the cube.
const HELD_DISTANCE: f64 = 0.02;
/// Fingers wider than the cube by more than this (m) are still closing.
const CLOSING_MARGIN: f64 = 0.004;

/// The PickCube state machine.
#[derive(Debug, Clone)]
pub struct PickCubeSolver {
    mover: Mover,
    phase: Phase,
    phase_steps: usize,
    grasp: Option<GraspPlan>,
}

impl PickCubeSolver {
    pub fn new(mode: ControlMode, sim: &Sim) -> PickCubeSolver {
        PickCubeSolver {
            mover: Mover::new(mode, sim.arm_chain()),
            phase: Phase::Approach,
            phase_steps: 0,
            grasp: None,
        }
    }

    fn enter(&mut self, phase: Phase) {
        self.phase = phase;
        self.phase_steps = 0;
    }
}

impl Solver for PickCubeSolver {
    fn fork(&self) -> Option<Box<dyn Solver>> {
        Some(Box::new(self.clone()))
    }

    fn reset(&mut self) {
        self.enter(Phase::Approach);
        self.grasp = None;
    }

    fn phase(&self) -> Phase {
        self.phase
    }

    fn mode(&self) -> ControlMode {
        self.mover.mode()
    }

    fn act(&mut self, state: &TaskState) -> Vec<f64> {
        let Some(cube) = state.object("cube") else {
            return self.mover.action(
                state,
                Vector3::from(state.tcp_pos),
                state.tcp_yaw,
                OPEN,
                None,
            );
        };
        let cube_pos = Vector3::from(cube.pos);
        let goal = Vector3::from(state.goal.unwrap_or(cube.pos));
        let tcp = Vector3::from(state.tcp_pos);
        let replan = match &self.grasp {
            None => true,
            Some(plan) => self.phase == Phase::Approach && plan.is_stale(cube_pos),
        };
        if replan {
            self.grasp = Some(GraspPlan::new(
                self.mover.chain(),
                state,
                cube_pos,
                cube.yaw,
                APPROACH_HEIGHT,
                &[],
            ));
        }
        let rot = self
            .grasp
            .map_or_else(UnitQuaternion::identity, |g| g.rotation);
        self.phase_steps += 1;
        loop {
            let (target, gripper) = match self.phase {
                Phase::Approach => {
                    let target = cube_pos + Vector3::new(0.0, 0.0, APPROACH_HEIGHT);
                    if distance(state.tcp_pos, target) < 0.015 && rotation_error(state, &rot) < 0.2
                    {
                        self.enter(Phase::Descend);
                        continue;
                    }
                    (target, OPEN)
                }
                Phase::Descend => {
                    let aligned = rotation_error(state, &rot) < 0.05;
                    if (distance(state.tcp_pos, cube_pos) < 0.007 && aligned)
                        || self.phase_steps > 20
                    {
                        self.enter(Phase::Grasp);
                        continue;
                    }
                    (cube_pos, OPEN)
                }
                Phase::Grasp => {
                    if self.phase_steps > CLOSE_STEPS {
                        self.enter(Phase::Lift);
                        continue;
                    }
                    (cube_pos, CLOSE)
                }
                Phase::Lift => {
                    let target = Vector3::new(tcp.x, tcp.y, goal.z.max(LIFT_HEIGHT));
                    if tcp.z >= LIFT_HEIGHT - 0.01 {
                        self.enter(Phase::Move);
                        continue;
                    }
                    (target, CLOSE)
                }
                Phase::Move | Phase::Hold => {
                    // Aim the cube, not the TCP, at the goal: the grasp need not be centred.
                    let target = goal + (tcp - cube_pos);
                    if self.phase == Phase::Move && (cube_pos - goal).norm() < 0.005 {
                        self.enter(Phase::Hold);
                    }
                    (target, CLOSE)
                }
                _ => (tcp, CLOSE),
            };
            return self.mover.action_to_pose(state, target, rot, gripper, None);
        }
    }
}
