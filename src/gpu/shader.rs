//! GLSL from `glsl/`, compiled to SPIR-V at run time with shaderc. The sources are embedded in
//! the binary so it runs from any directory; `#include` resolves against the same table, and
//! diagnostics name the file and line.
//!
//! Compiling is a quarter of a small command's start-up, so the SPIR-V of each shipped shader
//! is kept between runs in `$XDG_CACHE_HOME/thumbgal/spirv` (else `~/.cache/...`), one file per
//! shader and set of defines, named by a hash of everything that shapes its code: this build's
//! version, this file (the compile options), every source under `glsl/`, the ABI defines and
//! the shader's own. A file is used
//! only if its header names that same key and its words hash to the checksum it carries, so a
//! corrupt, truncated or foreign file is compiled again and replaced; the cache is best effort
//! and never an error.

use std::hash::{Hash, Hasher};
use std::path::{Path, PathBuf};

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

/// This file, part of every cache key: a change to the compile options is a change here.
const COMPILER_SOURCE: &str = include_str!("shader.rs");

/// First words of a cache file: "TGSPIRV1" as two little-endian words.
const CACHE_MAGIC: [u32; 2] = [0x5053_4754, 0x3156_5249];
/// Largest cache file read (the largest shader's SPIR-V is tens of kilobytes).
const MAX_CACHE_FILE_BYTES: u64 = 4 << 20;

/// The folder shader caches live in: `$XDG_CACHE_HOME/thumbgal/spirv` for an absolute
/// `XDG_CACHE_HOME`, else `$HOME/.cache/thumbgal/spirv`.
fn default_cache_dir() -> Option<PathBuf> {
    let base = std::env::var_os("XDG_CACHE_HOME")
        .map(PathBuf::from)
        .filter(|p| p.is_absolute())
        .or_else(|| std::env::var_os("HOME").map(|home| PathBuf::from(home).join(".cache")))?;
    Some(base.join("thumbgal").join("spirv"))
}

fn hash_of(write: impl FnOnce(&mut std::collections::hash_map::DefaultHasher)) -> u64 {
    let mut h = std::collections::hash_map::DefaultHasher::new();
    write(&mut h);
    h.finish()
}

/// The words of a cache file holding `key`, if it is whole and carries that key.
fn read_cached(path: &Path, key: u64) -> Option<Vec<u32>> {
    let bytes = crate::files::read_regular(path, MAX_CACHE_FILE_BYTES).ok()?;
    if bytes.len() % 4 != 0 {
        return None;
    }
    let words: Vec<u32> = bytes.chunks_exact(4).map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
    let (header, spirv) = words.split_at_checked(6)?;
    let stored = |i: usize| u64::from(header[i]) | (u64::from(header[i + 1]) << 32);
    let whole = header[..2] == CACHE_MAGIC && stored(2) == key && stored(4) == hash_of(|h| spirv.hash(h));
    (whole && spirv.first() == Some(&SPIRV_MAGIC)).then(|| spirv.to_vec())
}

/// The SPIR-V magic number, the first word of every module.
const SPIRV_MAGIC: u32 = 0x0723_0203;

/// Writes `spirv` under `key` into `path`, through a temporary file renamed into place so a
/// reader never sees half a file. Failures are ignored: the shader is compiled next time.
fn write_cached(path: &Path, key: u64, spirv: &[u32]) {
    let Some(dir) = path.parent() else { return };
    if std::fs::create_dir_all(dir).is_err() {
        return;
    }
    let sum = hash_of(|h| spirv.hash(h));
    let header = [CACHE_MAGIC[0], CACHE_MAGIC[1], key as u32, (key >> 32) as u32, sum as u32, (sum >> 32) as u32];
    let bytes: Vec<u8> = header.iter().chain(spirv).flat_map(|w| w.to_le_bytes()).collect();
    let temporary = path.with_extension(format!("{}.tmp", std::process::id()));
    if std::fs::write(&temporary, bytes).is_err() || std::fs::rename(&temporary, path).is_err() {
        let _ = std::fs::remove_file(&temporary);
    }
}

pub struct ShaderCompiler {
    compiler: shaderc::Compiler,
    /// Where compiled shipped shaders are kept between runs; `None`: not kept.
    cache_dir: Option<PathBuf>,
}

impl ShaderCompiler {
    /// A compiler that keeps the SPIR-V of the shipped shaders in the user's cache folder.
    pub fn new() -> Result<Self, GpuError> {
        Self::with_cache(default_cache_dir())
    }

    /// A compiler that keeps the SPIR-V of the shipped shaders in `cache_dir` (`None`: nowhere).
    pub fn with_cache(cache_dir: Option<PathBuf>) -> Result<Self, GpuError> {
        let compiler =
            shaderc::Compiler::new().map_err(|e| GpuError::Shader(format!("shaderc failed to initialise: {e}")))?;
        Ok(ShaderCompiler { compiler, cache_dir })
    }

    /// Compiles the shipped shader `name` (its stage from the extension) with `defines`, or
    /// reads what an earlier run compiled for the same sources and defines.
    pub fn compile(&self, name: &str, defines: &[(&str, &str)]) -> Result<Vec<u32>, GpuError> {
        let text = source(name).ok_or_else(|| GpuError::Shader(format!("{name}: no such shader in glsl/")))?;
        let Some(dir) = &self.cache_dir else { return self.compile_source(name, text, defines) };
        let key = hash_of(|h| {
            (env!("CARGO_PKG_VERSION"), COMPILER_SOURCE, name, defines, SOURCES, crate::abi::glsl_defines()).hash(h);
        });
        let path = dir.join(format!("{}-{key:016x}.spv", name.replace('.', "-")));
        if let Some(spirv) = read_cached(&path, key) {
            return Ok(spirv);
        }
        let spirv = self.compile_source(name, text, defines)?;
        write_cached(&path, key, &spirv);
        Ok(spirv)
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn compiled_shaders_are_kept_and_a_bad_cache_file_is_compiled_again() {
        let dir = tempfile::tempdir().expect("tempdir");
        let uncached =
            ShaderCompiler::with_cache(None).expect("shaderc").compile("finalize.comp", &[]).expect("compiles");
        let compiler = ShaderCompiler::with_cache(Some(dir.path().to_owned())).expect("shaderc");
        assert_eq!(compiler.compile("finalize.comp", &[]).expect("compiles"), uncached);
        let files: Vec<PathBuf> =
            std::fs::read_dir(dir.path()).expect("cache").map(|e| e.expect("entry").path()).collect();
        assert_eq!(files.len(), 1, "{files:?}");
        // Read back as it was written.
        let key_file = &files[0];
        assert_eq!(compiler.compile("finalize.comp", &[]).expect("cached"), uncached);
        // Other defines are another file.
        compiler.compile("finalize.comp", &[("SOMETHING", "1")]).expect("compiles");
        assert_eq!(std::fs::read_dir(dir.path()).expect("cache").count(), 2);
        // A flipped byte, a truncated file and a foreign one are compiled again and replaced.
        let good = std::fs::read(key_file).expect("read");
        let mut flipped = good.clone();
        let last = flipped.len() - 1;
        flipped[last] ^= 0x40;
        for bad in [flipped, good[..good.len() - 6].to_vec(), b"not spir-v at all".to_vec(), Vec::new()] {
            std::fs::write(key_file, &bad).expect("corrupt");
            assert_eq!(compiler.compile("finalize.comp", &[]).expect("compiled again"), uncached);
            assert_eq!(std::fs::read(key_file).expect("rewritten"), good);
        }
    }
}
