//! `csa conformance`: recorded ManiSkill responses replayed on our robot.

use std::path::PathBuf;

use clap::Args;

#[derive(Debug, Args)]
pub(crate) struct ConformanceArgs {
    /// Recorded responses (JSON), e.g. tests/data/maniskill_pickcube_response.json.
    #[arg(long, default_value = "tests/data/maniskill_pickcube_response.json")]
    pub(crate) reference: PathBuf,
    /// Also print one JSON object, `{"groups": [...]}`, as the last line of stdout.
    #[arg(long)]
    pub(crate) json: bool,
}

pub(crate) fn run(args: ConformanceArgs) -> anyhow::Result<()> {
    let file = eval::conformance::read_reference(&args.reference)?;
    let report = eval::conformance::run(&file)?;
    println!("reference: {}", file.source);
    print!("{}", report.table());
    if args.json {
        println!(
            "{}",
            serde_json::json!({ "groups": report.groups, "records": report.records })
        );
    }
    Ok(())
}
