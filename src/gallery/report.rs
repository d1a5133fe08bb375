//! The report: every output file of a gallery run, made from a [`GalleryData`] alone.
//!
//! A report appears whole or not at all. [`ReportFolder::prepare`] checks the output folder
//! before the work starts (it must be absent or hold a previous report and nothing else),
//! removes temporaries that dead runs left beside it, and creates a fresh staging folder next to
//! it. [`ReportFolder::write`] renders every file in memory, writes them into the staging folder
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

use super::{GalleryData, SampleRecord};
use crate::attributes::ATTRIBUTE_NAMES;
use crate::cluster::DIMENSIONS;
use crate::files::{self, StagingDir};
use crate::influence::Influence;
use crate::layout::Rect;
use crate::model::gltf::encode_glb;
use crate::model::Model;
use crate::sampling::SamplingMode;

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
}

impl ReportFolder {
    /// Checks `out_dir`, cleans up after dead runs and creates the staging folder beside it
    /// (creating the parent folders when missing).
    pub fn prepare(out_dir: &Path) -> Result<ReportFolder, ReportError> {
        check_out_dir(out_dir)?;
        let staging = StagingDir::create(out_dir)
            .map_err(|source| ReportError::CreateDir { path: out_dir.to_path_buf(), source })?;
        Ok(ReportFolder { out_dir: out_dir.to_path_buf(), staging })
    }

    /// Writes the report and puts it in place of the output folder; returns the files' final
    /// paths.
    pub fn write(self, data: &GalleryData) -> Result<Vec<PathBuf>, ReportError> {
        let at = |name: &str| self.out_dir.join(name);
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
        for (index, image) in data.sample_images.iter().enumerate() {
            let name = format!("{DESIGN_EXPLORER_DIR}/{}", sample_image_name(index));
            let bytes = encode_canvas(image.clone(), &at(&name))?;
            files.push((name, bytes));
        }
        for (index, model) in &data.models {
            let name = format!("{MODELS_DIR}/{}", model_name(*index));
            files.push((name.clone(), model_glb(data, *index, model, &at(&name))?));
        }
        for dir in [DESIGN_EXPLORER_DIR, MODELS_DIR] {
            let path = self.staging.path().join(dir);
            fs::create_dir(&path).map_err(|source| ReportError::CreateDir { path: at(dir), source })?;
        }
        for (name, bytes) in &files {
            let path = self.staging.path().join(name);
            files::write_synced(&path, bytes).map_err(|source| ReportError::Write { path: at(name), source })?;
        }
        // The folder is still checked: it may have changed during the run.
        check_out_dir(&self.out_dir)?;
        self.staging.commit().map_err(|source| ReportError::Replace { path: self.out_dir.clone(), source })?;
        Ok(files.iter().map(|(name, _)| at(name)).collect())
    }
}

