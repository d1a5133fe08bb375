//! Memory placement: which memory type a buffer or image gets and how the host reaches it.
//!
//! [`place`] is a pure function of the memory's use, its size, the `memoryTypeBits` of the
//! resource, the device's [`MemoryTable`] (types, heaps, budgets) and the [`MemoryModel`], so
//! every decision is unit-tested below on the memory tables of real GPUs.
//!
//! The two shapes of memory the engine meets:
//!
//! - **UMA** (integrated GPUs, lavapipe): every heap is device-local, so the GPU's memory *is* the
//!   host's memory and mapping it directly is both the fastest and the leanest path.
//! - **Discrete** GPUs: fast device-local video memory, host memory the GPU reaches over PCIe,
//!   and usually a 256 MiB window of video memory the host can map (the BAR). With resizable BAR
//!   the window covers all of video memory. GPU work belongs in video memory; the host reaches it
//!   through staging buffers in system memory and copies, except for uploads that fit a large BAR.

use std::fmt;

use ash::vk;

/// What the memory is for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MemoryUse {
    /// The host writes it each batch, the GPU reads it (geometry, job/face tables, indirect draws).
    Upload,
    /// The GPU writes it, the host reads it after a fence (vectors, counter copies, layers,
    /// thumbnail pixels).
    Readback,
    /// Only the GPU touches it (render targets, counters and tallies during the reduction,
    /// visible bits).
    DeviceOnly,
    /// The host half of a staged upload: the host writes it, the GPU copies from it.
    StagingUpload,
    /// The host half of a staged readback: the GPU copies into it, the host reads it.
    StagingReadback,
}

impl fmt::Display for MemoryUse {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            MemoryUse::Upload => "upload",
            MemoryUse::Readback => "readback",
            MemoryUse::DeviceOnly => "device-only",
            MemoryUse::StagingUpload => "staging upload",
            MemoryUse::StagingReadback => "staging readback",
        })
    }
}

/// Which memory model the engine follows.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum MemoryModel {
    /// What suits the device: mapped memory where that is fast, staging where it is not.
    #[default]
    Native,
    /// The discrete-GPU path on any device (even lavapipe), so that the staging copies and the
    /// flush/invalidate calls of a discrete GPU run, and are tested, everywhere.
    Discrete,
}

impl MemoryModel {
    /// The environment variable that selects the model.
    pub const ENV: &'static str = "THUMBGAL_MEMORY";

    /// The model `THUMBGAL_MEMORY` asks for: unset, empty or `native` → [`MemoryModel::Native`],
    /// `discrete` → [`MemoryModel::Discrete`]; anything else is an error naming the accepted values.
    pub fn from_env() -> Result<Self, String> {
        match std::env::var_os(Self::ENV) {
            None => Ok(MemoryModel::Native),
            Some(value) => match value.to_str() {
                Some(text) => Self::parse(text),
                None => Err(format!("{} is not valid UTF-8; accepted values: native, discrete", Self::ENV)),
            },
        }
    }

    /// Parses a `THUMBGAL_MEMORY` value (see [`MemoryModel::from_env`]).
    pub fn parse(value: &str) -> Result<Self, String> {
        match value {
            "" | "native" => Ok(MemoryModel::Native),
            "discrete" => Ok(MemoryModel::Discrete),
            other => Err(format!("{}={other:?} is not a memory model; accepted values: native, discrete", Self::ENV)),
        }
    }
}

/// The device's memory types and heaps, with the budget left in each heap.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct MemoryTable {
    /// `memoryTypes[..memoryTypeCount]`, in the driver's order (which the spec ties to
    /// performance: among types with the same flags the earlier one is at least as fast).
    pub types: Vec<MemoryTypeInfo>,
    /// `memoryHeaps[..memoryHeapCount]`.
    pub heaps: Vec<HeapInfo>,
}

/// One memory type.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MemoryTypeInfo {
    pub flags: vk::MemoryPropertyFlags,
    /// Index into [`MemoryTable::heaps`].
    pub heap: u32,
}

/// One memory heap.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct HeapInfo {
    pub size: u64,
    pub flags: vk::MemoryHeapFlags,
    /// `heapBudget - heapUsage` from VK_EXT_memory_budget, when the device has it: what this
    /// process may still allocate from the heap before the OS starts paging or failing.
    pub budget: Option<u64>,
}

impl HeapInfo {
    /// Bytes this process may plan to allocate from the heap: the VK_EXT_memory_budget figure, or
    /// without it 80 % of the heap (the rest goes to the OS, the compositor and other processes).
    pub fn available(&self) -> u64 {
        self.budget.unwrap_or(self.size - self.size / 5)
    }
}

impl MemoryTable {
    /// The table of `vkGetPhysicalDeviceMemoryProperties`, with the budgets of
    /// `vkGetPhysicalDeviceMemoryProperties2` + `VkPhysicalDeviceMemoryBudgetPropertiesEXT` when
    /// the device has VK_EXT_memory_budget.
    pub fn from_vk(
        props: &vk::PhysicalDeviceMemoryProperties,
        budget: Option<&vk::PhysicalDeviceMemoryBudgetPropertiesEXT<'_>>,
    ) -> Self {
        // `take` rather than slicing by the counts: a driver reporting more than the array holds
        // must not panic the engine.
        let types = props
            .memory_types
            .iter()
            .take(props.memory_type_count as usize)
            .map(|t| MemoryTypeInfo { flags: t.property_flags, heap: t.heap_index })
            .collect();
        let heaps = props
            .memory_heaps
            .iter()
            .take(props.memory_heap_count as usize)
            .enumerate()
            .map(|(i, h)| HeapInfo {
                size: h.size,
                flags: h.flags,
                budget: budget.map(|b| b.heap_budget[i].saturating_sub(b.heap_usage[i])),
            })
            .collect();
        MemoryTable { types, heaps }
    }

