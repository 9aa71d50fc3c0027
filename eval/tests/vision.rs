//! Vision on the task's own renders: localization along solver episodes, the observation
//! shift and its correction on real frames, phase correlation on real frames, and bad inputs.

use std::sync::Arc;

use csa_core::ident::pixel::{PhaseCorrelation, estimate_translation};
use eval::deploy::{rgb_image, source_spec};
use eval::perception::VisionPerception;
use mujoco::{Frame, Model, RenderOptions, Renderer};
use tasks::sensor::{SensorCamera, translate};
use tasks::shift::{PERCEPTION_CAMERA, PERCEPTION_SIZE};
use tasks::{ControlMode, EnvOptions, ShiftedEnv};
use vision::{Camera, localize_box};

const N: usize = PERCEPTION_SIZE;

fn stack() -> ShiftedEnv {
    let options = EnvOptions {
        control_mode: ControlMode::PdEeDeltaPose,
        ..EnvOptions::default()
    };
    ShiftedEnv::make("StackCube-v1", options, &source_spec()).unwrap()
}

fn distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    (0..3).map(|i| (a[i] - b[i]).powi(2)).sum::<f64>().sqrt()
}

/// Along StackCube source solver episodes, every cube localized without occlusion is within
/// 1 mm of its true centre. Measured over these 4 episodes (`cargo test --release -p eval
/// --test vision -- --nocapture`): 193 states, 109 unoccluded estimates (the arm hides the
/// cubes from the base camera for much of an episode), mean 0.01 mm, worst 0.19 mm. The fit
/// is exact on exact depth up to the pixel grid; the bound is five times the worst, for
/// poses these episodes do not visit (vision's own test over 48 poses reaches 2.8 mm on
/// cubes a few pixels wide at the image edge).
#[test]
fn cubes_along_solver_episodes_are_localized_within_1_mm() {
    let mut env = stack();
    let model = env.env().sim().data().model().clone();
    let objects = VisionPerception::task_objects(&env).unwrap();
    let camera_id = model.camera_id(PERCEPTION_CAMERA).unwrap();
    let mut renderer = Renderer::sensor(model, N, N).unwrap();
    let mut frame = Frame::new(N, N);
    let (mut n, mut total, mut worst, mut states) = (0, 0.0, 0.0f64, 0);
    for seed in 0..4 {
        let mut solver = env.env().solver();
        let mut state = env.reset(seed).unwrap();
        for _ in 0..env.env().entry().solver_budget {
            renderer
                .render(
                    env.env().sim().data(),
                    camera_id,
                    &RenderOptions::default(),
                    &mut frame,
                )
                .unwrap();
            let camera = Camera::of(env.env().sim().data(), camera_id, N, N);
            states += 1;
            for object in &objects {
                let Ok(estimate) = localize_box(
                    &frame,
                    &camera,
                    &object.geoms,
                    object.half_size,
                    object.name,
                ) else {
                    continue;
                };
                if estimate.occluded_pixels > 0 {
                    continue;
                }
                let truth = state.object(object.name).unwrap().pos;
                let error = distance(estimate.centre, truth);
                total += error;
                worst = worst.max(error);
                n += 1;
            }
            let (outcome, _) = env.step(&solver.act(&state)).unwrap();
            state = env.true_state();
            if outcome.terminated {
                break;
            }
        }
    }
    eprintln!(
        "{states} states, {n} unoccluded estimates: mean {:.2} mm, worst {:.2} mm",
        1e3 * total / n as f64,
        1e3 * worst
    );
    assert!(states >= 50 && n >= 50, "{states} states, {n} estimates");
    assert!(worst < 0.001, "worst {worst} m");
}

/// A deployment's shifted frames, shifted back by the inverse, localize the cubes where the
/// source's frames do: exactly for the exact inverse (nearest-pixel depth and segmentation),
/// and for an inverse off by a few hundredths of a pixel (what the fit leaves) too.
#[test]
fn a_shifted_then_corrected_frame_localizes_like_the_source() {
    let mut spec = source_spec();
    spec.observation = Some(csa_core::spec::ResolvedObservation {
        pixel: [6.0, -4.0],
        appearance: None,
        extrinsic: None,
    });
    let options = EnvOptions {
        control_mode: ControlMode::PdEeDeltaPose,
        ..EnvOptions::default()
    };
    let mut deployed = ShiftedEnv::make("StackCube-v1", options, &spec).unwrap();
    deployed.reset(3).unwrap();
    let model = deployed.env().sim().data().model().clone();
    let objects = VisionPerception::task_objects(&deployed).unwrap();
    let mut sensor = SensorCamera::new(model.clone(), true).unwrap();
    let shifted = sensor.capture(&deployed).unwrap().clone();
    let source = sensor.unshifted().clone();
    assert_ne!(
        shifted.segmentation, source.segmentation,
        "the shift moved the frame"
    );
    let camera = Camera::of(
        deployed.env().sim().data(),
        model.camera_id(PERCEPTION_CAMERA).unwrap(),
        N,
        N,
    );
    let locate = |frame: &Frame| -> Vec<[f64; 3]> {
        objects
            .iter()
            .map(|o| {
                localize_box(frame, &camera, &o.geoms, o.half_size, o.name)
                    .unwrap()
                    .centre
            })
            .collect()
    };
    let want = locate(&source);
    let moved = locate(&shifted);
    assert!(
        distance(moved[0], want[0]) > 0.02,
        "uncorrected, the cube moves"
    );
    for offset in [[-6.0, 4.0], [-5.97, 4.03]] {
        let mut corrected = Frame::new(N, N);
        translate(&shifted, offset, &mut corrected);
        for (got, want) in locate(&corrected).iter().zip(&want) {
            assert!(
                distance(*got, *want) < 1e-9,
                "{offset:?}: {got:?} vs {want:?}"
            );
        }
    }
}

