//! Opt-in shape descriptors (docs/descriptors.md): floats appended to each layer's eight
//! attributes where the attributes cannot see fine structure or colour. Named sets of
//! descriptor families, the host-side basis table, and the CPU
//! reference of `glsl/descriptors.comp` + `glsl/descriptors_finalize.comp`.

use crate::analysis::abi::{
    DescriptorCounters, FaceRecord, JobRecord, LayerCounters, COLOUR_BINS, COLOUR_MIN_CHROMA, CONTOUR_BANDS,
    ZERNIKE_FRACTION_BITS, ZERNIKE_MOMENTS, ZERNIKE_ORDER, ZERNIKE_TERMS,
};
use crate::analysis::attributes::reference_layer_counters;

/// One family of descriptor floats, computed together by one part of the descriptor pass.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Family {
    /// |A_nm| / ((n + 1)·A_00) of the silhouette in the image's inscribed disk, n ≤ ZERNIKE_ORDER.
    Zernike,
    /// Width, boundary crossings and skyline per row band of the silhouette's bounding box.
    Contour,
    /// Fraction of the object's pixels per hue / neutral bin of their face colour.
    Colour,
}

impl Family {
    /// Floats this family adds to a layer's vector.
    pub const fn floats(self) -> usize {
        match self {
            Family::Zernike => ZERNIKE_MOMENTS - 1,
            Family::Contour => 3 * CONTOUR_BANDS,
            Family::Colour => COLOUR_BINS,
        }
    }

    /// The names of this family's floats, in vector order.
    pub fn float_names(self) -> Vec<String> {
        match self {
            Family::Zernike => zernike_moments().skip(1).map(|(n, m)| format!("zernike_{n}_{m}")).collect(),
            Family::Contour => (0..CONTOUR_BANDS)
                .map(|b| format!("width_{b}"))
                .chain((0..CONTOUR_BANDS).map(|b| format!("crossings_{b}")))
                .chain((0..CONTOUR_BANDS).map(|b| format!("skyline_{b}")))
                .collect(),
            Family::Colour => COLOUR_NAMES.iter().map(|c| format!("colour_{c}")).collect(),
        }
    }
}

/// The colour bins in order (see [`colour_bin`]).
pub const COLOUR_NAMES: [&str; COLOUR_BINS] = ["red", "yellow", "green", "cyan", "blue", "magenta", "dark", "light"];

/// Most descriptor floats any set appends.
pub const MAX_DESCRIPTOR_FLOATS: usize = Family::Zernike.floats() + Family::Contour.floats() + Family::Colour.floats();

/// `--descriptors`: which descriptor floats follow the eight attributes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ShapeDescriptors {
    /// The paper's eight attributes only; no descriptor pass runs.
    #[default]
    None,
    /// The recommended set (BENCHMARKS.md §12): the contour profile. Zernike moments cost four
    /// times the attribute reduction and did not separate fine structure; colour is its own
    /// question.
    Default,
    Zernike,
    Contour,
    Colour,
    /// Every family.
    All,
}

impl ShapeDescriptors {
    pub const ALL: [ShapeDescriptors; 6] = [
        ShapeDescriptors::None,
        ShapeDescriptors::Default,
        ShapeDescriptors::Zernike,
        ShapeDescriptors::Contour,
        ShapeDescriptors::Colour,
        ShapeDescriptors::All,
    ];

    pub fn name(self) -> &'static str {
        match self {
            ShapeDescriptors::None => "none",
            ShapeDescriptors::Default => "default",
            ShapeDescriptors::Zernike => "zernike",
            ShapeDescriptors::Contour => "contour",
            ShapeDescriptors::Colour => "colour",
            ShapeDescriptors::All => "all",
        }
    }

    /// The families of the set, in vector order (always Zernike, contour, colour).
    pub fn families(self) -> &'static [Family] {
        match self {
            ShapeDescriptors::None => &[],
            ShapeDescriptors::Default => &[Family::Contour],
            ShapeDescriptors::Zernike => &[Family::Zernike],
            ShapeDescriptors::Contour => &[Family::Contour],
            ShapeDescriptors::Colour => &[Family::Colour],
            ShapeDescriptors::All => &[Family::Zernike, Family::Contour, Family::Colour],
        }
    }

    pub fn has(self, family: Family) -> bool {
        self.families().contains(&family)
    }

    /// Descriptor floats per layer (k).
    pub fn floats(self) -> usize {
        self.families().iter().map(|f| f.floats()).sum()
    }

    pub fn is_none(self) -> bool {
        self == ShapeDescriptors::None
    }

    /// The names of the k floats, in vector order.
    pub fn float_names(self) -> Vec<String> {
        self.families().iter().flat_map(|f| f.float_names()).collect()
    }
}

