//! Composition laws of additive generators, as properties.

use csa_core::algebra::{AdditiveOp, Coords, Generators, ObsParams, Params, commutator};
use csa_core::ident::actuator::AxisCurves;
use csa_core::ident::appearance::Appearance;
use csa_core::ident::dynamics::DynamicsModel;
use csa_core::ident::policy::{InterfaceFit, PolicyRemap};
use csa_core::synthetic::LinearSystem;
use csa_core::{Factor, Mask, Module};
use nalgebra::{DMatrix, DVector};
use proptest::prelude::*;

const LEN: usize = 12;

fn op() -> impl Strategy<Value = AdditiveOp> {
    prop::collection::vec(-1e3..1e3f64, LEN).prop_map(AdditiveOp::from_delta)
}

fn params() -> impl Strategy<Value = Vec<f64>> {
    prop::collection::vec(-1e3..1e3f64, LEN)
}

fn coords() -> impl Strategy<Value = Coords> {
    (-2.0..2.0f64, -2.0..2.0f64, -2.0..2.0f64).prop_map(|(a, b, c)| Coords::paper([a, b, c]))
}

fn close(a: &[f64], b: &[f64], tol: f64) -> bool {
    a.iter()
        .zip(b)
        .all(|(x, y)| (x - y).abs() <= tol * (1.0 + x.abs().max(y.abs())))
}

/// Generators from a fixed example, so the properties range over coordinates.
fn generators() -> Generators {
    let system = LinearSystem::example();
    let source = Params::source(3, 2, 0, system.source.clone());
    let obs = ObsParams {
        translation: [4.5, -2.25],
        appearance: Appearance {
            gain: vec![1.1, 0.9, 1.0],
            offset: vec![0.05, 0.0, -0.02],
        },
        rigid: None,
    };
    let policy = PolicyRemap {
        a: DMatrix::from_row_slice(2, 2, &[1.3, 0.2, -0.1, 0.7]),
        b: DVector::from_vec(vec![0.1, -0.05]),
    };
    let policy = InterfaceFit {
        remap: policy,
        curves: AxisCurves::none(),
        frame: None,
    };
    Generators::new(source, obs, policy, system.shifted).unwrap()
}

