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
        }
        let out = docs_dir.join(doc.file);
        crate::results::write_atomic(&out, text.as_bytes())?;
        written.push(out);
    }
    Ok(written)
}
