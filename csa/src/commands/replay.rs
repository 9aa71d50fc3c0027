//! `csa replay --maniskill FILE.h5`: ManiSkill's recorded episodes replayed open loop on our
//! scene, with success, success step and the TCP and object divergence per episode.

use std::path::PathBuf;

use clap::Args;

#[derive(Debug, Args)]
pub(crate) struct ReplayArgs {
    /// A ManiSkill trajectory file (`trajectory.h5`, with its `trajectory.json` beside it).
    #[arg(long, value_name = "FILE.h5")]
    pub(crate) maniskill: PathBuf,
    /// Print the whole report as JSON on stdout instead of the table.
    #[arg(long)]
    pub(crate) json: bool,
    /// Also write the JSON report to this file (atomically: a whole report or none), as
    /// `cargo xtask reproduce` does into `results/maniskill-replay/<task>.json`.
    #[arg(long, value_name = "FILE.json")]
    pub(crate) out: Option<PathBuf>,
    /// Episodes replayed at once (default: one per core); the report does not depend on it.
    #[arg(long)]
    pub(crate) threads: Option<usize>,
}

pub(crate) fn run(args: ReplayArgs) -> anyhow::Result<()> {
    let file = tasks::maniskill::read_trajectories(&args.maniskill)?;
    let report = tasks::maniskill::replay(&file, args.threads.unwrap_or(0))?;
    let json = report.to_json()?;
    if let Some(out) = &args.out {
        eval::results::write_atomic(out, format!("{json}\n").as_bytes())?;
    }
    if args.json {
        println!("{json}");
    } else {
        print!("{}", report.table());
    }
    Ok(())
}
