//! `splitAndSetbackPerimeter`: the perimeter of a shape split into sections, each set back by
//! its own depth.
//!
//! The selected face edges form a chain (in face-edge order from the first edge, as `comp(fe)`
//! numbers them). A section is an interval of that chain; on each edge it covers, it claims the
//! rectangle of its depth inwards from that part of the edge, clipped to the polygon, and where
//! it runs on round a reflex corner also the mitre between the two rectangles. Deeper sections
//! claim first, so an overlap belongs to the deeper one (ties: the earlier). The rest of the
//! polygon is the remainder.
//!
//! All of it is done on convex pieces, clipped by the half-planes of the claims (a concave
//! polygon is first cut into convex pieces); each section's pieces, and the remainder's, are
//! then merged into polygons again wherever they form one polygon without a hole.

use super::geom::{chain_loops, clip_to_plane, key, newell, Geometry, Poly, Scope};
use super::ops::{convexify, remove_collinear};
use glam::DVec3;

/// A section of the chain: from `start` to `end` along it (metres, either may lie past the
/// chain's length: the chain is read round and round), set back by `depth`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Section {
    pub start: f64,
    pub end: f64,
    pub depth: f64,
}

/// Area below which a clipped piece is dropped (m²).
const SLIVER: f64 = 1e-9;

/// One face edge of the shape in world coordinates: its polygon and its place in it.
struct FaceEdge {
    poly: usize,
    index: usize,
    a: DVec3,
    b: DVec3,
}

/// The world polygons of each section (none for a depth of 0 or less) and of the remainder.
/// `chain` lists the face edges of the chain in order, by their number among all face edges.
pub fn split_and_setback(
    scope: &Scope,
    g: &Geometry,
    chain: &[usize],
    sections: &[Section],
) -> (Vec<Vec<Poly>>, Vec<Poly>) {
    let world = g.world(scope);
    let normals: Vec<DVec3> = world.iter().map(|p| newell(p).normalize_or_zero()).collect();
    let mut edges = Vec::new();
    for (poly, p) in world.iter().enumerate() {
        for index in 0..p.len() {
            edges.push(FaceEdge { poly, index, a: p[index], b: p[(index + 1) % p.len()] });
        }
    }
    let chain: Vec<&FaceEdge> = chain.iter().filter_map(|&e| edges.get(e)).collect();
    let starts: Vec<f64> = chain
        .iter()
        .scan(0.0, |at, e| {
            let s = *at;
            *at += e.a.distance(e.b);
            Some(s)
        })
        .collect();
    let total: f64 = chain.iter().map(|e| e.a.distance(e.b)).sum();
    // The convex claims of each section, per polygon.
    let claims: Vec<Vec<(usize, Poly)>> = sections
        .iter()
        .map(|s| {
            if s.depth <= 0.0 || total <= 0.0 || s.end <= s.start {
                return Vec::new();
            }
            let from = s.start.rem_euclid(total);
            let to = from + (s.end - s.start).min(total);
            let mut covered: Vec<(&FaceEdge, f64, f64)> = Vec::new();
            for (e, &at) in chain.iter().zip(&starts) {
                let len = e.a.distance(e.b);
                // The interval and its part past the chain's end, brought round to its start.
                for shift in [0.0, total] {
                    let (t0, t1) = ((from - shift - at).max(0.0), (to - shift - at).min(len));
                    if t1 > t0 + 1e-12 {
                        covered.push((e, t0, t1));
                    }
                }
            }
            section_claims(&covered, &world, &normals, s.depth)
        })
        .collect();
    // Deeper sections claim first; the sort is stable, so the earlier of equal depths does.
    let mut order: Vec<usize> = (0..sections.len()).collect();
    order.sort_by(|&a, &b| sections[b].depth.total_cmp(&sections[a].depth));
    let mut available: Vec<Vec<Poly>> = world.iter().map(convex_pieces).collect();
    let mut taken: Vec<Vec<Poly>> = vec![Vec::new(); sections.len()];
    for s in order {
        for (poly, claim) in &claims[s] {
            let n = normals[*poly];
            let pieces = std::mem::take(&mut available[*poly]);
            let (inside, outside) = split_by(pieces, claim, n);
            taken[s].extend(inside);
            available[*poly] = outside;
        }
    }
    let parts = taken
        .into_iter()
        .enumerate()
        .map(|(s, pieces)| {
            let n = claims[s].first().map_or(DVec3::ZERO, |(poly, _)| normals[*poly]);
            merge(pieces, n)
        })
        .collect();
    let rest = available.into_iter().enumerate().flat_map(|(poly, pieces)| merge(pieces, normals[poly])).collect();
    (parts, rest)
}

