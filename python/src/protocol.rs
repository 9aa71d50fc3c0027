//! CSA from Python: a protocol config, one seed's single-factor fits and each arm's
//! correction on a held-out mix ([`PyFit`]), the scripted solver as a Python callable
//! ([`ScriptedSolver`]), and [`evaluate`], which runs a protocol's held-out mixes with a
//! Python callable as the controller and writes the results folder `csa run` writes. The
//! probes and fits stay the scripted solver's (the frozen-CSA rule of the BC kinds).

use std::path::PathBuf;
use std::sync::{Arc, Mutex};

use csa_core::{Correction, Factor, Mask, ResolvedSpec, SingleFits};
use eval::deploy::MakeController;
use eval::protocol::Protocol;
use eval::results::ResultsDir;
use eval::run::work::Work;
use numpy::PyArray1;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use tasks::solver::{Phase, Solver};
use tasks::{ControlMode, TaskState};

use crate::errors;
use crate::obs;

/// A validated protocol config (`csa.load_protocol(path)`).
#[pyclass(module = "csa._native", name = "Protocol", frozen)]
#[derive(Debug)]
pub struct PyProtocol {
    pub(crate) inner: Protocol,
}

#[pymethods]
impl PyProtocol {
    #[getter]
    fn id(&self) -> &str {
        self.inner.id()
    }

    #[getter]
    fn kind(&self) -> &'static str {
        self.inner.kind().name()
    }

    #[getter]
    fn task(&self) -> &str {
        &self.inner.common.task
    }

    #[getter]
    fn control_mode(&self) -> &'static str {
        self.inner.common.controller.name()
    }

    #[getter]
    fn robot(&self) -> Option<&'static str> {
        self.inner.common.robot.map(|r| r.name())
    }

    /// The evaluation seeds.
    #[getter]
    fn seeds(&self) -> Vec<u64> {
        self.inner.seeds()
    }

    /// The held-out mixes, by name (`obs+pol`, ...).
    #[getter]
    fn held_out(&self) -> Vec<String> {
        self.inner.held_out().iter().map(|m| m.name()).collect()
    }

    /// The arms the kind reports.
    #[getter]
    fn arms(&self) -> Vec<String> {
        self.inner
            .kind()
            .arms()
            .iter()
            .map(ToString::to_string)
            .collect()
    }

    /// The config's ShiftSpec as JSON text (`csa.Protocol.shift` parses it).
    #[getter]
    fn shift_json(&self) -> PyResult<String> {
        serde_json::to_string(&self.inner.spec)
            .map_err(|e| errors::CsaError::new_err(e.to_string()))
    }

    /// The smoke settings of `csa run --quick`.
    fn quick(&self) -> PyProtocol {
        PyProtocol {
            inner: self.inner.clone().quick(),
        }
    }

    /// The same protocol on its first `n` evaluation seeds.
    fn with_seeds(&self, n: usize) -> PyProtocol {
        PyProtocol {
            inner: self.inner.clone().with_seeds(n),
        }
    }

    fn __repr__(&self) -> String {
        format!(
            "Protocol({:?}, kind={:?}, task={:?}, control_mode={:?})",
            self.inner.id(),
            self.inner.kind().name(),
            self.inner.common.task,
            self.inner.common.controller.name()
        )
    }
}

/// Loads and validates a protocol config (e.g. `configs/stack-residual.toml`).
#[pyfunction]
pub fn load_protocol(path: PathBuf) -> PyResult<PyProtocol> {
    Ok(PyProtocol {
        inner: Protocol::load(&path).map_err(errors::eval)?,
    })
}

/// A correction: perception offset, policy inverse, dynamics corrector, delay lead
/// (`csa_core::Correction`), deployed by `csa.CorrectionWrapper`.
#[pyclass(module = "csa._native", name = "Correction", frozen)]
#[derive(Debug)]
pub struct PyCorrection {
    pub(crate) inner: Correction,
    arm: String,
}

