//! The Vulkan instance, optional validation layer, device choice and the one queue.

use std::ffi::{c_void, CStr};
use std::mem::ManuallyDrop;
use std::str::FromStr;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;

use ash::ext::debug_utils;
use ash::vk;

use super::allocator::{Allocation, BlockAllocator, BufferMemoryRequest};
use super::memory::{place, place_buffer, BufferPlacement, MemoryModel, MemoryTable, MemoryUse, Placement};
use super::pipeline_cache::{CacheIdentity, PipelineCache};
use super::{GpuError, VkCall};

const VALIDATION_LAYER: &CStr = c"VK_LAYER_KHRONOS_validation";

/// Which physical device to use (`--device`).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub enum DeviceSelector {
    /// Discrete, then integrated, then virtual, then CPU (lavapipe).
    #[default]
    Auto,
    Discrete,
    Integrated,
    Cpu,
    /// A case-insensitive substring of the device name.
    Name(String),
}

impl std::fmt::Display for DeviceSelector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            DeviceSelector::Auto => f.write_str("auto"),
            DeviceSelector::Discrete => f.write_str("discrete"),
            DeviceSelector::Integrated => f.write_str("integrated"),
            DeviceSelector::Cpu => f.write_str("cpu"),
            DeviceSelector::Name(n) => f.write_str(n),
        }
    }
}

impl FromStr for DeviceSelector {
    type Err = std::convert::Infallible;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Ok(match s.to_ascii_lowercase().as_str() {
            "auto" => DeviceSelector::Auto,
            "discrete" => DeviceSelector::Discrete,
            "integrated" => DeviceSelector::Integrated,
            "cpu" => DeviceSelector::Cpu,
            _ => DeviceSelector::Name(s.to_owned()),
        })
    }
}

#[derive(Clone, Debug, Default)]
pub struct GpuOptions {
    pub device: DeviceSelector,
    /// Turn on the Khronos validation layer and record every warning and error it reports.
    pub validation: bool,
    /// How buffers reach the host: the device's own memory model, or the discrete-GPU one
    /// forced on any device (`THUMBGAL_MEMORY=discrete`).
    pub memory: MemoryModel,
}

/// What the rest of the engine needs to know about the chosen device.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct DeviceInfo {
    pub name: String,
    pub kind: DeviceKind,
    pub api_version: String,
    pub driver: String,
    /// Nanoseconds per timestamp tick.
    pub timestamp_period_ns: f32,
    pub max_layers: u32,
    pub max_image_side: u32,
    pub max_workgroups_z: u32,
    pub subgroup_size: u32,
    /// Largest range one storage-buffer binding may cover.
    pub max_storage_buffer_range: u64,
    /// Alignment of flushes and invalidations of non-coherent mapped memory.
    pub non_coherent_atom_size: u64,
    /// Largest single allocation the driver accepts.
    pub max_allocation_size: u64,
    /// Largest draw count of one indirect multi-draw.
    pub max_draw_indirect_count: u32,
    /// Texels one texel-buffer view may cover.
    pub max_texel_buffer_elements: u64,
    /// Whether R32G32B32A32_UINT, R32_UINT and R32_SFLOAT can back uniform texel buffers (the
    /// formats the layer-texels strategy reads through; required by the Vulkan spec, still
    /// checked).
    pub texel_buffers: bool,
    /// Largest side and layer count of a linear-tiled visibility-id image (format and usage as
    /// the optimal one; 0: none), which layer-texels reads in place on CPU devices.
    pub linear_id_side: u32,
    pub linear_id_layers: u32,
}

/// Validation messages reported in this process by any context (the binary fails when this is
/// non-zero, so tests that run it fail on any message too).
static VALIDATION_MESSAGES: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);

/// How many warnings and errors the validation layer has reported in this process.
pub fn validation_message_count() -> usize {
    VALIDATION_MESSAGES.load(std::sync::atomic::Ordering::Relaxed)
}

/// Messages the validation layer reported, kept for tests to assert on.
#[derive(Default)]
struct ValidationLog {
    messages: Mutex<Vec<String>>,
}

