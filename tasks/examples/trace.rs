//! Prints one scripted episode step by step: phase, TCP, fingers, objects and metrics.
//!
//! ```text
//! cargo run --release -p tasks --example trace -- <task> <seed> [mode] [budget]
//! ```

#![allow(clippy::print_stdout)] // an example reports on the terminal

use tasks::{ControlMode, Env, EnvOptions};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let task = args.get(1).map(String::as_str).unwrap_or("PickCube-v1");
    let seed: u64 = args.get(2).map(|s| s.parse()).transpose()?.unwrap_or(0);
    let mode = args
        .get(3)
        .map(|s| ControlMode::from_name(s))
        .transpose()?
        .unwrap_or(ControlMode::PdEeDeltaPose);
    let budget: usize = args.get(4).map(|s| s.parse()).transpose()?.unwrap_or(100);
    let mut env = Env::make(
        task,
        EnvOptions {
            control_mode: mode,
            ..EnvOptions::default()
        },
    )?;
    let mut solver = env.solver();
    let mut state = env.reset(seed)?;
    println!("goal {:?}", state.goal);
    for step in 1..=budget {
        let action = solver.act(&state);
        let substep_debug = std::env::var("TRACE_SUBSTEPS")
            .ok()
            .and_then(|v| v.parse::<usize>().ok())
            == Some(step);
        let out = if substep_debug {
            let mut controller = env.controller().clone();
            let targets = controller.targets(&action, &env.sim().arm_qpos())?;
            env.sim_mut().set_targets(&targets);
            for k in 0..env.sim().substeps() {
                env.sim_mut().physics_step()?;
                let m = env.sim().model();
                let names: Vec<String> = env
                    .sim()
                    .data()
                    .contacts()
                    .map(|c| {
                        format!(
                            "{}-{}({:.4})",
                            m.geom_name(c.geom1).unwrap_or_default(),
                            m.geom_name(c.geom2).unwrap_or_default(),
                            c.dist
                        )
                    })
                    .collect();
                println!("    substep {k}: {}", names.join(" "));
            }
            // Advance the step counter and evaluate without moving the physics further.
            env.step_targets(&targets)?
        } else {
            env.step(&action)?
        };
        state = env.state();
        let objs: Vec<String> = state
            .objects
            .iter()
            .map(|o| {
                format!(
                    "{} ({:.4} {:.4} {:.4}) yaw {:.3}",
                    o.name, o.pos[0], o.pos[1], o.pos[2], o.yaw
                )
            })
            .collect();
        let metrics: Vec<String> = out
            .evaluation
            .metrics
            .iter()
            .map(|(n, v)| format!("{n}={v:.4}"))
            .collect();
        println!(
            "{step:3} ikf {} {:8} tcp ({:.4} {:.4} {:.4}) yaw {:.3} fingers {:.4} {:.4} | {} | grasped {} {} | a {:?}",
            env.controller().ik_failures(),
            solver.phase().name(),
            state.tcp_pos[0],
            state.tcp_pos[1],
            state.tcp_pos[2],
            state.tcp_yaw,
            state.fingers[0],
            state.fingers[1],
            objs.join(", "),
            out.evaluation.is_grasped,
            metrics.join(" "),
            action
                .iter()
                .map(|v| (v * 100.0).round() / 100.0)
                .collect::<Vec<_>>()
        );
        if std::env::var("TRACE_CONTACTS").is_ok() {
            let m = env.sim().model();
            let names: Vec<String> = env
                .sim()
                .data()
                .contacts()
                .map(|c| {
                    format!(
                        "{}-{}",
                        m.geom_name(c.geom1).unwrap_or_default(),
                        m.geom_name(c.geom2).unwrap_or_default()
                    )
                })
                .collect();
            println!("      contacts: {}", names.join(" "));
            println!(
                "      qpos: {:?}",
                state.arm_qpos.map(|v| (v * 1000.0).round() / 1000.0)
            );
        }
        if out.evaluation.success {
            println!("success at step {step}");
            break;
        }
    }
    Ok(())
}
