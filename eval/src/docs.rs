//! The frozen results documents (`docs/CSA_*.md`), generated from each protocol's
//! `summary.json`: one document per file the kinds name (the BC kinds share one), its
//! preamble, then one section per protocol in the paper's order, with the paper's number (from the config's `[paper]`
//! table) beside ours on every row.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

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
    // first protocol's kind writes the preamble and the overview.
    let mut by_kind: BTreeMap<&'static str, Vec<Protocol>> = BTreeMap::new();
    for p in protocol::registry::load_all(configs_dir)? {
        by_kind.entry(p.kind().doc().file).or_default().push(p);
    }
    let mut written = Vec::new();
    for protocols in by_kind.values() {
        let kind = protocols[0].kind();
        let doc = kind.doc();
        let mut text = doc.preamble;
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
        text += &kind.doc_overview(results_root, &pairs)?;
        text += EVALUATION;
        for (p, summary) in pairs {
            let Some(summary) = summary else {
                let _ = writeln!(text, "## {}\n\nNot run yet.\n", p.id());
                continue;
            };
            text += &p.kind().doc_section(summary, p);
            text += &calibration_section(results_root, p)?;
            text += &sweeps_section(results_root, p)?;
        }
        let out = docs_dir.join(doc.file);
        let text = fill_measured(&text, results_root, &out)?;
        crate::results::write_atomic(&out, text.as_bytes())?;
        written.push(out);
    }
    let all: Vec<&Protocol> = by_kind.values().flatten().collect();
    if all.iter().any(|p| p.sweeps.iter().any(is_phase_diagram)) {
        let out = docs_dir.join(PHASE_DOC);
        let text = fill_measured(&phase_doc(results_root, &all)?, results_root, &out)?;
        crate::results::write_atomic(&out, text.as_bytes())?;
        written.push(out);
    }
    Ok(written)
}

/// The prose's measured numbers filled in from the results: each `{{PROTOCOL:PATH}}` (or
/// `{{PROTOCOL:PATH:DIGITS}}`, default 2 decimals) in a document's text becomes the number at
/// the dotted `PATH` of `results/PROTOCOL/main/summary.json` (object keys, or an array's
/// index: `arms.compose.ci95_bootstrap.0`), so a rerun that moves a number moves the prose
/// with it. A placeholder that names no number is an error naming the document and itself.
fn fill_measured(text: &str, results_root: &Path, doc: &Path) -> Result<String, EvalError> {
    let mut summaries = BTreeMap::new();
    let mut out = String::with_capacity(text.len());
    let mut rest = text;
    while let Some(start) = rest.find("{{") {
        out.push_str(&rest[..start]);
        let after = &rest[start + 2..];
        let fail = |placeholder: &str, reason: String| EvalError::MeasuredNumber {
            doc: doc.to_path_buf(),
            placeholder: placeholder.to_string(),
            reason,
        };
        let end = after
            .find("}}")
            .ok_or_else(|| fail(&after[..after.len().min(40)], "no closing `}}`".into()))?;
        let placeholder = &after[..end];
        let number = measured_number(placeholder, results_root, &mut summaries)
            .map_err(|reason| fail(placeholder, reason))?;
        out.push_str(&number);
        rest = &after[end + 2..];
    }
    out.push_str(rest);
    Ok(out)
}

/// One placeholder's number, formatted; `summaries` keeps each file read once.
fn measured_number(
    placeholder: &str,
    results_root: &Path,
    summaries: &mut BTreeMap<String, serde_json::Value>,
) -> Result<String, String> {
    let parts: Vec<&str> = placeholder.split(':').collect();
    let (id, path, format) = match parts[..] {
        [id, path] => (id, path, "2"),
        [id, path, format] => (id, path, format),
        _ => return Err("expected PROTOCOL:PATH or PROTOCOL:PATH:DIGITS".into()),
    };
    // `+2`: two decimals and a sign either way (a difference).
    let (signed, digits) = match format.strip_prefix('+') {
        Some(digits) => (true, digits),
        None => (false, format),
    };
    let digits = digits
        .parse::<usize>()
        .map_err(|_| format!("{format:?} is not a count of decimals (`2`, or `+2` for a sign)"))?;
    let file = results_root.join(id).join("main").join("summary.json");
    if !summaries.contains_key(id) {
        let bytes = std::fs::read(&file).map_err(|e| format!("{}: {e}", file.display()))?;
        let value = serde_json::from_slice(&bytes)
            .map_err(|e| format!("{}: unreadable: {e}", file.display()))?;
        summaries.insert(id.to_string(), value);
    }
    let mut value = &summaries[id];
    for key in path.split('.') {
        value = match value {
            serde_json::Value::Object(map) => map.get(key),
            serde_json::Value::Array(items) => key.parse::<usize>().ok().and_then(|i| items.get(i)),
            _ => None,
        }
        .ok_or_else(|| format!("{} has no `{path}` (at `{key}`)", file.display()))?;
    }
    let number = value
        .as_f64()
        .ok_or_else(|| format!("`{path}` of {} is not a number", file.display()))?;
    Ok(if signed {
        format!("{number:+.digits$}")
    } else {
        format!("{number:.digits$}")
    })
}

