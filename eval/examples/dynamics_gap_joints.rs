//! `dynamics_gap` for a protocol in joint space (`peg-joint8`): where the dynamics single's
//! own inverse falls short of the exact inverse of a setpoint-gain error, which in
//! `pd_joint_pos` is each joint target over the gain.
//!
//! For each episode of the single's closed loop: the mean correction each joint target
//! needs (`|exact − a|`, rad) and the gap of the fitted one (`|ours − exact|`); the one-step
//! drift `z'_shifted − z'_source` under the nominal action per entry of the joint-space `z`
//! (mrad), the fitted models' error on that drift, and the source model's own error. With
//! `exact`, the loop deploys the exact inverse instead.
//!
//! `cargo run --release -p eval --example dynamics_gap_joints -- CONFIG SEED GAIN [exact]`

#![allow(clippy::print_stdout)] // an example reports on the terminal

use std::path::Path;

use csa_core::{Factor, Mask};
use eval::deploy::{CommandSpace, JOINT_STATE_DIM, source_spec};
use eval::protocol::Protocol;
use eval::protocol::streams::{Purpose, episode_seeds};
use mujoco::Snapshot;
use tasks::ShiftedEnv;
use tasks::kinematics::ARM_DOF;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 3 {
        return Err("usage: dynamics_gap_joints CONFIG SEED GAIN [exact]".into());
    }
    let mut protocol = Protocol::load(Path::new(&args[0]))?;
    if CommandSpace::of(protocol.common.controller) != CommandSpace::Joint {
        return Err(format!(
            "{}: controller {} is not in joint space; use the dynamics_gap example",
            args[0], protocol.common.controller
        )
        .into());
    }
    let seed: u64 = args[1].parse()?;
    let gain: f64 = args[2].parse()?;
    let deploy_exact = args.get(3).is_some_and(|m| m == "exact");
    protocol.spec = protocol.spec.with_value("dynamics.actuator_gain", gain)?;
    let scene = protocol.load_scene()?;
    let task = &protocol.common.task;
    let (resolved, fits) = eval::protocol::residual::seed_fits(&protocol, seed)?;
    let choice = &fits.dynamics_choice;
    println!(
        "{task} seed {seed}, gain {gain}: ridge {:e}, mix {}, one-step mismatch {:.3e} \
         (uncorrected {:.3e})",
        choice.ridge, choice.mix, choice.val_error, choice.uncorrected_error
    );
    let corrector = csa_core::arms::single(&fits, Factor::Dynamics)?
        .correction
        .dynamics
        .ok_or("the dynamics single fitted no correction")?;
    let options = protocol.env_options();
    let space = CommandSpace::Joint;
    let mut shifted = ShiftedEnv::with_source(
        task,
        scene.clone(),
        options.clone(),
        &resolved.masked(Mask::DYNAMICS),
    )?;
    let mut source = ShiftedEnv::with_source(task, scene, options, &source_spec())?;
    let episodes = episode_seeds(seed, Purpose::Episodes, protocol.common.episodes_per_mix);
    let mut wins = 0;
    for &episode in &episodes {
        let mut state = shifted.reset(episode)?;
        source.env_mut().configure(episode)?;
        let mut solver = shifted.env().solver();
        let (mut need, mut gap) = ([0.0; ARM_DOF], [0.0; ARM_DOF]);
        let (mut drift, mut drift_err, mut source_err) = (
            [0.0; JOINT_STATE_DIM],
            [0.0; JOINT_STATE_DIM],
            [0.0; JOINT_STATE_DIM],
        );
        let (mut steps, mut success) = (0, false);
        for _ in 0..shifted.env().entry().solver_budget {
            let a = solver.act(&state);
            let z = space.flatten(&state);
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
            for i in 0..JOINT_STATE_DIM {
                let actual = z_shifted[i] - z_source[i];
                drift[i] += actual.abs();
                drift_err[i] += (actual - (p_shifted[i] - p_source[i])).abs();
                source_err[i] += (z_source[i] - p_source[i]).abs();
            }
            let ours = corrector.correct(&z, &a);
            let mut exact = a.clone();
            for i in 0..ARM_DOF {
                exact[i] = a[i] / gain;
                need[i] += (exact[i] - a[i]).abs();
                gap[i] += (ours[i] - exact[i]).abs();
            }
            steps += 1;
            let (outcome, _) = shifted.step(if deploy_exact { &exact } else { &ours })?;
            state = shifted.true_state();
            if outcome.terminated {
                success = outcome.evaluation.success;
                break;
            }
        }
        wins += usize::from(success);
        let n = steps as f64;
        let joints = |v: [f64; ARM_DOF]| v.map(|x| format!("{:7.4}", x / n)).join(" ");
        let per_z = |v: [f64; JOINT_STATE_DIM]| v.map(|x| format!("{:6.2}", 1e3 * x / n)).join(" ");
        println!(
            "episode {episode}: success {success}, {steps} steps\n  \
             |exact − a|    {}\n  |ours − exact| {}\n  \
             drift          {}\n  drift error    {}\n  source error   {}",
            joints(need),
            joints(gap),
            per_z(drift),
            per_z(drift_err),
            per_z(source_err)
        );
    }
    println!(
        "seed {seed}: {} {wins}/{}",
        if deploy_exact {
            "exact inverse"
        } else {
            "own inverse"
        },
        episodes.len()
    );
    Ok(())
}
