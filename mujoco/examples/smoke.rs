//! Smoke run: load the shipped test scene, step it for a second of simulated time, and write
//! one base-camera frame as PNG.
//!
//! `cargo run --release -p mujoco --example smoke -- results/smoke/frame.png`

use std::path::PathBuf;
use std::sync::Arc;

use mujoco::{Data, Frame, Model, RenderOptions, Renderer};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out = PathBuf::from(
        std::env::args()
            .nth(1)
            .unwrap_or_else(|| "results/smoke/frame.png".into()),
    );
    let scene = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("assets/arm_two_cubes.xml");
    let model = Arc::new(Model::from_xml_file(&scene)?);
    let mut data = Data::new(model.clone())?;
    let steps = (1.0 / model.timestep()).round() as usize;
    for _ in 0..steps {
        data.step()?;
    }
    let camera = model.camera_id("base_camera")?;
    let mut renderer = Renderer::new(model.clone(), 128, 128)?;
    let mut frame = Frame::new(128, 128);
    renderer.render(&data, camera, &RenderOptions::default(), &mut frame)?;
    if let Some(dir) = out.parent() {
        std::fs::create_dir_all(dir)?;
    }
    image::save_buffer(&out, &frame.rgb, 128, 128, image::ColorType::Rgb8)?;
    let seen = frame.segmentation.iter().filter(|&&g| g >= 0).count();
    eprintln!(
        "smoke: {} steps to t = {:.3} s, {} contacts; wrote {} ({} of {} pixels on geoms, renderer {})",
        steps,
        data.time(),
        data.ncon(),
        out.display(),
        seen,
        128 * 128,
        renderer.gl_renderer()?
    );
    Ok(())
}
