//! Boolean operations on polygon soups: CGA's `union`, `subtract` and `intersect`, and the
//! merging of `inline(unify)`.
//!
//! Operands are faces in one frame (world coordinates), counter-clockwise seen from outside.
//! Three cases, as Esri's reference table has them:
//!
//! - **Volumes** (anything not planar): a BSP-tree CSG in the style of csg.js. Each operand's
//!   faces build a tree of their planes; each operand's faces are clipped by the other's tree,
//!   with coplanar faces sent to the side their orientation says, so that touching and
//!   identical faces come out once. Open meshes are treated as if closed, which is right as long
//!   as their open boundary meets nothing (the reference's words for CityEngine too).
//! - **Coplanar planes**: polygon clipping in the plane. The result keeps both operands'
//!   outlines: A without B, the overlap (which belongs to both), and B without A.
//! - **A plane and a volume** (or two planes in different planes): the plane stands for the
//!   region behind it, a prism reaching far along its back, so `plane − volume` is the plane with
//!   the volume's outline cut out and the volume's part behind the plane turned inside out (a
//!   pit), and `plane ∩ volume` the plane's part inside the volume closed by the volume's part
//!   behind it. Each face says which operand it came from, so the plane's own parts can be
//!   picked out (CityEngine's `bool.A`/`bool.B` tags).
//!
//! Faces are made convex before cutting (splitting a concave polygon by a plane can give a
//! piece in two parts), and the fragments of each input face are merged back into as few
//! polygons as have no holes. T-junctions between faces are left as they are.
//!
//! The work is bounded: every split pays the derivation's budget one unit and one per vertex,
//! and operands above [`MAX_FACES`] faces are refused.

use super::ast::{BoolOp, Span};
use super::budget::{Budget, Exceeded};
use super::diag::Diag;
use super::geom::{self, key, newell, Poly};
use super::ops::convex_pieces;
use glam::DVec3;

/// Distance (metres) within which a point lies on a plane or an edge.
const EPS: f64 = 1e-6;

/// Distance (metres) from the line through its neighbours within which a corner of a merged
/// polygon is dropped: tight, so that dropping one moves no edge.
const COLLINEAR: f64 = 1e-9;

/// Convex faces an operand may have: the cutting is quadratic in the worst case.
pub const MAX_FACES: usize = 4096;

/// Pieces one operation may cut its faces into.
const MAX_PIECES: usize = 1 << 20;

/// Fragments of one face that are merged back into polygons; more are kept as they are.
const MAX_MERGED: usize = 256;

/// Which operand a face of the result comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Origin {
    A,
    /// A face where coplanar operands overlap (its polygon and material are A's).
    Both,
    B,
}

/// One operand: faces in world coordinates and whether they close a volume.
#[derive(Clone, Debug, Default)]
pub struct Operand {
    pub polys: Vec<Poly>,
    pub closed: bool,
}

/// A face of a result.
#[derive(Clone, Debug, PartialEq)]
pub struct Face {
    pub poly: Poly,
    pub origin: Origin,
    /// Index of the face it is (part of) in its operand's `polys` (A's for `Both`).
    pub source: usize,
}

/// The result of a Boolean operation: A's faces first, then the overlap, then B's, each in the
/// order of the faces they came from.
#[derive(Clone, Debug)]
pub struct Combined {
    pub faces: Vec<Face>,
    pub closed: bool,
}

/// A face of a union of many operands ([`unify`]).
#[derive(Clone, Debug, PartialEq)]
pub struct UnifiedFace {
    pub poly: Poly,
    /// The operand it came from (the first one, where coplanar operands overlap) ...
    pub part: usize,
    /// ... and the face of that operand.
    pub source: usize,
}

#[derive(Clone, Debug, PartialEq)]
pub enum CsgError {
    TooManyFaces { operand: &'static str, faces: usize },
    TooManyPieces,
    Budget(Exceeded),
}

impl CsgError {
    /// The located error for an operation at `span`.
    pub fn at(self, span: &Span) -> Diag {
        match self {
            CsgError::TooManyFaces { operand, faces } => Diag::new(
                format!(
                    "operand {operand} of the Boolean operation has {faces} (convex) faces, above the limit of {MAX_FACES}"
                ),
                span.clone(),
            )
            .note("simplify the operand's geometry, or combine fewer shapes"),
            CsgError::TooManyPieces => {
                Diag::new(format!("the Boolean operation cuts its operands into more than {MAX_PIECES} pieces"), span.clone())
            }
            CsgError::Budget(x) => x.at(span),
        }
    }
}

/// `a op b`.
pub fn boolean(op: BoolOp, a: &Operand, b: &Operand, budget: &Budget) -> Result<Combined, CsgError> {
    let usable =
        |o: &Operand| -> Vec<usize> { (0..o.polys.len()).filter(|&i| Plane::of(&o.polys[i]).is_some()).collect() };
    let (ua, ub) = (usable(a), usable(b));
    let whole = |o: &Operand, used: &[usize], origin: Origin| -> Vec<Face> {
        used.iter().map(|&i| Face { poly: o.polys[i].clone(), origin, source: i }).collect()
    };
    // Operands that cannot meet need no cutting: their faces come out as they are.
    let apart = ua.is_empty() || ub.is_empty() || !bounds(a, &ua).touches(&bounds(b, &ub));
    if apart {
        let vertices: usize = a.polys.iter().chain(&b.polys).map(Vec::len).sum();
        budget.spend(1 + vertices as u64).map_err(CsgError::Budget)?;
        let (mut faces, closed) = match op {
            BoolOp::Union => {
                let closed = (ua.is_empty() || a.closed) && (ub.is_empty() || b.closed);
                (whole(a, &ua, Origin::A), closed)
            }
            BoolOp::Subtract => (whole(a, &ua, Origin::A), a.closed),
            BoolOp::Intersect => (Vec::new(), false),
        };
        if op == BoolOp::Union {
            faces.extend(whole(b, &ub, Origin::B));
        }
        let closed = closed && !faces.is_empty();
        return Ok(Combined { faces, closed });
    }
    let mut cutter = Cutter { budget, made: 0, distances: Vec::new() };
    let pa = cutter.pieces(a, &ua, Origin::A, "A")?;
    let pb = cutter.pieces(b, &ub, Origin::B, "B")?;
    let (plane_a, plane_b) = (common_plane(&pa), common_plane(&pb));
    let coplanar = match (plane_a, plane_b) {
        (Some(p), Some(q)) => {
            p.normal.dot(q.normal).abs() > 1.0 - 1e-9
                && pb.iter().flat_map(|x| &x.verts).all(|v| p.distance(*v).abs() <= EPS)
        }
        _ => false,
    };
    let (pieces, closed) = if coplanar {
        (planar(op, pa, pb, &mut cutter)?, false)
    } else {
        let reach = {
            let (ba, bb) = (bounds(a, &ua), bounds(b, &ub));
            2.0 * (ba.hi.max(bb.hi) - ba.lo.min(bb.lo)).length() + 1.0
        };
        let pa = match plane_a {
            Some(p) => prism(pa, p.normal, reach, &mut cutter)?,
            None => pa,
        };
        let pb = match plane_b {
            Some(p) => prism(pb, p.normal, reach, &mut cutter)?,
            None => pb,
        };
        let mut kept = solid(op, pa, pb, &mut cutter)?;
        kept.retain(|p| p.owner != Owner::Wall);
        (kept, a.closed && b.closed)
    };
    let faces = cutter.finish(pieces)?;
    let closed = closed && !faces.is_empty();
    Ok(Combined { faces, closed })
}

/// The union of all `parts` (CGA's `inline(unify)` and the merging of an operand's shapes),
/// combined pairwise so that each face is cut about log2(parts) times.
pub fn unify(parts: &[Operand], budget: &Budget) -> Result<(Vec<UnifiedFace>, bool), CsgError> {
    let mut level: Vec<(Operand, Vec<(usize, usize)>)> =
        parts.iter().enumerate().map(|(k, p)| (p.clone(), (0..p.polys.len()).map(|i| (k, i)).collect())).collect();
    while level.len() > 1 {
        let mut next = Vec::with_capacity(level.len().div_ceil(2));
        let mut items = level.into_iter();
        while let Some((a, from_a)) = items.next() {
            let Some((b, from_b)) = items.next() else {
                next.push((a, from_a));
                break;
            };
            let c = boolean(BoolOp::Union, &a, &b, budget)?;
            let from = c
                .faces
                .iter()
                .map(|f| if f.origin == Origin::B { from_b[f.source] } else { from_a[f.source] })
                .collect();
            next.push((Operand { polys: c.faces.into_iter().map(|f| f.poly).collect(), closed: c.closed }, from));
        }
        level = next;
    }
    let Some((all, from)) = level.pop() else { return Ok((Vec::new(), false)) };
    let faces = all
        .polys
        .into_iter()
        .zip(from)
        .filter(|(p, _)| Plane::of(p).is_some())
        .map(|(poly, (part, source))| UnifiedFace { poly, part, source })
        .collect();
    Ok((faces, all.closed))
}

#[derive(Clone, Copy, Debug)]
struct Plane {
    normal: DVec3,
    offset: f64,
}

impl Plane {
    /// The plane of a polygon (through its vertex centroid), if it has an area.
    fn of(poly: &[DVec3]) -> Option<Plane> {
        if poly.len() < 3 {
            return None;
        }
        let n = newell(poly);
        let len = n.length();
        if len.is_nan() || len <= 1e-12 {
            return None;
        }
        let normal = n / len;
        let centroid = poly.iter().copied().sum::<DVec3>() / poly.len() as f64;
        Some(Plane { normal, offset: normal.dot(centroid) })
    }