/// Writes the report files into `out_dir` (created when missing) and returns their paths.
pub fn write_report(data: &GalleryData, out_dir: &Path) -> Result<Vec<PathBuf>, ReportError> {
    ReportFolder::prepare(out_dir)?.write(data)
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
        } else if !(is_file && (REPORT_FILES.contains(&name.as_str()) || files::is_temporary_name(&name))) {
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
const CLUSTER_COLOURS: [[u8; 3]; 20] = [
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

const WHITE: Rgba<u8> = Rgba([255, 255, 255, 255]);
const RING_GREY: [u8; 3] = [205, 205, 205];

// ------------------------------------------------------------------------------------------
// PNG images

fn encode_png(
    raw: &[u8],
    width: u32,
    height: u32,
    colour: ExtendedColorType,
    path: &Path,
) -> Result<Vec<u8>, ReportError> {
    let mut bytes = Vec::new();
    PngEncoder::new(&mut bytes)
        .write_image(raw, width, height, colour)
        .map_err(|source| ReportError::Png { path: path.to_path_buf(), source })?;
    Ok(bytes)
}

/// Opaque RGB: both canvases are on white, so an alpha channel would only add bytes.
fn encode_canvas(canvas: RgbaImage, path: &Path) -> Result<Vec<u8>, ReportError> {
    let rgb = DynamicImage::ImageRgba8(canvas).into_rgb8();
    encode_png(rgb.as_raw(), rgb.width(), rgb.height(), ExtendedColorType::Rgb8, path)
}

/// Draws `thumbnail` into `rect`, resized when its size differs, blended over what is there.
fn place(canvas: &mut RgbaImage, thumbnail: &RgbaImage, rect: Rect) {
    if rect.width == 0 || rect.height == 0 {
        return;
    }
    let fitted = if thumbnail.dimensions() == (rect.width, rect.height) {
        Cow::Borrowed(thumbnail)
    } else {
        Cow::Owned(imageops::resize(thumbnail, rect.width, rect.height, imageops::FilterType::Triangle))
    };
    imageops::overlay(canvas, fitted.as_ref(), i64::from(rect.x), i64::from(rect.y));
}

/// An anti-aliased circle line about two pixels wide.
fn draw_circle(canvas: &mut RgbaImage, centre: [f64; 2], radius: f64, colour: [u8; 3]) {
    let (w, h) = canvas.dimensions();
    let lo = |c: f64| (c - radius - 2.0).floor().max(0.0) as u32;
    let (x0, y0) = (lo(centre[0]), lo(centre[1]));
    let x1 = ((centre[0] + radius + 2.0).ceil() as u32).min(w);
    let y1 = ((centre[1] + radius + 2.0).ceil() as u32).min(h);
    for y in y0..y1 {
        for x in x0..x1 {
            let d = (f64::from(x) + 0.5 - centre[0]).hypot(f64::from(y) + 0.5 - centre[1]);
            let coverage = (1.0 - (d - radius).abs()).clamp(0.0, 1.0);
            if coverage > 0.0 {
                let p = canvas.get_pixel_mut(x, y);
                for (channel, c) in p.0.iter_mut().zip(colour) {
                    *channel = (f64::from(*channel) * (1.0 - coverage) + f64::from(c) * coverage).round() as u8;
                }
            }
        }
    }
}

fn fill_rect(canvas: &mut RgbaImage, rect: Rect, colour: [u8; 3]) {
    let (w, h) = canvas.dimensions();
    for y in rect.y..(rect.y + rect.height).min(h) {
        for x in rect.x..(rect.x + rect.width).min(w) {
            canvas.put_pixel(x, y, Rgba([colour[0], colour[1], colour[2], 255]));
        }
    }
}

/// Fig. 6: the default model in the centre, the representatives on the ring around it.
fn gallery_image(data: &GalleryData, path: &Path) -> Result<RgbaImage, ReportError> {
    let layout = &data.layout;
    let ring = &data.thumbnails.ring;
    if ring.len() != layout.ring.len() {
        return Err(inconsistent(path, format!("{} ring thumbnails for {} ring slots", ring.len(), layout.ring.len())));
    }
    let mut canvas = RgbaImage::from_pixel(layout.width.max(1), layout.height.max(1), WHITE);
    if !layout.ring.is_empty() {
        let centre = [f64::from(layout.width) / 2.0, f64::from(layout.height) / 2.0];
        draw_circle(&mut canvas, centre, layout.radius, RING_GREY);
    }
    place(&mut canvas, &data.thumbnails.center.image, layout.center);
    for (slot, thumbnail) in layout.ring.iter().zip(ring) {
        place(&mut canvas, &thumbnail.image, slot.rect);
    }
    Ok(canvas)
}

/// Side of a clusters.png cell when no cluster row has a thumbnail to take the size from.
const EMPTY_CELL: u32 = 32;

/// Fig. 5 left: one row per cluster, largest first; a bar as long as the cluster is large,
/// then its members nearest the centre first.
fn clusters_image(data: &GalleryData, path: &Path) -> Result<RgbaImage, ReportError> {
    let rows = &data.thumbnails.cluster_rows;
    let sizes = &data.clustering.sizes;
    if rows.len() > sizes.len() {
        return Err(inconsistent(path, format!("{} thumbnail rows for {} clusters", rows.len(), sizes.len())));
    }
    let thumbnails = rows.iter().flatten();
    let cell_w = thumbnails.clone().map(|t| t.image.width()).max().unwrap_or(EMPTY_CELL).max(1);
    let cell_h = thumbnails.map(|t| t.image.height()).max().unwrap_or(EMPTY_CELL).max(1);
    let gap = (cell_w.min(cell_h) / 8).max(2);
    let bar_max = 2 * cell_w;
    let columns = rows.iter().map(Vec::len).max().unwrap_or(0) as u32;
    let width = gap + bar_max + gap + columns * (cell_w + gap);
    let height = gap + sizes.len() as u32 * (cell_h + gap);
    let mut canvas = RgbaImage::from_pixel(width, height, WHITE);

    let largest = sizes.iter().copied().max().unwrap_or(1).max(1);
    let bar_h = (cell_h / 4).max(2);
    for (cluster, &size) in sizes.iter().enumerate() {
        let top = gap + cluster as u32 * (cell_h + gap);
        let bar_w = ((f64::from(bar_max) * size as f64 / largest as f64).round() as u32).clamp(1, bar_max);
        let bar = Rect { x: gap, y: top + (cell_h - bar_h) / 2, width: bar_w, height: bar_h };
        fill_rect(&mut canvas, bar, cluster_colour(cluster));
        for (column, thumbnail) in rows.get(cluster).into_iter().flatten().enumerate() {
            let x = 2 * gap + bar_max + column as u32 * (cell_w + gap);
            place(&mut canvas, &thumbnail.image, Rect { x, y: top, width: cell_w, height: cell_h });
        }
    }
    Ok(canvas)
}

// ------------------------------------------------------------------------------------------
// SVG figures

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

fn svg_open(out: &mut String, width: u32, height: u32, title: &str) {
    // Explicit width and height give the figure a natural size when an <img> shows it.
    let _ = write!(
        out,
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{width}\" height=\"{height}\" viewBox=\"0 0 {width} {height}\" \
         font-family=\"sans-serif\" font-size=\"12\">\n<title>{}</title>\n\
         <rect width=\"{width}\" height=\"{height}\" fill=\"#ffffff\"/>\n",
        escape(title)
    );
}

const PCA_W: u32 = 880;
const PCA_H: u32 = 640;
const PCA_X0: f64 = 70.0;
const PCA_Y0: f64 = 30.0;
const PCA_SIDE: f64 = 560.0;

/// Fig. 5 right: every sample in the PCA plane (+y up), coloured by cluster; the
/// representatives larger and numbered by ring slot, the default as a diamond.
fn pca_svg(data: &GalleryData, path: &Path) -> Result<String, ReportError> {
    let points = &data.pca_points;
    let assignment = &data.clustering.assignment;
    if points.len() != data.samples.len() || assignment.len() != data.samples.len() {
        return Err(inconsistent(
            path,
            format!(
                "{} PCA points and {} assignments for {} samples",
                points.len(),
                assignment.len(),
                data.samples.len()
            ),
        ));
    }
    let finite: Vec<&[f64; 2]> = points.iter().filter(|p| p[0].is_finite() && p[1].is_finite()).collect();
    let bound = |axis: usize, pick: fn(f64, f64) -> f64, start: f64| finite.iter().fold(start, |m, p| pick(m, p[axis]));
    let (min_x, max_x) = (bound(0, f64::min, f64::INFINITY), bound(0, f64::max, f64::NEG_INFINITY));
    let (min_y, max_y) = (bound(1, f64::min, f64::INFINITY), bound(1, f64::max, f64::NEG_INFINITY));
    // One scale for both axes keeps the plane's distances, which are the clustering distances.
    let span = if finite.is_empty() { 1.0 } else { (max_x - min_x).max(max_y - min_y) };
    let span = if span > 0.0 { span * 1.1 } else { 1.0 };
    let (mid_x, mid_y) = if finite.is_empty() { (0.0, 0.0) } else { ((min_x + max_x) / 2.0, (min_y + max_y) / 2.0) };
    let scale = PCA_SIDE / span;
    let px = |x: f64| PCA_X0 + PCA_SIDE / 2.0 + (x - mid_x) * scale;
    let py = |y: f64| PCA_Y0 + PCA_SIDE / 2.0 - (y - mid_y) * scale;

    let mut out = String::new();
    svg_open(&mut out, PCA_W, PCA_H, "Samples in the PCA plane");
    let (left, top, right, bottom) = (PCA_X0, PCA_Y0, PCA_X0 + PCA_SIDE, PCA_Y0 + PCA_SIDE);
    let _ = writeln!(
        out,
        "<rect x=\"{left}\" y=\"{top}\" width=\"{PCA_SIDE}\" height=\"{PCA_SIDE}\" fill=\"none\" stroke=\"#444\"/>"
    );
    for i in 0..=4 {
        let f = f64::from(i) / 4.0;
        let (x, y) = (left + f * PCA_SIDE, bottom - f * PCA_SIDE);
        let (vx, vy) = (mid_x + (f - 0.5) * span, mid_y + (f - 0.5) * span);
        let _ = writeln!(
            out,
            "<line x1=\"{x:.1}\" y1=\"{bottom}\" x2=\"{x:.1}\" y2=\"{:.1}\" stroke=\"#444\"/>\
             <text x=\"{x:.1}\" y=\"{:.1}\" text-anchor=\"middle\">{vx:.3}</text>\n\
             <line x1=\"{left}\" y1=\"{y:.1}\" x2=\"{:.1}\" y2=\"{y:.1}\" stroke=\"#444\"/>\
             <text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"end\">{vy:.3}</text>",
            bottom + 5.0,
            bottom + 18.0,
            left - 5.0,
            left - 7.0,
            y + 4.0
        );
    }
    if (min_x..=max_x).contains(&0.0) && (min_y..=max_y).contains(&0.0) {
        let _ = writeln!(
            out,
            "<g stroke=\"#ccc\" stroke-dasharray=\"4 4\"><line x1=\"{left}\" y1=\"{y:.1}\" x2=\"{right}\" y2=\"{y:.1}\"/>\
             <line x1=\"{x:.1}\" y1=\"{top}\" x2=\"{x:.1}\" y2=\"{bottom}\"/></g>",
            x = px(0.0),
            y = py(0.0)
        );
    }
    let _ = writeln!(
        out,
        "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\" font-size=\"14\">PC 1</text>\n\
         <text transform=\"translate({:.1} {:.1}) rotate(-90)\" text-anchor=\"middle\" font-size=\"14\">PC 2</text>",
        left + PCA_SIDE / 2.0,
        bottom + 38.0,
        left - 52.0,
        top + PCA_SIDE / 2.0
    );

    let slot_of = |sample: usize| data.order.iter().position(|&s| s == sample);
    let drawable = |i: usize| points[i][0].is_finite() && points[i][1].is_finite();
    let _ = writeln!(out, "<g fill-opacity=\"0.75\">");
    for i in (0..points.len()).filter(|&i| drawable(i) && i != 0 && slot_of(i).is_none()) {
        let _ = writeln!(
            out,
            "<circle cx=\"{:.2}\" cy=\"{:.2}\" r=\"3\" fill=\"{}\"><title>sample {i}, cluster {}</title></circle>",
            px(points[i][0]),
            py(points[i][1]),
            hex(cluster_colour(assignment[i])),
            assignment[i]
        );
    }
    let _ = writeln!(out, "</g>");
    for (slot, &sample) in data.order.iter().enumerate() {
        if sample >= points.len() || !drawable(sample) {
            return Err(inconsistent(path, format!("ring slot {slot} shows sample {sample}, which has no PCA point")));
        }
        let (x, y) = (px(points[sample][0]), py(points[sample][1]));
        let _ = writeln!(
            out,
            "<circle cx=\"{x:.2}\" cy=\"{y:.2}\" r=\"7\" fill=\"{}\" stroke=\"#222\" stroke-width=\"1.5\">\
             <title>representative, ring slot {}: sample {sample}, cluster {}</title></circle>\
             <text x=\"{:.2}\" y=\"{:.2}\" font-size=\"11\">{}</text>",
            hex(cluster_colour(assignment[sample])),
            slot + 1,
            assignment[sample],
            x + 9.0,
            y - 6.0,
            slot + 1
        );
    }
    if !points.is_empty() && drawable(0) {
        let (x, y) = (px(points[0][0]), py(points[0][1]));
        let _ = writeln!(
            out,
            "<path d=\"M {x:.2} {:.2} L {:.2} {y:.2} L {x:.2} {:.2} L {:.2} {y:.2} Z\" fill=\"{}\" stroke=\"#000\" \
             stroke-width=\"2.5\"><title>default model: sample 0, cluster {}</title></path>",
            y - 10.0,
            x + 10.0,
            y + 10.0,
            x - 10.0,
            hex(cluster_colour(assignment[0])),
            assignment[0]
        );
    }

    let legend_x = right + 30.0;
    let _ = writeln!(
        out,
        "<g font-size=\"12\">\
         <path d=\"M {lx:.1} {:.1} l 7 7 l -7 7 l -7 -7 Z\" fill=\"#fff\" stroke=\"#000\" stroke-width=\"2\"/>\
         <text x=\"{:.1}\" y=\"{:.1}\">default</text>\
         <circle cx=\"{lx:.1}\" cy=\"{:.1}\" r=\"6\" fill=\"#fff\" stroke=\"#222\" stroke-width=\"1.5\"/>\
         <text x=\"{:.1}\" y=\"{:.1}\">representative (ring slot)</text>",
        top,
        legend_x + 14.0,
        top + 11.0,
        top + 30.0,
        legend_x + 14.0,
        top + 34.0,
        lx = legend_x
    );
    for (cluster, size) in data.clustering.sizes.iter().enumerate() {
        let y = top + 58.0 + cluster as f64 * 18.0;
        let _ = writeln!(
            out,
            "<circle cx=\"{legend_x:.1}\" cy=\"{y:.1}\" r=\"5\" fill=\"{}\"/><text x=\"{:.1}\" y=\"{:.1}\">cluster {cluster}: {size}</text>",
            hex(cluster_colour(cluster)),
            legend_x + 14.0,
            y + 4.0
        );
    }
    let _ = writeln!(out, "</g>\n</svg>");
    Ok(out)
}

const BV_X0: f64 = 60.0;
const BV_Y0: f64 = 40.0;
const BV_PLOT_W: f64 = 680.0;
const BV_PLOT_H: f64 = 320.0;
const BV_THUMB: f64 = 240.0;
const BV_W: u32 = 1180;
const BV_H: u32 = 440;

/// One line colour per attribute, none of them black (the score's).
const ATTRIBUTE_COLOURS: [[u8; 3]; 8] = [
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [214, 39, 40],
    [148, 103, 189],
    [140, 86, 75],
    [227, 119, 194],
    [23, 190, 207],
];

/// Fig. 3: the normalised attributes (thin) and the score (thick) per viewpoint, the best one
/// marked, and the default model's thumbnail from that view.
fn bestview_svg(data: &GalleryData, path: &Path) -> Result<String, ReportError> {
    let views = &data.best_view.views;
    let best = data.best_view.index;
    if best >= views.len() {
        return Err(inconsistent(path, format!("best view {best} of {} viewpoints", views.len())));
    }
    let thumbnail = &data.thumbnails.center.image;
    let png = encode_png(thumbnail.as_raw(), thumbnail.width(), thumbnail.height(), ExtendedColorType::Rgba8, path)?;

    // Band centres, so that a single viewpoint still sits inside the plot.
    let x = |i: usize| BV_X0 + BV_PLOT_W * (i as f64 + 0.5) / views.len() as f64;
    let y = |v: f64| BV_Y0 + BV_PLOT_H * (1.0 - v.clamp(0.0, 1.0));
    let (left, top, right, bottom) = (BV_X0, BV_Y0, BV_X0 + BV_PLOT_W, BV_Y0 + BV_PLOT_H);

    let mut out = String::new();
    svg_open(&mut out, BV_W, BV_H, "Best view: normalised attributes and score per viewpoint");
    let _ = writeln!(
        out,
        "<rect x=\"{left}\" y=\"{top}\" width=\"{BV_PLOT_W}\" height=\"{BV_PLOT_H}\" fill=\"none\" stroke=\"#444\"/>"
    );
    for i in 0..=4 {
        let v = f64::from(i) / 4.0;
        let _ = writeln!(
            out,
            "<line x1=\"{left}\" y1=\"{yy:.1}\" x2=\"{right}\" y2=\"{yy:.1}\" stroke=\"#eee\"/>\
             <text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"end\">{v:.2}</text>",
            left - 6.0,
            y(v) + 4.0,
            yy = y(v)
        );
    }

    // Viewpoints run azimuth-fastest within each elevation ring: separate and label the rings.
    let mut ring_start = 0;
    for i in 1..=views.len() {
        if i < views.len() && views[i].viewpoint.elevation == views[ring_start].viewpoint.elevation {
            continue;
        }
        let ring_left = BV_X0 + BV_PLOT_W * ring_start as f64 / views.len() as f64;
        let ring_right = BV_X0 + BV_PLOT_W * i as f64 / views.len() as f64;
        if ring_start > 0 {
            let _ = writeln!(
                out,
                "<line x1=\"{ring_left:.1}\" y1=\"{top}\" x2=\"{ring_left:.1}\" y2=\"{bottom}\" stroke=\"#999\"/>"
            );
        }
        let _ = writeln!(
            out,
            "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\" fill=\"#555\">elevation {}°</text>",
            (ring_left + ring_right) / 2.0,
            top - 8.0,
            views[ring_start].viewpoint.elevation
        );
        ring_start = i;
    }
    let label_every = views.len().div_ceil(16).max(1);
    for (i, view) in views.iter().enumerate().filter(|(i, _)| i % label_every == 0) {
        let _ = writeln!(
            out,
            "<line x1=\"{xx:.1}\" y1=\"{bottom}\" x2=\"{xx:.1}\" y2=\"{:.1}\" stroke=\"#444\"/>\
             <text x=\"{xx:.1}\" y=\"{:.1}\" text-anchor=\"middle\" font-size=\"10\">{}°</text>",
            bottom + 4.0,
            bottom + 16.0,
            view.viewpoint.azimuth,
            xx = x(i)
        );
    }
    let _ = writeln!(
        out,
        "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\">viewpoint (azimuth)</text>\n\
         <text transform=\"translate({:.1} {:.1}) rotate(-90)\" text-anchor=\"middle\">normalised attribute, score</text>",
        left + BV_PLOT_W / 2.0,
        bottom + 36.0,
        left - 40.0,
        top + BV_PLOT_H / 2.0
    );

    let polyline = |value: &dyn Fn(usize) -> f64| -> String {
        (0..views.len()).map(|i| format!("{:.2},{:.2}", x(i), y(value(i)))).collect::<Vec<_>>().join(" ")
    };
    for (j, colour) in ATTRIBUTE_COLOURS.iter().enumerate() {
        let _ = writeln!(
            out,
            "<polyline points=\"{}\" fill=\"none\" stroke=\"{}\" stroke-width=\"1.2\" stroke-opacity=\"0.85\"/>",
            polyline(&|i| f64::from(views[i].normalized[j])),
            hex(*colour)
        );
    }
    let _ = writeln!(
        out,
        "<polyline points=\"{}\" fill=\"none\" stroke=\"#000\" stroke-width=\"3\"/>",
        polyline(&|i| f64::from(views[i].score))
    );

    let chosen = &views[best];
    let bx = x(best);
    let _ = writeln!(
        out,
        "<line x1=\"{bx:.2}\" y1=\"{top}\" x2=\"{bx:.2}\" y2=\"{bottom}\" stroke=\"#e4002b\" stroke-width=\"2\" stroke-dasharray=\"6 3\"/>\
         <circle cx=\"{bx:.2}\" cy=\"{:.2}\" r=\"5\" fill=\"#e4002b\"/>\
         <text x=\"{:.1}\" y=\"{:.1}\" fill=\"#e4002b\" text-anchor=\"{}\">best: view {best}, azimuth {}°, elevation {}°, score {:.3}</text>",
        y(f64::from(chosen.score)),
        if bx < left + BV_PLOT_W / 2.0 { bx + 6.0 } else { bx - 6.0 },
        top + 14.0,
        if bx < left + BV_PLOT_W / 2.0 { "start" } else { "end" },
        chosen.viewpoint.azimuth,
        chosen.viewpoint.elevation,
        chosen.score
    );

    let legend_x = right + 20.0;
    for (j, name) in ATTRIBUTE_NAMES.iter().enumerate() {
        let ly = top + 10.0 + j as f64 * 20.0;
        let _ = writeln!(
            out,
            "<line x1=\"{legend_x:.1}\" y1=\"{ly:.1}\" x2=\"{:.1}\" y2=\"{ly:.1}\" stroke=\"{}\" stroke-width=\"2\"/>\
             <text x=\"{:.1}\" y=\"{:.1}\">a{} {}</text>",
            legend_x + 22.0,
            hex(ATTRIBUTE_COLOURS[j]),
            legend_x + 28.0,
            ly + 4.0,
            j + 1,
            escape(name)
        );
    }
    let ly = top + 10.0 + ATTRIBUTE_NAMES.len() as f64 * 20.0;
    let _ = writeln!(
        out,
        "<line x1=\"{legend_x:.1}\" y1=\"{ly:.1}\" x2=\"{:.1}\" y2=\"{ly:.1}\" stroke=\"#000\" stroke-width=\"3\"/>\
         <text x=\"{:.1}\" y=\"{:.1}\" font-weight=\"bold\">score</text>",
        legend_x + 22.0,
        legend_x + 28.0,
        ly + 4.0
    );

    let thumb_x = f64::from(BV_W) - BV_THUMB - 20.0;
    let _ = writeln!(
        out,
        "<rect x=\"{thumb_x:.1}\" y=\"{top}\" width=\"{BV_THUMB}\" height=\"{BV_THUMB}\" fill=\"none\" stroke=\"#ccc\"/>\
         <image x=\"{thumb_x:.1}\" y=\"{top}\" width=\"{BV_THUMB}\" height=\"{BV_THUMB}\" href=\"data:image/png;base64,{}\"/>\
         <text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\">best view (view {best})</text>\n</svg>",
        base64::engine::general_purpose::STANDARD.encode(&png),
        thumb_x + BV_THUMB / 2.0,
        top + BV_THUMB + 18.0
    );
    Ok(out)
}

// ------------------------------------------------------------------------------------------
// Tables

/// A CSV field, quoted when it holds a separator, a quote or a line break (RFC 4180). A field
/// that a spreadsheet would run as a formula (it starts with `=`, `+`, `-`, `@`, a tab or a
/// carriage return and is not a number) gets a leading `'`, which makes it text.
fn csv_field(text: &str) -> Cow<'_, str> {
    let formula = text.starts_with(['=', '+', '-', '@', '\t', '\r']) && text.parse::<f64>().is_err();
    let text = if formula { Cow::Owned(format!("'{text}")) } else { Cow::Borrowed(text) };
    if text.contains([',', '"', '\n', '\r']) {
        Cow::Owned(format!("\"{}\"", text.replace('"', "\"\"")))
    } else {
        text
    }
}

/// One row per sample: index, start shape, parameters, cluster, a1..a8 (cluster variant).
/// Floats use `Display`, the shortest text that reads back to the same f32.
/// Every sample with its cluster, after checking that the record agrees with itself.
fn samples_with_clusters<'a>(
    data: &'a GalleryData,
    path: &Path,
) -> Result<impl Iterator<Item = (&'a SampleRecord, usize)>, ReportError> {
    let assignment = &data.clustering.assignment;
    if assignment.len() != data.samples.len() {
        return Err(inconsistent(path, format!("{} assignments for {} samples", assignment.len(), data.samples.len())));
    }
    if let Some(sample) = data.samples.iter().find(|s| s.params.len() != data.param_names.len()) {
        return Err(inconsistent(
            path,
            format!(
                "sample {} has {} parameter values for {} names",
                sample.index,
                sample.params.len(),
                data.param_names.len()
            ),
        ));
    }
    Ok(data.samples.iter().zip(assignment.iter().copied()))
}

