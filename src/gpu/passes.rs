//! The passes of a batch, recorded into its command buffer: uploads, the layered visibility
//! pass, the reduction (pixel pass, face pass, finalize), thumbnails, and the readback copies,
//! with the barriers between them.

use std::sync::{Arc, OnceLock};

use ash::vk;
use vk::{AccessFlags2 as A, ImageLayout as L, PipelineStageFlags2 as S};

use super::batch::{BatchSlot, UploadedBatch, VisibilityTarget, TIMESTAMPS};
use super::descriptors::DescriptorPass;
use super::pipelines::{created, AnalysisBindings, Pipeline};
use super::shader_variants::{self, FINALIZE, THUMBNAIL};
use super::sync::{
    compute_to_compute, compute_to_copy, gpu_to_host, image_transition, memory_barrier, record_barriers,
    transfers_to_readers,
};
use super::Readback;
use super::{GpuContext, GpuError, ReductionStrategy};
use crate::analysis::abi::{
    id_row_pixels, DrawCommand, ReducePush, ThumbnailPush, FACE_PASS_WORDS, GROUP_WIDTH, PACKED_TALLY_MAX_RESOLUTION,
    THUMBNAIL_GROUP,
};
use crate::analysis::attributes::Variant;
use crate::analysis::descriptors::ShapeDescriptors;

/// The two pipelines of a reduction: per pixel, then per face.
struct ReductionPipelines {
    pixels: Pipeline,
    faces: Pipeline,
}

/// The pipelines of every pass and the one descriptor layout they share. Each pipeline is
/// created the first time a batch needs it ([`created`]): creating pipelines is most of a small
/// command's start-up on a CPU driver, and no command uses them all (`attrs` never renders a
/// thumbnail, the explorer's thumbnails reduce nothing, large resolutions need the unpacked
/// reduction).
pub struct Passes {
    // Pipelines go before the layout they were built with.
    thumbnail: OnceLock<Pipeline>,
    finalize: OnceLock<Pipeline>,
    /// The reduction (pixel and face passes); for the face-runs strategies built with packed
    /// tallies, which hold up to `PACKED_TALLY_MAX_RESOLUTION`.
    reduce: OnceLock<ReductionPipelines>,
    /// The face-runs strategies' unpacked reduction, for larger resolutions.
    reduce_unpacked: OnceLock<ReductionPipelines>,
    visibility: OnceLock<Pipeline>,
    strategy: ReductionStrategy,
    /// The shape-descriptor pass, unless the engine computes none.
    pub descriptors: Option<DescriptorPass>,
    pub bindings: AnalysisBindings,
    ctx: Arc<GpuContext>,
}

impl Passes {
    pub fn new(
        ctx: &Arc<GpuContext>,
        strategy: ReductionStrategy,
        descriptors: ShapeDescriptors,
    ) -> Result<Self, GpuError> {
        let bindings = AnalysisBindings::new(ctx)?;
        let descriptors =
            (!descriptors.is_none()).then(|| DescriptorPass::new(ctx, &bindings, strategy, descriptors)).transpose()?;
        Ok(Passes {
            descriptors,
            thumbnail: OnceLock::new(),
            finalize: OnceLock::new(),
            reduce: OnceLock::new(),
            reduce_unpacked: OnceLock::new(),
            visibility: OnceLock::new(),
            strategy,
            bindings,
            ctx: ctx.clone(),
        })
    }

    /// The reduction for a batch at `resolution`: packed tallies hold up to
    /// `PACKED_TALLY_MAX_RESOLUTION`; above it the face-runs strategies need the unpacked one.
    fn reduction(&self, resolution: u32) -> Result<&ReductionPipelines, GpuError> {
        let packed = resolution <= PACKED_TALLY_MAX_RESOLUTION || !self.strategy.uses_face_tallies();
        let cell = if packed { &self.reduce } else { &self.reduce_unpacked };
        created(&self.ctx, cell, || {
            let [pixels, faces] = self.strategy.shaders().passes(packed);
            Ok(ReductionPipelines {
                faces: Pipeline::compute(&self.ctx, &self.bindings, &faces)?,
                pixels: Pipeline::compute(&self.ctx, &self.bindings, &pixels)?,
            })
        })
    }

    fn compute_pipeline<'a>(&self, cell: &'a OnceLock<Pipeline>, file: &'static str) -> Result<&'a Pipeline, GpuError> {
        created(&self.ctx, cell, || {
            Pipeline::compute(&self.ctx, &self.bindings, &shader_variants::Variant::plain(file))
        })
    }

