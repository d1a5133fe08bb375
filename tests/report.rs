//! The report files `thumbgal gallery` writes (README "What it does") from a synthetic run
//! record: every file exists and parses, reruns replace them deterministically, failures leave
//! nothing half-written, and the page loads in a real browser (headless Chromium).

use std::fs;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::{Duration, Instant};

#[path = "common/browser.rs"]
mod browser;

use browser::{headless, CHROMIUM};
use glam::Vec3;
use image::{Rgba, RgbaImage};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use thumbgal::analysis::attributes::AttributeVector;
use thumbgal::analysis::bestview::choose_best_view;
use thumbgal::analysis::camera::viewpoint_grid;
use thumbgal::analysis::descriptors::ShapeDescriptors;
use thumbgal::analysis::sampling::SamplingMode;
use thumbgal::gallery::pipeline::SampleImageSink;
use thumbgal::gallery::report::{write_report, ReportError, ReportFolder};
use thumbgal::gallery::{GalleryData, SampleRecord, Thumbnail, Thumbnails};
use thumbgal::model::{Model, DEFAULT_COLOR};
use thumbgal::stats::cluster::{cluster, KMeansConfig, CLUSTER_WEIGHTS};
use thumbgal::stats::influence::influence;
use thumbgal::stats::layout::{layout, LayoutConfig};
use thumbgal::stats::pca::Pca;

const FILES: [&str; 7] =
    ["gallery.png", "clusters.png", "pca.svg", "bestview.svg", "index.html", "samples.csv", "gallery.json"];

/// A sample's thumbnail colour, distinct per sample, so placements can be checked by pixel.
fn colour(sample: usize) -> Rgba<u8> {
    Rgba([(40 + sample * 37 % 200) as u8, (60 + sample * 91 % 180) as u8, (30 + sample * 53 % 210) as u8, 255])
}

fn solid(side: u32, sample: usize) -> Thumbnail {
    Thumbnail { sample, image: RgbaImage::from_pixel(side, side, colour(sample)) }
}

const PARAM_NAMES: [&str; 3] = ["height", "roof, style", "note \"quoted\""];

/// A run record the way the pipeline assembles one: `n` random vectors, real clustering, PCA
/// and layout, solid-colour thumbnails (the first ring thumbnail at twice its slot's size, to
/// be resized), and rule-file strings that need CSV quoting and HTML escaping.
fn synthetic(n: usize, k: usize, seed: u64) -> GalleryData {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let vectors: Vec<[f32; 8]> = (0..n).map(|_| std::array::from_fn(|_| rng.gen())).collect();
    let clustering = cluster(&vectors, &KMeansConfig { k, seed, ..KMeansConfig::default() });
    let pca_points = Pca::fit(&vectors, &CLUSTER_WEIGHTS).project_all(&vectors);
    let representatives: Vec<usize> = (0..clustering.k())
        .filter(|&c| c != clustering.default_cluster)
        .map(|c| clustering.representatives[c])
        .collect();
    let points: Vec<[f64; 2]> = representatives.iter().map(|&r| pca_points[r]).collect();
    let config = LayoutConfig::new(120);
    let gallery_layout = layout(pca_points[0], &points, &config);
    let order: Vec<usize> = gallery_layout.ring.iter().map(|s| representatives[s.representative]).collect();
    let ring = order
        .iter()
        .enumerate()
        .map(|(slot, &s)| solid(if slot == 0 { 2 * config.ring_size } else { config.ring_size }, s))
        .collect();
    let cluster_rows = clustering.members.iter().map(|m| m.iter().take(5).map(|&s| solid(24, s)).collect()).collect();

    let viewpoints = viewpoint_grid(8, 2);
    let view_vectors: Vec<AttributeVector> =
        viewpoints.iter().map(|_| AttributeVector(std::array::from_fn(|_| rng.gen()))).collect();
    let best_view = choose_best_view(&viewpoints, &view_vectors);

    let samples = (0..n)
        .map(|i| SampleRecord {
            index: i,
            start_shape: if i % 2 == 0 { "Lot".into() } else { "<Tower & \"Co\">".into() },
            params: vec![
                format!("{}", rng.gen_range(10.0f32..40.0)),
                "gable, hip".into(),
                "say \"hi\"\nthen go".into(),
            ],
            vector: AttributeVector(vectors[i]),
            descriptors: Vec::new(),
            faces: 100 + i,
        })
        .collect::<Vec<SampleRecord>>();
    let columns: Vec<(String, Vec<String>)> = PARAM_NAMES
        .iter()
        .enumerate()
        .map(|(p, name)| (name.to_string(), samples.iter().map(|s| s.params[p].clone()).collect()))
        .collect();
    let parameter_influence = influence(&columns, &vectors, &CLUSTER_WEIGHTS);
    GalleryData {
        source: "rules/<test>.cga".into(),
        device: "synthetic & test".into(),
        seed,
        resolution: 128,
        param_names: PARAM_NAMES.iter().map(|s| s.to_string()).collect(),
        param_decimals: vec![Some(2), None, None],
        sampling: SamplingMode::Uniform,
        influence: parameter_influence,
        samples,
        best_view,
        descriptors: ShapeDescriptors::None,
        weights: CLUSTER_WEIGHTS.to_vec(),
        clustering: clustering.widen(),
        pca_points,
        order,
        layout: gallery_layout,
        thumbnails: Thumbnails { center: solid(config.center_size, 0), ring, cluster_rows },
        models: vec![(0, Model::new().with_box(Vec3::ZERO, Vec3::ONE, "wall", DEFAULT_COLOR))],
        timings_ms: vec![("derive".into(), 12.5), ("attributes".into(), 40.25), ("cluster".into(), 3.0)],
    }
}

