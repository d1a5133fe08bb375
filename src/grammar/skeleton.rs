//! The straight skeleton of a simple polygon, found by moving its wavefront: every edge's line
//! moves inwards at its own speed and the polygon shrinks until nothing is left (or until a stop
//! time). Roofs (`roofHip`, `roofGable`) move every line at unit speed from the start, so a
//! point's time is its distance from the eaves; `envelope` moves each line at the run of its
//! slope per metre of height, from the height its slope starts at, so time is height.
//!
//! Four things happen to the wavefront, the earliest first:
//! - an edge shrinks to nothing (edge event): its neighbours become adjacent;
//! - a reflex corner runs into an edge of its own loop (split event): the loop splits in two,
//!   each with a piece of that edge;
//! - a line that stood still starts to move (start event): from there on it is a new line, so
//!   each face below and above that height is planar;
//! - the stop time: what is left of the wavefront becomes the top.
//!
//! Every event is found afresh from the current wavefront, so events at one time (a corner
//! running into another corner, the arms of a symmetric cross meeting in the middle) are taken
//! one after another, each from what the one before left: a corner meeting a corner is a split
//! at an edge's end, then an edge of length zero that collapses at once. The number of events is
//! bounded; a wavefront that does not finish within it is an error, never a hang.
//!
//! Each corner of the wavefront traces an arc from the node it started at to the node it ends
//! at, between the faces of the lines on either side, so each face is found by following node
//! numbers from its base edge: no points are matched by distance.

use glam::{DMat3, DVec2, DVec3};

/// How an edge's line moves: inwards at `speed` per unit of time from time `start` on, and not
/// at all before it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Motion {
    pub speed: f64,
    pub start: f64,
}

/// A corner of the skeleton: where it is in the polygon's plane and when the wavefront passed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Node {
    pub at: DVec2,
    pub time: f64,
}

/// The region one line of the wavefront swept: corners as node numbers, counter-clockwise,
/// starting with the line's base edge. `edge` is the polygon edge the line belongs to (an edge
/// that stands still first and then moves has a face for each).
#[derive(Clone, Debug, PartialEq)]
pub struct Face {
    pub edge: usize,
    pub corners: Vec<usize>,
}

/// The skeleton: nodes (the first ones are the polygon's corners, in order), the faces (those of
/// still lines and of the lines moving from the start come first, one per edge in edge order),
/// and the wavefront left at the stop time, as counter-clockwise loops of nodes.
#[derive(Debug)]
pub struct Skeleton {
    pub nodes: Vec<Node>,
    pub faces: Vec<Face>,
    pub tops: Vec<Vec<usize>>,
}

impl Skeleton {
    /// The time of the last event: the roof's height at unit speed.
    pub fn height(&self) -> f64 {
        self.nodes.iter().map(|n| n.time).fold(0.0, f64::max)
    }
}

/// An edge's line at time t: `m · x = c + speed · (t − since)`, `m` its unit inward normal.
#[derive(Clone, Copy, Debug)]
struct Line {
    m: DVec2,
    c: f64,
    speed: f64,
    since: f64,
    edge: usize,
}

impl Line {
    fn offset(&self, t: f64) -> f64 {
        self.c + self.speed * (t - self.since)
    }

    /// The line's direction (the wavefront runs along it with the inside on its left).
    fn direction(&self) -> DVec2 {
        DVec2::new(self.m.y, -self.m.x)
    }
}

/// A corner of the wavefront: between the lines `left` (the edge that ends here) and `right`
/// (the edge that starts here), since node `node`.
#[derive(Clone, Copy, Debug)]
struct Vertex {
    left: usize,
    right: usize,
    node: usize,
}

/// How much looking for events costs on a polygon of `corners` corners, `reflex` of them
/// reflex: each of about `corners` events checks every reflex corner against every edge.
pub fn cost(corners: usize, reflex: usize) -> f64 {
    (corners as f64).powi(2) * (reflex + 1) as f64
}

/// The most [`cost`] a skeleton takes on: about a second.
const MAX_COST: f64 = 1e9;

/// Below this, two unit normals count as parallel.
const PARALLEL: f64 = 1e-9;

enum Event {
    /// Edge `j` of loop `l` (from its vertex j to j + 1) shrinks to nothing.
    Edge {
        l: usize,
        j: usize,
    },
    /// A triangle shrinks to its last point.
    Triangle {
        l: usize,
    },
    /// Vertex `v` of loop `l` runs into edge `j` of that loop.
    Split {
        l: usize,
        v: usize,
        j: usize,
    },
    /// Loop `l` has no area left: it stays where it is (its edges are ridges).
    Flat {
        l: usize,
    },
    /// The still lines waiting for this time start to move.
    Start,
    Stop,
}

