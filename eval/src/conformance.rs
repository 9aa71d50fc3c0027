//! Conformance against recorded ManiSkill responses (`csa conformance`): each record gives a
//! task, a control mode, a reset seed, the robot's start configuration `q0`, a few actions,
//! and the robot qpos and TCP pose ManiSkill reached after each control step. We replay the
//! same `q0` and actions and report, per (mode, kind), how far our arm ends up.
//!
//! The objects are moved out of the arm's reach first: the records were taken without contact,
//! and our episode sampler places the cube elsewhere than ManiSkill's does.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

use mujoco::Model;
use serde::{Deserialize, Serialize};
use tasks::kinematics::ARM_DOF;
use tasks::{ControlMode, Env, EnvOptions, TaskError, task_entry};

use crate::EvalError;

/// A reference file (`tests/data/maniskill_pickcube_response.json`).
#[derive(Debug, Clone, Deserialize)]
pub struct ReferenceFile {
    /// Where the responses were recorded (simulator, version, settings).
    pub source: String,
    pub records: Vec<Record>,
}

/// One recorded response.
#[derive(Debug, Clone, Deserialize)]
pub struct Record {
    pub task: String,
    pub mode: String,
    pub reset_seed: u64,
    /// What the actions are like (`small`, `large`).
    pub kind: String,
    /// 7 arm joints + 2 fingers.
    pub q0: Vec<f64>,
    pub actions: Vec<Vec<f64>>,
    /// Robot qpos after each action.
    pub qpos: Vec<Vec<f64>>,
    /// TCP position (world) after each action.
    pub tcp_pos: Vec<[f64; 3]>,
}

/// Our response to one record.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RecordResult {
    pub mode: String,
    pub kind: String,
    pub reset_seed: u64,
    /// Largest arm joint error after the first action (rad).
    pub joint_err_step1: f64,
    /// Largest arm joint error over all steps (rad).
    pub joint_err: f64,
    /// Largest TCP position error over all steps (mm).
    pub tcp_err_mm: f64,
    /// Largest finger position error over all steps (mm).
    pub finger_err_mm: f64,
}

/// The worst case of one (mode, kind) group.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Group {
    pub mode: String,
    pub kind: String,
    pub n: usize,
    pub max_joint_err_step1: f64,
    pub max_joint_err: f64,
    pub max_tcp_err_mm: f64,
    pub max_finger_err_mm: f64,
}

/// Every group, in (mode, kind) order.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    pub groups: Vec<Group>,
    pub records: Vec<RecordResult>,
}

/// Reads a reference file; errors name the file and what is wrong.
pub fn read_reference(path: &Path) -> Result<ReferenceFile, EvalError> {
    let text = std::fs::read_to_string(path).map_err(EvalError::io(path))?;
    let file: ReferenceFile =
        serde_json::from_str(&text).map_err(EvalError::encode(path, "reference JSON"))?;
    for (i, r) in file.records.iter().enumerate() {
        let bad = |field: &str, reason: String| EvalError::Config {
            file: path.to_path_buf(),
            field: format!("records[{i}].{field}"),
            reason,
        };
        let mode = ControlMode::from_name(&r.mode).map_err(|e| bad("mode", e.to_string()))?;
        if r.q0.len() != ARM_DOF + 2 {
            return Err(bad("q0", format!("has {} entries, expected 9", r.q0.len())));
        }
        if let Some(a) = r.actions.iter().find(|a| a.len() != mode.action_dim()) {
            return Err(bad(
                "actions",
                format!(
                    "an action has {} entries, {} takes {}",
                    a.len(),
                    r.mode,
                    mode.action_dim()
                ),
            ));
        }
        if r.qpos.len() != r.actions.len() || r.tcp_pos.len() != r.actions.len() {
            return Err(bad(
                "qpos",
                "qpos and tcp_pos need one entry per action".into(),
            ));
        }
        if let Some(q) = r.qpos.iter().find(|q| q.len() != ARM_DOF + 2) {
            return Err(bad(
                "qpos",
                format!("an entry has {} values, expected 9", q.len()),
            ));
        }
    }
    Ok(file)
}

/// Edits a freshly loaded scene before a replay (e.g. other solver settings); `None` keeps the
/// scene as it is.
pub type SceneEdit<'a> = Option<&'a (dyn Fn(&mut Model) -> Result<(), TaskError> + Sync)>;

/// A task's scene, loaded as its robot variant and changed by `edit`.
pub fn load_scene(task: &str, edit: SceneEdit<'_>) -> Result<Arc<Model>, EvalError> {
    let mut model = task_entry(task)?.load_model()?;
    if let Some(edit) = edit {
        edit(&mut model)?;
    }
    Ok(Arc::new(model))
}

