//! Derivation per shipped rule set: the default model on the calling thread, and 200 random
//! samples (as `thumbgal gallery` draws them) on one thread and on the whole rayon pool.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};

/// The binary's allocator (src/main.rs), so these times are the binary's.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;
use rayon::prelude::*;
use thumbgal::analysis::sampling::SampleSource;
use thumbgal::grammar::{Limits, RuleSet};

const SAMPLES: usize = 200;

fn shipped_rule_sets() -> Vec<(String, RuleSet)> {
    let mut paths: Vec<_> = std::fs::read_dir("rules")
        .expect("run from the repository root")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "cga"))
        .collect();
    paths.sort();
    paths
        .into_iter()
        .map(|p| {
            let name = p.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
            (name, RuleSet::load(&p).expect("shipped rule set"))
        })
        .collect()
}

fn bench_derive(c: &mut Criterion) {
    let mut group = c.benchmark_group("derive_default");
    for (name, rules) in shipped_rule_sets() {
        let values = rules.default_values();
        let start = rules.start_shapes()[0];
        group.bench_function(name, |b| b.iter(|| rules.derive(&values, start, 0, &Limits::default()).expect("derive")));
    }
    group.finish();

    let mut group = c.benchmark_group("derive_200_samples");
    group.sample_size(10);
    group.throughput(Throughput::Elements(SAMPLES as u64));
    for (name, rules) in shipped_rule_sets() {
        let source = SampleSource::from_rules(rules, SAMPLES - 1, 0, &[]).expect("samples");
        group.bench_function(format!("{name}/1_thread"), |b| {
            b.iter(|| (0..source.len()).map(|i| source.model(i).expect("derive").faces.len()).sum::<usize>())
        });
        group.bench_function(format!("{name}/all_threads"), |b| {
            b.iter(|| {
                (0..source.len()).into_par_iter().map(|i| source.model(i).expect("derive").faces.len()).sum::<usize>()
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench_derive);
criterion_main!(benches);
