//! The peg planner's motion layer, with no motion-planning library: a straight-line SE(3)
//! ("screw") path from the current TCP pose to a target pose, turned into joint space by the
//! arm's damped-least-squares IK (which respects the joint limits), then time-parametrized
//! under joint velocity and acceleration limits and sampled at the control period. ManiSkill's
//! solution does the same with mplib's screw planner (`move_to_pose_with_screw`).
//!
//! A [`Segment`] is a value: its IK waypoints, its per-control-step joint targets and its
//! duration. A [`Plan`] is the segments of one episode in order, each with the phase it served;
//! replaying its targets in `pd_joint_pos` reproduces the motion.

use nalgebra::{Isometry3, Point3, Translation3};

use crate::kinematics::{ARM_DOF, ArmChain, IkConfig};
use crate::sim::CONTROL_DT;
use crate::solver::Phase;

/// Joint velocity and acceleration limits of a trajectory, the same on every joint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// rad/s.
    pub velocity: f64,
    /// rad/s².
    pub acceleration: f64,
}

impl Default for Limits {
    /// 1 rad/s and 3 rad/s² on every joint, well inside the Panda's own (2.2–2.6 rad/s,
    /// 10–20 rad/s²). ManiSkill's peg solution plans with 0.75 and 0.75; with those our
    /// solver's episodes take 155 control steps on average and 2 of 50 seeds run out of
    /// budget, with these 95 and none (`PEG_LIMITS=v,a cargo run --release -p tasks
    /// --example peg_plan -- pd_joint_pos 50`).
    fn default() -> Self {
        Limits {
            velocity: 1.0,
            acceleration: 3.0,
        }
    }
}

/// Largest TCP translation between two IK waypoints of a path (m).
const PATH_STEP: f64 = 0.01;
/// Largest TCP rotation between two IK waypoints of a path (rad).
const PATH_TURN: f64 = 0.05;
/// Largest joint change the IK may make between neighbouring waypoints (rad): more means it
/// jumped to another branch, and the straight line would not be followed.
const MAX_WAYPOINT_JUMP: f64 = 0.3;

/// Why a segment could not be planned.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrajectoryError {
    #[error("IK found no configuration for waypoint {index} of {count} on the straight path")]
    Unreachable { index: usize, count: usize },
    #[error(
        "IK jumped {jump:.2} rad between waypoints {index} and {next} of the straight path \
         (another branch of the arm)"
    )]
    Jump {
        index: usize,
        next: usize,
        jump: f64,
    },
    #[error("the velocity and acceleration limits must be positive, got {0:?}")]
    BadLimits(Limits),
}

/// One planned motion: a straight TCP path, in joint space, timed.
#[derive(Debug, Clone, PartialEq)]
pub struct Segment {
    /// The TCP pose the segment ends at.
    pub target: Isometry3<f64>,
    /// IK waypoints along the straight path, the start first.
    pub waypoints: Vec<[f64; ARM_DOF]>,
    /// Joint targets, one per control step; the last is the final waypoint.
    pub targets: Vec<[f64; ARM_DOF]>,
}

impl Segment {
    /// Control steps the motion takes.
    pub fn steps(&self) -> usize {
        self.targets.len()
    }

    /// The final joint configuration.
    pub fn end(&self) -> [f64; ARM_DOF] {
        *self
            .targets
            .last()
            .or(self.waypoints.last())
            .expect("a segment has a start")
    }
}

/// One episode's segments, each with the phase it served.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Plan {
    pub segments: Vec<(Phase, Segment)>,
}

/// Plans the straight TCP path from the configuration `q0` to `target`, timed under `limits`.
pub fn plan_segment(
    chain: &ArmChain,
    q0: &[f64; ARM_DOF],
    target: &Isometry3<f64>,
    limits: Limits,
) -> Result<Segment, TrajectoryError> {
    if !(limits.velocity > 0.0 && limits.acceleration > 0.0) {
        return Err(TrajectoryError::BadLimits(limits));
    }
    let start = chain.fk(q0);
    let distance = (target.translation.vector - start.translation.vector).norm();
    let angle = start.rotation.angle_to(&target.rotation);
    let count = ((distance / PATH_STEP).max(angle / PATH_TURN).ceil() as usize).max(1);
    let ik = IkConfig::default();
    let mut waypoints = vec![*q0];
    for i in 1..=count {
        let s = i as f64 / count as f64;
        let pose = Isometry3::from_parts(
            Translation3::from(start.translation.vector.lerp(&target.translation.vector, s)),
            start.rotation.slerp(&target.rotation, s),
        );
        let prev = *waypoints.last().expect("the start is in");
        let q = chain
            .ik(&pose, &prev, &ik)
            .ok_or(TrajectoryError::Unreachable { index: i, count })?;
        let jump = max_abs_diff(&q, &prev);
        if jump > MAX_WAYPOINT_JUMP {
            return Err(TrajectoryError::Jump {
                index: i - 1,
                next: i,
                jump,
            });
        }
        waypoints.push(q);
    }
    let targets = time_parametrize(&waypoints, limits, CONTROL_DT);
    Ok(Segment {
        target: *target,
        waypoints,
        targets,
    })
}

