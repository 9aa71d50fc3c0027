//! Controllers with ManiSkill's action semantics: an action (arm part + 1 gripper entry) is
//! turned into joint position targets for the PD actuators, once per control step, and held
//! for all physics substeps.
//!
//! | mode | action | arm target |
//! |---|---|---|
//! | `pd_joint_delta_pos` (default) | 8-D in [−1, 1] | measured qpos + 0.1·a (rad) |
//! | `pd_joint_pos` | 7 absolute joint angles (rad) + gripper | a, clipped to the joint limits |
//! | `pd_ee_delta_pose` | 3 position + 3 rotation + gripper | IK of the current TCP pose moved by the action |
//!
//! `pd_ee_delta_pose` convention (documented, deliberately not ManiSkill's bug):
//! - position: each entry clipped to [−1, 1] and scaled by 0.1 m, a translation along the
//!   robot root frame axes;
//! - rotation: the 3 entries are a rotation vector (axis × angle) about axes parallel to the
//!   root frame, applied at the TCP: `R_target = exp(0.1·r) · R_tcp`; if ‖r‖ > 1 it is first
//!   rescaled to unit norm, so one step turns at most 0.1 rad. A positive entry turns
//!   counter-clockwise about that axis. ManiSkill multiplies by its `rot_lower = −0.1` and so
//!   turns the opposite way (mani-skill/ManiSkill#1469), and reads the three numbers as XYZ
//!   Euler angles (#1138); for steps of at most 0.1 rad the Euler/rotation-vector difference is
//!   second order. [`RotationConvention::ManiSkill`] (set with
//!   [`Controller::with_rotation_convention`] or [`crate::Env::set_rotation_convention`])
//!   takes ManiSkill's sign, for its recorded actions and policies: `csa replay` reads every
//!   trajectory file in it and `csa export` writes in it ([`RotationConvention::rewrite`]);
//!   ours is the default.
//! - the reference is the *current* TCP pose (ManiSkill's `use_target = False`); IK is damped
//!   least squares from the current joints, and if it does not converge the arm target stays
//!   at the current joints, as in ManiSkill.
//!
//! Gripper (all modes): the last entry, clipped to [−1, 1], maps linearly to a finger target
//! in [−0.01, 0.04] m (−1 closed and still squeezing, +1 fully open); both fingers get it.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use crate::TaskError;
use crate::kinematics::{ARM_DOF, ArmChain, IkConfig};

/// Largest joint change per step of `pd_joint_delta_pos` (rad).
pub const JOINT_DELTA_LIMIT: f64 = 0.1;
/// Largest TCP translation per step of `pd_ee_delta_pose`, per axis (m).
pub const EE_POS_LIMIT: f64 = 0.1;
/// Largest TCP rotation per step of `pd_ee_delta_pose` (rad).
pub const EE_ROT_LIMIT: f64 = 0.1;
/// Finger target for a gripper action of −1 (m); below the 0 joint limit on purpose.
pub const GRIPPER_CLOSED_TARGET: f64 = -0.01;
/// Finger target for a gripper action of +1 (m).
pub const GRIPPER_OPEN_TARGET: f64 = 0.04;

/// The action space of the arm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum ControlMode {
    PdJointDeltaPos,
    PdJointPos,
    PdEeDeltaPose,
}

impl ControlMode {
    /// Every mode, ManiSkill's default first.
    pub const ALL: [ControlMode; 3] = [
        ControlMode::PdJointDeltaPos,
        ControlMode::PdJointPos,
        ControlMode::PdEeDeltaPose,
    ];

    /// ManiSkill's name for the mode.
    pub fn name(self) -> &'static str {
        match self {
            ControlMode::PdJointDeltaPos => "pd_joint_delta_pos",
            ControlMode::PdJointPos => "pd_joint_pos",
            ControlMode::PdEeDeltaPose => "pd_ee_delta_pose",
        }
    }

    /// Parses ManiSkill's name for a mode.
    pub fn from_name(name: &str) -> Result<ControlMode, TaskError> {
        ControlMode::ALL
            .into_iter()
            .find(|m| m.name() == name)
            .ok_or_else(|| TaskError::UnknownControlMode {
                name: name.to_string(),
            })
    }

    /// Length of an action, gripper included.
    pub fn action_dim(self) -> usize {
        match self {
            ControlMode::PdJointDeltaPos | ControlMode::PdJointPos => ARM_DOF + 1,
            ControlMode::PdEeDeltaPose => 7,
        }
    }
}

