//! Parsers for flag values. Each error says what the flag accepts; clap adds the flag's
//! name (`invalid value '5..2' for '--seeds <SEEDS>'`). Controllers, robots and arms are
//! closed sets: their parsers list the values in `--help`.

use std::collections::BTreeSet;

use clap::builder::{PossibleValuesParser, TypedValueParser};
use tasks::{ControlMode, RobotVariant};

/// The seeds of a `--seeds` flag, in the order given.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SeedList(pub Vec<u64>);

const SEEDS_ACCEPTED: &str =
    "accepted: a half-open range A..B with A < B (e.g. 0..100) or a comma list (e.g. 1,4,9)";

/// `A..B` (half-open, non-empty) or a comma list of distinct seeds.
pub fn parse_seeds(text: &str) -> Result<SeedList, String> {
    let text = text.trim();
    let number = |s: &str| -> Result<u64, String> {
        let s = s.trim();
        s.parse::<u64>()
            .map_err(|_| format!("{s:?} is not a non-negative integer; {SEEDS_ACCEPTED}"))
    };
    if let Some((start, end)) = text.split_once("..") {
        let (start, end) = (number(start)?, number(end)?);
        if start >= end {
            return Err(format!(
                "the range {start}..{end} is empty (the end is excluded); {SEEDS_ACCEPTED}"
            ));
        }
        return Ok(SeedList((start..end).collect()));
    }
    if text.is_empty() {
        return Err(format!("no seeds given; {SEEDS_ACCEPTED}"));
    }
    let seeds = text.split(',').map(number).collect::<Result<Vec<_>, _>>()?;
    let mut seen = BTreeSet::new();
    if let Some(dup) = seeds.iter().find(|s| !seen.insert(**s)) {
        return Err(format!("seed {dup} is listed twice; {SEEDS_ACCEPTED}"));
    }
    Ok(SeedList(seeds))
}

/// `A..B`, half-open and non-empty: a contiguous seed range (sweeps run a protocol's seeds
/// as a range); the configs' parser.
pub fn parse_seed_range(text: &str) -> Result<std::ops::Range<u64>, String> {
    eval::protocol::config::parse_seed_range(text)
}

/// A registered task name (the error lists the registered ones).
pub fn parse_task(text: &str) -> Result<&'static str, String> {
    tasks::task_entry(text)
        .map(|entry| entry.name)
        .map_err(|e| e.to_string())
}

/// A controller (control mode) by its ManiSkill name; `--help` and the error list them.
pub fn controller() -> impl TypedValueParser<Value = ControlMode> {
    PossibleValuesParser::new(ControlMode::ALL.map(ControlMode::name))
        .map(|name| ControlMode::from_name(&name).expect("one of the listed names"))
}

/// A robot by ManiSkill's uid; `--help` and the error list them.
pub fn robot() -> impl TypedValueParser<Value = RobotVariant> {
    PossibleValuesParser::new(RobotVariant::ALL.map(RobotVariant::name))
        .map(|name| RobotVariant::from_name(&name).expect("one of the listed names"))
}

/// An integer of at least 1.
pub fn parse_positive(text: &str) -> Result<usize, String> {
    match text.trim().parse::<usize>() {
        Ok(n) if n >= 1 => Ok(n),
        _ => Err(format!("{text:?} is not a whole number of at least 1")),
    }
}

/// A mix by its name, e.g. `obs+dyn` (the error says what is accepted).
pub fn parse_mask(text: &str) -> Result<csa_core::Mask, String> {
    text.parse::<csa_core::Mask>()
        .map_err(|e| format!("{e}; write factors joined by +, e.g. obs+dyn or obs+pol+dyn"))
}

/// An arm by its results key, e.g. `compose`; `--help` and the error list them.
pub fn arm() -> impl TypedValueParser<Value = csa_core::ArmKind> {
    PossibleValuesParser::new(csa_core::ArmKind::ALL.map(csa_core::ArmKind::key)).map(|key| {
        key.parse::<csa_core::ArmKind>()
            .expect("one of the listed keys")
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeds_parse_ranges_and_lists() {
        assert_eq!(parse_seeds("0..3"), Ok(SeedList(vec![0, 1, 2])));
        assert_eq!(parse_seeds(" 5 .. 7 "), Ok(SeedList(vec![5, 6])));
        assert_eq!(parse_seeds("9,1,4"), Ok(SeedList(vec![9, 1, 4])));
        assert_eq!(parse_seeds("7"), Ok(SeedList(vec![7])));
    }

    #[test]
    fn bad_seeds_say_what_is_accepted() {
        for bad in ["5..2", "3..3", "a..4", "1,,2", "1,1", "", "-1", "0..=4"] {
            let err = parse_seeds(bad).expect_err(bad);
            assert!(err.contains("accepted: "), "{bad}: {err}");
        }
    }

    #[test]
    fn unknown_names_list_the_known_ones() {
        assert_eq!(parse_task("PickCube-v1"), Ok("PickCube-v1"));
        assert!(parse_task("Nope-v0").unwrap_err().contains("StackCube-v1"));
        assert_eq!(parse_positive("0").ok(), None);
        assert_eq!(parse_positive("2"), Ok(2));
    }
}
