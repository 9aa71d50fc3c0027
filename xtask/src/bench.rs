//! `cargo xtask bench`: the performance targets of DESIGN §9, measured in one run.
//!
//! The step rate is compared with Debian's `mujoco-testspeed` on the same MJCF, alternating
//! the two several times and taking medians, so that load from other processes hits both.

use std::path::Path;
use std::process::{Command, Stdio};

use anyhow::{Context, Result, bail};
use serde_json::{Value, json};

const SCENE: &str = "mujoco/assets/arm_two_cubes.xml";
const NSTEP: usize = 20_000;
const ROUNDS: usize = 5;

fn testspeed_steps_per_s(scene: &Path) -> Result<f64> {
    // ctrlnoise 0: passive dynamics from qpos0, the same rollout as bench_core. stdin is the
    // null device because 2.2.2 waits for Enter after a fatal error.
    let out = Command::new("mujoco-testspeed")
        .arg(scene)
        .args([NSTEP.to_string(), "1".into(), "0".into()])
        .stdin(Stdio::null())
        .output()
        .context("cannot run mujoco-testspeed (package libmujoco-samples)")?;
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text
        .lines()
        .find(|l| l.contains("Steps per second"))
        .with_context(|| format!("unexpected mujoco-testspeed output:\n{text}"))?;
    let value = line.rsplit(':').next().unwrap_or("").trim();
    value
        .parse()
        .with_context(|| format!("cannot parse {value:?} from mujoco-testspeed"))
}

