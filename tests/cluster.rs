//! Weighted k-means++ (SPEC §7): seeding rule, Lloyd invariants, restarts, determinism, weights.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use thumbgal::cluster::{
    cluster, kmeans_pp_seeds, lloyd, restart_rng, weighted_distance2, Clustering, KMeansConfig, Vector, CLUSTER_WEIGHTS,
};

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
    let many = cluster(&vectors, &KMeansConfig { restarts: 8, ..config(14, 3) });
    assert_eq!(many.restart_inertias.len(), 8);
    let best = many.restart_inertias.iter().copied().fold(f64::INFINITY, f64::min);
    assert_eq!(many.inertia, best);
    assert_eq!(many.restart_inertias[many.best_restart], best);
    assert!(many.restart_inertias[..many.best_restart].iter().all(|&i| i > best), "ties go to the lowest restart");
    // Restart 0 uses the same stream with or without further restarts, so more restarts never hurt.
    let one = cluster(&vectors, &KMeansConfig { restarts: 1, ..config(14, 3) });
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
