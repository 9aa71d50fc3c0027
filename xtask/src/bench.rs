//! `cargo xtask bench`: the performance targets of DESIGN §9, measured in one run.
//!
//! The step rate is compared with Debian's `mujoco-testspeed` on the same MJCF, alternating
//! the two several times and taking medians, so that load from other processes hits both.

use std::path::Path;
use std::process::{Command, Stdio};

use anyhow::{Context, Result, bail};
use serde_json::{Value, json};

const SCENE: &str = "mujoco/assets/arm_two_cubes.xml";

/// How much a bench run measures, and with which build.
#[derive(Debug, Clone, Copy)]
pub struct Scale {
    /// Physics steps per `mujoco-testspeed` and `bench_core` run.
    nstep: usize,
    /// Alternations of each measurement (medians over them).
    rounds: usize,
    /// Solver episodes per task and round.
    task_episodes: usize,
    /// Source episodes of the vision bench per round.
    vision_episodes: usize,
    /// Episodes of random actions per task and round in the side-by-side with ManiSkill.
    random_episodes: usize,
    /// The cargo profile of the examples (`release`, or the test suite's `dev`).
    release: bool,
}

impl Scale {
    /// The measurement (DESIGN §9).
    pub const FULL: Scale = Scale {
        nstep: 20_000,
        rounds: 5,
        task_episodes: 20,
        vision_episodes: 8,
        random_episodes: 20,
        release: true,
    };
    /// A check that every measurement runs and reports every key, with the test suite's
    /// build (already built by `cargo test`): its numbers mean nothing.
    pub const QUICK: Scale = Scale {
        nstep: 500,
        rounds: 1,
        task_episodes: 2,
        vision_episodes: 1,
        random_episodes: 1,
        release: false,
    };

    fn examples_dir(self, root: &Path) -> std::path::PathBuf {
        root.join("target")
            .join(if self.release { "release" } else { "debug" })
            .join("examples")
    }
}

/// The scalar keys of the JSON report (beside `per_task` and `gl_renderer`).
pub const KEYS: &[&str] = &[
    "nstep",
    "rounds",
    "c_steps_per_s",
    "rust_steps_per_s",
    "step_ratio_vs_c",
    "snapshot_restore_us",
    "copydata_us",
    "render_fps_128",
    "cpus",
    "render_fps_task_128",
    "render_fps_task_128_depth_seg",
    "render_fps_task_128_default_tessellation",
    "localize_per_s",
    "vision_steps_per_s",
    "state_steps_per_s",
];

/// The keys of each task's entry in `per_task`.
pub const TASK_KEYS: &[&str] = &[
    "env_steps_per_s",
    "c_steps_per_s",
    "env_vs_raw",
    "episode_ms",
];

fn testspeed_steps_per_s(scene: &Path, scale: Scale) -> Result<f64> {
    // ctrlnoise 0: passive dynamics from qpos0, the same rollout as bench_core. stdin is the
    // null device because 2.2.2 waits for Enter after a fatal error.
    let out = Command::new("mujoco-testspeed")
        .arg(scene)
        .args([scale.nstep.to_string(), "1".into(), "0".into()])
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

/// Runs the example `name` with `args` and parses the JSON object it prints last.
fn example_json(root: &Path, scale: Scale, name: &str, args: &[&str]) -> Result<Value> {
    let binary = scale.examples_dir(root).join(name);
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

fn bench_core(root: &Path, scale: Scale, scene: &Path) -> Result<Value> {
    let scene = scene.to_string_lossy();
    example_json(
        root,
        scale,
        "bench_core",
        &[&scene, &scale.nstep.to_string()],
    )
}

/// Per task: solver episodes through the env against bare `mj_step` on their recorded inputs
/// (`tasks/examples/bench_tasks.rs`), and `mujoco-testspeed` on the task's scene file.
fn bench_tasks(root: &Path, scale: Scale) -> Result<Value> {
    let mut runs = Vec::new();
    let episodes = scale.task_episodes.to_string();
    for _ in 0..scale.rounds {
        runs.push(example_json(root, scale, "bench_tasks", &[&episodes])?);
    }
    let tasks: Vec<String> = runs[0]
        .as_object()
        .context("bench_tasks JSON is not an object")?
        .keys()
        .cloned()
        .collect();
    let mut out = serde_json::Map::new();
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
            (0..scale.rounds)
                .map(|_| testspeed_steps_per_s(&root.join(scene), scale))
                .collect::<Result<Vec<_>>>()?,
        );
        out.insert(
            task.clone(),
            json!({
                "scene": scene,
                "env_steps_per_s": field("env_steps_per_s")?,
                "c_steps_per_s": c,
                "env_vs_raw": field("env_vs_raw")?,
                "episode_ms": field("episode_ms")?,
            }),
        );
    }
    Ok(Value::Object(out))
}

