//! The analysis engine's façade: batches of jobs rendered into one layered visibility target,
//! reduced on the GPU, and only the vectors read back: 8 attribute floats per layer, and the
//! engine's k shape-descriptor floats where it computes them.
//!
//! The parts live beside it: [`super::prepare`] (meshes and jobs), [`super::batch`] (budgets,
//! batch plans and the slots' resources), [`super::memory`] (placement), [`super::passes`]
//! (recording of every pass) and [`super::sync`] (submission, fences, barriers).

use std::mem::ManuallyDrop;
use std::sync::Arc;
use std::time::Duration;

use image::RgbaImage;

use super::batch::{BatchLimits, BatchSlot, MeshBatcher, PendingBatch};
use super::memory::{MemoryModel, MemoryUse};
use super::passes::Passes;
use super::prepare::{compact_meshes, Job, PreparedMesh};
use super::shader_variants::{self, Reduction};
use super::Readback;
use super::{DeviceInfo, DeviceKind, GpuContext, GpuError};
use crate::analysis::abi::{
    layer_lane_band_rows, layer_texel_band_rows, DescriptorCounters, FaceRecord, JobRecord, LayerCounters,
    ThumbnailPush, GROUP_WIDTH, LAYER_LANES, STRIP_ROWS, THUMBNAIL_MAX_SIDE,
};
use crate::analysis::attributes::{AttributeVector, Variant};
use crate::analysis::descriptors::{Family, ShapeDescriptors};

/// GPU time of each pass of a batch (timestamp queries), in milliseconds.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct PassTimings {
    /// Host time writing geometry and tables into mapped or staging buffers.
    pub upload_ms: f64,
    pub raster_ms: f64,
    pub reduce_ms: f64,
    pub finalize_ms: f64,
    /// The shape-descriptor pass (pixel pass and finalize); 0 without descriptors.
    pub descriptors_ms: f64,
    /// Images shaded from the layers of an analysis batch; 0 without.
    pub images_ms: f64,
    pub readback_ms: f64,
}

impl std::ops::AddAssign for PassTimings {
    fn add_assign(&mut self, o: Self) {
        self.upload_ms += o.upload_ms;
        self.raster_ms += o.raster_ms;
        self.reduce_ms += o.reduce_ms;
        self.finalize_ms += o.finalize_ms;
        self.descriptors_ms += o.descriptors_ms;
        self.images_ms += o.images_ms;
        self.readback_ms += o.readback_ms;
    }
}

/// What [`AttributeEngine::evaluate_with_descriptors`] gives for its jobs, in job order.
#[derive(Clone, Debug, Default)]
pub struct Evaluation {
    pub vectors: Vec<AttributeVector>,
    /// The engine's descriptor floats per job (empty without descriptors).
    pub descriptors: Vec<Vec<f32>>,
    pub timings: PassTimings,
}

#[derive(Clone, Debug, Default)]
pub struct BatchOutput {
    pub vectors: Vec<AttributeVector>,
    /// Per job, the engine's descriptor floats (empty vectors without descriptors).
    pub descriptors: Vec<Vec<f32>>,
    pub timings: PassTimings,
    /// Per job, R×R visibility ids, row-major (unless [`Readback::Vectors`]).
    pub visibility: Vec<Vec<u32>>,
    /// Per job, the counters the finalize pass read (with [`Readback::Everything`]).
    pub counters: Vec<LayerCounters>,
    /// Per job, the descriptor pass's counters (with [`Readback::Everything`] and descriptors).
    pub descriptor_counters: Vec<DescriptorCounters>,
    /// Per job, the image shaded from its layer (for a batch submitted with an image size).
    pub images: Vec<RgbaImage>,
    /// The batch's job and face tables as uploaded, for the CPU reference.
    pub jobs: Vec<JobRecord>,
    pub faces: Vec<FaceRecord>,
    pub bytes_read_back: u64,
}

