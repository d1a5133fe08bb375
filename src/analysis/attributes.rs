//! The eight view attributes (docs/attributes.md): the tables the reductions read, the CPU reference of the
//! per-pixel reduction, and the finalize formulas shared with `glsl/finalize.comp`.

use glam::{Mat3, Vec3};

use crate::analysis::abi::{
    FaceRecord, JobRecord, LayerCounters, AREA_FRACTION_BITS, ATTRIBUTE_COUNT, VARIANT_BESTVIEW, VARIANT_CLUSTER,
    WEIGHT_FRACTION_BITS,
};
use crate::model::Model;

pub const ATTRIBUTE_NAMES: [&str; 8] =
    ["pixels", "surface", "silhouette", "contrast", "normals", "form", "terminals", "entropy"];

/// Which form of a5 and a6 a vector holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Variant {
    /// a5 = 1 − |1 − 1.5·a5'|, a6 = 1 − |q|: peaked at the preferred view.
    BestView,
    /// a5', a6' = (q + 1)/2: monotone, for distances between models.
    Cluster,
}

impl Variant {
    pub fn code(self) -> u32 {
        match self {
            Variant::BestView => VARIANT_BESTVIEW,
            Variant::Cluster => VARIANT_CLUSTER,
        }
    }
}

/// a1..a8 of one model seen from one view, each in [0, 1].
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
pub struct AttributeVector(pub [f32; ATTRIBUTE_COUNT]);

/// The face table of one model as the reductions read it.
pub fn face_records(model: &Model) -> Vec<FaceRecord> {
    model
        .faces
        .iter()
        .map(|f| FaceRecord {
            normal: f.normal.to_array(),
            terminal: f.terminal,
            color: f.color,
            area_fixed: (f.area as f64 * (1u64 << AREA_FRACTION_BITS) as f64).round().min(u32::MAX as f64) as u32,
        })
        .collect()
}

/// Per-pixel solid-angle weights f/(x²+y²+f²)^{3/2} of an R×R image with focal length
/// `focal_px`, scaled by f² (so the centre weighs 1) and stored as fixed point. Computed once on
/// the CPU so GPU and CPU sum exactly the same integers.
pub fn pixel_weights(resolution: u32, focal_px: f32) -> Vec<u32> {
    let f = focal_px as f64;
    let half = 0.5 * resolution as f64;
    let scale = (1u64 << WEIGHT_FRACTION_BITS) as f64;
    let mut out = Vec::with_capacity((resolution * resolution) as usize);
    for y in 0..resolution {
        for x in 0..resolution {
            let (dx, dy) = (x as f64 + 0.5 - half, y as f64 + 0.5 - half);
            let c = f / (dx * dx + dy * dy + f * f).sqrt();
            out.push((c * c * c * scale).round() as u32);
        }
    }
    out
}

const LIGHTS: [([f32; 3], f32); 3] = [([-0.5, 0.6, 0.6], 0.8), ([0.8, 0.2, 0.6], 0.35), ([0.0, 0.5, -1.0], 0.5)];
const AMBIENT: f32 = 0.1;

/// Lambert shading with the three camera-fixed lights; `n` is a view-space normal.
pub fn shade(n: Vec3) -> f32 {
    LIGHTS.iter().fold(AMBIENT, |s, (d, i)| s + i * n.dot(Vec3::from_array(*d).normalize()).max(0.0))
}

pub fn luma(c: [f32; 3]) -> f32 {
    0.2126 * c[0] + 0.7152 * c[1] + 0.0722 * c[2]
}

/// The world → view rotation stored in a job, as a matrix.
fn view_rotation(job: &JobRecord) -> Mat3 {
    Mat3::from_cols(
        Vec3::from_slice(&job.view_rows[0][..3]),
        Vec3::from_slice(&job.view_rows[1][..3]),
        Vec3::from_slice(&job.view_rows[2][..3]),
    )
    .transpose()
}

