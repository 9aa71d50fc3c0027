//! The command spaces the operators act in ([`CommandSpace`]: TCP, joints, or TCP commands
//! with the dynamics in the drive's coordinates), and the task state `z` of each
//! ([`flatten`], [`flatten_joints`], [`unflatten`]).

use csa_core::ident::frame::Frame;
use csa_core::probe::DynamicsCoords;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use tasks::controller::{Controller, EE_POS_LIMIT, EE_ROT_LIMIT};
use tasks::kinematics::{ARM_DOF, ArmChain, pose_error};
use tasks::{ControlMode, TaskState};

/// Length of the arm part of a `pd_ee_delta_pose` command that the policy factor remaps:
/// the TCP translation (the rotation and gripper entries pass through).
pub const ARM_DIM: usize = 3;

/// Leading `pd_ee_delta_pose` entries the dynamics correction may change: the TCP
/// translation and rotation. The gripper entry is the solver's open/close choice and passes
/// through.
pub const CORRECTED_DIM: usize = 6;

/// Length of the joint-space `z` ([`flatten_joints`]): the arm's joint positions, the
/// gripper opening, the joints' motion over one control step.
pub const JOINT_STATE_DIM: usize = 2 * ARM_DOF + 1;

/// The space the operators of a state protocol work in, chosen by the controller and the
/// dynamics operator's coordinates ([`DynamicsCoords`]): what `z` is, which leading command
/// entries the policy remap covers, what the dynamics operator's actions are and which of
/// their entries the correction may change. The operators and their fits are the same in
/// every space; only the coordinates differ.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CommandSpace {
    /// `pd_ee_delta_pose` (every cube protocol, `peg-pose7`): `z` is [`flatten`]'s TCP state;
    /// the remap covers the TCP translation ([`ARM_DIM`]), the correction the translation
    /// and rotation ([`CORRECTED_DIM`]).
    Tcp,
    /// `pd_ee_delta_pose` commands with the dynamics operator in the drive's coordinates
    /// ([`DynamicsCoords::Drive`]): `z` is [`flatten_joints`]'s joint state, and the
    /// operator's action is the joint targets the controller's IK makes of the command at
    /// `z`, then the gripper entry. The remap covers the TCP translation, as in `Tcp`; the
    /// correction covers the seven joint targets, and a corrected target goes back to a TCP
    /// delta through forward kinematics ([`CommandSpace::command_of`]). A drive-gain error is
    /// exactly a change of the targets' coefficient here, as in `Joint`, where in `Tcp` it is
    /// a configuration-dependent pull that an affine model of the TCP state bends. The solve
    /// is free in seven targets and a TCP delta has six entries, so the part of a correction
    /// along the arm's null space is lost on the way back (the controller's IK picks its
    /// own); the validation probes step the command actually sent, so the `(ridge, mix)`
    /// choice sees that loss.
    TcpDrive,
    /// `pd_joint_pos` (`peg-joint8`) and `pd_joint_delta_pos` (no protocol uses it): `z` is
    /// [`flatten_joints`]'s joint state; the remap and the correction cover the seven arm
    /// joint entries (the gripper entry passes through both).
    Joint,
}

impl CommandSpace {
    /// The space of a controller's commands, with the dynamics operator in `coords`. In
    /// joint space the commands are the drive's setpoints already, so both coordinates are
    /// the same there.
    pub fn of(mode: ControlMode, coords: DynamicsCoords) -> CommandSpace {
        match (mode, coords) {
            (ControlMode::PdEeDeltaPose, DynamicsCoords::Command) => CommandSpace::Tcp,
            (ControlMode::PdEeDeltaPose, DynamicsCoords::Drive) => CommandSpace::TcpDrive,
            (ControlMode::PdJointPos | ControlMode::PdJointDeltaPos, _) => CommandSpace::Joint,
        }
    }

    /// `z` of a task state in this space.
    pub fn flatten(self, state: &TaskState) -> Vec<f64> {
        match self {
            CommandSpace::Tcp => flatten(state),
            CommandSpace::TcpDrive | CommandSpace::Joint => flatten_joints(state),
        }
    }

    /// Length of `z`.
    pub fn state_dim(self) -> usize {
        match self {
            CommandSpace::Tcp => STATE_DIM,
            CommandSpace::TcpDrive | CommandSpace::Joint => JOINT_STATE_DIM,
        }
    }

    /// Leading command entries the policy remap covers.
    pub fn arm_dim(self) -> usize {
        match self {
            CommandSpace::Tcp | CommandSpace::TcpDrive => ARM_DIM,
            CommandSpace::Joint => ARM_DOF,
        }
    }

