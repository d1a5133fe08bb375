//! The `thumbgal` command line: one module per subcommand, each with its clap `Args` and a `run`.
//!
//! Commands return `anyhow::Result`; an error whose chain holds a [`BadInput`] is the user's
//! (exit code 2), anything else is internal or a device failure (exit code 1).

//!
//! Without the `gpu` feature only what needs no device is built: `derive` and the flag parsers
//! (what the fuzz targets exercise).

#[cfg(feature = "gpu")]
pub mod attrs;
#[cfg(feature = "gpu")]
pub mod bench;
#[cfg(feature = "gpu")]
pub mod bestview;
pub mod derive;
#[cfg(feature = "gpu")]
pub mod descriptor_study;
#[cfg(feature = "gpu")]
pub mod devices;
#[cfg(feature = "gpu")]
pub mod explore;
#[cfg(feature = "gpu")]
pub mod gallery;
#[cfg(feature = "gpu")]
pub mod study;

use std::fmt::Display;
use std::path::PathBuf;

use crate::analysis::camera::Viewpoint;
use crate::grammar::{Footprint, Limits, LoadOptions, ParamValues, RuleSet, StartShape};
use crate::model::Model;
#[cfg(feature = "gpu")]
use crate::{
    analysis::descriptors::ShapeDescriptors,
    analysis::sampling::SampleError,
    gpu::{
        AttributeEngine, DeviceSelector, EngineConfig, GpuContext, GpuError, GpuOptions, MemoryModel, ReductionStrategy,
    },
};

/// Marks an error as caused by user input (rule files, glTF files, flags): exit code 2.
#[derive(Debug, thiserror::Error)]
pub enum BadInput {
    /// What is wrong with the input, in words.
    #[error("{0}")]
    Message(String),
    /// An error the input caused, kept whole: its message and every source below it.
    #[error(transparent)]
    Error(Box<dyn std::error::Error + Send + Sync + 'static>),
}

/// A message about the user's input, as bad input.
pub fn bad_input(message: impl Display) -> anyhow::Error {
    anyhow::Error::new(BadInput::Message(message.to_string()))
}

/// An error the user's input caused, as bad input with its chain of sources.
pub fn bad_input_error(e: impl std::error::Error + Send + Sync + 'static) -> anyhow::Error {
    anyhow::Error::new(BadInput::Error(Box::new(e)))
}

/// The exit code for an error returned by a command: 2 for the user's input (flags, files, a
/// model too large for the device), 1 for everything else.
#[cfg(feature = "gpu")]
pub fn exit_code(e: &anyhow::Error) -> i32 {
    let bad = |c: &(dyn std::error::Error + 'static)| {
        c.is::<BadInput>() || c.downcast_ref::<GpuError>().is_some_and(GpuError::is_bad_input)
    };
    if e.chain().any(bad) {
        2
    } else {
        1
    }
}

/// The error and its causes on one line, each cause once: an error whose message already
/// includes its source's (as most do) would otherwise print it twice.
pub fn error_message(e: &anyhow::Error) -> String {
    let mut message = e.to_string();
    for cause in e.chain().skip(1) {
        let text = cause.to_string();
        if !message.contains(&text) {
            message.push_str(": ");
            message.push_str(&text);
        }
    }
    message
}

/// A sampling failure at the binary's edge: rules, variants and parameters are the user's;
/// GPU failures and a panicked worker are not.
#[cfg(feature = "gpu")]
pub fn sample_error(e: SampleError) -> anyhow::Error {
    match e {
        SampleError::Gpu(g) if !g.is_bad_input() => anyhow::Error::new(g),
        SampleError::WorkerPanicked { .. } => anyhow::Error::new(e),
        other => bad_input_error(other),
    }
}

/// Device flags shared by every command that uses the GPU.
#[cfg(feature = "gpu")]
#[derive(clap::Args, Debug, Clone)]
pub struct GpuArgs {
    /// Vulkan device: a name substring, `discrete`, `integrated`, `cpu` or `auto`
    /// (default: discrete, then integrated, then lavapipe).
    #[arg(long, default_value = "auto")]
    pub device: DeviceSelector,
    /// Turn on the Khronos validation layer (also with THUMBGAL_VALIDATION=1).
    #[arg(long)]
    pub validation: bool,
    /// How the GPU reduction accumulates its counters (all give the same result); `auto`:
    /// layer-texels on a CPU device (lavapipe), face-runs on a GPU.
    #[arg(long, default_value = "auto", value_parser = strategy_parser())]
    pub strategy: StrategyArg,
}

/// `--strategy`: a strategy, or `auto` (None: the device's preferred one).
#[cfg(feature = "gpu")]
#[derive(Clone, Copy, Debug)]
pub struct StrategyArg(pub Option<ReductionStrategy>);

/// `--strategy`: `auto` or one of the engine's strategy names, parsed here so the engine does
/// not depend on clap.
#[cfg(feature = "gpu")]
fn strategy_parser() -> impl clap::builder::TypedValueParser<Value = StrategyArg> {
    use clap::builder::TypedValueParser;
    let names = std::iter::once("auto").chain(ReductionStrategy::ALL.map(ReductionStrategy::name));
    clap::builder::PossibleValuesParser::new(names).try_map(|s| {
        if s == "auto" {
            Ok(StrategyArg(None))
        } else {
            s.parse::<ReductionStrategy>().map(|k| StrategyArg(Some(k)))
        }
    })
}

/// `--descriptors` (on `gallery`, `attrs` and `bench`): shape descriptors after the attributes.
#[cfg(feature = "gpu")]
#[derive(clap::Args, Debug, Clone)]
pub struct DescriptorArgs {
    /// Shape descriptors appended to the eight attributes (docs/descriptors.md): none (the
    /// paper's method), default (the recommended set), zernike, contour, colour or all.
    #[arg(long, default_value = "none", value_parser = descriptors_parser())]
    pub descriptors: ShapeDescriptors,
}

#[cfg(feature = "gpu")]
fn descriptors_parser() -> impl clap::builder::TypedValueParser<Value = ShapeDescriptors> {
    use clap::builder::TypedValueParser;
    clap::builder::PossibleValuesParser::new(ShapeDescriptors::ALL.map(ShapeDescriptors::name))
        .try_map(|s| s.parse::<ShapeDescriptors>())
}

/// `THUMBGAL_GPU_TIMEOUT`: seconds to wait for one batch before the GPU counts as hung.
#[cfg(feature = "gpu")]
fn gpu_timeout() -> anyhow::Result<std::time::Duration> {
    match std::env::var("THUMBGAL_GPU_TIMEOUT") {
        Err(_) => Ok(EngineConfig::default().gpu_timeout),
        Ok(text) => text
            .trim()
            .parse::<f64>()
            .ok()
            .filter(|s| s.is_finite() && *s > 0.0 && *s < 1e9)
            .map(std::time::Duration::from_secs_f64)
            .ok_or_else(|| bad_input(format!("THUMBGAL_GPU_TIMEOUT={text}: expected a positive number of seconds"))),
    }
}

#[cfg(feature = "gpu")]
impl GpuArgs {
    pub fn open(&self) -> anyhow::Result<AttributeEngine> {
        self.open_with(ShapeDescriptors::None)
    }

