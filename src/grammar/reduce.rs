//! `reduceGeometry(tolerance)`: the mesh simplified by edge collapses until it has the fraction
//! `1 - tolerance` of its vertices, the least visible collapses first (Garland and Heckbert's
//! quadric error metric).
//!
//! The faces are triangulated and their corners welded (on a micrometre grid). Each vertex
//! carries the quadric of its triangles' planes, weighted by area, and of planes standing on
//! its open (border) edges, so borders hold their line. An edge collapses onto one of its ends
//! or its midpoint, whichever adds the least error; collapses that would turn a triangle over,
//! make a vertex's neighbourhood non-manifold or leave no triangle are not made. Vertices in
//! flat regions and on straight borders cost nothing, so they go first and the surface does not
//! change until they are used up. The result is triangles.

use super::geom::{key, newell, Poly};
use glam::{DMat4, DVec3, DVec4};
use std::cmp::Ordering;
use std::collections::{BinaryHeap, HashMap};

/// How much more a border plane weighs than a face plane of the same extent.
const BORDER_WEIGHT: f64 = 100.0;

/// The triangles of `polys` (local coordinates) after removing the fraction `tolerance` of
/// their distinct vertices; `None` when no vertex can go. Polygons without an area (edges,
/// points) are left out.
pub fn reduce(polys: &[Poly], tolerance: f64) -> Option<Vec<Poly>> {
    let mut mesh = Mesh::new(polys);
    let alive = mesh.positions.len();
    let remove = (tolerance.clamp(0.0, 1.0) * alive as f64).round() as usize;
    if remove == 0 || mesh.tris.is_empty() {
        return None;
    }
    let removed = mesh.collapse(remove);
    (removed > 0).then(|| mesh.triangles())
}

/// A symmetric 4 × 4 error quadric: the squared distance to a set of planes, weighted.
#[derive(Clone, Copy, Default)]
struct Quadric(DMat4);

impl Quadric {
    /// The plane through `p` with unit normal `n`, weighted.
    fn plane(p: DVec3, n: DVec3, weight: f64) -> Quadric {
        let q = DVec4::new(n.x, n.y, n.z, -n.dot(p));
        Quadric(DMat4::from_cols(q * q.x, q * q.y, q * q.z, q * q.w) * weight)
    }

    fn add(self, o: Quadric) -> Quadric {
        Quadric(self.0 + o.0)
    }

    fn error(&self, p: DVec3) -> f64 {
        let v = p.extend(1.0);
        v.dot(self.0 * v).max(0.0)
    }
}

/// A collapse waiting in the queue: edge (a, b) onto `to`, as it was when the ends had the
/// given versions.
struct Candidate {
    cost: f64,
    a: usize,
    b: usize,
    to: DVec3,
    versions: (u32, u32),
}

