//! The shape-descriptor pass (docs/descriptors.md): after the attribute reduction, a pixel pass
//! (`descriptors.comp`) sums each layer's descriptor counters and a finalize pass
//! (`descriptors_finalize.comp`) turns them into the layer's descriptor floats, which are read
//! back beside the attribute vectors. Its buffers live in a descriptor set of its own
//! (set `DESCRIPTOR_SET`), so the analysis set and the reduction strategies stay as they are.

use std::sync::Arc;

use ash::vk;

use super::batch::{GrowableBuffer, Readback};
use super::engine::Defines;
use super::memory::MemoryUse;
use super::pipelines::{AnalysisBindings, Pipeline, SETS};
use super::shader::ShaderCompiler;
use super::sync::{compute_to_compute, record_barriers};
use super::{GpuContext, GpuError, VkCall};
use crate::abi::{
    DescriptorCounters, ReducePush, BINDING_DESCRIPTORS, BINDING_DESCRIPTOR_COUNTERS, BINDING_ZERNIKE_BASIS,
    GROUP_WIDTH, STRIP_ROWS, ZERNIKE_TERMS,
};
use crate::descriptors::{zernike_basis, Family, ShapeDescriptors};

/// The descriptor pass's buffers of one batch slot, and what the current batch uses of them.
pub struct DescriptorBuffers {
    /// This slot's set of the descriptor pass (null when the engine computes no descriptors).
    pub set: vk::DescriptorSet,
    basis: GrowableBuffer,
    /// The resolution the basis table was uploaded for.
    basis_resolution: Option<u32>,
    basis_bytes: u64,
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
            basis: GrowableBuffer::new(U::STORAGE_BUFFER, MemoryUse::Upload),
            basis_resolution: None,
            basis_bytes: 0,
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

/// The `#define`s that select a set's families in the descriptor shaders.
fn family_defines(set: ShapeDescriptors) -> [(&'static str, &'static str); 3] {
    let on = |f| if set.has(f) { "1" } else { "0" };
    [
        ("DESCRIPTOR_ZERNIKE", on(Family::Zernike)),
        ("DESCRIPTOR_CONTOUR", on(Family::Contour)),
        ("DESCRIPTOR_COLOUR", on(Family::Colour)),
    ]
}

/// The descriptor pass of one engine: its set layout, pipeline layout (analysis set, then its
/// own), pool with one set per batch slot, and its two pipelines.
pub struct DescriptorPass {
    // Pipelines go before the layouts they were built with.
    finalize: Pipeline,
    accumulate: Pipeline,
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
    /// The pass for `descriptors` (not `none`); `id_defines` are the pixel pass's, so the
    /// descriptor pass reads the ids where the strategy keeps them.
    pub fn new(
        ctx: &Arc<GpuContext>,
        compiler: &ShaderCompiler,
        analysis: &AnalysisBindings,
        id_defines: Defines,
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
        let mut defines: Vec<(&str, &str)> = id_defines.to_vec();
        defines.extend(family_defines(descriptors));
        let accumulate = Pipeline::compute_in(ctx, compiler, layouts.pipeline_layout, "descriptors.comp", &defines)?;
        let finalize =
            Pipeline::compute_in(ctx, compiler, layouts.pipeline_layout, "descriptors_finalize.comp", &defines)?;
        Ok(DescriptorPass { finalize, accumulate, layouts, sets, descriptors, ctx: ctx.clone() })
    }

    /// Sizes a slot's buffers for `layers` layers at `resolution` (uploading the basis table
    /// when the resolution changed) and points the slot's set at them.
    pub fn prepare(
        &self,
        ctx: &Arc<GpuContext>,
        b: &mut DescriptorBuffers,
        layers: u32,
        resolution: u32,
        readback: Readback,
    ) -> Result<(), GpuError> {
        let layers = layers as u64;
        b.counter_bytes = layers * std::mem::size_of::<DescriptorCounters>() as u64;
        b.output_bytes = layers * self.descriptors.floats() as u64 * 4;
        let counters = b.counters.ensure(ctx, b.counter_bytes)?.handle();
        if readback == Readback::Everything {
            b.counters_readback.ensure(ctx, b.counter_bytes)?;
        }
        let output = b.output.ensure(ctx, b.output_bytes)?.handle();
        if self.descriptors.has(Family::Zernike) {
            let per_pixel = (ZERNIKE_TERMS * std::mem::size_of::<i32>()) as u64;
            let needed = (resolution as u64).pow(2) * per_pixel;
            let limit = ctx.info.max_storage_buffer_range;
            if needed > limit {
                let max = ((limit / per_pixel) as f64).sqrt() as u32;
                return Err(GpuError::ZernikeBasisTooLarge { resolution, needed, limit, max });
            }
            if b.basis_resolution != Some(resolution) {
                b.basis_resolution = None;
                b.basis.upload(ctx, &zernike_basis(resolution))?;
                b.basis_resolution = Some(resolution);
            }
            b.basis_bytes = needed;
        } else {
            // Bound but never read.
            b.basis.ensure(ctx, 16)?;
            b.basis_bytes = 16;
        }
        let basis = b.basis.handle("Zernike basis")?;
        let infos = [(counters, b.counter_bytes), (basis, b.basis_bytes), (output, b.output_bytes)]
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

    /// Records the basis table's staging copy and the counters' zero fill; both go before the
    /// batch's transfer → readers barrier.
    pub fn record_setup(&self, b: &DescriptorBuffers, cmd: vk::CommandBuffer) {
        b.basis.record_upload(cmd, b.basis_bytes);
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
    ) {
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
            d.cmd_bind_pipeline(cmd, vk::PipelineBindPoint::COMPUTE, self.accumulate.pipeline);
            d.cmd_dispatch(cmd, r.div_ceil(GROUP_WIDTH), r.div_ceil(STRIP_ROWS), layers);
            record_barriers(d, cmd, &[compute_to_compute()], &[]);
            d.cmd_bind_pipeline(cmd, vk::PipelineBindPoint::COMPUTE, self.finalize.pipeline);
            d.cmd_dispatch(cmd, layers.div_ceil(GROUP_WIDTH), 1, 1);
        }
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
