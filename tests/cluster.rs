//! Weighted k-means++: seeding rule, Lloyd and Hartigan invariants, restarts, determinism,
//! weights, and reaching a known optimum from every seed.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use thumbgal::stats::cluster::{
    cluster, default_max_restarts, hartigan, kmeans_pp_seeds, lloyd, restart_rng, weighted_distance2, Clustering,
    KMeansConfig, Vector, CLUSTER_WEIGHTS,
};
use thumbgal::stats::study::adjusted_rand_index;

/// `n` vectors in [0, 1]⁸ around `blobs` random centres, so there is real cluster structure.
fn blobs(n: usize, blobs: usize, seed: u64) -> Vec<Vector> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let centres: Vec<Vector> = (0..blobs).map(|_| std::array::from_fn(|_| rng.gen_range(0.1..0.9))).collect();
    (0..n)
        .map(|_| {
            let c = centres[rng.gen_range(0..blobs)];
            std::array::from_fn(|j| (c[j] + rng.gen_range(-0.08..0.08f32)).clamp(0.0, 1.0))
        })
        .collect()
}

fn config(k: usize, seed: u64) -> KMeansConfig {
    KMeansConfig { k, seed, ..KMeansConfig::default() }
}

fn check_nearest_centre(vectors: &[Vector], c: &Clustering, weights: &[f32; 8]) {
    for (i, v) in vectors.iter().enumerate() {
        let own = weighted_distance2(v, &c.centers[c.assignment[i]], weights);
        for (k, centre) in c.centers.iter().enumerate() {
            let d = weighted_distance2(v, centre, weights);
            assert!(own <= d, "sample {i} is in cluster {} at d²={own} but centre {k} is at d²={d}", c.assignment[i]);
        }
    }
}

#[test]
fn the_default_is_always_the_first_seed() {
    let vectors = blobs(300, 6, 1);
    for restart in 0..50 {
        let mut rng = restart_rng(restart as u64 * 7919, restart);
        let seeds = kmeans_pp_seeds(&vectors, 14, &CLUSTER_WEIGHTS, &mut rng);
        assert_eq!(seeds[0], 0);
        assert_eq!(seeds.len(), 14);
        let mut unique = seeds.clone();
        unique.sort_unstable();
        unique.dedup();
        assert_eq!(unique.len(), 14, "seeds repeat: {seeds:?}");
    }
    // Even when sample 0 is an outlier far from every blob.
    let mut with_outlier = vectors.clone();
    with_outlier[0] = [1.0; 8];
    for seed in 0..20 {
        let c = cluster(&with_outlier, &config(10, seed));
        assert!(c.seeds.contains(&0), "{:?}", c.seeds);
        assert_eq!(c.representatives[c.default_cluster], 0);
        // The outlier sits alone: its cluster's centre was seeded from it and never moved.
        assert_eq!(c.seeds[c.default_cluster], 0);
    }
}

#[test]
fn every_sample_ends_at_its_nearest_centre() {
    for seed in 0..5 {
        let vectors = blobs(800, 9, seed);
        let c = cluster(&vectors, &config(14, seed));
        check_nearest_centre(&vectors, &c, &CLUSTER_WEIGHTS);
        // Also when the iteration cap stops Lloyd before convergence.
        let capped = cluster(&vectors, &KMeansConfig { max_iterations: 1, ..config(14, seed) });
        check_nearest_centre(&vectors, &capped, &CLUSTER_WEIGHTS);
        assert!(capped.iterations <= 1);
    }
}

#[test]
fn inertia_never_increases_across_lloyd_iterations() {
    for seed in 0..10 {
        let vectors = blobs(1000, 12, 100 + seed);
        let mut rng = restart_rng(seed, 0);
        let seeds = kmeans_pp_seeds(&vectors, 14, &CLUSTER_WEIGHTS, &mut rng);
        let initial: Vec<Vector> = seeds.iter().map(|&s| vectors[s]).collect();
        let run = lloyd(&vectors, &initial, &CLUSTER_WEIGHTS, 500);
        assert!(run.converged);
        assert_eq!(run.inertia_history.len(), run.iterations + 1);
        for pair in run.inertia_history.windows(2) {
            // Centres are rounded to f32 after each mean; allow that rounding and nothing more.
            assert!(pair[1] <= pair[0] * (1.0 + 1e-12), "inertia rose: {:?}", run.inertia_history);
        }
        assert!(run.inertia_history.last() < run.inertia_history.first(), "Lloyd made no progress");
        let c = cluster(&vectors, &config(14, seed));
        assert_eq!(c.inertia, *c.inertia_history.last().expect("history"));
    }
}

