//! `thumbgal gallery` end to end through the binary: every output file, determinism, agreement
//! with `thumbgal attrs`, variant sets, bad input (exit code 2, nothing half-written) and
//! galleries of one, and the pipeline's image sink through the library. Runs on lavapipe with the
//! validation layer on; sizes are small so that each gallery run takes about a second.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::Output;
use std::sync::Arc;

use thumbgal::analysis::sampling::{splitmix64, CancelToken, SampleSource};
use thumbgal::gallery::pipeline::{run_gallery, GalleryConfig, GalleryError, SampleImageSink, Samples};
use thumbgal::gallery::report::ReportError;
use thumbgal::gpu::{AttributeEngine, EngineConfig, GpuContext, GpuOptions, MemoryModel};
use thumbgal::grammar::RuleSet;

mod common;
use common::{stderr, thumbgal};

/// A quick shipped rule set (9 `@Range` attributes, two start shapes).
const RULES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/rules/paris.cga");
const OUTPUTS: [&str; 7] =
    ["gallery.png", "clusters.png", "pca.svg", "bestview.svg", "index.html", "samples.csv", "gallery.json"];
/// The small run of the issue: 40 samples, 6 clusters, 128² analysis.
const SMALL: [&str; 11] =
    ["--samples", "40", "--clusters", "6", "--res", "128", "--views", "8x2", "--thumb-res", "120", "-q"];

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

/// Exit code 0 and no validation message.
fn assert_ok(o: &Output) {
    let err = stderr(o);
    assert!(o.status.success(), "exit {:?}, stderr:\n{err}", o.status.code());
    assert!(!err.contains("vulkan:"), "validation messages:\n{err}");
    assert!(!err.contains("panicked"), "panic:\n{err}");
}

/// Exit code 2, no panic, and a message containing every needle.
fn assert_bad_input(o: &Output, needles: &[&str]) {
    let err = stderr(o);
    assert_eq!(o.status.code(), Some(2), "expected exit code 2, stderr:\n{err}");
    assert!(!err.contains("panicked"), "panic:\n{err}");
    assert!(err.contains("error"), "no error message:\n{err}");
    for needle in needles {
        assert!(err.contains(needle), "message should mention {needle:?}:\n{err}");
    }
}

/// The folder is missing or empty: no report file, no temporary.
fn assert_nothing_written(out: &Path) {
    if out.exists() {
        let left: Vec<_> = std::fs::read_dir(out).expect("read out").map(|e| e.expect("entry").file_name()).collect();
        assert!(left.is_empty(), "{} holds {left:?} after a failed run", out.display());
    }
}

/// `thumbgal gallery SOURCE --out OUT EXTRA...`
fn gallery(source: &str, out: &Path, extra: &[&str]) -> Output {
    let mut args = vec!["gallery", source, "--out", s(out)];
    args.extend_from_slice(extra);
    thumbgal(&args)
}

/// Splits one CSV line; fields may be quoted with `"` and `""` inside.
fn csv_fields(line: &str) -> Vec<String> {
    let mut fields = vec![String::new()];
    let mut quoted = false;
    let mut chars = line.chars().peekable();
    while let Some(c) = chars.next() {
        match (c, quoted) {
            ('"', true) if chars.peek() == Some(&'"') => {
                chars.next();
                fields.last_mut().expect("field").push('"');
            }
            ('"', _) => quoted = !quoted,
            (',', false) => fields.push(String::new()),
            (c, _) => fields.last_mut().expect("field").push(c),
        }
    }
    fields
}

/// samples.csv as (header, rows).
fn read_csv(out: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(out.join("samples.csv")).expect("samples.csv");
    let mut lines = text.lines();
    let header = csv_fields(lines.next().expect("header"));
    let rows: Vec<Vec<String>> = lines.map(csv_fields).collect();
    for (i, row) in rows.iter().enumerate() {
        assert_eq!(row.len(), header.len(), "row {i} has {} fields for {} columns", row.len(), header.len());
    }
    (header, rows)
}

/// a1..a8 of a row.
fn vector(header: &[String], row: &[String]) -> [f64; 8] {
    let first = header.iter().position(|h| h == "a1").expect("a1 column");
    std::array::from_fn(|j| {
        row[first + j].parse::<f64>().unwrap_or_else(|_| panic!("a{} = {:?}", j + 1, row[first + j]))
    })
}

