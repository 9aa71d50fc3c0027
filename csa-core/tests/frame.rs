//! The frame class on a gripper pointing down: a 90-degree remap and the TCP's frame, each
//! fitted on its own single, compose to an inverse that sends every command of the mix back,
//! at every yaw; the paper's constant remap fitted on the frame's single does not.

use csa_core::algebra::{Generators, Params, SingleBlock};
use csa_core::ident::actuator::AxisCurves;
use csa_core::ident::frame::{self, Frame};
use csa_core::ident::policy::{DEFAULT_CONDITION_LIMIT, InterfaceFit, PolicyRemap};
use csa_core::synthetic::LinearSystem;
use csa_core::{Factor, Mask};
use nalgebra::{DMatrix, DVector, Rotation3, Vector3};

fn gripper_down(yaw: f64) -> Frame {
    (Rotation3::from_axis_angle(&Vector3::z_axis(), yaw)
        * Rotation3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI))
    .into_inner()
}

fn remap() -> PolicyRemap {
    PolicyRemap {
        a: DMatrix::from_row_slice(3, 3, &[0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]),
        b: DVector::zeros(3),
    }
}

/// Commands at yaws over ±45 degrees (a cube's grasp yaw), with the frame each is sent in.
fn probes() -> (Vec<Vec<f64>>, Vec<Frame>) {
    (0..24)
        .map(|i| {
            let t = i as f64;
            let u = vec![
                0.6 * (0.9 * t).sin(),
                0.5 * (1.3 * t).cos(),
                0.4 * (0.7 * t).sin(),
            ];
            (
                u,
                gripper_down((t / 23.0 - 0.5) * std::f64::consts::FRAC_PI_2),
            )
        })
        .unzip()
}

#[test]
fn a_remap_and_the_tcp_frame_compose_exactly_in_the_frame_class() {
    let system = LinearSystem::example();
    let mut source = Params::source(0, 3, 0, system.source.clone());
    source.frame = Some(0.0);
    let (commands, frames) = probes();

    // Each single fitted in its own parameters: the remap's `A` alone on root-frame pairs,
    // the frame's weight alone on pairs the TCP's frame turned.
    let remapped: Vec<Vec<f64>> = commands.iter().map(|u| remap().apply(u)).collect();
    let remap_fit = PolicyRemap::fit(&commands, &remapped, 3).unwrap();
    let turned: Vec<Vec<f64>> = commands
        .iter()
        .zip(&frames)
        .map(|(u, r)| frame::apply(1.0, r, u))
        .collect();
    let weight = frame::fit_weight(&commands, &turned, &frames).unwrap();
    assert!((weight - 1.0).abs() < 1e-12, "{weight}");
    let block = |remap: PolicyRemap, frame: f64| {
        SingleBlock::Policy(InterfaceFit {
            remap,
            curves: AxisCurves::none(),
            frame: Some(frame),
        })
    };
    let generators = Generators::of_singles(
        source.clone(),
        vec![
            (Factor::Remap, block(remap_fit, 0.0)),
            (Factor::Frame, block(PolicyRemap::identity(3), weight)),
            (
                Factor::Dynamics,
                SingleBlock::Dynamics {
                    shifted: system.source.clone(),
                    source: system.source.clone(),
                },
            ),
        ],
    )
    .unwrap();

    // The mix: the remap, then the command read in the TCP's frame.
    let mix = Mask::of(&[Factor::Remap, Factor::Frame]);
    let inverse = generators
        .phi(mix.into())
        .policy_inverse(DEFAULT_CONDITION_LIMIT)
        .unwrap();
    let mut worst: f64 = 0.0;
    for (u, r) in commands.iter().zip(&frames) {
        let executed = frame::apply(1.0, r, &remap().apply(u));
        let sent = inverse.apply(u, r);
        let back = frame::apply(1.0, r, &remap().apply(&sent));
        worst = (0..3).map(|j| (back[j] - u[j]).abs()).fold(worst, f64::max);
        assert!(executed.iter().all(|x| x.is_finite()));
    }
    eprintln!("composed inverse: worst entry error {worst:.1e}");
    assert!(worst < 1e-12, "composed inverse misses by {worst}");

    // The paper's class: one constant remap for the frame's single, the average turn.
    let linear = PolicyRemap::fit(&commands, &turned, 3)
        .unwrap()
        .inverse(DEFAULT_CONDITION_LIMIT)
        .unwrap();
    let mut miss: f64 = 0.0;
    for (u, r) in commands.iter().zip(&frames) {
        let back = frame::apply(1.0, r, &linear.apply(u, &Frame::identity()));
        let err = ((back[0] - u[0]).powi(2) + (back[1] - u[1]).powi(2)).sqrt();
        miss = miss.max(err / (u[0].powi(2) + u[1].powi(2)).sqrt());
    }
    // Over ±45 degrees of yaw the least-squares remap is the average turn, shrunk (the mean
    // of the turns is shorter than any of them), and its inverse enlarges what it turns the
    // wrong way: measured 1.10 (`cargo test -p csa-core --test frame -- --nocapture`), where
    // a turn off by the 45 degrees alone would give 0.77; 0.5 leaves room for other probes.
    eprintln!("constant remap: worst relative xy error {miss:.3}");
    assert!(miss > 0.5, "the constant remap misses by only {miss}");
}