/// How the per-pixel reduction gets its counts into the per-layer counters (the strategies
/// are compared in BENCHMARKS.md; all give the same counters).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ReductionStrategy {
    /// Every pixel updates every counter with global atomics.
    GlobalAtomics,
    /// Workgroup shared-memory accumulation, merged once per workgroup.
    Shared,
    /// Subgroup arithmetic for scalar counters before the shared/global atomics.
    Subgroup,
    /// Per-face pixel runs counted in registers; histograms built per face afterwards. The
    /// default on GPUs.
    FaceRuns,
    /// Face runs over a linear copy of the ids in a storage buffer instead of the image.
    FaceRunsBuffer,
    /// One invocation per layer and band of rows, walking it row by row with face runs along
    /// the rows, consecutive layers in neighbouring lanes: for CPU devices (lavapipe), whose
    /// invocations are the SIMD lanes of a core.
    LayerLanes,
    /// Layer lanes reading the linear ids four pixels a fetch (on CPU devices in place, from
    /// the image the raster pass rendered into; elsewhere from a copy), and the weights, face
    /// tallies, records and planes, through texel-buffer views; each lane walks its job's
    /// pixel box, four rows side by side, lanes in order of box area: the default on CPU
    /// devices.
    LayerTexels,
}

impl ReductionStrategy {
    pub const ALL: [ReductionStrategy; 7] = [
        ReductionStrategy::GlobalAtomics,
        ReductionStrategy::Shared,
        ReductionStrategy::Subgroup,
        ReductionStrategy::FaceRuns,
        ReductionStrategy::FaceRunsBuffer,
        ReductionStrategy::LayerLanes,
        ReductionStrategy::LayerTexels,
    ];

    /// The fastest strategy for this device, as measured in BENCHMARKS.md: layer texels on a
    /// CPU device (layer lanes where it lacks the texel-buffer formats), face runs on a GPU.
    pub fn preferred(device: &DeviceInfo) -> Self {
        match (device.kind, device.texel_buffers) {
            (DeviceKind::Cpu, true) => ReductionStrategy::LayerTexels,
            (DeviceKind::Cpu, false) => ReductionStrategy::LayerLanes,
            _ => ReductionStrategy::FaceRuns,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            ReductionStrategy::GlobalAtomics => "global-atomics",
            ReductionStrategy::Shared => "shared",
            ReductionStrategy::Subgroup => "subgroup",
            ReductionStrategy::FaceRuns => "face-runs",
            ReductionStrategy::FaceRunsBuffer => "face-runs-buffer",
            ReductionStrategy::LayerLanes => "layer-lanes",
            ReductionStrategy::LayerTexels => "layer-texels",
        }
    }

    /// Whether the pixel pass reads the ids from a buffer: a linear copy made after the raster
    /// pass, or the linear image itself (see `BatchLimits::ids_in_place`).
    pub fn reads_ids_from_buffer(self) -> bool {
        self.shaders().ids_from_buffer
    }

    /// Whether the passes read through texel-buffer views.
    pub fn reads_texels(self) -> bool {
        self == ReductionStrategy::LayerTexels
    }

    /// Whether jobs need per-face tallies.
    pub fn uses_face_tallies(self) -> bool {
        self.shaders().face_tallies
    }

    /// Workgroups of the pixel pass for `layers` layers at `resolution`².
    pub(super) fn pixel_dispatch(self, resolution: u32, layers: u32) -> [u32; 3] {
        match self {
            ReductionStrategy::LayerLanes => {
                [layers.div_ceil(LAYER_LANES), resolution.div_ceil(layer_lane_band_rows(resolution)), 1]
            }
            ReductionStrategy::LayerTexels => {
                [layers.div_ceil(LAYER_LANES), resolution.div_ceil(layer_texel_band_rows(resolution)), 1]
            }
            _ => [resolution.div_ceil(GROUP_WIDTH), resolution.div_ceil(STRIP_ROWS), layers],
        }
    }

