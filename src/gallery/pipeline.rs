//! The paper's Algorithm 1, whole: best view of the default model, every sample's attribute
//! vector from that direction, weighted k-means++, PCA layout, thumbnails of the shown models.

use std::collections::HashMap;
use std::sync::mpsc::{sync_channel, SyncSender};
use std::time::Instant;

use image::RgbaImage;

use super::report::ReportError;
use super::{GalleryData, SampleRecord, Thumbnail, Thumbnails};
use crate::analysis::abi::ATTRIBUTE_COUNT;
use crate::analysis::adaptive::{sample_adaptively, uniform_count};
use crate::analysis::bestview::find_best_view;
use crate::analysis::sampling::{
    analyze_range, AnalysisImages, CancelToken, ReducePath, SampleError, SampleSource, SamplingMode, MAX_SAMPLE_BATCH,
};
use crate::gpu::{AttributeEngine, GpuError, Job, PreparedMesh, Readback, THUMBNAIL_SUPERSAMPLE};
use crate::model::Model;
use crate::stats::cluster::KMeansConfig;
use crate::stats::influence::sample_influence;
use crate::stats::layout::{layout, LayoutConfig};
use crate::stats::space::{cluster_and_project, descriptor_weights};

#[derive(Clone, Debug)]
pub struct GalleryConfig {
    /// Best-view grid: azimuths × elevation rings.
    pub views: (u32, u32),
    /// Analysis resolution (R×R).
    pub resolution: u32,
    pub clusters: usize,
    /// k-means++ restarts per round, and the most restarts in all (`None`: scaled to the work,
    /// `crate::stats::cluster::default_max_restarts`).
    pub restarts: usize,
    pub max_restarts: Option<usize>,
    pub seed: u64,
    /// Side of the centre thumbnail; ring thumbnails are a third of it.
    pub thumb_size: u32,
}

impl Default for GalleryConfig {
    fn default() -> Self {
        GalleryConfig {
            views: (32, 4),
            resolution: 256,
            clusters: 14,
            restarts: 8,
            max_restarts: None,
            seed: 0,
            thumb_size: 480,
        }
    }
}

/// Members shown per cluster row of `clusters.png`.
pub const CLUSTER_ROW_MEMBERS: usize = 8;

/// Side in pixels of the per-sample images of `design-explorer/`.
pub const SAMPLE_IMAGE_SIZE: u32 = 96;

/// The least analysis layer side, in pixels of a small image, from which the analysis shades
/// that image (two layer pixels a pixel along each axis, at least four samples: what smooth
/// edges need); below it the small images are rendered from their own supersampled layers.
pub const MIN_LAYER_SUPERSAMPLE: u32 = 2;

/// Bytes of small images the pipeline keeps from the analysis for the cluster rows (1,820 of
/// 96²): rows whose images were not kept are rendered again after the clustering.
pub const KEPT_IMAGE_BYTES: u64 = 64 << 20;

/// Progress of a run, for progress bars.
#[derive(Clone, Copy, Debug)]
pub enum ProgressEvent {
    /// A stage starts; `total` is its number of steps.
    Start {
        stage: &'static str,
        total: usize,
    },
    /// `done` steps of the current stage are finished.
    Advance {
        done: usize,
    },
    Finish,
}

/// Side of the cluster-row thumbnails.
pub fn row_thumbnail_size(config: &GalleryConfig) -> u32 {
    (config.thumb_size / 5).max(16)
}

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

/// Takes every sample's Design-Explorer image ([`SAMPLE_IMAGE_SIZE`]) as soon as it is
/// rendered: the pipeline keeps none of them (at 36 KB each they would add up to gigabytes).
/// It runs on a thread of its own, beside the pipeline.
pub trait SampleImageSink: Send {
    fn put(&mut self, sample: usize, image: RgbaImage) -> Result<(), ReportError>;
}

