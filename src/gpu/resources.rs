//! Owners of buffers and images with their memory. Each holds an `Arc<GpuContext>` so the device
//! outlives it, and destroys its objects in `Drop`, in reverse creation order.
//!
//! Where a buffer's memory lives is decided by [`super::memory::place`] from what the buffer is
//! for ([`MemoryUse`]) and the device's memory table. A buffer the host writes or reads is
//! either mapped itself (lavapipe, integrated GPUs, resizable BAR) or a device-local buffer with
//! a host-side staging twin: the caller records the copy between them into the batch's command
//! buffer ([`Buffer::record_upload`], [`Buffer::record_readback`]).

use std::sync::Arc;

use ash::vk;

use super::allocator::Allocation;
use super::memory::MemoryUse;
use super::{GpuContext, GpuError, VkCall};

/// One `VkBuffer` with its own memory, mapped for its whole lifetime when the placement says so.
struct RawBuffer {
    ctx: Arc<GpuContext>,
    buffer: vk::Buffer,
    /// Its memory: a range of a shared block or memory of its own (see `allocator`).
    memory: Allocation,
    coherent: bool,
    size: u64,
}

impl RawBuffer {
    /// The buffer, placed from its own memory requirements, and the use of the staging twin that
    /// placement needs (see [`super::memory::place_buffer`]).
    fn new(
        ctx: &Arc<GpuContext>,
        size: u64,
        usage: vk::BufferUsageFlags,
        use_: MemoryUse,
    ) -> Result<(Self, Option<MemoryUse>), GpuError> {
        let info = vk::BufferCreateInfo::default().size(size).usage(usage).sharing_mode(vk::SharingMode::EXCLUSIVE);
        let device = &ctx.device;
        // SAFETY: valid create info; the buffer is destroyed in Drop (or below on failure).
        let buffer = unsafe { device.create_buffer(&info, None) }.call("vkCreateBuffer")?;
        // SAFETY: `buffer` is a live buffer of this device.
        let requirements = unsafe { device.get_buffer_memory_requirements(buffer) };
        let allocate = || -> Result<(Allocation, bool, Option<MemoryUse>), GpuError> {
            let placement = ctx.place_buffer(use_, requirements.size, requirements.memory_type_bits)?;
            let memory =
                ctx.allocate_buffer_memory(requirements, placement.device.memory_type, placement.device.mapped)?;
            // SAFETY: memory of a type the buffer allows, at an offset aligned to its
            // requirements, not bound to anything else.
            match unsafe { device.bind_buffer_memory(buffer, memory.memory, memory.offset) }.call("vkBindBufferMemory")
            {
                Ok(()) => Ok((memory, placement.device.coherent, placement.staging)),
                Err(e) => {
                    ctx.release_buffer_memory(&memory);
                    Err(e)
                }
            }
        };
        match allocate() {
            Ok((memory, coherent, staging)) => {
                Ok((RawBuffer { ctx: ctx.clone(), buffer, memory, coherent, size }, staging))
            }
            Err(e) => {
                // SAFETY: the buffer was never used.
                unsafe { device.destroy_buffer(buffer, None) };
                Err(e)
            }
        }
    }

    /// The mapped range of bytes [offset, offset + len) as Vulkan needs it for flushes and
    /// invalidations of non-coherent memory.
    fn mapped_range(&self, offset: u64, len: u64) -> vk::MappedMemoryRange<'static> {
        // Offsets are the memory object's: the buffer's own offset in its block added. The
        // allocator aligns sub-allocations in mapped blocks to the atom, so the rounded range
        // stays inside this buffer's share of the block.
        let (offset, size) = super::memory::non_coherent_range(
            self.memory.offset + offset,
            len,
            self.memory.memory_size,
            self.ctx.info.non_coherent_atom_size,
        );
        vk::MappedMemoryRange::default().memory(self.memory.memory).offset(offset).size(size)
    }

    fn write(&mut self, offset: u64, bytes: &[u8]) -> Result<(), GpuError> {
        assert!(!self.memory.mapped.is_null(), "write to a buffer that is not host-visible");
        assert!(offset + bytes.len() as u64 <= self.size, "write past the end of a buffer");
        // SAFETY: the range lies inside the mapping (checked above) and `&mut self` excludes
        // other host access; the GPU does not use the buffer (its last batch was waited for).
        unsafe { std::ptr::copy_nonoverlapping(bytes.as_ptr(), self.memory.mapped.add(offset as usize), bytes.len()) };
        if !self.coherent && !bytes.is_empty() {
            // SAFETY: the range is inside the mapped allocation and aligned by `mapped_range`.
            unsafe { self.ctx.device.flush_mapped_memory_ranges(&[self.mapped_range(offset, bytes.len() as u64)]) }
                .call("vkFlushMappedMemoryRanges")?;
        }
        Ok(())
    }

    fn read<T: bytemuck::Pod>(&self, len: usize) -> Result<Vec<T>, GpuError> {
        let bytes = len * std::mem::size_of::<T>();
        assert!(!self.memory.mapped.is_null(), "read from a buffer that is not host-visible");
        assert!(bytes as u64 <= self.size, "read past the end of a buffer");
        if !self.coherent && bytes != 0 {
            // SAFETY: the range is inside the mapped allocation and aligned by `mapped_range`.
            unsafe { self.ctx.device.invalidate_mapped_memory_ranges(&[self.mapped_range(0, bytes as u64)]) }
                .call("vkInvalidateMappedMemoryRanges")?;
        }
        let mut out = vec![T::zeroed(); len];
        // SAFETY: the range lies inside the mapping; the GPU finished writing it before the fence
        // the caller waited on, and the invalidate above made non-coherent writes visible.
        unsafe { std::ptr::copy_nonoverlapping(self.memory.mapped, out.as_mut_ptr() as *mut u8, bytes) };
        Ok(out)
    }
}

