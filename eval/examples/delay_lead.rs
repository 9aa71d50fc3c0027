//! How well the delay lead restores the delay single, on one seed of a delay protocol config:
//! the fitted delay and `(ridge, mix)`, then the single's closed-loop success with no
//! correction, the lead alone, the lead with the single's residual (its own inverse), and
//! the lead with a perfect predictor (the deployment itself, stepped ahead on a copy through
//! the commands in flight): the ceiling of any lead. Also the lead's mean prediction error
//! of the TCP position (mm) against that perfect prediction. The own inverse's lead is the
//! config's: rolled, or with `identify.direct_lead` one prediction through all the commands in
//! flight, or with `identify.simulator_lead` the source simulator (then only the closed-loop
//! lines are printed).
//!
//! `cargo run --release -p eval --example delay_lead -- CONFIG SEED`

#![allow(clippy::print_stdout)] // an example reports on the terminal

use std::path::Path;

use csa_core::identify::LeadModel;
use csa_core::{Correction, Factor, Mask};
use eval::deploy::{flatten, run_episode, unflatten};
use eval::protocol::Protocol;
use eval::protocol::streams::{Purpose, episode_seeds};
use tasks::ShiftedEnv;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 2 {
        return Err("usage: delay_lead CONFIG SEED".into());
    }
    let protocol = Protocol::load(Path::new(&args[0]))?;
    let seed: u64 = args[1].parse()?;
    let scene = protocol.load_scene()?;
    let task = &protocol.common.task;
    let (resolved, fits) = eval::protocol::pipeline::seed_fits(&protocol, seed)?;
    println!(
        "{task} seed {seed}: delay {:?}, ridge {:e}, mix {}",
        fits.delay, fits.dynamics_choice.ridge, fits.dynamics_choice.mix
    );
    let mut env = ShiftedEnv::with_source(
        task,
        scene.clone(),
        protocol.env_options(),
        &resolved.masked(Mask::DYNAMICS),
    )?;
    let episodes = episode_seeds(seed, Purpose::Episodes, protocol.common.episodes_per_mix);
    let own = csa_core::arms::single(&fits, Factor::Dynamics)?.correction;
    let mut lead_only = own.clone();
    lead_only.dynamics = None;
    let mut residual_only = own.clone();
    residual_only.delay_lead = None;
    for (name, correction) in [
        ("zero shot", Correction::identity()),
        ("lead only", lead_only.clone()),
        ("residual only", residual_only),
        ("lead + residual", own),
    ] {
        let wins: usize = episodes
            .iter()
            .map(|&e| run_episode(&mut env, &correction, e).map(|ep| usize::from(ep.success)))
            .sum::<Result<usize, _>>()?;
        println!("{name:>16}: {wins} / {}", episodes.len());
    }
    // The perfect lead: step a copy of the deployment through what is in flight.
    let lead = lead_only.delay_lead.clone().ok_or("no delay measured")?;
    if lead.model == LeadModel::Simulator {
        println!("the lead is the source simulator (identify.simulator_lead): no model to compare");
        return Ok(());
    }
    // A rolled lead's one-step model; a direct lead has none, so its one-step lines are left
    // out rather than printed as zero.
    let one_step = match &lead.model {
        LeadModel::Rolled(model) => Some(model),
        _ => None,
    };
    for full in [false, true] {
        let mut wins = 0;
        let (mut err, mut n) = (0.0, 0usize);
        let (mut one_err, mut moved) = (0.0, 0.0);
        for &e in &episodes {
            let mut solver = env.env().solver();
            let mut state = env.reset(e)?;
            let mut twin = ShiftedEnv::with_source(
                task,
                scene.clone(),
                protocol.env_options(),
                &resolved.masked(Mask::DYNAMICS),
            )?;
            twin.reset(e)?;
            let mut episode = lead_only.start_episode();
            for _ in 0..env.env().entry().solver_budget {
                let snapshot = env.capture();
                twin.restore_deployment(&snapshot)?;
                let first = snapshot.in_flight[0].clone();
                twin.step(&[0.0; 7])?;
                let one = flatten(&twin.true_state());
                let z0 = flatten(&state);
                if let Some(model) = one_step {
                    let p1 = model.predict(&z0, &first);
                    one_err += (0..3).map(|i| (p1[i] - one[i]).powi(2)).sum::<f64>().sqrt();
                }
                moved += (0..3).map(|i| (z0[i] - one[i]).powi(2)).sum::<f64>().sqrt();
                for _ in 1..lead.steps {
                    twin.step(&[0.0; 7])?;
                }
                let truth = twin.true_state();
                let z = flatten(&state);
                let predicted = lead_only.lead_state(&episode, &z)?;
                let tz = flatten(&truth);
                err += (0..3)
                    .map(|i| (predicted[i] - tz[i]).powi(2))
                    .sum::<f64>()
                    .sqrt();
                n += 1;
                let action = if full {
                    solver.act(&truth)
                } else {
                    solver.act(&unflatten(&state, &tz))
                };
                let _ = lead_only.step(&mut episode, &predicted, &action, &csa_core::CommandChart);
                let (outcome, _) = env.step(&action)?;
                state = env.true_state();
                if outcome.terminated {
                    wins += usize::from(outcome.evaluation.success);
                    break;
                }
            }
        }
        println!(
            "    perfect lead ({}): {wins} / {}",
            if full { "whole state" } else { "TCP only" },
            episodes.len()
        );
        print!(
            "source-model lead TCP error vs truth: {:.2} mm",
            1e3 * err / n as f64
        );
        match one_step {
            Some(_) => println!(
                "; one step: {:.2} mm of {:.2} mm moved",
                1e3 * one_err / n as f64,
                1e3 * moved / n as f64
            ),
            None => println!(),
        }
    }
    // The deployed own inverse, with its lead's prediction error against the deployment
    // stepped ahead on a copy through what is really in flight.
    let own = csa_core::arms::single(&fits, Factor::Dynamics)?.correction;
    let (mut wins, mut err, mut n) = (0, 0.0, 0usize);
    for &e in &episodes {
        let mut solver = env.env().solver();
        let mut state = env.reset(e)?;
        let mut twin = ShiftedEnv::with_source(
            task,
            scene.clone(),
            protocol.env_options(),
            &resolved.masked(Mask::DYNAMICS),
        )?;
        twin.reset(e)?;
        let mut episode = own.start_episode();
        for _ in 0..env.env().entry().solver_budget {
            twin.restore_deployment(&env.capture())?;
            for _ in 0..lead.steps {
                twin.step(&[0.0; 7])?;
            }
            let tz = flatten(&twin.true_state());
            let z = flatten(&state);
            let predicted = own.lead_state(&episode, &z)?;
            err += (0..3)
                .map(|i| (predicted[i] - tz[i]).powi(2))
                .sum::<f64>()
                .sqrt();
            n += 1;
            let action = solver.act(&unflatten(&state, &predicted));
            let command = own
                .step(&mut episode, &predicted, &action, &csa_core::CommandChart)
                .command;
            let (outcome, _) = env.step(&command)?;
            state = env.true_state();
            if outcome.terminated {
                wins += usize::from(outcome.evaluation.success);
                break;
            }
        }
    }
    println!(
        "own inverse: {wins} / {}, its lead's TCP error {:.2} mm",
        episodes.len(),
        1e3 * err / n as f64
    );
    let Some(one_step) = one_step else {
        return Ok(());
    };
    // An affine model fitted on noise-free source solver episodes (other seeds), for comparison.
    let mut samples: Vec<(Vec<f64>, Vec<f64>, Vec<f64>)> = Vec::new();
    {
        let mut source = ShiftedEnv::with_source(
            task,
            scene.clone(),
            protocol.env_options(),
            &eval::deploy::source_spec(),
        )?;
        for e in 1000..1008u64 {
            let mut solver = source.env().solver();
            let mut state = source.reset(e)?;
            for _ in 0..source.env().entry().solver_budget {
                let action = solver.act(&state);
                let z = flatten(&state);
                let (outcome, _) = source.step(&action)?;
                state = source.true_state();
                samples.push((z, action, flatten(&state)));
                if outcome.terminated {
                    break;
                }
            }
        }
    }
    let clean = csa_core::ident::dynamics::DynamicsModel::fit_ridge(
        samples.iter().map(|(z, a, n)| (&z[..], &a[..], &n[..])),
        13,
        7,
        1e-6,
    )?;
    // The source model's one-step error on the source solver's own episodes.
    let mut source = ShiftedEnv::with_source(
        task,
        scene.clone(),
        protocol.env_options(),
        &eval::deploy::source_spec(),
    )?;
    let (mut err, mut moved, mut n) = (0.0, 0.0, 0usize);
    let mut clean_err = 0.0;
    for &e in &episodes {
        let mut solver = source.env().solver();
        let mut state = source.reset(e)?;
        for _ in 0..source.env().entry().solver_budget {
            let action = solver.act(&state);
            let z = flatten(&state);
            let p = one_step.predict(&z, &action);
            let q = clean.predict(&z, &action);
            let (outcome, _) = source.step(&action)?;
            state = source.true_state();
            let next = flatten(&state);
            err += (0..3).map(|i| (p[i] - next[i]).powi(2)).sum::<f64>().sqrt();
            clean_err += (0..3).map(|i| (q[i] - next[i]).powi(2)).sum::<f64>().sqrt();
            moved += (0..3).map(|i| (z[i] - next[i]).powi(2)).sum::<f64>().sqrt();
            n += 1;
            if outcome.terminated {
                break;
            }
        }
    }
    println!(
        "source model on source episodes: one-step TCP error {:.2} mm (fitted on clean episodes: {:.2} mm) of {:.2} mm moved",
        1e3 * err / n as f64,
        1e3 * clean_err / n as f64,
        1e3 * moved / n as f64
    );
    Ok(())
}
