//! The ABI constants and their GLSL `#define`s, in a file of their own: build.rs includes it
//! (`#[path]`) to compile the shaders with the same values the host sizes its buffers and
//! dispatches from, so it uses nothing but `std`.

/// Floats in an attribute vector: the paper's eight view attributes (docs/attributes.md).
pub const ATTRIBUTE_COUNT: usize = 8;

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

/// Four-pixel texels one layer-texels invocation walks at most (its loop iterations, with one
/// more per row and the bottom row's pass: below llvmpipe's 65,535 for any resolution up to
/// 65,536).
pub const LAYER_TEXEL_BAND_QUADS: u32 = 16384;

/// The ABI constants as GLSL `#define`s, for every shader compile (build.rs).
pub fn glsl_defines() -> Vec<(&'static str, String)> {
    let u = |v: u32| format!("{v}u");
    vec![
        ("ATTRIBUTE_COUNT", u(ATTRIBUTE_COUNT as u32)),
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
