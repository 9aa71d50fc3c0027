//! The simulator side of CSA for the state protocols: exact-reset probes over a task's
//! deployments ([`TaskProbes`], a `csa_core::ProbeSource`) and closed-loop episodes of the
//! scripted solver with a correction deployed ([`run_episode`]).
//!
//! By job: `space` (command spaces and the state `z`), `probes` (the probe source), `plant`
//! (closed-loop episodes), `record` (recordings and open-loop commands).

mod plant;
mod probes;
mod record;
mod space;

pub use plant::*;
pub use probes::*;
pub use record::*;
pub use space::*;

#[cfg(test)]
mod tests {
    use super::space::{TCP_DIM, joints_of};
    use super::*;
    use std::sync::Arc;

    use csa_core::mask::Mask;
    use csa_core::probe::{DynamicsChart, DynamicsCoords, ProbeSource};
    use csa_core::{Correction, ResolvedSpec};
    use rand::Rng;
    use std::f64::consts::PI;
    use tasks::controller::{EE_POS_LIMIT, EE_ROT_LIMIT};
    use tasks::kinematics::ARM_DOF;
    use tasks::{ControlMode, EnvOptions, ShiftedEnv};

    /// The yaw entry of `z` is used as a linear coordinate; along the solvers' trajectories
    /// it must stay clear of the ±π wrap.
    #[test]
    fn the_yaw_in_z_does_not_wrap_along_solver_trajectories() {
        for task in ["StackCube-v1", "PickCube-v1", "PushCube-v1"] {
            let mut env = ShiftedEnv::make(task, EnvOptions::default(), &source_spec()).unwrap();
            let mut widest: f64 = 0.0;
            for seed in 0..16 {
                let mut solver = env.env().solver();
                let mut state = env.reset(seed).unwrap();
                let home = flatten(&state)[5];
                for _ in 0..env.env().entry().solver_budget {
                    let yaw = flatten(&state)[5];
                    assert!(
                        yaw.abs() < PI - 0.3,
                        "{task} seed {seed}: yaw {yaw} near the wrap"
                    );
                    widest = widest.max((yaw - home).abs());
                    let (outcome, _) = env.step(&solver.act(&state)).unwrap();
                    state = env.true_state();
                    if outcome.terminated {
                        break;
                    }
                }
            }
            eprintln!("{task}: yaw within {widest:.2} rad of home");
        }
    }

    /// A tracking probe (`ProbeSource::track`) steps the source through its own next
    /// commands and the deployment through the corrected ones: with no shift and no
    /// correction the two stay bit-identical, under the gain single they part, and a state
    /// with too few commands after it has no probe.
    #[test]
    fn a_tracking_probe_follows_the_source_commands_in_both_simulations() {
        let mut probes = stack_probes(0.9, 0, 3);
        let mut uncorrected = |_: &dyn DynamicsChart, _: &[f64], u: &[f64]| u.to_vec();
        let state = 2;
        let unshifted = probes
            .track(state, 5, &mut uncorrected, Mask::SOURCE)
            .unwrap()
            .unwrap();
        assert_eq!(unshifted.source.len(), 5);
        assert_eq!(unshifted.source, unshifted.shifted);
        let shifted = probes
            .track(state, 5, &mut uncorrected, Mask::DYNAMICS)
            .unwrap()
            .unwrap();
        assert_eq!(shifted.source, unshifted.source);
        assert_ne!(shifted.shifted, shifted.source);
        let last = probes.n_states() - 1;
        let beyond = probes.track(last, TRACKED_COMMANDS, &mut uncorrected, Mask::DYNAMICS);
        assert!(beyond.unwrap().is_none());
    }

    /// StackCube probes along one source episode (every `every`-th state), under a
    /// dynamics single with this gain and delay.
    fn stack_probes(gain: f64, delay: usize, every: usize) -> TaskProbes {
        let options = EnvOptions {
            control_mode: ControlMode::PdEeDeltaPose,
            ..EnvOptions::default()
        };
        let scene = Arc::new(
            tasks::task_entry("StackCube-v1")
                .unwrap()
                .load_model()
                .unwrap(),
        );
        let spec = ResolvedSpec {
            dynamics: Some(csa_core::spec::ResolvedDynamics {
                object_mass: 1.0,
                object_friction: 1.0,
                joint_damping: 1.0,
                actuator_gain: gain,
                delay,
            }),
            ..source_spec()
        };
        TaskProbes::collect("StackCube-v1", scene, options, &spec, &[5], every, 0.1).unwrap()
    }

