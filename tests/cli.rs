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

/// The pipeline cache file in `cache_home`'s thumbgal folder (exactly one: one device).
fn pipeline_cache_file(cache_home: &Path) -> std::path::PathBuf {
    let folder = cache_home.join("thumbgal");
    let files: Vec<_> = std::fs::read_dir(&folder)
        .expect("the cache folder")
        .map(|e| e.expect("entry").path())
        .filter(|p| p.file_name().and_then(|n| n.to_str()).is_some_and(|n| n.starts_with("pipelines-")))
        .collect();
    assert_eq!(files.len(), 1, "{files:?}");
    files[0].clone()
}

#[test]
fn a_corrupt_truncated_or_foreign_pipeline_cache_is_ignored_and_rewritten() {
    use std::hash::{Hash, Hasher};
    use std::os::unix::fs::MetadataExt;
    let dir = tempfile::tempdir().expect("tempdir");
    let glb = tower_glb(dir.path());
    let cache_home = dir.path().join("cache");
    let attrs = |cache_home: &Path| {
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_thumbgal"))
            .args(["attrs", glb.to_str().expect("utf-8"), "--view", "30,20", "--res", "64", "--json"])
            .env("THUMBGAL_VALIDATION", "1")
            .env("XDG_CACHE_HOME", cache_home)
            .output()
            .expect("run thumbgal");
        assert!(o.status.success(), "{}", stderr(&o));
        assert!(!stderr(&o).contains("vulkan:"), "validation messages:\n{}", stderr(&o));
        o.stdout
    };
    let expected = attrs(&cache_home);
    let file = pipeline_cache_file(&cache_home);
    let good = std::fs::read(&file).expect("the cache file");
    // thumbgal's 32-byte header, then the driver's, which starts with its own length (32).
    assert!(good.starts_with(b"TGPIPES1") && good.len() >= 64, "{} bytes", good.len());
    assert_eq!(good[32..36], 32u32.to_le_bytes());
    // A run that compiles nothing new leaves the file alone.
    let inode = std::fs::metadata(&file).expect("metadata").ino();
    assert_eq!(attrs(&cache_home), expected);
    assert_eq!(std::fs::metadata(&file).expect("metadata").ino(), inode, "rewritten without a change");

    let mut flipped = good.clone();
    *flipped.last_mut().expect("byte") ^= 0x40;
    let mut other_build = good.clone();
    other_build[8] ^= 1;
    // Another vendor's driver data with a checksum that matches it: refused by the driver
    // header's check, not by the checksum.
    let mut foreign = good.clone();
    foreign[40] ^= 0xff;
    let mut sum = std::collections::hash_map::DefaultHasher::new();
    foreign[32..].hash(&mut sum);
    foreign[24..32].copy_from_slice(&sum.finish().to_le_bytes());
    for bad in [flipped, good[..good.len() - 7].to_vec(), good[..20].to_vec(), other_build, foreign, b"GIF89a".to_vec()]
    {
        std::fs::write(&file, &bad).expect("spoil the cache file");
        assert_eq!(attrs(&cache_home), expected);
        assert_eq!(std::fs::read(&file).expect("rewritten"), good, "from {} bad bytes", bad.len());
    }
    // A cache folder that cannot be made is no error either.
    let not_a_folder = dir.path().join("plain-file");
    std::fs::write(&not_a_folder, "x").expect("file");
    assert_eq!(attrs(&not_a_folder), expected);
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
fn zernike_descriptors_beyond_the_memory_budget_are_bad_input() {
    let dir = tempfile::tempdir().expect("tempdir");
    let glb = tower_glb(dir.path());
    let o = thumbgal(&["attrs", glb.to_str().expect("utf-8"), "--res", "4096", "--descriptors", "zernike"]);
    assert_bad_input(&o, "basis table");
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

// ------------------------------------------------------------------------------------------
// Hostile input and interrupted runs

const PARIS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/rules/paris.cga");
/// A quick gallery: 40 samples at 128².
const QUICK: [&str; 11] =
    ["--samples", "40", "--clusters", "6", "--res", "128", "--views", "8x2", "--thumb-res", "120", "-q"];

fn mkfifo(path: &Path) {
    assert!(std::process::Command::new("mkfifo").arg(path).status().expect("mkfifo").success());
}

fn names(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .expect("read dir")
        .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

/// A PID that no process has (one that just exited).
fn dead_pid() -> u32 {
    let mut child = std::process::Command::new("true").spawn().expect("spawn true");
    child.wait().expect("wait");
    child.id()
}

#[test]
fn derive_refuses_to_replace_anything_but_a_regular_file() {
    use std::os::unix::fs::FileTypeExt;
    let dir = tempfile::tempdir().expect("tempdir");
    let fifo = dir.path().join("model.glb");
    mkfifo(&fifo);
    assert_bad_input(&thumbgal(&["derive", PARIS, "-o", fifo.to_str().expect("utf-8")]), "FIFO");
    assert!(std::fs::metadata(&fifo).expect("still there").file_type().is_fifo());
    // A link to a device node counts as the device: /dev/null must stay what it is.
    let link = dir.path().join("null.glb");
    std::os::unix::fs::symlink("/dev/null", &link).expect("symlink");
    assert_bad_input(&thumbgal(&["derive", PARIS, "-o", link.to_str().expect("utf-8")]), "character device");
    assert!(std::fs::metadata("/dev/null").expect("/dev/null").file_type().is_char_device());
    assert!(std::fs::symlink_metadata(&link).expect("link").file_type().is_symlink());
    // A folder in the way, and a folder that does not exist: bad input (exit 2), like gallery's.
    assert_bad_input(&thumbgal(&["derive", PARIS, "-o", dir.path().to_str().expect("utf-8")]), "folder");
    let missing = dir.path().join("no/such/folder/m.glb");
    assert_bad_input(&thumbgal(&["derive", PARIS, "-o", missing.to_str().expect("utf-8")]), "m.glb");
    assert_eq!(names(dir.path()), ["model.glb", "null.glb"], "no temporary left behind");
}

#[test]
fn diagnostics_are_printed_once() {
    let dir = tempfile::tempdir().expect("tempdir");
    let rules = dir.path().join("broken.cga");
    std::fs::write(&rules, "Lot --> extrude(10 Mass\n").expect("write");
    let o = thumbgal(&["derive", rules.to_str().expect("utf-8")]);
    assert_bad_input(&o, "broken.cga:1:");
    assert_eq!(stderr(&o).matches("broken.cga:1:").count(), 1, "{}", stderr(&o));
    let missing = dir.path().join("missing/m.glb");
    let o = thumbgal(&["derive", PARIS, "-o", missing.to_str().expect("utf-8")]);
    assert_eq!(stderr(&o).matches("No such file or directory").count(), 1, "{}", stderr(&o));
    let o = thumbgal(&["derive", dir.path().join("nope.cga").to_str().expect("utf-8")]);
    assert_bad_input(&o, "nope.cga");
    assert_eq!(stderr(&o).matches("No such file or directory").count(), 1, "{}", stderr(&o));
}

#[test]
fn view_messages_blame_the_right_angle() {
    let dir = tempfile::tempdir().expect("tempdir");
    let glb = tower_glb(dir.path());
    let glb = glb.to_str().expect("utf-8");
    for view in ["NaN,10", "inf,10"] {
        let o = thumbgal(&["attrs", glb, "--view", view]);
        assert_bad_input(&o, "azimuth");
        assert!(!stderr(&o).contains("elevation"), "{}", stderr(&o));
    }
    assert_bad_input(&thumbgal(&["attrs", glb, "--view", "10,NaN"]), "elevation");
}

#[test]
fn rule_inputs_that_are_not_regular_files_are_refused_without_blocking() {
    let dir = tempfile::tempdir().expect("tempdir");
    let fifo = dir.path().join("rules.cga");
    mkfifo(&fifo);
    assert_bad_input(&thumbgal(&["derive", fifo.to_str().expect("utf-8")]), "FIFO");
    assert_bad_input(&thumbgal(&["derive", "/dev/zero"]), "character device");
    let glb_fifo = dir.path().join("model.glb");
    mkfifo(&glb_fifo);
    assert_bad_input(&thumbgal(&["attrs", glb_fifo.to_str().expect("utf-8")]), "FIFO");
}

#[test]
fn a_fifo_in_a_variant_folder_is_bad_input_not_a_hang() {
    let dir = tempfile::tempdir().expect("tempdir");
    let variants = dir.path().join("variants");
    std::fs::create_dir(&variants).expect("mkdir");
    tower_glb(&variants);
    mkfifo(&variants.join("x.glb"));
    let out = dir.path().join("out");
    let o = thumbgal(&["gallery", variants.to_str().expect("utf-8"), "--out", out.to_str().expect("utf-8"), "-q"]);
    assert_bad_input(&o, "x.glb");
    assert!(stderr(&o).contains("FIFO"), "{}", stderr(&o));
    assert!(!out.exists());
    assert_eq!(names(dir.path()), ["variants"], "no staging folder left");
}

#[test]
fn output_folder_problems_are_found_before_the_work() {
    let dir = tempfile::tempdir().expect("tempdir");
    // A folder holding anything but a previous report is never replaced.
    let out = dir.path().join("mine");
    std::fs::create_dir(&out).expect("mkdir");
    std::fs::write(out.join("thesis.tex"), "keep me").expect("write");
    // The refusal comes before any work: before the rule file is even read (this one does not
    // parse, and the error is about the folder, not the rules).
    let broken = dir.path().join("broken.cga");
    std::fs::write(&broken, "Lot --> extrude(10 X\n").expect("write");
    let o = thumbgal(&["gallery", broken.to_str().expect("utf-8"), "--out", out.to_str().expect("utf-8"), "-q"]);
    assert_bad_input(&o, "thesis.tex");
    assert!(!stderr(&o).contains("broken.cga"), "{}", stderr(&o));
    assert_eq!(names(&out), ["thesis.tex"]);
    // A regular file, and a link, where the folder goes.
    let file = dir.path().join("file");
    std::fs::write(&file, "keep").expect("write");
    assert_bad_input(&thumbgal(&["gallery", PARIS, "--out", file.to_str().expect("utf-8"), "-q"]), "not a folder");
    let link = dir.path().join("link");
    std::os::unix::fs::symlink(&out, &link).expect("symlink");
    assert_bad_input(&thumbgal(&["gallery", PARIS, "--out", link.to_str().expect("utf-8"), "-q"]), "symbolic link");
    assert_eq!(names(dir.path()), ["broken.cga", "file", "link", "mine"]);
}

#[test]
fn a_users_tmp_file_in_an_old_report_folder_is_not_deleted_as_a_temporary() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("out");
    std::fs::create_dir(&out).expect("mkdir");
    std::fs::write(out.join("gallery.json"), "{}").expect("write");
    // Shaped like the temporaries of earlier versions (`.NAME.PID.tmp`), but of no report file.
    std::fs::write(out.join(".budget.2024.tmp"), "the user's").expect("write");
    let o = thumbgal(&[&["gallery", PARIS, "--out", out.to_str().expect("utf-8")], &QUICK[..]].concat());
    assert_bad_input(&o, ".budget.2024.tmp");
    assert_eq!(names(&out), [".budget.2024.tmp", "gallery.json"]);
    assert_eq!(std::fs::read_to_string(out.join(".budget.2024.tmp")).expect("kept"), "the user's");
}

/// Runs the binary in `cwd`, with the validation layer on.
fn thumbgal_in(cwd: &Path, args: &[&str]) -> Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_thumbgal"))
        .args(args)
        .current_dir(cwd)
        .env("THUMBGAL_VALIDATION", "1")
        .output()
        .expect("run thumbgal")
}

#[test]
fn an_output_folder_that_is_the_current_one_is_refused_before_the_work() {
    let dir = tempfile::tempdir().expect("tempdir");
    let cwd = dir.path().join("here");
    std::fs::create_dir(&cwd).expect("mkdir");
    // 100,000 samples would take minutes: each refusal must come first (exit 2, not after the run).
    for out in [".", "./.", "../here", ".."] {
        let o = thumbgal_in(&cwd, &["gallery", PARIS, "--out", out, "--samples", "100000", "-q"]);
        assert_bad_input(&o, "output folder");
        assert!(stderr(&o).contains(out), "{out}: {}", stderr(&o));
    }
    assert!(names(&cwd).is_empty(), "{:?}", names(&cwd));
    assert_eq!(names(dir.path()), ["here"]);
}

#[test]
fn an_output_folder_ending_in_a_dot_is_that_folder() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = format!("{}/report/.", dir.path().to_str().expect("utf-8"));
    let o = thumbgal(&[&["gallery", PARIS, "--out", &out], &QUICK[..]].concat());
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(names(dir.path()), ["report"]);
    assert!(dir.path().join("report/gallery.json").is_file());
}

