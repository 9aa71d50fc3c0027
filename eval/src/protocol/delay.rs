//! The delay kind (paper §IV-E and §VI-C, DESIGN §5–§7 `stack-delay`, `push-hard`): an action
//! delay has no additive coordinate, so it does not commute with the other factors the way
//! additive generators do, and the composition must be deployed in an order.
//!
//! Per seed, on the residual protocols' probes (restored with the solver's earlier commands
//! in flight) and fits (the delay measured from command sequences, the dynamics residual on
//! transitions aligned by it):
//!
//! - on each held-out mix, the residual arms (`compose` is the Abelian ablation: additive
//!   generators, no lead), `policy_only`, and ordered composition in both orders
//!   (`ordered_compose` dyn→pol, `ordered_compose_pol_dyn`; `csa_core::CommandOrder` says what
//!   each deploys);
//! - the commutator stress, open loop: on recorded source solver episodes, the L2 distance
//!   between the command streams the two orders send, for obs∘pol (declared commutative) and
//!   for policy × delay ([`stress_key`]); and the additive algebra's commutator, which is 0
//!   by construction, as a check. The closed-loop half is the two ordered arms' success.
//!
//! GO follows [`OrderedNecessity`].

use std::fmt::Write as _;
use std::path::Path;
use std::sync::Arc;

use csa_core::algebra::commutator;
use csa_core::arms::{self, CommandOrder};
use csa_core::{ArmKind, Factor, Mask};
use serde::{Deserialize, Serialize};

use super::config::ResidualConfig;
use super::doc_parts::{arm_table, calibration_part, decision_text};
use super::pipeline::{COMMUTATIVE_PAIR, Fitted, stress_key};
use super::probes::validate_probes;
use super::{Kind, KindDoc, KindSettings, Protocol};
use crate::EvalError;
use crate::deploy::{MakeController, Scripted};
use crate::rules::{DecisionRule, OrderedNecessity, SinglesTable};
use crate::summary::{SeedResult, Summary};

/// The delay kind.
#[derive(Debug, Clone, Copy)]
pub struct Delay;

/// The delay kind's settings (the config's `[delay]` table).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DelayConfig {
    /// Source solver episodes (the seed's first evaluation episodes) the open-loop stress
    /// replays both orders on.
    pub stress_episodes: usize,
    /// Probes and fits, as in a residual protocol's `[residual]` table.
    pub residual: ResidualConfig,
}

impl KindSettings for DelayConfig {
    fn residual(&self) -> &ResidualConfig {
        &self.residual
    }

    fn residual_mut(&mut self) -> &mut ResidualConfig {
        &mut self.residual
    }

    fn quick(&mut self) {
        self.residual.quick();
        self.stress_episodes = 1;
    }

    fn stress_episodes(&self) -> usize {
        self.stress_episodes
    }
}

const ARMS: [ArmKind; 9] = [
    ArmKind::ZeroShot,
    ArmKind::BestSingle,
    ArmKind::ParamAverage,
    ArmKind::PolicyOnly,
    ArmKind::Compose,
    ArmKind::ComposeFewshot,
    ArmKind::OrderedCompose,
    ArmKind::OrderedComposePolDyn,
    ArmKind::OracleMixed,
];

/// The pairs the open-loop stress measures: the declared-commutative control (which every
/// kind measures, [`COMMUTATIVE_PAIR`]) and the delay pair (this kind's own).
pub const STRESS_PAIRS: [(&str, Mask); 2] = [COMMUTATIVE_PAIR, DELAY_PAIR];

/// The delay pair: policy × delay.
const DELAY_PAIR: (&str, Mask) = ("delay", Mask::POLICY_DYNAMICS);

/// The extras key of the dynamics single's success with its residual alone, no lead.
pub const RESIDUAL_ONLY: &str = "single_dyn_residual_only";

/// The extras key of the additive algebra's largest commutator between generators.
pub const ADDITIVE_COMMUTATOR: &str = "additive_commutator";

impl Kind for Delay {
    const NAME: &'static str = "delay";
    type Config = DelayConfig;

