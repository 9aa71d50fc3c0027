//! How a deployment's objects reach the controller (DESIGN §3's `E`): from the simulator
//! through the projected-pixel shortcut ([`StatePerception`], the state protocols), or from
//! rendered frames ([`VisionPerception`], the vision protocols: the objects from one or more
//! sensor cameras, the goal marker from cameras too or from the simulator, and whether the
//! gripper holds an object from contact or from the gripper's geometry, as [`Sensing`]
//! says). Either way the robot's own entries are proprioception, read unshifted.

use std::sync::Arc;

use csa_core::ObsCorrection;
use mujoco::{Frame, GeomId, Model};
use nalgebra::{UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use tasks::sensor::{SensorCamera, translate};
use tasks::shift::{PERCEPTION_CAMERA, PERCEPTION_SIZE};
use tasks::{ShiftedEnv, TaskError, TaskState};
use vision::{Camera, localize_box, localize_sphere};

/// The most sensor cameras one perception uses.
pub const MAX_CAMERAS: usize = 3;

/// What a perception measured over the steps since it was last asked: how often it kept a
/// belief rather than a fresh localization, and how far what the controller got was from the
/// true object centres and goal (read from the simulator for scoring only).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PerceptionStats {
    /// Object estimates made (objects × steps).
    pub estimates: usize,
    /// Of those, the ones where the belief was kept (moved with the hand if held, as
    /// [`GraspSense`] decides) because localization failed or the object was partly hidden.
    pub kept: usize,
    /// Sum over estimates of the distance (m) from the true centre.
    pub error_sum: f64,
    /// Object estimates freshly localized by each of the perception's cameras (in
    /// [`Sensing::cameras`] order).
    pub by_camera: [usize; MAX_CAMERAS],
    /// Goal estimates made (steps), when the goal is localized.
    pub goal_estimates: usize,
    /// Sum over goal estimates of the distance (m) from the true goal.
    pub goal_error_sum: f64,
    /// Goal estimates where no camera saw the marker whole, so the belief was kept.
    pub goal_kept: usize,
    /// Goal estimates freshly localized by each camera.
    pub goal_by_camera: [usize; MAX_CAMERAS],
    /// Episodes whose goal was localized (episodes started since the last count).
    pub goal_episodes: usize,
    /// Of those, the ones in which a camera localized the marker (whole or partly hidden);
    /// in the others the controller only had the fallback guess: the goal localization
    /// failed.
    pub goal_localized_episodes: usize,
}

impl PerceptionStats {
    /// Mean distance (m) of the estimates from the true centres, if any were made.
    pub fn mean_error(&self) -> Option<f64> {
        (self.estimates > 0).then(|| self.error_sum / self.estimates as f64)
    }

    /// Mean distance (m) of the goal estimates from the true goal, if any were made.
    pub fn goal_mean_error(&self) -> Option<f64> {
        (self.goal_estimates > 0).then(|| self.goal_error_sum / self.goal_estimates as f64)
    }

    /// The share of episodes whose goal localization failed, if the goal was localized.
    pub fn goal_failure_rate(&self) -> Option<f64> {
        (self.goal_episodes > 0)
            .then(|| 1.0 - self.goal_localized_episodes as f64 / self.goal_episodes as f64)
    }

    pub fn add(&mut self, other: &PerceptionStats) {
        self.estimates += other.estimates;
        self.kept += other.kept;
        self.error_sum += other.error_sum;
        self.goal_estimates += other.goal_estimates;
        self.goal_error_sum += other.goal_error_sum;
        self.goal_kept += other.goal_kept;
        self.goal_episodes += other.goal_episodes;
        self.goal_localized_episodes += other.goal_localized_episodes;
        for k in 0..MAX_CAMERAS {
            self.by_camera[k] += other.by_camera[k];
            self.goal_by_camera[k] += other.goal_by_camera[k];
        }
    }
}

/// A controller's perception of a deployment.
pub trait Perception: std::fmt::Debug {
    /// An episode starts: nothing seen yet.
    fn start_episode(&mut self) {}

