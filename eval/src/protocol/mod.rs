//! Protocols (DESIGN §6, §12): a config file names a protocol *kind*; the kind supplies its
//! config rules, its arms, its per-seed work, its decision rule and its doc section, and
//! everything else is shared and written once: loading and validating configs
//! ([`registry`]), the resumable, parallel, thread-count-invariant seed loop (`crate::run`),
//! the summary, table and figure (here).
//!
//! A new kind is a module with a [`Kind`] implementation (its settings table is its
//! `Kind::Config`) and one line in [`registry::KINDS`]. Its configs then run through
//! `csa run`, `csa calibrate`, `csa docs`, `cargo xtask reproduce` and the shared pipeline
//! tests without further edits.
//!
//! Floors, each importing only from those before it: [`config`] (a file's shape) and
//! [`streams`]; this module (the kind traits, [`Protocol`], the per-seed file and the
//! merge); the kinds; [`registry`].
//!
//! What it does not do: no printing (the binaries report), no thread pool of its own (the
//! caller's rayon pool runs the seeds).

pub mod config;
pub mod deployed;
mod doc_parts;
pub mod extras;
mod maintrack;
mod memo;
pub mod pipeline;
mod probes;
pub mod registry;
mod scoring;
pub mod streams;

pub mod bc;
pub mod bc_adapt;
pub mod delay;
pub mod iga;
pub mod l1;
pub mod peg;
pub mod residual;
pub mod vision;

use std::any::Any;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use csa_core::{ArmKind, Holdout, Mask, ShiftSpec};
use mujoco::Model;
use serde::Serialize;
use serde::de::DeserializeOwned;
use tasks::EnvOptions;

pub use config::{CommonConfig, PaperNumbers, PlannedSweep, ResidualConfig, SlurmOptions};
pub use memo::{forget_reused, reuse_from_env, set_reuse};

use crate::EvalError;
use crate::perception::Sensing;
use crate::results::ResultsDir;
use crate::rules::{ComposeVsOracle, DecisionRule, SinglesTable};
use crate::summary::{SeedResult, Summary};

/// One kind of protocol, typed by its settings table: what differs between residual,
/// vision, delay, BC and IGA runs. The hooks with defaults are the ones most kinds share;
/// a kind overrides only what it changes. [`Registered`] erases it into a
/// [`ProtocolKind`], which the rest of the code calls.
pub trait Kind: Sync + Send + std::fmt::Debug + 'static {
    /// The `kind = "..."` of its configs, and the name of its settings table.
    const NAME: &'static str;

    /// Its settings: the config's table named [`Kind::NAME`].
    type Config: KindSettings;

    /// Checks the kind's rules on a config whose common fields are already valid.
    fn validate(&self, protocol: &Protocol, config: &Self::Config) -> Result<(), EvalError>;

    /// The arms it reports, each on every held-out mix.
    fn arms(&self) -> &'static [ArmKind];

    /// The mixes it evaluates on, in a fixed order; all of them held out.
    fn held_out(&self) -> &'static [Mask] {
        &Holdout::HELD_OUT
    }

    /// One seed on the given mixes (a subset of [`Kind::held_out`]): its fits and every arm
    /// in closed loop. A mix's numbers must not depend on the other mixes.
    fn run_seed(
        &self,
        protocol: &Protocol,
        config: &Self::Config,
        seed: u64,
        mixes: &[Mask],
    ) -> Result<SeedResult, EvalError>;

    /// The single-factor table of one seed, which the calibration rule reads.
    fn singles(
        &self,
        protocol: &Protocol,
        config: &Self::Config,
        seed: u64,
    ) -> Result<SinglesTable, EvalError>;

    /// GO or NO-GO, per seed and over seeds.
    fn decision(&self) -> &'static dyn DecisionRule {
        &ComposeVsOracle
    }

    /// The frozen document this kind's protocols are reported in.
    fn doc(&self) -> KindDoc;

    /// One protocol's section of that document.
    fn doc_section(&self, summary: &Summary, protocol: &Protocol, config: &Self::Config) -> String;

    /// What the kind's document shows across its protocols (`{{@overview}}`: their summaries
    /// where they have run, in the paper's order; `results_root` for rows read from other
    /// protocols); nothing by default, since every document may place the shared
    /// `{{@at_a_glance}}` table instead.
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
    fn sensing(&self, _protocol: &Protocol, _config: &Self::Config) -> Option<Sensing> {
        None
    }

    /// Outputs beyond the summary, table and success bars every kind gets, written into the
    /// run folder `dir` at the merge: figures (the delay kind's stress panels), files (the BC
    /// kinds' policy).
    fn outputs(
        &self,
        _protocol: &Protocol,
        _config: &Self::Config,
        _summary: &Summary,
        _dir: &Path,
    ) -> Result<(), EvalError> {
        Ok(())
    }
}

