//! The `csa` Python package's extension module, `csa._native`: the workspace's tasks,
//! shifts and CSA behind PyO3 (DESIGN §2: an edge crate, like the `csa` binary, over
//! `eval`, `tasks`, `csa-core` and `mujoco`). The Python side (`python/csa/`) wraps it in
//! gymnasium environments (`csa.envs`), a correction wrapper and `csa.evaluate`.
//!
//! - `env`: [`env::NativeEnv`], one deployment stepped with the GIL released, with
//!   observations, snapshots, the scripted expert and a deployed correction;
//! - `obs`: the observation layouts (`state`, `state_dict`) and actions from Python;
//! - `protocol`: protocol configs, one seed's fits and arms' corrections, the scripted
//!   solver as a callable, and `evaluate` with a Python callable as the controller;
//! - `errors`: every Rust error as a Python exception carrying its message.
//!
//! What it does not do: anything the Rust crates do not already do; the wheel links
//! Debian's `libmujoco.so.2.2.2` and reads the task scenes from the workspace checkout it
//! was built from (`tasks::assets_dir`).

mod env;
mod errors;
mod obs;
mod protocol;

use pyo3::prelude::*;

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("CsaError", py.get_type::<errors::CsaError>())?;
    m.add("MujocoError", py.get_type::<errors::MujocoError>())?;
    m.add("ConfigError", py.get_type::<errors::ConfigError>())?;
    m.add_class::<env::NativeEnv>()?;
    m.add_class::<env::Snapshot>()?;
    m.add_class::<protocol::PyProtocol>()?;
    m.add_class::<protocol::PyCorrection>()?;
    m.add_class::<protocol::PyFit>()?;
    m.add_class::<protocol::ScriptedSolver>()?;
    m.add_function(wrap_pyfunction!(env::rust_rollout, m)?)?;
    m.add_function(wrap_pyfunction!(env::rust_steps_per_second, m)?)?;
    m.add_function(wrap_pyfunction!(protocol::load_protocol, m)?)?;
    m.add_function(wrap_pyfunction!(protocol::fit, m)?)?;
    m.add_function(wrap_pyfunction!(protocol::evaluate, m)?)?;
    let tasks: Vec<&str> = tasks::registry().iter().map(|e| e.name).collect();
    m.add("TASKS", tasks)?;
    let modes: Vec<&str> = tasks::ControlMode::ALL.iter().map(|c| c.name()).collect();
    m.add("CONTROL_MODES", modes)?;
    m.add("OBS_MODES", vec!["state", "state_dict", "rgbd"])?;
    Ok(())
}
