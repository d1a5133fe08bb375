//! The report: every output file of a gallery run, made from a [`GalleryData`] alone.
//!
//! A report appears whole or not at all. [`ReportFolder::prepare`] checks the output folder
//! before the work starts (it must be absent or hold a previous report and nothing else),
//! removes temporaries that dead runs left beside it, and creates a fresh staging folder next to
//! it. Every sample's Design-Explorer image goes into the staging folder as the pipeline renders
//! it ([`ReportFolder`] is its [`SampleImageSink`]), so no run holds them all in memory.
//! [`ReportFolder::write`] renders the other files in memory, writes them into the staging folder
//! and swaps that folder with the output folder in one rename; the previous report is then
//! deleted. A failure, an interrupt or a dropped [`ReportFolder`] removes the staging folder, and
//! the output folder keeps its previous report.

use std::borrow::Cow;
use std::fmt::Write as _;
use std::fs;
use std::io;
use std::path::{Path, PathBuf};

use base64::Engine as _;
use image::codecs::png::PngEncoder;
use image::{imageops, DynamicImage, ExtendedColorType, ImageEncoder, Rgba, RgbaImage};
use serde::ser::{Serialize, Serializer};

use super::pipeline::SampleImageSink;
use super::{GalleryData, SampleRecord};
use crate::analysis::attributes::ATTRIBUTE_NAMES;
use crate::analysis::sampling::SamplingMode;
use crate::files::{self, StagingDir};
use crate::model::gltf::encode_glb;
use crate::model::Model;
use crate::stats::cluster::DIMENSIONS;
use crate::stats::influence::Influence;
use crate::stats::layout::Rect;

// One module per output; they share this module's imports, names and helpers (`use super::*`),
// and this module sees what they export to it (`pub(super)`).
mod csv;
mod design_explorer;
mod html;
mod json;
mod models;
mod png;
mod svg;

use self::csv::*;
use self::design_explorer::*;
use self::html::*;
pub use self::json::gallery_json;
use self::models::*;
use self::png::*;
pub use self::svg::influence_svg;
use self::svg::*;

pub const GALLERY_PNG: &str = "gallery.png";
pub const CLUSTERS_PNG: &str = "clusters.png";
pub const PCA_SVG: &str = "pca.svg";
pub const BESTVIEW_SVG: &str = "bestview.svg";
pub const INDEX_HTML: &str = "index.html";
pub const SAMPLES_CSV: &str = "samples.csv";
pub const GALLERY_JSON: &str = "gallery.json";

/// Design Explorer's input: `data.csv` and one image per sample beside it.
pub const DESIGN_EXPLORER_DIR: &str = "design-explorer";
pub const DESIGN_EXPLORER_CSV: &str = "data.csv";
/// The shown models as `.glb` files, `sample-N.glb`.
pub const MODELS_DIR: &str = "models";

/// The files of a report: an existing folder holding only these, the two subfolders of
/// [`report_subfolder_entry`] and temporaries is a previous report that a new run may replace.
pub const REPORT_FILES: [&str; 7] =
    [GALLERY_PNG, CLUSTERS_PNG, PCA_SVG, BESTVIEW_SVG, INDEX_HTML, SAMPLES_CSV, GALLERY_JSON];

/// Whether `name` in report subfolder `dir` is a file a report writes there.
pub fn report_subfolder_entry(dir: &str, name: &str) -> bool {
    let numbered = |prefix: &str, ext: &str| {
        name.strip_prefix(prefix)
            .and_then(|rest| rest.strip_suffix(ext))
            .is_some_and(|n| !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()))
    };
    match dir {
        DESIGN_EXPLORER_DIR => name == DESIGN_EXPLORER_CSV || numbered("sample-", ".png"),
        MODELS_DIR => numbered("sample-", ".glb"),
        _ => false,
    }
}

fn sample_image_name(index: usize) -> String {
    format!("sample-{index}.png")
}

fn model_name(index: usize) -> String {
    format!("sample-{index}.glb")
}

#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error("cannot create the output folder {path}: {source}")]
    CreateDir { path: PathBuf, source: io::Error },
    #[error("the output folder {path} {reason}; name a new or empty folder, or one that holds only a previous report")]
    NotAReport { path: PathBuf, reason: String },
    #[error("cannot write {path}: {source}")]
    Write { path: PathBuf, source: io::Error },
    #[error("cannot move the new report into {path}: {source}")]
    Replace { path: PathBuf, source: io::Error },
    #[error("cannot encode {path}: {source}")]
    Png { path: PathBuf, source: image::ImageError },
    #[error("cannot serialise {path}: {source}")]
    Json { path: PathBuf, source: serde_json::Error },
    #[error("cannot make {path}: the gallery data is inconsistent: {reason}")]
    Inconsistent { path: PathBuf, reason: String },
}

