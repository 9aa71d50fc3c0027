//! The whole pipeline on the synthetic reaching world: a ShiftSpec, single-factor fits from
//! exact-reset probes, and every arm in closed loop on the held-out mixes.

use csa_core::arms::{self, CommandOrder};
use csa_core::identify::{self, IdentifyConfig};
use csa_core::probe::run_episode;
use csa_core::synthetic::{ObsMode, ReachWorld};
use csa_core::{Arm, CsaError, Factor, Holdout, Mask, ShiftSpec, TrainMask};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

const SPEC: &str = r#"
[observation.pixel]
dx = 7.3
dy = { min = -5.0, max = -4.0 }

[observation.appearance]
brightness = 0.1
contrast = 1.15

[policy]
matrix = [[1.3, 0.2], [-0.1, 0.7]]
bias = [0.12, -0.1]

[dynamics]
actuator_gain = 0.6
object_friction = 1.4
"#;

fn world(spec: &str, mode: ObsMode, seed: u64) -> ReachWorld {
    let spec = ShiftSpec::from_toml_str(spec).unwrap();
    let resolved = spec.sample(&mut ChaCha8Rng::seed_from_u64(seed)).unwrap();
    ReachWorld::new(resolved, mode, seed)
}

fn success_rate(world: &mut ReachWorld, mask: Mask, arm: &Arm) -> f64 {
    world.set_plant_mask(mask);
    let episodes = 6;
    let mut wins = 0;
    for episode in 0..episodes {
        let outcome = run_episode(
            world,
            &mut |_, z| ReachWorld::controller(z),
            &arm.correction,
            episode,
            100,
        )
        .unwrap();
        wins += usize::from(outcome.success);
    }
    wins as f64 / episodes as f64
}

#[test]
fn singles_recover_the_spec_from_image_probes() {
    let mut w = world(SPEC, ObsMode::Images, 3);
    let config = IdentifyConfig::default();
    let fits =
        identify::identify_singles(&mut w, &config, &mut ChaCha8Rng::seed_from_u64(0)).unwrap();
    let obs = fits.generators.single(Factor::Obs).obs;
    let truth = ShiftSpec::from_toml_str(SPEC)
        .unwrap()
        .sample(&mut ChaCha8Rng::seed_from_u64(3))
        .unwrap();
    let pixel = truth.observation.as_ref().unwrap().pixel;
    assert!(
        (obs.translation[0] - pixel[0]).abs() < 0.1,
        "{obs:?} vs {pixel:?}"
    );
    assert!(
        (obs.translation[1] - pixel[1]).abs() < 0.1,
        "{obs:?} vs {pixel:?}"
    );
    // The offset is only as good as the match of window means between the two views: here
    // within 0.1 on a texture of standard deviation about 3.
    for c in 0..3 {
        assert!((obs.appearance.gain[c] - 1.15).abs() < 0.02, "{obs:?}");
        assert!((obs.appearance.offset[c] - 0.1).abs() < 0.1, "{obs:?}");
    }
    let policy = fits.generators.single(Factor::Policy).policy;
    assert!(policy.max_abs_diff(&w.true_remap()) < 1e-6, "{policy:?}");
    assert_eq!(fits.delay.delay, 0);
    // The dynamics single: the fitted action block is 0.6 × the source's.
    let source = &fits.generators.source().dynamics;
    let shifted = fits.generators.single(Factor::Dynamics).dynamics;
    let ratio = shifted.action_block()[(0, 0)] / source.action_block()[(0, 0)];
    assert!((ratio - 0.6).abs() < 1e-3, "{ratio}");
    assert!(fits.dynamics_choice.mix > 0.5, "{:?}", fits.dynamics_choice);
}

#[test]
fn fitting_on_a_held_out_mix_is_impossible() {
    let mut w = world(SPEC, ObsMode::Pixels, 1);
    let config = IdentifyConfig::default();
    for mask in Holdout::HELD_OUT {
        let err = TrainMask::new(mask)
            .and_then(|m| {
                identify::identify_dynamics(&mut w, m, &config, &mut ChaCha8Rng::seed_from_u64(0))
            })
            .unwrap_err();
        assert!(matches!(err, CsaError::HeldOutMask { .. }), "{err:?}");
    }
    // The consistency mix is allowed.
    let m = TrainMask::new(Mask::OBS_POLICY).unwrap();
    assert!(identify::identify_observation(&mut w, m, &config).is_ok());
}

