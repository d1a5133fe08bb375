//! CPU reference of `glsl/thumbnail.comp`: the same shaded, supersampled, outlined thumbnail
//! from a read-back visibility layer (a thumbnail batch's supersampled one, or an analysis
//! layer), for tests that compare the two.

use glam::{Mat3, Vec3};
use image::{Rgba, RgbaImage};

use crate::analysis::abi::{FaceRecord, JobRecord, ThumbnailPush};
use crate::analysis::attributes::shade;

const OUTLINE: f32 = 0.12;

fn coplanar(faces: &[FaceRecord], planes: &[f32], a: usize, b: usize) -> bool {
    if a == b {
        return true;
    }
    let tolerance = 1e-3 * planes[a].abs().max(planes[b].abs()).max(1.0);
    Vec3::from_array(faces[a].normal).dot(Vec3::from_array(faces[b].normal)) > 0.9995
        && (planes[a] - planes[b]).abs() <= tolerance
}

/// `visibility` is the `push.side`² layer of `job`; `faces`/`planes` the batch tables.
pub fn reference_thumbnail(
    visibility: &[u32],
    push: &ThumbnailPush,
    job: &JobRecord,
    faces: &[FaceRecord],
    planes: &[f32],
) -> RgbaImage {
    let side = push.side as i64;
    let samples = push.samples;
    let f = job.focal_px;
    let rotation = Mat3::from_cols(
        Vec3::from_slice(&job.view_rows[0][..3]),
        Vec3::from_slice(&job.view_rows[1][..3]),
        Vec3::from_slice(&job.view_rows[2][..3]),
    )
    .transpose();
    let id =
        |x: i64, y: i64| if x < 0 || y < 0 || x >= side || y >= side { 0 } else { visibility[(y * side + x) as usize] };
    let outline =
        |a: u32, b: u32| a != b && (a == 0 || b == 0 || !coplanar(faces, planes, a as usize - 1, b as usize - 1));
    RgbaImage::from_fn(push.size, push.size, |x, y| {
        let mut sum = Vec3::ZERO;
        for sy in 0..samples {
            for sx in 0..samples {
                let (px, py) = (push.sample_at(x, sx) as i64, push.sample_at(y, sy) as i64);
                let v = id(px, py);
                let edge = [(1, 0), (-1, 0), (0, 1), (0, -1)].iter().any(|(dx, dy)| outline(v, id(px + dx, py + dy)));
                sum += if edge {
                    Vec3::splat(OUTLINE)
                } else if v == 0 {
                    Vec3::ONE
                } else {
                    let face = &faces[v as usize - 1];
                    let mut n = rotation * Vec3::from_array(face.normal);
                    let half = 0.5 * side as f32;
                    let ray = Vec3::new((px as f32 + 0.5 - half) / f, -(py as f32 + 0.5 - half) / f, -1.0);
                    if n.dot(ray) > 0.0 {
                        n = -n;
                    }
                    (Vec3::from_array(face.color) * shade(n)).clamp(Vec3::ZERO, Vec3::ONE)
                };
            }
        }
        let rgb = (sum / (samples * samples) as f32).clamp(Vec3::ZERO, Vec3::ONE) * 255.0;
        Rgba([rgb.x.round() as u8, rgb.y.round() as u8, rgb.z.round() as u8, 255])
    })
}
