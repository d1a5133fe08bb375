//! Batches and their slots: what one batch costs in memory, how a list of jobs is split into
//! batches that fit, and the per-batch resources (target, buffers, descriptor set, command
//! buffer) a slot keeps and reuses.

use std::collections::VecDeque;
use std::ops::Range;
use std::sync::Arc;

use ash::vk;

use super::descriptors::{DescriptorBuffers, BASIS_BYTES_PER_PIXEL};
use super::memory::MemoryUse;
use super::pipelines::{TimestampPool, DEPTH_FORMAT, STORAGE_BUFFERS, VISIBILITY_FORMAT, VISIBILITY_USAGE};
use super::prepare::{job_record, Job, PreparedMesh};
use super::resources::{GrowableBuffer, ImageAlias, LayeredImage, TexelView};
use super::sync::Submission;
use super::Readback;
use super::{GpuContext, GpuError};
use crate::analysis::abi::{
    face_tally_bytes, id_row_pixels, DescriptorCounters, DrawCommand, FaceRecord, FaceTally, JobRecord, LayerCounters,
    ThumbnailPush, ATTRIBUTE_COUNT, BINDING_FACE_TEXELS, BINDING_ID_QUADS, BINDING_PLANE_TEXELS, BINDING_TALLY_TEXELS,
    BINDING_WEIGHT_QUADS,
};
use crate::analysis::attributes::pixel_weights;

/// Timestamps written per batch: start, after raster, after reduce, after finalize, after the
/// descriptor pass, after the shaded images, after readback.
pub const TIMESTAMPS: u32 = 7;

/// Bytes of one layer's attribute vector on the device.
const VECTOR_BYTES: u64 = (ATTRIBUTE_COUNT * std::mem::size_of::<f32>()) as u64;

/// The memory one batch may take and the device limits it must respect.
#[derive(Clone, Copy, Debug)]
pub struct BatchLimits {
    /// Bytes of one slot's share of the memory budget (a soft limit: a single job may exceed it).
    pub slot_budget: u64,
    /// Largest range of one storage-buffer binding.
    pub max_binding: u64,
    /// Most layers of one target (framebuffer layers, image layers, dispatch depth, draws).
    pub max_layers: u32,
    /// Whether jobs need per-face tallies (the face-runs strategies).
    pub face_tallies: bool,
    /// Whether the reduction reads the ids from a buffer: a linear copy (R² · 4 bytes more a
    /// layer) unless they are read in place.
    pub ids_copy: bool,
    /// Whether targets are linear images whose ids the reduction reads in place (no copy, and
    /// none budgeted); a target whose layout does not allow it falls back to the copy.
    pub ids_in_place: bool,
    /// Whether the reduction reads through texel-buffer views (layer-texels): the face tallies
    /// are then zero-filled before every batch's pixel pass.
    pub texel_reads: bool,
    /// Batches in flight at once, which share the budget and the engine's one basis table.
    pub slots: u64,
    /// Descriptor floats per layer, 0 where the engine runs no descriptor pass.
    pub descriptor_floats: u64,
    /// Whether the descriptor pass reads the Zernike basis table (R² · 112 bytes, one per engine).
    pub zernike_basis: bool,
    /// Whether host uploads go through a staging twin: the basis table is then held twice.
    pub staged_uploads: bool,
}

impl BatchLimits {
    /// Bytes one layer costs at `resolution` apart from its mesh: ids and depth, the linear id
    /// copy of the buffer strategies, the layer readback copy, counters (and their readback
    /// copy), vector (and its staging twin), its shaded image of `image`² if any (and the
    /// image's readback twin), job record and draw command.
    pub fn layer_bytes(&self, resolution: u32, readback: Readback, image: Option<u32>) -> u64 {
        let pixels = resolution as u64 * resolution as u64;
        let ids_copy = if self.ids_in_place { 0 } else { self.ids_bytes(resolution, readback) };
        let copy = if readback.copies_layers() { pixels * 4 } else { 0 } + ids_copy;
        let counters = std::mem::size_of::<LayerCounters>() as u64 * 2;
        pixels * 8
            + copy
            + counters
            + self.descriptor_layer_bytes(readback)
            + 2 * image_bytes(image)
            + 2 * VECTOR_BYTES
            + std::mem::size_of::<JobRecord>() as u64
            + std::mem::size_of::<DrawCommand>() as u64
    }

    /// Bytes the descriptor pass adds to a layer: its counters and their readback copy, its
    /// floats and their staging twin (none unless the batch reduces and the pass runs).
    pub fn descriptor_layer_bytes(&self, readback: Readback) -> u64 {
        if self.descriptor_floats == 0 || !readback.reduces_on_gpu() {
            return 0;
        }
        2 * std::mem::size_of::<DescriptorCounters>() as u64 + 2 * 4 * self.descriptor_floats
    }

    /// Bytes of the engine's Zernike basis table at `resolution`, its staging twin included
    /// (none unless the batch reduces and the descriptors include Zernike moments). One table
    /// serves both slots.
    pub fn basis_bytes(&self, resolution: u32, readback: Readback) -> u64 {
        if !self.zernike_basis || !readback.reduces_on_gpu() {
            return 0;
        }
        let table = (resolution as u64).pow(2) * BASIS_BYTES_PER_PIXEL;
        if self.staged_uploads {
            2 * table
        } else {
            table
        }
    }

    /// One slot's share of the budget at `resolution`: what the basis table leaves, split
    /// between the slots.
    pub fn slot_budget_at(&self, resolution: u32, readback: Readback) -> u64 {
        let basis_share = self.basis_bytes(resolution, readback).div_ceil(self.slots.max(1));
        self.slot_budget.saturating_sub(basis_share)
    }

