//! The `csa` command line: flags parse into an args struct, resolve into a validated config,
//! go to the library (`eval::solve`, `eval::rollout`), and the result is printed.
//!
//! ```text
//! csa solve   --task StackCube-v1 [--controller pd_ee_delta_pose] [--seeds 0..100] [--json] [--threads N]
//! csa rollout --task StackCube-v1 --seed 3 --out DIR [--controller C] [--camera render_camera] [--every K]
//! csa run       --config configs/stack-residual.toml [--seeds N] [--quick] [--fresh] [--threads N] [--json]
//! csa calibrate --config configs/stack-residual.toml [--seeds 0..2]
//! csa sweep     --config configs/stack-residual.toml --set dynamics.actuator_gain=0.95,0.98 [--set ...]
//!               [--singles] --seeds 0..6 [--name N] [--threads N] [--json] [--fresh]
//! csa docs      [--results results] [--configs configs] [--docs docs]
//! csa status    RUN_DIR [--json]
//!
//! run and sweep take a backend: --backend local (default: this machine's threads) or
//! --backend slurm [--submit] [--wait] [--units-per-task N] [--partition P] [--time T]
//! [--cpus-per-task C] [--mem M] [--sbatch-extra OPT]...; the array tasks and the merge job
//! call `csa unit --submission FILE --index I` and `csa merge --submission FILE`.
//! csa list      [--configs configs]
//! csa conformance [--reference tests/data/maniskill_pickcube_response.json] [--json]
//! ```
//!
//! Logs go to stderr (`RUST_LOG`, default `warn`), as do progress bars (only on a terminal).

#![allow(
    clippy::print_stdout,
    reason = "a command line reports its results on stdout"
)]

mod args;

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use clap::{Args, Parser, Subcommand};
use eval::rollout::{RolloutConfig, rollout};
use eval::solve::{SolveConfig, SolveReport, solve};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use tasks::{ControlMode, RobotVariant};
use tracing_subscriber::EnvFilter;

use args::{
    SeedList, parse_arm, parse_controller, parse_mask, parse_positive, parse_robot,
    parse_seed_range, parse_seeds, parse_task,
};
use csa_core::{ArmKind, Mask};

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
    Solve(SolveArgs),
    /// Record one solver episode: rollout.gif, strip.png and trajectory.json.
    Rollout(RolloutArgs),
    /// Run (or resume) a protocol: results/<protocol>/<run>/ with seeds, summary, table, figure.
    Run(RunArgs),
    /// Print the single-factor table the calibration rule reads (zero shot, own inverse).
    Calibrate(CalibrateArgs),
    /// Run (or resume) a protocol over a grid of ShiftSpec values:
    /// results/<protocol>/sweep-<name>/ with one folder per cell, sweep.json, sweep.md, sweep.png.
    Sweep(SweepArgs),
    /// Regenerate the frozen docs (docs/CSA_*.md, one per protocol kind) from the summaries.
    Docs(DocsArgs),
    /// Replay recorded ManiSkill responses and report how far our robot ends up, per mode.
    Conformance(ConformanceArgs),
    /// List the protocols (one per config, in the paper's order): id, kind, config file,
    /// and how many sweeps it declares, tab-separated.
    List(ListArgs),
    /// Show a run folder's units (results/<protocol>/main, .../sweep-<name>): done, queued or
    /// running on Slurm, failed (with the error), missing; whichever backend ran them.
    Status(StatusArgs),
    /// One Slurm array task: compute its units of a submission (what --backend slurm runs).
    Unit(UnitArgs),
    /// The Slurm merge job: merge a submission's run folder once every seed file is there.
    Merge(MergeArgs),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Backend {
    /// This machine's threads (rayon).
    Local,
    /// A Slurm job array, one task per unit or per --units-per-task units, and a merge job.
    Slurm,
}

