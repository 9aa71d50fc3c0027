//! Criterion benchmarks of the safe layer's hot paths on the shipped arm-and-two-cubes scene.
//! `cargo bench -p mujoco`; `cargo xtask bench` gives the ratio against mujoco-testspeed.

use std::path::PathBuf;
use std::sync::Arc;

use criterion::{Criterion, criterion_group, criterion_main};
use mujoco::{Data, Frame, Model, RenderOptions, Renderer, Snapshot};

fn scene() -> Arc<Model> {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("assets/arm_two_cubes.xml");
    Arc::new(Model::from_xml_file(path).expect("shipped scene loads"))
}

/// A data advanced past the initial transient, so that contacts and warm starts are live.
fn settled(model: &Arc<Model>) -> Data {
    let mut data = Data::new(model.clone()).unwrap();
    for _ in 0..500 {
        data.step().unwrap();
    }
    data
}

fn physics(c: &mut Criterion) {
    let model = scene();
    let mut data = settled(&model);
    let snapshot = Snapshot::capture(&data);
    // Restoring first keeps every iteration on the same state; a restore costs tens of
    // nanoseconds against a step's tens of microseconds.
    c.bench_function("restore_then_step", |b| {
        b.iter(|| {
            snapshot.restore(&mut data).unwrap();
            data.step().unwrap()
        })
    });
    c.bench_function("snapshot_restore", |b| {
        b.iter(|| snapshot.restore(&mut data).unwrap())
    });
    c.bench_function("snapshot_capture", |b| b.iter(|| Snapshot::capture(&data)));
    let source = settled(&model);
    c.bench_function("mj_copyData", |b| {
        b.iter(|| data.copy_from(&source).unwrap())
    });
}

fn render(c: &mut Criterion) {
    let model = scene();
    let data = settled(&model);
    let camera = model.camera_id("base_camera").unwrap();
    let mut renderer = Renderer::new(model.clone(), 128, 128).unwrap();
    let mut frame = Frame::new(128, 128);
    let options = RenderOptions::default();
    c.bench_function("render_rgb_depth_seg_128", |b| {
        b.iter(|| {
            renderer
                .render(&data, camera, &options, &mut frame)
                .unwrap()
        })
    });
}

criterion_group!(benches, physics, render);
criterion_main!(benches);
