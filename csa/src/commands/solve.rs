//! `csa solve`: a task's scripted solver on many seeds, its success rate as a table or JSON.

use anyhow::Context;
use clap::Args;
use eval::solve::{SolveConfig, SolveReport, solve};
use tasks::{ControlMode, RobotVariant};

use crate::args::{SeedList, controller, parse_positive, parse_seeds, parse_task, robot};
use crate::progress::Progress;

#[derive(Debug, Args)]
pub(crate) struct SolveArgs {
    /// Registered task, e.g. StackCube-v1, PickCube-v1, PushCube-v1.
    #[arg(long, value_parser = parse_task)]
    pub(crate) task: &'static str,
    /// Controller (action space).
    #[arg(long, default_value = "pd_ee_delta_pose", value_parser = controller())]
    pub(crate) controller: ControlMode,
    /// Robot (ManiSkill's robot uid), if not the task's default.
    #[arg(long, value_parser = robot())]
    pub(crate) robot: Option<RobotVariant>,
    /// Seeds: a half-open range A..B or a comma list.
    #[arg(long, default_value = "0..100", value_parser = parse_seeds)]
    pub(crate) seeds: SeedList,
    /// Print one JSON object (the last line of stdout) instead of a table.
    #[arg(long)]
    pub(crate) json: bool,
    /// Worker threads (default: one per core); results do not depend on it.
    #[arg(long, value_parser = parse_positive)]
    pub(crate) threads: Option<usize>,
}

pub(crate) fn run(args: SolveArgs) -> anyhow::Result<()> {
    let config = SolveConfig {
        task: args.task.to_string(),
        mode: args.controller,
        robot: args.robot,
        seeds: args.seeds.0,
        threads: args.threads,
    };
    let bar = Progress::new(
        config.seeds.len(),
        "seeds",
        format!("{} {}", config.task, config.mode),
    );
    let report = solve(&config, &|_| bar.inc())
        .with_context(|| format!("csa solve {} {}", config.task, config.mode))?;
    bar.finish();
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        print_solve_table(&report);
    }
    Ok(())
}

pub(crate) fn print_solve_table(r: &SolveReport) {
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
