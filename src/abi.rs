//! The shader ABI: every constant and struct layout the host and the shaders share.
//!
//! The constants are the single source: [`glsl_defines`] hands them to every shader compile as
//! `#define`s (glsl/thumbgal.glsl refuses to compile without them), and the host sizes its
//! buffers and dispatches from the same values. The structs are `#[repr(C)]` mirrors of the
//! std430 structs in glsl/thumbgal.glsl; sizes and field offsets are asserted at compile time.

use std::mem::{offset_of, size_of};

use bytemuck::{Pod, Zeroable};

pub const MAX_TERMINALS: usize = 64;
pub const LUMINANCE_BINS: usize = 256;
pub const WEIGHT_FRACTION_BITS: u32 = 19;
pub const AREA_FRACTION_BITS: u32 = 10;
/// Up to this resolution the face-runs pipelines are built with PACKED_TALLIES: a tally is one
/// 64-bit counter, the solid-angle weight in its low `PACKED_TALLY_PIXEL_SHIFT` bits and the
/// pixel count above them, so a run costs one atomic instead of two. A face's weight in one
/// layer stays below R² · 2^WEIGHT_FRACTION_BITS = 2^41 and its pixels at most R² = 2^22,
/// which needs 23 bits: 41 + 23 = 64. Larger resolutions use the unpacked pipelines.
pub const PACKED_TALLY_MAX_RESOLUTION: u32 = 2048;
pub const PACKED_TALLY_PIXEL_SHIFT: u32 = 41;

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
/// A linear copy of the visibility ids, for the strategies that read a buffer, not the image
/// (rows padded to [`id_row_pixels`]).
pub const BINDING_IDS: u32 = 10;
// Uniform texel buffers: views of the buffers above that a shader reads through the texture
// path (a vector gather per fetch on lavapipe) instead of as storage buffers.
/// The linear id copy as RGBA32UI: four neighbouring pixels of a row a texel.
pub const BINDING_ID_QUADS: u32 = 11;
/// The pixel weights with rows padded like the id copy, as RGBA32UI (padding weighs 0).
pub const BINDING_WEIGHT_QUADS: u32 = 12;
/// The face tallies as RGBA32UI: two packed tallies a texel, or one unpacked.
pub const BINDING_TALLY_TEXELS: u32 = 13;
/// The face records as RGBA32UI, two texels a face.
pub const BINDING_FACE_TEXELS: u32 = 14;
/// The face planes as R32_SFLOAT.
pub const BINDING_PLANE_TEXELS: u32 = 15;

// The shape-descriptor pass (docs/descriptors.md) binds its own set beside the analysis set.
/// Set number of the descriptor pass's own bindings.
pub const DESCRIPTOR_SET: u32 = 1;
/// Per-layer integer counters of the descriptor pass (set DESCRIPTOR_SET).
pub const BINDING_DESCRIPTOR_COUNTERS: u32 = 0;
/// The fixed-point Zernike basis, ZERNIKE_TERMS integers per pixel (set DESCRIPTOR_SET).
pub const BINDING_ZERNIKE_BASIS: u32 = 1;
/// The descriptor floats of every layer, read back beside the attribute vectors (set DESCRIPTOR_SET).
pub const BINDING_DESCRIPTORS: u32 = 2;

/// Highest radial order n of the Zernike moments.
pub const ZERNIKE_ORDER: u32 = 6;
/// Integers per pixel in the Zernike basis table: one per (n, m) with m = 0 (real), two per
/// (n, m) with m > 0 (real and imaginary part), for 0 ≤ m ≤ n ≤ ZERNIKE_ORDER, n − m even.
pub const ZERNIKE_TERMS: usize = zernike_terms(ZERNIKE_ORDER);
/// Moments (n, m) up to ZERNIKE_ORDER, A_00 included: the descriptor has one float per moment but A_00.
pub const ZERNIKE_MOMENTS: usize = zernike_moments(ZERNIKE_ORDER);
/// Fractional bits of the basis table's fixed point (|V| ≤ 1, so a 64-row strip of one lane
/// and a subgroup of up to 128 lanes still sum in an i32).
pub const ZERNIKE_FRACTION_BITS: u32 = 15;
/// Row bands of the silhouette's bounding box in the contour profile.
pub const CONTOUR_BANDS: usize = 8;
/// Bins of the colour histogram: six hues and two neutrals.
pub const COLOUR_BINS: usize = 8;
/// A face colour whose chroma (max − min channel) is below this is neutral (dark or light).
pub const COLOUR_MIN_CHROMA: f32 = 0.125;

const fn zernike_moments(order: u32) -> usize {
    (((order + 2) * (order + 2)) / 4) as usize
}

const fn zernike_terms(order: u32) -> usize {
    let mut terms = 0;
    let mut n = 0;
    while n <= order {
        let mut m = n % 2;
        while m <= n {
            terms += if m == 0 { 1 } else { 2 };
            m += 2;
        }
        n += 1;
    }
    terms as usize
}

pub const VARIANT_BESTVIEW: u32 = 0;
pub const VARIANT_CLUSTER: u32 = 1;

