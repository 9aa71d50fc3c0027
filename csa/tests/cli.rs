//! Runs the built `csa` binary: `solve --json` prints the fixed report keys on its last line,
//! `rollout` writes a GIF, a strip and a trajectory with one entry per step, a bad
//! `--seeds` fails naming the flag, a count of seeds is `--n-seeds`, the Slurm internals are
//! hidden from the help, progress reaches a stderr that is not a terminal, and `profile`
//! computes the seed `run` computes.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use image::AnimationDecoder;

fn csa(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_csa"))
        .args(args)
        .output()
        .expect("the csa binary runs")
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

#[test]
fn solve_json_reports_the_fixed_keys() {
    let out = csa(&[
        "solve",
        "--task",
        "PushCube-v1",
        "--controller",
        "pd_ee_delta_pose",
        "--seeds",
        "0..3",
        "--json",
    ]);
    assert!(out.status.success(), "stderr: {}", text(&out.stderr));
    let stdout = text(&out.stdout);
    let last = stdout.lines().last().expect("some output");
    let report: serde_json::Value = serde_json::from_str(last).expect("last line is JSON");
    for key in [
        "task",
        "controller",
        "n",
        "success_rate",
        "mean_steps",
        "wall_ms_per_episode",
    ] {
        assert!(report.get(key).is_some(), "missing key {key} in {last}");
    }
    assert_eq!(report["task"], "PushCube-v1");
    assert_eq!(report["controller"], "pd_ee_delta_pose");
    assert_eq!(report["n"], 3);
    let rate = report["success_rate"].as_f64().expect("a number");
    assert!((0.0..=1.0).contains(&rate), "success_rate {rate}");
}

#[test]
fn solve_rejects_an_empty_seed_range_naming_the_flag() {
    let out = csa(&["solve", "--task", "PushCube-v1", "--seeds", "5..2"]);
    assert!(!out.status.success());
    let stderr = text(&out.stderr);
    assert!(stderr.contains("--seeds"), "stderr: {stderr}");
    assert!(stderr.contains("A..B"), "stderr: {stderr}");
}

#[test]
fn a_count_of_seeds_is_n_seeds_and_seeds_always_names_seeds() {
    let help = text(&csa(&["run", "--help"]).stdout);
    assert!(help.contains("--n-seeds"), "{help}");
    assert!(!help.contains("--seeds "), "{help}");
    // `--seeds` means a set of seeds wherever it is accepted.
    for command in ["solve", "calibrate", "sweep"] {
        let help = text(&csa(&[command, "--help"]).stdout);
        assert!(help.contains("--seeds"), "{command}: {help}");
        assert!(!help.contains("--n-seeds"), "{command}: {help}");
    }
    let out = csa(&[
        "run",
        "--config",
        "configs/push-residual.toml",
        "--seeds",
        "1",
    ]);
    assert!(!out.status.success());
    let stderr = text(&out.stderr);
    assert!(stderr.contains("--seeds"), "stderr: {stderr}");
}

#[test]
fn the_slurm_internals_are_hidden_from_the_help_but_still_run() {
    let help = text(&csa(&["--help"]).stdout);
    for shown in ["run", "sweep", "status", "solve"] {
        assert!(
            help.contains(&format!("  {shown} ")),
            "{shown} missing: {help}"
        );
    }
    for hidden in ["unit", "merge"] {
        assert!(
            !help.contains(&format!("  {hidden} ")),
            "{hidden} shown: {help}"
        );
        let out = csa(&[hidden, "--help"]);
        assert!(
            out.status.success(),
            "{hidden} --help: {}",
            text(&out.stderr)
        );
        assert!(text(&out.stdout).contains("--submission"));
    }
    let run = text(&csa(&["run", "--help"]).stdout);
    assert!(run.contains("Examples:"), "{run}");
}

/// Controllers, robots and arms are closed sets: `--help` lists them, and a wrong one is
/// refused with the list.
#[test]
fn closed_sets_list_their_values_in_the_help_and_the_error() {
    let help = text(&csa(&["solve", "--help"]).stdout);
    assert!(
        help.contains("possible values: pd_joint_delta_pos, pd_joint_pos, pd_ee_delta_pose"),
        "{help}"
    );
    assert!(
        help.contains("possible values: panda, panda_wristcam"),
        "{help}"
    );
    let help = text(&csa(&["rollout", "--help"]).stdout);
    assert!(
        help.contains("compose_fewshot") && help.contains("oracle_mixed"),
        "{help}"
    );
    let out = csa(&[
        "solve",
        "--task",
        "PushCube-v1",
        "--controller",
        "pd_ee_pose",
    ]);
    assert!(!out.status.success());
    let stderr = text(&out.stderr);
    assert!(
        stderr.contains("--controller") && stderr.contains("pd_ee_delta_pose"),
        "{stderr}"
    );
}

/// The test's stderr is a pipe, as in a Slurm log or under `nohup`: progress comes as plain
/// lines, each tenth of the work, and the last says it all ran.
#[test]
fn progress_reaches_a_stderr_that_is_not_a_terminal() {
    let out = csa(&[
        "solve",
        "--task",
        "PushCube-v1",
        "--seeds",
        "0..4",
        "--json",
    ]);
    assert!(out.status.success(), "stderr: {}", text(&out.stderr));
    let stderr = text(&out.stderr);
    let lines: Vec<&str> = stderr.lines().filter(|l| l.contains(" seeds (")).collect();
    assert_eq!(lines.len(), 4, "one line per seed of 4: {stderr}");
    assert!(
        lines[3].starts_with("PushCube-v1 pd_ee_delta_pose: 4/4 seeds"),
        "{stderr}"
    );
}

#[test]
fn rollout_writes_gif_strip_and_trajectory() {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("csa_rollout_pick_cube_seed1");
    let _ = std::fs::remove_dir_all(&dir);
    let out = csa(&[
        "rollout",
        "--task",
        "PickCube-v1",
        "--seed",
        "1",
        "--out",
        dir.to_str().expect("utf-8 path"),
    ]);
    assert!(out.status.success(), "stderr: {}", text(&out.stderr));
    for name in ["rollout.gif", "strip.png", "trajectory.json"] {
        assert!(dir.join(name).is_file(), "{name} missing");
    }

    let gif = std::fs::File::open(dir.join("rollout.gif")).expect("gif opens");
    let decoder =
        image::codecs::gif::GifDecoder::new(std::io::BufReader::new(gif)).expect("gif decodes");
    let frames = decoder
        .into_frames()
        .collect_frames()
        .expect("frames decode");
    assert!(frames.len() > 1, "{} frames", frames.len());
    // --every 1: one frame per 50 ms control step.
    assert_eq!(frames[0].delay().numer_denom_ms(), (50, 1));

    let strip = image::open(dir.join("strip.png")).expect("png decodes");
    assert!(strip.width() > strip.height());

    let json = std::fs::read_to_string(dir.join("trajectory.json")).expect("json reads");
    let t: serde_json::Value = serde_json::from_str(&json).expect("valid JSON");
    let steps = t["steps"].as_array().expect("steps array");
    assert!(!steps.is_empty());
    for (i, step) in steps.iter().enumerate() {
        assert_eq!(
            step["step"].as_u64(),
            Some(i as u64 + 1),
            "one entry per step"
        );
        for key in ["phase", "action", "tcp_pos", "objects", "success"] {
            assert!(step.get(key).is_some(), "step {i} lacks {key}");
        }
    }
    assert_eq!(t["seed"], 1);
    assert_eq!(t["task"], "PickCube-v1");
    assert_eq!(t["controller"], "pd_ee_delta_pose");
    let last_success = steps.last().and_then(|s| s["success"].as_bool());
    assert_eq!(t["success"].as_bool(), last_success);
    if t["success"] == true {
        assert_eq!(t["success_step"].as_u64(), Some(steps.len() as u64));
    }
}

/// The per-seed results, timings removed.
fn episodes_without_timings(stdout: &[u8]) -> Vec<serde_json::Value> {
    let stdout = text(stdout);
    let last = stdout.lines().last().expect("some output");
    let report: serde_json::Value = serde_json::from_str(last).expect("last line is JSON");
    let mut episodes = report["episodes"].as_array().expect("episodes").clone();
    for e in &mut episodes {
        e.as_object_mut().expect("an object").remove("wall_ms");
    }
    episodes
}

#[test]
fn solve_results_do_not_depend_on_the_thread_count() {
    let run = |threads: &str| {
        let out = csa(&[
            "solve",
            "--task",
            "PushCube-v1",
            "--seeds",
            "4,0,2,1",
            "--json",
            "--threads",
            threads,
        ]);
        assert!(out.status.success(), "stderr: {}", text(&out.stderr));
        episodes_without_timings(&out.stdout)
    };
    let one = run("1");
    assert_eq!(one.len(), 4);
    let seeds: Vec<_> = one.iter().map(|e| e["seed"].as_u64()).collect();
    assert_eq!(
        seeds,
        [Some(4), Some(0), Some(2), Some(1)],
        "seed order kept"
    );
    assert_eq!(one, run("2"));
}

/// `rollout --config` fits a protocol's seed as its runs do and records one evaluation
/// episode per arm: where the committed seed result is all-or-nothing on the mix, the
/// recorded episode must agree with it; the GIF has one frame per step of the longest
/// episode, and one for its end. A mix the protocol does not hold out is refused, naming it.
#[test]
fn a_deployed_rollout_records_each_arm_as_the_protocol_runs_it() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let config = root.join("configs/stack-residual.toml");
    let out_dir = std::env::temp_dir().join(format!("csa-deployed-{}", std::process::id()));
    let out = csa(&[
        "rollout",
        "--config",
        config.to_str().unwrap(),
        "--mix",
        "obs+dyn",
        "--arm",
        "zero_shot,compose",
        "--out",
        out_dir.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "stderr: {}", text(&out.stderr));
    let episode: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out_dir.join("episode.json")).unwrap()).unwrap();
    let seed: serde_json::Value = serde_json::from_slice(
        &std::fs::read(root.join("results/stack-residual/main/seeds/100.json")).unwrap(),
    )
    .unwrap();
    let arms = episode["arms"].as_array().unwrap();
    assert_eq!(arms.len(), 2);
    let mut longest = 0;
    for arm in arms {
        let name = arm["arm"].as_str().unwrap();
        let mean = seed["success"][name]["obs+dyn"].as_f64().unwrap();
        if mean == 0.0 || mean == 1.0 {
            assert_eq!(arm["success"].as_bool(), Some(mean == 1.0), "{name}");
        }
        let steps = arm["steps"].as_u64().unwrap() as usize;
        // One entry per step and one for the final state.
        let frames = arm["perception_error_cm"].as_array().unwrap().len();
        assert_eq!(frames, steps + 1, "{name}");
        longest = longest.max(frames);
        assert!(out_dir.join(format!("{name}.png")).is_file());
    }
    let file = std::fs::File::open(out_dir.join("deployed.gif")).unwrap();
    let frames = image::codecs::gif::GifDecoder::new(std::io::BufReader::new(file))
        .unwrap()
        .into_frames()
        .count();
    assert_eq!(frames, longest);
    std::fs::remove_dir_all(&out_dir).unwrap();

    let bad = csa(&[
        "rollout",
        "--config",
        config.to_str().unwrap(),
        "--mix",
        "obs+pol",
        "--out",
        "/tmp/unused",
    ]);
    assert!(!bad.status.success());
    let err = text(&bad.stderr);
    assert!(err.contains("obs+pol") && err.contains("held-out"), "{err}");
}

