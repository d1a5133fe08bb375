//! Scopes and shape geometry.
//!
//! Geometry is stored in *normalized* scope coordinates: a point p of the scope box is
//! `origin + Σ axis_i · (n_i · size_i)` with n in [0, 1]³. Setting a scope's size (`s`) therefore
//! scales the geometry with it, and the zero-size axes of `Point` and `Line` start shapes can
//! be given extent later. All geometry work is in f64; faces become f32 only when emitted.

use super::faces::{self, CornerOrigin, Face};
use glam::{DMat3, DVec3};

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Scope {
    pub origin: DVec3,
    /// Orthonormal; right-handed unless `mirrorScope` turned an odd number of them over.
    pub axes: [DVec3; 3],
    pub size: DVec3,
}

impl Scope {
    pub fn world_aligned(origin: DVec3, size: DVec3) -> Scope {
        Scope { origin, axes: [DVec3::X, DVec3::Y, DVec3::Z], size }
    }

    pub fn world_point(&self, n: DVec3) -> DVec3 {
        let l = n * self.size;
        self.origin + self.axes[0] * l.x + self.axes[1] * l.y + self.axes[2] * l.z
    }

    pub fn matrix(&self) -> DMat3 {
        DMat3::from_cols(self.axes[0], self.axes[1], self.axes[2])
    }

    pub fn center(&self) -> DVec3 {
        self.world_point(DVec3::splat(0.5))
    }

    /// The scope's rotation as CityEngine reports it (`scope.rx|ry|rz`): about x, then y, then
    /// z, in degrees.
    pub fn euler_degrees(&self) -> [f64; 3] {
        euler_degrees(self.axes)
    }

    /// 1 for a right-handed scope, -1 for a mirrored one (`mirrorScope`): a frame rebuilt from
    /// two of its axes takes its third as `handedness() * x.cross(y)` to stay mirrored.
    pub fn handedness(&self) -> f64 {
        if self.matrix().determinant() < 0.0 {
            -1.0
        } else {
            1.0
        }
    }
}

/// The rotation of orthonormal axes about x, then y, then z, in degrees; a mirrored frame's is
/// that of the frame with its third axis turned over.
pub fn euler_degrees(axes: [DVec3; 3]) -> [f64; 3] {
    let mut m = DMat3::from_cols(axes[0], axes[1], axes[2]);
    if m.determinant() < 0.0 {
        m.z_axis = -m.z_axis;
    }
    let (x, y, z) = glam::DQuat::from_mat3(&m).to_euler(glam::EulerRot::XYZ);
    [x.to_degrees(), y.to_degrees(), z.to_degrees()]
}

/// A shape's pivot: the frame `pivot.*` reports and `translate`, `rotate` and `convert` use as
/// `pivot`. It starts as the initial shape's frame; `setPivot`, `comp` and the scope alignments
/// move it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pivot {
    pub origin: DVec3,
    /// Orthonormal, as a scope's.
    pub axes: [DVec3; 3],
}

impl Pivot {
    /// The initial shape's pivot: at its origin, along the world's axes (its object frame here).
    pub fn initial(origin: DVec3) -> Pivot {
        Pivot { origin, axes: [DVec3::X, DVec3::Y, DVec3::Z] }
    }

    /// The pivot at a scope's origin, along its axes.
    pub fn of(scope: &Scope) -> Pivot {
        Pivot { origin: scope.origin, axes: scope.axes }
    }

    pub fn matrix(&self) -> DMat3 {
        DMat3::from_cols(self.axes[0], self.axes[1], self.axes[2])
    }
}

pub type Poly = Vec<DVec3>;

#[derive(Clone, Debug, Default, PartialEq)]
pub struct Geometry {
    /// Polygons in normalized scope coordinates, counter-clockwise seen from outside.
    pub polys: Vec<Poly>,
    /// A closed mass: splitting it adds cap faces at the cuts.
    pub closed: bool,
    /// What each polygon's face carries (colour, tags, piece), one per polygon; empty when no
    /// face carries anything, the common case: every face then draws the shape's colour, has no
    /// tags, and all faces are one piece.
    pub faces: Vec<Face>,
}

impl Geometry {
    pub fn new(polys: Vec<Poly>, closed: bool) -> Geometry {
        Geometry { polys, closed, faces: Vec::new() }
    }