impl std::fmt::Display for ControlMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Position targets for the actuators.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointTargets {
    /// Arm joint targets (rad).
    pub arm: [f64; ARM_DOF],
    /// Target of both fingers (m).
    pub gripper: f64,
}

/// The finger target for a normalised gripper action.
pub fn gripper_target(action: f64) -> f64 {
    let a = action.clamp(-1.0, 1.0);
    GRIPPER_CLOSED_TARGET + 0.5 * (a + 1.0) * (GRIPPER_OPEN_TARGET - GRIPPER_CLOSED_TARGET)
}

/// The normalised gripper action that commands a finger target (the inverse of
/// [`gripper_target`], clipped to [−1, 1]).
pub fn gripper_action(target: f64) -> f64 {
    (2.0 * (target - GRIPPER_CLOSED_TARGET) / (GRIPPER_OPEN_TARGET - GRIPPER_CLOSED_TARGET) - 1.0)
        .clamp(-1.0, 1.0)
}

/// The scaled-and-clipped TCP motion of one `pd_ee_delta_pose` action, in the root frame.
pub fn ee_delta(action: &[f64]) -> (Vector3<f64>, Vector3<f64>) {
    let dp =
        Vector3::new(action[0], action[1], action[2]).map(|v| v.clamp(-1.0, 1.0)) * EE_POS_LIMIT;
    let mut r = Vector3::new(action[3], action[4], action[5]);
    let n = r.norm();
    if n > 1.0 {
        r /= n;
    }
    (dp, r * EE_ROT_LIMIT)
}

/// Which way a positive `pd_ee_delta_pose` rotation entry turns the TCP.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum RotationConvention {
    /// Counter-clockwise about its axis (the right-hand rule): ours, the default.
    #[default]
    CounterClockwise,
    /// ManiSkill 3's: the rotation is scaled by `rot_lower = −0.1`, so a positive entry
    /// turns clockwise (mani-skill/ManiSkill#1469). Only the sign; the entries are still
    /// read as a rotation vector, not as ManiSkill's XYZ Euler angles.
    ManiSkill,
}

impl RotationConvention {
    /// Rewrites `action`, a `mode` command read in our convention, so that `self` turns the
    /// TCP the same way (for ManiSkill's, `pd_ee_delta_pose`'s rotation entries negated; every
    /// other mode and convention unchanged). Its own inverse: it also takes `self`'s commands
    /// back to ours.
    pub fn rewrite(self, mode: ControlMode, action: &mut [f64]) {
        if self == RotationConvention::ManiSkill && mode == ControlMode::PdEeDeltaPose {
            for entry in &mut action[3..6] {
                *entry = -*entry;
            }
        }
    }
}

/// Turns actions into joint targets.
#[derive(Debug, Clone)]
pub struct Controller {
    mode: ControlMode,
    chain: ArmChain,
    ik: IkConfig,
    ik_failures: usize,
    rotation: RotationConvention,
}

impl Controller {
    pub fn new(mode: ControlMode, chain: ArmChain) -> Controller {
        Controller {
            mode,
            chain,
            ik: IkConfig::default(),
            ik_failures: 0,
            rotation: RotationConvention::default(),
        }
    }

    /// The controller with `pd_ee_delta_pose` rotations read in `rotation`'s convention.
    pub fn with_rotation_convention(mut self, rotation: RotationConvention) -> Controller {
        self.rotation = rotation;
        self
    }

    pub fn rotation_convention(&self) -> RotationConvention {
        self.rotation
    }

    pub fn mode(&self) -> ControlMode {
        self.mode
    }

    pub fn set_mode(&mut self, mode: ControlMode) {
        self.mode = mode;
    }

    /// The arm kinematics the controller uses (also what solvers should use).
    pub fn chain(&self) -> &ArmChain {
        &self.chain
    }

    pub fn ik_config(&self) -> &IkConfig {
        &self.ik
    }

