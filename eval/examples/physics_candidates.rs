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
//! A candidate sets the `<option>` fields (timestep, solver iterations and tolerance, noslip
//! iterations and tolerance, friction cone, impratio) and, on the Panda's finger geoms only,
//! the armature of the finger joints, `condim`, and the `solref` / `solimp` of their contacts
//! (docs/PHYSICS_STUDY.md has the study these candidates were written for).
//!
//! ```text
//! cargo run --release -p eval --example physics_candidates -- [n_seeds] [candidate ...]
//! cargo run --release -p eval --example physics_candidates -- speed [candidate ...]
//! ```
//!
//! `CREEP_AXES=1` prints each transport's displacement in the TCP frame; `CREEP_SETTLE=n`
//! (a diagnostic, not the bound's measure) holds the hand still for n control steps before
//! both creep measurements.

#![allow(clippy::print_stdout)] // an example reports on the terminal

use std::sync::Arc;
use std::time::Instant;

use mujoco::{Model, Snapshot, SolverOptions};
use nalgebra::Vector3;
use tasks::run_episode;
use tasks::solver::Phase;
use tasks::{ControlMode, Env, EnvOptions, TaskError, registry, task_entry};

/// Contact parameters for the finger geoms' contacts (see [`FINGER_GEOMS`]).
#[derive(Debug, Clone, Copy)]
struct FingerContact {
    solref: [f64; 2],
    solimp: [f64; 5],
}

#[derive(Debug, Clone)]
struct Candidate {
    name: &'static str,
    timestep: f64,
    iterations: usize,
    tolerance: f64,
    noslip: usize,
    /// Finger armature (kg); `None` keeps the scene's.
    finger_armature: Option<f64>,
    /// Elliptic friction cones (`<option cone>`); the scene has pyramidal ones.
    elliptic: bool,
    /// `<option impratio>` (the scene's is 1).
    impratio: f64,
    /// `<option noslip_tolerance>` (the scene keeps MuJoCo's default 1e-6).
    noslip_tolerance: f64,
    /// `condim` of every finger geom; `None` keeps the scene's 4.
    finger_condim: Option<usize>,
    /// `solref` / `solimp` of the finger-object contacts; `None` keeps the scene's
    /// (0.01, 1) / (0.95, 0.99, 0.001).
    finger_contact: Option<FingerContact>,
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
        elliptic: false,
        impratio: 1.0,
        noslip_tolerance: 1e-6,
        finger_condim: None,
        finger_contact: None,
    }
}

/// Today's settings, the base of every candidate below.
const CURRENT: Candidate = candidate("current", 0.005, 50, 1e-10, 10, None);

/// Elliptic cones with `impratio` and `noslip` iterations, on today's settings otherwise.
const fn elliptic(name: &'static str, impratio: f64, noslip: usize) -> Candidate {
    Candidate {
        name,
        noslip,
        elliptic: true,
        impratio,
        ..CURRENT
    }
}

/// The finger geoms' `condim` with `noslip` iterations.
const fn condim(name: &'static str, condim: usize, noslip: usize) -> Candidate {
    Candidate {
        name,
        noslip,
        finger_condim: Some(condim),
        ..CURRENT
    }
}

/// The finger-object contacts' `solref` / `solimp`, without noslip.
const fn finger_contact(name: &'static str, solref: [f64; 2], solimp: [f64; 5]) -> Candidate {
    Candidate {
        name,
        noslip: 0,
        finger_contact: Some(FingerContact { solref, solimp }),
        ..CURRENT
    }
}

/// A looser noslip tolerance with fewer noslip iterations.
const fn noslip_tol(name: &'static str, tolerance: f64, noslip: usize) -> Candidate {
    Candidate {
        name,
        noslip,
        noslip_tolerance: tolerance,
        ..CURRENT
    }
}

/// 100 Hz with finger armature 0.1, today's settings otherwise.
const AT_100HZ: Candidate = candidate("100Hz-arm0.1", 0.01, 50, 1e-10, 10, Some(0.1));

/// The scene's contact solimp (table_scene.xml's geom default).
const SOLIMP: [f64; 5] = [0.95, 0.99, 0.001, 0.5, 2.0];
/// A harder impedance: d rises to 0.999 over the same width.
const SOLIMP_HARD: [f64; 5] = [0.99, 0.999, 0.001, 0.5, 2.0];

