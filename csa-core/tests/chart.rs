//! A dynamics operator in the drive's coordinates ([`DynamicsCoords::Drive`]): a plant whose
//! drive answers to a setpoint the command is turned into by a state-dependent, nonlinear
//! map (a robot's IK, here a known stand-in), with a gain error on that setpoint. In the
//! command's coordinates the shift bends with the state and an affine model misses it; in
//! the drive's, fitted on the same transitions and deployed through the chart, the
//! correction lands on the source's next state.

use csa_core::arms::{CommandOrder, Correction};
use csa_core::ident::dynamics::{ActionCorrector, DynamicsModel, TransitionPair};
use csa_core::{CommandChart, DynamicsChart};
use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const GAIN: f64 = 0.9;

/// The setpoint a command asks for at state `z`: each entry scaled by `1 + 2 z₀²`, as an
/// IK's step scales with the configuration.
struct Drive;

impl DynamicsChart for Drive {
    fn dynamics_action(&self, z: &[f64], command: &[f64]) -> Vec<f64> {
        command
            .iter()
            .map(|u| u * (1.0 + 2.0 * z[0] * z[0]))
            .collect()
    }
    fn command_of(&self, z: &[f64], action: &[f64]) -> Vec<f64> {
        action
            .iter()
            .map(|s| s / (1.0 + 2.0 * z[0] * z[0]))
            .collect()
    }
}

/// `z' = A z + g B s + c` for the setpoint `s` of `command`.
fn step(z: &[f64], command: &[f64], gain: f64) -> Vec<f64> {
    let a = DMatrix::from_row_slice(3, 3, &[0.9, 0.05, 0.0, 0.0, 0.95, 0.1, 0.02, 0.0, 0.9]);
    let b = DMatrix::from_row_slice(3, 2, &[0.3, 0.0, 0.0, 0.2, 0.1, 0.1]);
    let c = DVector::from_vec(vec![0.01, 0.0, -0.02]);
    let s = DVector::from_vec(Drive.dynamics_action(z, command));
    let next = a * DVector::from_column_slice(z) + b * s * gain + c;
    next.iter().copied().collect()
}

/// Transitions from random states and commands, recorded in `chart`'s coordinates.
fn pairs(chart: &dyn DynamicsChart, n: usize, seed: u64) -> Vec<TransitionPair> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|i| {
            let z: Vec<f64> = (0..3).map(|_| rng.random_range(-1.0..1.0)).collect();
            let command: Vec<f64> = (0..2).map(|_| rng.random_range(-1.0..1.0)).collect();
            TransitionPair {
                state: i,
                action: chart.dynamics_action(&z, &command),
                z_next_source: step(&z, &command, 1.0),
                z_next_shifted: step(&z, &command, GAIN),
                z,
            }
        })
        .collect()
}

/// The mean distance, over fresh states, between the source's next state under the
/// controller's command and the shifted plant's under the corrected one.
fn mismatch(chart: &dyn DynamicsChart) -> f64 {
    let train = pairs(chart, 200, 1);
    let corrector = ActionCorrector::new(
        DynamicsModel::fit_source(&train, 1e-10).unwrap(),
        DynamicsModel::fit_shifted(&train, 1e-10).unwrap(),
        0.0,
        1.0,
    )
    .unwrap();
    let correction = Correction {
        dynamics: Some(corrector),
        order: CommandOrder::DynThenPol,
        ..Correction::identity()
    };
    let test = pairs(&CommandChart, 50, 2);
    let total: f64 = test
        .iter()
        .map(|p| {
            let command = correction
                .step(&mut correction.start_episode(), &p.z, &p.action, chart)
                .command;
            let next = step(&p.z, &command, GAIN);
            next.iter()
                .zip(&p.z_next_source)
                .map(|(x, y)| (x - y).powi(2))
                .sum::<f64>()
                .sqrt()
        })
        .sum();
    total / test.len() as f64
}

#[test]
fn in_the_drives_coordinates_a_setpoint_gain_is_undone_where_the_commands_bend_it() {
    let uncorrected: f64 = pairs(&CommandChart, 50, 2)
        .iter()
        .map(|p| {
            p.z_next_shifted
                .iter()
                .zip(&p.z_next_source)
                .map(|(x, y)| (x - y).powi(2))
                .sum::<f64>()
                .sqrt()
        })
        .sum::<f64>()
        / 50.0;
    let (command, drive) = (mismatch(&CommandChart), mismatch(&Drive));
    eprintln!("uncorrected {uncorrected:.5}, command coordinates {command:.5}, drive {drive:.2e}");
    // The drive's model is exact (the plant is linear in the setpoint), so only rounding is
    // left; the command's model is affine in a quantity the shift multiplies by `1 + 2 z₀²`,
    // and leaves a residual. Measured: uncorrected 0.0367, command coordinates 0.00186 (5%),
    // drive 1.3e-14 (`cargo test --release -p csa-core --test chart -- --nocapture`). The
    // bounds: the drive at rounding, the command's residual above 2% of the shift.
    assert!(drive < 1e-9, "drive coordinates leave {drive}");
    assert!(
        command > 0.02 * uncorrected,
        "command coordinates leave {command} of {uncorrected}"
    );
}

/// An unchanged action leaves the command as it was sent, bit for bit, whatever the chart:
/// a zero mix corrects nothing, even where the chart's round trip is not exact.
#[test]
fn a_zero_mix_sends_the_command_unchanged_through_any_chart() {
    let train = pairs(&Drive, 50, 3);
    let corrector = ActionCorrector::new(
        DynamicsModel::fit_source(&train, 1e-10).unwrap(),
        DynamicsModel::fit_shifted(&train, 1e-10).unwrap(),
        0.0,
        0.0,
    )
    .unwrap();
    let correction = Correction {
        dynamics: Some(corrector),
        ..Correction::identity()
    };
    let (z, u) = ([0.3, -0.1, 0.2], [0.1 + 1e-17, -0.7]);
    let sent = correction
        .step(&mut correction.start_episode(), &z, &u, &Drive)
        .command;
    assert_eq!(sent, u.to_vec());
}

/// A plant runs only corrections fitted in its own coordinates: a dynamics correction in
/// the drive's, deployed on a plant that perceives in the commands', is refused before the
/// episode starts.
#[test]
fn a_correction_in_other_coordinates_than_the_plants_is_refused() {
    use csa_core::probe::run_episode;
    use csa_core::synthetic::{ObsMode, ReachWorld};
    let spec = csa_core::ShiftSpec::from_toml_str("[dynamics]\nactuator_gain = 0.6\n").unwrap();
    let resolved = spec.sample(&mut ChaCha8Rng::seed_from_u64(0)).unwrap();
    let mut world = ReachWorld::new(resolved, ObsMode::Pixels, 0);
    let system = csa_core::synthetic::LinearSystem::example();
    let correction = Correction {
        dynamics: Some(
            ActionCorrector::new(system.source.clone(), system.shifted.clone(), 0.0, 1.0).unwrap(),
        ),
        coords: csa_core::DynamicsCoords::Drive,
        ..Correction::identity()
    };
    let err = run_episode(
        &mut world,
        &mut |_, z| ReachWorld::controller(z),
        &correction,
        0,
        10,
    )
    .unwrap_err();
    assert!(err.to_string().contains("coordinates"), "{err}");
    // The same correction in the plant's own coordinates runs.
    let own = Correction {
        coords: csa_core::DynamicsCoords::Command,
        ..correction
    };
    run_episode(
        &mut world,
        &mut |_, z| ReachWorld::controller(z),
        &own,
        0,
        10,
    )
    .unwrap();
}