struct Wavefront {
    lines: Vec<Line>,
    nodes: Vec<Node>,
    loops: Vec<Vec<Vertex>>,
    /// Each face's boundary pieces as (from, to) nodes: its base edges, and the rest.
    bases: Vec<Vec<(usize, usize)>>,
    sides: Vec<Vec<(usize, usize)>>,
    /// Still lines that start to move later: (time, line, speed).
    pending: Vec<(f64, usize, f64)>,
    tops: Vec<Vec<usize>>,
    now: f64,
    /// Lengths (and times) below this count as zero: a billionth of the polygon's size.
    tol: f64,
    size: f64,
}

/// The straight skeleton of the simple polygon `corners` (counter-clockwise, at least three
/// corners, no two consecutive ones equal), edge i running from corner i to corner i + 1 and
/// moving as `motion[i]` says. With `stop`, the wavefront left at that time is the top.
pub fn skeleton(corners: &[DVec2], motion: &[Motion], stop: Option<f64>) -> Result<Skeleton, String> {
    let k = corners.len();
    if k < 3 || motion.len() != k {
        return Err("a skeleton needs a polygon of at least three corners".to_owned());
    }
    let reflex = (0..k)
        .filter(|&i| {
            let (a, b, c) = (corners[(i + k - 1) % k], corners[i], corners[(i + 1) % k]);
            (b - a).perp_dot(c - b) < 0.0
        })
        .count();
    if cost(k, reflex) > MAX_COST {
        return Err(format!(
            "a polygon of {k} corners, {reflex} of them reflex, is too big for a straight skeleton here \
             (its cost grows with corners² × reflex corners; about 1,000 corners at most when half are reflex)"
        ));
    }
    let (lo, hi) = corners.iter().fold((corners[0], corners[0]), |(lo, hi), &q| (lo.min(q), hi.max(q)));
    let size = (hi - lo).max_element();
    let twice_area: f64 = (0..k).map(|i| corners[i].perp_dot(corners[(i + 1) % k])).sum();
    if !size.is_finite() || twice_area.is_nan() || twice_area <= size * size * 1e-12 {
        return Err("a skeleton needs a counter-clockwise polygon with an area".to_owned());
    }
    let mut w = Wavefront {
        lines: Vec::with_capacity(k),
        nodes: corners.iter().map(|&at| Node { at, time: 0.0 }).collect(),
        loops: Vec::new(),
        bases: (0..k).map(|i| vec![(i, (i + 1) % k)]).collect(),
        sides: vec![Vec::new(); k],
        pending: Vec::new(),
        tops: Vec::new(),
        now: 0.0,
        tol: size * 1e-9,
        size,
    };
    for i in 0..k {
        let Some(d) = (corners[(i + 1) % k] - corners[i]).try_normalize() else {
            return Err("a skeleton's polygon has an edge of length zero".to_owned());
        };
        let m = DVec2::new(-d.y, d.x);
        let Motion { speed, start } = motion[i];
        let moving = start <= 0.0;
        w.lines.push(Line { m, c: m.dot(corners[i]), speed: if moving { speed } else { 0.0 }, since: 0.0, edge: i });
        if !moving && speed > 0.0 {
            w.pending.push((start, i, speed));
        }
    }
    w.loops.push((0..k).map(|i| Vertex { left: (i + k - 1) % k, right: i, node: i }).collect());
    // Every event but a start removes a corner or a loop, and a split adds one corner and one
    // loop, each at a reflex corner it uses up; this bounds them with room for degenerate ones.
    let limit = 16 * k + 64;
    for _ in 0..limit {
        w.finish_slivers();
        if w.loops.is_empty() {
            return w.faces();
        }
        let (event, t, at) = w.next_event(stop)?;
        match event {
            Event::Stop => {
                w.stop(t);
                return w.faces();
            }
            Event::Start => w.start(t),
            Event::Flat { l } => w.flatten(l),
            Event::Triangle { l } => {
                let node = w.node(at, t);
                for v in w.loops.swap_remove(l) {
                    w.arc(v, node);
                }
            }
            Event::Edge { l, j } => {
                let node = w.node(at, t);
                let lp = &mut w.loops[l];
                let n = lp.len();
                let (a, b) = (lp[j], lp[(j + 1) % n]);
                lp[(j + 1) % n] = Vertex { left: a.left, right: b.right, node };
                lp.remove(j);
                w.arc(a, node);
                w.arc(b, node);
            }
            Event::Split { l, v, j } => {
                let node = w.node(at, t);
                let lp = std::mem::take(&mut w.loops[l]);
                let n = lp.len();
                let hit = lp[v];
                let x = lp[j].right;
                w.arc(hit, node);
                // One loop from the hit edge's far end round to the corner, one from the corner
                // round to the hit edge's near end; each keeps a piece of the hit edge.
                let mut first = vec![Vertex { left: hit.left, right: x, node }];
                first.extend((1..).map(|s| lp[(j + s) % n]).take((v + n - j - 1) % n));
                let mut second = vec![Vertex { left: x, right: hit.right, node }];
                second.extend((1..).map(|s| lp[(v + s) % n]).take((j + n - v) % n));
                w.loops[l] = first;
                w.loops.push(second);
            }
        }
    }
    Err(format!("the straight skeleton did not finish within {limit} events (a degenerate polygon)"))
}

