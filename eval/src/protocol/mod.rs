//! Protocols (DESIGN §6, §12): a config file names a protocol *kind*; the kind supplies its
//! config rules, its arms, its per-seed work, its decision rule and its doc section, and
//! everything else is shared and written once here: loading and validating configs, the
//! resumable, parallel, thread-count-invariant seed loop, the summary, table and figure.
//!
//! A new kind is a module with a [`ProtocolKind`] implementation, one entry in [`KINDS`],
//! and a variant of [`KindConfig`] for its own settings. Its configs then run through
//! `csa run`, `csa calibrate`, `csa docs`, `cargo xtask reproduce` and the shared pipeline
//! tests without further edits.
//!
//! What it does not do: no printing (the binaries report), no thread pool of its own (the
//! caller's rayon pool runs the seeds).

pub mod bc;
pub mod bc_adapt;
pub mod delay;
pub mod iga;
pub mod l1;
pub mod peg;
pub mod residual;
pub mod streams;
pub mod vision;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use csa_core::{ArmKind, Mask, ShiftSpec};
use mujoco::Model;
use serde::{Deserialize, Serialize};
use tasks::{ControlMode, EnvOptions, RobotVariant};

use crate::EvalError;
use crate::results::ResultsDir;
use crate::rules::{DecisionRule, SinglesTable};
use crate::stats::MIN_BOOTSTRAP_RESAMPLES;
use crate::summary::{SeedResult, Summary};

/// One kind of protocol: what differs between residual, vision, delay, BC and IGA runs.
pub trait ProtocolKind: Sync + std::fmt::Debug {
    /// The `kind = "..."` of its configs, and the name of its settings table.
    fn name(&self) -> &'static str;

    /// Checks the kind's rules on a config whose common fields are already valid.
    fn validate(&self, protocol: &Protocol) -> Result<(), EvalError>;

    /// The arms it reports, each on every held-out mix.
    fn arms(&self) -> &'static [ArmKind];

    /// The mixes it evaluates on, in a fixed order; all of them held out.
    fn held_out(&self) -> &'static [Mask];

    /// One seed on the given mixes (a subset of [`ProtocolKind::held_out`]): its fits and
    /// every arm in closed loop. A mix's numbers must not depend on the other mixes.
    fn run_seed(
        &self,
        protocol: &Protocol,
        seed: u64,
        mixes: &[Mask],
    ) -> Result<SeedResult, EvalError>;

    /// The single-factor table of one seed, which the calibration rule reads.
    fn singles(&self, protocol: &Protocol, seed: u64) -> Result<SinglesTable, EvalError>;

    /// GO or NO-GO, per seed and over seeds.
    fn decision(&self) -> &'static dyn DecisionRule;

    /// The frozen document this kind's protocols are reported in.
    fn doc(&self) -> KindDoc;

    /// One protocol's section of that document.
    fn doc_section(&self, summary: &Summary, protocol: &Protocol) -> String;

    /// What the document shows across the kind's protocols, after the preamble (their
    /// summaries where they have run, in the paper's order); `results_root` for rows read from
    /// other protocols.
    fn doc_overview(
        &self,
        _results_root: &Path,
        _protocols: &[(&Protocol, Option<&Summary>)],
    ) -> Result<String, EvalError> {
        Ok(String::new())
    }

    /// How the kind's controllers perceive from rendered frames (the vision kinds: which
    /// cameras, and what comes from the simulator instead), or `None` for the projected-pixel
    /// shortcut of the state kinds.
    fn sensing(&self, _protocol: &Protocol) -> Option<crate::perception::Sensing> {
        None
    }

    /// Outputs beyond the summary, table and success bars every kind gets, written into the
    /// run folder `dir` at the merge: figures (the delay kind's stress panels), files (the BC
    /// kinds' policy).
    fn outputs(
        &self,
        _protocol: &Protocol,
        _summary: &Summary,
        _dir: &Path,
    ) -> Result<(), EvalError> {
        Ok(())
    }
}

/// A kind's frozen document: `docs/<file>`, a preamble, then one section per protocol.
#[derive(Debug, Clone)]
pub struct KindDoc {
    pub file: &'static str,
    pub preamble: String,
}