    fn visibility(&self) -> Result<&Pipeline, GpuError> {
        created(&self.ctx, &self.visibility, || Pipeline::visibility(&self.ctx, &self.bindings))
    }

    /// Points the slot's descriptor set at an uploaded batch.
    pub fn bind(&self, slot: &BatchSlot, up: &UploadedBatch) -> Result<(), GpuError> {
        let target = slot.target.as_ref().ok_or(GpuError::TargetMissing)?;
        self.bindings.update(slot.set, &up.bindings, target.ids.view, &up.texel_bindings);
        Ok(())
    }

    /// Records a whole analysis batch: uploads and zero fills, raster, reduction (unless the
    /// readback skips it), finalize, the descriptor pass, the images shaded from the layers (if
    /// the batch has any), the readback copies, with timestamps between the passes.
    pub fn record_analysis(
        &self,
        slot: &BatchSlot,
        cmd: vk::CommandBuffer,
        up: &UploadedBatch,
        variant: Variant,
        readback: Readback,
    ) -> Result<(), GpuError> {
        let d = &self.ctx.device;
        let target = slot.target.as_ref().ok_or(GpuError::TargetMissing)?;
        let qp = slot.timestamps.pool;
        let push = ReducePush {
            resolution: up.resolution,
            job_count: up.layers,
            variant: variant.code(),
            id_row_texels: up.id_row_texels,
            id_layer_texels: up.id_layer_texels,
            reserved: [0; 3],
        };
        // SAFETY: `cmd` is recording; every handle used belongs to the slot, which keeps it
        // alive until the submission was waited for; the barriers order every write before its
        // reads (checked by the synchronisation validation the tests run under).
        unsafe {
            d.cmd_reset_query_pool(cmd, qp, 0, TIMESTAMPS);
            // NONE: written as soon as the command is reached, before any of the batch's work.
            d.cmd_write_timestamp2(cmd, S::NONE, qp, 0);
            slot.record_uploads(cmd, &up.upload_bytes);
            d.cmd_fill_buffer(cmd, up.counter_buffer, 0, up.counter_bytes, 0);
            d.cmd_fill_buffer(cmd, up.bits_buffer, 0, up.bits_bytes, 0);
        }
        let descriptors = self.descriptors.as_ref().filter(|_| readback.reduces_on_gpu());
        if let Some(pass) = descriptors {
            pass.record_setup(&slot.descriptors, cmd);
        }
        self.record_visibility(slot, target, cmd, up, self.visibility()?);
        // Batches that only render (thumbnails, the CPU reference's layers) need no reduction.
        let reduce = readback.reduces_on_gpu();
        let reduction = reduce.then(|| self.reduction(up.resolution)).transpose()?;
        let finalize = reduce.then(|| self.compute_pipeline(&self.finalize, FINALIZE)).transpose()?;
        // SAFETY: as above.
        unsafe {
            d.cmd_write_timestamp2(cmd, S::COLOR_ATTACHMENT_OUTPUT, qp, 1);
            // Where the ids are when the images and the readback copies start: in GENERAL for
            // the compute passes, or already a transfer source after the linear copy.
            let mut ids_are_transfer_source = if let Some(ids) = up.ids_buffer {
                record_ids_copy(d, cmd, target, ids, up);
                true
            } else {
                // Ids read in place are read through another resource (the texel view and the
                // descriptor pass's storage binding of the buffer over them): a global barrier
                // makes the raster pass's writes visible to those reads too.
                let through_alias = target.ids_in_place.as_ref().map(|_| {
                    memory_barrier(
                        S::COLOR_ATTACHMENT_OUTPUT,
                        A::COLOR_ATTACHMENT_WRITE,
                        S::COMPUTE_SHADER,
                        A::SHADER_SAMPLED_READ | A::SHADER_STORAGE_READ,
                    )
                });
                record_barriers(d, cmd, through_alias.as_slice(), &[ids_for_compute(target)]);
                false
            };
            if let Some(reduction) = reduction {
                // Zeroing the tallies is part of the reduction's cost, so it is timed with it.
                if up.zero_tally_bytes != 0 {
                    d.cmd_fill_buffer(cmd, up.tally_buffer, 0, up.zero_tally_bytes, 0);
                    record_barriers(d, cmd, &[transfers_to_readers()], &[]);
                }
                self.bind_compute(cmd, slot.set, bytemuck::bytes_of(&push));
                d.cmd_bind_pipeline(cmd, vk::PipelineBindPoint::COMPUTE, reduction.pixels.pipeline);
                let [gx, gy, gz] = self.strategy.pixel_dispatch(up.resolution, up.layers);
                d.cmd_dispatch(cmd, gx, gy, gz);
                record_barriers(d, cmd, &[compute_to_compute()], &[]);
                d.cmd_bind_pipeline(cmd, vk::PipelineBindPoint::COMPUTE, reduction.faces.pipeline);
                let words = up.records.iter().map(|r| r.face_count.div_ceil(32)).max().unwrap_or(0);
                d.cmd_dispatch(cmd, up.layers, words.div_ceil(FACE_PASS_WORDS).max(1), 1);
            }
            d.cmd_write_timestamp2(cmd, S::COMPUTE_SHADER, qp, 2);
            if let Some(finalize) = finalize {
                record_barriers(d, cmd, &[compute_to_compute()], &[]);
                d.cmd_bind_pipeline(cmd, vk::PipelineBindPoint::COMPUTE, finalize.pipeline);
                d.cmd_dispatch(cmd, up.layers.div_ceil(GROUP_WIDTH), 1, 1);
            }
            d.cmd_write_timestamp2(cmd, S::COMPUTE_SHADER, qp, 3);
            // The descriptor pass reads the ids and the attribute counters, made readable to
            // compute shaders by the barriers before the reduction and before finalize.
            if let Some(pass) = descriptors {
                pass.record(slot.set, &slot.descriptors, cmd, &push)?;
            }
            d.cmd_write_timestamp2(cmd, S::COMPUTE_SHADER, qp, 4);
            if let Some(images) = up.images {
                // The thumbnail shader reads the image; after the linear copy it is a transfer
                // source, and goes back to GENERAL once the copy has read it.
                if std::mem::take(&mut ids_are_transfer_source) {
                    let to_compute = image_transition(
                        target.ids.image,
                        target.ids.range(),
                        (S::COPY, A::TRANSFER_READ, L::TRANSFER_SRC_OPTIMAL),
                        (S::COMPUTE_SHADER, A::SHADER_STORAGE_READ, L::GENERAL),
                    );
                    record_barriers(d, cmd, &[], &[to_compute]);
                }
                self.record_image_pass(cmd, slot.set, images)?;
            }
            d.cmd_write_timestamp2(cmd, S::COMPUTE_SHADER, qp, 5);

            let layer_copy = (readback.copies_layers() && !ids_are_transfer_source).then(|| {
                image_transition(
                    target.ids.image,
                    target.ids.range(),
                    (S::COMPUTE_SHADER, A::SHADER_STORAGE_READ, L::GENERAL),
                    (S::COPY, A::TRANSFER_READ, L::TRANSFER_SRC_OPTIMAL),
                )
            });
            record_barriers(d, cmd, &[compute_to_copy()], layer_copy.as_slice());
            if reduce {
                slot.vectors.record_readback(cmd, up.vector_bytes);
            }
            if let Some(pass) = descriptors {
                pass.record_readback(&slot.descriptors, cmd, readback);
            }
            if readback == Readback::Everything {
                if let Some(copy) = &slot.counters_readback.buffer {
                    let region = [vk::BufferCopy { src_offset: 0, dst_offset: 0, size: up.counter_bytes }];
                    d.cmd_copy_buffer(cmd, up.counter_buffer, copy.handle(), &region);
                }
            }
            if let (true, Some(dst)) = (readback.copies_layers(), &slot.layers_readback.buffer) {
                let region = [layers_region(up)];
                d.cmd_copy_image_to_buffer(cmd, target.ids.image, L::TRANSFER_SRC_OPTIMAL, dst.handle(), &region);
            }
            if up.images.is_some() {
                slot.thumbnail_pixels.record_readback(cmd, up.thumbnail_bytes);
            }
            d.cmd_write_timestamp2(cmd, S::COPY, qp, 6);
            record_barriers(d, cmd, &[gpu_to_host()], &[]);
        }
        Ok(())
    }

