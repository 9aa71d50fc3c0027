//! Recording one episode as frames and a trajectory (`csa rollout`).
//!
//! [`rollout`] runs one scripted-solver episode (the same episode `csa solve` runs for that
//! seed: reset from the seed, the task's solver budget, stop at the first success) and
//! renders a camera every K control steps; [`Recording::write`] turns that into
//! `rollout.gif` (animated, 50 ms × K per frame, so it plays at the 20 Hz control rate),
//! `strip.png` (a horizontal strip of a few frames spread over the episode) and
//! `trajectory.json` (per step: phase, action, TCP and object positions, success).
//!
//! The render shows every geom group, group 5 ([`tasks::task::HIDDEN_MARKER_GROUP`])
//! included, so goal markers hidden from sensor images are visible, as in ManiSkill's human
//! render. The renderer is made on the calling thread, which must be the one that renders.

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::time::Instant;

use image::codecs::gif::{GifEncoder, Repeat};
use image::{Delay, RgbImage, RgbaImage};
use mujoco::{Frame, RenderOptions, Renderer};
use serde::{Deserialize, Serialize};
use tasks::run_episode_observed;
use tasks::{ControlMode, Env, EnvOptions, TaskError, TaskState};

use crate::EvalError;

/// Control period of the tasks (20 Hz), one GIF frame per step at K = 1.
const STEP_DELAY_MS: u32 = 50;
/// How long the GIF holds its last frame before looping (ms).
const FINAL_HOLD_MS: u32 = 1000;
/// White gap between the frames of the strip (px).
const STRIP_GAP: u32 = 4;

/// What to record: a validated configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct RolloutConfig {
    /// A registered task name.
    pub task: String,
    pub mode: ControlMode,
    pub seed: u64,
    /// The camera to render, e.g. `"render_camera"` (the scenes' human camera).
    pub camera: String,
    /// Render every this many control steps (at least 1); the first and last states are
    /// always rendered.
    pub every: usize,
    /// Square image size in pixels, at most the scene's offscreen size (512).
    pub size: usize,
    /// Frames in the strip image (at least 1).
    pub strip_frames: usize,
}

/// One object's pose at a step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectRecord {
    pub name: String,
    pub pos: [f64; 3],
    /// Orientation, wxyz.
    pub quat: [f64; 4],
}

/// The task state's positions at one instant.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StateRecord {
    pub tcp_pos: [f64; 3],
    pub objects: Vec<ObjectRecord>,
    pub goal: Option<[f64; 3]>,
}

impl StateRecord {
    fn of(state: &TaskState) -> StateRecord {
        StateRecord {
            tcp_pos: state.tcp_pos,
            objects: state
                .objects
                .iter()
                .map(|o| ObjectRecord {
                    name: o.name.to_string(),
                    pos: o.pos,
                    quat: o.quat,
                })
                .collect(),
            goal: state.goal,
        }
    }
}

/// One control step: the action taken and the state after it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepRecord {
    /// Control step, 1-based (step 0 is the reset state, [`Trajectory::initial`]).
    pub step: usize,
    /// The solver phase the action was chosen in.
    pub phase: String,
    /// The action, in the controller's action space.
    pub action: Vec<f64>,
    /// Positions after the step.
    #[serde(flatten)]
    pub state: StateRecord,
    /// The task's success test after the step.
    pub success: bool,
    pub is_grasped: bool,
    /// Whether a frame was rendered after this step.
    pub rendered: bool,
}

/// The whole episode, as written to `trajectory.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Trajectory {
    pub task: String,
    pub controller: String,
    pub seed: u64,
    pub camera: String,
    pub every: usize,
    /// The solver budget (control steps).
    pub budget: usize,
    /// Whether the episode succeeded within the budget.
    pub success: bool,
    pub success_step: Option<usize>,
    pub final_phase: String,
    /// The reset state.
    pub initial: StateRecord,
    /// One entry per control step run.
    pub steps: Vec<StepRecord>,
}

/// One rendered frame.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedFrame {
    /// The control step it shows (0: the reset state).
    pub step: usize,
    pub image: RgbImage,
}

/// A recorded episode: trajectory and frames.
#[derive(Debug, Clone, PartialEq)]
pub struct Recording {
    pub trajectory: Trajectory,
    pub frames: Vec<RecordedFrame>,
    /// Frames in the strip image.
    pub strip_frames: usize,
}

/// The files [`Recording::write`] wrote.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RolloutFiles {
    pub gif: PathBuf,
    pub strip: PathBuf,
    pub trajectory: PathBuf,
}

fn grab(
    renderer: &mut Renderer,
    env: &Env,
    camera: mujoco::CameraId,
    frame: &mut Frame,
    step: usize,
) -> Result<RecordedFrame, TaskError> {
    let options = RenderOptions {
        geom_groups: [true; 6],
        rgb: true,
        segmentation: false,
    };
    renderer.render(env.sim().data(), camera, &options, frame)?;
    let image = RgbImage::from_raw(frame.width as u32, frame.height as u32, frame.rgb.clone())
        .expect("a frame holds 3 · width · height bytes");
    Ok(RecordedFrame { step, image })
}

