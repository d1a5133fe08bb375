//! The shader ABI: every constant and struct layout the host and the shaders share.
//!
//! The constants are the single source (`abi/constants.rs`, which build.rs includes as well):
//! [`glsl_defines`] hands them to every shader compile at build time as `#define`s
//! (glsl/thumbgal.glsl refuses to compile without them), and the host sizes its buffers and
//! dispatches from the same values. The structs are `#[repr(C)]` mirrors of the
//! std430 structs in glsl/thumbgal.glsl; sizes and field offsets are asserted at compile time.

mod constants;

use std::mem::{offset_of, size_of};

use bytemuck::{Pod, Zeroable};
pub use constants::*;

/// Rows of one layer-lanes band at `resolution`².
pub fn layer_lane_band_rows(resolution: u32) -> u32 {
    (LAYER_LANE_PIXELS / resolution.max(1)).max(1)
}

/// Bytes of one face tally at `resolution`: the packed build's one 64-bit word up to
/// [`PACKED_TALLY_MAX_RESOLUTION`], the unpacked [`FaceTally`] above it. Memory plans that do
/// not know the resolution count the larger.
pub fn face_tally_bytes(resolution: u32) -> u64 {
    if resolution <= PACKED_TALLY_MAX_RESOLUTION {
        size_of::<u64>() as u64
    } else {
        size_of::<FaceTally>() as u64
    }
}

/// Pixels of one row of the linear id copy and of the padded weight table: the resolution
/// rounded up to whole four-pixel texels.
pub fn id_row_pixels(resolution: u32) -> u32 {
    resolution.div_ceil(4) * 4
}

/// Rows of one layer-texels band at `resolution`².
pub fn layer_texel_band_rows(resolution: u32) -> u32 {
    (LAYER_TEXEL_BAND_QUADS / resolution.div_ceil(4).max(1)).max(1)
}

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
    /// Focal length in pixels of this job's projection at the batch's resolution.
    pub focal_px: f32,
    /// Where the mesh can be in the layer (`prepare::pixel_box`): x | y << 16 of the first
    /// pixel and of the end (exclusive) corner.
    pub pixel_box: [u32; 2],
    /// Not this job's own: the layer that lane `i` of the layer strategies walks, where this
    /// record is the batch's `i`-th (a permutation of the batch's layers; see `order_walks` in
    /// src/gpu/batch.rs).
    pub walk_layer: u32,
}

impl JobRecord {
    /// Packs a pixel box [x0, y0, x1, y1) as `pixel_box` holds it: x | y << 16 of its first
    /// pixel and of its end corner.
    pub fn pack_pixel_box([x0, y0, x1, y1]: [u32; 4]) -> [u32; 2] {
        [x0 | y0 << 16, x1 | y1 << 16]
    }

    /// `pixel_box` as [x0, y0, x1, y1) (x1, y1 exclusive).
    pub fn pixel_rect(&self) -> [u32; 4] {
        let [first, end] = self.pixel_box;
        [first & 0xffff, first >> 16, end & 0xffff, end >> 16]
    }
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

/// GLSL `FaceTally` as the unpacked build lays it out (the face-tally strategies' per-face pixel
/// and weight counts); the packed build's is its `weight` alone (see [`face_tally_bytes`]).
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

/// GLSL `DescriptorCounters` (glsl/descriptors.glsl): one layer's sums of the descriptor pass.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable, PartialEq, Eq)]
pub struct DescriptorCounters {
    /// Σ over the silhouette's pixels inside the unit disk of each basis table entry.
    pub zernike: [i64; ZERNIKE_TERMS],
    /// Object pixels in each row band of the bounding box, top band first.
    pub band_pixels: [u32; CONTOUR_BANDS],
    /// Horizontal runs (an object pixel whose left neighbour is background) in each band.
    pub band_runs: [u32; CONTOUR_BANDS],
    /// Skyline pixels (an object pixel whose upper neighbour is background) in each band.
    pub band_tops: [u32; CONTOUR_BANDS],
    /// Object pixels whose face colour falls in each colour bin.
    pub colour_pixels: [u32; COLOUR_BINS],
}

/// GLSL `ReducePush`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct ReducePush {
    pub resolution: u32,
    pub job_count: u32,
    pub variant: u32,
    pub id_row_texels: u32,
    pub id_layer_texels: u32,
    pub reserved: [u32; 3],
}