const CANDIDATES: &[Candidate] = &[
    CURRENT,
    candidate("tol1e-8", 0.005, 50, 1e-8, 10, None),
    candidate("tol1e-6", 0.005, 50, 1e-6, 10, None),
    candidate("iter20", 0.005, 20, 1e-10, 10, None),
    candidate("iter10", 0.005, 10, 1e-10, 10, None),
    candidate("noslip5", 0.005, 50, 1e-10, 5, None),
    candidate("noslip2", 0.005, 50, 1e-10, 2, None),
    candidate("noslip1", 0.005, 50, 1e-10, 1, None),
    candidate("noslip0", 0.005, 50, 1e-10, 0, None),
    candidate("100Hz", 0.01, 50, 1e-10, 10, None),
    candidate("100Hz-arm0.05", 0.01, 50, 1e-10, 10, Some(0.05)),
    candidate("combo-tol1e-6-iter10-noslip2", 0.005, 10, 1e-6, 2, None),
    candidate("combo-tol1e-6-iter10-noslip5", 0.005, 10, 1e-6, 5, None),
    candidate("combo-tol1e-6-iter20-noslip5", 0.005, 20, 1e-6, 5, None),
    // 1. Elliptic cones, impratio 1 / 3 / 10 (and 30), without noslip and with 2 noslip
    //    iterations.
    elliptic("ell-imp1-noslip0", 1.0, 0),
    elliptic("ell-imp3-noslip0", 3.0, 0),
    elliptic("ell-imp10-noslip0", 10.0, 0),
    elliptic("ell-imp30-noslip0", 30.0, 0),
    elliptic("ell-imp1-noslip2", 1.0, 2),
    elliptic("ell-imp3-noslip2", 3.0, 2),
    elliptic("ell-imp10-noslip2", 10.0, 2),
    // 2. The finger geoms' condim (the scene's is 4): 3 drops torsional friction, 6 adds
    //    rolling friction; with today's 10 noslip iterations and without noslip.
    condim("condim3-noslip10", 3, 10),
    condim("condim3-noslip0", 3, 0),
    condim("condim6-noslip10", 6, 10),
    condim("condim6-noslip0", 6, 0),
    // 3. Softer or harder finger-object contacts, without noslip.
    finger_contact("fc-ref0.02-noslip0", [0.02, 1.0], SOLIMP),
    finger_contact("fc-imp0.99-noslip0", [0.01, 1.0], SOLIMP_HARD),
    finger_contact("fc-ref0.02-imp0.99-noslip0", [0.02, 1.0], SOLIMP_HARD),
    // 4. A looser noslip tolerance with fewer noslip iterations.
    noslip_tol("nstol1e-4-noslip2", 1e-4, 2),
    noslip_tol("nstol1e-4-noslip5", 1e-4, 5),
    noslip_tol("nstol1e-2-noslip2", 1e-2, 2),
    // The cheapest settings that keep every bound, together.
    Candidate {
        name: "combo-tol1e-6-iter10-nstol1e-2-noslip2",
        iterations: 10,
        tolerance: 1e-6,
        noslip: 2,
        noslip_tolerance: 1e-2,
        ..CURRENT
    },
    // Combinations and checks. Does impratio change pyramidal cones (MuJoCo documents it for
    // elliptic ones)?
    Candidate {
        name: "pyr-imp10-noslip0",
        noslip: 0,
        impratio: 10.0,
        ..CURRENT
    },
    // Elliptic cones with today's noslip (is elliptic itself the problem?).
    elliptic("ell-imp10-noslip10", 10.0, 10),
    // Elliptic cones soften the normal contact under the fingers' friction 2: a harder
    // finger impedance against that.
    Candidate {
        name: "ell-imp10-fcimp0.99-noslip0",
        noslip: 0,
        elliptic: true,
        impratio: 10.0,
        finger_contact: Some(FingerContact {
            solref: [0.01, 1.0],
            solimp: SOLIMP_HARD,
        }),
        ..CURRENT
    },
    Candidate {
        name: "ell-imp10-fcimp0.99-noslip2",
        noslip: 2,
        elliptic: true,
        impratio: 10.0,
        finger_contact: Some(FingerContact {
            solref: [0.01, 1.0],
            solimp: SOLIMP_HARD,
        }),
        ..CURRENT
    },
    // 5. 100 Hz: more finger armature, elliptic cones, fewer noslip iterations.
    AT_100HZ,
    candidate("100Hz-arm0.2", 0.01, 50, 1e-10, 10, Some(0.2)),
    Candidate {
        name: "100Hz-arm0.05-ell-imp10",
        timestep: 0.01,
        finger_armature: Some(0.05),
        elliptic: true,
        impratio: 10.0,
        ..CURRENT
    },
    Candidate {
        name: "100Hz-arm0.05-ell-imp10-noslip2",
        timestep: 0.01,
        noslip: 2,
        finger_armature: Some(0.05),
        elliptic: true,
        impratio: 10.0,
        ..CURRENT
    },
    Candidate {
        name: "100Hz-arm0.1-noslip2",
        noslip: 2,
        ..AT_100HZ
    },
    Candidate {
        name: "100Hz-arm0.1-imp3",
        impratio: 3.0,
        ..AT_100HZ
    },
    Candidate {
        name: "100Hz-arm0.1-fcimp0.99",
        finger_contact: Some(FingerContact {
            solref: [0.02, 1.0],
            solimp: SOLIMP_HARD,
        }),
        ..AT_100HZ
    },
    // At 100 Hz MuJoCo raises a contact time constant to 2 x timestep = 0.02 s; a direct
    // stiffness / damping (negative solref) is not raised: (-1e4, -200) is the (0.01, 1) of
    // today's 200 Hz scene.
    Candidate {
        name: "100Hz-arm0.1-fcstiff",
        finger_contact: Some(FingerContact {
            solref: [-1e4, -200.0],
            solimp: SOLIMP,
        }),
        ..AT_100HZ
    },
    Candidate {
        name: "100Hz-arm0.1-fcstiff-imp0.99",
        finger_contact: Some(FingerContact {
            solref: [-1e4, -200.0],
            solimp: SOLIMP_HARD,
        }),
        ..AT_100HZ
    },
    // The same time constant with a lower damping ratio: MuJoCo's stiffness is
    // 1 / (timeconst dampratio)^2, so (0.02, 0.5) has today's stiffness with more damping.
    Candidate {
        name: "100Hz-arm0.1-fcref0.02d0.5",
        finger_contact: Some(FingerContact {
            solref: [0.02, 0.5],
            solimp: SOLIMP,
        }),
        ..AT_100HZ
    },
    Candidate {
        name: "100Hz-arm0.1-fcref0.02d0.7",
        finger_contact: Some(FingerContact {
            solref: [0.02, 0.7],
            solimp: SOLIMP,
        }),
        ..AT_100HZ
    },
    Candidate {
        name: "fcimp0.99-noslip10",
        finger_contact: Some(FingerContact {
            solref: [0.01, 1.0],
            solimp: SOLIMP_HARD,
        }),
        ..CURRENT
    },
    Candidate {
        name: "100Hz-arm0.05-nstol1e-4-noslip2",
        timestep: 0.01,
        noslip: 2,
        noslip_tolerance: 1e-4,
        finger_armature: Some(0.05),
        ..CURRENT
    },
];

