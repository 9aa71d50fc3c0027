//! The BC kind (DESIGN §6 `bc-thin`, `bc-nophase`, `bc-deep`, `bc-vision`; paper §VI-E, P3):
//! a behaviour-cloning policy trained on source demonstrations only replaces the scripted
//! solver in every closed loop, under *frozen* CSA. The single-factor operators are fitted
//! exactly as in `pick-residual` (probes along the scripted solver's trajectories), and
//! nothing is refitted for the policy; every residual arm then deploys its corrections around
//! the policy. Each seed trains its own policy ([`source_policy`]: a training seed from the
//! seed's own stream, its own demonstration episodes), so the intervals over seeds include
//! the training's variance; `shared = true` in `[bc.policy]` trains one policy (the
//! configured training seed) for every seed instead.
//!
//! With a `[bc.sensing]` table (`bc-vision`, P3-d) the cube and goal come from RGB-D +
//! segmentation on observation-corrected frames, as in `pick-l1`; the policy was trained on
//! the simulator's state.

use std::fmt::Write as _;
use std::path::Path;
use std::sync::Arc;

use csa_core::{ArmKind, Mask};
use serde::{Deserialize, Serialize};

use super::bc_policy::{
    BcPolicyConfig, SourcePolicy, fitted_with, policy_text, record_policy, write_policy_for,
};
use super::config::ResidualConfig;
use super::doc_parts::{arm_table, calibration_part};
pub use super::extras::SOURCE_SUCCESS;
use super::maintrack::{MAINTRACK_DOC, TEMPLATE, overview};
use super::pipeline::{Fitted, Perceive, RESIDUAL_ARMS};
use super::probes::validate_probes;
use super::{Kind, KindDoc, KindSettings, Protocol};
use crate::EvalError;
use crate::perception::Sensing;
use crate::rules::SinglesTable;
use crate::summary::{SeedResult, Summary};

/// The BC kind.
#[derive(Debug, Clone, Copy)]
pub struct Bc;

/// The BC kind's settings (the config's `[bc]` table).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BcConfig {
    /// Probes and fits, as in a residual protocol's `[residual]` table.
    pub residual: ResidualConfig,
    /// The policy and how it is trained.
    pub policy: BcPolicyConfig,
    /// Cube and goal from cameras, as an L1 protocol's `[l1.sensing]` (`bc-vision`); without
    /// it, the projected-pixel state.
    #[serde(default)]
    pub sensing: Option<Sensing>,
}

impl KindSettings for BcConfig {
    fn residual(&self) -> &ResidualConfig {
        &self.residual
    }

    fn residual_mut(&mut self) -> &mut ResidualConfig {
        &mut self.residual
    }

    fn quick(&mut self) {
        self.residual.quick();
        self.policy.quick();
    }
}

fn perceive(c: &BcConfig) -> Perceive {
    match &c.sensing {
        Some(s) => Perceive::Vision(Sensing {
            show_goal_marker: true,
            ..s.clone()
        }),
        None => Perceive::State,
    }
}

/// One seed's fits (the scripted solver's probes) with the source policy in every closed
/// loop.
fn fitted(
    protocol: &Protocol,
    c: &BcConfig,
    seed: u64,
) -> Result<(Fitted, Arc<SourcePolicy>), EvalError> {
    fitted_with(protocol, seed, &c.policy, perceive(c))
}

impl Kind for Bc {
    const NAME: &'static str = "bc";
    type Config = BcConfig;

    fn validate(&self, protocol: &Protocol, c: &BcConfig) -> Result<(), EvalError> {
        validate_probes(protocol, "bc.residual")?;
        if let Some(sensing) = &c.sensing {
            let scene = protocol.load_scene()?;
            sensing
                .check(&scene)
                .map_err(|reason| protocol.bad("bc.sensing", reason))?;
        }
        c.policy.validate(protocol, "bc.policy")
    }

    fn sensing(&self, _: &Protocol, c: &BcConfig) -> Option<Sensing> {
        match perceive(c) {
            Perceive::Vision(s) => Some(s),
            Perceive::State => None,
        }
    }

    fn arms(&self) -> &'static [ArmKind] {
        // The residual arms, each around the policy.
        &RESIDUAL_ARMS
    }

    fn run_seed(
        &self,
        protocol: &Protocol,
        c: &BcConfig,
        seed: u64,
        mixes: &[Mask],
    ) -> Result<SeedResult, EvalError> {
        let (mut fitted, source) = fitted(protocol, c, seed)?;
        let mut result = fitted.seed_result(protocol, seed)?;
        record_policy(&mut result, &source);
        fitted.run_mixes(protocol, seed, mixes, &mut result)?;
        Ok(result)
    }

    fn singles(
        &self,
        protocol: &Protocol,
        c: &BcConfig,
        seed: u64,
    ) -> Result<SinglesTable, EvalError> {
        let (mut fitted, _) = fitted(protocol, c, seed)?;
        fitted.singles(protocol, &mut Vec::new())
    }

    fn doc(&self) -> KindDoc {
        KindDoc {
            file: MAINTRACK_DOC,
            template: TEMPLATE,
        }
    }

    fn doc_overview(
        &self,
        _results_root: &Path,
        protocols: &[(&Protocol, Option<&Summary>)],
    ) -> Result<String, EvalError> {
        Ok(overview(protocols))
    }

    fn doc_section(&self, summary: &Summary, protocol: &Protocol, c: &BcConfig) -> String {
        let mut out = format!("## {}\n\n", summary.protocol);
        out += &policy_text(summary, &c.policy, protocol);
        if let Some(s) = &c.sensing {
            let _ = writeln!(
                out,
                "Perception: cube from {:?}, goal from {:?}, grasp from {:?} \
                 (`[bc.sensing]`, as in `pick-l1`); the policy was trained on the simulator's \
                 state.\n",
                s.object_cameras, s.goal_cameras, s.grasp
            );
        }
        out += &calibration_part(summary, protocol);
        out += &arm_table(summary, protocol);
        out
    }

    fn outputs(
        &self,
        protocol: &Protocol,
        c: &BcConfig,
        _summary: &Summary,
        dir: &Path,
    ) -> Result<(), EvalError> {
        write_policy_for(dir, protocol, &c.policy)
    }
}
