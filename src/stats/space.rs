//! The clustering space of a gallery: the eight attributes, then the descriptor floats a set
//! appends (analysis::descriptors), each dimension weighted; clustering and the PCA layout in
//! that space.

use crate::analysis::attributes::AttributeVector;
use crate::analysis::descriptors::{Family, ShapeDescriptors, MAX_DESCRIPTOR_FLOATS};
use crate::stats::cluster::{cluster, Clustering, KMeansConfig, CLUSTER_WEIGHTS, DIMENSIONS};
use crate::stats::pca::Pca;

/// Dimensions of the clustering space when descriptors are on: the attributes, then the set's
/// floats, then zeros of zero weight (which add exactly nothing to a distance).
pub const WIDE_DIMENSIONS: usize = DIMENSIONS + MAX_DESCRIPTOR_FLOATS;

/// Clustering weights of the 8 + k dimensions: the paper's eight, then each family's total
/// weight spread evenly over its floats (chosen in BENCHMARKS.md §12).
pub fn descriptor_weights(set: ShapeDescriptors) -> Vec<f32> {
    let mut w = CLUSTER_WEIGHTS.to_vec();
    for &family in set.families() {
        let each = family_weight(family) / family.floats() as f32;
        w.extend(std::iter::repeat_n(each, family.floats()));
    }
    w
}

/// Total clustering weight of a family; the eight attributes' weights sum to 1. The contour
/// profile's 4 comes within 0.03 of the class ARI that larger weights reach in the study
/// (BENCHMARKS.md §12) while the attributes keep a fifth of the distance.
pub fn family_weight(family: Family) -> f32 {
    match family {
        Family::Zernike => 1.0,
        Family::Contour => 4.0,
        Family::Colour => 1.0,
    }
}

/// The attributes, then the descriptor floats, of one sample as a point of a D-dimensional
/// clustering space (zeros after them).
fn space_vector<const D: usize>(attributes: &AttributeVector, descriptors: &[f32]) -> [f32; D] {
    std::array::from_fn(|j| {
        if j < DIMENSIONS {
            attributes.0[j]
        } else {
            descriptors.get(j - DIMENSIONS).copied().unwrap_or(0.0)
        }
    })
}

/// Clusters the samples in `set`'s space of D = 8 + k dimensions under `weights` (8 + k) and
/// projects them onto its two principal axes; the centres come back padded to the widest space.
fn in_space<const D: usize>(
    vectors: &[AttributeVector],
    descriptors: &[Vec<f32>],
    set: ShapeDescriptors,
    weights: &[f32],
    config: &KMeansConfig,
) -> (Clustering<WIDE_DIMENSIONS>, Vec<[f64; 2]>) {
    assert!(D == DIMENSIONS + set.floats() && weights.len() == D, "{} is clustered in {D} dimensions", set.name());
    let points: Vec<[f32; D]> =
        vectors.iter().enumerate().map(|(i, v)| space_vector(v, descriptors.get(i).map_or(&[], |d| d))).collect();
    let w: [f32; D] = std::array::from_fn(|j| weights[j]);
    let pca = Pca::fit(&points, &w);
    (cluster(&points, &config.clone().with_weights(w)).widen(), pca.project_all(&points))
}

/// Clusters samples as a gallery does and lays them out by PCA: without descriptors on the
/// eight attributes alone (the paper's method, exactly), else on the attributes and the
/// descriptor floats under `weights` (8 + k, usually [`ShapeDescriptors::weights`]).
pub fn cluster_and_project(
    vectors: &[AttributeVector],
    descriptors: &[Vec<f32>],
    set: ShapeDescriptors,
    weights: &[f32],
    config: &KMeansConfig,
) -> (Clustering<WIDE_DIMENSIONS>, Vec<[f64; 2]>) {
    const ZERNIKE: usize = DIMENSIONS + Family::Zernike.floats();
    const CONTOUR: usize = DIMENSIONS + Family::Contour.floats();
    const COLOUR: usize = DIMENSIONS + Family::Colour.floats();
    let args = (vectors, descriptors, set, weights, config);
    match set {
        ShapeDescriptors::None => in_space::<DIMENSIONS>(args.0, args.1, args.2, args.3, args.4),
        ShapeDescriptors::Zernike => in_space::<ZERNIKE>(args.0, args.1, args.2, args.3, args.4),
        ShapeDescriptors::Default | ShapeDescriptors::Contour => {
            in_space::<CONTOUR>(args.0, args.1, args.2, args.3, args.4)
        }
        ShapeDescriptors::Colour => in_space::<COLOUR>(args.0, args.1, args.2, args.3, args.4),
        ShapeDescriptors::All => in_space::<WIDE_DIMENSIONS>(args.0, args.1, args.2, args.3, args.4),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weights_cover_every_float_and_none_is_the_papers() {
        for set in ShapeDescriptors::ALL {
            assert_eq!(descriptor_weights(set).len(), DIMENSIONS + set.floats());
        }
        assert_eq!(descriptor_weights(ShapeDescriptors::None), CLUSTER_WEIGHTS.to_vec());
    }
}
