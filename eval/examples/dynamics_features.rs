//! Which dynamics model class corrects a dynamics single, and what the best possible action
//! correction achieves. On one seed of a protocol config (its dynamics single only):
//!
//! - default: the one-step TCP mismatch, at the states of the corrected closed loop, between
//!   the shifted system under each class's corrected action and the source under the
//!   solver's action, for affine models over several feature sets, global and
//!   kernel-weighted;
//! - `wins`: closed-loop successes of each feature set, and of the exact inverse of a gain
//!   (`eval::ceiling`).
//!
//! `eval/examples/dynamics_gap.rs` compares the protocol's own fitted operator with the exact
//! inverse, entry by entry.
//!
//! `cargo run --release -p eval --example dynamics_features -- CONFIG SEED [N_PAIRS] [wins]`

#![allow(clippy::print_stdout)] // an example reports on the terminal

use std::path::Path;

use eval::deploy::{flatten, source_spec};
use eval::protocol::Protocol;
use eval::protocol::streams::{Purpose, episode_seeds, rng};
use mujoco::Snapshot;
use nalgebra::{DMatrix, DVector};
use rand::Rng;
use tasks::{ShiftedEnv, TaskState};

/// The rows of `[flatten(z'); q']` the models predict and the solve matches: the TCP pose
/// and the gripper. (Matching the joints' next positions instead did worse.)
fn out_rows(_len: usize) -> Vec<usize> {
    (0..7).collect()
}

fn next(env: &ShiftedEnv) -> Vec<f64> {
    let st = env.true_state();
    let mut v = flatten(&st);
    v.extend_from_slice(&st.arm_qpos);
    v
}
const FREE: usize = 6;

struct Pair {
    x: TaskState,
    a: Vec<f64>,
    src: Vec<f64>,
    sh: Vec<f64>,
}

type Feat = fn(&TaskState) -> Vec<f64>;

fn f_z(s: &TaskState) -> Vec<f64> {
    flatten(s)
}
fn f_pose(s: &TaskState) -> Vec<f64> {
    flatten(s)[..7].to_vec()
}
fn f_zq(s: &TaskState) -> Vec<f64> {
    let mut v = flatten(s);
    v.extend_from_slice(&s.arm_qpos);
    v
}
fn f_zqv(s: &TaskState) -> Vec<f64> {
    let mut v = flatten(s);
    v.extend_from_slice(&s.arm_qpos);
    v.extend_from_slice(&s.arm_qvel);
    v
}
fn f_zv(s: &TaskState) -> Vec<f64> {
    let mut v = flatten(s);
    v.extend_from_slice(&s.arm_qvel);
    v
}
/// TCP linear and angular velocity, `J(q) q̇`.
fn tcp_vel(s: &TaskState) -> Vec<f64> {
    let chain = tasks::kinematics::ArmChain::panda(nalgebra::Isometry3::identity());
    let (_, j) = chain.fk_jacobian(&s.arm_qpos);
    let v = j * nalgebra::SVector::<f64, 7>::from_column_slice(&s.arm_qvel);
    v.iter().copied().collect()
}
fn f_ztv(s: &TaskState) -> Vec<f64> {
    let mut v = flatten(s);
    v.extend(tcp_vel(s));
    v
}
fn f_posetv(s: &TaskState) -> Vec<f64> {
    let mut v = flatten(s)[..7].to_vec();
    v.extend(tcp_vel(s));
    v
}
fn f_posev(s: &TaskState) -> Vec<f64> {
    let mut v = flatten(s)[..7].to_vec();
    v.extend_from_slice(&s.arm_qvel);
    v
}