    /// Whether the descriptor pass can run at `resolution`: its basis table fits one storage
    /// binding, and the budget left beside it holds at least one layer a slot. Checked before
    /// any batch is planned, so `--res 4096` with Zernike moments is refused up front.
    pub fn check_descriptors(&self, resolution: u32, readback: Readback) -> Result<(), GpuError> {
        if !self.zernike_basis || !readback.reduces_on_gpu() {
            return Ok(());
        }
        let table = (resolution as u64).pow(2) * BASIS_BYTES_PER_PIXEL;
        if table > self.max_binding {
            let max = ((self.max_binding / BASIS_BYTES_PER_PIXEL) as f64).sqrt() as u32;
            return Err(GpuError::ZernikeBasisTooLarge { resolution, needed: table, limit: self.max_binding, max });
        }
        let budget = self.slot_budget * self.slots.max(1);
        if self.slot_budget_at(resolution, readback) < self.layer_bytes(resolution, readback, None) {
            return Err(GpuError::ZernikeBasisExceedsBudget {
                resolution,
                needed: self.basis_bytes(resolution, readback),
                budget,
            });
        }
        Ok(())
    }

    /// Bytes of the linear id copy one layer needs (none unless a buffer strategy reduces):
    /// rows padded to whole four-pixel texels.
    pub fn ids_bytes(&self, resolution: u32, readback: Readback) -> u64 {
        if self.ids_copy && readback.reduces_on_gpu() {
            id_row_pixels(resolution) as u64 * resolution as u64 * 4
        } else {
            0
        }
    }

    /// Bytes of per-face state one job of `mesh` needs: tallies for the face runs (whose face
    /// pass finds the visible faces from them), visible bits for the other strategies.
    pub fn face_state_bytes(&self, mesh: &PreparedMesh) -> u64 {
        let words = mesh.visible_words() as u64;
        if self.face_tallies {
            words * 32 * std::mem::size_of::<FaceTally>() as u64
        } else {
            words * 4
        }
    }

    /// The most jobs one batch at `resolution` (shading images of `image`², if any) holds
    /// whatever their meshes: the budget over the layer cost, and the device's layer limit.
    pub fn capacity(&self, resolution: u32, readback: Readback, image: Option<u32>) -> usize {
        let layer = self.layer_bytes(resolution, readback, image);
        let by_memory = (self.slot_budget_at(resolution, readback) / layer).max(1);
        // The linear ids of a batch are one binding, and so are its images.
        let by_binding = |per_layer: u64| match per_layer {
            0 => u64::MAX,
            per_layer => (self.max_binding / per_layer).max(1),
        };
        let by_bindings = by_binding(self.ids_bytes(resolution, readback)).min(by_binding(image_bytes(image)));
        by_memory.min(by_bindings).min(self.max_layers as u64) as usize
    }

    /// Splits `jobs` into consecutive ranges that each fit one batch: the job count, the memory
    /// budget (meshes counted once per batch) and every storage binding's range. A job that
    /// alone breaks a hard device limit is an error naming it.
    pub fn plan(
        &self,
        meshes: &[&PreparedMesh],
        jobs: &[Job],
        resolution: u32,
        readback: Readback,
        image: Option<u32>,
    ) -> Result<Vec<Range<usize>>, GpuError> {
        self.check_descriptors(resolution, readback)?;
        let budget = self.slot_budget_at(resolution, readback);
        let capacity = self.capacity(resolution, readback, image);
        let layer = self.layer_bytes(resolution, readback, image);
        let mut ranges = Vec::new();
        let mut start = 0;
        let mut cost = BatchCost::default();
        let mut seen = vec![false; meshes.len()];
        for (i, job) in jobs.iter().enumerate() {
            let mesh = meshes.get(job.mesh).ok_or(GpuError::BadJob { job: i, mesh: job.mesh })?;
            let mut next = cost;
            next.add_job(self, mesh, !seen[job.mesh], layer);
            if !self.fits(&next, capacity, budget) && i > start {
                ranges.push(start..i);
                start = i;
                seen.iter_mut().for_each(|s| *s = false);
                next = BatchCost::default();
                next.add_job(self, mesh, true, layer);
            }
            if !next.fits_bindings(self.max_binding) {
                return Err(GpuError::ModelTooLarge {
                    faces: mesh.faces.len(),
                    needed: next.largest_binding(),
                    limit: self.max_binding,
                });
            }
            seen[job.mesh] = true;
            cost = next;
        }
        if start < jobs.len() {
            ranges.push(start..jobs.len());
        }
        Ok(ranges)
    }

    /// Whether a batch of `cost` fits one batch of at most `capacity` jobs: the slot's `budget`
    /// and every storage binding's range.
    fn fits(&self, cost: &BatchCost, capacity: usize, budget: u64) -> bool {
        cost.jobs <= capacity as u64 && cost.bytes <= budget && cost.fits_bindings(self.max_binding)
    }
}

/// Bytes of one layer's shaded image of `image`² (RGBA8), none without one.
pub fn image_bytes(image: Option<u32>) -> u64 {
    image.map_or(0, |side| side as u64 * side as u64 * 4)
}

/// Assembles the batches of an analysis (one job a mesh) from meshes as they are derived, so
/// that neither what waits on the host nor what a batch uploads grows with the models: a batch
/// closes when its next mesh would cross the host byte budget (the vertex, index, face and
/// plane bytes of the meshes it holds) or would not fit the GPU side ([`BatchLimits::plan`]
/// then gives the batch one range), or at `max_jobs`. A mesh that alone crosses a budget gets a
/// batch of its own.
///
/// A mesh's size is known only once it is derived, so the samples are derived in rounds of as
/// many as the room left holds meshes as large as the largest so far (one, before any): meshes
/// of like size never cross the budget, and the meshes of a round that grew past it wait for
/// the next batch.
pub struct MeshBatcher {
    limits: BatchLimits,
    layer_bytes: u64,
    /// The slot's share of the GPU budget at the batcher's resolution (`slot_budget_at`).
    gpu_budget: u64,
    max_jobs: usize,
    host_budget: u64,
    /// Samples still to derive, in order.
    samples: VecDeque<usize>,
    /// Meshes derived for a batch they did not fit, in sample order: the next batch's first.
    waiting: VecDeque<PreparedMesh>,
    /// Host bytes and GPU cost as a lone job of the largest mesh derived so far.
    largest_host: u64,
    largest_job: u64,
    peak_held: u64,
}

