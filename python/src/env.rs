//! [`NativeEnv`], the simulation behind `csa.envs.CsaEnv` (the gymnasium environment): one
//! deployment of a task (`tasks::ShiftedEnv`, the source or a shifted variant), its scripted
//! solver, optionally a CSA correction deployed around whatever policy drives it, and the
//! sensor cameras the `rgbd` observations render. Steps run with the GIL released.

use std::sync::Arc;

use csa_core::arms::EpisodeState;
use csa_core::probe::DynamicsChart;
use csa_core::{Correction, Mask, ObsCorrection, ResolvedSpec, ShiftSpec};
use eval::deploy::{CommandSpace, unflatten};
use mujoco::{Frame, Model, RenderOptions, Renderer};
use numpy::{PyArray1, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use tasks::controller::Controller;
use tasks::sensor::SensorCamera;
use tasks::shift::PERCEPTION_CAMERA;
use tasks::solver::Solver;
use tasks::{ControlMode, DeploymentSnapshot, EnvOptions, RobotVariant, ShiftedEnv, TaskState};

use crate::errors;
use crate::obs;

/// The camera `render()` draws (ManiSkill's human render camera) and its size.
const RENDER_CAMERA: &str = "render_camera";
const RENDER_SIZE: usize = 512;
/// The wrist camera of `panda_wristcam`, a second sensor camera where the robot has it.
const HAND_CAMERA: &str = "hand_camera";

/// What the environment returns as its observation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum ObsMode {
    State,
    StateDict,
    Rgbd,
}

impl ObsMode {
    fn parse(name: &str) -> PyResult<ObsMode> {
        match name {
            "state" => Ok(ObsMode::State),
            "state_dict" => Ok(ObsMode::StateDict),
            "rgbd" => Ok(ObsMode::Rgbd),
            other => Err(errors::ConfigError::new_err(format!(
                "no obs_mode named {other:?}; known: state, state_dict, rgbd"
            ))),
        }
    }
}

/// A correction deployed around the policy, with its per-episode state.
#[derive(Debug)]
struct Deployed {
    correction: Correction,
    space: CommandSpace,
    episode: EpisodeState,
    /// The state `z` the policy's next command will execute in (led through any delay).
    led: Vec<f64>,
}

/// A command space's chart at a controller (the plant's, as `eval::deploy` builds it).
struct Chart<'a> {
    space: CommandSpace,
    controller: &'a Controller,
}

impl DynamicsChart for Chart<'_> {
    fn dynamics_action(&self, z: &[f64], command: &[f64]) -> Vec<f64> {
        self.space.dynamics_action(self.controller, z, command)
    }

    fn command_of(&self, z: &[f64], action: &[f64]) -> Vec<f64> {
        self.space.command_of(self.controller, z, action)
    }

    fn command_frame(&self, z: &[f64]) -> csa_core::ident::frame::Frame {
        self.space.command_frame(self.controller, z)
    }

    fn command_bound(&self) -> Vec<f64> {
        self.space.command_bound()
    }

    fn tracked_rows(&self, z: &[f64]) -> Vec<Vec<f64>> {
        self.space.tracked_rows(self.controller, z)
    }
}

/// A deployment's exact state: the simulation, the commands in flight and the deployed
/// correction's episode state (`env.unwrapped.snapshot()`).
#[pyclass(module = "csa._native", frozen)]
#[derive(Debug)]
pub struct Snapshot {
    deployment: DeploymentSnapshot,
    correction: Option<(EpisodeState, Vec<f64>)>,
    seen: TaskState,
    spec: ResolvedSpec,
}