    /// How many `pd_ee_delta_pose` steps since construction kept the arm still because IK failed.
    pub fn ik_failures(&self) -> usize {
        self.ik_failures
    }

    /// Joint targets for `action` given the measured arm joints `q`.
    pub fn targets(
        &mut self,
        action: &[f64],
        q: &[f64; ARM_DOF],
    ) -> Result<JointTargets, TaskError> {
        let expected = self.mode.action_dim();
        if action.len() != expected {
            return Err(TaskError::ActionLength {
                mode: self.mode.name(),
                expected,
                actual: action.len(),
            });
        }
        if let Some((index, &value)) = action.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(TaskError::NonFiniteAction { index, value });
        }
        let gripper = gripper_target(action[expected - 1]);
        let mut arm = *q;
        match self.mode {
            ControlMode::PdJointDeltaPos => {
                for i in 0..ARM_DOF {
                    arm[i] = q[i] + JOINT_DELTA_LIMIT * action[i].clamp(-1.0, 1.0);
                }
            }
            ControlMode::PdJointPos => arm.copy_from_slice(&action[..ARM_DOF]),
            ControlMode::PdEeDeltaPose => {
                let (dp, mut dr) = ee_delta(action);
                if self.rotation == RotationConvention::ManiSkill {
                    dr = -dr;
                }
                let tcp = self.chain.fk(q);
                // Root-frame axes, expressed in the world.
                let base_rot = self.chain.base.rotation;
                let target = Isometry3::from_parts(
                    Translation3::from(tcp.translation.vector + base_rot * dp),
                    UnitQuaternion::from_scaled_axis(base_rot * dr) * tcp.rotation,
                );
                match self.chain.ik(&target, q, &self.ik) {
                    Some(solution) => arm = solution,
                    None => self.ik_failures += 1,
                }
            }
        }
        self.chain.clamp(&mut arm);
        Ok(JointTargets { arm, gripper })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn rest() -> [f64; ARM_DOF] {
        [
            0.0,
            PI / 8.0,
            0.0,
            -5.0 * PI / 8.0,
            0.0,
            3.0 * PI / 4.0,
            PI / 4.0,
        ]
    }

    fn controller(mode: ControlMode) -> Controller {
        Controller::new(
            mode,
            ArmChain::panda(Isometry3::translation(-0.615, 0.0, 0.0)),
        )
    }

    #[test]
    fn gripper_maps_the_unit_interval_onto_the_finger_range() {
        assert_eq!(gripper_target(-1.0), -0.01);
        assert_eq!(gripper_target(1.0), 0.04);
        assert!((gripper_target(0.0) - 0.015).abs() < 1e-15);
        assert_eq!(gripper_target(7.0), 0.04);
        assert!((gripper_action(gripper_target(0.3)) - 0.3).abs() < 1e-12);
    }

    #[test]
    fn joint_delta_adds_a_tenth_of_a_radian_per_unit() {
        let mut c = controller(ControlMode::PdJointDeltaPos);
        let q = rest();
        let t = c
            .targets(&[1.0, -1.0, 0.5, 3.0, 0.0, 0.0, 0.0, 1.0], &q)
            .unwrap();
        assert!((t.arm[0] - 0.1).abs() < 1e-12);
        assert!((t.arm[1] - (q[1] - 0.1)).abs() < 1e-12);
        assert!((t.arm[2] - 0.05).abs() < 1e-12);
        assert!((t.arm[3] - (q[3] + 0.1)).abs() < 1e-12, "clipped to 1");
    }

    #[test]
    fn ee_delta_pose_moves_the_tcp_and_turns_it_positively() {
        let mut c = controller(ControlMode::PdEeDeltaPose);
        let q = rest();
        let before = c.chain().fk(&q);
        let t = c
            .targets(&[0.5, 0.0, -0.5, 0.0, 0.0, 1.0, 0.0], &q)
            .unwrap();
        let after = c.chain().fk(&t.arm);
        let dp = after.translation.vector - before.translation.vector;
        assert!(
            (dp - Vector3::new(0.05, 0.0, -0.05)).norm() < 2e-4,
            "moved {dp:?}"
        );
        let turn = (after.rotation * before.rotation.inverse()).scaled_axis();
        assert!(
            (turn - Vector3::new(0.0, 0.0, 0.1)).norm() < 2e-3,
            "turned {turn:?}"
        );
        assert!((t.gripper - 0.015).abs() < 1e-15);
    }

