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
use super::residual::{
    Fitted, Perceive, arm_table, calibration_part, localization_kept_key, localization_key,
    perception_extras, success_rate, validate_probes,
};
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
            preamble: PREAMBLE.to_string(),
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

    let mut source = fitted.deployment(protocol, Mask::SOURCE)?;
    let success = success_rate(
        &mut source,
        fitted.perception.as_mut(),
        fitted.controller.as_ref(),
        &Correction::identity(),
        &fitted.episodes,
        &mut result.diverged,
    )?;
    let sensed = fitted.perception.take_stats();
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

const PREAMBLE: &str = "\
# Vision CSA: StackCube from rendered RGB-D + segmentation

Generated by `cargo xtask reproduce` from `results/<protocol>/main/summary.json`; do not edit. \
Every number in the *ours* columns is measured by this code on MuJoCo 2.2.2 (Mesa's software \
renderer); the *paper* column is the paper's (ManiSkill, SAPIEN). Arms, statistics and the \
Go/No-Go rule are the residual protocols' (`docs/CSA_RESIDUAL.md`).

What differs from the residual protocols is `E`. Every control step renders the deployed \
simulation's base camera at 128 × 128 (depth and segmentation, one render pass), applies the \
deployment's observation shift to the frames (the pixel translation moves depth and \
segmentation together; nearest-pixel resampling, the uncovered border marked missing), then the \
arm's observation correction (the inverse translation), and localizes each cube as a box fitted \
to the world points of its segmented pixels (`vision::localize_box`: the visible points lie on \
the faces towards the camera, so the fit puts them on the surface of a 4 cm cube rather than \
taking their centroid). The solver gets the cubes' centres and yaws from vision and the TCP \
from proprioception; the simulator's state is read for scoring only. What the controller \
believes of a cube is a small tracker: a fresh localization replaces the belief, unless the \
cube is partly hidden by something in front of it (the arm or the gripper, seen where a pixel \
next to the cube's outline is at least 2 cm nearer than the cube beside it, or where a ray \
that meets the fitted cube stops short of it) and a belief exists; then, and when \
localization fails outright (no pixel, cut by the border, no depth), the belief is kept, moving \
with the hand while the gripper touches the cube. From the base camera the arm hides the cubes \
for much of an episode, so *kept* is large even on the source.

The observation single is fitted from rendered RGB pairs at the exact-reset probe states \
(source and shifted deployment at the same state), by phase correlation with sub-pixel \
refinement; it never reads the ShiftSpec. `vision_oracle_obs` is composition with the true \
shift's inverse in place of that fit.

The localization error is the distance between a cube's estimated and true centre, averaged \
over every cube and step of an arm's episodes on a mix, then over seeds (95% bootstrap CI over \
seed means). The pose-error ratio is compose's localization error over zero shot's on the \
same mix.

## Revisions

- **Revision 1** (2026-12-16, the first full run; its held-out results had been seen: compose \
0.94, vision oracle-obs 0.94, oracle 0.93, GO). A code review found that the tracker stored its \
fallback guess (the table point on the camera's axis, used when a cube has never been seen) as \
if it were a measurement, so a later, partly hidden localization did not replace it, against \
the rule the tracker states. Fixed: any localization replaces the guess. The ShiftSpec, seeds, \
episode counts and fit settings are unchanged, and the protocol was rerun; the tables below are \
the rerun's. The change was made for the stated rule, not for the numbers, and it moved episode \
outcomes both ways (seed 6: the mixed oracle rose from 0.8 to 1.0, compose fell from 0.8 to \
0.6).
- **Revision 2** (2026-12-16, vision revision 2 in `config.toml`; revision 1's held-out \
results had been seen: compose 0.92, vision oracle-obs 0.92, oracle 0.93, GO). Two faults \
found while building the PickCube L1 protocols, fixed for what they are, not for the numbers: \
(1) recomputing a model's constants after an edit (every dynamics deployment's model copy) \
also recomputed its statistics, so those deployments rendered with a near plane of 0.1 m and a \
far plane of 1000 m instead of the scene's 0.01 m and 100 m (it cut a cube from the wrist \
camera; from the base camera it only coarsened depth); (2) the occlusion test judged a pixel \
next to a cube against the fitted cube only, so a fit pulled off by what it could not see \
(a finger over most of a cube) passed as unoccluded; a pixel next to the outline that is at \
least 2 cm nearer than the cube beside it now counts too. The ShiftSpec, seeds, episode counts \
and fit settings are unchanged; every seed was rerun (`csa run --fresh`) and the tables below \
are the rerun's: compose 0.94 [0.86, 1.00], vision oracle-obs 0.94, oracle 0.95, \
non-compositional 0.00, GO (per-seed 0.90); the calibration seeds still meet the rule (own \
inverse 0.97 / 0.97 / 1.00, zero shot 0.00).

## Where ours differ from the paper, and why we think so

- **Localization is far more accurate than the paper's** (see the source localization error \
below against its 2 cm). Our depth is the renderer's exact depth buffer with no sensor noise, \
and the fit knows the cube's size and that it stands upright; what is left is the pixel grid \
and what the arm hides. The paper's pipeline (ManiSkill's cameras, its own estimator) is not \
described in enough detail to say which of its parts cost the rest.
- **Compose is higher, and close to the vision stack's own ceiling.** The source solver \
perceiving from renders (*source success from vision* below) loses episodes where the arm \
hides a cube at the wrong moment; compose, the vision oracle and the mixed oracle are within a \
few points of it and of one another, so on these mixes the operators leave little beyond that \
to recover. With a less accurate localizer, compose would inherit its error too, as the \
paper's 0.72 suggests.
- **The observation fit is near exact** because the ShiftSpec's shift is a whole number of \
pixels, which phase correlation recovers to a few thousandths of a pixel on the task's renders \
(sub-pixel shifts: about a tenth of a pixel, `eval/tests/vision.rs`). The paper does not \
report its fit's error.
- **No non-compositional arm succeeds** (the paper's are at most 0.33 on the other tasks and \
0.00 here too: its +72 pp is over zero). Every single hurts by itself under our calibration \
rule, so a mix holds two breaking factors.

";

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
            ratios.push(format!("{mask} {:.2}", c / z));
        }
    }
    let source = interval_text(summary, SOURCE_LOCALIZATION).map_or("—".into(), |(_, t)| t);
    let fit = interval_text(summary, OBS_FIT_ERROR).map_or("—".into(), |(_, t)| t);
    let source_success = mean(SOURCE_SUCCESS).map_or("—".into(), |v| format!("{v:.2}"));
    let _ = writeln!(
        out,
        "\nPose-error ratio (compose / zero shot): {} (paper 0.33). Source localization error: {source} cm, source success from vision {source_success} (paper: about 2.0 cm). Observation fit's distance from the true shift: {fit} px.\n",
        if ratios.is_empty() {
            "—".to_string()
        } else {
            ratios.join(", ")
        }
    );
    let _ = writeln!(
        out,
        "Decision: **{}** (per-seed GO rate {:.2}; paper 0.6). Diverged episodes: {}.\n\nPaper: {}.\n",
        if summary.go { "GO" } else { "NO-GO" },
        summary.go_rate,
        summary.diverged_episodes,
        protocol.paper.notes
    );
    out
}
