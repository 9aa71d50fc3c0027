//! Localization of one cube, and of a goal-marker sphere, from a 128 × 128 base-camera frame
//! (the render is outside the timed loop).

use std::sync::Arc;

use criterion::{Criterion, criterion_group, criterion_main};
use mujoco::{Data, Frame, Model, RenderOptions, Renderer};
use vision::{Camera, localize_box, localize_sphere};

fn bench(c: &mut Criterion) {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/assets/cube_scene.xml");
    let model = Arc::new(Model::from_xml_file(path).unwrap());
    let mut data = Data::new(model.clone()).unwrap();
    data.qpos_mut()[..7].copy_from_slice(&[0.02, -0.06, 0.02, 0.98, 0.0, 0.0, 0.2]);
    data.mocap_pos_mut()[0] = [-0.05, 0.08, 0.15];
    data.forward().unwrap();
    let camera_id = model.camera_id("base_camera").unwrap();
    let mut renderer = Renderer::sensor(model.clone(), 128, 128).unwrap();
    let mut frame = Frame::new(128, 128);
    renderer
        .render(&data, camera_id, &RenderOptions::default(), &mut frame)
        .unwrap();
    let camera = Camera::of(&data, camera_id, 128, 128);
    let geoms = [model.geom_id("cubeA").unwrap()];
    c.bench_function("localize_cube_128", |b| {
        b.iter(|| localize_box(&frame, &camera, &geoms, [0.02; 3], "cubeA").unwrap())
    });
    let ball = [model.geom_id("ball").unwrap()];
    c.bench_function("localize_sphere_128", |b| {
        b.iter(|| localize_sphere(&frame, &camera, &ball, 0.025, "ball").unwrap())
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