    /// Validation steps use `step_shifted`, which steps only the deployment; it must give
    /// the same bits as the pair's shifted half, whatever was probed before, and with a
    /// delay-aligned lag too.
    #[test]
    fn a_shifted_only_step_equals_the_pairs_shifted_half() {
        let command = [0.3, -0.2, 0.1, 0.0, 0.05, 0.0, 1.0];
        for (delay, lag) in [(0, 0), (2, 2)] {
            let mut probes = stack_probes(0.97, delay, 10);
            for state in [3, 0, 3] {
                let pair = probes
                    .step_pair_commanded(state, &command, &command, lag, Mask::DYNAMICS)
                    .unwrap();
                let alone = probes
                    .step_shifted(state, &command, lag, Mask::DYNAMICS)
                    .unwrap();
                assert_eq!(alone, pair.z_next_shifted, "delay {delay}, state {state}");
            }
        }
    }

    /// The delay is read from command sequences sent from restored probe states, whose
    /// queues hold the solver's earlier commands; it comes out exact on the task.
    #[test]
    fn the_delay_is_identified_on_the_task_for_one_to_three_steps() {
        use csa_core::identify::{IdentifyConfig, identify_dynamics};
        use csa_core::{Factor, TrainMask};
        use rand::SeedableRng;
        for k in 1..=3 {
            let mut probes = stack_probes(1.0, k, 6);
            let config = IdentifyConfig {
                n_transition_probes: 16,
                ..IdentifyConfig::default()
            };
            let fit = identify_dynamics(
                &mut probes,
                TrainMask::single(Factor::Dynamics),
                &config,
                &mut rand_chacha::ChaCha8Rng::seed_from_u64(k as u64),
            )
            .unwrap();
            assert_eq!(fit.delay.delay, k, "{:?}", fit.delay);
            assert!(fit.lead_model.is_some(), "a delay gets a lead model");
        }
    }

