//! Long-format CSV (DESIGN §13): what a spreadsheet or pandas reads without knowing our JSON.
//!
//! `results.csv` beside every `summary.json` and `sweep.json` has one row per held-out
//! episode ([`EPISODE_COLUMNS`]), read from the seed files alone, so a local, resumed or
//! Slurm run writes the same bytes. Each figure's data is written beside it with its stem
//! (`success.csv` beside `success.png`); BC training's losses go to `policy/train_log.csv`.
//!
//! Bytes are deterministic: rows come in the seed files' order (seeds ascending, then arms
//! in `ArmKind`'s order and mixes in `Mask`'s, as the seed files' maps hold them, then
//! episodes as run), and a float prints as Rust's shortest representation that reads back
//! to the same `f64` (`0.1`, `1e-8`); a NaN is an empty field, which pandas reads as NaN.
//! It does not read CSV.

use std::fmt::Write as _;

use crate::summary::SeedResult;

/// The file name beside `summary.json` and `sweep.json`.
pub const RESULTS_CSV: &str = "results.csv";

/// The columns of `results.csv` (a sweep's puts its swept fields first). `episode` is the
/// episode's index among its arm and mix's, `start` its start state's episode seed (every
/// arm of a seed runs the same ones), `success` 1 or 0 and `steps` its control steps. A
/// seed record that keeps only a rate (a singles sweep's, or one written before the
/// evaluation revision) gives one row per arm and mix with that rate in `success` and
/// `episode`, `start` and `steps` empty.
pub const EPISODE_COLUMNS: [&str; 8] = [
    "protocol", "seed", "arm", "mix", "episode", "start", "success", "steps",
];

/// A CSV table: a header and rows of already formatted fields.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Table {
    header: Vec<String>,
    rows: Vec<Vec<String>>,
}

impl Table {
    pub fn new<S: Into<String>>(header: impl IntoIterator<Item = S>) -> Table {
        Table {
            header: header.into_iter().map(Into::into).collect(),
            rows: Vec::new(),
        }
    }

    /// Appends a row; it must have one field per column.
    pub fn push(&mut self, row: Vec<String>) {
        assert_eq!(
            row.len(),
            self.header.len(),
            "a CSV row of {} fields under {:?}",
            row.len(),
            self.header
        );
        self.rows.push(row);
    }

    pub fn header(&self) -> &[String] {
        &self.header
    }

    pub fn rows(&self) -> &[Vec<String>] {
        &self.rows
    }

    /// RFC 4180 text with `\n` line ends: a field holding a comma, a quote or a line break
    /// is quoted, its quotes doubled.
    pub fn to_text(&self) -> String {
        let mut out = String::new();
        for row in std::iter::once(&self.header).chain(&self.rows) {
            for (i, field) in row.iter().enumerate() {
                if i > 0 {
                    out.push(',');
                }
                if field.contains([',', '"', '\n', '\r']) {
                    let _ = write!(out, "\"{}\"", field.replace('"', "\"\""));
                } else {
                    out.push_str(field);
                }
            }
            out.push('\n');
        }
        out
    }
}

/// A float as its shortest round-trip text; NaN as an empty field.
pub fn float(x: f64) -> String {
    if x.is_nan() {
        String::new()
    } else {
        format!("{x}")
    }
}

/// `results.csv` of one run: [`EPISODE_COLUMNS`] over the seeds given, in their order.
pub fn results_table(protocol: &str, seeds: &[SeedResult]) -> Table {
    let mut table = Table::new(EPISODE_COLUMNS);
    push_episode_rows(&mut table, &[], protocol, seeds);
    table
}