impl Wavefront {
    fn node(&mut self, at: DVec2, t: f64) -> usize {
        // Events come in time order; rounding must not make a later one earlier.
        self.now = self.now.max(t);
        self.nodes.push(Node { at, time: self.now });
        self.nodes.len() - 1
    }

    /// Vertex `v` ends at `node`: its arc bounds the faces on either side.
    fn arc(&mut self, v: Vertex, node: usize) {
        self.sides[v.left].push((v.node, node));
        self.sides[v.right].push((node, v.node));
    }

    /// The wavefront edge from node `a` to node `b` on `line` stays: it closes that line's face.
    fn freeze_edge(&mut self, line: usize, a: usize, b: usize) {
        self.sides[line].push((b, a));
    }

    /// Where vertex `v` is at time `t`: where its lines meet, or, along parallel lines, where it
    /// started, moved with them.
    fn position(&self, v: &Vertex, t: f64) -> DVec2 {
        let (a, b) = (&self.lines[v.left], &self.lines[v.right]);
        let det = a.m.perp_dot(b.m);
        if !self.parallel(v) {
            let (ca, cb) = (a.offset(t), b.offset(t));
            return DVec2::new(ca * b.m.y - cb * a.m.y, a.m.x * cb - b.m.x * ca) / det;
        }
        let start = self.nodes[v.node];
        let velocity = if a.m.dot(b.m) > 0.0 { a.m * a.speed.max(b.speed) } else { DVec2::ZERO };
        start.at + velocity * (t - start.time)
    }

    /// Whether a corner's two lines are parallel (a line through the wavefront, or a spike).
    fn parallel(&self, v: &Vertex) -> bool {
        self.lines[v.left].m.perp_dot(self.lines[v.right].m).abs() <= PARALLEL
    }

    /// Where and when lines a, b and c meet.
    fn meet(&self, a: usize, b: usize, c: usize) -> Option<(DVec2, f64)> {
        let rows = [self.lines[a], self.lines[b], self.lines[c]];
        let m = DMat3::from_cols(
            DVec3::new(rows[0].m.x, rows[1].m.x, rows[2].m.x),
            DVec3::new(rows[0].m.y, rows[1].m.y, rows[2].m.y),
            DVec3::new(-rows[0].speed, -rows[1].speed, -rows[2].speed),
        );
        if m.determinant().abs() < 1e-12 {
            return None;
        }
        let rhs = DVec3::from(rows.map(|r| r.c - r.speed * r.since));
        let x = m.inverse() * rhs;
        (x.is_finite()).then(|| (DVec2::new(x.x, x.y), x.z))
    }

    /// Twice the signed area of a loop at the current time.
    fn area(&self, lp: &[Vertex]) -> f64 {
        let pts: Vec<DVec2> = lp.iter().map(|v| self.position(v, self.now)).collect();
        (0..pts.len()).map(|i| pts[i].perp_dot(pts[(i + 1) % pts.len()])).sum()
    }

    /// Loops of one or two corners have no inside left: their edges stay as ridges.
    fn finish_slivers(&mut self) {
        while let Some(l) = self.loops.iter().position(|lp| lp.len() <= 2) {
            self.flatten(l);
        }
    }

    /// Loop `l` stays where it is now: each corner ends here and each edge closes its face.
    fn flatten(&mut self, l: usize) {
        let lp = self.loops.swap_remove(l);
        self.end_loop(&lp, self.now);
    }

