//! Owned model copies: parameter edits change the copy's dynamics and leave the original alone.

mod common;

use std::sync::Arc;

use common::{arm_model, drive, state_bits};
use mujoco::{Data, Model};

fn rollout(model: Arc<Model>) -> Vec<u64> {
    let mut data = Data::new(model).unwrap();
    for k in 0..200 {
        drive(&mut data, k);
        data.step().unwrap();
    }
    state_bits(&data)
}

/// A named parameter edit on a model copy.
type Edit = (&'static str, Box<dyn Fn(&mut Model)>);

#[test]
fn edits_on_a_copy_change_its_dynamics_only() {
    let source = arm_model();
    let baseline = rollout(source.clone());
    let cube = source.body_id("cubeA").unwrap();
    let link = source.body_id("link5").unwrap().index();
    let original_mass = source.body_mass()[cube.index()];

    let edits: [Edit; 4] = [
        (
            "mass",
            Box::new(move |m: &mut Model| m.body_mass_mut()[link] *= 3.0),
        ),
        (
            "inertia",
            Box::new(move |m: &mut Model| m.body_inertia_mut()[link][2] *= 30.0),
        ),
        (
            "damping",
            Box::new(|m: &mut Model| m.dof_damping_mut().iter_mut().for_each(|d| *d *= 4.0)),
        ),
        (
            "gain",
            Box::new(|m: &mut Model| {
                m.actuator_gainprm_mut()
                    .iter_mut()
                    .for_each(|g| g[0] *= 0.5)
            }),
        ),
    ];
    for (name, edit) in edits {
        let mut copy = source.try_clone().unwrap();
        edit(&mut copy);
        copy.recompute_constants().unwrap();
        assert_ne!(
            rollout(Arc::new(copy)),
            baseline,
            "editing {name} must change the trajectory"
        );
    }
    assert_eq!(source.body_mass()[cube.index()], original_mass);
    assert_eq!(
        rollout(source),
        baseline,
        "the shared model must be untouched by edits on copies"
    );
}

#[test]
fn model_is_sync_and_data_is_send() {
    fn send_sync<T: Send + Sync>() {}
    fn send<T: Send>() {}
    send_sync::<Model>();
    send::<Data>();
}

/// Regression: `mj_setConst` recomputes the model statistics, and the extent scales the
/// render clip planes; an edited copy (PickCube's plain Panda, a dynamics shift) rendered
/// with a near plane of 0.1 m instead of the scene's 0.01 m, which cut a cube in front of the
/// wrist camera. Recomputing the constants keeps the scene's clip planes.
#[test]
fn recomputing_constants_keeps_the_render_clip_planes() {
    let xml = r#"<mujoco><visual><map znear="0.01" zfar="100"/></visual>
        <statistic extent="1" center="0 0 0.2"/>
        <worldbody><geom type="plane" size="50 50 1"/>
        <body><freejoint/><geom type="box" size="0.02 0.02 0.02"/></body></worldbody></mujoco>"#;
    let path = std::env::temp_dir().join(format!("clip-{}.xml", std::process::id()));
    std::fs::write(&path, xml).unwrap();
    let mut model = Model::from_xml_file(&path).unwrap();
    let before = model.clip_planes();
    model.body_mass_mut()[1] *= 2.0;
    model.recompute_constants().unwrap();
    assert_eq!(model.clip_planes(), before);
    assert!((before.0 - 0.01).abs() < 1e-9, "{before:?}");
}
