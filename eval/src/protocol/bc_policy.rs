//! The BC kinds' source policy (`bc`, `bc_adapt`): its settings, its training on source
//! demonstrations (once per process and settings), what every seed file records of it, its
//! weights on disk, one seed's frozen-CSA fits with it in every closed loop, and its
//! description in the documents.

use std::path::Path;
use std::sync::Arc;

use csa_core::Correction;
use csa_core::profile::span;
use models::{Architecture, Policy, TrainConfig};
use serde::{Deserialize, Serialize};

use super::Protocol;
pub use super::extras::SOURCE_SUCCESS;
use super::memo::Memo;
use super::pipeline::{Fitted, Perceive};
use super::streams::{Purpose, episode_seeds};
use crate::EvalError;
use crate::bc::{self, BcController, PhaseRule};
use crate::summary::{SeedResult, Summary};

/// A source-trained policy: its shape, its input and its training.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BcPolicyConfig {
    pub architecture: Architecture,
    /// The phase one-hot (from the task's phase rule) in the input.
    pub phase_scaffold: bool,
    /// Scripted source episodes recorded; the successful ones are kept.
    pub demo_episodes: usize,
    /// Execution noise on the demonstrations' motion entries, in action units (uniform, this
    /// standard deviation; each step is labelled with the solver's noise-free command):
    /// `eval::deploy::Recording::noise`. 0 for plain demonstrations.
    #[serde(default)]
    pub demo_noise: f64,
    /// Source episodes the trained policy's own success is measured on.
    pub source_eval_episodes: usize,
    /// One policy for every seed, trained with `training.seed`; otherwise (the default)
    /// each protocol seed trains its own, with the training seed its stream gives
    /// ([`BcPolicyConfig::for_seed`]).
    #[serde(default)]
    pub shared: bool,
    pub training: TrainConfig,
}

impl BcPolicyConfig {
    /// The settings protocol seed `seed`'s policy is trained with: these, or, unless shared,
    /// with the training seed of the seed's own [`Purpose::BcTraining`] stream.
    pub fn for_seed(&self, seed: u64) -> BcPolicyConfig {
        let mut c = self.clone();
        if !self.shared {
            c.training.seed = super::streams::stream_seed(seed, Purpose::BcTraining);
        }
        c
    }

    pub(super) fn quick(&mut self) {
        self.demo_episodes = self.demo_episodes.min(24);
        self.source_eval_episodes = self.source_eval_episodes.min(4);
        self.training.max_epochs = self.training.max_epochs.min(20);
    }

    /// Checks the settings against the task; `table` names them in errors.
    pub(super) fn validate(&self, protocol: &Protocol, table: &str) -> Result<(), EvalError> {
        if protocol.common.controller != tasks::ControlMode::PdEeDeltaPose {
            return Err(protocol.bad(
                "controller",
                "the BC policies emit pd_ee_delta_pose commands".to_string(),
            ));
        }
        let entry = tasks::task_entry(&protocol.common.task)
            .map_err(|e| protocol.bad("task", e.to_string()))?;
        // The policy input (`eval::bc::input`: a cube, a goal) and its phase one-hot are
        // PickCube's; a task gets a phase rule when its input is written.
        if entry.phase_rule.is_none() {
            return Err(protocol.bad(
                "task",
                format!(
                    "{} has no phase rule (tasks' `TaskEntry::phase_rule`) and no BC input; \
                     the BC protocols run on PickCube-v1",
                    protocol.common.task
                ),
            ));
        }
        if !(self.demo_noise >= 0.0 && self.demo_noise <= 1.0) {
            return Err(protocol.bad(
                &format!("{table}.demo_noise"),
                format!("must be in [0, 1] (action units), got {}", self.demo_noise),
            ));
        }
        for (field, value) in [
            ("demo_episodes", self.demo_episodes),
            ("source_eval_episodes", self.source_eval_episodes),
        ] {
            if value == 0 {
                return Err(protocol.bad(&format!("{table}.{field}"), "must be at least 1"));
            }
        }
        self.training.check().map_err(|e| match e {
            models::ModelError::BadSetting { field, reason } => {
                protocol.bad(&format!("{table}.training.{field}"), reason)
            }
            other => protocol.bad(&format!("{table}.training"), other.to_string()),
        })
    }