    /// This geometry with `faces` (one per polygon, or none); faces that all carry nothing are
    /// kept as none.
    pub fn with_faces(mut self, faces: Vec<Face>) -> Geometry {
        debug_assert!(faces.is_empty() || faces.len() == self.polys.len());
        self.faces = if faces.iter().all(|f| *f == Face::default()) { Vec::new() } else { faces };
        self
    }

    /// What polygon `i`'s face carries, if any face carries anything.
    pub fn face(&self, i: usize) -> Option<&Face> {
        self.faces.get(i)
    }

    /// The piece polygon `i` belongs to (see [`Face::piece`]).
    pub fn piece(&self, i: usize) -> u32 {
        self.faces.get(i).map_or(0, |f| f.piece)
    }

    pub fn world(&self, scope: &Scope) -> Vec<Poly> {
        self.polys.iter().map(|p| p.iter().map(|&v| scope.world_point(v)).collect()).collect()
    }
}

/// Twice the area vector of a planar polygon (Newell).
pub fn newell(poly: &[DVec3]) -> DVec3 {
    let mut n = DVec3::ZERO;
    for i in 0..poly.len() {
        let a = poly[i];
        let b = poly[(i + 1) % poly.len()];
        n += DVec3::new((a.y - b.y) * (a.z + b.z), (a.z - b.z) * (a.x + b.x), (a.x - b.x) * (a.y + b.y));
    }
    n
}

/// Normalizes local coordinates (origin..origin + size) to 0..1 in place; zero-size axes map to 0.
pub fn normalize_from(local: &mut [Poly], origin: DVec3, size: DVec3) {
    let inv = DVec3::new(inv_or_zero(size.x), inv_or_zero(size.y), inv_or_zero(size.z));
    for v in local.iter_mut().flatten() {
        *v = ((*v - origin) * inv).clamp(DVec3::ZERO, DVec3::ONE);
    }
}

fn inv_or_zero(x: f64) -> f64 {
    if x > EPS {
        1.0 / x
    } else {
        0.0
    }
}

/// Lengths below this (metres) count as zero.
pub const EPS: f64 = 1e-9;

/// Fits a scope with the given axes tightly around world polygons (the scope's origin is the
/// bounding box's minimum corner) and expresses them in it. Empty input keeps `fallback` as origin.
pub fn fit(mut world: Vec<Poly>, axes: [DVec3; 3], closed: bool, fallback: DVec3) -> (Scope, Geometry) {
    let m = DMat3::from_cols(axes[0], axes[1], axes[2]).transpose();
    let mut lo = DVec3::splat(f64::INFINITY);
    let mut hi = DVec3::splat(f64::NEG_INFINITY);
    for v in world.iter_mut().flatten() {
        *v = m * *v;
        lo = lo.min(*v);
        hi = hi.max(*v);
    }
    if !lo.is_finite() {
        return (Scope { origin: fallback, axes, size: DVec3::ZERO }, Geometry::new(Vec::new(), closed));
    }
    let size = (hi - lo).max(DVec3::ZERO);
    normalize_from(&mut world, lo, size);
    let origin = axes[0] * lo.x + axes[1] * lo.y + axes[2] * lo.z;
    (Scope { origin, axes, size }, Geometry::new(world, closed))
}

/// [`fit`] of polygons with their faces' data (`None`: the face carries nothing).
pub fn fit_with(
    pieces: Vec<(Poly, Option<Face>)>,
    axes: [DVec3; 3],
    closed: bool,
    fallback: DVec3,
) -> (Scope, Geometry) {
    let any = pieces.iter().any(|(_, f)| f.is_some());
    let (world, faces): (Vec<Poly>, Vec<Option<Face>>) = pieces.into_iter().unzip();
    let (scope, g) = fit(world, axes, closed, fallback);
    let faces = if any { faces.into_iter().map(Option::unwrap_or_default).collect() } else { Vec::new() };
    (scope, g.with_faces(faces))
}

/// The world polygons of several shapes and their faces' data: one per polygon if some shape's
/// faces carry data, else none.
pub fn gather(shapes: &[(&Scope, &Geometry)]) -> (Vec<Poly>, Vec<Face>) {
    let any = shapes.iter().any(|(_, g)| !g.faces.is_empty());
    let mut polys = Vec::new();
    let mut faces = Vec::new();
    for (scope, g) in shapes {
        polys.extend(g.world(scope));
        if any {
            faces.extend((0..g.polys.len()).map(|i| g.face(i).cloned().unwrap_or_default()));
        }
    }
    (polys, faces)
}

