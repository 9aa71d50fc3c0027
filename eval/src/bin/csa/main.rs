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
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use clap::{Args, Parser, Subcommand};
use eval::rollout::{RolloutConfig, rollout};
use eval::solve::{SolveConfig, SolveReport, solve};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use tasks::ControlMode;
use tracing_subscriber::EnvFilter;

use args::{SeedList, parse_controller, parse_positive, parse_seed_range, parse_seeds, parse_task};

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
    /// Registered task, e.g. StackCube-v1, PickCube-v1, PushCube-v1.
    #[arg(long, value_parser = parse_task)]
    task: &'static str,
    /// Episode seed.
    #[arg(long)]
    seed: u64,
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
    let config = RolloutConfig {
        task: args.task.to_string(),
        mode: args.controller,
        seed: args.seed,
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

fn run_sweep(args: SweepArgs) -> anyhow::Result<()> {
    let protocol = eval::protocol::Protocol::load(&args.config)?;
    let mode = if args.singles {
        eval::sweep::SweepMode::Singles
    } else {
        eval::sweep::SweepMode::Arms
    };
    let sweeps = if args.planned {
        if protocol.sweeps.is_empty() {
            anyhow::bail!("{} declares no [[sweeps]]", args.config.display());
        }
        protocol
            .sweeps
            .iter()
            .map(|planned| eval::sweep::Sweep::planned(&protocol, planned))
            .collect::<Result<Vec<_>, _>>()?
    } else {
        let seeds = args
            .seeds
            .clone()
            .expect("clap requires --seeds without --planned");
        vec![eval::sweep::Sweep::new(
            protocol,
            args.set.clone(),
            mode,
            seeds,
            args.name.clone(),
        )?]
    };
    for sweep in &sweeps {
        run_one_sweep(sweep, &args)?;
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

fn run_one_sweep(sweep: &eval::sweep::Sweep, args: &SweepArgs) -> anyhow::Result<()> {
    let units = sweep.cells.len() * sweep.seeds().len();
    let bar = progress_bar(units, "cell seeds");
    bar.set_prefix(format!("{} sweep-{}", sweep.protocol.id(), sweep.name));
    let run = || eval::sweep::run(sweep, &args.results, args.fresh, &|| bar.inc(1));
    let start = std::time::Instant::now();
    let report = on_threads(args.threads, run)?
        .with_context(|| format!("csa sweep {}", args.config.display()))?;
    bar.finish_and_clear();
    eprintln!(
        "{}: {} cells x {} seeds: {} computed, {} resumed ({:.1} s); wrote {}",
        sweep.protocol.id(),
        sweep.cells.len(),
        sweep.seeds().len(),
        report.computed,
        report.resumed,
        start.elapsed().as_secs_f64(),
        report.dir.display()
    );
    if report.resumed > 0 {
        eprintln!("resumed units were not recomputed; add --fresh to recompute every unit");
    }
    print!("{}", eval::sweep::table_markdown(sweep, &report.summary));
    if args.json {
        println!("{}", serde_json::to_string(&report.summary)?);
    }
    Ok(())
}

fn run_protocol(args: RunArgs) -> anyhow::Result<()> {
    let mut protocol = eval::protocol::Protocol::load(&args.config)?;
    let run_name = if args.quick { "quick" } else { "main" };
    if args.quick {
        protocol = protocol.quick();
    }
    if let Some(n) = args.seeds {
        protocol = protocol.with_seeds(n);
    }
    let name = protocol.id().to_string();
    let bar = progress_bar(protocol.common.n_seeds, "seeds");
    bar.set_prefix(name.clone());
    let run = || {
        eval::protocol::run(&protocol, &args.results, run_name, args.fresh, &|_| {
            bar.inc(1)
        })
    };
    let start = std::time::Instant::now();
    let report = on_threads(args.threads, run)?
        .with_context(|| format!("csa run {}", args.config.display()))?;
    bar.finish_and_clear();
    // A resumed seed is read back, not recomputed: say so, and how to recompute.
    let seconds = start.elapsed().as_secs_f64();
    let per_seed = if report.computed > 0 {
        format!(
            ", {:.1} s per computed seed",
            seconds / report.computed as f64
        )
    } else {
        String::new()
    };
    eprintln!(
        "{name}: {} seeds: {} computed, {} resumed from {} ({seconds:.1} s{per_seed}); wrote {}",
        report.summary.n_seeds,
        report.computed,
        report.resumed,
        report.dir.join("seeds").display(),
        report.dir.display()
    );
    if report.resumed > 0 {
        eprintln!("{name}: resumed seeds were not recomputed; add --fresh to recompute every seed");
    }
    if args.json {
        println!("{}", serde_json::to_string(&report.summary)?);
    } else {
        print!("{}", report.summary.table_markdown());
    }
    Ok(())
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
    for p in eval::protocol::load_all(&args.configs)? {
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
