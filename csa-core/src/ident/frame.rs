//! The frame class: commands read in a frame that turns with the robot's state, for the
//! `policy.frame` family (the TCP translation read in the TCP's own frame instead of the
//! robot root's, ManiSkill's `body_translation` frame of `pd_ee_delta_pose`).
//!
//! With `R(z)` the TCP's rotation relative to the root at the state `z` a command is sent in,
//! the deployment moves the TCP by `R(z) c` where the source moves it by `c` (`c` the
//! translation the interface passes on, after any remap and actuator curves). No constant
//! remap inverts that unless `R(z)` is the same at every state the task visits: the paper's
//! class fits the average turn over its probe states.
//!
//! The class has one parameter, a weight `w`: the executed translation is `B_w(z) c` with
//! `B_w(z) = (1 − w) I + w R(z)`, the root's frame at `w = 0` (the source) and the TCP's at
//! `w = 1`. It is linear in `w`, so singles' weights add in the additive algebra and few-shot
//! scales it. Between 0 and 1 it is not a rotation: at `w = 1/2` it is singular wherever
//! `R(z)` turns by half a turn, as a gripper pointing down does, so its inverse
//! ([`invert`]) drops the directions the condition limit cannot recover.

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::{CsaError, Result};

/// A command frame: the rotation, relative to the robot root, of the frame a deployment may
/// read the translation entries in (the TCP's, at a state).
pub type Frame = Matrix3<f64>;

/// Command entries a frame turns: the TCP translation.
pub const FRAME_DIM: usize = 3;

/// The frame a deployment reads the TCP translation of a command in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CommandFrame {
    /// The robot root's (the source's).
    Root,
    /// The TCP's own, which turns with the gripper.
    Tcp,
}

/// `B_w = (1 − w) I + w R`.
pub fn blend(weight: f64, frame: &Frame) -> Matrix3<f64> {
    Matrix3::identity() * (1.0 - weight) + frame * weight
}

/// `B_w(z) c` on the translation entries of `command`; further entries pass through.
pub fn apply(weight: f64, frame: &Frame, command: &[f64]) -> Vec<f64> {
    let mut out = command.to_vec();
    if command.len() >= FRAME_DIM {
        let turned = blend(weight, frame) * Vector3::new(command[0], command[1], command[2]);
        out[..FRAME_DIM].copy_from_slice(turned.as_slice());
    }
    out
}

/// The `c` that `B_w(z)` sends to the translation entries of `executed` (further entries
/// pass through): the exact inverse where `B_w` is well conditioned, and otherwise the
/// least-squares one with the directions whose singular value is below `σ_max /
/// condition_limit` left out.
pub fn invert(weight: f64, frame: &Frame, executed: &[f64], condition_limit: f64) -> Vec<f64> {
    let mut out = executed.to_vec();
    if executed.len() < FRAME_DIM {
        return out;
    }
    let b = blend(weight, frame);
    let target = Vector3::new(executed[0], executed[1], executed[2]);
    let svd = b.svd(true, true);
    let floor = svd.singular_values.max() / condition_limit;
    let solved = svd
        .solve(&target, floor)
        .unwrap_or_else(|_| Vector3::zeros());
    out[..FRAME_DIM].copy_from_slice(solved.as_slice());
    out
}

