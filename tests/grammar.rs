//! Integration tests of the rule language: exact geometry, determinism, the shipped rule sets and
//! diagnostics for bad input.

use glam::Vec3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use std::path::{Path, PathBuf};
use thumbgal::grammar::{GrammarError, Limits, RuleSet, StartShape};
use thumbgal::model::Model;

fn rules(src: &str) -> RuleSet {
    RuleSet::parse(src, "test.cga", Path::new(".")).unwrap_or_else(|e| panic!("{e}"))
}

fn derive_with(src: &str, start: StartShape) -> Model {
    let r = rules(src);
    r.derive(&r.default_values(), start, 1, &Limits::default()).unwrap_or_else(|e| panic!("{e}"))
}

fn derive(src: &str) -> Model {
    derive_with(src, StartShape::RectS)
}

fn area_of(m: &Model, terminal: &str) -> f64 {
    let Some(t) = m.terminals.iter().position(|n| n == terminal) else { return 0.0 };
    m.faces.iter().filter(|f| f.terminal as usize == t).map(|f| f.area as f64).sum()
}

fn faces_of<'m>(m: &'m Model, terminal: &str) -> Vec<&'m thumbgal::model::Face> {
    let t = m.terminals.iter().position(|n| n == terminal);
    m.faces.iter().filter(|f| Some(f.terminal as usize) == t).collect()
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-3 * b.abs().max(1.0)
}

macro_rules! assert_close {
    ($a:expr, $b:expr) => {{
        let (a, b) = ($a as f64, $b as f64);
        assert!(close(a, b), "{} = {a}, expected {b}", stringify!($a));
    }};
}

/// Sum of area-weighted normals: zero for a closed, consistently oriented surface.
fn area_vector(faces: &[&thumbgal::model::Face]) -> Vec3 {
    faces.iter().map(|f| f.normal * f.area).sum()
}

/// The volume a closed model encloses (the divergence theorem over its faces).
fn volume(m: &Model) -> f64 {
    let part = |f: &thumbgal::model::Face| {
        let c = f.polygon.iter().copied().sum::<Vec3>() / f.polygon.len() as f32;
        f64::from(c.dot(f.normal) * f.area)
    };
    m.faces.iter().map(part).sum::<f64>() / 3.0
}

/// A rule file derived on a lot with corners (x, y) counter-clockwise seen from above (world
/// z = −y).
fn derive_on_lot(src: &str, corners: &[(f64, f64)]) -> Model {
    let poly = corners.iter().map(|&(x, y)| glam::DVec3::new(x, 0.0, -y)).collect();
    let options = thumbgal::grammar::LoadOptions {
        footprint: Some(thumbgal::grammar::Footprint::from_polygons(vec![poly]).unwrap()),
        ..Default::default()
    };
    let r = RuleSet::parse_with(src, "t.cga", Path::new("."), &options).unwrap_or_else(|e| panic!("{e}"));
    derive_default(&r).unwrap_or_else(|e| panic!("{e}"))
}

// ---------------------------------------------------------------- exact geometry

#[test]
fn lot_10_by_10_extruded_20_has_6_faces_and_1000_m2() {
    let m = derive("Lot --> extrude(20) Mass");
    assert_eq!(m.faces.len(), 6);
    assert_close!(m.total_area(), 1000.0);
    assert_eq!(m.terminals, vec!["Mass"]);
    let b = m.aabb();
    assert_eq!((b.min, b.max), (Vec3::new(0.0, 0.0, -10.0), Vec3::new(10.0, 20.0, 0.0)));
    assert!(area_vector(&m.faces.iter().collect::<Vec<_>>()).length() < 1e-3);
}

#[test]
fn split_sizes_absolute_relative_floating() {
    let m = derive("Lot --> split(x) { 2 : A | '0.3 : B | ~1 : C | ~3 : D }");
    assert_close!(area_of(&m, "A"), 20.0);
    assert_close!(area_of(&m, "B"), 30.0);
    assert_close!(area_of(&m, "C"), 12.5);
    assert_close!(area_of(&m, "D"), 37.5);
}

#[test]
fn split_drops_absolute_parts_that_do_not_fit() {
    let m = derive("Lot --> split(x) { 4 : A | 4 : B | 4 : C }");
    assert_close!(area_of(&m, "A"), 40.0);
    assert_close!(area_of(&m, "B"), 40.0);
    assert!(!m.terminals.contains(&"C".to_owned()), "{:?}", m.terminals);
    assert_close!(m.total_area(), 80.0);
}

#[test]
fn split_repeats_fit_round_length_over_nominal() {
    // 10 m / 3 m → 3 tiles stretched to 3.33 m.
    let m = derive("Lot --> split(x) { { ~3 : T }* }");
    let t = faces_of(&m, "T");
    assert_eq!(t.len(), 3);
    for f in t {
        assert_close!(f.area, 100.0 / 3.0);
    }
    // 1 m walls at both ends, the rest in ~2 m tiles: round(8 / 2) = 4 tiles of 2 m.
    let m = derive("Lot --> split(x) { 1 : W | { ~2 : T | 0.5 : G }* | 1 : W }");
    assert_eq!(faces_of(&m, "T").len(), round_half(8.0 / 2.5));
    assert_eq!(faces_of(&m, "W").len(), 2);
    assert_close!(area_of(&m, "G"), 0.5 * 10.0 * round_half(8.0 / 2.5) as f64);
    assert_close!(m.total_area(), 100.0);
    // An absolute-only repeat: round(10 / 3) = 3 copies, the last metre stays empty.
    let m = derive("Lot --> split(x) { { 3 : T }* }");
    assert_eq!(faces_of(&m, "T").len(), 3);
    assert_close!(m.total_area(), 90.0);
    // A repeat that would overshoot drops its last copy: round(10 / 4) = 3, only 2 fit.
    let m = derive("Lot --> split(x) { { 4 : T }* }");
    assert_eq!(faces_of(&m, "T").len(), 2);
    // At least one copy, even when the nominal size is far larger than the scope.
    let m = derive("Lot --> split(z) { { ~50 : T }* }");
    assert_eq!(faces_of(&m, "T").len(), 1);
    assert_close!(area_of(&m, "T"), 100.0);
}

fn round_half(x: f64) -> usize {
    x.round() as usize
}

#[test]
fn split_index_and_total_are_visible_to_parts() {
    let m = derive(
        "Lot --> split(x) { { ~1 : T }* }\n\
         T --> case split.index == split.total - 1 : Last else : Other",
    );
    assert_eq!(faces_of(&m, "Last").len(), 1);
    assert_eq!(faces_of(&m, "Other").len(), 9);
}

#[test]
fn comp_selectors_pick_faces_by_normal() {
    let m =
        derive("Lot --> extrude(20) comp(f) { front : F | back : B | left : L | right : R | top : T | bottom : Bo }");
    let expect = [("F", Vec3::Z), ("B", -Vec3::Z), ("L", -Vec3::X), ("R", Vec3::X), ("T", Vec3::Y), ("Bo", -Vec3::Y)];
    for (name, n) in expect {
        let f = faces_of(&m, name);
        assert_eq!(f.len(), 1, "{name}");
        assert!(f[0].normal.dot(n) > 0.999, "{name}: {:?}", f[0].normal);
    }
    // The front face lies on the lot's first edge (z = 0).
    assert!(faces_of(&m, "F")[0].polygon.iter().all(|v| v.z.abs() < 1e-5));
    let m = derive("Lot --> extrude(20) comp(f) { front : F | side : S | top : T }");
    assert_eq!((faces_of(&m, "F").len(), faces_of(&m, "S").len(), faces_of(&m, "T").len()), (1, 3, 1));
    let m = derive("Lot --> extrude(20) comp(f) { horizontal : H | vertical : V }");
    assert_eq!((faces_of(&m, "H").len(), faces_of(&m, "V").len()), (2, 4));
    // First match wins: `all` after `top` gets the other five.
    let m = derive("Lot --> extrude(20) comp(f) { top : T | all : A }");
    assert_eq!((faces_of(&m, "T").len(), faces_of(&m, "A").len()), (1, 5));
}

#[test]
fn comp_face_scopes_are_planar_with_x_along_the_bottom_edge() {
    // Split each side face into 2 m columns: a 10 m wide face gives 5 columns. `side` covers the
    // front too (as in CGA), so the front goes to the first of the two that names it.
    let m =
        derive("Lot --> extrude(6) comp(f) { side : split(x) { { 2 : C }* } | front : split(y) { 2 : G | ~1 : U } }");
    assert_eq!((faces_of(&m, "C").len(), faces_of(&m, "G").len()), (20, 0));
    let m =
        derive("Lot --> extrude(6) comp(f) { front : split(y) { 2 : G | ~1 : U } | side : split(x) { { 2 : C }* } }");
    assert_eq!(faces_of(&m, "C").len(), 15);
    assert_close!(area_of(&m, "G"), 20.0);
    assert_close!(area_of(&m, "U"), 40.0);
    // Ground stripe of the front is at the bottom.
    assert!(faces_of(&m, "G")[0].polygon.iter().all(|v| v.y <= 2.0 + 1e-5));
    assert_eq!(m.faces.iter().filter(|f| f.normal.dot(Vec3::Z) > 0.99).count(), 2);
}

#[test]
fn comp_index_and_total() {
    let m = derive("Lot --> extrude(3) comp(f) { all : F(comp.index, comp.total) }\nF(i, n) --> case i == n - 1 : Last else : Rest");
    assert_eq!(faces_of(&m, "Last").len() + faces_of(&m, "Rest").len(), 6);
    assert_eq!(faces_of(&m, "Last").len(), 1);
}

/// Axis-aligned bounds of a terminal's faces.
fn bounds_of(m: &Model, terminal: &str) -> (Vec3, Vec3) {
    let vs = faces_of(m, terminal).into_iter().flat_map(|f| f.polygon.iter().copied());
    vs.fold((Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY)), |(lo, hi), v| (lo.min(v), hi.max(v)))
}

#[test]
fn comp_edges_make_one_line_shape_per_edge() {
    // A box has 12 edges, 96 m of them; a 0.1 m bar on each: 0.4 m² per metre plus two 0.01 m² ends.
    let bar = "s('1, 0.1, 0.1) i(\"builtin:cube\")";
    let m = derive(&format!("Lot --> extrude(4) comp(e) {{ all : {bar} E }}"));
    assert_eq!(faces_of(&m, "E").len(), 72);
    assert_close!(area_of(&m, "E"), 0.4 * 96.0 + 12.0 * 0.02);
    // Corner edges have horizontal normals (vertical); the rings' normals are 45° up or down.
    let m = derive(&format!(
        "Lot --> extrude(4) comp(e) {{ vertical : {bar} V | horizontal : {bar} H | aslant : {bar} A | nutant : {bar} N }}"
    ));
    let counts: Vec<usize> = ["V", "H", "A", "N"].iter().map(|t| faces_of(&m, t).len() / 6).collect();
    assert_eq!(counts, vec![4, 0, 4, 4]);
    // x runs along the edge: the corner bars span the mass's height.
    let (lo, hi) = bounds_of(&m, "V");
    assert_close!(lo.y, 0.0);
    assert_close!(hi.y, 4.0);
    // comp.index/comp.total count edges; a leaf edge draws nothing.
    let m = derive("Lot --> extrude(4) comp(e) { all : E(comp.index, comp.total) }\nE(i, n) --> case i == n - 1 : Last else : s('1, 1, 1) primitiveCube() Rest");
    assert_eq!(faces_of(&m, "Last").len(), 0);
    assert_eq!(faces_of(&m, "Rest").len(), 66);
}

#[test]
fn comp_edges_of_a_lot_face_outwards() {
    // A lot's edges face away from it: y outwards, so a unit cube on the front (street) edge
    // lies in front of the lot, z = 0..1, along the whole 10 m edge.
    let cube = "s('1, 1, 1) i(\"builtin:cube\")";
    let m = derive(&format!(
        "Lot --> comp(e) {{ street.front : {cube} F | back : {cube} B | left : {cube} L | right : {cube} R | 0 : Z }}"
    ));
    let (lo, hi) = bounds_of(&m, "F");
    assert_close!(lo.z, 0.0);
    assert_close!(hi.z, 1.0);
    assert_close!(lo.x, 0.0);
    assert_close!(hi.x, 10.0);
    assert_close!(bounds_of(&m, "B").0.z, -11.0);
    assert_close!(bounds_of(&m, "L").0.x, -1.0);
    assert_close!(bounds_of(&m, "R").1.x, 11.0);
    for t in ["F", "B", "L", "R"] {
        assert_eq!(faces_of(&m, t).len(), 6, "{t}");
        assert_close!(area_of(&m, t), 4.0 * 10.0 + 2.0);
    }
    // `=` gathers the selected edges into one shape: the four edges' scope is the lot's outline.
    let m = derive("Lot --> comp(e) { all = s('1, '1, 1) i(\"builtin:cube\") All }");
    assert_eq!(faces_of(&m, "All").len(), 6);
}

#[test]
fn comp_edges_select_roof_edges() {
    // A hip roof on 20 × 10 m: four eaves (60 m), one ridge (10 m) at the top, four hips.
    let bar = "s('1, 0.1, 0.1) i(\"builtin:cube\")";
    let m = derive(&format!(
        "Lot --> s(20, 0, 10) roofHip(30) comp(e) {{ eave : {bar} E | ridge : {bar} R | hip : {bar} H | valley : {bar} V }}"
    ));
    let h = 5.0 * 30f64.to_radians().tan();
    let hip_len = (50.0 + h * h).sqrt();
    assert_eq!(faces_of(&m, "E").len(), 24);
    assert_close!(area_of(&m, "E"), 0.4 * 60.0 + 4.0 * 0.02);
    assert_eq!(faces_of(&m, "R").len(), 6);
    assert_close!(area_of(&m, "R"), 0.4 * 10.0 + 0.02);
    let (lo, hi) = bounds_of(&m, "R");
    assert_close!(lo.y, h);
    assert_close!(hi.x - lo.x, 10.0);
    assert_eq!(faces_of(&m, "H").len(), 24);
    assert_close!(area_of(&m, "H"), 4.0 * (0.4 * hip_len + 0.02));
    assert_eq!(faces_of(&m, "V").len(), 0);
    // Roof-edge selectors select no faces.
    let m = derive("Lot --> s(20, 0, 10) roofHip(30) comp(f) { ridge : R | eave : E | all : A }");
    assert_eq!((faces_of(&m, "R").len(), faces_of(&m, "E").len(), faces_of(&m, "A").len()), (0, 0, 5));
}

#[test]
fn setback_moves_the_selected_edges_inwards() {
    // The 10 × 10 lot's front (street) edge is at z = 0; adjacent strips meet on the diagonal.
    let m = derive("Lot --> setback(2) { street.front : F | left : L | remainder : R }");
    assert_close!(area_of(&m, "F"), 10.0 * 2.0 - 2.0);
    assert_close!(area_of(&m, "L"), 10.0 * 2.0 - 2.0);
    assert_close!(area_of(&m, "R"), 64.0);
    let (lo, hi) = bounds_of(&m, "F");
    assert_close!(lo.z, -2.0);
    assert_close!(hi.z, 0.0);
    assert_close!(hi.x - lo.x, 10.0);
    assert_close!(bounds_of(&m, "L").1.x, 2.0);
    let (lo, hi) = bounds_of(&m, "R");
    assert_close!(lo.x, 2.0);
    assert_close!(hi.z, -2.0);
    // `=` gathers the strips into one shape; `:` gives each strip a shape.
    let m = derive("Lot --> setback(3) { all = A | remainder : R }");
    assert_eq!(faces_of(&m, "A").len(), 4);
    assert_close!(area_of(&m, "A"), 100.0 - 16.0);
    assert_close!(bounds_of(&m, "R").0.x, 3.0);
    let m = derive("Lot --> setback(3) { all : A(comp.sel) | remainder = R }\nA(s) --> extrude(1) M");
    assert_eq!(faces_of(&m, "M").len(), 4 * 6);
    // Indices wrap around the edge count: 4 is the first edge, the front.
    let m = derive("Lot --> setback(1) { 4 : F | remainder : R }");
    assert_close!(area_of(&m, "F"), 10.0);
    assert_close!(bounds_of(&m, "F").0.z, -1.0);
    // Set back past the middle, the lot collapses into its first moved edge's strip.
    let m = derive("Lot --> setback(6) { front : F | back : B | remainder : R }");
    assert_eq!((area_of(&m, "F"), area_of(&m, "B"), area_of(&m, "R")), (100.0, 0.0, 0.0));
    // A distance of 0 sets nothing back.
    let m = derive("Lot --> setback(0) { front : F | remainder : R }");
    assert_eq!((faces_of(&m, "F").len(), area_of(&m, "R")), (0, 100.0));
    // On a wall, top and bottom are the edges facing up and down in the wall's plane.
    let m = derive("Lot --> extrude(5) comp(f) { front : setback(1) { top : T | bottom : Bo | remainder : R } }");
    assert_close!(area_of(&m, "T"), 10.0);
    assert_close!(area_of(&m, "Bo"), 10.0);
    assert_close!(area_of(&m, "R"), 10.0 * 3.0);
    assert_close!(bounds_of(&m, "T").0.y, 4.0);
}

fn roof_model(op: &str) -> Model {
    derive(&format!("Lot --> s(20, 0, 10) {op} comp(f) {{ bottom : Base | all : Roof }}"))
}

#[test]
fn roof_areas_match_analytic_formulas() {
    let (a, b) = (20.0f64, 10.0f64);
    let t30 = 30f64.to_radians();
    // Equal-pitch roofs cover footprint / cos(pitch).
    let hip = roof_model("roofHip(30)");
    assert_close!(area_of(&hip, "Roof"), a * b / t30.cos());
    assert_close!(area_of(&hip, "Base"), a * b);
    assert_close!(hip.aabb().max.y, b / 2.0 * t30.tan());
    let gable = roof_model("roofGable(30)");
    let h = b / 2.0 * t30.tan();
    assert_close!(area_of(&gable, "Roof"), a * b / t30.cos() + 2.0 * (b * h / 2.0));
    assert_close!(gable.aabb().max.y, h);
    let t20 = 20f64.to_radians();
    let shed = roof_model("roofShed(20)");
    let hs = b * t20.tan();
    assert_close!(area_of(&shed, "Roof"), a * b / t20.cos() + a * hs + 2.0 * (b * hs / 2.0));
    let pyr = derive("Lot --> roofPyramid(45) comp(f) { bottom : Base | all : Roof }");
    assert_close!(area_of(&pyr, "Roof"), 100.0 / 45f64.to_radians().cos());
    assert_close!(pyr.aabb().max.y, 5.0);
    for m in [&hip, &gable, &shed, &pyr] {
        assert!(area_vector(&m.faces.iter().collect::<Vec<_>>()).length() < 1e-2, "roof mass is not closed");
    }
}

#[test]
fn gable_and_hip_need_a_rectangle() {
    let r = rules("Lot --> offset(-1) { border : roofGable(30) R }");
    let e = r.derive(&r.default_values(), StartShape::RectS, 0, &Limits::default()).unwrap_err();
    assert!(e.to_string().contains("needs a single polygon"), "{e}");
}

#[test]
fn split_through_a_closed_mass_stays_closed() {
    let m = derive("Lot --> extrude(20) split(x) { 3 : A | ~1 : B }");
    let a = faces_of(&m, "A");
    assert_eq!(a.len(), 6);
    assert_close!(area_of(&m, "A"), 2.0 * (3.0 * 20.0 + 3.0 * 10.0 + 20.0 * 10.0));
    assert!(area_vector(&a).length() < 1e-3);
    assert!(area_vector(&faces_of(&m, "B")).length() < 1e-3);
    // Ten floors: every slab is capped top and bottom.
    let star = derive("Lot --> extrude(30) split(y) { { ~3 : Floor }* }");
    assert_eq!(faces_of(&star, "Floor").len(), 10 * 6);
    let floors = faces_of(&star, "Floor");
    assert!(area_vector(&floors).length() < 1e-2);
    assert_close!(area_of(&star, "Floor"), 10.0 * (2.0 * 100.0 + 4.0 * 30.0));
}

#[test]
fn offsets_inset_and_ring() {
    let m = derive("Lot --> offset(-1) { inside : I | border : B }");
    assert_close!(area_of(&m, "I"), 64.0);
    assert_close!(area_of(&m, "B"), 36.0);
    assert_eq!(faces_of(&m, "B").len(), 4);
    assert_eq!(faces_of(&m, "I").len(), 1);
    for f in &m.faces {
        assert!(f.normal.dot(Vec3::Y) > 0.999, "offset faces keep the lot's normal");
    }
    let m = derive("Lot --> offset(2) { inside : I | border : B }");
    assert_close!(area_of(&m, "I"), 196.0);
    assert_close!(area_of(&m, "B"), 96.0);
    // An inset past the middle leaves only border.
    let m = derive("Lot --> offset(-6) { inside : I | border : B }");
    assert_close!(area_of(&m, "B"), 100.0);
    assert_close!(area_of(&m, "I"), 0.0);
}