/// The vision stack on StackCube's base camera (`eval/examples/bench_vision.rs`): render
/// rates, localization, and control steps per second perceiving from renders against the
/// projected-pixel perception, medians over the rounds.
fn bench_vision(root: &Path, scale: Scale) -> Result<Value> {
    let mut runs = Vec::new();
    let episodes = scale.vision_episodes.to_string();
    for _ in 0..scale.rounds {
        runs.push(example_json(root, scale, "bench_vision", &[&episodes])?);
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

/// ManiSkill 3.0.1's own replay of its reference demonstrations, whole process
/// (`python -m mani_skill.trajectory.replay_trajectory -b physx_cpu`, one process, on a
/// 2-core machine of this kind; measured for issue 36), seconds per file of five episodes.
const MANISKILL_REPLAY_S: &[(&str, f64)] = &[("PickCube-v1", 4.7), ("StackCube-v1", 5.5)];

/// `csa replay --maniskill` of each task's reference demonstrations (`../shared/reference/
/// maniskill_demos/`), whole process (reading the HDF5, building the scenes, replaying every
/// episode and comparing it), median wall time over the rounds, against ManiSkill's own replay
/// of the same file where it was measured.
fn bench_replay(root: &Path, scale: Scale) -> Result<Value> {
    let csa = root
        .join("target")
        .join(if scale.release { "release" } else { "debug" })
        .join("csa");
    let demos = root.join("../shared/reference/maniskill_demos");
    let mut out = serde_json::Map::new();
    for task in [
        "PickCube-v1",
        "StackCube-v1",
        "PushCube-v1",
        "PegInsertionSide-v1",
    ] {
        let file = demos.join(task).join("trajectory.h5");
        let mut times = Vec::new();
        for _ in 0..scale.rounds {
            let start = std::time::Instant::now();
            let status = Command::new(&csa)
                .args(["replay", "--json", "--maniskill"])
                .arg(&file)
                .stdout(Stdio::null())
                .status()
                .with_context(|| format!("cannot run {}", csa.display()))?;
            if !status.success() {
                bail!(
                    "csa replay --maniskill {} failed ({status})",
                    file.display()
                );
            }
            times.push(start.elapsed().as_secs_f64());
        }
        let replay_s = median(times);
        let mut entry = json!({ "replay_s": replay_s });
        if let Some((_, theirs)) = MANISKILL_REPLAY_S.iter().find(|(t, _)| *t == task) {
            entry["maniskill_replay_s"] = json!(theirs);
            entry["speedup_vs_maniskill"] = json!(theirs / replay_s);
        }
        out.insert(task.to_string(), entry);
    }
    Ok(Value::Object(out))
}

/// The tasks of the side-by-side with ManiSkill, all with `pd_ee_delta_pose`.
const SIDE_BY_SIDE_TASKS: &[&str] = &[
    "StackCube-v1",
    "PickCube-v1",
    "PushCube-v1",
    "PegInsertionSide-v1",
];

/// Control steps of each random-action episode in the side-by-side.
const RANDOM_EPISODE_STEPS: usize = 100;

/// The environment variable naming a Python that has ManiSkill 3.0.1 (not something the
/// project installs: it brings torch and SAPIEN, several GiB).
pub const MANISKILL_PYTHON: &str = "CSA_MANISKILL_PYTHON";

/// The same random-action loop on our env (`tasks/examples/random_steps.rs`) and, when
/// [`MANISKILL_PYTHON`] names a Python with ManiSkill, on ManiSkill's CPU PhysX
/// (`xtask/maniskill_speed.py`), one after the other in each round so that load from
/// other processes hits both; medians over the rounds, per task.
fn bench_side_by_side(root: &Path, scale: Scale) -> Result<Value> {
    let python = std::env::var_os(MANISKILL_PYTHON);
    let episodes = scale.random_episodes.to_string();
    let steps = RANDOM_EPISODE_STEPS.to_string();
    let args = |task: &'static str| [task, "pd_ee_delta_pose", &episodes, &steps];
    let steps_per_s = |out: &Value, who: &str| -> Result<f64> {
        out["steps_per_s"]
            .as_f64()
            .with_context(|| format!("{who}'s random-action run printed no steps_per_s: {out}"))
    };
    let mut out = serde_json::Map::new();
    for &task in SIDE_BY_SIDE_TASKS {
        let (mut ours, mut theirs) = (Vec::new(), Vec::new());
        for _ in 0..scale.rounds {
            let r = example_json(root, scale, "random_steps", &args(task))?;
            ours.push(steps_per_s(&r, "random_steps")?);
            if let Some(python) = &python {
                let output = Command::new(python)
                    .arg(root.join("xtask/maniskill_speed.py"))
                    .args(args(task))
                    .stderr(Stdio::null())
                    .output()
                    .with_context(|| format!("cannot run {MANISKILL_PYTHON}={python:?}"))?;
                if !output.status.success() {
                    bail!(
                        "xtask/maniskill_speed.py {task} failed under {MANISKILL_PYTHON}={python:?} \
                         ({}); that Python needs mani_skill 3.0.1",
                        output.status
                    );
                }
                let text = String::from_utf8_lossy(&output.stdout);
                let last = text.lines().last().unwrap_or("");
                let r: Value = serde_json::from_str(last).with_context(|| {
                    format!("xtask/maniskill_speed.py {task} printed {last:?}, not JSON")
                })?;
                theirs.push(steps_per_s(&r, "ManiSkill")?);
            }
        }
        let ours = median(ours);
        let mut entry = json!({ "steps_per_s": ours });
        if !theirs.is_empty() {
            let theirs = median(theirs);
            entry["maniskill_steps_per_s"] = json!(theirs);
            entry["speedup_vs_maniskill"] = json!(ours / theirs);
        }
        out.insert(task.to_string(), entry);
    }
    Ok(Value::Object(out))
}

fn median(mut xs: Vec<f64>) -> f64 {
    xs.sort_by(f64::total_cmp);
    xs[xs.len() / 2]
}

/// Every key of [`KEYS`] a finite number, and every task in `per_task` (`bench_tasks` runs
/// every registered task, or fails) with every key of [`TASK_KEYS`] finite.
pub fn check_report(report: &Value) -> Result<()> {
    let finite = |v: &Value, what: &str| -> Result<()> {
        match v.as_f64() {
            Some(x) if x.is_finite() => Ok(()),
            _ => bail!("the bench report's {what} is {v}, not a finite number"),
        }
    };
    for key in KEYS {
        finite(&report[key], key)?;
    }
    let tasks = report["per_task"]
        .as_object()
        .filter(|t| !t.is_empty())
        .context("the bench report has no per_task entries")?;
    let replays = report["replay"]
        .as_object()
        .filter(|t| !t.is_empty())
        .context("the bench report has no replay entries")?;
    for (task, entry) in replays {
        finite(&entry["replay_s"], &format!("replay.{task}.replay_s"))?;
    }
    for task in SIDE_BY_SIDE_TASKS {
        finite(
            &report["side_by_side"][task]["steps_per_s"],
            &format!("side_by_side.{task}.steps_per_s"),
        )?;
    }
    for task in tasks.keys() {
        for key in TASK_KEYS {
            finite(
                &report["per_task"][task][key],
                &format!("per_task.{task}.{key}"),
            )?;
        }
    }
    Ok(())
}

pub fn run(root: &Path, json_out: bool, scale: Scale) -> Result<()> {
    if scale.release {
        for (package, example) in [
            ("mujoco", "bench_core"),
            ("tasks", "bench_tasks"),
            ("tasks", "random_steps"),
            ("eval", "bench_vision"),
        ] {
            crate::process::cargo(&[
                "build",
                "--release",
                "--quiet",
                "-p",
                package,
                "--example",
                example,
            ])?;
        }
        crate::process::cargo(&["build", "--release", "--quiet", "-p", "csa"])?;
    } else {
        // The test build's examples, with the features `cargo test --workspace` unified
        // (building one package's example alone re-resolves them and recompiles candle and
        // the rest: 4.5 min on 2 cores after the test suite). A no-op after the suite.
        crate::process::cargo(&["build", "--quiet", "--workspace", "--examples"])?;
    }
    let scene = root.join(SCENE);
    let (mut c, mut rust, mut restore, mut copy, mut fps) =
        (vec![], vec![], vec![], vec![], vec![]);
    let mut gl = String::new();
    let rounds = scale.rounds;
    for round in 0..rounds {
        c.push(testspeed_steps_per_s(&scene, scale)?);
        let r = bench_core(root, scale, &scene)?;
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
            "bench round {}/{rounds}: C {:.0} steps/s, Rust {:.0} steps/s",
            round + 1,
            c[round],
            rust[round]
        );
    }
    let (c, rust) = (median(c), median(rust));
    let per_task = bench_tasks(root, scale)?;
    let mut result = json!({
        "scene": SCENE,
        "nstep": scale.nstep,
        "rounds": rounds,
        "c_steps_per_s": c,
        "rust_steps_per_s": rust,
        "step_ratio_vs_c": rust / c,
        "snapshot_restore_us": median(restore),
        "copydata_us": median(copy),
        "render_fps_128": median(fps),
        "gl_renderer": gl,
        "cpus": std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1),
    });
    result["per_task"] = per_task.clone();
    let replay = bench_replay(root, scale)?;
    result["replay"] = replay.clone();
    let side_by_side = bench_side_by_side(root, scale)?;
    result["side_by_side"] = side_by_side.clone();
    let vision = bench_vision(root, scale)?;
    for (key, value) in vision.as_object().expect("built as an object") {
        result[key] = value.clone();
    }
    check_report(&result)?;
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
            for (task, t) in per_task.as_object().expect("built as an object") {
                let num = |k: &str| t[k].as_f64().unwrap_or(f64::NAN);
                println!(
                    "| {task} | {:.0} | {:.0} | {:.3} | {:.1} |",
                    num("env_steps_per_s"),
                    num("c_steps_per_s"),
                    num("env_vs_raw"),
                    num("episode_ms"),
                );
            }
            println!();
            println!(
                "| ManiSkill demos replayed (5 episodes) | csa replay s | ManiSkill's replay s | speed-up |"
            );
            println!("|---|---|---|---|");
            for (task, t) in replay.as_object().expect("built as an object") {
                let num = |k: &str| t[k].as_f64().map_or("–".to_string(), |x| format!("{x:.2}"));
                println!(
                    "| {task} | {} | {} | {} |",
                    num("replay_s"),
                    num("maniskill_replay_s"),
                    num("speedup_vs_maniskill"),
                );
            }
            println!();
            println!(
                "| random actions, pd_ee_delta_pose, side by side | env steps/s | ManiSkill CPU steps/s | speed-up |"
            );
            println!("|---|---|---|---|");
            for (task, t) in side_by_side.as_object().expect("built as an object") {
                let num = |k: &str, digits: usize| {
                    t[k].as_f64()
                        .map_or("–".to_string(), |x| format!("{x:.digits$}"))
                };
                println!(
                    "| {task} | {} | {} | {} |",
                    num("steps_per_s", 0),
                    num("maniskill_steps_per_s", 0),
                    num("speedup_vs_maniskill", 1),
                );
            }
            if std::env::var_os(MANISKILL_PYTHON).is_none() {
                println!(
                    "(ManiSkill not measured: set {MANISKILL_PYTHON} to a Python that has \
                     mani_skill 3.0.1 to run its half)"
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
