//! Residual CSA protocols on the state stack (DESIGN §4–§7): per seed, sample the ShiftSpec,
//! collect exact-reset probes along source solver trajectories, fit the single-factor
//! operators, and run every arm in closed loop on each held-out mix; then aggregate.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use csa_core::arms::{self, Arm};
use csa_core::identify::{IdentifyConfig, estimate_coordinates, identify_oracle, identify_singles};
use csa_core::{Correction, Deployment, Factor, Holdout, Mask, ShiftSpec};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use tasks::{ControlMode, EnvOptions, ShiftedEnv};

use crate::EvalError;
use crate::deploy::{TaskProbes, run_episode};
use crate::results::ResultsDir;
use crate::stats::MIN_BOOTSTRAP_RESAMPLES;
use crate::summary::{SeedResult, Summary, arm};

/// A protocol's config file (`configs/<protocol>.toml`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProtocolConfig {
    pub protocol: String,
    /// Registered task name, e.g. `StackCube-v1`.
    pub task: String,
    /// The solver's action space; the state protocols use `pd_ee_delta_pose`.
    pub controller: String,
    pub n_seeds: usize,
    /// Seeds are `first_seed .. first_seed + n_seeds`.
    #[serde(default)]
    pub first_seed: u64,
    /// Closed-loop episodes per arm and held-out mix (the same initial states for every arm).
    pub episodes_per_mix: usize,
    /// Source solver episodes whose states become probe states.
    pub probe_episodes: usize,
    /// Keep every n-th control step of those episodes as a probe state.
    pub probe_every: usize,
    /// Standard deviation of the noise on the solver's translation command in probes.
    pub probe_noise: f64,
    #[serde(default = "default_resamples")]
    pub bootstrap_resamples: usize,
    /// The first this-many seeds are the ones the ShiftSpec was calibrated on (DESIGN §3);
    /// the frozen doc shows their single-factor table apart from the whole run's.
    #[serde(default)]
    pub calibration_seeds: usize,
    #[serde(default)]
    pub identify: IdentifyConfig,
    /// The ShiftSpec, as csa-core reads it.
    pub shift: toml::Table,
}

fn default_resamples() -> usize {
    MIN_BOOTSTRAP_RESAMPLES
}

/// A config read from a file, with its ShiftSpec validated.
#[derive(Debug, Clone)]
pub struct Protocol {
    pub config: ProtocolConfig,
    pub spec: ShiftSpec,
    pub mode: ControlMode,
    pub path: PathBuf,
}

impl Protocol {
    /// Reads and validates a config file; every error names the file and the field.
    pub fn load(path: &Path) -> Result<Protocol, EvalError> {
        let text = std::fs::read_to_string(path).map_err(|e| EvalError::Io {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })?;
        Protocol::from_toml(&text, path)
    }

    pub fn from_toml(text: &str, path: &Path) -> Result<Protocol, EvalError> {
        let bad = |field: &str, reason: String| EvalError::Config {
            file: path.to_path_buf(),
            field: field.to_string(),
            reason,
        };
        let config: ProtocolConfig =
            toml::from_str(text).map_err(|e| bad("(file)", e.to_string().trim().to_string()))?;
        let shift_text = toml::to_string(&config.shift).map_err(|e| bad("shift", e.to_string()))?;
        let spec = ShiftSpec::from_toml_str(&shift_text).map_err(|e| {
            bad(
                &format!("shift.{}", e.field().unwrap_or("(table)")),
                e.to_string(),
            )
        })?;
        if spec.mask() != Mask::ALL {
            return Err(bad(
                "shift",
                format!(
                    "a residual protocol shifts all three factors, this one only {}",
                    spec.mask()
                ),
            ));
        }
        let mode = ControlMode::from_name(&config.controller)
            .map_err(|e| bad("controller", e.to_string()))?;
        if mode != ControlMode::PdEeDeltaPose {
            return Err(bad(
                "controller",
                "the state protocols remap TCP translations, so they need pd_ee_delta_pose".into(),
            ));
        }
        tasks::task_entry(&config.task).map_err(|e| bad("task", e.to_string()))?;
        for (field, value) in [
            ("n_seeds", config.n_seeds),
            ("episodes_per_mix", config.episodes_per_mix),
            ("probe_episodes", config.probe_episodes),
            ("probe_every", config.probe_every),
        ] {
            if value == 0 {
                return Err(bad(field, "must be at least 1".into()));
            }
        }
        if config.calibration_seeds > config.n_seeds {
            return Err(bad(
                "calibration_seeds",
                format!(
                    "{} calibration seeds, but the protocol runs only {}",
                    config.calibration_seeds, config.n_seeds
                ),
            ));
        }
        if config.bootstrap_resamples < MIN_BOOTSTRAP_RESAMPLES {
            return Err(bad(
                "bootstrap_resamples",
                format!("DESIGN §7 asks for at least {MIN_BOOTSTRAP_RESAMPLES}"),
            ));
        }
        Ok(Protocol {
            config,
            spec,
            mode,
            path: path.to_path_buf(),
        })
    }