/// Runs the release example `name` with `args` and parses the JSON object it prints last.
fn example_json(root: &Path, name: &str, args: &[&str]) -> Result<Value> {
    let binary = root.join("target/release/examples").join(name);
    let out = Command::new(&binary)
        .args(args)
        .stderr(Stdio::inherit())
        .output()
        .with_context(|| format!("cannot run {}", binary.display()))?;
    if !out.status.success() {
        bail!("{name} failed ({})", out.status);
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let last = text
        .lines()
        .last()
        .with_context(|| format!("{name} printed nothing"))?;
    serde_json::from_str(last).with_context(|| format!("{name} printed {last:?}"))
}

fn bench_core(root: &Path, scene: &Path) -> Result<Value> {
    let scene = scene.to_string_lossy();
    example_json(root, "bench_core", &[&scene, &NSTEP.to_string()])
}

/// Per task: solver episodes through the env against bare `mj_step` on their recorded inputs
/// (`tasks/examples/bench_tasks.rs`), and `mujoco-testspeed` on the task's scene file.
fn bench_tasks(root: &Path) -> Result<Value> {
    let mut runs = Vec::new();
    for _ in 0..ROUNDS {
        runs.push(example_json(root, "bench_tasks", &["20"])?);
    }
    let tasks: Vec<String> = runs[0]
        .as_object()
        .context("bench_tasks JSON is not an object")?
        .keys()
        .cloned()
        .collect();
    let mut out = serde_json::Map::new();
    for key in [
        "env_steps_per_s",
        "c_steps_per_s",
        "env_vs_raw",
        "episode_ms",
    ] {
        out.insert(key.to_string(), json!({}));
    }
    for task in &tasks {
        let field = |k: &str| -> Result<f64> {
            Ok(median(
                runs.iter()
                    .map(|r| {
                        r[task][k]
                            .as_f64()
                            .with_context(|| format!("{task} lacks {k}"))
                    })
                    .collect::<Result<Vec<_>>>()?,
            ))
        };
        let scene = runs[0][task]["scene"]
            .as_str()
            .with_context(|| format!("{task} lacks scene"))?;
        let c = median(
            (0..ROUNDS)
                .map(|_| testspeed_steps_per_s(&root.join(scene)))
                .collect::<Result<Vec<_>>>()?,
        );
        out["env_steps_per_s"][task] = json!(field("env_steps_per_s")?);
        out["c_steps_per_s"][task] = json!(c);
        out["env_vs_raw"][task] = json!(field("env_vs_raw")?);
        out["episode_ms"][task] = json!(field("episode_ms")?);
    }
    Ok(Value::Object(out))
}

/// The vision stack on StackCube's base camera (`eval/examples/bench_vision.rs`): render
/// rates, localization, and control steps per second perceiving from renders against the
/// projected-pixel perception, medians over the rounds.
fn bench_vision(root: &Path) -> Result<Value> {
    let mut runs = Vec::new();
    for _ in 0..ROUNDS {
        runs.push(example_json(root, "bench_vision", &[])?);
    }
    let mut out = serde_json::Map::new();
    for key in runs[0]
        .as_object()
        .context("bench_vision JSON is not an object")?
        .keys()
    {
        let values = runs
            .iter()
            .map(|r| {
                r[key]
                    .as_f64()
                    .with_context(|| format!("bench_vision lacks {key}"))
            })
            .collect::<Result<Vec<_>>>()?;
        out.insert(key.clone(), json!(median(values)));
    }
    Ok(Value::Object(out))
}

fn median(mut xs: Vec<f64>) -> f64 {
    xs.sort_by(f64::total_cmp);
    xs[xs.len() / 2]
}

pub fn run(root: &Path, json_out: bool) -> Result<()> {
    crate::process::cargo(&[
        "build",
        "--release",
        "--quiet",
        "-p",
        "mujoco",
        "--example",
        "bench_core",
    ])?;
    crate::process::cargo(&[
        "build",
        "--release",
        "--quiet",
        "-p",
        "tasks",
        "--example",
        "bench_tasks",
    ])?;
    crate::process::cargo(&[
        "build",
        "--release",
        "--quiet",
        "-p",
        "eval",
        "--example",
        "bench_vision",
    ])?;
    let scene = root.join(SCENE);
    let (mut c, mut rust, mut restore, mut copy, mut fps) =
        (vec![], vec![], vec![], vec![], vec![]);
    let mut gl = String::new();
    for round in 0..ROUNDS {
        c.push(testspeed_steps_per_s(&scene)?);
        let r = bench_core(root, &scene)?;
        let get = |k: &str| {
            r[k].as_f64()
                .with_context(|| format!("bench_core JSON lacks {k}"))
        };
        rust.push(get("steps_per_s")?);
        restore.push(get("snapshot_restore_us")?);
        copy.push(get("copydata_us")?);
        fps.push(get("render_fps_128")?);
        gl = r["gl_renderer"].as_str().unwrap_or("").to_string();
        eprintln!(
            "bench round {}/{ROUNDS}: C {:.0} steps/s, Rust {:.0} steps/s",
            round + 1,
            c[round],
            rust[round]
        );
    }
    let (c, rust) = (median(c), median(rust));
    let per_task = bench_tasks(root)?;
    let mut result = json!({
        "scene": SCENE,
        "nstep": NSTEP,
        "rounds": ROUNDS,
        "c_steps_per_s": c,
        "rust_steps_per_s": rust,
        "step_ratio_vs_c": rust / c,
        "snapshot_restore_us": median(restore),
        "copydata_us": median(copy),
        "render_fps_128": median(fps),
        "gl_renderer": gl,
        "cpus": std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1),
    });
    for (key, per) in per_task.as_object().expect("built as an object") {
        result[key] = per.clone();
    }
    let vision = bench_vision(root)?;
    for (key, value) in vision.as_object().expect("built as an object") {
        result[key] = value.clone();
    }
    if !json_out {
        #[allow(
            clippy::print_stdout,
            reason = "a report on the terminal is this command's output"
        )]
        {
            println!(
                "step rate      {rust:>10.0} steps/s (Rust)  vs {c:>10.0} (mujoco-testspeed): ratio {:.3}",
                rust / c
            );
            println!(
                "snapshot       {:>10.3} us restore       vs {:>10.1} us mj_copyData",
                result["snapshot_restore_us"], result["copydata_us"]
            );
            println!(
                "render 128x128 {:>10.1} frames/s (RGB + depth + segmentation, {gl})",
                result["render_fps_128"]
            );
            println!(
                "vision         {:>10.1} frames/s StackCube base camera RGB + depth + seg, {:.1} depth + seg (one pass); {:.0} cube fits/s; {:.1} vision steps/s vs {:.1} state steps/s",
                result["render_fps_task_128"].as_f64().unwrap_or(f64::NAN),
                result["render_fps_task_128_depth_seg"]
                    .as_f64()
                    .unwrap_or(f64::NAN),
                result["localize_per_s"].as_f64().unwrap_or(f64::NAN),
                result["vision_steps_per_s"].as_f64().unwrap_or(f64::NAN),
                result["state_steps_per_s"].as_f64().unwrap_or(f64::NAN),
            );
            println!();
            println!(
                "| task | env control steps/s | mujoco-testspeed steps/s | env vs raw mj_step | episode ms |"
            );
            println!("|---|---|---|---|---|");
            for task in per_task["env_steps_per_s"]
                .as_object()
                .expect("object")
                .keys()
            {
                println!(
                    "| {task} | {:.0} | {:.0} | {:.3} | {:.1} |",
                    per_task["env_steps_per_s"][task]
                        .as_f64()
                        .unwrap_or(f64::NAN),
                    per_task["c_steps_per_s"][task].as_f64().unwrap_or(f64::NAN),
                    per_task["env_vs_raw"][task].as_f64().unwrap_or(f64::NAN),
                    per_task["episode_ms"][task].as_f64().unwrap_or(f64::NAN),
                );
            }
        }
    }
    if json_out {
        #[allow(
            clippy::print_stdout,
            reason = "the JSON line is this command's output"
        )]
        {
            println!("{result}");
        }
    }
    Ok(())
}
