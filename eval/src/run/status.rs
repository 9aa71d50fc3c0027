//! `csa status`: every unit of a run folder and its state, whichever backend ran it.

use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::EvalError;
use crate::results::ResultsDir;

/// The state of one unit, as `csa status` reports it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum UnitState {
    Done,
    /// Queued or running on Slurm (its state and task).
    Active(String),
    /// Its recorded error, or the Slurm end state of its task.
    Failed(String),
    Missing,
}

/// One unit in `csa status`: its folder relative to the run folder (`.` or
/// `cells/<cell>`), the seed, its state.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct UnitStatus {
    pub dir: String,
    pub seed: u64,
    pub state: UnitState,
}

/// `csa status RUN_DIR`: every unit of a run folder (a protocol run or a sweep), whichever
/// backend ran it. The units come from the folder itself: each cell's `config.toml` names
/// its seeds; `seeds/<n>.json` is done, `failed/<n>.txt` failed; the run's Slurm
/// submissions add queued, running and killed tasks ([`super::slurm`]).
pub fn status(run_dir: &Path) -> Result<Vec<UnitStatus>, EvalError> {
    let mut cells: Vec<(String, PathBuf)> = Vec::new();
    if run_dir.join("config.toml").is_file() {
        cells.push((".".into(), run_dir.to_path_buf()));
    } else {
        let dir = run_dir.join("cells");
        let entries = std::fs::read_dir(&dir).map_err(|_| EvalError::Config {
            file: run_dir.to_path_buf(),
            field: "(run folder)".into(),
            reason: "holds no run: neither config.toml nor cells/*/config.toml".into(),
        })?;
        for entry in entries {
            let path = entry.map_err(EvalError::io(&dir))?.path();
            if path.join("config.toml").is_file() {
                let name = path.file_name().map(|n| n.to_string_lossy().into_owned());
                cells.push((format!("cells/{}", name.unwrap_or_default()), path));
            }
        }
        cells.sort();
    }
    let slurm = super::slurm::unit_states(run_dir);
    let mut out = Vec::new();
    for (name, path) in cells {
        let config = path.join("config.toml");
        let text = std::fs::read_to_string(&config).map_err(EvalError::io(&config))?;
        let table: toml::Table =
            toml::from_str(&text).map_err(EvalError::encode(&config, "unreadable run config"))?;
        let int = |key: &str| table.get(key).and_then(toml::Value::as_integer);
        let (Some(n), first) = (int("n_seeds"), int("first_seed").unwrap_or(0)) else {
            return Err(EvalError::Config {
                file: config,
                field: "n_seeds".into(),
                reason: "missing: not a run's recorded config".into(),
            });
        };
        let dir = ResultsDir::at(&path);
        for seed in (first..first + n).map(|s| s as u64) {
            let key = (name.clone(), seed);
            let state = if dir.has_seed(seed) {
                UnitState::Done
            } else if let Some(a) = slurm.active.get(&key) {
                UnitState::Active(a.clone())
            } else if let Some(e) = dir.failure(seed) {
                UnitState::Failed(e)
            } else if let Some(e) = slurm.ended.get(&key) {
                UnitState::Failed(e.clone())
            } else {
                UnitState::Missing
            };
            out.push(UnitStatus {
                dir: name.clone(),
                seed,
                state,
            });
        }
    }
    Ok(out)
}