/// Every registered kind.
pub static KINDS: [&dyn ProtocolKind; 8] = [
    &residual::Residual,
    &iga::Iga,
    &delay::Delay,
    &vision::Vision,
    &l1::L1,
    &bc::Bc,
    &bc_adapt::BcAdapt,
    &peg::Peg,
];

/// The kind named `name`; the error lists the registered ones.
pub fn kind(name: &str) -> Option<&'static dyn ProtocolKind> {
    KINDS.iter().copied().find(|k| k.name() == name)
}

/// A kind's own settings: the table named after the kind (`[residual]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum KindConfig {
    Residual(residual::ResidualConfig),
    Iga(iga::IgaConfig),
    Delay(delay::DelayConfig),
    Vision(vision::VisionConfig),
    L1(l1::L1Config),
    Bc(bc::BcConfig),
    BcAdapt(bc_adapt::BcAdaptConfig),
    Peg(peg::PegConfig),
}

impl KindConfig {
    /// The same settings for a smoke run (fewer probes).
    fn quick(&mut self) {
        match self {
            KindConfig::Residual(c) => c.quick(),
            KindConfig::Iga(c) => c.quick(),
            KindConfig::Delay(c) => c.quick(),
            KindConfig::Vision(c) => c.quick(),
            KindConfig::L1(c) => c.quick(),
            KindConfig::Bc(c) => c.quick(),
            KindConfig::BcAdapt(c) => c.quick(),
            KindConfig::Peg(c) => c.quick(),
        }
    }

    /// The probe and identification settings of the kinds built on the residual protocols'
    /// probes.
    pub fn residual(&self) -> Option<&residual::ResidualConfig> {
        match self {
            KindConfig::Residual(c) => Some(c),
            KindConfig::Iga(c) => Some(&c.residual),
            KindConfig::Delay(c) => Some(&c.residual),
            KindConfig::Vision(c) => Some(&c.residual),
            KindConfig::L1(c) => Some(&c.residual),
            KindConfig::Bc(c) => Some(&c.residual),
            KindConfig::BcAdapt(c) => Some(&c.residual),
            KindConfig::Peg(c) => Some(&c.residual),
        }
    }

