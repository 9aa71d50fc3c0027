//! The `csa` command line: one file per command under `commands/`, each with its flags (clap
//! derive) and its handler; flags resolve into a validated config, go to the `eval` library,
//! and the result is printed. `backend.rs` runs `run` and `sweep` on this machine or Slurm;
//! `progress.rs` reports on stderr (a bar on a terminal, plain lines elsewhere).
//!
//! ```text
//! csa solve   --task StackCube-v1 [--controller pd_ee_delta_pose] [--seeds 0..100] [--json] [--threads N]
//! csa rollout --task StackCube-v1 --seed 3 --out DIR [--controller C] [--camera render_camera] [--every K]
//! csa run       --config configs/stack-residual.toml [--n-seeds N] [--quick] [--fresh] [--threads N] [--json]
//! csa calibrate --config configs/stack-residual.toml [--seeds 0..2]
//! csa sweep     --config configs/stack-residual.toml --set dynamics.actuator_gain=0.95,0.98 [--set ...]
//!               [--singles] --seeds 0..6 [--name N] [--threads N] [--json] [--fresh]
//! csa profile   --config configs/stack-residual.toml [--seed 0] [--quick] [--out FILE] [--json]
//! csa docs      [--results results] [--configs configs] [--docs docs]
//! csa status    RUN_DIR [--json]
//! csa list      [--configs configs]
//! csa conformance [--reference tests/data/maniskill_pickcube_response.json] [--json]
//! csa replay    --maniskill FILE.h5 [--json]
//! ```
//!
//! `--seeds` is always a set of seeds (a half-open range `A..B` or a comma list); a count of
//! seeds is `--n-seeds`. `run` and `sweep` take a backend: `--backend local` (default: this
//! machine's threads) or `--backend slurm [--submit] [--wait] [--poll-interval S] ...`; the
//! array tasks and the merge job call the hidden `csa unit` and `csa merge`.
//!
//! Logs go to stderr (`RUST_LOG`, default `warn`), as does progress. `CSA_REUSE=off`
//! recomputes closed loops and fits that an identical earlier one already gave (the results
//! are the same bytes; it is slower, and checks exactly that). `CSA_CACHE=DIR` shares them
//! with the other processes that name the same folder (`cargo xtask reproduce` gives each
//! of its runs an empty one); `run`, `calibrate` and `sweep` end with a line saying how
//! many were computed and how many reused.

#![allow(
    clippy::print_stdout,
    reason = "a command line reports its results on stdout"
)]

mod args;
mod backend;
mod commands;
mod progress;

use std::process::ExitCode;

use clap::{Parser, Subcommand};
use tracing_subscriber::EnvFilter;

use commands::{
    calibrate, conformance, docs, export, list, merge, profile, replay, rollout, run, solve,
    status, sweep, unit,
};

