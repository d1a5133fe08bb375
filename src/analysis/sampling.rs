//! Sampling: the models a gallery analyses, and the pipelined analysis that derives
//! them on the CPU while the GPU renders and reduces the previous batch.
//!
//! Sample 0 is the default model. Samples 1..=N draw every `@Range` attribute uniformly and one
//! start shape uniformly from a ChaCha8 stream seeded with splitmix64(seed ⊕ i); that value is
//! also the derivation seed. A variant set (a folder of .glb files from another tool) takes the
//! place of a rule set: each file is one sample, `default.glb` (or the first in sorted order) is
//! sample 0.

use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;

use image::RgbaImage;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::analysis::attributes::{reference_vectors, AttributeVector, Variant};
use crate::analysis::camera::Viewpoint;
use crate::analysis::descriptors::{reference_descriptor_vectors, ShapeDescriptors};
use crate::gpu::{
    AttributeEngine, BatchOutput, BatchTicket, GpuError, Job, MeshBatcher, PassTimings, PreparedMesh, Readback,
};
use crate::grammar::{uniform_between, GrammarError, Limits, ParamKind, ParamValues, RuleSet, StartShape, Value};
use crate::model::gltf::{load_with_extras, GltfError};
use crate::model::Model;

#[derive(Debug, thiserror::Error)]
pub enum SampleError {
    /// Boxed, as in `Derive`: a located grammar error is large, and every `Result` of this
    /// module would carry its size.
    #[error("{0}")]
    Grammar(Box<GrammarError>),
    #[error("{0}")]
    Gltf(#[from] GltfError),
    #[error("sample {index} ({description}): {source}")]
    Derive { index: usize, description: String, source: Box<GrammarError> },
    #[error("sample {index}: {source}")]
    Model { index: usize, source: GpuError },
    #[error("{0}")]
    Gpu(#[from] GpuError),
    #[error("{}: no .glb or .gltf files in this folder", .0.display())]
    EmptyVariantSet(PathBuf),
    #[error("cannot read the variant folder {}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    #[error("the derivation thread of a batch panicked: {message}")]
    WorkerPanicked { message: String },
    #[error("--sampling adaptive draws parameters, so it needs a rule file, not a folder of variants")]
    AdaptiveNeedsRules,
    #[error("cancelled: a newer request replaced this one")]
    Cancelled,
    /// What the receiver of the analysis's images ([`AnalysisImages`]) failed with.
    #[error("{0}")]
    Images(Box<dyn std::error::Error + Send + Sync>),
}

/// Receives the small image an analysis shades of every sample from the sample's own
/// visibility layer (see [`analyze_range`]), as each batch is read back.
pub trait AnalysisImages {
    /// Side of the images: at most the analysis resolution.
    fn size(&self) -> u32;
    /// Takes sample `sample`'s image; called in sample order.
    fn put(&mut self, sample: usize, image: RgbaImage) -> Result<(), SampleError>;
}

/// `images` borrowed again for one call: the trait object's lifetime shortened to the borrow's
/// (`Option::as_deref_mut` keeps it, and `&mut` would then hold `images` for all of it).
pub fn reborrow<'a>(images: &'a mut Option<&mut dyn AnalysisImages>) -> Option<&'a mut dyn AnalysisImages> {
    images.as_mut().map(|i| &mut **i as &mut dyn AnalysisImages)
}

/// What a panic said: its payload when that is a message (`panic!` with a literal or a format),
/// which is all a payload usually is.
pub fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    match (payload.downcast_ref::<&str>(), payload.downcast_ref::<String>()) {
        (Some(text), _) => (*text).to_owned(),
        (None, Some(text)) => text.clone(),
        (None, None) => "a panic payload that is not a message".to_owned(),
    }
}

impl From<GrammarError> for SampleError {
    fn from(e: GrammarError) -> Self {
        SampleError::Grammar(Box::new(e))
    }
}

/// Asks a running analysis to stop: set from any thread, checked by the pipeline between
/// batches (never inside one, so the GPU work in flight is always waited for). Clones share
/// the flag.
#[derive(Clone, Debug, Default)]
pub struct CancelToken(Arc<AtomicBool>);

impl CancelToken {
    pub fn cancel(&self) {
        self.0.store(true, Ordering::Release);
    }

    pub fn is_cancelled(&self) -> bool {
        self.0.load(Ordering::Acquire)
    }