    /// [`KindConfig::residual`], to edit.
    pub fn residual_mut(&mut self) -> Option<&mut residual::ResidualConfig> {
        match self {
            KindConfig::Residual(c) => Some(c),
            KindConfig::Iga(c) => Some(&mut c.residual),
            KindConfig::Delay(c) => Some(&mut c.residual),
            KindConfig::Vision(c) => Some(&mut c.residual),
            KindConfig::L1(c) => Some(&mut c.residual),
            KindConfig::Bc(c) => Some(&mut c.residual),
            KindConfig::BcAdapt(c) => Some(&mut c.residual),
            KindConfig::Peg(c) => Some(&mut c.residual),
        }
    }
}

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
    /// The first this-many seeds are the ones the ShiftSpec was calibrated on (DESIGN §3);
    /// the frozen doc shows their single-factor table apart from the whole run's.
    #[serde(default)]
    pub calibration_seeds: usize,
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
    /// Per arm, where reported.
    pub arms: BTreeMap<ArmKind, f64>,
    pub notes: String,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PaperTable {
    order: u32,
    n_seeds: usize,
    #[serde(default)]
    arms: BTreeMap<String, f64>,
    #[serde(default)]
    notes: String,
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

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SweepTable {
    name: String,
    set: Vec<String>,
    #[serde(default)]
    singles: bool,
    seeds: String,
    #[serde(default)]
    notes: String,
}

/// A config read from a file and validated. The ShiftSpec is parsed once, from the file's
/// `[shift]` table; nothing keeps the raw text.
#[derive(Debug, Clone)]
pub struct Protocol {
    pub common: CommonConfig,
    pub settings: KindConfig,
    pub spec: ShiftSpec,
    pub paper: PaperNumbers,
    /// The sweeps the config declares, in file order.
    pub sweeps: Vec<PlannedSweep>,
    /// The `[slurm]` table: how the Slurm backend submits this protocol's units. Like
    /// `[paper]`, not part of the resolved config.
    pub slurm: crate::slurm::SlurmOptions,
    pub path: PathBuf,
    kind: &'static dyn ProtocolKind,
}

impl Protocol {
    /// Reads and validates a config file; every error names the file and the field.
    pub fn load(path: &Path) -> Result<Protocol, EvalError> {
        let text = std::fs::read_to_string(path).map_err(EvalError::io(path))?;
        Protocol::from_toml(&text, path)
    }

    /// A config error naming this protocol's file.
    pub fn bad(&self, field: &str, reason: impl Into<String>) -> EvalError {
        EvalError::Config {
            file: self.path.clone(),
            field: field.to_string(),
            reason: reason.into(),
        }
    }

    pub fn from_toml(text: &str, path: &Path) -> Result<Protocol, EvalError> {
        let bad = |field: &str, reason: String| EvalError::Config {
            file: path.to_path_buf(),
            field: field.to_string(),
            reason,
        };
        let syntax = |field: &str| {
            let field = field.to_string();
            move |source| EvalError::ConfigSyntax {
                file: path.to_path_buf(),
                field,
                source: Box::new(source),
            }
        };
        let mut table: toml::Table = toml::from_str(text).map_err(syntax("(file)"))?;
        let shift = match table.remove("shift") {
            Some(toml::Value::Table(t)) => t,
            Some(_) => return Err(bad("shift", "must be a table".into())),
            None => {
                return Err(bad(
                    "shift",
                    "missing: every protocol has a ShiftSpec".into(),
                ));
            }
        };
        let spec = ShiftSpec::from_toml_table(shift).map_err(|source| EvalError::Spec {
            file: path.to_path_buf(),
            field: source.field().unwrap_or("(table)").to_string(),
            source,
        })?;
        let paper: PaperTable = table
            .remove("paper")
            .ok_or_else(|| {
                bad(
                    "paper",
                    "missing: the paper's numbers for this protocol (order, n_seeds, arms, notes)"
                        .into(),
                )
            })?
            .try_into()
            .map_err(syntax("paper"))?;
        let mut arms = BTreeMap::new();
        for (key, value) in paper.arms {
            let arm: ArmKind = key.parse().map_err(|e: csa_core::CsaError| {
                bad(&format!("paper.arms.{key}"), e.to_string())
            })?;
            arms.insert(arm, value);
        }
        let paper = PaperNumbers {
            order: paper.order,
            n_seeds: paper.n_seeds,
            arms,
            notes: paper.notes,
        };
        let sweep_tables: Vec<SweepTable> = match table.remove("sweeps") {
            Some(v) => v.try_into().map_err(syntax("sweeps"))?,
            None => Vec::new(),
        };
        let mut sweeps = Vec::new();
        for (i, t) in sweep_tables.into_iter().enumerate() {
            let field = format!("sweeps[{i}]");
            let axes = t
                .set
                .iter()
                .map(|s| {
                    s.parse()
                        .map_err(|e: String| bad(&format!("{field}.set"), e))
                })
                .collect::<Result<Vec<crate::sweep::Axis>, _>>()?;
            let seeds = t
                .seeds
                .split_once("..")
                .and_then(|(a, b)| {
                    Some(a.trim().parse::<u64>().ok()?..b.trim().parse::<u64>().ok()?)
                })
                .filter(|r| !r.is_empty())
                .ok_or_else(|| {
                    bad(
                        &format!("{field}.seeds"),
                        format!("{:?} is not a non-empty range A..B", t.seeds),
                    )
                })?;
            if sweeps.iter().any(|s: &PlannedSweep| s.name == t.name) {
                return Err(bad(
                    &format!("{field}.name"),
                    format!("two sweeps are named {:?}", t.name),
                ));
            }
            sweeps.push(PlannedSweep {
                name: t.name,
                axes,
                singles: t.singles,
                seeds,
                notes: t.notes,
            });
        }
        let slurm: crate::slurm::SlurmOptions = match table.remove("slurm") {
            Some(v) => v.try_into().map_err(syntax("slurm"))?,
            None => crate::slurm::SlurmOptions::default(),
        };
        slurm.validate(bad)?;
        let kind_name = match table.get("kind") {
            Some(toml::Value::String(s)) => s.clone(),
            _ => {
                return Err(bad(
                    "kind",
                    format!(
                        "missing or not a string; registered kinds: {}",
                        kind_names()
                    ),
                ));
            }
        };
        let kind = self::kind(&kind_name).ok_or_else(|| {
            bad(
                "kind",
                format!(
                    "unknown kind {kind_name:?}; registered kinds: {}",
                    kind_names()
                ),
            )
        })?;
        let own = table
            .remove(kind.name())
            .unwrap_or_else(|| toml::Value::Table(toml::Table::new()));
        let settings: KindConfig =
            toml::Value::Table(toml::Table::from_iter([(kind.name().to_string(), own)]))
                .try_into()
                .map_err(syntax(kind.name()))?;
        let common: CommonConfig = toml::Value::Table(table)
            .try_into()
            .map_err(syntax("(file)"))?;
        let entry = tasks::task_entry(&common.task).map_err(|e| bad("task", e.to_string()))?;
        // A delay as long as the episode would execute nothing the solver asked for.
        if let Some(delay) = spec.dynamics.as_ref().and_then(|d| d.delay.as_ref()) {
            let (_, longest) = delay.bounds();
            if longest >= entry.solver_budget as i64 {
                return Err(bad(
                    "shift.dynamics.delay",
                    format!(
                        "a delay of {longest} control steps is at least {}'s whole step budget                          ({}): no command the solver sends would execute in the episode",
                        common.task, entry.solver_budget
                    ),
                ));
            }
        }
        for (field, value) in [
            ("n_seeds", common.n_seeds),
            ("episodes_per_mix", common.episodes_per_mix),
        ] {
            if value == 0 {
                return Err(bad(field, "must be at least 1".into()));
            }
        }
        if common.calibration_seeds > common.n_seeds {
            return Err(bad(
                "calibration_seeds",
                format!(
                    "{} calibration seeds, but the protocol runs only {}",
                    common.calibration_seeds, common.n_seeds
                ),
            ));
        }
        if common.bootstrap_resamples < MIN_BOOTSTRAP_RESAMPLES {
            return Err(bad(
                "bootstrap_resamples",
                format!("DESIGN §7 asks for at least {MIN_BOOTSTRAP_RESAMPLES}"),
            ));
        }
        let protocol = Protocol {
            common,
            settings,
            spec,
            paper,
            sweeps,
            slurm,
            path: path.to_path_buf(),
            kind,
        };
        kind.validate(&protocol)?;
        Ok(protocol)
    }

    pub fn kind(&self) -> &'static dyn ProtocolKind {
        self.kind
    }

    pub fn id(&self) -> &str {
        &self.common.protocol
    }

    /// A small smoke configuration of the same protocol: 2 seeds, one episode per arm and
    /// mix, fewer probes. Its results go to a separate run folder.
    pub fn quick(self) -> Protocol {
        let n = self.common.n_seeds.min(2);
        let mut quick = self.with_seeds(n);
        quick.common.episodes_per_mix = 1;
        quick.settings.quick();
        quick
    }

    /// The same protocol on its first `n` seeds (the calibration seeds among them).
    pub fn with_seeds(mut self, n: usize) -> Protocol {
        self.common.n_seeds = n;
        self.common.calibration_seeds = self.common.calibration_seeds.min(n);
        self
    }

    pub fn seeds(&self) -> Vec<u64> {
        (0..self.common.n_seeds as u64)
            .map(|i| self.common.first_seed + i)
            .collect()
    }

    /// The environment options every deployment of this protocol runs with.
    pub fn env_options(&self) -> EnvOptions {
        EnvOptions {
            control_mode: self.common.controller,
            robot: self.common.robot,
            ..EnvOptions::default()
        }
    }

    /// The task's scene, loaded once for a seed; every deployment shares it and edits only
    /// copies.
    pub fn load_scene(&self) -> Result<Arc<Model>, EvalError> {
        let entry = tasks::task_entry(&self.common.task)?;
        Ok(Arc::new(entry.load_model_as(self.common.robot)?))
    }
}

