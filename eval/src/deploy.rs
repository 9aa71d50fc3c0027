//! The simulator side of CSA for the state protocols: exact-reset probes over a task's
//! deployments ([`TaskProbes`], a `csa_core::ProbeSource`) and closed-loop episodes of the
//! scripted solver with a correction deployed ([`run_episode`]).

use std::collections::BTreeMap;

use csa_core::ident::dynamics::TransitionPair;
use csa_core::mask::Mask;
use csa_core::probe::{ObsPair, ProbeSource};
use csa_core::{Correction, ResolvedSpec};
use mujoco::Snapshot;
use rand::{Rng, RngCore};
use tasks::{ControlMode, EnvOptions, ShiftedEnv, TaskError, TaskState};

/// Length of the arm part of a `pd_ee_delta_pose` command that the policy factor remaps:
/// the TCP translation (the rotation and gripper entries pass through).
pub const ARM_DIM: usize = 3;

/// The flat task state `z` the fits work on (the paper's): TCP position, gripper opening,
/// then each object's centre, in the task's object order.
///
/// Joint velocities are left out, as in the paper. We tried adding them: the one-step model
/// then fits the servo's lag better, but the closed-loop correction still did not restore the
/// slowed arm (see docs/CSA_RESIDUAL.md).
pub fn flatten(state: &TaskState) -> Vec<f64> {
    let mut z = Vec::with_capacity(4 + 3 * state.objects.len() + state.arm_qvel.len());
    z.extend_from_slice(&state.tcp_pos);
    z.push(state.gripper_opening());
    for o in &state.objects {
        z.extend_from_slice(&o.pos);
    }
    z
}

/// Writes a (predicted) flat state back into a task state, keeping everything `z` does not
/// cover (orientations, joints) from `state`.
pub fn unflatten(state: &TaskState, z: &[f64]) -> TaskState {
    let mut out = state.clone();
    out.tcp_pos.copy_from_slice(&z[..3]);
    out.fingers = [0.5 * z[3], 0.5 * z[3]];
    for (i, o) in out.objects.iter_mut().enumerate() {
        o.pos.copy_from_slice(&z[4 + 3 * i..7 + 3 * i]);
    }
    out
}

/// The source deployment: no factor active.
pub fn source_spec() -> ResolvedSpec {
    ResolvedSpec {
        observation: None,
        policy: None,
        dynamics: None,
    }
}

/// One stored probe state: a snapshot along a source solver trajectory, with what the
/// solver did there.
#[derive(Debug, Clone)]
struct ProbeState {
    snapshot: Snapshot,
    elapsed_steps: usize,
    solver_action: Vec<f64>,
}

/// Exact-reset probes of one task under one seed's resolved ShiftSpec: the source and one
/// deployment per mask, built on demand, all restored to the same stored states.
#[derive(Debug)]
pub struct TaskProbes {
    task: String,
    options: EnvOptions,
    spec: ResolvedSpec,
    source: ShiftedEnv,
    deployments: BTreeMap<String, ShiftedEnv>,
    states: Vec<ProbeState>,
    state_dim: usize,
    /// Standard deviation of the noise added to each entry of the solver's command.
    noise: f64,
}

impl TaskProbes {
    /// Runs the source solver for the given episodes and keeps every `every`-th state.
    pub fn collect(
        task: &str,
        options: EnvOptions,
        spec: &ResolvedSpec,
        episode_seeds: &[u64],
        every: usize,
        noise: f64,
    ) -> Result<TaskProbes, TaskError> {
        let mut source = ShiftedEnv::make(task, options.clone(), &source_spec())?;
        let mut states = Vec::new();
        let mut state_dim = 0;
        for &seed in episode_seeds {
            let mut solver = source.env().solver();
            let mut state = source.reset(seed)?;
            state_dim = flatten(&state).len();
            for step in 0..source.env().entry().solver_budget {
                let action = solver.act(&state);
                if step % every.max(1) == 0 {
                    let snapshot = Snapshot::capture(source.env().sim().data());
                    states.push(ProbeState {
                        snapshot,
                        elapsed_steps: step,
                        solver_action: action.clone(),
                    });
                }
                let (outcome, _) = source.step(&action)?;
                state = source.true_state();
                if outcome.terminated {
                    break;
                }
            }
        }
        Ok(TaskProbes {
            task: task.to_string(),
            options,
            spec: spec.clone(),
            source,
            deployments: BTreeMap::new(),
            states,
            state_dim,
            noise,
        })
    }

    fn deployment(&mut self, mask: Mask) -> Result<&mut ShiftedEnv, TaskError> {
        let key = mask.to_string();
        if !self.deployments.contains_key(&key) {
            let mut env =
                ShiftedEnv::make(&self.task, self.options.clone(), &self.spec.masked(mask))?;
            // Restoring needs an episode in progress; any seed starts one.
            env.reset(0)?;
            self.deployments.insert(key.clone(), env);
        }
        Ok(self.deployments.get_mut(&key).expect("inserted above"))
    }

