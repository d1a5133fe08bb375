//! The Vulkan engine: context, shaders (SPIR-V compiled at build time), the pipeline cache on
//! disk, resources, the layered visibility pass and the attribute reductions, behind the
//! [`AttributeEngine`] façade.
//!
//! Seams: [`context`](GpuContext) (instance, device choice with reasons, the queue behind a
//! lock, memory table), `memory` (placement: a pure function of use, size and memory table),
//! `resources` (buffers with staging twins, images), `prepare` (meshes, jobs, job records),
//! `batch` (budgets, batch plans, per-slot resources), `passes` (recording of visibility,
//! reduction, thumbnails, readback) and `sync` (submission, fences with timeouts, barriers).

mod allocator;
mod batch;
mod context;
mod descriptors;
mod engine;
pub mod memory;
mod passes;
mod pipeline_cache;
mod pipelines;
mod prepare;
mod resources;
mod shader;
mod shader_variants;
mod sync;

pub use batch::MeshBatcher;
/// What a batch reads back besides the vectors.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Readback {
    /// Only the attribute vectors (the analysis path).
    Vectors,
    /// Also every visibility layer and every layer's counters (CPU reference, tests).
    Everything,
    /// Only the visibility layers, with no GPU reduction at all: the input of the CPU
    /// reference path that benchmarks compare against.
    LayersOnly,
    /// Nothing: raster only, the floor benchmarks compare whole runs against.
    RasterOnly,
}

impl Readback {
    pub fn copies_layers(self) -> bool {
        matches!(self, Readback::Everything | Readback::LayersOnly)
    }

    pub fn reduces_on_gpu(self) -> bool {
        matches!(self, Readback::Vectors | Readback::Everything)
    }
}

/// Batches in flight at once: one on the GPU while the next is uploaded. The engine has a slot,
/// and the passes a descriptor set, for each.
pub const BATCHES_IN_FLIGHT: usize = 2;

pub use context::{
    validation_message_count, DeviceInfo, DeviceKind, DeviceReport, DeviceSelector, GpuContext, GpuOptions,
};
pub use engine::{
    AttributeEngine, BatchOutput, BatchTicket, EngineConfig, Evaluation, PassTimings, ReductionStrategy,
    LAYER_IMAGE_SAMPLES, THUMBNAIL_SUPERSAMPLE,
};
pub use memory::MemoryModel;
pub use prepare::{compact_meshes, job_record, Job, PreparedMesh};

use ash::vk;