impl Drop for RawBuffer {
    fn drop(&mut self) {
        // SAFETY: the owner waited for all work using this buffer; the buffer goes before the
        // memory bound to it.
        unsafe { self.ctx.device.destroy_buffer(self.buffer, None) };
        self.ctx.release_buffer_memory(&self.memory);
    }
}

/// A buffer as the passes see it: one `VkBuffer` the GPU uses, and, where the device's memory
/// model needs it, a staging twin the host writes or reads.
pub struct Buffer {
    // The staging twin goes first: it is the younger of the two.
    staging: Option<RawBuffer>,
    device: RawBuffer,
    pub size: u64,
}

// SAFETY: the mapped pointers are only dereferenced through `&mut self` / `&self` methods, so the
// usual borrow rules serialise host access; Vulkan handles may move between threads.
unsafe impl Send for Buffer {}

impl Buffer {
    pub fn new(
        ctx: &Arc<GpuContext>,
        size: u64,
        usage: vk::BufferUsageFlags,
        use_: MemoryUse,
    ) -> Result<Self, GpuError> {
        let size = size.max(16);
        // A buffer the host reaches may need a twin to copy from or into. Whether it does follows
        // from its placement, which depends on its memory requirements, which depend on its
        // usage: so the copy's usage is declared up front (unused when the buffer is mapped).
        let copy_usage = match use_ {
            MemoryUse::Upload => vk::BufferUsageFlags::TRANSFER_DST,
            MemoryUse::Readback => vk::BufferUsageFlags::TRANSFER_SRC,
            MemoryUse::DeviceOnly | MemoryUse::StagingUpload | MemoryUse::StagingReadback => {
                vk::BufferUsageFlags::empty()
            }
        };
        let (device, twin) = RawBuffer::new(ctx, size, usage | copy_usage, use_)?;
        let staging = match twin {
            Some(staging_use) => {
                let staging_usage = match staging_use {
                    MemoryUse::StagingUpload => vk::BufferUsageFlags::TRANSFER_SRC,
                    _ => vk::BufferUsageFlags::TRANSFER_DST,
                };
                // Staging buffers are mapped by placement (never a twin of their own).
                Some(RawBuffer::new(ctx, size, staging_usage, staging_use)?.0)
            }
            None => None,
        };
        Ok(Buffer { staging, device, size })
    }

    /// The buffer shaders, draws and copies on the GPU use.
    pub fn handle(&self) -> vk::Buffer {
        self.device.buffer
    }

    /// The buffer the host writes or reads: the staging twin, or the buffer itself.
    fn host_side(&self) -> &RawBuffer {
        self.staging.as_ref().unwrap_or(&self.device)
    }

    /// Writes `bytes` at `offset` for the GPU: into the mapped buffer, or into its staging twin
    /// (then [`Self::record_upload`] must copy it over before the GPU reads it).
    pub fn write(&mut self, offset: u64, bytes: &[u8]) -> Result<(), GpuError> {
        match &mut self.staging {
            Some(s) => s.write(offset, bytes),
            None => self.device.write(offset, bytes),
        }
    }