    /// Bytes the engine may plan to use in device-local memory: the largest device-local heap's
    /// budget (or 80 % of its size without VK_EXT_memory_budget). Render targets, counters and
    /// tallies all live there, so this is what sizes the batches.
    pub fn device_budget(&self) -> u64 {
        self.largest_device_heap().map_or(0, |h| self.heaps[h].available())
    }

    /// Whether the device is UMA: every heap is device-local (integrated GPUs, lavapipe), so host
    /// and GPU share one memory and mapping it costs nothing. A discrete GPU always has a heap of
    /// system memory that is not device-local.
    pub fn is_uma(&self) -> bool {
        !self.heaps.is_empty() && self.heaps.iter().all(|h| h.flags.contains(vk::MemoryHeapFlags::DEVICE_LOCAL))
    }

    /// The largest device-local heap: video memory proper, as opposed to the BAR window that
    /// drivers without resizable BAR report as a second, small device-local heap.
    fn largest_device_heap(&self) -> Option<usize> {
        let device_local = |h: &&HeapInfo| h.flags.contains(vk::MemoryHeapFlags::DEVICE_LOCAL);
        let largest = self.heaps.iter().filter(device_local).map(|h| h.size).max()?;
        self.heaps.iter().position(|h| device_local(&h) && h.size == largest)
    }

    /// Whether uploads may live mapped in this device-local heap: on UMA devices, and where
    /// resizable BAR makes the host-visible heap (about) all of video memory. The 256 MiB BAR of
    /// a GPU without it is shared with the driver, the compositor and every other process, so a
    /// batch's geometry does not belong there.
    fn is_large_device_heap(&self, heap: usize) -> bool {
        let Some(info) = self.heaps.get(heap) else { return false };
        if !info.flags.contains(vk::MemoryHeapFlags::DEVICE_LOCAL) {
            return false;
        }
        if self.is_uma() {
            return true;
        }
        // ≥ 90 %: resizable BAR heaps are video memory less a few reserved MiB.
        let largest = self.largest_device_heap().map_or(0, |h| self.heaps[h].size);
        u128::from(info.size) * 10 >= u128::from(largest) * 9
    }

    /// The best memory type allowed by `type_bits` that has all of `required` and passes
    /// `accept`, ranked by `prefs` (earlier preferences dominate later ones), ties going to the
    /// lower index (the driver's performance order).
    ///
    /// Never chosen: PROTECTED types (protected memory needs protected queues and submissions,
    /// which thumbgal does not use) and the DEVICE_COHERENT_AMD / DEVICE_UNCACHED_AMD types of
    /// VK_AMD_device_coherent_memory: they are slow (GPU caches bypassed) and allocating them
    /// without the `deviceCoherentMemory` feature, which thumbgal does not enable, is invalid
    /// usage even though drivers list them. LAZILY_ALLOCATED types (transient attachments
    /// without backing memory) are taken only when nothing else fits.
    fn select(
        &self,
        type_bits: u32,
        required: vk::MemoryPropertyFlags,
        prefs: &[Pref],
        accept: impl Fn(&MemoryTypeInfo) -> bool,
    ) -> Option<u32> {
        let forbidden = vk::MemoryPropertyFlags::PROTECTED
            | vk::MemoryPropertyFlags::DEVICE_COHERENT_AMD
            | vk::MemoryPropertyFlags::DEVICE_UNCACHED_AMD;
        let allowed = |(i, t): &(usize, &MemoryTypeInfo)| {
            *i < 32
                && type_bits & (1 << i) != 0
                && t.flags.contains(required)
                && !t.flags.intersects(forbidden)
                && (t.heap as usize) < self.heaps.len()
                && accept(t)
        };
        // Not being lazily allocated outranks every preference: the last resort.
        let not_lazy = Pref::Lacks(vk::MemoryPropertyFlags::LAZILY_ALLOCATED);
        let mut best: Option<(usize, u32)> = None;
        for (i, t) in self.types.iter().enumerate().filter(allowed) {
            let score = std::iter::once(&not_lazy)
                .chain(prefs)
                .fold(0u32, |acc, p| acc << 1 | u32::from(self.satisfies(t, *p)));
            if best.is_none_or(|(_, s)| score > s) {
                best = Some((i, score));
            }
        }
        best.map(|(i, _)| i as u32)
    }

    fn satisfies(&self, t: &MemoryTypeInfo, pref: Pref) -> bool {
        match pref {
            Pref::Has(flags) => t.flags.contains(flags),
            Pref::Lacks(flags) => !t.flags.intersects(flags),
            Pref::OnLargestDeviceHeap => self.largest_device_heap() == Some(t.heap as usize),
        }
    }
}

/// One criterion for ranking memory types in [`MemoryTable::select`].
#[derive(Clone, Copy, Debug)]
enum Pref {
    Has(vk::MemoryPropertyFlags),
    Lacks(vk::MemoryPropertyFlags),
    OnLargestDeviceHeap,
}

