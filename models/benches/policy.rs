//! BC policies on 2 cores: training a thin policy on demonstration-sized data (7 240 samples
//! of 29 inputs and 7 outputs, about what `bc-thin`'s 200 source episodes give) for a fixed
//! 50 epochs, and one inference step of the thin and the deep policy (what a closed-loop step
//! pays). The target is a whole `thin` training under 30 s; `bc-thin` trains at most
//! 300 epochs, so multiply.

use criterion::{Criterion, criterion_group, criterion_main};
use models::{Architecture, Dataset, Policy, TrainConfig};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn data(n: usize) -> Dataset {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut d = Dataset::new(29, 7);
    for _ in 0..n {
        let x: Vec<f64> = (0..29).map(|_| rng.random_range(-1.0..1.0)).collect();
        let y: Vec<f64> = (0..7)
            .map(|k| (x[k] * 2.0).sin() + x[k + 7] * x[k + 14])
            .collect();
        d.push(&x, &y).unwrap();
    }
    d
}

fn bench(c: &mut Criterion) {
    let d = data(7240);
    let config = TrainConfig {
        max_epochs: 50,
        patience: 50,
        ..TrainConfig::default()
    };
    let mut group = c.benchmark_group("bc");
    group.sample_size(10);
    group.bench_function("train_thin_50_epochs", |b| {
        b.iter(|| Policy::train(&d, &Architecture::thin(), &config, "").unwrap())
    });
    let short = TrainConfig {
        max_epochs: 1,
        ..config.clone()
    };
    let x = &d.inputs[..29];
    for (name, arch) in [
        ("thin", Architecture::thin()),
        ("deep", Architecture::deep()),
    ] {
        let (policy, _) = Policy::train(&d, &arch, &short, "").unwrap();
        group.bench_function(format!("infer_{name}"), |b| {
            b.iter(|| policy.predict(x).unwrap())
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