    /// Signed distance of `v` (positive in front).
    fn distance(&self, v: DVec3) -> f64 {
        self.normal.dot(v) - self.offset
    }

    fn flipped(self) -> Plane {
        Plane { normal: -self.normal, offset: -self.offset }
    }
}

/// Who a piece belongs to: a face of an operand, or a wall of a plane's prism (never output).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
enum Owner {
    Face(Origin, usize),
    Wall,
}

/// A convex polygon being cut, with the plane of the face it came from.
#[derive(Clone, Debug)]
struct Piece {
    verts: Poly,
    plane: Plane,
    owner: Owner,
}

impl Piece {
    fn flip(&mut self) {
        self.verts.reverse();
        self.plane = self.plane.flipped();
    }
}

/// Where a piece lies from a plane.
enum Side {
    CoplanarFront(Piece),
    CoplanarBack(Piece),
    Front(Piece),
    Back(Piece),
    Spanning(Piece, Piece),
}

/// Cuts pieces, paying for each cut and counting the pieces made.
struct Cutter<'b> {
    budget: &'b Budget,
    made: usize,
    /// Distances of the vertices of the piece being split (reused).
    distances: Vec<f64>,
}

impl Cutter<'_> {
    fn pay(&self, units: usize) -> Result<(), CsgError> {
        self.budget.spend(units as u64).map_err(CsgError::Budget)
    }

    /// An operand's usable faces as convex pieces.
    fn pieces(
        &mut self,
        o: &Operand,
        used: &[usize],
        origin: Origin,
        name: &'static str,
    ) -> Result<Vec<Piece>, CsgError> {
        let mut out = Vec::with_capacity(used.len());
        for &i in used {
            let poly = &o.polys[i];
            let Some(plane) = Plane::of(poly) else { continue };
            let owner = Owner::Face(origin, i);
            match convex_pieces(poly) {
                None => out.push(Piece { verts: poly.clone(), plane, owner }),
                Some(parts) => {
                    // Ear clipping and merging are quadratic in the polygon's corners.
                    self.pay(poly.len() * poly.len())?;
                    out.extend(parts.into_iter().map(|verts| Piece { verts, plane, owner }));
                }
            }
            if out.len() > MAX_FACES {
                return Err(CsgError::TooManyFaces { operand: name, faces: out.len() });
            }
        }
        Ok(out)
    }

    /// Splits `piece` by `plane` (csg.js's `splitPolygon`).
    fn split(&mut self, piece: Piece, plane: &Plane) -> Result<Side, CsgError> {
        self.pay(1 + piece.verts.len())?;
        self.distances.clear();
        self.distances.extend(piece.verts.iter().map(|v| plane.distance(*v)));
        let front = self.distances.iter().any(|&d| d > EPS);
        let back = self.distances.iter().any(|&d| d < -EPS);
        match (front, back) {
            (false, false) if plane.normal.dot(piece.plane.normal) > 0.0 => return Ok(Side::CoplanarFront(piece)),
            (false, false) => return Ok(Side::CoplanarBack(piece)),
            (true, false) => return Ok(Side::Front(piece)),
            (false, true) => return Ok(Side::Back(piece)),
            (true, true) => {}
        }
        self.made += 1;
        if self.made > MAX_PIECES {
            return Err(CsgError::TooManyPieces);
        }
        let n = piece.verts.len();
        let (mut f, mut b) = (Vec::with_capacity(n + 1), Vec::with_capacity(n + 1));
        for i in 0..n {
            let j = (i + 1) % n;
            let (vi, vj) = (piece.verts[i], piece.verts[j]);
            let (di, dj) = (self.distances[i], self.distances[j]);
            if di >= -EPS {
                f.push(vi);
            }
            if di <= EPS {
                b.push(vi);
            }
            if (di > EPS && dj < -EPS) || (di < -EPS && dj > EPS) {
                let v = cut(vi, vj, plane);
                f.push(v);
                b.push(v);
            }
        }
        geom::dedup(&mut f);
        geom::dedup(&mut b);
        let part = |verts: Poly| Piece { verts, plane: piece.plane, owner: piece.owner };
        Ok(match (f.len() >= 3, b.len() >= 3) {
            (true, true) => Side::Spanning(part(f), part(b)),
            (true, false) => Side::Front(part(f)),
            (false, _) => Side::Back(part(b)),
        })
    }

    /// Faces from pieces: grouped by the face they came from, each group merged back into as
    /// few polygons as it can be.
    fn finish(&mut self, mut pieces: Vec<Piece>) -> Result<Vec<Face>, CsgError> {
        pieces.sort_by_key(|p| p.owner);
        let mut faces = Vec::new();
        let mut rest = pieces.as_slice();
        while let Some(first) = rest.first() {
            let run = rest.iter().take_while(|p| p.owner == first.owner).count();
            let Owner::Face(origin, source) = first.owner else { break };
            let group: Vec<Poly> = rest[..run].iter().map(|p| p.verts.clone()).collect();
            for poly in self.merge(group, first.plane.normal)? {
                if Plane::of(&poly).is_some() {
                    faces.push(Face { poly, origin, source });
                }
            }
            rest = &rest[run..];
        }
        Ok(faces)
    }

    /// Fragments of one face (coplanar, not overlapping) merged into polygons along their
    /// shared edges; kept as they are where that would leave a hole or a pinched outline.
    fn merge(&mut self, fragments: Vec<Poly>, normal: DVec3) -> Result<Vec<Poly>, CsgError> {
        if fragments.len() < 2 || fragments.len() > MAX_MERGED {
            return Ok(fragments);
        }
        let area = |p: &Poly| newell(p).dot(normal) / 2.0;
        let total: f64 = fragments.iter().map(area).sum();
        let mut loops = geom::chain_loops(self.boundary_edges(&fragments)?);
        let mut merged_area = 0.0;
        for l in &mut loops {
            drop_collinear(l);
            let mut keys: Vec<[i64; 3]> = l.iter().map(|&v| key(v)).collect();
            keys.sort_unstable();
            let pinched = keys.windows(2).any(|w| w[0] == w[1]);
            let a = area(l);
            if l.len() < 3 || pinched || a <= 0.0 {
                return Ok(fragments);
            }
            merged_area += a;
        }
        if (merged_area - total).abs() > 1e-6 * total.abs().max(1.0) {
            return Ok(fragments);
        }
        Ok(loops)
    }

    /// The outline of coplanar, non-overlapping polygons: their edges, each split at the
    /// corners of the others that lie on it, less the pairs that run both ways (shared edges).
    fn boundary_edges(&mut self, polys: &[Poly]) -> Result<Vec<(DVec3, DVec3)>, CsgError> {
        let mut corners: Vec<DVec3> = polys.iter().flatten().copied().collect();
        corners.sort_by(|p, q| p.x.total_cmp(&q.x));
        let mut edges: Vec<SubEdge> = Vec::new();
        let mut on: Vec<(f64, DVec3)> = Vec::new();
        for p in polys {
            for i in 0..p.len() {
                let (a, b) = (p[i], p[(i + 1) % p.len()]);
                let (ka, kb) = (key(a), key(b));
                if ka == kb {
                    continue;
                }
                let e = b - a;
                let from = corners.partition_point(|c| c.x < a.x.min(b.x) - EPS);
                let near = corners[from..].iter().take_while(|c| c.x <= a.x.max(b.x) + EPS);
                on.clear();
                let mut tested = 0;
                for &c in near {
                    tested += 1;
                    let t = (c - a).dot(e) / e.length_squared();
                    let k = key(c);
                    if t > 0.0 && t < 1.0 && (a + e * t).distance(c) <= EPS && k != ka && k != kb {
                        on.push((t, c));
                    }
                }
                self.pay(1 + tested)?;
                on.sort_by(|x, y| x.0.total_cmp(&y.0));
                on.dedup_by(|x, y| key(x.1) == key(y.1));
                let mut start = a;
                for end in on.iter().map(|&(_, c)| c).chain(std::iter::once(b)) {
                    let (ks, ke) = (key(start), key(end));
                    if ks < ke {
                        edges.push(SubEdge { keys: (ks, ke), sign: 1, ends: (start, end) });
                    } else if ke < ks {
                        edges.push(SubEdge { keys: (ke, ks), sign: -1, ends: (end, start) });
                    }
                    start = end;
                }
            }
        }
        edges.sort_by_key(|e| e.keys);
        let mut out = Vec::new();
        let mut rest = edges.as_slice();
        while let Some(first) = rest.first() {
            let run = rest.iter().take_while(|e| e.keys == first.keys).count();
            let net: i32 = rest[..run].iter().map(|e| e.sign).sum();
            let (p, q) = first.ends;
            let edge = if net > 0 { (p, q) } else { (q, p) };
            out.extend(std::iter::repeat_n(edge, net.unsigned_abs() as usize));
            rest = &rest[run..];
        }
        Ok(out)
    }
}

