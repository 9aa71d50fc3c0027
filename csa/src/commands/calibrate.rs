//! `csa calibrate`: the single-factor table the calibration rule reads (DESIGN §3).

use std::path::PathBuf;

use clap::Args;

use crate::args::{SeedList, parse_seeds};

#[derive(Debug, Args)]
pub(crate) struct CalibrateArgs {
    /// Protocol config file.
    #[arg(long)]
    pub(crate) config: PathBuf,
    /// Seeds to calibrate on (default: the config's calibration seeds).
    #[arg(long, value_parser = parse_seeds)]
    pub(crate) seeds: Option<SeedList>,
    /// Write the table as the protocol's calibration record
    /// (`<results>/<protocol>/calibration/singles.json`, which its document shows); only
    /// on the config's calibration seeds.
    #[arg(long)]
    pub(crate) record: bool,
    /// Results root of `--record`.
    #[arg(long, default_value = "results")]
    pub(crate) results: PathBuf,
}

pub(crate) fn run(args: CalibrateArgs) -> anyhow::Result<()> {
    let protocol = eval::protocol::Protocol::load(&args.config)?;
    println!(
        "single-factor table of {} (rule: {})",
        protocol.id(),
        eval::rules::calibration_rule_text()
    );
    let mut header = format!("{:>6}", "seed");
    for &factor in protocol.factors().factors() {
        header += &format!(
            " {:>10} {:>10}",
            format!("{factor} zero"),
            format!("{factor} own")
        );
    }
    println!("{header} {:>5}", "rule");
    let calibration: Vec<u64> = protocol.common.calibration_seeds.clone().collect();
    let seeds = args.seeds.map_or(calibration.clone(), |s| s.0);
    if args.record && seeds != calibration {
        anyhow::bail!(
            "--record writes the calibration record, which is the config's calibration seeds {:?} alone; drop --seeds",
            protocol.common.calibration_seeds
        );
    }
    let record = eval::calibration::CalibrationRecord::compute(&protocol, &seeds)?;
    for s in &record.seeds {
        let mut row = format!("{:>6}", s.seed);
        for &factor in protocol.factors().factors() {
            let scores = &s.singles[&factor.mask().to_string()];
            row += &format!(" {:>10.2} {:>10.2}", scores.zero_shot, scores.own_inverse);
        }
        let met = s.singles.values().all(|s| s.meets_rule());
        println!("{row} {:>5}", if met { "met" } else { "NOT" });
    }
    if args.record {
        let path = record.write(&args.results)?;
        println!("recorded {}", path.display());
    }
    Ok(())
}
