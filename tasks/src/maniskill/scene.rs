//! How a ManiSkill state maps onto our scenes: which recorded actor is which body, how the
//! goal is stored on each side, PegInsertionSide's per-episode sizes, and writing one
//! recorded state (`env_states` row) into a [`Sim`].
//!
//! Start state and goal, side by side:
//!
//! | task | ManiSkill (`env_states`) | here |
//! |---|---|---|
//! | PickCube | actor `cube`; kinematic actor `goal_site` (its position is the goal) | free body `cube`; mocap body `goal` (`mocap_pos`) |
//! | PushCube | actor `cube`; kinematic actor `goal_region` (position; the disc is turned by π/2 about y) | free body `cube`; mocap body `goal_region` (`mocap_pos`) |
//! | StackCube | actors `cubeA`, `cubeB` (no goal: B is the goal) | free bodies `cubeA`, `cubeB` |
//! | PegInsertionSide | actor `peg`; kinematic actor `box_with_hole` at the box's centre; sizes only in `obs` (`peg_half_size`, `box_hole_pose`, `box_hole_radius`) | free body `peg`; mocap body = the hole's frame, box ∘ (0, c_y, c_z); sizes in the model's geoms |
//!
//! The robot is articulation `panda` or `panda_wristcam`: 9 joint positions and velocities,
//! which map one to one onto our 7 arm hinges and 2 finger slides.

use std::sync::Arc;

use mujoco::Model;
use nalgebra::{Point3, Translation3, UnitQuaternion, Vector3};
use serde::Serialize;

use crate::TaskError;
use crate::controller::JointTargets;
use crate::error::{TrajectoryFileError, TrajectoryProblem};
use crate::kinematics::ARM_DOF;
use crate::sim::{FreeBody, Sim};
use crate::state::{isometry, wxyz};
use crate::task::{RobotVariant, TaskEntry};

use super::read::{ActorState, Episode, TrajectoryFile};

/// Clearance of PegInsertionSide's hole (ManiSkill's `_clearance`), m.
const PEG_CLEARANCE: f64 = 0.003;
/// Where PegInsertionSide's sizes sit in its 43-wide state observation: 18 robot entries,
/// `tcp_pose` 7, `peg_pose` 7, then `peg_half_size` 3, `box_hole_pose` 7, `box_hole_radius` 1.
const PEG_OBS_WIDTH: usize = 43;
const PEG_OBS_HALF_SIZE: usize = 32;
const PEG_OBS_HOLE_POSE: usize = 35;
const PEG_OBS_HOLE_RADIUS: usize = 42;

/// How a task's goal is recorded and stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Goal {
    /// No goal of its own (StackCube).
    None,
    /// A kinematic actor whose position is the goal; ours is the mocap body's position.
    MocapPosition(&'static str),
    /// PegInsertionSide's box: recorded at its centre, ours at the hole's frame.
    PegBox(&'static str),
}

/// What replay needs to know about one task.
#[derive(Debug, Clone, Copy)]
pub(crate) struct TaskMap {
    pub name: &'static str,
    /// Recorded actor → our free body and its joint.
    pub objects: &'static [(&'static str, &'static str, &'static str)],
    pub goal: Goal,
    /// Where ManiSkill's `tcp_pose` starts in the task's state observation (after the 18
    /// robot entries, and PickCube's `is_grasped`).
    pub tcp_obs: usize,
}

/// The four tasks' maps.
pub(crate) const TASKS: [TaskMap; 4] = [
    TaskMap {
        name: "PickCube-v1",
        objects: &[("cube", "cube", "cube_joint")],
        goal: Goal::MocapPosition("goal_site"),
        tcp_obs: 19,
    },
    TaskMap {
        name: "StackCube-v1",
        objects: &[
            ("cubeA", "cubeA", "cubeA_joint"),
            ("cubeB", "cubeB", "cubeB_joint"),
        ],
        goal: Goal::None,
        tcp_obs: 18,
    },
    TaskMap {
        name: "PushCube-v1",
        objects: &[("cube", "cube", "cube_joint")],
        goal: Goal::MocapPosition("goal_region"),
        tcp_obs: 18,
    },
    TaskMap {
        name: "PegInsertionSide-v1",
        objects: &[("peg", "peg", "peg_joint")],
        goal: Goal::PegBox("box_with_hole"),
        tcp_obs: 18,
    },
];