/// An output folder checked and ready to receive a report.
pub struct ReportFolder {
    out_dir: PathBuf,
    staging: StagingDir,
    /// Which samples' Design-Explorer images are in the staging folder, by sample index.
    sample_images: Vec<bool>,
}

impl ReportFolder {
    /// Checks `out_dir`, cleans up after dead runs and creates the staging folder beside it
    /// (creating the parent folders when missing), with its subfolders.
    pub fn prepare(out_dir: &Path) -> Result<ReportFolder, ReportError> {
        check_out_dir(out_dir)?;
        let staging = StagingDir::create(out_dir)
            .map_err(|source| ReportError::CreateDir { path: out_dir.to_path_buf(), source })?;
        for dir in [DESIGN_EXPLORER_DIR, MODELS_DIR] {
            fs::create_dir(staging.path().join(dir))
                .map_err(|source| ReportError::CreateDir { path: out_dir.join(dir), source })?;
        }
        Ok(ReportFolder { out_dir: out_dir.to_path_buf(), staging, sample_images: Vec::new() })
    }

    /// The path a sample's Design-Explorer image has in the report, relative to its folder.
    fn sample_image_path(index: usize) -> String {
        format!("{DESIGN_EXPLORER_DIR}/{}", sample_image_name(index))
    }

    /// Writes the report and puts it in place of the output folder; returns the files' final
    /// paths. Every sample of `data` must have had its image put into this folder.
    pub fn write(self, data: &GalleryData) -> Result<Vec<PathBuf>, ReportError> {
        let at = |name: &str| self.out_dir.join(name);
        let images = self.sample_images.iter().filter(|&&written| written).count();
        if images != data.samples.len() || self.sample_images.len() != data.samples.len() {
            let path = at(DESIGN_EXPLORER_DIR);
            return Err(inconsistent(&path, format!("{images} images for {} samples", data.samples.len())));
        }
        let mut files: Vec<(String, Vec<u8>)> = vec![
            (GALLERY_PNG.into(), encode_canvas(gallery_image(data, &at(GALLERY_PNG))?, &at(GALLERY_PNG))?),
            (CLUSTERS_PNG.into(), encode_canvas(clusters_image(data, &at(CLUSTERS_PNG))?, &at(CLUSTERS_PNG))?),
            (PCA_SVG.into(), pca_svg(data, &at(PCA_SVG))?.into_bytes()),
            (BESTVIEW_SVG.into(), bestview_svg(data, &at(BESTVIEW_SVG))?.into_bytes()),
            (SAMPLES_CSV.into(), samples_csv(data, &at(SAMPLES_CSV))?.into_bytes()),
            (GALLERY_JSON.into(), gallery_json(data, &at(GALLERY_JSON))?),
            (INDEX_HTML.into(), index_html(data, &at(INDEX_HTML))?.into_bytes()),
        ];
        let explorer_csv = format!("{DESIGN_EXPLORER_DIR}/{DESIGN_EXPLORER_CSV}");
        files.push((explorer_csv.clone(), design_explorer_csv(data, &at(&explorer_csv))?.into_bytes()));
        for (index, model) in &data.models {
            let name = format!("{MODELS_DIR}/{}", model_name(*index));
            files.push((name.clone(), model_glb(data, *index, model, &at(&name))?));
        }
        for (name, bytes) in &files {
            let path = self.staging.path().join(name);
            files::write_synced(&path, bytes).map_err(|source| ReportError::Write { path: at(name), source })?;
        }
        // The folder is still checked: it may have changed during the run.
        check_out_dir(&self.out_dir)?;
        self.staging.commit().map_err(|source| ReportError::Replace { path: self.out_dir.clone(), source })?;
        let images = (0..data.samples.len()).map(Self::sample_image_path);
        Ok(files.iter().map(|(name, _)| at(name)).chain(images.map(|name| at(&name))).collect())
    }
}

impl SampleImageSink for ReportFolder {
    /// Encodes the image into the staging folder at once; only its "written" flag stays.
    fn put(&mut self, sample: usize, image: RgbaImage) -> Result<(), ReportError> {
        let name = Self::sample_image_path(sample);
        let bytes = encode_canvas(image, &self.out_dir.join(&name))?;
        let path = self.staging.path().join(&name);
        files::write_synced(&path, &bytes)
            .map_err(|source| ReportError::Write { path: self.out_dir.join(&name), source })?;
        if self.sample_images.len() <= sample {
            self.sample_images.resize(sample + 1, false);
        }
        self.sample_images[sample] = true;
        Ok(())
    }
}