    /// The simulator lead (`identify.simulator_lead`) leads the objects, not only the TCP:
    /// on PushCube under a delay of 2 alone, the source simulator restored at what the
    /// deployment perceives (each object at rest) and stepped through the commands in
    /// flight puts the cube close to where the deployment will have it when the command
    /// executes, where the unled cube is two centimetres off during the push; and the
    /// solver, acting on that led state, pushes the cube home.
    ///
    /// Measured (`cargo test -p eval --lib simulator_lead -- --nocapture`): worst led cube
    /// error 1.39 and 0.50 mm on seeds 0 and 1, unled 19.8 and 19.3 mm, led TCP 0.18 mm
    /// at most (the objects put at rest are the only difference from the deployment). The
    /// bounds, 3 mm and a fifth of the unled error, leave twice the worst measured.
    #[test]
    fn a_simulator_lead_leads_the_cube_the_tcp_is_about_to_push() {
        let options = EnvOptions {
            control_mode: ControlMode::PdEeDeltaPose,
            ..EnvOptions::default()
        };
        let spec = ResolvedSpec {
            dynamics: Some(csa_core::spec::ResolvedDynamics {
                object_mass: 1.0,
                object_friction: 1.0,
                joint_damping: 1.0,
                actuator_gain: 1.0,
                delay: 2,
            }),
            ..source_spec()
        };
        let mut env = ShiftedEnv::make("PushCube-v1", options.clone(), &spec).unwrap();
        let mut ahead = ShiftedEnv::make("PushCube-v1", options, &spec).unwrap();
        let mut perception = crate::perception::StatePerception;
        let mut source_lead = SourceLead::default();
        let distance =
            |a: [f64; 3], b: [f64; 3]| (0..3).map(|i| (a[i] - b[i]).powi(2)).sum::<f64>().sqrt();
        for seed in 0..2 {
            let mut solver = env.env().solver();
            let mut state = env.reset(seed).unwrap();
            ahead.reset(seed).unwrap();
            let (mut led_cube, mut unled_cube, mut led_tcp) = (0.0f64, 0.0f64, 0.0f64);
            let mut success = false;
            for _ in 0..env.env().entry().solver_budget {
                // Where the deployment will be when the next command executes.
                let now = env.capture();
                ahead.restore_deployment(&now).unwrap();
                for _ in 0..2 {
                    ahead.step(&[0.0; 7]).unwrap();
                }
                let truth = ahead.true_state();
                let mut plant = TaskPlant {
                    env: &mut env,
                    space: CommandSpace::Tcp,
                    coords: DynamicsCoords::Command,
                    perception: &mut perception,
                    diverged: None,
                    record: None,
                    raw: None,
                    noise: 0.0,
                    noise_rng: None,
                    source_lead: std::mem::take(&mut source_lead),
                };
                let (z, led) = csa_core::probe::ClosedLoopPlant::simulate_lead(
                    &mut plant,
                    &state,
                    &now.in_flight,
                )
                .unwrap()
                .unwrap();
                source_lead = std::mem::take(&mut plant.source_lead);
                assert_eq!(z, flatten(&led));
                led_cube = led_cube.max(distance(led.objects[0].pos, truth.objects[0].pos));
                unled_cube = unled_cube.max(distance(state.objects[0].pos, truth.objects[0].pos));
                led_tcp = led_tcp.max(distance(led.tcp_pos, truth.tcp_pos));
                let (outcome, _) = env.step(&solver.act(&led)).unwrap();
                state = env.true_state();
                if outcome.terminated {
                    success = outcome.evaluation.success;
                    break;
                }
            }
            eprintln!(
                "seed {seed}: led cube within {:.3} mm, unled {:.2} mm, led TCP {:.4} mm",
                1e3 * led_cube,
                1e3 * unled_cube,
                1e3 * led_tcp
            );
            assert!(
                led_cube < 3e-3 && led_cube < 0.2 * unled_cube,
                "seed {seed}"
            );
            assert!(led_tcp < 1e-3, "seed {seed}: led TCP {led_tcp} m off");
            assert!(
                success,
                "seed {seed}: the led solver did not push the cube home"
            );
        }
    }

    /// A direct lead is fitted for the whole prediction through the commands in flight
    /// (`identify.direct_lead`); on fresh noise draws of the windows, its TCP prediction
    /// beats the one-step lead model rolled through the same commands.
    ///
    /// Measured (`cargo test -p eval --lib direct_lead -- --nocapture`, StackCube episode 5,
    /// delay 3, 13 windows): direct 1.38 mm, rolled 20.49 mm. The bound, half the rolled
    /// model's error, leaves room for another probe episode and fails if the direct fit
    /// stops predicting through the whole window.
    #[test]
    fn a_direct_lead_predicts_through_the_commands_in_flight_better_than_a_rolled_one() {
        use csa_core::identify::{IdentifyConfig, identify_dynamics};
        use csa_core::{Factor, TrainMask};
        use rand::SeedableRng;
        let mut probes = stack_probes(1.0, 3, 3);
        let mut fit = |direct_lead| {
            let config = IdentifyConfig {
                n_transition_probes: 32,
                direct_lead,
                ..IdentifyConfig::default()
            };
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
            identify_dynamics(
                &mut probes,
                TrainMask::single(Factor::Dynamics),
                &config,
                &mut rng,
            )
            .unwrap()
            .lead_model
            .expect("a delay gets a lead model")
        };
        let (
            csa_core::identify::LeadModel::Direct(direct),
            csa_core::identify::LeadModel::Rolled(rolled),
        ) = (fit(true), fit(false))
        else {
            panic!("direct_lead chooses the direct form, its absence the rolled one");
        };
        assert_eq!(direct.action_dim(), 3 * 7);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(99);
        let tcp = |a: &[f64], b: &[f64]| (0..3).map(|i| (a[i] - b[i]).powi(2)).sum::<f64>().sqrt();
        let (mut e_direct, mut e_rolled, mut n) = (0.0, 0.0, 0);
        for s in 0..probes.n_states() {
            let Some(w) = probes.lead_window(s, 3, &mut rng).unwrap() else {
                continue;
            };
            e_direct += tcp(&direct.predict(&w.z, &w.action), &w.z_next_source);
            let mut z = w.z.clone();
            for a in w.action.chunks(7) {
                z = rolled.predict(&z, a);
            }
            e_rolled += tcp(&z, &w.z_next_source);
            n += 1;
        }
        let n = f64::from(n);
        eprintln!(
            "mean TCP error over 3 commands in flight: direct {:.2} mm, rolled {:.2} mm ({n} windows)",
            1e3 * e_direct / n,
            1e3 * e_rolled / n
        );
        assert!(n >= 10.0);
        assert!(
            e_direct < 0.5 * e_rolled,
            "direct {e_direct}, rolled {e_rolled}"
        );
    }

