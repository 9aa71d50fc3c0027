//! Behaviour-cloning policies: the trainer can fit, is deterministic across thread counts,
//! and its files round-trip or fail with a named error.

use std::process::Command;

use models::{Architecture, Dataset, ModelError, Policy, TrainConfig};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A smooth nonlinear map from 5 inputs to 3 outputs, with one constant input column (the
/// standardizer must not divide by zero).
fn dataset(n: usize, seed: u64) -> Dataset {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut data = Dataset::new(5, 3);
    for _ in 0..n {
        let x: Vec<f64> = (0..4).map(|_| rng.random_range(-1.0..1.0)).collect();
        let input = [x[0], x[1], x[2], x[3], 0.5];
        let target = [
            (2.0 * x[0]).sin() + x[1] * x[2],
            0.1 * x[3] - x[0].abs(),
            if x[1] > 0.0 { 1.0 } else { -1.0 },
        ];
        data.push(&input, &target).unwrap();
    }
    data
}

fn quick_config(seed: u64) -> TrainConfig {
    TrainConfig {
        seed,
        max_epochs: 40,
        patience: 40,
        batch_size: 32,
        learning_rate: 3e-3,
        validation_fraction: 0.2,
        show_progress: false,
    }
}

/// FNV-1a over a policy's weight bits, printed by the helper below.
fn weight_hash(policy: &Policy) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in policy.weight_bits().unwrap() {
        for byte in b.to_le_bytes() {
            h ^= u64::from(byte);
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    h
}

fn train_reference() -> Policy {
    let data = dataset(600, 3);
    let (policy, _) = Policy::train(&data, &Architecture::deep(), &quick_config(7), "").unwrap();
    policy
}

/// Run by `training_is_bit_identical_at_1_and_2_threads` in a child process whose
/// `RAYON_NUM_THREADS` (which candle's CPU matrix product reads) it sets.
#[test]
#[ignore = "a helper: run by training_is_bit_identical_at_1_and_2_threads"]
fn print_reference_weight_hash() {
    let hash = weight_hash(&train_reference());
    eprintln!("WEIGHT_HASH={hash:016x}");
}

#[test]
fn training_is_bit_identical_at_1_and_2_threads() {
    let exe = std::env::current_exe().unwrap();
    let run = |threads: &str| -> String {
        let out = Command::new(&exe)
            .args([
                "--exact",
                "print_reference_weight_hash",
                "--ignored",
                "--nocapture",
            ])
            .env("RAYON_NUM_THREADS", threads)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr).to_string();
        assert!(
            out.status.success(),
            "helper at {threads} threads: {stderr}"
        );
        stderr
            .lines()
            .find_map(|l| l.strip_prefix("WEIGHT_HASH=").map(str::to_string))
            .unwrap_or_else(|| panic!("no hash printed at {threads} threads: {stderr}"))
    };
    let one = run("1");
    let two = run("2");
    assert_eq!(one, two, "weights differ between 1 and 2 threads");
    // And within this process, at its own thread count.
    assert_eq!(format!("{:016x}", weight_hash(&train_reference())), one);
}

#[test]
fn a_policy_overfits_a_tiny_dataset() {
    // Twelve samples, each twice: the validation rows are training rows too, so early
    // stopping keeps the most fitted epoch and the train loss shows how far the fit went.
    let twelve = dataset(12, 11);
    let mut data = twelve.clone();
    data.extend(&twelve).unwrap();
    let config = TrainConfig {
        max_epochs: 1500,
        patience: 1500,
        batch_size: 8,
        learning_rate: 3e-3,
        validation_fraction: 0.1,
        ..quick_config(1)
    };
    let (policy, report) = Policy::train(&data, &Architecture::thin(), &config, "").unwrap();
    // Standardized units: 1.0 is predicting each column's mean. Measured below 1e-5 after 1500
    // epochs (`cargo test -p models --test policy -- --nocapture`); 0.02 leaves room for
    // another CPU's rounding while failing a trainer that does not fit.
    eprintln!("tiny dataset: train loss {:.5}", report.train_loss);
    assert!(report.train_loss < 0.02, "train loss {}", report.train_loss);
    // The fit is on the training rows: predictions reproduce their targets in raw units.
    for row in 0..12 {
        let y = policy
            .predict(&data.inputs[row * 5..(row + 1) * 5])
            .unwrap();
        let target = &data.targets[row * 3..(row + 1) * 3];
        for (a, b) in y.iter().zip(target) {
            assert!(
                (a - b).abs() < 0.1,
                "row {row}: predicted {y:?}, target {target:?}"
            );
        }
    }
}

#[test]
fn early_stopping_keeps_the_best_validation_epoch() {
    let data = dataset(300, 5);
    let config = TrainConfig {
        max_epochs: 200,
        patience: 5,
        ..quick_config(2)
    };
    let (_, report) = Policy::train(&data, &Architecture::thin(), &config, "").unwrap();
    assert!(report.best_epoch >= 1 && report.best_epoch <= report.epochs);
    assert!(
        report.epochs < 200 || report.epochs - report.best_epoch < 5,
        "ran {} epochs, best {}",
        report.epochs,
        report.best_epoch
    );
    assert_eq!(report.train_samples + report.validation_samples, 300);
}

#[test]
fn save_and_load_round_trip_and_predict_the_same() {
    let dir = std::env::temp_dir().join(format!("csa-policy-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("policy.safetensors");
    let data = dataset(200, 9);
    for arch in [Architecture::thin(), Architecture::deep()] {
        let (policy, _) = Policy::train(&data, &arch, &quick_config(4), "test notes").unwrap();
        policy.save(&path).unwrap();
        let loaded = Policy::load(&path).unwrap();
        assert_eq!(loaded.meta(), policy.meta());
        assert_eq!(loaded.meta().dataset_hash, data.hash());
        assert_eq!(loaded.weight_bits().unwrap(), policy.weight_bits().unwrap());
        for row in 0..10 {
            let x = &data.inputs[row * 5..(row + 1) * 5];
            assert_eq!(loaded.predict(x).unwrap(), policy.predict(x).unwrap());
        }
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_bad_policy_file_is_an_error_naming_it() {
    let dir = std::env::temp_dir().join(format!("csa-policy-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("not-a-policy.safetensors");
    std::fs::write(&path, b"this is not a safetensors file").unwrap();
    let err = Policy::load(&path).unwrap_err();
    let text = err.to_string();
    assert!(matches!(err, ModelError::File { .. }), "{text}");
    assert!(text.contains("not-a-policy.safetensors"), "{text}");
    assert!(text.contains("safetensors"), "{text}");
    let missing = Policy::load(&dir.join("missing.safetensors")).unwrap_err();
    assert!(missing.to_string().contains("missing.safetensors"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn finetuning_moves_the_policy_toward_new_data_and_keeps_its_normalization() {
    let source = dataset(300, 1);
    let (policy, _) = Policy::train(&source, &Architecture::thin(), &quick_config(3), "").unwrap();
    // New data: the same inputs with the first target shifted by +1.
    let mut shifted = source.clone();
    for row in 0..shifted.len() {
        shifted.targets[row * 3] += 1.0;
    }
    let (tuned, _) = policy.finetune(&shifted, &quick_config(5)).unwrap();
    assert_eq!(tuned.meta().input_norm, policy.meta().input_norm);
    assert_eq!(tuned.meta().dataset_hash, shifted.hash());
    let mean_first = |p: &Policy| -> f64 {
        (0..50)
            .map(|r| p.predict(&source.inputs[r * 5..(r + 1) * 5]).unwrap()[0])
            .sum::<f64>()
            / 50.0
    };
    let moved = mean_first(&tuned) - mean_first(&policy);
    assert!(moved > 0.5, "finetune moved the first output by {moved}");
}

#[test]
fn bad_settings_and_data_are_named() {
    let data = dataset(10, 0);
    let bad = TrainConfig {
        validation_fraction: 1.0,
        ..quick_config(0)
    };
    let err = Policy::train(&data, &Architecture::thin(), &bad, "").unwrap_err();
    assert!(err.to_string().contains("validation_fraction"), "{err}");
    let mut wrong = Dataset::new(5, 3);
    let err = wrong.push(&[1.0; 4], &[0.0; 3]).unwrap_err();
    assert!(err.to_string().contains("4 inputs"), "{err}");
    let one = dataset(1, 0);
    assert!(Policy::train(&one, &Architecture::thin(), &quick_config(0), "").is_err());
}

/// `train_logged`'s log (BC's `policy/train_log.csv`): one row per epoch run, the kept
/// epoch's validation loss is the report's, and logging changes no weight.
#[test]
fn the_training_log_has_every_epoch_and_the_kept_one_is_the_best() {
    let data = dataset(300, 5);
    let config = TrainConfig {
        max_epochs: 60,
        patience: 5,
        ..quick_config(2)
    };
    let (policy, report, log) =
        Policy::train_logged(&data, &Architecture::thin(), &config, "").unwrap();
    assert_eq!(log.len(), report.epochs);
    assert!(log.iter().enumerate().all(|(i, e)| e.epoch == i + 1));
    assert!(
        log.iter()
            .all(|e| e.train_loss.is_finite() && e.validation_loss > 0.0)
    );
    let best = &log[report.best_epoch - 1];
    assert_eq!(best.validation_loss, report.validation_loss);
    assert!(
        log.iter()
            .all(|e| e.validation_loss >= best.validation_loss)
    );
    let (plain, _) = Policy::train(&data, &Architecture::thin(), &config, "").unwrap();
    assert_eq!(plain.weight_bits().unwrap(), policy.weight_bits().unwrap());
}