fn kind_names() -> String {
    KINDS
        .iter()
        .map(|k| k.name())
        .collect::<Vec<_>>()
        .join(", ")
}

/// Every protocol config in `configs_dir`, in the paper's order (`paper.order`, then id).
pub fn load_all(configs_dir: &Path) -> Result<Vec<Protocol>, EvalError> {
    let mut protocols = Vec::new();
    for entry in std::fs::read_dir(configs_dir).map_err(EvalError::io(configs_dir))? {
        let path = entry.map_err(EvalError::io(configs_dir))?.path();
        if path.extension().is_some_and(|e| e == "toml") {
            protocols.push(Protocol::load(&path)?);
        }
    }
    protocols.sort_by(|a, b| {
        (a.paper.order, a.id().to_string()).cmp(&(b.paper.order, b.id().to_string()))
    });
    Ok(protocols)
}

/// The revision of the method behind a protocol's numbers (the kind's doc § Revisions).
/// Raise it with every change that moves results without touching a config, so a resumed
/// run never mixes seeds computed by two methods.
pub const METHOD_REVISION: u32 = 5;

/// The revision of the vision stack (rendering, localization, the tracker) behind the numbers
/// of the kinds that perceive from renders ([`ProtocolKind::sensing`]), recorded beside
/// [`METHOD_REVISION`] in their `config.toml` (`docs/CSA_VISION.md` § Revisions). Raise it
/// with every change that moves their results and not the state protocols'.
pub const VISION_REVISION: u32 = 2;

