//! The geometric operations (rules/README.md, "Operations"), on (scope, geometry) pairs. Errors are plain messages;
//! the interpreter attaches the source location of the operation.

use super::ast::{Primitive, RoofEdge, RoofKind, ScatterMean, Selector, SizeKind, StartSel, TagTarget};
use super::faces::{self, AutoTags, Corner, Face};
use super::geom::{
    self, axes_for_normal, dedup, fit, newell, normalize_from, plane_normal, Geometry, Poly, Scope, EPS,
};
use super::rng::Rng;
use super::skeleton::{self, Motion};
use glam::{DVec2, DVec3};

pub type Shaped = (Scope, Geometry);

/// A fitted shape with its faces' data (one per polygon, or none).
fn with_faces((scope, g): Shaped, faces: Vec<Face>) -> Shaped {
    (scope, g.with_faces(faces))
}

/// The face data of polygon `i` of `g`, or the data of a face that carries nothing.
fn face_of(g: &Geometry, i: usize) -> Face {
    g.face(i).cloned().unwrap_or_default()
}

fn planar_world(scope: &Scope, g: &Geometry, op: &str) -> Result<(Vec<Poly>, DVec3), String> {
    if g.closed {
        return Err(format!(
            "`{op}` needs a planar shape, but this shape is a closed mass (use comp(f) to get its faces)"
        ));
    }
    let world = g.world(scope);
    let n = plane_normal(&world)
        .ok_or_else(|| format!("`{op}` needs a planar shape with an area, but this shape has none"))?;
    Ok((world, n))
}

/// Extrudes every polygon of a planar shape along its normal (or along `dir`, a unit world
/// axis); the result is a closed mass whose scope's y is the extrusion direction.
///
/// A closed mass, or a shape whose faces share no plane (the border ring of a mass's `offset`), is
/// extruded face by face as CityEngine does: each face along its own normal (or along `dir`), and
/// the scope keeps its axes.
///
/// The faces keep their source face's data, the sides also their edge's tags; with `tagging`,
/// they get the auto-tags `extrude.bottom`, `extrude.top` and `extrude.side.outer`.
pub fn extrude(scope: &Scope, g: &Geometry, dir: Option<DVec3>, h: f64, tagging: bool) -> Result<Shaped, String> {
    let world = g.world(scope);
    let auto = tagging.then(|| AutoTags::new("extrude", &["bottom", "top", "side.outer"]));
    let carry = !g.faces.is_empty() || tagging;
    let mut faces = Vec::new();
    let common = if g.closed { None } else { plane_normal(&world) };
    let Some(normal) = common else {
        let mut out = Vec::with_capacity(world.len() * 6);
        for (i, p) in world.iter().enumerate() {
            let nn = newell(p);
            if nn.length() < 1e-12 {
                continue;
            }
            let normal = nn.normalize();
            let n = dir.unwrap_or(normal);
            if n.dot(normal).abs() > 1e-9 {
                prism(p, normal, n, h, &mut out);
                if carry {
                    prism_faces(&face_of(g, i), p.len(), prism_flips(normal, n, h), auto.as_ref(), &mut faces);
                }
            }
        }
        if out.is_empty() {
            return Err("`extrude` needs a shape with an area, but this shape has none".to_owned());
        }
        return Ok(with_faces(fit(out, scope.axes, true, scope.origin), faces));
    };
    let n = dir.unwrap_or(normal);
    if n.dot(normal).abs() < 1e-9 {
        return Err("`extrude` along an axis that lies in the shape's plane makes no volume".to_owned());
    }
    let mut out = Vec::with_capacity(world.len() * 6);
    for (i, p) in world.iter().enumerate() {
        prism(p, normal, n, h, &mut out);
        if carry {
            prism_faces(&face_of(g, i), p.len(), prism_flips(normal, n, h), auto.as_ref(), &mut faces);
        }
    }
    Ok(with_faces(fit(out, axes_for_normal(n, scope), true, scope.origin), faces))
}

/// Whether a prism's faces turn round: growing against the face normal turns the mass inside
/// out unless the winding flips.
fn prism_flips(normal: DVec3, n: DVec3, h: f64) -> bool {
    let h_signed = if n.dot(normal) < 0.0 { -h } else { h };
    h_signed < 0.0
}

/// The closed prism that polygon `p` (normal `normal`) sweeps moving `h` along unit `n`: its
/// bottom, its top, and a side per edge.
fn prism(p: &Poly, normal: DVec3, n: DVec3, h: f64, out: &mut Vec<Poly>) {
    let up = n * h;
    let first = out.len();
    out.push(p.iter().rev().copied().collect::<Poly>());
    out.push(p.iter().map(|&v| v + up).collect::<Poly>());
    for i in 0..p.len() {
        let (a, b) = (p[i], p[(i + 1) % p.len()]);
        out.push(vec![a, b, b + up, a + up]);
    }
    if prism_flips(normal, n, h) {
        out[first..].iter_mut().for_each(|f| f.reverse());
    }
}

/// The faces' data of the prism [`prism`] makes of a polygon of `k` corners whose face is `src`.
fn prism_faces(src: &Face, k: usize, flipped: bool, auto: Option<&AutoTags>, out: &mut Vec<Face>) {
    let tag = |f: Face, role: &str| match auto {
        Some(a) => a.face(f, role),
        None => f,
    };
    let first = out.len();
    out.push(tag(src.reversed(), "bottom"));
    out.push(tag(Face { corners: src.corners.clone(), ..src.derived() }, "top"));
    for i in 0..k {
        out.push(tag(
            Face { corners: faces::quad_corners(src, i, (i + 1) % k), ..src.risen_from_edge(i) },
            "side.outer",
        ));
    }
    if flipped {
        out[first..].iter_mut().for_each(|f| *f = f.reversed());
    }
}

/// One resolved part of a split: its size kind and value, and which source part it came from.
#[derive(Clone, Copy, Debug)]
pub struct SizeSpec {
    pub kind: SizeKind,
    pub value: f64,
}

pub enum Entry<T> {
    Part(SizeSpec, T),
    Repeat(Vec<(SizeSpec, T)>),
}

fn fixed_len(s: &SizeSpec, len: f64) -> f64 {
    match s.kind {
        SizeKind::Abs => s.value,
        SizeKind::Rel => s.value * len,
        SizeKind::Float => 0.0,
    }
}

fn float_weight(s: &SizeSpec) -> f64 {
    if s.kind == SizeKind::Float {
        s.value
    } else {
        0.0
    }
}

/// Lays out split parts along a length: returns (start, end, part) for every part that fits.
/// Repeats get round(share / nominal) copies (at least one); floating parts share what absolute
/// and relative parts leave; a part ending beyond the length is dropped with everything after it.
/// At most `max_pieces + 1` pieces are produced, so the caller can report a shape explosion
/// without first allocating it.
pub fn layout<T: Copy>(entries: &[Entry<T>], len: f64, max_pieces: usize) -> Vec<(f64, f64, T)> {
    let mut fixed_out = 0.0;
    let mut float_out = 0.0;
    let mut nominals = Vec::new();
    for e in entries {
        match e {
            Entry::Part(s, _) => {
                fixed_out += fixed_len(s, len);
                float_out += float_weight(s);
            }
            Entry::Repeat(parts) => {
                nominals.push(parts.iter().map(|(s, _)| fixed_len(s, len) + float_weight(s)).sum::<f64>())
            }
        }
    }
    let rest = (len - fixed_out).max(0.0);
    let total_nominal = float_out + nominals.iter().sum::<f64>();
    let mut flat: Vec<(SizeSpec, T)> = Vec::with_capacity(entries.len());
    let mut g = 0;
    for e in entries {
        match e {
            Entry::Part(s, t) => flat.push((*s, *t)),
            Entry::Repeat(parts) => {
                let nominal = nominals[g];
                g += 1;
                let share = if total_nominal > EPS { rest * nominal / total_nominal } else { 0.0 };
                let n = if nominal > EPS { (share / nominal).round().max(1.0) } else { 1.0 };
                let n = n.min((max_pieces + 1) as f64) as usize;
                // The copies at once, so a repeat of hundreds of pieces does not grow step by step.
                flat.reserve(parts.len().saturating_mul(n).min(max_pieces + 1));
                for _ in 0..n {
                    flat.extend(parts.iter().copied());
                    if flat.len() > max_pieces {
                        break;
                    }
                }
            }
        }
    }
    let fixed: f64 = flat.iter().map(|(s, _)| fixed_len(s, len)).sum();
    let floats: f64 = flat.iter().map(|(s, _)| float_weight(s)).sum();
    let unit = if floats > EPS && len - fixed > 0.0 { (len - fixed) / floats } else { 0.0 };
    let mut out = Vec::with_capacity(flat.len());
    let mut pos = 0.0;
    for (s, t) in flat {
        let size = if s.kind == SizeKind::Float { s.value * unit } else { fixed_len(&s, len) };
        let end = pos + size;
        if end > len + 1e-9 * len.max(1.0) {
            break;
        }
        if size > EPS {
            out.push((pos, end.min(len), t));
        }
        pos = end;
    }
    out
}

/// The area of the part of `g` whose coordinate along `axis` (from the scope's origin) is below `t`.
pub fn area_below(scope: &Scope, g: &Geometry, axis: usize, t: f64) -> f64 {
    let (s, part) = slab(scope, g, axis, 0.0, t.clamp(0.0, scope.size[axis]));
    part.world(&s).iter().map(|p| 0.5 * newell(p).length()).sum()
}