    /// The task state the controller perceives on `env` now, with the observation
    /// correction `correction` deployed.
    fn perceive(
        &mut self,
        env: &ShiftedEnv,
        correction: &ObsCorrection,
    ) -> Result<TaskState, TaskError>;

    /// What it measured since the last call, which starts a new count.
    fn take_stats(&mut self) -> PerceptionStats {
        PerceptionStats::default()
    }

    /// Everything that decides what it perceives (its kind and settings; not its state,
    /// which [`Perception::start_episode`] resets): two perceptions with the same key see
    /// the same episodes alike. `None`: none can stand in for this one.
    fn key(&self) -> Option<String> {
        None
    }
}

/// The state protocols' `E`: each object's true centre projected into the base camera,
/// moved by the observation shift and the correction, back-projected at its true depth
/// ([`ShiftedEnv::perceive`]). No rendering.
#[derive(Debug, Clone, Copy, Default)]
pub struct StatePerception;

impl Perception for StatePerception {
    fn key(&self) -> Option<String> {
        Some("state".to_owned())
    }

    fn perceive(
        &mut self,
        env: &ShiftedEnv,
        correction: &ObsCorrection,
    ) -> Result<TaskState, TaskError> {
        Ok(env.perceive(correction))
    }
}

/// How a grasp is decided when a held object's belief should follow the hand.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GraspSense {
    /// Contact: the simulator's contacts between gripper and object (a touch sensor's).
    #[default]
    Contact,
    /// Gripper geometry ([`grasped_by_geometry`]): the finger opening and the believed
    /// object centre between the fingers, in the TCP frame. No contact is read.
    Geometry,
}

/// Which sensor cameras a vision perception reads, and what it reads from the simulator
/// instead (the config's `sensing` table). The default is the base camera for the objects,
/// the goal from the simulator, and grasps from contact.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sensing {
    /// Cameras the task's objects are localized in, in order of preference: each step the
    /// first camera that sees an object whole gives its estimate (the next camera is rendered
    /// only when the earlier ones do not).
    #[serde(default = "base_camera_only")]
    pub object_cameras: Vec<String>,
    /// Cameras the goal marker is localized in, in the same fallback order. Empty: the goal
    /// comes from the simulator (privileged).
    #[serde(default)]
    pub goal_cameras: Vec<String>,
    #[serde(default)]
    pub grasp: GraspSense,
    /// Whether the sensor cameras render the goal marker that ManiSkill hides from them
    /// (set by the kind, not the config: the L1 kind makes it visible whether or not the goal
    /// is localized, so that its ablations differ only in where the goal comes from).
    #[serde(skip)]
    pub show_goal_marker: bool,
}

fn base_camera_only() -> Vec<String> {
    vec![PERCEPTION_CAMERA.to_string()]
}

impl Default for Sensing {
    fn default() -> Self {
        Sensing {
            object_cameras: base_camera_only(),
            goal_cameras: Vec::new(),
            grasp: GraspSense::Contact,
            show_goal_marker: false,
        }
    }
}

impl Sensing {
    /// Every camera named, objects' first, each once.
    pub fn cameras(&self) -> Vec<&str> {
        let mut all: Vec<&str> = Vec::new();
        for c in self.object_cameras.iter().chain(&self.goal_cameras) {
            if !all.contains(&c.as_str()) {
                all.push(c);
            }
        }
        all
    }

    /// Checks the camera lists against `scene`: at least one object camera, at most
    /// [`MAX_CAMERAS`] cameras, every one in the scene. The error names the list and camera.
    pub fn check(&self, scene: &Model) -> Result<(), String> {
        if self.object_cameras.is_empty() {
            return Err("object_cameras: name at least one camera".into());
        }
        if self.cameras().len() > MAX_CAMERAS {
            return Err(format!(
                "at most {MAX_CAMERAS} cameras in all, got {:?}",
                self.cameras()
            ));
        }
        for (list, names) in [
            ("object_cameras", &self.object_cameras),
            ("goal_cameras", &self.goal_cameras),
        ] {
            for name in names {
                if scene.camera_id(name).is_err() {
                    return Err(format!(
                        "{list}: the scene `{}` has no camera `{name}`",
                        scene.origin().display()
                    ));
                }
            }
        }
        Ok(())
    }
}

