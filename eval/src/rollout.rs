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
//!
//! [`deployed_rollout`] records a protocol's deployed episode instead: one seed, one
//! held-out mix, one episode per arm, each arm's correction fitted as the protocol fits it,
//! and writes the arms side by side ([`DeployedRecording::write`]), so that one sees why an
//! arm fails where another succeeds.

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
use crate::perception::Perception;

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

/// Size of each view in a deployed rollout's frames: the base camera's 128 px shown at 2×,
/// and the workspace camera rendered at this size.
const VIEW: u32 = 256;

/// One arm's episode in a deployed rollout.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ArmEpisode {
    pub arm: String,
    pub success: bool,
    pub steps: usize,
    pub diverged: Option<String>,
    /// Per control step, and once more at the end, the distance (cm) between each object's
    /// perceived and true centre, in the task's object order.
    pub perception_error_cm: Vec<Vec<f64>>,
    /// Per step, where the controller's goal came from, when it localizes the goal: the
    /// camera that saw the marker whole, `kept` (no camera did; the belief was kept) or
    /// `guess` (no camera has localized it yet in the episode). Empty otherwise.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub goal_from: Vec<String>,
}

/// What `csa rollout --config` records: one deployed episode per arm, same seed, same mix.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DeployedEpisode {
    pub protocol: String,
    pub seed: u64,
    pub mix: String,
    pub episode_seed: u64,
    pub arms: Vec<ArmEpisode>,
    /// How to read the frames.
    pub legend: String,
}

/// A deployed rollout: the record and, per arm, one composite frame per control step.
#[derive(Debug, Clone, PartialEq)]
pub struct DeployedRecording {
    pub episode: DeployedEpisode,
    /// Per arm, per step: the controller's corrected base-camera view (2×) above the
    /// workspace view.
    pub frames: Vec<Vec<RgbImage>>,
}

/// Wraps a protocol's perception and records, at every step, the base-camera frame as the
/// controller saw it (the deployment's shift, then the correction) with the perceived (yellow
/// cross) and true (cyan dot) object centres marked, beside the workspace camera.
#[derive(Debug)]
struct Recorder<'a> {
    inner: &'a mut dyn Perception,
    sensor: tasks::sensor::SensorCamera,
    workspace: Renderer,
    workspace_camera: mujoco::CameraId,
    workspace_frame: Frame,
    corrected: Frame,
    frames: Vec<RgbImage>,
    errors: Vec<Vec<f64>>,
    /// The perception's cameras, in its statistics' order.
    cameras: Vec<String>,
    goal_from: Vec<String>,
    /// Whether the goal has been localized in this episode.
    goal_seen: bool,
    /// What the inner perception measured, handed on by `take_stats`.
    stats: crate::perception::PerceptionStats,
}

fn mark(image: &mut RgbImage, at: [f64; 2], colour: [u8; 3], cross: bool) {
    let (w, h) = image.dimensions();
    let (cx, cy) = (at[0].round() as i64, at[1].round() as i64);
    for d in -5i64..=5 {
        let points: Vec<(i64, i64)> = if cross {
            vec![(cx + d, cy), (cx, cy + d)]
        } else if d.abs() <= 2 {
            (-2..=2).map(|e| (cx + d, cy + e)).collect()
        } else {
            Vec::new()
        };
        for (x, y) in points {
            if x >= 0 && y >= 0 && (x as u32) < w && (y as u32) < h {
                image.put_pixel(x as u32, y as u32, image::Rgb(colour));
            }
        }
    }
}