/// Appends every seed's episodes as rows, each starting with `prefix` (a sweep cell's
/// values).
pub fn push_episode_rows(
    table: &mut Table,
    prefix: &[String],
    protocol: &str,
    seeds: &[SeedResult],
) {
    let row = |rest: [String; 7]| {
        let mut row = prefix.to_vec();
        row.push(protocol.to_string());
        row.extend(rest);
        row
    };
    for seed in seeds {
        for (arm, per_mix) in &seed.success {
            for (mix, &rate) in per_mix {
                let episodes = seed.episodes.get(arm).and_then(|e| e.get(mix));
                match episodes {
                    Some(episodes) if !episodes.is_empty() => {
                        for (i, e) in episodes.iter().enumerate() {
                            table.push(row([
                                seed.seed.to_string(),
                                arm.to_string(),
                                mix.to_string(),
                                i.to_string(),
                                e.start.to_string(),
                                u8::from(e.success).to_string(),
                                e.steps.to_string(),
                            ]));
                        }
                    }
                    _ => table.push(row([
                        seed.seed.to_string(),
                        arm.to_string(),
                        mix.to_string(),
                        String::new(),
                        String::new(),
                        float(rate),
                        String::new(),
                    ])),
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::summary::EpisodeRecord;
    use csa_core::{ArmKind, Mask};
    use std::collections::BTreeMap;

    #[test]
    fn fields_with_commas_or_quotes_are_quoted_and_floats_round_trip() {
        let mut t = Table::new(["a", "b"]);
        t.push(vec!["x,y".into(), "say \"hi\"".into()]);
        t.push(vec![float(0.1 + 0.2), float(f64::NAN)]);
        assert_eq!(
            t.to_text(),
            "a,b\n\"x,y\",\"say \"\"hi\"\"\"\n0.30000000000000004,\n"
        );
        assert_eq!(float(1e-8).parse::<f64>().unwrap(), 1e-8);
    }

    #[test]
    fn an_episode_is_a_row_and_a_rate_without_episodes_is_one_row() {
        let seed = SeedResult {
            seed: 100,
            success: BTreeMap::from([
                (
                    ArmKind::Compose,
                    BTreeMap::from([(Mask::OBS_DYNAMICS, 0.5)]),
                ),
                (
                    ArmKind::ZeroShot,
                    BTreeMap::from([(Mask::OBS_DYNAMICS, 0.25)]),
                ),
            ]),
            diverged: vec![],
            extras: BTreeMap::new(),
            episodes: BTreeMap::from([(
                ArmKind::Compose,
                BTreeMap::from([(
                    Mask::OBS_DYNAMICS,
                    vec![
                        EpisodeRecord {
                            start: 7,
                            success: true,
                            steps: 41,
                        },
                        EpisodeRecord {
                            start: 9,
                            success: false,
                            steps: 200,
                        },
                    ],
                )]),
            )]),
        };
        assert_eq!(
            results_table("demo", &[seed]).to_text(),
            "protocol,seed,arm,mix,episode,start,success,steps\n\
             demo,100,zero_shot,obs+dyn,,,0.25,\n\
             demo,100,compose,obs+dyn,0,7,1,41\n\
             demo,100,compose,obs+dyn,1,9,0,200\n"
        );
    }

    /// Mean of the `success` column per key of the rows.
    fn group_means(table: &Table, key: impl Fn(&[String]) -> String) -> BTreeMap<String, f64> {
        let success = table.header().iter().position(|h| h == "success").unwrap();
        let mut sums: BTreeMap<String, (f64, usize)> = BTreeMap::new();
        for row in table.rows() {
            let e = sums.entry(key(row)).or_default();
            e.0 += row[success].parse::<f64>().unwrap();
            e.1 += 1;
        }
        sums.into_iter()
            .map(|(k, (sum, n))| (k, sum / n as f64))
            .collect()
    }

    #[test]
    fn the_committed_results_csv_group_means_equal_summary_json_per_arm_and_mix() {
        let results = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../results");
        let mut checked = 0;
        for entry in std::fs::read_dir(&results).unwrap() {
            let dir = entry.unwrap().path().join("main");
            let Ok(bytes) = std::fs::read(dir.join("summary.json")) else {
                continue;
            };
            let summary: crate::summary::Summary = serde_json::from_slice(&bytes).unwrap();
            let seeds = crate::results::ResultsDir::at(&dir).seed_results().unwrap();
            let table = results_table(&summary.protocol, &seeds);
            let committed = std::fs::read_to_string(dir.join(RESULTS_CSV)).unwrap_or_else(|_| {
                panic!(
                    "{} has no {RESULTS_CSV}: regenerate it with `csa run --config \
                     configs/<protocol>.toml` (it resumes from the seed files)",
                    dir.display()
                )
            });
            assert!(
                committed == table.to_text(),
                "{}: stale {RESULTS_CSV}",
                dir.display()
            );
            let per_arm = group_means(&table, |r| r[2].clone());
            let per_mix = group_means(&table, |r| format!("{} {}", r[2], r[3]));
            assert_eq!(per_arm.len(), summary.arms.len(), "{}", dir.display());
            for (arm, a) in &summary.arms {
                // Every seed runs the same number of episodes per mix, so the mean over rows is the
                // mean over seeds of the mean over mixes; the rest is float rounding.
                let mean = per_arm[arm.key()];
                assert!(
                    (mean - a.success_mean).abs() < 1e-12,
                    "{}: {arm}: csv {mean} vs summary {}",
                    dir.display(),
                    a.success_mean
                );
                for (mix, &rate) in &a.per_mix {
                    let mean = per_mix[&format!("{arm} {mix}")];
                    assert!(
                        (mean - rate).abs() < 1e-12,
                        "{}: {arm} {mix}",
                        dir.display()
                    );
                }
            }
            checked += 1;
        }
        assert!(checked >= 20, "only {checked} committed main runs");
    }
}