    /// Reads `len` elements the GPU wrote (through the staging twin when there is one, after
    /// [`Self::record_readback`] copied them and the submission was waited for).
    pub fn read<T: bytemuck::Pod>(&self, len: usize) -> Result<Vec<T>, GpuError> {
        self.host_side().read(len)
    }

    /// Records the staging → device copy of the first `bytes` bytes (nothing when mapped).
    /// The caller orders it before the GPU's reads with [`super::sync::uploads_to_readers`].
    pub fn record_upload(&self, cmd: vk::CommandBuffer, bytes: u64) {
        if let Some(s) = &self.staging {
            self.copy(cmd, s.buffer, self.device.buffer, bytes);
        }
    }

    /// Records the device → staging copy of the first `bytes` bytes (nothing when mapped).
    /// The caller orders the GPU's writes before it and it before the host read.
    pub fn record_readback(&self, cmd: vk::CommandBuffer, bytes: u64) {
        if let Some(s) = &self.staging {
            self.copy(cmd, self.device.buffer, s.buffer, bytes);
        }
    }

    fn copy(&self, cmd: vk::CommandBuffer, src: vk::Buffer, dst: vk::Buffer, bytes: u64) {
        if bytes == 0 {
            return;
        }
        let region = [vk::BufferCopy { src_offset: 0, dst_offset: 0, size: bytes.min(self.size) }];
        // SAFETY: `cmd` is recording; both buffers are owned by `self`, hold at least `size`
        // bytes and were created with the transfer usage their role needs.
        unsafe { self.device.ctx.device.cmd_copy_buffer(cmd, src, dst, &region) };
    }
}

/// A view of the first bytes of a buffer as texels of one format, which shaders read as a
/// uniform texel buffer. It does not own the buffer: its owner keeps the buffer alive (and
/// unchanged) for as long as the view is bound.
pub struct TexelView {
    ctx: Arc<GpuContext>,
    pub view: vk::BufferView,
}

impl TexelView {
    /// A `format` view of `bytes` bytes of `buffer` from offset 0; `bytes` must be a whole
    /// number of texels of `texel_bytes`, within the device's `maxTexelBufferElements`.
    pub fn new(
        ctx: &Arc<GpuContext>,
        buffer: vk::Buffer,
        format: vk::Format,
        texel_bytes: u64,
        bytes: u64,
    ) -> Result<Self, GpuError> {
        let texels = bytes.div_ceil(texel_bytes).max(1);
        if texels > ctx.info.max_texel_buffer_elements {
            return Err(GpuError::TexelViewTooLarge { texels, limit: ctx.info.max_texel_buffer_elements });
        }
        let info =
            vk::BufferViewCreateInfo::default().buffer(buffer).format(format).offset(0).range(texels * texel_bytes);
        // SAFETY: `buffer` is live, was created with UNIFORM_TEXEL_BUFFER usage and holds at least
        // `texels * texel_bytes` bytes (the caller sized it); offset 0 meets any alignment; the
        // view is destroyed in Drop.
        let view = unsafe { ctx.device.create_buffer_view(&info, None) }.call("vkCreateBufferView")?;
        Ok(TexelView { ctx: ctx.clone(), view })
    }
}

impl Drop for TexelView {
    fn drop(&mut self) {
        // SAFETY: no pending submission uses the view (its owner waited for them).
        unsafe { self.ctx.device.destroy_buffer_view(self.view, None) };
    }
}

/// A 2D-array image with its own device memory and one view over all its layers.
pub struct LayeredImage {
    ctx: Arc<GpuContext>,
    pub(crate) image: vk::Image,
    memory: vk::DeviceMemory,
    memory_type: u32,
    allocation_size: u64,
    pub tiling: vk::ImageTiling,
    pub(crate) view: vk::ImageView,
    pub format: vk::Format,
    pub side: u32,
    pub layers: u32,
}