/// The least-squares weight of `executed ≈ B_w(zᵢ) cᵢ` over pairs of passed-on translations
/// `cᵢ` and executed ones, each with the frame it was sent in: `w = Σ ⟨(Rᵢ − I) cᵢ, eᵢ − cᵢ⟩
/// / Σ ‖(Rᵢ − I) cᵢ‖²`, exactly 1 on noise-free pairs of the TCP's frame. Refused when the
/// frames never turn the commands (they are the root's, or the commands are zero), since no
/// weight is determined then.
pub fn fit_weight(passed: &[Vec<f64>], executed: &[Vec<f64>], frames: &[Frame]) -> Result<f64> {
    if passed.len() != executed.len() || passed.len() != frames.len() {
        return Err(CsaError::ShapeMismatch {
            what: "frame fit: executed commands and frames".into(),
            expected: passed.len(),
            found: executed.len().min(frames.len()),
        });
    }
    if let Some((i, short)) = passed
        .iter()
        .chain(executed)
        .map(Vec::len)
        .enumerate()
        .find(|(_, n)| *n < FRAME_DIM)
    {
        return Err(CsaError::ShapeMismatch {
            what: format!("frame fit: command {i} has no TCP translation"),
            expected: FRAME_DIM,
            found: short,
        });
    }
    let (mut num, mut den, mut scale) = (0.0, 0.0, 0.0);
    for ((c, e), frame) in passed.iter().zip(executed).zip(frames) {
        let c = Vector3::new(c[0], c[1], c[2]);
        let e = Vector3::new(e[0], e[1], e[2]);
        let turn = (frame - Matrix3::identity()) * c;
        num += turn.dot(&(e - c));
        den += turn.norm_squared();
        scale += c.norm_squared();
    }
    if den.is_nan() || den <= 1e-12 * scale.max(f64::MIN_POSITIVE) {
        return Err(CsaError::SingularSystem {
            what: "frame fit: the probes' command frames never turn their commands (the TCP's \
                   frame is the root's at every probe state), so no frame weight is determined"
                .into(),
        });
    }
    let weight = num / den;
    if !weight.is_finite() {
        return Err(CsaError::SingularSystem {
            what: "frame fit: a command or an executed command is not finite".into(),
        });
    }
    Ok(weight)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Rotation3;

    fn gripper_down(yaw: f64) -> Frame {
        (Rotation3::from_axis_angle(&Vector3::z_axis(), yaw)
            * Rotation3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI))
        .into_inner()
    }

    #[test]
    fn the_weight_of_the_tcp_frame_is_recovered_and_inverted_exactly() {
        let frames: Vec<Frame> = (0..8).map(|i| gripper_down(0.2 * i as f64 - 0.7)).collect();
        let passed: Vec<Vec<f64>> = (0..8)
            .map(|i| vec![0.3 - 0.1 * i as f64, 0.5, -0.2 + 0.05 * i as f64, 0.9])
            .collect();
        let executed: Vec<Vec<f64>> = passed
            .iter()
            .zip(&frames)
            .map(|(c, r)| apply(1.0, r, c))
            .collect();
        let w = fit_weight(&passed, &executed, &frames).unwrap();
        assert!((w - 1.0).abs() < 1e-12, "{w}");
        for ((c, e), r) in passed.iter().zip(&executed).zip(&frames) {
            let back = invert(w, r, e, 1e4);
            for (x, y) in back.iter().zip(c) {
                assert!((x - y).abs() < 1e-12, "{back:?} {c:?}");
            }
            // The gripper entry passes through.
            assert_eq!(e[3], 0.9);
        }
        // The root's frame is the identity at any weight.
        assert_eq!(apply(0.7, &Frame::identity(), &passed[0]), passed[0]);
    }

    #[test]
    fn frames_that_never_turn_determine_no_weight() {
        let passed = vec![vec![0.3, 0.1, 0.2]; 4];
        let err = fit_weight(&passed, &passed, &[Frame::identity(); 4]).unwrap_err();
        assert!(err.to_string().contains("never turn"), "{err}");
    }

    #[test]
    fn halfway_to_a_half_turn_the_inverse_stays_bounded() {
        // B at w = 1/2 of a half turn about x is singular in y and z.
        let r = gripper_down(0.0);
        let back = invert(0.5, &r, &[0.2, 0.4, -0.3], 1e4);
        assert!((back[0] - 0.2).abs() < 1e-12);
        assert!(
            back.iter().all(|x| x.is_finite() && x.abs() < 1.0),
            "{back:?}"
        );
    }
}
