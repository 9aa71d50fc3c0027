//! Per-seed results, the protocol summary of DESIGN §8, and the Go/No-Go decision of §7.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::stats::{self, Interval};

/// Arm keys, as fixed by DESIGN §8.
pub mod arm {
    pub const ZERO_SHOT: &str = "zero_shot";
    pub const BEST_SINGLE: &str = "best_single";
    pub const PARAM_AVERAGE: &str = "param_average";
    pub const COMPOSE: &str = "compose";
    pub const COMPOSE_FEWSHOT: &str = "compose_fewshot";
    pub const ORDERED_COMPOSE: &str = "ordered_compose";
    pub const ORACLE_MIXED: &str = "oracle_mixed";

    /// Arms that see the same singles but do not compose: the baselines composition must beat.
    pub const NON_COMPOSITIONAL: [&str; 3] = [ZERO_SHOT, BEST_SINGLE, PARAM_AVERAGE];
}

/// Go/No-Go thresholds of DESIGN §7, in success-rate units.
pub const MAX_GAP_TO_ORACLE: f64 = 0.05;
pub const MIN_GAIN_OVER_NON_COMPOSITIONAL: f64 = 0.08;

/// What one seed (one independent fit + evaluation) measured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SeedResult {
    pub seed: u64,
    /// Success rate per arm and held-out mix.
    pub success: BTreeMap<String, BTreeMap<String, f64>>,
    /// Episodes that failed through physics divergence, with reasons.
    pub diverged: Vec<String>,
    /// Protocol-specific numbers reported per seed (selected ridge and mix, ratios, ...).
    pub extras: BTreeMap<String, f64>,
}

impl SeedResult {
    /// Mean success of an arm over this seed's held-out mixes.
    pub fn arm_mean(&self, arm: &str) -> Option<f64> {
        let per_mix = self.success.get(arm)?;
        Some(stats::mean(&per_mix.values().copied().collect::<Vec<_>>()))
    }

    /// GO for this seed: compose within 5 pp of the oracle and ≥ 8 pp above the best
    /// non-compositional arm.
    pub fn go(&self) -> bool {
        go_decision(|arm| self.arm_mean(arm))
    }
}

fn go_decision(mean_of: impl Fn(&str) -> Option<f64>) -> bool {
    let (Some(compose), Some(oracle)) = (mean_of(arm::COMPOSE), mean_of(arm::ORACLE_MIXED)) else {
        return false;
    };
    let best_non = arm::NON_COMPOSITIONAL
        .iter()
        .filter_map(|a| mean_of(a))
        .fold(f64::NEG_INFINITY, f64::max);
    compose >= oracle - MAX_GAP_TO_ORACLE - 1e-12
        && compose - best_non >= MIN_GAIN_OVER_NON_COMPOSITIONAL - 1e-12
}

/// One arm's line of the summary.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ArmSummary {
    pub success_mean: f64,
    pub ci95_bootstrap: [f64; 2],
    pub ci95_t: [f64; 2],
    pub per_seed: Vec<f64>,
    pub per_mix: BTreeMap<String, f64>,
}

