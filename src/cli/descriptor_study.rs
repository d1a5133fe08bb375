//! `thumbgal descriptor-study [RULES.cga] --class PARAM`: which shape descriptors let k-means find
//! a parameter the eight attributes cannot see (BENCHMARKS.md §12).
//!
//! Every seed draws N samples; every descriptor set analyses them on the GPU from the default
//! model's best view. The samples are clustered into as many clusters as `PARAM` has values
//! (8 + k dimensions, the set's weights with the descriptor weights scaled by each `--scales`
//! factor), and the partition is compared with the classes `PARAM` defines: the adjusted Rand
//! index, 1 for the classes themselves, about 0 for a partition unrelated to them. The cost is
//! the descriptor pass's GPU time per layer (timestamps), beside the attribute reduction's.

use std::collections::BTreeSet;

use serde_json::json;

use super::{bad_input, sample_error, GpuArgs, ResolutionArgs, RestartArgs};
use crate::analysis::bestview::find_best_view;
use crate::analysis::descriptors::ShapeDescriptors;
use crate::analysis::sampling::{analyze_samples, ReducePath, SampleSource};
use crate::grammar::{ParamKind, ParamSpec};
use crate::stats::cluster::{KMeansConfig, DIMENSIONS};
use crate::stats::space::{cluster_and_project, descriptor_weights};
use crate::stats::study::adjusted_rand_index;