    /// Ends every corner of a loop at time `t` and closes each edge's face; returns the nodes.
    fn end_loop(&mut self, lp: &[Vertex], t: f64) -> Vec<usize> {
        let ends: Vec<usize> = lp
            .iter()
            .map(|v| {
                let at = self.position(v, t);
                let node = self.node(at, t);
                self.arc(*v, node);
                node
            })
            .collect();
        let n = lp.len();
        for i in 0..n {
            self.freeze_edge(lp[i].right, ends[i], ends[(i + 1) % n]);
        }
        ends
    }

    /// The stop time: what is left becomes the top.
    fn stop(&mut self, t: f64) {
        for lp in std::mem::take(&mut self.loops) {
            let top = self.end_loop(&lp, t);
            self.tops.push(top);
        }
    }

    /// The still lines waiting for time `t` start to move: each becomes a new line whose face
    /// starts where the old one's ends.
    fn start(&mut self, t: f64) {
        let starting: Vec<(usize, f64)> =
            self.pending.iter().filter(|p| p.0 <= t).map(|&(_, line, speed)| (line, speed)).collect();
        self.pending.retain(|p| p.0 > t);
        self.now = self.now.max(t);
        let mut renamed = std::collections::HashMap::new();
        for (line, speed) in starting {
            let old = self.lines[line];
            self.lines.push(Line { c: old.offset(self.now), speed, since: self.now, ..old });
            renamed.insert(line, self.lines.len() - 1);
            self.bases.push(Vec::new());
            self.sides.push(Vec::new());
        }
        let now = self.now;
        for l in 0..self.loops.len() {
            let lp = self.loops[l].clone();
            let n = lp.len();
            let touched: Vec<bool> =
                lp.iter().map(|v| renamed.contains_key(&v.left) || renamed.contains_key(&v.right)).collect();
            let mut ends = vec![usize::MAX; n];
            for i in (0..n).filter(|&i| touched[i]) {
                let at = self.position(&lp[i], now);
                ends[i] = self.node(at, now);
                self.arc(lp[i], ends[i]);
            }
            for i in 0..n {
                if let Some(&new) = renamed.get(&lp[i].right) {
                    let (a, b) = (ends[i], ends[(i + 1) % n]);
                    self.freeze_edge(lp[i].right, a, b);
                    self.bases[new].push((a, b));
                }
            }
            let rename = |x: usize| renamed.get(&x).copied().unwrap_or(x);
            for i in (0..n).filter(|&i| touched[i]) {
                self.loops[l][i] = Vertex { left: rename(lp[i].left), right: rename(lp[i].right), node: ends[i] };
            }
        }
    }

