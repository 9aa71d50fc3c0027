//! Localization on real renders of two cubes seen by the tasks' base camera, against the
//! poses they were rendered at.

use std::sync::Arc;

use mujoco::{Data, Frame, MISSING_DEPTH, Model, RenderOptions, Renderer};
use vision::{Camera, VisionError, localize_box, localize_sphere};

const SIZE: usize = 128;
const HALF: f64 = 0.02;

fn scene() -> Arc<Model> {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/assets/cube_scene.xml");
    Arc::new(Model::from_xml_file(path).unwrap())
}

/// Poses cube A at `(x, y)` with `yaw` (B stays put) and renders the base camera.
fn render(model: &Arc<Model>, renderer: &mut Renderer, pose: [f64; 3]) -> (Data, Frame) {
    let mut data = Data::new(model.clone()).unwrap();
    let (s, c) = (0.5 * pose[2]).sin_cos();
    data.qpos_mut()[..7].copy_from_slice(&[pose[0], pose[1], HALF, c, 0.0, 0.0, s]);
    data.forward().unwrap();
    let mut frame = Frame::new(SIZE, SIZE);
    let camera = model.camera_id("base_camera").unwrap();
    renderer
        .render(&data, camera, &RenderOptions::default(), &mut frame)
        .unwrap();
    (data, frame)
}

/// Over a grid of cube poses across the tasks' spawn region, the fitted centre is within
/// 4 mm of the true one (measured: mean 0.23 mm, worst 2.84 mm over these 48 poses,
/// `cargo test -p vision --test localize -- --nocapture`; the bound leaves room for the
/// renderer's rasterization at other positions, and is well under a 9 mm pixel at this
/// distance), and the yaw within 0.1 rad modulo a quarter turn.
#[test]
fn cubes_are_localized_within_a_few_millimetres_on_real_renders() {
    let model = scene();
    let mut renderer = Renderer::sensor(model.clone(), SIZE, SIZE).unwrap();
    let geoms = [model.geom_id("cubeA").unwrap()];
    let (mut worst, mut total, mut worst_yaw, mut n) = (0.0f64, 0.0, 0.0f64, 0);
    for i in 0..6 {
        for j in 0..8 {
            let (x, y) = (-0.1 + 0.04 * i as f64, -0.2 + 0.057 * j as f64);
            let yaw = 0.37 * (i * 8 + j) as f64;
            let (data, frame) = render(&model, &mut renderer, [x, y, yaw]);
            let truth = data.xpos()[model.body_id("cubeA").unwrap().index()];
            let camera = Camera::of(&data, model.camera_id("base_camera").unwrap(), SIZE, SIZE);
            let est = localize_box(&frame, &camera, &geoms, [HALF; 3], "cubeA").unwrap();
            let err = (0..3)
                .map(|k| (est.centre[k] - truth[k]).powi(2))
                .sum::<f64>()
                .sqrt();
            let quarter = std::f64::consts::FRAC_PI_2;
            let dyaw = (est.yaw - yaw).rem_euclid(quarter);
            let dyaw = dyaw.min(quarter - dyaw);
            worst = worst.max(err);
            worst_yaw = worst_yaw.max(dyaw);
            total += err;
            n += 1;
        }
    }
    eprintln!(
        "{n} poses: centre error mean {:.2} mm, worst {:.2} mm; yaw worst {:.3} rad",
        1e3 * total / n as f64,
        1e3 * worst,
        worst_yaw
    );
    assert!(worst < 0.004, "worst centre error {worst} m");
    assert!(worst_yaw < 0.1, "worst yaw error {worst_yaw} rad");
}

