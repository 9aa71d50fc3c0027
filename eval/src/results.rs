//! The results folder of one protocol run (DESIGN §8): resolved config, per-seed files written
//! atomically (a rerun resumes from them), summary, table and figures.

use std::path::{Path, PathBuf};

use crate::EvalError;
use crate::summary::{SeedResult, Summary};

/// `results/<protocol>/<run>/`.
#[derive(Debug, Clone)]
pub struct ResultsDir {
    root: PathBuf,
}

/// Writes through a temporary file and a rename, so that an interrupted run never leaves a
/// half-written file that a resume would trust.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), EvalError> {
    use std::sync::atomic::{AtomicU64, Ordering};
    static WRITES: AtomicU64 = AtomicU64::new(0);
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(EvalError::io(dir))?;
    }
    // Unique per process and write: two writers of one file (two processes on a shared
    // folder, or threads) never share a temporary file.
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(format!(
        ".{}.{}.tmp",
        std::process::id(),
        WRITES.fetch_add(1, Ordering::Relaxed)
    ));
    let tmp = path.with_file_name(name);
    std::fs::write(&tmp, bytes).map_err(EvalError::io(&tmp))?;
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        EvalError::io(path)(e)
    })
}

impl ResultsDir {
    pub fn new(results_root: &Path, protocol: &str, run: &str) -> ResultsDir {
        ResultsDir {
            root: results_root.join(protocol).join(run),
        }
    }

    /// The run folder at `path` itself.
    pub fn at(path: &Path) -> ResultsDir {
        ResultsDir {
            root: path.to_path_buf(),
        }
    }

    pub fn path(&self) -> &Path {
        &self.root
    }

    fn seed_path(&self, seed: u64) -> PathBuf {
        self.root.join("seeds").join(format!("{seed}.json"))
    }

    /// Writes the resolved config. If one is already there and differs, the folder holds
    /// another configuration's seeds and resuming from them would mix results: that is an
    /// error unless `fresh` clears the folder first.
    pub fn prepare(&self, config_toml: &str, fresh: bool) -> Result<(), EvalError> {
        let config_path = self.root.join("config.toml");
        if fresh && self.root.exists() {
            std::fs::remove_dir_all(&self.root).map_err(EvalError::io(&self.root))?;
        }
        if let Ok(existing) = std::fs::read_to_string(&config_path) {
            if existing != config_toml {
                return Err(EvalError::StaleResults { path: config_path });
            }
            return Ok(());
        }
        write_atomic(&config_path, config_toml.as_bytes())
    }
    /// A seed file a merge requires: missing is an error naming the seed.
    pub fn require_seed<T: serde::de::DeserializeOwned>(&self, seed: u64) -> Result<T, EvalError> {
        self.load_seed(seed)?
            .ok_or_else(|| EvalError::UnitsMissing {
                dir: self.path().to_path_buf(),
                units: vec![format!("seed {seed}")],
            })
    }

    /// A seed computed by an earlier (possibly interrupted) run of the same config: a
    /// protocol's [`SeedResult`], or a sweep cell's single-factor table.
    pub fn load_seed<T: serde::de::DeserializeOwned>(
        &self,
        seed: u64,
    ) -> Result<Option<T>, EvalError> {
        let path = self.seed_path(seed);
        match std::fs::read(&path) {
            Ok(bytes) => serde_json::from_slice(&bytes)
                .map(Some)
                .map_err(|source| EvalError::UnreadableSeed { path, source }),
            Err(err) if err.kind() == std::io::ErrorKind::NotFound => Ok(None),
            Err(err) => Err(EvalError::io(path)(err)),
        }
    }

    /// Whether a unit wrote `seeds/<seed>.json`.
    pub fn has_seed(&self, seed: u64) -> bool {
        self.seed_path(seed).is_file()
    }

    fn failure_path(&self, seed: u64) -> PathBuf {
        self.root.join("failed").join(format!("{seed}.txt"))
    }

    /// Records why a seed failed (`failed/<seed>.txt`), for `csa status`.
    pub fn write_failure(&self, seed: u64, error: &str) -> Result<(), EvalError> {
        write_atomic(&self.failure_path(seed), format!("{error}\n").as_bytes())
    }

    /// Removes a seed's failure record, if any.
    pub fn clear_failure(&self, seed: u64) -> Result<(), EvalError> {
        let path = self.failure_path(seed);
        match std::fs::remove_file(&path) {
            Err(err) if err.kind() != std::io::ErrorKind::NotFound => Err(EvalError::io(path)(err)),
            _ => Ok(()),
        }
    }

