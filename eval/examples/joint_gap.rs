#![allow(clippy::print_stdout)]
use csa_core::{Factor, Mask};
use eval::deploy::CommandSpace;
use eval::protocol::Protocol;
use eval::protocol::streams::{Purpose, episode_seeds};
use std::path::Path;
use tasks::ShiftedEnv;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut protocol = Protocol::load(Path::new(&args[0]))?;
    let seed: u64 = args[1].parse()?;
    let gain: f64 = args[2].parse()?;
    let exact_mode = args.get(3).is_some_and(|m| m == "exact");
    protocol.spec = protocol.spec.with_value("dynamics.actuator_gain", gain)?;
    let scene = protocol.load_scene()?;
    let task = &protocol.common.task;
    let (resolved, fits) = eval::protocol::residual::seed_fits(&protocol, seed)?;
    let choice = &fits.dynamics_choice;
    println!(
        "choice ridge {:e} mix {} val {:e} uncorrected {:e}",
        choice.ridge, choice.mix, choice.val_error, choice.uncorrected_error
    );
    let corrector = csa_core::arms::single(&fits, Factor::Dynamics)?
        .correction
        .dynamics
        .ok_or("none")?;
    let options = protocol.env_options();
    let space = CommandSpace::of(options.control_mode);
    let mut shifted = ShiftedEnv::with_source(
        task,
        scene.clone(),
        options.clone(),
        &resolved.masked(Mask::DYNAMICS),
    )?;
    let mut source = ShiftedEnv::with_source(task, scene, options, &eval::deploy::source_spec())?;
    let episodes = episode_seeds(seed, Purpose::Episodes, protocol.common.episodes_per_mix);
    for &episode in &episodes {
        let mut state = shifted.reset(episode)?;
        let mut solver = shifted.env().solver();
        let (mut need, mut gap) = ([0.0; 7], [0.0; 7]);
        let (mut drift, mut derr, mut serr) = ([0.0; 15], [0.0; 15], [0.0; 15]);
        let (mut steps, mut success) = (0, false);
        for _ in 0..shifted.env().entry().solver_budget {
            let a = solver.act(&state);
            let z = space.flatten(&state);
            let ours = corrector.correct(&z, &a);
            let snap = mujoco::Snapshot::capture(shifted.env().sim().data());
            source.env_mut().configure(episode)?;
            source.restore(&snap, state.elapsed_steps)?;
            source.step(&a)?;
            let zs = space.flatten(&source.true_state());
            shifted.step(&a)?;
            let zd = space.flatten(&shifted.true_state());
            shifted.restore(&snap, state.elapsed_steps)?;
            let (ps, pd) = (
                corrector.source().predict(&z, &a),
                corrector.shifted().predict(&z, &a),
            );
            for i in 0..15 {
                drift[i] += (zd[i] - zs[i]).abs();
                derr[i] += ((zd[i] - zs[i]) - (pd[i] - ps[i])).abs();
                serr[i] += (zs[i] - ps[i]).abs();
            }
            for i in 0..7 {
                let exact = a[i] / gain;
                need[i] += (exact - a[i]).abs();
                gap[i] += (ours[i] - exact).abs();
            }
            let mut cmd = ours.clone();
            if exact_mode {
                for i in 0..7 {
                    cmd[i] = a[i] / gain;
                }
            }
            steps += 1;
            let (outcome, _) = shifted.step(&cmd)?;
            state = shifted.true_state();
            if outcome.terminated {
                success = outcome.evaluation.success;
                break;
            }
        }
        let n = steps as f64;
        println!(
            "episode {episode}: success {success} steps {steps}\n  need {}\n  gap  {}",
            need.map(|x| format!("{:7.4}", x / n)).join(" "),
            gap.map(|x| format!("{:7.4}", x / n)).join(" ")
        );
        let f = |v: [f64; 15]| v.map(|x| format!("{:6.2}", 1e3 * x / n)).join(" ");
        println!(
            "  drift {}\n  derr  {}\n  serr  {}",
            f(drift),
            f(derr),
            f(serr)
        );
    }
    Ok(())
}
