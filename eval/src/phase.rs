//! The compositionality phase diagram: where, over two ShiftSpec magnitudes, composition
//! holds.
//!
//! It reads an arms-mode sweep over two fields (each cell runs the protocol's held-out arms,
//! and its `summary.json` keeps every arm's per-seed success). The arms compared are the
//! kind's decision rule's ([`DecisionRule::method`]): the *method* (compose for the residual
//! kind, ordered compose for the delay kind, the gate for IGA) and its baselines (the
//! non-compositional arms, or IGA's fixed arms). Per cell it takes two paired differences
//! over seeds, each with a 95% bootstrap interval of its mean:
//!
//! - `gain` = method − the best baseline (the one with the highest mean in that cell);
//! - `gap` = method − oracle.
//!
//! DESIGN §7's decision, read against the intervals rather than the means:
//!
//! - **GO** when the whole interval of `gain` is at least [`MIN_GAIN_OVER_NON_COMPOSITIONAL`]
//!   and the whole interval of `gap` is at least −[`MAX_GAP_TO_ORACLE`];
//! - **NO-GO** when the whole interval of either lies below its threshold;
//! - **undecided** otherwise: the seeds do not settle it.

use std::path::Path;

use csa_core::ArmKind;
use serde::Serialize;

use crate::EvalError;
use crate::rules::{DecisionRule, MAX_GAP_TO_ORACLE, MIN_GAIN_OVER_NON_COMPOSITIONAL};
use crate::stats::{self, Interval};
use crate::summary::Summary;
use crate::sweep::SweepSummary;

/// Room for float error in the threshold comparisons (success rates are multiples of
/// 1/episodes).
const EPS: f64 = 1e-9;

/// A cell's decision against the intervals.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Mark {
    Go,
    NoGo,
    Undecided,
}

impl Mark {
    pub fn label(self) -> &'static str {
        match self {
            Mark::Go => "GO",
            Mark::NoGo => "NO-GO",
            Mark::Undecided => "undecided",
        }
    }

    /// From the intervals of `gain` and `gap` (module docs).
    pub fn of(gain: [f64; 2], gap: [f64; 2]) -> Mark {
        let min_gain = MIN_GAIN_OVER_NON_COMPOSITIONAL - EPS;
        let min_gap = -MAX_GAP_TO_ORACLE - EPS;
        if gain[0] >= min_gain && gap[0] >= min_gap {
            Mark::Go
        } else if gain[1] < min_gain || gap[1] < min_gap {
            Mark::NoGo
        } else {
            Mark::Undecided
        }
    }
}

/// One cell of the diagram.
#[derive(Debug, Clone, Serialize)]
pub struct PhaseCell {
    /// The values of the two varying fields, in their order.
    pub at: [f64; 2],
    /// The method arm's mean success.
    pub method: f64,
    pub oracle: f64,
    /// The baseline with the highest mean here.
    pub best_baseline: ArmKind,
    pub best_baseline_mean: f64,
    /// method − best baseline, per seed, as an interval.
    pub gain: Interval,
    /// method − oracle, per seed, as an interval.
    pub gap: Interval,
    /// method − the worst single of each mix (its own inverse), mean over the mixes, per
    /// seed, as an interval: what composing costs beyond the hardest single. `None` when the
    /// cell's seeds kept no singles' table.
    pub cost: Option<Interval>,
    pub mark: Mark,
}

/// A phase diagram: the two varying fields (`fields[0]` down the rows, `fields[1]` across
/// the columns), their values, and the cells in grid order (the later field fastest).
#[derive(Debug, Clone, Serialize)]
pub struct PhaseDiagram {
    pub protocol: String,
    /// The arm judged (compose, ordered_compose, iga).
    pub method: ArmKind,
    pub fields: [String; 2],
    pub values: [Vec<f64>; 2],
    pub seeds: usize,
    pub cells: Vec<PhaseCell>,
}

