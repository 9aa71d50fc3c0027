//! The main-track document (`docs/CSA_MAINTRACK_UPGRADE.md`) the BC kinds and the peg kind
//! report in: its file, its preamble, and Table IV's rows across their protocols.

use std::fmt::Write as _;

use csa_core::ArmKind;

use super::Protocol;
use super::doc_parts::best_non_compositional;
use super::extras::SOURCE_SUCCESS;
use crate::summary::Summary;

/// Table IV's rows, ours beside the paper's: compose and the best non-compositional arm on
/// the held-out mixes, the oracle, and the policy's own source success.
pub(super) fn overview(protocols: &[(&Protocol, Option<&Summary>)]) -> String {
    let mut out = String::from(
        "## Table IV, ours beside the paper (held-out mixes, means over seeds)\n\n\
         | protocol | compose (ours) | best non-comp (ours) | Δ | oracle (ours) | \
         target-mix finetune (ours, not deployable) | policy source success | paper compose | \
         paper best non-comp | decision (ours): paper's / on intervals |\n|---|---|---|---|---|---|---|---|---|---|\n",
    );
    let fmt = |v: Option<f64>| v.map_or("—".to_string(), |v| format!("{v:.2}"));
    for (p, summary) in protocols {
        let paper_best = crate::rules::NON_COMPOSITIONAL
            .iter()
            .filter_map(|a| p.paper.arms.get(a).copied())
            .fold(None, |m: Option<f64>, v| Some(m.map_or(v, |m| m.max(v))));
        let paper_compose = fmt(p.paper.arms.get(&ArmKind::Compose).copied());
        let Some(s) = summary else {
            let _ = writeln!(
                out,
                "| {} | not run | | | | | | {paper_compose} | {} | |",
                p.id(),
                fmt(paper_best)
            );
            continue;
        };
        let mean = |arm: ArmKind| s.arms.get(&arm).map(|a| a.success_mean);
        let compose = s.arms.get(&ArmKind::Compose);
        let best = best_non_compositional(s);
        let _ = writeln!(
            out,
            "| {} | {} | {} | {} | {} | {} | {} | {paper_compose} | {} | {} |",
            p.id(),
            compose.map_or("—".into(), |a| format!(
                "{:.2} [{:.2}, {:.2}]",
                a.success_mean, a.ci95_bootstrap[0], a.ci95_bootstrap[1]
            )),
            best.map_or("—".into(), |(arm, v)| format!("{v:.2} ({arm})")),
            match (compose, best) {
                (Some(c), Some((_, b))) => format!("{:+.0} pp", 100.0 * (c.success_mean - b)),
                _ => "—".into(),
            },
            fmt(mean(ArmKind::OracleMixed)),
            fmt(mean(ArmKind::BcTargetFinetune)),
            fmt(s.extras_mean.get(SOURCE_SUCCESS).copied()),
            fmt(paper_best),
            s.decisions_cell(),
        );
    }
    out.push('\n');
    out
}

/// The document the BC kinds (and the other main-track upgrades) report in.
pub(super) const MAINTRACK_DOC: &str = "CSA_MAINTRACK_UPGRADE.md";

/// The document's template.
pub(super) const TEMPLATE: &str = include_str!("../../../docs/src/CSA_MAINTRACK_UPGRADE.md");