/// `design-explorer/data.csv`: Design Explorer's columns, `in:` per parameter (the start shape
/// included), `out:` per attribute and the cluster, `img` the sample's image beside it.
fn design_explorer_csv(data: &GalleryData, path: &Path) -> Result<String, ReportError> {
    if data.sample_images.len() != data.samples.len() {
        return Err(inconsistent(
            path,
            format!("{} images for {} samples", data.sample_images.len(), data.samples.len()),
        ));
    }
    let mut out = String::from("in:start_shape");
    for name in &data.param_names {
        let _ = write!(out, ",{}", csv_field(&format!("in:{name}")));
    }
    for j in 1..=ATTRIBUTE_NAMES.len() {
        let _ = write!(out, ",out:a{j}");
    }
    out.push_str(",out:cluster,img\n");
    for (sample, cluster) in samples_with_clusters(data, path)? {
        out.push_str(&csv_field(&sample.start_shape));
        for value in &sample.params {
            let _ = write!(out, ",{}", csv_field(value));
        }
        for a in sample.vector.0 {
            let _ = write!(out, ",{a}");
        }
        let _ = writeln!(out, ",{cluster},{}", sample_image_name(sample.index));
    }
    Ok(out)
}

/// A shown model as `.glb`, its parameters and start shape in the scene's extras.
fn model_glb(data: &GalleryData, index: usize, model: &Model, path: &Path) -> Result<Vec<u8>, ReportError> {
    let sample = data
        .samples
        .get(index)
        .ok_or_else(|| inconsistent(path, format!("model of sample {index} of {}", data.samples.len())))?;
    let params: serde_json::Map<String, serde_json::Value> =
        data.param_names.iter().cloned().zip(sample.params.iter().map(|v| serde_json::json!(v))).collect();
    let extras = serde_json::json!({"params": params, "start_shape": sample.start_shape, "sample": index});
    encode_glb(model, &extras, path).map_err(|e| inconsistent(path, e.to_string()))
}