#[test]
fn a_failed_run_removes_the_parent_folders_it_created_and_only_those() {
    let dir = tempfile::tempdir().expect("tempdir");
    std::fs::create_dir(dir.path().join("kept")).expect("mkdir");
    let missing = dir.path().join("missing.cga");
    for out in ["new/deeper/out", "kept/new/out"] {
        let out = dir.path().join(out);
        let o = thumbgal(&["gallery", missing.to_str().expect("utf-8"), "--out", out.to_str().expect("utf-8"), "-q"]);
        assert_bad_input(&o, "missing.cga");
        assert_eq!(names(dir.path()), ["kept"], "after --out {}", out.display());
        assert!(names(&dir.path().join("kept")).is_empty());
    }
}

#[test]
fn a_default_model_without_faces_fails_before_the_analysis() {
    let dir = tempfile::tempdir().expect("tempdir");
    // The default (h = 2) derives nothing; most samples would fail to derive: an error about
    // them would mean the analysis had started.
    let rules = dir.path().join("nothing.cga");
    std::fs::write(&rules, "@Range(1, 5)\nattr h = 2\nLot --> case h == 2 : NIL\n  else : extrude(h / 0) X\n")
        .expect("write");
    let out = dir.path().join("out");
    let o = thumbgal(
        &[&["gallery", rules.to_str().expect("utf-8"), "--out", out.to_str().expect("utf-8")], &QUICK[..]].concat(),
    );
    assert_bad_input(&o, "the default model (sample 0) has no faces");
    assert!(!stderr(&o).contains("division by zero"), "{}", stderr(&o));
    assert_eq!(names(dir.path()), ["nothing.cga"]);
}

