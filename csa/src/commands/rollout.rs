//! `csa rollout`: one recorded episode, of the source solver (`--task`) or of a protocol's
//! arms under a held-out mix (`--config`).

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::Args;
use csa_core::{ArmKind, Mask};
use eval::rollout::{RolloutConfig, rollout};
use tasks::ControlMode;

use crate::args::{arm, controller, parse_mask, parse_positive, parse_task};
use crate::progress::Progress;

#[derive(Debug, Args)]
pub(crate) struct RolloutArgs {
    /// Registered task, e.g. StackCube-v1, PickCube-v1, PushCube-v1: record a source solver
    /// episode.
    #[arg(long, value_parser = parse_task, required_unless_present = "config", conflicts_with = "config")]
    pub(crate) task: Option<&'static str>,
    /// A protocol config: record a deployed episode of each `--arm` under `--mix` instead.
    #[arg(long, requires = "mix")]
    pub(crate) config: Option<PathBuf>,
    /// With --config: the held-out mix, e.g. obs+dyn.
    #[arg(long, value_parser = parse_mask)]
    pub(crate) mix: Option<Mask>,
    /// With --config: arms, comma-separated, side by side in deployed.gif.
    #[arg(long, value_delimiter = ',', default_value = "zero_shot,compose", value_parser = arm())]
    pub(crate) arm: Vec<ArmKind>,
    /// With --config: which of the seed's evaluation episodes.
    #[arg(long, default_value = "0")]
    pub(crate) episode: usize,
    /// Episode seed (with --task), or protocol seed (with --config; default its first).
    #[arg(long, required_unless_present = "config")]
    pub(crate) seed: Option<u64>,
    /// Output folder (created if missing).
    #[arg(long)]
    pub(crate) out: PathBuf,
    /// Controller (action space).
    #[arg(long, default_value = "pd_ee_delta_pose", value_parser = controller())]
    pub(crate) controller: ControlMode,
    /// Camera to render (the scenes have render_camera, base_camera, hand_camera).
    #[arg(long, default_value = "render_camera")]
    pub(crate) camera: String,
    /// Render every K control steps (the GIF shows each frame for 50 ms × K).
    #[arg(long, default_value = "1", value_parser = parse_positive)]
    pub(crate) every: usize,
    /// Square image size in pixels, at most the scene's offscreen size (512).
    #[arg(long, default_value = "256", value_parser = parse_positive)]
    pub(crate) size: usize,
    /// Frames in strip.png.
    #[arg(long, default_value = "8", value_parser = parse_positive)]
    pub(crate) strip_frames: usize,
}

pub(crate) fn run(args: RolloutArgs) -> anyhow::Result<()> {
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
    let bar = Progress::new(
        budget,
        "steps",
        format!("{} seed {}", config.task, config.seed),
    );
    let recording = rollout(&config, &mut |_| bar.inc())
        .with_context(|| format!("csa rollout {} seed {}", config.task, config.seed))?;
    bar.finish();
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

pub(crate) fn run_deployed_rollout(args: &RolloutArgs, path: &Path) -> anyhow::Result<()> {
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
