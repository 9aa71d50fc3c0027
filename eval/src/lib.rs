//! Protocols: arms run in closed loop, seeds, bootstrap CIs, Go/No-Go, tables, figures and
//! results files, and the `csa` command line.
//!
//! The statistics and results modules are plain data and files; they know nothing of MuJoCo,
//! so the decision rules are tested on their own.

pub mod bc;
pub mod calibration;
pub mod ceiling;
pub mod conformance;
pub mod csv;
pub mod deploy;
pub mod docs;
mod error;
pub mod export;
pub mod figure;
pub mod perception;
pub mod phase;
pub mod protocol;
pub mod results;
pub mod rollout;
pub mod rules;
pub mod run;
pub mod solve;
pub mod stats;
pub mod summary;
pub mod sweep;

pub use error::{EvalError, error_chain};
/// How a binary that rendered ends once its work is written (see the function).
pub use mujoco::exit_without_teardown;
