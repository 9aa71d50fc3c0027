//! The exact inverse of a drive shift: the ceiling of any one-step action correction.
//!
//! A setpoint gain `g` and a damping factor `d` change the arm drive's force from
//! `k (q* − q) − c q̇` to `k (g q* − q) − d c q̇`. Commanding the IK target
//! `(q* + (d − 1) c q̇ / k) / g` gives the drive the source's setpoint and damping torque
//! again. The action that asks the controller for that target is the exact inverse. It
//! knows the shift, so it is never an arm; clipped to the action bound, it is what the best
//! one-step action correction could do, and how often it has to be clipped says where a
//! magnitude is beyond any action.
//!
//! In `pd_joint_pos` the action is the target itself, so the exact inverse is that target.
//!
//! For a gain it is exact (up to the IK in `pd_ee_delta_pose`). For damping it is first order: the offset cancels
//! the extra damping torque at the step's initial velocity, and the velocity changes within
//! the 50 ms step, so it removes about half of the one-step error (tested below); its
//! success is a floor under the ceiling, not the ceiling.
//! `docs/CSA_RESIDUAL.md` reports it beside the robustness sweeps, and
//! `eval/examples/dynamics_gap.rs` compares the fitted correction with it step by step.
//! [`search`] looks past one step: the best bounded action sequence it finds on the exact
//! shifted simulator (`eval/examples/bounded_ceiling.rs` runs both on a dynamics single).

pub mod search;

use crate::deploy::{CORRECTED_DIM, tcp_delta_between};
use tasks::ControlMode;
use tasks::kinematics::ARM_DOF;
use tasks::sim::{ARM_DAMPING, ARM_STIFFNESS};
use tasks::{ShiftedEnv, TaskError, TaskState};

/// The exact inverse of one step's action.
#[derive(Debug, Clone, PartialEq)]
pub struct ExactInverse {
    /// The action in the controller's space, unclipped (the gripper entry is the nominal
    /// one): a `pd_ee_delta_pose` TCP delta, or `pd_joint_pos` joint targets.
    pub action: Vec<f64>,
    /// Its size against the bound, in units of the bound: for a TCP delta the largest
    /// position entry or the rotation's norm; for joint targets the largest distance from a
    /// joint's mid-range over its half-range. Above 1, no action undoes the shift on this
    /// step.
    pub bound_ratio: f64,
}

