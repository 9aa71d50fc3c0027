//! Runs each task's scripted solver over many seeds and prints the success rate.
//!
//! ```text
//! cargo run --release -p tasks --example solve -- [n_seeds] [budget] [task|all] [mode|all] [first_seed]
//! ```
//! Defaults: 100 seeds from `first_seed` = 0, each task's registered solver budget (pass 0 for it), every
//! task, every control mode.

#![allow(clippy::print_stdout)] // an example reports on the terminal

use std::time::Instant;

use tasks::run_episode;
use tasks::{ControlMode, Env, EnvOptions, registry};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let n_seeds: u64 = args.get(1).map(|s| s.parse()).transpose()?.unwrap_or(100);
    let budget_arg: usize = args.get(2).map(|s| s.parse()).transpose()?.unwrap_or(0);
    let only_task = args.get(3).filter(|s| s.as_str() != "all").cloned();
    let only_mode = args
        .get(4)
        .filter(|s| s.as_str() != "all")
        .map(|s| ControlMode::from_name(s))
        .transpose()?;
    let first_seed: u64 = args.get(5).map(|s| s.parse()).transpose()?.unwrap_or(0);
    println!(
        "task | mode | seeds | budget | success | within max_episode_steps | mean steps to success | max | wall s"
    );
    for entry in registry() {
        if only_task.as_deref().is_some_and(|t| t != entry.name) {
            continue;
        }
        for mode in [
            ControlMode::PdEeDeltaPose,
            ControlMode::PdJointDeltaPos,
            ControlMode::PdJointPos,
        ] {
            if only_mode.is_some_and(|m| m != mode) {
                continue;
            }
            let budget = if budget_arg == 0 {
                entry.solver_budget
            } else {
                budget_arg
            };
            let start = Instant::now();
            let mut env = Env::make(
                entry.name,
                EnvOptions {
                    control_mode: mode,
                    ..EnvOptions::default()
                },
            )?;
            let mut solver = env.solver();
            let (mut ok, mut ok50, mut steps, mut max_steps) = (0, 0, 0, 0);
            let mut failed = Vec::new();
            for seed in first_seed..first_seed + n_seeds {
                let r = run_episode(&mut env, solver.as_mut(), seed, budget)?;
                if let Some(s) = r.success_step {
                    ok += 1;
                    steps += s;
                    max_steps = max_steps.max(s);
                    if s <= env.max_episode_steps() {
                        ok50 += 1;
                    }
                } else {
                    failed.push((seed, r.final_phase.name()));
                }
            }
            println!(
                "{} | {} | {} | {} | {:.2} | {:.2} | {:.1} | {} | {:.1}",
                entry.name,
                mode,
                n_seeds,
                budget,
                ok as f64 / n_seeds as f64,
                ok50 as f64 / n_seeds as f64,
                steps as f64 / ok.max(1) as f64,
                max_steps,
                start.elapsed().as_secs_f64()
            );
            if !failed.is_empty() {
                println!("  failed (seed, phase): {failed:?}");
            }
        }
    }
    Ok(())
}
