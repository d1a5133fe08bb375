//! Expression evaluation, with CityEngine's default handling of numbers that are not finite: a
//! division by zero or an overflow gives NaN, which passes through arithmetic (`isnan` tests
//! it), and where an operation or function needs a number a NaN reads as 0 with a warning at
//! the expression that carries it ("replace with zero", CGA's inf/nan setting since 2013.1).

use super::ast::{
    ArrayItem, AttrDecl, BinOp, Builtin, Callee, CompFnKind, CompFnPart, CompSel, Expr, ExprKind, Func, FuncDecl, Lit,
    Selector, UnOp, Var,
};
use super::budget::Budget;
use super::diag::Diag;
use super::faces::{ComponentTags, Tags};
use super::geom::{newell, Geometry, Pivot, Scope};
use super::ops;
use super::rng::Rng;
use super::{Array, ElemType, Value};
use std::cell::{Cell, RefCell};
use std::sync::Arc;

/// Deepest chain of user-function calls (a recursive function without an end stops here).
const MAX_CALL_DEPTH: usize = 64;

/// Most elements an array may hold (a range such as `[0:1e12]` stops here).
const MAX_ARRAY_ITEMS: usize = 1 << 20;

/// Longest string a value may be (`G(s) --> G(s + s)` stops here, as does a `replace` or `str`
/// that would grow past it); as long as the longest text file `readTextFile` reads.
pub const MAX_STRING_BYTES: usize = super::workspace::MAX_TEXT_FILE_BYTES as usize;

/// The error at `e` for a string of `len` bytes, if that is longer than [`MAX_STRING_BYTES`].
fn string_limit(len: usize, e: &Expr) -> Result<(), Diag> {
    if len <= MAX_STRING_BYTES {
        return Ok(());
    }
    Err(Diag::new(format!("a string of {len} bytes, above the limit of {MAX_STRING_BYTES}"), e.span.clone())
        .expected(format!("strings of at most {MAX_STRING_BYTES} bytes"))
        .note("does a rule grow a string without end?"))
}

/// A string value, or an error at `e` if it is longer than [`MAX_STRING_BYTES`].
fn bounded_string(s: String, e: &Expr) -> Result<Value, Diag> {
    string_limit(s.len(), e)?;
    Ok(Value::Str(Arc::from(s)))
}

/// The shape a rule (or an attribute default, on the start shape) reads its built-ins from.
#[derive(Clone, Copy, Debug)]
pub struct ShapeVars<'a> {
    pub scope: &'a Scope,
    /// `None`: the initial shape's (see `ShapeVars::pivot`).
    pub pivot: Option<&'a Pivot>,
    /// Whether horizontal and vertical trim planes apply.
    pub trim_on: [bool; 2],
    pub geom: &'a Geometry,
    pub split_index: f64,
    pub split_total: f64,
    pub comp_index: f64,
    pub comp_total: f64,
    pub comp_sel: &'a str,
    pub color: [f32; 3],
    pub initial_origin: [f64; 3],
    pub initial_name: &'a str,
    /// The derivation's seed (`seedian`).
    pub seedian: f64,
    /// The start rule's name (`initialShape.startRule`).
    pub start_rule: &'a str,
    /// Whether the geometry is an inserted asset's, unchanged since (`geometry.isInstanced`).
    pub instanced: bool,
    pub tree_key: TreeKey<'a>,
    /// The component a selector (or a comp function's value) is evaluated on, if it is.
    pub component: Option<Component<'a>>,
    /// Whether the shape's colour was set (it then overrides its geometry's materials).
    pub color_set: bool,
    /// The shape's other material attributes that were set, by name (without `material.`).
    pub material: &'a [(Arc<str>, Arc<str>)],
}

/// Where a shape sits in the shape tree (`getTreeKey`): node `at` of `nodes`, each node its
/// parent's index and its own index among the parent's children. Node 0 is the initial shape;
/// without nodes (attribute defaults) the key is the initial shape's.
#[derive(Clone, Copy, Debug, Default)]
pub struct TreeKey<'a> {
    pub nodes: &'a [(u32, u32)],
    pub at: u32,
}

impl TreeKey<'_> {
    /// CityEngine's form: the child indices from the root down, each followed by `;` (`0;2;1;`).
    pub fn text(&self) -> String {
        let mut path = Vec::new();
        let mut at = self.at as usize;
        while let Some(&(parent, index)) = self.nodes.get(at) {
            path.push(index);
            at = parent as usize;
        }
        if path.is_empty() {
            path.push(0);
        }
        path.iter().rev().map(|i| format!("{i};")).collect()
    }
}

impl ShapeVars<'_> {
    /// The shape's pivot.
    fn pivot(&self) -> Pivot {
        self.pivot.copied().unwrap_or_else(|| Pivot::initial(glam::DVec3::from_array(self.initial_origin)))
    }
}

/// A component of a `comp`, `setback` or comp function: its class and index (what selector
/// words read) and the tags `isTagged` sees on it.
#[derive(Clone, Copy, Debug)]
pub struct Component<'a> {
    pub class: &'a ops::FaceKind,
    pub index: usize,
    pub tags: &'a ComponentTags,
}

/// The tags of a component of a geometry whose faces carry none.
static UNTAGGED: ComponentTags = ComponentTags { own: Tags::EMPTY, by_edges: Tags::EMPTY, by_vertices: Tags::EMPTY };

/// Component `i`'s tags in `tags` ([`ops::component_tags`], empty when nothing is tagged).
pub fn tags_of(tags: &[ComponentTags], i: usize) -> &ComponentTags {
    tags.get(i).unwrap_or(&UNTAGGED)
}

/// For each of the components (their classes), the part that takes it: the first whose
/// selector picks it (CGA's selectors exclude from left to right). `value(x, i)` evaluates
/// expression selector `x` on component `i`, which only components no earlier part took are
/// asked: a number picks the component of that index (with `wrap`, as `setback` counts, of that
/// index modulo the count; a literal index wraps too), a boolean those where it is true.
pub fn choose_parts<'s, T>(
    sels: impl Iterator<Item = &'s CompSel> + Clone,
    components: &[T],
    class: impl Fn(&T) -> &ops::FaceKind,
    wrap: bool,
    mut value: impl FnMut(&Expr, usize) -> Result<Value, Diag>,
) -> Result<Vec<Option<usize>>, Diag> {
    let n = components.len();
    let mut out = vec![None; n];
    for (i, slot) in out.iter_mut().enumerate() {
        for (k, sel) in sels.clone().enumerate() {
            let picked = match sel {
                CompSel::Sel(Selector::Index(j)) if wrap => j % n == i,
                CompSel::Sel(s) => ops::selects(*s, i, class(&components[i])),
                CompSel::Expr(x) => match value(x, i)? {
                    Value::Num(v) if wrap => v.is_finite() && (v.floor() as i64).rem_euclid(n as i64) as usize == i,
                    Value::Num(v) => v >= 0.0 && v.fract() == 0.0 && v as usize == i,
                    Value::Bool(b) => b,
                    other => return Err(type_error(x, "component index or condition", &other)),
                },
            };
            if picked {
                *slot = Some(k);
                break;
            }
        }
    }
    Ok(out)
}

pub struct Env<'a> {
    /// Values of all declarations (attributes and constants).
    pub decls: Decls<'a>,
    pub funcs: &'a [FuncDecl],
    pub params: &'a [Value],
    pub shape: &'a ShapeVars<'a>,
    /// Current depth of user-function calls.
    pub calls: &'a Cell<usize>,
    /// The work and the bytes of values this evaluation may spend.
    pub budget: &'a Budget,
    /// Where the file functions (`readStringTable`, `fileSearch`, ...) look: the workspace and
    /// the folder of the rule file being evaluated.
    pub files: Files<'a>,
}

/// The workspace, the folder paths resolve from, and where a file function's warning goes (a
/// table that is missing reads as empty, with a warning, as in PRT).
#[derive(Clone, Copy)]
pub struct Files<'a> {
    pub workspace: &'a super::Workspace,
    pub dir: &'a std::path::Path,
    /// A warning, at a place in the rule files where there is one.
    pub warn: &'a dyn Fn(Option<&super::ast::Span>, String),
}

/// The declarations an expression reads.
#[derive(Clone, Copy)]
pub enum Decls<'a> {
    /// All evaluated: what rules read.
    Ready(&'a [Value]),
    /// Evaluated when first read, as CityEngine evaluates attribute defaults and constants: a
    /// cycle between declarations is an error only where an evaluation follows it.
    Lazy(&'a LazyDecls<'a>),
}

#[derive(Clone, Copy, PartialEq, Eq)]
enum DeclState {
    Pending,
    Evaluating,
    Ready,
}

/// Declarations evaluated on first read, on one shape (the start shape).
pub struct LazyDecls<'a> {
    decls: &'a [AttrDecl],
    funcs: &'a [FuncDecl],
    shape: &'a ShapeVars<'a>,
    /// Depth of user-function calls while a declaration is evaluated.
    calls: Cell<usize>,
    budget: &'a Budget,
    files: Files<'a>,
    values: RefCell<Vec<Value>>,
    state: RefCell<Vec<DeclState>>,
}

impl<'a> LazyDecls<'a> {
    /// `values[i]` is declaration `i`'s value where `ready[i]`; the others are evaluated when read.
    pub fn new(
        decls: &'a [AttrDecl],
        funcs: &'a [FuncDecl],
        shape: &'a ShapeVars<'a>,
        budget: &'a Budget,
        files: Files<'a>,
        values: Vec<Value>,
        ready: impl Fn(usize) -> bool,
    ) -> Self {
        let state = (0..decls.len()).map(|i| if ready(i) { DeclState::Ready } else { DeclState::Pending }).collect();
        let (values, state) = (RefCell::new(values), RefCell::new(state));
        LazyDecls { decls, funcs, shape, calls: Cell::new(0), budget, files, values, state }
    }

    /// Evaluates declaration `i` unless it already has its value.
    pub fn force(&self, i: usize, rng: &mut Rng) -> Result<(), Diag> {
        if self.state.borrow()[i] != DeclState::Pending {
            return Ok(());
        }
        self.state.borrow_mut()[i] = DeclState::Evaluating;
        let env = Env {
            decls: Decls::Lazy(self),
            funcs: self.funcs,
            params: &[],
            shape: self.shape,
            calls: &self.calls,
            budget: self.budget,
            files: self.files,
        };
        match eval(&self.decls[i].value, &env, rng) {
            Ok(v) => {
                self.values.borrow_mut()[i] = v;
                self.state.borrow_mut()[i] = DeclState::Ready;
                Ok(())
            }
            Err(d) => {
                self.state.borrow_mut()[i] = DeclState::Pending;
                Err(d)
            }
        }
    }

