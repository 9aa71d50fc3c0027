//! Ordered composition against Abelian composition, and measured commutators.

use csa_core::CommandChart;
use csa_core::arms::{CommandOrder, Correction};
use csa_core::ident::dynamics::ActionCorrector;
use csa_core::ident::policy::PolicyRemap;
use csa_core::ordered::{
    DelayFill, OrderedComposition, Signal, StreamOp, abelian_composition, stream_commutator,
    stream_distance,
};
use csa_core::synthetic::LinearSystem;
use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn stream(n: usize, seed: u64) -> Vec<Signal> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| Signal {
            pixel: [rng.random_range(0.0..64.0), rng.random_range(0.0..64.0)],
            command: (0..3).map(|_| rng.random_range(-1.0..1.0)).collect(),
        })
        .collect()
}

fn remap() -> PolicyRemap {
    PolicyRemap {
        a: DMatrix::from_row_slice(2, 2, &[1.3, 0.2, -0.1, 0.7]),
        b: DVector::from_vec(vec![0.3, -0.4]),
    }
}

#[test]
fn remap_and_delay_do_not_commute_and_the_gap_is_the_queued_bias() {
    let n = 50;
    let k = 2;
    let delay = StreamOp::Delay {
        steps: k,
        fill: DelayFill::Zero,
    };
    let report = stream_commutator(&StreamOp::Affine(remap()), &delay, &stream(n, 1));
    // Remap then delay outputs the zero fill for k steps; delay then remap outputs b there.
    let b_norm = remap().b.norm();
    assert!(
        (report.mean_command_l2 - k as f64 * b_norm / n as f64).abs() < 1e-12,
        "{report:?}"
    );
    assert!((report.max_command_l2 - b_norm).abs() < 1e-12);
    assert!(!report.is_zero());
}

#[test]
fn commuting_pairs_are_order_insensitive_bit_for_bit() {
    let s = stream(40, 2);
    let pixel = StreamOp::PixelShift([3.5, -1.25]);
    let report = stream_commutator(&pixel, &StreamOp::Affine(remap()), &s);
    assert!(report.is_zero(), "{report:?}");
    // A hold-first queue commutes with an affine remap too: the fill is remapped either way.
    let hold = StreamOp::Delay {
        steps: 3,
        fill: DelayFill::HoldFirst,
    };
    let report = stream_commutator(&StreamOp::Affine(remap()), &hold, &s);
    assert!(report.is_zero(), "{report:?}");
}

#[test]
fn ordered_composition_differs_from_abelian_on_a_delay_pipeline() {
    let s = stream(30, 3);
    let declared = vec![
        StreamOp::Delay {
            steps: 2,
            fill: DelayFill::Zero,
        },
        StreamOp::Affine(remap()),
    ];
    let ordered = OrderedComposition::new(declared.clone()).run(&s);
    let abelian = abelian_composition(&declared).run(&s);
    let gap = stream_distance(&ordered, &abelian);
    assert!(gap.max_command_l2 > 0.1, "{gap:?}");
}

#[test]
fn ordered_composition_agrees_with_abelian_on_commuting_pairs() {
    let s = stream(30, 4);
    for declared in [
        vec![StreamOp::Affine(remap()), StreamOp::PixelShift([2.0, 1.0])],
        vec![StreamOp::PixelShift([2.0, 1.0]), StreamOp::Affine(remap())],
        vec![
            StreamOp::PixelShift([2.0, 1.0]),
            StreamOp::PixelShift([-0.5, 4.0]),
        ],
    ] {
        let ordered = OrderedComposition::new(declared.clone()).run(&s);
        let abelian = abelian_composition(&declared).run(&s);
        let gap = stream_distance(&ordered, &abelian);
        assert!(
            gap.max_command_l2 == 0.0 && gap.mean_pixel_l2 < 1e-12,
            "{gap:?}"
        );
    }
}

#[test]
fn zero_delay_is_the_identity() {
    let s = stream(10, 5);
    let out = OrderedComposition::new(vec![StreamOp::Delay {
        steps: 0,
        fill: DelayFill::Zero,
    }])
    .run(&s);
    assert_eq!(out, s);
}

#[test]
fn correction_order_matters_only_when_policy_and_dynamics_are_both_active() {
    let system = LinearSystem::example();
    let corrector =
        ActionCorrector::new(system.source.clone(), system.shifted.clone(), 1e-3, 1.0).unwrap();
    let inverse = remap().inverse(1e4).unwrap();
    let (z, u) = ([0.1, 0.2, -0.1, 0.0], [0.5, -0.3]);

    let mut both = Correction::identity();
    both.policy = Some(inverse.clone());
    both.dynamics = Some(corrector.clone());
    assert!(both.order_commutator(&z, &u, &CommandChart) > 1e-3);
    let mut episode = both.start_episode();
    let a = both.step(&mut episode, &z, &u, &CommandChart).command;
    both.order = CommandOrder::PolThenDyn;
    let b = both.step(&mut episode, &z, &u, &CommandChart).command;
    assert_ne!(a, b);

    let mut policy_only = Correction::identity();
    policy_only.policy = Some(inverse);
    assert_eq!(policy_only.order_commutator(&z, &u, &CommandChart), 0.0);
    let mut dynamics_only = Correction::identity();
    dynamics_only.dynamics = Some(corrector);
    assert_eq!(dynamics_only.order_commutator(&z, &u, &CommandChart), 0.0);
}