    /// The shaders of this strategy's passes.
    pub(super) fn shaders(self) -> &'static Reduction {
        match self {
            ReductionStrategy::GlobalAtomics => &shader_variants::GLOBAL_ATOMICS,
            ReductionStrategy::Shared => &shader_variants::SHARED,
            ReductionStrategy::Subgroup => &shader_variants::SUBGROUP,
            ReductionStrategy::FaceRuns => &shader_variants::FACE_RUNS_IMAGE,
            ReductionStrategy::FaceRunsBuffer => &shader_variants::FACE_RUNS_BUFFER,
            ReductionStrategy::LayerLanes => &shader_variants::LAYER_LANES,
            // The descriptor pass reads the ids with load_id, from the same linear ids.
            ReductionStrategy::LayerTexels => &shader_variants::LAYER_TEXELS,
        }
    }
}

impl std::str::FromStr for ReductionStrategy {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Self::ALL.into_iter().find(|k| k.name() == s).ok_or_else(|| {
            let names: Vec<&str> = Self::ALL.iter().map(|k| k.name()).collect();
            format!("unknown strategy `{s}`; expected one of {}", names.join(", "))
        })
    }
}

#[derive(Clone, Copy, Debug)]
pub struct EngineConfig {
    /// Memory the batches in flight may use together for targets and per-batch buffers
    /// (lowered to half the device budget where VK_EXT_memory_budget reports less). The
    /// default fits two full sampling batches (128 samples) of a Petronas-sized model at 256²
    /// with the layer readback of the CPU path, or the linear id copy of layer-texels where it
    /// cannot read the ids in place.
    pub memory_budget: u64,
    /// Bytes of derived meshes (vertices, indices, face and plane tables) an analysis holds on
    /// the host for one batch while they wait for their upload ([`MeshBatcher`]); a mesh
    /// larger than this gets a batch of its own. The default holds a full batch (128 samples)
    /// of Petronas-sized models several times over, and bounds one of 4M-face models (about
    /// 0.5 GB each) to one model a batch.
    pub host_batch_bytes: u64,
    /// The reduction strategy; `None`: the device's preferred one ([`ReductionStrategy::preferred`]).
    pub strategy: Option<ReductionStrategy>,
    /// Shape descriptors appended to every layer's vector (none: the paper's eight attributes).
    pub descriptors: ShapeDescriptors,
    /// How long to wait for one batch before the GPU counts as hung.
    pub gpu_timeout: Duration,
    /// The least time dropping the engine waits for its batches in flight, so a caller that
    /// gave up early (a short timeout) still sees its work finish and its memory freed; past
    /// it and `gpu_timeout`, what the batches use is leaked (see the engine's Drop).
    pub drop_grace: Duration,
}

impl Default for EngineConfig {
    fn default() -> Self {
        EngineConfig {
            memory_budget: 384 << 20,
            host_batch_bytes: 256 << 20,
            strategy: None,
            descriptors: ShapeDescriptors::None,
            gpu_timeout: Duration::from_secs(120),
            drop_grace: Duration::from_secs(10),
        }
    }
}

/// Thumbnails average THUMBNAIL_SUPERSAMPLE² visibility samples per pixel (9; at least 4 are needed for
/// smooth edges).
pub const THUMBNAIL_SUPERSAMPLE: u32 = 3;

/// Samples a pixel along each axis of the images an analysis batch shades from its layers
/// (4 a pixel, spread over the 8/3 layer pixels under a 96 px image's pixel at 256²): what smooth
/// edges need at that size, for a third less shading than 9 (BENCHMARKS.md §20).
pub const LAYER_IMAGE_SAMPLES: u32 = 2;

/// `layers` images of `size`² from `pixels`, the layers' RGBA8 images back to back.
fn split_images(pixels: Vec<u8>, size: u32) -> Result<Vec<RgbaImage>, GpuError> {
    let bytes = size as usize * size as usize * 4;
    pixels
        .chunks(bytes)
        .map(|layer| {
            RgbaImage::from_raw(size, size, layer.to_vec()).ok_or(GpuError::ThumbnailSize { bytes: layer.len(), size })
        })
        .collect()
}

