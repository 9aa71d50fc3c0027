//! The vision kind (DESIGN §6 `stack-vision`): the residual protocol with perception from
//! rendered frames. Per seed, the observation single is fitted on rendered RGB pairs at the
//! exact-reset probe states (phase correlation, never read from the ShiftSpec), and every
//! closed loop renders the deployment's base camera each step, shifts the frames by the
//! deployment's observation shift, shifts them back by the arm's correction, and localizes
//! the cubes from depth and segmentation ([`crate::perception::VisionPerception`]). The
//! policy and dynamics operators are the residual kind's. Arms: the residual set plus
//! `vision_oracle_obs`, composition with the true shift's observation inverse.

use std::fmt::Write as _;

use csa_core::{ArmKind, Correction, Factor, Mask, arms};
use serde::{Deserialize, Serialize};

use super::config::ResidualConfig;
use super::doc_parts::{arm_table, calibration_part, decision_text};
use super::extras::{localization_kept_key, localization_key, perception_extras};
use super::pipeline::{Fitted, Perceive};
use super::probes::validate_probes;
use super::{Kind, KindDoc, KindSettings, Protocol};
use crate::EvalError;
use crate::perception::Sensing;
use crate::rules::SinglesTable;
use crate::stats;
use crate::summary::{SeedResult, Summary};

/// The vision kind.
#[derive(Debug, Clone, Copy)]
pub struct Vision;

/// The vision kind's settings (the config's `[vision]` table).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VisionConfig {
    /// Probes and fits, as in a residual protocol's `[residual]` table.
    pub residual: ResidualConfig,
}

impl KindSettings for VisionConfig {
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

pub(super) const ARMS: [ArmKind; 7] = [
    ArmKind::ZeroShot,
    ArmKind::BestSingle,
    ArmKind::ParamAverage,
    ArmKind::Compose,
    ArmKind::ComposeFewshot,
    ArmKind::VisionOracleObs,
    ArmKind::OracleMixed,
];

/// The mixes with the observation factor: obs∘dyn and the triple.
const HELD_OUT: [Mask; 2] = [Mask::OBS_DYNAMICS, Mask::ALL];

/// Extras: the observation fit's distance from the true pixel shift (px), and the source
/// deployment's localization (the solver under no shift, perceiving from renders).
pub const OBS_FIT_ERROR: &str = "obs_fit_error_px";
pub const SOURCE_LOCALIZATION: &str = "localization_error_cm_source";
pub const SOURCE_SUCCESS: &str = "source_success";

impl Kind for Vision {
    const NAME: &'static str = "vision";
    type Config = VisionConfig;

    fn validate(&self, protocol: &Protocol, _: &VisionConfig) -> Result<(), EvalError> {
        validate_rendered(protocol, "vision.residual")
    }

    fn sensing(&self, _: &Protocol, _: &VisionConfig) -> Option<Sensing> {
        Some(Sensing::default())
    }

    fn arms(&self) -> &'static [ArmKind] {
        &ARMS
    }

    fn held_out(&self) -> &'static [Mask] {
        &HELD_OUT
    }

    fn run_seed(
        &self,
        protocol: &Protocol,
        _: &VisionConfig,
        seed: u64,
        mixes: &[Mask],
    ) -> Result<SeedResult, EvalError> {
        run_seed_sensing(protocol, seed, mixes, Sensing::default())
    }

    fn singles(
        &self,
        protocol: &Protocol,
        _: &VisionConfig,
        seed: u64,
    ) -> Result<SinglesTable, EvalError> {
        singles_sensing(protocol, seed, Sensing::default())
    }

    fn doc(&self) -> KindDoc {
        KindDoc {
            file: "CSA_VISION.md",
            template: include_str!("../../../docs/src/CSA_VISION.md"),
            parts: Vec::new(),
        }
    }

    fn doc_section(&self, summary: &Summary, protocol: &Protocol, _: &VisionConfig) -> String {
        section(summary, protocol)
    }
}

