//! `thumbgal study [RULES.cga]`: how much a rule set's gallery depends on the seed and on N.
//!
//! Every seed draws its own sample set (the first N samples of a seed are the N-sample set of
//! that seed, so each seed is analysed once at the largest N); a held-out set drawn with its own
//! seed is analysed once. Per N it reports:
//! - stability: every seed's clustering assigns the held-out set to its nearest centres; the
//!   adjusted Rand index of each pair of those partitions, and the held-out cost (mean d² to
//!   the nearest centre);
//! - influence: the spread across seeds of every parameter's `total` index (how the estimator's
//!   error shrinks with N);
//! - coverage, uniform against adaptive sampling at the same N: the 95th percentile of a
//!   held-out sample's distance to the nearest drawn sample, and how many of the K clusters of
//!   the held-out set (clustered on its own) hold at least one drawn sample.
//!
//! Seeds that differ only in low bits share samples (sample i of seed s has the seed
//! splitmix64(s ⊕ i), so seeds 1 and 2 draw nearly the same models in another order); the
//! record counts the samples each pair shares.

use std::collections::HashSet;
use std::time::Instant;

use serde_json::json;

use super::{bad_input, sample_error, GpuArgs, ResolutionArgs, RestartArgs};
use crate::analysis::adaptive::sample_adaptively;
use crate::analysis::bestview::find_best_view;
use crate::analysis::camera::Viewpoint;
use crate::analysis::sampling::{analyze_samples, splitmix64, CancelToken, ReducePath, SampleSource};
use crate::gpu::AttributeEngine;
use crate::stats::cluster::{cluster, KMeansConfig, Vector, CLUSTER_WEIGHTS};
use crate::stats::influence::sample_influence;
use crate::stats::study::{adjusted_rand_index, assign_nearest, held_out_cost, nearest_drawn_distances, percentile};

#[derive(clap::Args, Debug)]
pub struct StudyArgs {
    /// A rule file (.cga).
    #[arg(default_value = "rules/petronas.cga")]
    pub rules: std::path::PathBuf,
    /// Start shape of every sample: a built-in name or a file of your own (FILE.obj, FILE.geojson).
    #[arg(long, value_name = "NAME|FILE")]
    pub start: Option<String>,
    #[command(flatten)]
    pub rule_file: crate::cli::RuleFileArgs,
    /// Sample counts N (besides the default model) to study, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "50,200,800", value_parser = clap::value_parser!(u64).range(1..=1_000_000))]
    pub samples: Vec<u64>,
    /// Sampling seeds, comma-separated (at least two); each also seeds its clustering.
    #[arg(long, value_delimiter = ',', default_value = "1,2,3")]
    pub seeds: Vec<u64>,
    /// Held-out samples besides the default model.
    #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u64).range(1..=1_000_000))]
    pub held_out: u64,
    /// Seed of the held-out set (far from small seeds, so it shares no sample with them).
    #[arg(long, default_value_t = 1 << 40)]
    pub held_out_seed: u64,
    /// Number of clusters K.
    #[arg(long, default_value_t = 14, value_parser = clap::value_parser!(u64).range(1..=1000))]
    pub clusters: u64,
    #[command(flatten)]
    pub restarts: RestartArgs,
    #[command(flatten)]
    pub resolution: ResolutionArgs,
    /// Print the JSON record only.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub gpu: GpuArgs,
}

/// The cluster vectors of every sample of `source`.
fn vectors_of(
    engine: &mut AttributeEngine,
    source: &SampleSource,
    viewpoint: Viewpoint,
    resolution: u32,
) -> anyhow::Result<Vec<Vector>> {
    let analysis =
        analyze_samples(engine, source, viewpoint, resolution, ReducePath::Gpu, &|_| {}).map_err(sample_error)?;
    Ok(analysis.vectors.iter().map(|v| v.0).collect())
}

/// Sample seeds of samples 1..=n of `seed` (sample 0, the default, is shared by every seed).
fn sample_seeds(seed: u64, n: u64) -> HashSet<u64> {
    (1..=n).map(|i| splitmix64(seed ^ i)).collect()
}

