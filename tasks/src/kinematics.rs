//! Serial-chain forward kinematics, geometric Jacobian and damped-least-squares IK for the
//! 7-joint arm, in plain Rust (no MuJoCo calls), so that controllers and solvers can run IK
//! many times per control step for the cost of a few matrix products.
//!
//! The chain is built from the same numbers as `assets/panda.xml` (ManiSkill's panda_v2
//! URDF origins); a test checks it against MuJoCo's own kinematics of the loaded scene.

use nalgebra::{
    Isometry3, Matrix3, Rotation3, SMatrix, Translation3, UnitQuaternion, Vector3, Vector6,
};

/// Number of arm joints.
pub const ARM_DOF: usize = 7;

/// A 6×7 Jacobian: rows 0..3 linear velocity, rows 3..6 angular velocity, world frame.
pub type Jacobian = SMatrix<f64, 6, ARM_DOF>;

/// A serial arm of revolute joints about their local z axes, from a world-fixed base to a
/// tool-centre point.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmChain {
    /// World pose of the base link.
    pub base: Isometry3<f64>,
    /// Pose of joint i's frame in its parent's frame at q = 0 (the URDF `<origin>`).
    pub joint_origins: [Isometry3<f64>; ARM_DOF],
    /// Pose of the TCP in the last link's frame.
    pub tool: Isometry3<f64>,
    /// Joint lower limits (rad).
    pub lower: [f64; ARM_DOF],
    /// Joint upper limits (rad).
    pub upper: [f64; ARM_DOF],
}

/// Settings of the damped-least-squares IK.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkConfig {
    pub max_iterations: usize,
    /// Damping λ of `Jᵀ (J Jᵀ + λ² I)⁻¹`.
    pub damping: f64,
    /// Converged when the position error is below this (m) ...
    pub position_tolerance: f64,
    /// ... and the rotation error below this (rad).
    pub rotation_tolerance: f64,
    /// Largest joint change per iteration (rad), which keeps the linearisation honest.
    pub max_joint_step: f64,
}

impl Default for IkConfig {
    fn default() -> Self {
        // ManiSkill's CPU IK (Pinocchio CLIK) also runs at most 100 iterations from the current
        // configuration.
        IkConfig {
            max_iterations: 100,
            damping: 1e-3,
            position_tolerance: 1e-4,
            rotation_tolerance: 1e-3,
            max_joint_step: 0.2,
        }
    }
}

fn urdf_origin(xyz: [f64; 3], rpy: [f64; 3]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(xyz[0], xyz[1], xyz[2]),
        UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
    )
}

/// The rotation vector (axis × angle) of a rotation.
pub fn rotation_vector(rotation: &UnitQuaternion<f64>) -> Vector3<f64> {
    rotation.scaled_axis()
}

/// Pose error `target ⊖ current` as (position error, rotation vector of `R_t R_cᵀ`), world frame.
pub fn pose_error(target: &Isometry3<f64>, current: &Isometry3<f64>) -> Vector6<f64> {
    let dp = target.translation.vector - current.translation.vector;
    let dr = rotation_vector(&(target.rotation * current.rotation.inverse()));
    Vector6::new(dp.x, dp.y, dp.z, dr.x, dr.y, dr.z)
}

impl ArmChain {
    /// The Franka Panda of `assets/panda.xml` with its base at `base` (world).
    ///
    /// Joint origins are the modified-DH values of the Panda; the tool is the flange
    /// (0.107 along link 7's z), the hand's −π/4 yaw, and ManiSkill's TCP offset 0.1034.
    pub fn panda(base: Isometry3<f64>) -> ArmChain {
        use std::f64::consts::FRAC_PI_2 as H;
        let joint_origins = [
            urdf_origin([0.0, 0.0, 0.333], [0.0, 0.0, 0.0]),
            urdf_origin([0.0, 0.0, 0.0], [-H, 0.0, 0.0]),
            urdf_origin([0.0, -0.316, 0.0], [H, 0.0, 0.0]),
            urdf_origin([0.0825, 0.0, 0.0], [H, 0.0, 0.0]),
            urdf_origin([-0.0825, 0.384, 0.0], [-H, 0.0, 0.0]),
            urdf_origin([0.0, 0.0, 0.0], [H, 0.0, 0.0]),
            urdf_origin([0.088, 0.0, 0.0], [H, 0.0, 0.0]),
        ];
        let flange = urdf_origin([0.0, 0.0, 0.107], [0.0, 0.0, 0.0]);
        let hand = urdf_origin([0.0, 0.0, 0.0], [0.0, 0.0, -std::f64::consts::FRAC_PI_4]);
        let tcp = urdf_origin([0.0, 0.0, 0.1034], [0.0, 0.0, 0.0]);
        ArmChain {
            base,
            joint_origins,
            tool: flange * hand * tcp,
            lower: [
                -2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973,
            ],
            upper: [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973],
        }
    }

