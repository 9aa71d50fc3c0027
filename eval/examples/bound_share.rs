//! How often an arm's corrected commands reach the action bound: per arm and held-out mix,
//! over a protocol's evaluation episodes (the exported deployed episodes, `csa export --arm
//! --mix`), the share of control steps on which a translation entry of the command the
//! corrected controller sent is at ±1, where `pd_ee_delta_pose` clips it. A correction that
//! needs more than the bound cannot be executed, whatever operator computed it.
//!
//! `cargo run --release -p eval --example bound_share -- configs/push-actuator.toml 100..106 \
//!     policy.deadzone=0.3 dynamics.actuator_gain=0.92`
//!
//! The `FIELD=VALUE` settings are a sweep cell's (`csa sweep --set`), applied as a sweep
//! applies them; the seeds are the cell's evaluation seeds. Prints a Markdown table.

#![allow(clippy::print_stdout)] // a diagnostic reports on the terminal

use csa_core::ArmKind;
use eval::protocol::Protocol;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [config, seeds, settings @ ..] = args.as_slice() else {
        return Err("usage: bound_share CONFIG A..B [FIELD=VALUE ...]".into());
    };
    let (from, to) = seeds.split_once("..").ok_or("seeds are a range A..B")?;
    let seeds = from.parse::<u64>()?..to.parse::<u64>()?;
    let mut protocol = Protocol::load(std::path::Path::new(config))?;
    for setting in settings {
        let (field, value) = setting
            .split_once('=')
            .ok_or_else(|| format!("{setting}: expected FIELD=VALUE"))?;
        protocol.spec = protocol.spec.with_value(field, value.parse()?)?;
    }
    protocol.kind().validate(&protocol)?;
    let arms = [ArmKind::Compose, ArmKind::OracleMixed];
    println!(
        "{} {}, seeds {}..{}\n",
        protocol.id(),
        settings.join(" "),
        seeds.start,
        seeds.end
    );
    println!(
        "| arm | mix | episodes | success | steps | steps with a translation entry at the bound |"
    );
    println!("|---|---|---|---|---|---|");
    for arm in arms {
        for &mix in &protocol.held_out() {
            let (mut steps, mut bound, mut episodes, mut successes) = (0, 0, 0, 0);
            for seed in seeds.clone() {
                let recorded = eval::export::deployed_episodes(&protocol, seed, mix, arm)?;
                for e in &recorded.file.episodes {
                    steps += e.actions.len();
                    bound += e
                        .actions
                        .iter()
                        .filter(|a| a[..3].iter().any(|v| v.abs() >= 1.0 - 1e-9))
                        .count();
                    episodes += 1;
                    successes += usize::from(e.success.last().copied().unwrap_or(false));
                }
            }
            println!(
                "| {} | {} | {episodes} | {:.2} | {steps} | {:.1}% |",
                arm.key(),
                mix,
                successes as f64 / episodes.max(1) as f64,
                100.0 * bound as f64 / steps.max(1) as f64
            );
        }
    }
    Ok(())
}
