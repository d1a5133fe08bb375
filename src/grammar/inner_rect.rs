//! `innerRectangle`: the largest rectangle inside each face of a shape, and the rest of the face.
//!
//! The search is an approximation on a grid: each face is laid out in 2D (seen along the scope
//! axis nearest its normal for `scope` alignment, or in its own plane turned to one of its edges
//! for `edge`), the grid lines are the polygon's vertex coordinates plus `GRID` even steps per
//! axis, a cell counts as inside when its centre and four corners are, and the largest rectangle
//! of inside cells wins. For polygons whose sides run along the grid (rectangles, L and U lots
//! seen along their axes) the result is exact; otherwise it is within one grid step of the best.

use super::geom::{newell, Poly, Scope};
use glam::{DVec2, DVec3};

/// Even grid steps per axis, besides the polygon's own vertex coordinates.
const GRID: usize = 40;

/// Per face: the rectangle (if the face has one), and the rest of the face as polygons.
pub fn inner_rectangles(scope: &Scope, faces: &[Poly], edge_aligned: bool) -> Vec<(Option<Poly>, Vec<Poly>)> {
    faces
        .iter()
        .map(|face| {
            let n = newell(face);
            if n.length() < 1e-12 || face.len() < 3 {
                return (None, vec![face.clone()]);
            }
            let n = n.normalize();
            let frames = if edge_aligned { edge_frames(face, n) } else { vec![scope_frame(scope, n)] };
            let best = frames
                .into_iter()
                .filter_map(|f| {
                    let flat: Vec<DVec2> = face.iter().map(|&p| f.to_2d(p)).collect();
                    largest_rectangle(&flat).map(|r| (r, f, flat))
                })
                .max_by(|a, b| a.0.area().total_cmp(&b.0.area()));
            match best {
                None => (None, vec![face.clone()]),
                Some((r, f, flat)) => {
                    let lift = |pts: Vec<DVec2>| -> Poly { pts.into_iter().map(|q| f.to_3d(q, n, face[0])).collect() };
                    let corners = vec![
                        DVec2::new(r.lo.x, r.lo.y),
                        DVec2::new(r.hi.x, r.lo.y),
                        DVec2::new(r.hi.x, r.hi.y),
                        DVec2::new(r.lo.x, r.hi.y),
                    ];
                    // The 2D frame may be mirrored relative to the face: keep the face's winding.
                    let mut rect = lift(corners);
                    if newell(&rect).dot(n) < 0.0 {
                        rect.reverse();
                    }
                    let rest = remainder(&flat, &r).into_iter().map(lift).filter(|p| newell(p).length() > 1e-9);
                    (Some(rect), rest.collect())
                }
            }
        })
        .collect()
}

/// A 2D frame on a face: `u`, `v` span the plane the face is seen in, `w` the direction it is
/// seen along (points move along `w` back onto the face).
struct Frame {
    u: DVec3,
    v: DVec3,
    w: DVec3,
}

impl Frame {
    fn to_2d(&self, p: DVec3) -> DVec2 {
        DVec2::new(p.dot(self.u), p.dot(self.v))
    }

    /// The point of the face's plane (normal `n` through `on`) seen at `q`.
    fn to_3d(&self, q: DVec2, n: DVec3, on: DVec3) -> DVec3 {
        let p = self.u * q.x + self.v * q.y;
        p + self.w * ((on - p).dot(n) / self.w.dot(n))
    }
}

/// Seen along the scope axis nearest the normal, in the other two scope axes.
fn scope_frame(scope: &Scope, n: DVec3) -> Frame {
    let [x, y, z] = scope.axes;
    let dots = [n.dot(x).abs(), n.dot(y).abs(), n.dot(z).abs()];
    if dots[1] >= dots[0] && dots[1] >= dots[2] {
        Frame { u: x, v: z, w: y }
    } else if dots[2] >= dots[0] {
        Frame { u: x, v: y, w: z }
    } else {
        Frame { u: z, v: y, w: x }
    }
}

/// In the face's plane, one frame per edge at least a quarter as long as the longest (as CGA
/// documents), with u along the edge.
fn edge_frames(face: &Poly, n: DVec3) -> Vec<Frame> {
    let k = face.len();
    let edges: Vec<DVec3> = (0..k).map(|i| face[(i + 1) % k] - face[i]).collect();
    let longest = edges.iter().map(|e| e.length()).fold(0.0, f64::max);
    edges
        .iter()
        .filter(|e| e.length() >= longest / 4.0 && e.length() > 1e-9)
        .map(|e| {
            let u = (*e - n * e.dot(n)).normalize();
            Frame { u, v: n.cross(u), w: n }
        })
        .collect()
}

#[derive(Clone, Copy, Debug)]
struct Rect {
    lo: DVec2,
    hi: DVec2,
}

impl Rect {
    fn area(&self) -> f64 {
        (self.hi.x - self.lo.x) * (self.hi.y - self.lo.y)
    }
}

fn inside(poly: &[DVec2], p: DVec2) -> bool {
    let mut odd = false;
    let k = poly.len();
    for i in 0..k {
        let (a, b) = (poly[i], poly[(i + k - 1) % k]);
        if (a.y > p.y) != (b.y > p.y) && p.x < a.x + (p.y - a.y) / (b.y - a.y) * (b.x - a.x) {
            odd = !odd;
        }
    }
    odd
}

