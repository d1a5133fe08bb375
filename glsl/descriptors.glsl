// Shared by the shape-descriptor pass (descriptors.comp, descriptors_finalize.comp): its
// counters, its own descriptor set and the colour bin of a face. src/abi.rs mirrors the struct
// (DescriptorCounters) and src/descriptors.rs the functions; change them together.
//
// Which descriptor families a pipeline computes is fixed when it is compiled: the host defines
// DESCRIPTOR_ZERNIKE, DESCRIPTOR_CONTOUR and DESCRIPTOR_COLOUR as 0 or 1 (src/gpu/descriptors.rs).
#ifndef DESCRIPTORS_GLSL
#define DESCRIPTORS_GLSL

#include "thumbgal.glsl"

#ifndef DESCRIPTOR_ZERNIKE
#error "the descriptor shaders need DESCRIPTOR_ZERNIKE, DESCRIPTOR_CONTOUR and DESCRIPTOR_COLOUR (0 or 1)"
#endif

// One layer's integer sums; zero-filled before the pass.
struct DescriptorCounters {
    int64_t zernike[ZERNIKE_TERMS];   // Σ basis entries over silhouette pixels (fixed point)
    uint band_pixels[CONTOUR_BANDS];  // object pixels per row band of the bounding box
    uint band_runs[CONTOUR_BANDS];    // horizontal runs (object pixel, background to its left) per band
    uint band_tops[CONTOUR_BANDS];    // skyline pixels (object pixel, background above it) per band
    uint colour_pixels[COLOUR_BINS];  // object pixels per colour bin of their face
};

// Floats each layer's descriptor holds, in this order: Zernike, contour, colour.
#define DESCRIPTOR_FLOATS (DESCRIPTOR_ZERNIKE * (ZERNIKE_MOMENTS - 1) + DESCRIPTOR_CONTOUR * 3 * CONTOUR_BANDS + DESCRIPTOR_COLOUR * COLOUR_BINS)

// The colour bin of a face's sRGB base colour: 0..5 the hue sectors of 60° centred on red,
// yellow, green, cyan, blue and magenta; 6 dark and 7 light neutral (chroma below
// COLOUR_MIN_CHROMA, split at a brightest channel of 0.5). Only subtractions, doublings and
// comparisons, so the GPU and the CPU reference bin every colour alike.
uint colour_bin(vec3 c) {
    float hi = max(c.r, max(c.g, c.b));
    float lo = min(c.r, min(c.g, c.b));
    float chroma = hi - lo;
    if (chroma < COLOUR_MIN_CHROMA) {
        return hi < 0.5 ? 6u : 7u;
    }
    if (hi == c.r) {
        return 2.0 * (c.g - c.b) >= chroma ? 1u : (2.0 * (c.b - c.g) > chroma ? 5u : 0u);
    }
    if (hi == c.g) {
        return 2.0 * (c.r - c.b) > chroma ? 1u : (2.0 * (c.b - c.r) >= chroma ? 3u : 2u);
    }
    return 2.0 * (c.g - c.r) > chroma ? 3u : (2.0 * (c.r - c.g) >= chroma ? 5u : 4u);
}

#endif
