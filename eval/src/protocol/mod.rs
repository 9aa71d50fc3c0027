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

mod bc_policy;
pub mod config;
pub mod deployed;
mod doc_parts;
pub mod extras;
mod maintrack;
mod memo;
pub mod pipeline;
mod probes;
pub mod registry;
mod rendered;
mod scoring;
mod sensor_bounds;
pub mod streams;

pub mod bc;
pub mod bc_adapt;
pub mod delay;
pub mod iga;
pub mod interaction;
pub mod l1;
pub mod peg;
pub mod residual;
pub mod reuse;
pub mod vision;

use std::any::Any;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use csa_core::{ArmKind, FactorSet, Holdout, Mask, ShiftSpec};
use mujoco::Model;
use serde::Serialize;
use serde::de::DeserializeOwned;
use tasks::EnvOptions;

pub use config::{CommonConfig, PaperNumbers, PlannedSweep, ResidualConfig, SlurmOptions};
pub use memo::{CACHE_ENV, ReuseCounts, forget_reused, reuse_from_env, set_reuse};

use crate::EvalError;
use crate::deploy::MakeController;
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

    /// The mixes it evaluates on with the paper's three factors, in a fixed order; all of
    /// them held out ([`Protocol::held_out`] is what a protocol evaluates on).
    fn held_out(&self) -> &'static [Mask] {
        &Holdout::HELD_OUT
    }

    /// Whether its protocols may name their own factors (`factors`: a module's families as
    /// separate factors). Kinds built on the paper's three modules alone (a gate over three
    /// modules, an ordered delay, BC over three singles) say no.
    fn splits_factors(&self) -> bool {
        false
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

    /// [`Kind::run_seed`] with `controller` acting in every closed loop instead of the
    /// scripted solver; the probes and fits stay the scripted solver's (the frozen-CSA rule).
    /// How a controller from elsewhere is evaluated (the Python package's `csa.evaluate`).
    /// `None` (the default) for a kind whose closed loops run a controller of its own (the
    /// BC kinds' learned policy).
    fn run_seed_by(
        &self,
        protocol: &Protocol,
        config: &Self::Config,
        seed: u64,
        mixes: &[Mask],
        controller: Arc<dyn MakeController>,
    ) -> Option<Result<SeedResult, EvalError>> {
        let _ = (protocol, config, seed, mixes, controller);
        None
    }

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
    /// [`Kind::splits_factors`].
    fn splits_factors(&self) -> bool;
    /// [`Kind::run_seed`].
    fn run_seed(
        &self,
        protocol: &Protocol,
        seed: u64,
        mixes: &[Mask],
    ) -> Result<SeedResult, EvalError>;
    /// [`Kind::run_seed_by`].
    fn run_seed_by(
        &self,
        protocol: &Protocol,
        seed: u64,
        mixes: &[Mask],
        controller: Arc<dyn MakeController>,
    ) -> Option<Result<SeedResult, EvalError>>;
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
        // Every kind sees the objects through a sensor image of the perception size (the
        // state kinds project their centres into it, the vision kinds render it): a shift as
        // wide as the image moves every object out of it, whatever the kind.
        let size = tasks::shift::PERCEPTION_SIZE;
        protocol.spec.check_image_size(size, size).map_err(|e| {
            protocol.bad(&format!("shift.{}", e.field().unwrap_or("")), e.to_string())
        })?;
        self.0.validate(protocol, self.config(protocol))?;
        // ... and object by object: no start puts a centre out of it, neither one of the
        // episodes its seeds (evaluation and calibration) run nor one of the task's first.
        let c = &protocol.common;
        let seeds = protocol
            .seeds()
            .into_iter()
            .chain(c.calibration_seeds.clone());
        let episodes = seeds
            .flat_map(|s| streams::episode_seeds(s, streams::Purpose::Episodes, c.episodes_per_mix))
            .chain(0..sensor_bounds::SAMPLED_EPISODES);
        match sensor_bounds::off_image(
            &c.task,
            || protocol.load_scene(),
            protocol.env_options(),
            &protocol.spec,
            episodes,
        )? {
            Some((field, reason)) => Err(protocol.bad(&field, reason)),
            None => Ok(()),
        }
    }
    fn arms(&self) -> &'static [ArmKind] {
        self.0.arms()
    }
    fn held_out(&self) -> &'static [Mask] {
        self.0.held_out()
    }
    fn splits_factors(&self) -> bool {
        self.0.splits_factors()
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
    fn run_seed_by(
        &self,
        protocol: &Protocol,
        seed: u64,
        mixes: &[Mask],
        controller: Arc<dyn MakeController>,
    ) -> Option<Result<SeedResult, EvalError>> {
        self.0
            .run_seed_by(protocol, self.config(protocol), seed, mixes, controller)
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
/// `{{@max_commutative}}`) and the baselines it names (`{{@baselines}}`). Measured numbers in its prose are
/// `{{SOURCE:PATH}}` placeholders (see `crate::docs`); numbers quoted from runs that left no
/// result file (earlier revisions, calibration experiments) sit between `{{#quoted}}` and
/// `{{/quoted}}`; a test fails on a number typed anywhere else.
#[derive(Debug, Clone)]
pub struct KindDoc {
    pub file: &'static str,
    pub template: &'static str,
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
    /// The factors, read from `common.factors` (the paper's three without it).
    factors: FactorSet,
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

    /// The protocol's factors, in the order their singles are fitted and reported.
    pub fn factors(&self) -> &FactorSet {
        &self.factors
    }

    /// The mixes the protocol evaluates on, in a fixed order; all of them held out: the
    /// config's `held_out`, else the kind's for the paper's three factors, else every mix of
    /// two or more factors.
    pub fn held_out(&self) -> Vec<Mask> {
        match &self.common.held_out {
            Some(mixes) => mixes.clone(),
            None if self.factors.is_paper() => self.kind.held_out().to_vec(),
            None => self.factors.mixes(),
        }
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
    let result = kind.run_seed(protocol, seed, &protocol.held_out())?;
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
    let result = kind.run_seed(protocol, seed, &protocol.held_out());
    let profile = csa_core::profile::finish();
    Ok((result?, profile))
}

/// The summary of a run's seed results (in seed order): a pure function of them.
pub fn summarize(protocol: &Protocol, seeds: &[SeedResult]) -> Summary {
    Summary::from_seeds(
        protocol.id(),
        &protocol.held_out(),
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
mod tests;