/// Half-widths (m) of the region between the fingers, beyond the object's half size, in which
/// a believed object centre counts as held: across the finger pads (TCP x) and along the
/// approach (TCP z). Measured in `eval/tests/perception.rs` against the contact check.
const GRASP_SLACK_XZ: f64 = 0.01;
/// How far (m) the believed centre may sit off the fingers' midplane (TCP y, the closing
/// axis).
const GRASP_SLACK_Y: f64 = 0.008;
/// The finger opening (m) below which the fingers have closed on nothing: a 4 cm cube held
/// keeps it above 0.013 (the drive squeezes the soft contact to that on closing, then it
/// settles near 0.033; `eval/tests/perception.rs` traces it with `GRASP_TRACE=1`).
const GRASP_MIN_OPENING: f64 = 0.008;
/// How far (m) below the object's width the opening must be: fingers that stop short of
/// closing because the object is between them press it; at the object's width they only
/// touch it.
const GRASP_SQUEEZE: f64 = 0.0005;

/// Whether the gripper holds an upright box of half sizes `half_size` believed at `centre`,
/// from geometry alone: the fingers have closed past the box's width but not on nothing
/// (opening between `GRASP_MIN_OPENING` and the width less `GRASP_SQUEEZE`), and the centre
/// lies between the fingers in the TCP frame (the closing axis is TCP y). The TCP pose and
/// fingers are proprioception.
pub fn grasped_by_geometry(state: &TaskState, centre: [f64; 3], half_size: [f64; 3]) -> bool {
    let opening = state.gripper_opening();
    let width = 2.0 * half_size[0].min(half_size[1]);
    if !(GRASP_MIN_OPENING..=width - GRASP_SQUEEZE).contains(&opening) {
        return false;
    }
    let [w, x, y, z] = state.tcp_quat;
    let rotation = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
    let local = rotation.inverse() * (Vector3::from(centre) - Vector3::from(state.tcp_pos));
    let reach = half_size[0].max(half_size[1]);
    local.x.abs() <= reach + GRASP_SLACK_XZ
        && local.y.abs() <= GRASP_SLACK_Y
        && local.z.abs() <= half_size[2] + GRASP_SLACK_XZ
}

/// One object a vision perception localizes: the geoms that show it and its half sizes.
#[derive(Debug, Clone, PartialEq)]
pub struct VisionObject {
    pub name: &'static str,
    pub geoms: Vec<GeomId>,
    pub half_size: [f64; 3],
}

/// The goal marker a vision perception localizes: its geoms and the sphere's radius.
#[derive(Debug, Clone, PartialEq)]
pub struct VisionGoal {
    pub geoms: Vec<GeomId>,
    pub radius: f64,
}

/// The geom name of a task's goal marker (PickCube's green sphere).
pub const GOAL_GEOM: &str = "goal";

/// A belief and what it rests on.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Belief {
    centre: [f64; 3],
    yaw: f64,
    /// Never measured: the fallback guess, which any localization replaces.
    guessed: bool,
}

