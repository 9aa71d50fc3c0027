//! The commutator stress's recordings: a source episode's true states ([`record_source`]),
//! and the commands a correction sends along them, nothing stepped
//! ([`open_loop_commands`]). A closed-loop episode kept step by step is
//! [`super::plant::record_episode`].

use csa_core::{Correction, CsaError, ObsCorrection};
use mujoco::Snapshot;
use tasks::{ShiftedEnv, TaskError, TaskState};

use super::plant::{SourceLead, SpaceChart, act_led};
use super::space::CommandSpace;

/// One step of a recorded source episode: the true state before it, and the simulation
/// there, which a simulator lead restores ([`open_loop_commands`]).
#[derive(Debug, Clone)]
pub struct SourceStep {
    pub state: TaskState,
    pub sim: Snapshot,
    pub elapsed_steps: usize,
}

/// One source solver episode from `seed` (`tasks::run_episode_observed`, the one scripted
/// episode loop), step by step: the state before each of its steps.
pub fn record_source(env: &mut tasks::Env, seed: u64) -> Result<Vec<SourceStep>, TaskError> {
    let mut solver = env.solver();
    let budget = env.entry().solver_budget;
    let mut steps = Vec::new();
    tasks::run_episode_observed(env, solver.as_mut(), seed, budget, &mut |event| {
        steps.push(SourceStep {
            state: event.env.state(),
            sim: Snapshot::capture(event.env.sim().data()),
            elapsed_steps: event.env.elapsed_steps(),
        });
        Ok(())
    })?;
    // The last observation is the state after the last step, which no step starts from.
    steps.pop();
    Ok(steps)
}

/// The commands `correction` sends along `recorded` steps, seen through `env`'s
/// perception (its observation shift, then the correction's), with a fresh solver in the
/// loop and nothing stepped on the deployment ([`csa_core::ordered::open_loop_commands`]).
/// A simulator lead restores a source simulator at each recorded step, as in closed loop.
pub fn open_loop_commands(
    env: &ShiftedEnv,
    recorded: &[SourceStep],
    correction: &Correction,
) -> Result<Vec<Vec<f64>>, CsaError> {
    let mut solver = env.env().solver();
    let space = CommandSpace::of(env.env().control_mode(), correction.coords);
    let mut controller = |seen: &TaskState, led: &[f64]| act_led(solver.as_mut(), space, seen, led);
    let mut perceive = |t: usize, obs: &ObsCorrection| -> Result<(Vec<f64>, TaskState), CsaError> {
        let seen = env.perceive_state(recorded[t].state.clone(), obs);
        Ok((space.flatten(&seen), seen))
    };
    let mut source_lead = SourceLead::default();
    let mut lead = |t: usize, seen: &TaskState, in_flight: &[Vec<f64>]| {
        let step = &recorded[t];
        let led = source_lead
            .lead(env, &step.sim, step.elapsed_steps, seen, in_flight)
            .map_err(|e| CsaError::probe("simulator lead", e))?;
        Ok(Some((space.flatten(&led), led)))
    };
    csa_core::ordered::open_loop_commands(
        recorded.len(),
        &mut perceive,
        &mut lead,
        &mut controller,
        correction,
        &SpaceChart {
            space,
            controller: env.env().controller(),
        },
    )
}