    /// Leading entries of the dynamics operator's action the correction may change.
    pub fn corrected_dim(self) -> usize {
        match self {
            CommandSpace::Tcp => CORRECTED_DIM,
            CommandSpace::TcpDrive | CommandSpace::Joint => ARM_DOF,
        }
    }

    /// Leading command entries that move the arm (the rest is the gripper's).
    pub fn arm_command_dim(self) -> usize {
        match self {
            CommandSpace::Tcp | CommandSpace::TcpDrive => CORRECTED_DIM,
            CommandSpace::Joint => ARM_DOF,
        }
    }

    /// The dynamics operator's action for `command` at `z` (this space's): the command
    /// itself, except in `TcpDrive`, where it is the joint targets `controller` makes of
    /// the command from the joints in `z` (the controller clips the translation per entry
    /// and the rotation by its norm), then the gripper entry, clipped as the controller
    /// clips it.
    pub fn dynamics_action(self, controller: &Controller, z: &[f64], command: &[f64]) -> Vec<f64> {
        if self != CommandSpace::TcpDrive {
            return command.to_vec();
        }
        // A command the controller refuses (a non-finite entry) stays unusable, so the
        // corrected command is too and the step that sends it reports the error.
        let Ok(targets) = controller.clone().targets(command, &joints_of(z)) else {
            return vec![f64::NAN; ARM_DOF + 1];
        };
        let mut action = targets.arm.to_vec();
        action.push(command[CORRECTED_DIM].clamp(-1.0, 1.0));
        action
    }

    /// The bound on each leading command entry that the controller clips to
    /// ([`csa_core::probe::DynamicsChart::command_bound`]): 1 on each of the six TCP
    /// entries of a `pd_ee_delta_pose` command, in units of the controller's bounds. The
    /// controller clips the translation entry by entry and the rotation by its norm, so
    /// the box is the rotation's outer bound. None in joint space: a `pd_joint_pos` command
    /// is an absolute target, bounded only by the joints' limits.
    pub fn command_bound(self) -> Vec<f64> {
        match self {
            CommandSpace::Tcp | CommandSpace::TcpDrive => vec![1.0; CORRECTED_DIM],
            CommandSpace::Joint => Vec::new(),
        }
    }

    /// What a horizon correction tracks at `z` ([`csa_core::probe::DynamicsChart::tracked_rows`]):
    /// in `TcpDrive`, the TCP's pose and motion the joints in `z` give to first order (the
    /// TCP Jacobian at them, in the root's axes and units of the controller's bounds, as
    /// [`tcp_delta_between`] measures a command; then the gripper opening; then the same
    /// Jacobian on the joints' motion), which is what a TCP command moves; the arm's null
    /// space, which no TCP command moves, is not tracked. Elsewhere `z` itself (empty).
    pub fn tracked_rows(self, controller: &Controller, z: &[f64]) -> Vec<Vec<f64>> {
        if self != CommandSpace::TcpDrive {
            return Vec::new();
        }
        let chain = controller.chain();
        let (_, jacobian) = chain.fk_jacobian(&joints_of(z));
        let to_root = chain.base.rotation.inverse().to_rotation_matrix();
        let linear = to_root.matrix() * jacobian.fixed_rows::<3>(0) / EE_POS_LIMIT;
        let angular = to_root.matrix() * jacobian.fixed_rows::<3>(3) / EE_ROT_LIMIT;
        let pose_row = |i: usize, offset: usize| -> Vec<f64> {
            let mut row = vec![0.0; JOINT_STATE_DIM];
            for j in 0..ARM_DOF {
                row[offset + j] = if i < 3 {
                    linear[(i, j)]
                } else {
                    angular[(i - 3, j)]
                };
            }
            row
        };
        let mut rows = Vec::with_capacity(2 * CORRECTED_DIM + 1);
        rows.extend((0..CORRECTED_DIM).map(|i| pose_row(i, 0)));
        let mut gripper = vec![0.0; JOINT_STATE_DIM];
        gripper[ARM_DOF] = 1.0;
        rows.push(gripper);
        rows.extend((0..CORRECTED_DIM).map(|i| pose_row(i, ARM_DOF + 1)));
        rows
    }

