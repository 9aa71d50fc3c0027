//! The registered kinds, and reading a config file into a [`Protocol`] of one of them: the
//! top of the protocol floor, the one place that names every kind.

use std::collections::BTreeMap;
use std::path::Path;

use csa_core::{ArmKind, Factor, FactorSet, Module, ShiftSpec};
use serde::Deserialize;

use super::config::{CommonConfig, PaperNumbers, PlannedSweep, SlurmOptions};
use super::{Protocol, ProtocolKind, Registered};
use super::{bc, bc_adapt, delay, iga, interaction, l1, peg, residual, vision};
use crate::EvalError;
use crate::stats::MIN_BOOTSTRAP_RESAMPLES;

/// Every registered kind, in the order `csa list` and the documents show them. A new kind
/// is one line here.
pub static KINDS: &[&dyn ProtocolKind] = &[
    &Registered(residual::Residual),
    &Registered(iga::Iga),
    &Registered(delay::Delay),
    &Registered(vision::Vision),
    &Registered(l1::L1),
    &Registered(bc::Bc),
    &Registered(bc_adapt::BcAdapt),
    &Registered(peg::Peg),
    &Registered(interaction::Interaction),
];

/// The kind named `name`; the error lists the registered ones.
pub fn kind(name: &str) -> Option<&'static dyn ProtocolKind> {
    KINDS.iter().copied().find(|k| k.name() == name)
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PaperTable {
    order: u32,
    n_seeds: usize,
    /// The paper does not state the seed count; `n_seeds` is our reading of it.
    #[serde(default)]
    n_seeds_inferred: bool,
    #[serde(default)]
    arms: BTreeMap<String, f64>,
    #[serde(default)]
    notes: String,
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

impl Protocol {
    /// Reads and validates a config file; every error names the file and the field.
    pub fn load(path: &Path) -> Result<Protocol, EvalError> {
        let text = std::fs::read_to_string(path).map_err(EvalError::io(path))?;
        Protocol::from_toml(&text, path)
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
        // `[paper]` is optional: a protocol the paper does not have is listed after those it
        // has, with no paper column.
        let paper = match table.remove("paper") {
            None => PaperNumbers::not_in_paper(),
            Some(value) => {
                let paper: PaperTable = value.try_into().map_err(syntax("paper"))?;
                let mut arms = BTreeMap::new();
                for (key, value) in paper.arms {
                    let arm: ArmKind = key.parse().map_err(|e: csa_core::CsaError| {
                        bad(&format!("paper.arms.{key}"), e.to_string())
                    })?;
                    arms.insert(arm, value);
                }
                PaperNumbers {
                    order: paper.order,
                    n_seeds: paper.n_seeds,
                    n_seeds_inferred: paper.n_seeds_inferred,
                    arms,
                    notes: paper.notes,
                }
            }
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
            let seeds = super::config::parse_seed_range(&t.seeds)
                .map_err(|e| bad(&format!("{field}.seeds"), e))?;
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
        let slurm: SlurmOptions = match table.remove("slurm") {
            Some(v) => v.try_into().map_err(syntax("slurm"))?,
            None => SlurmOptions::default(),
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
        let kind = kind(&kind_name).ok_or_else(|| {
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
        let settings = kind.parse_settings(own).map_err(syntax(kind.name()))?;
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
                        "a delay of {longest} control steps is at least {}'s whole step \
                         budget ({}): no command the solver sends would execute in the episode",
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
        let evaluation = common.first_seed..common.first_seed + common.n_seeds as u64;
        let calibration = &common.calibration_seeds;
        if let Some(reason) = super::config::scores_calibration_seeds(
            "the evaluation seeds (first_seed .. first_seed + n_seeds)",
            &evaluation,
            calibration,
            "start the evaluation",
        ) {
            return Err(bad("first_seed", reason));
        }
        for (i, planned) in sweeps.iter().enumerate().filter(|(_, p)| !p.singles) {
            if let Some(reason) = super::config::scores_calibration_seeds(
                "the seeds of a sweep of held-out arms",
                &planned.seeds,
                calibration,
                "give its seeds",
            ) {
                return Err(bad(&format!("sweeps[{i}].seeds"), reason));
            }
        }
        if common.bootstrap_resamples < MIN_BOOTSTRAP_RESAMPLES {
            return Err(bad(
                "bootstrap_resamples",
                format!("DESIGN §7 asks for at least {MIN_BOOTSTRAP_RESAMPLES}"),
            ));
        }
        let factors = factor_set(&common, &spec, kind, &bad)?;
        let protocol = Protocol {
            common,
            settings,
            spec,
            paper,
            sweeps,
            slurm,
            path: path.to_path_buf(),
            kind,
            factors,
        };
        kind.validate(&protocol)?;
        Ok(protocol)
    }
}

/// The protocol's factors and held-out mixes, checked: each factor a known module or family
/// (a family under the wrong module is refused naming the right one), none named twice, a
/// module never beside its own family, each family's field in the ShiftSpec, a kind that
/// splits factors, a dynamics factor for the correction's dynamics block; each held-out mix
/// two or more of those factors, none listed twice.
fn factor_set(
    common: &CommonConfig,
    spec: &ShiftSpec,
    kind: &'static dyn ProtocolKind,
    bad: &dyn Fn(&str, String) -> EvalError,
) -> Result<FactorSet, EvalError> {
    let core = |e: csa_core::CsaError| match e {
        csa_core::CsaError::InvalidField { field, reason } => bad(&field, reason),
        other => bad("factors", other.to_string()),
    };
    let factors = match &common.factors {
        None => FactorSet::default(),
        Some(paths) => {
            if !kind.splits_factors() {
                return Err(bad(
                    "factors",
                    format!(
                        "the {} kind runs the paper's three factors (observation, policy, \
                         dynamics); naming families is for the residual and interaction kinds",
                        kind.name()
                    ),
                ));
            }
            let list = paths
                .iter()
                .map(|p| Factor::from_spec_path(p))
                .collect::<Result<Vec<_>, _>>()
                .map_err(core)?;
            let set = FactorSet::new(list).map_err(core)?;
            for &f in set.factors() {
                if !spec.shifts(f) {
                    return Err(bad(
                        &format!("factors: `{}`", f.spec_path()),
                        format!(
                            "the ShiftSpec does not shift it: give shift.{}",
                            match f {
                                Factor::Remap => "policy.scale, matrix, rotation_z_deg or bias",
                                _ => f.spec_path(),
                            }
                        ),
                    ));
                }
            }
            if set.of_module(Module::Dynamics).next().is_none() {
                return Err(bad(
                    "factors",
                    "the correction's dynamics block needs a dynamics factor (the module or \
                     one of its families)"
                        .into(),
                ));
            }
            set
        }
    };
    if let Some(mixes) = &common.held_out {
        if mixes.is_empty() {
            return Err(bad(
                "held_out",
                "lists no mix; leave it out for the default".into(),
            ));
        }
        for (i, mix) in mixes.iter().enumerate() {
            let field = format!("held_out[{i}]");
            if let Some(unknown) = mix.factors().find(|f| !factors.factors().contains(f)) {
                return Err(bad(
                    &field,
                    format!(
                        "`{mix}` names `{unknown}`, which is not one of the protocol's factors ({})",
                        factors
                            .factors()
                            .iter()
                            .map(|f| f.short_name())
                            .collect::<Vec<_>>()
                            .join(", ")
                    ),
                ));
            }
            if !mix.is_held_out() {
                return Err(bad(
                    &field,
                    format!("`{mix}` is not a mix of two or more factors, so it is trained on"),
                ));
            }
            if mixes[..i].contains(mix) {
                return Err(bad(&field, format!("`{mix}` is listed twice")));
            }
        }
    }
    Ok(factors)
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