/// CPU reference of `reduce_pixels.comp` + `reduce_faces.comp`: the counters of one layer from
/// its read-back visibility image (row-major R×R, 0 = background, else batch face id + 1).
pub fn reference_counters(
    visibility: &[u32],
    resolution: u32,
    job: &JobRecord,
    faces: &[FaceRecord],
    weights: &[u32],
) -> LayerCounters {
    let r = resolution as i64;
    let f = job.focal_px;
    let rotation = view_rotation(job);
    let id = |x: i64, y: i64| if x < 0 || y < 0 || x >= r || y >= r { 0 } else { visibility[(y * r + x) as usize] };
    let mut c = LayerCounters::zeroed_counters();
    let mut visible = vec![false; job.face_count as usize];
    let (mut min_x, mut min_y, mut max_x, mut max_y) = (u32::MAX, u32::MAX, 0u32, 0u32);
    for y in 0..r {
        for x in 0..r {
            let v = id(x, y);
            if v == 0 {
                continue;
            }
            let face_index = (v - 1) as usize;
            let face = &faces[face_index];
            visible[face_index - job.face_offset as usize] = true;
            c.object_pixels += 1;
            min_x = min_x.min(x as u32);
            max_x = max_x.max(x as u32);
            min_y = min_y.min(y as u32);
            max_y = max_y.max(y as u32);
            c.silhouette_edges +=
                [id(x, y - 1), id(x, y + 1), id(x - 1, y), id(x + 1, y)].iter().filter(|&&n| n == 0).count() as u32;

            let mut n = rotation * Vec3::from_array(face.normal);
            let half = 0.5 * resolution as f32;
            let ray = Vec3::new((x as f32 + 0.5 - half) / f, -(y as f32 + 0.5 - half) / f, -1.0);
            if n.dot(ray) > 0.0 {
                n = -n;
            }
            if n.y >= n.x.abs() {
                c.normal_up += 1;
            } else if n.x < 0.0 {
                c.normal_left += 1;
            } else {
                c.normal_right += 1;
            }
            let lum = (luma(face.color) * shade(n)).clamp(0.0, 1.0);
            c.luminance_hist[(lum * 255.0).round() as usize] += 1;
            c.terminal_pixels[face.terminal as usize] += 1;
            c.terminal_weight[face.terminal as usize] += weights[(y * r + x) as usize] as u64;
        }
    }
    if c.object_pixels > 0 {
        c.r_minus_min_x = resolution - min_x;
        c.r_minus_min_y = resolution - min_y;
        c.max_x_plus1 = max_x + 1;
        c.max_y_plus1 = max_y + 1;
    }
    for (local, _) in visible.iter().enumerate().filter(|(_, v)| **v) {
        c.visible_faces += 1;
        c.visible_area_fixed += faces[job.face_offset as usize + local].area_fixed as u64;
    }
    c
}

/// The CPU reference counters of every read-back layer, layers in parallel on all threads.
pub fn reference_layer_counters(
    visibility: &[Vec<u32>],
    resolution: u32,
    jobs: &[JobRecord],
    faces: &[FaceRecord],
) -> Vec<LayerCounters> {
    use rayon::prelude::*;
    // One weight table per focal length (a batch usually has one).
    let mut tables: Vec<(u32, Vec<u32>)> = Vec::new();
    for job in jobs {
        if !tables.iter().any(|(f, _)| *f == job.focal_px.to_bits()) {
            tables.push((job.focal_px.to_bits(), pixel_weights(resolution, job.focal_px)));
        }
    }
    visibility
        .par_iter()
        .zip(jobs)
        .map(|(layer, job)| {
            let weights = tables.iter().find(|(f, _)| *f == job.focal_px.to_bits()).map(|(_, w)| w.as_slice());
            reference_counters(layer, resolution, job, faces, weights.unwrap_or_default())
        })
        .collect()
}

/// The CPU reference path over read-back layers: the vector of every job.
pub fn reference_vectors(
    visibility: &[Vec<u32>],
    resolution: u32,
    jobs: &[JobRecord],
    faces: &[FaceRecord],
    variant: Variant,
) -> Vec<AttributeVector> {
    reference_layer_counters(visibility, resolution, jobs, faces)
        .iter()
        .map(|c| finalize(c, resolution, variant))
        .collect()
}

impl LayerCounters {
    pub fn zeroed_counters() -> Self {
        bytemuck::Zeroable::zeroed()
    }

    /// Inclusive (width, height) of the object's 2D bounding box in pixels; (0, 0) when empty.
    pub fn aabb_size(&self, resolution: u32) -> (u32, u32) {
        if self.object_pixels == 0 {
            return (0, 0);
        }
        (self.max_x_plus1 - (resolution - self.r_minus_min_x), self.max_y_plus1 - (resolution - self.r_minus_min_y))
    }

    /// Number of terminal types with at least one visible pixel.
    pub fn visible_terminal_types(&self) -> u32 {
        self.terminal_pixels.iter().filter(|&&p| p != 0).count() as u32
    }
}

fn log_base(x: f64, base: f64) -> f64 {
    x.ln() / base.ln()
}