#[test]
fn compose_recovers_every_held_out_mix_in_closed_loop() {
    let mut w = world(SPEC, ObsMode::Pixels, 5);
    let config = IdentifyConfig::default();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let fits = identify::identify_singles(&mut w, &config, &mut rng).unwrap();

    // Sanity of the task: the source controller succeeds without any shift.
    assert_eq!(success_rate(&mut w, Mask::SOURCE, &arms::zero_shot()), 1.0);

    for mask in Holdout::HELD_OUT {
        let zero = success_rate(&mut w, mask, &arms::zero_shot());
        let compose = success_rate(&mut w, mask, &arms::compose(&fits, mask).unwrap());
        assert_eq!(zero, 0.0, "{mask}: zero shot should fail");
        assert_eq!(compose, 1.0, "{mask}: compose should succeed");

        let (best, scores) = arms::best_single(&fits, &mut |arm| {
            Ok::<_, csa_core::CsaError>(success_rate(&mut w, mask, arm))
        })
        .unwrap();
        assert!(
            scores.iter().all(|(_, s)| *s < 1.0),
            "{mask}: a single should not suffice: {scores:?}"
        );
        assert_eq!(best.kind.key(), "best_single");
        let average = success_rate(&mut w, mask, &arms::param_average(&fits).unwrap());
        assert!(average < 1.0, "{mask}: param average should not suffice");

        let estimate =
            identify::estimate_coordinates_on(&mut w, mask, &fits, &config, &mut rng).unwrap();
        for (got, want) in Factor::ALL.map(|f| {
            (
                estimate.theta.get(f),
                if mask.contains(f) { 1.0 } else { 0.0 },
            )
        }) {
            assert!(
                (got - want).abs() < 0.05,
                "{mask}: θ̂ = {:?}",
                estimate.theta
            );
        }
        let fewshot = arms::compose_fewshot(&fits, estimate.theta).unwrap();
        assert_eq!(
            success_rate(&mut w, mask, &fewshot),
            1.0,
            "{mask}: few-shot"
        );

        let oracle = identify::identify_oracle(
            &mut csa_core::Deployment::new(&mut w, mask),
            &config,
            &mut rng,
        )
        .unwrap();
        let oracle = arms::oracle_mixed(&oracle).unwrap();
        assert_eq!(success_rate(&mut w, mask, &oracle), 1.0, "{mask}: oracle");
    }
}

#[test]
fn consistency_mix_agrees_with_composition() {
    let mut w = world(SPEC, ObsMode::Pixels, 2);
    let config = IdentifyConfig::default();
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let fits = identify::identify_singles(&mut w, &config, &mut rng).unwrap();
    let mix = TrainMask::new(Mask::OBS_POLICY).unwrap();
    let fitted = identify::identify_train_mix(&mut w, mix, &fits, &config, &mut rng).unwrap();
    let residual = fits
        .generators
        .consistency(Mask::OBS_POLICY, &fitted)
        .unwrap();
    assert!(residual < 1e-6, "{residual}");
}

const DELAY_SPEC: &str = r#"
[policy]
scale = [1.4, 0.7]
bias = [0.1, -0.08]

[dynamics]
delay = 2
"#;

#[test]
fn ordered_compose_handles_policy_times_delay_where_abelian_compose_does_not() {
    let mut w = world(DELAY_SPEC, ObsMode::Pixels, 4);
    let config = IdentifyConfig::default();
    let fits =
        identify::identify_singles(&mut w, &config, &mut ChaCha8Rng::seed_from_u64(3)).unwrap();
    assert_eq!(fits.delay.delay, 2, "{:?}", fits.delay);
    let mask = Mask::POLICY_DYNAMICS;
    let abelian = success_rate(&mut w, mask, &arms::compose(&fits, mask).unwrap());
    let ordered = success_rate(
        &mut w,
        mask,
        &arms::ordered_compose(&fits, mask, CommandOrder::DynThenPol).unwrap(),
    );
    let zero = success_rate(&mut w, mask, &arms::zero_shot());
    assert_eq!(ordered, 1.0);
    assert!(abelian < ordered, "abelian {abelian} vs ordered {ordered}");
    assert!(zero < ordered);
}

#[test]
fn same_seed_gives_bit_identical_fits() {
    let run = || {
        let mut w = world(SPEC, ObsMode::Pixels, 9);
        let fits = identify::identify_singles(
            &mut w,
            &IdentifyConfig::default(),
            &mut ChaCha8Rng::seed_from_u64(9),
        )
        .unwrap();
        fits.generators
            .operator(Mask::ALL.into())
            .delta()
            .iter()
            .map(|x| x.to_bits())
            .collect::<Vec<u64>>()
    };
    assert_eq!(run(), run());
}

