#version 460
#extension GL_ARB_shader_viewport_layer_array : require
#include "thumbgal.glsl"

layout(location = 0) in vec3 in_position;
layout(location = 1) in uint in_face;

layout(std430, set = 0, binding = BINDING_JOBS) readonly buffer Jobs { Job jobs[]; };

layout(location = 0) flat out uint out_visibility;

// One instance per job: the instance index picks the camera and the target layer.
void main() {
    Job job = jobs[gl_InstanceIndex];
    gl_Position = job.view_proj * vec4(in_position, 1.0);
    gl_Layer = gl_InstanceIndex;
    out_visibility = job.face_offset + in_face + 1u;
}
