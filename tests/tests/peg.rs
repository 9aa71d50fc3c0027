//! PegInsertionSide-v1 beyond the shared conformance suite: its per-episode scene sizes,
//! restoring a state into an environment configured for another episode, the success test on
//! constructed states, the arm's IK on sampled poses, and the planner's segments.

use mujoco::Snapshot;
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use tasks::kinematics::{ARM_DOF, IkConfig};
use tasks::solver::Solver;
use tasks::{ControlMode, Env, EnvOptions, PegSizes, TaskState};
use tasks::{Limits, PegSolver, plan_segment};

const PEG: &str = "PegInsertionSide-v1";

fn env(mode: ControlMode) -> Env {
    Env::make(
        PEG,
        EnvOptions {
            control_mode: mode,
            ..EnvOptions::default()
        },
    )
    .unwrap()
}

fn pose(p: [f64; 3], q: [f64; 4]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(p[0], p[1], p[2]),
        UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[0], q[1], q[2], q[3])),
    )
}

fn hole(z: &TaskState) -> Isometry3<f64> {
    let b = z.object("box_with_hole").unwrap();
    pose(b.pos, b.quat)
}

#[test]
fn every_episode_gets_its_sizes_in_the_model_and_poses_in_the_documented_ranges() {
    use std::f64::consts::FRAC_PI_2;
    let mut env = env(ControlMode::PdJointPos);
    let mut lengths = Vec::new();
    for seed in 0..100 {
        let z = env.reset(seed).unwrap();
        let sizes = PegSizes::sample(seed);
        let (l, r) = (sizes.half_length, sizes.half_width);
        lengths.push(l);
        let peg = z.object("peg").unwrap();
        assert_eq!(peg.half_size, [l, r, r]);
        let model = env.sim().model();
        let g = model.geom_id("peg").unwrap().index();
        assert_eq!(model.geom_size()[g], [l, r, r], "seed {seed}");
        let rbound = (l * l + 2.0 * r * r).sqrt();
        assert!((model.geom_rbound()[g] - rbound).abs() < 1e-15);
        // Mass from the loaded model's density (1000 kg/m³) and the episode's volume.
        let body = model.body_id("peg").unwrap().index();
        let mass = 1000.0 * 8.0 * l * r * r;
        assert!((model.body_mass()[body] - mass).abs() < 1e-12 * mass.max(1.0));
        // Inertia about the body's own axes (x along the peg): the long axis has the small
        // moment, the closing axis (y) and z the large ones.
        assert_eq!(model.body_iquat()[body], [1.0, 0.0, 0.0, 0.0]);
        let inertia = model.body_inertia()[body];
        let (small, large) = (mass * 2.0 * r * r / 3.0, mass * (l * l + r * r) / 3.0);
        for (got, want) in inertia.iter().zip([small, large, large]) {
            assert!((got - want).abs() < 1e-12, "seed {seed}: {inertia:?}");
        }
        // Poses: the peg lies on the table, the box stands on it, both yawed as documented.
        assert!(peg.pos[0].abs() <= 0.1 && (-0.3..=0.0).contains(&peg.pos[1]));
        assert_eq!(peg.pos[2], r);
        assert!((peg.yaw - FRAC_PI_2).abs() <= FRAC_PI_2 / 1.5 + 1e-12);
        let h = hole(&z);
        let centre = h * Point3::new(0.0, -sizes.hole_offset[0], -sizes.hole_offset[1]);
        assert!(centre.x.abs() <= 0.05 + 1e-12 && (0.2..=0.4).contains(&centre.y));
        assert!((centre.z - l).abs() < 1e-12, "the box rests on the table");
        let hole_yaw = z.object("box_with_hole").unwrap().yaw;
        assert!((hole_yaw - FRAC_PI_2).abs() <= FRAC_PI_2 / 4.0 + 1e-12);
        // The goal is the peg centre's target: hole ∘ (−L, 0, 0).
        let goal = h * Point3::new(-l, 0.0, 0.0);
        assert!((Vector3::from(z.goal.unwrap()) - goal.coords).norm() < 1e-12);
    }
    let spread = lengths.iter().cloned().fold(f64::NEG_INFINITY, f64::max)
        - lengths.iter().cloned().fold(f64::INFINITY, f64::min);
    assert!(
        spread > 0.03,
        "sizes change between episodes: spread {spread}"
    );
}

