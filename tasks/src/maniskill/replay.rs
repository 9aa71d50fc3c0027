//! Open-loop replay of recorded ManiSkill episodes on our scenes, and the typed report of
//! how far ours ends up from ManiSkill's recorded states.

use std::borrow::Cow;
use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::TaskError;
use crate::controller::{ControlMode, Controller, JointTargets, RotationConvention};
use crate::error::{TrajectoryFileError, TrajectoryProblem};
use crate::kinematics::{ARM_DOF, ArmChain};
use crate::registry::task_entry;
use crate::reward::{ManiskillReward, RewardMode};
use crate::sim::Sim;
use crate::state::isometry;

use super::read::{Episode, TrajectoryFile};
use super::scene::{
    PegEpisodeSizes, SceneHandles, TaskMap, UnmappedField, episode_model, unmapped_fields,
};

/// How the TCP positions are compared (the report carries it, so a reader need not guess).
pub const TCP_METHOD: &str = "ManiSkill's TCP is not recorded in env_states: it is our forward \
    kinematics (kinematics::ArmChain::panda at the recorded root pose) of the 7 recorded arm \
    joint positions, checked against the tcp_pose of ManiSkill's own observations \
    (fk_check_max_mm); ours is the same forward kinematics of our joints. Joint positions are \
    compared as well (joints_max_rad).";

/// One distance over an episode's steps 1..=T (mm).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Divergence {
    pub mean_mm: f64,
    pub max_mm: f64,
    /// The step (1-based) of the largest distance.
    pub max_step: usize,
    /// At the last step.
    pub final_mm: f64,
    /// Per step, 1..=T.
    pub per_step_mm: Vec<f64>,
}

impl Divergence {
    fn of(per_step_mm: Vec<f64>) -> Divergence {
        let n = per_step_mm.len().max(1) as f64;
        let (max_step, max_mm) = argmax(&per_step_mm);
        Divergence {
            mean_mm: per_step_mm.iter().sum::<f64>() / n,
            max_mm,
            max_step,
            final_mm: per_step_mm.last().copied().unwrap_or(0.0),
            per_step_mm,
        }
    }
}

/// The 1-based index and value of the largest entry (0 and 0 when empty or all zero).
fn argmax(values: &[f64]) -> (usize, f64) {
    let mut best = (0, 0.0);
    for (i, &v) in values.iter().enumerate() {
        if v > best.1 {
            best = (i + 1, v);
        }
    }
    best
}

/// One object's position divergence.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectDivergence {
    /// The recorded actor's name (ours has the same).
    pub name: Cow<'static, str>,
    pub divergence: Divergence,
}

/// Our ManiSkill 3.0.1 rewards on the recorded states against the recorded rewards.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RewardAgreement {
    pub mode: RewardMode,
    /// max_t |ours(state t + 1) − recorded reward t|: the recorded reward is that of the
    /// state the action led to.
    pub max_abs_error: f64,
    pub mean_abs_error: f64,
    /// The step (1-based) of the largest error.
    pub worst_step: usize,
    /// The same against state t (one row early), to show the alignment.
    pub max_abs_error_one_row_early: f64,
    /// Steps whose reward is off only by the grasp flag: ours misses by more than 1e-4 and
    /// the other flag matches. Our grasp test reads MuJoCo's contact forces on the recorded
    /// state, not PhysX's, which the state does not carry.
    pub grasp_flag_steps: usize,
    /// max |ours − recorded| over the other steps (those the grasp flag does not explain).
    pub max_abs_error_other_steps: f64,
}

/// The reward error below which a step counts as matching, for [`RewardAgreement`]'s
/// `grasp_flag_steps` (float32 storage alone gives under 1e-6).
const GRASP_EXPLAINED: f64 = 1e-4;