#[test]
fn inserted_primitives_fit_their_scope() {
    for prim in ["cube", "cylinder", "sphere", "cone"] {
        let m = derive(&format!("Lot --> t(1, 2, 1) s(4, 6, 2) i(\"{prim}\") P"));
        let b = m.aabb();
        assert!((b.min - Vec3::new(1.0, 2.0, -9.0)).length() < 1e-4, "{prim}: {b:?}");
        assert!((b.max - Vec3::new(5.0, 8.0, -7.0)).length() < 1e-4, "{prim}: {b:?}");
        assert!(area_vector(&m.faces.iter().collect::<Vec<_>>()).length() < 1e-3, "{prim} is not closed");
    }
    let cube = derive("Lot --> s(4, 6, 2) i(\"cube\") P");
    assert_close!(cube.total_area(), 2.0 * (4.0 * 6.0 + 4.0 * 2.0 + 6.0 * 2.0));
    // A zero scope size (the lot's height) keeps the cube's proportions.
    let m = derive("Lot --> i(\"cube\") P");
    assert_close!(m.aabb().size().y, 10.0);
}

#[test]
fn transforms_center_and_align() {
    let m = derive("Lot --> s(2, 2, 2) center(xz) i(\"cube\") P");
    let b = m.aabb();
    assert!((b.min - Vec3::new(4.0, 0.0, -6.0)).length() < 1e-4, "{b:?}");
    // A 90° turn about y: x now runs along world -z.
    let m = derive("Lot --> r(0, 90, 0) s(4, 1, 1) i(\"cube\") P");
    let s = m.aabb().size();
    assert!((s - Vec3::new(1.0, 1.0, 4.0)).length() < 1e-4, "{s:?}");
    let m = derive("Lot --> r(0, 30, 0) alignScopeToAxes(y) i(\"cube\") P");
    let s = m.aabb().size();
    assert!((s.x - s.z).abs() < 1e-3 && s.x > 10.0, "{s:?}");
    // Line start shapes gain width from s().
    let m = derive_with("Street --> s('1, 0, 12) Road", StartShape::LineM);
    assert_close!(m.total_area(), 30.0 * 12.0);
    let m = derive_with("C --> comp(f) { top : T | all : A }", StartShape::CubeS);
    assert_eq!((faces_of(&m, "T").len(), faces_of(&m, "A").len()), (1, 5));
    assert_close!(area_of(&m, "T"), 100.0);
    let m = derive_with("P --> s(2, 3, 4) i(\"cube\") Box", StartShape::Point);
    assert_close!(m.total_area(), 2.0 * (6.0 + 8.0 + 12.0));
}

#[test]
fn colours_push_pop_nil_and_stochastic_rules() {
    let m = derive("Lot --> color(\"#ff0000\") [ color(0, 0, 1) t(0, 5, 0) Blue ] Red\nNothing --> NIL");
    assert_eq!(faces_of(&m, "Red")[0].color, [1.0, 0.0, 0.0]);
    assert_eq!(faces_of(&m, "Blue")[0].color, [0.0, 0.0, 1.0]);
    assert_close!(faces_of(&m, "Blue")[0].polygon[0].y, 5.0);
    let m = derive("Lot --> split(x) { { ~0.1 : T }* }\nT --> 30% : A 20% : NIL else : B");
    let (a, b) = (faces_of(&m, "A").len(), faces_of(&m, "B").len());
    assert!(a + b < 100 && a > 10 && b > 30, "a {a} b {b}");
}

#[test]
fn parameters_can_be_set_sampled_and_checked() {
    let r = rules(
        "@Range(1, 40)\nattr floors = 8\n@Range(\"flat\", \"hip\")\nattr roof = \"hip\"\n@Range(2.5, 4)\nattr h = 3\nattr shown = true\nconst total = floors * h\n\
         Lot --> extrude(total) M",
    );
    assert_eq!(r.params().len(), 3);
    let mut v = r.default_values();
    assert_eq!(v.len(), 4);
    r.set_param(&mut v, "floors", "10").unwrap();
    assert!(r.set_param(&mut v, "floors", "ten").is_err());
    assert!(r.set_param(&mut v, "floors", "2.5").is_err());
    assert!(r.set_param(&mut v, "roof", "gable").is_err());
    assert!(r.set_param(&mut v, "nope", "1").is_err());
    assert!(r.set_param(&mut v, "total", "1").is_err(), "constants are not parameters");
    r.set_param(&mut v, "shown", "false").unwrap();
    let m = r.derive(&v, StartShape::RectS, 0, &Limits::default()).unwrap();
    assert_close!(m.aabb().max.y, 30.0);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for _ in 0..100 {
        let s = r.sample_values(&mut rng);
        let thumbgal::grammar::Value::Num(f) = s["floors"] else { panic!() };
        assert!(f.fract() == 0.0 && (1.0..=40.0).contains(&f));
        let thumbgal::grammar::Value::Num(h) = s["h"] else { panic!() };
        assert!((2.5..=4.0).contains(&h));
    }
}

// ---------------------------------------------------------------- determinism

fn rules_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("rules")
}

fn shipped() -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(rules_dir())
        .expect("rules/ exists")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "cga"))
        .collect();
    v.sort();
    v
}

fn shipped_rule(name: &str) -> RuleSet {
    let path = shipped().into_iter().find(|p| p.file_stem().is_some_and(|s| s == name)).expect("shipped rule set");
    RuleSet::load(&path).unwrap_or_else(|e| panic!("{e}"))
}

fn bits(m: &Model) -> Vec<u32> {
    let mut out = Vec::new();
    for f in &m.faces {
        out.extend(f.polygon.iter().flat_map(|v| v.to_array()).map(f32::to_bits));
        out.extend(f.normal.to_array().map(f32::to_bits));
        out.push(f.area.to_bits());
        out.push(f.terminal);
        out.extend(f.color.map(f32::to_bits));
    }
    out
}

#[test]
fn same_inputs_give_bit_identical_models() {
    let r = shipped_rule("petronas");
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let v = r.sample_values(&mut rng);
    let a = r.derive(&v, r.start_shapes()[0], 42, &Limits::default()).unwrap();
    let b = r.derive(&v, r.start_shapes()[0], 42, &Limits::default()).unwrap();
    assert_eq!(bits(&a), bits(&b));
    assert_eq!(a.terminals, b.terminals);
    let c = r.derive(&v, r.start_shapes()[0], 43, &Limits::default()).unwrap();
    assert!(!a.faces.is_empty() && !c.faces.is_empty());
}

#[test]
fn parallel_derivation_matches_on_one_and_two_threads() {
    let r = shipped_rule("philadelphia");
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let jobs: Vec<_> = (0..24u64)
        .map(|i| (r.sample_values(&mut rng), r.start_shapes()[i as usize % r.start_shapes().len()], i))
        .collect();
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| {
            jobs.par_iter()
                .map(|(v, s, seed)| bits(&r.derive(v, *s, *seed, &Limits::default()).unwrap()))
                .collect::<Vec<_>>()
        })
    };
    assert_eq!(run(1), run(2));
}

// ---------------------------------------------------------------- shipped rule sets

#[test]
fn every_shipped_rule_set_derives_default_and_50_samples() {
    let files = shipped();
    assert!(files.len() >= 6, "{files:?}");
    let out = tempfile::tempdir().unwrap();
    for path in files {
        let r = RuleSet::load(&path).unwrap_or_else(|e| panic!("{e}"));
        assert!(r.params().len() >= 3, "{}: too few @Range attributes", path.display());
        let limits = Limits::default();
        let default = r.derive(&r.default_values(), r.start_shapes()[0], 0, &limits).unwrap_or_else(|e| panic!("{e}"));
        default.validate().unwrap();
        assert!(default.faces.len() <= 40_000, "{}: {} faces", path.display(), default.faces.len());
        let glb = out.path().join(path.with_extension("glb").file_name().unwrap());
        thumbgal::model::gltf::write_glb(&default, &serde_json::json!({"terminals": default.terminals}), &glb).unwrap();
        assert!(std::fs::metadata(&glb).unwrap().len() > 100);
        let back = thumbgal::model::gltf::load(&glb).unwrap();
        assert_eq!(back.triangle_count(), default.triangle_count());
        let mut rng = ChaCha8Rng::seed_from_u64(2024);
        let mut distinct = std::collections::HashSet::new();
        for i in 0..50u64 {
            let v = r.sample_values(&mut rng);
            let start = r.start_shapes()[(i as usize) % r.start_shapes().len()];
            let m =
                r.derive(&v, start, i, &limits).unwrap_or_else(|e| panic!("{} sample {i} {v:?}: {e}", path.display()));
            m.validate().unwrap_or_else(|e| panic!("{} sample {i}: {e}", path.display()));
            assert!(m.faces.len() < limits.max_faces);
            distinct.insert((m.faces.len(), (m.total_area() * 10.0) as u64));
        }
        assert!(distinct.len() >= 25, "{}: only {} distinct samples", path.display(), distinct.len());
    }
}

// ---------------------------------------------------------------- bad input

/// 1-based line and column of the first occurrence of `needle`.
fn pos(src: &str, needle: &str) -> (usize, usize) {
    let at = src.find(needle).unwrap_or_else(|| panic!("{needle} not in source"));
    let before = &src[..at];
    (before.matches('\n').count() + 1, at - before.rfind('\n').map_or(0, |i| i + 1) + 1)
}

fn parse_err(src: &str) -> GrammarError {
    match RuleSet::parse(src, "bad.cga", Path::new(".")) {
        Ok(_) => panic!("expected an error for:\n{src}"),
        Err(e) => e,
    }
}

fn derive_err_in(src: &str, dir: &Path) -> GrammarError {
    let r = RuleSet::parse(src, "bad.cga", dir).unwrap_or_else(|e| panic!("{e}"));
    match r.derive(&r.default_values(), StartShape::RectS, 0, &Limits::default()) {
        Ok(_) => panic!("expected a derivation error for:\n{src}"),
        Err(e) => e,
    }
}

fn derive_err(src: &str) -> GrammarError {
    derive_err_in(src, Path::new("."))
}

fn assert_at(e: &GrammarError, src: &str, needle: &str, what: &str) {
    let (line, col) = pos(src, needle);
    let locs = e.locations();
    assert!(!locs.is_empty(), "{e}");
    assert_eq!((locs[0].line, locs[0].column), (line, col), "wrong location for {what}:\n{e}");
    let text = e.to_string();
    assert!(text.starts_with(&format!("bad.cga:{line}:{col}: error: ")), "{text}");
    assert!(text.contains(what), "message should mention {what:?}:\n{text}");
    assert!(text.contains('^'), "no caret:\n{text}");
}

#[test]
fn syntax_errors_point_at_the_token() {
    let src = "attr h = 10\nLot --> extrude(h Mass\n";
    let e = parse_err(src);
    assert_at(&e, src, "Mass", "expected `)`");
    let src = "attr = 3\nLot --> X";
    assert_at(&parse_err(src), src, "= 3", "expected a name");
    let src = "Lot --> split(x) { 1 : A | 2 B }";
    assert_at(&parse_err(src), src, "B }", "expected `:`");
    let src = "Lot --> extrude(3) $ A";
    assert_at(&parse_err(src), src, "$", "unexpected character");
    let src = "@Range(5, 1)\nattr a = 3\nLot --> X";
    assert_at(&parse_err(src), src, "@Range", "minimum above its maximum");
    let src = "Lot --> T\nT --> 30% : A";
    let e = parse_err(src);
    assert_eq!((e.locations()[0].line, e.locations()[0].column), (2, 14), "{e}");
    assert!(e.to_string().contains("expected `else`"), "{e}");
}

#[test]
fn several_syntax_errors_are_reported_at_once() {
    let src = "Lot --> extrude(3 A\nattr = 5\nB --> split(q) { 1 : C }\nGood --> X\n";
    let e = parse_err(src);
    let locs = e.locations();
    assert_eq!(locs.len(), 3, "{e}");
    assert_eq!((locs[0].line, locs[1].line, locs[2].line), (1, 2, 3), "{e}");
}

#[test]
fn undefined_rules_are_leaves_and_unknown_names_errors() {
    // As in CityEngine, an undefined rule is a leaf shape, with arguments too; a note says so.
    let r = rules("Lot --> extrude(3) Window(2)");
    assert!(r.notes().iter().any(|n| n.contains("undefined rule `Window` with 1 argument(s)")), "{:?}", r.notes());
    assert!(close(area_of(&derive_default(&r).unwrap(), "Window"), 2.0 * 900.0 + 4.0 * 30.0 * 3.0));
    let src = "attr a = 1\nLot --> extrude(height * a) M";
    assert_at(&parse_err(src), src, "height", "unknown attribute or name `height`");
    let src = "Lot --> extrude(frobnicate(2)) M";
    assert_at(&parse_err(src), src, "frobnicate", "unknown function");
}

#[test]
fn wrong_argument_counts() {
    let src = "Lot --> extrude(3, 4, 5) M";
    assert_at(&parse_err(src), src, "extrude", "wrong argument count");
    let src = "Lot --> M(1)\nM(a, b) --> X";
    assert_at(&parse_err(src), src, "M(1)", "wrong argument count");
    let src = "Lot --> extrude(min(3)) M";
    assert_at(&parse_err(src), src, "min(3)", "wrong argument count");
}

/// CityEngine's default inf/nan handling ("replace with zero"): a division by zero, an overflow
/// or `sqrt(-1)` is NaN, which passes through arithmetic, and an operation that needs a number
/// reads it as 0, with a warning at the expression that carries it.
#[test]
fn division_by_zero_and_nan_read_as_zero_with_a_warning_at_the_expression() {
    let height = |src: &str| {
        let r = rules(src);
        let m = r.derive(&r.default_values(), StartShape::RectS, 0, &Limits::default()).unwrap();
        (m.aabb().max.y as f64, r.warnings())
    };
    let (h, warnings) = height("attr z = 0\nLot --> extrude(10 / z + 1) M");
    assert_eq!(h, 0.0);
    assert_eq!(warnings.len(), 1, "{warnings:?}");
    assert!(warnings[0].starts_with("test.cga:2:17: warning: this is not a number (NaN"), "{warnings:?}");
    for src in
        ["Lot --> M(0)\nM(d) --> extrude(4 % d) X", "Lot --> extrude(sqrt(0 - 1)) M", "Lot --> extrude(exp(1000)) M"]
    {
        assert_eq!(height(src).0, 0.0, "{src}");
    }
    let r = rules("attr a = 1 / 0\nattr nan = isnan(a)\nattr inf = isinf(a)\nLot --> X");
    assert_eq!([&r.default_values()["nan"], &r.default_values()["inf"]].map(|v| v.to_string()), ["true", "false"]);
    // A shape of 100,000 parts that each read the NaN locates the warning once.
    let (_, warnings) = height("attr z = 0\nLot --> split(x) { 0.0001 : P }*\nP --> extrude(1 / z) X");
    assert_eq!(warnings.len(), 1, "{warnings:?}");
}

#[test]
fn infinite_recursion_hits_the_depth_limit() {
    let src = "Lot --> A\nA --> t(0, 1, 0) B\nB --> A";
    // Depth 257 is reached by a `B` (Lot is depth 1, every A even, every B odd), created in A.
    assert_at(&derive_err(src), src, "B\n", "depth limit of 256");
}

#[test]
fn shape_explosion_hits_the_shape_limit() {
    let src = "Lot --> split(x) { { ~0.001 : A }* }\nA --> split(z) { { ~0.001 : B }* }";
    let e = derive_err(src);
    assert_at(&e, src, "B }", "limit of 1000000 shapes");
}

#[test]
fn face_limit_is_enforced() {
    let r = rules("Lot --> split(x) { { ~0.1 : A }* }");
    let e = r
        .derive(&r.default_values(), StartShape::RectS, 0, &Limits { max_faces: 50, ..Limits::default() })
        .unwrap_err();
    assert!(e.to_string().contains("limit of 50 faces"), "{e}");
}

#[test]
fn assets_must_stay_in_the_rule_folder_and_exist() {
    let dir = tempfile::tempdir().unwrap();
    let src = "Lot --> i(\"../secret.glb\") X";
    assert_at(&derive_err_in(src, dir.path()), src, "i(", "leaves the workspace");
    // Missing assets (and CityEngine workspace paths) insert nothing, with one warning each.
    let r =
        RuleSet::parse("Lot --> i(\"/etc/passwd\") X\nX --> i(\"assets/missing.glb\") Y", "w.cga", dir.path()).unwrap();
    let m = r.derive(&r.default_values(), StartShape::RectS, 0, &Limits::default()).unwrap();
    assert!(m.faces.is_empty());
    let w = r.warnings();
    assert_eq!(w.len(), 2, "{w:?}");
    assert!(
        w.iter().any(|m| m.contains("cannot open asset \"/etc/passwd\""))
            && w.iter().any(|m| m.contains("cannot open asset \"assets/missing.glb\"")),
        "{w:?}"
    );
    // A real asset next to the rules loads and fits the scope.
    let asset = Model::new().with_box(Vec3::ZERO, Vec3::new(1.0, 2.0, 1.0), "a", [1.0, 1.0, 1.0]);
    thumbgal::model::gltf::write_glb(&asset, &serde_json::json!({}), &dir.path().join("box.glb")).unwrap();
    let r = RuleSet::parse("Lot --> s(3, 0, 3) i(\"box.glb\") X", "ok.cga", dir.path()).unwrap();
    let m = r.derive(&r.default_values(), StartShape::RectS, 0, &Limits::default()).unwrap();
    let s = m.aabb().size();
    assert!((s - Vec3::new(3.0, 6.0, 3.0)).length() < 1e-3, "{s:?}");
}

// The exit codes are the command line's, built with the `gpu` feature.
#[cfg(feature = "gpu")]
#[test]
fn derive_command_exits_2_on_bad_rules() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.cga");
    std::fs::write(&path, "Lot --> extrude(\"tall\") M\n").unwrap();
    let args = thumbgal::cli::derive::DeriveArgs {
        rules: path.clone(),
        derivation: thumbgal::cli::DerivationArgs {
            params: vec![],
            start: None,
            seed: 0,
            rule_file: Default::default(),
        },
        output: None,
        stats: true,
        json: true,
        list_params: false,
    };
    let e = thumbgal::cli::derive::run(&args).unwrap_err();
    assert_eq!(thumbgal::cli::exit_code(&e), 2);
    assert!(e.to_string().contains(":1:17: error: "), "{e}");
    let missing = thumbgal::cli::derive::DeriveArgs { rules: dir.path().join("nope.cga"), ..args.clone() };
    assert_eq!(thumbgal::cli::exit_code(&thumbgal::cli::derive::run(&missing).unwrap_err()), 2);
    std::fs::write(&path, "Lot --> extrude(1) M\n").unwrap();
    let bad_param = thumbgal::cli::derive::DeriveArgs {
        derivation: thumbgal::cli::DerivationArgs {
            params: vec!["nope=1".into()],
            start: None,
            seed: 0,
            rule_file: Default::default(),
        },
        ..args.clone()
    };
    assert_eq!(thumbgal::cli::exit_code(&thumbgal::cli::derive::run(&bad_param).unwrap_err()), 2);
    let out = dir.path().join("m.glb");
    let ok = thumbgal::cli::derive::DeriveArgs { output: Some(out.clone()), ..args };
    thumbgal::cli::derive::run(&ok).unwrap();
    assert!(out.is_file());
}

#[test]
fn deep_nesting_is_an_error_not_a_stack_overflow() {
    for src in [
        format!("A --> extrude({}1{}) M", "(".repeat(100_000), ")".repeat(100_000)),
        format!("A --> extrude({}1) M", "-".repeat(100_000)),
        format!("A --> {}X{}", "[ ".repeat(100_000), " ]".repeat(100_000)),
        format!("A --> {}X{}", "case true : ".repeat(50_000), " else : Y".repeat(50_000)),
        format!("A --> split(x) {{ {}1 : X{} }}", "1 : split(x) { ".repeat(50_000), " }".repeat(50_000)),
    ] {
        let e = parse_err(&src);
        assert!(e.to_string().contains("nested too deeply"), "{}", &e.to_string()[..200.min(e.to_string().len())]);
    }
}

#[test]
fn mangled_rule_files_never_panic() {
    let base = std::fs::read_to_string(shipped().into_iter().next().unwrap()).unwrap();
    let bytes = base.as_bytes();
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    use rand::Rng;
    for _ in 0..300 {
        let mut b = bytes.to_vec();
        for _ in 0..rng.gen_range(1..6) {
            let i = rng.gen_range(0..b.len());
            match rng.gen_range(0..3) {
                0 => {
                    let table = b"(){}[]|:~'%*-+/\"#0a .,=\n@";
                    b[i] = table[rng.gen_range(0..table.len())];
                }
                1 => {
                    b.remove(i);
                }
                _ => b.insert(i, b[rng.gen_range(0..b.len())]),
            }
        }
        let src = String::from_utf8_lossy(&b);
        if let Ok(r) = RuleSet::parse(&src, "m.cga", Path::new(".")) {
            let limits = Limits { max_depth: 64, max_shapes: 20_000, max_faces: 50_000, ..Limits::default() };
            let _ = r.derive(&r.default_values(), r.start_shapes()[0], 0, &limits);
        }
    }
}

fn corpus_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/cga")
}

