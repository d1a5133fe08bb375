//! The analysis engine: batches of jobs rendered into one layered visibility target, reduced on
//! the GPU, and only the 8-float vectors read back.

use std::sync::Arc;

use ash::vk;
use image::RgbaImage;

use super::layout::{
    DrawCommand, FaceRecord, FaceTally, JobRecord, LayerCounters, ReducePush, ThumbnailPush, VisibilityVertex,
    BINDING_COUNTERS, BINDING_FACES, BINDING_FACE_PLANES, BINDING_FACE_TALLIES, BINDING_JOBS, BINDING_PIXEL_WEIGHTS,
    BINDING_THUMBNAILS, BINDING_VECTORS, BINDING_VISIBLE_BITS, MAX_TERMINALS,
};
use super::pipelines::{AnalysisBindings, Pipeline, Submission, TimestampPool, DEPTH_FORMAT, VISIBILITY_FORMAT};
use super::resources::{Buffer, LayeredImage, MemoryUse};
use super::shader::ShaderCompiler;
use super::{GpuContext, GpuError};
use crate::attributes::{face_records, pixel_weights, AttributeVector, Variant};
use crate::camera::{focal_px, Camera};
use crate::model::{Model, ModelError, Sphere};

/// A model prepared for the visibility pass: triangles with mesh-local face ids and its face
/// table. Built once per model, on any thread.
#[derive(Clone, Debug)]
pub struct PreparedMesh {
    pub vertices: Vec<VisibilityVertex>,
    pub indices: Vec<u32>,
    pub faces: Vec<FaceRecord>,
    /// Plane offset n·p of each face, so thumbnails can tell creases from coplanar neighbours.
    pub planes: Vec<f32>,
    pub terminal_count: u32,
    pub sphere: Sphere,
}

impl PreparedMesh {
    pub fn new(model: &Model) -> Result<Self, GpuError> {
        // An empty model is a valid sample (a rule set may derive nothing): it renders as an
        // empty image. Non-finite coordinates are not.
        match model.validate() {
            Ok(()) | Err(ModelError::Empty) => {}
            Err(e) => return Err(GpuError::BadModel(e.to_string())),
        }
        if model.terminals.len() > MAX_TERMINALS {
            return Err(GpuError::TooManyTerminals { found: model.terminals.len(), max: MAX_TERMINALS });
        }
        let tri = model.triangulate();
        let vertices = tri
            .positions
            .iter()
            .zip(&tri.vertex_face)
            .map(|(p, &face)| VisibilityVertex { position: p.to_array(), face })
            .collect();
        Ok(PreparedMesh {
            vertices,
            indices: tri.indices,
            faces: face_records(model),
            planes: model.faces.iter().map(|f| f.normal.dot(f.polygon[0])).collect(),
            terminal_count: model.terminals.len() as u32,
            sphere: model.bounding_sphere(),
        })
    }

    pub fn triangle_count(&self) -> usize {
        self.indices.len() / 3
    }
}

/// One layer of a batch: mesh `mesh` (an index into the batch's meshes) seen by `camera`.
#[derive(Clone, Copy, Debug)]
pub struct Job {
    pub mesh: usize,
    pub camera: Camera,
}

/// GPU time of each pass of a batch (timestamp queries), in milliseconds.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct PassTimings {
    /// Host time writing geometry and tables into mapped buffers.
    pub upload_ms: f64,
    pub raster_ms: f64,
    pub reduce_ms: f64,
    pub finalize_ms: f64,
    pub readback_ms: f64,
}

impl std::ops::AddAssign for PassTimings {
    fn add_assign(&mut self, o: Self) {
        self.upload_ms += o.upload_ms;
        self.raster_ms += o.raster_ms;
        self.reduce_ms += o.reduce_ms;
        self.finalize_ms += o.finalize_ms;
        self.readback_ms += o.readback_ms;
    }
}

/// What a batch reads back besides the vectors.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Readback {
    /// Only the attribute vectors (the analysis path).
    Vectors,
    /// Also every visibility layer and every layer's counters (CPU reference, tests).
    Everything,
    /// Only the visibility layers, with no GPU reduction at all: the input of the CPU
    /// reference path that benchmarks compare against.
    LayersOnly,
    /// Nothing: raster only, the floor benchmarks compare whole runs against.
    RasterOnly,
}

impl Readback {
    fn copies_layers(self) -> bool {
        matches!(self, Readback::Everything | Readback::LayersOnly)
    }

    fn reduces_on_gpu(self) -> bool {
        matches!(self, Readback::Vectors | Readback::Everything)
    }
}

#[derive(Clone, Debug, Default)]
pub struct BatchOutput {
    pub vectors: Vec<AttributeVector>,
    pub timings: PassTimings,
    /// Per job, R×R visibility ids, row-major (unless [`Readback::Vectors`]).
    pub visibility: Vec<Vec<u32>>,
    /// Per job, the counters the finalize pass read (with [`Readback::Everything`]).
    pub counters: Vec<LayerCounters>,
    /// The batch's job and face tables as uploaded, for the CPU reference.
    pub jobs: Vec<JobRecord>,
    pub faces: Vec<FaceRecord>,
    pub bytes_read_back: u64,
}

/// How the per-pixel reduction gets its counts into the per-layer counters (the strategies
/// are compared in BENCHMARKS.md; all give the same counters).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ReductionStrategy {
    /// Every pixel updates every counter with global atomics.
    GlobalAtomics,
    /// Workgroup shared-memory accumulation, merged once per workgroup.
    Shared,
    /// Subgroup arithmetic for scalar counters before the shared/global atomics.
    Subgroup,
    /// Per-face pixel runs counted in registers; histograms built per face afterwards.
    #[default]
    FaceRuns,
}