impl Recorder<'_> {
    fn record(
        &mut self,
        env: &tasks::ShiftedEnv,
        correction: &csa_core::ObsCorrection,
        seen: &TaskState,
    ) -> Result<(), TaskError> {
        let shifted = self.sensor.capture(env)?;
        tasks::sensor::translate(shifted, correction.pixel_offset, &mut self.corrected);
        let sensor = RgbImage::from_raw(
            self.corrected.width as u32,
            self.corrected.height as u32,
            self.corrected.rgb.clone(),
        )
        .expect("a frame holds 3 · width · height bytes");
        let scale = VIEW / sensor.width();
        let mut view =
            image::imageops::resize(&sensor, VIEW, VIEW, image::imageops::FilterType::Nearest);
        let truth = env.true_state();
        let camera = env.sensor();
        let mut errors = Vec::new();
        for (s, t) in seen.objects.iter().zip(&truth.objects) {
            // Where the controller's image shows the true centre: its projection moved by the
            // deployment's shift and the correction.
            let shift = env
                .spec()
                .observation
                .as_ref()
                .map_or([0.0; 2], |o| o.pixel);
            let (true_px, _) = camera.project(t.pos);
            let shown = [
                (true_px[0] + shift[0] + correction.pixel_offset[0]) * f64::from(scale),
                (true_px[1] + shift[1] + correction.pixel_offset[1]) * f64::from(scale),
            ];
            let (seen_px, _) = camera.project(s.pos);
            let seen_px = [seen_px[0] * f64::from(scale), seen_px[1] * f64::from(scale)];
            mark(&mut view, shown, [0, 220, 255], false);
            mark(&mut view, seen_px, [255, 230, 0], true);
            errors.push(
                100.0
                    * (0..3)
                        .map(|i| (s.pos[i] - t.pos[i]).powi(2))
                        .sum::<f64>()
                        .sqrt(),
            );
        }
        self.errors.push(errors);
        let options = RenderOptions {
            geom_groups: [true; 6],
            rgb: true,
            segmentation: false,
        };
        self.workspace.render(
            env.env().sim().data(),
            self.workspace_camera,
            &options,
            &mut self.workspace_frame,
        )?;
        let workspace = RgbImage::from_raw(VIEW, VIEW, self.workspace_frame.rgb.clone())
            .expect("a frame holds 3 · width · height bytes");
        let mut both = RgbImage::new(VIEW, 2 * VIEW);
        image::imageops::replace(&mut both, &view, 0, 0);
        image::imageops::replace(&mut both, &workspace, 0, i64::from(VIEW));
        self.frames.push(both);
        Ok(())
    }
}

impl Perception for Recorder<'_> {
    fn start_episode(&mut self) {
        self.inner.start_episode();
        self.goal_seen = false;
    }

    fn perceive(
        &mut self,
        env: &tasks::ShiftedEnv,
        correction: &csa_core::ObsCorrection,
    ) -> Result<TaskState, TaskError> {
        let seen = self.inner.perceive(env, correction)?;
        let step = self.inner.take_stats();
        if step.goal_estimates > 0 {
            self.goal_seen |= step.goal_localized_episodes > 0;
            let from = match step.goal_by_camera.iter().position(|&n| n > 0) {
                Some(k) => self.cameras.get(k).cloned().unwrap_or_default(),
                None if !self.goal_seen => "guess".into(),
                None => "kept".into(),
            };
            self.goal_from.push(from);
        }
        self.stats.add(&step);
        self.record(env, correction, &seen)?;
        Ok(seen)
    }

    fn take_stats(&mut self) -> crate::perception::PerceptionStats {
        std::mem::take(&mut self.stats)
    }
}

/// Records episode `episode` (an index into the seed's evaluation episodes) of seed `seed`
/// of `protocol` on the held-out mix `mask`, once per arm in `arms`, each with the arm's
/// correction fitted as the protocol's runs fit it and the protocol's own perception.
/// `on_arm` is called as each arm's episode starts.
pub fn deployed_rollout(
    protocol: &crate::protocol::Protocol,
    seed: u64,
    episode: usize,
    mask: csa_core::Mask,
    arms: &[csa_core::ArmKind],
    on_arm: &mut dyn FnMut(csa_core::ArmKind),
) -> Result<DeployedRecording, EvalError> {
    let mut deployed = crate::protocol::deployed::deployed_arms(protocol, seed, mask, arms)?;
    let episode_seed = *deployed.episodes.get(episode).ok_or_else(|| {
        protocol.bad(
            "episode",
            format!(
                "episode {episode} does not exist; the seed has {} (0 to {})",
                deployed.episodes.len(),
                deployed.episodes.len().saturating_sub(1)
            ),
        )
    })?;
    let model = deployed.env.env().sim().data().model().clone();
    let mut record = DeployedEpisode {
        protocol: protocol.id().to_string(),
        seed,
        mix: mask.to_string(),
        episode_seed,
        arms: Vec::new(),
        legend: "Each arm is a column: above, the base camera as the controller saw it (the \
                 deployment's observation shift, then the arm's correction), with the perceived \
                 object centres (yellow crosses) and where the image shows the true ones (cyan \
                 dots); below, the workspace camera."
            .into(),
    };
    let cameras: Vec<String> = protocol
        .kind()
        .sensing(protocol)
        .map(|s| s.cameras().into_iter().map(String::from).collect())
        .unwrap_or_default();
    let mut frames = Vec::new();
    for (arm, correction) in &deployed.corrections {
        on_arm(*arm);
        let mut recorder = Recorder {
            inner: deployed.perception.as_mut(),
            sensor: tasks::sensor::SensorCamera::new(model.clone(), true)?,
            workspace: Renderer::new(model.clone(), VIEW as usize, VIEW as usize)
                .map_err(TaskError::from)?,
            workspace_camera: model.camera_id("render_camera").map_err(TaskError::from)?,
            workspace_frame: Frame::new(VIEW as usize, VIEW as usize),
            corrected: Frame::new(1, 1),
            frames: Vec::new(),
            errors: Vec::new(),
            cameras: cameras.clone(),
            goal_from: Vec::new(),
            goal_seen: false,
            stats: Default::default(),
        };
        let outcome = crate::deploy::run_episode_with(
            &mut deployed.env,
            &mut recorder,
            correction,
            episode_seed,
        )?;
        // Each frame was taken before its step; one more shows where the episode ended.
        recorder.perceive(&deployed.env, &correction.obs)?;
        record.arms.push(ArmEpisode {
            arm: arm.to_string(),
            success: outcome.success,
            steps: outcome.steps,
            diverged: outcome.diverged,
            perception_error_cm: std::mem::take(&mut recorder.errors),
            goal_from: std::mem::take(&mut recorder.goal_from),
        });
        frames.push(std::mem::take(&mut recorder.frames));
    }
    Ok(DeployedRecording {
        episode: record,
        frames,
    })
}