/// Every finger geom of the Panda (tasks/assets/panda.xml, class `panda_finger`).
const FINGER_GEOMS: [&str; 8] = [
    "left_mount",
    "left_carriage",
    "left_diagonal",
    "left_tip",
    "right_mount",
    "right_carriage",
    "right_diagonal",
    "right_tip",
];

/// The finger geoms' `solmix` when a candidate sets their contacts: a finger contact's
/// solref and solimp are then the fingers' to within 0.1 %.
const FINGER_SOLMIX: f64 = 1e3;
/// The peg's contacts (PegInsertionSide) mix its solref 0.02 with the scene's 0.01 to 0.015 s
/// (tasks/assets/peg_insertion_side.xml). When a candidate sets the finger contacts, the peg
/// gets this solref and a solmix that dominates the fingers', so that its contacts (with the
/// fingers, the table and the box) keep 0.015 and the edit stays on the finger-cube pairs
/// (and the rare finger-table contacts).
const PEG_SOLREF: [f64; 2] = [0.015, 1.0];
const PEG_SOLMIX: f64 = 1e6;

fn edit_for(c: &Candidate) -> impl Fn(&mut Model) -> Result<(), TaskError> + Sync + '_ {
    move |model: &mut Model| {
        model.set_solver_options(&SolverOptions {
            timestep: c.timestep,
            iterations: c.iterations,
            tolerance: c.tolerance,
            noslip_iterations: c.noslip,
        })?;
        model.set_elliptic_cones(c.elliptic);
        model.set_impratio(c.impratio);
        model.set_noslip_tolerance(c.noslip_tolerance);
        for name in FINGER_GEOMS {
            let g = model.geom_id(name)?;
            if let Some(condim) = c.finger_condim {
                model.set_geom_condim(g, condim);
            }
            if let Some(fc) = c.finger_contact {
                model.set_geom_solref(g, fc.solref);
                model.set_geom_solimp(g, fc.solimp);
                model.geom_solmix_mut()[g.index()] = FINGER_SOLMIX;
            }
        }
        if c.finger_contact.is_some()
            && let Ok(peg) = model.geom_id("peg")
        {
            model.set_geom_solref(peg, PEG_SOLREF);
            model.geom_solmix_mut()[peg.index()] = PEG_SOLMIX;
        }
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
        // A diagnostic (not the bound's measure): `CREEP_SETTLE=n` holds the hand still for
        // n control steps before each of the two measurements, so that the cube's lag behind a
        // moving hand drops out of the displacement.
        let settle: usize = std::env::var("CREEP_SETTLE")
            .ok()
            .and_then(|s| s.parse().ok())
            .unwrap_or(0);
        let hold = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0];
        for _ in 0..settle {
            env.step(&hold)?;
        }
        let start: Vector3<f64> = in_hand(&env);
        for k in 0..60 {
            let t = k as f64 * std::f64::consts::TAU / 20.0;
            let action = [0.3 * t.sin(), 0.3 * t.cos(), 0.0, 0.0, 0.0, 0.0, -1.0];
            env.step(&action)?;
        }
        for _ in 0..settle {
            env.step(&hold)?;
        }
        let d = 1e3 * (in_hand(&env) - start);
        if std::env::var_os("CREEP_AXES").is_some() {
            // The displacement in the TCP frame (x, y = the pinch axis, z = the approach).
            eprintln!(
                "{} seed {seed}: creep (x, y, z) = ({:.2}, {:.2}, {:.2}) mm",
                c.name, d.x, d.y, d.z
            );
        }
        creeps.push(d.norm());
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
    // Every recorded reference set under tests/data that the conformance code reads.
    let data = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/data");
    let mut reference_paths: Vec<_> = std::fs::read_dir(&data)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("maniskill_") && n.ends_with("_response.json"))
        })
        .collect();
    reference_paths.sort();
    let references = reference_paths
        .iter()
        .map(|p| eval::conformance::read_reference(p))
        .collect::<Result<Vec<_>, _>>()?;
    for p in &reference_paths {
        println!("conformance reference: {}", p.display());
    }
    println!(
        "| candidate | dt | iter | tol | noslip | noslip tol | cone | impratio | finger condim | finger solref / solimp | finger armature | min solver success | min within 50 | creep mean / max (mm, n) | exact replay | conformance TCP small / large (mm) | StackCube steps/s |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    let mut all_rates = Vec::new();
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
        let mut conformance = Vec::new();
        for reference in &references {
            let conf = eval::conformance::run_with(reference, Some(&edit))?;
            let tcp = |kind: &str| {
                conf.groups
                    .iter()
                    .filter(|g| g.kind == kind)
                    .map(|g| g.max_tcp_err_mm)
                    .fold(0.0, f64::max)
            };
            conformance.push(format!("{:.1} / {:.1}", tcp("small"), tcp("large")));
        }
        let rate = steps_per_s(c)?;
        let contact = c.finger_contact.map_or("-".to_string(), |fc| {
            format!(
                "({}, {}) / ({}, {}, {})",
                fc.solref[0], fc.solref[1], fc.solimp[0], fc.solimp[1], fc.solimp[2]
            )
        });
        println!(
            "| {} | {} | {} | {:e} | {} | {:e} | {} | {} | {} | {contact} | {} | {min:.2} | {min50:.2} | {creep_mean:.2} / {creep_max:.2} ({creep_n}) | {exact} | {} | {rate:.0} |",
            c.name,
            c.timestep,
            c.iterations,
            c.tolerance,
            c.noslip,
            c.noslip_tolerance,
            if c.elliptic { "elliptic" } else { "pyramidal" },
            c.impratio,
            c.finger_condim.map_or("4".to_string(), |d| d.to_string()),
            c.finger_armature
                .map_or("0.01".to_string(), |a| a.to_string()),
            conformance.join("; "),
        );
        if !worst.is_empty() {
            println!("|  below 0.98: {} |", worst.join(", "));
        }
        all_rates.push((c.name, rates));
    }
    // Every task and controller's solver success (and within 50 steps), per candidate.
    if let Some((_, first)) = all_rates.first() {
        let header: Vec<&str> = first.iter().map(|r| r.0.as_str()).collect();
        println!(
            "\nsolver success (within 50 steps), {seeds} seeds\n| candidate | {} |\n|---|{}",
            header.join(" | "),
            "---|".repeat(header.len())
        );
        for (name, rates) in &all_rates {
            let cells: Vec<String> = rates
                .iter()
                .map(|r| format!("{:.2} ({:.2})", r.1, r.2))
                .collect();
            println!("| {name} | {} |", cells.join(" | "));
        }
    }
    Ok(())
}
