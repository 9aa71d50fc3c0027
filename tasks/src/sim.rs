//! One simulated scene with the Panda in it: named handles into the model, the physics step
//! (ManiSkill's PhysX joint drive computed in code, gravity compensation), the control step
//! (targets held over the substeps), and contact-based grasp detection.
//!
//! # The arm drive, and why it is computed here
//!
//! ManiSkill drives every Panda joint with a PhysX articulation drive (stiffness 1e3, damping
//! 1e2, force limit 100, `eDRIVE_LIMITS_ARE_FORCES`). PhysX's TGS solver runs the drive
//! implicitly in each of its 15 position iterations of a 10 ms step and clamps the impulse the
//! drive accumulates over that step to ±limit·dt, so the *whole* force `kp·e − kd·q̇` saturates
//! and a large error spends the allowance early in the step
//! (`../shared/facts/physx_drive_vs_mujoco.md`). MJCF cannot say that in MuJoCo 2.2.2: a
//! `position` actuator clamps only the P term, joint damping adds an unclamped D term, and the
//! implicit integrator keeps a clamped actuator's velocity derivative. Against the recorded
//! ManiSkill responses, the former MJCF drive was off by up to 203 mm of TCP on a full-range
//! step (issue 9's measurement), and the facts sheet's best MJCF-only variant by 64 mm; this
//! emulation by 2.4 mm (`csa conformance`).
//!
//! So [`ArmDrive`] emulates the PhysX drive: at every MuJoCo step it runs
//! [`ArmDrive::iterations`] Gauss–Seidel sub-iterations of the backward-Euler drive impulse
//! over the arm's 7×7 joint-space inertia, clamps the impulse accumulated over each 10 ms
//! window (ManiSkill's physics step), hands MuJoCo the step's impulse as a joint torque
//! (the arm's `motor` actuators), and after MuJoCo's step moves the arm joints by the
//! sub-iterations' displacement plus MuJoCo's own velocity change from everything else
//! (contacts, limits, Coriolis) times the step. Contacts stay MuJoCo's; the cost is a 7×7
//! inverse and 7·n scalar updates per step (see `cargo xtask bench`).
//!
//! The fingers keep MuJoCo's own drive (`position` kp 1000, force range ±100, joint damping
//! 100, implicit in MuJoCo's Euler integrator): the largest finger error is 0.05 m, so
//! |kp·e| ≤ 50 < 100 and ManiSkill's clamp on P + D never engages; the two laws agree.
//!
//! Gravity compensation removes gravity only (ManiSkill sets `disable_gravity` on every robot
//! link; PhysX keeps the Coriolis terms): the hold torque of each robot joint is computed from
//! its subtree's mass and centre of mass, so a grasped object's weight is not compensated.

use std::path::Path;
use std::sync::Arc;

use mujoco::{BodyId, Data, Model, SiteId};
use nalgebra::{Isometry3, SMatrix, Translation3, UnitQuaternion, Vector3};

use crate::TaskError;
use crate::controller::JointTargets;
use crate::kinematics::{ARM_DOF, ArmChain};

/// Control period (s): ManiSkill's 20 Hz.
pub const CONTROL_DT: f64 = 0.05;

/// ManiSkill's physics step (s): its drive clamps the impulse of one such window.
pub const PHYSX_DT: f64 = 0.01;
/// Position iterations of ManiSkill's TGS solver per physics step.
pub const PHYSX_POSITION_ITERATIONS: usize = 15;
/// ManiSkill's arm drive (`PDJointPosControllerConfig` of the Panda): stiffness (N·m/rad),
/// damping (N·m·s/rad) and force limit (N·m).
pub const ARM_STIFFNESS: f64 = 1e3;
pub const ARM_DAMPING: f64 = 1e2;
pub const ARM_FORCE_LIMIT: f64 = 100.0;

/// The arm's joint drive: the PhysX law, per joint, with the ShiftSpec's handles.
///
/// The torque it stands for is `clamp(kp·(g·q* − q) − kd·q̇, ±limit)`, solved implicitly:
/// `target_gain` (`g`, the ShiftSpec's `actuator_gain`) scales the setpoint, so a joint
/// settles at `g` times its target (a miscalibrated drive); `damping` (the ShiftSpec's
/// `joint_damping` multiplies it) acts inside the clamp, as PhysX's does.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmDrive {
    pub stiffness: [f64; ARM_DOF],
    pub damping: [f64; ARM_DOF],
    pub force_limit: [f64; ARM_DOF],
    pub target_gain: [f64; ARM_DOF],
}