/// Owns the instance, the debug messenger and the logical device; every other Vulkan object
/// holds an `Arc<GpuContext>` so this is destroyed last.
pub struct GpuContext {
    pub(crate) device: ash::Device,
    /// The one queue. Vulkan requires external synchronisation of a queue across threads, and
    /// engines sharing this context may live on different threads: every submit and every
    /// wait-idle takes this lock.
    pub(crate) queue: Mutex<vk::Queue>,
    pub(crate) queue_family: u32,
    pub(crate) memory: MemoryTable,
    pub(crate) memory_model: MemoryModel,
    /// Bytes of device memory this context has allocated and not yet freed.
    allocated: AtomicU64,
    /// The shared blocks small buffers are sub-allocated from.
    blocks: BlockAllocator,
    /// The one pipeline cache every pipeline is created through; destroyed in Drop before the
    /// device.
    pipeline_cache: ManuallyDrop<PipelineCache>,
    pub info: DeviceInfo,
    debug: Option<(debug_utils::Instance, vk::DebugUtilsMessengerEXT)>,
    instance: ash::Instance,
    _entry: ash::Entry,
    // Boxed so its address, handed to the messenger, stays put; dropped after the messenger.
    log: Box<ValidationLog>,
}

/// SAFETY (for the callback as a whole): the loader calls this with valid callback data for the
/// duration of the call, and `user` is the `ValidationLog` boxed in `GpuContext`, which outlives
/// the messenger.
unsafe extern "system" fn record_message(
    severity: vk::DebugUtilsMessageSeverityFlagsEXT,
    _types: vk::DebugUtilsMessageTypeFlagsEXT,
    data: *const vk::DebugUtilsMessengerCallbackDataEXT<'_>,
    user: *mut c_void,
) -> vk::Bool32 {
    // SAFETY: see the function comment; null pointers are checked before use.
    let text = unsafe {
        if data.is_null() || (*data).p_message.is_null() {
            String::from("(no message)")
        } else {
            CStr::from_ptr((*data).p_message).to_string_lossy().into_owned()
        }
    };
    let line = format!("{severity:?}: {text}");
    eprintln!("vulkan: {line}");
    VALIDATION_MESSAGES.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    // SAFETY: see the function comment.
    if let Some(log) = unsafe { (user as *const ValidationLog).as_ref() } {
        if let Ok(mut m) = log.messages.lock() {
            m.push(line);
        }
    }
    vk::FALSE
}

/// One physical device as `thumbgal devices` shows it.
#[derive(Clone, Debug, serde::Serialize)]
pub struct DeviceReport {
    pub name: String,
    pub kind: DeviceKind,
    /// What thumbgal needs and the device lacks; empty when it is usable.
    pub missing: Vec<String>,
}

/// The formats the passes render into, with the uses they need.
const FORMAT_NEEDS: [(vk::Format, &str, vk::FormatFeatureFlags); 2] = [
    (
        super::pipelines::VISIBILITY_FORMAT,
        "R32_UINT colour attachment + storage image + transfer source",
        vk::FormatFeatureFlags::from_raw(
            vk::FormatFeatureFlags::COLOR_ATTACHMENT.as_raw()
                | vk::FormatFeatureFlags::STORAGE_IMAGE.as_raw()
                | vk::FormatFeatureFlags::TRANSFER_SRC.as_raw(),
        ),
    ),
    (super::pipelines::DEPTH_FORMAT, "D32_SFLOAT depth attachment", vk::FormatFeatureFlags::DEPTH_STENCIL_ATTACHMENT),
];

