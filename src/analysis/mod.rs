//! The analysis: what is measured on a model and how the measuring is planned. The shader ABI
//! and the CPU references of every GPU kernel (attributes, descriptors, thumbnails), the
//! analysis camera, best-view selection, and the samples a gallery analyses (uniform or
//! adaptive) with the pipelined loop that derives them while the device measures the last
//! batch. The pure parts build without the `gpu` feature; the sampling loop drives the
//! Vulkan engine ([`crate::gpu`]).

pub mod abi;
#[cfg(feature = "gpu")]
pub mod adaptive;
pub mod attributes;
#[cfg(feature = "gpu")]
pub mod bestview;
pub mod camera;
pub mod descriptors;
#[cfg(feature = "gpu")]
pub mod sampling;
pub mod thumbnail;
