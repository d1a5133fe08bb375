//! The `thumbgal` binary end to end: JSON outputs and bad input (exit code 2, a clear message,
//! never a panic). GPU commands run on lavapipe with the validation layer on.

use std::path::Path;
use std::process::Output;

use glam::Vec3;
use thumbgal::model::{gltf::write_glb, Model, DEFAULT_COLOR};

mod common;
use common::{stderr, thumbgal};

/// Exit code 2, no panic, no validation message, and a message containing `needle`.
fn assert_bad_input(o: &Output, needle: &str) {
    let err = stderr(o);
    assert_eq!(o.status.code(), Some(2), "expected exit code 2, stderr:\n{err}");
    assert!(!err.contains("panicked"), "panic:\n{err}");
    assert!(err.contains(needle), "message should mention {needle:?}:\n{err}");
}

/// A one-buffer .gltf with the given f32 positions and primitive mode, as a data URI.
fn write_gltf(path: &Path, positions: &[[f32; 3]], mode: u32) {
    let bytes: Vec<u8> = positions.iter().flatten().flat_map(|f| f.to_le_bytes()).collect();
    const ALPHABET: &[u8] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut b64 = String::new();
    for chunk in bytes.chunks(3) {
        let n = chunk.iter().enumerate().fold(0u32, |n, (i, &b)| n | (b as u32) << (16 - 8 * i));
        for i in 0..4 {
            b64.push(if i <= chunk.len() { ALPHABET[(n >> (18 - 6 * i) & 63) as usize] as char } else { '=' });
        }
    }
    let json = format!(
        r#"{{"asset":{{"version":"2.0"}},"scene":0,"scenes":[{{"nodes":[0]}}],"nodes":[{{"mesh":0}}],
        "meshes":[{{"primitives":[{{"attributes":{{"POSITION":0}},"mode":{mode}}}]}}],
        "accessors":[{{"bufferView":0,"componentType":5126,"count":{},"type":"VEC3"}}],
        "bufferViews":[{{"buffer":0,"byteLength":{}}}],
        "buffers":[{{"byteLength":{},"uri":"data:application/octet-stream;base64,{b64}"}}]}}"#,
        positions.len(),
        bytes.len(),
        bytes.len()
    );
    std::fs::write(path, json).expect("write gltf");
}

fn tower_glb(dir: &Path) -> std::path::PathBuf {
    let model = Model::new()
        .with_box(Vec3::new(0.0, 0.0, 0.0), Vec3::new(10.0, 30.0, 10.0), "wall", DEFAULT_COLOR)
        .with_box(Vec3::new(2.0, 30.0, 2.0), Vec3::new(8.0, 34.0, 8.0), "roof", [0.6, 0.2, 0.2]);
    let path = dir.join("tower.glb");
    write_glb(&model, &serde_json::Value::Null, &path).expect("write glb");
    path
}

#[test]
fn attrs_prints_both_variants_as_json() {
    let dir = tempfile::tempdir().expect("tempdir");
    let glb = tower_glb(dir.path());
    let o = thumbgal(&["attrs", glb.to_str().expect("utf-8"), "--view", "30,20", "--res", "128", "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(!stderr(&o).contains("vulkan:"), "validation messages:\n{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("json");
    assert_eq!(v["view"]["azimuth"], 30.0);
    assert_eq!(v["view"]["elevation"], 20.0);
    for key in ["bestview", "cluster"] {
        let a = v[key].as_array().expect(key);
        assert_eq!(a.len(), 8);
        assert!(a.iter().all(|x| x.as_f64().is_some_and(|x| (0.0..=1.0).contains(&x))), "{key}: {a:?}");
    }
    // The variants differ only in a5 and a6.
    for i in [0, 1, 2, 3, 6, 7] {
        assert_eq!(v["bestview"][i], v["cluster"][i]);
    }
}

#[test]
fn bestview_reports_the_argmax() {
    let dir = tempfile::tempdir().expect("tempdir");
    let glb = tower_glb(dir.path());
    let o = thumbgal(&["bestview", glb.to_str().expect("utf-8"), "--views", "8x2", "--res", "96", "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("json");
    let views = v["views"].as_array().expect("views");
    assert_eq!(views.len(), 16);
    let best = v["best"]["index"].as_u64().expect("index") as usize;
    let scores: Vec<f64> = views.iter().map(|x| x["score"].as_f64().expect("score")).collect();
    assert!(scores.iter().all(|&s| s <= scores[best]));
    assert!(scores[..best].iter().all(|&s| s < scores[best]), "ties go to the lowest index");
}

#[test]
fn missing_file_is_bad_input() {
    assert_bad_input(&thumbgal(&["attrs", "/nonexistent/model.glb"]), "/nonexistent/model.glb");
    assert_bad_input(&thumbgal(&["bestview", "/nonexistent/model.gltf"]), "/nonexistent/model.gltf");
}

#[test]
fn corrupt_gltf_is_bad_input() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("corrupt.glb");
    std::fs::write(&path, b"glTF\x02\x00\x00\x00garbage that is not a glb file").expect("write");
    assert_bad_input(&thumbgal(&["attrs", path.to_str().expect("utf-8")]), "corrupt.glb");
    let path = dir.path().join("corrupt.gltf");
    std::fs::write(&path, b"{\"asset\": ").expect("write");
    assert_bad_input(&thumbgal(&["bestview", path.to_str().expect("utf-8")]), "corrupt.gltf");
}

#[test]
fn gltf_without_triangles_is_bad_input() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("points.gltf");
    write_gltf(&path, &[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], 0);
    assert_bad_input(&thumbgal(&["attrs", path.to_str().expect("utf-8")]), "points.gltf");
}

#[test]
fn nan_vertices_are_bad_input() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("nan.gltf");
    write_gltf(&path, &[[0.0, 0.0, 0.0], [1.0, f32::NAN, 0.0], [0.0, 1.0, 0.0]], 4);
    assert_bad_input(&thumbgal(&["attrs", path.to_str().expect("utf-8")]), "nan.gltf");
}

#[test]
fn bad_flags_are_bad_input() {
    let dir = tempfile::tempdir().expect("tempdir");
    let glb = tower_glb(dir.path());
    let glb = glb.to_str().expect("utf-8");
    assert_bad_input(&thumbgal(&["attrs", glb, "--view", "north"]), "--view");
    assert_bad_input(&thumbgal(&["attrs", glb, "--view", "10,120"]), "elevation");
    assert_bad_input(&thumbgal(&["bestview", glb, "--views", "0x4"]), "--views");
    assert_bad_input(&thumbgal(&["bestview", glb, "--device", "no-such-gpu-anywhere"]), "no-such-gpu-anywhere");
    assert_bad_input(&thumbgal(&["attrs", glb, "--res", "0"]), "--res");
    assert_bad_input(&thumbgal(&["attrs", "model.obj"]), "model.obj");
}

#[test]
fn derive_prints_notes_and_warnings() {
    let o = thumbgal(&["derive", "tests/cga/own/tower.cga"]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(0), "{err}");
    assert!(err.contains("tests/cga/own/tower.cga:33:22: note: `setupProjection` only changes appearance"), "{err}");
    assert!(err.contains("tests/cga/own/tower.cga: warning: cannot open asset \"assets/antenna.obj\""), "{err}");
}
