//! Observations: the task state `z` as the flat `state` vector (float32, its layout named
//! by [`state_layout`]), as the exact `state_dict` (float64, every field of
//! `tasks::TaskState`, so a policy, or the scripted solver behind `csa.ScriptedSolver`, sees
//! what a Rust controller sees), and the `state_dict` read back into a `TaskState`.

use numpy::{PyArray1, PyReadonlyArray1};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use tasks::{ObjectState, TaskState};

/// The flat `state` observation's entries in order: a name and its length. Objects follow
/// the task's fixed order; the goal comes last, for the tasks that have one.
pub fn state_layout(template: &TaskState) -> Vec<(String, usize)> {
    let mut layout = vec![
        ("qpos".to_owned(), 9),
        ("qvel".to_owned(), 7),
        ("tcp_pose".to_owned(), 7),
        ("tcp_vel".to_owned(), 6),
    ];
    for object in &template.objects {
        layout.push((format!("{}_pose", object.name), 7));
        layout.push((format!("{}_half_size", object.name), 3));
        layout.push((format!("{}_touching", object.name), 1));
    }
    if template.goal.is_some() {
        layout.push(("goal_pos".to_owned(), 3));
    }
    layout
}

/// The flat `state` vector of `state` (in [`state_layout`]'s order), in float64; the
/// environment hands it out as float32.
pub fn flat_state(state: &TaskState) -> Vec<f64> {
    let mut out = Vec::with_capacity(64);
    out.extend_from_slice(&state.arm_qpos);
    out.extend_from_slice(&state.fingers);
    out.extend_from_slice(&state.arm_qvel);
    out.extend_from_slice(&state.tcp_pos);
    out.extend_from_slice(&state.tcp_quat);
    out.extend_from_slice(&state.tcp_vel);
    for object in &state.objects {
        out.extend_from_slice(&object.pos);
        out.extend_from_slice(&object.quat);
        out.extend_from_slice(&object.half_size);
        out.push(f64::from(u8::from(object.touching)));
    }
    if let Some(goal) = state.goal {
        out.extend_from_slice(&goal);
    }
    out
}

fn array<'py>(py: Python<'py>, values: &[f64]) -> Bound<'py, PyArray1<f64>> {
    PyArray1::from_slice(py, values)
}

/// `state` as the `state_dict` observation: float64 arrays, one per `TaskState` field, the
/// objects by name.
pub fn state_dict<'py>(py: Python<'py>, state: &TaskState) -> PyResult<Bound<'py, PyDict>> {
    let dict = PyDict::new(py);
    dict.set_item("tcp_pos", array(py, &state.tcp_pos))?;
    dict.set_item("tcp_quat", array(py, &state.tcp_quat))?;
    dict.set_item("tcp_yaw", array(py, &[state.tcp_yaw]))?;
    dict.set_item("fingers", array(py, &state.fingers))?;
    dict.set_item("arm_qpos", array(py, &state.arm_qpos))?;
    dict.set_item("arm_qvel", array(py, &state.arm_qvel))?;
    dict.set_item("tcp_vel", array(py, &state.tcp_vel))?;
    let objects = PyDict::new(py);
    for object in &state.objects {
        let o = PyDict::new(py);
        o.set_item("pos", array(py, &object.pos))?;
        o.set_item("quat", array(py, &object.quat))?;
        o.set_item("yaw", array(py, &[object.yaw]))?;
        o.set_item("half_size", array(py, &object.half_size))?;
        o.set_item(
            "touching",
            array(py, &[f64::from(u8::from(object.touching))]),
        )?;
        objects.set_item(object.name, o)?;
    }
    dict.set_item("objects", objects)?;
    if let Some(goal) = state.goal {
        dict.set_item("goal", array(py, &goal))?;
    }
    let steps = PyArray1::from_slice(py, &[state.elapsed_steps as i64]);
    dict.set_item("elapsed_steps", steps)?;
    Ok(dict)
}