impl TaskMap {
    /// The map of a task, or an error naming the file's `env_id`.
    pub fn of(file: &TrajectoryFile) -> Result<&'static TaskMap, TaskError> {
        TASKS.iter().find(|t| t.name == file.env_id).ok_or_else(|| {
            TaskError::from(TrajectoryFileError {
                file: super::read::json_path(&file.path),
                episode: None,
                field: "env_info.env_id".to_string(),
                problem: TrajectoryProblem::Unsupported {
                    value: file.env_id.clone(),
                    supported: TASKS.map(|t| t.name).join(", "),
                },
            })
        })
    }

    /// The recorded actors this task's episodes must have.
    pub fn actor_names(&self) -> Vec<&'static str> {
        let mut names: Vec<_> = self.objects.iter().map(|o| o.0).collect();
        match self.goal {
            Goal::None => {}
            Goal::MocapPosition(a) | Goal::PegBox(a) => names.push(a),
        }
        names
    }

    /// Checks that `episode` is one of this task's: its actors include the task's.
    pub fn check(&self, file: &TrajectoryFile, episode: &Episode) -> Result<(), TaskError> {
        let expected = self.actor_names();
        if expected.iter().all(|n| episode.actors.contains_key(*n)) {
            return Ok(());
        }
        let found: Vec<&str> = episode.actors.keys().map(String::as_str).collect();
        Err(TaskError::from(TrajectoryFileError {
            file: file.path.clone(),
            episode: Some(episode.group.clone()),
            field: "env_states/actors".to_string(),
            problem: TrajectoryProblem::OtherTask {
                task: self.name.to_string(),
                expected: format!("actors {}", expected.join(", ")),
                found: format!("actors {}", found.join(", ")),
            },
        }))
    }
}

/// A recorded field that has no counterpart in our scene, and what is done instead.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct UnmappedField {
    pub field: String,
    pub why: std::borrow::Cow<'static, str>,
}

/// The fields of `episode` that replay does not set.
pub(crate) fn unmapped_fields(map: &TaskMap, episode: &Episode) -> Vec<UnmappedField> {
    let mut out = Vec::new();
    let known = map.actor_names();
    for name in episode.actors.keys() {
        if !known.contains(&name.as_str()) {
            out.push(UnmappedField {
                field: format!("env_states/actors/{name}"),
                why: if name == "table-workspace" {
                    "our table is fixed world geometry at the same place (top at z = 0); \
                     ManiSkill's kinematic table actor is not set"
                } else {
                    "no body of this name in our scene"
                }
                .into(),
            });
        }
    }
    let robot = format!("env_states/articulations/{}", episode.robot_name);
    out.push(UnmappedField {
        field: format!("{robot}[0..13] (root pose and velocity)"),
        why: "our base is fixed in the MJCF at (−0.615, 0, 0); replay checks the recorded \
              root against it"
            .into(),
    });
    match map.goal {
        Goal::None => {}
        Goal::MocapPosition(a) => out.push(UnmappedField {
            field: format!("env_states/actors/{a}[3..13] (orientation, velocities)"),
            why: "our goal is a mocap position; success and reward read the position only".into(),
        }),
        Goal::PegBox(a) => out.push(UnmappedField {
            field: format!("env_states/actors/{a}[7..13] (velocities)"),
            why: "the box is kinematic on both sides (zero velocity)".into(),
        }),
    }
    out.push(UnmappedField {
        field: "obs".to_string(),
        why: "derived from the state; only PegInsertionSide's sizes are read from it".into(),
    });
    out
}

/// PegInsertionSide's sizes of one episode, from its first observation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, serde::Deserialize)]
pub struct PegEpisodeSizes {
    /// Peg half-length L (m).
    pub half_length: f64,
    /// Peg half-width r (m).
    pub half_width: f64,
    /// Hole centre (y, z) in the box's frame (m).
    pub hole_offset: [f64; 2],
}

