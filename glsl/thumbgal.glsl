// Shared by every thumbgal shader: binding numbers, struct layouts and constants.
// The Rust side mirrors each struct with a #[repr(C)] type in src/abi.rs and asserts its size and
// field offsets; change both together.
#ifndef THUMBGAL_GLSL
#define THUMBGAL_GLSL

#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require

// The ABI constants (MAX_TERMINALS, LUMINANCE_BINS, WEIGHT_FRACTION_BITS, AREA_FRACTION_BITS,
// BINDING_*, VARIANT_*, GROUP_WIDTH, STRIP_ROWS, THUMBNAIL_GROUP) come from src/abi.rs as
// #defines on every compile, so host and shaders cannot disagree. Solid-angle pixel weights are
// fixed point with WEIGHT_FRACTION_BITS fractional bits (weight · f² ≤ 1, so 4096 pixels of one
// workgroup still fit a u32 in shared memory); face areas are fixed point in
// 2^-AREA_FRACTION_BITS m².
#ifndef BINDING_JOBS
#error "compile thumbgal shaders through ShaderCompiler, which defines the ABI constants of src/abi.rs"
#endif

// One job = one layer: a mesh seen by a camera.
struct Job {
    mat4 view_proj;       // world → clip (Vulkan clip space, y down)
    vec4 view_rows[3];    // world → view: rotation rows in xyz, translation in w
    uint face_offset;     // first entry of this job's mesh in the face table
    uint face_count;
    uint visible_base;    // first word of this job's visible-face bits
    uint terminal_count;  // terminal types of the mesh (≤ MAX_TERMINALS)
    float focal_px;       // focal length in pixels of this job's projection
    // Every pixel outside [x0, x1) × [y0, y1) is background: x0 | y0 << 16, x1 | y1 << 16
    // (prepare::pixel_box: the mesh's bounding box projected, widened by a pixel).
    uint pixel_box[2];
    // Not this job's own: the layer lane i of the layer strategies walks, read from the i-th
    // job (the layers in order of box area, so neighbouring lanes walk boxes of like size).
    uint walk_layer;
};

// One planar face of a mesh, as the reductions need it.
struct Face {
    vec3 normal;          // outward unit normal, world space
    uint terminal;        // terminal type id within its model
    vec3 color;           // sRGB base colour in [0, 1]
    uint area_fixed;      // area in 1/1024 m², rounded
};

// Pixels and solid-angle weight of one face in one job (the face-tally strategies); slot
// job.visible_base · 32 + local face. Built with PACKED_TALLIES (resolutions up to
// PACKED_TALLY_MAX_RESOLUTION), one 64-bit word holds both: the weight below bit
// PACKED_TALLY_PIXEL_SHIFT, the pixels above it. That tally is 8 bytes, so a 16-byte texel
// holds two and zeroing the tallies writes half as much (abi::face_tally_bytes).
#ifdef PACKED_TALLIES
struct FaceTally {
    uint64_t weight;
};
#else
struct FaceTally {
    uint64_t weight;
    uint pixels;
    uint reserved;        // keeps the std430 stride at 16 bytes
};
#endif

// Integer counters of one layer, written by reduce_pixels/reduce_faces, read by finalize.
// The AABB is stored so that a zero-filled buffer means "empty": max + 1 and R − min.
struct LayerCounters {
    uint object_pixels;
    uint silhouette_edges;
    uint r_minus_min_x;
    uint r_minus_min_y;
    uint max_x_plus1;
    uint max_y_plus1;
    uint normal_left;
    uint normal_right;
    uint normal_up;
    uint visible_faces;
    uint64_t visible_area_fixed;
    uint luminance_hist[LUMINANCE_BINS];
    uint terminal_pixels[MAX_TERMINALS];
    uint64_t terminal_weight[MAX_TERMINALS];
};

struct ReducePush {
    uint resolution;
    uint job_count;
    uint variant;         // VARIANT_BESTVIEW or VARIANT_CLUSTER: which form of a5/a6 finalize writes
    // Where the buffer strategies find pixel (x, y) of a layer in the linear ids, in 16-byte
    // texels of four ids: rows id_row_texels apart, layers id_layer_texels apart.
    uint id_row_texels;
    uint id_layer_texels;
    uint reserved[3];
};

struct ThumbnailPush {
    uint size;            // output side in pixels
    uint samples;         // visibility samples per output pixel along each axis
    uint job_count;
    uint side;            // side of the visibility layers, at least `size`
};

// Lights fixed in view space: key, fill, back, then ambient.
const vec3 LIGHT_DIR[3] = vec3[3](
    normalize(vec3(-0.5, 0.6, 0.6)),
    normalize(vec3(0.8, 0.2, 0.6)),
    normalize(vec3(0.0, 0.5, -1.0)));
const float LIGHT_INTENSITY[3] = float[3](0.8, 0.35, 0.5);
const float AMBIENT = 0.1;

vec3 view_normal(vec4 view_rows[3], vec3 n) {
    return vec3(dot(view_rows[0].xyz, n), dot(view_rows[1].xyz, n), dot(view_rows[2].xyz, n));
}

vec3 view_normal(Job job, vec3 n) {
    return view_normal(job.view_rows, n);
}

// View-space direction through the centre of pixel (x, y); the camera looks down −z, image y down.
vec3 pixel_ray(uint x, uint y, uint resolution, float focal_px) {
    float h = 0.5 * float(resolution);
    return vec3((float(x) + 0.5 - h) / focal_px, -(float(y) + 0.5 - h) / focal_px, -1.0);
}

float shade(vec3 n) {
    float s = AMBIENT;
    for (int i = 0; i < 3; ++i) {
        s += LIGHT_INTENSITY[i] * max(dot(n, LIGHT_DIR[i]), 0.0);
    }
    return s;
}

float luma(vec3 c) {
    return 0.2126 * c.r + 0.7152 * c.g + 0.0722 * c.b;
}

// The luminance histogram bin of a surface of sRGB colour `color` whose view-space normal,
// facing the eye, is `n` (the bin attributes::reference_counters gives its pixels).
uint luminance_bin(vec3 color, vec3 n) {
    return uint(round(clamp(luma(color) * shade(n), 0.0, 1.0) * 255.0));
}

// The normal class of a view-space normal facing the eye: 0 left, 1 right, 2 up.
uint normal_class(vec3 n) {
    return n.y >= abs(n.x) ? 2u : (n.x < 0.0 ? 0u : 1u);
}

#endif
