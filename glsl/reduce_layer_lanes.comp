#version 460
// STRATEGY_LAYER_LANES, pixel pass: one invocation per (layer, band of rows), walking its band
// row by row; no subgroup operations and no shared memory. The shape of a CPU loop, for devices
// whose invocations are the SIMD lanes of a CPU core (lavapipe, where it is the default
// strategy): the lanes of a vector walk the same pixel of consecutive layers in lock-step, so
// the loops' control flow is uniform and each id load is one gather from the 8 layers. A band
// has at most LAYER_LANE_PIXELS pixels (src/abi.rs: llvmpipe stops an invocation's loops after
// 65,535 iterations in all).
//
// Why this shape on lavapipe (measured, BENCHMARKS §2): every access to a storage buffer whose
// address is not a constant, atomics included, runs as a scalar loop over the vector's lanes,
// while an imageLoad is a vector gather. The cost of a reduction there is the number of times
// such a loop runs. Face-runs' column strips flush a run into the tallies whenever any lane's
// run ends, and its shuffles and votes are lane loops of their own; here the only such loop in
// the pixel loop is the one 64-bit atomic that adds a finished horizontal run (pixels and
// weight, packed as in face-runs) to its face's tally, plus the weight load of object pixels.
// A layer's tallies belong to its one invocation, but the atomic stays: on lavapipe a plain
// read-modify-write of the same 64 bits is a gather plus a scatter loop, which costs more.
// A discrete GPU wants thousands of invocations and this has a few per layer, so face-runs
// stays the strategy there.
//
// What it counts is what face-runs counts: per (job, face) pixels and solid-angle weight in the
// tallies, per layer the object pixels, silhouette edges and bounding box. A silhouette edge is
// a pair of 4-adjacent pixels, one object and one background, in the image extended by
// background: each pixel counts its pair with the pixel on its left and the pixel above it, the
// last pixel of a row its pair on the right, the last row its pairs below. So a pixel needs the
// id above it and its own; the left one is still in a register. Each pair belongs to one band.
// reduce_faces.comp (built with FACE_RUNS) then turns the tallies into the layer's histograms.
#extension GL_EXT_shader_atomic_int64 : require
#include "thumbgal.glsl"

layout(local_size_x = LAYER_LANES) in;

layout(std430, set = 0, binding = BINDING_JOBS) readonly buffer Jobs { Job jobs[]; };
layout(std430, set = 0, binding = BINDING_COUNTERS) buffer Counters { LayerCounters counters[]; };
layout(std430, set = 0, binding = BINDING_PIXEL_WEIGHTS) readonly buffer PixelWeights { uint pixel_weights[]; };
layout(std430, set = 0, binding = BINDING_FACE_TALLIES) buffer FaceTallies { FaceTally tallies[]; };
layout(push_constant) uniform Push { ReducePush pc; };

#include "layer_bands.glsl"

#include "visibility_ids.glsl"

void main() {
    // Lanes past the last layer walk the last layer too and write nothing: no early return, so
    // the loops stay uniform.
    bool in_batch = gl_GlobalInvocationID.x < pc.job_count;
    uint layer = min(gl_GlobalInvocationID.x, pc.job_count - 1u);
    Job job = jobs[layer];
    int r = int(pc.resolution);
    int band_rows = max(1, int(LAYER_LANE_PIXELS / pc.resolution));
    int y0 = int(gl_WorkGroupID.y) * band_rows;
    int y1 = min(y0 + band_rows, r);
    // Tally slot of face id `id` (face index + 1) of this job.
    uint slot_base = job.visible_base * 32u - 1u - job.face_offset;

    uint pixels = 0u, edges = 0u;
    uint min_x = 0xffffffffu, min_y = 0xffffffffu, max_x = 0u, max_y = 0u;
    for (int y = y0; y < y1; ++y) {
        uint left = 0u;
        uint run_id = 0u, run_count = 0u, run_weight = 0u;
        uint row_pixels = 0u;
        for (int x = 0; x < r; ++x) {
            uint here = load_id(x, y, int(layer));
            uint above = load_id(x, y - 1, int(layer));
            bool object = here != 0u;
            edges += uint(object != (left != 0u)) + uint(object != (above != 0u));
            if (here != run_id) {
                if (run_id != 0u && in_batch) {
                    flush_run(slot_base + run_id, run_count, run_weight);
                }
                run_id = here;
                run_count = 0u;
                run_weight = 0u;
            }
            if (object) {
                run_count += 1u;
                run_weight += pixel_weights[uint(y) * pc.resolution + uint(x)];
                min_x = min(min_x, uint(x));
                max_x = max(max_x, uint(x));
                row_pixels += 1u;
            }
            left = here;
        }
        if (run_id != 0u && in_batch) {
            flush_run(slot_base + run_id, run_count, run_weight);
        }
        edges += uint(left != 0u);
        if (row_pixels != 0u) {
            min_y = min(min_y, uint(y));
            max_y = uint(y);
        }
        pixels += row_pixels;
    }
    if (y1 == r) {
        for (int x = 0; x < r; ++x) {
            edges += uint(load_id(x, r - 1, int(layer)) != 0u);
        }
    }
    if (in_batch) {
        add_band(layer, pc.resolution, edges, pixels, min_x, min_y, max_x, max_y);
    }
}
