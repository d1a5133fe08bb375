//! thumbgal: thumbnail galleries for procedural models.
//!
//! Data flows one way, one module per step:
//! rules ([`grammar`]) → models ([`model`]) → GPU jobs ([`camera`], [`gpu`]) → attribute vectors
//! ([`attributes`]) → best view and clusters ([`bestview`], [`stats`]) → gallery ([`gallery`]), which the
//! explorer ([`explore`]) serves and extends.
//!
//! The `gpu` feature (on by default) builds the Vulkan engine and everything that needs it;
//! without it the crate is the rule language, glTF import, the shader ABI with the CPU references
//! of the attribute, descriptor and thumbnail kernels, and the device-free commands, which is
//! what the fuzz targets build (no shaderc, no Vulkan).

pub mod abi;
#[cfg(feature = "gpu")]
pub mod adaptive;
pub mod attributes;
#[cfg(feature = "gpu")]
pub mod bestview;
pub mod camera;
pub mod cli;
pub mod descriptors;
#[cfg(feature = "gpu")]
pub mod explore;
pub mod files;
#[cfg(feature = "gpu")]
pub mod gallery;
#[cfg(feature = "gpu")]
pub mod gpu;
pub mod grammar;
pub mod model;
#[cfg(feature = "gpu")]
pub mod sampling;
pub mod stats;
pub mod thumbnail;
