//! Best view selection: min–max normalise each attribute across the viewpoints and
//! take the argmax of the weighted sum.

use crate::analysis::attributes::{AttributeVector, Variant};
use crate::analysis::camera::{viewpoint_grid, Viewpoint};
use crate::gpu::{AttributeEngine, GpuError, Job, PassTimings, PreparedMesh};

pub const BESTVIEW_WEIGHTS: [f32; 8] = [0.15, 0.20, 0.05, 0.02, 0.10, 0.03, 0.25, 0.20];

#[derive(Clone, Debug, serde::Serialize)]
pub struct ViewScore {
    pub viewpoint: Viewpoint,
    pub attributes: AttributeVector,
    pub normalized: [f32; 8],
    pub score: f32,
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct BestView {
    /// Index of the best viewpoint (ties to the lowest).
    pub index: usize,
    pub views: Vec<ViewScore>,
}

impl BestView {
    pub fn best(&self) -> &ViewScore {
        &self.views[self.index]
    }
}

/// Scores viewpoints from their best-view attribute vectors.
pub fn choose_best_view(viewpoints: &[Viewpoint], vectors: &[AttributeVector]) -> BestView {
    let mut lo = [f32::INFINITY; 8];
    let mut hi = [f32::NEG_INFINITY; 8];
    for v in vectors {
        for i in 0..8 {
            lo[i] = lo[i].min(v.0[i]);
            hi[i] = hi[i].max(v.0[i]);
        }
    }
    let views: Vec<ViewScore> = viewpoints
        .iter()
        .zip(vectors)
        .map(|(&viewpoint, &attributes)| {
            let normalized: [f32; 8] =
                std::array::from_fn(|i| if hi[i] > lo[i] { (attributes.0[i] - lo[i]) / (hi[i] - lo[i]) } else { 0.0 });
            let score = normalized.iter().zip(BESTVIEW_WEIGHTS).map(|(n, w)| n * w).sum();
            ViewScore { viewpoint, attributes, normalized, score }
        })
        .collect();
    let index = views.iter().enumerate().fold(0, |best, (i, v)| if v.score > views[best].score { i } else { best });
    BestView { index, views }
}

/// Renders `mesh` from every viewpoint of the `azimuths`×`elevations` grid (one layered pass
/// when the batch budget allows) and picks the best view.
pub fn find_best_view(
    engine: &mut AttributeEngine,
    mesh: &PreparedMesh,
    azimuths: u32,
    elevations: u32,
    resolution: u32,
) -> Result<(BestView, PassTimings), GpuError> {
    let viewpoints = viewpoint_grid(azimuths, elevations);
    let jobs: Vec<Job> = viewpoints.iter().map(|&vp| Job::framing(0, mesh.sphere, vp)).collect();
    let (vectors, timings) = engine.evaluate(&[mesh], &jobs, resolution, Variant::BestView)?;
    Ok((choose_best_view(&viewpoints, &vectors), timings))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn argmax_with_ties_to_lowest_and_constant_attributes_ignored() {
        let vps = viewpoint_grid(3, 1);
        let v = |a1: f32, a7: f32| AttributeVector([a1, 0.3, 0.3, 0.3, 0.3, 0.3, a7, 0.3]);
        let best = choose_best_view(&vps, &[v(0.1, 0.2), v(0.5, 0.9), v(0.5, 0.9)]);
        assert_eq!(best.index, 1);
        assert_eq!(best.views[0].normalized, [0.0; 8]);
        assert!((best.views[1].score - (0.15 + 0.25)).abs() < 1e-6);
    }
}
