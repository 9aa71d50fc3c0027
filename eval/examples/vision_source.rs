//! Source success of the scripted solver perceiving from renders, against the same episodes
//! with privileged (projected) perception, with the localization error per episode: the
//! vision stack's own ceiling before any shift.
//!
//! `cargo run --release -p eval --example vision_source -- TASK N_EPISODES [ROBOT
//! OBJECT_CAMERAS GOAL_CAMERAS GRASP]`, e.g. `PickCube-v1 12 panda_wristcam
//! base_camera,hand_camera base_camera,hand_camera geometry` for pick-p1's perception (camera
//! lists comma-separated, `-` for none: the goal from the simulator).

#![allow(clippy::print_stdout)] // an example reports on the terminal

use eval::deploy::{run_episode_with, source_spec};
use eval::perception::{GraspSense, Perception, Sensing, StatePerception, VisionPerception};
use tasks::{EnvOptions, RobotVariant, ShiftedEnv};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let task = args.first().map_or("StackCube-v1", String::as_str);
    let n: u64 = args.get(1).map_or(20, |v| v.parse().unwrap());
    let robot = args
        .get(2)
        .map(|r| RobotVariant::from_name(r))
        .transpose()?;
    let list = |k: usize, default: &[&str]| -> Vec<String> {
        match args.get(k).map(String::as_str) {
            Some("-") => Vec::new(),
            Some(l) => l.split(',').map(String::from).collect(),
            None => default.iter().map(|c| c.to_string()).collect(),
        }
    };
    let sensing = Sensing {
        object_cameras: list(3, &["base_camera"]),
        goal_cameras: list(4, &[]),
        grasp: match args.get(5).map(String::as_str) {
            Some("geometry") => GraspSense::Geometry,
            _ => GraspSense::Contact,
        },
        show_goal_marker: true,
    };
    let options = EnvOptions {
        control_mode: tasks::ControlMode::PdEeDeltaPose,
        robot,
        ..EnvOptions::default()
    };
    let mut env = ShiftedEnv::make(task, options, &source_spec())?;
    let scene = env.env().sim().data().model().clone();
    let mut vision =
        VisionPerception::with_sensing(scene, VisionPerception::task_objects(&env)?, &sensing)?;
    let identity = csa_core::Correction::identity();
    let (mut wins_state, mut wins_vision) = (0, 0);
    for seed in 0..n {
        let state = run_episode_with(&mut env, &mut StatePerception, &identity, seed)?;
        let seen = run_episode_with(&mut env, &mut vision, &identity, seed)?;
        let stats = vision.take_stats();
        wins_state += usize::from(state.success);
        wins_vision += usize::from(seen.success);
        println!(
            "episode {seed}: state {} ({} steps), vision {} ({} steps), error {:.2} cm, kept {}/{}, goal error {:.2} cm, goal kept {}/{}",
            state.success,
            state.steps,
            seen.success,
            seen.steps,
            100.0 * stats.mean_error().unwrap_or(f64::NAN),
            stats.kept,
            stats.estimates,
            100.0 * stats.goal_mean_error().unwrap_or(f64::NAN),
            stats.goal_kept,
            stats.goal_estimates,
        );
    }
    println!("success: state {wins_state}/{n}, vision {wins_vision}/{n}");
    if let Ok(seed) = std::env::var("VISION_TRACE") {
        trace(&mut env, &mut vision, seed.parse()?)?;
    }
    Ok(())
}