fn read_json(out: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(out.join("gallery.json")).expect("gallery.json"))
        .expect("gallery.json parses")
}

/// Derives `rules` with `params` into `path` (a .glb).
fn derive(rules: &str, params: &[&str], path: &Path) {
    let mut args = vec!["derive", rules, "-o", s(path)];
    for p in params {
        args.extend(["--param", p]);
    }
    let o = thumbgal(&args);
    assert!(o.status.success(), "derive {params:?}: {}", stderr(&o));
}

#[test]
fn small_run_makes_every_output_file() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("out");
    let o = gallery(RULES, &out, &SMALL);
    assert_ok(&o);
    for name in OUTPUTS {
        let len = std::fs::metadata(out.join(name)).unwrap_or_else(|e| panic!("{name}: {e}")).len();
        assert!(len > 0, "{name} is empty");
    }
    let left: Vec<String> = std::fs::read_dir(&out)
        .expect("read out")
        .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
        .filter(|n| !OUTPUTS.contains(&n.as_str()) && n != "design-explorer" && n != "models")
        .collect();
    assert!(left.is_empty(), "files besides the report: {left:?}");
    // Design Explorer's input: in:/out:/img columns, one row and one image per sample.
    let csv = std::fs::read_to_string(out.join("design-explorer/data.csv")).expect("data.csv");
    let mut lines = csv.lines();
    let head: Vec<&str> = lines.next().expect("header").split(',').collect();
    assert_eq!(head.first(), Some(&"in:start_shape"), "{head:?}");
    assert!(head.iter().any(|c| c.starts_with("in:") && *c != "in:start_shape"), "{head:?}");
    assert!(head.ends_with(&["out:a8", "out:cluster", "img"]), "{head:?}");
    let rows: Vec<&str> = lines.collect();
    assert_eq!(rows.len(), 41, "the default and the 40 samples");
    for row in &rows {
        let img = row.rsplit(',').next().expect("img");
        let bytes = std::fs::read(out.join("design-explorer").join(img)).unwrap_or_else(|e| panic!("{img}: {e}"));
        assert!(bytes.starts_with(b"\x89PNG"), "{img} is not a PNG");
    }
    // The default and every ring representative as .glb, linked from index.html.
    let glb = std::fs::read(out.join("models/sample-0.glb")).expect("the default's model");
    assert!(glb.starts_with(b"glTF"), "sample-0.glb is not binary glTF");
    let html = std::fs::read_to_string(out.join("index.html")).expect("index.html");
    assert!(
        html.contains("href=\"models/sample-0.glb\"") && html.contains("id=\"sample-0\""),
        "index.html links models"
    );
    for (name, magic) in [("gallery.png", &b"\x89PNG"[..]), ("clusters.png", b"\x89PNG")] {
        assert!(std::fs::read(out.join(name)).expect(name).starts_with(magic), "{name} is not a PNG");
    }
    for name in ["pca.svg", "bestview.svg"] {
        assert!(std::fs::read_to_string(out.join(name)).expect(name).contains("<svg"), "{name} is not SVG");
    }
    let html = std::fs::read_to_string(out.join("index.html")).expect("index.html");
    assert!(html.contains("<html") || html.contains("<!DOCTYPE") || html.contains("<!doctype"), "index.html");

    // The one-paragraph summary on stdout.
    let summary = stdout(&o);
    assert_eq!(summary.trim().lines().count(), 1, "one paragraph:\n{summary}");
    for needle in ["41 models analysed", "Best view", "clusters", "Report:", "index.html"] {
        assert!(summary.contains(needle), "summary should mention {needle:?}:\n{summary}");
    }

    // The run record and the table agree with the flags.
    let json = read_json(&out);
    assert_eq!(json["samples"], 41);
    let clusters = json["clusters"].as_array().expect("clusters");
    assert_eq!(clusters.len(), 6);
    let sizes: Vec<u64> = clusters.iter().map(|c| c["size"].as_u64().expect("size")).collect();
    assert_eq!(sizes.iter().sum::<u64>(), 41);
    assert!(sizes.windows(2).all(|w| w[0] >= w[1]), "clusters sorted by size: {sizes:?}");
    assert_eq!(json["order"].as_array().expect("order").len(), 5, "the default's cluster is in the centre");
    assert!(json["best_view"]["index"].as_u64().expect("best view index") < 16);
    assert!(json["timings_ms"].is_object());
    let (header, rows) = read_csv(&out);
    assert_eq!(&header[..2], ["index", "start_shape"]);
    assert_eq!(&header[header.len() - 9..], ["cluster", "a1", "a2", "a3", "a4", "a5", "a6", "a7", "a8"]);
    for name in ["floors", "bay", "roof", "shops", "stone", "balcony_pct", "depth", "awning", "width"] {
        assert!(header.iter().any(|h| h == name), "param column {name}: {header:?}");
    }
    assert_eq!(rows.len(), 41);
    for (i, row) in rows.iter().enumerate() {
        assert_eq!(row[0], i.to_string());
        assert!(vector(&header, row).iter().all(|a| a.is_finite()), "row {i}");
    }
}

