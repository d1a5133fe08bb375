//! The shape-descriptor pass (docs/descriptors.md): after the attribute reduction, a pixel pass
//! (`descriptors.comp`) sums each layer's descriptor counters and a finalize pass
//! (`descriptors_finalize.comp`) turns them into the layer's descriptor floats, which are read
//! back beside the attribute vectors. Its buffers live in a descriptor set of its own
//! (set `DESCRIPTOR_SET`), so the analysis set and the reduction strategies stay as they are.

use std::sync::{Arc, OnceLock};
use std::time::Duration;

use ash::vk;

use super::memory::MemoryUse;
use super::pipelines::{created, AnalysisBindings, Pipeline, SETS};
use super::resources::Buffer;
use super::resources::GrowableBuffer;
use super::shader_variants::{descriptor_passes, Variant};
use super::sync::{compute_to_compute, record_barriers, Submission};
use super::Readback;
use super::{GpuContext, GpuError, ReductionStrategy, VkCall};
use crate::analysis::abi::{
    DescriptorCounters, ReducePush, BINDING_DESCRIPTORS, BINDING_DESCRIPTOR_COUNTERS, BINDING_ZERNIKE_BASIS,
    GROUP_WIDTH, STRIP_ROWS, ZERNIKE_TERMS,
};
use crate::analysis::descriptors::{zernike_basis, Family, ShapeDescriptors};

/// Bytes of the Zernike basis table one pixel holds (docs/limits.md).
pub const BASIS_BYTES_PER_PIXEL: u64 = (ZERNIKE_TERMS * std::mem::size_of::<i32>()) as u64;

/// The engine's one Zernike basis table, immutable once uploaded and shared by both slots
/// (a 16-byte placeholder, bound but never read, where the set has no Zernike moments).
pub(super) struct Basis {
    buffer: Buffer,
    /// The resolution it was computed for; `None` for the placeholder.
    resolution: Option<u32>,
    bytes: u64,
}

// SAFETY: once uploaded, a basis is only read through `&self` for its buffer's handle and size;
// nothing reaches the buffer's mapped pointer from a shared reference, so sharing it between
// the slots and an engine moved to another thread is sound.
unsafe impl Sync for Basis {}

impl Basis {
    /// The table for `resolution` (`None`: the placeholder), written and, where the memory
    /// model stages uploads, copied into device-local memory by a submission of its own that
    /// is waited for at most `timeout`: no batch ever records a write to it, so batches in
    /// flight on either slot only read it.
    fn upload(ctx: &Arc<GpuContext>, resolution: Option<u32>, timeout: Duration) -> Result<Self, GpuError> {
        let table = match resolution {
            Some(r) => zernike_basis(r),
            None => vec![0; 4],
        };
        let bytes: &[u8] = bytemuck::cast_slice(&table);
        let mut buffer = Buffer::new(ctx, bytes.len() as u64, vk::BufferUsageFlags::STORAGE_BUFFER, MemoryUse::Upload)?;
        buffer.write(0, bytes)?;
        let basis = Basis { buffer, resolution, bytes: bytes.len() as u64 };
        let mut copy = Submission::new(ctx)?;
        let cmd = copy.begin()?;
        basis.buffer.record_upload(cmd, basis.bytes);
        copy.submit()?;
        if let Err(e) = copy.wait(timeout) {
            // The copy may still be running: the table is leaked with its submission rather
            // than freed under it (docs/vulkan.md, the teardown rule).
            std::mem::forget(basis);
            return Err(e);
        }
        Ok(basis)
    }
}

/// The descriptor pass's buffers of one batch slot, and what the current batch uses of them.
pub struct DescriptorBuffers {
    /// This slot's set of the descriptor pass (null when the engine computes no descriptors).
    pub set: vk::DescriptorSet,
    /// The engine's basis table the current batch binds: held until the slot's next batch, so
    /// a table the engine replaced (another resolution) outlives the batches still using it.
    basis: Option<Arc<Basis>>,
    counters: GrowableBuffer,
    counters_readback: GrowableBuffer,
    output: GrowableBuffer,
    counter_bytes: u64,
    output_bytes: u64,
}

