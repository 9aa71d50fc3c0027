//! Source success of the scripted solver perceiving from renders, against the same episodes
//! with privileged (projected) perception, with the localization error per episode: the
//! vision stack's own ceiling before any shift.
//!
//! `cargo run --release -p eval --example vision_source -- TASK N_EPISODES`

#![allow(clippy::print_stdout)] // an example reports on the terminal

use eval::deploy::{run_episode_with, source_spec};
use eval::perception::{Perception, StatePerception, VisionPerception};
use tasks::{EnvOptions, ShiftedEnv};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let task = args.first().map_or("StackCube-v1", String::as_str);
    let n: u64 = args.get(1).map_or(20, |v| v.parse().unwrap());
    let options = EnvOptions {
        control_mode: tasks::ControlMode::PdEeDeltaPose,
        ..EnvOptions::default()
    };
    let mut env = ShiftedEnv::make(task, options, &source_spec())?;
    let scene = env.env().sim().data().model().clone();
    let mut vision = VisionPerception::new(scene, VisionPerception::task_objects(&env)?)?;
    let identity = csa_core::Correction::identity();
    let (mut wins_state, mut wins_vision) = (0, 0);
    for seed in 0..n {
        let state = run_episode_with(&mut env, &mut StatePerception, &identity, seed)?;
        let seen = run_episode_with(&mut env, &mut vision, &identity, seed)?;
        let stats = vision.take_stats();
        wins_state += usize::from(state.success);
        wins_vision += usize::from(seen.success);
        println!(
            "episode {seed}: state {} ({} steps), vision {} ({} steps), error {:.2} cm, failures {}/{}",
            state.success,
            state.steps,
            seen.success,
            seen.steps,
            100.0 * stats.mean_error().unwrap_or(f64::NAN),
            stats.kept,
            stats.estimates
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
    for step in 0..env.env().entry().solver_budget {
        let seen = vision.perceive(env, &identity)?;
        let truth = env.true_state();
        let mut line = format!("step {step:3}");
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
        println!("{line}");
        let (outcome, _) = env.step(&solver.act(&seen))?;
        if outcome.terminated {
            println!("success at step {step}");
            break;
        }
    }
    Ok(())
}
