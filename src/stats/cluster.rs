//! Weighted k-means++ clustering of the attribute vectors.
//!
//! Distance: d²(x, y) = Σ wⱼ (xⱼ − yⱼ)². Seeding: the first seed is always sample 0 (the default
//! model), the others by greedy D² sampling (each step draws a few candidates by D² and keeps the
//! one that lowers the potential most). Lloyd iterations run until no assignment changes (or
//! `max_iterations`); Hartigan's single-sample moves then leave the local optimum Lloyd stopped
//! in wherever moving one sample to another cluster lowers the inertia, and a last Lloyd pass
//! settles the centres. Each restart seeds from its own ChaCha8 stream (`seed`, stream = restart
//! index); the restart with the lowest inertia wins, ties to the lowest restart index. Restarts
//! run in parallel, but each is sequential with f64 sums in sample order, so the result does not
//! depend on the thread count.
//!
//! Plain k-means++ with Lloyd (the paper's procedure) settles in different local optima for
//! different seeds: on Petronas at 800 samples the held-out partitions of three seeds agreed at
//! an adjusted Rand index of 0.73 (BENCHMARKS.md, "Stable clusters"). Greedy seeding and the
//! local search reach the lower optimum that many restarts would, at little cost.
//!
//! Clusters are finally sorted by size, largest first (ties keep their seed order).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

/// Number of attributes per vector (a1, a2, a3, a4, a5', a6', a7, a8).
pub const DIMENSIONS: usize = crate::analysis::abi::ATTRIBUTE_COUNT;

/// An attribute vector, cluster variant.
pub type Vector = [f32; DIMENSIONS];

/// The paper's cluster weights for (a1, a2, a3, a4, a5', a6', a7, a8).
pub const CLUSTER_WEIGHTS: [f32; DIMENSIONS] = [0.10, 0.25, 0.30, 0.02, 0.05, 0.03, 0.05, 0.20];

#[derive(Clone, Debug, PartialEq)]
pub struct KMeansConfig<const D: usize = DIMENSIONS> {
    /// Requested number of clusters; clamped to [1, number of distinct vectors].
    pub k: usize,
    /// Independently seeded runs per round (at least one runs).
    pub restarts: usize,
    /// Further rounds of `restarts` runs follow until the lowest inertia has been reached by two
    /// runs (the optimum recurs) or this many runs were made; `None`: [`default_max_restarts`].
    pub max_restarts: Option<usize>,
    pub seed: u64,
    /// Upper bound on Lloyd iterations per restart.
    pub max_iterations: usize,
    pub weights: [f32; D],
}

impl<const D: usize> KMeansConfig<D> {
    /// The same settings for vectors of `W` dimensions weighted by `weights`.
    pub fn with_weights<const W: usize>(self, weights: [f32; W]) -> KMeansConfig<W> {
        let KMeansConfig { k, restarts, max_restarts, seed, max_iterations, weights: _ } = self;
        KMeansConfig { k, restarts, max_restarts, seed, max_iterations, weights }
    }
}

impl Default for KMeansConfig {
    fn default() -> Self {
        Self { k: 14, restarts: 8, max_restarts: None, seed: 0, max_iterations: 300, weights: CLUSTER_WEIGHTS }
    }
}

/// Most restarts the default makes: 64.
pub const FULL_RESTARTS: usize = 64;
/// Largest work n·k (vectors × clusters) that gets [`FULL_RESTARTS`]: 3,200 vectors into 14
/// clusters, which take 0.3–0.4 s.
const FULL_RESTART_WORK: usize = 3200 * 14;

/// The default cap on restarts for `n` vectors into `k` clusters: [`FULL_RESTARTS`] up to
/// 3,200 × 14, beyond that falling with the square of the work n·k. One restart costs about
/// n·k per Lloyd iteration and the iterations grow with n too, so the square keeps large runs
/// near the cost of 3,200 vectors (10,000 vectors into 14 clusters get 6: one round of
/// `restarts`, 8 by default), while up to 3,200 the search is as thorough as before.
pub fn default_max_restarts(n: usize, k: usize) -> usize {
    let work = n.saturating_mul(k.max(1));
    if work <= FULL_RESTART_WORK {
        return FULL_RESTARTS;
    }
    let share = FULL_RESTART_WORK as f64 / work as f64;
    (FULL_RESTARTS as f64 * share * share).floor() as usize
}