impl Default for ArmDrive {
    fn default() -> Self {
        ArmDrive {
            stiffness: [ARM_STIFFNESS; ARM_DOF],
            damping: [ARM_DAMPING; ARM_DOF],
            force_limit: [ARM_FORCE_LIMIT; ARM_DOF],
            target_gain: [1.0; ARM_DOF],
        }
    }
}

impl ArmDrive {
    /// Sub-iterations per MuJoCo step of length `timestep`, so that each lasts about as long
    /// as one of PhysX's position iterations (8 at 200 Hz, 15 at 100 Hz).
    pub fn iterations(timestep: f64) -> usize {
        ((PHYSX_POSITION_ITERATIONS as f64) * timestep / PHYSX_DT)
            .round()
            .max(1.0) as usize
    }
}

/// Per-step scratch of the drive, kept so that a step allocates nothing.
#[derive(Debug, Clone)]
struct DriveScratch {
    /// Dense joint-space inertia (nv × nv).
    inertia: Vec<f64>,
    /// Impulse (N·m·s) accumulated in the current 10 ms window, per arm joint.
    window_impulse: [f64; ARM_DOF],
    /// MuJoCo steps taken in the current window.
    window_step: usize,
    /// `dq − h·v_end` of the last drive solve, added to the arm qpos after `mj_step2`.
    qpos_correction: [f64; ARM_DOF],
    /// Gravity hold torque of each robot dof (arm, then fingers).
    hold: [f64; ARM_DOF + 2],
}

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
    /// Joint indices (arm, then the two fingers).
    pub joints: [usize; ARM_DOF + 2],
    /// Whether each of those joints slides (the fingers) rather than turns.
    pub slide: [bool; ARM_DOF + 2],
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
        let mut joints = [0; ARM_DOF + 2];
        let mut slide = [false; ARM_DOF + 2];
        let mut arm_qpos = [0; ARM_DOF];
        let mut arm_dofs = [0; ARM_DOF];
        let mut arm_actuators = [0; ARM_DOF];
        for i in 0..ARM_DOF {
            let j = joint(ARM_JOINTS[i])?;
            joints[i] = j.index();
            slide[i] = model.joint_is_slide(j);
            arm_qpos[i] = model.joint_qpos_adr(j);
            arm_dofs[i] = model.joint_dof_adr(j);
            arm_actuators[i] = actuator(ARM_ACTUATORS[i])?;
        }
        let mut finger_qpos = [0; 2];
        let mut finger_dofs = [0; 2];
        let mut finger_actuators = [0; 2];
        for i in 0..2 {
            let j = joint(FINGER_JOINTS[i])?;
            joints[ARM_DOF + i] = j.index();
            slide[ARM_DOF + i] = model.joint_is_slide(j);
            finger_qpos[i] = model.joint_qpos_adr(j);
            finger_dofs[i] = model.joint_dof_adr(j);
            finger_actuators[i] = actuator(FINGER_ACTUATORS[i])?;
        }
        Ok(RobotHandles {
            joints,
            slide,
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
    substeps: usize,
    base: Isometry3<f64>,
    drive: ArmDrive,
    /// The arm targets the drive holds (the controller's, before `target_gain`).
    arm_targets: [f64; ARM_DOF],
    /// Drive sub-iterations per MuJoCo step.
    iterations: usize,
    /// MuJoCo steps per 10 ms drive window.
    window_steps: usize,
    scratch: DriveScratch,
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
        let window_steps = (PHYSX_DT / timestep).round() as usize;
        if window_steps == 0 || !substeps.is_multiple_of(window_steps) {
            return Err(TaskError::BadScene {
                file: model.origin().to_path_buf(),
                reason: format!(
                    "timestep {timestep} must divide ManiSkill's 0.01 s physics step, which the \
                     arm drive clamps over"
                ),
            });
        }
        let mut data = Data::new(model.clone())?;
        data.forward()?;
        let p = data.body_pos(robot.base);
        let q = data.body_quat(robot.base);
        let base = Isometry3::from_parts(
            Translation3::new(p[0], p[1], p[2]),
            UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[0], q[1], q[2], q[3])),
        );
        let iterations = ArmDrive::iterations(timestep);
        Ok(Sim {
            model,
            data,
            robot,
            substeps,
            base,
            drive: ArmDrive::default(),
            arm_targets: [0.0; ARM_DOF],
            iterations,
            window_steps,
            scratch: DriveScratch {
                inertia: Vec::new(),
                window_impulse: [0.0; ARM_DOF],
                window_step: 0,
                qpos_correction: [0.0; ARM_DOF],
                hold: [0.0; ARM_DOF + 2],
            },
        })
    }

    pub fn model(&self) -> &Arc<Model> {
        &self.model
    }

    pub fn data(&self) -> &Data {
        &self.data
    }

    /// Edits the scene's parameters (sizes, masses, ...) for a task whose scene changes
    /// between episodes (ManiSkill's reconfiguration): `edit` gets an owned copy of the
    /// model (the shared one, which other deployments may hold, is never touched), the
    /// model's constants are recomputed, and the simulation moves onto the copy with its
    /// state carried over exactly. The model's structure (bodies, joints, geoms) must not
    /// change; only parameter arrays are reachable through `Model`'s editors anyway.
    pub fn edit_model(
        &mut self,
        edit: impl FnOnce(&mut Model) -> Result<(), TaskError>,
    ) -> Result<(), TaskError> {
        let mut copy = self.model.try_clone()?;
        edit(&mut copy)?;
        copy.recompute_constants()?;
        let model = Arc::new(copy);
        let snapshot = mujoco::Snapshot::capture(&self.data);
        let mut data = Data::new(model.clone())?;
        snapshot.restore(&mut data)?;
        self.model = model;
        self.data = data;
        Ok(())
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

    /// The arm's drive parameters.
    pub fn drive(&self) -> &ArmDrive {
        &self.drive
    }

    /// The arm's drive parameters, for dynamics shifts.
    pub fn drive_mut(&mut self) -> &mut ArmDrive {
        &mut self.drive
    }

    /// One MuJoCo step: `mj_step1`, gravity compensation and the arm drive's impulse, then
    /// `mj_step2` and the drive's in-step displacement (see the module docs).
    pub fn physics_step(&mut self) -> Result<(), TaskError> {
        if self.scratch.window_step == self.window_steps {
            self.scratch.window_impulse = [0.0; ARM_DOF];
            self.scratch.window_step = 0;
        }
        self.data.step1()?;
        self.scratch.hold = self.gravity_hold();
        let torque = self.solve_drive();
        let robot = &self.robot;
        let applied = self.data.qfrc_applied_mut();
        for (i, &d) in robot.arm_dofs.iter().chain(&robot.finger_dofs).enumerate() {
            applied[d] = self.scratch.hold[i];
        }
        let ctrl = self.data.ctrl_mut();
        for i in 0..ARM_DOF {
            ctrl[robot.arm_actuators[i]] = torque[i];
        }
        self.data.step2()?;
        let qpos = self.data.qpos_mut();
        for i in 0..ARM_DOF {
            qpos[self.robot.arm_qpos[i]] += self.scratch.qpos_correction[i];
        }
        self.scratch.window_step += 1;
        Ok(())
    }

    /// Each robot joint's gravity hold torque (arm, then fingers): minus the generalized
    /// gravity force on the subtree it carries (hinge: `a·((c − p) × m g)`, slide:
    /// `a·(m g)`), from the kinematics of the last `step1` or `forward`.
    pub fn gravity_hold(&self) -> [f64; ARM_DOF + 2] {
        let g = Vector3::from(self.model.gravity());
        let anchors = self.data.xanchor();
        let axes = self.data.xaxis();
        let coms = self.data.subtree_com();
        let masses = self.model.body_subtreemass();
        let bodies = self.model.jnt_bodyid();
        let mut hold = [0.0; ARM_DOF + 2];
        for (i, &j) in self.robot.joints.iter().enumerate() {
            let b = bodies[j] as usize;
            let axis = Vector3::from(axes[j]);
            let weight = masses[b] * g;
            let force = if self.robot.slide[i] {
                axis.dot(&weight)
            } else {
                let lever = Vector3::from(coms[b]) - Vector3::from(anchors[j]);
                axis.dot(&lever.cross(&weight))
            };
            hold[i] = -force;
        }
        hold
    }

    /// The PhysX drive over one MuJoCo step: Gauss–Seidel sub-iterations of the implicit
    /// drive impulse on the arm's inertia, clamped per 10 ms window. Returns the torque that
    /// delivers the step's impulse and leaves the in-step displacement in the scratch.
    fn solve_drive(&mut self) -> [f64; ARM_DOF] {
        type M7 = SMatrix<f64, ARM_DOF, ARM_DOF>;
        let h = self.model.timestep();
        let nv = self.model.nv();
        self.data.full_inertia(&mut self.scratch.inertia);
        let dofs = self.robot.arm_dofs;
        let inertia = M7::from_fn(|r, c| self.scratch.inertia[dofs[r] * nv + dofs[c]]);
        // The arm's inertia is positive definite; fall back to its diagonal if rounding ever
        // says otherwise, rather than fail a step.
        let minv = inertia
            .cholesky()
            .map(|c| c.inverse())
            .unwrap_or_else(|| M7::from_diagonal(&inertia.diagonal().map(|m| 1.0 / m)));
        let qpos = self.data.qpos();
        let qvel = self.data.qvel();
        let bias = self.data.qfrc_bias();
        // Velocity after this step's non-drive smooth forces (Coriolis; gravity is held), as
        // PhysX integrates external forces before its iterations.
        let coriolis =
            SMatrix::<f64, ARM_DOF, 1>::from_fn(|i, _| bias[dofs[i]] - self.scratch.hold[i]);
        let mut v = SMatrix::<f64, ARM_DOF, 1>::from_fn(|i, _| qvel[dofs[i]]) - minv * coriolis * h;
        let drive = &self.drive;
        let e0: [f64; ARM_DOF] = std::array::from_fn(|i| {
            drive.target_gain[i] * self.arm_targets[i] - qpos[self.robot.arm_qpos[i]]
        });
        let n = self.iterations;
        let hs = h / n as f64;
        let window = PHYSX_DT;
        let mut dq = [0.0; ARM_DOF];
        let mut impulse = [0.0; ARM_DOF];
        for _ in 0..n {
            for j in 0..ARM_DOF {
                let (k, c) = (drive.stiffness[j], drive.damping[j]);
                let a = hs * (hs * k + c);
                let x = 1.0 / (1.0 + a * minv[(j, j)]);
                let free = x * (k * hs * (e0[j] - dq[j]) - a * v[j]);
                let limit = drive.force_limit[j] * window;
                let total = (self.scratch.window_impulse[j] + free).clamp(-limit, limit);
                let dj = total - self.scratch.window_impulse[j];
                self.scratch.window_impulse[j] = total;
                impulse[j] += dj;
                for i in 0..ARM_DOF {
                    v[i] += minv[(i, j)] * dj;
                }
            }
            for i in 0..ARM_DOF {
                dq[i] += v[i] * hs;
            }
        }
        self.scratch.qpos_correction = std::array::from_fn(|i| dq[i] - h * v[i]);
        impulse.map(|j| j / h)
    }

    /// Sets the targets the drives hold: the arm's in the drive, the fingers' in their
    /// actuators.
    pub fn set_targets(&mut self, targets: &JointTargets) {
        self.arm_targets = targets.arm;
        let ctrl = self.data.ctrl_mut();
        for &a in &self.robot.finger_actuators {
            ctrl[a] = targets.gripper;
        }
    }

    /// Holds `targets` for one control period (all substeps). A control step starts a new
    /// drive window.
    pub fn control_step(&mut self, targets: &JointTargets) -> Result<(), TaskError> {
        self.set_targets(targets);
        self.scratch.window_step = self.window_steps;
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

    /// The TCP's rotation relative to the robot root at the current joints
    /// ([`ArmChain::tcp_rotation_in_base`]): the frame a deployment that reads commands in
    /// the TCP's frame turns their translation by.
    pub fn tcp_rotation_in_base(&self) -> nalgebra::Matrix3<f64> {
        self.arm_chain().tcp_rotation_in_base(&self.arm_qpos())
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

    /// Whether `object` touches the gripper (a finger or the hand) in the contacts of the
    /// last step.
    pub fn touches_gripper(&self, object: BodyId) -> bool {
        let gripper = [
            self.robot.hand,
            self.robot.left_finger,
            self.robot.right_finger,
        ];
        self.data.contacts().any(|c| {
            let (b1, b2) = (self.model.geom_body(c.geom1), self.model.geom_body(c.geom2));
            (b1 == object && gripper.contains(&b2)) || (b2 == object && gripper.contains(&b1))
        })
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