    /// Whether this space's `z` carries the TCP's orientation exactly, so that a command
    /// frame ([`CommandSpace::command_frame`]) can be read from it: `TcpDrive`, whose `z`
    /// holds the joints (forward kinematics gives the TCP's rotation bit for bit as the
    /// deployment computes it). `Tcp`'s `z` holds the approach axis and the yaw, from which
    /// the rotation is only approximate, and `Joint` commands have no TCP translation.
    pub fn reads_frames(self) -> bool {
        self == CommandSpace::TcpDrive
    }

    /// The command frame at `z` ([`csa_core::probe::DynamicsChart::command_frame`]): the
    /// TCP's rotation relative to the root at the joints in `z` where the space reads frames
    /// ([`CommandSpace::reads_frames`]), the root's elsewhere.
    pub fn command_frame(self, controller: &Controller, z: &[f64]) -> Frame {
        if !self.reads_frames() {
            return Frame::identity();
        }
        controller.chain().tcp_rotation_in_base(&joints_of(z))
    }

    /// The command that realizes the dynamics action `action` at `z`: the action itself,
    /// except in `TcpDrive`, where it is the TCP delta from the pose of the joints in `z` to
    /// the pose of the joint targets in `action` (forward kinematics, in units of the
    /// controller's bounds, which clip it), then the gripper entry.
    pub fn command_of(self, controller: &Controller, z: &[f64], action: &[f64]) -> Vec<f64> {
        if self != CommandSpace::TcpDrive {
            return action.to_vec();
        }
        let delta = tcp_delta_between(controller.chain(), &joints_of(action), &joints_of(z));
        let mut command = Vec::with_capacity(CORRECTED_DIM + 1);
        command.extend_from_slice(&delta);
        command.push(action[ARM_DOF]);
        command
    }
}

/// The `pd_ee_delta_pose` TCP delta, in units of the controller's bounds and unclipped, that
/// moves the TCP from the pose of joints `current` to that of joints `target`: the
/// forward-kinematics pose error turned from the world's axes into the robot root's, which
/// the controller moves along. The drive's coordinates and the exact inverse both use it.
pub fn tcp_delta_between(
    chain: &ArmChain,
    target: &[f64; ARM_DOF],
    current: &[f64; ARM_DOF],
) -> [f64; CORRECTED_DIM] {
    let error = pose_error(&chain.fk(target), &chain.fk(current));
    let to_root = chain.base.rotation.inverse();
    let translation = to_root * error.fixed_rows::<3>(0).into_owned();
    let rotation = to_root * error.fixed_rows::<3>(3).into_owned();
    let mut delta = [0.0; CORRECTED_DIM];
    for i in 0..3 {
        delta[i] = translation[i] / EE_POS_LIMIT;
        delta[i + 3] = rotation[i] / EE_ROT_LIMIT;
    }
    delta
}

/// The leading seven entries of `v` (the joints of a joint-space `z`, or joint targets).
pub(super) fn joints_of(v: &[f64]) -> [f64; ARM_DOF] {
    let mut q = [0.0; ARM_DOF];
    q.copy_from_slice(&v[..ARM_DOF]);
    q
}

/// The joint-space `z` (`peg-joint8`): the arm's seven joint positions, the gripper
/// opening, and the joints' velocities times the control step (rad), the motion over one
/// step at the current speed, on the scale of the positions. It is the state a joint
/// position drive acts on: each joint's next position depends on its target, its position
/// and, because the drive lags, its velocity. A drive-gain error is exactly a change of the
/// target's coefficient in that response, which an affine model of `z` carries.
pub fn flatten_joints(state: &TaskState) -> Vec<f64> {
    let mut z = Vec::with_capacity(JOINT_STATE_DIM);
    z.extend_from_slice(&state.arm_qpos);
    z.push(state.gripper_opening());
    z.extend(state.arm_qvel.iter().map(|v| v * tasks::sim::CONTROL_DT));
    z
}

/// Entries of `z` before the gripper opening: TCP position, then its orientation.
pub(super) const TCP_DIM: usize = 6;

/// Length of `z`: the TCP pose, the gripper opening and the TCP's motion over one control
/// step.
pub const STATE_DIM: usize = TCP_DIM + 1 + 6;