/// `W` with `out ≈ W [f; a; 1]`, by weighted ridge.
fn fit(
    pairs: &[Pair],
    feat: Feat,
    target: impl Fn(&Pair) -> &[f64],
    w: &[f64],
    ridge: f64,
) -> DMatrix<f64> {
    let p = feat(&pairs[0].x).len() + 7 + 1;
    let mut g = DMatrix::<f64>::zeros(p, p);
    let rows = out_rows(target(&pairs[0]).len());
    let mut c = DMatrix::<f64>::zeros(p, rows.len());
    for (pair, &wi) in pairs.iter().zip(w) {
        if wi == 0.0 {
            continue;
        }
        let x = phi(feat, &pair.x, &pair.a);
        let t = target(pair);
        let y = DVector::from_iterator(rows.len(), rows.iter().map(|&i| t[i]));
        g += &x * x.transpose() * wi;
        c += &x * y.transpose() * wi;
    }
    for i in 0..p {
        g[(i, i)] += ridge;
    }
    g.cholesky().expect("definite").solve(&c).transpose()
}

fn phi(feat: Feat, x: &TaskState, a: &[f64]) -> DVector<f64> {
    let mut v = feat(x);
    v.extend_from_slice(a);
    v.push(1.0);
    DVector::from_vec(v)
}