    /// The recorded error of a failed seed.
    pub fn failure(&self, seed: u64) -> Option<String> {
        std::fs::read_to_string(self.failure_path(seed))
            .ok()
            .map(|t| t.trim_end().to_string())
    }

    pub fn write_seed(&self, result: &SeedResult) -> Result<(), EvalError> {
        self.write_seed_as(result.seed, result)
    }

    /// Writes any per-seed record (atomically, like [`ResultsDir::write_seed`]).
    pub fn write_seed_as<T: serde::Serialize>(
        &self,
        seed: u64,
        value: &T,
    ) -> Result<(), EvalError> {
        let json = serde_json::to_vec_pretty(value).expect("seed records serialize");
        write_atomic(&self.seed_path(seed), &json)
    }

    /// Every seed file of the folder as a [`SeedResult`], seeds ascending.
    pub fn seed_results(&self) -> Result<Vec<SeedResult>, EvalError> {
        let seeds_dir = self.root.join("seeds");
        let mut seeds: Vec<u64> = Vec::new();
        for entry in std::fs::read_dir(&seeds_dir).map_err(EvalError::io(&seeds_dir))? {
            let name = entry.map_err(EvalError::io(&seeds_dir))?.file_name();
            // `<n>.json` only: not the temporary files of a write in progress.
            if let Some(seed) = name
                .to_str()
                .and_then(|n| n.strip_suffix(".json"))
                .and_then(|n| n.parse().ok())
            {
                seeds.push(seed);
            }
        }
        seeds.sort_unstable();
        seeds.into_iter().map(|s| self.require_seed(s)).collect()
    }

    /// Writes `summary.json`, `table.md` and `results.csv`, the summary's episodes in long
    /// format ([`crate::csv::results_table`]), read from the folder's seed files: the
    /// summary's own seeds, since a folder holds one configuration's seeds
    /// ([`ResultsDir::prepare`]); a count that differs from the summary's is an error.
    pub fn write_summary(&self, summary: &Summary) -> Result<(), EvalError> {
        let seeds = self.seed_results()?;
        if seeds.len() != summary.n_seeds {
            return Err(EvalError::StaleResults {
                path: self.root.join("seeds"),
            });
        }
        let mut json = serde_json::to_vec_pretty(summary).expect("summaries serialize");
        json.push(b'\n');
        write_atomic(&self.root.join("summary.json"), &json)?;
        write_atomic(
            &self.root.join("table.md"),
            summary.table_markdown().as_bytes(),
        )?;
        write_atomic(
            &self.root.join(crate::csv::RESULTS_CSV),
            crate::csv::results_table(&summary.protocol, &seeds)
                .to_text()
                .as_bytes(),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeMap;

    #[test]
    fn seeds_round_trip_and_a_changed_config_is_refused() {
        let tmp = std::env::temp_dir().join(format!("csa-results-test-{}", std::process::id()));
        let dir = ResultsDir::new(&tmp, "proto", "main");
        dir.prepare("a = 1\n", true).unwrap();
        assert_eq!(dir.load_seed::<SeedResult>(3).unwrap(), None);
        // Regression: serde_json's default float parser is not correctly rounded, so a
        // resumed run read a value such as 0.00010000000000000002 back one ULP off, and its
        // summary differed from the uninterrupted run's.
        let hard = 1e-4 * (1.0 + f64::EPSILON);
        let r = SeedResult {
            seed: 3,
            success: BTreeMap::new(),
            diverged: vec!["x".into()],
            extras: BTreeMap::from([
                ("mix".into(), 0.5),
                ("ridge".into(), hard),
                ("third".into(), 0.1 + 0.2),
            ]),
            episodes: BTreeMap::from([(
                csa_core::ArmKind::Compose,
                BTreeMap::from([(
                    csa_core::Mask::OBS_DYNAMICS,
                    vec![crate::summary::EpisodeRecord {
                        start: 7,
                        success: true,
                        steps: 41,
                    }],
                )]),
            )]),
        };
        dir.write_seed(&r).unwrap();
        assert_eq!(dir.load_seed(3).unwrap(), Some(r));
        dir.prepare("a = 1\n", false).unwrap();
        assert!(matches!(
            dir.prepare("a = 2\n", false),
            Err(EvalError::StaleResults { .. })
        ));
        std::fs::remove_dir_all(&tmp).unwrap();
    }
}