impl ReductionStrategy {
    pub const ALL: [ReductionStrategy; 4] = [
        ReductionStrategy::GlobalAtomics,
        ReductionStrategy::Shared,
        ReductionStrategy::Subgroup,
        ReductionStrategy::FaceRuns,
    ];

    pub fn name(self) -> &'static str {
        match self {
            ReductionStrategy::GlobalAtomics => "global-atomics",
            ReductionStrategy::Shared => "shared",
            ReductionStrategy::Subgroup => "subgroup",
            ReductionStrategy::FaceRuns => "face-runs",
        }
    }

    /// The shader and defines of the pixel pass and of the face pass.
    fn shaders(
        self,
    ) -> ((&'static str, &'static [(&'static str, &'static str)]), &'static [(&'static str, &'static str)]) {
        match self {
            ReductionStrategy::GlobalAtomics => (("reduce_pixels.comp", &[("STRATEGY", "STRATEGY_GLOBAL")]), &[]),
            ReductionStrategy::Shared => (("reduce_pixels.comp", &[("STRATEGY", "STRATEGY_SHARED")]), &[]),
            ReductionStrategy::Subgroup => (("reduce_pixels.comp", &[("STRATEGY", "STRATEGY_SUBGROUP")]), &[]),
            ReductionStrategy::FaceRuns => (("reduce_face_runs.comp", &[]), &[("FACE_RUNS", "1")]),
        }
    }
}

#[derive(Clone, Copy, Debug)]
pub struct EngineConfig {
    /// Device memory one batch may use for its layered targets and per-layer buffers.
    pub memory_budget: u64,
    pub strategy: ReductionStrategy,
}

impl Default for EngineConfig {
    fn default() -> Self {
        EngineConfig { memory_budget: 256 << 20, strategy: ReductionStrategy::default() }
    }
}

/// A host-visible buffer that is reallocated only when a batch needs more room.
struct GrowableBuffer {
    usage: vk::BufferUsageFlags,
    memory_use: MemoryUse,
    buffer: Option<Buffer>,
}

impl GrowableBuffer {
    fn new(usage: vk::BufferUsageFlags, memory_use: MemoryUse) -> Self {
        GrowableBuffer { usage, memory_use, buffer: None }
    }

    /// Whether `ensure(size)` will allocate a new buffer.
    fn needs_growth(&self, size: u64) -> bool {
        self.buffer.as_ref().is_none_or(|b| b.size < size)
    }

    fn ensure(&mut self, ctx: &Arc<GpuContext>, size: u64) -> Result<&mut Buffer, GpuError> {
        if self.needs_growth(size) {
            // Grow by half again so a slowly growing workload does not reallocate every batch.
            self.buffer = None;
            self.buffer = Some(Buffer::new(ctx, size + size / 2, self.usage, self.memory_use)?);
        }
        self.buffer.as_mut().ok_or(GpuError::NoMemoryType)
    }

    fn upload<T: bytemuck::Pod>(&mut self, ctx: &Arc<GpuContext>, data: &[T]) -> Result<vk::Buffer, GpuError> {
        self.upload_parts(ctx, std::iter::once(data))
    }

    /// Writes the parts back to back, without gathering them in host memory first.
    fn upload_parts<'a, T: bytemuck::Pod>(
        &mut self,
        ctx: &Arc<GpuContext>,
        parts: impl Iterator<Item = &'a [T]> + Clone,
    ) -> Result<vk::Buffer, GpuError> {
        let total: usize = parts.clone().map(std::mem::size_of_val).sum();
        let b = self.ensure(ctx, total as u64)?;
        let mut offset = 0u64;
        for part in parts {
            let bytes: &[u8] = bytemuck::cast_slice(part);
            b.write(offset, bytes);
            offset += bytes.len() as u64;
        }
        Ok(b.buffer)
    }
}

/// The layered visibility target: ids and depth, one layer per job.
struct VisibilityTarget {
    ids: LayeredImage,
    depth: LayeredImage,
}

impl VisibilityTarget {
    fn new(ctx: &Arc<GpuContext>, side: u32, layers: u32) -> Result<Self, GpuError> {
        let ids = LayeredImage::new(
            ctx,
            VISIBILITY_FORMAT,
            side,
            layers,
            vk::ImageUsageFlags::COLOR_ATTACHMENT | vk::ImageUsageFlags::STORAGE | vk::ImageUsageFlags::TRANSFER_SRC,
            vk::SampleCountFlags::TYPE_1,
        )?;
        let depth = LayeredImage::new(
            ctx,
            DEPTH_FORMAT,
            side,
            layers,
            vk::ImageUsageFlags::DEPTH_STENCIL_ATTACHMENT,
            vk::SampleCountFlags::TYPE_1,
        )?;
        Ok(VisibilityTarget { ids, depth })
    }
}

/// Handles and sizes of one uploaded batch.
struct UploadedBatch {
    vertex_buffer: vk::Buffer,
    index_buffer: vk::Buffer,
    draw_buffer: vk::Buffer,
    counter_buffer: vk::Buffer,
    counter_bytes: u64,
    bits_buffer: vk::Buffer,
    bits_bytes: u64,
    tally_buffer: vk::Buffer,
    /// Whether the tally buffer was just allocated and must be zeroed once.
    tallies_fresh: bool,
    vector_bytes: u64,
    layer_bytes: u64,
    readback_buffer: Option<vk::Buffer>,
    records: Vec<JobRecord>,
    faces: Vec<FaceRecord>,
}

/// Thumbnails average THUMBNAIL_SUPERSAMPLE² visibility samples per pixel (9: SPEC §5 asks
/// for at least 4).
pub const THUMBNAIL_SUPERSAMPLE: u32 = 3;

/// Timestamps written per batch: start, after raster, after reduce, after finalize, after readback.
const TIMESTAMPS: u32 = 5;

/// Batches in flight at once: one on the GPU while the next is uploaded.
const SLOTS: usize = 2;