#[derive(Debug, Args)]
struct BackendArgs {
    /// Where the units run.
    #[arg(long, value_enum, default_value = "local")]
    backend: Backend,
    /// Slurm: submit the scripts (without it they are written and the commands printed).
    #[arg(long)]
    submit: bool,
    /// Slurm: submit, wait for every job, and fail naming the tasks that did not complete.
    #[arg(long)]
    wait: bool,
    /// Slurm: give up waiting after this many seconds (the jobs keep running).
    #[arg(long, value_parser = parse_positive)]
    wait_timeout: Option<usize>,
    /// Slurm: units per array task (default: the config's [slurm] table, else 1).
    #[arg(long, value_parser = parse_positive)]
    units_per_task: Option<usize>,
    /// Slurm: partition (default: the config's [slurm] table, else the cluster's default).
    #[arg(long)]
    partition: Option<String>,
    /// Slurm: time limit per array task, e.g. 00:30:00.
    #[arg(long)]
    time: Option<String>,
    /// Slurm: CPUs per array task; its units run on that many threads.
    #[arg(long, value_parser = parse_positive)]
    cpus_per_task: Option<usize>,
    /// Slurm: memory per array task, e.g. 2G.
    #[arg(long)]
    mem: Option<String>,
    /// Slurm: a further sbatch option for both scripts, e.g. --sbatch-extra=--qos=short.
    #[arg(long = "sbatch-extra", allow_hyphen_values = true)]
    sbatch_extra: Vec<String>,
}

impl BackendArgs {
    fn slurm_options(&self) -> eval::run::slurm::SlurmOptions {
        eval::run::slurm::SlurmOptions {
            partition: self.partition.clone(),
            time: self.time.clone(),
            cpus_per_task: self.cpus_per_task,
            mem: self.mem.clone(),
            units_per_task: self.units_per_task,
            extra: self.sbatch_extra.clone(),
        }
    }
}

#[derive(Debug, Args)]
struct StatusArgs {
    /// A run folder, e.g. results/stack-residual/main or results/stack-residual/sweep-X.
    run_dir: PathBuf,
    /// Print one JSON array of units instead of the table.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Args)]
struct UnitArgs {
    /// The submission's submission.json.
    #[arg(long)]
    submission: PathBuf,
    /// The array task index ($SLURM_ARRAY_TASK_ID).
    #[arg(long)]
    index: usize,
    #[arg(long, value_parser = parse_positive)]
    threads: Option<usize>,
}

#[derive(Debug, Args)]
struct MergeArgs {
    /// The submission's submission.json.
    #[arg(long)]
    submission: PathBuf,
}

#[derive(Debug, Args)]
struct ConformanceArgs {
    /// Recorded responses (JSON), e.g. tests/data/maniskill_pickcube_response.json.
    #[arg(long, default_value = "tests/data/maniskill_pickcube_response.json")]
    reference: PathBuf,
    /// Also print one JSON object, `{"groups": [...]}`, as the last line of stdout.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Args)]
struct ListArgs {
    #[arg(long, default_value = "configs")]
    configs: PathBuf,
}

#[derive(Debug, Args)]
struct RunArgs {
    /// Protocol config file, e.g. configs/stack-residual.toml.
    #[arg(long)]
    config: PathBuf,
    /// Override the number of seeds.
    #[arg(long, value_parser = parse_positive)]
    seeds: Option<usize>,
    /// A small smoke run (2 seeds, 1 episode per arm and mix) into results/<protocol>/quick/.
    #[arg(long)]
    quick: bool,
    /// Recompute every seed: discard earlier results of this run instead of resuming from
    /// them.
    #[arg(long)]
    fresh: bool,
    /// Results root folder.
    #[arg(long, default_value = "results")]
    results: PathBuf,
    /// Worker threads (default: one per core); results do not depend on it.
    #[arg(long, value_parser = parse_positive)]
    threads: Option<usize>,
    /// Print summary.json's core as one JSON line at the end.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    backend: BackendArgs,
}

#[derive(Debug, Args)]
struct CalibrateArgs {
    /// Protocol config file.
    #[arg(long)]
    config: PathBuf,
    /// Seeds to calibrate on.
    #[arg(long, default_value = "0..2", value_parser = parse_seeds)]
    seeds: SeedList,
}

#[derive(Debug, Args)]
struct SweepArgs {
    /// Protocol config file, e.g. configs/stack-residual.toml.
    #[arg(long)]
    config: PathBuf,
    /// A ShiftSpec field by its dotted path and the values it takes, e.g.
    /// dynamics.actuator_gain=0.9,0.95,0.98; several --set make a product grid.
    #[arg(
        long = "set",
        required_unless_present = "planned",
        conflicts_with = "planned"
    )]
    set: Vec<eval::sweep::Axis>,
    /// Run the sweeps the config declares in its [[sweeps]] array instead (what
    /// `cargo xtask reproduce` and docs/CSA_*.md use).
    #[arg(long)]
    planned: bool,
    /// Measure each single's zero shot and own inverse (the calibration table) instead of
    /// the held-out arms.
    #[arg(long)]
    singles: bool,
    /// Seeds: a half-open range A..B.
    #[arg(long, value_parser = parse_seed_range, required_unless_present = "planned")]
    seeds: Option<std::ops::Range<u64>>,
    /// The sweep's folder is sweep-<name> (default: the fields, and -singles with --singles).
    #[arg(long)]
    name: Option<String>,
    /// Recompute every unit: discard this sweep's earlier results instead of resuming.
    #[arg(long)]
    fresh: bool,
    /// Worker threads (default: one per core); results do not depend on it.
    #[arg(long, value_parser = parse_positive)]
    threads: Option<usize>,
    /// Also print sweep.json as the last line of stdout.
    #[arg(long)]
    json: bool,
    /// Results root folder.
    #[arg(long, default_value = "results")]
    results: PathBuf,
    #[command(flatten)]
    backend: BackendArgs,
}

