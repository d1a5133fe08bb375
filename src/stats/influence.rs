//! Parameter influence: for every sampled parameter, the share of each attribute's variance it
//! explains alone (the first-order sensitivity index S = Var(E[a | p]) / Var(a)), and the same
//! for the whole √w-scaled cluster vector (variances summed over its components).
//!
//! The estimator works on the given samples (no extra renders): the samples are grouped by the
//! parameter's value (one group per value of an enumeration, a boolean, a start shape or an
//! integer with few values; otherwise equal-count bins of the sorted values, ⌊∛n⌉ of them) and
//! the between-group share of the variance is corrected for its bias, ω² of the one-way
//! analysis of variance:
//! S = (SS_between − (G − 1)·MS_within) / (SS_total + MS_within), clamped to [0, 1].
//! Without the correction a parameter nothing reads would still explain about (G − 1)/(n − 1) of
//! every variance by chance. The samples must be drawn independently and uniformly, as the
//! uniform sampling draws them; binning a continuous parameter underestimates S slightly where
//! the attribute varies within a bin.

use std::ops::Range;

use serde::Serialize;

use crate::analysis::sampling::SampleSource;
use crate::stats::cluster::{Vector, CLUSTER_WEIGHTS, DIMENSIONS};

/// One parameter's influence, as `gallery.json` records it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Influence {
    pub param: String,
    /// First-order index of the √w-scaled cluster vector.
    pub total: f64,
    /// First-order index of a1..a8.
    pub attributes: [f64; DIMENSIONS],
}

/// Number of equal-count bins for a continuous parameter over `n` samples.
pub fn bin_count(n: usize) -> usize {
    ((n as f64).cbrt().round() as usize).clamp(2, 64)
}

/// The group of every sample: equal-count bins when every value is a number and there are more
/// distinct values than bins; otherwise one group per distinct value (in order of appearance).
/// Equal values always share a group.
pub fn groups(values: &[String]) -> (Vec<usize>, usize) {
    let n = values.len();
    let mut distinct: Vec<&str> = values.iter().map(String::as_str).collect();
    distinct.sort_unstable();
    distinct.dedup();
    let numbers: Option<Vec<f64>> =
        values.iter().map(|v| v.trim().parse::<f64>().ok().filter(|x| x.is_finite())).collect();
    let bins = bin_count(n);
    match numbers {
        Some(numbers) if distinct.len() > bins => {
            let mut order: Vec<usize> = (0..n).collect();
            order.sort_by(|&a, &b| numbers[a].total_cmp(&numbers[b]).then(a.cmp(&b)));
            let mut group = vec![0; n];
            let mut rank_of_value = 0;
            for (rank, &i) in order.iter().enumerate() {
                if rank == 0 || numbers[i] != numbers[order[rank - 1]] {
                    rank_of_value = rank;
                }
                group[i] = rank_of_value * bins / n;
            }
            (group, bins)
        }
        _ => {
            let mut seen: Vec<&str> = Vec::new();
            let group = values
                .iter()
                .map(|v| match seen.iter().position(|s| *s == v.as_str()) {
                    Some(g) => g,
                    None => {
                        seen.push(v);
                        seen.len() - 1
                    }
                })
                .collect();
            (group, seen.len())
        }
    }
}

/// Sums of squares of one response over groups: (between, total).
fn sums_of_squares(y: impl Iterator<Item = f64> + Clone, group: &[usize], count: usize) -> (f64, f64) {
    let n = group.len() as f64;
    let mean = y.clone().sum::<f64>() / n;
    let mut sums = vec![0.0; count];
    let mut sizes = vec![0usize; count];
    let mut total = 0.0;
    for (value, &g) in y.zip(group) {
        sums[g] += value;
        sizes[g] += 1;
        total += (value - mean) * (value - mean);
    }
    let between =
        sums.iter().zip(&sizes).filter(|(_, &m)| m > 0).map(|(s, &m)| m as f64 * (s / m as f64 - mean).powi(2)).sum();
    (between, total)
}

/// ω² from the sums of squares of `n` samples in `groups` non-empty groups.
fn omega_squared(between: f64, total: f64, n: usize, groups: usize) -> f64 {
    if groups < 2 || n <= groups || total <= 0.0 {
        return 0.0;
    }
    let within = ((total - between).max(0.0)) / (n - groups) as f64;
    ((between - (groups - 1) as f64 * within) / (total + within)).clamp(0.0, 1.0)
}

/// The influence of every parameter (`columns`: name and one text value per sample) on the
/// attribute vectors, sorted by `total` descending (ties keep the column order).
pub fn influence(columns: &[(String, Vec<String>)], vectors: &[Vector], weights: &[f32; DIMENSIONS]) -> Vec<Influence> {
    let n = vectors.len();
    let mut out: Vec<Influence> = columns
        .iter()
        .map(|(name, values)| {
            assert_eq!(values.len(), n, "parameter {name}: one value per sample");
            let (group, count) = groups(values);
            let mut used = vec![false; count];
            for &g in &group {
                used[g] = true;
            }
            let nonempty = used.iter().filter(|&&u| u).count();
            let mut attributes = [0.0; DIMENSIONS];
            let (mut between_sum, mut total_sum) = (0.0, 0.0);
            for j in 0..DIMENSIONS {
                let (between, total) = sums_of_squares(vectors.iter().map(|v| f64::from(v[j])), &group, count);
                attributes[j] = omega_squared(between, total, n, nonempty);
                between_sum += f64::from(weights[j]) * between;
                total_sum += f64::from(weights[j]) * total;
            }
            let total = omega_squared(between_sum, total_sum, n, nonempty);
            Influence { param: name.clone(), total, attributes }
        })
        .collect();
    out.sort_by(|a, b| b.total.total_cmp(&a.total));
    out
}

/// The influence of every parameter of `source` (and of the start shape, for rule sets) on the
/// cluster vectors, estimated from the samples `drawn` (uniform draws: not the default model,
/// not adaptive samples).
pub fn sample_influence(source: &SampleSource, vectors: &[Vector], drawn: Range<usize>) -> Vec<Influence> {
    let drawn: Vec<usize> = drawn.filter(|&i| i < vectors.len() && i < source.len()).collect();
    let described: Vec<(String, Vec<String>)> = drawn.iter().map(|&i| source.describe(i)).collect();
    let mut columns: Vec<(String, Vec<String>)> = Vec::new();
    if matches!(source, SampleSource::Rules { .. }) {
        columns.push(("start_shape".into(), described.iter().map(|(start, _)| start.clone()).collect()));
    }
    for (p, name) in source.param_names().into_iter().enumerate() {
        columns.push((name, described.iter().map(|(_, values)| values[p].clone()).collect()));
    }
    let drawn_vectors: Vec<Vector> = drawn.iter().map(|&i| vectors[i]).collect();
    influence(&columns, &drawn_vectors, &CLUSTER_WEIGHTS)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn equal_values_share_a_bin_and_categories_get_a_group_each() {
        let values: Vec<String> =
            [5.0, 1.0, 1.0, 1.0, 2.0, 3.0, 4.0, 6.0, 7.0, 8.0].iter().map(|v| v.to_string()).collect();
        let (group, count) = groups(&values);
        assert_eq!(count, bin_count(10));
        assert!(group[1] == group[2] && group[2] == group[3]);
        assert!(group.iter().all(|&g| g < count));
        let words: Vec<String> = ["b", "a", "b", "c"].iter().map(|s| s.to_string()).collect();
        assert_eq!(groups(&words), (vec![0, 1, 0, 2], 3));
    }
}