/// One batch's worth of GPU resources: its descriptor set, target, buffers, timestamps and
/// command buffer, and what its submission needs read back.
struct BatchSlot {
    set: vk::DescriptorSet,
    pending: Option<PendingBatch>,
    target: Option<VisibilityTarget>,
    weights: Option<(u32, Buffer)>,
    vertices: GrowableBuffer,
    indices: GrowableBuffer,
    draws: GrowableBuffer,
    jobs: GrowableBuffer,
    faces: GrowableBuffer,
    counters: GrowableBuffer,
    visible_bits: GrowableBuffer,
    vectors: GrowableBuffer,
    layers_readback: GrowableBuffer,
    planes: GrowableBuffer,
    tallies: GrowableBuffer,
    thumbnail_pixels: GrowableBuffer,
    timestamps: TimestampPool,
    submission: Submission,
}

impl BatchSlot {
    fn new(ctx: &Arc<GpuContext>, set: vk::DescriptorSet) -> Result<Self, GpuError> {
        let storage = vk::BufferUsageFlags::STORAGE_BUFFER | vk::BufferUsageFlags::TRANSFER_DST;
        Ok(BatchSlot {
            set,
            pending: None,
            target: None,
            weights: None,
            vertices: GrowableBuffer::new(vk::BufferUsageFlags::VERTEX_BUFFER, MemoryUse::Upload),
            indices: GrowableBuffer::new(vk::BufferUsageFlags::INDEX_BUFFER, MemoryUse::Upload),
            draws: GrowableBuffer::new(vk::BufferUsageFlags::INDIRECT_BUFFER, MemoryUse::Upload),
            jobs: GrowableBuffer::new(vk::BufferUsageFlags::STORAGE_BUFFER, MemoryUse::Upload),
            faces: GrowableBuffer::new(vk::BufferUsageFlags::STORAGE_BUFFER, MemoryUse::Upload),
            counters: GrowableBuffer::new(storage, MemoryUse::Readback),
            visible_bits: GrowableBuffer::new(storage, MemoryUse::DeviceOnly),
            vectors: GrowableBuffer::new(vk::BufferUsageFlags::STORAGE_BUFFER, MemoryUse::Readback),
            layers_readback: GrowableBuffer::new(vk::BufferUsageFlags::TRANSFER_DST, MemoryUse::Readback),
            planes: GrowableBuffer::new(vk::BufferUsageFlags::STORAGE_BUFFER, MemoryUse::Upload),
            tallies: GrowableBuffer::new(storage, MemoryUse::DeviceOnly),
            thumbnail_pixels: GrowableBuffer::new(vk::BufferUsageFlags::STORAGE_BUFFER, MemoryUse::Readback),
            timestamps: TimestampPool::new(ctx, TIMESTAMPS)?,
            submission: Submission::new(ctx)?,
        })
    }
}

/// What a submitted batch needs to be read back.
struct PendingBatch {
    up: UploadedBatch,
    jobs: usize,
    resolution: u32,
    readback: Readback,
    upload_ms: f64,
}

/// A submitted batch; [`AttributeEngine::collect_batch`] waits for it and reads it back.
#[must_use = "a submitted batch holds its slot until it is collected"]
#[derive(Debug)]
pub struct BatchTicket(usize);

pub struct AttributeEngine {
    config: EngineConfig,
    // Two sets of per-batch resources, so one batch can be uploaded (and the previous one read
    // back) while the GPU works on another; dropped before the pipelines and bindings.
    slots: Vec<BatchSlot>,
    thumbnail: Pipeline,
    finalize: Pipeline,
    reduce_faces: Pipeline,
    reduce_pixels: Pipeline,
    visibility: Pipeline,
    bindings: AnalysisBindings,
    ctx: Arc<GpuContext>,
}

impl AttributeEngine {
    pub fn new(ctx: Arc<GpuContext>, config: EngineConfig) -> Result<Self, GpuError> {
        let compiler = ShaderCompiler::new()?;
        let bindings = AnalysisBindings::new(&ctx)?;
        let ((pixel_shader, pixel_defines), face_defines) = config.strategy.shaders();
        let slots = bindings.sets.iter().map(|&set| BatchSlot::new(&ctx, set)).collect::<Result<Vec<_>, _>>()?;
        Ok(AttributeEngine {
            config,
            slots,
            thumbnail: Pipeline::compute(&ctx, &compiler, &bindings, "thumbnail.comp", &[])?,
            finalize: Pipeline::compute(&ctx, &compiler, &bindings, "finalize.comp", &[])?,
            reduce_faces: Pipeline::compute(&ctx, &compiler, &bindings, "reduce_faces.comp", face_defines)?,
            reduce_pixels: Pipeline::compute(&ctx, &compiler, &bindings, pixel_shader, pixel_defines)?,
            visibility: Pipeline::visibility(&ctx, &compiler, &bindings)?,
            bindings,
            ctx,
        })
    }

    pub fn context(&self) -> &Arc<GpuContext> {
        &self.ctx
    }

    /// Whether keeping a second batch in flight (uploading it while the GPU renders the first)
    /// pays off on this device. Not on a CPU device: there the "GPU" runs on the same cores as
    /// the upload and the derivation, and the overlap measured slower (243 against 274 samples/s
    /// on lavapipe, BENCHMARKS.md §3).
    pub fn overlaps_batches(&self) -> bool {
        self.ctx.info.kind != "cpu"
    }

    /// Binds `set` and the push constants for the compute passes that follow on `cmd`.
    fn bind_compute(&self, cmd: vk::CommandBuffer, set: vk::DescriptorSet, push: &[u8]) {
        let d = &self.ctx.device;
        // SAFETY: `cmd` is recording; the set and layout are owned by `self`; `push` fits the
        // layout's one push-constant range (both push structs are 16 bytes, asserted in layout.rs).
        unsafe {
            d.cmd_bind_descriptor_sets(
                cmd,
                vk::PipelineBindPoint::COMPUTE,
                self.bindings.pipeline_layout,
                0,
                &[set],
                &[],
            );
            d.cmd_push_constants(cmd, self.bindings.pipeline_layout, vk::ShaderStageFlags::COMPUTE, 0, push);
        }
    }

