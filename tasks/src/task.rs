//! The `Task` trait (what each task folder implements), the robot variants, and the
//! registry entry type [`TaskEntry`].

use std::path::{Path, PathBuf};

use mujoco::Model;
use rand_chacha::ChaCha8Rng;

use crate::TaskError;
use crate::controller::ControlMode;
use crate::kinematics::ARM_DOF;
use crate::sim::Sim;
use crate::solver::{Phase, Solver};
use crate::state::{Evaluation, ObjectState, TaskState};

/// Geom group of goal markers that ManiSkill hides from sensor images (PickCube's goal
/// sphere). `mujoco::RenderOptions::default()` leaves it off; turn it on to show the marker
/// (the human render, or a protocol that makes the goal visible).
pub const HIDDEN_MARKER_GROUP: usize = 5;

/// The seeded generator every task samples its episode from.
pub type EpisodeRng = ChaCha8Rng;

/// Which Panda configuration a task starts from (ManiSkill's robot uid).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RobotVariant {
    /// `panda`: rest joint 7 = +π/4, fingers close along world y.
    Panda,
    /// `panda_wristcam`: rest joint 7 = −π/4, fingers close along world x.
    PandaWristcam,
}

impl RobotVariant {
    /// Every variant, for error messages.
    pub const ALL: [RobotVariant; 2] = [RobotVariant::Panda, RobotVariant::PandaWristcam];

    /// ManiSkill's robot uid.
    pub fn name(self) -> &'static str {
        match self {
            RobotVariant::Panda => "panda",
            RobotVariant::PandaWristcam => "panda_wristcam",
        }
    }

    /// The variant with ManiSkill's robot uid `name`.
    pub fn from_name(name: &str) -> Result<RobotVariant, TaskError> {
        RobotVariant::ALL
            .into_iter()
            .find(|v| v.name() == name)
            .ok_or_else(|| TaskError::UnknownRobot {
                name: name.to_string(),
                known: RobotVariant::ALL.map(RobotVariant::name).join(", "),
            })
    }

    /// ManiSkill's noise-free rest configuration (7 arm joints + 2 fingers).
    pub fn rest_qpos(self) -> [f64; ARM_DOF + 2] {
        use std::f64::consts::PI;
        let j7 = match self {
            RobotVariant::Panda => PI / 4.0,
            RobotVariant::PandaWristcam => -PI / 4.0,
        };
        [
            0.0,
            PI / 8.0,
            0.0,
            -5.0 * PI / 8.0,
            0.0,
            3.0 * PI / 4.0,
            j7,
            0.04,
            0.04,
        ]
    }
}

/// A task: its scene, episode sampling and success test. One file per task implements it.
pub trait Task: Send + std::fmt::Debug {
    /// The registered name, e.g. `"PickCube-v1"`.
    fn name(&self) -> &'static str;

    /// Episode length (ManiSkill's `max_episode_steps`).
    fn max_episode_steps(&self) -> usize;

    /// The robot configuration family the task starts from.
    fn robot_variant(&self) -> RobotVariant;

    /// ManiSkill's reconfiguration: scene parameters that change between episodes (sizes),
    /// drawn from the episode `seed` alone (ManiSkill's batched episode rng, apart from the
    /// pose randomness) and written into the simulation's model copy with
    /// [`Sim::edit_model`], before the robot and objects are placed. Called at every reset;
    /// a state captured in one episode is restored into another environment only after
    /// configuring it for that episode ([`crate::Env::configure`]). Most tasks have nothing
    /// to change.
    fn configure(&mut self, sim: &mut Sim, seed: u64) -> Result<(), TaskError> {
        let _ = (sim, seed);
        Ok(())
    }

    /// Places objects and goals for a new episode. The robot has already been put at its
    /// (noisy) rest pose; the data is forwarded afterwards by the caller.
    fn initialize_episode(&mut self, sim: &mut Sim, rng: &mut EpisodeRng) -> Result<(), TaskError>;