    fn read(&self, i: usize, e: &Expr, rng: &mut Rng) -> Result<Value, Diag> {
        if self.state.borrow()[i] == DeclState::Evaluating {
            return Err(Diag::new(format!("`{}` depends on itself", self.decls[i].name), e.span.clone())
                .expected("declarations whose evaluation does not come back to them"));
        }
        self.force(i, rng)?;
        Ok(self.values.borrow()[i].clone())
    }

    pub fn into_values(self) -> Vec<Value> {
        self.values.into_inner()
    }
}

pub fn lit_value(l: &Lit) -> Value {
    match l {
        Lit::Num(n) => Value::Num(*n),
        Lit::Str(s) => Value::Str(s.clone()),
        Lit::Bool(b) => Value::Bool(*b),
    }
}

/// A result as a value: an infinity (an overflow, a division by zero) is CGA's NaN here, so
/// that no value is ever infinite and every non-finite one is tested by `isnan`.
fn finite(x: f64) -> f64 {
    if x.is_finite() {
        x
    } else {
        f64::NAN
    }
}

/// A number for an operation, index or function: NaN (CGA's "not a number", which a division by
/// zero, `float` of a string that is no number and `readFloatTable` give, and arithmetic on it
/// passes on) reads as 0 here, as in CityEngine, with a warning at the expression that carries it.
pub fn num(e: &Expr, env: &Env, rng: &mut Rng) -> Result<f64, Diag> {
    match eval(e, env, rng)? {
        Value::Num(n) if n.is_nan() => {
            (env.files.warn)(Some(&e.span), "this is not a number (NaN, from a division by zero, an overflow or a value that is no number): read as 0".into());
            Ok(0.0)
        }
        Value::Num(n) => Ok(n),
        other => Err(type_error(e, "number", &other)),
    }
}

pub fn boolean(e: &Expr, env: &Env, rng: &mut Rng) -> Result<bool, Diag> {
    match eval(e, env, rng)? {
        Value::Bool(b) => Ok(b),
        other => Err(type_error(e, "boolean", &other)),
    }
}

pub fn string(e: &Expr, env: &Env, rng: &mut Rng) -> Result<Arc<str>, Diag> {
    match eval(e, env, rng)? {
        Value::Str(s) => Ok(s),
        other => Err(type_error(e, "string", &other)),
    }
}

fn type_error(e: &Expr, want: &str, got: &Value) -> Diag {
    let article = if want.starts_with('a') { "an" } else { "a" };
    Diag::new(format!("expected {article} {want}, found a {} (`{got}`)", got.type_name()), e.span.clone())
        .expected(format!("{article} {want}"))
}

/// The value of `e`, paid for: one work unit for the expression, and what a value it makes
/// costs (`Budget::made`).
pub fn eval(e: &Expr, env: &Env, rng: &mut Rng) -> Result<Value, Diag> {
    env.budget.spend(1).map_err(|x| x.at(&e.span))?;
    let v = eval_expr(e, env, rng)?;
    env.budget.made(&v).map_err(|x| x.at(&e.span))?;
    Ok(v)
}

fn eval_expr(e: &Expr, env: &Env, rng: &mut Rng) -> Result<Value, Diag> {
    match &e.kind {
        ExprKind::Lit(l) => Ok(lit_value(l)),
        ExprKind::Unsupported(message) => Err(Diag::new(message.clone(), e.span.clone())),
        ExprKind::Name(name, var) => match var {
            Var::Attr(i) | Var::Const(i) => match env.decls {
                Decls::Ready(values) => values.get(*i).cloned().ok_or_else(|| {
                    Diag::new(format!("`{name}` is used before it is declared"), e.span.clone())
                        .expected("a declared attribute")
                }),
                Decls::Lazy(lazy) => lazy.read(*i, e, rng),
            },
            Var::Param(i) => env
                .params
                .get(*i)
                .cloned()
                .ok_or_else(|| Diag::new(format!("rule parameter `{name}` has no value"), e.span.clone())),
            Var::Builtin(b) => Ok(builtin(*b, env.shape)),
            Var::Func(f) => call_user(*f, &[], e, env, rng),
            Var::Unresolved => Err(Diag::new(format!("unknown name `{name}`"), e.span.clone())),
        },
        ExprKind::With(locals, body) => {
            let mut params = env.params.to_vec();
            for (_, value) in locals {
                let v = eval(value, &Env { params: &params, ..*env }, rng)?;
                params.push(v);
            }
            eval(body, &Env { params: &params, ..*env }, rng)
        }
        ExprKind::Unary(op, inner) => match eval(inner, env, rng)? {
            Value::Array(a) => {
                let items = a.items.iter().map(|v| unary(*op, v.clone(), inner)).collect::<Result<Vec<_>, _>>()?;
                Ok(Value::Array(Arc::new(Array { items, ..(*a).clone() })))
            }
            v => unary(*op, v, inner),
        },
        ExprKind::Array(rows) => array_literal(rows, e, env, rng),
        ExprKind::Index(array, index) => index_array(array, index, env, rng),
        ExprKind::CompFn(kind, parts) => comp_fn(*kind, parts, env, rng),
        ExprKind::Binary(BinOp::And, a, b) => Ok(Value::Bool(boolean(a, env, rng)? && boolean(b, env, rng)?)),
        ExprKind::Binary(BinOp::Or, a, b) => Ok(Value::Bool(boolean(a, env, rng)? || boolean(b, env, rng)?)),
        ExprKind::Binary(op, a, b) => {
            let x = eval(a, env, rng)?;
            let y = eval(b, env, rng)?;
            binary(*op, x, y, e)
        }
        ExprKind::Cases(branches, otherwise) => {
            for (c, v) in branches {
                if boolean(c, env, rng)? {
                    return eval(v, env, rng);
                }
            }
            eval(otherwise, env, rng)
        }
        ExprKind::Stochastic(branches, otherwise) => {
            let roll = rng.next_f64() * 100.0;
            let mut acc = 0.0;
            for (p, v) in branches {
                acc += num(p, env, rng)?;
                if roll < acc {
                    return eval(v, env, rng);
                }
            }
            eval(otherwise, env, rng)
        }
        ExprKind::Call(name, callee, args) => match callee {
            Callee::User(f) => {
                let mut values = Vec::with_capacity(args.len());
                for a in args {
                    values.push(eval(a, env, rng)?);
                }
                call_user(*f, &values, e, env, rng)
            }
            Callee::Builtin(func) => call_builtin(*func, args, e, env, rng),
            Callee::Unresolved => Err(Diag::new(format!("unknown function `{name}`"), e.span.clone())),
        },
    }
}

fn unary(op: UnOp, v: Value, inner: &Expr) -> Result<Value, Diag> {
    match (op, v) {
        (UnOp::Neg, Value::Num(n)) => Ok(Value::Num(-n)),
        (UnOp::Not, Value::Bool(b)) => Ok(Value::Bool(!b)),
        (UnOp::Neg, other) => Err(type_error(inner, "number", &other)),
        (UnOp::Not, other) => Err(type_error(inner, "boolean", &other)),
    }
}

fn elem_type(v: &Value) -> Option<ElemType> {
    match v {
        Value::Num(_) => Some(ElemType::Num),
        Value::Str(_) => Some(ElemType::Str),
        Value::Bool(_) => Some(ElemType::Bool),
        Value::Array(_) => None,
    }
}

/// The value an array of `elem` holds where nothing was given (the comp function's unselected
/// components).
fn zero(elem: ElemType) -> Value {
    match elem {
        ElemType::Num => Value::Num(0.0),
        ElemType::Str => Value::Str(Arc::from("")),
        ElemType::Bool => Value::Bool(false),
    }
}

/// An array of scalars, all of one type (an error at `e` otherwise).
fn make_array(items: Vec<Value>, cols: Option<usize>, e: &Expr) -> Result<Value, Diag> {
    let elem = items.first().and_then(elem_type).unwrap_or(ElemType::Num);
    if let Some(odd) = items.iter().find(|v| elem_type(v) != Some(elem)) {
        let first = items.first().map_or("number", Value::type_name);
        return Err(Diag::new(
            format!("an array holds values of one type: found a {} among {first}s", odd.type_name()),
            e.span.clone(),
        )
        .expected(format!("{first} values")));
    }
    Ok(Value::Array(Arc::new(Array { elem, items, cols })))
}

/// The numbers of an inclusive range `from:to` or `from:step:to`.
fn range_values(from: &Expr, step: Option<&Expr>, to: &Expr, env: &Env, rng: &mut Rng) -> Result<Vec<f64>, Diag> {
    let a = num(from, env, rng)?;
    let s = match step {
        Some(s) => num(s, env, rng)?,
        None => 1.0,
    };
    let b = num(to, env, rng)?;
    let span = from.span.start..to.span.end;
    if s == 0.0 {
        return Err(Diag::new("a range with step 0", span).expected("a non-zero step"));
    }
    let count = ((b - a) / s).floor() + 1.0;
    if count > MAX_ARRAY_ITEMS as f64 {
        return Err(Diag::new(format!("the range has more than {MAX_ARRAY_ITEMS} values"), span));
    }
    Ok((0..count.max(0.0) as usize).map(|k| a + k as f64 * s).collect())
}

/// A block of a literal's row: its rows of cells.
type Block = Vec<Vec<Value>>;

/// `[a, b ; c, d]`. A one-row literal of scalars and 1-D arrays is a 1-D array (arrays are
/// spliced in); otherwise each item is a block (a scalar 1×1, a range one row, a 1-D array a
/// column, a 2-D array its rows), blocks in a row sit side by side and rows stack.
fn array_literal(rows: &[Vec<ArrayItem>], e: &Expr, env: &Env, rng: &mut Rng) -> Result<Value, Diag> {
    let mut grid: Vec<(Vec<Block>, &[ArrayItem])> = Vec::with_capacity(rows.len());
    let mut two_d = rows.len() > 1;
    let mut total = 0usize;
    for row in rows {
        let mut blocks = Vec::with_capacity(row.len());
        for item in row {
            if total > MAX_ARRAY_ITEMS {
                return Err(Diag::new(format!("the array has more than {MAX_ARRAY_ITEMS} values"), e.span.clone()));
            }
            blocks.push(match item {
                ArrayItem::Value(x) => match eval(x, env, rng)? {
                    Value::Array(a) => match a.cols {
                        None => a.items.iter().map(|v| vec![v.clone()]).collect(),
                        Some(c) => {
                            two_d = true;
                            a.items.chunks(c.max(1)).map(<[Value]>::to_vec).collect()
                        }
                    },
                    v => vec![vec![v]],
                },
                ArrayItem::Range(a, s, b) => {
                    vec![range_values(a, s.as_ref(), b, env, rng)?.into_iter().map(Value::Num).collect()]
                }
            });
            total += blocks.last().map_or(0, |b: &Block| b.iter().map(Vec::len).sum());
        }
        grid.push((blocks, row));
    }
    if total > MAX_ARRAY_ITEMS {
        return Err(Diag::new(format!("the array has more than {MAX_ARRAY_ITEMS} values"), e.span.clone()));
    }
    if !two_d {
        let items: Vec<Value> = grid.into_iter().flat_map(|(blocks, _)| blocks).flatten().flatten().collect();
        return make_array(items, None, e);
    }
    let mut items = Vec::new();
    let mut cols = None;
    for (blocks, row) in grid {
        let height = blocks.first().map_or(0, Vec::len);
        if let Some(k) = blocks.iter().position(|b| b.len() != height) {
            let span = row.get(k).map_or(e.span.clone(), |i| match i {
                ArrayItem::Value(x) | ArrayItem::Range(x, _, _) => x.span.clone(),
            });
            return Err(Diag::new(
                format!("items side by side in an array need the same row count: {} and {height}", blocks[k].len()),
                span,
            ));
        }
        for r in 0..height {
            let line: Vec<Value> = blocks.iter().flat_map(|b| b[r].iter().cloned()).collect();
            if *cols.get_or_insert(line.len()) != line.len() {
                return Err(Diag::new(
                    format!("the rows of an array need the same length: {} and {}", cols.unwrap_or(0), line.len()),
                    e.span.clone(),
                )
                .expected("rows of equal length"));
            }
            items.extend(line);
        }
    }
    make_array(items, Some(cols.unwrap_or(0)), e)
}