#[test]
fn restarts_keep_the_best() {
    let vectors = blobs(600, 20, 7);
    let many = cluster(&vectors, &KMeansConfig { restarts: 8, max_restarts: Some(8), ..config(14, 3) });
    assert_eq!(many.restart_inertias.len(), 8);
    let best = many.restart_inertias.iter().copied().fold(f64::INFINITY, f64::min);
    assert_eq!(many.inertia, best);
    assert_eq!(many.restart_inertias[many.best_restart], best);
    assert!(many.restart_inertias[..many.best_restart].iter().all(|&i| i > best), "ties go to the lowest restart");
    // Restart 0 uses the same stream with or without further restarts, so more restarts never hurt.
    let one = cluster(&vectors, &KMeansConfig { restarts: 1, max_restarts: Some(1), ..config(14, 3) });
    assert_eq!(one.restart_inertias[0], many.restart_inertias[0]);
    assert!(many.inertia <= one.inertia);
    // With 20 blobs and 14 clusters the restarts really differ.
    assert!(many.restart_inertias.iter().any(|&i| i != many.restart_inertias[0]));
}

#[test]
fn same_seed_gives_identical_clusters_on_any_thread_count() {
    let vectors = blobs(2000, 10, 11);
    let reference = cluster(&vectors, &config(14, 42));
    assert_eq!(cluster(&vectors, &config(14, 42)), reference);
    for threads in [1, 3] {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("thread pool");
        assert_eq!(pool.install(|| cluster(&vectors, &config(14, 42))), reference, "{threads} threads");
    }
    assert_ne!(cluster(&vectors, &config(14, 43)).restart_inertias, reference.restart_inertias);
}

#[test]
fn clusters_are_sorted_by_size_and_members_by_distance() {
    let vectors = blobs(500, 8, 5);
    let c = cluster(&vectors, &config(14, 9));
    assert_eq!(c.k(), 14);
    assert!(c.sizes.windows(2).all(|w| w[0] >= w[1]), "{:?}", c.sizes);
    assert_eq!(c.sizes.iter().sum::<usize>(), vectors.len());
    for (k, members) in c.members.iter().enumerate() {
        assert_eq!(members.len(), c.sizes[k]);
        assert!(members.iter().all(|&i| c.assignment[i] == k));
        let d: Vec<f64> =
            members.iter().map(|&i| weighted_distance2(&vectors[i], &c.centers[k], &CLUSTER_WEIGHTS)).collect();
        assert!(d.windows(2).all(|w| w[0] <= w[1]));
        if k != c.default_cluster {
            assert_eq!(c.representatives[k], members[0]);
        }
    }
    assert_eq!(c.assignment[0], c.default_cluster);
    assert_eq!(c.representatives[c.default_cluster], 0);
}

#[test]
fn k_larger_than_the_distinct_vectors_is_clamped() {
    let distinct: Vec<Vector> = (0..5).map(|i| [i as f32 / 4.0; 8]).collect();
    let vectors: Vec<Vector> = (0..40).map(|i| distinct[i % 5]).collect();
    let c = cluster(&vectors, &config(14, 0));
    assert_eq!(c.k(), 5);
    assert_eq!(c.inertia, 0.0);
    assert_eq!(c.sizes, vec![8; 5]);
    for members in &c.members {
        assert!(members.iter().all(|&i| vectors[i] == vectors[members[0]]));
    }

    let all_equal = vec![[0.3f32; 8]; 10];
    let c = cluster(&all_equal, &config(14, 0));
    assert_eq!((c.k(), c.representatives.clone(), c.sizes.clone()), (1, vec![0], vec![10]));

    let c = cluster(&[], &config(14, 0));
    assert_eq!(c.k(), 0);
    assert!(c.assignment.is_empty());

    let c = cluster(&vectors, &config(0, 0));
    assert_eq!(c.k(), 1, "k = 0 still gives one cluster");
}

/// Four groups on a 2×2 grid of the first two attributes: x ∈ {0, 1}, y ∈ {0, 1}.
fn grid() -> Vec<Vector> {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    (0..200)
        .map(|i| {
            let (x, y) = ((i % 2) as f32, ((i / 2) % 2) as f32);
            let mut v = [0.5f32; 8];
            v[0] = x + rng.gen_range(-0.05..0.05);
            v[1] = y + rng.gen_range(-0.05..0.05);
            v
        })
        .collect()
}

