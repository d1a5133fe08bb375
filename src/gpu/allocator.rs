//! Sub-allocation of buffer memory: small buffers share a few large blocks per memory type
//! instead of one `vkAllocateMemory` each (drivers limit the number of allocations and every
//! one costs a kernel call on discrete GPUs). Large buffers and images keep their own memory.
//!
//! A block belongs to one memory type and is either mapped whole, once, or never: a buffer the
//! host maps lives in a mapped block, one it never maps in an unmapped block, so a device-only
//! buffer never shares host-visible ranges with a mapped one. In mapped blocks every
//! sub-allocation is aligned to `nonCoherentAtomSize` at both ends, so flushing or invalidating
//! one buffer's range never touches a neighbour's bytes.

use std::sync::Mutex;

use ash::vk;

use super::{GpuError, VkCall};

/// Bytes of one shared block.
pub const BLOCK_SIZE: u64 = 32 << 20;
/// Requests from this size up get memory of their own.
pub const DEDICATED_FROM: u64 = 4 << 20;
// A shared request therefore always fits a fresh block at offset 0 (see `FreeList::first`).
const _: () = assert!(DEDICATED_FROM <= BLOCK_SIZE);

/// Free ranges of one block, sorted by offset, neighbours merged.
#[derive(Debug)]
pub struct FreeList {
    free: Vec<(u64, u64)>,
}

impl FreeList {
    /// A list of `size` bytes whose first `taken` bytes are allocated: a fresh block's first
    /// allocation, which sits at offset 0 (aligned to anything) and so cannot fail.
    pub fn first(size: u64, taken: u64) -> Self {
        let free = if taken < size { vec![(taken, size - taken)] } else { Vec::new() };
        FreeList { free }
    }

    /// The lowest offset aligned to `align` (a power of two) where `size` bytes fit.
    pub fn allocate(&mut self, size: u64, align: u64) -> Option<u64> {
        let (i, offset) = self.free.iter().enumerate().find_map(|(i, &(start, len))| {
            let offset = start.next_multiple_of(align);
            (offset + size <= start + len).then_some((i, offset))
        })?;
        let (start, len) = self.free[i];
        let end = start + len;
        let mut pieces = Vec::with_capacity(2);
        if offset > start {
            pieces.push((start, offset - start));
        }
        if offset + size < end {
            pieces.push((offset + size, end - offset - size));
        }
        self.free.splice(i..=i, pieces);
        Some(offset)
    }

    /// Returns `[offset, offset + size)`, merging it with free neighbours.
    pub fn release(&mut self, offset: u64, size: u64) {
        let i = self.free.partition_point(|&(start, _)| start < offset);
        self.free.insert(i, (offset, size));
        if i + 1 < self.free.len() && offset + size == self.free[i + 1].0 {
            self.free[i].1 += self.free[i + 1].1;
            self.free.remove(i + 1);
        }
        if i > 0 && self.free[i - 1].0 + self.free[i - 1].1 == offset {
            self.free[i - 1].1 += self.free[i].1;
            self.free.remove(i);
        }
    }

    /// Whether nothing of the block is in use.
    pub fn is_unused(&self, block_size: u64) -> bool {
        self.free == [(0, block_size)]
    }
}

struct Block {
    memory: vk::DeviceMemory,
    memory_type: u32,
    mapped: *mut u8,
    free: FreeList,
}

/// Where a buffer's memory is: its `VkDeviceMemory`, the offset to bind at, and the host
/// address of that offset when mapped.
#[derive(Debug)]
pub struct Allocation {
    pub memory: vk::DeviceMemory,
    pub offset: u64,
    pub size: u64,
    /// Size of the whole `VkDeviceMemory` (the clamp for flush ranges).
    pub memory_size: u64,
    pub mapped: *mut u8,
    shared: bool,
}

/// What a buffer needs: its requirements, the memory type its placement chose, whether the
/// host maps it, and the device's `nonCoherentAtomSize`.
#[derive(Clone, Copy, Debug)]
pub struct BufferMemoryRequest {
    pub requirements: vk::MemoryRequirements,
    pub memory_type: u32,
    pub mapped: bool,
    pub atom: u64,
}

/// The blocks of one context. Blocks are freed as soon as their last buffer is.
#[derive(Default)]
pub struct BlockAllocator {
    blocks: Mutex<Vec<Block>>,
}

// SAFETY: the mapped pointers are addresses of persistently mapped device memory; they are only
// handed out inside allocations, whose owners serialise access to their own ranges.
unsafe impl Send for BlockAllocator {}
// SAFETY: as above; the block list itself is behind a mutex.
unsafe impl Sync for BlockAllocator {}