/// Where along `axis` the part of `g` below the cut has area `target` (bisection; the area grows
/// with the cut).
pub fn cut_at_area(scope: &Scope, g: &Geometry, axis: usize, target: f64) -> f64 {
    let len = scope.size[axis];
    if target <= 0.0 {
        return 0.0;
    }
    let (mut lo, mut hi) = (0.0, len);
    for _ in 0..48 {
        let mid = 0.5 * (lo + hi);
        if area_below(scope, g, axis, mid) < target {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// The slab [a, b] along `axis` of a shape; closed masses are capped at the cuts.
pub fn slab(scope: &Scope, g: &Geometry, axis: usize, a: f64, b: f64) -> Shaped {
    let len = scope.size[axis];
    let low = (a > ON_EDGE).then_some(a);
    let high = (b < len - ON_EDGE).then_some(b);
    let (mut local, faces) = if g.polys.iter().all(|p| p.len() <= 2) {
        segment_slab(g, scope.size, axis, a, b)
    } else {
        geom::slab_local(&g.polys, &g.faces, scope.size, axis, low, high, g.closed)
    };
    let mut size = scope.size;
    size[axis] = b - a;
    let mut shift = DVec3::ZERO;
    shift[axis] = a;
    normalize_from(&mut local, shift, size);
    let origin = scope.origin + scope.axes[axis] * a;
    (Scope { origin, axes: scope.axes, size }, Geometry::new(local, g.closed).with_faces(faces))
}

/// The part of an edge or vertex shape's segments and points (normalized coordinates of a box of
/// `size`) between `a` and `b` along `axis`, in local coordinates, with their face data: a split
/// of an edge shape cuts the edge into pieces.
fn segment_slab(g: &Geometry, size: DVec3, axis: usize, a: f64, b: f64) -> (Vec<Poly>, Vec<Face>) {
    let inside = |v: DVec3| v[axis] >= a - ON_EDGE && v[axis] <= b + ON_EDGE;
    let (mut polys, mut faces) = (Vec::new(), Vec::new());
    for (i, p) in g.polys.iter().enumerate() {
        let local: Vec<DVec3> = p.iter().map(|&v| v * size).collect();
        let kept = match local.as_slice() {
            [v] => inside(*v).then(|| vec![*v]),
            [p0, p1] => {
                let (t0, t1) = (p0[axis], p1[axis]);
                let at = |t: f64| if (t1 - t0).abs() > EPS { *p0 + (*p1 - *p0) * ((t - t0) / (t1 - t0)) } else { *p0 };
                let (lo, hi) = (t0.min(t1).max(a), t0.max(t1).min(b));
                (lo <= hi + ON_EDGE).then(|| {
                    let (s, e) = if t0 <= t1 { (lo, hi) } else { (hi, lo) };
                    if (t1 - t0).abs() > EPS {
                        vec![at(s), at(e)]
                    } else {
                        vec![*p0, *p1]
                    }
                })
            }
            _ => None,
        };
        if let Some(q) = kept {
            polys.push(q);
            faces.extend(g.face(i).cloned());
        }
    }
    (polys, faces)
}

/// Cuts closer than this to the scope's ends are skipped (they would cut nothing).
const ON_EDGE: f64 = 1e-7;

/// A face's class for `comp(f)` selectors: its main direction, and whether it is aslant (neither
/// horizontal nor vertical).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FaceKind {
    pub kind: FaceClass,
    pub aslant: bool,
    /// The class in the world's axes (the initial shape's frame).
    pub world: FaceClass,
    /// Whether one of the face's edges belongs to no other face of the shape (CGA's `border`);
    /// for an edge, whether it belongs to one face only.
    pub border: bool,
    /// What `vertical`, `horizontal` and `side` select.
    pub vertical: bool,
    pub horizontal: bool,
    pub nutant: bool,
    pub side: bool,
    /// The roof-edge class of an edge (faces have none).
    pub roof: Option<RoofEdge>,
}

/// Main directions of faces in their parent's scope.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FaceClass {
    Front,
    Back,
    Left,
    Right,
    Top,
    Bottom,
}

/// Whether a polygon has an area (is a face `comp(f)` lists).
pub fn has_area(p: &Poly) -> bool {
    newell(p).length() >= 1e-12
}

/// One shape per face: the face's scope has z along its normal, x along its bottom edge (for
/// horizontal faces, along its first edge) and y up the face.
/// `border` is computed only `with_border` (it costs a pass over every edge).
pub fn comp_faces(scope: &Scope, g: &Geometry, with_border: bool) -> Vec<(FaceKind, Shaped)> {
    let up = scope.axes[1];
    let world = g.world(scope);
    let border = if with_border { border_faces(&world, g) } else { Vec::new() };
    world
        .into_iter()
        .enumerate()
        .filter_map(|(i, p)| {
            let border = border.get(i).copied().unwrap_or(false);
            if !has_area(&p) {
                return None;
            }
            let n = newell(&p).normalize();
            let ny = n.dot(up);
            let class = classify(n, scope.axes);
            let world_class = classify(n, [DVec3::X, DVec3::Y, DVec3::Z]);
            let tangent_up = up - n * up.dot(n);
            let x = if tangent_up.length_squared() > 1e-6 {
                tangent_up.normalize().cross(n).normalize()
            } else {
                let e = p[1] - p[0];
                let e = e - n * e.dot(n);
                if e.length_squared() > 1e-18 {
                    e.normalize()
                } else {
                    n.any_orthonormal_vector()
                }
            };
            let y = n.cross(x);
            let aslant = ny.abs() > 0.01 && ny.abs() < 0.99;
            let vertical = !matches!(class, FaceClass::Top | FaceClass::Bottom);
            let kind = FaceKind {
                kind: class,
                aslant,
                world: world_class,
                border,
                vertical,
                horizontal: !vertical,
                nutant: aslant && class == FaceClass::Bottom,
                // CGA's `side`: front, back, left and right (a face goes to the first selector
                // that picks it, so `front : A | side : B` keeps the front for A).
                side: vertical,
                roof: None,
            };
            let face = g.face(i).cloned().into_iter().collect();
            Some((kind, with_faces(fit(vec![p], [x, y, n], false, scope.origin), face)))
        })
        .collect()
}

/// One line shape per edge of the shape (an edge two faces share is one shape), in the order the
/// faces list them. An edge's scope has x along the edge (from where its first face starts it), y
/// along the edge's normal and z = x × y; its geometry is the edge itself, so its size is
/// (length, 0, 0). The normal is the mean of its faces' normals; an edge of one face only (a lot's
/// outline) faces outwards in that face's plane, so `front`, `street.front`, ... select a lot's
/// edges by the side they face. `vertical`/`horizontal`/`aslant`/`nutant` use CGA's ranges of the
/// normal's angle to the xz-plane (vertical within 11.25°, horizontal beyond 78.75°).
pub fn comp_edges(scope: &Scope, g: &Geometry) -> Vec<(FaceKind, Shaped)> {
    let world = g.world(scope);
    let normals: Vec<DVec3> = world.iter().map(|p| newell(p).normalize_or_zero()).collect();
    mesh_edges(&world, g)
        .into_iter()
        .map(|e| {
            let (kind, shape) = edge_shape(scope, e.a, e.b, &e.faces, &world, &normals);
            if g.faces.is_empty() {
                return (kind, shape);
            }
            // The edge shape's geometry is the edge: its tags and its ends' tags.
            let (mut edge, mut at_a, mut at_b) =
                (faces::Tags::default(), faces::Tags::default(), faces::Tags::default());
            for &(f, i) in &e.uses {
                let Some(face) = g.face(f) else { continue };
                let j = (i + 1) % world[f].len();
                edge = edge.union(face.edge_tags(i));
                // The face runs the edge a→b or b→a.
                let (ia, ib) = if key(world[f][i]) == key(e.a) { (i, j) } else { (j, i) };
                at_a = at_a.union(face.vertex_tags(ia));
                at_b = at_b.union(face.vertex_tags(ib));
            }
            let corners = vec![Corner { vertex: at_a, edge: edge.clone() }, Corner { vertex: at_b, edge }];
            (kind, with_faces(shape, vec![Face { corners, ..Face::default() }]))
        })
        .collect()
}

/// One edge of a mesh: its ends as the first face lists them, the faces that use it, and each
/// use as (face, edge index).
pub struct MeshEdge {
    pub a: DVec3,
    pub b: DVec3,
    pub faces: Vec<usize>,
    pub uses: Vec<(usize, usize)>,
}

/// Each edge of the world polygons once (corners compared on a 0.1 mm grid; faces of different
/// pieces share none), in the order the faces list them; zero-length edges are skipped.
pub fn mesh_edges(world: &[Poly], g: &Geometry) -> Vec<MeshEdge> {
    let mut index: std::collections::HashMap<_, usize> = std::collections::HashMap::new();
    let mut edges: Vec<MeshEdge> = Vec::new();
    for (f, p) in world.iter().enumerate() {
        for i in 0..p.len() {
            let (a, b) = (p[i], p[(i + 1) % p.len()]);
            if a.distance_squared(b) < EPS * EPS {
                continue;
            }
            let k = (g.piece(f), edge_key(a, b));
            let e = *index.entry(k).or_insert_with(|| {
                edges.push(MeshEdge { a, b, faces: Vec::new(), uses: Vec::new() });
                edges.len() - 1
            });
            if !edges[e].faces.contains(&f) {
                edges[e].faces.push(f);
            }
            edges[e].uses.push((f, i));
        }
    }
    edges
}

/// `comp(fe)`: every edge of every face, as a line shape like [`comp_edges`]' (an edge two faces
/// share comes once per face, facing outwards in that face's plane).
pub fn comp_face_edges(scope: &Scope, g: &Geometry) -> Vec<(FaceKind, Shaped)> {
    face_edges(scope, g, false).into_iter().filter_map(|(k, s)| Some((k?, s))).collect()
}

/// A line shape per edge of every polygon as [`setback_edges`] lists them (a zero-length edge is
/// a point there): what `setback`'s and the `comp(fe)` function's selectors and values are
/// evaluated on.
pub fn setback_edge_shapes(scope: &Scope, g: &Geometry) -> Vec<Shaped> {
    face_edges(scope, g, true).into_iter().map(|(_, s)| s).collect()
}

/// The edges of every face as line shapes with their class (`None` for a zero-length edge, kept
/// only with `all`); each carries its edge's and ends' tags.
fn face_edges(scope: &Scope, g: &Geometry, all: bool) -> Vec<(Option<FaceKind>, Shaped)> {
    let world = g.world(scope);
    let normals: Vec<DVec3> = world.iter().map(|p| newell(p).normalize_or_zero()).collect();
    let mut out = Vec::new();
    for (f, p) in world.iter().enumerate() {
        for i in 0..p.len() {
            let j = (i + 1) % p.len();
            let (a, b) = (p[i], p[j]);
            let (kind, shape) = if a.distance_squared(b) >= EPS * EPS {
                let (kind, shape) = edge_shape(scope, a, b, &[f], &world, &normals);
                (Some(kind), shape)
            } else if all {
                (None, fit(vec![vec![a, b]], scope.axes, false, scope.origin))
            } else {
                continue;
            };
            let face = g.face(f).map(|face| {
                let (vi, vj, e) = (face.vertex_tags(i), face.vertex_tags(j), face.edge_tags(i));
                let corners = vec![
                    Corner { vertex: vi.clone(), edge: e.clone() },
                    Corner { vertex: vj.clone(), edge: e.clone() },
                ];
                Face { corners, ..Face::default() }
            });
            out.push((kind, with_faces(shape, face.into_iter().collect())));
        }
    }
    out
}

/// A point rounded to 0.1 mm, to find the corners faces share (`comp(v)`, `comp(e)`).
fn key(v: DVec3) -> [i64; 3] {
    (v * 1e4).round().to_array().map(|c| c as i64)
}

/// One vertex of a mesh: its position, the direction to the next corner in the first face that
/// has it, the summed normals of its faces, and each use as (face, corner index).
pub struct MeshVertex {
    pub at: DVec3,
    pub next: DVec3,
    pub normals: DVec3,
    pub uses: Vec<(usize, usize)>,
}

/// Each vertex of the world polygons once (on a 0.1 mm grid; faces of different pieces share
/// none), in the order the faces list them.
pub fn mesh_vertices(world: &[Poly], g: &Geometry) -> Vec<MeshVertex> {
    let mut index: std::collections::HashMap<(u32, [i64; 3]), usize> = std::collections::HashMap::new();
    let mut vertices: Vec<MeshVertex> = Vec::new();
    for (f, p) in world.iter().enumerate() {
        let n = newell(p).normalize_or_zero();
        for i in 0..p.len() {
            let k = *index.entry((g.piece(f), key(p[i]))).or_insert_with(|| {
                vertices.push(MeshVertex {
                    at: p[i],
                    next: p[(i + 1) % p.len()] - p[i],
                    normals: DVec3::ZERO,
                    uses: Vec::new(),
                });
                vertices.len() - 1
            });
            vertices[k].normals += n;
            vertices[k].uses.push((f, i));
        }
    }
    vertices
}

/// `comp(v)`: each vertex once, as a point shape at it: y along the mean normal of the faces
/// that use it, x towards the next vertex of the first of them, size 0. Selectors classify the
/// normal as `comp(f)` classifies a face's (angles as `comp(e)`'s).
pub fn comp_vertices(scope: &Scope, g: &Geometry) -> Vec<(FaceKind, Shaped)> {
    let up = scope.axes[1];
    let world = g.world(scope);
    mesh_vertices(&world, g)
        .into_iter()
        .map(|v| {
            let y = v.normals.try_normalize().unwrap_or(up);
            let x = (v.next - y * v.next.dot(y)).try_normalize().unwrap_or_else(|| y.any_orthonormal_vector());
            let kind = component_kind(scope, y, v.uses.len() == 1, None);
            let shape = fit(vec![vec![v.at]], [x, y, x.cross(y)], false, scope.origin);
            if g.faces.is_empty() {
                return (kind, shape);
            }
            let mut tags = faces::Tags::default();
            for &(f, i) in &v.uses {
                if let Some(face) = g.face(f) {
                    tags = tags.union(face.vertex_tags(i));
                }
            }
            (
                kind,
                with_faces(
                    shape,
                    vec![Face { corners: vec![Corner { vertex: tags, edge: Default::default() }], ..Face::default() }],
                ),
            )
        })
        .collect()
}

/// The components `component_tags` reads: faces, each mesh edge once, the edges of each face
/// (`all` of them, as `setback` counts them, or those with a length, as `comp(fe)`), each vertex.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Components {
    Faces,
    Edges,
    FaceEdges { all: bool },
    Vertices,
}

/// What `isTagged` sees on each component, in the order `comp` lists them: a face's own tags,
/// an edge's and those of the faces beside it, a vertex's and those of its edges and faces (tags
/// on a face identify its edges and vertices, tags on an edge its ends); `by_edges` and
/// `by_vertices` gather those of a component's edges and vertices. None at all where no face
/// carries data (no component has tags).
pub fn component_tags(kind: Components, scope: &Scope, g: &Geometry) -> Vec<faces::ComponentTags> {
    if g.faces.is_empty() {
        return Vec::new();
    }
    let world = g.world(scope);
    let edges = mesh_edges(&world, g);
    let vertices = mesh_vertices(&world, g);
    // The mesh edge and vertex of each corner (face f, corner i).
    let mut edge_of: Vec<Vec<Option<usize>>> = world.iter().map(|p| vec![None; p.len()]).collect();
    let mut vertex_of: Vec<Vec<usize>> = world.iter().map(|p| vec![0; p.len()]).collect();
    for (k, e) in edges.iter().enumerate() {
        for &(f, i) in &e.uses {
            edge_of[f][i] = Some(k);
        }
    }
    for (k, v) in vertices.iter().enumerate() {
        for &(f, i) in &v.uses {
            vertex_of[f][i] = k;
        }
    }
    let face = |f: usize| g.face(f).map_or(&faces::NO_TAGS, |x| &x.tags);
    let edge_own = |f: usize, i: usize| g.face(f).map_or(&faces::NO_TAGS, |x| x.edge_tags(i));
    // An edge's tags with its faces'; a vertex's with its edges' and faces'.
    let edge_tags: Vec<faces::Tags> = edges
        .iter()
        .map(|e| e.uses.iter().fold(faces::Tags::default(), |t, &(f, i)| t.union(edge_own(f, i)).union(face(f))))
        .collect();
    let vertex_tags: Vec<faces::Tags> = vertices
        .iter()
        .map(|v| {
            v.uses.iter().fold(faces::Tags::default(), |t, &(f, i)| {
                let n = world[f].len();
                let at = g.face(f).map_or(&faces::NO_TAGS, |x| x.vertex_tags(i));
                t.union(at).union(edge_own(f, i)).union(edge_own(f, (i + n - 1) % n)).union(face(f))
            })
        })
        .collect();
    let corner_edge = |f: usize, i: usize| match edge_of[f][i] {
        Some(k) => edge_tags[k].clone(),
        None => edge_own(f, i).union(face(f)),
    };
    let corner_vertex = |f: usize, i: usize| vertex_tags[vertex_of[f][i]].clone();
    let union_over =
        |items: &mut dyn Iterator<Item = faces::Tags>| items.fold(faces::Tags::default(), |t, x| t.union(&x));
    match kind {
        Components::Faces => (0..world.len())
            .filter(|&f| newell(&world[f]).length() >= 1e-12)
            .map(|f| faces::ComponentTags {
                own: face(f).clone(),
                by_edges: union_over(&mut (0..world[f].len()).map(|i| corner_edge(f, i))),
                by_vertices: union_over(&mut (0..world[f].len()).map(|i| corner_vertex(f, i))),
            })
            .collect(),
        Components::Edges => edges
            .iter()
            .enumerate()
            .map(|(k, e)| {
                let (f, i) = e.uses[0];
                let ends = corner_vertex(f, i).union(&corner_vertex(f, (i + 1) % world[f].len()));
                faces::ComponentTags { own: edge_tags[k].clone(), by_edges: edge_tags[k].clone(), by_vertices: ends }
            })
            .collect(),
        Components::FaceEdges { all } => {
            let mut out = Vec::new();
            for (f, p) in world.iter().enumerate() {
                for i in 0..p.len() {
                    let j = (i + 1) % p.len();
                    if all || p[i].distance_squared(p[j]) >= EPS * EPS {
                        let own = corner_edge(f, i);
                        let ends = corner_vertex(f, i).union(&corner_vertex(f, j));
                        out.push(faces::ComponentTags { own: own.clone(), by_edges: own, by_vertices: ends });
                    }
                }
            }
            out
        }
        Components::Vertices => vertices
            .iter()
            .enumerate()
            .map(|(k, v)| {
                let at = |&(f, i): &(usize, usize)| {
                    let n = world[f].len();
                    corner_edge(f, i).union(&corner_edge(f, (i + n - 1) % n))
                };
                let by_edges = union_over(&mut v.uses.iter().map(at));
                faces::ComponentTags { own: vertex_tags[k].clone(), by_edges, by_vertices: vertex_tags[k].clone() }
            })
            .collect(),
    }
}

/// A component shape refitted in its parent's scope axes: what a selector expression is
/// evaluated on (selection comes before the component gets its own frame, so `isOriented(top)`
/// reads the parent's up).
pub fn in_parent_frame((scope, g): &Shaped, parent: &Scope) -> Shaped {
    with_faces(fit(g.world(scope), parent.axes, g.closed, scope.origin), g.faces.clone())
}

/// `tag(name, target)`: every face, edge or vertex (`auto`: the faces, or for an edge or point
/// shape its edges or vertex) gets tag `name`.
pub fn tag(g: &Geometry, name: &std::sync::Arc<str>, target: TagTarget) -> Geometry {
    let most = g.polys.iter().map(Vec::len).max().unwrap_or(0);
    let target = match target {
        TagTarget::Auto if most >= 3 => TagTarget::Faces,
        TagTarget::Auto if most == 2 => TagTarget::Edges,
        TagTarget::Auto => TagTarget::Vertices,
        t => t,
    };
    let faces = (0..g.polys.len())
        .map(|i| {
            let mut f = face_of(g, i);
            match target {
                TagTarget::Edges | TagTarget::Vertices => {
                    f.corners.resize(g.polys[i].len(), Corner::default());
                    for c in &mut f.corners {
                        let t = if target == TagTarget::Edges { &mut c.edge } else { &mut c.vertex };
                        *t = t.with(name);
                    }
                }
                _ => f.tags = f.tags.with(name),
            }
            f
        })
        .collect();
    g.clone().with_faces(faces)
}

/// `deleteTags(query, target)`: the tags `query` matches (every tag without one) are deleted
/// from the faces, edges or vertices (`all`: from all of them).
pub fn delete_tags(g: &Geometry, query: Option<&str>, target: TagTarget) -> Geometry {
    let all = target == TagTarget::All;
    let faces = g
        .faces
        .iter()
        .map(|f| {
            let mut f = f.clone();
            if all || target == TagTarget::Faces {
                f.tags = f.tags.without(query);
            }
            for c in &mut f.corners {
                if all || target == TagTarget::Edges {
                    c.edge = c.edge.without(query);
                }
                if all || target == TagTarget::Vertices {
                    c.vertex = c.vertex.without(query);
                }
            }
            if f.corners.iter().all(|c| c.edge.is_empty() && c.vertex.is_empty()) {
                f.corners.clear();
            }
            f
        })
        .collect();
    g.clone().with_faces(faces)
}

/// The geometry without its component tags (faces keep their colours): what operations that
/// do not keep tags (`splitArea`) give.
pub fn without_tags(g: Geometry) -> Geometry {
    let faces = g.faces.iter().map(|f| Face { color: f.color, piece: f.piece, ..Face::default() }).collect();
    g.with_faces(faces)
}

