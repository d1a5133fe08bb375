//! Adaptive sampling (`--sampling adaptive`): the same N analysed samples, chosen so that they
//! cover the attribute space more evenly than independent uniform draws.
//!
//! A first round of uniform samples (samples 1..=[`uniform_count`] of the uniform sampling,
//! identical to it, 40 % of N) is analysed; it also gives every parameter's influence
//! (`crate::stats::influence`). The rest follow in [`ROUNDS`] rounds of surrogate screening:
//! 1. a pool of [`POOL_FACTOR`] uniform candidates per sample still to choose is derived on the
//!    CPU (no rendering) and each candidate is described by cheap model-space features that
//!    predict its attributes ([`features`]: its projection from the analysis view rasterised
//!    into a coarse grid, the extents of that projection, total and view-facing area, the
//!    view-facing area's left/right/up split, terminal types and the entropy of their facing
//!    area, face count, colour spread);
//! 2. each candidate's attribute vector is predicted from the analysed samples: a least-squares
//!    fit of every attribute on the standardised features, plus the inverse-distance mean of the
//!    fit's residuals at the candidate's [`NEIGHBOURS`] nearest analysed samples in feature space
//!    (each feature weighted by the share of the cluster vector's variance it explains, as
//!    `crate::stats::influence` estimates it), so predictions extrapolate where the fit is right and
//!    follow the samples where it is not;
//! 3. the round's samples are picked by greedy farthest-point selection (maximin) in the
//!    cluster metric: each pick is the candidate whose predicted vector lies farthest from every
//!    analysed sample's measured vector and every earlier pick's predicted one (ties to the
//!    first drawn);
//! 4. the picks are analysed, and the next round predicts from them too.
//!
//! Only the N samples are rendered; the extra work is the derivation and the features of the
//! candidates (and of the uniform round's samples, once) on the CPU, which [`ScreeningCost`]
//! reports (`thumbgal study`, the gallery's `timings_ms`). Candidate c of the round that starts
//! at sample i is drawn from the ChaCha8 stream of splitmix64(splitmix64(seed ⊕ i) ⊕ c), and
//! every step is sequential or an order-preserving parallel map, so a seed gives the same
//! samples every time.

use std::time::Instant;

use glam::Mat4;
use rayon::prelude::*;

use crate::analysis::camera::{Camera, Viewpoint};
use crate::analysis::sampling::{
    analyze_range, reborrow, splitmix64, uniform_spec, AnalysisImages, CancelToken, ReducePath, SampleAnalysis,
    SampleError, SampleSource, SampleSpec,
};
use crate::gpu::AttributeEngine;
use crate::grammar::{Limits, RuleSet};
use crate::model::Model;
use crate::stats::cluster::{weighted_distance2, Vector, CLUSTER_WEIGHTS, DIMENSIONS};
use crate::stats::influence::influence;

/// Rounds of screening after the uniform round.
pub const ROUNDS: usize = 4;
/// Candidates derived per sample still to choose.
pub const POOL_FACTOR: usize = 12;
/// Analysed samples whose residuals a prediction averages.
pub const NEIGHBOURS: usize = 3;
/// Smallest weight of a feature in the neighbour search: one without measurable influence on
/// the attributes still counts a little, since the estimate is uncertain by a few hundredths.
pub const WEIGHT_FLOOR: f64 = 0.02;

/// Samples (besides the default) drawn uniformly before the adaptive ones, out of `samples`:
/// 40 %, rounded up.
pub fn uniform_count(samples: usize) -> usize {
    samples - samples * 3 / 5
}

/// Number of model-space features.
pub const FEATURES: usize = 15;

/// Side of the coarse occupancy grid the features rasterise the model's projection into.
const GRID: usize = 32;

