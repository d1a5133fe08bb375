//! Gallery layout: the default model's thumbnail in the centre, the representatives'
//! thumbnails evenly on a circle around it, in the order of their PCA position around the
//! default's.
//!
//! Angles are measured in the PCA plane from the default's point, clockwise from 12 o'clock:
//! 0 is +y (second component), a quarter turn is +x (first component). The canvas has its
//! origin at the top left with y pointing down, so the first ring slot sits straight above the
//! centre and the next ones follow clockwise on screen, matching a PCA plot drawn with +y up.

use std::f64::consts::TAU;

/// A thumbnail's place on the canvas, in pixels, origin at the top left.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Rect {
    pub x: u32,
    pub y: u32,
    pub width: u32,
    pub height: u32,
}

impl Rect {
    /// Whether the two rectangles share any pixel (touching edges do not).
    pub fn overlaps(&self, other: &Rect) -> bool {
        self.x < other.x + other.width
            && other.x < self.x + self.width
            && self.y < other.y + other.height
            && other.y < self.y + self.height
    }

    pub fn center(&self) -> [f64; 2] {
        [f64::from(self.x) + f64::from(self.width) / 2.0, f64::from(self.y) + f64::from(self.height) / 2.0]
    }
}

/// Sizes in pixels. Gap and margin below 1 count as 1: one pixel of slack is what keeps
/// rounding positions to whole pixels from making thumbnails overlap.
#[derive(Clone, Debug, PartialEq)]
pub struct LayoutConfig {
    /// Side of the default model's (square) thumbnail.
    pub center_size: u32,
    /// Side of each representative's (square) thumbnail.
    pub ring_size: u32,
    /// Least distance between any two thumbnails.
    pub gap: u32,
    /// Border around the whole gallery.
    pub margin: u32,
}

impl LayoutConfig {
    /// Ring thumbnails at a third of the centre's size (480 and 160 px), gaps of a
    /// sixteenth of a ring thumbnail.
    pub fn new(center_size: u32) -> Self {
        let ring_size = ((f64::from(center_size) / 3.0).round() as u32).max(1);
        let gap = (ring_size / 16).max(1);
        Self { center_size, ring_size, gap, margin: gap }
    }
}

impl Default for LayoutConfig {
    fn default() -> Self {
        Self::new(480)
    }
}

/// One representative's place on the ring.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RingSlot {
    /// Index into the `representatives` given to [`layout`].
    pub representative: usize,
    /// Its PCA direction from the default, radians clockwise from 12 o'clock, in [0, 2π).
    pub pca_angle: f64,
    pub rect: Rect,
}

#[derive(Clone, Debug, PartialEq)]
pub struct GalleryLayout {
    pub width: u32,
    pub height: u32,
    /// The default model's thumbnail, centred on the canvas.
    pub center: Rect,
    /// Ring slots clockwise from 12 o'clock.
    pub ring: Vec<RingSlot>,
    /// Distance from the canvas centre to each ring thumbnail's centre (pixels).
    pub radius: f64,
}

/// The direction of `offset` (PCA plane, +y up) in radians clockwise from 12 o'clock, in
/// [0, 2π). A zero offset counts as 12 o'clock.
pub fn clockwise_angle(offset: [f64; 2]) -> f64 {
    let mut angle = offset[0].atan2(offset[1]);
    if angle < 0.0 {
        angle += TAU;
    }
    if angle >= TAU {
        angle -= TAU;
    }
    // Adding 0.0 turns −0.0 into +0.0 so that it sorts together with 0.
    angle + 0.0
}

/// Indices of `points` sorted by the angle of (pᵢ − p₀) clockwise from 12 o'clock, where p₀ is
/// `default`; equal angles keep their input order.
pub fn radial_order(default: [f64; 2], points: &[[f64; 2]]) -> Vec<usize> {
    let angles: Vec<f64> = points.iter().map(|p| clockwise_angle([p[0] - default[0], p[1] - default[1]])).collect();
    let mut order: Vec<usize> = (0..points.len()).collect();
    order.sort_by(|&a, &b| angles[a].total_cmp(&angles[b]));
    order
}

/// Chebyshev norm: two axis-aligned squares whose centres are this far apart along the
/// dominant axis are disjoint when it exceeds the sum of their half sides.
fn chebyshev(v: [f64; 2]) -> f64 {
    v[0].abs().max(v[1].abs())
}

