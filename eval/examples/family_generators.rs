//! What each single's generator holds in its module's block, for a protocol whose factors are
//! families: per policy family, the remap it fitted (`A`, `b`) and how far its curves are from
//! the identity; per dynamics family, the size of its model change and its cosine with every
//! other family's of the module. Two families of one module compose by adding these, so a
//! family whose single's fit puts part of its shift where another family's lives (a dead zone
//! seen partly as a smaller remap gain) is one whose composition double-counts.
//!
//! `cargo run --release -p eval --example family_generators -- configs/push-families.toml 100`

#![allow(clippy::print_stdout)] // a diagnostic reports on the terminal

use csa_core::{Module, Params};
use eval::protocol::Protocol;
use eval::protocol::pipeline::seed_fits;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let (config, seed) = match args.as_slice() {
        [_, config, seed] => (config, seed.parse::<u64>()?),
        _ => return Err("usage: family_generators CONFIG SEED".into()),
    };
    let protocol = Protocol::load(std::path::Path::new(config))?;
    let (_, fits) = seed_fits(&protocol, seed)?;
    let g = &fits.generators;
    let layout = g.layout();
    let source: &Params = g.source();
    println!("{} seed {seed}", protocol.id());
    for factor in g.factors() {
        let single = g.single(factor);
        match factor.module() {
            Module::Policy => {
                let curve_gap = single
                    .actuator
                    .to_flat()
                    .zip(source.actuator.to_flat())
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0f64, f64::max);
                let a = &single.policy.a;
                println!(
                    "{factor}: remap A diagonal {:.3?}, A[0][1] {:+.3}, A[1][0] {:+.3}, b {:.3?}; \
                     largest curve entry off the identity {curve_gap:.3}",
                    (0..a.nrows()).map(|i| a[(i, i)]).collect::<Vec<_>>(),
                    a[(0, 1)],
                    a[(1, 0)],
                    single.policy.b.as_slice(),
                );
            }
            Module::Dynamics => {
                let range = layout.block(Module::Dynamics);
                let delta = &g.generator(factor).expect("a factor").delta()[range.clone()];
                let norm = delta.iter().map(|x| x * x).sum::<f64>().sqrt();
                let mut cosines = Vec::new();
                for other in g.factors() {
                    if other == factor || other.module() != Module::Dynamics {
                        continue;
                    }
                    let d2 = &g.generator(other).expect("a factor").delta()[range.clone()];
                    let n2 = d2.iter().map(|x| x * x).sum::<f64>().sqrt();
                    let dot: f64 = delta.iter().zip(d2).map(|(a, b)| a * b).sum();
                    cosines.push(format!("{other} {:+.3}", dot / (norm * n2)));
                }
                println!(
                    "{factor}: model change ‖G‖ {norm:.4}; cosine with {}",
                    cosines.join(", ")
                );
            }
            Module::Obs => {
                println!("{factor}: translation {:.3?}", single.obs.translation);
            }
        }
    }
    Ok(())
}