    fn validate(&self, protocol: &Protocol, c: &DelayConfig) -> Result<(), EvalError> {
        validate_probes(protocol, "delay.residual")?;
        if c.stress_episodes == 0 || c.stress_episodes > protocol.common.episodes_per_mix {
            return Err(protocol.bad(
                "delay.stress_episodes",
                format!(
                    "replays the seed's first evaluation episodes: between 1 and episodes_per_mix ({})",
                    protocol.common.episodes_per_mix
                ),
            ));
        }
        let delay = protocol
            .spec
            .dynamics
            .as_ref()
            .and_then(|d| d.delay.as_ref())
            .map_or(0, |d| d.bounds().0);
        if delay < 1 {
            return Err(protocol.bad(
                "shift.dynamics.delay",
                "a delay protocol needs an action delay of at least 1 control step",
            ));
        }
        let longest = c.residual.identify.max_delay;
        if delay as usize > longest {
            return Err(protocol.bad(
                "delay.residual.identify.max_delay",
                format!("{longest} is shorter than the ShiftSpec's delay ({delay}), which the fit could then not find"),
            ));
        }
        Ok(())
    }

    fn arms(&self) -> &'static [ArmKind] {
        &ARMS
    }

    fn run_seed(
        &self,
        protocol: &Protocol,
        c: &DelayConfig,
        seed: u64,
        mixes: &[Mask],
    ) -> Result<SeedResult, EvalError> {
        delay_seed(protocol, c, seed, mixes, Arc::new(Scripted))
    }

    fn run_seed_by(
        &self,
        protocol: &Protocol,
        c: &DelayConfig,
        seed: u64,
        mixes: &[Mask],
        controller: Arc<dyn MakeController>,
    ) -> Option<Result<SeedResult, EvalError>> {
        Some(delay_seed(protocol, c, seed, mixes, controller))
    }

    fn singles(
        &self,
        protocol: &Protocol,
        _: &DelayConfig,
        seed: u64,
    ) -> Result<SinglesTable, EvalError> {
        Fitted::new(protocol, seed)?.singles(protocol, &mut Vec::new())
    }

    fn decision(&self) -> &'static dyn DecisionRule {
        &OrderedNecessity
    }

    fn doc(&self) -> KindDoc {
        KindDoc {
            file: "CSA_ORDERED_COMPOSE.md",
            template: include_str!("../../../docs/src/CSA_ORDERED_COMPOSE.md"),
        }
    }

    fn doc_section(&self, summary: &Summary, protocol: &Protocol, _: &DelayConfig) -> String {
        section(summary, protocol)
    }

    fn outputs(
        &self,
        _: &Protocol,
        _: &DelayConfig,
        summary: &Summary,
        dir: &Path,
    ) -> Result<(), EvalError> {
        crate::figure::delay_stress(summary, &open_loop_bars(summary), &dir.join("stress.png"))
    }
}

/// The stress figure's open-loop bars: per pair, the mixed deployment's name and the mean
/// over seeds of its command distance, with the seeds' range.
fn open_loop_bars(summary: &Summary) -> Vec<(String, f64, f64, f64)> {
    STRESS_PAIRS
        .iter()
        .map(|(pair, mask)| {
            let seeds = summary
                .extras_per_seed
                .get(&stress_key(pair, "l2"))
                .cloned()
                .unwrap_or_default();
            let mean = crate::stats::mean(&seeds);
            let lo = seeds.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = seeds.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            (mask.to_string(), mean, lo.min(mean), hi.max(mean))
        })
        .collect()
}

