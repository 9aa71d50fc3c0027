//! Runs the built `csa replay --maniskill`, the README's command, on ManiSkill's own recorded
//! demonstrations: the JSON report has one episode per recorded one, every episode that
//! succeeded there succeeds here on PushCube, the committed reports that `docs/SIM_TO_SIM.md`
//! reads are what a replay writes now, and a file that is not a trajectory fails naming it.
//! (The replay's bounds are `tasks/tests/maniskill/replay.rs`'s.)

use std::path::PathBuf;
use std::process::Command;

fn demos(task: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/reference/maniskill_demos")
        .join(task)
        .join("trajectory.h5")
}

#[test]
fn replay_json_reports_every_recorded_episode_and_keeps_their_successes() {
    let out = Command::new(env!("CARGO_BIN_EXE_csa"))
        .args(["replay", "--maniskill"])
        .arg(demos("PushCube-v1"))
        .arg("--json")
        .output()
        .expect("the csa binary runs");
    assert!(
        out.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).expect("stdout is JSON");
    assert_eq!(report["task"], "PushCube-v1");
    let episodes = report["episodes"].as_array().expect("episodes");
    // The reference folder's README: seeds 0-4, 5 successes of 5.
    assert_eq!(episodes.len(), 5);
    for e in episodes {
        assert_eq!(e["success_there"], true, "{e}");
        assert_eq!(e["success_here"], true, "{e}");
    }
}

#[test]
fn replaying_a_file_that_is_not_a_trajectory_fails_naming_it() {
    let out = Command::new(env!("CARGO_BIN_EXE_csa"))
        .args(["replay", "--maniskill", "Cargo.toml"])
        .output()
        .expect("the csa binary runs");
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("Cargo"), "{stderr}");
}

/// `results/maniskill-replay/<task>.json` (which `cargo xtask reproduce` writes and the
/// sim-to-sim document reads) is, byte for byte, what `csa replay --out` writes now from the
/// same relative path, at two threads as at one.
#[test]
fn the_committed_replay_reports_are_what_a_replay_writes_now() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let dir = std::env::temp_dir().join(format!("csa-replay-reports-{}", std::process::id()));
    for (task, threads) in [
        ("PickCube-v1", "1"),
        ("StackCube-v1", "2"),
        ("PushCube-v1", "2"),
        ("PegInsertionSide-v1", "2"),
    ] {
        let written = dir.join(format!("{task}.json"));
        let out = Command::new(env!("CARGO_BIN_EXE_csa"))
            .current_dir(&root)
            .args(["replay", "--maniskill"])
            .arg(format!(
                "../shared/reference/maniskill_demos/{task}/trajectory.h5"
            ))
            .arg("--out")
            .arg(&written)
            .args(["--threads", threads])
            .output()
            .expect("the csa binary runs");
        assert!(
            out.status.success(),
            "stderr: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let committed = root.join(format!("results/maniskill-replay/{task}.json"));
        assert!(
            std::fs::read(&written).unwrap() == std::fs::read(&committed).unwrap_or_default(),
            "{} is stale: run `cargo xtask reproduce` (or `csa replay --maniskill ... --out` it)",
            committed.display()
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
