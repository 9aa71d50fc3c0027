//! The L1 perception's pieces on PickCube source episodes: the grasp decided from gripper
//! geometry against the contact check, the goal marker localized from renders, and the
//! fallback to the workspace camera where the agent camera cannot see the goal.

use csa_core::ObsCorrection;
use eval::deploy::source_spec;
use eval::perception::{
    GOAL_GEOM, GraspSense, Perception, Sensing, VisionPerception, grasped_by_geometry,
};
use tasks::sensor::SensorCamera;
use tasks::shift::PERCEPTION_SIZE;
use tasks::{ControlMode, Env, EnvOptions, ShiftedEnv, run_episode_observed};
use vision::{Camera, localize_box, localize_sphere};

const N: usize = PERCEPTION_SIZE;

const TASK: &str = "PickCube-v1";
/// PickCube's cube half size (m).
const CUBE_HALF_SIZE: f64 = 0.02;

fn options() -> EnvOptions {
    EnvOptions {
        control_mode: ControlMode::PdEeDeltaPose,
        ..EnvOptions::default()
    }
}

/// On every step of 50 source solver episodes, the geometric grasp check (finger opening and
/// the true cube centre between the fingers) agrees with the contact check (ManiSkill's
/// `is_grasped`: both fingers pressing the cube) on at least 95% of steps (measured: all 1846
/// steps, half of them grasped, `cargo test --release -p eval --test perception --
/// --nocapture`; the bound is the issue's, and leaves room for the steps where the fingers
/// meet the cube, which the thresholds sit next to).
#[test]
fn the_geometric_grasp_check_agrees_with_the_contact_check() {
    let mut env = Env::make(TASK, options()).unwrap();
    let mut solver = env.solver();
    let budget = env.entry().solver_budget;
    let (mut agree, mut steps, mut grasped) = (0, 0, 0);
    for seed in 0..50 {
        run_episode_observed(&mut env, solver.as_mut(), seed, budget, &mut |event| {
            if event.outcome.is_none() {
                return Ok(());
            }
            let state = event.env.state();
            let cube = state.object("cube").unwrap().pos;
            let by_geometry = grasped_by_geometry(&state, cube, [CUBE_HALF_SIZE; 3]);
            let by_contact = event.env.evaluate().is_grasped;
            agree += usize::from(by_geometry == by_contact);
            if by_geometry != by_contact && std::env::var("GRASP_TRACE").is_ok() {
                let [w, x, y, z] = state.tcp_quat;
                let r = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
                let l = r.inverse() * (nalgebra::Vector3::from(cube) - nalgebra::Vector3::from(state.tcp_pos));
                eprintln!("seed {seed} step {} {:?} contact {by_contact} open {:.4} local {:.4} {:.4} {:.4}", event.step, event.phase, state.gripper_opening(), l.x, l.y, l.z);
            }
            grasped += usize::from(by_contact);
            steps += 1;
            Ok(())
        })
        .unwrap();
    }
    let rate = agree as f64 / steps as f64;
    eprintln!(
        "geometric grasp agrees with contact on {agree} of {steps} steps ({rate:.3}); contact grasped on {grasped}"
    );
    assert!(
        grasped > steps / 5,
        "the episodes grasp: {grasped} of {steps}"
    );
    assert!(rate >= 0.95, "agreement {rate}");
}

fn pick() -> ShiftedEnv {
    ShiftedEnv::make(TASK, options(), &source_spec()).unwrap()
}

fn distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    (0..3).map(|i| (a[i] - b[i]).powi(2)).sum::<f64>().sqrt()
}