/// The vision protocols' `E`: every step renders the deployment's sensor cameras (depth and
/// segmentation; one pass each), applies the deployment's observation shift to the frames
/// ([`tasks::sensor`]; it moves every camera's frames alike), then the correction's inverse
/// shift, and localizes each task object as a box ([`vision::localize_box`]) and, when
/// [`Sensing::goal_cameras`] names cameras, the goal marker as a sphere
/// ([`vision::localize_sphere`]). The solver gets those centres and yaws; the TCP and
/// gripper are proprioception.
///
/// Cameras are asked in [`Sensing`]'s order: the first whose localization is unoccluded gives
/// the estimate, and a later camera is rendered only if the earlier ones gave none. What the
/// controller believes of each object, and of the goal, is a small tracker, as a real
/// controller's would be:
/// - an unoccluded localization replaces the belief;
/// - when localization fails in every camera (hidden, cut by the border, no depth), or the
///   object is partly hidden by something in front ([`vision::BoxEstimate::occluded_pixels`]:
///   the gripper over a cube it approaches, the fingers round a held cube) and there is a
///   belief, the belief is kept, and an object's moves with the TCP while the gripper holds
///   it ([`GraspSense`]: a touch sensor's contact, or the gripper's geometry): a held or
///   pushed object goes where the hand goes. The goal marker does not move. Each such step is
///   counted ([`PerceptionStats::kept`], [`PerceptionStats::goal_kept`]);
/// - with no measured belief yet, a partly hidden estimate is used as it is (that of the
///   first camera that gave one); with no estimate at all the guess is the point of the table (at the object's
///   half height, or the marker's radius) on the first camera's optical axis, which the first
///   localization of any kind replaces.
#[derive(Debug)]
pub struct VisionPerception {
    /// The sensor cameras and this step's corrected frames.
    views: Views,
    object_cameras: Vec<usize>,
    goal_cameras: Vec<usize>,
    objects: Vec<VisionObject>,
    goal: Option<VisionGoal>,
    grasp: GraspSense,
    last: Vec<Option<Belief>>,
    goal_belief: Option<Belief>,
    /// Whether a camera has localized the goal in this episode, once one step was perceived.
    goal_seen: Option<bool>,
    /// The TCP position and yaw at the previous step, which a held object's belief follows.
    tcp: Option<([f64; 3], f64)>,
    /// Why each object's localization failed in the last step, if it did (the last camera's
    /// error).
    failed: Vec<Option<vision::VisionError>>,
    stats: PerceptionStats,
    /// [`Perception::key`]: the objects and the sensing it was built with.
    key: String,
}

impl VisionPerception {
    /// A perception for deployments of `scene` localizing `objects` in the base camera, the
    /// goal from the simulator and grasps from contact ([`Sensing::default`]).
    pub fn new(scene: Arc<Model>, objects: Vec<VisionObject>) -> Result<Self, TaskError> {
        VisionPerception::with_sensing(scene, objects, &Sensing::default())
    }

    /// A perception for deployments of `scene` localizing `objects`, and the scene's goal
    /// marker (geom [`GOAL_GEOM`]) if `sensing` names goal cameras; the marker, hidden from
    /// sensor images in ManiSkill, is rendered by every sensor camera when it is localized or
    /// [`Sensing::show_goal_marker`] says so.
    pub fn with_sensing(
        scene: Arc<Model>,
        objects: Vec<VisionObject>,
        sensing: &Sensing,
    ) -> Result<Self, TaskError> {
        sensing
            .check(&scene)
            .map_err(|reason| TaskError::BadScene {
                file: scene.origin().to_path_buf(),
                reason: format!("sensing: {reason}"),
            })?;
        let goal = if sensing.goal_cameras.is_empty() {
            None
        } else {
            let g = scene.geom_id(GOAL_GEOM)?;
            Some(VisionGoal {
                geoms: vec![g],
                radius: scene.geom_size()[g.index()][0],
            })
        };
        let names = sensing.cameras();
        let sensors = names
            .iter()
            .map(|name| {
                SensorCamera::named(
                    scene.clone(),
                    name,
                    false,
                    goal.is_some() || sensing.show_goal_marker,
                )
            })
            .collect::<Result<Vec<_>, _>>()?;
        let index = |list: &[String]| -> Vec<usize> {
            list.iter()
                .map(|c| names.iter().position(|n| n == c).expect("listed"))
                .collect()
        };
        let n = objects.len();
        let key = format!("vision {objects:?} {sensing:?}");
        Ok(VisionPerception {
            key,
            views: Views {
                corrected: (0..sensors.len())
                    .map(|_| (Frame::new(PERCEPTION_SIZE, PERCEPTION_SIZE), false))
                    .collect(),
                sensors,
            },
            object_cameras: index(&sensing.object_cameras),
            goal_cameras: index(&sensing.goal_cameras),
            objects,
            goal,
            grasp: sensing.grasp,
            last: vec![None; n],
            goal_belief: None,
            goal_seen: None,
            tcp: None,
            failed: vec![None; n],
            stats: PerceptionStats::default(),
        })
    }