impl std::str::FromStr for ShapeDescriptors {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Self::ALL.into_iter().find(|d| d.name() == s).ok_or_else(|| {
            let names: Vec<&str> = Self::ALL.iter().map(|d| d.name()).collect();
            format!("unknown descriptor set `{s}`; expected one of {}", names.join(", "))
        })
    }
}

/// Every Zernike moment (n, m) up to ZERNIKE_ORDER with m ≥ 0 and n − m even, in order of n
/// then m; (0, 0) first.
pub fn zernike_moments() -> impl Iterator<Item = (u32, u32)> + Clone {
    (0..=ZERNIKE_ORDER).flat_map(|n| (n % 2..=n).step_by(2).map(move |m| (n, m)))
}

/// R_nm(ρ), the Zernike radial polynomial.
fn radial(n: u32, m: u32, rho: f64) -> f64 {
    let factorial = |k: u32| (1..=k).map(f64::from).product::<f64>();
    (0..=(n - m) / 2)
        .map(|s| {
            let sign = if s % 2 == 0 { 1.0 } else { -1.0 };
            sign * factorial(n - s) / (factorial(s) * factorial((n + m) / 2 - s) * factorial((n - m) / 2 - s))
                * rho.powi((n - 2 * s) as i32)
        })
        .sum()
}

/// The Zernike basis table of an R×R image: per pixel (row-major), ZERNIKE_TERMS integers
/// round(2^ZERNIKE_FRACTION_BITS · V) — Re V_nm for every moment, and Im V_nm after it where
/// m > 0 — over the unit disk inscribed in the image (pixel centres, image y up); zero outside
/// the disk. Computed once on the CPU so GPU and CPU sum exactly the same integers.
pub fn zernike_basis(resolution: u32) -> Vec<i32> {
    let half = 0.5 * resolution as f64;
    let scale = (1u64 << ZERNIKE_FRACTION_BITS) as f64;
    let moments: Vec<(u32, u32)> = zernike_moments().collect();
    let mut out = Vec::with_capacity(resolution as usize * resolution as usize * ZERNIKE_TERMS);
    for y in 0..resolution {
        for x in 0..resolution {
            let u = (x as f64 + 0.5 - half) / half;
            let v = -(y as f64 + 0.5 - half) / half;
            let rho = (u * u + v * v).sqrt();
            let theta = v.atan2(u);
            for &(n, m) in &moments {
                let (re, im) = if rho <= 1.0 {
                    let r = radial(n, m, rho);
                    (r * (m as f64 * theta).cos(), r * (m as f64 * theta).sin())
                } else {
                    (0.0, 0.0)
                };
                out.push((re * scale).round() as i32);
                if m > 0 {
                    out.push((im * scale).round() as i32);
                }
            }
        }
    }
    out
}

/// The colour bin of a face's sRGB base colour (mirrors `colour_bin` in glsl/descriptors.glsl):
/// 0..=5 the 60° hue sectors centred on red, yellow, green, cyan, blue, magenta; 6 dark and 7
/// light neutral.
pub fn colour_bin(c: [f32; 3]) -> usize {
    let [r, g, b] = c;
    let hi = r.max(g.max(b));
    let lo = r.min(g.min(b));
    let chroma = hi - lo;
    if chroma < COLOUR_MIN_CHROMA {
        return if hi < 0.5 { 6 } else { 7 };
    }
    if hi == r {
        if 2.0 * (g - b) >= chroma {
            1
        } else if 2.0 * (b - g) > chroma {
            5
        } else {
            0
        }
    } else if hi == g {
        if 2.0 * (r - b) > chroma {
            1
        } else if 2.0 * (b - r) >= chroma {
            3
        } else {
            2
        }
    } else if 2.0 * (g - r) > chroma {
        3
    } else if 2.0 * (r - g) >= chroma {
        5
    } else {
        4
    }
}