#[derive(clap::Args, Debug)]
pub struct DescriptorStudyArgs {
    /// A rule file (.cga).
    #[arg(default_value = "rules/crowns.cga")]
    pub rules: std::path::PathBuf,
    /// Start shape of every sample: a built-in name or a file of your own (FILE.obj, FILE.geojson).
    #[arg(long, value_name = "NAME|FILE")]
    pub start: Option<String>,
    #[command(flatten)]
    pub rule_file: crate::cli::RuleFileArgs,
    /// The parameter whose values are the classes: an enum, or an integer with at most 16 values.
    #[arg(long, default_value = "roofline")]
    pub class: String,
    /// Samples per seed besides the default model.
    #[arg(long, default_value_t = 400, value_parser = clap::value_parser!(u64).range(1..=1_000_000))]
    pub samples: u64,
    /// Sampling seeds, comma-separated; each also seeds its clustering.
    #[arg(long, value_delimiter = ',', default_value = "1,2,3")]
    pub seeds: Vec<u64>,
    /// Descriptor sets to compare, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "none,zernike,contour,colour,default,all")]
    pub sets: Vec<String>,
    /// Factors on the descriptors' clustering weights, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "1")]
    pub scales: Vec<f32>,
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

/// Most values an integer `--class` parameter may have: each value is a class and a cluster,
/// and beyond a handful the partition measures how finely k-means cuts the samples rather
/// than whether the descriptors see the parameter.
const MAX_CLASSES: f64 = 16.0;

/// The classes are the parameter's values: an enum's, or an integer range's when it has at
/// most [`MAX_CLASSES`]. A continuous parameter gives every sample a class of its own (and an
/// adjusted Rand index of 1 for any partition into that many clusters), so it is refused.
fn check_class_parameter(param: &ParamSpec) -> Result<(), String> {
    match &param.kind {
        ParamKind::Enum { .. } => Ok(()),
        ParamKind::Numeric { integer: false, min, max } => Err(format!(
            "--class {}: a continuous parameter (@Range({min}, {max})) gives every sample a class of its own; name an enum parameter, or an integer one with at most {MAX_CLASSES} values",
            param.name
        )),
        ParamKind::Numeric { integer: true, min, max } if max - min + 1.0 > MAX_CLASSES => Err(format!(
            "--class {}: an integer parameter with {} values (@Range({min}, {max})); a class study needs at most {MAX_CLASSES}",
            param.name,
            max - min + 1.0
        )),
        ParamKind::Numeric { integer: true, .. } => Ok(()),
    }
}

pub fn run(args: &DescriptorStudyArgs) -> anyhow::Result<()> {
    let sets: Vec<ShapeDescriptors> =
        args.sets.iter().map(|s| s.parse::<ShapeDescriptors>().map_err(bad_input)).collect::<anyhow::Result<_>>()?;
    if sets.is_empty() || args.seeds.is_empty() {
        return Err(bad_input("--sets and --seeds need at least one value each"));
    }
    if let Some(s) = args.scales.iter().find(|s| !s.is_finite() || **s < 0.0) {
        return Err(bad_input(format!("--scales {s}: expected a non-negative factor")));
    }
    let rules = std::sync::Arc::new(args.rule_file.load(&args.rules, args.start.as_deref())?);
    let class_index = rules
        .params()
        .iter()
        .position(|p| p.name == args.class)
        .ok_or_else(|| bad_input(format!("{}: no parameter `{}`", args.rules.display(), args.class)))?;
    check_class_parameter(&rules.params()[class_index])
        .map_err(|e| bad_input(format!("{}: {e}", args.rules.display())))?;
    let res = args.resolution.res;
    let sources: Vec<SampleSource> = args
        .seeds
        .iter()
        .map(|&seed| SampleSource::from_rules(rules.clone(), args.samples as usize, seed, &[]).map_err(sample_error))
        .collect::<anyhow::Result<_>>()?;
    let labels: Vec<Vec<usize>> = sources
        .iter()
        .map(|source| {
            let values: Vec<String> = (0..source.len()).map(|i| source.describe(i).1[class_index].clone()).collect();
            let classes: Vec<&String> = values.iter().collect::<BTreeSet<_>>().into_iter().collect();
            values.iter().map(|v| classes.iter().position(|c| *c == v).unwrap_or(0)).collect()
        })
        .collect();

    let mut rows = Vec::new();
    let mut strategy = None;
    for &set in &sets {
        let mut engine = args.gpu.open_with(set)?;
        strategy = Some(engine.strategy());
        let mut per_scale: Vec<Vec<f64>> = vec![Vec::new(); args.scales.len()];
        let (mut layers, mut descriptor_ms, mut reduce_ms) = (0usize, 0.0f64, 0.0f64);
        for ((source, labels), &seed) in sources.iter().zip(&labels).zip(&args.seeds) {
            let default_mesh =
                source.prepare(&[0]).map_err(sample_error)?.pop().ok_or_else(|| bad_input("no samples"))?;
            let viewpoint = find_best_view(&mut engine, &default_mesh, 32, 4, res)?.0.best().viewpoint;
            let analysis =
                analyze_samples(&mut engine, source, viewpoint, res, ReducePath::Gpu, &|_| {}).map_err(sample_error)?;
            layers += analysis.vectors.len();
            descriptor_ms += analysis.timings.gpu.descriptors_ms;
            reduce_ms += analysis.timings.gpu.reduce_ms + analysis.timings.gpu.finalize_ms;
            let k = labels.iter().collect::<BTreeSet<_>>().len();
            for (scale, aris) in args.scales.iter().zip(&mut per_scale) {
                let mut weights = descriptor_weights(set);
                for w in &mut weights[DIMENSIONS..] {
                    *w *= scale;
                }
                let config = KMeansConfig {
                    k,
                    seed,
                    restarts: args.restarts.restarts as usize,
                    max_restarts: args.restarts.max_restarts.map(|m| m as usize),
                    ..KMeansConfig::default()
                };
                let (clustering, _) =
                    cluster_and_project(&analysis.vectors, &analysis.descriptors, set, &weights, &config);
                aris.push(adjusted_rand_index(&clustering.assignment, labels));
            }
        }
        for (scale, aris) in args.scales.iter().zip(&per_scale) {
            let mean = aris.iter().sum::<f64>() / aris.len() as f64;
            rows.push(json!({
                "set": set,
                "floats": set.floats(),
                "scale": scale,
                "ari_mean": mean,
                "ari_per_seed": aris,
                "descriptor_ms_per_layer": descriptor_ms / layers.max(1) as f64,
                "reduce_ms_per_layer": reduce_ms / layers.max(1) as f64,
            }));
        }
    }
    let record = json!({
        "source": args.rules.display().to_string(),
        "class": args.class,
        "samples_per_seed": args.samples + 1,
        "seeds": args.seeds,
        "resolution": res,
        "strategy": strategy,
        "rows": rows,
    });
    if args.json {
        println!("{}", serde_json::to_string_pretty(&record)?);
        return Ok(());
    }
    println!(
        "{}: {} classes of `{}`, {} samples × {} seeds at {res}²",
        args.rules.display(),
        labels[0].iter().collect::<BTreeSet<_>>().len(),
        args.class,
        args.samples + 1,
        args.seeds.len()
    );
    println!(
        "{:<9} {:>6} {:>6} {:>9}  {:<24} {:>14} {:>12}",
        "set", "floats", "scale", "ARI", "per seed", "descr ms/layer", "reduce ms/layer"
    );
    for row in &rows {
        let per_seed: Vec<String> = row["ari_per_seed"]
            .as_array()
            .into_iter()
            .flatten()
            .map(|a| format!("{:.2}", a.as_f64().unwrap_or(0.0)))
            .collect();
        println!(
            "{:<9} {:>6} {:>6} {:>9.3}  {:<24} {:>14.4} {:>12.4}",
            row["set"].as_str().unwrap_or(""),
            row["floats"],
            row["scale"],
            row["ari_mean"].as_f64().unwrap_or(0.0),
            per_seed.join(" "),
            row["descriptor_ms_per_layer"].as_f64().unwrap_or(0.0),
            row["reduce_ms_per_layer"].as_f64().unwrap_or(0.0),
        );
    }
    Ok(())
}
