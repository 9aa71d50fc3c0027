//! Where the dynamics single's own inverse falls short of the exact inverse of the drive
//! shift (`eval::ceiling`), on one seed of a protocol config with the dynamics single set to
//! a setpoint gain and a damping factor, in the config's command space (a TCP delta for
//! `pd_ee_delta_pose`, joint targets for `pd_joint_pos`).
//!
//! For each episode of the single's closed loop: the mean correction each corrected entry of
//! the action needs (`|exact − a|`; TCP deltas in units of the action bound, joint targets in
//! rad), the one the fitted operator gives (`|ours − a|`) and their gap; the one-step drift
//! `z'_shifted − z'_source` under the nominal action per entry of `z` (mm or mrad), the
//! fitted models' error on that drift, and the source model's own error. With `exact`, the
//! loop deploys the exact inverse instead, clipped to the bound: the ceiling table of
//! `docs/CSA_RESIDUAL.md`.
//!
//! `cargo run --release -p eval --example dynamics_gap -- CONFIG SEED GAIN DAMPING [exact]`

#![allow(clippy::print_stdout)] // an example reports on the terminal

use std::path::Path;

use csa_core::{Factor, Mask};
use eval::ceiling::exact_inverse;
use eval::deploy::{CommandSpace, source_spec};
use eval::protocol::Protocol;
use eval::protocol::streams::{Purpose, episode_seeds};
use mujoco::Snapshot;
use tasks::ShiftedEnv;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 4 {
        return Err("usage: dynamics_gap CONFIG SEED GAIN DAMPING [exact]".into());
    }
    let mut protocol = Protocol::load(Path::new(&args[0]))?;
    let seed: u64 = args[1].parse()?;
    let (gain, damping): (f64, f64) = (args[2].parse()?, args[3].parse()?);
    let deploy_exact = args.get(4).is_some_and(|m| m == "exact");
    protocol.spec = protocol
        .spec
        .with_value("dynamics.actuator_gain", gain)?
        .with_value("dynamics.joint_damping", damping)?;
    let scene = protocol.load_scene()?;
    let task = &protocol.common.task;
    let (resolved, fits) = eval::protocol::pipeline::seed_fits(&protocol, seed)?;
    let corrector = csa_core::arms::single(&fits, Factor::Dynamics)?
        .correction
        .dynamics
        .ok_or("the dynamics single fitted no correction")?;
    println!(
        "{task} seed {seed}, gain {gain}, damping {damping}: ridge {:e}, mix {}",
        corrector.ridge(),
        corrector.mix()
    );
    let options = protocol.env_options();
    let space = CommandSpace::of(options.control_mode, fits.coords);
    if space == CommandSpace::TcpDrive {
        return Err(
            "dynamics_gap compares corrections in command coordinates; this config's \
                    dynamics_coords is drive"
                .into(),
        );
    }
    let mut shifted = ShiftedEnv::with_source(
        task,
        scene.clone(),
        options.clone(),
        &resolved.masked(Mask::DYNAMICS),
    )?;
    let mut source = ShiftedEnv::with_source(task, scene, options, &source_spec())?;
    // An action as the controller executes it, in the units the table reports: TCP
    // positions clamped and the rotation scaled to the bound's norm; joint targets as they
    // are.
    let bounded = |v: &[f64]| match space {
        CommandSpace::Joint => v.to_vec(),
        CommandSpace::Tcp | CommandSpace::TcpDrive => {
            let (dp, dr) = tasks::controller::ee_delta(v);
            let mut out = v.to_vec();
            for i in 0..3 {
                out[i] = dp[i] / tasks::controller::EE_POS_LIMIT;
                out[i + 3] = dr[i] / tasks::controller::EE_ROT_LIMIT;
            }
            out
        }
    };
    let (dim, corrected) = (space.state_dim(), space.corrected_dim());
    let (mut wins, mut over, mut total_steps) = (0, 0, 0);
    let episodes = episode_seeds(seed, Purpose::Episodes, protocol.common.episodes_per_mix);
    for &episode in &episodes {
        let mut state = shifted.reset(episode)?;
        // A task whose scene changes per episode (the peg) needs it in the source too.
        source.env_mut().configure(episode)?;
        let mut solver = shifted.env().solver();
        let (mut need, mut ours_c, mut gap) = (
            vec![0.0; corrected],
            vec![0.0; corrected],
            vec![0.0; corrected],
        );
        let (mut drift, mut drift_err, mut source_err) =
            (vec![0.0; dim], vec![0.0; dim], vec![0.0; dim]);
        let (mut steps, mut success) = (0, false);
        for _ in 0..shifted.env().entry().solver_budget {
            let a = solver.act(&state);
            let z = space.flatten(&state);
            // The drift under the nominal action, and what the fitted models say it is.
            let snapshot = Snapshot::capture(shifted.env().sim().data());
            source.restore(&snapshot, state.elapsed_steps)?;
            source.step(&a)?;
            let z_source = space.flatten(&source.true_state());
            shifted.step(&a)?;
            let z_shifted = space.flatten(&shifted.true_state());
            shifted.restore(&snapshot, state.elapsed_steps)?;
            let (p_source, p_shifted) = (
                corrector.source().predict(&z, &a),
                corrector.shifted().predict(&z, &a),
            );
            for i in 0..dim {
                let actual = z_shifted[i] - z_source[i];
                drift[i] += actual.abs();
                drift_err[i] += (actual - (p_shifted[i] - p_source[i])).abs();
                source_err[i] += (z_source[i] - p_source[i]).abs();
            }
            let ours = corrector.correct(&z, &a);
            let exact = exact_inverse(&shifted, &state, &a, gain, damping)?;
            over += usize::from(exact.bound_ratio > 1.0 + 1e-9);
            let (b_a, b_ours, b_exact) = (bounded(&a), bounded(&ours), bounded(&exact.action));
            for i in 0..corrected {
                need[i] += (b_exact[i] - b_a[i]).abs();
                ours_c[i] += (b_ours[i] - b_a[i]).abs();
                gap[i] += (b_ours[i] - b_exact[i]).abs();
            }
            steps += 1;
            // Both go to the controller unclipped, as the protocol's corrections do.
            let (outcome, _) = shifted.step(if deploy_exact { &exact.action } else { &ours })?;
            state = shifted.true_state();
            if outcome.terminated {
                success = outcome.evaluation.success;
                break;
            }
        }
        wins += usize::from(success);
        total_steps += steps;
        let n = steps as f64;
        let act = |v: &[f64]| {
            v.iter()
                .map(|x| format!("{:6.3}", x / n))
                .collect::<Vec<_>>()
                .join(" ")
        };
        let per_z = |v: &[f64]| {
            v.iter()
                .map(|x| format!("{:6.2}", 1e3 * x / n))
                .collect::<Vec<_>>()
                .join(" ")
        };
        println!(
            "episode {episode}: success {success}, {steps} steps\n  \
             |exact − a|    {}\n  |ours − a|     {}\n  |ours − exact| {}\n  \
             drift          {}\n  drift error    {}\n  source error   {}",
            act(&need),
            act(&ours_c),
            act(&gap),
            per_z(&drift),
            per_z(&drift_err),
            per_z(&source_err)
        );
    }
    println!(
        "seed {seed}: {} {wins}/{}; the exact inverse was past the bound on {over}/{total_steps} steps",
        if deploy_exact {
            "exact inverse"
        } else {
            "own inverse"
        },
        episodes.len()
    );
    Ok(())
}