    /// PegInsertionSide probes in `pd_joint_pos` (joint space) along one source episode,
    /// under a spec with `policy` and `gain`.
    fn peg_joint_probes(
        policy: Option<csa_core::ident::policy::PolicyRemap>,
        gain: f64,
    ) -> TaskProbes {
        let options = EnvOptions {
            control_mode: ControlMode::PdJointPos,
            ..EnvOptions::default()
        };
        let task = "PegInsertionSide-v1";
        let scene = Arc::new(tasks::task_entry(task).unwrap().load_model().unwrap());
        let spec = ResolvedSpec {
            policy,
            dynamics: Some(csa_core::spec::ResolvedDynamics {
                object_mass: 1.0,
                object_friction: 1.0,
                joint_damping: 1.0,
                actuator_gain: gain,
                delay: 0,
            }),
            ..source_spec()
        };
        TaskProbes::collect(task, scene, options, &spec, &[2], 3, 0.05).unwrap()
    }

    /// In `pd_joint_pos` the probes work in joint space: `z` is the joint state, and the
    /// policy fit recovers a remap of the seven joint targets exactly (it is noise-free).
    #[test]
    fn joint_space_probes_recover_a_joint_target_remap() {
        use csa_core::ident::policy::InterfaceFit;
        use csa_core::identify::{IdentifyConfig, identify_policy};
        use csa_core::{Factor, TrainMask};
        use rand::SeedableRng;
        let mut a = nalgebra::DMatrix::<f64>::identity(ARM_DOF, ARM_DOF);
        a[(0, 0)] = -1.0;
        a[(3, 1)] = 0.2;
        let b = nalgebra::DVector::from_vec(vec![0.0, 0.1, 0.0, -0.1, 0.0, 0.1, 0.0]);
        let truth = csa_core::ident::policy::PolicyRemap { a, b };
        let mut probes = peg_joint_probes(Some(truth.clone()), 1.0);
        assert_eq!(probes.state_dim(), JOINT_STATE_DIM);
        assert_eq!((probes.arm_dim(), probes.corrected_dim()), (7, 7));
        assert_eq!(probes.action_dim(), 8);
        let (InterfaceFit { remap: fit, .. }, delay) = identify_policy(
            &mut probes,
            TrainMask::single(Factor::Policy),
            &IdentifyConfig::default(),
            &mut rand_chacha::ChaCha8Rng::seed_from_u64(1),
        )
        .unwrap();
        assert_eq!(delay.delay, 0);
        assert_eq!(fit.dim(), ARM_DOF);
        let worst = (&fit.a - &truth.a)
            .abs()
            .max()
            .max((&fit.b - &truth.b).abs().max());
        assert!(worst < 1e-9, "remap recovered to {worst:e}");
    }

