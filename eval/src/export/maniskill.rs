//! ManiSkill 3's trajectory format, written: `trajectory.h5` with one group `traj_<i>` per
//! episode and `trajectory.json` beside it, as its `RecordEpisode` wrapper lays them out
//! (and `tasks::maniskill::read_trajectories` reads them).
//!
//! Per episode (T actions): `actions` (T, A) float32; `terminated`, `truncated`, `success`
//! (T) bool; `rewards` (T) float32 (ManiSkill 3.0.1's `normalized_dense` on the state each
//! action led to, `tasks::reward`); `env_states/actors/<name>` (T + 1, 13) float32 (position,
//! wxyz quaternion, linear and angular velocity, world frame) and
//! `env_states/articulations/<robot>` (T + 1, 31) float32 (root pose and velocity, 9 joint
//! positions, 9 joint velocities); for PegInsertionSide also `obs` (T + 1, 43) float32, its
//! `state` observation, where ManiSkill keeps the episode's sizes. The JSON has `env_info` (env id, control mode, reward
//! mode, max episode steps), one `episodes` entry per group (id, seed, control mode,
//! elapsed steps, success) and our `csa` entry.
//!
//! Both files are written under temporary names in the output folder and renamed at the
//! end, so a failed export leaves neither half written.

use std::path::{Path, PathBuf};

use hdf5_metno as hdf5;
use tasks::maniskill::{ActorState, RobotState};

use super::Recorded;
use crate::EvalError;

/// The files an export writes into its folder.
pub const H5_FILE: &str = "trajectory.h5";
pub const JSON_FILE: &str = "trajectory.json";

fn h5_error(path: &Path) -> impl Fn(hdf5::Error) -> EvalError + '_ {
    move |e| EvalError::Encode {
        path: path.to_path_buf(),
        what: "HDF5",
        source: Box::new(e),
    }
}

fn actor_row(a: &ActorState) -> Vec<f32> {
    [&a.pos[..], &a.quat, &a.lin_vel, &a.ang_vel]
        .concat()
        .iter()
        .map(|&v| v as f32)
        .collect()
}

fn robot_row(r: &RobotState) -> Vec<f32> {
    [
        &r.root_pos[..],
        &r.root_quat,
        &r.root_lin_vel,
        &r.root_ang_vel,
        &r.qpos,
        &r.qvel,
    ]
    .concat()
    .iter()
    .map(|&v| v as f32)
    .collect()
}

/// A 2-D float32 dataset from rows of one width.
fn matrix(group: &hdf5::Group, name: &str, rows: &[Vec<f32>], width: usize) -> hdf5::Result<()> {
    let flat: Vec<f32> = rows.concat();
    let ds = group
        .new_dataset::<f32>()
        .shape((rows.len(), width))
        .create(name)?;
    ds.write_raw(&flat[..])
}

fn vector<T: hdf5::H5Type>(group: &hdf5::Group, name: &str, values: &[T]) -> hdf5::Result<()> {
    let ds = group.new_dataset::<T>().shape(values.len()).create(name)?;
    ds.write_raw(values)
}

fn write_h5(recorded: &Recorded, path: &Path) -> hdf5::Result<()> {
    let file = hdf5::File::create(path)?;
    for e in &recorded.file.episodes {
        let traj = file.create_group(&e.group)?;
        let width = e.actions.first().map_or(0, Vec::len);
        let actions: Vec<Vec<f32>> = e
            .actions
            .iter()
            .map(|a| a.iter().map(|&v| v as f32).collect())
            .collect();
        matrix(&traj, "actions", &actions, width)?;
        let steps = e.actions.len();
        // ManiSkill ends an episode at its first success (terminated); an episode that ran
        // out of steps is truncated at its last.
        let succeeded = e.success.last().copied().unwrap_or(false);
        let truncated: Vec<bool> = (0..steps).map(|t| t + 1 == steps && !succeeded).collect();
        vector(&traj, "terminated", &e.success)?;
        vector(&traj, "truncated", &truncated)?;
        vector(&traj, "success", &e.success)?;
        let rewards: Vec<f32> = e.rewards.iter().map(|&r| r as f32).collect();
        vector(&traj, "rewards", &rewards)?;
        let states = traj.create_group("env_states")?;
        let actors = states.create_group("actors")?;
        for (name, rows) in &e.actors {
            let rows: Vec<Vec<f32>> = rows.iter().map(actor_row).collect();
            matrix(&actors, name, &rows, tasks::maniskill::ACTOR_ROW)?;
        }
        if let Some(obs) = &e.obs {
            let rows: Vec<Vec<f32>> = obs
                .iter()
                .map(|r| r.iter().map(|&v| v as f32).collect())
                .collect();
            matrix(&traj, "obs", &rows, rows.first().map_or(0, Vec::len))?;
        }
        let arts = states.create_group("articulations")?;
        let rows: Vec<Vec<f32>> = e.robot.iter().map(robot_row).collect();
        matrix(&arts, &e.robot_name, &rows, tasks::maniskill::PANDA_ROW)?;
    }
    file.close()
}

fn json(recorded: &Recorded) -> serde_json::Value {
    let file = &recorded.file;
    let control_mode = file.episodes.first().map(|e| e.control_mode.clone());
    let episodes: Vec<serde_json::Value> = file
        .episodes
        .iter()
        .map(|e| {
            serde_json::json!({
                "episode_id": e.id,
                "episode_seed": e.seed,
                "reset_kwargs": {"seed": e.seed},
                "control_mode": e.control_mode,
                "elapsed_steps": e.len(),
                "info": {"success": e.success.last().copied().unwrap_or(false)},
            })
        })
        .collect();
    serde_json::json!({
        "env_info": {
            "env_id": file.env_id,
            "env_kwargs": {
                "obs_mode": if file.episodes.iter().any(|e| e.obs.is_some()) { "state" } else { "none" },
                "control_mode": control_mode,
                "reward_mode": file.reward_mode,
            },
            "max_episode_steps": recorded.max_episode_steps,
        },
        "episodes": episodes,
        "csa": recorded.metadata,
    })
}

/// Writes `trajectory.h5` and `trajectory.json` into `dir` (created if missing); returns
/// the `.h5` path.
pub fn write(recorded: &Recorded, dir: &Path) -> Result<PathBuf, EvalError> {
    std::fs::create_dir_all(dir).map_err(EvalError::io(dir))?;
    let h5 = dir.join(H5_FILE);
    let tmp = dir.join(format!(".{H5_FILE}.{}.tmp", std::process::id()));
    if let Err(e) = write_h5(recorded, &tmp) {
        let _ = std::fs::remove_file(&tmp);
        return Err(h5_error(&h5)(e));
    }
    let text = serde_json::to_string_pretty(&json(recorded))
        .map_err(EvalError::encode(dir.join(JSON_FILE), "trajectory JSON"))?;
    if let Err(e) =
        crate::results::write_atomic(&dir.join(JSON_FILE), format!("{text}\n").as_bytes())
    {
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    std::fs::rename(&tmp, &h5).map_err(EvalError::io(&h5))?;
    Ok(h5)
}