/// Everything the shaders and passes use that Vulkan 1.3 does not guarantee, each named as
/// `thumbgal devices` reports it; empty when the device has all of it.
fn missing_requirements(instance: &ash::Instance, physical: vk::PhysicalDevice) -> Vec<String> {
    let mut v12 = vk::PhysicalDeviceVulkan12Features::default();
    let mut v13 = vk::PhysicalDeviceVulkan13Features::default();
    let mut features = vk::PhysicalDeviceFeatures2::default().push_next(&mut v12).push_next(&mut v13);
    // SAFETY: the chain points at locals that outlive the call.
    unsafe { instance.get_physical_device_features2(physical, &mut features) };
    let f = features.features;
    let mut subgroup = vk::PhysicalDeviceSubgroupProperties::default();
    let mut props = vk::PhysicalDeviceProperties2::default().push_next(&mut subgroup);
    // SAFETY: as above.
    unsafe { instance.get_physical_device_properties2(physical, &mut props) };
    let limits = props.properties.limits;
    let on = |b: vk::Bool32| b == vk::TRUE;
    let mut missing: Vec<String> = [
        (on(f.multi_draw_indirect), "multiDrawIndirect"),
        (on(f.draw_indirect_first_instance), "drawIndirectFirstInstance"),
        (on(f.shader_int64), "shaderInt64"),
        (on(v12.shader_output_layer), "shaderOutputLayer"),
        (on(v12.shader_buffer_int64_atomics), "shaderBufferInt64Atomics"),
        (on(v13.dynamic_rendering), "dynamicRendering"),
        (on(v13.synchronization2), "synchronization2"),
        (subgroup.supported_stages.contains(vk::ShaderStageFlags::COMPUTE), "subgroup operations in compute shaders"),
    ]
    .into_iter()
    .filter(|(ok, _)| !ok)
    .map(|(_, name)| name.to_owned())
    .collect();
    for (op, name) in [
        (vk::SubgroupFeatureFlags::BASIC, "BASIC"),
        (vk::SubgroupFeatureFlags::ARITHMETIC, "ARITHMETIC"),
        (vk::SubgroupFeatureFlags::VOTE, "VOTE"),
        (vk::SubgroupFeatureFlags::SHUFFLE_RELATIVE, "SHUFFLE_RELATIVE"),
    ] {
        if !subgroup.supported_operations.contains(op) {
            missing.push(format!("subgroup operations {name}"));
        }
    }
    for (format, what, needed) in FORMAT_NEEDS {
        // SAFETY: plain query on a live physical device.
        let props = unsafe { instance.get_physical_device_format_properties(physical, format) };
        if !props.optimal_tiling_features.contains(needed) {
            missing.push(what.to_owned());
        }
    }
    if limits.max_compute_work_group_invocations < crate::analysis::abi::GROUP_WIDTH {
        missing.push(format!("{} invocations per workgroup", crate::analysis::abi::GROUP_WIDTH));
    }
    missing
}

struct Candidate {
    physical: vk::PhysicalDevice,
    name: String,
    kind: vk::PhysicalDeviceType,
    queue_family: u32,
}

fn kind_rank(kind: vk::PhysicalDeviceType) -> u32 {
    match kind {
        vk::PhysicalDeviceType::DISCRETE_GPU => 4,
        vk::PhysicalDeviceType::INTEGRATED_GPU => 3,
        vk::PhysicalDeviceType::VIRTUAL_GPU => 2,
        vk::PhysicalDeviceType::CPU => 1,
        _ => 0,
    }
}

/// What kind of device a physical device is (`VkPhysicalDeviceType`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum DeviceKind {
    Discrete,
    Integrated,
    Virtual,
    /// A driver that runs on the CPU, such as lavapipe.
    Cpu,
    #[default]
    Other,
}

impl DeviceKind {
    pub fn name(self) -> &'static str {
        match self {
            DeviceKind::Discrete => "discrete",
            DeviceKind::Integrated => "integrated",
            DeviceKind::Virtual => "virtual",
            DeviceKind::Cpu => "cpu",
            DeviceKind::Other => "other",
        }
    }
}

impl From<vk::PhysicalDeviceType> for DeviceKind {
    fn from(kind: vk::PhysicalDeviceType) -> Self {
        match kind {
            vk::PhysicalDeviceType::DISCRETE_GPU => DeviceKind::Discrete,
            vk::PhysicalDeviceType::INTEGRATED_GPU => DeviceKind::Integrated,
            vk::PhysicalDeviceType::VIRTUAL_GPU => DeviceKind::Virtual,
            vk::PhysicalDeviceType::CPU => DeviceKind::Cpu,
            _ => DeviceKind::Other,
        }
    }
}