impl PartialEq for Candidate {
    fn eq(&self, o: &Self) -> bool {
        self.cmp(o) == Ordering::Equal
    }
}
impl Eq for Candidate {}
impl PartialOrd for Candidate {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Candidate {
    /// The cheapest first (a max-heap of reversed costs), ties by the edge, so the order is the
    /// same on every run.
    fn cmp(&self, o: &Self) -> Ordering {
        o.cost.total_cmp(&self.cost).then((o.a, o.b).cmp(&(self.a, self.b)))
    }
}

struct Mesh {
    positions: Vec<DVec3>,
    tris: Vec<[usize; 3]>,
    dead: Vec<bool>,
    /// The triangles at each vertex (dead ones are dropped as they are met).
    around: Vec<Vec<usize>>,
    quadrics: Vec<Quadric>,
    /// Bumped when a vertex moves or takes on another's error, so its queued collapses lapse.
    versions: Vec<u32>,
    removed: Vec<bool>,
    /// Triangles still alive.
    live: usize,
}

impl Mesh {
    fn new(polys: &[Poly]) -> Mesh {
        let mut index: HashMap<[i64; 3], usize> = HashMap::new();
        let mut positions = Vec::new();
        let mut tris = Vec::new();
        for p in polys.iter().filter(|p| p.len() >= 3) {
            let n = newell(p);
            if n.length() < 1e-12 {
                continue;
            }
            let ids: Vec<usize> = p
                .iter()
                .map(|&v| {
                    *index.entry(key(v)).or_insert_with(|| {
                        positions.push(v);
                        positions.len() - 1
                    })
                })
                .collect();
            let points: Vec<glam::Vec3> = p.iter().map(|v| v.as_vec3()).collect();
            crate::model::triangulate::ear_clip(&points, n.normalize().as_vec3(), |a, b, c| {
                let t = [ids[a as usize], ids[b as usize], ids[c as usize]];
                let [x, y, z] = t.map(|v| positions[v]);
                if (y - x).cross(z - x).length() > 1e-12 {
                    tris.push(t);
                }
            });
        }
        let mut around = vec![Vec::new(); positions.len()];
        for (i, t) in tris.iter().enumerate() {
            t.iter().for_each(|&v| around[v].push(i));
        }
        let mut quadrics = vec![Quadric::default(); positions.len()];
        let mut uses: HashMap<(usize, usize), (usize, usize)> = HashMap::new();
        for (i, t) in tris.iter().enumerate() {
            let [a, b, c] = t.map(|v| positions[v]);
            let cross = (b - a).cross(c - a);
            let Some(n) = cross.try_normalize() else { continue };
            let q = Quadric::plane(a, n, cross.length() / 2.0);
            for &v in t {
                quadrics[v] = quadrics[v].add(q);
            }
            for k in 0..3 {
                let (u, w) = (t[k], t[(k + 1) % 3]);
                uses.entry((u.min(w), u.max(w))).or_insert((0, i)).0 += 1;
            }
        }
        // Planes standing on the border edges, through the edge and across its face.
        for (&(u, w), &(count, tri)) in &uses {
            if count != 1 {
                continue;
            }
            let [a, b, c] = tris[tri].map(|v| positions[v]);
            let Some(n) = (b - a).cross(c - a).try_normalize() else { continue };
            let (p, q) = (positions[u], positions[w]);
            let Some(side) = (q - p).cross(n).try_normalize() else { continue };
            let border = Quadric::plane(p, side, BORDER_WEIGHT * p.distance_squared(q));
            quadrics[u] = quadrics[u].add(border);
            quadrics[w] = quadrics[w].add(border);
        }
        let count = positions.len();
        Mesh {
            positions,
            dead: vec![false; tris.len()],
            live: tris.len(),
            tris,
            around,
            quadrics,
            versions: vec![0; count],
            removed: vec![false; count],
        }
    }

    /// The live neighbours of vertex `v`.
    fn neighbours(&self, v: usize) -> Vec<usize> {
        let mut out: Vec<usize> =
            self.around[v].iter().filter(|&&t| !self.dead[t]).flat_map(|&t| self.tris[t]).filter(|&w| w != v).collect();
        out.sort_unstable();
        out.dedup();
        out
    }

    /// The cheapest place to collapse edge (a, b) to, and its cost.
    fn candidate(&self, a: usize, b: usize) -> Candidate {
        let q = self.quadrics[a].add(self.quadrics[b]);
        let (pa, pb) = (self.positions[a], self.positions[b]);
        let (cost, to) = [pa, pb, (pa + pb) / 2.0]
            .into_iter()
            .map(|p| (q.error(p), p))
            .min_by(|x, y| x.0.total_cmp(&y.0))
            .unwrap_or((0.0, pa));
        Candidate { cost, a, b, to, versions: (self.versions[a], self.versions[b]) }
    }

    /// Whether moving `a` and `b` to `to` keeps every surviving triangle facing as before, the
    /// edge's two ends share only the corners of the triangles on the edge (so the surface stays
    /// a manifold), and some triangle is left.
    fn can_collapse(&self, a: usize, b: usize, to: DVec3) -> bool {
        let on_edge: Vec<usize> =
            self.around[a].iter().copied().filter(|&t| !self.dead[t] && self.tris[t].contains(&b)).collect();
        let opposite: Vec<usize> = on_edge.iter().flat_map(|&t| self.tris[t]).filter(|&v| v != a && v != b).collect();
        let (na, nb) = (self.neighbours(a), self.neighbours(b));
        if na.iter().filter(|v| nb.contains(v)).any(|v| !opposite.contains(v)) {
            return false;
        }
        if self.live <= on_edge.len() {
            return false;
        }
        for &v in &[a, b] {
            for &t in self.around[v].iter().filter(|&&t| !self.dead[t] && !on_edge.contains(&t)) {
                let corners = self.tris[t].map(|w| self.positions[w]);
                let moved = self.tris[t].map(|w| if w == a || w == b { to } else { self.positions[w] });
                let before = (corners[1] - corners[0]).cross(corners[2] - corners[0]);
                let after = (moved[1] - moved[0]).cross(moved[2] - moved[0]);
                if after.dot(before) <= 1e-3 * before.length_squared() {
                    return false;
                }
            }
        }
        true
    }