impl PhaseDiagram {
    /// The diagram of the arms sweep in `sweep_dir`, if its grid varies exactly two fields
    /// (`None` otherwise, or in singles mode). Reads each cell's `summary.json`.
    pub fn read(
        sweep_dir: &Path,
        summary: &SweepSummary,
        rule: &dyn DecisionRule,
        resamples: usize,
        bootstrap_seed: u64,
    ) -> Result<Option<PhaseDiagram>, EvalError> {
        let (method_arm, baselines) = rule.method();
        if summary.cells.iter().any(|c| c.arms.is_none()) {
            return Ok(None);
        }
        let values_of = |field: &String| {
            let mut v: Vec<f64> = summary.cells.iter().map(|c| c.set[field]).collect();
            v.sort_by(f64::total_cmp);
            v.dedup();
            v
        };
        let varying: Vec<(&String, Vec<f64>)> = summary
            .fields
            .iter()
            .map(|f| (f, values_of(f)))
            .filter(|(_, v)| v.len() > 1)
            .collect();
        let [(fy, vy), (fx, vx)] = varying.as_slice() else {
            return Ok(None);
        };
        let mut cells = Vec::new();
        for cell in &summary.cells {
            let name = summary
                .fields
                .iter()
                .map(|f| format!("{f}={}", cell.set[f]))
                .collect::<Vec<_>>()
                .join(",");
            let path = sweep_dir.join("cells").join(&name).join("summary.json");
            let bytes = std::fs::read(&path).map_err(EvalError::io(&path))?;
            let s: Summary = serde_json::from_slice(&bytes)
                .map_err(EvalError::encode(&path, "unreadable cell summary"))?;
            let arm = |a: ArmKind| s.arms.get(&a);
            let (Some(method), Some(oracle)) = (arm(method_arm), arm(ArmKind::OracleMixed)) else {
                return Err(EvalError::Config {
                    file: path,
                    field: "arms".into(),
                    reason: format!(
                        "a phase diagram needs the {} and oracle_mixed arms",
                        method_arm.key()
                    ),
                });
            };
            let Some((best, best_summary)) = baselines
                .iter()
                .filter_map(|&a| arm(a).map(|s| (a, s)))
                .max_by(|a, b| a.1.success_mean.total_cmp(&b.1.success_mean))
            else {
                return Err(EvalError::Config {
                    file: path,
                    field: "arms".into(),
                    reason: "a phase diagram needs one of the rule's baseline arms".into(),
                });
            };
            let paired = |other: &[f64]| -> Result<Vec<f64>, EvalError> {
                if other.len() != method.per_seed.len() {
                    return Err(EvalError::Config {
                        file: path.clone(),
                        field: "arms".into(),
                        reason: "arms with different seed counts cannot be paired".into(),
                    });
                }
                Ok(method
                    .per_seed
                    .iter()
                    .zip(other)
                    .map(|(c, o)| c - o)
                    .collect())
            };
            let gain = stats::interval(&paired(&best_summary.per_seed)?, resamples, bootstrap_seed);
            let gap = stats::interval(&paired(&oracle.per_seed)?, resamples, bootstrap_seed);
            let cost = worst_singles(&s)
                .map(|worst| paired(&worst))
                .transpose()?
                .map(|cost| stats::interval(&cost, resamples, bootstrap_seed));
            cells.push(PhaseCell {
                at: [cell.set[*fy], cell.set[*fx]],
                method: method.success_mean,
                oracle: oracle.success_mean,
                best_baseline: best,
                best_baseline_mean: best_summary.success_mean,
                mark: Mark::of(gain.ci95_bootstrap, gap.ci95_bootstrap),
                gain,
                gap,
                cost,
            });
        }
        Ok(Some(PhaseDiagram {
            protocol: summary.protocol.clone(),
            method: method_arm,
            fields: [fy.to_string(), fx.to_string()],
            values: [vy.clone(), vx.clone()],
            seeds: summary.seeds.len(),
            cells,
        }))
    }

    /// [`PhaseDiagram::grid_markdown`] of the composition cost, `mean [lo, hi]` (`None` when a
    /// cell has none).
    pub fn cost_grid(&self) -> Option<String> {
        if self.cells.iter().any(|c| c.cost.is_none()) {
            return None;
        }
        Some(self.interval_grid(|c| c.cost.as_ref().expect("checked above"), false))
    }

