//! `csa calibrate`: the single-factor table the calibration rule reads (DESIGN §3).

use std::path::PathBuf;

use clap::Args;

use crate::args::{SeedList, parse_seeds};

#[derive(Debug, Args)]
pub(crate) struct CalibrateArgs {
    /// Protocol config file.
    #[arg(long)]
    pub(crate) config: PathBuf,
    /// Seeds to calibrate on.
    #[arg(long, default_value = "0..2", value_parser = parse_seeds)]
    pub(crate) seeds: SeedList,
}

pub(crate) fn run(args: CalibrateArgs) -> anyhow::Result<()> {
    let protocol = eval::protocol::Protocol::load(&args.config)?;
    println!(
        "single-factor table of {} (rule: {})",
        protocol.id(),
        eval::rules::calibration_rule_text()
    );
    let mut header = format!("{:>6}", "seed");
    for factor in csa_core::Factor::ALL {
        header += &format!(
            " {:>10} {:>10}",
            format!("{factor} zero"),
            format!("{factor} own")
        );
    }
    println!("{header} {:>5}", "rule");
    for seed in args.seeds.0 {
        let table = protocol.kind().singles(&protocol, seed)?;
        let mut row = format!("{seed:>6}");
        for (_, scores) in &table {
            row += &format!(" {:>10.2} {:>10.2}", scores.zero_shot, scores.own_inverse);
        }
        let met = table.iter().all(|(_, s)| s.meets_rule());
        println!("{row} {:>5}", if met { "met" } else { "NOT" });
    }
    Ok(())
}
