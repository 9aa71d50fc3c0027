//! Errors of the safe MuJoCo layer.

use std::path::PathBuf;

/// Everything that can go wrong when loading, simulating or rendering.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum MjError {
    /// The runtime library is not the version the bindings were generated from.
    #[error(
        "libmujoco reports version {library} but the bindings were built from the {header} \
         headers: install matching packages (`apt-get install libmujoco-dev libmujoco2.2.2`) \
         or point MUJOCO_INCLUDE_DIR / MUJOCO_LIB_DIR at one installation"
    )]
    VersionMismatch { library: i32, header: u32 },

    /// MuJoCo could not parse or compile an MJCF model.
    #[error("cannot load MJCF {file}: {message}")]
    Load { file: PathBuf, message: String },

    /// MuJoCo raised `mju_error` inside a call; the process lives on.
    #[error("mujoco error in {call}: {message}")]
    Mujoco { call: &'static str, message: String },

    /// The simulation became unstable (MuJoCo raised a warning counter, or the state is not
    /// finite). MuJoCo may already have reset the data.
    #[error("simulation diverged at t = {time:.4} s: {reason}")]
    Divergence { time: f64, reason: String },

    /// A `Data` that failed a step must be reset or restored before it is used again.
    #[error("this Data failed an earlier call ({reason}); reset it or restore a snapshot first")]
    Poisoned { reason: String },

    /// A named object does not exist in the model.
    #[error("model {model} has no {kind} named {name:?}")]
    UnknownName {
        kind: &'static str,
        name: String,
        model: String,
    },

    /// Two things that must have matching sizes do not.
    #[error("{what}: expected {expected}, got {actual}")]
    SizeMismatch {
        what: &'static str,
        expected: usize,
        actual: usize,
    },

    /// A string handed to MuJoCo contained a NUL byte.
    #[error("{what} contains a NUL byte")]
    NulByte { what: &'static str },

    /// Headless OpenGL could not be set up or used.
    #[error("rendering: {message}")]
    Render { message: String },

    /// A render request exceeds the offscreen buffer that MuJoCo allocates from the model.
    #[error(
        "render size {width}x{height} exceeds the model's offscreen buffer {offwidth}x{offheight}: \
         raise <visual><global offwidth=\"{width}\" offheight=\"{height}\"/></visual> in the MJCF"
    )]
    RenderTooLarge {
        width: usize,
        height: usize,
        offwidth: usize,
        offheight: usize,
    },
}

/// Shorthand used across this crate.
pub type Result<T, E = MjError> = std::result::Result<T, E>;
