#version 460
// Turns each layer's counters into its 8-float attribute vector (formulas in docs/attributes.md). Mirrors
// attributes::finalize in src/attributes.rs; change both together.
#extension GL_EXT_shader_atomic_int64 : require
#include "thumbgal.glsl"

layout(local_size_x = GROUP_WIDTH) in;

layout(std430, set = 0, binding = BINDING_JOBS) readonly buffer Jobs { Job jobs[]; };
layout(std430, set = 0, binding = BINDING_COUNTERS) readonly buffer Counters { LayerCounters counters[]; };
layout(std430, set = 0, binding = BINDING_VECTORS) writeonly buffer Vectors { float vectors[]; };
layout(push_constant) uniform Push { ReducePush pc; };

float log_base(float x, float base) {
    return log(x) / log(base);
}

void main() {
    uint layer = gl_GlobalInvocationID.x;
    if (layer >= pc.job_count) {
        return;
    }
    float a[ATTRIBUTE_COUNT];
    for (uint i = 0u; i < ATTRIBUTE_COUNT; ++i) {
        a[i] = 0.0;
    }
    uint n = counters[layer].object_pixels;
    if (n != 0u) {
        float r = float(pc.resolution);
        float l = r / sqrt(2.0);
        a[0] = 4.0 / 3.14159265358979 * float(n) / (r * r);

        float area = float(counters[layer].visible_area_fixed) / float(1u << AREA_FRACTION_BITS);
        a[1] = log_base(area + 1.0, 1.0e6);

        uint s = counters[layer].silhouette_edges;
        a[2] = s == 0u ? 0.0 : log_base(float(s) / l, 16.0);

        float mean = 0.0;
        for (uint b = 0u; b < LUMINANCE_BINS; ++b) {
            mean += float(counters[layer].luminance_hist[b]) * (float(b) / 255.0);
        }
        mean /= float(n);
        float variance = 0.0;
        for (uint b = 0u; b < LUMINANCE_BINS; ++b) {
            float d = float(b) / 255.0 - mean;
            variance += float(counters[layer].luminance_hist[b]) * d * d;
        }
        a[3] = 2.0 * sqrt(variance / float(n));

        uint lr = counters[layer].normal_left + counters[layer].normal_right;
        float a5 = lr == 0u ? 0.5 : float(counters[layer].normal_left) / float(lr);
        a[4] = pc.variant == VARIANT_BESTVIEW ? 1.0 - abs(1.0 - 1.5 * a5) : a5;

        float h = float(counters[layer].max_y_plus1 - (pc.resolution - counters[layer].r_minus_min_y));
        float w = float(counters[layer].max_x_plus1 - (pc.resolution - counters[layer].r_minus_min_x));
        float q = log_base(h / w, l);
        a[5] = pc.variant == VARIANT_BESTVIEW ? 1.0 - abs(q) : (q + 1.0) / 2.0;

        uint types = 0u;
        float total = 0.0;
        for (uint t = 0u; t < MAX_TERMINALS; ++t) {
            types += uint(counters[layer].terminal_pixels[t] != 0u);
            total += float(counters[layer].terminal_weight[t]);
        }
        a[6] = types == 0u ? 0.0 : log_base(float(types), 100.0);

        float entropy = 0.0;
        if (total > 0.0) {
            for (uint t = 0u; t < MAX_TERMINALS; ++t) {
                float p = float(counters[layer].terminal_weight[t]) / total;
                if (p > 0.0) {
                    entropy -= p * log_base(p, 100.0);
                }
            }
        }
        a[7] = entropy;
    }
    for (uint i = 0u; i < ATTRIBUTE_COUNT; ++i) {
        vectors[layer * ATTRIBUTE_COUNT + i] = clamp(a[i], 0.0, 1.0);
    }
}