fn cga_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let mut entries: Vec<PathBuf> = std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().path()).collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            cga_files(&p, out);
        } else if p.extension().is_some_and(|e| e == "cga") {
            out.push(p);
        }
    }
}

fn derive_default(r: &RuleSet) -> Result<Model, GrammarError> {
    r.derive(&r.default_values(), r.start_shapes()[0], 0, &Limits::default())
}

/// The committed corpus (tests/cga/own, CityEngine CGA written for these tests): every file
/// derives a non-empty default model, twice the same.
#[test]
fn own_cga_corpus_derives() {
    let mut files = Vec::new();
    cga_files(&corpus_dir().join("own"), &mut files);
    assert!(files.len() >= 6, "tests/cga/own holds {} rule files", files.len());
    for f in &files {
        let r = RuleSet::load(f).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
        let a = derive_default(&r).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
        assert!(!a.faces.is_empty(), "{} derived no faces", f.display());
        assert_eq!(a, derive_default(&r).unwrap(), "{} is not deterministic", f.display());
    }
}

fn own(name: &str) -> RuleSet {
    RuleSet::load(&corpus_dir().join("own").join(name)).unwrap()
}

#[test]
fn imported_attributes_propagate_unless_protected_or_set() {
    let r = own("city.cga");
    let values = r.default_values();
    // structure.cga's `height` takes city.cga's: no `st.height` of its own.
    assert!(!values.contains_key("st.height"));
    // facade.cga's is protected by `()`: it keeps its own value.
    assert_eq!(values.get("fa.height"), Some(&thumbgal::grammar::Value::Num(3.0)));
    // `depth = height / 10` makes st.depth a constant of city.cga, not a parameter.
    assert!(!values.contains_key("st.depth"));
    let params: Vec<&str> = r.params().iter().map(|p| p.name.as_str()).collect();
    assert_eq!(params, ["height", "st.overhang", "fa.floorH", "fa.windowKind"]);
    // Four 30 m facades of city.cga's 20 m, each through st.Facade (replacing structure.cga's).
    let m = derive_default(&r).unwrap();
    assert!(close(area_of(&m, "Plaster") + area_of(&m, "Glass"), 4.0 * 30.0 * 20.0));
    assert_eq!(area_of(&m, "Wall"), 0.0);
    let mut values = r.default_values();
    r.set_param(&mut values, "height", "10").unwrap();
    let m = r.derive(&values, StartShape::RectM, 0, &Limits::default()).unwrap();
    assert!(close(area_of(&m, "Plaster") + area_of(&m, "Glass"), 4.0 * 30.0 * 10.0));
}

#[test]
fn import_without_prefix_merges_and_the_importing_file_wins() {
    let r = own("merged.cga");
    assert_eq!(r.params().len(), 1, "palette.cga's `accent` is merged into merged.cga's");
    let m = derive_default(&r).unwrap();
    let wall = faces_of(&m, "Wall");
    assert!(!wall.is_empty());
    let blue = [0x22 as f32 / 255.0, 0x44 as f32 / 255.0, 0xaa as f32 / 255.0];
    assert!(wall.iter().all(|f| f.color.iter().zip(blue).all(|(a, b)| (a - b).abs() < 1e-4)));
    // palette.cga's `paint` and `Base` are visible without a prefix: a 1 m plinth on all four
    // 30 m sides (`side` covers the front).
    assert!(close(area_of(&m, "Plinth"), 4.0 * 30.0));
}

fn import_error(files: &[(&str, &str)]) -> String {
    let dir = tempfile::tempdir().unwrap();
    for (name, text) in files {
        std::fs::write(dir.path().join(name), text).unwrap();
    }
    match RuleSet::load(&dir.path().join(files[0].0)) {
        Ok(_) => panic!("{} loaded", files[0].0),
        Err(e) => e.to_string().replace(&dir.path().display().to_string(), "DIR"),
    }
}

#[test]
fn import_errors_name_the_file_and_point_into_it() {
    let e = import_error(&[("main.cga", "import x : \"nope.cga\"\nLot --> X")]);
    assert!(e.contains("main.cga:1:1") && e.contains("cannot import \"nope.cga\""), "{e}");
    let e = import_error(&[("a.cga", "import b : \"b.cga\"\nA --> b.B"), ("b.cga", "import a : \"a.cga\"\nB --> X")]);
    assert!(e.contains("DIR/b.cga:1:1") && e.contains("import cycle"), "{e}");
    let e = import_error(&[("a.cga", "import b : \"b.cga\"\nA --> b.B"), ("b.cga", "\nB --> extrude(nope) X")]);
    assert!(e.contains("DIR/b.cga:2:15") && e.contains("unknown attribute or name `nope`"), "{e}");
    let e = import_error(&[("a.cga", "import b : \"b.cga\"\nA --> b.B(1)"), ("b.cga", "B --> X")]);
    assert!(e.contains("a.cga:2:7"), "{e}");
}

/// Derives the public rule files of tests/cga/SOURCES that `tests/cga/fetch` has downloaded
/// (they are not committed: their repositories state no licence) and checks the outcome the list
/// expects: `derives`, or `fails: TEXT` with TEXT in the error.
#[test]
fn public_cga_corpus() {
    let dir = corpus_dir();
    let sources = std::fs::read_to_string(dir.join("SOURCES")).unwrap();
    let (mut derived, mut present, mut listed, mut wrong) = (0, 0, 0, Vec::new());
    let mut committed_present = 0;
    for line in sources.lines().filter(|l| !l.starts_with('#') && !l.trim().is_empty()) {
        let cols: Vec<&str> = line.split('\t').collect();
        assert_eq!(cols.len(), 6, "bad SOURCES line: {line}");
        let (repo, path, expect) = (cols[0], cols[1], cols[5]);
        assert!(expect == "derives" || expect.starts_with("fails: "), "bad expectation: {line}");
        listed += 1;
        // Files whose licence allows copying are committed under public/ (CI runs them); the
        // others are fetched into files/ by tests/cga/fetch.
        let committed = cols[3] != "none stated";
        let file = dir.join(if committed { "public" } else { "files" }).join(repo).join(path);
        if !file.is_file() {
            assert!(!committed, "{repo}/{path} is listed as committed but tests/cga/public lacks it");
            continue;
        }
        present += 1;
        committed_present += usize::from(committed);
        // A model without faces (a library whose first rule is `NIL`) does not count as derived;
        // `thumbgal derive` refuses it with this message too.
        let outcome = match RuleSet::load(&file).and_then(|r| derive_default(&r)) {
            Ok(m) if m.faces.is_empty() => Err("the derivation produced no faces".to_owned()),
            Ok(m) => Ok(m.faces.len()),
            Err(e) => Err(e.to_string()),
        };
        let ok = match (&outcome, expect.strip_prefix("fails: ")) {
            (Ok(_), None) => {
                derived += 1;
                true
            }
            (Err(e), Some(text)) => e.contains(text),
            _ => false,
        };
        if !ok {
            let got = match &outcome {
                Ok(faces) => format!("derived {faces} faces"),
                Err(e) => e.clone(),
            };
            wrong.push(format!("{repo}/{path}: expected {expect}, got:\n{got}"));
        }
    }
    println!(
        "{present} of {listed} public files present ({committed_present} committed; tests/cga/fetch downloads the others); {derived} of {present} derive"
    );
    assert!(committed_present >= 30, "only {committed_present} committed public files");
    assert!(wrong.is_empty(), "{}", wrong.join("\n\n"));
}

#[test]
fn split_area_cuts_where_the_parts_have_their_areas() {
    // RectS is 10 × 10: areas in m², relative sizes of the whole area.
    let m = derive("Lot --> splitArea(x) { '0.5 : A | ~1 : B }");
    assert_close!(area_of(&m, "A"), 50.0);
    assert_close!(area_of(&m, "B"), 50.0);
    let m = derive("Lot --> splitArea(x) { 20 : A | { ~10 : B }* }");
    assert_close!(area_of(&m, "A"), 20.0);
    assert_eq!(faces_of(&m, "B").len(), 8);
    // On an L (two strips), equal halves of the area.
    let m = derive("Lot --> shapeL(4, 4) { shape : splitArea(z) { '0.5 : A | ~1 : B } | remainder : NIL }");
    assert_close!(area_of(&m, "A"), area_of(&m, "B"));
}

#[test]
fn a_negative_size_extends_the_scope_the_other_way() {
    let m = derive("Lot --> s('1, 3, -2) i(\"builtin:cube\") B.");
    let zs: Vec<f32> = faces_of(&m, "B").iter().flat_map(|f| f.polygon.iter().map(|v| v.z)).collect();
    let (lo, hi) = zs.iter().fold((f32::MAX, f32::MIN), |(lo, hi), &z| (lo.min(z), hi.max(z)));
    // RectS's scope starts at z = -10 and spans 10 m towards +z; -2 spans from -12 to -10.
    assert!((lo + 12.0).abs() < 1e-4 && (hi + 10.0).abs() < 1e-4, "{lo} {hi}");
}

#[test]
fn comp_fe_gives_every_edge_of_every_face() {
    let beam = "s('1, 0.1, 0.1) i(\"builtin:cube\")";
    // A box: 6 faces × 4 edges, where `comp(e)` gives each of its 12 edges once.
    let m = derive(&format!("Lot --> extrude(3) comp(fe) {{ all : {beam} E. }}"));
    assert_eq!(faces_of(&m, "E").len(), 24 * 6);
    let m = derive(&format!("Lot --> extrude(3) comp(e) {{ all : {beam} E. }}"));
    assert_eq!(faces_of(&m, "E").len(), 12 * 6);
    // A lot's edges face outwards in its plane: one front (street) edge, 10 m long.
    let m = derive(&format!("Lot --> comp(fe) {{ front : {beam} F. | side : {beam} S. }}"));
    assert_eq!((faces_of(&m, "F").len(), faces_of(&m, "S").len()), (6, 18));
    assert_close!(area_of(&m, "F"), 2.0 * (10.0 * 0.1 * 2.0 + 0.1 * 0.1));
}

#[test]
fn comp_v_gives_each_vertex_once() {
    let ball = "s(0.2, 0.2, 0.2) center(xyz) i(\"builtin:cube\")";
    // A box's 8 corners; the lot's 4, whose normal is up.
    let m = derive(&format!("Lot --> extrude(3) comp(v) {{ all : {ball} V. }}"));
    assert_eq!(faces_of(&m, "V").len(), 8 * 6);
    let m = derive(&format!("Lot --> comp(v) {{ top : {ball} T. | all : {ball} A. }}"));
    assert_eq!((faces_of(&m, "T").len(), faces_of(&m, "A").len()), (4 * 6, 0));
    // The comp function counts them too.
    let r = rules("attr n = size(comp(v) { all : 1 })\nLot --> X");
    assert_eq!(r.default_values()["n"], thumbgal::grammar::Value::Num(4.0));
}

#[test]
fn shape_l_u_o_are_strips_along_the_named_edges() {
    // RectS is 10 × 10 with its front (street) edge first.
    let m = derive("Lot --> shapeL(3, 4) { shape : L | remainder : R }");
    assert_eq!(faces_of(&m, "R").len(), 1);
    assert_close!(area_of(&m, "L"), 3.0 * 10.0 + 4.0 * 7.0);
    assert_close!(area_of(&m, "R"), 7.0 * 6.0);
    let m = derive("Lot --> shapeU(1, 2, 3) { shape = U | remainder = R }");
    assert_close!(area_of(&m, "R"), (10.0 - 2.0 - 3.0) * 9.0);
    let m = derive("Lot --> shapeO(1, 2, 3, 4) { shape : O | remainder : R }");
    assert_close!(area_of(&m, "R"), (10.0 - 2.0 - 4.0) * (10.0 - 1.0 - 3.0));
    assert_close!(area_of(&m, "O") + area_of(&m, "R"), 100.0);
    // The L lies along the front (z = 0 side of the lot) and the left (x = 0) edges.
    let m = derive("Lot --> shapeL(1, 1) { shape : L | remainder : NIL }");
    assert!(faces_of(&m, "L").iter().flat_map(|f| &f.polygon).all(|v| v.z > -1.0 - 1e-4 || v.x < 1.0 + 1e-4));
    let src = "Lot --> shapeL(1, 1) { rest : A }";
    assert_at(&parse_err(src), src, "rest", "unknown `shapeL` selector `rest`");
}

#[test]
fn unsupported_cga_operations_are_located_errors_where_a_derivation_reaches_them() {
    for (op, what, at) in [
        ("extrude(3) comp(fv) { all : V }", "`comp(fv)`", "comp"),
        ("setbackPerimeter(2) { all : A }", "`setbackPerimeter`", "setbackPerimeter"),
    ] {
        // Reached: the derivation stops at the operation, located in the file.
        let src = format!("Lot --> case scope.sx > 1 : {op}\n  else : Plain");
        let r = RuleSet::parse(&src, "u.cga", Path::new(".")).unwrap();
        let e = r.derive(&r.default_values(), StartShape::RectS, 0, &Limits::default()).unwrap_err().to_string();
        let column = src.find(at).unwrap() + 1;
        assert!(e.starts_with(&format!("u.cga:1:{column}: error: ")), "{e}");
        assert!(e.contains(what) && e.contains("this engine does not"), "{e}");
        // Not reached (a branch this lot never takes): the file loads and derives.
        let src = format!("Lot --> case scope.sx > 1000 : {op}\n  else : Plain");
        let r = RuleSet::parse(&src, "u.cga", Path::new(".")).unwrap();
        let m = r.derive(&r.default_values(), StartShape::RectS, 0, &Limits::default()).unwrap();
        assert!(close(area_of(&m, "Plain"), 100.0), "{op}");
    }
}

// ---------------------------------------------------------------- CityEngine operations

#[test]
fn inner_rectangle_takes_the_largest_rectangle_of_each_face_and_keeps_the_rest() {
    // A 2 m border ring of a 10 m lot: four trapezoids (10 m outside, 6 m inside), each holding a
    // 6 x 2 rectangle and two 2 x 2 half-squares.
    let src = "Lot --> s(10, 0, 10) offset(-2, border) innerRectangle(scope) { shape : R | remainder : Rest }";
    let m = derive(src);
    assert_close!(area_of(&m, "R"), 4.0 * 12.0);
    assert_close!(area_of(&m, "Rest"), 4.0 * 4.0);
    assert_eq!(faces_of(&m, "R").len(), 4);
    // `=` makes one shape of all rectangles; `edge` alignment finds the same ones here.
    let m = derive("Lot --> s(10, 0, 10) offset(-2, border) innerRectangle(edge) { shape = One | remainder = NIL }\nOne --> case geometry.nFaces == 4 : Four else : Other");
    assert_close!(area_of(&m, "Four"), 48.0);
    // The deprecated `innerRect` keeps the rectangle only.
    assert_close!(area_of(&derive("Lot --> innerRect R"), "R"), 100.0);
}

#[test]
fn street_world_and_object_selectors_use_the_initial_shapes_frame() {
    // The lot's first edge (its +z side) faces the street.
    let src = "Lot --> extrude(10) comp(f) { street.front : F | street.back : B | street.left : L | street.right : R | world.up : T | world.down : D }";
    let m = derive(src);
    for (t, area, n) in [("F", 100.0, Vec3::Z), ("B", 100.0, -Vec3::Z), ("L", 100.0, -Vec3::X), ("R", 100.0, Vec3::X)] {
        assert_close!(area_of(&m, t), area);
        assert!(faces_of(&m, t).iter().all(|f| f.normal.dot(n) > 0.99), "{t}");
    }
    assert_close!(area_of(&m, "T") + area_of(&m, "D"), 200.0);
    // Turned a quarter about y, the local `front` follows the mass; `street.front` stays +z.
    let m = derive("Lot --> extrude(10) r(scopeCenter, 0, 90, 0) comp(f) { street.front : S | front : F }");
    assert!(faces_of(&m, "S").iter().all(|f| f.normal.dot(Vec3::Z) > 0.99));
    assert!(faces_of(&m, "F").iter().all(|f| f.normal.dot(Vec3::X).abs() > 0.99));
}

#[test]
fn comp_parts_combine_name_their_selector_and_take_expressions() {
    let m = derive("Lot --> extrude(10) comp(f) { vertical = S }\nS --> case geometry.nFaces == 4 : Four else : Other");
    assert_close!(area_of(&m, "Four"), 400.0);
    let m = derive("Lot --> extrude(10) comp(f) { top : F | vertical : F }\nF --> case comp.sel == \"vertical\" : Wall else : Roof");
    assert_close!(area_of(&m, "Wall"), 400.0);
    assert_close!(area_of(&m, "Roof"), 100.0);
    let m = derive("attr first = 2\nLot --> extrude(10) comp(f) { first + 1 : One }");
    assert_eq!(faces_of(&m, "One").len(), 1);
    // Border faces have an edge no other face shares: all of an open lot, none of a closed mass.
    let m = derive("Lot --> extrude(10) comp(f) { border : B | inside : I }");
    assert_close!(area_of(&m, "I"), 600.0);
    assert_close!(area_of(&derive("Lot --> comp(f) { border : B | inside : I }"), "B"), 100.0);
}

#[test]
fn extruding_a_mass_or_a_ring_extrudes_face_by_face() {
    // Each of the cube's six 2 x 2 faces grows a 1 m prism along its own normal.
    let m = derive("Lot --> primitiveCube(2, 2, 2) extrude(1) X");
    assert_eq!(m.faces.len(), 36);
    assert_close!(m.total_area(), 6.0 * (2.0 * 4.0 + 4.0 * 2.0));
    assert!(area_vector(&faces_of(&m, "X")).length() < 1e-3);
    let m = derive("Lot --> primitiveCube(2, 2, 2) offset(-0.5, border) extrude(0.1) X");
    assert!(!m.faces.is_empty());
}

#[test]
fn split_groups_without_a_star_take_their_place_once() {
    let m = derive("Lot --> split(x) { 2 : A | { 3 : B | 1 : C } | ~1 : D }");
    for (t, a) in [("A", 20.0), ("B", 30.0), ("C", 10.0), ("D", 40.0)] {
        assert_close!(area_of(&m, t), a);
    }
}

#[test]
fn colour_conversions_volume_and_builtin_assets_follow_cga() {
    let m = derive("Lot --> color(colorHSVToHex(90, 0.5, 0.5)) X");
    let want = [0x60 as f32 / 255.0, 0x80 as f32 / 255.0, 0x40 as f32 / 255.0];
    assert!(m.faces[0].color.iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-4), "{:?}", m.faces[0].color);
    let m = derive("Lot --> color(colorRGBToHex(1, 0, 0)) Check\nCheck --> case abs(colorHexToH(\"#00ff00\") - 120) < 1e-9 : Green else : No");
    assert_close!(area_of(&m, "Green"), 100.0);
    let m =
        derive("Lot --> s(2, 0, 3) extrude(4) Check\nCheck --> case abs(geometry.volume - 24) < 1e-9 : V else : No");
    assert_close!(area_of(&m, "V"), 2.0 * 6.0 + 2.0 * 8.0 + 2.0 * 12.0);
    assert_eq!(derive("Lot --> s(1, 1, 1) i(\"builtin:cube\") C").faces.len(), 6);
    // A leaf may be named like an operation.
    assert_close!(area_of(&derive("Lot --> r."), "r"), 100.0);
}

#[test]
fn rule_files_in_a_legacy_8_bit_encoding_are_read_as_windows_1252() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("latin1.cga");
    std::fs::write(&path, b"// Gel\xe4nder \x80\nattr name = \"B\xe4r\"\nLot --> X\n").unwrap();
    let r = RuleSet::load(&path).unwrap();
    assert_eq!(r.default_values().get("name"), Some(&thumbgal::grammar::Value::Str("B\u{e4}r".into())));
    assert!(r.notes().iter().any(|n| n.contains("latin1.cga:1:1: note: the file is not UTF-8")), "{:?}", r.notes());
    assert!(!derive_default(&r).unwrap().faces.is_empty());
}

