#version 460
#include "thumbgal.glsl"

layout(location = 0) flat in uint in_visibility;
layout(location = 0) out uint out_visibility;

void main() {
    out_visibility = in_visibility;
}
