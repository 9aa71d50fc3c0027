//! `csa profile`: where one seed of a protocol spends its wall time, phase by phase.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use csa_core::profile::Profile;

#[derive(Debug, Args)]
pub(crate) struct ProfileArgs {
    /// Protocol config file, e.g. configs/stack-residual.toml.
    #[arg(long)]
    pub(crate) config: PathBuf,
    /// The seed to profile (computed exactly as `csa run` computes it; default: the
    /// protocol's first evaluation seed).
    #[arg(long)]
    pub(crate) seed: Option<u64>,
    /// Profile the smoke configuration (`csa run --quick`'s settings).
    #[arg(long)]
    pub(crate) quick: bool,
    /// Also write the seed's result here (the bytes `csa run` writes to seeds/<n>.json).
    #[arg(long)]
    pub(crate) out: Option<PathBuf>,
    /// Print one JSON object (the last line of stdout) instead of a table.
    #[arg(long)]
    pub(crate) json: bool,
}

pub(crate) fn run(args: ProfileArgs) -> anyhow::Result<()> {
    let protocol = eval::protocol::Protocol::load(&args.config)?;
    let protocol = if args.quick {
        protocol.quick()
    } else {
        protocol
    };
    let seed = args.seed.unwrap_or(protocol.common.first_seed);
    eprintln!(
        "profiling seed {} of {} ({} kind) on one thread…",
        seed,
        protocol.id(),
        protocol.kind().name()
    );
    let (result, profile) = eval::protocol::profile_seed(&protocol, seed)?;
    if let Some(out) = &args.out {
        let json = serde_json::to_vec_pretty(&result).expect("seed records serialize");
        std::fs::write(out, json).with_context(|| format!("writing {}", out.display()))?;
    }
    if args.json {
        println!(
            "{}",
            as_json(protocol.id(), protocol.kind().name(), &profile)
        );
    } else {
        print!("{}", table(protocol.id(), seed, &profile));
    }
    Ok(())
}

/// The phases by self time, largest first.
fn sorted(profile: &Profile) -> Vec<(&str, csa_core::profile::Phase)> {
    let mut phases: Vec<_> = profile
        .phases
        .iter()
        .map(|(n, p)| (n.as_str(), *p))
        .collect();
    phases.sort_by(|a, b| b.1.self_time.cmp(&a.1.self_time).then(a.0.cmp(b.0)));
    phases
}

fn table(id: &str, seed: u64, profile: &Profile) -> String {
    let wall = profile.wall.as_secs_f64();
    let mut out = format!(
        "{id}, seed {seed}: {wall:.1} s wall on one thread\n\n\
         | phase | calls | self time (s) | share |\n|---|---:|---:|---:|\n"
    );
    for (name, phase) in sorted(profile) {
        let t = phase.self_time.as_secs_f64();
        out += &format!(
            "| {name} | {} | {t:.2} | {:.1}% |\n",
            phase.calls,
            if wall > 0.0 { 100.0 * t / wall } else { 0.0 }
        );
    }
    out
}

fn as_json(id: &str, kind: &str, profile: &Profile) -> serde_json::Value {
    let phases: Vec<serde_json::Value> = sorted(profile)
        .into_iter()
        .map(|(name, p)| {
            serde_json::json!({
                "phase": name,
                "calls": p.calls,
                "self_seconds": p.self_time.as_secs_f64(),
            })
        })
        .collect();
    serde_json::json!({
        "protocol": id,
        "kind": kind,
        "wall_seconds": profile.wall.as_secs_f64(),
        "phases": phases,
    })
}