    /// `Err(Cancelled)` once [`Self::cancel`] was called.
    pub fn check(&self) -> Result<(), SampleError> {
        if self.is_cancelled() {
            Err(SampleError::Cancelled)
        } else {
            Ok(())
        }
    }
}

/// splitmix64: the per-sample seed mixer: sample i's seed is splitmix64(seed ⊕ i).
pub fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// One sample of a rule set: its parameter values, start shape and derivation seed.
#[derive(Clone, Debug)]
pub struct SampleSpec {
    pub values: ParamValues,
    pub start: StartShape,
    pub seed: u64,
}

/// How samples 1..=N are drawn.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum SamplingMode {
    /// Every parameter uniformly, as the paper samples.
    #[default]
    Uniform,
    /// A uniform 40 %, then samples screened from CPU-derived candidates whose predicted
    /// attributes lie farthest from those analysed (`crate::analysis::adaptive`).
    Adaptive,
}

/// One uniform draw from the ChaCha8 stream of `sample_seed` (also its derivation seed): every
/// `@Range` attribute, then a start shape; the `pinned` attributes keep `default`'s values.
pub fn uniform_spec(rules: &RuleSet, sample_seed: u64, default: &SampleSpec, pinned: &[String]) -> SampleSpec {
    let mut rng = ChaCha8Rng::seed_from_u64(sample_seed);
    let mut values = rules.sample_values(&mut rng);
    for name in pinned {
        if let Some(v) = default.values.get(name) {
            values.insert(name.clone(), v.clone());
        }
    }
    let starts = rules.start_shapes();
    let start = if starts.is_empty() { default.start } else { starts[rng.gen_range(0..starts.len())] };
    SampleSpec { values, start, seed: sample_seed }
}

/// Where the samples come from.
pub enum SampleSource {
    /// The rule set is shared: galleries around a sample of this one sample the same rules.
    /// `pinned`: the parameters `--param` fixed in every sample.
    Rules {
        rules: Arc<RuleSet>,
        specs: Vec<SampleSpec>,
        limits: Limits,
        pinned: Vec<String>,
    },
    Variants {
        root: PathBuf,
        files: Vec<PathBuf>,
        param_names: Vec<String>,
        params: Vec<Vec<String>>,
    },
}

impl SampleSource {
    /// The default model plus `samples` random samples of `rules`, with `pins` (NAME=VALUE)
    /// fixed in all of them.
    pub fn from_rules(
        rules: impl Into<Arc<RuleSet>>,
        samples: usize,
        seed: u64,
        pins: &[(String, String)],
    ) -> Result<Self, SampleError> {
        let rules = rules.into();
        let mut pinned = rules.default_values();
        for (name, value) in pins {
            rules.set_param(&mut pinned, name, value)?;
        }
        let starts = rules.start_shapes().to_vec();
        let default_start = starts.first().copied().unwrap_or(StartShape::RectM);
        let default = SampleSpec { values: pinned, start: default_start, seed: splitmix64(seed) };
        let pinned: Vec<String> = pins.iter().map(|(name, _)| name.clone()).collect();
        let mut specs = vec![default];
        for i in 1..=samples as u64 {
            specs.push(uniform_spec(&rules, splitmix64(seed ^ i), &specs[0], &pinned));
        }
        Ok(SampleSource::Rules { rules, specs, limits: Limits::default(), pinned })
    }