/// How the host reaches the memory.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Transfer {
    /// The host maps this memory itself and reads or writes it in place.
    Mapped,
    /// Device memory the host reaches only through a host staging buffer (placed with
    /// [`MemoryUse::StagingUpload`] / [`MemoryUse::StagingReadback`]) and a copy on the GPU, if it
    /// reaches it at all ([`MemoryUse::DeviceOnly`]).
    Staged,
}

/// Where an allocation goes and how the engine must treat it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Placement {
    /// The `memoryTypeIndex` to allocate from.
    pub memory_type: u32,
    pub transfer: Transfer,
    /// Whether the engine maps this allocation (exactly when `transfer` is [`Transfer::Mapped`]).
    pub mapped: bool,
    /// Whether host access needs no `vkFlushMappedMemoryRanges` after writes and no
    /// `vkInvalidateMappedMemoryRanges` before reads: the type's HOST_COHERENT flag in the native
    /// model, always false in the discrete model so those paths run on every device.
    pub coherent: bool,
}

/// Why no memory type could be placed.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum PlacementError {
    #[error("no memory type can hold {use_} memory (the resource allows memoryTypeBits {type_bits:#x})")]
    NoMemoryType { use_: MemoryUse, type_bits: u32 },
    #[error("{use_} allocation of {size} bytes exceeds memory heap {heap} ({heap_size} bytes)")]
    ExceedsHeap { use_: MemoryUse, size: u64, heap: u32, heap_size: u64 },
}

/// The memory type and host access path for `size` bytes of `use_` memory, among the types
/// `type_bits` (the resource's `memoryTypeBits`) allows.
///
/// Staged placements describe the device side; the engine places the host side separately with
/// [`MemoryUse::StagingUpload`] or [`MemoryUse::StagingReadback`]. Budgets are advisory here (only
/// whether an upload may use the BAR depends on them); an allocation larger than its whole heap
/// can never succeed and is an error.
pub fn place(
    use_: MemoryUse,
    size: u64,
    type_bits: u32,
    table: &MemoryTable,
    model: MemoryModel,
) -> Result<Placement, PlacementError> {
    use vk::MemoryPropertyFlags as F;
    let native = model == MemoryModel::Native;
    let none = || PlacementError::NoMemoryType { use_, type_bits };
    // DEVICE_LOCAL first; then video memory proper rather than the small BAR heap; then a type
    // the host cannot map, which keeps the BAR free for what needs it.
    let device_only = || {
        table
            .select(
                type_bits,
                F::empty(),
                &[Pref::Has(F::DEVICE_LOCAL), Pref::OnLargestDeviceHeap, Pref::Lacks(F::HOST_VISIBLE)],
                |_| true,
            )
            .ok_or_else(none)
    };
    // Host writes stream through write-combined memory fastest: coherent (no flush to forget) and
    // not HOST_CACHED (cached host memory the GPU must snoop gains nothing for sequential writes).
    let write_prefs = [Pref::Has(F::HOST_COHERENT), Pref::Lacks(F::HOST_CACHED)];
    // Host reads of uncached memory crawl (every load is a bus transaction): HOST_CACHED first.
    let read_prefs = [Pref::Has(F::HOST_CACHED), Pref::Has(F::HOST_COHERENT)];
    // Upload or readback memory the GPU works on: in device-local memory behind a staging copy,
    // unless no device-local type is allowed (then, natively, the host maps host memory itself).
    let staged_or_mapped = |host_prefs: &[Pref]| -> Result<(u32, Transfer), PlacementError> {
        let device = device_only()?;
        if !native || table.types[device as usize].flags.contains(F::DEVICE_LOCAL) {
            return Ok((device, Transfer::Staged));
        }
        Ok(table
            .select(type_bits, F::HOST_VISIBLE, host_prefs, |_| true)
            .map_or((device, Transfer::Staged), |host| (host, Transfer::Mapped)))
    };
    let (memory_type, transfer) = match use_ {
        MemoryUse::DeviceOnly => (device_only()?, Transfer::Staged),
        MemoryUse::Upload => {
            // Mapped device-local memory where the heap is large (UMA, resizable BAR). The budget
            // counts only off UMA: there staging would draw on the very same heap, twice.
            let fits = |t: &MemoryTypeInfo| {
                let heap = t.heap as usize;
                table.is_large_device_heap(heap) && (table.is_uma() || size <= table.heaps[heap].available())
            };
            let bar = if native {
                table.select(type_bits, F::DEVICE_LOCAL | F::HOST_VISIBLE, &write_prefs, fits)
            } else {
                None
            };
            match bar {
                Some(t) => (t, Transfer::Mapped),
                None => staged_or_mapped(&write_prefs)?,
            }
        }
        MemoryUse::Readback => {
            // On UMA the GPU writes memory the host reads in place; on a discrete GPU it writes
            // video memory at full speed and one copy moves the result to cached host memory.
            let uma = if native && table.is_uma() {
                table.select(
                    type_bits,
                    F::HOST_VISIBLE,
                    &[Pref::Has(F::DEVICE_LOCAL), read_prefs[0], read_prefs[1]],
                    |_| true,
                )
            } else {
                None
            };
            match uma {
                Some(t) => (t, Transfer::Mapped),
                None => staged_or_mapped(&read_prefs)?,
            }
        }
        // Staging memory is system RAM on a discrete GPU: not DEVICE_LOCAL, so the BAR stays free.
        // (On UMA every type is device-local and that preference decides nothing.)
        MemoryUse::StagingUpload => {
            let prefs = [write_prefs[0], Pref::Lacks(F::DEVICE_LOCAL), write_prefs[1]];
            (table.select(type_bits, F::HOST_VISIBLE, &prefs, |_| true).ok_or_else(none)?, Transfer::Mapped)
        }
        MemoryUse::StagingReadback => {
            let prefs = [read_prefs[0], read_prefs[1], Pref::Lacks(F::DEVICE_LOCAL)];
            (table.select(type_bits, F::HOST_VISIBLE, &prefs, |_| true).ok_or_else(none)?, Transfer::Mapped)
        }
    };
    let info = table.types[memory_type as usize];
    let heap_size = table.heaps[info.heap as usize].size;
    if size > heap_size {
        return Err(PlacementError::ExceedsHeap { use_, size, heap: info.heap, heap_size });
    }
    Ok(Placement {
        memory_type,
        transfer,
        mapped: transfer == Transfer::Mapped,
        coherent: native && info.flags.contains(F::HOST_COHERENT),
    })
}

