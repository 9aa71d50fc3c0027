//! What a sweep's cells measured, as plain data: the per-seed records of singles mode and
//! `sweep.json`'s schema. Read by the figures and the phase diagrams below the runner.

use std::collections::BTreeMap;

use csa_core::{ArmKind, Factor};
use serde::{Deserialize, Serialize};

use crate::rules::SingleScores;

/// A sweep cell's per-seed record in singles mode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SinglesSeed {
    pub seed: u64,
    /// Per single (`obs`, `pol`, `dyn`): zero shot and own inverse.
    pub singles: BTreeMap<String, SingleScores>,
}

/// One single's line in `sweep.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SingleCell {
    pub zero_shot: f64,
    pub own_inverse: f64,
    /// Episodes per arm behind the means (seeds × episodes per seed).
    pub n: usize,
}

/// One arm's line in `sweep.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ArmCell {
    pub success_mean: f64,
    pub ci95_bootstrap: [f64; 2],
}

/// One cell of `sweep.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CellSummary {
    pub set: BTreeMap<String, f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub singles: Option<BTreeMap<String, SingleCell>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub arms: Option<BTreeMap<ArmKind, ArmCell>>,
}

/// `sweep.json`. Its schema is fixed (other tools read it): `protocol`, `fields`, `seeds`,
/// `cells` with `set` and `singles` (singles mode) or `arms` (arms mode).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepSummary {
    pub protocol: String,
    pub fields: Vec<String>,
    pub seeds: Vec<u64>,
    pub cells: Vec<CellSummary>,
}

/// Per cell and single: the 95% bootstrap intervals over seeds of its zero shot and own
/// inverse (the figure's error bars; `sweep.json` keeps only the means).
pub type SingleBands = Vec<BTreeMap<String, [[f64; 2]; 2]>>;

/// The singles a singles-mode summary holds, in factor order (obs, pol, dyn).
pub fn single_names(summary: &SweepSummary) -> Vec<String> {
    let present = summary.cells.first().and_then(|c| c.singles.as_ref());
    Factor::UNIVERSE
        .iter()
        .map(|f| f.mask().to_string())
        .filter(|k| present.is_some_and(|s| s.contains_key(k)))
        .collect()
}