impl DescriptorBuffers {
    pub fn new() -> Self {
        use vk::BufferUsageFlags as U;
        DescriptorBuffers {
            set: vk::DescriptorSet::null(),
            basis: None,
            counters: GrowableBuffer::new(U::STORAGE_BUFFER | U::TRANSFER_DST | U::TRANSFER_SRC, MemoryUse::DeviceOnly),
            counters_readback: GrowableBuffer::new(U::TRANSFER_DST, MemoryUse::StagingReadback),
            output: GrowableBuffer::new(U::STORAGE_BUFFER, MemoryUse::Readback),
            counter_bytes: 0,
            output_bytes: 0,
        }
    }

    /// Bytes of descriptor floats and counters the current batch reads back.
    pub fn bytes_read_back(&self, readback: Readback) -> u64 {
        self.output_bytes + if readback == Readback::Everything { self.counter_bytes } else { 0 }
    }

    /// The current batch's floats, `k` per layer, and (with [`Readback::Everything`]) counters.
    pub fn read(
        &self,
        layers: usize,
        k: usize,
        readback: Readback,
    ) -> Result<(Vec<Vec<f32>>, Vec<DescriptorCounters>), GpuError> {
        let floats: Vec<f32> = self.output.read(layers * k)?;
        let per_layer = floats.chunks(k).map(<[f32]>::to_vec).collect();
        let counters = if readback == Readback::Everything { self.counters_readback.read(layers)? } else { Vec::new() };
        Ok((per_layer, counters))
    }
}

/// The descriptor pass's two pipelines: per pixel, then per layer.
struct DescriptorPipelines {
    accumulate: Pipeline,
    finalize: Pipeline,
}

/// The descriptor pass of one engine: its set layout, pipeline layout (analysis set, then its
/// own), pool with one set per batch slot, and its two pipelines, created by the first batch
/// that computes descriptors.
pub struct DescriptorPass {
    /// The basis table of the latest resolution, uploaded by the first batch that needs it
    /// (made after everything else here, so dropped first).
    basis: Option<Arc<Basis>>,
    // Pipelines go before the layouts they were built with.
    pipelines: OnceLock<DescriptorPipelines>,
    /// The shaders of the pixel and the finalize pass.
    variants: [Variant; 2],
    layouts: Layouts,
    /// One set per batch slot.
    pub sets: Vec<vk::DescriptorSet>,
    descriptors: ShapeDescriptors,
    ctx: Arc<GpuContext>,
}

/// The set layout, pipeline layout and pool of the pass (destroyed in Drop, also when a later
/// step of the pass's construction fails).
struct Layouts {
    ctx: Arc<GpuContext>,
    set_layout: vk::DescriptorSetLayout,
    pipeline_layout: vk::PipelineLayout,
    pool: vk::DescriptorPool,
}

impl Drop for Layouts {
    fn drop(&mut self) {
        // SAFETY: no pending submission uses them (the engine waits for its slots before the
        // pass drops); reverse creation order, the sets go with their pool; null handles (a
        // failed construction) are ignored.
        unsafe {
            self.ctx.device.destroy_descriptor_pool(self.pool, None);
            self.ctx.device.destroy_pipeline_layout(self.pipeline_layout, None);
            self.ctx.device.destroy_descriptor_set_layout(self.set_layout, None);
        }
    }
}