/// The convex claims of one section: a rectangle per covered part of an edge, and a mitre at
/// each reflex corner the section runs round.
fn section_claims(
    covered: &[(&FaceEdge, f64, f64)],
    world: &[Poly],
    normals: &[DVec3],
    depth: f64,
) -> Vec<(usize, Poly)> {
    let mut claims = Vec::new();
    for (k, &(e, t0, t1)) in covered.iter().enumerate() {
        let n = normals[e.poly];
        let u = (e.b - e.a).normalize_or_zero();
        let inward = n.cross(u);
        let (p0, p1) = (e.a + u * t0, e.a + u * t1);
        claims.push((e.poly, vec![p0, p1, p1 + inward * depth, p0 + inward * depth]));
        let len = e.a.distance(e.b);
        // Runs on into the polygon's next edge: the two rectangles leave a gap at a reflex corner.
        let Some(&(next, s0, _)) = covered.get(k + 1) else { continue };
        let p = &world[e.poly];
        let follows = next.poly == e.poly && next.index == (e.index + 1) % p.len();
        if !(follows && t1 >= len - 1e-9 && s0 <= 1e-9) {
            continue;
        }
        let v = (next.b - next.a).normalize_or_zero();
        if u.cross(v).dot(n) >= 0.0 {
            continue;
        }
        let inward_next = n.cross(v);
        // Where the two moved edge lines meet: e.b + inward·depth + u·s = e.b + inward_next·depth + v·r.
        let c = u.dot(v);
        let across = (inward_next - inward) * depth;
        let s = (across.dot(u) - c * across.dot(v)) / (1.0 - c * c).max(1e-12);
        let corner = e.b + inward * depth + u * s;
        let mut mitre = vec![e.b, e.b + inward_next * depth, corner, e.b + inward * depth];
        if newell(&mitre).dot(n) < 0.0 {
            mitre.reverse();
        }
        claims.push((e.poly, mitre));
    }
    claims
}

/// A polygon as convex pieces (itself if convex).
fn convex_pieces(p: &Poly) -> Vec<Poly> {
    let g = Geometry { polys: vec![p.clone()], ..Default::default() };
    convexify(&g).map_or_else(|| vec![p.clone()], |c| c.polys)
}

/// Convex pieces split into their parts inside and outside convex polygon `claim` (wound
/// counter-clockwise about `n`): the parts outside as disjoint convex pieces, one per edge of
/// the claim they first lie beyond.
fn split_by(pieces: Vec<Poly>, claim: &Poly, n: DVec3) -> (Vec<Poly>, Vec<Poly>) {
    let mut outside = Vec::new();
    let mut rest = pieces;
    for i in 0..claim.len() {
        let (a, b) = (claim[i], claim[(i + 1) % claim.len()]);
        let Some(inward) = n.cross(b - a).try_normalize() else { continue };
        outside.extend(clip_to_plane(rest.clone(), inward, inward.dot(a), false));
        rest = clip_to_plane(rest, -inward, -inward.dot(a), false);
    }
    let keep = |p: &Poly| newell(p).length() / 2.0 > SLIVER;
    (rest.into_iter().filter(keep).collect(), outside.into_iter().filter(keep).collect())
}

