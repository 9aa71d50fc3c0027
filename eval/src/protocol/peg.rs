//! The Peg kind (DESIGN §6 `peg-pose7`; paper §V-E, Table V): PegInsertionSide's planner-based
//! solver (`tasks`' `PegSolver`: its plan replayed through `pd_ee_delta_pose`, each step's
//! planned joints converted online to a TCP delta by forward kinematics) under the residual
//! protocols' operators. The probes, fits, arms and decision are the residual kind's
//! (`residual::Fitted`); the CSA hooks act on the replayed commands: the observation inverse
//! on the perceived peg and hole, the policy inverse on the TCP translation the conversion
//! emits, the dynamics correction on the whole TCP command. The task changes its scene's
//! sizes every episode; the probes configure each deployment for the episode of the state
//! they restore (`tasks::Env::configure`).
//!
//! `peg-joint8`, the same plan replayed in `pd_joint_pos` with the hooks on joint commands, is
//! not built: the residual operators' state and corrections are in TCP space, and a
//! joint-space dynamics operator is its own piece of work.

use std::fmt::Write as _;
use std::path::Path;

use csa_core::{ArmKind, Holdout, Mask};
use serde::{Deserialize, Serialize};

use super::residual::{ResidualConfig, validate_probes};
use super::{KindDoc, Protocol, ProtocolKind};
use crate::EvalError;
use crate::rules::{ComposeVsOracle, DecisionRule, SinglesTable};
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

impl PegConfig {
    pub(super) fn quick(&mut self) {
        self.residual.quick();
    }
}

/// The task the kind runs on.
const TASK: &str = "PegInsertionSide-v1";

impl ProtocolKind for Peg {
    fn name(&self) -> &'static str {
        "peg"
    }

    fn validate(&self, protocol: &Protocol) -> Result<(), EvalError> {
        if protocol.common.task != TASK {
            return Err(protocol.bad(
                "task",
                format!(
                    "the peg kind runs PegInsertionSide's planner, not {}",
                    protocol.common.task
                ),
            ));
        }
        if protocol.common.controller == tasks::ControlMode::PdJointPos {
            return Err(protocol.bad(
                "controller",
                "peg-joint8 (pd_joint_pos with the hooks on joint commands) is not built yet: \
                 the residual operators act on pd_ee_delta_pose commands; use \
                 pd_ee_delta_pose (peg-pose7)",
            ));
        }
        validate_probes(protocol, "peg.residual")
    }

    fn arms(&self) -> &'static [ArmKind] {
        super::residual::ARMS.as_slice()
    }

    fn held_out(&self) -> &'static [Mask] {
        &Holdout::HELD_OUT
    }

    fn run_seed(
        &self,
        protocol: &Protocol,
        seed: u64,
        mixes: &[Mask],
    ) -> Result<SeedResult, EvalError> {
        super::residual::Residual.run_seed(protocol, seed, mixes)
    }

    fn singles(&self, protocol: &Protocol, seed: u64) -> Result<SinglesTable, EvalError> {
        super::residual::Residual.singles(protocol, seed)
    }

    fn decision(&self) -> &'static dyn DecisionRule {
        &ComposeVsOracle
    }

    fn doc(&self) -> KindDoc {
        KindDoc {
            file: super::bc::MAINTRACK_DOC,
            preamble: super::bc::PREAMBLE.to_string(),
        }
    }

    fn doc_overview(
        &self,
        _results_root: &Path,
        protocols: &[(&Protocol, Option<&Summary>)],
    ) -> Result<String, EvalError> {
        Ok(super::bc::overview(protocols))
    }

    fn doc_section(&self, summary: &Summary, protocol: &Protocol) -> String {
        let mut out = super::residual::section(summary, protocol);
        let _ = writeln!(out, "{PEG_NOTES}");
        out
    }
}

/// What a Peg section says beyond the residual tables.
const PEG_NOTES: &str = "\
The controller is PegInsertionSide's own planner (`tasks`' `PegSolver`: ManiSkill's waypoints, \
straight TCP paths through our damped-least-squares IK, trapezoidal timing at 1 rad/s and \
3 rad/s², three refinements of the pre-insert pose on the perceived peg), replayed in \
`pd_ee_delta_pose` by converting each step's planned joints to a TCP delta. Its source success \
is 1.00 on seeds 0–99 and 0–299 within the solver's budget of 200 control steps, which every \
arm's episodes get; within ManiSkill's `max_episode_steps` of 100 it is 0.60 (`csa solve --task \
PegInsertionSide-v1 --controller pd_ee_delta_pose --seeds 0..100`). The planner replans each segment from the state it perceives, \
so every CSA hook reaches it: the observation inverse moves the perceived peg and hole, the \
policy inverse and the dynamics correction act on each converted command.
";
