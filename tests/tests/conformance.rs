//! Task conformance: every registered task is checked the moment it is registered — its scene
//! loads, the robot's kinematics agree with MuJoCo's, episodes are deterministic, the
//! randomization stays in its documented ranges, and the scripted solver succeeds.

use std::sync::Arc;

use mujoco::{Model, Snapshot};
use nalgebra::Vector3;
use tasks::run_episode;
use tasks::{ControlMode, Env, EnvOptions, registry, task_entry};

fn quiet(mode: ControlMode) -> EnvOptions {
    EnvOptions {
        control_mode: mode,
        robot_init_qpos_noise: 0.0,
        ..EnvOptions::default()
    }
}

#[test]
fn every_scene_loads_without_compiler_warnings() {
    for entry in registry() {
        let model =
            Model::from_xml_file(tasks::task::assets_dir().join(entry.scene)).expect("scene loads");
        assert_eq!(model.compile_warning(), None, "{}", entry.name);
        assert_eq!(model.nu(), 9, "{}: 7 arm + 2 finger actuators", entry.name);
        for camera in ["base_camera", "hand_camera", "render_camera"] {
            model
                .camera_id(camera)
                .unwrap_or_else(|e| panic!("{}: {e}", entry.name));
        }
        assert_eq!(model.offscreen_size(), (512, 512), "{}", entry.name);
    }
}

#[test]
fn rest_pose_puts_the_tcp_above_the_origin_pointing_down() {
    for entry in registry() {
        let mut env = Env::make(entry.name, quiet(ControlMode::PdJointDeltaPos)).unwrap();
        let state = env.reset(0).unwrap();
        let p = Vector3::from(state.tcp_pos);
        assert!(
            (p - Vector3::new(0.0, 0.0, 0.17)).norm() < 1e-3,
            "{}: tcp at {p:?}",
            entry.name
        );
        // MuJoCo's own site agrees with the crate's kinematic chain.
        let sim = env.sim();
        let site = sim.data().site_pos(sim.robot().tcp);
        assert!(
            (Vector3::from(site) - p).norm() < 1e-9,
            "{}: site {site:?} vs chain {p:?}",
            entry.name
        );
        let m = sim.data().site_xmat()[sim.robot().tcp.index()];
        assert!(
            (m[8] + 1.0).abs() < 1e-9,
            "{}: TCP z must point down, xmat {m:?}",
            entry.name
        );
    }
}

#[test]
fn kinematic_chain_matches_mujoco_away_from_rest() {
    let mut env = Env::make("PickCube-v1", quiet(ControlMode::PdJointPos)).unwrap();
    env.reset(0).unwrap();
    let q = [0.3, 0.2, -0.4, -1.7, 0.5, 2.1, -0.2];
    let mut robot_q = [0.0; 9];
    robot_q[..7].copy_from_slice(&q);
    robot_q[7] = 0.02;
    robot_q[8] = 0.02;
    env.sim_mut().set_robot_qpos(&robot_q);
    env.sim_mut().data_mut().forward().unwrap();
    let sim = env.sim();
    let chain = sim.arm_chain();
    let (pose, jac) = chain.fk_jacobian(&q);
    let site = sim.data().site_pos(sim.robot().tcp);
    assert!((Vector3::from(site) - pose.translation.vector).norm() < 1e-9);
    let xmat = sim.data().site_xmat()[sim.robot().tcp.index()];
    let r = pose.rotation.to_rotation_matrix();
    for i in 0..3 {
        for j in 0..3 {
            assert!((xmat[3 * i + j] - r[(i, j)]).abs() < 1e-9);
        }
    }
    let (mut jacp, mut jacr) = (Vec::new(), Vec::new());
    sim.data().jac_site(sim.robot().tcp, &mut jacp, &mut jacr);
    let nv = sim.model().nv();
    for (k, &dof) in sim.robot().arm_dofs.iter().enumerate() {
        for row in 0..3 {
            assert!(
                (jacp[row * nv + dof] - jac[(row, k)]).abs() < 1e-9,
                "jacp[{row},{k}]"
            );
            assert!(
                (jacr[row * nv + dof] - jac[(row + 3, k)]).abs() < 1e-9,
                "jacr[{row},{k}]"
            );
        }
    }
}