/// Model-space features of `model` seen from `viewpoint` that predict its attributes without
/// rendering it: the width and height of its vertices' projection (as the analysis camera
/// frames it) and their log ratio (a1, a6); log₁₀ of the total and of the view-facing area
/// (a2); the view-facing area's shares facing left (of left + right), up and right (a5);
/// log₁₀ of the face count (a3); the number of terminal types and the entropy of their
/// view-facing area (a7, a8); the area-weighted spread of the faces' luminance (a4); the
/// covered share of a coarse occupancy grid of the projection, log₁₀ of its boundary length
/// and their ratio (a1, a3).
pub fn features(model: &Model, viewpoint: Viewpoint) -> [f64; FEATURES] {
    let camera = Camera::framing(model.bounding_sphere(), viewpoint);
    let view_proj = camera.view_proj();
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for p in model.faces.iter().flat_map(|f| f.polygon.iter()) {
        let clip = view_proj * p.extend(1.0);
        if clip.w > 0.0 {
            let (x, y) = (f64::from(clip.x / clip.w), f64::from(clip.y / clip.w));
            lo = [lo[0].min(x), lo[1].min(y)];
            hi = [hi[0].max(x), hi[1].max(y)];
        }
    }
    let (width, height) = ((hi[0] - lo[0]).max(1e-6), (hi[1] - lo[1]).max(1e-6));
    let (covered, boundary) = coarse_silhouette(model, &view_proj);
    let to_eye = viewpoint.direction();
    let mut facing_by_terminal = vec![0.0f64; model.terminals.len().max(1)];
    let (mut total, mut facing, mut left, mut right, mut up) = (0.0f64, 0.0f64, 0.0, 0.0, 0.0);
    let (mut luminance, mut luminance2) = (0.0f64, 0.0f64);
    for face in &model.faces {
        let area = f64::from(face.area);
        total += area;
        let [r, g, b] = face.color.map(f64::from);
        let y = 0.2126 * r + 0.7152 * g + 0.0722 * b;
        luminance += area * y;
        luminance2 += area * y * y;
        let cosine = f64::from(face.normal.dot(to_eye));
        if cosine <= 0.0 {
            continue;
        }
        let seen = area * cosine;
        facing += seen;
        if let Some(t) = facing_by_terminal.get_mut(face.terminal as usize) {
            *t += seen;
        }
        let n = camera.view.transform_vector3(face.normal);
        if n.y >= n.x.abs() {
            up += seen;
        } else if n.x < 0.0 {
            left += seen;
        } else {
            right += seen;
        }
    }
    let entropy: f64 = facing_by_terminal
        .iter()
        .filter(|&&a| a > 0.0 && facing > 0.0)
        .map(|&a| {
            let p = a / facing;
            -p * p.ln()
        })
        .sum();
    let share = |x: f64| if facing > 0.0 { x / facing } else { 0.0 };
    let mean_luminance = if total > 0.0 { luminance / total } else { 0.0 };
    let luminance_spread =
        if total > 0.0 { (luminance2 / total - mean_luminance * mean_luminance).max(0.0).sqrt() } else { 0.0 };
    [
        width,
        height,
        (height / width).ln(),
        (total + 1.0).log10(),
        (facing + 1.0).log10(),
        share(left) / (share(left) + share(right)).max(1e-9),
        share(up),
        (model.faces.len() as f64 + 1.0).log10(),
        facing_by_terminal.iter().filter(|&&a| a > 0.0).count() as f64,
        entropy,
        luminance_spread,
        share(right),
        covered as f64 / (GRID * GRID) as f64,
        (boundary as f64 + 1.0).log10(),
        (boundary as f64 + 1.0).log10() - 0.5 * (covered as f64 + 1.0).log10(),
    ]
}