    /// `base` (sample 0, with the pins) and `samples` models near it: every numeric `@Range` attribute
    /// is drawn uniformly within ± `spread` × its range width of `base`'s value (clamped to the
    /// range; an integer uniformly among the integers there, at least its neighbours), enums and
    /// the start shape keep `base`'s value with probability 1 − `spread` (else one is drawn
    /// uniformly), and `pins` (NAME=VALUE) are fixed in every sample, `base` included. Sample i's stream and derivation seed are splitmix64(seed ⊕ i), as in [`Self::from_rules`].
    pub fn around(
        rules: Arc<RuleSet>,
        base: &SampleSpec,
        spread: f64,
        samples: usize,
        seed: u64,
        pins: &[(String, String)],
    ) -> Result<Self, SampleError> {
        let mut pinned = base.values.clone();
        for (name, value) in pins {
            rules.set_param(&mut pinned, name, value)?;
        }
        let spread = spread.clamp(0.0, 1.0);
        let starts = rules.start_shapes().to_vec();
        let mut specs = vec![SampleSpec { values: pinned.clone(), ..base.clone() }];
        for i in 1..=samples as u64 {
            let sample_seed = splitmix64(seed ^ i);
            let mut rng = ChaCha8Rng::seed_from_u64(sample_seed);
            let mut values = base.values.clone();
            for p in rules.params() {
                let Some(current) = base.values.get(&p.name) else { continue };
                let v = match (&p.kind, current) {
                    (ParamKind::Numeric { min, max, integer }, Value::Num(x)) => {
                        // A range wider than the largest float has an infinite width: its
                        // reach is taken end by end, so a spread of 0 reaches 0, not 0·∞.
                        let width = max - min;
                        let reach = if width.is_finite() { spread * width } else { spread * max - spread * min };
                        if *integer {
                            // A reach below one step would round back to the base value every
                            // time (a 2–4 parameter at spread 0.25 never moved): any spread
                            // reaches the neighbouring integers.
                            let reach = if spread > 0.0 { reach.max(1.0) } else { 0.0 };
                            let (lo, hi) = ((x - reach).max(*min).ceil(), (x + reach).min(*max).floor());
                            Value::Num(if lo < hi {
                                uniform_integer(&mut rng, lo, hi)
                            } else {
                                x.round().clamp(*min, *max)
                            })
                        } else {
                            let (lo, hi) = ((x - reach).max(*min), (x + reach).min(*max));
                            Value::Num(uniform_between(&mut rng, lo, hi))
                        }
                    }
                    (ParamKind::Enum { values: choices }, _) if !choices.is_empty() && rng.gen_bool(spread) => {
                        choices[rng.gen_range(0..choices.len())].clone()
                    }
                    _ => current.clone(),
                };
                values.insert(p.name.clone(), v);
            }
            for (name, _) in pins {
                if let Some(v) = pinned.get(name) {
                    values.insert(name.clone(), v.clone());
                }
            }
            let start = if !starts.is_empty() && rng.gen_bool(spread) {
                starts[rng.gen_range(0..starts.len())]
            } else {
                base.start
            };
            specs.push(SampleSpec { values, start, seed: sample_seed });
        }
        let pinned = pins.iter().map(|(name, _)| name.clone()).collect();
        Ok(SampleSource::Rules { rules, specs, limits: Limits::default(), pinned })
    }