/// Whether the two clusters are exactly the two halves of `attribute` (below / above 0.5).
fn splits_on(vectors: &[Vector], c: &Clustering, attribute: usize) -> bool {
    let side = |i: usize| vectors[i][attribute] > 0.5;
    (0..vectors.len()).all(|i| (c.assignment[i] == c.assignment[0]) == (side(i) == side(0)))
}

#[test]
fn weights_decide_which_attributes_separate_clusters() {
    let vectors = grid();
    let mut only_x = [0.0; 8];
    only_x[0] = 1.0;
    let mut only_y = [0.0; 8];
    only_y[1] = 1.0;
    for seed in 0..5 {
        let cx = cluster(&vectors, &KMeansConfig { weights: only_x, ..config(2, seed) });
        assert!(splits_on(&vectors, &cx, 0) && !splits_on(&vectors, &cx, 1), "weight on x only must split on x");
        let cy = cluster(&vectors, &KMeansConfig { weights: only_y, ..config(2, seed) });
        assert!(splits_on(&vectors, &cy, 1) && !splits_on(&vectors, &cy, 0), "weight on y only must split on y");
        // Both weighted, y ten times more: d² is dominated by y, so two clusters split on y.
        let mut mostly_y = [0.0; 8];
        mostly_y[0] = 0.1;
        mostly_y[1] = 1.0;
        let cm = cluster(&vectors, &KMeansConfig { weights: mostly_y, ..config(2, seed) });
        assert!(splits_on(&vectors, &cm, 1));
    }
    // Scaling every weight by the same factor scales d² and changes nothing else.
    let a = cluster(&vectors, &config(4, 1));
    let b = cluster(&vectors, &KMeansConfig { weights: CLUSTER_WEIGHTS.map(|w| w * 4.0), ..config(4, 1) });
    assert_eq!(a.assignment, b.assignment);
    assert!((b.inertia - 4.0 * a.inertia).abs() <= 1e-9 * b.inertia);
    // A zero weight makes vectors that differ only there identical: one cluster, not two.
    let mut twins = vec![[0.2f32; 8]; 6];
    for v in twins.iter_mut().skip(3) {
        v[5] = 0.9;
    }
    let mut no_a6 = CLUSTER_WEIGHTS;
    no_a6[5] = 0.0;
    assert_eq!(cluster(&twins, &KMeansConfig { weights: no_a6, ..config(14, 0) }).k(), 1);
    assert_eq!(cluster(&twins, &config(14, 0)).k(), 2);
}

#[test]
fn rounds_of_restarts_continue_until_the_optimum_recurs() {
    let vectors = blobs(600, 20, 7);
    let c = cluster(&vectors, &KMeansConfig { restarts: 4, max_restarts: Some(400), ..config(14, 3) });
    let made = c.restart_inertias.len();
    assert_eq!(made % 4, 0, "whole rounds only: {made}");
    let at_best = |inertias: &[f64], best: f64| inertias.iter().filter(|&&i| i <= best * (1.0 + 1e-9)).count();
    assert!(at_best(&c.restart_inertias, c.inertia) >= 2, "{:?}", c.restart_inertias);
    // The round before the last had not seen the optimum twice.
    let before = &c.restart_inertias[..made - 4];
    let best_before = before.iter().copied().fold(f64::INFINITY, f64::min);
    assert!(before.is_empty() || at_best(before, best_before) < 2);
    // A cap below one round still runs the round; a cap of one round runs exactly one.
    let capped = cluster(&vectors, &KMeansConfig { restarts: 4, max_restarts: Some(4), ..config(14, 3) });
    assert_eq!(capped.restart_inertias, c.restart_inertias[..4].to_vec());
}

#[test]
fn the_default_restart_cap_keeps_64_up_to_3200_samples_and_falls_beyond() {
    assert_eq!(default_max_restarts(200, 14), 64);
    assert_eq!(default_max_restarts(3200, 14), 64);
    assert_eq!(default_max_restarts(6400, 7), 64, "half the clusters, twice the samples: the same work");
    assert_eq!(default_max_restarts(6400, 14), 16);
    assert_eq!(default_max_restarts(10_000, 14), 6);
    let caps: Vec<usize> = (3200..20_000).step_by(100).map(|n| default_max_restarts(n, 14)).collect();
    assert!(caps.windows(2).all(|w| w[1] <= w[0]), "{caps:?}");
    // The cap below one round still runs the round: 10,000 vectors make exactly 8 restarts.
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let noise: Vec<Vector> = (0..10_000).map(|_| std::array::from_fn(|_| rng.gen::<f32>())).collect();
    assert_eq!(cluster(&noise, &config(14, 1)).restart_inertias.len(), 8);
}

