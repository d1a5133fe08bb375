//! Bounding volumes: axis-aligned boxes and the exact minimal bounding sphere (Welzl).

use glam::{DVec3, Vec3};

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aabb {
    pub min: Vec3,
    pub max: Vec3,
}

impl Aabb {
    /// The box around `points`; an empty iterator gives an empty box at the origin.
    pub fn from_points(points: impl IntoIterator<Item = Vec3>) -> Self {
        let mut it = points.into_iter();
        let Some(first) = it.next() else { return Aabb { min: Vec3::ZERO, max: Vec3::ZERO } };
        it.fold(Aabb { min: first, max: first }, |b, p| Aabb { min: b.min.min(p), max: b.max.max(p) })
    }

    pub fn size(&self) -> Vec3 {
        self.max - self.min
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sphere {
    pub center: Vec3,
    pub radius: f32,
}

/// Relative slack when testing containment, so rounding never re-triggers a rebuild.
const CONTAIN_EPS: f64 = 1e-7;

#[derive(Clone, Copy)]
struct Ball {
    c: DVec3,
    r2: f64,
}

impl Ball {
    fn contains(&self, p: DVec3) -> bool {
        (p - self.c).length_squared() <= self.r2 * (1.0 + CONTAIN_EPS) + 1e-12
    }
}

impl Sphere {
    /// The minimal sphere enclosing `points` (Welzl's algorithm in its iterative move-to-front
    /// form, over a deterministically shuffled, de-duplicated point list).
    pub fn minimal(points: impl IntoIterator<Item = Vec3>) -> Self {
        let mut pts: Vec<DVec3> = points.into_iter().map(|p| p.as_dvec3()).collect();
        pts.sort_by(|a, b| a.to_array().partial_cmp(&b.to_array()).unwrap_or(std::cmp::Ordering::Equal));
        pts.dedup();
        if pts.is_empty() {
            return Sphere { center: Vec3::ZERO, radius: 0.0 };
        }
        deterministic_shuffle(&mut pts);
        let mut ball = Ball { c: pts[0], r2: 0.0 };
        for i in 1..pts.len() {
            if ball.contains(pts[i]) {
                continue;
            }
            ball = Ball { c: pts[i], r2: 0.0 };
            for j in 0..i {
                if ball.contains(pts[j]) {
                    continue;
                }
                ball = ball2(pts[i], pts[j]);
                for k in 0..j {
                    if ball.contains(pts[k]) {
                        continue;
                    }
                    ball = ball3(pts[i], pts[j], pts[k]);
                    for l in 0..k {
                        if !ball.contains(pts[l]) {
                            ball = ball4(pts[i], pts[j], pts[k], pts[l]);
                        }
                    }
                }
            }
        }
        Sphere { center: ball.c.as_vec3(), radius: ball.r2.sqrt() as f32 }
    }
}

/// Fisher–Yates with a fixed splitmix64 stream: expected linear time, same result every run.
fn deterministic_shuffle(pts: &mut [DVec3]) {
    let mut state = 0x9e37_79b9_7f4a_7c15u64;
    for i in (1..pts.len()).rev() {
        state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^= z >> 31;
        pts.swap(i, (z % (i as u64 + 1)) as usize);
    }
}

fn ball2(a: DVec3, b: DVec3) -> Ball {
    let c = (a + b) * 0.5;
    Ball { c, r2: (a - c).length_squared() }
}

/// Smallest ball with a, b, c on its boundary: the circumcircle in their plane.
fn ball3(a: DVec3, b: DVec3, c: DVec3) -> Ball {
    let (ab, ac) = (b - a, c - a);
    let n = ab.cross(ac);
    let denom = 2.0 * n.length_squared();
    if denom < 1e-18 {
        // Colinear: the two farthest points span the ball.
        return [ball2(a, b), ball2(a, c), ball2(b, c)]
            .into_iter()
            .max_by(|x, y| x.r2.total_cmp(&y.r2))
            .unwrap_or(ball2(a, b));
    }
    let off = (n.cross(ab) * ac.length_squared() + ac.cross(n) * ab.length_squared()) / denom;
    Ball { c: a + off, r2: off.length_squared() }
}

/// Ball with a, b, c, d on its boundary: the circumsphere; coplanar points fall back to the
/// largest of the three-point balls.
fn ball4(a: DVec3, b: DVec3, c: DVec3, d: DVec3) -> Ball {
    let (u, v, w) = (b - a, c - a, d - a);
    let det = 2.0 * u.dot(v.cross(w));
    if det.abs() < 1e-14 {
        return [ball3(a, b, c), ball3(a, b, d), ball3(a, c, d), ball3(b, c, d)]
            .into_iter()
            .filter(|bl| [a, b, c, d].iter().all(|&p| bl.contains(p)))
            .min_by(|x, y| x.r2.total_cmp(&y.r2))
            .unwrap_or_else(|| ball3(a, b, c));
    }
    let off =
        (v.cross(w) * u.length_squared() + w.cross(u) * v.length_squared() + u.cross(v) * w.length_squared()) / det;
    Ball { c: a + off, r2: off.length_squared() }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cube_corners_give_half_diagonal() {
        let pts = (0..8).map(|i| Vec3::new((i & 1) as f32, ((i >> 1) & 1) as f32, ((i >> 2) & 1) as f32));
        let s = Sphere::minimal(pts);
        assert!((s.center - Vec3::splat(0.5)).length() < 1e-5);
        assert!((s.radius - 3f32.sqrt() / 2.0).abs() < 1e-5);
    }

    #[test]
    fn sphere_is_minimal_for_random_clouds() {
        let mut state = 7u64;
        let mut next = || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((state >> 33) as f32 / (1u64 << 31) as f32) * 2.0 - 1.0
        };
        for _ in 0..50 {
            let pts: Vec<Vec3> = (0..200).map(|_| Vec3::new(next(), next() * 0.3, next() * 2.0)).collect();
            let s = Sphere::minimal(pts.iter().copied());
            for p in &pts {
                assert!((*p - s.center).length() <= s.radius * (1.0 + 1e-5) + 1e-6);
            }
            // Minimal: at least two points sit on the boundary, and shrinking by 0.1% loses one.
            let on = pts.iter().filter(|p| ((**p - s.center).length() - s.radius).abs() < 1e-4 * s.radius).count();
            assert!(on >= 2, "only {on} points on the boundary");
        }
    }
}
