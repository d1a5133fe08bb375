//! glTF import on any bytes (`.glb` or `.gltf` JSON): a model or an error, never a panic, an
//! abort or an allocation out of proportion to the input. Buffer URIs resolve in an empty
//! folder, so only data: URIs and the GLB chunk carry data. Run:
//! `cargo +nightly fuzz run gltf corpus/gltf -- -rss_limit_mb=2048`.
#![no_main]

use libfuzzer_sys::fuzz_target;
use std::path::Path;
use thumbgal::model::gltf::load_bytes;

fuzz_target!(|data: &[u8]| {
    let root = Path::new("/nonexistent-fuzz-root");
    if let Ok((model, _extras)) = load_bytes(data, &root.join("fuzz.glb"), root) {
        if model.validate().is_ok() {
            let _ = model.triangulate();
            let _ = model.bounding_sphere();
        }
    }
});