#[test]
fn imports_and_assets_resolve_from_their_own_file_and_stay_in_the_main_files_tree() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("project");
    std::fs::create_dir_all(root.join("lib/deep")).unwrap();
    let asset = Model::new().with_box(Vec3::ZERO, Vec3::ONE, "a", [1.0, 1.0, 1.0]);
    thumbgal::model::gltf::write_glb(&asset, &serde_json::json!({}), &root.join("lib/box.glb")).unwrap();
    // lib/part.cga inserts lib/box.glb by a path relative to itself, as CityEngine resolves it.
    std::fs::write(root.join("lib/part.cga"), "Part --> s(2, 2, 2) i(\"box.glb\") Box\n").unwrap();
    std::fs::write(root.join("main.cga"), "import p : \"lib/part.cga\"\nLot --> p.Part\n").unwrap();
    let m = derive_default(&RuleSet::load(&root.join("main.cga")).unwrap()).unwrap();
    assert_close!(area_of(&m, "Box"), 24.0);
    // A workspace path (`/lib/...`) is tried from the importing file's folder upwards.
    std::fs::write(root.join("lib/deep/ws.cga"), "import p : \"/lib/part.cga\"\nLot --> p.Part\n").unwrap();
    std::fs::write(root.join("ws.cga"), "import w : \"lib/deep/ws.cga\"\nLot --> w.Lot\n").unwrap();
    assert_close!(area_of(&derive_default(&RuleSet::load(&root.join("ws.cga")).unwrap()).unwrap(), "Box"), 24.0);
    // Nothing outside the main rule file's folder: not by `..`, not from an imported file, not
    // by a workspace path above it, not for assets.
    std::fs::write(dir.path().join("outside.cga"), "Lot --> X\n").unwrap();
    std::fs::write(dir.path().join("secret.glb"), b"glTF").unwrap();
    for (name, text) in [
        ("up.cga", "import o : \"../outside.cga\"\nLot --> o.Lot\n"),
        ("lib/up2.cga", "import o : \"../../outside.cga\"\nLot --> o.Lot\n"),
        ("via.cga", "import u : \"lib/up2.cga\"\nLot --> u.Lot\n"),
    ] {
        std::fs::write(root.join(name), text).unwrap();
        let e = RuleSet::load(&root.join(name)).unwrap_err().to_string();
        assert!(e.contains("leaves the workspace"), "{name}: {e}");
    }
    std::fs::write(root.join("lib/ws_up.cga"), "import o : \"/outside.cga\"\nLot --> o.Lot\n").unwrap();
    let e = RuleSet::load(&root.join("lib/ws_up.cga")).unwrap_err().to_string();
    assert!(e.contains("cannot import \"/outside.cga\""), "{e}");
    std::fs::write(root.join("lib/steal.cga"), "Steal --> i(\"../../secret.glb\") X\n").unwrap();
    std::fs::write(root.join("steal.cga"), "import s : \"lib/steal.cga\"\nLot --> s.Steal\n").unwrap();
    let r = RuleSet::load(&root.join("steal.cga")).unwrap();
    let e = derive_default(&r).unwrap_err().to_string();
    assert!(e.contains("leaves the workspace") && e.contains("steal.cga:1:"), "{e}");
}

// ---------------------------------------------------------------- CityEngine's CGA, as it runs it

#[test]
fn start_keyword_marks_the_start_rule_and_unary_plus_is_the_value() {
    let m = derive("Other --> extrude(1) Wrong\nstart Lot --> extrude(+2 + +0.5) Mass\n");
    assert_eq!(m.terminals, vec!["Mass"]);
    assert_close!(m.aabb().max.y, 2.5);
    // `@StartRule` with `start` marks one rule; a second start rule is offered, the first wins.
    let m = derive("A --> X\n@StartRule\nstart Lot --> extrude(1) Y\n@StartRule\nOther --> Z\n");
    assert_eq!(m.terminals, vec!["Y"]);
}

#[test]
fn string_escapes_are_read_as_cityengine_writes_them() {
    let r = rules("attr s = \"a \\\"quoted\\\" word\"\nLot --> X");
    assert_eq!(r.default_values()["s"].to_string(), "a \"quoted\" word");
}

#[test]
fn declarations_are_evaluated_lazily_so_only_a_cycle_that_is_followed_fails() {
    // `a` reads `b` only where `b` does not read `a`: CityEngine accepts this, and so do we.
    let r = rules("attr flag = false\nattr a = case flag : b else : 2\nattr b = a + 1\nLot --> extrude(b) X");
    assert_eq!(r.default_values()["b"].to_string(), "3");
    // A cycle a derivation follows is an error at the read that closes it.
    let src = "const a = b + 1\nconst b = a * 2\nLot --> extrude(a) X";
    let e = RuleSet::parse(src, "bad.cga", Path::new(".")).unwrap_err();
    assert!(e.to_string().contains("depends on itself"), "{e}");
}

#[test]
fn a_default_outside_its_range_is_a_warning_and_samples_stay_in_the_range() {
    let r = rules("@Range(1, 10)\nattr h = 20\n@Range(\"a\", \"b\")\nattr kind = \"c\"\nLot --> extrude(h) X");
    let warnings = r.warnings();
    assert_eq!(warnings.len(), 2, "{warnings:?}");
    assert!(warnings[0].starts_with("test.cga:1:1: warning: default 20 of `h` lies outside"), "{warnings:?}");
    assert_close!(derive_default(&r).unwrap().aabb().max.y, 20.0);
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for _ in 0..50 {
        let v = r.sample_values(&mut rng);
        let h: f64 = v["h"].to_string().parse().unwrap();
        assert!((1.0..=10.0).contains(&h), "{h}");
        assert!(["a", "b", "c"].contains(&v["kind"].to_string().as_str()));
    }
}

#[test]
fn a_choice_inside_brackets_takes_one_branch_on_the_pushed_shape() {
    let src = "attr tall = true\nLot --> [ case tall : extrude(5) Tall else : extrude(1) Low ] Base";
    let m = derive(src);
    assert_close!(area_of(&m, "Base"), 100.0);
    assert!(area_of(&m, "Tall") > 0.0 && area_of(&m, "Low") == 0.0, "{:?}", m.terminals);
    let m = derive("Lot --> [ 30% : A 70% : B else : C ] Base");
    assert_eq!(m.terminals.len(), 2, "{:?}", m.terminals);
}

#[test]
fn array_comparisons_whole_and_element_wise() {
    let r = rules(
        "const a = [1, 2, 3]\nattr eq = a == [1, 2, 3]\nattr ne = [1, 2] != [1; 2]\nattr lt = [1, 2] < [1, 3]\n\
         attr each = str(a .>= 2)\nattr each_eq = str(a .== [1, 0, 3])\nLot --> X",
    );
    let v = r.default_values();
    assert_eq!(
        ["eq", "ne", "lt", "each", "each_eq"].map(|k| v[k].to_string()),
        ["true", "true", "true", "(3)[false,true,true]", "(3)[true,false,true]"]
    );
}

#[test]
fn set_writes_the_scope_as_its_operations_do() {
    let m = derive("Lot --> set(scope.sx, 4) set(scope.tx, 3) set(scope.ty, 2) X");
    let b = m.aabb();
    assert_close!(b.min.x, 3.0);
    assert_close!(b.max.x, 7.0);
    assert_close!(b.min.y, 2.0);
    let m = derive("Lot --> extrude(2) set(scope.ry, 90) A");
    let t = derive("Lot --> extrude(2) r(0, 90, 0) A");
    assert_eq!(m.faces.len(), t.faces.len());
    for (a, b) in m.faces.iter().zip(&t.faces) {
        assert!((a.normal - b.normal).length() < 1e-5);
    }
}

#[test]
fn roofs_by_height_reach_that_height() {
    for op in ["roofGable", "roofHip", "roofShed", "roofPyramid"] {
        let m = derive(&format!("Lot --> {op}(byHeight, 3.5) Roof"));
        assert_close!(m.aabb().max.y, 3.5);
        let by_angle = derive(&format!("Lot --> {op}(byAngle, 30) Roof"));
        assert_eq!(by_angle.faces.len(), derive(&format!("Lot --> {op}(30) Roof")).faces.len());
    }
    let e = RuleSet::parse("Lot --> roofHip(byHeight, -1) R", "bad.cga", Path::new("."))
        .unwrap()
        .derive(&Default::default(), StartShape::RectS, 0, &Limits::default())
        .unwrap_err();
    assert!(e.to_string().contains("a height of at least 0"), "{e}");
}

#[test]
fn texture_space_splits_cut_along_the_in_plane_axes() {
    // On a 10 m lot, u runs along x and v along z; uvSpace sizes are parts of 1, unitSpace metres.
    let m = derive("Lot --> split(u, uvSpace, 0) { 0.25 : A | ~1 : B }");
    assert_close!(area_of(&m, "A"), 25.0);
    assert_close!(area_of(&m, "B"), 75.0);
    let m = derive("Lot --> split(v, unitSpace, 0) { 2 : A | ~1 : B }");
    assert_close!(area_of(&m, "A"), 20.0);
    let a = faces_of(&m, "A");
    assert!(a.iter().all(|f| f.normal.y > 0.99));
    // A facade's v runs up its face (its scope's y).
    let m = derive("Lot --> extrude(10) comp(f) { front : split(v, uvSpace, 0) { { 0.1 : Floor }* } }");
    assert_eq!(faces_of(&m, "Floor").len(), 10);
}

#[test]
fn rotate_in_the_pivot_system_is_the_object_frame() {
    let a = derive("Lot --> extrude(2) rotate(rel, pivot, 0, 45, 0) A");
    let b = derive("Lot --> extrude(2) rotate(rel, object, 0, 45, 0) A");
    assert_eq!(a.aabb(), b.aabb());
}

#[test]
fn workspace_paths_resolve_against_the_workspace_and_project_paths_against_the_project() {
    let dir = tempfile::tempdir().unwrap();
    let ws = dir.path().join("ws");
    let write = |rel: &str, text: &str| {
        let p = ws.join(rel);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, text).unwrap();
    };
    write("ESRI.lib/rules/Lib.cga", "Make --> extrude(3) Lib\n");
    write("city/.project", "");
    write("city/rules/shared/Part.cga", "Make --> extrude(5) Part\n");
    write(
        "city/rules/main/Main.cga",
        "import lib : \"/ESRI.lib/rules/Lib.cga\"\nimport part : \"rules/shared/Part.cga\"\n\
         Lot --> split(x) { 5 : lib.Make | ~1 : part.Make }\n",
    );
    let main = ws.join("city/rules/main/Main.cga");
    let m = derive_default(&RuleSet::load(&main).unwrap()).unwrap();
    assert_close!(m.aabb().max.y, 5.0);
    assert!(area_of(&m, "Lib") > 0.0 && area_of(&m, "Part") > 0.0, "{:?}", m.terminals);
    // `--workspace` elsewhere: the library is not there.
    let other = dir.path().join("other");
    std::fs::create_dir_all(&other).unwrap();
    let options = thumbgal::grammar::LoadOptions { workspace: Some(other), ..Default::default() };
    let e = RuleSet::load_with(&main, &options).unwrap_err().to_string();
    assert!(e.contains("cannot import \"/ESRI.lib/rules/Lib.cga\""), "{e}");
}

#[test]
fn comp_index_and_total_count_the_components_of_each_selector() {
    // Esri's comp.index counts per selector: the four sides are 0..3 of 4, the top 0 of 1.
    let m = derive(
        "Lot --> extrude(3) comp(f) { side : F(comp.index, comp.total) | top : F(comp.index, comp.total) }\n\
         F(i, n) --> case n == 4 && i == 3 : LastSide case n == 1 && i == 0 : OnlyTop else : Other",
    );
    assert_eq!(faces_of(&m, "LastSide").len(), 1);
    assert_eq!(faces_of(&m, "OnlyTop").len(), 1);
    assert_eq!(faces_of(&m, "Other").len(), 3);
}

#[test]
fn geometry_queries_of_the_reference() {
    let r = rules(
        "attr du = 0\nattr dv = 0\nattr planar = false\nattr closed = false\nattr outline = 0\nattr facing = false\n\
         Lot --> set(du, geometry.du(0, unitSpace)) set(dv, geometry.dv(0, uvSpace)) set(planar, geometry.isPlanar(0))\n\
         extrude(2) set(closed, geometry.isClosedSurface()) set(facing, geometry.isOriented(object.front))\n\
         comp(f) { top : set(outline, geometry.boundaryLength()) Report(du, dv, planar, closed, outline, facing) }\n\
         Report(a, b, c, d, e, f) --> report(\"v\", a) report(\"v\", b) report(\"p\", c) report(\"c\", d) report(\"o\", e) report(\"f\", f) X",
    );
    let (_, trace) = r.derive_traced(&r.default_values(), StartShape::RectS, 0, &Limits::default()).unwrap();
    let got: Vec<String> = trace.reports.iter().map(|(k, v)| format!("{k}={v}")).collect();
    assert_eq!(got, ["v=10", "v=1", "p=true", "c=true", "o=40", "f=true"]);
}

#[test]
fn shed_roofs_on_any_polygon_and_taper() {
    // An L lot: the plane rises from the first edge; walls close it to a solid.
    let l = thumbgal::grammar::Footprint::from_polygons(vec![vec![
        glam::DVec3::new(0., 0., 0.),
        glam::DVec3::new(20., 0., 0.),
        glam::DVec3::new(20., 0., -10.),
        glam::DVec3::new(10., 0., -10.),
        glam::DVec3::new(10., 0., -20.),
        glam::DVec3::new(0., 0., -20.),
    ]])
    .unwrap();
    let r = RuleSet::parse_with(
        "Lot --> roofShed(byHeight, 4) Roof",
        "t.cga",
        Path::new("."),
        &thumbgal::grammar::LoadOptions { footprint: Some(l), ..Default::default() },
    )
    .unwrap_or_else(|e| panic!("{e}"));
    let m = derive_default(&r).unwrap();
    assert_close!(m.aabb().max.y, 4.0);
    let faces: Vec<&thumbgal::model::Face> = m.faces.iter().collect();
    assert!(area_vector(&faces).length() < 1e-2, "the shed is closed");
    let t = derive("Lot --> taper(6) Spire");
    assert_eq!(t.faces.len(), 5);
    assert_close!(t.aabb().max.y, 6.0);
}

#[test]
fn reset_geometry_returns_to_the_initial_shape() {
    let m = derive("Lot --> extrude(5) t(3, 0, 0) resetGeometry() X");
    assert_eq!(m.faces.len(), 1);
    assert_close!(area_of(&m, "X"), 100.0);
}

#[test]
fn with_locals_in_functions_attributes_and_rules() {
    let r = rules(
        "dist(x1, y1, x2, y2) with ( d1 := x2 - x1  d2 := y2 - y1 ) = sqrt(d1 * d1 + d2 * d2)\n\
         attr a with ( x := \"ex\" ; y := x + \"ample\" ) = y\nLot with ( h := dist(0, 0, 3, 4) ) --> extrude(h) X",
    );
    assert_eq!(r.default_values()["a"].to_string(), "example");
    assert_close!(derive_default(&r).unwrap().aabb().max.y, 5.0);
}

#[test]
fn older_annotation_forms_short_colours_and_street_sides() {
    let r = rules(
        "@Range(LOD0=0, LOD1=1)\nattr lod = 0\n@Handle(shape=Curb^4, axis=x)\nattr w = 2\n\
         Lot --> color(\"#f80\") setback(w) { streetSide : Street | remainder : Rest }",
    );
    assert!(matches!(&r.params()[0].kind, thumbgal::grammar::ParamKind::Enum { values } if values.len() == 2));
    let m = derive_default(&r).unwrap();
    assert_close!(area_of(&m, "Street"), 60.0);
    let street = faces_of(&m, "Street");
    assert!((street[0].color[1] - 136.0 / 255.0).abs() < 1e-6, "{:?}", street[0].color);
}

#[test]
fn file_functions_search_and_read_the_workspace() {
    let dir = tempfile::tempdir().unwrap();
    // A workspace of its own (the project's parent), whatever else the temporary folder holds.
    let root = &dir.path().join("project");
    std::fs::create_dir_all(root).unwrap();
    std::fs::write(root.join(".project"), "").unwrap();
    std::fs::create_dir_all(root.join("assets/doors")).unwrap();
    for name in ["door_1.obj", "door_2.obj"] {
        std::fs::write(root.join("assets/doors").join(name), "v 0 0 0\nv 1 0 0\nv 1 2 0\nv 0 2 0\nf 1 2 3 4\n")
            .unwrap();
    }
    std::fs::write(root.join("assets/floors.csv"), "floor,height\n0,4\n1,3.5\n").unwrap();
    std::fs::write(
        root.join("main.cga"),
        "const table = readFloatTable(\"assets/floors.csv\")\nconst doors = fileSearch(\"doors/door_*.obj\")\n\
         Lot --> report(\"doors\", listSize(doors)) report(\"exists\", fileExists(\"assets/floors.csv\"))\n\
         extrude(table[1, 1] + table[2, 1]) comp(f) { front : s(1, 2, 0) i(fileRandom(\"assets/doors/*.obj\")) Door }\n",
    )
    .unwrap();
    let r = RuleSet::load(&root.join("main.cga")).unwrap_or_else(|e| panic!("{e}"));
    let (m, trace) = r.derive_traced(&r.default_values(), StartShape::RectS, 0, &Limits::default()).unwrap();
    assert_eq!(trace.reports.iter().map(|(k, v)| format!("{k}={v}")).collect::<Vec<_>>(), ["doors=2", "exists=true"]);
    assert_close!(area_of(&m, "Door"), 2.0);
    // A missing table reads as empty, with a warning, as in PRT; its indices give defaults.
    std::fs::write(root.join("none.cga"), "const t = readStringTable(\"assets/none.csv\")\nLot --> extrude(2) X\n")
        .unwrap();
    let r = RuleSet::load(&root.join("none.cga")).unwrap_or_else(|e| panic!("{e}"));
    assert!(!derive_default(&r).unwrap().faces.is_empty());
    let w = r.warnings();
    assert!(w.len() == 1 && w[0].contains("none.cga: warning: no file \"assets/none.csv\""), "{w:?}");
}

#[test]
fn scatter_places_point_shapes_on_the_surface_deterministically() {
    let src = "Lot --> scatter(surface, 25, uniform) { s(0.5, 0.5, 0.5) primitiveCube() Tree }";
    let a = derive(src);
    assert_eq!(faces_of(&a, "Tree").len(), 25 * 6);
    let b = a.aabb();
    // Each cube grows from its point along the point's scope (x as the lot's, y up).
    assert!(b.min.x >= 0.0 && b.max.x <= 10.5 && b.min.z >= -10.0 && b.max.z <= 0.5, "{b:?}");
    assert_eq!(derive(src).faces.len(), a.faces.len());
    let g = derive("Lot --> scatter(volume, 10, gaussian, center, 0.5) { s(0.1, 0.1, 0.1) primitiveCube() P }");
    let c = g.aabb();
    assert!(c.min.x > 2.0 && c.max.x < 8.0, "{c:?}");
}

#[test]
fn mirror_convert_and_a_closed_primitive_cube_on_a_flat_lot() {
    let m = derive("Lot --> s(4, 4, 4) primitiveCube() mirror(true, false, false) X");
    assert!(area_vector(&m.faces.iter().collect::<Vec<_>>()).length() < 1e-3);
    let cube = derive("Lot --> primitiveCube() C");
    assert_eq!(cube.faces.len(), 6);
    assert_close!(cube.aabb().max.y, 10.0);
    let r = rules(
        "attr x = 0\nLot --> t(2, 0, 0) r(0, 90, 0) set(x, convert(x, scope, world, pos, 1, 0, 0)) report(\"x\", x) \
         report(\"ry\", convert(y, scope, world, orient, 0, 0, 0)) X",
    );
    let (_, t) = r.derive_traced(&r.default_values(), StartShape::RectS, 0, &Limits::default()).unwrap();
    let v: Vec<f64> = t.reports.iter().map(|(_, v)| v.to_string().parse().unwrap()).collect();
    assert!((v[0] - 2.0).abs() < 1e-9 && (v[1] - 90.0).abs() < 1e-9, "{v:?}");
}

#[test]
fn asset_and_image_functions_measure_the_workspace_files() {
    let dir = tempfile::tempdir().unwrap();
    // A workspace of its own (the project's parent), whatever else the temporary folder holds.
    let root = &dir.path().join("project");
    std::fs::create_dir_all(root).unwrap();
    std::fs::write(root.join(".project"), "").unwrap();
    std::fs::create_dir_all(root.join("assets/trees")).unwrap();
    // Boxes' outlines as OBJ quads: small (1 × 2 × 1), tall (1 × 8 × 1), wide (6 × 2 × 1).
    let quad = |sx: f64, sy: f64, sz: f64| format!("v 0 0 0\nv {sx} 0 0\nv {sx} {sy} {sz}\nv 0 {sy} {sz}\nf 1 2 3 4\n");
    std::fs::write(root.join("assets/trees/small.obj"), quad(1.0, 2.0, 1.0)).unwrap();
    std::fs::write(root.join("assets/trees/tall.obj"), quad(1.0, 8.0, 1.0)).unwrap();
    std::fs::write(root.join("assets/trees/wide.obj"), quad(6.0, 2.0, 1.0)).unwrap();
    image::RgbImage::new(4, 2).save(root.join("assets/sign.png")).unwrap();
    image::RgbImage::new(2, 6).save(root.join("assets/tall_sign.png")).unwrap();
    std::fs::write(
        root.join("main.cga"),
        "Lot --> report(\"h\", assetInfo(\"assets/trees/tall.obj\", sy)) report(\"w\", imageInfo(\"assets/sign.png\", sx))\n\
         s(1, 7, 1) report(\"best\", fileBasename(assetBestSize(\"assets/trees/*.obj\", \"xyz\")))\n\
         report(\"sorted\", assetsSortSize(\"assets/trees/wide.obj;assets/trees/small.obj;assets/trees/tall.obj;\", xyz, 0))\n\
         s(6, 2, 1) report(\"ratio\", fileBasename(assetBestRatio(\"trees/*.obj\", \"xy\")))\n\
         s(2, 3, 2) report(\"fits\", fileBasename(assetFitSize(\"trees/*.obj\", \"xyz\")))\n\
         s(1, 3, 0) report(\"image\", fileBasename(imageBestRatio(\"assets/*.png\", \"xy\"))) X\n",
    )
    .unwrap();
    let r = RuleSet::load(&root.join("main.cga")).unwrap_or_else(|e| panic!("{e}"));
    let (_, t) = r.derive_traced(&r.default_values(), StartShape::RectS, 0, &Limits::default()).unwrap();
    let got: Vec<String> = t.reports.iter().map(|(k, v)| format!("{k}={v}")).collect();
    assert_eq!(
        got,
        [
            "h=8",
            "w=4",
            "best=tall",
            "sorted=assets/trees/tall.obj;assets/trees/small.obj;assets/trees/wide.obj;",
            "ratio=wide",
            "fits=small",
            "image=tall_sign"
        ]
    );
}