    /// The phase rule the policy's input uses, if it has the scaffold.
    pub(super) fn rule(&self, protocol: &Protocol) -> Option<PhaseRule> {
        if !self.phase_scaffold {
            return None;
        }
        tasks::task_entry(&protocol.common.task)
            .ok()
            .and_then(|e| e.phase_rule)
    }
}

/// A policy trained on source demonstrations, with what its training saw and did.
#[derive(Debug)]
pub struct SourcePolicy {
    pub policy: Policy,
    pub controller: BcController,
    pub demo_episodes: usize,
    pub demos_kept: usize,
    pub demo_steps: usize,
    /// Share of demonstration steps on which the phase rule gives the solver's phase.
    pub phase_agreement: f64,
    /// The policy alone on the source deployment, over `source_eval_episodes`.
    pub source_success: f64,
    /// Every training epoch's losses (`policy/train_log.csv`).
    pub train_log: Vec<models::EpochLoss>,
}

/// Protocol seed `seed`'s policy ([`BcPolicyConfig::for_seed`]), trained once per process
/// and settings ([`bc::memoized`]), and once per run where the run shares its results
/// across processes ([`super::memo`]): demonstrations of the scripted solver on the source
/// deployment (episodes from the training seed's own stream), the successful ones kept.
pub fn source_policy(
    protocol: &Protocol,
    config: &BcPolicyConfig,
    seed: u64,
) -> Result<Arc<SourcePolicy>, EvalError> {
    let config = &config.for_seed(seed);
    // Every input of the training: the scene (task and robot), the environment's options,
    // the controller and the settings.
    let key = serde_json::to_string(&(
        &protocol.common.task,
        protocol.common.robot.map(tasks::RobotVariant::name),
        protocol.common.controller.name(),
        format!("{:?}", protocol.env_options()),
        config,
    ))
    .map_err(|e| EvalError::Bc(e.to_string()))?;
    let rule = config.rule(protocol);
    bc::memoized(&key, || {
        let stored = SOURCE_POLICIES.get_or_compute(&key, || {
            let scene = protocol.load_scene()?;
            let mut env = tasks::ShiftedEnv::with_source(
                &protocol.common.task,
                scene,
                protocol.env_options(),
                &crate::deploy::source_spec(),
            )?;
            let seed = config.training.seed;
            let collecting = span("BC: source demonstrations");
            let demos = bc::collect(
                &mut env,
                &crate::deploy::Scripted,
                &Correction::identity(),
                &episode_seeds(seed, Purpose::BcDemos, config.demo_episodes),
                config.demo_noise,
                super::streams::stream_seed(seed, Purpose::BcDemos),
            )?;
            drop(collecting);
            let data = demos.dataset(rule)?;
            let notes = format!(
                "{} source demonstrations ({} of {} episodes kept); inputs: eval::bc::input, \
                 phase scaffold {}",
                protocol.common.task, demos.kept, demos.episodes, config.phase_scaffold
            );
            let training = span("BC: training");
            let (policy, _, train_log) =
                Policy::train_logged(&data, &config.architecture, &config.training, &notes)?;
            drop(training);
            let _evaluating = span("BC: source evaluation");
            let controller = BcController::new(vec![policy.clone()], rule)?;
            let source_success = bc::success(
                &mut env,
                &controller,
                &episode_seeds(seed, Purpose::BcSourceEval, config.source_eval_episodes),
            )?;
            let phase_agreement = tasks::task_entry(&protocol.common.task)
                .ok()
                .and_then(|e| e.phase_rule)
                .map_or(f64::NAN, |r| demos.phase_agreement(r));
            Ok::<_, EvalError>(StoredPolicy {
                policy: policy.to_bytes()?,
                demo_episodes: demos.episodes,
                demos_kept: demos.kept,
                demo_steps: demos.steps.len(),
                phase_agreement,
                source_success,
                train_log,
            })
        })?;
        let policy = Policy::from_bytes(&stored.policy).map_err(EvalError::Bc)?;
        Ok(SourcePolicy {
            controller: BcController::new(vec![policy.clone()], rule)?,
            policy,
            demo_episodes: stored.demo_episodes,
            demos_kept: stored.demos_kept,
            demo_steps: stored.demo_steps,
            phase_agreement: stored.phase_agreement,
            source_success: stored.source_success,
            train_log: stored.train_log.clone(),
        })
    })
}