/// One task deployment driven from Python.
#[pyclass(module = "csa._native", unsendable)]
#[derive(Debug)]
pub struct NativeEnv {
    task: String,
    options: EnvOptions,
    obs_mode: ObsMode,
    scene: Arc<Model>,
    env: ShiftedEnv,
    spec: ResolvedSpec,
    mask: Mask,
    solver: Box<dyn Solver>,
    deployed: Option<Deployed>,
    /// What the policy sees now (the perceived state, corrected and led).
    seen: TaskState,
    sensors: Vec<(String, SensorCamera)>,
    frames: Vec<Frame>,
    render: Option<(Renderer, Frame)>,
    /// The flat state in float64, reused between steps.
    flat: Vec<f64>,
    /// The source simulator a simulator delay lead steps (`identify.simulator_lead`).
    source_lead: eval::deploy::SourceLead,
}

fn source_spec() -> ResolvedSpec {
    eval::deploy::source_spec()
}

impl NativeEnv {
    /// What the policy sees: the true state on a deployment whose observation is unshifted
    /// and uncorrected (exactly the Rust env's), else the projected-pixel perception with
    /// the correction's offset, led through a correction's delay (by its model, or with a
    /// simulator lead by the source simulator, as the Rust closed loop leads).
    fn perceive(&mut self) -> PyResult<()> {
        let correction = self
            .deployed
            .as_ref()
            .map_or_else(ObsCorrection::identity, |d| d.correction.obs.clone());
        let state = if self.spec.observation.is_none() && correction == ObsCorrection::identity() {
            self.env.true_state()
        } else {
            self.env.perceive(&correction)
        };
        self.seen = match &mut self.deployed {
            Some(d) if d.correction.simulates_lead() => {
                let sim = mujoco::Snapshot::capture(self.env.env().sim().data());
                let elapsed = self.env.env().elapsed_steps();
                let led = self
                    .source_lead
                    .lead(&self.env, &sim, elapsed, &state, d.episode.in_flight())
                    .map_err(errors::task)?;
                d.led = d.space.flatten(&led);
                led
            }
            Some(d) => {
                let z = d.space.flatten(&state);
                d.led = d
                    .correction
                    .lead_state(&d.episode, &z)
                    .map_err(errors::core)?;
                if d.led == z {
                    state
                } else {
                    unflatten(&state, &d.led)
                }
            }
            None => state,
        };
        Ok(())
    }

    fn observation<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        match self.obs_mode {
            ObsMode::State => {
                self.flat.clear();
                self.flat.extend(obs::flat_state(&self.seen));
                let values: Vec<f32> = self.flat.iter().map(|&v| v as f32).collect();
                Ok(PyArray1::from_vec(py, values).into_any())
            }
            ObsMode::StateDict => Ok(obs::state_dict(py, &self.seen)?.into_any()),
            ObsMode::Rgbd => self.rgbd(py),
        }
    }

    fn rgbd<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let offset = self
            .deployed
            .as_ref()
            .map_or([0.0; 2], |d| d.correction.obs.pixel_offset);
        let out = PyDict::new(py);
        let agent = PyDict::new(py);
        let mut qpos = self.seen.arm_qpos.to_vec();
        qpos.extend_from_slice(&self.seen.fingers);
        agent.set_item("qpos", PyArray1::from_vec(py, to_f32(&qpos)))?;
        agent.set_item("qvel", PyArray1::from_vec(py, to_f32(&self.seen.arm_qvel)))?;
        out.set_item("agent", agent)?;
        let extra = PyDict::new(py);
        let mut tcp = self.seen.tcp_pos.to_vec();
        tcp.extend_from_slice(&self.seen.tcp_quat);
        extra.set_item("tcp_pose", PyArray1::from_vec(py, to_f32(&tcp)))?;
        out.set_item("extra", extra)?;
        let sensor_data = PyDict::new(py);
        for (i, (name, camera)) in self.sensors.iter_mut().enumerate() {
            let frame = camera.capture(&self.env).map_err(errors::task)?;
            let frame = if offset == [0.0; 2] {
                frame
            } else {
                tasks::sensor::translate(frame, offset, &mut self.frames[i]);
                &self.frames[i]
            };
            let (h, w) = (frame.height, frame.width);
            let images = PyDict::new(py);
            images.set_item(
                "rgb",
                PyArray1::from_slice(py, &frame.rgb).reshape([h, w, 3])?,
            )?;
            images.set_item(
                "depth",
                PyArray1::from_slice(py, &frame.depth).reshape([h, w, 1])?,
            )?;
            images.set_item(
                "segmentation",
                PyArray1::from_slice(py, &frame.segmentation).reshape([h, w, 1])?,
            )?;
            sensor_data.set_item(name.as_str(), images)?;
        }
        out.set_item("sensor_data", sensor_data)?;
        Ok(out.into_any())
    }

    fn info<'py>(
        &self,
        py: Python<'py>,
        outcome: Option<&tasks::StepOutcome>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let info = PyDict::new(py);
        let evaluation = match outcome {
            Some(o) => o.evaluation.clone(),
            None => self.env.env().evaluate(),
        };
        info.set_item("success", evaluation.success)?;
        info.set_item("is_grasped", evaluation.is_grasped)?;
        info.set_item("elapsed_steps", self.env.env().elapsed_steps())?;
        let mask: Vec<&str> = self.mask.factors().map(|f| f.short_name()).collect();
        info.set_item("mask", PyList::new(py, mask)?)?;
        for (name, value) in &evaluation.metrics {
            info.set_item(*name, *value)?;
        }
        Ok(info)
    }

    fn rebuild(&mut self, spec: ResolvedSpec, mask: Mask) -> PyResult<()> {
        if spec == self.spec && mask == self.mask {
            return Ok(());
        }
        self.env =
            ShiftedEnv::with_source(&self.task, self.scene.clone(), self.options.clone(), &spec)
                .map_err(errors::task)?;
        self.spec = spec;
        self.mask = mask;
        Ok(())
    }
}

