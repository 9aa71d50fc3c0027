//! The workspace's one automation entry point (`cargo xtask <command>`, aliased in
//! `.cargo/config.toml`). CI runs the same commands a person does.
//!
//! - `reproduce`: checks (and as root installs) the system packages, builds, regenerates the
//!   results under `results/`.
//! - `test`: the same setup, then the whole test suite.
//! - `bench [--json]`: performance against the C baseline (DESIGN §9).
//! - `deps`: only the system-package check.
//!
//! It depends on no crate of ours, so it builds on a machine that lacks MuJoCo and can then
//! install it.

mod bench;
mod packages;

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};

#[derive(Debug, Parser)]
#[command(name = "cargo xtask", about = "Automation for the CSA workspace")]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Debug, Subcommand)]
enum Cmd {
    /// Install what is missing, build, and regenerate every result under results/.
    Reproduce,
    /// Install what is missing, then run the whole test suite.
    Test {
        /// Extra arguments passed to `cargo test` (after `--`).
        #[arg(last = true)]
        cargo_args: Vec<String>,
    },
    /// Measure step rate against mujoco-testspeed, snapshot restore, and render rate.
    Bench {
        /// Print one JSON object on the last line.
        #[arg(long)]
        json: bool,
    },
    /// Check the system packages the build needs (and install them as root).
    Deps,
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    let root = workspace_root();
    std::env::set_current_dir(&root).with_context(|| format!("cannot enter {}", root.display()))?;
    match cli.command {
        Cmd::Deps => packages::ensure(),
        Cmd::Test { cargo_args } => {
            packages::ensure()?;
            let mut args = vec!["test", "--workspace", "--no-fail-fast"];
            args.extend(cargo_args.iter().map(String::as_str));
            cargo(&args)
        }
        Cmd::Reproduce => {
            packages::ensure()?;
            reproduce(&root)
        }
        Cmd::Bench { json } => {
            packages::ensure()?;
            bench::run(&root, json)
        }
    }
}

fn reproduce(root: &Path) -> Result<()> {
    cargo(&["build", "--release", "--workspace", "--examples"])?;
    let frame = root.join("results/smoke/frame.png");
    cargo(&[
        "run",
        "--release",
        "--quiet",
        "-p",
        "mujoco",
        "--example",
        "smoke",
        "--",
        frame.to_str().context("non-UTF-8 path")?,
    ])?;
    eprintln!("reproduce: wrote {}", frame.display());
    Ok(())
}

/// Runs cargo with the given arguments, failing if it fails.
pub(crate) fn cargo(args: &[&str]) -> Result<()> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    eprintln!("xtask: cargo {}", args.join(" "));
    let status = Command::new(&cargo)
        .args(args)
        .status()
        .with_context(|| format!("cannot run {cargo}"))?;
    if !status.success() {
        bail!("cargo {} failed ({status})", args.join(" "));
    }
    Ok(())
}

fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("xtask lives in the workspace root")
        .to_path_buf()
}