    /// The lowest slot with no batch in flight, so a caller that never overlaps uses one slot.
    fn free_slot(&self) -> Result<usize, GpuError> {
        self.slots.iter().position(|s| s.pending.is_none()).ok_or(GpuError::BatchSlotBusy)
    }

    /// Bytes one layer costs at `resolution`: ids, depth, counters, vector (and a readback copy).
    fn layer_bytes(resolution: u32, readback: Readback) -> u64 {
        let pixels = resolution as u64 * resolution as u64;
        let images = pixels * 8;
        let copy = if readback.copies_layers() { pixels * 4 } else { 0 };
        images + copy + std::mem::size_of::<LayerCounters>() as u64 + 32 + 128 + 20
    }

    /// How many jobs fit one batch at `resolution`: the memory budget (shared by the batches in
    /// flight), the device's layer limit and its dispatch limit, whichever is smallest.
    pub fn batch_capacity(&self, resolution: u32, readback: Readback) -> usize {
        let by_memory = (self.config.memory_budget / SLOTS as u64 / Self::layer_bytes(resolution, readback)).max(1);
        by_memory.min(self.ctx.info.max_layers as u64).min(self.ctx.info.max_workgroups_z as u64) as usize
    }

    /// Evaluates any number of jobs, split into batches of [`Self::batch_capacity`]; each batch
    /// uploads only the meshes its jobs use.
    pub fn evaluate(
        &mut self,
        meshes: &[&PreparedMesh],
        jobs: &[Job],
        resolution: u32,
        variant: Variant,
    ) -> Result<(Vec<AttributeVector>, PassTimings), GpuError> {
        let capacity = self.batch_capacity(resolution, Readback::Vectors);
        let mut vectors = Vec::with_capacity(jobs.len());
        let mut timings = PassTimings::default();
        for chunk in jobs.chunks(capacity) {
            let (batch_meshes, batch_jobs) = compact_meshes(meshes, chunk);
            let out = self.run_batch(&batch_meshes, &batch_jobs, resolution, variant, Readback::Vectors)?;
            vectors.extend(out.vectors);
            timings += out.timings;
        }
        Ok((vectors, timings))
    }

    /// Uploads the geometry and tables of one batch, makes sure every per-batch buffer and the
    /// target are large enough, and points the descriptor set at them.
    fn upload_batch(
        &mut self,
        slot: usize,
        meshes: &[&PreparedMesh],
        jobs: &[Job],
        resolution: u32,
        capacity: usize,
        layer_copy: bool,
        thumbnail_bytes: u64,
    ) -> Result<UploadedBatch, GpuError> {
        let ctx = self.ctx.clone();
        let layers = jobs.len() as u32;
        let strategy = self.config.strategy;
        let slot = &mut self.slots[slot];

        // Geometry and tables of all meshes in one vertex, index and face buffer each, written
        // straight into the mapped memory.
        let mut placement = Vec::with_capacity(meshes.len());
        let (mut first_index, mut first_vertex, mut first_face) = (0u32, 0i32, 0u32);
        for m in meshes {
            placement.push((first_index, first_vertex, first_face));
            first_index += m.indices.len() as u32;
            first_vertex += m.vertices.len() as i32;
            first_face += m.faces.len() as u32;
        }
        let mut records = Vec::with_capacity(jobs.len());
        let mut draws = Vec::with_capacity(jobs.len());
        let mut visible_words = 0u32;
        for (i, job) in jobs.iter().enumerate() {
            let mesh = meshes.get(job.mesh).ok_or(GpuError::BadJob { job: i, mesh: job.mesh })?;
            let (first_index, vertex_offset, face_offset) = placement[job.mesh];
            records.push(job_record(&job.camera, face_offset, mesh, visible_words));
            visible_words += (mesh.faces.len() as u32).div_ceil(32);
            draws.push(DrawCommand {
                index_count: mesh.indices.len() as u32,
                instance_count: 1,
                first_index,
                vertex_offset,
                first_instance: i as u32,
            });
        }

        if slot.target.as_ref().is_none_or(|t| t.ids.side != resolution || t.ids.layers < layers) {
            slot.target = None;
            // A batch that fills more than half the budget is likely followed by more like it:
            // allocate the whole capacity once instead of growing layer by layer.
            let want = if layers as usize * 2 > capacity { capacity as u32 } else { layers };
            slot.target = Some(VisibilityTarget::new(&ctx, resolution, want)?);
        }
        if slot.weights.as_ref().is_none_or(|(r, _)| *r != resolution) {
            slot.weights = Some((
                resolution,
                Buffer::with_data(&ctx, &pixel_weights(resolution), vk::BufferUsageFlags::STORAGE_BUFFER)?,
            ));
        }

        let vertex_buffer = slot.vertices.upload_parts(&ctx, meshes.iter().map(|m| m.vertices.as_slice()))?;
        let index_buffer = slot.indices.upload_parts(&ctx, meshes.iter().map(|m| m.indices.as_slice()))?;
        let draw_buffer = slot.draws.upload(&ctx, &draws)?;
        let job_buffer = slot.jobs.upload(&ctx, &records)?;
        let face_buffer = slot.faces.upload_parts(&ctx, meshes.iter().map(|m| m.faces.as_slice()))?;
        let counter_bytes = (jobs.len() * std::mem::size_of::<LayerCounters>()) as u64;
        let counter_buffer = slot.counters.ensure(&ctx, counter_bytes)?.buffer;
        let bits_bytes = visible_words.max(1) as u64 * 4;
        let bits_buffer = slot.visible_bits.ensure(&ctx, bits_bytes)?.buffer;
        let vector_bytes = jobs.len() as u64 * 32;
        let vector_buffer = slot.vectors.ensure(&ctx, vector_bytes)?.buffer;
        let layer_bytes = resolution as u64 * resolution as u64 * 4;
        let readback_buffer = if layer_copy {
            Some(slot.layers_readback.ensure(&ctx, layer_bytes * layers as u64)?.buffer)
        } else {
            None
        };
        let plane_buffer = slot.planes.upload_parts(&ctx, meshes.iter().map(|m| m.planes.as_slice()))?;
        // Face tallies share the visible bits' numbering: 32 slots per word.
        let tally_bytes = if strategy == ReductionStrategy::FaceRuns {
            visible_words.max(1) as u64 * 32 * std::mem::size_of::<FaceTally>() as u64
        } else {
            16
        };
        let tallies_fresh = slot.tallies.needs_growth(tally_bytes);
        let tally_buffer = slot.tallies.ensure(&ctx, tally_bytes)?.buffer;
        let thumbnail_buffer = slot.thumbnail_pixels.ensure(&ctx, thumbnail_bytes.max(16))?.buffer;
        let (weights_buffer, target) = match (&slot.weights, &slot.target) {
            (Some((_, w)), Some(t)) => (w.buffer, t),
            _ => return Err(GpuError::NoMemoryType),
        };

        self.bindings.update(
            slot.set,
            &[
                (BINDING_JOBS, job_buffer),
                (BINDING_FACES, face_buffer),
                (BINDING_COUNTERS, counter_buffer),
                (BINDING_VISIBLE_BITS, bits_buffer),
                (BINDING_PIXEL_WEIGHTS, weights_buffer),
                (BINDING_VECTORS, vector_buffer),
                (BINDING_FACE_PLANES, plane_buffer),
                (BINDING_THUMBNAILS, thumbnail_buffer),
                (BINDING_FACE_TALLIES, tally_buffer),
            ],
            target.ids.view,
        );
        Ok(UploadedBatch {
            vertex_buffer,
            index_buffer,
            draw_buffer,
            counter_buffer,
            counter_bytes,
            bits_buffer,
            bits_bytes,
            tally_buffer,
            tallies_fresh,
            vector_bytes,
            layer_bytes,
            readback_buffer,
            records,
            // Only the CPU reference needs the face table on the host.
            faces: if layer_copy { meshes.iter().flat_map(|m| m.faces.iter().copied()).collect() } else { Vec::new() },
        })
    }

