//! Owners of buffers and images with their memory. Each holds an `Arc<GpuContext>` so the device
//! outlives it, and destroys its objects in `Drop`.

use std::sync::Arc;

use ash::vk;

use super::{GpuContext, GpuError};

/// Where a buffer's memory should live.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MemoryUse {
    /// Written by the host, read by the GPU (device-local when the device offers it mapped).
    Upload,
    /// Written by the GPU, read by the host (cached host memory when available).
    Readback,
    /// Only the GPU touches it.
    DeviceOnly,
}

/// A buffer and its dedicated memory, mapped for the whole lifetime when host-visible.
pub struct Buffer {
    ctx: Arc<GpuContext>,
    pub(crate) buffer: vk::Buffer,
    memory: vk::DeviceMemory,
    mapped: *mut u8,
    pub size: u64,
}

// SAFETY: the mapped pointer is only dereferenced through `&mut self` / `&self` methods, so the
// usual borrow rules serialise host access; Vulkan handles may move between threads.
unsafe impl Send for Buffer {}

impl Buffer {
    pub fn new(
        ctx: &Arc<GpuContext>,
        size: u64,
        usage: vk::BufferUsageFlags,
        memory_use: MemoryUse,
    ) -> Result<Self, GpuError> {
        let size = size.max(16);
        let info = vk::BufferCreateInfo::default().size(size).usage(usage).sharing_mode(vk::SharingMode::EXCLUSIVE);
        let device = &ctx.device;
        // SAFETY: valid create info; the buffer is destroyed in Drop (or below on failure).
        let buffer = unsafe { device.create_buffer(&info, None) }?;
        // SAFETY: `buffer` is a live buffer of this device.
        let requirements = unsafe { device.get_buffer_memory_requirements(buffer) };
        let (required, preferred) = match memory_use {
            MemoryUse::Upload => (
                vk::MemoryPropertyFlags::HOST_VISIBLE | vk::MemoryPropertyFlags::HOST_COHERENT,
                vk::MemoryPropertyFlags::DEVICE_LOCAL,
            ),
            MemoryUse::Readback => (
                vk::MemoryPropertyFlags::HOST_VISIBLE | vk::MemoryPropertyFlags::HOST_COHERENT,
                vk::MemoryPropertyFlags::HOST_CACHED,
            ),
            MemoryUse::DeviceOnly => (vk::MemoryPropertyFlags::empty(), vk::MemoryPropertyFlags::DEVICE_LOCAL),
        };
        let allocate = || -> Result<(vk::DeviceMemory, *mut u8), GpuError> {
            let type_index =
                ctx.memory_type(requirements.memory_type_bits, required, preferred).ok_or(GpuError::NoMemoryType)?;
            let alloc =
                vk::MemoryAllocateInfo::default().allocation_size(requirements.size).memory_type_index(type_index);
            // SAFETY: the allocation info matches the buffer's requirements.
            let memory = unsafe { device.allocate_memory(&alloc, None) }?;
            // SAFETY: fresh memory of a type the buffer allows, at offset 0.
            let bound = unsafe { device.bind_buffer_memory(buffer, memory, 0) };
            let mapped = bound.and_then(|_| {
                if required.contains(vk::MemoryPropertyFlags::HOST_VISIBLE) {
                    // SAFETY: host-visible memory, mapped once for the buffer's lifetime.
                    unsafe { device.map_memory(memory, 0, vk::WHOLE_SIZE, vk::MemoryMapFlags::empty()) }
                        .map(|p| p as *mut u8)
                } else {
                    Ok(std::ptr::null_mut())
                }
            });
            match mapped {
                Ok(p) => Ok((memory, p)),
                Err(e) => {
                    // SAFETY: the memory is not in use by anything.
                    unsafe { device.free_memory(memory, None) };
                    Err(e.into())
                }
            }
        };
        match allocate() {
            Ok((memory, mapped)) => Ok(Buffer { ctx: ctx.clone(), buffer, memory, mapped, size }),
            Err(e) => {
                // SAFETY: the buffer was never used.
                unsafe { device.destroy_buffer(buffer, None) };
                Err(e)
            }
        }
    }

    /// A host-visible buffer filled with `data`.
    pub fn with_data<T: bytemuck::Pod>(
        ctx: &Arc<GpuContext>,
        data: &[T],
        usage: vk::BufferUsageFlags,
    ) -> Result<Self, GpuError> {
        let bytes: &[u8] = bytemuck::cast_slice(data);
        let mut b = Buffer::new(ctx, bytes.len() as u64, usage, MemoryUse::Upload)?;
        b.write(0, bytes);
        Ok(b)
    }