    /// The task's objects as boxes, read from `env`'s scene: each object body's geoms and
    /// the half sizes of its (first) box geom. Fails on an object with no box geom.
    pub fn task_objects(env: &ShiftedEnv) -> Result<Vec<VisionObject>, TaskError> {
        let model = env.env().sim().data().model().clone();
        env.true_state()
            .objects
            .iter()
            .map(|o| {
                let body = model.body_id(o.name)?;
                let geoms = model.body_geoms(body);
                let first = geoms.first().copied().ok_or_else(|| TaskError::BadScene {
                    file: model.origin().to_path_buf(),
                    reason: format!("object `{}` has no geom to localize", o.name),
                })?;
                Ok(VisionObject {
                    name: o.name,
                    half_size: model.geom_size()[first.index()],
                    geoms,
                })
            })
            .collect()
    }

    /// Per object (in [`VisionPerception::task_objects`]' order), why its localization failed
    /// in the last step, if it did.
    pub fn last_failures(&self) -> &[Option<vision::VisionError>] {
        &self.failed
    }

    /// The last frame the controller localized on in its first camera (shifted, then
    /// corrected).
    pub fn corrected_frame(&self) -> &Frame {
        &self.views.corrected[0].0
    }

    /// How many sensor cameras it reads (objects' first; [`PerceptionStats::by_camera`]
    /// counts in this order).
    pub fn n_cameras(&self) -> usize {
        self.views.sensors.len()
    }

    /// The guess for an object never localized: where the camera's optical axis meets the
    /// plane at `half_height` above the table, or below the camera if the axis does not look
    /// down.
    fn fallback(camera: &Camera, half_height: f64) -> [f64; 3] {
        let c = camera.position();
        let axis = -camera.projection.axes.column(2);
        if axis.z > -0.1 || c[2] <= half_height {
            return [c[0], c[1], half_height];
        }
        let t = (half_height - c[2]) / axis.z;
        [c[0] + t * axis.x, c[1] + t * axis.y, half_height]
    }
}

/// A perception's sensor cameras and their frames of the current step: each camera is
/// rendered, shifted and corrected at most once a step, on the first ask.
#[derive(Debug)]
struct Views {
    sensors: Vec<SensorCamera>,
    /// Each sensor's corrected frame, and whether it is this step's.
    corrected: Vec<(Frame, bool)>,
}

impl Views {
    /// A new step: every frame is stale.
    fn next_step(&mut self) {
        self.corrected
            .iter_mut()
            .for_each(|(_, fresh)| *fresh = false);
    }

    /// Camera `k`'s frame this step, shifted and corrected, and its camera model; rendered on
    /// the first ask of the step.
    fn view(
        &mut self,
        k: usize,
        env: &ShiftedEnv,
        offset: [f64; 2],
    ) -> Result<(&Frame, Camera), TaskError> {
        let (frame, fresh) = &mut self.corrected[k];
        if !*fresh {
            let _rendering = csa_core::profile::span("rendering");
            let shifted = self.sensors[k].capture(env)?;
            if offset == [0.0, 0.0] {
                frame.clone_from(shifted);
            } else {
                translate(shifted, offset, frame);
            }
            *fresh = true;
        }
        let data = env.env().sim().data();
        let camera = Camera::of(
            data,
            self.sensors[k].camera(),
            PERCEPTION_SIZE,
            PERCEPTION_SIZE,
        );
        Ok((&self.corrected[k].0, camera))
    }

