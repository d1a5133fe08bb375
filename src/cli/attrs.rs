//! `thumbgal attrs MODEL [--view AZ,EL] [--res R] [--descriptors SET] [--json]`: the attribute
//! vector of one model from one view, in both variants, and its shape descriptors.

use serde_json::json;

use super::{bad_input_error, parse_view, DescriptorArgs, GpuArgs, ModelArgs, ResolutionArgs};
use crate::analysis::attributes::{Variant, ATTRIBUTE_NAMES};
use crate::analysis::bestview::find_best_view;
use crate::gpu::{Job, PreparedMesh};

#[derive(clap::Args, Debug)]
pub struct AttrsArgs {
    #[command(flatten)]
    pub model: ModelArgs,
    /// Viewpoint as AZIMUTH,ELEVATION in degrees (default: the model's best view over 32x4).
    #[arg(long)]
    pub view: Option<String>,
    #[command(flatten)]
    pub resolution: ResolutionArgs,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub descriptors: DescriptorArgs,
    #[command(flatten)]
    pub gpu: GpuArgs,
}

pub fn run(args: &AttrsArgs) -> anyhow::Result<()> {
    let model = args.model.load()?;
    let view = args.view.as_deref().map(parse_view).transpose()?;
    let mesh = PreparedMesh::new(&model).map_err(bad_input_error)?;
    let mut engine = args.gpu.open_with(args.descriptors.descriptors)?;
    let set = engine.descriptors();
    let viewpoint = match view {
        Some(v) => v,
        None => find_best_view(&mut engine, &mesh, 32, 4, args.resolution.res)?.0.best().viewpoint,
    };
    let job = [Job::framing(0, mesh.sphere, viewpoint)];
    let best = engine.evaluate(&[&mesh], &job, args.resolution.res, Variant::BestView)?.0[0];
    let evaluation = engine.evaluate_with_descriptors(&[&mesh], &job, args.resolution.res, Variant::Cluster)?;
    let (cluster, descriptors) = (evaluation.vectors[0], &evaluation.descriptors[0]);
    let names = set.float_names();
    if args.json {
        let out = json!({
            "view": {"azimuth": viewpoint.azimuth, "elevation": viewpoint.elevation},
            "bestview": best.0,
            "cluster": cluster.0,
            "descriptors": {"set": set, "names": names, "values": descriptors},
        });
        println!("{}", serde_json::to_string(&out)?);
    } else {
        println!(
            "view: azimuth {:.2}°, elevation {:.2}°, {}² pixels",
            viewpoint.azimuth, viewpoint.elevation, args.resolution.res
        );
        println!("{:<4} {:<11} {:>9} {:>9}", "", "attribute", "bestview", "cluster");
        for (i, (name, (b, c))) in ATTRIBUTE_NAMES.iter().zip(best.0.iter().zip(&cluster.0)).enumerate() {
            println!("a{:<3} {:<11} {:>9.4} {:>9.4}", i + 1, name, b, c);
        }
        for (i, (name, value)) in names.iter().zip(descriptors).enumerate() {
            println!("d{:<3} {:<15} {:>15.4}", i + 1, name, value);
        }
    }
    Ok(())
}
