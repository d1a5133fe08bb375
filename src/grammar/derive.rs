//! The interpreter: runs rules on shapes with an explicit work stack (no recursion, so the depth
//! limit, not the thread's stack, bounds a derivation) and emits terminal shapes into a Model.

use super::ast::*;
use super::budget::{self, Budget};
use super::diag::Diag;
use super::eval::{self, parse_hex, Env, ShapeVars};
use super::geom::{self, fit, Geometry, Scope};
use super::ops::{self, Entry, SizeSpec};
use super::rng::{mix64, Rng};
use super::{Limits, ParamValues, RuleSet, StartShape, Trace, Value};
use crate::model::{Model, DEFAULT_COLOR};
use glam::{DMat3, DVec3};
use std::rc::Rc;
use std::sync::Arc;

pub struct RuntimeError {
    pub diag: Diag,
    pub rule: String,
}

#[derive(Clone)]
struct Shape<'r> {
    scope: Scope,
    geom: Rc<Geometry>,
    color: [f32; 3],
    rng: Rng,
    children: u64,
    split: (f64, f64),
    comp: (f64, f64),
    /// The selector text of the `comp` part that made this shape (`comp.sel`).
    comp_sel: &'r str,
    /// Values of every declaration as this shape sees them (`set` changes them for its subtree).
    attrs: Rc<Vec<Value>>,
    /// The geometry the last `i()` inserted: while `geom` is still it, the shape is an instance
    /// (`geometry.isInstanced`).
    instance: Option<Rc<Geometry>>,
}

impl<'r> Shape<'r> {
    fn vars<'s>(&'s self, initial: &'s Initial<'_>) -> ShapeVars<'s> {
        ShapeVars {
            scope: &self.scope,
            geom: &self.geom,
            split_index: self.split.0,
            split_total: self.split.1,
            comp_index: self.comp.0,
            comp_total: self.comp.1,
            comp_sel: self.comp_sel,
            color: self.color,
            initial_origin: initial.origin,
            initial_name: initial.name,
            seedian: initial.seed as f64,
            instanced: self.instance.as_ref().is_some_and(|g| Rc::ptr_eq(g, &self.geom)),
            start_rule: initial.start_rule,
        }
    }

    /// A copy whose random stream is derived from this shape's state and the child's index.
    fn child(&mut self) -> Shape<'r> {
        let index = self.children;
        self.children += 1;
        Shape { rng: self.rng.child(index), children: 0, ..self.clone() }
    }
}

enum Target2<'r> {
    Rule(usize, Vec<Value>),
    Terminal(&'r str),
}

struct Task<'r> {
    shape: Shape<'r>,
    target: Target2<'r>,
    depth: usize,
    /// The successor that created the task (errors about the task point here).
    span: Span,
    /// Rule whose body contained that successor.
    caller: usize,
    /// Bytes the budget counts for this task while it is pending (`budget::task_bytes`).
    held: usize,
}

/// What `initialShape.*` and `seedian` read.
struct Initial<'a> {
    origin: [f64; 3],
    name: &'static str,
    seed: u64,
    start_rule: &'a str,
}

struct Interp<'a> {
    rs: &'a RuleSet,
    initial: Initial<'a>,
    limits: &'a Limits,
    budget: Budget,
    model: Model,
    shapes: usize,
    stack: Vec<Task<'a>>,
    /// What `print` and `report` gave, when the caller asked for it.
    trace: Option<Trace>,
    /// The initial shape's scope and geometry (`resetGeometry`).
    start: (Scope, Rc<Geometry>),
    /// Colours `color` has parsed, by their text: rules pass the same few attribute or constant
    /// strings to `color` for most of their terminals. Only texts that parse are kept: at most
    /// 9 bytes, below `budget::TRACKED_BYTES`, so holding them changes no budget.
    colors: Vec<(Arc<str>, [f32; 3])>,
}

/// Everything a body runs with: the rule (for errors and terminal names) and its arguments.
struct Frame<'f> {
    rule: usize,
    params: &'f [Value],
    depth: usize,
}

type R<T> = Result<T, RuntimeError>;

/// Distinct colours [`Interp::colors`] keeps: a linear search stays cheaper than parsing.
const MAX_CACHED_COLORS: usize = 16;

/// Derives one model; with `traced`, also what its `print`s and `report`s gave and the values
/// of its attributes.
pub fn run(
    rs: &RuleSet,
    values: &ParamValues,
    start: StartShape,
    seed: u64,
    limits: &Limits,
    traced: bool,
) -> Result<(Model, Option<Trace>), RuntimeError> {
    let mut root_rng = Rng::new(seed);
    let start_geom = start_geometry(start, rs.footprint.as_ref());
    let mut decls: Vec<Value> = rs.defaults.clone();
    for (d, v) in rs.file.decls.iter().zip(decls.iter_mut()) {
        if let Some(given) = values.get(&d.name) {
            *v = given.clone();
        }
    }
    // Constants follow the actual attribute values: evaluated per derivation, in dependency order
    // (a constant read before its turn, through a cycle, is evaluated where it is read).
    let budget = Budget::new(limits);
    let vars = super::check::start_vars(&start_geom, start);
    let file = &rs.file;
    let warn = |m: String| rs.warn(m);
    let files = eval::Files { workspace: &rs.workspace, dir: &file.units[0].dir, warn: &warn };
    let is_attr = |i: usize| !file.decls[i].is_const;
    let lazy = eval::LazyDecls::new(&file.decls, &file.funcs, &vars, &budget, files, decls, is_attr);
    for &i in &rs.order {
        lazy.force(i, &mut root_rng)
            .map_err(|diag| RuntimeError { diag, rule: format!("const {}", file.decls[i].name) })?;
    }
    let decls = lazy.into_values();
    let trace = traced.then(|| {
        let attrs = rs.file.decls.iter().zip(decls.iter()).filter(|(d, _)| !d.is_const);
        Trace { attributes: attrs.map(|(d, v)| (d.name.clone(), v.clone())).collect(), ..Trace::default() }
    });
    let start_rule = &rs.file.rules[rs.start_rule].name;
    let initial = Initial { origin: start_geom.0.origin.to_array(), name: start.name(), seed, start_rule };
    let start_shape = (start_geom.0, Rc::new(start_geom.1));
    let shape = Shape {
        scope: start_shape.0,
        geom: start_shape.1.clone(),
        color: DEFAULT_COLOR,
        rng: Rng::new(mix64(seed)),
        children: 0,
        split: (0.0, 1.0),
        comp: (0.0, 1.0),
        comp_sel: "",
        attrs: Rc::new(decls),
        instance: None,
    };
    let model = Model::new();
    let mut it = Interp {
        rs,
        initial,
        limits,
        budget,
        model,
        shapes: 1,
        stack: Vec::new(),
        trace,
        start: start_shape,
        colors: Vec::new(),
    };
    let start_rule = rs.start_rule;
    let span = rs.file.rules[start_rule].span.clone();
    it.push_task(shape, Target2::Rule(start_rule, Vec::new()), 1, span, start_rule)?;
    while let Some(task) = it.stack.pop() {
        it.budget.pop_pending(task.held);
        it.task(task)?;
    }
    if let Some(trace) = &mut it.trace {
        trace.work = it.budget.work();
    }
    Ok((it.model, it.trace))
}

