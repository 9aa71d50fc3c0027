//! Control steps per second under uniformly random actions, the loop a side-by-side speed
//! comparison with ManiSkill runs on both simulators (`cargo xtask bench` runs the ManiSkill
//! half, `xtask/maniskill_speed.py`, when `CSA_MANISKILL_PYTHON` names a Python that has
//! it): `episodes` episodes from `env.reset(seed)`, seeds 0, 1, ..., of `steps` control
//! steps each, every action drawn uniformly from [-1, 1] per entry, and after each step the
//! task's state read as an observation (ManiSkill's `env.step` returns its state
//! observation), after one untimed episode. One thread; resets are timed too, as in
//! ManiSkill's loop.
//!
//! ```text
//! cargo run --release -p tasks --example random_steps -- [task] [controller] [episodes] [steps]
//! ```
//! Prints one JSON object as the last line: `{"task", "controller", "steps", "seconds",
//! "steps_per_s"}`.

#![allow(clippy::print_stdout)] // an example reports on the terminal

use std::hint::black_box;
use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tasks::{ControlMode, Env, EnvOptions};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let task = args.get(1).map_or("StackCube-v1", String::as_str);
    let mode = ControlMode::from_name(args.get(2).map_or("pd_ee_delta_pose", String::as_str))?;
    let episodes: u64 = args.get(3).map(|s| s.parse()).transpose()?.unwrap_or(5);
    let steps: usize = args.get(4).map(|s| s.parse()).transpose()?.unwrap_or(100);
    let mut env = Env::make(
        task,
        EnvOptions {
            control_mode: mode,
            ..EnvOptions::default()
        },
    )?;
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut action = vec![0.0; mode.action_dim()];
    let mut episode = |seed: u64| -> Result<(), Box<dyn std::error::Error>> {
        env.reset(seed)?;
        for _ in 0..steps {
            for a in &mut action {
                *a = rng.random_range(-1.0..=1.0);
            }
            black_box(env.step(&action)?);
            black_box(env.state());
        }
        Ok(())
    };
    // One untimed episode first, as ManiSkill's half runs one.
    episode(episodes)?;
    let start = Instant::now();
    for seed in 0..episodes {
        episode(seed)?;
    }
    let seconds = start.elapsed().as_secs_f64();
    let n = episodes as usize * steps;
    println!(
        "{}",
        serde_json::json!({
            "task": task,
            "controller": mode.name(),
            "steps": n,
            "seconds": seconds,
            "steps_per_s": n as f64 / seconds,
        })
    );
    Ok(())
}