    /// Copies `bytes` into the mapped memory at `offset`. Panics only on a programming error
    /// (unmapped buffer or out-of-range write), never on user input.
    pub fn write(&mut self, offset: u64, bytes: &[u8]) {
        assert!(!self.mapped.is_null(), "write to a buffer that is not host-visible");
        assert!(offset + bytes.len() as u64 <= self.size, "write past the end of a buffer");
        // SAFETY: the range lies inside the mapping (checked above), coherent memory needs no
        // flush, and `&mut self` excludes other host access.
        unsafe { std::ptr::copy_nonoverlapping(bytes.as_ptr(), self.mapped.add(offset as usize), bytes.len()) };
    }

    /// The mapped contents as a typed slice of `len` elements.
    pub fn read<T: bytemuck::Pod>(&self, len: usize) -> Vec<T> {
        let bytes = len * std::mem::size_of::<T>();
        assert!(!self.mapped.is_null(), "read from a buffer that is not host-visible");
        assert!(bytes as u64 <= self.size, "read past the end of a buffer");
        let mut out = vec![T::zeroed(); len];
        // SAFETY: the range lies inside the mapping; the GPU finished writing it before the fence
        // the caller waited on, and coherent memory needs no invalidate.
        unsafe { std::ptr::copy_nonoverlapping(self.mapped, out.as_mut_ptr() as *mut u8, bytes) };
        out
    }
}

impl Drop for Buffer {
    fn drop(&mut self) {
        // SAFETY: the owner waited for all work using this buffer; the buffer goes before the
        // memory bound to it.
        unsafe {
            self.ctx.device.destroy_buffer(self.buffer, None);
            self.ctx.device.free_memory(self.memory, None);
        }
    }
}

/// A 2D-array image with dedicated device memory and one view over all its layers.
pub struct LayeredImage {
    ctx: Arc<GpuContext>,
    pub(crate) image: vk::Image,
    memory: vk::DeviceMemory,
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
        samples: vk::SampleCountFlags,
    ) -> Result<Self, GpuError> {
        let aspect =
            if format == vk::Format::D32_SFLOAT { vk::ImageAspectFlags::DEPTH } else { vk::ImageAspectFlags::COLOR };
        let info = vk::ImageCreateInfo::default()
            .image_type(vk::ImageType::TYPE_2D)
            .format(format)
            .extent(vk::Extent3D { width: side, height: side, depth: 1 })
            .mip_levels(1)
            .array_layers(layers)
            .samples(samples)
            .tiling(vk::ImageTiling::OPTIMAL)
            .usage(usage)
            .initial_layout(vk::ImageLayout::UNDEFINED);
        let device = &ctx.device;
        // SAFETY: valid create info; destroyed in Drop or below on failure.
        let image = unsafe { device.create_image(&info, None) }?;
        // SAFETY: `image` is live.
        let requirements = unsafe { device.get_image_memory_requirements(image) };
        let result = (|| -> Result<(vk::DeviceMemory, vk::ImageView), GpuError> {
            let type_index = ctx
                .memory_type(
                    requirements.memory_type_bits,
                    vk::MemoryPropertyFlags::empty(),
                    vk::MemoryPropertyFlags::DEVICE_LOCAL,
                )
                .ok_or(GpuError::NoMemoryType)?;
            let alloc =
                vk::MemoryAllocateInfo::default().allocation_size(requirements.size).memory_type_index(type_index);
            // SAFETY: matches the image's requirements.
            let memory = unsafe { device.allocate_memory(&alloc, None) }?;
            let view_info = vk::ImageViewCreateInfo::default()
                .image(image)
                .view_type(vk::ImageViewType::TYPE_2D_ARRAY)
                .format(format)
                .subresource_range(full_range(aspect, layers));
            // SAFETY: fresh memory bound at offset 0, then a view over the whole image.
            let view = unsafe {
                device.bind_image_memory(image, memory, 0).and_then(|_| device.create_image_view(&view_info, None))
            };
            match view {
                Ok(v) => Ok((memory, v)),
                Err(e) => {
                    // SAFETY: unused memory.
                    unsafe { device.free_memory(memory, None) };
                    Err(e.into())
                }
            }
        })();
        match result {
            Ok((memory, view)) => Ok(LayeredImage { ctx: ctx.clone(), image, memory, view, format, side, layers }),
            Err(e) => {
                // SAFETY: unused image.
                unsafe { device.destroy_image(image, None) };
                Err(e)
            }
        }
    }

    pub fn aspect(&self) -> vk::ImageAspectFlags {
        if self.format == vk::Format::D32_SFLOAT {
            vk::ImageAspectFlags::DEPTH
        } else {
            vk::ImageAspectFlags::COLOR
        }
    }

    pub fn range(&self) -> vk::ImageSubresourceRange {
        full_range(self.aspect(), self.layers)
    }
}

pub fn full_range(aspect: vk::ImageAspectFlags, layers: u32) -> vk::ImageSubresourceRange {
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
            self.ctx.device.free_memory(self.memory, None);
        }
    }
}
