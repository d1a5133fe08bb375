//! Statistics over attribute vectors: clustering (weighted k-means++ with restarts), the PCA
//! layout of a gallery, the ring's placement, parameter influence and the stability study.
//! Everything here reads vectors and writes numbers; nothing reaches back to the device.

pub mod cluster;
#[cfg(feature = "gpu")]
pub mod influence;
pub mod layout;
pub mod pca;
pub mod space;
pub mod study;
