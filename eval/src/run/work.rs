//! A run as units of work (DESIGN §11), whatever executes them.
//!
//! A protocol run and a sweep are both a [`Work`]: a set of independent *units*, one per
//! (cell, seed), each of which writes its own seed file atomically, and a *merge* that reads
//! every seed file back and writes the run's outputs (`summary.json`, `sweep.json`, tables,
//! figures). A backend only decides where the units run:
//!
//! - [`run_local`]: the caller's rayon pool (`csa run`, `csa sweep`; the default);
//! - [`super::slurm`]: one Slurm array task per unit (or per chunk of units), each running
//!   [`Work::compute`] in its own `csa unit` process, and a dependent job that runs
//!   [`Work::merge`].
//!
//! Since the merge reads only seed files, and a seed file reads back to the same value it
//! was written from, the merged outputs are byte-identical whichever backend computed which
//! unit, and whatever was resumed. A unit that fails leaves `failed/<seed>.txt` beside the
//! seed files, with its error; `csa status` reads both.
//!
//! [`WorkSpec`] is the serializable recipe of a `Work` (the config file and the flags): the
//! submitting process writes it for its array tasks, which rebuild the same `Work` from it.

use std::path::{Path, PathBuf};

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::EvalError;
use crate::protocol::{self, Protocol, resolved_config};
use crate::results::ResultsDir;
use crate::summary::Summary;
use crate::sweep::{Sweep, SweepMode, SweepSummary};

/// A protocol run or a sweep: the units and the merge.
#[derive(Debug, Clone)]
pub enum Work {
    /// `csa run`: one cell, the protocol's seeds, into `results/<protocol>/<run>/`.
    Run { protocol: Protocol, run: String },
    /// `csa sweep`: one cell per grid point, into `results/<protocol>/sweep-<name>/`.
    Sweep(Sweep),
}

/// One unit: a cell of the work (0 for a protocol run) and a seed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct Unit {
    pub cell: usize,
    pub seed: u64,
}

/// What the merge wrote.
#[derive(Debug, Clone)]
pub enum Merged {
    Run(Summary),
    Sweep(SweepSummary),
}

impl Work {
    /// The run folder: `results/<protocol>/<run>/` or `results/<protocol>/sweep-<name>/`.
    pub fn dir(&self, results_root: &Path) -> PathBuf {
        match self {
            Work::Run { protocol, run } => protocol::results_dir(protocol, results_root, run)
                .path()
                .to_path_buf(),
            Work::Sweep(sweep) => sweep.dir(results_root),
        }
    }

    /// The protocol the work runs (a sweep's base protocol).
    pub fn protocol(&self) -> &Protocol {
        match self {
            Work::Run { protocol, .. } => protocol,
            Work::Sweep(sweep) => &sweep.protocol,
        }
    }

    /// Records the resolved config of every cell; an existing folder from another config is
    /// an error unless `fresh` discards it.
    pub fn prepare(&self, results_root: &Path, fresh: bool) -> Result<(), EvalError> {
        match self {
            Work::Run { protocol, run } => protocol::results_dir(protocol, results_root, run)
                .prepare(&resolved_config(protocol)?, fresh),
            Work::Sweep(sweep) => sweep.prepare(results_root, fresh),
        }
    }

    /// Every unit, cell by cell, seeds in order.
    pub fn units(&self) -> Vec<Unit> {
        let (cells, seeds) = match self {
            Work::Run { protocol, .. } => (1, protocol.seeds()),
            Work::Sweep(sweep) => (sweep.cells.len(), sweep.seeds()),
        };
        (0..cells)
            .flat_map(|cell| seeds.iter().map(move |&seed| Unit { cell, seed }))
            .collect()
    }

    /// The folder a unit's seed file goes to.
    pub fn cell_results(&self, results_root: &Path, cell: usize) -> ResultsDir {
        match self {
            Work::Run { protocol, run } => protocol::results_dir(protocol, results_root, run),
            Work::Sweep(sweep) => sweep.cell_results(results_root, cell),
        }
    }

