//! Shared helpers for the safe layer's integration tests.

#![allow(dead_code, reason = "each test target uses a different subset")]

use std::path::PathBuf;
use std::sync::Arc;

use mujoco::{Data, Model};

pub fn asset(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("assets")
        .join(name)
}

pub fn arm_model() -> Arc<Model> {
    Arc::new(Model::from_xml_file(asset("arm_two_cubes.xml")).expect("test scene loads"))
}

/// A deterministic, state-dependent control so that trajectories exercise contacts and the
/// actuators rather than sitting still.
pub fn drive(data: &mut Data, step: usize) {
    let t = step as f64 * 0.01;
    let nu = data.ctrl().len();
    for (i, c) in data.ctrl_mut().iter_mut().enumerate().take(nu) {
        *c = 0.4 * (t * (1.0 + i as f64 * 0.3)).sin();
    }
    data.ctrl_mut()[3] = -1.5 + 0.3 * t.sin();
}

/// qpos and qvel as raw bits, for exact comparison.
pub fn state_bits(data: &Data) -> Vec<u64> {
    data.qpos()
        .iter()
        .chain(data.qvel())
        .map(|x| x.to_bits())
        .collect()
}
