//! `thumbgal derive`: one model from a rule file → statistics and/or a .glb file.

use crate::cli::{bad_input, bad_input_error, DerivationArgs};
use crate::grammar::{Limits, ParamKind, RuleSet};
use crate::model::Model;
use serde_json::{json, Value as Json};
use std::fmt::Write as _;
use std::io::Write as _;
use std::path::PathBuf;

#[derive(clap::Args, Debug, Clone)]
pub struct DeriveArgs {
    /// The rule file (.cga).
    pub rules: PathBuf,
    #[command(flatten)]
    pub derivation: DerivationArgs,
    /// Write the model as binary glTF.
    #[arg(short = 'o', long = "output", value_name = "FILE.glb")]
    pub output: Option<PathBuf>,
    /// Print face, triangle and area statistics.
    #[arg(long)]
    pub stats: bool,
    /// Print the statistics (with the `report` aggregates, `print` output and attribute values
    /// of the derivation) or the parameter list as JSON.
    #[arg(long)]
    pub json: bool,
    /// List the rule file's parameters and start shapes, then exit.
    #[arg(long)]
    pub list_params: bool,
}

pub fn run(args: &DeriveArgs) -> anyhow::Result<()> {
    let rules = args.derivation.load_rules(&args.rules)?;
    if args.list_params {
        return emit(&params_text(&rules, args.json));
    }
    let (values, start) = args.derivation.inputs(&rules)?;
    if let Some(out) = &args.output {
        crate::files::check_replaceable_file(out).map_err(|e| bad_input(format!("-o: {e}")))?;
    }
    let started = std::time::Instant::now();
    let (model, trace) =
        rules.derive_traced(&values, start, args.derivation.seed, &Limits::default()).map_err(bad_input_error)?;
    let elapsed = started.elapsed();
    // What the rule file uses that is skipped or approximated, and assets that were not found.
    for note in rules.notes() {
        eprintln!("{note}");
    }
    for warning in rules.warnings() {
        eprintln!("{warning}");
    }
    if model.faces.is_empty() {
        return Err(bad_input(format!("{}: the derivation produced no faces", args.rules.display())));
    }
    let mut stats = stats_json(&model);
    if args.json {
        // What PRT gives for a generated model: its reports (aggregated), prints and attributes.
        stats["reports"] = trace.report_summary();
        stats["prints"] = json!(trace.prints);
        stats["attributes"] = trace.attributes.iter().map(|(k, v)| (k.clone(), json!(v))).collect();
        stats["work_units"] = json!(trace.work);
    }
    if let Some(out) = &args.output {
        let extras = json!({
            "terminals": model.terminals,
            "params": values,
            "start_shape": start.name(),
            "seed": args.derivation.seed,
        });
        crate::model::gltf::write_glb(&model, &extras, out).map_err(bad_input_error)?;
    }
    let mut text = String::new();
    if args.json {
        writeln!(text, "{}", serde_json::to_string_pretty(&stats)?)?;
    } else if args.stats || args.output.is_none() {
        writeln!(
            text,
            "{}: {} faces, {} triangles, {:.1} m², {} terminal types, derived in {:.2} ms",
            args.rules.display(),
            stats["faces"],
            stats["triangles"],
            model.total_area(),
            model.terminals.len(),
            elapsed.as_secs_f64() * 1e3
        )?;
        if args.stats {
            for t in stats["terminals"].as_array().into_iter().flatten() {
                let name = t["name"].as_str().unwrap_or("");
                writeln!(text, "  {name:<20} {:>8} faces {:>12.1} m²", t["faces"], t["area"].as_f64().unwrap_or(0.0))?;
            }
        }
    }
    if let (Some(out), false) = (&args.output, args.json) {
        eprintln!("wrote {}", out.display());
    }
    emit(&text)
}

/// Writes to stdout; a closed pipe (`| head`) is not an error.
fn emit(text: &str) -> anyhow::Result<()> {
    match std::io::stdout().lock().write_all(text.as_bytes()) {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => Err(e.into()),
        _ => Ok(()),
    }
}

/// The `--stats --json` record.
pub fn stats_json(model: &Model) -> Json {
    let mut per: Vec<(usize, f64)> = vec![(0, 0.0); model.terminals.len()];
    for f in &model.faces {
        let slot = &mut per[f.terminal as usize];
        slot.0 += 1;
        slot.1 += f.area as f64;
    }
    let bbox = model.aabb();
    json!({
        "faces": model.faces.len(),
        "triangles": model.triangle_count(),
        "area": model.total_area(),
        "terminals": model.terminals.iter().zip(&per).map(|(name, (faces, area))| json!({"name": name, "faces": faces, "area": area})).collect::<Vec<_>>(),
        "bbox": [bbox.min.to_array(), bbox.max.to_array()],
    })
}

fn params_text(rules: &RuleSet, as_json: bool) -> String {
    let starts: Vec<&str> = rules.start_shapes().iter().map(|s| s.name()).collect();
    if as_json {
        return format!("{:#}\n", crate::grammar::parameter_space(rules));
    }
    let mut text = format!("start shapes: {}\n", starts.join(", "));
    for p in rules.params() {
        let line = match &p.kind {
            ParamKind::Numeric { min, max, integer } => {
                format!(
                    "  {:<24} {} in [{min}, {max}], default {}\n",
                    p.name,
                    if *integer { "integer" } else { "number" },
                    p.default
                )
            }
            ParamKind::Enum { values } => {
                let v: Vec<String> = values.iter().map(|v| v.to_string()).collect();
                format!("  {:<24} one of {}, default {}\n", p.name, v.join(" | "), p.default)
            }
        };
        text.push_str(&line);
    }
    text
}
