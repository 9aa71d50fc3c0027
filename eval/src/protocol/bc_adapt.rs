//! The BC-adapt kind (DESIGN §6 `bc-adapt`; paper §VI-E, "P3 adapt"): the fair non-algebraic
//! adaptations of a learned controller, each an arm beside composition under frozen CSA.
//!
//! Per seed, on top of the BC kind's arms (the source policy `bc-thin` trains, with every
//! residual correction around it):
//!
//! - **`bc_pooled_singles`**: one policy trained on demonstrations pooled from the three
//!   single-factor deployments. Each single's demonstrations are the scripted solver with that
//!   single's own inverse deployed, recorded in the deployment's own observation and command
//!   spaces (the perceived state before any correction, the command the deployment executed),
//!   so the policy learns to act in the shifted spaces directly. Deployed with no correction.
//! - **`bc_head_average`**: one policy (head) per single-factor deployment on the same
//!   demonstrations, their commands averaged. No correction.
//! - **`bc_target_finetune`**: the source policy finetuned on demonstrations from the
//!   held-out mix itself (the scripted solver with the mix's oracle inverse). It uses
//!   held-out labels, so it is a disclosed upper bound: reported, not deployable under the
//!   claim, and not among the baselines of the Go/No-Go rule
//!   ([`crate::rules::NON_COMPOSITIONAL`] leaves it out).
//! - **`bc_target_scratch`**: a policy trained from scratch on those same held-out-mix
//!   demonstrations alone (the paper's "scratch"): held-out labels too, so disclosed and
//!   excluded like the finetune.
//!
//! The adaptation policies have the source policy's architecture, input, training settings
//! and demonstration recipe (its execution noise; `[bc_adapt.adapt]` sets how many episodes
//! per deployment); their demonstrations and noise come from streams of their own per
//! deployment.

use csa_core::profile::span;
use csa_core::{ArmKind, Correction, Factor, Mask, arms};
use models::{Dataset, Policy, TrainConfig};
use serde::{Deserialize, Serialize};

use super::bc_policy::{BcPolicyConfig, fitted_with, policy_text, record_policy, write_policy_for};
use super::config::ResidualConfig;
use super::doc_parts::{arm_table, calibration_part};
use super::maintrack::MAINTRACK_DOC;
use super::pipeline::{Fitted, Perceive, score};
use super::probes::validate_probes;
use super::streams::{Purpose, episode_seeds};
use super::{Kind, KindDoc, KindSettings, Protocol};
use crate::EvalError;
use crate::bc::{self, BcController, COMMAND, FEATURES, PHASES};
use crate::perception::StatePerception;
use crate::rules::SinglesTable;
use crate::summary::{SeedResult, Summary};

/// The BC-adapt kind.
#[derive(Debug, Clone, Copy)]
pub struct BcAdapt;

/// The kind's settings (the config's `[bc_adapt]` table).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BcAdaptConfig {
    /// Probes and fits, as in a residual protocol's `[residual]` table.
    pub residual: ResidualConfig,
    /// The source policy, as a BC protocol's `[bc.policy]`.
    pub policy: BcPolicyConfig,
    /// The adaptation baselines' data and finetuning.
    pub adapt: AdaptConfig,
}

/// How the adaptation baselines get their data.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AdaptConfig {
    /// Scripted episodes recorded per deployment (each single, and each held-out mix for the
    /// finetune); the successful ones are kept.
    pub demo_episodes: usize,
    /// The target-mix finetune's training, from the source policy's weights.
    pub finetune: TrainConfig,
}

impl KindSettings for BcAdaptConfig {
    fn residual(&self) -> &ResidualConfig {
        &self.residual
    }

    fn residual_mut(&mut self) -> &mut ResidualConfig {
        &mut self.residual
    }

    fn quick(&mut self) {
        self.residual.quick();
        self.policy.quick();
        self.adapt.demo_episodes = self.adapt.demo_episodes.min(6);
        self.adapt.finetune.max_epochs = self.adapt.finetune.max_epochs.min(10);
    }
}

const ARMS: [ArmKind; 10] = [
    ArmKind::ZeroShot,
    ArmKind::BestSingle,
    ArmKind::ParamAverage,
    ArmKind::Compose,
    ArmKind::ComposeFewshot,
    ArmKind::BcPooledSingles,
    ArmKind::BcHeadAverage,
    ArmKind::BcTargetFinetune,
    ArmKind::BcTargetScratch,
    ArmKind::OracleMixed,
];

