//! Parameter influence and adaptive sampling: the estimator against known indices (its error
//! shrinks with N; a parameter nothing reads is near 0), `influence` in gallery.json for a rule
//! set with a parameter nothing reads, and `--sampling adaptive`: deterministic for a seed, the
//! same N, its first half the uniform samples, refused for variant folders and by the explorer.
//! Gallery runs go through the binary on lavapipe at small sizes.

use std::path::Path;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use thumbgal::stats::cluster::{Vector, CLUSTER_WEIGHTS};
use thumbgal::stats::influence::{influence, Influence};

mod common;
use common::{stderr, thumbgal};

/// n samples of x1, x2, x3 ∈ U[0, 1] and c ∈ {"a", "b"}, with a1 = x1, a2 = x1 + x2,
/// a3 = x1/2 + c/2 (c = 0 or 1), the rest 0; x3 is never read. Known first-order indices:
/// a1: x1 1; a2: x1 ½, x2 ½; a3: Var(x1/2) = 1/48, Var(c/2) = 1/16, so x1 ¼ and c ¾.
fn synthetic(n: usize, seed: u64) -> (Vec<(String, Vec<String>)>, Vec<Vector>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut columns: Vec<(String, Vec<String>)> =
        ["x1", "x2", "x3", "c"].iter().map(|name| (name.to_string(), Vec::new())).collect();
    let mut vectors = Vec::new();
    for _ in 0..n {
        let (x1, x2, x3, c) = (rng.gen::<f32>(), rng.gen::<f32>(), rng.gen::<f32>(), rng.gen_bool(0.5));
        columns[0].1.push(x1.to_string());
        columns[1].1.push(x2.to_string());
        columns[2].1.push(x3.to_string());
        columns[3].1.push(if c { "b" } else { "a" }.to_string());
        let mut v = [0.0f32; 8];
        v[0] = x1;
        v[1] = x1 + x2;
        v[2] = 0.5 * x1 + if c { 0.5 } else { 0.0 };
        vectors.push(v);
    }
    (columns, vectors)
}

/// The known indices of `synthetic`, per parameter: (a1, a2, a3) and the weighted total.
fn known(param: &str) -> ([f64; 3], f64) {
    let w = CLUSTER_WEIGHTS.map(f64::from);
    let var = [1.0 / 12.0, 2.0 / 12.0, 1.0 / 48.0 + 1.0 / 16.0];
    let total_var = w[0] * var[0] + w[1] * var[1] + w[2] * var[2];
    let (s, explained) = match param {
        "x1" => ([1.0, 0.5, 0.25], w[0] / 12.0 + w[1] / 12.0 + w[2] / 48.0),
        "x2" => ([0.0, 0.5, 0.0], w[1] / 12.0),
        "c" => ([0.0, 0.0, 0.75], w[2] / 16.0),
        _ => ([0.0; 3], 0.0),
    };
    (s, explained / total_var)
}

/// Root-mean-square error of every estimated index (a1..a3 and total) over `trials` data sets.
fn rms_error(n: usize, trials: u64) -> f64 {
    let mut sum = 0.0;
    let mut count = 0;
    for trial in 0..trials {
        let (columns, vectors) = synthetic(n, 1000 * n as u64 + trial);
        for Influence { param, total, attributes } in influence(&columns, &vectors, &CLUSTER_WEIGHTS) {
            let (s, t) = known(&param);
            for j in 0..3 {
                sum += (attributes[j] - s[j]).powi(2);
            }
            sum += (total - t).powi(2);
            count += 4;
        }
    }
    (sum / count as f64).sqrt()
}

#[test]
fn the_estimator_recovers_known_indices_and_its_error_shrinks_with_n() {
    let errors: Vec<f64> = [100, 400, 1600].iter().map(|&n| rms_error(n, 20)).collect();
    assert!(errors[0] > errors[1] && errors[1] > errors[2], "error does not shrink: {errors:?}");
    assert!(errors[2] < 0.03, "error at N = 1600: {errors:?}");
    // Constant attributes have no variance to explain.
    let (columns, vectors) = synthetic(400, 7);
    for entry in influence(&columns, &vectors, &CLUSTER_WEIGHTS) {
        assert!(entry.attributes[3..].iter().all(|&s| s == 0.0), "{entry:?}");
    }
}

#[test]
fn a_parameter_nothing_reads_comes_out_near_zero() {
    // Averaged over data sets the bias correction leaves almost nothing; single estimates stay
    // within the estimator's noise (a standard deviation of about 0.04 per attribute at N = 100).
    for n in [100, 400] {
        let mut sum = 0.0;
        for trial in 0..20 {
            let (columns, vectors) = synthetic(n, 77 + trial);
            let all = influence(&columns, &vectors, &CLUSTER_WEIGHTS);
            let unread = all.iter().find(|e| e.param == "x3").expect("x3");
            assert!(unread.total < 0.05 && unread.attributes.iter().all(|&s| s < 0.15), "N = {n}: {unread:?}");
            sum += unread.total;
        }
        assert!(sum / 20.0 < 0.01, "N = {n}: mean total of the unread parameter {}", sum / 20.0);
    }
}

