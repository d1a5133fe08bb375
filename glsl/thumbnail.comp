#version 460
// Shaded, anti-aliased, outlined thumbnails from a supersampled visibility buffer:
// each output pixel averages samples² visibility samples, shaded with the analysis lights
// and the face colours on white; a sample is outline when a 4-neighbour shows background or a
// face that is not coplanar with its own (silhouettes and creases, not seams inside a plane).
// The layers' side need not be a multiple of the output size (an analysis layer of 256² gives
// 96² images): the samples of a pixel sit evenly inside its footprint on the layer, each at the
// layer pixel under it (`sample_at`), so a whole multiple takes every layer pixel once.
#include "thumbgal.glsl"

layout(local_size_x = THUMBNAIL_GROUP, local_size_y = THUMBNAIL_GROUP) in;

layout(std430, set = 0, binding = BINDING_JOBS) readonly buffer Jobs { Job jobs[]; };
layout(std430, set = 0, binding = BINDING_FACES) readonly buffer Faces { Face faces[]; };
layout(set = 0, binding = BINDING_VISIBILITY, r32ui) uniform readonly uimage2DArray visibility;
layout(std430, set = 0, binding = BINDING_FACE_PLANES) readonly buffer FacePlanes { float planes[]; };
layout(std430, set = 0, binding = BINDING_THUMBNAILS) writeonly buffer Thumbnails { uint pixels[]; };
layout(push_constant) uniform Push { ThumbnailPush pc; };

const vec3 BACKGROUND = vec3(1.0);
const vec3 OUTLINE = vec3(0.12);

uint load_id(ivec2 p, int layer) {
    if (p.x < 0 || p.y < 0 || p.x >= int(pc.side) || p.y >= int(pc.side)) {
        return 0u;
    }
    return imageLoad(visibility, ivec3(p, layer)).r;
}

// Layer pixel of sample i (of n) of output pixel x, along one axis: the pixel under
// (x + (i + 0.5) / n) · side / size, in integers so the CPU reference finds the same one.
int sample_at(uint x, uint i) {
    uint n = pc.samples;
    return int((pc.side * (2u * n * x + 2u * i + 1u)) / (2u * n * pc.size));
}

// Whether a sample showing `id` (with that face's normal and plane) meets neighbour `other`
// at an outline: background on one side only, or two faces that are not coplanar.
bool outline_to(uint id, vec3 normal, float plane, uint other) {
    if (id == other) {
        return false;
    }
    if (id == 0u || other == 0u) {
        return true;
    }
    float other_plane = planes[other - 1u];
    float tolerance = 1e-3 * max(1.0, max(abs(plane), abs(other_plane)));
    return !(dot(normal, faces[other - 1u].normal) > 0.9995 && abs(plane - other_plane) <= tolerance);
}

// The colour of the sample at layer pixel p of `layer`. Its own face is read once for the
// outline tests and the shading, and none at all inside a face or the background.
vec3 sample_color(ivec2 p, int layer, vec4 view_rows[3], float focal_px) {
    uint id = load_id(p, layer);
    uint right = load_id(p + ivec2(1, 0), layer);
    uint left = load_id(p - ivec2(1, 0), layer);
    uint down = load_id(p + ivec2(0, 1), layer);
    uint up = load_id(p - ivec2(0, 1), layer);
    bool inside = right == id && left == id && down == id && up == id;
    if (inside && id == 0u) {
        return BACKGROUND;
    }
    vec3 normal = vec3(0.0);
    float plane = 0.0;
    if (id != 0u) {
        normal = faces[id - 1u].normal;
        plane = planes[id - 1u];
    }
    if (!inside && (outline_to(id, normal, plane, right) || outline_to(id, normal, plane, left)
            || outline_to(id, normal, plane, down) || outline_to(id, normal, plane, up))) {
        return OUTLINE;
    }
    if (id == 0u) {
        return BACKGROUND;
    }
    vec3 n = view_normal(view_rows, normal);
    if (dot(n, pixel_ray(uint(p.x), uint(p.y), pc.side, focal_px)) > 0.0) {
        n = -n;
    }
    return clamp(faces[id - 1u].color * shade(n), 0.0, 1.0);
}

void main() {
    uvec3 gid = gl_GlobalInvocationID;
    if (gid.x >= pc.size || gid.y >= pc.size || gid.z >= pc.job_count) {
        return;
    }
    int layer = int(gid.z);
    uint n = pc.samples;
    // Every layer pixel outside the job's pixel box is background, so a pixel whose samples
    // and their neighbours all lie outside it is white, and reads nothing: most of a thumbnail.
    uint box_first = jobs[layer].pixel_box[0], box_end = jobs[layer].pixel_box[1];
    ivec2 box0 = ivec2(box_first & 0xffffu, box_first >> 16u);
    ivec2 box1 = ivec2(box_end & 0xffffu, box_end >> 16u);
    ivec2 first = ivec2(sample_at(gid.x, 0u), sample_at(gid.y, 0u)) - 1;
    ivec2 last = ivec2(sample_at(gid.x, n - 1u), sample_at(gid.y, n - 1u)) + 1;
    vec3 rgb = BACKGROUND;
    if (all(greaterThanEqual(last, box0)) && all(lessThan(first, box1))) {
        // Only the fields the shading uses, not the whole 36-word Job.
        vec4 view_rows[3] = jobs[layer].view_rows;
        float focal_px = jobs[layer].focal_px;
        vec3 sum = vec3(0.0);
        for (uint sy = 0u; sy < n; ++sy) {
            for (uint sx = 0u; sx < n; ++sx) {
                sum += sample_color(ivec2(sample_at(gid.x, sx), sample_at(gid.y, sy)), layer, view_rows, focal_px);
            }
        }
        rgb = sum / float(n * n);
    }
    uvec3 q = uvec3(round(clamp(rgb, 0.0, 1.0) * 255.0));
    pixels[(gid.z * pc.size + gid.y) * pc.size + gid.x] = q.r | (q.g << 8) | (q.b << 16) | (255u << 24);
}
