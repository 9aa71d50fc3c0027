//! The true bounded ceiling of a drive shift beside the one-step one (`eval::ceiling`), on the
//! dynamics single of a protocol config: the controller's closed loop with each command
//! replaced by the clipped exact inverse (one step), and by the best bounded sequence the
//! receding-horizon search finds on the exact shifted simulator
//! (`eval::ceiling::search`), on the same episodes as the protocol's dynamics single.
//!
//! `cargo run --release -p eval --example bounded_ceiling -- CONFIG GAIN DAMPING
//!  [--seeds A..B] [--horizon H[,H...]] [--samples N] [--iterations N] [--tracked tcp|tcp-motion|drive]
//!  [--threads N]`
//!
//! Seeds default to the calibration seeds (0..6). Prints one line per ceiling: successes
//! out of episodes, the share of steps whose exact inverse was past the bound, and for the
//! search its summed planning cost against the one-step chain's on the same horizons.

#![allow(clippy::print_stdout)] // an example reports on the terminal

use std::path::Path;
use std::sync::Arc;

use csa_core::Mask;
use eval::ceiling::search::{
    BoundedSearch, CeilingEpisode, SearchSettings, Tracked, ceiling_episode,
};
use eval::deploy::source_spec;
use eval::protocol::Protocol;
use eval::protocol::streams::{Purpose, episode_seeds, rng};
use rayon::prelude::*;
use tasks::ShiftedEnv;

type Failure = Box<dyn std::error::Error + Send + Sync>;

fn main() -> Result<(), Failure> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let usage = "usage: bounded_ceiling CONFIG GAIN DAMPING [--seeds A..B] [--horizon H[,H...]] \
                 [--samples N] [--iterations N] [--tracked tcp|tcp-motion|drive] [--threads N]";
    if args.len() < 3 {
        return Err(usage.into());
    }
    let mut protocol = Protocol::load(Path::new(&args[0]))?;
    let (gain, damping): (f64, f64) = (args[1].parse()?, args[2].parse()?);
    let (mut seeds, mut horizons, mut threads) = (0..6u64, vec![5usize], 2usize);
    let mut settings = SearchSettings::default();
    let mut rest = args[3..].iter();
    while let Some(flag) = rest.next() {
        let value = rest
            .next()
            .ok_or_else(|| format!("{flag} needs a value; {usage}"))?;
        match flag.as_str() {
            "--seeds" => {
                let (a, b) = value
                    .split_once("..")
                    .ok_or_else(|| format!("--seeds {value}: write A..B"))?;
                seeds = a.parse()?..b.parse()?;
            }
            "--horizon" => horizons = value.split(',').map(str::parse).collect::<Result<_, _>>()?,
            "--samples" => settings.samples = value.parse()?,
            "--tracked" => {
                settings.tracked = match value.as_str() {
                    "tcp" => Tracked::Tcp,
                    "drive" => Tracked::Drive,
                    "tcp-motion" => Tracked::TcpMotion,
                    _ => {
                        return Err(
                            format!("--tracked {value}: write tcp, tcp-motion or drive").into()
                        );
                    }
                }
            }
            "--iterations" => settings.iterations = value.parse()?,
            "--threads" => threads = value.parse()?,
            _ => return Err(format!("unknown flag {flag}; {usage}").into()),
        }
    }
    protocol.spec = protocol
        .spec
        .with_value("dynamics.actuator_gain", gain)?
        .with_value("dynamics.joint_damping", damping)?;
    let scene = protocol.load_scene()?;
    let options = protocol.env_options();
    let task = protocol.common.task.clone();
    let mut jobs = Vec::new();
    for seed in seeds.clone() {
        let resolved = protocol
            .spec
            .sample(&mut rng(seed, Purpose::Spec))?
            .masked(Mask::DYNAMICS);
        let episodes = episode_seeds(seed, Purpose::Episodes, protocol.common.episodes_per_mix);
        for episode in episodes {
            jobs.push((seed, episode, resolved.clone()));
        }
    }
    println!(
        "{task} gain {gain} damping {damping}, seeds {seeds:?}, {} episodes; search: {:?} tracked, \
         {} samples, {} iterations, {} elites",
        jobs.len(),
        settings.tracked,
        settings.samples,
        settings.iterations,
        settings.elites
    );
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()?;
    let ceilings: Vec<Option<usize>> = std::iter::once(None)
        .chain(horizons.iter().map(|&h| Some(h)))
        .collect();
    for horizon in ceilings {
        let started = std::time::Instant::now();
        let results: Vec<Result<CeilingEpisode, Failure>> = pool.install(|| {
            jobs.par_iter()
                .map(
                    |(seed, episode, resolved)| -> Result<CeilingEpisode, Failure> {
                        let mut shifted = ShiftedEnv::with_source(
                            &task,
                            Arc::clone(&scene),
                            options.clone(),
                            resolved,
                        )?;
                        let mut search = match horizon {
                            None => None,
                            Some(horizon) => {
                                let source = ShiftedEnv::with_source(
                                    &task,
                                    Arc::clone(&scene),
                                    options.clone(),
                                    &source_spec(),
                                )?;
                                let settings = SearchSettings {
                                    horizon,
                                    ..settings
                                };
                                Some(BoundedSearch::new(
                                    source,
                                    gain,
                                    damping,
                                    settings,
                                    seed ^ episode,
                                )?)
                            }
                        };
                        Ok(ceiling_episode(
                            &mut shifted,
                            search.as_mut(),
                            gain,
                            damping,
                            *episode,
                        )?)
                    },
                )
                .collect()
        });
        let results = results.into_iter().collect::<Result<Vec<_>, _>>()?;
        let wins = results.iter().filter(|r| r.success).count();
        let steps: usize = results.iter().map(|r| r.steps).sum();
        let past: usize = results.iter().map(|r| r.past_bound).sum();
        let name = match horizon {
            None => "one-step ceiling (clipped exact inverse)".to_string(),
            Some(h) => format!("bounded search, horizon {h}"),
        };
        let mut line = format!(
            "{name}: {wins}/{} = {:.2}; exact inverse past the bound on {past}/{steps} steps ({:.0}%)",
            results.len(),
            wins as f64 / results.len() as f64,
            100.0 * past as f64 / steps as f64
        );
        if horizon.is_some() {
            let cost: f64 = results.iter().map(|r| r.cost).sum();
            let one: f64 = results.iter().map(|r| r.one_step_cost).sum();
            line += &format!(
                "; planning cost {:.3} of the one-step chain's ({cost:.1} / {one:.1})",
                cost / one
            );
        }
        println!("{line} [{:.0} s]", started.elapsed().as_secs_f64());
    }
    Ok(())
}
