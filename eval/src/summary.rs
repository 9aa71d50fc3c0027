//! Per-seed results, the protocol summary of DESIGN §8, and the Go/No-Go decision of §7.

use std::collections::BTreeMap;

use csa_core::{ArmKind, Factor, Mask};
use serde::{Deserialize, Serialize};

use crate::rules::{self, COMMUTATIVE_DISTANCE_KEY, DecisionRule, NON_COMPOSITIONAL, SinglesTable};
use crate::stats::{self, Interval};

/// Room for float error when an interval's end lands on a threshold (means of episode
/// counts).
const INTERVAL_EPS: f64 = 1e-9;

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
    /// Every held-out episode per arm and mix, in the order run: any statistic over episodes
    /// is recomputed from these alone. Absent from seed files written before the evaluation
    /// revision (2026-12-23), which kept only the rates.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub episodes: BTreeMap<ArmKind, BTreeMap<Mask, Vec<EpisodeRecord>>>,
}

/// One closed-loop episode: the episode seed it started from (the start state: every arm of
/// a seed runs the same ones), whether it succeeded, and its control steps.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct EpisodeRecord {
    pub start: u64,
    pub success: bool,
    pub steps: usize,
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

/// The lowest own inverse among `mask`'s singles (each single alone under its own
/// operator), given each factor's; `None` if one is missing. What composing on `mask` is
/// measured against: its hardest factor.
pub fn worst_own_inverse(mask: Mask, own: impl Fn(Factor) -> Option<f64>) -> Option<f64> {
    mask.factors()
        .map(own)
        .try_fold(f64::INFINITY, |worst, v| Some(worst.min(v?)))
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

    /// Records an arm's success on a mix and its episodes.
    pub fn record(&mut self, arm: ArmKind, mix: Mask, success: f64, episodes: &[EpisodeRecord]) {
        self.success.entry(arm).or_default().insert(mix, success);
        self.episodes
            .entry(arm)
            .or_default()
            .insert(mix, episodes.to_vec());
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
    /// Episode-level statistics, from seed files that keep their episodes (the evaluation
    /// revision on).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub episodes: Option<EpisodeStats>,
}

/// What an arm's episodes show beyond the seed means.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeStats {
    /// Every recorded episode (seeds × mixes × episodes per mix).
    pub episodes: usize,
    /// The distinct closed loops among them: identical (seed, start state, outcome) count once,
    /// so a start state whose outcome is the same on every mix counts once.
    pub effective_episodes: usize,
    /// The successes the exact interval counts: the arm's success rate over all its episodes
    /// times the distinct episodes. Counting distinct successes instead would weigh a start
    /// state whose mixes disagree (one success, one failure, whatever the split) against one
    /// whose mixes agree (one outcome), and move the rate off the arm's mean.
    pub effective_successes: f64,
    /// 95% exact (Clopper–Pearson) interval at the arm's success rate, with the distinct
    /// episodes as its independent trials (an effective sample size).
    pub ci95_exact: [f64; 2],
    /// 95% two-level bootstrap: seeds, then start states within a seed (each start state's
    /// outcome averaged over the mixes, so the mixes that share it are resampled together).
    pub ci95_hierarchical: [f64; 2],
    /// The share of seeds on which every start state had the same outcome on every mix: on
    /// those, the mixes tested nothing their first one did not.
    pub identical_mixes_share: f64,
}

/// A paired difference `arm − against` over seeds (each seed's means on the same mixes and
/// start states), one comparison of the decision rule.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PairedDifference {
    pub arm: ArmKind,
    /// The baseline arm (for a best-of baseline, the one with the highest mean over seeds).
    pub against: ArmKind,
    /// The rule's threshold: the comparison holds when the difference is at least this.
    pub min_difference: f64,
    pub mean: f64,
    /// 95% bootstrap over seeds of the per-seed differences (as the phase diagrams take it).
    pub ci95_bootstrap: [f64; 2],
    /// 95% two-level bootstrap: seeds, then start states (the difference at each start
    /// state, averaged over the mixes).
    pub ci95_hierarchical: [f64; 2],
}

impl PairedDifference {
    /// The interval decision's conjunct: the two-level interval wholly clears the threshold.
    pub fn interval_clears(&self) -> bool {
        self.ci95_hierarchical[0] >= self.min_difference - INTERVAL_EPS
    }
}