/// CPU reference of `glsl/descriptors.comp`: the descriptor sums of one layer from its
/// visibility image (row-major R×R, 0 = background, else batch face id + 1), its attribute
/// counters (for the bounding box) and the basis table (needed where `set` has Zernike).
pub fn reference_descriptor_counters(
    visibility: &[u32],
    resolution: u32,
    counters: &LayerCounters,
    faces: &[FaceRecord],
    basis: &[i32],
    set: ShapeDescriptors,
) -> DescriptorCounters {
    let mut d: DescriptorCounters = bytemuck::Zeroable::zeroed();
    if counters.object_pixels == 0 {
        return d;
    }
    let r = resolution as usize;
    let min_y = resolution - counters.r_minus_min_y;
    let (_, height) = counters.aabb_size(resolution);
    for y in 0..r {
        for x in 0..r {
            let id = visibility[y * r + x];
            if id == 0 {
                continue;
            }
            if set.has(Family::Zernike) {
                let terms = &basis[(y * r + x) * ZERNIKE_TERMS..][..ZERNIKE_TERMS];
                for (sum, &v) in d.zernike.iter_mut().zip(terms) {
                    *sum += i64::from(v);
                }
            }
            if set.has(Family::Contour) {
                let band = ((y as u32 - min_y) * CONTOUR_BANDS as u32 / height) as usize;
                d.band_pixels[band] += 1;
                d.band_runs[band] += u32::from(x == 0 || visibility[y * r + x - 1] == 0);
                d.band_tops[band] += u32::from(y == 0 || visibility[(y - 1) * r + x] == 0);
            }
            if set.has(Family::Colour) {
                d.colour_pixels[colour_bin(faces[id as usize - 1].color)] += 1;
            }
        }
    }
    d
}

/// Rows of an `h`-row box whose band ⌊row · BANDS / h⌋ is `b`.
fn band_rows(b: u32, h: u32) -> u32 {
    let bands = CONTOUR_BANDS as u32;
    ((b + 1) * h).div_ceil(bands) - (b * h).div_ceil(bands)
}

/// The k descriptor floats of one layer (mirrors `glsl/descriptors_finalize.comp`).
pub fn finalize_descriptors(
    d: &DescriptorCounters,
    c: &LayerCounters,
    resolution: u32,
    set: ShapeDescriptors,
) -> Vec<f32> {
    let mut out = Vec::with_capacity(set.floats());
    for &family in set.families() {
        match family {
            Family::Zernike => {
                let inside = d.zernike[0] as f64;
                let mut t = 1;
                for (_, m) in zernike_moments().skip(1) {
                    let re = d.zernike[t] as f64;
                    let im = if m > 0 { d.zernike[t + 1] as f64 } else { 0.0 };
                    t += if m > 0 { 2 } else { 1 };
                    out.push(if inside > 0.0 { (re.hypot(im) / inside).clamp(0.0, 1.0) as f32 } else { 0.0 });
                }
            }
            Family::Contour => {
                let (w, h) = c.aabb_size(resolution);
                let rows: Vec<u32> = (0..CONTOUR_BANDS as u32).map(|b| band_rows(b, h)).collect();
                for (b, &n) in rows.iter().enumerate() {
                    let width = if n == 0 { 0.0 } else { d.band_pixels[b] as f64 / (n as f64 * w as f64) };
                    out.push(width.clamp(0.0, 1.0) as f32);
                }
                for (b, &n) in rows.iter().enumerate() {
                    let per_row = if n == 0 { 1.0 } else { d.band_runs[b] as f64 / n as f64 };
                    out.push(((per_row - 1.0) / 2.0).clamp(0.0, 1.0) as f32);
                }
                for &tops in &d.band_tops {
                    let skyline = if w == 0 { 0.0 } else { tops as f64 / w as f64 };
                    out.push(skyline.clamp(0.0, 1.0) as f32);
                }
            }
            Family::Colour => {
                let total: u32 = d.colour_pixels.iter().sum();
                out.extend(
                    d.colour_pixels.iter().map(|&p| if total == 0 { 0.0 } else { (p as f64 / total as f64) as f32 }),
                );
            }
        }
    }
    out
}