    /// A drive-gain error in joint space: the exact inverse sends each joint target over
    /// the gain (`eval::ceiling`'s argument with the IK left out). The fitted dynamics
    /// single's correction of the solver's own commands at the probe states lands much
    /// nearer to it than the uncorrected command.
    #[test]
    fn a_joint_space_gain_error_is_corrected_toward_the_exact_inverse() {
        use csa_core::ident::dynamics::ActionCorrector;
        use csa_core::identify::{IdentifyConfig, identify_dynamics};
        use csa_core::{Factor, TrainMask};
        use rand::SeedableRng;
        let gain = 0.9875;
        let mut probes = peg_joint_probes(None, gain);
        let fit = identify_dynamics(
            &mut probes,
            TrainMask::single(Factor::Dynamics),
            &IdentifyConfig {
                n_transition_probes: 128,
                // As the joint-space protocols must (no delay is estimated there).
                max_delay: 0,
                ..IdentifyConfig::default()
            },
            &mut rand_chacha::ChaCha8Rng::seed_from_u64(2),
        )
        .unwrap();
        let corrector = ActionCorrector::with_free(
            fit.source,
            fit.shifted,
            fit.choice.ridge,
            fit.choice.mix,
            ARM_DOF,
        )
        .unwrap();
        let (mut need, mut gap) = (0.0, 0.0);
        for s in 0..probes.n_states() {
            let a = probes.nominal_action(s);
            let z = flatten_joints(&{
                probes.restore_both(s, Mask::DYNAMICS).unwrap();
                probes.source.true_state()
            });
            let ours = corrector.correct(&z, &a);
            for i in 0..ARM_DOF {
                need += (a[i] / gain - a[i]).abs();
                gap += (a[i] / gain - ours[i]).abs();
            }
            assert_eq!(
                ours[ARM_DOF], a[ARM_DOF],
                "the gripper entry passes through"
            );
        }
        eprintln!("|exact - a| {need:.4}, |exact - ours| {gap:.4} (summed over states, joints)");
        // Measured: gap 0.128 against need 2.287, a ratio of 0.056 (`cargo test --release -p
        // eval --lib a_joint_space_gain -- --nocapture`). The bound is 0.2: a fit that
        // removed less than 80% of the needed correction would not pass the singles.
        assert!(gap < 0.2 * need, "gap {gap} against need {need}");

        // In closed loop, through the plant's own `z`: the shift alone fails an episode
        // the correction inserts (episode 2, the probes' own, is one the source solves).
        let correction = Correction {
            dynamics: Some(corrector),
            ..Correction::identity()
        };
        let deployed = probes.deployment(Mask::DYNAMICS).unwrap();
        let zero = run_episode(deployed, &Correction::identity(), 2).unwrap();
        let ours = run_episode(deployed, &correction, 2).unwrap();
        assert!(!zero.success, "the gain error alone fails: {zero:?}");
        assert!(ours.success, "the correction inserts the peg: {ours:?}");
        assert!(ours.mean_action_correction > 0.0);
    }

    /// PushCube probes with a drive-gain error, in the drive's coordinates.
    fn push_drive_probes(gain: f64) -> TaskProbes {
        let options = EnvOptions {
            control_mode: ControlMode::PdEeDeltaPose,
            ..EnvOptions::default()
        };
        let task = "PushCube-v1";
        let scene = Arc::new(tasks::task_entry(task).unwrap().load_model().unwrap());
        let spec = ResolvedSpec {
            dynamics: Some(csa_core::spec::ResolvedDynamics {
                object_mass: 1.0,
                object_friction: 1.0,
                joint_damping: 1.0,
                actuator_gain: gain,
                delay: 0,
            }),
            ..source_spec()
        };
        TaskProbes::collect(task, scene, options, &spec, &[1, 2], 3, 0.1)
            .unwrap()
            .in_coords(DynamicsCoords::Drive)
    }