#[test]
fn gravity_compensation_holds_the_rest_pose() {
    for entry in registry() {
        let mut env = Env::make(entry.name, quiet(ControlMode::PdJointDeltaPos)).unwrap();
        let start = env.reset(3).unwrap();
        let mut action = vec![0.0; 8];
        action[7] = 1.0;
        for _ in 0..40 {
            env.step(&action).unwrap();
        }
        let end = env.state();
        let drift = (Vector3::from(end.tcp_pos) - Vector3::from(start.tcp_pos)).norm();
        assert!(drift < 1e-3, "{}: TCP drifted {drift} m in 2 s", entry.name);
    }
}

#[test]
fn reset_is_deterministic_bit_for_bit() {
    for entry in registry() {
        let options = EnvOptions {
            control_mode: ControlMode::PdEeDeltaPose,
            ..EnvOptions::default()
        };
        let mut a = Env::make(entry.name, options.clone()).unwrap();
        let mut b = Env::make(entry.name, options).unwrap();
        let bits = |env: &Env| {
            env.sim()
                .data()
                .qpos()
                .iter()
                .map(|v| v.to_bits())
                .collect::<Vec<_>>()
        };
        a.reset(11).unwrap();
        b.reset(11).unwrap();
        assert_eq!(
            bits(&a),
            bits(&b),
            "{}: same seed, same initial state",
            entry.name
        );
        b.reset(12).unwrap();
        assert_ne!(
            bits(&a),
            bits(&b),
            "{}: another seed, another state",
            entry.name
        );
        // A reused environment resets to the same bits as a fresh one, and a scripted episode
        // replays exactly.
        b.reset(11).unwrap();
        assert_eq!(bits(&a), bits(&b), "{}", entry.name);
        let (mut sa, mut sb) = (a.solver(), b.solver());
        sa.reset();
        sb.reset();
        for _ in 0..25 {
            let (za, zb) = (a.state(), b.state());
            a.step(&sa.act(&za)).unwrap();
            b.step(&sb.act(&zb)).unwrap();
        }
        assert_eq!(
            bits(&a),
            bits(&b),
            "{}: scripted episode replays bit for bit",
            entry.name
        );
    }
}

/// 15 solver steps of `task` from a snapshot taken 10 steps in, then the same actions
/// again after `restore`; returns both runs' final qpos bits.
fn replay_from_snapshot(
    task: &str,
    mode: ControlMode,
    restore: &dyn Fn(&mut Env, &Snapshot),
) -> (Vec<u64>, Vec<u64>) {
    let mut env = Env::make(
        task,
        EnvOptions {
            control_mode: mode,
            ..EnvOptions::default()
        },
    )
    .unwrap();
    let mut solver = env.solver();
    env.reset(5).unwrap();
    solver.reset();
    for _ in 0..10 {
        let z = env.state();
        env.step(&solver.act(&z)).unwrap();
    }
    let snapshot = Snapshot::capture(env.sim().data());
    let actions: Vec<Vec<f64>> = (0..15)
        .map(|_| {
            let z = env.state();
            let a = solver.act(&z);
            env.step(&a).unwrap();
            a
        })
        .collect();
    let bits = |env: &Env| -> Vec<u64> {
        env.sim()
            .data()
            .qpos()
            .iter()
            .map(|v| v.to_bits())
            .collect()
    };
    let first = bits(&env);
    restore(&mut env, &snapshot);
    for a in &actions {
        env.step(a).unwrap();
    }
    (first, bits(&env))
}

#[test]
fn snapshot_restore_replays_an_episode_exactly() {
    for entry in registry() {
        for mode in [ControlMode::PdJointDeltaPos, ControlMode::PdEeDeltaPose] {
            let (first, second) = replay_from_snapshot(entry.name, mode, &|env, snapshot| {
                snapshot.restore(env.sim_mut().data_mut()).unwrap();
            });
            assert_eq!(first, second, "{} {mode}", entry.name);
        }
    }
}

#[test]
fn env_restore_recomputes_poses_without_changing_the_replay() {
    // Env::restore also runs mj_forward (so the restored state can be observed); the probes
    // use it, so it must replay bit for bit too.
    for entry in registry() {
        for mode in [ControlMode::PdJointDeltaPos, ControlMode::PdEeDeltaPose] {
            let (first, second) = replay_from_snapshot(entry.name, mode, &|env, snapshot| {
                env.restore(snapshot, 10).unwrap();
            });
            assert_eq!(first, second, "{} {mode}", entry.name);
        }
    }
}

