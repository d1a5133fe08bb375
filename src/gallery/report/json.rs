//! gallery.json: the machine-readable run record.

use super::*;

/// The stages in pipeline order as a JSON object.
pub(super) struct Timings<'a>(&'a [(String, f64)]);

impl Serialize for Timings<'_> {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.collect_map(self.0.iter().map(|(stage, ms)| (stage, ms)))
    }
}

#[derive(serde::Serialize)]
pub(super) struct BestViewRecord {
    index: usize,
    azimuth: f32,
    elevation: f32,
    score: f32,
    attributes: [f32; 8],
    normalized: [f32; 8],
}

#[derive(serde::Serialize)]
pub(super) struct ClusterRecord<'a> {
    size: usize,
    /// Sample 0 for the default's cluster, else the member nearest the centre.
    representative: usize,
    /// The centre in the clustering space: a1..a8, then d1..dk.
    center: &'a [f32],
    members: &'a [usize],
}

/// The shape descriptors of the run and the weights its clustering used.
#[derive(serde::Serialize)]
pub(super) struct DescriptorRecord<'a> {
    set: &'static str,
    /// The names of d1..dk.
    names: Vec<String>,
    /// The weight of each dimension: a1..a8, then d1..dk.
    weights: &'a [f32],
}

#[derive(serde::Serialize)]
pub(super) struct RectRecord {
    x: u32,
    y: u32,
    width: u32,
    height: u32,
}

impl From<Rect> for RectRecord {
    fn from(r: Rect) -> Self {
        Self { x: r.x, y: r.y, width: r.width, height: r.height }
    }
}

#[derive(serde::Serialize)]
pub(super) struct SlotRecord {
    sample: usize,
    pca_angle: f64,
    rect: RectRecord,
}

#[derive(serde::Serialize)]
pub(super) struct LayoutRecord {
    width: u32,
    height: u32,
    radius: f64,
    center: RectRecord,
    ring: Vec<SlotRecord>,
}

/// The machine-readable run record. Struct fields serialise in declaration order, so the file
/// is byte-identical for identical runs; the timings, the one part that is not, come last.
#[derive(serde::Serialize)]
pub(super) struct RunRecord<'a> {
    source: &'a str,
    device: &'a str,
    seed: u64,
    resolution: u32,
    samples: usize,
    param_names: &'a [String],
    sampling: SamplingMode,
    descriptors: DescriptorRecord<'a>,
    influence: &'a [Influence],
    best_view: BestViewRecord,
    default_cluster: usize,
    inertia: f64,
    clusters: Vec<ClusterRecord<'a>>,
    order: &'a [usize],
    layout: LayoutRecord,
    pca_points: &'a [[f64; 2]],
    timings_ms: Timings<'a>,
}

/// The bytes of `gallery.json` (the explorer's gallery records extend it); `path` names the file in errors.
pub fn gallery_json(data: &GalleryData, path: &Path) -> Result<Vec<u8>, ReportError> {
    let c = &data.clustering;
    let best = data.best_view.views.get(data.best_view.index).ok_or_else(|| {
        inconsistent(path, format!("best view {} of {} viewpoints", data.best_view.index, data.best_view.views.len()))
    })?;
    if c.representatives.len() != c.sizes.len() || c.members.len() != c.sizes.len() || c.centers.len() != c.sizes.len()
    {
        return Err(inconsistent(path, format!("cluster tables of different lengths ({} clusters)", c.sizes.len())));
    }
    if data.order.len() != data.layout.ring.len() {
        return Err(inconsistent(
            path,
            format!("{} ordered representatives for {} ring slots", data.order.len(), data.layout.ring.len()),
        ));
    }
    let dimensions = data.weights.len();
    if dimensions != DIMENSIONS + data.descriptors.floats()
        || dimensions > c.centers.first().map_or(dimensions, |c| c.len())
    {
        return Err(inconsistent(
            path,
            format!("{dimensions} weights for {} descriptor floats", data.descriptors.floats()),
        ));
    }
    let record = RunRecord {
        source: &data.source,
        device: &data.device,
        seed: data.seed,
        resolution: data.resolution,
        samples: data.samples.len(),
        param_names: &data.param_names,
        sampling: data.sampling,
        descriptors: DescriptorRecord {
            set: data.descriptors.name(),
            names: data.descriptors.float_names(),
            weights: &data.weights,
        },
        influence: &data.influence,
        best_view: BestViewRecord {
            index: data.best_view.index,
            azimuth: best.viewpoint.azimuth,
            elevation: best.viewpoint.elevation,
            score: best.score,
            attributes: best.attributes.0,
            normalized: best.normalized,
        },
        default_cluster: c.default_cluster,
        inertia: c.inertia,
        clusters: (0..c.sizes.len())
            .map(|k| ClusterRecord {
                size: c.sizes[k],
                representative: c.representatives[k],
                center: &c.centers[k][..dimensions],
                members: &c.members[k],
            })
            .collect(),
        order: &data.order,
        layout: LayoutRecord {
            width: data.layout.width,
            height: data.layout.height,
            radius: data.layout.radius,
            center: data.layout.center.into(),
            ring: data
                .layout
                .ring
                .iter()
                .zip(&data.order)
                .map(|(slot, &sample)| SlotRecord { sample, pca_angle: slot.pca_angle, rect: slot.rect.into() })
                .collect(),
        },
        pca_points: &data.pca_points,
        timings_ms: Timings(&data.timings_ms),
    };
    let mut bytes =
        serde_json::to_vec_pretty(&record).map_err(|source| ReportError::Json { path: path.to_path_buf(), source })?;
    bytes.push(b'\n');
    Ok(bytes)
}