/// Grid coordinates along one axis: every vertex coordinate and `GRID` even steps.
fn grid_lines(values: impl Iterator<Item = f64>) -> Vec<f64> {
    let mut v: Vec<f64> = values.collect();
    let (lo, hi) = v.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &x| (l.min(x), h.max(x)));
    v.extend((1..GRID).map(|i| lo + (hi - lo) * i as f64 / GRID as f64));
    v.sort_by(f64::total_cmp);
    v.dedup_by(|a, b| (*a - *b).abs() < 1e-9 * (hi - lo).max(1.0));
    v
}

fn largest_rectangle(poly: &[DVec2]) -> Option<Rect> {
    let xs = grid_lines(poly.iter().map(|p| p.x));
    let ys = grid_lines(poly.iter().map(|p| p.y));
    if xs.len() < 2 || ys.len() < 2 {
        return None;
    }
    // Points on the boundary count as inside: test a hair towards the cell's centre.
    let (cols, rows) = (xs.len() - 1, ys.len() - 1);
    let mut heights = vec![0usize; cols];
    let mut best: Option<(f64, Rect)> = None;
    for j in 0..rows {
        for (i, h) in heights.iter_mut().enumerate() {
            let (x0, x1, y0, y1) = (xs[i], xs[i + 1], ys[j], ys[j + 1]);
            let c = DVec2::new((x0 + x1) / 2.0, (y0 + y1) / 2.0);
            let near = |x: f64, y: f64| DVec2::new(x, y) + (c - DVec2::new(x, y)) * 1e-6;
            let cell_inside = inside(poly, c)
                && [(x0, y0), (x1, y0), (x1, y1), (x0, y1)].iter().all(|&(x, y)| inside(poly, near(x, y)));
            *h = if cell_inside { *h + 1 } else { 0 };
        }
        // Largest rectangle under the histogram of heights ending at row j, by real area.
        for i in 0..cols {
            if heights[i] == 0 {
                continue;
            }
            let mut min_h = usize::MAX;
            for end in i..cols {
                min_h = min_h.min(heights[end]);
                if min_h == 0 {
                    break;
                }
                let r = Rect { lo: DVec2::new(xs[i], ys[j + 1 - min_h]), hi: DVec2::new(xs[end + 1], ys[j + 1]) };
                if best.is_none_or(|(a, _)| r.area() > a) {
                    best = Some((r.area(), r));
                }
            }
        }
    }
    best.map(|(_, r)| r)
}

/// Keeps the part of `poly` on the side `keep(p) >= 0` of a line (Sutherland–Hodgman).
fn clip_half(poly: &[DVec2], keep: impl Fn(DVec2) -> f64) -> Vec<DVec2> {
    let mut out = Vec::with_capacity(poly.len() + 2);
    let k = poly.len();
    for i in 0..k {
        let (a, b) = (poly[i], poly[(i + 1) % k]);
        let (da, db) = (keep(a), keep(b));
        if da >= 0.0 {
            out.push(a);
        }
        if (da >= 0.0) != (db >= 0.0) {
            out.push(a + (b - a) * (da / (da - db)));
        }
    }
    out
}

/// The face outside the rectangle: the strips left and right of it, then below and above it
/// between its sides. (A concave face may give strips that touch along a seam.)
fn remainder(poly: &[DVec2], r: &Rect) -> Vec<Vec<DVec2>> {
    let left = clip_half(poly, |p| r.lo.x - p.x);
    let right = clip_half(poly, |p| p.x - r.hi.x);
    let middle = clip_half(&clip_half(poly, |p| p.x - r.lo.x), |p| r.hi.x - p.x);
    let below = clip_half(&middle, |p| r.lo.y - p.y);
    let above = clip_half(&middle, |p| p.y - r.hi.y);
    [left, right, below, above].into_iter().filter(|p| p.len() >= 3).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_rectangle_is_its_own_inner_rectangle_and_an_l_keeps_its_larger_arm() {
        let square = [DVec2::new(0., 0.), DVec2::new(4., 0.), DVec2::new(4., 2.), DVec2::new(0., 2.)];
        let r = largest_rectangle(&square).unwrap();
        assert!((r.area() - 8.0).abs() < 1e-9);
        assert!(remainder(&square, &r).iter().all(|p| p.len() < 3 || area2(p).abs() < 1e-9));
        // An L: 6 x 2 along the bottom and 2 x 6 up the left; the best rectangles are 12 m².
        let l = [
            DVec2::new(0., 0.),
            DVec2::new(6., 0.),
            DVec2::new(6., 2.),
            DVec2::new(2., 2.),
            DVec2::new(2., 6.),
            DVec2::new(0., 6.),
        ];
        let r = largest_rectangle(&l).unwrap();
        assert!((r.area() - 12.0).abs() < 1e-9, "{r:?}");
        let rest: f64 = remainder(&l, &r).iter().map(|p| area2(p).abs() / 2.0).sum();
        assert!((rest - (20.0 - 12.0)).abs() < 1e-9, "{rest}");
    }

    #[test]
    fn a_triangle_gets_close_to_its_best_rectangle() {
        // The largest rectangle in a right triangle with legs a, b has area ab/4.
        let t = [DVec2::new(0., 0.), DVec2::new(10., 0.), DVec2::new(0., 10.)];
        let r = largest_rectangle(&t).unwrap();
        assert!(r.area() <= 25.0 + 1e-9 && r.area() > 25.0 * 0.95, "{r:?}");
    }

    fn area2(p: &[DVec2]) -> f64 {
        (0..p.len()).map(|i| p[i].perp_dot(p[(i + 1) % p.len()])).sum()
    }
}
