//! thumbgal: thumbnail galleries for procedural models.
//!
//! Data flows one way, one module per step:
//! rules ([`grammar`]) → models ([`model`]) → GPU jobs and their CPU references ([`analysis`],
//! run by [`gpu`]) → attribute vectors → best view ([`analysis::bestview`]) and clusters
//! ([`stats`]) → gallery ([`gallery`]), which the explorer ([`explore`]) serves and extends.
//! docs/architecture.md draws the layers and what each owns.
//!
//! The `gpu` feature (on by default) builds the Vulkan engine and everything that needs it;
//! without it the crate is the rule language, glTF import, the shader ABI with the CPU references
//! of the attribute, descriptor and thumbnail kernels, and the device-free commands, which is
//! what the fuzz targets build (no shaderc, no Vulkan).

pub mod analysis;
pub mod cli;
#[cfg(feature = "gpu")]
pub mod explore;
pub mod files;
#[cfg(feature = "gpu")]
pub mod gallery;
#[cfg(feature = "gpu")]
pub mod gpu;
pub mod grammar;
pub mod model;
pub mod stats;