    /// Clamps a configuration into the joint limits.
    pub fn clamp(&self, q: &mut [f64; ARM_DOF]) {
        for ((v, lo), hi) in q.iter_mut().zip(&self.lower).zip(&self.upper) {
            *v = v.clamp(*lo, *hi);
        }
    }

    /// World pose of the TCP.
    pub fn fk(&self, q: &[f64; ARM_DOF]) -> Isometry3<f64> {
        let mut pose = self.base;
        for (origin, &angle) in self.joint_origins.iter().zip(q) {
            pose = pose * origin * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), angle);
        }
        pose * self.tool
    }

    /// The TCP's rotation relative to the base (the robot root) at `q`: the frame a
    /// deployment that reads commands in the TCP's frame turns their translation by.
    pub fn tcp_rotation_in_base(&self, q: &[f64; ARM_DOF]) -> nalgebra::Matrix3<f64> {
        (self.base.rotation.inverse() * self.fk(q).rotation)
            .to_rotation_matrix()
            .into_inner()
    }

    /// World pose of the TCP and its geometric Jacobian.
    pub fn fk_jacobian(&self, q: &[f64; ARM_DOF]) -> (Isometry3<f64>, Jacobian) {
        let mut pose = self.base;
        let mut axes = [Vector3::zeros(); ARM_DOF];
        let mut origins = [Vector3::zeros(); ARM_DOF];
        for i in 0..ARM_DOF {
            pose *= self.joint_origins[i];
            axes[i] = pose.rotation * Vector3::z();
            origins[i] = pose.translation.vector;
            pose *= UnitQuaternion::from_axis_angle(&Vector3::z_axis(), q[i]);
        }
        let tcp = pose * self.tool;
        let p = tcp.translation.vector;
        let mut jac = Jacobian::zeros();
        for i in 0..ARM_DOF {
            let lin = axes[i].cross(&(p - origins[i]));
            jac.fixed_view_mut::<3, 1>(0, i).copy_from(&lin);
            jac.fixed_view_mut::<3, 1>(3, i).copy_from(&axes[i]);
        }
        (tcp, jac)
    }

    /// Damped-least-squares IK for a TCP pose, seeded at `q0`, respecting joint limits.
    /// Returns `None` if it does not converge within the configured tolerances.
    pub fn ik(
        &self,
        target: &Isometry3<f64>,
        q0: &[f64; ARM_DOF],
        config: &IkConfig,
    ) -> Option<[f64; ARM_DOF]> {
        let mut q = *q0;
        self.clamp(&mut q);
        let lambda2 = config.damping * config.damping;
        for _ in 0..config.max_iterations {
            let (pose, jac) = self.fk_jacobian(&q);
            let err = pose_error(target, &pose);
            let pos_err = err.fixed_rows::<3>(0).norm();
            let rot_err = err.fixed_rows::<3>(3).norm();
            if pos_err < config.position_tolerance && rot_err < config.rotation_tolerance {
                return Some(q);
            }
            let jjt = jac * jac.transpose() + SMatrix::<f64, 6, 6>::identity() * lambda2;
            let y = jjt.cholesky()?.solve(&err);
            let dq = jac.transpose() * y;
            let largest = dq.amax();
            let scale = if largest > config.max_joint_step {
                config.max_joint_step / largest
            } else {
                1.0
            };
            for i in 0..ARM_DOF {
                q[i] += scale * dq[i];
            }
            self.clamp(&mut q);
        }
        let err = pose_error(target, &self.fk(&q));
        let converged = err.fixed_rows::<3>(0).norm() < config.position_tolerance
            && err.fixed_rows::<3>(3).norm() < config.rotation_tolerance;
        converged.then_some(q)
    }
}