/// The positions one index item selects, each checked against `len`; `None` for a range.
fn positions(item: &ArrayItem, len: usize, env: &Env, rng: &mut Rng) -> Result<(Vec<Option<usize>>, bool), Diag> {
    let (values, span, single) = match item {
        // An index array picks those positions; a boolean one (logical indexing) the positions
        // where it is true.
        ArrayItem::Value(x) => match eval(x, env, rng)? {
            Value::Num(n) => (vec![n], x.span.clone(), true),
            Value::Array(a) if a.elem == ElemType::Bool => {
                let picked = a.items.iter().enumerate().filter(|(_, v)| **v == Value::Bool(true));
                (picked.map(|(k, _)| k as f64).collect(), x.span.clone(), false)
            }
            Value::Array(a) if a.elem == ElemType::Num => {
                let picked = a.items.iter().map(|v| if let Value::Num(n) = v { *n } else { 0.0 });
                (picked.collect(), x.span.clone(), false)
            }
            other => return Err(type_error(x, "number or index array", &other)),
        },
        ArrayItem::Range(a, s, b) => (range_values(a, s.as_ref(), b, env, rng)?, a.span.start..b.span.end, false),
    };
    if values.iter().any(|v| v.is_nan()) {
        return Err(Diag::new("an index that is not a number (NaN)", span).expected("a number"));
    }
    // CGA truncates a float index; one outside the array (negative, or past its end) picks the
    // element type's default (0, false or ""), as CityEngine's index operator does.
    let out = values.into_iter().map(|v| v.trunc()).map(|i| (i >= 0.0 && i < len as f64).then_some(i as usize));
    Ok((out.collect(), single))
}

/// The element of `a` at `k`, or the default of its type for an index outside it.
fn element(a: &Array, k: Option<usize>) -> Value {
    match k.and_then(|k| a.items.get(k)) {
        Some(v) => v.clone(),
        None => match a.elem {
            ElemType::Num => Value::Num(0.0),
            ElemType::Bool => Value::Bool(false),
            ElemType::Str => Value::Str(Arc::from("")),
        },
    }
}

/// `a[i]` (a position counted row by row), `a[row, column]`, or with ranges a part of the array.
fn index_array(array: &Expr, index: &[ArrayItem], env: &Env, rng: &mut Rng) -> Result<Value, Diag> {
    let a = match eval(array, env, rng)? {
        Value::Array(a) => a,
        other => return Err(type_error(array, "array", &other)),
    };
    let span = array.span.start..index.last().map_or(array.span.end, |i| match i {
        ArrayItem::Value(x) | ArrayItem::Range(_, _, x) => x.span.end,
    });
    let e = Expr { kind: ExprKind::Lit(Lit::Bool(false)), span };
    match index {
        [i] => {
            let (at, single) = positions(i, a.items.len(), env, rng)?;
            if single {
                return Ok(element(&a, at[0]));
            }
            make_array(at.into_iter().map(|k| element(&a, k)).collect(), None, &e)
        }
        [r, c] => {
            let cols = a.columns();
            let (rows, one_row) = positions(r, a.rows(), env, rng)?;
            let (columns, one_column) = positions(c, cols, env, rng)?;
            let at = |r: Option<usize>, c: Option<usize>| r.zip(c).map(|(r, c)| r * cols + c);
            let picked: Vec<Value> =
                rows.iter().flat_map(|&r| columns.iter().map(move |&c| at(r, c))).map(|k| element(&a, k)).collect();
            match (one_row, one_column) {
                (true, true) => Ok(picked[0].clone()),
                (false, false) => make_array(picked, Some(columns.len()), &e),
                _ => make_array(picked, None, &e),
            }
        }
        _ => Err(Diag::new("an array index takes one or two positions", e.span.clone())),
    }
}

/// The comp function: for each component of the current shape, the value of the first part
/// whose selector picks it (unselected components get 0, `""` or `false`). Values are evaluated
/// on the component (its scope and geometry; `comp.index` and `comp.total` count the part's
/// components), a `sel = value` part's once, on its components together; expression selectors
/// on the component in the shape's frame.
fn comp_fn<'a>(kind: CompFnKind, parts: &'a [CompFnPart], env: &Env<'a>, rng: &mut Rng) -> Result<Value, Diag> {
    let (scope, geom) = (env.shape.scope, env.shape.geom);
    let comps: Vec<(ops::FaceKind, ops::Shaped)> = match kind {
        CompFnKind::Faces => {
            let with_border = parts.iter().any(|p| matches!(p.sel, CompSel::Sel(Selector::Inside | Selector::Border)));
            ops::comp_faces(scope, geom, with_border)
        }
        CompFnKind::FaceEdges => {
            ops::setback_edges(scope, geom).into_iter().zip(ops::setback_edge_shapes(scope, geom)).collect()
        }
        CompFnKind::Edges => ops::comp_edges(scope, geom),
        CompFnKind::Vertices => ops::comp_vertices(scope, geom),
    };
    let which = match kind {
        CompFnKind::Faces => ops::Components::Faces,
        CompFnKind::FaceEdges => ops::Components::FaceEdges { all: true },
        CompFnKind::Edges => ops::Components::Edges,
        CompFnKind::Vertices => ops::Components::Vertices,
    };
    let tags = ops::component_tags(which, scope, geom);
    let on = |i: usize, index: f64, total: f64, sel: &'a str| ShapeVars {
        scope: &comps[i].1 .0,
        geom: &comps[i].1 .1,
        comp_index: index,
        comp_total: total,
        comp_sel: sel,
        component: Some(Component { class: &comps[i].0, index: i, tags: tags_of(&tags, i) }),
        ..*env.shape
    };
    let n = comps.len() as f64;
    let sels = parts.iter().map(|p| &p.sel);
    // Selectors see each component in the shape's frame (see `ops::in_parent_frame`).
    let mut framed: Vec<Option<ops::Shaped>> = vec![None; comps.len()];
    let chosen = choose_parts(
        sels,
        &comps,
        |c| &c.0,
        false,
        |x, i| {
            let (s, g) = framed[i].get_or_insert_with(|| ops::in_parent_frame(&comps[i].1, scope));
            let vars = ShapeVars { scope: s, geom: g, ..on(i, i as f64, n, "") };
            eval(x, &Env { shape: &vars, ..*env }, rng)
        },
    )?;
    let mut per_part = vec![0usize; parts.len()];
    for k in chosen.iter().flatten() {
        per_part[*k] += 1;
    }
    // A combined part's value, evaluated on its components together when first needed.
    let mut combined: Vec<Option<Value>> = vec![None; parts.len()];
    let mut seen = vec![0usize; parts.len()];
    let mut values = Vec::with_capacity(comps.len());
    let mut elem = None;
    for (i, k) in chosen.iter().enumerate() {
        let Some(k) = *k else {
            values.push(None);
            continue;
        };
        let p = &parts[k];
        let v = if p.combine {
            match &combined[k] {
                Some(v) => v.clone(),
                None => {
                    let members: Vec<(&Scope, &Geometry)> = chosen
                        .iter()
                        .zip(&comps)
                        .filter(|(c, _)| **c == Some(k))
                        .map(|(_, (_, (s, g)))| (s, g))
                        .collect();
                    let (polys, faces) = super::geom::gather(&members);
                    let first = members[0].0;
                    let (s, g) = super::geom::fit(polys, first.axes, false, first.origin);
                    let g = g.with_faces(faces);
                    let vars = ShapeVars {
                        scope: &s,
                        geom: &g,
                        comp_index: 0.0,
                        comp_total: 1.0,
                        comp_sel: &p.name,
                        component: None,
                        ..*env.shape
                    };
                    let v = eval(&p.value, &Env { shape: &vars, ..*env }, rng)?;
                    combined[k] = Some(v.clone());
                    v
                }
            }
        } else {
            let vars = on(i, seen[k] as f64, per_part[k] as f64, &p.name);
            seen[k] += 1;
            eval(&p.value, &Env { shape: &vars, ..*env }, rng)?
        };
        let t = elem_type(&v).ok_or_else(|| {
            Diag::new("a comp function's values are numbers, strings or booleans", p.value.span.clone())
                .expected("a scalar value")
        })?;
        if *elem.get_or_insert(t) != t {
            return Err(type_error(&p.value, parts_type(elem), &v));
        }
        values.push(Some(v));
    }
    let elem = elem.unwrap_or(ElemType::Num);
    let items = values.into_iter().map(|v| v.unwrap_or_else(|| zero(elem))).collect();
    Ok(Value::Array(Arc::new(Array { elem, items, cols: None })))
}

fn parts_type(elem: Option<ElemType>) -> &'static str {
    match elem {
        Some(ElemType::Str) => "string",
        Some(ElemType::Bool) => "boolean",
        _ => "number",
    }
}

fn call_user(f: usize, args: &[Value], e: &Expr, env: &Env, rng: &mut Rng) -> Result<Value, Diag> {
    let decl = &env.funcs[f];
    let depth = env.calls.get() + 1;
    if depth > MAX_CALL_DEPTH {
        return Err(Diag::new(
            format!("function `{}` calls itself more than {MAX_CALL_DEPTH} levels deep", decl.name),
            e.span.clone(),
        )
        .note("is the function recursive without an end?"));
    }
    env.calls.set(depth);
    let inner = Env { params: args, ..*env };
    let v = eval(&decl.body, &inner, rng);
    env.calls.set(depth - 1);
    v
}

