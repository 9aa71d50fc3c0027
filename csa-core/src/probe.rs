//! The traits the simulator side implements: a probe source with exact reset, and a
//! closed-loop plant.
//!
//! `eval` implements these on MuJoCo (over `tasks`' deployments); [`crate::synthetic`] implements them on linear
//! systems for tests. csa-core never sees a simulator, only these calls.

use rand::RngCore;

pub use crate::arms::Controller;
use crate::arms::{Correction, ObsCorrection};
pub use crate::coords::{CommandChart, DynamicsChart, DynamicsCoords};
use crate::error::{CsaError, Result};
use crate::ident::dynamics::TransitionPair;
use crate::ident::frame::Frame;
use crate::ident::view::ViewPoint;
use crate::image::Image;
use crate::mask::Mask;

/// One observation probe: the same state seen in the source and in the shifted deployment.
#[derive(Debug, Clone, PartialEq)]
pub enum ObsPair {
    /// Rendered images (vision protocols), and the objects as points (as for `Pixels`).
    Images {
        source: Image,
        shifted: Image,
        points: Vec<ViewPoint>,
    },
    /// Projected pixels of the same points (state protocols, where the shift acts on the
    /// projected object centre).
    Pixels {
        source: Vec<[f64; 2]>,
        shifted: Vec<[f64; 2]>,
        /// The same objects as points: true, perceived, and the perceived point's
        /// derivative in the pixel (what a view fit needs, [`crate::ident::view`]).
        points: Vec<ViewPoint>,
    },
}

/// What an open-loop command sequence executed ([`ProbeSource::execute_sequence`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Executed {
    /// The arm commands the actuators executed on each step, after the action interface
    /// and any delay queue.
    pub commands: Vec<Vec<f64>>,
    /// The command frame of the state each step's command was sent in
    /// ([`DynamicsChart::command_frame`]): what a frame fit pairs it with.
    pub frames: Vec<Frame>,
}

/// What a tracking probe recorded ([`ProbeSource::track`]): the state after each step, in
/// the source and in the deployment.
#[derive(Debug, Clone, PartialEq)]
pub struct Tracked {
    pub source: Vec<Vec<f64>>,
    pub shifted: Vec<Vec<f64>>,
}

/// A correction a tracking probe applies at each step ([`ProbeSource::track`]): given the
/// source's chart, the deployment's state `z` and the controller's command, the command
/// to send.
pub type TrackCorrection<'a> = dyn FnMut(&dyn DynamicsChart, &[f64], &[f64]) -> Vec<f64> + 'a;

/// Exact-reset probes: restore probe state `state` into the source and into a simulation
/// shifted by `mask`, apply the same input, return both results.
///
/// Probe states are indexed `0..n_states()`, typically snapshots along source solver
/// trajectories. Implementations must be deterministic: the same calls give the same bits.
pub trait ProbeSource {
    type Error: std::error::Error + Send + Sync + 'static;

    /// Number of stored probe states.
    fn n_states(&self) -> usize;
    /// Length of the task state `z`.
    fn state_dim(&self) -> usize;
    /// Length of the command vector (in [`DynamicsCoords::Drive`] the pairs' actions are the
    /// chart's and may be longer).
    fn action_dim(&self) -> usize;
    /// Leading command entries that the policy factor remaps (the arm part).
    fn arm_dim(&self) -> usize;
    /// Leading entries of the pairs' actions a dynamics correction may change; the rest (a
    /// gripper's open/close choice, say) pass through. All of them unless a source says
    /// otherwise (a source in [`DynamicsCoords::Drive`] must say).
    fn corrected_dim(&self) -> usize {
        self.action_dim()
    }

    /// The coordinates of the transition pairs' `z` and `action`.
    fn dynamics_coords(&self) -> DynamicsCoords {
        DynamicsCoords::Command
    }

    /// How commands map to the pairs' actions and back ([`DynamicsChart`]).
    fn chart(&self) -> &dyn DynamicsChart {
        &CommandChart
    }

    /// A random probe action at probe state `state`, e.g. the solver's action plus noise.
    fn probe_action(&mut self, state: usize, rng: &mut dyn RngCore) -> Vec<f64>;

    /// A random command of the open-loop command sequences the policy block is fitted on; a
    /// probe action unless the source spreads these wider (an actuator curve needs commands
    /// over the whole range, which the executed readout allows at any state).
    fn command_probe(&mut self, state: usize, rng: &mut dyn RngCore) -> Vec<f64> {
        self.probe_action(state, rng)
    }

