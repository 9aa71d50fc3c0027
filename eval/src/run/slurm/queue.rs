//! Asking Slurm: running its client commands, reading `squeue`/`sacct` lines, waiting for a
//! submission's jobs (polling at the caller's interval), and which units of a run folder are
//! queued or running.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use super::submission::{Prepared, Submission};
use crate::EvalError;
use crate::results::ResultsDir;

/// Runs a Slurm client command and returns its stdout; a failure names the command.
pub(super) fn slurm_command(program: &str, args: &[&str]) -> Result<String, EvalError> {
    let out = Command::new(program).args(args).output().map_err(|e| {
        EvalError::Slurm(format!(
            "cannot run {program} ({e}); is slurm-client installed and on PATH?"
        ))
    })?;
    if !out.status.success() {
        return Err(EvalError::Slurm(format!(
            "{program} {} failed ({}): {}",
            args.join(" "),
            out.status,
            String::from_utf8_lossy(&out.stderr).trim()
        )));
    }
    Ok(String::from_utf8_lossy(&out.stdout).trim().to_string())
}

/// `sbatch --parsable` prints `id` or `id;cluster`.
pub(super) fn parsable_id(out: &str) -> String {
    out.split(';').next().unwrap_or(out).trim().to_string()
}

/// One line of `squeue -h -t all -j IDS -o '%i %T %r'`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct JobLine {
    /// `12`, `12_3` (an array task) or `12_[4-7]` (array tasks not started yet).
    pub id: String,
    pub state: String,
    pub reason: String,
}

impl JobLine {
    /// Still queued or running: not an end state.
    pub fn active(&self) -> bool {
        matches!(
            self.state.as_str(),
            "PENDING"
                | "RUNNING"
                | "CONFIGURING"
                | "COMPLETING"
                | "SUSPENDED"
                | "REQUEUED"
                | "REQUEUE_HOLD"
                | "REQUEUE_FED"
                | "RESIZING"
                | "SIGNALING"
                | "STAGE_OUT"
                | "STOPPED"
                | "RESV_DEL_HOLD"
        )
    }

    /// The array task indices a line stands for: `12_3` is task 3; `12_[4-7]` and
    /// `12_[1,3-5%2]` (tasks not started yet, with a throttle) are several; a job that is
    /// not an array task has none.
    pub fn task_indices(&self) -> Vec<usize> {
        let Some((_, tasks)) = self.id.split_once('_') else {
            return Vec::new();
        };
        if let Ok(i) = tasks.parse() {
            return vec![i];
        }
        let list = tasks.trim_start_matches('[').trim_end_matches(']');
        let list = list.split('%').next().unwrap_or(list);
        let mut out = Vec::new();
        for part in list.split(',') {
            let (a, b) = part.split_once('-').unwrap_or((part, part));
            if let (Ok(a), Ok(b)) = (a.trim().parse::<usize>(), b.trim().parse::<usize>()) {
                out.extend(a..=b);
            }
        }
        out
    }
}

/// The jobs Slurm still knows of among `ids` (finished ones for `MinJobAge` seconds). `None`
/// when it knows none of them any more.
pub fn query(ids: &[&str]) -> Result<Option<Vec<JobLine>>, EvalError> {
    let joined = ids.join(",");
    let out = Command::new("squeue")
        .args(["-h", "-t", "all", "-j", &joined, "-o", "%i %T %r"])
        .output()
        .map_err(|e| {
            EvalError::Slurm(format!(
                "cannot run squeue ({e}); is slurm-client installed?"
            ))
        })?;
    let stderr = String::from_utf8_lossy(&out.stderr);
    if !out.status.success() {
        if stderr.contains("Invalid job id") {
            return Ok(None);
        }
        return Err(EvalError::Slurm(format!(
            "squeue -j {joined} failed ({}): {}",
            out.status,
            stderr.trim()
        )));
    }
    let lines: Vec<JobLine> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| {
            let mut parts = l.split_whitespace();
            Some(JobLine {
                id: parts.next()?.to_string(),
                state: parts.next()?.to_string(),
                reason: parts.collect::<Vec<_>>().join(" "),
            })
        })
        .collect();
    Ok((!lines.is_empty()).then_some(lines))
}