/// The actuator class's curves sit in the policy block: they round-trip through the flat
/// vector, a coordinate blends them linearly towards the identity, and the linear class's
/// layout is the one it had before curves existed.
#[test]
fn actuator_curves_take_part_in_the_policy_block() {
    let system = LinearSystem::example();
    let source = Params::source(3, 2, 5, system.source.clone());
    let fitted = AxisCurves::from_flat(
        2,
        5,
        &[-1.0, -0.5, 0.0, 0.25, 0.5, -0.5, -0.5, 0.0, 0.5, 1.0],
    );
    let g = Generators::new(
        source.clone(),
        source.obs.clone(),
        InterfaceFit {
            remap: source.policy.clone(),
            curves: fitted.clone(),
            frame: None,
        },
        system.shifted.clone(),
    )
    .unwrap();
    assert_eq!(g.layout().len(), generators().layout().len() + 2 * 5);
    let single = g.single(Factor::Policy);
    assert_eq!(single.actuator, fitted);
    assert_eq!(
        Params::from_flat(g.layout(), &single.to_flat()).unwrap(),
        single
    );
    let half = g.phi(Coords::paper([0.0, 0.5, 0.0]));
    let flat: Vec<f64> = half.actuator.to_flat().collect();
    assert_eq!(flat[3], 0.5 * (0.5 + 0.25));
    assert!(g.source().policy_is_identity());
    assert!(!single.policy_is_identity());
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn composition_is_commutative_bit_for_bit(a in op(), b in op()) {
        let ab = a.compose(&b).unwrap();
        let ba = b.compose(&a).unwrap();
        prop_assert_eq!(ab.delta(), ba.delta());
        prop_assert_eq!(commutator(&a, &b).unwrap(), 0.0);
    }

    #[test]
    fn composition_is_associative(a in op(), b in op(), c in op(), m in params()) {
        let left = a.compose(&b).unwrap().compose(&c).unwrap().apply(&m).unwrap();
        let right = a.compose(&b.compose(&c).unwrap()).unwrap().apply(&m).unwrap();
        prop_assert!(close(&left, &right, 1e-12));
    }

    #[test]
    fn identity_and_inverse_are_exact(a in op(), m in params()) {
        let id = AdditiveOp::identity(LEN);
        prop_assert_eq!(a.compose(&id).unwrap(), a.clone());
        prop_assert_eq!(id.apply(&m).unwrap(), m.clone());
        // x + (−x) is exactly 0 in floating point.
        prop_assert_eq!(a.compose(&a.inverse()).unwrap(), id);
    }

    #[test]
    fn phi_composes_by_coordinate_addition(t1 in coords(), t2 in coords()) {
        let g = generators();
        let composed = g.operator(t1).compose(&g.operator(t2)).unwrap();
        let direct = g.operator(t1 + t2);
        prop_assert!(close(composed.delta(), direct.delta(), 1e-12));
        prop_assert_eq!(commutator(&g.operator(t1), &g.operator(t2)).unwrap(), 0.0);
    }

    #[test]
    fn phi_zero_is_the_source_and_generators_stay_in_their_blocks(t in coords()) {
        let g = generators();
        prop_assert_eq!(g.phi(Coords::ZERO), g.source().clone());
        let layout = g.layout();
        let phi = g.phi(t).to_flat();
        let src = g.source().to_flat();
        for factor in Factor::ALL {
            let range = layout.block(factor.module());
            if t.get(factor) == 0.0 {
                prop_assert_eq!(&phi[range.clone()], &src[range]);
            }
        }
    }
}

#[test]
fn flat_round_trip_and_block_layout() {
    let g = generators();
    let p = g.phi(Mask::ALL.into());
    let back = Params::from_flat(p.layout(), &p.to_flat()).unwrap();
    assert_eq!(back, p);
    let layout = g.layout();
    assert_eq!(layout.len(), 2 + 6 + 6 + 4 * 7);
    // G_obs is zero outside the observation block.
    let delta = g.generator(Factor::Obs).unwrap().delta();
    assert!(
        delta[layout.block(Module::Policy)]
            .iter()
            .all(|x| *x == 0.0)
    );
    assert!(
        delta[layout.block(Module::Dynamics)]
            .iter()
            .all(|x| *x == 0.0)
    );
}

#[test]
fn single_and_average_are_the_expected_points() {
    let g = generators();
    let single = g.single(Factor::Policy);
    assert_eq!(single.policy.a[(0, 1)], 0.2);
    assert_eq!(single.obs, g.source().obs);
    let average = g.param_average();
    assert!((average.obs.translation[0] - 1.5).abs() < 1e-12);
    let dyn_avg = average.dynamics.matrix();
    let expected: DMatrix<f64> = g.source().dynamics.matrix()
        + (g.single(Factor::Dynamics).dynamics.matrix() - g.source().dynamics.matrix()) / 3.0;
    assert!((dyn_avg - expected).abs().max() < 1e-12);
}

#[test]
fn mismatched_shapes_are_errors() {
    let a = AdditiveOp::identity(3);
    let b = AdditiveOp::identity(4);
    assert!(a.compose(&b).is_err());
    assert!(a.apply(&[0.0; 2]).is_err());
    let g = generators();
    assert!(Params::from_flat(g.layout(), &[0.0; 5]).is_err());
    let wrong = DynamicsModel::from_matrix(DMatrix::zeros(2, 5), 2, 2).unwrap();
    let source = g.source().clone();
    assert!(
        Generators::new(
            source.clone(),
            source.obs.clone(),
            InterfaceFit {
                remap: source.policy.clone(),
                curves: source.actuator.clone(),
                frame: None,
            },
            wrong
        )
        .is_err()
    );
}