    /// The action the source controller took at probe state `state` (no noise).
    fn nominal_action(&self, state: usize) -> Vec<f64>;

    /// The observation at `state`, in the source and under `mask`.
    fn observe_pair(&mut self, state: usize, mask: Mask) -> Result<ObsPair, Self::Error>;

    /// Sends `commands` on consecutive control steps from `state` in the simulation shifted
    /// by `mask`, and returns the arm commands the actuators executed on each step (after
    /// the action interface and any delay queue), with the command frame of each step's
    /// state ([`Executed`]). A restored state includes what is in
    /// flight: a delayed deployment's queue holds what it would have been sent on the steps
    /// before `state` (a source without that history: zero actions).
    fn execute_sequence(
        &mut self,
        state: usize,
        commands: &[Vec<f64>],
        mask: Mask,
    ) -> Result<Executed, Self::Error>;

    /// The command frame at probe state `state` ([`DynamicsChart::command_frame`] of its
    /// `z`; the same in every deployment, which all restore the same state): what a
    /// transition probe undoes a fitted frame with. The root's without one.
    fn command_frame(&self, state: usize) -> Frame {
        let _ = state;
        Frame::identity()
    }

    /// One control step: `action` in the source and `command` under `mask`. The pair
    /// records `action`, and its states, in the source's [`ProbeSource::dynamics_coords`]
    /// (the chart's [`DynamicsChart::dynamics_action`] of `action` at `z`). Sending a different command lets a prober cancel a factor it has
    /// measured (say, a fitted remap's inverse) and see the rest.
    ///
    /// `lag` aligns the pair with a measured delay: the deployment is restored at `state`
    /// and first sent `command` on `lag` steps, so that with a delay of `lag` steps the
    /// paired step executes `command`; the source is restored at the state the deployment
    /// reached (exact reset across deployments), and the pair's `z` is that state. With
    /// `lag = 0` both start at `state`.
    fn step_pair_commanded(
        &mut self,
        state: usize,
        action: &[f64],
        command: &[f64],
        lag: usize,
        mask: Mask,
    ) -> Result<TransitionPair, Self::Error>;

    /// One control step with `action` from `state`, in the source and under `mask`.
    fn step_pair(
        &mut self,
        state: usize,
        action: &[f64],
        mask: Mask,
    ) -> Result<TransitionPair, Self::Error> {
        self.step_pair_commanded(state, action, action, 0, mask)
    }

    /// The source from `state` through the `steps` commands the source's controller sent
    /// from there on, each with the probes' command noise: a pair whose `action` is those
    /// commands one after the other and whose `z_next_source` is the state after the last
    /// (`z_next_shifted` the same). What a direct delay lead is fitted on
    /// (the config's `identify.direct_lead`). `None` where fewer than `steps`
    /// commands follow `state`, and by default: a source that keeps no commands has no
    /// windows.
    fn lead_window(
        &mut self,
        _state: usize,
        _steps: usize,
        _rng: &mut dyn RngCore,
    ) -> Result<Option<TransitionPair>, Self::Error> {
        Ok(None)
    }

    /// From `state`, the source through the `steps` commands its controller sent from
    /// there on, and the deployment under `mask` through the same commands, each passed
    /// through `correct` at the deployment's own state: the states after each step of both
    /// ([`Tracked`]), what a horizon correction's horizon is chosen on
    /// (`identify.horizons`). `None` where fewer than `steps` commands follow `state`, and
    /// by default: a source that keeps no commands cannot be tracked.
    fn track(
        &mut self,
        _state: usize,
        _steps: usize,
        _correct: &mut TrackCorrection<'_>,
        _mask: Mask,
    ) -> Result<Option<Tracked>, Self::Error> {
        Ok(None)
    }

    /// The next state under `mask` after `command` (sent `lag` steps earlier too, as in
    /// [`ProbeSource::step_pair_commanded`]) from `state`, without stepping the source: what
    /// a validation step needs. Must equal the `z_next_shifted` of
    /// [`ProbeSource::step_pair_commanded`] bit for bit; a source can do it in half the
    /// simulation.
    fn step_shifted(
        &mut self,
        state: usize,
        command: &[f64],
        lag: usize,
        mask: Mask,
    ) -> Result<Vec<f64>, Self::Error> {
        Ok(self
            .step_pair_commanded(state, command, command, lag, mask)?
            .z_next_shifted)
    }
}