impl PegEpisodeSizes {
    /// Reads the sizes from `obs` row 0 and the box actor's first pose.
    pub fn read(
        file: &TrajectoryFile,
        episode: &Episode,
        box_actor: &str,
    ) -> Result<Self, TaskError> {
        let err = |field: &str, problem| {
            TaskError::from(TrajectoryFileError {
                file: file.path.clone(),
                episode: Some(episode.group.clone()),
                field: field.to_string(),
                problem,
            })
        };
        let obs = episode
            .obs
            .as_ref()
            .ok_or_else(|| err("obs", TrajectoryProblem::Missing))?;
        let row = &obs[0];
        if row.len() != PEG_OBS_WIDTH {
            return Err(err(
                "obs",
                TrajectoryProblem::Shape {
                    expected: format!("(T + 1, {PEG_OBS_WIDTH}), PegInsertionSide's state obs"),
                    actual: vec![obs.len(), row.len()],
                },
            ));
        }
        let half = &row[PEG_OBS_HALF_SIZE..PEG_OBS_HALF_SIZE + 3];
        let h = &row[PEG_OBS_HOLE_POSE..PEG_OBS_HOLE_POSE + 7];
        let hole_radius = row[PEG_OBS_HOLE_RADIUS];
        let boxed = episode
            .actor(box_actor)
            .and_then(|rows| rows.first())
            .ok_or_else(|| {
                err(
                    &format!("env_states/actors/{box_actor}"),
                    TrajectoryProblem::Missing,
                )
            })?;
        let hole_world = Point3::new(h[0], h[1], h[2]);
        let offset = isometry(boxed.pos, boxed.quat).inverse() * hole_world;
        let sizes = PegEpisodeSizes {
            half_length: half[0],
            half_width: half[1],
            hole_offset: [offset.y, offset.z],
        };
        // The radius is r + clearance; a mismatch means the layout is not the one assumed.
        if (hole_radius - PEG_CLEARANCE - sizes.half_width).abs() > 1e-5 {
            return Err(err(
                "obs[42] (box_hole_radius)",
                TrajectoryProblem::Mismatch {
                    expected: format!(
                        "peg_half_size[1] + {PEG_CLEARANCE} = {}",
                        sizes.half_width + PEG_CLEARANCE
                    ),
                    found: hole_radius.to_string(),
                },
            ));
        }
        Ok(sizes)
    }

    /// Writes the sizes into a loaded PegInsertionSide model, as the task's own
    /// reconfiguration does (`peg_insertion_side::configure`): geom sizes, positions and
    /// bounding radii, the peg's mass at the loaded model's density, and its inertia.
    pub fn write(&self, model: &mut Model) -> Result<(), TaskError> {
        let (l, r) = (self.half_length, self.half_width);
        let h = r + PEG_CLEARANCE;
        let [cy, cz] = self.hole_offset;
        let peg_body = model.body_id("peg")?.index();
        let peg_geom = model.geom_id("peg")?.index();
        let old = model.geom_size()[peg_geom];
        let density = model.body_mass()[peg_body] / (8.0 * old[0] * old[1] * old[2]);
        // The four slabs around the hole in the box's frame, then moved into the hole frame
        // (the body is the hole's frame): top, bottom, left, right.
        let slabs = [
            ([l, l, 0.5 * (l - cz - h)], [0.0, 0.0, 0.5 * (l + cz + h)]),
            ([l, l, 0.5 * (l + cz - h)], [0.0, 0.0, 0.5 * (-l + cz - h)]),
            ([l, 0.5 * (l - cy - h), h], [0.0, 0.5 * (l + cy + h), cz]),
            ([l, 0.5 * (l + cy - h), h], [0.0, 0.5 * (-l + cy - h), cz]),
        ]
        .map(|(size, c)| (size, [c[0], c[1] - cy, c[2] - cz]));
        let mut geoms = vec![
            ("peg", [l, r, r], [0.0; 3]),
            ("peg_head", [0.5 * l, r, r], [0.5 * l, 0.0, 0.0]),
            ("peg_tail", [0.5 * l, r, r], [-0.5 * l, 0.0, 0.0]),
        ];
        for (name, (size, pos)) in ["box_top", "box_bottom", "box_left", "box_right"]
            .into_iter()
            .zip(slabs)
        {
            geoms.push((name, size, pos));
        }
        for (name, size, pos) in geoms {
            let g = model.geom_id(name)?.index();
            model.geom_size_mut()[g] = size;
            model.geom_pos_mut()[g] = pos;
            model.geom_rbound_mut()[g] =
                (size[0].powi(2) + size[1].powi(2) + size[2].powi(2)).sqrt();
        }
        let mass = density * 8.0 * l * r * r;
        model.body_mass_mut()[peg_body] = mass;
        model.body_iquat_mut()[peg_body] = [1.0, 0.0, 0.0, 0.0];
        model.body_inertia_mut()[peg_body] = [
            mass * (2.0 * r * r) / 3.0,
            mass * (l * l + r * r) / 3.0,
            mass * (l * l + r * r) / 3.0,
        ];
        model.recompute_constants()?;
        Ok(())
    }
}