impl DescriptorPass {
    /// The pass for `descriptors` (not `none`), reading the ids where `strategy`'s pixel pass
    /// reads them.
    pub fn new(
        ctx: &Arc<GpuContext>,
        analysis: &AnalysisBindings,
        strategy: ReductionStrategy,
        descriptors: ShapeDescriptors,
    ) -> Result<Self, GpuError> {
        let device = &ctx.device;
        let bindings = [BINDING_DESCRIPTOR_COUNTERS, BINDING_ZERNIKE_BASIS, BINDING_DESCRIPTORS].map(|b| {
            vk::DescriptorSetLayoutBinding::default()
                .binding(b)
                .descriptor_type(vk::DescriptorType::STORAGE_BUFFER)
                .descriptor_count(1)
                .stage_flags(vk::ShaderStageFlags::COMPUTE)
        });
        let mut layouts = Layouts {
            ctx: ctx.clone(),
            set_layout: vk::DescriptorSetLayout::null(),
            pipeline_layout: vk::PipelineLayout::null(),
            pool: vk::DescriptorPool::null(),
        };
        // SAFETY: valid create infos; `layouts` destroys what was made if a later step fails.
        let sets = unsafe {
            layouts.set_layout = device
                .create_descriptor_set_layout(&vk::DescriptorSetLayoutCreateInfo::default().bindings(&bindings), None)
                .call("vkCreateDescriptorSetLayout")?;
            // The same push-constant range as the analysis passes: the shaders read ReducePush.
            let push = [vk::PushConstantRange::default()
                .stage_flags(vk::ShaderStageFlags::COMPUTE)
                .offset(0)
                .size(std::mem::size_of::<ReducePush>() as u32)];
            let set_layouts = [analysis.set_layout, layouts.set_layout];
            layouts.pipeline_layout = device
                .create_pipeline_layout(
                    &vk::PipelineLayoutCreateInfo::default().set_layouts(&set_layouts).push_constant_ranges(&push),
                    None,
                )
                .call("vkCreatePipelineLayout")?;
            let sizes = [vk::DescriptorPoolSize {
                ty: vk::DescriptorType::STORAGE_BUFFER,
                descriptor_count: bindings.len() as u32 * SETS as u32,
            }];
            layouts.pool = device
                .create_descriptor_pool(
                    &vk::DescriptorPoolCreateInfo::default().max_sets(SETS as u32).pool_sizes(&sizes),
                    None,
                )
                .call("vkCreateDescriptorPool")?;
            let per_slot = [layouts.set_layout; SETS];
            device
                .allocate_descriptor_sets(
                    &vk::DescriptorSetAllocateInfo::default().descriptor_pool(layouts.pool).set_layouts(&per_slot),
                )
                .call("vkAllocateDescriptorSets")?
        };
        let families = [Family::Zernike, Family::Contour, Family::Colour].map(|f| descriptors.has(f));
        Ok(DescriptorPass {
            pipelines: OnceLock::new(),
            variants: descriptor_passes(strategy.shaders(), families),
            layouts,
            sets,
            basis: None,
            descriptors,
            ctx: ctx.clone(),
        })
    }

    fn pipelines(&self) -> Result<&DescriptorPipelines, GpuError> {
        created(&self.ctx, &self.pipelines, || {
            let [accumulate, finalize] = &self.variants;
            let layout = self.layouts.pipeline_layout;
            Ok(DescriptorPipelines {
                accumulate: Pipeline::compute_in(&self.ctx, layout, accumulate)?,
                finalize: Pipeline::compute_in(&self.ctx, layout, finalize)?,
            })
        })
    }

    /// Sizes a slot's buffers for `layers` layers at `resolution` (uploading the engine's basis
    /// table when the resolution changed, waiting at most `timeout` for its copy) and points the
    /// slot's set at them. The table's size was checked against the binding limit and the
    /// budget when the batch was planned (`BatchLimits::check_descriptors`).
    pub fn prepare(
        &mut self,
        ctx: &Arc<GpuContext>,
        b: &mut DescriptorBuffers,
        layers: u32,
        resolution: u32,
        readback: Readback,
        timeout: Duration,
    ) -> Result<(), GpuError> {
        let layers = layers as u64;
        b.counter_bytes = layers * std::mem::size_of::<DescriptorCounters>() as u64;
        b.output_bytes = layers * self.descriptors.floats() as u64 * 4;
        let counters = b.counters.ensure(ctx, b.counter_bytes)?.handle();
        if readback == Readback::Everything {
            b.counters_readback.ensure(ctx, b.counter_bytes)?;
        }
        let output = b.output.ensure(ctx, b.output_bytes)?.handle();
        let key = self.descriptors.has(Family::Zernike).then_some(resolution);
        let basis = match &self.basis {
            Some(basis) if basis.resolution == key => basis.clone(),
            _ => {
                // The previous table goes once the last slot that bound it binds this one.
                self.basis = None;
                let basis = Arc::new(Basis::upload(ctx, key, timeout)?);
                self.basis = Some(basis.clone());
                basis
            }
        };
        let (basis_buffer, basis_bytes) = (basis.buffer.handle(), basis.bytes);
        b.basis = Some(basis);
        let infos = [(counters, b.counter_bytes), (basis_buffer, basis_bytes), (output, b.output_bytes)]
            .map(|(buffer, bytes)| [vk::DescriptorBufferInfo { buffer, offset: 0, range: bytes.max(16) }]);
        let writes: Vec<vk::WriteDescriptorSet> =
            [BINDING_DESCRIPTOR_COUNTERS, BINDING_ZERNIKE_BASIS, BINDING_DESCRIPTORS]
                .iter()
                .zip(&infos)
                .map(|(&binding, info)| {
                    vk::WriteDescriptorSet::default()
                        .dst_set(b.set)
                        .dst_binding(binding)
                        .descriptor_type(vk::DescriptorType::STORAGE_BUFFER)
                        .buffer_info(info)
                })
                .collect();
        // SAFETY: the slot's previous batch was waited for, so its set is not in use; every
        // buffer written is live.
        unsafe { self.ctx.device.update_descriptor_sets(&writes, &[]) };
        Ok(())
    }