fn samples_csv(data: &GalleryData, path: &Path) -> Result<String, ReportError> {
    let rows = samples_with_clusters(data, path)?;
    let mut out = String::from("index,start_shape");
    for name in &data.param_names {
        out.push(',');
        out.push_str(&csv_field(name));
    }
    out.push_str(",cluster");
    for j in 1..=ATTRIBUTE_NAMES.len() {
        let _ = write!(out, ",a{j}");
    }
    out.push('\n');
    for (sample, cluster) in rows {
        let _ = write!(out, "{},{}", sample.index, csv_field(&sample.start_shape));
        for value in &sample.params {
            out.push(',');
            out.push_str(&csv_field(value));
        }
        let _ = write!(out, ",{cluster}");
        for a in sample.vector.0 {
            let _ = write!(out, ",{a}");
        }
        out.push('\n');
    }
    Ok(out)
}

/// The stages in pipeline order as a JSON object.
struct Timings<'a>(&'a [(String, f64)]);

impl Serialize for Timings<'_> {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.collect_map(self.0.iter().map(|(stage, ms)| (stage, ms)))
    }
}

#[derive(serde::Serialize)]
struct BestViewRecord {
    index: usize,
    azimuth: f32,
    elevation: f32,
    score: f32,
    attributes: [f32; 8],
    normalized: [f32; 8],
}

