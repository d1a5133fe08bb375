//! Synchronisation: command submission with a fence that is waited for with a timeout, and the
//! barriers between the passes.
//!
//! Every pass of a batch is recorded into one command buffer, so the barriers here are all a
//! concurrent GPU needs: lavapipe runs commands in order and would forgive a missing one, the
//! synchronisation validation layer that the tests run under does not.

use std::sync::Arc;
use std::time::Duration;

use ash::vk;

use super::{GpuContext, GpuError, VkCall};

/// A command pool with one primary command buffer and a fence, for record → submit → wait.
pub struct Submission {
    ctx: Arc<GpuContext>,
    pool: vk::CommandPool,
    pub(crate) cmd: vk::CommandBuffer,
    fence: vk::Fence,
    /// Submitted and not yet successfully waited for: the GPU may still use what it references.
    in_flight: bool,
}

impl Submission {
    pub fn new(ctx: &Arc<GpuContext>) -> Result<Self, GpuError> {
        let device = &ctx.device;
        // SAFETY: valid create infos; cleaned up here on failure, in Drop otherwise.
        unsafe {
            let pool = device
                .create_command_pool(
                    &vk::CommandPoolCreateInfo::default()
                        .queue_family_index(ctx.queue_family)
                        .flags(vk::CommandPoolCreateFlags::TRANSIENT),
                    None,
                )
                .call("vkCreateCommandPool")?;
            let alloc = vk::CommandBufferAllocateInfo::default()
                .command_pool(pool)
                .level(vk::CommandBufferLevel::PRIMARY)
                .command_buffer_count(1);
            let cmd = match device.allocate_command_buffers(&alloc).call("vkAllocateCommandBuffers") {
                Ok(c) => c[0],
                Err(e) => {
                    device.destroy_command_pool(pool, None);
                    return Err(e);
                }
            };
            let fence = match device.create_fence(&vk::FenceCreateInfo::default(), None).call("vkCreateFence") {
                Ok(f) => f,
                Err(e) => {
                    device.destroy_command_pool(pool, None);
                    return Err(e);
                }
            };
            Ok(Submission { ctx: ctx.clone(), pool, cmd, fence, in_flight: false })
        }
    }

    /// Whether the last submission has not been waited for successfully.
    pub fn in_flight(&self) -> bool {
        self.in_flight
    }

    /// Resets the pool (its one command buffer with it) and begins recording.
    pub fn begin(&mut self) -> Result<vk::CommandBuffer, GpuError> {
        assert!(!self.in_flight, "a command buffer was re-recorded while the GPU may still run it");
        // SAFETY: the previous submission of this buffer was waited for (checked above).
        unsafe {
            self.ctx
                .device
                .reset_command_pool(self.pool, vk::CommandPoolResetFlags::empty())
                .call("vkResetCommandPool")?;
            self.ctx
                .device
                .begin_command_buffer(
                    self.cmd,
                    &vk::CommandBufferBeginInfo::default().flags(vk::CommandBufferUsageFlags::ONE_TIME_SUBMIT),
                )
                .call("vkBeginCommandBuffer")?;
        }
        Ok(self.cmd)
    }

    /// Ends recording and submits; the fence signals when the GPU is done.
    pub fn submit(&mut self) -> Result<(), GpuError> {
        // SAFETY: the buffer is in the recording state (begin was called).
        unsafe { self.ctx.device.end_command_buffer(self.cmd) }.call("vkEndCommandBuffer")?;
        let cmds = [self.cmd];
        let submit = [vk::SubmitInfo::default().command_buffers(&cmds)];
        self.ctx.submit(&submit, self.fence)?;
        self.in_flight = true;
        Ok(())
    }

    /// Waits at most `timeout` for the last submission and re-arms the fence. On failure (a
    /// timeout, a lost device) the submission stays in flight: nothing it uses may be freed.
    pub fn wait(&mut self, timeout: Duration) -> Result<(), GpuError> {
        if !self.in_flight {
            return Ok(());
        }
        let nanos = u64::try_from(timeout.as_nanos()).unwrap_or(u64::MAX);
        // SAFETY: the fence belongs to this device and was passed to the last `submit`.
        match unsafe { self.ctx.device.wait_for_fences(&[self.fence], true, nanos) } {
            Ok(()) => {}
            Err(vk::Result::TIMEOUT) => return Err(GpuError::Timeout { seconds: timeout.as_secs_f64() }),
            Err(e) => return Err(GpuError::from_vk("vkWaitForFences", e, 0)),
        }
        // SAFETY: the fence is signalled and no submission uses it any more.
        unsafe { self.ctx.device.reset_fences(&[self.fence]) }.call("vkResetFences")?;
        self.in_flight = false;
        Ok(())
    }
}

