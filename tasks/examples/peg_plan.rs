//! Runs PegInsertionSide's planner-based solver on a few seeds and prints each episode's
//! plan (steps per segment and phase), the transit's clearance check, the head's final
//! coordinates in the hole frame and why it failed, if it did.
//!
//! ```text
//! cargo run --release -p tasks --example peg_plan -- [pd_joint_pos|pd_ee_delta_pose] [n_seeds] [first_seed]
//! ```

#![allow(clippy::print_stdout)] // an example reports on the terminal

use std::time::Instant;

use tasks::PegSolver;
use tasks::solver::Solver;
use tasks::{ControlMode, Env, EnvOptions, task_entry};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let mode = ControlMode::from_name(args.get(1).map_or("pd_joint_pos", String::as_str))?;
    let n: u64 = args.get(2).map(|s| s.parse()).transpose()?.unwrap_or(10);
    let first: u64 = args.get(3).map(|s| s.parse()).transpose()?.unwrap_or(0);
    let verbose = std::env::var_os("PEG_VERBOSE").is_some();
    // PEG_LIMITS="velocity,acceleration" overrides the planner's limits.
    let limits = match std::env::var("PEG_LIMITS") {
        Ok(v) => {
            let parts: Vec<f64> = v.split(',').map(str::parse).collect::<Result<_, _>>()?;
            tasks::Limits {
                velocity: parts[0],
                acceleration: parts[1],
            }
        }
        Err(_) => tasks::Limits::default(),
    };
    let name = "PegInsertionSide-v1";
    let budget = task_entry(name)?.solver_budget;
    let mut env = Env::make(
        name,
        EnvOptions {
            control_mode: mode,
            ..EnvOptions::default()
        },
    )?;
    let (mut ok, mut planning, mut steps_total) = (0, 0.0, 0);
    for seed in first..first + n {
        let mut solver = PegSolver::with_limits(mode, env.sim().arm_chain(), limits);
        let mut state = env.reset(seed)?;
        let mut success = None;
        let mut phases = Vec::new();
        for step in 0..budget {
            let t = Instant::now();
            let action = solver.act(&state);
            planning += t.elapsed().as_secs_f64();
            if verbose && std::env::var_os("PEG_EVERY").is_some() {
                let peg = state.object("peg").expect("peg");
                println!(
                    "    {step} {} pitch {:.2} z {:.1} fingers {:.4}",
                    solver.phase().name(),
                    pitch_deg(peg),
                    peg.pos[2] * 1e3,
                    state.gripper_opening()
                );
            }
            if phases.last() != Some(&solver.phase()) {
                phases.push(solver.phase());
                if verbose {
                    let peg = state.object("peg").expect("peg");
                    println!(
                        "  step {step} {}: peg pitch {:.1} deg, z {:.1} mm, touching {}",
                        solver.phase().name(),
                        pitch_deg(peg),
                        peg.pos[2] * 1000.0,
                        peg.touching
                    );
                    let model = env.sim().model().clone();
                    let tcp = env.sim().tcp_pose();
                    for c in env.sim().data().contacts() {
                        let (a, b) = (model.geom_name(c.geom1), model.geom_name(c.geom2));
                        if a.as_deref() == Some("peg") || b.as_deref() == Some("peg") {
                            let p =
                                tcp.inverse() * nalgebra::Point3::new(c.pos[0], c.pos[1], c.pos[2]);
                            let f = env.sim().data().contact_force(c.index);
                            println!(
                                "    contact {a:?}-{b:?} at tcp ({:.1}, {:.1}, {:.1}) mm, dist {:.2} mm, normal force {:.1} N",
                                p.x * 1e3,
                                p.y * 1e3,
                                p.z * 1e3,
                                c.dist * 1e3,
                                f[0]
                            );
                        }
                    }
                }
            }
            let outcome = env.step(&action)?;
            state = env.state();
            if outcome.terminated {
                success = Some(step + 1);
                break;
            }
        }
        steps_total += success.unwrap_or(budget);
        let e = env.task().evaluate(env.sim());
        let m = |k: &str| e.metric(k).unwrap_or(f64::NAN) * 1000.0;
        let segments: Vec<String> = solver
            .plan()
            .segments
            .iter()
            .map(|(p, s)| format!("{}:{}", p.name(), s.steps()))
            .collect();
        println!(
            "seed {seed}: {} at {:?}, head in hole (mm) x {:.1} y {:.1} z {:.1}, grasped {}, \
             transit penetration {:?} mm, last phase {}, failure {:?}\n  plan {}",
            if success.is_some() { "success" } else { "FAIL" },
            success,
            m("head_in_hole_x"),
            m("head_in_hole_y"),
            m("head_in_hole_z"),
            e.is_grasped,
            solver.transit_penetration().map(|p| (p * 1000.0).round()),
            solver.phase().name(),
            solver.failure().map(ToString::to_string),
            segments.join(" "),
        );
        ok += usize::from(success.is_some());
    }
    println!(
        "{name} {mode}: {ok}/{n} succeeded; mean steps {:.1}; planning {:.2} ms per episode",
        steps_total as f64 / n as f64,
        1000.0 * planning / n as f64
    );
    Ok(())
}

/// The peg's long axis above the horizontal (degrees; negative: the head down).
fn pitch_deg(peg: &tasks::ObjectState) -> f64 {
    let q = peg.quat;
    let r = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
        q[0], q[1], q[2], q[3],
    ));
    (r * nalgebra::Vector3::x()).z.asin().to_degrees()
}