/// Invocations of the 1D reduction and finalize workgroups.
pub const GROUP_WIDTH: u32 = 64;
/// Rows one reduction workgroup walks down its column strip.
pub const STRIP_ROWS: u32 = 64;
/// Side of the 2D thumbnail workgroup.
pub const THUMBNAIL_GROUP: u32 = 8;
/// Words of face bits (32 faces each) one workgroup of the face pass walks: 64 a lane, so a
/// lane's loops stay far below llvmpipe's 65,535 iterations (see `LAYER_LANE_PIXELS`).
pub const FACE_PASS_WORDS: u32 = 64 * GROUP_WIDTH;
/// Layers (one invocation each) in a workgroup of the layer-lanes reduction: a small group, so
/// a batch of few layers still spreads over the device's threads.
pub const LAYER_LANES: u32 = 8;
/// Pixels one layer-lanes invocation walks at most: llvmpipe ends every loop of an invocation
/// once it has run 65,535 iterations in all (its guard against endless loops, counted over
/// all loops together), so a layer is split into bands of whole rows, one invocation each.
pub const LAYER_LANE_PIXELS: u32 = 32768;

/// Rows of one layer-lanes band at `resolution`².
pub fn layer_lane_band_rows(resolution: u32) -> u32 {
    (LAYER_LANE_PIXELS / resolution.max(1)).max(1)
}

/// Four-pixel texels one layer-texels invocation walks at most (its loop iterations, with one
/// more per row and the bottom row's pass: below llvmpipe's 65,535 for any resolution up to
/// 65,536).
pub const LAYER_TEXEL_BAND_QUADS: u32 = 16384;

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

/// The ABI constants as GLSL `#define`s, for every shader compile.
pub fn glsl_defines() -> Vec<(&'static str, String)> {
    let u = |v: u32| format!("{v}u");
    vec![
        ("MAX_TERMINALS", MAX_TERMINALS.to_string()),
        ("LUMINANCE_BINS", LUMINANCE_BINS.to_string()),
        ("WEIGHT_FRACTION_BITS", WEIGHT_FRACTION_BITS.to_string()),
        ("AREA_FRACTION_BITS", AREA_FRACTION_BITS.to_string()),
        ("PACKED_TALLY_PIXEL_SHIFT", PACKED_TALLY_PIXEL_SHIFT.to_string()),
        ("BINDING_JOBS", BINDING_JOBS.to_string()),
        ("BINDING_FACES", BINDING_FACES.to_string()),
        ("BINDING_VISIBILITY", BINDING_VISIBILITY.to_string()),
        ("BINDING_COUNTERS", BINDING_COUNTERS.to_string()),
        ("BINDING_VISIBLE_BITS", BINDING_VISIBLE_BITS.to_string()),
        ("BINDING_PIXEL_WEIGHTS", BINDING_PIXEL_WEIGHTS.to_string()),
        ("BINDING_VECTORS", BINDING_VECTORS.to_string()),
        ("BINDING_FACE_PLANES", BINDING_FACE_PLANES.to_string()),
        ("BINDING_THUMBNAILS", BINDING_THUMBNAILS.to_string()),
        ("BINDING_FACE_TALLIES", BINDING_FACE_TALLIES.to_string()),
        ("BINDING_IDS", BINDING_IDS.to_string()),
        ("BINDING_ID_QUADS", BINDING_ID_QUADS.to_string()),
        ("BINDING_WEIGHT_QUADS", BINDING_WEIGHT_QUADS.to_string()),
        ("BINDING_TALLY_TEXELS", BINDING_TALLY_TEXELS.to_string()),
        ("BINDING_FACE_TEXELS", BINDING_FACE_TEXELS.to_string()),
        ("BINDING_PLANE_TEXELS", BINDING_PLANE_TEXELS.to_string()),
        ("DESCRIPTOR_SET", DESCRIPTOR_SET.to_string()),
        ("BINDING_DESCRIPTOR_COUNTERS", BINDING_DESCRIPTOR_COUNTERS.to_string()),
        ("BINDING_ZERNIKE_BASIS", BINDING_ZERNIKE_BASIS.to_string()),
        ("BINDING_DESCRIPTORS", BINDING_DESCRIPTORS.to_string()),
        ("ZERNIKE_ORDER", u(ZERNIKE_ORDER)),
        ("ZERNIKE_TERMS", ZERNIKE_TERMS.to_string()),
        ("ZERNIKE_FRACTION_BITS", ZERNIKE_FRACTION_BITS.to_string()),
        ("CONTOUR_BANDS", CONTOUR_BANDS.to_string()),
        ("COLOUR_BINS", COLOUR_BINS.to_string()),
        ("COLOUR_MIN_CHROMA", format!("{COLOUR_MIN_CHROMA:?}")),
        ("ZERNIKE_MOMENTS", ZERNIKE_MOMENTS.to_string()),
        ("VARIANT_BESTVIEW", u(VARIANT_BESTVIEW)),
        ("VARIANT_CLUSTER", u(VARIANT_CLUSTER)),
        // Used in `layout(local_size_x = ...)`, which takes a plain integer literal.
        ("GROUP_WIDTH", GROUP_WIDTH.to_string()),
        ("STRIP_ROWS", STRIP_ROWS.to_string()),
        ("THUMBNAIL_GROUP", THUMBNAIL_GROUP.to_string()),
        ("LAYER_LANES", LAYER_LANES.to_string()),
        ("FACE_PASS_WORDS", u(FACE_PASS_WORDS)),
        ("LAYER_LANE_PIXELS", u(LAYER_LANE_PIXELS)),
        ("LAYER_TEXEL_BAND_QUADS", u(LAYER_TEXEL_BAND_QUADS)),
    ]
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
