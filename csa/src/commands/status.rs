//! `csa status`: a run folder's units, whichever backend ran them.

use std::path::PathBuf;

use clap::Args;

#[derive(Debug, Args)]
pub(crate) struct StatusArgs {
    /// A run folder, e.g. results/stack-residual/main or results/stack-residual/sweep-X.
    pub(crate) run_dir: PathBuf,
    /// Print one JSON array of units instead of the table.
    #[arg(long)]
    pub(crate) json: bool,
}

pub(crate) fn run(args: StatusArgs) -> anyhow::Result<()> {
    use eval::run::status::UnitState;
    use std::io::Write;
    /// Units listed per state before the rest are counted (`--json` lists every one).
    const SHOWN: usize = 10;
    let units = eval::run::status::status(&args.run_dir)?;
    let mut text = String::new();
    if args.json {
        text = serde_json::to_string(&units)? + "\n";
    } else {
        let count = |f: fn(&UnitState) -> bool| units.iter().filter(|u| f(&u.state)).count();
        text += &format!(
            "{}: {} units: {} done, {} queued or running, {} failed, {} missing\n",
            args.run_dir.display(),
            units.len(),
            count(|s| matches!(s, UnitState::Done)),
            count(|s| matches!(s, UnitState::Active(_))),
            count(|s| matches!(s, UnitState::Failed(_))),
            count(|s| matches!(s, UnitState::Missing)),
        );
        // Every failure with its reason; the first few of the queued, running and missing.
        let mut listed = [0usize; 2];
        for u in &units {
            let what = if u.dir == "." {
                format!("seed {}", u.seed)
            } else {
                format!("{} seed {}", u.dir, u.seed)
            };
            let (line, group) = match &u.state {
                UnitState::Done => continue,
                UnitState::Failed(e) => (format!("  {what}: FAILED: {e}\n"), None),
                UnitState::Active(s) => (format!("  {what}: {s}\n"), Some(0)),
                UnitState::Missing => (format!("  {what}: missing\n"), Some(1)),
            };
            if let Some(g) = group {
                listed[g] += 1;
                if listed[g] > SHOWN {
                    continue;
                }
            }
            text += &line;
        }
        for (g, what) in ["queued or running", "missing"].iter().enumerate() {
            if listed[g] > SHOWN {
                text += &format!(
                    "  ... and {} more {what} (--json lists all)\n",
                    listed[g] - SHOWN
                );
            }
        }
    }
    // A reader that stops early (`| head`) is not an error.
    match std::io::stdout().lock().write_all(text.as_bytes()) {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        other => Ok(other?),
    }
}