/// The number of vertices of the geometry's mesh (`geometry.nVertices`): corners that faces of
/// one piece share count once, as [`comp_vertices`] counts them.
pub fn vertex_count(scope: &Scope, g: &Geometry) -> usize {
    mesh_vertices(&g.world(scope), g).len()
}

/// The number of edges of the geometry's mesh (`geometry.nEdges`), as [`comp_edges`] counts them.
pub fn edge_count(scope: &Scope, g: &Geometry) -> usize {
    mesh_edges(&g.world(scope), g).len()
}

/// The selector classes of an edge or vertex component whose scope y (its normal) is `y`: by
/// CGA's 11.25° and 78.75° bounds on the normal's angle to the scope's xz-plane.
fn component_kind(scope: &Scope, y: DVec3, border: bool, roof: Option<RoofEdge>) -> FaceKind {
    let (sin_vertical, sin_horizontal) = (11.25f64.to_radians().sin(), 78.75f64.to_radians().sin());
    let ny = y.dot(scope.axes[1]);
    FaceKind {
        kind: classify(y, scope.axes),
        aslant: ny > sin_vertical && ny <= sin_horizontal,
        world: classify(y, [DVec3::X, DVec3::Y, DVec3::Z]),
        border,
        vertical: ny.abs() <= sin_vertical,
        horizontal: ny.abs() > sin_horizontal,
        nutant: ny < -sin_vertical && ny >= -sin_horizontal,
        side: ny.abs() <= sin_horizontal,
        roof,
    }
}

/// The class and line shape of edge a–b of `faces` (see [`comp_edges`]).
fn edge_shape(
    scope: &Scope,
    a: DVec3,
    b: DVec3,
    faces: &[usize],
    world: &[Poly],
    normals: &[DVec3],
) -> (FaceKind, Shaped) {
    let up = scope.axes[1];
    let x = (b - a).normalize();
    let n = match faces {
        [f] => x.cross(normals[*f]),
        _ => faces.iter().map(|&f| normals[f]).sum::<DVec3>(),
    };
    let n = n - x * n.dot(x);
    let y = if n.length_squared() > 1e-18 { n.normalize() } else { x.any_orthonormal_vector() };
    let kind = component_kind(scope, y, faces.len() == 1, roof_edge(a, b, faces, world, normals, up));
    (kind, fit(vec![vec![a, b]], [x, y, x.cross(y)], false, scope.origin))
}

/// The roof class of edge a–b used by `faces`: sloped faces are those whose normal points up but
/// not straight up.
fn roof_edge(a: DVec3, b: DVec3, faces: &[usize], world: &[Poly], normals: &[DVec3], up: DVec3) -> Option<RoofEdge> {
    const TOL: f64 = 1e-6;
    let sloped = |f: usize| {
        let ny = normals[f].dot(up);
        ny > 0.01 && ny < 0.99
    };
    let heights = |f: usize| {
        world[f].iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v.dot(up)), hi.max(v.dot(up))))
    };
    let level = (b - a).normalize().dot(up).abs() < 0.01;
    let height = a.dot(up).max(b.dot(up));
    if let [f, g] = *faces {
        if sloped(f) && sloped(g) {
            // Convex when the second face lies below the first face's plane.
            let centre = world[g].iter().sum::<DVec3>() / world[g].len() as f64;
            let convex = (centre - a).dot(normals[f]) < 0.0;
            return match (level, convex) {
                (true, true) if height >= heights(f).1 - TOL && height >= heights(g).1 - TOL => Some(RoofEdge::Ridge),
                (true, _) => None,
                (false, true) => Some(RoofEdge::Hip),
                (false, false) => Some(RoofEdge::Valley),
            };
        }
    }
    let eave = level && faces.iter().any(|&f| sloped(f) && height <= heights(f).0 + TOL);
    eave.then_some(RoofEdge::Eave)
}

fn edge_key(a: DVec3, b: DVec3) -> ([i64; 3], [i64; 3]) {
    let key = |v: DVec3| (v * 1e4).round().to_array().map(|c| c as i64);
    let (ka, kb) = (key(a), key(b));
    if ka <= kb {
        (ka, kb)
    } else {
        (kb, ka)
    }
}

/// The main direction of normal `n` in the frame `axes`: top or bottom within about 45° of ±y,
/// otherwise the dominant horizontal axis (front +z, back −z, right +x, left −x).
fn classify(n: DVec3, axes: [DVec3; 3]) -> FaceClass {
    let (nx, ny, nz) = (n.dot(axes[0]), n.dot(axes[1]), n.dot(axes[2]));
    if ny > 0.7 {
        FaceClass::Top
    } else if ny < -0.7 {
        FaceClass::Bottom
    } else if nz.abs() >= nx.abs() {
        if nz > 0.0 {
            FaceClass::Front
        } else {
            FaceClass::Back
        }
    } else if nx > 0.0 {
        FaceClass::Right
    } else {
        FaceClass::Left
    }
}

/// For each polygon, whether one of its edges is used by no other polygon. Vertices are compared
/// on a 0.1 mm grid, so faces that share an edge up to rounding count as neighbours.
fn border_faces(polys: &[Poly], g: &Geometry) -> Vec<bool> {
    let edge = |f: usize, a: DVec3, b: DVec3| (g.piece(f), edge_key(a, b));
    let mut uses: std::collections::HashMap<_, u32> = std::collections::HashMap::new();
    for (f, p) in polys.iter().enumerate() {
        for i in 0..p.len() {
            *uses.entry(edge(f, p[i], p[(i + 1) % p.len()])).or_default() += 1;
        }
    }
    let used = |f: usize, p: &Poly| (0..p.len()).any(|i| uses[&edge(f, p[i], p[(i + 1) % p.len()])] < 2);
    polys.iter().enumerate().map(|(f, p)| used(f, p)).collect()
}

/// A polygon with its edges moved in its plane: edge i (from vertex i to i + 1) of `p` becomes
/// edge i of `q`. `collapsed`: `q` turned over or an edge reversed (the move was too far).
struct MovedPolygon {
    /// The polygon's index in the shape.
    face: usize,
    /// The number of the polygon's first edge among the edges of all polygons.
    first_edge: usize,
    p: Poly,
    q: Poly,
    collapsed: bool,
}

/// Moves each edge of every polygon of a shape along its outward normal in the polygon's plane by
/// `d(k)` (negative: inwards), where k counts the edges of all polygons in order; corners go where the moved edges' lines meet. Degenerate polygons are skipped.
fn move_edges(scope: &Scope, g: &Geometry, d: impl Fn(usize) -> f64) -> Vec<MovedPolygon> {
    let mut edge = 0;
    let mut moved = Vec::new();
    for (face, p) in g.world(scope).into_iter().enumerate() {
        let n = newell(&p);
        if n.length() < 1e-12 {
            edge += p.len();
            continue;
        }
        let n = n.normalize();
        let k = p.len();
        let first_edge = edge;
        let ds: Vec<f64> = (0..k).map(|i| d(edge + i)).collect();
        edge += k;
        let q: Poly = (0..k)
            .map(|i| {
                let prev = p[(i + k - 1) % k];
                let next = p[(i + 1) % k];
                let e0 = (p[i] - prev).normalize_or_zero();
                let e1 = (next - p[i]).normalize_or_zero();
                // Inward normals of the edges before and after the corner.
                let (m0, m1) = (n.cross(e0), n.cross(e1));
                let (d0, d1) = (ds[(i + k - 1) % k], ds[i]);
                if d0 == d1 {
                    let denom = (1.0 + m0.dot(m1)).max(0.1);
                    return p[i] - (m0 + m1) * (d0 / denom);
                }
                // The point at d0 from the first edge's line and d1 from the second's; along
                // (nearly) one line, the second edge's distance.
                let c = m0.dot(m1);
                let det = 1.0 - c * c;
                if det < 1e-6 {
                    return p[i] - m1 * d1;
                }
                p[i] - m0 * ((d0 - c * d1) / det) - m1 * ((d1 - c * d0) / det)
            })
            .collect();
        let collapsed =
            newell(&q).dot(n) <= 0.0 || (0..k).any(|i| (q[(i + 1) % k] - q[i]).dot(p[(i + 1) % k] - p[i]) <= 0.0);
        moved.push(MovedPolygon { face, first_edge, p, q, collapsed });
    }
    moved
}

/// Offsets every polygon of a shape by `d` (negative shrinks), each in its own plane (a mass is
/// offset face by face, as in CityEngine). Returns the offset polygons and the border ring as
/// quads; a polygon that collapses leaves only border. The offset polygons keep their faces'
/// data; each quad of the ring is its face's, with the tags of the edge it grows from.
pub fn offset(scope: &Scope, g: &Geometry, d: f64) -> Result<(Option<Shaped>, Option<Shaped>), String> {
    let carry = !g.faces.is_empty();
    let (mut inside, mut inside_faces) = (Vec::new(), Vec::new());
    let (mut border, mut border_faces) = (Vec::new(), Vec::new());
    for MovedPolygon { face, p, q, collapsed, .. } in move_edges(scope, g, |_| d) {
        let src = g.face(face);
        if collapsed && d < 0.0 {
            border.push(p);
            border_faces.extend(src.cloned());
            continue;
        }
        let k = p.len();
        for i in 0..k {
            let j = (i + 1) % k;
            let quad = if d < 0.0 { vec![p[i], p[j], q[j], q[i]] } else { vec![q[i], q[j], p[j], p[i]] };
            border.push(quad);
            if let Some(src) = src {
                border_faces.push(Face { corners: faces::quad_corners(src, i, j), ..src.risen_from_edge(i) });
            }
        }
        inside.push(q);
        inside_faces.extend(src.cloned());
    }
    let part = |polys: Vec<Poly>, faces: Vec<Face>| {
        (!polys.is_empty()).then(|| with_faces(fit(polys, scope.axes, false, scope.origin), faces))
    };
    debug_assert!(!carry || (inside.len() == inside_faces.len() && border.len() == border_faces.len()));
    Ok((part(inside, inside_faces), part(border, border_faces)))
}

/// The edges `setback` selects from, one per edge of every polygon in order: classified by the
/// edge's outward normal in its polygon's plane (CGA's setback selectors); `border` is always
/// true and the roof class none.
pub fn setback_edges(scope: &Scope, g: &Geometry) -> Vec<FaceKind> {
    let up = scope.axes[1];
    let mut kinds = Vec::new();
    for p in g.world(scope) {
        let n = newell(&p).normalize_or_zero();
        for i in 0..p.len() {
            let e = (p[(i + 1) % p.len()] - p[i]).normalize_or_zero();
            let out = e.cross(n);
            let ny = out.dot(up);
            let class = classify(out, scope.axes);
            let vertical = !matches!(class, FaceClass::Top | FaceClass::Bottom);
            kinds.push(FaceKind {
                kind: class,
                aslant: ny.abs() > 0.01 && ny.abs() < 0.99,
                world: classify(out, [DVec3::X, DVec3::Y, DVec3::Z]),
                border: true,
                vertical,
                horizontal: !vertical,
                nutant: ny < -0.01 && ny > -0.99,
                side: vertical,
                roof: None,
            });
        }
    }
    kinds
}

/// `setback`: every polygon's edge k moves inwards by `d[k]` (0 leaves it; k counts the edges
/// of all polygons as [`setback_edges`] does). Returns each moved edge's strip (the quad between
/// the edge and its moved copy) with the edge's number, and the remainder polygons. A polygon
/// set back so far that it collapses is one strip, given to its first moved edge.
///
/// Strips and remainders keep their face's data (a strip also its edge's tags), or `None` where
/// no face carries any. With `tagging`, their edges get the auto-tags: a strip's edge that was
/// set back is `setback.front`, the inner edge `setback.back`, the two between `setback.side`;
/// a remainder's edges that were set back are `setback.remainder`, its other edges
/// `setback.side` next to one of those and `setback.back` elsewhere.
pub fn setback(scope: &Scope, g: &Geometry, d: &[f64], tagging: bool) -> (Vec<SetbackPart>, Vec<SetbackPart>) {
    let (mut strips, mut rest) = (Vec::new(), Vec::new());
    let auto = tagging.then(|| AutoTags::new("setback", &["front", "side", "back", "remainder"]));
    let carry = !g.faces.is_empty() || tagging;
    let moved = move_edges(scope, g, |k| -d.get(k).copied().unwrap_or(0.0));
    for MovedPolygon { face, first_edge: start, p, q, collapsed } in moved {
        let len = p.len();
        let src = carry.then(|| face_of(g, face));
        let moving: Vec<usize> = (0..len).filter(|&i| d.get(start + i).is_some_and(|&x| x > 0.0)).collect();
        let Some(&first) = moving.first() else {
            rest.push(SetbackPart { edge: start, poly: p, face: src });
            continue;
        };
        // Face `src` of `n` corners with its edges auto-tagged by `role` (given each edge's number).
        let tagged = |src: &Face, n: usize, role: &dyn Fn(usize) -> &'static str| match &auto {
            None => src.clone(),
            Some(a) => {
                let mut corners = if src.corners.is_empty() { vec![Corner::default(); n] } else { src.corners.clone() };
                for (i, c) in corners.iter_mut().enumerate() {
                    c.edge = a.apply(&c.edge, role(i));
                }
                Face { corners, ..src.derived() }
            }
        };
        if collapsed {
            let face = src.map(|f| tagged(&f, len, &|i| if moving.contains(&i) { "front" } else { "side" }));
            strips.push(SetbackPart { edge: start + first, poly: p, face });
            continue;
        }
        for &i in &moving {
            let j = (i + 1) % len;
            let mut quad = vec![p[i], p[j], q[j], q[i]];
            let face = src.as_ref().map(|f| {
                let strip = Face { corners: faces::quad_corners(f, i, j), ..f.risen_from_edge(i) };
                tagged(&strip, 4, &|e| ["front", "side", "back", "side"][e])
            });
            let mut corners = face.as_ref().map(|f| f.corners.clone()).unwrap_or_default();
            geom::dedup_with(&mut quad, &mut corners);
            if quad.len() >= 3 && newell(&quad).length() > 1e-12 {
                let face = face.map(|f| Face { corners, ..f });
                strips.push(SetbackPart { edge: start + i, poly: quad, face });
            }
        }
        let beside = |e: usize| moving.contains(&((e + 1) % len)) || moving.contains(&((e + len - 1) % len));
        let role = |e: usize| {
            if moving.contains(&e) {
                "remainder"
            } else if beside(e) {
                "side"
            } else {
                "back"
            }
        };
        let face = src.map(|f| tagged(&f, len, &role));
        rest.push(SetbackPart { edge: start, poly: q, face });
    }
    (strips, rest)
}

