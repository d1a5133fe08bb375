#version 460
// STRATEGY_FACE_RUNS, pixel pass: the fastest shape on lavapipe (see ../BENCHMARKS.md).
//
// A flat face's normal class and luminance do not change across its pixels (a plane is seen
// from one side by every ray of one eye), so the pixel pass only counts pixels and solid-angle
// weight per (job, face). Walking a column strip, consecutive pixels usually show the same
// face: counts run up in registers and reach memory once per run, not once per pixel.
// reduce_faces.comp (built with FACE_RUNS) then finds the visible faces from their tallies,
// turns the tallies into the layer's histograms and zeroes them again, so the tally buffer
// never needs clearing between batches. (Setting a visible-face bit per run as well cost a
// load and often an atomic per run; BENCHMARKS §2.) Silhouette and AABB are reduced as in STRATEGY_SUBGROUP; the left and right
// neighbours come from the adjacent lanes by subgroup shuffles, so only lanes at a subgroup's
// edge load them from the image.
#extension GL_KHR_shader_subgroup_arithmetic : require
#extension GL_KHR_shader_subgroup_basic : require
#extension GL_KHR_shader_subgroup_vote : require
#extension GL_KHR_shader_subgroup_shuffle_relative : require
#extension GL_EXT_shader_atomic_int64 : require
#include "thumbgal.glsl"

layout(local_size_x = GROUP_WIDTH) in;

layout(std430, set = 0, binding = BINDING_JOBS) readonly buffer Jobs { Job jobs[]; };
layout(std430, set = 0, binding = BINDING_COUNTERS) buffer Counters { LayerCounters counters[]; };
layout(std430, set = 0, binding = BINDING_PIXEL_WEIGHTS) readonly buffer PixelWeights { uint pixel_weights[]; };
layout(std430, set = 0, binding = BINDING_FACE_TALLIES) buffer FaceTallies { FaceTally tallies[]; };
layout(push_constant) uniform Push { ReducePush pc; };

#include "visibility_ids.glsl"

void flush_run(Job job, uint id, uint count, uint weight) {
    if (count != 0u) {
        uint local_face = id - 1u - job.face_offset;
        uint slot = job.visible_base * 32u + local_face;
#ifdef PACKED_TALLIES
        // One atomic a run: on lavapipe each atomic is a loop over the lanes, and the runs'
        // atomics are the larger part of this pass (BENCHMARKS §2).
        atomicAdd(tallies[slot].weight, uint64_t(weight) | (uint64_t(count) << PACKED_TALLY_PIXEL_SHIFT));
#else
        atomicAdd(tallies[slot].pixels, count);
        atomicAdd(tallies[slot].weight, uint64_t(weight));
#endif
    }
}

void main() {
    int layer = int(gl_WorkGroupID.z);
    Job job = jobs[layer];
    int x = int(gl_WorkGroupID.x * GROUP_WIDTH + gl_LocalInvocationID.x);
    int y0 = int(gl_WorkGroupID.y * STRIP_ROWS);
    int y1 = min(y0 + STRIP_ROWS, int(pc.resolution));

    uint pixels = 0u, edges = 0u;
    uint min_x = 0xffffffffu, min_y = 0xffffffffu, max_x = 0u, max_y = 0u;
    uint run_id = 0u, run_count = 0u, run_weight = 0u;

    // Every lane walks its strip, also past the image's right edge (loads there read as
    // background), so the shuffles below always see all lanes active.
    uint above = load_id(x, y0 - 1, layer);
    uint here = load_id(x, y0, layer);
    int left_x = subgroupShuffleUp(x, 1u);
    int right_x = subgroupShuffleDown(x, 1u);
    bool left_in_lane = gl_SubgroupInvocationID > 0u && left_x == x - 1;
    bool right_in_lane = gl_SubgroupInvocationID + 1u < gl_SubgroupSize && right_x == x + 1;
    for (int y = y0; y < y1; ++y) {
        uint below = load_id(x, y + 1, layer);
        uint left_id = subgroupShuffleUp(here, 1u);
        uint right_id = subgroupShuffleDown(here, 1u);
        if (here != 0u) {
            if (!left_in_lane) {
                left_id = load_id(x - 1, y, layer);
            }
            if (!right_in_lane) {
                right_id = load_id(x + 1, y, layer);
            }
            if (here != run_id) {
                flush_run(job, run_id, run_count, run_weight);
                run_id = here;
                run_count = 0u;
                run_weight = 0u;
            }
            run_count += 1u;
            run_weight += pixel_weights[uint(y) * pc.resolution + uint(x)];
            pixels += 1u;
            edges += uint(above == 0u) + uint(below == 0u) + uint(left_id == 0u) + uint(right_id == 0u);
            min_x = min(min_x, uint(x));
            max_x = max(max_x, uint(x));
            min_y = min(min_y, uint(y));
            max_y = max(max_y, uint(y));
        }
        above = here;
        here = below;
    }
    flush_run(job, run_id, run_count, run_weight);

    bool any_pixels = subgroupAny(pixels != 0u);
    pixels = subgroupAdd(pixels);
    edges = subgroupAdd(edges);
    min_x = subgroupMin(min_x);
    min_y = subgroupMin(min_y);
    max_x = subgroupMax(max_x);
    max_y = subgroupMax(max_y);
    if (subgroupElect() && any_pixels) {
        atomicAdd(counters[layer].object_pixels, pixels);
        atomicAdd(counters[layer].silhouette_edges, edges);
        atomicMax(counters[layer].r_minus_min_x, pc.resolution - min_x);
        atomicMax(counters[layer].r_minus_min_y, pc.resolution - min_y);
        atomicMax(counters[layer].max_x_plus1, max_x + 1u);
        atomicMax(counters[layer].max_y_plus1, max_y + 1u);
    }
}