#[test]
fn few_shot_transitions_without_a_remap_probe_are_refused() {
    let mut w = world(SPEC, ObsMode::Pixels, 2);
    let config = IdentifyConfig::default();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let fits = identify::identify_singles(&mut w, &config, &mut rng).unwrap();
    let few = IdentifyConfig {
        n_fewshot_sequences: 0,
        ..config
    };
    let err =
        identify::estimate_coordinates_on(&mut w, Mask::ALL, &fits, &few, &mut rng).unwrap_err();
    assert!(
        matches!(err, CsaError::InvalidArgument { ref name, .. } if name == "n_fewshot_sequences"),
        "{err:?}"
    );
}

const STRESS_SPEC: &str = r#"
[observation.pixel]
dx = 6.0
dy = -4.0

[policy]
matrix = [[0.0, -1.0], [1.0, 0.0]]
bias = [0.05, 0.0]

[dynamics]
delay = 2
"#;

/// The open-loop commutator stress on the synthetic world: replayed on the same recorded
/// source reaches, the two orders of obs∘policy send the same commands bit for bit, and the
/// two orders of policy × delay do not (the pol→dyn lead rolls its model with inverted
/// commands); in closed loop the delay-aware order reaches and the other does not.
#[test]
fn the_orders_commute_for_obs_and_policy_and_not_for_policy_and_delay() {
    use csa_core::ClosedLoopPlant;
    use csa_core::ordered::{command_distance, open_loop_commands};
    let mut w = world(STRESS_SPEC, ObsMode::Pixels, 5);
    let config = IdentifyConfig::default();
    let fits =
        identify::identify_singles(&mut w, &config, &mut ChaCha8Rng::seed_from_u64(5)).unwrap();
    assert_eq!(fits.delay.delay, 2);
    // Record source reaches.
    w.set_plant_mask(Mask::SOURCE);
    let mut recorded = Vec::new();
    for episode in 0..3 {
        w.reset(episode).unwrap();
        for _ in 0..20 {
            let (z, ()) = w.perceive(&csa_core::ObsCorrection::identity()).unwrap();
            w.step(&ReachWorld::controller(&z)).unwrap();
            recorded.push(z);
        }
    }
    let shift = [6.0, -4.0];
    let distance = |mask: Mask| {
        let [a, b] = [CommandOrder::DynThenPol, CommandOrder::PolThenDyn].map(|order| {
            let arm = arms::ordered_compose(&fits, mask, order).unwrap();
            // What the mix's perception shows of a recorded state, then the correction.
            let mut perceive = |t: usize, obs: &csa_core::ObsCorrection| {
                let z: &Vec<f64> = &recorded[t];
                let d = if mask.contains(Factor::Obs) {
                    shift
                } else {
                    [0.0, 0.0]
                };
                let px = obs.correct_pixel([100.0 * z[2] + d[0], 100.0 * z[3] + d[1]]);
                Ok::<_, CsaError>((vec![z[0], z[1], px[0] / 100.0, px[1] / 100.0], ()))
            };
            open_loop_commands(
                recorded.len(),
                &mut perceive,
                &mut |_, _, _| Ok(None),
                &mut |_, z| ReachWorld::controller(z),
                &arm.correction,
                &csa_core::CommandChart,
            )
            .unwrap()
        });
        command_distance(&a, &b)
    };
    let commuting = distance(Mask::OBS_POLICY);
    assert!(commuting.is_zero(), "{commuting:?}");
    let delayed = distance(Mask::POLICY_DYNAMICS);
    assert!(delayed.mean_command_l2 > 0.05, "{delayed:?}");

    let mask = Mask::POLICY_DYNAMICS;
    let dyn_pol = success_rate(
        &mut w,
        mask,
        &arms::ordered_compose(&fits, mask, CommandOrder::DynThenPol).unwrap(),
    );
    let pol_dyn = success_rate(
        &mut w,
        mask,
        &arms::ordered_compose(&fits, mask, CommandOrder::PolThenDyn).unwrap(),
    );
    assert_eq!(dyn_pol, 1.0);
    assert!(pol_dyn < dyn_pol, "pol→dyn {pol_dyn}");
}

/// Each factor's single fitted on its own stream, gathered into the generators.
fn family_fits(
    w: &mut ReachWorld,
    factors: &[Factor],
    config: &IdentifyConfig,
) -> csa_core::SingleFits {
    let singles = factors
        .iter()
        .map(|&f| {
            let mut rng = ChaCha8Rng::seed_from_u64(10 + f as u64);
            identify::identify_single(w, f, config, &mut rng).map(|s| (f, s))
        })
        .collect::<Result<Vec<_>, _>>()
        .unwrap();
    identify::assemble_singles(w, config, singles).unwrap()
}