/// A probe source bound to one deployment whose mask the caller does not see.
///
/// Few-shot estimation and the oracle take this, so they can probe a mixed deployment
/// without being told which factors it has.
pub trait DeployedProbe {
    fn n_states(&self) -> usize;
    fn state_dim(&self) -> usize;
    fn action_dim(&self) -> usize;
    fn arm_dim(&self) -> usize;
    fn corrected_dim(&self) -> usize;
    fn dynamics_coords(&self) -> DynamicsCoords;
    fn chart(&self) -> &dyn DynamicsChart;
    fn probe_action(&mut self, state: usize, rng: &mut dyn RngCore) -> Vec<f64>;
    /// See [`ProbeSource::command_probe`].
    fn command_probe(&mut self, state: usize, rng: &mut dyn RngCore) -> Vec<f64> {
        self.probe_action(state, rng)
    }
    fn nominal_action(&self, state: usize) -> Vec<f64>;
    fn observe_pair(&mut self, state: usize) -> Result<ObsPair>;
    fn execute_sequence(&mut self, state: usize, commands: &[Vec<f64>]) -> Result<Executed>;
    /// See [`ProbeSource::command_frame`].
    fn command_frame(&self, state: usize) -> Frame;
    /// `action` in the source, `command` in the deployment, `lag` steps aligned (see
    /// [`ProbeSource::step_pair_commanded`]).
    fn step_pair_commanded(
        &mut self,
        state: usize,
        action: &[f64],
        command: &[f64],
        lag: usize,
    ) -> Result<TransitionPair>;
    fn step_pair(&mut self, state: usize, action: &[f64]) -> Result<TransitionPair> {
        self.step_pair_commanded(state, action, action, 0)
    }
    /// See [`ProbeSource::lead_window`].
    fn lead_window(
        &mut self,
        state: usize,
        steps: usize,
        rng: &mut dyn RngCore,
    ) -> Result<Option<TransitionPair>>;
    /// The deployment's next state only (see [`ProbeSource::step_shifted`]).
    fn step_shifted(&mut self, state: usize, command: &[f64], lag: usize) -> Result<Vec<f64>> {
        Ok(self
            .step_pair_commanded(state, command, command, lag)?
            .z_next_shifted)
    }
    /// See [`ProbeSource::track`].
    fn track(
        &mut self,
        state: usize,
        steps: usize,
        correct: &mut TrackCorrection<'_>,
    ) -> Result<Option<Tracked>>;
}

/// A [`ProbeSource`] bound to a deployment mask.
#[derive(Debug)]
pub struct Deployment<'a, P> {
    probe: &'a mut P,
    mask: Mask,
}

impl<'a, P: ProbeSource> Deployment<'a, P> {
    /// Binds `probe` to the deployment `mask`.
    pub fn new(probe: &'a mut P, mask: Mask) -> Self {
        Deployment { probe, mask }
    }
}