/// The two decisions of DESIGN §7, side by side.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Decisions {
    /// The paper's, on means (the summary's `go`).
    pub paper: bool,
    /// On intervals: every paired difference's two-level interval wholly clears its
    /// threshold, and the commutative pair's distance interval lies wholly within its bound.
    pub interval: bool,
    /// The commutative pair's open-loop distance: mean over seeds and its 95% bootstrap.
    pub commutator_distance: Option<f64>,
    pub commutator_ci95: Option<[f64; 2]>,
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
    /// The decision rule's comparisons as paired differences with intervals (from seed files
    /// that keep their episodes).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub paired: Vec<PairedDifference>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub decisions: Option<Decisions>,
    /// 95% bootstrap intervals over seeds of the extras [`INTERVAL_EXTRAS`] names.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub extras_ci95: BTreeMap<String, [f64; 2]>,
}

/// The per-seed extras a summary gives an interval: the residual improvement ratio (the
/// paper reports 0.35 [0.25, 0.45]) and the commutative pair's open-loop distance.
pub const INTERVAL_EXTRAS: [&str; 2] = [
    "residual_improvement_ratio",
    crate::rules::COMMUTATIVE_DISTANCE_KEY,
];

/// The bootstrap streams of the episode-level statistics, apart from the seed-level ones
/// (`bootstrap_seed` + the arm's index).
const HIERARCHICAL_STREAM: u64 = 1 << 20;
const PAIRED_STREAM: u64 = 2 << 20;
const EXTRAS_STREAM: u64 = 3 << 20;

/// One start state's outcomes on the held-out mixes of one seed.
fn outcomes_by_start(
    seed: &SeedResult,
    arm: ArmKind,
    held_out: &[Mask],
) -> BTreeMap<u64, Vec<(Mask, bool)>> {
    let mut by_start: BTreeMap<u64, Vec<(Mask, bool)>> = BTreeMap::new();
    if let Some(per_mix) = seed.episodes.get(&arm) {
        for &mix in held_out {
            for e in per_mix.get(&mix).into_iter().flatten() {
                by_start.entry(e.start).or_default().push((mix, e.success));
            }
        }
    }
    by_start
}

fn rate(outcomes: &[(Mask, bool)]) -> f64 {
    outcomes.iter().filter(|o| o.1).count() as f64 / outcomes.len() as f64
}

/// An arm's [`EpisodeStats`] over seeds that all keep their episodes.
fn episode_stats(
    seeds: &[SeedResult],
    arm: ArmKind,
    held_out: &[Mask],
    resamples: usize,
    stream: u64,
) -> EpisodeStats {
    let (mut episodes, mut effective, mut wins, mut identical) = (0, 0, 0usize, 0);
    let mut clusters = Vec::new();
    for seed in seeds {
        let by_start = outcomes_by_start(seed, arm, held_out);
        let mut all_same = true;
        for outcomes in by_start.values() {
            episodes += outcomes.len();
            let successes = outcomes.iter().any(|o| o.1);
            let failures = outcomes.iter().any(|o| !o.1);
            effective += usize::from(successes) + usize::from(failures);
            wins += outcomes.iter().filter(|o| o.1).count();
            all_same &= !(successes && failures);
        }
        identical += usize::from(all_same && !by_start.is_empty());
        clusters.push(by_start.values().map(|o| rate(o)).collect::<Vec<f64>>());
    }
    let effective_successes = wins as f64 / episodes.max(1) as f64 * effective as f64;
    EpisodeStats {
        episodes,
        effective_episodes: effective,
        effective_successes,
        ci95_exact: stats::clopper_pearson(effective_successes, effective),
        ci95_hierarchical: stats::hierarchical_interval(&clusters, resamples, stream),
        identical_mixes_share: identical as f64 / seeds.len() as f64,
    }
}

/// `arm − against` paired per seed and per start state.
fn paired_difference(
    seeds: &[SeedResult],
    arm: ArmKind,
    against: ArmKind,
    min_difference: f64,
    held_out: &[Mask],
    resamples: usize,
    stream: u64,
) -> PairedDifference {
    let mut per_seed = Vec::new();
    let mut clusters = Vec::new();
    for seed in seeds {
        if let (Some(a), Some(b)) = (seed.arm_mean(arm), seed.arm_mean(against)) {
            per_seed.push(a - b);
        }
        let (a, b) = (
            outcomes_by_start(seed, arm, held_out),
            outcomes_by_start(seed, against, held_out),
        );
        let differences: Vec<f64> = a
            .iter()
            .filter_map(|(start, oa)| {
                let ob = b.get(start)?;
                Some(rate(oa) - rate(ob))
            })
            .collect();
        clusters.push(differences);
    }
    PairedDifference {
        arm,
        against,
        min_difference,
        mean: stats::mean(&per_seed),
        ci95_bootstrap: stats::interval(&per_seed, resamples, stream).ci95_bootstrap,
        ci95_hierarchical: stats::hierarchical_interval(&clusters, resamples, stream),
    }
}