    /// Records the counters' zero fill; it goes before the batch's transfer → readers barrier.
    pub fn record_setup(&self, b: &DescriptorBuffers, cmd: vk::CommandBuffer) {
        if let Some(counters) = &b.counters.buffer {
            // SAFETY: `cmd` is recording; the buffer is owned by the slot and outlives the
            // submission.
            unsafe { self.ctx.device.cmd_fill_buffer(cmd, counters.handle(), 0, b.counter_bytes, 0) };
        }
    }

    /// Records the pixel pass and the finalize pass over `layers` layers. The ids and the
    /// attribute counters must already be readable by compute shaders.
    pub fn record(
        &self,
        analysis_set: vk::DescriptorSet,
        b: &DescriptorBuffers,
        cmd: vk::CommandBuffer,
        push: &ReducePush,
    ) -> Result<(), GpuError> {
        let pipelines = self.pipelines()?;
        let d = &self.ctx.device;
        let (r, layers) = (push.resolution, push.job_count);
        // SAFETY: `cmd` is recording; both sets and the pipelines are live until the slot's
        // submission was waited for; the push range matches the layout's.
        unsafe {
            d.cmd_bind_descriptor_sets(
                cmd,
                vk::PipelineBindPoint::COMPUTE,
                self.layouts.pipeline_layout,
                0,
                &[analysis_set, b.set],
                &[],
            );
            d.cmd_push_constants(
                cmd,
                self.layouts.pipeline_layout,
                vk::ShaderStageFlags::COMPUTE,
                0,
                bytemuck::bytes_of(push),
            );
            d.cmd_bind_pipeline(cmd, vk::PipelineBindPoint::COMPUTE, pipelines.accumulate.pipeline);
            d.cmd_dispatch(cmd, r.div_ceil(GROUP_WIDTH), r.div_ceil(STRIP_ROWS), layers);
            record_barriers(d, cmd, &[compute_to_compute()], &[]);
            d.cmd_bind_pipeline(cmd, vk::PipelineBindPoint::COMPUTE, pipelines.finalize.pipeline);
            d.cmd_dispatch(cmd, layers.div_ceil(GROUP_WIDTH), 1, 1);
        }
        Ok(())
    }

    /// Records the readback copies of the floats (and, with [`Readback::Everything`], the
    /// counters); after the compute → copy barrier.
    pub fn record_readback(&self, b: &DescriptorBuffers, cmd: vk::CommandBuffer, readback: Readback) {
        b.output.record_readback(cmd, b.output_bytes);
        if readback != Readback::Everything {
            return;
        }
        if let (Some(src), Some(dst)) = (&b.counters.buffer, &b.counters_readback.buffer) {
            let region = [vk::BufferCopy { src_offset: 0, dst_offset: 0, size: b.counter_bytes }];
            // SAFETY: `cmd` is recording; both buffers hold at least `counter_bytes` (prepare).
            unsafe { self.ctx.device.cmd_copy_buffer(cmd, src.handle(), dst.handle(), &region) };
        }
    }
}
