//! Running the scripted solvers over many seeds (`csa solve`).
//!
//! Each seed is one episode of the task's scripted solver within the task's fixed solver
//! budget ([`tasks::TaskEntry::solver_budget`]), ending at the first success as ManiSkill's
//! episodes do. Seeds run in parallel on a rayon pool of the requested size; every episode
//! is reset from its own seed, and the results are collected per seed and aggregated in seed
//! order, so the report (timings aside) is the same at any thread count.
//!
//! An episode whose simulation fails (MuJoCo error, divergence) counts as a failure with its
//! reason and the run goes on (DESIGN §10). This module prints nothing; the caller gets a
//! callback per finished episode for its progress display.

use std::sync::Arc;
use std::time::Instant;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use tasks::run_episode;
use tasks::solver::Solver;
use tasks::{ControlMode, Env, EnvOptions, RobotVariant, TaskError, task_entry};

/// What to solve: a validated configuration, with explicit seeds.
#[derive(Debug, Clone, PartialEq)]
pub struct SolveConfig {
    /// A registered task name, e.g. `"StackCube-v1"`.
    pub task: String,
    pub mode: ControlMode,
    /// The robot, if not the task's default (ManiSkill's `robot_uids`).
    pub robot: Option<RobotVariant>,
    /// The seeds, one episode each, in report order. Duplicates are allowed but counted
    /// twice.
    pub seeds: Vec<u64>,
    /// Worker threads; `None` uses rayon's global pool (one per core).
    pub threads: Option<usize>,
}

/// One episode's outcome.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeSummary {
    pub seed: u64,
    pub success: bool,
    /// The first control step (1-based) at which the success test passed.
    pub success_step: Option<usize>,
    /// Control steps run.
    pub steps: usize,
    /// The solver's phase at the end (`"error"` if the episode failed to run).
    pub final_phase: String,
    /// Why the episode could not run to its end (a MuJoCo error or divergence).
    pub error: Option<String>,
    /// Wall time of this episode (ms), on its worker thread.
    pub wall_ms: f64,
}

/// The aggregate over all seeds, in seed order. `task`, `controller`, `n`, `success_rate`,
/// `mean_steps` and `wall_ms_per_episode` are the fixed core other tools read.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SolveReport {
    pub task: String,
    /// The control mode's ManiSkill name.
    pub controller: String,
    /// Number of episodes.
    pub n: usize,
    /// Fraction of episodes that succeeded within the budget.
    pub success_rate: f64,
    /// Mean first-success step over the successful episodes (`None` if none succeeded).
    pub mean_steps: Option<f64>,
    /// Wall-clock time of the whole run divided by `n` (ms): throughput, so it shrinks
    /// with more threads.
    pub wall_ms_per_episode: f64,
    /// Mean of the episodes' own wall times (ms): cost of one episode on one thread.
    pub episode_ms_mean: f64,
    pub successes: usize,
    /// The solver budget (control steps per episode).
    pub budget: usize,
    /// The task's own `max_episode_steps` (ManiSkill's, 50 for the tabletop tasks).
    pub max_episode_steps: usize,
    /// Fraction of episodes that succeeded within `max_episode_steps`.
    pub success_rate_within_max_episode_steps: f64,
    /// Largest first-success step.
    pub max_steps: Option<usize>,
    /// Episodes that could not run to their end.
    pub n_errors: usize,
    /// Worker threads used.
    pub threads: usize,
    pub episodes: Vec<EpisodeSummary>,
}

impl SolveReport {
    /// The episodes that did not succeed.
    pub fn failures(&self) -> impl Iterator<Item = &EpisodeSummary> {
        self.episodes.iter().filter(|e| !e.success)
    }
}

/// A worker's environment and solver, reused across the seeds it runs.
type Worker = Result<(Env, Box<dyn Solver>), String>;

fn make_worker(
    task: &str,
    model: &Arc<mujoco::Model>,
    mode: ControlMode,
    robot: Option<RobotVariant>,
) -> Worker {
    let options = EnvOptions {
        control_mode: mode,
        robot,
        ..EnvOptions::default()
    };
    let env = Env::with_model(task, model.clone(), options).map_err(|e| e.to_string())?;
    let solver = env.solver();
    Ok((env, solver))
}