impl LayeredImage {
    pub fn new(
        ctx: &Arc<GpuContext>,
        format: vk::Format,
        side: u32,
        layers: u32,
        usage: vk::ImageUsageFlags,
        tiling: vk::ImageTiling,
    ) -> Result<Self, GpuError> {
        let info = vk::ImageCreateInfo::default()
            .image_type(vk::ImageType::TYPE_2D)
            .format(format)
            .extent(vk::Extent3D { width: side, height: side, depth: 1 })
            .mip_levels(1)
            .array_layers(layers)
            .samples(vk::SampleCountFlags::TYPE_1)
            .tiling(tiling)
            .usage(usage)
            .initial_layout(vk::ImageLayout::UNDEFINED);
        let device = &ctx.device;
        // SAFETY: valid create info; destroyed in Drop or below on failure.
        let image = unsafe { device.create_image(&info, None) }.call("vkCreateImage")?;
        // SAFETY: `image` is live.
        let requirements = unsafe { device.get_image_memory_requirements(image) };
        let placement = ctx.place(MemoryUse::DeviceOnly, requirements.size, requirements.memory_type_bits);
        let result = placement.and_then(|placement| {
            let memory = ctx.allocate(requirements.size, placement.memory_type)?;
            let view_info = vk::ImageViewCreateInfo::default()
                .image(image)
                .view_type(vk::ImageViewType::TYPE_2D_ARRAY)
                .format(format)
                .subresource_range(full_range(aspect_of(format), layers));
            // SAFETY: fresh memory bound at offset 0, then a view over the whole image.
            let view = unsafe {
                device
                    .bind_image_memory(image, memory, 0)
                    .call("vkBindImageMemory")
                    .and_then(|_| device.create_image_view(&view_info, None).call("vkCreateImageView"))
            };
            match view {
                Ok(v) => Ok((memory, placement.memory_type, v)),
                Err(e) => {
                    ctx.free(memory, requirements.size);
                    Err(e)
                }
            }
        });
        match result {
            Ok((memory, memory_type, view)) => Ok(LayeredImage {
                ctx: ctx.clone(),
                image,
                memory,
                memory_type,
                allocation_size: requirements.size,
                tiling,
                view,
                format,
                side,
                layers,
            }),
            Err(e) => {
                // SAFETY: unused image.
                unsafe { device.destroy_image(image, None) };
                Err(e)
            }
        }
    }

    /// Every layer of the image: barriers always cover all of them, so no layer of the view a
    /// pass binds is ever left in another layout than the pass declares.
    pub fn range(&self) -> vk::ImageSubresourceRange {
        full_range(aspect_of(self.format), self.layers)
    }

    /// Where `layer` lies in the image's memory; `None` unless the image is linear (only a
    /// linear image's layout is defined).
    pub fn linear_layout(&self, layer: u32) -> Option<vk::SubresourceLayout> {
        (self.tiling == vk::ImageTiling::LINEAR && layer < self.layers).then(|| {
            let subresource =
                vk::ImageSubresource { aspect_mask: aspect_of(self.format), mip_level: 0, array_layer: layer };
            // SAFETY: a linear image of this device, `layer` one of its layers, mip 0.
            unsafe { self.ctx.device.get_image_subresource_layout(self.image, subresource) }
        })
    }
}

/// A buffer over the memory of a linear [`LayeredImage`], from its start, so shaders read what
/// was rendered into the image without a copy. It owns only the `VkBuffer`: the image's owner
/// keeps it alive and drops it first. Reads through it are defined while the image is in the
/// GENERAL layout (the Vulkan rule for aliases that are both host-accessible subresources).
pub struct ImageAlias {
    ctx: Arc<GpuContext>,
    buffer: vk::Buffer,
}

impl ImageAlias {
    /// A `bytes`-byte buffer for `usage` bound to the start of `image`'s memory; `None` when the
    /// memory cannot back such a buffer (type, size or alignment).
    pub fn new(image: &LayeredImage, bytes: u64, usage: vk::BufferUsageFlags) -> Result<Option<Self>, GpuError> {
        let ctx = &image.ctx;
        let info = vk::BufferCreateInfo::default().size(bytes).usage(usage).sharing_mode(vk::SharingMode::EXCLUSIVE);
        // SAFETY: valid create info; destroyed in Drop or below.
        let buffer = unsafe { ctx.device.create_buffer(&info, None) }.call("vkCreateBuffer")?;
        // SAFETY: `buffer` is live.
        let requirements = unsafe { ctx.device.get_buffer_memory_requirements(buffer) };
        let fits =
            requirements.memory_type_bits & (1 << image.memory_type) != 0 && requirements.size <= image.allocation_size;
        let bound = if fits {
            // SAFETY: the memory is of a type the buffer allows and holds its size from offset
            // 0, which meets any alignment.
            unsafe { ctx.device.bind_buffer_memory(buffer, image.memory, 0) }.call("vkBindBufferMemory").map(|()| true)
        } else {
            Ok(false)
        };
        match bound {
            Ok(true) => Ok(Some(ImageAlias { ctx: ctx.clone(), buffer })),
            other => {
                // SAFETY: never used.
                unsafe { ctx.device.destroy_buffer(buffer, None) };
                other.map(|_| None)
            }
        }
    }

