//! Document pieces the kinds share: the section of a residual-probe protocol (its shift,
//! the calibration table, the held-out arms beside the paper's numbers).

use std::fmt::Write as _;

use csa_core::{ArmKind, Factor};

use super::Protocol;
use crate::rules::{self, MAX_GAP_TO_ORACLE, SingleScores};
use crate::stats;
use crate::summary::{SingleArm, Summary, single_key, worst_own_inverse};

fn fmt_opt(x: Option<f64>) -> String {
    x.map_or("—".to_string(), |v| format!("{v:.2}"))
}

/// Single-factor means over the first `n` seeds, per factor (`None` where a seed lacks one).
fn singles_over(
    summary: &Summary,
    n: usize,
    factors: &[Factor],
) -> Vec<(Factor, Option<f64>, Option<f64>)> {
    let mean = |key: String| {
        summary
            .extras_per_seed
            .get(&key)
            .filter(|v| n > 0 && v.len() >= n)
            .map(|v| v[..n].iter().sum::<f64>() / n as f64)
    };
    factors
        .iter()
        .map(|&f| {
            (
                f,
                mean(single_key(f, SingleArm::ZeroShot)),
                mean(single_key(f, SingleArm::OwnInverse)),
            )
        })
        .collect()
}

fn rule_met(table: &[(Factor, Option<f64>, Option<f64>)]) -> bool {
    table.iter().all(|(_, z, o)| match (z, o) {
        (Some(zero_shot), Some(own_inverse)) => SingleScores {
            zero_shot: *zero_shot,
            own_inverse: *own_inverse,
        }
        .meets_rule(),
        _ => false,
    })
}

/// A single-factor mean, bold when it breaks the rule.
fn mark(value: Option<f64>, zero_shot: bool) -> String {
    match value {
        Some(v)
            if (zero_shot && !rules::single_hurts(v))
                || (!zero_shot && !rules::single_restored(v)) =>
        {
            format!("**{v:.2}**")
        }
        other => fmt_opt(other),
    }
}

/// The `[shift]` tables of the config file, comments included, for the frozen doc: from
/// `[shift]` to the next table that is not part of it.
fn shift_text(protocol: &Protocol) -> String {
    let Ok(text) = std::fs::read_to_string(&protocol.path) else {
        return protocol.spec.to_toml_string().unwrap_or_default();
    };
    let mut lines = Vec::new();
    let mut inside = false;
    for line in text.lines() {
        let trimmed = line.trim_start();
        if trimmed.starts_with('[') {
            inside = trimmed.starts_with("[shift]") || trimmed.starts_with("[shift.");
        }
        if inside {
            lines.push(line);
        }
    }
    // Comments after the last shift table introduce the table that follows it.
    while lines
        .last()
        .is_some_and(|l| l.trim().is_empty() || l.trim_start().starts_with('#'))
    {
        lines.pop();
    }
    lines.iter().map(|l| format!("{l}\n")).collect()
}

/// One protocol's section: the single-factor calibration table, the arm table with the
/// paper's numbers, and the decision.
pub(super) fn section(summary: &Summary, protocol: &Protocol) -> String {
    let paper = &protocol.paper;
    let mut out = String::new();
    let _ = writeln!(out, "## {}\n", summary.protocol);
    out += &calibration_part(summary, protocol);
    out += &arm_table(summary, protocol);
    let extra = |k: &str| summary.extras_mean.get(k).copied();
    if let (Some(c), Some(o)) = (
        summary.arms.get(&ArmKind::Compose),
        summary.arms.get(&ArmKind::OracleMixed),
    ) && c.success_mean > o.success_mean + MAX_GAP_TO_ORACLE
    {
        let _ = writeln!(
            out,
            "\nCompose beats the oracle by {:+.0} pp: the oracle, fitted directly on each mix, is not an upper bound here, so the \"within {:.0} pp of the oracle\" half of the rule is met trivially.",
            100.0 * (c.success_mean - o.success_mean),
            100.0 * MAX_GAP_TO_ORACLE
        );
    }
    let _ = writeln!(
        out,
        "\nDecision: {} (per-seed GO rate {:.2}{}). Selected dynamics mix, mean over seeds: {}; ridge: {}. Residual improvement ratio (share of the one-step next-state mismatch removed by the action correction on validation probes): {}. Diverged episodes: {}.\n\nPaper: {}.\n",
        decision_text(summary),
        summary.go_rate,
        // The paper's protocols are all GO in it; a protocol it lacks has no decision there.
        if paper.order == u32::MAX {
            ""
        } else {
            "; paper: GO"
        },
        fmt_opt(extra("mix")),
        extra("ridge").map_or("—".to_string(), |r| format!("{r:.0e}")),
        with_interval(summary, "residual_improvement_ratio"),
        summary.diverged_episodes,
        paper.notes.trim_end_matches('.')
    );
    let per_seed: Vec<String> = summary
        .extras_per_seed
        .get("mix")
        .map(|v| v.iter().map(|m| format!("{m:.2}")).collect())
        .unwrap_or_default();
    let _ = writeln!(out, "Selected mix per seed: {}.\n", per_seed.join(", "));
    out
}

