//! The vision stack's speed on StackCube's base camera at 128 × 128, one thread (DESIGN §9,
//! issue 12): the sensor render with RGB, depth and segmentation, and with depth and
//! segmentation only (what a vision step renders), a cube's localization, and control steps
//! per second of the same source solver episodes perceiving from renders against the
//! projected-pixel perception. Prints one JSON line; `cargo xtask bench` collects it.
//!
//! `cargo run --release -p eval --example bench_vision [EPISODES]`

#![allow(clippy::print_stdout)] // a benchmark reports on the terminal

use std::time::Instant;

use eval::deploy::{run_episode_with, source_spec};
use eval::perception::{Perception, StatePerception, VisionPerception};
use mujoco::{Frame, RenderOptions, Renderer};
use tasks::shift::{PERCEPTION_CAMERA, PERCEPTION_SIZE};
use tasks::{ControlMode, EnvOptions, ShiftedEnv};
use vision::{Camera, localize_box};

fn per_second(n: usize, f: &mut dyn FnMut()) -> f64 {
    f(); // warm up
    let start = Instant::now();
    for _ in 0..n {
        f();
    }
    n as f64 / start.elapsed().as_secs_f64()
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let episodes: u64 = std::env::args().nth(1).map_or(Ok(8), |v| v.parse())?;
    let options = EnvOptions {
        control_mode: ControlMode::PdEeDeltaPose,
        ..EnvOptions::default()
    };
    let mut env = ShiftedEnv::make("StackCube-v1", options, &source_spec())?;
    env.reset(0)?;
    let model = env.env().sim().data().model().clone();
    let camera_id = model.camera_id(PERCEPTION_CAMERA)?;
    let (n, size) = (300, PERCEPTION_SIZE);
    let mut frame = Frame::new(size, size);
    let data = env.env().sim().data();
    let mut fps = |renderer: &mut Renderer, rgb: bool| {
        let options = RenderOptions {
            rgb,
            ..RenderOptions::default()
        };
        per_second(n, &mut || {
            renderer
                .render(data, camera_id, &options, &mut frame)
                .unwrap();
        })
    };
    let mut sensor = Renderer::sensor(model.clone(), size, size)?;
    let full = fps(&mut sensor, true);
    let lean = fps(&mut sensor, false);
    let mut default = Renderer::new(model.clone(), size, size)?;
    let full_default = fps(&mut default, true);

    let camera = Camera::of(data, camera_id, size, size);
    sensor.render(data, camera_id, &RenderOptions::default(), &mut frame)?;
    let objects = VisionPerception::task_objects(&env)?;
    let localize_per_s = per_second(2000, &mut || {
        localize_box(
            &frame,
            &camera,
            &objects[0].geoms,
            objects[0].half_size,
            objects[0].name,
        )
        .unwrap();
    });

    let identity = csa_core::Correction::identity();
    let mut vision = VisionPerception::new(model, objects)?;
    let mut steps_per_s =
        |perception: &mut dyn Perception| -> Result<f64, Box<dyn std::error::Error>> {
            let (mut steps, start) = (0, Instant::now());
            for seed in 0..episodes {
                steps += run_episode_with(&mut env, perception, &identity, seed)?.steps;
            }
            Ok(steps as f64 / start.elapsed().as_secs_f64())
        };
    let state = steps_per_s(&mut StatePerception)?;
    let seen = steps_per_s(&mut vision)?;
    println!(
        "{{\"render_fps_task_128\": {full:.1}, \"render_fps_task_128_depth_seg\": {lean:.1}, \"render_fps_task_128_default_tessellation\": {full_default:.1}, \"localize_per_s\": {localize_per_s:.0}, \"vision_steps_per_s\": {seen:.1}, \"state_steps_per_s\": {state:.1}}}"
    );
    Ok(())
}
