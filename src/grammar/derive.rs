//! The interpreter: runs rules on shapes with an explicit work stack (no recursion, so the depth
//! limit, not the thread's stack, bounds a derivation) and emits terminal shapes into a Model.

use super::ast::*;
use super::budget::{self, Budget};
use super::csg;
use super::diag::Diag;
use super::eval::{self, parse_hex, Env, ShapeVars};
use super::faces::Face;
use super::geom::{self, fit, Geometry, Scope};
use super::ops::{self, Entry, SizeSpec};
use super::rng::{mix64, Rng};
use super::start::start_geometry;
use super::trim::{SharedEdges, TrimPlane};
use super::{Limits, ParamValues, RuleSet, StartShape, Trace, Value};
use crate::model::{Model, DEFAULT_COLOR};
use glam::{DMat3, DVec3};
use std::rc::Rc;
use std::sync::Arc;

pub struct RuntimeError {
    pub diag: Diag,
    pub rule: String,
}

/// Material attributes set on a shape other than its colour: (name, value text), sorted by name.
type MaterialAttrs = Vec<(Arc<str>, Arc<str>)>;

/// The faces a `sel = ...` part of `comp` gathers: the first face's scope, the world polygons and
/// their faces' data.
type GatheredFaces = (Scope, Vec<geom::Poly>, Vec<Face>);

#[derive(Clone)]
struct Shape<'r> {
    scope: Scope,
    /// Shared: it changes far less often than shapes are copied.
    pivot: Rc<geom::Pivot>,
    geom: Rc<Geometry>,
    color: [f32; 3],
    /// Whether the shape's colour was set (`color`, `set(material.color...)`): it is then drawn
    /// over the colours its geometry's faces carry, as CityEngine's shape material overrides
    /// the geometry's.
    color_set: bool,
    /// The shape's other material attributes that were set (`set(material.*)`, `setMaterial`),
    /// by name, sorted: they change nothing drawn, and `getMaterial` reads them.
    material: Option<Rc<MaterialAttrs>>,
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
    /// The node of the shape tree this shape's rule runs as ([`Interp::tree`]); the shapes a rule
    /// makes on its way (split parts, copies in `[ ]`) keep it, as CityEngine's key does.
    key: u32,
    /// The trim planes of the face `comp(f)` made this shape (or an ancestor) from.
    trim: Option<Rc<[TrimPlane]>>,
    /// Whether horizontal and vertical trim planes apply (`trim.horizontal`, `trim.vertical`).
    trim_on: [bool; 2],
}

/// What a terminal draws: the shape's scope, geometry and colour.
struct Drawn {
    scope: Scope,
    geom: Rc<Geometry>,
    color: [f32; 3],
    color_set: bool,
}

/// The colour polygon `i` of `geom` is drawn in: its face's material, unless the shape's colour
/// (`color`) was set.
fn face_color(geom: &Geometry, i: usize, color: [f32; 3], color_set: bool) -> [f32; 3] {
    match geom.face(i).and_then(|f| f.color) {
        Some(c) if !color_set => c,
        _ => color,
    }
}

impl Drawn {
    fn face_color(&self, i: usize) -> [f32; 3] {
        face_color(&self.geom, i, self.color, self.color_set)
    }
}

impl<'r> Shape<'r> {
    fn face_color(&self, i: usize) -> [f32; 3] {
        face_color(&self.geom, i, self.color, self.color_set)
    }

    /// What the shape draws as a terminal, sharing its geometry.
    fn drawn(&self) -> Drawn {
        Drawn { scope: self.scope, geom: self.geom.clone(), color: self.color, color_set: self.color_set }
    }

    fn vars<'s>(&'s self, initial: &'s Initial<'_>, tree: &'s [(u32, u32)]) -> ShapeVars<'s> {
        ShapeVars {
            scope: &self.scope,
            pivot: Some(&self.pivot),
            trim_on: self.trim_on,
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
            tree_key: eval::TreeKey { nodes: tree, at: self.key },
            component: None,
            color_set: self.color_set,
            material: self.material.as_deref().map_or(&[], Vec::as_slice),
        }
    }

    /// Sets material attribute `name` (not a colour channel) to `text`.
    fn set_material(&mut self, name: &str, text: String) {
        let attrs = Rc::make_mut(self.material.get_or_insert_with(Default::default));
        match attrs.binary_search_by(|(n, _)| (**n).cmp(name)) {
            Ok(i) => attrs[i].1 = Arc::from(text),
            Err(i) => attrs.insert(i, (Arc::from(name), Arc::from(text))),
        }
    }

    /// Cuts the geometry with the enabled trim planes, in place; returns whether it cut any.
    fn trim(&mut self) -> bool {
        let Some(planes) = &self.trim else { return false };
        let Some(cut) = super::trim::apply(planes, self.trim_on, &self.scope, &self.geom) else { return false };
        self.geom = Rc::new(cut);
        true
    }

    /// A copy whose random stream is derived from this shape's state and the child's index.
    fn child(&mut self) -> Shape<'r> {
        let index = self.children;
        self.children += 1;
        Shape { rng: self.rng.child(index), children: 0, ..self.clone() }
    }
}

/// What a task does.
enum Work<'r> {
    /// Runs rule `.1` with arguments `.2` on the shape.
    Rule(Shape<'r>, usize, Vec<Value>),
    /// A terminal of an inline derivation: the whole shape is a leaf of it.
    Leaf(Shape<'r>, &'r str),
    /// A terminal drawn into the model: only what it draws is kept, no copy of the shape.
    Draw(Drawn, &'r str),
}

struct Task<'r> {
    work: Work<'r>,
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
    /// The shape tree, one node per rule invocation: (parent node, index among its children).
    /// Eight bytes per shape, bounded by `Limits::max_shapes`.
    tree: Vec<(u32, u32)>,
    /// Successors the running rule has created so far: the next one's index in the tree.
    rule_children: u32,
    /// The leaf shapes of the inline derivations under way, innermost last ([`Interp::derive_leaves`]):
    /// `emit` gathers a shape there instead of drawing it.
    inlined: Vec<Vec<Shape<'a>>>,
    /// Terminal names emitted so far, by their place in the rule files' text, and their ids.
    terminal_ids: Vec<(&'a str, u32)>,
}

/// Everything a body runs with: the rule (for errors and terminal names) and its arguments.
struct Frame<'f> {
    rule: usize,
    params: &'f [Value],
    depth: usize,
}

type R<T> = Result<T, RuntimeError>;

/// A part of a split pattern: its body and, in `splitAndSetbackPerimeter`, its depth.
type SplitPart<'a> = (&'a Seq, Option<&'a Expr>);

/// A number as `eval::num` reads it, but a NaN (which it reads as 0 with a warning).
fn plain_number(v: Value) -> Option<f64> {
    match v {
        Value::Num(n) if !n.is_nan() => Some(n),
        _ => None,
    }
}

/// Distinct colours [`Interp::colors`] keeps: a linear search stays cheaper than parsing.
const MAX_CACHED_COLORS: usize = 16;

/// Inline derivations (Boolean operands) nested in one another: each is a call on the
/// thread's stack, not a task on the work stack.
const MAX_NESTED_INLINE: usize = 16;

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
    let vars = super::start::start_vars(&start_geom, start);
    let file = &rs.file;
    let warn = |span: Option<&Span>, m: String| rs.warn_from(span, m);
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
        pivot: Rc::new(geom::Pivot::initial(DVec3::from_array(initial.origin))),
        geom: start_shape.1.clone(),
        color: DEFAULT_COLOR,
        color_set: false,
        material: None,
        rng: Rng::new(mix64(seed)),
        children: 0,
        split: (0.0, 1.0),
        comp: (0.0, 1.0),
        comp_sel: "",
        attrs: Rc::new(decls),
        instance: None,
        key: 0,
        trim: None,
        trim_on: super::trim::DEFAULT_SWITCHES,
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
        tree: vec![(u32::MAX, 0)],
        rule_children: 0,
        inlined: Vec::new(),
        terminal_ids: Vec::new(),
    };
    let start_rule = rs.start_rule;
    let span = rs.file.rules[start_rule].span.clone();
    it.push_task(Work::Rule(shape, start_rule, Vec::new()), 1, span, start_rule)?;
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