#[derive(Clone, Debug, PartialEq)]
pub struct Clustering<const D: usize = DIMENSIONS> {
    /// Cluster of each sample.
    pub assignment: Vec<usize>,
    /// Centre of each cluster, in attribute space (not weighted).
    pub centers: Vec<[f32; D]>,
    /// Σ over samples of d²(sample, its centre).
    pub inertia: f64,
    /// Number of members of each cluster; non-increasing.
    pub sizes: Vec<usize>,
    /// Members of each cluster, nearest to the centre first (ties to the lowest index).
    pub members: Vec<Vec<usize>>,
    /// Per cluster: sample 0 for the cluster that holds it, else the member nearest the centre.
    pub representatives: Vec<usize>,
    /// The cluster that holds sample 0.
    pub default_cluster: usize,
    /// The sample each cluster's centre was seeded from, in the winning restart.
    pub seeds: Vec<usize>,
    /// Which restart won.
    pub best_restart: usize,
    /// Final inertia of every restart made, in restart order.
    pub restart_inertias: Vec<f64>,
    /// Inertia after each assignment step of the winning restart's Lloyd runs, before and
    /// after the local search (the first entry is the assignment to the seeds); never increases.
    pub inertia_history: Vec<f64>,
    /// Lloyd iterations (centre updates) of the winning restart's last Lloyd run.
    pub iterations: usize,
    /// Whether that run stopped because no assignment changed.
    pub converged: bool,
}

impl<const D: usize> Clustering<D> {
    pub fn k(&self) -> usize {
        self.centers.len()
    }

    /// The same clustering with its centres in `W ≥ D` dimensions, padded with zeros.
    pub fn widen<const W: usize>(self) -> Clustering<W> {
        assert!(W >= D, "widen to fewer dimensions");
        let centers = self.centers.iter().map(|c| std::array::from_fn(|j| if j < D { c[j] } else { 0.0 })).collect();
        Clustering {
            assignment: self.assignment,
            centers,
            inertia: self.inertia,
            sizes: self.sizes,
            members: self.members,
            representatives: self.representatives,
            default_cluster: self.default_cluster,
            seeds: self.seeds,
            best_restart: self.best_restart,
            restart_inertias: self.restart_inertias,
            inertia_history: self.inertia_history,
            iterations: self.iterations,
            converged: self.converged,
        }
    }
}

/// d²(a, b) = Σ wⱼ (aⱼ − bⱼ)², accumulated in f64.
pub fn weighted_distance2<const D: usize>(a: &[f32; D], b: &[f32; D], weights: &[f32; D]) -> f64 {
    let mut sum = 0.0f64;
    for j in 0..D {
        let d = f64::from(a[j]) - f64::from(b[j]);
        sum += f64::from(weights[j]) * d * d;
    }
    sum
}

/// Number of vectors that differ in some dimension of positive weight: two vectors that differ
/// only where the weight is zero are at distance 0 and cannot seed different clusters.
pub fn distinct_count<const D: usize>(vectors: &[[f32; D]], weights: &[f32; D]) -> usize {
    let mut keys: Vec<[u32; D]> = vectors
        .iter()
        .map(|v| {
            let mut key = [0u32; D];
            for j in 0..D {
                if weights[j] > 0.0 {
                    // Adding 0.0 turns −0.0 into +0.0, so equal values get equal bits.
                    key[j] = (v[j] + 0.0).to_bits();
                }
            }
            key
        })
        .collect();
    keys.sort_unstable();
    keys.dedup();
    keys.len()
}

/// The RNG of one restart: ChaCha8 keyed by `seed`, one stream per restart.
pub fn restart_rng(seed: u64, restart: usize) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(restart as u64);
    rng
}

/// Candidates drawn per greedy k-means++ step: 2 + ⌊ln k⌋, as Arthur and Vassilvitskii suggest
/// (and scikit-learn uses).
fn seed_candidates(k: usize) -> usize {
    2 + (k as f64).ln().floor() as usize
}