/// A source policy as the processes of a run share it ([`super::memo`]): the policy's
/// safetensors bytes ([`Policy::to_bytes`]) and what its training saw and did. The
/// controller is made from the bytes whether they were trained here or read, so a policy
/// read from another process is the one this process would have trained.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct StoredPolicy {
    policy: Vec<u8>,
    demo_episodes: usize,
    demos_kept: usize,
    demo_steps: usize,
    phase_agreement: f64,
    source_success: f64,
    train_log: Vec<models::EpochLoss>,
}

/// The source policies this process trained or read, by their settings.
static SOURCE_POLICIES: Memo<StoredPolicy> = Memo::new(
    "bc-source-policies",
    "BC source policy reused",
    "BC source policy read from another process",
);

/// What [`SOURCE_POLICIES`] did so far.
pub(super) fn counts() -> super::memo::ReuseCounts {
    SOURCE_POLICIES.counts()
}

/// Extras every seed of a BC protocol carries about its source policy: [`SOURCE_SUCCESS`]
/// and this.
pub const PHASE_AGREEMENT: &str = "bc_phase_agreement";
pub const DEMOS_KEPT: &str = "bc_demos_kept";
pub const DEMO_EPISODES: &str = "bc_demo_episodes";
pub const DEMO_STEPS: &str = "bc_demo_steps";
pub const PARAMETERS: &str = "bc_parameters";
pub const BEST_EPOCH: &str = "bc_best_epoch";
pub const VALIDATION_LOSS: &str = "bc_validation_loss";

pub(super) fn record_policy(result: &mut SeedResult, source: &SourcePolicy) {
    let meta = source.policy.meta();
    for (key, value) in [
        (SOURCE_SUCCESS, source.source_success),
        (PHASE_AGREEMENT, source.phase_agreement),
        (DEMOS_KEPT, source.demos_kept as f64),
        (DEMO_EPISODES, source.demo_episodes as f64),
        (DEMO_STEPS, source.demo_steps as f64),
        (PARAMETERS, meta.parameters as f64),
        (BEST_EPOCH, meta.report.best_epoch as f64),
        (VALIDATION_LOSS, meta.report.validation_loss),
    ] {
        result.extras.insert(key.into(), value);
    }
}

/// [`write_policy`] for the first seed's policy (the shared one, or the first evaluation
/// seed's: every seed's training is in its seed file's extras, and its weights are
/// recomputed from the seed alone), unless `dir/policy/` already holds one trained with the
/// same architecture and settings and its training log (a resumed run: the seeds' files
/// were read back, and retraining would give the same bytes). A folder written before the
/// training log existed gets the log alone, from a retraining whose policy is the saved
/// one; a retraining that differs rewrites the folder.
pub(super) fn write_policy_for(
    dir: &Path,
    protocol: &Protocol,
    config: &BcPolicyConfig,
) -> Result<(), EvalError> {
    let first = protocol.common.first_seed;
    let trained = config.for_seed(first);
    let folder = dir.join("policy");
    let saved = Policy::load(&folder.join("policy.safetensors"))
        .ok()
        .filter(|saved| {
            folder.join("policy.json").is_file()
                && saved.meta().architecture == trained.architecture
                && saved.meta().training == trained.training
                && saved.meta().notes.starts_with(&protocol.common.task)
        });
    let Some(saved) = saved else {
        return write_policy(dir, source_policy(protocol, config, first)?.as_ref());
    };
    if folder.join(TRAIN_LOG).is_file() {
        return Ok(());
    }
    let source = source_policy(protocol, config, first)?;
    if saved.meta() == source.policy.meta() {
        write_train_log(&folder, &source.train_log)
    } else {
        write_policy(dir, source.as_ref())
    }
}

/// BC training's per-epoch losses, in the policy folder.
pub const TRAIN_LOG: &str = "train_log.csv";