/// The probes restore a state captured in one episode into deployments that were last reset
/// for another, so a task must read everything episode-dependent from the simulation state
/// (or from what [`Env::configure`] rewrites), never from a field set at reset. PickCube and
/// PushCube once kept their goal in a field of the task: after a seed-1 snapshot was restored
/// into an environment reset to seed 2, the goal marker (mocap) held seed 1's goal while the
/// task state and the success test still used seed 2's. Here every task's state and
/// evaluation read back after such a restore must equal, bit for bit, those at the snapshot:
/// in the same environment reset to another seed, and in a second environment on the same
/// model.
#[test]
fn a_snapshot_restored_into_another_episode_reads_back_the_snapshots_state() {
    for entry in registry() {
        let options = EnvOptions {
            control_mode: ControlMode::PdEeDeltaPose,
            ..EnvOptions::default()
        };
        let model = Arc::new(entry.load_model().unwrap());
        let mut env = Env::with_model(entry.name, Arc::clone(&model), options.clone()).unwrap();
        let mut solver = env.solver();
        env.reset(1).unwrap();
        solver.reset();
        for _ in 0..10 {
            let z = env.state();
            env.step(&solver.act(&z)).unwrap();
        }
        let snapshot = Snapshot::capture(env.sim().data());
        let elapsed = env.elapsed_steps();
        // Debug text: every float in its shortest round-trip form, so equal text is equal bits.
        let at_snapshot = env.state();
        let state = format!("{at_snapshot:?}");
        let evaluation = format!("{:?}", env.evaluate());

        let mut other = Env::with_model(entry.name, model, options).unwrap();
        for target in [&mut env, &mut other] {
            target.reset(2).unwrap();
            let z = target.state();
            target.step(&solver.act(&z)).unwrap();
            // What the probes do: configure for the snapshot's episode, then restore.
            target.configure(1).unwrap();
            target.restore(&snapshot, elapsed).unwrap();
            let restored = target.state();
            assert_eq!(
                format!("{:?}", restored.goal),
                format!("{:?}", at_snapshot.goal),
                "{}: the goal after restoring seed 1's snapshot into seed 2's episode",
                entry.name
            );
            assert_eq!(
                format!("{restored:?}"),
                state,
                "{}: the task state after restoring seed 1's snapshot into seed 2's episode",
                entry.name
            );
            assert_eq!(
                format!("{:?}", target.evaluate()),
                evaluation,
                "{}: the evaluation after restoring seed 1's snapshot into seed 2's episode",
                entry.name
            );
        }
    }
}

#[test]
fn randomization_stays_in_the_documented_ranges() {
    let mut pick = Env::make("PickCube-v1", EnvOptions::default()).unwrap();
    let mut push = Env::make("PushCube-v1", EnvOptions::default()).unwrap();
    let mut stack = Env::make("StackCube-v1", EnvOptions::default()).unwrap();
    let min_gap = 2.0 * (0.02 * std::f64::consts::SQRT_2 + 0.001);
    for seed in 0..200 {
        let z = pick.reset(seed).unwrap();
        let cube = z.object("cube").unwrap();
        let goal = z.goal.unwrap();
        assert!(cube.pos[0].abs() <= 0.1 && cube.pos[1].abs() <= 0.1 && cube.pos[2] == 0.02);
        assert!(goal[0].abs() <= 0.1 && goal[1].abs() <= 0.1 && (0.02..=0.32).contains(&goal[2]));
        assert_eq!(
            pick.sim().data().mocap_pos()[0],
            goal,
            "goal marker follows the goal"
        );

        let z = push.reset(seed).unwrap();
        let cube = z.object("cube").unwrap();
        let goal = z.goal.unwrap();
        assert!(cube.pos[0].abs() <= 0.1 && cube.pos[1].abs() <= 0.1);
        assert_eq!(cube.quat, [1.0, 0.0, 0.0, 0.0]);
        assert!((goal[0] - cube.pos[0] - 0.2).abs() < 1e-12 && goal[1] == cube.pos[1]);

        let z = stack.reset(seed).unwrap();
        let (a, b) = (z.object("cubeA").unwrap(), z.object("cubeB").unwrap());
        for c in [a, b] {
            assert!(c.pos[0].abs() <= 0.2 && c.pos[1].abs() <= 0.3 && c.pos[2] == 0.02);
        }
        assert!(
            (a.pos[0] - b.pos[0]).hypot(a.pos[1] - b.pos[1]) > min_gap,
            "seed {seed}"
        );
        // Robot noise: fingers always open.
        assert_eq!(z.fingers, [0.04, 0.04]);
    }
}

