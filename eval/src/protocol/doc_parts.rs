//! Document pieces the kinds share: the section of a residual-probe protocol (its shift,
//! the calibration table, the held-out arms beside the paper's numbers).

use std::fmt::Write as _;

use csa_core::{ArmKind, Factor};

use super::Protocol;
use crate::rules::{
    self, CALIBRATION_MAX_ZERO_SHOT, CALIBRATION_MIN_OWN_INVERSE, MAX_GAP_TO_ORACLE, SingleScores,
};
use crate::summary::{SingleArm, Summary, single_key};

fn fmt_opt(x: Option<f64>) -> String {
    x.map_or("—".to_string(), |v| format!("{v:.2}"))
}

/// Single-factor means over the first `n` seeds, per factor (`None` where a seed lacks one).
fn singles_over(summary: &Summary, n: usize) -> Vec<(Factor, Option<f64>, Option<f64>)> {
    let mean = |key: String| {
        summary
            .extras_per_seed
            .get(&key)
            .filter(|v| n > 0 && v.len() >= n)
            .map(|v| v[..n].iter().sum::<f64>() / n as f64)
    };
    Factor::ALL
        .into_iter()
        .map(|f| {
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
        "\nDecision: **{}** (per-seed GO rate {:.2}; paper: GO). Selected dynamics mix, mean over seeds: {}; ridge: {}. Residual improvement ratio (share of the one-step next-state mismatch removed by the action correction on validation probes): {}. Diverged episodes: {}.\n\nPaper: {}.\n",
        if summary.go { "GO" } else { "NO-GO" },
        summary.go_rate,
        fmt_opt(extra("mix")),
        extra("ridge").map_or("—".to_string(), |r| format!("{r:.0e}")),
        fmt_opt(extra("residual_improvement_ratio")),
        summary.diverged_episodes,
        paper.notes
    );
    let per_seed: Vec<String> = summary
        .extras_per_seed
        .get("mix")
        .map(|v| v.iter().map(|m| format!("{m:.2}")).collect())
        .unwrap_or_default();
    let _ = writeln!(out, "Selected mix per seed: {}.\n", per_seed.join(", "));
    out
}

/// The calibration half of a section: the frozen ShiftSpec and the single-factor table, with
/// a warning when the rule was not met on the calibration seeds.
pub(super) fn calibration_part(summary: &Summary, protocol: &Protocol) -> String {
    let common = &protocol.common;
    let mut out = String::new();
    let all = singles_over(summary, summary.n_seeds);
    // Without recorded calibration seeds the rule is read on the whole run.
    let calibration_seeds = match common.calibration_seeds.min(summary.n_seeds) {
        0 => summary.n_seeds,
        n => n,
    };
    let calibration = singles_over(summary, calibration_seeds);
    let calibrated = rule_met(&calibration);
    let rule = rules::calibration_rule_text();
    if !calibrated {
        let _ = writeln!(
            out,
            "**Calibration rule not met** (see the single-factor table): DESIGN §3 requires every single to be hurt (≤ {CALIBRATION_MAX_ZERO_SHOT:.2}) and restored by its own inverse (≥ {CALIBRATION_MIN_OWN_INVERSE:.2}) before a ShiftSpec is frozen. This ShiftSpec was frozen anyway and the held-out results are reported as measured, but they do not carry the paper's claim.\n"
        );
    }
    let _ = writeln!(
        out,
        "ShiftSpec (frozen from the single-factor table below):\n\n```toml\n{}```\n",
        shift_text(protocol)
    );
    let _ = writeln!(
        out,
        "### Single-factor table (the rule: {rule})\n\nMeans over seeds; the calibration seeds are the ones the ShiftSpec was chosen on, the whole run re-measures the singles after freezing.\n"
    );
    let _ = writeln!(
        out,
        "| single | zero shot, calibration seeds {first}–{last} | own inverse, calibration seeds | zero shot, all {n} seeds | own inverse, all seeds |\n|---|---|---|---|---|",
        first = common.first_seed,
        last = common.first_seed + calibration_seeds as u64 - 1,
        n = summary.n_seeds
    );
    if common.calibration_seeds == 0 {
        let _ = writeln!(
            out,
            "\nThe config records no calibration seeds (`calibration_seeds`), so the first columns are the whole run too.\n"
        );
    }
    for ((factor, cal_zero, cal_own), (_, all_zero, all_own)) in calibration.iter().zip(&all) {
        let _ = writeln!(
            out,
            "| {factor} | {} | {} | {} | {} |",
            mark(*cal_zero, true),
            mark(*cal_own, false),
            mark(*all_zero, true),
            mark(*all_own, false),
        );
    }
    if calibrated && !rule_met(&all) {
        let _ = writeln!(
            out,
            "\nThe rule held on the calibration seeds but not over the whole run (marked **bold**); the ShiftSpec was not changed after.",
        );
    }

    out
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
    out
}

/// The best non-compositional arm's mean success, and which arm.
pub(super) fn best_non_compositional(summary: &Summary) -> Option<(ArmKind, f64)> {
    crate::rules::NON_COMPOSITIONAL
        .iter()
        .filter_map(|a| summary.arms.get(a).map(|s| (*a, s.success_mean)))
        .fold(None, |best, (a, v)| match best {
            Some((_, b)) if b >= v => best,
            _ => Some((a, v)),
        })
}