/// `train_log.csv`: `epoch,train_loss,validation_loss` ([`models::EpochLoss`]), a row per
/// epoch run; the kept weights are the best validation epoch's (`policy.json`'s
/// `report.best_epoch`).
fn write_train_log(folder: &Path, log: &[models::EpochLoss]) -> Result<(), EvalError> {
    use crate::csv::float;
    let mut table = crate::csv::Table::new(["epoch", "train_loss", "validation_loss"]);
    for e in log {
        table.push(vec![
            e.epoch.to_string(),
            float(e.train_loss),
            float(e.validation_loss),
        ]);
    }
    crate::results::write_atomic(&folder.join(TRAIN_LOG), table.to_text().as_bytes())
}

/// Writes the policy (`policy.safetensors`), what it says of itself and its data
/// (`policy.json`: sizes, normalization, training settings and report, the dataset's hash,
/// the demonstrations' counts) and its training's losses ([`TRAIN_LOG`]) into `dir/policy/`.
pub(super) fn write_policy(dir: &Path, source: &SourcePolicy) -> Result<(), EvalError> {
    let folder = dir.join("policy");
    std::fs::create_dir_all(&folder).map_err(EvalError::io(&folder))?;
    source.policy.save(&folder.join("policy.safetensors"))?;
    let json = serde_json::json!({
        "meta": source.policy.meta(),
        "demonstrations": {
            "episodes": source.demo_episodes,
            "kept": source.demos_kept,
            "steps": source.demo_steps,
            "phase_rule_agreement": source.phase_agreement,
        },
        "source_success": source.source_success,
    });
    let path = folder.join("policy.json");
    let text = serde_json::to_string_pretty(&json).map_err(EvalError::encode(&path, "policy"))?;
    crate::results::write_atomic(&path, format!("{text}\n").as_bytes())?;
    write_train_log(&folder, &source.train_log)
}

/// One seed's fits, perceiving through `perceive`, with the source policy `config` describes
/// in every closed loop (the BC kinds' shared start).
pub(super) fn fitted_with(
    protocol: &Protocol,
    seed: u64,
    config: &BcPolicyConfig,
    perceive: Perceive,
) -> Result<(Fitted, Arc<SourcePolicy>), EvalError> {
    let source = source_policy(protocol, config, seed)?;
    let mut fitted = Fitted::sensing(protocol, seed, perceive)?;
    fitted.controller = Arc::new(source.controller.clone());
    Ok((fitted, source))
}

/// One policy's description, from the config and the summary's extras.
pub(super) fn policy_text(
    summary: &Summary,
    config: &BcPolicyConfig,
    protocol: &Protocol,
) -> String {
    let x = |k: &str| summary.extras_mean.get(k).copied().unwrap_or(f64::NAN);
    let a = &config.architecture;
    let training = if config.shared {
        format!(
            "One policy for every seed (`shared = true`, training seed {}): the intervals leave out the training's variance. ",
            config.training.seed
        )
    } else {
        "Each seed trains its own policy (its own training seed, demonstrations and source evaluation, from the seed's stream), so the intervals over seeds include the training's variance; the numbers below are means over seeds. ".to_string()
    };
    training
        + &format!(
            "Policy: MLP, hidden {:?}{}, {} parameters; input `eval::bc::input` ({} numbers{}); \
         trained on {} of {} scripted source episodes ({} steps), Adam lr {}, batch {}, best \
         epoch {} of at most {} (validation loss {:.4}, standardized). Source success \
         (the policy alone, {} episodes): **{:.2}**. Phase rule agreement with the FSM on the \
         demonstrations: {:.2}. Policy file: `results/{}/main/policy/` (the first seed's).\n\n",
            a.hidden,
            if a.layer_norm { " with layer norm" } else { "" },
            x(PARAMETERS),
            bc::FEATURES
                + if config.phase_scaffold {
                    bc::PHASES.len()
                } else {
                    0
                },
            if config.phase_scaffold {
                ", phase scaffold"
            } else {
                ", no phase"
            },
            x(DEMOS_KEPT),
            x(DEMO_EPISODES),
            x(DEMO_STEPS),
            config.training.learning_rate,
            config.training.batch_size,
            x(BEST_EPOCH),
            config.training.max_epochs,
            x(VALIDATION_LOSS),
            config.source_eval_episodes,
            x(SOURCE_SUCCESS),
            x(PHASE_AGREEMENT),
            protocol.id(),
        )
}
