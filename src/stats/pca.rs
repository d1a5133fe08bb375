//! Principal component analysis of the attribute vectors for the gallery layout.
//!
//! The vectors are scaled by √w per attribute first, so Euclidean distance in the PCA space is
//! the clustering distance d²(x, y) = Σ wⱼ (xⱼ − yⱼ)². The two components of largest variance
//! span the 2D projection.
//!
//! Sign convention: an eigenvector is only defined up to sign, so each component is flipped to
//! make its largest-magnitude loading positive (on equal magnitudes, the lowest attribute index
//! decides). The projection is then a function of the data alone.

use nalgebra::{DMatrix, SymmetricEigen};

use crate::stats::cluster::DIMENSIONS;

#[derive(Clone, Debug, PartialEq)]
pub struct Pca<const D: usize = DIMENSIONS> {
    /// Per-attribute scale √wⱼ applied before everything else (negative weights count as 0).
    pub scale: [f64; D],
    /// Mean of the scaled vectors.
    pub mean: [f64; D],
    /// The first two principal axes (unit vectors in scaled space), largest variance first.
    pub components: [[f64; D]; 2],
    /// Variance of the scaled vectors along each component (population variance, ÷ N).
    pub variances: [f64; 2],
    /// Total variance of the scaled vectors (trace of the covariance).
    pub total_variance: f64,
}

impl<const D: usize> Pca<D> {
    /// Fits the projection to `vectors` under the clustering `weights`. With fewer than two
    /// distinct vectors every variance is 0 and the components are arbitrary but deterministic.
    pub fn fit(vectors: &[[f32; D]], weights: &[f32; D]) -> Self {
        let scale = weights.map(|w| f64::from(w.max(0.0)).sqrt());
        let scaled = |v: &[f32; D]| -> [f64; D] { std::array::from_fn(|j| f64::from(v[j]) * scale[j]) };

        let n = vectors.len().max(1) as f64;
        let mut mean = [0.0f64; D];
        for v in vectors {
            let s = scaled(v);
            for j in 0..D {
                mean[j] += s[j];
            }
        }
        mean = mean.map(|m| m / n);

        let mut covariance = DMatrix::<f64>::zeros(D, D);
        for v in vectors {
            let s = scaled(v);
            let d: [f64; D] = std::array::from_fn(|j| s[j] - mean[j]);
            for r in 0..D {
                for c in 0..D {
                    covariance[(r, c)] += d[r] * d[c];
                }
            }
        }
        covariance /= n;

        let total_variance = covariance.trace();
        let eigen = SymmetricEigen::new(covariance);
        let mut order: Vec<usize> = (0..D).collect();
        order.sort_by(|&a, &b| eigen.eigenvalues[b].total_cmp(&eigen.eigenvalues[a]));
        let component = |rank: usize| -> [f64; D] {
            let column = eigen.eigenvectors.column(order[rank]);
            orient(std::array::from_fn(|j| column[j]))
        };
        // Rounding can leave tiny negative eigenvalues for directions without variance.
        let variance = |rank: usize| eigen.eigenvalues[order[rank]].max(0.0);
        Self {
            scale,
            mean,
            components: [component(0), component(1)],
            variances: [variance(0), variance(1)],
            total_variance,
        }
    }

    /// The 2D coordinates of `v`: its scaled offset from the mean along the two components.
    pub fn project(&self, v: &[f32; D]) -> [f64; 2] {
        self.components.map(|axis| (0..D).map(|j| (f64::from(v[j]) * self.scale[j] - self.mean[j]) * axis[j]).sum())
    }

    pub fn project_all(&self, vectors: &[[f32; D]]) -> Vec<[f64; 2]> {
        vectors.iter().map(|v| self.project(v)).collect()
    }

    /// Share of the total variance each component explains (0 when there is no variance).
    pub fn explained_variance_ratio(&self) -> [f64; 2] {
        self.variances.map(|v| if self.total_variance > 0.0 { v / self.total_variance } else { 0.0 })
    }
}