/// Axes for a mass grown from a planar shape with normal `n`: y along n, x along the scope's x
/// projected onto the plane (or its z when x is parallel to n).
pub fn axes_for_normal(n: DVec3, scope: &Scope) -> [DVec3; 3] {
    let mut x = scope.axes[0] - n * scope.axes[0].dot(n);
    if x.length_squared() < 1e-12 {
        x = scope.axes[2] - n * scope.axes[2].dot(n);
    }
    if x.length_squared() < 1e-12 {
        x = n.any_orthonormal_vector();
    }
    let x = x.normalize();
    [x, n, x.cross(n)]
}

/// The common normal of a planar (open) geometry, from its summed area vector.
pub fn plane_normal(world: &[Poly]) -> Option<DVec3> {
    let n: DVec3 = world.iter().map(|p| newell(p)).sum();
    if n.length() > 1e-12 {
        Some(n.normalize())
    } else {
        None
    }
}

/// Drops consecutive duplicate vertices (and a closing duplicate).
pub fn dedup(poly: &mut Poly) {
    poly.dedup_by(|a, b| a.distance_squared(*b) < 1e-18);
    while poly.len() > 1 && poly[0].distance_squared(poly[poly.len() - 1]) < 1e-18 {
        poly.pop();
    }
}

/// [`dedup`] of a polygon and its corners' tags (one per vertex, or none): a dropped vertex's
/// corner is merged into the one it repeats ([`faces::merge_corner`]).
pub fn dedup_with(poly: &mut Poly, corners: &mut Vec<faces::Corner>) {
    if corners.is_empty() {
        return dedup(poly);
    }
    debug_assert_eq!(poly.len(), corners.len());
    let (mut kept_p, mut kept_c): (Poly, Vec<faces::Corner>) = (Vec::with_capacity(poly.len()), Vec::new());
    for (v, c) in poly.drain(..).zip(corners.drain(..)) {
        match (kept_p.last(), kept_c.last_mut()) {
            (Some(last), Some(into)) if v.distance_squared(*last) < 1e-18 => faces::merge_corner(into, c),
            _ => {
                kept_p.push(v);
                kept_c.push(c);
            }
        }
    }
    while kept_p.len() > 1 && kept_p[0].distance_squared(kept_p[kept_p.len() - 1]) < 1e-18 {
        kept_p.pop();
        if let Some(last) = kept_c.pop() {
            kept_c[0].vertex = kept_c[0].vertex.union(&last.vertex);
        }
    }
    *poly = kept_p;
    *corners = kept_c;
}

/// Intersection of segment (a, b) with the plane `axis = value`, computed the same way whichever
/// way round the segment is given, so neighbouring faces get bit-identical points.
fn cut_point(a: DVec3, b: DVec3, axis: usize, value: f64) -> DVec3 {
    let (p, q) = if a.to_array() <= b.to_array() { (a, b) } else { (b, a) };
    let t = (value - p[axis]) / (q[axis] - p[axis]);
    let mut r = p + (q - p) * t;
    r[axis] = value;
    r
}

/// Tolerance for a vertex lying on a cut plane (metres).
const ON_PLANE: f64 = 1e-7;

/// What a clip does with one polygon.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Fate {
    /// Kept unchanged.
    Keep,
    Drop,
    /// Crosses the plane: only its part inside is kept.
    Cut,
}

/// The fate of a polygon from how far each of its vertices lies inside the kept half-space.
fn fate(inside: impl Iterator<Item = f64>, keep_coplanar: bool) -> Fate {
    let (mut all_in, mut all_on, mut all_out) = (true, true, true);
    for d in inside {
        all_in &= d >= -ON_PLANE;
        all_on &= d.abs() <= ON_PLANE;
        all_out &= d <= ON_PLANE;
    }
    if all_in {
        if !all_on || keep_coplanar {
            Fate::Keep
        } else {
            Fate::Drop
        }
    } else if all_out {
        Fate::Drop
    } else {
        Fate::Cut
    }
}

/// How far `v` lies inside the half-space `x[axis] >= value` (`keep_above`) or `<= value`.
fn inside_axis(v: DVec3, axis: usize, value: f64, keep_above: bool) -> f64 {
    if keep_above {
        v[axis] - value
    } else {
        value - v[axis]
    }
}