/// Along PickCube source solver episodes, with the goal marker made visible, every goal and
/// cube localization that nothing hides is within 3 mm of the truth, in the agent camera and
/// in the workspace camera at sensor size. Measured over these 4 episodes (146 states,
/// `cargo test --release -p eval --test perception -- --nocapture`): goal, base camera 36
/// whole (mean 1.17 mm, worst 1.26 mm), render camera 56 (mean 1.37 mm, worst 1.46 mm); cube,
/// 27 and 56 whole, worst 0.01 mm in both. The goal sits about a millimetre
/// behind the truth because the sensor tessellation draws the sphere inside its surface
/// (vision's own sphere test: 1.38 mm worst); the bound is twice the worst.
#[test]
fn goal_and_cube_are_localized_on_source_renders() {
    let mut env = pick();
    let model = env.env().sim().data().model().clone();
    let goal = model.geom_id(GOAL_GEOM).unwrap();
    let radius = model.geom_size()[goal.index()][0];
    let cube = model.body_geoms(model.body_id("cube").unwrap());
    for camera_name in ["base_camera", "render_camera"] {
        let mut sensor = SensorCamera::named(model.clone(), camera_name, false, true).unwrap();
        let (mut goal_errors, mut cube_errors, mut states) = (Vec::new(), Vec::new(), 0);
        let (mut goal_partial, mut goal_failed) = (0, 0);
        for seed in 0..4 {
            let mut solver = env.env().solver();
            let mut state = env.reset(seed).unwrap();
            for _ in 0..env.env().entry().solver_budget {
                let frame = sensor.capture(&env).unwrap().clone();
                let camera = Camera::of(env.env().sim().data(), sensor.camera(), N, N);
                states += 1;
                let truth = env.true_state();
                match localize_sphere(&frame, &camera, &[goal], radius, "goal") {
                    Ok(e) if e.occluded_pixels == 0 => {
                        goal_errors.push(distance(e.centre, truth.goal.unwrap()));
                    }
                    Ok(_) => goal_partial += 1,
                    Err(_) => goal_failed += 1,
                }
                if let Ok(e) = localize_box(&frame, &camera, &cube, [CUBE_HALF_SIZE; 3], "cube")
                    && e.occluded_pixels == 0
                {
                    cube_errors.push(distance(e.centre, truth.objects[0].pos));
                }
                let (outcome, _) = env.step(&solver.act(&state)).unwrap();
                state = env.true_state();
                if outcome.terminated {
                    break;
                }
            }
        }
        let stats = |v: &[f64]| {
            (
                v.len(),
                1e3 * v.iter().sum::<f64>() / v.len().max(1) as f64,
                v.iter().copied().fold(0.0, f64::max),
            )
        };
        let (gn, gmean, gworst) = stats(&goal_errors);
        let (cn, cmean, cworst) = stats(&cube_errors);
        eprintln!(
            "{camera_name}: {states} states; goal whole {gn} (mean {gmean:.2} mm, worst {:.2} mm), partly hidden {goal_partial}, failed {goal_failed}; cube whole {cn} (mean {cmean:.2} mm, worst {:.2} mm)",
            1e3 * gworst,
            1e3 * cworst
        );
        assert!(
            gn >= 20 && cn >= 20,
            "{camera_name}: too few whole views ({gn}, {cn})"
        );
        assert!(gworst < 0.003, "{camera_name}: worst goal error {gworst} m");
        assert!(cworst < 0.003, "{camera_name}: worst cube error {cworst} m");
    }
}

/// The L1 perception on a source episode whose agent camera loses the goal behind the arm
/// (seed 1): on every step where the agent camera cannot localize it and the workspace camera
/// sees it whole, the goal comes from the workspace camera, within 3 mm; with the agent camera
/// alone the same steps keep the belief.
#[test]
fn the_goal_falls_back_to_the_workspace_camera_where_the_agent_camera_cannot_see_it() {
    let mut env = pick();
    let model = env.env().sim().data().model().clone();
    let goal = model.geom_id(GOAL_GEOM).unwrap();
    let radius = model.geom_size()[goal.index()][0];
    let sensing = |goal_cameras: &[&str]| Sensing {
        object_cameras: vec!["base_camera".into()],
        goal_cameras: goal_cameras.iter().map(|c| c.to_string()).collect(),
        grasp: GraspSense::Geometry,
        show_goal_marker: true,
    };
    let objects = VisionPerception::task_objects(&env).unwrap();
    let mut fallback = VisionPerception::with_sensing(
        model.clone(),
        objects.clone(),
        &sensing(&["base_camera", "render_camera"]),
    )
    .unwrap();
    let mut agent_only =
        VisionPerception::with_sensing(model.clone(), objects, &sensing(&["base_camera"])).unwrap();
    let mut base = SensorCamera::named(model.clone(), "base_camera", false, true).unwrap();
    let mut workspace = SensorCamera::named(model.clone(), "render_camera", false, true).unwrap();
    let identity = ObsCorrection::identity();
    let mut solver = env.env().solver();
    let mut state = env.reset(1).unwrap();
    fallback.start_episode();
    agent_only.start_episode();
    let mut hidden = 0;
    for _ in 0..env.env().entry().solver_budget {
        let frame = base.capture(&env).unwrap().clone();
        let camera = Camera::of(env.env().sim().data(), base.camera(), N, N);
        let seen = localize_sphere(&frame, &camera, &[goal], radius, "goal").is_ok();
        let frame = workspace.capture(&env).unwrap().clone();
        let camera = Camera::of(env.env().sim().data(), workspace.camera(), N, N);
        let whole = localize_sphere(&frame, &camera, &[goal], radius, "goal")
            .is_ok_and(|e| e.occluded_pixels == 0);
        let perceived = fallback.perceive(&env, &identity).unwrap();
        let stats = fallback.take_stats();
        agent_only.perceive(&env, &identity).unwrap();
        let alone = agent_only.take_stats();
        if !seen && whole {
            hidden += 1;
            assert_eq!(
                stats.goal_by_camera[..2],
                [0, 1],
                "the workspace camera gave it"
            );
            let error = distance(perceived.goal.unwrap(), state.goal.unwrap());
            assert!(
                error < 0.003,
                "goal error {error} m from the workspace camera"
            );
            assert_eq!(
                alone.goal_kept, 1,
                "alone, the agent camera keeps its belief"
            );
        }
        let (outcome, _) = env.step(&solver.act(&state)).unwrap();
        state = env.true_state();
        if outcome.terminated {
            break;
        }
    }
    assert!(
        hidden >= 5,
        "the episode hides the goal from the agent camera ({hidden} steps)"
    );
}