fn run_seed(worker: &mut Worker, seed: u64, budget: usize) -> EpisodeSummary {
    let (env, solver) = match worker {
        Ok((env, solver)) => (env, solver),
        Err(reason) => {
            return EpisodeSummary {
                seed,
                success: false,
                success_step: None,
                steps: 0,
                final_phase: "error".to_string(),
                error: Some(reason.clone()),
                wall_ms: 0.0,
            };
        }
    };
    let start = Instant::now();
    let result = run_episode(env, solver.as_mut(), seed, budget);
    let wall_ms = start.elapsed().as_secs_f64() * 1e3;
    match result {
        Ok(r) => EpisodeSummary {
            seed,
            success: r.success,
            success_step: r.success_step,
            steps: r.steps,
            final_phase: r.final_phase.name().to_string(),
            error: None,
            wall_ms,
        },
        Err(e) => {
            tracing::warn!(seed, error = %e, "episode failed");
            EpisodeSummary {
                seed,
                success: false,
                success_step: None,
                steps: env.elapsed_steps(),
                final_phase: solver.phase().name().to_string(),
                error: Some(e.to_string()),
                wall_ms,
            }
        }
    }
}

/// Runs the task's scripted solver on every seed of `config` and aggregates in seed order.
/// `on_episode` is called (from worker threads) as each episode ends.
///
/// Fails only if the task is unknown or its scene does not load; episode failures are
/// counted in the report.
pub fn solve(
    config: &SolveConfig,
    on_episode: &(dyn Fn(&EpisodeSummary) + Sync),
) -> Result<SolveReport, TaskError> {
    let _span = tracing::info_span!("solve", task = %config.task, mode = %config.mode).entered();
    let entry = task_entry(&config.task)?;
    let model = Arc::new(entry.load_model_as(config.robot)?);
    // One env up front, so a task that cannot be built fails the run rather than every seed.
    let probe = Env::with_model(
        entry.name,
        model.clone(),
        EnvOptions {
            control_mode: config.mode,
            robot: config.robot,
            ..EnvOptions::default()
        },
    )?;
    let budget = entry.solver_budget;
    let max_episode_steps = probe.max_episode_steps();
    drop(probe);

    let run = || -> Vec<EpisodeSummary> {
        config
            .seeds
            .par_iter()
            .map_init(
                || make_worker(entry.name, &model, config.mode, config.robot),
                |worker, &seed| {
                    let summary = run_seed(worker, seed, budget);
                    on_episode(&summary);
                    summary
                },
            )
            .collect()
    };
    let start = Instant::now();
    let (episodes, threads) = match config.threads {
        None => (run(), rayon::current_num_threads()),
        Some(n) => match rayon::ThreadPoolBuilder::new().num_threads(n).build() {
            Ok(pool) => (pool.install(run), n),
            Err(e) => {
                // The results do not depend on the thread count, so the global pool is a
                // safe fallback.
                tracing::warn!(threads = n, error = %e, "could not build the thread pool; using the global one");
                (run(), rayon::current_num_threads())
            }
        },
    };
    let total_ms = start.elapsed().as_secs_f64() * 1e3;

    let n = episodes.len();
    let success_steps: Vec<usize> = episodes.iter().filter_map(|e| e.success_step).collect();
    let successes = success_steps.len();
    let within = success_steps
        .iter()
        .filter(|&&s| s <= max_episode_steps)
        .count();
    let rate = |k: usize| if n == 0 { 0.0 } else { k as f64 / n as f64 };
    let mean_steps =
        (successes > 0).then(|| success_steps.iter().sum::<usize>() as f64 / successes as f64);
    let report = SolveReport {
        task: entry.name.to_string(),
        controller: config.mode.name().to_string(),
        n,
        success_rate: rate(successes),
        mean_steps,
        wall_ms_per_episode: if n == 0 { 0.0 } else { total_ms / n as f64 },
        episode_ms_mean: if n == 0 {
            0.0
        } else {
            episodes.iter().map(|e| e.wall_ms).sum::<f64>() / n as f64
        },
        successes,
        budget,
        max_episode_steps,
        success_rate_within_max_episode_steps: rate(within),
        max_steps: success_steps.iter().copied().max(),
        n_errors: episodes.iter().filter(|e| e.error.is_some()).count(),
        threads,
        episodes,
    };
    tracing::info!(
        success_rate = report.success_rate,
        n = report.n,
        "solve finished"
    );
    Ok(report)
}