/// The images the pipeline streams for `data`: one per sample, in its colour.
fn sample_images(data: &GalleryData) -> impl Iterator<Item = RgbaImage> {
    (0..data.samples.len()).map(|i| solid(16, i).image)
}

/// The report of `data` with its sample images, as `thumbgal gallery` writes it.
fn report(data: &GalleryData, out: &Path) -> Result<Vec<PathBuf>, ReportError> {
    write_report(data, sample_images(data), out)
}

/// Minimal RFC 4180 reader: rows of fields, quotes doubled inside quoted fields.
fn parse_csv(text: &str) -> Vec<Vec<String>> {
    let (mut rows, mut row, mut field) = (Vec::new(), Vec::new(), String::new());
    let (mut quoted, mut chars) = (false, text.chars().peekable());
    while let Some(c) = chars.next() {
        match (quoted, c) {
            (true, '"') if chars.peek() == Some(&'"') => {
                field.push('"');
                chars.next();
            }
            (true, '"') => quoted = false,
            (true, c) => field.push(c),
            (false, '"') => quoted = true,
            (false, ',') => row.push(std::mem::take(&mut field)),
            (false, '\n') => {
                row.push(std::mem::take(&mut field));
                rows.push(std::mem::take(&mut row));
            }
            (false, c) => field.push(c),
        }
    }
    assert!(!quoted && field.is_empty() && row.is_empty(), "CSV does not end with a complete row");
    rows
}

fn read(path: &Path) -> String {
    fs::read_to_string(path).unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()))
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&read(path)).unwrap_or_else(|e| panic!("{} is not JSON: {e}", path.display()))
}

fn decode(path: &Path) -> RgbaImage {
    image::open(path).unwrap_or_else(|e| panic!("{} does not decode: {e}", path.display())).to_rgba8()
}