fn section(summary: &Summary, protocol: &Protocol) -> String {
    let mut out = String::new();
    let _ = writeln!(out, "## {}\n", summary.protocol);
    out += &calibration_part(summary, protocol);
    let _ = writeln!(
        out,
        "\nThe dynamics single's own inverse is its residual with the lead (`csa_core::arms::single`). Its residual alone, without the lead, restores {} (mean over seeds).",
        summary
            .extras_mean
            .get(RESIDUAL_ONLY)
            .map_or("—".to_string(), |v| format!("{v:.2}"))
    );
    out += &arm_table(summary, protocol);
    let extra = |k: &str| summary.extras_mean.get(k).copied();
    let fmt = |v: Option<f64>| v.map_or("—".to_string(), |v| format!("{v:.3}"));
    let _ = writeln!(
        out,
        "\n### Per mix\n\n| arm | {} |\n|---|{}",
        summary
            .held_out
            .iter()
            .map(|m| m.to_string())
            .collect::<Vec<_>>()
            .join(" | "),
        "---|".repeat(summary.held_out.len())
    );
    for (arm, a) in &summary.arms {
        let cells: Vec<String> = summary
            .held_out
            .iter()
            .map(|m| {
                a.per_mix
                    .get(m)
                    .map_or("—".to_string(), |v| format!("{v:.2}"))
            })
            .collect();
        let _ = writeln!(out, "| {arm} | {} |", cells.join(" | "));
    }
    let _ = writeln!(
        out,
        "\n### Commutator stress\n\n| pair | open-loop L2 between orders, mean | largest step |\n|---|---|---|"
    );
    for (pair, mask) in STRESS_PAIRS {
        let _ = writeln!(
            out,
            "| {mask} ({pair}) | {} | {} |",
            fmt(extra(&stress_key(pair, "l2"))),
            fmt(extra(&stress_key(pair, "max_l2")))
        );
    }
    let mean_of = |arm: ArmKind| summary.arms.get(&arm).map(|a| a.success_mean);
    let on = |arm: ArmKind| {
        summary
            .arms
            .get(&arm)
            .and_then(|a| a.per_mix.get(&Mask::POLICY_DYNAMICS).copied())
    };
    let gap = match (
        mean_of(ArmKind::OrderedCompose),
        mean_of(ArmKind::OrderedComposePolDyn),
    ) {
        (Some(a), Some(b)) => format!("{:+.0} pp", 100.0 * (a - b)),
        _ => "—".into(),
    };
    let _ = writeln!(
        out,
        "\nAdditive algebra's largest commutator between generators: {} (0 by construction). Measured delay, mean over seeds: {}.\n\n\
         Closed loop on policy × delay: dyn→pol {}, pol→dyn {}, Abelian {}, policy only {}, oracle {}. Over all held-out mixes, dyn→pol leads pol→dyn by {gap}.\n",
        fmt(extra(ADDITIVE_COMMUTATOR)),
        fmt(extra("delay")),
        fmt(on(ArmKind::OrderedCompose)),
        fmt(on(ArmKind::OrderedComposePolDyn)),
        fmt(on(ArmKind::Compose)),
        fmt(on(ArmKind::PolicyOnly)),
        fmt(on(ArmKind::OracleMixed)),
    );
    let _ = writeln!(
        out,
        "Decision: {} (per-seed GO rate {:.2}). Diverged episodes: {}. Figure: `results/{}/main/stress.png`.\n\nPaper: {}.\n",
        decision_text(summary),
        summary.go_rate,
        summary.diverged_episodes,
        summary.protocol,
        protocol.paper.notes
    );
    out
}

/// One seed with `controller` in its closed loops: the delay, the delay-aligned residual
/// without its lead, the open-loop stress of the delay pair, the additive commutator, and on
/// each mix the policy-only arm and both orders of the ordered composition.
fn delay_seed(
    protocol: &Protocol,
    c: &DelayConfig,
    seed: u64,
    mixes: &[Mask],
    controller: Arc<dyn MakeController>,
) -> Result<SeedResult, EvalError> {
    let mut fitted = Fitted::new_by(protocol, seed, controller)?;
    let mut result = fitted.seed_result(protocol, seed)?;
    result
        .extras
        .insert("delay".into(), fitted.fits.delay.delay as f64);
    // The dynamics single without its lead: what the delay-aligned residual alone does.
    let mut residual_only = arms::single(&fitted.fits, Factor::Dynamics)?.correction;
    residual_only.delay_lead = None;
    let scored = fitted.score_on(protocol, Mask::DYNAMICS, &residual_only)?;
    result.diverged.extend(scored.diverged.iter().cloned());
    result.extras.insert(RESIDUAL_ONLY.into(), scored.success);

    // The delay pair's open-loop stress (the commutative pair's is every kind's,
    // measured by `seed_result`).
    fitted.open_loop_stress(protocol, &[DELAY_PAIR], c.stress_episodes, &mut result)?;
    let g = &fitted.fits.generators;
    let mut additive = 0.0f64;
    let factors = g.factors();
    for (i, a) in factors.iter().enumerate() {
        for b in &factors[i + 1..] {
            let (Some(ga), Some(gb)) = (g.generator(*a), g.generator(*b)) else {
                continue;
            };
            additive = additive.max(commutator(ga, gb)?);
        }
    }
    result.extras.insert(ADDITIVE_COMMUTATOR.into(), additive);

    for &mask in mixes {
        fitted.run_mix(protocol, seed, mask, &mut result, &mut |fits, score| {
            let mut out = vec![(
                ArmKind::PolicyOnly,
                score(&arms::policy_only(fits)?.correction)?,
            )];
            for order in [CommandOrder::DynThenPol, CommandOrder::PolThenDyn] {
                let arm = arms::ordered_compose(fits, mask, order)?;
                out.push((arm.kind, score(&arm.correction)?));
            }
            Ok(out)
        })?;
    }
    Ok(result)
}
