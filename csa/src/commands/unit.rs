//! `csa unit` (hidden): one Slurm array task, computing its units of a submission.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

use crate::args::parse_positive;
use crate::backend::on_threads;

#[derive(Debug, Args)]
pub(crate) struct UnitArgs {
    /// The submission's submission.json.
    #[arg(long)]
    pub(crate) submission: PathBuf,
    /// The array task index ($SLURM_ARRAY_TASK_ID).
    #[arg(long)]
    pub(crate) index: usize,
    #[arg(long, value_parser = parse_positive)]
    pub(crate) threads: Option<usize>,
}

pub(crate) fn run(args: UnitArgs) -> anyhow::Result<()> {
    let units = on_threads(args.threads, || {
        eval::run::slurm::run_task(&args.submission, args.index)
    })?
    .with_context(|| format!("csa unit {} task {}", args.submission.display(), args.index))?;
    eprintln!("task {}: {} unit(s) done", args.index, units.len());
    Ok(())
}