/// Draws one sample with probability proportional to `nearest` (all of which are finite and
/// non-negative, with a positive `total`).
fn draw_by_d2(nearest: &[f64], total: f64, rng: &mut ChaCha8Rng) -> usize {
    let target = rng.gen::<f64>() * total;
    let mut cumulative = 0.0;
    for (i, &d) in nearest.iter().enumerate() {
        cumulative += d;
        if d > 0.0 && cumulative > target {
            return i;
        }
    }
    // Rounding may leave `target` just above the final cumulative sum; the last sample with
    // positive weight is then the draw.
    nearest.iter().rposition(|&d| d > 0.0).unwrap_or(0)
}

/// Greedy k-means++ seeding: sample 0 first; then each step draws a few candidates with
/// probability proportional to their d² to the nearest seed so far and keeps the one whose
/// addition leaves the lowest potential (Σ d² to the nearest seed; ties to the first drawn).
/// Returns at most `k` distinct seeds (fewer only when fewer distinct vectors exist). Empty
/// input gives no seeds.
pub fn kmeans_pp_seeds<const D: usize>(
    vectors: &[[f32; D]],
    k: usize,
    weights: &[f32; D],
    rng: &mut ChaCha8Rng,
) -> Vec<usize> {
    if vectors.is_empty() || k == 0 {
        return Vec::new();
    }
    let mut seeds = vec![0];
    let mut nearest: Vec<f64> = vectors.iter().map(|v| weighted_distance2(v, &vectors[0], weights)).collect();
    let candidates = seed_candidates(k);
    while seeds.len() < k {
        let total: f64 = nearest.iter().sum();
        // Every sample coincides with a seed (or the data are not finite): nothing to draw from.
        if total.is_nan() || total <= 0.0 {
            break;
        }
        let mut best: Option<(f64, usize, Vec<f64>)> = None;
        for _ in 0..candidates {
            let candidate = draw_by_d2(&nearest, total, rng);
            let seed_vector = vectors[candidate];
            let updated: Vec<f64> = nearest
                .iter()
                .zip(vectors)
                .map(|(&d, v)| d.min(weighted_distance2(v, &seed_vector, weights)))
                .collect();
            let potential: f64 = updated.iter().sum();
            if best.as_ref().is_none_or(|(p, _, _)| potential < *p) {
                best = Some((potential, candidate, updated));
            }
        }
        let Some((_, chosen, updated)) = best else { break };
        seeds.push(chosen);
        nearest = updated;
    }
    seeds
}

/// The outcome of Lloyd iterations from given starting centres.
#[derive(Clone, Debug, PartialEq)]
pub struct LloydRun<const D: usize = DIMENSIONS> {
    pub assignment: Vec<usize>,
    pub centers: Vec<[f32; D]>,
    /// Inertia after each assignment step, the first being the assignment to the initial centres.
    pub inertia_history: Vec<f64>,
    pub iterations: usize,
    pub converged: bool,
}

impl<const D: usize> LloydRun<D> {
    pub fn inertia(&self) -> f64 {
        self.inertia_history.last().copied().unwrap_or(0.0)
    }
}

/// Relative slack on the pruning bounds: distances carry rounding errors around 1e-16, so a
/// sample is only spared the full scan when its centre is nearest by a clear margin.
const BOUND_SLACK: f64 = 1e-9;