    /// An engine that appends `descriptors` to every layer's attributes.
    pub fn open_with(&self, descriptors: ShapeDescriptors) -> anyhow::Result<AttributeEngine> {
        let validation = self.validation || std::env::var_os("THUMBGAL_VALIDATION").is_some_and(|v| v != "0");
        let memory = MemoryModel::from_env().map_err(bad_input)?;
        let gpu_timeout = gpu_timeout()?;
        let ctx = GpuContext::new(&GpuOptions { device: self.device.clone(), validation, memory })?;
        let config = EngineConfig { strategy: self.strategy.0, descriptors, gpu_timeout, ..EngineConfig::default() };
        Ok(AttributeEngine::new(std::sync::Arc::new(ctx), config)?)
    }
}

/// Parses `--views AxE`.
pub fn parse_views(text: &str) -> Result<(u32, u32), String> {
    let err = || format!("--views expects AZIMUTHSxELEVATIONS such as 32x4, got {text:?}");
    let (a, e) = text.split_once(['x', 'X']).ok_or_else(err)?;
    let (a, e): (u32, u32) = (a.trim().parse().map_err(|_| err())?, e.trim().parse().map_err(|_| err())?);
    // In u64: a u32 product can wrap (65536x65536 → 0) past the limit.
    if a == 0 || e == 0 || u64::from(a) * u64::from(e) > 4096 {
        return Err(format!("--views {text}: both counts must be at least 1 and their product at most 4096"));
    }
    Ok((a, e))
}

/// Parses `--view AZIMUTH,ELEVATION` (degrees).
pub fn parse_view(text: &str) -> anyhow::Result<Viewpoint> {
    let err = || bad_input(format!("--view expects AZIMUTH,ELEVATION in degrees such as 30,20, got {text:?}"));
    let (a, e) = text.split_once(',').ok_or_else(err)?;
    let (azimuth, elevation): (f32, f32) = (a.trim().parse().map_err(|_| err())?, e.trim().parse().map_err(|_| err())?);
    if !azimuth.is_finite() {
        return Err(bad_input(format!("--view {text}: the azimuth must be a finite number of degrees")));
    }
    if !(-89.0..=89.0).contains(&elevation) {
        return Err(bad_input(format!("--view {text}: the elevation must lie in [-89, 89] degrees")));
    }
    Ok(Viewpoint { azimuth, elevation })
}

/// `--restarts`, `--max-restarts`: how hard k-means++ looks for the lowest inertia.
#[cfg(feature = "gpu")]
#[derive(clap::Args, Debug, Clone)]
pub struct RestartArgs {
    /// k-means++ restarts per round; the lowest inertia wins.
    #[arg(long, default_value_t = 8, value_parser = clap::value_parser!(u64).range(1..=1000))]
    pub restarts: u64,
    /// Rounds of restarts follow until two restarts reach the lowest inertia, up to this many
    /// restarts in all (`--max-restarts 8` with `--restarts 8`: exactly eight). Default: 64 up
    /// to 3,200 samples into 14 clusters, fewer beyond (falling with the square of
    /// samples × clusters, so 10,000 samples get one round).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=10_000))]
    pub max_restarts: Option<u64>,
}

/// `--res`: the analysis image is RES×RES pixels.
#[derive(clap::Args, Debug, Clone)]
pub struct ResolutionArgs {
    /// Analysis resolution in pixels (the image is RES×RES).
    #[arg(long, default_value_t = 256, value_parser = clap::value_parser!(u32).range(8..=4096))]
    pub res: u32,
}

/// How to derive a model from a rule file: `--param`, `--start`, `--seed`, and where the rule
/// file's paths resolve.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct DerivationArgs {
    /// Set an attribute, e.g. `--param floors=12` (repeatable).
    #[arg(long = "param", value_name = "NAME=VALUE")]
    pub params: Vec<String>,
    /// Start shape: Point, LineS|M|L, RectS|M|L, CubeS|M|L, or a file of your own (FILE.obj: PRT's
    /// initial shapes, y up; FILE.geojson: Polygon/MultiPolygon in local metres); default: the
    /// rule file's first.
    #[arg(long, value_name = "NAME|FILE")]
    pub start: Option<String>,
    /// Seed of the derivation's random streams.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[command(flatten)]
    pub rule_file: RuleFileArgs,
}