#[test]
fn azimuth_and_zenith_of_the_steepest_face() {
    let r = rules(
        "Lot --> extrude(2) comp(f) { front : Face | right : Face }\n\
         Face --> report(\"az\", geometry.angle(azimuth)) report(\"zen\", geometry.angle(zenith)) X",
    );
    let (_, t) = r.derive_traced(&r.default_values(), StartShape::RectS, 0, &Limits::default()).unwrap();
    let got: Vec<String> = t.reports.iter().map(|(k, v)| format!("{k}={v}")).collect();
    // Front faces +z (south, 180°), right +x (east, 90°); both are vertical.
    assert_eq!(got, ["az=180", "zen=0", "az=90", "zen=0"]);
}

#[test]
fn logical_and_index_array_indexing_and_list_items_past_the_end() {
    let r = rules(
        "const t = [\"a\", \"x\"; \"b\", \"y\"; \"c\", \"x\"]\nattr picked = str(t[t[0:2, 1] .== \"x\", 0])\n\
         attr some = str([10, 20, 30][[2, 0]])\nattr past = listItem(\"a;b;\", 5)\nLot --> extrude(y, 2) X",
    );
    let v = r.default_values();
    assert_eq!([&v["picked"], &v["some"], &v["past"]].map(|x| x.to_string()), ["(2)[a,c]", "(2)[30,10]", ""]);
    assert_close!(derive_default(&r).unwrap().aabb().max.y, 2.0);
}

#[test]
fn nan_from_float_passes_through_arithmetic_to_isnan_and_reads_as_zero_where_a_number_is_needed() {
    let r = rules(
        "checkNaN(v) = case isnan(v) : 0 else : v\nattr h = checkNaN(float(\"n/a\") * 2) + float(\"3\")\n\
         attr shown = str(float(\"x\"))\nLot --> extrude(h) X",
    );
    assert_eq!(r.default_values()["shown"].to_string(), "nan");
    assert_close!(derive_default(&r).unwrap().aabb().max.y, 3.0);
    let r = rules("Lot --> extrude(float(\"tall\") + 1) X");
    assert_eq!(derive_default(&r).unwrap().aabb().max.y, 0.0);
    assert!(r.warnings()[0].contains(":1:17: warning: this is not a number (NaN"), "{:?}", r.warnings());
}

#[test]
fn setback_per_edge_evaluates_the_distance_on_each_edge() {
    // The front edge (comp.index 0 of the face edges) is set back by 3, the others by 1.
    let per_edge =
        derive("Lot --> setbackPerEdge(case comp.index == 0 : 3 else : 1) { street.front : F | remainder : R }");
    let array = derive("Lot --> setback([3, 1, 1, 1]) { street.front : F | remainder : R }");
    assert_close!(area_of(&per_edge, "F"), area_of(&array, "F"));
    assert_close!(area_of(&per_edge, "R"), area_of(&array, "R"));
    assert_close!(area_of(&per_edge, "F"), 30.0);
}

#[test]
fn hip_roofs_on_convex_footprints_follow_the_straight_skeleton() {
    let footprint = |corners: &[(f64, f64)]| {
        let poly = corners.iter().map(|&(x, z)| glam::DVec3::new(x, 0.0, z)).collect();
        thumbgal::grammar::Footprint::from_polygons(vec![poly]).unwrap()
    };
    let derive_on = |src: &str, f| {
        let options = thumbgal::grammar::LoadOptions { footprint: Some(f), ..Default::default() };
        derive_default(&RuleSet::parse_with(src, "t.cga", Path::new("."), &options).unwrap()).unwrap()
    };
    // A regular hexagon of circumradius 10: every face meets at the centre, at the inradius.
    let hexagon: Vec<(f64, f64)> = (0..6)
        .map(|i| {
            let a = std::f64::consts::TAU * i as f64 / 6.0;
            (10.0 * a.cos(), -10.0 * a.sin())
        })
        .collect();
    let m = derive_on("Lot --> roofHip(45) Roof", footprint(&hexagon));
    assert_eq!(m.faces.len(), 7);
    assert_close!(m.aabb().max.y, 10.0 * (std::f64::consts::PI / 6.0).cos());
    assert!(area_vector(&m.faces.iter().collect::<Vec<_>>()).length() < 1e-2, "closed");
    // A trapezoid: a ridge and two hips at each end; byHeight reaches the height given.
    let trapezoid = [(0.0, 0.0), (30.0, 0.0), (24.0, -12.0), (6.0, -12.0)];
    let m = derive_on("Lot --> roofHip(byHeight, 4) Roof", footprint(&trapezoid));
    assert_close!(m.aabb().max.y, 4.0);
    assert!(area_vector(&m.faces.iter().collect::<Vec<_>>()).length() < 1e-2, "closed");
    assert_close!(m.faces.iter().filter(|f| f.normal.y < -0.99).map(|f| f.area as f64).sum::<f64>(), 288.0);
}

#[test]
fn gable_roofs_on_convex_footprints_have_vertical_gable_ends() {
    let corners = [(0.0, 0.0), (30.0, 0.0), (26.0, -12.0), (4.0, -12.0)];
    let poly = corners.iter().map(|&(x, z)| glam::DVec3::new(x, 0.0, z)).collect();
    let options = thumbgal::grammar::LoadOptions {
        footprint: Some(thumbgal::grammar::Footprint::from_polygons(vec![poly]).unwrap()),
        ..Default::default()
    };
    let r = RuleSet::parse_with("Lot --> roofGable(byHeight, 5) Roof", "t.cga", Path::new("."), &options).unwrap();
    let m = derive_default(&r).unwrap();
    assert_close!(m.aabb().max.y, 5.0);
    // The trapezoid's two short sides end in vertical triangles.
    let vertical = m.faces.iter().filter(|f| f.normal.y.abs() < 1e-4 && f.polygon.len() == 3).count();
    assert_eq!(vertical, 2, "{:?}", m.faces.iter().map(|f| (f.polygon.len(), f.normal)).collect::<Vec<_>>());
    assert!(area_vector(&m.faces.iter().collect::<Vec<_>>()).length() < 1e-2, "closed");
}

#[test]
fn envelopes_slope_from_each_sides_base_height_and_seal_at_the_maximum() {
    // A 10 m lot: the front (street) side rises 3 m, then slopes inwards at 45°; 8 m at most.
    let m = derive("Lot --> envelope(world.up, 8, 3, 45) Envelope");
    assert_close!(m.aabb().max.y, 8.0);
    assert!(area_vector(&m.faces.iter().collect::<Vec<_>>()).length() < 1e-2, "closed");
    // Volume: the 10 × 10 × 8 box less the wedge in front above 3 m (5 m deep, 5 m high).
    assert_close!(volume(&m), 800.0 - 0.5 * 5.0 * 5.0 * 10.0);
    // All four sides at 45° from 2 m: a hip-like top; per-edge arrays give the same.
    let a = derive("Lot --> envelope(world.up, 20, 2, 45, 2, 45, 2, 45) E");
    let b = derive("Lot --> envelope(world.up, 20, [2, 2, 2, 2], [45, 45, 45, 45]) E");
    assert_close!(a.aabb().max.y, 7.0);
    assert_close!(a.total_area(), b.total_area());
    // No height, no volume.
    assert!(derive("Lot --> envelope(world.up, 0, 2, 45) E").faces.is_empty());
}

/// An L-shaped lot, each arm 8 m wide: the reference's examples of hip, gable and pyramid roofs.
const L_LOT: [(f64, f64); 6] = [(0.0, 0.0), (20.0, 0.0), (20.0, 8.0), (8.0, 8.0), (8.0, 20.0), (0.0, 20.0)];

#[test]
fn hip_and_gable_roofs_on_an_l_shaped_lot_as_the_reference_builds_them() {
    let tan30 = 30f64.to_radians().tan();
    // Esri's roofHip example: a 30° hip roof with a 2 m overhang on the extruded L; one roof
    // face per edge of the top. The overhang lowers the eaves as far as it widens the arms, so
    // the ridges stay 4 m · tan 30° above the top.
    let hip = derive_on_lot(
        "Lot --> extrude(10) Mass\nMass --> comp(f) { top : Top | all : X }\nTop --> roofHip(30, 2) Roof",
        &L_LOT,
    );
    let roof = faces_of(&hip, "Roof");
    assert_eq!(roof.len(), 7, "six roof faces and the base");
    assert_close!(hip.aabb().max.y, 10.0 + 4.0 * tan30);
    assert_close!(hip.aabb().min.y, 0.0);
    // Its base is the grown L: a 24 m square less a 12 m square.
    assert_close!(roof.iter().filter(|f| f.normal.y < -0.99).map(|f| f.area as f64).sum::<f64>(), 24.0 * 24.0 - 144.0);
    assert!(area_vector(&roof).length() < 1e-2, "closed");
    // The inner corner is a valley.
    let m = derive_on_lot("Lot --> roofHip(30) comp(e) { valley : V | ridge : R | all : E }", &L_LOT);
    assert_eq!(m.terminals.iter().filter(|t| *t == "V").count(), 1);
    // Esri's roofGable example: vertical gables close both arms' ends.
    let gable = derive_on_lot(
        "Lot --> extrude(10) Mass\nMass --> comp(f) { top : Top | all : X }\nTop --> roofGable(30, 2, 1) Roof",
        &L_LOT,
    );
    let roof = faces_of(&gable, "Roof");
    assert_eq!(roof.iter().filter(|f| f.normal.y.abs() < 1e-4).count(), 2);
    assert_close!(gable.aabb().max.y, 10.0 + 4.0 * tan30);
    assert!(area_vector(&roof).length() < 1e-2, "closed");
    // byHeight on the L: the ridges reach the height given.
    let m = derive_on_lot("Lot --> roofHip(byHeight, 3) Roof", &L_LOT);
    assert_close!(m.aabb().max.y, 3.0);
}

#[test]
fn pyramid_roofs_on_any_polygon_join_the_vertex_centroid_to_every_corner() {
    // Esri's roofPyramid example is an L-shaped lot.
    let m = derive_on_lot("Lot --> roofPyramid(30) Roof", &L_LOT);
    assert_eq!(m.faces.len(), 7);
    let apex = m.faces.iter().flat_map(|f| &f.polygon).copied().max_by(|a, b| a.y.total_cmp(&b.y)).unwrap();
    let centroid = L_LOT.iter().fold((0.0, 0.0), |c, p| (c.0 + p.0 / 6.0, c.1 + p.1 / 6.0));
    assert_close!(apex.x, centroid.0);
    assert_close!(apex.z, -centroid.1);
}

#[test]
fn roof_ridge_follows_the_scopes_x_axis() {
    let tan30 = 30f64.to_radians().tan();
    let lot = [(0.0, 0.0), (20.0, 0.0), (20.0, 10.0), (0.0, 10.0)];
    let mass = "Lot --> extrude(10) Mass\nMass --> comp(f) { top : Top | side = Sides. }\n";
    // Esri's first example: one ridge along the scope's x (the lot's first edge, 20 m), the two
    // planes rising 5 m across at 30°: the faces of a gable roof, the ends as side walls.
    let m = derive_on_lot(&format!("{mass}Top --> roofRidge(byAngle, 30) Roof"), &lot);
    let roof = faces_of(&m, "Roof");
    assert_eq!(roof.len(), 5);
    assert_close!(m.aabb().max.y, 10.0 + 5.0 * tan30);
    let gable = derive_on_lot(&format!("{mass}Top --> roofGable(30) Roof"), &lot);
    assert_close!(area_of(&m, "Roof"), area_of(&gable, "Roof"));
    assert!(area_vector(&roof).length() < 1e-2, "closed");
    // Ridge orientation: along the longer side, across it, and diagonally.
    let along = derive_on_lot(&format!("{mass}Top --> alignScopeToGeometryBBox(xy) roofRidge(byAngle, 30) R"), &lot);
    assert_close!(along.aabb().max.y, 10.0 + 5.0 * tan30);
    let across = derive_on_lot(&format!("{mass}Top --> alignScopeToGeometryBBox(yx) roofRidge(byAngle, 30) R"), &lot);
    assert_close!(across.aabb().max.y, 10.0 + 10.0 * tan30);
    let diagonal = derive_on_lot(
        &format!("{mass}Top --> alignScopeToGeometryBBox(xy) rotateScope(0, 0, 45) roofRidge(byAngle, 30) R"),
        &lot,
    );
    // Across a ridge at 45°, the rectangle's extent is (20 + 10) / √2.
    assert_close!(diagonal.aabb().max.y, 10.0 + 15.0 / 2f64.sqrt() * tan30);
    // On an L-shaped lot: two planes over the whole outline, walls up to them; byHeight is the
    // ridge's height.
    let m = derive_on_lot("Lot --> roofRidge(byHeight, 4) Roof", &L_LOT);
    assert_close!(m.aabb().max.y, 4.0);
    assert!(area_vector(&m.faces.iter().collect::<Vec<_>>()).length() < 1e-2, "closed");
    let up: f64 = m.faces.iter().filter(|f| f.normal.y > 1e-3).map(|f| (f.area * f.normal.y) as f64).sum();
    assert_close!(up, 20.0 * 8.0 + 12.0 * 8.0);
    let src = "Lot --> roofRidge(30, 2) Roof";
    assert_at(&parse_err(src), src, "30", "`roofRidge` needs its kind of slope first");
}

#[test]
fn envelopes_on_concave_lots_cut_their_slopes_with_each_other() {
    // Every side at 45° from the ground, under a high maximum: the L's hip roof.
    let hip = derive_on_lot("Lot --> roofHip(45) R", &L_LOT);
    let all = derive_on_lot("Lot --> envelope(world.up, 50, [0, 0, 0, 0, 0, 0], [45, 45, 45, 45, 45, 45]) E", &L_LOT);
    assert_close!(volume(&all), volume(&hip));
    assert_close!(all.aabb().max.y, 4.0);
    // Sealed at 2 m: the L's prism to 2 m, less the strips the slopes take along each edge.
    let low = derive_on_lot("Lot --> envelope(world.up, 2, [0, 0, 0, 0, 0, 0], [45, 45, 45, 45, 45, 45]) E", &L_LOT);
    assert_close!(low.aabb().max.y, 2.0);
    let top: f64 = low.faces.iter().filter(|f| f.normal.y > 0.999).map(|f| f.area as f64).sum();
    // The wavefront at 2 m: the L inset by 2, arms 4 m wide.
    assert_close!(top, 16.0 * 4.0 + 12.0 * 4.0);
    assert!(area_vector(&low.faces.iter().collect::<Vec<_>>()).length() < 1e-2, "closed");
    // Only the front (the L's long bottom edge faces the street) slopes, at 45° from 3 m: the
    // plane reaches over the whole lot, the back arm's far end rising to 3 + 20 m.
    let front = derive_on_lot("Lot --> envelope(world.up, 30, 3, 45) E", &L_LOT);
    assert_close!(front.aabb().max.y, 23.0);
    // Over the 20 × 8 arm the height rises from 3 to 11, over the 8 × 12 arm from 11 to 23.
    assert_close!(volume(&front), 20.0 * 8.0 * 7.0 + 8.0 * 12.0 * 17.0);
    assert!(area_vector(&front.faces.iter().collect::<Vec<_>>()).length() < 1e-2, "closed");
}

#[test]
fn align_scope_to_geometry_bbox_finds_the_smallest_rectangle() {
    // A 20 × 10 lot turned by 30°, its first edge a short one: the box turns to it, x the long side.
    let (c, s) = (30f64.to_radians().cos(), 30f64.to_radians().sin());
    let at = |x: f64, z: f64| glam::DVec3::new(c * x - s * z, 0.0, -(s * x + c * z));
    let poly = vec![at(0.0, 0.0), at(0.0, 10.0), at(20.0, 10.0), at(20.0, 0.0)];
    let options = thumbgal::grammar::LoadOptions {
        footprint: Some(thumbgal::grammar::Footprint::from_polygons(vec![poly]).unwrap()),
        ..Default::default()
    };
    let src = "Lot --> alignScopeToGeometryBBox(xz) report(\"sx\", scope.sx) report(\"sz\", scope.sz) X";
    let r = RuleSet::parse_with(src, "t.cga", Path::new("."), &options).unwrap();
    let (m, t) = r.derive_traced(&r.default_values(), r.start_shapes()[0], 0, &Limits::default()).unwrap();
    let v: Vec<f64> = t.reports.iter().map(|(_, v)| v.to_string().parse().unwrap()).collect();
    assert!((v[0] - 20.0).abs() < 1e-6 && (v[1] - 10.0).abs() < 1e-6, "{v:?}");
    assert_close!(area_of(&m, "X"), 200.0);
}

#[test]
fn extension_rules_are_redefined_in_the_import() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("rule.cga"),
        "extension Roof(angle) --> roofHip(angle) Hip\nInit --> extrude(3) comp(f) { top : Roof(30) }\n",
    )
    .unwrap();
    std::fs::write(
        dir.path().join("main.cga"),
        "import rule : \"rule.cga\" ( Roof(angle) --> roofGable(angle) Gable )\nLot --> rule.Init\n",
    )
    .unwrap();
    let m = derive_default(&RuleSet::load(&dir.path().join("main.cga")).unwrap_or_else(|e| panic!("{e}"))).unwrap();
    assert!(area_of(&m, "Gable") > 0.0 && area_of(&m, "Hip") == 0.0, "{:?}", m.terminals);
    let options = thumbgal::grammar::LoadOptions { start_rule: Some("Init".into()), ..Default::default() };
    let own = derive_default(&RuleSet::load_with(&dir.path().join("rule.cga"), &options).unwrap()).unwrap();
    assert!(area_of(&own, "Hip") > 0.0);
}

#[test]
fn an_inserted_asset_is_an_instance_until_its_geometry_changes() {
    let r = rules(
        "Lot --> s(2, 2, 2) i(\"builtin:cube\") report(\"i\", geometry.isInstanced()) t(1, 0, 0) Moved\n\
         Moved --> report(\"i\", geometry.isInstanced()) split(x) { 1 : Part }\n\
         Part --> report(\"i\", geometry.isInstanced()) X",
    );
    let (_, t) = r.derive_traced(&r.default_values(), StartShape::RectS, 0, &Limits::default()).unwrap();
    let got: Vec<String> = t.reports.iter().map(|(_, v)| v.to_string()).collect();
    assert_eq!(got, ["true", "true", "false"]);
}

#[test]
fn footprint_projects_the_mass_onto_its_base() {
    // A hip roof mass over the 10 m lot: its footprint is the lot; extruded again, a 3 m box.
    let m = derive("Lot --> roofHip(30) footprint() extrude(3) Box");
    assert_close!(area_of(&m, "Box"), 2.0 * 100.0 + 4.0 * 30.0);
    assert_close!(m.aabb().max.y, 3.0);
}

#[test]
fn convexify_splits_a_concave_lot_into_convex_faces() {
    let corners = [(0.0, 0.0), (20.0, 0.0), (20.0, -10.0), (10.0, -10.0), (10.0, -20.0), (0.0, -20.0)];
    let poly = corners.iter().map(|&(x, z)| glam::DVec3::new(x, 0.0, z)).collect();
    let options = thumbgal::grammar::LoadOptions {
        footprint: Some(thumbgal::grammar::Footprint::from_polygons(vec![poly]).unwrap()),
        ..Default::default()
    };
    let r =
        RuleSet::parse_with("Lot --> convexify() comp(f) { all : Part }", "t.cga", Path::new("."), &options).unwrap();
    let m = derive_default(&r).unwrap();
    // The L splits into two convex pieces, 300 m² together.
    assert_eq!(faces_of(&m, "Part").len(), 2);
    assert_close!(area_of(&m, "Part"), 300.0);
    // A convex lot stays one face.
    assert_eq!(derive("Lot --> convexify() comp(f) { all : Part }").faces.len(), 1);
}

fn with_style(src: &str, options: thumbgal::grammar::LoadOptions) -> Result<Model, String> {
    let r = RuleSet::parse_with(src, "styles.cga", Path::new("."), &options).map_err(|e| e.to_string())?;
    r.derive(&r.default_values(), StartShape::RectS, 0, &Limits::default()).map_err(|e| e.to_string())
}

