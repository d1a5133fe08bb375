//! `thumbgal bench`: timing records of the analysis paths, as JSON for scripts and tables.
//!
//! Default (sampling) mode: N samples of a rule set derived, rendered from the default model's
//! best view and reduced along each `--reduce` path (gpu, cpu, raster-only), in one run on the
//! same samples, then clustered.
//!
//! `--views AxE` mode times the best-view pass of one model: the GPU path (raster + reductions +
//! finalize, vectors read back) against the CPU reference path (raster, every layer read back,
//! reductions on the CPU), in the same run on the same jobs.

use std::time::Instant;

use clap::ValueEnum;
use serde_json::json;

use super::{
    bad_input, bad_input_error, parse_views, sample_error, DescriptorArgs, GpuArgs, ModelArgs, ResolutionArgs,
};
use crate::analysis::attributes::{reference_vectors, Variant};
use crate::analysis::camera::viewpoint_grid;
use crate::analysis::descriptors::reference_descriptor_vectors;
use crate::analysis::sampling::{analyze_samples, ReducePath, SampleSource};
use crate::gpu::{Job, PassTimings, PreparedMesh, Readback};
use crate::stats::cluster::KMeansConfig;
use crate::stats::space::{cluster_and_project, descriptor_weights};

#[derive(clap::Args, Debug)]
pub struct BenchArgs {
    #[command(flatten)]
    pub model: ModelArgs,
    /// Time the best-view pass of the model over these viewpoints (AZIMUTHSxELEVATION_RINGS)
    /// instead of sampling.
    #[arg(long)]
    pub views: Option<String>,
    /// Random samples besides the default model (sampling mode).
    #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u64).range(1..=10_000_000))]
    pub samples: u64,
    /// Reduction paths to run on the same samples, comma-separated (sampling mode).
    #[arg(long, value_enum, value_delimiter = ',', default_value = "gpu")]
    pub reduce: Vec<ReducePath>,
    #[command(flatten)]
    pub resolution: ResolutionArgs,
    /// Timed repetitions of each path (the fastest is reported; one warm-up run precedes them).
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u32).range(1..=1000))]
    pub repeat: u32,
    /// Print the JSON record only.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub descriptors: DescriptorArgs,
    #[command(flatten)]
    pub gpu: GpuArgs,
}

#[derive(Clone, Copy, Default)]
struct PathTiming {
    wall_ms: f64,
    gpu: PassTimings,
    cpu_reduce_ms: f64,
    bytes_read_back: u64,
}

pub fn run(args: &BenchArgs) -> anyhow::Result<()> {
    match &args.views {
        Some(views) => run_bestview(args, views),
        None => run_sampling(args),
    }
}

/// Peak resident memory of this process so far, from /proc (0 where that is unavailable).
fn peak_host_bytes() -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines().find(|l| l.starts_with("VmHWM:")).and_then(|l| l.split_whitespace().nth(1)?.parse::<u64>().ok())
        })
        .map_or(0, |kib| kib * 1024)
}