/// A Slurm flag with the local backend is refused, not ignored.
#[test]
fn a_slurm_flag_without_the_slurm_backend_is_refused() {
    let out = csa(&[
        "run",
        "--config",
        "../configs/push-residual.toml",
        "--poll-interval",
        "1",
    ]);
    assert!(!out.status.success());
    let stderr = text(&out.stderr);
    assert!(
        stderr.contains("--poll-interval") && stderr.contains("--backend slurm"),
        "stderr: {stderr}"
    );
}

/// `csa profile` computes the seed exactly as `csa run` does (the same bytes), and its
/// phases, nested by path, add up to its wall time.
#[test]
fn a_profile_computes_the_run_s_seed_and_its_phases_add_up_to_the_wall_time() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let config = root.join("configs/stack-residual.toml");
    let dir = std::env::temp_dir().join(format!("csa-profile-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let profiled = dir.join("profiled.json");
    let out = csa(&[
        "profile",
        "--config",
        config.to_str().unwrap(),
        "--quick",
        "--json",
        "--out",
        profiled.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "stderr: {}", text(&out.stderr));
    let run = csa(&[
        "run",
        "--config",
        config.to_str().unwrap(),
        "--quick",
        "--n-seeds",
        "1",
        "--fresh",
        "--results",
        dir.to_str().unwrap(),
    ]);
    assert!(run.status.success(), "stderr: {}", text(&run.stderr));
    assert_eq!(
        std::fs::read(&profiled).unwrap(),
        std::fs::read(dir.join("stack-residual/quick/seeds/100.json")).unwrap(),
        "the profiled seed differs from the run's"
    );

    let report: serde_json::Value =
        serde_json::from_str(text(&out.stdout).lines().last().unwrap()).unwrap();
    let phases = report["phases"].as_array().unwrap();
    let names: Vec<&str> = phases
        .iter()
        .map(|p| p["phase"].as_str().unwrap())
        .collect();
    for expected in [
        "probe collection",
        "single-factor fits > dynamics models and (ridge, mix) selection > validation step",
        "oracle probing and fit > transition probes",
        "closed loops: compose > physics step",
        "closed loops: singles (zero shot, own inverse) > physics step",
        "other",
    ] {
        assert!(
            names.contains(&expected),
            "no phase {expected:?} in {names:?}"
        );
    }
    let sum: f64 = phases
        .iter()
        .map(|p| p["self_seconds"].as_f64().unwrap())
        .sum();
    let wall = report["wall_seconds"].as_f64().unwrap();
    // Self times partition the wall time; the slack is the printing of durations as f64.
    assert!(
        (sum - wall).abs() < 1e-6 * wall.max(1.0),
        "{sum} against {wall}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Reusing identical closed loops and fits changes no byte: the same quick IGA seed (whose
/// gated arms repeat compose's correction) and the same two-cell sweep (whose cells share
/// the observation and policy singles) with reuse on and with `CSA_REUSE=off`; and reuse
/// happens (the profile counts it); a bad `CSA_REUSE` is refused by name.
#[test]
fn reuse_changes_no_byte_and_happens() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let dir = std::env::temp_dir().join(format!("csa-reuse-{}", std::process::id()));
    let run = |reuse: &str, args: &[&str]| {
        let out = Command::new(env!("CARGO_BIN_EXE_csa"))
            .args(args)
            .env("CSA_REUSE", reuse)
            .output()
            .expect("the csa binary runs");
        assert!(out.status.success(), "stderr: {}", text(&out.stderr));
        out
    };
    let iga = root.join("configs/iga.toml");
    let stack = root.join("configs/stack-residual.toml");
    for reuse in ["on", "off"] {
        let results = dir.join(reuse);
        let results = results.to_str().unwrap();
        run(
            reuse,
            &[
                "run",
                "--config",
                iga.to_str().unwrap(),
                "--quick",
                "--n-seeds",
                "1",
                "--fresh",
                "--results",
                results,
            ],
        );
        run(
            reuse,
            &[
                "sweep",
                "--config",
                stack.to_str().unwrap(),
                "--set",
                "dynamics.actuator_gain=0.97,0.98",
                "--singles",
                "--seeds",
                "0..1",
                "--name",
                "reuse",
                "--fresh",
                "--results",
                results,
            ],
        );
    }
    let mut compared = 0;
    for file in [
        "iga/quick/seeds/100.json".to_string(),
        "stack-residual/sweep-reuse/sweep.json".to_string(),
        "stack-residual/sweep-reuse/cells/dynamics.actuator_gain=0.97/seeds/0.json".to_string(),
        "stack-residual/sweep-reuse/cells/dynamics.actuator_gain=0.98/seeds/0.json".to_string(),
    ] {
        let on = std::fs::read(dir.join("on").join(&file)).unwrap();
        let off = std::fs::read(dir.join("off").join(&file)).unwrap();
        assert!(on == off, "{file} differs with reuse on and off");
        compared += 1;
    }
    assert_eq!(compared, 4);

    let profiled = run(
        "on",
        &[
            "profile",
            "--config",
            iga.to_str().unwrap(),
            "--quick",
            "--json",
        ],
    );
    let report: serde_json::Value =
        serde_json::from_str(text(&profiled.stdout).lines().last().unwrap()).unwrap();
    let reused: u64 = report["phases"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|p| p["phase"].as_str().unwrap().contains("reused"))
        .map(|p| p["calls"].as_u64().unwrap())
        .sum();
    // IGA's oracle-sparse gate deploys compose's correction on every mix, so at least one
    // closed loop per held-out mix is a reuse.
    assert!(reused >= 3, "reuse counted {reused} times: {report}");

    let bad = Command::new(env!("CARGO_BIN_EXE_csa"))
        .args(["list"])
        .env("CSA_REUSE", "maybe")
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(
        text(&bad.stderr).contains("CSA_REUSE=\"maybe\""),
        "{}",
        text(&bad.stderr)
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Results shared across processes (`CSA_CACHE`) change no byte: a quick IGA seed and a
/// two-cell singles sweep, run once with an empty cache folder and again in a second
/// process with the folder the first one filled, give the files a run without the folder
/// gives; the second process computes nothing it can read, and says so on its last line.
#[test]
fn a_second_process_reads_the_first_ones_results_and_writes_the_same_bytes() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let dir = std::env::temp_dir().join(format!("csa-shared-{}", std::process::id()));
    let cache = dir.join("cache");
    let iga = root.join("configs/iga.toml");
    let stack = root.join("configs/stack-residual.toml");
    let run = |results: &str, cache: Option<&Path>| -> Vec<String> {
        let results = dir.join(results);
        let results = results.to_str().unwrap();
        let commands: [&[&str]; 2] = [
            &[
                "run",
                "--config",
                iga.to_str().unwrap(),
                "--quick",
                "--n-seeds",
                "1",
                "--fresh",
                "--results",
                results,
            ],
            &[
                "sweep",
                "--config",
                stack.to_str().unwrap(),
                "--set",
                "dynamics.actuator_gain=0.97,0.98",
                "--singles",
                "--seeds",
                "0..1",
                "--name",
                "shared",
                "--fresh",
                "--results",
                results,
            ],
        ];
        commands
            .iter()
            .map(|args| {
                let mut command = Command::new(env!("CARGO_BIN_EXE_csa"));
                command.args(*args).env_remove("CSA_CACHE");
                if let Some(cache) = cache {
                    command.env("CSA_CACHE", cache);
                }
                let out = command.output().expect("the csa binary runs");
                assert!(out.status.success(), "stderr: {}", text(&out.stderr));
                let stderr = text(&out.stderr);
                stderr
                    .lines()
                    .rfind(|l| l.starts_with("work done once"))
                    .unwrap_or_else(|| panic!("no reuse line in: {stderr}"))
                    .to_string()
            })
            .collect()
    };
    run("alone", None);
    let first = run("first", Some(&cache));
    let second = run("second", Some(&cache));
    for file in [
        "iga/quick/seeds/100.json",
        "stack-residual/sweep-shared/sweep.json",
        "stack-residual/sweep-shared/cells/dynamics.actuator_gain=0.97/seeds/0.json",
        "stack-residual/sweep-shared/cells/dynamics.actuator_gain=0.98/seeds/0.json",
    ] {
        let alone = std::fs::read(dir.join("alone").join(file)).unwrap();
        for shared in ["first", "second"] {
            let bytes = std::fs::read(dir.join(shared).join(file)).unwrap();
            assert!(
                bytes == alone,
                "{file} of the {shared} run with CSA_CACHE differs"
            );
        }
    }
    // The reuse line: "work done once (scorings in closed loop, fits, BC source policies):
    // L, F and P computed; ... reused ...; L', F' and P' read from other processes of the
    // run (CSA_CACHE)".
    let numbers = |line: &str| -> Vec<u64> {
        line.split(|c: char| !c.is_ascii_digit())
            .filter(|w| !w.is_empty())
            .map(|w| w.parse().unwrap())
            .collect()
    };
    for (first, second) in first.iter().zip(&second) {
        let (f, s) = (numbers(first), numbers(second));
        assert_eq!(f.len(), 9, "{first}");
        assert!(f[0] + f[1] > 0, "the first process computed: {first}");
        assert_eq!(
            &s[..3],
            &[0, 0, 0],
            "the second process computed nothing: {second}"
        );
        assert!(
            s[6] + s[7] > 0,
            "the second process read from the first: {second}"
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `csa calibrate --record` writes the calibration record on the config's calibration seeds
/// (the table it prints), and refuses other seeds.
#[test]
fn calibrate_records_the_calibration_seeds_and_only_those() {
    let dir = std::env::temp_dir().join(format!("csa-calibration-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    // stack-residual with two calibration seeds, so the record is quick to make.
    let shipped = std::fs::read_to_string(root.join("configs/stack-residual.toml")).unwrap();
    let two = shipped.replace("calibration_seeds = 6", "calibration_seeds = 2");
    assert_ne!(two, shipped);
    let config = dir.join("stack-residual.toml");
    std::fs::write(&config, two).unwrap();
    let config = config.to_str().unwrap();
    let results = dir.join("results");
    let results = results.to_str().unwrap();
    let refused = csa(&[
        "calibrate",
        "--config",
        config,
        "--seeds",
        "0..3",
        "--record",
        "--results",
        results,
    ]);
    assert!(!refused.status.success());
    assert!(
        text(&refused.stderr).contains("calibration seeds"),
        "{}",
        text(&refused.stderr)
    );
    let out = csa(&[
        "calibrate",
        "--config",
        config,
        "--record",
        "--results",
        results,
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let path = dir.join("results/stack-residual/calibration/singles.json");
    let record: eval::calibration::CalibrationRecord =
        serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    let seeds: Vec<u64> = record.seeds.iter().map(|s| s.seed).collect();
    assert_eq!(seeds, vec![0, 1]);
    // One printed row per seed, with the rule's verdict.
    let printed = text(&out.stdout);
    assert_eq!(
        printed
            .lines()
            .filter(|l| l.ends_with("met") || l.ends_with("NOT"))
            .count(),
        2
    );
    assert!(record.markdown().contains("Calibration record"));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The committed documents are what `csa docs` writes from the committed results, configs
/// and `docs/src/` prose: an edit to any of them without `csa docs` (or `cargo xtask
/// reproduce`) leaves a stale document, and fails here, naming it.
#[test]
fn the_committed_documents_are_regenerated_from_the_committed_results() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let dir = std::env::temp_dir().join(format!("csa-docs-{}", std::process::id()));
    let out = csa(&[
        "docs",
        "--results",
        root.join("results").to_str().unwrap(),
        "--configs",
        root.join("configs").to_str().unwrap(),
        "--docs",
        dir.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "stderr: {}", text(&out.stderr));
    let mut compared = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let written = entry.unwrap().path();
        let name = written.file_name().unwrap().to_owned();
        let committed = root.join("docs").join(&name);
        assert!(
            std::fs::read(&written).unwrap() == std::fs::read(&committed).unwrap_or_default(),
            "{} is stale: run `cargo run --release -p csa -- docs`",
            committed.display()
        );
        compared += 1;
    }
    assert!(compared >= 7, "only {compared} documents written");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Every file under `dir`, relative to it, with its bytes.
fn files_under(dir: &std::path::Path) -> std::collections::BTreeMap<PathBuf, Vec<u8>> {
    let mut files = std::collections::BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else {
                let bytes = std::fs::read(&path).unwrap();
                files.insert(path.strip_prefix(dir).unwrap().to_path_buf(), bytes);
            }
        }
    }
    files
}

/// `csa run` and `csa sweep --planned` resumed from a copy of the committed stack-residual
/// results (what `cargo xtask reproduce` does without `--fresh`) compute nothing, change no
/// committed byte, and write nothing the commit lacks: its `results.csv`, the figures' CSV
/// and SVG are committed and current.
#[test]
fn a_resumed_run_rewrites_the_committed_results_and_their_csv_and_svg_byte_for_byte() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let committed = root.join("results/stack-residual");
    let results = std::env::temp_dir().join(format!("csa-resume-csv-{}", std::process::id()));
    let copy = results.join("stack-residual");
    let _ = std::fs::remove_dir_all(&results);
    let before = files_under(&committed);
    for (rel, bytes) in &before {
        let path = copy.join(rel);
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(path, bytes).unwrap();
    }
    let config = root.join("configs/stack-residual.toml");
    for command in ["run", "sweep"] {
        let mut args = vec![command, "--config", config.to_str().unwrap()];
        if command == "sweep" {
            args.push("--planned");
        }
        args.extend(["--results", results.to_str().unwrap()]);
        let out = csa(&args);
        assert!(out.status.success(), "stderr: {}", text(&out.stderr));
        let log = text(&out.stderr);
        let counts: Vec<&str> = log.lines().filter(|l| l.contains(" computed, ")).collect();
        assert!(!counts.is_empty(), "no unit counts in: {log}");
        for line in counts {
            assert!(
                line.contains(" 0 computed, "),
                "a resumed run computed units: {line}"
            );
        }
    }
    let after = files_under(&copy);
    for (rel, bytes) in &after {
        let name = rel.display();
        assert!(
            before.get(rel) == Some(bytes),
            "{name} is stale or not committed: regenerate with `csa run` / `csa sweep --planned` \
             on the committed seed files"
        );
    }
    assert_eq!(after.len(), before.len());
    for new in [
        "main/results.csv",
        "main/success.csv",
        "main/success.svg",
        "sweep-phase-pixel-gain/results.csv",
        "sweep-phase-pixel-gain/sweep.svg",
        "sweep-phase-pixel-gain/phase.csv",
        "sweep-phase-pixel-gain/phase.svg",
        "sweep-dynamics.actuator_gain-singles/sweep.csv",
    ] {
        assert!(after.contains_key(&PathBuf::from(new)), "{new} not written");
    }
    std::fs::remove_dir_all(&results).unwrap();
}

/// `csa export` writes ManiSkill's trajectory files, and `csa replay` reads them back and
/// reproduces each exported episode's success at the same step: StackCube's solver turns the
/// gripper (`pd_ee_delta_pose` rotations), which the file carries in ManiSkill's sign and the
/// replay reads in it.
#[test]
fn an_export_is_read_back_by_replay_with_its_own_successes() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let dir = std::env::temp_dir().join(format!("csa-export-cli-{}", std::process::id()));
    let config = root.join("configs/stack-residual.toml");
    let out = csa(&[
        "export",
        "--config",
        config.to_str().unwrap(),
        "--format",
        "maniskill-h5",
        "--seeds",
        "0..3",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "stderr: {}", text(&out.stderr));
    assert!(text(&out.stdout).contains("3 episodes of StackCube-v1"));
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("trajectory.json")).unwrap()).unwrap();
    assert_eq!(json["csa"]["protocol"], "stack-residual");
    assert!(
        json["csa"]["resolved_config"]
            .as_str()
            .unwrap()
            .contains("[shift")
    );
    let h5 = dir.join("trajectory.h5");
    let written = tasks::maniskill::read_trajectories(&h5).unwrap();
    let yaw = written
        .episodes
        .iter()
        .flat_map(|e| e.actions.iter().map(|a| a[5].abs()))
        .fold(0.0_f64, f64::max);
    // Measured: the solver's largest yaw entry is 0.96 to 1.00 on seeds 0..3.
    assert!(yaw > 0.5, "the export commands no rotation ({yaw})");
    assert_eq!(
        json["csa"]["pd_ee_delta_pose_rotation"]
            .as_str()
            .map(|s| s.starts_with("ManiSkill's sign")),
        Some(true)
    );
    let replayed = csa(&["replay", "--maniskill", h5.to_str().unwrap(), "--json"]);
    assert!(
        replayed.status.success(),
        "stderr: {}",
        text(&replayed.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&replayed.stdout).unwrap();
    let episodes = report["episodes"].as_array().unwrap();
    assert_eq!(episodes.len(), 3);
    for e in episodes {
        assert_eq!(e["success_there"], true, "{e}");
        assert_eq!(e["success_step_here"], e["success_step_there"], "{e}");
    }
    let bad = csa(&[
        "export",
        "--config",
        config.to_str().unwrap(),
        "--format",
        "parquet",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(!bad.status.success());
    assert!(
        text(&bad.stderr).contains("maniskill-h5"),
        "{}",
        text(&bad.stderr)
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
