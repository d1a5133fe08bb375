//! `thumbgal gallery [RULES.cga | VARIANTS_DIR]`: the whole pipeline, with progress bars and a
//! one-paragraph summary.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use indicatif::{ProgressBar, ProgressStyle};

use super::{
    bad_input, bad_input_error, parse_views, sample_error, DescriptorArgs, GpuArgs, ResolutionArgs, RestartArgs,
};
use crate::analysis::sampling::{CancelToken, SampleSource, SamplingMode};
use crate::files::output_folder;
use crate::gallery::pipeline::{run_gallery, GalleryConfig, GalleryError, ProgressEvent, Samples};
use crate::gallery::report::ReportFolder;

#[derive(clap::Args, Debug)]
pub struct GalleryArgs {
    /// A rule file (.cga) or a folder of .glb/.gltf variants.
    #[arg(default_value = "rules/petronas.cga")]
    pub source: PathBuf,
    #[command(flatten)]
    pub analysis: AnalysisArgs,
    /// Output folder.
    #[arg(long, short = 'o', default_value = "out")]
    pub out: PathBuf,
    /// No progress bars.
    #[arg(long, short = 'q')]
    pub quiet: bool,
    #[command(flatten)]
    pub descriptors: DescriptorArgs,
    #[command(flatten)]
    pub gpu: GpuArgs,
}

/// What is sampled and how it is analysed: the flags `gallery` and `explore` share.
#[derive(clap::Args, Debug, Clone)]
pub struct AnalysisArgs {
    /// Random samples besides the default model (rule sets only).
    #[arg(long, default_value_t = 200, value_parser = clap::value_parser!(u64).range(0..=1_000_000))]
    pub samples: u64,
    /// Number of clusters K (at most the number of distinct vectors).
    #[arg(long, default_value_t = 14, value_parser = clap::value_parser!(u64).range(1..=1000))]
    pub clusters: u64,
    #[command(flatten)]
    pub restarts: RestartArgs,
    /// Seed of sampling and clustering.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Best-view viewpoints: AZIMUTHSxELEVATION_RINGS.
    #[arg(long, default_value = "32x4")]
    pub views: String,
    #[command(flatten)]
    pub resolution: ResolutionArgs,
    /// Centre thumbnail side in pixels; ring thumbnails are a third of it.
    #[arg(long, default_value_t = 480, value_parser = clap::value_parser!(u32).range(48..=2048))]
    pub thumb_res: u32,
    /// Pin an attribute in every sample, e.g. `--param floors=40` (repeatable).
    #[arg(long = "param", value_name = "NAME=VALUE")]
    pub params: Vec<String>,
    /// Start shape of every sample: a built-in name (RectM, ...) or a file of your own
    /// (FILE.obj, FILE.geojson); default: the rule file's `@StartShape` list.
    #[arg(long, value_name = "NAME|FILE")]
    pub start: Option<String>,
    #[command(flatten)]
    pub rule_file: crate::cli::RuleFileArgs,
    /// How samples are drawn: `uniform` (the paper) or `adaptive` (the same number analysed, 40 %
    /// uniform, the rest screened from CPU-derived candidates to cover the attribute space).
    #[arg(long, value_enum, default_value = "uniform")]
    pub sampling: SamplingMode,
}

impl AnalysisArgs {
    /// `--param` as (NAME, VALUE) pairs.
    pub fn pins(&self) -> anyhow::Result<Vec<(String, String)>> {
        self.params
            .iter()
            .map(|p| {
                p.split_once('=')
                    .map(|(k, v)| (k.trim().to_owned(), v.trim().to_owned()))
                    .ok_or_else(|| bad_input(format!("--param expects NAME=VALUE, got {p:?}")))
            })
            .collect()
    }

    pub fn config(&self) -> anyhow::Result<GalleryConfig> {
        Ok(GalleryConfig {
            views: parse_views(&self.views).map_err(bad_input)?,
            resolution: self.resolution.res,
            clusters: self.clusters as usize,
            restarts: self.restarts.restarts as usize,
            max_restarts: self.restarts.max_restarts.map(|m| m as usize),
            seed: self.seed,
            thumb_size: self.thumb_res,
        })
    }