/// One number per edge from a float array; `missing` past its end.
fn per_edge_values(a: &super::Array, total: usize, missing: f64) -> Vec<f64> {
    (0..total)
        .map(|i| match a.items.get(i) {
            Some(Value::Num(d)) => *d,
            _ => missing,
        })
        .collect()
}

/// The pivot `comp` gives a component: at its first vertex, along its scope's axes.
/// Leaf shapes' geometry in world coordinates, as operands of the Boolean operations.
fn world_operands(leaves: &[Shape]) -> Vec<csg::Operand> {
    leaves.iter().map(|s| csg::Operand { polys: s.geom.world(&s.scope), closed: s.geom.closed }).collect()
}

/// The attribute values all the leaf shapes of an `inline` or a Boolean operand agree on, if
/// they do (where they differ, the current shape keeps its own).
fn agreed_attrs(leaves: &[Shape]) -> Option<Rc<Vec<Value>>> {
    let first = leaves.first()?;
    leaves.iter().all(|s| Rc::ptr_eq(&s.attrs, &first.attrs) || s.attrs == first.attrs).then(|| first.attrs.clone())
}

/// The components of `comp` and `modify` of the shape's geometry, and what kind they are.
fn components(
    kind: CompFnKind,
    with_border: bool,
    shape: &Shape,
) -> (Vec<(ops::FaceKind, ops::Shaped)>, ops::Components) {
    let (scope, g) = (&shape.scope, &*shape.geom);
    match kind {
        CompFnKind::Faces => (ops::comp_faces(scope, g, with_border), ops::Components::Faces),
        CompFnKind::Edges => (ops::comp_edges(scope, g), ops::Components::Edges),
        CompFnKind::FaceEdges => (ops::comp_face_edges(scope, g), ops::Components::FaceEdges { all: false }),
        CompFnKind::Vertices => (ops::comp_vertices(scope, g), ops::Components::Vertices),
    }
}

fn component_pivot(scope: &Scope, g: &Geometry) -> geom::Pivot {
    let first = g.polys.iter().flatten().next().map_or(scope.origin, |&v| scope.world_point(v));
    geom::Pivot { origin: first, axes: scope.axes }
}

/// Why an asset inserts nothing: a path that would leave the workspace is refused
/// (an error); one that is absent or unreadable is missing (a warning, as in CityEngine).
enum AssetError {
    Refused(String),
    Missing(String),
}

impl<'a> Interp<'a> {
    /// Whether operations give their faces auto-tags and `tag` stores tags: only where the rule
    /// files read tags (`isTagged`, `geometry.tags`, `geometry.hasTags`), as nothing else sees them.
    fn tagging(&self) -> bool {
        self.rs.file.reads_tags
    }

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
    fn push_task(&mut self, work: Work<'a>, depth: usize, span: Span, caller: usize) -> R<()> {
        let args = match &work {
            Work::Rule(_, _, args) => args.as_slice(),
            Work::Leaf(..) | Work::Draw(..) => &[],
        };
        let held = budget::task_bytes(std::mem::size_of::<Task>(), args);
        self.budget.push_pending(held).map_err(|x| self.err(caller, x.at(&span)))?;
        self.stack.push(Task { work, depth, span, caller, held });
        Ok(())
    }

