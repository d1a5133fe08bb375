//! Measures of how well a set of samples and its clustering describe a rule set's space, taken
//! against held-out samples: agreement of two clusterings on the held-out set (adjusted Rand
//! index), held-out cost, and coverage (how far a held-out sample lies from the nearest drawn
//! one). `thumbgal study` reports them; BENCHMARKS.md quotes them.

use crate::stats::cluster::{weighted_distance2, Vector, DIMENSIONS};

/// Nearest centre of every vector (ties to the lowest centre) and its d². No centres: every
/// vector gets centre 0 at infinite distance.
pub fn assign_nearest(vectors: &[Vector], centres: &[Vector], weights: &[f32; DIMENSIONS]) -> (Vec<usize>, Vec<f64>) {
    vectors
        .iter()
        .map(|v| {
            centres.iter().enumerate().fold((0, f64::INFINITY), |best, (c, centre)| {
                let d = weighted_distance2(v, centre, weights);
                if d < best.1 {
                    (c, d)
                } else {
                    best
                }
            })
        })
        .unzip()
}

/// Mean d² of the vectors to their nearest centre: the k-means objective on data the clustering
/// has not seen.
pub fn held_out_cost(vectors: &[Vector], centres: &[Vector], weights: &[f32; DIMENSIONS]) -> f64 {
    let (_, d2) = assign_nearest(vectors, centres, weights);
    if d2.is_empty() {
        return 0.0;
    }
    d2.iter().sum::<f64>() / d2.len() as f64
}

fn pairs(n: u64) -> f64 {
    (n * n.saturating_sub(1)) as f64 / 2.0
}

/// Adjusted Rand index of two partitions of the same items (Hubert and Arabie 1985): 1 for
/// identical partitions (up to relabelling), about 0 for independent ones. Two partitions that
/// each put everything in one cluster agree perfectly (1).
pub fn adjusted_rand_index(a: &[usize], b: &[usize]) -> f64 {
    assert_eq!(a.len(), b.len(), "the partitions must cover the same items");
    let rows = a.iter().max().map_or(0, |m| m + 1);
    let cols = b.iter().max().map_or(0, |m| m + 1);
    let mut table = vec![0u64; rows * cols];
    for (&x, &y) in a.iter().zip(b) {
        table[x * cols + y] += 1;
    }
    let mut row_sums = vec![0u64; rows];
    let mut col_sums = vec![0u64; cols];
    for x in 0..rows {
        for y in 0..cols {
            row_sums[x] += table[x * cols + y];
            col_sums[y] += table[x * cols + y];
        }
    }
    let index: f64 = table.iter().map(|&n| pairs(n)).sum();
    let row_pairs: f64 = row_sums.iter().map(|&n| pairs(n)).sum();
    let col_pairs: f64 = col_sums.iter().map(|&n| pairs(n)).sum();
    let expected = row_pairs * col_pairs / pairs(a.len() as u64).max(1.0);
    let maximum = 0.5 * (row_pairs + col_pairs);
    if maximum == expected {
        return 1.0;
    }
    (index - expected) / (maximum - expected)
}

/// Weighted distance (not squared) from every held-out vector to the nearest drawn vector.
pub fn nearest_drawn_distances(held_out: &[Vector], drawn: &[Vector], weights: &[f32; DIMENSIONS]) -> Vec<f64> {
    let (_, d2) = assign_nearest(held_out, drawn, weights);
    d2.into_iter().map(f64::sqrt).collect()
}

/// The p-th percentile (p in [0, 100]) by linear interpolation between order statistics; NaN
/// for no values.
pub fn percentile(values: &[f64], p: f64) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    let rank = (p / 100.0).clamp(0.0, 1.0) * (sorted.len() - 1) as f64;
    let (lo, hi) = (rank.floor() as usize, rank.ceil() as usize);
    sorted[lo] + (sorted[hi] - sorted[lo]) * (rank - lo as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ari_is_one_for_relabelled_partitions_and_near_zero_for_unrelated_ones() {
        let a = [0, 0, 1, 1, 2, 2];
        assert_eq!(adjusted_rand_index(&a, &[2, 2, 0, 0, 1, 1]), 1.0);
        assert!(adjusted_rand_index(&a, &[0, 1, 0, 1, 0, 1]) < 0.0);
        // Contingency table [[4, 1, 0], [1, 3, 1], [1, 0, 4]]: index 15, row pairs 30, column
        // pairs 31 of 105, so ARI = (15 − 30·31/105) / (30.5 − 30·31/105) = 0.2838.
        let x = [0, 0, 0, 0, 0, 1, 1, 1, 1, 1, 2, 2, 2, 2, 2];
        let y = [0, 0, 0, 0, 1, 0, 1, 1, 1, 2, 0, 2, 2, 2, 2];
        assert!((adjusted_rand_index(&x, &y) - 0.2838).abs() < 1e-3, "{}", adjusted_rand_index(&x, &y));
    }

    #[test]
    fn percentile_interpolates() {
        let v = [4.0, 1.0, 3.0, 2.0, 5.0];
        assert_eq!(percentile(&v, 0.0), 1.0);
        assert_eq!(percentile(&v, 50.0), 3.0);
        assert_eq!(percentile(&v, 95.0), 4.8);
        assert!(percentile(&[], 95.0).is_nan());
    }
}
