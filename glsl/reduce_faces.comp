#version 460
// Per-face reduction, one workgroup per job and chunk of FACE_PASS_WORDS words (32 faces each)
// of that job's faces: llvmpipe ends an invocation's loops after 65,535 iterations in all, and
// a lane of one workgroup walking all of a 4M-face job would pass that.
//
// Default build: counts the faces with at least one visible pixel (from the visible-face bits
// reduce_pixels.comp set) and sums their areas.
// FACE_RUNS build: the faces with pixels are those whose tally (from reduce_face_runs.comp) is
// not zero; each lane gathers 32 faces' tallies into a word of bits first, so the loop below
// runs only over visible faces. It adds each one's pixels to the layer's normal classes,
// luminance histogram and terminal counters (its class and luminance hold for all its pixels)
// and zeroes the tally for the next batch.
// FACE_TEXELS build (with FACE_RUNS, for layer-texels): the same sums, reading the tallies,
// face records and planes through uniform texel buffers (a vector gather each on lavapipe,
// where a storage-buffer load is a loop over the lanes), keeping the normal classes in
// registers. A packed tally is 8 bytes, so one fetch tests two faces. The tallies are zeroed
// by a fill before the next batch's pixel pass, not here.
#extension GL_KHR_shader_subgroup_arithmetic : require
#extension GL_EXT_shader_atomic_int64 : require
#extension GL_EXT_control_flow_attributes : require
#include "thumbgal.glsl"

layout(local_size_x = GROUP_WIDTH) in;

layout(std430, set = 0, binding = BINDING_JOBS) readonly buffer Jobs { Job jobs[]; };
layout(std430, set = 0, binding = BINDING_FACES) readonly buffer Faces { Face faces[]; };
layout(std430, set = 0, binding = BINDING_COUNTERS) buffer Counters { LayerCounters counters[]; };
#ifdef FACE_RUNS
layout(std430, set = 0, binding = BINDING_FACE_TALLIES) buffer FaceTallies { FaceTally tallies[]; };
// The same tallies as 32-bit words (TALLY_WORDS a tally), to test whether a face was seen with
// one 32-bit load: on lavapipe a storage-buffer load at a per-lane address is a loop over the
// lanes, and a 64-bit one costs more. Packed, the pixels are the top bits of the 64-bit word,
// so its high 32 bits are zero exactly when they are (no pixels, no weight); unpacked,
// `pixels` is word 2.
layout(std430, set = 0, binding = BINDING_FACE_TALLIES) readonly buffer FaceTallyWords { uint tally_words[]; };
#ifdef PACKED_TALLIES
#define TALLY_WORDS 2u
#define SEEN_WORD 1u
#else
#define TALLY_WORDS 4u
#define SEEN_WORD 2u
#endif
layout(std430, set = 0, binding = BINDING_FACE_PLANES) readonly buffer FacePlanes { float planes[]; };
#ifdef FACE_TEXELS
// The tallies as RGBA32UI texels (two packed tallies a texel, or one unpacked), a Face as two
// RGBA32UI texels, a plane as one R32F texel.
layout(set = 0, binding = BINDING_TALLY_TEXELS) uniform usamplerBuffer tally_texels;
layout(set = 0, binding = BINDING_FACE_TEXELS) uniform usamplerBuffer face_texels;
layout(set = 0, binding = BINDING_PLANE_TEXELS) uniform samplerBuffer plane_texels;
#endif

shared uint s_luminance[LUMINANCE_BINS];
shared uint s_terminal_pixels[MAX_TERMINALS];
shared uint s_classes[3];
#endif
layout(std430, set = 0, binding = BINDING_VISIBLE_BITS) readonly buffer VisibleBits { uint visible_bits[]; };

#ifdef FACE_RUNS
// The view-space normal of a face with world `normal` and `plane` = dot(normal, a vertex), as
// the eye at `eye` sees it: an eye on the back side of the plane sees the face flipped.
vec3 seen_normal(Job job, vec3 normal, float plane, vec3 eye) {
    vec3 n = view_normal(job, normal);
    return plane - dot(normal, eye) > 0.0 ? -n : n;
}
#endif