/// The extras key of the demonstrations kept on one deployment.
pub fn demos_kept_key(mask: Mask) -> String {
    format!("bc_adapt_demos_kept_{mask}")
}

/// Scripted episodes on `mask`'s deployment with `correction`, as a dataset of the source
/// policy's input and the executed commands.
fn demos(
    fitted: &Fitted,
    protocol: &Protocol,
    c: &BcAdaptConfig,
    seed: u64,
    mask: Mask,
    correction: &Correction,
    result: &mut SeedResult,
) -> Result<Dataset, EvalError> {
    let mut env = fitted.deployment(protocol, mask)?;
    let demos = bc::collect(
        &mut env,
        &crate::deploy::Scripted,
        correction,
        &episode_seeds(seed, Purpose::BcAdaptDemos(mask), c.adapt.demo_episodes),
        c.policy.demo_noise,
        super::streams::stream_seed(seed, Purpose::BcAdaptDemos(mask)),
    )?;
    result.extras.insert(
        demos_kept_key(mask),
        demos.kept as f64 / demos.episodes as f64,
    );
    demos.dataset(c.policy.rule(protocol))
}

impl Kind for BcAdapt {
    const NAME: &'static str = "bc_adapt";
    type Config = BcAdaptConfig;

    fn validate(&self, protocol: &Protocol, c: &BcAdaptConfig) -> Result<(), EvalError> {
        validate_probes(protocol, "bc_adapt.residual")?;
        c.policy.validate(protocol, "bc_adapt.policy")?;
        if c.adapt.demo_episodes == 0 {
            return Err(protocol.bad("bc_adapt.adapt.demo_episodes", "must be at least 1"));
        }
        c.adapt
            .finetune
            .check()
            .map_err(|e| protocol.bad("bc_adapt.adapt.finetune", e.to_string()))
    }