/// The per-edge distances of `setbackToArea`: each selected edge is set back by its minimum
/// plus one common offset t >= 0 (capped at its maximum), t chosen so that the remainder has
/// area `target`; unselected edges stay. The remainder's area falls as t grows, so t is found by
/// bisection (64 halvings of the range, to the precision of a double). Where no t gives the
/// area, the nearest end of the range does: t = 0 when even the minimum distances leave too
/// little, the largest useful t when even that leaves too much.
pub fn setback_to_area(
    scope: &Scope,
    g: &Geometry,
    selected: &[bool],
    target: f64,
    min: &[f64],
    max: &[f64],
) -> Vec<f64> {
    let distances = |t: f64| -> Vec<f64> {
        (0..selected.len()).map(|i| if selected[i] { (min[i] + t).min(max[i]).max(0.0) } else { 0.0 }).collect()
    };
    let remainder = |t: f64| -> f64 {
        setback(scope, g, &distances(t), false).1.iter().map(|p| newell(&p.poly).length() / 2.0).sum()
    };
    // Past the largest span from minimum to maximum nothing changes; past the scope's diagonal
    // every polygon has collapsed.
    let span = (0..selected.len())
        .filter(|&i| selected[i])
        .map(|i| max[i] - min[i])
        .fold(0.0, f64::max)
        .min(scope.size.length());
    let (mut lo, mut hi) = (0.0, span.max(0.0));
    if remainder(lo) <= target {
        return distances(lo);
    }
    if remainder(hi) >= target {
        return distances(hi);
    }
    for _ in 0..64 {
        let mid = 0.5 * (lo + hi);
        if remainder(mid) > target {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    distances(0.5 * (lo + hi))
}

/// A strip or remainder of `setback`: the number of its edge (a remainder's first edge), its
/// polygon in world coordinates, and its face's data (`None` where no face carries any).
pub struct SetbackPart {
    pub edge: usize,
    pub poly: Poly,
    pub face: Option<Face>,
}

/// How steep a roof is: its planes' angle to the base in degrees (`byAngle`, the default), or the
/// height of its ridge or apex above the base (`byHeight`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Slope {
    Angle(f64),
    Height(f64),
}

fn roof_name(kind: RoofKind) -> &'static str {
    match kind {
        RoofKind::Gable => "roofGable",
        RoofKind::Hip => "roofHip",
        RoofKind::Shed => "roofShed",
        RoofKind::Pyramid => "roofPyramid",
        RoofKind::Ridge => "roofRidge",
    }
}

/// The base polygon of a roof (one planar polygon, without repeated or collinear corners) and its
/// normal.
fn roof_base(scope: &Scope, g: &Geometry, op: &str) -> Result<(Poly, DVec3), String> {
    let (world, n) = planar_world(scope, g, op)?;
    if world.len() != 1 {
        return Err(format!("`{op}` needs a single polygon, but this shape has {}", world.len()));
    }
    let mut p = world.into_iter().next().unwrap_or_default();
    dedup(&mut p);
    remove_collinear(&mut p);
    Ok((p, n))
}

/// The horizontal run from the eaves to the ridge (gable, hip, ridge), the far edge (shed) or
/// the apex (pyramid): the height a slope of 45° reaches.
fn roof_run(scope: &Scope, p: &Poly, n: DVec3, kind: RoofKind, op: &str) -> Result<f64, String> {
    match kind {
        RoofKind::Pyramid => return Ok(inradius(p)),
        RoofKind::Shed => return Ok(p.iter().map(|v| shed_run(p, *v)).fold(0.0, f64::max)),
        RoofKind::Ridge => return Ok(RidgeFrame::new(scope, p, n).half),
        RoofKind::Hip | RoofKind::Gable if rectangle(p, op).is_err() => {
            return skeleton(p, n).map(|sk| sk.height).map_err(|e| format!("`{op}`: {e}"))
        }
        _ => {}
    }
    let [a, b, c, _] = rectangle(p, op)?;
    Ok(a.distance(b).min(b.distance(c)) / 2.0)
}

/// A roof mass on a planar shape; the scope's y is the shape's normal. An overhang grows the
/// footprint by that much on every side and lowers it so the roof planes run on to the new eaves.
///
/// The roof's faces keep the base face's data, a face rising from an edge also that edge's
/// tags; with `tagging`, they get the auto-tags `roof.bottom`, `roof.top` (the sloped faces) and
/// `roof.side` (vertical faces: gable ends; a shed's walls are `roof.side.outer`).
pub fn roof(
    scope: &Scope,
    g: &Geometry,
    kind: RoofKind,
    slope: Slope,
    overhang: f64,
    tagging: bool,
) -> Result<Shaped, String> {
    let op = roof_name(kind);
    let angle = match slope {
        Slope::Angle(a) => a,
        Slope::Height(h) => {
            if h < 0.0 {
                return Err(format!("`{op}(byHeight, ...)` needs a height of at least 0, got {h}"));
            }
            let (p, n) = roof_base(scope, g, op)?;
            let run = roof_run(scope, &p, n, kind, op)?;
            if run <= EPS {
                0.0
            } else {
                h.atan2(run).to_degrees()
            }
        }
    };
    if overhang > EPS && angle < 90.0 {
        let (grown, _) = offset(scope, g, overhang)?;
        if let Some((s, grown)) = grown {
            let n = plane_normal(&grown.world(&s)).unwrap_or(scope.axes[1]);
            let lowered = Scope { origin: s.origin - n * overhang * angle.to_radians().tan(), ..s };
            return roof(&lowered, &grown, kind, Slope::Angle(angle), 0.0, tagging);
        }
    }
    if !(0.0..90.0).contains(&angle) {
        return Err(format!("`{op}` needs an angle in [0, 90) degrees, got {angle}"));
    }
    let (p, n) = roof_base(scope, g, op)?;
    let tan = angle.to_radians().tan();
    let faces = match kind {
        RoofKind::Pyramid => pyramid(&p, n, tan),
        RoofKind::Ridge => RidgeFrame::new(scope, &p, n).roof(&p, n, tan),
        RoofKind::Shed if rectangle(&p, op).is_err() => shed(&p, n, tan),
        RoofKind::Hip | RoofKind::Gable if rectangle(&p, op).is_err() => {
            let mut sk = skeleton(&p, n).map_err(|e| format!("`{op}`: {e}"))?;
            if kind == RoofKind::Gable {
                sk.gable_ends(n);
            }
            sk.faces(n, tan)
        }
        _ => {
            let [a, b, c, d] = rectangle(&p, op)?;
            // Gable and hip ridges run along the longer side: rotate so that side is a→b.
            let long_first = a.distance(b) >= b.distance(c) - 1e-9;
            let [a, b, c, d] = if long_first || kind == RoofKind::Shed { [a, b, c, d] } else { [b, c, d, a] };
            let (len, depth) = (a.distance(b), b.distance(c));
            let (u, v) = ((b - a) / len, (c - b) / depth);
            let base = vec![d, c, b, a];
            match kind {
                RoofKind::Gable => {
                    let h = n * (depth / 2.0 * tan);
                    let r1 = a + v * (depth / 2.0) + h;
                    let r2 = r1 + u * len;
                    vec![base, vec![a, b, r2, r1], vec![c, d, r1, r2], vec![b, c, r2], vec![d, a, r1]]
                }
                RoofKind::Hip => {
                    let h = n * (depth / 2.0 * tan);
                    let r1 = a + u * (depth / 2.0) + v * (depth / 2.0) + h;
                    let r2 = a + u * (len - depth / 2.0) + v * (depth / 2.0) + h;
                    vec![base, vec![a, b, r2, r1], vec![c, d, r1, r2], vec![b, c, r2], vec![d, a, r1]]
                }
                _ => {
                    let h = n * (depth * tan);
                    let (c2, d2) = (c + h, d + h);
                    vec![base, vec![a, b, c2, d2], vec![c, d, d2, c2], vec![b, c, c2], vec![d, a, d2]]
                }
            }
        }
    };
    let faces: Vec<Poly> = faces
        .into_iter()
        .map(|mut f| {
            dedup(&mut f);
            f
        })
        .filter(|f| f.len() >= 3 && newell(f).length() > 1e-12)
        .collect();
    let data = if !g.faces.is_empty() || tagging {
        let auto = tagging.then(|| AutoTags::new("roof", &["bottom", "top", "side", "side.outer"]));
        let side = if kind == RoofKind::Shed { "side.outer" } else { "side" };
        let orig = g.world(scope).into_iter().next().unwrap_or_default();
        let role = |i: usize, f: &Poly| match i {
            0 => "bottom",
            _ if newell(f).normalize_or_zero().dot(n).abs() < 1e-6 => side,
            _ => "top",
        };
        built_faces(&faces, &orig, &face_of(g, 0), auto.as_ref(), role)
    } else {
        Vec::new()
    };
    Ok(with_faces(fit(faces, axes_for_normal(n, scope), true, scope.origin), data))
}

/// The faces' data of faces `out` built over a shape's face `src` (whose polygon is `orig`), as
/// roofs and envelopes build them: each keeps `src`'s colour and tags, a face that rises from an
/// edge of `orig` (has both its ends) also that edge's tags, and each its role's auto-tag (`role`
/// of its index and polygon). Their corners and edges have no tags.
fn built_faces(
    out: &[Poly],
    orig: &Poly,
    src: &Face,
    auto: Option<&AutoTags>,
    role: impl Fn(usize, &Poly) -> &'static str,
) -> Vec<Face> {
    let n = orig.len();
    let has = |f: &Poly, v: DVec3| f.iter().any(|w| w.distance_squared(v) < 1e-18);
    out.iter()
        .enumerate()
        .map(|(i, f)| {
            let role = role(i, f);
            let rising = |e: &usize| has(f, orig[*e]) && has(f, orig[(*e + 1) % n]);
            let edge = if role == "bottom" { None } else { (0..n).find(rising) };
            let face = match edge {
                Some(e) => src.risen_from_edge(e),
                None => src.derived(),
            };
            match auto {
                Some(a) => a.face(face, role),
                None => face,
            }
        })
        .collect()
}

/// Drops corners that lie on the line of their neighbours.
pub fn remove_collinear(p: &mut Poly) {
    let mut i = 0;
    while p.len() > 3 && i < p.len() {
        let k = p.len();
        let (a, b, c) = (p[(i + k - 1) % k], p[i], p[(i + 1) % k]);
        if (b - a).cross(c - b).length() <= 1e-9 * (b - a).length().max(1.0) * (c - b).length().max(1.0) {
            p.remove(i);
        } else {
            i += 1;
        }
    }
}

fn rectangle(p: &Poly, op: &str) -> Result<[DVec3; 4], String> {
    let not_rect = || format!("`{op}` needs a rectangle, but this shape has {} corners", p.len());
    let [a, b, c, d] = p.as_slice() else { return Err(not_rect()) };
    let (a, b, c, d) = (*a, *b, *c, *d);
    let tol = 1e-6 * (a.distance(b) + b.distance(c));
    let right =
        |x: DVec3, y: DVec3, z: DVec3| (y - x).normalize_or_zero().dot((z - y).normalize_or_zero()).abs() < 1e-6;
    if !(right(a, b, c) && right(b, c, d) && right(c, d, a)) || (a + c - b - d).length() > tol {
        return Err(format!("`{op}` needs a rectangle, but this quadrilateral's corners are not right angles"));
    }
    Ok([a, b, c, d])
}

/// A polygon's plane in two dimensions: x along its first edge, y along `n` × x.
struct PlaneFrame {
    origin: DVec3,
    u: DVec3,
    w: DVec3,
}

impl PlaneFrame {
    fn new(p: &Poly, n: DVec3) -> PlaneFrame {
        let u = (p[1] - p[0]).normalize_or_zero();
        PlaneFrame { origin: p[0], u, w: n.cross(u) }
    }

    fn flat(&self, v: DVec3) -> DVec2 {
        DVec2::new((v - self.origin).dot(self.u), (v - self.origin).dot(self.w))
    }

    fn back(&self, v: DVec2) -> DVec3 {
        self.origin + self.u * v.x + self.w * v.y
    }

    /// The straight skeleton of `p`, whose corners are the skeleton's first nodes: each node in
    /// the plane (a corner of `p` exactly) with its time.
    fn skeleton(
        &self,
        p: &Poly,
        motion: &[Motion],
        stop: Option<f64>,
    ) -> Result<(skeleton::Skeleton, Vec<(DVec3, f64)>), String> {
        let flat: Vec<DVec2> = p.iter().map(|v| self.flat(*v)).collect();
        let sk = skeleton::skeleton(&flat, motion, stop)?;
        let nodes = sk
            .nodes
            .iter()
            .enumerate()
            .map(|(i, n)| (p.get(i).copied().unwrap_or_else(|| self.back(n.at)), n.time))
            .collect();
        Ok((sk, nodes))
    }
}

/// The hip roof of slope 1 over a polygon: `faces[e]` is edge e's roof face (its corners with
/// the inset distance at each), `height` the last event's distance.
struct Skeleton {
    faces: Vec<Vec<(DVec3, f64)>>,
    height: f64,
}

impl Skeleton {
    /// Turns the hip ends into vertical gable ends. A hip end is an edge's face that is a
    /// triangle up to a node where it meets just two other faces, which go on from there along
    /// a ridge; the node moves back along the ridge's line until it is above the edge (where
    /// that is above the eaves and over the edge itself). Both faces along the ridge stay
    /// planar; the ridge keeps its slope (CityEngine's uneven ridge).
    fn gable_ends(&mut self, n: DVec3) {
        let near = |a: DVec3, b: DVec3| (a - b).length() < 1e-9;
        let mut moves = Vec::new();
        for (e, f) in self.faces.iter().enumerate() {
            let [(a, _), (b, _), node] = f[..] else { continue };
            let others: Vec<&Vec<(DVec3, f64)>> = self
                .faces
                .iter()
                .enumerate()
                .filter(|&(g, h)| g != e && h.iter().any(|c| near(c.0, node.0)))
                .map(|(_, h)| h)
                .collect();
            let [fa, fb] = others[..] else { continue };
            // The ridge: the node's neighbour in one face, not on this edge, that the other face shares.
            let beside = |h: &[(DVec3, f64)]| -> Vec<(DVec3, f64)> {
                let i = h.iter().position(|c| near(c.0, node.0)).unwrap_or(0);
                let k = h.len();
                vec![h[(i + k - 1) % k], h[(i + 1) % k]]
            };
            let Some(ridge) = beside(fa)
                .into_iter()
                .find(|c| !near(c.0, a) && !near(c.0, b) && beside(fb).iter().any(|d| near(d.0, c.0)))
            else {
                continue;
            };
            let inward = n.cross((b - a).normalize_or_zero());
            let (d_node, d_ridge) = ((node.0 - a).dot(inward), (ridge.0 - a).dot(inward));
            if d_ridge - d_node <= 1e-9 {
                continue;
            }
            let s = d_node / (d_ridge - d_node);
            let moved = (node.0 + (node.0 - ridge.0) * s, node.1 + (node.1 - ridge.1) * s);
            // A ridge that would reach the edge's wall below the eaves, or beside the edge, ends
            // in a hip.
            let along = (moved.0 - a).dot(b - a) / (b - a).length_squared();
            if moved.1 > 1e-9 && (-1e-9..=1.0 + 1e-9).contains(&along) {
                moves.push((node.0, moved));
            }
        }
        for (node, moved) in moves {
            for face in &mut self.faces {
                for corner in face.iter_mut().filter(|c| near(c.0, node)) {
                    *corner = moved;
                }
            }
        }
    }

    /// The roof faces at slope `tan`, lifted along `n`.
    fn faces(&self, n: DVec3, tan: f64) -> Vec<Poly> {
        let base: Poly = self.faces.iter().map(|f| f[0].0).rev().collect();
        let mut out = vec![base];
        out.extend(self.faces.iter().map(|f| f.iter().map(|(v, t)| *v + n * (t * tan)).collect()));
        out
    }
}

/// The work units a straight skeleton over the shape's polygon costs (`roofHip` and `roofGable`
/// off rectangles, `envelope`) beyond the one per vertex every operation pays: about 16 checks
/// of a reflex corner against an edge per unit.
pub fn skeleton_work(scope: &Scope, g: &Geometry) -> u64 {
    let Some(p) = g.world(scope).into_iter().next() else { return 0 };
    let n = newell(&p);
    let k = p.len();
    let reflex = (0..k).filter(|&i| (p[i] - p[(i + k - 1) % k]).cross(p[(i + 1) % k] - p[i]).dot(n) < 0.0).count();
    (skeleton::cost(k, reflex) / 16.0) as u64
}

