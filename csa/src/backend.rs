//! What `csa run` and `csa sweep` share: the backend flags, and the same work run on this
//! machine's threads or as a Slurm job array.

use std::time::Duration;

use anyhow::Context;
use clap::Args;

use crate::args::parse_positive;
use crate::progress::Progress;

/// Seconds between two looks at the Slurm queue while waiting, unless `--poll-interval`.
const POLL_INTERVAL_S: u64 = 10;

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub(crate) enum Backend {
    /// This machine's threads (rayon).
    Local,
    /// A Slurm job array, one task per unit or per --units-per-task units, and a merge job.
    Slurm,
}

#[derive(Debug, Args)]
pub(crate) struct BackendArgs {
    /// Where the units run.
    #[arg(long, value_enum, default_value = "local")]
    pub(crate) backend: Backend,
    /// Slurm: submit the scripts (without it they are written and the commands printed).
    #[arg(long)]
    pub(crate) submit: bool,
    /// Slurm: submit, wait for every job, and fail naming the tasks that did not complete.
    #[arg(long)]
    pub(crate) wait: bool,
    /// Slurm: with --wait, seconds between two looks at the queue (squeue, sacct); 10 if
    /// not given.
    #[arg(long, value_parser = parse_positive)]
    pub(crate) poll_interval: Option<usize>,
    /// Slurm: give up waiting after this many seconds (the jobs keep running).
    #[arg(long, value_parser = parse_positive)]
    pub(crate) wait_timeout: Option<usize>,
    /// Slurm: units per array task (default: the config's [slurm] table, else 1).
    #[arg(long, value_parser = parse_positive)]
    pub(crate) units_per_task: Option<usize>,
    /// Slurm: partition (default: the config's [slurm] table, else the cluster's default).
    #[arg(long)]
    pub(crate) partition: Option<String>,
    /// Slurm: time limit per array task, e.g. 00:30:00.
    #[arg(long)]
    pub(crate) time: Option<String>,
    /// Slurm: CPUs per array task; its units run on that many threads.
    #[arg(long, value_parser = parse_positive)]
    pub(crate) cpus_per_task: Option<usize>,
    /// Slurm: memory per array task, e.g. 2G.
    #[arg(long)]
    pub(crate) mem: Option<String>,
    /// Slurm: a further sbatch option for both scripts, e.g. --sbatch-extra=--qos=short.
    #[arg(long = "sbatch-extra", allow_hyphen_values = true)]
    pub(crate) sbatch_extra: Vec<String>,
}

impl BackendArgs {
    fn slurm_options(&self) -> eval::run::slurm::SlurmOptions {
        eval::run::slurm::SlurmOptions {
            partition: self.partition.clone(),
            time: self.time.clone(),
            cpus_per_task: self.cpus_per_task,
            mem: self.mem.clone(),
            units_per_task: self.units_per_task,
            extra: self.sbatch_extra.clone(),
        }
    }
}

/// Runs `work` on a rayon pool of `threads` workers, or on the global pool (one per core).
pub(crate) fn on_threads<T: Send>(
    threads: Option<usize>,
    work: impl FnOnce() -> T + Send,
) -> anyhow::Result<T> {
    Ok(match threads {
        Some(n) => rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()?
            .install(work),
        None => work(),
    })
}

/// What `csa run` and `csa sweep` share: where results go and which backend runs the units.
pub(crate) struct How<'a> {
    pub(crate) results: &'a std::path::Path,
    pub(crate) fresh: bool,
    pub(crate) threads: Option<usize>,
    pub(crate) json: bool,
    pub(crate) backend: &'a BackendArgs,
}

/// `csa run` and `csa sweep`: the same work, on the chosen backend.
pub(crate) fn execute(spec: &eval::run::work::WorkSpec, how: &How) -> anyhow::Result<()> {
    let verb = match spec {
        eval::run::work::WorkSpec::Run { .. } => "run",
        eval::run::work::WorkSpec::Sweep { .. } => "sweep",
    };
    let context = || format!("csa {verb} {}", spec.config().display());
    match how.backend.backend {
        Backend::Local => {
            let b = how.backend;
            if b.submit
                || b.wait
                || b.wait_timeout.is_some()
                || b.poll_interval.is_some()
                || b.slurm_options() != eval::run::slurm::SlurmOptions::default()
            {
                anyhow::bail!(
                    "--submit, --wait, --wait-timeout, --poll-interval and the Slurm options need \
                     --backend slurm"
                );
            }
            let work = spec.build().with_context(context)?;
            let units = work.units().len();
            let bar = Progress::new(units, "units", run_name(&work, how.results));
            let start = std::time::Instant::now();
            let run = || eval::run::work::run_local(&work, how.results, how.fresh, &|_| bar.inc());
            let report = on_threads(how.threads, run)?.with_context(context)?;
            bar.finish();
            let seconds = start.elapsed().as_secs_f64();
            let per_unit = if report.computed > 0 {
                format!(
                    ", {:.1} s per computed unit",
                    seconds / report.computed as f64
                )
            } else {
                String::new()
            };
            eprintln!(
                "{}: {units} units: {} computed, {} resumed ({seconds:.1} s{per_unit}); wrote {}",
                run_name(&work, how.results),
                report.computed,
                report.resumed,
                report.dir.display()
            );
            if report.resumed > 0 {
                eprintln!(
                    "resumed units were read from their seed files, not recomputed; add --fresh \
                     to recompute every unit"
                );
            }
            print_merged(&work, &report.merged, how.json)
        }
        Backend::Slurm => run_slurm(spec, how).with_context(context),
    }
}