/// The files [`DeployedRecording::write`] wrote.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DeployedFiles {
    pub gif: PathBuf,
    pub strips: Vec<PathBuf>,
    pub episode: PathBuf,
}

impl DeployedRecording {
    /// Writes `deployed.gif` (the arms side by side, one frame per control step and one for
    /// the final state, an arm
    /// that finished early holding its last frame), `<arm>.png` (a strip of 8 of its frames)
    /// and `episode.json` into `dir`.
    pub fn write(&self, dir: &Path) -> Result<DeployedFiles, EvalError> {
        std::fs::create_dir_all(dir).map_err(EvalError::io(dir))?;
        let gif = dir.join("deployed.gif");
        let longest = self.frames.iter().map(Vec::len).max().unwrap_or(0);
        let file = File::create(&gif).map_err(EvalError::io(&gif))?;
        let mut encoder = GifEncoder::new_with_speed(BufWriter::new(file), 10);
        encoder
            .set_repeat(Repeat::Infinite)
            .map_err(EvalError::encode(&gif, "GIF"))?;
        let columns = self.frames.len() as u32;
        for t in 0..longest {
            let mut canvas = RgbImage::from_pixel(
                columns * VIEW + STRIP_GAP * columns.saturating_sub(1),
                2 * VIEW,
                image::Rgb([255, 255, 255]),
            );
            for (k, arm) in self.frames.iter().enumerate() {
                if let Some(f) = arm.get(t).or(arm.last()) {
                    let x = i64::from((VIEW + STRIP_GAP) * k as u32);
                    image::imageops::replace(&mut canvas, f, x, 0);
                }
            }
            let ms = if t + 1 == longest {
                FINAL_HOLD_MS
            } else {
                STEP_DELAY_MS
            };
            let rgba: RgbaImage = image::DynamicImage::ImageRgb8(canvas).into();
            encoder
                .encode_frame(image::Frame::from_parts(
                    rgba,
                    0,
                    0,
                    Delay::from_numer_denom_ms(ms, 1),
                ))
                .map_err(EvalError::encode(&gif, "GIF"))?;
        }
        drop(encoder);
        let mut strips = Vec::new();
        for (arm, frames) in self.episode.arms.iter().zip(&self.frames) {
            let recording = Recording {
                trajectory: Trajectory {
                    task: String::new(),
                    controller: String::new(),
                    seed: self.episode.seed,
                    camera: String::new(),
                    every: 1,
                    budget: frames.len(),
                    success: arm.success,
                    success_step: None,
                    final_phase: String::new(),
                    initial: StateRecord {
                        tcp_pos: [0.0; 3],
                        objects: Vec::new(),
                        goal: None,
                    },
                    steps: Vec::new(),
                },
                frames: frames
                    .iter()
                    .enumerate()
                    .map(|(step, image)| RecordedFrame {
                        step,
                        image: image.clone(),
                    })
                    .collect(),
                strip_frames: 8,
            };
            let path = dir.join(format!("{}.png", arm.arm));
            recording.write_strip(&path)?;
            strips.push(path);
        }
        let episode = dir.join("episode.json");
        let json = serde_json::to_vec_pretty(&self.episode)
            .map_err(EvalError::encode(&episode, "episode JSON"))?;
        std::fs::write(&episode, json).map_err(EvalError::io(&episode))?;
        Ok(DeployedFiles {
            gif,
            strips,
            episode,
        })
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