/// Why a gallery run stopped: its samples or the report folder receiving its images.
#[derive(Debug, thiserror::Error)]
pub enum GalleryError {
    #[error(transparent)]
    Sample(#[from] SampleError),
    #[error(transparent)]
    Report(#[from] ReportError),
    /// Checked first: the best view is chosen on the default model, and the report and the
    /// explorer show it; with no faces there is nothing to view.
    #[error("{0}: the default model (sample 0) has no faces, so there is nothing to view or show; check the rules and the parameters' defaults")]
    NoFaces(String),
    /// The pipeline broke its own invariant (every rendered sample is among the prepared ones,
    /// one image comes back per job): a bug, never the input's fault.
    #[error("internal error: sample {sample} was to be rendered but its mesh was not prepared")]
    NotPrepared { sample: usize },
    #[error("internal error: the engine rendered {got} images for {expected} samples")]
    ImageCount { expected: usize, got: usize },
}

/// `images`, checked to hold one image per sample: a short list would shift every later image
/// onto the wrong sample.
fn one_per_sample<T>(images: Vec<T>, expected: usize) -> Result<Vec<T>, GalleryError> {
    if images.len() == expected {
        Ok(images)
    } else {
        Err(GalleryError::ImageCount { expected, got: images.len() })
    }
}

impl From<GpuError> for GalleryError {
    fn from(e: GpuError) -> Self {
        GalleryError::Sample(e.into())
    }
}

/// The samples a gallery analyses.
pub enum Samples<'a> {
    /// Every sample of the source, as drawn.
    Drawn(&'a SampleSource),
    /// A uniformly drawn rule-set source whose samples after the first 40 % adaptive sampling
    /// replaces (`crate::analysis::adaptive`); the source holds the adaptive samples afterwards.
    Adaptive(&'a mut SampleSource),
}

/// Sample 0 of `source`, the default model every gallery is laid out around, prepared for the
/// device and kept (for the centre thumbnail and its .glb file); a source whose default model
/// has no faces has no gallery.
pub fn default_model(source: &SampleSource) -> Result<(PreparedMesh, Model), GalleryError> {
    let (mesh, model) =
        source.prepare_keeping_models(&[0])?.pop().ok_or(SampleError::EmptyVariantSet(source.name().into()))?;
    if mesh.faces.is_empty() {
        return Err(GalleryError::NoFaces(source.name()));
    }
    Ok((mesh, model))
}

/// Images on their way to the report's sink, which a thread of its own encodes and writes (each
/// file waits for its fsync) while the pipeline goes on; at most [`IMAGE_QUEUE`] wait.
type ImageQueue = SyncSender<(usize, RgbaImage)>;

/// Images the sink's queue holds: one analysis batch.
const IMAGE_QUEUE: usize = MAX_SAMPLE_BATCH;

/// The sink's thread stopped (its own error is the one the run reports).
#[derive(Debug, thiserror::Error)]
#[error("the thread writing the sample images stopped")]
struct ImageWriterStopped;

/// Queues sample `sample`'s image for the report's sink.
fn queue_image(queue: &ImageQueue, sample: usize, image: RgbaImage) -> Result<(), SampleError> {
    queue.send((sample, image)).map_err(|_| SampleError::Images(Box::new(ImageWriterStopped)))
}

/// The small images the analysis shades: each goes to the report's sink (if any) and, while
/// they fit [`KEPT_IMAGE_BYTES`] and have the cluster rows' size, stays for the rows.
struct ShadedImages {
    size: u32,
    sink: Option<ImageQueue>,
    keep: bool,
    kept: HashMap<usize, RgbaImage>,
    kept_bytes: u64,
}

impl AnalysisImages for ShadedImages {
    fn size(&self) -> u32 {
        self.size
    }

    fn put(&mut self, sample: usize, image: RgbaImage) -> Result<(), SampleError> {
        let bytes = image.as_raw().len() as u64;
        let keep = self.keep && self.kept_bytes + bytes <= KEPT_IMAGE_BYTES;
        let kept = match &self.sink {
            Some(sink) => {
                let copy = keep.then(|| image.clone());
                queue_image(sink, sample, image)?;
                copy
            }
            None => keep.then_some(image),
        };
        if let Some(image) = kept {
            self.kept_bytes += bytes;
            self.kept.insert(sample, image);
        }
        Ok(())
    }
}

/// Runs the whole analysis on `samples` and returns the run record the report is written from.
/// Every sample's small image goes to `sample_images` as it is rendered; without a sink they
/// are not rendered at all. Where the analysis resolution is at least [`MIN_LAYER_SUPERSAMPLE`]
/// times their size, the analysis batches shade them from their own layers (and keep those of
/// the cluster rows' size for the rows); otherwise they are derived again and rendered after
/// it. `cancel` is checked between stages, between the analysis batches and between the
/// thumbnail batches; a cancelled run returns [`SampleError::Cancelled`] with no GPU work in
/// flight. The sink takes the images on a thread of its own; the run returns once it took the
/// last, and a failure of the sink is the run's error.
pub fn run_gallery(
    engine: &mut AttributeEngine,
    samples: Samples<'_>,
    config: &GalleryConfig,
    progress: &dyn Fn(ProgressEvent),
    cancel: &CancelToken,
    sample_images: Option<&mut dyn SampleImageSink>,
) -> Result<GalleryData, GalleryError> {
    cancel.check()?;
    let total = Instant::now();
    let Some(sink) = sample_images else {
        let mut data = gallery(engine, samples, config, progress, cancel, None)?;
        data.timings_ms.push(("total".into(), ms(total)));
        return Ok(data);
    };
    std::thread::scope(|s| {
        let (queue, images) = sync_channel::<(usize, RgbaImage)>(IMAGE_QUEUE);
        let writer = s.spawn(move || images.into_iter().try_for_each(|(sample, image)| sink.put(sample, image)));
        // The queue closes when the run returns, so the writer ends once it wrote the last.
        let run = gallery(engine, samples, config, progress, cancel, Some(queue));
        let t = Instant::now();
        let written = writer.join().unwrap_or_else(|panic| std::panic::resume_unwind(panic));
        let mut data = match (run, written) {
            (_, Err(e)) => return Err(GalleryError::Report(e)),
            (run, Ok(())) => run?,
        };
        data.timings_ms.push(("image_writes".into(), ms(t)));
        data.timings_ms.push(("total".into(), ms(total)));
        Ok(data)
    })
}

/// The pipeline of [`run_gallery`], on the caller's thread: `sample_images` queues the images
/// for the sink's thread.
fn gallery(
    engine: &mut AttributeEngine,
    samples: Samples<'_>,
    config: &GalleryConfig,
    progress: &dyn Fn(ProgressEvent),
    cancel: &CancelToken,
    sample_images: Option<ImageQueue>,
) -> Result<GalleryData, GalleryError> {
    let source: &SampleSource = match &samples {
        Samples::Drawn(source) => source,
        Samples::Adaptive(source) => source,
    };
    let mut timings: Vec<(String, f64)> = Vec::new();

    progress(ProgressEvent::Start { stage: "best view", total: 1 });
    let t = Instant::now();
    let (default_mesh, default_model) = default_model(source)?;
    let (best_view, _) = find_best_view(engine, &default_mesh, config.views.0, config.views.1, config.resolution)?;
    let viewpoint = best_view.best().viewpoint;
    timings.push(("best_view".into(), ms(t)));
    progress(ProgressEvent::Finish);

    progress(ProgressEvent::Start { stage: "derive + attributes", total: source.len() });
    let advance = |done| progress(ProgressEvent::Advance { done });
    // The small images the analysis shades: Design Explorer's, or without a report only the
    // rows', and those only while they can all be kept (otherwise they would be shaded for
    // nothing).
    let row_size = row_thumbnail_size(config);
    let size = if sample_images.is_some() { SAMPLE_IMAGE_SIZE } else { row_size };
    let all_kept = source.len() as u64 * size as u64 * size as u64 * 4 <= KEPT_IMAGE_BYTES;
    let shade = config.resolution >= MIN_LAYER_SUPERSAMPLE * size && (sample_images.is_some() || all_kept);
    // Without shading, the sink waits for the images rendered after the clustering.
    let (sink, later_sink) = if shade { (sample_images, None) } else { (None, sample_images) };
    let mut shaded = ShadedImages { size, sink, keep: size == row_size, kept: HashMap::new(), kept_bytes: 0 };
    let images = shade.then_some(&mut shaded as &mut dyn AnalysisImages);
    let resolution = config.resolution;
    let (source, analysis, uniform_end, sampling) = match samples {
        Samples::Drawn(source) => {
            let all = 0..source.len();
            let analysis =
                analyze_range(engine, source, all, viewpoint, resolution, ReducePath::Gpu, &advance, cancel, images)?;
            (source, analysis, source.len(), SamplingMode::Uniform)
        }
        Samples::Adaptive(source) => {
            let uniform_end = 1 + uniform_count(source.len().saturating_sub(1));
            let (analysis, screening) =
                sample_adaptively(engine, source, config.seed, viewpoint, resolution, &advance, cancel, images)?;
            timings.push(("adaptive_screening".into(), screening.screening_ms));
            (&*source, analysis, uniform_end, SamplingMode::Adaptive)
        }
    };
    timings.push(("derive".into(), analysis.timings.derive_ms));
    timings.push(("raster".into(), analysis.timings.gpu.raster_ms));
    let gpu = &analysis.timings.gpu;
    timings.push(("reduce".into(), gpu.reduce_ms + gpu.finalize_ms + gpu.descriptors_ms));
    if shade {
        timings.push(("sample_images".into(), gpu.images_ms));
    }
    timings.push(("attributes".into(), analysis.timings.wall_ms));
    progress(ProgressEvent::Finish);

    cancel.check()?;
    progress(ProgressEvent::Start { stage: "cluster", total: 1 });
    let t = Instant::now();
    let vectors: Vec<[f32; ATTRIBUTE_COUNT]> = analysis.vectors.iter().map(|v| v.0).collect();
    let kmeans = KMeansConfig {
        k: config.clusters,
        restarts: config.restarts,
        max_restarts: config.max_restarts,
        seed: config.seed,
        ..KMeansConfig::default()
    };
    // Without descriptors, exactly the paper's eight dimensions; with them, the attributes and
    // the descriptor floats under the set's weights. Influence stays on the attributes.
    let descriptors = engine.descriptors();
    let weights = descriptor_weights(descriptors);
    let (clustering, pca_points) =
        cluster_and_project(&analysis.vectors, &analysis.descriptors, descriptors, &weights, &kmeans);
    let parameter_influence = sample_influence(source, &vectors, 1..uniform_end);
    let ring_reps: Vec<usize> = (0..clustering.k())
        .filter(|&c| c != clustering.default_cluster)
        .map(|c| clustering.representatives[c])
        .collect();
    let ring_points: Vec<[f64; 2]> = ring_reps.iter().map(|&i| pca_points[i]).collect();
    let gallery_layout = layout(pca_points[0], &ring_points, &LayoutConfig::new(config.thumb_size));
    let order: Vec<usize> = gallery_layout.ring.iter().map(|slot| ring_reps[slot.representative]).collect();
    timings.push(("cluster".into(), ms(t)));
    progress(ProgressEvent::Finish);

    // The rows take the images the analysis kept; the ring and the rows without one are derived
    // again (the ring's models stay for their .glb files), and rendered with the default model
    // kept from the best view, each size in layered batches.
    let rows: Vec<Vec<usize>> =
        clustering.members.iter().map(|m| m.iter().take(CLUSTER_ROW_MEMBERS).copied().collect()).collect();
    let mut kept = shaded.kept;
    let shown_models: Vec<usize> = std::iter::once(0).chain(order.iter().copied()).collect();
    let mut shown: Vec<usize> = shown_models
        .iter()
        .copied()
        .chain(rows.iter().flatten().copied().filter(|sample| !kept.contains_key(sample)))
        .collect();
    shown.sort_unstable();
    shown.dedup();
    progress(ProgressEvent::Start { stage: "thumbnails", total: 3 });
    let t = Instant::now();
    let to_derive: Vec<usize> = shown.iter().copied().filter(|&sample| sample != 0).collect();
    let mut derived = source.prepare_keeping_models(&to_derive)?.into_iter();
    let mut default = Some((default_mesh, default_model));
    let mut derived_models: HashMap<usize, Model> = HashMap::new();
    let meshes: Vec<PreparedMesh> = shown
        .iter()
        .map(|&sample| {
            let next = if sample == 0 { default.take() } else { derived.next() };
            let (mesh, model) = next.ok_or(GalleryError::NotPrepared { sample })?;
            if shown_models.contains(&sample) {
                derived_models.insert(sample, model);
            }
            Ok(mesh)
        })
        .collect::<Result<_, GalleryError>>()?;
    let refs: Vec<&PreparedMesh> = meshes.iter().collect();
    let mut render = |samples: &[usize], size: u32| -> Result<Vec<Thumbnail>, GalleryError> {
        cancel.check()?;
        let jobs = samples
            .iter()
            .map(|&sample| {
                let slot = shown.binary_search(&sample).map_err(|_| GalleryError::NotPrepared { sample })?;
                Ok(Job::framing(slot, meshes[slot].sphere, viewpoint))
            })
            .collect::<Result<Vec<Job>, GalleryError>>()?;
        let images = one_per_sample(engine.render_thumbnails(&refs, &jobs, size)?, samples.len())?;
        Ok(samples.iter().zip(images).map(|(&sample, image)| Thumbnail { sample, image }).collect())
    };
    let ring_size = gallery_layout.ring.first().map_or(config.thumb_size / 3, |s| s.rect.width);
    let center =
        render(&[0], gallery_layout.center.width)?.pop().ok_or(GalleryError::ImageCount { expected: 1, got: 0 })?;
    progress(ProgressEvent::Advance { done: 1 });
    let ring = render(&order, ring_size)?;
    progress(ProgressEvent::Advance { done: 2 });
    let missing: Vec<usize> = rows.iter().flatten().copied().filter(|sample| !kept.contains_key(sample)).collect();
    let mut rendered: HashMap<usize, RgbaImage> =
        render(&missing, row_size)?.into_iter().map(|t| (t.sample, t.image)).collect();
    let cluster_rows = rows
        .iter()
        .map(|row| {
            row.iter()
                .map(|&sample| {
                    // A sample may be a member of one row only, so each image is taken once.
                    let image = kept.remove(&sample).or_else(|| rendered.remove(&sample));
                    image.map(|image| Thumbnail { sample, image }).ok_or(GalleryError::NotPrepared { sample })
                })
                .collect::<Result<Vec<_>, _>>()
        })
        .collect::<Result<Vec<_>, _>>()?;
    drop(kept);
    // Unless the analysis shaded them, Design Explorer's images are rendered here: the shown
    // samples' from the meshes above, the others derived again a batch at a time, each batch
    // bounded by its meshes' bytes as the analysis's are, so only one batch's meshes and images
    // are held.
    if let Some(sink) = later_sink {
        for (&sample, image) in shown.iter().zip(render(&shown, SAMPLE_IMAGE_SIZE)?) {
            queue_image(&sink, sample, image.image)?;
        }
        drop(refs);
        drop(meshes);
        let others: Vec<usize> = (0..source.len()).filter(|i| shown.binary_search(i).is_err()).collect();
        let resolution = SAMPLE_IMAGE_SIZE * THUMBNAIL_SUPERSAMPLE;
        let mut batches = engine.mesh_batcher(
            others.iter().copied(),
            resolution,
            Readback::RasterOnly,
            Some(SAMPLE_IMAGE_SIZE),
            MAX_SAMPLE_BATCH,
        );
        let mut done = 0;
        while let Some(meshes) = batches.next_batch(|indices| source.prepare(indices))? {
            cancel.check()?;
            let refs: Vec<&PreparedMesh> = meshes.iter().collect();
            let jobs: Vec<Job> = meshes.iter().enumerate().map(|(i, m)| Job::framing(i, m.sphere, viewpoint)).collect();
            let images = one_per_sample(engine.render_thumbnails(&refs, &jobs, SAMPLE_IMAGE_SIZE)?, jobs.len())?;
            for (&sample, image) in others[done..].iter().zip(images) {
                queue_image(&sink, sample, image)?;
            }
            done += meshes.len();
        }
    }
    let models = shown_models
        .iter()
        .map(|&sample| derived_models.remove(&sample).map(|m| (sample, m)).ok_or(GalleryError::NotPrepared { sample }))
        .collect::<Result<Vec<_>, _>>()?;
    timings.push(("thumbnails".into(), ms(t)));
    progress(ProgressEvent::Finish);

    let param_names = source.param_names();
    let samples = (0..source.len())
        .map(|i| {
            let (start_shape, params) = source.describe(i);
            SampleRecord {
                index: i,
                start_shape,
                params,
                vector: analysis.vectors[i],
                descriptors: analysis.descriptors[i].clone(),
                faces: analysis.face_counts[i],
            }
        })
        .collect();
    Ok(GalleryData {
        source: source.name(),
        device: engine.context().info.name.clone(),
        seed: config.seed,
        resolution: config.resolution,
        param_names,
        param_decimals: source.param_decimals(),
        sampling,
        influence: parameter_influence,
        samples,
        best_view,
        descriptors,
        weights,
        clustering,
        pca_points,
        order,
        layout: gallery_layout,
        thumbnails: Thumbnails { center, ring, cluster_rows },
        models,
        timings_ms: timings,
    })
}