impl std::fmt::Display for DeviceKind {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl GpuContext {
    pub fn new(options: &GpuOptions) -> Result<Self, GpuError> {
        // SAFETY: loading the Vulkan loader library runs its initialisers; nothing else in this
        // process is calling into it yet.
        let entry = unsafe { ash::Entry::load() }.map_err(|e| GpuError::NoLoader(e.to_string()))?;
        let log = Box::<ValidationLog>::default();

        let mut layers = Vec::new();
        let mut extensions = Vec::new();
        if options.validation {
            // SAFETY: plain query on a loaded entry.
            let available =
                unsafe { entry.enumerate_instance_layer_properties() }.call("vkEnumerateInstanceLayerProperties")?;
            let found = available.iter().any(|l| l.layer_name_as_c_str().is_ok_and(|n| n == VALIDATION_LAYER));
            if !found {
                return Err(GpuError::NoValidationLayer);
            }
            layers.push(VALIDATION_LAYER.as_ptr());
            extensions.push(debug_utils::NAME.as_ptr());
        }

        let app = vk::ApplicationInfo::default()
            .application_name(c"thumbgal")
            .engine_name(c"thumbgal")
            .api_version(vk::API_VERSION_1_3);
        let mut messenger_info = vk::DebugUtilsMessengerCreateInfoEXT::default()
            .message_severity(
                vk::DebugUtilsMessageSeverityFlagsEXT::WARNING | vk::DebugUtilsMessageSeverityFlagsEXT::ERROR,
            )
            .message_type(
                vk::DebugUtilsMessageTypeFlagsEXT::GENERAL
                    | vk::DebugUtilsMessageTypeFlagsEXT::VALIDATION
                    | vk::DebugUtilsMessageTypeFlagsEXT::PERFORMANCE,
            )
            .pfn_user_callback(Some(record_message))
            .user_data(&*log as *const ValidationLog as *mut c_void);
        let mut instance_info = vk::InstanceCreateInfo::default()
            .application_info(&app)
            .enabled_layer_names(&layers)
            .enabled_extension_names(&extensions);
        if options.validation {
            // Chained so that messages from instance creation itself are caught too.
            instance_info = instance_info.push_next(&mut messenger_info);
        }
        // SAFETY: every pointer in the create info refers to locals that outlive the call.
        let instance = unsafe { entry.create_instance(&instance_info, None) }.call("vkCreateInstance")?;

        let debug = if options.validation {
            let loader = debug_utils::Instance::new(&entry, &instance);
            // SAFETY: the instance was created with VK_EXT_debug_utils; the user data outlives it.
            match unsafe { loader.create_debug_utils_messenger(&messenger_info, None) } {
                Ok(m) => Some((loader, m)),
                Err(e) => {
                    // SAFETY: nothing was created from the instance yet.
                    unsafe { instance.destroy_instance(None) };
                    return Err(GpuError::from_vk("vkCreateDebugUtilsMessengerEXT", e, 0));
                }
            }
        } else {
            None
        };

        match Self::open_device(&instance, &options.device) {
            Ok((device, candidate, info, memory, identity)) => {
                let pipeline_cache = ManuallyDrop::new(PipelineCache::open(&device, identity));
                // SAFETY: the queue family was requested with one queue at device creation.
                let queue = unsafe { device.get_device_queue(candidate.queue_family, 0) };
                Ok(GpuContext {
                    device,
                    queue: Mutex::new(queue),
                    queue_family: candidate.queue_family,
                    memory,
                    memory_model: options.memory,
                    allocated: AtomicU64::new(0),
                    blocks: BlockAllocator::default(),
                    pipeline_cache,
                    info,
                    debug,
                    instance,
                    _entry: entry,
                    log,
                })
            }
            Err(e) => {
                // SAFETY: no child objects of the instance remain besides the messenger.
                unsafe {
                    if let Some((loader, m)) = &debug {
                        loader.destroy_debug_utils_messenger(*m, None);
                    }
                    instance.destroy_instance(None);
                }
                Err(e)
            }
        }
    }