/// Step by step through one episode (`VISION_TRACE=<seed>`): per object, the estimate's
/// error and why localization failed.
fn trace(
    env: &mut ShiftedEnv,
    vision: &mut VisionPerception,
    seed: u64,
) -> Result<(), Box<dyn std::error::Error>> {
    let mut solver = env.env().solver();
    env.reset(seed)?;
    vision.start_episode();
    let identity = csa_core::ObsCorrection::identity();
    let scene = env.env().sim().data().model().clone();
    let cameras: Vec<String> = std::env::var("TRACE_CAMERAS")
        .map(|c| c.split(',').map(String::from).collect())
        .unwrap_or_default();
    let mut sensors = cameras
        .iter()
        .map(|c| tasks::sensor::SensorCamera::named(scene.clone(), c, false, true))
        .collect::<Result<Vec<_>, _>>()?;
    let objects = VisionPerception::task_objects(env)?;
    for step in 0..env.env().entry().solver_budget {
        let seen = vision.perceive(env, &identity)?;
        let truth = env.true_state();
        let mut line = format!("step {step:3}");
        // Each traced camera's own localization of the first object: error (mm), pixels,
        // occluded pixels, or why it failed.
        for (name, sensor) in cameras.iter().zip(&mut sensors) {
            let frame = sensor.capture(env)?.clone();
            if std::env::var("TRACE_DUMP").is_ok_and(|s| s == step.to_string()) {
                // RGB with the object's pixels (segmentation) and depth edges marked.
                let mut rgb = tasks::sensor::SensorCamera::named(scene.clone(), name, true, true)?;
                let full = rgb.capture(env)?.clone();
                let mut img = image::RgbImage::new(frame.width as u32, frame.height as u32);
                for y in 0..frame.height {
                    for x in 0..frame.width {
                        let i = y * frame.width + x;
                        let mut px = full.rgb_at(x, y);
                        if objects[0]
                            .geoms
                            .iter()
                            .any(|g| g.index() as i32 == frame.segmentation[i])
                        {
                            px = [255, 255, 0];
                        }
                        img.put_pixel(x as u32, y as u32, image::Rgb(px));
                    }
                }
                img.save(format!("/tmp/trace_{name}_{step}.png"))?;
                let cam = vision::Camera::of(
                    env.env().sim().data(),
                    sensor.camera(),
                    frame.width,
                    frame.height,
                );
                let (px, _) = cam.project(truth.objects[0].pos);
                let x = px[0] as usize;
                for y in (0..frame.height).step_by(4) {
                    let i = y * frame.width + x;
                    eprintln!(
                        "  ({x},{y}) seg {} depth {:.3} rgb {:?}",
                        frame.segmentation[i],
                        frame.depth[i],
                        full.rgb_at(x, y)
                    );
                }
            }
            let camera = vision::Camera::of(
                env.env().sim().data(),
                sensor.camera(),
                frame.width,
                frame.height,
            );
            let o = &objects[0];
            let (px, depth) = camera.project(truth.objects[0].pos);
            line += &format!(
                " [{name} sees the centre at ({:.0}, {:.0}), depth {:.3}]",
                px[0], px[1], depth
            );
            line += &match vision::localize_box(&frame, &camera, &o.geoms, o.half_size, o.name) {
                Ok(e) => {
                    let d = (0..3)
                        .map(|i| (e.centre[i] - truth.objects[0].pos[i]).powi(2))
                        .sum::<f64>()
                        .sqrt();
                    format!(
                        " {name}: {:.1} mm {}px occ {}",
                        1e3 * d,
                        e.pixels,
                        e.occluded_pixels
                    )
                }
                Err(e) => format!(" {name}: {}", e.to_string().split(':').next().unwrap_or("")),
            };
        }
        for ((s, t), failed) in seen
            .objects
            .iter()
            .zip(&truth.objects)
            .zip(vision.last_failures())
        {
            let d: Vec<String> = (0..3)
                .map(|i| format!("{:+5.1}", 1e3 * (s.pos[i] - t.pos[i])))
                .collect();
            line += &format!(
                "  {} [{}] mm{}",
                s.name,
                d.join(" "),
                failed.as_ref().map_or(String::new(), |e| format!(" ({e})"))
            );
        }
        if let (Some(g), Some(t)) = (seen.goal, truth.goal) {
            let d: Vec<String> = (0..3)
                .map(|i| format!("{:+5.1}", 1e3 * (g[i] - t[i])))
                .collect();
            let stats = vision.take_stats();
            line += &format!(
                "  goal [{}] mm{} | opening {:.3} held {}",
                d.join(" "),
                if stats.goal_kept > 0 { " (kept)" } else { "" },
                truth.gripper_opening(),
                seen.objects.first().is_some_and(|o| o.touching),
            );
        }
        println!("{line}");
        let (outcome, _) = env.step(&solver.act(&seen))?;
        if outcome.terminated {
            println!("success at step {step}");
            break;
        }
    }
    Ok(())
}
