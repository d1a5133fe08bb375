//! Descriptor layout, pipelines and command submission of the analysis passes.

use std::sync::{Arc, OnceLock};

use ash::vk;

use super::shader::spirv;
use super::shader_variants::{Variant, VISIBILITY_FRAG, VISIBILITY_VERT};
use super::{GpuContext, GpuError, VkCall};
use crate::analysis::abi::{
    ReducePush, VisibilityVertex, BINDING_COUNTERS, BINDING_FACES, BINDING_FACE_PLANES, BINDING_FACE_TALLIES,
    BINDING_FACE_TEXELS, BINDING_IDS, BINDING_ID_QUADS, BINDING_JOBS, BINDING_PIXEL_WEIGHTS, BINDING_PLANE_TEXELS,
    BINDING_TALLY_TEXELS, BINDING_THUMBNAILS, BINDING_VECTORS, BINDING_VISIBILITY, BINDING_VISIBLE_BITS,
    BINDING_WEIGHT_QUADS,
};

pub const VISIBILITY_FORMAT: vk::Format = vk::Format::R32_UINT;
/// What the visibility ids are used as: rendered into, read by the compute passes as a storage
/// image, copied out for the CPU reference.
pub const VISIBILITY_USAGE: vk::ImageUsageFlags = vk::ImageUsageFlags::from_raw(
    vk::ImageUsageFlags::COLOR_ATTACHMENT.as_raw()
        | vk::ImageUsageFlags::STORAGE.as_raw()
        | vk::ImageUsageFlags::TRANSFER_SRC.as_raw(),
);
pub const DEPTH_FORMAT: vk::Format = vk::Format::D32_SFLOAT;

/// Descriptor sets allocated: one per batch in flight.
pub const SETS: usize = super::BATCHES_IN_FLIGHT;

/// Storage-buffer bindings of the analysis set.
pub const STORAGE_BUFFERS: u32 = 10;
/// Uniform texel-buffer bindings of the analysis set (written only for layer-texels, the one
/// strategy whose shaders use them).
pub const TEXEL_BUFFERS: u32 = 5;

/// The one descriptor set every analysis pass binds (bindings from `glsl/thumbgal.glsl`), its
/// pipeline layout, and the pool it comes from.
pub struct AnalysisBindings {
    ctx: Arc<GpuContext>,
    pub(crate) set_layout: vk::DescriptorSetLayout,
    pub(crate) pipeline_layout: vk::PipelineLayout,
    pool: vk::DescriptorPool,
    /// One set per batch slot in flight.
    pub(crate) sets: Vec<vk::DescriptorSet>,
}