    /// Every physical device the loader reports, as [`DeviceReport`]s: usable ones and, for
    /// the others, why thumbgal passes them over (for `thumbgal devices` and `--device` errors).
    pub fn list_devices() -> Result<Vec<DeviceReport>, GpuError> {
        // Enumeration needs an instance; a throwaway one keeps this independent of any device
        // opened elsewhere.
        // SAFETY: see `new`.
        let entry = unsafe { ash::Entry::load() }.map_err(|e| GpuError::NoLoader(e.to_string()))?;
        let app = vk::ApplicationInfo::default().api_version(vk::API_VERSION_1_3);
        // SAFETY: the create info refers to a local that outlives the call.
        let instance =
            unsafe { entry.create_instance(&vk::InstanceCreateInfo::default().application_info(&app), None) }
                .call("vkCreateInstance")?;
        let result = Self::survey(&instance).map(|all| {
            all.into_iter()
                .map(|(c, missing)| DeviceReport { name: c.name, kind: DeviceKind::from(c.kind), missing })
                .collect()
        });
        // SAFETY: no child objects were created.
        unsafe { instance.destroy_instance(None) };
        result
    }

    /// Every physical device with what it lacks (empty: usable).
    fn survey(instance: &ash::Instance) -> Result<Vec<(Candidate, Vec<String>)>, GpuError> {
        // SAFETY: plain queries on a live instance.
        let physicals = unsafe { instance.enumerate_physical_devices() }.call("vkEnumeratePhysicalDevices")?;
        let mut out = Vec::new();
        for physical in physicals {
            // SAFETY: `physical` came from this instance.
            let props = unsafe { instance.get_physical_device_properties(physical) };
            let name = props.device_name_as_c_str().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
            // SAFETY: as above.
            let families = unsafe { instance.get_physical_device_queue_family_properties(physical) };
            let queue_family = families.iter().position(|f| {
                f.queue_flags.contains(vk::QueueFlags::GRAPHICS | vk::QueueFlags::COMPUTE) && f.timestamp_valid_bits > 0
            });
            let mut missing = if props.api_version < vk::API_VERSION_1_3 {
                vec![format!(
                    "Vulkan 1.3 (it has {}.{})",
                    vk::api_version_major(props.api_version),
                    vk::api_version_minor(props.api_version)
                )]
            } else {
                missing_requirements(instance, physical)
            };
            if queue_family.is_none() {
                missing.push("a graphics + compute queue with timestamps".to_owned());
            }
            let candidate =
                Candidate { physical, name, kind: props.device_type, queue_family: queue_family.unwrap_or(0) as u32 };
            out.push((candidate, missing));
        }
        Ok(out)
    }

    fn choose(survey: Vec<(Candidate, Vec<String>)>, selector: &DeviceSelector) -> Result<Candidate, GpuError> {
        let describe = |c: &Candidate, missing: &[String]| {
            if missing.is_empty() {
                format!("{} ({})", c.name, DeviceKind::from(c.kind))
            } else {
                format!("{} ({}; passed over: lacks {})", c.name, DeviceKind::from(c.kind), missing.join(", "))
            }
        };
        let available = survey.iter().map(|(c, m)| describe(c, m)).collect::<Vec<_>>().join("; ");
        if !survey.iter().any(|(_, missing)| missing.is_empty()) {
            return Err(if survey.is_empty() { GpuError::NoDevice } else { GpuError::NoUsableDevice { available } });
        }
        let wanted = |c: &Candidate| match selector {
            DeviceSelector::Auto => true,
            DeviceSelector::Discrete => c.kind == vk::PhysicalDeviceType::DISCRETE_GPU,
            DeviceSelector::Integrated => c.kind == vk::PhysicalDeviceType::INTEGRATED_GPU,
            DeviceSelector::Cpu => c.kind == vk::PhysicalDeviceType::CPU,
            DeviceSelector::Name(n) => c.name.to_lowercase().contains(&n.to_lowercase()),
        };
        survey
            .into_iter()
            .filter(|(c, missing)| missing.is_empty() && wanted(c))
            .map(|(c, _)| c)
            .max_by_key(|c| kind_rank(c.kind))
            .ok_or_else(|| GpuError::DeviceNotFound { wanted: selector.to_string(), available })
    }