/// Unit vector on screen (y down) for ring slot `i` of `n`, clockwise from 12 o'clock.
fn slot_direction(i: usize, n: usize) -> [f64; 2] {
    let angle = TAU * i as f64 / n as f64;
    [angle.sin(), -angle.cos()]
}

/// The smallest ring radius at which `n` ring squares, evenly spaced, keep `gap` from each
/// other and from the centre square.
fn ring_radius(n: usize, center_size: f64, ring_size: f64, gap: f64) -> f64 {
    let directions: Vec<[f64; 2]> = (0..n).map(|i| slot_direction(i, n)).collect();
    let mut radius = 0.0f64;
    for (i, u) in directions.iter().enumerate() {
        radius = radius.max(((center_size + ring_size) / 2.0 + gap) / chebyshev(*u));
        for v in &directions[i + 1..] {
            radius = radius.max((ring_size + gap) / chebyshev([u[0] - v[0], u[1] - v[1]]));
        }
    }
    radius
}

/// Lays out the gallery: `default` and `representatives` are PCA points (the default's and one
/// per shown representative). Nothing overlaps, and every thumbnail lies inside the canvas.
pub fn layout(default: [f64; 2], representatives: &[[f64; 2]], config: &LayoutConfig) -> GalleryLayout {
    let center_size = config.center_size.max(1);
    let ring_size = config.ring_size.max(1);
    let gap = f64::from(config.gap.max(1));
    let margin = f64::from(config.margin.max(1));
    let (c, s) = (f64::from(center_size), f64::from(ring_size));

    let n = representatives.len();
    let order = radial_order(default, representatives);
    let radius = if n == 0 { 0.0 } else { ring_radius(n, c, s, gap) };
    let offsets: Vec<[f64; 2]> = (0..n).map(|i| slot_direction(i, n).map(|d| d * radius)).collect();

    let half_extent = |axis: usize| offsets.iter().fold(c / 2.0, |m, o| m.max(o[axis].abs() + s / 2.0)) + margin;
    // Even canvas sides put the centre on a whole pixel.
    let width = 2 * half_extent(0).ceil() as u32;
    let height = 2 * half_extent(1).ceil() as u32;
    let centre = [f64::from(width) / 2.0, f64::from(height) / 2.0];
    let square = |middle: [f64; 2], side: u32| Rect {
        x: (middle[0] - f64::from(side) / 2.0).round().max(0.0) as u32,
        y: (middle[1] - f64::from(side) / 2.0).round().max(0.0) as u32,
        width: side,
        height: side,
    };

    let ring = order
        .iter()
        .zip(&offsets)
        .map(|(&representative, offset)| {
            let p = representatives[representative];
            RingSlot {
                representative,
                pca_angle: clockwise_angle([p[0] - default[0], p[1] - default[1]]),
                rect: square([centre[0] + offset[0], centre[1] + offset[1]], ring_size),
            }
        })
        .collect();
    GalleryLayout { width, height, center: square(centre, center_size), ring, radius }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn all_rects(l: &GalleryLayout) -> Vec<Rect> {
        std::iter::once(l.center).chain(l.ring.iter().map(|s| s.rect)).collect()
    }

    fn assert_disjoint_and_inside(l: &GalleryLayout, context: &str) {
        let rects = all_rects(l);
        for (i, a) in rects.iter().enumerate() {
            assert!(a.x + a.width <= l.width && a.y + a.height <= l.height, "{context}: {a:?} leaves the canvas");
            for b in &rects[i + 1..] {
                assert!(!a.overlaps(b), "{context}: {a:?} overlaps {b:?}");
            }
        }
    }

    #[test]
    fn no_overlaps_for_one_to_twenty_representatives() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for config in [
            LayoutConfig::default(),
            LayoutConfig::new(100),
            LayoutConfig::new(31),
            LayoutConfig { center_size: 200, ring_size: 150, gap: 0, margin: 0 },
        ] {
            for n in 1..=20 {
                let points: Vec<[f64; 2]> =
                    (0..n).map(|_| [rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0)]).collect();
                let l = layout([0.1, -0.2], &points, &config);
                let context = format!("{n} around {config:?}");
                assert_disjoint_and_inside(&l, &context);
                assert_eq!(l.ring.len(), n);
                let c = l.center.center();
                assert!(
                    (c[0] - f64::from(l.width) / 2.0).abs() <= 0.5 && (c[1] - f64::from(l.height) / 2.0).abs() <= 0.5
                );
                let mut shown: Vec<usize> = l.ring.iter().map(|s| s.representative).collect();
                shown.sort_unstable();
                assert_eq!(shown, (0..n).collect::<Vec<_>>(), "{context}");
            }
        }
    }

    #[test]
    fn the_ring_is_as_tight_as_non_overlap_allows() {
        for n in [1, 5, 13, 20] {
            let config = LayoutConfig::default();
            let l = layout([0.0, 0.0], &vec![[0.0, 1.0]; n], &config);
            let (c, s, gap) = (480.0, 160.0, f64::from(config.gap));
            let shrunk = ring_radius(n, c, s, gap) * 0.98;
            let squares_touch = |a: [f64; 2], b: [f64; 2], size_a: f64, size_b: f64| {
                chebyshev([a[0] - b[0], a[1] - b[1]]) < (size_a + size_b) / 2.0 + gap
            };
            let centres: Vec<[f64; 2]> = (0..n).map(|i| slot_direction(i, n).map(|d| d * shrunk)).collect();
            let too_close = centres.iter().enumerate().any(|(i, a)| {
                squares_touch(*a, [0.0, 0.0], s, c) || centres[i + 1..].iter().any(|b| squares_touch(*a, *b, s, s))
            });
            assert!(too_close, "{n}: a 2% smaller ring would still fit, radius {}", l.radius);
        }
        // Thirteen ring thumbnails at a third of the centre's size fit around it.
        let l = layout([0.0, 0.0], &vec![[1.0, 0.0]; 13], &LayoutConfig::default());
        assert_disjoint_and_inside(&l, "13 at one third");
        assert!(l.width < 1300 && l.height < 1300, "{}×{}", l.width, l.height);
    }

    #[test]
    fn order_is_clockwise_from_twelve_o_clock() {
        let default = [1.0, 1.0];
        // Offsets from the default: 9, 12, 6, 1:30, 3 o'clock.
        let points = [[0.0, 1.0], [1.0, 2.0], [1.0, 0.0], [2.0, 2.0], [2.0, 1.0]];
        assert_eq!(radial_order(default, &points), vec![1, 3, 4, 2, 0]);
        let l = layout(default, &points, &LayoutConfig::default());
        let order: Vec<usize> = l.ring.iter().map(|s| s.representative).collect();
        assert_eq!(order, vec![1, 3, 4, 2, 0]);
        assert!(l.ring.windows(2).all(|w| w[0].pca_angle <= w[1].pca_angle));
        // On screen the first slot is straight above the centre, the second to its right.
        let (centre, first, second) = (l.center.center(), l.ring[0].rect.center(), l.ring[1].rect.center());
        assert!((first[0] - centre[0]).abs() <= 0.5 && first[1] < centre[1]);
        assert!(second[0] > centre[0]);
        // Slot directions turn clockwise on screen (y down): the cross product is positive.
        for w in l.ring.windows(2) {
            let (a, b) = (w[0].rect.center(), w[1].rect.center());
            let (a, b) = ([a[0] - centre[0], a[1] - centre[1]], [b[0] - centre[0], b[1] - centre[1]]);
            assert!(a[0] * b[1] - a[1] * b[0] > 0.0);
        }
    }

    #[test]
    fn equal_angles_keep_input_order_and_zero_offsets_count_as_twelve() {
        let points = [[3.0, 0.0], [0.0, 0.0], [1.0, 0.0], [-0.0, 2.0], [0.0, -1.0]];
        assert_eq!(radial_order([0.0, 0.0], &points), vec![1, 3, 0, 2, 4]);
        assert_eq!(clockwise_angle([-0.0, 1.0]), 0.0);
        assert!((clockwise_angle([-1.0, 0.0]) - 0.75 * TAU).abs() < 1e-12);
        assert!((clockwise_angle([0.0, -1.0]) - 0.5 * TAU).abs() < 1e-12);
    }

    #[test]
    fn no_representatives_gives_just_the_centre() {
        let l = layout([0.0, 0.0], &[], &LayoutConfig::default());
        assert!(l.ring.is_empty());
        assert_eq!((l.width, l.height), (480 + 2 * 10, 480 + 2 * 10));
        assert_eq!(l.center, Rect { x: 10, y: 10, width: 480, height: 480 });
    }
}