impl AnalysisBindings {
    pub fn new(ctx: &Arc<GpuContext>) -> Result<Self, GpuError> {
        let device = &ctx.device;
        let buffer = |binding, stages| {
            vk::DescriptorSetLayoutBinding::default()
                .binding(binding)
                .descriptor_type(vk::DescriptorType::STORAGE_BUFFER)
                .descriptor_count(1)
                .stage_flags(stages)
        };
        let compute = vk::ShaderStageFlags::COMPUTE;
        let texels = |binding| {
            vk::DescriptorSetLayoutBinding::default()
                .binding(binding)
                .descriptor_type(vk::DescriptorType::UNIFORM_TEXEL_BUFFER)
                .descriptor_count(1)
                .stage_flags(compute)
        };
        let bindings = [
            buffer(BINDING_JOBS, compute | vk::ShaderStageFlags::VERTEX),
            buffer(BINDING_FACES, compute),
            vk::DescriptorSetLayoutBinding::default()
                .binding(BINDING_VISIBILITY)
                .descriptor_type(vk::DescriptorType::STORAGE_IMAGE)
                .descriptor_count(1)
                .stage_flags(compute),
            buffer(BINDING_COUNTERS, compute),
            buffer(BINDING_VISIBLE_BITS, compute),
            buffer(BINDING_PIXEL_WEIGHTS, compute),
            buffer(BINDING_VECTORS, compute),
            buffer(BINDING_FACE_PLANES, compute),
            buffer(BINDING_THUMBNAILS, compute),
            buffer(BINDING_FACE_TALLIES, compute),
            buffer(BINDING_IDS, compute),
            texels(BINDING_ID_QUADS),
            texels(BINDING_WEIGHT_QUADS),
            texels(BINDING_TALLY_TEXELS),
            texels(BINDING_FACE_TEXELS),
            texels(BINDING_PLANE_TEXELS),
        ];
        // SAFETY: valid create infos; each object is destroyed in Drop, in reverse order, or here
        // if a later step fails.
        unsafe {
            let set_layout = device
                .create_descriptor_set_layout(&vk::DescriptorSetLayoutCreateInfo::default().bindings(&bindings), None)
                .call("vkCreateDescriptorSetLayout")?;
            let push = [vk::PushConstantRange::default()
                .stage_flags(compute)
                .offset(0)
                .size(std::mem::size_of::<ReducePush>() as u32)];
            let set_layouts = [set_layout];
            let pipeline_layout = match device.create_pipeline_layout(
                &vk::PipelineLayoutCreateInfo::default().set_layouts(&set_layouts).push_constant_ranges(&push),
                None,
            ) {
                Ok(l) => l,
                Err(e) => {
                    device.destroy_descriptor_set_layout(set_layout, None);
                    return Err(GpuError::from_vk("vkCreatePipelineLayout", e, 0));
                }
            };
            let sizes = [
                vk::DescriptorPoolSize {
                    ty: vk::DescriptorType::STORAGE_BUFFER,
                    descriptor_count: STORAGE_BUFFERS * SETS as u32,
                },
                vk::DescriptorPoolSize { ty: vk::DescriptorType::STORAGE_IMAGE, descriptor_count: SETS as u32 },
                vk::DescriptorPoolSize {
                    ty: vk::DescriptorType::UNIFORM_TEXEL_BUFFER,
                    descriptor_count: TEXEL_BUFFERS * SETS as u32,
                },
            ];
            let pool = match device.create_descriptor_pool(
                &vk::DescriptorPoolCreateInfo::default().max_sets(SETS as u32).pool_sizes(&sizes),
                None,
            ) {
                Ok(p) => p,
                Err(e) => {
                    device.destroy_pipeline_layout(pipeline_layout, None);
                    device.destroy_descriptor_set_layout(set_layout, None);
                    return Err(GpuError::from_vk("vkCreateDescriptorPool", e, 0));
                }
            };
            let mut bindings =
                AnalysisBindings { ctx: ctx.clone(), set_layout, pipeline_layout, pool, sets: Vec::new() };
            // On failure `bindings` drops and destroys what was created so far.
            let layouts = [set_layout; SETS];
            bindings.sets = device
                .allocate_descriptor_sets(
                    &vk::DescriptorSetAllocateInfo::default().descriptor_pool(pool).set_layouts(&layouts),
                )
                .call("vkAllocateDescriptorSets")?;
            Ok(bindings)
        }
    }

    /// Points `set` at a batch's resources: (binding, buffer, bytes used), the visibility
    /// image and (binding, view) of its texel buffers. Each binding covers exactly the bytes
    /// the batch uses, not the whole (possibly larger, reused) buffer, so no range exceeds
    /// `maxStorageBufferRange` when the batch itself fits it.
    pub fn update(
        &self,
        set: vk::DescriptorSet,
        buffers: &[(u32, vk::Buffer, u64)],
        visibility_view: vk::ImageView,
        texel_views: &[(u32, vk::BufferView)],
    ) {
        let infos: Vec<[vk::DescriptorBufferInfo; 1]> = buffers
            .iter()
            .map(|(_, b, bytes)| [vk::DescriptorBufferInfo { buffer: *b, offset: 0, range: (*bytes).max(16) }])
            .collect();
        let image = [vk::DescriptorImageInfo {
            sampler: vk::Sampler::null(),
            image_view: visibility_view,
            image_layout: vk::ImageLayout::GENERAL,
        }];
        let mut writes: Vec<vk::WriteDescriptorSet> = buffers
            .iter()
            .zip(&infos)
            .map(|((binding, _, _), info)| {
                vk::WriteDescriptorSet::default()
                    .dst_set(set)
                    .dst_binding(*binding)
                    .descriptor_type(vk::DescriptorType::STORAGE_BUFFER)
                    .buffer_info(info)
            })
            .collect();
        writes.push(
            vk::WriteDescriptorSet::default()
                .dst_set(set)
                .dst_binding(BINDING_VISIBILITY)
                .descriptor_type(vk::DescriptorType::STORAGE_IMAGE)
                .image_info(&image),
        );
        let views: Vec<[vk::BufferView; 1]> = texel_views.iter().map(|(_, v)| [*v]).collect();
        writes.extend(texel_views.iter().zip(&views).map(|((binding, _), view)| {
            vk::WriteDescriptorSet::default()
                .dst_set(set)
                .dst_binding(*binding)
                .descriptor_type(vk::DescriptorType::UNIFORM_TEXEL_BUFFER)
                .texel_buffer_view(view)
        }));
        // SAFETY: the set is not in use by any pending submission (a slot's set is only updated
        // once its previous batch was waited for), and every handle written is live.
        unsafe { self.ctx.device.update_descriptor_sets(&writes, &[]) };
    }
}