/// The rotation about world z by `yaw` applied to a TCP that points straight down with its x
/// axis along world +x: columns x = (cos, sin, 0), y = (sin, −cos, 0), z = (0, 0, −1).
pub fn down_rotation(yaw: f64) -> UnitQuaternion<f64> {
    let (s, c) = yaw.sin_cos();
    let m = Matrix3::new(c, s, 0.0, s, -c, 0.0, 0.0, 0.0, -1.0);
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m))
}

/// The yaw of a frame's x axis projected on the world xy plane.
pub fn yaw_of_x_axis(rotation: &UnitQuaternion<f64>) -> f64 {
    let x = rotation * Vector3::x();
    x.y.atan2(x.x)
}

/// Wraps an angle into (−π, π].
pub fn wrap_angle(angle: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    let mut a = angle % two_pi;
    if a <= -std::f64::consts::PI {
        a += two_pi;
    } else if a > std::f64::consts::PI {
        a -= two_pi;
    }
    a
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn rest(j7: f64) -> [f64; ARM_DOF] {
        [0.0, PI / 8.0, 0.0, -5.0 * PI / 8.0, 0.0, 3.0 * PI / 4.0, j7]
    }

    fn chain() -> ArmChain {
        ArmChain::panda(Isometry3::translation(-0.615, 0.0, 0.0))
    }

    #[test]
    fn rest_pose_tcp_is_above_the_origin_pointing_down() {
        let tcp = chain().fk(&rest(PI / 4.0));
        let p = tcp.translation.vector;
        assert!(
            (p - Vector3::new(0.0, 0.0, 0.17)).norm() < 1e-3,
            "tcp at {p:?}"
        );
        let z = tcp.rotation * Vector3::z();
        assert!((z - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-9);
        let x = tcp.rotation * Vector3::x();
        assert!(
            (x - Vector3::x()).norm() < 1e-9,
            "panda rest TCP x should be world +x, got {x:?}"
        );
        let wristcam = chain().fk(&rest(-PI / 4.0));
        let x = wristcam.rotation * Vector3::x();
        assert!(
            (x - Vector3::y()).norm() < 1e-9,
            "wristcam rest TCP x should be world +y, got {x:?}"
        );
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let c = chain();
        let q = [0.1, 0.5, -0.2, -1.8, 0.3, 2.0, 0.4];
        let (pose, jac) = c.fk_jacobian(&q);
        let h = 1e-6;
        for i in 0..ARM_DOF {
            let mut qh = q;
            qh[i] += h;
            let d = pose_error(&c.fk(&qh), &pose) / h;
            for r in 0..6 {
                assert!(
                    (d[r] - jac[(r, i)]).abs() < 1e-4,
                    "J[{r},{i}] {} vs fd {}",
                    jac[(r, i)],
                    d[r]
                );
            }
        }
    }

    #[test]
    fn ik_recovers_a_reachable_pose() {
        let c = chain();
        let q0 = rest(PI / 4.0);
        let target =
            Isometry3::from_parts(Translation3::new(0.05, -0.08, 0.05), down_rotation(0.3));
        let q = c
            .ik(&target, &q0, &IkConfig::default())
            .expect("ik converges");
        let err = pose_error(&target, &c.fk(&q));
        assert!(err.norm() < 1e-3);
    }

    #[test]
    fn ik_reports_an_unreachable_pose() {
        let c = chain();
        let target = Isometry3::from_parts(Translation3::new(2.0, 0.0, 0.5), down_rotation(0.0));
        assert!(
            c.ik(&target, &rest(PI / 4.0), &IkConfig::default())
                .is_none()
        );
    }

    #[test]
    fn down_rotation_at_zero_is_the_panda_rest_orientation() {
        let r = down_rotation(0.0);
        let tcp = chain().fk(&rest(PI / 4.0));
        assert!(r.angle_to(&tcp.rotation) < 1e-9);
        assert!((yaw_of_x_axis(&down_rotation(1.0)) - 1.0).abs() < 1e-12);
        assert!((wrap_angle(3.0 * PI) - PI).abs() < 1e-12);
    }
}
