//! The sim-to-sim document (`docs/SIM_TO_SIM.md`): ManiSkill's own demonstrations replayed
//! here, from the replay reports `cargo xtask reproduce` writes into
//! `results/maniskill-replay/<task>.json` (`csa replay --maniskill FILE --out ...`). Its tables
//! are parts of `docs/src/SIM_TO_SIM.md`; its prose reads numbers with `{{maniskill/TASK:PATH}}`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use tasks::maniskill::{EpisodeReplay, ReplayReport};

use crate::EvalError;

/// The document, and its template.
pub(super) const DOC: &str = "SIM_TO_SIM.md";
pub(super) const TEMPLATE: &str = include_str!("../../../docs/src/SIM_TO_SIM.md");

/// The folder of the replay reports, under the results root.
pub const REPLAY_DIR: &str = "maniskill-replay";

/// The reference tasks, in ManiSkill's order of its demonstrations' README.
pub const TASKS: [&str; 4] = [
    "PickCube-v1",
    "StackCube-v1",
    "PushCube-v1",
    "PegInsertionSide-v1",
];

/// The replay report of `task` under `results_root`.
pub fn report_path(results_root: &Path, task: &str) -> PathBuf {
    results_root.join(REPLAY_DIR).join(format!("{task}.json"))
}

/// The reports there are, in [`TASKS`]' order (a task not replayed yet is left out).
fn reports(results_root: &Path) -> Result<Vec<ReplayReport>, EvalError> {
    let mut out = Vec::new();
    for task in TASKS {
        let path = report_path(results_root, task);
        let Ok(bytes) = std::fs::read(&path) else {
            continue;
        };
        out.push(
            serde_json::from_slice(&bytes)
                .map_err(EvalError::encode(&path, "unreadable replay report"))?,
        );
    }
    Ok(out)
}

/// The template's parts: `tcp_method`, `replay_table`, `rewards_table`, `episodes` and `not_set`, or a
/// line saying how to make them when no report is there yet.
pub(super) fn parts(results_root: &Path) -> Result<Vec<(&'static str, String)>, EvalError> {
    let reports = reports(results_root)?;
    if reports.is_empty() {
        let missing = format!(
            "Not run yet: `cargo xtask reproduce` writes `{}/<task>.json`.\n\n",
            REPLAY_DIR
        );
        return Ok([
            "tcp_method",
            "replay_table",
            "rewards_table",
            "episodes",
            "not_set",
        ]
        .map(|name| (name, missing.clone()))
        .into());
    }
    Ok(vec![
        ("tcp_method", reports[0].tcp_method.to_string()),
        ("replay_table", replay_table(&reports)),
        ("rewards_table", rewards_table(&reports)),
        ("episodes", episodes_table(&reports)),
        ("not_set", not_set(&reports)),
    ])
}

fn count(episodes: &[EpisodeReplay], f: impl Fn(&EpisodeReplay) -> bool) -> usize {
    episodes.iter().filter(|e| f(e)).count()
}

fn max_of(values: impl Iterator<Item = f64>) -> f64 {
    values.fold(0.0, f64::max)
}

fn mean_of(values: impl Iterator<Item = f64>) -> f64 {
    crate::stats::mean(&values.collect::<Vec<_>>())
}