/// `stack-residual/main`, `stack-residual/sweep-<name>`.
pub(crate) fn run_name(work: &eval::run::work::Work, results: &std::path::Path) -> String {
    let dir = work.dir(results);
    dir.strip_prefix(results)
        .unwrap_or(&dir)
        .display()
        .to_string()
}

pub(crate) fn print_merged(
    work: &eval::run::work::Work,
    merged: &eval::run::work::Merged,
    json: bool,
) -> anyhow::Result<()> {
    use eval::run::work::{Merged, Work};
    match (work, merged) {
        (_, Merged::Run(summary)) => {
            if json {
                println!("{}", serde_json::to_string(summary)?);
            } else {
                print!("{}", summary.table_markdown());
            }
        }
        (Work::Sweep(sweep), Merged::Sweep(summary)) => {
            print!("{}", eval::sweep::table_markdown(sweep, summary));
            if json {
                println!("{}", serde_json::to_string(summary)?);
            }
        }
        (Work::Run { .. }, Merged::Sweep(_)) => unreachable!("a run merges into a summary"),
    }
    Ok(())
}

pub(crate) fn run_slurm(spec: &eval::run::work::WorkSpec, how: &How) -> anyhow::Result<()> {
    let flags = how.backend.slurm_options();
    let table = eval::protocol::Protocol::load(spec.config())?.slurm;
    let options = table.overridden_by(&flags);
    let csa = std::env::current_exe().context("cannot find the csa binary for the array tasks")?;
    let eval::run::slurm::Preparation {
        work,
        prepared,
        still_active,
    } = eval::run::slurm::prepare(spec, how.results, how.fresh, &options, &csa)?;
    let name = run_name(&work, how.results);
    if still_active > 0 {
        eprintln!(
            "{name}: {still_active} unit(s) are still queued or running in earlier submissions; \
             they are not submitted again (`csa status {}`)",
            work.dir(how.results).display()
        );
    }
    let Some(mut prepared) = prepared else {
        if still_active > 0 {
            return Ok(());
        }
        eprintln!("{name}: every unit already has its seed file; merged here, nothing submitted");
        let merged = work.merge(how.results)?;
        return print_merged(&work, &merged, how.json);
    };
    let s = &prepared.submission;
    eprintln!(
        "{name}: {} of {} units pending, in {} array task(s) of {} unit(s); wrote {}",
        s.units.len(),
        work.units().len(),
        s.tasks(),
        s.units_per_task,
        prepared.dir.display()
    );
    if !how.backend.submit && !how.backend.wait {
        println!(
            "sbatch --parsable {}    # prints ARRAY_ID",
            prepared.array_script().display()
        );
        println!(
            "sbatch --dependency=afterany:ARRAY_ID {}",
            prepared.merge_script().display()
        );
        eprintln!("(not submitted: add --submit, or --wait to also wait for the jobs)");
        return Ok(());
    }
    let tasks = prepared.submission.tasks();
    let (array, merge) = eval::run::slurm::submit(&mut prepared)?;
    println!(
        "submitted array job {array} ({tasks} tasks) and merge job {merge} (afterany:{array})"
    );
    if !how.backend.wait {
        eprintln!(
            "follow with `csa status {}`; rerun the command to resubmit units that fail",
            work.dir(how.results).display()
        );
        return Ok(());
    }
    let bar = Progress::new(tasks, "array tasks", format!("{name} slurm {array}"));
    let timeout = how
        .backend
        .wait_timeout
        .map(|s| Duration::from_secs(s as u64));
    let waited = eval::run::slurm::wait(
        &prepared,
        Duration::from_secs(
            how.backend
                .poll_interval
                .map_or(POLL_INTERVAL_S, |s| s as u64),
        ),
        timeout,
        &|done, _| bar.set_position(done),
    );
    bar.finish();
    waited?;
    eprintln!(
        "{name}: jobs {array} and {merge} completed; merged into {}",
        work.dir(how.results).display()
    );
    let merged = work.read_merged(how.results)?;
    print_merged(&work, &merged, how.json)
}