    /// Records the layered visibility pass of an uploaded batch: clear, one indirect
    /// multi-draw over all jobs (instance index = job = layer), depth-tested.
    fn record_visibility(&self, slot: usize, cmd: vk::CommandBuffer, up: &UploadedBatch, layers: u32, resolution: u32) {
        let set = self.slots[slot].set;
        let Some(target) = self.slots[slot].target.as_ref() else { return };
        let d = &self.ctx.device;
        let layer_range = |img: &LayeredImage| vk::ImageSubresourceRange { layer_count: layers, ..img.range() };
        // SAFETY: `cmd` is recording; the target and every buffer in `up` are owned by `self`
        // and outlive the submission; the barrier orders earlier reads of the target before
        // the clear.
        unsafe {
            let to_attachment = [
                vk::ImageMemoryBarrier2::default()
                    .src_stage_mask(vk::PipelineStageFlags2::COMPUTE_SHADER | vk::PipelineStageFlags2::COPY)
                    .src_access_mask(vk::AccessFlags2::SHADER_STORAGE_READ | vk::AccessFlags2::TRANSFER_READ)
                    .dst_stage_mask(vk::PipelineStageFlags2::COLOR_ATTACHMENT_OUTPUT)
                    .dst_access_mask(vk::AccessFlags2::COLOR_ATTACHMENT_WRITE)
                    .old_layout(vk::ImageLayout::UNDEFINED)
                    .new_layout(vk::ImageLayout::COLOR_ATTACHMENT_OPTIMAL)
                    .image(target.ids.image)
                    .subresource_range(layer_range(&target.ids)),
                vk::ImageMemoryBarrier2::default()
                    .src_stage_mask(vk::PipelineStageFlags2::LATE_FRAGMENT_TESTS)
                    .src_access_mask(vk::AccessFlags2::DEPTH_STENCIL_ATTACHMENT_WRITE)
                    .dst_stage_mask(
                        vk::PipelineStageFlags2::EARLY_FRAGMENT_TESTS | vk::PipelineStageFlags2::LATE_FRAGMENT_TESTS,
                    )
                    .dst_access_mask(
                        vk::AccessFlags2::DEPTH_STENCIL_ATTACHMENT_WRITE
                            | vk::AccessFlags2::DEPTH_STENCIL_ATTACHMENT_READ,
                    )
                    .old_layout(vk::ImageLayout::UNDEFINED)
                    .new_layout(vk::ImageLayout::DEPTH_ATTACHMENT_OPTIMAL)
                    .image(target.depth.image)
                    .subresource_range(layer_range(&target.depth)),
            ];
            d.cmd_pipeline_barrier2(cmd, &vk::DependencyInfo::default().image_memory_barriers(&to_attachment));

            let color = [vk::RenderingAttachmentInfo::default()
                .image_view(target.ids.view)
                .image_layout(vk::ImageLayout::COLOR_ATTACHMENT_OPTIMAL)
                .load_op(vk::AttachmentLoadOp::CLEAR)
                .store_op(vk::AttachmentStoreOp::STORE)
                .clear_value(vk::ClearValue { color: vk::ClearColorValue { uint32: [0; 4] } })];
            let depth = vk::RenderingAttachmentInfo::default()
                .image_view(target.depth.view)
                .image_layout(vk::ImageLayout::DEPTH_ATTACHMENT_OPTIMAL)
                .load_op(vk::AttachmentLoadOp::CLEAR)
                .store_op(vk::AttachmentStoreOp::DONT_CARE)
                .clear_value(vk::ClearValue { depth_stencil: vk::ClearDepthStencilValue { depth: 1.0, stencil: 0 } });
            let extent = vk::Extent2D { width: resolution, height: resolution };
            let rendering = vk::RenderingInfo::default()
                .render_area(vk::Rect2D { offset: vk::Offset2D::default(), extent })
                .layer_count(layers)
                .color_attachments(&color)
                .depth_attachment(&depth);
            d.cmd_begin_rendering(cmd, &rendering);
            d.cmd_bind_pipeline(cmd, vk::PipelineBindPoint::GRAPHICS, self.visibility.pipeline);
            d.cmd_set_viewport(
                cmd,
                0,
                &[vk::Viewport {
                    x: 0.0,
                    y: 0.0,
                    width: resolution as f32,
                    height: resolution as f32,
                    min_depth: 0.0,
                    max_depth: 1.0,
                }],
            );
            d.cmd_set_scissor(cmd, 0, &[vk::Rect2D { offset: vk::Offset2D::default(), extent }]);
            d.cmd_bind_descriptor_sets(
                cmd,
                vk::PipelineBindPoint::GRAPHICS,
                self.bindings.pipeline_layout,
                0,
                &[set],
                &[],
            );
            d.cmd_bind_vertex_buffers(cmd, 0, &[up.vertex_buffer], &[0]);
            d.cmd_bind_index_buffer(cmd, up.index_buffer, 0, vk::IndexType::UINT32);
            d.cmd_draw_indexed_indirect(cmd, up.draw_buffer, 0, layers, std::mem::size_of::<DrawCommand>() as u32);
            d.cmd_end_rendering(cmd);
        }
    }

