//! The horizon a dynamics single's correction is chosen with (`identify.horizons`), per
//! seed of a protocol config with the dynamics single set to a setpoint gain and a damping
//! factor: each candidate's tracking error on the validation probes
//! (`csa_core::identify`'s horizon selection), and the one chosen.
//!
//! `cargo run --release -p eval --example horizon_choice -- CONFIG GAIN DAMPING SEEDS`
//! (SEEDS as `0..6`).

#![allow(clippy::print_stdout)] // an example reports on the terminal

use std::path::Path;

use eval::protocol::Protocol;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 4 {
        return Err("usage: horizon_choice CONFIG GAIN DAMPING SEEDS".into());
    }
    let mut protocol = Protocol::load(Path::new(&args[0]))?;
    let (gain, damping): (f64, f64) = (args[1].parse()?, args[2].parse()?);
    let (from, to) = args[3].split_once("..").ok_or("SEEDS as FROM..TO")?;
    protocol.spec = protocol
        .spec
        .with_value("dynamics.actuator_gain", gain)?
        .with_value("dynamics.joint_damping", damping)?;
    println!("{} gain {gain} damping {damping}", protocol.common.task);
    for seed in from.parse::<u64>()?..to.parse::<u64>()? {
        let (_, fits) = eval::protocol::pipeline::seed_fits(&protocol, seed)?;
        let choice = &fits.dynamics_choice;
        let grid: Vec<String> = choice
            .horizon_grid
            .iter()
            .map(|(h, e)| format!("H{h} {e:.3e}"))
            .collect();
        println!(
            "seed {seed}: ridge {:e}, mix {}, horizon {} ({})",
            choice.ridge,
            choice.mix,
            choice.horizon,
            grid.join(", ")
        );
    }
    Ok(())
}