#[test]
fn same_run_twice_gives_identical_files() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    for out in [&a, &b] {
        assert_ok(&gallery(RULES, out, &SMALL));
    }
    let csv = |out: &Path| std::fs::read_to_string(out.join("samples.csv")).expect("samples.csv");
    assert_eq!(csv(&a), csv(&b), "samples.csv differs between identical runs");
    let record = |out: &Path| {
        let mut json = read_json(out);
        assert!(json.as_object_mut().expect("object").remove("timings_ms").is_some(), "timings_ms key");
        json
    };
    assert_eq!(record(&a), record(&b), "gallery.json (timings aside) differs between identical runs");
}

/// The RGB of an image file of the report.
fn rgb(path: &Path) -> image::RgbImage {
    image::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display())).to_rgb8()
}

/// A run whose analysis (192²) is at least twice the 96 px images and whose rows have their
/// size (the default `--thumb-res` 480): the analysis shades every small image from its own
/// layer, and the rows of clusters.png are the Design Explorer images themselves. With 128² the
/// images are rendered after the clustering instead, and the rows still are those images.
#[test]
fn small_images_are_the_rows_and_repeat_byte_for_byte() {
    let dir = tempfile::tempdir().expect("tempdir");
    let flags = |res: &'static str| ["--samples", "20", "--clusters", "4", "--res", res, "--views", "8x2", "-q"];
    for (res, shaded) in [("192", true), ("128", false)] {
        let (a, b) = (dir.path().join(format!("a{res}")), dir.path().join(format!("b{res}")));
        for out in [&a, &b] {
            assert_ok(&gallery(RULES, out, &flags(res)));
        }
        let json = read_json(&a);
        assert_eq!(json["timings_ms"].get("sample_images").is_some(), shaded, "--res {res}: {}", json["timings_ms"]);
        let image = |out: &Path, sample: u64| rgb(&out.join(format!("design-explorer/sample-{sample}.png")));
        for sample in 0..21 {
            let first = image(&a, sample);
            assert_eq!(first.dimensions(), (96, 96), "--res {res}: sample {sample}");
            assert!(first == image(&b, sample), "--res {res}: sample {sample}'s image differs between identical runs");
        }
        for name in ["gallery.png", "clusters.png"] {
            assert!(rgb(&a.join(name)) == rgb(&b.join(name)), "--res {res}: {name} differs between identical runs");
        }
        // clusters.png: 12 px gaps, a bar of up to 192 px, then the first members, 96 px apart.
        let rows = rgb(&a.join("clusters.png"));
        for (r, cluster) in json["clusters"].as_array().expect("clusters").iter().enumerate() {
            let members = cluster["members"].as_array().expect("members");
            for (c, sample) in members.iter().take(8).enumerate() {
                let sample = sample.as_u64().expect("sample");
                let (x, y) = (12 + 192 + 12 + c as u32 * (96 + 12), 12 + r as u32 * (96 + 12));
                let cell = image::imageops::crop_imm(&rows, x, y, 96, 96).to_image();
                assert!(cell == image(&a, sample), "--res {res}: row {r} shows sample {sample} as its image");
            }
        }
    }
}

/// A sink that fails on its `fail_at`-th image, and counts what it took.
struct FailingSink {
    fail_at: usize,
    taken: usize,
}