/// Esri's `style` example: each style redefines the colour attribute and the start rule; a
/// style extending another inherits what it does not redefine.
#[test]
fn a_style_replaces_the_attributes_and_rules_of_the_default_style() {
    let src = "attr colour = \"#00ff00\"\nattr height = 4\nLot --> extrude(height) color(colour) Mass\n\
               style Blue_Bunny\nattr colour = \"#0000ff\"\nLot --> extrude(height * 2) color(colour) Bunny\n\
               style Tall extends Blue_Bunny\nattr height = 10\n";
    let pick = |style: Option<&str>, rule: Option<&str>| {
        let options = thumbgal::grammar::LoadOptions {
            style: style.map(Into::into),
            start_rule: rule.map(Into::into),
            ..Default::default()
        };
        with_style(src, options)
    };
    let default = pick(None, None).unwrap();
    assert_eq!(faces_of(&default, "Mass")[0].color, [0.0, 1.0, 0.0]);
    assert_close!(default.aabb().max.y, 4.0);
    let bunny = pick(Some("Blue_Bunny"), None).unwrap();
    assert!(faces_of(&bunny, "Mass").is_empty());
    assert_eq!(faces_of(&bunny, "Bunny")[0].color, [0.0, 0.0, 1.0]);
    assert_close!(bunny.aabb().max.y, 8.0);
    // PRT's `STYLE$Rule` start rule picks the style too; `Tall` keeps Blue_Bunny's rule and colour.
    let tall = pick(None, Some("Tall$Lot")).unwrap();
    assert_eq!(faces_of(&tall, "Bunny")[0].color, [0.0, 0.0, 1.0]);
    assert_close!(tall.aabb().max.y, 20.0);
    assert_eq!(pick(Some("Default"), Some("Default$Lot")).unwrap().faces.len(), default.faces.len());
    let unknown = pick(Some("Red_Bull"), None).unwrap_err();
    assert!(unknown.contains("no style `Red_Bull`") && unknown.contains("Default, Blue_Bunny, Tall"), "{unknown}");
    let clash = pick(Some("Tall"), Some("Blue_Bunny$Lot")).unwrap_err();
    assert!(clash.contains("disagree"), "{clash}");
}

#[test]
fn a_style_must_extend_a_style_defined_before_it() {
    let err = with_style("Lot --> X\nstyle A extends B\nstyle B\n", Default::default()).unwrap_err();
    assert!(err.contains("style `A` extends `B`, which is not defined before it"), "{err}");
    assert!(err.contains("styles.cga:2:17"), "{err}");
    let twice = with_style("Lot --> X\nstyle A\nstyle A\n", Default::default()).unwrap_err();
    assert!(twice.contains("style `A` is defined twice"), "{twice}");
}

/// Esri's `getTreeKey` examples: the path of child indices from the initial shape, the same for
/// the whole of a rule (its split parts included).
#[test]
fn tree_keys_are_the_paths_of_child_indices_cityengine_prints() {
    let r = rules(
        "Init --> print(getTreeKey() + \" - Init\") center(xz) extrude(10) comp(f) { front : Facade }\n\
         Facade --> print(getTreeKey() + \" - Facade\") split(y) { '0.5 : Floor }*\n\
         Floor --> print(getTreeKey() + \" - Floor\") split(x) { '0.1 : Wall | '0.3 : Window | '0.1 : Wall }*\n\
         Wall --> print(getTreeKey() + \" - Wall\")\n\
         Window --> print(getTreeKey() + \" - Window\")",
    );
    let (_, t) = r.derive_traced(&r.default_values(), StartShape::RectS, 0, &Limits::default()).unwrap();
    let mut want = vec!["0; - Init".to_owned(), "0;0; - Facade".into(), "0;0;0; - Floor".into()];
    for floor in 0..2 {
        if floor == 1 {
            want.push("0;0;1; - Floor".into());
        }
        for (i, kind) in ["Wall", "Window", "Wall", "Wall", "Window", "Wall"].iter().enumerate() {
            want.push(format!("0;0;{floor};{i}; - {kind}"));
        }
    }
    let mut got = t.prints.clone();
    // CityEngine derives breadth-first, this engine depth-first: the keys, not the order, agree.
    got.sort();
    want.sort();
    assert_eq!(got, want);
    let r =
        rules("ShapeA --> print(getTreeKey) split(x) { 2 : ShapeB print(getTreeKey) | 3 : ShapeC print(getTreeKey) }");
    let (_, t) = r.derive_traced(&r.default_values(), StartShape::RectS, 0, &Limits::default()).unwrap();
    assert_eq!(t.prints, ["0;", "0;", "0;"]);
}

/// What CityEngine's compiler accepts in older or looser files: a numeric `@Range` on a string
/// (an inspector hint), `NIL.`, an attribute with a parameter (CGA before 1.13), CityEngine
/// 2012's `builtin:cube.obj`, a shape attribute read with parentheses, and a constant that
/// fails with the default attributes but not with those a derivation is given.
#[test]
fn looser_forms_cityengine_compiles_derive() {
    let r = rules(
        "@Range(0, 10)\nattr colour = \"#ff0000\"\nattr POP(idx) = idx * 2\n\
         Lot --> extrude(POP(2)) color(colour) Mass [ case geometry.isConcave() : X else : NIL. ]\n\
         [ t(20, 0, 0) i(\"builtin:cube.obj\") Cube ]",
    );
    assert!(r.params().iter().all(|p| p.name != "colour"), "a string under a numeric range is not sampled");
    assert!(r.warnings().iter().any(|w| w.contains("numeric `@Range` on `colour`")), "{:?}", r.warnings());
    assert!(r.notes().iter().any(|n| n.contains("attribute `POP` takes parameters")), "{:?}", r.notes());
    let m = r.derive(&r.default_values(), StartShape::RectS, 0, &Limits::default()).unwrap();
    assert_close!(faces_of(&m, "Mass").iter().map(|f| f.area as f64).sum::<f64>(), 2.0 * 100.0 + 4.0 * 40.0);
    assert_eq!(faces_of(&m, "Cube").len(), 6);
    // With `a = 0` the index is NaN, an error; with `a = 2` it is 0.
    let src = "attr a = 0\nconst c = [5, 7][1 / a - 0.5]\nLot --> extrude(c) X";
    let r = rules(src);
    let mut values = r.default_values();
    values.insert("a".into(), thumbgal::grammar::Value::Num(2.0));
    let m = r.derive(&values, StartShape::RectS, 0, &Limits::default()).unwrap();
    assert_close!(m.aabb().max.y, 5.0);
    assert_at(&derive_err(src), src, "1 / a", "not a number (NaN)");
}

/// Esri's complete street rule splits with a gap of -2 where there is no stop bar: CityEngine
/// reads a negative size as an empty part, with a warning here.
#[test]
fn a_negative_split_size_is_an_empty_part_with_a_located_warning() {
    let r = rules("attr gap = -2\nLot --> split(x) { gap : Gap | ~1 : Rest }");
    let m = r.derive(&r.default_values(), StartShape::RectS, 0, &Limits::default()).unwrap();
    assert_close!(area_of(&m, "Rest"), 100.0);
    assert_eq!(area_of(&m, "Gap"), 0.0);
    assert_eq!(r.warnings(), ["test.cga:2:20: warning: split size -2 is negative: read as 0"]);
}

/// `assetNamingInfo(s)` lists an `.obj` asset's groups and materials in the order `comp(g)` and
/// `comp(m)` index them; `assetMetadata` reads a glTF asset's scene extras by the default's type.
#[test]
fn asset_naming_infos_and_metadata_read_the_asset_file() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("tree.obj"),
        "v 0 0 0\nv 1 0 0\nv 0 1 0\ng Trunk\nusemtl Bark\nf 1 2 3\ng Crown\nusemtl Foliage\nf 1 3 2\n\
         usemtl Foliage__leafcard\nf 1 2 3\ng Trunk\nusemtl Bark\nf 3 2 1\n",
    )
    .unwrap();
    let asset = Model::new().with_box(Vec3::ZERO, Vec3::ONE, "a", [1.0, 1.0, 1.0]);
    let extras = serde_json::json!({ "floors": 3, "kind": "tower", "uses": ["office", "shop"] });
    thumbgal::model::gltf::write_glb(&asset, &extras, &dir.path().join("box.glb")).unwrap();
    let src = "attr mats = assetNamingInfos(\"tree.obj\", m)\nattr groups = assetNamingInfo(\"tree.obj\", g)\n\
               attr bark = findFirst(mats, \"Bark\")\nattr none = size(assetNamingInfos(\"missing.obj\", g))\n\
               attr floors = assetMetadata(\"box.glb\", \"floors\", 1)\nattr kind = assetMetadata(\"box.glb\", \"kind\", \"?\")\n\
               attr uses = assetMetadata(\"box.glb\", \"uses\", stringArray())\n\
               attr mismatched = assetMetadata(\"box.glb\", \"kind\", 7)\nLot --> X";
    let r = RuleSet::parse(src, "names.cga", dir.path()).unwrap_or_else(|e| panic!("{e}"));
    let v = r.default_values();
    let shown = |k: &str| v[k].to_string();
    assert_eq!(shown("mats"), "(3)[Bark,Foliage,Foliage__leafcard]");
    assert_eq!(shown("groups"), "Trunk;Crown;");
    assert_eq!([shown("bark"), shown("none")], ["0", "0"]);
    assert_eq!(
        [shown("floors"), shown("kind"), shown("uses"), shown("mismatched")],
        ["3", "tower", "(2)[office,shop]", "7"]
    );
}

/// Esri's `sel` example: `set(sel(...))` sets the target a string names when it runs, an
/// attribute or a shape attribute; appearance-only targets are skipped as with a plain `set`.
#[test]
fn set_of_sel_sets_the_target_a_string_names() {
    let r = rules(
        "attr h = 1\ncolchannel(index) = \"material.color.\" + index\n\
         Lot --> set(sel(colchannel(\"r\")), 0.5) set(sel(\"h\"), 6) set(sel(\"material.opacity\"), 0.2) extrude(h) X",
    );
    let m = r.derive(&r.default_values(), StartShape::RectS, 0, &Limits::default()).unwrap();
    assert_close!(m.aabb().max.y, 6.0);
    assert_eq!(faces_of(&m, "X")[0].color[0], 0.5);
    let src = "const k = 1\nLot --> set(sel(\"k\"), 2) X";
    assert_at(&derive_err(src), src, "set(sel", "cannot change constant `k`");
    let src = "Lot --> set(sel(\"nope\"), 2) X";
    assert_at(&derive_err(src), src, "set(sel", "unknown attribute `nope`");
}

/// The reports of a derivation on RectS, as `key=value`.
fn reports(src: &str) -> Vec<String> {
    let r = rules(src);
    let (_, t) = r.derive_traced(&r.default_values(), StartShape::RectS, 0, &Limits::default()).unwrap();
    t.reports.iter().map(|(k, v)| format!("{k}={v}")).collect()
}

/// Derives `src` on a footprint of one polygon through `corners` (x, z) on the ground.
fn derive_on(src: &str, corners: &[(f64, f64)]) -> Model {
    let lot: Vec<(f64, f64)> = corners.iter().map(|&(x, z)| (x, -z)).collect();
    derive_on_lot(src, &lot)
}

#[test]
fn set_pivot_gives_the_scope_new_axes_from_a_corner() {
    // RectS spans x 0..10 and z -10..0. Corner 2 is the far x, far z corner: from there x and z
    // run back, so a split along z starts at world z = 0.
    let (lo, hi) = bounds_of(&derive("Lot --> extrude(4) setPivot(xyz, 2) split(z) { 2 : A | ~1 : B }"), "A");
    assert!((lo.z + 2.0).abs() < 1e-4 && hi.z.abs() < 1e-4, "{lo} {hi}");
    // The geometry stays: the whole box is still there.
    let m = derive("Lot --> extrude(4) setPivot(xyz, 5) X");
    assert_eq!(m.aabb().max, Vec3::new(10.0, 4.0, 0.0));
    // yzx: the new x follows the old z, y the old x, z the old y (up), in corner 0.
    let m = derive("Lot --> extrude(4) setPivot(yzx, 0) split(z) { 1 : A | ~1 : B }");
    assert_close!(bounds_of(&m, "A").1.y, 1.0);
    let got =
        reports("Lot --> extrude(4) setPivot(zxy, 0) report(\"s\", scope.sx + \",\" + scope.sy + \",\" + scope.sz) X");
    assert_eq!(got, ["s=4,10,10"]);
    // The pivot is at the corner, relative to the initial shape's origin (x 0, z -10), with its
    // axes: at corner 1 (x = 10, z = -10) x runs along world z, and z along world -x.
    let got = reports(
        "Lot --> extrude(4) setPivot(xyz, 1) report(\"p\", pivot.px + \",\" + pivot.py + \",\" + pivot.pz) \
         report(\"x\", convert(z, pivot, world, pos, 1, 0, 0)) report(\"z\", convert(x, pivot, world, pos, 0, 0, 1)) X",
    );
    assert_eq!(got, ["p=10,0,0", "x=-9", "z=9"]);
    // translate in the pivot system moves along the pivot's axes.
    let (lo, _) = bounds_of(&derive("Lot --> setPivot(xyz, 2) translate(rel, pivot, 1, 0, 0) X"), "X");
    assert!((lo.x + 1.0).abs() < 1e-4, "{lo}");
    let src = "Lot --> setPivot(xzy, 0) X";
    assert_at(&parse_err(src), src, "xzy", "bad axis map for `setPivot`");
    let r = rules("Lot --> setPivot(xyz, 8) X");
    let e = r.derive(&r.default_values(), StartShape::RectS, 0, &Limits::default()).unwrap_err().to_string();
    assert!(e.contains("corner index from 0 to 7"), "{e}");
}

#[test]
fn comp_puts_each_components_pivot_at_its_first_vertex() {
    // The lot's face edges start at its four corners, relative to the initial origin (0, 0, -10).
    let got = reports("Lot --> comp(fe) { all : report(\"p\", pivot.px + \",\" + pivot.pz) X }");
    assert_eq!(got, ["p=0,10", "p=10,10", "p=10,0", "p=0,0"]);
}

#[test]
fn mirror_scope_turns_the_scope_over_and_keeps_the_geometry() {
    let (lo, hi) =
        bounds_of(&derive("Lot --> extrude(4) mirrorScope(true, false, false) split(x) { 2 : A | ~1 : B }"), "A");
    assert!((lo.x - 8.0).abs() < 1e-4 && (hi.x - 10.0).abs() < 1e-4, "{lo} {hi}");
    let plain = derive("Lot --> extrude(4) X");
    let mirrored = derive("Lot --> extrude(4) mirrorScope(true, true, false) mirrorScope(false, false, true) X");
    assert_eq!(plain.aabb(), mirrored.aabb());
    assert_close!(mirrored.total_area(), plain.total_area());
    // An asset inserted into a mirrored scope still faces outwards.
    let m = derive("Lot --> s(4, 2, 2) mirrorScope(false, true, false) i(\"builtin:cube\") Cube");
    let centre = Vec3::new(2.0, 1.0, -9.0);
    for f in faces_of(&m, "Cube") {
        let c = f.polygon.iter().copied().sum::<Vec3>() / f.polygon.len() as f32;
        assert!(f.normal.dot(c - centre) > 0.0, "{f:?}");
    }
    // `r` keeps a mirrored scope mirrored: the split still starts on the far side.
    let (lo, _) = bounds_of(
        &derive("Lot --> extrude(4) mirrorScope(true, false, false) r(0, 0, 0) split(x) { 2 : A | ~1 : B }"),
        "A",
    );
    assert!((lo.x - 8.0).abs() < 1e-4, "{lo}");
}

#[test]
fn setback_to_area_finds_the_distance_that_leaves_the_area() {
    // Esri's examples: a 20 m square set back to 100 m², and set back by strips of 300 m².
    let m = derive("Lot --> s(20, 0, 20) setbackToArea(100) { all = NIL | remainder = R }");
    assert_close!(area_of(&m, "R"), 100.0);
    assert_eq!(faces_of(&m, "R").len(), 1);
    let m = derive("Lot --> s(20, 0, 20) setbackToArea(geometry.area - 300) { all = G }");
    assert_close!(area_of(&m, "G"), 300.0);
    // Only the selected edges move (the L of front and left), and the rest is a 6 m square.
    let m = derive("Lot --> setbackToArea(36) { front = A | left = B | remainder = C }");
    assert_close!(area_of(&m, "C"), 36.0);
    assert_close!(area_of(&m, "A") + area_of(&m, "B"), 64.0);
    let (lo, hi) = bounds_of(&m, "C");
    assert_close!(hi.x - lo.x, 6.0);
    // Minimum distances grow by one offset t: (8 - 2t)(10 - 2t) = 36, so the remainder is
    // 1 + √37 wide.
    let m = derive("Lot --> setbackToArea(36, [2, 0, 0, 0]) { all = NIL | remainder = C }");
    assert_close!(area_of(&m, "C"), 36.0);
    let (lo, hi) = bounds_of(&m, "C");
    assert_close!(hi.x - lo.x, 1.0 + 37f64.sqrt());
    // A maximum of 1 on the front: (9 - t)(10 - 2t) = 36, t = 7 - √22; a uv set may follow.
    let m = derive("Lot --> setbackToArea(36, [0, 0, 0, 0], [1, 10, 10, 10], 0) { all = NIL | remainder = C }");
    assert_close!(area_of(&m, "C"), 36.0);
    let (lo, hi) = bounds_of(&m, "C");
    assert_close!(hi.z - lo.z, 2.0 + 22f64.sqrt());
    // An area the shape does not exceed sets nothing back.
    assert_close!(area_of(&derive("Lot --> setbackToArea(200) { all = NIL | remainder = C }"), "C"), 100.0);
    let r = rules("Lot --> setbackToArea(0) { all = NIL | remainder = C }");
    let e = r.derive(&r.default_values(), StartShape::RectS, 0, &Limits::default()).unwrap_err().to_string();
    assert!(e.starts_with("test.cga:1:9: error: ") && e.contains("area above 0"), "{e}");
}

#[test]
fn rectify_makes_edges_near_the_scope_axes_parallel_to_them() {
    // The lot's edges are 5° off a turned scope: each snaps to the axis line through its middle,
    // which leaves a square of side 10·cos 5°.
    let m = derive("Lot --> rotateScope(0, 5, 0) rectify(10) R");
    assert_close!(area_of(&m, "R"), 100.0 * 5f64.to_radians().cos().powi(2));
    // Beyond the angle nothing moves.
    assert_close!(area_of(&derive("Lot --> rotateScope(0, 5, 0) rectify(3) R"), "R"), 100.0);
    // A quadrilateral with one edge 2.9° off: the rectangle 10.25 × 10.
    let m = derive_on("Lot --> rectify(5) R", &[(0.0, 0.0), (10.0, 0.0), (10.5, -10.0), (0.0, -10.0)]);
    assert_close!(area_of(&m, "R"), 102.5);
    let (lo, hi) = bounds_of(&m, "R");
    assert_close!(hi.x - lo.x, 10.25);
}

#[test]
fn split_and_setback_perimeter_sets_back_sections_of_the_perimeter() {
    // A 30 m lot (x 0..30, z -10..20; its first edge is the front, z = 20, run along +x).
    // Esri's basic example: from 6 m on, 40 m 5 deep (24 m of the front and 16 m of the right
    // side: an L of 175 m²), then 20 m 10 deep (14 m of the right and 6 m of the back: 140 m²).
    let lot = "Lot --> s(30, 0, 30) splitAndSetbackPerimeter";
    let m = derive(&format!("{lot}(6) {{ 40 : 5 : Yellow | 20 : 10 : Blue }} {{ remainder : Grey }}"));
    assert_close!(area_of(&m, "Yellow"), 175.0);
    assert_close!(area_of(&m, "Blue"), 140.0);
    assert_close!(area_of(&m, "Grey"), 585.0);
    for name in ["Yellow", "Blue", "Grey"] {
        assert_eq!(faces_of(&m, name).len(), 1, "{name}");
    }
    assert_eq!(faces_of(&m, "Yellow")[0].polygon.len(), 6);
    // A relative offset and sizes, floating gaps: 60 m from 12 m on, 10 deep (400 m²), and
    // 48 m, 8 deep, which runs on past the start of the perimeter (272 m²).
    let m = derive(&format!(
        "{lot}('0.1) {{ '0.5 : 10 : Yellow | ~1 : 0 : NIL | '0.4 : 8 : Blue | ~1 : 0 : NIL }} {{ remainder : Grey }}"
    ));
    assert_close!(area_of(&m, "Yellow"), 400.0);
    assert_close!(area_of(&m, "Blue"), 272.0);
    assert_close!(area_of(&m, "Grey"), 228.0);
    assert_eq!(faces_of(&m, "Blue").len(), 1);
    // Only the right and back edges, from the right one: the middle half of their 60 m.
    let m = derive(&format!(
        "{lot}(0, 1, comp(fe) {{ right : true | back : true }}) {{ ~1 : 0 : NIL | '0.5 : 5 : A | ~1 : 0 : NIL }} \
         {{ remainder : R }}"
    ));
    assert_close!(area_of(&m, "A"), 125.0);
    assert_close!(area_of(&m, "R"), 775.0);
    // Repeated sections, one per edge here, each as deep as its split.index (the first sets
    // nothing back); where they overlap, the deeper keeps the corner.
    let m = derive(&format!("{lot}(0) {{ ~30 : split.index : Yellow }}* {{ remainder : Grey }}"));
    assert_eq!(faces_of(&m, "Yellow").len(), 3);
    assert_close!(area_of(&m, "Yellow"), 90.0 + 54.0 + 28.0);
    assert_close!(area_of(&m, "Grey"), 900.0 - 172.0);
    let r = rules(&format!("{lot}(0, 0, 1) {{ 5 : 1 : A }} {{ remainder : R }}"));
    let e = r.derive(&r.default_values(), StartShape::RectS, 0, &Limits::default()).unwrap_err().to_string();
    assert!(e.contains("bool array"), "{e}");
    let src = "Lot --> splitAndSetbackPerimeter(0) { 5 : 1 : A } { rest : R }";
    assert_at(&parse_err(src), src, "rest", "unknown `splitAndSetbackPerimeter` selector `rest`");
}

