//! The frozen results documents (`docs/CSA_*.md`), one per template the kinds name (the BC
//! kinds share one; `docs/src/<DOCUMENT>.md`), in the order the template gives: its results
//! table, one section per protocol in the paper's order with the paper's number (from the
//! config's `[paper]` table) beside ours on every row, then its prose; the phase diagrams';
//! and the sim-to-sim gap on ManiSkill's own demonstrations (`sim_to_sim`).

mod sim_to_sim;
mod template;

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use csa_core::ArmKind;
pub use sim_to_sim::{REPLAY_DIR, TASKS as REPLAY_TASKS, report_path as replay_report_path};
pub use template::typed_numbers;
use template::{fill_measured, fill_parts};

use crate::EvalError;
use crate::protocol::{self, Protocol};
use crate::summary::Summary;

/// Writes one document per file named by a kind that has a config in `configs_dir` into `docs_dir`, and
/// returns their paths. Protocols without a `summary.json` yet are listed as not run.
pub fn write_docs(
    results_root: &Path,
    configs_dir: &Path,
    docs_dir: &Path,
) -> Result<Vec<PathBuf>, EvalError> {
    // Kinds may share a document (the BC kinds): protocols are grouped by the file, and the
    // first protocol's kind gives the template, its parts and the overview.
    let mut by_kind: BTreeMap<&'static str, Vec<Protocol>> = BTreeMap::new();
    for p in protocol::registry::load_all(configs_dir)? {
        by_kind.entry(p.kind().doc().file).or_default().push(p);
    }
    let mut written = Vec::new();
    for protocols in by_kind.values() {
        let kind = protocols[0].kind();
        let doc = kind.doc();
        let mut summaries = Vec::new();
        for p in protocols {
            let path = results_root.join(p.id()).join("main").join("summary.json");
            let summary: Option<Summary> = match std::fs::read(&path) {
                Ok(bytes) => Some(
                    serde_json::from_slice(&bytes)
                        .map_err(EvalError::encode(&path, "unreadable summary"))?,
                ),
                Err(_) => None,
            };
            summaries.push(summary);
        }
        let pairs: Vec<(&Protocol, Option<&Summary>)> = protocols
            .iter()
            .zip(summaries.iter().map(Option::as_ref))
            .collect();
        let overview = kind.doc_overview(results_root, &pairs)?;
        let glance = at_a_glance(kind.decision(), &pairs);
        let mut sections = String::new();
        for (p, summary) in pairs {
            let Some(summary) = summary else {
                let _ = writeln!(sections, "## {}\n\nNot run yet.\n", p.id());
                continue;
            };
            sections += &p.kind().doc_section(summary, p);
            sections += &calibration_section(results_root, p)?;
            sections += &sweeps_section(results_root, p)?;
        }
        let out = docs_dir.join(doc.file);
        let baselines = kind.decision().method().1;
        let mut parts = vec![("baselines", arm_list(baselines)), ("overview", overview)];
        parts.push(("at_a_glance", glance));
        parts.push(("protocols", sections));
        parts.extend(shared_parts());
        let text = fill_parts(doc.template, &parts, &out)?;
        let text = fill_measured(&text, results_root, configs_dir, &out)?;
        crate::results::write_atomic(&out, text.as_bytes())?;
        written.push(out);
    }
    let all: Vec<&Protocol> = by_kind.values().flatten().collect();
    if all.iter().any(|p| p.sweeps.iter().any(is_phase_diagram)) {
        let out = docs_dir.join(PHASE_DOC);
        let mut parts = vec![("diagrams", phase_diagrams(results_root, &all)?)];
        parts.extend(shared_parts());
        let text = fill_parts(PHASE_TEMPLATE, &parts, &out)?;
        let text = fill_measured(&text, results_root, configs_dir, &out)?;
        crate::results::write_atomic(&out, text.as_bytes())?;
        written.push(out);
    }
    let out = docs_dir.join(sim_to_sim::DOC);
    let mut parts = sim_to_sim::parts(results_root)?;
    parts.extend(shared_parts());
    let text = fill_parts(sim_to_sim::TEMPLATE, &parts, &out)?;
    let text = fill_measured(&text, results_root, configs_dir, &out)?;
    crate::results::write_atomic(&out, text.as_bytes())?;
    written.push(out);
    Ok(written)
}