    /// Every .glb/.gltf file of `dir`; parameters from each file's `extras.params` (or the
    /// extras object's scalar fields).
    pub fn from_variants(dir: &Path) -> Result<Self, SampleError> {
        let io = |source| SampleError::Io { path: dir.to_owned(), source };
        let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
            .map_err(io)?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                p.extension()
                    .and_then(|e| e.to_str())
                    .is_some_and(|e| e.eq_ignore_ascii_case("glb") || e.eq_ignore_ascii_case("gltf"))
            })
            .collect();
        files.sort();
        if files.is_empty() {
            return Err(SampleError::EmptyVariantSet(dir.to_owned()));
        }
        if let Some(i) = files.iter().position(|p| p.file_stem().is_some_and(|s| s == "default")) {
            let default = files.remove(i);
            files.insert(0, default);
        }
        let extras: Vec<serde_json::Map<String, serde_json::Value>> = files
            .par_iter()
            .map(|f| {
                let (_, extras) = load_with_extras(f)?;
                let params = extras.get("params").cloned().unwrap_or(extras);
                Ok(params.as_object().cloned().unwrap_or_default())
            })
            .collect::<Result<_, GltfError>>()?;
        let mut param_names: Vec<String> = Vec::new();
        for e in &extras {
            for (k, v) in e {
                if !v.is_object() && !v.is_array() && !param_names.contains(k) {
                    param_names.push(k.clone());
                }
            }
        }
        let params = extras
            .iter()
            .map(|e| {
                param_names
                    .iter()
                    .map(|n| match e.get(n) {
                        Some(serde_json::Value::String(s)) => s.clone(),
                        Some(v) => v.to_string(),
                        None => String::new(),
                    })
                    .collect()
            })
            .collect();
        Ok(SampleSource::Variants { root: dir.to_owned(), files, param_names, params })
    }

    /// Number of samples, the default included.
    pub fn len(&self) -> usize {
        match self {
            SampleSource::Rules { specs, .. } => specs.len(),
            SampleSource::Variants { files, .. } => files.len(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The rule file or variant folder, for reports.
    pub fn name(&self) -> String {
        match self {
            SampleSource::Rules { rules, .. } => rules.file_name().to_owned(),
            SampleSource::Variants { root, .. } => root.display().to_string(),
        }
    }

    /// Whether any sample can differ from the default (a rule set with no `@Range` and one
    /// start shape cannot).
    pub fn varies(&self) -> bool {
        match self {
            SampleSource::Rules { rules, .. } => !rules.params().is_empty() || rules.start_shapes().len() > 1,
            SampleSource::Variants { files, .. } => files.len() > 1,
        }
    }

    pub fn param_names(&self) -> Vec<String> {
        match self {
            SampleSource::Rules { rules, .. } => rules.params().iter().map(|p| p.name.clone()).collect(),
            SampleSource::Variants { param_names, .. } => param_names.clone(),
        }
    }

    /// Start shape (or file name) and parameter values of sample `index`, as text.
    pub fn describe(&self, index: usize) -> (String, Vec<String>) {
        match self {
            SampleSource::Rules { rules, specs, .. } => {
                let spec = &specs[index];
                let values = rules
                    .params()
                    .iter()
                    .map(|p| spec.values.get(&p.name).map(|v| v.to_string()).unwrap_or_default())
                    .collect();
                (spec.start.name().to_owned(), values)
            }
            SampleSource::Variants { files, params, .. } => {
                let name = files[index].file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
                (name, params[index].clone())
            }
        }
    }

    /// Decimal places that show each parameter (in [`Self::param_names`] order) at about a
    /// hundredth of its range; `None` where there is no range (enums, variant sets).
    pub fn param_decimals(&self) -> Vec<Option<usize>> {
        match self {
            SampleSource::Rules { rules, .. } => rules
                .params()
                .iter()
                .map(|p| match &p.kind {
                    crate::grammar::ParamKind::Numeric { min, max, integer } => {
                        Some(crate::grammar::range_decimals(*min, *max, *integer))
                    }
                    crate::grammar::ParamKind::Enum { .. } => None,
                })
                .collect(),
            SampleSource::Variants { param_names, .. } => vec![None; param_names.len()],
        }
    }

    /// Derives (or loads) sample `index`.
    pub fn model(&self, index: usize) -> Result<Model, SampleError> {
        match self {
            SampleSource::Rules { rules, specs, limits, .. } => {
                let spec = &specs[index];
                rules.derive(&spec.values, spec.start, spec.seed, limits).map_err(|source| {
                    let (start, values) = self.describe(index);
                    let names = self.param_names();
                    let params: Vec<String> = names.iter().zip(values).map(|(n, v)| format!("{n}={v}")).collect();
                    let description = format!("{start}, {}", params.join(" "));
                    SampleError::Derive { index, description, source: Box::new(source) }
                })
            }
            SampleSource::Variants { files, .. } => Ok(load_with_extras(&files[index])?.0),
        }
    }

    /// Derives and prepares the samples `indices` in parallel, in that order, on the
    /// derivation threads (see [`derivation_pool`]).
    pub fn prepare(&self, indices: &[usize]) -> Result<Vec<PreparedMesh>, SampleError> {
        self.derive_each(indices, |mesh, _| mesh)
    }

    /// [`Self::prepare`], keeping the models too: for the samples whose models are shown
    /// besides their images, so that none is derived twice.
    pub fn prepare_keeping_models(&self, indices: &[usize]) -> Result<Vec<(PreparedMesh, Model)>, SampleError> {
        self.derive_each(indices, |mesh, model| (mesh, model))
    }

    /// Derives every sample of `indices` and prepares its mesh, and makes `keep(mesh, model)` of
    /// them, in parallel on the derivation threads, in the order of `indices`.
    fn derive_each<T: Send>(
        &self,
        indices: &[usize],
        keep: impl Fn(PreparedMesh, Model) -> T + Sync,
    ) -> Result<Vec<T>, SampleError> {
        let derive = || {
            indices
                .par_iter()
                .map(|&i| {
                    let model = self.model(i)?;
                    let mesh = PreparedMesh::new(&model).map_err(|source| SampleError::Model { index: i, source })?;
                    Ok(keep(mesh, model))
                })
                .collect()
        };
        match derivation_pool() {
            Some(pool) => pool.install(derive),
            None => derive(),
        }
    }
}

/// How much lower than the caller's the derivation threads' CPU priority is (Linux nice steps).
const DERIVATION_NICE_STEPS: i32 = 10;

/// The threads that derive and prepare samples: as many as rayon's default pool, at
/// [`DERIVATION_NICE_STEPS`] below the caller's priority on Linux. While the device works on
/// batch k, these threads derive batch k+1. On lavapipe the device is CPU threads as well, and
/// at equal priority the prefetch took about half the cores from the batch in flight, so the
/// batch's timestamps measured that sharing rather than its passes. Lower, the device's threads
/// run when they are ready and the derivation takes every cycle they leave: the same work on the
/// same cores, so samples/s does not change (BENCHMARKS §2, "Derivation at a lower priority").
/// `None` if the pool cannot be built; the derivation then runs on the caller's pool.
fn derivation_pool() -> Option<&'static rayon::ThreadPool> {
    static POOL: std::sync::OnceLock<Option<rayon::ThreadPool>> = std::sync::OnceLock::new();
    POOL.get_or_init(|| {
        rayon::ThreadPoolBuilder::new()
            .thread_name(|i| format!("derive-{i}"))
            .start_handler(|_| lower_this_threads_priority())
            .build()
            .ok()
    })
    .as_ref()
}

/// Lowers the calling thread's CPU priority by [`DERIVATION_NICE_STEPS`] (to at most 19).
#[cfg(target_os = "linux")]
fn lower_this_threads_priority() {
    // SAFETY: getpriority and setpriority only read their integer arguments. On Linux, nice is
    // per thread and PRIO_PROCESS with id 0 names the calling thread alone, so no other thread
    // changes. A failure leaves the thread where it was, which only shares cores as before.
    unsafe {
        let current = libc::getpriority(libc::PRIO_PROCESS, 0);
        libc::setpriority(libc::PRIO_PROCESS, 0, (current + DERIVATION_NICE_STEPS).min(19));
    }
}

/// Elsewhere the process shares one priority, and lowering it would slow the device's threads too.
#[cfg(not(target_os = "linux"))]
fn lower_this_threads_priority() {}

/// Which path turns the samples' visibility layers into vectors.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ReducePath {
    /// GPU reductions; only the vectors are read back (the analysis path).
    #[default]
    Gpu,
    /// Every layer read back and reduced by the CPU reference.
    Cpu,
    /// Raster only, no reduction and no vectors: the floor of the other two (benchmarks).
    RasterOnly,
}

