//! thumbgal: thumbnail galleries for procedural models.
//!
//! Data flows one way, one module per step:
//! rules ([`grammar`]) → models ([`model`]) → GPU jobs ([`camera`], [`gpu`]) → attribute vectors
//! ([`attributes`]) → best view and clusters ([`bestview`]) → gallery.

pub mod abi;
pub mod attributes;
pub mod bestview;
pub mod camera;
pub mod cli;
pub mod cluster;
pub mod files;
pub mod gallery;
pub mod gpu;
pub mod grammar;
pub mod layout;
pub mod model;
pub mod pca;
pub mod sampling;
pub mod thumbnail;
