//! Compares the cost of one environment control step with the raw MuJoCo steps it contains
//! (DESIGN §9: an env step should cost at most 1.1× the raw `mj_step` loop).
//!
//! ```text
//! cargo run --release -p tasks --example step_cost
//! ```

#![allow(clippy::print_stdout)] // an example reports on the terminal

use std::time::Instant;

use tasks::{ControlMode, Env, EnvOptions, registry};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    const STEPS: usize = 2000;
    for entry in registry() {
        for mode in [ControlMode::PdJointDeltaPos, ControlMode::PdEeDeltaPose] {
            let mut env = Env::make(
                entry.name,
                EnvOptions {
                    control_mode: mode,
                    ..EnvOptions::default()
                },
            )?;
            let substeps = env.sim().substeps();
            let mut action = vec![0.0; mode.action_dim()];
            *action.last_mut().expect("gripper entry") = 1.0;
            env.reset(0)?;
            let start = Instant::now();
            for _ in 0..STEPS {
                env.step(&action)?;
            }
            let env_s = start.elapsed().as_secs_f64() / STEPS as f64;
            let ik_failures = env.controller().ik_failures();
            env.reset(0)?;
            let start = Instant::now();
            for _ in 0..STEPS * substeps {
                env.sim_mut().data_mut().step()?;
            }
            let raw_s = start.elapsed().as_secs_f64() / STEPS as f64;
            println!(
                "{} {mode}: env step {:.1} us, {substeps} raw mj_step {:.1} us, ratio {:.3}, ik failures {ik_failures}",
                entry.name,
                env_s * 1e6,
                raw_s * 1e6,
                env_s / raw_s
            );
        }
    }
    Ok(())
}