/// A piece of an edge between two corners, by its ends' keys in increasing order.
struct SubEdge {
    keys: ([i64; 3], [i64; 3]),
    /// +1 if the edge runs from the first key to the second, -1 if the other way.
    sign: i32,
    /// The ends in key order.
    ends: (DVec3, DVec3),
}

/// Where edge (a, b) crosses `plane`, computed from the lexically smaller end so that the two
/// faces sharing the edge get the same point.
fn cut(a: DVec3, b: DVec3, plane: &Plane) -> DVec3 {
    let (p, q) = if a.to_array() <= b.to_array() { (a, b) } else { (b, a) };
    let (dp, dq) = (plane.distance(p), plane.distance(q));
    p + (q - p) * (dp / (dp - dq))
}

/// Removes corners that lie on the line through their neighbours (left where fragments met).
fn drop_collinear(poly: &mut Poly) {
    let mut changed = true;
    while changed && poly.len() > 3 {
        changed = false;
        let mut i = 0;
        while i < poly.len() && poly.len() > 3 {
            let n = poly.len();
            let (a, b, c) = (poly[(i + n - 1) % n], poly[i], poly[(i + 1) % n]);
            let ac = c - a;
            let straight =
                ac.length() > EPS && (b - a).cross(ac).length() / ac.length() <= COLLINEAR && (b - a).dot(c - b) > 0.0;
            if straight {
                poly.remove(i);
                changed = true;
            } else {
                i += 1;
            }
        }
    }
}

/// An axis-aligned box.
#[derive(Clone, Copy)]
struct Bounds {
    lo: DVec3,
    hi: DVec3,
}