fn run_sampling(args: &BenchArgs) -> anyhow::Result<()> {
    let path = &args.model.model;
    if path.extension().and_then(|e| e.to_str()) != Some("cga") {
        return Err(bad_input(format!(
            "{}: sampling mode needs a .cga rule file (or pass --views for a model)",
            path.display()
        )));
    }
    let rules = args.model.derivation.load_rules(path)?;
    let pins: Vec<(String, String)> = args
        .model
        .derivation
        .params
        .iter()
        .map(|p| {
            p.split_once('=')
                .map(|(k, v)| (k.to_owned(), v.to_owned()))
                .ok_or_else(|| bad_input(format!("--param {p}: expected NAME=VALUE")))
        })
        .collect::<anyhow::Result<_>>()?;
    // In sampling mode --seed seeds the sampling (as in `thumbgal gallery`).
    let source = SampleSource::from_rules(rules, args.samples as usize, args.model.derivation.seed, &pins)
        .map_err(bad_input_error)?;
    let mut engine = args.gpu.open_with(args.descriptors.descriptors)?;

    let t = Instant::now();
    let default_mesh =
        source.prepare(&[0]).map_err(sample_error)?.pop().ok_or_else(|| bad_input("no default model"))?;
    let (best, _) = crate::analysis::bestview::find_best_view(&mut engine, &default_mesh, 32, 4, args.resolution.res)?;
    let bestview_ms = t.elapsed().as_secs_f64() * 1e3;
    let viewpoint = best.best().viewpoint;

    let mut runs = Vec::new();
    let mut walls = Vec::new();
    for &reduce in &args.reduce {
        let analysis = analyze_samples(&mut engine, &source, viewpoint, args.resolution.res, reduce, &|_| {})
            .map_err(sample_error)?;
        let t = Instant::now();
        let clusters = if reduce == ReducePath::RasterOnly {
            None
        } else {
            let set = engine.descriptors();
            let config = KMeansConfig::default();
            Some(
                cluster_and_project(&analysis.vectors, &analysis.descriptors, set, &descriptor_weights(set), &config).0,
            )
        };
        let cluster_ms = t.elapsed().as_secs_f64() * 1e3;
        let a = &analysis.timings;
        let n = source.len() as f64;
        walls.push((reduce, a.wall_ms));
        runs.push(json!({
            "reduce": reduce,
            "samples": source.len(),
            "batches": a.batches,
            "triangles": a.triangles,
            "wall_ms": {
                "analysis": a.wall_ms,
                "derive_total": a.derive_ms,
                "derive_exposed": a.derive_exposed_ms,
                "upload": a.gpu.upload_ms,
                "gpu_submissions": a.gpu_wall_ms,
                "cpu_reduce": a.cpu_reduce_ms,
                "cluster": cluster_ms,
            },
            "gpu_ms": {
                "raster": a.gpu.raster_ms,
                "reduce": a.gpu.reduce_ms,
                "finalize": a.gpu.finalize_ms,
                "descriptors": a.gpu.descriptors_ms,
                "readback_copy": a.gpu.readback_ms,
            },
            "samples_per_s": n / (a.wall_ms * 1e-3),
            "bytes_read_back": a.bytes_read_back,
            "peak_host_bytes_so_far": peak_host_bytes(),
            // Device memory the engine holds after the run: targets, buffers and their blocks.
            "device_memory_bytes": engine.context().allocated_bytes(),
            "clusters": clusters.map(|c| c.sizes),
        }));
    }
    let raster_only = walls.iter().find(|(r, _)| *r == ReducePath::RasterOnly).map(|(_, w)| *w);
    let record = json!({
        "mode": "sampling",
        "device": engine.context().info,
        "strategy": engine.strategy(),
        "ids_in_place": engine.reads_ids_in_place(),
        "descriptors": engine.descriptors(),
        "source": path.display().to_string(),
        "resolution": args.resolution.res,
        "cpu_threads": rayon::current_num_threads(),
        "bestview_ms": bestview_ms,
        "runs": runs,
        "wall_over_raster_only": raster_only.map(|r| walls.iter().map(|(p, w)| (p.to_possible_value().map(|v| v.get_name().to_owned()).unwrap_or_default(), w / r)).collect::<std::collections::BTreeMap<_, _>>()),
        "peak_host_bytes": peak_host_bytes(),
    });
    if args.json {
        println!("{}", serde_json::to_string_pretty(&record)?);
    } else {
        println!(
            "{} samples of {} at {}² on {} ({} strategy):",
            source.len(),
            path.display(),
            args.resolution.res,
            engine.context().info.name,
            engine.strategy().name()
        );
        for (run, (reduce, wall)) in runs.iter().zip(&walls) {
            println!(
                "  {:<12} {:8.0} ms  {:7.1} samples/s  raster {:.0} ms, reduce {:.0} ms, cpu reduce {:.0} ms, derive {:.0} ms ({:.0} exposed), {} bytes read back",
                format!("{reduce:?}"),
                wall,
                run["samples_per_s"].as_f64().unwrap_or(0.0),
                run["gpu_ms"]["raster"].as_f64().unwrap_or(0.0),
                run["gpu_ms"]["reduce"].as_f64().unwrap_or(0.0) + run["gpu_ms"]["finalize"].as_f64().unwrap_or(0.0),
                run["wall_ms"]["cpu_reduce"].as_f64().unwrap_or(0.0),
                run["wall_ms"]["derive_total"].as_f64().unwrap_or(0.0),
                run["wall_ms"]["derive_exposed"].as_f64().unwrap_or(0.0),
                run["bytes_read_back"],
            );
        }
        println!("  peak host memory {:.1} MiB", peak_host_bytes() as f64 / (1 << 20) as f64);
    }
    Ok(())
}