    /// Asks `cameras` in order with `localize` (an estimate and its occluded pixels) until
    /// one gives an unoccluded estimate.
    fn ask(
        &mut self,
        env: &ShiftedEnv,
        correction: &ObsCorrection,
        cameras: &[usize],
        localize: impl Fn(&Frame, &Camera) -> vision::Result<(([f64; 3], f64), usize)>,
    ) -> Result<Asked, TaskError> {
        let mut asked: Option<Asked> = None;
        for &c in cameras {
            // A moved camera is the perception camera; what it localizes is corrected for the
            // motion the correction estimated (the other cameras did not move).
            let moved = self.sensors[c].is_perception_camera();
            let (frame, camera) = self.view(c, env, correction.pixel_offset)?;
            let localizing = csa_core::profile::span("localization");
            let found = localize(frame, &camera).map(|((centre, yaw), occluded)| {
                if moved {
                    (
                        (
                            correction.correct_point(centre),
                            correction.correct_yaw(yaw),
                        ),
                        occluded,
                    )
                } else {
                    ((centre, yaw), occluded)
                }
            });
            drop(localizing);
            let a = asked.get_or_insert(Asked {
                whole: None,
                partial: None,
                failure: None,
                first: camera,
            });
            match found {
                Ok((pose, 0)) => {
                    a.whole = Some((pose, c));
                    a.failure = None;
                    break;
                }
                Ok((pose, _)) => {
                    a.partial.get_or_insert(pose);
                    a.failure = None;
                }
                Err(e) => {
                    if a.partial.is_none() {
                        a.failure = Some(e);
                    }
                }
            }
        }
        Ok(asked.expect("at least one camera (Sensing::check)"))
    }
}

/// The outcome of asking a perception's cameras in order for one object.
struct Asked {
    /// The first unoccluded estimate and the camera that gave it.
    whole: Option<(([f64; 3], f64), usize)>,
    /// The first partly hidden estimate.
    partial: Option<([f64; 3], f64)>,
    /// The last failure, if no camera gave any estimate.
    failure: Option<vision::VisionError>,
    /// The first camera's model (for the fallback guess).
    first: Camera,
}

impl Perception for VisionPerception {
    fn key(&self) -> Option<String> {
        Some(self.key.clone())
    }

    fn start_episode(&mut self) {
        self.last.iter_mut().for_each(|l| *l = None);
        self.goal_belief = None;
        self.goal_seen = None;
        self.tcp = None;
    }

