//! Recorded episodes written in the field's formats (DESIGN §13, issue 36 item 3).
//!
//! [`source_demonstrations`] runs a protocol's scripted solver on its source deployment (no
//! shift) from the episode seeds given, and records every step as ManiSkill's
//! `RecordEpisode` would: the actions in the protocol's control mode, `success` after each
//! action, and the full `env_states` (the Panda's root pose, joint positions and velocities;
//! each object's pose and velocities; the goal as its kinematic actor). The recording is
//! [`tasks::maniskill::TrajectoryFile`], the type the reader returns, so what is written is
//! what `csa replay` reads back; [`maniskill::write`] writes it as `trajectory.h5` +
//! `trajectory.json`, with the resolved config (ShiftSpec included) in the JSON, and
//! [`lerobot::write`] as a LeRobot dataset (Parquet per episode, `meta/info.json`).
//!
//! [`deployed_episodes`] records a protocol seed's evaluation episodes on a held-out mix
//! under an arm instead (fitted as its runs fit them): the commands the corrected
//! controller sent and the shifted simulation's states.
//!
//! Observations (`obs`) are written for PegInsertionSide alone: its state observation is
//! where ManiSkill keeps each episode's sizes, which a replay needs. Not here yet: deployed
//! PegInsertionSide episodes (refused by name), and the other tasks' observations.

use std::collections::BTreeMap;

use nalgebra::{UnitQuaternion, Vector3};
use tasks::Env;
use tasks::maniskill::{ActorState, Episode, RobotState, TrajectoryFile};
use tasks::reward::RewardMode;
use tasks::sim::FreeBody;

use crate::EvalError;
use crate::protocol::Protocol;

pub mod lerobot;
pub mod maniskill;

/// A task's recorded objects: (recorded actor, our body, its free joint).
type Objects = &'static [(&'static str, &'static str, &'static str)];