#[derive(serde::Serialize)]
struct ClusterRecord<'a> {
    size: usize,
    /// Sample 0 for the default's cluster, else the member nearest the centre.
    representative: usize,
    center: [f32; 8],
    members: &'a [usize],
}

#[derive(serde::Serialize)]
struct RectRecord {
    x: u32,
    y: u32,
    width: u32,
    height: u32,
}

impl From<Rect> for RectRecord {
    fn from(r: Rect) -> Self {
        Self { x: r.x, y: r.y, width: r.width, height: r.height }
    }
}

#[derive(serde::Serialize)]
struct SlotRecord {
    sample: usize,
    pca_angle: f64,
    rect: RectRecord,
}

#[derive(serde::Serialize)]
struct LayoutRecord {
    width: u32,
    height: u32,
    radius: f64,
    center: RectRecord,
    ring: Vec<SlotRecord>,
}

/// The machine-readable run record. Struct fields serialise in declaration order, so the file
/// is byte-identical for identical runs; the timings, the one part that is not, come last.
#[derive(serde::Serialize)]
struct RunRecord<'a> {
    source: &'a str,
    device: &'a str,
    seed: u64,
    resolution: u32,
    samples: usize,
    param_names: &'a [String],
    sampling: SamplingMode,
    influence: &'a [Influence],
    best_view: BestViewRecord,
    default_cluster: usize,
    inertia: f64,
    clusters: Vec<ClusterRecord<'a>>,
    order: &'a [usize],
    layout: LayoutRecord,
    pca_points: &'a [[f64; 2]],
    timings_ms: Timings<'a>,
}

