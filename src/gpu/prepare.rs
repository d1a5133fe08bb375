//! Preparation, on any thread: models become [`PreparedMesh`]es (triangles with face ids and
//! the face tables), cameras become [`Job`]s, and a batch's jobs become the records the shaders
//! read.

use glam::{Mat4, Vec2, Vec3};

use super::GpuError;
use crate::analysis::abi::{FaceRecord, JobRecord, VisibilityVertex, MAX_TERMINALS};
use crate::analysis::attributes::face_records;
use crate::analysis::camera::{Camera, Viewpoint};
use crate::model::{Aabb, Model, ModelError, Sphere};

/// A model prepared for the visibility pass: triangles with mesh-local face ids and its face
/// table. Built once per model, on any thread.
#[derive(Clone, Debug)]
pub struct PreparedMesh {
    pub vertices: Vec<VisibilityVertex>,
    pub indices: Vec<u32>,
    pub faces: Vec<FaceRecord>,
    /// Plane offset n·p of each face, so thumbnails can tell creases from coplanar neighbours.
    pub planes: Vec<f32>,
    pub terminal_count: u32,
    pub sphere: Sphere,
    /// The box around the vertices: its corners bound what a camera can see of the mesh.
    pub bounds: Aabb,
}

impl PreparedMesh {
    pub fn new(model: &Model) -> Result<Self, GpuError> {
        // An empty model is a valid sample (a rule set may derive nothing): it renders as an
        // empty image. Non-finite coordinates are not.
        match model.validate() {
            Ok(()) | Err(ModelError::Empty) => {}
            Err(e) => return Err(GpuError::BadModel(e.to_string())),
        }
        if model.terminals.len() > MAX_TERMINALS {
            return Err(GpuError::TooManyTerminals { found: model.terminals.len(), max: MAX_TERMINALS });
        }
        let tri = model.triangulate();
        let bounds = Aabb::from_points(tri.positions.iter().copied());
        let vertices = tri
            .positions
            .iter()
            .zip(&tri.vertex_face)
            .map(|(p, &face)| VisibilityVertex { position: p.to_array(), face })
            .collect();
        Ok(PreparedMesh {
            vertices,
            indices: tri.indices,
            faces: face_records(model),
            planes: model.faces.iter().map(|f| f.normal.dot(f.polygon[0])).collect(),
            terminal_count: model.terminals.len() as u32,
            sphere: model.bounding_sphere(),
            bounds,
        })
    }

    pub fn triangle_count(&self) -> usize {
        self.indices.len() / 3
    }

    /// Bytes of GPU memory the mesh's geometry and tables take in a batch.
    pub fn gpu_bytes(&self) -> u64 {
        (std::mem::size_of_val(self.vertices.as_slice())
            + std::mem::size_of_val(self.indices.as_slice())
            + std::mem::size_of_val(self.faces.as_slice())
            + std::mem::size_of_val(self.planes.as_slice())) as u64
    }

    /// Words of visible-face bits one job of this mesh needs (32 faces a word).
    pub fn visible_words(&self) -> u32 {
        (self.faces.len() as u32).div_ceil(32)
    }
}

/// One layer of a batch: mesh `mesh` (an index into the batch's meshes) seen through `view`
/// (world → view, camera looking down −z) and `projection` (view → Vulkan clip space). The
/// shaders get both, and the focal length in pixels that the projection implies.
#[derive(Clone, Copy, Debug)]
pub struct Job {
    pub mesh: usize,
    pub view: Mat4,
    pub projection: Mat4,
}

impl Job {
    pub fn new(mesh: usize, camera: &Camera) -> Job {
        Job { mesh, view: camera.view, projection: camera.projection }
    }

    /// The analysis camera for `sphere` from `viewpoint`: the bounding sphere fits the 30° frustum tightly.
    pub fn framing(mesh: usize, sphere: Sphere, viewpoint: Viewpoint) -> Job {
        Job::new(mesh, &Camera::framing(sphere, viewpoint))
    }

    /// Focal length in pixels of an R×R image through this projection (|P₁₁| · R/2).
    pub fn focal_px(&self, resolution: u32) -> f32 {
        self.projection.y_axis.y.abs() * 0.5 * resolution as f32
    }
}

/// The job record the shaders read for `job` looking at `mesh`.
pub fn job_record(job: &Job, resolution: u32, face_offset: u32, mesh: &PreparedMesh, visible_base: u32) -> JobRecord {
    let v = job.view;
    let row = |r: usize| [v.col(0)[r], v.col(1)[r], v.col(2)[r], v.col(3)[r]];
    JobRecord {
        view_proj: (job.projection * job.view).to_cols_array_2d(),
        view_rows: [row(0), row(1), row(2)],
        face_offset,
        face_count: mesh.faces.len() as u32,
        visible_base,
        terminal_count: mesh.terminal_count,
        focal_px: job.focal_px(resolution),
        pixel_box: JobRecord::pack_pixel_box(pixel_box(job, resolution, &mesh.bounds)),
        // Set for the whole batch once its records are built.
        walk_layer: 0,
    }
}

