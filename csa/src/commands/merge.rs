//! `csa merge` (hidden): the Slurm merge job of a submission.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

use crate::backend::print_merged;

#[derive(Debug, Args)]
pub(crate) struct MergeArgs {
    /// The submission's submission.json.
    #[arg(long)]
    pub(crate) submission: PathBuf,
}

pub(crate) fn run(args: MergeArgs) -> anyhow::Result<()> {
    let (work, merged) = eval::run::slurm::merge(&args.submission)
        .with_context(|| format!("csa merge {}", args.submission.display()))?;
    let results = eval::run::slurm::Submission::read(&args.submission)?.results;
    eprintln!("merged {}", work.dir(&results).display());
    print_merged(&work, &merged, false)
}
