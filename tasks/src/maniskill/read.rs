//! Reading ManiSkill's trajectory format: `trajectory.h5` (one group `traj_<i>` per
//! episode) and the `trajectory.json` beside it (the env id, each episode's seed and
//! control mode), as written by ManiSkill 3's `RecordEpisode` wrapper.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use hdf5_metno as hdf5;
use serde::Deserialize;

use crate::TaskError;
use crate::error::{TrajectoryFileError, TrajectoryProblem};

/// Width of an actor row of `env_states/actors/<name>`: position 3, quaternion (wxyz) 4,
/// linear velocity 3, angular velocity 3.
pub const ACTOR_ROW: usize = 13;
/// Width of a 9-DoF Panda's row of `env_states/articulations/<name>`: root pose 7, root
/// velocity 6, qpos 9, qvel 9.
pub const PANDA_ROW: usize = 31;

/// One actor's recorded state at one step (ManiSkill's 13-vector; world frame).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ActorState {
    pub pos: [f64; 3],
    /// wxyz.
    pub quat: [f64; 4],
    pub lin_vel: [f64; 3],
    pub ang_vel: [f64; 3],
}

/// The Panda's recorded state at one step (ManiSkill's 31-vector).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct RobotState {
    pub root_pos: [f64; 3],
    /// wxyz.
    pub root_quat: [f64; 4],
    pub root_lin_vel: [f64; 3],
    pub root_ang_vel: [f64; 3],
    /// 7 arm joints, then the two fingers.
    pub qpos: [f64; 9],
    pub qvel: [f64; 9],
}

/// One recorded episode.
#[derive(Debug, Clone, PartialEq)]
pub struct Episode {
    /// The HDF5 group, `traj_<i>`.
    pub group: String,
    /// `episode_id` in the JSON.
    pub id: usize,
    /// `episode_seed` in the JSON.
    pub seed: Option<u64>,
    /// `control_mode` in the JSON.
    pub control_mode: String,
    /// `(T, width)` actions, row by row.
    pub actions: Vec<Vec<f64>>,
    /// `(T)` rewards: the reward of the state each action led to (`env_states` row t + 1).
    pub rewards: Vec<f64>,
    /// `(T)` success flags, also of the state after each action.
    pub success: Vec<bool>,
    /// `(T + 1)` rows per actor, by actor name (the table is among them).
    pub actors: BTreeMap<String, Vec<ActorState>>,
    /// The articulation's name (`panda` or `panda_wristcam`).
    pub robot_name: String,
    /// `(T + 1)` robot rows.
    pub robot: Vec<RobotState>,
    /// `(T + 1, D)` flat state observations, when recorded.
    pub obs: Option<Vec<Vec<f64>>>,
}

impl Episode {
    /// Control steps (actions) in the episode.
    pub fn len(&self) -> usize {
        self.actions.len()
    }

    pub fn is_empty(&self) -> bool {
        self.actions.is_empty()
    }

    /// An actor's rows.
    pub fn actor(&self, name: &str) -> Option<&[ActorState]> {
        self.actors.get(name).map(Vec::as_slice)
    }

    /// The first step (1-based, after that many actions) whose recorded `success` is true.
    pub fn success_step(&self) -> Option<usize> {
        self.success.iter().position(|&s| s).map(|t| t + 1)
    }
}

/// A whole trajectory file.
#[derive(Debug, Clone, PartialEq)]
pub struct TrajectoryFile {
    /// The `.h5` file.
    pub path: PathBuf,
    /// `env_info.env_id` in the JSON, e.g. `PickCube-v1`.
    pub env_id: String,
    /// `env_info.env_kwargs.reward_mode`, when given.
    pub reward_mode: Option<String>,
    pub episodes: Vec<Episode>,
}

#[derive(Debug, Deserialize)]
struct JsonFile {
    env_info: JsonEnvInfo,
    episodes: Vec<JsonEpisode>,
}

#[derive(Debug, Deserialize)]
struct JsonEnvInfo {
    env_id: String,
    #[serde(default)]
    env_kwargs: JsonEnvKwargs,
}

#[derive(Debug, Default, Deserialize)]
struct JsonEnvKwargs {
    control_mode: Option<String>,
    reward_mode: Option<String>,
}

#[derive(Debug, Deserialize)]
struct JsonEpisode {
    episode_id: usize,
    episode_seed: Option<u64>,
    control_mode: Option<String>,
}

