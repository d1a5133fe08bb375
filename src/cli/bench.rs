//! `thumbgal bench`: timing records of the analysis paths, as JSON for scripts and tables.
//!
//! `--views AxE` times the best-view pass of one model: the GPU path (raster + reductions +
//! finalize, vectors read back) against the CPU reference path (raster, every layer read back,
//! reductions on the CPU), in the same run on the same jobs.

use std::time::Instant;

use serde_json::json;

use super::{bad_input, GpuArgs, ModelArgs};
use crate::attributes::{reference_vectors, Variant};
use crate::bestview::parse_views;
use crate::camera::{viewpoint_grid, Camera};
use crate::gpu::{Job, PassTimings, PreparedMesh, Readback};

#[derive(clap::Args, Debug)]
pub struct BenchArgs {
    #[command(flatten)]
    pub model: ModelArgs,
    /// Viewpoints of the best-view pass: AZIMUTHSxELEVATION_RINGS.
    #[arg(long, default_value = "32x4")]
    pub views: String,
    /// Analysis resolution in pixels.
    #[arg(long, default_value_t = 256, value_parser = clap::value_parser!(u32).range(8..=4096))]
    pub res: u32,
    /// Timed repetitions of each path (the fastest is reported; one warm-up run precedes them).
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u32).range(1..=1000))]
    pub repeat: u32,
    /// Print the JSON record only.
    #[arg(long)]
    pub json: bool,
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
    let (azimuths, elevations) = parse_views(&args.views).map_err(bad_input)?;
    let model = args.model.load()?;
    let mesh = PreparedMesh::new(&model).map_err(bad_input)?;
    let mut engine = args.gpu.open()?;
    let viewpoints = viewpoint_grid(azimuths, elevations);
    let jobs: Vec<Job> = viewpoints.iter().map(|&vp| Job { mesh: 0, camera: Camera::framing(mesh.sphere, vp) }).collect();
    let capacity = engine.batch_capacity(args.res, Readback::LayersOnly);
    if jobs.len() > capacity {
        return Err(bad_input(format!("{} views do not fit one batch of {capacity} layers at {}²", jobs.len(), args.res)));
    }

    let mut gpu_best: Option<PathTiming> = None;
    let mut cpu_best: Option<PathTiming> = None;
    let mut max_difference = 0.0f32;
    for round in 0..=args.repeat {
        let start = Instant::now();
        let gpu_out = engine.run_batch(&[&mesh], &jobs, args.res, Variant::BestView, Readback::Vectors)?;
        let gpu = PathTiming {
            wall_ms: start.elapsed().as_secs_f64() * 1e3,
            gpu: gpu_out.timings,
            cpu_reduce_ms: 0.0,
            bytes_read_back: gpu_out.bytes_read_back,
        };

        let start = Instant::now();
        let layers = engine.run_batch(&[&mesh], &jobs, args.res, Variant::BestView, Readback::LayersOnly)?;
        let reduce_start = Instant::now();
        let cpu_vectors = reference_vectors(&layers.visibility, args.res, &layers.jobs, &layers.faces, Variant::BestView);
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
            "readback_copy_ms": p.gpu.readback_ms,
            "cpu_reduce_ms": p.cpu_reduce_ms,
            "bytes_read_back": p.bytes_read_back,
        })
    };
    let record = json!({
        "mode": "bestview",
        "device": engine.context().info,
        "source": args.model.model.display().to_string(),
        "triangles": mesh.triangle_count(),
        "faces": mesh.faces.len(),
        "views": jobs.len(),
        "resolution": args.res,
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
            args.res,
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
        println!("  CPU path / GPU path: {:.2}×; largest vector difference {:.2e}", cpu.wall_ms / gpu.wall_ms, max_difference);
    }
    Ok(())
}