fn to_f32(values: &[f64]) -> Vec<f32> {
    values.iter().map(|&v| v as f32).collect()
}

/// A ShiftSpec handed over from Python: TOML text of a bare spec or of a protocol config
/// with a `[shift]` table (the path's contents), or JSON of a dict.
pub fn parse_spec(text: &str, is_json: bool) -> PyResult<ShiftSpec> {
    let mut table: toml::Table = if is_json {
        let value: serde_json::Value = serde_json::from_str(text)
            .map_err(|e| errors::ConfigError::new_err(format!("shift: {e}")))?;
        match toml::Value::try_from(value) {
            Ok(toml::Value::Table(t)) => t,
            Ok(_) => {
                return Err(errors::ConfigError::new_err(
                    "shift: a ShiftSpec is a table",
                ));
            }
            Err(e) => return Err(errors::ConfigError::new_err(format!("shift: {e}"))),
        }
    } else {
        toml::from_str(text).map_err(|e| errors::ConfigError::new_err(format!("shift: {e}")))?
    };
    if let Some(toml::Value::Table(shift)) = table.remove("shift") {
        table = shift;
    }
    ShiftSpec::from_toml_table(table).map_err(errors::core)
}

#[pymethods]
impl NativeEnv {
    #[new]
    #[pyo3(signature = (task, control_mode="pd_joint_delta_pos", obs_mode="state", robot=None, max_episode_steps=None, render=false))]
    fn new(
        task: &str,
        control_mode: &str,
        obs_mode: &str,
        robot: Option<&str>,
        max_episode_steps: Option<usize>,
        render: bool,
    ) -> PyResult<NativeEnv> {
        let entry = tasks::task_entry(task).map_err(errors::task)?;
        let control_mode = ControlMode::from_name(control_mode).map_err(errors::task)?;
        let obs_mode = ObsMode::parse(obs_mode)?;
        let robot = robot
            .map(RobotVariant::from_name)
            .transpose()
            .map_err(errors::task)?;
        let options = EnvOptions {
            control_mode,
            robot,
            max_episode_steps,
            ..EnvOptions::default()
        };
        let scene = Arc::new(entry.load_model_as(robot).map_err(errors::task)?);
        let spec = source_spec();
        let mut env = ShiftedEnv::with_source(entry.name, scene.clone(), options.clone(), &spec)
            .map_err(errors::task)?;
        let solver = env.env().solver();
        let seen = env.reset(0).map_err(errors::task)?;
        let mut sensors = Vec::new();
        if obs_mode == ObsMode::Rgbd {
            let mut names = vec![PERCEPTION_CAMERA];
            if scene.camera_id(HAND_CAMERA).is_ok() {
                names.push(HAND_CAMERA);
            }
            for name in names {
                let camera =
                    SensorCamera::named(scene.clone(), name, true, false).map_err(errors::task)?;
                sensors.push((name.to_owned(), camera));
            }
        }
        let frames = sensors
            .iter()
            .map(|_| Frame::new(tasks::shift::PERCEPTION_SIZE, tasks::shift::PERCEPTION_SIZE))
            .collect();
        let render = if render {
            let renderer = Renderer::new(scene.clone(), RENDER_SIZE, RENDER_SIZE)
                .map_err(|e| errors::task(e.into()))?;
            Some((renderer, Frame::new(RENDER_SIZE, RENDER_SIZE)))
        } else {
            None
        };
        Ok(NativeEnv {
            task: entry.name.to_owned(),
            options,
            obs_mode,
            scene,
            env,
            spec,
            mask: Mask::SOURCE,
            solver,
            deployed: None,
            seen,
            sensors,
            frames,
            render,
            flat: Vec::new(),
            source_lead: Default::default(),
        })
    }

