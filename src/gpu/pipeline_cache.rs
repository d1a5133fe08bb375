//! The Vulkan pipeline cache, kept on disk between runs so a driver that caches compiled
//! pipelines (discrete GPUs' drivers do) skips compiling them again.
//!
//! One file per device and driver, `$XDG_CACHE_HOME/thumbgal/pipelines-VENDOR-DEVICE-DRIVER-UUID.bin`
//! (else `~/.cache/thumbgal/`): a header of thumbgal's own (magic, this build's [`BUILD_ID`],
//! the driver version, the data's length and checksum), then the data the driver gave. Data
//! reaches the driver only if both headers are whole and name this build, this device and this
//! driver (the driver's `VkPipelineCacheHeaderVersionOne`: its length, version, vendor, device
//! and cache UUID) and the checksum matches: a corrupt, truncated or foreign file is ignored
//! and replaced. A new build starts afresh, so the file holds one build's pipelines and does not
//! grow from build to build. Files are replaced through a temporary renamed into place; the
//! cache is best effort and never an error.

use std::hash::{Hash, Hasher};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use ash::vk;

use super::shader::BUILD_ID;
use crate::files::{read_regular, write_atomic, InputError};

/// The first bytes of a thumbgal pipeline cache file.
const MAGIC: [u8; 8] = *b"TGPIPES1";
/// Bytes of thumbgal's header: magic, build id (u64), driver version (u32), data length (u32),
/// checksum of the data (u64), little-endian.
const HEADER_BYTES: usize = 32;
/// Bytes of `VkPipelineCacheHeaderVersionOne`, the start of the driver's data.
const VK_HEADER_BYTES: usize = 32;
/// Largest file read: far above what one build's few dozen pipelines take on any driver.
const MAX_FILE_BYTES: u64 = 256 << 20;

/// Serialises this process's writes: two contexts (tests open several) writing the same file
/// would otherwise share its temporary, which is named by the process.
static WRITING: Mutex<()> = Mutex::new(());

/// What the driver's data belongs to: only data of this device and driver may reach it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CacheIdentity {
    pub vendor_id: u32,
    pub device_id: u32,
    pub driver_version: u32,
    pub uuid: [u8; vk::UUID_SIZE],
}

impl CacheIdentity {
    pub fn of(properties: &vk::PhysicalDeviceProperties) -> Self {
        CacheIdentity {
            vendor_id: properties.vendor_id,
            device_id: properties.device_id,
            driver_version: properties.driver_version,
            uuid: properties.pipeline_cache_uuid,
        }
    }

    fn file_name(&self) -> String {
        let uuid: String = self.uuid.iter().map(|b| format!("{b:02x}")).collect();
        format!("pipelines-{:04x}-{:04x}-{:08x}-{uuid}.bin", self.vendor_id, self.device_id, self.driver_version)
    }
}

/// Why a cache file's data was not handed to the driver.
#[derive(Debug, thiserror::Error)]
pub enum CacheFileError {
    #[error(transparent)]
    Read(#[from] InputError),
    #[error("not a thumbgal pipeline cache")]
    NotOurs,
    #[error("written by another build of thumbgal")]
    OtherBuild,
    #[error("written for driver version {0:#x}")]
    OtherDriver(u32),
    #[error("{found} bytes of data where the header says {expected}")]
    Length { expected: u64, found: u64 },
    #[error("the data does not match its checksum")]
    Checksum,
    #[error("the driver's header says it is {0} bytes: not a VkPipelineCacheHeaderVersionOne")]
    HeaderSize(u32),
    #[error("the driver's header has version {0}, not VK_PIPELINE_CACHE_HEADER_VERSION_ONE")]
    HeaderVersion(u32),
    #[error("made by another device or driver (vendor {vendor:#x}, device {device:#x})")]
    Foreign { vendor: u32, device: u32 },
}

fn checksum(data: &[u8]) -> u64 {
    let mut h = std::collections::hash_map::DefaultHasher::new();
    data.hash(&mut h);
    h.finish()
}

fn u32_at(bytes: &[u8], at: usize) -> u32 {
    bytes.get(at..at + 4).and_then(|b| b.try_into().ok()).map_or(0, u32::from_le_bytes)
}

fn u64_at(bytes: &[u8], at: usize) -> u64 {
    bytes.get(at..at + 8).and_then(|b| b.try_into().ok()).map_or(0, u64::from_le_bytes)
}

/// The file for `data` from the driver identified by `identity`, written by build `build`.
fn encode(data: &[u8], identity: &CacheIdentity, build: u64) -> Vec<u8> {
    let mut bytes = Vec::with_capacity(HEADER_BYTES + data.len());
    bytes.extend_from_slice(&MAGIC);
    bytes.extend_from_slice(&build.to_le_bytes());
    bytes.extend_from_slice(&identity.driver_version.to_le_bytes());
    // Data the driver gives stays far below 4 GiB (MAX_FILE_BYTES): a longer one is refused
    // when read back.
    bytes.extend_from_slice(&u32::try_from(data.len()).unwrap_or(u32::MAX).to_le_bytes());
    bytes.extend_from_slice(&checksum(data).to_le_bytes());
    bytes.extend_from_slice(data);
    bytes
}

/// The driver's data in a cache file, if the file is whole and was written by build `build`
/// for the device and driver `identity` names.
fn decode<'a>(bytes: &'a [u8], identity: &CacheIdentity, build: u64) -> Result<&'a [u8], CacheFileError> {
    if bytes.len() < HEADER_BYTES || bytes[..MAGIC.len()] != MAGIC {
        return Err(CacheFileError::NotOurs);
    }
    if u64_at(bytes, 8) != build {
        return Err(CacheFileError::OtherBuild);
    }
    let driver = u32_at(bytes, 16);
    if driver != identity.driver_version {
        return Err(CacheFileError::OtherDriver(driver));
    }
    let data = &bytes[HEADER_BYTES..];
    let expected = u64::from(u32_at(bytes, 20));
    if data.len() as u64 != expected {
        return Err(CacheFileError::Length { expected, found: data.len() as u64 });
    }
    if checksum(data) != u64_at(bytes, 24) {
        return Err(CacheFileError::Checksum);
    }
    let header_size = u32_at(data, 0);
    if data.len() < VK_HEADER_BYTES || (header_size as usize) < VK_HEADER_BYTES || header_size as usize > data.len() {
        return Err(CacheFileError::HeaderSize(header_size));
    }
    let version = u32_at(data, 4);
    if version != vk::PipelineCacheHeaderVersion::ONE.as_raw() as u32 {
        return Err(CacheFileError::HeaderVersion(version));
    }
    let (vendor, device) = (u32_at(data, 8), u32_at(data, 12));
    if vendor != identity.vendor_id || device != identity.device_id || data[16..32] != identity.uuid {
        return Err(CacheFileError::Foreign { vendor, device });
    }
    Ok(data)
}