/// Per task: outcomes there and here, and how far our states end up from the recorded ones.
fn replay_table(reports: &[ReplayReport]) -> String {
    let mut out = String::from(
        "| task | episodes | succeeded there | succeeded here | same outcome | success step, here − there \
         (both succeeded; min to max) | TCP mean / max (mm) | objects mean / max (mm) | arm joints max (rad) \
         | our FK vs ManiSkill's TCP (max mm) |\n|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in reports {
        let e = &r.episodes;
        let shifts: Vec<i64> = e
            .iter()
            .filter_map(|e| Some(e.success_step_here? as i64 - e.success_step_there? as i64))
            .collect();
        let shift = match (shifts.iter().min(), shifts.iter().max()) {
            (Some(lo), Some(hi)) if lo == hi => format!("{lo:+}"),
            (Some(lo), Some(hi)) => format!("{lo:+} to {hi:+}"),
            _ => "—".into(),
        };
        let objects = || {
            e.iter()
                .flat_map(|e| e.objects.iter().map(|o| &o.divergence))
        };
        let fk = e
            .iter()
            .filter_map(|e| e.fk_check_max_mm)
            .fold(None, |m: Option<f64>, v| Some(m.map_or(v, |m| m.max(v))));
        let _ = writeln!(
            out,
            "| {} | {} | {} | {} | {} of {} | {shift} | {:.1} / {:.1} | {:.1} / {:.1} | {:.3} | {} |",
            r.task,
            e.len(),
            count(e, |e| e.success_there),
            count(e, |e| e.success_here),
            count(e, |e| e.success_here == e.success_there),
            e.len(),
            mean_of(e.iter().map(|e| e.tcp.mean_mm)),
            max_of(e.iter().map(|e| e.tcp.max_mm)),
            mean_of(objects().map(|d| d.mean_mm)),
            max_of(objects().map(|d| d.max_mm)),
            max_of(e.iter().map(|e| e.joints_max_rad)),
            fk.map_or("—".into(), |v| format!("{v:.2}")),
        );
    }
    out.push('\n');
    out
}

/// Per task: our ManiSkill reward on the recorded states against the recorded rewards.
fn rewards_table(reports: &[ReplayReport]) -> String {
    let mut out = String::from(
        "| task | reward mode | steps | max \\|ours − recorded\\| | mean | steps off by the grasp flag alone \
         | max on the other steps | recorded `is_grasped` rows our grasp test disagrees with \
         |\n|---|---|---|---|---|---|---|---|\n",
    );
    for r in reports {
        let e = &r.episodes;
        let steps: usize = e.iter().map(|e| e.steps).sum();
        let mode = e
            .first()
            .map(|e| serde_json::to_value(e.rewards.mode).unwrap_or_default())
            .and_then(|v| v.as_str().map(str::to_string))
            .unwrap_or_default();
        let mean = e
            .iter()
            .map(|e| e.rewards.mean_abs_error * e.steps as f64)
            .sum::<f64>()
            / steps.max(1) as f64;
        let grasp: Option<usize> = e.iter().map(|e| e.grasp_flag_mismatches).sum();
        let _ = writeln!(
            out,
            "| {} | `{mode}` | {steps} | {:.1e} | {:.1e} | {} | {:.1e} | {} |",
            r.task,
            max_of(e.iter().map(|e| e.rewards.max_abs_error)),
            mean,
            e.iter().map(|e| e.rewards.grasp_flag_steps).sum::<usize>(),
            max_of(e.iter().map(|e| e.rewards.max_abs_error_other_steps)),
            grasp.map_or("— (not observed)".into(), |g| format!("{g} of {steps}")),
        );
    }
    out.push('\n');
    out
}

/// Every episode, one row.
fn episodes_table(reports: &[ReplayReport]) -> String {
    let step = |s: Option<usize>| s.map_or("never".to_string(), |v| format!("step {v}"));
    let mut out = String::from(
        "| task | episode | seed | steps | success there | success here | ManiSkill's test on our states \
         | TCP mean / max (mm, at step) | objects max (mm) |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in reports {
        for e in &r.episodes {
            let _ = writeln!(
                out,
                "| {} | {} | {} | {} | {} | {} | {} | {:.1} / {:.1} ({}) | {:.1} |",
                r.task,
                e.episode,
                e.seed.map_or("—".into(), |s| s.to_string()),
                e.steps,
                step(e.success_step_there),
                step(e.success_step_here),
                step(e.maniskill_success_step_here),
                e.tcp.mean_mm,
                e.tcp.max_mm,
                e.tcp.max_step,
                max_of(e.objects.iter().map(|o| o.divergence.max_mm)),
            );
        }
    }
    out.push('\n');
    out
}

/// The recorded fields with no counterpart here, per task.
fn not_set(reports: &[ReplayReport]) -> String {
    let mut out = String::new();
    for r in reports {
        let _ = writeln!(out, "- **{}**", r.task);
        for u in &r.unmapped {
            let _ = writeln!(out, "  - `{}`: {}", u.field, u.why);
        }
    }
    out.push('\n');
    out
}