/// Names the Vulkan call a failed result came from, so every error says what failed.
pub(crate) trait VkCall<T> {
    fn call(self, call: &'static str) -> Result<T, GpuError>;
}

impl<T> VkCall<T> for Result<T, vk::Result> {
    fn call(self, call: &'static str) -> Result<T, GpuError> {
        self.map_err(|result| GpuError::from_vk(call, result, 0))
    }
}

impl GpuError {
    /// The error for `result` returned by `call`; `needed` is the allocation size, if any.
    pub(crate) fn from_vk(call: &'static str, result: vk::Result, needed: u64) -> GpuError {
        match result {
            vk::Result::ERROR_DEVICE_LOST => GpuError::DeviceLost { call },
            vk::Result::ERROR_OUT_OF_DEVICE_MEMORY => GpuError::OutOfMemory { call, kind: "device", needed },
            vk::Result::ERROR_OUT_OF_HOST_MEMORY => GpuError::OutOfMemory { call, kind: "host", needed },
            result => GpuError::Vulkan { call, result },
        }
    }
}

impl GpuError {
    /// Whether the error is caused by the input (a model too large for the device, bad
    /// geometry, an impossible resolution) rather than by the device or the engine.
    pub fn is_bad_input(&self) -> bool {
        matches!(
            self,
            GpuError::BadModel(_)
                | GpuError::TooManyTerminals { .. }
                | GpuError::ModelTooLarge { .. }
                | GpuError::ZernikeBasisTooLarge { .. }
                | GpuError::ZernikeBasisExceedsBudget { .. }
                | GpuError::BadResolution { .. }
                | GpuError::BadImageSize { .. }
                | GpuError::DeviceNotFound { .. }
                | GpuError::NoTexelBuffers { .. }
                | GpuError::Placement(memory::PlacementError::ExceedsHeap { .. })
        )
    }
}

#[derive(Debug, thiserror::Error)]
pub enum GpuError {
    #[error("no Vulkan loader found ({0}); install the packages libvulkan1 and mesa-vulkan-drivers (lavapipe), e.g. with ./scripts/setup")]
    NoLoader(String),
    #[error("no Vulkan 1.3 device with the features thumbgal needs; for the CPU driver install mesa-vulkan-drivers (lavapipe), e.g. with ./scripts/setup")]
    NoDevice,
    #[error("no Vulkan device has what thumbgal needs: {available}")]
    NoUsableDevice { available: String },
    #[error("another thread panicked while it held the GPU queue")]
    QueuePoisoned,
    #[error("no Vulkan device matches --device {wanted}; available: {available}")]
    DeviceNotFound { wanted: String, available: String },
    #[error("the Khronos validation layer is not installed; install vulkan-validationlayers (./scripts/setup)")]
    NoValidationLayer,
    #[error("{call} failed: {result}")]
    Vulkan { call: &'static str, result: vk::Result },
    #[error("the GPU was lost during {call} (VK_ERROR_DEVICE_LOST: a driver reset, a hang or a crash); this run's results are discarded")]
    DeviceLost { call: &'static str },
    #[error("the GPU did not finish a batch within {seconds} s (set THUMBGAL_GPU_TIMEOUT to wait longer); this run's results are discarded")]
    Timeout { seconds: f64 },
    #[error("out of {kind} memory in {call}: {needed} bytes; lower --res, --thumb-res or the number of views, or use a smaller model")]
    OutOfMemory { call: &'static str, kind: &'static str, needed: u64 },
    #[error("internal error: the {0} buffer was used before it was allocated")]
    BufferMissing(&'static str),
    #[error("internal error: a batch slot was bound or recorded before its render target was made")]
    TargetMissing,
    #[error("internal error: {bytes} bytes of thumbnail pixels are not a {size}×{size} RGBA image")]
    ThumbnailSize { bytes: usize, size: u32 },
    #[error("memory placement")]
    Placement(#[from] memory::PlacementError),
    #[error("{0}")]
    Shader(String),
    #[error("resolution {resolution} is outside 1..={max} for this device")]
    BadResolution { resolution: u32, max: u32 },
    #[error("images of {size}² cannot be shaded from layers of {resolution}²: the size must be within 1..={resolution}, and the layers at most {max_side}²")]
    BadImageSize { size: u32, resolution: u32, max_side: u32 },
    #[error("a batch of {jobs} jobs exceeds its capacity of {capacity}")]
    BatchTooLarge { jobs: usize, capacity: usize },
    #[error("the model has {faces} faces: one view of it needs a {needed}-byte buffer binding, more than this device's maxStorageBufferRange of {limit} bytes")]
    ModelTooLarge { faces: usize, needed: u64, limit: u64 },
    #[error("Zernike moments at resolution {resolution} need a {needed}-byte basis table, more than this device's maxStorageBufferRange of {limit} bytes: use a resolution of at most {max}")]
    ZernikeBasisTooLarge { resolution: u32, needed: u64, limit: u64, max: u32 },
    #[error("Zernike moments at resolution {resolution} need a {needed}-byte basis table (staging copy included), which leaves no room for a batch in the memory budget of {budget} bytes: use a lower --res or descriptors without Zernike moments")]
    ZernikeBasisExceedsBudget { resolution: u32, needed: u64, budget: u64 },
    #[error("job {job} has another focal length than job 0; a batch shares one pixel-weight table")]
    MixedFocalLengths { job: usize },
    #[error("job {job} refers to mesh {mesh}, which is not in the batch")]
    BadJob { job: usize, mesh: usize },
    #[error("the model has {found} terminal types; at most {max} are supported")]
    TooManyTerminals { found: usize, max: usize },
    #[error("invalid model: {0}")]
    BadModel(String),
    #[error("a texel-buffer view of {texels} texels exceeds this device's maxTexelBufferElements of {limit}")]
    TexelViewTooLarge { texels: u64, limit: u64 },
    #[error("the {strategy} strategy reads uniform texel buffers of R32G32B32A32_UINT, R32_UINT and R32_SFLOAT, which this device does not support; choose another --strategy")]
    NoTexelBuffers { strategy: &'static str },
    #[error("both batch slots are in flight: collect a batch before submitting another")]
    BatchSlotBusy,
    #[error("a batch needs at least one job")]
    EmptyBatch,
    #[error("no batch is in flight in this slot")]
    NoBatchInFlight,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vulkan_errors_name_the_call_and_lost_devices_are_their_own_error() {
        let e = Err::<(), _>(vk::Result::ERROR_INITIALIZATION_FAILED).call("vkQueueSubmit").unwrap_err();
        assert!(e.to_string().starts_with("vkQueueSubmit failed"), "{e}");
        let lost = Err::<(), _>(vk::Result::ERROR_DEVICE_LOST).call("vkWaitForFences").unwrap_err();
        assert!(matches!(lost, GpuError::DeviceLost { call: "vkWaitForFences" }));
        assert!(lost.to_string().contains("VK_ERROR_DEVICE_LOST"), "{lost}");
        assert!(!lost.is_bad_input(), "a lost device is not the user's fault");
        let oom = GpuError::from_vk("vkAllocateMemory", vk::Result::ERROR_OUT_OF_DEVICE_MEMORY, 1 << 30);
        assert!(oom.to_string().contains("1073741824 bytes"), "{oom}");
    }

    #[test]
    fn placement_errors_keep_their_cause_and_a_heap_too_small_for_the_input_is_bad_input() {
        use std::error::Error;
        let exceeds = memory::PlacementError::ExceedsHeap {
            use_: memory::MemoryUse::DeviceOnly,
            size: 1 << 40,
            heap: 0,
            heap_size: 1 << 30,
        };
        let e = GpuError::from(exceeds.clone());
        let source = e.source().and_then(|s| s.downcast_ref::<memory::PlacementError>());
        assert_eq!(source, Some(&exceeds), "the placement error is the source, not flattened into a string");
        assert!(e.is_bad_input(), "an allocation larger than the heap comes from the resolution or the model");
        let none =
            GpuError::from(memory::PlacementError::NoMemoryType { use_: memory::MemoryUse::Upload, type_bits: 0 });
        assert!(!none.is_bad_input(), "a device without a fitting memory type is not the user's fault");
        assert!(none.source().is_some_and(|s| s.to_string().contains("memoryTypeBits 0x0")), "{none:?}");
    }

    #[test]
    fn broken_invariants_are_internal_errors_that_say_what_broke() {
        let cases = [
            (GpuError::BufferMissing("pixel weights"), "the pixel weights buffer"),
            (GpuError::TargetMissing, "render target"),
            (GpuError::ThumbnailSize { bytes: 100, size: 8 }, "100 bytes of thumbnail pixels are not a 8×8"),
        ];
        for (e, text) in cases {
            let message = e.to_string();
            assert!(message.starts_with("internal error: ") && message.contains(text), "{message}");
            assert!(!e.is_bad_input(), "{message}");
        }
    }
}