impl SampleImageSink for FailingSink {
    fn put(&mut self, _sample: usize, image: image::RgbaImage) -> Result<(), ReportError> {
        assert_eq!(image.dimensions(), (96, 96));
        self.taken += 1;
        if self.taken == self.fail_at {
            let source = std::io::Error::other("disk full");
            return Err(ReportError::Write { path: "design-explorer/sample-x.png".into(), source });
        }
        Ok(())
    }
}

/// The sink runs on a thread of its own: every image reaches it once, and its failure, during
/// the analysis (192²: the analysis shades the images) or after it (128²), is the run's error.
#[test]
fn the_image_sink_takes_every_image_and_its_failure_is_the_runs() {
    let ctx = Arc::new(
        GpuContext::new(&GpuOptions {
            validation: true,
            memory: MemoryModel::from_env().expect("THUMBGAL_MEMORY is native or discrete"),
            ..Default::default()
        })
        .expect("a Vulkan device with the validation layer (run ./scripts/setup)"),
    );
    let mut engine = AttributeEngine::new(ctx.clone(), EngineConfig::default()).expect("engine");
    let source =
        SampleSource::from_rules(RuleSet::load(Path::new(RULES)).expect("rules"), 20, 1, &[]).expect("samples");
    for resolution in [192, 128] {
        let config = GalleryConfig { views: (8, 2), resolution, clusters: 4, ..GalleryConfig::default() };
        let run = |engine: &mut AttributeEngine, sink: &mut FailingSink| {
            run_gallery(engine, Samples::Drawn(&source), &config, &|_| {}, &CancelToken::default(), Some(sink))
        };
        let mut all = FailingSink { fail_at: usize::MAX, taken: 0 };
        let data = run(&mut engine, &mut all).expect("gallery");
        assert_eq!(all.taken, 21, "{resolution}²: one image a sample");
        assert!(data.timings_ms.iter().any(|(stage, _)| stage == "image_writes"));
        let mut failing = FailingSink { fail_at: 5, taken: 0 };
        let err = run(&mut engine, &mut failing).expect_err("the sink fails");
        assert!(matches!(err, GalleryError::Report(ReportError::Write { .. })), "{resolution}²: {err}");
        assert!(err.to_string().contains("disk full"), "{err}");
    }
    drop(engine);
    let messages = ctx.validation_messages();
    assert!(messages.is_empty(), "validation layer reported:\n{}", messages.join("\n"));
}

#[test]
fn sample_vectors_equal_what_attrs_gives() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("out");
    let seed = 7u64;
    let mut flags = SMALL.to_vec();
    let seed_text = seed.to_string();
    flags.extend(["--seed", &seed_text]);
    assert_ok(&gallery(RULES, &out, &flags));
    let json = read_json(&out);
    let view = format!("{},{}", json["best_view"]["azimuth"], json["best_view"]["elevation"]);
    let (header, rows) = read_csv(&out);
    let cluster_col = header.iter().position(|h| h == "cluster").expect("cluster column");
    let param_names = &header[2..cluster_col];
    // The default, a sample on the other start shape (if any) and the last one.
    let other_start = rows.iter().position(|r| r[1] != rows[0][1]).unwrap_or(1);
    let mut picks = vec![0, other_start, rows.len() - 1];
    picks.dedup();
    assert!(picks.len() >= 2, "{picks:?}");
    for i in picks {
        let row = &rows[i];
        let derivation_seed = splitmix64(seed ^ i as u64).to_string();
        let mut args: Vec<String> = vec!["attrs".into(), RULES.into()];
        for (name, value) in param_names.iter().zip(&row[2..cluster_col]) {
            args.extend(["--param".into(), format!("{name}={value}")]);
        }
        args.extend(["--start".into(), row[1].clone(), "--seed".into(), derivation_seed]);
        args.extend(["--view".into(), view.clone(), "--res".into(), "128".into(), "--json".into()]);
        let o = thumbgal(&args);
        assert_ok(&o);
        let attrs: serde_json::Value = serde_json::from_slice(&o.stdout).expect("attrs json");
        let cluster: Vec<f64> =
            attrs["cluster"].as_array().expect("cluster").iter().map(|x| x.as_f64().expect("number")).collect();
        let csv = vector(&header, row);
        assert_eq!(cluster.len(), 8);
        for j in 0..8 {
            assert!(
                (cluster[j] - csv[j]).abs() <= 1e-6,
                "sample {i} a{}: attrs {} vs samples.csv {}\nattrs {args:?}",
                j + 1,
                cluster[j],
                csv[j]
            );
        }
    }
}

