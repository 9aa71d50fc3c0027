//! Manipulation tasks on MuJoCo: the Panda arm and table scenes in MJCF, controllers with
//! ManiSkill semantics, scripted solvers, the `Task` trait and its registry, and applying a
//! ShiftSpec to a running simulation.
//!
//! It does not fit operators (that is `csa-core`) or run protocols (that is `eval`).

mod error;

pub use error::TaskError;
