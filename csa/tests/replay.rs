//! Runs the built `csa replay --maniskill`, the README's command, on ManiSkill's own recorded
//! demonstrations: the JSON report has one episode per recorded one, every episode that
//! succeeded there succeeds here on PushCube, and a file that is not a trajectory fails
//! naming it. (The replay's bounds are `tasks/tests/maniskill/replay.rs`'s.)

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