#[test]
fn unknown_names_and_bad_actions_are_errors() {
    assert!(matches!(
        Env::make("NoSuchTask-v0", EnvOptions::default()),
        Err(tasks::TaskError::UnknownTask { .. })
    ));
    let mut env = Env::make("PushCube-v1", EnvOptions::default()).unwrap();
    assert!(matches!(
        env.step(&[0.0; 8]),
        Err(tasks::TaskError::NotReset)
    ));
    env.reset(0).unwrap();
    assert!(matches!(
        env.step(&[0.0; 7]),
        Err(tasks::TaskError::ActionLength {
            expected: 8,
            actual: 7,
            ..
        })
    ));
    // A model without the robot is a named error, not a panic.
    let bare = Model::from_xml_str(
        "<mujoco><worldbody><geom type='plane' size='1 1 1'/></worldbody></mujoco>",
    )
    .unwrap();
    let err = Env::with_model("PushCube-v1", Arc::new(bare), EnvOptions::default()).unwrap_err();
    assert!(
        matches!(
            err,
            tasks::TaskError::BadScene { .. } | tasks::TaskError::Mujoco(_)
        ),
        "{err}"
    );
}

#[test]
fn grasp_is_detected_from_finger_contact_forces() {
    let mut env = Env::make(
        "PickCube-v1",
        EnvOptions {
            control_mode: ControlMode::PdEeDeltaPose,
            ..EnvOptions::default()
        },
    )
    .unwrap();
    let mut solver = env.solver();
    env.reset(2).unwrap();
    solver.reset();
    assert!(!env.evaluate().is_grasped);
    let mut grasped_while_lifting = false;
    for _ in 0..60 {
        let z = env.state();
        let out = env.step(&solver.act(&z)).unwrap();
        if solver.phase() == tasks::solver::Phase::Move {
            grasped_while_lifting |= out.evaluation.is_grasped;
        }
    }
    assert!(grasped_while_lifting);
}

/// The tests' share of the 100-seed measurement in `examples/solve.rs`: 20 seeds per task in
/// the two modes the protocols use, each within the task's registered budget.
#[test]
fn scripted_solvers_succeed_on_20_seeds() {
    for entry in registry() {
        // PegInsertionSide's second mode is the one its planner's joint plan replays in
        // directly (ManiSkill's motion-planning solutions run in pd_joint_pos).
        let second = if entry.name == "PegInsertionSide-v1" {
            ControlMode::PdJointPos
        } else {
            ControlMode::PdJointDeltaPos
        };
        for mode in [ControlMode::PdEeDeltaPose, second] {
            let mut env = Env::make(
                entry.name,
                EnvOptions {
                    control_mode: mode,
                    ..EnvOptions::default()
                },
            )
            .unwrap();
            let mut solver = env.solver();
            let mut failures = Vec::new();
            for seed in 0..20 {
                let r = run_episode(&mut env, solver.as_mut(), seed, entry.solver_budget).unwrap();
                if !r.success {
                    failures.push((seed, r.final_phase));
                }
            }
            assert!(
                failures.len() <= 1,
                "{} {mode}: failed seeds {failures:?}",
                entry.name
            );
        }
    }
    assert!(task_entry("PickCube-v1").is_ok());
}

#[test]
fn gravity_hold_is_the_bias_at_rest() {
    // At zero velocity MuJoCo's bias force is gravity alone, so the hold torque computed from
    // subtree masses must match it on every robot dof, for both robot variants.
    for entry in registry() {
        let mut env = Env::make(entry.name, quiet(ControlMode::PdJointPos)).unwrap();
        env.reset(1).unwrap();
        let q = [0.3, 0.2, -0.4, -1.7, 0.5, 2.1, -0.2, 0.03, 0.03];
        env.sim_mut().set_robot_qpos(&q);
        env.sim_mut().data_mut().forward().unwrap();
        let sim = env.sim();
        let hold = sim.gravity_hold();
        let robot = sim.robot();
        for (i, &d) in robot.arm_dofs.iter().chain(&robot.finger_dofs).enumerate() {
            let bias = sim.data().qfrc_bias()[d];
            assert!(
                (hold[i] - bias).abs() < 1e-9 * (1.0 + bias.abs()),
                "{}: dof {d}: hold {} vs bias {bias}",
                entry.name,
                hold[i]
            );
        }
    }
}