/// The rules of a kind that perceives from renders: the residual probes' (their table is
/// `table`), and an observation shift smaller than the sensor image.
pub(super) fn validate_rendered(protocol: &Protocol, table: &str) -> Result<(), EvalError> {
    validate_probes(protocol, table)?;
    let size = tasks::shift::PERCEPTION_SIZE;
    protocol
        .spec
        .check_image_size(size, size)
        .map_err(|e| protocol.bad(&format!("shift.{}", e.field().unwrap_or("")), e.to_string()))
}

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
) -> Result<SeedResult, EvalError> {
    let mut fitted = Fitted::sensing(protocol, seed, Perceive::Vision(sensing))?;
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

/// A per-seed extra's mean and its text with the 95% bootstrap interval.
pub(super) fn interval_text(summary: &Summary, key: &str) -> Option<(f64, String)> {
    let per_seed = summary.extras_per_seed.get(key)?;
    if per_seed.is_empty() {
        return None;
    }
    let i = stats::interval(per_seed, summary.bootstrap_resamples, 0);
    Some((
        i.mean,
        format!(
            "{:.2} [{:.2}, {:.2}]",
            i.mean, i.ci95_bootstrap[0], i.ci95_bootstrap[1]
        ),
    ))
}

fn section(summary: &Summary, protocol: &Protocol) -> String {
    let mut out = String::new();
    let _ = writeln!(out, "## {}\n", summary.protocol);
    out += &calibration_part(summary, protocol);
    out += &arm_table(summary, protocol);
    let _ = writeln!(
        out,
        "\n### Localization (cm; mean over seeds, 95% bootstrap CI; kept: share of cube estimates where the belief was kept, the cube being hidden or partly hidden)\n"
    );
    let _ = writeln!(out, "| arm | mix | error (cm) | kept |\n|---|---|---|---|");
    for &mask in &HELD_OUT {
        for arm in ARMS {
            let Some((_, text)) = interval_text(summary, &localization_key(arm, mask)) else {
                continue;
            };
            let kept = summary
                .extras_mean
                .get(&localization_kept_key(arm, mask))
                .map_or("—".to_string(), |f| format!("{f:.3}"));
            let _ = writeln!(out, "| {arm} | {mask} | {text} | {kept} |");
        }
    }
    let mean = |k: &str| summary.extras_mean.get(k).copied();
    let mut ratios = Vec::new();
    for &mask in &HELD_OUT {
        if let (Some(c), Some(z)) = (
            mean(&localization_key(ArmKind::Compose, mask)),
            mean(&localization_key(ArmKind::ZeroShot, mask)),
        ) && z > 0.0
        {
            // The ratio of means over seeds, with a bootstrap of it (seeds resampled in
            // pairs), where every seed measured both.
            let per_seed = |a: ArmKind| summary.extras_per_seed.get(&localization_key(a, mask));
            let interval = match (per_seed(ArmKind::Compose), per_seed(ArmKind::ZeroShot)) {
                (Some(num), Some(den))
                    if num.len() == summary.n_seeds && den.len() == summary.n_seeds =>
                {
                    let [lo, hi] = stats::ratio_interval(num, den, summary.bootstrap_resamples, 0);
                    format!(" [{lo:.2}, {hi:.2}]")
                }
                _ => String::new(),
            };
            ratios.push(format!("{mask} {:.2}{interval}", c / z));
        }
    }
    let source = interval_text(summary, SOURCE_LOCALIZATION).map_or("—".into(), |(_, t)| t);
    let fit = interval_text(summary, OBS_FIT_ERROR).map_or("—".into(), |(_, t)| t);
    let source_success = mean(SOURCE_SUCCESS).map_or("—".into(), |v| format!("{v:.2}"));
    let _ = writeln!(
        out,
        "\nPose-error ratio (compose / zero shot; ratio of means over seeds, 95% bootstrap over seeds): {} (paper 0.33). Source localization error: {source} cm, source success from vision {source_success} (paper: about 2.0 cm). Observation fit's distance from the true shift: {fit} px.\n",
        if ratios.is_empty() {
            "—".to_string()
        } else {
            ratios.join(", ")
        }
    );
    let _ = writeln!(
        out,
        "Decision: {} (per-seed GO rate {:.2}; paper 0.6). Diverged episodes: {}.\n\nPaper: {}.\n",
        decision_text(summary),
        summary.go_rate,
        summary.diverged_episodes,
        protocol.paper.notes
    );
    out
}