#[test]
fn variant_folder_goes_through_the_pipeline() {
    let dir = tempfile::tempdir().expect("tempdir");
    let variants = dir.path().join("variants");
    std::fs::create_dir(&variants).expect("mkdir");
    // Names sort before and after `default`, so that default.glb first is the loader's doing.
    let sets: [(&str, &[&str]); 5] = [
        ("a_low.glb", &["floors=3"]),
        ("default.glb", &[]),
        ("v_tall.glb", &["floors=6", "roof=flat"]),
        ("v_deep.glb", &["shops=false", "depth=1"]),
        ("z_wide.glb", &["bay=4", "balcony_pct=90"]),
    ];
    for (name, params) in sets {
        derive(RULES, params, &variants.join(name));
    }
    let out = dir.path().join("out");
    let o =
        gallery(s(&variants), &out, &["--clusters", "3", "--res", "128", "--views", "8x2", "--thumb-res", "120", "-q"]);
    assert_ok(&o);
    for name in OUTPUTS {
        assert!(out.join(name).is_file(), "{name}");
    }
    let (header, rows) = read_csv(&out);
    assert_eq!(rows.len(), 5, "5 rows besides the header");
    assert_eq!(header[1], "start_shape");
    let files: Vec<&str> = rows.iter().map(|r| r[1].as_str()).collect();
    assert_eq!(files[0], "default.glb", "{files:?}");
    let all: BTreeSet<&str> = files.iter().copied().collect();
    assert_eq!(all, sets.iter().map(|(n, _)| *n).collect::<BTreeSet<_>>());
    // derive writes extras {"params": {...}}: every attribute becomes a column.
    for name in ["floors", "bay", "roof", "shops", "stone", "balcony_pct", "depth", "awning", "width"] {
        assert!(header.iter().any(|h| h == name), "param column {name} from the extras: {header:?}");
    }
    let col = |name: &str| header.iter().position(|h| h == name).expect(name);
    let row = |file: &str| rows.iter().find(|r| r[1] == file).expect(file);
    assert_eq!(row("v_tall.glb")[col("roof")], "flat");
    assert_eq!(row("v_deep.glb")[col("shops")], "false");
    assert_eq!(row("default.glb")[col("roof")], "mansard");
    assert_eq!(row("a_low.glb")[col("floors")].parse::<f64>().ok(), Some(3.0));
    let json = read_json(&out);
    assert_eq!(json["samples"], 5);
    assert_eq!(json["clusters"].as_array().expect("clusters").len(), 3);
    assert!(stdout(&o).contains("5 models analysed"), "{}", stdout(&o));
}

#[test]
fn rule_file_with_a_syntax_error_is_bad_input() {
    let dir = tempfile::tempdir().expect("tempdir");
    let rules = dir.path().join("broken.cga");
    std::fs::write(&rules, "attr a = 1\nLot --> extrude(10 Mass\n").expect("write rules");
    let out = dir.path().join("out");
    let o = gallery(s(&rules), &out, &SMALL);
    assert_bad_input(&o, &["broken.cga:2:20"]);
    assert_nothing_written(&out);
}

/// Checked before any analysis: the default model is what the best view is chosen on.
#[test]
fn rule_set_whose_default_model_has_no_faces_is_bad_input() {
    let dir = tempfile::tempdir().expect("tempdir");
    let rules = dir.path().join("empty.cga");
    std::fs::write(&rules, "@Range(1, 5)\nattr h = 2\n\n@StartShape(RectM)\n@StartRule\nLot --> NIL\n").expect("rules");
    let out = dir.path().join("out");
    let o = gallery(s(&rules), &out, &SMALL);
    assert_bad_input(&o, &["empty.cga", "default model", "no faces"]);
    assert!(!stderr(&o).contains("inconsistent"), "it fails at the start, not in the report:\n{}", stderr(&o));
    assert_nothing_written(&out);
}