    /// The samples of `source` (a rule file or a variant folder) these flags select.
    pub fn open_source(&self, source: &Path) -> anyhow::Result<SampleSource> {
        let pins = self.pins()?;
        if source.is_dir() {
            if !pins.is_empty() || self.start.is_some() || self.rule_file.is_set() {
                return Err(bad_input(
                    "--param, --start, --workspace and --start-rule apply to rule files, not to variant folders",
                ));
            }
            if self.sampling == SamplingMode::Adaptive {
                return Err(bad_input_error(crate::analysis::sampling::SampleError::AdaptiveNeedsRules));
            }
            return SampleSource::from_variants(source).map_err(sample_error);
        }
        let rules = self.rule_file.load(source, self.start.as_deref())?;
        SampleSource::from_rules(rules, self.samples as usize, self.seed, &pins).map_err(sample_error)
    }
}

pub fn run(args: &GalleryArgs) -> anyhow::Result<()> {
    let config = args.analysis.config()?;
    // Before the work: a folder that cannot take the report fails now, not after the run.
    let out = output_folder(&args.out).map_err(bad_input_error)?;
    let mut report_folder = ReportFolder::prepare(&out).map_err(bad_input_error)?;
    let mut source = args.analysis.open_source(&args.source)?;
    if !source.varies() {
        eprintln!(
            "note: {} has no @Range attribute and one start shape (or one variant): every sample equals the default, so the gallery shows one model",
            source.name()
        );
    }
    let mut engine = args.gpu.open_with(args.descriptors.descriptors)?;
    let show = !args.quiet && std::io::stderr().is_terminal();
    let bar: Mutex<Option<ProgressBar>> = Mutex::new(None);
    let progress = |event: ProgressEvent| {
        if !show {
            return;
        }
        let Ok(mut bar) = bar.lock() else { return };
        match event {
            ProgressEvent::Start { stage, total } => {
                let b = ProgressBar::new(total as u64);
                if let Ok(style) = ProgressStyle::with_template("{prefix:>20} [{bar:40}] {pos}/{len} {elapsed}") {
                    b.set_style(style.progress_chars("=> "));
                }
                b.set_prefix(stage);
                *bar = Some(b);
            }
            ProgressEvent::Advance { done } => {
                if let Some(b) = bar.as_ref() {
                    b.set_position(done as u64);
                }
            }
            ProgressEvent::Finish => {
                if let Some(b) = bar.take() {
                    b.finish();
                }
            }
        }
    };
    let samples = match args.analysis.sampling {
        SamplingMode::Uniform => Samples::Drawn(&source),
        SamplingMode::Adaptive => Samples::Adaptive(&mut source),
    };
    let data = run_gallery(&mut engine, samples, &config, &progress, &CancelToken::default(), Some(&mut report_folder))
        .map_err(|e| match e {
            GalleryError::Sample(e) => sample_error(e),
            // As when the report is written: the output folder is the user's.
            GalleryError::Report(e) => bad_input_error(e),
            e @ GalleryError::NoFaces(_) => bad_input_error(e),
            e @ (GalleryError::NotPrepared { .. } | GalleryError::ImageCount { .. }) => anyhow::Error::new(e),
        })?;
    let report_start = std::time::Instant::now();
    let files = report_folder.write(&data).map_err(bad_input_error)?;
    let report_ms = report_start.elapsed().as_secs_f64() * 1e3;

    let best = data.best_view.best();
    let sizes: Vec<String> = data.clustering.sizes.iter().map(|s| s.to_string()).collect();
    let stages: Vec<String> = data.timings_ms.iter().map(|(s, ms)| format!("{s} {ms:.0} ms")).collect();
    let index = files.iter().find(|f| f.ends_with("index.html")).unwrap_or(&out);
    println!(
        "{}: {} models analysed at {}² on {}. Best view: azimuth {:.2}°, elevation {:.2}° (view {} of {}, score {:.3}). \
         {} clusters, sizes {}; {} representatives around the default. Times: {}, report {:.0} ms. Report: {}",
        data.source,
        data.samples.len(),
        data.resolution,
        data.device,
        best.viewpoint.azimuth,
        best.viewpoint.elevation,
        data.best_view.index,
        data.best_view.views.len(),
        best.score,
        data.clustering.k(),
        sizes.join(" "),
        data.order.len(),
        stages.join(", "),
        report_ms,
        index.display()
    );
    Ok(())
}
