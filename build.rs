//! With the `gpu` feature: compiles the shaders under glsl/ with shaderc (glslang and the
//! SPIR-V optimiser) into SPIR-V, once for every variant of src/gpu/shader_variants.rs, into
//! `OUT_DIR/spirv/`, and writes `OUT_DIR/spirv.rs`, which embeds them (src/gpu/shader.rs). A
//! shader that does not compile fails the build with glslang's diagnostics, which name the
//! file and line. Without the feature nothing is compiled and shaderc is not built.

#[cfg(feature = "gpu")]
#[path = "src/analysis/abi/constants.rs"]
// Only `glsl_defines` is used here; the constants it reads are the host's too.
#[allow(dead_code)]
mod abi;
#[cfg(feature = "gpu")]
#[path = "src/gpu/shader_variants.rs"]
mod shader_variants;

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    #[cfg(feature = "gpu")]
    shaders::build();
}

#[cfg(feature = "gpu")]
mod shaders {
    use std::fmt::Write as _;
    use std::hash::{Hash, Hasher};
    use std::path::{Path, PathBuf};

    use super::shader_variants::{all, Variant};

    /// Prints `message` (cargo shows a failed build script's stderr) and fails the build.
    fn fail(message: &str) -> ! {
        eprintln!("{message}");
        std::process::exit(1)
    }

    fn env_path(name: &str) -> PathBuf {
        std::env::var_os(name).map(PathBuf::from).unwrap_or_else(|| fail(&format!("cargo did not set {name}")))
    }

    pub fn build() {
        for input in ["glsl", "src/analysis/abi/constants.rs", "src/gpu/shader_variants.rs"] {
            println!("cargo:rerun-if-changed={input}");
        }
        let glsl = env_path("CARGO_MANIFEST_DIR").join("glsl");
        let out = env_path("OUT_DIR");
        let spirv_dir = out.join("spirv");
        if let Err(e) = std::fs::create_dir_all(&spirv_dir) {
            fail(&format!("{}: {e}", spirv_dir.display()));
        }
        let compiler = shaderc::Compiler::new().unwrap_or_else(|e| fail(&format!("shaderc failed to initialise: {e}")));
        let variants = all();
        let mut table = String::new();
        // What this build's shaders are: the pipeline cache on disk starts afresh when they change.
        let mut build_id = std::collections::hash_map::DefaultHasher::new();
        env!("CARGO_PKG_VERSION").hash(&mut build_id);
        for (i, variant) in variants.iter().enumerate() {
            let spirv = compile(&compiler, &glsl, variant).unwrap_or_else(|log| fail(&log));
            spirv.hash(&mut build_id);
            let path = spirv_dir.join(format!("{i}.spv"));
            if let Err(e) = std::fs::write(&path, &spirv) {
                fail(&format!("{}: {e}", path.display()));
            }
            let _ = writeln!(table, "    // {variant}\n    include_bytes!({:?}),", path.display().to_string());
        }
        let code = format!(
            "/// The SPIR-V of every entry of `shader_variants::all()`, in its order.\n\
             pub static SPIRV: [&[u8]; {}] = [\n{table}];\n\
             /// A hash of the package version and every SPIR-V module above.\n\
             pub const BUILD_ID: u64 = {:#018x};\n",
            variants.len(),
            build_id.finish()
        );
        check_diagnostics(&compiler, &glsl);
        let path = out.join("spirv.rs");
        if let Err(e) = std::fs::write(&path, code) {
            fail(&format!("{}: {e}", path.display()));
        }
    }

    /// Compiles `variant` from its file under `glsl`.
    fn compile(compiler: &shaderc::Compiler, glsl: &Path, variant: &Variant) -> Result<Vec<u8>, String> {
        let name = format!("glsl/{}", variant.file);
        let text = std::fs::read_to_string(glsl.join(variant.file)).map_err(|e| format!("{name}: {e}"))?;
        compile_source(compiler, glsl, &name, &text, &variant.defines)
            .map_err(|log| format!("compiling {variant} failed:\n{log}"))
    }

    /// Compiles `text` as the file `name` (its stage from the extension), with the ABI defines
    /// and `defines`; `#include` reads the files under `glsl`. Errors are glslang's log, whose
    /// lines start `FILE:LINE:`.
    fn compile_source(
        compiler: &shaderc::Compiler,
        glsl: &Path,
        name: &str,
        text: &str,
        defines: &[(&str, &str)],
    ) -> Result<Vec<u8>, String> {
        let kind = match name.rsplit('.').next() {
            Some("vert") => shaderc::ShaderKind::Vertex,
            Some("frag") => shaderc::ShaderKind::Fragment,
            Some("comp") => shaderc::ShaderKind::Compute,
            _ => return Err(format!("{name}: unknown shader stage")),
        };
        let mut options = shaderc::CompileOptions::new().map_err(|e| format!("shaderc options: {e}"))?;
        options.set_target_env(shaderc::TargetEnv::Vulkan, shaderc::EnvVersion::Vulkan1_3 as u32);
        options.set_optimization_level(shaderc::OptimizationLevel::Performance);
        options.set_generate_debug_info();
        for (k, v) in super::abi::glsl_defines() {
            options.add_macro_definition(k, Some(&v));
        }
        for (k, v) in defines {
            options.add_macro_definition(k, Some(v));
        }
        options.set_include_callback(|requested, _kind, _from, _depth| {
            // Includes name files of glsl/ itself, nothing above or below it.
            if requested.contains(['/', '\\']) {
                return Err(format!("#include \"{requested}\": only files in glsl/ itself can be included"));
            }
            std::fs::read_to_string(glsl.join(requested))
                .map(|content| shaderc::ResolvedInclude { resolved_name: format!("glsl/{requested}"), content })
                .map_err(|e| format!("glsl/{requested}: {e}"))
        });
        match compiler.compile_into_spirv(text, kind, name, "main", Some(&options)) {
            Ok(artifact) => Ok(artifact.as_binary_u8().to_vec()),
            Err(shaderc::Error::CompilationError(_, log)) => Err(log),
            Err(other) => Err(other.to_string()),
        }
    }

    /// glslang's diagnostics are all a shader author sees of an error, so they must keep naming
    /// the file and line. A build script has no test harness: this compiles a broken shader of
    /// its own on every build (after the shipped ones, whose errors come first), and a change
    /// to the compile options that lost either fails the build here.
    fn check_diagnostics(compiler: &shaderc::Compiler, glsl: &Path) {
        let broken = "#version 460\nlayout(local_size_x = 1) in;\nvoid main() { undefined_call(); }\n";
        match compile_source(compiler, glsl, "glsl/broken.comp", broken, &[]) {
            Err(log) if log.contains("glsl/broken.comp:3:") && log.contains("undefined_call") => {}
            other => fail(&format!("shader diagnostics no longer name the file and line: {other:?}")),
        }
    }
}