/// Runs one scripted episode and renders it. `on_step` is called after each control step
/// with the step number.
pub fn rollout(
    config: &RolloutConfig,
    on_step: &mut dyn FnMut(usize),
) -> Result<Recording, TaskError> {
    let _span = tracing::info_span!("rollout", task = %config.task, seed = config.seed).entered();
    let every = config.every.max(1);
    let mut env = Env::make(
        &config.task,
        EnvOptions {
            control_mode: config.mode,
            ..EnvOptions::default()
        },
    )?;
    let model = env.sim().model().clone();
    let camera = model.camera_id(&config.camera)?;
    let mut renderer = Renderer::new(model, config.size, config.size)?;
    let mut frame = Frame::new(config.size, config.size);
    let mut solver = env.solver();
    let budget = env.entry().solver_budget;

    let start = Instant::now();
    let mut initial = None;
    let mut frames = Vec::new();
    let mut steps = Vec::with_capacity(budget);
    let result = run_episode_observed(
        &mut env,
        solver.as_mut(),
        config.seed,
        budget,
        &mut |event| {
            let state = event.env.state();
            let Some(outcome) = event.outcome else {
                initial = Some(StateRecord::of(&state));
                frames.push(grab(&mut renderer, event.env, camera, &mut frame, 0)?);
                return Ok(());
            };
            let success = outcome.evaluation.success;
            let rendered = event.step % every == 0 || success || event.step == budget;
            if rendered {
                frames.push(grab(
                    &mut renderer,
                    event.env,
                    camera,
                    &mut frame,
                    event.step,
                )?);
            }
            steps.push(StepRecord {
                step: event.step,
                phase: event.phase.name().to_string(),
                action: event.action.to_vec(),
                state: StateRecord::of(&state),
                success,
                is_grasped: outcome.evaluation.is_grasped,
                rendered,
            });
            on_step(event.step);
            Ok(())
        },
    )?;
    let initial = initial.expect("the observer sees the reset");
    let success_step = result.success_step;
    tracing::info!(
        steps = steps.len(),
        frames = frames.len(),
        ms = start.elapsed().as_secs_f64() * 1e3,
        "episode recorded"
    );
    Ok(Recording {
        trajectory: Trajectory {
            task: env.name().to_string(),
            controller: config.mode.name().to_string(),
            seed: config.seed,
            camera: config.camera.clone(),
            every,
            budget,
            success: success_step.is_some(),
            success_step,
            final_phase: result.final_phase.name().to_string(),
            initial,
            steps,
        },
        frames,
        strip_frames: config.strip_frames.max(1),
    })
}

/// Indices of `m` frames spread evenly over `n`, first and last included.
fn strip_indices(n: usize, m: usize) -> Vec<usize> {
    if n == 0 {
        return Vec::new();
    }
    let m = m.clamp(1, n);
    if m == 1 {
        return vec![n - 1];
    }
    (0..m)
        .map(|k| ((k * (n - 1)) as f64 / (m - 1) as f64).round() as usize)
        .collect()
}

impl Recording {
    /// Writes `rollout.gif`, `strip.png` and `trajectory.json` into `dir` (created if
    /// missing).
    pub fn write(&self, dir: &Path) -> Result<RolloutFiles, EvalError> {
        std::fs::create_dir_all(dir).map_err(EvalError::io(dir))?;
        let files = RolloutFiles {
            gif: dir.join("rollout.gif"),
            strip: dir.join("strip.png"),
            trajectory: dir.join("trajectory.json"),
        };
        self.write_gif(&files.gif)?;
        self.write_strip(&files.strip)?;
        let json = serde_json::to_vec_pretty(&self.trajectory)
            .map_err(EvalError::encode(&files.trajectory, "trajectory JSON"))?;
        std::fs::write(&files.trajectory, json).map_err(EvalError::io(&files.trajectory))?;
        Ok(files)
    }

    fn write_gif(&self, path: &Path) -> Result<(), EvalError> {
        let file = File::create(path).map_err(EvalError::io(path))?;
        // Speed 10 of 30: NeuQuant at speed 1 (the default) takes seconds per 512² frame.
        let mut encoder = GifEncoder::new_with_speed(BufWriter::new(file), 10);
        encoder
            .set_repeat(Repeat::Infinite)
            .map_err(EvalError::encode(path, "GIF"))?;
        for (i, recorded) in self.frames.iter().enumerate() {
            // Each frame lasts until the next one is taken; the last one holds a while.
            let ms = match self.frames.get(i + 1) {
                Some(next) => STEP_DELAY_MS * (next.step - recorded.step) as u32,
                None => FINAL_HOLD_MS,
            };
            let rgba: RgbaImage = image::DynamicImage::ImageRgb8(recorded.image.clone()).into();
            let frame = image::Frame::from_parts(rgba, 0, 0, Delay::from_numer_denom_ms(ms, 1));
            encoder
                .encode_frame(frame)
                .map_err(EvalError::encode(path, "GIF"))?;
        }
        Ok(())
    }

    fn write_strip(&self, path: &Path) -> Result<(), EvalError> {
        let picked = strip_indices(self.frames.len(), self.strip_frames);
        let Some(first) = self.frames.first() else {
            return Err(EvalError::Figure {
                path: path.to_path_buf(),
                reason: "no frames were rendered".into(),
            });
        };
        let (w, h) = first.image.dimensions();
        let m = picked.len() as u32;
        let mut strip =
            RgbImage::from_pixel(w * m + STRIP_GAP * (m - 1), h, image::Rgb([255, 255, 255]));
        for (k, &i) in picked.iter().enumerate() {
            let x = i64::from((w + STRIP_GAP) * k as u32);
            image::imageops::replace(&mut strip, &self.frames[i].image, x, 0);
        }
        strip.save(path).map_err(EvalError::encode(path, "PNG"))
    }
}

#[cfg(test)]
mod tests {
    use super::strip_indices;

    #[test]
    fn strip_spreads_frames_over_the_episode() {
        assert_eq!(strip_indices(81, 8), vec![0, 11, 23, 34, 46, 57, 69, 80]);
        assert_eq!(strip_indices(3, 8), vec![0, 1, 2]);
        assert_eq!(strip_indices(5, 1), vec![4]);
        assert!(strip_indices(0, 8).is_empty());
    }
}
