//! The workspace's one automation entry point (`cargo xtask <command>`, aliased in
//! `.cargo/config.toml`). CI runs the same commands a person does.
//!
//! - `reproduce`: checks (and as root installs) the system packages, builds, regenerates the
//!   results under `results/`.
//! - `test`: the same setup, then the whole test suite.
//! - `bench [--json] [--quick]`: performance against the C baseline (DESIGN §9); `--quick`
//!   checks that every measurement runs and reports every key (`test` runs it).
//! - `profile [--config C] [--seed N] [--quick]`: where one seed's wall time goes, phase by
//!   phase (`csa profile`), for one config or for the first config of every kind; the tables
//!   also go to `target/profile/<protocol>.md`.
//! - `python [--test]`: the `csa` Python package's wheel, installed into
//!   `target/python/venv`; with `--test`, into a fresh environment, then its pytest suite and
//!   `python -m csa.bench --quick` (what `test` runs).
//! - `deps`: only the system-package check.
//! - `bench-slurm`: the Slurm backend's overhead against the local one.
//! - `slurm-up`, `slurm-down`, `slurm-status`: a real one-node Slurm on this machine
//!   (`xtask/slurm_local.sh`), for `--backend slurm` and its tests. `test` brings it up
//!   around the test suite, so the Slurm backend's test runs against the real thing.
//!
//! It depends on no crate of ours, so it builds on a machine that lacks MuJoCo and can then
//! install it.

mod bench;
mod packages;
mod process;
mod python;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};

use clap::{Parser, Subcommand};
use process::{cargo, cargo_with_env, run};

#[derive(Debug, Parser)]
#[command(name = "cargo xtask", about = "Automation for the CSA workspace")]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Debug, clap::Args)]
struct ReproduceArgs {
    /// Only this protocol (e.g. stack-residual); default: all of them.
    #[arg(long)]
    protocol: Option<String>,
    /// Override each protocol's seed count (`csa run --n-seeds`).
    #[arg(long = "n-seeds")]
    n_seeds: Option<usize>,
    /// A small smoke run (2 seeds, 1 episode per arm and mix) into results/<protocol>/quick/.
    #[arg(long)]
    quick: bool,
    /// Recompute every seed instead of resuming from the seed files already in results/.
    #[arg(long)]
    fresh: bool,
    /// Worker threads for the protocols (default: one per core).
    #[arg(long)]
    threads: Option<usize>,
}