    /// Records a thumbnail batch: uploads, raster at the supersampled size, the shading pass
    /// and the pixels' readback copy.
    pub fn record_thumbnails(
        &self,
        slot: &BatchSlot,
        cmd: vk::CommandBuffer,
        up: &UploadedBatch,
    ) -> Result<(), GpuError> {
        let d = &self.ctx.device;
        let target = slot.target.as_ref().ok_or(GpuError::TargetMissing)?;
        let images = up.images.ok_or(GpuError::BufferMissing("thumbnail pixels"))?;
        slot.record_uploads(cmd, &up.upload_bytes);
        self.record_visibility(slot, target, cmd, up, self.visibility()?);
        record_barriers(d, cmd, &[], &[ids_for_compute(target)]);
        self.record_image_pass(cmd, slot.set, images)?;
        record_barriers(d, cmd, &[compute_to_copy()], &[]);
        slot.thumbnail_pixels.record_readback(cmd, up.thumbnail_bytes);
        record_barriers(d, cmd, &[gpu_to_host()], &[]);
        Ok(())
    }

    /// The shading pass: images of `push.size`² from the layers, into the thumbnail pixels. The
    /// ids must be in GENERAL and readable by compute shaders.
    fn record_image_pass(
        &self,
        cmd: vk::CommandBuffer,
        set: vk::DescriptorSet,
        push: ThumbnailPush,
    ) -> Result<(), GpuError> {
        let thumbnail = self.compute_pipeline(&self.thumbnail, THUMBNAIL)?;
        self.bind_compute(cmd, set, bytemuck::bytes_of(&push));
        let groups = push.size.div_ceil(THUMBNAIL_GROUP);
        // SAFETY: `cmd` is recording; the pipeline is the engine's and outlives the submission.
        unsafe {
            self.ctx.device.cmd_bind_pipeline(cmd, vk::PipelineBindPoint::COMPUTE, thumbnail.pipeline);
            self.ctx.device.cmd_dispatch(cmd, groups, groups, push.job_count);
        }
        Ok(())
    }