fn builtin(b: Builtin, s: &ShapeVars) -> Value {
    let sc = s.scope;
    let euler = || sc.euler_degrees();
    Value::Num(match b {
        Builtin::ScopeSx => sc.size.x,
        Builtin::ScopeSy => sc.size.y,
        Builtin::ScopeSz => sc.size.z,
        Builtin::ScopeTx => sc.origin.x,
        Builtin::ScopeTy => sc.origin.y,
        Builtin::ScopeTz => sc.origin.z,
        Builtin::ScopeRx => euler()[0],
        Builtin::ScopeRy => euler()[1],
        Builtin::ScopeRz => euler()[2],
        Builtin::ScopeElevation => sc.origin.y,
        Builtin::SplitIndex => s.split_index,
        Builtin::SplitTotal => s.split_total,
        Builtin::CompIndex => s.comp_index,
        Builtin::CompTotal => s.comp_total,
        Builtin::GeometryArea => area(s, None),
        Builtin::GeometryHeight => {
            let ys = s.geom.world(sc).into_iter().flatten().map(|v| v.y);
            let (lo, hi) = ys.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), y| (lo.min(y), hi.max(y)));
            if hi >= lo {
                hi - lo
            } else {
                0.0
            }
        }
        Builtin::GeometryVertices => ops::vertex_count(sc, s.geom) as f64,
        Builtin::GeometryEdges => ops::edge_count(sc, s.geom) as f64,
        Builtin::GeometryFaces => s.geom.polys.len() as f64,
        Builtin::GeometryConcave => return Value::Bool(s.geom.world(sc).iter().any(|p| concave(p))),
        Builtin::GeometryHoles | Builtin::UvMin => 0.0,
        Builtin::UvMax => 1.0,
        Builtin::GeometryVolume => volume(s),
        Builtin::CompSel => return Value::Str(Arc::from(s.comp_sel)),
        Builtin::TrimSwitch(k) => return Value::Bool(s.trim_on[k]),
        Builtin::Selects(sel) => return Value::Bool(s.component.is_some_and(|c| ops::selects(sel, c.index, c.class))),
        Builtin::InitialOriginX => s.initial_origin[0],
        Builtin::PivotPosition(k) => (s.pivot().origin - glam::DVec3::from_array(s.initial_origin))[k],
        Builtin::PivotAngle(k) => super::geom::euler_degrees(s.pivot().axes)[k],
        Builtin::InitialOriginY => s.initial_origin[1],
        Builtin::InitialOriginZ => s.initial_origin[2],
        Builtin::InitialName => return Value::Str(Arc::from(s.initial_name)),
        Builtin::InitialStartRule => return Value::Str(Arc::from(s.start_rule)),
        Builtin::ColorR => s.color[0] as f64,
        Builtin::ColorG => s.color[1] as f64,
        Builtin::ColorB => s.color[2] as f64,
        Builtin::ColorHex => {
            let c = |v: f32| (v.clamp(0.0, 1.0) * 255.0).round() as u8;
            return Value::Str(Arc::from(format!("#{:02x}{:02x}{:02x}", c(s.color[0]), c(s.color[1]), c(s.color[2]))));
        }
        Builtin::Material(i) => {
            let (name, kind, default) = &super::material::attributes()[usize::from(i)];
            let set = s.material.iter().find(|(n, _)| **n == **name).map(|(_, v)| &**v);
            return super::material::value_of(*kind, set.unwrap_or(default));
        }
        Builtin::Seedian => s.seedian,
        Builtin::TreeKey => return Value::Str(Arc::from(s.tree_key.text())),
    })
}

/// An asset's metadata value as a value of the default's type (a number, boolean, string or a
/// 1-D array of one of them); `None` when it has another type, as `assetMetadata` then gives
/// the default.
fn metadata_value(v: &serde_json::Value, default: &Value) -> Option<Value> {
    let scalar = |v: &serde_json::Value, elem: ElemType| match elem {
        ElemType::Num => v.as_f64().filter(|x| x.is_finite()).map(Value::Num),
        ElemType::Bool => v.as_bool().map(Value::Bool),
        ElemType::Str => v.as_str().map(|s| Value::Str(Arc::from(s))),
    };
    match default {
        Value::Array(a) if a.cols.is_none() => {
            let items = v.as_array()?.iter().map(|x| scalar(x, a.elem)).collect::<Option<Vec<_>>>()?;
            Some(Value::Array(Arc::new(super::Array { elem: a.elem, items, cols: None })))
        }
        Value::Array(_) => None,
        scalar_default => scalar(v, elem_type(scalar_default)?),
    }
}

fn concave(p: &[glam::DVec3]) -> bool {
    let n = newell(p);
    let k = p.len();
    (0..k).any(|i| {
        let (a, b, c) = (p[i], p[(i + 1) % k], p[(i + 2) % k]);
        (b - a).cross(c - b).dot(n) < -1e-9
    })
}

/// Area of the faces `selector` picks (all faces without one), classified by world y like `comp(f)`.
/// `#rrggbb` as components in [0, 1].
/// `#rrggbb`, `#rrggbbaa` (opacity ignored) or the short `#rgb` as an RGB colour.
pub fn parse_hex(s: &str) -> Option<[f32; 3]> {
    super::library::hex_components(s).map(|c| [c[0] as f32, c[1] as f32, c[2] as f32])
}

/// Hue in degrees [0, 360), saturation and value in [0, 1] → RGB in [0, 1].
fn hsv_to_rgb(h: f64, s: f64, v: f64) -> [f64; 3] {
    let c = v * s;
    let x = c * (1.0 - ((h / 60.0) % 2.0 - 1.0).abs());
    let (r, g, b) = match (h / 60.0) as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = v - c;
    [r + m, g + m, b + m]
}

/// RGB in [0, 1] → hue in degrees [0, 360), saturation and value in [0, 1].
fn rgb_to_hsv([r, g, b]: [f64; 3]) -> [f64; 3] {
    let (max, min) = (r.max(g).max(b), r.min(g).min(b));
    let d = max - min;
    let h = if d == 0.0 {
        0.0
    } else if max == r {
        60.0 * ((g - b) / d).rem_euclid(6.0)
    } else if max == g {
        60.0 * ((b - r) / d + 2.0)
    } else {
        60.0 * ((r - g) / d + 4.0)
    };
    [h, if max == 0.0 { 0.0 } else { d / max }, max]
}

/// The volume a closed mass encloses (divergence theorem over its fanned faces); 0 when open.
fn volume(s: &ShapeVars) -> f64 {
    if !s.geom.closed {
        return 0.0;
    }
    let six_v: f64 = s
        .geom
        .world(s.scope)
        .iter()
        .flat_map(|p| (1..p.len().saturating_sub(1)).map(move |i| p[0].dot(p[i].cross(p[i + 1]))))
        .sum();
    (six_v / 6.0).abs()
}

/// The steepest face's slope against the horizontal, in degrees (0 for a flat lot, 90 for a wall).
/// How badly an asset of `size` fits a scope of `scope` along `axes`: the sum of the size
/// differences, or with `ratio` of the log differences of the proportions between the axes.
fn asset_misfit(size: glam::DVec3, scope: glam::DVec3, axes: &[usize], ratio: bool) -> f64 {
    if !ratio || axes.len() < 2 {
        return axes.iter().map(|&k| (size[k] - scope[k]).abs()).sum();
    }
    let log_ratio = |v: glam::DVec3, a: usize, b: usize| (v[a].max(1e-9) / v[b].max(1e-9)).ln();
    let mut misfit = 0.0;
    for (i, &a) in axes.iter().enumerate() {
        for &b in &axes[i + 1..] {
            misfit += (log_ratio(size, a, b) - log_ratio(scope, a, b)).abs();
        }
    }
    misfit
}

/// The compass direction (clockwise from north, −z; east is +x) the steepest face looks to.
fn azimuth(s: &ShapeVars) -> f64 {
    let steepest = s
        .geom
        .world(s.scope)
        .iter()
        .filter_map(|p| newell(p).try_normalize())
        .max_by(|a, b| b.y.abs().total_cmp(&a.y.abs()));
    match steepest {
        Some(n) if n.x.hypot(n.z) > 1e-12 => n.x.atan2(-n.z).to_degrees().rem_euclid(360.0),
        _ => 0.0,
    }
}

fn max_slope(s: &ShapeVars) -> f64 {
    s.geom
        .world(s.scope)
        .iter()
        .filter_map(|p| {
            let n = newell(p);
            (n.length() > 1e-12).then(|| n.normalize().y.abs().clamp(0.0, 1.0).acos().to_degrees())
        })
        .fold(0.0, f64::max)
}

fn area(s: &ShapeVars, selector: Option<&str>) -> f64 {
    s.geom
        .world(s.scope)
        .iter()
        .map(|p| {
            let n = newell(p);
            let len = n.length();
            let ny = if len > 0.0 { n.y / len } else { 0.0 };
            let keep = match selector {
                None | Some("all") => true,
                Some("top") => ny > 0.7,
                Some("bottom") => ny < -0.7,
                Some("side" | "vertical") => ny.abs() <= 0.7,
                Some("horizontal") => ny.abs() > 0.7,
                Some(_) => true,
            };
            if keep {
                0.5 * len
            } else {
                0.0
            }
        })
        .sum()
}

/// A colour as material attribute rows (`color.r`, `color.g`, `color.b`).
fn material_color(c: [f32; 3]) -> Vec<(String, String)> {
    ["color.r", "color.g", "color.b"].iter().zip(c).map(|(n, v)| (n.to_string(), v.to_string())).collect()
}

/// Material rows `base` with those of `over` in their place, sorted by name.
fn overlay(base: Vec<(String, String)>, over: Vec<(String, String)>) -> Vec<(String, String)> {
    let mut rows: std::collections::BTreeMap<String, String> = base.into_iter().collect();
    rows.extend(over);
    rows.into_iter().collect()
}

/// Items of a CGA string list: `"a;b;c;"`.
fn list_items(s: &str) -> Vec<&str> {
    super::library::items(s).collect()
}

