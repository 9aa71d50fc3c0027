//! A protocol config file's shape: the fields every config has, the paper's numbers, the
//! declared sweeps, the `[slurm]` table and the residual probes' settings that every kind's
//! table carries. Plain data; the registry ([`super::registry`]) reads files into it.

use std::collections::BTreeMap;

use csa_core::identify::IdentifyConfig;
use csa_core::{ArmKind, DynamicsCoords};
use serde::{Deserialize, Serialize};
use tasks::{ControlMode, RobotVariant};

use crate::EvalError;
use crate::stats::MIN_BOOTSTRAP_RESAMPLES;

/// The fields every protocol config has, whatever its kind.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CommonConfig {
    pub protocol: String,
    /// A registered [`ProtocolKind`] name.
    pub kind: String,
    /// Registered task name, e.g. `StackCube-v1`.
    pub task: String,
    /// The solver's action space (ManiSkill's name, e.g. `pd_ee_delta_pose`).
    #[serde(with = "control_mode_name")]
    pub controller: ControlMode,
    /// The robot (ManiSkill's `robot_uids`, `panda` or `panda_wristcam`), if not the task's
    /// default.
    #[serde(default, skip_serializing_if = "Option::is_none", with = "robot_name")]
    pub robot: Option<RobotVariant>,
    pub n_seeds: usize,
    /// Seeds are `first_seed .. first_seed + n_seeds`.
    #[serde(default)]
    pub first_seed: u64,
    /// Closed-loop episodes per arm and held-out mix (the same initial states for every arm).
    pub episodes_per_mix: usize,
    #[serde(default = "default_resamples")]
    pub bootstrap_resamples: usize,
    /// The seeds the ShiftSpec was calibrated on (DESIGN §3), a count `N` (seeds `0..N`) or a
    /// range `A..B`: never
    /// evaluation seeds (a config whose `first_seed .. first_seed + n_seeds` meets them is
    /// refused). Their single-factor table is the calibration record
    /// (`results/<protocol>/calibration/singles.json`), shown beside the run's.
    #[serde(with = "seed_range_text")]
    pub calibration_seeds: std::ops::Range<u64>,
    /// The shift factors, by ShiftSpec path (`observation.pixel`, `dynamics.actuator_gain`,
    /// ...; `csa_core::Factor::spec_path`), each with its own single, operator and generator;
    /// absent: the paper's three, one per module.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub factors: Option<Vec<String>>,
    /// The held-out mixes, by mask name (`pixel+gain`, ...); absent: the kind's, or with
    /// `factors`, every mix of two or more of them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub held_out: Option<Vec<csa_core::Mask>>,
}

/// `A..B`, half-open and non-empty: the one parser of a seed range in a config or a flag.
pub fn parse_seed_range(text: &str) -> Result<std::ops::Range<u64>, String> {
    let accepted = "accepted: a half-open range A..B with A < B, e.g. 0..6";
    let (start, end) = text
        .trim()
        .split_once("..")
        .ok_or_else(|| format!("{text:?} is not a range; {accepted}"))?;
    let number = |s: &str| {
        s.trim()
            .parse::<u64>()
            .map_err(|_| format!("{s:?} is not a non-negative integer; {accepted}"))
    };
    let (start, end) = (number(start)?, number(end)?);
    if start >= end {
        return Err(format!(
            "the range {start}..{end} is empty (the end is excluded); {accepted}"
        ));
    }
    Ok(start..end)
}

/// A seed range in a TOML file: a count `N` for the seeds `0..N`, or the text `A..B`. It is
/// written back as it would be read (a count when it starts at 0).
mod seed_range_text {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(r: &std::ops::Range<u64>, s: S) -> Result<S::Ok, S::Error> {
        if r.start == 0 {
            s.serialize_u64(r.end)
        } else {
            s.serialize_str(&format!("{}..{}", r.start, r.end))
        }
    }

    #[derive(Deserialize)]
    #[serde(untagged)]
    enum Form {
        Count(u64),
        Range(String),
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<std::ops::Range<u64>, D::Error> {
        match Form::deserialize(d)? {
            Form::Count(0) => Err(serde::de::Error::custom(
                "no calibration seeds: a ShiftSpec must be chosen on seeds of its own (DESIGN §3); give their count N (seeds 0..N) or a range A..B",
            )),
            Form::Count(n) => Ok(0..n),
            Form::Range(text) => {
                crate::protocol::config::parse_seed_range(&text).map_err(serde::de::Error::custom)
            }
        }
    }
}

fn default_resamples() -> usize {
    MIN_BOOTSTRAP_RESAMPLES
}

mod robot_name {
    use serde::{Deserialize, Deserializer, Serializer};
    use tasks::RobotVariant;