/// Two families of one module as separate factors: the drive's gain and the object's
/// friction each fitted on its own single, their generators added in the dynamics block.
/// In the reaching world the gain scales the action block and the friction adds a constant
/// drift, two different entries of the linear model, so the composed model is the mixed
/// deployment's: compose solves every mix, and the few-shot coordinates find each factor.
#[test]
fn families_of_one_module_compose_where_their_generators_are_additive() {
    let spec = r#"
[observation.pixel]
dx = 7.3
dy = -4.5

[dynamics]
actuator_gain = 0.6
object_friction = 1.4
"#;
    let mut w = world(spec, ObsMode::Pixels, 5);
    let config = IdentifyConfig::default();
    let factors = [Factor::Pixel, Factor::Gain, Factor::Friction];
    let fits = family_fits(&mut w, &factors, &config);
    assert_eq!(fits.generators.factors(), factors);
    let set = csa_core::FactorSet::new(factors.to_vec()).unwrap();
    for mask in set.mixes() {
        assert!(TrainMask::new(mask).is_err(), "{mask} is held out");
        let zero = success_rate(&mut w, mask, &arms::zero_shot());
        let compose = success_rate(&mut w, mask, &arms::compose(&fits, mask).unwrap());
        assert!(zero < 1.0, "{mask}: zero shot {zero}");
        assert_eq!(compose, 1.0, "{mask}");
        let mut rng = ChaCha8Rng::seed_from_u64(99);
        let estimate =
            identify::estimate_coordinates_on(&mut w, mask, &fits, &config, &mut rng).unwrap();
        for f in factors {
            let want = if mask.contains(f) { 1.0 } else { 0.0 };
            assert!(
                (estimate.theta.get(f) - want).abs() < 0.1,
                "{mask}: θ̂_{f} = {}",
                estimate.theta.get(f)
            );
        }
    }
}

/// Where two families of a module act multiplicatively, additive generators cannot be
/// exact: the reaching world's action gain is `gain / mass`, so with gain ×0.6 and mass ×1.5
/// the mixed deployment's action block is 0.4 of the source's while the sum of the two
/// singles' generators gives `1 + (0.6 − 1) + (1/1.5 − 1) ≈ 0.27`. The composed model is off
/// by that, which a closed loop or an oracle comparison then has to show.
#[test]
fn families_that_multiply_compose_with_a_measurable_error() {
    let spec = r#"
[dynamics]
actuator_gain = 0.6
object_mass = 1.5
"#;
    let mut w = world(spec, ObsMode::Pixels, 5);
    let config = IdentifyConfig::default();
    let fits = family_fits(&mut w, &[Factor::Gain, Factor::Mass], &config);
    let both = Mask::of(&[Factor::Gain, Factor::Mass]);
    let source = fits.generators.source().dynamics.action_block()[(0, 0)];
    let composed = fits.generators.phi(both.into()).dynamics.action_block()[(0, 0)];
    let ratio = composed / source;
    assert!((ratio - (0.6 + 1.0 / 1.5 - 1.0)).abs() < 1e-2, "{ratio}");
    assert!((ratio - 0.4).abs() > 0.1, "{ratio}");
}

/// A simulator lead (`identify.simulator_lead`) is stepped by the plant: on a plant that
/// has no source simulator the closed loop refuses it by name, and so does a caller that
/// asks the correction itself for the led state.
#[test]
fn a_simulator_lead_on_a_plant_without_a_source_simulator_is_refused_by_name() {
    use csa_core::arms::DelayLead;
    use csa_core::identify::LeadModel;
    let mut w = world(SPEC, ObsMode::Pixels, 1);
    let mut correction = csa_core::Correction::identity();
    correction.delay_lead = Some(DelayLead {
        steps: 2,
        model: LeadModel::Simulator,
    });
    assert!(correction.simulates_lead());
    let err = run_episode(
        &mut w,
        &mut |_, z| ReachWorld::controller(z),
        &correction,
        0,
        10,
    )
    .unwrap_err();
    assert!(err.to_string().contains("identify.simulator_lead"), "{err}");
    let episode = correction.start_episode();
    let err = correction.lead_state(&episode, &[0.0; 4]).unwrap_err();
    assert!(err.to_string().contains("identify.simulator_lead"), "{err}");
}
