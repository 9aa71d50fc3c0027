//! `csa docs`: the frozen documents (`docs/CSA_*.md`) regenerated from the results.

use std::path::PathBuf;

use clap::Args;

#[derive(Debug, Args)]
pub(crate) struct DocsArgs {
    #[arg(long, default_value = "results")]
    pub(crate) results: PathBuf,
    #[arg(long, default_value = "configs")]
    pub(crate) configs: PathBuf,
    /// Folder the documents are written to.
    #[arg(long, default_value = "docs")]
    pub(crate) docs: PathBuf,
}

pub(crate) fn run(args: DocsArgs) -> anyhow::Result<()> {
    for path in eval::docs::write_docs(&args.results, &args.configs, &args.docs)? {
        println!("wrote {}", path.display());
    }
    Ok(())
}
