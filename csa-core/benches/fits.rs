//! Benchmarks of the identification fits, on seeded synthetic inputs built outside timing.
//!
//! Run: `cargo bench -p csa-core` (or `--bench fits -- phase` for a subset).

use std::hint::black_box;

use criterion::{BatchSize, Criterion, criterion_group, criterion_main};
use csa_core::ident::dynamics::{ActionCorrector, DynamicsModel, TransitionPair};
use csa_core::ident::pixel::{PhaseCorrelation, estimate_translation};
use csa_core::ident::policy::PolicyRemap;
use csa_core::identify::{self, IdentifyConfig};
use csa_core::synthetic::{ObsMode, ReachWorld, Texture, add_noise};
use csa_core::{Mask, ShiftSpec};
use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn phase_correlation(c: &mut Criterion) {
    for (size, channels) in [(64, 1), (128, 3)] {
        let texture = Texture::new(1);
        let source = add_noise(&texture.image(size, size, channels, 0.0, 0.0), 0.1, 1);
        let shifted = add_noise(&texture.image(size, size, channels, 5.3, -2.6), 0.1, 2);
        let options = PhaseCorrelation::default();
        c.bench_function(
            &format!("phase_correlation_{size}x{size}x{channels}"),
            |b| b.iter(|| estimate_translation(black_box(&source), black_box(&shifted), &options)),
        );
    }
}

fn random_matrix(rows: usize, cols: usize, scale: f64, rng: &mut ChaCha8Rng) -> DMatrix<f64> {
    DMatrix::from_fn(rows, cols, |_, _| rng.random_range(-scale..scale))
}

fn policy_fit(c: &mut Criterion) {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let dim = 7;
    let truth = PolicyRemap {
        a: DMatrix::identity(dim, dim) + random_matrix(dim, dim, 0.2, &mut rng),
        b: DVector::from_fn(dim, |_, _| rng.random_range(-0.1..0.1)),
    };
    let commanded: Vec<Vec<f64>> = (0..200)
        .map(|_| (0..dim + 1).map(|_| rng.random_range(-1.0..1.0)).collect())
        .collect();
    let executed: Vec<Vec<f64>> = commanded.iter().map(|u| truth.apply(u)).collect();
    c.bench_function("policy_fit_200x7", |b| {
        b.iter(|| PolicyRemap::fit(black_box(&commanded), black_box(&executed), dim))
    });
}

/// A random stable-ish linear system with `dz` states and `da` actions.
fn linear_pairs(dz: usize, da: usize, n: usize, seed: u64) -> Vec<TransitionPair> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let m_src =
        DMatrix::identity(dz, dz + da + 1) * 0.9 + random_matrix(dz, dz + da + 1, 0.05, &mut rng);
    let m_shift = &m_src + random_matrix(dz, dz + da + 1, 0.02, &mut rng);
    let src = DynamicsModel::from_matrix(m_src, dz, da).unwrap();
    let shift = DynamicsModel::from_matrix(m_shift, dz, da).unwrap();
    (0..n)
        .map(|state| {
            let z: Vec<f64> = (0..dz).map(|_| rng.random_range(-1.0..1.0)).collect();
            let action: Vec<f64> = (0..da).map(|_| rng.random_range(-1.0..1.0)).collect();
            TransitionPair {
                state,
                z_next_source: src.predict(&z, &action),
                z_next_shifted: shift.predict(&z, &action),
                z,
                action,
            }
        })
        .collect()
}

fn dynamics_fit(c: &mut Criterion) {
    let pairs = linear_pairs(20, 8, 500, 3);
    c.bench_function("dynamics_ridge_fit_500x(20+8)", |b| {
        b.iter(|| DynamicsModel::fit_shifted(black_box(&pairs), 1e-6))
    });
    let source = DynamicsModel::fit_source(&pairs, 1e-6).unwrap();
    let shifted = DynamicsModel::fit_shifted(&pairs, 1e-6).unwrap();
    let corrector = ActionCorrector::new(source, shifted, 1e-2, 1.0).unwrap();
    let (z, a) = (pairs[0].z.clone(), pairs[0].action.clone());
    c.bench_function("action_correction_step_(20+8)", |b| {
        b.iter(|| corrector.correct(black_box(&z), black_box(&a)))
    });
}