    /// In the drive's coordinates a TCP command becomes the joint targets the controller's
    /// IK makes of it, and a joint target goes back to the TCP delta that asks for it: the
    /// round trip returns the command (as the controller clips it), the gripper entry
    /// untouched, and the probes' `z` is the joint state.
    #[test]
    fn the_drive_chart_maps_a_tcp_command_to_joint_targets_and_back() {
        use rand::SeedableRng;
        let mut probes = push_drive_probes(1.0);
        assert_eq!(probes.state_dim(), JOINT_STATE_DIM);
        assert_eq!(
            (probes.arm_dim(), probes.corrected_dim()),
            (ARM_DIM, ARM_DOF)
        );
        assert_eq!(probes.dynamics_coords(), DynamicsCoords::Drive);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let (mut worst_p, mut worst_r) = (0.0f64, 0.0f64);
        for s in (0..probes.n_states()).step_by(4) {
            probes.restore_both(s, Mask::DYNAMICS).unwrap();
            let z = flatten_joints(&probes.source.true_state());
            let command: Vec<f64> = (0..7).map(|_| rng.random_range(-1.2..1.2)).collect();
            let action = probes.dynamics_action(&z, &command);
            assert_eq!(action.len(), ARM_DOF + 1);
            assert_eq!(action[ARM_DOF], command[6].clamp(-1.0, 1.0));
            let back = probes.command_of(&z, &action);
            let (dp, dr) = tasks::controller::ee_delta(&command);
            for i in 0..3 {
                worst_p = worst_p.max((back[i] - dp[i] / EE_POS_LIMIT).abs());
                worst_r = worst_r.max((back[i + 3] - dr[i] / EE_ROT_LIMIT).abs());
            }
            assert_eq!(back[6], action[ARM_DOF]);
        }
        eprintln!(
            "worst round-trip error {worst_p:e} position, {worst_r:e} rotation (in units of the bound)"
        );
        // Measured: 1.4e-4 in position and 6.1e-4 in rotation, i.e. 0.014 mm and 0.06 mrad
        // (`cargo test --release -p eval --lib the_drive_chart -- --nocapture`), on commands
        // up to the bound and past it, clipped as the controller clips them. The IK stops
        // within 0.1 mm and 1 mrad of its target (1e-3 and 1e-2 in these units), so those
        // are the bounds: far below the centimetres a gain correction moves.
        assert!(worst_p < 1e-3, "position round trip off by {worst_p}");
        assert!(worst_r < 1e-2, "rotation round trip off by {worst_r}");
    }

    /// The TCP delta between two joint configurations is along the robot root's axes, as the
    /// controller reads its command: with the base turned 90° about z, the joint targets the
    /// controller makes of a command give that command back, where the world-axis pose
    /// error would swap and flip its x and y entries.
    #[test]
    fn the_tcp_delta_between_joint_configurations_is_in_the_roots_axes() {
        use nalgebra::{Isometry3, Vector3};
        use tasks::controller::Controller;
        let base = Isometry3::new(Vector3::new(-0.615, 0.2, 0.0), Vector3::z() * (PI / 2.0));
        let chain = tasks::kinematics::ArmChain::panda(base);
        let mut controller = Controller::new(ControlMode::PdEeDeltaPose, chain.clone());
        let q = joints_of(&tasks::RobotVariant::Panda.rest_qpos());
        let command = [0.6, -0.3, 0.4, 0.2, -0.1, 0.3, 1.0];
        let target = controller.targets(&command, &q).unwrap().arm;
        let delta = tcp_delta_between(&chain, &target, &q);
        for i in 0..6 {
            // The IK's tolerance in these units (see the round trip above): 1e-3 and 1e-2.
            let tolerance = if i < 3 { 1e-3 } else { 1e-2 };
            assert!(
                (delta[i] - command[i]).abs() < tolerance,
                "entry {i}: {} against {}",
                delta[i],
                command[i]
            );
        }
    }