/// The distinct corner positions of a terminal's faces (to a tenth of a millimetre).
fn distinct_corners(m: &Model, terminal: &str) -> usize {
    let mut keys: Vec<[i64; 3]> = faces_of(m, terminal)
        .iter()
        .flat_map(|f| f.polygon.iter().map(|v| (*v * 1e4).round().to_array().map(|c| c as i64)))
        .collect();
    keys.sort_unstable();
    keys.dedup();
    keys.len()
}

#[test]
fn reduce_geometry_removes_the_fraction_of_vertices_that_changes_the_least() {
    let sphere = derive("Lot --> s(4, 4, 4) primitiveSphere() S");
    let before = distinct_corners(&sphere, "S");
    let src =
        "Lot --> s(4, 4, 4) primitiveSphere() reduceGeometry(0.5) report(\"closed\", geometry.isClosedSurface()) S";
    let m = derive(src);
    assert_eq!(distinct_corners(&m, "S"), before - (before as f64 / 2.0).round() as usize);
    assert_eq!(reports(src), ["closed=true"]);
    assert!(area_vector(&faces_of(&m, "S")).length() < 1e-3);
    // Corners on a straight border go first, and leave the lot as it was.
    let corners = [(0.0, 0.0), (5.0, 0.0), (10.0, 0.0), (10.0, -10.0), (0.0, -10.0)];
    let m = derive_on("Lot --> reduceGeometry(0.2) R", &corners);
    assert_eq!(distinct_corners(&m, "R"), 4);
    assert_close!(area_of(&m, "R"), 100.0);
    assert_eq!(derive("Lot --> reduceGeometry(0) R").faces.len(), 1);
    let r = rules("Lot --> reduceGeometry(2) R");
    let e = r.derive(&r.default_values(), StartShape::RectS, 0, &Limits::default()).unwrap_err().to_string();
    assert!(e.contains("tolerance from 0 to 1"), "{e}");
}

#[test]
fn comp_trim_planes_cut_inserted_geometry_on_the_bisectors() {
    // Esri's comp example: a 15 m wide, 2 m deep cube on the front of a 10 m cube is cut by the
    // vertical trim planes at its side edges, x from -z to 10 + z: 200 m³ of its 300.
    let x = "X --> s(15, '1, 2) center(xyz) primitiveCube() report(\"v\", geometry.volume) C";
    assert_eq!(reports(&format!("Lot --> s(10, 10, 10) primitiveCube() comp(f) {{ front : X }}\n{x}")), ["v=200"]);
    // With horizontal planes too, the top and bottom edges cut it as well.
    let src = format!("Lot --> s(10, 10, 10) primitiveCube() set(trim.horizontal, true) comp(f) {{ front : X }}\n{x}");
    let v: f64 = reports(&src)[0][2..].parse().unwrap();
    assert_close!(v, 488.0 / 6.0 + 110.0);
    // Without vertical planes, or for a face of `=`, nothing is cut.
    let src = format!("Lot --> s(10, 10, 10) primitiveCube() set(trim.vertical, false) comp(f) {{ front : X }}\n{x}");
    assert_eq!(reports(&src), ["v=300"]);
    assert_eq!(reports(&format!("Lot --> s(10, 10, 10) primitiveCube() comp(f) {{ front = X }}\n{x}")), ["v=300"]);
    let src = "Lot --> set(trim.vertical, false) report(\"t\", trim.horizontal + \",\" + trim.vertical) X";
    assert_eq!(reports(src), ["t=false,false"]);
    // The closed cut stays closed; a trimmed asset is no instance; `trim()` cuts as insertion does.
    let m = derive(&format!("Lot --> s(10, 10, 10) primitiveCube() comp(f) {{ front : X }}\n{x}"));
    assert!(area_vector(&faces_of(&m, "C")).length() < 1e-3);
    let src = "Lot --> s(10, 10, 10) primitiveCube() comp(f) { front : s(15, '1, 2) center(xyz) \
               i(\"builtin:cube\") report(\"i\", geometry.isInstanced()) }";
    assert_eq!(reports(src), ["i=false"]);
    // Extruded 2 m out from the front: x from -z to 10 + z for z in 0..2, 240 m³.
    let src = "Lot --> extrude(10) comp(f) { front : s('1.5, '1, 0) center(x) extrude(2) trim() \
               report(\"v\", geometry.volume) F }";
    assert_eq!(reports(src), ["v=240"]);
}

// ---------------------------------------------------------------- Boolean operations

/// Volume enclosed by faces (divergence theorem: exact for a closed, outward surface).
fn volume_of(faces: &[&thumbgal::model::Face]) -> f64 {
    faces.iter().map(|f| f64::from(f.polygon[0].dot(f.normal) * f.area) / 3.0).sum()
}

/// The colour a terminal gets from `color(hex)`.
fn color_of(hex: &str) -> [f32; 3] {
    derive(&format!("Lot --> color(\"{hex}\") X")).faces[0].color
}

/// Area of the 16-gon that `primitiveDisk` and `primitiveCylinder` make for a 10 m scope
/// (centre `(cx, cz)` in the xz-plane), inside the half-planes x <= 10 and z <= 0.
fn sixteen_gon_area_inside_the_lot(cx: f64, cz: f64) -> f64 {
    let mut poly: Vec<(f64, f64)> = (0..16)
        .map(|k| {
            let a = std::f64::consts::TAU * k as f64 / 16.0;
            (cx + 5.0 * a.cos(), cz + 5.0 * a.sin())
        })
        .collect();
    // Sutherland–Hodgman against x <= 10, then z <= 0.
    for inside in [|p: (f64, f64)| 10.0 - p.0, |p: (f64, f64)| -p.1] {
        let mut out = Vec::new();
        for i in 0..poly.len() {
            let (a, b) = (poly[i], poly[(i + 1) % poly.len()]);
            let (da, db) = (inside(a), inside(b));
            if da >= 0.0 {
                out.push(a);
            }
            if (da >= 0.0) != (db >= 0.0) {
                let t = da / (da - db);
                out.push((a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t));
            }
        }
        poly = out;
    }
    let n = poly.len();
    (0..n).map(|i| poly[i].0 * poly[(i + 1) % n].1 - poly[(i + 1) % n].0 * poly[i].1).sum::<f64>().abs() / 2.0
}

#[test]
fn subtract_a_cylinder_from_a_cube_and_the_other_way_round() {
    // Esri's "Order of operands": on the 10 m lot, a 10 m cube and a cylinder moved by (3, 3, 3).
    let src = |op: &str, a: &str, b: &str| {
        format!(
            "Lot --> {op} {{ {a} | {b} }}\nCube --> primitiveCube color(\"#0399F5\")\n\
             Cylinder --> t(3, 3, 3) primitiveCylinder color(\"#09DE1F\")"
        )
    };
    let solid = |op: &str, a: &str, b: &str| {
        let m = derive(&src(op, a, b));
        let faces: Vec<_> = m.faces.iter().collect();
        assert!(area_vector(&faces).length() < 1e-2, "{op} {{ {a} | {b} }} is not closed");
        (volume_of(&faces), m)
    };
    let cylinder = 0.5 * 16.0 * 25.0 * (std::f64::consts::TAU / 16.0).sin() * 10.0;
    // They overlap where the cylinder's 16-gon (centre (8, -2)) lies over the lot, from y = 3 to 10.
    let overlap = sixteen_gon_area_inside_the_lot(8.0, -2.0) * 7.0;
    assert_close!(solid("intersect", "Cube", "Cylinder").0, overlap);
    assert_close!(solid("union", "Cube", "Cylinder").0, 1000.0 + cylinder - overlap);
    let (left, m) = solid("subtract", "Cube", "Cylinder");
    assert_close!(left, 1000.0 - overlap);
    // Operand A gives the result its colour, and the shape its rule's name.
    assert!(m.faces.iter().all(|f| f.color == color_of("#0399F5")));
    assert_eq!(m.terminals, ["Lot"]);
    let (right, m) = solid("subtract", "Cylinder", "Cube");
    assert_close!(right, cylinder - overlap);
    assert!(m.faces.iter().all(|f| f.color == color_of("#09DE1F")));
    assert!(m.aabb().min.y >= 3.0 - 1e-4, "what is left of the cylinder lies above the cube's base");
}

#[test]
fn union_of_a_quad_and_a_disk_keeps_both_outlines() {
    // Esri's example: the lot's quad and a disk moved by (3, 0, 3), in both orders.
    let rules = "Quad --> primitiveQuad color(\"#0399F5\")\nCircle --> t(3, 0, 3) primitiveDisk color(\"#09DE1F\")";
    let disk = 0.5 * 16.0 * 25.0 * (std::f64::consts::TAU / 16.0).sin();
    let overlap = sixteen_gon_area_inside_the_lot(8.0, -2.0);
    for (a, b) in [("Quad", "Circle"), ("Circle", "Quad")] {
        let m = derive(&format!("Lot --> union {{ {a} | {b} }} Done.\n{rules}"));
        assert_close!(area_of(&m, "Done"), 100.0 + disk - overlap);
        // A without B, the overlap and B without A: one face each, all facing up.
        assert_eq!(m.faces.len(), 3, "{a} | {b}");
        assert!(m.faces.iter().all(|f| f.normal.y > 0.999));
        let b = m.aabb();
        assert_eq!((b.min.x, b.max.x, b.max.z), (0.0, 13.0, 3.0));
        let hex = if a == "Quad" { "#0399F5" } else { "#09DE1F" };
        assert!(m.faces.iter().all(|f| f.color == color_of(hex)));
    }
    let m = derive(&format!("Lot --> subtract {{ Quad | Circle }} Done.\n{rules}"));
    assert_close!(area_of(&m, "Done"), 100.0 - overlap);
    let m = derive(&format!("Lot --> intersect {{ Circle | Quad }} Done.\n{rules}"));
    assert_close!(area_of(&m, "Done"), overlap);
}

#[test]
fn operand_a_gives_the_result_its_attributes() {
    // Esri's example: each operand sets Height; the extrusion after the operation uses A's.
    let rules = "attr Height = 0\n\
                 Quad --> set(Height, 10) primitiveQuad\n\
                 Circle --> set(Height, 1) t(3, 0, 3) primitiveDisk";
    for (a, b, height) in [("Quad", "Circle", 10.0), ("Circle", "Quad", 1.0)] {
        let m = derive(&format!("Lot --> intersect {{ {a} | {b} }} extrude(Height) Mass.\n{rules}"));
        assert_close!(m.aabb().max.y, height);
        let overlap = sixteen_gon_area_inside_the_lot(8.0, -2.0);
        assert_close!(volume_of(&m.faces.iter().collect::<Vec<_>>()), overlap * height);
    }
}

#[test]
fn an_operand_of_several_shapes_is_unified_first() {
    // Esri's "Inlining of operands": a 2 m cube and, as B, three copies each moved by (1, 1, 1).
    let m = derive(
        "Lot --> s(2, 2, 2) primitiveCube union { Blue | t(1, 1, 1) Green t(1, 1, 1) Green t(1, 1, 1) Green }\n\
         Blue --> color(\"#0399F5\")\nGreen --> color(\"#09DE1F\")",
    );
    let faces: Vec<_> = m.faces.iter().collect();
    assert!(area_vector(&faces).length() < 1e-3);
    // Four 8 m³ cubes in a chain, each overlapping the next by a unit cube.
    assert_close!(volume_of(&faces), 4.0 * 8.0 - 3.0);
    assert_close!(m.total_area(), 4.0 * 24.0 - 3.0 * 6.0);
    // Shapes the operation would not touch are merged all the same; NIL adds nothing.
    let m = derive("Lot --> s(2, 2, 2) primitiveCube union { X. | t(5, 0, 0) X. t(0, 0, 5) X. NIL }");
    assert_close!(m.total_area(), 3.0 * 24.0);
    assert_eq!(m.terminals, ["Lot"]);
    // An operand that makes no shape is empty: nothing is left to intersect.
    assert!(derive("Lot --> primitiveCube intersect { X. | NIL }").faces.is_empty());
    // Operands are derived from the current shape, which goes on with the result.
    let m = derive(
        "Lot --> extrude(4) subtract { Mass. | s('0.5, '1, '0.5) t(0, 2, 0) } comp(f) { top : Top | bottom : Bottom }",
    );
    assert_close!(area_of(&m, "Top"), 75.0 + 25.0);
    assert_close!(area_of(&m, "Bottom"), 100.0);
}

#[test]
fn a_plane_minus_a_volume_is_the_plane_with_a_hole_over_a_pit() {
    // A 4 m cube centred on the lot, half below it: the lot loses its middle and gains the
    // cube's lower half turned inside out (a pit 2 m deep).
    let m = derive("Lot --> subtract { Plane. | Hole }\nHole --> s(4, 4, 4) center(xz) t(0, -2, 0) primitiveCube");
    let up: f64 = m.faces.iter().filter(|f| f.normal.y > 0.999).map(|f| f64::from(f.area)).sum();
    let side: f64 = m.faces.iter().filter(|f| f.normal.y.abs() < 1e-3).map(|f| f64::from(f.area)).sum();
    assert_close!(up, 100.0 - 16.0 + 16.0);
    assert_close!(side, 4.0 * 4.0 * 2.0);
    assert_close!(m.total_area(), up + side);
    assert_close!(m.aabb().min.y, -2.0);
    // The plane intersected with the cube: its middle and the cube's lower half, a closed box.
    let m = derive("Lot --> intersect { Plane. | Hole }\nHole --> s(4, 4, 4) center(xz) t(0, -2, 0) primitiveCube");
    let faces: Vec<_> = m.faces.iter().collect();
    assert!(area_vector(&faces).length() < 1e-3);
    assert_close!(volume_of(&faces), 32.0);
}

#[test]
fn esri_mass_modeling_intersects_an_envelope_with_a_sphere_and_drills_a_hole() {
    let m = derive_with(
        "Init --> intersect { Envelope | Sphere } subtract { CurrentMass. | Hole }\n\
         Envelope --> extrude(40)\n\
         Sphere --> s('1, 40, '2) center(z) t(0, '-0.2, 0) primitiveSphere\n\
         Hole --> s(16, 16, '1.2) center(z) t(30, 5, 0) rotateScope(-90, 0, 0) primitiveCylinder",
        StartShape::RectM,
    );
    let faces: Vec<_> = m.faces.iter().collect();
    assert!(area_vector(&faces).length() < 0.1, "{}", area_vector(&faces));
    let v = volume_of(&faces);
    // Inside the 30 × 40 × 30 envelope and less than the half of the sphere ellipsoid in it.
    let ellipsoid = 4.0 / 3.0 * std::f64::consts::PI * 15.0 * 20.0 * 30.0;
    assert!(v > 1000.0 && v < ellipsoid.min(30.0 * 40.0 * 30.0), "{v}");
    let b = m.aabb();
    assert!(b.min.y >= -1e-3 && b.max.y <= 40.0 + 1e-3 && b.min.x >= -1e-3 && b.max.x <= 30.0 + 1e-3, "{b:?}");
    // The shape goes on after the operations and ends as its rule's leaf.
    assert_eq!(m.terminals, ["Init"]);
}

#[test]
fn boolean_operations_reject_bad_forms_and_runaway_input() {
    let src = "Lot --> union { A. B. }";
    let e = parse_err(src);
    assert!(e.to_string().contains("expected `|` between the operands"), "{e}");
    assert!(parse_err("Lot --> union(2) { A. | B. }").to_string().contains("`union` takes 0"));
    // Operands nest (each a derivation on the thread's stack), but not without bound.
    let nested = "R(n) --> case n > 0 : union { R(n - 1) | t(n, 0, 0) primitiveCube X. } else : primitiveCube X.";
    let m = derive(&format!("Lot --> R(3)\n{nested}"));
    // Cubes moved by 0, 1, 2 and 3 m: one 13 m long box.
    assert_close!(m.total_area(), 2.0 * (130.0 + 130.0 + 100.0));
    assert_close!(volume_of(&m.faces.iter().collect::<Vec<_>>()), 1300.0);
    let src = format!("Lot --> R(40)\n{nested}");
    let e = derive_err(&src);
    assert!(e.to_string().contains("inline derivations nest more than 16 deep"), "{e}");
    // An operand of thousands of faces is refused, not cut for minutes.
    let e = derive_err("Lot --> union { split(x) { ~0.002 : X. }* | Y. }");
    assert!(e.to_string().contains("above the limit of 4096"), "{e}");
}

// ---------------------------------------------------------------- component tags, materials, inline

/// What the derivation's `print`s gave (start shape RectS, seed 0).
fn prints(src: &str) -> Vec<String> {
    let r = rules(src);
    let (_, trace) = r.derive_traced(&r.default_values(), StartShape::RectS, 0, &Limits::default()).unwrap();
    trace.prints
}

/// How many faces terminal `name` has.
fn count_of(m: &Model, name: &str) -> usize {
    faces_of(m, name).len()
}

#[test]
fn operations_apply_the_auto_tags_of_the_reference() {
    // cga_componentTags, "Auto-Tags": extrude, taper and the roofs.
    let m = derive(
        "Init --> extrude(4)\n comp(f) { isTagged(\"extrude.bottom\") : B | isTagged(\"extrude.side.outer\") : S\n\
         | isTagged(\"extrude.side.inner\") : I | isTagged(\"extrude.top\") : T }",
    );
    assert_eq!((count_of(&m, "B"), count_of(&m, "S"), count_of(&m, "I"), count_of(&m, "T")), (1, 4, 0, 1));
    assert_close!(area_of(&m, "S"), 160.0);
    let m = derive("Init --> taper(4) comp(f) { isTagged(\"taper.bottom\") : B | isTagged(\"taper.side\") : S }");
    assert_eq!((count_of(&m, "B"), count_of(&m, "S")), (1, 4));
    let roof = |op: &str| {
        derive(&format!(
            "Init --> {op}(byHeight, 4) RoofAutoTags1\n\
             RoofAutoTags1 --> comp(f) {{ isTagged(\"roof.bottom\") : B | isTagged(\"roof.side\") : S | isTagged(\"roof.top\") : T }}"
        ))
    };
    let gable = roof("roofGable");
    assert_eq!((count_of(&gable, "B"), count_of(&gable, "S"), count_of(&gable, "T")), (1, 2, 2));
    let hip = roof("roofHip");
    assert_eq!((count_of(&hip, "B"), count_of(&hip, "S"), count_of(&hip, "T")), (1, 0, 4));
    let pyramid = roof("roofPyramid");
    assert_eq!((count_of(&pyramid, "B"), count_of(&pyramid, "T")), (1, 4));
    // A shed's walls are its outer sides.
    let shed = derive("Init --> roofShed(byHeight, 4) comp(f) { isTagged(\"roof.side.outer\") : S | all : O }");
    assert_eq!(count_of(&shed, "S"), 3);
    // Envelope: the vertical walls below each base height, the slopes above, the top.
    let m = derive(
        "Init --> envelope(normal, 8, 2.5, 45, 3, 45, 2, 50, 2, 50)\n\
         comp(f) { isTagged(\"envelope.bottom\") : B | isTagged(\"envelope.side.base\") : W\n\
         | isTagged(\"envelope.side.slope\") : S | isTagged(\"envelope.top\") : T }",
    );
    assert_eq!((count_of(&m, "B"), count_of(&m, "W"), count_of(&m, "S")), (1, 4, 4));
    assert_eq!(m.faces.len(), count_of(&m, "B") + count_of(&m, "W") + count_of(&m, "S") + count_of(&m, "T"));
}

#[test]
fn face_tags_propagate_to_faces_built_on_them() {
    // "Face tag propagation": the roof's faces extruded keep their roof tags and get extrude's.
    let m = derive(
        "Init --> roofGable(byHeight, 4) extrude(1)\n\
         comp(f) { isTagged(\"roof.top\") && isTagged(\"extrude.top\") : RT | isTagged(\"roof\") && isTagged(\"extrude\") : R | all : X }",
    );
    assert_eq!(count_of(&m, "RT"), 2);
    assert_eq!(count_of(&m, "X"), 0);
    assert_eq!(count_of(&m, "R") + count_of(&m, "RT"), m.faces.len());
    // A split keeps the tags of the faces it cuts; the caps it adds have none (the Twist and Taper
    // example deletes them by their missing tag).
    let m = derive(
        "Init --> extrude(10) tag(\"Mass\") split(y) { 4 : Slice | ~1 : Slice }\n\
         Slice --> comp(f) { !isTagged(\"Mass\") : Cap | all : M }",
    );
    assert_eq!(count_of(&m, "Cap"), 2);
    assert_eq!(count_of(&m, "M"), 10);
    // An extrusion's second call replaces the first one's auto-tags.
    let p = prints("Init --> extrude(2) comp(f) { top : extrude(3) print(geometry.tags()) }");
    assert_eq!(p, ["(3)[extrude.bottom,extrude.side.outer,extrude.top]"]);
}