/// The corrected action: the free entries solve `W_s φ(x, a*) = W_src φ(x, a)`.
fn correct(
    ws: &DMatrix<f64>,
    wsrc: &DMatrix<f64>,
    feat: Feat,
    x: &TaskState,
    a: &[f64],
    ridge: f64,
) -> Vec<f64> {
    let target = wsrc * phi(feat, x, a);
    let nf = feat(x).len();
    let mut fixed = a.to_vec();
    fixed[..FREE].fill(0.0);
    let base = ws * phi(feat, x, &fixed);
    let b = ws.columns(nf, FREE).into_owned();
    let mut n = b.transpose() * &b;
    for i in 0..FREE {
        n[(i, i)] += ridge;
    }
    let rhs = b.transpose() * (target - base) + DVector::from_column_slice(&a[..FREE]) * ridge;
    let s = n.cholesky().expect("definite").solve(&rhs);
    let mut out = a.to_vec();
    out[..FREE].copy_from_slice(s.as_slice());
    out
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let protocol = Protocol::load(Path::new(&args[0]))?;
    let seed: u64 = args[1].parse()?;
    let n_pairs: usize = args.get(2).map_or(256, |n| n.parse().unwrap());
    let mode = args.get(3).map_or("", String::as_str);
    let c = protocol.settings().residual();
    let scene = protocol.load_scene()?;
    let resolved = protocol.spec.sample(&mut rng(seed, Purpose::Spec))?;
    let task = protocol.common.task.clone();
    let opts = protocol.env_options();
    let mut src = ShiftedEnv::with_source(&task, scene.clone(), opts.clone(), &source_spec())?;
    let mut dep = ShiftedEnv::with_source(
        &task,
        scene,
        opts,
        &resolved.masked(csa_core::Mask::DYNAMICS),
    )?;
    dep.reset(0)?;
    // Probe states along source solver episodes.
    let mut states = Vec::new();
    for ep in episode_seeds(seed, Purpose::ProbeEpisodes, c.probe_episodes) {
        let mut st = src.reset(ep)?;
        let mut solver = src.env().solver();
        for step in 0..src.env().entry().solver_budget {
            let a = solver.act(&st);
            if step % c.probe_every == 0 {
                states.push((
                    Snapshot::capture(src.env().sim().data()),
                    st.elapsed_steps,
                    a.clone(),
                ));
            }
            let (o, _) = src.step(&a)?;
            st = src.true_state();
            if o.terminated {
                break;
            }
        }
    }
    let mut prng = rng(seed, Purpose::Fit(csa_core::Factor::Dynamics));
    let half = c.probe_noise * 3f64.sqrt();
    let mut pairs = Vec::new();
    for i in 0..n_pairs {
        let (snap, el, a0) = &states[i * states.len() / n_pairs];
        let a: Vec<f64> = a0
            .iter()
            .map(|x| (x + prng.random_range(-half..=half)).clamp(-1.0, 1.0))
            .collect();
        src.restore(snap, *el)?;
        let x = src.true_state();
        src.step(&a)?;
        let s1 = next(&src);
        dep.restore(snap, *el)?;
        dep.step(&a)?;
        let s2 = next(&dep);
        pairs.push(Pair {
            x,
            a,
            src: s1,
            sh: s2,
        });
    }
    let ones = vec![1.0; pairs.len()];
    // Closed-loop states of the baseline corrector.
    let base_s = fit(&pairs, f_z, |p| &p.sh, &ones, c.identify.model_ridge);
    let base_r = fit(&pairs, f_z, |p| &p.src, &ones, c.identify.model_ridge);
    let mut loop_states = Vec::new();
    let mut wins = 0;
    let episodes = episode_seeds(seed, Purpose::Episodes, protocol.common.episodes_per_mix);
    for &ep in &episodes {
        let mut st = dep.reset(ep)?;
        let mut solver = dep.env().solver();
        for _ in 0..dep.env().entry().solver_budget {
            let a = solver.act(&st);
            loop_states.push((
                Snapshot::capture(dep.env().sim().data()),
                st.elapsed_steps,
                st.clone(),
                a.clone(),
            ));
            let (o, _) = dep.step(&correct(&base_s, &base_r, f_z, &st, &a, 1e-4))?;
            st = dep.true_state();
            if o.terminated {
                wins += usize::from(o.evaluation.success);
                break;
            }
        }
    }
    println!(
        "seed {seed}: baseline wins {wins}/{}; {} loop states, {} pairs",
        episodes.len(),
        loop_states.len(),
        pairs.len()
    );
    // Pairs at the loop states themselves (in-distribution, in-sample).
    let mut loop_pairs = Vec::new();
    for (snap, el, st, a0) in &loop_states {
        for _ in 0..2 {
            let a: Vec<f64> = a0
                .iter()
                .map(|x| (x + prng.random_range(-half..=half)).clamp(-1.0, 1.0))
                .collect();
            src.restore(snap, *el)?;
            src.step(&a)?;
            let s1 = next(&src);
            dep.restore(snap, *el)?;
            dep.step(&a)?;
            let s2 = next(&dep);
            loop_pairs.push(Pair {
                x: st.clone(),
                a,
                src: s1,
                sh: s2,
            });
        }
    }
    let mut mismatch = |correction: &dyn Fn(&TaskState, &[f64]) -> Vec<f64>| -> Result<(f64, f64), Box<dyn std::error::Error>> {
        let (mut pos, mut rot) = (0.0, 0.0);
        for (snap, el, st, a) in &loop_states {
            src.restore(snap, *el)?;
            src.step(a)?;
            let t = flatten(&src.true_state());
            dep.restore(snap, *el)?;
            dep.step(&correction(st, a))?;
            let z = flatten(&dep.true_state());
            pos += (0..3).map(|i| (z[i] - t[i]).powi(2)).sum::<f64>().sqrt();
            rot += (3..6).map(|i| (z[i] - t[i]).powi(2)).sum::<f64>().sqrt();
        }
        let n = loop_states.len() as f64;
        Ok((1e3 * pos / n, 1e3 * rot / n))
    };
    let (p, r) = mismatch(&|_, a| a.to_vec())?;
    println!("{:<28} pos {p:6.2} mm  rot {r:6.2} mrad", "none");
    for (name, feat) in [
        ("z", f_z as Feat),
        ("pose", f_pose),
        ("z+q", f_zq),
        ("z+q+qd", f_zqv),
        ("pose+qd", f_posev),
    ] {
        for ridge in [1e-8, 1e-4] {
            let ws = fit(&pairs, feat, |p| &p.sh, &ones, c.identify.model_ridge);
            let wr = fit(&pairs, feat, |p| &p.src, &ones, c.identify.model_ridge);
            let (p, r) = mismatch(&|x, a| correct(&ws, &wr, feat, x, a, ridge))?;
            println!(
                "{:<28} pos {p:6.2} mm  rot {r:6.2} mrad",
                format!("{name} ridge {ridge:e}")
            );
        }
    }
    let lones = vec![1.0; loop_pairs.len()];
    if mode == "wins" {
        // Closed-loop success of each global class, fitted on the source probe pairs.
        let mut line = format!("seed {seed} wins:");
        for (name, feat) in [
            ("z", f_z as Feat),
            ("z+qd", f_zv),
            ("pose+qd", f_posev),
            ("z+tcpv", f_ztv),
            ("pose+tcpv", f_posetv),
        ] {
            let ws = fit(&pairs, feat, |p| &p.sh, &ones, c.identify.model_ridge);
            let wr = fit(&pairs, feat, |p| &p.src, &ones, c.identify.model_ridge);
            let mut w = 0;
            for &ep in &episodes {
                let mut st = dep.reset(ep)?;
                let mut solver = dep.env().solver();
                for _ in 0..dep.env().entry().solver_budget {
                    let a = solver.act(&st);
                    let (o, _) = dep.step(&correct(&ws, &wr, feat, &st, &a, 1e-8))?;
                    st = dep.true_state();
                    if o.terminated {
                        w += usize::from(o.evaluation.success);
                        break;
                    }
                }
            }
            line += &format!(" {name} {w}");
        }
        // The exact inverse of a setpoint gain, where the bounds allow it.
        let gain = resolved.dynamics.as_ref().map_or(1.0, |d| d.actuator_gain);
        let (mut w, mut over, mut steps) = (0, 0, 0);
        for &ep in &episodes {
            let mut st = dep.reset(ep)?;
            let mut solver = dep.env().solver();
            for _ in 0..dep.env().entry().solver_budget {
                let a = solver.act(&st);
                let exact = eval::ceiling::exact_inverse(&dep, &st, &a, gain, 1.0)?;
                over += usize::from(exact.bound_ratio > 1.0 + 1e-9);
                steps += 1;
                let (o, _) = dep.step(&exact.action)?;
                st = dep.true_state();
                if o.terminated {
                    w += usize::from(o.evaluation.success);
                    break;
                }
            }
        }
        line += &format!(
            " exact {w} (over the bound on {:.0}% of steps)",
            100.0 * over as f64 / steps as f64
        );
        println!("{line}");
        return Ok(());
    }
    for (name, feat) in [("z", f_z as Feat), ("z+q+qd", f_zqv)] {
        let ws = fit(&loop_pairs, feat, |p| &p.sh, &lones, 1e-6);
        let wr = fit(&loop_pairs, feat, |p| &p.src, &lones, 1e-6);
        let (p, r) = mismatch(&|x, a| correct(&ws, &wr, feat, x, a, 1e-8))?;
        println!(
            "{:<28} pos {p:6.2} mm  rot {r:6.2} mrad",
            format!("loop-trained {name}")
        );
    }
    // Local models: kernel-weighted fits at the query state, over standardized z.
    let dz = f_z(&pairs[0].x).len();
    let zs: Vec<Vec<f64>> = pairs.iter().map(|p| f_z(&p.x)).collect();
    let sd: Vec<f64> = (0..dz)
        .map(|j| {
            let m = zs.iter().map(|z| z[j]).sum::<f64>() / zs.len() as f64;
            (zs.iter().map(|z| (z[j] - m).powi(2)).sum::<f64>() / zs.len() as f64)
                .sqrt()
                .max(1e-3)
        })
        .collect();
    for h in [1.0, 2.0, 4.0] {
        for feat in [f_z as Feat, f_zqv] {
            let local = |x: &TaskState, a: &[f64]| {
                let z = f_z(x);
                let w: Vec<f64> = zs
                    .iter()
                    .map(|zi| {
                        (-0.5
                            * (0..dz)
                                .map(|j| ((zi[j] - z[j]) / sd[j]).powi(2))
                                .sum::<f64>()
                            / (h * h))
                            .exp()
                    })
                    .collect();
                let ws = fit(&pairs, feat, |p| &p.sh, &w, 1e-3);
                let wr = fit(&pairs, feat, |p| &p.src, &w, 1e-3);
                correct(&ws, &wr, feat, x, a, 1e-8)
            };
            let (p, r) = mismatch(&local)?;
            println!(
                "{:<28} pos {p:6.2} mm  rot {r:6.2} mrad",
                format!("local h={h} nf={}", feat(&pairs[0].x).len())
            );
        }
    }
    Ok(())
}