    /// The earliest event, its time and where it happens.
    fn next_event(&self, stop: Option<f64>) -> Result<(Event, f64, DVec2), String> {
        let (now, tol) = (self.now, self.tol);
        let mut best: Option<(Event, f64, DVec2)> = None;
        let offer = |best: &mut Option<(Event, f64, DVec2)>, e: Event, t: f64, at: DVec2| {
            if best.as_ref().is_none_or(|b| t < b.1) {
                *best = Some((e, t, at));
            }
        };
        let mut flat = None;
        for (l, lp) in self.loops.iter().enumerate() {
            let n = lp.len();
            if flat.is_none() && self.area(lp).abs() <= tol * self.size {
                flat = Some(l);
            }
            if n == 3 {
                match self.meet(lp[0].right, lp[1].right, lp[2].right) {
                    Some((at, t)) if t >= now - tol => offer(&mut best, Event::Triangle { l }, t, at),
                    _ => {}
                }
                continue;
            }
            for j in 0..n {
                let (a, b) = (&lp[j], &lp[(j + 1) % n]);
                // Where a corner's lines are parallel, it is not where they meet: follow how the
                // corners move instead.
                let meet = if self.parallel(a) || self.parallel(b) {
                    None
                } else {
                    self.meet(a.left, a.right, b.right).filter(|m| m.1 >= now - tol)
                };
                if let Some((at, t)) = meet.or_else(|| self.collapse(a, b)) {
                    offer(&mut best, Event::Edge { l, j }, t, at);
                }
            }
            for (v, corner) in lp.iter().enumerate() {
                let (left, right) = (&self.lines[corner.left], &self.lines[corner.right]);
                if left.m.perp_dot(right.m) >= -PARALLEL {
                    continue;
                }
                let here = self.position(corner, now);
                let velocity = self.position(corner, now + 1.0) - here;
                for j in (0..n).filter(|&j| j != v && (j + 1) % n != v) {
                    let x = lp[j].right;
                    if x == corner.left || x == corner.right {
                        continue;
                    }
                    let line = &self.lines[x];
                    // The corner must be on the inner side of the edge's line, closing in on it ...
                    let gap = line.m.dot(here) - line.offset(now);
                    let closing = line.speed - line.m.dot(velocity);
                    if gap < -tol || closing <= 1e-12 {
                        continue;
                    }
                    let t = now + gap.max(0.0) / closing;
                    if best.as_ref().is_some_and(|b| t >= b.1) {
                        continue;
                    }
                    // ... and run into the edge itself, not its line beyond it.
                    let at = here + velocity * (t - now);
                    let (from, to) = (self.position(&lp[j], t), self.position(&lp[(j + 1) % n], t));
                    let d = line.direction();
                    if d.dot(at - from) >= -tol && d.dot(to - at) >= -tol {
                        offer(&mut best, Event::Split { l, v, j }, t, at);
                    }
                }
            }
        }
        // A loop with no area left whose corners have nothing to do now: it stays as ridges.
        if let Some(l) = flat.filter(|_| best.as_ref().is_none_or(|b| b.1 > now + tol)) {
            best = Some((Event::Flat { l }, now, DVec2::ZERO));
        }
        if let Some(t) = self.pending.iter().map(|p| p.0).reduce(f64::min) {
            if best.as_ref().is_none_or(|b| t < b.1) {
                best = Some((Event::Start, t, DVec2::ZERO));
            }
        }
        if let Some(h) = stop {
            if best.as_ref().is_none_or(|b| b.1 > h) {
                best = Some((Event::Stop, h.max(now), DVec2::ZERO));
            }
        }
        best.ok_or_else(|| "the straight skeleton stalled: its wavefront stops moving".to_owned())
    }

    /// When and where the edge from `a` to `b` shrinks to nothing, from how its ends move (where
    /// the three lines have no single meeting point): at once if it has no length.
    fn collapse(&self, a: &Vertex, b: &Vertex) -> Option<(DVec2, f64)> {
        let now = self.now;
        let d = self.lines[a.right].direction();
        let (pa, pb) = (self.position(a, now), self.position(b, now));
        let length = d.dot(pb - pa);
        if length <= self.tol {
            return Some((pa, now));
        }
        let rate = d.dot(self.position(b, now + 1.0) - pb) - d.dot(self.position(a, now + 1.0) - pa);
        if rate >= -1e-12 {
            return None;
        }
        let t = now + length / -rate;
        Some((self.position(a, t), t))
    }