/// `convert(...)`: a position or orientation given in one coordinate system, in another. The
/// pivot, object and world systems are one here (the initial shape's frame is the world's), so
/// only the scope differs.
fn convert(args: &[Expr], e: &Expr, env: &Env, rng: &mut Rng) -> Result<Value, Diag> {
    let word = |i: usize| match &args[i].kind {
        ExprKind::Lit(Lit::Str(w)) => Some(&**w),
        _ => None,
    };
    let bad =
        |i: usize, want: &str| Diag::new(format!("`convert` expects {want} here"), args[i].span.clone()).expected(want);
    let (component, first) = match args.len() {
        7 => (
            Some(match word(0) {
                Some("x") => 0,
                Some("y") => 1,
                Some("z") => 2,
                _ => return Err(bad(0, "`x`, `y` or `z`")),
            }),
            1,
        ),
        4 => (None, 0),
        _ => return Err(Diag::new("`convert` takes 7 arguments, or 4 with an array", e.span.clone())),
    };
    // Each system as its origin and axes in the world; `object` is the world's frame here.
    let sc = env.shape.scope;
    let pivot = env.shape.pivot();
    let system = |i: usize| match word(i) {
        Some("scope") => Ok((sc.origin, sc.matrix())),
        Some("pivot") => Ok((pivot.origin, pivot.matrix())),
        Some("object" | "world") => Ok((glam::DVec3::ZERO, glam::DMat3::IDENTITY)),
        _ => Err(bad(i, "`scope`, `pivot`, `object` or `world`")),
    };
    let ((from_origin, from), (to_origin, to)) = (system(first)?, system(first + 1)?);
    let orient = match word(first + 2) {
        Some("pos") => false,
        Some("orient") => true,
        _ => return Err(bad(first + 2, "`pos` or `orient`")),
    };
    let v = if component.is_some() {
        glam::DVec3::new(num(&args[4], env, rng)?, num(&args[5], env, rng)?, num(&args[6], env, rng)?)
    } else {
        let a = array_arg(&args[3], env, rng)?;
        match a.items.as_slice() {
            [Value::Num(x), Value::Num(y), Value::Num(z)] => glam::DVec3::new(*x, *y, *z),
            _ => return Err(bad(3, "an array of three numbers")),
        }
    };
    let out = if (from_origin, from) == (to_origin, to) {
        v
    } else if orient {
        let [a, b, c] = v.to_array().map(f64::to_radians);
        let r = glam::DMat3::from_rotation_x(a) * glam::DMat3::from_rotation_y(b) * glam::DMat3::from_rotation_z(c);
        let turned = to.transpose() * from * r;
        glam::DVec3::from_array(super::geom::euler_degrees([turned.x_axis, turned.y_axis, turned.z_axis]))
    } else {
        to.transpose() * (from_origin + from * v - to_origin)
    };
    match component {
        Some(k) => Ok(Value::Num(finite(out[k]))),
        None => make_array(out.to_array().into_iter().map(Value::Num).collect(), None, e),
    }
}

/// The name a call is written with, for messages.
fn fn_name(e: &Expr) -> &str {
    match &e.kind {
        ExprKind::Call(name, ..) => name,
        _ => "function",
    }
}