/// The bytes of `gallery.json` (the explorer's gallery records extend it); `path` names the file in errors.
pub fn gallery_json(data: &GalleryData, path: &Path) -> Result<Vec<u8>, ReportError> {
    let c = &data.clustering;
    let best = data.best_view.views.get(data.best_view.index).ok_or_else(|| {
        inconsistent(path, format!("best view {} of {} viewpoints", data.best_view.index, data.best_view.views.len()))
    })?;
    if c.representatives.len() != c.sizes.len() || c.members.len() != c.sizes.len() || c.centers.len() != c.sizes.len()
    {
        return Err(inconsistent(path, format!("cluster tables of different lengths ({} clusters)", c.sizes.len())));
    }
    if data.order.len() != data.layout.ring.len() {
        return Err(inconsistent(
            path,
            format!("{} ordered representatives for {} ring slots", data.order.len(), data.layout.ring.len()),
        ));
    }
    let record = RunRecord {
        source: &data.source,
        device: &data.device,
        seed: data.seed,
        resolution: data.resolution,
        samples: data.samples.len(),
        param_names: &data.param_names,
        sampling: data.sampling,
        influence: &data.influence,
        best_view: BestViewRecord {
            index: data.best_view.index,
            azimuth: best.viewpoint.azimuth,
            elevation: best.viewpoint.elevation,
            score: best.score,
            attributes: best.attributes.0,
            normalized: best.normalized,
        },
        default_cluster: c.default_cluster,
        inertia: c.inertia,
        clusters: (0..c.sizes.len())
            .map(|k| ClusterRecord {
                size: c.sizes[k],
                representative: c.representatives[k],
                center: c.centers[k],
                members: &c.members[k],
            })
            .collect(),
        order: &data.order,
        layout: LayoutRecord {
            width: data.layout.width,
            height: data.layout.height,
            radius: data.layout.radius,
            center: data.layout.center.into(),
            ring: data
                .layout
                .ring
                .iter()
                .zip(&data.order)
                .map(|(slot, &sample)| SlotRecord { sample, pca_angle: slot.pca_angle, rect: slot.rect.into() })
                .collect(),
        },
        pca_points: &data.pca_points,
        timings_ms: Timings(&data.timings_ms),
    };
    let mut bytes =
        serde_json::to_vec_pretty(&record).map_err(|source| ReportError::Json { path: path.to_path_buf(), source })?;
    bytes.push(b'\n');
    Ok(bytes)
}