/// GLSL `ThumbnailPush`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct ThumbnailPush {
    pub size: u32,
    pub samples: u32,
    pub job_count: u32,
    pub side: u32,
}

/// Largest layer side thumbnails are shaded from: `sample_at`'s product
/// side · (2·samples·x + 2·i + 1) stays below 4·side², which must fit 32 bits.
pub const THUMBNAIL_MAX_SIDE: u32 = 32767;

impl ThumbnailPush {
    /// `job_count` images of `size`² from layers of `side`² (`side` ≥ `size`), `samples`²
    /// samples a pixel.
    pub fn new(size: u32, side: u32, samples: u32, job_count: u32) -> Self {
        ThumbnailPush { size, samples, job_count, side }
    }

    /// The layer pixel of sample `i` of output pixel `x` along one axis, as `glsl/thumbnail.comp`
    /// finds it: the pixel under (x + (i + 0.5) / samples) · side / size.
    pub fn sample_at(&self, x: u32, i: u32) -> u32 {
        let n = self.samples;
        self.side * (2 * n * x + 2 * i + 1) / (2 * n * self.size)
    }
}

/// One vertex of the visibility pass: position and mesh-local face index.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct VisibilityVertex {
    pub position: [f32; 3],
    pub face: u32,
}

// std430 sizes and offsets, as glslang lays out the GLSL structs.
const _: () = {
    // The packed tally's two fields fit 64 bits at the largest resolution that packs.
    let r_bits = PACKED_TALLY_MAX_RESOLUTION.ilog2();
    assert!(2 * r_bits + WEIGHT_FRACTION_BITS <= PACKED_TALLY_PIXEL_SHIFT);
    assert!(PACKED_TALLY_PIXEL_SHIFT + 2 * r_bits < 64);
    assert!(size_of::<JobRecord>() == 144);
    assert!(offset_of!(JobRecord, view_rows) == 64);
    assert!(offset_of!(JobRecord, face_offset) == 112);
    assert!(offset_of!(JobRecord, terminal_count) == 124);
    assert!(offset_of!(JobRecord, focal_px) == 128);
    assert!(offset_of!(JobRecord, pixel_box) == 132);
    assert!(size_of::<FaceRecord>() == 32);
    assert!(offset_of!(FaceRecord, terminal) == 12);
    assert!(offset_of!(FaceRecord, color) == 16);
    assert!(offset_of!(FaceRecord, area_fixed) == 28);
    assert!(size_of::<FaceTally>() == 16);
    assert!(offset_of!(FaceTally, pixels) == 8);
    assert!(size_of::<LayerCounters>() == 1840);
    assert!(offset_of!(LayerCounters, visible_faces) == 36);
    assert!(offset_of!(LayerCounters, visible_area_fixed) == 40);
    assert!(offset_of!(LayerCounters, luminance_hist) == 48);
    assert!(offset_of!(LayerCounters, terminal_pixels) == 48 + 4 * LUMINANCE_BINS);
    assert!(offset_of!(LayerCounters, terminal_weight) == 48 + 4 * LUMINANCE_BINS + 4 * MAX_TERMINALS);
    assert!(ZERNIKE_TERMS == 28 && ZERNIKE_MOMENTS == 16);
    assert!(size_of::<DescriptorCounters>() == 8 * ZERNIKE_TERMS + 4 * (3 * CONTOUR_BANDS + COLOUR_BINS));
    assert!(offset_of!(DescriptorCounters, band_pixels) == 8 * ZERNIKE_TERMS);
    assert!(offset_of!(DescriptorCounters, band_runs) == 8 * ZERNIKE_TERMS + 4 * CONTOUR_BANDS);
    assert!(offset_of!(DescriptorCounters, band_tops) == 8 * ZERNIKE_TERMS + 8 * CONTOUR_BANDS);
    assert!(offset_of!(DescriptorCounters, colour_pixels) == 8 * ZERNIKE_TERMS + 12 * CONTOUR_BANDS);
    assert!(size_of::<ReducePush>() == 32);
    assert!(size_of::<ThumbnailPush>() == 16);
    assert!(size_of::<VisibilityVertex>() == 16);
    assert!(offset_of!(VisibilityVertex, face) == 12);
};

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

const _: () = assert!(size_of::<DrawCommand>() == 20);