/// A kind's settings table. Every kind's protocols probe as the residual protocols do, so
/// every table carries their probe settings.
pub trait KindSettings:
    Serialize + DeserializeOwned + Clone + PartialEq + std::fmt::Debug + Send + Sync + 'static
{
    /// The probe and identification settings.
    fn residual(&self) -> &ResidualConfig;

    /// [`KindSettings::residual`], to edit.
    fn residual_mut(&mut self) -> &mut ResidualConfig;

    /// The same settings for a smoke run (fewer probes, shorter training).
    fn quick(&mut self) {
        self.residual_mut().quick();
    }

    /// How many of the seed's first evaluation episodes the commutator stress replays in
    /// open loop ([`crate::rules::COMMUTATOR_STRESS_EPISODES`] unless the kind sets it).
    fn stress_episodes(&self) -> usize {
        crate::rules::COMMUTATOR_STRESS_EPISODES
    }
}

/// A protocol's settings with their kind's type erased; [`Registered`] gets the type back.
pub trait Settings: std::fmt::Debug + Send + Sync + 'static {
    /// The probe and identification settings.
    fn residual(&self) -> &ResidualConfig;
    /// [`Settings::residual`], to edit.
    fn residual_mut(&mut self) -> &mut ResidualConfig;
    /// The same settings for a smoke run.
    fn quick(&mut self);
    /// [`KindSettings::stress_episodes`].
    fn stress_episodes(&self) -> usize;
    fn clone_box(&self) -> Box<dyn Settings>;
    fn as_any(&self) -> &dyn Any;
}

impl<T: KindSettings> Settings for T {
    fn residual(&self) -> &ResidualConfig {
        KindSettings::residual(self)
    }
    fn residual_mut(&mut self) -> &mut ResidualConfig {
        KindSettings::residual_mut(self)
    }
    fn quick(&mut self) {
        KindSettings::quick(self)
    }
    fn stress_episodes(&self) -> usize {
        KindSettings::stress_episodes(self)
    }
    fn clone_box(&self) -> Box<dyn Settings> {
        Box::new(self.clone())
    }
    fn as_any(&self) -> &dyn Any {
        self
    }
}

impl Clone for Box<dyn Settings> {
    fn clone(&self) -> Box<dyn Settings> {
        self.clone_box()
    }
}

/// A kind as the pipeline, the documents and the binaries call it: [`Kind`] with its
/// settings' type erased. Only [`Registered`] implements it.
pub trait ProtocolKind: Sync + std::fmt::Debug {
    /// [`Kind::NAME`].
    fn name(&self) -> &'static str;
    /// The kind's settings table read from a config's table of its name.
    fn parse_settings(&self, table: toml::Value) -> Result<Box<dyn Settings>, toml::de::Error>;
    /// The resolved config's body (everything below its first line).
    fn resolved_body(&self, protocol: &Protocol) -> Result<String, toml::ser::Error>;
    /// [`Kind::validate`].
    fn validate(&self, protocol: &Protocol) -> Result<(), EvalError>;
    /// [`Kind::arms`].
    fn arms(&self) -> &'static [ArmKind];
    /// [`Kind::held_out`].
    fn held_out(&self) -> &'static [Mask];
    /// [`Kind::run_seed`].
    fn run_seed(
        &self,
        protocol: &Protocol,
        seed: u64,
        mixes: &[Mask],
    ) -> Result<SeedResult, EvalError>;
    /// [`Kind::singles`].
    fn singles(&self, protocol: &Protocol, seed: u64) -> Result<SinglesTable, EvalError>;
    /// [`Kind::decision`].
    fn decision(&self) -> &'static dyn DecisionRule;
    /// [`Kind::doc`].
    fn doc(&self) -> KindDoc;
    /// [`Kind::doc_section`].
    fn doc_section(&self, summary: &Summary, protocol: &Protocol) -> String;
    /// [`Kind::doc_overview`].
    fn doc_overview(
        &self,
        results_root: &Path,
        protocols: &[(&Protocol, Option<&Summary>)],
    ) -> Result<String, EvalError>;
    /// [`Kind::sensing`].
    fn sensing(&self, protocol: &Protocol) -> Option<Sensing>;
    /// [`Kind::outputs`].
    fn outputs(&self, protocol: &Protocol, summary: &Summary, dir: &Path) -> Result<(), EvalError>;
}