/// One episode's replay.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeReplay {
    /// The HDF5 group, `traj_<i>`.
    pub episode: String,
    pub seed: Option<u64>,
    pub steps: usize,
    /// ManiSkill's recorded `success`: at some step, the first step, at the last step.
    pub success_there: bool,
    pub success_step_there: Option<usize>,
    pub final_success_there: bool,
    /// Our task's success test on our replayed states.
    pub success_here: bool,
    pub success_step_here: Option<usize>,
    pub final_success_here: bool,
    /// ManiSkill 3.0.1's success test ([`crate::reward`]) on our replayed states: differs
    /// from ours only for PegInsertionSide (one-sided depth bound).
    pub maniskill_success_step_here: Option<usize>,
    pub tcp: Divergence,
    pub objects: Vec<ObjectDivergence>,
    /// Largest |our joint − recorded joint| over the arm joints and steps (rad).
    pub joints_max_rad: f64,
    /// Largest distance between our FK of the recorded joints and ManiSkill's recorded
    /// `tcp_pose` observation (mm), over rows 0..=T.
    pub fk_check_max_mm: Option<f64>,
    /// Distance of the recorded robot root from our base (mm).
    pub root_offset_mm: f64,
    pub rewards: RewardAgreement,
    /// PickCube's recorded `is_grasped` observation against our grasp test on the recorded
    /// states: rows that disagree, of T.
    pub grasp_flag_mismatches: Option<usize>,
    /// PegInsertionSide's sizes, read from the observations and set into our scene.
    pub peg_sizes: Option<PegEpisodeSizes>,
}

/// A whole file's replay.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReplayReport {
    pub file: PathBuf,
    pub task: String,
    pub tcp_method: Cow<'static, str>,
    /// Recorded fields with no counterpart here (from the first episode).
    pub unmapped: Vec<UnmappedField>,
    pub episodes: Vec<EpisodeReplay>,
}

impl ReplayReport {
    /// The report as JSON.
    pub fn to_json(&self) -> Result<String, serde_json::Error> {
        serde_json::to_string_pretty(self)
    }

    /// A plain-text table, one line per episode.
    pub fn table(&self) -> String {
        let step = |s: Option<usize>| s.map_or("-".to_string(), |v| v.to_string());
        let mut out = format!(
            "{}\n{:<8} {:>4} {:>5} {:>11} {:>11} {:>9} {:>21} {:>21} {:>9} {:>6}\n",
            self.task,
            "episode",
            "seed",
            "steps",
            "succ there",
            "succ here",
            "MS rule",
            "TCP mean/max mm",
            "object mean/max mm",
            "reward err",
            "grasp"
        );
        for e in &self.episodes {
            let (obj_mean, obj_max) = e.objects.iter().fold((0.0_f64, 0.0_f64), |(a, b), o| {
                (a.max(o.divergence.mean_mm), b.max(o.divergence.max_mm))
            });
            out += &format!(
                "{:<8} {:>4} {:>5} {:>11} {:>11} {:>9} {:>21} {:>21} {:>9.2e} {:>6}\n",
                e.episode,
                e.seed.map_or("-".to_string(), |s| s.to_string()),
                e.steps,
                format!("{} @{}", e.success_there, step(e.success_step_there)),
                format!("{} @{}", e.success_here, step(e.success_step_here)),
                format!("@{}", step(e.maniskill_success_step_here)),
                format!("{:.1} / {:.1}", e.tcp.mean_mm, e.tcp.max_mm),
                format!("{obj_mean:.1} / {obj_max:.1}"),
                e.rewards.max_abs_error,
                e.rewards.grasp_flag_steps,
            );
        }
        out += "succ: recorded `success` there, our task's test here, at its first step; MS rule: \
                ManiSkill 3.0.1's success test on our states; reward err: max |our \
                normalized_dense reward on the recorded state − recorded reward|; grasp: steps \
                whose reward is off only by the grasp flag\n";
        out += &format!("TCP: {}\n", self.tcp_method);
        for u in &self.unmapped {
            out += &format!("not set: {}: {}\n", u.field, u.why);
        }
        out
    }
}