impl Drop for Submission {
    fn drop(&mut self) {
        if self.in_flight {
            // The owner could not wait for this submission (AttributeEngine's Drop leaks such a
            // slot instead of dropping it). Only a fence already signalled lets the pool go;
            // otherwise the pool, the fence and one reference to the context (so the device is
            // never destroyed under the running work) are leaked: waiting here could block
            // forever on a hung GPU.
            // SAFETY: the fence belongs to this device.
            if unsafe { self.ctx.device.get_fence_status(self.fence) } != Ok(true) {
                std::mem::forget(self.ctx.clone());
                return;
            }
        }
        // SAFETY: no submission of this pool is pending any more.
        unsafe {
            self.ctx.device.destroy_fence(self.fence, None);
            self.ctx.device.destroy_command_pool(self.pool, None);
        }
    }
}

/// A global memory dependency.
pub fn memory_barrier(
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

/// Records `barriers` (memory) and `images` (layout transitions) as one dependency.
pub fn record_barriers(
    device: &ash::Device,
    cmd: vk::CommandBuffer,
    barriers: &[vk::MemoryBarrier2],
    images: &[vk::ImageMemoryBarrier2],
) {
    if barriers.is_empty() && images.is_empty() {
        return;
    }
    // SAFETY: `cmd` is recording; the barrier structs reference live images of the caller.
    unsafe {
        device.cmd_pipeline_barrier2(
            cmd,
            &vk::DependencyInfo::default().memory_barriers(barriers).image_memory_barriers(images),
        )
    };
}

/// Staging copies and zero fills (transfer writes) before every GPU stage that reads or
/// atomically updates what they wrote: vertex input, indices, indirect draws, shaders.
pub fn transfers_to_readers() -> vk::MemoryBarrier2<'static> {
    memory_barrier(
        vk::PipelineStageFlags2::ALL_TRANSFER,
        vk::AccessFlags2::TRANSFER_WRITE,
        vk::PipelineStageFlags2::VERTEX_ATTRIBUTE_INPUT
            | vk::PipelineStageFlags2::INDEX_INPUT
            | vk::PipelineStageFlags2::DRAW_INDIRECT
            | vk::PipelineStageFlags2::VERTEX_SHADER
            | vk::PipelineStageFlags2::COMPUTE_SHADER,
        vk::AccessFlags2::VERTEX_ATTRIBUTE_READ
            | vk::AccessFlags2::INDEX_READ
            | vk::AccessFlags2::INDIRECT_COMMAND_READ
            | vk::AccessFlags2::SHADER_STORAGE_READ
            | vk::AccessFlags2::SHADER_STORAGE_WRITE
            | vk::AccessFlags2::SHADER_SAMPLED_READ,
    )
}

/// One compute pass's storage writes before the next pass's reads (as storage or texel
/// buffers) and writes.
pub fn compute_to_compute() -> vk::MemoryBarrier2<'static> {
    memory_barrier(
        vk::PipelineStageFlags2::COMPUTE_SHADER,
        vk::AccessFlags2::SHADER_STORAGE_WRITE,
        vk::PipelineStageFlags2::COMPUTE_SHADER,
        vk::AccessFlags2::SHADER_STORAGE_READ
            | vk::AccessFlags2::SHADER_STORAGE_WRITE
            | vk::AccessFlags2::SHADER_SAMPLED_READ,
    )
}

/// Compute results before the copies into staging buffers.
pub fn compute_to_copy() -> vk::MemoryBarrier2<'static> {
    memory_barrier(
        vk::PipelineStageFlags2::COMPUTE_SHADER,
        vk::AccessFlags2::SHADER_STORAGE_WRITE,
        vk::PipelineStageFlags2::COPY,
        vk::AccessFlags2::TRANSFER_READ,
    )
}

/// Everything the GPU wrote for the host (shader writes into mapped buffers, copies into
/// staging buffers) before the host reads it after the fence.
pub fn gpu_to_host() -> vk::MemoryBarrier2<'static> {
    memory_barrier(
        vk::PipelineStageFlags2::COMPUTE_SHADER | vk::PipelineStageFlags2::COPY,
        vk::AccessFlags2::SHADER_STORAGE_WRITE | vk::AccessFlags2::TRANSFER_WRITE,
        vk::PipelineStageFlags2::HOST,
        vk::AccessFlags2::HOST_READ,
    )
}

/// A layout transition of every layer of `image`.
pub fn image_transition(
    image: vk::Image,
    range: vk::ImageSubresourceRange,
    (src_stage, src_access, old): (vk::PipelineStageFlags2, vk::AccessFlags2, vk::ImageLayout),
    (dst_stage, dst_access, new): (vk::PipelineStageFlags2, vk::AccessFlags2, vk::ImageLayout),
) -> vk::ImageMemoryBarrier2<'static> {
    vk::ImageMemoryBarrier2::default()
        .src_stage_mask(src_stage)
        .src_access_mask(src_access)
        .dst_stage_mask(dst_stage)
        .dst_access_mask(dst_access)
        .old_layout(old)
        .new_layout(new)
        .image(image)
        .subresource_range(range)
}