/// Pixels of an R×R layer outside which `job` sees none of a mesh inside `bounds`, as
/// [x0, y0, x1, y1) (x1 and y1 exclusive): the rectangle around the box's eight corners as
/// the visibility pass projects them, widened by a pixel for rasterisation's pixel-centre rule
/// and rounding. A corner at or behind the eye has no such projection: then the whole layer.
/// The layer strategies walk only this rectangle, so it must never be too small; tests/gpu.rs
/// checks it against the rendered layers.
pub fn pixel_box(job: &Job, resolution: u32, bounds: &Aabb) -> [u32; 4] {
    let full = [0, 0, resolution, resolution];
    let view_proj = job.projection * job.view;
    let r = resolution as f32;
    let (mut lo, mut hi) = (Vec2::splat(f32::INFINITY), Vec2::splat(f32::NEG_INFINITY));
    for i in 0..8 {
        let pick = |bit: usize, a: f32, b: f32| if i & bit == 0 { a } else { b };
        let corner = Vec3::new(
            pick(1, bounds.min.x, bounds.max.x),
            pick(2, bounds.min.y, bounds.max.y),
            pick(4, bounds.min.z, bounds.max.z),
        );
        // Behind or at the eye, or out of f32's range: no bound from this corner.
        let Some(pixel) = layer_position(view_proj, corner, resolution) else {
            return full;
        };
        lo = lo.min(pixel);
        hi = hi.max(pixel);
    }
    // A corner just in front of the eye's plane projects to infinity.
    if !(lo.is_finite() && hi.is_finite()) {
        return full;
    }
    let low = |v: f32| (v.floor() - 1.0).clamp(0.0, r) as u32;
    let high = |v: f32| (v.ceil() + 1.0).clamp(0.0, r) as u32;
    [low(lo.x), low(lo.y), high(hi.x), high(hi.y)]
}

/// Where the visibility pass puts world point `p` in an R×R layer, in pixels (clip space is
/// y down, NDC [-1, 1] → [0, R] on both axes); `None` at or behind the eye, or out of f32's range.
fn layer_position(view_proj: Mat4, p: Vec3, resolution: u32) -> Option<Vec2> {
    let clip = view_proj * p.extend(1.0);
    (clip.is_finite() && clip.w > 0.0).then(|| (Vec2::new(clip.x, clip.y) / clip.w + 1.0) * (0.5 * resolution as f32))
}

/// The meshes a chunk of jobs uses, and the jobs renumbered to index into that subset.
pub fn compact_meshes<'a>(meshes: &[&'a PreparedMesh], jobs: &[Job]) -> (Vec<&'a PreparedMesh>, Vec<Job>) {
    let mut remap = vec![usize::MAX; meshes.len()];
    let mut used = Vec::new();
    let jobs = jobs
        .iter()
        .map(|j| {
            if let Some(slot) = remap.get_mut(j.mesh) {
                if *slot == usize::MAX {
                    *slot = used.len();
                    used.push(meshes[j.mesh]);
                }
                Job { mesh: *slot, ..*j }
            } else {
                // Out of range: left for the batch upload to report as a bad job.
                Job { mesh: usize::MAX, ..*j }
            }
        })
        .collect();
    (used, jobs)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The pixel (x, y) that holds where `view_proj` puts `p` at `resolution`².
    fn pixel_of(view_proj: Mat4, p: Vec3, resolution: u32) -> (u32, u32) {
        let px = layer_position(view_proj, p, resolution).expect("in front of the eye");
        (px.x.floor() as u32, px.y.floor() as u32)
    }

    #[test]
    fn pixel_box_holds_the_projection_of_every_point_in_the_bounds() {
        let bounds = Aabb { min: Vec3::new(-1.0, 0.0, -0.5), max: Vec3::new(1.0, 3.0, 0.5) };
        let sphere = Sphere { center: Vec3::new(0.0, 1.5, 0.0), radius: 1.9 };
        for azimuth in [0.0, 37.0, 90.0, 200.0] {
            let job = Job::framing(0, sphere, Viewpoint { azimuth, elevation: 25.0 });
            let [x0, y0, x1, y1] = pixel_box(&job, 128, &bounds);
            assert!(x0 < x1 && y0 < y1 && x1 <= 128 && y1 <= 128);
            // Narrower than the layer: the box is taller than it is wide.
            assert!(x1 - x0 < 128, "azimuth {azimuth}: {x0}..{x1}");
            let view_proj = job.projection * job.view;
            for i in 0..=10 {
                for k in 0..=10 {
                    let t = Vec3::new(i as f32 / 10.0, k as f32 / 10.0, ((i + k) % 11) as f32 / 10.0);
                    let (x, y) = pixel_of(view_proj, bounds.min + t * (bounds.max - bounds.min), 128);
                    assert!((x0..x1).contains(&x) && (y0..y1).contains(&y), "azimuth {azimuth}: {x},{y}");
                }
            }
        }
    }

    #[test]
    fn pixel_box_is_the_whole_layer_when_the_eye_is_inside_the_bounds() {
        let bounds = Aabb { min: Vec3::splat(-10.0), max: Vec3::splat(10.0) };
        let job =
            Job::framing(0, Sphere { center: Vec3::ZERO, radius: 0.5 }, Viewpoint { azimuth: 0.0, elevation: 0.0 });
        assert_eq!(pixel_box(&job, 64, &bounds), [0, 0, 64, 64]);
    }
}