    /// Starts episode `seed`. `shift` is a ShiftSpec (TOML text, or JSON when `shift_is_json`),
    /// sampled with the protocol stream of `shift_seed` (a protocol seed's spec); `mask`
    /// names the active factors (default: every factor the spec has).
    #[pyo3(signature = (seed, shift=None, shift_is_json=false, shift_seed=None, mask=None))]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seed: u64,
        shift: Option<&str>,
        shift_is_json: bool,
        shift_seed: Option<u64>,
        mask: Option<Vec<String>>,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyDict>)> {
        let (spec, mask) = match shift {
            Some(text) => {
                let spec = parse_spec(text, shift_is_json)?;
                let mask = match mask {
                    Some(names) => parse_mask(&names)?,
                    None => spec.mask(),
                };
                let stream_seed = shift_seed.unwrap_or(seed);
                let mut rng = eval::protocol::streams::rng(
                    stream_seed,
                    eval::protocol::streams::Purpose::Spec,
                );
                (
                    spec.sample(&mut rng).map_err(errors::core)?.masked(mask),
                    mask,
                )
            }
            None => {
                if mask.is_some_and(|m| !m.is_empty()) {
                    return Err(errors::ConfigError::new_err(
                        "a mask selects factors of a shift: pass options[\"shift\"] too",
                    ));
                }
                (source_spec(), Mask::SOURCE)
            }
        };
        self.rebuild(spec, mask)?;
        let env = &mut self.env;
        py.detach(|| env.reset(seed)).map_err(errors::task)?;
        self.solver.reset();
        if let Some(d) = &mut self.deployed {
            d.episode = d.correction.start_episode();
        }
        self.perceive()?;
        let obs = self.observation(py)?;
        Ok((obs, self.info(py, None)?))
    }

    /// One control step with `action` (float64, the control mode's length); the
    /// simulation runs with the GIL released. Returns (obs, reward, terminated, truncated,
    /// info).
    #[allow(clippy::type_complexity, reason = "gymnasium's step tuple")]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        action: &Bound<'py, PyAny>,
    ) -> PyResult<(Bound<'py, PyAny>, f64, bool, bool, Bound<'py, PyDict>)> {
        let action = obs::action(action)?;
        obs::check_action(self.env.env().control_mode(), &action).map_err(errors::task)?;
        let command = match &mut self.deployed {
            Some(d) => {
                let chart = Chart {
                    space: d.space,
                    controller: self.env.env().controller(),
                };
                d.correction
                    .step(&mut d.episode, &d.led, &action, &chart)
                    .command
            }
            None => action,
        };
        let env = &mut self.env;
        let (outcome, _) = py.detach(|| env.step(&command)).map_err(errors::task)?;
        self.perceive()?;
        let obs = self.observation(py)?;
        let info = self.info(py, Some(&outcome))?;
        Ok((
            obs,
            outcome.reward,
            outcome.terminated,
            outcome.truncated,
            info,
        ))
    }

    /// The scripted expert's action for what the policy sees now.
    fn solver_action<'py>(&mut self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_vec(py, self.solver.act(&self.seen))
    }

    /// The deployment's whole state (exact, as `ShiftedEnv::capture`).
    fn snapshot(&self) -> Snapshot {
        Snapshot {
            deployment: self.env.capture(),
            correction: self
                .deployed
                .as_ref()
                .map(|d| (d.episode.clone(), d.led.clone())),
            seen: self.seen.clone(),
            spec: self.spec.clone(),
        }
    }

    /// Puts the deployment back at `snapshot`; the same actions then replay bit for bit.
    fn restore(&mut self, snapshot: &Snapshot) -> PyResult<()> {
        if snapshot.spec != self.spec {
            return Err(errors::CsaError::new_err(
                "the snapshot was taken on another deployment (another ShiftSpec or mask): \
                 reset with that shift first",
            ));
        }
        self.env
            .restore_deployment(&snapshot.deployment)
            .map_err(errors::task)?;
        match (&mut self.deployed, &snapshot.correction) {
            (Some(d), Some((episode, led))) => {
                d.episode = episode.clone();
                d.led = led.clone();
            }
            (None, None) => {}
            _ => {
                return Err(errors::CsaError::new_err(
                    "the snapshot was taken with another correction deployed",
                ));
            }
        }
        self.seen = snapshot.seen.clone();
        Ok(())
    }

    /// The current observation again (after a restore, say).
    fn observe<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        self.observation(py)
    }

    /// Deploys `correction` around the policy from the next reset on (None removes it).
    #[pyo3(signature = (correction=None))]
    fn set_correction(
        &mut self,
        correction: Option<&crate::protocol::PyCorrection>,
    ) -> PyResult<()> {
        self.deployed = correction.map(|c| {
            let correction = c.inner.clone();
            let space = CommandSpace::of(self.env.env().control_mode(), correction.coords);
            Deployed {
                episode: correction.start_episode(),
                correction,
                space,
                led: Vec::new(),
            }
        });
        self.perceive()
    }

    /// The workspace camera's RGB image (H×W×3 uint8), for `render_mode="rgb_array"`.
    fn render<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let Some((renderer, frame)) = &mut self.render else {
            return Err(errors::CsaError::new_err(
                "render needs render_mode=\"rgb_array\" when the environment is made",
            ));
        };
        let camera = self
            .scene
            .camera_id(RENDER_CAMERA)
            .map_err(|e| errors::task(e.into()))?;
        let options = RenderOptions {
            segmentation: false,
            ..RenderOptions::default()
        };
        renderer
            .render(self.env.env().sim().data(), camera, &options, frame)
            .map_err(|e| errors::task(e.into()))?;
        Ok(PyArray1::from_slice(py, &frame.rgb)
            .reshape([frame.height, frame.width, 3])?
            .into_any())
    }

    /// The `state` observation's entries: (name, length) in order.
    fn state_layout(&self) -> Vec<(String, usize)> {
        obs::state_layout(&self.seen)
    }

    /// The action space's bounds (low, high) from the controller: [−1, 1] for the delta
    /// modes, the joint limits and [−1, 1] for the gripper in `pd_joint_pos`.
    fn action_bounds(&self) -> (Vec<f64>, Vec<f64>) {
        let mode = self.env.env().control_mode();
        let dim = mode.action_dim();
        let (mut low, mut high) = (vec![-1.0; dim], vec![1.0; dim]);
        if mode == ControlMode::PdJointPos {
            let chain = self.env.env().controller().chain();
            low[..chain.lower.len()].copy_from_slice(&chain.lower);
            high[..chain.upper.len()].copy_from_slice(&chain.upper);
        }
        (low, high)
    }

    /// The sensor cameras of the `rgbd` observation and their image size.
    fn sensor_cameras(&self) -> (Vec<String>, usize) {
        (
            self.sensors.iter().map(|(n, _)| n.clone()).collect(),
            tasks::shift::PERCEPTION_SIZE,
        )
    }

    /// Geoms in the scene: the segmentation ids run from −1 (background) below this.
    fn ngeom(&self) -> usize {
        self.scene.ngeom()
    }

    /// The pixel (x, y) and depth of a world point in the perception camera.
    fn project(&self, point: [f64; 3]) -> ([f64; 2], f64) {
        self.env.camera().project(point)
    }

    #[getter]
    fn task(&self) -> &str {
        &self.task
    }

    #[getter]
    fn control_mode(&self) -> &'static str {
        self.env.env().control_mode().name()
    }

    #[getter]
    fn max_episode_steps(&self) -> usize {
        self.env.env().max_episode_steps()
    }

    /// The scripted solver's episode budget (control steps).
    #[getter]
    fn solver_budget(&self) -> usize {
        self.env.env().entry().solver_budget
    }

    #[getter]
    fn elapsed_steps(&self) -> usize {
        self.env.env().elapsed_steps()
    }
}

