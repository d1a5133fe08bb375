#version 460
// Per-face reduction: counts the faces with at least one visible pixel and sums their areas.
// One workgroup per job walks that job's visible-face bits.
#extension GL_KHR_shader_subgroup_arithmetic : require
#extension GL_EXT_shader_atomic_int64 : require
#include "thumbgal.glsl"

#define GROUP_WIDTH 64
layout(local_size_x = GROUP_WIDTH) in;

layout(std430, set = 0, binding = BINDING_JOBS) readonly buffer Jobs { Job jobs[]; };
layout(std430, set = 0, binding = BINDING_FACES) readonly buffer Faces { Face faces[]; };
layout(std430, set = 0, binding = BINDING_COUNTERS) buffer Counters { LayerCounters counters[]; };
layout(std430, set = 0, binding = BINDING_VISIBLE_BITS) readonly buffer VisibleBits { uint visible_bits[]; };

void main() {
    uint layer = gl_WorkGroupID.x;
    Job job = jobs[layer];
    uint words = (job.face_count + 31u) / 32u;
    uint visible = 0u;
    uint64_t area = 0ul;
    for (uint w = gl_LocalInvocationID.x; w < words; w += GROUP_WIDTH) {
        uint bits = visible_bits[job.visible_base + w];
        visible += bitCount(bits);
        while (bits != 0u) {
            int b = findLSB(bits);
            bits &= bits - 1u;
            area += uint64_t(faces[job.face_offset + w * 32u + uint(b)].area_fixed);
        }
    }
    visible = subgroupAdd(visible);
    if (subgroupElect() && visible != 0u) {
        atomicAdd(counters[layer].visible_faces, visible);
    }
    if (area != 0ul) {
        atomicAdd(counters[layer].visible_area_fixed, area);
    }
}