impl Bounds {
    fn touches(&self, o: &Bounds) -> bool {
        (self.lo - EPS).cmple(o.hi).all() && (o.lo - EPS).cmple(self.hi).all()
    }
}

impl Bounds {
    fn of<'v>(points: impl IntoIterator<Item = &'v DVec3>) -> Bounds {
        let mut b = Bounds { lo: DVec3::splat(f64::INFINITY), hi: DVec3::splat(f64::NEG_INFINITY) };
        for v in points {
            b.lo = b.lo.min(*v);
            b.hi = b.hi.max(*v);
        }
        b
    }
}

/// The bounds of an operand's usable faces.
fn bounds(o: &Operand, used: &[usize]) -> Bounds {
    Bounds::of(used.iter().flat_map(|&i| &o.polys[i]))
}

/// The plane all pieces lie in (facing along their summed area), if they are planar.
fn common_plane(pieces: &[Piece]) -> Option<Plane> {
    let sum: DVec3 = pieces.iter().map(|p| newell(&p.verts)).sum();
    let normal = sum.try_normalize().filter(|_| sum.length() > 1e-12)?;
    let first = *pieces.first()?.verts.first()?;
    let plane = Plane { normal, offset: normal.dot(first) };
    pieces.iter().flat_map(|p| &p.verts).all(|v| plane.distance(*v).abs() <= EPS).then_some(plane)
}

/// A planar operand closed into the prism behind it: its faces (turned to face along `normal`),
/// walls down its outline and a far cap, `reach` metres back. Walls and cap are never output.
fn prism(mut faces: Vec<Piece>, normal: DVec3, reach: f64, cutter: &mut Cutter) -> Result<Vec<Piece>, CsgError> {
    for f in &mut faces {
        if f.plane.normal.dot(normal) < 0.0 {
            f.flip();
        }
    }
    let outline: Vec<Poly> = faces.iter().map(|f| f.verts.clone()).collect();
    let back = normal * reach;
    let mut walls = Vec::new();
    for (a, b) in cutter.boundary_edges(&outline)? {
        let verts = vec![a, a - back, b - back, b];
        if let Some(plane) = Plane::of(&verts) {
            walls.push(Piece { verts, plane, owner: Owner::Wall });
        }
    }
    for f in &faces {
        let verts: Poly = f.verts.iter().rev().map(|&v| v - back).collect();
        if let Some(plane) = Plane::of(&verts) {
            walls.push(Piece { verts, plane, owner: Owner::Wall });
        }
    }
    faces.extend(walls);
    Ok(faces)
}

/// A node of a BSP tree: its plane, the pieces lying in it, and its children by index.
#[derive(Default)]
struct Node {
    plane: Option<Plane>,
    pieces: Vec<Piece>,
    front: Option<usize>,
    back: Option<usize>,
}

/// A BSP tree of a solid's faces, its nodes in one list (all walks use explicit stacks).
/// Behind every leaf plane lies the solid.
struct Bsp {
    nodes: Vec<Node>,
}

impl Bsp {
    fn new(pieces: Vec<Piece>, cutter: &mut Cutter) -> Result<Bsp, CsgError> {
        let mut tree = Bsp { nodes: vec![Node::default()] };
        if pieces.is_empty() {
            return Ok(tree);
        }
        let mut stack = vec![(0, pieces)];
        while let Some((i, pieces)) = stack.pop() {
            let plane = *tree.nodes[i].plane.get_or_insert(pieces[0].plane);
            let (mut front, mut back) = (Vec::new(), Vec::new());
            for p in pieces {
                match cutter.split(p, &plane)? {
                    Side::CoplanarFront(p) | Side::CoplanarBack(p) => tree.nodes[i].pieces.push(p),
                    Side::Front(p) => front.push(p),
                    Side::Back(p) => back.push(p),
                    Side::Spanning(f, b) => {
                        front.push(f);
                        back.push(b);
                    }
                }
            }
            for (pieces, is_front) in [(front, true), (back, false)] {
                if pieces.is_empty() {
                    continue;
                }
                let child = tree.nodes.len();
                tree.nodes.push(Node::default());
                if is_front {
                    tree.nodes[i].front = Some(child);
                } else {
                    tree.nodes[i].back = Some(child);
                }
                stack.push((child, pieces));
            }
        }
        Ok(tree)
    }

    /// Turns the solid inside out.
    fn invert(&mut self) {
        for n in &mut self.nodes {
            n.pieces.iter_mut().for_each(Piece::flip);
            n.plane = n.plane.map(Plane::flipped);
            std::mem::swap(&mut n.front, &mut n.back);
        }
    }

    /// The parts of `pieces` outside this solid (a piece in a plane of the solid, facing the
    /// same way, counts as outside).
    fn clip(&self, pieces: Vec<Piece>, cutter: &mut Cutter) -> Result<Vec<Piece>, CsgError> {
        let mut kept = Vec::new();
        let mut stack = vec![(0, pieces)];
        while let Some((i, pieces)) = stack.pop() {
            let node = &self.nodes[i];
            let Some(plane) = node.plane else {
                kept.extend(pieces);
                continue;
            };
            let (mut front, mut back) = (Vec::new(), Vec::new());
            for p in pieces {
                match cutter.split(p, &plane)? {
                    Side::CoplanarFront(p) | Side::Front(p) => front.push(p),
                    Side::CoplanarBack(p) | Side::Back(p) => back.push(p),
                    Side::Spanning(f, b) => {
                        front.push(f);
                        back.push(b);
                    }
                }
            }
            match node.front {
                Some(c) if !front.is_empty() => stack.push((c, front)),
                Some(_) => {}
                None => kept.extend(front),
            }
            if let Some(c) = node.back.filter(|_| !back.is_empty()) {
                stack.push((c, back));
            }
        }
        Ok(kept)
    }

    /// Removes the parts of this tree's pieces that lie inside `other`.
    fn clip_to(&mut self, other: &Bsp, cutter: &mut Cutter) -> Result<(), CsgError> {
        for i in 0..self.nodes.len() {
            let pieces = std::mem::take(&mut self.nodes[i].pieces);
            if !pieces.is_empty() {
                self.nodes[i].pieces = other.clip(pieces, cutter)?;
            }
        }
        Ok(())
    }

    fn into_pieces(self) -> Vec<Piece> {
        self.nodes.into_iter().flat_map(|n| n.pieces).collect()
    }
}

