//! Adaptive sampling (`--sampling adaptive`): the same N samples, spent where the attribute
//! vectors are sparsest.
//!
//! The first half of the samples are the uniform ones (samples 1..=⌈N/2⌉ of the uniform
//! sampling, identical to it). The rest come in [`ROUNDS`] rounds: each round ranks every sample
//! so far by the weighted distance to its second-nearest other sample in attribute space (large
//! = an isolated model, in a region uniform sampling rarely reaches), and draws one new sample
//! near each of the sparsest ones in parameter space: every numeric parameter uniformly within
//! ± [`SPREAD`] × its range of the parent's value (clamped to the range, integers rounded),
//! every enumeration and the start shape redrawn with probability [`SPREAD`], pinned parameters
//! kept. Parameters drive attributes continuously almost everywhere, so the neighbours land in
//! the sparse region and fill it. Sample i's draws come from a ChaCha8 stream seeded with
//! splitmix64(seed ⊕ i), as in uniform sampling, so a seed gives the same samples every time.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::camera::Viewpoint;
use crate::cluster::{weighted_distance2, Vector, CLUSTER_WEIGHTS};
use crate::gpu::AttributeEngine;
use crate::grammar::{ParamKind, RuleSet, Value};
use crate::sampling::{analyze_range, splitmix64, ReducePath, SampleAnalysis, SampleError, SampleSource, SampleSpec};

/// Rounds of adaptive samples after the uniform half.
pub const ROUNDS: usize = 4;

/// Perturbation of a parent: a fraction of each numeric range, and the probability of redrawing
/// an enumeration or the start shape.
pub const SPREAD: f64 = 0.1;

/// Samples (besides the default) drawn uniformly before the adaptive rounds, out of `samples`.
pub fn uniform_count(samples: usize) -> usize {
    samples - samples / 2
}

/// Every sample's weighted distance to its second-nearest other sample (infinite when there is
/// none): the sparsity the rounds rank by.
pub fn sparsity(vectors: &[Vector]) -> Vec<f64> {
    vectors
        .iter()
        .enumerate()
        .map(|(i, v)| {
            let (mut first, mut second) = (f64::INFINITY, f64::INFINITY);
            for (j, other) in vectors.iter().enumerate() {
                if i == j {
                    continue;
                }
                let d = weighted_distance2(v, other, &CLUSTER_WEIGHTS);
                if d < first {
                    second = first;
                    first = d;
                } else if d < second {
                    second = d;
                }
            }
            second.sqrt()
        })
        .collect()
}

/// A new sample near `parent`, drawn from the ChaCha8 stream of `seed` (also its derivation
/// seed); `pinned` parameters keep their values.
pub fn perturb(rules: &RuleSet, parent: &SampleSpec, pinned: &[String], seed: u64) -> SampleSpec {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut values = parent.values.clone();
    for p in rules.params().iter().filter(|p| !pinned.contains(&p.name)) {
        let current = values.get(&p.name).cloned().unwrap_or_else(|| p.default.clone());
        let next = match (&p.kind, &current) {
            (ParamKind::Numeric { min, max, integer }, Value::Num(x)) => {
                let half = SPREAD * (max - min);
                let drawn = if half > 0.0 { rng.gen_range(x - half..=x + half) } else { *x };
                let drawn = drawn.clamp(*min, *max);
                Value::Num(if *integer { drawn.round().clamp(*min, *max) } else { drawn })
            }
            (ParamKind::Enum { values: choices }, _) if rng.gen_bool(SPREAD) => {
                choices[rng.gen_range(0..choices.len())].clone()
            }
            _ => current,
        };
        values.insert(p.name.clone(), next);
    }
    let starts = rules.start_shapes();
    let start =
        if !starts.is_empty() && rng.gen_bool(SPREAD) { starts[rng.gen_range(0..starts.len())] } else { parent.start };
    SampleSpec { values, start, seed }
}

/// Turns the uniform `source` (sample 0 and N uniform samples) into the adaptive one with the
/// same N: keeps the first [`uniform_count`] uniform samples, analyses them, then adds and
/// analyses the adaptive rounds. Returns the analysis of every sample, in index order.
pub fn sample_adaptively(
    engine: &mut AttributeEngine,
    source: &mut SampleSource,
    seed: u64,
    viewpoint: Viewpoint,
    resolution: u32,
    progress: &dyn Fn(usize),
) -> Result<SampleAnalysis, SampleError> {
    let SampleSource::Rules { specs, .. } = source else {
        return Err(SampleError::AdaptiveNeedsRules);
    };
    let samples = specs.len().saturating_sub(1);
    specs.truncate(1 + uniform_count(samples));
    let mut analysis =
        analyze_range(engine, source, 0..source.len(), viewpoint, resolution, ReducePath::Gpu, progress)?;
    let adaptive = samples - uniform_count(samples);
    for round in 0..ROUNDS {
        // Rounds as even as possible, the larger ones first.
        let size = adaptive / ROUNDS + usize::from(round < adaptive % ROUNDS);
        if size == 0 {
            continue;
        }
        let vectors: Vec<Vector> = analysis.vectors.iter().map(|v| v.0).collect();
        let sparse = sparsity(&vectors);
        let mut ranked: Vec<usize> = (0..vectors.len()).collect();
        ranked.sort_by(|&a, &b| sparse[b].total_cmp(&sparse[a]).then(a.cmp(&b)));
        let first = source.len();
        if let SampleSource::Rules { rules, specs, pinned, .. } = source {
            for (k, &parent) in ranked.iter().cycle().take(size).enumerate() {
                let index = (first + k) as u64;
                let spec = perturb(rules, &specs[parent], pinned, splitmix64(seed ^ index));
                specs.push(spec);
            }
        }
        let done = analysis.vectors.len();
        let round_analysis =
            analyze_range(engine, source, first..source.len(), viewpoint, resolution, ReducePath::Gpu, &|d| {
                progress(done + d)
            })?;
        analysis.vectors.extend(round_analysis.vectors);
        analysis.face_counts.extend(round_analysis.face_counts);
        analysis.timings.absorb(&round_analysis.timings);
    }
    Ok(analysis)
}
