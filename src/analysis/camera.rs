//! The analysis camera: a square perspective view with a 30° vertical field of view
//! that frames a model's minimal bounding sphere tightly.

use glam::{Mat4, Vec3, Vec4};

use crate::model::Sphere;

pub const FOV_Y_DEG: f32 = 30.0;

/// A direction on the viewing sphere, in degrees.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Viewpoint {
    pub azimuth: f32,
    pub elevation: f32,
}

impl Viewpoint {
    /// Unit vector from the target towards the eye.
    pub fn direction(&self) -> Vec3 {
        let (phi, theta) = (self.azimuth.to_radians(), self.elevation.to_radians());
        Vec3::new(theta.cos() * phi.sin(), theta.sin(), theta.cos() * phi.cos())
    }
}

/// `--views AxE`: A azimuths φ = 360°·k/A times E elevation rings at the centres of E equal
/// slices of [0°, 45°] (E = 1 gives the paper's 22.5° ring). Azimuth varies fastest.
pub fn viewpoint_grid(azimuths: u32, elevations: u32) -> Vec<Viewpoint> {
    (0..elevations)
        .flat_map(|e| {
            let elevation = 45.0 * (e as f32 + 0.5) / elevations as f32;
            (0..azimuths).map(move |a| Viewpoint { azimuth: 360.0 * a as f32 / azimuths as f32, elevation })
        })
        .collect()
}

/// Focal length in pixels of an R×R image.
pub fn focal_px(resolution: u32) -> f32 {
    0.5 * resolution as f32 / (0.5 * FOV_Y_DEG).to_radians().tan()
}

#[derive(Clone, Copy, Debug)]
pub struct Camera {
    pub eye: Vec3,
    pub target: Vec3,
    /// World → view (camera looks down −z, y up).
    pub view: Mat4,
    /// View → Vulkan clip space (y down, depth in [0, 1]).
    pub projection: Mat4,
}

impl Camera {
    /// Looks at the sphere's centre from distance ρ / sin(15°) along `viewpoint`.
    pub fn framing(sphere: Sphere, viewpoint: Viewpoint) -> Camera {
        let radius = sphere.radius.max(1e-6);
        let distance = radius / (0.5 * FOV_Y_DEG).to_radians().sin();
        let eye = sphere.center + viewpoint.direction() * distance;
        let view = Mat4::look_at_rh(eye, sphere.center, Vec3::Y);
        // The sphere lies in [d − ρ, d + ρ]; a little slack keeps its poles off the clip planes.
        let near = (distance - radius) * 0.99;
        let far = (distance + radius) * 1.01;
        let flip_y = Mat4::from_cols(Vec4::X, -Vec4::Y, Vec4::Z, Vec4::W);
        let projection = flip_y * Mat4::perspective_rh(FOV_Y_DEG.to_radians(), 1.0, near, far);
        Camera { eye, target: sphere.center, view, projection }
    }

    pub fn view_proj(&self) -> Mat4 {
        self.projection * self.view
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_matches_spec() {
        let g = viewpoint_grid(32, 4);
        assert_eq!(g.len(), 128);
        assert_eq!(g[1].azimuth, 11.25);
        assert_eq!(viewpoint_grid(8, 1)[0].elevation, 22.5);
        assert!(g.iter().all(|v| v.elevation > 0.0 && v.elevation < 45.0));
    }

    #[test]
    fn sphere_touches_the_frustum() {
        let sphere = Sphere { center: Vec3::new(1.0, 2.0, 3.0), radius: 5.0 };
        let cam = Camera::framing(sphere, Viewpoint { azimuth: 30.0, elevation: 20.0 });
        // The sphere's tangent point in the view's up direction projects to the top edge.
        let view_up = cam.view.inverse().transform_vector3(Vec3::Y).normalize();
        let to_eye = (cam.eye - sphere.center).normalize();
        let d = (cam.eye - sphere.center).length();
        let s = (sphere.radius / d).asin();
        let tangent = cam.eye - (to_eye * s.cos() - view_up * s.sin()) * (d * s.cos());
        let clip = cam.view_proj() * tangent.extend(1.0);
        assert!((clip.y / clip.w + 1.0).abs() < 1e-4, "top edge is y = -1 in Vulkan clip space: {clip}");
        let centre = cam.view_proj() * sphere.center.extend(1.0);
        assert!((centre.x / centre.w).abs() < 1e-5 && (centre.y / centre.w).abs() < 1e-5);
    }
}
