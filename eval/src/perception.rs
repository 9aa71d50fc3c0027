//! How a deployment's objects reach the controller (DESIGN §3's `E`): from the simulator
//! through the projected-pixel shortcut ([`StatePerception`], the state protocols), or from
//! rendered frames ([`VisionPerception`], the vision protocols). Either way the robot's own
//! entries are proprioception, read unshifted.

use std::sync::Arc;

use csa_core::ObsCorrection;
use mujoco::{CameraId, Frame, GeomId, Model};
use tasks::sensor::{SensorCamera, translate};
use tasks::shift::{PERCEPTION_CAMERA, PERCEPTION_SIZE};
use tasks::{ShiftedEnv, TaskError, TaskState};
use vision::{Camera, localize_box};

/// What a perception measured over the steps since it was last asked: how often it kept a
/// belief rather than a fresh localization, and how far what the controller got was from the
/// true object centres (read from the simulator for scoring only).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PerceptionStats {
    /// Object estimates made (objects × steps).
    pub estimates: usize,
    /// Of those, the ones where the belief was kept (moved with the hand if touched) because
    /// localization failed or the object was partly hidden.
    pub kept: usize,
    /// Sum over estimates of the distance (m) from the true centre.
    pub error_sum: f64,
}

impl PerceptionStats {
    /// Mean distance (m) of the estimates from the true centres, if any were made.
    pub fn mean_error(&self) -> Option<f64> {
        (self.estimates > 0).then(|| self.error_sum / self.estimates as f64)
    }

