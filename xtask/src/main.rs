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

/// The residual protocols, in the order the paper reports them.
const PROTOCOLS: [&str; 3] = ["stack-residual", "pick-residual", "push-residual"];

#[derive(Debug, clap::Args)]
struct ReproduceArgs {
    /// Only this protocol (e.g. stack-residual); default: all of them.
    #[arg(long)]
    protocol: Option<String>,
    /// Override each protocol's seed count.
    #[arg(long)]
    seeds: Option<usize>,
    /// A small smoke run (2 seeds, 1 episode per arm and mix) into results/<protocol>/quick/.
    #[arg(long)]
    quick: bool,
    /// Discard earlier results instead of resuming from them.
    #[arg(long)]
    fresh: bool,
    /// Worker threads for the protocols (default: one per core).
    #[arg(long)]
    threads: Option<usize>,
}

#[derive(Debug, Subcommand)]
enum Cmd {
    /// Install what is missing, build, and regenerate every result under results/.
    Reproduce(ReproduceArgs),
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
        Cmd::Reproduce(args) => {
            packages::ensure()?;
            reproduce(&root, &args)
        }
        Cmd::Bench { json } => {
            packages::ensure()?;
            bench::run(&root, json)
        }
    }
}

fn reproduce(root: &Path, args: &ReproduceArgs) -> Result<()> {
    cargo(&["build", "--release", "-p", "eval", "--bin", "csa"])?;
    cargo(&["build", "--release", "-p", "mujoco", "--example", "smoke"])?;
    let frame = root.join("results/smoke/frame.png");
    run(Command::new(root.join("target/release/examples/smoke")).arg(&frame))?;

    let csa = root.join("target/release/csa");
    let protocols: Vec<&str> = match &args.protocol {
        Some(p) if PROTOCOLS.contains(&p.as_str()) => vec![p.as_str()],
        Some(p) => bail!("unknown protocol {p:?}; known: {}", PROTOCOLS.join(", ")),
        None => PROTOCOLS.to_vec(),
    };
    for protocol in protocols {
        let config = root.join("configs").join(format!("{protocol}.toml"));
        let mut command = Command::new(&csa);
        command.arg("run").arg("--config").arg(&config);
        if let Some(n) = args.seeds {
            command.arg("--seeds").arg(n.to_string());
        }
        if let Some(n) = args.threads {
            command.arg("--threads").arg(n.to_string());
        }
        if args.quick {
            command.arg("--quick");
        }
        if args.fresh {
            command.arg("--fresh");
        }
        run(&mut command)?;
    }
    if !args.quick {
        run(Command::new(&csa).arg("docs"))?;
    }
    let rollout = root.join("results/rollouts/StackCube-v1-seed3");
    run(Command::new(&csa)
        .args(["rollout", "--task", "StackCube-v1", "--seed", "3", "--out"])
        .arg(&rollout))?;
    eprintln!("reproduce: done; see docs/CSA_RESIDUAL.md and results/");
    Ok(())
}

fn run(command: &mut Command) -> Result<()> {
    eprintln!("xtask: {command:?}");
    let status = command
        .status()
        .with_context(|| format!("cannot run {command:?}"))?;
    if !status.success() {
        bail!("{command:?} failed ({status})");
    }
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