    /// The current objects (in a fixed order) and goal.
    fn objects(&self, sim: &Sim) -> (Vec<ObjectState>, Option<[f64; 3]>);

    /// The success test on the current state.
    fn evaluate(&self, sim: &Sim) -> Evaluation;
}

/// Checks that a scene has exactly one mocap body (`what`, the task's goal) and a `goal` site.
pub(crate) fn require_goal(model: &Model, task: &str, what: &str) -> Result<(), TaskError> {
    require_mocap(model, task, what)?;
    model.site_id("goal")?;
    Ok(())
}

/// Checks that a scene has exactly one mocap body (`what`), which the task moves.
pub(crate) fn require_mocap(model: &Model, task: &str, what: &str) -> Result<(), TaskError> {
    if model.nmocap() != 1 {
        return Err(TaskError::BadScene {
            file: model.origin().to_path_buf(),
            reason: format!(
                "{task} expects exactly one mocap body ({what}), found {}",
                model.nmocap()
            ),
        });
    }
    Ok(())
}

/// One registry entry.
#[derive(Debug, Clone, Copy)]
pub struct TaskEntry {
    pub name: &'static str,
    /// Scene file, relative to [`assets_dir`].
    pub scene: &'static str,
    /// Builds the task for a loaded scene (resolving its names).
    pub build: fn(&Model) -> Result<Box<dyn Task>, TaskError>,
    /// Builds the task's scripted solver for a control mode.
    pub solver: fn(ControlMode, &Sim) -> Box<dyn Solver>,
    /// Control steps the scripted solver is given per episode (its documented budget; the
    /// task's own `max_episode_steps` is ManiSkill's and may be shorter).
    pub solver_budget: usize,
    /// The solver's phase read from the task state alone, for controllers that have no
    /// phase of their own (a learned policy's phase input); `None` where no rule is written.
    pub phase_rule: Option<fn(&TaskState) -> Phase>,
}

impl TaskEntry {
    /// Loads the task's scene as its robot variant: the scenes carry the `panda_wristcam`
    /// robot, and for the plain `panda` (ManiSkill's panda_v2, which PickCube and PushCube
    /// use) the wrist camera mount's 0.564 kg and collision box are removed on the loaded
    /// model (see `assets/panda.xml`).
    pub fn load_model(&self) -> Result<Model, TaskError> {
        self.load_model_as(None)
    }

    /// Loads the task's scene with robot `robot` (ManiSkill's `robot_uids`), or the task's
    /// default robot for `None`.
    pub fn load_model_as(&self, robot: Option<RobotVariant>) -> Result<Model, TaskError> {
        let mut model = Model::from_xml_file(assets_dir().join(self.scene))?;
        let robot = match robot {
            Some(r) => r,
            None => (self.build)(&model)?.robot_variant(),
        };
        if robot == RobotVariant::Panda {
            strip_wrist_camera(&mut model)?;
        }
        Ok(model)
    }
}

/// The `panda_wristcam` robot's camera body.
pub const WRIST_CAMERA_BODY: &str = "camera_link";

/// Turns the `panda_wristcam` robot of a loaded scene into the plain `panda`: the camera
/// body keeps its frame (renders may still use it) but carries no mass and its geoms neither
/// collide nor show in the default render groups.
pub fn strip_wrist_camera(model: &mut Model) -> Result<(), TaskError> {
    let body = model.body_id(WRIST_CAMERA_BODY)?;
    model.body_mass_mut()[body.index()] = 0.0;
    model.body_inertia_mut()[body.index()] = [0.0; 3];
    for g in model.body_geoms(body).into_iter().map(|g| g.index()) {
        model.geom_contype_mut()[g] = 0;
        model.geom_conaffinity_mut()[g] = 0;
        model.geom_group_mut()[g] = 3;
    }
    model.recompute_constants()?;
    Ok(())
}

/// The folder holding the MJCF scenes.
pub fn assets_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("assets")
}
