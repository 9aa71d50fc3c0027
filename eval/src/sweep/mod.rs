//! Sweeps (DESIGN §11): one protocol over a grid of ShiftSpec values.
//!
//! `--set FIELD=V1,V2,...` names a scalar magnitude of the protocol's ShiftSpec by its dotted
//! path; several make a product grid. Each grid point is a *cell*: the protocol with that
//! spec, validated like a config file. With `singles`, a cell measures each single's zero
//! shot and own inverse (the calibration table, DESIGN §3); without, it runs the protocol's
//! held-out arms. Seeds run through the same per-seed code as `csa run`, are written to
//! `results/<protocol>/sweep-<name>/cells/<cell>/seeds/<n>.json` as they finish, and are
//! resumed from there; every (cell, seed) unit is independent, so results do not depend on
//! the thread count. Then `sweep.json` (a fixed schema other tools read), `sweep.md` and a
//! figure: a line plot with 95% intervals for one field, a heatmap for two.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use csa_core::{ArmKind, Factor};

use crate::EvalError;
use crate::protocol::{Protocol, resolved_config};
use crate::results::{ResultsDir, write_atomic};
use crate::rules::{SingleScores, calibration_rule_text};
use crate::stats;
use crate::summary::{SeedResult, Summary};

mod cells;
mod grid;

pub use cells::{
    ArmCell, CellSummary, SingleBands, SingleCell, SinglesSeed, SweepSummary, single_names,
};
pub use grid::{Axis, SweepMode};

/// A validated sweep: the protocol, its grid and what each cell measures.
#[derive(Debug, Clone)]
pub struct Sweep {
    pub protocol: Protocol,
    pub axes: Vec<Axis>,
    pub mode: SweepMode,
    /// The folder is `sweep-<name>`.
    pub name: String,
    pub cells: Vec<Cell>,
}

/// One grid point: the values set, and the protocol deployed there.
#[derive(Debug, Clone)]
pub struct Cell {
    pub set: Vec<(String, f64)>,
    pub protocol: Protocol,
}

impl Cell {
    /// The cell's folder name: `dynamics.actuator_gain=0.95`, fields joined by `,`.
    pub fn dir_name(&self) -> String {
        self.set
            .iter()
            .map(|(f, v)| format!("{f}={v}"))
            .collect::<Vec<_>>()
            .join(",")
    }
}

impl Sweep {
    /// Builds every cell of the grid; a field the ShiftSpec does not have, or a value its
    /// rules refuse, is an error naming the config file and the field. `seeds` replaces
    /// the protocol's own seed range.
    pub fn new(
        protocol: Protocol,
        axes: Vec<Axis>,
        mode: SweepMode,
        seeds: std::ops::Range<u64>,
        name: Option<String>,
    ) -> Result<Sweep, EvalError> {
        if axes.is_empty() {
            return Err(protocol.bad("--set", "a sweep needs at least one --set FIELD=V1,V2,..."));
        }
        for (i, a) in axes.iter().enumerate() {
            if axes[..i].iter().any(|b| b.field == a.field) {
                return Err(protocol.bad(&a.field, "set twice; give its values in one --set"));
            }
        }
        if seeds.is_empty() {
            return Err(protocol.bad("--seeds", "the seed range is empty"));
        }
        // Held-out arms score held-out mixes: never on the seeds that chose the ShiftSpec.
        let calibration = &protocol.common.calibration_seeds;
        if let (SweepMode::Arms, Some(reason)) = (
            mode,
            crate::protocol::config::scores_calibration_seeds(
                "the seeds of a sweep of held-out arms",
                &seeds,
                calibration,
                "sweep the singles (`--singles`), or give seeds",
            ),
        ) {
            return Err(protocol.bad("--seeds", reason));
        }
        let mut base = protocol;
        base.common.first_seed = seeds.start;
        base.common.n_seeds = (seeds.end - seeds.start) as usize;
        let mut cells = Vec::new();
        let mut index = vec![0usize; axes.len()];
        loop {
            let set: Vec<(String, f64)> = axes
                .iter()
                .zip(&index)
                .map(|(a, &i)| (a.field.clone(), a.values[i]))
                .collect();
            let mut spec = base.spec.clone();
            for (field, value) in &set {
                spec = spec
                    .with_value(field, *value)
                    .map_err(|source| EvalError::Spec {
                        file: base.path.clone(),
                        field: source.field().unwrap_or(field).to_string(),
                        source,
                    })?;
            }
            let mut protocol = base.clone();
            protocol.spec = spec;
            protocol.kind().validate(&protocol)?;
            cells.push(Cell { set, protocol });
            // The last axis varies fastest.
            let mut k = axes.len();
            loop {
                if k == 0 {
                    let name = name.unwrap_or_else(|| default_name(&axes, mode));
                    return Ok(Sweep {
                        protocol: base,
                        axes,
                        mode,
                        name,
                        cells,
                    });
                }
                k -= 1;
                index[k] += 1;
                if index[k] < axes[k].values.len() {
                    break;
                }
                index[k] = 0;
            }
        }
    }