fn call_builtin(func: Func, args: &[Expr], e: &Expr, env: &Env, rng: &mut Rng) -> Result<Value, Diag> {
    let word = |i: usize| -> Option<&str> {
        match args.get(i).map(|a| &a.kind) {
            Some(ExprKind::Lit(Lit::Str(w))) => Some(&**w),
            _ => None,
        }
    };
    let text = |i: usize, rng: &mut Rng| string(&args[i], env, rng);
    let number = |i: usize, rng: &mut Rng| num(&args[i], env, rng);
    let str_value = |s: String| bounded_string(s, e);
    match func {
        Func::Util(u) => {
            let values = args.iter().map(|a| eval(a, env, rng)).collect::<Result<Vec<_>, _>>()?;
            let v = u.apply(&values).map_err(|m| Diag::new(format!("`{}`: {m}", fn_name(e)), e.span.clone()))?;
            if let Value::Str(s) = &v {
                string_limit(s.len(), e)?;
            }
            return Ok(v);
        }
        Func::Convert => return convert(args, e, env, rng),
        Func::UvExtent(v) => {
            let normalized = match word(1) {
                Some("unitSpace") => false,
                Some("uvSpace") | None => true,
                Some(other) => {
                    return Err(Diag::new(format!("bad texture space `{other}`"), args[1].span.clone())
                        .expected("`uvSpace` or `unitSpace`"))
                }
            };
            let size = env.shape.scope.size;
            let extent = size[ops::uv_axis(size, v)];
            return Ok(Value::Num(if normalized {
                if extent > 0.0 {
                    1.0
                } else {
                    0.0
                }
            } else {
                extent
            }));
        }
        Func::IsOriented => {
            let name = word(0).unwrap_or("");
            let sel = super::ast::Selector::from_name(name).ok_or_else(|| {
                Diag::new(format!("unknown selector `{name}`"), e.span.clone())
                    .expected("a face selector such as `front`")
            })?;
            let faces = ops::comp_faces(env.shape.scope, env.shape.geom, false);
            return Ok(Value::Bool(faces.iter().enumerate().any(|(i, (class, _))| ops::selects(sel, i, class))));
        }
        Func::IsTagged => {
            let Some(c) = env.shape.component else {
                return Err(Diag::new("`isTagged` selects components: it is evaluated in a selector of `comp`, `setback` or `modify`, or a comp function's value", e.span.clone())
                    .expected("`comp(f) { isTagged(\"name\") : ... }`"));
            };
            let query = text(0, rng)?;
            let tags = match (args.len(), word(1)) {
                (1, _) => &c.tags.own,
                (_, Some("e")) => &c.tags.by_edges,
                (_, Some("v")) => &c.tags.by_vertices,
                _ => {
                    return Err(
                        Diag::new("bad subcomponent for `isTagged`", args[1].span.clone()).expected("`e` or `v`")
                    )
                }
            };
            return Ok(Value::Bool(tags.matches(Some(&query))));
        }
        Func::Tags | Func::HasTags => {
            let query = if args.is_empty() { None } else { Some(text(0, rng)?) };
            let (faces, edges, vertices) = match (args.len(), word(1)) {
                (0 | 1, _) | (_, Some("all")) => (true, true, true),
                (_, Some("faces")) => (true, false, false),
                (_, Some("edges")) => (false, true, false),
                (_, Some("vertices")) => (false, false, true),
                _ => {
                    return Err(Diag::new(format!("bad components for `{}`", fn_name(e)), args[1].span.clone())
                        .expected("`all`, `faces`, `edges` or `vertices`"))
                }
            };
            let query = query.as_deref();
            let mut found: Vec<Arc<str>> = Vec::new();
            for f in &env.shape.geom.faces {
                let mut take = |t: &Tags| {
                    found.extend(t.iter().filter(|x| query.is_none_or(|q| super::faces::query_matches(q, x))).cloned())
                };
                if faces {
                    take(&f.tags);
                }
                for c in &f.corners {
                    if edges {
                        take(&c.edge);
                    }
                    if vertices {
                        take(&c.vertex);
                    }
                }
            }
            found.sort();
            found.dedup();
            if func == Func::HasTags {
                return Ok(Value::Bool(!found.is_empty()));
            }
            let items = found.into_iter().map(Value::Str).collect();
            return Ok(Value::Array(Arc::new(Array { elem: ElemType::Str, items, cols: None })));
        }
        Func::GetMaterial => {
            let bad = |i: usize, want: &str| {
                Diag::new(format!("bad {} for `getMaterial`", ["source", "mode"][i]), args[i].span.clone())
                    .expected(want)
            };
            let s = env.shape;
            let shape_rows = || {
                let colour = s.color_set.then(|| material_color(s.color)).into_iter().flatten();
                colour.chain(s.material.iter().map(|(n, v)| (n.to_string(), v.to_string()))).collect::<Vec<_>>()
            };
            // The geometry's material: the first its faces carry (asset materials are not kept).
            let geometry_rows = || s.geom.faces.iter().find_map(|f| f.color).map(material_color).unwrap_or_default();
            let changed = match word(0) {
                Some("shape") => shape_rows(),
                Some("geometry") => geometry_rows(),
                Some("used") => overlay(geometry_rows(), shape_rows()),
                _ => return Err(bad(0, "`used`, `shape` or `geometry`")),
            };
            let rows = match word(1) {
                Some("changed") => overlay(Vec::new(), changed),
                Some("all") => {
                    let defaults =
                        super::material::attributes().iter().map(|(n, _, d)| (n.clone(), d.clone())).collect();
                    overlay(defaults, changed)
                }
                _ => return Err(bad(1, "`changed` or `all`")),
            };
            return Ok(super::material::table(rows));
        }
        Func::ReadMaterial => {
            let rel = text(0, rng)?;
            let ext =
                std::path::Path::new(&*rel).extension().and_then(|x| x.to_str()).unwrap_or("").to_ascii_lowercase();
            let folder = rel.rsplit_once('/').map_or("", |(d, _)| d);
            let rows = match env.files.workspace.read_text(env.files.dir, &rel) {
                Ok(content) => super::material::read_file(&content, &ext, folder)
                    .map_err(|m| Diag::new(format!("\"{rel}\": {m}"), e.span.clone()))?,
                Err(m) => {
                    (env.files.warn)(Some(&e.span), format!("{m}; the material reads as empty"));
                    Vec::new()
                }
            };
            return Ok(super::material::table(rows));
        }
        Func::Materials => {
            // One material per colour the faces carry (and one for faces without); names are not
            // kept, and a geometry whose faces carry none has the one default material.
            let mut colors: Vec<Option<[u32; 3]>> = Vec::new();
            let geom = env.shape.geom;
            for i in 0..geom.polys.len().max(1) {
                let c = geom.face(i).and_then(|f| f.color).map(|c| c.map(f32::to_bits));
                if !colors.contains(&c) {
                    colors.push(c);
                }
            }
            let items = colors.iter().map(|_| Value::Str(Arc::from(""))).collect();
            return Ok(Value::Array(Arc::new(Array { elem: ElemType::Str, items, cols: None })));
        }
        Func::Groups => {
            return Ok(Value::Array(Arc::new(Array { elem: ElemType::Str, items: Vec::new(), cols: None })))
        }
        Func::HasUvs => {
            if !args.is_empty() {
                number(0, rng)?;
            }
            // No texture coordinates are kept.
            return Ok(Value::Bool(false));
        }
        Func::IsPlanar => {
            let tol = if args.is_empty() { 0.0 } else { number(0, rng)? };
            return Ok(Value::Bool(ops::is_planar(&env.shape.geom.world(env.shape.scope), tol)));
        }
        Func::IsInstanced => return Ok(Value::Bool(env.shape.instanced)),
        Func::IsClosed => return Ok(Value::Bool(ops::is_closed_surface(&env.shape.geom.world(env.shape.scope)))),
        Func::BoundaryLength => return Ok(Value::Num(ops::boundary_length(&env.shape.geom.world(env.shape.scope)))),
        Func::AreaOf => return Ok(Value::Num(area(env.shape, word(0)))),
        Func::Volume => return Ok(Value::Num(volume(env.shape))),
        Func::TreeKey => return Ok(Value::Str(Arc::from(env.shape.tree_key.text()))),
        Func::Angle => {
            return match word(0) {
                Some("maxSlope") => Ok(Value::Num(max_slope(env.shape))),
                Some("zenith") => Ok(Value::Num(90.0 - max_slope(env.shape))),
                Some("azimuth") => Ok(Value::Num(azimuth(env.shape))),
                _ => Err(Diag::new("bad `geometry.angle` selector", e.span.clone())
                    .expected("`maxSlope`, `azimuth` or `zenith`")),
            }
        }
        Func::ImageInfo => {
            let rel = text(0, rng)?;
            let axis = word(1);
            let dims =
                env.files.workspace.resolve(env.files.dir, &rel).ok().and_then(|p| image::image_dimensions(p).ok());
            let (w, h) = dims.unwrap_or((0, 0));
            return match axis {
                Some("sx") => Ok(Value::Num(f64::from(w))),
                Some("sy") => Ok(Value::Num(f64::from(h))),
                _ => Err(Diag::new("bad `imageInfo` attribute", args[1].span.clone()).expected("`sx` or `sy`")),
            };
        }
        Func::AssetInfo => {
            let rel = text(0, rng)?;
            let [lo, hi] = env.files.workspace.asset_bounds(env.files.dir, &rel).unwrap_or([glam::DVec3::ZERO; 2]);
            let (size, at) = (hi - lo, lo);
            return Ok(Value::Num(match word(1) {
                Some("sx") => size.x,
                Some("sy") => size.y,
                Some("sz") => size.z,
                Some("tx") => at.x,
                Some("ty") => at.y,
                Some("tz") => at.z,
                _ => {
                    return Err(Diag::new("bad `assetInfo` attribute", args[1].span.clone())
                        .expected("`sx`, `sy`, `sz`, `tx`, `ty` or `tz`"))
                }
            }));
        }
        Func::AssetNamingInfo(as_array) => {
            let rel = text(0, rng)?;
            let materials = match word(1) {
                Some("m") => true,
                Some("g") => false,
                _ => return Err(Diag::new("bad naming attribute", args[1].span.clone()).expected("`g` or `m`")),
            };
            let names = env.files.workspace.asset_names(env.files.dir, &rel, materials);
            if as_array {
                let items = names.into_iter().map(|n| Value::Str(Arc::from(n))).collect();
                return Ok(Value::Array(Arc::new(super::Array { elem: ElemType::Str, items, cols: None })));
            }
            return str_value(names.iter().map(|n| format!("{n};")).collect());
        }
        Func::Sel => return Ok(Value::Str(text(0, rng)?)),
        Func::GeoCoord => {
            // The scene's own coordinates are the world's here (x east, z south); it has no
            // geographic reference, so longitude and latitude are NaN, as an unreferenced scene's.
            let o = env.shape.scope.origin;
            return match word(0) {
                Some("X") => Ok(Value::Num(o.x)),
                Some("Y") => Ok(Value::Num(-o.z)),
                Some("lon" | "lat") => {
                    (env.files.warn)(
                        Some(&e.span),
                        "the scene has no geographic reference: `getGeoCoord` of lon or lat is NaN".into(),
                    );
                    Ok(Value::Num(f64::NAN))
                }
                _ => Err(Diag::new("bad coordinate for `getGeoCoord`", args[0].span.clone())
                    .expected("`X`, `Y`, `lon` or `lat`")),
            };
        }
        Func::AssetMetadata => {
            let rel = text(0, rng)?;
            let key = text(1, rng)?;
            let default = eval(&args[2], env, rng)?;
            let found = env.files.workspace.asset_metadata(env.files.dir, &rel, &key);
            return Ok(found.and_then(|v| metadata_value(&v, &default)).unwrap_or(default));
        }
        Func::AssetChoice { .. } | Func::ImageChoice { .. } | Func::SortFiles { .. } => {
            let sorting = matches!(func, Func::SortFiles { .. });
            // The candidates: a search's files, or (sorting) the list or array given.
            let (files, as_array): (Vec<String>, bool) = if sorting {
                match eval(&args[0], env, rng)? {
                    Value::Str(list) => (list_items(&list).into_iter().map(str::to_owned).collect(), false),
                    Value::Array(a) => (a.items.iter().map(Value::to_string).collect(), true),
                    other => return Err(type_error(&args[0], "string list or string array", &other)),
                }
            } else {
                (env.files.workspace.search(&text(0, rng)?), false)
            };
            let axes = match word(1) {
                Some(w) if sorting => w.to_owned(),
                _ => text(1, rng)?.to_string(),
            };
            let approx = matches!(func, Func::AssetChoice { approx: true, .. } | Func::ImageChoice { approx: true });
            let n = if approx { number(2, rng)?.max(1.0) as usize } else { 1 };
            let max_error = match func {
                Func::SortFiles { ratio: false, .. } if args.len() == 3 => number(2, rng)?,
                _ => 0.0,
            };
            let axes: Vec<usize> = axes.chars().filter_map(|c| "xyz".find(c)).collect();
            let images = matches!(func, Func::ImageChoice { .. } | Func::SortFiles { images: true, .. });
            if axes.is_empty() || (images && axes.len() != 2) {
                let want = if images { "two of x, y and z (\"xy\", ...)" } else { "some of x, y and z" };
                return Err(Diag::new(format!("the axes of this choice are {want}"), args[1].span.clone())
                    .expected("\"x\", \"xz\", \"xyz\", ..."));
            }
            let (ws, dir, scope) = (env.files.workspace, env.files.dir, env.shape.scope.size);
            // An asset is measured by its bounding box, an image by its width and height along
            // the two axes named.
            let measure = |f: &str| -> Option<glam::DVec3> {
                if images {
                    let (w, h) = image::image_dimensions(ws.resolve(dir, f).ok()?).ok()?;
                    let mut size = glam::DVec3::ZERO;
                    size[axes[0]] = f64::from(w);
                    size[axes[1]] = f64::from(h);
                    Some(size)
                } else {
                    ws.asset_bounds(dir, f).map(|[lo, hi]| hi - lo)
                }
            };
            let (ratio, fit) = match func {
                Func::AssetChoice { ratio, fit, .. } => (ratio, fit),
                Func::SortFiles { ratio, .. } => (ratio, false),
                _ => (true, false),
            };
            let within = |size: glam::DVec3| {
                max_error <= 0.0 || axes.iter().all(|&k| (size[k] / scope[k].max(1e-9) - 1.0).abs() <= max_error)
            };
            let mut scored: Vec<(f64, String)> = files
                .into_iter()
                .filter_map(|f| {
                    let size = measure(&f)?;
                    let fits = !fit || axes.iter().all(|&k| size[k] <= scope[k] + 1e-9);
                    (fits && within(size)).then(|| (asset_misfit(size, scope, &axes, ratio), f))
                })
                .collect();
            if sorting {
                // A stable sort: equally good files keep their order.
                scored.sort_by(|a, b| a.0.total_cmp(&b.0));
                let names = scored.into_iter().map(|(_, f)| f);
                return if as_array {
                    make_array(names.map(|f| Value::Str(Arc::from(f))).collect(), None, e)
                } else {
                    str_value(names.map(|f| format!("{f};")).collect())
                };
            }
            scored.sort_by(|a, b| a.0.total_cmp(&b.0).then_with(|| a.1.cmp(&b.1)));
            if scored.is_empty() {
                return str_value(String::new());
            }
            let pick = if n > 1 { ((rng.next_f64() * n.min(scored.len()) as f64) as usize).min(n - 1) } else { 0 };
            return str_value(scored[pick.min(scored.len() - 1)].1.clone());
        }
        Func::IsRectangular => {
            let tol = if args.is_empty() { 15.0 } else { number(0, rng)? };
            let world = env.shape.geom.world(env.shape.scope);
            let rect = world.len() == 1 && {
                let p = &world[0];
                p.len() == 4
                    && (0..4).all(|i| {
                        let a = (p[(i + 1) % 4] - p[i]).normalize_or_zero();
                        let b = (p[(i + 2) % 4] - p[(i + 1) % 4]).normalize_or_zero();
                        a.dot(b).abs() <= tol.to_radians().sin()
                    })
            };
            return Ok(Value::Bool(rect));
        }
        Func::Occlusion => return Ok(Value::Bool(false)),
        Func::ContextCount => return Ok(Value::Num(0.0)),
        // The only shape ranks first: no other labelled shapes are seen.
        Func::ContextCompare => {
            text(1, rng)?;
            return Ok(Value::Num(0.0));
        }
        // Start shapes carry no edge attributes: CityEngine's defaults for a missing one.
        Func::EdgeAttr(kind) => {
            text(0, rng)?;
            return Ok(match kind {
                super::ast::ElemKind::Float => Value::Num(0.0),
                super::ast::ElemKind::String => Value::Str(Arc::from("")),
                super::ast::ElemKind::Bool => Value::Bool(false),
            });
        }
        // CGA answers infinity; values here stay finite, so the largest number stands for it.
        Func::MinimumDistance => return Ok(Value::Num(f64::MAX)),
        Func::PrintValue => return eval(&args[0], env, rng),
        Func::HsvToHex | Func::RgbToHex | Func::HsvoToHex => {
            let (a, b, c) = (number(0, rng)?, number(1, rng)?, number(2, rng)?);
            let rgb = if func == Func::RgbToHex {
                [a, b, c].map(|v| v.clamp(0.0, 1.0))
            } else {
                hsv_to_rgb(a.rem_euclid(360.0), b.clamp(0.0, 1.0), c.clamp(0.0, 1.0))
            };
            let byte = |v: f64| (v * 255.0).round() as u8;
            let hex = format!("#{:02x}{:02x}{:02x}", byte(rgb[0]), byte(rgb[1]), byte(rgb[2]));
            if func == Func::HsvoToHex {
                return str_value(format!("{hex}{:02x}", byte(number(3, rng)?.clamp(0.0, 1.0))));
            }
            return str_value(hex);
        }
        Func::HexToHsv(channel) => {
            let hex = text(0, rng)?;
            let rgb = parse_hex(&hex)
                .ok_or_else(|| Diag::new(format!("bad colour \"{hex}\", expected \"#rrggbb\""), e.span.clone()))?;
            return Ok(Value::Num(rgb_to_hsv(rgb.map(f64::from))[channel]));
        }
        Func::P => {
            let x = number(0, rng)?;
            return Ok(Value::Bool(rng.next_f64() < x));
        }
        Func::Str => {
            let v = eval(&args[0], env, rng)?;
            return str_value(v.to_string());
        }
        Func::Float | Func::Bool => {
            let convert = |v: &Value| -> Result<Value, Diag> {
                Ok(match (func, v) {
                    (Func::Float, Value::Num(n)) => Value::Num(*n),
                    (Func::Float, Value::Bool(b)) => Value::Num(*b as u8 as f64),
                    // As in CityEngine, a string that is no number gives NaN.
                    (Func::Float, Value::Str(s)) => {
                        Value::Num(s.trim().parse::<f64>().ok().filter(|x| x.is_finite()).unwrap_or(f64::NAN))
                    }
                    (_, Value::Num(n)) => Value::Bool(*n != 0.0),
                    (_, Value::Bool(b)) => Value::Bool(*b),
                    (_, Value::Str(s)) => Value::Bool(!s.is_empty() && &**s != "false"),
                    (_, Value::Array(_)) => return Err(Diag::new("an array inside an array", e.span.clone())),
                })
            };
            // On an array, CGA converts each element.
            return match eval(&args[0], env, rng)? {
                Value::Array(a) => {
                    let items = a.items.iter().map(convert).collect::<Result<Vec<_>, _>>()?;
                    make_array(items, a.cols, e)
                }
                v => convert(&v),
            };
        }
        Func::Size | Func::NRows | Func::NColumns => {
            let a = array_arg(&args[0], env, rng)?;
            return Ok(Value::Num(match func {
                Func::Size => a.items.len(),
                Func::NRows => a.rows(),
                _ => a.columns(),
            } as f64));
        }
        Func::IndexOf => {
            let a = array_arg(&args[0], env, rng)?;
            let v = eval(&args[1], env, rng)?;
            return Ok(Value::Num(a.items.iter().position(|x| *x == v).map_or(-1.0, |p| p as f64)));
        }
        Func::FindFirst => {
            return match eval(&args[0], env, rng)? {
                Value::Array(a) => {
                    let v = eval(&args[1], env, rng)?;
                    Ok(Value::Num(a.items.iter().position(|x| *x == v).map_or(-1.0, |p| p as f64)))
                }
                Value::Str(hay) => {
                    let needle = text(1, rng)?;
                    Ok(Value::Num(hay.find(&*needle).map_or(-1.0, |p| hay[..p].chars().count() as f64)))
                }
                other => Err(type_error(&args[0], "string or array", &other)),
            };
        }
        Func::Len => return Ok(Value::Num(text(0, rng)?.chars().count() as f64)),
        Func::Find => {
            // Positions count characters, as `len`, `substring` and `findFirst` do.
            let (hay, needle) = (text(0, rng)?, text(1, rng)?);
            let from = if args.len() == 3 { number(2, rng)?.max(0.0) as usize } else { 0 };
            let start = hay.char_indices().nth(from).map(|(b, _)| b);
            let pos = start.and_then(|b| hay[b..].find(&*needle).map(|p| hay[..b + p].chars().count()));
            return Ok(Value::Num(pos.map_or(-1.0, |p| p as f64)));
        }
        Func::Substring => {
            let s = text(0, rng)?;
            let (a, b) = (number(1, rng)?.max(0.0) as usize, number(2, rng)?.max(0.0) as usize);
            return str_value(s.chars().skip(a).take(b.saturating_sub(a)).collect());
        }
        Func::Count => {
            let (hay, needle) = (text(0, rng)?, text(1, rng)?);
            return Ok(Value::Num(if needle.is_empty() { 0.0 } else { hay.matches(&*needle).count() as f64 }));
        }
        Func::ListSize => return Ok(Value::Num(list_items(&text(0, rng)?).len() as f64)),
        Func::ListItem => {
            let list = text(0, rng)?;
            let i = number(1, rng)?;
            let items = list_items(&list);
            // Esri's utility library answers an index outside the list with an empty string.
            return str_value(items.get(i as usize).filter(|_| i >= 0.0).map_or("", |item| *item).to_owned());
        }
        Func::ListRange => {
            let list = text(0, rng)?;
            let items = list_items(&list);
            let clamp = |x: f64| x.clamp(0.0, items.len() as f64) as usize;
            let (from, to) = (clamp(number(1, rng)?), clamp(number(2, rng)?));
            let picked: String = items[from..to.max(from)].iter().map(|item| format!("{item};")).collect();
            return str_value(picked);
        }
        Func::ListRandom => {
            let list = text(0, rng)?;
            let items = list_items(&list);
            if items.is_empty() {
                return str_value(String::new());
            }
            let i = ((rng.next_f64() * items.len() as f64) as usize).min(items.len() - 1);
            return str_value(items[i].to_owned());
        }
        Func::ColorRamp => {
            let name = text(0, rng)?;
            let t = number(1, rng)?.clamp(0.0, 1.0);
            let (a, b): ([f64; 3], [f64; 3]) = match &*name {
                "whiteToBlack" => ([1.0; 3], [0.0; 3]),
                "blackToWhite" => ([0.0; 3], [1.0; 3]),
                "redToBlue" | "spectrum" | "rainbow" => ([1.0, 0.0, 0.0], [0.0, 0.0, 1.0]),
                "greenToRed" => ([0.0, 1.0, 0.0], [1.0, 0.0, 0.0]),
                "yellowToRed" => ([1.0, 1.0, 0.0], [1.0, 0.0, 0.0]),
                _ => ([0.0, 0.0, 1.0], [1.0, 0.0, 0.0]),
            };
            let c = |k: usize| ((a[k] + (b[k] - a[k]) * t) * 255.0).round() as u8;
            return str_value(format!("#{:02x}{:02x}{:02x}", c(0), c(1), c(2)));
        }
        Func::FileRandom | Func::FileSearch => {
            let found = env.files.workspace.search(&text(0, rng)?);
            if func == Func::FileSearch {
                return str_value(found.iter().map(|f| format!("{f};")).collect());
            }
            if found.is_empty() {
                return str_value(String::new());
            }
            let i = ((rng.next_f64() * found.len() as f64) as usize).min(found.len() - 1);
            return str_value(found[i].clone());
        }
        Func::FileExists => {
            let rel = text(0, rng)?;
            return Ok(Value::Bool(env.files.workspace.resolve(env.files.dir, &rel).is_ok()));
        }
        Func::ReadTable(floats) => {
            let rel = text(0, rng)?;
            let content = env.files.workspace.read_text(env.files.dir, &rel).unwrap_or_else(|m| {
                (env.files.warn)(None, format!("{m}; the table reads as empty"));
                String::new()
            });
            return super::library::table(&content, floats)
                .map_err(|m| Diag::new(format!("\"{rel}\": {m}"), e.span.clone()));
        }
        Func::ReadTextFile => {
            let rel = text(0, rng)?;
            let content =
                env.files.workspace.read_text(env.files.dir, &rel).map_err(|m| Diag::new(m, e.span.clone()))?;
            return str_value(content.replace("\r\n", "\n"));
        }
        // Only a table read with `readFloatTable` holds NaN (its cells that are no number);
        // every computed value is finite.
        Func::IsNan | Func::IsInf => {
            return match eval(&args[0], env, rng)? {
                Value::Num(x) => Ok(Value::Bool(if func == Func::IsNan { x.is_nan() } else { x.is_infinite() })),
                other => Err(type_error(&args[0], "number", &other)),
            };
        }
        _ => {}
    }
    let mut v = [0.0f64; 2];
    for (slot, a) in v.iter_mut().zip(args) {
        *slot = num(a, env, rng)?;
    }
    let x = v[0];
    let r = match func {
        Func::Rand => match args.len() {
            0 => rng.next_f64(),
            1 => rng.next_f64() * x,
            _ => x + rng.next_f64() * (v[1] - x),
        },
        Func::Floor => x.floor(),
        Func::Ceil => x.ceil(),
        Func::Round => x.round(),
        Func::Rint => x.round_ties_even(),
        Func::Min => x.min(v[1]),
        Func::Max => x.max(v[1]),
        Func::Abs => x.abs(),
        Func::Sqrt => x.sqrt(),
        Func::Pow => x.powf(v[1]),
        Func::Exp => x.exp(),
        Func::Ln => x.ln(),
        Func::Log10 => x.log10(),
        Func::Sin => x.to_radians().sin(),
        Func::Cos => x.to_radians().cos(),
        Func::Tan => x.to_radians().tan(),
        Func::Asin => x.asin().to_degrees(),
        Func::Acos => x.acos().to_degrees(),
        Func::Atan => x.atan().to_degrees(),
        Func::Atan2 => x.atan2(v[1]).to_degrees(),
        Func::Fract => x.fract(),
        Func::Sign => {
            if x > 0.0 {
                1.0
            } else if x < 0.0 {
                -1.0
            } else {
                0.0
            }
        }
        _ => unreachable!("handled above"),
    };
    // A function's NaN (`ln(-1)`, which CGA code uses for "no value") is a value, and so is an
    // overflow's, as NaN.
    Ok(Value::Num(finite(r)))
}

