//! `thumbgal bestview MODEL [--views 32x4] [--json]`: the best view, its score and the table of
//! every viewpoint.

use std::time::Instant;

use serde_json::json;

use super::{bad_input, bad_input_error, GpuArgs, ModelArgs, ResolutionArgs};
use crate::analysis::attributes::ATTRIBUTE_NAMES;
use crate::analysis::bestview::find_best_view;
use crate::cli::parse_views;
use crate::gpu::PreparedMesh;

#[derive(clap::Args, Debug)]
pub struct BestviewArgs {
    #[command(flatten)]
    pub model: ModelArgs,
    /// Viewpoints: AZIMUTHSxELEVATION_RINGS.
    #[arg(long, default_value = "32x4")]
    pub views: String,
    #[command(flatten)]
    pub resolution: ResolutionArgs,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub gpu: GpuArgs,
}

pub fn run(args: &BestviewArgs) -> anyhow::Result<()> {
    let (azimuths, elevations) = parse_views(&args.views).map_err(bad_input)?;
    let model = args.model.load()?;
    let mesh = PreparedMesh::new(&model).map_err(bad_input_error)?;
    let mut engine = args.gpu.open()?;
    let start = Instant::now();
    let (best, timings) = find_best_view(&mut engine, &mesh, azimuths, elevations, args.resolution.res)?;
    let wall_ms = start.elapsed().as_secs_f64() * 1e3;
    let b = best.best();
    if args.json {
        let out = json!({
            "device": engine.context().info.name,
            "best": {"index": best.index, "azimuth": b.viewpoint.azimuth, "elevation": b.viewpoint.elevation, "score": b.score},
            "views": best.views,
            "timings_ms": {"raster": timings.raster_ms, "reduce": timings.reduce_ms + timings.finalize_ms, "wall": wall_ms},
        });
        println!("{}", serde_json::to_string(&out)?);
        return Ok(());
    }
    println!(
        "best view: #{} azimuth {:.2}°, elevation {:.2}°, score {:.4} ({} views at {}², {} triangles, {:.1} ms on {})",
        best.index,
        b.viewpoint.azimuth,
        b.viewpoint.elevation,
        b.score,
        best.views.len(),
        args.resolution.res,
        mesh.triangle_count(),
        wall_ms,
        engine.context().info.name
    );
    let legend: Vec<String> = ATTRIBUTE_NAMES.iter().enumerate().map(|(i, n)| format!("a{} {n}", i + 1)).collect();
    println!("attributes (best-view variant): {}", legend.join(", "));
    print!("{:>4} {:>7} {:>6}", "#", "azim", "elev");
    for i in 1..=8 {
        print!(" {:>6}", format!("a{i}"));
    }
    println!(" {:>6}", "score");
    for (i, v) in best.views.iter().enumerate() {
        let mark = if i == best.index { "*" } else { " " };
        print!("{mark}{i:>3} {:>7.2} {:>6.2}", v.viewpoint.azimuth, v.viewpoint.elevation);
        for a in v.attributes.0 {
            print!(" {a:>6.3}");
        }
        println!(" {:>6.3}", v.score);
    }
    Ok(())
}