/// The flat task state `z` the fits work on (method revision 5): the robot's own state.
/// The TCP position (3), the TCP orientation (3: the world x and y components of the
/// gripper's approach axis, which are its tilt, and the yaw), the gripper opening, then the
/// TCP's velocity (linear, then angular) times the control step, i.e. how far it moves in
/// one step at its current speed (m, rad), so that it is on the scale of the pose entries.
///
/// The orientation is there because an arm-level dynamics shift moves it as much as the
/// position, and the solver waits for it (StackCube's closes the gripper once the TCP is
/// within 0.05 rad of the planned orientation, or after a 20-step timeout). Both
/// parts respond linearly to a `pd_ee_delta_pose` rotation to first order, whatever the
/// yaw: tilt by `r × axis`, yaw by `r_z`. The yaw is the task state's, in (−π, π]; on
/// every task the solvers keep it more than 0.3 rad from the wrap at ±π (tested).
///
/// The velocity is there because the drive lags (its damping-to-stiffness ratio is 0.1 s,
/// two control steps), so the next state depends on the motion already under way, and a
/// damping shift acts on nothing else. The objects are not in `z`: the dynamics
/// correction restores the robot's response, and the objects follow it through contact.
/// Revision 4's `z` (pose, gripper, object centres, no velocity) gave the gain single's
/// own inverse 0.67 on StackCube at ×0.97 where this one gives 1.00 (the robustness
/// sweeps in `docs/CSA_RESIDUAL.md`; `eval/examples/dynamics_features.rs` compares
/// feature sets).
pub fn flatten(state: &TaskState) -> Vec<f64> {
    let mut z = Vec::with_capacity(STATE_DIM);
    z.extend_from_slice(&state.tcp_pos);
    let [w, x, y, q_z] = state.tcp_quat;
    let axis = UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, q_z)) * Vector3::z();
    z.extend_from_slice(&[axis.x, axis.y, state.tcp_yaw]);
    z.push(state.gripper_opening());
    z.extend(state.tcp_vel.iter().map(|v| v * tasks::sim::CONTROL_DT));
    z
}

/// Writes a (predicted) flat state back into a task state: the TCP position, orientation,
/// gripper opening and velocity, and an object the gripper touches (holds or pushes)
/// translated with the TCP; the joints, the other objects and the goal stay as in `state`.
///
/// The delay lead uses it: the solver then acts on the TCP pose predicted for the step its
/// command will execute on. The orientation is rebuilt from the current one: first turned
/// about world z by the change of yaw, then by the shortest arc from its approach axis to
/// the predicted one (whose vertical component keeps the current sign), so tilt and yaw
/// match the prediction to first order. The joint positions stay current; the solvers read
/// them only to scale a step's size, not its direction.
pub fn unflatten(state: &TaskState, z: &[f64]) -> TaskState {
    let mut out = state.clone();
    out.tcp_pos.copy_from_slice(&z[..3]);
    // What the gripper touches (holds or pushes) moves with it.
    for object in out.objects.iter_mut().filter(|o| o.touching) {
        for ((p, led), now) in object.pos.iter_mut().zip(&z[..3]).zip(&state.tcp_pos) {
            *p += led - now;
        }
    }
    let [w, x, y, q_z] = state.tcp_quat;
    let current = UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, q_z));
    let turn = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), z[5] - state.tcp_yaw);
    let turned = turn * current;
    let axis = turned * Vector3::z();
    let (ax, ay) = (z[3], z[4]);
    let vertical = (1.0 - ax * ax - ay * ay).max(0.0).sqrt().copysign(axis.z);
    let target = Vector3::new(ax, ay, vertical);
    let tilt =
        UnitQuaternion::rotation_between(&axis, &target).unwrap_or_else(UnitQuaternion::identity);
    let led = tilt * turned;
    out.tcp_quat = [led.w, led.i, led.j, led.k];
    out.tcp_yaw = tasks::state::yaw_of_quat(out.tcp_quat);
    out.fingers = [0.5 * z[TCP_DIM], 0.5 * z[TCP_DIM]];
    for (v, zi) in out.tcp_vel.iter_mut().zip(&z[TCP_DIM + 1..STATE_DIM]) {
        *v = zi / tasks::sim::CONTROL_DT;
    }
    out
}

/// Keeps the first `entries` entries of a (noisy) command inside what `env`'s controller
/// executes as given, so a probe's fit sees what the drive was sent: `pd_joint_pos` joint
/// targets within the arm's joint limits (the controller clamps them there), every other
/// entry within [-1, 1].
pub(super) fn bound_command(env: &tasks::Env, command: &mut [f64], entries: usize) {
    let chain = env.controller().chain();
    let joint_targets = env.control_mode() == ControlMode::PdJointPos;
    for (i, a) in command.iter_mut().enumerate().take(entries) {
        let (lo, hi) = if joint_targets && i < ARM_DOF {
            (chain.lower[i], chain.upper[i])
        } else {
            (-1.0, 1.0)
        };
        *a = a.clamp(lo, hi);
    }
}