/// The calibration half of a section: the frozen ShiftSpec and the evaluation seeds'
/// single-factor table (the calibration seeds' own table is the calibration record, which
/// the document shows after the section, [`crate::calibration`]).
pub(super) fn calibration_part(summary: &Summary, protocol: &Protocol) -> String {
    let common = &protocol.common;
    let mut out = String::new();
    let all = singles_over(summary, summary.n_seeds, protocol.factors().factors());
    let rule = rules::calibration_rule_text();
    let _ = writeln!(
        out,
        "ShiftSpec (frozen from the calibration seeds' single-factor table, the calibration record below):\n\n```toml\n{}```\n",
        shift_text(protocol)
    );
    let calibration = &common.calibration_seeds;
    let _ = writeln!(
        out,
        "### Single-factor table on the evaluation seeds (the rule: {rule})\n\nMeans over the evaluation seeds {first}–{last}, measured after freezing; the ShiftSpec was chosen on the calibration seeds {}–{} alone.\n",
        calibration.start,
        calibration.end - 1,
        first = common.first_seed,
        last = common.first_seed + summary.n_seeds as u64 - 1,
    );
    let _ = writeln!(out, "| single | zero shot | own inverse |\n|---|---|---|");
    for (factor, zero, own) in &all {
        let _ = writeln!(
            out,
            "| {factor} | {} | {} |",
            mark(*zero, true),
            mark(*own, false)
        );
    }
    if !rule_met(&all) {
        let _ = writeln!(
            out,
            "\nOn the evaluation seeds the rule does not hold everywhere (marked **bold**); the ShiftSpec was not changed after.",
        );
    }
    out
}

/// The decision as a document states it: both decisions when the seeds keep their episodes
/// (DESIGN §7), the paper's alone for older records.
pub(super) fn decision_text(summary: &Summary) -> String {
    let label = crate::rules::go_label;
    match &summary.decisions {
        Some(d) => format!(
            "**{}** by the paper's decision (on means, with the commutator conjunct); **{}** by the interval decision (every paired difference's two-level 95% interval wholly clears its threshold)",
            label(d.paper),
            label(d.interval)
        ),
        None => format!("**{}** (the paper's decision, on means)", label(summary.go)),
    }
}

/// A per-seed extra's mean with its 95% bootstrap interval over seeds, where the summary
/// has one ([`crate::summary::INTERVAL_EXTRAS`]).
pub(super) fn with_interval(summary: &Summary, key: &str) -> String {
    match (summary.extras_mean.get(key), summary.extras_ci95.get(key)) {
        (Some(m), Some(c)) => format!("{m:.2} [{:.2}, {:.2}]", c[0], c[1]),
        (Some(m), None) => format!("{m:.2}"),
        _ => "—".into(),
    }
}

/// The held-out arms' table, the paper's number beside ours.
pub(super) fn arm_table(summary: &Summary, protocol: &Protocol) -> String {
    let paper = &protocol.paper;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "\n### Held-out mixes ({} seeds here, {})\n",
        summary.n_seeds,
        paper.seeds_phrase()
    );
    let _ = writeln!(
        out,
        "| arm | ours | 95% bootstrap CI | 95% t CI | paper |\n|---|---|---|---|---|"
    );
    for (name, a) in &summary.arms {
        let _ = writeln!(
            out,
            "| {name} | {:.2} | [{:.2}, {:.2}] | [{:.2}, {:.2}] | {} |",
            a.success_mean,
            a.ci95_bootstrap[0],
            a.ci95_bootstrap[1],
            a.ci95_t[0],
            a.ci95_t[1],
            fmt_opt(paper.arms.get(name).copied())
        );
    }
    out += &summary.episodes_markdown();
    out
}