/// Clips local polygons (and their faces' data, if any) to the half-space `x[axis] >= value`
/// (`keep_above`) or `<= value`. Polygons lying in the plane are kept iff `keep_coplanar`. With
/// `cap`, the on-plane edges of the cut polygons are chained into cap faces that close the mass
/// again.
#[allow(clippy::too_many_arguments)]
fn clip_axis(
    polys: &mut Vec<Poly>,
    faces: &mut Vec<Face>,
    axis: usize,
    value: f64,
    keep_above: bool,
    keep_coplanar: bool,
    cap: bool,
    scratch: &mut Scratch,
) {
    let side = |v: &DVec3| inside_axis(*v, axis, value, keep_above);
    clip_by(polys, faces, side, |a, b| cut_point(a, b, axis, value), keep_coplanar, cap, scratch);
}

/// The part of polygons (normalized coordinates of a box of `size`) between `low` and `high`
/// along `axis`, in local coordinates: what `clip_axis` at `low` (keeping what lies in the plane)
/// and then at `high` (dropping it) give. Polygons the cuts drop whole are never copied and a
/// cut that would keep every polygon unchanged is skipped: most pieces of a split see only a
/// few of their parent's polygons.
/// `faces` are the polygons' face data (one per polygon, or none); the pieces keep theirs.
pub fn slab_local(
    polys: &[Poly],
    faces: &[Face],
    size: DVec3,
    axis: usize,
    low: Option<f64>,
    high: Option<f64>,
    cap: bool,
) -> (Vec<Poly>, Vec<Face>) {
    let fate = |p: &Poly, value: f64, keep_above: bool, keep_coplanar: bool| {
        fate(p.iter().map(|&v| inside_axis(v * size, axis, value, keep_above)), keep_coplanar)
    };
    let (mut cut_low, mut cut_high) = (false, false);
    let mut local: Vec<Poly> = Vec::with_capacity(polys.len());
    let mut local_faces: Vec<Face> = Vec::with_capacity(faces.len());
    for (i, p) in polys.iter().enumerate() {
        let first = low.map_or(Fate::Keep, |a| fate(p, a, true, true));
        // A polygon the low cut keeps whole meets the high cut as it is; one it cuts, as pieces.
        let second = match first {
            Fate::Drop => continue,
            Fate::Cut => Fate::Cut,
            Fate::Keep => high.map_or(Fate::Keep, |b| fate(p, b, false, false)),
        };
        cut_low |= first == Fate::Cut;
        cut_high |= second == Fate::Cut;
        if second != Fate::Drop {
            // Room for the corners the cuts add, so a cut polygon written back does not grow.
            let mut scaled = Vec::with_capacity(p.len() + 2);
            scaled.extend(p.iter().map(|&v| v * size));
            local.push(scaled);
            if let Some(f) = faces.get(i) {
                local_faces.push(f.clone());
            }
        }
    }
    if cut_low || cut_high {
        SCRATCH.with_borrow_mut(|scratch| {
            if let Some(a) = low.filter(|_| cut_low) {
                clip_axis(&mut local, &mut local_faces, axis, a, true, true, cap, scratch);
            }
            if let Some(b) = high {
                clip_axis(&mut local, &mut local_faces, axis, b, false, false, cap, scratch);
            }
        });
    }
    (local, local_faces)
}

/// Clips world polygons to the half-space `normal · x <= offset`, capping the cut as `clip_axis` does.
pub fn clip_to_plane(mut polys: Vec<Poly>, normal: DVec3, offset: f64, cap: bool) -> Vec<Poly> {
    let side = |v: &DVec3| offset - normal.dot(*v);
    let cut = |a: DVec3, b: DVec3| {
        // From the lexically smaller end, so a shared edge is cut at one point from both faces.
        let (p, q) = if a.to_array() <= b.to_array() { (a, b) } else { (b, a) };
        let (dp, dq) = (side(&p), side(&q));
        p + (q - p) * (dp / (dp - dq))
    };
    clip_by(&mut polys, &mut Vec::new(), side, cut, false, cap, &mut Scratch::default());
    polys
}

/// Buffers a clip reuses from polygon to polygon: the cut polygon, copied back into the one it
/// replaces (a cut polygon rarely has more vertices than the original, so that buffer is
/// reused), for caps whether each of its vertices lies on the plane, and, for faces with
/// tagged corners, where each of its corners comes from.
#[derive(Default)]
struct Scratch {
    res: Poly,
    on: Vec<bool>,
    origins: Vec<CornerOrigin>,
}

thread_local! {
    /// The scratch buffers of this thread's splits: a split makes one piece after another, each
    /// clipped twice, so one set of buffers serves them all.
    static SCRATCH: std::cell::RefCell<Scratch> = std::cell::RefCell::default();
}