/// The straight skeleton of `p` (wound counter-clockwise about `n`, a simple polygon), every
/// edge moving at unit speed: its hip roof of slope 1.
fn skeleton(p: &Poly, n: DVec3) -> Result<Skeleton, String> {
    let frame = PlaneFrame::new(p, n);
    let unit = vec![Motion { speed: 1.0, start: 0.0 }; p.len()];
    let (sk, nodes) = frame.skeleton(p, &unit, None)?;
    let faces = sk
        .faces
        .iter()
        .map(|f| {
            let mut corners: Vec<(DVec3, f64)> = f.corners.iter().map(|&i| nodes[i]).collect();
            corners.dedup_by(|x, y| (x.0 - y.0).length() < 1e-9);
            corners
        })
        .collect();
    Ok(Skeleton { faces, height: sk.height() })
}

/// How far `v` lies from the line of `p`'s first edge, across the polygon: where a shed roof's
/// plane rises from.
fn shed_run(p: &Poly, v: DVec3) -> f64 {
    distance_to_line(v, p[0], p[1 % p.len()])
}

/// How far `v` lies from the line through `a` and `b`.
fn distance_to_line(v: DVec3, a: DVec3, b: DVec3) -> f64 {
    let e = (b - a).normalize_or_zero();
    let w = v - a;
    (w - e * w.dot(e)).length()
}

/// A shed roof on any polygon: a plane rising at slope `tan` from its first edge, walls below it
/// on every other edge, the base underneath (a rectangle's shed keeps its own face order above).
fn shed(p: &Poly, n: DVec3, tan: f64) -> Vec<Poly> {
    let lift = |v: DVec3| v + n * (shed_run(p, v) * tan);
    let k = p.len();
    let mut faces = vec![p.iter().rev().copied().collect::<Poly>(), p.iter().map(|v| lift(*v)).collect()];
    for i in 0..k {
        let (a, b) = (p[i], p[(i + 1) % k]);
        faces.push(vec![a, b, lift(b), lift(a)]);
    }
    faces
}

/// Whether the polygon's corners all turn one way about `n`.
fn is_convex(p: &[DVec3], n: DVec3) -> bool {
    let k = p.len();
    (0..k).all(|i| (p[(i + 1) % k] - p[i]).cross(p[(i + 2) % k] - p[(i + 1) % k]).dot(n) >= -1e-12)
}

/// Every concave face split into convex ones (`convexify`). `None` if every face is convex already.
pub fn convexify(g: &Geometry) -> Option<Geometry> {
    let mut changed = false;
    let mut polys = Vec::with_capacity(g.polys.len());
    let mut faces = Vec::new();
    for (f, p) in g.polys.iter().enumerate() {
        let Some(pieces) = convex_piece_corners(p) else {
            polys.push(p.clone());
            faces.extend(g.face(f).cloned());
            continue;
        };
        changed = true;
        if let Some(src) = g.face(f) {
            // A piece's corner keeps its tags; its edge those of the face's edge it runs along
            // (a diagonal is new).
            let m = p.len();
            faces.extend(pieces.iter().map(|piece| {
                let corners = if src.corners.is_empty() {
                    Vec::new()
                } else {
                    let along = |k: usize| piece[(k + 1) % piece.len()] == (piece[k] + 1) % m;
                    let edge = |k: usize| if along(k) { src.edge_tags(piece[k]).clone() } else { Default::default() };
                    (0..piece.len())
                        .map(|k| Corner { vertex: src.vertex_tags(piece[k]).clone(), edge: edge(k) })
                        .collect()
                };
                Face { corners, ..src.derived() }
            }));
        }
        polys.extend(pieces.into_iter().map(|piece| piece.into_iter().map(|k| p[k]).collect::<Poly>()));
    }
    changed.then(|| Geometry::new(polys, g.closed).with_faces(faces))
}

/// A concave polygon split into convex ones (see [`convex_piece_corners`]). `None` for a convex
/// (or degenerate) polygon.
pub fn convex_pieces(p: &Poly) -> Option<Vec<Poly>> {
    let pieces = convex_piece_corners(p)?;
    Some(pieces.into_iter().map(|piece| piece.into_iter().map(|k| p[k]).collect::<Poly>()).collect())
}

/// A concave polygon split into convex ones, each as the indices of its corners in `p`:
/// ear-clipped into triangles, then triangles merged across their diagonals while the merged
/// polygon stays convex (Hertel and Mehlhorn). `None` for a convex (or degenerate) polygon.
fn convex_piece_corners(p: &Poly) -> Option<Vec<Vec<usize>>> {
    let n = newell(p).normalize_or_zero();
    if p.len() <= 3 || n == DVec3::ZERO || is_convex(p, n) {
        return None;
    }
    let points: Vec<glam::Vec3> = p.iter().map(|v| v.as_vec3()).collect();
    let mut pieces: Vec<Vec<usize>> = Vec::new();
    crate::model::triangulate::ear_clip(&points, n.as_vec3(), |a, b, c| {
        pieces.push(vec![a as usize, b as usize, c as usize])
    });
    // Merge two pieces that share a diagonal (i, j) when the result is convex.
    let mut merged = true;
    while merged {
        merged = false;
        'search: for x in 0..pieces.len() {
            for y in x + 1..pieces.len() {
                let (a, b) = (&pieces[x], &pieces[y]);
                for s in 0..a.len() {
                    let (i, j) = (a[s], a[(s + 1) % a.len()]);
                    let Some(t) = (0..b.len()).find(|&t| b[t] == j && b[(t + 1) % b.len()] == i) else { continue };
                    // a from j round to i, then b's corners strictly between i and j.
                    let mut union: Vec<usize> = (0..a.len()).map(|k| a[(s + 1 + k) % a.len()]).collect();
                    union.extend((2..b.len()).map(|k| b[(t + k) % b.len()]));
                    let corners: Vec<DVec3> = union.iter().map(|&k| p[k]).collect();
                    if is_convex(&corners, n) {
                        pieces[x] = union;
                        pieces.swap_remove(y);
                        merged = true;
                        break 'search;
                    }
                }
            }
        }
    }
    Some(pieces)
}

/// The geometry projected onto the scope's y = 0 plane (`footprint`): the faces that look down
/// (every face, for a flat shape), flattened and turned up. Exact where each line along y meets
/// the surface at most twice (a mass without overhangs); elsewhere the layers overlap.
pub fn footprint(scope: &Scope, g: &Geometry) -> Shaped {
    let down: Vec<&Poly> = g.polys.iter().filter(|p| newell(p).y < -1e-12).collect();
    let chosen: Vec<&Poly> = if down.is_empty() { g.polys.iter().collect() } else { down };
    let polys: Vec<Poly> = chosen
        .into_iter()
        .map(|p| {
            let mut q: Poly = p.iter().map(|v| DVec3::new(v.x, 0.0, v.z)).collect();
            if newell(&q).y < 0.0 {
                q.reverse();
            }
            dedup(&mut q);
            q
        })
        .filter(|q| q.len() >= 3 && newell(q).length() > 1e-12)
        .collect();
    let flat = Geometry::new(polys, false);
    let world = flat.world(scope);
    fit(world, scope.axes, false, scope.origin)
}

/// The scope turned about its third axis so that axes `first` and `second` span the
/// minimum-area rectangle around the geometry seen along the third, `first` along the longer
/// side (`alignScopeToGeometryBBox`); the geometry stays where it is.
pub fn align_to_bbox(scope: &Scope, g: &Geometry, first: usize, second: usize) -> Shaped {
    let (u, v) = (scope.axes[first], scope.axes[second]);
    let world = g.world(scope);
    let mut pts: Vec<glam::DVec2> = world.iter().flatten().map(|p| glam::DVec2::new(p.dot(u), p.dot(v))).collect();
    pts.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    pts.dedup_by(|a, b| (*a - *b).length() < 1e-9);
    // Convex hull (monotone chain), then the hull edge whose direction gives the smallest box.
    let cross = |o: glam::DVec2, a: glam::DVec2, b: glam::DVec2| (a - o).perp_dot(b - o);
    let mut hull: Vec<glam::DVec2> = Vec::new();
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &glam::DVec2>> =
            if pass == 0 { Box::new(pts.iter()) } else { Box::new(pts.iter().rev()) };
        for &p in iter {
            while hull.len() >= start + 2 && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0 {
                hull.pop();
            }
            hull.push(p);
        }
        hull.pop();
    }
    let mut best: Option<(f64, glam::DVec2, f64, f64)> = None;
    for i in 0..hull.len() {
        let Some(d) = (hull[(i + 1) % hull.len()] - hull[i]).try_normalize() else { continue };
        let e = d.perp();
        let (mut lo, mut hi) = (glam::DVec2::splat(f64::INFINITY), glam::DVec2::splat(f64::NEG_INFINITY));
        for p in &hull {
            let q = glam::DVec2::new(p.dot(d), p.dot(e));
            lo = lo.min(q);
            hi = hi.max(q);
        }
        let size = hi - lo;
        let area = size.x * size.y;
        if best.is_none_or(|b| area < b.0 - 1e-9) {
            best = Some((area, d, size.x, size.y));
        }
    }
    let Some((_, d, along, across)) = best else { return (*scope, g.clone()) };
    let d = if along >= across { d } else { d.perp() };
    let mut axes = scope.axes;
    axes[first] = (u * d.x + v * d.y).normalize();
    axes[second] = (u * -d.y + v * d.x).normalize();
    // Keep the frame right-handed: the fixed axis stays, the second turns over if needed.
    if axes[0].cross(axes[1]).dot(axes[2]) < 0.0 {
        axes[second] = -axes[second];
    }
    with_faces(fit(world, axes, g.closed, scope.origin), g.faces.clone())
}

/// The (base height, angle) of each edge from `envelope`'s pairs, by the street side its outward
/// normal faces: front; front, back; front, back, sides; or front, back, right, left.
pub fn envelope_sides(edges: &[FaceKind], per_edge: &mut [(f64, f64)], pairs: &[(f64, f64)]) {
    for (class, slot) in edges.iter().zip(per_edge.iter_mut()) {
        let pick = match (class.world, pairs.len()) {
            (FaceClass::Front, _) => Some(0),
            (FaceClass::Back, 2..) => Some(1),
            (FaceClass::Right | FaceClass::Left, 3) => Some(2),
            (FaceClass::Right, 4..) => Some(2),
            (FaceClass::Left, 4..) => Some(3),
            _ => None,
        };
        if let Some(k) = pick {
            *slot = pairs[k];
        }
    }
}

/// A pyramid over the shape's first polygon, its apex `h` along the normal above the polygon's
/// area centroid (`taper`); the scope keeps its x axis as far as it can, y along the normal.
///
/// The faces keep the polygon's face data (a side also its edge's tags); with `tagging`, they
/// get the auto-tags `taper.bottom` and `taper.side`.
pub fn taper(scope: &Scope, g: &Geometry, h: f64, tagging: bool) -> Result<Shaped, String> {
    let world = g.world(scope);
    let (source, p) = world.into_iter().enumerate().find(|(_, p)| p.len() >= 3).ok_or("`taper` needs a polygon")?;
    let normal = newell(&p);
    let n = normal.try_normalize().ok_or("`taper` needs a polygon with an area")?;
    // Area centroid: fan triangles from the first corner, weighted by their signed areas.
    let (mut sum, mut weight) = (DVec3::ZERO, 0.0);
    for i in 1..p.len() - 1 {
        let w = (p[i] - p[0]).cross(p[i + 1] - p[0]).dot(n) / 2.0;
        sum += (p[0] + p[i] + p[i + 1]) / 3.0 * w;
        weight += w;
    }
    let centroid = if weight.abs() > 1e-12 { sum / weight } else { p.iter().copied().sum::<DVec3>() / p.len() as f64 };
    let apex = centroid + n * h;
    let k = p.len();
    let mut faces = vec![p.iter().rev().copied().collect::<Poly>()];
    for i in 0..k {
        faces.push(vec![p[i], p[(i + 1) % k], apex]);
    }
    if h < 0.0 {
        faces.iter_mut().for_each(|f| f.reverse());
    }
    let mut data = Vec::new();
    if !g.faces.is_empty() || tagging {
        let auto = tagging.then(|| AutoTags::new("taper", &["bottom", "side"]));
        let tag = |f: Face, role: &str| match &auto {
            Some(a) => a.face(f, role),
            None => f,
        };
        let src = face_of(g, source);
        data.push(tag(src.reversed(), "bottom"));
        for i in 0..k {
            let j = (i + 1) % k;
            let corners = if src.corners.is_empty() {
                Vec::new()
            } else {
                let (vi, vj) = (src.vertex_tags(i), src.vertex_tags(j));
                vec![
                    Corner { vertex: vi.clone(), edge: src.edge_tags(i).clone() },
                    Corner { vertex: vj.clone(), edge: vj.clone() },
                    Corner { vertex: Default::default(), edge: vi.clone() },
                ]
            };
            data.push(tag(Face { corners, ..src.risen_from_edge(i) }, "side"));
        }
        if h < 0.0 {
            data.iter_mut().for_each(|f| *f = f.reversed());
        }
    }
    Ok(with_faces(fit(faces, axes_for_normal(n, scope), true, scope.origin), data))
}

/// The distance from a polygon's vertex centroid to its nearest edge: how far a pyramid's apex
/// is from its eaves.
fn inradius(p: &Poly) -> f64 {
    let k = p.len();
    let centroid = p.iter().copied().sum::<DVec3>() / k.max(1) as f64;
    (0..k).map(|i| distance_to_segment(centroid, p[i], p[(i + 1) % k])).fold(f64::INFINITY, f64::min)
}

/// How far `v` lies from the segment from `a` to `b`.
fn distance_to_segment(v: DVec3, a: DVec3, b: DVec3) -> f64 {
    let along = (v - a).dot(b - a);
    if along < 0.0 {
        v.distance(a)
    } else if along > (b - a).length_squared() {
        v.distance(b)
    } else {
        distance_to_line(v, a, b)
    }
}

/// A pyramid roof (`roofPyramid`): the vertex centroid raised to the apex and joined to every
/// corner, as CityEngine builds it on any polygon (on a concave one the triangles may overlap).
fn pyramid(p: &Poly, n: DVec3, tan: f64) -> Vec<Poly> {
    let k = p.len();
    let centroid = p.iter().copied().sum::<DVec3>() / k as f64;
    let apex = centroid + n * (inradius(p) * tan);
    let mut faces = vec![p.iter().rev().copied().collect::<Poly>()];
    for i in 0..k {
        faces.push(vec![p[i], p[(i + 1) % k], apex]);
    }
    faces
}

/// How `roofRidge` places its ridge on a polygon: parallel to the scope's x projected onto the
/// polygon's plane, halfway across the polygon's extent perpendicular to it.
struct RidgeFrame {
    across: DVec3,
    /// Where the ridge is along `across`, and half the polygon's extent along it.
    middle: f64,
    half: f64,
}

impl RidgeFrame {
    fn new(scope: &Scope, p: &Poly, n: DVec3) -> RidgeFrame {
        let along = axes_for_normal(n, scope)[0];
        let across = n.cross(along);
        let (lo, hi) = p
            .iter()
            .map(|v| v.dot(across))
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), x| (lo.min(x), hi.max(x)));
        RidgeFrame { across, middle: (lo + hi) / 2.0, half: (hi - lo) / 2.0 }
    }

    /// The roof at slope `tan`: two planes rising from the far sides of the polygon's extent to
    /// the ridge, the polygon on each side of the ridge lifted onto its plane, vertical walls
    /// from every edge up to the roof, and the base.
    fn roof(&self, p: &Poly, n: DVec3, tan: f64) -> Vec<Poly> {
        let lift = |v: DVec3| v + n * ((self.half - (v.dot(self.across) - self.middle).abs()) * tan);
        let (low, high) = geom::split_by_plane(p, self.across, self.middle);
        let mut faces = vec![p.iter().rev().copied().collect::<Poly>()];
        faces.extend(low.into_iter().chain(high).map(|piece| piece.into_iter().map(lift).collect::<Poly>()));
        let k = p.len();
        for i in 0..k {
            let (a, b) = (p[i], p[(i + 1) % k]);
            let (sa, sb) = (a.dot(self.across) - self.middle, b.dot(self.across) - self.middle);
            let mut wall = vec![a, b, lift(b)];
            // An edge across the ridge: the wall's top bends where it passes under the ridge.
            if (sa < 0.0) != (sb < 0.0) && sa != sb {
                wall.push(lift(a + (b - a) * (sa / (sa - sb))));
            }
            wall.push(lift(a));
            faces.push(wall);
        }
        faces
    }
}