    /// Each face's boundary, followed from its base edges by node numbers.
    fn faces(self) -> Result<Skeleton, String> {
        let mut faces = Vec::new();
        for (line, bases) in self.bases.iter().enumerate() {
            let sides = &self.sides[line];
            let mut used = vec![false; sides.len()];
            for &(from, to) in bases {
                let mut corners = vec![from];
                let mut at = to;
                while at != from {
                    if corners.len() > sides.len() + 1 {
                        return Err("a straight-skeleton face does not close".to_owned());
                    }
                    corners.push(at);
                    let Some(s) = (0..sides.len()).find(|&s| !used[s] && sides[s].0 == at) else {
                        return Err("a straight-skeleton face does not close".to_owned());
                    };
                    used[s] = true;
                    at = sides[s].1;
                }
                faces.push(Face { edge: self.lines[line].edge, corners });
            }
        }
        Ok(Skeleton { nodes: self.nodes, faces, tops: self.tops })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit(k: usize) -> Vec<Motion> {
        vec![Motion { speed: 1.0, start: 0.0 }; k]
    }

    fn pts(c: &[(f64, f64)]) -> Vec<DVec2> {
        c.iter().map(|&(x, y)| DVec2::new(x, y)).collect()
    }

    fn area(p: &[DVec2]) -> f64 {
        (0..p.len()).map(|i| p[i].perp_dot(p[(i + 1) % p.len()])).sum::<f64>() / 2.0
    }

    fn inside(p: &[DVec2], q: DVec2) -> bool {
        let mut c = false;
        for i in 0..p.len() {
            let (a, b) = (p[i], p[(i + 1) % p.len()]);
            if (a.y > q.y) != (b.y > q.y) && q.x < a.x + (b.x - a.x) * (q.y - a.y) / (b.y - a.y) {
                c = !c;
            }
        }
        c
    }

    /// Checks the hip roof of `poly` (unit speeds): one face per edge, each face's corners at
    /// their distance from the edge's line (so the lifted face is planar at slope 1), inside the
    /// polygon, the faces tiling the polygon (areas add up, and sample points lie in exactly one
    /// face).
    fn check_hip(poly: &[DVec2]) -> Skeleton {
        let sk = skeleton(poly, &unit(poly.len()), None).unwrap_or_else(|e| panic!("{e}: {poly:?}"));
        let k = poly.len();
        assert_eq!(sk.faces.len(), k, "{poly:?}");
        let size = poly.iter().fold(0.0f64, |m, p| m.max(p.abs().max_element()));
        let tol = 1e-7 * size.max(1.0);
        let mut total = 0.0;
        let shapes: Vec<Vec<DVec2>> =
            sk.faces.iter().map(|f| f.corners.iter().map(|&i| sk.nodes[i].at).collect()).collect();
        for (e, f) in sk.faces.iter().enumerate() {
            assert_eq!(f.edge, e);
            assert_eq!(f.corners[..2], [e, (e + 1) % k]);
            let (a, b) = (poly[e], poly[(e + 1) % k]);
            let m = (b - a).normalize().perp();
            for &c in &f.corners {
                let n = sk.nodes[c];
                assert!((m.dot(n.at - a) - n.time).abs() < tol, "face {e} corner {c}: {n:?} {poly:?}");
                assert!(n.time >= -tol);
            }
            let fa = area(&shapes[e]);
            assert!(fa > -tol, "face {e} turned over: {fa} {poly:?}");
            total += fa;
        }
        assert!((total - area(poly)).abs() < tol * size, "{total} vs {} {poly:?}", area(poly));
        let (lo, hi) = poly.iter().fold((poly[0], poly[0]), |(l, h), p| (l.min(*p), h.max(*p)));
        let mut rng = crate::grammar::rng::Rng::new(7);
        for _ in 0..400 {
            let q = lo + (hi - lo) * DVec2::new(rng.next_f64(), rng.next_f64());
            if !inside(poly, q) {
                continue;
            }
            let count = shapes.iter().filter(|s| inside(s, q)).count();
            // Points on a face's boundary may count twice or not at all.
            let near_edge = shapes.iter().any(|s| {
                (0..s.len()).any(|i| {
                    let (a, b) = (s[i], s[(i + 1) % s.len()]);
                    let t = ((q - a).dot(b - a) / (b - a).length_squared().max(1e-300)).clamp(0.0, 1.0);
                    (a + (b - a) * t - q).length() < 1e-6 * size
                })
            });
            assert!(count == 1 || near_edge, "{q} in {count} faces: {poly:?}");
        }
        sk
    }

    #[test]
    fn an_l_shape() {
        let l = pts(&[(0.0, 0.0), (20.0, 0.0), (20.0, 8.0), (8.0, 8.0), (8.0, 20.0), (0.0, 20.0)]);
        let sk = check_hip(&l);
        assert!((sk.height() - 4.0).abs() < 1e-9);
    }

    #[test]
    fn t_u_plus_and_comb_shapes() {
        let t = pts(&[
            (11.0, 0.0),
            (19.0, 0.0),
            (19.0, 12.0),
            (30.0, 12.0),
            (30.0, 20.0),
            (0.0, 20.0),
            (0.0, 12.0),
            (11.0, 12.0),
        ]);
        assert!((check_hip(&t).height() - 4.0).abs() < 1e-9);
        let u = pts(&[
            (0.0, 0.0),
            (30.0, 0.0),
            (30.0, 20.0),
            (22.0, 20.0),
            (22.0, 8.0),
            (8.0, 8.0),
            (8.0, 20.0),
            (0.0, 20.0),
        ]);
        assert!((check_hip(&u).height() - 4.0).abs() < 1e-9);
        let plus = pts(&[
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
        ]);
        assert!((check_hip(&plus).height() - 4.0).abs() < 1e-9);
        let mut comb = vec![(0.0, 0.0), (40.0, 0.0)];
        for tooth in (0..4).rev() {
            let x = tooth as f64 * 12.0;
            comb.extend([(x + 4.0, 20.0), (x, 20.0)]);
            if tooth > 0 {
                comb.extend([(x, 6.0), (x - 8.0, 6.0)]);
            }
        }
        comb.insert(2, (40.0, 20.0));
        comb.remove(3);
        let comb = pts(&comb);
        assert!((check_hip(&comb).height() - 3.0).abs() < 1e-9, "{comb:?}");
        // An H, a staircase and an L with arms of different widths.
        let h = pts(&[
            (0.0, 0.0),
            (6.0, 0.0),
            (6.0, 8.0),
            (14.0, 8.0),
            (14.0, 0.0),
            (20.0, 0.0),
            (20.0, 20.0),
            (14.0, 20.0),
            (14.0, 12.0),
            (6.0, 12.0),
            (6.0, 20.0),
            (0.0, 20.0),
        ]);
        check_hip(&h);
        let stairs = pts(&[
            (0.0, 0.0),
            (24.0, 0.0),
            (24.0, 6.0),
            (18.0, 6.0),
            (18.0, 12.0),
            (12.0, 12.0),
            (12.0, 18.0),
            (6.0, 18.0),
            (6.0, 24.0),
            (0.0, 24.0),
        ]);
        check_hip(&stairs);
        let l = pts(&[(0.0, 0.0), (30.0, 0.0), (30.0, 6.0), (10.0, 6.0), (10.0, 25.0), (0.0, 25.0)]);
        assert!((check_hip(&l).height() - 5.0).abs() < 1e-9);
    }

    #[test]
    fn convex_polygons() {
        for k in 3..12 {
            let p: Vec<DVec2> = (0..k)
                .map(|i| {
                    let a = std::f64::consts::TAU * i as f64 / k as f64;
                    DVec2::new(10.0 * a.cos(), 10.0 * a.sin())
                })
                .collect();
            let sk = check_hip(&p);
            let inradius = 10.0 * (std::f64::consts::PI / k as f64).cos();
            assert!((sk.height() - inradius).abs() < 1e-9, "{k}");
        }
        check_hip(&pts(&[(0.0, 0.0), (30.0, 0.0), (24.0, 12.0), (6.0, 12.0)]));
    }

    #[test]
    fn random_star_shaped_polygons() {
        let mut rng = crate::grammar::rng::Rng::new(22);
        for case in 0..400 {
            let k = 4 + (rng.next_u64() % 30) as usize;
            let gaps: Vec<f64> = (0..k).map(|_| 0.2 + rng.next_f64()).collect();
            let sum: f64 = gaps.iter().sum();
            let mut a = 0.0;
            let p: Vec<DVec2> = gaps
                .iter()
                .map(|g| {
                    a += g / sum * std::f64::consts::TAU;
                    let r = 3.0 + 7.0 * rng.next_f64();
                    DVec2::new(r * a.cos(), r * a.sin())
                })
                .collect();
            let _ = case;
            check_hip(&p);
        }
    }

    /// Drops repeated and straight-through corners, as a roof's base has none.
    fn cleaned(p: Vec<DVec2>) -> Vec<DVec2> {
        let mut q: Vec<DVec2> = Vec::new();
        for v in p {
            if q.last() != Some(&v) {
                q.push(v);
            }
        }
        while q.len() > 1 && q[0] == q[q.len() - 1] {
            q.pop();
        }
        let mut i = 0;
        while i < q.len() && q.len() > 3 {
            let n = q.len();
            let (a, b, c) = (q[(i + n - 1) % n], q[i], q[(i + 1) % n]);
            if (b - a).perp_dot(c - b).abs() < 1e-12 {
                q.remove(i);
                i = 0;
            } else {
                i += 1;
            }
        }
        q
    }

    #[test]
    fn random_rectilinear_polygons() {
        // Columns on a unit grid with ragged tops and bottoms: many corners meet edges, and each
        // other, at the same time.
        let mut rng = crate::grammar::rng::Rng::new(5);
        for _ in 0..1500 {
            let columns = 2 + (rng.next_u64() % 9) as usize;
            let width = (1 + rng.next_u64() % 3) as f64;
            let top: Vec<f64> = (0..columns).map(|_| (3 + rng.next_u64() % 6) as f64).collect();
            let bottom: Vec<f64> = (0..columns).map(|_| (rng.next_u64() % 3) as f64).collect();
            let mut p = Vec::new();
            for (c, &b) in bottom.iter().enumerate() {
                p.extend([DVec2::new(c as f64 * width, b), DVec2::new((c + 1) as f64 * width, b)]);
            }
            for c in (0..columns).rev() {
                p.extend([DVec2::new((c + 1) as f64 * width, top[c]), DVec2::new(c as f64 * width, top[c])]);
            }
            check_hip(&cleaned(p));
        }
    }

    #[test]
    fn random_polygons_on_a_coarse_grid() {
        // Star-shaped polygons with whole-metre corners: parallel edges and events at one time.
        let mut rng = crate::grammar::rng::Rng::new(11);
        let mut checked = 0;
        while checked < 500 {
            let k = 4 + (rng.next_u64() % 12) as usize;
            let mut angles: Vec<u64> = (0..k).map(|_| rng.next_u64() % 24).collect();
            angles.sort_unstable();
            angles.dedup();
            let p: Vec<DVec2> = angles
                .iter()
                .map(|&a| {
                    let (r, a) = ((2 + rng.next_u64() % 5) as f64, a as f64 / 24.0 * std::f64::consts::TAU);
                    DVec2::new((r * a.cos()).round(), (r * a.sin()).round())
                })
                .collect();
            let q = cleaned(p);
            let n = q.len();
            let crosses = |i: usize, j: usize| {
                let (a, b, c, d) = (q[i], q[(i + 1) % n], q[j], q[(j + 1) % n]);
                let side = |p: DVec2, q: DVec2, r: DVec2| (q - p).perp_dot(r - p);
                side(a, b, c) * side(a, b, d) <= 0.0 && side(c, d, a) * side(c, d, b) <= 0.0
            };
            let simple = (0..n).all(|i| (i + 2..n).all(|j| (j + 1) % n == i || !crosses(i, j)));
            if n < 3 || area(&q) <= 0.0 || !simple {
                continue;
            }
            check_hip(&q);
            checked += 1;
        }
    }

    #[test]
    fn edges_that_start_late_and_a_stop_time() {
        // A 10 m square whose first edge stands until time 3 and then moves; the others stand.
        // At time 8 the first edge has moved 5: the top is the 10 × 5 rest.
        let square = pts(&[(0.0, 0.0), (10.0, 0.0), (10.0, 10.0), (0.0, 10.0)]);
        let still = Motion { speed: 0.0, start: 0.0 };
        let motion = [Motion { speed: 1.0, start: 3.0 }, still, still, still];
        let sk = skeleton(&square, &motion, Some(8.0)).unwrap();
        assert_eq!(sk.tops.len(), 1);
        let top: Vec<DVec2> = sk.tops[0].iter().map(|&i| sk.nodes[i].at).collect();
        assert!((area(&top) - 50.0).abs() < 1e-9);
        assert!(sk.tops[0].iter().all(|&i| sk.nodes[i].time == 8.0));
        // The first edge has two faces: its wall to time 3 and its slope after.
        let first: Vec<&Face> = sk.faces.iter().filter(|f| f.edge == 0).collect();
        assert_eq!(first.len(), 2);
        assert!(first[0].corners.iter().all(|&i| sk.nodes[i].time <= 3.0));
        assert!(first[1].corners.iter().all(|&i| sk.nodes[i].time >= 3.0));
        assert_eq!(sk.faces.len(), 5);
        // Every edge moving from time 2: a hip over walls, 2 + 5 high.
        let sk = skeleton(&square, &[Motion { speed: 1.0, start: 2.0 }; 4], Some(20.0)).unwrap();
        assert!(sk.tops.is_empty());
        assert!((sk.height() - 7.0).abs() < 1e-9);
        assert_eq!(sk.faces.len(), 8);
    }

    #[test]
    fn degenerate_polygons_are_errors() {
        assert!(skeleton(&pts(&[(0.0, 0.0), (1.0, 0.0), (2.0, 0.0)]), &unit(3), None).is_err());
        assert!(skeleton(&pts(&[(0.0, 0.0), (0.0, 1.0), (1.0, 0.0)]), &unit(3), None).is_err());
        assert!(skeleton(&pts(&[(0.0, 0.0), (0.0, 0.0), (1.0, 1.0)]), &unit(3), None).is_err());
        assert!(skeleton(&pts(&[(0.0, 0.0), (1.0, 1.0)]), &unit(2), None).is_err());
        // Too many corners for the time it would take.
        let k = 2000;
        let saw: Vec<DVec2> = (0..k)
            .map(|i| {
                let a = std::f64::consts::TAU * i as f64 / k as f64;
                let r = if i % 2 == 0 { 10.0 } else { 8.0 };
                DVec2::new(r * a.cos(), r * a.sin())
            })
            .collect();
        let e = skeleton(&saw, &unit(k), None).unwrap_err();
        assert!(e.contains("2000 corners, 1000 of them reflex"), "{e}");
    }
}