    /// A sweep the protocol's config declares (`[[sweeps]]`).
    pub fn planned(
        protocol: &Protocol,
        planned: &crate::protocol::PlannedSweep,
    ) -> Result<Sweep, EvalError> {
        let mode = if planned.singles {
            SweepMode::Singles
        } else {
            SweepMode::Arms
        };
        Sweep::new(
            protocol.clone(),
            planned.axes.clone(),
            mode,
            planned.seeds.clone(),
            Some(planned.name.clone()),
        )
    }

    pub fn seeds(&self) -> Vec<u64> {
        self.protocol.seeds()
    }

    /// `results/<protocol>/sweep-<name>/`.
    pub fn dir(&self, results_root: &Path) -> PathBuf {
        results_root
            .join(self.protocol.id())
            .join(format!("sweep-{}", self.name))
    }

    fn cell_dir(&self, results_root: &Path, cell: &Cell) -> ResultsDir {
        ResultsDir::new(
            results_root,
            self.protocol.id(),
            &format!("sweep-{}/cells/{}", self.name, cell.dir_name()),
        )
    }
}

/// `dynamics.actuator_gain` (or `a+b` for two fields), with `-singles` when it measures
/// the singles.
fn default_name(axes: &[Axis], mode: SweepMode) -> String {
    let fields = axes
        .iter()
        .map(|a| a.field.as_str())
        .collect::<Vec<_>>()
        .join("+");
    match mode {
        SweepMode::Singles => format!("{fields}-singles"),
        SweepMode::Arms => fields,
    }
}

impl Sweep {
    /// Writes every cell's resolved config (the marker line names what the cell measures);
    /// `fresh` first discards the sweep's earlier results.
    pub(crate) fn prepare(&self, results_root: &Path, fresh: bool) -> Result<(), EvalError> {
        let dir = self.dir(results_root);
        if fresh && dir.exists() {
            std::fs::remove_dir_all(&dir).map_err(EvalError::io(&dir))?;
        }
        let marker = match self.mode {
            SweepMode::Singles => "# sweep cell: singles\n",
            SweepMode::Arms => "# sweep cell: held-out arms\n",
        };
        for cell in &self.cells {
            let text = format!("{marker}{}", resolved_config(&cell.protocol)?);
            self.cell_dir(results_root, cell).prepare(&text, false)?;
        }
        Ok(())
    }

    /// The results folder of cell `c`.
    pub(crate) fn cell_results(&self, results_root: &Path, c: usize) -> ResultsDir {
        self.cell_dir(results_root, &self.cells[c])
    }

    /// One (cell, seed) unit through the kind's own per-seed code, written to the cell's
    /// `seeds/<n>.json`.
    pub(crate) fn compute_unit(
        &self,
        results_root: &Path,
        c: usize,
        seed: u64,
    ) -> Result<(), EvalError> {
        let cell = &self.cells[c];
        let out = self.cell_dir(results_root, cell);
        let kind = cell.protocol.kind();
        match self.mode {
            SweepMode::Singles => {
                let table = kind.singles(&cell.protocol, seed)?;
                let record = SinglesSeed {
                    seed,
                    singles: table
                        .into_iter()
                        .map(|(f, s)| (f.mask().to_string(), s))
                        .collect(),
                };
                out.write_seed_as(seed, &record)
            }
            SweepMode::Arms => {
                let r = kind.run_seed(&cell.protocol, seed, &cell.protocol.held_out())?;
                out.write_seed(&r)
            }
        }
    }

