//! Measures cheaper physics settings against the adopted ones (issue: "cheaper physics,
//! measured"). For each candidate `<option>` setting, applied to every task's loaded scene:
//!
//! - scripted-solver success on `n` seeds per task and controller, and success within
//!   ManiSkill's 50 control steps;
//! - the held cube's creep in the hand over a 3 s transport (PickCube: grasp and lift with the
//!   solver, then 60 control steps of back-and-forth motion with the gripper closed; the cube's
//!   displacement in the TCP frame from the start to the end of the transport);
//! - the exact-replay check (snapshot, 20 steps, restore, the same 20 steps: bit-identical);
//! - the conformance numbers against the recorded ManiSkill responses;
//! - control steps per second of StackCube solver episodes (one thread).
//!
//! ```text
//! cargo run --release -p eval --example physics_candidates -- [n_seeds] [candidate ...]
//! ```

#![allow(clippy::print_stdout)] // an example reports on the terminal

use std::sync::Arc;
use std::time::Instant;

use mujoco::{Model, Snapshot, SolverOptions};
use nalgebra::Vector3;
use tasks::run_episode;
use tasks::solver::Phase;
use tasks::{ControlMode, Env, EnvOptions, TaskError, registry, task_entry};

#[derive(Debug, Clone)]
struct Candidate {
    name: &'static str,
    timestep: f64,
    iterations: usize,
    tolerance: f64,
    noslip: usize,
    /// Finger armature (kg); `None` keeps the scene's.
    finger_armature: Option<f64>,
}

const fn candidate(
    name: &'static str,
    timestep: f64,
    iterations: usize,
    tolerance: f64,
    noslip: usize,
    finger_armature: Option<f64>,
) -> Candidate {
    Candidate {
        name,
        timestep,
        iterations,
        tolerance,
        noslip,
        finger_armature,
    }
}

const CANDIDATES: &[Candidate] = &[
    candidate("current", 0.005, 50, 1e-10, 10, None),
    candidate("tol1e-8", 0.005, 50, 1e-8, 10, None),
    candidate("tol1e-6", 0.005, 50, 1e-6, 10, None),
    candidate("iter20", 0.005, 20, 1e-10, 10, None),
    candidate("iter10", 0.005, 10, 1e-10, 10, None),
    candidate("noslip5", 0.005, 50, 1e-10, 5, None),
    candidate("noslip2", 0.005, 50, 1e-10, 2, None),
    candidate("noslip0", 0.005, 50, 1e-10, 0, None),
    candidate("100Hz", 0.01, 50, 1e-10, 10, None),
    candidate("100Hz-arm0.05", 0.01, 50, 1e-10, 10, Some(0.05)),
    candidate("combo-tol1e-6-iter10-noslip2", 0.005, 10, 1e-6, 2, None),
    candidate("combo-tol1e-6-iter10-noslip5", 0.005, 10, 1e-6, 5, None),
    candidate("combo-tol1e-6-iter20-noslip5", 0.005, 20, 1e-6, 5, None),
];

fn edit_for(c: &Candidate) -> impl Fn(&mut Model) -> Result<(), TaskError> + Sync + '_ {
    move |model: &mut Model| {
        model.set_solver_options(&SolverOptions {
            timestep: c.timestep,
            iterations: c.iterations,
            tolerance: c.tolerance,
            noslip_iterations: c.noslip,
        })?;
        if let Some(a) = c.finger_armature {
            for name in ["panda_finger_joint1", "panda_finger_joint2"] {
                let j = model.joint_id(name)?;
                let dof = model.joint_dof_adr(j);
                model.dof_armature_mut()[dof] = a;
            }
            model.recompute_constants()?;
        }
        Ok(())
    }
}

fn env_for(c: &Candidate, task: &str, mode: ControlMode) -> Result<Env, TaskError> {
    let mut model = task_entry(task)?.load_model()?;
    edit_for(c)(&mut model)?;
    Env::with_model(
        task,
        Arc::new(model),
        EnvOptions {
            control_mode: mode,
            ..EnvOptions::default()
        },
    )
}

/// (success, success within 50 steps) over `seeds`, per task and mode.
fn success(c: &Candidate, seeds: u64) -> Result<Vec<(String, f64, f64)>, TaskError> {
    let mut out = Vec::new();
    for entry in registry() {
        for mode in ControlMode::ALL {
            let mut env = env_for(c, entry.name, mode)?;
            let mut solver = env.solver();
            let (mut ok, mut ok50) = (0, 0);
            for seed in 0..seeds {
                let r = match run_episode(&mut env, solver.as_mut(), seed, entry.solver_budget) {
                    Ok(r) => r,
                    Err(_) => continue, // a diverged episode is a failure
                };
                ok += usize::from(r.success);
                ok50 += usize::from(r.success_step.is_some_and(|s| s <= 50));
            }
            out.push((
                format!("{} {}", entry.name, mode.name()),
                ok as f64 / seeds as f64,
                ok50 as f64 / seeds as f64,
            ));
        }
    }
    Ok(out)
}

