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
}
