//! `csa list`: the protocols, one per config, in the paper's order.

use std::path::PathBuf;

use clap::Args;

#[derive(Debug, Args)]
pub(crate) struct ListArgs {
    #[arg(long, default_value = "configs")]
    pub(crate) configs: PathBuf,
}

pub(crate) fn run(args: ListArgs) -> anyhow::Result<()> {
    for p in eval::protocol::registry::load_all(&args.configs)? {
        println!(
            "{}\t{}\t{}\t{}",
            p.id(),
            p.kind().name(),
            p.path.display(),
            p.sweeps.len()
        );
    }
    Ok(())
}