/// The zoning envelope over a simple polygon: each edge a vertical wall up to its base height,
/// then a plane sloping inwards at its angle (90° or more, or less than 0: a wall all the way up;
/// 0: flat at the base height), the planes cut with each other as a hip roof's are (the straight
/// skeleton of the edges moving at the run of their slopes from their base heights), and the
/// volume sealed at `max_height`. Base heights below 0 count as 0.
///
/// Its faces keep the base face's data as a roof's do ([`built_faces`]); with `tagging`, they get
/// the auto-tags `envelope.bottom`, `envelope.top`, `envelope.side.base` (the vertical walls) and
/// `envelope.side.slope`.
pub fn envelope(
    scope: &Scope,
    g: &Geometry,
    max_height: f64,
    per_edge: &[(f64, f64)],
    tagging: bool,
) -> Result<Shaped, String> {
    let op = "envelope";
    let none = || Ok((Scope { size: DVec3::ZERO, ..*scope }, Geometry::new(Vec::new(), false)));
    // No height leaves no volume (a zoning table that gives 0, as CityEngine derives it).
    if max_height <= 0.0 {
        return none();
    }
    let (p, n) = roof_base(scope, g, op)?;
    let mut top = max_height;
    let motion: Vec<Motion> = (0..p.len())
        .map(|i| {
            let (base, angle) = per_edge.get(i).copied().unwrap_or((0.0, 90.0));
            let base = base.max(0.0);
            let tan = angle.to_radians().tan();
            if !(0.0..90.0).contains(&angle) {
                Motion { speed: 0.0, start: 0.0 }
            } else if tan <= 1e-9 {
                top = top.min(base);
                Motion { speed: 0.0, start: 0.0 }
            } else {
                Motion { speed: 1.0 / tan, start: base }
            }
        })
        .collect();
    if top <= 0.0 {
        return none();
    }
    let frame = PlaneFrame::new(&p, n);
    let (sk, nodes) = frame.skeleton(&p, &motion, Some(top)).map_err(|e| format!("`{op}`: {e}"))?;
    let lifted: Vec<DVec3> = nodes.iter().map(|&(v, t)| v + n * t).collect();
    let mut faces = vec![p.iter().rev().copied().collect::<Poly>()];
    faces.extend(sk.faces.iter().map(|f| &f.corners).chain(&sk.tops).map(|c| c.iter().map(|&i| lifted[i]).collect()));
    let faces: Vec<Poly> = faces
        .into_iter()
        .map(|mut f| {
            f.dedup_by(|a, b| a.distance(*b) < 1e-9);
            dedup(&mut f);
            f
        })
        .filter(|f| f.len() >= 3 && newell(f).length() > 1e-12)
        .collect();
    let data = if !g.faces.is_empty() || tagging {
        let auto = tagging.then(|| AutoTags::new("envelope", &["bottom", "top", "side.base", "side.slope"]));
        let role = |_: usize, f: &Poly| {
            let up = newell(f).normalize_or_zero().dot(n);
            if up < -1.0 + 1e-6 {
                "bottom"
            } else if up > 1.0 - 1e-6 {
                "top"
            } else if up.abs() < 1e-6 {
                "side.base"
            } else {
                "side.slope"
            }
        };
        let orig = g.world(scope).into_iter().next().unwrap_or_default();
        built_faces(&faces, &orig, &face_of(g, 0), auto.as_ref(), role)
    } else {
        Vec::new()
    };
    Ok(with_faces(fit(faces, axes_for_normal(n, scope), true, scope.origin), data))
}

/// Fits inserted geometry (normalized to its own box, natural size `natural`) into the scope:
/// zero-size axes take the size that keeps the asset's proportions.
pub fn insert_size(size: DVec3, natural: DVec3) -> DVec3 {
    let mut ratios = Vec::new();
    for i in 0..3 {
        if size[i] > EPS && natural[i] > EPS {
            ratios.push(size[i] / natural[i]);
        }
    }
    let k = if ratios.is_empty() { 1.0 } else { ratios.iter().sum::<f64>() / ratios.len() as f64 };
    let mut out = size;
    for i in 0..3 {
        if size[i] <= EPS {
            out[i] = natural[i] * k;
        }
    }
    out
}

/// A loaded asset in normalized coordinates with its natural size.
pub fn asset_geometry(model: &crate::model::Model) -> Option<(Geometry, DVec3)> {
    let world: Vec<Poly> = model.faces.iter().map(|f| f.polygon.iter().map(|v| v.as_dvec3()).collect()).collect();
    if world.is_empty() {
        return None;
    }
    let (s, g) = geom::fit(world, [DVec3::X, DVec3::Y, DVec3::Z], false, DVec3::ZERO);
    Some((g, s.size))
}

/// `insertAlongUV` on the shape's texture space, which is the scope's extent here (see
/// [`uv_axis`]): the asset's x-span (normalized to its box) across u, its z-span across -v, its
/// y-span `height` high along the scope axis across the uv plane (y on a lot, the normal on a
/// face); then cut to the prism over the shape's polygons (each convex piece on its own).
pub fn insert_along_uv(scope: &Scope, g: &Geometry, asset: &Geometry, height: f64) -> Vec<Poly> {
    let size = scope.size;
    let v_axis = uv_axis(size, true);
    let h_axis = if v_axis == 2 { 1 } else { 2 };
    let laid: Vec<Poly> = asset
        .polys
        .iter()
        .map(|p| {
            p.iter()
                .map(|a| {
                    scope.origin
                        + scope.axes[0] * (a.x * size.x)
                        + scope.axes[v_axis] * ((1.0 - a.z) * size[v_axis])
                        + scope.axes[h_axis] * (a.y * height)
                })
                .collect()
        })
        .collect();
    // Laid over flipped axes when v runs along z (asset z goes to -v): keep the faces outwards.
    let laid: Vec<Poly> = if v_axis == 2 {
        laid.into_iter()
            .map(|mut p| {
                p.reverse();
                p
            })
            .collect()
    } else {
        laid
    };
    let mut out = Vec::new();
    for p in g.world(scope) {
        let Some(n) = newell(&p).try_normalize() else { continue };
        for piece in convex_pieces(&p).unwrap_or_else(|| vec![p.clone()]) {
            let mut cut = laid.clone();
            let k = piece.len();
            for i in 0..k {
                let (a, b) = (piece[i], piece[(i + 1) % k]);
                let Some(outward) = (b - a).cross(n).try_normalize() else { continue };
                // Only planes something reaches beyond cut: the asset's faces that lie on the
                // outline (a rectangle's sides) stay.
                let offset = outward.dot(a);
                if cut.iter().flatten().any(|v| outward.dot(*v) > offset + 1e-7) {
                    cut = geom::clip_to_plane(cut, outward, offset, false);
                }
            }
            out.extend(cut.into_iter().filter(|q| q.len() >= 3));
        }
    }
    out
}

/// The scope axis a texture direction runs along: u along x; v along the other in-plane axis, y
/// for a face (whose scope is flat in z), z for a lot (flat in y).
pub fn uv_axis(size: DVec3, v: bool) -> usize {
    let flat_y = size.y <= 1e-9 && size.z > 1e-9;
    if !v {
        0
    } else if flat_y {
        2
    } else {
        1
    }
}

/// Whether all polygons lie in one plane, their normals within `tolerance` degrees of the
/// first's and their corners on its plane (to a millionth of the shape's extent).
pub fn is_planar(world: &[Poly], tolerance: f64) -> bool {
    let Some(n) = world.iter().find_map(|p| newell(p).try_normalize()) else { return true };
    let Some(o) = world.iter().flatten().next().copied() else { return true };
    let extent = world.iter().flatten().map(|v| (*v - o).length()).fold(0.0, f64::max).max(1.0);
    let cos = tolerance.clamp(0.0, 90.0).to_radians().cos() - 1e-9;
    world.iter().all(|p| newell(p).try_normalize().is_none_or(|m| m.dot(n) >= cos))
        && world.iter().flatten().all(|v| (*v - o).dot(n).abs() <= 1e-6 * extent + extent * (1.0 - cos).sqrt())
}

/// Each edge of the polygons once (its corners rounded to a micrometre), with how many polygons
/// have it and its length.
fn edge_uses(world: &[Poly]) -> std::collections::HashMap<([i64; 3], [i64; 3]), (usize, f64)> {
    let key = geom::key;
    let mut count: std::collections::HashMap<([i64; 3], [i64; 3]), (usize, f64)> = Default::default();
    for p in world {
        for i in 0..p.len() {
            let (a, b) = (p[i], p[(i + 1) % p.len()]);
            let (ka, kb) = (key(a), key(b));
            let k = if ka <= kb { (ka, kb) } else { (kb, ka) };
            count.entry(k).or_insert((0, a.distance(b))).0 += 1;
        }
    }
    count
}

/// The total length of the edges that belong to one polygon only (the shape's outline).
pub fn boundary_length(world: &[Poly]) -> f64 {
    edge_uses(world).values().filter(|(n, _)| *n == 1).map(|(_, l)| l).sum()
}

/// CGA's closed surface: at least one face, and every edge shared by exactly two faces.
pub fn is_closed_surface(world: &[Poly]) -> bool {
    !world.is_empty() && edge_uses(world).values().all(|(n, _)| *n == 2)
}

/// A standard normal number from two uniform ones (Box-Muller).
fn normal(rng: &mut Rng) -> f64 {
    let u = rng.next_f64().max(1e-300);
    (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * rng.next_f64()).cos()
}

/// The scopes of `n` scattered point shapes (size 0): on the faces (area-weighted, y along the
/// face's normal) or in the scope box (the parent's axes), uniform or, with `spread` (the mean's
/// place and the deviation per scope axis), gaussian. On a surface the gaussian is drawn by
/// weighting uniform surface points, best of 32 tries, so points stay on the faces.
pub fn scatter(
    scope: &Scope,
    g: &Geometry,
    on_surface: bool,
    n: usize,
    spread: Option<(ScatterMean, DVec3)>,
    rng: &mut Rng,
) -> Vec<Scope> {
    let size = scope.size;
    let mean = spread.map(|(m, _)| match m {
        ScatterMean::Center => DVec3::splat(0.5),
        ScatterMean::Side(axis, positive) => {
            let mut c = DVec3::splat(0.5);
            c[axis.index()] = if positive { 1.0 } else { 0.0 };
            c
        }
    });
    let local = |p: DVec3| scope.matrix().transpose() * (p - scope.origin);
    let weight = |p: DVec3| match (spread, mean) {
        (Some((_, sd)), Some(m)) => {
            let d = (local(p) - m * size) / sd.max(DVec3::splat(1e-9));
            (-0.5 * d.length_squared()).exp()
        }
        _ => 1.0,
    };
    let triangles: Vec<[DVec3; 3]> = if on_surface {
        g.world(scope)
            .iter()
            .filter(|p| p.len() >= 3)
            .flat_map(|p| (1..p.len() - 1).map(|i| [p[0], p[i], p[i + 1]]))
            .collect()
    } else {
        Vec::new()
    };
    let areas: Vec<f64> = triangles.iter().map(|[a, b, c]| (*b - *a).cross(*c - *a).length() / 2.0).collect();
    let total: f64 = areas.iter().sum();
    if on_surface && total > 1e-12 {
        let surface_point = |rng: &mut Rng| {
            let mut pick = rng.next_f64() * total;
            let k = areas.iter().position(|a| {
                pick -= a;
                pick <= 0.0
            });
            let [a, b, c] = triangles[k.unwrap_or(triangles.len() - 1)];
            let (mut u, mut v) = (rng.next_f64(), rng.next_f64());
            if u + v > 1.0 {
                (u, v) = (1.0 - u, 1.0 - v);
            }
            (a + (b - a) * u + (c - a) * v, (b - a).cross(c - a).normalize_or_zero())
        };
        return (0..n)
            .map(|_| {
                let (mut best, mut best_w) = surface_point(rng);
                let mut best_weight = weight(best);
                for _ in 1..if spread.is_some() { 32 } else { 1 } {
                    let (p, nrm) = surface_point(rng);
                    let w = weight(p);
                    if w > best_weight {
                        (best, best_w, best_weight) = (p, nrm, w);
                    }
                }
                let y = best_w;
                let x = (scope.axes[0] - y * scope.axes[0].dot(y))
                    .try_normalize()
                    .unwrap_or_else(|| (scope.axes[2] - y * scope.axes[2].dot(y)).try_normalize().unwrap_or(DVec3::X));
                Scope { origin: best, axes: [x, y, x.cross(y)], size: DVec3::ZERO }
            })
            .collect();
    }
    (0..n)
        .map(|_| {
            let n01 = match (spread, mean) {
                (Some((_, sd)), Some(m)) => {
                    let d = DVec3::new(normal(rng), normal(rng), normal(rng)) * sd;
                    (m + d / size.max(DVec3::splat(1e-9))).clamp(DVec3::ZERO, DVec3::ONE)
                }
                _ => DVec3::new(rng.next_f64(), rng.next_f64(), rng.next_f64()),
            };
            Scope { origin: scope.world_point(n01), size: DVec3::ZERO, ..*scope }
        })
        .collect()
}

/// The geometry mirrored inside its scope along the flipped axes; an odd number of flips turns
/// each polygon's winding round so its faces still face outwards.
pub fn mirror(g: &Geometry, flip: [bool; 3]) -> Geometry {
    let odd = flip.iter().filter(|f| **f).count() % 2 == 1;
    let polys = g
        .polys
        .iter()
        .map(|p| {
            let mut q: Poly = p
                .iter()
                .map(|v| DVec3::from_array([0, 1, 2].map(|k| if flip[k] { 1.0 - v[k] } else { v[k] })))
                .collect();
            if odd {
                q.reverse();
            }
            q
        })
        .collect();
    let faces = if odd { g.faces.iter().map(Face::reversed).collect() } else { g.faces.clone() };
    Geometry::new(polys, g.closed).with_faces(faces)
}

/// The same box with its axes a signed permutation of the scope's: new axis j is old axis
/// `order[j]`, turned over where `flip` says (for that old axis), and the origin moves to the
/// corner those axes start from. The geometry stays where it is in the world: its normalized
/// coordinates are permuted and flipped with the axes, exactly.
fn reframe(scope: &Scope, g: &Geometry, order: [usize; 3], flip: [bool; 3]) -> Shaped {
    let corner = DVec3::from_array([0, 1, 2].map(|k| if flip[k] { 1.0 } else { 0.0 }));
    let axes = order.map(|k| if flip[k] { -scope.axes[k] } else { scope.axes[k] });
    let size = DVec3::from_array(order.map(|k| scope.size[k]));
    let mut out = g.clone();
    for v in out.polys.iter_mut().flatten() {
        *v = DVec3::from_array(order.map(|k| if flip[k] { 1.0 - v[k] } else { v[k] }));
    }
    (Scope { origin: scope.world_point(corner), axes, size }, out)
}

/// The scope corners `setPivot` numbers, in normalized scope coordinates: the bottom ring
/// (y = 0) from the origin along x first, then the ring above it.
const PIVOT_CORNERS: [[bool; 3]; 8] = [
    [false, false, false],
    [true, false, false],
    [true, false, true],
    [false, false, true],
    [false, true, false],
    [true, true, false],
    [true, true, true],
    [false, true, true],
];