impl<P: ProbeSource> DeployedProbe for Deployment<'_, P> {
    fn n_states(&self) -> usize {
        self.probe.n_states()
    }
    fn state_dim(&self) -> usize {
        self.probe.state_dim()
    }
    fn action_dim(&self) -> usize {
        self.probe.action_dim()
    }
    fn arm_dim(&self) -> usize {
        self.probe.arm_dim()
    }
    fn corrected_dim(&self) -> usize {
        self.probe.corrected_dim()
    }
    fn dynamics_coords(&self) -> DynamicsCoords {
        self.probe.dynamics_coords()
    }
    fn chart(&self) -> &dyn DynamicsChart {
        self.probe.chart()
    }
    fn probe_action(&mut self, state: usize, rng: &mut dyn RngCore) -> Vec<f64> {
        self.probe.probe_action(state, rng)
    }
    fn command_probe(&mut self, state: usize, rng: &mut dyn RngCore) -> Vec<f64> {
        self.probe.command_probe(state, rng)
    }
    fn nominal_action(&self, state: usize) -> Vec<f64> {
        self.probe.nominal_action(state)
    }
    fn observe_pair(&mut self, state: usize) -> Result<ObsPair> {
        self.probe
            .observe_pair(state, self.mask)
            .map_err(|e| CsaError::probe("observation probe", e))
    }
    fn execute_sequence(&mut self, state: usize, commands: &[Vec<f64>]) -> Result<Executed> {
        self.probe
            .execute_sequence(state, commands, self.mask)
            .map_err(|e| CsaError::probe("command probe", e))
    }
    fn command_frame(&self, state: usize) -> Frame {
        self.probe.command_frame(state)
    }
    fn step_pair_commanded(
        &mut self,
        state: usize,
        action: &[f64],
        command: &[f64],
        lag: usize,
    ) -> Result<TransitionPair> {
        self.probe
            .step_pair_commanded(state, action, command, lag, self.mask)
            .map_err(|e| CsaError::probe("transition probe", e))
    }
    fn step_shifted(&mut self, state: usize, command: &[f64], lag: usize) -> Result<Vec<f64>> {
        self.probe
            .step_shifted(state, command, lag, self.mask)
            .map_err(|e| CsaError::probe("transition probe", e))
    }
    fn lead_window(
        &mut self,
        state: usize,
        steps: usize,
        rng: &mut dyn RngCore,
    ) -> Result<Option<TransitionPair>> {
        self.probe
            .lead_window(state, steps, rng)
            .map_err(|e| CsaError::probe("lead window", e))
    }
    fn track(
        &mut self,
        state: usize,
        steps: usize,
        correct: &mut TrackCorrection<'_>,
    ) -> Result<Option<Tracked>> {
        self.probe
            .track(state, steps, correct, self.mask)
            .map_err(|e| CsaError::probe("tracking probe", e))
    }
}

/// What a plant reports after a control step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PlantStatus {
    /// The episode has ended (success, failure or time limit).
    pub done: bool,
    /// The task's success condition holds.
    pub success: bool,
}

/// A deployed system run in closed loop: gymnasium-like reset and step.
pub trait ClosedLoopPlant {
    type Error: std::error::Error + Send + Sync + 'static;
    /// The plant's own form of what it perceived, which its controller reads beside the flat
    /// `z` (a task's whole state for a scripted solver; `()` when `z` is all there is).
    type State;

    /// Starts an episode; the seed picks the initial state.
    fn reset(&mut self, episode_seed: u64) -> Result<(), Self::Error>;

    /// The task state the controller acts on, perceived through the deployment's
    /// observation path with `correction` applied (to the projected pixel or the images):
    /// flat, as `z`, which the corrections read (in the coordinates of the correction the
    /// plant deploys), and in the plant's own form.
    fn perceive(
        &mut self,
        correction: &ObsCorrection,
    ) -> Result<(Vec<f64>, Self::State), Self::Error>;

    /// Sends one command through the deployment's action interface and dynamics.
    fn step(&mut self, command: &[f64]) -> Result<PlantStatus, Self::Error>;

    /// How the deployed correction's dynamics actions map to commands ([`DynamicsChart`]).
    fn chart(&self) -> &dyn DynamicsChart {
        &CommandChart
    }

    /// The coordinates of the `z` this plant perceives and of its [`ClosedLoopPlant::chart`];
    /// [`run_episode`] refuses a dynamics correction fitted in others.
    fn dynamics_coords(&self) -> DynamicsCoords {
        DynamicsCoords::Command
    }

    /// A simulator lead's prediction ([`crate::ident::dynamics::LeadModel::Simulator`]): the
    /// source simulator restored at what was perceived (`perceived`, with the robot's own
    /// state) and stepped through `in_flight` (the next to execute first; an empty one is a
    /// command not sent yet, which the deployment executes as the zero command). Returns the
    /// led state flat, as `z`, and in the plant's own form. `None` (the default): this plant
    /// has no source simulator, and [`run_episode`] refuses a simulator lead.
    fn simulate_lead(
        &mut self,
        perceived: &Self::State,
        in_flight: &[Vec<f64>],
    ) -> std::result::Result<Option<Led<Self::State>>, Self::Error> {
        let _ = (perceived, in_flight);
        Ok(None)
    }
}

/// A led state: flat, as `z`, and in the plant's own form.
pub type Led<S> = (Vec<f64>, S);

/// The error of a simulator lead on a plant that has no source simulator.
pub(crate) fn no_lead_simulator() -> CsaError {
    CsaError::InvalidArgument {
        name: "identify.simulator_lead".into(),
        reason: "this plant has no source simulator to step the lead in".into(),
    }
}