impl MeshBatcher {
    /// A batcher of `samples` for jobs at `resolution` reading back `readback` (and shading
    /// images of `image`², if any), at most `max_jobs` a batch and `host_budget` bytes of meshes
    /// held.
    pub fn new(
        limits: BatchLimits,
        samples: impl IntoIterator<Item = usize>,
        resolution: u32,
        readback: Readback,
        image: Option<u32>,
        max_jobs: usize,
        host_budget: u64,
    ) -> Self {
        MeshBatcher {
            limits,
            layer_bytes: limits.layer_bytes(resolution, readback, image),
            gpu_budget: limits.slot_budget_at(resolution, readback),
            max_jobs: max_jobs.min(limits.capacity(resolution, readback, image)).max(1),
            host_budget,
            samples: samples.into_iter().collect(),
            waiting: VecDeque::new(),
            largest_host: 0,
            largest_job: 0,
            peak_held: 0,
        }
    }

    /// The next batch's meshes, in sample order (`None` once every sample was in a batch);
    /// `derive` turns sample indices into their meshes, in that order.
    pub fn next_batch<E>(
        &mut self,
        mut derive: impl FnMut(&[usize]) -> Result<Vec<PreparedMesh>, E>,
    ) -> Result<Option<Vec<PreparedMesh>>, E> {
        let mut batch = Vec::new();
        let (mut cost, mut host) = (BatchCost::default(), 0u64);
        loop {
            while let Some(mesh) = self.waiting.pop_front() {
                let mut next = cost;
                next.add_job(&self.limits, &mesh, true, self.layer_bytes);
                let bytes = mesh.gpu_bytes();
                let fits = self.limits.fits(&next, self.max_jobs, self.gpu_budget) && host + bytes <= self.host_budget;
                if !fits && !batch.is_empty() {
                    self.waiting.push_front(mesh);
                    return Ok(Some(batch));
                }
                (cost, host) = (next, host + bytes);
                batch.push(mesh);
            }
            let round = self.round(&cost, host, batch.len());
            if round == 0 {
                return Ok((!batch.is_empty()).then_some(batch));
            }
            let samples: Vec<usize> = self.samples.drain(..round).collect();
            for mesh in derive(&samples)? {
                let mut alone = BatchCost::default();
                alone.add_job(&self.limits, &mesh, true, self.layer_bytes);
                self.largest_host = self.largest_host.max(mesh.gpu_bytes());
                self.largest_job = self.largest_job.max(alone.bytes);
                self.waiting.push_back(mesh);
            }
            let waiting: u64 = self.waiting.iter().map(PreparedMesh::gpu_bytes).sum();
            self.peak_held = self.peak_held.max(host + waiting);
        }
    }

    /// How many samples to derive next for a batch of `jobs` jobs, `cost` and `host` bytes:
    /// as many as fit if each is as large as the largest so far (at least one for an empty
    /// batch, and one while none is known).
    fn round(&self, cost: &BatchCost, host: u64, jobs: usize) -> usize {
        let left = self.samples.len().min(self.max_jobs.saturating_sub(jobs));
        if self.largest_job == 0 {
            return left.min(1);
        }
        let room = |budget: u64, used: u64, each: u64| match each {
            0 => usize::MAX,
            each => usize::try_from(budget.saturating_sub(used) / each).unwrap_or(usize::MAX),
        };
        let fit =
            room(self.host_budget, host, self.largest_host).min(room(self.gpu_budget, cost.bytes, self.largest_job));
        let least = if jobs == 0 { 1 } else { 0 };
        fit.max(least).min(left)
    }

    /// The most mesh bytes held on the host at once so far: a batch being assembled and the
    /// meshes derived for it that wait for the next.
    pub fn peak_held_bytes(&self) -> u64 {
        self.peak_held
    }
}

/// Running totals of one batch being planned.
#[derive(Clone, Copy, Debug, Default)]
struct BatchCost {
    bytes: u64,
    faces: u64,
    visible_words: u64,
    jobs: u64,
}

impl BatchCost {
    fn add_job(&mut self, limits: &BatchLimits, mesh: &PreparedMesh, new_mesh: bool, layer_bytes: u64) {
        self.jobs += 1;
        self.bytes += layer_bytes + limits.face_state_bytes(mesh);
        self.visible_words += mesh.visible_words() as u64;
        if new_mesh {
            self.bytes += mesh.gpu_bytes();
            self.faces += mesh.faces.len() as u64;
        }
    }

    /// The largest storage binding this batch needs: faces, tallies, counters or job records.
    fn largest_binding(&self) -> u64 {
        [
            self.faces * std::mem::size_of::<FaceRecord>() as u64,
            self.visible_words * 32 * std::mem::size_of::<FaceTally>() as u64,
            self.jobs * std::mem::size_of::<LayerCounters>() as u64,
        ]
        .into_iter()
        .max()
        .unwrap_or(0)
    }

    fn fits_bindings(&self, max_binding: u64) -> bool {
        self.largest_binding() <= max_binding
    }
}

/// The layered visibility target: ids and depth, one layer per job.
pub struct VisibilityTarget {
    /// The ids as the reduction reads them in place (layer-texels on a CPU device), a buffer
    /// over `ids`' memory: declared first, so it goes before that memory is freed.
    pub ids_in_place: Option<IdsInPlace>,
    pub ids: LayeredImage,
    pub depth: LayeredImage,
}

/// A linear id image's memory as layers of rows of 16-byte texels (four ids each), which the
/// pixel pass of layer-texels reads through a texel view, and the descriptor pass as a storage
/// buffer, instead of a copy.
pub struct IdsInPlace {
    pub buffer: ImageAlias,
    /// Texels from one row to the next: the image's row pitch over 16 bytes.
    pub row_texels: u32,
    /// Texels from one layer to the next: its array pitch over 16 bytes (lavapipe pads the
    /// rows of a layer to a multiple of four).
    pub layer_texels: u32,
    /// Bytes of all layers.
    pub bytes: u64,
}