/// Batch slots: one per descriptor set, so one per batch in flight.
const SLOTS: usize = super::BATCHES_IN_FLIGHT;

/// A submitted batch; [`AttributeEngine::collect_batch`] waits for it and reads it back.
#[must_use = "a submitted batch holds its slot until it is collected"]
#[derive(Debug)]
pub struct BatchTicket(usize);

pub struct AttributeEngine {
    config: EngineConfig,
    strategy: ReductionStrategy,
    limits: BatchLimits,
    // Two sets of per-batch resources, so one batch can be uploaded (and the previous one read
    // back) while the GPU works on another; dropped (after Drop waited for them) before the
    // pipelines and bindings, and those before the context.
    slots: Vec<BatchSlot>,
    // Dropped by hand in Drop, and only when no batch can still be running: a pending command
    // buffer binds these pipelines, layouts and descriptor sets.
    passes: ManuallyDrop<Passes>,
    ctx: Arc<GpuContext>,
}

impl AttributeEngine {
    pub fn new(ctx: Arc<GpuContext>, config: EngineConfig) -> Result<Self, GpuError> {
        let strategy = config.strategy.unwrap_or_else(|| ReductionStrategy::preferred(&ctx.info));
        if strategy.reads_texels() && !ctx.info.texel_buffers {
            return Err(GpuError::NoTexelBuffers { strategy: strategy.name() });
        }
        let passes = Passes::new(&ctx, strategy, config.descriptors)?;
        let mut slots =
            passes.bindings.sets.iter().map(|&set| BatchSlot::new(&ctx, set)).collect::<Result<Vec<_>, _>>()?;
        if let Some(pass) = &passes.descriptors {
            for (slot, &set) in slots.iter_mut().zip(&pass.sets) {
                slot.descriptors.set = set;
            }
        }
        let info = &ctx.info;
        let device_half = ctx.device_budget() / 2;
        let budget = if device_half > 0 { config.memory_budget.min(device_half) } else { config.memory_budget };
        // The texel views cover the same bytes as the storage bindings; the narrowest format
        // (R32_SFLOAT planes) bounds them at 4 bytes a texel.
        let max_binding = if strategy.reads_texels() {
            info.max_storage_buffer_range.min(info.max_texel_buffer_elements.saturating_mul(4))
        } else {
            info.max_storage_buffer_range
        };
        let limits = BatchLimits {
            slot_budget: budget / SLOTS as u64,
            max_binding,
            max_layers: info.max_layers.min(info.max_workgroups_z).min(info.max_draw_indirect_count),
            face_tallies: strategy.uses_face_tallies(),
            ids_copy: strategy.reads_ids_from_buffer(),
            // A CPU device's images are plain memory whatever their tiling, so rendering into a
            // linear one costs nothing and saves layer-texels its copy of the ids; a GPU renders
            // into linear images slowly, if at all, so the discrete-GPU model (which the tests
            // also run on lavapipe) keeps the copy.
            ids_in_place: strategy.reads_texels()
                && info.kind == DeviceKind::Cpu
                && info.linear_id_layers > 0
                && ctx.memory_model == MemoryModel::Native,
            texel_reads: strategy.reads_texels(),
            slots: SLOTS as u64,
            descriptor_floats: config.descriptors.floats() as u64,
            zernike_basis: config.descriptors.has(Family::Zernike),
            // Whether uploads go through a staging twin, for the budget of the basis table: a 1 MiB probe.
            staged_uploads: ctx.place_buffer(MemoryUse::Upload, 1 << 20, u32::MAX)?.staging.is_some(),
        };
        Ok(AttributeEngine { config, strategy, limits, slots, passes: ManuallyDrop::new(passes), ctx })
    }

    pub fn context(&self) -> &Arc<GpuContext> {
        &self.ctx
    }

    /// The reduction strategy this engine runs (the configured one, or the device's preferred).
    pub fn strategy(&self) -> ReductionStrategy {
        self.strategy
    }