#[test]
fn robot_variants_carry_the_wrist_camera_only_where_maniskill_does() {
    // ManiSkill: StackCube uses panda_wristcam (0.564 kg camera), PickCube and PushCube panda.
    let camera_mass = |name: &str| {
        let env = Env::make(name, quiet(ControlMode::PdJointPos)).unwrap();
        let model = env.sim().model();
        let body = model.body_id(tasks::task::WRIST_CAMERA_BODY).unwrap();
        model.body_mass()[body.index()]
    };
    assert!((camera_mass("StackCube-v1") - 0.564).abs() < 1e-12);
    assert_eq!(camera_mass("PickCube-v1"), 0.0);
    assert_eq!(camera_mass("PushCube-v1"), 0.0);
    assert!((camera_mass("PegInsertionSide-v1") - 0.564).abs() < 1e-12);
}

#[test]
fn drive_clamps_the_impulse_of_each_physx_step() {
    // A 1 rad step on every arm joint saturates the drive: the impulse it applies over each
    // 10 ms window (two 5 ms MuJoCo steps) reaches the force limit × 10 ms and never exceeds it.
    let mut env = Env::make("PickCube-v1", quiet(ControlMode::PdJointPos)).unwrap();
    env.reset(0).unwrap();
    let q = env.sim().arm_qpos();
    let mut targets = tasks::JointTargets {
        arm: q,
        gripper: 0.04,
    };
    targets.arm[0] += 1.0;
    targets.arm[1] -= 0.5;
    let sim = env.sim_mut();
    sim.set_targets(&targets);
    let h = sim.model().timestep();
    let window = (tasks::sim::PHYSX_DT / h).round() as usize;
    let actuators = sim.robot().arm_actuators;
    let limit = tasks::sim::ARM_FORCE_LIMIT * tasks::sim::PHYSX_DT;
    let mut impulse = [0.0f64; 7];
    for step in 0..20 {
        if step % window == 0 {
            impulse = [0.0; 7];
        }
        sim.physics_step().unwrap();
        for (k, &a) in actuators.iter().enumerate() {
            impulse[k] += sim.data().ctrl()[a] * h;
        }
        for (k, j) in impulse.iter().enumerate() {
            assert!(
                j.abs() <= limit * (1.0 + 1e-12),
                "step {step}, joint {k}: {j}"
            );
        }
        if step == window - 1 {
            assert!(
                (impulse[0] - limit).abs() < 1e-9,
                "joint 1 saturates in the first window: {}",
                impulse[0]
            );
        }
    }
}

#[test]
fn maniskill_reference_responses_are_matched() {
    // Recorded ManiSkill3 3.0.1 responses (tests/data, copied from the shared reference):
    // the same q0 and actions, compared after each control step. Before the PhysX drive law
    // the large pd_joint_pos steps were 203 mm off at the TCP (issue 9's measurement).
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("data/maniskill_pickcube_response.json");
    let file = eval::conformance::read_reference(&path).unwrap();
    let report = eval::conformance::run(&file).unwrap();
    assert_eq!(report.groups.len(), 6, "{}", report.table());
    // Measured (`csa conformance`, 200 Hz, the adopted settings): worst TCP error 0.2 mm over
    // the small groups and 2.4 mm over the large ones (pd_joint_pos), worst arm joint error
    // 0.0035 rad (pd_ee_delta_pose large: IK null space, < 1 mm at the TCP). The bounds leave
    // about 2x for solver-setting changes; both stay inside the goal of 3 / 10 mm.
    for g in &report.groups {
        let tcp_bound_mm = if g.kind == "small" { 0.5 } else { 4.0 };
        assert!(
            g.max_tcp_err_mm <= tcp_bound_mm,
            "{} {}: {:.2} mm\n{}",
            g.mode,
            g.kind,
            g.max_tcp_err_mm,
            report.table()
        );
        assert!(
            g.max_joint_err <= 0.007,
            "{} {}: {:.4} rad\n{}",
            g.mode,
            g.kind,
            g.max_joint_err,
            report.table()
        );
    }
}