/// A [`Kind`] registered with the pipeline (one line in [`registry::KINDS`]).
#[derive(Debug)]
pub struct Registered<K>(pub K);

impl<K: Kind> Registered<K> {
    /// The protocol's settings as this kind's type. A protocol's settings are its kind's:
    /// [`Protocol`] is built only by the registry, which parses them with the kind, and its
    /// settings can be edited but not replaced.
    fn config<'p>(&self, protocol: &'p Protocol) -> &'p K::Config {
        protocol
            .settings
            .as_any()
            .downcast_ref()
            .expect("a protocol's settings are its own kind's (the registry parsed them)")
    }
}

/// A serialized map of one entry, `name → value`: a kind's settings under its table name,
/// as a config file writes them.
struct Named<'a, C>(&'static str, &'a C);

impl<C: Serialize> Serialize for Named<'_, C> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap;
        let mut map = s.serialize_map(Some(1))?;
        map.serialize_entry(self.0, self.1)?;
        map.end()
    }
}

impl<K: Kind> ProtocolKind for Registered<K> {
    fn name(&self) -> &'static str {
        K::NAME
    }
    fn parse_settings(&self, table: toml::Value) -> Result<Box<dyn Settings>, toml::de::Error> {
        Ok(Box::new(table.try_into::<K::Config>()?))
    }
    fn resolved_body(&self, protocol: &Protocol) -> Result<String, toml::ser::Error> {
        #[derive(Serialize)]
        struct Resolved<'a, C: Serialize> {
            #[serde(flatten)]
            common: &'a CommonConfig,
            #[serde(flatten)]
            settings: Named<'a, C>,
            shift: &'a ShiftSpec,
        }
        toml::to_string(&Resolved {
            common: &protocol.common,
            settings: Named(K::NAME, self.config(protocol)),
            shift: &protocol.spec,
        })
    }
    fn validate(&self, protocol: &Protocol) -> Result<(), EvalError> {
        self.0.validate(protocol, self.config(protocol))
    }
    fn arms(&self) -> &'static [ArmKind] {
        self.0.arms()
    }
    fn held_out(&self) -> &'static [Mask] {
        self.0.held_out()
    }
    fn run_seed(
        &self,
        protocol: &Protocol,
        seed: u64,
        mixes: &[Mask],
    ) -> Result<SeedResult, EvalError> {
        self.0
            .run_seed(protocol, self.config(protocol), seed, mixes)
    }
    fn singles(&self, protocol: &Protocol, seed: u64) -> Result<SinglesTable, EvalError> {
        self.0.singles(protocol, self.config(protocol), seed)
    }
    fn decision(&self) -> &'static dyn DecisionRule {
        self.0.decision()
    }
    fn doc(&self) -> KindDoc {
        self.0.doc()
    }
    fn doc_section(&self, summary: &Summary, protocol: &Protocol) -> String {
        self.0.doc_section(summary, protocol, self.config(protocol))
    }
    fn doc_overview(
        &self,
        results_root: &Path,
        protocols: &[(&Protocol, Option<&Summary>)],
    ) -> Result<String, EvalError> {
        self.0.doc_overview(results_root, protocols)
    }
    fn sensing(&self, protocol: &Protocol) -> Option<Sensing> {
        self.0.sensing(protocol, self.config(protocol))
    }
    fn outputs(&self, protocol: &Protocol, summary: &Summary, dir: &Path) -> Result<(), EvalError> {
        self.0
            .outputs(protocol, self.config(protocol), summary, dir)
    }
}