    /// Whether the reduction reads the ids in place, from the linear image the raster pass
    /// rendered into, rather than from a copy (layer-texels on a CPU device): the engine is set
    /// to, and no target made so far fell back to the copy.
    pub fn reads_ids_in_place(&self) -> bool {
        self.limits.ids_in_place
            && self.slots.iter().filter_map(|s| s.target.as_ref()).all(|t| t.ids_in_place.is_some())
    }

    /// The shape descriptors this engine appends to every layer's vector.
    pub fn descriptors(&self) -> ShapeDescriptors {
        self.config.descriptors
    }

    /// How long later waits for a batch may take before the GPU counts as hung.
    pub fn set_gpu_timeout(&mut self, timeout: Duration) {
        self.config.gpu_timeout = timeout;
    }

    /// How long a wait for a batch may take before the GPU counts as hung.
    pub fn gpu_timeout(&self) -> Duration {
        self.config.gpu_timeout
    }

    /// Whether keeping a second batch in flight (uploading it while the GPU renders the first)
    /// pays off on this device. Not on a CPU device: there the "GPU" runs on the same cores as
    /// the upload and the derivation, and the overlap measured slower (243 against 274 samples/s
    /// on lavapipe, BENCHMARKS.md §3).
    pub fn overlaps_batches(&self) -> bool {
        self.ctx.info.kind != DeviceKind::Cpu
    }

    /// The lowest slot with no batch in flight, so a caller that never overlaps uses one slot.
    fn free_slot(&self) -> Result<usize, GpuError> {
        self.slots.iter().position(|s| s.pending.is_none() && !s.submission.in_flight()).ok_or(GpuError::BatchSlotBusy)
    }

    /// How many jobs fit one batch at `resolution` whatever their meshes: the memory budget
    /// (shared by the batches in flight) and the device's layer, dispatch and draw limits.
    pub fn batch_capacity(&self, resolution: u32, readback: Readback) -> usize {
        self.limits.capacity(resolution, readback, None)
    }

    /// Whether batches at `resolution` reading back `readback` can run at all: the descriptor
    /// pass's basis table fits a binding and leaves room in the budget. [`Self::plan_batches`]
    /// checks it too; an analysis calls it before deriving any model.
    pub fn check_resolution(&self, resolution: u32, readback: Readback) -> Result<(), GpuError> {
        self.limits.check_descriptors(resolution, readback)
    }

    /// Splits `jobs` into consecutive ranges that each fit one batch, meshes included (large
    /// models need fewer jobs per batch); an error names the limit a single job breaks.
    pub fn plan_batches(
        &self,
        meshes: &[&PreparedMesh],
        jobs: &[Job],
        resolution: u32,
        readback: Readback,
    ) -> Result<Vec<std::ops::Range<usize>>, GpuError> {
        self.limits.plan(meshes, jobs, resolution, readback, None)
    }

    /// Batches of `samples`, one job a mesh, at `resolution` reading back `readback` and
    /// shading images of `image`² (if any), at most `max_jobs` a batch: each fits one batch of
    /// this engine and the host byte budget (`EngineConfig::host_batch_bytes`) but where a
    /// single mesh is larger.
    pub fn mesh_batcher(
        &self,
        samples: impl IntoIterator<Item = usize>,
        resolution: u32,
        readback: Readback,
        image: Option<u32>,
        max_jobs: usize,
    ) -> MeshBatcher {
        MeshBatcher::new(self.limits, samples, resolution, readback, image, max_jobs, self.config.host_batch_bytes)
    }

    /// Evaluates any number of jobs, split into batches that fit; each batch uploads only the
    /// meshes its jobs use.
    pub fn evaluate(
        &mut self,
        meshes: &[&PreparedMesh],
        jobs: &[Job],
        resolution: u32,
        variant: Variant,
    ) -> Result<(Vec<AttributeVector>, PassTimings), GpuError> {
        self.evaluate_with_descriptors(meshes, jobs, resolution, variant).map(|e| (e.vectors, e.timings))
    }

