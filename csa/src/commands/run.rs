//! `csa run`: a protocol's seeds into `results/<protocol>/<run>/`, on either backend.

use std::path::PathBuf;

use clap::Args;

use crate::args::parse_positive;
use crate::backend::{BackendArgs, How, execute};

#[derive(Debug, Args)]
pub(crate) struct RunArgs {
    /// Protocol config file, e.g. configs/stack-residual.toml.
    #[arg(long)]
    pub(crate) config: PathBuf,
    /// How many seeds, counted from the config's first (default: the config's own count).
    /// A count, so it is not `--seeds`, which names seeds (`A..B` or a list) everywhere.
    #[arg(long = "n-seeds", value_parser = parse_positive)]
    pub(crate) n_seeds: Option<usize>,
    /// A small smoke run (2 seeds, 1 episode per arm and mix) into results/<protocol>/quick/.
    #[arg(long)]
    pub(crate) quick: bool,
    /// Recompute every seed: discard earlier results of this run instead of resuming from
    /// them.
    #[arg(long)]
    pub(crate) fresh: bool,
    /// Results root folder.
    #[arg(long, default_value = "results")]
    pub(crate) results: PathBuf,
    /// Worker threads (default: one per core); results do not depend on it.
    #[arg(long, value_parser = parse_positive)]
    pub(crate) threads: Option<usize>,
    /// Print summary.json's core as one JSON line at the end.
    #[arg(long)]
    pub(crate) json: bool,
    #[command(flatten)]
    pub(crate) backend: BackendArgs,
}

pub(crate) fn run(args: RunArgs) -> anyhow::Result<()> {
    let spec = eval::run::work::WorkSpec::Run {
        config: args.config.clone(),
        quick: args.quick,
        seeds: args.n_seeds,
    };
    execute(
        &spec,
        &How {
            results: &args.results,
            fresh: args.fresh,
            threads: args.threads,
            json: args.json,
            backend: &args.backend,
        },
    )
}