/// The 3D operation (csg.js's): each operand's faces clipped by the other's tree. The results
/// are collected, not built into a tree again, so B's faces are not cut by A's planes twice.
fn solid(op: BoolOp, a: Vec<Piece>, b: Vec<Piece>, cutter: &mut Cutter) -> Result<Vec<Piece>, CsgError> {
    let mut ta = Bsp::new(a, cutter)?;
    let mut tb = Bsp::new(b, cutter)?;
    let flip_all = match op {
        BoolOp::Union => {
            ta.clip_to(&tb, cutter)?;
            tb.clip_to(&ta, cutter)?;
            // B's faces in A's planes facing the same way are A's already.
            tb.invert();
            tb.clip_to(&ta, cutter)?;
            tb.invert();
            false
        }
        BoolOp::Subtract => {
            ta.invert();
            ta.clip_to(&tb, cutter)?;
            tb.clip_to(&ta, cutter)?;
            tb.invert();
            tb.clip_to(&ta, cutter)?;
            tb.invert();
            true
        }
        BoolOp::Intersect => {
            ta.invert();
            tb.clip_to(&ta, cutter)?;
            tb.invert();
            ta.clip_to(&tb, cutter)?;
            tb.clip_to(&ta, cutter)?;
            true
        }
    };
    let mut pieces = ta.into_pieces();
    pieces.extend(tb.into_pieces());
    if flip_all {
        pieces.iter_mut().for_each(Piece::flip);
    }
    Ok(pieces)
}

/// The 2D operation on coplanar operands: A without B, the overlap (both's) and B without A.
fn planar(op: BoolOp, a: Vec<Piece>, b: Vec<Piece>, cutter: &mut Cutter) -> Result<Vec<Piece>, CsgError> {
    let (mut a_only, mut overlap) = outside_inside(a.clone(), &b, cutter)?;
    for p in &mut overlap {
        if let Owner::Face(_, source) = p.owner {
            p.owner = Owner::Face(Origin::Both, source);
        }
    }
    Ok(match op {
        BoolOp::Union => {
            a_only.extend(overlap);
            a_only.extend(outside_inside(b, &a, cutter)?.0);
            a_only
        }
        BoolOp::Subtract => a_only,
        BoolOp::Intersect => overlap,
    })
}

