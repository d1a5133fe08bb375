//! thumbgal: thumbnail galleries for procedural models.
//!
//! Data flows one way, one module per step:
//! rules ([`grammar`]) → models ([`model`]) → GPU jobs ([`camera`], [`gpu`]) → attribute vectors
//! ([`attributes`]) → best view and clusters ([`bestview`], [`cluster`], [`pca`]) → gallery.

pub mod model;