    /// Binds `set` and the push constants for the compute passes that follow on `cmd`.
    fn bind_compute(&self, cmd: vk::CommandBuffer, set: vk::DescriptorSet, push: &[u8]) {
        let d = &self.ctx.device;
        let layout = self.bindings.pipeline_layout;
        // SAFETY: `cmd` is recording; the set and layout are live; `push` fits the layout's one
        // push-constant range (both push structs are 16 bytes, asserted in abi.rs).
        unsafe {
            d.cmd_bind_descriptor_sets(cmd, vk::PipelineBindPoint::COMPUTE, layout, 0, &[set], &[]);
            d.cmd_push_constants(cmd, layout, vk::ShaderStageFlags::COMPUTE, 0, push);
        }
    }

    /// The layered visibility pass of an uploaded batch: the copies and fills recorded before
    /// it made visible to its reads, every layer cleared, one indirect multi-draw over all
    /// jobs (instance index = job = layer), depth-tested.
    fn record_visibility(
        &self,
        slot: &BatchSlot,
        target: &VisibilityTarget,
        cmd: vk::CommandBuffer,
        up: &UploadedBatch,
        visibility: &Pipeline,
    ) {
        let d = &self.ctx.device;
        // The previous batch of this slot finished before its fence was waited for, so the old
        // contents are discarded (UNDEFINED) and only an execution dependency is needed.
        let to_attachments = [
            image_transition(
                target.ids.image,
                target.ids.range(),
                (S::COMPUTE_SHADER | S::COPY, A::NONE, L::UNDEFINED),
                (S::COLOR_ATTACHMENT_OUTPUT, A::COLOR_ATTACHMENT_WRITE, target.id_layout()),
            ),
            image_transition(
                target.depth.image,
                target.depth.range(),
                (S::LATE_FRAGMENT_TESTS, A::NONE, L::UNDEFINED),
                (
                    S::EARLY_FRAGMENT_TESTS | S::LATE_FRAGMENT_TESTS,
                    A::DEPTH_STENCIL_ATTACHMENT_WRITE | A::DEPTH_STENCIL_ATTACHMENT_READ,
                    L::DEPTH_ATTACHMENT_OPTIMAL,
                ),
            ),
        ];
        record_barriers(d, cmd, &[transfers_to_readers()], &to_attachments);
        let color = [vk::RenderingAttachmentInfo::default()
            .image_view(target.ids.view)
            .image_layout(target.id_layout())
            .load_op(vk::AttachmentLoadOp::CLEAR)
            .store_op(vk::AttachmentStoreOp::STORE)
            .clear_value(vk::ClearValue { color: vk::ClearColorValue { uint32: [0; 4] } })];
        let depth = vk::RenderingAttachmentInfo::default()
            .image_view(target.depth.view)
            .image_layout(L::DEPTH_ATTACHMENT_OPTIMAL)
            .load_op(vk::AttachmentLoadOp::CLEAR)
            .store_op(vk::AttachmentStoreOp::DONT_CARE)
            .clear_value(vk::ClearValue { depth_stencil: vk::ClearDepthStencilValue { depth: 1.0, stencil: 0 } });
        let extent = vk::Extent2D { width: up.resolution, height: up.resolution };
        // Only this batch's layers are rendered; the barriers above and below still move every
        // layer of the target, so the whole view the reduction binds is in one layout.
        let rendering = vk::RenderingInfo::default()
            .render_area(vk::Rect2D { offset: vk::Offset2D::default(), extent })
            .layer_count(up.layers)
            .color_attachments(&color)
            .depth_attachment(&depth);
        let viewport = vk::Viewport {
            x: 0.0,
            y: 0.0,
            width: up.resolution as f32,
            height: up.resolution as f32,
            min_depth: 0.0,
            max_depth: 1.0,
        };
        // SAFETY: `cmd` is recording; the target, set and buffers are owned by the slot and
        // outlive the submission.
        unsafe {
            d.cmd_begin_rendering(cmd, &rendering);
            d.cmd_bind_pipeline(cmd, vk::PipelineBindPoint::GRAPHICS, visibility.pipeline);
            d.cmd_set_viewport(cmd, 0, &[viewport]);
            d.cmd_set_scissor(cmd, 0, &[vk::Rect2D { offset: vk::Offset2D::default(), extent }]);
            d.cmd_bind_descriptor_sets(
                cmd,
                vk::PipelineBindPoint::GRAPHICS,
                self.bindings.pipeline_layout,
                0,
                &[slot.set],
                &[],
            );
            d.cmd_bind_vertex_buffers(cmd, 0, &[up.vertex_buffer], &[0]);
            d.cmd_bind_index_buffer(cmd, up.index_buffer, 0, vk::IndexType::UINT32);
            d.cmd_draw_indexed_indirect(cmd, up.draw_buffer, 0, up.layers, std::mem::size_of::<DrawCommand>() as u32);
            d.cmd_end_rendering(cmd);
        }
    }
}