    pub fn add(&mut self, other: &PerceptionStats) {
        self.estimates += other.estimates;
        self.kept += other.kept;
        self.error_sum += other.error_sum;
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
}

/// The state protocols' `E`: each object's true centre projected into the base camera,
/// moved by the observation shift and the correction, back-projected at its true depth
/// ([`ShiftedEnv::perceive`]). No rendering.
#[derive(Debug, Clone, Copy, Default)]
pub struct StatePerception;

impl Perception for StatePerception {
    fn perceive(
        &mut self,
        env: &ShiftedEnv,
        correction: &ObsCorrection,
    ) -> Result<TaskState, TaskError> {
        Ok(env.perceive(correction.pixel_offset))
    }
}

/// One object a vision perception localizes: the geoms that show it and its half sizes.
#[derive(Debug, Clone, PartialEq)]
pub struct VisionObject {
    pub name: &'static str,
    pub geoms: Vec<GeomId>,
    pub half_size: [f64; 3],
}

/// The vision protocols' `E`: every step renders the deployment's base camera (depth and
/// segmentation; one pass), applies the deployment's observation shift to the frames
/// ([`tasks::sensor`]), then the correction's inverse shift, and localizes each task object
/// as a box ([`vision::localize_box`]). The solver gets those centres and yaws; the TCP,
/// gripper and contact flags are proprioception.
///
/// What the controller believes of each object is a small tracker, as a real controller's
/// would be:
/// - an unoccluded localization replaces the belief;
/// - when localization fails (hidden, cut by the border, no depth), or the object is
///   partly hidden by something in front ([`vision::BoxEstimate::occluded_pixels`]: the
///   gripper over a cube it approaches, the fingers round a held cube) and there is a
///   belief, the belief is kept, and it moves with the TCP while the gripper touches the
///   object (a touch sensor's contact, proprioception): a held or pushed object goes where
///   the hand goes. Each such step is counted ([`PerceptionStats::kept`]);
/// - with no measured belief yet, a partly hidden estimate is used as it is; with no
///   estimate at all the guess is the point of the table (at the object's half height) on
///   the camera's optical axis, which the first localization of any kind replaces.
#[derive(Debug)]
pub struct VisionPerception {
    sensor: SensorCamera,
    camera: CameraId,
    objects: Vec<VisionObject>,
    corrected: Frame,
    last: Vec<Option<([f64; 3], f64)>>,
    /// Whether an object's belief is the fallback guess (never measured), which any
    /// localization replaces.
    guessed: Vec<bool>,
    /// The TCP position and yaw at the previous step, which a touched object's belief
    /// follows.
    tcp: Option<([f64; 3], f64)>,
    /// Why each object's localization failed in the last step, if it did.
    failed: Vec<Option<vision::VisionError>>,
    stats: PerceptionStats,
}

impl VisionPerception {
    /// A perception for deployments of `scene` localizing `objects`.
    pub fn new(scene: Arc<Model>, objects: Vec<VisionObject>) -> Result<Self, TaskError> {
        let camera = scene.camera_id(PERCEPTION_CAMERA)?;
        let n = objects.len();
        Ok(VisionPerception {
            sensor: SensorCamera::new(scene, false)?,
            camera,
            objects,
            corrected: Frame::new(PERCEPTION_SIZE, PERCEPTION_SIZE),
            last: vec![None; n],
            guessed: vec![false; n],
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

    /// The last frame the controller localized on (shifted, then corrected).
    pub fn corrected_frame(&self) -> &Frame {
        &self.corrected
    }

    fn fallback(camera: &Camera, half_height: f64) -> [f64; 3] {
        let c = camera.position();
        let axis = -camera.projection.axes.column(2);
        let t = (half_height - c[2]) / axis.z;
        [c[0] + t * axis.x, c[1] + t * axis.y, half_height]
    }
}

impl Perception for VisionPerception {
    fn start_episode(&mut self) {
        self.last.iter_mut().for_each(|l| *l = None);
        self.guessed.iter_mut().for_each(|g| *g = false);
        self.tcp = None;
    }

    fn perceive(
        &mut self,
        env: &ShiftedEnv,
        correction: &ObsCorrection,
    ) -> Result<TaskState, TaskError> {
        let shifted = self.sensor.capture(env)?;
        let offset = correction.pixel_offset;
        if offset == [0.0, 0.0] {
            self.corrected.clone_from(shifted);
        } else {
            translate(shifted, offset, &mut self.corrected);
        }
        let data = env.env().sim().data();
        let camera = Camera::of(data, self.camera, PERCEPTION_SIZE, PERCEPTION_SIZE);
        let mut state = env.true_state();
        let tcp = (state.tcp_pos, state.tcp_yaw);
        let moved = self.tcp.map_or(([0.0; 3], 0.0), |(p, y)| {
            (
                [tcp.0[0] - p[0], tcp.0[1] - p[1], tcp.0[2] - p[2]],
                tcp.1 - y,
            )
        });
        self.tcp = Some(tcp);
        for (k, object) in self.objects.iter().enumerate() {
            let Some(seen) = state.objects.iter_mut().find(|o| o.name == object.name) else {
                continue;
            };
            let found = localize_box(
                &self.corrected,
                &camera,
                &object.geoms,
                object.half_size,
                object.name,
            );
            self.failed[k] = found.as_ref().err().cloned();
            let measured = self.last[k].is_some() && !self.guessed[k];
            let fresh = match &found {
                Ok(e) if !measured || e.occluded_pixels == 0 => Some((e.centre, e.yaw)),
                _ => None,
            };
            let (centre, yaw) = match fresh {
                Some(belief) => {
                    self.guessed[k] = false;
                    belief
                }
                None => {
                    self.stats.kept += 1;
                    if self.last[k].is_none() {
                        self.guessed[k] = true;
                    }
                    let belief = self.last[k]
                        .get_or_insert((Self::fallback(&camera, object.half_size[2]), 0.0));
                    if seen.touching {
                        for (b, d) in belief.0.iter_mut().zip(moved.0) {
                            *b += d;
                        }
                        belief.1 += moved.1;
                    }
                    *belief
                }
            };
            self.last[k] = Some((centre, yaw));
            self.stats.estimates += 1;
            self.stats.error_sum += (0..3)
                .map(|i| (centre[i] - seen.pos[i]).powi(2))
                .sum::<f64>()
                .sqrt();
            seen.pos = centre;
            seen.yaw = yaw;
            seen.quat = tasks::state::yaw_quat(yaw);
        }
        Ok(state)
    }

    fn take_stats(&mut self) -> PerceptionStats {
        std::mem::take(&mut self.stats)
    }
}