    fn restore_both(&mut self, state: usize, mask: Mask) -> Result<(), TaskError> {
        let (snapshot, elapsed) = (
            self.states[state].snapshot.clone(),
            self.states[state].elapsed_steps,
        );
        self.source.restore(&snapshot, elapsed)?;
        self.deployment(mask)?.restore(&snapshot, elapsed)
    }
}

impl ProbeSource for TaskProbes {
    type Error = TaskError;

    fn n_states(&self) -> usize {
        self.states.len()
    }

    fn state_dim(&self) -> usize {
        self.state_dim
    }

    fn action_dim(&self) -> usize {
        ControlMode::PdEeDeltaPose.action_dim()
    }

    fn arm_dim(&self) -> usize {
        ARM_DIM
    }

    fn probe_action(&mut self, state: usize, rng: &mut dyn RngCore) -> Vec<f64> {
        let mut action = self.states[state].solver_action.clone();
        // Every entry is excited, rotation and gripper included: an entry the probes never
        // vary is collinear with the model's constant term, and the action solve would then
        // move it freely.
        for a in action.iter_mut() {
            // Uniform noise with the configured standard deviation (half-width σ√3).
            let half = self.noise * 3f64.sqrt();
            *a = (*a + rng.random_range(-half..=half)).clamp(-1.0, 1.0);
        }
        action
    }

    fn observe_pair(&mut self, state: usize, mask: Mask) -> Result<ObsPair, TaskError> {
        self.restore_both(state, mask)?;
        let source = self.source.object_pixels(&self.source.true_state());
        let deployed = self.deployment(mask)?;
        let shifted = deployed.object_pixels(&deployed.true_state());
        Ok(ObsPair::Pixels { source, shifted })
    }

    fn execute_sequence(
        &mut self,
        state: usize,
        commands: &[Vec<f64>],
        mask: Mask,
    ) -> Result<Vec<Vec<f64>>, TaskError> {
        self.restore_both(state, mask)?;
        let deployed = self.deployment(mask)?;
        commands
            .iter()
            .map(|c| deployed.step(c).map(|(_, executed)| executed))
            .collect()
    }

    fn step_pair(
        &mut self,
        state: usize,
        action: &[f64],
        mask: Mask,
    ) -> Result<TransitionPair, TaskError> {
        self.restore_both(state, mask)?;
        let z = flatten(&self.source.true_state());
        self.source.step(action)?;
        let z_next_source = flatten(&self.source.true_state());
        let deployed = self.deployment(mask)?;
        deployed.step(action)?;
        let z_next_shifted = flatten(&deployed.true_state());
        Ok(TransitionPair {
            state,
            z,
            action: action.to_vec(),
            z_next_source,
            z_next_shifted,
        })
    }
}

/// How one closed-loop episode ended.
#[derive(Debug, Clone, PartialEq)]
pub struct Episode {
    pub success: bool,
    pub steps: usize,
    /// Why the physics failed, if it did (the episode counts as a failure).
    pub diverged: Option<String>,
    /// Mean norm of the dynamics action correction.
    pub mean_action_correction: f64,
}

/// Runs the task's scripted solver on `env` from `seed` with `correction` deployed: each
/// step the solver sees the corrected perception (led through any delay), its command is
/// corrected, and the deployment executes it.
pub fn run_episode(
    env: &mut ShiftedEnv,
    correction: &Correction,
    seed: u64,
) -> Result<Episode, TaskError> {
    let mut solver = env.env().solver();
    // The solver's documented budget (the task file states it), not ManiSkill's 50 steps.
    let budget = env.env().entry().solver_budget;
    env.reset(seed)?;
    let mut episode = correction.start_episode();
    let mut total = 0.0;
    for step in 0..budget {
        let perceived = env.perceive(correction.obs.pixel_offset);
        let z = flatten(&perceived);
        let led = correction.lead_state(&episode, &z);
        let acting_on = if led == z {
            perceived
        } else {
            unflatten(&perceived, &led)
        };
        let command = solver.act(&acting_on);
        let mut corrected = correction.step(&mut episode, &z, &command);
        // The dynamics correction acts on the TCP translation only, like the policy factor:
        // rotation and gripper entries have no effect on `z`, so the action solve would move
        // them without evidence.
        for (c, d) in corrected
            .command
            .iter_mut()
            .zip(&mut corrected.action_correction)
            .skip(ARM_DIM)
        {
            *c -= *d;
            *d = 0.0;
        }
        total += corrected
            .action_correction
            .iter()
            .map(|x| x * x)
            .sum::<f64>()
            .sqrt();
        let outcome = match env.step(&corrected.command) {
            Ok((outcome, _)) => outcome,
            Err(TaskError::Mujoco(err)) => {
                return Ok(Episode {
                    success: false,
                    steps: step + 1,
                    diverged: Some(err.to_string()),
                    mean_action_correction: total / (step + 1) as f64,
                });
            }
            Err(err) => return Err(err),
        };
        if outcome.terminated {
            return Ok(Episode {
                success: outcome.evaluation.success,
                steps: step + 1,
                diverged: None,
                mean_action_correction: total / (step + 1) as f64,
            });
        }
    }
    Ok(Episode {
        success: false,
        steps: budget,
        diverged: None,
        mean_action_correction: total / budget.max(1) as f64,
    })
}