/// The action that undoes a setpoint gain `gain` and a damping factor `damping` on the
/// next step of `env` from `state`, for the nominal (clipped) `action`.
pub fn exact_inverse(
    env: &ShiftedEnv,
    state: &TaskState,
    action: &[f64],
    gain: f64,
    damping: f64,
) -> Result<ExactInverse, TaskError> {
    let q = &state.arm_qpos;
    let mut controller = env.env().controller().clone();
    let joint_targets = env.env().control_mode() == ControlMode::PdJointPos;
    // What the controller executes: joint targets within the joint limits (`targets`
    // clamps them), a TCP delta within [-1, 1].
    let clipped: Vec<f64> = if joint_targets {
        action.to_vec()
    } else {
        action.iter().map(|x| x.clamp(-1.0, 1.0)).collect()
    };
    let mut target = controller.targets(&clipped, q)?.arm;
    for (t, qd) in target.iter_mut().zip(&state.arm_qvel) {
        *t = (*t + (damping - 1.0) * ARM_DAMPING * qd / ARM_STIFFNESS) / gain;
    }
    let chain = controller.chain();
    if joint_targets {
        let mut out = clipped;
        out[..ARM_DOF].copy_from_slice(&target);
        let bound_ratio = (0..ARM_DOF).fold(0.0f64, |m, i| {
            let (lo, hi) = (chain.lower[i], chain.upper[i]);
            m.max((target[i] - 0.5 * (lo + hi)).abs() / (0.5 * (hi - lo)))
        });
        return Ok(ExactInverse {
            action: out,
            bound_ratio,
        });
    }
    let mut out = clipped;
    out[..CORRECTED_DIM].copy_from_slice(&tcp_delta_between(chain, &target, q));
    let position = (0..3).fold(0.0f64, |m, i| m.max(out[i].abs()));
    let rotation = (3..6).map(|i| out[i].powi(2)).sum::<f64>().sqrt();
    Ok(ExactInverse {
        action: out,
        bound_ratio: position.max(rotation),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::deploy::source_spec;
    use csa_core::ResolvedSpec;
    use csa_core::spec::ResolvedDynamics;
    use mujoco::Snapshot;
    use tasks::EnvOptions;

    /// The source with a setpoint gain `gain` and a damping factor `damping` (also
    /// [`search`]'s tests).
    pub(super) fn dynamics(gain: f64, damping: f64) -> ResolvedSpec {
        ResolvedSpec {
            dynamics: Some(ResolvedDynamics {
                object_mass: 1.0,
                object_friction: 1.0,
                joint_damping: damping,
                actuator_gain: gain,
                delay: 0,
            }),
            ..source_spec()
        }
    }

    /// In `pd_joint_pos` the action is the target: the exact inverse of a gain is each
    /// joint target over the gain, the gripper entry unchanged.
    #[test]
    fn in_joint_positions_the_exact_inverse_is_the_target_over_the_gain() {
        let options = EnvOptions {
            control_mode: ControlMode::PdJointPos,
            ..EnvOptions::default()
        };
        let mut shifted = ShiftedEnv::make("StackCube-v1", options, &dynamics(0.95, 1.0)).unwrap();
        let state = shifted.reset(1).unwrap();
        let action: Vec<f64> = state.arm_qpos.iter().copied().chain([1.0]).collect();
        let exact = exact_inverse(&shifted, &state, &action, 0.95, 1.0).unwrap();
        for (i, (e, a)) in exact.action.iter().zip(&action).take(ARM_DOF).enumerate() {
            assert!((e - a / 0.95).abs() < 1e-12, "joint {i}");
        }
        assert_eq!(exact.action[ARM_DOF], 1.0);
        assert!(exact.bound_ratio > 0.0 && exact.bound_ratio < 1.0);
    }

    /// Along a source solver episode, wherever it is within the bound, the exact inverse
    /// stepped in the shifted drive lands where the source lands (gain), or removes a good
    /// part of the one-step TCP error (damping, first order).
    ///
    /// Measured (`cargo test -p eval --lib ceiling -- --nocapture`, StackCube seed 2):
    /// gain ×0.95 11.05 mm → 0.033 mm (0.3%) on 19 steps; damping ×4 4.76 mm → 2.55 mm
    /// (54%) on 10 steps. The bounds, 2% and 75%, leave room for a changed solver path but
    /// fail if either correction stops doing its job.
    #[test]
    fn the_exact_inverse_restores_the_source_step() {
        let options = EnvOptions {
            control_mode: ControlMode::PdEeDeltaPose,
            ..EnvOptions::default()
        };
        for (gain, damping, left) in [(0.95, 1.0, 0.02), (1.0, 4.0, 0.75)] {
            let mut source =
                ShiftedEnv::make("StackCube-v1", options.clone(), &source_spec()).unwrap();
            let mut shifted =
                ShiftedEnv::make("StackCube-v1", options.clone(), &dynamics(gain, damping))
                    .unwrap();
            let mut state = source.reset(2).unwrap();
            shifted.reset(2).unwrap();
            let mut solver = source.env().solver();
            let (mut uncorrected, mut corrected, mut steps) = (0.0, 0.0, 0);
            for _ in 0..40 {
                let action = solver.act(&state);
                let exact = exact_inverse(&shifted, &state, &action, gain, damping).unwrap();
                let snapshot = Snapshot::capture(source.env().sim().data());
                let tcp = |env: &ShiftedEnv| env.true_state().tcp_pos;
                if exact.bound_ratio <= 1.0 {
                    shifted.restore(&snapshot, state.elapsed_steps).unwrap();
                    shifted.step(&action).unwrap();
                    let plain = tcp(&shifted);
                    shifted.restore(&snapshot, state.elapsed_steps).unwrap();
                    shifted.step(&exact.action).unwrap();
                    let fixed = tcp(&shifted);
                    source.restore(&snapshot, state.elapsed_steps).unwrap();
                    let (outcome, _) = source.step(&action).unwrap();
                    let want = tcp(&source);
                    let dist =
                        |p: [f64; 3]| (0..3).map(|i| (p[i] - want[i]).powi(2)).sum::<f64>().sqrt();
                    uncorrected += dist(plain);
                    corrected += dist(fixed);
                    steps += 1;
                    if outcome.terminated {
                        break;
                    }
                } else {
                    source.step(&action).unwrap();
                }
                state = source.true_state();
            }
            eprintln!(
                "gain {gain} damping {damping}: {steps} steps within the bound, mean TCP error \
                 {:.3} mm uncorrected, {:.3} mm under the exact inverse",
                1e3 * uncorrected / steps as f64,
                1e3 * corrected / steps as f64
            );
            assert!(steps >= 10, "only {steps} steps within the bound");
            assert!(
                corrected < left * uncorrected,
                "gain {gain} damping {damping}: exact inverse leaves {corrected} of {uncorrected}"
            );
        }
    }
}
