//! The shaders' SPIR-V: compiled from glsl/ at build time (build.rs), one module for every
//! variant of [`super::shader_variants`], and embedded in the binary, so a run compiles
//! nothing and needs no shader files.

use std::sync::OnceLock;

use super::shader_variants::{all, Variant};
use super::GpuError;

mod compiled {
    include!(concat!(env!("OUT_DIR"), "/spirv.rs"));
}

/// Identifies this build's shaders (the package version and every module's SPIR-V): the
/// pipeline cache on disk is kept for one build's pipelines only.
pub const BUILD_ID: u64 = compiled::BUILD_ID;

/// The SPIR-V words of `variant`.
pub fn spirv(variant: &Variant) -> Result<Vec<u32>, GpuError> {
    static VARIANTS: OnceLock<Vec<Variant>> = OnceLock::new();
    let index = VARIANTS.get_or_init(all).iter().position(|v| v == variant).ok_or_else(|| {
        GpuError::Shader(format!("{variant}: not among the variants build.rs compiled (src/gpu/shader_variants.rs)"))
    })?;
    let bytes = compiled::SPIRV.get(index).copied().unwrap_or_default();
    // read_spv checks the length and the magic number and copies into words (the embedded
    // bytes have no alignment).
    ash::util::read_spv(&mut std::io::Cursor::new(bytes))
        .map_err(|e| GpuError::Shader(format!("{variant}: the embedded SPIR-V is broken: {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_variant_has_its_spirv() {
        let variants = all();
        assert_eq!(variants.len(), compiled::SPIRV.len());
        for variant in &variants {
            let words = spirv(variant).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(words.first(), Some(&0x0723_0203), "{variant}: SPIR-V magic");
        }
        let unknown = Variant::plain("no-such-shader.comp");
        assert!(spirv(&unknown).is_err_and(|e| e.to_string().contains("no-such-shader.comp")));
    }
}
