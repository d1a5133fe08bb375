//! The start shape of a derivation: its scope and geometry, and the built-ins that attribute
//! defaults and constants see on it.

use super::eval::ShapeVars;
use super::geom::{Geometry, Scope};
use super::StartShape;
use glam::DVec3;

/// The scope and geometry of a start shape (`footprint` is the file's shape for
/// `StartShape::Footprint`).
pub fn start_geometry(start: StartShape, footprint: Option<&super::Footprint>) -> (Scope, Geometry) {
    let side = start.size();
    let unit_square =
        || vec![DVec3::new(0., 0., 1.), DVec3::new(1., 0., 1.), DVec3::new(1., 0., 0.), DVec3::new(0., 0., 0.)];
    match start {
        StartShape::Point => {
            (Scope::world_aligned(DVec3::ZERO, DVec3::ZERO), Geometry::new(vec![unit_square()], false))
        }
        StartShape::LineS | StartShape::LineM | StartShape::LineL => {
            (Scope::world_aligned(DVec3::ZERO, DVec3::new(side, 0.0, 0.0)), Geometry::new(vec![unit_square()], false))
        }
        StartShape::RectS | StartShape::RectM | StartShape::RectL => (
            // First edge along +x at the origin, counter-clockwise seen from above: the lot lies
            // at z <= 0 and its first edge is the scope's +z side.
            Scope::world_aligned(DVec3::new(0.0, 0.0, -side), DVec3::new(side, 0.0, side)),
            Geometry::new(vec![unit_square()], false),
        ),
        StartShape::CubeS | StartShape::CubeM | StartShape::CubeL => (
            Scope::world_aligned(DVec3::new(0.0, 0.0, -side), DVec3::splat(side)),
            super::primitives::get("cube").cloned().unwrap_or_default(),
        ),
        StartShape::Footprint => match footprint {
            Some(f) => (f.scope, f.geom.clone()),
            None => start_geometry(StartShape::RectM, None),
        },
    }
}

/// The built-ins of a start shape, for attribute defaults and constants.
pub fn start_vars<'a>(start: &'a (Scope, Geometry), shape: StartShape) -> ShapeVars<'a> {
    ShapeVars {
        scope: &start.0,
        pivot: None,
        trim_on: super::trim::DEFAULT_SWITCHES,
        geom: &start.1,
        split_index: 0.0,
        split_total: 1.0,
        comp_index: 0.0,
        comp_total: 1.0,
        comp_sel: "",
        color: crate::model::DEFAULT_COLOR,
        initial_origin: start.0.origin.to_array(),
        initial_name: shape.name(),
        seedian: 0.0,
        start_rule: "",
        instanced: false,
        tree_key: Default::default(),
        component: None,
        color_set: false,
        material: &[],
    }
}
