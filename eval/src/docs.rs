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
use csa_core::ArmKind;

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
        let mut parts = doc.parts;
        parts.push(("overview", overview));
        parts.push(("at_a_glance", glance));
        parts.push(("protocols", sections));
        let text = fill_parts(doc.template, &parts, &out)?;
        let text = fill_measured(&text, results_root, configs_dir, &out)?;
        crate::results::write_atomic(&out, text.as_bytes())?;
        written.push(out);
    }
    let all: Vec<&Protocol> = by_kind.values().flatten().collect();
    if all.iter().any(|p| p.sweeps.iter().any(is_phase_diagram)) {
        let out = docs_dir.join(PHASE_DOC);
        let diagrams = vec![("diagrams", phase_diagrams(results_root, &all)?)];
        let text = fill_parts(PHASE_TEMPLATE, &diagrams, &out)?;
        let text = fill_measured(&text, results_root, configs_dir, &out)?;
        crate::results::write_atomic(&out, text.as_bytes())?;
        written.push(out);
    }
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
    for (p, summary) in protocols {
        let fmt_opt = |x: Option<f64>| x.map_or("—".to_string(), |v| format!("{v:.2}"));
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
        let best = baselines
            .iter()
            .filter_map(|a| s.arms.get(a).map(|stats| (*a, stats.success_mean)))
            .fold(None, |best: Option<(ArmKind, f64)>, (a, v)| match best {
                Some((_, b)) if b >= v => best,
                _ => Some((a, v)),
            })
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
            crate::rules::NON_COMPOSITIONAL
                .iter()
                .map(|a| format!("`{}`", a.key()))
                .collect::<Vec<_>>()
                .join(", "),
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

/// Where a template quotes runs that left no result file (an earlier revision's, a
/// calibration experiment's; the text names each run and its command): no rerun moves those
/// numbers and no placeholder names them. The markers leave no trace in the document.
const QUOTED_BEGIN: &str = "{{#quoted}}";
const QUOTED_END: &str = "{{/quoted}}";

/// A template with its named parts (`{{@NAME}}`) in place, the kind's and [`shared_parts`],
/// and the quotation markers removed (each marker's line with it, when it stands alone); runs
/// of blank lines become one, so a template may leave a blank line around a part. A part
/// may place others (the evaluation text places the thresholds); an unknown name is an error
/// naming the document and the part.
fn fill_parts(
    template: &str,
    parts: &[(&'static str, String)],
    doc: &Path,
) -> Result<String, EvalError> {
    let shared = shared_parts();
    let lookup = |name: &str| {
        parts
            .iter()
            .chain(shared.iter())
            .find(|(n, _)| *n == name)
            .map(|(_, text)| text.as_str())
    };
    let mut text = template.to_string();
    for _ in 0..4 {
        if !text.contains("{{@") {
            break;
        }
        let mut out = String::with_capacity(text.len());
        let mut rest = text.as_str();
        while let Some(start) = rest.find("{{@") {
            out.push_str(&rest[..start]);
            let after = &rest[start + 3..];
            let end = after.find("}}").ok_or_else(|| EvalError::DocPart {
                doc: doc.to_path_buf(),
                part: after[..after.len().min(40)].to_string(),
                reason: "no closing `}}`".into(),
            })?;
            let name = &after[..end];
            let known = || {
                parts
                    .iter()
                    .chain(shared.iter())
                    .map(|(n, _)| *n)
                    .collect::<Vec<_>>()
                    .join(", ")
            };
            out.push_str(lookup(name).ok_or_else(|| EvalError::DocPart {
                doc: doc.to_path_buf(),
                part: name.to_string(),
                reason: format!("no such part (this document has: {})", known()),
            })?);
            rest = &after[end + 2..];
        }
        out.push_str(rest);
        text = out;
    }
    let mut unmarked = String::with_capacity(text.len());
    for line in text.split_inclusive('\n') {
        let bare = line.trim_end_matches('\n');
        if bare == QUOTED_BEGIN || bare == QUOTED_END {
            continue;
        }
        unmarked.push_str(&line.replace(QUOTED_BEGIN, "").replace(QUOTED_END, ""));
    }
    let mut text = unmarked;
    // A part ends with its own blank line; the template may leave one around it too.
    while text.contains("\n\n\n") {
        text = text.replace("\n\n\n", "\n\n");
    }
    Ok(text)
}

/// The numbers a template types where a measurement's placeholder belongs, each with its line:
/// a decimal (`0.83`), a count of something (`16 of 16`), a share (`98%`, `5 pp`) or a time
/// (`88 s`, `25 µs`). Placeholders and parts are not read, nor the quoted blocks (numbers
/// quoted from runs that left no result file). A dotted version (MuJoCo 2.2.2) is a name, and a
/// factor after `×` is a ShiftSpec's magnitude, a setting, as is the intervals' 95%.
pub fn typed_numbers(template: &str) -> Vec<(usize, String)> {
    let mut found = Vec::new();
    let mut in_quoted = false;
    for (i, line) in template.lines().enumerate() {
        let mut text = String::new();
        let mut rest = line;
        loop {
            let next = [QUOTED_BEGIN, QUOTED_END, "{{"]
                .iter()
                .filter_map(|m| rest.find(m).map(|at| (at, *m)))
                // At one place, a quotation marker rather than the `{{` it begins with.
                .min_by_key(|&(at, m)| (at, std::cmp::Reverse(m.len())));
            let Some((at, marker)) = next else {
                if !in_quoted {
                    text.push_str(rest);
                }
                break;
            };
            if !in_quoted {
                text.push_str(&rest[..at]);
            }
            match marker {
                QUOTED_BEGIN => {
                    in_quoted = true;
                    rest = &rest[at + marker.len()..];
                }
                QUOTED_END => {
                    in_quoted = false;
                    rest = &rest[at + marker.len()..];
                }
                _ => {
                    // A placeholder or a part stands for what it names.
                    text.push(' ');
                    rest = rest[at..]
                        .find("}}")
                        .map_or("", |end| &rest[at + end + 2..]);
                }
            }
        }
        let chars: Vec<char> = text.chars().collect();
        let mut k = 0;
        while k < chars.len() {
            let starts = chars[k].is_ascii_digit()
                && (k == 0 || !(chars[k - 1].is_alphanumeric() || chars[k - 1] == '_'));
            if !starts {
                k += 1;
                continue;
            }
            let begin = k;
            while k < chars.len() && (chars[k].is_ascii_digit() || chars[k] == '.') {
                k += 1;
            }
            let mut token: String = chars[begin..k].iter().collect();
            while token.ends_with('.') {
                token.pop();
            }
            let after: String = chars[begin + token.chars().count()..].iter().collect();
            let before = if begin > 0 { chars[begin - 1] } else { ' ' };
            let dots = token.matches('.').count();
            // `7 of 8` counts episodes; `of` before a word (`4 of the table`) does not.
            let count_of = after
                .strip_prefix(" of ")
                .is_some_and(|rest| rest.starts_with(|c: char| c.is_ascii_digit()));
            let share_or_time = [
                "%", " pp", " s ", " s,", " s;", " s)", " s.", " ms", " µs", " min", " steps/s",
            ]
            .iter()
            .any(|unit| after.starts_with(unit));
            let counted = count_of || share_or_time;
            let typed = match dots {
                // The intervals' level, a setting of the statistics.
                0 if token == "95" && after.starts_with('%') => false,
                0 => counted,
                1 => before != '×',
                _ => false,
            };
            if typed {
                found.push((i + 1, token));
            }
        }
    }
    found
}

/// The prose's measured numbers filled in from the results: each `{{SOURCE:PATH}}` (or
/// `{{SOURCE:PATH:DIGITS}}`, default 2 decimals, `+2` for a sign, `e` scientific) in a
/// document's text becomes the number at the dotted `PATH` (object keys, an array's index:
/// `arms.compose.ci95_bootstrap.0`, or an array's `min` or `max`) of the result file `SOURCE`
/// names ([`source_file`]), so a
/// rerun that moves a number moves the prose with it. A placeholder that names no number is an
/// error naming the document and itself.
fn fill_measured(
    text: &str,
    results_root: &Path,
    configs_dir: &Path,
    doc: &Path,
) -> Result<String, EvalError> {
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
        let number = measured_number(placeholder, results_root, configs_dir, &mut summaries)
            .map_err(|reason| fail(placeholder, reason))?;
        out.push_str(&number);
        rest = &after[end + 2..];
    }
    out.push_str(rest);
    Ok(out)
}

/// The file a placeholder's `SOURCE` names: under `results_root`, `ID` is the protocol's
/// `main/summary.json`, `ID/config` its resolved settings (`main/config.toml`),
/// `ID/calibration` its `calibration/singles.json` and `ID/sweep/NAME` its sweep's
/// `sweep-NAME/sweep.json`; `ID/paper` is the paper's numbers, as the config's `[paper]`
/// table in `configs_dir` quotes them (paths then start at `paper`).
fn source_file(results_root: &Path, configs_dir: &Path, source: &str) -> Result<PathBuf, String> {
    let parts: Vec<&str> = source.split('/').collect();
    Ok(match parts[..] {
        [id] => results_root.join(format!("{id}/main/summary.json")),
        [id, "config"] => results_root.join(format!("{id}/main/config.toml")),
        [id, "calibration"] => results_root.join(format!("{id}/calibration/singles.json")),
        [id, "sweep", name] => results_root.join(format!("{id}/sweep-{name}/sweep.json")),
        [id, "paper"] => configs_dir.join(format!("{id}.toml")),
        _ => {
            return Err(format!(
                "`{source}` names no result file (ID, ID/config, ID/calibration, ID/sweep/NAME or ID/paper)"
            ));
        }
    })
}

/// One placeholder's number, formatted; `summaries` keeps each file read once.
fn measured_number(
    placeholder: &str,
    results_root: &Path,
    configs_dir: &Path,
    summaries: &mut BTreeMap<String, serde_json::Value>,
) -> Result<String, String> {
    // `paper:0.35`, a number the paper states that no `[paper]` table holds, and `fact:2.5`,
    // a property of a model, scene or setting (a radius, a mass): quoted as they are, and
    // marked so, since neither is measured here.
    if let Some(quoted) = placeholder
        .strip_prefix("paper:")
        .or_else(|| placeholder.strip_prefix("fact:"))
    {
        return match quoted.replace('−', "-").parse::<f64>() {
            Ok(_) => Ok(quoted.to_string()),
            Err(_) => Err(format!("`{quoted}` is not a number")),
        };
    }
    let parts: Vec<&str> = placeholder.split(':').collect();
    let (id, path, format) = match parts[..] {
        [id, path] => (id, path, "2"),
        [id, path, format] => (id, path, format),
        _ => return Err("expected SOURCE:PATH or SOURCE:PATH:DIGITS".into()),
    };
    // `+2`: two decimals and a sign either way (a difference); `e`: scientific (a ridge).
    let scientific = format == "e";
    let (signed, digits) = match format.strip_prefix('+') {
        Some(digits) => (true, digits),
        None => (false, if scientific { "0" } else { format }),
    };
    let digits = digits.parse::<usize>().map_err(|_| {
        format!("{format:?} is not a count of decimals (`2`, `+2` for a sign, `e` for 1e-4)")
    })?;
    let file = source_file(results_root, configs_dir, id)?;
    if !summaries.contains_key(id) {
        let text =
            std::fs::read_to_string(&file).map_err(|e| format!("{}: {e}", file.display()))?;
        let value = if file.extension().is_some_and(|e| e == "toml") {
            toml::from_str(&text).map_err(|e| format!("{}: unreadable: {e}", file.display()))?
        } else {
            serde_json::from_str(&text)
                .map_err(|e| format!("{}: unreadable: {e}", file.display()))?
        };
        summaries.insert(id.to_string(), value);
    }
    let mut value = &summaries[id];
    if id.ends_with("/paper") {
        value = value
            .get("paper")
            .ok_or_else(|| format!("{} has no `[paper]` table", file.display()))?;
    }
    let keys: Vec<&str> = path.split('.').collect();
    let number = number_at(value, &keys)
        .map_err(|reason| format!("`{path}` of {}: {reason}", file.display()))?;
    Ok(match (scientific, signed) {
        (true, _) => format!("{number:e}"),
        (false, true) => format!("{number:+.digits$}"),
        (false, false) => format!("{number:.digits$}"),
    })
}

/// The number at `keys` below `value`: object keys and array indices walk down; `*` takes
/// the rest of the path in every element of an array, and `min` or `max`, last, reduces the
/// list reached (`seeds.*.singles.dyn.own_inverse.min`: the lowest over seeds).
fn number_at(value: &serde_json::Value, keys: &[&str]) -> Result<f64, String> {
    let list = |value: &serde_json::Value| -> Result<Vec<f64>, String> {
        match value {
            serde_json::Value::Array(items) => items
                .iter()
                .map(|item| {
                    item.as_f64()
                        .ok_or_else(|| "not a list of numbers".to_string())
                })
                .collect(),
            _ => Err("not a list".into()),
        }
    };
    match keys {
        [] => value.as_f64().ok_or_else(|| "not a number".into()),
        [reduce @ ("min" | "max")] => {
            let numbers = list(value)?;
            let fold = if *reduce == "min" { f64::min } else { f64::max };
            numbers
                .iter()
                .copied()
                .reduce(fold)
                .ok_or_else(|| "an empty list".into())
        }
        ["*", rest @ ..] => {
            let serde_json::Value::Array(items) = value else {
                return Err("`*` on something that is not a list".into());
            };
            let (reduce, inner) = match rest.split_last() {
                Some((&last, inner)) if last == "min" || last == "max" => (last, inner),
                _ => return Err("`*` must end in `min` or `max`".into()),
            };
            let numbers = items
                .iter()
                .map(|item| number_at(item, inner))
                .collect::<Result<Vec<f64>, String>>()?;
            number_at(&serde_json::Value::from(numbers), &[reduce])
        }
        [key, rest @ ..] => {
            let next = match value {
                serde_json::Value::Object(map) => map.get(*key),
                serde_json::Value::Array(items) => {
                    key.parse::<usize>().ok().and_then(|i| items.get(i))
                }
                _ => None,
            }
            .ok_or_else(|| format!("no `{key}` there"))?;
            number_at(next, rest)
        }
    }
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

/// The phase diagrams' document, and its template.
const PHASE_DOC: &str = "CSA_PHASE_DIAGRAM.md";
const PHASE_TEMPLATE: &str = include_str!("../../docs/src/CSA_PHASE_DIAGRAM.md");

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

    /// Every number in a document's prose comes from a result file: the templates under
    /// `docs/src` type none outside their placeholders and quoted blocks.
    #[test]
    fn templates_type_no_measured_number() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/src");
        let mut typed = Vec::new();
        let mut files = vec![dir.clone()];
        while let Some(path) = files.pop() {
            if path.is_dir() {
                files.extend(std::fs::read_dir(&path).unwrap().map(|e| e.unwrap().path()));
            } else if path.extension().is_some_and(|e| e == "md") {
                let text = std::fs::read_to_string(&path).unwrap();
                for (line, number) in typed_numbers(&text) {
                    typed.push(format!("{}:{line}: {number}", path.display()));
                }
            }
        }
        typed.sort();
        assert!(
            typed.is_empty(),
            "{} numbers typed in templates (make each a placeholder, {{{{SOURCE:PATH}}}}, or quote it inside {{{{#quoted}}}}):\n{}",
            typed.len(),
            typed.join("\n")
        );
    }

    /// The scanner sees decimals, counts, shares and times, and passes over placeholders,
    /// quoted blocks, versions and ShiftSpec factors.
    #[test]
    fn typed_numbers_are_found_outside_placeholders_and_quotations() {
        let text = "compose 0.94 and {{p:arms.x}} on MuJoCo 2.2.2 at ×0.97, 7 of 8, 98%, 5 pp, 88 s, 200 steps\n\
                    {{#quoted}}\nold 0.70 {{/quoted}} new 1.00\nseed 4 of the table";
        let found: Vec<String> = typed_numbers(text)
            .into_iter()
            .map(|(l, n)| format!("{l}:{n}"))
            .collect();
        assert_eq!(found, ["1:0.94", "1:7", "1:98", "1:5", "1:88", "3:1.00"]);
    }

    /// A placeholder becomes the summary's number at its path, with the decimals asked; one
    /// that names no file, key or number fails, naming the document and the placeholder.
    #[test]
    fn measured_numbers_come_from_the_summary_and_a_bad_one_is_named() {
        let root = std::env::temp_dir().join(format!("csa-measured-{}", std::process::id()));
        let dir = root.join("p/main");
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(
            dir.join("summary.json"),
            r#"{"arms": {"compose": {"success_mean": 0.9444444, "ci95": [0.83, 1.0]}}, "name": "x",
                "seeds": [{"ratio": 0.9}, {"ratio": 0.8423}, {"ratio": 0.987}], "ridge": [1e-8, 0.01]}"#,
        )
        .unwrap();
        let doc = Path::new("docs/CSA_TEST.md");
        let filled = fill_measured(
            "compose {{p:arms.compose.success_mean}} [{{p:arms.compose.ci95.0:+2}}, {{p:arms.compose.ci95.1:1}}] (1 of 3)",
            &root,
            &root,
            doc,
        )
        .unwrap();
        assert_eq!(filled, "compose 0.94 [+0.83, 1.0] (1 of 3)");
        let ranges = fill_measured(
            "{{p:seeds.*.ratio.min}}–{{p:seeds.*.ratio.max:1}}, ridge {{p:ridge.max:e}}, paper {{paper:0.35}}",
            &root,
            &root,
            doc,
        )
        .unwrap();
        assert_eq!(ranges, "0.84–1.0, ridge 1e-2, paper 0.35");
        for (bad, says) in [
            ("{{p:arms.oracle.success_mean}}", "no `oracle` there"),
            ("{{p:name}}", "`name` of"),
            ("{{p:arms.compose.min}}", "not a list"),
            ("{{p:arms.*.ci95}}", "`*` on something that is not a list"),
            ("{{p/nowhere:arms}}", "names no result file"),
            ("{{q:arms}}", "summary.json"),
            (
                "{{p:arms.compose.success_mean:x}}",
                "not a count of decimals",
            ),
            ("{{p}}", "expected SOURCE:PATH"),
            ("{{p:arms", "no closing"),
        ] {
            let err = fill_measured(bad, &root, &root, doc)
                .unwrap_err()
                .to_string();
            assert!(
                err.starts_with("docs/CSA_TEST.md: measured number {{"),
                "{err}"
            );
            assert!(err.contains(says), "{bad}: {err}");
        }
        std::fs::remove_dir_all(&root).unwrap();
    }
}
