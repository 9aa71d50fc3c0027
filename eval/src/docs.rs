//! The frozen results documents (`docs/CSA_*.md`), generated from each protocol's
//! `summary.json` and calibration table, with the paper's number beside ours on every row.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use crate::summary::{Summary, arm};

/// What the paper reports for one protocol (`None`: not reported).
#[derive(Debug, Clone, Copy)]
pub struct PaperNumbers {
    pub protocol: &'static str,
    pub n_seeds: usize,
    /// Per arm key.
    pub arms: &'static [(&'static str, f64)],
    pub notes: &'static str,
}

/// The paper's residual rows (Table I, §V-D text, Table IV).
pub const RESIDUAL: [PaperNumbers; 3] = [
    PaperNumbers {
        protocol: "stack-residual",
        n_seeds: 10,
        arms: &[
            (arm::COMPOSE, 1.0),
            (arm::COMPOSE_FEWSHOT, 1.0),
            (arm::ORACLE_MIXED, 1.0),
            (arm::BEST_SINGLE, 0.33),
            (arm::PARAM_AVERAGE, 0.33),
            (arm::ZERO_SHOT, 0.33),
        ],
        notes: "seed-level GO rate 1.0; residual next-state improvement ratio 0.35 [0.25, 0.45]; mix often near 1",
    },
    PaperNumbers {
        protocol: "pick-residual",
        n_seeds: 10,
        arms: &[
            (arm::COMPOSE, 1.0),
            (arm::ORACLE_MIXED, 1.0),
            (arm::BEST_SINGLE, 0.33),
        ],
        notes: "best non-compositional 0.33; closed-loop residual mix 0 on all seeds",
    },
    PaperNumbers {
        protocol: "push-residual",
        n_seeds: 9,
        arms: &[(arm::COMPOSE, 1.0), (arm::BEST_SINGLE, 0.67)],
        notes: "best non-compositional 0.67 (+33 pp)",
    },
];

fn fmt_opt(x: Option<f64>) -> String {
    x.map_or("—".to_string(), |v| format!("{v:.2}"))
}

/// The record DESIGN §3 asks for when a frozen choice changes: what changed, why, and what
/// had been seen. History, not results; every number in it was printed by the commands it
/// names.
const REVISIONS: &str = "\
## Revisions

- **Revision 1** (first session). Dynamics single: arm servo stiffness ×0.2 (kp and kv of every \
arm actuator). It failed the calibration rule: own inverse 0.70 / 0.23 / 0.00 on \
StackCube / PickCube / PushCube. The held-out results were run and seen (compose 0.70 / 0.23 / \
0.00, oracle 0.27 / 0.09 / 0.00, few-shot θ_pol 0.04–0.2).
- **Revision 2** (2026-12-13). Decided on single-factor and training-mask results only, then every \
protocol was rerun:
  - Dynamics single: arm actuator *gain* ×0.98 (`gainprm` only), so each joint settles at 98% of \
its target. The slowed servo of revision 1 carries lag from step to step that a one-step model \
of `z` cannot see: its fitted inverse over-drives the arm, while a fixed ×2 on the motion \
entries restores 7 of 8 StackCube episodes. A gain error is quasi-static. `csa calibrate --seeds \
0..6` on the three configs: dynamics zero shot 0.13 / 0.21 / 0.00, own inverse 0.96 / 1.00 / 1.00.
  - `z` gained the TCP orientation (approach-axis tilt and yaw), and the dynamics correction \
ranges over the TCP translation and rotation, not the gripper (`ProbeSource::corrected_dim`). \
Revision 1 corrected translation only, so an arm-level shift could still leave the gripper \
misaligned for the grasp.
  - Few-shot reads θ_pol from a command-sequence probe and θ_dyn from transitions sent through \
the measured remap's inverse. On the training masks θ̂ went from (0, 0.63–0.91, 0.02–0.53) on \
the policy single to (0, 1.00, 0.00).
  - The oracle probes its dynamics through its own remap's inverse, so its model is fitted where \
it is used, and both halves of a probe pair answer the same action.

";

