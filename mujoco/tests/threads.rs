//! One shared model, one data per thread: the same bits as running serially.

mod common;

use common::{arm_model, drive, state_bits};
use mujoco::Data;

fn trajectory(model: std::sync::Arc<mujoco::Model>, phase: usize) -> Vec<u64> {
    let mut data = Data::new(model).unwrap();
    let mut bits = Vec::new();
    for k in 0..300 {
        drive(&mut data, k + phase);
        data.step().unwrap();
        bits.extend(state_bits(&data));
    }
    bits
}

#[test]
fn threads_on_a_shared_model_match_serial_runs() {
    let model = arm_model();
    let phases = [0, 7, 13, 29];
    let serial: Vec<_> = phases
        .iter()
        .map(|&p| trajectory(model.clone(), p))
        .collect();
    let parallel: Vec<_> = std::thread::scope(|s| {
        let handles: Vec<_> = phases
            .iter()
            .map(|&p| {
                let m = model.clone();
                s.spawn(move || trajectory(m, p))
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    assert_eq!(serial, parallel);
    assert_ne!(
        serial[0], serial[1],
        "different inputs must give different trajectories"
    );
}

#[test]
fn data_moves_between_threads() {
    let model = arm_model();
    let mut data = Data::new(model.clone()).unwrap();
    data.step().unwrap();
    let data = std::thread::spawn(move || {
        data.step().unwrap();
        data
    })
    .join()
    .unwrap();
    assert!(data.time() > 0.0);
}