const INFLUENCE_CELL: f64 = 44.0;
const INFLUENCE_LABELS: f64 = 150.0;

/// Parameters × (all, a1..a8) as a grid of cells shaded by the index, the value written in each.
fn influence_svg(influence: &[Influence]) -> String {
    let columns = DIMENSIONS + 1;
    let width = (INFLUENCE_LABELS + INFLUENCE_CELL * columns as f64 + 10.0) as u32;
    let height = (30.0 + INFLUENCE_CELL * influence.len() as f64 + 10.0) as u32;
    let mut out = String::new();
    svg_open(&mut out, width, height, "first-order sensitivity of each attribute to each parameter");
    let heads = std::iter::once("all").chain(ATTRIBUTE_NAMES.iter().copied());
    for (c, name) in heads.enumerate() {
        let x = INFLUENCE_LABELS + INFLUENCE_CELL * (c as f64 + 0.5);
        let _ = writeln!(out, "<text x=\"{x:.1}\" y=\"20\" text-anchor=\"middle\">{}</text>", escape(name));
    }
    for (r, entry) in influence.iter().enumerate() {
        let y = 30.0 + INFLUENCE_CELL * r as f64;
        let _ = writeln!(
            out,
            "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"end\">{}</text>",
            INFLUENCE_LABELS - 8.0,
            y + INFLUENCE_CELL * 0.5 + 4.0,
            escape(&entry.param)
        );
        for (c, value) in std::iter::once(entry.total).chain(entry.attributes).enumerate() {
            let x = INFLUENCE_LABELS + INFLUENCE_CELL * c as f64;
            // White at 0 to dark blue at 1; the text turns white where the cell is dark.
            let shade = |full: f64| (255.0 - (255.0 - full) * value.clamp(0.0, 1.0)).round() as u8;
            let fill = hex([shade(31.0), shade(78.0), shade(140.0)]);
            let ink = if value > 0.55 { "#ffffff" } else { "#222222" };
            let _ = writeln!(
                out,
                "<rect x=\"{x:.1}\" y=\"{y:.1}\" width=\"{w:.1}\" height=\"{w:.1}\" fill=\"{fill}\" stroke=\"#dddddd\"/>\
                 <text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\" fill=\"{ink}\">{value:.2}</text>",
                x + INFLUENCE_CELL * 0.5,
                y + INFLUENCE_CELL * 0.5 + 4.0,
                w = INFLUENCE_CELL
            );
        }
    }
    out.push_str("</svg>\n");
    out
}

// ------------------------------------------------------------------------------------------
// The page

const STYLE: &str = "body{font-family:sans-serif;margin:2em;color:#222;max-width:1400px}\
img{max-width:100%;height:auto;border:1px solid #ddd;margin:0.5em 0}\
table{border-collapse:collapse;margin:0.5em 0 1.5em}\
th,td{border:1px solid #ccc;padding:0.25em 0.6em;text-align:left}\
td.num{text-align:right;font-variant-numeric:tabular-nums}\
th{background:#f3f3f3}.meta td:first-child{font-weight:bold}";

/// Marks the body with how many images loaded (`data-images-ok="loaded/total"`) and which did
/// not, so that a headless browser test can read the result from the dumped DOM.
const IMAGE_CHECK: &str = "window.addEventListener('load', function () {\n\
  var images = Array.prototype.slice.call(document.images);\n\
  var failed = images.filter(function (i) { return !(i.complete && i.naturalWidth > 0); });\n\
  document.body.setAttribute('data-images-ok', (images.length - failed.length) + '/' + images.length);\n\
  document.body.setAttribute('data-images-failed', failed.map(function (i) { return i.getAttribute('src'); }).join(' '));\n\
});";

/// `value` with `decimals` places when it is a number and a precision is known, else as it is.
fn rounded(value: &str, decimals: Option<usize>) -> String {
    match (decimals, value.parse::<f64>()) {
        (Some(d), Ok(v)) if v.is_finite() => format!("{v:.d$}"),
        _ => value.to_owned(),
    }
}

fn row(out: &mut String, cells: &[(&str, bool)]) {
    out.push_str("<tr>");
    for (text, numeric) in cells {
        let _ = write!(out, "{}{}</td>", if *numeric { "<td class=\"num\">" } else { "<td>" }, escape(text));
    }
    out.push_str("</tr>\n");
}

fn header(out: &mut String, names: &[&str]) {
    out.push_str("<tr>");
    for name in names {
        let _ = write!(out, "<th>{}</th>", escape(name));
    }
    out.push_str("</tr>\n");
}