/// Replays every episode of `file` (see [`replay_episode`]), on up to `threads` threads (each
/// episode has its own scene, so the report is the same at any count; `0` is every core).
pub fn replay(file: &TrajectoryFile, threads: usize) -> Result<ReplayReport, TaskError> {
    let map = TaskMap::of(file)?;
    use rayon::prelude::*;
    let replay_all = || {
        file.episodes
            .par_iter()
            .map(|e| replay_episode(file, e))
            .collect::<Result<Vec<_>, _>>()
    };
    // A pool of `threads` (rayon's 0 is one per core); without one, the caller's pool.
    let episodes = match rayon::ThreadPoolBuilder::new().num_threads(threads).build() {
        Ok(pool) => pool.install(replay_all),
        Err(_) => replay_all(),
    }?;
    Ok(ReplayReport {
        file: file.path.clone(),
        task: map.name.to_string(),
        tcp_method: TCP_METHOD.into(),
        unmapped: file
            .episodes
            .first()
            .map(|e| unmapped_fields(map, e))
            .unwrap_or_default(),
        episodes,
    })
}

/// One episode's scene, ready to replay or to take recorded states.
#[derive(Debug)]
pub struct EpisodeScene {
    pub sim: Sim,
    pub controller: Controller,
    pub reward: ManiskillReward,
    handles: SceneHandles,
    task: Box<dyn crate::Task>,
}

impl EpisodeScene {
    /// Our scene for `episode` of `file`, at its recorded initial state. Checks that the
    /// episode is the file's task's and that its actions fit its controller.
    pub fn new(file: &TrajectoryFile, episode: &Episode) -> Result<EpisodeScene, TaskError> {
        let map = TaskMap::of(file)?;
        map.check(file, episode)?;
        let err = |field: &str, problem| {
            TaskError::from(TrajectoryFileError {
                file: file.path.clone(),
                episode: Some(episode.group.clone()),
                field: field.to_string(),
                problem,
            })
        };
        let mode = ControlMode::from_name(&episode.control_mode).map_err(|_| {
            err(
                "control_mode",
                TrajectoryProblem::Unsupported {
                    value: episode.control_mode.clone(),
                    supported: ControlMode::ALL.map(ControlMode::name).join(", "),
                },
            )
        })?;
        if let Some(row) = episode.actions.first()
            && row.len() != mode.action_dim()
        {
            return Err(err(
                "actions",
                TrajectoryProblem::ActionWidth {
                    mode: mode.name(),
                    expected: mode.action_dim(),
                    actual: row.len(),
                },
            ));
        }
        for (row, action) in episode.actions.iter().enumerate() {
            if let Some((column, &value)) = action.iter().enumerate().find(|(_, v)| !v.is_finite())
            {
                return Err(err(
                    "actions",
                    TrajectoryProblem::NonFinite { row, column, value },
                ));
            }
        }
        let entry = task_entry(map.name)?;
        let (model, sizes) = episode_model(entry, map, file, episode)?;
        let sim = Sim::new(model.clone())?;
        let task = (entry.build)(&model)?;
        // A ManiSkill file's actions mean what they meant there (ManiSkill's rotation sign).
        let controller = Controller::new(mode, sim.arm_chain())
            .with_rotation_convention(RotationConvention::ManiSkill);
        let reward = ManiskillReward::new(map.name, &model)?;
        let handles = SceneHandles::resolve(map, &model, sizes)?;
        let mut scene = EpisodeScene {
            sim,
            controller,
            reward,
            handles,
            task,
        };
        scene.set_recorded_state(episode, 0)?;
        Ok(scene)
    }

    /// Puts recorded row `t` of `episode` into the scene. For t ≥ 1 the drive targets are
    /// those of action t − 1, which led to the state (a closed gripper then presses on what
    /// it holds, as it did in ManiSkill); for row 0 the recorded joints.
    pub fn set_recorded_state(&mut self, episode: &Episode, t: usize) -> Result<(), TaskError> {
        let targets = match t {
            0 => None,
            _ => {
                let q = arm(&episode.robot[t - 1].qpos);
                Some(self.controller.targets(&episode.actions[t - 1], &q)?)
            }
        };
        self.handles.set_state(&mut self.sim, episode, t, targets)
    }