    /// The figure's CSV (`phase.csv`): a row per cell, its two fields' values, the method
    /// arm and its mean, the oracle's mean, the best baseline and its mean, `gain` and `gap`
    /// with their 95% bootstrap intervals, and the mark (`GO`, `NO-GO`, `undecided`).
    pub fn table(&self) -> crate::csv::Table {
        use crate::csv::float;
        let mut header = self.fields.to_vec();
        header.extend(
            [
                "method",
                "method_mean",
                "oracle_mean",
                "best_baseline",
                "best_baseline_mean",
                "gain_mean",
                "gain_ci95_lo",
                "gain_ci95_hi",
                "gap_mean",
                "gap_ci95_lo",
                "gap_ci95_hi",
                "mark",
            ]
            .map(String::from),
        );
        let mut table = crate::csv::Table::new(header);
        for c in &self.cells {
            let [gain_lo, gain_hi] = c.gain.ci95_bootstrap;
            let [gap_lo, gap_hi] = c.gap.ci95_bootstrap;
            table.push(vec![
                float(c.at[0]),
                float(c.at[1]),
                self.method.key().into(),
                float(c.method),
                float(c.oracle),
                c.best_baseline.key().into(),
                float(c.best_baseline_mean),
                float(c.gain.mean),
                float(gain_lo),
                float(gain_hi),
                float(c.gap.mean),
                float(gap_lo),
                float(gap_hi),
                c.mark.label().into(),
            ]);
        }
        table
    }

    /// The cell at row value `y` and column value `x`.
    pub fn cell(&self, y: f64, x: f64) -> Option<&PhaseCell> {
        self.cells.iter().find(|c| c.at == [y, x])
    }

    /// How many cells carry each mark: (GO, NO-GO, undecided).
    pub fn counts(&self) -> (usize, usize, usize) {
        let n = |m: Mark| self.cells.iter().filter(|c| c.mark == m).count();
        (n(Mark::Go), n(Mark::NoGo), n(Mark::Undecided))
    }

    /// A markdown grid: rows `fields[0]`, columns `fields[1]`, each entry `entry(cell)`.
    pub fn grid_markdown(&self, entry: impl Fn(&PhaseCell) -> String) -> String {
        let mut out = format!(
            "| `{}` \\ `{}` | {} |\n",
            self.fields[0],
            self.fields[1],
            self.values[1]
                .iter()
                .map(f64::to_string)
                .collect::<Vec<_>>()
                .join(" | ")
        );
        out += &format!("|{}\n", " --- |".repeat(self.values[1].len() + 1));
        for &y in &self.values[0] {
            let row: Vec<String> = self.values[1]
                .iter()
                .map(|&x| self.cell(y, x).map_or_else(|| "-".into(), &entry))
                .collect();
            out += &format!("| {y} | {} |\n", row.join(" | "));
        }
        out
    }

    /// [`PhaseDiagram::grid_markdown`] of one quantity's interval, `mean [lo, hi]`, with the
    /// cell's mark if `marks`.
    pub fn interval_grid(&self, quantity: fn(&PhaseCell) -> &Interval, marks: bool) -> String {
        self.grid_markdown(|c| {
            let q = quantity(c);
            let mark = if marks {
                format!(" **{}**", c.mark.label())
            } else {
                String::new()
            };
            format!("{}{mark}", q.markdown(true))
        })
    }
}