fn entries(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = fs::read_dir(dir)
        .expect("read dir")
        .map(|e| e.expect("dir entry").file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

#[test]
fn every_file_is_written_and_parses() {
    let data = synthetic(40, 6, 1);
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("nested/out");
    let paths = report(&data, &out).expect("report");
    let mut expected: Vec<PathBuf> = FILES.iter().map(|f| out.join(f)).collect();
    expected.push(out.join("design-explorer/data.csv"));
    expected.extend((0..40).map(|i| out.join(format!("design-explorer/sample-{i}.png"))));
    expected.push(out.join("models/sample-0.glb"));
    let mut got = paths.clone();
    expected.sort();
    got.sort();
    assert_eq!(got, expected);
    let mut names: Vec<String> =
        FILES.iter().map(|s| s.to_string()).chain(["design-explorer".into(), "models".into()]).collect();
    names.sort();
    assert_eq!(entries(&out), names, "only the report files, no temporaries");
    // Design Explorer's columns, quoted like samples.csv, one image name per row.
    let explorer = fs::read_to_string(out.join("design-explorer/data.csv")).expect("data.csv");
    let rows = parse_csv(&explorer);
    assert_eq!(rows[0][0], "in:start_shape");
    assert_eq!(rows[0][1..4], ["in:height", "in:roof, style", "in:note \"quoted\""]);
    assert_eq!(rows[0][rows[0].len() - 3..], ["out:a8", "out:cluster", "img"]);
    assert_eq!(rows.len(), 41);
    assert!(rows[1..].iter().enumerate().all(|(i, r)| r.last() == Some(&format!("sample-{i}.png"))));
    assert!(fs::read(out.join("models/sample-0.glb")).expect("glb").starts_with(b"glTF"));
    let html = fs::read_to_string(out.join("index.html")).expect("index.html");
    assert!(html.contains("usemap=\"#gallery-map\"") && html.contains("href=\"#sample-0\""), "gallery thumbnails link");

    let gallery = decode(&out.join("gallery.png"));
    assert_eq!(gallery.dimensions(), (data.layout.width, data.layout.height));
    let c = data.layout.center;
    assert_eq!(*gallery.get_pixel(c.x + c.width / 2, c.y + c.height / 2), colour(0), "centre thumbnail");
    for (slot, &sample) in data.layout.ring.iter().zip(&data.order) {
        let r = slot.rect;
        assert_eq!(*gallery.get_pixel(r.x + r.width / 2, r.y + r.height / 2), colour(sample), "ring slot {r:?}");
    }
    assert_eq!(*gallery.get_pixel(0, 0), Rgba([255, 255, 255, 255]), "white background");

    let clusters = decode(&out.join("clusters.png"));
    let k = data.clustering.k();
    assert!(clusters.height() >= k as u32 * 24, "one row of 24 px thumbnails per cluster");
    let first = data.clustering.members[0][0];
    assert!(clusters.pixels().any(|p| *p == colour(first)), "the largest cluster's first member is drawn");

    for svg in ["pca.svg", "bestview.svg"] {
        let text = read(&out.join(svg));
        assert!(text.starts_with("<svg") && text.trim_end().ends_with("</svg>"), "{svg} is an SVG document");
        assert_eq!(text.matches("<svg").count(), 1, "{svg}");
    }
    let pca = read(&out.join("pca.svg"));
    assert!(pca.matches("<circle").count() >= data.samples.len(), "a marker per sample");
    assert!(pca.contains("PC 1") && pca.contains("PC 2"));
    let bestview = read(&out.join("bestview.svg"));
    assert!(bestview.contains("href=\"data:image/png;base64,"), "embedded best view thumbnail");
    for name in thumbgal::analysis::attributes::ATTRIBUTE_NAMES {
        assert!(bestview.contains(name), "legend names {name}");
    }
    assert_eq!(bestview.matches("<polyline").count(), 9, "eight attributes and the score");

    let rows = parse_csv(&read(&out.join("samples.csv")));
    assert_eq!(rows.len(), data.samples.len() + 1);
    let mut header = vec!["index", "start_shape"];
    header.extend(PARAM_NAMES);
    header.push("cluster");
    header.extend(["a1", "a2", "a3", "a4", "a5", "a6", "a7", "a8"]);
    assert_eq!(rows[0], header);
    for (row, sample) in rows[1..].iter().zip(&data.samples) {
        assert_eq!(row.len(), header.len());
        assert_eq!(row[0], sample.index.to_string());
        assert_eq!(row[1], sample.start_shape);
        assert_eq!(row[2..5], sample.params[..]);
        assert_eq!(row[5], data.clustering.assignment[sample.index].to_string());
        let vector: Vec<f32> = row[6..].iter().map(|a| a.parse().expect("float")).collect();
        assert_eq!(vector, sample.vector.0, "vectors read back exactly");
    }

    let record = json(&out.join("gallery.json"));
    let best = data.best_view.best();
    assert_eq!(record["best_view"]["index"], data.best_view.index);
    assert_eq!(record["best_view"]["azimuth"].as_f64(), Some(f64::from(best.viewpoint.azimuth)));
    assert_eq!(record["best_view"]["elevation"].as_f64(), Some(f64::from(best.viewpoint.elevation)));
    assert_eq!(record["samples"], 40);
    let clusters = record["clusters"].as_array().expect("clusters array");
    assert_eq!(clusters.len(), k);
    for (entry, (size, representative)) in
        clusters.iter().zip(data.clustering.sizes.iter().zip(&data.clustering.representatives))
    {
        assert_eq!(entry["size"], *size);
        assert_eq!(entry["representative"], *representative);
    }
    assert_eq!(record["order"], serde_json::json!(data.order));
    assert_eq!(record["timings_ms"], serde_json::json!({"derive": 12.5, "attributes": 40.25, "cluster": 3.0}));
    let influence = record["influence"].as_array().expect("influence array");
    assert_eq!(influence.len(), data.influence.len());
    for (entry, expected) in influence.iter().zip(&data.influence) {
        assert_eq!(entry["param"], expected.param.as_str());
        assert_eq!(entry["total"].as_f64(), Some(expected.total));
        assert_eq!(entry["attributes"], serde_json::json!(expected.attributes));
    }
    assert_eq!(record["sampling"], "uniform");
    for key in ["source", "device", "seed", "resolution", "param_names"] {
        assert!(record.get(key).is_some(), "gallery.json has {key}");
    }

    let html = read(&out.join("index.html"));
    for file in ["gallery.png", "clusters.png", "pca.svg", "bestview.svg"] {
        assert!(html.contains(&format!("src=\"{file}\"")), "index.html shows {file}");
    }
    assert!(!html.contains("<Tower") && !html.contains("<test>"), "rule-file text is escaped");
    assert!(html.contains("&lt;Tower &amp; &quot;Co&quot;&gt;") && html.contains("roof, style"));
    assert!(html.contains("synthetic &amp; test"));
    assert!(html.contains("Parameter influence") && html.contains("note &quot;quoted&quot;"), "the influence plot");
}

/// gallery.json without its timings, the one part allowed to differ between identical runs.
fn without_timings(path: &Path) -> serde_json::Value {
    let mut record = json(path);
    record.as_object_mut().expect("object").remove("timings_ms").expect("timings_ms");
    record
}

#[test]
fn rerun_replaces_the_files_and_identical_runs_match() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (shared, fresh) = (dir.path().join("shared"), dir.path().join("fresh"));
    report(&synthetic(30, 4, 9), &shared).expect("first run");
    let data = synthetic(40, 6, 1);
    let mut slower = data.clone();
    slower.timings_ms.iter_mut().for_each(|(_, ms)| *ms *= 3.0);
    report(&data, &shared).expect("rerun into the same folder");
    report(&slower, &fresh).expect("run into a fresh folder");
    assert_eq!(entries(&shared), entries(&fresh));

    for file in ["samples.csv", "pca.svg", "bestview.svg", "gallery.png", "clusters.png"] {
        assert!(
            fs::read(shared.join(file)).expect("read") == fs::read(fresh.join(file)).expect("read"),
            "{file} differs"
        );
    }
    assert_eq!(without_timings(&shared.join("gallery.json")), without_timings(&fresh.join("gallery.json")));
    // Byte-identical up to the timings, which come last.
    let (a, b) = (read(&shared.join("gallery.json")), read(&fresh.join("gallery.json")));
    let prefix = |s: &str| s[..s.find("\"timings_ms\"").expect("timings_ms key")].to_string();
    assert_eq!(prefix(&a), prefix(&b));
    assert_eq!(json(&shared.join("gallery.json"))["samples"], 40, "the rerun replaced the first run's record");
}

#[test]
fn unwritable_output_folder_is_an_error_and_leaves_nothing() {
    let dir = tempfile::tempdir().expect("tempdir");
    let blocker = dir.path().join("blocker");
    fs::write(&blocker, b"a regular file").expect("write");
    let err = report(&synthetic(20, 4, 3), &blocker.join("out")).expect_err("parent is a file");
    assert!(matches!(err, ReportError::CreateDir { .. }), "{err:?}");
    assert!(err.to_string().contains("blocker"), "the message names the folder: {err}");
    assert_eq!(entries(dir.path()), ["blocker"]);
}

#[test]
fn a_folder_in_a_files_place_fails_before_anything_is_replaced() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("out");
    report(&synthetic(30, 4, 9), &out).expect("first run");
    let before: Vec<(String, Vec<u8>)> = entries(&out)
        .into_iter()
        .filter(|n| n != "design-explorer" && n != "models")
        .map(|n| (n.clone(), fs::read(out.join(&n)).expect("read")))
        .collect();
    // A non-empty folder where gallery.json goes: a file cannot be renamed over it.
    fs::remove_file(out.join("gallery.json")).expect("remove");
    fs::create_dir_all(out.join("gallery.json/keep")).expect("mkdir");
    let err = report(&synthetic(20, 4, 3), &out).expect_err("gallery.json is a folder");
    assert!(err.to_string().contains("gallery.json"), "the message names the file: {err}");
    let files_after: Vec<String> =
        entries(&out).into_iter().filter(|n| n != "design-explorer" && n != "models").collect();
    assert_eq!(files_after, before.iter().map(|(n, _)| n.clone()).collect::<Vec<_>>(), "no temporaries left");
    for (name, bytes) in before.iter().filter(|(n, _)| n != "gallery.json") {
        assert!(fs::read(out.join(name)).expect("read") == *bytes, "{name} was replaced by the failed run");
    }
}