/// Where the analysis of all samples spent its time.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct AnalysisTimings {
    /// Derivation + preparation on the CPU, summed over batches (mostly hidden behind the GPU).
    pub derive_ms: f64,
    /// Derivation time not hidden behind GPU work (the first batch).
    pub derive_exposed_ms: f64,
    /// Host wall time spent submitting batches (uploads included) and waiting for them.
    pub gpu_wall_ms: f64,
    pub gpu: PassTimings,
    /// CPU reference reduction over read-back layers ([`ReducePath::Cpu`]).
    pub cpu_reduce_ms: f64,
    pub bytes_read_back: u64,
    pub wall_ms: f64,
    pub batches: usize,
    pub triangles: u64,
    /// The most bytes of derived meshes held on the host at once, waiting for their batch
    /// (`crate::gpu::MeshBatcher::peak_held_bytes`).
    pub peak_held_bytes: u64,
}

impl AnalysisTimings {
    /// Adds the timings of another analysis run after this one.
    pub fn absorb(&mut self, other: &AnalysisTimings) {
        self.derive_ms += other.derive_ms;
        self.derive_exposed_ms += other.derive_exposed_ms;
        self.gpu_wall_ms += other.gpu_wall_ms;
        self.gpu += other.gpu;
        self.cpu_reduce_ms += other.cpu_reduce_ms;
        self.bytes_read_back += other.bytes_read_back;
        self.wall_ms += other.wall_ms;
        self.batches += other.batches;
        self.triangles += other.triangles;
        self.peak_held_bytes = self.peak_held_bytes.max(other.peak_held_bytes);
    }
}