    /// A small smoke configuration of the same protocol: 2 seeds, one episode per arm and
    /// mix, fewer probes. Its results go to a separate run folder.
    pub fn quick(self) -> Protocol {
        let n = self.config.n_seeds.min(2);
        let mut quick = self.with_seeds(n);
        quick.config.episodes_per_mix = 1;
        quick.config.probe_episodes = 1;
        quick.config.identify.n_transition_probes =
            quick.config.identify.n_transition_probes.min(64);
        quick
    }

    /// The same protocol on its first `n` seeds (the calibration seeds among them).
    pub fn with_seeds(mut self, n: usize) -> Protocol {
        self.config.n_seeds = n;
        self.config.calibration_seeds = self.config.calibration_seeds.min(n);
        self
    }

    pub fn seeds(&self) -> Vec<u64> {
        (0..self.config.n_seeds as u64)
            .map(|i| self.config.first_seed + i)
            .collect()
    }

    /// The environment options every deployment of this protocol runs with.
    pub fn env_options(&self) -> EnvOptions {
        EnvOptions {
            control_mode: self.mode,
            ..EnvOptions::default()
        }
    }

    /// The held-out mixes, by name, in a fixed order.
    pub fn held_out_names() -> Vec<String> {
        Holdout::HELD_OUT.iter().map(|m| m.to_string()).collect()
    }
}

/// Derived seeds: each stream gets its own, so adding probes never moves episode states.
fn stream(seed: u64, purpose: u64) -> u64 {
    seed.wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(purpose.wrapping_mul(0xBF58_476D_1CE4_E5B9))
}
const SPEC_STREAM: u64 = 1;
const PROBE_STREAM: u64 = 2;
const FIT_STREAM: u64 = 3;
const EPISODE_STREAM: u64 = 4;

fn episode_seeds(seed: u64, n: usize) -> Vec<u64> {
    (0..n as u64)
        .map(|k| stream(seed, EPISODE_STREAM) % 1_000_000_007 + k)
        .collect()
}

fn csa_err(err: csa_core::CsaError) -> EvalError {
    EvalError::Fit {
        reason: err.to_string(),
    }
}

fn task_err(err: tasks::TaskError) -> EvalError {
    EvalError::Simulation {
        reason: err.to_string(),
    }
}

/// Success rate of `correction` on a deployment over the seed's episodes; diverged episodes
/// are failures and their reasons are kept.
fn success_rate(
    env: &mut ShiftedEnv,
    correction: &Correction,
    seeds: &[u64],
    diverged: &mut Vec<String>,
) -> Result<f64, EvalError> {
    let mut wins = 0;
    for &s in seeds {
        let episode = run_episode(env, correction, s).map_err(csa_err)?;
        if let Some(reason) = episode.diverged {
            diverged.push(format!("episode {s}: {reason}"));
        }
        wins += usize::from(episode.success);
    }
    Ok(wins as f64 / seeds.len() as f64)
}

/// What the singles did for one seed: zero shot and the single's own inverse on each
/// single-factor deployment. The calibration rule of DESIGN §3 reads only these.
pub fn singles_table(protocol: &Protocol, seed: u64) -> Result<BTreeMap<String, f64>, EvalError> {
    let (fits, _, _) = fit_seed(protocol, seed)?;
    singles_with(protocol, seed, &fits, &mut Vec::new())
}

fn singles_with(
    protocol: &Protocol,
    seed: u64,
    fits: &csa_core::SingleFits,
    diverged: &mut Vec<String>,
) -> Result<BTreeMap<String, f64>, EvalError> {
    let resolved = sample(protocol, seed)?;
    let episodes = episode_seeds(seed, protocol.config.episodes_per_mix);
    let mut out = BTreeMap::new();
    for factor in Factor::ALL {
        let mask = factor.mask();
        let mut env = ShiftedEnv::make(
            &protocol.config.task,
            protocol.env_options(),
            &resolved.masked(mask),
        )
        .map_err(task_err)?;
        let zero = success_rate(&mut env, &Correction::identity(), &episodes, diverged)?;
        let own = success_rate(
            &mut env,
            &arms::single(fits, factor).map_err(csa_err)?.correction,
            &episodes,
            diverged,
        )?;
        out.insert(format!("single_{mask}_zero_shot"), zero);
        out.insert(format!("single_{mask}_own_inverse"), own);
    }
    Ok(out)
}