impl Summary {
    /// The highest mean success among `arms` that this summary has, and which arm (the first
    /// of equal ones).
    pub fn best_of(&self, arms: &[ArmKind]) -> Option<(ArmKind, f64)> {
        arms.iter()
            .filter_map(|a| self.arms.get(a).map(|s| (*a, s.success_mean)))
            .fold(None, |best, (a, v)| match best {
                Some((_, b)) if b >= v => best,
                _ => Some((a, v)),
            })
    }

    /// The two decisions as a table cell: the paper's (means) / on intervals; the paper's
    /// alone for records from before the evaluation revision.
    pub fn decisions_cell(&self) -> String {
        match &self.decisions {
            Some(d) => format!(
                "{} / {}",
                rules::go_label(d.paper),
                rules::go_label(d.interval)
            ),
            None => rules::go_label(self.go).to_string(),
        }
    }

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
        // Episode-level statistics need every seed's episodes (seed files written before the
        // evaluation revision have none; their summaries keep their bytes).
        let with_episodes = !seeds.is_empty() && seeds.iter().all(|s| !s.episodes.is_empty());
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
            let episodes = with_episodes.then(|| {
                episode_stats(
                    seeds,
                    name,
                    held_out,
                    resamples,
                    bootstrap_seed.wrapping_add(HIERARCHICAL_STREAM + k as u64),
                )
            });
            arms.insert(
                name,
                ArmSummary {
                    success_mean: mean,
                    ci95_bootstrap,
                    ci95_t,
                    per_seed,
                    per_mix,
                    episodes,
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
        let mean_of = |a: ArmKind| arms.get(&a).map(|s: &ArmSummary| s.success_mean);
        let mut paired = Vec::new();
        let mut extras_ci95 = BTreeMap::new();
        let mut decisions = None;
        if with_episodes {
            for (i, c) in rule.comparisons().iter().enumerate() {
                if let (Some(_), Some(against)) = (mean_of(c.arm), c.baseline_arm(&mean_of)) {
                    paired.push(paired_difference(
                        seeds,
                        c.arm,
                        against,
                        c.min_difference,
                        held_out,
                        resamples,
                        bootstrap_seed.wrapping_add(PAIRED_STREAM + i as u64),
                    ));
                }
            }
            for (i, key) in INTERVAL_EXTRAS.iter().enumerate() {
                if let Some(v) = extras_per_seed.get(*key).filter(|v| v.len() == seeds.len()) {
                    let stream = bootstrap_seed.wrapping_add(EXTRAS_STREAM + i as u64);
                    extras_ci95.insert(
                        key.to_string(),
                        stats::interval(v, resamples, stream).ci95_bootstrap,
                    );
                }
            }
            let distance = extras_mean.get(COMMUTATIVE_DISTANCE_KEY).copied();
            let distance_ci = extras_ci95.get(COMMUTATIVE_DISTANCE_KEY).copied();
            let compared = paired.len() == rule.comparisons().len();
            decisions = Some(Decisions {
                paper: go,
                interval: compared
                    && paired.iter().all(PairedDifference::interval_clears)
                    && rules::commutes(distance_ci.map(|c| c[1])),
                commutator_distance: distance,
                commutator_ci95: distance_ci,
            });
        }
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
            paired,
            decisions,
            extras_ci95,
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
        out += &self.episodes_markdown();
        out
    }

    /// The episode-level tables and the two decisions (empty for summaries of seed files
    /// without episodes).
    pub fn episodes_markdown(&self) -> String {
        let Some(decisions) = &self.decisions else {
            return String::new();
        };
        let go = rules::go_label;
        let ci = |c: [f64; 2]| format!("[{:.2}, {:.2}]", c[0], c[1]);
        let mut out = String::from(
            "\n| arm | episodes | distinct | exact 95% CI (distinct) | two-level 95% CI | seeds with identical mixes |\n|---|---|---|---|---|---|\n",
        );
        for (name, a) in &self.arms {
            if let Some(e) = &a.episodes {
                out += &format!(
                    "| {name} | {} | {} ({:.1} successes at the arm's rate) | {} | {} | {:.2} |\n",
                    e.episodes,
                    e.effective_episodes,
                    e.effective_successes,
                    ci(e.ci95_exact),
                    ci(e.ci95_hierarchical),
                    e.identical_mixes_share
                );
            }
        }
        out += "\n| paired difference | mean | 95% bootstrap over seeds | two-level 95% | threshold | interval clears |\n|---|---|---|---|---|---|\n";
        for p in &self.paired {
            out += &format!(
                "| {} − {} | {:+.2} | {} | {} | ≥ {:+.2} | {} |\n",
                p.arm,
                p.against,
                p.mean,
                ci(p.ci95_bootstrap),
                ci(p.ci95_hierarchical),
                p.min_difference,
                if p.interval_clears() { "yes" } else { "no" }
            );
        }
        let stress = match (decisions.commutator_distance, decisions.commutator_ci95) {
            (Some(d), Some(c)) => format!(
                "commutative pair's open-loop distance {d:.4} [{:.4}, {:.4}] (bound {:.2})",
                c[0],
                c[1],
                rules::MAX_COMMUTATIVE_DISTANCE
            ),
            _ => "commutative pair's open-loop distance not measured".to_string(),
        };
        out += &format!(
            "\nDecisions: paper (means) **{}**; interval **{}**; {stress}.\n",
            go(decisions.paper),
            go(decisions.interval)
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
            episodes: BTreeMap::new(),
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

    /// Seeds with every episode: compose scores the same start states the same on both
    /// mixes, so each start counts once; the oracle differs on one, which counts twice.
    #[test]
    fn episode_statistics_count_identical_closed_loops_once_and_decide_on_intervals() {
        let held = vec![Mask::OBS_DYNAMICS, Mask::POLICY_DYNAMICS];
        let run = |outcomes: [bool; 2]| -> Vec<EpisodeRecord> {
            outcomes
                .iter()
                .enumerate()
                .map(|(i, &success)| EpisodeRecord {
                    start: i as u64,
                    success,
                    steps: 50,
                })
                .collect()
        };
        let seeds: Vec<SeedResult> = (0..6)
            .map(|k| {
                let mut s = seed(k, 1.0, 1.0, 0.0);
                for mix in &held {
                    s.record(ArmKind::Compose, *mix, 1.0, &run([true, true]));
                    s.record(ArmKind::ZeroShot, *mix, 0.0, &run([false, false]));
                }
                s.record(ArmKind::OracleMixed, held[0], 1.0, &run([true, true]));
                s.record(ArmKind::OracleMixed, held[1], 0.5, &run([true, false]));
                s
            })
            .collect();
        let s = Summary::from_seeds("p", &held, &seeds, 2000, 3, &ComposeVsOracle);
        let compose = s.arms[&ArmKind::Compose].episodes.as_ref().unwrap();
        assert_eq!((compose.episodes, compose.effective_episodes), (24, 12));
        assert_eq!(compose.effective_successes, 12.0);
        assert_eq!(compose.identical_mixes_share, 1.0);
        assert_eq!(compose.ci95_exact[1], 1.0);
        assert!((compose.ci95_exact[0] - 0.025f64.powf(1.0 / 12.0)).abs() < 1e-9);
        let oracle = s.arms[&ArmKind::OracleMixed].episodes.as_ref().unwrap();
        assert_eq!(
            (oracle.effective_episodes, oracle.identical_mixes_share),
            (18, 0.0)
        );
        // Its rate is 0.75 (18 of 24 episodes), and so is the exact interval's: 13.5 of the 18
        // distinct ones. Distinct successes (12 of 18) would have put it at 0.67.
        assert_eq!(oracle.effective_successes, 13.5);
        assert!(oracle.ci95_exact[0] < 0.75 && 0.75 < oracle.ci95_exact[1]);
        assert_eq!(oracle.ci95_exact, stats::clopper_pearson(13.5, 18));
        // compose − oracle is +0.25 on every seed; compose − zero shot +1.
        assert_eq!(s.paired.len(), 2);
        assert_eq!(s.paired[0].against, ArmKind::OracleMixed);
        assert!((s.paired[0].mean - 0.25).abs() < 1e-12);
        assert_eq!(s.paired[1].against, ArmKind::ZeroShot);
        let d = s.decisions.as_ref().unwrap();
        assert!(d.paper && d.interval, "{d:?}");
        assert_eq!(d.commutator_distance, None);
        assert!(
            s.table_markdown()
                .contains("Decisions: paper (means) **GO**; interval **GO**")
        );
        // Without episodes (older seed files) none of it is reported.
        let old = Summary::from_seeds(
            "p",
            &held,
            &[seed(0, 1.0, 1.0, 0.0)],
            100,
            3,
            &ComposeVsOracle,
        );
        assert!(old.decisions.is_none() && old.paired.is_empty());
        assert!(!old.table_markdown().contains("Decisions"));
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