/// Result of [`run_episode`].
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeOutcome {
    pub success: bool,
    pub steps: usize,
    /// Mean L2 norm of the dynamics action correction over the episode.
    pub mean_action_correction: f64,
}

/// Runs one episode of `controller` on `plant` with `correction` deployed.
///
/// Each step: perceive with the observation correction, let the controller act on the
/// perceived state and the (delay-led) `z`, correct the command, send it.
pub fn run_episode<P: ClosedLoopPlant>(
    plant: &mut P,
    controller: &mut Controller<'_, P::State>,
    correction: &Correction,
    episode_seed: u64,
    max_steps: usize,
) -> Result<EpisodeOutcome> {
    if correction.dynamics.is_some() && correction.coords != plant.dynamics_coords() {
        return Err(CsaError::InvalidArgument {
            name: "correction coordinates".into(),
            reason: format!(
                "the dynamics correction was fitted in {:?} coordinates, the plant works in {:?}",
                correction.coords,
                plant.dynamics_coords()
            ),
        });
    }
    plant
        .reset(episode_seed)
        .map_err(|e| CsaError::probe("plant reset", e))?;
    let mut episode = correction.start_episode();
    let mut total_correction = 0.0;
    for step in 0..max_steps {
        let (z, perceived) = plant
            .perceive(&correction.obs)
            .map_err(|e| CsaError::probe("plant perception", e))?;
        let corrected = if correction.simulates_lead() {
            let (led, seen) = plant
                .simulate_lead(&perceived, episode.in_flight())
                .map_err(|e| CsaError::probe("simulator lead", e))?
                .ok_or_else(no_lead_simulator)?;
            correction.act_on(&mut episode, &led, &seen, controller, plant.chart())
        } else {
            correction.act(&mut episode, &z, &perceived, controller, plant.chart())?
        };
        total_correction += corrected
            .action_correction
            .iter()
            .map(|x| x * x)
            .sum::<f64>()
            .sqrt();
        let status = plant
            .step(&corrected.command)
            .map_err(|e| CsaError::probe("plant step", e))?;
        if status.done {
            return Ok(EpisodeOutcome {
                success: status.success,
                steps: step + 1,
                mean_action_correction: total_correction / (step + 1) as f64,
            });
        }
    }
    Ok(EpisodeOutcome {
        success: false,
        steps: max_steps,
        mean_action_correction: total_correction / max_steps.max(1) as f64,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A probe source whose simulator always fails, to check errors are wrapped, not lost.
    struct Broken;

    #[derive(Debug, thiserror::Error)]
    #[error("simulation diverged")]
    struct Diverged;

    impl ProbeSource for Broken {
        type Error = Diverged;
        fn n_states(&self) -> usize {
            1
        }
        fn state_dim(&self) -> usize {
            1
        }
        fn action_dim(&self) -> usize {
            1
        }
        fn arm_dim(&self) -> usize {
            1
        }
        fn probe_action(&mut self, _: usize, _: &mut dyn RngCore) -> Vec<f64> {
            vec![0.0]
        }
        fn nominal_action(&self, _: usize) -> Vec<f64> {
            vec![0.0]
        }
        fn observe_pair(&mut self, _: usize, _: Mask) -> Result<ObsPair, Diverged> {
            Err(Diverged)
        }
        fn execute_sequence(
            &mut self,
            _: usize,
            _: &[Vec<f64>],
            _: Mask,
        ) -> Result<Executed, Diverged> {
            Err(Diverged)
        }
        fn step_pair_commanded(
            &mut self,
            _: usize,
            _: &[f64],
            _: &[f64],
            _: usize,
            _: Mask,
        ) -> Result<TransitionPair, Diverged> {
            Err(Diverged)
        }
    }

    #[test]
    fn simulator_errors_become_probe_errors_with_their_stage() {
        let mut broken = Broken;
        let mut deployed = Deployment::new(&mut broken, Mask::DYNAMICS);
        match deployed.step_pair(0, &[0.0]) {
            Err(CsaError::Probe { stage, source }) => {
                assert_eq!(stage, "transition probe");
                assert_eq!(source.to_string(), "simulation diverged");
            }
            other => panic!("expected Probe, got {other:?}"),
        }
        assert!(matches!(
            deployed.observe_pair(0),
            Err(CsaError::Probe {
                stage: "observation probe",
                ..
            })
        ));
    }
}
