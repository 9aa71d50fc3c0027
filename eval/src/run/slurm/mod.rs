//! The Slurm backend (DESIGN §11): a run's pending units as one job array, and a dependent
//! job that merges.
//!
//! A *submission* is a folder `<run>/slurm/<n>/` holding `submission.json` (the
//! [`WorkSpec`], the results root, the units in array order, the options and, once
//! submitted, the job ids), the two batch scripts and `logs/` (one file per array task and
//! one for the merge). Array task `i` runs `csa unit --submission … --index i`, which rebuilds
//! the [`Work`] and computes units `i·N .. i·N+N` through [`Work::compute`], the same code a
//! local run calls; the merge job runs `csa merge --submission …`, i.e. [`Work::merge`]. So
//! a run's outputs are byte-identical to a local run's.
//!
//! The merge job depends on the array with `afterany`: with `afterok` it would stay pending
//! forever once one task failed (`../shared/facts/slurm_single_node.md` §5), and the merge
//! itself fails, naming the units, when a seed file is missing. Waiting polls `squeue -t all`
//! at the caller's interval (`csa --poll-interval`, 10 s by default), never `sbatch --wait`, which returns 0 for a job that never ran and hangs
//! on a dependency that cannot be met (same sheet). A resubmission only carries the units
//! whose seed files are missing.

use std::path::Path;

use super::work::{Merged, Unit, Work, WorkSpec};
use crate::EvalError;
pub use crate::protocol::SlurmOptions;
use crate::results::write_atomic;

mod queue;
mod submission;

pub(crate) use queue::unit_states;
pub use queue::{JobLine, query, wait};
use queue::{parsable_id, slurm_command};
pub use submission::{Prepared, Submission, SubmittedUnit};

/// What [`prepare`] found and wrote.
#[derive(Debug)]
pub struct Preparation {
    pub work: Work,
    /// The new submission, if any unit needs one.
    pub prepared: Option<Prepared>,
    /// Units without seed files that earlier submissions still have queued or running:
    /// left to them, not submitted again.
    pub still_active: usize,
}

/// Largest array a submission makes (Slurm's default `MaxArraySize` is 1001).
const MAX_ARRAY_TASKS: usize = 1000;

/// Prepares the run folder and, if any unit's seed file is missing (and no earlier
/// submission still has it queued or running), a new submission folder for exactly those
/// units: `submission.json` and both batch scripts. Without one, every unit is done (then
/// only the merge is left, which [`Work::merge`] does in place) or still active.
pub fn prepare(
    spec: &WorkSpec,
    results_root: &Path,
    fresh: bool,
    options: &SlurmOptions,
    csa: &Path,
) -> Result<Preparation, EvalError> {
    let spec = spec.clone().absolute()?;
    let work = spec.build()?;
    options.validate(|field, reason| work.protocol().bad(field, reason))?;
    let results = std::path::absolute(results_root).map_err(EvalError::io(results_root))?;
    work.prepare(&results, fresh)?;
    let run_dir = work.dir(&results);
    let active = unit_states(&run_dir).active;
    let (pending, still_active): (Vec<Unit>, Vec<Unit>) =
        work.pending(&results).into_iter().partition(|u| {
            let dir = relative_cell_dir(&work, &results, &run_dir, u.cell);
            !active.contains_key(&(dir, u.seed))
        });
    if pending.is_empty() {
        return Ok(Preparation {
            work,
            prepared: None,
            still_active: still_active.len(),
        });
    }
    let tasks = pending.len().div_ceil(options.units_per_task());
    if tasks > MAX_ARRAY_TASKS {
        return Err(work.protocol().bad(
            "slurm.units_per_task",
            format!(
                "{} units in {tasks} array tasks is more than the {MAX_ARRAY_TASKS} a Slurm \
                 array takes by default; raise --units-per-task to at least {}",
                pending.len(),
                pending.len().div_ceil(MAX_ARRAY_TASKS)
            ),
        ));
    }
    let slurm_dir = run_dir.join("slurm");
    let n = next_submission(&slurm_dir)?;
    let dir = slurm_dir.join(n.to_string());
    let units = pending
        .iter()
        .map(|&u| SubmittedUnit {
            cell: u.cell,
            seed: u.seed,
            dir: relative_cell_dir(&work, &results, &run_dir, u.cell),
        })
        .collect();
    let csa = std::path::absolute(csa).map_err(EvalError::io(csa))?;
    let cwd = std::env::current_dir().map_err(EvalError::io("."))?;
    for path in [&csa, &dir, &cwd] {
        script_safe(path)?;
    }
    let submission = Submission {
        work: spec,
        results,
        units,
        units_per_task: options.units_per_task(),
        options: options.clone(),
        csa,
        array_job: None,
        merge_job: None,
    };
    let prepared = Prepared { dir, submission };
    // Slurm does not create the -o directory: a task whose log folder is missing fails to
    // launch without a trace outside slurmd's log.
    std::fs::create_dir_all(prepared.logs()).map_err(EvalError::io(prepared.logs()))?;
    prepared.submission.write(&prepared.file())?;
    let name = format!(
        "csa:{}",
        run_dir
            .strip_prefix(&prepared.submission.results)
            .unwrap_or(&run_dir)
            .display()
    );
    write_atomic(
        &prepared.array_script(),
        array_script(&prepared, &name, &cwd).as_bytes(),
    )?;
    write_atomic(
        &prepared.merge_script(),
        merge_script(&prepared, &name, &cwd).as_bytes(),
    )?;
    Ok(Preparation {
        work,
        prepared: Some(prepared),
        still_active: still_active.len(),
    })
}