#[test]
fn empty_variant_folder_is_bad_input() {
    let dir = tempfile::tempdir().expect("tempdir");
    let variants = dir.path().join("empty");
    std::fs::create_dir(&variants).expect("mkdir");
    std::fs::write(variants.join("notes.txt"), "not a model").expect("write");
    let out = dir.path().join("out");
    let o = gallery(s(&variants), &out, &SMALL);
    assert_bad_input(&o, &["empty", "no .glb or .gltf"]);
    assert_nothing_written(&out);
}

#[test]
fn unknown_param_is_bad_input() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("out");
    let mut flags = SMALL.to_vec();
    flags.extend(["--param", "nope=1"]);
    let o = gallery(RULES, &out, &flags);
    assert_bad_input(&o, &["nope", "floors"]);
    assert_nothing_written(&out);
    // A known parameter with a value of the wrong kind, and a pin without `=`.
    for pin in ["floors=many", "floors"] {
        let o = gallery(RULES, &out, &["--param", pin, "-q"]);
        assert_bad_input(&o, &["floors"]);
        assert_nothing_written(&out);
    }
}

#[test]
fn bad_views_are_bad_input() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("out");
    // 65536x65536 wraps a u32 product to 0: it must be refused, not allocated.
    for views in ["0x3", "8x0", "8", "65536x65536"] {
        let o = gallery(RULES, &out, &["--samples", "4", "--views", views, "-q"]);
        assert_bad_input(&o, &["--views"]);
        assert_nothing_written(&out);
    }
}

#[test]
fn unwritable_output_folder_is_bad_input() {
    let dir = tempfile::tempdir().expect("tempdir");
    let file = dir.path().join("plain-file");
    std::fs::write(&file, "keep me").expect("write");
    let out = file.join("out");
    let o = gallery(RULES, &out, &SMALL);
    assert_bad_input(&o, &["plain-file"]);
    assert_eq!(std::fs::read_to_string(&file).expect("file"), "keep me");

    // A folder in the place of one report file: refused before anything is written or replaced.
    let out = dir.path().join("blocked");
    std::fs::create_dir_all(out.join("gallery.json")).expect("mkdir");
    let o = gallery(RULES, &out, &SMALL);
    assert_bad_input(&o, &["gallery.json"]);
    let left: Vec<_> = std::fs::read_dir(&out).expect("read out").map(|e| e.expect("entry").file_name()).collect();
    assert_eq!(left, ["gallery.json"], "files written beside the folder in the way");
    assert!(std::fs::read_dir(out.join("gallery.json")).expect("read").next().is_none());
}

/// Exit 0, a note, one cluster, no ring, every row the same vector.
fn assert_gallery_of_one(o: &Output, out: &Path, rows_expected: usize) {
    assert_ok(o);
    let err = stderr(o);
    assert!(err.contains("note:") && err.contains("one model"), "a note on stderr:\n{err}");
    for name in OUTPUTS {
        assert!(out.join(name).is_file(), "{name}");
    }
    let json = read_json(out);
    let clusters = json["clusters"].as_array().expect("clusters");
    assert_eq!(clusters.len(), 1, "{clusters:?}");
    assert_eq!(clusters[0]["size"].as_u64(), Some(rows_expected as u64));
    assert_eq!(clusters[0]["representative"], 0);
    assert_eq!(json["order"].as_array().expect("order").len(), 0);
    let (header, rows) = read_csv(out);
    assert_eq!(rows.len(), rows_expected);
    let first = vector(&header, &rows[0]);
    let cluster_col = header.iter().position(|h| h == "cluster").expect("cluster");
    for (i, row) in rows.iter().enumerate() {
        assert_eq!(vector(&header, row), first, "row {i} differs from the default");
        assert_eq!(row[cluster_col], "0");
    }
    assert!(stdout(o).contains("1 clusters"), "{}", stdout(o));
}

#[test]
fn folder_with_one_variant_is_a_gallery_of_one() {
    let dir = tempfile::tempdir().expect("tempdir");
    let variants = dir.path().join("one");
    std::fs::create_dir(&variants).expect("mkdir");
    derive(RULES, &["floors=5"], &variants.join("only.glb"));
    let out = dir.path().join("out");
    let o =
        gallery(s(&variants), &out, &["--clusters", "3", "--res", "128", "--views", "8x2", "--thumb-res", "120", "-q"]);
    assert_gallery_of_one(&o, &out, 1);
    let (_, rows) = read_csv(&out);
    assert_eq!(rows[0][1], "only.glb");
}