/// One step of the horizon correction (`csa_core::ident::horizon`) at the drive's
/// coordinates' sizes: `z` of 15, actions of 8 (7 free), 6 bounded command entries mapped to
/// the free entries by a fixed linear chart, 13 tracked rows; horizon 5. A deployment's
/// chart adds its own calls (an IK per call in the drive's coordinates) on top: the plan
/// asks it `6·2 + 15 + 5` times.
fn horizon_plan(c: &mut Criterion) {
    use csa_core::ident::horizon::{self, CommandMap};
    let pairs = linear_pairs(15, 8, 400, 5);
    let source = DynamicsModel::fit_source(&pairs, 1e-6).unwrap();
    let shifted = DynamicsModel::fit_shifted(&pairs, 1e-6).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let chart = DMatrix::<f64>::from_fn(7, 6, |_, _| rng.random_range(-0.5..0.5));
    let tracked: Vec<Vec<f64>> = (0..13)
        .map(|_| (0..15).map(|_| rng.random_range(-1.0..1.0)).collect())
        .collect();
    let dynamics_action = |z: &[f64], c: &[f64]| -> Vec<f64> {
        let mut a: Vec<f64> = (0..7)
            .map(|r| z[r] + (0..6).map(|i| chart[(r, i)] * c[i]).sum::<f64>())
            .collect();
        a.push(c[6]);
        a
    };
    let bound = [1.0; 6];
    let map = CommandMap {
        dynamics_action: &dynamics_action,
        bound: &bound,
        tracked: &tracked,
    };
    let corrector = ActionCorrector::with_free(source, shifted, 1e-4, 1.0, 7)
        .unwrap()
        .with_horizon(5)
        .unwrap();
    let z = pairs[0].z.clone();
    let u = [0.9, -0.4, 0.2, 0.1, 0.0, -0.7, 1.0];
    c.bench_function("horizon_plan_step_H5_(15+8)", |b| {
        b.iter(|| horizon::correct(&corrector, black_box(&z), black_box(&u), &map))
    });
}

fn identify_singles(c: &mut Criterion) {
    let spec = ShiftSpec::from_toml_str(
        "[observation.pixel]\ndx = 4.5\n[policy]\nscale = [1.2, 0.8]\nbias = [0.1, 0.0]\n\
         [dynamics]\nactuator_gain = 0.6\n",
    )
    .unwrap();
    let resolved = spec.sample(&mut ChaCha8Rng::seed_from_u64(4)).unwrap();
    let config = IdentifyConfig::default();
    // Pixel probes: with image probes the synthetic renderer, not the fits, dominates (the
    // phase correlation is benchmarked above).
    c.bench_function("identify_singles_reach_world_pixels", |b| {
        b.iter_batched(
            || {
                (
                    ReachWorld::new(resolved.clone(), ObsMode::Pixels, 4),
                    ChaCha8Rng::seed_from_u64(5),
                )
            },
            |(mut world, mut rng)| identify::identify_singles(&mut world, &config, &mut rng),
            BatchSize::SmallInput,
        )
    });
    let mut world = ReachWorld::new(resolved.clone(), ObsMode::Pixels, 4);
    let fits =
        identify::identify_singles(&mut world, &config, &mut ChaCha8Rng::seed_from_u64(5)).unwrap();
    c.bench_function("fewshot_coordinates_reach_world", |b| {
        b.iter_batched(
            || ChaCha8Rng::seed_from_u64(6),
            |mut rng| {
                identify::estimate_coordinates_on(&mut world, Mask::ALL, &fits, &config, &mut rng)
            },
            BatchSize::SmallInput,
        )
    });
}

criterion_group!(
    benches,
    phase_correlation,
    policy_fit,
    dynamics_fit,
    horizon_plan,
    identify_singles
);
criterion_main!(benches);
