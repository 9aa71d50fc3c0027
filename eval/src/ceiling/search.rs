//! The true bounded ceiling: the best bounded action *sequence* for the exact shifted
//! dynamics, found by search on the exact-reset simulator itself.
//!
//! [`super::exact_inverse`] undoes one step of a drive shift and is clipped to the bound, so it
//! is the ceiling of a one-step correction. A sequence of bounded actions could do better: it
//! can start early, or carry speed from one step into the next. This module searches for the
//! best sequence by receding horizon. At each control step it:
//!
//! 1. rolls the *source* deployment forward `horizon` steps from the current state, with a
//!    fork of the controller ([`tasks::solver::Solver::fork`]). That gives the trajectory the
//!    controller intends, the poses the TCP should reach;
//! 2. searches the bounded TCP deltas of the next `horizon` steps of the *shifted* deployment.
//!    The search restores the state exactly before each candidate, and the cost is the summed
//!    squared distance of the shifted states from the intended ones ([`Tracked`]): of the TCP
//!    pose in units of the bound, or of the drive's state, the joint positions and velocities;
//! 3. sends the first action of the best sequence found, and plans again at the next step.
//!
//! The search is the cross-entropy method. It starts from the best of three sequences:
//! - the one-step ceiling's own chain (the clipped exact inverse at each rolled state);
//! - the previous step's plan, shifted by one;
//! - the nominal actions.
//!
//! It keeps every sequence it evaluated, so the sequence it sends never tracks worse, on its
//! own horizon, than the one-step ceiling's. The gripper entry is the controller's own.
//!
//! The search knows the shift exactly and uses the simulator as its model, so it is never
//! an arm. It measures what any bounded correction that keeps the controller in the loop
//! could do, so "ours against what is possible" is a measured number.

use nalgebra::{Quaternion, UnitQuaternion};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tasks::controller::{EE_POS_LIMIT, EE_ROT_LIMIT};
use tasks::kinematics::ARM_DOF;
use tasks::sim::CONTROL_DT;
use tasks::solver::Solver;
use tasks::{ControlMode, ShiftedEnv, TaskError, TaskState};

use super::exact_inverse;

/// The arm part of a `pd_ee_delta_pose` action: translation then rotation, in units of the
/// bound.
const ARM: usize = 6;

/// One arm command of a sequence.
type Step = [f64; ARM];

/// What the search makes the shifted deployment track of the intended trajectory.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Tracked {
    /// The TCP pose: `(|Δp| / EE_POS_LIMIT)² + (|Δθ| / EE_ROT_LIMIT)²` per step.
    Tcp,
    /// The TCP pose and its velocity times the control step, both in units of the bound:
    /// the pose's cost plus `(|Δv|·dt / EE_POS_LIMIT)² + (|Δω|·dt / EE_ROT_LIMIT)²`. What the
    /// commands move, with the speed it carries into the next step.
    TcpMotion,
    /// The drive's state, the one the dynamics operator's drive coordinates read: the arm's
    /// joint positions and its joint velocities times the control step, `Σ (Δq)² +
    /// (Δq̇·dt)²` in rad² per step. Unlike the pose it carries the speed into the next step.
    Drive,
}

/// How hard the search looks. Larger is slower and never worse on the planning cost.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SearchSettings {
    /// What the cost tracks.
    pub tracked: Tracked,
    /// Control steps planned ahead. At 1 the search is the best bounded *one-step* action.
    pub horizon: usize,
    /// Sequences drawn per iteration of the cross-entropy method.
    pub samples: usize,
    /// Iterations of the cross-entropy method.
    pub iterations: usize,
    /// The best sequences an iteration refits its distribution on.
    pub elites: usize,
    /// The first iteration's spread of each entry, in units of the bound.
    pub spread: f64,
}

impl Default for SearchSettings {
    fn default() -> Self {
        SearchSettings {
            tracked: Tracked::Tcp,
            horizon: 5,
            samples: 24,
            iterations: 3,
            elites: 4,
            spread: 0.25,
        }
    }
}

/// Errors of the bounded search that name what to change.
#[derive(Debug, thiserror::Error)]
pub enum SearchError {
    #[error("the bounded search plans TCP deltas; controller {0:?} is not pd_ee_delta_pose")]
    ControlMode(ControlMode),
    #[error(
        "the bounded search needs horizon, samples, iterations and elites of at least 1 (elites at most samples); got {0:?}"
    )]
    Settings(SearchSettings),
    #[error("the bounded search rolls the controller forward, and this solver cannot be forked")]
    NoFork,
    #[error(transparent)]
    Task(#[from] TaskError),
}