    /// `seed 3`, or `cell dynamics.actuator_gain=0.95 seed 3`.
    pub fn label(&self, unit: Unit) -> String {
        match self {
            Work::Run { .. } => format!("seed {}", unit.seed),
            Work::Sweep(sweep) => format!(
                "cell {} seed {}",
                sweep.cells[unit.cell].dir_name(),
                unit.seed
            ),
        }
    }

    pub fn is_done(&self, results_root: &Path, unit: Unit) -> bool {
        self.cell_results(results_root, unit.cell)
            .has_seed(unit.seed)
    }

    /// The units whose seed files are missing: what a run (or a resubmission) computes.
    pub fn pending(&self, results_root: &Path) -> Vec<Unit> {
        self.units()
            .into_iter()
            .filter(|&u| !self.is_done(results_root, u))
            .collect()
    }

    /// Computes one unit and writes its seed file. It first clears an old failure record;
    /// on failure it records the error in `failed/<seed>.txt` and returns it.
    pub fn compute(&self, results_root: &Path, unit: Unit) -> Result<(), EvalError> {
        let dir = self.cell_results(results_root, unit.cell);
        // An old record would otherwise outlive an attempt killed before it could write one.
        dir.clear_failure(unit.seed)?;
        let result = match self {
            Work::Run { protocol, .. } => protocol::compute_seed(protocol, &dir, unit.seed),
            Work::Sweep(sweep) => sweep.compute_unit(results_root, unit.cell, unit.seed),
        };
        if let Err(e) = &result
            && let Err(record) = dir.write_failure(unit.seed, &crate::error_chain(e))
        {
            // The unit's own error matters more than the record's.
            tracing::warn!(
                "cannot record the failure of {}: {record}",
                self.label(unit)
            );
        }
        result
    }

    /// Reads every seed file back and writes the outputs. A missing seed file is
    /// [`EvalError::UnitsMissing`], naming the units.
    pub fn merge(&self, results_root: &Path) -> Result<Merged, EvalError> {
        let missing = self.pending(results_root);
        if !missing.is_empty() {
            return Err(EvalError::UnitsMissing {
                dir: self.dir(results_root),
                units: missing.iter().map(|&u| self.label(u)).collect(),
            });
        }
        Ok(match self {
            Work::Run { protocol, run } => Merged::Run(protocol::merge(
                protocol,
                &protocol::results_dir(protocol, results_root, run),
            )?),
            Work::Sweep(sweep) => Merged::Sweep(sweep.merge(results_root)?),
        })
    }
}

impl Work {
    /// The outputs a merge wrote (`summary.json` or `sweep.json`), read back: what another
    /// process (a Slurm merge job) merged.
    pub fn read_merged(&self, results_root: &Path) -> Result<Merged, EvalError> {
        let dir = self.dir(results_root);
        let read = |name: &str| {
            let path = dir.join(name);
            std::fs::read(&path)
                .map_err(EvalError::io(&path))
                .map(|b| (path, b))
        };
        Ok(match self {
            Work::Run { .. } => {
                let (path, bytes) = read("summary.json")?;
                Merged::Run(
                    serde_json::from_slice(&bytes)
                        .map_err(EvalError::encode(path, "unreadable summary"))?,
                )
            }
            Work::Sweep(_) => {
                let (path, bytes) = read("sweep.json")?;
                Merged::Sweep(
                    serde_json::from_slice(&bytes)
                        .map_err(EvalError::encode(path, "unreadable sweep summary"))?,
                )
            }
        })
    }
}

/// What a local run did.
#[derive(Debug, Clone)]
pub struct LocalReport {
    pub merged: Merged,
    /// Units whose seed files an earlier run had written.
    pub resumed: usize,
    /// Units this run computed.
    pub computed: usize,
    pub dir: PathBuf,
}