/// Sets the scope's size along axis `k`; a negative size extends the scope the other way from
/// its origin along that axis, as a primitive's does.
fn set_scope_size(scope: &mut Scope, k: usize, v: f64) {
    if v < 0.0 {
        scope.origin += scope.axes[k] * v;
    }
    scope.size[k] = v.abs();
}

/// The scope and geometry of a start shape (`footprint` is the file's shape for
/// `StartShape::Footprint`).
pub fn start_geometry(start: StartShape, footprint: Option<&super::Footprint>) -> (Scope, Geometry) {
    let side = start.size();
    let unit_square =
        || vec![DVec3::new(0., 0., 1.), DVec3::new(1., 0., 1.), DVec3::new(1., 0., 0.), DVec3::new(0., 0., 0.)];
    match start {
        StartShape::Point => {
            (Scope::world_aligned(DVec3::ZERO, DVec3::ZERO), Geometry { polys: vec![unit_square()], closed: false })
        }
        StartShape::LineS | StartShape::LineM | StartShape::LineL => (
            Scope::world_aligned(DVec3::ZERO, DVec3::new(side, 0.0, 0.0)),
            Geometry { polys: vec![unit_square()], closed: false },
        ),
        StartShape::RectS | StartShape::RectM | StartShape::RectL => (
            // First edge along +x at the origin, counter-clockwise seen from above: the lot lies
            // at z <= 0 and its first edge is the scope's +z side.
            Scope::world_aligned(DVec3::new(0.0, 0.0, -side), DVec3::new(side, 0.0, side)),
            Geometry { polys: vec![unit_square()], closed: false },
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

/// Why an asset inserts nothing: a path that would leave the workspace is refused
/// (an error); one that is absent or unreadable is missing (a warning, as in CityEngine).
enum AssetError {
    Refused(String),
    Missing(String),
}

impl<'a> Interp<'a> {
    fn err(&self, rule: usize, diag: Diag) -> RuntimeError {
        RuntimeError { diag, rule: self.rs.file.rules[rule].name.clone() }
    }

    fn at(&self, rule: usize, span: &Span, message: impl Into<String>) -> RuntimeError {
        self.err(rule, Diag::new(message, span.clone()))
    }

    fn count_shape(&mut self, rule: usize, span: &Span) -> R<()> {
        self.shapes += 1;
        if self.shapes > self.limits.max_shapes {
            return Err(self.err(
                rule,
                Diag::new(
                    format!("the derivation exceeds the limit of {} shapes", self.limits.max_shapes),
                    span.clone(),
                )
                .note("a split or rule creates shapes without bound"),
            ));
        }
        Ok(())
    }

    /// Queues a rule or terminal on `shape`, counting what the pending task holds.
    fn push_task(&mut self, shape: Shape<'a>, target: Target2<'a>, depth: usize, span: Span, caller: usize) -> R<()> {
        let args = match &target {
            Target2::Rule(_, args) => args.as_slice(),
            Target2::Terminal(_) => &[],
        };
        let held = budget::task_bytes(std::mem::size_of::<Task>(), args);
        self.budget.push_pending(held).map_err(|x| self.err(caller, x.at(&span)))?;
        self.stack.push(Task { shape, target, depth, span, caller, held });
        Ok(())
    }

    fn task(&mut self, task: Task<'a>) -> R<()> {
        match task.target {
            Target2::Terminal(name) => self.emit(&task.shape, name, task.caller, &task.span),
            Target2::Rule(rule_index, args) => {
                if task.depth > self.limits.max_depth {
                    return Err(self.err(
                        task.caller,
                        Diag::new(
                            format!(
                                "the derivation exceeds the depth limit of {} at rule `{}`",
                                self.limits.max_depth, self.rs.file.rules[rule_index].name
                            ),
                            task.span.clone(),
                        )
                        .note("is the rule recursive without an end?"),
                    ));
                }
                let rs = self.rs;
                let rule = &rs.file.rules[rule_index];
                let mut shape = task.shape;
                let mut args = args;
                for (_, value) in &rule.locals {
                    let v =
                        self.value(value, &mut shape, &Frame { rule: rule_index, params: &args, depth: task.depth })?;
                    args.push(v);
                }
                let frame = Frame { rule: rule_index, params: &args, depth: task.depth };
                let pending_from = self.stack.len();
                let seq = self.choose(&rule.body, &mut shape, &frame)?;
                let parent = shape.scope;
                let produced = self.seq(seq, &mut shape, &frame, &parent)?;
                if !produced {
                    self.emit(&shape, &rule.name, rule_index, &rule.span)?;
                }
                // Tasks were pushed in body order; reverse them so they run in that order.
                self.stack[pending_from..].reverse();
                Ok(())
            }
        }
    }

    /// The sequence a body runs on `shape`: the body itself, or the branch its choices take.
    fn choose(&self, mut body: &'a Body, shape: &mut Shape<'a>, frame: &Frame) -> R<&'a Seq> {
        loop {
            match body {
                Body::Seq(seq) => return Ok(seq),
                Body::Stochastic { branches, otherwise } => {
                    let roll = shape.rng.next_f64() * 100.0;
                    let mut acc = 0.0;
                    body = otherwise;
                    for (p, b) in branches {
                        acc += self.num(p, shape, frame)?;
                        if roll < acc {
                            body = b;
                            break;
                        }
                    }
                }
                Body::Cases { branches, otherwise } => {
                    body = otherwise;
                    for (c, b) in branches {
                        if self.boolean(c, shape, frame)? {
                            body = b;
                            break;
                        }
                    }
                }
            }
        }
    }

    fn emit(&mut self, shape: &Shape<'a>, name: &str, rule: usize, span: &Span) -> R<()> {
        let t = self.model.terminal_id(name);
        // Line geometry (the edges `comp(e)` makes) has no area to draw.
        for p in shape.geom.polys.iter().filter(|p| p.len() >= 3) {
            let mut world = Vec::with_capacity(p.len());
            for &n in p {
                let v = shape.scope.world_point(n);
                if !crate::model::coordinate_in_range(v) {
                    return Err(self.at(
                        rule,
                        span,
                        format!(
                            "terminal `{name}` has a vertex at {}, outside the ±{} m a model may span",
                            crate::model::format_point(v),
                            crate::model::MAX_COORDINATE
                        ),
                    ));
                }
                world.push(v.as_vec3());
            }
            self.model.push_polygon(world, t, shape.color);
        }
        if self.model.faces.len() > self.limits.max_faces {
            return Err(self.at(rule, span, format!("the model exceeds the limit of {} faces", self.limits.max_faces)));
        }
        Ok(())
    }

    /// Evaluates `e` on `shape` with a copy of its stream (`advance` stores the stream back).
    fn eval_on<T>(
        &self,
        e: &Expr,
        shape: &mut Shape<'a>,
        frame: &Frame,
        advance: bool,
        f: fn(&Expr, &Env, &mut Rng) -> Result<T, Diag>,
    ) -> R<T> {
        let mut rng = shape.rng;
        let calls = std::cell::Cell::new(0);
        let vars = shape.vars(&self.initial);
        let env = Env {
            decls: eval::Decls::Ready(&shape.attrs),
            funcs: &self.rs.file.funcs,
            params: frame.params,
            shape: &vars,
            calls: &calls,
            budget: &self.budget,
            files: eval::Files {
                workspace: &self.rs.workspace,
                dir: &self.rs.file.units[self.rs.file.rules[frame.rule].unit].dir,
                warn: &|m| self.rs.warn(m),
            },
        };
        let v = f(e, &env, &mut rng).map_err(|d| self.err(frame.rule, d))?;
        if advance {
            shape.rng = rng;
        }
        Ok(v)
    }

    fn value(&self, e: &Expr, shape: &mut Shape<'a>, frame: &Frame) -> R<Value> {
        self.eval_on(e, shape, frame, true, eval::eval)
    }

    fn num(&self, e: &Expr, shape: &Shape<'a>, frame: &Frame) -> R<f64> {
        // Branch probabilities draw (if they use `rand`) from a copy of the stream, so the
        // shape's own stream is the same whichever branch is taken.
        let mut copy = shape.clone();
        self.eval_on(e, &mut copy, frame, false, eval::num)
    }

    fn number(&self, e: &Expr, shape: &mut Shape<'a>, frame: &Frame) -> R<f64> {
        self.eval_on(e, shape, frame, true, eval::num)
    }

    fn boolean(&self, e: &Expr, shape: &mut Shape<'a>, frame: &Frame) -> R<bool> {
        self.eval_on(e, shape, frame, true, eval::boolean)
    }

    fn string(&self, e: &Expr, shape: &mut Shape<'a>, frame: &Frame) -> R<Arc<str>> {
        self.eval_on(e, shape, frame, true, eval::string)
    }

    /// Runs a part (of a split, comp or offset) on a new shape; an empty result emits the shape
    /// under the rule's name.
    fn part(&mut self, seq: &'a Seq, mut shape: Shape<'a>, frame: &Frame, span: &Span) -> R<()> {
        self.count_shape(frame.rule, span)?;
        self.budget.made_geometry(&shape.geom).map_err(|x| self.err(frame.rule, x.at(span)))?;
        let parent = shape.scope;
        if !self.seq(seq, &mut shape, frame, &parent)? {
            let name = &self.rs.file.rules[frame.rule].name;
            self.emit(&shape, name, frame.rule, span)?;
        }
        Ok(())
    }

    /// Runs a sequence; returns whether it produced anything (a successor, a part, or NIL).
    fn seq(&mut self, seq: &'a Seq, shape: &mut Shape<'a>, frame: &Frame, parent: &Scope) -> R<bool> {
        let mut produced = false;
        for item in seq {
            match &item.kind {
                ItemKind::Nil => produced = true,
                ItemKind::Push(inner) => {
                    let mut copy = shape.child();
                    let scope = shape.scope;
                    produced |= self.seq(inner, &mut copy, frame, &scope)?;
                }
                ItemKind::Choice(body) => {
                    let branch = self.choose(body, shape, frame)?;
                    produced |= self.seq(branch, shape, frame, parent)?;
                }
                ItemKind::Successor { name, args, target } => {
                    produced = true;
                    self.count_shape(frame.rule, &item.span)?;
                    let child = shape.child();
                    let target = match target {
                        Target::Rule(i) => {
                            let mut values = Vec::with_capacity(args.len());
                            for a in args {
                                values.push(self.value(a, shape, frame)?);
                            }
                            Target2::Rule(*i, values)
                        }
                        Target::Terminal | Target::Unresolved => Target2::Terminal(name),
                    };
                    self.push_task(child, target, frame.depth + 1, item.span.clone(), frame.rule)?;
                }
                ItemKind::Op(op) => {
                    // An operation costs one unit and one per vertex it works on.
                    let vertices: usize = shape.geom.polys.iter().map(Vec::len).sum();
                    let over = |me: &Self, x: budget::Exceeded| me.err(frame.rule, x.at(&item.span));
                    self.budget.spend(1 + vertices as u64).map_err(|x| over(self, x))?;
                    produced |= self.op(op, &item.span, shape, frame, parent)?;
                    self.budget.made_geometry(&shape.geom).map_err(|x| over(self, x))?;
                }
            }
        }
        Ok(produced)
    }

    fn op(&mut self, op: &'a Op, span: &Span, shape: &mut Shape<'a>, frame: &Frame, parent: &Scope) -> R<bool> {
        let fail = |me: &Self, m: String| me.at(frame.rule, span, m);
        match op {
            Op::Extrude(axis, h) => {
                let h = self.number(h, shape, frame)?;
                let dir = match axis {
                    ExtrudeAxis::Normal => None,
                    ExtrudeAxis::World(a) => Some([DVec3::X, DVec3::Y, DVec3::Z][a.index()]),
                };
                let (scope, g) = ops::extrude(&shape.scope, &shape.geom, dir, h).map_err(|m| fail(self, m))?;
                shape.scope = scope;
                shape.geom = Rc::new(g);
            }
            Op::Roof { kind, by_height, slope, rest } => {
                let x = self.number(slope, shape, frame)?;
                let slope = if *by_height { ops::Slope::Height(x) } else { ops::Slope::Angle(x) };
                let overhang = match (kind, rest.first()) {
                    (RoofKind::Gable | RoofKind::Hip, Some(e)) => self.number(e, shape, frame)?,
                    _ => 0.0,
                };
                if matches!(kind, RoofKind::Gable | RoofKind::Hip) {
                    let work = ops::skeleton_work(&shape.scope, &shape.geom);
                    self.budget.spend(work).map_err(|x| self.err(frame.rule, x.at(span)))?;
                }
                let (scope, g) =
                    ops::roof(&shape.scope, &shape.geom, *kind, slope, overhang).map_err(|m| fail(self, m))?;
                shape.scope = scope;
                shape.geom = Rc::new(g);
            }
            Op::Split { axis, area, items } => {
                self.split(*axis, *area, items, span, shape, frame)?;
                return Ok(true);
            }
            Op::Comp { kind, parts } => {
                let with_border =
                    parts.iter().any(|p| matches!(p.sel, CompSel::Sel(Selector::Inside | Selector::Border)));
                // Expression selectors give face indices (negative or fractional ones select nothing).
                // Both lists stay unallocated for the common comp without such parts.
                let mut indices = Vec::new();
                if parts.iter().any(|p| matches!(p.sel, CompSel::Index(_))) {
                    for p in parts {
                        indices.push(match &p.sel {
                            CompSel::Index(e) => {
                                let i = self.number(e, shape, frame)?;
                                (i >= 0.0 && i.fract() == 0.0).then_some(i as usize)
                            }
                            CompSel::Sel(_) => None,
                        });
                    }
                }
                let faces = match kind {
                    CompFnKind::Faces => ops::comp_faces(&shape.scope, &shape.geom, with_border),
                    CompFnKind::Edges => ops::comp_edges(&shape.scope, &shape.geom),
                    CompFnKind::FaceEdges => ops::comp_face_edges(&shape.scope, &shape.geom),
                    CompFnKind::Vertices => ops::comp_vertices(&shape.scope, &shape.geom),
                };
                // Each component goes to the first part that selects it; as in CGA, `comp.index` and
                // `comp.total` count the components of that part (a `sel = ...` shape is 0 of 1).
                let chosen: Vec<Option<usize>> = faces
                    .iter()
                    .enumerate()
                    .map(|(index, (class, _))| {
                        parts.iter().enumerate().position(|(k, p)| match p.sel {
                            CompSel::Index(_) => indices[k] == Some(index),
                            CompSel::Sel(sel) => ops::selects(sel, index, class),
                        })
                    })
                    .collect();
                let mut per_part = vec![0usize; parts.len()];
                for k in chosen.iter().flatten() {
                    per_part[*k] += 1;
                }
                let mut seen = vec![0usize; parts.len()];
                // Faces for `sel = ...` parts, gathered into one shape each after the loop.
                let mut combined: Vec<Option<(Scope, Vec<geom::Poly>)>> =
                    if parts.iter().any(|p| p.combine) { vec![None; parts.len()] } else { Vec::new() };
                for ((_, (scope, g)), k) in faces.into_iter().zip(chosen) {
                    let Some(k) = k else { continue };
                    let part = &parts[k];
                    if part.combine {
                        let entry = combined[k].get_or_insert_with(|| (scope, Vec::new()));
                        entry.1.extend(g.world(&scope));
                        continue;
                    }
                    let mut child = shape.child();
                    child.scope = scope;
                    child.geom = Rc::new(g);
                    child.comp = (seen[k] as f64, per_part[k] as f64);
                    seen[k] += 1;
                    child.comp_sel = &part.name;
                    self.part(&part.body, child, frame, span)?;
                }
                for (part, faces) in parts.iter().zip(combined) {
                    let Some((first, polys)) = faces else { continue };
                    let (scope, g) = fit(polys, first.axes, false, first.origin);
                    let mut child = shape.child();
                    child.scope = scope;
                    child.geom = Rc::new(g);
                    child.comp = (0.0, 1.0);
                    child.comp_sel = &part.name;
                    self.part(&part.body, child, frame, span)?;
                }
                return Ok(true);
            }
            Op::Setback { distance, parts } => {
                let edges = ops::setback_edges(&shape.scope, &shape.geom);
                let total = edges.len();
                // One distance for all edges, or (CGA's per-edge form) a float array with one per
                // edge; an edge past the array's end is not set back.
                let per_edge: Vec<f64> = match self.value(distance, shape, frame)? {
                    Value::Num(d) => vec![d; total],
                    Value::Array(a) if a.elem == super::ElemType::Num => (0..total)
                        .map(|i| match a.items.get(i) {
                            Some(Value::Num(d)) => *d,
                            _ => 0.0,
                        })
                        .collect(),
                    other => {
                        return Err(fail(
                            self,
                            format!(
                                "`setback` takes a distance or a float array of per-edge distances, found a {}",
                                other.type_name()
                            ),
                        ))
                    }
                };
                // Each edge goes to the first part whose selector picks it (CGA wraps indices
                // around the edge count); a distance of 0 or less sets nothing back.
                let mut indices = Vec::new();
                for p in parts {
                    indices.push(match &p.sel {
                        CompSel::Index(e) => {
                            let i = self.number(e, shape, frame)?;
                            (total > 0 && i.is_finite()).then(|| (i.floor() as i64).rem_euclid(total as i64) as usize)
                        }
                        CompSel::Sel(Selector::Index(i)) => (total > 0).then_some(*i % total.max(1)),
                        CompSel::Sel(_) => None,
                    });
                }
                let owner: Vec<Option<usize>> = edges
                    .iter()
                    .enumerate()
                    .map(|(index, class)| {
                        parts.iter().enumerate().position(|(k, p)| match p.sel {
                            CompSel::Index(_) | CompSel::Sel(Selector::Index(_)) => indices[k] == Some(index),
                            CompSel::Sel(sel) => ops::selects(sel, index, class),
                        })
                    })
                    .collect();
                let distances: Vec<f64> =
                    owner.iter().zip(&per_edge).map(|(o, &d)| if o.is_some() && d > 0.0 { d } else { 0.0 }).collect();
                let (strips, rest) = ops::setback(&shape.scope, &shape.geom, &distances);
                let axes = shape.scope.axes;
                for (k, part) in parts.iter().enumerate() {
                    let polys: Vec<geom::Poly> = if part.sel == CompSel::Sel(Selector::Remainder) {
                        rest.clone()
                    } else {
                        strips.iter().filter(|(edge, _)| owner[*edge] == Some(k)).map(|(_, p)| p.clone()).collect()
                    };
                    let groups: Vec<Vec<geom::Poly>> =
                        if part.combine { vec![polys] } else { polys.into_iter().map(|p| vec![p]).collect() };
                    for group in groups.into_iter().filter(|g| !g.is_empty()) {
                        let (scope, g) = fit(group, axes, false, shape.scope.origin);
                        let mut child = shape.child();
                        child.scope = scope;
                        child.geom = Rc::new(g);
                        child.comp_sel = &part.name;
                        self.part(&part.body, child, frame, span)?;
                    }
                }
                return Ok(true);
            }
            Op::InnerRect { edge, parts } => {
                let faces = shape.geom.world(&shape.scope);
                let found = super::inner_rect::inner_rectangles(&shape.scope, &faces, *edge);
                let axes = shape.scope.axes;
                let Some(parts) = parts else {
                    let rects: Vec<_> = found.into_iter().filter_map(|(r, _)| r).collect();
                    let (scope, g) = fit(rects, axes, false, shape.scope.origin);
                    shape.scope = scope;
                    shape.geom = Rc::new(g);
                    return Ok(false);
                };
                let (mut rects, mut rests) = (Vec::new(), Vec::new());
                for (r, rest) in found {
                    rects.extend(r);
                    rests.extend(rest);
                }
                for part in parts {
                    let polys = if part.remainder { &rests } else { &rects };
                    let groups: Vec<Vec<_>> = if part.combine {
                        vec![polys.clone()]
                    } else {
                        polys.iter().map(|p| vec![p.clone()]).collect()
                    };
                    for group in groups.into_iter().filter(|g| !g.is_empty()) {
                        let (scope, g) = fit(group, axes, false, shape.scope.origin);
                        let mut child = shape.child();
                        child.scope = scope;
                        child.geom = Rc::new(g);
                        self.part(&part.body, child, frame, span)?;
                    }
                }
                return Ok(true);
            }
            Op::Offset { distance, keep, parts } => {
                let d = self.number(distance, shape, frame)?;
                let (inside, border) = ops::offset(&shape.scope, &shape.geom, d).map_err(|m| fail(self, m))?;
                match parts {
                    None if keep.is_some() => {
                        let piece = if *keep == Some(OffsetPart::Inside) { inside } else { border };
                        let (scope, g) =
                            piece.unwrap_or_else(|| (shape.scope, Geometry { polys: Vec::new(), closed: false }));
                        shape.scope = scope;
                        shape.geom = Rc::new(g);
                    }
                    None => {
                        let mut polys = Vec::new();
                        for (s, g) in inside.iter().chain(border.iter()) {
                            polys.extend(g.world(s));
                        }
                        let (scope, g) = fit(polys, shape.scope.axes, false, shape.scope.origin);
                        shape.scope = scope;
                        shape.geom = Rc::new(g);
                    }
                    Some(parts) => {
                        for (which, seq) in parts {
                            let piece = match which {
                                OffsetPart::Inside => &inside,
                                OffsetPart::Border => &border,
                            };
                            if let Some((scope, g)) = piece {
                                let mut child = shape.child();
                                child.scope = *scope;
                                child.geom = Rc::new(g.clone());
                                self.part(seq, child, frame, span)?;
                            }
                        }
                        return Ok(true);
                    }
                }
            }
            Op::Translate { abs, frame: coords, args } => {
                let mut d = [0.0; 3];
                for (k, a) in args.iter().enumerate() {
                    let v = self.number(&a.expr, shape, frame)?;
                    d[k] = if a.kind == SizeKind::Rel { v * shape.scope.size[k] } else { v };
                }
                let s = &mut shape.scope;
                let v = DVec3::from_array(d);
                let world = match coords {
                    super::ast::Frame::Scope => s.axes[0] * v.x + s.axes[1] * v.y + s.axes[2] * v.z,
                    super::ast::Frame::World => v,
                };
                if *abs {
                    s.origin = match coords {
                        super::ast::Frame::Scope => s.origin + world,
                        super::ast::Frame::World => world,
                    };
                } else {
                    s.origin += world;
                }
            }
            Op::Rotate { abs, frame: coords, pivot, args } => {
                let mut a = [0.0; 3];
                for (k, e) in args.iter().enumerate() {
                    a[k] = self.number(e, shape, frame)?.to_radians();
                }
                let r = DMat3::from_rotation_x(a[0]) * DMat3::from_rotation_y(a[1]) * DMat3::from_rotation_z(a[2]);
                let before = shape.scope;
                let m = match (abs, coords) {
                    (false, super::ast::Frame::Scope) => before.matrix() * r,
                    (false, super::ast::Frame::World) => r * before.matrix(),
                    (true, _) => r,
                };
                // Re-orthonormalise so long rotation chains cannot drift.
                let x = m.x_axis.normalize();
                let y = (m.y_axis - x * m.y_axis.dot(x)).normalize();
                shape.scope.axes = [x, y, x.cross(y)];
                if *pivot == Pivot::ScopeCenter {
                    let c = before.center();
                    let turn = shape.scope.matrix() * before.matrix().transpose();
                    shape.scope.origin = c + turn * (before.origin - c);
                }
            }
            Op::Scatter { on_surface, count, gaussian, body } => {
                let n = self.number(count, shape, frame)?;
                let n = if n > 0.0 { n.round() } else { 0.0 };
                if n > self.limits.max_shapes as f64 {
                    return Err(fail(
                        self,
                        format!("`scatter` of {n} points, above the limit of {} shapes", self.limits.max_shapes),
                    ));
                }
                let size = shape.scope.size;
                let spread = match gaussian {
                    None => None,
                    Some((mean, deviation)) => {
                        let sd = match deviation {
                            None => size * 0.16,
                            Some(a) => {
                                let v = self.number(&a.expr, shape, frame)?;
                                if a.kind == SizeKind::Rel {
                                    size * v
                                } else {
                                    DVec3::splat(v)
                                }
                            }
                        };
                        Some((*mean, sd.abs()))
                    }
                };
                let mut rng = shape.rng;
                let points = ops::scatter(&shape.scope, &shape.geom, *on_surface, n as usize, spread, &mut rng);
                shape.rng = rng;
                let point = Rc::new(start_geometry(StartShape::Point, None).1);
                for scope in points {
                    let mut child = shape.child();
                    child.scope = scope;
                    child.geom = point.clone();
                    self.part(body, child, frame, span)?;
                }
                return Ok(true);
            }
            Op::Taper(h) => {
                let h = self.number(h, shape, frame)?;
                let (scope, g) = ops::taper(&shape.scope, &shape.geom, h).map_err(|m| fail(self, m))?;
                shape.scope = scope;
                shape.geom = Rc::new(g);
            }
            Op::Envelope { max_height, sides } => {
                let h = self.number(max_height, shape, frame)?;
                let edges = ops::setback_edges(&shape.scope, &shape.geom);
                // Front, back, right, left; or both sides, then one pair for left and right.
                let mut per_edge = vec![(0.0, 90.0); edges.len()];
                if let [(base, angle)] = sides.as_slice() {
                    let (b, a) = (self.value(base, shape, frame)?, self.value(angle, shape, frame)?);
                    if let (Value::Array(b), Value::Array(a)) = (&b, &a) {
                        for (k, slot) in per_edge.iter_mut().enumerate() {
                            let get = |arr: &super::Array, d: f64| match arr.items.get(k) {
                                Some(Value::Num(x)) => *x,
                                _ => d,
                            };
                            *slot = (get(b, 0.0), get(a, 90.0));
                        }
                    } else if let (Value::Num(b), Value::Num(a)) = (b, a) {
                        ops::envelope_sides(&edges, &mut per_edge, &[(b, a)]);
                    } else {
                        return Err(fail(self, "`envelope` takes numbers, or arrays of one per edge".to_owned()));
                    }
                } else {
                    let mut pairs = Vec::with_capacity(sides.len());
                    for (base, angle) in sides {
                        pairs.push((self.number(base, shape, frame)?, self.number(angle, shape, frame)?));
                    }
                    ops::envelope_sides(&edges, &mut per_edge, &pairs);
                }
                let work = ops::skeleton_work(&shape.scope, &shape.geom);
                self.budget.spend(work).map_err(|x| self.err(frame.rule, x.at(span)))?;
                let (scope, g) = ops::envelope(&shape.scope, &shape.geom, h, &per_edge).map_err(|m| fail(self, m))?;
                shape.scope = scope;
                shape.geom = Rc::new(g);
            }
            Op::AlignScopeToBBox(first, second) => {
                let (scope, g) = ops::align_to_bbox(&shape.scope, &shape.geom, first.index(), second.index());
                shape.scope = scope;
                shape.geom = Rc::new(g);
            }
            Op::Convexify => {
                if let Some(g) = ops::convexify(&shape.geom) {
                    shape.geom = Rc::new(g);
                }
            }
            Op::Footprint => {
                let (scope, g) = ops::footprint(&shape.scope, &shape.geom);
                shape.scope = scope;
                shape.geom = Rc::new(g);
            }
            Op::ResetGeometry => {
                shape.scope = self.start.0;
                shape.geom = self.start.1.clone();
            }
            Op::Mirror(flags) => {
                let mut flip = [false; 3];
                for (k, e) in flags.iter().enumerate() {
                    flip[k] = self.boolean(e, shape, frame)?;
                }
                if flip.contains(&true) {
                    shape.geom = Rc::new(ops::mirror(&shape.geom, flip));
                }
            }
            Op::RotateScope(args) => {
                let mut a = [0.0; 3];
                for (k, e) in args.iter().enumerate() {
                    a[k] = self.number(e, shape, frame)?.to_radians();
                }
                let m = shape.scope.matrix()
                    * DMat3::from_rotation_x(a[0])
                    * DMat3::from_rotation_y(a[1])
                    * DMat3::from_rotation_z(a[2]);
                let x = m.x_axis.normalize();
                let y = (m.y_axis - x * m.y_axis.dot(x)).normalize();
                let world = shape.geom.world(&shape.scope);
                let (scope, g) = fit(world, [x, y, x.cross(y)], shape.geom.closed, shape.scope.origin);
                shape.scope = scope;
                shape.geom = Rc::new(g);
            }
            Op::AlignScopeToGeometry { face, edge } => {
                let face = match face {
                    Some(e) => Some(self.number(e, shape, frame)?),
                    None => None,
                };
                let edge = match edge {
                    EdgeChoice::Index(e) => ops::EdgePick::Index(self.number(e, shape, frame)?),
                    EdgeChoice::Longest => ops::EdgePick::Longest,
                    EdgeChoice::Shortest => ops::EdgePick::Shortest,
                };
                let (scope, g) =
                    ops::align_to_geometry(&shape.scope, &shape.geom, face, edge).map_err(|m| fail(self, m))?;
                shape.scope = scope;
                shape.geom = Rc::new(g);
            }
            Op::Primitive(kind, args) => {
                let mut v = Vec::with_capacity(args.len());
                for e in args {
                    v.push(self.number(e, shape, frame)?);
                }
                let (size, g) = ops::primitive(*kind, &v, shape.scope.size).map_err(|m| fail(self, m))?;
                for k in 0..3 {
                    if size[k] < 0.0 {
                        shape.scope.origin += shape.scope.axes[k] * size[k];
                    }
                }
                shape.scope.size = size.abs();
                shape.geom = Rc::new(g);
            }
            Op::Set(target, e) => {
                let v = self.value(e, shape, frame)?;
                match target {
                    SetTarget::Attr(name, Var::Attr(i)) => {
                        let current = &shape.attrs[*i];
                        if !current.same_type(&v) {
                            return Err(fail(
                                self,
                                format!("`set` gives `{name}` (a {}) a {}", current.type_name(), v.type_name()),
                            ));
                        }
                        Rc::make_mut(&mut shape.attrs)[*i] = v;
                        self.budget.made_attrs(&shape.attrs).map_err(|x| self.err(frame.rule, x.at(span)))?;
                    }
                    SetTarget::Attr(name, _) => return Err(fail(self, format!("`set` of unknown attribute `{name}`"))),
                    SetTarget::ColorChannel(k) => match v {
                        Value::Num(x) if (0.0..=1.0).contains(&x) => shape.color[*k] = x as f32,
                        other => return Err(fail(self, format!("colour components must lie in [0, 1], got {other}"))),
                    },
                    SetTarget::ColorHex => {
                        let text = v.to_string();
                        shape.color = parse_hex(&text)
                            .ok_or_else(|| fail(self, format!("bad colour \"{text}\", expected \"#rrggbb\"")))?;
                    }
                    SetTarget::ScopeOrigin(axis) | SetTarget::ScopeSize(axis) | SetTarget::ScopeAngle(axis) => {
                        let Value::Num(x) = v else {
                            return Err(fail(self, format!("`set` of a scope attribute needs a number, got {v}")));
                        };
                        let k = axis.index();
                        match target {
                            SetTarget::ScopeOrigin(_) => shape.scope.origin[k] = x,
                            SetTarget::ScopeSize(_) => set_scope_size(&mut shape.scope, k, x),
                            _ => {
                                let mut angles = shape.scope.euler_degrees();
                                angles[k] = x;
                                let [a, b, c] = angles.map(f64::to_radians);
                                let m =
                                    DMat3::from_rotation_x(a) * DMat3::from_rotation_y(b) * DMat3::from_rotation_z(c);
                                shape.scope.axes = [m.x_axis, m.y_axis, m.z_axis];
                            }
                        }
                    }
                }
            }
            Op::Print(e) => {
                let v = self.value(e, shape, frame)?;
                if let Some(trace) = &mut self.trace {
                    trace.prints.push(v.to_string());
                }
            }
            Op::Report(key, value) => {
                let key = self.value(key, shape, frame)?.to_string();
                let v = self.value(value, shape, frame)?;
                if let Some(trace) = &mut self.trace {
                    trace.reports.push((key, v));
                }
            }
            Op::Ignored(_) => {}
            Op::Unsupported { message, .. } => {
                return Err(self.err(
                    frame.rule,
                    Diag::new(message.clone(), span.clone())
                        .note("see rules/README.md for the operations it implements"),
                ))
            }
            Op::Scale(args) => {
                let mut size = shape.scope.size;
                for (k, a) in args.iter().enumerate() {
                    let v = self.number(&a.expr, shape, frame)?;
                    size[k] = if a.kind == SizeKind::Rel { v * shape.scope.size[k] } else { v };
                }
                for (k, v) in size.to_array().into_iter().enumerate() {
                    set_scope_size(&mut shape.scope, k, v);
                }
            }
            Op::Center(axes) => {
                let delta = parent.center() - shape.scope.center();
                for (k, on) in axes.iter().enumerate() {
                    if *on {
                        let ax = shape.scope.axes[k];
                        shape.scope.origin += ax * delta.dot(ax);
                    }
                }
            }
            Op::AlignScopeToAxes => {
                let aligned =
                    shape.scope.axes.iter().zip([DVec3::X, DVec3::Y, DVec3::Z]).all(|(a, w)| a.dot(w) > 1.0 - 1e-12);
                if !aligned {
                    let world = shape.geom.world(&shape.scope);
                    let (scope, g) = fit(world, [DVec3::X, DVec3::Y, DVec3::Z], shape.geom.closed, shape.scope.origin);
                    shape.scope = scope;
                    shape.geom = Rc::new(g);
                }
            }
            Op::Insert(e) => {
                let name = self.string(e, shape, frame)?;
                let (g, natural) = match super::primitives::get(&name) {
                    Some(g) => (Arc::new(g.clone()), DVec3::ONE),
                    None => match self.asset(&name, frame.rule) {
                        Ok(asset) => (Arc::new(asset.0.clone()), asset.1),
                        Err(AssetError::Refused(m)) => return Err(fail(self, m)),
                        Err(AssetError::Missing(m)) => {
                            // CityEngine warns and inserts nothing; so does this engine.
                            self.rs.warn(m);
                            shape.geom = Rc::new(Geometry { polys: Vec::new(), closed: false });
                            return Ok(false);
                        }
                    },
                };
                shape.scope.size = ops::insert_size(shape.scope.size, natural);
                shape.geom = Rc::new(Arc::unwrap_or_clone(g));
                shape.instance = Some(shape.geom.clone());
            }
            Op::ColorHex(e) => {
                let s = self.string(e, shape, frame)?;
                shape.color = match self.colors.iter().find(|(k, _)| Arc::ptr_eq(k, &s) || **k == *s) {
                    Some(&(_, c)) => c,
                    None => {
                        let c = parse_hex(&s)
                            .ok_or_else(|| fail(self, format!("bad colour \"{s}\", expected \"#rrggbb\"")))?;
                        if self.colors.len() < MAX_CACHED_COLORS {
                            self.colors.push((s, c));
                        }
                        c
                    }
                };
            }
            Op::ColorRgb(es) => {
                for (k, e) in es.iter().enumerate() {
                    let v = self.number(e, shape, frame)?;
                    if !(0.0..=1.0).contains(&v) {
                        return Err(fail(self, format!("colour components must lie in [0, 1], got {v}")));
                    }
                    shape.color[k] = v as f32;
                }
            }
        }
        Ok(false)
    }

    /// Loads asset `rel`, named in rule `rule`: relative to that rule's file, as CityEngine does.
    fn asset(&self, rel: &str, rule: usize) -> Result<Arc<(Geometry, DVec3)>, AssetError> {
        let dir = &self.rs.file.units[self.rs.file.rules[rule].unit].dir;
        let path = self.rs.workspace.resolve(dir, rel).map_err(|e| match e {
            super::workspace::PathError::Outside => {
                AssetError::Refused(format!("asset path \"{rel}\" leaves the workspace and the project"))
            }
            super::workspace::PathError::Missing => AssetError::Missing(format!(
                "cannot open asset \"{rel}\" (relative to {}, the project or the workspace); nothing inserted",
                dir.display()
            )),
        })?;
        let mut cache = self.rs.assets.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(hit) = cache.get(&path) {
            return hit.clone().map_err(AssetError::Missing);
        }
        let loaded = (self.rs.workspace.load_asset(&path))
            .map_err(|e| format!("cannot load asset \"{rel}\": {e}; nothing inserted"))
            .and_then(|m| ops::asset_geometry(&m).ok_or_else(|| format!("asset \"{rel}\" has no faces")))
            .map(Arc::new);
        cache.insert(path, loaded.clone());
        loaded.map_err(AssetError::Missing)
    }

    fn split(
        &mut self,
        axis: SplitAxis,
        area: bool,
        items: &'a [SplitItem],
        span: &Span,
        shape: &mut Shape<'a>,
        frame: &Frame,
    ) -> R<()> {
        let size = shape.scope.size;
        let (ax, normalized) = match axis {
            SplitAxis::Scope(a) => (a.index(), false),
            // Texture space: u and v run along the scope's in-plane axes (`ops::uv_axis`).
            SplitAxis::Uv { v, normalized } => (ops::uv_axis(size, v), normalized),
        };
        // `splitArea` lays its parts out over the area, then cuts where each boundary's area is;
        // a `uvSpace` split lays them out over [0, 1], then scales them to the scope.
        let len = if area {
            ops::area_below(&shape.scope, &shape.geom, ax, size[ax])
        } else if normalized {
            1.0
        } else {
            size[ax]
        };
        let mut entries: Vec<Entry<&Seq>> = Vec::with_capacity(items.len());
        for it in items {
            match it {
                SplitItem::Part { size, body } => entries.push(Entry::Part(self.size(size, shape, frame)?, body)),
                SplitItem::Repeat(inner, _) => {
                    let mut parts = Vec::with_capacity(inner.len());
                    for p in inner {
                        if let SplitItem::Part { size, body } = p {
                            parts.push((self.size(size, shape, frame)?, body));
                        }
                    }
                    entries.push(Entry::Repeat(parts));
                }
            }
        }
        let pieces = ops::layout(&entries, len, self.limits.max_shapes);
        if pieces.len() > self.limits.max_shapes {
            return Err(self.at(
                frame.rule,
                span,
                format!(
                    "the split makes {} pieces, above the limit of {} shapes",
                    pieces.len(),
                    self.limits.max_shapes
                ),
            ));
        }
        let total = pieces.len() as f64;
        for (index, (a, b, body)) in pieces.into_iter().enumerate() {
            let (a, b) = if area {
                (ops::cut_at_area(&shape.scope, &shape.geom, ax, a), ops::cut_at_area(&shape.scope, &shape.geom, ax, b))
            } else if normalized {
                (a * size[ax], b * size[ax])
            } else {
                (a, b)
            };
            let (scope, g) = ops::slab(&shape.scope, &shape.geom, ax, a, b);
            let mut child = shape.child();
            child.scope = scope;
            child.geom = Rc::new(g);
            child.split = (index as f64, total);
            self.part(body, child, frame, span)?;
        }
        Ok(())
    }

    fn size(&self, a: &Arg, shape: &mut Shape<'a>, frame: &Frame) -> R<SizeSpec> {
        let value = self.number(&a.expr, shape, frame)?;
        if value < 0.0 {
            return Err(
                self.err(frame.rule, Diag::new(format!("split sizes must be >= 0, got {value}"), a.expr.span.clone()))
            );
        }
        Ok(SizeSpec { kind: a.kind, value })
    }
}