/// The results a document opens with (`{{@at_a_glance}}`; a kind may show more instead, in
/// its `{{@overview}}`: Table IV, the PickCube ladder):
/// one row per protocol, the arm the decision rule judges on the held-out mixes with its 95%
/// bootstrap interval, the oracle, the best of the baselines it must beat, the paper's number for
/// the method and both decisions.
fn at_a_glance(
    rule: &dyn crate::rules::DecisionRule,
    protocols: &[(&Protocol, Option<&Summary>)],
) -> String {
    let (method, baselines) = rule.method();
    let mut out = format!(
        "## Results at a glance (held-out mixes, means over seeds)\n\n\
         | protocol | `{m}` (ours) [95% bootstrap] | oracle (ours) | best baseline (ours) | \
         `{m}` (paper) | decision (ours): paper's / on intervals |\n|---|---|---|---|---|---|\n",
        m = method.key(),
    );
    let fmt_opt = |x: Option<f64>| x.map_or("—".to_string(), |v| format!("{v:.2}"));
    for (p, summary) in protocols {
        let paper = fmt_opt(p.paper.arms.get(&method).copied());
        let Some(s) = summary else {
            let _ = writeln!(out, "| {} | not run | | | {paper} | |", p.id());
            continue;
        };
        let ours = s.arms.get(&method).map_or("—".into(), |a| {
            format!(
                "{:.2} [{:.2}, {:.2}]",
                a.success_mean, a.ci95_bootstrap[0], a.ci95_bootstrap[1]
            )
        });
        let oracle = fmt_opt(s.arms.get(&ArmKind::OracleMixed).map(|a| a.success_mean));
        let best = s
            .best_of(baselines)
            .map_or("—".into(), |(arm, v)| format!("{v:.2} (`{}`)", arm.key()));
        let _ = writeln!(
            out,
            "| {} | {ours} | {oracle} | {best} | {paper} | {} |",
            p.id(),
            s.decisions_cell(),
        );
    }
    out.push('\n');
    out
}

/// The parts every template may place, beside a kind's own: how the numbers were measured,
/// and the decision rule's thresholds.
fn shared_parts() -> Vec<(&'static str, String)> {
    vec![
        ("evaluation", EVALUATION.to_string()),
        (
            "max_gap_pp",
            format!("{:.0}", 100.0 * crate::rules::MAX_GAP_TO_ORACLE),
        ),
        (
            "min_gain_pp",
            format!(
                "{:.0}",
                100.0 * crate::rules::MIN_GAIN_OVER_NON_COMPOSITIONAL
            ),
        ),
        (
            "max_commutative",
            crate::rules::MAX_COMMUTATIVE_DISTANCE.to_string(),
        ),
        ("max_gap", format!("{:.2}", crate::rules::MAX_GAP_TO_ORACLE)),
        (
            "min_gain",
            format!("{:.2}", crate::rules::MIN_GAIN_OVER_NON_COMPOSITIONAL),
        ),
        (
            "non_compositional",
            arm_list(&crate::rules::NON_COMPOSITIONAL),
        ),
        (
            "max_zero_shot",
            format!("{:.2}", crate::rules::CALIBRATION_MAX_ZERO_SHOT),
        ),
        (
            "min_own_inverse",
            format!("{:.2}", crate::rules::CALIBRATION_MIN_OWN_INVERSE),
        ),
    ]
}

/// Arms as a document lists them: `zero_shot`, `best_single`, ...
fn arm_list(arms: &[ArmKind]) -> String {
    arms.iter()
        .map(|a| format!("`{}`", a.key()))
        .collect::<Vec<_>>()
        .join(", ")
}

/// How every document's numbers were measured: seeds, intervals, the two decisions.
const EVALUATION: &str = include_str!("../../../docs/src/evaluation.md");

/// The protocol's calibration record, or how to make it.
fn calibration_section(results_root: &Path, p: &Protocol) -> Result<String, EvalError> {
    Ok(
        match crate::calibration::CalibrationRecord::read(results_root, p.id())? {
            Some(record) => record.markdown(),
            None => format!(
                "### Calibration record\n\nNot recorded yet: `csa calibrate --config {} --record`.\n\n",
                p.path.display()
            ),
        },
    )
}

/// The phase diagrams' document, and its template.
const PHASE_DOC: &str = "CSA_PHASE_DIAGRAM.md";
const PHASE_TEMPLATE: &str = include_str!("../../../docs/src/CSA_PHASE_DIAGRAM.md");

