//! The frozen results documents (`docs/CSA_*.md`), generated from each protocol's
//! `summary.json`: one document per protocol kind, its preamble, then one section per
//! protocol in the paper's order, with the paper's number (from the config's `[paper]`
//! table) beside ours on every row.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::EvalError;
use crate::protocol::{self, Protocol};
use crate::summary::Summary;

/// Writes one document per kind that has a config in `configs_dir` into `docs_dir`, and
/// returns their paths. Protocols without a `summary.json` yet are listed as not run.
pub fn write_docs(
    results_root: &Path,
    configs_dir: &Path,
    docs_dir: &Path,
) -> Result<Vec<PathBuf>, EvalError> {
    let mut by_kind: BTreeMap<&'static str, Vec<Protocol>> = BTreeMap::new();
    for p in protocol::load_all(configs_dir)? {
        by_kind.entry(p.kind().name()).or_default().push(p);
    }
    let mut written = Vec::new();
    for protocols in by_kind.values() {
        let kind = protocols[0].kind();
        let doc = kind.doc();
        let mut text = doc.preamble;
        for p in protocols {
            let path = results_root.join(p.id()).join("main").join("summary.json");
            let Ok(bytes) = std::fs::read(&path) else {
                let _ = writeln!(text, "## {}\n\nNot run yet.\n", p.id());
                continue;
            };
            let summary: Summary = serde_json::from_slice(&bytes)
                .map_err(EvalError::encode(&path, "unreadable summary"))?;
            text += &kind.doc_section(&summary, p);
            text += &sweeps_section(results_root, p)?;
        }
        let out = docs_dir.join(doc.file);
        crate::results::write_atomic(&out, text.as_bytes())?;
        written.push(out);
    }
    Ok(written)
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
