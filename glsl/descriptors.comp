#version 460
// Shape descriptors, pixel pass: the integer sums behind each layer's descriptor floats
// (docs/descriptors.md; CPU reference: descriptors::reference_descriptor_counters). It runs
// after the attribute reduction, whose counters give it the silhouette's bounding box.
//
// Zernike (DESCRIPTOR_ZERNIKE). Input: the binary silhouette (id ≠ 0) inside the unit disk, the
// circle inscribed in the R×R image (the framed bounding sphere), image y up. The host's basis
// table holds, per pixel, round(2^ZERNIKE_FRACTION_BITS · V) for the real part of every
// V_nm = R_nm(ρ)·e^{imθ} with 0 ≤ m ≤ n ≤ ZERNIKE_ORDER, n − m even, and the imaginary part
// where m > 0 (ZERNIKE_TERMS integers; zero outside the disk). Summing those integers over the
// silhouette gives the unnormalised moments exactly and in any order; term 0 (V_00 = 1) counts
// the silhouette pixels in the disk. finalize divides |Σ V_nm| by it.
//
// Contour (DESCRIPTOR_CONTOUR). Input: the silhouette and its bounding box (LayerCounters).
// Rows of the box fall into CONTOUR_BANDS bands, band = (y − min_y)·BANDS / height; per band the
// pass counts object pixels and horizontal runs (object pixels whose left neighbour is
// background) and skyline pixels (object pixels whose upper neighbour is background): the width
// profile, the boundary crossings per row, and where the upper outline lies.
//
// Colour (DESCRIPTOR_COLOUR). Input: each object pixel's face base colour (not its shading),
// binned by colour_bin (descriptors.glsl); counts pixels per bin.
//
// Shape: one invocation per column of a STRIP_ROWS-row strip, as the reductions walk the image;
// counts stay in registers, are summed over the subgroup and reach memory by one atomic per
// subgroup and counter (64-bit for the signed Zernike sums). Integer sums: any order, any
// subgroup size, the same result.
#extension GL_KHR_shader_subgroup_arithmetic : require
#extension GL_KHR_shader_subgroup_basic : require
#extension GL_EXT_shader_atomic_int64 : require
#include "descriptors.glsl"

layout(local_size_x = GROUP_WIDTH) in;

layout(std430, set = 0, binding = BINDING_FACES) readonly buffer Faces { Face faces[]; };
layout(std430, set = 0, binding = BINDING_COUNTERS) readonly buffer Counters { LayerCounters counters[]; };
layout(std430, set = DESCRIPTOR_SET, binding = BINDING_DESCRIPTOR_COUNTERS) buffer Sums { DescriptorCounters sums[]; };
layout(std430, set = DESCRIPTOR_SET, binding = BINDING_ZERNIKE_BASIS) readonly buffer Basis { int basis[]; };
layout(push_constant) uniform Push { ReducePush pc; };

#include "visibility_ids.glsl"

void main() {
    int layer = int(gl_WorkGroupID.z);
    // Uniform over the workgroup: an empty layer has no bounding box and adds nothing.
    if (counters[layer].object_pixels == 0u) {
        return;
    }
    int x = int(gl_WorkGroupID.x * GROUP_WIDTH + gl_LocalInvocationID.x);
    int y0 = int(gl_WorkGroupID.y * STRIP_ROWS);
    int y1 = min(y0 + STRIP_ROWS, int(pc.resolution));
    uint min_y = pc.resolution - counters[layer].r_minus_min_y;
    uint height = counters[layer].max_y_plus1 - min_y;

#if DESCRIPTOR_ZERNIKE
    int moments[ZERNIKE_TERMS];
    for (int t = 0; t < ZERNIKE_TERMS; ++t) {
        moments[t] = 0;
    }
#endif
#if DESCRIPTOR_CONTOUR
    uint band_pixels[CONTOUR_BANDS];
    uint band_runs[CONTOUR_BANDS];
    uint band_tops[CONTOUR_BANDS];
    for (int b = 0; b < CONTOUR_BANDS; ++b) {
        band_pixels[b] = 0u;
        band_runs[b] = 0u;
        band_tops[b] = 0u;
    }
#endif
#if DESCRIPTOR_COLOUR
    uint colour[COLOUR_BINS];
    for (int c = 0; c < COLOUR_BINS; ++c) {
        colour[c] = 0u;
    }
#endif

    // Lanes past the image's right edge read background and add nothing, but stay active for
    // the subgroup sums below.
    uint above = load_id(x, y0 - 1, layer);
    for (int y = y0; y < y1; ++y) {
        uint id = load_id(x, y, layer);
        bool top = above == 0u;
        above = id;
        if (id == 0u) {
            continue;
        }
#if DESCRIPTOR_ZERNIKE
        uint base = (uint(y) * pc.resolution + uint(x)) * uint(ZERNIKE_TERMS);
        for (int t = 0; t < ZERNIKE_TERMS; ++t) {
            moments[t] += basis[base + uint(t)];
        }
#endif
#if DESCRIPTOR_CONTOUR
        uint band = (uint(y) - min_y) * uint(CONTOUR_BANDS) / height;
        band_pixels[band] += 1u;
        band_runs[band] += uint(load_id(x - 1, y, layer) == 0u);
        band_tops[band] += uint(top);
#endif
#if DESCRIPTOR_COLOUR
        colour[colour_bin(faces[id - 1u].color)] += 1u;
#endif
    }

#if DESCRIPTOR_ZERNIKE
    for (int t = 0; t < ZERNIKE_TERMS; ++t) {
        int s = subgroupAdd(moments[t]);
        if (subgroupElect() && s != 0) {
            atomicAdd(sums[layer].zernike[t], int64_t(s));
        }
    }
#endif
#if DESCRIPTOR_CONTOUR
    for (int b = 0; b < CONTOUR_BANDS; ++b) {
        uint p = subgroupAdd(band_pixels[b]);
        uint r = subgroupAdd(band_runs[b]);
        uint t = subgroupAdd(band_tops[b]);
        if (subgroupElect() && p != 0u) {
            atomicAdd(sums[layer].band_pixels[b], p);
            atomicAdd(sums[layer].band_runs[b], r);
            atomicAdd(sums[layer].band_tops[b], t);
        }
    }
#endif
#if DESCRIPTOR_COLOUR
    for (int c = 0; c < COLOUR_BINS; ++c) {
        uint p = subgroupAdd(colour[c]);
        if (subgroupElect() && p != 0u) {
            atomicAdd(sums[layer].colour_pixels[c], p);
        }
    }
#endif
}