/// The CPU reference path over read-back layers: every job's descriptor floats, layers in
/// parallel (the attribute counters are computed again for the bounding box).
pub fn reference_descriptor_vectors(
    visibility: &[Vec<u32>],
    resolution: u32,
    jobs: &[JobRecord],
    faces: &[FaceRecord],
    set: ShapeDescriptors,
) -> Vec<Vec<f32>> {
    use rayon::prelude::*;
    if set.is_none() {
        return vec![Vec::new(); visibility.len()];
    }
    let basis = if set.has(Family::Zernike) { zernike_basis(resolution) } else { Vec::new() };
    let counters = reference_layer_counters(visibility, resolution, jobs, faces);
    visibility
        .par_iter()
        .zip(&counters)
        .map(|(layer, counters)| {
            let d = reference_descriptor_counters(layer, resolution, counters, faces, &basis, set);
            finalize_descriptors(&d, counters, resolution, set)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sets_parse_by_name_and_name_every_float() {
        for set in ShapeDescriptors::ALL {
            assert_eq!(set.name().parse::<ShapeDescriptors>(), Ok(set));
            assert_eq!(set.float_names().len(), set.floats());
        }
        assert!("zernikes".parse::<ShapeDescriptors>().unwrap_err().contains("zernike, contour"));
        assert_eq!(ShapeDescriptors::All.floats(), MAX_DESCRIPTOR_FLOATS);
    }

    #[test]
    fn basis_is_orthogonal_over_the_disk() {
        // Σ V_nm V*_pq over the disk ≈ π/(n + 1) δ in unit-disk area: check A_00 against π and
        // the orthogonality of two low moments on a fine grid.
        let r = 256u32;
        let basis = zernike_basis(r);
        let pixel_area = (2.0 / r as f64).powi(2);
        let scale = (1u64 << ZERNIKE_FRACTION_BITS) as f64;
        let term = |p: usize, t: usize| basis[p * ZERNIKE_TERMS + t] as f64 / scale;
        let pixels = (r * r) as usize;
        let disk: f64 = (0..pixels).map(|p| term(p, 0)).sum::<f64>() * pixel_area;
        assert!((disk - std::f64::consts::PI).abs() < 0.01, "disk area {disk}");
        // Terms: 0 = (0,0); 1, 2 = (1,1) re, im; 3 = (2,0); 4, 5 = (2,2).
        let dot = |a: usize, b: usize| (0..pixels).map(|p| term(p, a) * term(p, b)).sum::<f64>() * pixel_area;
        assert!((dot(3, 3) - std::f64::consts::PI / 3.0).abs() < 0.02, "|V_20|² = {}", dot(3, 3));
        assert!(dot(0, 3).abs() < 0.02 && dot(1, 2).abs() < 0.02 && dot(3, 4).abs() < 0.02);
    }

    #[test]
    fn colour_bins_follow_the_hue_circle() {
        assert_eq!(colour_bin([0.9, 0.1, 0.1]), 0);
        assert_eq!(colour_bin([0.9, 0.9, 0.1]), 1);
        assert_eq!(colour_bin([0.1, 0.8, 0.2]), 2);
        assert_eq!(colour_bin([0.1, 0.8, 0.8]), 3);
        assert_eq!(colour_bin([0.1, 0.2, 0.9]), 4);
        assert_eq!(colour_bin([0.8, 0.1, 0.9]), 5);
        assert_eq!(colour_bin([0.2, 0.22, 0.2]), 6);
        assert_eq!(colour_bin([0.8, 0.8, 0.85]), 7);
    }

    #[test]
    fn band_rows_partition_the_box() {
        for h in 1..100 {
            let rows: Vec<u32> = (0..CONTOUR_BANDS as u32).map(|b| band_rows(b, h)).collect();
            assert_eq!(rows.iter().sum::<u32>(), h);
            for row in 0..h {
                let b = (row * CONTOUR_BANDS as u32 / h) as usize;
                let start: u32 = rows[..b].iter().sum();
                assert!(row >= start && row < start + rows[b], "h {h} row {row}");
            }
        }
    }

    #[test]
    fn a_filled_box_is_one_run_of_full_width_per_row() {
        let r = 64u32;
        let mut visibility = vec![0u32; (r * r) as usize];
        let mut c = LayerCounters::zeroed_counters();
        for y in 10..50 {
            for x in 20..30 {
                visibility[(y * r + x) as usize] = 1;
                c.object_pixels += 1;
            }
        }
        (c.r_minus_min_x, c.r_minus_min_y, c.max_x_plus1, c.max_y_plus1) = (r - 20, r - 10, 30, 50);
        let faces = [FaceRecord { normal: [0.0, 0.0, 1.0], terminal: 0, color: [0.9, 0.1, 0.1], area_fixed: 0 }];
        let basis = zernike_basis(r);
        let set = ShapeDescriptors::All;
        let d = reference_descriptor_counters(&visibility, r, &c, &faces, &basis, set);
        assert_eq!(d.band_pixels, [50; CONTOUR_BANDS]);
        assert_eq!(d.band_runs, [5; CONTOUR_BANDS]);
        assert_eq!(d.band_tops, [10, 0, 0, 0, 0, 0, 0, 0]);
        assert_eq!(d.colour_pixels[0], 400);
        let v = finalize_descriptors(&d, &c, r, set);
        let contour = &v[Family::Zernike.floats()..][..Family::Contour.floats()];
        assert!(contour[..CONTOUR_BANDS].iter().all(|&w| w == 1.0));
        assert!(contour[CONTOUR_BANDS..2 * CONTOUR_BANDS].iter().all(|&c| c == 0.0));
        assert_eq!(contour[2 * CONTOUR_BANDS..], [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        assert_eq!(v[Family::Zernike.floats() + Family::Contour.floats()], 1.0);
        assert!(v.iter().all(|x| (0.0..=1.0).contains(x)));
    }

    fn zernike_of(mask: &dyn Fn(u32, u32) -> bool, r: u32, basis: &[i32]) -> Vec<f32> {
        let mut visibility = vec![0u32; (r * r) as usize];
        let mut c = LayerCounters::zeroed_counters();
        for y in 0..r {
            for x in 0..r {
                if mask(x, y) {
                    visibility[(y * r + x) as usize] = 1;
                    c.object_pixels += 1;
                }
            }
        }
        (c.r_minus_min_x, c.r_minus_min_y, c.max_x_plus1, c.max_y_plus1) = (r, r, r, r);
        let set = ShapeDescriptors::Zernike;
        let d = reference_descriptor_counters(&visibility, r, &c, &[], basis, set);
        finalize_descriptors(&d, &c, r, set)
    }

    #[test]
    fn zernike_magnitudes_vanish_for_the_disk_and_survive_quarter_turns() {
        let r = 97u32;
        let basis = zernike_basis(r);
        let h = r as f64 / 2.0;
        let inside = |x: u32, y: u32| (x as f64 + 0.5 - h).powi(2) + (y as f64 + 0.5 - h).powi(2) <= h * h;
        assert!(zernike_of(&inside, r, &basis).iter().all(|&z| z < 0.01), "{:?}", zernike_of(&inside, r, &basis));
        // An L shape and the same L turned by 90° in the image: equal magnitudes.
        let l = |x: u32, y: u32| {
            (20..40).contains(&x) && (15..70).contains(&y) || (20..65).contains(&x) && (55..70).contains(&y)
        };
        let turned = |x: u32, y: u32| l(y, r - 1 - x);
        let (a, b) = (zernike_of(&l, r, &basis), zernike_of(&turned, r, &basis));
        assert!(a.iter().any(|&z| z > 0.05), "{a:?}");
        for (i, (p, q)) in a.iter().zip(&b).enumerate() {
            assert!((p - q).abs() < 1e-3, "moment {i}: {p} vs {q}");
        }
    }
}
