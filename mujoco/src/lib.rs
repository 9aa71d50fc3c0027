//! A safe layer over MuJoCo 2.2.2: models, data, exact snapshots and headless rendering.
//!
//! - [`Model`] loads MJCF from a file or a string, looks up typed ids by name, and exposes the
//!   parameters that dynamics shifts edit (on an owned copy). It is `Sync`: share it in an
//!   `Arc` across threads.
//! - [`Data`] is one simulation state on a model. It is `Send`, not `Sync`. Its `step` and
//!   `forward` turn MuJoCo errors and divergence into [`MjError`]s; MuJoCo never ends the
//!   process.
//! - [`Snapshot`] captures the full physics state; restoring it costs a few copies of small
//!   vectors and replay after a restore is bit-identical.
//! - [`CameraProjection`]: a camera's pinhole geometry at its pose in a `Data`, shared by
//!   the projected-pixel perception of `tasks` and the RGB-D localization of `vision`.
//! - [`Renderer`] (feature `render`, on by default) renders a named camera headlessly through
//!   EGL to RGB, metric depth and per-pixel geom ids.
//!
//! This crate knows nothing of tasks, controllers or shifts; those live in `tasks`.

#![allow(
    unsafe_code,
    reason = "the safe layer over mujoco-sys: every unsafe block says which invariant makes it sound"
)]

mod camera;
mod data;
mod error;
mod ids;
mod model;
#[cfg(feature = "render")]
mod render;
mod runtime;
mod snapshot;

pub use camera::CameraProjection;
pub use data::{Contact, Data};
pub use error::{MjError, Result};
pub use ids::{ActuatorId, BodyId, CameraId, GeomId, JointId, SensorId, SiteId};
pub use model::{CameraIntrinsics, Model, SolverOptions};
#[cfg(feature = "render")]
pub use render::{
    Frame, MISSING_DEPTH, RenderOptions, Renderer, SENSOR_TESSELLATION, Tessellation,
};
pub use runtime::{exit_without_teardown, raise_error_for_test, version};
pub use snapshot::Snapshot;