/// The folder the cache lives in: `$XDG_CACHE_HOME/thumbgal` for an absolute `XDG_CACHE_HOME`,
/// else `$HOME/.cache/thumbgal`.
fn cache_dir() -> Option<PathBuf> {
    let base = std::env::var_os("XDG_CACHE_HOME")
        .map(PathBuf::from)
        .filter(|p| p.is_absolute())
        .or_else(|| std::env::var_os("HOME").map(|home| PathBuf::from(home).join(".cache")))?;
    Some(base.join("thumbgal"))
}

/// The driver's data kept in `path`, if the file is valid for `identity` and this build.
fn load(path: &Path, identity: &CacheIdentity) -> Result<Vec<u8>, CacheFileError> {
    let bytes = read_regular(path, MAX_FILE_BYTES)?;
    decode(&bytes, identity, BUILD_ID).map(<[u8]>::to_vec)
}

/// The device's one `VkPipelineCache`, every pipeline is created through, and its file.
pub struct PipelineCache {
    device: ash::Device,
    /// Null where the driver made none: pipelines are then created uncached.
    handle: vk::PipelineCache,
    identity: CacheIdentity,
    /// Where the cache is kept; `None` without a cache folder.
    file: Option<PathBuf>,
    /// Checksum of the data the file holds now (`None`: no valid file), so a run that compiled
    /// nothing new writes nothing.
    on_disk: Mutex<Option<u64>>,
}

impl PipelineCache {
    /// The cache of `device`, filled from its file in the user's cache folder where that file
    /// is valid.
    pub fn open(device: &ash::Device, identity: CacheIdentity) -> Self {
        let file = cache_dir().map(|dir| dir.join(identity.file_name()));
        // An invalid or missing file is simply not used; the first save replaces it.
        let loaded = file.as_deref().and_then(|path| load(path, &identity).ok());
        let create = |data: &[u8]| {
            let info = vk::PipelineCacheCreateInfo::default().initial_data(data);
            // SAFETY: `data` is empty or passed the header checks above for this very device
            // and driver; the cache is destroyed in Drop.
            unsafe { device.create_pipeline_cache(&info, None) }
        };
        let (handle, on_disk) = match loaded.as_deref().map(&create) {
            Some(Ok(handle)) => (handle, loaded.as_deref().map(checksum)),
            // The driver refused the data, or there was none: start empty (the file is replaced
            // by the first save); without any cache object, pipelines are made uncached.
            _ => (create(&[]).unwrap_or(vk::PipelineCache::null()), None),
        };
        PipelineCache { device: device.clone(), handle, identity, file, on_disk: Mutex::new(on_disk) }
    }

    pub fn handle(&self) -> vk::PipelineCache {
        self.handle
    }