/// What one planning step chose.
#[derive(Debug, Clone, PartialEq)]
pub struct Planned {
    /// The action to send, bounded, with the controller's gripper entry.
    pub action: Vec<f64>,
    /// Its sequence's planning cost.
    pub cost: f64,
    /// The planning cost of the one-step ceiling's chain on the same horizon.
    pub one_step_cost: f64,
}

/// The receding-horizon search of one episode. It holds the source deployment it rolls the
/// controller on, and its own random stream.
#[derive(Debug)]
pub struct BoundedSearch {
    source: ShiftedEnv,
    settings: SearchSettings,
    gain: f64,
    damping: f64,
    rng: ChaCha8Rng,
    previous: Vec<Step>,
}

impl BoundedSearch {
    /// A search against the setpoint gain `gain` and damping factor `damping` (what the one-step
    /// chain inverts), rolling the controller on `source`, drawing from `seed`.
    pub fn new(
        source: ShiftedEnv,
        gain: f64,
        damping: f64,
        settings: SearchSettings,
        seed: u64,
    ) -> Result<Self, SearchError> {
        let s = settings;
        if s.horizon == 0
            || s.samples == 0
            || s.iterations == 0
            || s.elites == 0
            || s.elites > s.samples
            || !(s.spread.is_finite() && s.spread >= 0.0)
        {
            return Err(SearchError::Settings(settings));
        }
        let mode = source.env().control_mode();
        if mode != ControlMode::PdEeDeltaPose {
            return Err(SearchError::ControlMode(mode));
        }
        Ok(BoundedSearch {
            source,
            settings,
            gain,
            damping,
            rng: ChaCha8Rng::seed_from_u64(seed),
            previous: Vec::new(),
        })
    }

    /// Forgets the previous plan (a new episode). The source's scene follows `episode`, for a
    /// task whose scene changes per episode.
    pub fn reset(&mut self, episode: u64) -> Result<(), SearchError> {
        self.previous.clear();
        self.source.env_mut().configure(episode)?;
        Ok(())
    }

    /// The action to send `shifted` at `state`, its current state. `solver` is the
    /// controller before it acts on `state`. `shifted` is left at `state`.
    pub fn plan(
        &mut self,
        shifted: &mut ShiftedEnv,
        solver: &dyn Solver,
        state: &TaskState,
    ) -> Result<Planned, SearchError> {
        let start = shifted.capture();
        // What the controller intends: the source rolled forward with a fork of it.
        self.source.restore(&start.sim, start.elapsed_steps)?;
        let mut fork = solver.fork().ok_or(SearchError::NoFork)?;
        let (mut nominal, mut intended) = (Vec::new(), Vec::new());
        let mut seen = state.clone();
        for _ in 0..self.settings.horizon {
            let action = fork.act(&seen);
            let (outcome, _) = self.source.step(&action)?;
            seen = self.source.true_state();
            nominal.push(action);
            intended.push(Target::of(&seen, self.settings.tracked));
            if outcome.terminated {
                break;
            }
        }
        let horizon = nominal.len();
        let gripper: Vec<f64> = nominal.iter().map(|a| a[ARM]).collect();
        let mut rollout = Rollout {
            shifted,
            start: &start,
            intended: &intended,
            gripper: &gripper,
        };

        // The one-step ceiling's chain: the exact inverse of each nominal action at the
        // state the chain itself reaches.
        rollout.shifted.restore_deployment(&start)?;
        let mut chain = Vec::with_capacity(horizon);
        let mut one_step_cost = 0.0;
        for (h, a) in nominal.iter().enumerate() {
            let at = rollout.shifted.true_state();
            let exact = exact_inverse(rollout.shifted, &at, a, self.gain, self.damping)?;
            let step = bounded(&exact.action);
            let (outcome, _) = rollout.shifted.step(&with_gripper(&step, gripper[h]))?;
            one_step_cost += intended[h].cost(&rollout.shifted.true_state());
            chain.push(step);
            if outcome.terminated {
                break;
            }
        }
        chain.resize(horizon, *chain.last().unwrap_or(&[0.0; ARM]));

        let mut best = (one_step_cost, chain.clone());
        if !self.previous.is_empty() {
            let mut shifted_plan: Vec<Step> = self.previous.iter().skip(1).copied().collect();
            shifted_plan.truncate(horizon);
            while shifted_plan.len() < horizon {
                shifted_plan.push(chain[shifted_plan.len()]);
            }
            let cost = rollout.cost(&shifted_plan)?;
            consider(cost, &shifted_plan, &mut best);
        }
        let plain: Vec<Step> = nominal.iter().map(|a| bounded(a)).collect();
        let cost = rollout.cost(&plain)?;
        consider(cost, &plain, &mut best);

        // The cross-entropy method around the best of the three.
        let s = self.settings;
        let mut mean = best.1.clone();
        let mut spread = vec![[s.spread; ARM]; horizon];
        for _ in 0..s.iterations {
            let mut drawn: Vec<(f64, Vec<Step>)> = Vec::with_capacity(s.samples);
            for _ in 0..s.samples {
                let seq: Vec<Step> = (0..horizon)
                    .map(|h| {
                        let mut step = [0.0; ARM];
                        for (i, x) in step.iter_mut().enumerate() {
                            *x = mean[h][i] + spread[h][i] * standard_normal(&mut self.rng);
                        }
                        bounded(&step)
                    })
                    .collect();
                let cost = rollout.cost(&seq)?;
                consider(cost, &seq, &mut best);
                drawn.push((cost, seq));
            }
            drawn.sort_by(|a, b| a.0.total_cmp(&b.0));
            let elites = &drawn[..s.elites];
            for h in 0..horizon {
                for i in 0..ARM {
                    let values = elites.iter().map(|(_, seq)| seq[h][i]);
                    let m = values.clone().sum::<f64>() / s.elites as f64;
                    let v = values.map(|x| (x - m).powi(2)).sum::<f64>() / s.elites as f64;
                    mean[h][i] = m;
                    spread[h][i] = v.sqrt().max(0.01);
                }
            }
        }
        rollout.shifted.restore_deployment(&start)?;
        let (cost, sequence) = best;
        self.previous = sequence.clone();
        Ok(Planned {
            action: with_gripper(&sequence[0], gripper[0]),
            cost,
            one_step_cost,
        })
    }
}

