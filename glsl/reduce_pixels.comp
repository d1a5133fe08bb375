#version 460
// Per-pixel reduction of the visibility buffer into integer counters (SPEC §6).
//
// Shape chosen for lavapipe (see ../BENCHMARKS.md): 64 invocations per workgroup, each walks a
// column strip of STRIP_ROWS rows keeping the rows above and below in registers; histograms go to
// shared memory, scalar counters are reduced with subgroup operations, and only one invocation
// per subgroup (and one per shared bin) touches global memory.
#extension GL_KHR_shader_subgroup_arithmetic : require
#extension GL_KHR_shader_subgroup_basic : require
#extension GL_KHR_shader_subgroup_vote : require
#extension GL_EXT_shader_atomic_int64 : require
#include "thumbgal.glsl"

#define GROUP_WIDTH 64
#define STRIP_ROWS 64
layout(local_size_x = GROUP_WIDTH) in;

layout(std430, set = 0, binding = BINDING_JOBS) readonly buffer Jobs { Job jobs[]; };
layout(std430, set = 0, binding = BINDING_FACES) readonly buffer Faces { Face faces[]; };
layout(set = 0, binding = BINDING_VISIBILITY, r32ui) uniform readonly uimage2DArray visibility;
layout(std430, set = 0, binding = BINDING_COUNTERS) buffer Counters { LayerCounters counters[]; };
layout(std430, set = 0, binding = BINDING_VISIBLE_BITS) buffer VisibleBits { uint visible_bits[]; };
layout(std430, set = 0, binding = BINDING_PIXEL_WEIGHTS) readonly buffer PixelWeights { uint pixel_weights[]; };
layout(push_constant) uniform Push { ReducePush pc; };

shared uint s_luminance[LUMINANCE_BINS];
shared uint s_terminal_pixels[MAX_TERMINALS];
shared uint s_terminal_weight[MAX_TERMINALS];

uint load_id(int x, int y, int layer) {
    int r = int(pc.resolution);
    if (x < 0 || y < 0 || x >= r || y >= r) {
        return 0u;
    }
    return imageLoad(visibility, ivec3(x, y, layer)).r;
}

void main() {
    uint lid = gl_LocalInvocationID.x;
    for (uint i = lid; i < LUMINANCE_BINS; i += GROUP_WIDTH) {
        s_luminance[i] = 0u;
    }
    for (uint i = lid; i < MAX_TERMINALS; i += GROUP_WIDTH) {
        s_terminal_pixels[i] = 0u;
        s_terminal_weight[i] = 0u;
    }
    barrier();

    int layer = int(gl_WorkGroupID.z);
    Job job = jobs[layer];
    int x = int(gl_WorkGroupID.x * GROUP_WIDTH + lid);
    int y0 = int(gl_WorkGroupID.y * STRIP_ROWS);
    int y1 = min(y0 + STRIP_ROWS, int(pc.resolution));

    uint pixels = 0u, edges = 0u, left = 0u, right = 0u, up = 0u;
    uint min_x = 0xffffffffu, min_y = 0xffffffffu, max_x = 0u, max_y = 0u;
    bool any = false;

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

                pixels += 1u;
                any = true;
                min_x = min(min_x, uint(x));
                max_x = max(max_x, uint(x));
                min_y = min(min_y, uint(y));
                max_y = max(max_y, uint(y));
                edges += uint(above == 0u) + uint(below == 0u)
                       + uint(load_id(x - 1, y, layer) == 0u) + uint(load_id(x + 1, y, layer) == 0u);

                vec3 n = view_normal(job, face.normal);
                if (dot(n, pixel_ray(uint(x), uint(y), pc.resolution, pc.focal_px)) > 0.0) {
                    n = -n;
                }
                if (n.y >= abs(n.x)) {
                    up += 1u;
                } else if (n.x < 0.0) {
                    left += 1u;
                } else {
                    right += 1u;
                }
                float lum = clamp(luma(face.color) * shade(n), 0.0, 1.0);
                atomicAdd(s_luminance[uint(round(lum * 255.0))], 1u);
                atomicAdd(s_terminal_pixels[face.terminal], 1u);
                atomicAdd(s_terminal_weight[face.terminal], pixel_weights[uint(y) * pc.resolution + uint(x)]);
            }
            above = here;
            here = below;
        }
    }

    pixels = subgroupAdd(pixels);
    edges = subgroupAdd(edges);
    left = subgroupAdd(left);
    right = subgroupAdd(right);
    up = subgroupAdd(up);
    bool group_any = subgroupAny(any);
    min_x = subgroupMin(min_x);
    min_y = subgroupMin(min_y);
    max_x = subgroupMax(max_x);
    max_y = subgroupMax(max_y);
    if (subgroupElect() && group_any) {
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

    barrier();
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
}