#[derive(Debug, Parser)]
#[command(
    name = "csa",
    version,
    about = "Compositional Shift Algebra on MuJoCo: run and look at tasks"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run a task's scripted solver on many seeds and report its success rate.
    #[command(after_help = "Example:\n  csa solve --task PickCube-v1 --seeds 0..100 --json")]
    Solve(solve::SolveArgs),
    /// Record one solver episode: rollout.gif, strip.png and trajectory.json.
    #[command(
        after_help = "Examples:\n  csa rollout --task PickCube-v1 --seed 3 --out /tmp/pick3\n  \
                            csa rollout --config configs/stack-vision.toml --mix obs+dyn --out /tmp/mix"
    )]
    Rollout(rollout::RolloutArgs),
    /// Run (or resume) a protocol: results/<protocol>/<run>/ with seeds, summary, table, figure.
    #[command(
        after_help = "Examples:\n  csa run --config configs/stack-residual.toml\n  \
                            csa run --config configs/stack-residual.toml --quick\n  \
                            csa run --config configs/push-residual.toml --n-seeds 1 --fresh --results target/check"
    )]
    Run(run::RunArgs),
    /// Print the single-factor table the calibration rule reads (zero shot, own inverse).
    #[command(
        after_help = "Example:\n  csa calibrate --config configs/stack-residual.toml --seeds 0..6"
    )]
    Calibrate(calibrate::CalibrateArgs),
    /// Run (or resume) a protocol over a grid of ShiftSpec values:
    /// results/<protocol>/sweep-<name>/ with one folder per cell, sweep.json, sweep.md, sweep.png.
    #[command(
        after_help = "Examples:\n  csa sweep --config configs/stack-residual.toml \
                            --set dynamics.actuator_gain=0.95,0.98 --singles --seeds 0..6\n  \
                            csa sweep --config configs/stack-residual.toml --planned"
    )]
    Sweep(sweep::SweepArgs),
    /// Time one seed of a protocol phase by phase (probes, fits, each arm's closed loops,
    /// rendering, BC training) and print the table.
    #[command(
        after_help = "Examples:\n  csa profile --config configs/stack-residual.toml\n  \
                            csa profile --config configs/stack-vision.toml --seed 3 --json"
    )]
    Profile(profile::ProfileArgs),
    /// Regenerate the frozen docs (docs/CSA_*.md, one per protocol kind) from the summaries.
    Docs(docs::DocsArgs),
    /// Replay recorded ManiSkill responses and report how far our robot ends up, per mode.
    Conformance(conformance::ConformanceArgs),
    /// Replay ManiSkill's recorded episodes (trajectory.h5) open loop and report the gap.
    #[command(
        after_help = "Example:\n  csa replay --maniskill ../shared/reference/maniskill_demos/PickCube-v1/trajectory.h5"
    )]
    Replay(replay::ReplayArgs),
    /// Write a protocol's source demonstrations as ManiSkill trajectories or a LeRobot dataset.
    #[command(
        after_help = "Example:\n  csa export --config configs/pick-residual.toml --format maniskill-h5 --out /tmp/pick-demos"
    )]
    Export(export::ExportArgs),
    /// List the protocols (one per config, in the paper's order): id, kind, config file,
    /// and how many sweeps it declares, tab-separated.
    List(list::ListArgs),
    /// Show a run folder's units (results/<protocol>/main, .../sweep-<name>): done, queued or
    /// running on Slurm, failed (with the error), missing; whichever backend ran them.
    #[command(after_help = "Example:\n  csa status results/stack-residual/main")]
    Status(status::StatusArgs),
    /// One Slurm array task: compute its units of a submission (what --backend slurm runs).
    #[command(hide = true)]
    Unit(unit::UnitArgs),
    /// The Slurm merge job: merge a submission's run folder once every seed file is there.
    #[command(hide = true)]
    Merge(merge::MergeArgs),
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("warn")),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    if let Err(e) = eval::protocol::reuse_from_env() {
        eprintln!("error: {e}");
        return ExitCode::FAILURE;
    }
    let reports_reuse = matches!(
        cli.command,
        Command::Run(_) | Command::Calibrate(_) | Command::Sweep(_)
    );
    let result = match cli.command {
        Command::Solve(args) => solve::run(args),
        Command::Rollout(args) => rollout::run(args),
        Command::Run(args) => run::run(args),
        Command::Calibrate(args) => calibrate::run(args),
        Command::Sweep(args) => sweep::run(args),
        Command::Conformance(args) => conformance::run(args),
        Command::Replay(args) => replay::run(args),
        Command::Export(args) => export::run(args),
        Command::Docs(args) => docs::run(args),
        Command::Profile(args) => profile::run(args),
        Command::List(args) => list::run(args),
        Command::Status(args) => status::run(args),
        Command::Unit(args) => unit::run(args),
        Command::Merge(args) => merge::run(args),
    };
    if reports_reuse
        && result.is_ok()
        && let Some(line) = eval::protocol::reuse::reuse_line()
    {
        eprintln!("{line}");
    }
    let code = match result {
        Ok(()) => 0,
        Err(e) => {
            // The cause chain on one line, without anyhow's backtrace.
            eprintln!("error: {e:#}");
            1
        }
    };
    // Every result is written by now: leave without the renderer libraries' exit-time
    // teardown, which has aborted finished vision runs (see the function).
    eval::exit_without_teardown(code)
}