/// The parts of coplanar `pieces` outside and inside the region `region`'s (convex) pieces cover.
fn outside_inside(
    pieces: Vec<Piece>,
    region: &[Piece],
    cutter: &mut Cutter,
) -> Result<(Vec<Piece>, Vec<Piece>), CsgError> {
    let mut outside = pieces;
    let mut inside = Vec::new();
    for face in region {
        let n = face.verts.len();
        let walls: Vec<Plane> = (0..n)
            .filter_map(|i| {
                let (a, b) = (face.verts[i], face.verts[(i + 1) % n]);
                let normal = (b - a).cross(face.plane.normal).try_normalize()?;
                ((b - a).length() > EPS).then_some(Plane { normal, offset: normal.dot(a) })
            })
            .collect();
        let face_bounds = Bounds::of(&face.verts);
        let mut still_outside = Vec::with_capacity(outside.len());
        for piece in outside {
            if !Bounds::of(&piece.verts).touches(&face_bounds) {
                still_outside.push(piece);
                continue;
            }
            // Cut off what lies outside each edge in turn; what is left lies inside the face.
            let mut rest = Some(piece);
            for wall in &walls {
                let Some(r) = rest.take() else { break };
                match cutter.split(r, wall)? {
                    Side::Front(p) => still_outside.push(p),
                    Side::Back(p) => rest = Some(p),
                    Side::Spanning(f, b) => {
                        still_outside.push(f);
                        rest = Some(b);
                    }
                    // A piece with no area across the wall: nothing to keep.
                    Side::CoplanarFront(_) | Side::CoplanarBack(_) => {}
                }
            }
            inside.extend(rest);
        }
        outside = still_outside;
    }
    Ok((outside, inside))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grammar::Limits;

    fn budget() -> Budget {
        Budget::new(&Limits::default())
    }

    fn cube(lo: [f64; 3], hi: [f64; 3]) -> Operand {
        let (lo, hi) = (DVec3::from(lo), DVec3::from(hi));
        let unit = crate::grammar::primitives::get("cube").expect("the cube is built in");
        Operand {
            polys: unit.polys.iter().map(|p| p.iter().map(|&v| lo + v * (hi - lo)).collect()).collect(),
            closed: true,
        }
    }

    /// A rectangle in the plane y = `y`, facing up.
    fn quad(x: [f64; 2], z: [f64; 2], y: f64) -> Operand {
        let p = |x: f64, z: f64| DVec3::new(x, y, z);
        Operand { polys: vec![vec![p(x[0], z[1]), p(x[1], z[1]), p(x[1], z[0]), p(x[0], z[0])]], closed: false }
    }

    fn run(op: BoolOp, a: &Operand, b: &Operand) -> Combined {
        boolean(op, a, b, &budget()).unwrap_or_else(|e| panic!("{e:?}"))
    }

    fn polys<'f>(faces: impl IntoIterator<Item = &'f Face>) -> Vec<Poly> {
        faces.into_iter().map(|f| f.poly.clone()).collect()
    }

    fn area(polys: &[Poly]) -> f64 {
        polys.iter().map(|p| newell(p).length() / 2.0).sum()
    }

    /// Volume by the divergence theorem (exact for a closed, outward surface).
    fn volume(polys: &[Poly]) -> f64 {
        polys.iter().map(|p| p[0].dot(newell(p)) / 6.0).sum()
    }

    fn of(c: &Combined, origin: Origin) -> Vec<Poly> {
        polys(c.faces.iter().filter(|f| f.origin == origin))
    }

    fn assert_near(a: f64, b: f64, what: &str) {
        assert!((a - b).abs() < 1e-6 * b.abs().max(1.0), "{what}: {a}, expected {b}");
    }

    /// A closed, consistently oriented surface: its area vectors cancel.
    fn assert_closed(p: &[Poly]) {
        let sum: DVec3 = p.iter().map(|p| newell(p)).sum();
        assert!(sum.length() < 1e-9, "open surface: {sum}");
    }

    #[test]
    fn union_of_overlapping_cubes_is_their_joint_volume_with_one_face_per_input_face() {
        let c = run(BoolOp::Union, &cube([0.; 3], [2.; 3]), &cube([1.; 3], [3.; 3]));
        let p = polys(&c.faces);
        assert_near(volume(&p), 8.0 + 8.0 - 1.0, "volume");
        assert_near(area(&p), 24.0 + 24.0 - 6.0, "area");
        assert_closed(&p);
        assert!(c.closed);
        // Three faces of each cube are whole, three lose a corner square and stay one L each.
        assert_eq!(c.faces.len(), 12, "{:?}", c.faces);
        assert_eq!(of(&c, Origin::A).len(), 6);
        assert!(c.faces.iter().all(|f| f.poly.len() == 4 || f.poly.len() == 6), "{:?}", c.faces);
    }

    #[test]
    fn union_of_touching_cubes_drops_the_shared_wall() {
        let c = run(BoolOp::Union, &cube([0.; 3], [1.; 3]), &cube([1., 0., 0.], [2., 1., 1.]));
        let p = polys(&c.faces);
        assert_near(volume(&p), 2.0, "volume");
        assert_near(area(&p), 10.0, "area");
        assert_closed(&p);
        assert_eq!((of(&c, Origin::A).len(), of(&c, Origin::B).len()), (5, 5));
    }

    #[test]
    fn union_of_disjoint_cubes_keeps_both_as_they_are() {
        let (a, b) = (cube([0.; 3], [1.; 3]), cube([3.; 3], [4.; 3]));
        let c = run(BoolOp::Union, &a, &b);
        let mut both = a.polys.clone();
        both.extend(b.polys.clone());
        assert_eq!(polys(&c.faces), both);
        assert_eq!(c.faces[7], Face { poly: b.polys[1].clone(), origin: Origin::B, source: 1 });
        assert!(c.closed);
        assert!(run(BoolOp::Intersect, &a, &b).faces.is_empty());
        assert_eq!(polys(&run(BoolOp::Subtract, &a, &b).faces), a.polys);
    }

    #[test]
    fn identical_cubes_union_and_intersect_to_one_and_subtract_to_nothing() {
        let a = cube([0.; 3], [1.; 3]);
        for op in [BoolOp::Union, BoolOp::Intersect] {
            let c = run(op, &a, &a);
            let p = polys(&c.faces);
            assert_eq!(c.faces.len(), 6, "{op:?}: {:?}", c.faces);
            assert_near(volume(&p), 1.0, "volume");
            assert_near(area(&p), 6.0, "area");
        }
        assert!(run(BoolOp::Subtract, &a, &a).faces.is_empty());
    }

    #[test]
    fn subtract_cuts_a_notch_and_a_through_hole() {
        let c = run(BoolOp::Subtract, &cube([0.; 3], [2.; 3]), &cube([1.; 3], [3.; 3]));
        let p = polys(&c.faces);
        assert_near(volume(&p), 7.0, "notch volume");
        assert_near(area(&p), 24.0, "notch area");
        assert_closed(&p);
        // The notch's walls are B's faces inside A, facing into the notch.
        let walls = of(&c, Origin::B);
        assert_eq!(walls.len(), 3);
        assert_near(area(&walls), 3.0, "notch walls");
        assert!(walls.iter().all(|w| newell(w).dot(DVec3::ONE) > 0.0));

        let c = run(BoolOp::Subtract, &cube([0.; 3], [3.; 3]), &cube([1., -1., 1.], [2., 4., 2.]));
        let p = polys(&c.faces);
        assert_near(volume(&p), 27.0 - 3.0, "hole volume");
        assert_near(area(&p), 54.0 - 2.0 + 4.0 * 3.0, "hole area");
        assert_closed(&p);
        assert_near(area(&of(&c, Origin::B)), 12.0, "hole walls");
    }

    #[test]
    fn intersect_of_cubes_is_the_box_of_their_overlap() {
        let c = run(BoolOp::Intersect, &cube([0.; 3], [2.; 3]), &cube([1., 0.5, 1.], [3., 3., 3.]));
        let p = polys(&c.faces);
        assert_near(volume(&p), 1.0 * 1.5 * 1.0, "volume");
        assert_near(area(&p), 2.0 * (1.5 + 1.5 + 1.0), "area");
        assert_closed(&p);
        assert_eq!(c.faces.len(), 6);
        for v in p.iter().flatten() {
            assert!(v.x >= 1.0 - 1e-9 && v.x <= 2.0 + 1e-9 && v.y >= 0.5 - 1e-9 && v.y <= 2.0 + 1e-9, "{v}");
        }
    }

    #[test]
    fn a_rotated_cube_subtracted_keeps_the_volume_of_the_difference() {
        // A unit cube turned 30° about y and 20° about x, its centre 0.3 below a box's top.
        let turn = glam::DMat3::from_rotation_x(0.35) * glam::DMat3::from_rotation_y(0.52);
        let centre = DVec3::new(2.0, 3.7, 2.0);
        let unit = cube([-0.5; 3], [0.5; 3]);
        let b = Operand {
            polys: unit.polys.iter().map(|p| p.iter().map(|&v| centre + turn * v).collect()).collect(),
            closed: true,
        };
        let c = run(BoolOp::Subtract, &cube([0.; 3], [4.; 3]), &b);
        let p = polys(&c.faces);
        assert_closed(&p);
        // What is cut away is the turned cube's part below the top: 1 minus its part above.
        let above = run(BoolOp::Intersect, &b, &cube([0., 4., 0.], [4., 6., 4.]));
        let pa = polys(&above.faces);
        assert_closed(&pa);
        assert!(volume(&pa) > 0.01 && volume(&pa) < 0.5, "{}", volume(&pa));
        assert_near(volume(&p), 64.0 - (1.0 - volume(&pa)), "volume");
        let u = run(BoolOp::Union, &cube([0.; 3], [4.; 3]), &b);
        assert_near(volume(&polys(&u.faces)), 64.0 + volume(&pa), "union volume");
    }

    /// A built-in primitive turned by `turn` radians about x, y and z, scaled by `size` and centred at `centre`.
    fn primitive(name: &str, size: f64, turn: [f64; 3], centre: [f64; 3]) -> Operand {
        let m = glam::DMat3::from_rotation_x(turn[0])
            * glam::DMat3::from_rotation_y(turn[1])
            * glam::DMat3::from_rotation_z(turn[2]);
        let g = crate::grammar::primitives::get(name).expect("built in");
        let at = |v: DVec3| DVec3::from(centre) + m * ((v - 0.5) * size);
        Operand { polys: g.polys.iter().map(|p| p.iter().map(|&v| at(v)).collect()).collect(), closed: true }
    }

    #[test]
    fn volumes_of_union_intersection_and_difference_agree_on_round_solids() {
        // vol(A ∪ B) + vol(A ∩ B) = vol(A) + vol(B) and vol(A − B) = vol(A) − vol(A ∩ B), for
        // spheres, cylinders and cones turned every which way, each result closed.
        let cases = [
            (
                primitive("sphere", 2.0, [0.0; 3], [0.0; 3]),
                primitive("cylinder", 1.2, [0.3, 0.0, 0.9], [0.5, 0.2, 0.1]),
            ),
            (
                primitive("cube", 2.0, [0.1, 0.2, 0.3], [0.0; 3]),
                primitive("sphere", 1.7, [0.0, 0.4, 0.0], [0.9, 0.8, 0.7]),
            ),
            (primitive("cone", 2.0, [0.0; 3], [0.0; 3]), primitive("cube", 1.0, [0.7, 0.7, 0.0], [0.2, 0.5, 0.0])),
            (
                primitive("cylinder", 2.0, [0.0; 3], [0.0; 3]),
                primitive("cylinder", 2.0, [std::f64::consts::FRAC_PI_2, 0.0, 0.0], [0.0; 3]),
            ),
        ];
        for (k, (a, b)) in cases.iter().enumerate() {
            let (va, vb) = (volume(&a.polys), volume(&b.polys));
            let u = polys(&run(BoolOp::Union, a, b).faces);
            let i = polys(&run(BoolOp::Intersect, a, b).faces);
            let d = polys(&run(BoolOp::Subtract, a, b).faces);
            for p in [&u, &i, &d] {
                assert_closed(p);
            }
            let (vu, vi, vd) = (volume(&u), volume(&i), volume(&d));
            assert!(vi > 0.01, "case {k}: the operands overlap");
            assert_near(vu + vi, va + vb, &format!("case {k}: union and intersection"));
            assert_near(vd, va - vi, &format!("case {k}: difference"));
        }
    }

    /// A primitive turned and sized at random, or (half the time) axis-aligned on a half-metre
    /// grid, where faces of two meet in common planes.
    fn random_solid(rng: &mut rand_chacha::ChaCha8Rng) -> Operand {
        use rand::Rng;
        let name = ["cube", "sphere", "cylinder", "cone"][rng.gen_range(0..4)];
        let mut r = |lo: f64, hi: f64| rng.gen_range(lo..hi);
        let (turn, size, centre) =
            ([r(-3., 3.), r(-3., 3.), r(-3., 3.)], r(0.5, 2.0), [r(-0.7, 0.7), r(-0.7, 0.7), r(-0.7, 0.7)]);
        if r(0.0, 1.0) < 0.5 {
            primitive(name, size.round().max(1.0), [0.0; 3], centre.map(|c| (c * 2.0).round() / 2.0))
        } else {
            primitive(name, size, turn, centre)
        }
    }

    #[test]
    fn random_solids_and_planes_keep_their_volume_and_area_identities() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for k in 0..300 {
            let (a, b) = (random_solid(&mut rng), random_solid(&mut rng));
            let (va, vb) = (volume(&a.polys), volume(&b.polys));
            let [u, i, d] =
                [BoolOp::Union, BoolOp::Intersect, BoolOp::Subtract].map(|op| polys(&run(op, &a, &b).faces));
            for p in [&u, &i, &d] {
                // A cut within EPS of a corner leaves a gap of micrometres (a T-junction).
                let sum: DVec3 = p.iter().map(|p| newell(p)).sum();
                assert!(sum.length() < 1e-6, "case {k}: open by {sum}");
            }
            assert_near(volume(&u) + volume(&i), va + vb, &format!("case {k}: union and intersection"));
            assert_near(volume(&d), va - volume(&i), &format!("case {k}: difference"));
            // A plane through A: its parts inside and outside A add up to it.
            let y = rng.gen_range(-0.9..0.9);
            let plane = quad([-2., 2.], [-2., 2.], y);
            let inside = area(&of(&run(BoolOp::Intersect, &plane, &a), Origin::A));
            let outside = area(&of(&run(BoolOp::Subtract, &plane, &a), Origin::A));
            assert_near(inside + outside, 16.0, &format!("case {k}: plane at {y}"));
            // Two n-gons in one plane, the second sometimes a star (concave).
            let mut gon = |star: bool| {
                let (n, c, r0) = (
                    rng.gen_range(3..12),
                    [rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0)],
                    rng.gen_range(0.3..1.5),
                );
                let turn = rng.gen_range(0.0..1.0);
                let ring: Poly = (0..2 * n)
                    .filter(|j| star || j % 2 == 0)
                    .map(|j| {
                        let t = std::f64::consts::PI * (j as f64 + turn) / n as f64;
                        let r = if j % 2 == 1 { r0 * 0.4 } else { r0 };
                        DVec3::new(c[0] + r * t.cos(), 0.0, c[1] - r * t.sin())
                    })
                    .collect();
                Operand { polys: vec![ring], closed: false }
            };
            let (a, b) = (gon(false), gon(k % 2 == 0));
            let [u, i, d] =
                [BoolOp::Union, BoolOp::Intersect, BoolOp::Subtract].map(|op| polys(&run(op, &a, &b).faces));
            let (aa, ab, ai) = (area(&a.polys), area(&b.polys), area(&i));
            assert_near(area(&u), aa + ab - ai, &format!("case {k}: planar union"));
            assert_near(area(&d), aa - ai, &format!("case {k}: planar difference"));
            assert!(u.iter().all(|p| newell(p).y > 0.0), "case {k}: a face turned over");
        }
    }

    #[test]
    fn a_plane_minus_a_volume_is_the_plane_with_a_hole_over_a_pit() {
        let (plane, solid) = (quad([-1., 3.], [-1., 3.], 1.0), cube([0.; 3], [2.; 3]));
        let c = run(BoolOp::Subtract, &plane, &solid);
        let a = of(&c, Origin::A);
        assert_near(area(&a), 16.0 - 4.0, "plane outside the cube");
        assert!(a.iter().all(|p| newell(p).y > 0.0 && p.iter().all(|v| (v.y - 1.0).abs() < 1e-12)));
        // The cube's part below the plane, turned inside out: floor and four walls 1 high.
        let pit = of(&c, Origin::B);
        assert_near(area(&pit), 4.0 + 4.0 * 2.0, "pit");
        assert!(pit.iter().flatten().all(|v| v.y <= 1.0 + 1e-9));
        assert!(newell(pit.iter().find(|p| p.iter().all(|v| v.y == 0.0)).expect("a floor")).y > 0.0);
        assert!(!c.closed);

        let c = run(BoolOp::Intersect, &plane, &solid);
        let p = polys(&c.faces);
        assert_near(area(&of(&c, Origin::A)), 4.0, "plane inside the cube");
        assert_closed(&p);
        assert_near(volume(&p), 4.0, "the cube's part below the plane");

        // A plane that reaches over only part of the cube cuts only below itself.
        let partial = quad([1., 3.], [-1., 3.], 1.0);
        let c = run(BoolOp::Subtract, &partial, &solid);
        assert_near(area(&of(&c, Origin::A)), 8.0 - 2.0, "partial plane outside the cube");
        assert!(of(&c, Origin::B).iter().flatten().all(|v| v.x >= 1.0 - 1e-9 && v.y <= 1.0 + 1e-9));
    }

    #[test]
    fn a_volume_minus_a_plane_through_it_keeps_what_lies_above() {
        let c = run(BoolOp::Subtract, &cube([0.; 3], [2.; 3]), &quad([-1., 3.], [-1., 3.], 0.5));
        let p = polys(&c.faces);
        assert_closed(&p);
        assert_near(volume(&p), 4.0 * 1.5, "volume above the plane");
        // The cap is the plane's part inside the cube, facing down.
        let cap = of(&c, Origin::B);
        assert_near(area(&cap), 4.0, "cap");
        assert!(cap.iter().all(|p| newell(p).y < 0.0));
    }

    #[test]
    fn coplanar_quads_combine_in_their_plane() {
        let (a, b) = (quad([0., 2.], [0., 2.], 0.0), quad([1., 3.], [1., 3.], 0.0));
        let c = run(BoolOp::Union, &a, &b);
        // A without B (an L), the overlap, B without A (an L): one face each.
        assert_eq!(c.faces.iter().map(|f| f.origin).collect::<Vec<_>>(), [Origin::A, Origin::Both, Origin::B]);
        assert_near(area(&polys(&c.faces)), 4.0 + 4.0 - 1.0, "union");
        assert_eq!(c.faces[0].poly.len(), 6);
        assert!(c.faces.iter().all(|f| newell(&f.poly).y > 0.0));
        assert_near(area(&polys(&run(BoolOp::Subtract, &a, &b).faces)), 3.0, "difference");
        let i = run(BoolOp::Intersect, &a, &b);
        assert_eq!(i.faces.len(), 1);
        assert_near(area(&polys(&i.faces)), 1.0, "overlap");
        // Touching squares only touch: nothing is cut.
        let touching = run(BoolOp::Union, &a, &quad([2., 4.], [0., 2.], 0.0));
        assert_near(area(&polys(&touching.faces)), 8.0, "touching");
        assert!(run(BoolOp::Intersect, &a, &quad([2., 4.], [0., 2.], 0.0)).faces.is_empty());
        // A square inside another leaves a ring, kept in pieces (faces have no holes).
        let ring = run(BoolOp::Subtract, &quad([0., 3.], [0., 3.], 0.0), &quad([1., 2.], [1., 2.], 0.0));
        assert_near(area(&polys(&ring.faces)), 8.0, "ring");
        assert!(ring.faces.len() > 1);
    }

    #[test]
    fn a_concave_lot_union_a_disk_is_a_plus_b_minus_overlap() {
        // An L (concave), and a 16-gon over its inner corner.
        let l: Poly = [(0., 0.), (4., 0.), (4., 2.), (2., 2.), (2., 4.), (0., 4.)]
            .iter()
            .map(|&(x, z)| DVec3::new(x, 0.0, -z))
            .collect();
        let disk: Poly = (0..16)
            .map(|k| {
                let t = std::f64::consts::TAU * k as f64 / 16.0;
                DVec3::new(2.0 + t.cos(), 0.0, -(2.0 + t.sin()))
            })
            .collect();
        let (a, b) = (Operand { polys: vec![l], closed: false }, Operand { polys: vec![disk.clone()], closed: false });
        let disk_area = area(std::slice::from_ref(&disk));
        // The disk is centred on the L's inner corner: three quarters of it overlap.
        let overlap = 0.75 * disk_area;
        let u = run(BoolOp::Union, &a, &b);
        assert_near(area(&polys(&u.faces)), 12.0 + disk_area - overlap, "union");
        assert_near(area(&of(&u, Origin::Both)), overlap, "overlap");
        assert!(u.faces.iter().all(|f| newell(&f.poly).y > 0.0));
        assert_near(area(&polys(&run(BoolOp::Subtract, &b, &a).faces)), disk_area - overlap, "disk outside");
        assert_near(area(&polys(&run(BoolOp::Intersect, &a, &b).faces)), overlap, "intersection");
    }

    #[test]
    fn empty_and_degenerate_operands() {
        let a = cube([0.; 3], [1.; 3]);
        let nothing = Operand::default();
        // Faces without area (a line, a sliver) are no part of an operand.
        let degenerate = Operand {
            polys: vec![vec![DVec3::ZERO, DVec3::X], vec![DVec3::ZERO, DVec3::X, DVec3::X * 2.0]],
            closed: false,
        };
        for empty in [&nothing, &degenerate] {
            assert_eq!(polys(&run(BoolOp::Union, &a, empty).faces), a.polys);
            assert_eq!(polys(&run(BoolOp::Union, empty, &a).faces), a.polys);
            assert!(run(BoolOp::Union, empty, &a).faces.iter().all(|f| f.origin == Origin::B));
            assert_eq!(polys(&run(BoolOp::Subtract, &a, empty).faces), a.polys);
            assert!(run(BoolOp::Subtract, empty, &a).faces.is_empty());
            assert!(run(BoolOp::Intersect, &a, empty).faces.is_empty());
        }
        assert!(run(BoolOp::Union, &nothing, &nothing).faces.is_empty());
    }

    #[test]
    fn operands_above_the_face_limit_and_the_budget_are_refused() {
        let many = Operand {
            polys: (0..MAX_FACES + 1)
                .map(|k| {
                    let x = k as f64;
                    vec![DVec3::new(x, 0., 0.), DVec3::new(x + 1., 0., 0.), DVec3::new(x + 1., 1., 0.)]
                })
                .collect(),
            closed: false,
        };
        let a = cube([0.; 3], [2.; 3]);
        let e = boolean(BoolOp::Union, &a, &many, &budget()).expect_err("too many faces");
        assert_eq!(e, CsgError::TooManyFaces { operand: "B", faces: MAX_FACES + 1 });
        let small = Budget::new(&Limits { max_work: 50, ..Limits::default() });
        let e = boolean(BoolOp::Subtract, &a, &cube([1.; 3], [3.; 3]), &small).expect_err("over budget");
        assert_eq!(e, CsgError::Budget(Exceeded::Work { limit: 50 }));
    }

    #[test]
    fn unify_merges_many_parts_and_says_where_each_face_came_from() {
        // Three cubes in a diagonal chain, each overlapping the next by a unit cube.
        let parts: Vec<Operand> = (0..3).map(|k| cube([k as f64; 3], [k as f64 + 2.0; 3])).collect();
        let (faces, closed) = unify(&parts, &budget()).expect("within limits");
        let p: Vec<Poly> = faces.iter().map(|f| f.poly.clone()).collect();
        assert!(closed);
        assert_closed(&p);
        assert_near(volume(&p), 3.0 * 8.0 - 2.0, "volume");
        for f in &faces {
            let lo = f.part as f64;
            assert!(f
                .poly
                .iter()
                .all(|v| v.cmpge(DVec3::splat(lo - 1e-9)).all() && v.cmple(DVec3::splat(lo + 2.0 + 1e-9)).all()));
            assert_eq!(newell(&f.poly).normalize(), newell(&parts[f.part].polys[f.source]).normalize());
        }
        assert_eq!(unify(&[], &budget()), Ok((Vec::new(), false)));
    }
}