impl IdsInPlace {
    /// The in-place reading of linear `ids`, where its layers are evenly spaced from the start
    /// of its memory in whole texels, with rows of whole texels, and one texel view and one
    /// storage binding can cover them all (true of lavapipe); `None` otherwise, and the
    /// reduction reads a copy.
    fn new(ctx: &GpuContext, ids: &LayeredImage) -> Result<Option<Self>, GpuError> {
        let (Some(first), Some(last)) = (ids.linear_layout(0), ids.linear_layout(ids.layers - 1)) else {
            return Ok(None);
        };
        let layer_bytes = if ids.layers > 1 { first.array_pitch } else { first.row_pitch * ids.side as u64 };
        let bytes = layer_bytes * ids.layers as u64;
        let spaced = first.offset == 0
            && first.row_pitch % 16 == 0
            && layer_bytes % 16 == 0
            && first.row_pitch >= ids.side as u64 * 4
            && layer_bytes >= first.row_pitch * ids.side as u64
            && last.row_pitch == first.row_pitch
            && last.offset == layer_bytes * (ids.layers as u64 - 1)
            && bytes / 16 <= ctx.info.max_texel_buffer_elements
            && bytes <= ctx.info.max_storage_buffer_range;
        let texels = (u32::try_from(first.row_pitch / 16), u32::try_from(layer_bytes / 16));
        let (true, (Ok(row_texels), Ok(layer_texels))) = (spaced, texels) else {
            return Ok(None);
        };
        let usage = vk::BufferUsageFlags::UNIFORM_TEXEL_BUFFER | vk::BufferUsageFlags::STORAGE_BUFFER;
        Ok(ImageAlias::new(ids, bytes, usage)?.map(|buffer| IdsInPlace { buffer, row_texels, layer_texels, bytes }))
    }
}

impl VisibilityTarget {
    /// Targets of `layers` layers of `side`². With `in_place`, the ids are a linear image read
    /// in place where the device renders into one that large and its layout allows it.
    fn new(ctx: &Arc<GpuContext>, side: u32, layers: u32, in_place: bool) -> Result<Self, GpuError> {
        let depth = || {
            LayeredImage::new(
                ctx,
                DEPTH_FORMAT,
                side,
                layers,
                vk::ImageUsageFlags::DEPTH_STENCIL_ATTACHMENT,
                vk::ImageTiling::OPTIMAL,
            )
        };
        if in_place && side <= ctx.info.linear_id_side && layers <= ctx.info.linear_id_layers {
            let ids =
                LayeredImage::new(ctx, VISIBILITY_FORMAT, side, layers, VISIBILITY_USAGE, vk::ImageTiling::LINEAR)?;
            if let Some(place) = IdsInPlace::new(ctx, &ids)? {
                return Ok(VisibilityTarget { ids_in_place: Some(place), ids, depth: depth()? });
            }
        }
        let ids = LayeredImage::new(ctx, VISIBILITY_FORMAT, side, layers, VISIBILITY_USAGE, vk::ImageTiling::OPTIMAL)?;
        Ok(VisibilityTarget { ids_in_place: None, ids, depth: depth()? })
    }

    /// The layout the ids are rendered in and read from: GENERAL when they are read in place
    /// (where reads through the buffer over them are defined).
    pub fn id_layout(&self) -> vk::ImageLayout {
        if self.ids_in_place.is_some() {
            vk::ImageLayout::GENERAL
        } else {
            vk::ImageLayout::COLOR_ATTACHMENT_OPTIMAL
        }
    }
}

/// What one uploaded batch binds and copies, with the bytes each part uses.
pub struct UploadedBatch {
    pub layers: u32,
    pub resolution: u32,
    pub vertex_buffer: vk::Buffer,
    pub index_buffer: vk::Buffer,
    pub draw_buffer: vk::Buffer,
    /// Bytes written into each upload buffer, for their staging copies.
    pub upload_bytes: UploadBytes,
    pub counter_buffer: vk::Buffer,
    pub counter_bytes: u64,
    pub bits_buffer: vk::Buffer,
    pub bits_bytes: u64,
    pub tally_buffer: vk::Buffer,
    /// Bytes of the tallies to zero before the pixel pass: all of a new buffer once (the
    /// face pass of the storage-buffer strategies keeps them zero after), or this batch's
    /// tallies every batch (layer-texels' face pass only reads them); 0: none.
    pub zero_tally_bytes: u64,
    /// The linear copy of the ids the reduction reads, when the strategy reads a buffer and
    /// the target's ids are not read in place.
    pub ids_buffer: Option<vk::Buffer>,
    /// 16-byte texels from row to row and from layer to layer of the ids the buffer strategies
    /// read (copy or in place).
    pub id_row_texels: u32,
    pub id_layer_texels: u32,
    pub vector_bytes: u64,
    pub layer_bytes: u64,
    /// The images the batch shades from its layers, if any, and their bytes (all layers).
    pub images: Option<ThumbnailPush>,
    pub thumbnail_bytes: u64,
    /// (binding, buffer, bytes used) of every storage buffer the passes bind.
    pub bindings: [(u32, vk::Buffer, u64); STORAGE_BUFFERS as usize],
    /// (binding, view) of every texel buffer the passes bind (none unless the strategy reads
    /// texels); the views belong to the slot.
    pub texel_bindings: Vec<(u32, vk::BufferView)>,
    pub records: Vec<JobRecord>,
    pub faces: Vec<FaceRecord>,
}

#[derive(Clone, Copy, Debug, Default)]
pub struct UploadBytes {
    pub vertices: u64,
    pub indices: u64,
    pub draws: u64,
    pub jobs: u64,
    pub faces: u64,
    pub planes: u64,
    pub weights: u64,
    pub weight_quads: u64,
}

/// What a submitted batch needs to be read back.
pub struct PendingBatch {
    pub up: UploadedBatch,
    pub readback: Readback,
    pub upload_ms: f64,
}

/// One batch's worth of GPU resources: its command buffer, descriptor set, target, buffers and
/// timestamps, and what its submission needs read back. The submission is the first field, so
/// it is dropped (and, if still in flight, waited for) before the resources it uses.
pub struct BatchSlot {
    pub submission: Submission,
    pub set: vk::DescriptorSet,
    pub pending: Option<PendingBatch>,
    /// This batch's texel-buffer views (see `UploadedBatch::texel_bindings`), views of the
    /// target's and the buffers below: declared before them, so they are destroyed first.
    pub texel_views: Vec<TexelView>,
    pub target: Option<VisibilityTarget>,
    /// The pixel weights uploaded for (resolution, focal length bits).
    pub weights_key: Option<(u32, u32)>,
    pub weights: GrowableBuffer,
    /// The same weights with rows padded like the linear id copy, for layer-texels.
    pub weight_quads_key: Option<(u32, u32)>,
    pub weight_quads: GrowableBuffer,
    pub vertices: GrowableBuffer,
    pub indices: GrowableBuffer,
    pub draws: GrowableBuffer,
    pub jobs: GrowableBuffer,
    pub faces: GrowableBuffer,
    pub planes: GrowableBuffer,
    pub counters: GrowableBuffer,
    pub counters_readback: GrowableBuffer,
    pub visible_bits: GrowableBuffer,
    pub tallies: GrowableBuffer,
    pub ids: GrowableBuffer,
    pub vectors: GrowableBuffer,
    pub layers_readback: GrowableBuffer,
    pub thumbnail_pixels: GrowableBuffer,
    /// The shape-descriptor pass's buffers (unused when the engine computes none).
    pub descriptors: DescriptorBuffers,
    pub timestamps: TimestampPool,
}