    /// Writes the cache's data to its file unless the file holds that data already. Best
    /// effort: a failure leaves the file as it was (or absent), and the next run compiles again.
    pub fn save(&self) {
        let Some(path) = self.file.as_deref().filter(|_| self.handle != vk::PipelineCache::null()) else { return };
        // SAFETY: the cache is live; it was created without EXTERNALLY_SYNCHRONIZED, so the
        // driver synchronises this with pipeline creation on other threads.
        let Ok(data) = (unsafe { self.device.get_pipeline_cache_data(self.handle) }) else { return };
        let sum = checksum(&data);
        let (Ok(_writing), Ok(mut on_disk)) = (WRITING.lock(), self.on_disk.lock()) else { return };
        if *on_disk == Some(sum) {
            return;
        }
        let written = path
            .parent()
            .map_or(Ok(()), std::fs::create_dir_all)
            .and_then(|()| write_atomic(path, &encode(&data, &self.identity, BUILD_ID)));
        if written.is_ok() {
            *on_disk = Some(sum);
        }
    }
}

impl Drop for PipelineCache {
    fn drop(&mut self) {
        if self.handle != vk::PipelineCache::null() {
            // SAFETY: pipelines created through the cache do not use it once made, and no
            // creation is in progress (the context, which owns this, is being dropped).
            unsafe { self.device.destroy_pipeline_cache(self.handle, None) };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const IDENTITY: CacheIdentity =
        CacheIdentity { vendor_id: 0x10005, device_id: 0, driver_version: 0x5802005, uuid: [7; 16] };
    const BUILD: u64 = 0x1234_5678_9abc_def0;

    /// Driver data as a driver of `IDENTITY` writes it: its header, then `payload`.
    fn driver_data(payload: &[u8]) -> Vec<u8> {
        let mut data = Vec::new();
        data.extend_from_slice(&32u32.to_le_bytes());
        data.extend_from_slice(&1u32.to_le_bytes());
        data.extend_from_slice(&IDENTITY.vendor_id.to_le_bytes());
        data.extend_from_slice(&IDENTITY.device_id.to_le_bytes());
        data.extend_from_slice(&IDENTITY.uuid);
        data.extend_from_slice(payload);
        data
    }

    #[test]
    fn a_file_reads_back_for_its_own_build_device_and_driver_only() {
        let data = driver_data(b"compiled pipelines");
        let file = encode(&data, &IDENTITY, BUILD);
        assert_eq!(decode(&file, &IDENTITY, BUILD).expect("valid"), &data[..]);
        assert!(matches!(decode(&file, &IDENTITY, BUILD + 1), Err(CacheFileError::OtherBuild)));
        let newer = CacheIdentity { driver_version: IDENTITY.driver_version + 1, ..IDENTITY };
        assert!(matches!(decode(&file, &newer, BUILD), Err(CacheFileError::OtherDriver(_))));
        for other in [
            CacheIdentity { vendor_id: 0x10de, ..IDENTITY },
            CacheIdentity { device_id: 0x2684, ..IDENTITY },
            CacheIdentity { uuid: [8; 16], ..IDENTITY },
        ] {
            // The file written for `other` (thumbgal's header agrees) holds IDENTITY's data.
            let foreign = encode(&data, &other, BUILD);
            assert!(matches!(decode(&foreign, &other, BUILD), Err(CacheFileError::Foreign { .. })), "{other:?}");
        }
    }

    #[test]
    fn corrupt_and_truncated_files_and_bad_driver_headers_are_refused() {
        let data = driver_data(b"compiled pipelines");
        let file = encode(&data, &IDENTITY, BUILD);
        let refused = |bytes: &[u8]| decode(bytes, &IDENTITY, BUILD).expect_err("refused");
        assert!(matches!(refused(b""), CacheFileError::NotOurs));
        assert!(matches!(refused(b"TGPIPES1 but nothing after it"), CacheFileError::NotOurs));
        assert!(matches!(refused(&file[..file.len() - 3]), CacheFileError::Length { .. }));
        let mut longer = file.clone();
        longer.push(0);
        assert!(matches!(refused(&longer), CacheFileError::Length { .. }));
        let mut flipped = file.clone();
        *flipped.last_mut().expect("byte") ^= 0x40;
        assert!(matches!(refused(&flipped), CacheFileError::Checksum));
        // Well-formed files of thumbgal whose driver data is not a version-one header.
        let mut short = driver_data(&[]);
        short[..4].copy_from_slice(&16u32.to_le_bytes());
        assert!(matches!(refused(&encode(&short, &IDENTITY, BUILD)), CacheFileError::HeaderSize(16)));
        let mut past_end = driver_data(&[]);
        past_end[..4].copy_from_slice(&64u32.to_le_bytes());
        assert!(matches!(refused(&encode(&past_end, &IDENTITY, BUILD)), CacheFileError::HeaderSize(64)));
        assert!(matches!(refused(&encode(&data[..20], &IDENTITY, BUILD)), CacheFileError::HeaderSize(32)));
        let mut version = data.clone();
        version[4..8].copy_from_slice(&2u32.to_le_bytes());
        assert!(matches!(refused(&encode(&version, &IDENTITY, BUILD)), CacheFileError::HeaderVersion(2)));
    }

    #[test]
    fn the_file_is_named_by_device_and_driver() {
        assert_eq!(IDENTITY.file_name(), "pipelines-10005-0000-05802005-07070707070707070707070707070707.bin");
    }
}