/// Lloyd's algorithm: assign every sample to its nearest centre (ties to the lowest centre),
/// move every centre to the mean of its members, repeat until no assignment changes or
/// `max_iterations` updates ran. The run always ends on an assignment step, so every sample is
/// assigned to its nearest final centre. A centre left without members moves to the sample
/// farthest from its own centre (ties to the lowest index), which keeps all K clusters alive
/// without raising the inertia.
///
/// The assignment step prunes with Hamerly's bounds (a lower bound on each sample's distance to
/// its second-nearest centre, and half the distance from each centre to its nearest other
/// centre); a sample is rescanned only when the bounds cannot prove its centre nearest, so the
/// result equals a full scan's exactly.
pub fn lloyd<const D: usize>(
    vectors: &[[f32; D]],
    initial_centers: &[[f32; D]],
    weights: &[f32; D],
    max_iterations: usize,
) -> LloydRun<D> {
    let k = initial_centers.len();
    let n = vectors.len();
    // f64 copies of f32 values, so the distances below are exactly those of weighted_distance2.
    let mut centers: Vec<[f64; D]> = initial_centers.iter().map(|c| c.map(f64::from)).collect();
    let weights64 = weights.map(f64::from);
    let vectors64: Vec<[f64; D]> = vectors.iter().map(|v| v.map(f64::from)).collect();
    let distance2 = |a: &[f64; D], b: &[f64; D]| -> f64 {
        let mut d = 0.0f64;
        for j in 0..D {
            let diff = a[j] - b[j];
            d += weights64[j] * diff * diff;
        }
        d
    };
    // Nearest centre (ties to the lowest), its d², and the d² of the second nearest.
    let scan = |v: &[f64; D], centers: &[[f64; D]]| -> (usize, f64, f64) {
        let (mut best, mut best_d, mut second_d) = (0usize, f64::INFINITY, f64::INFINITY);
        for (c, center) in centers.iter().enumerate() {
            let d = distance2(v, center);
            if d < best_d {
                second_d = best_d;
                best = c;
                best_d = d;
            } else if d < second_d {
                second_d = d;
            }
        }
        (best, best_d, second_d)
    };

    let mut assignment = vec![0usize; n];
    // d² of each sample to its centre, and a lower bound on the distance (not squared) to any
    // other centre.
    let mut distances = vec![0.0f64; n];
    let mut lower = vec![0.0f64; n];
    let mut inertia = 0.0f64;
    for (i, v) in vectors64.iter().enumerate() {
        let (best, best_d, second_d) = scan(v, &centers);
        assignment[i] = best;
        distances[i] = best_d;
        lower[i] = second_d.sqrt();
        inertia += best_d;
    }
    let mut inertia_history = vec![inertia];
    let mut iterations = 0;
    let mut converged = false;
    while iterations < max_iterations && k > 0 {
        let previous = centers.clone();
        let mut sums = vec![[0.0f64; D]; k];
        let mut counts = vec![0usize; k];
        for (v, &c) in vectors64.iter().zip(&assignment) {
            counts[c] += 1;
            for j in 0..D {
                sums[c][j] += v[j];
            }
        }
        let mut taken = vec![false; n];
        for c in 0..k {
            if counts[c] > 0 {
                // Centres are reported as f32; rounding them here makes the final assignment
                // exactly the nearest-centre assignment for the reported centres.
                centers[c] = sums[c].map(|s| f64::from((s / counts[c] as f64) as f32));
            } else {
                let farthest = (0..n).filter(|&i| !taken[i]).fold(None, |best: Option<usize>, i| match best {
                    Some(b) if distances[b] >= distances[i] => Some(b),
                    _ => Some(i),
                });
                if let Some(i) = farthest {
                    taken[i] = true;
                    centers[c] = vectors64[i];
                }
            }
        }
        iterations += 1;

        let moved: Vec<f64> = previous.iter().zip(&centers).map(|(a, b)| distance2(a, b).sqrt()).collect();
        // The largest and second-largest movement: a sample's other centres moved at most the
        // largest movement among centres other than its own.
        let (mut fastest, mut max_move, mut second_move) = (0usize, 0.0f64, 0.0f64);
        for (c, &m) in moved.iter().enumerate() {
            if m > max_move {
                second_move = max_move;
                max_move = m;
                fastest = c;
            } else if m > second_move {
                second_move = m;
            }
        }
        let half_gap: Vec<f64> = (0..k)
            .map(|c| {
                let nearest = (0..k)
                    .filter(|&o| o != c)
                    .map(|o| distance2(&centers[c], &centers[o]))
                    .fold(f64::INFINITY, f64::min);
                0.5 * nearest.sqrt()
            })
            .collect();

        let mut changed = false;
        let mut inertia = 0.0f64;
        for (i, v) in vectors64.iter().enumerate() {
            let own = assignment[i];
            let others_moved = if own == fastest { second_move } else { max_move };
            lower[i] -= others_moved;
            let d = distance2(v, &centers[own]);
            let bound = lower[i].max(half_gap[own]);
            if d.sqrt() * (1.0 + BOUND_SLACK) < bound * (1.0 - BOUND_SLACK) {
                distances[i] = d;
                inertia += d;
                continue;
            }
            let (best, best_d, second_d) = scan(v, &centers);
            changed |= own != best;
            assignment[i] = best;
            distances[i] = best_d;
            lower[i] = second_d.sqrt();
            inertia += best_d;
        }
        inertia_history.push(inertia);
        if !changed {
            converged = true;
            break;
        }
    }
    LloydRun {
        assignment,
        centers: centers.iter().map(|c| c.map(|x| x as f32)).collect(),
        inertia_history,
        iterations,
        converged,
    }
}

