//! The IGA kind (paper §VII, DESIGN §6 `iga`): Intervention-Gated Adaptation as a negative
//! control. A gate reads which modules changed from a few probe residuals of the deployment,
//! and only those modules' single corrections are deployed. Per seed, on the residual
//! protocols' probes and fits:
//!
//! - the source-calibrated threshold gate (`csa_core::gate::ThresholdGate`, on the raw
//!   dynamics residual as in the paper, and once more on the remap-cancelled one) and the
//!   learned gate (`models::gate::LearnedGate`) are fitted on draws of the training
//!   deployments (source, singles, obs∘pol) only, each deployment with its own stream;
//! - the gates are scored on fresh draws of all eight deployments, per module and per group
//!   (source, singles, consistency mix, held-out mixes): the per-module accuracy and the
//!   confusion counts go into the seed's extras;
//! - on each held-out mix, besides the residual arms: `iga` and `iga_learned` deploy what
//!   their gate flagged on the mix's first scoring draw, `iga_oracle_sparse` routes by the
//!   true mask, and `full_update` deploys every single whatever the mix.
//!
//! GO for IGA as a method follows [`GateVsOracle`]: the gated arm within 5 pp of the oracle
//! and 8 pp above the best fixed arm.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::sync::Arc;

use csa_core::arms;
use csa_core::gate::{
    Confusion, DynamicsReading, Gate, GateSample, ThresholdGate, gate_samples, measure_residuals,
};
use csa_core::profile::span;
use csa_core::{ArmKind, Deployment, Factor, Mask, TrainMask};
use models::gate::LearnedGate;
use serde::{Deserialize, Serialize};

use super::config::ResidualConfig;
use super::doc_parts::{arm_table, calibration_part, decision_text};
use super::pipeline::Fitted;
use super::probes::validate_probes;
use super::streams::{Purpose, rng};
use super::{Kind, KindDoc, KindSettings, Protocol};
use crate::EvalError;
use crate::deploy::{MakeController, Scripted};
use crate::rules::{DecisionRule, GateVsOracle, SinglesTable};
use crate::summary::{SeedResult, Summary};

/// The IGA kind.
#[derive(Debug, Clone, Copy)]
pub struct Iga;

/// The IGA kind's settings (the config's `[iga]` table).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IgaConfig {
    /// Residual draws per training deployment: the learned gate's training set, and (the
    /// source's) the threshold gate's calibration.
    pub train_draws: usize,
    /// Fresh draws per deployment the gates are scored on; the arms route on the first.
    pub score_draws: usize,
    /// The threshold gate flags a residual above this quantile of its source draws.
    pub quantile: f64,
    /// L2 weight of the learned gate's regressions (standardized log residuals).
    #[serde(default = "default_l2")]
    pub l2: f64,
    /// Probes and fits, as in a residual protocol's `[residual]` table.
    pub residual: ResidualConfig,
}

fn default_l2() -> f64 {
    models::gate::DEFAULT_L2
}

impl KindSettings for IgaConfig {
    fn residual(&self) -> &ResidualConfig {
        &self.residual
    }

    fn residual_mut(&mut self) -> &mut ResidualConfig {
        &mut self.residual
    }

    fn quick(&mut self) {
        self.residual.quick();
        self.train_draws = self.train_draws.min(4);
        self.score_draws = 1;
    }
}

const ARMS: [ArmKind; 10] = [
    ArmKind::ZeroShot,
    ArmKind::BestSingle,
    ArmKind::ParamAverage,
    ArmKind::FullUpdate,
    ArmKind::Compose,
    ArmKind::ComposeFewshot,
    ArmKind::Iga,
    ArmKind::IgaLearned,
    ArmKind::IgaOracleSparse,
    ArmKind::OracleMixed,
];

/// The training deployments: everything but the held-out mixes.
const TRAINING: [Mask; 5] = [
    Mask::SOURCE,
    Mask::OBS,
    Mask::POLICY,
    Mask::DYNAMICS,
    Mask::OBS_POLICY,
];

/// The gates, in the order of their extras keys: the paper's source-calibrated gate (raw
/// dynamics residual; it routes `iga`), the same with the remap cancelled (scored only, to
/// show what the raw reading costs), and the learned gate (it routes `iga_learned`).
const GATES: [&str; 3] = ["threshold", "threshold_cancelled", "learned"];

/// The groups of deployments accuracy is reported on.
const GROUPS: [&str; 4] = ["source", "singles", "consistency", "held_out"];

fn group(mask: Mask) -> &'static str {
    match mask.count() {
        0 => "source",
        1 => "singles",
        _ if mask.is_held_out() => "held_out",
        _ => "consistency",
    }
}

/// The extras key of a gate's score on one module and group, e.g.
/// `gate_threshold_dyn_held_out_accuracy`; `what` is `accuracy`, `tp`, `fp`, `tn` or `fn`.
pub fn gate_key(gate: &str, factor: Factor, group: &str, what: &str) -> String {
    format!("gate_{gate}_{}_{group}_{what}", factor.mask())
}