    pub fn handle(&self) -> vk::Buffer {
        self.buffer
    }
}

impl Drop for ImageAlias {
    fn drop(&mut self) {
        // SAFETY: no pending submission uses the buffer (its owner waited for them); the memory
        // it is bound to is freed after it, with the image.
        unsafe { self.ctx.device.destroy_buffer(self.buffer, None) };
    }
}

fn aspect_of(format: vk::Format) -> vk::ImageAspectFlags {
    if format == vk::Format::D32_SFLOAT {
        vk::ImageAspectFlags::DEPTH
    } else {
        vk::ImageAspectFlags::COLOR
    }
}

fn full_range(aspect: vk::ImageAspectFlags, layers: u32) -> vk::ImageSubresourceRange {
    vk::ImageSubresourceRange::default()
        .aspect_mask(aspect)
        .base_mip_level(0)
        .level_count(1)
        .base_array_layer(0)
        .layer_count(layers)
}

impl Drop for LayeredImage {
    fn drop(&mut self) {
        // SAFETY: the owner waited for all work using the image; dependents go first: the view,
        // then the image, then the memory bound to it.
        unsafe {
            self.ctx.device.destroy_image_view(self.view, None);
            self.ctx.device.destroy_image(self.image, None);
        }
        self.ctx.free(self.memory, self.allocation_size);
    }
}

/// A buffer that is reallocated only when a batch needs more room.
pub struct GrowableBuffer {
    usage: vk::BufferUsageFlags,
    use_: MemoryUse,
    pub buffer: Option<Buffer>,
    /// Set when the buffer was (re)allocated: its contents are undefined until someone who
    /// needs them initialised (the face tallies are zero-filled once, then kept zero).
    pub fresh: bool,
}

impl GrowableBuffer {
    pub fn new(usage: vk::BufferUsageFlags, use_: MemoryUse) -> Self {
        GrowableBuffer { usage, use_, buffer: None, fresh: false }
    }

    pub fn ensure(&mut self, ctx: &Arc<GpuContext>, size: u64) -> Result<&mut Buffer, GpuError> {
        let buffer = match self.buffer.take() {
            Some(b) if b.size >= size => b,
            old => {
                // The old buffer goes first, so the two never need memory at once. Grow by half
                // again so a slowly growing workload does not reallocate every batch.
                drop(old);
                let b = Buffer::new(ctx, size + size / 2, self.usage, self.use_)?;
                self.fresh = true;
                b
            }
        };
        Ok(self.buffer.insert(buffer))
    }

    /// The buffer an earlier batch allocated (`name` says which, should none have).
    pub fn handle(&self, name: &'static str) -> Result<vk::Buffer, GpuError> {
        self.buffer.as_ref().map(Buffer::handle).ok_or(GpuError::BufferMissing(name))
    }

    /// Writes the parts back to back, without gathering them in host memory first; returns the
    /// buffer and the bytes written.
    pub fn upload_parts<'a, T: bytemuck::Pod>(
        &mut self,
        ctx: &Arc<GpuContext>,
        parts: impl Iterator<Item = &'a [T]> + Clone,
    ) -> Result<(vk::Buffer, u64), GpuError> {
        let total: u64 = parts.clone().map(|p| std::mem::size_of_val(p) as u64).sum();
        let b = self.ensure(ctx, total)?;
        let mut offset = 0u64;
        for part in parts {
            let bytes: &[u8] = bytemuck::cast_slice(part);
            b.write(offset, bytes)?;
            offset += bytes.len() as u64;
        }
        Ok((b.handle(), total))
    }

    pub fn upload<T: bytemuck::Pod>(
        &mut self,
        ctx: &Arc<GpuContext>,
        data: &[T],
    ) -> Result<(vk::Buffer, u64), GpuError> {
        self.upload_parts(ctx, std::iter::once(data))
    }

    /// Records the staging copy of the first `bytes` bytes, if this buffer is staged.
    pub fn record_upload(&self, cmd: vk::CommandBuffer, bytes: u64) {
        if let Some(b) = &self.buffer {
            b.record_upload(cmd, bytes);
        }
    }

    pub fn record_readback(&self, cmd: vk::CommandBuffer, bytes: u64) {
        if let Some(b) = &self.buffer {
            b.record_readback(cmd, bytes);
        }
    }

    pub fn read<T: bytemuck::Pod>(&self, len: usize) -> Result<Vec<T>, GpuError> {
        match &self.buffer {
            Some(b) => b.read(len),
            None => Ok(Vec::new()),
        }
    }
}