/// The ShiftSpec moves every sensor camera's frames by the same pixels, so the observation
/// operator has one translation, fitted on the agent camera. Phase correlation on each
/// camera's own rendered pairs (source and deployment at the same state) recovers the same
/// shift on the agent, workspace and wrist cameras (measured worst: 0.004 px, over 3 states per
/// camera; the bound is the vision test's for whole-pixel shifts).
#[test]
fn every_sensor_camera_sees_the_same_shift() {
    use csa_core::ident::pixel::{PhaseCorrelation, estimate_translation};
    use eval::deploy::rgb_image;
    let mut spec = source_spec();
    spec.observation = Some(csa_core::spec::ResolvedObservation {
        pixel: [6.0, -4.0],
        appearance: None,
        extrinsic: None,
    });
    let wristcam = EnvOptions {
        robot: Some(tasks::RobotVariant::PandaWristcam),
        ..options()
    };
    let mut worst = 0.0f64;
    for (robot, camera) in [
        (options(), "base_camera"),
        (options(), "render_camera"),
        (wristcam, "hand_camera"),
    ] {
        let mut deployed = ShiftedEnv::make(TASK, robot, &spec).unwrap();
        let model = deployed.env().sim().data().model().clone();
        let mut sensor = SensorCamera::named(model, camera, true, true).unwrap();
        for seed in [0, 3, 7] {
            deployed.reset(seed).unwrap();
            let shifted = rgb_image(sensor.capture(&deployed).unwrap());
            let source = rgb_image(sensor.unshifted());
            let t = estimate_translation(&source, &shifted, &PhaseCorrelation::default()).unwrap();
            let error = ((t.dx - 6.0).powi(2) + (t.dy + 4.0).powi(2)).sqrt();
            eprintln!(
                "{camera} seed {seed}: fitted ({:.3}, {:.3}), error {error:.4} px",
                t.dx, t.dy
            );
            worst = worst.max(error);
        }
    }
    assert!(worst < 0.2, "worst fit error {worst} px");
}

/// The L1 tracker with grasps from geometry, on source episodes: while the cube is held
/// (the contact check, read here for scoring only) and hidden, its belief is carried with the
/// hand and stays near the truth; the perception never read a contact. Measured over these 6
/// episodes (`cargo test --release -p eval --test perception -- --nocapture`): 102 grasped
/// steps, the belief kept on all of them (the fingers hide the cube from the base camera),
/// worst error 2.35 mm. The bound, 5 mm, is a fifth of the success radius: twice the worst,
/// and well below what would lose an episode.
#[test]
fn a_held_cube_is_carried_with_the_hand_while_hidden() {
    let mut env = pick();
    let model = env.env().sim().data().model().clone();
    let sensing = Sensing {
        object_cameras: vec!["base_camera".into()],
        goal_cameras: vec!["base_camera".into(), "render_camera".into()],
        grasp: GraspSense::Geometry,
        show_goal_marker: true,
    };
    let objects = VisionPerception::task_objects(&env).unwrap();
    let mut perception = VisionPerception::with_sensing(model, objects, &sensing).unwrap();
    let identity = ObsCorrection::identity();
    let (mut held, mut kept_held, mut worst) = (0, 0, 0.0f64);
    for seed in 0..6 {
        let mut solver = env.env().solver();
        env.reset(seed).unwrap();
        perception.start_episode();
        for _ in 0..env.env().entry().solver_budget {
            let seen = perception.perceive(&env, &identity).unwrap();
            let stats = perception.take_stats();
            if env.env().evaluate().is_grasped {
                held += 1;
                kept_held += stats.kept;
                let error = distance(seen.objects[0].pos, env.true_state().objects[0].pos);
                worst = worst.max(error);
                assert!(seen.objects[0].touching, "held by geometry while grasped");
            }
            let (outcome, _) = env.step(&solver.act(&seen)).unwrap();
            if outcome.terminated {
                break;
            }
        }
    }
    eprintln!(
        "{held} grasped steps, {kept_held} of them with the belief kept; worst error {:.2} mm",
        1e3 * worst
    );
    assert!(
        kept_held >= held / 4,
        "the hand hides the held cube ({kept_held} of {held})"
    );
    assert!(
        worst < 0.005,
        "worst error of a held cube's belief {worst} m"
    );
}
