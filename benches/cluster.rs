//! Weighted k-means++ on N = 10,000 eight-float vectors into K = 14 clusters (issue 5's target:
//! under 0.5 s on the 2-core lavapipe machine): exactly 8 restarts, the default (rounds of 8
//! until the optimum recurs, at most `default_max_restarts`, one round at this N) and a cap of
//! 64 (the default up to 3,200 vectors); and N = 3,200 with the default.

use criterion::{criterion_group, criterion_main, Criterion};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use thumbgal::stats::cluster::{cluster, KMeansConfig, Vector};

fn bench_cluster(c: &mut Criterion) {
    let mut rng = ChaCha8Rng::seed_from_u64(2024);
    // Uniform noise is the slow case: no structure, so Lloyd needs many iterations.
    let uniform: Vec<Vector> = (0..10_000).map(|_| std::array::from_fn(|_| rng.gen::<f32>())).collect();
    let exactly_8 = KMeansConfig { k: 14, restarts: 8, max_restarts: Some(8), seed: 1, ..KMeansConfig::default() };
    let default = KMeansConfig { k: 14, seed: 1, ..KMeansConfig::default() };
    let up_to_64 = KMeansConfig { k: 14, max_restarts: Some(64), seed: 1, ..KMeansConfig::default() };
    let mut group = c.benchmark_group("cluster");
    group.sample_size(10);
    group.bench_function("N10000_K14_restarts8_uniform", |b| b.iter(|| cluster(&uniform, &exactly_8)));
    group.bench_function("N10000_K14_default_uniform", |b| b.iter(|| cluster(&uniform, &default)));
    group.bench_function("N10000_K14_max64_uniform", |b| b.iter(|| cluster(&uniform, &up_to_64)));
    group.bench_function("N3200_K14_default_uniform", |b| b.iter(|| cluster(&uniform[..3200], &default)));
    group.finish();
}

criterion_group!(benches, bench_cluster);
criterion_main!(benches);