    /// [`Self::evaluate`], with every job's descriptor floats (empty without descriptors).
    pub fn evaluate_with_descriptors(
        &mut self,
        meshes: &[&PreparedMesh],
        jobs: &[Job],
        resolution: u32,
        variant: Variant,
    ) -> Result<Evaluation, GpuError> {
        let mut vectors = Vec::with_capacity(jobs.len());
        let mut descriptors = Vec::with_capacity(jobs.len());
        let mut timings = PassTimings::default();
        for range in self.plan_batches(meshes, jobs, resolution, Readback::Vectors)? {
            let (batch_meshes, batch_jobs) = compact_meshes(meshes, &jobs[range]);
            let out = self.run_batch(&batch_meshes, &batch_jobs, resolution, variant, Readback::Vectors)?;
            vectors.extend(out.vectors);
            descriptors.extend(out.descriptors);
            timings += out.timings;
        }
        Ok(Evaluation { vectors, descriptors, timings })
    }

    /// Renders shaded, anti-aliased, outlined `size`×`size` thumbnails of `jobs`,
    /// batched in layers; only these images are read back.
    pub fn render_thumbnails(
        &mut self,
        meshes: &[&PreparedMesh],
        jobs: &[Job],
        size: u32,
    ) -> Result<Vec<RgbaImage>, GpuError> {
        let resolution = size.saturating_mul(THUMBNAIL_SUPERSAMPLE);
        let max_side = self.ctx.info.max_image_side.min(THUMBNAIL_MAX_SIDE);
        if size == 0 || resolution > max_side {
            return Err(GpuError::BadResolution { resolution: size, max: max_side / THUMBNAIL_SUPERSAMPLE });
        }
        let image = Some(size);
        let capacity = self.limits.capacity(resolution, Readback::RasterOnly, image);
        let slot = self.free_slot()?;
        let mut images = Vec::with_capacity(jobs.len());
        for range in self.limits.plan(meshes, jobs, resolution, Readback::RasterOnly, image)? {
            let (batch_meshes, batch_jobs) = compact_meshes(meshes, &jobs[range]);
            let ctx = self.ctx.clone();
            let s = &mut self.slots[slot];
            let push = ThumbnailPush::new(size, resolution, THUMBNAIL_SUPERSAMPLE, batch_jobs.len() as u32);
            let (readback, limits) = (Readback::RasterOnly, &self.limits);
            let up = s.upload(&ctx, &batch_meshes, &batch_jobs, resolution, capacity, readback, limits, Some(push))?;
            self.passes.bind(s, &up)?;
            let cmd = s.submission.begin()?;
            self.passes.record_thumbnails(s, cmd, &up)?;
            s.submission.submit()?;
            s.submission.wait(self.config.gpu_timeout)?;
            images.extend(split_images(s.thumbnail_pixels.read(up.thumbnail_bytes as usize)?, size)?);
        }
        Ok(images)
    }

    /// Renders and reduces one batch in a single submission and waits for it.
    pub fn run_batch(
        &mut self,
        meshes: &[&PreparedMesh],
        jobs: &[Job],
        resolution: u32,
        variant: Variant,
        readback: Readback,
    ) -> Result<BatchOutput, GpuError> {
        if jobs.is_empty() {
            return Ok(BatchOutput::default());
        }
        let ticket = self.submit_batch(meshes, jobs, resolution, variant, readback)?;
        self.collect_batch(ticket)
    }

    /// Uploads one batch into the next free slot and submits it without waiting: the caller can
    /// upload and submit another batch (or do CPU work) while the GPU runs this one. At most
    /// two batches are in flight; collect them in any order. The jobs must fit one batch (see
    /// [`Self::plan_batches`]).
    pub fn submit_batch(
        &mut self,
        meshes: &[&PreparedMesh],
        jobs: &[Job],
        resolution: u32,
        variant: Variant,
        readback: Readback,
    ) -> Result<BatchTicket, GpuError> {
        self.submit_batch_with_images(meshes, jobs, resolution, variant, readback, None)
    }

