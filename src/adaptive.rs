//! Adaptive sampling (`--sampling adaptive`): the same N samples, spread out along the
//! parameters that move the attributes.
//!
//! Independent uniform draws leave gaps and clumps by chance, and a gap along a parameter that
//! drives the attributes is a gap in the gallery's attribute space. So the first half of the
//! samples are the uniform ones (samples 1..=⌈N/2⌉ of the uniform sampling, identical to it);
//! they are analysed and give every parameter's influence (`crate::influence`). Each further
//! sample is the best of [`CANDIDATES`] uniform draws: the one farthest from every sample so far
//! in parameter space, with each parameter's axis scaled by its influence (numbers as the
//! fraction of their range, enumerations and the start shape 0 when equal and 1 when not), so
//! the samples spread out densely along the influential parameters and loosely along the
//! others. Candidate c of sample i is drawn from the ChaCha8 stream of
//! splitmix64(splitmix64(seed ⊕ i) ⊕ c), so a seed gives the same samples every time.

use rayon::prelude::*;

use crate::camera::Viewpoint;
use crate::gpu::AttributeEngine;
use crate::grammar::{ParamKind, RuleSet, Value};
use crate::influence::{sample_influence, Influence};
use crate::sampling::{
    analyze_range, splitmix64, uniform_spec, ReducePath, SampleAnalysis, SampleError, SampleSource, SampleSpec,
};

/// Uniform candidates per adaptive sample.
pub const CANDIDATES: usize = 64;

/// Smallest axis weight: a parameter without measurable influence still spreads out a little,
/// since the estimate from N/2 samples is uncertain by a few hundredths.
pub const WEIGHT_FLOOR: f64 = 0.02;

/// Samples (besides the default) drawn uniformly before the adaptive ones, out of `samples`.
pub fn uniform_count(samples: usize) -> usize {
    samples - samples / 2
}

/// One axis of the scaled parameter space.
enum Axis {
    /// A number in [min, max], scaled to [0, 1].
    Numeric {
        name: String,
        min: f64,
        width: f64,
        weight: f64,
    },
    /// An enumeration, boolean or string attribute: equal or not.
    Categorical {
        name: String,
        weight: f64,
    },
    StartShape {
        weight: f64,
    },
}

/// A sample's coordinates on the axes (numbers scaled, categories as their text).
#[derive(Clone)]
enum Coordinate {
    Number(f64),
    Category(String),
}

fn axis_weight(influence: &[Influence], name: &str) -> f64 {
    influence.iter().find(|e| e.param == name).map_or(0.0, |e| e.total).max(WEIGHT_FLOOR)
}

fn axes(rules: &RuleSet, pinned: &[String], influence: &[Influence]) -> Vec<Axis> {
    let mut axes = vec![Axis::StartShape { weight: axis_weight(influence, "start_shape") }];
    for p in rules.params().iter().filter(|p| !pinned.contains(&p.name)) {
        let weight = axis_weight(influence, &p.name);
        axes.push(match p.kind {
            ParamKind::Numeric { min, max, .. } => {
                Axis::Numeric { name: p.name.clone(), min, width: (max - min).max(f64::MIN_POSITIVE), weight }
            }
            ParamKind::Enum { .. } => Axis::Categorical { name: p.name.clone(), weight },
        });
    }
    axes
}

fn coordinates(axes: &[Axis], spec: &SampleSpec) -> Vec<Coordinate> {
    axes.iter()
        .map(|axis| match axis {
            Axis::Numeric { name, min, width, .. } => match spec.values.get(name) {
                Some(Value::Num(x)) => Coordinate::Number((x - min) / width),
                other => Coordinate::Category(other.map(|v| v.to_string()).unwrap_or_default()),
            },
            Axis::Categorical { name, .. } => {
                Coordinate::Category(spec.values.get(name).map(|v| v.to_string()).unwrap_or_default())
            }
            Axis::StartShape { .. } => Coordinate::Category(spec.start.name().to_owned()),
        })
        .collect()
}

/// Influence-weighted squared distance between two samples' coordinates.
fn distance2(axes: &[Axis], a: &[Coordinate], b: &[Coordinate]) -> f64 {
    axes.iter()
        .zip(a.iter().zip(b))
        .map(|(axis, pair)| {
            let weight = match axis {
                Axis::Numeric { weight, .. } | Axis::Categorical { weight, .. } | Axis::StartShape { weight } => {
                    *weight
                }
            };
            let d = match pair {
                (Coordinate::Number(x), Coordinate::Number(y)) => x - y,
                (Coordinate::Category(x), Coordinate::Category(y)) if x == y => 0.0,
                _ => 1.0,
            };
            weight * d * d
        })
        .sum()
}

/// Turns the uniform `source` (sample 0 and N uniform samples) into the adaptive one with the
/// same N: keeps the first [`uniform_count`] uniform samples, analyses them, chooses the others
/// as described above and analyses those. Returns the analysis of every sample, in index order.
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
    let uniform_end = 1 + uniform_count(samples);
    specs.truncate(uniform_end);
    let mut analysis = analyze_range(engine, source, 0..uniform_end, viewpoint, resolution, ReducePath::Gpu, progress)?;
    let vectors: Vec<[f32; 8]> = analysis.vectors.iter().map(|v| v.0).collect();
    let influence = sample_influence(source, &vectors, 1..uniform_end);
    if let SampleSource::Rules { rules, specs, pinned, .. } = source {
        let axes = axes(rules, pinned, &influence);
        let mut placed: Vec<Vec<Coordinate>> = specs.iter().map(|s| coordinates(&axes, s)).collect();
        // The candidates of one sample are independent, so they are scored in parallel; the
        // choice depends only on the scores, not on the thread count.
        for i in uniform_end..=samples {
            let sample_seed = splitmix64(seed ^ i as u64);
            let mut candidates: Vec<SampleSpec> = (0..CANDIDATES as u64)
                .map(|c| uniform_spec(rules, splitmix64(sample_seed ^ c), &specs[0], pinned))
                .collect();
            let scores: Vec<f64> = candidates
                .par_iter()
                .map(|candidate| {
                    let at = coordinates(&axes, candidate);
                    placed.iter().map(|p| distance2(&axes, &at, p)).fold(f64::INFINITY, f64::min)
                })
                .collect();
            // The farthest candidate; ties to the first drawn.
            let best = (0..candidates.len()).fold(0, |b, c| if scores[c] > scores[b] { c } else { b });
            let chosen = candidates.swap_remove(best);
            placed.push(coordinates(&axes, &chosen));
            specs.push(chosen);
        }
    }
    let done = analysis.vectors.len();
    let rest =
        analyze_range(engine, source, uniform_end..source.len(), viewpoint, resolution, ReducePath::Gpu, &|d| {
            progress(done + d)
        })?;
    analysis.vectors.extend(rest.vectors);
    analysis.descriptors.extend(rest.descriptors);
    analysis.face_counts.extend(rest.face_counts);
    analysis.timings.absorb(&rest.timings);
    Ok(analysis)
}
