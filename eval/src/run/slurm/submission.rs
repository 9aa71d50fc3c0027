//! A submission's record (`<run>/slurm/<n>/submission.json`: the work spec, the results
//! root, the units in array order, the options and the job ids) and its folder.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::EvalError;
pub use crate::protocol::SlurmOptions;
use crate::results::write_atomic;
use crate::run::work::WorkSpec;

/// One unit of a submission, and the folder its seed file goes to, relative to the run
/// folder (`.` for a protocol run, `cells/<cell>` for a sweep).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SubmittedUnit {
    pub cell: usize,
    pub seed: u64,
    pub dir: String,
}

/// `submission.json`: everything an array task needs to rebuild its units.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Submission {
    pub work: WorkSpec,
    /// The results root, absolute.
    pub results: PathBuf,
    /// In array order: task `i` computes `units[i·N .. i·N+N]`, `N = units_per_task`.
    pub units: Vec<SubmittedUnit>,
    pub units_per_task: usize,
    pub options: SlurmOptions,
    /// The `csa` binary the tasks run.
    pub csa: PathBuf,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub array_job: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub merge_job: Option<String>,
}

impl Submission {
    /// Array tasks: one per `units_per_task` units.
    pub fn tasks(&self) -> usize {
        self.units.len().div_ceil(self.units_per_task)
    }

    /// The units array task `index` computes.
    pub fn task_units(&self, index: usize) -> &[SubmittedUnit] {
        let start = (index * self.units_per_task).min(self.units.len());
        let end = (start + self.units_per_task).min(self.units.len());
        &self.units[start..end]
    }

    pub fn read(path: &Path) -> Result<Submission, EvalError> {
        let bytes = std::fs::read(path).map_err(EvalError::io(path))?;
        serde_json::from_slice(&bytes).map_err(EvalError::encode(path, "unreadable submission"))
    }

    pub(super) fn write(&self, path: &Path) -> Result<(), EvalError> {
        let mut json = serde_json::to_vec_pretty(self).expect("submissions serialize");
        json.push(b'\n');
        write_atomic(path, &json)
    }
}

/// A submission folder, written but perhaps not yet submitted.
#[derive(Debug, Clone)]
pub struct Prepared {
    /// `<run>/slurm/<n>/`.
    pub dir: PathBuf,
    pub submission: Submission,
}

impl Prepared {
    pub fn file(&self) -> PathBuf {
        self.dir.join("submission.json")
    }

    pub fn array_script(&self) -> PathBuf {
        self.dir.join("array.sbatch")
    }

    pub fn merge_script(&self) -> PathBuf {
        self.dir.join("merge.sbatch")
    }

    pub fn logs(&self) -> PathBuf {
        self.dir.join("logs")
    }

    /// The log file of array task `index` of job `array`.
    pub fn task_log(&self, array: &str, index: usize) -> PathBuf {
        self.logs().join(format!("unit_{array}_{index}.log"))
    }
}
