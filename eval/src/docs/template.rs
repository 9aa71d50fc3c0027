//! Document templates: the named parts a template places (`{{@NAME}}`), the measured numbers
//! its prose reads from result files (`{{SOURCE:PATH}}`), its quoted blocks (`{{#quoted}}`),
//! and the check that no template types a measured number anywhere else.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::EvalError;

/// Where a template quotes runs that left no result file (an earlier revision's, a
/// calibration experiment's; the text names each run and its command): no rerun moves those
/// numbers and no placeholder names them. The markers leave no trace in the document.
const QUOTED_BEGIN: &str = "{{#quoted}}";
const QUOTED_END: &str = "{{/quoted}}";

/// A template with its named parts (`{{@NAME}}`) in place,
/// and the quotation markers removed (each marker's line with it, when it stands alone); runs
/// of blank lines become one, so a template may leave a blank line around a part. A part
/// may place others (the evaluation text places the thresholds); an unknown name is an error
/// naming the document and the part.
pub(super) fn fill_parts(
    template: &str,
    parts: &[(&'static str, String)],
    doc: &Path,
) -> Result<String, EvalError> {
    let lookup = |name: &str| {
        parts
            .iter()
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
                part: opening(after),
                reason: "no closing `}}`".into(),
            })?;
            let name = &after[..end];
            let known = || parts.iter().map(|(n, _)| *n).collect::<Vec<_>>().join(", ");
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
    if let Some(at) = text.find("{{@") {
        return Err(EvalError::DocPart {
            doc: doc.to_path_buf(),
            part: opening(&text[at + 3..]),
            reason: "parts placed inside parts more than four deep".into(),
        });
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

/// What follows an unclosed `{{`, for its error: the first 40 characters.
fn opening(after: &str) -> String {
    after.chars().take(40).collect()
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
/// `{{SOURCE:PATH:DIGITS}}`, default 2 decimals, `+2` for a sign, `e` scientific, `e1` with one decimal) in a
/// document's text becomes the number at the dotted `PATH` ([`number_at`]) of the result
/// file `SOURCE` names ([`source_file`]), so a rerun that moves a number moves the prose with
/// it. A placeholder that names no number is an error naming the document and itself.
pub(super) fn fill_measured(
    text: &str,
    results_root: &Path,
    configs_dir: &Path,
    doc: &Path,
) -> Result<String, EvalError> {
    let mut files = BTreeMap::new();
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
            .ok_or_else(|| fail(&opening(after), "no closing `}}`".into()))?;
        let placeholder = &after[..end];
        let number = measured_number(placeholder, results_root, configs_dir, &mut files)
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
/// table in `configs_dir` quotes them (paths then start at `paper`); `maniskill/TASK` is
/// the replay report of ManiSkill's demonstrations of TASK (`maniskill-replay/TASK.json`).
fn source_file(results_root: &Path, configs_dir: &Path, source: &str) -> Result<PathBuf, String> {
    let parts: Vec<&str> = source.split('/').collect();
    Ok(match parts[..] {
        [id] => results_root.join(format!("{id}/main/summary.json")),
        [id, "config"] => results_root.join(format!("{id}/main/config.toml")),
        [id, "calibration"] => results_root.join(format!("{id}/calibration/singles.json")),
        [id, "sweep", name] => results_root.join(format!("{id}/sweep-{name}/sweep.json")),
        [id, "paper"] => configs_dir.join(format!("{id}.toml")),
        ["maniskill", task] => super::sim_to_sim::report_path(results_root, task),
        _ => {
            return Err(format!(
                "`{source}` names no result file (ID, ID/config, ID/calibration, ID/sweep/NAME, ID/paper or maniskill/TASK)"
            ));
        }
    })
}

/// One placeholder's number, formatted; `files` keeps each file read once.
fn measured_number(
    placeholder: &str,
    results_root: &Path,
    configs_dir: &Path,
    files: &mut BTreeMap<String, serde_json::Value>,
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
    // `+2`: two decimals and a sign either way (a difference); `e`: scientific (a ridge),
    // `e1`: scientific with one decimal (a tolerance met: 4.5e-7).
    let (scientific, exact, format) = match format.strip_prefix('e') {
        Some("") => (true, true, "0"),
        Some(digits) => (true, false, digits),
        None => (false, false, format),
    };
    let (signed, digits) = match format.strip_prefix('+') {
        Some(digits) => (true, digits),
        None => (false, format),
    };
    let digits = digits.parse::<usize>().map_err(|_| {
        format!("{format:?} is not a count of decimals (`2`, `+2` for a sign, `e` for 1e-4)")
    })?;
    let file = source_file(results_root, configs_dir, id)?;
    if !files.contains_key(id) {
        let text =
            std::fs::read_to_string(&file).map_err(|e| format!("{}: {e}", file.display()))?;
        let value = if file.extension().is_some_and(|e| e == "toml") {
            toml::from_str(&text).map_err(|e| format!("{}: unreadable: {e}", file.display()))?
        } else {
            serde_json::from_str(&text)
                .map_err(|e| format!("{}: unreadable: {e}", file.display()))?
        };
        files.insert(id.to_string(), value);
    }
    let mut value = &files[id];
    if id.ends_with("/paper") {
        value = value
            .get("paper")
            .ok_or_else(|| format!("{} has no `[paper]` table", file.display()))?;
    }
    let keys: Vec<&str> = path.split('.').collect();
    let number = number_at(value, &keys)
        .map_err(|reason| format!("`{path}` of {}: {reason}", file.display()))?;
    Ok(match (scientific, signed) {
        (true, _) if exact => format!("{number:e}"),
        (true, _) => format!("{number:.digits$e}"),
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
            // Cut at 40 characters, not bytes: a multi-byte character there is whole.
            ("{{p::×××××××××××××××××××××××××××××", "no closing"),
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