#[derive(Debug, clap::Args)]
struct ProfileArgs {
    /// Only this config (e.g. configs/stack-vision.toml); default: the first config of each
    /// protocol kind.
    #[arg(long)]
    config: Option<PathBuf>,
    /// The seed to profile (default: each protocol's first evaluation seed).
    #[arg(long)]
    seed: Option<u64>,
    /// Profile the smoke settings (`csa run --quick`) with the test build: a check that the
    /// profile runs (what `cargo xtask test` does); its times mean little.
    #[arg(long)]
    quick: bool,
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
        /// Only check that every measurement runs and reports every key, with a few steps
        /// and the test build (what `cargo xtask test` runs; the numbers mean nothing).
        #[arg(long)]
        quick: bool,
    },
    /// Time one seed phase by phase (probes, fits, each arm's closed loops, rendering, BC
    /// training): of one config, or of the first config of every kind.
    Profile(ProfileArgs),
    /// Build the Python package's wheel and install it into target/python/venv.
    Python {
        /// Instead: the wheel into a fresh environment, then its pytest suite and the quick
        /// bench (the step `test` runs).
        #[arg(long)]
        test: bool,
    },
    /// Check the system packages the build needs (and install them as root).
    Deps,
    /// Install (as root) and start a one-node Slurm on localhost; returns once it is idle.
    SlurmUp,
    /// Cancel its jobs and stop the one-node Slurm that slurm-up started.
    SlurmDown,
    /// Exit 0 iff the one-node Slurm is up and its node answers.
    SlurmStatus,
    /// The Slurm backend's overhead per unit and per task against the local backend
    /// (xtask/bench_slurm.sh), on the one-node Slurm (started if it is down).
    BenchSlurm,
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    let root = workspace_root();
    std::env::set_current_dir(&root).with_context(|| format!("cannot enter {}", root.display()))?;
    match cli.command {
        Cmd::Deps => packages::ensure(),
        Cmd::Test { cargo_args } => {
            packages::ensure()?;
            packages::ensure_slurm()?;
            // The Slurm backend's test needs a cluster: failing to start one fails the run,
            // and the test itself fails (not skips) when CSA_REQUIRE_SLURM is set.
            // A cluster that was already up (`cargo xtask slurm-up`) stays up afterwards.
            let was_up = slurm_quiet(&root, "status");
            slurm(&root, "up").context(
                "cannot start the one-node Slurm the backend test needs (see the lines above)",
            )?;
            let mut args = vec!["test", "--workspace", "--no-fail-fast"];
            args.extend(cargo_args.iter().map(String::as_str));
            // Point every Slurm client at this cluster, even where /etc/slurm/slurm.conf
            // belongs to another.
            let conf = format!("{SLURM_DIR}/slurm.conf");
            let tested = cargo_with_env(
                &args,
                &[("CSA_REQUIRE_SLURM", "1"), ("SLURM_CONF", conf.as_str())],
            );
            let stopped = if was_up { Ok(()) } else { slurm(&root, "down") };
            // The README's bench and profile, in their quick modes on what the tests just
            // built.
            let benched = bench::run(&root, false, bench::Scale::QUICK);
            let pythoned = python::test(&root);
            let profiled = profile(
                &root,
                &ProfileArgs {
                    config: Some(PathBuf::from("configs/stack-residual.toml")),
                    seed: None,
                    quick: true,
                },
            );
            tested?;
            stopped?;
            benched?;
            pythoned?;
            profiled
        }
        Cmd::Python { test } => {
            packages::ensure()?;
            if test {
                python::test(&root)
            } else {
                python::python(&root)
            }
        }
        Cmd::Profile(args) => {
            packages::ensure()?;
            profile(&root, &args)
        }
        Cmd::SlurmUp => {
            packages::ensure_slurm()?;
            slurm(&root, "up")
        }
        Cmd::SlurmDown => slurm(&root, "down"),
        Cmd::SlurmStatus => slurm(&root, "status"),
        Cmd::BenchSlurm => {
            packages::ensure()?;
            packages::ensure_slurm()?;
            slurm(&root, "up")?;
            cargo(&["build", "--release", "-p", "csa"])?;
            run(Command::new("bash")
                .arg(root.join("xtask/bench_slurm.sh"))
                .arg(root.join("target/release/csa"))
                .env("SLURM_CONF", format!("{SLURM_DIR}/slurm.conf")))
        }
        Cmd::Reproduce(args) => {
            packages::ensure()?;
            reproduce(&root, &args)
        }
        Cmd::Bench { json, quick } => {
            packages::ensure()?;
            let scale = if quick {
                bench::Scale::QUICK
            } else {
                bench::Scale::FULL
            };
            bench::run(&root, json, scale)
        }
    }
}