/// Blocks gallery.json inside the staging folder, so that writing fails after the images were
/// written: the staging folder goes and the previous report stays as it was. Works as root too,
/// where read-only permissions would not stop anything.
#[test]
fn a_failed_write_removes_the_staging_folder_and_keeps_the_previous_report() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("out");
    report(&synthetic(30, 4, 9), &out).expect("first run");
    let before = fs::read(out.join("gallery.json")).expect("read");
    let mut folder = ReportFolder::prepare(&out).expect("prepare");
    let staging = thumbgal::files::temporary_for(&out);
    fs::create_dir_all(staging.join("gallery.json/keep")).expect("mkdir");
    let data = synthetic(20, 4, 3);
    for (sample, image) in sample_images(&data).enumerate() {
        folder.put(sample, image).expect("an image into the staging folder");
    }
    let err = folder.write(&data).expect_err("gallery.json is blocked");
    assert!(matches!(err, ReportError::Write { .. }) && err.to_string().contains("gallery.json"), "{err}");
    assert!(!staging.exists(), "the staging folder is left");
    assert_eq!(entries(dir.path()), ["out"]);
    assert_eq!(fs::read(out.join("gallery.json")).expect("read"), before);
}

#[test]
fn a_folder_holding_other_files_is_never_replaced() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("out");
    fs::create_dir(&out).expect("mkdir");
    fs::write(out.join("notes.txt"), b"mine").expect("write");
    let err = report(&synthetic(20, 4, 3), &out).expect_err("not a report folder");
    assert!(matches!(err, ReportError::NotAReport { .. }) && err.to_string().contains("notes.txt"), "{err}");
    assert_eq!(entries(&out), ["notes.txt"]);
    assert_eq!(entries(dir.path()), ["out"], "no staging folder left");
}