    fn perceive(
        &mut self,
        env: &ShiftedEnv,
        correction: &ObsCorrection,
    ) -> Result<TaskState, TaskError> {
        self.views.next_step();
        let mut state = env.true_state();
        let tcp = (state.tcp_pos, state.tcp_yaw);
        let moved = self.tcp.map_or(([0.0; 3], 0.0), |(p, y)| {
            (
                [tcp.0[0] - p[0], tcp.0[1] - p[1], tcp.0[2] - p[2]],
                tcp.1 - y,
            )
        });
        self.tcp = Some(tcp);
        for k in 0..self.objects.len() {
            let object = &self.objects[k];
            let Some(index) = state.objects.iter().position(|o| o.name == object.name) else {
                continue;
            };
            let asked =
                self.views
                    .ask(env, correction, &self.object_cameras, |frame, camera| {
                        localize_box(frame, camera, &object.geoms, object.half_size, object.name)
                            .map(|e| ((e.centre, e.yaw), e.occluded_pixels))
                    })?;
            let half_size = object.half_size;
            self.failed[k] = asked.failure.clone();
            let held = match self.grasp {
                GraspSense::Contact => state.objects[index].touching,
                // The previous belief carried with the hand since the last step: held if
                // that puts it between fingers closed to the object's width.
                GraspSense::Geometry => self.last[k].is_some_and(|b| {
                    let carried = std::array::from_fn(|i| b.centre[i] + moved.0[i]);
                    grasped_by_geometry(&state, carried, half_size)
                }),
            };
            let measured = self.last[k].is_some_and(|b| !b.guessed);
            let fresh = match (asked.whole, asked.partial) {
                (Some((pose, camera)), _) => {
                    self.stats.by_camera[camera] += 1;
                    Some(pose)
                }
                (None, Some(pose)) if !measured => Some(pose),
                _ => None,
            };
            let belief = match fresh {
                Some((centre, yaw)) => Belief {
                    centre,
                    yaw,
                    guessed: false,
                },
                None => {
                    self.stats.kept += 1;
                    let belief = self.last[k].get_or_insert(Belief {
                        centre: Self::fallback(&asked.first, half_size[2]),
                        yaw: 0.0,
                        guessed: true,
                    });
                    if held {
                        for (b, d) in belief.centre.iter_mut().zip(moved.0) {
                            *b += d;
                        }
                        belief.yaw += moved.1;
                    }
                    *belief
                }
            };
            self.last[k] = Some(belief);
            let holds = self.grasp == GraspSense::Geometry
                && grasped_by_geometry(&state, belief.centre, half_size);
            let seen = &mut state.objects[index];
            self.stats.estimates += 1;
            self.stats.error_sum += (0..3)
                .map(|i| (belief.centre[i] - seen.pos[i]).powi(2))
                .sum::<f64>()
                .sqrt();
            seen.pos = belief.centre;
            seen.yaw = belief.yaw;
            seen.quat = tasks::state::yaw_quat(belief.yaw);
            if self.grasp == GraspSense::Geometry {
                seen.touching = holds;
            }
        }
        self.perceive_goal(env, correction, &mut state)?;
        Ok(state)
    }

    fn take_stats(&mut self) -> PerceptionStats {
        std::mem::take(&mut self.stats)
    }
}

impl VisionPerception {
    /// The goal belief this step, into `state.goal`, by the tracker's rule (the marker never
    /// moves), with its statistics.
    fn perceive_goal(
        &mut self,
        env: &ShiftedEnv,
        correction: &ObsCorrection,
        state: &mut TaskState,
    ) -> Result<(), TaskError> {
        let Some(goal) = &self.goal else {
            return Ok(());
        };
        let radius = goal.radius;
        let truth = state.goal;
        let asked = self
            .views
            .ask(env, correction, &self.goal_cameras, |frame, camera| {
                localize_sphere(frame, camera, &goal.geoms, radius, "goal")
                    .map(|e| ((e.centre, 0.0), e.occluded_pixels))
            })?;
        if self.goal_seen.is_none() {
            self.stats.goal_episodes += 1;
            self.goal_seen = Some(false);
        }
        let measured = self.goal_belief.is_some_and(|b| !b.guessed);
        if (asked.whole.is_some() || asked.partial.is_some()) && self.goal_seen == Some(false) {
            self.stats.goal_localized_episodes += 1;
            self.goal_seen = Some(true);
        }
        let fresh = match (asked.whole, asked.partial) {
            (Some(((centre, _), camera)), _) => {
                self.stats.goal_by_camera[camera] += 1;
                Some(centre)
            }
            (None, Some((centre, _))) if !measured => Some(centre),
            _ => None,
        };
        let belief = match fresh {
            Some(centre) => Belief {
                centre,
                yaw: 0.0,
                guessed: false,
            },
            None => {
                self.stats.goal_kept += 1;
                *self.goal_belief.get_or_insert(Belief {
                    centre: Self::fallback(&asked.first, radius),
                    yaw: 0.0,
                    guessed: true,
                })
            }
        };
        self.goal_belief = Some(belief);
        if let Some(t) = truth {
            self.stats.goal_estimates += 1;
            self.stats.goal_error_sum += (0..3)
                .map(|i| (belief.centre[i] - t[i]).powi(2))
                .sum::<f64>()
                .sqrt();
        }
        state.goal = Some(belief.centre);
        Ok(())
    }
}