    /// [`Self::submit_batch`], also shading an `image`² thumbnail of every job from its layer
    /// (if given; at most the resolution) with [`LAYER_IMAGE_SAMPLES`]² samples a pixel, as
    /// [`Self::render_thumbnails`] shades them from its supersampled layers: the analysis's own
    /// raster gives the small images, and only the images are read back besides what
    /// `readback` asks for. The batch must fit one batch with its images
    /// ([`Self::mesh_batcher`] with the same `image`).
    pub fn submit_batch_with_images(
        &mut self,
        meshes: &[&PreparedMesh],
        jobs: &[Job],
        resolution: u32,
        variant: Variant,
        readback: Readback,
        image: Option<u32>,
    ) -> Result<BatchTicket, GpuError> {
        let slot = self.free_slot()?;
        if jobs.is_empty() {
            return Err(GpuError::EmptyBatch);
        }
        if resolution == 0 || resolution > self.ctx.info.max_image_side {
            return Err(GpuError::BadResolution { resolution, max: self.ctx.info.max_image_side });
        }
        if let Some(size) = image {
            if size == 0 || size > resolution || resolution > THUMBNAIL_MAX_SIDE {
                return Err(GpuError::BadImageSize { size, resolution, max_side: THUMBNAIL_MAX_SIDE });
            }
        }
        let plan = self.limits.plan(meshes, jobs, resolution, readback, image)?;
        if plan.len() > 1 {
            return Err(GpuError::BatchTooLarge { jobs: jobs.len(), capacity: plan[0].len() });
        }
        let capacity = self.limits.capacity(resolution, readback, image);
        let ctx = self.ctx.clone();
        let upload_start = std::time::Instant::now();
        let s = &mut self.slots[slot];
        let images = image.map(|size| ThumbnailPush::new(size, resolution, LAYER_IMAGE_SAMPLES, jobs.len() as u32));
        let up = s.upload(&ctx, meshes, jobs, resolution, capacity, readback, &self.limits, images)?;
        if let (Some(pass), true) = (&mut self.passes.descriptors, readback.reduces_on_gpu()) {
            pass.prepare(&ctx, &mut s.descriptors, up.layers, resolution, readback, self.config.gpu_timeout)?;
        }
        let upload_ms = upload_start.elapsed().as_secs_f64() * 1e3;
        self.passes.bind(s, &up)?;
        let cmd = s.submission.begin()?;
        self.passes.record_analysis(s, cmd, &up, variant, readback)?;
        s.submission.submit()?;
        s.pending = Some(PendingBatch { up, readback, upload_ms });
        Ok(BatchTicket(slot))
    }

    /// Waits for a submitted batch and reads back what its [`Readback`] asked for. The slot
    /// is freed only once the wait succeeded: after a timeout or a lost device it stays
    /// in flight, and nothing the GPU may still use is reused or freed.
    pub fn collect_batch(&mut self, ticket: BatchTicket) -> Result<BatchOutput, GpuError> {
        let s = self.slots.get_mut(ticket.0).ok_or(GpuError::NoBatchInFlight)?;
        if s.pending.is_none() {
            return Err(GpuError::NoBatchInFlight);
        }
        s.submission.wait(self.config.gpu_timeout)?;
        let PendingBatch { up, readback, upload_ms } = s.pending.take().ok_or(GpuError::NoBatchInFlight)?;
        let ms = s.timestamps.intervals_ms()?;
        let timings = PassTimings {
            upload_ms,
            raster_ms: ms[0],
            reduce_ms: ms[1],
            finalize_ms: ms[2],
            descriptors_ms: ms[3],
            images_ms: ms[4],
            readback_ms: ms[5],
        };
        let jobs = up.layers as usize;
        let mut out = BatchOutput { timings, ..Default::default() };
        if readback.reduces_on_gpu() {
            out.vectors = s.vectors.read::<AttributeVector>(jobs)?;
            out.bytes_read_back += up.vector_bytes;
            let k = self.config.descriptors.floats();
            if k == 0 {
                out.descriptors = vec![Vec::new(); jobs];
            } else {
                (out.descriptors, out.descriptor_counters) = s.descriptors.read(jobs, k, readback)?;
                out.bytes_read_back += s.descriptors.bytes_read_back(readback);
            }
        }
        if let Some(images) = up.images {
            out.images = split_images(s.thumbnail_pixels.read(up.thumbnail_bytes as usize)?, images.size)?;
            out.bytes_read_back += up.thumbnail_bytes;
        }
        if readback == Readback::Everything {
            out.counters = s.counters_readback.read(jobs)?;
            out.bytes_read_back += up.counter_bytes;
        }
        if readback.copies_layers() {
            let pixels = (up.resolution * up.resolution) as usize;
            let all: Vec<u32> = s.layers_readback.read(pixels * jobs)?;
            out.visibility = all.chunks(pixels).map(<[u32]>::to_vec).collect();
            out.bytes_read_back += up.layer_bytes * jobs as u64;
            out.jobs = up.records;
            out.faces = up.faces;
        }
        Ok(out)
    }