#[derive(Debug, Args)]
struct DocsArgs {
    #[arg(long, default_value = "results")]
    results: PathBuf,
    #[arg(long, default_value = "configs")]
    configs: PathBuf,
    /// Folder the documents are written to.
    #[arg(long, default_value = "docs")]
    docs: PathBuf,
}

#[derive(Debug, Args)]
struct SolveArgs {
    /// Registered task, e.g. StackCube-v1, PickCube-v1, PushCube-v1.
    #[arg(long, value_parser = parse_task)]
    task: &'static str,
    /// Controller (action space): pd_ee_delta_pose, pd_joint_delta_pos or pd_joint_pos.
    #[arg(long, default_value = "pd_ee_delta_pose", value_parser = parse_controller)]
    controller: ControlMode,
    /// Robot (ManiSkill's robot uid, panda or panda_wristcam), if not the task's default.
    #[arg(long, value_parser = parse_robot)]
    robot: Option<RobotVariant>,
    /// Seeds: a half-open range A..B or a comma list.
    #[arg(long, default_value = "0..100", value_parser = parse_seeds)]
    seeds: SeedList,
    /// Print one JSON object (the last line of stdout) instead of a table.
    #[arg(long)]
    json: bool,
    /// Worker threads (default: one per core); results do not depend on it.
    #[arg(long, value_parser = parse_positive)]
    threads: Option<usize>,
}

