#version 460
// Per-pixel reduction of the visibility buffer into integer counters.
//
// Every strategy uses the same shape (64 invocations per workgroup, each walking a column strip
// of STRIP_ROWS rows with the rows above and below kept in registers) and differs only in how
// counts reach the per-layer counters, selected with -DSTRATEGY=... (see ../BENCHMARKS.md):
//   STRATEGY_GLOBAL    every pixel updates every counter with global atomics;
//   STRATEGY_SHARED    scalar counters and histograms in shared memory, merged once per group;
//   STRATEGY_SUBGROUP  scalar counters in registers reduced with subgroup operations, histograms
//                      in shared memory, one global atomic per subgroup / non-empty bin.
// STRATEGY_FACE_RUNS lives in reduce_face_runs.comp.
#extension GL_KHR_shader_subgroup_arithmetic : require
#extension GL_KHR_shader_subgroup_basic : require
#extension GL_KHR_shader_subgroup_vote : require
#extension GL_EXT_shader_atomic_int64 : require
#include "thumbgal.glsl"

#define STRATEGY_GLOBAL 0
#define STRATEGY_SHARED 1
#define STRATEGY_SUBGROUP 2
#ifndef STRATEGY
#define STRATEGY STRATEGY_SUBGROUP
#endif

layout(local_size_x = GROUP_WIDTH) in;

layout(std430, set = 0, binding = BINDING_JOBS) readonly buffer Jobs { Job jobs[]; };
layout(std430, set = 0, binding = BINDING_FACES) readonly buffer Faces { Face faces[]; };
layout(std430, set = 0, binding = BINDING_COUNTERS) buffer Counters { LayerCounters counters[]; };
layout(std430, set = 0, binding = BINDING_VISIBLE_BITS) buffer VisibleBits { uint visible_bits[]; };
layout(std430, set = 0, binding = BINDING_PIXEL_WEIGHTS) readonly buffer PixelWeights { uint pixel_weights[]; };
layout(push_constant) uniform Push { ReducePush pc; };

#if STRATEGY != STRATEGY_GLOBAL
shared uint s_luminance[LUMINANCE_BINS];
shared uint s_terminal_pixels[MAX_TERMINALS];
shared uint s_terminal_weight[MAX_TERMINALS];
#endif
#if STRATEGY == STRATEGY_SHARED
// pixels, edges, left, right, up, R − min x, R − min y, max x + 1, max y + 1
shared uint s_scalars[9];
#endif

#include "visibility_ids.glsl"