    #[test]
    fn maniskills_rotation_convention_turns_the_other_way_and_ours_is_the_default() {
        let q = rest();
        let action = [0.0, 0.0, 0.0, 0.3, -0.2, 1.0, 0.0];
        let turn = |c: &mut Controller| {
            let before = c.chain().fk(&q);
            let target = c.targets(&action, &q).unwrap().arm;
            let after = c.chain().fk(&target);
            (after.rotation * before.rotation.inverse()).scaled_axis()
        };
        let mut ours = controller(ControlMode::PdEeDeltaPose);
        assert_eq!(
            ours.rotation_convention(),
            RotationConvention::CounterClockwise
        );
        let mut maniskill = controller(ControlMode::PdEeDeltaPose)
            .with_rotation_convention(RotationConvention::ManiSkill);
        let (a, b) = (turn(&mut ours), turn(&mut maniskill));
        // The same 0.1-rad-capped rotation vector, with the opposite sign: ManiSkill's
        // `rot_lower` scaling of a (0.3, −0.2, 1.0) entry, norm 1.06 → unit → × −0.1.
        let expected = Vector3::new(0.3, -0.2, 1.0).normalize() * 0.1;
        assert!((a - expected).norm() < 2e-3, "ours turned {a:?}");
        assert!((b + expected).norm() < 2e-3, "ManiSkill's turned {b:?}");
        // The translation and the other modes are untouched.
        let mut joint = controller(ControlMode::PdJointDeltaPos)
            .with_rotation_convention(RotationConvention::ManiSkill);
        let t = joint.targets(&[0.5; 8], &q).unwrap();
        assert!((t.arm[0] - 0.05).abs() < 1e-12);
    }

    #[test]
    fn a_command_rewritten_for_maniskills_convention_turns_there_as_ours_does_here() {
        let q = rest();
        let ours_action = [0.2, -0.1, 0.3, 0.3, -0.2, 1.0, 0.5];
        let mut rewritten = ours_action;
        RotationConvention::ManiSkill.rewrite(ControlMode::PdEeDeltaPose, &mut rewritten);
        assert_eq!(rewritten, [0.2, -0.1, 0.3, -0.3, 0.2, -1.0, 0.5]);
        let mut ours = controller(ControlMode::PdEeDeltaPose);
        let mut maniskill = controller(ControlMode::PdEeDeltaPose)
            .with_rotation_convention(RotationConvention::ManiSkill);
        let a = ours.targets(&ours_action, &q).unwrap();
        let b = maniskill.targets(&rewritten, &q).unwrap();
        assert_eq!(a.arm, b.arm);
        // Its own inverse; ours and the other modes are left alone.
        RotationConvention::ManiSkill.rewrite(ControlMode::PdEeDeltaPose, &mut rewritten);
        assert_eq!(rewritten, ours_action);
        let mut joint = [0.5; 8];
        RotationConvention::ManiSkill.rewrite(ControlMode::PdJointDeltaPos, &mut joint);
        RotationConvention::CounterClockwise.rewrite(ControlMode::PdEeDeltaPose, &mut joint[..7]);
        assert_eq!(joint, [0.5; 8]);
    }

    #[test]
    fn wrong_action_length_is_an_error() {
        let mut c = controller(ControlMode::PdEeDeltaPose);
        assert!(matches!(
            c.targets(&[0.0; 8], &rest()),
            Err(TaskError::ActionLength {
                expected: 7,
                actual: 8,
                ..
            })
        ));
        assert!(matches!(
            c.targets(&[0.0, f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0], &rest()),
            Err(TaskError::NonFiniteAction { index: 1, .. })
        ));
    }

    #[test]
    fn mode_names_round_trip() {
        for m in ControlMode::ALL {
            assert_eq!(ControlMode::from_name(m.name()).unwrap(), m);
        }
        assert!(ControlMode::from_name("pd_ee_pose").is_err());
    }
}