/// `#SBATCH` lines are split at whitespace, cut at `#` and expand `%`: a path the scripts
/// name must have none of them (nor quotes).
fn script_safe(path: &Path) -> Result<(), EvalError> {
    let text = path.display().to_string();
    match text
        .chars()
        .find(|c| c.is_whitespace() || "#%\"'\\".contains(*c))
    {
        Some(c) => Err(EvalError::Slurm(format!(
            "{text}: the batch scripts cannot name a path containing {c:?}; use a results \
             folder and checkout without whitespace, #, %, quotes or backslashes"
        ))),
        None => Ok(()),
    }
}

fn relative_cell_dir(work: &Work, results: &Path, run_dir: &Path, cell: usize) -> String {
    let dir = work.cell_results(results, cell).path().to_path_buf();
    match dir.strip_prefix(run_dir) {
        Ok(rel) if rel.as_os_str().is_empty() => ".".to_string(),
        Ok(rel) => rel.display().to_string(),
        Err(_) => dir.display().to_string(),
    }
}

/// `1` for the first submission of a run, then one more than the highest so far.
fn next_submission(slurm_dir: &Path) -> Result<u64, EvalError> {
    let mut highest = 0;
    match std::fs::read_dir(slurm_dir) {
        Ok(entries) => {
            for entry in entries {
                let entry = entry.map_err(EvalError::io(slurm_dir))?;
                if let Some(n) = entry
                    .file_name()
                    .to_str()
                    .and_then(|s| s.parse::<u64>().ok())
                {
                    highest = highest.max(n);
                }
            }
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => return Err(EvalError::io(slurm_dir)(e)),
    }
    Ok(highest + 1)
}

/// A shell word: single quotes, with embedded single quotes escaped.
fn quote(path: &Path) -> String {
    format!("'{}'", path.display().to_string().replace('\'', r"'\''"))
}

fn sbatch_lines(options: &SlurmOptions, cpus: usize) -> String {
    let mut lines = format!("#SBATCH --cpus-per-task={cpus}\n");
    for (flag, value) in [
        ("partition", &options.partition),
        ("time", &options.time),
        ("mem", &options.mem),
    ] {
        if let Some(v) = value {
            lines += &format!("#SBATCH --{flag}={v}\n");
        }
    }
    for e in &options.extra {
        lines += &format!("#SBATCH {e}\n");
    }
    lines
}

fn array_script(p: &Prepared, name: &str, cwd: &Path) -> String {
    let s = &p.submission;
    format!(
        "#!/usr/bin/env bash\n\
         # Written by csa's Slurm backend. Array task i computes units i*{per} .. i*{per}+{last}\n\
         # of submission.json ({units} units) through `csa unit`, the code a local run calls.\n\
         #SBATCH --job-name={name}\n\
         #SBATCH --array=0-{max}\n\
         #SBATCH --output={logs}/unit_%A_%a.log\n\
         #SBATCH --chdir={cwd}\n\
         {lines}\
         set -euo pipefail\n\
         exec {csa} unit --submission {file} --index \"$SLURM_ARRAY_TASK_ID\" \
         --threads \"${{SLURM_CPUS_PER_TASK:-1}}\"\n",
        per = s.units_per_task,
        last = s.units_per_task - 1,
        units = s.units.len(),
        max = s.tasks() - 1,
        logs = p.logs().display(),
        cwd = cwd.display(),
        lines = sbatch_lines(&s.options, s.options.cpus_per_task()),
        csa = quote(&s.csa),
        file = quote(&p.file()),
    )
}

fn merge_script(p: &Prepared, name: &str, cwd: &Path) -> String {
    let s = &p.submission;
    // The merge is cheap: one CPU, whatever the tasks asked for.
    format!(
        "#!/usr/bin/env bash\n\
         # Written by csa's Slurm backend: after the array (afterany), merges every seed\n\
         # file into the run's outputs, or fails naming the units still missing.\n\
         #SBATCH --job-name={name}:merge\n\
         #SBATCH --output={logs}/merge_%j.log\n\
         #SBATCH --chdir={cwd}\n\
         {lines}\
         set -euo pipefail\n\
         exec {csa} merge --submission {file}\n",
        logs = p.logs().display(),
        cwd = cwd.display(),
        lines = sbatch_lines(&s.options, 1),
        csa = quote(&s.csa),
        file = quote(&p.file()),
    )
}

/// Submits the array, then the merge job after it (`afterany`), and records both ids in
/// `submission.json`. Returns `(array, merge)`.
pub fn submit(prepared: &mut Prepared) -> Result<(String, String), EvalError> {
    let array_script = prepared.array_script().display().to_string();
    let array = parsable_id(&slurm_command("sbatch", &["--parsable", &array_script])?);
    // Recorded at once, so `csa status` and a rerun see the array even if the merge's
    // submission fails.
    prepared.submission.array_job = Some(array.clone());
    prepared.submission.write(&prepared.file())?;
    let dependency = format!("--dependency=afterany:{array}");
    let merge_script = prepared.merge_script().display().to_string();
    let merge = match slurm_command("sbatch", &["--parsable", &dependency, &merge_script]) {
        Ok(out) => parsable_id(&out),
        Err(e) => {
            let cancelled = slurm_command("scancel", &[&array]).is_ok();
            return Err(EvalError::Slurm(format!(
                "the merge job could not be submitted after array job {array} ({}): {e}",
                if cancelled {
                    "which was cancelled"
                } else {
                    "which could not be cancelled: `scancel` it"
                }
            )));
        }
    };
    prepared.submission.merge_job = Some(merge.clone());
    prepared.submission.write(&prepared.file())?;
    Ok((array, merge))
}

/// `csa unit`: array task `index` of a submission computes its units (on the caller's rayon
/// pool). Any failure fails the task, after the task's other units ran.
pub fn run_task(submission: &Path, index: usize) -> Result<Vec<Unit>, EvalError> {
    let s = Submission::read(submission)?;
    if index >= s.tasks() {
        return Err(EvalError::Slurm(format!(
            "{}: task index {index} out of range (the array has {} tasks)",
            submission.display(),
            s.tasks()
        )));
    }
    let work = s.work.build()?;
    // The config must still be the one the folder was prepared from.
    work.prepare(&s.results, false)?;
    let units: Vec<Unit> = s
        .task_units(index)
        .iter()
        .map(|u| Unit {
            cell: u.cell,
            seed: u.seed,
        })
        .collect();
    use rayon::prelude::*;
    let failed: Vec<String> = units
        .par_iter()
        .filter_map(|&u| {
            // A unit a resubmission or another task already finished is not recomputed.
            if work.is_done(&s.results, u) {
                return None;
            }
            work.compute(&s.results, u)
                .err()
                .map(|e| format!("{}: {}", work.label(u), crate::error_chain(&e)))
        })
        .collect();
    if failed.is_empty() {
        Ok(units)
    } else {
        Err(EvalError::UnitsFailed {
            dir: work.dir(&s.results),
            failed,
        })
    }
}

/// `csa merge`: the merge job.
pub fn merge(submission: &Path) -> Result<(Work, Merged), EvalError> {
    let s = Submission::read(submission)?;
    let work = s.work.build()?;
    work.prepare(&s.results, false)?;
    let merged = work.merge(&s.results)?;
    Ok((work, merged))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn squeue_lines_read_their_task_index_and_end_state() {
        let line = |id: &str, state: &str| JobLine {
            id: id.into(),
            state: state.into(),
            reason: "None".into(),
        };
        assert_eq!(line("12_3", "FAILED").task_indices(), [3]);
        assert_eq!(line("12_[4-7]", "PENDING").task_indices(), [4, 5, 6, 7]);
        assert_eq!(line("12_[1,3-4%2]", "PENDING").task_indices(), [1, 3, 4]);
        assert!(line("13", "COMPLETED").task_indices().is_empty());
        assert!(line("12_[4-7]", "PENDING").active());
        assert!(!line("12_3", "FAILED").active());
        assert!(!line("12_3", "CANCELLED").active());
        assert_eq!(parsable_id("42;cluster\n"), "42");
    }

    #[test]
    fn options_from_flags_override_the_config_and_bad_ones_name_the_field() {
        let table = SlurmOptions {
            partition: Some("cpu".into()),
            units_per_task: Some(4),
            extra: vec!["--qos=short".into()],
            ..SlurmOptions::default()
        };
        let flags = SlurmOptions {
            partition: Some("debug".into()),
            extra: vec!["--account=lab".into()],
            ..SlurmOptions::default()
        };
        let both = table.overridden_by(&flags);
        assert_eq!(both.partition.as_deref(), Some("debug"));
        assert_eq!(both.units_per_task, Some(4));
        assert_eq!(both.extra, ["--qos=short", "--account=lab"]);
        let bad = |field: &str, reason: String| EvalError::Slurm(format!("{field}: {reason}"));
        assert!(both.validate(bad).is_ok());
        for (options, field) in [
            (
                SlurmOptions {
                    units_per_task: Some(0),
                    ..SlurmOptions::default()
                },
                "slurm.units_per_task",
            ),
            (
                SlurmOptions {
                    extra: vec!["qos=short".into()],
                    ..SlurmOptions::default()
                },
                "slurm.extra[0]",
            ),
            (
                SlurmOptions {
                    time: Some("1:00\n#SBATCH --x".into()),
                    ..SlurmOptions::default()
                },
                "slurm.time",
            ),
            (
                SlurmOptions {
                    extra: vec!["--comment=a b".into()],
                    ..SlurmOptions::default()
                },
                "slurm.extra[0]",
            ),
        ] {
            let err = options.validate(bad).unwrap_err().to_string();
            assert!(err.contains(field), "{err}");
        }
    }

    #[test]
    fn array_tasks_split_the_units_in_chunks() {
        let s = Submission {
            work: WorkSpec::Run {
                config: "c.toml".into(),
                quick: false,
                seeds: None,
            },
            results: "/r".into(),
            units: (0..5)
                .map(|seed| SubmittedUnit {
                    cell: 0,
                    seed,
                    dir: ".".into(),
                })
                .collect(),
            units_per_task: 2,
            options: SlurmOptions::default(),
            csa: "/bin/csa".into(),
            array_job: None,
            merge_job: None,
        };
        assert_eq!(s.tasks(), 3);
        let seeds = |i| s.task_units(i).iter().map(|u| u.seed).collect::<Vec<_>>();
        assert_eq!(seeds(0), [0, 1]);
        assert_eq!(seeds(2), [4]);
        assert!(seeds(3).is_empty());
    }
}