#[test]
fn a_hidden_cut_or_depthless_cube_is_a_named_error() {
    let model = scene();
    let mut renderer = Renderer::sensor(model.clone(), SIZE, SIZE).unwrap();
    let camera_id = model.camera_id("base_camera").unwrap();
    let geoms = [model.geom_id("cubeA").unwrap()];

    // Far outside the view.
    let (data, frame) = render(&model, &mut renderer, [5.0, 5.0, 0.0]);
    let camera = Camera::of(&data, camera_id, SIZE, SIZE);
    let err = localize_box(&frame, &camera, &geoms, [HALF; 3], "cubeA").unwrap_err();
    assert!(matches!(err, VisionError::NotVisible { .. }), "{err}");
    assert!(err.to_string().contains("cubeA"), "{err}");

    // Visible, then the columns left of its centre marked uncovered (as an image shift
    // leaves them): cut.
    let (data, mut frame) = render(&model, &mut renderer, [0.0, 0.0, 0.0]);
    let camera = Camera::of(&data, camera_id, SIZE, SIZE);
    assert!(localize_box(&frame, &camera, &geoms, [HALF; 3], "cubeA").is_ok());
    let (px, _) = camera.project(data.xpos()[model.body_id("cubeA").unwrap().index()]);
    for y in 0..SIZE {
        for x in 0..px[0] as usize {
            frame.depth[y * SIZE + x] = MISSING_DEPTH;
            frame.segmentation[y * SIZE + x] = -1;
        }
    }
    let err = localize_box(&frame, &camera, &geoms, [HALF; 3], "cubeA").unwrap_err();
    assert!(matches!(err, VisionError::CutByBorder { .. }), "{err}");

    // Depth at the far plane everywhere the cube shows.
    let (data, mut frame) = render(&model, &mut renderer, [0.0, 0.0, 0.0]);
    let camera = Camera::of(&data, camera_id, SIZE, SIZE);
    for (d, s) in frame.depth.iter_mut().zip(&frame.segmentation) {
        if *s == geoms[0].index() as i32 {
            *d = 200.0;
        }
    }
    let err = localize_box(&frame, &camera, &geoms, [HALF; 3], "cubeA").unwrap_err();
    assert!(matches!(err, VisionError::NoDepth { .. }), "{err}");

    // A frame of another size.
    let small = Frame::new(64, 64);
    let err = localize_box(&small, &camera, &geoms, [HALF; 3], "cubeA").unwrap_err();
    assert!(matches!(err, VisionError::FrameSize { .. }), "{err}");
}

/// Over a grid of marker positions across PickCube's goal region (xy in ±0.1 m, heights from
/// just above the table to 0.3 m), the fitted sphere centre is within 3 mm of the true one
/// (measured: mean 1.20 mm, worst 1.38 mm over these 80 positions,
/// `cargo test -p vision --test localize -- --nocapture`: the coarse sensor tessellation draws
/// the sphere inside its true surface, so the fit sits about a millimetre behind it; the bound
/// leaves room for other positions).
#[test]
fn spheres_are_localized_within_a_few_millimetres_on_real_renders() {
    let model = scene();
    let mut renderer = Renderer::sensor(model.clone(), SIZE, SIZE).unwrap();
    let camera_id = model.camera_id("base_camera").unwrap();
    let geoms = [model.geom_id("ball").unwrap()];
    let (mut worst, mut total, mut n) = (0.0f64, 0.0, 0);
    for i in 0..5 {
        for j in 0..4 {
            for (k, z) in [0.03, 0.1, 0.2, 0.3].into_iter().enumerate() {
                let truth = [-0.1 + 0.05 * i as f64, -0.1 + 0.2 / 3.0 * j as f64, z];
                let mut data = Data::new(model.clone()).unwrap();
                // Both cubes out of the way.
                data.qpos_mut()[..3].copy_from_slice(&[5.0, 5.0, HALF]);
                data.qpos_mut()[7..10].copy_from_slice(&[5.0, -5.0, HALF]);
                data.mocap_pos_mut()[0] = truth;
                data.forward().unwrap();
                let mut frame = Frame::new(SIZE, SIZE);
                renderer
                    .render(&data, camera_id, &RenderOptions::default(), &mut frame)
                    .unwrap();
                let camera = Camera::of(&data, camera_id, SIZE, SIZE);
                let est = localize_sphere(&frame, &camera, &geoms, 0.025, "ball")
                    .unwrap_or_else(|e| panic!("{truth:?} ({k}): {e}"));
                let err = (0..3)
                    .map(|d| (est.centre[d] - truth[d]).powi(2))
                    .sum::<f64>()
                    .sqrt();
                worst = worst.max(err);
                total += err;
                n += 1;
            }
        }
    }
    eprintln!(
        "{n} positions: sphere centre error mean {:.2} mm, worst {:.2} mm",
        1e3 * total / n as f64,
        1e3 * worst
    );
    assert!(worst < 0.003, "worst centre error {worst} m");
}
