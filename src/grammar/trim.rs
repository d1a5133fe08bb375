//! Trim planes: `comp(f)` puts one on every edge a face shares with another face of the shape,
//! bisecting the angle between the two faces; inserted geometry (`i`, the primitives) and
//! `trim()` are cut by them, so assets on neighbouring faces meet on the bisector instead of
//! running through each other. A plane is horizontal when its edge lies within 40° of the
//! xz-plane of the face's pivot, else vertical; `trim.horizontal` (off by default) and
//! `trim.vertical` (on) switch the two kinds. The planes stay where they are in the world while
//! the shape's scope moves, and its descendants inherit them.

use super::geom::{clip_to_plane, key, newell, normalize_from, Geometry, Poly, Scope};
use glam::DVec3;
use std::collections::HashMap;

/// The half-space `normal · x <= offset` (world coordinates) that a trim plane keeps.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrimPlane {
    pub normal: DVec3,
    pub offset: f64,
    pub horizontal: bool,
}

/// `trim.horizontal` and `trim.vertical` at the start: CityEngine's defaults.
pub const DEFAULT_SWITCHES: [bool; 2] = [false, true];

/// Largest angle of a horizontal trim plane's edge to the pivot's xz-plane (degrees).
const HORIZONTAL_DEGREES: f64 = 40.0;

/// Tolerance for a point lying on a trim plane (metres).
const ON_PLANE: f64 = 1e-7;

type EdgeKey = ([i64; 3], [i64; 3]);

fn edge_key(a: DVec3, b: DVec3) -> EdgeKey {
    let (ka, kb) = (key(a), key(b));
    if ka <= kb {
        (ka, kb)
    } else {
        (kb, ka)
    }
}

/// Each edge of a shape's faces with the outward normal, in its face's plane, of every face
/// that has it.
pub struct SharedEdges(HashMap<EdgeKey, Vec<DVec3>>);

impl SharedEdges {
    pub fn new(world: &[Poly]) -> SharedEdges {
        let mut map: HashMap<EdgeKey, Vec<DVec3>> = HashMap::new();
        for p in world {
            let Some(n) = newell(p).try_normalize() else { continue };
            for i in 0..p.len() {
                let (a, b) = (p[i], p[(i + 1) % p.len()]);
                if let Some(d) = (b - a).try_normalize() {
                    map.entry(edge_key(a, b)).or_default().push(d.cross(n));
                }
            }
        }
        SharedEdges(map)
    }

    /// The trim planes of `face` (one of the shape's faces, in world coordinates) whose pivot's
    /// y axis is `up`: one on each edge another face shares, through the edge and bisecting the
    /// two faces (for coplanar faces, square to them), keeping the face's side.
    pub fn planes(&self, face: &Poly, up: DVec3) -> Vec<TrimPlane> {
        let Some(n) = newell(face).try_normalize() else { return Vec::new() };
        let sin_horizontal = HORIZONTAL_DEGREES.to_radians().sin();
        let mut planes = Vec::new();
        for i in 0..face.len() {
            let (a, b) = (face[i], face[(i + 1) % face.len()]);
            let Some(d) = (b - a).try_normalize() else { continue };
            let own = d.cross(n);
            let Some(outward) = self.0.get(&edge_key(a, b)) else { continue };
            // The neighbour's outward normal differs from this face's own (for a coplanar
            // neighbour it is the opposite).
            let Some(&other) = outward.iter().find(|o| o.distance(own) > 1e-6) else { continue };
            let Some(normal) = (own - other).try_normalize() else { continue };
            planes.push(TrimPlane { normal, offset: normal.dot(a), horizontal: d.dot(up).abs() < sin_horizontal });
        }
        planes
    }
}

/// The geometry (normalized in `scope`) cut by the enabled planes (`switches`: horizontal,
/// vertical), in the same scope; a closed mass is capped at the cuts. `None` if no corner lies
/// beyond an enabled plane, which is found without leaving the scope's coordinates.
pub fn apply(planes: &[TrimPlane], switches: [bool; 2], scope: &Scope, g: &Geometry) -> Option<Geometry> {
    let enabled: Vec<&TrimPlane> = planes.iter().filter(|t| switches[if t.horizontal { 0 } else { 1 }]).collect();
    // A plane in normalized coordinates: normal · world_point(v) = base + along · v.
    let beyond = |t: &TrimPlane| {
        let along = DVec3::from_array([0, 1, 2].map(|k| t.normal.dot(scope.axes[k]) * scope.size[k]));
        let base = t.normal.dot(scope.origin);
        g.polys.iter().flatten().any(|v| base + along.dot(*v) > t.offset + ON_PLANE)
    };
    if !enabled.iter().any(|t| beyond(t)) {
        return None;
    }
    let mut world = g.world(scope);
    for t in enabled {
        world = clip_to_plane(world, t.normal, t.offset, g.closed);
    }
    let m = scope.matrix().transpose();
    let mut local: Vec<Poly> =
        world.into_iter().map(|p| p.into_iter().map(|v| m * (v - scope.origin)).collect()).collect();
    normalize_from(&mut local, DVec3::ZERO, scope.size);
    // The cut adds and drops faces, so what the faces carried does not follow them.
    Some(Geometry::new(local, g.closed))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_box_corner_gets_the_bisecting_plane() {
        // Two walls of a box meeting at x = 10, z = 0: the front (normal +z) and the right (+x).
        let front =
            vec![DVec3::ZERO, DVec3::new(10.0, 0.0, 0.0), DVec3::new(10.0, 5.0, 0.0), DVec3::new(0.0, 5.0, 0.0)];
        let right = vec![
            DVec3::new(10.0, 0.0, 0.0),
            DVec3::new(10.0, 0.0, -10.0),
            DVec3::new(10.0, 5.0, -10.0),
            DVec3::new(10.0, 5.0, 0.0),
        ];
        let edges = SharedEdges::new(&[front.clone(), right]);
        let planes = edges.planes(&front, DVec3::Y);
        assert_eq!(planes.len(), 1);
        let t = planes[0];
        assert!(!t.horizontal);
        assert!((t.normal - DVec3::new(1.0, 0.0, -1.0).normalize()).length() < 1e-12, "{t:?}");
        // A bar along the front, 2 m past the corner and 1 m in front of the wall, is cut there.
        let bar = vec![vec![DVec3::new(8.0, 1.0, 1.0), DVec3::new(12.0, 1.0, 1.0), DVec3::new(12.0, 2.0, 1.0)]];
        let (scope, g) = super::super::geom::fit(bar, [DVec3::X, DVec3::Y, DVec3::Z], false, DVec3::ZERO);
        let cut = apply(&planes, [false, true], &scope, &g).expect("cut");
        assert!(cut.world(&scope)[0].iter().all(|v| v.x <= 11.0 + 1e-9), "{cut:?}");
        assert!(apply(&planes, [true, false], &scope, &g).is_none());
    }
}
