//! Scoring a correction in closed loop, each distinct closed loop once per process
//! ([`super::memo`]).
//!
//! A scoring is a pure function of its inputs: the deployment (task, environment options,
//! masked ShiftSpec, on the task's scene), the perception's settings, the controller, the
//! correction (every float to the bit) and the episode seeds; every episode starts from an
//! exact reset. So a scoring whose inputs equal an earlier one's — few-shot when it recovers
//! the true mask, a gate that flags the true factors, an arm equal to compose on a mix, a
//! single's own inverse that a sweep cell shares with the cell beside it — reuses that one's
//! success, perception record and divergences instead of running the episodes again. The
//! results are the same bytes either way; only the time differs.
//!
//! A perception or controller without a key ([`Perception::key`], [`MakeController::key`],
//! e.g. a learned policy) is never reused.

use std::sync::Arc;

use csa_core::Correction;
use tasks::ShiftedEnv;

use super::memo::Memo;
use crate::EvalError;
use crate::deploy::{MakeController, run_episode_by};
use crate::perception::{Perception, PerceptionStats};
use crate::summary::EpisodeRecord;

/// One scoring's outcome: its success rate, every episode's record, what the perception
/// measured, and the reasons of the episodes that diverged (failures).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub(super) struct Scored {
    pub(super) success: f64,
    pub(super) episodes: Vec<EpisodeRecord>,
    pub(super) stats: PerceptionStats,
    pub(super) diverged: Vec<String>,
}

/// Every scoring this process ran with a perception and controller that have keys.
static SCORED: Memo<Scored> = Memo::new(
    "closed-loops",
    "closed loops reused (the same inputs scored before)",
    "closed loops read from another process",
);

/// What [`SCORED`] did so far.
pub(super) fn counts() -> super::memo::ReuseCounts {
    SCORED.counts()
}

/// Scores `correction` on `env` (the deployment `deployment` describes, see
/// [`deployment_key`]) over `episodes`, or reuses an identical earlier scoring.
pub(super) fn score(
    deployment: &str,
    env: &mut ShiftedEnv,
    perception: &mut dyn Perception,
    controller: &dyn MakeController,
    correction: &Correction,
    episodes: &[u64],
) -> Result<Arc<Scored>, EvalError> {
    let key = match (perception.key(), controller.key()) {
        (Some(p), Some(c)) => Some(format!(
            "{deployment}\n{p}\n{c}\n{correction:?}\n{episodes:?}"
        )),
        _ => None,
    };
    let mut run = || -> Result<Scored, EvalError> {
        let mut diverged = Vec::new();
        let records = run_episodes(
            env,
            perception,
            controller,
            correction,
            episodes,
            &mut diverged,
        )?;
        let wins = records.iter().filter(|e| e.success).count();
        Ok(Scored {
            success: wins as f64 / episodes.len() as f64,
            episodes: records,
            stats: perception.take_stats(),
            diverged,
        })
    };
    match key {
        Some(key) => SCORED.get_or_compute(&key, run),
        None => Ok(Arc::new(run()?)),
    }
}

/// What decides a deployment: the task, the environment options and the masked ShiftSpec
/// it is built from (on the task's own scene).
pub(super) fn deployment_key(
    task: &str,
    options: &tasks::EnvOptions,
    spec: &csa_core::ResolvedSpec,
) -> String {
    format!("{task}\n{options:?}\n{spec:?}")
}

/// Every episode of `correction` on a deployment over the seed's episodes, in order;
/// diverged episodes are failures and their reasons are kept.
fn run_episodes(
    env: &mut ShiftedEnv,
    perception: &mut dyn Perception,
    controller: &dyn MakeController,
    correction: &Correction,
    seeds: &[u64],
    diverged: &mut Vec<String>,
) -> Result<Vec<EpisodeRecord>, EvalError> {
    let mut records = Vec::with_capacity(seeds.len());
    for &s in seeds {
        let episode = run_episode_by(env, perception, controller, correction, s)?;
        if let Some(reason) = episode.diverged {
            diverged.push(format!("episode {s}: {reason}"));
        }
        records.push(EpisodeRecord {
            start: s,
            success: episode.success,
            steps: episode.steps,
        });
    }
    Ok(records)
}