/// Relative margin by which a Hartigan move must lower the inertia, so rounding noise cannot
/// make a sample move back and forth.
const MOVE_MARGIN: f64 = 1e-12;

/// Hartigan's local search from `assignment` (every cluster non-empty): moving sample x from
/// cluster A (nₐ members, centre a) to cluster B (n_b, b) changes the inertia by
/// n_b/(n_b+1)·d²(x, b) − nₐ/(nₐ−1)·d²(x, a); every pass visits the samples in order and makes
/// each move that lowers it, updating both centres at once, until a pass moves nothing or
/// `max_passes` passes ran. A cluster never loses its last member. At a fixed point every sample
/// is strictly nearest to its own centre, so Lloyd's fixed points that are not Hartigan's are
/// left for a lower inertia. Returns the centres (the means of the final assignment) and the
/// number of moves made.
pub fn hartigan<const D: usize>(
    vectors: &[[f32; D]],
    assignment: &mut [usize],
    k: usize,
    weights: &[f32; D],
    max_passes: usize,
) -> (Vec<[f32; D]>, usize) {
    let weights64 = weights.map(f64::from);
    let mut sums = vec![[0.0f64; D]; k];
    let mut counts = vec![0usize; k];
    for (v, &c) in vectors.iter().zip(assignment.iter()) {
        counts[c] += 1;
        for j in 0..D {
            sums[c][j] += f64::from(v[j]);
        }
    }
    // d² from v to the mean of cluster c.
    let distance2 = |v: &[f32; D], sum: &[f64; D], count: usize| -> f64 {
        let mut d = 0.0;
        for j in 0..D {
            let diff = f64::from(v[j]) - sum[j] / count as f64;
            d += weights64[j] * diff * diff;
        }
        d
    };
    let mut moves = 0;
    for _ in 0..max_passes {
        let mut moved = false;
        for (i, v) in vectors.iter().enumerate() {
            let own = assignment[i];
            if counts[own] < 2 {
                continue;
            }
            let n = counts[own] as f64;
            let removal = n / (n - 1.0) * distance2(v, &sums[own], counts[own]);
            let mut best: Option<(usize, f64)> = None;
            for c in (0..k).filter(|&c| c != own && counts[c] > 0) {
                let m = counts[c] as f64;
                let addition = m / (m + 1.0) * distance2(v, &sums[c], counts[c]);
                if best.is_none_or(|(_, b)| addition < b) {
                    best = Some((c, addition));
                }
            }
            let Some((target, addition)) = best else { continue };
            if addition < removal * (1.0 - MOVE_MARGIN) {
                for j in 0..D {
                    sums[own][j] -= f64::from(v[j]);
                    sums[target][j] += f64::from(v[j]);
                }
                counts[own] -= 1;
                counts[target] += 1;
                assignment[i] = target;
                moves += 1;
                moved = true;
            }
        }
        if !moved {
            break;
        }
    }
    let centres = sums.iter().zip(&counts).map(|(sum, &count)| sum.map(|s| (s / count.max(1) as f64) as f32)).collect();
    (centres, moves)
}

/// Relative tolerance under which two restarts' inertias count as the same optimum.
const SAME_OPTIMUM: f64 = 1e-9;

/// Whether at least two restarts reached the lowest inertia `best`.
fn optimum_recurs(inertias: &[f64], best: f64) -> bool {
    inertias.iter().filter(|&&i| i <= best + SAME_OPTIMUM * best.abs()).count() >= 2
}

struct RestartRun<const D: usize> {
    seeds: Vec<usize>,
    run: LloydRun<D>,
    /// Inertia history of the Lloyd run before the local search.
    before_search: Vec<f64>,
}