/// A kind's frozen document, `docs/<file>`, written from its Markdown template
/// (`docs/src/<file>`, included by the kind). The template places the generated parts by name:
/// `{{@overview}}` (the kind's [`Kind::doc_overview`]) or `{{@at_a_glance}}` (one row per
/// protocol: the judged arm, the oracle, the best baseline, both decisions), `{{@protocols}}` (one section per
/// protocol: its tables, calibration record and sweeps), `{{@evaluation}}` (how the numbers
/// were measured), the decision rule's thresholds (`{{@max_gap_pp}}`, `{{@min_gain_pp}}`,
/// `{{@max_commutative}}`) and the kind's own `parts`. Measured numbers in its prose are
/// `{{SOURCE:PATH}}` placeholders (see `crate::docs`); numbers quoted from runs that left no
/// result file (earlier revisions, calibration experiments) sit between `{{#quoted}}` and
/// `{{/quoted}}`; a test fails on a number typed anywhere else.
#[derive(Debug, Clone)]
pub struct KindDoc {
    pub file: &'static str,
    pub template: &'static str,
    /// Named text only this kind supplies (`{{@NAME}}`).
    pub parts: Vec<(&'static str, String)>,
}

/// A config read from a file and validated ([`Protocol::load`], in [`registry`]). The
/// ShiftSpec is parsed once, from the file's `[shift]` table; nothing keeps the raw text.
#[derive(Debug, Clone)]
pub struct Protocol {
    pub common: CommonConfig,
    /// The kind's settings table; [`Protocol::settings_mut`] edits it.
    settings: Box<dyn Settings>,
    pub spec: ShiftSpec,
    pub paper: PaperNumbers,
    /// The sweeps the config declares, in file order.
    pub sweeps: Vec<PlannedSweep>,
    /// The `[slurm]` table: how the Slurm backend submits this protocol's units. Like
    /// `[paper]`, not part of the resolved config.
    pub slurm: SlurmOptions,
    pub path: PathBuf,
    kind: &'static dyn ProtocolKind,
}

impl Protocol {
    /// The kind's settings table.
    pub fn settings(&self) -> &dyn Settings {
        self.settings.as_ref()
    }

    /// The kind's settings table as its own type, if this protocol is of the kind whose
    /// settings are `T`.
    pub fn settings_as<T: KindSettings>(&self) -> Option<&T> {
        self.settings.as_any().downcast_ref()
    }

    /// The kind's settings table, to edit (its type stays the kind's).
    pub fn settings_mut(&mut self) -> &mut dyn Settings {
        self.settings.as_mut()
    }