/// `summary.json`: its core fields are fixed by DESIGN §8; more may follow.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub protocol: String,
    pub n_seeds: usize,
    pub held_out: Vec<String>,
    pub arms: BTreeMap<String, ArmSummary>,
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
    /// Aggregates seeds (in seed order) into the summary. The bootstrap is seeded from
    /// `bootstrap_seed` and the arm's position, so the summary is a pure function of the seeds.
    pub fn from_seeds(
        protocol: &str,
        held_out: &[String],
        seeds: &[SeedResult],
        resamples: usize,
        bootstrap_seed: u64,
    ) -> Summary {
        let arm_names: Vec<String> = seeds
            .iter()
            .flat_map(|s| s.success.keys().cloned())
            .collect::<std::collections::BTreeSet<_>>()
            .into_iter()
            .collect();
        let mut arms = BTreeMap::new();
        for (k, name) in arm_names.iter().enumerate() {
            let per_seed: Vec<f64> = seeds.iter().filter_map(|s| s.arm_mean(name)).collect();
            let Interval {
                mean,
                ci95_bootstrap,
                ci95_t,
            } = stats::interval(&per_seed, resamples, bootstrap_seed.wrapping_add(k as u64));
            let per_mix = held_out
                .iter()
                .map(|mix| {
                    let xs: Vec<f64> = seeds
                        .iter()
                        .filter_map(|s| s.success.get(name)?.get(mix).copied())
                        .collect();
                    (mix.clone(), stats::mean(&xs))
                })
                .collect();
            arms.insert(
                name.clone(),
                ArmSummary {
                    success_mean: mean,
                    ci95_bootstrap,
                    ci95_t,
                    per_seed,
                    per_mix,
                },
            );
        }
        let per_seed_go: Vec<bool> = seeds.iter().map(SeedResult::go).collect();
        let go_rate = stats::mean(
            &per_seed_go
                .iter()
                .map(|&g| f64::from(u8::from(g)))
                .collect::<Vec<_>>(),
        );
        let go = go_decision(|a| arms.get(a).map(|s| s.success_mean));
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
        let extras_mean = extras_per_seed
            .iter()
            .map(|(k, v)| (k.clone(), stats::mean(v)))
            .collect();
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
        let oracle = self.arms.get(arm::ORACLE_MIXED).map(|a| a.success_mean);
        let best_non = arm::NON_COMPOSITIONAL
            .iter()
            .filter_map(|a| self.arms.get(*a))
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
                if name == arm::ORACLE_MIXED {
                    "—".into()
                } else {
                    pp(oracle)
                },
                if arm::NON_COMPOSITIONAL.contains(&name.as_str()) {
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

    fn seed(seed: u64, compose: f64, oracle: f64, zero: f64) -> SeedResult {
        let mix = |v: f64| BTreeMap::from([("obs+dyn".to_string(), v), ("pol+dyn".to_string(), v)]);
        SeedResult {
            seed,
            success: BTreeMap::from([
                (arm::COMPOSE.to_string(), mix(compose)),
                (arm::ORACLE_MIXED.to_string(), mix(oracle)),
                (arm::ZERO_SHOT.to_string(), mix(zero)),
            ]),
            diverged: vec![],
            extras: BTreeMap::from([("mix".to_string(), 1.0)]),
        }
    }

    #[test]
    fn go_needs_both_the_oracle_gap_and_the_baseline_gain() {
        assert!(seed(0, 1.0, 1.0, 0.33).go());
        assert!(!seed(0, 0.9, 1.0, 0.33).go(), "10 pp below oracle");
        assert!(!seed(0, 1.0, 1.0, 0.95).go(), "only 5 pp over the baseline");
        assert!(
            seed(0, 0.96, 1.0, 0.88).go(),
            "4 pp below oracle and 8 pp above the baseline"
        );
    }

    #[test]
    fn summary_aggregates_per_seed_and_per_mix() {
        let held = vec!["obs+dyn".to_string(), "pol+dyn".to_string()];
        let seeds = [seed(0, 1.0, 1.0, 0.0), seed(1, 0.5, 1.0, 0.0)];
        let s = Summary::from_seeds("p", &held, &seeds, 1000, 3);
        let c = &s.arms[arm::COMPOSE];
        assert_eq!(c.per_seed, vec![1.0, 0.5]);
        assert!((c.success_mean - 0.75).abs() < 1e-12);
        assert!((c.per_mix["pol+dyn"] - 0.75).abs() < 1e-12);
        assert_eq!(s.per_seed_go, vec![true, false]);
        assert!((s.go_rate - 0.5).abs() < 1e-12);
        assert!(c.ci95_bootstrap[0] <= c.success_mean && c.success_mean <= c.ci95_bootstrap[1]);
        assert!(s.table_markdown().contains("| compose | 0.75 |"));
    }
}
