//! Renders every task's cameras at the reset state of one seed, as raw RGB files
//! (`<out>/<task>_<camera>.rgb`, rows top first, with the size in the name), to check the
//! scenes by eye.
//!
//! ```text
//! cargo run --release -p tasks --example render_scenes -- <out_dir> [seed]
//! ```

#![allow(clippy::print_stdout)] // an example reports on the terminal

use std::sync::Arc;

use mujoco::{Frame, RenderOptions, Renderer};
use tasks::{Env, EnvOptions, registry};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let out = std::path::PathBuf::from(args.get(1).map(String::as_str).unwrap_or("/tmp"));
    let seed: u64 = args.get(2).map(|s| s.parse()).transpose()?.unwrap_or(0);
    for entry in registry() {
        let mut env = Env::make(entry.name, EnvOptions::default())?;
        env.reset(seed)?;
        let model: Arc<mujoco::Model> = env.sim().model().clone();
        for (camera, size, show_hidden) in [
            ("base_camera", 128, false),
            ("hand_camera", 128, false),
            ("render_camera", 512, true),
        ] {
            let mut renderer = Renderer::new(model.clone(), size, size)?;
            let mut options = RenderOptions::default();
            // The human render shows the hidden goal markers (group 5), as ManiSkill's does.
            options.geom_groups[5] = show_hidden;
            let mut frame = Frame::new(size, size);
            let id = model.camera_id(camera)?;
            renderer.render(env.sim().data(), id, &options, &mut frame)?;
            let path = out.join(format!("{}_{camera}_{size}x{size}.rgb", entry.name));
            std::fs::write(&path, &frame.rgb)?;
            println!("wrote {}", path.display());
        }
    }
    Ok(())
}
