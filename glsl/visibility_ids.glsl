// How the reductions read the visibility ids: load_id(x, y, layer), 0 outside the image.
//
// Default: imageLoad from the layered R32_UINT target. With IDS_FROM_BUFFER: from a linear
// copy of the same layers in a storage buffer (row-major, layer after layer, each row padded to
// a multiple of four pixels as `id_row_pixels` in src/abi.rs, pc.id_row_texels four-pixel
// texels), which the engine fills with one vkCmdCopyImageToBuffer after the raster pass; the
// padding is never read here. On lavapipe an imageLoad goes
// through the generic texel-fetch path per lane, a buffer load is a plain (vectorised) load;
// on a discrete GPU the copy costs one pass over the layers at memory bandwidth.
// Needs `pc.resolution` (ReducePush) declared before the include.
#ifndef VISIBILITY_IDS_GLSL
#define VISIBILITY_IDS_GLSL

#ifdef IDS_FROM_BUFFER
layout(std430, set = 0, binding = BINDING_IDS) readonly buffer VisibilityIds { uint ids[]; };

uint load_id(int x, int y, int layer) {
    int r = int(pc.resolution);
    if (x < 0 || y < 0 || x >= r || y >= r) {
        return 0u;
    }
    return ids[(uint(layer) * pc.id_layer_texels + uint(y) * pc.id_row_texels) * 4u + uint(x)];
}
#else
layout(set = 0, binding = BINDING_VISIBILITY, r32ui) uniform readonly uimage2DArray visibility;

uint load_id(int x, int y, int layer) {
    int r = int(pc.resolution);
    if (x < 0 || y < 0 || x >= r || y >= r) {
        return 0u;
    }
    return imageLoad(visibility, ivec3(x, y, layer)).r;
}
#endif

#endif
