//! `csa sweep`: a protocol over a grid of ShiftSpec values, or the sweeps its config
//! declares, on either backend.

use std::path::PathBuf;

use clap::Args;

use crate::args::{parse_positive, parse_seed_range};
use crate::backend::{BackendArgs, How, execute};

#[derive(Debug, Args)]
pub(crate) struct SweepArgs {
    /// Protocol config file, e.g. configs/stack-residual.toml.
    #[arg(long)]
    pub(crate) config: PathBuf,
    /// A ShiftSpec field by its dotted path and the values it takes, e.g.
    /// dynamics.actuator_gain=0.9,0.95,0.98; several --set make a product grid.
    #[arg(
        long = "set",
        required_unless_present = "planned",
        conflicts_with = "planned"
    )]
    pub(crate) set: Vec<eval::sweep::Axis>,
    /// Run the sweeps the config declares in its [[sweeps]] array instead (what
    /// `cargo xtask reproduce` and docs/CSA_*.md use).
    #[arg(long)]
    pub(crate) planned: bool,
    /// Measure each single's zero shot and own inverse (the calibration table) instead of
    /// the held-out arms.
    #[arg(long)]
    pub(crate) singles: bool,
    /// Seeds: a half-open range A..B.
    #[arg(long, value_parser = parse_seed_range, required_unless_present = "planned")]
    pub(crate) seeds: Option<std::ops::Range<u64>>,
    /// The sweep's folder is sweep-<name> (default: the fields, and -singles with --singles).
    #[arg(long)]
    pub(crate) name: Option<String>,
    /// Recompute every unit: discard this sweep's earlier results instead of resuming.
    #[arg(long)]
    pub(crate) fresh: bool,
    /// Worker threads (default: one per core); results do not depend on it.
    #[arg(long, value_parser = parse_positive)]
    pub(crate) threads: Option<usize>,
    /// Also print sweep.json as the last line of stdout.
    #[arg(long)]
    pub(crate) json: bool,
    /// Results root folder.
    #[arg(long, default_value = "results")]
    pub(crate) results: PathBuf,
    #[command(flatten)]
    pub(crate) backend: BackendArgs,
}

pub(crate) fn run(args: SweepArgs) -> anyhow::Result<()> {
    let specs = if args.planned {
        let protocol = eval::protocol::Protocol::load(&args.config)?;
        if protocol.sweeps.is_empty() {
            anyhow::bail!("{} declares no [[sweeps]]", args.config.display());
        }
        protocol
            .sweeps
            .iter()
            .map(|planned| eval::run::work::WorkSpec::planned(&args.config, planned))
            .collect()
    } else {
        let seeds = args
            .seeds
            .clone()
            .expect("clap requires --seeds without --planned");
        vec![eval::run::work::WorkSpec::Sweep {
            config: args.config.clone(),
            set: args.set.iter().map(ToString::to_string).collect(),
            singles: args.singles,
            seeds: [seeds.start, seeds.end],
            name: args.name.clone(),
        }]
    };
    let how = How {
        results: &args.results,
        fresh: args.fresh,
        threads: args.threads,
        json: args.json,
        backend: &args.backend,
    };
    for spec in &specs {
        execute(spec, &how)?;
    }
    Ok(())
}