impl BatchSlot {
    pub fn new(ctx: &Arc<GpuContext>, set: vk::DescriptorSet) -> Result<Self, GpuError> {
        use vk::BufferUsageFlags as U;
        let device_storage = U::STORAGE_BUFFER | U::TRANSFER_DST | U::TRANSFER_SRC;
        // Buffers that layer-texels also reads through texel-buffer views.
        let texels = U::UNIFORM_TEXEL_BUFFER;
        Ok(BatchSlot {
            submission: Submission::new(ctx)?,
            set,
            pending: None,
            texel_views: Vec::new(),
            target: None,
            weights_key: None,
            weights: GrowableBuffer::new(U::STORAGE_BUFFER, MemoryUse::Upload),
            weight_quads_key: None,
            weight_quads: GrowableBuffer::new(texels, MemoryUse::Upload),
            vertices: GrowableBuffer::new(U::VERTEX_BUFFER, MemoryUse::Upload),
            indices: GrowableBuffer::new(U::INDEX_BUFFER, MemoryUse::Upload),
            draws: GrowableBuffer::new(U::INDIRECT_BUFFER, MemoryUse::Upload),
            jobs: GrowableBuffer::new(U::STORAGE_BUFFER, MemoryUse::Upload),
            faces: GrowableBuffer::new(U::STORAGE_BUFFER | texels, MemoryUse::Upload),
            planes: GrowableBuffer::new(U::STORAGE_BUFFER | texels, MemoryUse::Upload),
            counters: GrowableBuffer::new(device_storage, MemoryUse::DeviceOnly),
            counters_readback: GrowableBuffer::new(U::TRANSFER_DST, MemoryUse::StagingReadback),
            visible_bits: GrowableBuffer::new(device_storage, MemoryUse::DeviceOnly),
            tallies: GrowableBuffer::new(device_storage | texels, MemoryUse::DeviceOnly),
            ids: GrowableBuffer::new(device_storage | texels, MemoryUse::DeviceOnly),
            vectors: GrowableBuffer::new(U::STORAGE_BUFFER, MemoryUse::Readback),
            layers_readback: GrowableBuffer::new(U::TRANSFER_DST, MemoryUse::StagingReadback),
            thumbnail_pixels: GrowableBuffer::new(U::STORAGE_BUFFER, MemoryUse::Readback),
            descriptors: DescriptorBuffers::new(),
            timestamps: TimestampPool::new(ctx, TIMESTAMPS)?,
        })
    }

    /// Uploads the geometry and tables of one batch (all jobs must share one focal length),
    /// makes sure every buffer and the target are large enough, and returns what the passes
    /// bind. `capacity` sizes a new target; `images` shades images from the layers, if given.
    #[allow(clippy::too_many_arguments)]
    pub fn upload(
        &mut self,
        ctx: &Arc<GpuContext>,
        meshes: &[&PreparedMesh],
        jobs: &[Job],
        resolution: u32,
        capacity: usize,
        readback: Readback,
        limits: &BatchLimits,
        images: Option<ThumbnailPush>,
    ) -> Result<UploadedBatch, GpuError> {
        // The slot's previous batch was waited for, so its texel views are no longer in use;
        // they go before any buffer they view is reallocated below.
        self.texel_views.clear();
        let layers = jobs.len() as u32;
        // Geometry and tables of all meshes in one vertex, index and face buffer each.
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
            records.push(job_record(job, resolution, face_offset, mesh, visible_words));
            visible_words += mesh.visible_words();
            draws.push(DrawCommand {
                index_count: mesh.indices.len() as u32,
                instance_count: 1,
                first_index,
                vertex_offset,
                first_instance: i as u32,
            });
        }
        order_walks(&mut records);
        let focal = records.first().map_or(0.0, |r| r.focal_px);
        if let Some(i) = records.iter().position(|r| r.focal_px.to_bits() != focal.to_bits()) {
            return Err(GpuError::MixedFocalLengths { job: i });
        }

        if self.target.as_ref().is_none_or(|t| t.ids.side != resolution || t.ids.layers < layers) {
            self.target = None;
            // A batch that fills more than half the capacity is likely followed by more like
            // it: allocate the whole capacity once instead of growing layer by layer.
            let want = if layers as usize * 2 > capacity { capacity as u32 } else { layers };
            self.target = Some(VisibilityTarget::new(ctx, resolution, want.max(layers), limits.ids_in_place)?);
        }
        let weights_key = (resolution, focal.to_bits());
        // The weight table, computed once for whichever of its two uploads is stale.
        let stale = |key: Option<(u32, u32)>| readback.reduces_on_gpu() && key != Some(weights_key);
        let table = (stale(self.weights_key) || (limits.texel_reads && stale(self.weight_quads_key)))
            .then(|| pixel_weights(resolution, focal));
        let weights_bytes = if readback.reduces_on_gpu() {
            if let Some(table) = table.as_deref().filter(|_| stale(self.weights_key)) {
                self.weights_key = None;
                self.weights.upload(ctx, table)?;
                self.weights_key = Some(weights_key);
            }
            resolution as u64 * resolution as u64 * 4
        } else {
            // Thumbnails and the raster-only paths never read the weights.
            self.weights.ensure(ctx, 16)?;
            16
        };