#[test]
fn tag_and_delete_tags_and_the_tag_queries() {
    let p = prints(
        "Init --> tag(\"Facade.Front\") tag(\"Mass\") print(geometry.tags) print(geometry.hasTags(\"Facade\"))\n\
         print(geometry.hasTags(\"Front\")) print(geometry.hasTags(\"?.Front\")) print(geometry.tags(\"Fac*\"))\n\
         tag(\"E\", edges) print(geometry.tags(\"\", edges)) print(geometry.hasTags(\"E\", faces))\n\
         deleteTags(\"Facade\") print(geometry.tags) deleteTags() print(geometry.hasTags())",
    );
    assert_eq!(
        p,
        ["(2)[Facade.Front,Mass]", "true", "false", "true", "(0)[]", "(1)[E]", "false", "(2)[E,Mass]", "false"]
    );
    // The wildcards are no part of a name.
    assert_eq!(prints("Init --> tag(\"a*b?\") print(geometry.tags)"), ["(1)[ab]"]);
    // `auto` tags an edge shape's edge and a point shape's vertex.
    let p = prints("Init --> comp(e) { 0 : tag(\"x\") print(geometry.tags(\"x\", edges)) }\n");
    assert_eq!(p, ["(1)[x]"]);
}

#[test]
fn edge_and_vertex_tags_follow_the_edges_and_select_components() {
    // A tagged edge's faces (extrude's sides) inherit its tags; isTagged(q, e) picks faces with
    // an edge so tagged or next to a face so tagged.
    let m = derive("Init --> tag(\"E\", edges) extrude(3) comp(f) { isTagged(\"E\") : W | all : O }");
    assert_eq!((count_of(&m, "W"), count_of(&m, "O")), (4, 2));
    let m = derive("Init --> extrude(3) comp(f) { isTagged(\"extrude.bottom\", e) : N | all : O }");
    assert_eq!((count_of(&m, "N"), count_of(&m, "O")), (5, 1));
    // comp(e) sees the tags of an edge's faces: the top's four edges.
    let m = derive(
        "Init --> extrude(3) comp(e) { isTagged(\"extrude.top\") : E | all : O }\n\
         E --> s('1, 0.1, 0.1) primitiveCube X\nO --> s('1, 0.1, 0.1) primitiveCube Y",
    );
    assert_eq!((count_of(&m, "X") / 6, count_of(&m, "Y") / 6), (4, 8));
    // Tagged vertices: the edges an extrusion grows from them inherit their tags; an edge is
    // `isTagged(q, v)` where one of its ends is.
    let cubes = "E --> s('1, 0.1, 0.1) primitiveCube X\nP --> s(0.1, 0.1, 0.1) primitiveCube Y";
    let count = |sel: &str, comp: &str, rule: &str| {
        let m = derive(&format!("Init --> tag(\"V\", vertices) extrude(3) comp({comp}) {{ {sel} : {rule} }}\n{cubes}"));
        m.faces.len() / 6
    };
    assert_eq!(count("isTagged(\"V\")", "e", "E"), 4);
    assert_eq!(count("isTagged(\"V\", v)", "e", "E"), 12);
    assert_eq!(count("isTagged(\"V\")", "v", "P"), 8);
    assert_eq!(count("isTagged(\"extrude.top\")", "v", "P"), 4);
}

#[test]
fn setback_tags_the_edges_of_its_strips_and_remainder() {
    let edge_cubes = "s('1, 0.1, 0.1) primitiveCube";
    let m = derive(&format!(
        "Init --> setback(4) {{ front : ShapeAutoTags }}\n\
         ShapeAutoTags --> comp(e) {{ isTagged(\"setback.front\") : F | isTagged(\"setback.side\") : S | isTagged(\"setback.back\") : B }}\n\
         F --> {edge_cubes} F.\nS --> {edge_cubes} S.\nB --> {edge_cubes} B."
    ));
    assert_eq!((count_of(&m, "F") / 6, count_of(&m, "S") / 6, count_of(&m, "B") / 6), (1, 2, 1));
    let m = derive(&format!(
        "Init --> setback(4) {{ front : NIL | remainder : RemainderAutoTags }}\n\
         RemainderAutoTags --> comp(e) {{ isTagged(\"setback.side\") : S | isTagged(\"setback.back\") : B | isTagged(\"setback.remainder\") : R }}\n\
         R --> {edge_cubes} R.\nS --> {edge_cubes} S.\nB --> {edge_cubes} B."
    ));
    assert_eq!((count_of(&m, "S") / 6, count_of(&m, "B") / 6, count_of(&m, "R") / 6), (2, 1, 1));
}

#[test]
fn logical_selector_expressions_are_evaluated_on_each_component() {
    // op_comp, "Logical selection expressions": static selectors in a logical expression.
    let m = derive("Init --> extrude(5) comp(f) { top || front = X. | all : Y. }");
    assert_eq!((count_of(&m, "X"), count_of(&m, "Y")), (2, 4));
    let m = derive("Init --> extrude(5) comp(f) { geometry.area() > 60 && !top : Big. | all : Y. }");
    assert_eq!(count_of(&m, "Big"), 1);
    // A user function as the selector.
    let m = derive(
        "mySel = geometry.isOriented(top) || geometry.nVertices == 3\nInit --> extrude(5) comp(f) { mySel : X. }",
    );
    assert_eq!(count_of(&m, "X"), 1);
    // An index expression still picks one face; setback's wraps around the edge count.
    let m = derive("attr i = 1\nInit --> extrude(5) comp(f) { i + 1 : X. }");
    assert_eq!(count_of(&m, "X"), 1);
    let m = derive("Init --> setback(2) { 4 + 1 : S. | remainder : R. }");
    assert_close!(area_of(&m, "S"), 20.0);
    // isTagged is a selector: it reads nothing elsewhere.
    let src = "Init --> extrude(1) print(isTagged(\"x\"))";
    assert_at(&derive_err(src), src, "isTagged", "selects components");
}

#[test]
fn the_comp_function_evaluates_its_values_on_each_component() {
    // func_comp's examples: vertex indices; edge lengths of the border; combined face edges.
    assert_eq!(prints("const array = comp(v) { all : comp.index }\nLot --> print(array)"), ["(4)[0,1,2,3]"]);
    assert_eq!(prints("Lot --> print(comp(e) { border : scope.sx })"), ["(4)[10,10,10,10]"]);
    assert_eq!(
        prints("Lot --> print(comp(fe) { front : comp.sel + comp.index | back = str(comp.index) })"),
        ["(4)[front0,,0,]"]
    );
    // The tagged area (inline's "Best of Two Alternatives").
    let p = prints("taggedArea(name) = sum(comp(f) { isTagged(name) : geometry.area })\nLot --> extrude(2) print(taggedArea(\"extrude.side\"))");
    assert_eq!(p, ["80"]);
}

#[test]
fn the_mesh_counts_shared_vertices_and_edges_once() {
    let p = prints("Lot --> print(geometry.nVertices) print(geometry.nEdges) primitiveCube print(geometry.nVertices) print(geometry.nEdges) print(geometry.nFaces)");
    assert_eq!(p, ["4", "4", "8", "12", "6"]);
}

/// Esri's material examples: a `.mtl` read with `readMaterial` and set with `setMaterial` colours
/// the shape; `set(material.*)` keeps other attributes as values; `getMaterial(shape, changed)`
/// captures what was set so that `setMaterial` can set it again; `resetMaterial()` goes back to
/// the default.
#[test]
fn materials_are_read_set_captured_and_reset() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("brick.mtl"), "newmtl brick\nKd 0.8 0.2 0.1\nd 0.5\n").unwrap();
    let derive_in = |src: &str| {
        let r = RuleSet::parse(src, "m.cga", dir.path()).unwrap_or_else(|e| panic!("{e}"));
        r.derive_traced(&r.default_values(), StartShape::RectS, 0, &Limits::default()).map_err(|e| e.to_string())
    };
    let (m, t) = derive_in(
        "Lot --> setMaterial(readMaterial(\"brick.mtl\")) report(\"read\", material.opacity) \
         report(\"name\", material.name + \" \" + material.doubleSided + \" \" + material.shininess) X \
         set(material.opacity, 0.25) report(\"set\", material.opacity) [ resetMaterial() Z ] \
         Again(getMaterial(shape, changed))\n\
         Again(captured) --> color(0, 0, 1) setMaterial(captured) report(\"again\", material.opacity) Y",
    )
    .unwrap();
    let reports: Vec<String> = t.reports.iter().map(|(k, v)| format!("{k}={v}")).collect();
    assert_eq!(reports, ["read=0.5", "name=brick true 1", "set=0.25", "again=0.25"]);
    assert_eq!(faces_of(&m, "X")[0].color, [0.8, 0.2, 0.1]);
    assert_eq!(faces_of(&m, "Y")[0].color, [0.8, 0.2, 0.1], "the captured material's colour replaces the blue");
    assert_eq!(faces_of(&m, "Z")[0].color, thumbgal::model::DEFAULT_COLOR);
    let e = derive_in("Lot --> setMaterial([\"bogus\", \"1\"]) X").unwrap_err();
    assert!(e.contains("unknown material attribute `bogus`") && e.contains("m.cga:1:9"), "{e}");
    let e = derive_in("Lot --> set(material.opacity, \"thin\") X").unwrap_err();
    assert!(e.contains("`opacity` takes a number"), "{e}");
}

/// Esri's `inline` examples: the leaf shapes of the operations become the current shape's
/// geometry, appended (`recompose`) or merged by union (`unify`), in one shape that rules go on
/// with; each face keeps its leaf's colour.
#[test]
fn inline_gathers_the_leaf_shapes_into_the_current_shape() {
    let src = "Lot --> inline { split(x) { 5 : color(1, 0, 0) extrude(2) A | 5 : extrude(4) B } } \
               report(\"s\", scope.sx + \",\" + scope.sy + \",\" + geometry.nFaces) Merged";
    assert_eq!(reports(src), ["s=10,4,12"]);
    let m = derive(src);
    assert_eq!(m.terminals, ["Merged"]);
    let red = faces_of(&m, "Merged").iter().filter(|f| f.color == [1.0, 0.0, 0.0]).count();
    assert_eq!(red, 6);
    assert_eq!(faces_of(&m, "Merged").iter().filter(|f| f.color == thumbgal::model::DEFAULT_COLOR).count(), 6);
    // unify: two touching boxes are one closed mass without the wall between them.
    let src = "Lot --> inline(unify) { split(x) { 5 : extrude(2) A | 5 : extrude(2) B } } \
               report(\"v\", geometry.volume) Merged";
    assert_eq!(reports(src), ["v=200"]);
    let m = derive(src);
    assert!(m.faces.len() < 12, "{} faces", m.faces.len());
    assert!(area_vector(&m.faces.iter().collect::<Vec<_>>()).length() < 1e-3, "closed");
    assert!(
        m.faces.iter().all(|f| f
            .polygon
            .iter()
            .all(|v| v.x.abs() < 1e-4 || (v.x - 10.0).abs() < 1e-4 || f.normal.x.abs() < 1e-4)),
        "no inner wall"
    );
    // Nothing left: an empty shape.
    assert!(derive("Lot --> inline { NIL } X").faces.is_empty());
}

/// Esri's `inline` mesh-topology example: a cube's faces inlined back into one shape share no
/// vertices when appended (the default) and their eight corners when recomposed; `inline Rule`
/// and `inline subdivision` are the other forms.
#[test]
fn inline_appends_or_recomposes_and_takes_a_rule_or_a_subdivision() {
    let count = |how: &str| {
        prints(&format!(
            "Lot --> primitiveCube() inline{how} comp(f) {{ all : color(comp.index / comp.total, 0, 0) X }} print(geometry.nVertices)"
        ))
    };
    assert_eq!(count(""), ["24"]);
    assert_eq!(count("(append)"), ["24"]);
    assert_eq!(count("(recompose)"), ["8"]);
    let m = derive("Lot --> inline Volumes Colorize\nVolumes --> split(x) { '0.5 : extrude(2) A | '0.5 : extrude(4) B }\nColorize --> color(1, 1, 0) Yellow");
    assert_eq!(m.terminals, ["Yellow"]);
    assert!(m.faces.iter().all(|f| f.color == [1.0, 1.0, 0.0]));
    assert_close!(m.aabb().max.y, 4.0);
    let src = "Lot --> inline(merge) { X }";
    assert_at(&parse_err(src), src, "merge", "bad merge strategy for `inline`");
}

/// Esri's `modify` examples: the selected components are edited in place and the geometry
/// reconnects; the rest stays, and the shape goes on as one.
#[test]
fn modify_edits_faces_edges_and_vertices_in_place() {
    // Tapered mass: the top shrinks to half around its centre, the facades slant up to it.
    let m = derive("Lot --> extrude(5) modify(f) { top : s('0.5, '0.5, '0.5) center(xy) X. } Mass");
    assert_eq!(m.terminals, ["Mass"]);
    assert_eq!(m.faces.len(), 6);
    assert_close!(volume(&m), 5.0 / 3.0 * (100.0 + 25.0 + 50.0));
    assert!(area_vector(&m.faces.iter().collect::<Vec<_>>()).length() < 1e-3, "closed");
    // A face replaced by nothing is gone.
    assert_eq!(derive("Lot --> extrude(5) modify(f) { top : NIL } Mass").faces.len(), 5);
    // Two top corners lifted by 2 m: the top slopes from 4 to 6 m across x.
    let m = derive(
        "Lot --> extrude(4) modify(v) { scope.ty > 3 && scope.tx > 5 : translate(rel, world, 0, 2, 0) X. } Mass",
    );
    assert_close!(m.aabb().max.y, 6.0);
    assert_close!(volume(&m), 400.0 + 100.0);
    assert!(area_vector(&m.faces.iter().collect::<Vec<_>>()).length() < 1e-3, "closed");
    // An edge split in two gives the face a corner where the pieces meet.
    assert_eq!(prints("Lot --> modify(e) { 0 : split(x) { ~1 : X. | ~1 : X. } } print(geometry.nVertices)"), ["5"]);
    let src = "Lot --> modify(g) { all : X }";
    assert_at(&parse_err(src), src, "g", "bad component type for `modify`");
}

/// `insertAlongUV` over the texture space a shape has here (its scope extent, as `split(u|v)`
/// uses): the asset spans the lot, `height` high, cut to the lot's outline.
#[test]
fn insert_along_uv_lays_the_asset_over_the_shape_and_cuts_it_to_the_outline() {
    let m = derive("Lot --> insertAlongUV(0, \"builtin:cube\", 2) X");
    assert_eq!(m.faces.len(), 6);
    assert_close!(m.aabb().max.y, 2.0);
    assert_close!(volume(&m), 200.0);
    assert!(area_vector(&m.faces.iter().collect::<Vec<_>>()).length() < 1e-3, "faces outwards, closed");
    // On a vertical face the height runs along its normal.
    let m = derive("Lot --> extrude(6) comp(f) { front : insertAlongUV(0, \"builtin:cube\", 1) F }");
    let (lo, hi) = bounds_of(&m, "F");
    assert_close!(hi.z - lo.z, 1.0);
    assert_close!(hi.y, 6.0);
    // A triangular lot: the cube over its box, cut at its hypotenuse.
    let m = derive_on_lot("Lot --> insertAlongUV(0, \"builtin:cube\", 3) X", &[(0.0, 0.0), (8.0, 0.0), (0.0, 8.0)]);
    assert!(m.faces.iter().flat_map(|f| &f.polygon).all(|v| v.x - v.z <= 8.0 + 1e-3), "inside the triangle");
    assert_close!(m.aabb().max.y, 3.0);
    let src = "Lot --> insertAlongUV(0, \"builtin:cube\", 1, sideways) X";
    assert_at(&parse_err(src), src, "sideways", "bad argument for `insertAlongUV`");
}

/// Esri's Facade Wizard files turn each facade with `alignScopeToGeometry(zUp, 0, 0)` before
/// splitting it in y: zUp puts the scope's z along the face normal (and, in files before 2012,
/// the selectors are quoted).
#[test]
fn align_scope_to_geometry_z_up_puts_z_along_the_normal() {
    let got = reports(
        "Lot --> extrude(6) comp(f) { front : alignScopeToGeometry(zUp, 0, 0) \
         report(\"s\", scope.sx + \",\" + scope.sy + \",\" + scope.sz) F }",
    );
    assert_eq!(got, ["s=10,6,0"]);
    let y_up = reports(
        "Lot --> extrude(6) comp(f) { front : alignScopeToGeometry(yUp, 0, 0) \
         report(\"s\", scope.sx + \",\" + scope.sy + \",\" + scope.sz) F }",
    );
    assert_eq!(y_up, ["s=10,0,6"]);
    let m = derive(
        "Lot --> extrude(6) comp(f) { front : alignScopeToGeometry(\"zUp\", \"auto\") split(y) { 2 : Floor }* }",
    );
    assert_eq!(faces_of(&m, "Floor").len(), 3);
}

/// Forms older or looser files use that CityEngine's compiler accepts: `rand` without
/// parentheses, `@Range` without values or on a constant (inspector hints), an envelope without
/// a direction (before 2013), and `getGeoCoord` in a scene without a geographic reference.
#[test]
fn older_forms_rand_without_parentheses_bare_ranges_undirected_envelopes_and_geo_coordinates() {
    let r = rules(
        "@Range()\nattr a = 2\n@Range(1, 5)\nconst c = 3\nattr h = 5\n\
         Lot --> report(\"r\", rand < 1) report(\"x\", getGeoCoord(X) + \",\" + getGeoCoord(Y)) \
         envelope(h, 0, 45, 0, 45) E",
    );
    assert!(r.params().iter().all(|p| p.name != "a"), "not sampled");
    assert!(r.notes().iter().any(|n| n.contains("`@Range` lists no values")), "{:?}", r.notes());
    assert!(r.notes().iter().any(|n| n.contains("`@Range` on a `const` is ignored")), "{:?}", r.notes());
    let (m, t) = r.derive_traced(&r.default_values(), StartShape::RectS, 0, &Limits::default()).unwrap();
    let got: Vec<String> = t.reports.iter().map(|(k, v)| format!("{k}={v}")).collect();
    assert_eq!(got, ["r=true", "x=0,10"]);
    let directed = derive("attr h = 5\nLot --> envelope(world.up, h, 0, 45, 0, 45) E");
    assert_close!(volume(&m), volume(&directed));
    let src = "Lot --> report(\"l\", getGeoCoord(lat)) X";
    assert!(rules(src).derive(&rules(src).default_values(), StartShape::RectS, 0, &Limits::default()).is_ok());
}

/// Context and edge-attribute queries need other lots and scene data that a derivation here does
/// not have: they answer CityEngine's values for none (rank 0, and the defaults 0, "" and false).
#[test]
fn context_compare_and_edge_attributes_answer_the_values_for_no_context() {
    let got = reports(
        "Lot --> label(\"b\") report(\"rank\", contextCompare(inter, \"b\", world.highest)) \
         report(\"e\", edgeAttr.getFloat(\"w\") + \",\" + edgeAttr.getString(\"c\") + \",\" + edgeAttr.getBool(\"f\")) \
         setTagsFromEdgeAttrs() X",
    );
    assert_eq!(got, ["rank=0", "e=0,,false"]);
}

/// `set(pivot.*)` moves and turns the pivot as `pivot.*` reads it, and `1.` (a float written
/// without digits after its point, as older files do) is 1.
#[test]
fn set_pivot_attributes_and_floats_with_a_bare_point() {
    let got = reports(
        "Lot --> set(pivot.px, 2) set(pivot.oy, 90) set(pivot.ox, 0) \
         report(\"p\", pivot.px + \",\" + rint(pivot.oy)) report(\"f\", rand(1.,1.)) X",
    );
    assert_eq!(got, ["p=2,90", "f=1"]);
}

/// A shape without an area (here a lot scaled to nothing) gets nothing from operations that
/// build on its faces, as in CityEngine: a located warning and an empty shape the rules go on
/// with. A shape those operations cannot take for another reason still stops the derivation.
#[test]
fn operations_on_a_shape_without_an_area_build_nothing_with_a_warning() {
    let src = "Lot --> s(0, 0, 0) extrude(3) roofHip(30) X";
    let r = rules(src);
    let m = r.derive(&r.default_values(), StartShape::RectS, 0, &Limits::default()).unwrap();
    assert!(m.faces.is_empty());
    let w = r.warnings();
    assert!(w.iter().any(|w| w.starts_with("test.cga:1:20:") && w.contains("it builds nothing")), "{w:?}");
    let src = "Lot --> extrude(3) roofHip(30) X";
    assert_at(&derive_err(src), src, "roofHip", "closed mass");
}