/// `setPivot(axisMap, corner)`: the scope's box seen from one of its corners (0 to 7, see
/// [`PIVOT_CORNERS`]), every new axis pointing into the box. `map` names the old axis each new
/// one follows at corner 0 (`xyz` [0, 1, 2], `yzx` [2, 0, 1], `zxy` [1, 2, 0]); at another
/// corner the new y still follows `map[1]`, and x and z take `map[0]` and `map[2]` in whichever
/// order keeps the scope's handedness. The new pivot is the returned scope's origin and axes.
pub fn set_pivot(scope: &Scope, g: &Geometry, map: [usize; 3], corner: usize) -> Shaped {
    let flip = PIVOT_CORNERS[corner % 8];
    let inward = |k: usize| if flip[k] { -scope.axes[k] } else { scope.axes[k] };
    let kept = glam::DMat3::from_cols(inward(map[0]), inward(map[1]), inward(map[2])).determinant();
    let order = if kept * scope.handedness() > 0.0 { map } else { [map[2], map[1], map[0]] };
    reframe(scope, g, order, flip)
}

/// `mirrorScope(x, y, z)`: the scope turned over along the flagged axes (its origin moves to
/// the far side of each); the geometry stays where it is.
pub fn mirror_scope(scope: &Scope, g: &Geometry, flip: [bool; 3]) -> Shaped {
    reframe(scope, g, [0, 1, 2], flip)
}

/// Geometry placed into a scope in normalized coordinates (an asset, a primitive) faces
/// outwards in a mirrored scope too: there its windings turn round.
pub fn facing_out(mut g: Geometry, scope: &Scope) -> Geometry {
    if scope.handedness() < 0.0 {
        g.polys.iter_mut().for_each(|p| p.reverse());
    }
    g
}

/// `rectify(angle)`: edges within `angle` degrees of a scope axis made parallel to it, in the
/// scope plane (xy, yz or zx) most parallel to the shape. Each polygon on its own: a run of
/// neighbouring edges snapped to one axis becomes one line there (at their length-weighted mean
/// offset), the other edges keep their lines, and every corner moves to where its two edges'
/// lines meet (onto the snapped line where they do not), within the polygon's plane. `None` if
/// nothing moves.
pub fn rectify(scope: &Scope, g: &Geometry, angle: f64) -> Option<Shaped> {
    let tolerance = angle.clamp(0.0, 45.0).to_radians().sin();
    if tolerance <= 0.0 {
        return None;
    }
    let local: Vec<Poly> = g.polys.iter().map(|p| p.iter().map(|&v| v * scope.size).collect()).collect();
    let area: DVec3 = local.iter().map(|p| newell(p)).sum();
    let normal_axis = (0..3).max_by(|&a, &b| area[a].abs().total_cmp(&area[b].abs()))?;
    let (u, v) = ((normal_axis + 1) % 3, (normal_axis + 2) % 3);
    let mut changed = false;
    let mut world = Vec::with_capacity(local.len());
    for p in &local {
        let moved = rectify_polygon(p, u, v, normal_axis, tolerance);
        changed |= moved.is_some();
        let p = moved.as_ref().unwrap_or(p);
        if p.len() >= 3 {
            world.push(p.iter().map(|&c| scope.origin + scope.matrix() * c).collect());
        }
    }
    changed.then(|| fit(world, scope.axes, g.closed, scope.origin))
}

/// One polygon of [`rectify`] in local scope coordinates, `u` and `v` spanning its plane of
/// projection and `w` across it; `None` if no corner moves (no edge within `tolerance`, a
/// sine, of an axis that is not on it already).
fn rectify_polygon(p: &Poly, u: usize, v: usize, w: usize, tolerance: f64) -> Option<Poly> {
    let k = p.len();
    if k < 3 {
        return None;
    }
    let q: Vec<glam::DVec2> = p.iter().map(|c| glam::DVec2::new(c[u], c[v])).collect();
    // Which axis each edge snaps to: 0 (u: the line v = c), 1 (v: u = c), or none.
    let snap: Vec<Option<usize>> = (0..k)
        .map(|i| {
            let d = (q[(i + 1) % k] - q[i]).try_normalize()?;
            let (off_u, off_v) = (d.y.abs(), d.x.abs());
            if off_u < tolerance && off_u <= off_v {
                Some(0)
            } else if off_v < tolerance {
                Some(1)
            } else {
                None
            }
        })
        .collect();
    if snap.iter().all(Option::is_none) {
        return None;
    }
    // A run of neighbouring edges snapped to one axis shares its line, even across the start.
    let start = (0..k).find(|&i| snap[i] != snap[(i + k - 1) % k])?;
    let mut offset = vec![0.0; k];
    let mut i = 0;
    while i < k {
        let first = (start + i) % k;
        let Some(axis) = snap[first] else {
            i += 1;
            continue;
        };
        let run: Vec<usize> = (i..k).map(|j| (start + j) % k).take_while(|&e| snap[e] == Some(axis)).collect();
        let across = |c: glam::DVec2| if axis == 0 { c.y } else { c.x };
        let (mut sum, mut weight) = (0.0, 0.0);
        for &e in &run {
            let (a, b) = (q[e], q[(e + 1) % k]);
            let len = a.distance(b);
            sum += len * (across(a) + across(b)) / 2.0;
            weight += len;
        }
        let c = if weight > EPS { sum / weight } else { across(q[first]) };
        run.iter().for_each(|&e| offset[e] = c);
        i += run.len();
    }
    // Each edge's line as a point and a direction.
    let line = |e: usize| -> (glam::DVec2, glam::DVec2) {
        match snap[e] {
            Some(0) => (glam::DVec2::new(q[e].x, offset[e]), glam::DVec2::X),
            Some(_) => (glam::DVec2::new(offset[e], q[e].y), glam::DVec2::Y),
            None => (q[e], q[(e + 1) % k] - q[e]),
        }
    };
    let plane = newell(p);
    let moved: Poly = (0..k)
        .map(|i| {
            let (before, after) = ((i + k - 1) % k, i);
            let target = match (snap[before], snap[after]) {
                (None, None) => q[i],
                _ => {
                    let ((a, da), (b, db)) = (line(before), line(after));
                    let det = da.perp_dot(db);
                    if det.abs() > 1e-9 * da.length() * db.length() {
                        a + da * ((b - a).perp_dot(db) / det)
                    } else {
                        // Parallel lines: the corner goes onto the snapped one, straight across.
                        let (s, ds) = if snap[after].is_some() { (b, db) } else { (a, da) };
                        let d = ds.normalize();
                        s + d * (q[i] - s).dot(d)
                    }
                }
            };
            let mut c = p[i];
            c[u] = target.x;
            c[v] = target.y;
            // Back into the polygon's plane along the projection axis.
            if plane[w].abs() > EPS {
                c[w] -= (plane[u] * (target.x - q[i].x) + plane[v] * (target.y - q[i].y)) / plane[w];
            }
            c
        })
        .collect();
    if moved.iter().zip(p).all(|(a, b)| a.distance_squared(*b) < EPS * EPS) {
        return None;
    }
    let mut moved = moved;
    dedup(&mut moved);
    Some(moved)
}

/// `reduceGeometry(tolerance)`: the faces simplified to the fraction `1 - tolerance` of their
/// vertices (see `reduce.rs`); edges and points stay as they are. `None` if nothing changes.
pub fn reduce_geometry(scope: &Scope, g: &Geometry, tolerance: f64) -> Option<Shaped> {
    let local: Vec<Poly> = g.polys.iter().map(|p| p.iter().map(|&v| v * scope.size).collect()).collect();
    let mut reduced = super::reduce::reduce(&local, tolerance)?;
    reduced.extend(local.into_iter().filter(|p| p.len() < 3));
    let world =
        reduced.into_iter().map(|p| p.into_iter().map(|c| scope.origin + scope.matrix() * c).collect()).collect();
    Some(fit(world, scope.axes, g.closed, scope.origin))
}

/// How `alignScopeToGeometry` picks its edge.
pub enum EdgePick {
    Index(f64),
    Longest,
    Shortest,
}

/// Turns the scope so its x runs along an edge of a face and its y (`z_up`: its z) along the
/// face's normal; the geometry stays where it is. `face` `None` picks the largest face.
pub fn align_to_geometry(
    scope: &Scope,
    g: &Geometry,
    z_up: bool,
    face: Option<f64>,
    edge: EdgePick,
) -> Result<Shaped, String> {
    let world = g.world(scope);
    if world.is_empty() {
        return Ok((*scope, g.clone()));
    }
    let wrap = |i: f64, n: usize| (i.round() as i64).rem_euclid(n as i64) as usize;
    let f = match face {
        Some(i) => wrap(i, world.len()),
        None => (0..world.len())
            .max_by(|&a, &b| newell(&world[a]).length().total_cmp(&newell(&world[b]).length()))
            .unwrap_or(0),
    };
    let p = &world[f];
    let n = newell(p);
    if n.length() < 1e-12 || p.len() < 2 {
        return Err("`alignScopeToGeometry` needs a face with an area".to_owned());
    }
    let n = n.normalize();
    let len = |i: usize| p[(i + 1) % p.len()].distance(p[i]);
    let e = match edge {
        EdgePick::Index(i) => wrap(i, p.len()),
        EdgePick::Longest => (0..p.len()).max_by(|&a, &b| len(a).total_cmp(&len(b))).unwrap_or(0),
        EdgePick::Shortest => (0..p.len()).min_by(|&a, &b| len(a).total_cmp(&len(b))).unwrap_or(0),
    };
    let d = p[(e + 1) % p.len()] - p[e];
    let x = (d - n * d.dot(n)).normalize_or_zero();
    if x == DVec3::ZERO {
        return Err("`alignScopeToGeometry` needs an edge with a length".to_owned());
    }
    let axes = if z_up { [x, n.cross(x), n] } else { [x, n, x.cross(n)] };
    Ok(with_faces(fit(world, axes, g.closed, scope.origin), g.faces.clone()))
}

/// The geometry and scope size of `primitiveCube(w, h, d)`, `primitiveQuad(w, l)`,
/// `primitiveDisk(n, r)`, `primitiveCylinder(n, r, h)`, `primitiveCone(n, r, h)`,
/// `primitiveSphere(nx, ny, r)`; without sizes the primitive fills the current scope.
/// A negative size grows the primitive the other way along that axis: the returned size may be
/// negative, and the caller moves the scope's origin by it.
pub fn primitive(kind: Primitive, args: &[f64], size: DVec3) -> Result<(DVec3, Geometry), String> {
    if args.iter().any(|a| !a.is_finite()) {
        return Err(format!("primitive sizes must be finite, got {args:?}"));
    }
    let unit_square =
        || vec![DVec3::new(0., 0., 1.), DVec3::new(1., 0., 1.), DVec3::new(1., 0., 0.), DVec3::new(0., 0., 0.)];
    let solid = |name: &str| super::primitives::get(name).cloned().unwrap_or_default();
    let (given, g) = match kind {
        Primitive::Cube => (args.get(..3).map(|a| DVec3::new(a[0], a[1], a[2])), solid("cube")),
        Primitive::Quad => {
            (args.get(..2).map(|a| DVec3::new(a[0], 0.0, a[1])), Geometry::new(vec![unit_square()], false))
        }
        Primitive::Disk => {
            let sides = args.first().map_or(16, |n| (n.round() as usize).clamp(3, 256));
            let ring = (0..sides)
                .map(|k| {
                    let a = -std::f64::consts::TAU * k as f64 / sides as f64;
                    DVec3::new(0.5 + 0.5 * a.cos(), 0.0, 0.5 + 0.5 * a.sin())
                })
                .collect();
            (args.get(1).map(|r| DVec3::new(2.0 * r, 0.0, 2.0 * r)), Geometry::new(vec![ring], false))
        }
        Primitive::Cylinder | Primitive::Cone => {
            let name = if kind == Primitive::Cylinder { "cylinder" } else { "cone" };
            (args.get(1..3).map(|a| DVec3::new(2.0 * a[0], a[1], 2.0 * a[0])), solid(name))
        }
        Primitive::Sphere => (args.get(2).map(|r| DVec3::splat(2.0 * r)), solid("sphere")),
    };
    // Without sizes a solid takes the scope's, and a zero size (a flat lot) the size that keeps
    // its proportions, as `i()` fits an asset; flat primitives keep their zero height.
    let solid_kind = !matches!(kind, Primitive::Quad | Primitive::Disk);
    let fallback = if solid_kind { insert_size(size, DVec3::ONE) } else { size };
    Ok((given.unwrap_or(fallback), g))
}

