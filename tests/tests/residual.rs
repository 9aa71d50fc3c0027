//! The residual protocols end to end on a small configuration (2 seeds, one episode per arm
//! and mix): the pipeline's invariants on real closed-loop runs, not the headline numbers.

use std::path::{Path, PathBuf};

use csa_core::{Holdout, Mask, TrainMask};
use eval::protocol::{self, Protocol};
use eval::summary::{Summary, arm};

fn small(config: &str) -> Protocol {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../configs")
        .join(config);
    let mut p = Protocol::load(&path)
        .expect("shipped config is valid")
        .quick();
    p.config.identify.n_transition_probes = 48;
    p
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("csa-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn run_with_threads(p: &Protocol, root: &Path, threads: usize) -> Summary {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| protocol::run(p, root, "main", false, &|_| {}))
        .expect("protocol runs")
}

fn check_protocol(config: &str) {
    let p = small(config);
    let root = scratch(&p.config.protocol);
    let summary = run_with_threads(&p, &root, 2);
    let dir = root.join(&p.config.protocol).join("main");

    // Every arm on every held-out mix.
    let held_out: Vec<String> = Holdout::HELD_OUT.iter().map(|m| m.to_string()).collect();
    assert_eq!(summary.held_out, held_out);
    for name in [
        arm::ZERO_SHOT,
        arm::BEST_SINGLE,
        arm::PARAM_AVERAGE,
        arm::COMPOSE,
        arm::COMPOSE_FEWSHOT,
        arm::ORACLE_MIXED,
    ] {
        let a = summary
            .arms
            .get(name)
            .unwrap_or_else(|| panic!("{config}: arm {name} missing"));
        assert_eq!(a.per_seed.len(), 2, "{config}: {name} per seed");
        for mix in &held_out {
            assert!(
                a.per_mix[mix].is_finite(),
                "{config}: {name} not evaluated on {mix}"
            );
        }
        // Each interval contains its mean.
        assert!(
            a.ci95_bootstrap[0] <= a.success_mean + 1e-12
                && a.success_mean <= a.ci95_bootstrap[1] + 1e-12,
            "{config}: {name} bootstrap CI"
        );
        assert!(
            a.ci95_t[0] <= a.success_mean + 1e-12 && a.success_mean <= a.ci95_t[1] + 1e-12,
            "{config}: {name} t CI"
        );
    }
    // The oracle inverts the deployed mix itself; it must do at least as well as nothing.
    assert!(
        summary.arms[arm::ORACLE_MIXED].success_mean >= summary.arms[arm::ZERO_SHOT].success_mean,
        "{config}: oracle below zero shot"
    );
    for f in [
        "config.toml",
        "summary.json",
        "table.md",
        "success.png",
        "seeds/0.json",
        "seeds/1.json",
    ] {
        assert!(dir.join(f).is_file(), "{config}: {f} missing");
    }

    // A resumed run (one seed lost) and a one-thread run give the same bytes.
    let original = std::fs::read(dir.join("summary.json")).unwrap();
    std::fs::remove_file(dir.join("seeds/1.json")).unwrap();
    run_with_threads(&p, &root, 1);
    assert_eq!(
        std::fs::read(dir.join("summary.json")).unwrap(),
        original,
        "{config}: resumed one-thread run differs"
    );
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn stack_residual_pipeline_invariants() {
    check_protocol("stack-residual.toml");
}

#[test]
fn pick_residual_pipeline_invariants() {
    check_protocol("pick-residual.toml");
}

#[test]
fn push_residual_pipeline_invariants() {
    check_protocol("push-residual.toml");
}

#[test]
fn fitting_on_a_held_out_mix_is_refused() {
    for mask in Holdout::HELD_OUT {
        let err = TrainMask::new(mask).unwrap_err();
        assert!(err.to_string().contains(&mask.to_string()), "{err}");
    }
    assert!(TrainMask::new(Mask::OBS).is_ok());
}

#[test]
fn a_config_with_a_bad_field_names_file_and_field() {
    let text = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/stack-residual.toml"),
    )
    .unwrap();
    let bad = text.replace("actuator_gain = 0.98", "actuator_gain = -0.98");
    let err = Protocol::from_toml(&bad, Path::new("configs/bad.toml"))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("configs/bad.toml") && err.contains("actuator_gain"),
        "{err}"
    );
    let unknown = text.replace("episodes_per_mix", "episodes_per_mixx");
    let err = Protocol::from_toml(&unknown, Path::new("configs/bad.toml"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("episodes_per_mixx"), "{err}");
}
