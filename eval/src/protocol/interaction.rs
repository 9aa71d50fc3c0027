//! The interaction kind (issue 33): composition on a shift family the paper's operator
//! classes cannot invert exactly, with the richer class the family needs fitted on its
//! single like any other operator. Probes, fits, arms and decision are the residual kind's
//! (`pipeline::Fitted`); the policy block is fitted in the actuator class
//! (`identify.actuator_knots`, [`csa_core::ident::actuator::AxisCurves`]), with
//! `identify.camera_motion` the observation block in the view class
//! ([`csa_core::ident::view`]), and each mix also scores `compose_linear`: the same
//! composition with both blocks left in the paper's classes (the linear remap, the pixel
//! translation), so a reader sees what the classes cost in a mix. `compose_linear` is
//! compositional, so it is no baseline of the decision.

use std::sync::Arc;

use csa_core::{ArmKind, Mask, arms};

use super::config::ResidualConfig;
use super::doc_parts::{composition_cost, section};
use super::pipeline::{Fitted, RESIDUAL_ARMS, residual_singles};
use super::probes::validate_probes;
use super::{Kind, KindDoc, Protocol};
use crate::EvalError;
use crate::deploy::{MakeController, Scripted};
use crate::rules::SinglesTable;
use crate::summary::{SeedResult, Summary};

/// The interaction kind.
#[derive(Debug, Clone, Copy)]
pub struct Interaction;

/// The residual arms, then the linear class's composition.
pub const ARMS: [ArmKind; 7] = [
    RESIDUAL_ARMS[0],
    RESIDUAL_ARMS[1],
    RESIDUAL_ARMS[2],
    RESIDUAL_ARMS[3],
    RESIDUAL_ARMS[4],
    RESIDUAL_ARMS[5],
    ArmKind::ComposeLinear,
];

impl Kind for Interaction {
    const NAME: &'static str = "interaction";
    type Config = ResidualConfig;

    fn validate(&self, protocol: &Protocol, config: &ResidualConfig) -> Result<(), EvalError> {
        if config.identify.actuator_knots == 0 {
            return Err(protocol.bad(
                "interaction.identify.actuator_knots",
                "the interaction kind compares the policy block's actuator class with the \
                 paper's linear one, so it needs the actuator curves' knots (e.g. 21); a \
                 protocol in the linear class alone is a residual protocol",
            ));
        }
        let has_actuator = protocol
            .spec
            .policy
            .as_ref()
            .is_some_and(|p| p.deadzone.is_some() || p.saturation.is_some());
        if !has_actuator {
            return Err(protocol.bad(
                "shift.policy",
                "the interaction kind's policy factor is the actuator family: give \
                 shift.policy.deadzone or shift.policy.saturation",
            ));
        }
        validate_probes(protocol, Self::NAME)
    }

    fn splits_factors(&self) -> bool {
        true
    }

    fn arms(&self) -> &'static [ArmKind] {
        &ARMS
    }

    fn run_seed(
        &self,
        protocol: &Protocol,
        _: &ResidualConfig,
        seed: u64,
        mixes: &[Mask],
    ) -> Result<SeedResult, EvalError> {
        interaction_seed(protocol, seed, mixes, Arc::new(Scripted))
    }

    fn run_seed_by(
        &self,
        protocol: &Protocol,
        _: &ResidualConfig,
        seed: u64,
        mixes: &[Mask],
        controller: Arc<dyn MakeController>,
    ) -> Option<Result<SeedResult, EvalError>> {
        Some(interaction_seed(protocol, seed, mixes, controller))
    }

    fn singles(
        &self,
        protocol: &Protocol,
        _: &ResidualConfig,
        seed: u64,
    ) -> Result<SinglesTable, EvalError> {
        residual_singles(protocol, seed)
    }

    fn doc(&self) -> KindDoc {
        KindDoc {
            file: "CSA_INTERACTIONS.md",
            template: include_str!("../../../docs/src/CSA_INTERACTIONS.md"),
        }
    }

    fn doc_section(&self, summary: &Summary, protocol: &Protocol, _: &ResidualConfig) -> String {
        section(summary, protocol)
    }

    fn doc_overview(
        &self,
        results_root: &std::path::Path,
        protocols: &[(&Protocol, Option<&Summary>)],
    ) -> Result<String, EvalError> {
        let mut out = String::from(
            "## Composition against its singles

",
        );
        for (protocol, summary) in protocols {
            if summary.is_some() {
                out += &composition_cost(results_root, protocol)?;
            }
        }
        Ok(out)
    }
}

/// One seed: the residual pipeline with `controller` in its closed loops, and on each mix
/// the linear class's composition beside the arms.
fn interaction_seed(
    protocol: &Protocol,
    seed: u64,
    mixes: &[Mask],
    controller: Arc<dyn MakeController>,
) -> Result<SeedResult, EvalError> {
    let mut fitted = Fitted::new_by(protocol, seed, controller)?;
    let mut result = fitted.seed_result(protocol, seed)?;
    for &mask in mixes {
        fitted.run_mix(protocol, seed, mask, &mut result, &mut |fits, score| {
            let linear = arms::compose_linear(fits, mask)?;
            Ok(vec![(ArmKind::ComposeLinear, score(&linear.correction)?)])
        })?;
    }
    Ok(result)
}