/// Mean and max creep (mm) of the held PickCube cube in the TCP frame over a 3 s transport.
fn creep(c: &Candidate, seeds: u64) -> Result<(f64, f64, usize), TaskError> {
    let mut env = env_for(c, "PickCube-v1", ControlMode::PdEeDeltaPose)?;
    let mut solver = env.solver();
    let mut creeps = Vec::new();
    for seed in 0..seeds {
        let mut state = env.reset(seed)?;
        solver.reset();
        let mut lifted = false;
        for _ in 0..80 {
            let action = solver.act(&state);
            env.step(&action)?;
            state = env.state();
            if solver.phase() == Phase::Move {
                lifted = true;
                break;
            }
        }
        if !lifted {
            continue;
        }
        let in_hand = |env: &Env| {
            let tcp = env.sim().tcp_pose();
            let (objects, _) = env.task().objects(env.sim());
            tcp.inverse_transform_point(&objects[0].pos.into()).coords
        };
        let start: Vector3<f64> = in_hand(&env);
        for k in 0..60 {
            let t = k as f64 * std::f64::consts::TAU / 20.0;
            let action = [0.3 * t.sin(), 0.3 * t.cos(), 0.0, 0.0, 0.0, 0.0, -1.0];
            env.step(&action)?;
        }
        creeps.push(1e3 * (in_hand(&env) - start).norm());
    }
    let n = creeps.len();
    let mean = creeps.iter().sum::<f64>() / n.max(1) as f64;
    let max = creeps.iter().copied().fold(0.0, f64::max);
    Ok((mean, max, n))
}

/// Snapshot after 20 solver steps, 20 more, restore, the same 20 again: bit-identical?
fn exact_replay(c: &Candidate) -> Result<bool, TaskError> {
    let mut env = env_for(c, "StackCube-v1", ControlMode::PdEeDeltaPose)?;
    let mut solver = env.solver();
    let mut state = env.reset(5)?;
    for _ in 0..20 {
        let a = solver.act(&state);
        env.step(&a)?;
        state = env.state();
    }
    let snapshot = Snapshot::capture(env.sim().data());
    let mut actions = Vec::new();
    let mut first = Vec::new();
    for _ in 0..20 {
        let a = solver.act(&state);
        env.step(&a)?;
        state = env.state();
        first.push(env.sim().data().qpos().to_vec());
        actions.push(a);
    }
    let mut ok = true;
    for with_forward in [false, true] {
        if with_forward {
            env.restore(&snapshot, 20)?;
        } else {
            snapshot.restore(env.sim_mut().data_mut())?;
        }
        for (k, (a, q)) in actions.iter().zip(&first).enumerate() {
            env.step(a)?;
            if env.sim().data().qpos() != q.as_slice() {
                eprintln!(
                    "{}: replay (forward {with_forward}) differs at step {k}",
                    c.name
                );
                ok = false;
                break;
            }
        }
    }
    Ok(ok)
}

/// StackCube solver episodes' control steps per second.
fn steps_per_s(c: &Candidate) -> Result<f64, TaskError> {
    let mut env = env_for(c, "StackCube-v1", ControlMode::PdEeDeltaPose)?;
    let mut solver = env.solver();
    let budget = env.entry().solver_budget;
    let mut steps = 0;
    let start = Instant::now();
    for seed in 0..20 {
        steps += run_episode(&mut env, solver.as_mut(), seed, budget)?.steps;
    }
    Ok(steps as f64 / start.elapsed().as_secs_f64())
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    // `speed` as the seed count times each candidate's StackCube episodes only, alternating
    // the candidates over five rounds and taking medians, so that other load hits all alike.
    if args.get(1).map(String::as_str) == Some("speed") {
        let chosen: Vec<&Candidate> = CANDIDATES
            .iter()
            .filter(|c| args.len() <= 2 || args[2..].iter().any(|a| a == c.name))
            .collect();
        let mut rates = vec![Vec::new(); chosen.len()];
        for _ in 0..5 {
            for (i, c) in chosen.iter().enumerate() {
                rates[i].push(steps_per_s(c)?);
            }
        }
        println!("| candidate | StackCube control steps/s (median of 5) |\n|---|---|");
        for (c, mut r) in chosen.iter().zip(rates) {
            r.sort_by(f64::total_cmp);
            println!("| {} | {:.0} |", c.name, r[2]);
        }
        return Ok(());
    }
    let seeds: u64 = args.get(1).map(|s| s.parse()).transpose()?.unwrap_or(100);
    let only: Vec<&str> = args.iter().skip(2).map(String::as_str).collect();
    let reference = eval::conformance::read_reference(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../tests/data/maniskill_pickcube_response.json"),
    )?;
    println!(
        "| candidate | dt | iter | tol | noslip | min solver success | min within 50 | creep mean / max (mm, n) | exact replay | conformance TCP small / large (mm) | StackCube steps/s |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|");
    for c in CANDIDATES {
        if !only.is_empty() && !only.contains(&c.name) {
            continue;
        }
        let rates = success(c, seeds)?;
        let min = rates.iter().map(|r| r.1).fold(1.0, f64::min);
        let min50 = rates.iter().map(|r| r.2).fold(1.0, f64::min);
        let worst = rates
            .iter()
            .filter(|r| r.1 < 0.98)
            .map(|r| format!("{} {:.2}", r.0, r.1))
            .collect::<Vec<_>>();
        let (creep_mean, creep_max, creep_n) = creep(c, 10)?;
        let exact = exact_replay(c)?;
        let edit = edit_for(c);
        let conf = eval::conformance::run_with(&reference, Some(&edit))?;
        let tcp = |kind: &str| {
            conf.groups
                .iter()
                .filter(|g| g.kind == kind)
                .map(|g| g.max_tcp_err_mm)
                .fold(0.0, f64::max)
        };
        let rate = steps_per_s(c)?;
        println!(
            "| {} | {} | {} | {:e} | {} | {min:.2} | {min50:.2} | {creep_mean:.2} / {creep_max:.2} ({creep_n}) | {exact} | {:.1} / {:.1} | {rate:.0} |",
            c.name,
            c.timestep,
            c.iterations,
            c.tolerance,
            c.noslip,
            tcp("small"),
            tcp("large")
        );
        if !worst.is_empty() {
            println!("|  below 0.98: {} |", worst.join(", "));
        }
    }
    Ok(())
}