/// Plans a move in joint space to a configuration that reaches `target`: for free-space
/// moves whose straight TCP path leaves the arm's reach ([`plan_segment`] failed) although
/// the target itself is reachable. IK starts from `q0`, then from each of `seeds`; the path
/// is the straight line between the two configurations, timed under `limits`.
pub fn plan_joint_segment(
    chain: &ArmChain,
    q0: &[f64; ARM_DOF],
    target: &Isometry3<f64>,
    seeds: &[[f64; ARM_DOF]],
    limits: Limits,
) -> Result<Segment, TrajectoryError> {
    if !(limits.velocity > 0.0 && limits.acceleration > 0.0) {
        return Err(TrajectoryError::BadLimits(limits));
    }
    let ik = IkConfig {
        max_iterations: 500,
        ..IkConfig::default()
    };
    let end = std::iter::once(q0)
        .chain(seeds)
        .find_map(|seed| chain.ik(target, seed, &ik))
        .ok_or(TrajectoryError::Unreachable { index: 1, count: 1 })?;
    let count = ((max_abs_diff(&end, q0) / PATH_TURN).ceil() as usize).max(1);
    let waypoints: Vec<[f64; ARM_DOF]> = (0..=count)
        .map(|i| {
            let s = i as f64 / count as f64;
            std::array::from_fn(|j| q0[j] + s * (end[j] - q0[j]))
        })
        .collect();
    let targets = time_parametrize(&waypoints, limits, CONTROL_DT);
    Ok(Segment {
        target: *target,
        waypoints,
        targets,
    })
}

fn max_abs_diff(a: &[f64; ARM_DOF], b: &[f64; ARM_DOF]) -> f64 {
    a.iter()
        .zip(b)
        .fold(0.0_f64, |m, (x, y)| m.max((x - y).abs()))
}

/// Samples a piecewise-linear joint path at `dt` under a trapezoidal profile of the path
/// parameter `s` (the cumulative largest joint change, so that |dq_i/ds| ≤ 1 and the joint
/// limits hold wherever s's speed and acceleration do). The last sample is the path's end.
fn time_parametrize(path: &[[f64; ARM_DOF]], limits: Limits, dt: f64) -> Vec<[f64; ARM_DOF]> {
    let mut s = vec![0.0];
    for w in path.windows(2) {
        s.push(s.last().expect("non-empty") + max_abs_diff(&w[1], &w[0]));
    }
    let total = *s.last().expect("non-empty");
    if total <= 0.0 {
        return vec![*path.last().expect("non-empty")];
    }
    let (v, a) = (limits.velocity, limits.acceleration);
    // Trapezoid, or a triangle when the path is too short to reach v.
    let (v_peak, t_ramp) = if total < v * v / a {
        let t = (total / a).sqrt();
        (a * t, t)
    } else {
        (v, v / a)
    };
    let s_ramp = 0.5 * a * t_ramp * t_ramp;
    let t_cruise = (total - 2.0 * s_ramp) / v_peak;
    let duration = 2.0 * t_ramp + t_cruise;
    let steps = ((duration / dt).ceil() as usize).max(1);
    let position = |t: f64| -> f64 {
        if t <= t_ramp {
            0.5 * a * t * t
        } else if t <= t_ramp + t_cruise {
            s_ramp + v_peak * (t - t_ramp)
        } else {
            let r = (duration - t).max(0.0);
            total - 0.5 * a * r * r
        }
    };
    let mut out = Vec::with_capacity(steps);
    let mut k = 0;
    for j in 1..=steps {
        let sj = if j == steps {
            total
        } else {
            position(j as f64 * dt)
        };
        while k + 1 < s.len() - 1 && s[k + 1] < sj {
            k += 1;
        }
        let span = s[k + 1] - s[k];
        let f = if span > 0.0 {
            ((sj - s[k]) / span).clamp(0.0, 1.0)
        } else {
            1.0
        };
        out.push(std::array::from_fn(|i| {
            path[k][i] + f * (path[k + 1][i] - path[k][i])
        }));
    }
    out
}

/// The box a segment must not drive the peg through: a cube of half extent `half_length`
/// around `center` (its frame's origin), with a square channel of half-width `hole` along
/// its x axis at (y, z) = `hole_center`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoxWithHole {
    /// The box centre's pose (world).
    pub pose: Isometry3<f64>,
    pub half_length: f64,
    pub hole: f64,
    pub hole_center: [f64; 2],
}