#[test]
fn a_state_restored_into_an_environment_configured_for_its_episode_replays_exactly() {
    // Capture in episode 7 of one environment; replay in another that last ran episode 3
    // (other sizes), after configuring it for episode 7.
    let mode = ControlMode::PdEeDeltaPose;
    let mut a = env(mode);
    let mut solver = PegSolver::new(mode, a.sim());
    let mut z = a.reset(7).unwrap();
    for _ in 0..30 {
        let action = solver.act(&z);
        a.step(&action).unwrap();
        z = a.state();
    }
    let snapshot = Snapshot::capture(a.sim().data());
    let captured = a.state();
    let actions: Vec<Vec<f64>> = (0..40)
        .map(|_| {
            let action = solver.act(&z);
            a.step(&action).unwrap();
            z = a.state();
            action
        })
        .collect();
    let mut b = env(mode);
    b.reset(3).unwrap();
    b.configure(7).unwrap();
    b.restore(&snapshot, 30).unwrap();
    // Everything the state reports comes back: the peg, and the box, which lives in the
    // mocap state rather than in the task.
    assert_eq!(b.state().objects, captured.objects);
    assert_eq!(b.state().goal, captured.goal);
    for action in &actions {
        b.step(action).unwrap();
    }
    let bits =
        |e: &Env| -> Vec<u64> { e.sim().data().qpos().iter().map(|v| v.to_bits()).collect() };
    assert_eq!(bits(&a), bits(&b));
}

/// Puts the peg so that its head sits at `head` in the hole frame, its axis along the hole's.
fn place_head(env: &mut Env, head: Vector3<f64>) -> tasks::Evaluation {
    let z = env.state();
    let l = z.object("peg").unwrap().half_size[0];
    let peg = hole(&z) * Translation3::from(head - Vector3::new(l, 0.0, 0.0));
    let q = peg.rotation.quaternion();
    let qpos = env.sim_mut().data_mut().qpos_mut();
    // The peg's free joint follows the robot's 9 entries.
    qpos[9..12].copy_from_slice(peg.translation.vector.as_slice());
    qpos[12..16].copy_from_slice(&[q.w, q.i, q.j, q.k]);
    env.evaluate()
}

#[test]
fn success_is_the_head_inside_the_hole_two_sided_in_depth() {
    let mut env = env(ControlMode::PdJointPos);
    for seed in [0, 5] {
        env.reset(seed).unwrap();
        let h = PegSizes::sample(seed).hole_half_width();
        let inside = place_head(&mut env, Vector3::new(0.0, 0.0, 0.0));
        assert!(inside.success, "{:?}", inside.metrics);
        for (head, expect) in [
            (Vector3::new(-0.0149, 0.0, 0.0), true),
            (Vector3::new(0.0149, 0.0, 0.0), true),
            (Vector3::new(-0.0151, 0.0, 0.0), false),
            // The two-sided bound: pushed too deep is a failure too.
            (Vector3::new(0.0151, 0.0, 0.0), false),
            (Vector3::new(0.0, h - 1e-4, 0.0), true),
            (Vector3::new(0.0, h + 1e-4, 0.0), false),
            (Vector3::new(0.0, -(h + 1e-4), 0.0), false),
            (Vector3::new(0.0, 0.0, h - 1e-4), true),
            (Vector3::new(0.0, 0.0, -(h + 1e-4)), false),
        ] {
            let e = place_head(&mut env, head);
            assert_eq!(
                e.success, expect,
                "seed {seed}, head at {head:?}: {:?}",
                e.metrics
            );
            let p = Vector3::new(
                e.metric("head_in_hole_x").unwrap(),
                e.metric("head_in_hole_y").unwrap(),
                e.metric("head_in_hole_z").unwrap(),
            );
            assert!(
                (p - head).norm() < 1e-9,
                "metrics carry the head: {p:?} vs {head:?}"
            );
        }
    }
}