/// How every document's numbers were measured: seeds, intervals, the two decisions.
const EVALUATION: &str = include_str!("../../docs/src/evaluation.md");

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

/// The phase diagrams' document.
const PHASE_DOC: &str = "CSA_PHASE_DIAGRAM.md";

/// A declared sweep of the held-out arms over two fields: a phase diagram, reported in
/// [`PHASE_DOC`] rather than among the kind's robustness sweeps.
fn is_phase_diagram(planned: &protocol::PlannedSweep) -> bool {
    !planned.singles && planned.axes.iter().filter(|a| a.values.len() > 1).count() == 2
}

fn phase_doc(results_root: &Path, protocols: &[&Protocol]) -> Result<String, EvalError> {
    use crate::phase::PhaseDiagram;
    use crate::sweep::SweepSummary;
    let mut out = format!(
        "# The compositionality phase diagram\n\n\
         Generated by `csa docs` from the sweeps' results; do not edit by hand. Each diagram is a \
         sweep a config declares (`[[sweeps]]` without `singles`, two fields varying): every \
         cell deploys the protocol's ShiftSpec with the two fields set to the cell's values and \
         runs the protocol's held-out arms on every held-out mix (`csa sweep --config FILE \
         --planned`, or on a cluster with `--backend slurm --wait`). Nothing here feeds back into \
         any ShiftSpec: the diagrams map where composition holds, they calibrate nothing.\n\n\
         Per cell, two paired differences over seeds, each with its 95% bootstrap interval \
         (resampled over seeds), of the arm the protocol kind's decision rule judges (the \
         *method*: `compose` for the residual kind, `ordered_compose` for the delay kind):\n\n\
         - **gain** = method − the best of its baselines in that cell (for the residual and \
         delay kinds the highest mean of {non});\n\
         - **gap** = method − oracle.\n\n\
         The marks read DESIGN §7's decision against the intervals: **GO** when the whole \
         interval of the gain is at least {gain:.2} and the whole interval of the gap at least \
         −{gap:.2}; **NO-GO** when either interval lies wholly below its threshold; \
         **undecided** otherwise.\n\n",
        non = crate::rules::NON_COMPOSITIONAL
            .iter()
            .map(|a| format!("`{}`", a.key()))
            .collect::<Vec<_>>()
            .join(", "),
        gain = crate::rules::MIN_GAIN_OVER_NON_COMPOSITIONAL,
        gap = crate::rules::MAX_GAP_TO_ORACLE,
    );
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A placeholder becomes the summary's number at its path, with the decimals asked; one
    /// that names no file, key or number fails, naming the document and the placeholder.
    #[test]
    fn measured_numbers_come_from_the_summary_and_a_bad_one_is_named() {
        let root = std::env::temp_dir().join(format!("csa-measured-{}", std::process::id()));
        let dir = root.join("p/main");
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(
            dir.join("summary.json"),
            r#"{"arms": {"compose": {"success_mean": 0.9444444, "ci95": [0.83, 1.0]}}, "name": "x"}"#,
        )
        .unwrap();
        let doc = Path::new("docs/CSA_TEST.md");
        let filled = fill_measured(
            "compose {{p:arms.compose.success_mean}} [{{p:arms.compose.ci95.0:+2}}, {{p:arms.compose.ci95.1:1}}] (1 of 3)",
            &root,
            doc,
        )
        .unwrap();
        assert_eq!(filled, "compose 0.94 [+0.83, 1.0] (1 of 3)");
        for (bad, says) in [
            (
                "{{p:arms.oracle.success_mean}}",
                "has no `arms.oracle.success_mean` (at `oracle`)",
            ),
            ("{{p:name}}", "is not a number"),
            ("{{q:arms}}", "summary.json"),
            (
                "{{p:arms.compose.success_mean:x}}",
                "not a count of decimals",
            ),
            ("{{p}}", "expected PROTOCOL:PATH"),
            ("{{p:arms", "no closing"),
        ] {
            let err = fill_measured(bad, &root, doc).unwrap_err().to_string();
            assert!(
                err.starts_with("docs/CSA_TEST.md: measured number {{"),
                "{err}"
            );
            assert!(err.contains(says), "{bad}: {err}");
        }
        std::fs::remove_dir_all(&root).unwrap();
    }
}