#[derive(Serialize)]
struct Resolved<'a> {
    #[serde(flatten)]
    common: &'a CommonConfig,
    #[serde(flatten)]
    settings: &'a KindConfig,
    shift: &'a ShiftSpec,
}

/// The config as a run records it in `config.toml`; a resumed run must produce the same
/// text. It names the file but not its directory, so the same config matches wherever the
/// checkout lives and a fresh clone can resume the committed results, and it names the
/// [`METHOD_REVISION`] (and for the vision kinds the [`VISION_REVISION`]). The paper's numbers
/// are not part of it: they do not change results.
pub fn resolved_config(protocol: &Protocol) -> Result<String, EvalError> {
    let name = protocol.path.file_name().map_or_else(
        || protocol.path.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    let body = toml::to_string(&Resolved {
        common: &protocol.common,
        settings: &protocol.settings,
        shift: &protocol.spec,
    })
    .map_err(|e| protocol.bad("(file)", e.to_string()))?;
    let vision = if protocol.kind().sensing(protocol).is_some() {
        format!(", vision revision {VISION_REVISION}")
    } else {
        String::new()
    };
    Ok(format!(
        "# resolved from {name} by eval {}, method revision {METHOD_REVISION}{vision}\n{body}",
        env!("CARGO_PKG_VERSION")
    ))
}

/// What a run did: the summary, and how many seeds it took from earlier runs.
#[derive(Debug, Clone)]
pub struct RunReport {
    pub summary: Summary,
    /// Seeds read back from `seeds/<n>.json` of an earlier run of the same config.
    pub resumed: usize,
    /// Seeds computed by this run.
    pub computed: usize,
    pub dir: PathBuf,
}

/// Runs (or resumes) a protocol: seeds in parallel on the caller's rayon pool, each written
/// as it finishes, then the summary, table and figure ([`crate::work::run_local`] on the
/// protocol). Results do not depend on the thread count or on which seeds were resumed.
pub fn run(
    protocol: &Protocol,
    results_root: &Path,
    run_name: &str,
    fresh: bool,
    progress: &(dyn Fn(u64) + Sync),
) -> Result<RunReport, EvalError> {
    let work = crate::work::Work::Run {
        protocol: protocol.clone(),
        run: run_name.to_string(),
    };
    let report = crate::work::run_local(&work, results_root, fresh, &|u| progress(u.seed))?;
    let crate::work::Merged::Run(summary) = report.merged else {
        unreachable!("a protocol run merges into a summary")
    };
    Ok(RunReport {
        summary,
        resumed: report.resumed,
        computed: report.computed,
        dir: report.dir,
    })
}

/// The results folder of a protocol run: `results/<protocol>/<run>/`.
pub(crate) fn results_dir(protocol: &Protocol, results_root: &Path, run: &str) -> ResultsDir {
    ResultsDir::new(results_root, protocol.id(), run)
}

/// One seed of a protocol run: the kind's fits and arms, written to `seeds/<n>.json`.
pub(crate) fn compute_seed(
    protocol: &Protocol,
    dir: &ResultsDir,
    seed: u64,
) -> Result<(), EvalError> {
    let kind = protocol.kind;
    let result = kind.run_seed(protocol, seed, kind.held_out())?;
    dir.write_seed(&result)
}

/// Reads every seed file of a run back and writes `summary.json`, `table.md` and the
/// figures. What a run computed and what it resumed give the same bytes.
pub(crate) fn merge(protocol: &Protocol, dir: &ResultsDir) -> Result<Summary, EvalError> {
    let kind = protocol.kind;
    let seeds: Vec<SeedResult> = protocol
        .seeds()
        .iter()
        .map(|&s| crate::work::read_seed(dir, s))
        .collect::<Result<_, _>>()?;
    let summary = Summary::from_seeds(
        protocol.id(),
        kind.held_out(),
        &seeds,
        protocol.common.bootstrap_resamples,
        protocol.common.first_seed,
        kind.decision(),
    );
    dir.write_summary(&summary)?;
    crate::figure::success_bars(&summary, &dir.path().join("success.png"))?;
    kind.outputs(protocol, &summary, dir.path())?;
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shipped(name: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../configs")
            .join(name)
    }

    #[test]
    fn calibration_seeds_must_be_among_the_run_and_follow_a_seed_override() {
        let path = shipped("stack-residual.toml");
        let text = std::fs::read_to_string(&path).unwrap();
        let bad = text.replace("calibration_seeds = 6", "calibration_seeds = 11");
        let err = Protocol::from_toml(&bad, &path).unwrap_err().to_string();
        assert!(err.contains("calibration_seeds"), "{err}");
        let protocol = Protocol::from_toml(&text, &path).unwrap();
        assert_eq!(protocol.common.calibration_seeds, 6);
        assert_eq!(protocol.clone().with_seeds(3).common.calibration_seeds, 3);
        assert_eq!(protocol.quick().common.calibration_seeds, 2);
    }

    #[test]
    fn every_shipped_config_loads_names_a_registered_kind_and_every_kind_has_one() {
        let protocols = load_all(&shipped("")).unwrap();
        assert!(!protocols.is_empty());
        for kind in KINDS {
            assert!(
                protocols.iter().any(|p| p.kind().name() == kind.name()),
                "kind {} has no config in configs/",
                kind.name()
            );
        }
        let orders: Vec<u32> = protocols.iter().map(|p| p.paper.order).collect();
        assert!(orders.is_sorted(), "{orders:?}");
    }

    #[test]
    fn an_unknown_kind_or_field_is_an_error_naming_it() {
        let path = shipped("stack-residual.toml");
        let text = std::fs::read_to_string(&path).unwrap();
        let err = Protocol::from_toml(
            &text.replace("kind = \"residual\"", "kind = \"nope\""),
            &path,
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("nope") && err.contains("residual"), "{err}");
        let err =
            Protocol::from_toml(&text.replace("probe_every", "probe_everyy"), &path).unwrap_err();
        let chain = format!("{err}: {}", std::error::Error::source(&err).unwrap());
        assert!(
            chain.contains("probe_everyy") && chain.contains("residual"),
            "{chain}"
        );
    }

    #[test]
    fn a_delay_as_long_as_the_episode_or_negative_is_refused_naming_the_field() {
        let path = shipped("stack-delay.toml");
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(Protocol::from_toml(&text, &path).is_ok());
        let budget = tasks::task_entry("StackCube-v1").unwrap().solver_budget;
        for delay in [budget as i64, -1] {
            let bad = text.replace("delay = 2", &format!("delay = {delay}"));
            assert_ne!(bad, text);
            let err = Protocol::from_toml(&bad, &path).unwrap_err().to_string();
            assert!(
                err.contains("dynamics.delay") && err.contains("stack-delay.toml"),
                "{err}"
            );
        }
        // One step short of the budget is a (useless but) valid residual ShiftSpec; the
        // delay kind also needs its identification to reach it.
        let long = text.replace("delay = 2", &format!("delay = {}", budget - 1));
        let err = Protocol::from_toml(&long, &path).unwrap_err().to_string();
        assert!(err.contains("max_delay"), "{err}");
    }

    #[test]
    fn declared_sweeps_are_read_and_a_bad_one_names_its_entry() {
        let path = shipped("stack-residual.toml");
        let text = std::fs::read_to_string(&path).unwrap();
        let protocol = Protocol::from_toml(&text, &path).unwrap();
        let gain = protocol
            .sweeps
            .iter()
            .find(|s| s.name == "dynamics.actuator_gain-singles")
            .expect("the shipped config declares the gain sweep");
        assert!(gain.singles);
        assert_eq!(gain.axes[0].field, "dynamics.actuator_gain");
        assert!(gain.axes[0].values.len() >= 5);
        assert!(!gain.seeds.is_empty());
        // Declared sweeps do not change the protocol's own results, so they are not part
        // of the recorded config.
        assert!(!resolved_config(&protocol).unwrap().contains("sweeps"));
        for (from, to, field) in [
            ("seeds = \"0..6\"", "seeds = \"6..0\"", "sweeps[0].seeds"),
            (
                "\"dynamics.actuator_gain=0.9,",
                "\"dynamics.actuator_gain=x,",
                "sweeps[0].set",
            ),
        ] {
            let bad = text.replacen(from, to, 1);
            assert_ne!(bad, text, "{from}");
            let err = Protocol::from_toml(&bad, &path).unwrap_err().to_string();
            assert!(err.contains(field), "{err}");
        }
    }

    #[test]
    fn the_recorded_config_does_not_depend_on_where_the_checkout_lives() {
        let source = shipped("stack-residual.toml");
        let text = std::fs::read_to_string(&source).unwrap();
        let elsewhere = std::env::temp_dir()
            .join(format!("csa-elsewhere-{}", std::process::id()))
            .join("configs");
        std::fs::create_dir_all(&elsewhere).unwrap();
        let copy = elsewhere.join("stack-residual.toml");
        std::fs::write(&copy, &text).unwrap();
        let here = resolved_config(&Protocol::load(&source).unwrap()).unwrap();
        let there = resolved_config(&Protocol::load(&copy).unwrap()).unwrap();
        std::fs::remove_dir_all(elsewhere.parent().unwrap()).unwrap();
        assert_eq!(here, there);
        assert!(here.starts_with("# resolved from stack-residual.toml"));
        assert!(
            here.lines()
                .next()
                .unwrap()
                .ends_with(&format!("method revision {METHOD_REVISION}"))
        );
        // The recorded config reads back as the same protocol.
        let body = here.split_once('\n').unwrap().1;
        let reread: toml::Table = toml::from_str(body).unwrap();
        assert_eq!(reread["kind"].as_str(), Some("residual"));
        assert!(reread.contains_key("residual") && reread.contains_key("shift"));
    }

    /// Committed results resume only if they were written from the same config at the same
    /// method revision. A config edit without a rerun shows here; an older revision means
    /// the results await their rerun (`cargo xtask reproduce --fresh`).
    #[test]
    fn committed_results_are_from_this_config_or_an_older_revision() {
        for protocol in load_all(&shipped("")).unwrap() {
            let committed = Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("../results")
                .join(protocol.id())
                .join("main/config.toml");
            let Ok(text) = std::fs::read_to_string(&committed) else {
                eprintln!("{}: no committed results", protocol.id());
                continue;
            };
            let first = text.lines().next().unwrap_or("");
            let number = |label: &str| -> Option<u32> {
                let (_, rest) = first.split_once(label)?;
                rest.split(',').next()?.trim().parse().ok()
            };
            let revision =
                number("method revision ").expect("the first line names the method revision");
            let vision = number("vision revision ").unwrap_or(1);
            assert!(revision <= METHOD_REVISION, "{}", committed.display());
            let current_vision =
                protocol.kind().sensing(&protocol).is_none() || vision == VISION_REVISION;
            if revision == METHOD_REVISION && current_vision {
                assert_eq!(
                    text,
                    resolved_config(&protocol).unwrap(),
                    "{} was written from another config; rerun `cargo xtask reproduce \
                     --protocol {} --fresh`",
                    committed.display(),
                    protocol.id()
                );
            } else {
                eprintln!(
                    "{}: committed results are method revision {revision} (vision {vision}), \
                     this code is {METHOD_REVISION} (vision {VISION_REVISION}); rerun `cargo \
                     xtask reproduce --fresh`",
                    protocol.id()
                );
            }
        }
    }
}
