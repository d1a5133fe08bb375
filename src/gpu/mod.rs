//! The Vulkan engine: context, shaders, resources, the layered visibility pass and the
//! attribute reductions.

mod context;
mod engine;
pub mod layout;
mod pipelines;
mod resources;
mod shader;

pub use context::{validation_message_count, DeviceInfo, DeviceSelector, GpuContext, GpuOptions};
pub use engine::{
    job_record, AttributeEngine, BatchOutput, BatchTicket, EngineConfig, Job, PassTimings, PreparedMesh, Readback,
    ReductionStrategy, THUMBNAIL_SUPERSAMPLE,
};
pub use shader::ShaderCompiler;

use ash::vk;

#[derive(Debug, thiserror::Error)]
pub enum GpuError {
    #[error("no Vulkan loader found ({0}); install the packages libvulkan1 and mesa-vulkan-drivers (lavapipe), e.g. with ./scripts/setup")]
    NoLoader(String),
    #[error("no Vulkan 1.3 device with the features thumbgal needs; for the CPU driver install mesa-vulkan-drivers (lavapipe), e.g. with ./scripts/setup")]
    NoDevice,
    #[error("no Vulkan device matches --device {wanted}; available: {available}")]
    DeviceNotFound { wanted: String, available: String },
    #[error("the Khronos validation layer is not installed; install vulkan-validationlayers (./scripts/setup)")]
    NoValidationLayer,
    #[error("Vulkan call failed: {0}")]
    Vulkan(#[from] vk::Result),
    #[error("no suitable memory type for a buffer or image")]
    NoMemoryType,
    #[error("{0}")]
    Shader(String),
    #[error("resolution {resolution} is outside 1..={max} for this device")]
    BadResolution { resolution: u32, max: u32 },
    #[error("a batch of {jobs} jobs exceeds its capacity of {capacity}")]
    BatchTooLarge { jobs: usize, capacity: usize },
    #[error("job {job} refers to mesh {mesh}, which is not in the batch")]
    BadJob { job: usize, mesh: usize },
    #[error("the model has {found} terminal types; at most {max} are supported")]
    TooManyTerminals { found: usize, max: usize },
    #[error("invalid model: {0}")]
    BadModel(String),
    #[error("both batch slots are in flight: collect a batch before submitting another")]
    BatchSlotBusy,
    #[error("a batch needs at least one job")]
    EmptyBatch,
    #[error("no batch is in flight in this slot")]
    NoBatchInFlight,
}