fn sample(protocol: &Protocol, seed: u64) -> Result<csa_core::ResolvedSpec, EvalError> {
    protocol
        .spec
        .sample(&mut ChaCha8Rng::seed_from_u64(stream(seed, SPEC_STREAM)))
        .map_err(csa_err)
}

/// Probes and single-factor fits for one seed.
pub fn fit_seed(
    protocol: &Protocol,
    seed: u64,
) -> Result<(csa_core::SingleFits, TaskProbes, ChaCha8Rng), EvalError> {
    let resolved = sample(protocol, seed)?;
    let c = &protocol.config;
    let probe_seeds: Vec<u64> = (0..c.probe_episodes as u64)
        .map(|k| stream(seed, PROBE_STREAM) % 1_000_000_007 + k)
        .collect();
    let mut probes = TaskProbes::collect(
        &c.task,
        protocol.env_options(),
        &resolved,
        &probe_seeds,
        c.probe_every,
        c.probe_noise,
    )
    .map_err(task_err)?;
    let mut rng = ChaCha8Rng::seed_from_u64(stream(seed, FIT_STREAM));
    let fits = identify_singles(&mut probes, &c.identify, &mut rng).map_err(csa_err)?;
    Ok((fits, probes, rng))
}

/// One seed: fit the singles, then every arm on every held-out mix, in closed loop.
pub fn run_seed(protocol: &Protocol, seed: u64) -> Result<SeedResult, EvalError> {
    let c = &protocol.config;
    let resolved = sample(protocol, seed)?;
    let (fits, mut probes, mut rng) = fit_seed(protocol, seed)?;
    let episodes = episode_seeds(seed, c.episodes_per_mix);
    let mut success: BTreeMap<String, BTreeMap<String, f64>> = BTreeMap::new();
    let mut diverged = Vec::new();
    let mut extras = BTreeMap::new();
    extras.insert("ridge".to_string(), fits.dynamics_choice.ridge);
    extras.insert("mix".to_string(), fits.dynamics_choice.mix);
    let removed = if fits.dynamics_choice.uncorrected_error > 0.0 {
        1.0 - fits.dynamics_choice.val_error / fits.dynamics_choice.uncorrected_error
    } else {
        0.0
    };
    extras.insert("residual_improvement_ratio".to_string(), removed);
    extras.extend(singles_with(protocol, seed, &fits, &mut diverged)?);

    for mask in Holdout::HELD_OUT {
        let mix = mask.to_string();
        let mut env = ShiftedEnv::make(&c.task, protocol.env_options(), &resolved.masked(mask))
            .map_err(task_err)?;
        let mut record = |name: &str, value: f64| {
            success
                .entry(name.to_string())
                .or_default()
                .insert(mix.clone(), value);
        };
        let zero = success_rate(&mut env, &Correction::identity(), &episodes, &mut diverged)?;
        record(arm::ZERO_SHOT, zero);
        let (_, scores) = arms::best_single(&fits, &mut |candidate: &Arm| {
            let s = success_rate(&mut env, &candidate.correction, &episodes, &mut diverged)
                .map_err(|e| csa_core::CsaError::InvalidArgument {
                    name: "best-single episode".into(),
                    reason: e.to_string(),
                })?;
            Ok(s)
        })
        .map_err(csa_err)?;
        record(arm::BEST_SINGLE, scores.iter().copied().fold(0.0, f64::max));
        let average = arms::param_average(&fits).map_err(csa_err)?;
        record(
            arm::PARAM_AVERAGE,
            success_rate(&mut env, &average.correction, &episodes, &mut diverged)?,
        );
        let composed = arms::compose(&fits, mask).map_err(csa_err)?;
        record(
            arm::COMPOSE,
            success_rate(&mut env, &composed.correction, &episodes, &mut diverged)?,
        );

        // The few-shot estimate and the oracle probe the deployed mix itself.
        let estimate = estimate_coordinates(
            &mut Deployment::new(&mut probes, mask),
            &fits,
            &c.identify,
            &mut rng,
        )
        .map_err(csa_err)?;
        let fewshot = arms::compose_fewshot(&fits, estimate.theta).map_err(csa_err)?;
        record(
            arm::COMPOSE_FEWSHOT,
            success_rate(&mut env, &fewshot.correction, &episodes, &mut diverged)?,
        );
        for (i, name) in ["obs", "pol", "dyn"].iter().enumerate() {
            extras.insert(format!("fewshot_theta_{name}_{mix}"), estimate.theta.0[i]);
        }
        let oracle_fit = identify_oracle(
            &mut Deployment::new(&mut probes, mask),
            &c.identify,
            &mut rng,
        )
        .map_err(csa_err)?;
        let oracle = arms::oracle_mixed(&oracle_fit).map_err(csa_err)?;
        record(
            arm::ORACLE_MIXED,
            success_rate(&mut env, &oracle.correction, &episodes, &mut diverged)?,
        );
        extras.insert(format!("oracle_mix_{mix}"), oracle_fit.dynamics_choice.mix);
    }
    Ok(SeedResult {
        seed,
        success,
        diverged,
        extras,
    })
}