#[pymethods]
impl PyCorrection {
    /// The arm it came from.
    #[getter]
    fn arm(&self) -> &str {
        &self.arm
    }

    /// The pixel offset added to the perceived pixels (the observation correction).
    #[getter]
    fn pixel_offset(&self) -> [f64; 2] {
        self.inner.obs.pixel_offset
    }

    #[getter]
    fn has_policy(&self) -> bool {
        self.inner.policy.is_some()
    }

    #[getter]
    fn has_dynamics(&self) -> bool {
        self.inner.dynamics.is_some()
    }

    /// Control steps of delay the correction leads through (0 for none).
    #[getter]
    fn delay_lead(&self) -> usize {
        self.inner.delay_lead.as_ref().map_or(0, |l| l.steps)
    }

    /// No correction at all (the zero-shot arm).
    #[staticmethod]
    fn identity() -> PyCorrection {
        PyCorrection {
            inner: Correction::identity(),
            arm: "zero_shot".into(),
        }
    }

    fn __repr__(&self) -> String {
        format!(
            "Correction(arm={:?}, pixel_offset={:?}, policy={}, dynamics={}, delay_lead={})",
            self.arm,
            self.inner.obs.pixel_offset,
            self.inner.policy.is_some(),
            self.inner.dynamics.is_some(),
            self.delay_lead()
        )
    }
}

/// One seed's single-factor fits, as that seed's protocol run fits them.
#[pyclass(module = "csa._native", name = "Fit", frozen)]
#[derive(Debug)]
pub struct PyFit {
    protocol: Protocol,
    seed: u64,
    resolved: ResolvedSpec,
    fits: SingleFits,
}

#[pymethods]
impl PyFit {
    #[getter]
    fn seed(&self) -> u64 {
        self.seed
    }

    /// The protocol's id.
    #[getter]
    fn protocol(&self) -> &str {
        self.protocol.id()
    }

    /// The pixel translation this seed's sampled ShiftSpec applies (for checking only).
    #[getter]
    fn true_pixel_shift(&self) -> [f64; 2] {
        self.resolved
            .observation
            .as_ref()
            .map_or([0.0; 2], |o| o.pixel)
    }

    /// The correction of `arm` for the mix `mix` (`obs+pol`, ...): `compose` (the
    /// algebra's composition of the singles the mix has), `param_average`, `zero_shot`, or
    /// one single's own operator (`single_obs`, `single_pol`, `single_dyn`); and the arms
    /// that probe the held-out mix itself, `compose_fewshot` and `oracle_mixed` (and the
    /// vision kinds' `vision_oracle_obs`), as the protocol run builds them on that seed
    /// (`eval::protocol::deployed::deployed_arms`: the seed is fitted again, then the mix
    /// probed). `best_single` picks its single by scoring each in closed loop, so it is a
    /// result, not a correction: it runs inside `csa.evaluate`.
    fn correction(&self, py: Python<'_>, arm: &str, mix: &str) -> PyResult<PyCorrection> {
        let mask: Mask = mix.parse().map_err(errors::core)?;
        use csa_core::arms;
        let built = match arm {
            "zero_shot" => Ok(Correction::identity()),
            "compose" => arms::compose(&self.fits, mask).map(|a| a.correction),
            "param_average" => arms::param_average(&self.fits).map(|a| a.correction),
            "single_obs" => arms::single(&self.fits, Factor::Obs).map(|a| a.correction),
            "single_pol" => arms::single(&self.fits, Factor::Policy).map(|a| a.correction),
            "single_dyn" => arms::single(&self.fits, Factor::Dynamics).map(|a| a.correction),
            "compose_fewshot" | "oracle_mixed" | "vision_oracle_obs" => {
                let kind: csa_core::ArmKind = arm.parse().map_err(errors::core)?;
                let correction = py
                    .detach(|| {
                        eval::protocol::deployed::deployed_arms(
                            &self.protocol,
                            self.seed,
                            mask,
                            &[kind],
                        )
                        .map(|d| d.corrections[0].1.clone())
                    })
                    .map_err(errors::eval)?;
                Ok(correction)
            }
            "best_single" => {
                return Err(errors::ConfigError::new_err(
                    "arm \"best_single\" picks its single by scoring each in closed loop: it \
                     runs inside csa.evaluate; here: zero_shot, compose, param_average, \
                     single_obs, single_pol, single_dyn, compose_fewshot, oracle_mixed",
                ));
            }
            other => {
                return Err(errors::ConfigError::new_err(format!(
                    "no arm named {other:?}; here: zero_shot, compose, param_average, \
                     single_obs, single_pol, single_dyn, compose_fewshot, oracle_mixed"
                )));
            }
        };
        Ok(PyCorrection {
            inner: built.map_err(errors::core)?,
            arm: arm.to_owned(),
        })
    }
}

