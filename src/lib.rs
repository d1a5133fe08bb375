//! thumbgal: thumbnail galleries for procedural models.
//!
//! Data flows one way, one module per step:
//! rules ([`grammar`]) → models ([`model`]) → GPU jobs ([`camera`], [`gpu`]) → attribute vectors
//! ([`attributes`]) → best view and clusters ([`bestview`]) → gallery ([`gallery`]), which the
//! explorer ([`explore`]) serves and extends.
//!
//! The `gpu` feature (on by default) builds the Vulkan engine and everything that needs it;
//! without it the crate is the rule language, glTF import and the device-free commands, which is
//! what the fuzz targets build (no shaderc, no Vulkan).

#[cfg(feature = "gpu")]
pub mod abi;
#[cfg(feature = "gpu")]
pub mod adaptive;
#[cfg(feature = "gpu")]
pub mod attributes;
#[cfg(feature = "gpu")]
pub mod bestview;
pub mod camera;
pub mod cli;
pub mod cluster;
#[cfg(feature = "gpu")]
pub mod descriptors;
#[cfg(feature = "gpu")]
pub mod explore;
pub mod files;
#[cfg(feature = "gpu")]
pub mod gallery;
#[cfg(feature = "gpu")]
pub mod gpu;
pub mod grammar;
#[cfg(feature = "gpu")]
pub mod influence;
pub mod layout;
pub mod model;
pub mod pca;
#[cfg(feature = "gpu")]
pub mod sampling;
pub mod study;
#[cfg(feature = "gpu")]
pub mod thumbnail;