    /// Reads every unit's seed file back and writes `sweep.json`, `sweep.md`, the figure
    /// (and, in arms mode, each cell's `summary.json` and `table.md`). Every unit must be
    /// done; what a run computed and what it resumed give the same bytes.
    pub(crate) fn merge(&self, results_root: &Path) -> Result<SweepSummary, EvalError> {
        let dir = self.dir(results_root);
        let seeds = self.seeds();
        let episodes = self.protocol.common.episodes_per_mix;
        let resamples = self.protocol.common.bootstrap_resamples;
        let first_seed = self.protocol.common.first_seed;
        let mut cells = Vec::new();
        let mut bands = Vec::new();
        // `results.csv`: the cell's values, then a run's columns.
        let mut header: Vec<String> = self.axes.iter().map(|a| a.field.clone()).collect();
        header.extend(crate::csv::EPISODE_COLUMNS.map(String::from));
        let mut rows = crate::csv::Table::new(header);
        for cell in &self.cells {
            let out = self.cell_dir(results_root, cell);
            let set = cell.set.iter().cloned().collect();
            let prefix: Vec<String> = cell
                .set
                .iter()
                .map(|(_, v)| crate::csv::float(*v))
                .collect();
            match self.mode {
                SweepMode::Singles => {
                    let records: Vec<SinglesSeed> = seeds
                        .iter()
                        .map(|&s| out.require_seed(s))
                        .collect::<Result<_, _>>()?;
                    push_singles_rows(&mut rows, &prefix, self.protocol.id(), &records);
                    let mut singles = BTreeMap::new();
                    let mut band = BTreeMap::new();
                    for factor in Factor::UNIVERSE {
                        let key = factor.mask().to_string();
                        let scores: Vec<&SingleScores> =
                            records.iter().filter_map(|r| r.singles.get(&key)).collect();
                        if scores.is_empty() {
                            continue;
                        }
                        let own: Vec<f64> = scores.iter().map(|s| s.own_inverse).collect();
                        let zero: Vec<f64> = scores.iter().map(|s| s.zero_shot).collect();
                        band.insert(
                            key.clone(),
                            [
                                stats::interval(&zero, resamples, first_seed).ci95_bootstrap,
                                stats::interval(&own, resamples, first_seed).ci95_bootstrap,
                            ],
                        );
                        singles.insert(
                            key,
                            SingleCell {
                                zero_shot: stats::mean(&zero),
                                own_inverse: stats::mean(&own),
                                n: scores.len() * episodes,
                            },
                        );
                    }
                    bands.push(band);
                    cells.push(CellSummary {
                        set,
                        singles: Some(singles),
                        arms: None,
                    });
                }
                SweepMode::Arms => {
                    let results: Vec<SeedResult> = seeds
                        .iter()
                        .map(|&s| out.require_seed(s))
                        .collect::<Result<_, _>>()?;
                    let kind = cell.protocol.kind();
                    let summary = Summary::from_seeds(
                        cell.protocol.id(),
                        &cell.protocol.held_out(),
                        &results,
                        cell.protocol.common.bootstrap_resamples,
                        cell.protocol.common.first_seed,
                        kind.decision(),
                    );
                    out.write_summary(&summary)?;
                    crate::csv::push_episode_rows(&mut rows, &prefix, cell.protocol.id(), &results);
                    let arms = summary
                        .arms
                        .iter()
                        .map(|(&arm, a)| {
                            (
                                arm,
                                ArmCell {
                                    success_mean: a.success_mean,
                                    ci95_bootstrap: a.ci95_bootstrap,
                                },
                            )
                        })
                        .collect();
                    cells.push(CellSummary {
                        set,
                        singles: None,
                        arms: Some(arms),
                    });
                }
            }
        }
        let summary = SweepSummary {
            protocol: self.protocol.id().to_string(),
            fields: self.axes.iter().map(|a| a.field.clone()).collect(),
            seeds,
            cells,
        };
        let mut json = serde_json::to_vec_pretty(&summary).expect("sweep summaries serialize");
        json.push(b'\n');
        write_atomic(&dir.join("sweep.json"), &json)?;
        write_atomic(
            &dir.join(crate::csv::RESULTS_CSV),
            rows.to_text().as_bytes(),
        )?;
        write_atomic(
            &dir.join("sweep.md"),
            table_markdown(self, &summary).as_bytes(),
        )?;
        crate::figure::sweep_plot(
            &self.axes,
            self.mode,
            &summary,
            &bands,
            &dir.join("sweep.png"),
        )?;
        // Held-out arms over two fields: also the phase diagram.
        if let Some(diagram) = crate::phase::PhaseDiagram::read(
            &dir,
            &summary,
            self.protocol.kind().decision(),
            resamples,
            first_seed,
        )? {
            crate::figure::phase_diagram(&diagram, &dir.join("phase.png"))?;
        }
        Ok(summary)
    }
}