    fn open_device(
        instance: &ash::Instance,
        selector: &DeviceSelector,
    ) -> Result<(ash::Device, Candidate, DeviceInfo, MemoryTable, CacheIdentity), GpuError> {
        let candidate = Self::choose(Self::survey(instance)?, selector)?;
        let physical = candidate.physical;
        let mut subgroup = vk::PhysicalDeviceSubgroupProperties::default();
        let mut driver = vk::PhysicalDeviceDriverProperties::default();
        let mut maintenance3 = vk::PhysicalDeviceMaintenance3Properties::default();
        let mut props2 = vk::PhysicalDeviceProperties2::default()
            .push_next(&mut subgroup)
            .push_next(&mut driver)
            .push_next(&mut maintenance3);
        // SAFETY: the chain points at locals that outlive the call.
        unsafe { instance.get_physical_device_properties2(physical, &mut props2) };
        let props = props2.properties;
        let limits = props.limits;
        let api = props.api_version;
        // SAFETY: plain query on a live physical device.
        let linear_ids = match unsafe {
            instance.get_physical_device_image_format_properties(
                physical,
                super::pipelines::VISIBILITY_FORMAT,
                vk::ImageType::TYPE_2D,
                vk::ImageTiling::LINEAR,
                super::pipelines::VISIBILITY_USAGE,
                vk::ImageCreateFlags::empty(),
            )
        } {
            Ok(props) => props,
            Err(vk::Result::ERROR_FORMAT_NOT_SUPPORTED) => vk::ImageFormatProperties::default(),
            Err(e) => return Err(e).call("vkGetPhysicalDeviceImageFormatProperties"),
        };
        let info = DeviceInfo {
            name: candidate.name.clone(),
            kind: DeviceKind::from(candidate.kind),
            api_version: format!(
                "{}.{}.{}",
                vk::api_version_major(api),
                vk::api_version_minor(api),
                vk::api_version_patch(api)
            ),
            driver: driver.driver_info_as_c_str().map(|d| d.to_string_lossy().into_owned()).unwrap_or_default(),
            timestamp_period_ns: limits.timestamp_period,
            max_layers: limits.max_framebuffer_layers.min(limits.max_image_array_layers),
            max_image_side: limits.max_image_dimension2_d.min(limits.max_framebuffer_width),
            max_workgroups_z: limits.max_compute_work_group_count[2],
            subgroup_size: subgroup.subgroup_size,
            max_storage_buffer_range: limits.max_storage_buffer_range as u64,
            non_coherent_atom_size: limits.non_coherent_atom_size.max(1),
            max_allocation_size: maintenance3.max_memory_allocation_size,
            max_draw_indirect_count: limits.max_draw_indirect_count,
            max_texel_buffer_elements: limits.max_texel_buffer_elements as u64,
            texel_buffers: [vk::Format::R32G32B32A32_UINT, vk::Format::R32_UINT, vk::Format::R32_SFLOAT]
                .into_iter()
                .all(|format| {
                    // SAFETY: plain query on a live physical device.
                    let props = unsafe { instance.get_physical_device_format_properties(physical, format) };
                    props.buffer_features.contains(vk::FormatFeatureFlags::UNIFORM_TEXEL_BUFFER)
                }),
            linear_id_side: linear_ids.max_extent.width.min(linear_ids.max_extent.height),
            linear_id_layers: linear_ids.max_array_layers,
        };
        // SAFETY: plain query on a live physical device.
        let extensions = unsafe { instance.enumerate_device_extension_properties(physical) }
            .call("vkEnumerateDeviceExtensionProperties")?;
        let has_budget = extensions.iter().any(|e| e.extension_name_as_c_str() == Ok(ash::ext::memory_budget::NAME));
        let mut budget = vk::PhysicalDeviceMemoryBudgetPropertiesEXT::default();
        let mut memory2 = vk::PhysicalDeviceMemoryProperties2::default();
        if has_budget {
            memory2 = memory2.push_next(&mut budget);
        }
        // SAFETY: the chain points at locals that outlive the call; the budget structure is only
        // chained when the device reports VK_EXT_memory_budget.
        unsafe { instance.get_physical_device_memory_properties2(physical, &mut memory2) };
        let memory = MemoryTable::from_vk(&memory2.memory_properties, has_budget.then_some(&budget));
        let device_extensions = if has_budget { vec![ash::ext::memory_budget::NAME.as_ptr()] } else { Vec::new() };

        let priorities = [1.0f32];
        let queues = [vk::DeviceQueueCreateInfo::default()
            .queue_family_index(candidate.queue_family)
            .queue_priorities(&priorities)];
        let base = vk::PhysicalDeviceFeatures::default()
            .multi_draw_indirect(true)
            .draw_indirect_first_instance(true)
            .shader_int64(true);
        let mut v12 =
            vk::PhysicalDeviceVulkan12Features::default().shader_output_layer(true).shader_buffer_int64_atomics(true);
        let mut v13 = vk::PhysicalDeviceVulkan13Features::default().dynamic_rendering(true).synchronization2(true);
        let mut features =
            vk::PhysicalDeviceFeatures2::default().features(base).push_next(&mut v12).push_next(&mut v13);
        let create = vk::DeviceCreateInfo::default()
            .queue_create_infos(&queues)
            .enabled_extension_names(&device_extensions)
            .push_next(&mut features);
        // SAFETY: every feature enabled was checked in `missing_requirements`; pointers are locals.
        let device = unsafe { instance.create_device(physical, &create, None) }.call("vkCreateDevice")?;
        Ok((device, candidate, info, memory, CacheIdentity::of(&props)))
    }