impl Drop for AnalysisBindings {
    fn drop(&mut self) {
        // SAFETY: no submission using these is pending; reverse creation order (the set goes
        // with its pool).
        unsafe {
            self.ctx.device.destroy_descriptor_pool(self.pool, None);
            self.ctx.device.destroy_pipeline_layout(self.pipeline_layout, None);
            self.ctx.device.destroy_descriptor_set_layout(self.set_layout, None);
        }
    }
}

/// A shader module that lives only until its pipeline is built.
struct ShaderModule<'a> {
    device: &'a ash::Device,
    module: vk::ShaderModule,
}

impl<'a> ShaderModule<'a> {
    fn new(device: &'a ash::Device, spirv: &[u32]) -> Result<Self, GpuError> {
        // SAFETY: the words are a SPIR-V module shaderc compiled at build time (magic checked).
        let module = unsafe { device.create_shader_module(&vk::ShaderModuleCreateInfo::default().code(spirv), None) }
            .call("vkCreateShaderModule")?;
        Ok(ShaderModule { device, module })
    }
}

impl Drop for ShaderModule<'_> {
    fn drop(&mut self) {
        // SAFETY: modules may be destroyed once the pipelines using them exist.
        unsafe { self.device.destroy_shader_module(self.module, None) };
    }
}

/// What `cell` holds, made by `make` the first time it is asked for. Everything a pipeline
/// cell holds is created this way, and the pipeline cache is written to disk right after, so a
/// run that ends by a signal keeps what it compiled too.
pub fn created<'a, T>(
    ctx: &GpuContext,
    cell: &'a OnceLock<T>,
    make: impl FnOnce() -> Result<T, GpuError>,
) -> Result<&'a T, GpuError> {
    if let Some(made) = cell.get() {
        return Ok(made);
    }
    let made = make()?;
    ctx.save_pipeline_cache();
    Ok(cell.get_or_init(|| made))
}

/// One graphics or compute pipeline.
pub struct Pipeline {
    ctx: Arc<GpuContext>,
    pub(crate) pipeline: vk::Pipeline,
}

impl Pipeline {
    /// A compute pipeline from the shader `variant` with the analysis layout.
    pub fn compute(ctx: &Arc<GpuContext>, bindings: &AnalysisBindings, variant: &Variant) -> Result<Self, GpuError> {
        Self::compute_in(ctx, bindings.pipeline_layout, variant)
    }

    /// A compute pipeline from the shader `variant` with its own pipeline `layout`.
    pub fn compute_in(ctx: &Arc<GpuContext>, layout: vk::PipelineLayout, variant: &Variant) -> Result<Self, GpuError> {
        let module = ShaderModule::new(&ctx.device, &spirv(variant)?)?;
        let stage = vk::PipelineShaderStageCreateInfo::default()
            .stage(vk::ShaderStageFlags::COMPUTE)
            .module(module.module)
            .name(c"main");
        let info = [vk::ComputePipelineCreateInfo::default().stage(stage).layout(layout)];
        // SAFETY: module, layout and the pipeline cache are live for the call.
        let pipelines = unsafe { ctx.device.create_compute_pipelines(ctx.pipeline_cache(), &info, None) }
            .map_err(|(_, e)| GpuError::from_vk("vkCreateComputePipelines", e, 0))?;
        Ok(Pipeline { ctx: ctx.clone(), pipeline: pipelines[0] })
    }