    /// Makes up to `remove` collapses, the cheapest first; returns how many were made.
    fn collapse(&mut self, remove: usize) -> usize {
        let mut heap = BinaryHeap::new();
        for t in &self.tris {
            for k in 0..3 {
                let (u, w) = (t[k], t[(k + 1) % 3]);
                if u < w {
                    heap.push(self.candidate(u, w));
                }
            }
        }
        let mut done = 0;
        while done < remove {
            let Some(c) = heap.pop() else { break };
            let (a, b) = (c.a, c.b);
            if self.removed[a] || self.removed[b] || c.versions != (self.versions[a], self.versions[b]) {
                continue;
            }
            if !self.neighbours(a).contains(&b) || !self.can_collapse(a, b, c.to) {
                continue;
            }
            // b goes; a moves to the chosen place and takes b's triangles.
            for t in std::mem::take(&mut self.around[b]) {
                if self.dead[t] {
                    continue;
                }
                if self.tris[t].contains(&a) {
                    self.dead[t] = true;
                    self.live -= 1;
                } else {
                    self.tris[t].iter_mut().filter(|v| **v == b).for_each(|v| *v = a);
                    self.around[a].push(t);
                }
            }
            self.around[a].retain(|&t| !self.dead[t]);
            self.positions[a] = c.to;
            self.quadrics[a] = self.quadrics[a].add(self.quadrics[b]);
            self.removed[b] = true;
            self.versions[a] += 1;
            done += 1;
            // Only the collapses of a's edges cost otherwise now; the others are checked again
            // against the moved corner when they come up.
            for w in self.neighbours(a) {
                heap.push(self.candidate(a.min(w), a.max(w)));
            }
        }
        done
    }

    fn triangles(&self) -> Vec<Poly> {
        self.tris
            .iter()
            .zip(&self.dead)
            .filter(|(_, d)| !**d)
            .map(|(t, _)| t.iter().map(|&v| self.positions[v]).collect())
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn distinct(polys: &[Poly]) -> usize {
        let mut keys: Vec<[i64; 3]> = polys.iter().flatten().map(|&v| key(v)).collect();
        keys.sort_unstable();
        keys.dedup();
        keys.len()
    }

    fn area(polys: &[Poly]) -> f64 {
        polys.iter().map(|p| newell(p).length() / 2.0).sum()
    }

    #[test]
    fn vertices_on_a_straight_border_go_first_and_change_nothing() {
        // A square with a corner in the middle of each side: 8 vertices, 4 of them free.
        let p = |x: f64, z: f64| DVec3::new(x, 0.0, z);
        let square =
            vec![vec![p(0., 0.), p(0., 5.), p(0., 10.), p(5., 10.), p(10., 10.), p(10., 5.), p(10., 0.), p(5., 0.)]];
        let out = reduce(&square, 0.5).expect("four can go");
        assert_eq!(distinct(&out), 4);
        assert!((area(&out) - 100.0).abs() < 1e-9);
        assert!(reduce(&square, 0.0).is_none());
    }

    #[test]
    fn a_closed_mesh_stays_closed_with_the_requested_vertex_count() {
        let sphere = &super::super::primitives::get("sphere").expect("built in").polys;
        let before = distinct(sphere);
        let out = reduce(sphere, 0.5).expect("reduced");
        assert_eq!(distinct(&out), before - (before as f64 * 0.5).round() as usize);
        assert!(super::super::ops::is_closed_surface(&out));
        let sum: DVec3 = out.iter().map(|t| newell(t)).sum();
        assert!(sum.length() < 1e-9, "{sum}");
    }
}
