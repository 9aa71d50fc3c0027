//! How far the TCP's frame turns over the command sequences a fit reads: per seed, the
//! largest angle between the frames one few-shot sequence is sent in (it starts at probe
//! state 0, `csa_core::identify`'s spread of one sequence over the probe states), and the
//! largest angle between the frames of all probe states (which the singles' sequences are
//! spread over). Then few-shot's estimate on `remap+frame` itself, from its own stream as a
//! run draws it: its coordinates and relative residual (`csa_core::identify::FewShotEstimate`),
//! which tell a search that stopped at a worse minimum from one that explains the probes.
//!
//! `cargo run --release -p eval --example frame_spread -- configs/stack-frame.toml 100..110`

#![allow(clippy::print_stdout)] // a diagnostic reports on the terminal

use csa_core::ident::frame::Frame;
use csa_core::identify::estimate_coordinates;
use csa_core::probe::{Deployment, ProbeSource};
use csa_core::{Factor, Mask};
use eval::protocol::Protocol;
use eval::protocol::pipeline::seed_probes;
use eval::protocol::streams::{Purpose, rng};

/// The angle of the rotation between two frames, in degrees.
fn angle(a: &Frame, b: &Frame) -> f64 {
    let cos = (((a.transpose() * b).trace() - 1.0) / 2.0).clamp(-1.0, 1.0);
    cos.acos().to_degrees()
}

fn spread(frames: &[Frame]) -> f64 {
    let mut widest: f64 = 0.0;
    for (i, a) in frames.iter().enumerate() {
        for b in &frames[i + 1..] {
            widest = widest.max(angle(a, b));
        }
    }
    widest
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let (config, seeds) = match args.as_slice() {
        [_, config, seeds] => (config, seeds),
        _ => return Err("usage: frame_spread CONFIG FIRST..END".into()),
    };
    let (first, end) = seeds.split_once("..").ok_or("seeds are FIRST..END")?;
    let protocol = Protocol::load(std::path::Path::new(config))?;
    let c = protocol.settings().residual().clone();
    let mix = Mask::of(&[Factor::Remap, Factor::Frame]);
    println!(
        "seed  one sequence from state 0 (deg)  all probe states (deg)  \
         few-shot on remap+frame: theta remap, deadzone, frame; relative residual"
    );
    for seed in first.parse::<u64>()?..end.parse::<u64>()? {
        let (mut probes, fits) = seed_probes(&protocol, seed)?;
        // Commands drawn as few-shot draws them (its own stream is not replayed here).
        let mut noise = rng(seed, Purpose::FewShot(mix));
        let commands: Vec<Vec<f64>> = (0..c.identify.sequence_len)
            .map(|_| probes.command_probe(0, &mut noise))
            .collect();
        let sequence = probes.execute_sequence(0, &commands, mix)?;
        let states: Vec<Frame> = (0..probes.n_states())
            .map(|s| probes.command_frame(s))
            .collect();
        let estimate = estimate_coordinates(
            &mut Deployment::new(&mut probes, mix),
            &fits,
            &c.identify,
            &mut rng(seed, Purpose::FewShot(mix)),
        )?;
        let theta = |f: Factor| estimate.theta.get(f);
        println!(
            "{seed}  {:.1}  {:.1}  {:+.3} {:+.3} {:+.3}  {:.4}",
            spread(&sequence.frames),
            spread(&states),
            theta(Factor::Remap),
            theta(Factor::Deadzone),
            theta(Factor::Frame),
            estimate.relative_residual,
        );
    }
    Ok(())
}