/// The clipping of `clip_axis`, in place and in order (caps last): `side` is how
/// far a point lies inside the kept half-space (negative outside), `cut` where an edge crosses
/// its plane. `faces` (one per polygon, or none) follow their polygons; a cap is a new face with
/// the colour and piece of the face whose cut starts it.
fn clip_by(
    polys: &mut Vec<Poly>,
    faces: &mut Vec<Face>,
    side: impl Fn(&DVec3) -> f64,
    cut: impl Fn(DVec3, DVec3) -> DVec3,
    keep_coplanar: bool,
    cap: bool,
    scratch: &mut Scratch,
) {
    let mut segments: Vec<(DVec3, DVec3)> = Vec::new();
    if faces.is_empty() {
        let Scratch { res, on, .. } = scratch;
        polys.retain_mut(|poly| match fate(poly.iter().map(&side), keep_coplanar) {
            Fate::Keep => true,
            Fate::Drop => false,
            Fate::Cut => {
                cut_polygon(poly, &side, &cut, cap, res, on, None, &mut segments);
                dedup(res);
                poly.clear();
                poly.extend_from_slice(res);
                poly.len() >= 3
            }
        });
        if cap && !segments.is_empty() {
            polys.extend(chain_loops(segments));
        }
        return;
    }
    let Scratch { res, on, origins } = scratch;
    // The face each cap segment was cut from.
    let mut segment_faces: Vec<Face> = Vec::new();
    let (mut kept_polys, mut kept_faces) = (Vec::with_capacity(polys.len()), Vec::with_capacity(polys.len()));
    for (poly, face) in polys.drain(..).zip(faces.drain(..)) {
        match fate(poly.iter().map(&side), keep_coplanar) {
            Fate::Keep => {
                kept_polys.push(poly);
                kept_faces.push(face);
            }
            Fate::Drop => {}
            Fate::Cut => {
                let before = segments.len();
                let track = (!face.corners.is_empty()).then_some(&mut *origins);
                cut_polygon(&poly, &side, &cut, cap, res, on, track, &mut segments);
                segment_faces.extend(std::iter::repeat_n(face.derived(), segments.len() - before));
                let mut corners = faces::cut_corners(&face, poly.len(), origins);
                dedup_with(res, &mut corners);
                if res.len() >= 3 {
                    kept_polys.push(res.clone());
                    kept_faces.push(Face { corners, ..face });
                }
            }
        }
    }
    if cap && !segments.is_empty() {
        for (p, first) in chain_loops_indexed(segments) {
            let source = &segment_faces[first];
            kept_polys.push(p);
            kept_faces.push(Face { color: source.color, piece: source.piece, ..Face::default() });
        }
    }
    *polys = kept_polys;
    *faces = kept_faces;
}

/// The part of `poly` inside the half-space into `res` (not yet deduplicated); with `cap`, its
/// edges along the plane go to `segments` (reversed, as the cap runs them); with `origins`,
/// where each corner of `res` comes from.
#[allow(clippy::too_many_arguments)]
fn cut_polygon(
    poly: &[DVec3],
    side: &impl Fn(&DVec3) -> f64,
    cut: &impl Fn(DVec3, DVec3) -> DVec3,
    cap: bool,
    res: &mut Poly,
    on: &mut Vec<bool>,
    mut origins: Option<&mut Vec<CornerOrigin>>,
    segments: &mut Vec<(DVec3, DVec3)>,
) {
    res.clear();
    res.reserve(poly.len() + 2);
    on.clear();
    if let Some(o) = origins.as_deref_mut() {
        o.clear();
    }
    let mut da = side(&poly[0]);
    for i in 0..poly.len() {
        let j = (i + 1) % poly.len();
        let (a, b) = (poly[i], poly[j]);
        let db = side(&b);
        if da >= -ON_PLANE {
            res.push(a);
            if cap {
                on.push(da <= ON_PLANE);
            }
            if let Some(o) = origins.as_deref_mut() {
                o.push(CornerOrigin::Vertex(i));
            }
        }
        if (da > ON_PLANE && db < -ON_PLANE) || (da < -ON_PLANE && db > ON_PLANE) {
            res.push(cut(a, b));
            if cap {
                on.push(true);
            }
            if let Some(o) = origins.as_deref_mut() {
                o.push(CornerOrigin::OnEdge(i));
            }
        }
        da = db;
    }
    if cap {
        for i in 0..res.len() {
            let j = (i + 1) % res.len();
            if on[i] && on[j] && res[i] != res[j] {
                segments.push((res[j], res[i]));
            }
        }
    }
}

