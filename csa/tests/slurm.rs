//! The Slurm backend against a real one-node Slurm (`cargo xtask slurm-up`; `cargo xtask
//! test` starts one and sets `CSA_REQUIRE_SLURM=1`, so in CI a missing cluster fails this
//! test instead of skipping it).
//!
//! One test, so the steps share the cluster in order: a 2-cell × 2-seed sweep through
//! sbatch gives the bytes of the local run; a unit made to fail is named by `--wait` and by
//! `csa status`; the rerun resubmits that unit alone and ends with the local run's bytes;
//! a protocol run through sbatch writes the local run's `summary.json` and `results.csv`.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const CSA: &str = env!("CARGO_BIN_EXE_csa");

fn scratch() -> PathBuf {
    let dir = std::env::temp_dir().join(format!("csa-slurm-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Whether a Slurm controller answers; panics if one is required and does not.
fn cluster_is_up() -> bool {
    let up = Command::new("scontrol")
        .arg("ping")
        .output()
        .is_ok_and(|o| o.status.success() && String::from_utf8_lossy(&o.stdout).contains("UP"));
    if !up {
        let message = "no Slurm controller answers `scontrol ping`; start one with \
                       `cargo xtask slurm-up` (as root)";
        if std::env::var_os("CSA_REQUIRE_SLURM").is_some() {
            panic!("CSA_REQUIRE_SLURM is set but {message}");
        }
        eprintln!("\n*** SKIPPED the Slurm backend test: {message} ***\n");
    }
    up
}

/// The StackCube config with fewer probes and one probe episode: the same code paths, in
/// seconds per unit.
fn small_config(dir: &Path) -> PathBuf {
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/stack-residual.toml");
    let text = std::fs::read_to_string(shipped).unwrap();
    let mut small = text.clone();
    for (from, to) in [
        ("probe_episodes = 4", "probe_episodes = 1"),
        ("n_transition_probes = 256", "n_transition_probes = 48"),
        ("episodes_per_mix = 4", "episodes_per_mix = 1"),
    ] {
        assert!(small.contains(from), "{from}");
        small = small.replace(from, to);
    }
    let path = dir.join("small-stack.toml");
    std::fs::write(&path, small).unwrap();
    path
}

fn sweep(config: &Path, results: &Path, extra: &[&str]) -> Output {
    sweep_in(Path::new("."), config, results, extra)
}

/// `csa sweep` started in `cwd`, so relative config and results paths are relative to it.
fn sweep_in(cwd: &Path, config: &Path, results: &Path, extra: &[&str]) -> Output {
    let out = Command::new(CSA)
        .current_dir(cwd)
        .args(["sweep", "--config"])
        .arg(config)
        .args([
            "--set",
            "dynamics.actuator_gain=0.97,0.99",
            "--singles",
            "--seeds",
            "0..2",
            "--results",
        ])
        .arg(results)
        .args(extra)
        .output()
        .unwrap();
    eprintln!(
        "csa sweep {extra:?}: {}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

const SLURM_WAIT: [&str; 7] = [
    "--backend",
    "slurm",
    "--wait",
    "--wait-timeout",
    "900",
    "--poll-interval",
    "1",
];

fn sweep_dir(results: &Path) -> PathBuf {
    results.join("stack-residual/sweep-dynamics.actuator_gain-singles")
}

/// Every file a merge or a unit writes, relative to the sweep folder, with its bytes.
fn outputs(results: &Path) -> Vec<(String, Vec<u8>)> {
    let root = sweep_dir(results);
    // `results.csv` and the figure's CSV and SVG too (issue 36): from the seed files alone.
    let mut files = [
        "sweep.json",
        "sweep.md",
        "results.csv",
        "sweep.csv",
        "sweep.svg",
    ]
    .map(String::from)
    .to_vec();
    for cell in ["dynamics.actuator_gain=0.97", "dynamics.actuator_gain=0.99"] {
        for f in ["config.toml", "seeds/0.json", "seeds/1.json"] {
            files.push(format!("cells/{cell}/{f}"));
        }
    }
    files
        .into_iter()
        .map(|f| {
            let bytes = std::fs::read(root.join(&f)).unwrap_or_else(|e| panic!("{f}: {e}"));
            (f, bytes)
        })
        .collect()
}

fn status(run_dir: &Path) -> String {
    let out = Command::new(CSA)
        .arg("status")
        .arg(run_dir)
        .output()
        .unwrap();
    assert!(out.status.success());
    String::from_utf8(out.stdout).unwrap()
}

#[test]
fn a_sweep_on_slurm_matches_the_local_run_and_a_failed_unit_is_named_and_resubmitted_alone() {
    if !cluster_is_up() {
        return;
    }
    let dir = scratch();
    let config = small_config(&dir);

    let local = dir.join("local");
    assert!(sweep(&config, &local, &[]).status.success());
    let expected = outputs(&local);

    // Two units per array task: 4 units in 2 tasks.
    let on_slurm = dir.join("slurm");
    let out = sweep(
        &config,
        &on_slurm,
        &[&SLURM_WAIT[..], &["--units-per-task", "2"]].concat(),
    );
    assert!(out.status.success());
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("submitted array job"), "{stdout}");
    assert!(stdout.contains("(2 tasks)"), "{stdout}");
    assert_eq!(
        outputs(&on_slurm),
        expected,
        "Slurm run differs from the local run"
    );
    let logs = sweep_dir(&on_slurm).join("slurm/1/logs");
    let n_logs = std::fs::read_dir(&logs).unwrap().count();
    assert_eq!(n_logs, 3, "one log per array task and one for the merge");

    // One unit cannot write its seed file: a directory sits where it goes.
    let failing = dir.join("failing");
    let cell = sweep_dir(&failing).join("cells/dynamics.actuator_gain=0.99");
    let blocker = cell.join("seeds/1.json");
    std::fs::create_dir_all(&blocker).unwrap();
    std::fs::write(blocker.join("keep"), b"").unwrap();
    // Relative paths, as a user types them: the array tasks start elsewhere.
    let (rel_config, rel_results) = (Path::new("small-stack.toml"), Path::new("failing"));
    let out = sweep_in(&dir, rel_config, rel_results, &SLURM_WAIT);
    assert!(!out.status.success(), "--wait must fail when a task failed");
    let stderr = String::from_utf8_lossy(&out.stderr);
    for needle in [
        "array task",
        "FAILED",
        "cells/dynamics.actuator_gain=0.99 seed 1",
        "merge job",
        "unit_",
    ] {
        assert!(stderr.contains(needle), "{needle:?} not in:\n{stderr}");
    }
    let report = status(&sweep_dir(&failing));
    assert!(
        report.contains("4 units: 3 done, 0 queued or running, 1 failed, 0 missing"),
        "{report}"
    );
    assert!(
        report.contains("cells/dynamics.actuator_gain=0.99 seed 1: FAILED"),
        "{report}"
    );

    // The rerun carries only the failed unit and ends with the local run's bytes.
    std::fs::remove_dir_all(&blocker).unwrap();
    let out = sweep_in(&dir, rel_config, rel_results, &SLURM_WAIT);
    assert!(out.status.success());
    let second = sweep_dir(&failing).join("slurm/2/submission.json");
    let submission: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&second).unwrap()).unwrap();
    let units = submission["units"].as_array().unwrap();
    assert_eq!(units.len(), 1, "{units:?}");
    assert_eq!(units[0]["seed"], 1);
    assert_eq!(units[0]["dir"], "cells/dynamics.actuator_gain=0.99");
    assert_eq!(outputs(&failing), expected, "resumed Slurm run differs");
    assert!(status(&sweep_dir(&failing)).contains("4 units: 4 done"));
    assert!(
        !cell.join("failed/1.txt").exists(),
        "the failure record is cleared"
    );

    // Nothing left: a third run submits nothing and merges in place.
    let out = sweep_in(&dir, rel_config, rel_results, &SLURM_WAIT);
    assert!(out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("nothing submitted"));
    assert!(!sweep_dir(&failing).join("slurm/3").exists());

    // A protocol run's `results.csv` (every held-out episode), summary and figure files:
    // the Slurm run's bytes are the local run's.
    let run = |results: &Path, extra: &[&str]| {
        let out = Command::new(CSA)
            .args(["run", "--config"])
            .arg(&config)
            .args(["--n-seeds", "2", "--results"])
            .arg(results)
            .args(extra)
            .output()
            .unwrap();
        eprintln!(
            "csa run {extra:?}: {}\n{}",
            out.status,
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(out.status.success());
        let main = results.join("stack-residual/main");
        [
            "summary.json",
            "results.csv",
            "success.csv",
            "success.svg",
            "table.md",
        ]
        .map(|f| {
            (
                f,
                std::fs::read(main.join(f)).unwrap_or_else(|e| panic!("{f}: {e}")),
            )
        })
    };
    let local_run = run(&dir.join("run-local"), &[]);
    let csv = String::from_utf8(local_run[1].1.clone()).unwrap();
    assert!(
        csv.starts_with("protocol,seed,arm,mix,episode,start,success,steps\nstack-residual,100,"),
        "{csv}"
    );
    assert_eq!(
        run(&dir.join("run-slurm"), &SLURM_WAIT),
        local_run,
        "the Slurm run's outputs differ from the local run's"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
