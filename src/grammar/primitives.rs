//! Built-in assets for `i()`: unit-box meshes in normalized scope coordinates, closed, outward.

use super::geom::{Geometry, Poly};
use glam::DVec3;
use std::f64::consts::TAU;
use std::sync::OnceLock;

/// Segments around cylinders, cones and spheres: round enough for thumbnails, cheap to render.
const SEGMENTS: usize = 16;
const RINGS: usize = 8;

/// A built-in asset by name: `cube`, `cylinder`, `cone`, `sphere`, or CityEngine's spelling
/// `builtin:cube` (`builtin:cube:notex`: the texture variant is the same geometry here;
/// `builtin:cube.obj`, CityEngine 2012's spelling, the same asset).
pub fn get(name: &str) -> Option<&'static Geometry> {
    let name = name.strip_prefix("builtin:").map_or(name, |n| {
        let n = n.split(':').next().unwrap_or(n);
        n.strip_suffix(".obj").unwrap_or(n)
    });
    static CUBE: OnceLock<Geometry> = OnceLock::new();
    static CYLINDER: OnceLock<Geometry> = OnceLock::new();
    static SPHERE: OnceLock<Geometry> = OnceLock::new();
    static CONE: OnceLock<Geometry> = OnceLock::new();
    Some(match name {
        "cube" => CUBE.get_or_init(cube),
        "cylinder" => CYLINDER.get_or_init(|| lathe(&[(0.5, 0.0), (0.5, 1.0)])),
        "cone" => CONE.get_or_init(|| lathe(&[(0.5, 0.0), (0.0, 1.0)])),
        "sphere" => SPHERE.get_or_init(|| {
            let profile: Vec<(f64, f64)> = (0..=RINGS)
                .map(|k| {
                    let a = std::f64::consts::PI * k as f64 / RINGS as f64;
                    (0.5 * a.sin(), 0.5 - 0.5 * a.cos())
                })
                .collect();
            lathe(&profile)
        }),
        _ => return None,
    })
}

fn cube() -> Geometry {
    let p = |x: f64, y: f64, z: f64| DVec3::new(x, y, z);
    Geometry::new(
        vec![
            vec![p(0., 0., 1.), p(1., 0., 1.), p(1., 1., 1.), p(0., 1., 1.)],
            vec![p(1., 0., 0.), p(0., 0., 0.), p(0., 1., 0.), p(1., 1., 0.)],
            vec![p(1., 0., 1.), p(1., 0., 0.), p(1., 1., 0.), p(1., 1., 1.)],
            vec![p(0., 0., 0.), p(0., 0., 1.), p(0., 1., 1.), p(0., 1., 0.)],
            vec![p(0., 1., 1.), p(1., 1., 1.), p(1., 1., 0.), p(0., 1., 0.)],
            vec![p(0., 0., 0.), p(1., 0., 0.), p(1., 0., 1.), p(0., 0., 1.)],
        ],
        true,
    )
}

/// A surface of revolution about the box's vertical axis: `profile` is (radius, height) from
/// bottom to top; non-zero end radii get caps.
fn lathe(profile: &[(f64, f64)]) -> Geometry {
    let at = |r: f64, y: f64, k: usize| {
        let a = TAU * k as f64 / SEGMENTS as f64;
        DVec3::new(0.5 + r * a.cos(), y, 0.5 - r * a.sin())
    };
    let mut polys: Vec<Poly> = Vec::new();
    for w in profile.windows(2) {
        let ((r0, y0), (r1, y1)) = (w[0], w[1]);
        for k in 0..SEGMENTS {
            let mut q = vec![at(r0, y0, k), at(r0, y0, k + 1), at(r1, y1, k + 1), at(r1, y1, k)];
            q.dedup_by(|a, b| a.distance_squared(*b) < 1e-18);
            if q.len() >= 3 && q[0].distance_squared(q[q.len() - 1]) < 1e-18 {
                q.pop();
            }
            if q.len() >= 3 {
                polys.push(q);
            }
        }
    }
    let (rb, yb) = profile[0];
    if rb > 1e-9 {
        polys.push((0..SEGMENTS).rev().map(|k| at(rb, yb, k)).collect());
    }
    let &(rt, yt) = profile.last().expect("profiles have two points or more");
    if rt > 1e-9 {
        polys.push((0..SEGMENTS).map(|k| at(rt, yt, k)).collect());
    }
    Geometry::new(polys, true)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grammar::geom::newell;

    #[test]
    fn primitives_are_closed_and_outward() {
        for name in ["cube", "cylinder", "cone", "sphere"] {
            let g = get(name).unwrap();
            let sum: DVec3 = g.polys.iter().map(|p| newell(p)).sum();
            assert!(sum.length() < 1e-9, "{name} is not closed: {sum}");
            let c = DVec3::splat(0.5);
            for p in &g.polys {
                let centroid = p.iter().copied().sum::<DVec3>() / p.len() as f64;
                assert!(newell(p).dot(centroid - c) > 0.0, "{name} has an inward face {p:?}");
            }
        }
    }
}