/// Fits one seed's single-factor operators exactly as that seed's protocol run does (the
/// scripted solver's exact-reset probes); the GIL is released while it runs.
#[pyfunction]
pub fn fit(py: Python<'_>, protocol: &PyProtocol, seed: u64) -> PyResult<PyFit> {
    let inner = protocol.inner.clone();
    let (resolved, fits) = py
        .detach(|| eval::protocol::pipeline::seed_fits(&inner, seed))
        .map_err(errors::eval)?;
    Ok(PyFit {
        protocol: inner,
        seed,
        resolved,
        fits,
    })
}

/// The task's scripted solver behind a Python callable: `solver(state_dict) -> action`,
/// `solver.reset()` at each episode's start.
#[pyclass(module = "csa._native", unsendable)]
#[derive(Debug)]
pub struct ScriptedSolver {
    solver: Box<dyn Solver>,
    template: TaskState,
}

#[pymethods]
impl ScriptedSolver {
    #[new]
    #[pyo3(signature = (task, control_mode, robot=None))]
    fn new(task: &str, control_mode: &str, robot: Option<&str>) -> PyResult<ScriptedSolver> {
        let mode = ControlMode::from_name(control_mode).map_err(errors::task)?;
        let robot = robot
            .map(tasks::RobotVariant::from_name)
            .transpose()
            .map_err(errors::task)?;
        let options = tasks::EnvOptions {
            control_mode: mode,
            robot,
            ..tasks::EnvOptions::default()
        };
        let mut env = tasks::Env::make(task, options).map_err(errors::task)?;
        let template = env.reset(0).map_err(errors::task)?;
        Ok(ScriptedSolver {
            solver: env.solver(),
            template,
        })
    }

    fn reset(&mut self) {
        self.solver.reset();
    }

    fn __call__<'py>(
        &mut self,
        py: Python<'py>,
        state: &Bound<'py, PyDict>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let state = obs::from_state_dict(state, &self.template)?;
        Ok(PyArray1::from_vec(py, self.solver.act(&state)))
    }
}

/// A Python callable as the closed loops' controller: called with the perceived state as a
/// `state_dict` (float64, exact), returning an action; its `reset()`, if it has one, is
/// called at the start of each episode. The first exception it raises ends the evaluation
/// and is raised again from `evaluate`.
struct PyController {
    policy: Py<PyAny>,
    failure: Arc<Mutex<Option<PyErr>>>,
}

impl std::fmt::Debug for PyController {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("PyController")
    }
}

impl MakeController for PyController {
    fn make(&self, env: &tasks::Env) -> Box<dyn Solver> {
        let policy = Python::attach(|py| {
            let policy = self.policy.clone_ref(py);
            if let Ok(reset) = policy.bind(py).getattr("reset")
                && let Err(e) = reset.call0()
            {
                self.fail(e);
            }
            policy
        });
        Box::new(PySolver {
            policy,
            mode: env.control_mode(),
            failure: self.failure.clone(),
        })
    }
}