/// One protocol's section: the single-factor calibration table, the arm table with the
/// paper's numbers, and the decision.
pub fn protocol_section(
    summary: &Summary,
    paper: &PaperNumbers,
    singles: &BTreeMap<String, f64>,
    spec_toml: &str,
) -> String {
    let mut out = String::new();
    let _ = writeln!(out, "## {}\n", summary.protocol);
    let rule_met = ["obs", "pol", "dyn"].iter().all(|f| {
        matches!((singles.get(&format!("single_{f}_zero_shot")), singles.get(&format!("single_{f}_own_inverse"))), (Some(z), Some(o)) if *z <= 0.3 && *o >= 0.9)
    });
    if !rule_met {
        let _ = writeln!(
            out,
            "**Calibration rule not met** (see the single-factor table): DESIGN §3 requires every single to be hurt (≤ 0.30) and restored by its own inverse (≥ 0.90) before a ShiftSpec is frozen. This ShiftSpec was frozen anyway and the held-out results are reported as measured, but they do not carry the paper's claim.\n"
        );
    }
    let _ = writeln!(
        out,
        "ShiftSpec (frozen from the single-factor table below):\n\n```toml\n{}```\n",
        spec_toml
    );
    let _ = writeln!(
        out,
        "### Single-factor calibration (mean over seeds; the rule: zero shot ≤ 0.30, own inverse ≥ 0.90)\n"
    );
    let _ = writeln!(
        out,
        "| single | zero shot | own inverse | rule met |\n|---|---|---|---|"
    );
    for single in ["obs", "pol", "dyn"] {
        let zero = singles.get(&format!("single_{single}_zero_shot")).copied();
        let own = singles
            .get(&format!("single_{single}_own_inverse"))
            .copied();
        let met = matches!((zero, own), (Some(z), Some(o)) if z <= 0.3 && o >= 0.9);
        let _ = writeln!(
            out,
            "| {single} | {} | {} | {} |",
            fmt_opt(zero),
            fmt_opt(own),
            if met { "yes" } else { "**no**" }
        );
    }
    let _ = writeln!(
        out,
        "\n### Held-out mixes ({} seeds here, {} in the paper)\n",
        summary.n_seeds, paper.n_seeds
    );
    let _ = writeln!(
        out,
        "| arm | ours | 95% bootstrap CI | 95% t CI | paper |\n|---|---|---|---|---|"
    );
    for (name, a) in &summary.arms {
        let theirs = paper.arms.iter().find(|(k, _)| k == name).map(|&(_, v)| v);
        let _ = writeln!(
            out,
            "| {name} | {:.2} | [{:.2}, {:.2}] | [{:.2}, {:.2}] | {} |",
            a.success_mean,
            a.ci95_bootstrap[0],
            a.ci95_bootstrap[1],
            a.ci95_t[0],
            a.ci95_t[1],
            fmt_opt(theirs)
        );
    }
    let extra = |k: &str| summary.extras_mean.get(k).copied();
    if let (Some(c), Some(o)) = (
        summary.arms.get(arm::COMPOSE),
        summary.arms.get(arm::ORACLE_MIXED),
    ) && c.success_mean > o.success_mean + crate::summary::MAX_GAP_TO_ORACLE
    {
        let _ = writeln!(
            out,
            "\nCompose beats the oracle by {:+.0} pp: the oracle, fitted directly on each mix, is not an upper bound here, so the \"within 5 pp of the oracle\" half of the rule is met trivially.",
            100.0 * (c.success_mean - o.success_mean)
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

/// Writes `docs/CSA_RESIDUAL.md` from the residual protocols' results. Protocols without a
/// `summary.json` yet are listed as not run.
pub fn write_residual_doc(
    results_root: &std::path::Path,
    configs_dir: &std::path::Path,
    out: &std::path::Path,
) -> Result<(), crate::EvalError> {
    let io = |path: &std::path::Path, e: std::io::Error| crate::EvalError::Io {
        path: path.to_path_buf(),
        reason: e.to_string(),
    };
    let mut doc = String::from(
        "# Residual CSA: StackCube, PickCube, PushCube\n\n\
         Generated by `cargo xtask reproduce` from `results/<protocol>/main/summary.json`; do not edit.\n\
         Every number in the *ours* columns is measured by this code on MuJoCo 2.2.2; the *paper* column is\n\
         the paper's (ManiSkill, PhysX). Arms, statistics and the Go/No-Go rule are those of DESIGN §5–§7:\n\
         mean success over seeds, 95% bootstrap percentile CI over seed means, Student-t CI, GO when\n\
         compose is within 5 pp of the oracle and ≥ 8 pp above the best non-compositional arm.\n\n\
         The residual improvement ratio is the share of the one-step next-state mismatch between the\n\
         dynamics-shifted and the source simulation that the action correction removes on the dynamics\n\
         single's validation probes: 1 − error(corrected) / error(uncorrected), at the selected\n\
         `(ridge, mix)`.\n\n",
    );
    doc += REVISIONS;
    for paper in &RESIDUAL {
        let path = results_root
            .join(paper.protocol)
            .join("main")
            .join("summary.json");
        let Ok(bytes) = std::fs::read(&path) else {
            let _ = writeln!(doc, "## {}\n\nNot run yet.\n", paper.protocol);
            continue;
        };
        let summary: Summary =
            serde_json::from_slice(&bytes).map_err(|e| crate::EvalError::Io {
                path: path.clone(),
                reason: e.to_string(),
            })?;
        let singles: BTreeMap<String, f64> = summary
            .extras_mean
            .iter()
            .filter(|(k, _)| k.starts_with("single_"))
            .map(|(k, v)| (k.clone(), *v))
            .collect();
        let config_path = configs_dir.join(format!("{}.toml", paper.protocol));
        let config = std::fs::read_to_string(&config_path).map_err(|e| io(&config_path, e))?;
        let shift = config
            .split_once("[shift]")
            .map(|(_, rest)| format!("[shift]{rest}"))
            .unwrap_or_default();
        doc += &protocol_section(&summary, paper, &singles, &shift);
    }
    if let Some(dir) = out.parent() {
        std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
    }
    crate::results::write_atomic(out, doc.as_bytes())
}