/// Where a rule file's paths resolve and which rule starts: `--workspace`, `--start-rule`.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct RuleFileArgs {
    /// CityEngine workspace the rule file's `/NAME/...` paths resolve in (default: found from the
    /// rule file's folders: one holding `ESRI.lib`, a `.project`'s parent, an `.rpk`'s `.ws`).
    #[arg(long, value_name = "DIR")]
    pub workspace: Option<PathBuf>,
    /// The start rule (as PRT's `startRule`, `Default$` prefix allowed); default: the
    /// `@StartRule` (or `start`) rule, else the first.
    #[arg(long, value_name = "NAME")]
    pub start_rule: Option<String>,
    /// The style (`style NAME` in the rule file) whose attributes and rules replace the Default
    /// style's; also given by a start rule `STYLE$NAME`.
    #[arg(long, value_name = "NAME")]
    pub style: Option<String>,
}

impl RuleFileArgs {
    /// Whether any flag is set (they apply to rule files only).
    pub fn is_set(&self) -> bool {
        self.workspace.is_some() || self.start_rule.is_some() || self.style.is_some()
    }

    /// Loads a rule file with these flags and `start` (`--start NAME|FILE`, which then is every
    /// derivation's start shape).
    pub fn load(&self, path: &std::path::Path, start: Option<&str>) -> anyhow::Result<RuleSet> {
        let mut options = LoadOptions {
            workspace: self.workspace.clone(),
            start_rule: self.start_rule.clone(),
            style: self.style.clone(),
            ..LoadOptions::default()
        };
        if let Some(start) = start {
            let lower = start.to_ascii_lowercase();
            if [".obj", ".geojson", ".json"].iter().any(|e| lower.ends_with(e)) {
                let footprint =
                    Footprint::load(std::path::Path::new(start)).map_err(|e| bad_input(format!("--start: {e}")))?;
                options.footprint = Some(footprint);
            } else {
                options.start_shape = Some(start.parse::<StartShape>().map_err(bad_input_error)?);
            }
        }
        RuleSet::load_with(path, &options).map_err(bad_input_error)
    }
}

impl DerivationArgs {
    /// Loads a rule file with these flags.
    pub fn load_rules(&self, path: &std::path::Path) -> anyhow::Result<RuleSet> {
        self.rule_file.load(path, self.start.as_deref())
    }

