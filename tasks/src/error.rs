//! Errors of this crate.

use std::path::PathBuf;

/// Everything that can go wrong in this crate.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TaskError {
    /// MuJoCo failed (loading, stepping, divergence); the simulation must be reset.
    #[error(transparent)]
    Mujoco(#[from] mujoco::MjError),

    /// No registered task has this name.
    #[error("no task named {name:?}; registered: {known}")]
    UnknownTask { name: String, known: String },

    /// A robot uid that no [`crate::RobotVariant`] has.
    #[error("no robot named {name:?}; known: {known}")]
    UnknownRobot { name: String, known: String },

    /// A control-mode name that the controllers do not know.
    #[error(
        "no control mode named {name:?}; known: pd_joint_delta_pos, pd_joint_pos, pd_ee_delta_pose"
    )]
    UnknownControlMode { name: String },

    /// An action with the wrong number of entries for the active control mode.
    #[error("action for {mode} must have {expected} entries, got {actual}")]
    ActionLength {
        mode: &'static str,
        expected: usize,
        actual: usize,
    },

    /// An action entry that is NaN or infinite.
    #[error("action entry {index} is not finite ({value})")]
    NonFiniteAction { index: usize, value: f64 },

    /// The scene does not have the structure a task or the robot needs.
    #[error("scene {file}: {reason}")]
    BadScene { file: PathBuf, reason: String },

    /// A solver emits actions for another control mode than the environment's.
    #[error("solver emits {solver} actions but the environment runs {env}")]
    ModeMismatch {
        solver: &'static str,
        env: &'static str,
    },

    /// A deployment snapshot whose in-flight queue does not fit the deployment it is
    /// restored into.
    #[error(
        "a snapshot with {found} commands in flight restored into a deployment with delay {delay}"
    )]
    InFlightMismatch { found: usize, delay: usize },

    /// `step` was called before the first `reset`.
    #[error("step called before reset")]
    NotReset,

    /// A ShiftSpec field this deployment cannot carry (say, a TCP frame under joint control).
    #[error("shift field {field}: {reason}")]
    UnsupportedShift { field: String, reason: String },

    /// A ManiSkill trajectory file that cannot be read or does not fit the task or the
    /// controller (boxed: it is large, and every other result carries this type).
    #[error(transparent)]
    Trajectory(Box<TrajectoryFileError>),
}

/// A ManiSkill trajectory file (`trajectory.h5` and its `trajectory.json`) that cannot be
/// read, or does not fit the task or the controller: names the file, the episode (its HDF5
/// group, `traj_<i>`) and the field, then the problem. Its source is the problem's own (the
/// HDF5, JSON or IO error), so that a printed chain says each thing once.
#[derive(Debug)]
pub struct TrajectoryFileError {
    pub file: PathBuf,
    /// The episode's HDF5 group, when the problem is in one.
    pub episode: Option<String>,
    /// The dataset or group inside the episode (`env_states/actors/cube`), or the JSON key;
    /// empty when the whole file is the problem.
    pub field: String,
    pub problem: TrajectoryProblem,
}

impl std::fmt::Display for TrajectoryFileError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}{}{}: {}",
            self.file.display(),
            episode_label(&self.episode),
            field_label(&self.field),
            self.problem
        )
    }
}

impl std::error::Error for TrajectoryFileError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        std::error::Error::source(&self.problem)
    }
}

impl From<TrajectoryFileError> for TaskError {
    fn from(e: TrajectoryFileError) -> TaskError {
        TaskError::Trajectory(Box::new(e))
    }
}

fn field_label(field: &str) -> String {
    if field.is_empty() {
        String::new()
    } else {
        format!(", field `{field}`")
    }
}

fn episode_label(episode: &Option<String>) -> String {
    episode
        .as_ref()
        .map(|e| format!(", episode {e}"))
        .unwrap_or_default()
}

/// What is wrong with one field of a ManiSkill trajectory file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TrajectoryProblem {
    /// The file does not open as HDF5 (or its JSON as JSON).
    #[error("not a readable HDF5 file")]
    NotHdf5(#[source] hdf5_metno::Error),
    /// The companion JSON file is missing or is not ManiSkill's format.
    #[error("not ManiSkill's trajectory JSON")]
    BadJson(#[source] serde_json::Error),
    /// A file that cannot be read at all.
    #[error("cannot be read")]
    Io(#[source] std::io::Error),
    /// The group or dataset is not there.
    #[error("is missing")]
    Missing,
    /// A dataset that HDF5 cannot read as the expected type.
    #[error("cannot be read as {expected}")]
    Unreadable {
        expected: &'static str,
        #[source]
        source: hdf5_metno::Error,
    },
    /// A dataset of the wrong shape.
    #[error("has shape {actual:?}, expected {expected}")]
    Shape {
        expected: String,
        actual: Vec<usize>,
    },
    /// The episode belongs to another task than the file's (or the one asked for).
    #[error("belongs to another task: found {found}, but {task} has {expected}")]
    OtherTask {
        task: String,
        expected: String,
        found: String,
    },
    /// Actions of another width than the controller takes.
    #[error("has {actual} entries per action, but {mode} takes {expected}")]
    ActionWidth {
        mode: &'static str,
        expected: usize,
        actual: usize,
    },
    /// A recorded number that is NaN or infinite.
    #[error("entry ({row}, {column}) is not finite ({value})")]
    NonFinite {
        row: usize,
        column: usize,
        value: f64,
    },
    /// Two recorded values that should agree and do not.
    #[error("is {found}, expected {expected}")]
    Mismatch { expected: String, found: String },
    /// A value that no task or controller here has (a control mode, a task name).
    #[error("{value:?} is not supported here; supported: {supported}")]
    Unsupported { value: String, supported: String },
}
