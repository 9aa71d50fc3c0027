//! Per-seed results, the protocol summary of DESIGN §8, and the Go/No-Go decision of §7.

use std::collections::BTreeMap;

use csa_core::{ArmKind, Factor, Mask};
use serde::{Deserialize, Serialize};

use crate::rules::{DecisionRule, NON_COMPOSITIONAL, SinglesTable};
use crate::stats::{self, Interval};

/// What one seed (one independent fit + evaluation) measured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SeedResult {
    pub seed: u64,
    /// Success rate per arm and held-out mix; both serialize as their names
    /// (`compose`, `obs+dyn`), the keys DESIGN §8 fixes.
    pub success: BTreeMap<ArmKind, BTreeMap<Mask, f64>>,
    /// Episodes that failed through physics divergence, with reasons.
    pub diverged: Vec<String>,
    /// Protocol-specific numbers reported per seed (selected ridge and mix, ratios, the
    /// single-factor table under [`single_key`], ...).
    pub extras: BTreeMap<String, f64>,
}

/// The two arms of the single-factor table (DESIGN §3).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SingleArm {
    ZeroShot,
    OwnInverse,
}

/// The extras key of a single's score: `single_obs_zero_shot`, `single_dyn_own_inverse`.
pub fn single_key(factor: Factor, arm: SingleArm) -> String {
    let arm = match arm {
        SingleArm::ZeroShot => "zero_shot",
        SingleArm::OwnInverse => "own_inverse",
    };
    format!("single_{}_{arm}", factor.mask())
}

/// Writes a single-factor table into a seed's extras.
pub fn record_singles(extras: &mut BTreeMap<String, f64>, table: &SinglesTable) {
    for (factor, scores) in table {
        extras.insert(single_key(*factor, SingleArm::ZeroShot), scores.zero_shot);
        extras.insert(
            single_key(*factor, SingleArm::OwnInverse),
            scores.own_inverse,
        );
    }
}

impl SeedResult {
    /// Mean success of an arm over this seed's held-out mixes.
    pub fn arm_mean(&self, arm: ArmKind) -> Option<f64> {
        let per_mix = self.success.get(&arm)?;
        Some(stats::mean(&per_mix.values().copied().collect::<Vec<_>>()))
    }

    /// Records an arm's success on a mix.
    pub fn record(&mut self, arm: ArmKind, mix: Mask, success: f64) {
        self.success.entry(arm).or_default().insert(mix, success);
    }
}

/// One arm's line of the summary.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ArmSummary {
    pub success_mean: f64,
    pub ci95_bootstrap: [f64; 2],
    pub ci95_t: [f64; 2],
    pub per_seed: Vec<f64>,
    pub per_mix: BTreeMap<Mask, f64>,
}

/// `summary.json`: its core fields are fixed by DESIGN §8; more may follow.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub protocol: String,
    pub n_seeds: usize,
    pub held_out: Vec<Mask>,
    pub arms: BTreeMap<ArmKind, ArmSummary>,
    pub go: bool,
    pub go_rate: f64,
    pub per_seed_go: Vec<bool>,
    pub diverged_episodes: usize,
    pub bootstrap_resamples: usize,
    /// Means of each per-seed extra over seeds.
    pub extras_mean: BTreeMap<String, f64>,
    pub extras_per_seed: BTreeMap<String, Vec<f64>>,
}

impl Summary {
    /// Aggregates seeds (in seed order) into the summary; `rule` decides GO per seed and
    /// over seeds. The bootstrap is seeded from `bootstrap_seed` and the arm's position among
    /// the arms present, so the summary is a pure function of the seeds.
    pub fn from_seeds(
        protocol: &str,
        held_out: &[Mask],
        seeds: &[SeedResult],
        resamples: usize,
        bootstrap_seed: u64,
        rule: &dyn DecisionRule,
    ) -> Summary {
        let arm_names: Vec<ArmKind> = seeds
            .iter()
            .flat_map(|s| s.success.keys().copied())
            .collect::<std::collections::BTreeSet<_>>()
            .into_iter()
            .collect();
        let mut arms = BTreeMap::new();
        for (k, &name) in arm_names.iter().enumerate() {
            let per_seed: Vec<f64> = seeds.iter().filter_map(|s| s.arm_mean(name)).collect();
            let Interval {
                mean,
                ci95_bootstrap,
                ci95_t,
            } = stats::interval(&per_seed, resamples, bootstrap_seed.wrapping_add(k as u64));
            let per_mix = held_out
                .iter()
                .map(|&mix| {
                    let xs: Vec<f64> = seeds
                        .iter()
                        .filter_map(|s| s.success.get(&name)?.get(&mix).copied())
                        .collect();
                    (mix, stats::mean(&xs))
                })
                .collect();
            arms.insert(
                name,
                ArmSummary {
                    success_mean: mean,
                    ci95_bootstrap,
                    ci95_t,
                    per_seed,
                    per_mix,
                },
            );
        }
        let extra_names: std::collections::BTreeSet<String> = seeds
            .iter()
            .flat_map(|s| s.extras.keys().cloned())
            .collect();
        let extras_per_seed: BTreeMap<String, Vec<f64>> = extra_names
            .into_iter()
            .map(|k| {
                let v = seeds
                    .iter()
                    .filter_map(|s| s.extras.get(&k).copied())
                    .collect();
                (k, v)
            })
            .collect();
        let extras_mean: BTreeMap<String, f64> = extras_per_seed
            .iter()
            .map(|(k, v)| (k.clone(), stats::mean(v)))
            .collect();
        let per_seed_go: Vec<bool> = seeds
            .iter()
            .map(|s| rule.go(&|a| s.arm_mean(a), &|k| s.extras.get(k).copied()))
            .collect();
        let go_rate = stats::mean(
            &per_seed_go
                .iter()
                .map(|&g| f64::from(u8::from(g)))
                .collect::<Vec<_>>(),
        );
        let go = rule.go(
            &|a| arms.get(&a).map(|s: &ArmSummary| s.success_mean),
            &|k| extras_mean.get(k).copied(),
        );
        Summary {
            protocol: protocol.to_string(),
            n_seeds: seeds.len(),
            held_out: held_out.to_vec(),
            arms,
            go,
            go_rate,
            per_seed_go,
            diverged_episodes: seeds.iter().map(|s| s.diverged.len()).sum(),
            bootstrap_resamples: resamples,
            extras_mean,
            extras_per_seed,
        }
    }