        let (vertex_buffer, vertices) =
            self.vertices.upload_parts(ctx, meshes.iter().map(|m| m.vertices.as_slice()))?;
        let (index_buffer, indices) = self.indices.upload_parts(ctx, meshes.iter().map(|m| m.indices.as_slice()))?;
        let (draw_buffer, draw_bytes) = self.draws.upload(ctx, &draws)?;
        let (job_buffer, job_bytes) = self.jobs.upload(ctx, &records)?;
        let (face_buffer, face_bytes) = self.faces.upload_parts(ctx, meshes.iter().map(|m| m.faces.as_slice()))?;
        let (plane_buffer, plane_bytes) = self.planes.upload_parts(ctx, meshes.iter().map(|m| m.planes.as_slice()))?;
        let counter_bytes = (jobs.len() * std::mem::size_of::<LayerCounters>()) as u64;
        let counter_buffer = self.counters.ensure(ctx, counter_bytes)?.handle();
        if readback == Readback::Everything {
            self.counters_readback.ensure(ctx, counter_bytes)?;
        }
        // The face runs keep no visible bits: one word stays bound for the shared layout.
        let bits_bytes = if limits.face_tallies { 4 } else { visible_words.max(1) as u64 * 4 };
        let bits_buffer = self.visible_bits.ensure(ctx, bits_bytes)?.handle();
        let vector_bytes = jobs.len() as u64 * VECTOR_BYTES;
        let vector_buffer = self.vectors.ensure(ctx, vector_bytes)?.handle();
        let layer_bytes = resolution as u64 * resolution as u64 * 4;
        if readback.copies_layers() {
            self.layers_readback.ensure(ctx, layer_bytes * layers as u64)?;
        }
        // Face tallies share the visible bits' numbering: 32 slots per word.
        let tally_bytes = if limits.face_tallies && readback.reduces_on_gpu() {
            visible_words.max(1) as u64 * 32 * face_tally_bytes(resolution)
        } else {
            16
        };
        let tally_buffer = self.tallies.ensure(ctx, tally_bytes)?.handle();
        let zero_tally_bytes = if !(limits.face_tallies && readback.reduces_on_gpu()) {
            0
        } else if limits.texel_reads {
            tally_bytes
        } else if std::mem::take(&mut self.tallies.fresh) {
            // Zeroed once after each allocation by the first batch that reduces with them;
            // reduce_faces zeroes what it read after that.
            vk::WHOLE_SIZE
        } else {
            0
        };
        let thumbnail_bytes = image_bytes(images.map(|push| push.size)) * layers as u64;
        let thumbnail_buffer = self.thumbnail_pixels.ensure(ctx, thumbnail_bytes.max(16))?.handle();
        let in_place = self.target.as_ref().and_then(|t| t.ids_in_place.as_ref()).filter(|_| readback.reduces_on_gpu());
        let ids_bytes = if in_place.is_some() { 0 } else { limits.ids_bytes(resolution, readback) * layers as u64 };
        let ids_buffer = self.ids.ensure(ctx, ids_bytes.max(16))?.handle();
        // Where the buffer strategies read the ids: the copy, rows padded to whole texels, or
        // the target's memory.
        let copy_row_texels = id_row_pixels(resolution) / 4;
        let (id_row_texels, id_layer_texels) =
            in_place.map_or((copy_row_texels, copy_row_texels * resolution), |p| (p.row_texels, p.layer_texels));
        let ids_read = in_place.map_or((ids_buffer, ids_bytes), |p| (p.buffer.handle(), p.bytes));
        let weights_buffer = self.weights.handle("pixel weights")?;
        // A texel-reading engine writes its texel descriptors for every batch, reducing or not:
        // the set keeps what was written last, and binding a set that names destroyed views is
        // invalid even where the pipeline does not read them.
        let (texel_bindings, weight_quad_bytes) = if limits.texel_reads {
            let row = id_row_pixels(resolution) as usize;
            let weight_quad_bytes = if readback.reduces_on_gpu() { (row * resolution as usize * 4) as u64 } else { 16 };
            if !readback.reduces_on_gpu() {
                self.weight_quads.ensure(ctx, 16)?;
            } else if let Some(table) = table.as_deref().filter(|_| stale(self.weight_quads_key)) {
                self.weight_quads_key = None;
                let mut padded = vec![0u32; row * resolution as usize];
                for (dst, src) in padded.chunks_mut(row).zip(table.chunks(resolution as usize)) {
                    dst[..src.len()].copy_from_slice(src);
                }
                self.weight_quads.upload(ctx, &padded)?;
                self.weight_quads_key = Some(weights_key);
            }
            let weight_quads = self.weight_quads.handle("weight quads")?;
            let mut bindings = Vec::new();
            for (binding, buffer, format, texel_bytes, bytes) in [
                (BINDING_ID_QUADS, ids_read.0, vk::Format::R32G32B32A32_UINT, 16, ids_read.1),
                (BINDING_WEIGHT_QUADS, weight_quads, vk::Format::R32G32B32A32_UINT, 16, weight_quad_bytes),
                (BINDING_TALLY_TEXELS, tally_buffer, vk::Format::R32G32B32A32_UINT, 16, tally_bytes),
                (BINDING_FACE_TEXELS, face_buffer, vk::Format::R32G32B32A32_UINT, 16, face_bytes),
                (BINDING_PLANE_TEXELS, plane_buffer, vk::Format::R32_SFLOAT, 4, plane_bytes),
            ] {
                let view = TexelView::new(ctx, buffer, format, texel_bytes, bytes)?;
                bindings.push((binding, view.view));
                self.texel_views.push(view);
            }
            (bindings, weight_quad_bytes)
        } else {
            (Vec::new(), 0)
        };
        Ok(UploadedBatch {
            layers,
            resolution,
            vertex_buffer,
            index_buffer,
            draw_buffer,
            upload_bytes: UploadBytes {
                vertices,
                indices,
                draws: draw_bytes,
                jobs: job_bytes,
                faces: face_bytes,
                planes: plane_bytes,
                weights: weights_bytes,
                weight_quads: weight_quad_bytes,
            },
            counter_buffer,
            counter_bytes,
            bits_buffer,
            bits_bytes,
            tally_buffer,
            zero_tally_bytes,
            ids_buffer: (ids_bytes != 0).then_some(ids_buffer),
            id_row_texels,
            id_layer_texels,
            vector_bytes,
            layer_bytes,
            images,
            thumbnail_bytes,
            bindings: [
                (crate::analysis::abi::BINDING_JOBS, job_buffer, job_bytes),
                (crate::analysis::abi::BINDING_FACES, face_buffer, face_bytes),
                (crate::analysis::abi::BINDING_COUNTERS, counter_buffer, counter_bytes),
                (crate::analysis::abi::BINDING_VISIBLE_BITS, bits_buffer, bits_bytes),
                (crate::analysis::abi::BINDING_PIXEL_WEIGHTS, weights_buffer, weights_bytes),
                (crate::analysis::abi::BINDING_VECTORS, vector_buffer, vector_bytes),
                (crate::analysis::abi::BINDING_FACE_PLANES, plane_buffer, plane_bytes),
                (crate::analysis::abi::BINDING_THUMBNAILS, thumbnail_buffer, thumbnail_bytes),
                (crate::analysis::abi::BINDING_FACE_TALLIES, tally_buffer, tally_bytes),
                (crate::analysis::abi::BINDING_IDS, ids_read.0, ids_read.1),
            ],
            texel_bindings,
            records,
            // Only the CPU reference needs the face table on the host.
            faces: if readback.copies_layers() {
                meshes.iter().flat_map(|m| m.faces.iter().copied()).collect()
            } else {
                Vec::new()
            },
        })
    }

    /// Records the staging copies of every upload buffer (nothing where they are mapped).
    pub fn record_uploads(&self, cmd: vk::CommandBuffer, bytes: &UploadBytes) {
        self.vertices.record_upload(cmd, bytes.vertices);
        self.indices.record_upload(cmd, bytes.indices);
        self.draws.record_upload(cmd, bytes.draws);
        self.jobs.record_upload(cmd, bytes.jobs);
        self.faces.record_upload(cmd, bytes.faces);
        self.planes.record_upload(cmd, bytes.planes);
        self.weights.record_upload(cmd, bytes.weights);
        self.weight_quads.record_upload(cmd, bytes.weight_quads);
    }
}