#[test]
fn descriptor_study_refuses_a_class_parameter_with_a_value_per_sample() {
    let furniture = concat!(env!("CARGO_MANIFEST_DIR"), "/rules/furniture.cga");
    let crowns = concat!(env!("CARGO_MANIFEST_DIR"), "/rules/crowns.cga");
    // @Range(0.4, 1.0): every sample its own class.
    assert_bad_input(&thumbgal(&["descriptor-study", furniture, "--class", "width", "--samples", "20"]), "continuous");
    // @Range(15, 90) in whole numbers: 76 classes.
    assert_bad_input(&thumbgal(&["descriptor-study", crowns, "--class", "height", "--samples", "20"]), "76 values");
}

/// Starts a long gallery run and waits until its staging folder (`.out.thumbgal-PID.tmp`)
/// exists, so that the signal comes while the run is under way.
fn start_long_gallery(dir: &Path) -> (std::process::Child, std::path::PathBuf) {
    let out = dir.join("out");
    let child = std::process::Command::new(env!("CARGO_BIN_EXE_thumbgal"))
        .args(["gallery", PARIS, "--out", out.to_str().expect("utf-8"), "--samples", "100000", "-q"])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("spawn");
    let staging = dir.join(format!(".out.thumbgal-{}.tmp", child.id()));
    // The staging folder's last subfolder is made just before the analysis starts; from then on
    // the run only samples (100,000 samples take minutes) until its thumbnails, so a signal
    // sent now comes during the sampling. The bound is on a run that never gets there.
    let ready = staging.join("models");
    let started = std::time::Instant::now();
    while !ready.is_dir() {
        assert!(started.elapsed().as_secs() < 120, "no staging folder {}", ready.display());
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    (child, staging)
}

#[test]
fn sigint_removes_the_staging_folder_and_keeps_the_previous_report() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("out");
    let o = thumbgal(&[&["gallery", PARIS, "--out", out.to_str().expect("utf-8")], &QUICK[..]].concat());
    assert!(o.status.success(), "{}", stderr(&o));
    let before = std::fs::read(out.join("gallery.json")).expect("report");

    let (child, staging) = start_long_gallery(dir.path());
    // SAFETY: signalling our own child.
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGINT) }, 0);
    let o = child.wait_with_output().expect("wait");
    assert_eq!(o.status.code(), Some(130), "{}", stderr(&o));
    assert!(!staging.exists(), "the staging folder is left");
    assert_eq!(std::fs::read(out.join("gallery.json")).expect("report"), before, "the previous report changed");
    assert_eq!(names(dir.path()), ["out"]);
}