    /// A config error naming this protocol's file.
    pub fn bad(&self, field: &str, reason: impl Into<String>) -> EvalError {
        EvalError::Config {
            file: self.path.clone(),
            field: field.to_string(),
            reason: reason.into(),
        }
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

    /// The same protocol on its first `n` evaluation seeds.
    pub fn with_seeds(mut self, n: usize) -> Protocol {
        self.common.n_seeds = n;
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

/// The revision of the method behind a protocol's numbers (the kind's doc § Revisions).
/// Raise it with every change that moves results without touching a config, so a resumed
/// run never mixes seeds computed by two methods.
pub const METHOD_REVISION: u32 = 5;

/// The revision of the vision stack (rendering, localization, the tracker) behind the numbers
/// of the kinds that perceive from renders ([`ProtocolKind::sensing`]), recorded beside
/// [`METHOD_REVISION`] in their `config.toml` (`docs/CSA_VISION.md` § Revisions). Raise it
/// with every change that moves their results and not the state protocols'.
pub const VISION_REVISION: u32 = 2;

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
    let body = protocol
        .kind()
        .resolved_body(protocol)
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

/// One seed of a protocol, computed on the calling thread with its phases timed
/// (`csa profile`): the seed's result, exactly as a run computes it, and where its wall time
/// went.
pub fn profile_seed(
    protocol: &Protocol,
    seed: u64,
) -> Result<(SeedResult, csa_core::profile::Profile), EvalError> {
    let kind = protocol.kind;
    csa_core::profile::start();
    let result = kind.run_seed(protocol, seed, kind.held_out());
    let profile = csa_core::profile::finish();
    Ok((result?, profile))
}

/// The summary of a run's seed results (in seed order): a pure function of them.
pub fn summarize(protocol: &Protocol, seeds: &[SeedResult]) -> Summary {
    Summary::from_seeds(
        protocol.id(),
        protocol.kind.held_out(),
        seeds,
        protocol.common.bootstrap_resamples,
        protocol.common.first_seed,
        protocol.kind.decision(),
    )
}

/// Reads every seed file of a run back and writes `summary.json`, `table.md` and the
/// figures. What a run computed and what it resumed give the same bytes.
pub(crate) fn merge(protocol: &Protocol, dir: &ResultsDir) -> Result<Summary, EvalError> {
    let kind = protocol.kind;
    let seeds: Vec<SeedResult> = protocol
        .seeds()
        .iter()
        .map(|&s| dir.require_seed(s))
        .collect::<Result<_, _>>()?;
    let summary = summarize(protocol, &seeds);
    dir.write_summary(&summary)?;
    crate::figure::success_bars(&summary, &dir.path().join("success.png"))?;
    kind.outputs(protocol, &summary, dir.path())?;
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::registry::{KINDS, load_all};
    use super::*;

    fn shipped(name: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../configs")
            .join(name)
    }

    /// Evaluation seeds never meet calibration seeds (DESIGN §3, §7), and a config without
    /// calibration seeds is refused, each by the field's name.
    #[test]
    fn evaluation_seeds_overlapping_calibration_seeds_or_no_calibration_seeds_are_refused() {
        let path = shipped("stack-residual.toml");
        let text = std::fs::read_to_string(&path).unwrap();
        let protocol = Protocol::from_toml(&text, &path).unwrap();
        assert_eq!(protocol.common.calibration_seeds, 0..6);
        assert!(protocol.common.first_seed >= 6);
        for (from, to, field) in [
            ("first_seed = 100", "first_seed = 5", "first_seed"),
            (
                "calibration_seeds = 6",
                "calibration_seeds = \"95..101\"",
                "first_seed",
            ),
            (
                "calibration_seeds = 6",
                "calibration_seeds = 0",
                "calibration_seeds",
            ),
            (
                "calibration_seeds = 6",
                "calibration_seeds = \"6..6\"",
                "calibration_seeds",
            ),
            ("calibration_seeds = 6\n", "", "calibration_seeds"),
            // The phase diagrams score held-out mixes: not on calibration seeds either.
            (
                "seeds = \"100..106\"",
                "seeds = \"2..8\"",
                "sweeps[4].seeds",
            ),
        ] {
            let bad = text.replace(from, to);
            assert_ne!(bad, text, "{from}");
            let err = crate::error_chain(&Protocol::from_toml(&bad, &path).unwrap_err());
            assert!(err.contains(field), "{from} -> {to}: {err}");
        }
        // A range reads as itself, and a seed override keeps the calibration seeds.
        let ranged = text.replace("calibration_seeds = 6", "calibration_seeds = \"10..16\"");
        let ranged = Protocol::from_toml(&ranged, &path).unwrap();
        assert_eq!(ranged.common.calibration_seeds, 10..16);
        assert_eq!(
            protocol.clone().with_seeds(3).common.calibration_seeds,
            0..6
        );
        assert_eq!(protocol.clone().quick().common.calibration_seeds, 0..6);
        // From the command line too: held-out arms on calibration seeds are refused, a
        // singles sweep (calibration's own kind of measurement) is not.
        let axes = || vec!["dynamics.actuator_gain=0.98".parse().unwrap()];
        let sweep =
            |mode, seeds| crate::sweep::Sweep::new(protocol.clone(), axes(), mode, seeds, None);
        let err = crate::error_chain(&sweep(crate::sweep::SweepMode::Arms, 5..7).unwrap_err());
        assert!(
            err.contains("--seeds") && err.contains("calibration seeds 0..6"),
            "{err}"
        );
        assert!(sweep(crate::sweep::SweepMode::Arms, 6..8).is_ok());
        assert!(sweep(crate::sweep::SweepMode::Singles, 0..2).is_ok());
    }

    /// Every committed summary is recomputed, to the byte, from its seed files alone; and a
    /// run whose seeds keep their episodes reports the episode-level intervals, the paired
    /// differences and both decisions.
    #[test]
    fn committed_summaries_are_recomputed_from_their_seed_files_alone() {
        let results = Path::new(env!("CARGO_MANIFEST_DIR")).join("../results");
        let mut checked = 0;
        for protocol in load_all(&shipped("")).unwrap() {
            let dir = ResultsDir::at(&results.join(protocol.id()).join("main"));
            let Ok(config) = std::fs::read_to_string(dir.path().join("config.toml")) else {
                continue;
            };
            if config != resolved_config(&protocol).unwrap() {
                continue; // awaiting its rerun (the revision test reports it)
            }
            let seeds: Vec<SeedResult> = protocol
                .seeds()
                .iter()
                .map(|&s| dir.require_seed(s).unwrap())
                .collect();
            let summary = summarize(&protocol, &seeds);
            let mut json = serde_json::to_vec_pretty(&summary).unwrap();
            json.push(b'\n');
            let committed = std::fs::read(dir.path().join("summary.json")).unwrap();
            assert!(
                json == committed,
                "{}: summary.json differs from its seeds'",
                protocol.id()
            );
            if seeds.iter().all(|s| !s.episodes.is_empty()) {
                assert!(summary.decisions.is_some(), "{}", protocol.id());
                assert!(!summary.paired.is_empty(), "{}", protocol.id());
                for (arm, a) in &summary.arms {
                    let e = a.episodes.as_ref().unwrap();
                    assert_eq!(
                        e.episodes,
                        seeds.len() * summary.held_out.len() * protocol.common.episodes_per_mix,
                        "{}: {arm}",
                        protocol.id()
                    );
                    assert!(e.effective_episodes <= e.episodes);
                }
            }
            checked += 1;
        }
        eprintln!("{checked} committed summaries recomputed");
        assert!(checked > 0, "no committed summary was recomputed");
    }

    /// Every shipped config evaluates on seeds apart from its calibration seeds.
    #[test]
    fn no_shipped_config_evaluates_on_its_calibration_seeds() {
        for p in load_all(&shipped("")).unwrap() {
            let c = &p.common;
            let evaluation = c.first_seed..c.first_seed + c.n_seeds as u64;
            assert!(
                evaluation.start >= c.calibration_seeds.end
                    || evaluation.end <= c.calibration_seeds.start,
                "{}: {evaluation:?} meets {:?}",
                p.id(),
                c.calibration_seeds
            );
            for s in p.sweeps.iter().filter(|s| !s.singles) {
                assert!(
                    s.seeds.start >= c.calibration_seeds.end
                        || s.seeds.end <= c.calibration_seeds.start,
                    "{}: sweep {} on {:?}",
                    p.id(),
                    s.name,
                    s.seeds
                );
            }
        }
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
    fn a_config_without_a_paper_table_loads_and_is_listed_after_the_papers() {
        let path = shipped("push-residual.toml");
        let text = std::fs::read_to_string(&path).unwrap();
        let start = text.find("[paper]").unwrap();
        let end = text.find("[shift]").unwrap();
        let without = format!("{}{}", &text[..start], &text[end..]);
        let p = Protocol::from_toml(&without, &path).unwrap();
        assert_eq!(p.paper, PaperNumbers::not_in_paper());
        let with = Protocol::from_toml(&text, &path).unwrap();
        assert!(with.paper.order < p.paper.order);
        assert_eq!(p.paper.seeds_phrase(), "not in the paper");
        assert_eq!(with.paper.seeds_phrase(), "9 in the paper");
        assert_eq!(
            resolved_config(&p).unwrap(),
            resolved_config(&with).unwrap()
        );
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
