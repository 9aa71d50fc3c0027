//! The calibration record (DESIGN §3): the single-factor table of a protocol's calibration
//! seeds, the only results a ShiftSpec may be chosen on. `csa calibrate --record` writes it
//! to `results/<protocol>/calibration/singles.json`; the kind's document shows it beside the
//! evaluation seeds' re-measured singles. Evaluation seeds never overlap these (the config
//! loader refuses a config whose do).

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use csa_core::Factor;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::EvalError;
use crate::protocol::{Protocol, resolved_config};
use crate::rules::{self, SingleScores};
use crate::stats;

/// The single-factor table per calibration seed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CalibrationRecord {
    pub protocol: String,
    /// The first line of the resolved config it was computed from (file and revisions).
    pub resolved_from: String,
    pub seeds: Vec<SeedSingles>,
}

/// One calibration seed's singles, by the factor's mask name (`obs`, `pol`, `dyn`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SeedSingles {
    pub seed: u64,
    pub singles: BTreeMap<String, SingleScores>,
}

impl CalibrationRecord {
    /// The singles of `protocol` on `seeds`, seeds in parallel on the caller's rayon pool.
    pub fn compute(protocol: &Protocol, seeds: &[u64]) -> Result<CalibrationRecord, EvalError> {
        let per_seed = seeds
            .par_iter()
            .map(|&seed| {
                let table = protocol.kind().singles(protocol, seed)?;
                Ok(SeedSingles {
                    seed,
                    singles: table
                        .into_iter()
                        .map(|(f, s)| (f.mask().to_string(), s))
                        .collect(),
                })
            })
            .collect::<Result<Vec<_>, EvalError>>()?;
        let resolved = resolved_config(protocol)?;
        Ok(CalibrationRecord {
            protocol: protocol.id().to_string(),
            resolved_from: resolved.lines().next().unwrap_or_default().to_string(),
            seeds: per_seed,
        })
    }

    /// `results/<protocol>/calibration/singles.json`.
    pub fn path(results_root: &Path, protocol: &str) -> PathBuf {
        results_root
            .join(protocol)
            .join("calibration")
            .join("singles.json")
    }

    pub fn write(&self, results_root: &Path) -> Result<PathBuf, EvalError> {
        let path = Self::path(results_root, &self.protocol);
        let mut json = serde_json::to_vec_pretty(self).expect("records serialize");
        json.push(b'\n');
        crate::results::write_atomic(&path, &json)?;
        Ok(path)
    }

    /// The record of `protocol`, if one was written.
    pub fn read(
        results_root: &Path,
        protocol: &str,
    ) -> Result<Option<CalibrationRecord>, EvalError> {
        let path = Self::path(results_root, protocol);
        match std::fs::read(&path) {
            Ok(bytes) => serde_json::from_slice(&bytes)
                .map(Some)
                .map_err(EvalError::encode(&path, "unreadable calibration record")),
            Err(_) => Ok(None),
        }
    }

    /// Means over the calibration seeds, per factor.
    pub fn means(&self) -> Vec<(Factor, SingleScores)> {
        Factor::UNIVERSE
            .into_iter()
            .filter_map(|f| {
                let of = |pick: fn(&SingleScores) -> f64| -> Vec<f64> {
                    self.seeds
                        .iter()
                        .filter_map(|s| s.singles.get(&f.mask().to_string()).map(pick))
                        .collect()
                };
                let (zero, own) = (of(|s| s.zero_shot), of(|s| s.own_inverse));
                (!zero.is_empty()).then(|| {
                    (
                        f,
                        SingleScores {
                            zero_shot: stats::mean(&zero),
                            own_inverse: stats::mean(&own),
                        },
                    )
                })
            })
            .collect()
    }

    /// Whether the means meet the calibration rule.
    pub fn rule_met(&self) -> bool {
        let means = self.means();
        !means.is_empty() && means.iter().all(|(_, s)| s.meets_rule())
    }

    /// The record as a document section.
    pub fn markdown(&self) -> String {
        let seeds: Vec<String> = self.seeds.iter().map(|s| s.seed.to_string()).collect();
        let mut out = format!(
            "### Calibration record (the seeds the ShiftSpec was chosen on)\n\nSeeds {}, `results/{}/calibration/singles.json` ({}); the rule: {}. These seeds are never evaluation seeds.\n\n| single | zero shot | own inverse | rule |\n|---|---|---|---|\n",
            seeds.join(", "),
            self.protocol,
            self.resolved_from.trim_start_matches("# "),
            rules::calibration_rule_text()
        );
        for (factor, s) in self.means() {
            let _ = writeln!(
                out,
                "| {factor} | {:.2} | {:.2} | {} |",
                s.zero_shot,
                s.own_inverse,
                if s.meets_rule() { "met" } else { "**not met**" }
            );
        }
        if !self.rule_met() {
            out += "\n**Calibration rule not met on the calibration seeds**: the held-out results below are reported as measured, but they do not carry the paper's claim.\n";
        }
        out.push('\n');
        out
    }
}