/// A declared sweep of the held-out arms over two fields: a phase diagram, reported in
/// [`PHASE_DOC`] rather than among the kind's robustness sweeps.
fn is_phase_diagram(planned: &protocol::PlannedSweep) -> bool {
    !planned.singles && planned.axes.iter().filter(|a| a.values.len() > 1).count() == 2
}

/// The phase diagrams, one section each (`{{@diagrams}}` in [`PHASE_TEMPLATE`]).
fn phase_diagrams(results_root: &Path, protocols: &[&Protocol]) -> Result<String, EvalError> {
    use crate::phase::PhaseDiagram;
    use crate::sweep::SweepSummary;
    let mut out = String::new();
    for p in protocols {
        for planned in p.sweeps.iter().filter(|s| is_phase_diagram(s)) {
            let dir = results_root
                .join(p.id())
                .join(format!("sweep-{}", planned.name));
            let varying: Vec<&str> = planned
                .axes
                .iter()
                .filter(|a| a.values.len() > 1)
                .map(|a| a.field.as_str())
                .collect();
            let _ = writeln!(
                out,
                "## {}: `{}` × `{}` (sweep `{}`, seeds {}..{})\n",
                p.id(),
                varying[0],
                varying[1],
                planned.name,
                planned.seeds.start,
                planned.seeds.end
            );
            let path = dir.join("sweep.json");
            let Ok(bytes) = std::fs::read(&path) else {
                let _ = writeln!(out, "Not run yet.\n");
                continue;
            };
            let summary: SweepSummary = serde_json::from_slice(&bytes)
                .map_err(EvalError::encode(&path, "unreadable sweep summary"))?;
            let Some(d) = PhaseDiagram::read(
                &dir,
                &summary,
                p.kind().decision(),
                p.common.bootstrap_resamples,
                planned.seeds.start,
            )?
            else {
                let _ = writeln!(out, "Not a two-field arms sweep.\n");
                continue;
            };
            if !planned.notes.is_empty() {
                let _ = writeln!(out, "{}\n", planned.notes.trim());
            }
            let (go, no, undecided) = d.counts();
            let _ = writeln!(
                out,
                "**GO at {go} of {n} cells, NO-GO at {no}, undecided at {undecided}.** Rows: \
                 `{}`; columns: `{}`.\n\n\
                 ### gain: {m} − best baseline, with the mark\n\n{}\n\
                 ### gap: {m} − oracle\n\n{}\n\
                 ### The arms behind them: {m} / oracle / best baseline (which)\n",
                d.fields[0],
                d.fields[1],
                d.interval_grid(|c| &c.gain, true),
                d.interval_grid(|c| &c.gap, false),
                n = d.cells.len(),
                m = d.method.key(),
            );
            out += &d.grid_markdown(|c| {
                format!(
                    "{:.2} / {:.2} / {:.2} ({})",
                    c.method,
                    c.oracle,
                    c.best_baseline_mean,
                    c.best_baseline.key()
                )
            });
            if let Some(grid) = d.cost_grid() {
                let _ = write!(
                    out,
                    "\n### cost: {m} − the worst single of each mix\n\nPer seed, {m} on each \
                     held-out mix less the lowest own inverse among that mix's singles (each \
                     single alone under its own operator, in the same cell), averaged over the \
                     mixes: below zero is what composing costs beyond the hardest single, the \
                     interaction; zero where the mix is only as hard as its hardest factor.\n\n{grid}",
                    m = d.method.key(),
                );
            }
            let _ = writeln!(
                out,
                "\n![{}](../results/{}/sweep-{}/phase.png)\n",
                planned.name,
                p.id(),
                planned.name
            );
        }
    }
    Ok(out)
}

/// The single a swept field belongs to: `dynamics.*` → `dyn`, and so on.
fn single_of(field: &str) -> Option<&'static str> {
    match field.split('.').next()? {
        "observation" => Some("obs"),
        "policy" => Some("pol"),
        "dynamics" => Some("dyn"),
        _ => None,
    }
}