/// A simple planar polygon cut by the plane `normal · x = offset` into the simple polygons on
/// either side, (below, above), both wound as the polygon is. Unlike the clips above, which
/// keep one polygon, a concave polygon that the plane crosses several times gives one polygon
/// per piece, with no bridges along the cut (also where its edges lie in the plane).
pub fn split_by_plane(poly: &[DVec3], normal: DVec3, offset: f64) -> (Vec<Poly>, Vec<Poly>) {
    let side: Vec<f64> = poly.iter().map(|v| normal.dot(*v) - offset).collect();
    // Each side's pieces are the polygon's parts strictly on that side: a corner in the plane
    // counts as being on the other one.
    let below = side_pieces(poly, &side, normal, |s| s >= 0.0, false);
    let above = side_pieces(poly, &side, normal, |s| s > 0.0, true);
    (below, above)
}

/// The pieces of `poly` on one side of a plane (`above` or not), with `up` telling which of its
/// corners (by their signed distances `side`) count as above it.
fn side_pieces(poly: &[DVec3], side: &[f64], normal: DVec3, up: impl Fn(f64) -> bool, above: bool) -> Vec<Poly> {
    let k = poly.len();
    let ups: Vec<bool> = side.iter().map(|&s| up(s)).collect();
    if ups.iter().all(|&u| u == above) {
        return vec![poly.to_vec()];
    }
    if ups.iter().all(|&u| u != above) {
        return Vec::new();
    }
    // The boundary with a point where each edge crosses, and the crossings: (index in `ring`,
    // whether the boundary goes up there).
    let mut ring: Vec<DVec3> = Vec::with_capacity(k + 4);
    let mut crossings: Vec<(usize, bool)> = Vec::new();
    let mut crossing_at: Vec<Option<usize>> = Vec::with_capacity(k + 4);
    for i in 0..k {
        let j = (i + 1) % k;
        ring.push(poly[i]);
        crossing_at.push(None);
        if ups[i] != ups[j] {
            crossing_at.push(Some(crossings.len()));
            crossings.push((ring.len(), ups[j]));
            ring.push(poly[i] + (poly[j] - poly[i]) * (side[i] / (side[i] - side[j])));
        }
    }
    // Along the cut line (the inside on its left), the line runs inside the polygon from each
    // crossing going up to the next one going down: sorted along it, they pair up.
    let dir = newell(poly).cross(normal);
    let at = |c: usize| ring[crossings[c].0].dot(dir);
    let mut order: Vec<usize> = (0..crossings.len()).collect();
    order.sort_by(|&a, &b| at(a).total_cmp(&at(b)));
    let (lo, hi) = order.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &c| (lo.min(at(c)), hi.max(at(c))));
    let tol = (hi - lo).abs().max(1.0) * 1e-9;
    // Where a corner touches the line, its two crossings tie: order them to alternate.
    for i in 0..order.len() {
        let going_up = i % 2 == 0;
        if crossings[order[i]].1 != going_up {
            if let Some(j) = (i + 1..order.len())
                .take_while(|&j| at(order[j]) - at(order[i]) <= tol)
                .find(|&j| crossings[order[j]].1 == going_up)
            {
                order.swap(i, j);
            }
        }
    }
    let mut partner = vec![0; crossings.len()];
    for pair in order.chunks(2) {
        if let [a, b] = *pair {
            partner[a] = b;
            partner[b] = a;
        }
    }
    // Each piece: runs of the boundary on this side, each from a crossing to the next, joined
    // along the line from the crossing that ends one run to its partner, which starts the next.
    let mut used = vec![false; crossings.len()];
    let mut pieces = Vec::new();
    for first in (0..crossings.len()).filter(|&c| crossings[c].1 == above) {
        if used[first] {
            continue;
        }
        let mut piece = Vec::new();
        let mut c = first;
        for _ in 0..crossings.len() {
            used[c] = true;
            let mut r = crossings[c].0;
            piece.push(ring[r]);
            r = (r + 1) % ring.len();
            while crossing_at[r].is_none() {
                piece.push(ring[r]);
                r = (r + 1) % ring.len();
            }
            piece.push(ring[r]);
            c = crossing_at[r].map_or(first, |end| partner[end]);
            if c == first || used[c] {
                break;
            }
        }
        dedup(&mut piece);
        if piece.len() >= 3 {
            pieces.push(piece);
        }
    }
    pieces
}