    /// A drive-gain error on PushCube at ×0.95, where revision 5's TCP-state model corrects
    /// a third of the episodes (`docs/CSA_RESIDUAL.md`): fitted in the drive's coordinates,
    /// the dynamics single's command lands much nearer the exact inverse (`eval::ceiling`)
    /// than the uncorrected command, and in closed loop it pushes the cube where the shift
    /// alone fails.
    #[test]
    fn in_drive_coordinates_a_tcp_gain_error_is_corrected_toward_the_exact_inverse() {
        use csa_core::identify::{IdentifyConfig, identify_singles};
        use rand::SeedableRng;
        let gain = 0.95;
        let mut probes = push_drive_probes(gain);
        let fits = identify_singles(
            &mut probes,
            &IdentifyConfig {
                max_delay: 0,
                ..IdentifyConfig::default()
            },
            &mut rand_chacha::ChaCha8Rng::seed_from_u64(2),
        )
        .unwrap();
        let correction = csa_core::arms::single(&fits, csa_core::Factor::Dynamics)
            .unwrap()
            .correction;
        assert_eq!(correction.coords, DynamicsCoords::Drive);
        let (mut need, mut gap) = (0.0, 0.0);
        for s in 0..probes.n_states() {
            let a = probes.nominal_action(s);
            probes.restore_both(s, Mask::DYNAMICS).unwrap();
            let state = probes.source.true_state();
            let z = flatten_joints(&state);
            let deployed = probes.deployment(Mask::DYNAMICS).unwrap();
            let exact = crate::ceiling::exact_inverse(deployed, &state, &a, gain, 1.0).unwrap();
            let ours = correction
                .step(&mut correction.start_episode(), &z, &a, &probes)
                .command;
            for i in 0..CORRECTED_DIM {
                need += (exact.action[i] - a[i].clamp(-1.0, 1.0)).abs();
                gap += (exact.action[i] - ours[i]).abs();
            }
            assert_eq!(ours[6], a[6], "the gripper entry passes through");
        }
        eprintln!("|exact - a| {need:.4}, |exact - ours| {gap:.4} (summed over states, entries)");
        // Measured: gap 2.15 against need 32.2, a ratio of 0.067 (`cargo test --release -p
        // eval --lib in_drive_coordinates -- --nocapture`). The bound is 0.2, as in joint
        // space: a fit that removed less than 80% of the needed correction would not pass
        // the singles.
        assert!(gap < 0.2 * need, "gap {gap} against need {need}");

        let deployed = probes.deployment(Mask::DYNAMICS).unwrap();
        let episode = 2;
        let zero = run_episode(deployed, &Correction::identity(), episode).unwrap();
        let ours = run_episode(deployed, &correction, episode).unwrap();
        assert!(!zero.success, "the gain error alone fails: {zero:?}");
        assert!(ours.success, "the correction pushes the cube: {ours:?}");
        assert!(ours.mean_action_correction > 0.0);
    }

    #[test]
    fn unflatten_writes_back_what_flatten_reads() {
        let mut env =
            ShiftedEnv::make("StackCube-v1", EnvOptions::default(), &source_spec()).unwrap();
        let state = env.reset(3).unwrap();
        let z = flatten(&state);
        assert_eq!(z.len(), STATE_DIM);
        // A small move of every entry: position, tilt, yaw, gripper, velocity.
        let moved: Vec<f64> = z.iter().map(|x| x + 0.01).collect();
        let back = unflatten(&state, &moved);
        let again = flatten(&back);
        for i in 0..STATE_DIM {
            // Tilt and yaw are matched to first order (the shortest arc after the yaw turn
            // moves the yaw by a product of small angles).
            let tolerance = if (3..TCP_DIM).contains(&i) {
                1e-3
            } else {
                1e-12
            };
            assert!(
                (again[i] - moved[i]).abs() < tolerance,
                "entry {i}: {} vs {}",
                again[i],
                moved[i]
            );
        }
        // Unmoved, it is the state itself.
        let same = flatten(&unflatten(&state, &z));
        for i in 0..STATE_DIM {
            assert!((same[i] - z[i]).abs() < 1e-12, "entry {i}");
        }
        assert_eq!(back.arm_qpos, state.arm_qpos);
        assert_eq!(back.objects, state.objects);
    }

    /// The velocity entries are the TCP's motion over one step at its current speed: after
    /// a move, they match the measured displacement over the next step to first order.
    #[test]
    fn the_velocity_entries_predict_the_next_displacement() {
        let options = EnvOptions {
            control_mode: ControlMode::PdEeDeltaPose,
            ..EnvOptions::default()
        };
        let mut env = ShiftedEnv::make("StackCube-v1", options, &source_spec()).unwrap();
        env.reset(1).unwrap();
        // Steady moves along +x, well inside the arm's reach.
        let action = [0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0];
        for _ in 0..2 {
            env.step(&action).unwrap();
        }
        let z = flatten(&env.true_state());
        env.step(&action).unwrap();
        let next = flatten(&env.true_state());
        let (predicted, moved) = (z[TCP_DIM + 1], next[0] - z[0]);
        assert!(predicted > 0.005, "the TCP moves along +x: {predicted}");
        assert!(
            (predicted - moved).abs() < 0.5 * moved.abs(),
            "{predicted} vs {moved}"
        );
    }
}