    pub fn serialize<S: Serializer>(robot: &Option<RobotVariant>, s: S) -> Result<S::Ok, S::Error> {
        match robot {
            Some(r) => s.serialize_str(r.name()),
            None => s.serialize_none(),
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<RobotVariant>, D::Error> {
        let name = String::deserialize(d)?;
        RobotVariant::from_name(&name)
            .map(Some)
            .map_err(serde::de::Error::custom)
    }
}

mod control_mode_name {
    use serde::{Deserialize, Deserializer, Serializer};
    use tasks::ControlMode;

    pub fn serialize<S: Serializer>(mode: &ControlMode, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(mode)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<ControlMode, D::Error> {
        let name = String::deserialize(d)?;
        ControlMode::from_name(&name).map_err(serde::de::Error::custom)
    }
}

/// What the paper reports for a protocol (the config's `[paper]` table), shown beside ours.
#[derive(Debug, Clone, PartialEq)]
pub struct PaperNumbers {
    /// Where the paper reports it; protocols are listed and run in this order.
    pub order: u32,
    pub n_seeds: usize,
    /// The paper does not state `n_seeds`; it is inferred (from the paper's neighbouring
    /// protocols).
    pub n_seeds_inferred: bool,
    /// Per arm, where reported.
    pub arms: BTreeMap<ArmKind, f64>,
    pub notes: String,
}

impl PaperNumbers {
    /// A protocol the paper does not report (a config without `[paper]`): listed after the
    /// paper's protocols, with no paper numbers beside ours.
    pub fn not_in_paper() -> PaperNumbers {
        PaperNumbers {
            order: u32::MAX,
            n_seeds: 0,
            n_seeds_inferred: false,
            arms: BTreeMap::new(),
            notes: "Not in the paper.".into(),
        }
    }

    /// "N in the paper", or that the paper does not report it.
    pub fn seeds_phrase(&self) -> String {
        if self.order == u32::MAX {
            "not in the paper".into()
        } else if self.n_seeds_inferred {
            format!(
                "{} in the paper, inferred: the paper does not state it",
                self.n_seeds
            )
        } else {
            format!("{} in the paper", self.n_seeds)
        }
    }
}

/// A sweep a config declares (its `[[sweeps]]` array): what `csa sweep --planned` and
/// `cargo xtask reproduce` run and the kind's document reports. Like `[paper]`, it is not
/// part of the resolved config: it does not change the protocol's own results.
#[derive(Debug, Clone, PartialEq)]
pub struct PlannedSweep {
    /// The folder is `results/<protocol>/sweep-<name>/`.
    pub name: String,
    pub axes: Vec<crate::sweep::Axis>,
    pub singles: bool,
    pub seeds: std::ops::Range<u64>,
    /// What the document says beside the sweep's tables: how it was run, what it shows.
    pub notes: String,
}

/// The residual kind's settings (the config's `[residual]` table).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ResidualConfig {
    /// Source solver episodes whose states become probe states.
    pub probe_episodes: usize,
    /// Keep every n-th control step of those episodes as a probe state.
    pub probe_every: usize,
    /// Standard deviation of the noise on the solver's command in probes.
    pub probe_noise: f64,
    /// The standard deviation for the policy fit's open-loop command sequences alone, when
    /// wider than `probe_noise`: an actuator curve (`identify.actuator_knots`) is only fitted
    /// where the commands reach. Default: `probe_noise`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub command_probe_noise: Option<f64>,
    /// The coordinates the dynamics operator is fitted and solved in: `command` (the TCP
    /// commands and state; the default) or `drive` (the arm's joint targets and joint
    /// state, [`CommandSpace::TcpDrive`]). `drive` takes no delay.
    #[serde(default, skip_serializing_if = "is_command")]
    pub dynamics_coords: DynamicsCoords,
    #[serde(default)]
    pub identify: IdentifyConfig,
}

fn is_command(coords: &DynamicsCoords) -> bool {
    *coords == DynamicsCoords::Command
}

impl ResidualConfig {
    /// The same settings for a smoke run: one probe episode, at most 64 transition probes.
    pub fn quick(&mut self) {
        self.probe_episodes = 1;
        self.identify.n_transition_probes = self.identify.n_transition_probes.min(64);
    }
}

/// Where and how the array tasks run: the config's `[slurm]` table, overridden by flags.
/// Not part of the resolved config: it does not change results.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SlurmOptions {
    /// `--partition`; default: the cluster's default partition.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub partition: Option<String>,
    /// `--time` of each array task, e.g. `00:30:00`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time: Option<String>,
    /// `--cpus-per-task`; each task runs its units on this many threads (default 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cpus_per_task: Option<usize>,
    /// `--mem` of each array task, e.g. `2G`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mem: Option<String>,
    /// Units per array task (default 1): more amortise the process start and scene load.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub units_per_task: Option<usize>,
    /// Further sbatch options, one per entry, e.g. `--qos=short` or `--account=lab`; each
    /// becomes an `#SBATCH` line of both scripts.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub extra: Vec<String>,
}

impl SlurmOptions {
    /// These options with every field `flags` sets taken from `flags`.
    pub fn overridden_by(mut self, flags: &SlurmOptions) -> SlurmOptions {
        let SlurmOptions {
            partition,
            time,
            cpus_per_task,
            mem,
            units_per_task,
            extra,
        } = flags.clone();
        self.partition = partition.or(self.partition);
        self.time = time.or(self.time);
        self.cpus_per_task = cpus_per_task.or(self.cpus_per_task);
        self.mem = mem.or(self.mem);
        self.units_per_task = units_per_task.or(self.units_per_task);
        self.extra.extend(extra);
        self
    }

