//! `#[repr(C)]` mirrors of the structs in `glsl/thumbgal.glsl` (std430). Sizes are asserted at
//! compile time; change both files together.

use bytemuck::{Pod, Zeroable};

pub const MAX_TERMINALS: usize = 64;
pub const LUMINANCE_BINS: usize = 256;
pub const WEIGHT_FRACTION_BITS: u32 = 19;
pub const AREA_FRACTION_BITS: u32 = 10;

pub const BINDING_JOBS: u32 = 0;
pub const BINDING_FACES: u32 = 1;
pub const BINDING_VISIBILITY: u32 = 2;
pub const BINDING_COUNTERS: u32 = 3;
pub const BINDING_VISIBLE_BITS: u32 = 4;
pub const BINDING_PIXEL_WEIGHTS: u32 = 5;
pub const BINDING_VECTORS: u32 = 6;
pub const BINDING_FACE_PLANES: u32 = 7;
pub const BINDING_THUMBNAILS: u32 = 8;
pub const BINDING_FACE_TALLIES: u32 = 9;

pub const VARIANT_BESTVIEW: u32 = 0;
pub const VARIANT_CLUSTER: u32 = 1;

/// GLSL `Job`: one layer, a mesh seen by a camera.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct JobRecord {
    pub view_proj: [[f32; 4]; 4],
    pub view_rows: [[f32; 4]; 3],
    pub face_offset: u32,
    pub face_count: u32,
    pub visible_base: u32,
    pub terminal_count: u32,
}

/// GLSL `Face`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable, PartialEq)]
pub struct FaceRecord {
    pub normal: [f32; 3],
    pub terminal: u32,
    pub color: [f32; 3],
    pub area_fixed: u32,
}

/// GLSL `FaceTally` (the face-runs strategy's per-face pixel and weight counts).
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct FaceTally {
    pub weight: u64,
    pub pixels: u32,
    pub reserved: u32,
}

/// GLSL `LayerCounters`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable, PartialEq, Eq)]
pub struct LayerCounters {
    pub object_pixels: u32,
    pub silhouette_edges: u32,
    pub r_minus_min_x: u32,
    pub r_minus_min_y: u32,
    pub max_x_plus1: u32,
    pub max_y_plus1: u32,
    pub normal_left: u32,
    pub normal_right: u32,
    pub normal_up: u32,
    pub visible_faces: u32,
    pub visible_area_fixed: u64,
    pub luminance_hist: [u32; LUMINANCE_BINS],
    pub terminal_pixels: [u32; MAX_TERMINALS],
    pub terminal_weight: [u64; MAX_TERMINALS],
}

/// GLSL `ReducePush`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct ReducePush {
    pub resolution: u32,
    pub job_count: u32,
    pub variant: u32,
    pub focal_px: f32,
}

/// GLSL `ThumbnailPush`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct ThumbnailPush {
    pub size: u32,
    pub supersample: u32,
    pub job_count: u32,
    pub focal_px: f32,
}

/// One vertex of the visibility pass: position and mesh-local face index.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct VisibilityVertex {
    pub position: [f32; 3],
    pub face: u32,
}

const _: () = assert!(std::mem::size_of::<JobRecord>() == 128);
const _: () = assert!(std::mem::size_of::<FaceRecord>() == 32);
const _: () = assert!(std::mem::size_of::<FaceTally>() == 16);
const _: () = assert!(std::mem::size_of::<LayerCounters>() == 1840);
const _: () = assert!(std::mem::size_of::<ReducePush>() == 16);
const _: () = assert!(std::mem::size_of::<VisibilityVertex>() == 16);
const _: () = assert!(std::mem::size_of::<ThumbnailPush>() == 16);

/// `VkDrawIndexedIndirectCommand`, one per job; `first_instance` is the job (and layer) index.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct DrawCommand {
    pub index_count: u32,
    pub instance_count: u32,
    pub first_index: u32,
    pub vertex_offset: i32,
    pub first_instance: u32,
}

const _: () = assert!(std::mem::size_of::<DrawCommand>() == 20);