/// Where a buffer's memory goes and how the host reaches it: one decision, taken from the
/// buffer's real memory requirements, drives both its memory type and its staging twin.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BufferPlacement {
    /// The memory of the buffer the GPU uses.
    pub device: Placement,
    /// The use of the staging twin the host reaches the buffer through: exactly when the host
    /// reaches it ([`MemoryUse::Upload`], [`MemoryUse::Readback`]) and `device` is not mapped.
    pub staging: Option<MemoryUse>,
}

/// The placement of a buffer of `size` bytes (its `requirements.size`) for `use_` among the types
/// `type_bits` (its `memoryTypeBits`) allows, with the staging twin that placement needs.
pub fn place_buffer(
    use_: MemoryUse,
    size: u64,
    type_bits: u32,
    table: &MemoryTable,
    model: MemoryModel,
) -> Result<BufferPlacement, PlacementError> {
    let device = place(use_, size, type_bits, table, model)?;
    let staging = match use_ {
        MemoryUse::Upload if !device.mapped => Some(MemoryUse::StagingUpload),
        MemoryUse::Readback if !device.mapped => Some(MemoryUse::StagingReadback),
        MemoryUse::Upload
        | MemoryUse::Readback
        | MemoryUse::DeviceOnly
        | MemoryUse::StagingUpload
        | MemoryUse::StagingReadback => None,
    };
    Ok(BufferPlacement { device, staging })
}