/// Where errors about one file are located.
#[derive(Debug, Clone)]
struct At<'a> {
    file: &'a Path,
    episode: Option<&'a str>,
}

impl At<'_> {
    fn err(&self, field: impl Into<String>, problem: TrajectoryProblem) -> TaskError {
        TaskError::from(TrajectoryFileError {
            file: self.file.to_path_buf(),
            episode: self.episode.map(str::to_string),
            field: field.into(),
            problem,
        })
    }
}

/// The JSON file ManiSkill writes beside `path` (same stem, `.json`).
pub fn json_path(path: &Path) -> PathBuf {
    path.with_extension("json")
}

/// Reads a ManiSkill trajectory file (`.h5`) and the `.json` beside it: every episode the
/// JSON lists, with its actions, rewards, success flags, recorded states and observations.
///
/// Errors name the file, the episode and the field: a file that is not HDF5, a missing
/// JSON, a missing `env_states` group or dataset, a dataset of the wrong shape.
pub fn read_trajectories(path: &Path) -> Result<TrajectoryFile, TaskError> {
    let at = At {
        file: path,
        episode: None,
    };
    let json_file = json_path(path);
    let json_at = At {
        file: &json_file,
        episode: None,
    };
    let text = std::fs::read_to_string(&json_file)
        .map_err(|e| json_at.err("", TrajectoryProblem::Io(e)))?;
    let json: JsonFile =
        serde_json::from_str(&text).map_err(|e| json_at.err("", TrajectoryProblem::BadJson(e)))?;
    if !path.is_file() {
        return Err(at.err(
            "",
            TrajectoryProblem::Io(std::io::Error::new(
                std::io::ErrorKind::NotFound,
                "no such file",
            )),
        ));
    }
    let h5 = hdf5::File::open(path).map_err(|e| at.err("", TrajectoryProblem::NotHdf5(e)))?;
    let default_mode = json.env_info.env_kwargs.control_mode.clone();
    let mut episodes = Vec::with_capacity(json.episodes.len());
    for meta in &json.episodes {
        let group_name = format!("traj_{}", meta.episode_id);
        let at = At {
            file: path,
            episode: Some(&group_name),
        };
        let control_mode = meta
            .control_mode
            .clone()
            .or_else(|| default_mode.clone())
            .ok_or_else(|| json_at.err("control_mode", TrajectoryProblem::Missing))?;
        episodes.push(read_episode(&h5, &at, meta, control_mode)?);
    }
    Ok(TrajectoryFile {
        path: path.to_path_buf(),
        env_id: json.env_info.env_id,
        reward_mode: json.env_info.env_kwargs.reward_mode,
        episodes,
    })
}

fn group(parent: &hdf5::Group, name: &str, at: &At, field: &str) -> Result<hdf5::Group, TaskError> {
    if !parent.link_exists(name) {
        return Err(at.err(field, TrajectoryProblem::Missing));
    }
    parent.group(name).map_err(|e| {
        at.err(
            field,
            TrajectoryProblem::Unreadable {
                expected: "a group",
                source: e,
            },
        )
    })
}

fn dataset(
    parent: &hdf5::Group,
    name: &str,
    at: &At,
    field: &str,
) -> Result<hdf5::Dataset, TaskError> {
    if !parent.link_exists(name) {
        return Err(at.err(field, TrajectoryProblem::Missing));
    }
    parent.dataset(name).map_err(|e| {
        at.err(
            field,
            TrajectoryProblem::Unreadable {
                expected: "a dataset",
                source: e,
            },
        )
    })
}

/// A 2-D float dataset as rows, checking its row count (`rows`, if given) and width
/// (`width`, if given).
fn matrix(
    parent: &hdf5::Group,
    name: &str,
    at: &At,
    field: &str,
    rows: Option<usize>,
    width: Option<usize>,
) -> Result<Vec<Vec<f64>>, TaskError> {
    let ds = dataset(parent, name, at, field)?;
    let shape = ds.shape();
    let fits = shape.len() == 2
        && rows.is_none_or(|r| shape[0] == r)
        && width.is_none_or(|w| shape[1] == w);
    if !fits {
        let dim = |d: Option<usize>, n: &str| d.map_or(n.to_string(), |v| v.to_string());
        return Err(at.err(
            field,
            TrajectoryProblem::Shape {
                expected: format!("({}, {})", dim(rows, "T"), dim(width, "D")),
                actual: shape,
            },
        ));
    }
    let flat: Vec<f64> = ds.read_raw::<f64>().map_err(|e| {
        at.err(
            field,
            TrajectoryProblem::Unreadable {
                expected: "floats",
                source: e,
            },
        )
    })?;
    Ok(flat.chunks(shape[1].max(1)).map(<[f64]>::to_vec).collect())
}

