//! Task-scene benchmarks for `cargo xtask bench` (DESIGN §9), one thread: per task, the
//! scripted solver's episodes with `pd_ee_delta_pose`, timed through `Env::step`, then the
//! same episodes' recorded MuJoCo inputs (controls and applied forces of every physics step)
//! replayed through bare `mj_step` from the same start, timed again. The arm drive moves the
//! arm joints after each MuJoCo step (`tasks::sim`), so the replay copies the recorded qpos
//! back after each step: it follows the same trajectory, contacts included, at the cost of a
//! copy of a few dozen numbers.
//!
//! ```text
//! cargo run --release -p tasks --example bench_tasks -- [n_episodes] [task|all]
//! ```
//! Prints one JSON object as the last line: `{"<task>": {"scene", "env_steps_per_s", "raw_steps_per_s",
//! "env_vs_raw", "episode_ms", "control_steps", "physics_steps_per_control"}}`.

#![allow(clippy::print_stdout)] // an example reports on the terminal

use std::hint::black_box;
use std::time::Instant;

use mujoco::Snapshot;
use tasks::run_episode;
use tasks::{ControlMode, Env, EnvOptions, registry};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let episodes: u64 = args.get(1).map(|s| s.parse()).transpose()?.unwrap_or(20);
    let only = args.get(2).filter(|s| s.as_str() != "all").cloned();
    let mut out = Vec::new();
    for entry in registry() {
        if only.as_deref().is_some_and(|t| t != entry.name) {
            continue;
        }
        let options = EnvOptions {
            control_mode: ControlMode::PdEeDeltaPose,
            ..EnvOptions::default()
        };
        let mut env = Env::make(entry.name, options)?;
        let mut solver = env.solver();
        // Timed: whole solver episodes through the env (reset, IK, drive, physics, success).
        let mut control_steps = 0;
        let start = Instant::now();
        for seed in 0..episodes {
            let r = run_episode(&mut env, solver.as_mut(), seed, entry.solver_budget)?;
            control_steps += r.steps;
        }
        let env_s = start.elapsed().as_secs_f64();

        // Recorded: the same episodes' per-physics-step inputs, and their start states.
        let substeps = env.sim().substeps();
        let mut starts = Vec::new();
        let mut inputs: Vec<Vec<[Vec<f64>; 3]>> = Vec::new();
        for seed in 0..episodes {
            let mut state = env.reset(seed)?;
            solver.reset();
            starts.push(Snapshot::capture(env.sim().data()));
            let mut log = Vec::new();
            let budget = entry.solver_budget;
            for _ in 0..budget {
                let action = solver.act(&state);
                let targets = env
                    .controller()
                    .clone()
                    .targets(&action, &env.sim().arm_qpos())?;
                env.sim_mut().set_targets(&targets);
                let sim = env.sim_mut();
                for _ in 0..substeps {
                    sim.physics_step()?;
                    let d = sim.data();
                    log.push([
                        d.ctrl().to_vec(),
                        d.qfrc_applied().to_vec(),
                        d.qpos().to_vec(),
                    ]);
                }
                state = env.state();
                if env.evaluate().success {
                    break;
                }
            }
            inputs.push(log);
        }
        // Timed: bare mj_step over the recorded inputs, each episode in the scene configured
        // for it (PegInsertionSide's sizes change per episode; a state restored into another
        // episode's sizes starts inside the box and diverges). The configuring is not timed.
        let mut raw_physics_steps = 0;
        let mut raw_s = 0.0;
        for (seed, (snapshot, log)) in (0..episodes).zip(starts.iter().zip(&inputs)) {
            env.configure(seed)?;
            let data = env.sim_mut().data_mut();
            snapshot.restore(data)?;
            let start = Instant::now();
            for [ctrl, applied, qpos] in log {
                data.ctrl_mut().copy_from_slice(ctrl);
                data.qfrc_applied_mut().copy_from_slice(applied);
                data.step()?;
                data.qpos_mut().copy_from_slice(qpos);
                raw_physics_steps += 1;
            }
            raw_s += start.elapsed().as_secs_f64();
            black_box(data.qpos()[0]);
        }
        let raw_control_steps = raw_physics_steps as f64 / substeps as f64;
        let env_rate = control_steps as f64 / env_s;
        let raw_rate = raw_control_steps / raw_s;
        eprintln!(
            "{}: {control_steps} control steps in {env_s:.2} s ({env_rate:.0}/s); raw mj_step {raw_rate:.0} control steps/s",
            entry.name
        );
        // JSON by hand: the numbers are finite and the names need no escaping.
        out.push(format!(
            "\"{}\": {{\"scene\": \"tasks/assets/{}\", \"env_steps_per_s\": {env_rate}, \"raw_steps_per_s\": {raw_rate}, \
             \"env_vs_raw\": {}, \"episode_ms\": {}, \"control_steps\": {control_steps}, \
             \"physics_steps_per_control\": {substeps}}}",
            entry.name,
            entry.scene,
            env_rate / raw_rate,
            1e3 * env_s / episodes as f64,
        ));
    }
    println!("{{{}}}", out.join(", "));
    Ok(())
}