impl BoxWithHole {
    /// How deep a world point lies inside the box's solid part (m), or a negative number
    /// (its distance outside, along the nearest axis) if it does not.
    pub fn penetration(&self, point: &Point3<f64>) -> f64 {
        let p = self.pose.inverse() * point;
        let l = self.half_length;
        let outer = (l - p.x.abs()).min(l - p.y.abs()).min(l - p.z.abs());
        if outer <= 0.0 {
            return outer;
        }
        // Inside the outer cube: in the solid unless inside the channel.
        let dy = self.hole - (p.y - self.hole_center[0]).abs();
        let dz = self.hole - (p.z - self.hole_center[1]).abs();
        if dy > 0.0 && dz > 0.0 {
            -dy.min(dz)
        } else {
            outer.min((-dy).max(-dz).max(0.0))
        }
    }
}

/// Points on a box of half extents `half` (its frame): the 8 corners and 3 more points along
/// each long (x) edge, the edges a transit sweeps through another box first.
fn peg_points(half: [f64; 3]) -> Vec<Point3<f64>> {
    let mut out = Vec::new();
    for sy in [-1.0, 1.0] {
        for sz in [-1.0, 1.0] {
            for f in [-1.0, -0.5, 0.0, 0.5, 1.0] {
                out.push(Point3::new(f * half[0], sy * half[1], sz * half[2]));
            }
        }
    }
    out
}

/// The deepest the peg (half extents `peg_half`, held at `peg_in_tcp` in the TCP frame) goes
/// into `obstacle` or below the table (z = 0) at any control step of `segment` (m); ≤ 0 is
/// clear.
pub fn segment_penetration(
    chain: &ArmChain,
    segment: &Segment,
    peg_in_tcp: &Isometry3<f64>,
    peg_half: [f64; 3],
    obstacle: &BoxWithHole,
) -> f64 {
    let points = peg_points(peg_half);
    let mut worst = f64::NEG_INFINITY;
    for q in &segment.targets {
        let peg = chain.fk(q) * peg_in_tcp;
        for p in &points {
            let w = peg * p;
            worst = worst.max(obstacle.penetration(&w)).max(-w.z);
        }
    }
    worst
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{UnitQuaternion, Vector3};

    fn about_z(angle: f64) -> UnitQuaternion<f64> {
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), angle)
    }

    fn chain() -> ArmChain {
        ArmChain::panda(Isometry3::translation(-0.615, 0.0, 0.0))
    }

    fn rest() -> [f64; ARM_DOF] {
        let q = crate::task::RobotVariant::PandaWristcam.rest_qpos();
        std::array::from_fn(|i| q[i])
    }

    #[test]
    fn a_segment_ends_at_its_target_and_respects_the_limits() {
        let c = chain();
        let q0 = rest();
        let start = c.fk(&q0);
        let target = Isometry3::from_parts(
            Translation3::from(start.translation.vector + Vector3::new(0.1, 0.15, -0.1)),
            about_z(0.6) * start.rotation,
        );
        let limits = Limits::default();
        let seg = plan_segment(&c, &q0, &target, limits).unwrap();
        let end = c.fk(&seg.end());
        assert!((end.translation.vector - target.translation.vector).norm() < 2e-4);
        assert!(end.rotation.angle_to(&target.rotation) < 2e-3);
        let mut prev = q0;
        let mut prev_v = [0.0; ARM_DOF];
        for q in &seg.targets {
            for i in 0..ARM_DOF {
                let v = (q[i] - prev[i]) / CONTROL_DT;
                // Sampling a trapezoid at dt: the velocity bound holds exactly, the
                // acceleration's up to one sample's discretization.
                assert!(v.abs() <= limits.velocity + 1e-9, "joint {i}: {v}");
                let acc = (v - prev_v[i]) / CONTROL_DT;
                assert!(
                    acc.abs() <= 2.0 * limits.acceleration + 1e-6,
                    "joint {i}: {acc}"
                );
                prev_v[i] = v;
            }
            prev = *q;
        }
    }

    #[test]
    fn bad_limits_and_unreachable_targets_are_errors() {
        let c = chain();
        let q0 = rest();
        let start = c.fk(&q0);
        assert!(matches!(
            plan_segment(
                &c,
                &q0,
                &start,
                Limits {
                    velocity: 0.0,
                    acceleration: 1.0
                }
            ),
            Err(TrajectoryError::BadLimits(_))
        ));
        let far = Isometry3::from_parts(Translation3::new(1.5, 0.0, 0.3), start.rotation);
        assert!(matches!(
            plan_segment(&c, &q0, &far, Limits::default()),
            Err(TrajectoryError::Unreachable { .. })
        ));
    }

    #[test]
    fn the_box_is_solid_around_its_channel() {
        let b = BoxWithHole {
            pose: Isometry3::translation(0.0, 0.3, 0.1),
            half_length: 0.1,
            hole: 0.023,
            hole_center: [0.0, 0.0],
        };
        // In the channel, at the centre: clear.
        assert!(b.penetration(&Point3::new(0.0, 0.3, 0.1)) < 0.0);
        // In a wall, 2 cm beside the channel.
        assert!(b.penetration(&Point3::new(0.0, 0.3 + 0.043, 0.1)) > 0.0);
        // Outside the cube.
        assert!(b.penetration(&Point3::new(0.0, 0.3, 0.25)) < 0.0);
    }
}