#[test]
fn sigkill_leaves_the_previous_report_and_the_next_run_removes_the_stale_temporaries() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("out");
    let (mut child, staging) = start_long_gallery(dir.path());
    child.kill().expect("SIGKILL");
    child.wait().expect("wait");
    assert!(staging.exists() && !out.exists(), "no report appears from a killed run");

    // Stale temporaries of dead runs: a staging folder beside the output folder, and the
    // per-file temporaries that earlier versions left inside it.
    let dead = dead_pid();
    let stale = dir.path().join(format!(".out.thumbgal-{dead}.tmp"));
    std::fs::create_dir_all(stale.join("x")).expect("mkdir");
    std::fs::create_dir(&out).expect("mkdir");
    std::fs::write(out.join(format!(".gallery.png.{dead}.tmp")), b"half").expect("write");
    // Someone else's file of the same shape beside the folder is not ours to remove.
    std::fs::write(dir.path().join(format!(".notes.{dead}.tmp")), b"keep").expect("write");

    let o = thumbgal(&[&["gallery", PARIS, "--out", out.to_str().expect("utf-8")], &QUICK[..]].concat());
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(names(dir.path()), [format!(".notes.{dead}.tmp"), "out".to_owned()]);
    assert_eq!(
        names(&out),
        [
            "bestview.svg",
            "clusters.png",
            "design-explorer",
            "gallery.json",
            "gallery.png",
            "index.html",
            "models",
            "pca.svg",
            "samples.csv"
        ]
    );
}