    /// Renders shaded, anti-aliased, outlined `size`×`size` thumbnails of `jobs` (SPEC §5),
    /// batched in layers; only these images are read back.
    pub fn render_thumbnails(
        &mut self,
        meshes: &[&PreparedMesh],
        jobs: &[Job],
        size: u32,
    ) -> Result<Vec<RgbaImage>, GpuError> {
        let resolution = size * THUMBNAIL_SUPERSAMPLE;
        if size == 0 || resolution > self.ctx.info.max_image_side {
            return Err(GpuError::BadResolution {
                resolution: size,
                max: self.ctx.info.max_image_side / THUMBNAIL_SUPERSAMPLE,
            });
        }
        let pixel_bytes = size as u64 * size as u64 * 4;
        let capacity = (self.config.memory_budget / (Self::layer_bytes(resolution, Readback::Vectors) + pixel_bytes))
            .clamp(1, self.batch_capacity(resolution, Readback::Vectors) as u64) as usize;
        // Thumbnails are rendered one batch at a time in a free slot.
        let slot = self.free_slot()?;
        let mut images = Vec::with_capacity(jobs.len());
        for chunk in jobs.chunks(capacity) {
            let (batch_meshes, batch_jobs) = compact_meshes(meshes, chunk);
            let layers = batch_jobs.len() as u32;
            let up = self.upload_batch(
                slot,
                &batch_meshes,
                &batch_jobs,
                resolution,
                capacity,
                false,
                pixel_bytes * layers as u64,
            )?;
            let s = &self.slots[slot];
            let target = s.target.as_ref().ok_or(GpuError::NoMemoryType)?;
            let push = ThumbnailPush {
                size,
                supersample: THUMBNAIL_SUPERSAMPLE,
                job_count: layers,
                focal_px: focal_px(resolution),
            };
            let cmd = s.submission.begin()?;
            self.record_visibility(slot, cmd, &up, layers, resolution);
            let d = &self.ctx.device;
            let range = vk::ImageSubresourceRange { layer_count: layers, ..target.ids.range() };
            // SAFETY: `cmd` is recording; every handle is owned by `self` and outlives the
            // submission, which is waited for before the pixels are read.
            unsafe {
                d.cmd_pipeline_barrier2(
                    cmd,
                    &vk::DependencyInfo::default().image_memory_barriers(&[ids_for_compute(target.ids.image, range)]),
                );
                self.bind_compute(cmd, s.set, bytemuck::bytes_of(&push));
                d.cmd_bind_pipeline(cmd, vk::PipelineBindPoint::COMPUTE, self.thumbnail.pipeline);
                d.cmd_dispatch(cmd, size.div_ceil(8), size.div_ceil(8), layers);
                let to_host = [memory_barrier(
                    vk::PipelineStageFlags2::COMPUTE_SHADER,
                    vk::AccessFlags2::SHADER_STORAGE_WRITE,
                    vk::PipelineStageFlags2::HOST,
                    vk::AccessFlags2::HOST_READ,
                )];
                d.cmd_pipeline_barrier2(cmd, &vk::DependencyInfo::default().memory_barriers(&to_host));
            }
            s.submission.submit()?;
            s.submission.wait()?;
            let pixels: Vec<u8> = s
                .thumbnail_pixels
                .buffer
                .as_ref()
                .map(|b| b.read::<u8>((pixel_bytes * layers as u64) as usize))
                .unwrap_or_default();
            for layer in pixels.chunks(pixel_bytes as usize) {
                images.push(RgbaImage::from_raw(size, size, layer.to_vec()).ok_or(GpuError::NoMemoryType)?);
            }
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
    /// two batches are in flight; collect them in any order.
    pub fn submit_batch(
        &mut self,
        meshes: &[&PreparedMesh],
        jobs: &[Job],
        resolution: u32,
        variant: Variant,
        readback: Readback,
    ) -> Result<BatchTicket, GpuError> {
        let slot = self.free_slot()?;
        if jobs.is_empty() {
            return Err(GpuError::EmptyBatch);
        }
        if resolution == 0 || resolution > self.ctx.info.max_image_side {
            return Err(GpuError::BadResolution { resolution, max: self.ctx.info.max_image_side });
        }
        let capacity = self.batch_capacity(resolution, readback);
        if jobs.len() > capacity {
            return Err(GpuError::BatchTooLarge { jobs: jobs.len(), capacity });
        }
        let ctx = self.ctx.clone();
        let layers = jobs.len() as u32;
        let upload_start = std::time::Instant::now();
        let up = self.upload_batch(slot, meshes, jobs, resolution, capacity, readback.copies_layers(), 0)?;
        let upload_ms = upload_start.elapsed().as_secs_f64() * 1e3;
        let reduce_on_gpu = readback.reduces_on_gpu();
        let (counter_buffer, counter_bytes, bits_buffer, bits_bytes) =
            (up.counter_buffer, up.counter_bytes, up.bits_buffer, up.bits_bytes);
        let readback_buffer = up.readback_buffer;
        let s = &self.slots[slot];
        let target = s.target.as_ref().ok_or(GpuError::NoMemoryType)?;
        let push =
            ReducePush { resolution, job_count: layers, variant: variant.code(), focal_px: focal_px(resolution) };
        let cmd = s.submission.begin()?;
        let d = &ctx.device;
        let qp = s.timestamps.pool;
        let layer_range = |img: &LayeredImage| vk::ImageSubresourceRange { layer_count: layers, ..img.range() };
        // SAFETY: `cmd` is recording; every handle used is owned by `self` and stays alive until
        // the slot is collected (which waits for the submission); barriers order every write before
        // its reads.
        unsafe {
            d.cmd_reset_query_pool(cmd, qp, 0, TIMESTAMPS);
            d.cmd_write_timestamp2(cmd, vk::PipelineStageFlags2::ALL_COMMANDS, qp, 0);
            d.cmd_fill_buffer(cmd, counter_buffer, 0, counter_bytes, 0);
            d.cmd_fill_buffer(cmd, bits_buffer, 0, bits_bytes, 0);
            if up.tallies_fresh {
                // Freshly allocated: zero once; afterwards reduce_faces leaves them zeroed.
                d.cmd_fill_buffer(cmd, up.tally_buffer, 0, vk::WHOLE_SIZE, 0);
            }

            self.record_visibility(slot, cmd, &up, layers, resolution);
            d.cmd_write_timestamp2(cmd, vk::PipelineStageFlags2::COLOR_ATTACHMENT_OUTPUT, qp, 1);

            let to_compute = [ids_for_compute(target.ids.image, layer_range(&target.ids))];
            let fills = [memory_barrier(
                vk::PipelineStageFlags2::CLEAR,
                vk::AccessFlags2::TRANSFER_WRITE,
                vk::PipelineStageFlags2::COMPUTE_SHADER,
                vk::AccessFlags2::SHADER_STORAGE_READ | vk::AccessFlags2::SHADER_STORAGE_WRITE,
            )];
            d.cmd_pipeline_barrier2(
                cmd,
                &vk::DependencyInfo::default().image_memory_barriers(&to_compute).memory_barriers(&fills),
            );

            let compute_to_compute = [memory_barrier(
                vk::PipelineStageFlags2::COMPUTE_SHADER,
                vk::AccessFlags2::SHADER_STORAGE_WRITE,
                vk::PipelineStageFlags2::COMPUTE_SHADER,
                vk::AccessFlags2::SHADER_STORAGE_READ | vk::AccessFlags2::SHADER_STORAGE_WRITE,
            )];
            if reduce_on_gpu {
                self.bind_compute(cmd, s.set, bytemuck::bytes_of(&push));
                d.cmd_bind_pipeline(cmd, vk::PipelineBindPoint::COMPUTE, self.reduce_pixels.pipeline);
                let strips = resolution.div_ceil(64);
                d.cmd_dispatch(cmd, strips, strips, layers);
                d.cmd_pipeline_barrier2(cmd, &vk::DependencyInfo::default().memory_barriers(&compute_to_compute));
                d.cmd_bind_pipeline(cmd, vk::PipelineBindPoint::COMPUTE, self.reduce_faces.pipeline);
                d.cmd_dispatch(cmd, layers, 1, 1);
            }
            d.cmd_write_timestamp2(cmd, vk::PipelineStageFlags2::COMPUTE_SHADER, qp, 2);
            if reduce_on_gpu {
                d.cmd_pipeline_barrier2(cmd, &vk::DependencyInfo::default().memory_barriers(&compute_to_compute));
                d.cmd_bind_pipeline(cmd, vk::PipelineBindPoint::COMPUTE, self.finalize.pipeline);
                d.cmd_dispatch(cmd, layers.div_ceil(64), 1, 1);
            }
            d.cmd_write_timestamp2(cmd, vk::PipelineStageFlags2::COMPUTE_SHADER, qp, 3);

            if let Some(dst) = readback_buffer {
                let to_copy = [vk::ImageMemoryBarrier2::default()
                    .src_stage_mask(vk::PipelineStageFlags2::COMPUTE_SHADER)
                    .src_access_mask(vk::AccessFlags2::SHADER_STORAGE_READ)
                    .dst_stage_mask(vk::PipelineStageFlags2::COPY)
                    .dst_access_mask(vk::AccessFlags2::TRANSFER_READ)
                    .old_layout(vk::ImageLayout::GENERAL)
                    .new_layout(vk::ImageLayout::TRANSFER_SRC_OPTIMAL)
                    .image(target.ids.image)
                    .subresource_range(layer_range(&target.ids))];
                d.cmd_pipeline_barrier2(cmd, &vk::DependencyInfo::default().image_memory_barriers(&to_copy));
                let region = [vk::BufferImageCopy::default()
                    .image_subresource(
                        vk::ImageSubresourceLayers::default()
                            .aspect_mask(vk::ImageAspectFlags::COLOR)
                            .mip_level(0)
                            .base_array_layer(0)
                            .layer_count(layers),
                    )
                    .image_extent(vk::Extent3D { width: resolution, height: resolution, depth: 1 })];
                d.cmd_copy_image_to_buffer(cmd, target.ids.image, vk::ImageLayout::TRANSFER_SRC_OPTIMAL, dst, &region);
            }
            d.cmd_write_timestamp2(cmd, vk::PipelineStageFlags2::ALL_COMMANDS, qp, 4);
            let to_host = [memory_barrier(
                vk::PipelineStageFlags2::COMPUTE_SHADER | vk::PipelineStageFlags2::COPY,
                vk::AccessFlags2::SHADER_STORAGE_WRITE | vk::AccessFlags2::TRANSFER_WRITE,
                vk::PipelineStageFlags2::HOST,
                vk::AccessFlags2::HOST_READ,
            )];
            d.cmd_pipeline_barrier2(cmd, &vk::DependencyInfo::default().memory_barriers(&to_host));
        }
        s.submission.submit()?;
        self.slots[slot].pending = Some(PendingBatch { up, jobs: jobs.len(), resolution, readback, upload_ms });
        Ok(BatchTicket(slot))
    }

    /// Waits for a submitted batch and reads back what its [`Readback`] asked for.
    pub fn collect_batch(&mut self, ticket: BatchTicket) -> Result<BatchOutput, GpuError> {
        let s = &mut self.slots[ticket.0];
        let PendingBatch { up, jobs, resolution, readback, upload_ms } =
            s.pending.take().ok_or(GpuError::NoBatchInFlight)?;
        s.submission.wait()?;
        let ms = s.timestamps.intervals_ms()?;
        let timings =
            PassTimings { upload_ms, raster_ms: ms[0], reduce_ms: ms[1], finalize_ms: ms[2], readback_ms: ms[3] };
        let mut out = BatchOutput { timings, ..Default::default() };
        if readback.reduces_on_gpu() {
            out.vectors = s.vectors.buffer.as_ref().map(|b| b.read::<AttributeVector>(jobs)).unwrap_or_default();
            out.bytes_read_back += up.vector_bytes;
        }
        if readback == Readback::Everything {
            out.counters = s.counters.buffer.as_ref().map(|b| b.read(jobs)).unwrap_or_default();
            out.bytes_read_back += up.counter_bytes;
        }
        if readback.copies_layers() {
            let pixels = (resolution * resolution) as usize;
            let all: Vec<u32> = s.layers_readback.buffer.as_ref().map(|b| b.read(pixels * jobs)).unwrap_or_default();
            out.visibility = all.chunks(pixels).map(<[u32]>::to_vec).collect();
            out.bytes_read_back += up.layer_bytes * jobs as u64;
            out.jobs = up.records;
            out.faces = up.faces;
        }
        Ok(out)
    }
}

/// The visibility ids, written by the raster pass, made readable by compute shaders.
fn ids_for_compute(image: vk::Image, range: vk::ImageSubresourceRange) -> vk::ImageMemoryBarrier2<'static> {
    vk::ImageMemoryBarrier2::default()
        .src_stage_mask(vk::PipelineStageFlags2::COLOR_ATTACHMENT_OUTPUT)
        .src_access_mask(vk::AccessFlags2::COLOR_ATTACHMENT_WRITE)
        .dst_stage_mask(vk::PipelineStageFlags2::COMPUTE_SHADER)
        .dst_access_mask(vk::AccessFlags2::SHADER_STORAGE_READ)
        .old_layout(vk::ImageLayout::COLOR_ATTACHMENT_OPTIMAL)
        .new_layout(vk::ImageLayout::GENERAL)
        .image(image)
        .subresource_range(range)
}

fn memory_barrier(
    src_stage: vk::PipelineStageFlags2,
    src_access: vk::AccessFlags2,
    dst_stage: vk::PipelineStageFlags2,
    dst_access: vk::AccessFlags2,
) -> vk::MemoryBarrier2<'static> {
    vk::MemoryBarrier2::default()
        .src_stage_mask(src_stage)
        .src_access_mask(src_access)
        .dst_stage_mask(dst_stage)
        .dst_access_mask(dst_access)
}