/// A rule set whose `unused` attribute is never read, `height` shapes the model and two start
/// shapes.
const UNREAD_RULES: &str = "\
@Range(2, 40)
attr height = 10
@Range(0, 100)
attr unused = 50
@Range(\"#aa3322\", \"#3355aa\")
attr colour = \"#aa3322\"
@StartShape(RectM, RectS)
@StartRule
Lot --> extrude(height) color(colour) Mass
";

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

fn gallery(rules: &Path, out: &Path, extra: &[&str]) -> serde_json::Value {
    let mut args =
        vec!["gallery", s(rules), "--out", s(out), "--res", "64", "--views", "8x1", "--thumb-res", "48", "-q"];
    args.extend_from_slice(extra);
    let o = thumbgal(&args);
    assert!(o.status.success(), "exit {:?}:\n{}", o.status.code(), stderr(&o));
    let text = std::fs::read_to_string(out.join("gallery.json")).expect("gallery.json");
    serde_json::from_str(&text).expect("gallery.json parses")
}

#[test]
fn gallery_json_records_the_influence_of_every_parameter() {
    let dir = tempfile::tempdir().expect("temp dir");
    let rules = dir.path().join("unread.cga");
    std::fs::write(&rules, UNREAD_RULES).expect("write rules");
    let record = gallery(&rules, &dir.path().join("out"), &["--samples", "300", "--clusters", "6"]);
    let entries = record["influence"].as_array().expect("influence is a list");
    let names: Vec<&str> = entries.iter().filter_map(|e| e["param"].as_str()).collect();
    let mut sorted_names = names.clone();
    sorted_names.sort_unstable();
    assert_eq!(sorted_names, ["colour", "height", "start_shape", "unused"]);
    let totals: Vec<f64> = entries.iter().filter_map(|e| e["total"].as_f64()).collect();
    assert!(totals.windows(2).all(|w| w[0] >= w[1]), "not sorted by total: {totals:?}");
    for e in entries {
        let attributes: Vec<f64> =
            e["attributes"].as_array().expect("attributes").iter().filter_map(|v| v.as_f64()).collect();
        assert_eq!(attributes.len(), 8, "{e}");
        assert!(attributes.iter().chain(e["total"].as_f64().iter()).all(|s| (0.0..=1.0).contains(s)), "{e}");
    }
    let entry = |name: &str| entries.iter().find(|e| e["param"] == name).expect(name);
    let unused = entry("unused");
    assert!(unused["total"].as_f64().expect("total") < 0.05, "{unused}");
    assert!(
        unused["attributes"].as_array().expect("attributes").iter().all(|s| s.as_f64().expect("index") < 0.08),
        "{unused}"
    );
    // The height shapes every attribute but a5 (one side class) and the terminals (one).
    assert!(entry("height")["total"].as_f64().expect("total") > 0.15, "{}", entry("height"));
    assert_eq!(record["sampling"], "uniform");
}

fn samples_csv(out: &Path) -> Vec<String> {
    std::fs::read_to_string(out.join("samples.csv")).expect("samples.csv").lines().map(str::to_owned).collect()
}

#[test]
fn adaptive_sampling_is_deterministic_and_keeps_n() {
    let rules = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/rules/paris.cga"));
    let dir = tempfile::tempdir().expect("temp dir");
    let run = |name: &str, extra: &[&str]| {
        let out = dir.path().join(name);
        let mut args = vec!["--samples", "60", "--clusters", "6"];
        args.extend_from_slice(extra);
        let record = gallery(rules, &out, &args);
        (record, samples_csv(&out))
    };
    let (first, first_csv) = run("a", &["--sampling", "adaptive", "--seed", "5"]);
    let (second, second_csv) = run("b", &["--sampling", "adaptive", "--seed", "5"]);
    let (other, other_csv) = run("c", &["--sampling", "adaptive", "--seed", "6"]);
    let (uniform, uniform_csv) = run("d", &["--seed", "5"]);
    assert_eq!(first["sampling"], "adaptive");
    assert_eq!(first_csv, second_csv, "same seed, other samples");
    for key in ["clusters", "order", "influence", "pca_points"] {
        assert_eq!(first[key], second[key], "{key} differs between identical runs");
    }
    assert_ne!(first_csv, other_csv, "another seed gave the same samples");
    assert_eq!(other["samples"], 61);
    // Header, default and 60 samples; the first 24 are the uniform ones (up to their cluster),
    // the rest are not.
    assert_eq!((first_csv.len(), uniform_csv.len()), (62, 62));
    assert_eq!(first["samples"], uniform["samples"]);
    let cluster_column = first_csv[0].split(',').position(|c| c == "cluster").expect("cluster column");
    let without_cluster = |rows: &[String]| -> Vec<String> {
        rows.iter()
            .map(|r| {
                r.split(',')
                    .enumerate()
                    .filter(|(i, _)| *i != cluster_column)
                    .map(|(_, f)| f)
                    .collect::<Vec<_>>()
                    .join(",")
            })
            .collect()
    };
    assert_eq!(without_cluster(&first_csv[..26]), without_cluster(&uniform_csv[..26]));
    assert_ne!(without_cluster(&first_csv[26..]), without_cluster(&uniform_csv[26..]));
}

#[test]
fn adaptive_sampling_of_a_variant_folder_is_bad_input() {
    let dir = tempfile::tempdir().expect("temp dir");
    let variants = dir.path().join("variants");
    std::fs::create_dir(&variants).expect("variant folder");
    let rules = concat!(env!("CARGO_MANIFEST_DIR"), "/rules/paris.cga");
    let o = thumbgal(&["derive", rules, "-o", s(&variants.join("default.glb"))]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = thumbgal(&["gallery", s(&variants), "--sampling", "adaptive", "--out", s(&dir.path().join("out")), "-q"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("adaptive"), "{}", stderr(&o));
    assert!(!dir.path().join("out").exists());
}

#[test]
fn the_explorer_refuses_adaptive_sampling() {
    let rules = concat!(env!("CARGO_MANIFEST_DIR"), "/rules/paris.cga");
    let o = thumbgal(&["explore", rules, "--sampling", "adaptive", "--port", "0"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("--sampling adaptive"), "{}", stderr(&o));
}