/// Factor names (`obs`, `pol`/`policy`, `dyn`/`dynamics`) as a mask.
pub fn parse_mask(names: &[String]) -> PyResult<Mask> {
    if names.is_empty() {
        return Ok(Mask::SOURCE);
    }
    names.join("+").parse().map_err(errors::core)
}

/// The flat `state` observations (float64) of a plain Rust `tasks::Env` episode: reset with
/// `seed`, then each action in turn, with no Python in the loop. The reference the
/// determinism test compares the Python environment with.
#[pyfunction]
#[pyo3(signature = (task, control_mode, seed, actions))]
pub fn rust_rollout(
    py: Python<'_>,
    task: &str,
    control_mode: &str,
    seed: u64,
    actions: Vec<Vec<f64>>,
) -> PyResult<Vec<Vec<f64>>> {
    let mode = ControlMode::from_name(control_mode).map_err(errors::task)?;
    let options = EnvOptions {
        control_mode: mode,
        ..EnvOptions::default()
    };
    py.detach(|| {
        let mut env = tasks::Env::make(task, options)?;
        let mut out = vec![obs::flat_state(&env.reset(seed)?)];
        for action in &actions {
            env.step(action)?;
            out.push(obs::flat_state(&env.state()));
        }
        Ok(out)
    })
    .map_err(errors::task)
}

/// Steps per second of a plain Rust `tasks::Env` with no Python in the loop: reset with seed
/// 0, then each action in turn, an episode restarting (next seed) when it terminates or is
/// truncated, as `python -m csa.bench` steps the Python environment. Only the steps are
/// timed; the GIL is released.
#[pyfunction]
pub fn rust_steps_per_second(
    py: Python<'_>,
    task: &str,
    control_mode: &str,
    actions: Vec<Vec<f64>>,
) -> PyResult<f64> {
    let mode = ControlMode::from_name(control_mode).map_err(errors::task)?;
    let options = EnvOptions {
        control_mode: mode,
        ..EnvOptions::default()
    };
    py.detach(|| {
        let mut env = tasks::Env::make(task, options)?;
        env.reset(0)?;
        let mut episode = 0;
        let start = std::time::Instant::now();
        for action in &actions {
            let outcome = env.step(action)?;
            if outcome.terminated || outcome.truncated {
                episode += 1;
                env.reset(episode)?;
            }
        }
        Ok(actions.len() as f64 / start.elapsed().as_secs_f64())
    })
    .map_err(errors::task)
}