/// The local backend: prepares the folder, computes every pending unit on the caller's
/// rayon pool (each written as it finishes), then merges. `progress` is called once per
/// unit, resumed ones included. If units fail, the others still run and are kept, and the
/// error names every failed unit.
pub fn run_local(
    work: &Work,
    results_root: &Path,
    fresh: bool,
    progress: &(dyn Fn(Unit) + Sync),
) -> Result<LocalReport, EvalError> {
    work.prepare(results_root, fresh)?;
    let units = work.units();
    let pending = work.pending(results_root);
    let todo: std::collections::BTreeSet<Unit> = pending.iter().copied().collect();
    for u in units.iter().filter(|u| !todo.contains(u)) {
        progress(*u);
    }
    let failed: Vec<(Unit, EvalError)> = pending
        .par_iter()
        .filter_map(|&u| {
            let result = work.compute(results_root, u);
            progress(u);
            result.err().map(|e| (u, e))
        })
        .collect();
    if !failed.is_empty() {
        return Err(EvalError::UnitsFailed {
            dir: work.dir(results_root),
            failed: failed
                .iter()
                .map(|(u, e)| format!("{}: {}", work.label(*u), crate::error_chain(e)))
                .collect(),
        });
    }
    let merged = work.merge(results_root)?;
    Ok(LocalReport {
        merged,
        resumed: units.len() - pending.len(),
        computed: pending.len(),
        dir: work.dir(results_root),
    })
}

/// The recipe of a [`Work`]: the config file and what the command line asked of it. The
/// Slurm backend writes it into each submission, and every array task rebuilds the same
/// `Work` from it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum WorkSpec {
    /// `csa run --config C [--quick] [--n-seeds N]`.
    Run {
        config: PathBuf,
        quick: bool,
        seeds: Option<usize>,
    },
    /// `csa sweep --config C --set ... [--singles] --seeds A..B [--name N]`, or one sweep
    /// the config declares (`planned` names it).
    Sweep {
        config: PathBuf,
        set: Vec<String>,
        singles: bool,
        seeds: [u64; 2],
        name: Option<String>,
    },
}

impl WorkSpec {
    pub fn config(&self) -> &Path {
        match self {
            WorkSpec::Run { config, .. } | WorkSpec::Sweep { config, .. } => config,
        }
    }

    /// Loads the config and builds the work, with the same checks as the command line.
    pub fn build(&self) -> Result<Work, EvalError> {
        let protocol = Protocol::load(self.config())?;
        Ok(match self {
            WorkSpec::Run { quick, seeds, .. } => {
                let mut protocol = if *quick { protocol.quick() } else { protocol };
                if let Some(n) = seeds {
                    protocol = protocol.with_seeds(*n);
                }
                let run = if *quick { "quick" } else { "main" }.to_string();
                Work::Run { protocol, run }
            }
            WorkSpec::Sweep {
                set,
                singles,
                seeds,
                name,
                ..
            } => {
                let axes = set
                    .iter()
                    .map(|s| s.parse().map_err(|e: String| protocol.bad("--set", e)))
                    .collect::<Result<Vec<_>, _>>()?;
                let mode = if *singles {
                    SweepMode::Singles
                } else {
                    SweepMode::Arms
                };
                Work::Sweep(Sweep::new(
                    protocol,
                    axes,
                    mode,
                    seeds[0]..seeds[1],
                    name.clone(),
                )?)
            }
        })
    }

    /// The recipe of a sweep the config declares.
    pub fn planned(config: &Path, planned: &protocol::PlannedSweep) -> WorkSpec {
        WorkSpec::Sweep {
            config: config.to_path_buf(),
            set: planned.axes.iter().map(ToString::to_string).collect(),
            singles: planned.singles,
            seeds: [planned.seeds.start, planned.seeds.end],
            name: Some(planned.name.clone()),
        }
    }

    /// The same recipe with the config path made absolute, for processes that start
    /// elsewhere.
    pub fn absolute(mut self) -> Result<WorkSpec, EvalError> {
        let config = match &mut self {
            WorkSpec::Run { config, .. } | WorkSpec::Sweep { config, .. } => config,
        };
        *config = std::path::absolute(&*config).map_err(EvalError::io(config.clone()))?;
        Ok(self)
    }
}