#[test]
fn csv_fields_that_a_spreadsheet_would_run_are_made_text() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut data = synthetic(6, 2, 4);
    let hostile = ["=HYPERLINK(\"http://x\")", "+1+cmd", "-2+3", "@SUM(A1)", "\tx", "-5", "+7", "-1e3"];
    for (sample, value) in data.samples.iter_mut().zip(hostile.iter().cycle()) {
        sample.params[1] = value.to_string();
    }
    data.samples[0].start_shape = "=cmd|' /C calc'!A0".into();
    report(&data, &dir.path().join("out")).expect("report");
    let rows = parse_csv(&read(&dir.path().join("out/samples.csv")));
    let column: Vec<&str> = rows[1..].iter().map(|r| r[3].as_str()).collect();
    assert_eq!(column, ["'=HYPERLINK(\"http://x\")", "'+1+cmd", "'-2+3", "'@SUM(A1)", "'\tx", "-5"]);
    assert_eq!(rows[1][1], "'=cmd|' /C calc'!A0");
}

#[test]
fn inconsistent_data_is_an_error_before_anything_is_written() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("out");
    let mut data = synthetic(20, 4, 3);
    data.thumbnails.ring.pop();
    let err = report(&data, &out).expect_err("a ring slot without a thumbnail");
    assert!(matches!(err, ReportError::Inconsistent { .. }) && err.to_string().contains("gallery.png"), "{err}");
    assert!(!out.exists());
}