    /// The layered visibility pass: face id + 1 into R32_UINT, depth-tested, no culling.
    pub fn visibility(ctx: &Arc<GpuContext>, bindings: &AnalysisBindings) -> Result<Self, GpuError> {
        let vert = ShaderModule::new(&ctx.device, &spirv(&Variant::plain(VISIBILITY_VERT))?)?;
        let frag = ShaderModule::new(&ctx.device, &spirv(&Variant::plain(VISIBILITY_FRAG))?)?;
        let stages = [
            vk::PipelineShaderStageCreateInfo::default()
                .stage(vk::ShaderStageFlags::VERTEX)
                .module(vert.module)
                .name(c"main"),
            vk::PipelineShaderStageCreateInfo::default()
                .stage(vk::ShaderStageFlags::FRAGMENT)
                .module(frag.module)
                .name(c"main"),
        ];
        let vertex_bindings = [vk::VertexInputBindingDescription {
            binding: 0,
            stride: std::mem::size_of::<VisibilityVertex>() as u32,
            input_rate: vk::VertexInputRate::VERTEX,
        }];
        let attributes = [
            vk::VertexInputAttributeDescription {
                location: 0,
                binding: 0,
                format: vk::Format::R32G32B32_SFLOAT,
                offset: 0,
            },
            vk::VertexInputAttributeDescription { location: 1, binding: 0, format: vk::Format::R32_UINT, offset: 12 },
        ];
        let vertex_input = vk::PipelineVertexInputStateCreateInfo::default()
            .vertex_binding_descriptions(&vertex_bindings)
            .vertex_attribute_descriptions(&attributes);
        let assembly =
            vk::PipelineInputAssemblyStateCreateInfo::default().topology(vk::PrimitiveTopology::TRIANGLE_LIST);
        let viewport = vk::PipelineViewportStateCreateInfo::default().viewport_count(1).scissor_count(1);
        let raster = vk::PipelineRasterizationStateCreateInfo::default()
            .polygon_mode(vk::PolygonMode::FILL)
            .cull_mode(vk::CullModeFlags::NONE)
            .front_face(vk::FrontFace::COUNTER_CLOCKWISE)
            .line_width(1.0);
        let multisample =
            vk::PipelineMultisampleStateCreateInfo::default().rasterization_samples(vk::SampleCountFlags::TYPE_1);
        let depth = vk::PipelineDepthStencilStateCreateInfo::default()
            .depth_test_enable(true)
            .depth_write_enable(true)
            .depth_compare_op(vk::CompareOp::LESS);
        let blend_attachments =
            [vk::PipelineColorBlendAttachmentState::default().color_write_mask(vk::ColorComponentFlags::R)];
        let blend = vk::PipelineColorBlendStateCreateInfo::default().attachments(&blend_attachments);
        let dynamic_states = [vk::DynamicState::VIEWPORT, vk::DynamicState::SCISSOR];
        let dynamic = vk::PipelineDynamicStateCreateInfo::default().dynamic_states(&dynamic_states);
        let color_formats = [VISIBILITY_FORMAT];
        let mut rendering = vk::PipelineRenderingCreateInfo::default()
            .color_attachment_formats(&color_formats)
            .depth_attachment_format(DEPTH_FORMAT);
        let info = [vk::GraphicsPipelineCreateInfo::default()
            .stages(&stages)
            .vertex_input_state(&vertex_input)
            .input_assembly_state(&assembly)
            .viewport_state(&viewport)
            .rasterization_state(&raster)
            .multisample_state(&multisample)
            .depth_stencil_state(&depth)
            .color_blend_state(&blend)
            .dynamic_state(&dynamic)
            .layout(bindings.pipeline_layout)
            .push_next(&mut rendering)];
        // SAFETY: all referenced state lives on this stack frame for the call; the pipeline
        // cache is live.
        let pipelines = unsafe { ctx.device.create_graphics_pipelines(ctx.pipeline_cache(), &info, None) }
            .map_err(|(_, e)| GpuError::from_vk("vkCreateGraphicsPipelines", e, 0))?;
        Ok(Pipeline { ctx: ctx.clone(), pipeline: pipelines[0] })
    }
}

impl Drop for Pipeline {
    fn drop(&mut self) {
        // SAFETY: no pending submission uses the pipeline.
        unsafe { self.ctx.device.destroy_pipeline(self.pipeline, None) };
    }
}

/// Timestamp queries around the passes of one batch.
pub struct TimestampPool {
    ctx: Arc<GpuContext>,
    pub(crate) pool: vk::QueryPool,
    pub count: u32,
}

impl TimestampPool {
    pub fn new(ctx: &Arc<GpuContext>, count: u32) -> Result<Self, GpuError> {
        let info = vk::QueryPoolCreateInfo::default().query_type(vk::QueryType::TIMESTAMP).query_count(count);
        // SAFETY: valid create info; destroyed in Drop.
        let pool = unsafe { ctx.device.create_query_pool(&info, None) }.call("vkCreateQueryPool")?;
        Ok(TimestampPool { ctx: ctx.clone(), pool, count })
    }

    /// Milliseconds between consecutive timestamps, after the batch's fence was waited for.
    pub fn intervals_ms(&self) -> Result<Vec<f64>, GpuError> {
        let mut ticks = vec![0u64; self.count as usize];
        // SAFETY: every query was written by the waited-for submission.
        unsafe {
            self.ctx.device.get_query_pool_results(
                self.pool,
                0,
                &mut ticks,
                vk::QueryResultFlags::TYPE_64 | vk::QueryResultFlags::WAIT,
            )
        }
        .call("vkGetQueryPoolResults")?;
        let period = self.ctx.info.timestamp_period_ns as f64 * 1e-6;
        Ok(ticks.windows(2).map(|w| w[1].saturating_sub(w[0]) as f64 * period).collect())
    }
}

impl Drop for TimestampPool {
    fn drop(&mut self) {
        // SAFETY: no pending submission uses the pool.
        unsafe { self.ctx.device.destroy_query_pool(self.pool, None) };
    }
}