/// The job record the shaders read for `camera` looking at `mesh`.
pub fn job_record(camera: &Camera, face_offset: u32, mesh: &PreparedMesh, visible_base: u32) -> JobRecord {
    let v = camera.view;
    let row = |r: usize| [v.col(0)[r], v.col(1)[r], v.col(2)[r], v.col(3)[r]];
    JobRecord {
        view_proj: camera.view_proj().to_cols_array_2d(),
        view_rows: [row(0), row(1), row(2)],
        face_offset,
        face_count: mesh.faces.len() as u32,
        visible_base,
        terminal_count: mesh.terminal_count,
    }
}

/// The meshes a chunk of jobs uses, and the jobs renumbered to index into that subset.
fn compact_meshes<'a>(meshes: &[&'a PreparedMesh], jobs: &[Job]) -> (Vec<&'a PreparedMesh>, Vec<Job>) {
    let mut remap = vec![usize::MAX; meshes.len()];
    let mut used = Vec::new();
    let jobs = jobs
        .iter()
        .map(|j| {
            if let Some(slot) = remap.get_mut(j.mesh) {
                if *slot == usize::MAX {
                    *slot = used.len();
                    used.push(meshes[j.mesh]);
                }
                Job { mesh: *slot, ..*j }
            } else {
                // Out of range: left for run_batch to report as a bad job.
                Job { mesh: usize::MAX, ..*j }
            }
        })
        .collect();
    (used, jobs)
}