#[test]
fn rule_set_without_ranges_is_a_gallery_of_one() {
    let dir = tempfile::tempdir().expect("tempdir");
    let rules: PathBuf = dir.path().join("block.cga");
    std::fs::write(&rules, "Lot --> extrude(10) Mass\n").expect("write rules");
    let out = dir.path().join("out");
    let o = gallery(
        s(&rules),
        &out,
        &["--samples", "5", "--clusters", "3", "--res", "128", "--views", "8x2", "--thumb-res", "120", "-q"],
    );
    assert_gallery_of_one(&o, &out, 6);
}

#[test]
fn descriptors_add_columns_record_their_weights_and_match_attrs() {
    let crowns = concat!(env!("CARGO_MANIFEST_DIR"), "/rules/crowns.cga");
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("out");
    let mut flags = SMALL.to_vec();
    flags.extend(["--descriptors", "default"]);
    assert_ok(&gallery(crowns, &out, &flags));
    let (header, rows) = read_csv(&out);
    let a8 = header.iter().position(|h| h == "a8").expect("a8 column");
    let k = header.len() - a8 - 1;
    let names: Vec<String> = (1..=k).map(|j| format!("d{j}")).collect();
    assert_eq!(header[a8 + 1..], names[..], "d1..dk follow a8");
    assert!(k > 0);
    for row in &rows {
        for d in &row[a8 + 1..] {
            let v: f64 = d.parse().expect("a number");
            assert!((0.0..=1.0).contains(&v), "descriptor {v}");
        }
    }
    let json = read_json(&out);
    assert_eq!(json["descriptors"]["set"], "default");
    assert_eq!(json["descriptors"]["names"].as_array().expect("names").len(), k);
    let weights = json["descriptors"]["weights"].as_array().expect("weights");
    assert_eq!(weights.len(), 8 + k);
    assert_eq!(weights[0].as_f64(), Some(0.1), "the paper's weights come first");
    for cluster in json["clusters"].as_array().expect("clusters") {
        assert_eq!(cluster["center"].as_array().expect("center").len(), 8 + k);
    }

    // The default model's descriptors from `thumbgal attrs`, from the gallery's best view.
    let view = format!("{},{}", json["best_view"]["azimuth"], json["best_view"]["elevation"]);
    let seed = splitmix64(0).to_string();
    let o = thumbgal(&[
        "attrs",
        crowns,
        "--seed",
        &seed,
        "--view",
        &view,
        "--res",
        "128",
        "--descriptors",
        "default",
        "--json",
    ]);
    assert_ok(&o);
    let attrs: serde_json::Value = serde_json::from_slice(&o.stdout).expect("attrs json");
    let values = attrs["descriptors"]["values"].as_array().expect("values");
    assert_eq!(values.len(), k);
    for (j, (a, c)) in values.iter().zip(&rows[0][a8 + 1..]).enumerate() {
        let (a, c) = (a.as_f64().expect("number"), c.parse::<f64>().expect("number"));
        assert!((a - c).abs() <= 1e-6, "d{}: attrs {a} vs samples.csv {c}", j + 1);
    }

    // Without the flag: no descriptor columns, and the record says so.
    let plain = dir.path().join("plain");
    assert_ok(&gallery(crowns, &plain, &SMALL));
    let (header, _) = read_csv(&plain);
    assert_eq!(header.last().map(String::as_str), Some("a8"));
    assert_eq!(read_json(&plain)["descriptors"]["set"], "none");

    let o = gallery(crowns, &dir.path().join("bad"), &["--descriptors", "zernikes", "-q"]);
    assert_bad_input(&o, &["zernikes", "contour"]);

    // The Zernike basis table grows with R²: past the device's binding limit it is the user's
    // resolution that is refused, before any GPU work.
    let huge = dir.path().join("huge");
    let o = gallery(crowns, &huge, &["--descriptors", "zernike", "--res", "4096", "-q"]);
    assert_bad_input(&o, &["Zernike", "maxStorageBufferRange", "at most"]);
    assert_nothing_written(&huge);
}
