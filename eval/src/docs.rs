//! The frozen results documents (`docs/CSA_*.md`), generated from each protocol's
//! `summary.json` and calibration table, with the paper's number beside ours on every row.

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
- **Revision 3** (2026-12-13, after revision 2's held-out results were seen: compose 0.97 / 1.00 / \
0.89, oracle 0.88 / 0.93 / 0.73). The oracle's correction paired its shifted model, fitted on its \
own probes, with the source model of the singles, fitted on other probes, and its `(ridge, mix)` \
was selected with a third. It now uses the source model fitted on its own pairs, as the dynamics \
single does. Only the oracle's code changed; the other arms gave the same means as in \
revision 2, and the oracle rose to 0.97 / 1.00 / 0.89, which closed compose's lead over it. The \
ShiftSpec, seeds and settings are unchanged, and every protocol was rerun.

";

/// Why our numbers can differ from the paper's; read beside the tables below.
const DIFFERENCES: &str = "\
## Where ours differ from the paper, and why we think so

- **Non-compositional arms are lower** (the paper's best single is 0.33 on StackCube and \
PickCube and 0.67 on PushCube; its StackCube zero shot is 0.33 too). Our calibration rule makes every single hurt on its \
own (zero shot ≤ 0.30), so each held-out mix holds at least two factors that each break the \
solver, and no single inverse or average can fix both. The paper's non-compositional arms \
succeeding on one mix in three suggests that one of its factors hardly hurt by itself.
- **The selected dynamics mix is near 1 on every task** (the paper: near 1 on StackCube, 0 on \
PickCube). Our dynamics single is a gain error, which is quasi-static and close to affine in `z`, \
so the one-step residual model corrects it and the validation probes keep the correction.
- **The residual improvement ratio is higher** (the paper: 0.35 on StackCube), for the same reason: \
the one-step model explains most of this shift's next-state mismatch.
- Physics and controllers are ours on MuJoCo 2.2.2 (DESIGN §2–§3), not ManiSkill on PhysX, and the \
solver's step budgets are those the task files state, so success rates are not comparable to the \
second decimal.

";

/// One protocol's section: the single-factor calibration table, the arm table with the
/// paper's numbers, and the decision.
pub fn protocol_section(
    summary: &Summary,
    paper: &PaperNumbers,
    protocol: &crate::protocol::ProtocolConfig,
    spec_toml: &str,
) -> String {
    let mut out = String::new();
    let _ = writeln!(out, "## {}\n", summary.protocol);
    let all = singles_over(summary, summary.n_seeds);
    // Without recorded calibration seeds the rule is read on the whole run.
    let calibration_seeds = match protocol.calibration_seeds.min(summary.n_seeds) {
        0 => summary.n_seeds,
        n => n,
    };
    let calibration = singles_over(summary, calibration_seeds);
    let calibrated = rule_met(&calibration);
    if !calibrated {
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
        "### Single-factor table (the rule: zero shot ≤ 0.30, own inverse ≥ 0.90)\n\nMeans over seeds; the calibration seeds are the ones the ShiftSpec was chosen on, the whole run re-measures the singles after freezing.\n"
    );
    let _ = writeln!(
        out,
        "| single | zero shot, calibration seeds {first}–{last} | own inverse, calibration seeds | zero shot, all {n} seeds | own inverse, all seeds |\n|---|---|---|---|---|",
        first = protocol.first_seed,
        last = protocol.first_seed + calibration_seeds as u64 - 1,
        n = summary.n_seeds
    );
    if protocol.calibration_seeds == 0 {
        let _ = writeln!(
            out,
            "\nThe config records no calibration seeds (`calibration_seeds`), so the first columns are the whole run too.\n"
        );
    }
    for ((factor, (cal_zero, cal_own)), (_, (all_zero, all_own))) in calibration.iter().zip(&all) {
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

/// `(factor, (zero shot, own inverse))` means over the first `n` seeds, per single.
type SinglesTable = Vec<(&'static str, (Option<f64>, Option<f64>))>;

fn singles_over(summary: &Summary, n: usize) -> SinglesTable {
    let mean = |key: String| {
        summary
            .extras_per_seed
            .get(&key)
            .filter(|v| n > 0 && v.len() >= n)
            .map(|v| v[..n].iter().sum::<f64>() / n as f64)
    };
    ["obs", "pol", "dyn"]
        .into_iter()
        .map(|f| {
            (
                f,
                (
                    mean(format!("single_{f}_zero_shot")),
                    mean(format!("single_{f}_own_inverse")),
                ),
            )
        })
        .collect()
}

fn rule_met(table: &SinglesTable) -> bool {
    table
        .iter()
        .all(|(_, v)| matches!(v, (Some(z), Some(o)) if *z <= 0.3 && *o >= 0.9))
}

/// A single-factor mean, bold when it breaks the rule.
fn mark(value: Option<f64>, zero_shot: bool) -> String {
    match value {
        Some(v) if (zero_shot && v > 0.3) || (!zero_shot && v < 0.9) => format!("**{v:.2}**"),
        other => fmt_opt(other),
    }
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
    doc += DIFFERENCES;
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
        let config_path = configs_dir.join(format!("{}.toml", paper.protocol));
        let config = std::fs::read_to_string(&config_path).map_err(|e| io(&config_path, e))?;
        let protocol = crate::protocol::Protocol::from_toml(&config, &config_path)?.config;
        let shift = config
            .split_once("[shift]")
            .map(|(_, rest)| format!("[shift]{rest}"))
            .unwrap_or_default();
        doc += &protocol_section(&summary, paper, &protocol, &shift);
    }
    if let Some(dir) = out.parent() {
        std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
    }
    crate::results::write_atomic(out, doc.as_bytes())
}