/// A singles sweep's rows of `results.csv`: its seed records keep each single's rates, so a
/// row per seed, single and arm (`zero_shot`, `own_inverse`), the rate in `success`
/// ([`crate::csv::EPISODE_COLUMNS`]).
fn push_singles_rows(
    table: &mut crate::csv::Table,
    prefix: &[String],
    protocol: &str,
    records: &[SinglesSeed],
) {
    for record in records {
        for factor in Factor::UNIVERSE {
            let mix = factor.mask().to_string();
            let Some(scores) = record.singles.get(&mix) else {
                continue;
            };
            for (arm, rate) in [
                (ArmKind::ZeroShot.key(), scores.zero_shot),
                ("own_inverse", scores.own_inverse),
            ] {
                let mut row = prefix.to_vec();
                row.extend([
                    protocol.to_string(),
                    record.seed.to_string(),
                    arm.to_string(),
                    mix.clone(),
                    String::new(),
                    String::new(),
                    crate::csv::float(rate),
                    String::new(),
                ]);
                table.push(row);
            }
        }
    }
}

/// A cell's swept values, in field order: the first columns of its row.
fn set_values(summary: &SweepSummary, cell: &CellSummary) -> Vec<String> {
    summary
        .fields
        .iter()
        .map(|f| format!("{}", cell.set[f]))
        .collect()
}

/// `sweep.md`: one row per cell.
pub fn table_markdown(sweep: &Sweep, summary: &SweepSummary) -> String {
    let mut out = format!(
        "# Sweep `{}` of {} ({} seeds: {}..{})\n\n",
        sweep.name,
        summary.protocol,
        summary.seeds.len(),
        summary.seeds.first().copied().unwrap_or(0),
        summary.seeds.last().map_or(0, |s| s + 1),
    );
    let mut header: Vec<String> = summary.fields.clone();
    match sweep.mode {
        SweepMode::Singles => {
            out += &format!(
                "Each single's zero shot and own inverse, mean over seeds; rule: {} (met: ✓).\n\n",
                calibration_rule_text()
            );
            let singles = single_names(summary);
            for s in &singles {
                header.push(format!("{s} zero"));
                header.push(format!("{s} own"));
                header.push(format!("{s} rule"));
            }
            out += &row(&header);
            out += &row(&vec!["---".to_string(); header.len()]);
            for cell in &summary.cells {
                let mut r = set_values(summary, cell);
                for s in &singles {
                    let c = &cell.singles.as_ref().expect("singles mode")[s];
                    let met = SingleScores {
                        zero_shot: c.zero_shot,
                        own_inverse: c.own_inverse,
                    }
                    .meets_rule();
                    r.push(format!("{:.2}", c.zero_shot));
                    r.push(format!("{:.2}", c.own_inverse));
                    r.push(if met { "✓" } else { "" }.to_string());
                }
                out += &row(&r);
            }
        }
        SweepMode::Arms => {
            out += "Mean held-out success per arm over seeds, with its 95% bootstrap interval.\n\n";
            let arms: Vec<ArmKind> = summary
                .cells
                .first()
                .and_then(|c| c.arms.as_ref())
                .map(|a| a.keys().copied().collect())
                .unwrap_or_default();
            header.extend(arms.iter().map(|a| a.key().to_string()));
            out += &row(&header);
            out += &row(&vec!["---".to_string(); header.len()]);
            for cell in &summary.cells {
                let mut r = set_values(summary, cell);
                for a in &arms {
                    let c = &cell.arms.as_ref().expect("arms mode")[a];
                    r.push(format!(
                        "{:.2} [{:.2}, {:.2}]",
                        c.success_mean, c.ci95_bootstrap[0], c.ci95_bootstrap[1]
                    ));
                }
                out += &row(&r);
            }
        }
    }
    out
}

fn row(cells: &[String]) -> String {
    format!("| {} |\n", cells.join(" | "))
}