    /// The validation layer's warnings and errors so far (empty without validation).
    pub fn validation_messages(&self) -> Vec<String> {
        self.log.messages.lock().map(|m| m.clone()).unwrap_or_default()
    }

    /// The pipeline cache to create pipelines through (null where the driver made none).
    pub(crate) fn pipeline_cache(&self) -> vk::PipelineCache {
        self.pipeline_cache.handle()
    }

    /// Writes the pipeline cache to disk if pipelines were added to it (best effort).
    pub(crate) fn save_pipeline_cache(&self) {
        self.pipeline_cache.save();
    }

    /// Submits `submits` to the one queue, holding its lock.
    pub(crate) fn submit(&self, submits: &[vk::SubmitInfo], fence: vk::Fence) -> Result<(), GpuError> {
        let queue = self.queue.lock().map_err(|_| GpuError::QueuePoisoned)?;
        // SAFETY: the lock gives this thread the external synchronisation the queue needs; the
        // caller guarantees the command buffers are recorded and the fence is unsignalled.
        unsafe { self.device.queue_submit(*queue, submits, fence) }.call("vkQueueSubmit")
    }

    /// Waits until the device has finished all submitted work (for destruction paths).
    pub(crate) fn wait_idle(&self) -> Result<(), GpuError> {
        // Waiting for the device idle needs the queue externally synchronised as well.
        let _queue = self.queue.lock().map_err(|_| GpuError::QueuePoisoned)?;
        // SAFETY: the device is live; the lock excludes concurrent submits.
        unsafe { self.device.device_wait_idle() }.call("vkDeviceWaitIdle")
    }

    /// Where memory for `use_` of `size` bytes goes on this device (`type_bits` from the
    /// object's memory requirements).
    pub(crate) fn place(&self, use_: MemoryUse, size: u64, type_bits: u32) -> Result<Placement, GpuError> {
        Ok(place(use_, size, type_bits, &self.memory, self.memory_model)?)
    }

    /// The placement of a buffer from its memory requirements, with the staging twin it needs.
    pub(crate) fn place_buffer(&self, use_: MemoryUse, size: u64, type_bits: u32) -> Result<BufferPlacement, GpuError> {
        Ok(place_buffer(use_, size, type_bits, &self.memory, self.memory_model)?)
    }

    /// Device memory the engine may plan to use (VK_EXT_memory_budget where present).
    pub fn device_budget(&self) -> u64 {
        self.memory.device_budget()
    }

    /// Bytes this context has allocated and not freed.
    pub fn allocated_bytes(&self) -> u64 {
        self.allocated.load(Ordering::Relaxed)
    }

    /// Allocates `size` bytes of memory type `memory_type`; out-of-memory names the size.
    pub(crate) fn allocate(&self, size: u64, memory_type: u32) -> Result<vk::DeviceMemory, GpuError> {
        if size > self.info.max_allocation_size {
            return Err(GpuError::OutOfMemory { call: "vkAllocateMemory", kind: "device", needed: size });
        }
        let info = vk::MemoryAllocateInfo::default().allocation_size(size).memory_type_index(memory_type);
        // SAFETY: the size and type come from the object's memory requirements and placement.
        let memory = unsafe { self.device.allocate_memory(&info, None) }
            .map_err(|r| GpuError::from_vk("vkAllocateMemory", r, size))?;
        self.allocated.fetch_add(size, Ordering::Relaxed);
        Ok(memory)
    }