pub fn run(args: &StudyArgs) -> anyhow::Result<()> {
    let seeds = args.seeds.clone();
    let mut unique = seeds.clone();
    unique.sort_unstable();
    unique.dedup();
    if unique.len() < 2 || unique.len() != seeds.len() {
        return Err(bad_input("--seeds needs at least two seeds, all different"));
    }
    let mut sizes = args.samples.clone();
    sizes.sort_unstable();
    sizes.dedup();
    let largest = *sizes.last().ok_or_else(|| bad_input("--samples needs at least one sample count"))?;
    let rules = || args.rule_file.load(&args.rules, args.start.as_deref());
    let resolution = args.resolution.res;
    let mut engine = args.gpu.open()?;

    let held_out_source =
        SampleSource::from_rules(rules()?, args.held_out as usize, args.held_out_seed, &[]).map_err(sample_error)?;
    let default_mesh = held_out_source.prepare(&[0]).map_err(sample_error)?.pop();
    let default_mesh = default_mesh.ok_or_else(|| bad_input("no default model"))?;
    let (best, _) = find_best_view(&mut engine, &default_mesh, 32, 4, resolution)?;
    let viewpoint = best.best().viewpoint;
    let held_out = vectors_of(&mut engine, &held_out_source, viewpoint, resolution)?;

    let mut drawn: Vec<Vec<Vector>> = Vec::new();
    let mut sources = Vec::new();
    for &seed in &seeds {
        let source = SampleSource::from_rules(rules()?, largest as usize, seed, &[]).map_err(sample_error)?;
        drawn.push(vectors_of(&mut engine, &source, viewpoint, resolution)?);
        sources.push(source);
    }

    let weights = &CLUSTER_WEIGHTS;
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    let mut stability = Vec::new();
    for &n in &sizes {
        let mut partitions = Vec::new();
        let mut costs = Vec::new();
        let mut inertias = Vec::new();
        let mut cluster_ms = Vec::new();
        let mut restarts_made = Vec::new();
        for (vectors, &seed) in drawn.iter().zip(&seeds) {
            let config = KMeansConfig {
                k: args.clusters as usize,
                restarts: args.restarts.restarts as usize,
                max_restarts: args.restarts.max_restarts.map(|m| m as usize),
                seed,
                ..KMeansConfig::default()
            };
            let t = Instant::now();
            let clustering = cluster(&vectors[..=n as usize], &config);
            cluster_ms.push(t.elapsed().as_secs_f64() * 1e3);
            restarts_made.push(clustering.restart_inertias.len());
            partitions.push(assign_nearest(&held_out, &clustering.centers, weights).0);
            costs.push(held_out_cost(&held_out, &clustering.centers, weights));
            inertias.push(clustering.inertia / (n + 1) as f64);
        }
        let mut pairs = Vec::new();
        for a in 0..seeds.len() {
            for b in a + 1..seeds.len() {
                let shared = sample_seeds(seeds[a], n).intersection(&sample_seeds(seeds[b], n)).count();
                pairs.push(json!({
                    "seeds": [seeds[a], seeds[b]],
                    "ari": adjusted_rand_index(&partitions[a], &partitions[b]),
                    "shared_samples": shared,
                }));
            }
        }
        let aris: Vec<f64> = pairs.iter().filter_map(|p| p["ari"].as_f64()).collect();
        stability.push(json!({
            "samples": n,
            "ari_mean": mean(&aris),
            "ari_min": aris.iter().copied().fold(f64::INFINITY, f64::min),
            "pairs": pairs,
            "held_out_cost": costs,
            "held_out_cost_mean": mean(&costs),
            "inertia_per_sample": inertias,
            "cluster_ms": cluster_ms,
            "restarts_made": restarts_made,
        }));
    }

    let std_dev = |v: &[f64]| {
        let m = mean(v);
        (v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (v.len().max(2) - 1) as f64).sqrt()
    };

    let mut influence = Vec::new();
    for &n in &sizes {
        let per_seed: Vec<Vec<(String, f64)>> = sources
            .iter()
            .zip(&drawn)
            .map(|(source, vectors)| {
                let mut entries: Vec<(String, f64)> = sample_influence(source, vectors, 1..n as usize + 1)
                    .into_iter()
                    .map(|e| (e.param, e.total))
                    .collect();
                entries.sort_by(|a, b| a.0.cmp(&b.0));
                entries
            })
            .collect();
        let params: Vec<serde_json::Value> = (0..per_seed[0].len())
            .map(|p| {
                let totals: Vec<f64> = per_seed.iter().map(|e| e[p].1).collect();
                json!({ "param": per_seed[0][p].0, "mean": mean(&totals), "std": std_dev(&totals), "totals": totals })
            })
            .collect();
        let max_std = params.iter().filter_map(|p| p["std"].as_f64()).fold(0.0, f64::max);
        influence.push(json!({ "samples": n, "max_std": max_std, "params": params }));
    }

    let reference = cluster(
        &held_out,
        &KMeansConfig {
            k: args.clusters as usize,
            restarts: args.restarts.restarts as usize,
            max_restarts: args.restarts.max_restarts.map(|m| m as usize),
            seed: args.held_out_seed,
            ..KMeansConfig::default()
        },
    );
    let measure = |vectors: &[Vector]| {
        let p95 = percentile(&nearest_drawn_distances(&held_out, vectors, weights), 95.0);
        let mut hit: Vec<usize> = assign_nearest(vectors, &reference.centers, weights).0;
        hit.sort_unstable();
        hit.dedup();
        (p95, hit.len())
    };
    let mut coverage = Vec::new();
    for &n in &sizes {
        let (mut uniform, mut adaptive) = (Vec::new(), Vec::new());
        let (mut adaptive_ms, mut screening_ms, mut candidates) = (Vec::new(), Vec::new(), Vec::new());
        for (vectors, &seed) in drawn.iter().zip(&seeds) {
            uniform.push(measure(&vectors[..=n as usize]));
            let mut source = SampleSource::from_rules(rules()?, n as usize, seed, &[]).map_err(sample_error)?;
            let t = Instant::now();
            let (analysis, screening) = sample_adaptively(
                &mut engine,
                &mut source,
                seed,
                viewpoint,
                resolution,
                &|_| {},
                &CancelToken::default(),
                None,
            )
            .map_err(sample_error)?;
            adaptive_ms.push(t.elapsed().as_secs_f64() * 1e3);
            screening_ms.push(screening.screening_ms);
            candidates.push(screening.candidates);
            let vectors: Vec<Vector> = analysis.vectors.iter().map(|v| v.0).collect();
            adaptive.push(measure(&vectors));
        }
        let p95 = |m: &[(f64, usize)]| m.iter().map(|x| x.0).collect::<Vec<f64>>();
        let hits = |m: &[(f64, usize)]| m.iter().map(|x| x.1).collect::<Vec<usize>>();
        let (u, a) = (mean(&p95(&uniform)), mean(&p95(&adaptive)));
        coverage.push(json!({
            "samples": n,
            "uniform": { "p95_distance": p95(&uniform), "clusters_hit": hits(&uniform) },
            "adaptive": { "p95_distance": p95(&adaptive), "clusters_hit": hits(&adaptive) },
            "p95_uniform_mean": u,
            "p95_adaptive_mean": a,
            "p95_improvement": 1.0 - a / u,
            "reference_clusters": reference.k(),
            "adaptive_ms": adaptive_ms,
            "screening_ms": screening_ms,
            "candidates_derived": candidates,
        }));
    }

    let record = json!({
        "source": args.rules.display().to_string(),
        "device": engine.context().info.name,
        "resolution": resolution,
        "clusters": args.clusters,
        "restarts": args.restarts.restarts,
        "max_restarts": args.restarts.max_restarts,
        "seeds": seeds,
        "held_out": { "seed": args.held_out_seed, "samples": held_out.len() },
        "stability": stability,
        "influence": influence,
        "coverage": coverage,
    });
    if args.json {
        println!("{}", serde_json::to_string_pretty(&record)?);
        return Ok(());
    }
    println!(
        "{} at {resolution}², K = {}, restarts {} (at most {}), seeds {:?}, {} held-out samples (seed {}):",
        args.rules.display(),
        args.clusters,
        args.restarts.restarts,
        args.restarts.max_restarts.map_or_else(|| "the default for N".to_owned(), |m| m.to_string()),
        seeds,
        held_out.len(),
        args.held_out_seed
    );
    println!(
        "  {:>8}  {:>9}  {:>8}  {:>14}  {:>18}  {:>10}",
        "samples", "ARI mean", "ARI min", "held-out cost", "cluster ms", "restarts"
    );
    for s in &stability {
        let ms: Vec<String> = s["cluster_ms"]
            .as_array()
            .into_iter()
            .flatten()
            .map(|v| format!("{:.1}", v.as_f64().unwrap_or(0.0)))
            .collect();
        let restarts: Vec<String> =
            s["restarts_made"].as_array().into_iter().flatten().map(|v| v.to_string()).collect();
        println!(
            "  {:>8}  {:>9.3}  {:>8.3}  {:>14.6}  {:>18}  {:>10}",
            s["samples"].as_u64().unwrap_or(0),
            s["ari_mean"].as_f64().unwrap_or(f64::NAN),
            s["ari_min"].as_f64().unwrap_or(f64::NAN),
            s["held_out_cost_mean"].as_f64().unwrap_or(f64::NAN),
            ms.join("/"),
            restarts.join("/")
        );
    }
    println!("  influence (total index across seeds): largest standard deviation over the parameters");
    for s in &influence {
        println!("  {:>8}  {:>9.4}", s["samples"].as_u64().unwrap_or(0), s["max_std"].as_f64().unwrap_or(f64::NAN));
    }
    println!(
        "  coverage: 95th percentile of the held-out distance to the nearest drawn sample, and reference clusters hit"
    );
    println!(
        "  {:>8}  {:>10}  {:>10}  {:>12}  {:>12}  {:>12}",
        "samples", "uniform", "adaptive", "improvement", "hit uniform", "hit adaptive"
    );
    for c in &coverage {
        let hits = |m: &serde_json::Value| -> String {
            m["clusters_hit"].as_array().into_iter().flatten().map(|v| v.to_string()).collect::<Vec<_>>().join("/")
        };
        println!(
            "  {:>8}  {:>10.4}  {:>10.4}  {:>11.1}%  {:>12}  {:>12}",
            c["samples"].as_u64().unwrap_or(0),
            c["p95_uniform_mean"].as_f64().unwrap_or(f64::NAN),
            c["p95_adaptive_mean"].as_f64().unwrap_or(f64::NAN),
            100.0 * c["p95_improvement"].as_f64().unwrap_or(f64::NAN),
            hits(&c["uniform"]),
            hits(&c["adaptive"])
        );
    }
    Ok(())
}
