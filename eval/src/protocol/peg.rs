//! The Peg kind (DESIGN §6 `peg-joint8`, `peg-pose7`; paper §VI-E, Table IV): PegInsertionSide's
//! planner-based solver (`tasks`' `PegSolver`) under the residual protocols' operators. The
//! probes, fits, arms and decision are the residual kind's (`pipeline::Fitted`); the CSA hooks
//! act on the replayed commands, in the space the controller commands
//! (`deploy::CommandSpace`):
//!
//! - `pd_joint_pos` (**joint8**): the planned joint trajectory replayed; `z` is the arm's joint
//!   state, the policy inverse and the dynamics correction act on the seven joint targets;
//! - `pd_ee_delta_pose` (**pose7**): each step's planned joints converted online to a TCP
//!   delta by forward kinematics; `z` is the TCP state, the policy inverse acts on the TCP
//!   translation and the dynamics correction on the whole TCP motion.
//!
//! In both the observation inverse moves the perceived peg and hole. The task changes its
//! scene's sizes every episode; the probes configure each deployment for the episode of the
//! state they restore (`tasks::Env::configure`).

use std::fmt::Write as _;
use std::path::Path;
use std::sync::Arc;

use csa_core::{ArmKind, DynamicsCoords, Mask};
use serde::{Deserialize, Serialize};

use super::config::ResidualConfig;
use super::probes::validate_probes_in;
use super::{Kind, KindDoc, KindSettings, Protocol};
use crate::EvalError;
use crate::deploy::{CommandSpace, MakeController, Scripted};
use crate::rules::SinglesTable;
use crate::summary::{SeedResult, Summary};

/// The Peg kind.
#[derive(Debug, Clone, Copy)]
pub struct Peg;

/// The Peg kind's settings (the config's `[peg]` table).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PegConfig {
    /// Probes and fits, as in a residual protocol's `[residual]` table.
    pub residual: ResidualConfig,
}

impl KindSettings for PegConfig {
    fn residual(&self) -> &ResidualConfig {
        &self.residual
    }

    fn residual_mut(&mut self) -> &mut ResidualConfig {
        &mut self.residual
    }

    fn quick(&mut self) {
        self.residual.quick();
    }
}

/// The task the kind runs on.
const TASK: &str = "PegInsertionSide-v1";

impl Kind for Peg {
    const NAME: &'static str = "peg";
    type Config = PegConfig;

    fn validate(&self, protocol: &Protocol, _: &PegConfig) -> Result<(), EvalError> {
        if protocol.common.task != TASK {
            return Err(protocol.bad(
                "task",
                format!(
                    "the peg kind runs PegInsertionSide's planner, not {}",
                    protocol.common.task
                ),
            ));
        }
        if protocol.common.controller == tasks::ControlMode::PdJointDeltaPos {
            return Err(protocol.bad(
                "controller",
                "the peg planner replays joint positions (pd_joint_pos, peg-joint8) or TCP \
                 deltas (pd_ee_delta_pose, peg-pose7), not pd_joint_delta_pos",
            ));
        }
        validate_probes_in(protocol, "peg.residual")
    }

    fn arms(&self) -> &'static [ArmKind] {
        super::pipeline::RESIDUAL_ARMS.as_slice()
    }

    fn run_seed(
        &self,
        protocol: &Protocol,
        _: &PegConfig,
        seed: u64,
        mixes: &[Mask],
    ) -> Result<SeedResult, EvalError> {
        super::pipeline::residual_seed(protocol, seed, mixes, Arc::new(Scripted))
    }

    fn run_seed_by(
        &self,
        protocol: &Protocol,
        _: &PegConfig,
        seed: u64,
        mixes: &[Mask],
        controller: Arc<dyn MakeController>,
    ) -> Option<Result<SeedResult, EvalError>> {
        Some(super::pipeline::residual_seed(
            protocol, seed, mixes, controller,
        ))
    }

    fn singles(
        &self,
        protocol: &Protocol,
        _: &PegConfig,
        seed: u64,
    ) -> Result<SinglesTable, EvalError> {
        super::pipeline::residual_singles(protocol, seed)
    }

    fn doc(&self) -> KindDoc {
        KindDoc {
            file: super::maintrack::MAINTRACK_DOC,
            template: super::maintrack::TEMPLATE,
        }
    }

    fn doc_overview(
        &self,
        _results_root: &Path,
        protocols: &[(&Protocol, Option<&Summary>)],
    ) -> Result<String, EvalError> {
        Ok(super::maintrack::overview(protocols))
    }

    fn doc_section(&self, summary: &Summary, protocol: &Protocol, _: &PegConfig) -> String {
        let mut out = super::doc_parts::section(summary, protocol);
        let controller = protocol.common.controller;
        let replay = match CommandSpace::of(controller, DynamicsCoords::Command) {
            CommandSpace::Joint => JOINT_REPLAY,
            CommandSpace::Tcp | CommandSpace::TcpDrive => TCP_REPLAY,
        };
        let _ = writeln!(
            out,
            "{PEG_PLANNER} {replay} {} {PEG_HOOKS}\n",
            SOURCE_SUCCESS.replace("CONTROLLER", &controller.to_string())
        );
        out
    }
}

/// What a Peg section says about the controller, whatever it replays in.
const PEG_PLANNER: &str = include_str!("../../../docs/src/peg/peg_planner.md");

/// How joint8 replays the plan.
const JOINT_REPLAY: &str = include_str!("../../../docs/src/peg/joint_replay.md");

/// How pose7 replays the plan.
const TCP_REPLAY: &str = include_str!("../../../docs/src/peg/tcp_replay.md");

/// What the planner scores on the source (quoted from `csa solve`; `CONTROLLER` is the
/// section's).
const SOURCE_SUCCESS: &str = include_str!("../../../docs/src/peg/source_success.md");

/// Where the hooks reach the planner.
const PEG_HOOKS: &str = include_str!("../../../docs/src/peg/peg_hooks.md");