    /// The parameter values and start shape these flags select in `rules` (loaded with
    /// [`DerivationArgs::load_rules`], so `--start` is its first start shape).
    pub fn inputs(&self, rules: &RuleSet) -> anyhow::Result<(ParamValues, StartShape)> {
        let mut values = rules.default_values();
        for p in &self.params {
            let (name, text) =
                p.split_once('=').ok_or_else(|| bad_input(format!("--param `{p}`: expected NAME=VALUE")))?;
            rules.set_param(&mut values, name.trim(), text).map_err(bad_input_error)?;
        }
        let start =
            *rules.start_shapes().first().ok_or_else(|| bad_input(format!("{}: no start shape", rules.file_name())))?;
        Ok((values, start))
    }
}

/// A model named on the command line: a .glb or .gltf file, or a .cga rule file derived with
/// the derivation flags (which only rule files take).
#[derive(clap::Args, Debug, Clone)]
pub struct ModelArgs {
    /// Model file (.glb, .gltf) or rule file (.cga; its default model unless --param/--start/--seed).
    pub model: PathBuf,
    #[command(flatten)]
    pub derivation: DerivationArgs,
}

impl ModelArgs {
    /// Loads or derives the model; every failure is bad input.
    pub fn load(&self) -> anyhow::Result<Model> {
        let path = &self.model;
        let ext = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
        let model = match ext.as_deref() {
            Some("glb" | "gltf") => {
                let d = &self.derivation;
                if !d.params.is_empty() || d.start.is_some() || d.seed != 0 || d.rule_file.is_set() {
                    return Err(bad_input(format!(
                        "{}: --param, --start, --seed, --workspace and --start-rule apply to .cga rule files only",
                        path.display()
                    )));
                }
                crate::model::gltf::load(path).map_err(bad_input_error)?
            }
            Some("cga") => {
                let rules = self.derivation.load_rules(path)?;
                let (values, start) = self.derivation.inputs(&rules)?;
                rules.derive(&values, start, self.derivation.seed, &Limits::default()).map_err(bad_input_error)?
            }
            _ => return Err(bad_input(format!("{}: expected a .glb, .gltf or .cga file", path.display()))),
        };
        model.validate().map_err(|e| bad_input(format!("{}: {e}", path.display())))?;
        Ok(model)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn views_flag() {
        assert_eq!(parse_views("32x4"), Ok((32, 4)));
        assert!(parse_views("32").is_err() && parse_views("0x4").is_err() && parse_views("ax4").is_err());
        assert!(parse_views("65536x65536").is_err(), "the product must not wrap past the limit");
    }

    #[cfg(feature = "gpu")]
    #[test]
    fn exit_codes_follow_the_kind_of_error_wherever_it_sits_in_the_chain() {
        use crate::gpu::memory::{MemoryUse, PlacementError};
        let exceeds = || {
            GpuError::from(PlacementError::ExceedsHeap {
                use_: MemoryUse::DeviceOnly,
                size: 1 << 40,
                heap: 0,
                heap_size: 1 << 30,
            })
        };
        // A resolution whose memory exceeds the heap is the input's fault, however it arrives.
        assert_eq!(exit_code(&anyhow::Error::new(exceeds())), 2);
        assert_eq!(exit_code(&sample_error(SampleError::Gpu(exceeds()))), 2);
        assert_eq!(exit_code(&anyhow::Error::new(exceeds()).context("gallery")), 2);
        let message = error_message(&sample_error(SampleError::Gpu(exceeds())));
        assert!(message.contains("exceeds memory heap 0"), "the placement's own words survive: {message}");
        // Broken invariants, lost devices and panicked workers are not.
        assert_eq!(exit_code(&anyhow::Error::new(GpuError::BufferMissing("pixel weights"))), 1);
        assert_eq!(exit_code(&sample_error(SampleError::Gpu(GpuError::DeviceLost { call: "vkQueueSubmit" }))), 1);
        let panicked = sample_error(SampleError::WorkerPanicked { message: "index out of bounds".into() });
        assert_eq!(exit_code(&panicked), 1);
        assert!(error_message(&panicked).contains("index out of bounds"), "{}", error_message(&panicked));
    }

    #[test]
    fn bad_input_errors_keep_their_sources() {
        #[derive(Debug, thiserror::Error)]
        #[error("cannot read the rules")]
        struct Outer(#[source] std::io::Error);
        let e = bad_input_error(Outer(std::io::Error::other("permission denied")));
        assert!(e.chain().any(|c| c.downcast_ref::<std::io::Error>().is_some()), "the io::Error is in the chain");
        assert_eq!(error_message(&e), "cannot read the rules: permission denied");
        assert!(e.is::<BadInput>());
        assert_eq!(
            error_message(&bad_input("--view 1,2,3: expected two numbers")),
            "--view 1,2,3: expected two numbers"
        );
    }
}