/// Rasterises every face (as a fan of triangles) into a [`GRID`]² occupancy grid over the
/// clip square: the number of covered cells (a1) and of 4-neighbour pairs with exactly one
/// covered cell, the border counting as empty (a3).
fn coarse_silhouette(model: &Model, view_proj: &Mat4) -> (usize, usize) {
    let mut grid = vec![false; GRID * GRID];
    let cell = |v: f64| (v + 1.0) * 0.5 * GRID as f64;
    for face in &model.faces {
        let points: Vec<(f64, f64)> = face
            .polygon
            .iter()
            .filter_map(|p| {
                let c = *view_proj * p.extend(1.0);
                (c.w > 0.0).then(|| (cell(f64::from(c.x / c.w)), cell(f64::from(c.y / c.w))))
            })
            .collect();
        for i in 1..points.len().saturating_sub(1) {
            let (a, b, c) = (points[0], points[i], points[i + 1]);
            let edge = |p: (f64, f64), q: (f64, f64), x: f64, y: f64| (q.0 - p.0) * (y - p.1) - (q.1 - p.1) * (x - p.0);
            let area = edge(a, b, c.0, c.1);
            if area == 0.0 {
                continue;
            }
            let lo_x = a.0.min(b.0).min(c.0).floor().max(0.0) as usize;
            let hi_x = (a.0.max(b.0).max(c.0).ceil().max(0.0) as usize).min(GRID);
            let lo_y = a.1.min(b.1).min(c.1).floor().max(0.0) as usize;
            let hi_y = (a.1.max(b.1).max(c.1).ceil().max(0.0) as usize).min(GRID);
            for y in lo_y..hi_y {
                for x in lo_x..hi_x {
                    let (px, py) = (x as f64 + 0.5, y as f64 + 0.5);
                    let inside =
                        [edge(a, b, px, py), edge(b, c, px, py), edge(c, a, px, py)].iter().all(|&e| e * area >= 0.0);
                    // A triangle smaller than a cell still marks the cell it lies in.
                    if inside || (hi_x - lo_x <= 1 && hi_y - lo_y <= 1) {
                        grid[y * GRID + x] = true;
                    }
                }
            }
        }
    }
    let at = |x: isize, y: isize| {
        x >= 0 && y >= 0 && (x as usize) < GRID && (y as usize) < GRID && grid[y as usize * GRID + x as usize]
    };
    let mut boundary = 0;
    for y in -1..GRID as isize {
        for x in -1..GRID as isize {
            boundary += usize::from(at(x, y) != at(x + 1, y)) + usize::from(at(x, y) != at(x, y + 1));
        }
    }
    (grid.iter().filter(|&&c| c).count(), boundary)
}

/// The features of every spec (derived in parallel, in order); `None` for one that does not
/// derive.
fn features_of(
    rules: &RuleSet,
    specs: &[SampleSpec],
    limits: &Limits,
    viewpoint: Viewpoint,
) -> Vec<Option<[f64; FEATURES]>> {
    specs
        .par_iter()
        .map(|s| rules.derive(&s.values, s.start, s.seed, limits).ok().map(|m| features(&m, viewpoint)))
        .collect()
}

/// Standardises features by the mean and spread of the analysed samples' features.
struct Scale {
    mean: [f64; FEATURES],
    inverse_spread: [f64; FEATURES],
}

impl Scale {
    fn fit(known: &[[f64; FEATURES]]) -> Scale {
        let n = known.len().max(1) as f64;
        let mut mean = [0.0; FEATURES];
        let mut inverse_spread = [0.0; FEATURES];
        for j in 0..FEATURES {
            mean[j] = known.iter().map(|f| f[j]).sum::<f64>() / n;
            let variance = known.iter().map(|f| (f[j] - mean[j]).powi(2)).sum::<f64>() / n;
            // A feature that does not vary among the analysed samples cannot tell them apart.
            inverse_spread[j] = if variance > 1e-18 { 1.0 / variance.sqrt() } else { 0.0 };
        }
        Scale { mean, inverse_spread }
    }

    fn apply(&self, f: &[f64; FEATURES]) -> [f64; FEATURES] {
        std::array::from_fn(|j| (f[j] - self.mean[j]) * self.inverse_spread[j])
    }
}

