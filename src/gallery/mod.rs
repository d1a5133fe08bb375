//! The gallery: what one run of `thumbgal gallery` produced, and the report written from it.
//!
//! [`GalleryData`] is the whole run record, assembled by the pipeline (sampling → attributes →
//! clustering → layout → thumbnails); [`report::write_report`] turns it into the report's
//! files and nothing reaches back upstream. The one output too large to keep, an image of every
//! sample, leaves the pipeline as it is rendered, through a [`pipeline::SampleImageSink`].

pub mod pipeline;
pub mod report;

use image::RgbaImage;

use crate::analysis::attributes::AttributeVector;
use crate::analysis::bestview::BestView;
use crate::analysis::descriptors::ShapeDescriptors;
use crate::analysis::sampling::SamplingMode;
use crate::model::Model;
use crate::stats::cluster::Clustering;
use crate::stats::influence::Influence;
use crate::stats::layout::GalleryLayout;
use crate::stats::space::WIDE_DIMENSIONS;

/// One sampled model (sample 0 is the default model).
#[derive(Clone, Debug)]
pub struct SampleRecord {
    pub index: usize,
    pub start_shape: String,
    /// Parameter values as text, in the order of [`GalleryData::param_names`].
    pub params: Vec<String>,
    /// Cluster-variant attribute vector from the best view direction.
    pub vector: AttributeVector,
    /// Its shape-descriptor floats d1..dk (empty without descriptors).
    pub descriptors: Vec<f32>,
    pub faces: usize,
}

/// A rendered thumbnail of one sample.
#[derive(Clone, Debug)]
pub struct Thumbnail {
    pub sample: usize,
    pub image: RgbaImage,
}

#[derive(Clone, Debug)]
pub struct Thumbnails {
    /// The default model at the centre size.
    pub center: Thumbnail,
    /// Ring thumbnails in the order of `GalleryLayout::ring`.
    pub ring: Vec<Thumbnail>,
    /// Per cluster (largest first), its first members by distance to the centre, small.
    pub cluster_rows: Vec<Vec<Thumbnail>>,
}

/// Everything a run produced; the report needs nothing else.
#[derive(Clone, Debug)]
pub struct GalleryData {
    /// The rule file or variant folder the run sampled.
    pub source: String,
    pub device: String,
    pub seed: u64,
    pub resolution: u32,
    pub param_names: Vec<String>,
    /// Decimal places the report shows each parameter with (`None`: as it is).
    pub param_decimals: Vec<Option<usize>>,
    /// How the samples were drawn.
    pub sampling: SamplingMode,
    /// Influence of every sampled parameter, largest `total` first (empty for variant folders
    /// without parameters).
    pub influence: Vec<Influence>,
    pub samples: Vec<SampleRecord>,
    pub best_view: BestView,
    /// The shape descriptors appended to the attributes (none: the paper's eight).
    pub descriptors: ShapeDescriptors,
    /// The clustering weight of each of the 8 + k dimensions.
    pub weights: Vec<f32>,
    /// Clusters; the centres' first 8 + k entries are used, the rest are zero.
    pub clustering: Clustering<WIDE_DIMENSIONS>,
    /// 2D PCA coordinates of every sample (+y up).
    pub pca_points: Vec<[f64; 2]>,
    /// Sample index of each ring representative, in `GalleryLayout::ring` order (radial order).
    pub order: Vec<usize>,
    pub layout: GalleryLayout,
    pub thumbnails: Thumbnails,
    /// The shown models (the default and the ring representatives) by sample index, for
    /// their `.glb` files.
    pub models: Vec<(usize, Model)>,
    /// Wall time per stage, in pipeline order.
    pub timings_ms: Vec<(String, f64)>,
}
