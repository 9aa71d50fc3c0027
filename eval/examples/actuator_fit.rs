//! How close a seed's fitted actuator curves are to the dead zone the ShiftSpec applied:
//! per translation entry, the largest gap between the policy single's fitted interface
//! (remap, then curve) and the true one over the normalized command range, and the largest
//! gap between what its inverse executes and what was wanted.
//!
//! `cargo run --release -p eval --example actuator_fit -- configs/stack-actuator.toml 100`

#![allow(clippy::print_stdout)] // a diagnostic reports on the terminal

use csa_core::Factor;
use csa_core::ident::frame::Frame;
use eval::protocol::Protocol;
use eval::protocol::pipeline::seed_fits;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let (config, seed) = match args.as_slice() {
        [_, config, seed] => (config, seed.parse::<u64>()?),
        _ => return Err("usage: actuator_fit CONFIG SEED".into()),
    };
    let protocol = Protocol::load(std::path::Path::new(config))?;
    let (resolved, fits) = seed_fits(&protocol, seed)?;
    let actuator = resolved
        .actuator
        .ok_or("the ShiftSpec has no actuator family")?;
    let truth = resolved
        .policy
        .ok_or("the ShiftSpec has no policy factor")?;
    let single = fits.generators.single(Factor::Policy);
    let inverse = single.policy_inverse(fits.condition_limit)?;
    let dim = truth.dim();
    let grid: Vec<f64> = (0..=200).map(|i| -1.0 + 0.01 * i as f64).collect();
    println!("seed {seed}: dead zone {:?}", actuator.deadzone);
    if std::env::var_os("SHOW").is_some() {
        println!("fitted remap {:?}", single.policy);
        println!("fitted curves {:?}", single.actuator);
    }
    for entry in 0..dim {
        let (mut model_gap, mut inverse_gap, mut worst_at) = (0.0f64, 0.0f64, 0.0);
        for &x in &grid {
            let mut u = vec![0.0; dim];
            u[entry] = x;
            let true_out = actuator.apply(&truth.apply(&u))[entry];
            let fitted_out = single.actuator.apply(&single.policy.apply(&u))[entry];
            model_gap = model_gap.max((true_out - fitted_out).abs());
            // What the inverse sends for a wanted executed `x`, through the true interface.
            let got = actuator.apply(&truth.apply(&inverse.apply(&u, &Frame::identity())))[entry];
            if (got - x).abs() > inverse_gap {
                inverse_gap = (got - x).abs();
                worst_at = x;
            }
        }
        println!(
            "entry {entry}: model gap {model_gap:.4}; inverse gap {inverse_gap:.4} (at {worst_at:+.2})"
        );
    }
    Ok(())
}
