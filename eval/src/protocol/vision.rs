//! The vision kind (DESIGN §6 `stack-vision`): the residual protocol with perception from
//! rendered frames. Per seed, the observation single is fitted on rendered RGB pairs at the
//! exact-reset probe states (phase correlation, never read from the ShiftSpec), and every
//! closed loop renders the deployment's base camera each step, shifts the frames by the
//! deployment's observation shift, shifts them back by the arm's correction, and localizes
//! the cubes from depth and segmentation ([`crate::perception::VisionPerception`]). The
//! policy and dynamics operators are the residual kind's. Arms: the residual set plus
//! `vision_oracle_obs`, composition with the true shift's observation inverse.

use std::fmt::Write as _;
use std::sync::Arc;

use csa_core::{ArmKind, Mask};
use serde::{Deserialize, Serialize};

use super::config::ResidualConfig;
use super::doc_parts::{arm_table, calibration_part, decision_text, interval_text};
use super::extras::{localization_kept_key, localization_key};
use super::probes::validate_probes;
use super::rendered::{
    ARMS, OBS_FIT_ERROR, SOURCE_LOCALIZATION, SOURCE_SUCCESS, run_seed_sensing, singles_sensing,
};
use super::{Kind, KindDoc, KindSettings, Protocol};
use crate::EvalError;
use crate::deploy::{MakeController, Scripted};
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

/// The mixes with the observation factor: obs∘dyn and the triple.
const HELD_OUT: [Mask; 2] = [Mask::OBS_DYNAMICS, Mask::ALL];

impl Kind for Vision {
    const NAME: &'static str = "vision";
    type Config = VisionConfig;

    fn validate(&self, protocol: &Protocol, _: &VisionConfig) -> Result<(), EvalError> {
        validate_probes(protocol, "vision.residual")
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
        run_seed_sensing(
            protocol,
            seed,
            mixes,
            Sensing::default(),
            Arc::new(Scripted),
        )
    }

    fn run_seed_by(
        &self,
        protocol: &Protocol,
        _: &VisionConfig,
        seed: u64,
        mixes: &[Mask],
        controller: Arc<dyn MakeController>,
    ) -> Option<Result<SeedResult, EvalError>> {
        Some(run_seed_sensing(
            protocol,
            seed,
            mixes,
            Sensing::default(),
            controller,
        ))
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
        }
    }

    fn doc_section(&self, summary: &Summary, protocol: &Protocol, _: &VisionConfig) -> String {
        section(summary, protocol)
    }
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
        "\nPose-error ratio (compose / zero shot; ratio of means over seeds, 95% bootstrap over seeds): {}. Source localization error: {source} cm, source success from vision {source_success}. Observation fit's distance from the true shift: {fit} px.\n",
        if ratios.is_empty() {
            "—".to_string()
        } else {
            ratios.join(", ")
        }
    );
    let _ = writeln!(
        out,
        "Decision: {} (per-seed GO rate {:.2}). Diverged episodes: {}.\n\nPaper: {}.\n",
        decision_text(summary),
        summary.go_rate,
        summary.diverged_episodes,
        protocol.paper.notes
    );
    out
}