#[derive(Clone, Debug, Default)]
pub struct SampleAnalysis {
    /// Cluster-variant vector of every sample.
    pub vectors: Vec<AttributeVector>,
    /// The engine's descriptor floats of every sample (empty without descriptors).
    pub descriptors: Vec<Vec<f32>>,
    pub face_counts: Vec<usize>,
    pub timings: AnalysisTimings,
}

/// Largest batch of samples analysed at once; the bytes of its meshes are bounded as well
/// (`crate::gpu::MeshBatcher`).
pub const MAX_SAMPLE_BATCH: usize = 128;

/// Renders every sample from `viewpoint` (each framed by its own bounding sphere) and reads back
/// its cluster-variant vector. Batch k+1 is derived on the rayon pool and batch k-1 is read
/// back while batch k is on the GPU. `progress` is called with the number of samples done.
pub fn analyze_samples(
    engine: &mut AttributeEngine,
    source: &SampleSource,
    viewpoint: Viewpoint,
    resolution: u32,
    reduce: ReducePath,
    progress: &dyn Fn(usize),
) -> Result<SampleAnalysis, SampleError> {
    let all = 0..source.len();
    analyze_range(engine, source, all, viewpoint, resolution, reduce, progress, &CancelToken::default(), None)
}

/// [`analyze_samples`] for the samples `range` of `source` only; `progress` counts from 0.
/// `cancel` is checked before each batch is derived and submitted; a cancelled analysis waits
/// for the batches in flight and returns [`SampleError::Cancelled`]. With `images`, every
/// batch also shades each sample's image from its layer, and `images` receives them: the
/// small images cost no derivation and no raster of their own.
#[allow(clippy::too_many_arguments)]
pub fn analyze_range(
    engine: &mut AttributeEngine,
    source: &SampleSource,
    range: Range<usize>,
    viewpoint: Viewpoint,
    resolution: u32,
    reduce: ReducePath,
    progress: &dyn Fn(usize),
    cancel: &CancelToken,
    images: Option<&mut dyn AnalysisImages>,
) -> Result<SampleAnalysis, SampleError> {
    let result = analyze_in_batches(engine, source, range, viewpoint, resolution, reduce, progress, cancel, images);
    match result {
        // Cancelled between batches: the engine is fine once the batches in flight are done, and
        // a failure to wait for them is the error to report.
        Err(SampleError::Cancelled) => {
            engine.drain()?;
            Err(SampleError::Cancelled)
        }
        Err(e) => {
            // A failure may leave a batch in flight: wait for it so the engine can be used again
            // (and nothing it uses is freed under the GPU). The first error is the one reported.
            let _ = engine.drain();
            Err(e)
        }
        ok => ok,
    }
}