fn array_arg(x: &Expr, env: &Env, rng: &mut Rng) -> Result<Arc<Array>, Diag> {
    match eval(x, env, rng)? {
        Value::Array(a) => Ok(a),
        other => Err(type_error(x, "array", &other)),
    }
}

/// An arithmetic operator on arrays, or an element-wise comparison, works element by element: on
/// two arrays of one shape, or an array and a scalar (`a * 2`, `a .< 3`).
fn binary_arrays(op: BinOp, x: Value, y: Value, e: &Expr) -> Result<Value, Diag> {
    let (cols, items) = match (&x, &y) {
        (Value::Array(a), Value::Array(b)) => {
            if a.items.len() != b.items.len() || a.columns() != b.columns() {
                return Err(Diag::new(
                    format!(
                        "`{}` on arrays of different shapes ({}x{} and {}x{})",
                        op.symbol(),
                        a.rows(),
                        a.columns(),
                        b.rows(),
                        b.columns()
                    ),
                    e.span.clone(),
                )
                .expected("arrays of one shape"));
            }
            let items = a.items.iter().zip(&b.items).map(|(p, q)| binary(op, p.clone(), q.clone(), e));
            (a.cols, items.collect::<Result<Vec<_>, _>>()?)
        }
        (Value::Array(a), s) => {
            (a.cols, a.items.iter().map(|p| binary(op, p.clone(), s.clone(), e)).collect::<Result<Vec<_>, _>>()?)
        }
        (s, Value::Array(b)) => {
            (b.cols, b.items.iter().map(|q| binary(op, s.clone(), q.clone(), e)).collect::<Result<Vec<_>, _>>()?)
        }
        _ => unreachable!("called with an array"),
    };
    make_array(items, cols, e)
}

/// `==` and `!=` compare whole arrays (equal when of one shape with equal elements); `<`, `<=`,
/// `>`, `>=` compare them element by element, row by row, the first unequal pair deciding (a
/// shorter array that matches the start of a longer one is less).
fn compare_arrays(op: BinOp, a: &Array, b: &Array, e: &Expr) -> Result<Value, Diag> {
    if a.elem != b.elem {
        return Err(Diag::new(
            format!("`{}` cannot compare arrays of different element types", op.symbol()),
            e.span.clone(),
        )
        .expected("arrays of one element type"));
    }
    if matches!(op, BinOp::Eq | BinOp::Ne) {
        return Ok(Value::Bool((a == b) == (op == BinOp::Eq)));
    }
    let mut order = a.items.len().cmp(&b.items.len());
    for (p, q) in a.items.iter().zip(&b.items) {
        let o = match (p, q) {
            (Value::Num(x), Value::Num(y)) => x.partial_cmp(y).unwrap_or(std::cmp::Ordering::Equal),
            (Value::Str(x), Value::Str(y)) => x.cmp(y),
            _ => {
                return Err(Diag::new(format!("`{}` cannot order boolean arrays", op.symbol()), e.span.clone())
                    .expected("float[] or string[]"))
            }
        };
        if o.is_ne() {
            order = o;
            break;
        }
    }
    Ok(Value::Bool(match op {
        BinOp::Lt => order.is_lt(),
        BinOp::Le => order.is_le(),
        BinOp::Gt => order.is_gt(),
        _ => order.is_ge(),
    }))
}

