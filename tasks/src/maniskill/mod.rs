//! ManiSkill's trajectory files, read and replayed here (DESIGN §13): the
//! `RecordEpisode` format of ManiSkill 3 (`trajectory.h5` with one `traj_<i>` group per
//! episode, `trajectory.json` beside it), and an open-loop replay of each episode's
//! actions on our scene from its recorded initial state, with the sim-to-sim gap measured
//! against ManiSkill's recorded states and rewards.
//!
//! - [`read_trajectories`]: the file and its JSON into a [`TrajectoryFile`]; errors name the
//!   file, the episode and the field ([`crate::TaskError::Trajectory`]).
//! - [`replay`] / [`replay_episode`]: a typed [`ReplayReport`] (success and its step on both
//!   sides, TCP and object divergence, our rewards on the recorded states), serializable to
//!   JSON; [`EpisodeScene`] is one episode's scene, for setting recorded states by hand.
//! - `scene`: how each task's start state and goal are stored on either side, and which
//!   recorded fields have no counterpart here ([`UnmappedField`]).
//!
//! It does not write trajectory files, nor replay with `--use-env-states` (setting every
//! recorded state), nor tune anything to make the two simulators agree.

mod read;
mod replay;
mod scene;

pub use read::{
    ACTOR_ROW, ActorState, Episode, PANDA_ROW, RobotState, TrajectoryFile, json_path,
    read_trajectories,
};
pub use replay::{
    Divergence, EpisodeReplay, EpisodeScene, ObjectDivergence, ReplayReport, RewardAgreement,
    StateReward, TCP_METHOD, replay, replay_episode, rewards_on_recorded_states,
};
pub use scene::{PegEpisodeSizes, UnmappedField};