/// Waits until the array and the merge job of a submission have ended, polling `squeue`
/// every `poll` (a few failed polls in a row are tolerated; the controller may be busy).
/// Succeeds only if every unit has its seed file and the merge ended `COMPLETED`; otherwise
/// the error names each array task whose units lack seed files (with the last state Slurm
/// showed, each unit's recorded error and the task's log) and the merge job. A job that
/// can never start (`DependencyNeverSatisfied`) ends the wait at once.
/// `progress(finished, tasks)` is called on each poll.
pub fn wait(
    prepared: &Prepared,
    poll: Duration,
    timeout: Option<Duration>,
    progress: &dyn Fn(usize, usize),
) -> Result<(), EvalError> {
    const MAX_FAILED_POLLS: usize = 10;
    let s = &prepared.submission;
    let (Some(array), Some(merge)) = (&s.array_job, &s.merge_job) else {
        return Err(EvalError::Slurm(format!(
            "{} was never submitted",
            prepared.file().display()
        )));
    };
    let tasks = s.tasks();
    let start = Instant::now();
    // The last line Slurm showed for each array task (by index) and for the merge job: a
    // finished task's record can be purged while the merge still runs.
    let mut last_task: BTreeMap<usize, JobLine> = BTreeMap::new();
    let mut last_merge: Option<JobLine> = None;
    let mut failed_polls = 0;
    let mut stuck = None;
    loop {
        match query(&[array, merge]) {
            Ok(Some(lines)) => {
                failed_polls = 0;
                for line in &lines {
                    if line.id == *merge {
                        last_merge = Some(line.clone());
                    } else {
                        for i in line.task_indices() {
                            last_task.insert(i, line.clone());
                        }
                    }
                }
                stuck = lines
                    .iter()
                    .find(|l| l.reason.contains("DependencyNeverSatisfied"))
                    .cloned();
                let finished = last_task.values().filter(|l| !l.active()).count();
                progress(finished, tasks);
                if stuck.is_some() || lines.iter().all(|l| !l.active()) {
                    break;
                }
            }
            // Slurm forgot both jobs: they ended long ago; judge by the files.
            Ok(None) => break,
            Err(e) => {
                failed_polls += 1;
                if failed_polls >= MAX_FAILED_POLLS {
                    return Err(e);
                }
            }
        }
        if let Some(limit) = timeout
            && start.elapsed() >= limit
        {
            return Err(EvalError::Slurm(format!(
                "jobs {array} (array) and {merge} (merge) still not finished after {} s; \
                 they keep running: `squeue -j {array},{merge}`",
                limit.as_secs()
            )));
        }
        std::thread::sleep(poll);
    }
    let run_dir = prepared.dir.parent().and_then(Path::parent);
    let mut problems = Vec::new();
    if let Some(line) = &stuck {
        problems.push(format!(
            "job {} can never start ({}); cancel it with `scancel {}`",
            line.id, line.reason, line.id
        ));
    }
    for index in 0..tasks {
        let lacking: Vec<String> = s
            .task_units(index)
            .iter()
            .filter_map(|u| {
                let dir = ResultsDir::at(&run_dir?.join(&u.dir));
                if dir.has_seed(u.seed) {
                    return None;
                }
                let what = if u.dir == "." {
                    format!("seed {}", u.seed)
                } else {
                    format!("{} seed {}", u.dir, u.seed)
                };
                Some(match dir.failure(u.seed) {
                    Some(e) => format!("{what} ({e})"),
                    None => what,
                })
            })
            .collect();
        if lacking.is_empty() {
            continue;
        }
        let state = last_task.get(&index).map_or_else(
            || "ended without a record left in Slurm".to_string(),
            |l| format!("{} ({})", l.state, l.reason),
        );
        problems.push(format!(
            "array task {array}_{index} {state}: no seed file for {}; log {}",
            lacking.join(", "),
            prepared.task_log(array, index).display()
        ));
    }
    let merge_log = prepared.logs().join(format!("merge_{merge}.log"));
    match &last_merge {
        Some(line) if line.state == "COMPLETED" => {}
        Some(line) => problems.push(format!(
            "merge job {merge} {} ({}); log {}",
            line.state,
            line.reason,
            merge_log.display()
        )),
        None => problems.push(format!(
            "merge job {merge}: Slurm keeps no record of it; see {} or run `csa merge \
             --submission {}`",
            merge_log.display(),
            prepared.file().display()
        )),
    }
    if problems.is_empty() {
        Ok(())
    } else {
        Err(EvalError::Slurm(format!(
            "{} of the jobs of {} did not complete:\n  {}\nrerun the same command to \
             resubmit only the units without seed files",
            problems.len(),
            prepared.file().display(),
            problems.join("\n  ")
        )))
    }
}

/// What Slurm says of a run folder's units (its submissions under `<run>/slurm/`, while
/// Slurm still knows their jobs), keyed by (cell folder, seed): the queued or running ones,
/// and those whose task ended in another state than `COMPLETED`. The latest submission that
/// carried a unit decides.
pub(crate) fn unit_states(run_dir: &Path) -> SlurmView {
    let mut view = SlurmView::default();
    let mut submissions: Vec<(u64, PathBuf)> = std::fs::read_dir(run_dir.join("slurm"))
        .into_iter()
        .flatten()
        .filter_map(|e| {
            let e = e.ok()?;
            let n = e.file_name().to_str()?.parse::<u64>().ok()?;
            Some((n, e.path().join("submission.json")))
        })
        .collect();
    submissions.sort();
    for (_, file) in submissions {
        let Ok(s) = Submission::read(&file) else {
            continue;
        };
        let Some(array) = &s.array_job else { continue };
        let Some(lines) = query(&[array]).unwrap_or(None) else {
            continue;
        };
        for line in lines {
            for i in line.task_indices() {
                for u in s.task_units(i) {
                    let key = (u.dir.clone(), u.seed);
                    view.ended.remove(&key);
                    view.active.remove(&key);
                    if line.active() {
                        view.active
                            .insert(key, format!("{} ({})", line.state, line.id));
                    } else if line.state != "COMPLETED" {
                        view.ended.insert(
                            key,
                            format!("slurm task {} {} ({})", line.id, line.state, line.reason),
                        );
                    }
                }
            }
        }
    }
    view
}

/// See [`unit_states`].
#[derive(Debug, Default)]
pub(crate) struct SlurmView {
    pub active: BTreeMap<(String, u64), String>,
    pub ended: BTreeMap<(String, u64), String>,
}