#[allow(clippy::too_many_arguments)]
fn analyze_in_batches(
    engine: &mut AttributeEngine,
    source: &SampleSource,
    samples: Range<usize>,
    viewpoint: Viewpoint,
    resolution: u32,
    reduce: ReducePath,
    progress: &dyn Fn(usize),
    cancel: &CancelToken,
    mut images: Option<&mut dyn AnalysisImages>,
) -> Result<SampleAnalysis, SampleError> {
    cancel.check()?;
    let start = Instant::now();
    let n = samples.end.min(source.len());
    let readback = match reduce {
        ReducePath::Gpu => Readback::Vectors,
        ReducePath::Cpu => Readback::LayersOnly,
        ReducePath::RasterOnly => Readback::RasterOnly,
    };
    // Batches bounded by their meshes' bytes, on the host while they wait and on the GPU, and
    // by the engine's capacity, of at most MAX_SAMPLE_BATCH samples (`MeshBatcher`): each is
    // one batch of the engine.
    engine.check_resolution(resolution, readback)?;
    let image = images.as_ref().map(|i| i.size());
    let mut batches = engine.mesh_batcher(samples.start..n, resolution, readback, image, MAX_SAMPLE_BATCH);
    let mut out = SampleAnalysis::default();
    let timed_batch = |batches: &mut MeshBatcher| {
        let t = Instant::now();
        let batch = batches.next_batch(|indices| source.prepare(indices)).transpose();
        batch.map(|meshes| meshes.map(|m| (m, t.elapsed().as_secs_f64() * 1e3)))
    };
    let mut next = timed_batch(&mut batches);
    if let Some(Ok((_, ms))) = &next {
        out.timings.derive_exposed_ms = *ms;
    }
    // Batch k is submitted as soon as it is derived; while the GPU works on it a worker derives
    // batch k+1 and the main thread collects batch k-1 (two batches in flight, so the upload of
    // k overlaps the GPU work of k-1) or, where that does not pay off, batch k itself.
    let overlap = engine.overlaps_batches();
    let mut in_flight: Option<(BatchTicket, Vec<usize>)> = None;
    loop {
        cancel.check()?;
        let (meshes, derive_ms) = match next.take() {
            Some(r) => r?,
            None => break,
        };
        out.timings.derive_ms += derive_ms;
        let jobs: Vec<Job> = meshes.iter().enumerate().map(|(i, m)| Job::framing(i, m.sphere, viewpoint)).collect();
        let refs: Vec<&PreparedMesh> = meshes.iter().collect();
        out.timings.triangles += meshes.iter().map(|m| m.triangle_count() as u64).sum::<u64>();
        let face_counts: Vec<usize> = meshes.iter().map(|m| m.faces.len()).collect();
        let t = Instant::now();
        let ticket = engine.submit_batch_with_images(&refs, &jobs, resolution, Variant::Cluster, readback, image)?;
        out.timings.gpu_wall_ms += t.elapsed().as_secs_f64() * 1e3;
        // The batch's geometry now lives in the slot's buffers.
        drop(refs);
        drop(meshes);

        let previous = if overlap { in_flight.replace((ticket, face_counts)) } else { Some((ticket, face_counts)) };
        let descriptors = engine.descriptors();
        let first = samples.start + out.vectors.len();
        let (collected, derived) = std::thread::scope(|s| {
            let worker = s.spawn(|| timed_batch(&mut batches));
            // The images go out while the worker derives: their receiver's work (encoding,
            // writing) overlaps the derivation.
            let collected = previous.map(|(t, counts)| {
                let mut c = collect_timed(engine, t, counts)?;
                hand_out(&mut c.0, first, reborrow(&mut images))?;
                Ok::<_, SampleError>(c)
            });
            (collected, worker.join())
        });
        if let Some(c) = collected {
            absorb(&mut out, c?, reduce, resolution, descriptors);
            progress(out.vectors.len());
        }
        next = derived.map_err(|payload| SampleError::WorkerPanicked { message: panic_message(payload.as_ref()) })?;
    }
    if let Some((ticket, counts)) = in_flight.take() {
        let mut c = collect_timed(engine, ticket, counts)?;
        hand_out(&mut c.0, samples.start + out.vectors.len(), images)?;
        absorb(&mut out, c, reduce, resolution, engine.descriptors());
        progress(out.vectors.len());
    }
    out.timings.wall_ms = start.elapsed().as_secs_f64() * 1e3;
    out.timings.peak_held_bytes = batches.peak_held_bytes();
    Ok(out)
}

/// Gives `images` the images of a collected batch whose first sample is `first`.
fn hand_out(batch: &mut BatchOutput, first: usize, images: Option<&mut dyn AnalysisImages>) -> Result<(), SampleError> {
    if let Some(images) = images {
        for (i, image) in std::mem::take(&mut batch.images).into_iter().enumerate() {
            images.put(first + i, image)?;
        }
    }
    Ok(())
}

/// Waits for a batch and reads it back: (output, its samples' face counts, wall ms of the wait).
fn collect_timed(
    engine: &mut AttributeEngine,
    ticket: BatchTicket,
    face_counts: Vec<usize>,
) -> Result<(BatchOutput, Vec<usize>, f64), GpuError> {
    let start = Instant::now();
    let out = engine.collect_batch(ticket)?;
    Ok((out, face_counts, start.elapsed().as_secs_f64() * 1e3))
}

/// Adds one collected batch (output, face counts, collect wall ms) to the analysis; the CPU
/// path computes the engine's `descriptors` from the layers, as it does the vectors.
fn absorb(
    out: &mut SampleAnalysis,
    collected: (BatchOutput, Vec<usize>, f64),
    reduce: ReducePath,
    resolution: u32,
    descriptors: ShapeDescriptors,
) {
    let (batch, face_counts, collect_ms) = collected;
    out.timings.gpu += batch.timings;
    out.timings.gpu_wall_ms += collect_ms;
    out.timings.bytes_read_back += batch.bytes_read_back;
    out.timings.batches += 1;
    let (vectors, descriptor_floats) = if reduce == ReducePath::Cpu {
        let t = Instant::now();
        let v = reference_vectors(&batch.visibility, resolution, &batch.jobs, &batch.faces, Variant::Cluster);
        let d = reference_descriptor_vectors(&batch.visibility, resolution, &batch.jobs, &batch.faces, descriptors);
        out.timings.cpu_reduce_ms += t.elapsed().as_secs_f64() * 1e3;
        (v, d)
    } else {
        (batch.vectors, batch.descriptors)
    };
    out.vectors.extend(vectors);
    out.descriptors.extend(descriptor_floats);
    out.face_counts.extend(face_counts);
}