/// Ridge least squares of each of the 8 attributes on (features, 1): solves
/// (XᵀX + εI) β = Xᵀy by Gaussian elimination with partial pivoting.
fn fit_linear(features: &[[f64; FEATURES]], vectors: &[Vector]) -> [[f64; FEATURES + 1]; DIMENSIONS] {
    const M: usize = FEATURES + 1;
    let row = |f: &[f64; FEATURES]| -> [f64; M] { std::array::from_fn(|j| if j < FEATURES { f[j] } else { 1.0 }) };
    let mut normal = [[0.0f64; M]; M];
    let mut rhs = [[0.0f64; DIMENSIONS]; M];
    for (f, v) in features.iter().zip(vectors) {
        let x = row(f);
        for a in 0..M {
            for b in 0..M {
                normal[a][b] += x[a] * x[b];
            }
            for j in 0..DIMENSIONS {
                rhs[a][j] += x[a] * f64::from(v[j]);
            }
        }
    }
    let ridge = 1e-3 * features.len().max(1) as f64;
    for (a, r) in normal.iter_mut().enumerate().take(FEATURES) {
        r[a] += ridge;
    }
    normal[FEATURES][FEATURES] += 1e-9;
    for col in 0..M {
        let pivot = (col..M).max_by(|&a, &b| normal[a][col].abs().total_cmp(&normal[b][col].abs())).unwrap_or(col);
        normal.swap(col, pivot);
        rhs.swap(col, pivot);
        let p = normal[col][col];
        if p.abs() < 1e-300 {
            continue;
        }
        let (pivot_row, pivot_rhs) = (normal[col], rhs[col]);
        for (r, (row, right)) in normal.iter_mut().zip(rhs.iter_mut()).enumerate() {
            let factor = row[col] / p;
            if r == col || factor == 0.0 {
                continue;
            }
            for (x, y) in row.iter_mut().zip(&pivot_row).skip(col) {
                *x -= factor * y;
            }
            for (x, y) in right.iter_mut().zip(&pivot_rhs) {
                *x -= factor * y;
            }
        }
    }
    let mut beta = [[0.0f64; M]; DIMENSIONS];
    for a in 0..M {
        let p = normal[a][a];
        for j in 0..DIMENSIONS {
            beta[j][a] = if p.abs() < 1e-300 { 0.0 } else { rhs[a][j] / p };
        }
    }
    beta
}

fn apply_linear(beta: &[[f64; FEATURES + 1]; DIMENSIONS], f: &[f64; FEATURES]) -> [f64; DIMENSIONS] {
    std::array::from_fn(|j| beta[j][FEATURES] + (0..FEATURES).map(|i| beta[j][i] * f[i]).sum::<f64>())
}

/// The screening's surrogate (step 2 above).
struct Surrogate {
    /// Standardisation of the features for the least-squares fit.
    plain: Scale,
    /// Standardisation and importance weighting for the neighbour search.
    weighted: Scale,
    beta: [[f64; FEATURES + 1]; DIMENSIONS],
    /// Weighted features of the analysed samples and their residuals from the fit.
    known: Vec<[f64; FEATURES]>,
    residuals: Vec<[f64; DIMENSIONS]>,
}

impl Surrogate {
    fn fit(features: &[[f64; FEATURES]], vectors: &[Vector]) -> Self {
        let plain = Scale::fit(features);
        let standardised: Vec<[f64; FEATURES]> = features.iter().map(|f| plain.apply(f)).collect();
        let beta = fit_linear(&standardised, vectors);
        let residuals = standardised
            .iter()
            .zip(vectors)
            .map(|(f, v)| {
                let p = apply_linear(&beta, f);
                std::array::from_fn(|j| f64::from(v[j]) - p[j])
            })
            .collect();
        // How much of the cluster vector's variance each feature explains alone: features that
        // do not predict the attributes should not decide who is a neighbour.
        let mut weighted = Scale::fit(features);
        let columns: Vec<(String, Vec<String>)> =
            (0..FEATURES).map(|j| (j.to_string(), features.iter().map(|f| f[j].to_string()).collect())).collect();
        for entry in influence(&columns, vectors, &CLUSTER_WEIGHTS) {
            if let Ok(j) = entry.param.parse::<usize>() {
                weighted.inverse_spread[j] *= entry.total.max(WEIGHT_FLOOR).sqrt();
            }
        }
        let known = features.iter().map(|f| weighted.apply(f)).collect();
        Surrogate { plain, weighted, beta, known, residuals }
    }