/// `a + b` with a string side, checked for length before the text is built.
fn concatenate(a: &str, b: &str, e: &Expr) -> Result<Value, Diag> {
    string_limit(a.len() + b.len(), e)?;
    Ok(Value::Str(Arc::from(format!("{a}{b}"))))
}

fn binary(op: BinOp, x: Value, y: Value, e: &Expr) -> Result<Value, Diag> {
    use Value::*;
    if let BinOp::Each(cmp) = op {
        return match (&x, &y) {
            (Array(_), _) | (_, Array(_)) => binary_arrays(cmp.op(), x, y, e),
            _ => binary(cmp.op(), x, y, e),
        };
    }
    if let (Array(a), Array(b)) = (&x, &y) {
        if matches!(op, BinOp::Eq | BinOp::Ne | BinOp::Lt | BinOp::Le | BinOp::Gt | BinOp::Ge) {
            return compare_arrays(op, a, b, e);
        }
    }
    if matches!(x, Array(_)) || matches!(y, Array(_)) {
        return binary_arrays(op, x, y, e);
    }
    Ok(match (op, x, y) {
        (BinOp::Add, Str(a), b) => return concatenate(&a, &b.to_string(), e),
        (BinOp::Add, a, Str(b)) => return concatenate(&a.to_string(), &b, e),
        // NaN in, NaN out, and a division by zero or an overflow gives NaN: CGA's not-a-number
        // passes through arithmetic to where `isnan` tests it or a number is needed (`num`).
        (BinOp::Add, Num(a), Num(b)) => Num(finite(a + b)),
        (BinOp::Sub, Num(a), Num(b)) => Num(finite(a - b)),
        (BinOp::Mul, Num(a), Num(b)) => Num(finite(a * b)),
        (BinOp::Div, Num(a), Num(b)) => Num(finite(a / b)),
        (BinOp::Rem, Num(a), Num(b)) => Num(finite(a % b)),
        (BinOp::Eq, a, b) if a.same_type(&b) => Bool(a == b),
        (BinOp::Ne, a, b) if a.same_type(&b) => Bool(a != b),
        (BinOp::Lt, Num(a), Num(b)) => Bool(a < b),
        (BinOp::Le, Num(a), Num(b)) => Bool(a <= b),
        (BinOp::Gt, Num(a), Num(b)) => Bool(a > b),
        (BinOp::Ge, Num(a), Num(b)) => Bool(a >= b),
        (BinOp::Lt, Str(a), Str(b)) => Bool(a < b),
        (BinOp::Le, Str(a), Str(b)) => Bool(a <= b),
        (BinOp::Gt, Str(a), Str(b)) => Bool(a > b),
        (BinOp::Ge, Str(a), Str(b)) => Bool(a >= b),
        (op, a, b) => {
            return Err(Diag::new(
                format!("`{}` cannot combine a {} and a {}", op.symbol(), a.type_name(), b.type_name()),
                e.span.clone(),
            )
            .expected("operands of matching types"))
        }
    })
}

#[cfg(test)]
mod tests {
    use crate::grammar::{GrammarError, RuleSet, StartShape, Value};
    use std::path::Path;

    fn load(src: &str) -> Result<RuleSet, GrammarError> {
        RuleSet::parse(src, "t.cga", Path::new("."))
    }

    /// The default of attribute `a` in a file that declares it as `expr`.
    fn value(expr: &str) -> Value {
        let rules = load(&format!("attr a = {expr}\nLot --> X")).unwrap_or_else(|e| panic!("{expr}: {e}"));
        rules.default_values()["a"].clone()
    }

    fn shown(expr: &str) -> String {
        value(expr).to_string()
    }

    /// The error a file with attribute `a = expr` stops with, and its line and column.
    fn error(expr: &str) -> (String, usize, usize) {
        match load(&format!("attr a = {expr}\nLot --> X")) {
            Err(e) => {
                let loc = e.locations().into_iter().next().expect("a located error");
                (e.to_string(), loc.line, loc.column)
            }
            Ok(_) => panic!("{expr} loads"),
        }
    }

    #[test]
    fn array_literals_print_as_cga() {
        assert_eq!(shown("[1, 2, 3]"), "(3)[1,2,3]");
        assert_eq!(shown("[false]"), "(1)[false]");
        assert_eq!(shown(r#"["B", "C"]"#), "(2)[B,C]");
        assert_eq!(shown("[1, 2; 3, 4]"), "(2x2)\n1  2\n3  4");
        assert_eq!(shown("[-1 ; -20]"), "(2x1)\n -1\n-20");
        // Arrays splice into arrays; ranges are inclusive.
        assert_eq!(shown(r#"["A", ["B", "C"], "D"]"#), "(4)[A,B,C,D]");
        assert_eq!(shown("[0:2 ; 3, 3, 3]"), "(2x3)\n0  1  2\n3  3  3");
        assert_eq!(shown("[5:-2:1]"), "(3)[5,3,1]");
        assert_eq!(shown("[[-1;-2], [0:2;3,3,3]]"), "(2x4)\n-1  0  1  2\n-2  3  3  3");
        assert_eq!(shown(r#"str([1, 2]) + "!""#), "(2)[1,2]!");
    }

    #[test]
    fn indexing_size_and_functions() {
        assert_eq!(value("[10, 20, 30][1]"), Value::Num(20.0));
        assert_eq!(value("[1, 2, 3; 4, 5, 6][1, 2]"), Value::Num(6.0));
        assert_eq!(value("[1, 2, 3; 4, 5, 6][4]"), Value::Num(5.0));
        assert_eq!(value("[1, 2, 3][1.7]"), Value::Num(2.0));
        assert_eq!(shown("[1, 2, 3; 4, 5, 6][0:1, 1]"), "(2)[2,5]");
        assert_eq!(shown("[1, 2, 3; 4, 5, 6][0:1, 1:2]"), "(2x2)\n2  3\n5  6");
        assert_eq!(value("size([1, 2; 3, 4; 5, 6])"), Value::Num(6.0));
        assert_eq!(value("nRows([1, 2; 3, 4; 5, 6])"), Value::Num(3.0));
        assert_eq!(value("nColumns([1, 2; 3, 4; 5, 6])"), Value::Num(2.0));
        assert_eq!(value("nRows([1, 2, 3]) + 10 * nColumns([1, 2, 3])"), Value::Num(13.0));
        assert_eq!(value(r#"index(["a", "b"], "b")"#), Value::Num(1.0));
        assert_eq!(value(r#"findFirst(["a", "b"], "c")"#), Value::Num(-1.0));
        assert_eq!(value(r#"findFirst("abcb", "cb")"#), Value::Num(2.0));
        assert_eq!(shown("[1, 2] * 2 + [10, 20]"), "(2)[12,24]");
        assert_eq!(shown("-[1, 2]"), "(2)[-1,-2]");
        assert_eq!(shown("[1, 5] > 2"), "(2)[false,true]");
        assert_eq!(shown(r#"float(["1.5", "2"])"#), "(2)[1.5,2]");
    }

    #[test]
    fn array_errors_are_located() {
        // An index outside the array is CityEngine's default of the element type, not an error.
        assert_eq!(value("[1, 2, 3][3] + [1, 2, 3][-1]"), Value::Num(0.0));
        assert_eq!(shown(r#"["a", "b"][[0, 5]]"#), "(2)[a,]");
        assert_eq!(shown("[true; false][1:2, 0]"), "(2)[false,false]");
        let (m, _, col) = error(r#"[1, "a"]"#);
        assert!(m.contains("an array holds values of one type: found a string among numbers"), "{m}");
        assert_eq!(col, 10);
        let (m, ..) = error("[1, 2; 3]");
        assert!(m.contains("the rows of an array need the same length: 2 and 1"), "{m}");
        let (m, ..) = error("[1, 2] + [1, 2, 3]");
        assert!(m.contains("on arrays of different shapes (2x1 and 3x1)"), "{m}");
        let (m, _, col) = error("3[0]");
        assert!(m.contains("expected an array, found a number"), "{m}");
        assert_eq!(col, 10);
        let (m, ..) = error("[1, 2] && true");
        assert!(m.contains("expected a boolean, found a float array"), "{m}");
        let (m, ..) = error("[0:600000, 0:600000]");
        assert!(m.contains("the array has more than 1048576 values"), "{m}");
        let (m, ..) = error("[0:1e12]");
        assert!(m.contains("the range has more than 1048576 values"), "{m}");
        let (m, ..) = error("[1, 2][0, 0, 0]");
        assert!(m.contains("one or two positions"), "{m}");
    }

    #[test]
    fn array_attributes_are_constants_not_parameters() {
        let rules = load("@Range(0, 1)\nattr a = [0.5]\nLot --> X").expect("a note, not an error");
        assert!(rules.params().is_empty());
        assert!(rules.notes().iter().any(|n| n.contains("`@Range` on array attribute `a`")), "{:?}", rules.notes());
        let mut values = rules.default_values();
        let e = rules.set_param(&mut values, "a", "1").expect_err("arrays are not set");
        assert!(e.to_string().contains("is an array"), "{e}");
        let model = rules.derive(&values, StartShape::RectM, 1, &Default::default());
        assert!(model.is_ok());
    }

    #[test]
    fn comp_function_gives_one_value_per_component() {
        // RectM's first edge is the street side.
        assert_eq!(shown("comp(fe) { street.front : 3 | all : 1 }"), "(4)[3,1,1,1]");
        assert_eq!(shown("comp(fe) { 2 : 5 }"), "(4)[0,0,5,0]");
        assert_eq!(shown(r#"comp(f) { top : "up" }"#), "(1)[up]");
        let (m, ..) = error(r#"comp(fe) { 0 : 1 | all : "x" }"#);
        assert!(m.contains("expected a number, found a string"), "{m}");
    }

    #[test]
    fn setback_takes_per_edge_distances() {
        let area = |src: &str| {
            let rules = load(src).unwrap_or_else(|e| panic!("{e}"));
            let m = rules.derive(&rules.default_values(), StartShape::RectM, 1, &Default::default()).expect("derives");
            let t = m.terminals.iter().position(|n| n == "Rest").expect("a Rest terminal");
            m.faces.iter().filter(|f| f.terminal as usize == t).map(|f| f64::from(f.area)).sum::<f64>()
        };
        // RectM is 30 × 30: 3 m off the street side only leaves 27 × 30.
        let a = area(
            "const d = comp(fe) { street.front : 3 | all : 0 }\nLot --> setback(d) { all : Strip | remainder : Rest }",
        );
        assert!((a - 810.0).abs() < 1e-3, "{a}");
        let a = area("Lot --> setback([1, 2, 0, 0]) { all : Strip | remainder : Rest }");
        assert!((a - 29.0 * 28.0).abs() < 1e-3, "{a}");
    }
}