void main() {
    uint lid = gl_LocalInvocationID.x;
    int layer = int(gl_WorkGroupID.z);
#if STRATEGY != STRATEGY_GLOBAL
    for (uint i = lid; i < LUMINANCE_BINS; i += GROUP_WIDTH) {
        s_luminance[i] = 0u;
    }
    for (uint i = lid; i < MAX_TERMINALS; i += GROUP_WIDTH) {
        s_terminal_pixels[i] = 0u;
        s_terminal_weight[i] = 0u;
    }
#endif
#if STRATEGY == STRATEGY_SHARED
    if (lid < 9u) {
        s_scalars[lid] = 0u;
    }
#endif
#if STRATEGY != STRATEGY_GLOBAL
    barrier();
#endif

    Job job = jobs[layer];
    int x = int(gl_WorkGroupID.x * GROUP_WIDTH + lid);
    int y0 = int(gl_WorkGroupID.y * STRIP_ROWS);
    int y1 = min(y0 + STRIP_ROWS, int(pc.resolution));

    uint pixels = 0u, edges = 0u, left = 0u, right = 0u, up = 0u;
    uint min_x = 0xffffffffu, min_y = 0xffffffffu, max_x = 0u, max_y = 0u;

    if (x < int(pc.resolution)) {
        uint above = load_id(x, y0 - 1, layer);
        uint here = load_id(x, y0, layer);
        for (int y = y0; y < y1; ++y) {
            uint below = load_id(x, y + 1, layer);
            if (here != 0u) {
                uint face_index = here - 1u;
                Face face = faces[face_index];
                uint local_face = face_index - job.face_offset;

                uint word = job.visible_base + (local_face >> 5);
                uint bit = 1u << (local_face & 31u);
                if ((visible_bits[word] & bit) == 0u) {
                    atomicOr(visible_bits[word], bit);
                }

                uint pixel_edges = uint(above == 0u) + uint(below == 0u)
                                 + uint(load_id(x - 1, y, layer) == 0u) + uint(load_id(x + 1, y, layer) == 0u);
                vec3 n = view_normal(job, face.normal);
                if (dot(n, pixel_ray(uint(x), uint(y), pc.resolution, job.focal_px)) > 0.0) {
                    n = -n;
                }
                uint is_up = uint(n.y >= abs(n.x));
                uint is_left = (1u - is_up) * uint(n.x < 0.0);
                uint is_right = 1u - is_up - is_left;
                uint bin = luminance_bin(face.color, n);
                uint weight = pixel_weights[uint(y) * pc.resolution + uint(x)];
#if STRATEGY == STRATEGY_GLOBAL
                atomicAdd(counters[layer].object_pixels, 1u);
                atomicAdd(counters[layer].silhouette_edges, pixel_edges);
                atomicAdd(counters[layer].normal_left, is_left);
                atomicAdd(counters[layer].normal_right, is_right);
                atomicAdd(counters[layer].normal_up, is_up);
                atomicMax(counters[layer].r_minus_min_x, pc.resolution - uint(x));
                atomicMax(counters[layer].r_minus_min_y, pc.resolution - uint(y));
                atomicMax(counters[layer].max_x_plus1, uint(x) + 1u);
                atomicMax(counters[layer].max_y_plus1, uint(y) + 1u);
                atomicAdd(counters[layer].luminance_hist[bin], 1u);
                atomicAdd(counters[layer].terminal_pixels[face.terminal], 1u);
                atomicAdd(counters[layer].terminal_weight[face.terminal], uint64_t(weight));
#else
#if STRATEGY == STRATEGY_SHARED
                atomicAdd(s_scalars[0], 1u);
                atomicAdd(s_scalars[1], pixel_edges);
                atomicAdd(s_scalars[2], is_left);
                atomicAdd(s_scalars[3], is_right);
                atomicAdd(s_scalars[4], is_up);
                atomicMax(s_scalars[5], pc.resolution - uint(x));
                atomicMax(s_scalars[6], pc.resolution - uint(y));
                atomicMax(s_scalars[7], uint(x) + 1u);
                atomicMax(s_scalars[8], uint(y) + 1u);
#else
                pixels += 1u;
                edges += pixel_edges;
                left += is_left;
                right += is_right;
                up += is_up;
                min_x = min(min_x, uint(x));
                max_x = max(max_x, uint(x));
                min_y = min(min_y, uint(y));
                max_y = max(max_y, uint(y));
#endif
                atomicAdd(s_luminance[bin], 1u);
                atomicAdd(s_terminal_pixels[face.terminal], 1u);
                atomicAdd(s_terminal_weight[face.terminal], weight);
#endif
            }
            above = here;
            here = below;
        }
    }

#if STRATEGY == STRATEGY_SUBGROUP
    bool any_pixels = subgroupAny(pixels != 0u);
    pixels = subgroupAdd(pixels);
    edges = subgroupAdd(edges);
    left = subgroupAdd(left);
    right = subgroupAdd(right);
    up = subgroupAdd(up);
    min_x = subgroupMin(min_x);
    min_y = subgroupMin(min_y);
    max_x = subgroupMax(max_x);
    max_y = subgroupMax(max_y);
    if (subgroupElect() && any_pixels) {
        atomicAdd(counters[layer].object_pixels, pixels);
        atomicAdd(counters[layer].silhouette_edges, edges);
        atomicAdd(counters[layer].normal_left, left);
        atomicAdd(counters[layer].normal_right, right);
        atomicAdd(counters[layer].normal_up, up);
        atomicMax(counters[layer].r_minus_min_x, pc.resolution - min_x);
        atomicMax(counters[layer].r_minus_min_y, pc.resolution - min_y);
        atomicMax(counters[layer].max_x_plus1, max_x + 1u);
        atomicMax(counters[layer].max_y_plus1, max_y + 1u);
    }
#endif
#if STRATEGY != STRATEGY_GLOBAL
    barrier();
#endif
#if STRATEGY == STRATEGY_SHARED
    if (lid == 0u && s_scalars[0] != 0u) {
        atomicAdd(counters[layer].object_pixels, s_scalars[0]);
        atomicAdd(counters[layer].silhouette_edges, s_scalars[1]);
        atomicAdd(counters[layer].normal_left, s_scalars[2]);
        atomicAdd(counters[layer].normal_right, s_scalars[3]);
        atomicAdd(counters[layer].normal_up, s_scalars[4]);
        atomicMax(counters[layer].r_minus_min_x, s_scalars[5]);
        atomicMax(counters[layer].r_minus_min_y, s_scalars[6]);
        atomicMax(counters[layer].max_x_plus1, s_scalars[7]);
        atomicMax(counters[layer].max_y_plus1, s_scalars[8]);
    }
#endif
#if STRATEGY != STRATEGY_GLOBAL
    for (uint i = lid; i < LUMINANCE_BINS; i += GROUP_WIDTH) {
        if (s_luminance[i] != 0u) {
            atomicAdd(counters[layer].luminance_hist[i], s_luminance[i]);
        }
    }
    for (uint i = lid; i < MAX_TERMINALS; i += GROUP_WIDTH) {
        if (s_terminal_pixels[i] != 0u) {
            atomicAdd(counters[layer].terminal_pixels[i], s_terminal_pixels[i]);
            atomicAdd(counters[layer].terminal_weight[i], uint64_t(s_terminal_weight[i]));
        }
    }
#endif
}
