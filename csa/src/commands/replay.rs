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
}

pub(crate) fn run(args: ReplayArgs) -> anyhow::Result<()> {
    let file = tasks::maniskill::read_trajectories(&args.maniskill)?;
    let report = tasks::maniskill::replay(&file)?;
    if args.json {
        println!("{}", report.to_json()?);
    } else {
        print!("{}", report.table());
    }
    Ok(())
}
