//! Every Rust error as a Python exception carrying the Rust message (its whole chain):
//! configuration mistakes (a task, control mode, robot, mask or ShiftSpec field that does not
//! exist or is out of range, a bad protocol config) are [`ConfigError`], a `ValueError`; an
//! action of the wrong length or with a NaN is a plain `ValueError`; MuJoCo's own failures
//! (loading, stepping, divergence) are [`MujocoError`]; the rest is [`CsaError`]. MuJoCo
//! never ends the interpreter: the `mujoco` crate turns its errors into values, which end
//! here.

use pyo3::PyErr;
use pyo3::create_exception;
use pyo3::exceptions::{PyRuntimeError, PyValueError};

create_exception!(
    _native,
    CsaError,
    PyRuntimeError,
    "A simulation, fit or protocol error from the Rust workspace (its message is the Rust error's chain)."
);
create_exception!(
    _native,
    MujocoError,
    CsaError,
    "MuJoCo failed (a diverged or failed step, a bad scene): the episode must be reset."
);
create_exception!(
    _native,
    ConfigError,
    PyValueError,
    "A name or value that does not exist or is out of range: a task id, control mode, robot, mask, ShiftSpec field or protocol config."
);

/// A `tasks` error as its Python exception.
pub fn task(error: tasks::TaskError) -> PyErr {
    use tasks::TaskError as E;
    let message = eval::error_chain(&error);
    match error {
        E::Mujoco(_) => MujocoError::new_err(message),
        E::UnknownTask { .. } | E::UnknownRobot { .. } | E::UnknownControlMode { .. } => {
            ConfigError::new_err(message)
        }
        E::ActionLength { .. } | E::NonFiniteAction { .. } => PyValueError::new_err(message),
        _ => CsaError::new_err(message),
    }
}

/// A `csa-core` error (a ShiftSpec, a mask, a fit) as its Python exception.
pub fn core(error: csa_core::CsaError) -> PyErr {
    use csa_core::CsaError as E;
    let message = eval::error_chain(&error);
    match error {
        E::Toml { .. }
        | E::UnknownFactor { .. }
        | E::UnknownField { .. }
        | E::EmptyFactor { .. }
        | E::NonFinite { .. }
        | E::NonPositive { .. }
        | E::InvalidRange { .. }
        | E::NegativeDelay { .. }
        | E::ConflictingFields { .. }
        | E::NotInvertible { .. }
        | E::InvalidField { .. }
        | E::UnknownMask { .. }
        | E::HeldOutMask { .. } => ConfigError::new_err(message),
        _ => CsaError::new_err(message),
    }
}

/// An `eval` error (a protocol config, a run) as its Python exception.
pub fn eval(error: eval::EvalError) -> PyErr {
    use eval::EvalError as E;
    match error {
        E::Simulation(e) => task(e),
        E::Fit(e) => core(e),
        E::ConfigSyntax { .. } | E::Spec { .. } | E::Config { .. } => {
            ConfigError::new_err(eval::error_chain(&error))
        }
        other => CsaError::new_err(eval::error_chain(&other)),
    }
}