/// How a task's goal is recorded: ManiSkill's kinematic actor, from our mocap body.
#[derive(Debug, Clone, Copy)]
enum GoalActor {
    /// At the mocap position (PickCube's `goal_site`, PushCube's `goal_region`).
    Position(&'static str),
    /// PegInsertionSide's box, whose centre is the hole frame (our mocap body) ∘
    /// (0, −c_y, −c_z); the sizes go into the state observation, where ManiSkill keeps them.
    HoleBox(&'static str),
}

/// Per task: the recorded actors and our free bodies (ManiSkill's names, as the reader's
/// scene map has them), and the goal's kinematic actor.
const TASK_ACTORS: [(&str, Objects, Option<GoalActor>); 4] = [
    (
        "PickCube-v1",
        &[("cube", "cube", "cube_joint")],
        Some(GoalActor::Position("goal_site")),
    ),
    (
        "StackCube-v1",
        &[
            ("cubeA", "cubeA", "cubeA_joint"),
            ("cubeB", "cubeB", "cubeB_joint"),
        ],
        None,
    ),
    (
        "PushCube-v1",
        &[("cube", "cube", "cube_joint")],
        Some(GoalActor::Position("goal_region")),
    ),
    (
        "PegInsertionSide-v1",
        &[("peg", "peg", "peg_joint")],
        Some(GoalActor::HoleBox("box_with_hole")),
    ),
];

/// What an export writes: the episodes and what the JSON says of their origin.
#[derive(Debug, Clone)]
pub struct Recorded {
    pub file: TrajectoryFile,
    /// `env_info.max_episode_steps`.
    pub max_episode_steps: usize,
    /// The JSON's `csa` entry: protocol, resolved config (with the ShiftSpec), arm, mix.
    pub metadata: serde_json::Value,
}

/// The protocol's task's recorded objects and goal actor, or an error naming the task.
fn task_actors(protocol: &Protocol) -> Result<(Objects, Option<GoalActor>), EvalError> {
    let task = protocol.common.task.as_str();
    let Some((_, objects, goal)) = TASK_ACTORS.iter().find(|t| t.0 == task) else {
        return Err(protocol.bad(
            "task",
            format!("export writes {}", TASK_ACTORS.map(|t| t.0).join(", ")),
        ));
    };
    Ok((objects, *goal))
}

/// Records `env_states` rows of one scene: the robot's and each actor's (and for
/// PegInsertionSide the state observation, which alone carries its sizes).
struct StateRows {
    bodies: Vec<(&'static str, FreeBody)>,
    goal: Option<GoalActor>,
    /// PegInsertionSide's sizes of the episode being recorded.
    peg: Option<tasks::PegSizes>,
}

impl StateRows {
    fn new(protocol: &Protocol, model: &mujoco::Model) -> Result<StateRows, EvalError> {
        let (objects, goal) = task_actors(protocol)?;
        let bodies = objects
            .iter()
            .map(|&(actor, body, joint)| Ok((actor, FreeBody::resolve(model, body, joint)?)))
            .collect::<Result<_, EvalError>>()?;
        Ok(StateRows {
            bodies,
            goal,
            peg: None,
        })
    }

    /// Starts episode `seed`: PegInsertionSide's sizes are its seed's
    /// ([`tasks::PegSizes::sample`], what `Task::configure` writes into the scene).
    fn start(&mut self, seed: u64) {
        if let Some(GoalActor::HoleBox(_)) = self.goal {
            self.peg = Some(tasks::PegSizes::sample(seed));
        }
    }

    /// Appends the state of `sim` to `episode`'s rows.
    fn push(&self, sim: &tasks::Sim, episode: &mut Episode) {
        let robot = robot_row(sim);
        for (actor, body) in &self.bodies {
            let row = actor_row(sim, body);
            episode
                .actors
                .entry(actor.to_string())
                .or_default()
                .push(row);
        }
        let data = sim.data();
        let still = |pos, quat| ActorState {
            pos,
            quat,
            lin_vel: [0.0; 3],
            ang_vel: [0.0; 3],
        };
        match self.goal {
            None => {}
            Some(GoalActor::Position(goal)) => episode
                .actors
                .entry(goal.to_string())
                .or_default()
                .push(still(data.mocap_pos()[0], [1.0, 0.0, 0.0, 0.0])),
            Some(GoalActor::HoleBox(actor)) => {
                let sizes = self.peg.expect("StateRows::start sets the sizes first");
                let hole = tasks::state::isometry(data.mocap_pos()[0], data.mocap_quat()[0]);
                let [cy, cz] = sizes.hole_offset;
                let centre = hole * nalgebra::Translation3::new(0.0, -cy, -cz);
                episode
                    .actors
                    .entry(actor.to_string())
                    .or_default()
                    .push(still(
                        centre.translation.vector.into(),
                        data.mocap_quat()[0],
                    ));
                let peg = &self.bodies[0].1;
                episode
                    .obs
                    .get_or_insert_with(Vec::new)
                    .push(peg_state_obs(sim, &robot, peg, &hole, &sizes));
            }
        }
        episode.robot.push(robot);
    }
}

/// ManiSkill 3.0.1's PegInsertionSide `state` observation (43 wide): the Panda's 9 joint
/// positions and 9 velocities, then `tcp_pose`, `peg_pose` (position, quaternion wxyz),
/// `peg_half_size` (L, r, r), `box_hole_pose` and `box_hole_radius` (r + the clearance).
fn peg_state_obs(
    sim: &tasks::Sim,
    robot: &RobotState,
    peg: &FreeBody,
    hole: &nalgebra::Isometry3<f64>,
    sizes: &tasks::PegSizes,
) -> Vec<f64> {
    let pose = |p: &nalgebra::Isometry3<f64>| {
        let q = p.rotation;
        [
            p.translation.x,
            p.translation.y,
            p.translation.z,
            q.w,
            q.i,
            q.j,
            q.k,
        ]
    };
    let (peg_pos, peg_quat) = sim.free_body_pose(peg);
    let mut obs = Vec::with_capacity(43);
    obs.extend_from_slice(&robot.qpos);
    obs.extend_from_slice(&robot.qvel);
    obs.extend_from_slice(&pose(&sim.tcp_pose()));
    obs.extend_from_slice(&peg_pos);
    obs.extend_from_slice(&peg_quat);
    obs.extend_from_slice(&[sizes.half_length, sizes.half_width, sizes.half_width]);
    obs.extend_from_slice(&pose(hole));
    obs.push(sizes.hole_half_width());
    obs
}

fn empty_episode(i: usize, seed: u64, control_mode: &str, robot_name: &str) -> Episode {
    Episode {
        group: format!("traj_{i}"),
        id: i,
        seed: Some(seed),
        control_mode: control_mode.to_string(),
        actions: Vec::new(),
        rewards: Vec::new(),
        success: Vec::new(),
        actors: BTreeMap::new(),
        robot_name: robot_name.to_string(),
        robot: Vec::new(),
        obs: None,
    }
}

/// Fills in ManiSkill's recorded reward: that of the state each action led to.
fn with_rewards(mut file: TrajectoryFile) -> Result<TrajectoryFile, EvalError> {
    for k in 0..file.episodes.len() {
        let rewards = tasks::maniskill::rewards_on_recorded_states(
            &file,
            &file.episodes[k],
            RewardMode::NormalizedDense,
        )?;
        file.episodes[k].rewards = rewards[1..].iter().map(|r| r.reward).collect();
    }
    Ok(file)
}

fn new_file(protocol: &Protocol) -> TrajectoryFile {
    TrajectoryFile {
        path: "trajectory.h5".into(),
        env_id: protocol.common.task.clone(),
        reward_mode: Some(RewardMode::NormalizedDense.name().to_string()),
        episodes: Vec::new(),
    }
}

/// The scripted solver's episodes on the protocol's source deployment, one per seed in
/// `seeds` (the seed resets the episode, as `csa solve --seeds`), recorded step by step.
pub fn source_demonstrations(protocol: &Protocol, seeds: &[u64]) -> Result<Recorded, EvalError> {
    let task = protocol.common.task.as_str();
    let scene = protocol.load_scene()?;
    let mut rows = StateRows::new(protocol, &scene)?;
    let entry = tasks::task_entry(task)?;
    let mut env = Env::with_model(task, scene, protocol.env_options())?;
    // The task's own robot unless the config names one (StackCube's is panda_wristcam).
    let robot_name = env.robot_variant().name();
    let mode = protocol.common.controller;
    let control_mode = mode.name();
    let mut file = new_file(protocol);
    for (i, &seed) in seeds.iter().enumerate() {
        let mut episode = empty_episode(i, seed, control_mode, robot_name);
        rows.start(seed);
        let mut solver = env.solver();
        tasks::run_episode_observed(
            &mut env,
            solver.as_mut(),
            seed,
            entry.solver_budget,
            &mut |event| {
                if let Some(outcome) = event.outcome {
                    episode.actions.push(maniskill_command(mode, event.action));
                    episode.success.push(outcome.evaluation.success);
                }
                rows.push(event.env.sim(), &mut episode);
                Ok(())
            },
        )?;
        file.episodes.push(episode);
    }
    let metadata = serde_json::json!({
        "protocol": protocol.id(),
        "config": protocol.path,
        "resolved_config": crate::protocol::resolved_config(protocol)?,
        "source": "scripted solver on the source deployment (no shift)",
        "arm": null,
        "mix": null,
        "pd_ee_delta_pose_rotation": ROTATION_NOTE,
    });
    Ok(Recorded {
        file: with_rewards(file)?,
        max_episode_steps: env.max_episode_steps(),
        metadata,
    })
}

const ROTATION_NOTE: &str = "ManiSkill's sign (a positive entry turns clockwise, as there; \
     the recorded commands are ours rewritten by tasks::RotationConvention::rewrite)";

/// A command of ours as ManiSkill reads it: what its format means (`csa replay` reads a
/// trajectory file in ManiSkill's convention).
fn maniskill_command(mode: tasks::ControlMode, command: &[f64]) -> Vec<f64> {
    let mut action = command.to_vec();
    tasks::RotationConvention::ManiSkill.rewrite(mode, &mut action);
    action
}

/// A perception that records the scene's state each time the loop perceives (once before
/// every command), handing the perceiving on.
#[derive(Debug)]
struct Recorder<'a> {
    inner: &'a mut dyn crate::perception::Perception,
    states: Vec<Vec<f64>>,
}

impl crate::perception::Perception for Recorder<'_> {
    fn start_episode(&mut self) {
        self.inner.start_episode();
    }

    fn perceive(
        &mut self,
        env: &tasks::ShiftedEnv,
        correction: &csa_core::ObsCorrection,
    ) -> Result<tasks::TaskState, tasks::TaskError> {
        // The data's own state vector: an exact copy, turned into rows afterwards.
        let data = env.env().sim().data();
        let mut state = data.qpos().to_vec();
        state.extend_from_slice(data.qvel());
        state.extend(data.mocap_pos().iter().flatten());
        self.states.push(state);
        self.inner.perceive(env, correction)
    }

    fn take_stats(&mut self) -> crate::perception::PerceptionStats {
        self.inner.take_stats()
    }
}

/// Protocol seed `seed`'s evaluation episodes on held-out mix `mask` under arm `arm`, fitted
/// as its runs fit them (`csa rollout --config` does the same): the scripted solver, the
/// arm's correction, the deployment's shifts. `actions` are the commands the corrected
/// controller sent to the deployment (before its action-interface shift); the states are the
/// shifted simulation's. A replay on the source scene therefore shows what the shift does
/// to these commands; it does not reproduce the deployment.
pub fn deployed_episodes(
    protocol: &Protocol,
    seed: u64,
    mask: csa_core::Mask,
    arm: csa_core::ArmKind,
) -> Result<Recorded, EvalError> {
    if let Some((_, _, Some(GoalActor::HoleBox(_)))) =
        TASK_ACTORS.iter().find(|t| t.0 == protocol.common.task)
    {
        return Err(protocol.bad(
            "task",
            "deployed PegInsertionSide episodes are not written yet (each episode's sizes are \
             edited into the deployment's own model, which the recorded states are replayed on \
             without); its source demonstrations are (leave out --arm and --mix)",
        ));
    }
    let mut deployed = crate::protocol::deployed::deployed_arms(protocol, seed, mask, &[arm])?;
    let (_, correction) = deployed
        .corrections
        .iter()
        .find(|(a, _)| *a == arm)
        .cloned()
        .ok_or_else(|| protocol.bad("arm", format!("{arm} has no correction on {mask}")))?;
    let model = deployed.env.env().sim().data().model().clone();
    let rows = StateRows::new(protocol, &model)?;
    let robot_name = deployed.env.env().robot_variant().name();
    let control_mode = protocol.common.controller.name();
    let mut file = new_file(protocol);
    let mut scratch = tasks::Sim::new(model.clone())?;
    for (i, &episode_seed) in deployed.episodes.clone().iter().enumerate() {
        let mut steps = Vec::new();
        let mut recording = crate::deploy::Recording {
            steps: &mut steps,
            noise: 0.0,
            rng: rand::SeedableRng::seed_from_u64(0),
        };
        let mut recorder = Recorder {
            inner: deployed.perception.as_mut(),
            states: Vec::new(),
        };
        let outcome = crate::deploy::record_episode(
            &mut deployed.env,
            &mut recorder,
            &crate::deploy::Scripted,
            &correction,
            episode_seed,
            Some(&mut recording),
        )?;
        let mut states = std::mem::take(&mut recorder.states);
        states.truncate(steps.len());
        let mut episode = empty_episode(i, episode_seed, control_mode, robot_name);
        for state in &states {
            set_raw_state(&mut scratch, state)?;
            rows.push(&scratch, &mut episode);
        }
        rows.push(deployed.env.env().sim(), &mut episode);
        episode.actions = steps
            .iter()
            .map(|s| maniskill_command(protocol.common.controller, &s.command))
            .collect();
        let n = episode.actions.len();
        episode.success = (0..n).map(|t| t + 1 == n && outcome.success).collect();
        file.episodes.push(episode);
    }
    let metadata = serde_json::json!({
        "protocol": protocol.id(),
        "config": protocol.path,
        "resolved_config": crate::protocol::resolved_config(protocol)?,
        "source": "deployed episodes: the protocol seed's evaluation episodes on a held-out mix under an arm",
        "seed": seed,
        "arm": arm.key(),
        "mix": mask.to_string(),
        "actions": "the corrected controller's commands, before the deployment's action-interface shift",
        "pd_ee_delta_pose_rotation": ROTATION_NOTE,
    });
    Ok(Recorded {
        file: with_rewards(file)?,
        max_episode_steps: deployed.env.env().max_episode_steps(),
        metadata,
    })
}

/// Writes a state vector recorded by [`Recorder`] (qpos, qvel, mocap positions) into `sim`.
fn set_raw_state(sim: &mut tasks::Sim, state: &[f64]) -> Result<(), EvalError> {
    let data = sim.data_mut();
    let (nq, nv) = (data.qpos().len(), data.qvel().len());
    data.qpos_mut().copy_from_slice(&state[..nq]);
    data.qvel_mut().copy_from_slice(&state[nq..nq + nv]);
    for (k, p) in data.mocap_pos_mut().iter_mut().enumerate() {
        p.copy_from_slice(&state[nq + nv + 3 * k..nq + nv + 3 * k + 3]);
    }
    Ok(())
}

/// ManiSkill's 31-wide Panda row: root pose (wxyz) and velocity, 9 joint positions, 9
/// joint velocities.
fn robot_row(sim: &tasks::Sim) -> RobotState {
    let base = sim.base_pose();
    let q = base.rotation;
    let qvel = sim.data().qvel();
    let fingers = sim.robot().finger_dofs.map(|d| qvel[d]);
    let (arm_q, arm_v, finger_q) = (sim.arm_qpos(), sim.arm_qvel(), sim.finger_qpos());
    RobotState {
        root_pos: base.translation.vector.into(),
        root_quat: [q.w, q.i, q.j, q.k],
        root_lin_vel: [0.0; 3],
        root_ang_vel: [0.0; 3],
        qpos: std::array::from_fn(|i| if i < 7 { arm_q[i] } else { finger_q[i - 7] }),
        qvel: std::array::from_fn(|i| if i < 7 { arm_v[i] } else { fingers[i - 7] }),
    }
}

/// An object's 13-wide row; MuJoCo's free-joint angular velocity is in the body frame,
/// ManiSkill's in the world.
fn actor_row(sim: &tasks::Sim, body: &FreeBody) -> ActorState {
    let (pos, quat) = sim.free_body_pose(body);
    let (lin, local_ang) = sim.free_body_velocity(body);
    let rotation = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
        quat[0], quat[1], quat[2], quat[3],
    ));
    let ang: Vector3<f64> = rotation * local_ang;
    ActorState {
        pos,
        quat,
        lin_vel: lin.into(),
        ang_vel: ang.into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn protocol(id: &str) -> Protocol {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../configs")
            .join(format!("{id}.toml"));
        Protocol::load(&path).unwrap()
    }

    /// The round trip of issue 36: an export, read back by the reader and replayed open
    /// loop, reproduces its own episodes' success at the same step, and our rewards on the
    /// states read back are the ones written. The TCP bound, 0.01 mm, is float32 storage:
    /// measured 1e-4 mm.
    #[test]
    fn an_export_replayed_reproduces_its_own_episodes_success() {
        let dir = std::env::temp_dir().join(format!("csa-export-{}", std::process::id()));
        for id in [
            "pick-residual",
            "push-residual",
            "stack-residual",
            "peg-joint8",
        ] {
            let recorded = source_demonstrations(&protocol(id), &[0, 1, 2]).unwrap();
            let out = dir.join(id);
            let h5 = maniskill::write(&recorded, &out).unwrap();
            let file = tasks::maniskill::read_trajectories(&h5).unwrap();
            assert_eq!(file.env_id, recorded.file.env_id);
            assert_eq!(file.episodes.len(), 3);
            let report = tasks::maniskill::replay(&file, 1).unwrap();
            for (e, ours) in report.episodes.iter().zip(&recorded.file.episodes) {
                assert!(
                    e.success_there,
                    "{id} {}: the scripted episode failed",
                    e.episode
                );
                assert_eq!(e.success_step_there, Some(ours.len()), "{id} {}", e.episode);
                assert_eq!(
                    (e.success_here, e.success_step_here),
                    (e.success_there, e.success_step_there),
                    "{id} {}",
                    e.episode
                );
                assert!(e.tcp.max_mm < 0.01, "{id} {}: tcp {:?}", e.episode, e.tcp);
                assert!(e.rewards.max_abs_error < 1e-5, "{id} {}", e.episode);
            }
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// The LeRobot dataset: one Parquet file per episode with a row per action, read back
    /// by the `parquet` crate's reader, and `meta/info.json` naming every state entry.
    #[test]
    fn a_lerobot_export_has_a_parquet_row_per_frame_and_its_features_in_info_json() {
        use parquet::file::reader::{FileReader, SerializedFileReader};
        let recorded = source_demonstrations(&protocol("pick-residual"), &[0, 1]).unwrap();
        let dir = std::env::temp_dir().join(format!("csa-lerobot-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        lerobot::write(&recorded, &dir).unwrap();
        for (i, e) in recorded.file.episodes.iter().enumerate() {
            let path = dir.join(format!("data/chunk-000/episode_{i:06}.parquet"));
            let reader = SerializedFileReader::new(std::fs::File::open(&path).unwrap()).unwrap();
            let meta = reader.metadata();
            assert_eq!(meta.file_metadata().num_rows() as usize, e.len());
            assert_eq!(meta.file_metadata().schema_descr().num_columns(), 10);
        }
        let info: serde_json::Value =
            serde_json::from_slice(&std::fs::read(dir.join("meta/info.json")).unwrap()).unwrap();
        // 9 joint positions, 9 velocities, the cube's and the goal's 13 each.
        assert_eq!(info["features"]["observation.state"]["shape"][0], 44);
        assert_eq!(info["features"]["observation.state"]["names"][18], "cube.x");
        assert_eq!(info["total_episodes"], 2);
        assert!(
            lerobot::write(&recorded, &dir).is_err(),
            "a non-empty folder is refused"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// Deployed episodes are the protocol's own: a seed's compose episodes on obs+dyn have
    /// the start states, outcomes and steps the committed seed file records for them.
    #[test]
    fn deployed_episodes_are_the_committed_seed_file_s_episodes() {
        let p = protocol("stack-residual");
        let seed = p.common.first_seed;
        let (arm, mix) = (csa_core::ArmKind::Compose, csa_core::Mask::OBS_DYNAMICS);
        let recorded = deployed_episodes(&p, seed, mix, arm).unwrap();
        let dir = crate::results::ResultsDir::at(
            &std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("../results/stack-residual/main"),
        );
        let committed: crate::summary::SeedResult = dir.require_seed(seed).unwrap();
        let records = &committed.episodes[&arm][&mix];
        assert_eq!(recorded.file.episodes.len(), records.len());
        for (e, r) in recorded.file.episodes.iter().zip(records) {
            assert_eq!(e.seed, Some(r.start));
            assert_eq!(e.len(), r.steps);
            assert_eq!(e.success.last().copied().unwrap_or(false), r.success);
            assert_eq!(e.robot.len(), e.len() + 1);
        }
        assert_eq!(recorded.metadata["arm"], "compose");
        assert_eq!(recorded.metadata["mix"], "obs+dyn");
    }

    #[test]
    fn deployed_peg_insertion_side_episodes_are_refused_naming_the_task() {
        let err = deployed_episodes(
            &protocol("peg-joint8"),
            100,
            "obs+dyn".parse::<csa_core::Mask>().unwrap(),
            csa_core::ArmKind::Compose,
        )
        .unwrap_err();
        assert!(err.to_string().contains("field `task`"), "{err}");
        assert!(
            err.to_string().contains("source demonstrations are"),
            "{err}"
        );
    }

    /// PegInsertionSide's sizes travel in its state observation, as in ManiSkill: the export's
    /// `obs` is 43 wide, and the reader takes back each episode's own sizes from it (seeds 0
    /// and 1 differ), which the round trip above then replays on.
    #[test]
    fn a_peg_export_carries_each_episodes_sizes_in_its_state_observation() {
        let recorded = source_demonstrations(&protocol("peg-joint8"), &[0, 1]).unwrap();
        let dir = std::env::temp_dir().join(format!("csa-export-peg-{}", std::process::id()));
        let h5 = maniskill::write(&recorded, &dir).unwrap();
        let file = tasks::maniskill::read_trajectories(&h5).unwrap();
        for (e, seed) in file.episodes.iter().zip([0, 1]) {
            let obs = e.obs.as_ref().expect("PegInsertionSide writes obs");
            assert_eq!((obs.len(), obs[0].len()), (e.len() + 1, 43));
            let read = tasks::maniskill::PegEpisodeSizes::read(&file, e, "box_with_hole").unwrap();
            let sampled = tasks::PegSizes::sample(seed);
            // float32 storage: measured at most 4.8e-9 m on these seeds (`cargo test -p eval
            // --lib a_peg_export`, printing the gaps); 1e-6 m leaves room for other seeds.
            assert!((read.half_length - sampled.half_length).abs() < 1e-6);
            assert!((read.half_width - sampled.half_width).abs() < 1e-6);
            for k in 0..2 {
                assert!((read.hole_offset[k] - sampled.hole_offset[k]).abs() < 1e-6);
            }
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