#[test]
fn derive_removes_the_temporaries_of_killed_runs_beside_its_output() {
    let dir = tempfile::tempdir().expect("tempdir");
    let dead = dead_pid();
    let stale = dir.path().join(format!(".m.glb.thumbgal-{dead}.tmp"));
    std::fs::write(&stale, b"half a model").expect("write");
    let out = dir.path().join("m.glb");
    let o = thumbgal(&["derive", PARIS, "-o", out.to_str().expect("utf-8")]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(names(dir.path()), ["m.glb"]);
}

// ------------------------------------------------------------------------------------------
// CityEngine inputs: start shapes from files, start rules, workspaces, what PRT reports

const EXTRUSION_RULE: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/cga/public/Esri/pyprt/tests/data/extrusion_rule.rpk/rules/extrusion_rule.cga"
);
const PARCEL_OBJ: &str =
    concat!(env!("CARGO_MANIFEST_DIR"), "/tests/cga/public/Esri/pyprt/tests/data/building_parcel.obj");

#[test]
fn derive_json_gives_reports_prints_and_attributes_on_a_footprint_of_ones_own() {
    let o = thumbgal(&[
        "derive",
        EXTRUSION_RULE,
        "--start",
        PARCEL_OBJ,
        "--param",
        "minBuildingHeight=23",
        "--param",
        "maxBuildingHeight=23",
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let record: serde_json::Value = serde_json::from_slice(&o.stdout).expect("JSON");
    assert_eq!(
        record["reports"]["Min Height.0"],
        serde_json::json!({"n": 1, "sum": 23.0, "avg": 23.0, "min": 23.0, "max": 23.0})
    );
    assert_eq!(record["reports"]["Text"], serde_json::json!({"n": 1, "values": ["salut"]}));
    assert_eq!(record["attributes"]["buildingColor"], "#FF00FF");
    assert_eq!(record["prints"], serde_json::json!([]));
    // The model stays in the footprint's coordinates: the parcel spans x -7.666..32.557.
    let bbox = &record["bbox"];
    assert!(
        (bbox[0][0].as_f64().unwrap() + 7.666).abs() < 1e-3 && (bbox[1][1].as_f64().unwrap() - 23.0).abs() < 1e-3,
        "{bbox}"
    );
}

#[test]
fn geojson_start_shapes_and_start_rules() {
    let dir = tempfile::tempdir().expect("tempdir");
    let lot = dir.path().join("lot.geojson");
    std::fs::write(
        &lot,
        r#"{"type":"Feature","properties":{},"geometry":{"type":"Polygon","coordinates":[[[0,0],[40,0],[40,20],[0,20],[0,0]]]}}"#,
    )
    .unwrap();
    let rules = dir.path().join("r.cga");
    std::fs::write(&rules, "@StartRule\nLot --> extrude(5) Mass\nTall --> extrude(50) Tower\n").unwrap();
    let args = |extra: &[&str]| {
        let mut a = vec!["derive", rules.to_str().unwrap(), "--start", lot.to_str().unwrap(), "--stats", "--json"];
        a.extend_from_slice(extra);
        thumbgal(&a)
    };
    let o = args(&[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!((r["area"].as_f64().unwrap() - (2.0 * 800.0 + 2.0 * 5.0 * 60.0)).abs() < 1e-2, "{r}");
    let o = args(&["--start-rule", "Default$Tall"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(r["terminals"][0]["name"], "Tower");
    assert_bad_input(&args(&["--start-rule", "Nope"]), "no rule `Nope` to start from");
}

#[test]
fn hostile_start_shapes_workspaces_and_start_rules_are_bad_input() {
    let dir = tempfile::tempdir().expect("tempdir");
    let rules = dir.path().join("r.cga");
    std::fs::write(&rules, "Lot --> extrude(5) Mass\n").unwrap();
    let r = rules.to_str().unwrap();
    let write = |name: &str, text: &str| {
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        p.to_str().unwrap().to_owned()
    };
    let bad_obj = write("bad.obj", "v 0 0 0\nv 1 0 0\nf 1 2 9\n");
    assert_bad_input(&thumbgal(&["derive", r, "--start", &bad_obj]), "bad.obj:3: vertex index 9 names no vertex");
    let far = write("far.obj", "v 1e9 0 0\nv 1 0 0\nv 1 0 1\nf 1 2 3\n");
    assert_bad_input(&thumbgal(&["derive", r, "--start", &far]), "far.obj:1: vertex");
    let not_json = write("lot.geojson", "{\"type\": ");
    assert_bad_input(&thumbgal(&["derive", r, "--start", &not_json]), "not JSON");
    let point = write("point.geojson", r#"{"type":"Point","coordinates":[1,2]}"#);
    assert_bad_input(&thumbgal(&["derive", r, "--start", &point]), "no Polygon or MultiPolygon");
    assert_bad_input(&thumbgal(&["derive", r, "--start", "Hexagon"]), "unknown start shape `Hexagon`");
    let missing = dir.path().join("nowhere");
    assert_bad_input(&thumbgal(&["derive", r, "--workspace", missing.to_str().unwrap()]), "--workspace");
    assert_bad_input(&thumbgal(&["derive", r, "--start", &dir.path().join("none.obj").to_string_lossy()]), "none.obj");
}