    /// Our task's success test on the current state.
    pub fn success(&self) -> bool {
        self.task.evaluate(&self.sim).success
    }

    /// One control step with `action` through our controller.
    pub fn step(&mut self, action: &[f64]) -> Result<JointTargets, TaskError> {
        let targets = self.controller.targets(action, &self.sim.arm_qpos())?;
        self.sim.control_step(&targets)?;
        Ok(targets)
    }
}

/// Our ManiSkill reward of one recorded state.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct StateReward {
    /// With our grasp test on the state.
    pub reward: f64,
    /// Our grasp test (false for PushCube, which has none).
    pub is_grasped: bool,
    /// Had the grasp test said the opposite: the grasp flag is the one input that our
    /// simulator computes from contact forces, which a recorded state does not carry.
    pub reward_other_grasp: f64,
}

/// Our ManiSkill reward (`mode`) on each recorded state of `episode`, rows 0..=T.
pub fn rewards_on_recorded_states(
    file: &TrajectoryFile,
    episode: &Episode,
    mode: RewardMode,
) -> Result<Vec<StateReward>, TaskError> {
    let mut scene = EpisodeScene::new(file, episode)?;
    (0..=episode.len())
        .map(|t| {
            scene.set_recorded_state(episode, t)?;
            let info = scene.reward.evaluate(&scene.sim);
            let other = scene
                .reward
                .evaluate_with_grasp(&scene.sim, Some(!info.is_grasped));
            Ok(StateReward {
                reward: scene.reward.reward_of(&info, mode),
                is_grasped: info.is_grasped,
                reward_other_grasp: scene.reward.reward_of(&other, mode),
            })
        })
        .collect()
}

fn arm(q: &[f64; 9]) -> [f64; ARM_DOF] {
    std::array::from_fn(|i| q[i])
}

fn mm(a: nalgebra::Vector3<f64>, b: nalgebra::Vector3<f64>) -> f64 {
    1e3 * (a - b).norm()
}