    fn arms(&self) -> &'static [ArmKind] {
        &ARMS
    }

    fn run_seed(
        &self,
        protocol: &Protocol,
        c: &BcAdaptConfig,
        seed: u64,
        mixes: &[Mask],
    ) -> Result<SeedResult, EvalError> {
        let rule = c.policy.rule(protocol);
        // The heads and the pooled policy train with the seed's own training stream, as its
        // source policy does (unless shared).
        let training = c.policy.for_seed(seed).training;
        let (mut fitted, source) = fitted_with(protocol, seed, &c.policy, Perceive::State)?;
        let mut result = fitted.seed_result(protocol, seed)?;
        record_policy(&mut result, &source);

        // The fair adaptations: demonstrations on each single with its own inverse.
        let width = FEATURES + rule.map_or(0, |_| PHASES.len());
        let mut pooled = Dataset::new(width, COMMAND);
        let mut heads = Vec::new();
        for factor in Factor::ALL {
            let own = arms::single(&fitted.fits, factor)?.correction;
            let collecting = span("BC adapt: demonstrations on the singles");
            let data = demos(&fitted, protocol, c, seed, factor.mask(), &own, &mut result)?;
            drop(collecting);
            pooled.extend(&data)?;
            let _training = span("BC adapt: training the heads and the pooled policy");
            let (head, _) = Policy::train(
                &data,
                &c.policy.architecture,
                &training,
                &format!("head on the {factor} single"),
            )?;
            heads.push(head);
        }
        let training_span = span("BC adapt: training the heads and the pooled policy");
        let (pooled, _) = Policy::train(
            &pooled,
            &c.policy.architecture,
            &training,
            "pooled train singles",
        )?;
        let pooled = BcController::new(vec![pooled], rule)?;
        let heads = BcController::new(heads, rule)?;
        drop(training_span);

        for &mask in mixes {
            // The disclosed upper bound: demonstrations on the held-out mix itself.
            let oracle = arms::oracle_mixed(&*fitted.oracle_fit(protocol, seed, mask)?)?.correction;
            let collecting = span("BC adapt: demonstrations on the mix (oracle-corrected)");
            let data = demos(&fitted, protocol, c, seed, mask, &oracle, &mut result)?;
            drop(collecting);
            let (tuned, scratch) = if data.len() >= 2 {
                let tuning = span("BC adapt: finetuning on the mix");
                let (tuned, _) = source.policy.finetune(&data, &c.adapt.finetune)?;
                drop(tuning);
                let _training = span("BC adapt: training from scratch on the mix");
                let (scratch, _) = Policy::train(
                    &data,
                    &c.policy.architecture,
                    &training,
                    &format!("scratch on the {mask} mix"),
                )?;
                (
                    BcController::new(vec![tuned], rule)?,
                    BcController::new(vec![scratch], rule)?,
                )
            } else {
                // No successful demonstration to learn from: the source policy as it is.
                (source.controller.clone(), source.controller.clone())
            };
            let mut env = fitted.deployment(protocol, mask)?;
            let deployment = fitted.deployment_key(protocol, mask);
            let episodes = fitted.episodes.clone();
            let mut diverged = Vec::new();
            fitted.run_mix(protocol, seed, mask, &mut result, &mut |_, _| {
                let mut out = Vec::new();
                let _looping = span("closed loops: the adapted policies");
                for (arm, controller) in [
                    (ArmKind::BcPooledSingles, &pooled),
                    (ArmKind::BcHeadAverage, &heads),
                    (ArmKind::BcTargetFinetune, &tuned),
                    (ArmKind::BcTargetScratch, &scratch),
                ] {
                    // Learned controllers have no key: scored every time.
                    let scored = score(
                        &deployment,
                        &mut env,
                        &mut StatePerception,
                        controller,
                        &Correction::identity(),
                        &episodes,
                    )?;
                    diverged.extend(scored.diverged.iter().cloned());
                    out.push((arm, scored));
                }
                Ok(out)
            })?;
            result.diverged.extend(diverged);
        }
        Ok(result)
    }

    fn singles(
        &self,
        protocol: &Protocol,
        c: &BcAdaptConfig,
        seed: u64,
    ) -> Result<SinglesTable, EvalError> {
        let (mut fitted, _) = fitted_with(protocol, seed, &c.policy, Perceive::State)?;
        fitted.singles(protocol, &mut Vec::new())
    }

    fn doc(&self) -> KindDoc {
        KindDoc {
            file: MAINTRACK_DOC,
            template: super::maintrack::TEMPLATE,
        }
    }

    fn doc_overview(
        &self,
        _results_root: &std::path::Path,
        protocols: &[(&Protocol, Option<&Summary>)],
    ) -> Result<String, EvalError> {
        Ok(super::maintrack::overview(protocols))
    }

    fn doc_section(&self, summary: &Summary, protocol: &Protocol, c: &BcAdaptConfig) -> String {
        let mut out = format!("## {}\n\n", summary.protocol);
        out += &policy_text(summary, &c.policy, protocol);
        let kept = |m: Mask| {
            summary
                .extras_mean
                .get(&demos_kept_key(m))
                .map_or("—".to_string(), |v| format!("{v:.2}"))
        };
        out += &format!(
            "Adaptations (module `eval::protocol::bc_adapt`): `bc_pooled_singles` is one policy \
             trained on demonstrations pooled from the three single-factor deployments (the \
             scripted solver with that single's own inverse, recorded in the deployment's own \
             observation and command spaces), `bc_head_average` one head per single with their \
             commands averaged; both are deployed with no correction and are baselines of the \
             decision. `bc_target_finetune` finetunes the source policy on demonstrations from \
             the held-out mix itself (the scripted solver with the mix's oracle inverse): it \
             uses held-out labels, so it is **a disclosed upper bound, not deployable, and \
             excluded from Go/No-Go**; `bc_target_scratch` is a policy of the same shape trained \
             from scratch on those held-out-mix demonstrations alone (the paper's scratch), \
             disclosed and excluded the same way (with fewer than two successful \
             demonstrations on a mix, both deploy the source policy as it is). {} scripted episodes per deployment, with the source \
             policy's execution noise; share kept: obs \
             {}, pol {}, dyn {}; mixes {}, {}, {}. Finetune: lr {}, at most {} epochs.\n\n",
            c.adapt.demo_episodes,
            kept(Mask::OBS),
            kept(Mask::POLICY),
            kept(Mask::DYNAMICS),
            kept(Mask::OBS_DYNAMICS),
            kept(Mask::POLICY_DYNAMICS),
            kept(Mask::ALL),
            c.adapt.finetune.learning_rate,
            c.adapt.finetune.max_epochs,
        );
        out += &calibration_part(summary, protocol);
        out += &arm_table(summary, protocol);
        out
    }

    fn outputs(
        &self,
        protocol: &Protocol,
        c: &BcAdaptConfig,
        _summary: &Summary,
        dir: &std::path::Path,
    ) -> Result<(), EvalError> {
        write_policy_for(dir, protocol, &c.policy)
    }
}
