//! The Vulkan instance, optional validation layer, device choice and the one queue.

use std::ffi::{c_void, CStr};
use std::str::FromStr;
use std::sync::Mutex;

use ash::ext::debug_utils;
use ash::vk;

use super::GpuError;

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
}

/// What the rest of the engine needs to know about the chosen device.
#[derive(Clone, Debug, serde::Serialize)]
pub struct DeviceInfo {
    pub name: String,
    pub kind: String,
    pub api_version: String,
    pub driver: String,
    /// Nanoseconds per timestamp tick.
    pub timestamp_period_ns: f32,
    pub max_layers: u32,
    pub max_image_side: u32,
    pub max_workgroups_z: u32,
    pub subgroup_size: u32,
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
    pub(crate) queue: vk::Queue,
    pub(crate) queue_family: u32,
    pub(crate) memory_properties: vk::PhysicalDeviceMemoryProperties,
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

fn kind_name(kind: vk::PhysicalDeviceType) -> &'static str {
    match kind {
        vk::PhysicalDeviceType::DISCRETE_GPU => "discrete",
        vk::PhysicalDeviceType::INTEGRATED_GPU => "integrated",
        vk::PhysicalDeviceType::VIRTUAL_GPU => "virtual",
        vk::PhysicalDeviceType::CPU => "cpu",
        _ => "other",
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
            let available = unsafe { entry.enumerate_instance_layer_properties() }?;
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
        let instance = unsafe { entry.create_instance(&instance_info, None) }?;

        let debug = if options.validation {
            let loader = debug_utils::Instance::new(&entry, &instance);
            // SAFETY: the instance was created with VK_EXT_debug_utils; the user data outlives it.
            match unsafe { loader.create_debug_utils_messenger(&messenger_info, None) } {
                Ok(m) => Some((loader, m)),
                Err(e) => {
                    // SAFETY: nothing was created from the instance yet.
                    unsafe { instance.destroy_instance(None) };
                    return Err(e.into());
                }
            }
        } else {
            None
        };

        match Self::open_device(&instance, &options.device) {
            Ok((device, candidate, info, memory_properties)) => {
                // SAFETY: the queue family was requested with one queue at device creation.
                let queue = unsafe { device.get_device_queue(candidate.queue_family, 0) };
                Ok(GpuContext {
                    device,
                    queue,
                    queue_family: candidate.queue_family,
                    memory_properties,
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

    /// Every physical device that can run thumbgal, as (name, kind), for `--device` errors and
    /// for `scripts/profile`.
    pub fn list_devices() -> Result<Vec<(String, String)>, GpuError> {
        // Enumeration needs an instance; a throwaway one keeps this independent of any device
        // opened elsewhere.
        // SAFETY: see `new`.
        let entry = unsafe { ash::Entry::load() }.map_err(|e| GpuError::NoLoader(e.to_string()))?;
        let app = vk::ApplicationInfo::default().api_version(vk::API_VERSION_1_3);
        // SAFETY: the create info refers to a local that outlives the call.
        let instance =
            unsafe { entry.create_instance(&vk::InstanceCreateInfo::default().application_info(&app), None) }?;
        let result = Self::candidates(&instance)
            .map(|c| c.iter().map(|c| (c.name.clone(), kind_name(c.kind).to_owned())).collect());
        // SAFETY: no child objects were created.
        unsafe { instance.destroy_instance(None) };
        result
    }

    fn candidates(instance: &ash::Instance) -> Result<Vec<Candidate>, GpuError> {
        // SAFETY: plain queries on a live instance.
        let physicals = unsafe { instance.enumerate_physical_devices() }?;
        let mut out = Vec::new();
        for physical in physicals {
            // SAFETY: `physical` came from this instance.
            let props = unsafe { instance.get_physical_device_properties(physical) };
            let name = props.device_name_as_c_str().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
            if props.api_version < vk::API_VERSION_1_3 || !Self::supports_features(instance, physical) {
                continue;
            }
            // SAFETY: as above.
            let families = unsafe { instance.get_physical_device_queue_family_properties(physical) };
            let Some(queue_family) = families.iter().position(|f| {
                f.queue_flags.contains(vk::QueueFlags::GRAPHICS | vk::QueueFlags::COMPUTE) && f.timestamp_valid_bits > 0
            }) else {
                continue;
            };
            out.push(Candidate { physical, name, kind: props.device_type, queue_family: queue_family as u32 });
        }
        Ok(out)
    }

    fn supports_features(instance: &ash::Instance, physical: vk::PhysicalDevice) -> bool {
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
        let ops =
            vk::SubgroupFeatureFlags::BASIC | vk::SubgroupFeatureFlags::ARITHMETIC | vk::SubgroupFeatureFlags::VOTE;
        f.multi_draw_indirect == vk::TRUE
            && f.draw_indirect_first_instance == vk::TRUE
            && f.shader_int64 == vk::TRUE
            && v12.shader_output_layer == vk::TRUE
            && v12.shader_buffer_int64_atomics == vk::TRUE
            && v12.host_query_reset == vk::TRUE
            && v13.dynamic_rendering == vk::TRUE
            && v13.synchronization2 == vk::TRUE
            && subgroup.supported_stages.contains(vk::ShaderStageFlags::COMPUTE)
            && subgroup.supported_operations.contains(ops)
    }

    fn choose(candidates: Vec<Candidate>, selector: &DeviceSelector) -> Result<Candidate, GpuError> {
        let names =
            || candidates.iter().map(|c| format!("{} ({})", c.name, kind_name(c.kind))).collect::<Vec<_>>().join(", ");
        if candidates.is_empty() {
            return Err(GpuError::NoDevice);
        }
        let wanted = |c: &Candidate| match selector {
            DeviceSelector::Auto => true,
            DeviceSelector::Discrete => c.kind == vk::PhysicalDeviceType::DISCRETE_GPU,
            DeviceSelector::Integrated => c.kind == vk::PhysicalDeviceType::INTEGRATED_GPU,
            DeviceSelector::Cpu => c.kind == vk::PhysicalDeviceType::CPU,
            DeviceSelector::Name(n) => c.name.to_lowercase().contains(&n.to_lowercase()),
        };
        let available = names();
        candidates
            .into_iter()
            .filter(wanted)
            .max_by_key(|c| kind_rank(c.kind))
            .ok_or_else(|| GpuError::DeviceNotFound { wanted: selector.to_string(), available })
    }

    fn open_device(
        instance: &ash::Instance,
        selector: &DeviceSelector,
    ) -> Result<(ash::Device, Candidate, DeviceInfo, vk::PhysicalDeviceMemoryProperties), GpuError> {
        let candidate = Self::choose(Self::candidates(instance)?, selector)?;
        let physical = candidate.physical;
        let mut subgroup = vk::PhysicalDeviceSubgroupProperties::default();
        let mut driver = vk::PhysicalDeviceDriverProperties::default();
        let mut props2 = vk::PhysicalDeviceProperties2::default().push_next(&mut subgroup).push_next(&mut driver);
        // SAFETY: the chain points at locals that outlive the call.
        unsafe { instance.get_physical_device_properties2(physical, &mut props2) };
        let props = props2.properties;
        let limits = props.limits;
        let api = props.api_version;
        let info = DeviceInfo {
            name: candidate.name.clone(),
            kind: kind_name(candidate.kind).to_owned(),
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
        };
        // SAFETY: plain query.
        let memory_properties = unsafe { instance.get_physical_device_memory_properties(physical) };

        let priorities = [1.0f32];
        let queues = [vk::DeviceQueueCreateInfo::default()
            .queue_family_index(candidate.queue_family)
            .queue_priorities(&priorities)];
        let base = vk::PhysicalDeviceFeatures::default()
            .multi_draw_indirect(true)
            .draw_indirect_first_instance(true)
            .shader_int64(true);
        let mut v12 = vk::PhysicalDeviceVulkan12Features::default()
            .shader_output_layer(true)
            .shader_buffer_int64_atomics(true)
            .host_query_reset(true);
        let mut v13 = vk::PhysicalDeviceVulkan13Features::default().dynamic_rendering(true).synchronization2(true);
        let mut features =
            vk::PhysicalDeviceFeatures2::default().features(base).push_next(&mut v12).push_next(&mut v13);
        let create = vk::DeviceCreateInfo::default().queue_create_infos(&queues).push_next(&mut features);
        // SAFETY: every feature enabled was checked in `supports_features`; pointers are locals.
        let device = unsafe { instance.create_device(physical, &create, None) }?;
        Ok((device, candidate, info, memory_properties))
    }

    /// The validation layer's warnings and errors so far (empty without validation).
    pub fn validation_messages(&self) -> Vec<String> {
        self.log.messages.lock().map(|m| m.clone()).unwrap_or_default()
    }

    /// A memory type index allowed by `type_bits` with `required` flags, preferring `preferred`.
    pub(crate) fn memory_type(
        &self,
        type_bits: u32,
        required: vk::MemoryPropertyFlags,
        preferred: vk::MemoryPropertyFlags,
    ) -> Option<u32> {
        let types = &self.memory_properties.memory_types[..self.memory_properties.memory_type_count as usize];
        let allowed = |i: usize, flags: vk::MemoryPropertyFlags| {
            type_bits & (1 << i) != 0 && types[i].property_flags.contains(flags)
        };
        (0..types.len())
            .find(|&i| allowed(i, required | preferred))
            .or_else(|| (0..types.len()).find(|&i| allowed(i, required)))
            .map(|i| i as u32)
    }
}

impl Drop for GpuContext {
    fn drop(&mut self) {
        // SAFETY: every object created from the device holds an Arc to this context, so none is
        // alive any more; waiting for idle makes sure no submitted work still runs.
        unsafe {
            let _ = self.device.device_wait_idle();
            self.device.destroy_device(None);
            if let Some((loader, messenger)) = &self.debug {
                loader.destroy_debug_utils_messenger(*messenger, None);
            }
            self.instance.destroy_instance(None);
        }
    }
}