impl BlockAllocator {
    /// Memory for `request`. `allocate_memory` makes a new `VkDeviceMemory` of the given size
    /// (dedicated or a block) of the request's type; `free_memory` undoes it.
    pub fn allocate(
        &self,
        device: &ash::Device,
        request: BufferMemoryRequest,
        allocate_memory: impl Fn(u64) -> Result<vk::DeviceMemory, GpuError>,
        free_memory: impl Fn(vk::DeviceMemory, u64),
    ) -> Result<Allocation, GpuError> {
        let BufferMemoryRequest { requirements, memory_type, mapped, atom } = request;
        let align = if mapped { requirements.alignment.max(atom) } else { requirements.alignment }.max(1);
        let size = if mapped { requirements.size.next_multiple_of(atom.max(1)) } else { requirements.size };
        if size >= DEDICATED_FROM {
            let memory = allocate_memory(size)?;
            let ptr = if mapped {
                map_whole(device, memory).inspect_err(|_| free_memory(memory, size))?
            } else {
                std::ptr::null_mut()
            };
            return Ok(Allocation { memory, offset: 0, size, memory_size: size, mapped: ptr, shared: false });
        }
        let mut blocks = self.blocks.lock().map_err(|_| GpuError::QueuePoisoned)?;
        let fits = |b: &mut Block| {
            if b.memory_type != memory_type || b.mapped.is_null() == mapped {
                return None;
            }
            b.free.allocate(size, align).map(|offset| (b.memory, b.mapped, offset))
        };
        let found = blocks.iter_mut().find_map(fits);
        let (memory, base, offset) = match found {
            Some(f) => f,
            None => {
                let memory = allocate_memory(BLOCK_SIZE)?;
                let base = if mapped {
                    map_whole(device, memory).inspect_err(|_| free_memory(memory, BLOCK_SIZE))?
                } else {
                    std::ptr::null_mut()
                };
                // `size < DEDICATED_FROM <= BLOCK_SIZE`: the request takes the block's start.
                blocks.push(Block { memory, memory_type, mapped: base, free: FreeList::first(BLOCK_SIZE, size) });
                (memory, base, 0)
            }
        };
        // SAFETY: `offset + size` lies inside the block, which is mapped whole when `base` is set.
        let ptr = if base.is_null() { base } else { unsafe { base.add(offset as usize) } };
        Ok(Allocation { memory, offset, size, memory_size: BLOCK_SIZE, mapped: ptr, shared: true })
    }

    /// Gives an allocation back; a block whose last allocation goes is freed with it.
    pub fn release(&self, allocation: &Allocation, free_memory: impl Fn(vk::DeviceMemory, u64)) {
        if !allocation.shared {
            free_memory(allocation.memory, allocation.size);
            return;
        }
        let Ok(mut blocks) = self.blocks.lock() else { return };
        if let Some(i) = blocks.iter().position(|b| b.memory == allocation.memory) {
            blocks[i].free.release(allocation.offset, allocation.size);
            if blocks[i].free.is_unused(BLOCK_SIZE) {
                let block = blocks.swap_remove(i);
                free_memory(block.memory, BLOCK_SIZE);
            }
        }
    }

    /// Shared blocks in use.
    pub fn block_count(&self) -> usize {
        self.blocks.lock().map(|b| b.len()).unwrap_or(0)
    }
}

fn map_whole(device: &ash::Device, memory: vk::DeviceMemory) -> Result<*mut u8, GpuError> {
    // SAFETY: host-visible memory (the placement said so), mapped once for its lifetime and
    // unmapped implicitly when it is freed.
    unsafe { device.map_memory(memory, 0, vk::WHOLE_SIZE, vk::MemoryMapFlags::empty()) }
        .call("vkMapMemory")
        .map(|p| p as *mut u8)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn allocations_are_aligned_disjoint_and_merge_back() {
        let mut f = FreeList::first(1024, 0);
        let a = f.allocate(100, 64).expect("a");
        let b = f.allocate(100, 64).expect("b");
        let c = f.allocate(200, 256).expect("c");
        assert_eq!((a, b, c), (0, 128, 256));
        assert!(f.allocate(1024, 1).is_none());
        f.release(b, 100);
        assert_eq!(f.allocate(50, 64), Some(128), "the freed hole is reused first");
        f.release(128, 50);
        f.release(a, 100);
        f.release(c, 200);
        assert!(f.is_unused(1024), "{f:?}");
    }

    #[test]
    fn a_full_list_refuses_and_fragments_merge_in_any_order() {
        let mut f = FreeList::first(300, 0);
        let offsets: Vec<u64> = (0..3).map(|_| f.allocate(100, 1).expect("fits")).collect();
        assert_eq!(offsets, [0, 100, 200]);
        assert!(f.allocate(1, 1).is_none());
        for &o in [100u64, 0, 200].iter() {
            f.release(o, 100);
        }
        assert!(f.is_unused(300), "{f:?}");
        assert_eq!(f.allocate(300, 1), Some(0));
    }

    #[test]
    fn a_fresh_blocks_first_allocation_takes_its_start() {
        let mut f = FreeList::first(1024, 100);
        assert_eq!(f.allocate(100, 64), Some(128));
        f.release(0, 100);
        f.release(128, 100);
        assert!(f.is_unused(1024), "{f:?}");
        let mut whole = FreeList::first(1024, 1024);
        assert!(whole.allocate(1, 1).is_none());
        whole.release(0, 1024);
        assert!(whole.is_unused(1024), "{whole:?}");
    }
}