void main() {
    uint layer = gl_WorkGroupID.x;
    uint lid = gl_LocalInvocationID.x;
    Job job = jobs[layer];
    uint visible = 0u;
    uint64_t area = 0ul;
    // This workgroup's words of the job's faces.
    uint first_word = gl_WorkGroupID.y * FACE_PASS_WORDS;
    uint words = min((job.face_count + 31u) / 32u, first_word + FACE_PASS_WORDS);
#ifdef FACE_RUNS
    for (uint i = lid; i < LUMINANCE_BINS; i += GROUP_WIDTH) {
        s_luminance[i] = 0u;
    }
    for (uint i = lid; i < MAX_TERMINALS; i += GROUP_WIDTH) {
        s_terminal_pixels[i] = 0u;
    }
    if (lid < 3u) {
        s_classes[lid] = 0u;
    }
    barrier();
    vec3 t = vec3(job.view_rows[0].w, job.view_rows[1].w, job.view_rows[2].w);
    vec3 eye = -(t.x * job.view_rows[0].xyz + t.y * job.view_rows[1].xyz + t.z * job.view_rows[2].xyz);
#ifdef FACE_TEXELS
    uint class_pixels[3] = uint[3](0u, 0u, 0u);
    uint run_bin = 0u, run_bin_pixels = 0u;
    uint run_terminal = 0u, run_terminal_pixels = 0u;
    uint64_t run_terminal_weight = 0ul;
    for (uint w = first_word + lid; w < words; w += GROUP_WIDTH) {
        // The word's 32 slots are the job's (its tallies span whole words), and those past its
        // last face are never written, so they test as unseen. Fixed trip counts let the
        // compiler unroll the tests.
        uint first = job.visible_base * 32u + w * 32u;
        uint bits = 0u;
#ifdef PACKED_TALLIES
        // `first` is even: texel first / 2 + c holds slots first + 2c (xy) and first + 2c + 1 (zw).
        [[unroll]] for (uint c = 0u; c < 16u; ++c) {
            uvec4 pair = texelFetch(tally_texels, int(first / 2u + c));
            bits |= (uint(pair.y != 0u) | (uint(pair.w != 0u) << 1u)) << (2u * c);
        }
#else
        [[unroll]] for (uint b = 0u; b < 32u; ++b) {
            bits |= uint(texelFetch(tally_texels, int(first + b)).z != 0u) << b;
        }
#endif
        visible += bitCount(bits);
        // A vector runs this loop as often as its lane with the most visible faces.
        while (bits != 0u) {
            uint f = w * 32u + uint(findLSB(bits));
            bits &= bits - 1u;
            uint slot = job.visible_base * 32u + f;
#ifdef PACKED_TALLIES
            uvec4 pair = texelFetch(tally_texels, int(slot / 2u));
            uvec2 t = (slot & 1u) == 0u ? pair.xy : pair.zw;
            uint face_pixels = t.y >> (PACKED_TALLY_PIXEL_SHIFT - 32u);
            uint64_t weight = uint64_t(t.x) | (uint64_t(t.y & ((1u << (PACKED_TALLY_PIXEL_SHIFT - 32u)) - 1u)) << 32);
#else
            uvec4 t = texelFetch(tally_texels, int(slot));
            uint face_pixels = t.z;
            uint64_t weight = uint64_t(t.x) | (uint64_t(t.y) << 32);
#endif
            uint index = job.face_offset + f;
            uvec4 a = texelFetch(face_texels, int(2u * index));
            uvec4 b = texelFetch(face_texels, int(2u * index + 1u));
            vec3 normal = uintBitsToFloat(a.xyz);
            uint terminal = a.w;
            vec3 color = uintBitsToFloat(b.xyz);
            area += uint64_t(b.w);
            vec3 n = seen_normal(job, normal, texelFetch(plane_texels, int(index)).r, eye);
            uint class_index = normal_class(n);
            class_pixels[0] += class_index == 0u ? face_pixels : 0u;
            class_pixels[1] += class_index == 1u ? face_pixels : 0u;
            class_pixels[2] += class_index == 2u ? face_pixels : 0u;
            // A lane's faces come in table order, where the faces of one shape are neighbours:
            // they mostly share a terminal and a luminance bin, so each is summed while it
            // lasts and added when it changes.
            uint bin = luminance_bin(color, n);
            if (bin != run_bin) {
                if (run_bin_pixels != 0u) {
                    atomicAdd(s_luminance[run_bin], run_bin_pixels);
                }
                run_bin = bin;
                run_bin_pixels = 0u;
            }
            run_bin_pixels += face_pixels;
            if (terminal != run_terminal) {
                if (run_terminal_pixels != 0u) {
                    atomicAdd(s_terminal_pixels[run_terminal], run_terminal_pixels);
                    atomicAdd(counters[layer].terminal_weight[run_terminal], run_terminal_weight);
                }
                run_terminal = terminal;
                run_terminal_pixels = 0u;
                run_terminal_weight = 0ul;
            }
            run_terminal_pixels += face_pixels;
            run_terminal_weight += weight;
        }
    }
    if (run_bin_pixels != 0u) {
        atomicAdd(s_luminance[run_bin], run_bin_pixels);
    }
    if (run_terminal_pixels != 0u) {
        atomicAdd(s_terminal_pixels[run_terminal], run_terminal_pixels);
        atomicAdd(counters[layer].terminal_weight[run_terminal], run_terminal_weight);
    }
    for (uint c = 0u; c < 3u; ++c) {
        if (class_pixels[c] != 0u) {
            atomicAdd(s_classes[c], class_pixels[c]);
        }
    }
#else
    for (uint w = first_word + lid; w < words; w += GROUP_WIDTH) {
        uint bits = 0u;
        for (uint b = 0u; b < 32u && w * 32u + b < job.face_count; ++b) {
            bits |= uint(tally_words[(job.visible_base * 32u + w * 32u + b) * TALLY_WORDS + SEEN_WORD] != 0u) << b;
        }
        visible += bitCount(bits);
        while (bits != 0u) {
            uint f = w * 32u + uint(findLSB(bits));
            bits &= bits - 1u;
            uint slot = job.visible_base * 32u + f;
            uint64_t weight = tallies[slot].weight;
#ifdef PACKED_TALLIES
            uint face_pixels = uint(weight >> PACKED_TALLY_PIXEL_SHIFT);
            weight &= (uint64_t(1) << PACKED_TALLY_PIXEL_SHIFT) - 1ul;
#else
            uint face_pixels = tallies[slot].pixels;
            tallies[slot].pixels = 0u;
#endif
            tallies[slot].weight = 0ul;
            uint index = job.face_offset + f;
            Face face = faces[index];
            area += uint64_t(face.area_fixed);
            vec3 n = seen_normal(job, face.normal, planes[index], eye);
            atomicAdd(s_classes[normal_class(n)], face_pixels);
            atomicAdd(s_luminance[luminance_bin(face.color, n)], face_pixels);
            atomicAdd(s_terminal_pixels[face.terminal], face_pixels);
            atomicAdd(counters[layer].terminal_weight[face.terminal], weight);
        }
    }
#endif
#else
    for (uint w = first_word + lid; w < words; w += GROUP_WIDTH) {
        uint bits = visible_bits[job.visible_base + w];
        visible += bitCount(bits);
        while (bits != 0u) {
            int b = findLSB(bits);
            bits &= bits - 1u;
            area += uint64_t(faces[job.face_offset + w * 32u + uint(b)].area_fixed);
        }
    }
#endif
    visible = subgroupAdd(visible);
    if (subgroupElect() && visible != 0u) {
        atomicAdd(counters[layer].visible_faces, visible);
    }
    if (area != 0ul) {
        atomicAdd(counters[layer].visible_area_fixed, area);
    }
#ifdef FACE_RUNS
    barrier();
    for (uint i = lid; i < LUMINANCE_BINS; i += GROUP_WIDTH) {
        if (s_luminance[i] != 0u) {
            atomicAdd(counters[layer].luminance_hist[i], s_luminance[i]);
        }
    }
    for (uint i = lid; i < MAX_TERMINALS; i += GROUP_WIDTH) {
        if (s_terminal_pixels[i] != 0u) {
            atomicAdd(counters[layer].terminal_pixels[i], s_terminal_pixels[i]);
        }
    }
    if (lid == 0u) {
        atomicAdd(counters[layer].normal_left, s_classes[0]);
        atomicAdd(counters[layer].normal_right, s_classes[1]);
        atomicAdd(counters[layer].normal_up, s_classes[2]);
    }
#endif
}