/// Keeps `seq` if it beats `best`.
fn consider(cost: f64, seq: &[Step], best: &mut (f64, Vec<Step>)) {
    if cost < best.0 {
        *best = (cost, seq.to_vec());
    }
}

/// A candidate sequence's rollout on the shifted deployment, from the same start each time.
struct Rollout<'a> {
    shifted: &'a mut ShiftedEnv,
    start: &'a tasks::DeploymentSnapshot,
    intended: &'a [Target],
    gripper: &'a [f64],
}

impl Rollout<'_> {
    /// The planning cost of `seq`: its TCP poses against the intended ones, summed over the
    /// steps until the episode ends or the horizon does.
    fn cost(&mut self, seq: &[Step]) -> Result<f64, TaskError> {
        self.shifted.restore_deployment(self.start)?;
        let mut cost = 0.0;
        for (h, step) in seq.iter().enumerate() {
            let (outcome, _) = self.shifted.step(&with_gripper(step, self.gripper[h]))?;
            cost += self.intended[h].cost(&self.shifted.true_state());
            if outcome.terminated {
                break;
            }
        }
        Ok(cost)
    }
}

/// One step of the intended trajectory, as [`Tracked`] reads it.
#[derive(Debug, Clone, Copy)]
enum Target {
    Tcp {
        position: [f64; 3],
        rotation: UnitQuaternion<f64>,
        /// With [`Tracked::TcpMotion`], the TCP velocity.
        velocity: Option<[f64; 6]>,
    },
    Drive {
        qpos: [f64; ARM_DOF],
        qvel: [f64; ARM_DOF],
    },
}

impl Target {
    fn of(state: &TaskState, tracked: Tracked) -> Target {
        match tracked {
            Tracked::Tcp | Tracked::TcpMotion => {
                let [w, x, y, z] = state.tcp_quat;
                Target::Tcp {
                    position: state.tcp_pos,
                    rotation: UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)),
                    velocity: (tracked == Tracked::TcpMotion).then_some(state.tcp_vel),
                }
            }
            Tracked::Drive => Target::Drive {
                qpos: state.arm_qpos,
                qvel: state.arm_qvel,
            },
        }
    }

    /// `state`'s squared distance from this target (see [`Tracked`]).
    fn cost(&self, state: &TaskState) -> f64 {
        match (self, Target::of(state, self.tracked())) {
            (
                Target::Tcp {
                    position,
                    rotation,
                    velocity,
                },
                Target::Tcp {
                    position: p,
                    rotation: r,
                    velocity: v,
                },
            ) => {
                let d: f64 = (0..3).map(|i| (p[i] - position[i]).powi(2)).sum();
                let angle = rotation.angle_to(&r);
                let pose = d / EE_POS_LIMIT.powi(2) + (angle / EE_ROT_LIMIT).powi(2);
                let motion = match (velocity, v) {
                    (Some(want), Some(got)) => (0..6)
                        .map(|i| {
                            let limit = if i < 3 { EE_POS_LIMIT } else { EE_ROT_LIMIT };
                            (CONTROL_DT * (got[i] - want[i]) / limit).powi(2)
                        })
                        .sum(),
                    _ => 0.0,
                };
                pose + motion
            }
            (Target::Drive { qpos, qvel }, Target::Drive { qpos: q, qvel: v }) => (0..ARM_DOF)
                .map(|j| (q[j] - qpos[j]).powi(2) + (CONTROL_DT * (v[j] - qvel[j])).powi(2))
                .sum(),
            _ => unreachable!("a target and a state read the same way"),
        }
    }

    fn tracked(&self) -> Tracked {
        match self {
            Target::Tcp { velocity: None, .. } => Tracked::Tcp,
            Target::Tcp {
                velocity: Some(_), ..
            } => Tracked::TcpMotion,
            Target::Drive { .. } => Tracked::Drive,
        }
    }
}

