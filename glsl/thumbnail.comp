#version 460
// Shaded, anti-aliased, outlined thumbnails from a supersampled visibility buffer:
// each output pixel averages supersample² visibility samples, shaded with the analysis lights
// and the face colours on white; a sample is outline when a 4-neighbour shows background or a
// face that is not coplanar with its own (silhouettes and creases, not seams inside a plane).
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

uint load_id(ivec2 p, int layer, int side) {
    if (p.x < 0 || p.y < 0 || p.x >= side || p.y >= side) {
        return 0u;
    }
    return imageLoad(visibility, ivec3(p, layer)).r;
}

bool coplanar(uint a, uint b) {
    if (a == b) {
        return true;
    }
    float tolerance = 1e-3 * max(1.0, max(abs(planes[a]), abs(planes[b])));
    return dot(faces[a].normal, faces[b].normal) > 0.9995 && abs(planes[a] - planes[b]) <= tolerance;
}

bool is_outline(uint id, uint other) {
    if (id == other) {
        return false;
    }
    if (id == 0u || other == 0u) {
        return true;
    }
    return !coplanar(id - 1u, other - 1u);
}

void main() {
    uvec3 gid = gl_GlobalInvocationID;
    if (gid.x >= pc.size || gid.y >= pc.size || gid.z >= pc.job_count) {
        return;
    }
    int layer = int(gid.z);
    Job job = jobs[layer];
    int ss = int(pc.supersample);
    int side = int(pc.size) * ss;
    vec3 sum = vec3(0.0);
    for (int sy = 0; sy < ss; ++sy) {
        for (int sx = 0; sx < ss; ++sx) {
            ivec2 p = ivec2(int(gid.x) * ss + sx, int(gid.y) * ss + sy);
            uint id = load_id(p, layer, side);
            bool outline = is_outline(id, load_id(p + ivec2(1, 0), layer, side))
                        || is_outline(id, load_id(p - ivec2(1, 0), layer, side))
                        || is_outline(id, load_id(p + ivec2(0, 1), layer, side))
                        || is_outline(id, load_id(p - ivec2(0, 1), layer, side));
            vec3 c = BACKGROUND;
            if (outline) {
                c = OUTLINE;
            } else if (id != 0u) {
                Face face = faces[id - 1u];
                vec3 n = view_normal(job, face.normal);
                if (dot(n, pixel_ray(uint(p.x), uint(p.y), uint(side), job.focal_px)) > 0.0) {
                    n = -n;
                }
                c = clamp(face.color * shade(n), 0.0, 1.0);
            }
            sum += c;
        }
    }
    vec3 rgb = sum / float(ss * ss);
    uvec3 q = uvec3(round(clamp(rgb, 0.0, 1.0) * 255.0));
    pixels[(gid.z * pc.size + gid.y) * pc.size + gid.x] = q.r | (q.g << 8) | (q.b << 16) | (255u << 24);
}