/// Design Explorer's images go into the staging folder as the pipeline hands them over, in any
/// order, and reach the report unchanged; the report holds none of them (`GalleryData` has no
/// images). A run that stops before its report leaves the output folder untouched.
#[test]
fn sample_images_stream_into_the_staging_folder() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("out");
    let data = synthetic(12, 3, 2);
    let staging = thumbgal::files::temporary_for(&out);
    let mut folder = ReportFolder::prepare(&out).expect("prepare");
    for sample in (0..12).rev() {
        folder.put(sample, solid(16, sample).image).expect("put");
        let staged = staging.join(format!("design-explorer/sample-{sample}.png"));
        assert_eq!(decode(&staged), solid(16, sample).image, "sample {sample} is on disk as soon as it is put");
        assert!(!out.exists(), "nothing reaches the output folder before the report is whole");
    }
    folder.write(&data).expect("report");
    assert!(!staging.exists());
    for sample in 0..12 {
        let image = decode(&out.join(format!("design-explorer/sample-{sample}.png")));
        assert_eq!(image, solid(16, sample).image, "sample {sample}");
    }

    // A run that fails after some images (the pipeline's error drops the folder).
    let mut folder = ReportFolder::prepare(&out).expect("prepare again");
    folder.put(0, solid(16, 5).image).expect("put");
    drop(folder);
    assert!(!staging.exists(), "the staging folder goes with the failed run");
    assert_eq!(decode(&out.join("design-explorer/sample-0.png")), solid(16, 0).image, "the previous report stays");

    // A sample without its image is an inconsistent run, not a report with a hole.
    let mut folder = ReportFolder::prepare(&out).expect("prepare a third time");
    for sample in (0..12).filter(|&s| s != 7) {
        folder.put(sample, solid(16, sample).image).expect("put");
    }
    let err = folder.write(&data).expect_err("sample 7 has no image");
    assert!(matches!(err, ReportError::Inconsistent { .. }) && err.to_string().contains("11 images for 12"), "{err}");
    assert!(!staging.exists());
}