/// One restart: greedy k-means++ seeds, Lloyd, Hartigan's local search, Lloyd again from its
/// centres (which keeps every sample at its nearest reported centre).
fn restart<const D: usize>(vectors: &[[f32; D]], k: usize, restart: usize, config: &KMeansConfig<D>) -> RestartRun<D> {
    let weights = &config.weights;
    let mut rng = restart_rng(config.seed, restart);
    let seeds = kmeans_pp_seeds(vectors, k, weights, &mut rng);
    let initial: Vec<[f32; D]> = seeds.iter().map(|&s| vectors[s]).collect();
    let first = lloyd(vectors, &initial, weights, config.max_iterations);
    let mut assignment = first.assignment.clone();
    let (centres, moves) = hartigan(vectors, &mut assignment, first.centers.len(), weights, config.max_iterations);
    if moves == 0 {
        return RestartRun { seeds, run: first, before_search: Vec::new() };
    }
    let run = lloyd(vectors, &centres, weights, config.max_iterations);
    RestartRun { seeds, run, before_search: first.inertia_history }
}

/// Clusters `vectors` (sample 0 is the default model) as docs/attributes.md describes.
pub fn cluster<const D: usize>(vectors: &[[f32; D]], config: &KMeansConfig<D>) -> Clustering<D> {
    if vectors.is_empty() {
        return Clustering {
            assignment: Vec::new(),
            centers: Vec::new(),
            inertia: 0.0,
            sizes: Vec::new(),
            members: Vec::new(),
            representatives: Vec::new(),
            default_cluster: 0,
            seeds: Vec::new(),
            best_restart: 0,
            restart_inertias: Vec::new(),
            inertia_history: Vec::new(),
            iterations: 0,
            converged: true,
        };
    }
    let weights = &config.weights;
    let k = config.k.max(1).min(distinct_count(vectors, weights));
    let round = config.restarts.max(1);
    let cap = config.max_restarts.unwrap_or_else(|| default_max_restarts(vectors.len(), k)).max(round);
    let mut runs: Vec<RestartRun<D>> = Vec::new();
    let (mut restart_inertias, mut best_restart) = (Vec::new(), 0);
    while runs.len() < cap {
        let first = runs.len();
        let round_runs: Vec<RestartRun<D>> =
            (first..(first + round).min(cap)).into_par_iter().map(|r| restart(vectors, k, r, config)).collect();
        runs.extend(round_runs);
        restart_inertias = runs.iter().map(|r| r.run.inertia()).collect();
        best_restart = (0..runs.len())
            .min_by(|&a, &b| restart_inertias[a].total_cmp(&restart_inertias[b]).then(a.cmp(&b)))
            .unwrap_or(0);
        if optimum_recurs(&restart_inertias, restart_inertias[best_restart]) {
            break;
        }
    }
    let RestartRun { seeds, run, before_search } = runs.swap_remove(best_restart);

    let k = run.centers.len();
    let mut raw_sizes = vec![0usize; k];
    for &c in &run.assignment {
        raw_sizes[c] += 1;
    }
    // Stable sort: equal sizes keep seed order, so the default's seed cluster stays ahead of ties.
    let mut order: Vec<usize> = (0..k).collect();
    order.sort_by(|&a, &b| raw_sizes[b].cmp(&raw_sizes[a]));
    let mut rank = vec![0usize; k];
    for (new, &old) in order.iter().enumerate() {
        rank[old] = new;
    }
    let assignment: Vec<usize> = run.assignment.iter().map(|&c| rank[c]).collect();
    let centers: Vec<[f32; D]> = order.iter().map(|&old| run.centers[old]).collect();
    let sizes: Vec<usize> = order.iter().map(|&old| raw_sizes[old]).collect();
    let seeds: Vec<usize> = order.iter().map(|&old| seeds[old]).collect();

    let mut members: Vec<Vec<(f64, usize)>> = vec![Vec::new(); k];
    for (i, (&c, v)) in assignment.iter().zip(vectors).enumerate() {
        members[c].push((weighted_distance2(v, &centers[c], weights), i));
    }
    let members: Vec<Vec<usize>> = members
        .into_iter()
        .map(|mut m| {
            m.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            m.into_iter().map(|(_, i)| i).collect()
        })
        .collect();
    let default_cluster = assignment[0];
    let representatives: Vec<usize> =
        members.iter().enumerate().map(|(c, m)| if c == default_cluster { 0 } else { m[0] }).collect();

    Clustering {
        assignment,
        centers,
        inertia: run.inertia(),
        sizes,
        members,
        representatives,
        default_cluster,
        seeds,
        best_restart,
        restart_inertias,
        inertia_history: before_search.into_iter().chain(run.inertia_history).collect(),
        iterations: run.iterations,
        converged: run.converged,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    #[test]
    fn distinct_count_ignores_zero_weight_dimensions_and_signed_zero() {
        let mut w = [1.0; DIMENSIONS];
        let a = [0.0; DIMENSIONS];
        let mut b = a;
        b[3] = -0.0;
        assert_eq!(distinct_count(&[a, b], &w), 1);
        b[3] = 0.5;
        assert_eq!(distinct_count(&[a, b], &w), 2);
        w[3] = 0.0;
        assert_eq!(distinct_count(&[a, b], &w), 1);
    }

    /// Plain Lloyd without pruning, the definition the pruned version must match exactly.
    fn brute_force_lloyd(
        vectors: &[Vector],
        initial: &[Vector],
        weights: &[f32; DIMENSIONS],
        max_iterations: usize,
    ) -> LloydRun {
        let nearest = |v: &Vector, centers: &[Vector]| {
            let mut best = (0usize, f64::INFINITY);
            for (c, center) in centers.iter().enumerate() {
                let d = weighted_distance2(v, center, weights);
                if d < best.1 {
                    best = (c, d);
                }
            }
            best
        };
        let mut centers = initial.to_vec();
        let assign =
            |centers: &[Vector]| -> (Vec<usize>, Vec<f64>) { vectors.iter().map(|v| nearest(v, centers)).unzip() };
        let (mut assignment, mut distances) = assign(&centers);
        let mut history = vec![distances.iter().sum::<f64>()];
        let (mut iterations, mut converged) = (0, false);
        while iterations < max_iterations {
            let mut taken = vec![false; vectors.len()];
            for (c, center) in centers.iter_mut().enumerate() {
                let members: Vec<usize> = (0..vectors.len()).filter(|&i| assignment[i] == c).collect();
                if members.is_empty() {
                    let mut far: Option<usize> = None;
                    for i in (0..vectors.len()).filter(|&i| !taken[i]) {
                        if far.is_none_or(|b| distances[i] > distances[b]) {
                            far = Some(i);
                        }
                    }
                    if let Some(i) = far {
                        taken[i] = true;
                        *center = vectors[i];
                    }
                } else {
                    *center = std::array::from_fn(|j| {
                        let sum: f64 = members.iter().map(|&i| f64::from(vectors[i][j])).sum();
                        (sum / members.len() as f64) as f32
                    });
                }
            }
            iterations += 1;
            let (next, next_distances) = assign(&centers);
            history.push(next_distances.iter().sum());
            let changed = next != assignment;
            (assignment, distances) = (next, next_distances);
            if !changed {
                converged = true;
                break;
            }
        }
        LloydRun { assignment, centers, inertia_history: history, iterations, converged }
    }

    #[test]
    fn pruned_lloyd_equals_a_full_scan() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        for trial in 0..6 {
            // Uniform noise has no structure and many near-ties, the hardest case for pruning.
            let vectors: Vec<Vector> = (0..1500).map(|_| std::array::from_fn(|_| rng.gen::<f32>())).collect();
            let k = [2, 5, 14, 14, 30, 1][trial];
            let seeds = kmeans_pp_seeds(&vectors, k, &CLUSTER_WEIGHTS, &mut restart_rng(trial as u64, 0));
            let initial: Vec<Vector> = seeds.iter().map(|&s| vectors[s]).collect();
            assert_eq!(
                lloyd(&vectors, &initial, &CLUSTER_WEIGHTS, 300),
                brute_force_lloyd(&vectors, &initial, &CLUSTER_WEIGHTS, 300)
            );
        }
    }

    #[test]
    fn empty_clusters_are_refilled_by_the_farthest_sample() {
        let vectors: Vec<Vector> =
            [0.0f32, 1.0, 10.0].iter().map(|&x| [x, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]).collect();
        // The third centre starts far from everything and loses all members.
        let initial = [vectors[0], vectors[1], [100.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]];
        let run = lloyd(&vectors, &initial, &[1.0; DIMENSIONS], 10);
        assert!(run.converged);
        let mut used = run.assignment.clone();
        used.sort_unstable();
        used.dedup();
        assert_eq!(used.len(), 3, "{run:?}");
        assert_eq!(run.inertia(), 0.0);
    }
}
