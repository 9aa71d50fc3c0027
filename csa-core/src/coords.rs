//! The coordinates a dynamics operator lives in, and a deployment's map between its
//! commands and that operator's actions. Plain types below the arms and the probes, which
//! both carry them.

use serde::{Deserialize, Serialize};

use crate::ident::frame::Frame;

/// The coordinates a dynamics operator is fitted and solved in, which a probe source
/// declares and a correction carries to its plant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DynamicsCoords {
    /// The commands themselves, with `z` the source's state (every protocol through method
    /// revision 5).
    #[default]
    Command,
    /// The drive's: the setpoints the plant turns a command into (a robot arm's joint
    /// targets, from a TCP command by its controller's inverse kinematics), with `z` the
    /// drive's own state. A drive shift acts on those setpoints directly, so an affine model
    /// there carries it where one in command coordinates bends. The plant maps commands to
    /// setpoints and back ([`DynamicsChart`]).
    Drive,
}

/// How a deployment maps its commands to the actions its dynamics operator acts on, and
/// back, at a state `z` in the operator's coordinates. The identity unless the coordinates
/// are [`DynamicsCoords::Drive`] and the drive's setpoints are not the commands.
pub trait DynamicsChart {
    /// The dynamics action of `command` at `z`.
    fn dynamics_action(&self, z: &[f64], command: &[f64]) -> Vec<f64> {
        let _ = z;
        command.to_vec()
    }
    /// The command that realizes the dynamics action `action` at `z`.
    fn command_of(&self, z: &[f64], action: &[f64]) -> Vec<f64> {
        let _ = z;
        action.to_vec()
    }
    /// The bound on each leading command entry, `|cᵢ| ≤ bound[i]`, that the deployment
    /// clips a command to: what a horizon correction plans within
    /// ([`crate::ident::horizon`]). Empty (the default) for a deployment that bounds none.
    fn command_bound(&self) -> Vec<f64> {
        Vec::new()
    }
    /// The rows of a linear map of `z` (at `z`) whose values a horizon correction tracks
    /// ([`crate::ident::horizon`]): what the deployment's commands move. Empty (the
    /// default) to track `z` itself.
    fn tracked_rows(&self, z: &[f64]) -> Vec<Vec<f64>> {
        let _ = z;
        Vec::new()
    }
    /// The frame a command sent at `z` would be read in if the deployment read it in its
    /// tool's frame (the TCP's rotation relative to the root;
    /// [`crate::ident::frame`]): what the frame class fits against and undoes. The root's
    /// (the identity) for a plant without one.
    fn command_frame(&self, z: &[f64]) -> Frame {
        let _ = z;
        Frame::identity()
    }
}

/// The identity chart: the dynamics operator acts on the commands.
#[derive(Debug, Clone, Copy, Default)]
pub struct CommandChart;

impl DynamicsChart for CommandChart {}