impl Kind for Iga {
    const NAME: &'static str = "iga";
    type Config = IgaConfig;

    fn validate(&self, protocol: &Protocol, c: &IgaConfig) -> Result<(), EvalError> {
        validate_probes(protocol, "iga.residual")?;
        if c.train_draws < 2 {
            return Err(protocol.bad(
                "iga.train_draws",
                "the gates need at least 2 draws per training deployment",
            ));
        }
        if c.score_draws == 0 {
            return Err(protocol.bad("iga.score_draws", "must be at least 1"));
        }
        if !(c.quantile > 0.0 && c.quantile < 1.0) {
            return Err(protocol.bad(
                "iga.quantile",
                format!("must be strictly between 0 and 1, got {}", c.quantile),
            ));
        }
        if !(c.l2 > 0.0 && c.l2.is_finite()) {
            return Err(protocol.bad("iga.l2", format!("must be positive, got {}", c.l2)));
        }
        let identify = &c.residual.identify;
        for (field, n) in [
            (
                "iga.residual.identify.n_fewshot_obs",
                identify.n_fewshot_obs,
            ),
            (
                "iga.residual.identify.n_fewshot_sequences",
                identify.n_fewshot_sequences,
            ),
            (
                "iga.residual.identify.n_fewshot_transitions",
                identify.n_fewshot_transitions,
            ),
        ] {
            if n == 0 {
                return Err(protocol.bad(
                    field,
                    "the gate reads one residual per module from these probes; must be at least 1",
                ));
            }
        }
        Ok(())
    }

    fn arms(&self) -> &'static [ArmKind] {
        &ARMS
    }

    fn run_seed(
        &self,
        protocol: &Protocol,
        c: &IgaConfig,
        seed: u64,
        mixes: &[Mask],
    ) -> Result<SeedResult, EvalError> {
        iga_seed(protocol, c, seed, mixes, Arc::new(Scripted))
    }

    fn run_seed_by(
        &self,
        protocol: &Protocol,
        c: &IgaConfig,
        seed: u64,
        mixes: &[Mask],
        controller: Arc<dyn MakeController>,
    ) -> Option<Result<SeedResult, EvalError>> {
        Some(iga_seed(protocol, c, seed, mixes, controller))
    }

    fn singles(
        &self,
        protocol: &Protocol,
        _: &IgaConfig,
        seed: u64,
    ) -> Result<SinglesTable, EvalError> {
        Fitted::new(protocol, seed)?.singles(protocol, &mut Vec::new())
    }

    fn decision(&self) -> &'static dyn DecisionRule {
        &GateVsOracle { arm: ArmKind::Iga }
    }

    fn doc(&self) -> KindDoc {
        KindDoc {
            file: "CSA_IGA.md",
            template: include_str!("../../../docs/src/CSA_IGA.md"),
        }
    }

    fn doc_section(&self, summary: &Summary, protocol: &Protocol, c: &IgaConfig) -> String {
        section(summary, protocol, c)
    }
}

fn section(summary: &Summary, protocol: &Protocol, c: &IgaConfig) -> String {
    let mut out = String::new();
    let _ = writeln!(out, "## {}\n", summary.protocol);
    out += &calibration_part(summary, protocol);
    out += &arm_table(summary, protocol);
    let total = |key: String| {
        summary
            .extras_per_seed
            .get(&key)
            .map(|v| v.iter().sum::<f64>())
    };
    let _ = writeln!(
        out,
        "\n### Gate accuracy per module\n\nThreshold gate: {:.2} quantile of {} source draws per seed. Learned gate: {} draws of each of the 5 training deployments per seed, L2 {}. Scored on {} fresh draws of each deployment per seed, {} seeds; accuracy is the share of correct calls, pooled over seeds.\n",
        c.quantile, c.train_draws, c.train_draws, c.l2, c.score_draws, summary.n_seeds
    );
    let _ = writeln!(
        out,
        "| gate | module | source | singles | consistency (obs+pol) | held-out mixes |\n|---|---|---|---|---|---|"
    );
    for gate in GATES {
        for f in Factor::ALL {
            let cells: Vec<String> = GROUPS
                .iter()
                .map(|grp| {
                    let k = |what| total(gate_key(gate, f, grp, what)).unwrap_or(0.0);
                    let (right, n) = (k("tp") + k("tn"), k("tp") + k("tn") + k("fp") + k("fn"));
                    if n > 0.0 {
                        format!("{:.2} ({right:.0}/{n:.0})", right / n)
                    } else {
                        "—".into()
                    }
                })
                .collect();
            let _ = writeln!(out, "| {gate} | {f} | {} |", cells.join(" | "));
        }
    }
    let _ = writeln!(
        out,
        "\nConfusion on the held-out mixes, pooled over seeds (TP / FP / TN / FN):\n\n| gate | obs | pol | dyn |\n|---|---|---|---|"
    );
    for gate in GATES {
        let cells: Vec<String> = Factor::ALL
            .iter()
            .map(|&f| {
                let k = |what| total(gate_key(gate, f, "held_out", what)).unwrap_or(0.0);
                format!(
                    "{:.0} / {:.0} / {:.0} / {:.0}",
                    k("tp"),
                    k("fp"),
                    k("tn"),
                    k("fn")
                )
            })
            .collect();
        let _ = writeln!(out, "| {gate} | {} |", cells.join(" | "));
    }
    let mean_of = |arm: ArmKind| summary.arms.get(&arm).map(|a| a.success_mean);
    let learned_go = GateVsOracle {
        arm: ArmKind::IgaLearned,
    }
    .go(&mean_of, &|k| summary.extras_mean.get(k).copied());
    let _ = writeln!(
        out,
        "\nDecision for IGA (threshold gate): {} (per-seed GO rate {:.2}). With the learned gate: **{}**. Diverged episodes: {}.\n\nPaper: {}.\n",
        decision_text(summary),
        summary.go_rate,
        if learned_go { "GO" } else { "NO-GO" },
        summary.diverged_episodes,
        protocol.paper.notes
    );
    out
}