/// The revision of the method behind a protocol's numbers (docs/CSA_RESIDUAL.md §
/// Revisions). Raise it with every change that moves results without touching a config, so
/// a resumed run never mixes seeds computed by two methods.
pub const METHOD_REVISION: u32 = 3;

/// The config as a run records it in `config.toml`; a resumed run must produce the same
/// text. It names the file but not its directory, so the same config matches wherever the
/// checkout lives and a fresh clone can resume the committed results, and it names the
/// [`METHOD_REVISION`].
pub fn resolved_config(protocol: &Protocol) -> Result<String, EvalError> {
    let name = protocol.path.file_name().map_or_else(
        || protocol.path.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    let body = toml::to_string(&protocol.config).map_err(|e| EvalError::Config {
        file: protocol.path.clone(),
        field: "(file)".into(),
        reason: e.to_string(),
    })?;
    Ok(format!(
        "# resolved from {name} by eval {}, method revision {METHOD_REVISION}\n{body}",
        env!("CARGO_PKG_VERSION")
    ))
}

/// Runs (or resumes) a protocol: seeds in parallel, each written as it finishes, then the
/// summary, table and figure. Results do not depend on the thread count.
pub fn run(
    protocol: &Protocol,
    results_root: &Path,
    run_name: &str,
    fresh: bool,
    progress: &(dyn Fn(u64) + Sync),
) -> Result<Summary, EvalError> {
    let dir = ResultsDir::new(results_root, &protocol.config.protocol, run_name);
    let resolved_config = resolved_config(protocol)?;
    dir.prepare(&resolved_config, fresh)?;
    let results: Vec<Result<SeedResult, EvalError>> = protocol
        .seeds()
        .par_iter()
        .map(|&seed| {
            let result = match dir.load_seed(seed)? {
                Some(done) => done,
                None => {
                    let r = run_seed(protocol, seed)?;
                    dir.write_seed(&r)?;
                    r
                }
            };
            progress(seed);
            Ok(result)
        })
        .collect();
    let seeds: Vec<SeedResult> = results.into_iter().collect::<Result<_, _>>()?;
    let summary = Summary::from_seeds(
        &protocol.config.protocol,
        &Protocol::held_out_names(),
        &seeds,
        protocol.config.bootstrap_resamples,
        protocol.config.first_seed,
    );
    dir.write_summary(&summary)?;
    crate::figure::success_bars(&summary, &dir.path().join("success.png"))?;
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn calibration_seeds_must_be_among_the_run_and_follow_a_seed_override() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/stack-residual.toml");
        let text = std::fs::read_to_string(&path).unwrap();
        let bad = text.replace("calibration_seeds = 6", "calibration_seeds = 11");
        let err = Protocol::from_toml(&bad, &path).unwrap_err().to_string();
        assert!(err.contains("calibration_seeds"), "{err}");
        let protocol = Protocol::from_toml(&text, &path).unwrap();
        assert_eq!(protocol.config.calibration_seeds, 6);
        assert_eq!(protocol.clone().with_seeds(3).config.calibration_seeds, 3);
        assert_eq!(protocol.quick().config.calibration_seeds, 2);
    }

    #[test]
    fn the_recorded_config_does_not_depend_on_where_the_checkout_lives() {
        let source = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/stack-residual.toml");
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
        // And it is what the committed results were written with, so they resume.
        let committed = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../results/stack-residual/main/config.toml");
        assert_eq!(
            std::fs::read_to_string(committed).unwrap(),
            here,
            "results/stack-residual/main was written from another config; rerun \
             `cargo xtask reproduce --protocol stack-residual --fresh`"
        );
    }
}