    /// Memory for a buffer: a range of a shared block of `memory_type` (mapped whole when
    /// `mapped`) or, for large buffers, memory of its own.
    pub(crate) fn allocate_buffer_memory(
        &self,
        requirements: vk::MemoryRequirements,
        memory_type: u32,
        mapped: bool,
    ) -> Result<Allocation, GpuError> {
        let request = BufferMemoryRequest { requirements, memory_type, mapped, atom: self.info.non_coherent_atom_size };
        self.blocks.allocate(
            &self.device,
            request,
            |size| self.allocate(size, memory_type),
            |memory, size| self.free(memory, size),
        )
    }

    /// Gives back memory from [`Self::allocate_buffer_memory`] (its buffer already destroyed).
    pub(crate) fn release_buffer_memory(&self, allocation: &Allocation) {
        self.blocks.release(allocation, |memory, size| self.free(memory, size));
    }

    /// Shared memory blocks in use (tests check that small buffers share them).
    pub fn shared_blocks(&self) -> usize {
        self.blocks.block_count()
    }

    /// Frees memory from [`Self::allocate`] (its objects already destroyed).
    pub(crate) fn free(&self, memory: vk::DeviceMemory, size: u64) {
        // SAFETY: the caller destroyed every object bound to `memory` and waited for the GPU.
        unsafe { self.device.free_memory(memory, None) };
        self.allocated.fetch_sub(size, Ordering::Relaxed);
    }
}

impl Drop for GpuContext {
    fn drop(&mut self) {
        // SAFETY: every object created from the device holds an Arc to this context, so none is
        // alive any more, but the pipeline cache this context owns, which is destroyed first and
        // not used after; waiting for idle makes sure no submitted work still runs.
        unsafe {
            // A lost device cannot be waited for any more; destruction is still allowed.
            let _ = self.wait_idle();
            ManuallyDrop::drop(&mut self.pipeline_cache);
            self.device.destroy_device(None);
            if let Some((loader, messenger)) = &self.debug {
                loader.destroy_debug_utils_messenger(*messenger, None);
            }
            self.instance.destroy_instance(None);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn candidate(name: &str, kind: vk::PhysicalDeviceType) -> Candidate {
        Candidate { physical: vk::PhysicalDevice::null(), name: name.to_owned(), kind, queue_family: 0 }
    }

    #[test]
    fn auto_prefers_a_usable_discrete_gpu_and_errors_say_what_a_device_lacks() {
        let survey = || {
            vec![
                (candidate("llvmpipe", vk::PhysicalDeviceType::CPU), vec![]),
                (
                    candidate("Old GPU", vk::PhysicalDeviceType::DISCRETE_GPU),
                    vec!["subgroup operations SHUFFLE_RELATIVE".into()],
                ),
                (candidate("iGPU", vk::PhysicalDeviceType::INTEGRATED_GPU), vec![]),
            ]
        };
        // The discrete GPU lacks a feature: auto takes the integrated one, never the broken one.
        assert_eq!(GpuContext::choose(survey(), &DeviceSelector::Auto).map(|c| c.name).ok(), Some("iGPU".into()));
        let err = GpuContext::choose(survey(), &DeviceSelector::Discrete).map(|c| c.name).expect_err("passed over");
        let text = err.to_string();
        assert!(text.contains("Old GPU (discrete; passed over: lacks subgroup operations SHUFFLE_RELATIVE)"), "{text}");
        let none =
            vec![(candidate("Old GPU", vk::PhysicalDeviceType::DISCRETE_GPU), vec!["Vulkan 1.3 (it has 1.1)".into()])];
        let err = GpuContext::choose(none, &DeviceSelector::Auto).map(|c| c.name).expect_err("nothing usable");
        assert!(matches!(err, GpuError::NoUsableDevice { .. }) && err.to_string().contains("Vulkan 1.3"), "{err}");
    }
}