    /// Waits for every batch still in flight and forgets it (an error path that abandons its
    /// tickets calls this before it reuses the engine).
    pub fn drain(&mut self) -> Result<(), GpuError> {
        for s in &mut self.slots {
            s.submission.wait(self.config.gpu_timeout)?;
            s.pending = None;
        }
        Ok(())
    }
}

impl Drop for AttributeEngine {
    fn drop(&mut self) {
        // Nothing a submitted batch uses may be destroyed before the GPU is done with it, and
        // nothing here may wait without bound (a hung GPU would hang the caller's exit). A slot
        // whose fence does not signal in time is leaked, and with it everything its command
        // buffer references beyond the slot: the pipelines, layouts and descriptor pool of
        // `passes`. Each leaked object holds its own Arc of the context, so the device outlives
        // them too (the context is leaked with them). Slots that finished are freed as usual.
        let timeout = self.config.gpu_timeout.max(self.config.drop_grace);
        let mut hung = false;
        for mut slot in std::mem::take(&mut self.slots) {
            if slot.submission.wait(timeout).is_err() {
                hung = true;
                std::mem::forget(slot);
            }
        }
        if !hung {
            // SAFETY: `passes` is not used after this; every slot's submission was waited for, so
            // no pending command buffer uses its pipelines or sets.
            unsafe { ManuallyDrop::drop(&mut self.passes) };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_preferred_strategy_follows_the_device_kind_and_its_texel_formats() {
        let device = |kind: DeviceKind, texel_buffers| DeviceInfo { kind, texel_buffers, ..Default::default() };
        assert_eq!(ReductionStrategy::preferred(&device(DeviceKind::Cpu, true)), ReductionStrategy::LayerTexels);
        assert_eq!(ReductionStrategy::preferred(&device(DeviceKind::Cpu, false)), ReductionStrategy::LayerLanes);
        assert_eq!(ReductionStrategy::preferred(&device(DeviceKind::Discrete, true)), ReductionStrategy::FaceRuns);
        assert_eq!(ReductionStrategy::preferred(&device(DeviceKind::Integrated, true)), ReductionStrategy::FaceRuns);
    }

    #[test]
    fn every_pass_any_engine_can_build_was_compiled_at_build_time() {
        use super::super::shader::spirv;
        use crate::analysis::descriptors::Family;
        for strategy in ReductionStrategy::ALL {
            for packed in [true, false] {
                for variant in strategy.shaders().passes(packed) {
                    spirv(&variant).unwrap_or_else(|e| panic!("{}: {e}", strategy.name()));
                }
            }
            for set in ShapeDescriptors::ALL.into_iter().filter(|s| !s.is_none()) {
                let families = [Family::Zernike, Family::Contour, Family::Colour].map(|f| set.has(f));
                for variant in shader_variants::descriptor_passes(strategy.shaders(), families) {
                    spirv(&variant).unwrap_or_else(|e| panic!("{}: {e}", set.name()));
                }
            }
        }
    }
}
