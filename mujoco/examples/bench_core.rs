//! Measures the safe layer's hot paths on one MJCF and prints one JSON object on its last
//! line: step rate, snapshot restore vs `mj_copyData`, and RGB + depth + segmentation frame
//! rate. `cargo xtask bench` runs it next to Debian's `mujoco-testspeed` on the same file.
//!
//! `cargo run --release -p mujoco --example bench_core -- SCENE.xml [NSTEP]`

#![allow(
    clippy::print_stdout,
    reason = "the JSON line is this program's output"
)]

use std::hint::black_box;
use std::sync::Arc;
use std::time::Instant;

use mujoco::{Data, Frame, Model, RenderOptions, Renderer, Snapshot};

/// Median of several timed repeats, in seconds per iteration.
fn median_per_iter(repeats: usize, iters: usize, mut f: impl FnMut()) -> f64 {
    let mut samples: Vec<f64> = (0..repeats)
        .map(|_| {
            let start = Instant::now();
            for _ in 0..iters {
                f();
            }
            start.elapsed().as_secs_f64() / iters as f64
        })
        .collect();
    samples.sort_by(f64::total_cmp);
    samples[repeats / 2]
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let scene = args.next().ok_or("usage: bench_core SCENE.xml [NSTEP]")?;
    let nstep: usize = args
        .next()
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(20_000);
    let model = Arc::new(Model::from_xml_file(&scene)?);

    // Passive dynamics from qpos0 with zero controls: the same rollout as testspeed with
    // ctrlnoise 0, so that the two loops do the same physics.
    let mut data = Data::new(model.clone())?;
    let start = Instant::now();
    for _ in 0..nstep {
        data.step()?;
    }
    let steps_per_s = nstep as f64 / start.elapsed().as_secs_f64();

    let snapshot = Snapshot::capture(&data);
    let restore_s = median_per_iter(7, 20_000, || {
        snapshot.restore(black_box(&mut data)).unwrap()
    });
    let source = Data::new(model.clone())?;
    let copy_s = median_per_iter(7, 200, || data.copy_from(black_box(&source)).unwrap());

    let camera = model.camera_id("base_camera")?;
    let mut renderer = Renderer::new(model.clone(), 128, 128)?;
    let mut frame = Frame::new(128, 128);
    let options = RenderOptions::default();
    renderer.render(&data, camera, &options, &mut frame)?; // warm up shaders and buffers
    let frame_s = median_per_iter(5, 60, || {
        renderer
            .render(&data, camera, &options, &mut frame)
            .unwrap()
    });

    println!(
        "{{\"scene\": {:?}, \"nstep\": {nstep}, \"steps_per_s\": {steps_per_s:.1}, \"snapshot_restore_us\": {:.3}, \"copydata_us\": {:.2}, \"render_fps_128\": {:.1}, \"gl_renderer\": {:?}}}",
        scene,
        restore_s * 1e6,
        copy_s * 1e6,
        1.0 / frame_s,
        renderer.gl_renderer()?
    );
    Ok(())
}