/// Flips `axis` so that its largest-magnitude entry (the first of equals) is positive.
fn orient<const D: usize>(axis: [f64; D]) -> [f64; D] {
    let mut largest = 0;
    for j in 1..D {
        if axis[j].abs() > axis[largest].abs() {
            largest = j;
        }
    }
    if axis[largest] < 0.0 {
        axis.map(|x| -x)
    } else {
        axis
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stats::cluster::Vector;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    const ONES: [f32; DIMENSIONS] = [1.0; DIMENSIONS];

    fn normalised(v: [f64; DIMENSIONS]) -> [f64; DIMENSIONS] {
        let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt();
        v.map(|x| x / norm)
    }

    fn dot(a: &[f64; DIMENSIONS], b: &[f64; DIMENSIONS]) -> f64 {
        a.iter().zip(b).map(|(x, y)| x * y).sum()
    }

    /// Points spread widely along `direction` around 0.5, with small isotropic noise.
    fn line_cloud(direction: [f64; DIMENSIONS], n: usize, seed: u64) -> Vec<Vector> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|_| {
                let t: f64 = rng.gen_range(-0.3..0.3);
                std::array::from_fn(|j| (0.5 + t * direction[j] + rng.gen_range(-0.01..0.01)) as f32)
            })
            .collect()
    }

    #[test]
    fn first_component_finds_the_dominant_direction() {
        let direction = normalised([1.0, 2.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.5]);
        let vectors = line_cloud(direction, 2000, 1);
        let pca = Pca::fit(&vectors, &ONES);
        // The largest loading (attribute 1) is positive, so the component is +direction.
        assert!(dot(&pca.components[0], &direction) > 0.999, "{:?}", pca.components[0]);
        assert!(dot(&pca.components[0], &pca.components[1]).abs() < 1e-9);
        assert!(pca.explained_variance_ratio()[0] > 0.99);
        assert!(pca.variances[0] >= pca.variances[1]);
        let projected = pca.project_all(&vectors);
        let mean_x = projected.iter().map(|p| p[0]).sum::<f64>() / projected.len() as f64;
        let var_x = projected.iter().map(|p| (p[0] - mean_x).powi(2)).sum::<f64>() / projected.len() as f64;
        assert!(mean_x.abs() < 1e-9);
        assert!((var_x - pca.variances[0]).abs() < 1e-9 * pca.variances[0].max(1.0));
    }

    #[test]
    fn weights_scale_the_attributes_before_the_analysis() {
        // Attribute 0 varies twice as much as attribute 1, but with weight 0.01 against 1 its
        // scaled spread is five times smaller, so attribute 1 leads.
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let vectors: Vec<Vector> = (0..1000)
            .map(|_| {
                let mut v = [0.5f32; DIMENSIONS];
                v[0] = rng.gen_range(0.0..1.0);
                v[1] = rng.gen_range(0.25..0.75);
                v
            })
            .collect();
        let mut weights = [0.0f32; DIMENSIONS];
        weights[0] = 0.01;
        weights[1] = 1.0;
        let pca = Pca::fit(&vectors, &weights);
        assert!(pca.components[0][1] > 0.999, "{:?}", pca.components[0]);
        assert!(pca.components[1][0].abs() > 0.999, "{:?}", pca.components[1]);
        let unweighted = Pca::fit(&vectors, &ONES);
        assert!(unweighted.components[0][0] > 0.999, "{:?}", unweighted.components[0]);
    }

    #[test]
    fn sign_convention_makes_the_projection_a_function_of_the_data() {
        let direction = normalised([0.0, -1.0, 0.3, 0.0, 0.0, 2.0, 0.0, -0.2]);
        let vectors = line_cloud(direction, 500, 3);
        let pca = Pca::fit(&vectors, &ONES);
        for c in &pca.components {
            let largest = c.iter().copied().fold(0.0f64, |m, x| if x.abs() > m.abs() { x } else { m });
            assert!(largest > 0.0, "{c:?}");
        }
        // Reflecting the data through 0.5 describes the same directions: same components,
        // mirrored projections.
        let mirrored: Vec<Vector> = vectors.iter().map(|v| v.map(|x| 1.0 - x)).collect();
        let mirrored_pca = Pca::fit(&mirrored, &ONES);
        for (a, b) in pca.components.iter().zip(&mirrored_pca.components) {
            assert!(dot(a, b) > 1.0 - 1e-6, "{a:?} vs {b:?}");
        }
        let (p, q) = (pca.project(&vectors[7]), mirrored_pca.project(&mirrored[7]));
        assert!((p[0] + q[0]).abs() < 1e-5, "{p:?} vs {q:?}");
        // Refitting the same data gives bit-identical results.
        assert_eq!(Pca::fit(&vectors, &ONES), pca);
    }

    #[test]
    fn degenerate_inputs_give_finite_projections() {
        for vectors in [Vec::new(), vec![[0.4f32; DIMENSIONS]], vec![[0.4f32; DIMENSIONS]; 5]] {
            let pca = Pca::fit(&vectors, &crate::stats::cluster::CLUSTER_WEIGHTS);
            assert!(pca.variances.iter().all(|&v| (0.0..1e-20).contains(&v)), "{:?}", pca.variances);
            assert!(pca.explained_variance_ratio().iter().all(|r| r.is_finite()));
            let p = pca.project(&[0.4; DIMENSIONS]);
            assert!(p.iter().all(|x| x.is_finite()), "{p:?}");
            if !vectors.is_empty() {
                assert!(p.iter().all(|x| x.abs() < 1e-12), "the only vector is the mean: {p:?}");
            }
        }
    }
}