/// Copies every layer of the batch's ids into the linear buffer the buffer strategies read
/// (rows padded to whole four-pixel texels), leaving the image as a transfer source.
fn record_ids_copy(
    d: &ash::Device,
    cmd: vk::CommandBuffer,
    target: &VisibilityTarget,
    ids: vk::Buffer,
    up: &UploadedBatch,
) {
    let to_copy = image_transition(
        target.ids.image,
        target.ids.range(),
        (S::COLOR_ATTACHMENT_OUTPUT, A::COLOR_ATTACHMENT_WRITE, target.id_layout()),
        (S::COPY, A::TRANSFER_READ, L::TRANSFER_SRC_OPTIMAL),
    );
    record_barriers(d, cmd, &[], &[to_copy]);
    let region = [layers_region(up).buffer_row_length(id_row_pixels(up.resolution))];
    // SAFETY: `cmd` is recording; the image is a transfer source (barrier above) and the buffer
    // holds `up.layers` layers of R padded rows (sized by the batch upload).
    unsafe { d.cmd_copy_image_to_buffer(cmd, target.ids.image, L::TRANSFER_SRC_OPTIMAL, ids, &region) };
    let to_compute =
        memory_barrier(S::COPY, A::TRANSFER_WRITE, S::COMPUTE_SHADER, A::SHADER_STORAGE_READ | A::SHADER_SAMPLED_READ);
    record_barriers(d, cmd, &[to_compute], &[]);
}

/// The first `up.layers` layers of the ids as one tightly packed buffer region.
fn layers_region(up: &UploadedBatch) -> vk::BufferImageCopy {
    vk::BufferImageCopy::default()
        .image_subresource(
            vk::ImageSubresourceLayers::default()
                .aspect_mask(vk::ImageAspectFlags::COLOR)
                .mip_level(0)
                .base_array_layer(0)
                .layer_count(up.layers),
        )
        .image_extent(vk::Extent3D { width: up.resolution, height: up.resolution, depth: 1 })
}

/// The visibility ids, written by the raster pass, made readable by compute shaders.
fn ids_for_compute(target: &VisibilityTarget) -> vk::ImageMemoryBarrier2<'static> {
    image_transition(
        target.ids.image,
        target.ids.range(),
        (S::COLOR_ATTACHMENT_OUTPUT, A::COLOR_ATTACHMENT_WRITE, target.id_layout()),
        (S::COMPUTE_SHADER, A::SHADER_STORAGE_READ, L::GENERAL),
    )
}