/// Replays one record from its `q0`, on `scene` (the record's task, see [`load_scene`]).
pub fn replay(record: &Record, scene: Arc<Model>) -> Result<RecordResult, EvalError> {
    let sim_err = EvalError::Simulation;
    let mode = ControlMode::from_name(&record.mode).map_err(sim_err)?;
    let mut env = Env::with_model(
        &record.task,
        scene,
        EnvOptions {
            control_mode: mode,
            robot_init_qpos_noise: 0.0,
            max_episode_steps: Some(record.actions.len() + 1),
            robot: None,
        },
    )
    .map_err(sim_err)?;
    env.reset(record.reset_seed).map_err(sim_err)?;
    let q0: [f64; ARM_DOF + 2] = record.q0[..].try_into().expect("validated length");
    env.place_robot(&q0).map_err(sim_err)?;
    env.park_objects().map_err(sim_err)?;
    let mut out = RecordResult {
        mode: record.mode.clone(),
        kind: record.kind.clone(),
        reset_seed: record.reset_seed,
        joint_err_step1: 0.0,
        joint_err: 0.0,
        tcp_err_mm: 0.0,
        finger_err_mm: 0.0,
    };
    for (step, action) in record.actions.iter().enumerate() {
        env.step(action).map_err(sim_err)?;
        let arm = env.sim().arm_qpos();
        let fingers = env.sim().finger_qpos();
        let want = &record.qpos[step];
        let joint = (0..ARM_DOF)
            .map(|i| (arm[i] - want[i]).abs())
            .fold(0.0, f64::max);
        let finger = (0..2)
            .map(|i| (fingers[i] - want[ARM_DOF + i]).abs())
            .fold(0.0, f64::max);
        let tcp = env.sim().tcp_pose().translation.vector;
        let tcp_err = (tcp - nalgebra::Vector3::from(record.tcp_pos[step])).norm();
        if step == 0 {
            out.joint_err_step1 = joint;
        }
        out.joint_err = out.joint_err.max(joint);
        out.tcp_err_mm = out.tcp_err_mm.max(1e3 * tcp_err);
        out.finger_err_mm = out.finger_err_mm.max(1e3 * finger);
    }
    Ok(out)
}

/// Replays every record and groups the worst cases by (mode, kind).
pub fn run(file: &ReferenceFile) -> Result<Report, EvalError> {
    run_with(file, None)
}

/// [`run`] on scenes changed by `edit`.
pub fn run_with(file: &ReferenceFile, edit: SceneEdit<'_>) -> Result<Report, EvalError> {
    // One load per task: every replay of it shares the scene.
    let mut scenes: BTreeMap<&str, Arc<Model>> = BTreeMap::new();
    let mut records = Vec::with_capacity(file.records.len());
    for r in &file.records {
        let scene = match scenes.get(r.task.as_str()) {
            Some(scene) => scene.clone(),
            None => {
                let scene = load_scene(&r.task, edit)?;
                scenes.insert(&r.task, scene.clone());
                scene
            }
        };
        records.push(replay(r, scene)?);
    }
    let mut groups: BTreeMap<(String, String), Group> = BTreeMap::new();
    for r in &records {
        let g = groups
            .entry((r.mode.clone(), r.kind.clone()))
            .or_insert_with(|| Group {
                mode: r.mode.clone(),
                kind: r.kind.clone(),
                n: 0,
                max_joint_err_step1: 0.0,
                max_joint_err: 0.0,
                max_tcp_err_mm: 0.0,
                max_finger_err_mm: 0.0,
            });
        g.n += 1;
        g.max_joint_err_step1 = g.max_joint_err_step1.max(r.joint_err_step1);
        g.max_joint_err = g.max_joint_err.max(r.joint_err);
        g.max_tcp_err_mm = g.max_tcp_err_mm.max(r.tcp_err_mm);
        g.max_finger_err_mm = g.max_finger_err_mm.max(r.finger_err_mm);
    }
    Ok(Report {
        groups: groups.into_values().collect(),
        records,
    })
}

impl Report {
    /// A Markdown table, one row per group.
    pub fn table(&self) -> String {
        let mut out = String::from(
            "| mode | kind | n | max joint err, step 1 (rad) | max joint err (rad) | max TCP err (mm) | max finger err (mm) |\n|---|---|---|---|---|---|---|\n",
        );
        for g in &self.groups {
            out.push_str(&format!(
                "| {} | {} | {} | {:.4} | {:.4} | {:.1} | {:.1} |\n",
                g.mode,
                g.kind,
                g.n,
                g.max_joint_err_step1,
                g.max_joint_err,
                g.max_tcp_err_mm,
                g.max_finger_err_mm
            ));
        }
        out
    }

    /// The group of (mode, kind), if the reference has one.
    pub fn group(&self, mode: &str, kind: &str) -> Option<&Group> {
        self.groups
            .iter()
            .find(|g| g.mode == mode && g.kind == kind)
    }
}