/// One seed with `controller` in its closed loops: the gates trained on the training
/// masks' draws, scored on fresh draws of every deployment, and on each mix the gated arms.
fn iga_seed(
    protocol: &Protocol,
    c: &IgaConfig,
    seed: u64,
    mixes: &[Mask],
    controller: Arc<dyn MakeController>,
) -> Result<SeedResult, EvalError> {
    let identify = &c.residual.identify;
    let mut fitted = Fitted::new_by(protocol, seed, controller)?;
    let mut result = fitted.seed_result(protocol, seed)?;
    let source_model = fitted.fits.generators.source().dynamics.clone();

    let gating = span("IGA: gate training and scoring draws");
    let mut train: Vec<GateSample> = Vec::new();
    for mask in TRAINING {
        train.extend(gate_samples(
            &mut fitted.probes,
            TrainMask::new(mask)?,
            &source_model,
            identify,
            c.train_draws,
            &mut rng(seed, Purpose::GateTrain(mask)),
        )?);
    }
    let source: Vec<GateSample> = train
        .iter()
        .copied()
        .filter(|s| s.mask() == Mask::SOURCE)
        .collect();
    let threshold = ThresholdGate::calibrate(&source, c.quantile, DynamicsReading::Raw)?;
    let cancelled = ThresholdGate::calibrate(&source, c.quantile, DynamicsReading::Cancelled)?;
    let learned = LearnedGate::fit(&train, c.l2)?;
    let gates: [&dyn Gate; 3] = [&threshold, &cancelled, &learned];
    for (name, gate) in [
        ("threshold", &threshold),
        ("threshold_cancelled", &cancelled),
    ] {
        for f in Factor::ALL {
            result.extras.insert(
                format!("gate_{name}_{}_value", f.mask()),
                gate.thresholds[f.index()],
            );
        }
    }

    // Score every gate on fresh draws of every deployment; route on the first draw.
    let mut routes: BTreeMap<Mask, [Mask; 3]> = BTreeMap::new();
    let mut scores: BTreeMap<(usize, &str), [Confusion; 3]> = BTreeMap::new();
    for mask in Mask::EVERY {
        let mut stream = rng(seed, Purpose::Gate(mask));
        for draw in 0..c.score_draws {
            let residuals = measure_residuals(
                &mut Deployment::new(&mut fitted.probes, mask),
                &source_model,
                identify,
                &mut stream,
            )?;
            let flagged = gates.map(|g| g.infer(&residuals));
            if draw == 0 {
                routes.insert(mask, flagged);
            }
            for (gi, flags) in flagged.iter().enumerate() {
                let table = scores.entry((gi, group(mask))).or_default();
                for f in Factor::ALL {
                    table[f.index()].add(mask.contains(f), flags.contains(f));
                }
            }
        }
    }
    for ((gi, grp), table) in &scores {
        for f in Factor::ALL {
            let t = table[f.index()];
            let key = |what| gate_key(GATES[*gi], f, grp, what);
            if let Some(accuracy) = t.accuracy() {
                result.extras.insert(key("accuracy"), accuracy);
            }
            for (what, n) in [
                ("tp", t.true_positive),
                ("fp", t.false_positive),
                ("tn", t.true_negative),
                ("fn", t.false_negative),
            ] {
                result.extras.insert(key(what), n as f64);
            }
        }
    }

    drop(gating);
    for &mask in mixes {
        let [by_threshold, _, by_learned] = routes[&mask];
        fitted.run_mix(protocol, seed, mask, &mut result, &mut |fits, score| {
            // A gated arm's correction depends only on the flagged mask; the mix's
            // scorer runs each distinct correction once.
            [
                (ArmKind::FullUpdate, Mask::ALL),
                (ArmKind::Iga, by_threshold),
                (ArmKind::IgaLearned, by_learned),
                (ArmKind::IgaOracleSparse, mask),
            ]
            .into_iter()
            .map(|(kind, flagged)| {
                Ok((kind, score(&arms::gated(fits, flagged, kind)?.correction)?))
            })
            .collect()
        })?;
    }
    Ok(result)
}
