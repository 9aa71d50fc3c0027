//! Exact reset: restore a snapshot, replay, and get the same bits.

mod common;

use common::{arm_model, drive, state_bits};
use mujoco::{Data, Snapshot};

fn run(data: &mut Data, from_step: usize, n: usize) -> Vec<Vec<u64>> {
    (from_step..from_step + n)
        .map(|k| {
            drive(data, k);
            data.step().expect("step");
            state_bits(data)
        })
        .collect()
}

#[test]
fn replay_after_restore_is_bit_identical_for_500_steps() {
    let model = arm_model();
    let mut data = Data::new(model).unwrap();
    // Start mid-trajectory, with contacts and a warm-started solver, not from rest.
    run(&mut data, 0, 200);
    let snapshot = Snapshot::capture(&data);
    let first = run(&mut data, 200, 500);
    assert_ne!(
        first[0], first[499],
        "the trajectory must move for the test to mean anything"
    );

    snapshot.restore(&mut data).unwrap();
    let second = run(&mut data, 200, 500);
    for (k, (a, b)) in first.iter().zip(&second).enumerate() {
        assert_eq!(a, b, "replay diverged at step {k}");
    }
}

#[test]
fn restore_into_a_fresh_data_replays_identically() {
    let model = arm_model();
    let mut data = Data::new(model.clone()).unwrap();
    run(&mut data, 0, 100);
    let snapshot = Snapshot::capture(&data);
    let first = run(&mut data, 100, 300);

    let mut other = Data::new(model).unwrap();
    snapshot.restore(&mut other).unwrap();
    assert_eq!(run(&mut other, 100, 300), first);
}

#[test]
fn forward_does_not_change_the_future() {
    let model = arm_model();
    let mut data = Data::new(model).unwrap();
    run(&mut data, 0, 100);
    let snapshot = Snapshot::capture(&data);
    let plain = run(&mut data, 100, 200);

    snapshot.restore(&mut data).unwrap();
    data.forward().unwrap();
    assert_eq!(
        run(&mut data, 100, 200),
        plain,
        "forward after restore perturbed the replay"
    );
}

#[test]
fn snapshot_of_another_model_is_refused() {
    let arm = arm_model();
    let probe = std::sync::Arc::new(
        mujoco::Model::from_xml_file(common::asset("depth_probe.xml")).unwrap(),
    );
    let snapshot = Snapshot::capture(&Data::new(arm).unwrap());
    let mut other = Data::new(probe).unwrap();
    let err = snapshot.restore(&mut other).unwrap_err();
    assert!(matches!(err, mujoco::MjError::SizeMismatch { .. }), "{err}");
}

#[test]
fn forward_leaves_qpos_untouched_even_an_unnormalized_quaternion() {
    // mj_forward normalizes free-joint quaternions in qpos in place; a normalized one can move
    // by an ulp, which made a restored task state diverge from its replay. Data::forward
    // must leave the state exactly as it was.
    let model = arm_model();
    let mut data = Data::new(model.clone()).unwrap();
    run(&mut data, 0, 50);
    let free = (0..model.njnt())
        .find(|&j| model.jnt_qposadr()[j] as usize + 7 <= model.nq() && j >= 9)
        .expect("the scene has free-jointed cubes after the 9 arm joints");
    let adr = model.jnt_qposadr()[free] as usize;
    data.qpos_mut()[adr + 3..adr + 7].copy_from_slice(&[2.0, 0.0, 0.0, 0.0]);
    let before = state_bits(&data);
    data.forward().unwrap();
    assert_eq!(state_bits(&data), before);
}