fn run_bestview(args: &BenchArgs, views: &str) -> anyhow::Result<()> {
    let (azimuths, elevations) = parse_views(views).map_err(bad_input)?;
    let model = args.model.load()?;
    let mesh = PreparedMesh::new(&model).map_err(bad_input_error)?;
    let mut engine = args.gpu.open_with(args.descriptors.descriptors)?;
    let set = engine.descriptors();
    let viewpoints = viewpoint_grid(azimuths, elevations);
    let jobs: Vec<Job> = viewpoints.iter().map(|&vp| Job::framing(0, mesh.sphere, vp)).collect();
    let capacity = engine.batch_capacity(args.resolution.res, Readback::LayersOnly);
    if jobs.len() > capacity {
        return Err(bad_input(format!(
            "{} views do not fit one batch of {capacity} layers at {}²",
            jobs.len(),
            args.resolution.res
        )));
    }

    let mut gpu_best: Option<PathTiming> = None;
    let mut cpu_best: Option<PathTiming> = None;
    let mut max_difference = 0.0f32;
    for round in 0..=args.repeat {
        let start = Instant::now();
        let gpu_out = engine.run_batch(&[&mesh], &jobs, args.resolution.res, Variant::BestView, Readback::Vectors)?;
        let gpu = PathTiming {
            wall_ms: start.elapsed().as_secs_f64() * 1e3,
            gpu: gpu_out.timings,
            cpu_reduce_ms: 0.0,
            bytes_read_back: gpu_out.bytes_read_back,
        };

        let start = Instant::now();
        let layers = engine.run_batch(&[&mesh], &jobs, args.resolution.res, Variant::BestView, Readback::LayersOnly)?;
        let reduce_start = Instant::now();
        let cpu_vectors =
            reference_vectors(&layers.visibility, args.resolution.res, &layers.jobs, &layers.faces, Variant::BestView);
        let cpu_descriptors =
            reference_descriptor_vectors(&layers.visibility, args.resolution.res, &layers.jobs, &layers.faces, set);
        let cpu = PathTiming {
            wall_ms: start.elapsed().as_secs_f64() * 1e3,
            gpu: layers.timings,
            cpu_reduce_ms: reduce_start.elapsed().as_secs_f64() * 1e3,
            bytes_read_back: layers.bytes_read_back,
        };
        for (g, c) in gpu_out.vectors.iter().zip(&cpu_vectors) {
            for i in 0..8 {
                max_difference = max_difference.max((g.0[i] - c.0[i]).abs());
            }
        }
        for (g, c) in gpu_out.descriptors.iter().zip(&cpu_descriptors) {
            for (a, b) in g.iter().zip(c) {
                max_difference = max_difference.max((a - b).abs());
            }
        }
        // Round 0 warms caches and the driver's pipeline state; it is not reported.
        if round > 0 {
            if gpu_best.is_none_or(|b| gpu.wall_ms < b.wall_ms) {
                gpu_best = Some(gpu);
            }
            if cpu_best.is_none_or(|b| cpu.wall_ms < b.wall_ms) {
                cpu_best = Some(cpu);
            }
        }
    }
    let (gpu, cpu) = (gpu_best.unwrap_or_default(), cpu_best.unwrap_or_default());
    let path_json = |p: &PathTiming| {
        json!({
            "wall_ms": p.wall_ms,
            "raster_ms": p.gpu.raster_ms,
            "gpu_reduce_ms": p.gpu.reduce_ms,
            "gpu_finalize_ms": p.gpu.finalize_ms,
            "gpu_descriptors_ms": p.gpu.descriptors_ms,
            "readback_copy_ms": p.gpu.readback_ms,
            "cpu_reduce_ms": p.cpu_reduce_ms,
            "bytes_read_back": p.bytes_read_back,
        })
    };
    let record = json!({
        "mode": "bestview",
        "device": engine.context().info,
        "strategy": engine.strategy(),
        "ids_in_place": engine.reads_ids_in_place(),
        "descriptors": set,
        "source": args.model.model.display().to_string(),
        "triangles": mesh.triangle_count(),
        "faces": mesh.faces.len(),
        "views": jobs.len(),
        "resolution": args.resolution.res,
        "repeat": args.repeat,
        "cpu_threads": rayon::current_num_threads(),
        "gpu_path": path_json(&gpu),
        "cpu_reference_path": path_json(&cpu),
        "cpu_over_gpu_wall": cpu.wall_ms / gpu.wall_ms,
        "max_vector_difference": max_difference,
    });
    if args.json {
        println!("{}", serde_json::to_string_pretty(&record)?);
    } else {
        println!(
            "{} views of {} triangles at {}² on {} (best of {}):",
            jobs.len(),
            mesh.triangle_count(),
            args.resolution.res,
            engine.context().info.name,
            args.repeat
        );
        println!(
            "  GPU path:           wall {:8.2} ms  (raster {:.2} ms, reduce {:.2} ms, finalize {:.2} ms, {} bytes read back)",
            gpu.wall_ms, gpu.gpu.raster_ms, gpu.gpu.reduce_ms, gpu.gpu.finalize_ms, gpu.bytes_read_back
        );
        println!(
            "  CPU reference path: wall {:8.2} ms  (raster {:.2} ms, copy {:.2} ms, CPU reduce {:.2} ms on {} threads, {} bytes read back)",
            cpu.wall_ms,
            cpu.gpu.raster_ms,
            cpu.gpu.readback_ms,
            cpu.cpu_reduce_ms,
            rayon::current_num_threads(),
            cpu.bytes_read_back
        );
        println!(
            "  CPU path / GPU path: {:.2}×; largest vector difference {:.2e}",
            cpu.wall_ms / gpu.wall_ms,
            max_difference
        );
    }
    Ok(())
}