/// Whether selector `sel` picks component `index` of class `class` (`comp`, `setback`, the comp function).
pub fn selects(sel: Selector, index: usize, class: &FaceKind) -> bool {
    match sel {
        Selector::Index(i) => i == index,
        Selector::Aslant => class.aslant,
        Selector::Nutant => class.nutant,
        Selector::Inside => !class.border,
        Selector::Border => class.border,
        Selector::Start(s) => match s {
            StartSel::Front => class.world == FaceClass::Front,
            StartSel::Back => class.world == FaceClass::Back,
            StartSel::Left => class.world == FaceClass::Left,
            StartSel::Right => class.world == FaceClass::Right,
            StartSel::Top => class.world == FaceClass::Top,
            StartSel::Bottom => class.world == FaceClass::Bottom,
            StartSel::Side => !matches!(class.world, FaceClass::Top | FaceClass::Bottom),
            StartSel::NonStreet => matches!(class.world, FaceClass::Back | FaceClass::Left | FaceClass::Right),
        },
        Selector::Front => class.kind == FaceClass::Front,
        Selector::Back => class.kind == FaceClass::Back,
        Selector::Left => class.kind == FaceClass::Left,
        Selector::Right => class.kind == FaceClass::Right,
        Selector::Top => class.kind == FaceClass::Top,
        Selector::Bottom => class.kind == FaceClass::Bottom,
        Selector::Side => class.side,
        Selector::Vertical => class.vertical,
        Selector::Horizontal => class.horizontal,
        Selector::All => true,
        Selector::Roof(r) => class.roof == Some(r),
        Selector::Remainder => false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Orders a triangle so its normal points up.
    fn upwards(mut p: Poly) -> Poly {
        if newell(&p).y < 0.0 {
            p.reverse();
        }
        p
    }

    /// A 10 × 4 × 2 box scope holding one triangle.
    fn boxed_triangle() -> Shaped {
        let world = vec![vec![DVec3::new(1.0, 0.0, 0.0), DVec3::new(10.0, 4.0, 0.0), DVec3::new(0.0, 4.0, 2.0)]];
        let (mut scope, g) = fit(world, [DVec3::X, DVec3::Y, DVec3::Z], false, DVec3::ZERO);
        scope.size = DVec3::new(10.0, 4.0, 2.0);
        (scope, g)
    }

    #[test]
    fn set_pivot_keeps_the_box_and_the_geometry_and_points_every_axis_inwards() {
        let (scope, g) = boxed_triangle();
        for map in [[0, 1, 2], [2, 0, 1], [1, 2, 0]] {
            for corner in 0..8 {
                let (s, moved) = set_pivot(&scope, &g, map, corner);
                assert_eq!(s.handedness(), 1.0);
                for (a, b) in g.world(&scope)[0].iter().zip(&moved.world(&s)[0]) {
                    assert!(a.distance(*b) < 1e-12, "{map:?} {corner}");
                }
                // The far corner of the new scope is the old box's opposite corner.
                let far = s.world_point(DVec3::ONE);
                let expected = scope.world_point(DVec3::ONE) + scope.origin - s.origin;
                assert!(far.distance(expected) < 1e-12, "{map:?} {corner}: {far}");
                // Along its first axis at corner 0, the old one the map names.
                if corner == 0 {
                    assert_eq!(s.axes[0], scope.axes[map[0]]);
                }
                // y follows the map's second axis at every corner, up or down.
                assert_eq!(s.axes[1].abs(), scope.axes[map[1]].abs());
            }
        }
        // Corner 2 of xyz is the scope turned half round about y.
        let (s, _) = set_pivot(&scope, &g, [0, 1, 2], 2);
        assert_eq!((s.origin, s.axes), (DVec3::new(10.0, 0.0, 2.0), [-DVec3::X, DVec3::Y, -DVec3::Z]));
    }

    #[test]
    fn mirror_scope_flips_axes_and_keeps_the_geometry() {
        let (scope, g) = boxed_triangle();
        let (s, moved) = mirror_scope(&scope, &g, [true, false, false]);
        assert_eq!((s.origin, s.axes[0], s.handedness()), (DVec3::new(10.0, 0.0, 0.0), -DVec3::X, -1.0));
        assert_eq!(g.world(&scope), moved.world(&s));
        // What is placed into it in normalized coordinates turns round so it faces outwards.
        assert_eq!(facing_out(g.clone(), &s).polys[0][0], g.polys[0][2]);
        assert_eq!(facing_out(g.clone(), &scope), g);
    }

    #[test]
    fn rectify_moves_corners_onto_the_snapped_lines() {
        let world = vec![vec![
            DVec3::new(0.0, 0.0, 0.0),
            DVec3::new(0.0, 0.0, 10.0),
            DVec3::new(10.0, 0.0, 10.3),
            DVec3::new(10.0, 0.0, 0.0),
        ]];
        let (scope, g) = fit(world, [DVec3::X, DVec3::Y, DVec3::Z], false, DVec3::ZERO);
        let (s, r) = rectify(&scope, &g, 5.0).expect("an edge is 1.7° off");
        let corners = &r.world(&s)[0];
        assert_eq!(corners.len(), 4);
        // The edge from (0, 10) to (10, 10.3) snaps to z = 10.15.
        assert!(corners.iter().filter(|c| (c.z - 10.15).abs() < 1e-9).count() == 2, "{corners:?}");
        assert!(rectify(&scope, &g, 1.0).is_none());
    }

    #[test]
    fn setback_to_area_leaves_the_requested_remainder() {
        let (scope, g) = fit(
            vec![vec![
                DVec3::ZERO,
                DVec3::new(0.0, 0.0, 20.0),
                DVec3::new(20.0, 0.0, 20.0),
                DVec3::new(20.0, 0.0, 0.0),
            ]],
            [DVec3::X, DVec3::Y, DVec3::Z],
            false,
            DVec3::ZERO,
        );
        let all = [true; 4];
        let d = setback_to_area(&scope, &g, &all, 100.0, &[0.0; 4], &[f64::INFINITY; 4]);
        assert!(d.iter().all(|x| (x - 5.0).abs() < 1e-9), "{d:?}");
        // Capped at 2 everywhere, the most it can do.
        let d = setback_to_area(&scope, &g, &all, 100.0, &[0.0; 4], &[2.0; 4]);
        assert_eq!(d, vec![2.0; 4]);
        // One edge only: 20 × (20 - d) = 100.
        let d = setback_to_area(&scope, &g, &[true, false, false, false], 100.0, &[0.0; 4], &[f64::INFINITY; 4]);
        assert!((d[0] - 15.0).abs() < 1e-9 && d[1..] == [0.0; 3], "{d:?}");
    }

    #[test]
    fn an_edge_where_two_sloped_faces_meet_concavely_is_a_valley() {
        // Planes y = z and y = x, both facing up, meet along x = y = z; each face lies above the
        // other's plane, as at the inner corner of an L-shaped hip roof.
        let a = upwards(vec![DVec3::ZERO, DVec3::ONE, DVec3::new(-1.0, 1.0, 1.0)]);
        let b = upwards(vec![DVec3::ZERO, DVec3::ONE, DVec3::new(1.0, 1.0, -1.0)]);
        let world = Scope::world_aligned(DVec3::ZERO, DVec3::ONE);
        let (scope, g) = fit(vec![a, b], world.axes, false, DVec3::ZERO);
        let edges = comp_edges(&scope, &g);
        assert_eq!(edges.len(), 5);
        let valleys: Vec<_> = edges.iter().filter(|(k, _)| k.roof == Some(RoofEdge::Valley)).collect();
        assert_eq!(valleys.len(), 1);
        let (_, (s, _)) = valleys[0];
        assert!((s.size.x - 3f64.sqrt()).abs() < 1e-9, "{:?}", s.size);
        assert!(!valleys[0].0.border);
    }

    /// A flat lot on the ground from corners (x, y) counter-clockwise seen from above (world z = −y).
    fn lot(corners: &[(f64, f64)]) -> Shaped {
        let poly: Poly = corners.iter().map(|&(x, y)| DVec3::new(x, 0.0, -y)).collect();
        assert!(newell(&poly).y > 0.0);
        fit(vec![poly], [DVec3::X, DVec3::Y, DVec3::Z], false, DVec3::ZERO)
    }

    fn area_2d(corners: &[(f64, f64)]) -> f64 {
        let k = corners.len();
        (0..k).map(|i| corners[i].0 * corners[(i + 1) % k].1 - corners[(i + 1) % k].0 * corners[i].1).sum::<f64>() / 2.0
    }

    fn volume(faces: &[Poly]) -> f64 {
        faces.iter().map(|f| f[0].dot(newell(f)) / 2.0).sum::<f64>() / 3.0
    }

    /// A roof over `corners`: its faces in the world. Checks that the mass is closed, every face
    /// planar and on or above the lot, the faces that look up cover the lot's area once, and each
    /// sloped face rises at `angle` from its eave (its first edge).
    fn checked_roof(corners: &[(f64, f64)], kind: RoofKind, angle: f64) -> Vec<Poly> {
        let (s, g) = lot(corners);
        let (rs, rg) =
            roof(&s, &g, kind, Slope::Angle(angle), 0.0, false).unwrap_or_else(|e| panic!("{e}: {corners:?}"));
        let faces = rg.world(&rs);
        let tan = angle.to_radians().tan();
        let size = corners.iter().fold(1.0f64, |m, c| m.max(c.0.abs()).max(c.1.abs()));
        let tol = 1e-7 * size;
        let (mut up, mut sum) = (0.0, DVec3::ZERO);
        for f in &faces {
            let normal = newell(f);
            sum += normal;
            let n = normal.normalize();
            for v in f {
                assert!((*v - f[0]).dot(n).abs() < tol, "{kind:?} face not planar: {f:?} on {corners:?}");
                assert!(v.y > -tol, "{kind:?} below the lot: {f:?}");
            }
            if n.y > 1e-6 {
                up += normal.y / 2.0;
                let (a, b) = (f[0], f[1]);
                assert!(a.y.abs() < tol && b.y.abs() < tol, "{kind:?} face does not start at its eave: {f:?}");
                for v in f {
                    let flat = DVec3::new(v.x, 0.0, v.z);
                    assert!(
                        (v.y - tan * distance_to_line(flat, a, b)).abs() < tol,
                        "{kind:?} slope: {f:?} on {corners:?}"
                    );
                }
            }
        }
        assert!(sum.length() < tol * size, "{kind:?} not closed ({sum}): {corners:?}");
        assert!(
            (up - area_2d(corners)).abs() < tol * size,
            "{kind:?} covers {up}, not {}: {corners:?}",
            area_2d(corners)
        );
        faces
    }

    fn vertical_faces(faces: &[Poly]) -> usize {
        faces.iter().filter(|f| newell(f).normalize().y.abs() < 1e-9).count()
    }

    const L: [(f64, f64); 6] = [(0.0, 0.0), (20.0, 0.0), (20.0, 8.0), (8.0, 8.0), (8.0, 20.0), (0.0, 20.0)];
    const T: [(f64, f64); 8] =
        [(11.0, 0.0), (19.0, 0.0), (19.0, 12.0), (30.0, 12.0), (30.0, 20.0), (0.0, 20.0), (0.0, 12.0), (11.0, 12.0)];
    const U: [(f64, f64); 8] =
        [(0.0, 0.0), (30.0, 0.0), (30.0, 20.0), (22.0, 20.0), (22.0, 8.0), (8.0, 8.0), (8.0, 20.0), (0.0, 20.0)];
    const PLUS: [(f64, f64); 12] = [
        (-4.0, -16.0),
        (4.0, -16.0),
        (4.0, -4.0),
        (16.0, -4.0),
        (16.0, 4.0),
        (4.0, 4.0),
        (4.0, 16.0),
        (-4.0, 16.0),
        (-4.0, 4.0),
        (-16.0, 4.0),
        (-16.0, -4.0),
        (-4.0, -4.0),
    ];

    #[test]
    fn hip_and_gable_roofs_on_l_t_u_and_plus_lots() {
        // Each arm is 8 m wide: the ridges are 4 m up at 45°, and a gable closes each arm's end.
        for (corners, ends) in [(&L[..], 2), (&T[..], 3), (&U[..], 2), (&PLUS[..], 4)] {
            let hip = checked_roof(corners, RoofKind::Hip, 45.0);
            let top = hip.iter().flatten().map(|v| v.y).fold(0.0, f64::max);
            assert!((top - 4.0).abs() < 1e-9, "{corners:?}");
            // One face per edge and the base.
            assert_eq!(hip.len(), corners.len() + 1);
            assert_eq!(vertical_faces(&hip), 0);
            let gable = checked_roof(corners, RoofKind::Gable, 45.0);
            assert_eq!(vertical_faces(&gable), ends, "{corners:?}");
            // A gable end is the hip end's triangle stood up: the mass gains half its volume back.
            let gained = volume(&gable) - volume(&hip);
            assert!((gained - ends as f64 * (8.0 * 4.0 / 2.0) * 4.0 / 3.0).abs() < 1e-6, "{gained}");
        }
    }

    #[test]
    fn hip_roofs_on_combs_and_random_polygons() {
        let mut comb = vec![(0.0, 0.0), (40.0, 0.0), (40.0, 20.0)];
        for x in [36.0, 24.0, 12.0, 0.0] {
            if x < 36.0 {
                comb.extend([(x + 4.0, 6.0), (x + 4.0, 20.0)]);
            }
            comb.extend([(x, 20.0)]);
            if x > 0.0 {
                comb.push((x, 6.0));
            }
        }
        checked_roof(&comb, RoofKind::Hip, 30.0);
        checked_roof(&comb, RoofKind::Gable, 30.0);
        let mut rng = Rng::new(3);
        for _ in 0..200 {
            let k = 5 + (rng.next_u64() % 20) as usize;
            let corners = random_star(&mut rng, k);
            checked_roof(&corners, RoofKind::Hip, 35.0);
            checked_roof(&corners, RoofKind::Gable, 35.0);
        }
    }

    #[test]
    fn gable_ends_on_a_trapezoid_keep_the_roof_planes_flat() {
        // The ridge of a trapezoid with parallel long sides runs on to both slanted ends.
        let corners = [(0.0, 0.0), (30.0, 0.0), (26.0, 12.0), (4.0, 12.0)];
        let faces = checked_roof(&corners, RoofKind::Gable, 45.0);
        assert_eq!(vertical_faces(&faces), 2);
        let ridge: Vec<DVec3> = faces.iter().flatten().copied().filter(|v| (v.y - 6.0).abs() < 1e-9).collect();
        assert!(ridge.iter().any(|v| (v.x - 28.0).abs() < 1e-9) && ridge.iter().any(|v| (v.x - 2.0).abs() < 1e-9));
    }

    fn random_star(rng: &mut Rng, k: usize) -> Vec<(f64, f64)> {
        let gaps: Vec<f64> = (0..k).map(|_| 0.3 + rng.next_f64()).collect();
        let total: f64 = gaps.iter().sum();
        let mut a = 0.0;
        gaps.iter()
            .map(|g| {
                a += g / total * std::f64::consts::TAU;
                let r = 4.0 + 8.0 * rng.next_f64();
                (r * a.cos(), r * a.sin())
            })
            .collect()
    }

    #[test]
    fn envelopes_on_random_polygons_are_closed_planar_and_under_their_maximum() {
        let mut rng = Rng::new(9);
        for _ in 0..200 {
            let k = 5 + (rng.next_u64() % 15) as usize;
            let corners = random_star(&mut rng, k);
            let (s, g) = lot(&corners);
            // All sides at 45° from the ground: the hip roof.
            let sides = vec![(0.0, 45.0); corners.len()];
            let (es, eg) = envelope(&s, &g, 1e3, &sides, false).unwrap();
            let (hs, hg) = roof(&s, &g, RoofKind::Hip, Slope::Angle(45.0), 0.0, false).unwrap();
            let (ev, hv) = (volume(&eg.world(&es)), volume(&hg.world(&hs)));
            assert!((ev - hv).abs() < 1e-6 * hv, "{ev} vs {hv}: {corners:?}");
            // Random base heights, angles (some walls) and maximum.
            let sides: Vec<(f64, f64)> = corners
                .iter()
                .map(|_| (4.0 * rng.next_f64(), if rng.next_f64() < 0.3 { 90.0 } else { 20.0 + 60.0 * rng.next_f64() }))
                .collect();
            let h = 2.0 + 10.0 * rng.next_f64();
            let (es, eg) = envelope(&s, &g, h, &sides, false).unwrap_or_else(|e| panic!("{e}: {corners:?} {sides:?}"));
            let faces = eg.world(&es);
            let sum: DVec3 = faces.iter().map(|f| newell(f)).sum();
            assert!(sum.length() < 1e-6, "not closed: {corners:?} {sides:?}");
            for f in &faces {
                let n = newell(f).normalize();
                assert!(f.iter().all(|v| (*v - f[0]).dot(n).abs() < 1e-6), "not planar: {f:?}");
                assert!(f.iter().all(|v| v.y > -1e-9 && v.y < h + 1e-9), "{f:?} not within 0..{h}");
            }
            assert!(volume(&faces) <= area_2d(&corners) * h + 1e-6);
        }
    }

    #[test]
    fn ridge_roofs_on_concave_lots_have_two_planes_and_walls() {
        // A U whose ridge (along x, halfway up) crosses both arms: each arm's top is its own
        // face on the far plane; the walls bend under the ridge.
        let (s, g) = lot(&U);
        let (rs, rg) = roof(&s, &g, RoofKind::Ridge, Slope::Angle(45.0), 0.0, false).unwrap();
        let faces = rg.world(&rs);
        let sum: DVec3 = faces.iter().map(|f| newell(f)).sum();
        assert!(sum.length() < 1e-9);
        let roofs: Vec<&Poly> = faces.iter().filter(|f| newell(f).y > 1e-9).collect();
        // The U is 20 deep: the ridge at 10, 10 m up; below it the bottom part, above two arms.
        assert_eq!(roofs.len(), 3);
        let up: f64 = roofs.iter().map(|f| newell(f).y / 2.0).sum();
        assert!((up - area_2d(&U)).abs() < 1e-9);
        assert!(faces.iter().flatten().all(|v| v.y <= 10.0 + 1e-9));
        assert!(faces.iter().flatten().any(|v| (v.y - 10.0).abs() < 1e-9));
        // Walls on the four edges across the ridge and the inner edge; the edges on the U's far
        // sides (0 m high) have none.
        let walls = faces.iter().filter(|f| newell(f).normalize().y.abs() < 1e-9).count();
        assert_eq!(walls, 5);
        assert_eq!(faces.len(), 1 + 3 + 5);
    }
}