#[test]
fn ik_reaches_sampled_reachable_poses_or_says_it_cannot() {
    let env = env(ControlMode::PdJointPos);
    let chain = env.sim().arm_chain();
    let ik = IkConfig::default();
    let rest = tasks::RobotVariant::PandaWristcam.rest_qpos();
    let rest: [f64; ARM_DOF] = rest[..ARM_DOF].try_into().unwrap();
    let mut rng = tasks::task::EpisodeRng::seed_from_u64(1);
    let (mut solved, n) = (0, 200);
    for _ in 0..n {
        // A pose the arm can reach: the TCP pose of a configuration near rest.
        let q: [f64; ARM_DOF] = std::array::from_fn(|i| {
            (rest[i] + rng.random_range(-0.6..0.6)).clamp(chain.lower[i], chain.upper[i])
        });
        let target = chain.fk(&q);
        if let Some(sol) = chain.ik(&target, &rest, &ik) {
            solved += 1;
            let got = chain.fk(&sol);
            assert!(
                (got.translation.vector - target.translation.vector).norm() < ik.position_tolerance
            );
            assert!(got.rotation.angle_to(&target.rotation) < ik.rotation_tolerance);
            for (i, v) in sol.iter().enumerate() {
                assert!(
                    (chain.lower[i]..=chain.upper[i]).contains(v),
                    "joint {i} out of limits"
                );
            }
        }
    }
    // Measured: 200 of 200 (`cargo test -p csa-tests --test peg`); a non-convergence is
    // reported as None, so the bound only guards against an IK that stopped working.
    assert!(solved >= 190, "IK reached {solved} of {n} reachable poses");
    // Out of reach: 1.5 m from the base.
    let far = Isometry3::from_parts(Translation3::new(1.0, 0.0, 0.3), chain.fk(&rest).rotation);
    assert!(chain.ik(&far, &rest, &ik).is_none());
}

#[test]
fn a_planned_segment_is_a_straight_tcp_path_under_the_limits() {
    let env = env(ControlMode::PdJointPos);
    let chain = env.sim().arm_chain();
    let rest = tasks::RobotVariant::PandaWristcam.rest_qpos();
    let q0: [f64; ARM_DOF] = rest[..ARM_DOF].try_into().unwrap();
    let start = chain.fk(&q0);
    let target = Isometry3::from_parts(
        Translation3::from(start.translation.vector + Vector3::new(0.15, 0.2, -0.1)),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.8) * start.rotation,
    );
    let limits = Limits::default();
    let seg = plan_segment(&chain, &q0, &target, limits).unwrap();
    // Every waypoint lies on the straight line from start to target.
    let line = target.translation.vector - start.translation.vector;
    for q in &seg.waypoints {
        let p = chain.fk(q).translation.vector - start.translation.vector;
        let off = (p - line * (p.dot(&line) / line.norm_squared())).norm();
        assert!(off < 1e-3, "waypoint {off} m off the line");
    }
    let mut prev = q0;
    for q in &seg.targets {
        for i in 0..ARM_DOF {
            assert!((q[i] - prev[i]).abs() <= limits.velocity * tasks::sim::CONTROL_DT + 1e-9);
        }
        prev = *q;
    }
    let end = chain.fk(&seg.end());
    assert!((end.translation.vector - target.translation.vector).norm() < 1e-4);
}

#[test]
fn the_solver_inserts_in_both_controllers_and_its_plan_is_inspectable() {
    for mode in [ControlMode::PdJointPos, ControlMode::PdEeDeltaPose] {
        let mut env = env(mode);
        let mut solver = PegSolver::new(mode, env.sim());
        let mut z = env.reset(2).unwrap();
        let mut success = false;
        for _ in 0..tasks::task_entry(PEG).unwrap().solver_budget {
            let action = solver.act(&z);
            assert_eq!(action.len(), mode.action_dim());
            let outcome = env.step(&action).unwrap();
            z = env.state();
            if outcome.terminated {
                success = true;
                break;
            }
        }
        assert!(success, "{mode}: {:?}", solver.failure());
        let phases: Vec<&str> = solver
            .plan()
            .segments
            .iter()
            .map(|(p, _)| p.name())
            .collect();
        assert_eq!(
            phases,
            [
                "approach", "descend", "lift", "move", "align", "align", "align", "align", "insert"
            ],
            "{mode}"
        );
        assert!(
            solver.transit_penetration().unwrap() < 0.0,
            "the transit is clear of the box"
        );
        solver.reset();
        assert!(solver.plan().segments.is_empty());
    }
}
