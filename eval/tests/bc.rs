//! Behaviour cloning in the closed loop: the phase rule against the FSM, demonstrations and
//! their labels, a policy that drives PickCube, and the target-mix finetune kept out of the
//! decision.

use std::collections::BTreeMap;

use csa_core::{ArmKind, Correction};
use eval::bc::{self, BcController, COMMAND, FEATURES, PHASES};
use eval::deploy::{Recording, Scripted, record_episode, source_spec};
use eval::perception::StatePerception;
use eval::rules::{ComposeVsOracle, DecisionRule};
use models::{Architecture, Policy, TrainConfig};
use tasks::solver::Phase;
use tasks::{ControlMode, EnvOptions, ShiftedEnv};

const TASK: &str = "PickCube-v1";

fn source() -> ShiftedEnv {
    let options = EnvOptions {
        control_mode: ControlMode::PdEeDeltaPose,
        ..EnvOptions::default()
    };
    ShiftedEnv::make(TASK, options, &source_spec()).unwrap()
}

/// The phase rule gives the FSM's own phase on at least 70% of the steps of 30 source
/// episodes (measured 0.77 over 200 episodes, `cargo run --release -p eval --example
/// bc_source`, and printed here per phase with `-- --nocapture`; most disagreements are the
/// steps around a transition, where the FSM's counters and orientation tests decide and the
/// rule does not see them). The bound fails a rule that is wrong on a whole phase (each is
/// at least 10% of the steps).
#[test]
fn the_phase_rule_matches_the_fsm_on_source_episodes() {
    let mut env = source();
    let rule = env
        .env()
        .entry()
        .phase_rule
        .expect("PickCube has a phase rule");
    let seeds: Vec<u64> = (0..30).collect();
    let demos = bc::collect_scripted(&mut env, &Correction::identity(), &seeds).unwrap();
    assert_eq!(
        demos.kept, demos.episodes,
        "the FSM solves the source episodes"
    );
    let mut confusion: BTreeMap<(&str, &str), usize> = BTreeMap::new();
    for s in &demos.steps {
        *confusion
            .entry((s.phase.name(), rule(&s.seen).name()))
            .or_default() += 1;
    }
    eprintln!("(fsm, rule) → steps: {confusion:?}");
    let agreement = demos.phase_agreement(rule);
    eprintln!("agreement {agreement:.3} over {} steps", demos.steps.len());
    assert!(agreement >= 0.70, "agreement {agreement}");
    // Every phase the FSM goes through is also given by the rule somewhere.
    for phase in [
        Phase::Approach,
        Phase::Descend,
        Phase::Grasp,
        Phase::Lift,
        Phase::Move,
    ] {
        assert!(
            demos
                .steps
                .iter()
                .any(|s| s.phase == phase && rule(&s.seen) == phase),
            "the rule never gives {}",
            phase.name()
        );
    }
}

/// With execution noise, each recorded step is labelled with the solver's noise-free
/// command at that state: a fresh solver replayed along the recorded states asks for exactly
/// the recorded commands, while the noise has moved the trajectory off the noise-free one.
#[test]
fn noisy_demonstrations_are_labelled_with_the_solvers_own_commands() {
    use rand::SeedableRng;
    let mut env = source();
    let mut run = |noise: f64| {
        let mut steps = Vec::new();
        let mut recording = Recording {
            steps: &mut steps,
            noise,
            rng: rand_chacha::ChaCha8Rng::seed_from_u64(5),
        };
        record_episode(
            &mut env,
            &mut StatePerception,
            &Scripted,
            &Correction::identity(),
            3,
            Some(&mut recording),
        )
        .unwrap();
        steps
    };
    let clean = run(0.0);
    let noisy = run(0.2);
    let mut solver = env.env().solver();
    for (k, step) in noisy.iter().enumerate() {
        assert_eq!(solver.act(&step.seen), step.command, "step {k}");
        assert_eq!(solver.phase(), step.phase, "step {k}");
    }
    let moved = clean
        .iter()
        .zip(&noisy)
        .any(|(a, b)| a.seen.tcp_pos != b.seen.tcp_pos);
    assert!(moved, "noise of 0.2 left the trajectory unchanged");
}

/// A thin policy trained as the BC protocols train it (noisy demonstrations, here 150 of
/// them) drives PickCube: it solves at least 8 of 10 held-apart source episodes (measured
/// 1.00 here, `cargo test --release -p eval --test bc -- --nocapture`; the protocols' 200-demonstration policy solves 1.00 of 100, `results/bc-thin`). The
/// bound fails a controller whose input, output or phase wiring is wrong, which solves none
/// (60 noise-free demonstrations and 150 epochs solved 0.10: too little data is caught too).
#[test]
fn a_policy_trained_on_source_demonstrations_solves_source_episodes() {
    let mut env = source();
    let rule = env.env().entry().phase_rule;
    let seeds: Vec<u64> = (1000..1150).collect();
    let demos = bc::collect(&mut env, &Scripted, &Correction::identity(), &seeds, 0.1, 7).unwrap();
    let data = demos.dataset(rule).unwrap();
    assert_eq!(data.input_dim, FEATURES + PHASES.len());
    assert_eq!(data.target_dim, COMMAND);
    let config = TrainConfig::default();
    let (policy, report) = Policy::train(&data, &Architecture::thin(), &config, "").unwrap();
    eprintln!("{report:?}");
    let controller = BcController::new(vec![policy.clone()], rule).unwrap();
    let eval_seeds: Vec<u64> = (0..10).collect();
    let success = bc::success(&mut env, &controller, &eval_seeds).unwrap();
    eprintln!("source success {success:.2}");
    assert!(success >= 0.8, "source success {success}");
    // A policy of the wrong width is refused when the controller is built.
    let err = BcController::new(vec![policy], None).unwrap_err();
    assert!(err.to_string().contains("inputs"), "{err}");
}

/// The target-mix finetune uses held-out labels: however well it scores, it is not a
/// baseline composition must beat, while the fair adaptations are.
#[test]
fn the_target_mix_finetune_is_kept_out_of_the_decision() {
    let means = |finetune: f64, pooled: f64| {
        move |arm: ArmKind| -> Option<f64> {
            match arm {
                ArmKind::Compose => Some(1.0),
                ArmKind::OracleMixed => Some(1.0),
                ArmKind::ZeroShot => Some(0.0),
                ArmKind::BcPooledSingles => Some(pooled),
                ArmKind::BcHeadAverage => Some(0.1),
                ArmKind::BcTargetFinetune => Some(finetune),
                _ => None,
            }
        }
    };
    let no_extra = |_: &str| None;
    let rule = ComposeVsOracle;
    assert!(
        rule.go(&means(1.0, 0.1), &no_extra),
        "a perfect finetune must not block GO"
    );
    assert!(
        !rule.go(&means(0.0, 0.95), &no_extra),
        "a fair adaptation as good as compose must block GO"
    );
    assert!(!rule.method().1.contains(&ArmKind::BcTargetFinetune));
}