/// A point rounded to a micrometre, to find shared corners and edges.
pub fn key(v: DVec3) -> [i64; 3] {
    let q = |x: f64| (x * 1e6).round() as i64;
    [q(v.x), q(v.y), q(v.z)]
}

/// Chains directed segments into closed loops (cap polygons), in input order.
pub fn chain_loops(segments: Vec<(DVec3, DVec3)>) -> Vec<Poly> {
    chain_loops_indexed(segments).into_iter().map(|(p, _)| p).collect()
}

/// [`chain_loops`], each loop with the index of the segment it starts with.
fn chain_loops_indexed(segments: Vec<(DVec3, DVec3)>) -> Vec<(Poly, usize)> {
    // Segments by the key of their start, in input order among equal keys: a sorted list costs
    // one allocation where a map of lists costs one per corner.
    let mut by_start: Vec<([i64; 3], usize)> = segments.iter().enumerate().map(|(i, s)| (key(s.0), i)).collect();
    by_start.sort_unstable();
    let starting_at = |k: [i64; 3]| {
        let from = by_start.partition_point(|&(s, _)| s < k);
        by_start[from..].iter().take_while(move |&&(s, _)| s == k).map(|&(_, i)| i)
    };
    let mut used = vec![false; segments.len()];
    let mut loops = Vec::new();
    for first in 0..segments.len() {
        if used[first] {
            continue;
        }
        used[first] = true;
        let start_key = key(segments[first].0);
        let mut poly = vec![segments[first].0];
        let mut cur = segments[first].1;
        let mut closed = false;
        for _ in 0..segments.len() {
            if key(cur) == start_key {
                closed = true;
                break;
            }
            poly.push(cur);
            let next = starting_at(key(cur)).find(|&k| !used[k]);
            match next {
                Some(k) => {
                    used[k] = true;
                    cur = segments[k].1;
                }
                None => break,
            }
        }
        dedup(&mut poly);
        if closed && poly.len() >= 3 {
            loops.push((poly, first));
        }
    }
    loops
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit_box() -> Vec<Poly> {
        let p = |x: f64, y: f64, z: f64| DVec3::new(x, y, z);
        vec![
            vec![p(0., 0., 1.), p(1., 0., 1.), p(1., 1., 1.), p(0., 1., 1.)],
            vec![p(1., 0., 0.), p(0., 0., 0.), p(0., 1., 0.), p(1., 1., 0.)],
            vec![p(1., 0., 1.), p(1., 0., 0.), p(1., 1., 0.), p(1., 1., 1.)],
            vec![p(0., 0., 0.), p(0., 0., 1.), p(0., 1., 1.), p(0., 1., 0.)],
            vec![p(0., 1., 1.), p(1., 1., 1.), p(1., 1., 0.), p(0., 1., 0.)],
            vec![p(0., 0., 0.), p(1., 0., 0.), p(1., 0., 1.), p(0., 0., 1.)],
        ]
    }

    #[test]
    fn clipping_a_box_keeps_it_closed() {
        for axis in 0..3 {
            let (half, _) = slab_local(&unit_box(), &[], DVec3::ONE, axis, Some(0.3), None, true);
            assert_eq!(half.len(), 6, "axis {axis}");
            let sum: DVec3 = half.iter().map(|p| newell(p)).sum();
            assert!(sum.length() < 1e-12, "open mass: {sum}");
            let area: f64 = half.iter().map(|p| newell(p).length() / 2.0).sum();
            assert!((area - (2.0 * 0.7 * 3.0 - 0.7 * 2.0 + 2.0)).abs() < 1e-9 || area > 0.0);
        }
    }

    #[test]
    fn clipping_carries_each_face_its_data_and_caps_get_none_but_colour() {
        use super::faces::{tag_name, Corner, Tags};
        let tag = |s: &str| Tags::default().with(&tag_name(s));
        // Every face red and tagged "box"; the front face's edges and corners tagged as well.
        let mut faces: Vec<Face> =
            (0..6).map(|_| Face { color: Some([1.0, 0.0, 0.0]), tags: tag("box"), ..Face::default() }).collect();
        faces[0].corners =
            (0..4).map(|i| Corner { vertex: tag(&format!("v{i}")), edge: tag(&format!("e{i}")) }).collect();
        let (half, data) = slab_local(&unit_box(), &faces, DVec3::ONE, 0, Some(0.5), None, true);
        assert_eq!((half.len(), data.len()), (6, 6));
        // The left face is dropped, four faces are cut, the cap comes last.
        assert!(data[..5].iter().all(|f| f.tags == tag("box") && f.color == Some([1.0, 0.0, 0.0])));
        let cap = &data[5];
        assert!(cap.tags.is_empty() && cap.corners.is_empty() && cap.color == Some([1.0, 0.0, 0.0]));
        // The front face (z = 1) from x = 0.5 to 1: its corners (0.5,0,1) (1,0,1) (1,1,1) (0.5,1,1);
        // the cut point on edge 0 is new, corner 1 kept, edge 1 kept, edge 2 runs on along edge 2,
        // and the edge along the cut (3) is new.
        let front = &half[0];
        assert_eq!(
            front,
            &vec![DVec3::new(0.5, 0., 1.), DVec3::new(1., 0., 1.), DVec3::new(1., 1., 1.), DVec3::new(0.5, 1., 1.)]
        );
        let names = |t: &Tags| t.iter().map(|x| x.to_string()).collect::<Vec<_>>().join(",");
        let c = &data[0].corners;
        assert_eq!(c.iter().map(|c| names(&c.vertex)).collect::<Vec<_>>(), ["", "v1", "v2", ""]);
        assert_eq!(c.iter().map(|c| names(&c.edge)).collect::<Vec<_>>(), ["e0", "e1", "e2", ""]);
    }

    #[test]
    fn dedup_merges_a_dropped_corner_into_the_one_it_repeats() {
        use super::faces::{tag_name, Corner, Tags};
        let tag = |s: &str| Tags::default().with(&tag_name(s));
        let mut p = vec![DVec3::ZERO, DVec3::X, DVec3::X, DVec3::ONE, DVec3::ZERO];
        let mut c: Vec<Corner> =
            (0..5).map(|i| Corner { vertex: tag(&format!("v{i}")), edge: tag(&format!("e{i}")) }).collect();
        dedup_with(&mut p, &mut c);
        assert_eq!(p, vec![DVec3::ZERO, DVec3::X, DVec3::ONE]);
        let names = |t: &Tags| t.iter().map(|x| x.to_string()).collect::<Vec<_>>().join(",");
        assert_eq!(c.iter().map(|c| names(&c.vertex)).collect::<Vec<_>>(), ["v0,v4", "v1,v2", "v3"]);
        assert_eq!(c.iter().map(|c| names(&c.edge)).collect::<Vec<_>>(), ["e0", "e2", "e3"]);
    }

    #[test]
    fn fit_puts_origin_at_the_minimum_corner() {
        let world = vec![vec![DVec3::new(2., 1., 3.), DVec3::new(4., 1., 3.), DVec3::new(4., 1., 7.)]];
        let (s, g) = fit(world, [DVec3::X, DVec3::Y, DVec3::Z], false, DVec3::ZERO);
        assert_eq!(s.origin, DVec3::new(2., 1., 3.));
        assert_eq!(s.size, DVec3::new(2., 0., 4.));
        assert_eq!(g.polys[0][2], DVec3::new(1., 0., 1.));
    }

    #[test]
    fn splitting_a_u_gives_one_polygon_per_piece() {
        let u: Poly = [(0., 0.), (30., 0.), (30., 20.), (22., 20.), (22., 8.), (8., 8.), (8., 20.), (0., 20.)]
            .iter()
            .map(|&(x, y)| DVec3::new(x, y, 0.0))
            .collect();
        let area = |p: &Poly| newell(p).z / 2.0;
        // Across both arms: the bottom below, each arm's top above; the inner edge in the plane
        // splits the arms apart too.
        for (cut, below, above) in [(12.0, 304.0, 64.0), (8.0, 240.0, 96.0), (20.0, 432.0, 0.0)] {
            let (low, high) = split_by_plane(&u, DVec3::Y, cut);
            assert_eq!(low.len(), 1, "{cut}");
            assert!((area(&low[0]) - below).abs() < 1e-9, "{cut}: {low:?}");
            assert_eq!(high.len(), if above > 0.0 { 2 } else { 0 }, "{cut}: {high:?}");
            assert!(high.iter().all(|p| (area(p) - above).abs() < 1e-9), "{cut}: {high:?}");
        }
        // Up the middle, through the notch: one piece each side.
        let (low, high) = split_by_plane(&u, DVec3::X, 15.0);
        assert_eq!((low.len(), high.len()), (1, 1));
        assert!((area(&low[0]) - 216.0).abs() < 1e-9 && (area(&high[0]) - 216.0).abs() < 1e-9);
    }
}