fn reproduce(root: &Path, args: &ReproduceArgs) -> Result<()> {
    let started = Instant::now();
    cargo(&["build", "--release", "-p", "csa"])?;
    cargo(&["build", "--release", "-p", "mujoco", "--example", "smoke"])?;
    let frame = root.join("results/smoke/frame.png");
    run(Command::new(root.join("target/release/examples/smoke")).arg(&frame))?;

    let csa = root.join("target/release/csa");
    // The protocols are the configs, in the paper's order, as the registry lists them.
    let all = protocols(&csa)?;
    let chosen: Vec<&Listed> = match &args.protocol {
        Some(p) => match all.iter().find(|l| &l.id == p) {
            Some(found) => vec![found],
            None => bail!(
                "unknown protocol {p:?}; known: {}",
                all.iter()
                    .map(|l| l.id.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        },
        None => all.iter().collect(),
    };
    if !args.fresh && !args.quick {
        eprintln!(
            "reproduce: resuming from the seed files already in results/ (each run says how many \
             it resumed and computed); pass --fresh to recompute every seed"
        );
    }
    // Fits and closed loops one process computed, the next ones read instead of computing
    // again (`eval::protocol::memo`: `CSA_CACHE`, keyed by every input and by the build);
    // emptied first, so nothing is shared across runs of reproduce.
    let cache = root.join("target/reproduce-cache");
    if cache.exists() {
        std::fs::remove_dir_all(&cache)
            .with_context(|| format!("cannot empty {}", cache.display()))?;
    }
    let shared = |command: &mut Command| {
        command.env("CSA_CACHE", &cache);
    };
    let mut times = Vec::new();
    for Listed {
        id, config, sweeps, ..
    } in chosen
    {
        let run_started = Instant::now();
        // The calibration record (the single-factor table of the calibration seeds), which
        // the documents show: made when missing, remade with --fresh (not in a smoke run).
        let record = root
            .join("results")
            .join(id)
            .join("calibration/singles.json");
        if !args.quick && (args.fresh || !record.is_file()) {
            let mut command = Command::new(&csa);
            command
                .arg("calibrate")
                .arg("--config")
                .arg(config)
                .arg("--record");
            shared(&mut command);
            run(&mut command)?;
        }
        let mut command = Command::new(&csa);
        shared(&mut command);
        command.arg("run").arg("--config").arg(config);
        if let Some(n) = args.n_seeds {
            command.arg("--n-seeds").arg(n.to_string());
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
        let main_run = run_started.elapsed();
        let sweeps_started = Instant::now();
        // The robustness sweeps the config declares (its own seeds; not in a smoke run).
        if *sweeps > 0 && !args.quick {
            let mut command = Command::new(&csa);
            shared(&mut command);
            command
                .arg("sweep")
                .arg("--config")
                .arg(config)
                .arg("--planned");
            if let Some(n) = args.threads {
                command.arg("--threads").arg(n.to_string());
            }
            if args.fresh {
                command.arg("--fresh");
            }
            run(&mut command)?;
        }
        times.push((id.as_str(), main_run, sweeps_started.elapsed()));
    }
    if !args.quick {
        replay_maniskill_demos(root, &csa)?;
        run(Command::new(&csa).arg("docs"))?;
    }
    let rollout = root.join("results/rollouts/StackCube-v1-seed3");
    run(Command::new(&csa)
        .args(["rollout", "--task", "StackCube-v1", "--seed", "3", "--out"])
        .arg(&rollout))?;
    report_times(root, args, &times, started.elapsed())?;
    eprintln!("reproduce: done; see docs/CSA_*.md and results/");
    Ok(())
}

/// ManiSkill's own demonstrations (`../shared/reference/maniskill_demos/<task>/`) replayed
/// here, one report per task in `results/maniskill-replay/`, which `docs/SIM_TO_SIM.md` reads.
/// Paths are relative to the root, so the reports name the same file on every machine.
fn replay_maniskill_demos(root: &Path, csa: &Path) -> Result<()> {
    let demos = Path::new("../shared/reference/maniskill_demos");
    let mut tasks: Vec<String> = std::fs::read_dir(root.join(demos))
        .with_context(|| {
            format!(
                "the reference demonstrations are missing: {}",
                demos.display()
            )
        })?
        .filter_map(|entry| entry.ok())
        .filter(|entry| entry.path().join("trajectory.h5").is_file())
        .map(|entry| entry.file_name().to_string_lossy().into_owned())
        .collect();
    tasks.sort();
    for task in tasks {
        run(Command::new(csa)
            .current_dir(root)
            .arg("replay")
            .arg("--maniskill")
            .arg(demos.join(&task).join("trajectory.h5"))
            .arg("--out")
            .arg(format!("results/maniskill-replay/{task}.json"))
            .stdout(std::process::Stdio::null()))?;
    }
    Ok(())
}

/// Prints how long each protocol's main run and sweeps took, and writes the table to
/// `target/reproduce-times.md` (not under `results/`: times differ from run to run).
fn report_times(
    root: &Path,
    args: &ReproduceArgs,
    times: &[(&str, Duration, Duration)],
    total: Duration,
) -> Result<()> {
    let mode = match (args.quick, args.fresh) {
        (true, _) => "quick",
        (false, true) => "fresh",
        (false, false) => "resumed from the committed seed files",
    };
    let threads = args
        .threads
        .map_or_else(|| "one per core".to_string(), |n| n.to_string());
    let mut table = format!(
        "# cargo xtask reproduce: wall times\n\nMode: {mode}; threads: {threads}.\n\n\
         | protocol | main run (s) | sweeps (s) |\n|---|---:|---:|\n"
    );
    let (mut runs, mut sweeps) = (Duration::ZERO, Duration::ZERO);
    for (id, main_run, swept) in times {
        runs += *main_run;
        sweeps += *swept;
        table += &format!(
            "| {id} | {:.1} | {:.1} |\n",
            main_run.as_secs_f64(),
            swept.as_secs_f64()
        );
    }
    table += &format!(
        "| **all** | {:.1} | {:.1} |\n\nTotal, with the build, the smoke frame, the docs and \
         the rollout: {:.1} s ({:.1} min).\n",
        runs.as_secs_f64(),
        sweeps.as_secs_f64(),
        total.as_secs_f64(),
        total.as_secs_f64() / 60.0
    );
    eprint!("{table}");
    let path = root.join("target/reproduce-times.md");
    std::fs::write(&path, table).with_context(|| format!("cannot write {}", path.display()))
}

/// `cargo xtask profile`: `csa profile` on one config, or on the first config of every kind,
/// each table printed and written to `target/profile/<protocol>.md`.
fn profile(root: &Path, args: &ProfileArgs) -> Result<()> {
    let csa = if args.quick {
        // The test suite's build of the binary, asked for the way the suite asks (a no-op
        // after it): `cargo test --workspace` builds it for csa's tests with the features the
        // dev-dependencies add. `cargo build --workspace --bins` leaves those out, so it
        // resolved other features and rebuilt candle and csa-core: about three of a clean
        // CI run's 15.5 minutes (`bash .ci/run`, clean clone, 2 cores).
        cargo(&["test", "--quiet", "--workspace", "--no-run"])?;
        root.join("target/debug/csa")
    } else {
        cargo(&["build", "--release", "-p", "csa"])?;
        root.join("target/release/csa")
    };
    let configs: Vec<(String, PathBuf)> = match &args.config {
        Some(config) => vec![(
            config
                .file_stem()
                .map_or_else(|| "profile".into(), |s| s.to_string_lossy().into_owned()),
            config.clone(),
        )],
        None => {
            let mut first_of_kind: Vec<Listed> = Vec::new();
            for listed in protocols(&csa)? {
                if !first_of_kind.iter().any(|l| l.kind == listed.kind) {
                    first_of_kind.push(listed);
                }
            }
            first_of_kind
                .into_iter()
                .map(|l| (l.id, l.config))
                .collect()
        }
    };
    let dir = root.join("target/profile");
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    for (name, config) in configs {
        let mut command = Command::new(&csa);
        command.arg("profile").arg("--config").arg(&config);
        if let Some(seed) = args.seed {
            command.arg("--seed").arg(seed.to_string());
        }
        if args.quick {
            command.arg("--quick");
        }
        eprintln!("xtask: {command:?}");
        let out = command
            .stderr(std::process::Stdio::inherit())
            .output()
            .with_context(|| format!("cannot run {command:?}"))?;
        if !out.status.success() {
            bail!("{command:?} failed ({})", out.status);
        }
        let table = String::from_utf8_lossy(&out.stdout);
        if !table.contains("| phase | calls | self time (s) | share |") {
            bail!("{command:?} printed no profile table:\n{table}");
        }
        #[allow(
            clippy::print_stdout,
            reason = "the profile tables are what it reports"
        )]
        {
            println!("{table}");
        }
        let path = dir.join(format!("{name}.md"));
        std::fs::write(&path, table.as_bytes())
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    Ok(())
}

/// A protocol as `csa list` prints it.
#[derive(Debug, Clone)]
struct Listed {
    id: String,
    kind: String,
    config: PathBuf,
    /// How many sweeps its config declares.
    sweeps: usize,
}

/// `csa list`: every protocol, in the paper's order.
fn protocols(csa: &Path) -> Result<Vec<Listed>> {
    let out = Command::new(csa)
        .arg("list")
        .output()
        .with_context(|| format!("cannot run {} list", csa.display()))?;
    if !out.status.success() {
        bail!(
            "{} list failed: {}",
            csa.display(),
            String::from_utf8_lossy(&out.stderr)
        );
    }
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|line| match line.split('\t').collect::<Vec<_>>()[..] {
            [id, kind, config, sweeps] => Ok(Listed {
                id: id.to_string(),
                kind: kind.to_string(),
                config: PathBuf::from(config),
                sweeps: sweeps
                    .parse()
                    .with_context(|| format!("sweep count in {line:?}"))?,
            }),
            _ => bail!("unexpected line from csa list: {line:?}"),
        })
        .collect()
}

/// Where the one-node Slurm keeps its config, state and logs.
const SLURM_DIR: &str = "/tmp/csa-slurm";

/// `xtask/slurm_local.sh ACTION`.
fn slurm(root: &Path, action: &str) -> Result<()> {
    run(Command::new("bash")
        .arg(root.join("xtask/slurm_local.sh"))
        .arg(action)
        .env("SLURM_LOCAL_DIR", SLURM_DIR))
}

/// Whether `xtask/slurm_local.sh ACTION` succeeds, without its output.
fn slurm_quiet(root: &Path, action: &str) -> bool {
    Command::new("bash")
        .arg(root.join("xtask/slurm_local.sh"))
        .arg(action)
        .env("SLURM_LOCAL_DIR", SLURM_DIR)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("xtask lives in the workspace root")
        .to_path_buf()
}