    fn task(&mut self, task: Task<'a>) -> R<()> {
        match task.work {
            Work::Leaf(shape, name) => self.emit(&shape, name, task.caller, &task.span),
            Work::Draw(drawn, name) => self.draw(&drawn, name, task.caller, &task.span),
            Work::Rule(shape, rule_index, args) => {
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
                let mut shape = shape;
                let mut args = args;
                for (_, value) in &rule.locals {
                    let v =
                        self.value(value, &mut shape, &Frame { rule: rule_index, params: &args, depth: task.depth })?;
                    args.push(v);
                }
                let frame = Frame { rule: rule_index, params: &args, depth: task.depth };
                let pending_from = self.stack.len();
                self.rule_children = 0;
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

    /// Ends `shape` as terminal `name`: drawn into the model, or a leaf of the inline
    /// derivation under way.
    fn emit(&mut self, shape: &Shape<'a>, name: &'a str, rule: usize, span: &Span) -> R<()> {
        if let Some(leaves) = self.inlined.last_mut() {
            leaves.push(shape.clone());
            return Ok(());
        }
        self.draw(&shape.drawn(), name, rule, span)
    }

    fn draw(&mut self, shape: &Drawn, name: &'a str, rule: usize, span: &Span) -> R<()> {
        let t = self.terminal_id(name);
        // Line geometry (the edges `comp(e)` makes) has no area to draw.
        for (i, p) in shape.geom.polys.iter().enumerate().filter(|(_, p)| p.len() >= 3) {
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
            self.model.push_polygon(world, t, shape.face_color(i));
        }
        if self.model.faces.len() > self.limits.max_faces {
            return Err(self.at(rule, span, format!("the model exceeds the limit of {} faces", self.limits.max_faces)));
        }
        Ok(())
    }

    /// The model's id of terminal type `name`: names come from the rule files' text, so one
    /// seen before is found by its address, with no string compared.
    fn terminal_id(&mut self, name: &'a str) -> u32 {
        let same = |known: &&str| std::ptr::eq(known.as_ptr(), name.as_ptr()) && known.len() == name.len();
        if let Some((_, id)) = self.terminal_ids.iter().find(|(known, _)| same(known)) {
            return *id;
        }
        let id = self.model.terminal_id(name);
        self.terminal_ids.push((name, id));
        id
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
        let vars = shape.vars(&self.initial, &self.tree);
        let v = self.eval_with(e, &vars, &shape.attrs, frame, &mut rng, f).map_err(|d| self.err(frame.rule, d))?;
        if advance {
            shape.rng = rng;
        }
        Ok(v)
    }

    /// Evaluates `e` on the shape `vars` describes (a shape, or a component of one), with
    /// attribute values `attrs`.
    fn eval_with<T>(
        &self,
        e: &Expr,
        vars: &ShapeVars,
        attrs: &[Value],
        frame: &Frame,
        rng: &mut Rng,
        f: fn(&Expr, &Env, &mut Rng) -> Result<T, Diag>,
    ) -> Result<T, Diag> {
        let calls = std::cell::Cell::new(0);
        let env = Env {
            decls: eval::Decls::Ready(attrs),
            funcs: &self.rs.file.funcs,
            params: frame.params,
            shape: vars,
            calls: &calls,
            budget: &self.budget,
            files: eval::Files {
                workspace: &self.rs.workspace,
                dir: &self.rs.file.units[self.rs.file.rules[frame.rule].unit].dir,
                warn: &|span, m| self.rs.warn_from(span, m),
            },
        };
        f(e, &env, rng)
    }

    /// For each component (`comps`, of components `which`), the part that takes it
    /// ([`eval::choose_parts`]): expression selectors are evaluated on the component, from the
    /// shape's stream.
    fn choose_components(
        &self,
        sels: &'a [CompPart],
        comps: &[(ops::FaceKind, ops::Shaped)],
        which: ops::Components,
        wrap: bool,
        shape: &mut Shape<'a>,
        frame: &Frame,
    ) -> R<Vec<Option<usize>>> {
        let exprs = sels.iter().any(|p| matches!(p.sel, CompSel::Expr(_)));
        let tags = if exprs { ops::component_tags(which, &shape.scope, &shape.geom) } else { Vec::new() };
        let mut rng = shape.rng;
        let vars = shape.vars(&self.initial, &self.tree);
        let n = comps.len() as f64;
        let mut framed: Vec<Option<ops::Shaped>> = vec![None; if exprs { comps.len() } else { 0 }];
        let chosen = eval::choose_parts(
            sels.iter().map(|p| &p.sel),
            comps,
            |c| &c.0,
            wrap,
            |x, i| {
                let (class, piece) = &comps[i];
                let (scope, geom) = framed[i].get_or_insert_with(|| ops::in_parent_frame(piece, &shape.scope));
                let tags = eval::tags_of(&tags, i);
                let component = Some(eval::Component { class, index: i, tags });
                let on = ShapeVars { scope, geom, comp_index: i as f64, comp_total: n, component, ..vars };
                self.eval_with(x, &on, &shape.attrs, frame, &mut rng, eval::eval)
            },
        )
        .map_err(|d| self.err(frame.rule, d))?;
        shape.rng = rng;
        Ok(chosen)
    }

    fn value(&self, e: &Expr, shape: &mut Shape<'a>, frame: &Frame) -> R<Value> {
        if let Some(v) = self.plain(e, shape, frame, Some)? {
            return Ok(v);
        }
        self.eval_on(e, shape, frame, true, eval::eval)
    }

    fn num(&self, e: &Expr, shape: &Shape<'a>, frame: &Frame) -> R<f64> {
        if let Some(n) = self.plain(e, shape, frame, plain_number)? {
            return Ok(n);
        }
        // Branch probabilities draw (if they use `rand`) from a copy of the stream, so the
        // shape's own stream is the same whichever branch is taken.
        let mut copy = shape.clone();
        self.eval_on(e, &mut copy, frame, false, eval::num)
    }

    fn number(&self, e: &Expr, shape: &mut Shape<'a>, frame: &Frame) -> R<f64> {
        if let Some(n) = self.plain(e, shape, frame, plain_number)? {
            return Ok(n);
        }
        self.eval_on(e, shape, frame, true, eval::num)
    }

    fn boolean(&self, e: &Expr, shape: &mut Shape<'a>, frame: &Frame) -> R<bool> {
        let plain = |v| match v {
            Value::Bool(b) => Some(b),
            _ => None,
        };
        if let Some(b) = self.plain(e, shape, frame, plain)? {
            return Ok(b);
        }
        self.eval_on(e, shape, frame, true, eval::boolean)
    }

    fn string(&self, e: &Expr, shape: &mut Shape<'a>, frame: &Frame) -> R<Arc<str>> {
        let plain = |v| match v {
            Value::Str(s) => Some(s),
            _ => None,
        };
        if let Some(s) = self.plain(e, shape, frame, plain)? {
            return Ok(s);
        }
        self.eval_on(e, shape, frame, true, eval::string)
    }

    /// The value of a literal or of a name of an attribute, constant or rule parameter, as
    /// `want` takes it, read with no evaluation environment: most operands are one of these.
    /// It is paid for as `eval::eval` pays (one work unit; what it reads is held elsewhere, so
    /// it makes nothing). `None` where `e` is anything else or `want` refuses the value (a type
    /// error or a NaN, which the full evaluation reports).
    fn plain<T>(
        &self,
        e: &Expr,
        shape: &Shape<'a>,
        frame: &Frame,
        want: impl FnOnce(Value) -> Option<T>,
    ) -> R<Option<T>> {
        let v = match &e.kind {
            ExprKind::Lit(l) => eval::lit_value(l),
            ExprKind::Name(_, Var::Attr(i) | Var::Const(i)) => match shape.attrs.get(*i) {
                Some(v) => v.clone(),
                None => return Ok(None),
            },
            ExprKind::Name(_, Var::Param(i)) => match frame.params.get(*i) {
                Some(v) => v.clone(),
                None => return Ok(None),
            },
            _ => return Ok(None),
        };
        let Some(t) = want(v) else { return Ok(None) };
        self.budget.spend(1).map_err(|x| self.err(frame.rule, x.at(&e.span)))?;
        Ok(Some(t))
    }

    /// Runs a part (of a split, comp or offset) on a new shape; an empty result emits the shape
    /// under the rule's name.
    fn part(&mut self, seq: &'a Seq, mut shape: Shape<'a>, frame: &Frame, span: &Span) -> R<()> {
        self.count_shape(frame.rule, span)?;
        self.budget.made_geometry(&shape.geom).map_err(|x| self.err(frame.rule, x.at(span)))?;
        let parent = shape.scope;
        if !self.seq(seq, &mut shape, frame, &parent)? {
            let rs = self.rs;
            let name = &rs.file.rules[frame.rule].name;
            self.emit(&shape, name, frame.rule, span)?;
        }
        Ok(())
    }

    /// Derives `seq` on a copy of `shape` now, as CGA's inlining does: its successors' tasks run
    /// before anything else pending, and the leaf shapes the subtree ends in (the copy itself,
    /// if `seq` produces nothing) are returned, in derivation order, instead of drawn.
    fn derive_leaves(&mut self, seq: &'a Seq, shape: &mut Shape<'a>, frame: &Frame, span: &Span) -> R<Vec<Shape<'a>>> {
        if self.inlined.len() >= MAX_NESTED_INLINE {
            return Err(self.at(
                frame.rule,
                span,
                format!("inline derivations nest more than {MAX_NESTED_INLINE} deep"),
            ));
        }
        self.count_shape(frame.rule, span)?;
        let mut copy = shape.child();
        let base = self.stack.len();
        self.inlined.push(Vec::new());
        let parent = shape.scope;
        if !self.seq(seq, &mut copy, frame, &parent)? {
            let rs = self.rs;
            let name = &rs.file.rules[frame.rule].name;
            self.emit(&copy, name, frame.rule, span)?;
        }
        self.stack[base..].reverse();
        while self.stack.len() > base {
            let Some(task) = self.stack.pop() else { break };
            self.budget.pop_pending(task.held);
            self.task(task)?;
        }
        Ok(self.inlined.pop().unwrap_or_default())
    }

    /// The current shape takes the geometry of the leaf shapes of an `inline`, in its own scope
    /// axes: appended as pieces of their own (`append`), as one piece (`recompose`), or merged by
    /// union (`unify`); a single leaf is taken as it is. Each face keeps its leaf's colour where
    /// the leaves differ, and its tags; the attributes the leaves agree on are taken, the current
    /// shape's stay where they differ.
    fn inline(
        &self,
        leaves: &[Shape<'a>],
        merge: InlineMerge,
        shape: &mut Shape<'a>,
        frame: &Frame,
        span: &Span,
    ) -> R<()> {
        if let ([leaf], false) = (leaves, merge == InlineMerge::Unify) {
            shape.scope = leaf.scope;
            shape.geom = leaf.geom.clone();
            shape.color = leaf.color;
            shape.color_set = leaf.color_set;
            shape.material = leaf.material.clone();
            shape.attrs = leaf.attrs.clone();
            shape.trim = None;
            return Ok(());
        }
        let colors: Vec<[f32; 3]> =
            leaves.iter().flat_map(|s| (0..s.geom.polys.len()).map(move |i| s.face_color(i))).collect();
        let one_color = colors.windows(2).all(|w| w[0] == w[1]);
        if let Some(attrs) = agreed_attrs(leaves) {
            shape.attrs = attrs;
        }
        if let Some(first) = leaves.first() {
            if one_color {
                shape.color = colors.first().copied().unwrap_or(first.color);
                shape.color_set = leaves.iter().all(|s| s.color_set);
            } else {
                shape.color_set = false;
            }
        }
        // Each leaf face's data: its colour (where the leaves' differ), tags and piece.
        let data = |k: usize, i: usize| {
            let s = &leaves[k];
            let mut f = s.geom.face(i).cloned().unwrap_or_default();
            f.color = (!one_color).then(|| s.face_color(i));
            f.piece = if merge == InlineMerge::Append { k as u32 } else { 0 };
            f
        };
        let (polys, faces, closed) = if merge == InlineMerge::Unify {
            let (merged, closed) =
                csg::unify(&world_operands(leaves), &self.budget).map_err(|e| self.err(frame.rule, e.at(span)))?;
            let faces = merged.iter().map(|f| Face { corners: Vec::new(), ..data(f.part, f.source) }).collect();
            (merged.into_iter().map(|f| f.poly).collect(), faces, closed)
        } else {
            let mut polys = Vec::new();
            let mut faces = Vec::new();
            for (k, s) in leaves.iter().enumerate() {
                polys.extend(s.geom.world(&s.scope));
                faces.extend((0..s.geom.polys.len()).map(|i| data(k, i)));
            }
            (polys, faces, !leaves.is_empty() && leaves.iter().all(|s| s.geom.closed))
        };
        let (scope, g) = fit(polys, shape.scope.axes, closed, shape.scope.origin);
        shape.scope = scope;
        shape.geom = Rc::new(g.with_faces(faces));
        shape.trim = None;
        Ok(())
    }

    /// `modify`: each selected component derived at once on its own shape, then put back in its
    /// place. A face is replaced by its leaves' faces (none: removed); a vertex moves to where its
    /// leaf's point is; an edge's ends move with its leaves' ends, and the points where its
    /// leaves meet (a split edge) become corners of the faces along it. The rest of the geometry
    /// stays as it is, and the shape keeps its scope axes.
    fn modify(
        &mut self,
        kind: CompFnKind,
        parts: &'a [CompPart],
        shape: &mut Shape<'a>,
        frame: &Frame,
        span: &Span,
    ) -> R<()> {
        let with_border = parts.iter().any(|p| matches!(p.sel, CompSel::Sel(Selector::Inside | Selector::Border)));
        let (comps, which) = components(kind, with_border, shape);
        let chosen = self.choose_components(parts, &comps, which, false, shape, frame)?;
        let mut per_part = vec![0usize; parts.len()];
        for k in chosen.iter().flatten() {
            per_part[*k] += 1;
        }
        let mut seen = vec![0usize; parts.len()];
        // For each component: its world points before, and its leaves' world polygons after.
        let mut edited: Vec<Option<(geom::Poly, Vec<Shape<'a>>)>> = Vec::with_capacity(comps.len());
        for ((_, (scope, g)), k) in comps.into_iter().zip(chosen) {
            let Some(k) = k else {
                edited.push(None);
                continue;
            };
            let before = g.world(&scope).into_iter().next().unwrap_or_default();
            let mut child = shape.child();
            child.pivot = Rc::new(component_pivot(&scope, &g));
            child.trim = None;
            child.scope = scope;
            child.geom = Rc::new(g);
            child.comp = (seen[k] as f64, per_part[k] as f64);
            seen[k] += 1;
            child.comp_sel = &parts[k].name;
            let leaves = self.derive_leaves(&parts[k].body, &mut child, frame, span)?;
            edited.push(Some((before, leaves)));
        }
        let world = shape.geom.world(&shape.scope);
        let mut polys = Vec::with_capacity(world.len());
        let mut faces = Vec::with_capacity(world.len());
        let face_data = |g: &Geometry, i: usize| g.face(i).cloned().unwrap_or_default();
        if kind == CompFnKind::Faces {
            // The components are the faces with an area, in order. A face whose one leaf is one
            // polygon of as many corners was only moved, scaled or turned: its corners move, and
            // the faces around it follow them (the faces reconnect, as CityEngine recomposes).
            let mut next = edited.into_iter();
            let mut moved: std::collections::HashMap<[i64; 3], DVec3> = std::collections::HashMap::new();
            let mut replaced: Vec<Option<Vec<(geom::Poly, Face)>>> = Vec::with_capacity(world.len());
            for p in &world {
                let edit = if ops::has_area(p) { next.next().flatten() } else { None };
                let Some((_, leaves)) = edit else {
                    replaced.push(None);
                    continue;
                };
                let mut out = Vec::new();
                for leaf in &leaves {
                    for (j, q) in leaf.geom.world(&leaf.scope).into_iter().enumerate() {
                        let mut f = face_data(&leaf.geom, j);
                        f.color = (leaf.color_set || f.color.is_some()).then(|| leaf.face_color(j));
                        out.push((q, f));
                    }
                }
                if let [(q, _)] = out.as_slice() {
                    if q.len() == p.len() {
                        moved.extend(p.iter().zip(q).map(|(v, w)| (geom::key(*v), *w)));
                    }
                }
                replaced.push(Some(out));
            }
            for ((i, p), new) in world.into_iter().enumerate().zip(replaced) {
                match new {
                    None => {
                        polys.push(p.iter().map(|v| moved.get(&geom::key(*v)).copied().unwrap_or(*v)).collect());
                        faces.push(face_data(&shape.geom, i));
                    }
                    Some(out) => {
                        for (q, f) in out {
                            polys.push(q);
                            faces.push(f);
                        }
                    }
                }
            }
        } else {
            let mut moved: std::collections::HashMap<[i64; 3], DVec3> = std::collections::HashMap::new();
            let mut inserted: std::collections::HashMap<([i64; 3], [i64; 3]), Vec<DVec3>> =
                std::collections::HashMap::new();
            for (before, leaves) in edited.into_iter().flatten() {
                let points: Vec<geom::Poly> =
                    leaves.iter().filter_map(|s| s.geom.world(&s.scope).into_iter().next()).collect();
                match (before.as_slice(), points.is_empty()) {
                    (_, true) => {}
                    ([v], false) => {
                        moved.insert(geom::key(*v), points[0][0]);
                    }
                    ([a, b, ..], false) => {
                        // The leaves' ends in order along the edge, each piece from a towards b.
                        let along = *b - *a;
                        let mut chain: Vec<DVec3> = Vec::new();
                        for piece in &points {
                            let (Some(&s), Some(&e)) = (piece.first(), piece.last()) else { continue };
                            let (s, e) = if (e - s).dot(along) < 0.0 { (e, s) } else { (s, e) };
                            for v in [s, e] {
                                if chain.last().is_none_or(|l| l.distance_squared(v) > geom::EPS * geom::EPS) {
                                    chain.push(v);
                                }
                            }
                        }
                        let (Some(&first), Some(&last)) = (chain.first(), chain.last()) else { continue };
                        moved.insert(geom::key(*a), first);
                        moved.insert(geom::key(*b), last);
                        if chain.len() > 2 {
                            inserted.insert((geom::key(*a), geom::key(*b)), chain[1..chain.len() - 1].to_vec());
                        }
                    }
                    _ => {}
                }
            }
            let at = |v: DVec3| moved.get(&geom::key(v)).copied().unwrap_or(v);
            for (i, p) in world.into_iter().enumerate() {
                let mut q = Vec::with_capacity(p.len());
                let mut grown = false;
                for (k, &v) in p.iter().enumerate() {
                    q.push(at(v));
                    let w = p[(k + 1) % p.len()];
                    let (kv, kw) = (geom::key(v), geom::key(w));
                    if let Some(mid) = inserted.get(&(kv, kw)) {
                        q.extend(mid.iter().copied());
                        grown = true;
                    } else if let Some(mid) = inserted.get(&(kw, kv)) {
                        q.extend(mid.iter().rev().copied());
                        grown = true;
                    }
                }
                let mut f = face_data(&shape.geom, i);
                if grown {
                    // New corners: the corner and edge tags no longer line up.
                    f.corners.clear();
                }
                polys.push(q);
                faces.push(f);
            }
        }
        let (scope, g) = fit(polys, shape.scope.axes, shape.geom.closed, shape.scope.origin);
        shape.scope = scope;
        shape.geom = Rc::new(g.with_faces(faces));
        shape.trim = None;
        Ok(())
    }

    /// The geometry `i()` or `insertAlongUV` inserts from `name` (a built-in primitive or an
    /// asset file) with its natural size; `None`, with a warning and an empty shape, where the
    /// asset is missing (CityEngine warns and inserts nothing).
    fn inserted(
        &self,
        name: &str,
        shape: &mut Shape<'a>,
        frame: &Frame,
        span: &Span,
    ) -> R<Option<(Arc<Geometry>, DVec3)>> {
        Ok(Some(match super::primitives::get(name) {
            Some(g) => (Arc::new(g.clone()), DVec3::ONE),
            None => match self.asset(name, frame.rule) {
                Ok(asset) => (Arc::new(asset.0.clone()), asset.1),
                Err(AssetError::Refused(m)) => return Err(self.at(frame.rule, span, m)),
                Err(AssetError::Missing(m)) => {
                    self.rs.warn_from(None, m);
                    shape.geom = Rc::new(Geometry::new(Vec::new(), false));
                    return Ok(None);
                }
            },
        }))
    }

    /// An operation's result, unless it failed on a shape without a face with an area (a
    /// zero-size split part, an empty insert): CityEngine builds nothing there and derives on, so
    /// the shape is emptied with a located warning (`None`). Other failures stay errors.
    fn unless_no_area<T>(
        &self,
        result: Result<T, String>,
        shape: &mut Shape<'a>,
        frame: &Frame,
        span: &Span,
    ) -> R<Option<T>> {
        match result {
            Ok(v) => Ok(Some(v)),
            Err(m) if !shape.geom.world(&shape.scope).iter().any(ops::has_area) => {
                self.rs.warn_from(Some(span), format!("{m}: it builds nothing"));
                shape.geom = Rc::new(Geometry::new(Vec::new(), false));
                Ok(None)
            }
            Err(m) => Err(self.at(frame.rule, span, m)),
        }
    }

    /// Leaf shapes as one operand of a Boolean operation: their faces in world coordinates,
    /// unified (as `inline(unify)` does) when there are several.
    fn unified(&self, leaves: &[Shape<'a>], frame: &Frame, span: &Span) -> R<csg::Operand> {
        let (faces, closed) =
            csg::unify(&world_operands(leaves), &self.budget).map_err(|e| self.err(frame.rule, e.at(span)))?;
        Ok(csg::Operand { polys: faces.into_iter().map(|f| f.poly).collect(), closed })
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
                    let key = self.tree.len() as u32;
                    self.tree.push((shape.key, self.rule_children));
                    self.rule_children += 1;
                    let work = match target {
                        Target::Rule(i) => {
                            let mut child = shape.child();
                            child.key = key;
                            let mut values = Vec::with_capacity(args.len());
                            for a in args {
                                values.push(self.value(a, shape, frame)?);
                            }
                            Work::Rule(child, *i, values)
                        }
                        Target::Terminal | Target::Unresolved if self.inlined.is_empty() => {
                            // A drawn terminal reads nothing but what it draws; its place among
                            // the shape's children still counts for the streams of the next.
                            shape.children += 1;
                            Work::Draw(shape.drawn(), name)
                        }
                        Target::Terminal | Target::Unresolved => {
                            let mut child = shape.child();
                            child.key = key;
                            Work::Leaf(child, name)
                        }
                    };
                    self.push_task(work, frame.depth + 1, item.span.clone(), frame.rule)?;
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
                let built = ops::extrude(&shape.scope, &shape.geom, dir, h, self.tagging());
                let Some((scope, g)) = self.unless_no_area(built, shape, frame, span)? else { return Ok(false) };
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
                let built = ops::roof(&shape.scope, &shape.geom, *kind, slope, overhang, self.tagging());
                let Some((scope, g)) = self.unless_no_area(built, shape, frame, span)? else { return Ok(false) };
                shape.scope = scope;
                shape.geom = Rc::new(g);
            }
            Op::Split { axis, area, items } => {
                self.split(*axis, *area, items, span, shape, frame)?;
                return Ok(true);
            }
            Op::SplitPerimeter { offset, edges, items, remainder } => {
                self.split_perimeter(offset, edges, items, remainder, span, shape, frame)?;
                return Ok(true);
            }
            Op::Comp { kind, parts } => {
                let with_border =
                    parts.iter().any(|p| matches!(p.sel, CompSel::Sel(Selector::Inside | Selector::Border)));
                // Faces that are shapes of their own (`:`) get the trim planes of their shared edges.
                let shared = (*kind == CompFnKind::Faces && parts.iter().any(|p| !p.combine))
                    .then(|| SharedEdges::new(&shape.geom.world(&shape.scope)));
                let (faces, which) = components(*kind, with_border, shape);
                // Each component goes to the first part that selects it (an expression selector's
                // index picks one, a negative or fractional one none); as in CGA, `comp.index` and
                // `comp.total` count the components of that part (a `sel = ...` shape is 0 of 1).
                let chosen = self.choose_components(parts, &faces, which, false, shape, frame)?;
                let mut per_part = vec![0usize; parts.len()];
                for k in chosen.iter().flatten() {
                    per_part[*k] += 1;
                }
                let mut seen = vec![0usize; parts.len()];
                // Faces for `sel = ...` parts, gathered into one shape each after the loop.
                let mut combined: Vec<Option<GatheredFaces>> =
                    if parts.iter().any(|p| p.combine) { vec![None; parts.len()] } else { Vec::new() };
                for ((_, (scope, g)), k) in faces.into_iter().zip(chosen) {
                    let Some(k) = k else { continue };
                    let part = &parts[k];
                    if part.combine {
                        let entry = combined[k].get_or_insert_with(|| (scope, Vec::new(), Vec::new()));
                        entry.1.extend(g.world(&scope));
                        if !shape.geom.faces.is_empty() {
                            entry.2.extend((0..g.polys.len()).map(|i| g.face(i).cloned().unwrap_or_default()));
                        }
                        continue;
                    }
                    let mut child = shape.child();
                    child.pivot = Rc::new(component_pivot(&scope, &g));
                    child.trim = shared.as_ref().and_then(|edges| {
                        let planes = edges.planes(g.world(&scope).first()?, child.pivot.axes[1]);
                        (!planes.is_empty()).then(|| Rc::from(planes))
                    });
                    child.scope = scope;
                    child.geom = Rc::new(g);
                    child.comp = (seen[k] as f64, per_part[k] as f64);
                    seen[k] += 1;
                    child.comp_sel = &part.name;
                    self.part(&part.body, child, frame, span)?;
                }
                for (part, faces) in parts.iter().zip(combined) {
                    let Some((first, polys, data)) = faces else { continue };
                    let (scope, g) = fit(polys, first.axes, false, first.origin);
                    let g = g.with_faces(data);
                    let mut child = shape.child();
                    child.pivot = Rc::new(component_pivot(&scope, &g));
                    child.trim = None;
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
                    Value::Array(a) if a.elem == super::ElemType::Num => per_edge_values(&a, total, 0.0),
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
                let owner = self.edge_owners(parts, &edges, shape, frame)?;
                // A distance of 0 or less sets nothing back.
                let distances: Vec<f64> =
                    owner.iter().zip(&per_edge).map(|(o, &d)| if o.is_some() && d > 0.0 { d } else { 0.0 }).collect();
                self.setback_parts(parts, &owner, &distances, shape, frame, span)?;
                return Ok(true);
            }
            Op::SetbackToArea { area, bounds, parts } => {
                let target = self.number(area, shape, frame)?;
                if !(target > 0.0 && target.is_finite()) {
                    return Err(fail(self, format!("`setbackToArea` needs an area above 0, got {target}")));
                }
                let edges = ops::setback_edges(&shape.scope, &shape.geom);
                let total = edges.len();
                // Per-edge minimum and maximum distances as float arrays, then an optional uv
                // set (a number, which only texture selectors would read).
                let mut limits: Vec<Vec<f64>> = Vec::new();
                let mut uv_set = false;
                for e in bounds {
                    match self.value(e, shape, frame)? {
                        Value::Array(a) if a.elem == super::ElemType::Num && !uv_set && limits.len() < 2 => {
                            let missing = if limits.is_empty() { 0.0 } else { f64::INFINITY };
                            limits.push(per_edge_values(&a, total, missing));
                        }
                        Value::Num(_) if !uv_set => uv_set = true,
                        other => {
                            return Err(self.at(
                                frame.rule,
                                &e.span,
                                format!(
                                    "`setbackToArea(area, minDistances, maxDistances, uvSet)` takes float arrays \
                                     and then a number here, found a {}",
                                    other.type_name()
                                ),
                            ))
                        }
                    }
                }
                let min = limits.first().cloned().unwrap_or_else(|| vec![0.0; total]);
                let max = limits.get(1).cloned().unwrap_or_else(|| vec![f64::INFINITY; total]);
                let owner = self.edge_owners(parts, &edges, shape, frame)?;
                let selected: Vec<bool> = owner.iter().map(Option::is_some).collect();
                let distances = ops::setback_to_area(&shape.scope, &shape.geom, &selected, target, &min, &max);
                self.setback_parts(parts, &owner, &distances, shape, frame, span)?;
                return Ok(true);
            }
            Op::InnerRect { edge, parts } => {
                let faces = shape.geom.world(&shape.scope);
                let found = super::inner_rect::inner_rectangles(&shape.scope, &faces, *edge);
                let axes = shape.scope.axes;
                // Rectangles and rests keep the data of the face they lie in.
                let (mut rects, mut rests) = (Vec::new(), Vec::new());
                for (i, (r, rest)) in found.into_iter().enumerate() {
                    let data = shape.geom.face(i).map(Face::derived);
                    rects.extend(r.map(|r| (r, data.clone())));
                    rests.extend(rest.into_iter().map(|p| (p, data.clone())));
                }
                let Some(parts) = parts else {
                    let (scope, g) = geom::fit_with(rects, axes, false, shape.scope.origin);
                    shape.scope = scope;
                    shape.geom = Rc::new(g);
                    return Ok(false);
                };
                for part in parts {
                    let polys = if part.remainder { &rests } else { &rects };
                    let groups: Vec<Vec<_>> = if part.combine {
                        vec![polys.clone()]
                    } else {
                        polys.iter().map(|p| vec![p.clone()]).collect()
                    };
                    for group in groups.into_iter().filter(|g| !g.is_empty()) {
                        let (scope, g) = geom::fit_with(group, axes, false, shape.scope.origin);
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
                        let (scope, g) = piece.unwrap_or_else(|| (shape.scope, Geometry::new(Vec::new(), false)));
                        shape.scope = scope;
                        shape.geom = Rc::new(g);
                    }
                    None => {
                        let pieces: Vec<_> = inside.iter().chain(border.iter()).map(|(s, g)| (s, g)).collect();
                        let (polys, faces) = geom::gather(&pieces);
                        let (scope, g) = fit(polys, shape.scope.axes, false, shape.scope.origin);
                        let g = g.with_faces(faces);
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
                    super::ast::Frame::Pivot => shape.pivot.matrix() * v,
                    super::ast::Frame::World => v,
                };
                if *abs {
                    s.origin = match coords {
                        super::ast::Frame::Scope => s.origin + world,
                        super::ast::Frame::Pivot => shape.pivot.origin + world,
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
                let p = shape.pivot.matrix();
                let m = match (abs, coords) {
                    (false, super::ast::Frame::Scope) => before.matrix() * r,
                    (false, super::ast::Frame::Pivot) => p * r * p.transpose() * before.matrix(),
                    (false, super::ast::Frame::World) => r * before.matrix(),
                    (true, super::ast::Frame::Pivot) => p * r,
                    (true, _) => r,
                };
                // Re-orthonormalise so long rotation chains cannot drift.
                let x = m.x_axis.normalize();
                let y = (m.y_axis - x * m.y_axis.dot(x)).normalize();
                shape.scope.axes = [x, y, x.cross(y) * before.handedness()];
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
                let built = ops::taper(&shape.scope, &shape.geom, h, self.tagging());
                let Some((scope, g)) = self.unless_no_area(built, shape, frame, span)? else { return Ok(false) };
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
                let built = ops::envelope(&shape.scope, &shape.geom, h, &per_edge, self.tagging());
                let Some((scope, g)) = self.unless_no_area(built, shape, frame, span)? else { return Ok(false) };
                shape.scope = scope;
                shape.geom = Rc::new(g);
            }
            Op::AlignScopeToBBox(first, second) => {
                let (scope, g) = ops::align_to_bbox(&shape.scope, &shape.geom, first.index(), second.index());
                shape.scope = scope;
                shape.pivot = Rc::new(geom::Pivot::of(&scope));
                shape.geom = Rc::new(g);
            }
            Op::Convexify => {
                if let Some(g) = ops::convexify(&shape.geom) {
                    shape.geom = Rc::new(g);
                }
            }
            Op::Rectify(angle) => {
                let angle = self.number(angle, shape, frame)?;
                if !(0.0..=45.0).contains(&angle) {
                    return Err(fail(self, format!("`rectify` takes an angle from 0 to 45 degrees, got {angle}")));
                }
                if let Some((scope, g)) = ops::rectify(&shape.scope, &shape.geom, angle) {
                    shape.scope = scope;
                    shape.geom = Rc::new(g);
                }
            }
            Op::ReduceGeometry(tolerance) => {
                let tolerance = self.number(tolerance, shape, frame)?;
                if !(0.0..=1.0).contains(&tolerance) {
                    return Err(fail(self, format!("`reduceGeometry` takes a tolerance from 0 to 1, got {tolerance}")));
                }
                if let Some((scope, g)) = ops::reduce_geometry(&shape.scope, &shape.geom, tolerance) {
                    shape.scope = scope;
                    shape.geom = Rc::new(g);
                }
            }
            Op::Footprint => {
                let (scope, g) = ops::footprint(&shape.scope, &shape.geom);
                shape.scope = scope;
                shape.geom = Rc::new(g);
            }
            Op::ResetGeometry => {
                shape.trim = None;
                shape.scope = self.start.0;
                shape.pivot = Rc::new(geom::Pivot::initial(DVec3::from_array(self.initial.origin)));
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
            Op::MirrorScope(flags) => {
                let mut flip = [false; 3];
                for (k, e) in flags.iter().enumerate() {
                    flip[k] = self.boolean(e, shape, frame)?;
                }
                let (scope, g) = ops::mirror_scope(&shape.scope, &shape.geom, flip);
                shape.scope = scope;
                shape.geom = Rc::new(g);
            }
            Op::SetPivot { map, corner } => {
                let c = self.number(corner, shape, frame)?;
                if !(c.fract() == 0.0 && (0.0..=7.0).contains(&c)) {
                    return Err(fail(self, format!("`setPivot` takes a corner index from 0 to 7, got {c}")));
                }
                let (scope, g) = ops::set_pivot(&shape.scope, &shape.geom, *map, c as usize);
                shape.scope = scope;
                shape.pivot = Rc::new(geom::Pivot::of(&scope));
                shape.geom = Rc::new(g);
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
                let z = x.cross(y) * shape.scope.handedness();
                let (scope, g) = fit(world, [x, y, z], shape.geom.closed, shape.scope.origin);
                shape.scope = scope;
                shape.geom = Rc::new(g.with_faces(shape.geom.faces.clone()));
            }
            Op::AlignScopeToGeometry { z_up, face, edge } => {
                let face = match face {
                    Some(e) => Some(self.number(e, shape, frame)?),
                    None => None,
                };
                let edge = match edge {
                    EdgeChoice::Index(e) => ops::EdgePick::Index(self.number(e, shape, frame)?),
                    EdgeChoice::Longest => ops::EdgePick::Longest,
                    EdgeChoice::Shortest => ops::EdgePick::Shortest,
                };
                let aligned = ops::align_to_geometry(&shape.scope, &shape.geom, *z_up, face, edge);
                let Some((scope, g)) = self.unless_no_area(aligned, shape, frame, span)? else { return Ok(false) };
                shape.scope = scope;
                shape.pivot = Rc::new(geom::Pivot::of(&scope));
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
                shape.geom = Rc::new(ops::facing_out(g, &shape.scope));
                shape.trim();
            }
            Op::Set(target, e) => {
                let v = self.value(e, shape, frame)?;
                let selected;
                let target = match target {
                    SetTarget::Selected(text) => {
                        let name = self.string(text, shape, frame)?;
                        selected = match SetTarget::named(&name) {
                            None => return Ok(false),
                            Some(SetTarget::Attr(attr, _)) => {
                                let unit = &self.rs.file.units[self.rs.file.rules[frame.rule].unit];
                                match unit.decls.get(attr.as_str()) {
                                    Some(&(i, false)) => SetTarget::Attr(attr, Var::Attr(i)),
                                    Some(&(_, true)) => {
                                        return Err(fail(self, format!("`set` cannot change constant `{attr}`")))
                                    }
                                    None => return Err(fail(self, format!("`set` of unknown attribute `{attr}`"))),
                                }
                            }
                            Some(t) => t,
                        };
                        &selected
                    }
                    t => t,
                };
                match target {
                    SetTarget::Selected(_) => return Err(fail(self, "`sel` names a selector, not a target".into())),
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
                        Value::Num(x) if (0.0..=1.0).contains(&x) => {
                            shape.color[*k] = x as f32;
                            shape.color_set = true;
                        }
                        other => return Err(fail(self, format!("colour components must lie in [0, 1], got {other}"))),
                    },
                    SetTarget::Trim(k) => match v {
                        Value::Bool(on) => shape.trim_on[*k] = on,
                        other => {
                            return Err(fail(self, format!("`set` of a trim switch needs a boolean, got {other}")))
                        }
                    },
                    SetTarget::Material(name) => {
                        let kind = super::material::kind(name).unwrap_or(super::material::Kind::Text);
                        let text = super::material::text_of(name, kind, &v).map_err(|m| fail(self, m))?;
                        shape.set_material(name, text);
                    }
                    SetTarget::ColorHex => {
                        let text = v.to_string();
                        shape.color = parse_hex(&text)
                            .ok_or_else(|| fail(self, format!("bad colour \"{text}\", expected \"#rrggbb\"")))?;
                        shape.color_set = true;
                    }
                    SetTarget::PivotPosition(axis) | SetTarget::PivotAngle(axis) => {
                        let Value::Num(x) = v else {
                            return Err(fail(self, format!("`set` of a pivot attribute needs a number, got {v}")));
                        };
                        let k = axis.index();
                        let mut pivot = *shape.pivot;
                        if matches!(target, SetTarget::PivotPosition(_)) {
                            pivot.origin[k] = self.initial.origin[k] + x;
                        } else {
                            let mut angles = geom::euler_degrees(pivot.axes);
                            angles[k] = x;
                            let [a, b, c] = angles.map(f64::to_radians);
                            let m = DMat3::from_rotation_x(a) * DMat3::from_rotation_y(b) * DMat3::from_rotation_z(c);
                            pivot.axes = [m.x_axis, m.y_axis, m.z_axis];
                        }
                        shape.pivot = Rc::new(pivot);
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
                                shape.scope.axes = [m.x_axis, m.y_axis, m.z_axis * shape.scope.handedness()];
                            }
                        }
                    }
                }
            }
            Op::SetMaterial(e) => {
                let Value::Array(a) = self.value(e, shape, frame)? else {
                    return Err(fail(
                        self,
                        "`setMaterial` takes a string array of material attributes and values".to_owned(),
                    ));
                };
                for (name, v) in super::material::pairs(&a).map_err(|m| fail(self, m))? {
                    if let Some(k) = super::material::color_channel(&name) {
                        let text = super::material::text_of(&name, super::material::Kind::Float, &v)
                            .map_err(|m| fail(self, m))?;
                        shape.color[k] = text.parse::<f32>().unwrap_or(shape.color[k]);
                        shape.color_set = true;
                    } else if name == "color.rgb" || name == "color" {
                        let text = v.to_string();
                        shape.color = parse_hex(&text)
                            .ok_or_else(|| fail(self, format!("bad colour \"{text}\", expected \"#rrggbb\"")))?;
                        shape.color_set = true;
                    } else {
                        let kind = super::material::kind(&name)
                            .ok_or_else(|| fail(self, format!("`setMaterial`: unknown material attribute `{name}`")))?;
                        let text = super::material::text_of(&name, kind, &v).map_err(|m| fail(self, m))?;
                        shape.set_material(&name, text);
                    }
                }
            }
            Op::ResetMaterial(target) => {
                if *target != MaterialTarget::Geometry {
                    shape.color = DEFAULT_COLOR;
                    shape.color_set = false;
                    shape.material = None;
                }
                if *target != MaterialTarget::Shape && shape.geom.faces.iter().any(|f| f.color.is_some()) {
                    let faces = shape.geom.faces.iter().map(|f| Face { color: None, ..f.clone() }).collect();
                    shape.geom = Rc::new(Geometry::clone(&shape.geom).with_faces(faces));
                }
            }
            Op::Tag { name, target } => {
                let name = self.string(name, shape, frame)?;
                if self.tagging() {
                    shape.geom = Rc::new(ops::tag(&shape.geom, &super::faces::tag_name(&name), *target));
                }
            }
            Op::DeleteTags { query, target } => {
                let query = match query {
                    Some(q) => Some(self.string(q, shape, frame)?),
                    None => None,
                };
                if !shape.geom.faces.is_empty() {
                    shape.geom = Rc::new(ops::delete_tags(&shape.geom, query.as_deref(), *target));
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
            Op::Trim => {
                shape.trim();
            }
            Op::Ignored(_) => {}
            Op::Inline { merge, body } => {
                let leaves = self.derive_leaves(body, shape, frame, span)?;
                self.inline(&leaves, *merge, shape, frame, span)?;
            }
            Op::Modify { kind, parts } => self.modify(*kind, parts, shape, frame, span)?,
            Op::Boolean { op, a, b } => {
                let a = self.derive_leaves(a, shape, frame, span)?;
                let b = self.derive_leaves(b, shape, frame, span)?;
                let (operand_a, operand_b) = (self.unified(&a, frame, span)?, self.unified(&b, frame, span)?);
                let result = csg::boolean(*op, &operand_a, &operand_b, &self.budget)
                    .map_err(|e| self.err(frame.rule, e.at(span)))?;
                // Operand A gives the result its colour, its scope's axes and its attributes (those
                // its shapes agree on; where they differ the current shape's stay, as for `inline`).
                if let Some(first) = a.first() {
                    shape.color = first.color;
                }
                if let Some(attrs) = agreed_attrs(&a) {
                    shape.attrs = attrs;
                }
                let axes = a.first().map_or(shape.scope.axes, |s| s.scope.axes);
                let polys = result.faces.into_iter().map(|f| f.poly).collect();
                let (scope, g) = fit(polys, axes, result.closed, shape.scope.origin);
                shape.scope = scope;
                shape.geom = Rc::new(g);
            }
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
                    shape.geom = Rc::new(g.with_faces(shape.geom.faces.clone()));
                }
                shape.pivot = Rc::new(geom::Pivot::of(&shape.scope));
            }
            Op::InsertAlongUv { path, height } => {
                let name = self.string(path, shape, frame)?;
                let h = self.number(height, shape, frame)?;
                let Some((asset, _)) = self.inserted(&name, shape, frame, span)? else { return Ok(false) };
                // Every edge of the outline cuts every vertex of the asset.
                let corners: usize = shape.geom.polys.iter().map(Vec::len).sum();
                let vertices: usize = asset.polys.iter().map(Vec::len).sum();
                self.budget
                    .spend((corners.max(1) as u64).saturating_mul(vertices.max(1) as u64))
                    .map_err(|x| self.err(frame.rule, x.at(span)))?;
                let world = ops::insert_along_uv(&shape.scope, &shape.geom, &asset, h);
                let (scope, g) = fit(world, shape.scope.axes, asset.closed, shape.scope.origin);
                shape.scope = scope;
                shape.geom = Rc::new(g);
                shape.instance = None;
            }
            Op::Insert(e) => {
                let name = self.string(e, shape, frame)?;
                let Some((g, natural)) = self.inserted(&name, shape, frame, span)? else { return Ok(false) };
                shape.scope.size = ops::insert_size(shape.scope.size, natural);
                shape.geom = Rc::new(ops::facing_out(Arc::unwrap_or_clone(g), &shape.scope));
                shape.instance = (!shape.trim()).then(|| shape.geom.clone());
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
                shape.color_set = true;
            }
            Op::ColorRgb(es) => {
                for (k, e) in es.iter().enumerate() {
                    let v = self.number(e, shape, frame)?;
                    if !(0.0..=1.0).contains(&v) {
                        return Err(fail(self, format!("colour components must lie in [0, 1], got {v}")));
                    }
                    shape.color[k] = v as f32;
                }
                shape.color_set = true;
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
        let pieces = self.split_layout(items, len, span, shape, frame)?;
        let total = pieces.len() as f64;
        for (index, (a, b, (body, _))) in pieces.into_iter().enumerate() {
            let (a, b) = if area {
                (ops::cut_at_area(&shape.scope, &shape.geom, ax, a), ops::cut_at_area(&shape.scope, &shape.geom, ax, b))
            } else if normalized {
                (a * size[ax], b * size[ax])
            } else {
                (a, b)
            };
            let (scope, g) = ops::slab(&shape.scope, &shape.geom, ax, a, b);
            // As in CityEngine, `splitArea` keeps no component tags.
            let g = if area { ops::without_tags(g) } else { g };
            let mut child = shape.child();
            child.scope = scope;
            child.geom = Rc::new(g);
            child.split = (index as f64, total);
            self.part(body, child, frame, span)?;
        }
        Ok(())
    }

    /// A split pattern laid out along `len`: where each part starts and ends, with its body and
    /// (`splitAndSetbackPerimeter`'s) depth. Sizes are evaluated in order, repeated parts once.
    fn split_layout(
        &self,
        items: &'a [SplitItem],
        len: f64,
        span: &Span,
        shape: &mut Shape<'a>,
        frame: &Frame,
    ) -> R<Vec<(f64, f64, SplitPart<'a>)>> {
        let mut entries: Vec<Entry<SplitPart<'a>>> = Vec::with_capacity(items.len());
        for it in items {
            match it {
                SplitItem::Part { size, depth, body } => {
                    entries.push(Entry::Part(self.size(size, shape, frame)?, (body, depth.as_ref())))
                }
                SplitItem::Repeat(inner, _) => {
                    let mut parts = Vec::with_capacity(inner.len());
                    for p in inner {
                        if let SplitItem::Part { size, depth, body } = p {
                            parts.push((self.size(size, shape, frame)?, (body, depth.as_ref())));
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
        Ok(pieces)
    }

    /// `splitAndSetbackPerimeter`: the chain of selected face edges split by the pattern (from
    /// `offset` along it), each section set back by its depth (evaluated on the section's shape,
    /// with its `split.index`), then the remainder.
    #[allow(clippy::too_many_arguments)]
    fn split_perimeter(
        &mut self,
        offset: &Arg,
        edges: &Option<(Expr, Expr)>,
        items: &'a [SplitItem],
        remainder: &'a Seq,
        span: &Span,
        shape: &mut Shape<'a>,
        frame: &Frame,
    ) -> R<()> {
        let world = shape.geom.world(&shape.scope);
        let lengths: Vec<f64> =
            world.iter().flat_map(|p| (0..p.len()).map(|i| p[i].distance(p[(i + 1) % p.len()]))).collect();
        let total = lengths.len();
        let (first, selected) = match edges {
            None => (0, vec![true; total]),
            Some((first, mask)) => {
                let i = self.number(first, shape, frame)?;
                let first =
                    if total > 0 && i.is_finite() { (i.floor() as i64).rem_euclid(total as i64) as usize } else { 0 };
                let selected = match self.value(mask, shape, frame)? {
                    Value::Array(a) if a.elem == super::ElemType::Bool => {
                        (0..total).map(|k| a.items.get(k) == Some(&Value::Bool(true))).collect()
                    }
                    other => {
                        return Err(self.at(
                            frame.rule,
                            &mask.span,
                            format!(
                                "`splitAndSetbackPerimeter` takes a bool array of selected face edges, found a {}",
                                other.type_name()
                            ),
                        ))
                    }
                };
                (first, selected)
            }
        };
        let chain: Vec<usize> = (0..total).map(|k| (first + k) % total.max(1)).filter(|&e| selected[e]).collect();
        let len: f64 = chain.iter().map(|&e| lengths[e]).sum();
        let shift = self.number(&offset.expr, shape, frame)?;
        let shift = if offset.kind == SizeKind::Rel { shift * len } else { shift };
        let pieces = self.split_layout(items, len, span, shape, frame)?;
        // Every section clips the convex pieces of the polygons it touches.
        let vertices: usize = shape.geom.polys.iter().map(Vec::len).sum();
        let over = |me: &Self, x: budget::Exceeded| me.err(frame.rule, x.at(span));
        self.budget.spend((pieces.len() * (1 + vertices)) as u64).map_err(|x| over(self, x))?;
        let count = pieces.len() as f64;
        let mut sections = Vec::with_capacity(pieces.len());
        let mut children = Vec::with_capacity(pieces.len());
        for (index, (a, b, (body, depth))) in pieces.into_iter().enumerate() {
            let mut child = shape.child();
            child.split = (index as f64, count);
            let depth = match depth {
                Some(e) => self.number(e, &mut child, frame)?,
                None => 0.0,
            };
            sections.push(super::perimeter::Section { start: a + shift, end: b + shift, depth });
            children.push((child, body));
        }
        let (parts, rest) = super::perimeter::split_and_setback(&shape.scope, &shape.geom, &chain, &sections);
        let axes = shape.scope.axes;
        for ((mut child, body), polys) in children.into_iter().zip(parts) {
            if polys.is_empty() {
                continue;
            }
            let (scope, g) = fit(polys, axes, false, shape.scope.origin);
            child.scope = scope;
            child.geom = Rc::new(g);
            self.part(body, child, frame, span)?;
        }
        if !rest.is_empty() {
            let (scope, g) = fit(rest, axes, false, shape.scope.origin);
            let mut child = shape.child();
            child.scope = scope;
            child.geom = Rc::new(g);
            self.part(remainder, child, frame, span)?;
        }
        Ok(())
    }

    /// Each edge's part: the first whose selector picks it (CGA wraps indices around the edge
    /// count). Expression selectors are evaluated on each edge's line shape.
    fn edge_owners(
        &self,
        parts: &'a [CompPart],
        edges: &[ops::FaceKind],
        shape: &mut Shape<'a>,
        frame: &Frame,
    ) -> R<Vec<Option<usize>>> {
        let shapes = if parts.iter().any(|p| matches!(p.sel, CompSel::Expr(_))) {
            ops::setback_edge_shapes(&shape.scope, &shape.geom)
        } else {
            Vec::new()
        };
        let comps: Vec<(ops::FaceKind, ops::Shaped)> = if shapes.is_empty() {
            edges.iter().map(|k| (*k, (shape.scope, Geometry::default()))).collect()
        } else {
            edges.iter().copied().zip(shapes).collect()
        };
        self.choose_components(parts, &comps, ops::Components::FaceEdges { all: true }, true, shape, frame)
    }

    /// Sets the geometry's edges back by `distances` and runs each part on the strips of the
    /// edges it owns (`remainder`: on what is left), one shape per strip or (`=`) one for all.
    fn setback_parts(
        &mut self,
        parts: &'a [CompPart],
        owner: &[Option<usize>],
        distances: &[f64],
        shape: &mut Shape<'a>,
        frame: &Frame,
        span: &Span,
    ) -> R<()> {
        let (strips, rest) = ops::setback(&shape.scope, &shape.geom, distances, self.tagging());
        let axes = shape.scope.axes;
        for (k, part) in parts.iter().enumerate() {
            let remainder = part.sel == CompSel::Sel(Selector::Remainder);
            let chosen = if remainder { &rest } else { &strips };
            let pieces = chosen.iter().filter(|s| remainder || owner[s.edge] == Some(k));
            let pieces: Vec<_> = pieces.map(|s| (s.poly.clone(), s.face.clone())).collect();
            let groups: Vec<Vec<_>> =
                if part.combine { vec![pieces] } else { pieces.into_iter().map(|p| vec![p]).collect() };
            for group in groups.into_iter().filter(|g| !g.is_empty()) {
                let (scope, g) = geom::fit_with(group, axes, false, shape.scope.origin);
                let mut child = shape.child();
                child.scope = scope;
                child.geom = Rc::new(g);
                child.comp_sel = &part.name;
                self.part(&part.body, child, frame, span)?;
            }
        }
        Ok(())
    }

    fn size(&self, a: &Arg, shape: &mut Shape<'a>, frame: &Frame) -> R<SizeSpec> {
        let value = self.number(&a.expr, shape, frame)?;
        if value < 0.0 {
            // Esri's own rules (the complete street's "no stop bar" gap of -2) rely on CityEngine
            // taking a negative size as an empty part.
            self.rs.warn_from(Some(&a.expr.span), format!("split size {value} is negative: read as 0"));
            return Ok(SizeSpec { kind: a.kind, value: 0.0 });
        }
        Ok(SizeSpec { kind: a.kind, value })
    }
}
