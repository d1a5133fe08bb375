#version 460
// STRATEGY_LAYER_TEXELS, pixel pass: layer-lanes' shape (one invocation per layer and band of
// rows, consecutive layers in neighbouring lanes, face runs along the rows; see
// reduce_layer_lanes.comp) with its loads made four pixels wide. The ids are read as linear
// layers of rows through an RGBA32UI uniform texel buffer, one fetch four neighbouring pixels:
// on a CPU device the memory of the linear image the raster pass rendered into (rows as the
// driver pads them), elsewhere a copy of the layers (rows padded to a multiple of four pixels,
// `id_row_pixels` in src/abi.rs); pc.id_row_texels and pc.id_layer_texels say where rows and
// layers start. The pixel weights
// come four at a time the same way from a table padded like the copy. No other memory is read
// in the pixel loop. A band has at most LAYER_TEXEL_BAND_QUADS texels of
// a row each (llvmpipe's 65,535-iteration limit, see reduce_layer_lanes.comp): a whole layer
// up to 256².
//
// Why (measured on lavapipe, BENCHMARKS §2): llvmpipe gathers a texel fetch as one vector load
// per lane, so a fetch of four 32-bit channels costs about what a one-channel imageLoad does,
// with no 2-D bounds checks; a storage-buffer load (layer-lanes' weight per object pixel) is a
// scalar loop over the lanes. llvmpipe also runs both sides of every branch under a mask, so
// what the loop costs is everything in its body, taken or not: here four id steps, three
// fetches and four run flushes per four pixels.
//
// What it counts is what layer-lanes counts: per (job, face) pixels and solid-angle weight in
// the tallies (zeroed by a fill before this pass), per layer the object pixels, silhouette
// edges and bounding box. Padding pixels (x ≥ R) are background, which is what the image
// extended by background has there, so a row's last object pixel counts its pair on the right
// through them, or through the end-of-row term when R is a multiple of four.
#extension GL_EXT_shader_atomic_int64 : require
#include "thumbgal.glsl"

layout(local_size_x = LAYER_LANES) in;

layout(std430, set = 0, binding = BINDING_JOBS) readonly buffer Jobs { Job jobs[]; };
layout(std430, set = 0, binding = BINDING_COUNTERS) buffer Counters { LayerCounters counters[]; };
layout(std430, set = 0, binding = BINDING_FACE_TALLIES) buffer FaceTallies { FaceTally tallies[]; };
layout(set = 0, binding = BINDING_ID_QUADS) uniform usamplerBuffer id_quads;
layout(set = 0, binding = BINDING_WEIGHT_QUADS) uniform usamplerBuffer weight_quads;
layout(push_constant) uniform Push { ReducePush pc; };

#include "layer_bands.glsl"

// The state of one invocation's walk along a row.
struct Walk {
    uint left;        // id of the pixel on the left (0: background or outside)
    uint run_id;      // id of the current run (0: a background run, never flushed)
    uint run_count;
    uint run_weight;
    uint edges;
    uint row_pixels;
    uint min_x;
    uint max_x;
};

// One pixel at column x: its id, the id above it and its weight.
void step(inout Walk w, uint here, uint above, uint weight, uint x, uint slot_base, bool in_batch) {
    bool object = here != 0u;
    w.edges += uint(object != (w.left != 0u)) + uint(object != (above != 0u));
    bool change = here != w.run_id;
    if (change && w.run_id != 0u && in_batch) {
        flush_run(slot_base + w.run_id, w.run_count, w.run_weight);
    }
    // Background runs count too; they are never flushed.
    w.run_count = change ? 1u : w.run_count + 1u;
    w.run_weight = change ? weight : w.run_weight + weight;
    w.run_id = here;
    w.row_pixels += uint(object);
    w.min_x = min(w.min_x, object ? x : 0xffffffffu);
    w.max_x = max(w.max_x, object ? x : 0u);
    w.left = here;
}

void main() {
    // Lanes past the last layer walk the last layer too and write nothing: no early return, so
    // the loops stay uniform.
    bool in_batch = gl_GlobalInvocationID.x < pc.job_count;
    uint layer = min(gl_GlobalInvocationID.x, pc.job_count - 1u);
    uint r = pc.resolution;
    uint quads = (r + 3u) / 4u;
    uint band_rows = max(1u, LAYER_TEXEL_BAND_QUADS / quads);
    uint y0 = gl_WorkGroupID.y * band_rows;
    uint y1 = min(y0 + band_rows, r);
    // Rows of the ids are pc.id_row_texels texels apart (at least `quads`), those of the
    // weight table `quads`.
    int id_row = int(pc.id_row_texels);
    int layer_base = int(layer * pc.id_layer_texels);
    // Tally slot of face id `id` (face index + 1) of this job.
    Job job = jobs[layer];
    uint slot_base = job.visible_base * 32u - 1u - job.face_offset;

    uint pixels = 0u, edges = 0u;
    uint min_x = 0xffffffffu, min_y = 0xffffffffu, max_x = 0u, max_y = 0u;
    for (uint y = y0; y < y1; ++y) {
        Walk w = Walk(0u, 0u, 0u, 0u, 0u, 0u, 0xffffffffu, 0u);
        int row = layer_base + int(y) * id_row;
        // Row 0 has background above it: its "above" fetch reads row 0 itself and is masked.
        int above_row = y == 0u ? row : row - id_row;
        uvec4 has_above = uvec4(y == 0u ? 0u : 0xffffffffu);
        int weight_row = int(y * quads);
        for (uint q = 0u; q < quads; ++q) {
            uint x = 4u * q;
            uvec4 inside = uvec4(lessThan(uvec4(x) + uvec4(0u, 1u, 2u, 3u), uvec4(r))) * 0xffffffffu;
            uvec4 here = texelFetch(id_quads, row + int(q)) & inside;
            uvec4 above = texelFetch(id_quads, above_row + int(q)) & inside & has_above;
            uvec4 weight = texelFetch(weight_quads, weight_row + int(q));
            step(w, here.x, above.x, weight.x, x, slot_base, in_batch);
            step(w, here.y, above.y, weight.y, x + 1u, slot_base, in_batch);
            step(w, here.z, above.z, weight.z, x + 2u, slot_base, in_batch);
            step(w, here.w, above.w, weight.w, x + 3u, slot_base, in_batch);
        }
        if (w.run_id != 0u && in_batch) {
            flush_run(slot_base + w.run_id, w.run_count, w.run_weight);
        }
        edges += w.edges + uint(w.left != 0u);
        if (w.row_pixels != 0u) {
            min_y = min(min_y, y);
            max_y = y;
        }
        min_x = min(min_x, w.min_x);
        max_x = max(max_x, w.max_x);
        pixels += w.row_pixels;
    }
    // The last row's pairs below it, with the background outside.
    if (y1 == r) {
        int row = layer_base + int(r - 1u) * id_row;
        for (uint q = 0u; q < quads; ++q) {
            uvec4 inside = uvec4(lessThan(uvec4(4u * q) + uvec4(0u, 1u, 2u, 3u), uvec4(r)));
            uvec4 object = uvec4(notEqual(texelFetch(id_quads, row + int(q)), uvec4(0u))) * inside;
            edges += object.x + object.y + object.z + object.w;
        }
    }
    if (in_batch) {
        add_band(layer, r, edges, pixels, min_x, min_y, max_x, max_y);
    }
}
