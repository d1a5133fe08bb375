//! GLSL from `glsl/`, compiled to SPIR-V at run time with shaderc. The sources are embedded in
//! the binary so it runs from any directory; `#include` resolves against the same table, and
//! diagnostics name the file and line.

use super::GpuError;

/// Every shader source under `glsl/`, by file name.
const SOURCES: &[(&str, &str)] = &[
    ("thumbgal.glsl", include_str!("../../glsl/thumbgal.glsl")),
    ("visibility_ids.glsl", include_str!("../../glsl/visibility_ids.glsl")),
    ("layer_bands.glsl", include_str!("../../glsl/layer_bands.glsl")),
    ("visibility.vert", include_str!("../../glsl/visibility.vert")),
    ("visibility.frag", include_str!("../../glsl/visibility.frag")),
    ("reduce_pixels.comp", include_str!("../../glsl/reduce_pixels.comp")),
    ("reduce_face_runs.comp", include_str!("../../glsl/reduce_face_runs.comp")),
    ("reduce_layer_lanes.comp", include_str!("../../glsl/reduce_layer_lanes.comp")),
    ("reduce_layer_texels.comp", include_str!("../../glsl/reduce_layer_texels.comp")),
    ("reduce_faces.comp", include_str!("../../glsl/reduce_faces.comp")),
    ("finalize.comp", include_str!("../../glsl/finalize.comp")),
    ("thumbnail.comp", include_str!("../../glsl/thumbnail.comp")),
    ("descriptors.glsl", include_str!("../../glsl/descriptors.glsl")),
    ("descriptors.comp", include_str!("../../glsl/descriptors.comp")),
    ("descriptors_finalize.comp", include_str!("../../glsl/descriptors_finalize.comp")),
];

fn source(name: &str) -> Option<&'static str> {
    SOURCES.iter().find(|(n, _)| *n == name).map(|(_, s)| *s)
}

pub struct ShaderCompiler {
    compiler: shaderc::Compiler,
}

impl ShaderCompiler {
    pub fn new() -> Result<Self, GpuError> {
        let compiler =
            shaderc::Compiler::new().map_err(|e| GpuError::Shader(format!("shaderc failed to initialise: {e}")))?;
        Ok(ShaderCompiler { compiler })
    }

    /// Compiles the shipped shader `name` (its stage from the extension) with `defines`.
    pub fn compile(&self, name: &str, defines: &[(&str, &str)]) -> Result<Vec<u32>, GpuError> {
        let text = source(name).ok_or_else(|| GpuError::Shader(format!("{name}: no such shader in glsl/")))?;
        self.compile_source(name, text, defines)
    }

    /// Compiles `text` as if it were the file `name` (tests use this for broken sources).
    pub fn compile_source(&self, name: &str, text: &str, defines: &[(&str, &str)]) -> Result<Vec<u32>, GpuError> {
        let kind = match name.rsplit('.').next() {
            Some("vert") => shaderc::ShaderKind::Vertex,
            Some("frag") => shaderc::ShaderKind::Fragment,
            Some("comp") => shaderc::ShaderKind::Compute,
            _ => return Err(GpuError::Shader(format!("{name}: unknown shader stage"))),
        };
        let mut options =
            shaderc::CompileOptions::new().map_err(|e| GpuError::Shader(format!("shaderc options: {e}")))?;
        options.set_target_env(shaderc::TargetEnv::Vulkan, shaderc::EnvVersion::Vulkan1_3 as u32);
        options.set_optimization_level(shaderc::OptimizationLevel::Performance);
        options.set_generate_debug_info();
        for (k, v) in crate::abi::glsl_defines() {
            options.add_macro_definition(k, Some(&v));
        }
        for (k, v) in defines {
            options.add_macro_definition(k, Some(v));
        }
        options.set_include_callback(|requested, _kind, _from, _depth| {
            source(requested)
                .map(|content| shaderc::ResolvedInclude {
                    resolved_name: requested.to_owned(),
                    content: content.to_owned(),
                })
                .ok_or_else(|| format!("no such include in glsl/: {requested}"))
        });
        let artifact =
            self.compiler.compile_into_spirv(text, kind, name, "main", Some(&options)).map_err(|e| match e {
                shaderc::Error::CompilationError(_, log) => {
                    GpuError::Shader(format!("compiling glsl/{name} failed:\n{log}"))
                }
                other => GpuError::Shader(format!("compiling glsl/{name}: {other}")),
            })?;
        Ok(artifact.as_binary().to_vec())
    }
}