    fn predict(&self, features: &[f64; FEATURES]) -> Vector {
        let at = self.weighted.apply(features);
        let mut nearest: Vec<(f64, usize)> = self
            .known
            .iter()
            .enumerate()
            .map(|(i, k)| (k.iter().zip(&at).map(|(a, b)| (a - b) * (a - b)).sum::<f64>(), i))
            .collect();
        let k = NEIGHBOURS.clamp(1, nearest.len().max(1));
        if !nearest.is_empty() {
            nearest.select_nth_unstable_by(k - 1, |a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            nearest.truncate(k);
        }
        let (mut sum, mut weights) = ([0.0f64; DIMENSIONS], 0.0);
        for &(d2, i) in &nearest {
            let w = 1.0 / (d2.sqrt() + 1e-6);
            weights += w;
            for (s, r) in sum.iter_mut().zip(&self.residuals[i]) {
                *s += w * r;
            }
        }
        let base = apply_linear(&self.beta, &self.plain.apply(features));
        std::array::from_fn(|j| (base[j] + sum[j] / weights.max(f64::MIN_POSITIVE)) as f32)
    }
}

/// What the screening cost: candidates derived and the CPU wall time spent deriving them (and
/// the uniform round's samples), computing their features, predicting and picking.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct ScreeningCost {
    pub candidates: usize,
    pub screening_ms: f64,
}

/// Picks `count` of `predicted` by greedy maximin (step 3 above): `nearest` holds each
/// candidate's d² to the nearest sample so far and is updated with every pick.
fn farthest_points(predicted: &[Vector], nearest: &mut [f64], count: usize) -> Vec<usize> {
    let mut taken = vec![false; predicted.len()];
    let mut picks = Vec::with_capacity(count);
    for _ in 0..count {
        let best = (0..predicted.len()).filter(|&c| !taken[c]).fold(None, |b: Option<usize>, c| match b {
            Some(b) if nearest[b] >= nearest[c] => Some(b),
            _ => Some(c),
        });
        let Some(best) = best else { break };
        taken[best] = true;
        let pick = predicted[best];
        nearest
            .par_iter_mut()
            .zip(predicted)
            .for_each(|(d, p)| *d = d.min(weighted_distance2(p, &pick, &CLUSTER_WEIGHTS)));
        picks.push(best);
    }
    picks
}