/// Sets each record's `walk_layer` so that the layer strategies' lanes, which walk the pixel
/// boxes of neighbouring layers in step, walk boxes of like size: a vector of lanes runs as
/// long as its largest box, so the layers go to lanes in order of box area.
fn order_walks(records: &mut [JobRecord]) {
    let area = |r: &JobRecord| {
        let [x0, y0, x1, y1] = r.pixel_rect();
        u64::from(x1.saturating_sub(x0)) * u64::from(y1.saturating_sub(y0))
    };
    let mut order: Vec<u32> = (0..records.len() as u32).collect();
    order.sort_by_key(|&i| area(&records[i as usize]));
    for (record, layer) in records.iter_mut().zip(order) {
        record.walk_layer = layer;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{Model, DEFAULT_COLOR};
    use glam::Vec3;

    fn boxes(n: usize) -> PreparedMesh {
        let mut model = Model::new();
        for i in 0..n {
            let x = i as f32 * 2.0;
            model = model.with_box(Vec3::new(x, 0.0, 0.0), Vec3::new(x + 1.0, 1.0, 1.0), "wall", DEFAULT_COLOR);
        }
        PreparedMesh::new(&model).expect("mesh")
    }

    fn limits(slot_budget: u64, max_binding: u64) -> BatchLimits {
        BatchLimits {
            slot_budget,
            max_binding,
            max_layers: 2048,
            face_tallies: true,
            ids_copy: false,
            ids_in_place: false,
            texel_reads: false,
            slots: 2,
            descriptor_floats: 0,
            zernike_basis: false,
            staged_uploads: false,
        }
    }

    fn jobs(meshes: &[&PreparedMesh], n: usize) -> Vec<Job> {
        (0..n)
            .map(|i| {
                let m = i % meshes.len();
                Job::framing(
                    m,
                    meshes[m].sphere,
                    crate::analysis::camera::Viewpoint { azimuth: i as f32, elevation: 20.0 },
                )
            })
            .collect()
    }

    #[test]
    fn plans_cover_every_job_once_in_order() {
        let (a, b) = (boxes(3), boxes(40));
        let meshes = [&a, &b];
        let jobs = jobs(&meshes, 300);
        let l = limits(64 << 20, 128 << 20);
        let plan = l.plan(&meshes, &jobs, 256, Readback::Vectors, None).expect("plan");
        assert_eq!(plan.first().map(|r| r.start), Some(0));
        assert_eq!(plan.last().map(|r| r.end), Some(300));
        assert!(plan.windows(2).all(|w| w[0].end == w[1].start));
        let capacity = l.capacity(256, Readback::Vectors, None);
        assert!(plan.iter().all(|r| r.len() <= capacity), "{plan:?} with capacity {capacity}");
    }

    #[test]
    fn large_meshes_get_fewer_jobs_per_batch() {
        let big = boxes(4000);
        let meshes = [&big];
        let jobs = jobs(&meshes, 16);
        // 24,000 faces: 750 words of visible bits, 384,000 bytes of tallies a job.
        let l = limits(2 << 20, 128 << 20);
        let plan = l.plan(&meshes, &jobs, 64, Readback::Vectors, None).expect("plan");
        assert!(plan.len() > 1 && plan.iter().all(|r| r.len() < 16), "{plan:?}");
    }

    /// Batches `meshes` under `l` and `host_budget`: the meshes' box counts batch by batch, and
    /// the peak bytes held. Every sample must be derived once, in order.
    fn batches_of(meshes: &[PreparedMesh], l: BatchLimits, host_budget: u64) -> (Vec<Vec<usize>>, u64) {
        let mut batcher = MeshBatcher::new(l, 0..meshes.len(), 64, Readback::Vectors, None, 128, host_budget);
        let mut derived = Vec::new();
        let mut batches = Vec::new();
        let mut derive = |samples: &[usize]| {
            derived.extend_from_slice(samples);
            Ok::<_, GpuError>(samples.iter().map(|&i| meshes[i].clone()).collect())
        };
        while let Some(batch) = batcher.next_batch(&mut derive).expect("batch") {
            let refs: Vec<&PreparedMesh> = batch.iter().collect();
            let jobs = jobs(&refs, refs.len());
            assert_eq!(
                l.plan(&refs, &jobs, 64, Readback::Vectors, None).expect("plan").len(),
                1,
                "one batch on the GPU"
            );
            batches.push(batch.iter().map(|m| m.faces.len() / 6).collect());
        }
        assert_eq!(derived, (0..meshes.len()).collect::<Vec<_>>());
        (batches, batcher.peak_held_bytes())
    }

    #[test]
    fn mesh_batches_close_before_the_host_budget_and_a_larger_mesh_goes_alone() {
        let sizes = [10, 10, 10, 200, 10, 10, 400, 10, 10];
        let meshes: Vec<PreparedMesh> = sizes.iter().map(|&n| boxes(n)).collect();
        let budget = boxes(250).gpu_bytes();
        let (batches, _) = batches_of(&meshes, limits(64 << 20, 128 << 20), budget);
        assert_eq!(batches.concat(), sizes, "{batches:?}");
        assert!(batches.contains(&vec![400]), "{batches:?}");
        let bytes = |boxes: usize| boxes as u64 * meshes[0].gpu_bytes() / 10;
        for batch in batches.iter().filter(|b| b.len() > 1) {
            assert!(batch.iter().map(|&n| bytes(n)).sum::<u64>() <= budget, "{batches:?}");
        }
    }

    #[test]
    fn meshes_of_one_size_are_never_held_past_the_host_budget() {
        let meshes: Vec<PreparedMesh> = (0..10).map(|_| boxes(50)).collect();
        let one = meshes[0].gpu_bytes();
        let (batches, peak) = batches_of(&meshes, limits(64 << 20, 128 << 20), one * 3);
        assert_eq!(batches, [vec![50; 3], vec![50; 3], vec![50; 3], vec![50]]);
        assert_eq!(peak, one * 3);
    }

    #[test]
    fn mesh_batches_also_fit_the_gpu_budget() {
        // 1,200 faces a mesh: geometry, tallies and a layer of about 0.2 MB a job, in 1 MB.
        let meshes: Vec<PreparedMesh> = (0..12).map(|_| boxes(200)).collect();
        let l = limits(1 << 20, 128 << 20);
        let (batches, _) = batches_of(&meshes, l, u64::MAX);
        assert!(batches.len() > 1 && batches.iter().all(|b| b.len() < 12), "{batches:?}");
    }

    #[test]
    fn descriptor_budgets_count_one_basis_table_and_refuse_4096_up_front() {
        let mesh = boxes(3);
        let meshes = [&mesh];
        let jobs = jobs(&meshes, 128);
        let plain = limits(192 << 20, 2 << 30);
        // The default budget (384 MiB, 192 a slot) and every descriptor family.
        let l = BatchLimits { descriptor_floats: 29, zernike_basis: true, ..plain };
        let table_256 = 256 * 256 * 112;
        assert_eq!(l.basis_bytes(256, Readback::Vectors), table_256, "7.3 MB at 256², once per engine");
        assert_eq!(l.slot_budget_at(256, Readback::Vectors), (192 << 20) - table_256 / 2, "each slot pays half");
        assert_eq!(
            l.layer_bytes(256, Readback::Vectors, None),
            plain.layer_bytes(256, Readback::Vectors, None)
                + 2 * std::mem::size_of::<DescriptorCounters>() as u64
                + 8 * 29
        );
        let staged = BatchLimits { staged_uploads: true, ..l };
        assert_eq!(staged.basis_bytes(256, Readback::Vectors), 2 * table_256, "a staging twin holds it twice");
        // Thumbnails and raster-only batches bind no basis.
        assert_eq!(l.basis_bytes(4096, Readback::RasterOnly), 0);
        assert!(l.check_descriptors(4096, Readback::RasterOnly).is_ok());

        // 4096²: a 1.88 GB table cannot fit 384 MiB; refused before any batch, as bad input.
        let table_4096 = 4096 * 4096 * 112;
        assert_eq!(table_4096, 1_879_048_192);
        let err = l.plan(&meshes, &jobs, 4096, Readback::Vectors, None).expect_err("the basis exceeds the budget");
        assert!(
            matches!(err, GpuError::ZernikeBasisExceedsBudget { resolution: 4096, needed, budget }
                if needed == table_4096 && budget == 384 << 20),
            "{err}"
        );
        assert!(err.is_bad_input(), "exit 2");
        assert!(err.to_string().contains("--res"), "{err}");
        // A device whose bindings cannot hold the table says so first.
        let narrow = BatchLimits { max_binding: 1 << 30, ..l };
        let err = narrow.check_descriptors(4096, Readback::Vectors).expect_err("binding");
        assert!(matches!(err, GpuError::ZernikeBasisTooLarge { max: 3096, .. }), "{err}");

        // A 4 GiB budget holds the table once (not per slot) and plans every batch beside it.
        let big = BatchLimits { slot_budget: 2 << 30, ..l };
        let per_slot = (2u64 << 30) - table_4096 / 2;
        assert_eq!(big.slot_budget_at(4096, Readback::Vectors), per_slot);
        let plan = big.plan(&meshes, &jobs, 4096, Readback::Vectors, None).expect("plan");
        let capacity = big.capacity(4096, Readback::Vectors, None);
        assert_eq!(capacity as u64, per_slot / big.layer_bytes(4096, Readback::Vectors, None));
        assert!(plan.len() > 1 && plan.iter().all(|r| r.len() <= capacity), "{plan:?}");
        // Two slots' batches and the one table stay within the 4 GiB.
        let layer = big.layer_bytes(4096, Readback::Vectors, None);
        assert!(2 * capacity as u64 * layer + table_4096 <= 4 << 30);
    }

    #[test]
    fn a_job_that_breaks_a_binding_limit_is_an_error_naming_it() {
        let big = boxes(4000);
        let meshes = [&big];
        let jobs = jobs(&meshes, 2);
        let l = limits(64 << 20, 256 << 10);
        let err =
            l.plan(&meshes, &jobs, 64, Readback::Vectors, None).expect_err("24,000 faces need 768 KB of face records");
        assert!(matches!(err, GpuError::ModelTooLarge { faces: 24000, .. }), "{err}");
        assert!(err.is_bad_input());
        assert!(err.to_string().contains("maxStorageBufferRange"), "{err}");
    }
}