/// The attribute vector of one layer's counters (mirrors `glsl/finalize.comp`).
pub fn finalize(c: &LayerCounters, resolution: u32, variant: Variant) -> AttributeVector {
    let mut a = [0.0f64; 8];
    let n = c.object_pixels as f64;
    if c.object_pixels > 0 {
        let r = resolution as f64;
        let l = r / 2f64.sqrt();
        a[0] = 4.0 / std::f64::consts::PI * n / (r * r);
        let area = c.visible_area_fixed as f64 / (1u64 << AREA_FRACTION_BITS) as f64;
        a[1] = log_base(area + 1.0, 1.0e6);
        a[2] = if c.silhouette_edges == 0 { 0.0 } else { log_base(c.silhouette_edges as f64 / l, 16.0) };
        let mean = c.luminance_hist.iter().enumerate().map(|(b, &h)| h as f64 * b as f64 / 255.0).sum::<f64>() / n;
        let variance = c
            .luminance_hist
            .iter()
            .enumerate()
            .map(|(b, &h)| h as f64 * (b as f64 / 255.0 - mean).powi(2))
            .sum::<f64>()
            / n;
        a[3] = 2.0 * variance.sqrt();
        let lr = c.normal_left + c.normal_right;
        let a5 = if lr == 0 { 0.5 } else { c.normal_left as f64 / lr as f64 };
        a[4] = match variant {
            Variant::BestView => 1.0 - (1.0 - 1.5 * a5).abs(),
            Variant::Cluster => a5,
        };
        let (w, h) = c.aabb_size(resolution);
        let q = log_base(h as f64 / w as f64, l);
        a[5] = match variant {
            Variant::BestView => 1.0 - q.abs(),
            Variant::Cluster => (q + 1.0) / 2.0,
        };
        let types = c.visible_terminal_types();
        a[6] = if types == 0 { 0.0 } else { log_base(types as f64, 100.0) };
        let total: f64 = c.terminal_weight.iter().map(|&w| w as f64).sum();
        if total > 0.0 {
            a[7] = c
                .terminal_weight
                .iter()
                .map(|&w| w as f64 / total)
                .filter(|&p| p > 0.0)
                .map(|p| -p * log_base(p, 100.0))
                .sum();
        }
    }
    AttributeVector(a.map(|v| v.clamp(0.0, 1.0) as f32))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table1_surface_values() {
        for (area, expected) in [
            (1.0, 0.05),
            (10.0, 0.17),
            (200.0, 0.38),
            (1000.0, 0.5),
            (10_000.0, 0.67),
            (60_000.0, 0.8),
            (300_000.0, 0.91),
        ] {
            let mut c = LayerCounters::zeroed_counters();
            c.object_pixels = 1;
            c.visible_area_fixed = (area * 1024.0) as u64;
            let a2 = finalize(&c, 256, Variant::Cluster).0[1];
            assert!((a2 - expected).abs() < 0.005, "A = {area}: a2 = {a2}, Table 1 says {expected}");
        }
    }

    #[test]
    fn empty_layer_is_all_zero() {
        for v in [Variant::BestView, Variant::Cluster] {
            let a = finalize(&LayerCounters::zeroed_counters(), 256, v);
            assert_eq!(a.0, [0.0; 8]);
        }
    }

    #[test]
    fn filled_square_of_side_l_has_half_silhouette() {
        let r = 256u32;
        let l = (r as f64 / 2f64.sqrt()).round() as u32;
        let mut c = LayerCounters::zeroed_counters();
        c.object_pixels = l * l;
        c.silhouette_edges = 4 * l;
        let a3 = finalize(&c, r, Variant::Cluster).0[2];
        assert!((a3 - 0.5).abs() < 1e-3, "a3 = {a3}");
    }

    #[test]
    fn two_terminals_of_equal_solid_angle_give_log100_2() {
        let mut c = LayerCounters::zeroed_counters();
        c.object_pixels = 10;
        c.terminal_pixels[0] = 5;
        c.terminal_pixels[3] = 5;
        c.terminal_weight[0] = 12345;
        c.terminal_weight[3] = 12345;
        let a = finalize(&c, 64, Variant::Cluster).0;
        let expected = 2f32.ln() / 100f32.ln();
        assert!((a[7] - expected).abs() < 1e-6 && (a[6] - expected).abs() < 1e-6);
    }

    #[test]
    fn centre_pixel_weighs_most() {
        let w = pixel_weights(64, crate::analysis::camera::focal_px(64));
        let centre = w[32 * 64 + 32];
        assert!(centre > (1 << WEIGHT_FRACTION_BITS) - 200 && centre <= 1 << WEIGHT_FRACTION_BITS);
        // The corner of a 30° view is 1/cos³ of its angle off-axis: about 0.82 of the centre.
        assert!(w[0] < centre * 83 / 100 && w[0] > centre * 81 / 100);
    }
}
