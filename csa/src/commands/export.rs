//! `csa export --config C [--arm A --mix M] --format maniskill-h5|lerobot --out DIR`: a
//! protocol's source demonstrations (its scripted solver, no shift), or one seed's deployed
//! episodes under a mix and an arm, written as ManiSkill's `trajectory.h5` +
//! `trajectory.json` (which `csa replay --maniskill` reads back) or in LeRobot's dataset
//! layout.

use std::path::PathBuf;

use clap::{Args, ValueEnum};

use crate::args::{SeedList, parse_seeds};

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub(crate) enum Format {
    /// ManiSkill 3's RecordEpisode layout: trajectory.h5 + trajectory.json.
    #[value(name = "maniskill-h5")]
    ManiskillH5,
    /// LeRobot's dataset layout (v2.1, no video): meta/info.json and a Parquet file per
    /// episode under data/.
    Lerobot,
}

#[derive(Debug, Args)]
pub(crate) struct ExportArgs {
    /// Protocol config file: its task, controller and robot.
    #[arg(long)]
    pub(crate) config: PathBuf,
    /// The file format.
    #[arg(long, value_enum)]
    pub(crate) format: Format,
    /// Source demonstrations: the episode seeds, one episode each (`A..B` or a list).
    #[arg(long, default_value = "0..5", value_parser = parse_seeds, conflicts_with = "arm")]
    pub(crate) seeds: SeedList,
    /// Deployed episodes instead: this arm's (zero_shot, compose, oracle_mixed, ...), on
    /// `--mix`, for the protocol seed `--seed`'s evaluation episodes.
    #[arg(long, requires = "mix")]
    pub(crate) arm: Option<csa_core::ArmKind>,
    /// The held-out mix of the deployed episodes (obs+dyn, ...).
    #[arg(long, requires = "arm")]
    pub(crate) mix: Option<csa_core::Mask>,
    /// The protocol seed whose fits and episodes are deployed (default: its first).
    #[arg(long, requires = "arm")]
    pub(crate) seed: Option<u64>,
    /// Output folder (created if missing).
    #[arg(long)]
    pub(crate) out: PathBuf,
}

pub(crate) fn run(args: ExportArgs) -> anyhow::Result<()> {
    let protocol = eval::protocol::Protocol::load(&args.config)?;
    let recorded = match (args.arm, args.mix) {
        (Some(arm), Some(mix)) => {
            let seed = args.seed.unwrap_or(protocol.common.first_seed);
            eval::export::deployed_episodes(&protocol, seed, mix, arm)?
        }
        _ => eval::export::source_demonstrations(&protocol, &args.seeds.0)?,
    };
    let path = match args.format {
        Format::ManiskillH5 => eval::export::maniskill::write(&recorded, &args.out)?,
        Format::Lerobot => eval::export::lerobot::write(&recorded, &args.out)?,
    };
    let successes = recorded
        .file
        .episodes
        .iter()
        .filter(|e| e.success.last().copied().unwrap_or(false))
        .count();
    println!(
        "wrote {} ({} episodes of {}, {successes} successful)",
        path.display(),
        recorded.file.episodes.len(),
        recorded.file.env_id
    );
    Ok(())
}