/// Per seed, the mean over `summary`'s held-out mixes of the worst own inverse among each
/// mix's singles (the seeds' singles' table in `extras_per_seed`); `None` without it.
fn worst_singles(summary: &Summary) -> Option<Vec<f64>> {
    use crate::summary::{SingleArm, single_key, worst_own_inverse};
    let n = summary.n_seeds;
    let own = |f: csa_core::Factor| {
        summary
            .extras_per_seed
            .get(&single_key(f, SingleArm::OwnInverse))
            .filter(|v| v.len() == n)
    };
    if summary.held_out.is_empty() {
        return None;
    }
    (0..n)
        .map(|k| {
            let mut sum = 0.0;
            for &mask in &summary.held_out {
                sum += worst_own_inverse(mask, |f| own(f).map(|v| v[k]))?;
            }
            Some(sum / summary.held_out.len() as f64)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rules::ComposeVsOracle;
    use crate::summary::SeedResult;
    use crate::sweep::{ArmCell, CellSummary};
    use csa_core::Mask;
    use std::collections::BTreeMap;

    /// A sweep folder of a 2 × 2 grid whose cells' summaries hold the given per-seed
    /// successes (compose, oracle, best single, zero shot), and its `sweep.json` value.
    fn fake_sweep(dir: &Path, cells: &[([f64; 2], [[f64; 4]; 3])]) -> SweepSummary {
        let held = [Mask::OBS_DYNAMICS];
        let mut summaries = Vec::new();
        for (at, seeds) in cells {
            let results: Vec<SeedResult> = seeds
                .iter()
                .enumerate()
                .map(|(k, [c, o, b, z])| SeedResult {
                    seed: k as u64,
                    success: [
                        (ArmKind::Compose, *c),
                        (ArmKind::OracleMixed, *o),
                        (ArmKind::BestSingle, *b),
                        (ArmKind::ZeroShot, *z),
                    ]
                    .into_iter()
                    .map(|(arm, v)| (arm, BTreeMap::from([(held[0], v)])))
                    .collect(),
                    diverged: vec![],
                    extras: BTreeMap::new(),
                    episodes: BTreeMap::new(),
                })
                .collect();
            let s = Summary::from_seeds("p", &held, &results, 1000, 0, &ComposeVsOracle);
            let name = format!("a={},b={}", at[0], at[1]);
            let cell = dir.join("cells").join(name);
            std::fs::create_dir_all(&cell).unwrap();
            std::fs::write(cell.join("summary.json"), serde_json::to_vec(&s).unwrap()).unwrap();
            let arms = s
                .arms
                .iter()
                .map(|(&a, x)| {
                    (
                        a,
                        ArmCell {
                            success_mean: x.success_mean,
                            ci95_bootstrap: x.ci95_bootstrap,
                        },
                    )
                })
                .collect();
            summaries.push(CellSummary {
                set: BTreeMap::from([("a".to_string(), at[0]), ("b".to_string(), at[1])]),
                singles: None,
                arms: Some(arms),
            });
        }
        SweepSummary {
            protocol: "p".into(),
            fields: vec!["a".into(), "b".into()],
            seeds: vec![0, 1, 2],
            cells: summaries,
        }
    }

    #[test]
    fn the_cost_pairs_each_seed_with_the_worst_own_inverse_of_each_mixs_singles() {
        use crate::summary::{SingleArm, single_key};
        use csa_core::Factor;
        let held = [Mask::OBS_DYNAMICS, Mask::POLICY_DYNAMICS];
        // Per seed: own inverses (obs, pol, dyn), compose on both mixes.
        let seeds = [([1.0, 0.5, 0.75], 0.75), ([1.0, 1.0, 1.0], 0.5)];
        let results: Vec<SeedResult> = seeds
            .iter()
            .enumerate()
            .map(|(k, (own, c))| SeedResult {
                seed: k as u64,
                success: BTreeMap::from([(
                    ArmKind::Compose,
                    held.iter().map(|&m| (m, *c)).collect(),
                )]),
                diverged: vec![],
                extras: Factor::ALL
                    .iter()
                    .zip(own)
                    .map(|(&f, &v)| (single_key(f, SingleArm::OwnInverse), v))
                    .collect(),
                episodes: BTreeMap::new(),
            })
            .collect();
        let s = Summary::from_seeds("p", &held, &results, 100, 0, &ComposeVsOracle);
        // Seed 0: worst of obs+dyn is dyn's 0.75, of pol+dyn pol's 0.5; seed 1: 1 and 1.
        assert_eq!(worst_singles(&s), Some(vec![0.625, 1.0]));
        // Without the singles' table there is no cost.
        let bare = Summary::from_seeds("p", &held, &results[..0], 100, 0, &ComposeVsOracle);
        assert_eq!(worst_singles(&bare), Some(vec![]));
        let mut stripped = results.clone();
        stripped[1].extras.clear();
        let partial = Summary::from_seeds("p", &held, &stripped, 100, 0, &ComposeVsOracle);
        assert_eq!(worst_singles(&partial), None);
    }

    #[test]
    fn a_diagram_pairs_seeds_picks_the_best_baseline_per_cell_and_lays_out_the_grid() {
        let dir = std::env::temp_dir().join(format!("csa-phase-test-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        // (compose, oracle, best single, zero shot) per seed.
        let sweep = fake_sweep(
            &dir,
            &[
                // Composition needed and holding: GO.
                ([0.0, 1.0], [[1.0, 1.0, 0.0, 0.0]; 3]),
                // The best single already solves it: NO-GO, and zero shot is not the best.
                ([0.0, 2.0], [[1.0, 1.0, 1.0, 0.5]; 3]),
                // One seed's gain is 0: the interval straddles 8 pp, undecided.
                (
                    [5.0, 1.0],
                    [
                        [1.0, 1.0, 0.0, 0.0],
                        [1.0, 1.0, 0.0, 0.0],
                        [0.5, 0.5, 0.5, 0.0],
                    ],
                ),
                // Far below the oracle: NO-GO.
                ([5.0, 2.0], [[0.0, 1.0, 0.0, 0.0]; 3]),
            ],
        );
        let d = PhaseDiagram::read(&dir, &sweep, &ComposeVsOracle, 1000, 0)
            .unwrap()
            .expect("two varying fields of arms");
        std::fs::remove_dir_all(&dir).unwrap();
        assert_eq!(d.method, ArmKind::Compose);
        assert_eq!(d.fields, ["a".to_string(), "b".to_string()]);
        assert_eq!(d.values, [vec![0.0, 5.0], vec![1.0, 2.0]]);
        let cell = |a, b| d.cell(a, b).unwrap();
        assert_eq!(cell(0.0, 1.0).mark, Mark::Go);
        assert_eq!(cell(0.0, 1.0).gain.mean, 1.0);
        assert_eq!(cell(0.0, 2.0).best_baseline, ArmKind::BestSingle);
        assert_eq!(cell(0.0, 2.0).mark, Mark::NoGo);
        let undecided = cell(5.0, 1.0);
        assert_eq!(undecided.mark, Mark::Undecided, "{:?}", undecided.gain);
        assert!((undecided.gain.mean - 2.0 / 3.0).abs() < 1e-12);
        assert_eq!(cell(5.0, 2.0).gap.mean, -1.0);
        assert_eq!(cell(5.0, 2.0).mark, Mark::NoGo);
        // These seeds kept no singles' table: no cost, and no cost table.
        assert!(d.cells.iter().all(|c| c.cost.is_none()) && d.cost_grid().is_none());
        assert_eq!(d.counts(), (1, 2, 1));
        let grid = d.interval_grid(|c| &c.gain, true);
        assert!(grid.starts_with("| `a` \\ `b` | 1 | 2 |"), "{grid}");
        assert!(grid.contains("| 5 | +0.67 ["), "{grid}");
    }

    #[test]
    fn a_cell_is_go_only_when_both_intervals_clear_their_thresholds() {
        assert_eq!(Mark::of([0.08, 0.5], [-0.05, 0.0]), Mark::Go);
        assert_eq!(Mark::of([0.5, 0.9], [0.0, 0.1]), Mark::Go);
        // One interval straddles its threshold: the seeds do not decide.
        assert_eq!(Mark::of([0.0, 0.5], [0.0, 0.0]), Mark::Undecided);
        assert_eq!(Mark::of([0.3, 0.5], [-0.2, 0.0]), Mark::Undecided);
        // Either interval wholly below: NO-GO, even if the other is fine.
        assert_eq!(Mark::of([-0.1, 0.07], [0.0, 0.0]), Mark::NoGo);
        assert_eq!(Mark::of([0.5, 0.9], [-0.4, -0.06]), Mark::NoGo);
    }
}