/// An integer drawn uniformly from [lo, hi] (integers, lo < hi); past ±2⁵³, where floats are no
/// longer every integer, a uniform real rounded.
fn uniform_integer(rng: &mut impl rand::Rng, lo: f64, hi: f64) -> f64 {
    const EXACT: f64 = 9_007_199_254_740_992.0;
    if lo >= -EXACT && hi <= EXACT {
        rng.gen_range(lo as i64..=hi as i64) as f64
    } else {
        uniform_between(rng, lo, hi).round().clamp(lo, hi)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_around_vary_small_integers_and_keep_the_pins_in_every_sample() {
        let src = "@Range(2, 4)\nattr levels = 3\n@Range(0, 10)\nattr height = 5\nLot --> extrude(height) X\n";
        let rules = Arc::new(RuleSet::parse(src, "a.cga", std::path::Path::new(".")).expect("parses"));
        let base = SampleSpec { values: rules.default_values(), start: rules.start_shapes()[0], seed: 1 };
        let specs = |pins: &[(String, String)]| match SampleSource::around(rules.clone(), &base, 0.25, 60, 7, pins) {
            Ok(SampleSource::Rules { specs, .. }) => specs,
            _ => panic!("samples around the base"),
        };
        let levels = |s: &SampleSpec| match s.values["levels"] {
            Value::Num(n) => n,
            _ => panic!("a number"),
        };
        let drawn = specs(&[]);
        assert_eq!(drawn[0].values, base.values, "no pins: sample 0 is the base");
        assert!(drawn.iter().all(|s| [2.0, 3.0, 4.0].contains(&levels(s))), "integers within the range");
        assert!(drawn[1..].iter().any(|s| levels(s) != 3.0), "a 2–4 parameter moves at spread 0.25");
        let pinned = specs(&[("levels".into(), "4".into())]);
        assert!(pinned.iter().all(|s| levels(s) == 4.0), "the pin holds in every sample, the centre included");
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn derivation_threads_run_below_the_callers_priority() {
        // SAFETY: getpriority only reads its arguments; PRIO_PROCESS 0 is the calling thread.
        let nice = || unsafe { libc::getpriority(libc::PRIO_PROCESS, 0) };
        let caller = nice();
        let pool = derivation_pool().expect("the derivation pool builds");
        let workers: Vec<i32> = pool.broadcast(|_| nice());
        assert!(!workers.is_empty());
        for worker in workers {
            assert_eq!(worker, (caller + DERIVATION_NICE_STEPS).min(19), "caller at {caller}");
        }
        assert_eq!(nice(), caller, "the caller's own priority is unchanged");
    }

    #[test]
    fn a_worker_panic_keeps_its_message() {
        let literal = std::thread::spawn(|| panic!("a literal")).join().expect_err("panics");
        assert_eq!(panic_message(literal.as_ref()), "a literal");
        let formatted = std::thread::spawn(|| panic!("sample {}", 7)).join().expect_err("panics");
        assert_eq!(panic_message(formatted.as_ref()), "sample 7");
        let other = std::thread::spawn(|| std::panic::panic_any(7u8)).join().expect_err("panics");
        assert_eq!(panic_message(other.as_ref()), "a panic payload that is not a message");
        let e = SampleError::WorkerPanicked { message: panic_message(formatted.as_ref()) };
        assert_eq!(e.to_string(), "the derivation thread of a batch panicked: sample 7");
    }

    #[test]
    fn splitmix_matches_the_reference_stream() {
        // First outputs of the reference splitmix64 generator seeded with 0.
        assert_eq!(splitmix64(0), 0xe220a8397b1dcdaf);
        assert_ne!(splitmix64(1), splitmix64(2));
    }
}