/// Turns the uniform `source` (sample 0 and N uniform samples) into the adaptive one with the
/// same N: keeps the first [`uniform_count`] uniform samples, analyses them, then chooses and
/// analyses the others round by round as described above. Returns the analysis of every
/// sample, in index order, and the cost of the screening. `cancel` is checked between batches
/// and rounds; `images` receives every analysed sample's image (see [`analyze_range`]).
#[allow(clippy::too_many_arguments)]
pub fn sample_adaptively(
    engine: &mut AttributeEngine,
    source: &mut SampleSource,
    seed: u64,
    viewpoint: Viewpoint,
    resolution: u32,
    progress: &dyn Fn(usize),
    cancel: &CancelToken,
    mut images: Option<&mut dyn AnalysisImages>,
) -> Result<(SampleAnalysis, ScreeningCost), SampleError> {
    let SampleSource::Rules { specs, .. } = source else {
        return Err(SampleError::AdaptiveNeedsRules);
    };
    let samples = specs.len().saturating_sub(1);
    let uniform_end = 1 + uniform_count(samples);
    specs.truncate(uniform_end);
    let first = 0..uniform_end;
    let gpu = ReducePath::Gpu;
    let mut analysis =
        analyze_range(engine, source, first, viewpoint, resolution, gpu, progress, cancel, reborrow(&mut images))?;
    let mut cost = ScreeningCost::default();
    let remaining = samples + 1 - uniform_end;
    if remaining == 0 {
        return Ok((analysis, cost));
    }
    let SampleSource::Rules { rules, specs, pinned, limits } = source else {
        return Err(SampleError::AdaptiveNeedsRules);
    };
    let (rules, pinned, limits) = (rules.clone(), pinned.clone(), *limits);
    let t = Instant::now();
    // Every analysed sample derived once already, so none is left out here.
    let (mut known_features, mut known_vectors): (Vec<[f64; FEATURES]>, Vec<Vector>) =
        features_of(&rules, specs, &limits, viewpoint)
            .into_iter()
            .zip(analysis.vectors.iter().map(|v| v.0))
            .filter_map(|(f, v)| f.map(|f| (f, v)))
            .unzip();
    cost.screening_ms += t.elapsed().as_secs_f64() * 1e3;
    let rounds = ROUNDS.min(remaining);
    for round in 0..rounds {
        cancel.check()?;
        let start = source.len();
        let end = uniform_end + remaining * (round + 1) / rounds;
        let t = Instant::now();
        let SampleSource::Rules { specs, .. } = &mut *source else {
            return Err(SampleError::AdaptiveNeedsRules);
        };
        let round_seed = splitmix64(seed ^ start as u64);
        let pool: Vec<SampleSpec> = (0..(POOL_FACTOR * (end - start)) as u64)
            .map(|c| uniform_spec(&rules, splitmix64(round_seed ^ c), &specs[0], &pinned))
            .collect();
        cost.candidates += pool.len();
        let derived = features_of(&rules, &pool, &limits, viewpoint);
        let (pool, pool_features): (Vec<SampleSpec>, Vec<[f64; FEATURES]>) =
            pool.into_iter().zip(derived).filter_map(|(s, f)| f.map(|f| (s, f))).unzip();
        let surrogate = Surrogate::fit(&known_features, &known_vectors);
        let predicted: Vec<Vector> = pool_features.par_iter().map(|f| surrogate.predict(f)).collect();
        let mut nearest: Vec<f64> = predicted
            .par_iter()
            .map(|p| {
                known_vectors.iter().map(|v| weighted_distance2(p, v, &CLUSTER_WEIGHTS)).fold(f64::INFINITY, f64::min)
            })
            .collect();
        let picks = farthest_points(&predicted, &mut nearest, end - start);
        let mut chosen: Vec<Option<[f64; FEATURES]>> = Vec::with_capacity(end - start);
        for &i in &picks {
            specs.push(pool[i].clone());
            chosen.push(Some(pool_features[i]));
        }
        // Fewer candidates derived than samples to choose (a rule set whose derivations fail):
        // the uniform samples of the missing indices take their place, and fail the analysis as
        // the uniform sampling would.
        for i in specs.len()..end {
            specs.push(uniform_spec(&rules, splitmix64(seed ^ i as u64), &specs[0], &pinned));
            chosen.push(None);
        }
        cost.screening_ms += t.elapsed().as_secs_f64() * 1e3;
        let done = analysis.vectors.len();
        let advance = |d| progress(done + d);
        let round = start..end;
        let rest =
            analyze_range(engine, source, round, viewpoint, resolution, gpu, &advance, cancel, reborrow(&mut images))?;
        for (f, v) in chosen.iter().zip(&rest.vectors) {
            if let Some(f) = f {
                known_features.push(*f);
                known_vectors.push(v.0);
            }
        }
        analysis.vectors.extend(rest.vectors);
        analysis.descriptors.extend(rest.descriptors);
        analysis.face_counts.extend(rest.face_counts);
        analysis.timings.absorb(&rest.timings);
    }
    Ok((analysis, cost))
}
