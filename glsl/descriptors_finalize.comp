#version 460
// Shape descriptors, finalize: each layer's DescriptorCounters (and its attribute counters'
// pixel count and bounding box) to DESCRIPTOR_FLOATS floats in [0, 1], in the order Zernike,
// contour, colour (definitions in docs/descriptors.md). Mirrors descriptors::finalize_descriptors
// in src/descriptors.rs; change both together.
//
// Zernike: for every (n, m) but (0, 0), in order of n then m: |Σ V_nm| / Σ V_00, the moment's
// magnitude |A_nm| divided by (n + 1)·A_00 — invariant to rotations in the image plane (a
// rotation only turns the phase), to the silhouette's area, and bounded by 1 since |V_nm| ≤ 1.
// Contour: per band, top first, the width w_b = pixels / (rows · box width), then per band the
// crossings c_b = clamp((runs / rows − 1) / 2, 0, 1) (1 run per row → 0, 3 → 1), then per band the
// skyline s_b = clamp(skyline pixels / box width, 0, 1) (where the upper outline lies: the s_b of
// a shape with one top per column sum to 1): translation and scale invariant (the box normalises
// both), not rotation invariant (up is up for a building).
// Colour: per bin, the fraction of the object's pixels.
#include "descriptors.glsl"

layout(local_size_x = GROUP_WIDTH) in;

layout(std430, set = 0, binding = BINDING_COUNTERS) readonly buffer Counters { LayerCounters counters[]; };
layout(std430, set = DESCRIPTOR_SET, binding = BINDING_DESCRIPTOR_COUNTERS) readonly buffer Sums { DescriptorCounters sums[]; };
layout(std430, set = DESCRIPTOR_SET, binding = BINDING_DESCRIPTORS) writeonly buffer Descriptors { float descriptors[]; };
layout(push_constant) uniform Push { ReducePush pc; };

// Rows of an H-row box whose band floor(row · BANDS / H) is b.
uint band_rows(uint b, uint h) {
    uint bands = uint(CONTOUR_BANDS);
    return ((b + 1u) * h + bands - 1u) / bands - (b * h + bands - 1u) / bands;
}

void main() {
    uint layer = gl_GlobalInvocationID.x;
    if (layer >= pc.job_count) {
        return;
    }
    uint o = layer * uint(DESCRIPTOR_FLOATS);
    bool empty = counters[layer].object_pixels == 0u;
#if DESCRIPTOR_ZERNIKE
    float inside = float(sums[layer].zernike[0]);
    uint t = 1u;
    for (uint n = 1u; n <= ZERNIKE_ORDER; ++n) {
        for (uint m = n % 2u; m <= n; m += 2u) {
            float re = float(sums[layer].zernike[t]);
            float im = 0.0;
            t += 1u;
            if (m > 0u) {
                im = float(sums[layer].zernike[t]);
                t += 1u;
            }
            descriptors[o] = inside > 0.0 ? clamp(length(vec2(re, im)) / inside, 0.0, 1.0) : 0.0;
            o += 1u;
        }
    }
#endif
#if DESCRIPTOR_CONTOUR
    uint r = pc.resolution;
    uint h = empty ? 0u : counters[layer].max_y_plus1 - (r - counters[layer].r_minus_min_y);
    uint w = empty ? 0u : counters[layer].max_x_plus1 - (r - counters[layer].r_minus_min_x);
    for (uint b = 0u; b < uint(CONTOUR_BANDS); ++b) {
        uint rows = band_rows(b, h);
        float width = rows == 0u ? 0.0 : float(sums[layer].band_pixels[b]) / (float(rows) * float(w));
        float per_row = rows == 0u ? 1.0 : float(sums[layer].band_runs[b]) / float(rows);
        descriptors[o + b] = clamp(width, 0.0, 1.0);
        descriptors[o + uint(CONTOUR_BANDS) + b] = clamp((per_row - 1.0) / 2.0, 0.0, 1.0);
        float skyline = w == 0u ? 0.0 : float(sums[layer].band_tops[b]) / float(w);
        descriptors[o + 2u * uint(CONTOUR_BANDS) + b] = clamp(skyline, 0.0, 1.0);
    }
    o += 3u * uint(CONTOUR_BANDS);
#endif
#if DESCRIPTOR_COLOUR
    uint total = 0u;
    for (uint c = 0u; c < uint(COLOUR_BINS); ++c) {
        total += sums[layer].colour_pixels[c];
    }
    for (uint c = 0u; c < uint(COLOUR_BINS); ++c) {
        descriptors[o + c] = total == 0u ? 0.0 : float(sums[layer].colour_pixels[c]) / float(total);
    }
#endif
}