/// Phase correlation on the RGB of a real render and its sub-pixel translation recovers the
/// shift to 0.2 px. Measured: 0.150 / 0.002 / 0.121 px for the three shifts below (integer
/// shifts are exact; the bilinear resampling of a sub-pixel one smooths the image, which
/// biases the peak by about a tenth of a pixel).
#[test]
fn phase_correlation_recovers_a_known_shift_on_real_renders() {
    let mut env = stack();
    env.reset(5).unwrap();
    let model = env.env().sim().data().model().clone();
    let mut sensor = SensorCamera::new(model, true).unwrap();
    let source = sensor.capture(&env).unwrap().clone();
    for shift in [[3.3, -2.6], [6.0, -4.0], [-7.45, 1.2]] {
        let mut moved = Frame::new(N, N);
        translate(&source, shift, &mut moved);
        let t = estimate_translation(
            &rgb_image(&source),
            &rgb_image(&moved),
            &PhaseCorrelation::default(),
        )
        .unwrap();
        let error = ((t.dx - shift[0]).powi(2) + (t.dy - shift[1]).powi(2)).sqrt();
        eprintln!(
            "shift {shift:?}: estimated ({:.3}, {:.3}), error {error:.3} px",
            t.dx, t.dy
        );
        assert!(error <= 0.2, "{shift:?}: ({}, {})", t.dx, t.dy);
    }
}

#[test]
fn a_scene_without_the_sensor_camera_is_an_error_that_names_it() {
    let model = Arc::new(
        Model::from_xml_str(
            r#"<mujoco><visual><global offwidth="256" offheight="256"/></visual>
                 <worldbody><geom type="plane" size="1 1 0.1"/></worldbody></mujoco>"#,
        )
        .unwrap(),
    );
    let err = SensorCamera::new(model, false).unwrap_err();
    assert!(err.to_string().contains(PERCEPTION_CAMERA), "{err}");
}

/// A moved camera renders from where it is: a cube localized in its frame through the camera
/// where perception believes it is lands where the state kinds' projected-centre model puts it
/// (the rigid motion of its true centre), and undoing the motion fitted on the probe points
/// brings it back. Measured over these 4 starts (`cargo test -p eval --test vision
/// moved_camera -- --nocapture`, 8 cubes): uncorrected a cube is up to 59.7 mm off, the
/// localized centre is within 1.6 mm of the model (the box fit on the faces the turned camera
/// sees), and so is the corrected one of the truth; the bounds are three times that, for starts
/// these do not visit.
#[test]
fn a_moved_camera_renders_from_where_it_is_and_its_motion_is_undone() {
    let mut spec = source_spec();
    spec.observation = Some(csa_core::spec::ResolvedObservation {
        pixel: [0.0, 0.0],
        appearance: None,
        extrinsic: Some(csa_core::spec::ResolvedExtrinsic {
            translation: [0.03, 0.03, 0.0],
            rotation_deg: [3.0, 3.0, 8.0],
        }),
    });
    let options = EnvOptions {
        control_mode: ControlMode::PdEeDeltaPose,
        ..EnvOptions::default()
    };
    let mut deployed = ShiftedEnv::make("StackCube-v1", options, &spec).unwrap();
    let model = deployed.env().sim().data().model().clone();
    let mut sensor = SensorCamera::new(model.clone(), false).unwrap();
    let camera_id = model.camera_id(PERCEPTION_CAMERA).unwrap();
    let mut points = Vec::new();
    let mut localized = Vec::new();
    for episode in 0..4 {
        let state = deployed.reset(episode).unwrap();
        let objects = VisionPerception::task_objects(&deployed).unwrap();
        let frame = sensor.capture(&deployed).unwrap().clone();
        let camera = Camera::of(deployed.env().sim().data(), camera_id, N, N);
        let seen = deployed.view_points(&state);
        for (o, p) in objects.iter().zip(&seen) {
            let e = localize_box(&frame, &camera, &o.geoms, o.half_size, o.name).unwrap();
            localized.push((e.centre, *p));
        }
        points.extend(seen);
    }
    let motion_only = csa_core::ident::view::ViewParams {
        translation: false,
        rigid: true,
    };
    let (_, motion) = csa_core::ident::view::fit_view(&points, motion_only).unwrap();
    let correction = csa_core::ObsCorrection {
        motion: Some(motion),
        ..csa_core::ObsCorrection::identity()
    };
    let (mut model_gap, mut corrected_gap, mut moved_by) = (0.0f64, 0.0f64, 0.0f64);
    for (centre, p) in &localized {
        model_gap = model_gap.max(distance(*centre, p.perceived));
        corrected_gap = corrected_gap.max(distance(correction.correct_point(*centre), p.truth));
        moved_by = moved_by.max(distance(*centre, p.truth));
    }
    assert!(moved_by > 0.02, "uncorrected, a cube is {moved_by} m off");
    assert!(model_gap < 0.005, "localized vs the model: {model_gap} m");
    assert!(corrected_gap < 0.005, "corrected: {corrected_gap} m");
}