/// Our scene for one episode: the task's model as the recorded robot, with
/// PegInsertionSide's sizes when the task has them.
pub(crate) fn episode_model(
    entry: &TaskEntry,
    map: &TaskMap,
    file: &TrajectoryFile,
    episode: &Episode,
) -> Result<(Arc<Model>, Option<PegEpisodeSizes>), TaskError> {
    let robot = RobotVariant::from_name(&episode.robot_name).map_err(|_| {
        TaskError::from(TrajectoryFileError {
            file: file.path.clone(),
            episode: Some(episode.group.clone()),
            field: format!("env_states/articulations/{}", episode.robot_name),
            problem: TrajectoryProblem::Unsupported {
                value: episode.robot_name.clone(),
                supported: RobotVariant::ALL.map(RobotVariant::name).join(", "),
            },
        })
    })?;
    let mut model = entry.load_model_as(Some(robot))?;
    let sizes = match map.goal {
        Goal::PegBox(box_actor) => {
            let sizes = PegEpisodeSizes::read(file, episode, box_actor)?;
            sizes.write(&mut model)?;
            Some(sizes)
        }
        _ => None,
    };
    Ok((Arc::new(model), sizes))
}

/// Our handles of one task's recorded objects, in the map's order.
#[derive(Debug, Clone)]
pub(crate) struct SceneHandles {
    pub objects: Vec<(&'static str, FreeBody)>,
    pub goal: Goal,
    pub sizes: Option<PegEpisodeSizes>,
}

impl SceneHandles {
    pub fn resolve(
        map: &TaskMap,
        model: &Model,
        sizes: Option<PegEpisodeSizes>,
    ) -> Result<SceneHandles, TaskError> {
        let objects = map
            .objects
            .iter()
            .map(|&(actor, body, joint)| Ok((actor, FreeBody::resolve(model, body, joint)?)))
            .collect::<Result<_, TaskError>>()?;
        Ok(SceneHandles {
            objects,
            goal: map.goal,
            sizes,
        })
    }

    /// Writes recorded row `t` of `episode` into `sim`: robot joints and velocities, object
    /// poses and velocities (MuJoCo's free-joint angular velocity is in the body frame, the
    /// recorded one in the world), the goal; the drive targets are `targets` (the action that
    /// led to the state, so that a grasp presses as it did) or the recorded joints. Then
    /// forwards, so that contacts (and the grasp test) are those of the state.
    pub fn set_state(
        &self,
        sim: &mut Sim,
        episode: &Episode,
        t: usize,
        targets: Option<JointTargets>,
    ) -> Result<(), TaskError> {
        let robot = &episode.robot[t];
        sim.set_robot_qpos(&robot.qpos);
        let handles = sim.robot().clone();
        let qvel = sim.data_mut().qvel_mut();
        for (i, &d) in handles
            .arm_dofs
            .iter()
            .chain(&handles.finger_dofs)
            .enumerate()
        {
            qvel[d] = robot.qvel[i];
        }
        let held = targets.unwrap_or_else(|| JointTargets {
            arm: std::array::from_fn(|i| robot.qpos[i]),
            gripper: robot.qpos[ARM_DOF],
        });
        sim.set_targets(&held);
        for (actor, body) in &self.objects {
            let row = episode.actors[*actor][t];
            set_free_body(sim, body, &row);
        }
        match self.goal {
            Goal::None => {}
            Goal::MocapPosition(actor) => {
                sim.data_mut().mocap_pos_mut()[0] = episode.actors[actor][t].pos;
            }
            Goal::PegBox(actor) => {
                let row = episode.actors[actor][t];
                let [cy, cz] = self.sizes.map(|s| s.hole_offset).unwrap_or([0.0; 2]);
                let hole = isometry(row.pos, row.quat) * Translation3::new(0.0, cy, cz);
                let data = sim.data_mut();
                data.mocap_pos_mut()[0] = hole.translation.vector.into();
                data.mocap_quat_mut()[0] = wxyz(&hole.rotation);
            }
        }
        sim.data_mut().forward()?;
        Ok(())
    }
}

/// Places a free body at a recorded pose with its recorded velocities.
fn set_free_body(sim: &mut Sim, body: &FreeBody, row: &ActorState) {
    let quat = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
        row.quat[0],
        row.quat[1],
        row.quat[2],
        row.quat[3],
    ));
    sim.set_free_body_pose(body, row.pos, wxyz(&quat));
    let local_ang = quat.inverse() * Vector3::from(row.ang_vel);
    let qvel = &mut sim.data_mut().qvel_mut()[body.dof_adr..body.dof_adr + 6];
    qvel[..3].copy_from_slice(&row.lin_vel);
    qvel[3..].copy_from_slice(local_ang.as_slice());
}
