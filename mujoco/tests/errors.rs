//! MuJoCo errors become `Err`s with MuJoCo's text, and the process lives on.

mod common;

use std::sync::Arc;

use common::arm_model;
use mujoco::{Data, MjError, Model};

#[test]
fn bad_mjcf_string_returns_mujocos_message() {
    let err = Model::from_xml_str("<mujoco><worldbody><geom type='box'/></worldbody></mujoco>")
        .unwrap_err();
    let MjError::Load { file, message } = &err else {
        panic!("expected a load error, got {err}")
    };
    assert_eq!(file.to_str(), Some("<string>"));
    // MuJoCo's compiler complains that the box has no size.
    assert!(
        message.to_lowercase().contains("size"),
        "message was {message:?}"
    );
}

#[test]
fn malformed_xml_returns_the_parser_message() {
    let err = Model::from_xml_str("<mujoco><worldbody>").unwrap_err();
    assert!(matches!(err, MjError::Load { .. }), "{err}");
    assert!(err.to_string().contains("XML"), "{err}");
}

#[test]
fn missing_file_names_the_file() {
    let err = Model::from_xml_file("/nonexistent/scene.xml").unwrap_err();
    let text = err.to_string();
    assert!(text.contains("/nonexistent/scene.xml"), "{text}");
}

#[test]
fn unknown_attribute_names_the_attribute() {
    let err = Model::from_xml_str(
        "<mujoco><worldbody><geom size='1' colour='red'/></worldbody></mujoco>",
    )
    .unwrap_err();
    assert!(err.to_string().contains("colour"), "{err}");
}

#[test]
fn clean_model_reports_no_compiler_warning() {
    // 2.2.2 writes compiler warnings into the same buffer as errors; a clean model must not
    // have its empty buffer mistaken for a warning (or an error).
    let model =
        Model::from_xml_str("<mujoco><worldbody><geom size='1'/></worldbody></mujoco>").unwrap();
    assert_eq!(model.compile_warning(), None);
}

#[test]
fn unknown_names_are_errors_that_name_them() {
    let model = arm_model();
    let err = model.body_id("no_such_body").unwrap_err();
    assert!(
        err.to_string().contains("no_such_body") && err.to_string().contains("body"),
        "{err}"
    );
    assert!(model.geom_id("cubeA").is_ok());
    assert!(model.site_id("tcp").is_ok());
    assert!(model.camera_id("base_camera").is_ok());
    assert!(model.actuator_id("a1").is_ok());
    assert!(model.joint_id("j1").is_ok());
}

#[test]
fn raised_mju_error_becomes_an_err_and_the_model_still_simulates() {
    let model = arm_model();
    let mut data = Data::new(model.clone()).unwrap();
    let err = mujoco::raise_error_for_test("deliberate failure 42");
    assert!(err.to_string().contains("deliberate failure 42"), "{err}");
    for _ in 0..10 {
        data.step().unwrap();
    }
    assert!(data.time() > 0.0);
}

/// A real error path inside `mj_step`: a model whose scratch stack is far too small for its
/// constraints makes MuJoCo call `mju_error("Stack overflow")`.
#[test]
fn stack_overflow_inside_step_is_an_err_and_the_model_recovers() {
    let xml = r#"<mujoco>
        <size nstack="500"/>
        <worldbody>
          <geom type="plane" size="1 1 0.1"/>
          <body pos="0 0 0.1"><freejoint/><geom type="box" size="0.05 0.05 0.05"/></body>
          <body pos="0.2 0 0.1"><freejoint/><geom type="box" size="0.05 0.05 0.05"/></body>
        </worldbody></mujoco>"#;
    let model = Arc::new(Model::from_xml_str(xml).unwrap());
    let mut data = Data::new(model.clone()).unwrap();
    let err = (0..500)
        .find_map(|_| data.step().err())
        .expect("the boxes land and overflow the stack");
    let MjError::Mujoco { message, .. } = &err else {
        panic!("expected a MuJoCo error, got {err}")
    };
    assert!(
        message.to_lowercase().contains("stack overflow"),
        "{message}"
    );
    assert!(data.is_poisoned());
    assert!(matches!(data.step(), Err(MjError::Poisoned { .. })));

    // The same model still simulates: reset and step while the boxes are in the air.
    data.reset().unwrap();
    data.step().unwrap();
    let mut fresh = Data::new(model).unwrap();
    fresh.step().unwrap();
    assert_eq!(data.qpos(), fresh.qpos());
}

#[test]
fn divergence_is_an_error_not_a_silent_reset() {
    let model = arm_model();
    let mut data = Data::new(model).unwrap();
    data.qvel_mut()[0] = f64::NAN;
    let err = data.step().unwrap_err();
    assert!(matches!(err, MjError::Divergence { .. }), "{err}");
    data.reset().unwrap();
    data.step().unwrap();
}

/// Regression: an empty string reached `mj_makeEmptyFileVFS`, whose `mju_error` on a zero
/// size used to abort the process.
#[test]
fn empty_mjcf_string_is_an_error() {
    let err = Model::from_xml_str("").unwrap_err();
    assert!(err.to_string().contains("empty"), "{err}");
}

/// Regression: MuJoCo zeroes all warning counters when it resets a diverged state, so after
/// restoring a snapshot into such a data a second divergence took BADQVEL 1 → 0 → 1 and went
/// unnoticed.
#[test]
fn divergence_after_a_restore_is_still_detected() {
    let model = arm_model();
    let mut data = Data::new(model).unwrap();
    let snapshot = mujoco::Snapshot::capture(&data);
    data.qvel_mut()[0] = f64::NAN;
    assert!(matches!(data.step(), Err(MjError::Divergence { .. })));
    snapshot.restore(&mut data).unwrap();
    data.qvel_mut()[0] = f64::NAN;
    assert!(matches!(data.step(), Err(MjError::Divergence { .. })));
}