/// The best non-compositional arm's mean success, and which arm.
pub(super) fn best_non_compositional(summary: &Summary) -> Option<(ArmKind, f64)> {
    summary.best_of(&crate::rules::NON_COMPOSITIONAL)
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

/// Does composing cost anything? One protocol's held-out mixes against their singles, from
/// its seed files: per mix, the worst of its singles' own inverses (each single alone,
/// corrected by its own operator), `compose` on the mix, and their paired difference per seed
/// with its 95% bootstrap interval over seeds; then success by composition depth (1: each
/// single's own inverse, 2: the two-factor mixes, 3: the triple), compose and the oracle.
pub(super) fn composition_cost(
    results_root: &std::path::Path,
    protocol: &Protocol,
) -> Result<String, crate::EvalError> {
    use csa_core::Mask;
    let dir = crate::results::ResultsDir::new(results_root, protocol.id(), "main");
    let seeds = dir.seed_results()?;
    let own = |s: &crate::summary::SeedResult, f: Factor| {
        s.extras.get(&single_key(f, SingleArm::OwnInverse)).copied()
    };
    let rate = |s: &crate::summary::SeedResult, arm: ArmKind, mask: Mask| {
        s.success.get(&arm).and_then(|m| m.get(&mask)).copied()
    };
    let resamples = protocol.common.bootstrap_resamples;
    let mut out = format!(
        "### {}: does composing cost anything?\n\n\
         Per held-out mix, over the {} evaluation seeds: the worst of its singles' own inverses \
         (each single alone under its own operator), `compose` on the mix, and the paired \
         difference per seed (95% bootstrap interval over seeds). A difference below zero is what \
         the mix costs beyond its hardest single.\n\n\
         | mix | worst single's own inverse | `compose` | `compose` − worst single | `oracle_mixed` |\n\
         |---|---|---|---|---|\n",
        protocol.id(),
        seeds.len()
    );
    for &mask in &protocol.held_out() {
        let mut worst = Vec::new();
        let mut compose = Vec::new();
        let mut oracle = Vec::new();
        let mut diff = Vec::new();
        for s in &seeds {
            let worst_single = worst_own_inverse(mask, |f| own(s, f));
            let (Some(w), Some(c)) = (worst_single, rate(s, ArmKind::Compose, mask)) else {
                continue;
            };
            worst.push(w);
            compose.push(c);
            diff.push(c - w);
            oracle.extend(rate(s, ArmKind::OracleMixed, mask));
        }
        let iv = |xs: &[f64]| stats::interval(xs, resamples, 0);
        let _ = writeln!(
            out,
            "| {mask} | {:.2} | {:.2} | {} | {:.2} |",
            stats::mean(&worst),
            stats::mean(&compose),
            iv(&diff).markdown(true),
            stats::mean(&oracle),
        );
    }
    let _ = writeln!(
        out,
        "\n| composition depth | what | `compose` [95%] | `oracle_mixed` [95%] |\n|---|---|---|---|"
    );
    let held_out = protocol.held_out();
    for depth in 1..=protocol.factors().factors().len() {
        if depth > 1 && !held_out.iter().any(|m| m.count() == depth) {
            continue;
        }
        let (mut compose, mut oracle) = (Vec::new(), Vec::new());
        for s in &seeds {
            let (c, o): (Vec<f64>, Vec<f64>) = if depth == 1 {
                let own: Vec<f64> = protocol
                    .factors()
                    .factors()
                    .iter()
                    .filter_map(|&f| own(s, f))
                    .collect();
                (own.clone(), own)
            } else {
                let mixes = held_out.iter().filter(|m| m.count() == depth);
                (
                    mixes
                        .clone()
                        .filter_map(|&m| rate(s, ArmKind::Compose, m))
                        .collect(),
                    mixes
                        .filter_map(|&m| rate(s, ArmKind::OracleMixed, m))
                        .collect(),
                )
            };
            if !c.is_empty() {
                compose.push(stats::mean(&c));
            }
            if !o.is_empty() {
                oracle.push(stats::mean(&o));
            }
        }
        let what = match depth {
            1 => "each single alone, under its own operator (the oracle of a single is that fit)"
                .to_string(),
            _ => protocol
                .held_out()
                .iter()
                .filter(|m| m.count() == depth)
                .map(|m| format!("`{m}`"))
                .collect::<Vec<_>>()
                .join(", "),
        };
        let cell = |xs: &[f64]| {
            if xs.is_empty() {
                "—".to_string()
            } else {
                stats::interval(xs, resamples, 0).markdown(false)
            }
        };
        let _ = writeln!(
            out,
            "| {depth} | {what} | {} | {} |",
            cell(&compose),
            cell(&oracle)
        );
    }
    out.push('\n');
    Ok(out)
}
