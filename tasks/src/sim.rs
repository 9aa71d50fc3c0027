//! One simulated scene with the Panda in it: named handles into the model, the physics step
//! with gravity compensation, the control step (targets held over the substeps), and
//! contact-based grasp detection.

use std::path::Path;
use std::sync::Arc;

use mujoco::{BodyId, Data, Model, SiteId};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use crate::TaskError;
use crate::controller::JointTargets;
use crate::kinematics::{ARM_DOF, ArmChain};

/// Control period (s): ManiSkill's 20 Hz.
pub const CONTROL_DT: f64 = 0.05;

/// Names the robot must have in the scene (see `assets/panda.xml`).
const ARM_JOINTS: [&str; ARM_DOF] = [
    "panda_joint1",
    "panda_joint2",
    "panda_joint3",
    "panda_joint4",
    "panda_joint5",
    "panda_joint6",
    "panda_joint7",
];
const ARM_ACTUATORS: [&str; ARM_DOF] = [
    "act_joint1",
    "act_joint2",
    "act_joint3",
    "act_joint4",
    "act_joint5",
    "act_joint6",
    "act_joint7",
];
const FINGER_JOINTS: [&str; 2] = ["panda_finger_joint1", "panda_finger_joint2"];
const FINGER_ACTUATORS: [&str; 2] = ["act_finger_left", "act_finger_right"];

/// Indices of the robot's joints, actuators, bodies and sites in one model.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotHandles {
    pub arm_qpos: [usize; ARM_DOF],
    pub arm_dofs: [usize; ARM_DOF],
    pub finger_qpos: [usize; 2],
    pub finger_dofs: [usize; 2],
    pub arm_actuators: [usize; ARM_DOF],
    pub finger_actuators: [usize; 2],
    pub tcp: SiteId,
    pub base: BodyId,
    pub hand: BodyId,
    pub left_finger: BodyId,
    pub right_finger: BodyId,
}

impl RobotHandles {
    fn resolve(model: &Model) -> Result<RobotHandles, TaskError> {
        let joint = |name: &str| model.joint_id(name);
        let actuator = |name: &str| model.actuator_id(name).map(|a| a.index());
        let mut arm_qpos = [0; ARM_DOF];
        let mut arm_dofs = [0; ARM_DOF];
        let mut arm_actuators = [0; ARM_DOF];
        for i in 0..ARM_DOF {
            let j = joint(ARM_JOINTS[i])?;
            arm_qpos[i] = model.joint_qpos_adr(j);
            arm_dofs[i] = model.joint_dof_adr(j);
            arm_actuators[i] = actuator(ARM_ACTUATORS[i])?;
        }
        let mut finger_qpos = [0; 2];
        let mut finger_dofs = [0; 2];
        let mut finger_actuators = [0; 2];
        for i in 0..2 {
            let j = joint(FINGER_JOINTS[i])?;
            finger_qpos[i] = model.joint_qpos_adr(j);
            finger_dofs[i] = model.joint_dof_adr(j);
            finger_actuators[i] = actuator(FINGER_ACTUATORS[i])?;
        }
        Ok(RobotHandles {
            arm_qpos,
            arm_dofs,
            finger_qpos,
            finger_dofs,
            arm_actuators,
            finger_actuators,
            tcp: model.site_id("tcp")?,
            base: model.body_id("panda_link0")?,
            hand: model.body_id("panda_hand")?,
            left_finger: model.body_id("panda_leftfinger")?,
            right_finger: model.body_id("panda_rightfinger")?,
        })
    }
}

/// A free-jointed body (an object) and where its state lives.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FreeBody {
    pub body: BodyId,
    pub qpos_adr: usize,
    pub dof_adr: usize,
}

impl FreeBody {
    /// Resolves a body named `name` whose joint is named `joint`.
    pub fn resolve(model: &Model, name: &str, joint: &str) -> Result<FreeBody, TaskError> {
        let body = model.body_id(name)?;
        let j = model.joint_id(joint)?;
        Ok(FreeBody {
            body,
            qpos_adr: model.joint_qpos_adr(j),
            dof_adr: model.joint_dof_adr(j),
        })
    }
}

/// Net contact forces on each finger from one object, world frame (N).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FingerForces {
    pub left: Vector3<f64>,
    pub right: Vector3<f64>,
    /// The fingers' opening directions (left: hand +y, right: hand −y).
    pub left_opening: Vector3<f64>,
    pub right_opening: Vector3<f64>,
}

