//! The commutator stress's recordings: a source episode's true states ([`record_source`]),
//! and the commands a correction sends along them, nothing stepped
//! ([`open_loop_commands`]). A closed-loop episode kept step by step is
//! [`super::plant::record_episode`].

use csa_core::{Correction, CsaError, ObsCorrection};
use tasks::{ShiftedEnv, TaskError, TaskState};

use super::plant::{SpaceChart, act_led};
use super::space::CommandSpace;

/// The true states of one source solver episode from `seed` (`tasks::run_episode_observed`,
/// the one scripted episode loop): the state before each of its steps.
pub fn record_source(env: &mut tasks::Env, seed: u64) -> Result<Vec<TaskState>, TaskError> {
    let mut solver = env.solver();
    let budget = env.entry().solver_budget;
    let mut states = Vec::new();
    tasks::run_episode_observed(env, solver.as_mut(), seed, budget, &mut |event| {
        states.push(event.env.state());
        Ok(())
    })?;
    // The last observation is the state after the last step, which no step starts from.
    states.pop();
    Ok(states)
}

/// The commands `correction` sends along `recorded` states, seen through `env`'s
/// perception (its observation shift, then the correction's), with a fresh solver in the
/// loop and nothing stepped ([`csa_core::ordered::open_loop_commands`]).
pub fn open_loop_commands(
    env: &ShiftedEnv,
    recorded: &[TaskState],
    correction: &Correction,
) -> Result<Vec<Vec<f64>>, CsaError> {
    let mut solver = env.env().solver();
    let space = CommandSpace::of(env.env().control_mode(), correction.coords);
    let mut controller = |seen: &TaskState, led: &[f64]| act_led(solver.as_mut(), space, seen, led);
    let mut perceive = |t: usize, obs: &ObsCorrection| -> Result<(Vec<f64>, TaskState), CsaError> {
        let seen = env.perceive_state(recorded[t].clone(), obs);
        Ok((space.flatten(&seen), seen))
    };
    csa_core::ordered::open_loop_commands(
        recorded.len(),
        &mut perceive,
        &mut controller,
        correction,
        &SpaceChart {
            space,
            controller: env.env().controller(),
        },
    )
}