/// Convex pieces (wound counter-clockwise about `n`) merged into polygons: every edge is split
/// where another piece's corner lies on it, the edges two pieces share cancel, and what is left
/// is chained into loops. Pieces that would make a polygon with a hole stay as they are.
fn merge(pieces: Vec<Poly>, n: DVec3) -> Vec<Poly> {
    if pieces.len() < 2 {
        return pieces;
    }
    let corners: Vec<DVec3> = pieces.iter().flatten().copied().collect();
    let mut directed: Vec<(DVec3, DVec3)> = Vec::new();
    for p in &pieces {
        for i in 0..p.len() {
            let (a, b) = (p[i], p[(i + 1) % p.len()]);
            let d = b - a;
            let len2 = d.length_squared();
            if len2 < 1e-18 {
                continue;
            }
            // Corners strictly inside the edge, in order along it.
            let mut on: Vec<(f64, DVec3)> = corners
                .iter()
                .filter_map(|&c| {
                    let t = (c - a).dot(d) / len2;
                    let off = (a + d * t).distance(c);
                    (t > 1e-9 && t < 1.0 - 1e-9 && off < 1e-6).then_some((t, c))
                })
                .collect();
            on.sort_by(|x, y| x.0.total_cmp(&y.0));
            let mut from = a;
            for (_, c) in on {
                if key(c) != key(from) {
                    directed.push((from, c));
                    from = c;
                }
            }
            if key(from) != key(b) {
                directed.push((from, b));
            }
        }
    }
    // An edge and its reverse, from two pieces, are inside the merged polygon.
    let mut count: std::collections::HashMap<([i64; 3], [i64; 3]), i32> = Default::default();
    for &(a, b) in &directed {
        *count.entry((key(a), key(b))).or_default() += 1;
    }
    let boundary: Vec<(DVec3, DVec3)> =
        directed.into_iter().filter(|&(a, b)| count.get(&(key(b), key(a))).copied().unwrap_or(0) == 0).collect();
    let mut loops = chain_loops(boundary);
    for l in &mut loops {
        remove_collinear(l);
    }
    let area = |p: &Poly| newell(p).dot(n) / 2.0;
    let total: f64 = pieces.iter().map(area).sum();
    let merged: f64 = loops.iter().map(area).sum();
    if loops.iter().all(|l| area(l) > 0.0) && (merged - total).abs() <= 1e-6 * total.abs().max(1.0) {
        loops
    } else {
        pieces
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square(side: f64) -> (Scope, Geometry) {
        let p = vec![DVec3::ZERO, DVec3::new(0.0, 0.0, side), DVec3::new(side, 0.0, side), DVec3::new(side, 0.0, 0.0)];
        super::super::geom::fit(vec![p], [DVec3::X, DVec3::Y, DVec3::Z], false, DVec3::ZERO)
    }

    fn area(polys: &[Poly]) -> f64 {
        polys.iter().map(|p| newell(p).length() / 2.0).sum()
    }

    #[test]
    fn a_section_round_a_corner_is_one_l_shaped_polygon() {
        let (scope, g) = square(10.0);
        // From 6 m along the first edge (x = 0) to 4 m along the second (z = 10), 2 m deep:
        // x 0..2 by z 6..10 and x 0..4 by z 8..10.
        let (parts, rest) =
            split_and_setback(&scope, &g, &[0, 1, 2, 3], &[Section { start: 6.0, end: 14.0, depth: 2.0 }]);
        assert_eq!(parts[0].len(), 1);
        assert_eq!(parts[0][0].len(), 6, "{:?}", parts[0]);
        assert!((area(&parts[0]) - 12.0).abs() < 1e-9);
        assert_eq!(rest.len(), 1);
        assert!((area(&rest) - 88.0).abs() < 1e-9);
    }

    #[test]
    fn the_deeper_of_two_overlapping_sections_keeps_the_overlap() {
        let (scope, g) = square(10.0);
        // On the first edge (x = 0) z 6..8, 6 deep: x 0..6 by z 6..8. On the second (z = 10)
        // x 2..4, 4 deep: x 2..4 by z 6..10. They overlap in x 2..4 by z 6..8, the deeper's.
        let sections = [Section { start: 6.0, end: 8.0, depth: 6.0 }, Section { start: 12.0, end: 14.0, depth: 4.0 }];
        let (parts, rest) = split_and_setback(&scope, &g, &[0, 1, 2, 3], &sections);
        assert!((area(&parts[0]) - 12.0).abs() < 1e-9);
        assert!((area(&parts[1]) - 4.0).abs() < 1e-9, "{}", area(&parts[1]));
        assert!((area(&parts[0]) + area(&parts[1]) + area(&rest) - 100.0).abs() < 1e-9);
    }

    #[test]
    fn a_section_round_a_reflex_corner_fills_the_mitre() {
        // An L: the reflex corner at (10, 10).
        let corners = [(0.0, 0.0), (0.0, 20.0), (10.0, 20.0), (10.0, 10.0), (20.0, 10.0), (20.0, 0.0)];
        let p: Poly = corners.iter().map(|&(x, z)| DVec3::new(x, 0.0, z)).collect();
        let (scope, g) = super::super::geom::fit(vec![p], [DVec3::X, DVec3::Y, DVec3::Z], false, DVec3::ZERO);
        // Edges 2 and 3 meet at the reflex corner; 2 m on each side of it, 1 m deep.
        let (parts, rest) =
            split_and_setback(&scope, &g, &[0, 1, 2, 3, 4, 5], &[Section { start: 38.0, end: 42.0, depth: 1.0 }]);
        assert!((area(&parts[0]) - (2.0 + 2.0 + 1.0)).abs() < 1e-9, "{}", area(&parts[0]));
        assert_eq!(parts[0].len(), 1);
        assert!((area(&rest) - 295.0).abs() < 1e-9);
    }
}