/// The `(offset, size)` to pass to `vkFlushMappedMemoryRanges` / `vkInvalidateMappedMemoryRanges`
/// for bytes `[offset, offset + len)` of a mapped allocation of `allocation_size` bytes.
///
/// Non-coherent memory is flushed and invalidated in whole `nonCoherentAtomSize` units: the offset
/// is rounded down and the end rounded up to the atom, and the end clamped to the allocation.
/// A range that reaches the end of the allocation is returned with size `VK_WHOLE_SIZE`, the one
/// form valid whatever the allocation size's alignment. A size of 0 (empty `len`) means there is
/// nothing to flush: skip the call, which would be invalid with size 0.
pub fn non_coherent_range(offset: u64, len: u64, allocation_size: u64, non_coherent_atom_size: u64) -> (u64, u64) {
    let atom = non_coherent_atom_size.max(1);
    let start = offset / atom * atom;
    if len == 0 {
        return (start, 0);
    }
    let end = offset.saturating_add(len).min(allocation_size);
    let end = end.div_ceil(atom).saturating_mul(atom).min(allocation_size);
    if end >= allocation_size {
        (start, vk::WHOLE_SIZE)
    } else {
        (start, end - start)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const GIB: u64 = 1 << 30;
    const MIB: u64 = 1 << 20;
    const ALL: u32 = u32::MAX;

    /// A memory type as vulkaninfo prints it: `propertyFlags` in hex and `heapIndex`.
    fn ty(flags: u32, heap: u32) -> MemoryTypeInfo {
        MemoryTypeInfo { flags: vk::MemoryPropertyFlags::from_raw(flags), heap }
    }

    /// A heap as vulkaninfo prints it: `size`, `flags` in hex (1 = DEVICE_LOCAL,
    /// 2 = MULTI_INSTANCE) and the remaining budget, `budget - usage`.
    fn heap(size: u64, flags: u32, budget: u64, usage: u64) -> HeapInfo {
        HeapInfo { size, flags: vk::MemoryHeapFlags::from_raw(flags), budget: Some(budget - usage) }
    }

    /// NVIDIA GeForce GTX 1650, driver 528.92 (Windows), without resizable BAR: a 214 MiB BAR heap.
    /// From vulkaninfo.txt in github.com/mohnishunity3ddev/Shoora at
    /// 465af75ad41fe7fcce45fab9b673699bfac1e8a6 (GPU0).
    fn nvidia_gtx1650() -> MemoryTable {
        MemoryTable {
            heaps: vec![
                heap(4143972352, 0x1, 3522376500, 0),
                heap(7438626816, 0x0, 6798261965, 278528),
                heap(224395264, 0x1, 221446144, 2949120),
            ],
            types: vec![ty(0x0, 1), ty(0x1, 0), ty(0x6, 1), ty(0xe, 1), ty(0x7, 2)],
        }
    }

    /// NVIDIA GeForce RTX 3060 Ti, driver 561.09 (Windows), with resizable BAR: the host-visible
    /// type lives on the 7.84 GiB video memory heap. From vulkaninfo.txt in
    /// github.com/heintjepeintje/nexus at 21326aba53f95ba126096ee76bb5ae0f2750f723 (GPU0).
    fn nvidia_rtx3060ti_rebar() -> MemoryTable {
        MemoryTable {
            heaps: vec![heap(8413773824, 0x1, 7608467456, 0), heap(8237154304, 0x0, 7556861133, 278528)],
            types: vec![ty(0x0, 1), ty(0x1, 0), ty(0x1, 0), ty(0x6, 1), ty(0xe, 1), ty(0x7, 0)],
        }
    }

    /// AMD Radeon RX 6600, Adrenalin 23.3.1 (Windows), without Smart Access Memory: a 256 MiB BAR
    /// heap and the DEVICE_COHERENT/DEVICE_UNCACHED_AMD twins (0xc0) of types 0–3. From
    /// vulkaninfo.txt in github.com/heroseh/hcc-amd-vulkan-driver-crash at
    /// c9dafe720697f4086581ed2c676e994e858f4662.
    fn amd_rx6600() -> MemoryTable {
        MemoryTable {
            heaps: vec![
                heap(8304721920, 0x3, 7495388160, 524288),
                heap(16852713472, 0x0, 16316516352, 331776),
                heap(268435456, 0x3, 242275168, 0),
            ],
            types: vec![
                ty(0x1, 0),
                ty(0x6, 1),
                ty(0x7, 2),
                ty(0xe, 1),
                ty(0xc1, 0),
                ty(0xc6, 1),
                ty(0xc7, 2),
                ty(0xce, 1),
            ],
        }
    }

    /// Intel(R) Graphics (ADL GT2), Mesa 23.2.1 (ANV): one heap, three device-local types. From
    /// vulkaninfo.txt in github.com/sumit0x0d/multimedia-framework at
    /// 277c52ec90db7b5cdf816813a496f1ef043b8313 (GPU0).
    fn intel_adl() -> MemoryTable {
        MemoryTable {
            heaps: vec![heap(12274556928, 0x1, 10781458432, 0)],
            types: vec![ty(0x1, 0), ty(0x7, 0), ty(0xf, 0)],
        }
    }

    /// llvmpipe (LLVM 15.0.7, 256 bits), Mesa 23.2.1 (lavapipe): one heap, one type with every
    /// host flag. From the same vulkaninfo.txt in github.com/sumit0x0d/multimedia-framework at
    /// 277c52ec90db7b5cdf816813a496f1ef043b8313 (GPU1).
    fn lavapipe() -> MemoryTable {
        MemoryTable { heaps: vec![heap(16366075904, 0x1, 16366075904, 4389470208)], types: vec![ty(0xf, 0)] }
    }

    /// `(memory type, transfer, coherent)` of a placement.
    type Chosen = (u32, Transfer, bool);

    /// The placement as [`Chosen`]; `mapped` is checked to follow `transfer`.
    fn placed(use_: MemoryUse, size: u64, bits: u32, table: &MemoryTable, model: MemoryModel) -> Chosen {
        let p = place(use_, size, bits, table, model).unwrap_or_else(|e| panic!("{use_} on {model:?}: {e}"));
        assert_eq!(p.mapped, p.transfer == Transfer::Mapped, "{use_} on {model:?}: {p:?}");
        (p.memory_type, p.transfer, p.coherent)
    }

    use MemoryModel::{Discrete, Native};
    use MemoryUse::{DeviceOnly, Readback, StagingReadback, StagingUpload, Upload};
    use Transfer::{Mapped, Staged};

    /// Every use in both models, for a 64 MiB buffer that allows every type.
    fn check_all(table: &MemoryTable, expected: [(MemoryUse, Chosen, Chosen); 5]) {
        for (use_, native, discrete) in expected {
            assert_eq!(placed(use_, 64 * MIB, ALL, table, Native), native, "{use_}, native");
            assert_eq!(placed(use_, 64 * MIB, ALL, table, Discrete), discrete, "{use_}, discrete");
        }
    }

    #[test]
    fn nvidia_without_resizable_bar_stages_through_system_memory() {
        let t = nvidia_gtx1650();
        assert!(!t.is_uma());
        check_all(
            &t,
            [
                // The 214 MiB BAR (type 4) is not for batches: stage into video memory (type 1).
                (Upload, (1, Staged, false), (1, Staged, false)),
                (Readback, (1, Staged, false), (1, Staged, false)),
                (DeviceOnly, (1, Staged, false), (1, Staged, false)),
                // System RAM, write-combined (type 2), not the BAR (type 4).
                (StagingUpload, (2, Mapped, true), (2, Mapped, false)),
                (StagingReadback, (3, Mapped, true), (3, Mapped, false)),
            ],
        );
    }

    #[test]
    fn nvidia_with_resizable_bar_maps_uploads_into_video_memory() {
        let t = nvidia_rtx3060ti_rebar();
        check_all(
            &t,
            [
                (Upload, (5, Mapped, true), (1, Staged, false)),
                (Readback, (1, Staged, false), (1, Staged, false)),
                (DeviceOnly, (1, Staged, false), (1, Staged, false)),
                (StagingUpload, (3, Mapped, true), (3, Mapped, false)),
                (StagingReadback, (4, Mapped, true), (4, Mapped, false)),
            ],
        );
    }

    #[test]
    fn amd_never_gets_device_coherent_types() {
        let t = amd_rx6600();
        check_all(
            &t,
            [
                (Upload, (0, Staged, false), (0, Staged, false)),
                (Readback, (0, Staged, false), (0, Staged, false)),
                (DeviceOnly, (0, Staged, false), (0, Staged, false)),
                (StagingUpload, (1, Mapped, true), (1, Mapped, false)),
                (StagingReadback, (3, Mapped, true), (3, Mapped, false)),
            ],
        );
        // Only the AMD twins of the preferred types allowed: nothing fits.
        for use_ in [Upload, Readback, DeviceOnly, StagingUpload, StagingReadback] {
            assert_eq!(place(use_, MIB, 0xf0, &t, Native), Err(PlacementError::NoMemoryType { use_, type_bits: 0xf0 }));
        }
    }

    #[test]
    fn intel_igpu_maps_everything_natively() {
        let t = intel_adl();
        assert!(t.is_uma());
        check_all(
            &t,
            [
                // Write-combined for host writes, cached for host reads.
                (Upload, (1, Mapped, true), (0, Staged, false)),
                (Readback, (2, Mapped, true), (0, Staged, false)),
                (DeviceOnly, (0, Staged, false), (0, Staged, false)),
                (StagingUpload, (1, Mapped, true), (1, Mapped, false)),
                (StagingReadback, (2, Mapped, true), (2, Mapped, false)),
            ],
        );
    }

    #[test]
    fn lavapipe_maps_natively_and_stages_in_the_discrete_model() {
        let t = lavapipe();
        assert!(t.is_uma());
        check_all(
            &t,
            [
                (Upload, (0, Mapped, true), (0, Staged, false)),
                (Readback, (0, Mapped, true), (0, Staged, false)),
                (DeviceOnly, (0, Staged, true), (0, Staged, false)),
                (StagingUpload, (0, Mapped, true), (0, Mapped, false)),
                (StagingReadback, (0, Mapped, true), (0, Mapped, false)),
            ],
        );
    }

    #[test]
    fn upload_beyond_the_bar_budget_is_staged() {
        let mut t = nvidia_rtx3060ti_rebar();
        t.heaps[0].budget = Some(32 * MIB);
        assert_eq!(placed(Upload, 64 * MIB, ALL, &t, Native), (1, Staged, false));
        assert_eq!(placed(Upload, 32 * MIB, ALL, &t, Native), (5, Mapped, true));
        // Without VK_EXT_memory_budget: 80 % of the heap.
        t.heaps[0].budget = None;
        let limit = t.heaps[0].size - t.heaps[0].size / 5;
        assert_eq!(placed(Upload, limit, ALL, &t, Native), (5, Mapped, true));
        assert_eq!(placed(Upload, limit + 1, ALL, &t, Native), (1, Staged, false));
    }

    #[test]
    fn uma_upload_stays_mapped_beyond_the_budget() {
        // Staging would take the same heap twice; the budget only decides off UMA.
        let t = lavapipe();
        assert_eq!(placed(Upload, 13 * GIB, ALL, &t, Native), (0, Mapped, true));
    }

    #[test]
    fn a_bar_heap_counts_as_large_from_90_percent_of_video_memory() {
        // A resizable-BAR layout with the host-visible type on its own heap (as AMD reports it).
        let mut t = amd_rx6600();
        t.heaps[2].size = t.heaps[0].size / 10 * 9;
        t.heaps[2].budget = Some(t.heaps[2].size);
        assert_eq!(placed(Upload, 64 * MIB, ALL, &t, Native), (2, Mapped, true));
        t.heaps[2].size -= 1 << 12;
        assert_eq!(placed(Upload, 64 * MIB, ALL, &t, Native), (0, Staged, false));
    }

    #[test]
    fn type_bits_that_exclude_the_preferred_type() {
        let nv = nvidia_gtx1650();
        // Video memory excluded: the BAR is still device-local, better than system memory.
        assert_eq!(placed(DeviceOnly, MIB, ALL & !(1 << 1), &nv, Native), (4, Staged, true));
        // No device-local type at all: uploads and readbacks map system memory natively...
        let host_only = (1 << 0) | (1 << 2) | (1 << 3);
        assert_eq!(placed(Upload, MIB, host_only, &nv, Native), (2, Mapped, true));
        assert_eq!(placed(Readback, MIB, host_only, &nv, Native), (3, Mapped, true));
        // ...and stay staged in the discrete model (type 0: plain system memory, unmapped).
        assert_eq!(placed(Upload, MIB, host_only, &nv, Discrete), (0, Staged, false));
        // Only an unmappable host type: staged even natively.
        assert_eq!(placed(Upload, MIB, 1 << 0, &nv, Native), (0, Staged, false));
        // Staging without the write-combined type: the cached one; without the cached: coherent.
        assert_eq!(placed(StagingUpload, MIB, ALL & !(1 << 2), &nv, Native), (3, Mapped, true));
        assert_eq!(placed(StagingReadback, MIB, ALL & !(1 << 3), &nv, Native), (2, Mapped, true));
        // Only the BAR left for staging.
        assert_eq!(placed(StagingUpload, MIB, 1 << 4, &nv, Native), (4, Mapped, true));

        let rebar = nvidia_rtx3060ti_rebar();
        assert_eq!(placed(Upload, MIB, ALL & !(1 << 5), &rebar, Native), (1, Staged, false));
        assert_eq!(placed(DeviceOnly, MIB, 1 << 2, &rebar, Native), (2, Staged, false));

        let intel = intel_adl();
        assert_eq!(placed(Upload, MIB, 1 << 2, &intel, Native), (2, Mapped, true));
        assert_eq!(placed(Readback, MIB, 1 << 1, &intel, Native), (1, Mapped, true));
        assert_eq!(placed(Readback, MIB, 1 << 0, &intel, Native), (0, Staged, false));
    }

    /// Tables where the staging decision used to be taken apart from the placement (with every
    /// type allowed and the unrounded size) and the two disagreed: the twin follows the real
    /// placement, so the host side is always mapped.
    #[test]
    fn a_buffer_has_a_twin_exactly_when_its_real_placement_is_not_mapped() {
        let rebar = nvidia_rtx3060ti_rebar();
        let mut rebar_budget = nvidia_rtx3060ti_rebar();
        rebar_budget.heaps[0].budget = Some(200);
        let nv = nvidia_gtx1650();
        let intel = intel_adl();
        let host_only = (1 << 0) | (1 << 2) | (1 << 3);
        // (table, use, unrounded size, real size, real memoryTypeBits, twin expected)
        let cases = [
            // The BAR type excluded by the buffer's memoryTypeBits: video memory behind a twin.
            (&rebar, Upload, 16, 256, ALL & !(1 << 5), true),
            // The rounded size crosses the BAR budget the unrounded size fitted.
            (&rebar_budget, Upload, 16, 256, ALL, true),
            // No device-local type allowed: system memory mapped itself, no twin.
            (&nv, Upload, 16, 256, host_only, false),
            (&nv, Readback, 16, 256, host_only, false),
            // Only the unmappable type allowed on an integrated GPU: a twin.
            (&intel, Readback, 16, 256, 1 << 0, true),
        ];
        for (table, use_, unrounded, size, bits, twin) in cases {
            let before = placed(use_, unrounded, ALL, table, Native).1;
            let p = place_buffer(use_, size, bits, table, Native).unwrap_or_else(|e| panic!("{use_}: {e}"));
            assert_ne!(before == Staged, twin, "{use_} {bits:#x}: a case where the two decisions differed");
            assert_eq!(p.staging.is_some(), twin, "{use_} {bits:#x}: {p:?}");
            assert_eq!(p.staging.is_none(), p.device.mapped, "{use_} {bits:#x}: {p:?}");
            let flags = table.types[p.device.memory_type as usize].flags;
            assert!(!p.device.mapped || flags.contains(vk::MemoryPropertyFlags::HOST_VISIBLE), "{p:?}");
        }
        // The discrete model stages every host-reached buffer, even where it could map; buffers
        // the host never reaches, and staging buffers themselves, never get a twin.
        for use_ in [Upload, Readback] {
            let p = place_buffer(use_, 256, ALL, &lavapipe(), Discrete).unwrap_or_else(|e| panic!("{use_}: {e}"));
            assert!(p.staging.is_some() && !p.device.mapped, "{use_}: {p:?}");
        }
        assert_eq!(place_buffer(Upload, 256, ALL, &lavapipe(), Native).map(|p| p.staging), Ok(None));
        for use_ in [DeviceOnly, StagingUpload, StagingReadback] {
            assert_eq!(place_buffer(use_, 256, ALL, &nv, Discrete).map(|p| p.staging), Ok(None), "{use_}");
        }
    }

    #[test]
    fn no_fitting_type_is_an_error() {
        let nv = nvidia_gtx1650();
        assert_eq!(
            place(StagingUpload, MIB, 1 << 1, &nv, Native),
            Err(PlacementError::NoMemoryType { use_: StagingUpload, type_bits: 1 << 1 })
        );
        assert_eq!(
            place(DeviceOnly, MIB, 0, &nv, Discrete),
            Err(PlacementError::NoMemoryType { use_: DeviceOnly, type_bits: 0 })
        );
        // Bits beyond the table are ignored, not indexed.
        assert!(matches!(place(DeviceOnly, MIB, 1 << 31, &nv, Native), Err(PlacementError::NoMemoryType { .. })));
        let message = place(StagingReadback, MIB, 0x2, &nv, Native).map_err(|e| e.to_string());
        assert_eq!(
            message,
            Err("no memory type can hold staging readback memory (the resource allows memoryTypeBits 0x2)".into())
        );
    }

    #[test]
    fn larger_than_the_heap_is_an_error() {
        let t = lavapipe();
        assert_eq!(
            place(DeviceOnly, 16 * GIB, ALL, &t, Native),
            Err(PlacementError::ExceedsHeap { use_: DeviceOnly, size: 16 * GIB, heap: 0, heap_size: 16366075904 })
        );
        let nv = nvidia_gtx1650();
        assert!(matches!(
            place(StagingUpload, 7 * GIB, ALL, &nv, Native),
            Err(PlacementError::ExceedsHeap { heap: 1, .. })
        ));
    }

    #[test]
    fn protected_and_lazily_allocated_types() {
        // A type list in the shape of a tiler: lazily allocated and protected variants.
        let t = MemoryTable {
            heaps: vec![heap(4 * GIB, 0x1, 3 * GIB, 0)],
            types: vec![ty(0x11, 0), ty(0x21, 0), ty(0x1, 0), ty(0xf, 0), ty(0x27, 0)],
        };
        assert_eq!(placed(DeviceOnly, MIB, ALL, &t, Native), (2, Staged, false));
        // Lazily allocated only as the last resort (a transient attachment allowing nothing else).
        assert_eq!(placed(DeviceOnly, MIB, 0b11, &t, Native), (0, Staged, false));
        // Protected never.
        assert!(place(DeviceOnly, MIB, 0b10, &t, Native).is_err());
        assert!(place(StagingUpload, MIB, 1 << 4, &t, Native).is_err());
    }

    #[test]
    fn device_budget_is_the_largest_device_heap() {
        let nv = nvidia_gtx1650();
        assert_eq!(nv.device_budget(), 3522376500);
        let mut no_ext = nv.clone();
        no_ext.heaps.iter_mut().for_each(|h| h.budget = None);
        assert_eq!(no_ext.device_budget(), 4143972352 - 4143972352 / 5);
        assert_eq!(amd_rx6600().device_budget(), 7495388160 - 524288);
        assert_eq!(lavapipe().device_budget(), 16366075904 - 4389470208);
        assert_eq!(MemoryTable { types: vec![], heaps: vec![] }.device_budget(), 0);
    }

    #[test]
    fn table_from_vulkan_properties() {
        let mut props =
            vk::PhysicalDeviceMemoryProperties { memory_type_count: 2, memory_heap_count: 2, ..Default::default() };
        props.memory_types[0] = vk::MemoryType { property_flags: vk::MemoryPropertyFlags::DEVICE_LOCAL, heap_index: 0 };
        props.memory_types[1] = vk::MemoryType { property_flags: vk::MemoryPropertyFlags::HOST_VISIBLE, heap_index: 1 };
        props.memory_heaps[0] = vk::MemoryHeap { size: 8 * GIB, flags: vk::MemoryHeapFlags::DEVICE_LOCAL };
        props.memory_heaps[1] = vk::MemoryHeap { size: 16 * GIB, flags: vk::MemoryHeapFlags::empty() };
        let without = MemoryTable::from_vk(&props, None);
        assert_eq!(without.types, vec![ty(0x1, 0), ty(0x2, 1)]);
        assert_eq!(without.heaps.len(), 2);
        assert_eq!(without.heaps[0].budget, None);
        assert_eq!(without.device_budget(), 8 * GIB - 8 * GIB / 5);

        let mut budget = vk::PhysicalDeviceMemoryBudgetPropertiesEXT::default();
        budget.heap_budget[0] = 7 * GIB;
        budget.heap_usage[0] = GIB;
        // A usage above the budget (another process grew) leaves nothing, not an underflow.
        budget.heap_budget[1] = GIB;
        budget.heap_usage[1] = 2 * GIB;
        let with = MemoryTable::from_vk(&props, Some(&budget));
        assert_eq!(with.heaps[0].budget, Some(6 * GIB));
        assert_eq!(with.heaps[1].budget, Some(0));
        assert_eq!(with.device_budget(), 6 * GIB);

        // Counts beyond the arrays (a broken driver) do not panic.
        props.memory_type_count = 99;
        props.memory_heap_count = 99;
        let broken = MemoryTable::from_vk(&props, None);
        assert_eq!((broken.types.len(), broken.heaps.len()), (vk::MAX_MEMORY_TYPES, vk::MAX_MEMORY_HEAPS));
    }

    #[test]
    fn memory_model_values() {
        assert_eq!(MemoryModel::parse(""), Ok(Native));
        assert_eq!(MemoryModel::parse("native"), Ok(Native));
        assert_eq!(MemoryModel::parse("discrete"), Ok(Discrete));
        let err = MemoryModel::parse("Discrete").unwrap_err();
        assert!(err.contains("THUMBGAL_MEMORY") && err.contains("native, discrete"), "{err}");
    }

    #[test]
    fn non_coherent_ranges() {
        // Atom 64 in a 1024-byte allocation.
        assert_eq!(non_coherent_range(10, 20, 1024, 64), (0, 64));
        assert_eq!(non_coherent_range(64, 64, 1024, 64), (64, 64));
        assert_eq!(non_coherent_range(100, 1, 1024, 64), (64, 64));
        assert_eq!(non_coherent_range(63, 2, 1024, 64), (0, 128));
        // Ending at (or rounded up to, or past) the end of the allocation: VK_WHOLE_SIZE.
        assert_eq!(non_coherent_range(1000, 24, 1024, 64), (960, vk::WHOLE_SIZE));
        assert_eq!(non_coherent_range(1000, 10, 1024, 64), (960, vk::WHOLE_SIZE));
        assert_eq!(non_coherent_range(0, 5000, 1024, 64), (0, vk::WHOLE_SIZE));
        assert_eq!(non_coherent_range(0, u64::MAX, 1024, 64), (0, vk::WHOLE_SIZE));
        // Atom 256 in an allocation that is not a multiple of it.
        assert_eq!(non_coherent_range(0, 100, 1000, 256), (0, 256));
        assert_eq!(non_coherent_range(300, 300, 1000, 256), (256, 512));
        assert_eq!(non_coherent_range(900, 50, 1000, 256), (768, vk::WHOLE_SIZE));
        // Zero length: nothing to flush.
        assert_eq!(non_coherent_range(100, 0, 1024, 64), (64, 0));
        assert_eq!(non_coherent_range(0, 0, 1024, 256), (0, 0));
        // Atom 1 (and a degenerate 0) leave the range as it is.
        assert_eq!(non_coherent_range(3, 5, 1024, 1), (3, 5));
        assert_eq!(non_coherent_range(3, 5, 1024, 0), (3, 5));
    }
}
