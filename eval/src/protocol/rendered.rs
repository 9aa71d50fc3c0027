//! One seed of a protocol that perceives from rendered frames (the vision and L1 kinds): the residual fits with the observation single fitted
//! on renders, the source's success and localization from vision, then every residual arm
//! and `vision_oracle_obs` on each held-out mix.

use std::sync::Arc;

use csa_core::{ArmKind, Correction, Factor, Mask, arms};

use super::Protocol;
use super::extras::perception_extras;
use super::pipeline::{Fitted, Perceive};
use crate::EvalError;
use crate::deploy::MakeController;
use crate::perception::Sensing;
use crate::rules::SinglesTable;
use crate::summary::SeedResult;

/// The arms of a rendered-perception kind: the residual set and `vision_oracle_obs`.
pub const ARMS: [ArmKind; 7] = [
    ArmKind::ZeroShot,
    ArmKind::BestSingle,
    ArmKind::ParamAverage,
    ArmKind::Compose,
    ArmKind::ComposeFewshot,
    ArmKind::VisionOracleObs,
    ArmKind::OracleMixed,
];

/// Extras: the observation fit's distance from the true pixel shift (px), and the source
/// deployment's localization (the solver under no shift, perceiving from renders).
pub const OBS_FIT_ERROR: &str = "obs_fit_error_px";
pub const SOURCE_LOCALIZATION: &str = "localization_error_cm_source";
pub const SOURCE_SUCCESS: &str = "source_success";

/// Zero shot and own inverse of each single, perceiving through `sensing`.
pub(super) fn singles_sensing(
    protocol: &Protocol,
    seed: u64,
    sensing: Sensing,
) -> Result<SinglesTable, EvalError> {
    Fitted::sensing(protocol, seed, Perceive::Vision(sensing))?.singles(protocol, &mut Vec::new())
}

/// One seed of a vision protocol whose perception reads `sensing`'s cameras (the vision and
/// L1 kinds): the residual fits with the observation single fitted on renders, the source's
/// success and localization from vision, then every residual arm and `vision_oracle_obs` on
/// each mix of `mixes`.
pub(super) fn run_seed_sensing(
    protocol: &Protocol,
    seed: u64,
    mixes: &[Mask],
    sensing: Sensing,
    controller: Arc<dyn MakeController>,
) -> Result<SeedResult, EvalError> {
    let mut fitted = Fitted::sensing(protocol, seed, Perceive::Vision(sensing))?;
    fitted.controller = controller;
    let mut result = fitted.seed_result(protocol, seed)?;
    let truth = fitted.true_pixel();
    // The fitted translation is what the observation single's inverse undoes.
    let fitted_offset = arms::single(&fitted.fits, Factor::Obs)?
        .correction
        .obs
        .pixel_offset;
    let error =
        ((fitted_offset[0] + truth[0]).powi(2) + (fitted_offset[1] + truth[1]).powi(2)).sqrt();
    result.extras.insert(OBS_FIT_ERROR.into(), error);

    let scored = fitted.score_on(protocol, Mask::SOURCE, &Correction::identity())?;
    result.diverged.extend(scored.diverged.iter().cloned());
    let (success, sensed) = (scored.success, scored.stats);
    result.extras.insert(SOURCE_SUCCESS.into(), success);
    if let Some(e) = sensed.mean_error() {
        result.extras.insert(SOURCE_LOCALIZATION.into(), 100.0 * e);
    }
    if let Some(sensing) = &fitted.sensing {
        result
            .extras
            .extend(perception_extras(&sensed, sensing, "source"));
    }

    for &mask in mixes {
        fitted.run_mix(protocol, seed, mask, &mut result, &mut |fits, score| {
            let arm = arms::vision_oracle_obs(fits, mask, truth)?;
            Ok(vec![(arm.kind, score(&arm.correction)?)])
        })?;
    }
    Ok(result)
}