#[derive(Debug, Args)]
struct RolloutArgs {
    /// Registered task, e.g. StackCube-v1, PickCube-v1, PushCube-v1: record a source solver
    /// episode.
    #[arg(long, value_parser = parse_task, required_unless_present = "config", conflicts_with = "config")]
    task: Option<&'static str>,
    /// A protocol config: record a deployed episode of each `--arm` under `--mix` instead.
    #[arg(long, requires = "mix")]
    config: Option<PathBuf>,
    /// With --config: the held-out mix, e.g. obs+dyn.
    #[arg(long, value_parser = parse_mask)]
    mix: Option<Mask>,
    /// With --config: arms, comma-separated, side by side in deployed.gif.
    #[arg(long, value_delimiter = ',', default_value = "zero_shot,compose", value_parser = parse_arm)]
    arm: Vec<ArmKind>,
    /// With --config: which of the seed's evaluation episodes.
    #[arg(long, default_value = "0")]
    episode: usize,
    /// Episode seed (with --task), or protocol seed (with --config; default its first).
    #[arg(long, required_unless_present = "config")]
    seed: Option<u64>,
    /// Output folder (created if missing).
    #[arg(long)]
    out: PathBuf,
    /// Controller (action space): pd_ee_delta_pose, pd_joint_delta_pos or pd_joint_pos.
    #[arg(long, default_value = "pd_ee_delta_pose", value_parser = parse_controller)]
    controller: ControlMode,
    /// Camera to render (the scenes have render_camera, base_camera, hand_camera).
    #[arg(long, default_value = "render_camera")]
    camera: String,
    /// Render every K control steps (the GIF shows each frame for 50 ms × K).
    #[arg(long, default_value = "1", value_parser = parse_positive)]
    every: usize,
    /// Square image size in pixels, at most the scene's offscreen size (512).
    #[arg(long, default_value = "256", value_parser = parse_positive)]
    size: usize,
    /// Frames in strip.png.
    #[arg(long, default_value = "8", value_parser = parse_positive)]
    strip_frames: usize,
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("warn")),
        )
        .with_writer(std::io::stderr)
        .init();
    let result = match Cli::parse().command {
        Command::Solve(args) => run_solve(args),
        Command::Rollout(args) => run_rollout(args),
        Command::Run(args) => run_protocol(args),
        Command::Calibrate(args) => run_calibrate(args),
        Command::Sweep(args) => run_sweep(args),
        Command::Conformance(args) => run_conformance(args),
        Command::Docs(args) => eval::docs::write_docs(&args.results, &args.configs, &args.docs)
            .map_err(anyhow::Error::from)
            .map(|written| {
                for path in written {
                    println!("wrote {}", path.display());
                }
            }),
        Command::List(args) => run_list(args),
        Command::Status(args) => run_status(args),
        Command::Unit(args) => run_unit(args),
        Command::Merge(args) => run_merge(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // The cause chain on one line, without anyhow's backtrace.
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run_conformance(args: ConformanceArgs) -> anyhow::Result<()> {
    let file = eval::conformance::read_reference(&args.reference)?;
    let report = eval::conformance::run(&file)?;
    println!("reference: {}", file.source);
    print!("{}", report.table());
    if args.json {
        println!(
            "{}",
            serde_json::json!({ "groups": report.groups, "records": report.records })
        );
    }
    Ok(())
}

/// A bar on stderr, hidden when stderr is not a terminal.
fn progress_bar(len: usize, what: &str) -> ProgressBar {
    let target = if std::io::stderr().is_terminal() {
        ProgressDrawTarget::stderr()
    } else {
        ProgressDrawTarget::hidden()
    };
    let bar = ProgressBar::with_draw_target(Some(len as u64), target);
    let template =
        format!("{{prefix}} [{{bar:30}}] {{pos}}/{{len}} {what} {{elapsed}} (eta {{eta}})");
    if let Ok(style) = ProgressStyle::with_template(&template) {
        bar.set_style(style.progress_chars("=> "));
    }
    bar.enable_steady_tick(Duration::from_millis(200));
    bar
}

fn run_solve(args: SolveArgs) -> anyhow::Result<()> {
    let config = SolveConfig {
        task: args.task.to_string(),
        mode: args.controller,
        robot: args.robot,
        seeds: args.seeds.0,
        threads: args.threads,
    };
    let bar = progress_bar(config.seeds.len(), "seeds");
    bar.set_prefix(format!("{} {}", config.task, config.mode));
    let report = solve(&config, &|_| bar.inc(1))
        .with_context(|| format!("csa solve {} {}", config.task, config.mode))?;
    bar.finish_and_clear();
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        print_solve_table(&report);
    }
    Ok(())
}

fn print_solve_table(r: &SolveReport) {
    let mean = r.mean_steps.map_or("-".to_string(), |m| format!("{m:.1}"));
    let max = r.max_steps.map_or("-".to_string(), |m| m.to_string());
    let within = format!("within {}", r.max_episode_steps);
    println!(
        "{:<14} {:<18} {:>5} {:>6} {:>7} {:>9} {:>10} {:>4} {:>6} {:>10} {:>7}",
        "task",
        "controller",
        "n",
        "budget",
        "success",
        within,
        "mean steps",
        "max",
        "errors",
        "ms/episode",
        "threads"
    );
    println!(
        "{:<14} {:<18} {:>5} {:>6} {:>7.3} {:>9.3} {:>10} {:>4} {:>6} {:>10.1} {:>7}",
        r.task,
        r.controller,
        r.n,
        r.budget,
        r.success_rate,
        r.success_rate_within_max_episode_steps,
        mean,
        max,
        r.n_errors,
        r.wall_ms_per_episode,
        r.threads
    );
    let failed: Vec<String> = r
        .failures()
        .map(|e| match &e.error {
            Some(reason) => format!("{} ({}: {reason})", e.seed, e.final_phase),
            None => format!("{} ({})", e.seed, e.final_phase),
        })
        .collect();
    if !failed.is_empty() {
        println!("failed seeds (final phase): {}", failed.join(", "));
    }
}

fn run_rollout(args: RolloutArgs) -> anyhow::Result<()> {
    if let Some(path) = &args.config {
        return run_deployed_rollout(&args, path);
    }
    let config = RolloutConfig {
        task: args
            .task
            .expect("clap requires --task without --config")
            .to_string(),
        mode: args.controller,
        seed: args.seed.expect("clap requires --seed without --config"),
        camera: args.camera,
        every: args.every,
        size: args.size,
        strip_frames: args.strip_frames,
    };
    let budget = tasks::task_entry(&config.task)?.solver_budget;
    let bar = progress_bar(budget, "steps");
    bar.set_prefix(format!("{} seed {}", config.task, config.seed));
    let recording = rollout(&config, &mut |_| bar.inc(1))
        .with_context(|| format!("csa rollout {} seed {}", config.task, config.seed))?;
    bar.finish_and_clear();
    let files = recording.write(&args.out)?;
    let t = &recording.trajectory;
    match t.success_step {
        Some(step) => println!(
            "{} {} seed {}: success at step {step} ({} frames)",
            t.task,
            t.controller,
            t.seed,
            recording.frames.len()
        ),
        None => println!(
            "{} {} seed {}: no success within {} steps, final phase {} ({} frames)",
            t.task,
            t.controller,
            t.seed,
            t.budget,
            t.final_phase,
            recording.frames.len()
        ),
    }
    for path in [&files.gif, &files.strip, &files.trajectory] {
        println!("wrote {}", path.display());
    }
    Ok(())
}

fn run_deployed_rollout(args: &RolloutArgs, path: &Path) -> anyhow::Result<()> {
    let protocol = eval::protocol::Protocol::load(path)?;
    let mix = args.mix.expect("clap requires --mix with --config");
    let seed = args.seed.unwrap_or(protocol.common.first_seed);
    eprintln!(
        "fitting {} seed {seed}, then {} episode(s) on {mix}",
        protocol.id(),
        args.arm.len()
    );
    let recording = eval::rollout::deployed_rollout(
        &protocol,
        seed,
        args.episode,
        mix,
        &args.arm,
        &mut |arm| {
            eprintln!("recording {arm}");
        },
    )
    .with_context(|| format!("csa rollout --config {}", path.display()))?;
    let files = recording.write(&args.out)?;
    for arm in &recording.episode.arms {
        println!(
            "{} on {mix}, seed {seed}, episode {}: {} after {} steps",
            arm.arm,
            recording.episode.episode_seed,
            if arm.success { "success" } else { "failure" },
            arm.steps
        );
    }
    for path in std::iter::once(&files.gif)
        .chain(&files.strips)
        .chain(std::iter::once(&files.episode))
    {
        println!("wrote {}", path.display());
    }
    Ok(())
}

fn run_sweep(args: SweepArgs) -> anyhow::Result<()> {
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

/// Runs `work` on a rayon pool of `threads` workers, or on the global pool (one per core).
fn on_threads<T: Send>(
    threads: Option<usize>,
    work: impl FnOnce() -> T + Send,
) -> anyhow::Result<T> {
    Ok(match threads {
        Some(n) => rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()?
            .install(work),
        None => work(),
    })
}

fn run_protocol(args: RunArgs) -> anyhow::Result<()> {
    let spec = eval::run::work::WorkSpec::Run {
        config: args.config.clone(),
        quick: args.quick,
        seeds: args.seeds,
    };
    execute(
        &spec,
        &How {
            results: &args.results,
            fresh: args.fresh,
            threads: args.threads,
            json: args.json,
            backend: &args.backend,
        },
    )
}

/// What `csa run` and `csa sweep` share: where results go and which backend runs the units.
struct How<'a> {
    results: &'a std::path::Path,
    fresh: bool,
    threads: Option<usize>,
    json: bool,
    backend: &'a BackendArgs,
}

/// `csa run` and `csa sweep`: the same work, on the chosen backend.
fn execute(spec: &eval::run::work::WorkSpec, how: &How) -> anyhow::Result<()> {
    let verb = match spec {
        eval::run::work::WorkSpec::Run { .. } => "run",
        eval::run::work::WorkSpec::Sweep { .. } => "sweep",
    };
    let context = || format!("csa {verb} {}", spec.config().display());
    match how.backend.backend {
        Backend::Local => {
            let b = how.backend;
            if b.submit
                || b.wait
                || b.wait_timeout.is_some()
                || b.slurm_options() != eval::run::slurm::SlurmOptions::default()
            {
                anyhow::bail!(
                    "--submit, --wait, --wait-timeout and the Slurm options need --backend slurm"
                );
            }
            let work = spec.build().with_context(context)?;
            let units = work.units().len();
            let bar = progress_bar(units, "units");
            bar.set_prefix(run_name(&work, how.results));
            let start = std::time::Instant::now();
            let run = || eval::run::work::run_local(&work, how.results, how.fresh, &|_| bar.inc(1));
            let report = on_threads(how.threads, run)?.with_context(context)?;
            bar.finish_and_clear();
            let seconds = start.elapsed().as_secs_f64();
            let per_unit = if report.computed > 0 {
                format!(
                    ", {:.1} s per computed unit",
                    seconds / report.computed as f64
                )
            } else {
                String::new()
            };
            eprintln!(
                "{}: {units} units: {} computed, {} resumed ({seconds:.1} s{per_unit}); wrote {}",
                run_name(&work, how.results),
                report.computed,
                report.resumed,
                report.dir.display()
            );
            if report.resumed > 0 {
                eprintln!(
                    "resumed units were read from their seed files, not recomputed; add --fresh \
                     to recompute every unit"
                );
            }
            print_merged(&work, &report.merged, how.json)
        }
        Backend::Slurm => run_slurm(spec, how).with_context(context),
    }
}

/// `stack-residual/main`, `stack-residual/sweep-<name>`.
fn run_name(work: &eval::run::work::Work, results: &std::path::Path) -> String {
    let dir = work.dir(results);
    dir.strip_prefix(results)
        .unwrap_or(&dir)
        .display()
        .to_string()
}

fn print_merged(
    work: &eval::run::work::Work,
    merged: &eval::run::work::Merged,
    json: bool,
) -> anyhow::Result<()> {
    use eval::run::work::{Merged, Work};
    match (work, merged) {
        (_, Merged::Run(summary)) => {
            if json {
                println!("{}", serde_json::to_string(summary)?);
            } else {
                print!("{}", summary.table_markdown());
            }
        }
        (Work::Sweep(sweep), Merged::Sweep(summary)) => {
            print!("{}", eval::sweep::table_markdown(sweep, summary));
            if json {
                println!("{}", serde_json::to_string(summary)?);
            }
        }
        (Work::Run { .. }, Merged::Sweep(_)) => unreachable!("a run merges into a summary"),
    }
    Ok(())
}

fn run_slurm(spec: &eval::run::work::WorkSpec, how: &How) -> anyhow::Result<()> {
    let flags = how.backend.slurm_options();
    let table = eval::protocol::Protocol::load(spec.config())?.slurm;
    let options = table.overridden_by(&flags);
    let csa = std::env::current_exe().context("cannot find the csa binary for the array tasks")?;
    let eval::run::slurm::Preparation {
        work,
        prepared,
        still_active,
    } = eval::run::slurm::prepare(spec, how.results, how.fresh, &options, &csa)?;
    let name = run_name(&work, how.results);
    if still_active > 0 {
        eprintln!(
            "{name}: {still_active} unit(s) are still queued or running in earlier submissions; \
             they are not submitted again (`csa status {}`)",
            work.dir(how.results).display()
        );
    }
    let Some(mut prepared) = prepared else {
        if still_active > 0 {
            return Ok(());
        }
        eprintln!("{name}: every unit already has its seed file; merged here, nothing submitted");
        let merged = work.merge(how.results)?;
        return print_merged(&work, &merged, how.json);
    };
    let s = &prepared.submission;
    eprintln!(
        "{name}: {} of {} units pending, in {} array task(s) of {} unit(s); wrote {}",
        s.units.len(),
        work.units().len(),
        s.tasks(),
        s.units_per_task,
        prepared.dir.display()
    );
    if !how.backend.submit && !how.backend.wait {
        println!(
            "sbatch --parsable {}    # prints ARRAY_ID",
            prepared.array_script().display()
        );
        println!(
            "sbatch --dependency=afterany:ARRAY_ID {}",
            prepared.merge_script().display()
        );
        eprintln!("(not submitted: add --submit, or --wait to also wait for the jobs)");
        return Ok(());
    }
    let tasks = prepared.submission.tasks();
    let (array, merge) = eval::run::slurm::submit(&mut prepared)?;
    println!(
        "submitted array job {array} ({tasks} tasks) and merge job {merge} (afterany:{array})"
    );
    if !how.backend.wait {
        eprintln!(
            "follow with `csa status {}`; rerun the command to resubmit units that fail",
            work.dir(how.results).display()
        );
        return Ok(());
    }
    let bar = progress_bar(tasks, "array tasks");
    bar.set_prefix(format!("{name} slurm {array}"));
    let timeout = how
        .backend
        .wait_timeout
        .map(|s| Duration::from_secs(s as u64));
    let waited = eval::run::slurm::wait(&prepared, Duration::from_secs(1), timeout, &|done, _| {
        bar.set_position(done as u64)
    });
    bar.finish_and_clear();
    waited?;
    eprintln!(
        "{name}: jobs {array} and {merge} completed; merged into {}",
        work.dir(how.results).display()
    );
    let merged = work.read_merged(how.results)?;
    print_merged(&work, &merged, how.json)
}

fn run_unit(args: UnitArgs) -> anyhow::Result<()> {
    let units = on_threads(args.threads, || {
        eval::run::slurm::run_task(&args.submission, args.index)
    })?
    .with_context(|| format!("csa unit {} task {}", args.submission.display(), args.index))?;
    eprintln!("task {}: {} unit(s) done", args.index, units.len());
    Ok(())
}

fn run_merge(args: MergeArgs) -> anyhow::Result<()> {
    let (work, merged) = eval::run::slurm::merge(&args.submission)
        .with_context(|| format!("csa merge {}", args.submission.display()))?;
    let results = eval::run::slurm::Submission::read(&args.submission)?.results;
    eprintln!("merged {}", work.dir(&results).display());
    print_merged(&work, &merged, false)
}

fn run_status(args: StatusArgs) -> anyhow::Result<()> {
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

fn run_calibrate(args: CalibrateArgs) -> anyhow::Result<()> {
    let protocol = eval::protocol::Protocol::load(&args.config)?;
    println!(
        "single-factor table of {} (rule: {})",
        protocol.id(),
        eval::rules::calibration_rule_text()
    );
    let mut header = format!("{:>6}", "seed");
    for factor in csa_core::Factor::ALL {
        header += &format!(
            " {:>10} {:>10}",
            format!("{factor} zero"),
            format!("{factor} own")
        );
    }
    println!("{header} {:>5}", "rule");
    for seed in args.seeds.0 {
        let table = protocol.kind().singles(&protocol, seed)?;
        let mut row = format!("{seed:>6}");
        for (_, scores) in &table {
            row += &format!(" {:>10.2} {:>10.2}", scores.zero_shot, scores.own_inverse);
        }
        let met = table.iter().all(|(_, s)| s.meets_rule());
        println!("{row} {:>5}", if met { "met" } else { "NOT" });
    }
    Ok(())
}

fn run_list(args: ListArgs) -> anyhow::Result<()> {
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