    /// Checks every field; `bad(field, reason)` builds the error naming it (`slurm.mem`).
    pub fn validate(&self, bad: impl Fn(&str, String) -> EvalError) -> Result<(), EvalError> {
        for (field, value) in [
            ("cpus_per_task", self.cpus_per_task),
            ("units_per_task", self.units_per_task),
        ] {
            if value == Some(0) {
                return Err(bad(&format!("slurm.{field}"), "must be at least 1".into()));
            }
        }
        let mut lines: Vec<(String, &String)> = Vec::new();
        for (field, value) in [
            ("partition", &self.partition),
            ("time", &self.time),
            ("mem", &self.mem),
        ] {
            if let Some(v) = value {
                lines.push((format!("slurm.{field}"), v));
            }
        }
        for (i, e) in self.extra.iter().enumerate() {
            if !e.starts_with('-') {
                return Err(bad(
                    &format!("slurm.extra[{i}]"),
                    format!("{e:?} is not an sbatch option; write it as e.g. \"--qos=short\""),
                ));
            }
            lines.push((format!("slurm.extra[{i}]"), e));
        }
        for (field, value) in lines {
            // An #SBATCH line is split at whitespace and cut at `#`.
            if value.is_empty() || value.chars().any(|c| c.is_whitespace() || c == '#') {
                return Err(bad(
                    &field,
                    format!("{value:?} must be one word without whitespace or #"),
                ));
            }
        }
        Ok(())
    }

    /// Seeds (or sweep cells) one array task runs, one after another (default 1).
    pub fn units_per_task(&self) -> usize {
        self.units_per_task.unwrap_or(1)
    }

    /// CPUs each array task asks Slurm for (default 1).
    pub fn cpus_per_task(&self) -> usize {
        self.cpus_per_task.unwrap_or(1)
    }
}

/// Why scoring held-out mixes on `seeds` would break the calibration rule, if it would: they
/// meet the seeds that chose the ShiftSpec (DESIGN §3). `what` names the seeds (the
/// evaluation seeds, a sweep's), `remedy` ends the message. The one overlap test of the
/// config loader and `csa sweep`; a singles sweep reads single-factor deployments only, as
/// calibration does, and is not asked.
pub fn scores_calibration_seeds(
    what: &str,
    seeds: &std::ops::Range<u64>,
    calibration: &std::ops::Range<u64>,
    remedy: &str,
) -> Option<String> {
    (seeds.start < calibration.end && calibration.start < seeds.end).then(|| {
        format!(
            "{what} {}..{} overlap the calibration seeds {}..{}: what chose the ShiftSpec must \
             never score it (DESIGN §3, §7); {remedy} from {} on",
            seeds.start,
            seeds.end,
            calibration.start,
            calibration.end,
            calibration.end.max(100)
        )
    })
}
