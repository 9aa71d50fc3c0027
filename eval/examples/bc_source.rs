//! Trains a BC policy on source PickCube demonstrations and reports its source success:
//! `cargo run --release -p eval --example bc_source -- [thin|deep] [scaffold|nophase] [DEMOS] [EVAL]`.
#![allow(clippy::print_stdout)]

use std::time::Instant;

use csa_core::Correction;
use eval::bc::{self, BcController};
use models::{Architecture, Policy, TrainConfig};
use tasks::{EnvOptions, ShiftedEnv};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let arch = match args.first().map(String::as_str) {
        Some("deep") => Architecture::deep(),
        _ => Architecture::thin(),
    };
    let scaffold = args.get(1).map(String::as_str) != Some("nophase");
    let n_demos: u64 = args.get(2).map_or(Ok(200), |s| s.parse())?;
    let n_eval: u64 = args.get(3).map_or(Ok(100), |s| s.parse())?;
    let task = "PickCube-v1";
    let options = EnvOptions {
        control_mode: tasks::ControlMode::PdEeDeltaPose,
        ..EnvOptions::default()
    };
    let mut env = ShiftedEnv::make(task, options, &eval::deploy::source_spec())?;
    let rule = env.env().entry().phase_rule.filter(|_| scaffold);
    let t = Instant::now();
    let demo_seeds: Vec<u64> = (1_000_000..1_000_000 + n_demos).collect();
    let demos = bc::collect_scripted(&mut env, &Correction::identity(), &demo_seeds)?;
    println!(
        "demos: {}/{} episodes kept, {} steps, {:.1} s",
        demos.kept,
        demos.episodes,
        demos.steps.len(),
        t.elapsed().as_secs_f64()
    );
    if let Some(r) = env.env().entry().phase_rule {
        println!("phase rule agreement {:.3}", demos.phase_agreement(r));
    }
    let data = demos.dataset(rule)?;
    let config = TrainConfig {
        show_progress: true,
        ..TrainConfig::default()
    };
    let t = Instant::now();
    let (policy, report) = Policy::train(&data, &arch, &config, "")?;
    println!(
        "trained {} params in {:.1} s: {report:?}",
        policy.meta().parameters,
        t.elapsed().as_secs_f64()
    );
    let controller = BcController::new(vec![policy], rule)?;
    let t = Instant::now();
    let eval_seeds: Vec<u64> = (0..n_eval).collect();
    let success = bc::success(&mut env, &controller, &eval_seeds)?;
    println!(
        "source success {success:.2} over {n_eval} episodes ({:.1} s)",
        t.elapsed().as_secs_f64()
    );
    Ok(())
}
