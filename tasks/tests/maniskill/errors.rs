//! Bad ManiSkill trajectory files give typed errors that name the file, the episode and the
//! field, never a panic: a file that is not HDF5, an episode of another task, actions of
//! the wrong width for the controller, a missing `env_states` group.
//!
//! The broken files are written here (with the same HDF5 crate) from PickCube's first
//! reference episode.

use std::path::{Path, PathBuf};

use super::demo;

use hdf5_metno as hdf5;
use tasks::TaskError;
use tasks::TrajectoryProblem;
use tasks::maniskill::{Episode, read_trajectories, replay};

/// A fresh folder for one test's files.
fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("csa-maniskill-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn write_json(h5: &Path, env_id: &str) {
    let json = serde_json::json!({
        "env_info": {
            "env_id": env_id,
            "env_kwargs": {"control_mode": "pd_joint_pos", "reward_mode": "normalized_dense"},
        },
        "episodes": [{"episode_id": 0, "episode_seed": 0, "control_mode": "pd_joint_pos"}],
    });
    std::fs::write(h5.with_extension("json"), json.to_string()).unwrap();
}

/// Writes `episode` as `traj_0` of a new file, keeping `action_columns` columns of its
/// actions and, if `env_states`, its recorded states.
fn write_episode(h5: &Path, episode: &Episode, action_columns: usize, env_states: bool) {
    let file = hdf5::File::create(h5).unwrap();
    let traj = file.create_group("traj_0").unwrap();
    let rows = |m: &[Vec<f64>], cols: usize| -> Vec<f32> {
        m.iter()
            .flat_map(|r| r[..cols].iter().map(|&v| v as f32))
            .collect()
    };
    let t = episode.len();
    let actions = traj
        .new_dataset::<f32>()
        .shape((t, action_columns))
        .create("actions")
        .unwrap();
    actions
        .write_raw(&rows(&episode.actions, action_columns))
        .unwrap();
    let rewards: Vec<f32> = episode.rewards.iter().map(|&r| r as f32).collect();
    traj.new_dataset::<f32>()
        .shape(t)
        .create("rewards")
        .unwrap()
        .write_raw(&rewards)
        .unwrap();
    traj.new_dataset::<bool>()
        .shape(t)
        .create("success")
        .unwrap()
        .write_raw(&episode.success)
        .unwrap();
    if !env_states {
        return;
    }
    let states = traj.create_group("env_states").unwrap();
    let actors = states.create_group("actors").unwrap();
    for (name, rows) in &episode.actors {
        let flat: Vec<f32> = rows
            .iter()
            .flat_map(|a| {
                a.pos
                    .iter()
                    .chain(&a.quat)
                    .chain(&a.lin_vel)
                    .chain(&a.ang_vel)
                    .map(|&v| v as f32)
                    .collect::<Vec<_>>()
            })
            .collect();
        actors
            .new_dataset::<f32>()
            .shape((rows.len(), 13))
            .create(name.as_str())
            .unwrap()
            .write_raw(&flat)
            .unwrap();
    }
    let arts = states.create_group("articulations").unwrap();
    let flat: Vec<f32> = episode
        .robot
        .iter()
        .flat_map(|r| {
            r.root_pos
                .iter()
                .chain(&r.root_quat)
                .chain(&r.root_lin_vel)
                .chain(&r.root_ang_vel)
                .chain(&r.qpos)
                .chain(&r.qvel)
                .map(|&v| v as f32)
                .collect::<Vec<_>>()
        })
        .collect();
    arts.new_dataset::<f32>()
        .shape((episode.robot.len(), 31))
        .create(episode.robot_name.as_str())
        .unwrap()
        .write_raw(&flat)
        .unwrap();
}

fn pick_episode() -> Episode {
    read_trajectories(&demo("PickCube-v1")).unwrap().episodes[0].clone()
}

/// The error's file, episode and field, and its message.
fn located(err: &TaskError) -> (&Path, Option<&str>, &str, String) {
    match err {
        TaskError::Trajectory(e) => (&e.file, e.episode.as_deref(), &e.field, err.to_string()),
        other => panic!("expected a trajectory error, got {other:?}"),
    }
}