    /// The markdown table of arms: success with both intervals and the gaps the decision uses.
    pub fn table_markdown(&self) -> String {
        let oracle = self.arms.get(&ArmKind::OracleMixed).map(|a| a.success_mean);
        let best_non = NON_COMPOSITIONAL
            .iter()
            .filter_map(|a| self.arms.get(a))
            .map(|a| a.success_mean)
            .fold(f64::NAN, f64::max);
        let mut out = format!(
            "| arm | success | 95% bootstrap CI | 95% t CI | vs oracle | vs best non-comp. |{}\n",
            self.held_out
                .iter()
                .map(|m| format!(" {m} |"))
                .collect::<String>()
        );
        out += &format!(
            "|---|---|---|---|---|---|{}\n",
            "---|".repeat(self.held_out.len())
        );
        for (name, a) in &self.arms {
            let pp = |other: Option<f64>| {
                other
                    .filter(|o| o.is_finite())
                    .map_or("—".to_string(), |o| {
                        format!("{:+.0} pp", 100.0 * (a.success_mean - o))
                    })
            };
            out += &format!(
                "| {name} | {:.2} | [{:.2}, {:.2}] | [{:.2}, {:.2}] | {} | {} |{}\n",
                a.success_mean,
                a.ci95_bootstrap[0],
                a.ci95_bootstrap[1],
                a.ci95_t[0],
                a.ci95_t[1],
                if *name == ArmKind::OracleMixed {
                    "—".into()
                } else {
                    pp(oracle)
                },
                if NON_COMPOSITIONAL.contains(name) {
                    "—".into()
                } else {
                    pp(Some(best_non))
                },
                self.held_out
                    .iter()
                    .map(|m| format!(" {:.2} |", a.per_mix.get(m).copied().unwrap_or(f64::NAN)))
                    .collect::<String>()
            );
        }
        out += &format!(
            "\n{} seeds; decision: **{}**; per-seed GO rate {:.2}; diverged episodes {}.\n",
            self.n_seeds,
            if self.go { "GO" } else { "NO-GO" },
            self.go_rate,
            self.diverged_episodes
        );
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rules::ComposeVsOracle;

    fn seed(seed: u64, compose: f64, oracle: f64, zero: f64) -> SeedResult {
        let mix = |v: f64| BTreeMap::from([(Mask::OBS_DYNAMICS, v), (Mask::POLICY_DYNAMICS, v)]);
        SeedResult {
            seed,
            success: BTreeMap::from([
                (ArmKind::Compose, mix(compose)),
                (ArmKind::OracleMixed, mix(oracle)),
                (ArmKind::ZeroShot, mix(zero)),
            ]),
            diverged: vec![],
            extras: BTreeMap::from([("mix".to_string(), 1.0)]),
        }
    }

    #[test]
    fn summary_aggregates_per_seed_and_per_mix() {
        let held = vec![Mask::OBS_DYNAMICS, Mask::POLICY_DYNAMICS];
        let seeds = [seed(0, 1.0, 1.0, 0.0), seed(1, 0.5, 1.0, 0.0)];
        let s = Summary::from_seeds("p", &held, &seeds, 1000, 3, &ComposeVsOracle);
        let c = &s.arms[&ArmKind::Compose];
        assert_eq!(c.per_seed, vec![1.0, 0.5]);
        assert!((c.success_mean - 0.75).abs() < 1e-12);
        assert!((c.per_mix[&Mask::POLICY_DYNAMICS] - 0.75).abs() < 1e-12);
        assert_eq!(s.per_seed_go, vec![true, false]);
        assert!((s.go_rate - 0.5).abs() < 1e-12);
        assert!(c.ci95_bootstrap[0] <= c.success_mean && c.success_mean <= c.ci95_bootstrap[1]);
        assert!(s.table_markdown().contains("| compose | 0.75 |"));
    }

    /// The typed keys serialize as the names DESIGN §8 fixes, and read back.
    #[test]
    fn typed_keys_serialize_as_the_fixed_names() {
        let held = vec![Mask::OBS_DYNAMICS, Mask::POLICY_DYNAMICS];
        let s = Summary::from_seeds(
            "p",
            &held,
            &[seed(0, 1.0, 1.0, 0.0)],
            1000,
            3,
            &ComposeVsOracle,
        );
        let json: serde_json::Value = serde_json::to_value(&s).unwrap();
        assert_eq!(json["held_out"], serde_json::json!(["obs+dyn", "pol+dyn"]));
        for arm in ["compose", "oracle_mixed", "zero_shot"] {
            assert!(json["arms"][arm]["per_mix"]["obs+dyn"].is_number(), "{arm}");
        }
        let back: Summary = serde_json::from_value(json).unwrap();
        assert_eq!(back, s);
        assert_eq!(
            single_key(Factor::Dynamics, SingleArm::OwnInverse),
            "single_dyn_own_inverse"
        );
    }
}