fn index_html(data: &GalleryData, path: &Path) -> Result<String, ReportError> {
    let c = &data.clustering;
    let best = data.best_view.views.get(data.best_view.index).ok_or_else(|| {
        inconsistent(path, format!("best view {} of {} viewpoints", data.best_view.index, data.best_view.views.len()))
    })?;
    let mut out = String::new();
    let _ = write!(
        out,
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>Thumbnail gallery: {}</title>\n\
         <style>{STYLE}</style>\n</head>\n<body data-images-ok=\"pending\">\n<h1>Thumbnail gallery</h1>\n",
        escape(&data.source)
    );

    out.push_str("<table class=\"meta\">\n");
    for (name, value) in [
        ("source", data.source.clone()),
        ("device", data.device.clone()),
        ("seed", data.seed.to_string()),
        ("samples", data.samples.len().to_string()),
        ("clusters", c.sizes.len().to_string()),
        ("analysis resolution", format!("{0}×{0}", data.resolution)),
    ] {
        row(&mut out, &[(name, false), (&value, false)]);
    }
    out.push_str("</table>\n");

    // Each thumbnail of gallery.png links to its representative's row below.
    let mut map = String::from("<map name=\"gallery-map\">");
    let areas = std::iter::once((data.layout.center, 0))
        .chain(data.layout.ring.iter().map(|s| s.rect).zip(data.order.iter().copied()));
    for (r, sample) in areas {
        let _ = write!(
            map,
            "<area shape=\"rect\" coords=\"{},{},{},{}\" href=\"#sample-{sample}\" alt=\"sample {sample}\">",
            r.x,
            r.y,
            r.x + r.width,
            r.y + r.height
        );
    }
    map.push_str("</map>\n");
    let _ = write!(
        out,
        "<h2>Gallery</h2>\n<p>The default model in the centre; around it one representative per other cluster, \
         clockwise from 12 o'clock in the order of their PCA direction from the default.</p>\n\
         <img src=\"{GALLERY_PNG}\" alt=\"thumbnail gallery\" usemap=\"#gallery-map\">\n{map}\
         <h2>Clusters</h2>\n<p>One row per cluster, largest first; the bar is proportional to the cluster's size, \
         the members are ordered by distance to the cluster centre.</p>\n\
         <img src=\"{CLUSTERS_PNG}\" alt=\"cluster rows\">\n\
         <img src=\"{PCA_SVG}\" alt=\"samples in the PCA plane\">\n"
    );

    out.push_str("<h2>Representatives</h2>\n<table>\n");
    let mut columns = vec!["ring slot", "sample", "cluster", "cluster size", "start shape"];
    columns.extend(data.param_names.iter().map(String::as_str));
    columns.push("model");
    header(&mut out, &columns);
    let shown = std::iter::once(("centre".to_string(), 0))
        .chain(data.order.iter().enumerate().map(|(slot, &s)| ((slot + 1).to_string(), s)));
    for (slot, sample_index) in shown {
        let sample = data.samples.get(sample_index).ok_or_else(|| {
            inconsistent(path, format!("representative {sample_index} of {} samples", data.samples.len()))
        })?;
        let cluster = c.assignment.get(sample_index).copied().ok_or_else(|| {
            inconsistent(path, format!("sample {sample_index} has no cluster ({} assignments)", c.assignment.len()))
        })?;
        let size = c.sizes.get(cluster).copied().ok_or_else(|| {
            inconsistent(path, format!("sample {sample_index} is in cluster {cluster} of {}", c.sizes.len()))
        })?;
        let (index, cluster, size) = (sample.index.to_string(), cluster.to_string(), size.to_string());
        let mut cells =
            vec![(slot.as_str(), false), (&index, true), (&cluster, true), (&size, true), (&sample.start_shape, false)];
        let shown: Vec<String> = sample.params.iter().zip(&data.param_decimals).map(|(p, d)| rounded(p, *d)).collect();
        cells.extend(shown.iter().map(|p| (p.as_str(), true)));
        // The row is the representative's anchor; its model is linked in the last cell.
        let mut cells_html = String::new();
        row(&mut cells_html, &cells);
        let model = if data.models.iter().any(|(i, _)| *i == sample_index) {
            format!("<td><a href=\"{MODELS_DIR}/{0}\">{0}</a></td>", model_name(sample_index))
        } else {
            "<td></td>".to_owned()
        };
        let cells_html = cells_html.trim_end().trim_start_matches("<tr>").trim_end_matches("</tr>");
        let _ = writeln!(out, "<tr id=\"sample-{sample_index}\">{cells_html}{model}</tr>");
    }
    out.push_str("</table>\n");

    let _ = write!(
        out,
        "<h2>Best view</h2>\n<img src=\"{BESTVIEW_SVG}\" alt=\"attributes and score per viewpoint\">\n<table>\n"
    );
    header(&mut out, &["index", "azimuth", "elevation", "score"]);
    row(
        &mut out,
        &[
            (&data.best_view.index.to_string(), true),
            (&format!("{}°", best.viewpoint.azimuth), true),
            (&format!("{}°", best.viewpoint.elevation), true),
            (&format!("{:.4}", best.score), true),
        ],
    );
    out.push_str("</table>\n<table>\n");
    let mut names = vec!["attribute"];
    names.extend(ATTRIBUTE_NAMES);
    header(&mut out, &names);
    for (label, values) in [("value", best.attributes.0), ("normalised", best.normalized)] {
        let texts: Vec<String> = values.iter().map(|v| format!("{v:.4}")).collect();
        let mut cells = vec![(label, false)];
        cells.extend(texts.iter().map(|t| (t.as_str(), true)));
        row(&mut out, &cells);
    }
    out.push_str("</table>\n");

    if !data.influence.is_empty() {
        out.push_str(
            "<h2>Parameter influence</h2>\n<p>The share of each attribute's variance (and of the weighted cluster \
             vector's, <i>all</i>) that a parameter explains alone: first-order sensitivity indices estimated from the \
             uniformly drawn samples, bias-corrected, so a parameter the rules never read is near 0.</p>\n",
        );
        out.push_str(&influence_svg(&data.influence));
    }

    out.push_str("<h2>Timings</h2>\n<table>\n");
    header(&mut out, &["stage", "ms"]);
    for (stage, ms) in &data.timings_ms {
        row(&mut out, &[(stage, false), (&format!("{ms:.1}"), true)]);
    }
    let total: f64 = data.timings_ms.iter().map(|(_, ms)| ms).sum();
    row(&mut out, &[("total", false), (&format!("{total:.1}"), true)]);
    out.push_str("</table>\n");

    let _ = write!(
        out,
        "<h2>Data</h2>\n<p><a href=\"{SAMPLES_CSV}\">{SAMPLES_CSV}</a> (every sample's parameters, cluster and \
         attribute vector) · <a href=\"{GALLERY_JSON}\">{GALLERY_JSON}</a> (the run record) · \
         <a href=\"{DESIGN_EXPLORER_DIR}/{DESIGN_EXPLORER_CSV}\">{DESIGN_EXPLORER_DIR}/</a> (every sample for \
         Design Explorer: <code>in:</code> parameters, <code>out:</code> attributes and cluster, one image each)</p>\n\
         <script>\n{IMAGE_CHECK}\n</script>\n</body>\n</html>\n"
    );
    Ok(out)
}