fn problem(err: &TaskError) -> &TrajectoryProblem {
    match err {
        TaskError::Trajectory(e) => &e.problem,
        other => panic!("expected a trajectory error, got {other:?}"),
    }
}

#[test]
fn a_file_that_is_not_hdf5_is_an_error_naming_the_file() {
    let dir = scratch("not-hdf5");
    let h5 = dir.join("trajectory.h5");
    std::fs::write(&h5, b"this is not an HDF5 file\n").unwrap();
    write_json(&h5, "PickCube-v1");
    let err = read_trajectories(&h5).unwrap_err();
    let (file, episode, _, message) = located(&err);
    assert_eq!(file, h5);
    assert_eq!(episode, None);
    assert!(matches!(problem(&err), TrajectoryProblem::NotHdf5(_)));
    assert!(
        std::error::Error::source(&err).is_some(),
        "the HDF5 error is kept as the source"
    );
    assert!(message.contains("trajectory.h5") && message.contains("not a readable HDF5 file"));
}

#[test]
fn a_missing_json_is_an_error_naming_it() {
    let dir = scratch("no-json");
    let h5 = dir.join("trajectory.h5");
    std::fs::write(&h5, b"x").unwrap();
    let err = read_trajectories(&h5).unwrap_err();
    let (file, _, _, _) = located(&err);
    assert_eq!(file, h5.with_extension("json"));
}

#[test]
fn an_episode_of_another_task_is_an_error_naming_the_episode_and_its_actors() {
    let dir = scratch("other-task");
    let h5 = dir.join("trajectory.h5");
    write_episode(&h5, &pick_episode(), 8, true);
    write_json(&h5, "StackCube-v1");
    let file = read_trajectories(&h5).unwrap();
    let err = replay(&file, 1).unwrap_err();
    let (path, episode, field, message) = located(&err);
    assert_eq!(path, h5);
    assert_eq!(episode, Some("traj_0"));
    assert_eq!(field, "env_states/actors");
    assert!(
        message.contains("StackCube-v1") && message.contains("cubeA"),
        "{message}"
    );
}

#[test]
fn actions_of_the_wrong_width_are_an_error_naming_the_controller() {
    let dir = scratch("width");
    let h5 = dir.join("trajectory.h5");
    write_episode(&h5, &pick_episode(), 7, true);
    write_json(&h5, "PickCube-v1");
    let file = read_trajectories(&h5).unwrap();
    let err = replay(&file, 1).unwrap_err();
    let (_, episode, field, message) = located(&err);
    assert_eq!((episode, field), (Some("traj_0"), "actions"));
    assert!(matches!(
        problem(&err),
        TrajectoryProblem::ActionWidth {
            expected: 8,
            actual: 7,
            ..
        }
    ));
    assert!(message.contains("pd_joint_pos"), "{message}");
}

#[test]
fn a_missing_env_states_group_is_an_error_naming_it() {
    let dir = scratch("no-states");
    let h5 = dir.join("trajectory.h5");
    write_episode(&h5, &pick_episode(), 8, false);
    write_json(&h5, "PickCube-v1");
    let err = read_trajectories(&h5).unwrap_err();
    let (path, episode, field, message) = located(&err);
    assert_eq!(path, h5);
    assert_eq!((episode, field), (Some("traj_0"), "env_states"));
    assert!(message.contains("is missing"), "{message}");
}

#[test]
fn an_unknown_task_is_an_error_naming_the_json_field() {
    let dir = scratch("unknown-task");
    let h5 = dir.join("trajectory.h5");
    write_episode(&h5, &pick_episode(), 8, true);
    write_json(&h5, "OpenCabinetDrawer-v1");
    let file = read_trajectories(&h5).unwrap();
    let err = replay(&file, 1).unwrap_err();
    let (path, _, field, _) = located(&err);
    assert_eq!(path, h5.with_extension("json"));
    assert_eq!(field, "env_info.env_id");
}