fn vector<T: hdf5::H5Type>(
    parent: &hdf5::Group,
    name: &str,
    at: &At,
    field: &str,
    len: usize,
    expected: &'static str,
) -> Result<Vec<T>, TaskError> {
    let ds = dataset(parent, name, at, field)?;
    let shape = ds.shape();
    if shape != [len] {
        return Err(at.err(
            field,
            TrajectoryProblem::Shape {
                expected: format!("({len})"),
                actual: shape,
            },
        ));
    }
    ds.read_raw::<T>().map_err(|e| {
        at.err(
            field,
            TrajectoryProblem::Unreadable {
                expected,
                source: e,
            },
        )
    })
}

fn actor_state(row: &[f64]) -> ActorState {
    ActorState {
        pos: [row[0], row[1], row[2]],
        quat: [row[3], row[4], row[5], row[6]],
        lin_vel: [row[7], row[8], row[9]],
        ang_vel: [row[10], row[11], row[12]],
    }
}

fn robot_state(row: &[f64]) -> RobotState {
    RobotState {
        root_pos: [row[0], row[1], row[2]],
        root_quat: [row[3], row[4], row[5], row[6]],
        root_lin_vel: [row[7], row[8], row[9]],
        root_ang_vel: [row[10], row[11], row[12]],
        qpos: std::array::from_fn(|i| row[13 + i]),
        qvel: std::array::from_fn(|i| row[22 + i]),
    }
}

fn read_episode(
    h5: &hdf5::File,
    at: &At,
    meta: &JsonEpisode,
    control_mode: String,
) -> Result<Episode, TaskError> {
    let group_name = at.episode.unwrap_or_default();
    let traj = group(h5, group_name, at, "")?;
    let actions = matrix(&traj, "actions", at, "actions", None, None)?;
    let steps = actions.len();
    let rewards = vector::<f64>(&traj, "rewards", at, "rewards", steps, "floats")?;
    let success = vector::<bool>(&traj, "success", at, "success", steps, "booleans")?;
    let states = group(&traj, "env_states", at, "env_states")?;
    let actors_group = group(&states, "actors", at, "env_states/actors")?;
    let names = actors_group.member_names().map_err(|e| {
        at.err(
            "env_states/actors",
            TrajectoryProblem::Unreadable {
                expected: "a group",
                source: e,
            },
        )
    })?;
    let mut actors = BTreeMap::new();
    for name in names {
        let field = format!("env_states/actors/{name}");
        let rows = matrix(
            &actors_group,
            &name,
            at,
            &field,
            Some(steps + 1),
            Some(ACTOR_ROW),
        )?;
        actors.insert(name, rows.iter().map(|r| actor_state(r)).collect());
    }
    let arts = group(&states, "articulations", at, "env_states/articulations")?;
    let art_names = arts.member_names().map_err(|e| {
        at.err(
            "env_states/articulations",
            TrajectoryProblem::Unreadable {
                expected: "a group",
                source: e,
            },
        )
    })?;
    let [robot_name] = art_names.as_slice() else {
        return Err(at.err(
            "env_states/articulations",
            TrajectoryProblem::Shape {
                expected: "exactly one articulation (the Panda)".to_string(),
                actual: vec![art_names.len()],
            },
        ));
    };
    let field = format!("env_states/articulations/{robot_name}");
    let robot = matrix(
        &arts,
        robot_name,
        at,
        &field,
        Some(steps + 1),
        Some(PANDA_ROW),
    )?
    .iter()
    .map(|r| robot_state(r))
    .collect();
    let obs = if traj.link_exists("obs") {
        Some(matrix(&traj, "obs", at, "obs", Some(steps + 1), None)?)
    } else {
        None
    };
    Ok(Episode {
        group: group_name.to_string(),
        id: meta.episode_id,
        seed: meta.episode_seed,
        control_mode,
        actions,
        rewards,
        success,
        actors,
        robot_name: robot_name.clone(),
        robot,
        obs,
    })
}