impl PyController {
    fn fail(&self, error: PyErr) {
        let mut slot = self.failure.lock().unwrap_or_else(|p| p.into_inner());
        slot.get_or_insert(error);
    }
}

struct PySolver {
    policy: Py<PyAny>,
    mode: ControlMode,
    failure: Arc<Mutex<Option<PyErr>>>,
}

impl std::fmt::Debug for PySolver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("PySolver")
    }
}

impl PySolver {
    fn call(&self, state: &TaskState) -> PyResult<Vec<f64>> {
        Python::attach(|py| {
            let obs = obs::state_dict(py, state)?;
            let action = self.policy.bind(py).call1((obs,))?;
            let action = obs::action(&action)?;
            obs::check_action(self.mode, &action)
                .map_err(|e| PyValueError::new_err(e.to_string()))?;
            Ok(action)
        })
    }
}

impl Solver for PySolver {
    fn reset(&mut self) {}

    fn act(&mut self, state: &TaskState) -> Vec<f64> {
        let failed = self.failure.lock().map(|s| s.is_some()).unwrap_or(true);
        if !failed {
            match self.call(state) {
                Ok(action) => return action,
                Err(e) => {
                    let mut slot = self.failure.lock().unwrap_or_else(|p| p.into_inner());
                    slot.get_or_insert(e);
                }
            }
        }
        // A non-finite command fails the episode's step, which ends the evaluation; the
        // policy's own exception is then raised in its place.
        vec![f64::NAN; self.mode.action_dim()]
    }

    fn phase(&self) -> Phase {
        Phase::Approach
    }

    fn mode(&self) -> ControlMode {
        self.mode
    }
}

/// Runs `protocol`'s held-out mixes with `policy` (a Python callable, see
/// [`PyController`]) as the controller of every closed loop, every seed computed afresh,
/// into `<results>/<protocol>/<run>/` (`run` is `quick` for a quick protocol, else `main`):
/// the seed files, `summary.json`, `table.md`, `success.png`, ... as `csa run` writes them.
/// Returns `summary.json`'s text. The GIL is released except while the policy runs.
#[pyfunction]
#[pyo3(signature = (policy, protocol, results, run))]
pub fn evaluate(
    py: Python<'_>,
    policy: Py<PyAny>,
    protocol: &PyProtocol,
    results: PathBuf,
    run: String,
) -> PyResult<String> {
    let protocol = protocol.inner.clone();
    let failure = Arc::new(Mutex::new(None));
    let controller: Arc<dyn MakeController> = Arc::new(PyController {
        policy,
        failure: failure.clone(),
    });
    let work = Work::Run {
        protocol: protocol.clone(),
        run: run.clone(),
    };
    let outcome = py.detach(|| -> Result<String, eval::EvalError> {
        // Seeds another controller computed must not be resumed: always afresh.
        work.prepare(&results, true)?;
        let dir = ResultsDir::new(&results, protocol.id(), &run);
        for seed in protocol.seeds() {
            let kind = protocol.kind();
            let result = kind
                .run_seed_by(&protocol, seed, &protocol.held_out(), controller.clone())
                .ok_or_else(|| {
                    protocol.bad(
                        "kind",
                        format!(
                            "the {} kind's closed loops run a controller of its own (its \
                             learned policy), so evaluate cannot put another in them; evaluate \
                             a policy on a protocol of another kind",
                            kind.name()
                        ),
                    )
                })??;
            dir.write_seed(&result)?;
        }
        work.merge(&results)?;
        let path = dir.path().join("summary.json");
        std::fs::read_to_string(&path).map_err(|source| eval::EvalError::Io { path, source })
    });
    if let Some(error) = failure.lock().unwrap_or_else(|p| p.into_inner()).take() {
        return Err(error);
    }
    outcome.map_err(errors::eval)
}