#[test]
fn hartigan_moves_only_lower_the_inertia_and_end_at_a_fixed_point() {
    let mut moved_somewhere = false;
    for seed in 0..8 {
        // Uniform noise: Lloyd stops in many local optima that single moves can still improve.
        let mut rng = ChaCha8Rng::seed_from_u64(300 + seed);
        let vectors: Vec<Vector> = (0..700).map(|_| std::array::from_fn(|_| rng.gen::<f32>())).collect();
        let seeds = kmeans_pp_seeds(&vectors, 14, &CLUSTER_WEIGHTS, &mut restart_rng(seed, 0));
        let initial: Vec<Vector> = seeds.iter().map(|&s| vectors[s]).collect();
        let run = lloyd(&vectors, &initial, &CLUSTER_WEIGHTS, 500);
        let mut assignment = run.assignment.clone();
        let (centres, moves) = hartigan(&vectors, &mut assignment, 14, &CLUSTER_WEIGHTS, 500);
        moved_somewhere |= moves > 0;
        let cost = |centres: &[Vector], assignment: &[usize]| -> f64 {
            vectors.iter().zip(assignment).map(|(v, &c)| weighted_distance2(v, &centres[c], &CLUSTER_WEIGHTS)).sum()
        };
        assert!(cost(&centres, &assignment) <= run.inertia() * (1.0 + 1e-9));
        let mut counts = [0usize; 14];
        for &c in &assignment {
            counts[c] += 1;
        }
        assert!(counts.iter().all(|&n| n > 0), "a cluster was emptied: {counts:?}");
        // Hartigan's fixed point: no single move lowers the inertia.
        for (i, v) in vectors.iter().enumerate() {
            let own = assignment[i];
            if counts[own] < 2 {
                continue;
            }
            let n = counts[own] as f64;
            let removal = n / (n - 1.0) * weighted_distance2(v, &centres[own], &CLUSTER_WEIGHTS);
            for (c, centre) in centres.iter().enumerate().filter(|&(c, _)| c != own) {
                let m = counts[c] as f64;
                let addition = m / (m + 1.0) * weighted_distance2(v, centre, &CLUSTER_WEIGHTS);
                assert!(addition >= removal * (1.0 - 1e-6), "sample {i} would gain by moving to {c}");
            }
        }
    }
    assert!(moved_somewhere, "Lloyd's fixed points were all Hartigan's: the test shows nothing");
}

/// 14 groups of unequal sizes (4 to 160 samples) around centres at least 0.15 apart in the
/// weighted metric, within ±0.03 of them in every attribute (a radius of about 0.02): the
/// partition into those groups is the optimum by a wide margin, and the small groups are easy to
/// miss for a single k-means++ run.
fn known_partition(seed: u64) -> (Vec<Vector>, Vec<usize>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut centres: Vec<Vector> = Vec::new();
    while centres.len() < 14 {
        let c: Vector = std::array::from_fn(|_| rng.gen_range(0.0..1.0));
        if centres.iter().all(|o| weighted_distance2(&c, o, &CLUSTER_WEIGHTS).sqrt() >= 0.15) {
            centres.push(c);
        }
    }
    let mut vectors = Vec::new();
    let mut truth = Vec::new();
    for (g, c) in centres.iter().enumerate() {
        for _ in 0..4 + 12 * g {
            vectors.push(std::array::from_fn(|j| c[j] + rng.gen_range(-0.03..0.03f32)));
            truth.push(g);
        }
    }
    // Shuffle so that sample 0 (the first seed) comes from any group.
    for i in (1..vectors.len()).rev() {
        let j = rng.gen_range(0..=i);
        vectors.swap(i, j);
        truth.swap(i, j);
    }
    (vectors, truth)
}

#[test]
fn every_seed_finds_the_known_optimal_partition() {
    let mut single_misses = 0;
    for space in 0..3 {
        let (vectors, truth) = known_partition(50 + space);
        for seed in 0..10 {
            let c = cluster(&vectors, &config(14, seed));
            let single = cluster(&vectors, &KMeansConfig { restarts: 1, max_restarts: Some(1), ..config(14, seed) });
            let ari = adjusted_rand_index(&c.assignment, &truth);
            assert_eq!(ari, 1.0, "space {space}, seed {seed}: ARI {ari}, sizes {:?}", c.sizes);
            assert_eq!(c.seeds[c.default_cluster], 0, "sample 0 seeds its own cluster");
            single_misses += usize::from(adjusted_rand_index(&single.assignment, &truth) < 1.0);
        }
    }
    assert!(single_misses > 0, "one restart always found the optimum: the space is too easy to test anything");
}
