//! Derivation of each shipped rule set's default model on the calling thread.

use criterion::{criterion_group, criterion_main, Criterion};
use thumbgal::grammar::{Limits, RuleSet};

fn bench_derive(c: &mut Criterion) {
    let mut group = c.benchmark_group("derive_default");
    let mut paths: Vec<_> = std::fs::read_dir("rules")
        .expect("run from the repository root")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "cga"))
        .collect();
    paths.sort();
    for path in paths {
        let rules = RuleSet::load(&path).expect("shipped rule set");
        let values = rules.default_values();
        let start = rules.start_shapes()[0];
        let name = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        group.bench_function(name, |b| b.iter(|| rules.derive(&values, start, 0, &Limits::default()).expect("derive")));
    }
    group.finish();
}

criterion_group!(benches, bench_derive);
criterion_main!(benches);