fn field<const N: usize>(dict: &Bound<'_, PyDict>, name: &str) -> PyResult<[f64; N]> {
    let value = dict
        .get_item(name)?
        .ok_or_else(|| PyValueError::new_err(format!("state_dict has no `{name}`")))?;
    let values: Vec<f64> = match value.extract::<PyReadonlyArray1<'_, f64>>() {
        Ok(array) => array.as_slice()?.to_vec(),
        Err(_) => value.extract()?,
    };
    values.try_into().map_err(|v: Vec<f64>| {
        PyValueError::new_err(format!(
            "state_dict `{name}` has {} entries, expected {N}",
            v.len()
        ))
    })
}

/// A `state_dict` read back into the task state, the object names (which the solvers look
/// up) taken from `template`, a state of the same task.
pub fn from_state_dict(dict: &Bound<'_, PyDict>, template: &TaskState) -> PyResult<TaskState> {
    let objects_dict = dict
        .get_item("objects")?
        .ok_or_else(|| PyValueError::new_err("state_dict has no `objects`"))?;
    let objects_dict = objects_dict.cast::<PyDict>()?;
    let mut objects = Vec::with_capacity(template.objects.len());
    for object in &template.objects {
        let o = objects_dict.get_item(object.name)?.ok_or_else(|| {
            PyValueError::new_err(format!("state_dict has no object `{}`", object.name))
        })?;
        let o = o.cast::<PyDict>()?;
        let [yaw] = field::<1>(o, "yaw")?;
        let [touching] = field::<1>(o, "touching")?;
        objects.push(ObjectState {
            name: object.name,
            pos: field(o, "pos")?,
            quat: field(o, "quat")?,
            yaw,
            half_size: field(o, "half_size")?,
            touching: touching != 0.0,
        });
    }
    let goal = match (template.goal, dict.get_item("goal")?) {
        (Some(_), Some(_)) => Some(field::<3>(dict, "goal")?),
        (Some(_), None) => return Err(PyValueError::new_err("state_dict has no `goal`")),
        (None, _) => None,
    };
    let elapsed_steps = match dict.get_item("elapsed_steps")? {
        Some(v) => match v.extract::<PyReadonlyArray1<'_, i64>>() {
            Ok(a) => a.as_slice()?.first().copied().unwrap_or(0),
            Err(_) => v.extract::<i64>()?,
        },
        None => 0,
    };
    let [tcp_yaw] = field::<1>(dict, "tcp_yaw")?;
    Ok(TaskState {
        tcp_pos: field(dict, "tcp_pos")?,
        tcp_quat: field(dict, "tcp_quat")?,
        tcp_yaw,
        fingers: field(dict, "fingers")?,
        arm_qpos: field(dict, "arm_qpos")?,
        arm_qvel: field(dict, "arm_qvel")?,
        tcp_vel: field(dict, "tcp_vel")?,
        objects,
        goal,
        elapsed_steps: usize::try_from(elapsed_steps.max(0)).unwrap_or(0),
    })
}

/// An action from Python as float64 entries: a 1-D array of any float dtype, or a
/// sequence of numbers. Its length and finiteness are checked where it is used.
pub fn action(value: &Bound<'_, PyAny>) -> PyResult<Vec<f64>> {
    if let Ok(array) = value.extract::<PyReadonlyArray1<'_, f64>>() {
        return Ok(array.as_slice()?.to_vec());
    }
    let numpy = value.py().import("numpy")?;
    let converted = numpy.call_method1("asarray", (value, "float64"))?;
    let ndim: usize = converted.getattr("ndim")?.extract()?;
    if ndim != 1 {
        let shape = converted.getattr("shape")?.str()?.to_string();
        return Err(PyValueError::new_err(format!(
            "an action is a 1-D array, got shape {shape}"
        )));
    }
    let array = converted.extract::<PyReadonlyArray1<'_, f64>>()?;
    Ok(array.as_slice()?.to_vec())
}

/// Checks an action's length and entries for `mode`, with the `tasks` error's message.
pub fn check_action(mode: tasks::ControlMode, action: &[f64]) -> Result<(), tasks::TaskError> {
    if action.len() != mode.action_dim() {
        return Err(tasks::TaskError::ActionLength {
            mode: mode.name(),
            expected: mode.action_dim(),
            actual: action.len(),
        });
    }
    if let Some((index, &value)) = action.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(tasks::TaskError::NonFiniteAction { index, value });
    }
    Ok(())
}