#[test]
fn a_gallery_of_one() {
    let dir = tempfile::tempdir().expect("tempdir");
    let data = synthetic(1, 6, 5);
    assert!(data.layout.ring.is_empty() && data.clustering.k() == 1);
    report(&data, dir.path()).expect("report");
    assert_eq!(decode(&dir.path().join("gallery.png")).dimensions(), (data.layout.width, data.layout.height));
    assert_eq!(parse_csv(&read(&dir.path().join("samples.csv"))).len(), 2);
    assert_eq!(json(&dir.path().join("gallery.json"))["order"], serde_json::json!([]));
}

// ------------------------------------------------------------------------------------------
// The page in a real browser

/// Runs headless Chromium with a fresh profile and returns its stdout; fails the test after
/// `limit` rather than hang.
fn chromium(args: &[String], profile: &Path, log: &Path, limit: Duration) -> String {
    let mut child = headless(profile)
        .arg("--virtual-time-budget=5000")
        .args(args)
        .stdout(Stdio::piped())
        .stderr(fs::File::create(log).expect("log file"))
        .spawn()
        .unwrap_or_else(|e| panic!("cannot start {CHROMIUM}: {e}"));
    // Read on a thread: a page's DOM can exceed the pipe buffer before chromium exits.
    let mut stdout = child.stdout.take().expect("piped stdout");
    let reader = std::thread::spawn(move || {
        let mut text = String::new();
        stdout.read_to_string(&mut text).map(|_| text)
    });
    let start = Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().expect("wait for chromium") {
            break status;
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            panic!(
                "chromium did not finish within {limit:?}; its log: {}",
                fs::read_to_string(log).unwrap_or_default()
            );
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    let text = reader.join().expect("reader thread").expect("chromium stdout");
    assert!(status.success(), "chromium failed ({status}); its log: {}", fs::read_to_string(log).unwrap_or_default());
    text
}

#[test]
fn the_page_loads_every_image_in_headless_chromium() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("report");
    report(&synthetic(40, 6, 1), &out).expect("report");
    let page = format!("file://{}", out.join("index.html").canonicalize().expect("path").display());
    let limit = Duration::from_secs(90);

    let dom = chromium(
        &["--dump-dom".into(), page.clone()],
        &dir.path().join("profile-dom"),
        &dir.path().join("dom.log"),
        limit,
    );
    let marker = dom
        .split("data-images-ok=\"")
        .nth(1)
        .and_then(|rest| rest.split('"').next())
        .unwrap_or_else(|| panic!("no image marker in the dumped DOM:\n{dom}"));
    assert_eq!(marker, "4/4", "images loaded / images on the page; dumped DOM:\n{dom}");
    assert!(dom.contains("Representatives") && dom.contains("<table"), "the page has its tables");

    // Kept under the target folder so that a person can look at what the browser showed.
    let shot = Path::new(env!("CARGO_TARGET_TMPDIR")).join("report-screenshot.png");
    chromium(
        &["--window-size=1280,2000".into(), format!("--screenshot={}", shot.display()), page],
        &dir.path().join("profile-shot"),
        &dir.path().join("shot.log"),
        limit,
    );
    let image = decode(&shot);
    assert_eq!(image.dimensions(), (1280, 2000));
    let white = image.pixels().filter(|p| p.0[..3] == [255, 255, 255]).count();
    let total = image.pixels().count();
    assert!(white < total * 98 / 100, "the screenshot is blank: {white} of {total} pixels white");
    let first = *image.get_pixel(0, 0);
    assert!(image.pixels().any(|p| *p != first), "the screenshot is uniform");
}

#[test]
fn a_report_subfolder_holding_other_files_is_never_replaced() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("out");
    report(&synthetic(12, 3, 5), &out).expect("first run");
    fs::write(out.join("models/notes.txt"), b"mine").expect("write");
    let err = report(&synthetic(12, 3, 6), &out).expect_err("models/ holds a file of the user's");
    assert!(matches!(err, ReportError::NotAReport { .. }) && err.to_string().contains("models/notes.txt"), "{err}");
    assert_eq!(fs::read(out.join("models/notes.txt")).expect("kept"), b"mine");
}