/// The arm part of `action` as the controller executes it: each translation entry clamped
/// to [-1, 1], the rotation scaled into the unit ball ([`tasks::controller::ee_delta`]).
fn bounded(action: &[f64]) -> Step {
    let mut out = [0.0; ARM];
    for i in 0..3 {
        out[i] = action[i].clamp(-1.0, 1.0);
    }
    let norm = (3..6).map(|i| action[i].powi(2)).sum::<f64>().sqrt();
    let scale = if norm > 1.0 { 1.0 / norm } else { 1.0 };
    for i in 3..6 {
        out[i] = action[i] * scale;
    }
    out
}

fn with_gripper(step: &Step, gripper: f64) -> Vec<f64> {
    step.iter().copied().chain([gripper]).collect()
}

/// A standard normal draw (Box–Muller).
fn standard_normal(rng: &mut ChaCha8Rng) -> f64 {
    let u: f64 = 1.0 - rng.random::<f64>();
    let v: f64 = rng.random::<f64>();
    (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
}

/// One closed-loop episode under a ceiling.
#[derive(Debug, Clone, PartialEq)]
pub struct CeilingEpisode {
    pub success: bool,
    pub steps: usize,
    /// Steps whose exact inverse was past the bound.
    pub past_bound: usize,
    /// The search's planning cost summed over the episode, and the one-step chain's on the
    /// same horizons (both 0 without a search).
    pub cost: f64,
    pub one_step_cost: f64,
}

/// Episode `episode` of the controller on `shifted` (a setpoint gain `gain` and damping
/// `damping`), each command replaced by what `search` plans, or by the clipped exact
/// inverse without one. The controller sees the true state, as in a dynamics single.
pub fn ceiling_episode(
    shifted: &mut ShiftedEnv,
    mut search: Option<&mut BoundedSearch>,
    gain: f64,
    damping: f64,
    episode: u64,
) -> Result<CeilingEpisode, SearchError> {
    let mut state = shifted.reset(episode)?;
    if let Some(search) = search.as_deref_mut() {
        search.reset(episode)?;
    }
    let mut solver = shifted.env().solver();
    let mut out = CeilingEpisode {
        success: false,
        steps: 0,
        past_bound: 0,
        cost: 0.0,
        one_step_cost: 0.0,
    };
    for _ in 0..shifted.env().entry().solver_budget {
        let action = match search.as_deref_mut() {
            Some(search) => {
                let planned = search.plan(shifted, solver.as_ref(), &state)?;
                out.cost += planned.cost;
                out.one_step_cost += planned.one_step_cost;
                // The controller still acts, so that its phase moves on as it would.
                let nominal = solver.act(&state);
                let exact = exact_inverse(shifted, &state, &nominal, gain, damping)?;
                out.past_bound += usize::from(exact.bound_ratio > 1.0 + 1e-9);
                planned.action
            }
            None => {
                let nominal = solver.act(&state);
                let exact = exact_inverse(shifted, &state, &nominal, gain, damping)?;
                out.past_bound += usize::from(exact.bound_ratio > 1.0 + 1e-9);
                exact.action
            }
        };
        out.steps += 1;
        let (outcome, _) = shifted.step(&action)?;
        state = shifted.true_state();
        if outcome.terminated {
            out.success = outcome.evaluation.success;
            break;
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ceiling::tests::dynamics;
    use crate::deploy::source_spec;
    use csa_core::ResolvedSpec;
    use tasks::EnvOptions;

    fn env(spec: &ResolvedSpec, mode: ControlMode) -> ShiftedEnv {
        let options = EnvOptions {
            control_mode: mode,
            ..EnvOptions::default()
        };
        ShiftedEnv::make("StackCube-v1", options, spec).unwrap()
    }

    const QUICK: SearchSettings = SearchSettings {
        tracked: Tracked::Tcp,
        horizon: 3,
        samples: 8,
        iterations: 2,
        elites: 2,
        spread: 0.25,
    };

    /// Without a shift the shifted deployment is the source: the nominal actions meet the
    /// intended poses exactly, so the rolled reference, the restores and the cost agree with
    /// each other, and the search sends the nominal action.
    #[test]
    fn without_a_shift_the_intended_poses_are_met_exactly() {
        for tracked in [Tracked::Tcp, Tracked::TcpMotion, Tracked::Drive] {
            without_a_shift(tracked);
        }
    }

    fn without_a_shift(tracked: Tracked) {
        let mut shifted = env(&source_spec(), ControlMode::PdEeDeltaPose);
        let source = env(&source_spec(), ControlMode::PdEeDeltaPose);
        let settings = SearchSettings { tracked, ..QUICK };
        let mut search = BoundedSearch::new(source, 1.0, 1.0, settings, 7).unwrap();
        search.reset(3).unwrap();
        let mut state = shifted.reset(3).unwrap();
        let mut solver = shifted.env().solver();
        for _ in 0..12 {
            let planned = search.plan(&mut shifted, solver.as_ref(), &state).unwrap();
            // The exact inverse goes through the IK target and back, so it is the nominal
            // action only to about 1e-9 in cost (measured 1.1e-9 on the first step); the
            // nominal candidate meets the intended poses exactly, up to the rounding of the
            // angle between two equal rotations (measured 3.4e-31 in cost, 6e-17 rad).
            assert!(
                planned.one_step_cost < 1e-6,
                "{tracked:?} {}",
                planned.one_step_cost
            );
            assert!(planned.cost < 1e-20, "{tracked:?} {}", planned.cost);
            let nominal = solver.act(&state);
            assert_eq!(
                planned.action, nominal,
                "within the bound, the nominal action"
            );
            shifted.step(&planned.action).unwrap();
            state = shifted.true_state();
        }
    }

    /// Under a gain past the bound's reach, the sequence sent never tracks worse than the
    /// one-step chain on its horizon, it is within the bound, and planning leaves the
    /// deployment where it was.
    #[test]
    fn under_a_gain_the_search_is_no_worse_than_one_step_and_leaves_the_state_alone() {
        let mut shifted = env(&dynamics(0.9, 1.0), ControlMode::PdEeDeltaPose);
        let source = env(&source_spec(), ControlMode::PdEeDeltaPose);
        let mut search = BoundedSearch::new(source, 0.9, 1.0, QUICK, 7).unwrap();
        search.reset(2).unwrap();
        let mut state = shifted.reset(2).unwrap();
        let mut solver = shifted.env().solver();
        let (mut better, mut steps) = (0, 0);
        for _ in 0..15 {
            let before = shifted.capture();
            let planned = search.plan(&mut shifted, solver.as_ref(), &state).unwrap();
            assert_eq!(shifted.capture(), before, "planning moved the deployment");
            assert_eq!(shifted.true_state(), state);
            assert!(planned.cost <= planned.one_step_cost);
            better += usize::from(planned.cost < planned.one_step_cost);
            steps += 1;
            assert_eq!(&bounded(&planned.action)[..], &planned.action[..ARM]);
            solver.act(&state);
            shifted.step(&planned.action).unwrap();
            state = shifted.true_state();
        }
        eprintln!("the search beat the one-step chain on {better}/{steps} steps");
    }

    #[test]
    fn a_search_that_cannot_run_is_refused_by_name() {
        let source = || env(&source_spec(), ControlMode::PdEeDeltaPose);
        for bad in [
            SearchSettings {
                horizon: 0,
                ..QUICK
            },
            SearchSettings {
                samples: 0,
                ..QUICK
            },
            SearchSettings { elites: 9, ..QUICK },
            SearchSettings {
                spread: f64::NAN,
                ..QUICK
            },
        ] {
            let err = BoundedSearch::new(source(), 1.0, 1.0, bad, 0).unwrap_err();
            assert!(matches!(err, SearchError::Settings(_)), "{err}");
        }
        let joints = env(&source_spec(), ControlMode::PdJointPos);
        let err = BoundedSearch::new(joints, 1.0, 1.0, QUICK, 0).unwrap_err();
        assert!(err.to_string().contains("pd_ee_delta_pose"), "{err}");
    }
}