/// One protocol's declared sweeps (`[[sweeps]]`), from their `sweep.json`: the table of the
/// swept singles (or arms), the band of values where the calibration rule holds, and the
/// figure.
fn sweeps_section(results_root: &Path, protocol: &Protocol) -> Result<String, EvalError> {
    use crate::rules::SingleScores;
    use crate::sweep::SweepSummary;
    let mut out = String::new();
    if protocol.sweeps.is_empty() {
        return Ok(out);
    }
    let _ = writeln!(
        out,
        "### Robustness sweeps\n\nEach row deploys the ShiftSpec above with the swept fields set to the row's values (`csa sweep --planned`, declared in the config's `[[sweeps]]`); means over the sweep's seeds, every episode of a single on its own deployment. ✓: the calibration rule holds ({}).\n",
        crate::rules::calibration_rule_text()
    );
    for planned in &protocol.sweeps {
        if is_phase_diagram(planned) {
            let _ = writeln!(
                out,
                "#### `{}`\n\nA phase diagram of the held-out arms: in [{PHASE_DOC}]({PHASE_DOC}).\n",
                planned.name
            );
            continue;
        }
        let dir = results_root
            .join(protocol.id())
            .join(format!("sweep-{}", planned.name));
        let path = dir.join("sweep.json");
        let Ok(bytes) = std::fs::read(&path) else {
            let _ = writeln!(out, "#### `{}`\n\nNot run yet.\n", planned.name);
            continue;
        };
        let summary: SweepSummary = serde_json::from_slice(&bytes)
            .map_err(EvalError::encode(&path, "unreadable sweep summary"))?;
        let varying: Vec<&crate::sweep::Axis> =
            planned.axes.iter().filter(|a| a.values.len() > 1).collect();
        let fixed: Vec<String> = planned
            .axes
            .iter()
            .filter(|a| a.values.len() == 1)
            .map(|a| format!("`{} = {}`", a.field, a.values[0]))
            .collect();
        let _ = writeln!(
            out,
            "#### `{}` ({} seeds: {}..{}{})\n",
            planned.name,
            summary.seeds.len(),
            planned.seeds.start,
            planned.seeds.end,
            if fixed.is_empty() {
                String::new()
            } else {
                format!("; fixed {}", fixed.join(", "))
            }
        );
        let mut header: Vec<String> = varying.iter().map(|a| format!("`{}`", a.field)).collect();
        let singles: Vec<&str> = {
            let mut v: Vec<&str> = varying.iter().filter_map(|a| single_of(&a.field)).collect();
            v.dedup();
            v
        };
        let mut band = Vec::new();
        if planned.singles {
            for s in &singles {
                header.push(format!("{s} zero shot"));
                header.push(format!("{s} own inverse"));
                header.push("rule".into());
            }
        } else if let Some(arms) = summary.cells.first().and_then(|c| c.arms.as_ref()) {
            header.extend(arms.keys().map(|a| a.key().to_string()));
        }
        let _ = writeln!(out, "| {} |", header.join(" | "));
        let _ = writeln!(out, "|{}", " --- |".repeat(header.len()));
        for cell in &summary.cells {
            let mut row: Vec<String> = varying
                .iter()
                .map(|a| format!("{}", cell.set[&a.field]))
                .collect();
            if let Some(table) = &cell.singles {
                let mut all_met = true;
                for s in &singles {
                    let Some(c) = table.get(*s) else { continue };
                    let met = SingleScores {
                        zero_shot: c.zero_shot,
                        own_inverse: c.own_inverse,
                    }
                    .meets_rule();
                    all_met &= met;
                    row.push(format!("{:.2}", c.zero_shot));
                    row.push(format!("{:.2}", c.own_inverse));
                    row.push(if met { "✓" } else { "" }.into());
                }
                if all_met && varying.len() == 1 {
                    band.push(cell.set[&varying[0].field]);
                }
            } else if let Some(arms) = &cell.arms {
                for a in arms.values() {
                    row.push(format!(
                        "{:.2} [{:.2}, {:.2}]",
                        a.success_mean, a.ci95_bootstrap[0], a.ci95_bootstrap[1]
                    ));
                }
            }
            let _ = writeln!(out, "| {} |", row.join(" | "));
        }
        if planned.singles && varying.len() == 1 {
            let field = &varying[0].field;
            match (band.first(), band.last()) {
                (Some(lo), Some(hi)) => {
                    let _ = writeln!(
                        out,
                        "\nThe rule holds at {} of {} values of `{field}`: {} (from {lo} to {hi}).",
                        band.len(),
                        summary.cells.len(),
                        band.iter()
                            .map(|v| v.to_string())
                            .collect::<Vec<_>>()
                            .join(", ")
                    );
                }
                _ => {
                    let _ = writeln!(out, "\nThe rule holds at no value of `{field}`.");
                }
            }
        }
        let _ = writeln!(
            out,
            "\n![{}](../results/{}/sweep-{}/sweep.png)\n",
            planned.name,
            protocol.id(),
            planned.name
        );
    }
    Ok(out)
}