/// Writes the report files into `out_dir` (created when missing), with `sample_images` (in
/// sample order) as Design Explorer's images, and returns their paths.
pub fn write_report(
    data: &GalleryData,
    sample_images: impl IntoIterator<Item = RgbaImage>,
    out_dir: &Path,
) -> Result<Vec<PathBuf>, ReportError> {
    let mut folder = ReportFolder::prepare(out_dir)?;
    for (index, image) in sample_images.into_iter().enumerate() {
        folder.put(index, image)?;
    }
    folder.write(data)
}

/// The output folder must be absent, or a folder (not a link to one) whose entries are all
/// report files or temporaries: replacing it must never delete anything else.
fn check_out_dir(out_dir: &Path) -> Result<(), ReportError> {
    let not_a_report = |reason: String| ReportError::NotAReport { path: out_dir.to_path_buf(), reason };
    let meta = match fs::symlink_metadata(out_dir) {
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(()),
        Err(source) => return Err(ReportError::CreateDir { path: out_dir.to_path_buf(), source }),
        Ok(meta) => meta,
    };
    if meta.file_type().is_symlink() {
        return Err(not_a_report("is a symbolic link".to_owned()));
    }
    if !meta.is_dir() {
        return Err(not_a_report("is not a folder".to_owned()));
    }
    let entries =
        fs::read_dir(out_dir).map_err(|source| ReportError::CreateDir { path: out_dir.to_path_buf(), source })?;
    for entry in entries {
        let entry = entry.map_err(|source| ReportError::CreateDir { path: out_dir.to_path_buf(), source })?;
        let name = entry.file_name().to_string_lossy().into_owned();
        let kind = entry.file_type().ok();
        let is_file = kind.is_some_and(|t| t.is_file());
        let is_dir = kind.is_some_and(|t| t.is_dir());
        if is_dir && (name == DESIGN_EXPLORER_DIR || name == MODELS_DIR) {
            check_report_subfolder(&entry.path(), &name).map_err(not_a_report)?;
        } else if !(is_file && (REPORT_FILES.contains(&name.as_str()) || files::is_temporary_of(&name, &REPORT_FILES)))
        {
            return Err(not_a_report(format!("holds `{name}`, which is not a report file")));
        }
    }
    Ok(())
}

/// A report subfolder may hold only the files a report writes there.
fn check_report_subfolder(path: &Path, dir: &str) -> Result<(), String> {
    let entries = fs::read_dir(path).map_err(|e| format!("has a `{dir}` folder that cannot be read: {e}"))?;
    for entry in entries {
        let entry = entry.map_err(|e| format!("has a `{dir}` folder that cannot be read: {e}"))?;
        let name = entry.file_name().to_string_lossy().into_owned();
        let is_file = entry.file_type().is_ok_and(|t| t.is_file());
        if !(is_file && report_subfolder_entry(dir, &name)) {
            return Err(format!("holds `{dir}/{name}`, which is not a report file"));
        }
    }
    Ok(())
}

fn inconsistent(path: &Path, reason: String) -> ReportError {
    ReportError::Inconsistent { path: path.to_path_buf(), reason }
}

// ------------------------------------------------------------------------------------------
// Colours

/// One colour per cluster (cycled past 20), shared by clusters.png and pca.svg so that a
/// cluster looks the same in both.
pub(super) const CLUSTER_COLOURS: [[u8; 3]; 20] = [
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [214, 39, 40],
    [148, 103, 189],
    [140, 86, 75],
    [227, 119, 194],
    [127, 127, 127],
    [188, 189, 34],
    [23, 190, 207],
    [174, 199, 232],
    [255, 187, 120],
    [152, 223, 138],
    [255, 152, 150],
    [197, 176, 213],
    [196, 156, 148],
    [247, 182, 210],
    [199, 199, 199],
    [219, 219, 141],
    [158, 218, 229],
];

fn cluster_colour(cluster: usize) -> [u8; 3] {
    CLUSTER_COLOURS[cluster % CLUSTER_COLOURS.len()]
}

fn hex([r, g, b]: [u8; 3]) -> String {
    format!("#{r:02x}{g:02x}{b:02x}")
}

/// Escapes text for HTML and XML alike (attribute values and content).
fn escape(text: &str) -> Cow<'_, str> {
    if !text.contains(['&', '<', '>', '"', '\'']) {
        return Cow::Borrowed(text);
    }
    let mut out = String::with_capacity(text.len() + 16);
    for c in text.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    Cow::Owned(out)
}