/// Replays `episode` open loop: our scene set to its recorded initial state (robot joints,
/// objects, goal; PegInsertionSide's sizes), its actions through our controller of its
/// control mode, and after every step our state against the recorded one.
pub fn replay_episode(
    file: &TrajectoryFile,
    episode: &Episode,
) -> Result<EpisodeReplay, TaskError> {
    let map = TaskMap::of(file)?;
    let mut scene = EpisodeScene::new(file, episode)?;
    let base = scene.sim.base_pose();
    let root = &episode.robot[0];
    let root_offset_mm = mm(
        base.translation.vector,
        nalgebra::Vector3::from(root.root_pos),
    );
    let recorded_tcp = |t: usize| {
        let r = &episode.robot[t];
        ArmChain::panda(isometry(r.root_pos, r.root_quat))
            .fk(&arm(&r.qpos))
            .translation
            .vector
    };
    let fk_check_max_mm = episode.obs.as_ref().map(|obs| {
        (0..=episode.len())
            .map(|t| {
                let o = &obs[t][map.tcp_obs..map.tcp_obs + 3];
                mm(recorded_tcp(t), nalgebra::Vector3::new(o[0], o[1], o[2]))
            })
            .fold(0.0_f64, f64::max)
    });
    let mode = RewardMode::NormalizedDense;
    let mut tcp = Vec::with_capacity(episode.len());
    let mut objects: Vec<Vec<f64>> = vec![Vec::new(); map.objects.len()];
    let mut joints_max_rad = 0.0_f64;
    let mut ours = Vec::new();
    let mut maniskill_rule = Vec::new();
    for (t, action) in episode.actions.iter().enumerate() {
        scene.step(action)?;
        ours.push(scene.success());
        maniskill_rule.push(scene.reward.evaluate(&scene.sim).success);
        let row = t + 1;
        tcp.push(mm(
            scene.sim.tcp_pose().translation.vector,
            recorded_tcp(row),
        ));
        let q = scene.sim.arm_qpos();
        for (i, &qi) in q.iter().enumerate() {
            joints_max_rad = joints_max_rad.max((qi - episode.robot[row].qpos[i]).abs());
        }
        for (k, (actor, body)) in scene.handles.objects.iter().enumerate() {
            let (p, _) = scene.sim.free_body_pose(body);
            let rec = episode.actors[*actor][row].pos;
            objects[k].push(mm(p.into(), rec.into()));
        }
    }
    let first = |v: &[bool]| v.iter().position(|&s| s).map(|t| t + 1);
    let recorded = rewards_on_recorded_states(file, episode, mode)?;
    let errors: Vec<f64> = (0..episode.len())
        .map(|t| (recorded[t + 1].reward - episode.rewards[t]).abs())
        .collect();
    let early = (0..episode.len())
        .map(|t| (recorded[t].reward - episode.rewards[t]).abs())
        .fold(0.0_f64, f64::max);
    let grasp_explains = |t: usize| {
        let r = &recorded[t + 1];
        let rec = episode.rewards[t];
        (r.reward - rec).abs() > GRASP_EXPLAINED
            && (r.reward_other_grasp - rec).abs() <= GRASP_EXPLAINED
    };
    let grasp_flag_steps = (0..episode.len()).filter(|&t| grasp_explains(t)).count();
    let max_abs_error_other_steps = (0..episode.len())
        .filter(|&t| !grasp_explains(t))
        .map(|t| errors[t])
        .fold(0.0_f64, f64::max);
    let (worst, max_abs_error) = argmax(&errors);
    let grasp_flag_mismatches = grasp_mismatches(file, episode, map)?;
    Ok(EpisodeReplay {
        episode: episode.group.clone(),
        seed: episode.seed,
        steps: episode.len(),
        success_there: episode.success.iter().any(|&s| s),
        success_step_there: episode.success_step(),
        final_success_there: episode.success.last().copied().unwrap_or(false),
        success_here: ours.iter().any(|&s| s),
        success_step_here: first(&ours),
        final_success_here: ours.last().copied().unwrap_or(false),
        maniskill_success_step_here: first(&maniskill_rule),
        tcp: Divergence::of(tcp),
        objects: map
            .objects
            .iter()
            .zip(objects)
            .map(|(o, d)| ObjectDivergence {
                name: o.0.into(),
                divergence: Divergence::of(d),
            })
            .collect(),
        joints_max_rad,
        fk_check_max_mm,
        root_offset_mm,
        rewards: RewardAgreement {
            mode,
            max_abs_error,
            mean_abs_error: errors.iter().sum::<f64>() / errors.len().max(1) as f64,
            worst_step: worst,
            max_abs_error_one_row_early: early,
            grasp_flag_steps,
            max_abs_error_other_steps,
        },
        grasp_flag_mismatches,
        peg_sizes: scene.handles.sizes,
    })
}

/// PickCube records `is_grasped` in its observation (entry 18): our grasp test on each
/// recorded state against it.
fn grasp_mismatches(
    file: &TrajectoryFile,
    episode: &Episode,
    map: &TaskMap,
) -> Result<Option<usize>, TaskError> {
    const PICK_CUBE_IS_GRASPED: usize = 18;
    let Some(obs) = episode.obs.as_ref() else {
        return Ok(None);
    };
    if map.name != "PickCube-v1" {
        return Ok(None);
    }
    let mut scene = EpisodeScene::new(file, episode)?;
    let mut mismatches = 0;
    for (t, row) in obs.iter().enumerate().skip(1) {
        scene.set_recorded_state(episode, t)?;
        let ours = scene.reward.evaluate(&scene.sim).is_grasped;
        if ours != (row[PICK_CUBE_IS_GRASPED] > 0.5) {
            mismatches += 1;
        }
    }
    Ok(Some(mismatches))
}