impl FingerForces {
    /// ManiSkill's `is_grasping`: both fingers push on the object with at least `min_force`
    /// newtons, each within `max_angle_deg` of its opening direction.
    pub fn is_grasping(&self, min_force: f64, max_angle_deg: f64) -> bool {
        let ok = |f: &Vector3<f64>, dir: &Vector3<f64>| {
            let n = f.norm();
            n >= min_force && f.angle(dir).to_degrees() <= max_angle_deg
        };
        ok(&self.left, &self.left_opening) && ok(&self.right, &self.right_opening)
    }
}

/// One scene in simulation.
#[derive(Debug)]
pub struct Sim {
    model: Arc<Model>,
    data: Data,
    robot: RobotHandles,
    robot_dofs: Vec<usize>,
    substeps: usize,
    base: Isometry3<f64>,
}

impl Sim {
    /// Loads a scene file.
    pub fn load(path: &Path) -> Result<Sim, TaskError> {
        Sim::new(Arc::new(Model::from_xml_file(path)?))
    }

    /// A simulation of an already loaded (possibly edited) model.
    pub fn new(model: Arc<Model>) -> Result<Sim, TaskError> {
        let robot = RobotHandles::resolve(&model)?;
        let timestep = model.timestep();
        let substeps = (CONTROL_DT / timestep).round() as usize;
        if substeps == 0 || ((substeps as f64) * timestep - CONTROL_DT).abs() > 1e-9 {
            return Err(TaskError::BadScene {
                file: model.origin().to_path_buf(),
                reason: format!("timestep {timestep} does not divide the 0.05 s control period"),
            });
        }
        let mut robot_dofs: Vec<usize> = robot
            .arm_dofs
            .iter()
            .chain(&robot.finger_dofs)
            .copied()
            .collect();
        robot_dofs.sort_unstable();
        let mut data = Data::new(model.clone())?;
        data.forward()?;
        let p = data.body_pos(robot.base);
        let q = data.body_quat(robot.base);
        let base = Isometry3::from_parts(
            Translation3::new(p[0], p[1], p[2]),
            UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[0], q[1], q[2], q[3])),
        );
        Ok(Sim {
            model,
            data,
            robot,
            robot_dofs,
            substeps,
            base,
        })
    }

    pub fn model(&self) -> &Arc<Model> {
        &self.model
    }

    pub fn data(&self) -> &Data {
        &self.data
    }

    /// Direct access to the MuJoCo state, for tasks placing objects and for exact resets.
    pub fn data_mut(&mut self) -> &mut Data {
        &mut self.data
    }

    pub fn robot(&self) -> &RobotHandles {
        &self.robot
    }

    /// Physics steps per control step.
    pub fn substeps(&self) -> usize {
        self.substeps
    }

    /// World pose of the robot base (panda_link0).
    pub fn base_pose(&self) -> Isometry3<f64> {
        self.base
    }

    /// The Panda kinematic chain at this scene's base pose.
    pub fn arm_chain(&self) -> ArmChain {
        ArmChain::panda(self.base)
    }

    /// One physics step with gravity compensation: after `mj_step1` the robot's own bias
    /// forces (gravity and velocity products of its links) are written into `qfrc_applied` for
    /// the 9 robot dofs, standing in for ManiSkill's gravity-free robot links.
    pub fn physics_step(&mut self) -> Result<(), TaskError> {
        self.data.step1()?;
        let bias: Vec<f64> = self
            .robot_dofs
            .iter()
            .map(|&d| self.data.qfrc_bias()[d])
            .collect();
        let applied = self.data.qfrc_applied_mut();
        for (&d, b) in self.robot_dofs.iter().zip(bias) {
            applied[d] = b;
        }
        self.data.step2()?;
        Ok(())
    }

    /// Writes the targets into the actuators' controls.
    pub fn set_targets(&mut self, targets: &JointTargets) {
        let robot = &self.robot;
        let ctrl = self.data.ctrl_mut();
        for i in 0..ARM_DOF {
            ctrl[robot.arm_actuators[i]] = targets.arm[i];
        }
        for &a in &robot.finger_actuators {
            ctrl[a] = targets.gripper;
        }
    }

    /// Holds `targets` for one control period (all substeps).
    pub fn control_step(&mut self, targets: &JointTargets) -> Result<(), TaskError> {
        self.set_targets(targets);
        for _ in 0..self.substeps {
            self.physics_step()?;
        }
        Ok(())
    }

    /// Measured arm joint angles.
    pub fn arm_qpos(&self) -> [f64; ARM_DOF] {
        let qpos = self.data.qpos();
        self.robot.arm_qpos.map(|i| qpos[i])
    }

    /// Measured arm joint velocities.
    pub fn arm_qvel(&self) -> [f64; ARM_DOF] {
        let qvel = self.data.qvel();
        self.robot.arm_dofs.map(|i| qvel[i])
    }

    /// Finger positions (left, right), each 0 (closed) to 0.04 m (open).
    pub fn finger_qpos(&self) -> [f64; 2] {
        let qpos = self.data.qpos();
        self.robot.finger_qpos.map(|i| qpos[i])
    }

    /// TCP pose from the current joints (exact at any time, unlike MuJoCo's derived poses,
    /// which date from the start of the last physics step).
    pub fn tcp_pose(&self) -> Isometry3<f64> {
        self.arm_chain().fk(&self.arm_qpos())
    }

    /// Writes a full robot configuration (7 arm + 2 fingers) and zero robot velocity.
    pub fn set_robot_qpos(&mut self, q: &[f64; ARM_DOF + 2]) {
        let robot = self.robot.clone();
        let qpos = self.data.qpos_mut();
        for i in 0..ARM_DOF {
            qpos[robot.arm_qpos[i]] = q[i];
        }
        for i in 0..2 {
            qpos[robot.finger_qpos[i]] = q[ARM_DOF + i];
        }
        let qvel = self.data.qvel_mut();
        for &d in robot.arm_dofs.iter().chain(&robot.finger_dofs) {
            qvel[d] = 0.0;
        }
    }

    /// Position and orientation (wxyz) of a free body, read from `qpos` (exact now).
    pub fn free_body_pose(&self, body: &FreeBody) -> ([f64; 3], [f64; 4]) {
        let q = &self.data.qpos()[body.qpos_adr..body.qpos_adr + 7];
        ([q[0], q[1], q[2]], [q[3], q[4], q[5], q[6]])
    }

    /// Places a free body at rest.
    pub fn set_free_body_pose(&mut self, body: &FreeBody, pos: [f64; 3], quat: [f64; 4]) {
        let qpos = &mut self.data.qpos_mut()[body.qpos_adr..body.qpos_adr + 7];
        qpos[..3].copy_from_slice(&pos);
        qpos[3..].copy_from_slice(&quat);
        self.data.qvel_mut()[body.dof_adr..body.dof_adr + 6].fill(0.0);
    }

    /// Linear velocity (world) and angular velocity of a free body.
    pub fn free_body_velocity(&self, body: &FreeBody) -> (Vector3<f64>, Vector3<f64>) {
        let v = &self.data.qvel()[body.dof_adr..body.dof_adr + 6];
        (
            Vector3::new(v[0], v[1], v[2]),
            Vector3::new(v[3], v[4], v[5]),
        )
    }

    /// Net contact force on each finger from `object`, from the contacts of the last step.
    pub fn finger_forces(&self, object: BodyId) -> FingerForces {
        let model = &self.model;
        let mut left = Vector3::zeros();
        let mut right = Vector3::zeros();
        for c in self.data.contacts() {
            let b1 = model.geom_body(c.geom1);
            let b2 = model.geom_body(c.geom2);
            // Force on geom2 from geom1 is +F along the contact frame (normal from 1 to 2).
            let (finger, sign) = if b2 == object {
                (b1, -1.0)
            } else if b1 == object {
                (b2, 1.0)
            } else {
                continue;
            };
            let target = if finger == self.robot.left_finger {
                &mut left
            } else if finger == self.robot.right_finger {
                &mut right
            } else {
                continue;
            };
            let f = self.data.contact_force(c.index);
            let fr = &c.frame;
            let world = Vector3::new(fr[0], fr[1], fr[2]) * f[0]
                + Vector3::new(fr[3], fr[4], fr[5]) * f[1]
                + Vector3::new(fr[6], fr[7], fr[8]) * f[2];
            *target += sign * world;
        }
        let y_axis = |body: BodyId| {
            let m = self.data.xmat()[body.index()];
            Vector3::new(m[1], m[4], m[7])
        };
        FingerForces {
            left,
            right,
            left_opening: y_axis(self.robot.left_finger),
            right_opening: -y_axis(self.robot.right_finger),
        }
    }

    /// ManiSkill's `Panda.is_grasping(obj, min_force = 0.5, max_angle = 85)`.
    pub fn is_grasping(&self, object: BodyId) -> bool {
        self.finger_forces(object).is_grasping(0.5, 85.0)
    }

    /// ManiSkill's `Panda.is_static(0.2)`: every arm joint slower than `threshold` rad/s.
    pub fn is_robot_static(&self, threshold: f64) -> bool {
        self.arm_qvel().iter().all(|v| v.abs() <= threshold)
    }
}
