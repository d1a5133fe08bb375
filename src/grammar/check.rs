//! Static checks after parsing: names resolve (attributes, constants, functions, rule parameters,
//! built-ins), successors find their rules with the right argument count, declarations are put in
//! dependency order, attribute defaults evaluate (on the default start shape) and fit their
//! `@Range`, start shapes and the start rule exist.

use super::ast::*;
use super::diag::Diag;
use super::eval;
use super::rng::Rng;
use super::{ParamKind, ParamSpec, StartShape, Value};
use std::collections::HashMap;

pub struct Checked {
    pub params: Vec<ParamSpec>,
    pub start_shapes: Vec<StartShape>,
    pub defaults: Vec<Value>,
    /// Declarations in an order where each comes after everything it reads.
    pub order: Vec<usize>,
    pub start_rule: usize,
    /// What CityEngine accepts with a warning (a default outside its `@Range`).
    pub warnings: Vec<Diag>,
    /// Warnings of the file functions while the defaults were evaluated (a missing table).
    pub file_warnings: Vec<String>,
}

/// The caller's choice of start shape and start rule, over the file's own, and the workspace.
#[derive(Clone, Copy)]
pub struct StartChoice<'a> {
    /// Where the file functions of attribute defaults look.
    pub workspace: &'a super::Workspace,
    pub footprint: Option<&'a super::Footprint>,
    pub shape: Option<StartShape>,
    pub rule: Option<&'a str>,
}

pub fn check(file: &mut File, diags: &mut Vec<Diag>, start: StartChoice) -> Option<Checked> {
    // The names each rule file sees (built by `imports::resolve`, duplicates reported there).
    let units = std::mem::take(&mut file.units);
    let mut decls_ok = vec![true; file.decls.len()];
    for (i, d) in file.decls.iter_mut().enumerate() {
        decls_ok[i] = resolve_expr(&mut d.value, &Scope { params: &[], names: &units[d.unit], selector: false }, diags);
    }
    for f in file.funcs.iter_mut() {
        let params = f.params.clone();
        resolve_expr(&mut f.body, &Scope { params: &params, names: &units[f.unit], selector: false }, diags);
    }

    let (order, reads_attrs) = dependency_order(file);

    let mut start_shapes = Vec::new();
    for (name, span) in &file.start_shapes {
        match name.parse::<StartShape>() {
            Ok(s) => start_shapes.push(s),
            Err(e) => diags.push(Diag::new(e.to_string(), span.clone()).expected("a start shape name")),
        }
    }
    if start.footprint.is_some() {
        start_shapes = vec![StartShape::Footprint];
    } else if let Some(shape) = start.shape {
        start_shapes = vec![shape];
    } else if start_shapes.is_empty() {
        start_shapes.push(StartShape::RectM);
    }

    // Defaults are evaluated once, on the default start shape, with a fixed stream so `rand` in a
    // default is reproducible.
    let mut rng = Rng::new(0);
    let choice = start;
    let start = super::start::start_geometry(start_shapes[0], choice.footprint);
    let mut params = Vec::new();
    let mut warnings = Vec::new();
    let vars = super::start::start_vars(&start, start_shapes[0]);
    let values = vec![Value::Num(0.0); file.decls.len()];
    let file_warnings = std::cell::RefCell::new(Vec::new());
    let located_warnings = std::cell::RefCell::new(Vec::new());
    let warn = |span: Option<&Span>, m: String| match span {
        Some(s) => located_warnings.borrow_mut().push(Diag::new(m, s.clone())),
        None => file_warnings.borrow_mut().push(m),
    };
    let files = eval::Files { workspace: choice.workspace, dir: &units[0].dir, warn: &warn };
    let budget = super::budget::Budget::new(&super::Limits::default());
    let lazy = eval::LazyDecls::new(&file.decls, &file.funcs, &vars, &budget, files, values, |_| false);
    for &i in &order {
        if decls_ok[i] {
            // A constant that reads attributes is evaluated again for every derivation, with the
            // values it is given (`const c = 10 / a` with `a = 0` by default but set to 2): its
            // error counts there. Any other declaration fails the same way every time: here.
            if let Err(e) = lazy.force(i, &mut rng) {
                if !(file.decls[i].is_const && reads_attrs[i]) {
                    diags.push(e);
                }
            }
        }
    }
    let defaults = lazy.into_values();
    let file_warnings = file_warnings.into_inner();
    warnings.extend(located_warnings.into_inner());
    for (i, d) in file.decls.iter().enumerate() {
        if let Some((range, span)) = &d.range {
            if let Value::Array(_) = defaults[i] {
                // As in CityEngine's inspector, an array attribute keeps its value; it is not sampled.
                let message =
                    format!("`@Range` on array attribute `{}`: arrays keep their default, not sampled", d.name);
                file.notes.push(Diag::new(message, span.clone()));
                continue;
            }
            let (kind, warning) = range_spec(&d.name, range, &defaults[i], span);
            warnings.extend(warning);
            if let Some(kind) = kind {
                params.push(ParamSpec { name: d.name.clone(), kind, default: defaults[i].clone() });
            }
        }
    }

    let mut notes = std::mem::take(&mut file.notes);
    for r in file.rules.iter_mut() {
        let names = &units[r.unit];
        let (params, _) = resolve_locals(&mut r.locals, &r.params, names, diags);
        let scope = Scope { params: &params, names, selector: false };
        let mut ctx = RuleCtx { scope, rules: &names.rules, diags: &mut *diags, notes: &mut notes };
        ctx.body(&mut r.body);
    }
    file.notes = notes;
    file.units = units;

    let chosen = match choice.rule {
        None => file.start_rule,
        Some(name) => {
            // PRT names a start rule `STYLE$Rule`; the style was applied when the file was parsed.
            let name = name.rsplit('$').next().unwrap_or(name);
            let found = file.rules.iter().position(|r| r.unit == 0 && r.name == name);
            if found.is_none() {
                let mut known: Vec<&str> = file.rules.iter().filter(|r| r.unit == 0).map(|r| r.name.as_str()).collect();
                known.dedup();
                diags.push(
                    Diag::new(format!("no rule `{name}` to start from (--start-rule)"), 0..0)
                        .expected(format!("one of the file's rules: {}", known.join(", "))),
                );
                return None;
            }
            found
        }
    };
    let start_rule = match chosen.or(if file.rules.is_empty() { None } else { Some(0) }) {
        None => {
            diags.push(Diag::new("the file defines no rule", 0..0).expected("at least one rule `Name --> ...`"));
            return None;
        }
        Some(i) => i,
    };
    let rule = &file.rules[start_rule];
    if !rule.params.is_empty() {
        diags.push(
            Diag::new(format!("start rule `{}` takes parameters", rule.name), rule.span.clone())
                .expected("a start rule without parameters"),
        );
    }
    if diags.is_empty() {
        Some(Checked { params, start_shapes, defaults, order, start_rule, warnings, file_warnings })
    } else {
        None
    }
}

/// Declarations ordered so that each follows the declarations it reads (directly or through
/// functions), except where they read each other in a cycle; and for each, whether it reads an
/// attribute (directly, through functions or through other constants).
fn dependency_order(file: &File) -> (Vec<usize>, Vec<bool>) {
    fn collect(e: &Expr, file: &File, out: &mut Vec<usize>, seen_funcs: &mut Vec<bool>) {
        match &e.kind {
            ExprKind::Lit(_) | ExprKind::Unsupported(_) => {}
            ExprKind::Name(_, Var::Attr(i) | Var::Const(i)) => out.push(*i),
            ExprKind::Name(_, Var::Func(f)) | ExprKind::Call(_, Callee::User(f), _) if !seen_funcs[*f] => {
                seen_funcs[*f] = true;
                collect(&file.funcs[*f].body, file, out, seen_funcs);
                if let ExprKind::Call(_, _, args) = &e.kind {
                    args.iter().for_each(|a| collect(a, file, out, seen_funcs));
                }
            }
            ExprKind::Name(..) => {}
            ExprKind::With(locals, body) => {
                locals.iter().for_each(|(_, x)| collect(x, file, out, seen_funcs));
                collect(body, file, out, seen_funcs);
            }
            ExprKind::Unary(_, a) => collect(a, file, out, seen_funcs),
            ExprKind::Binary(_, a, b) => {
                collect(a, file, out, seen_funcs);
                collect(b, file, out, seen_funcs);
            }
            ExprKind::Call(_, _, args) => args.iter().for_each(|a| collect(a, file, out, seen_funcs)),
            ExprKind::Cases(branches, otherwise) | ExprKind::Stochastic(branches, otherwise) => {
                for (c, v) in branches {
                    collect(c, file, out, seen_funcs);
                    collect(v, file, out, seen_funcs);
                }
                collect(otherwise, file, out, seen_funcs);
            }
            ExprKind::Array(rows) => {
                rows.iter().flatten().flat_map(item_exprs).for_each(|x| collect(x, file, out, seen_funcs))
            }
            ExprKind::Index(array, index) => {
                collect(array, file, out, seen_funcs);
                index.iter().flat_map(item_exprs).for_each(|x| collect(x, file, out, seen_funcs));
            }
            ExprKind::CompFn(_, parts) => {
                for p in parts {
                    if let CompSel::Expr(x) = &p.sel {
                        collect(x, file, out, seen_funcs);
                    }
                    collect(&p.value, file, out, seen_funcs);
                }
            }
        }
    }
    let deps: Vec<Vec<usize>> = file
        .decls
        .iter()
        .map(|d| {
            let mut out = Vec::new();
            collect(&d.value, file, &mut out, &mut vec![false; file.funcs.len()]);
            out
        })
        .collect();
    // Depth-first topological sort; state 1 = on the stack, 2 = done.
    let mut state = vec![0u8; file.decls.len()];
    let mut order = Vec::with_capacity(file.decls.len());
    for root in 0..file.decls.len() {
        if state[root] != 0 {
            continue;
        }
        let mut stack = vec![(root, 0usize)];
        state[root] = 1;
        while let Some(&mut (node, ref mut next)) = stack.last_mut() {
            if let Some(&dep) = deps[node].get(*next) {
                *next += 1;
                // State 1 is a cycle: CityEngine evaluates declarations when they are read, so
                // it is an error only if an evaluation follows it round (`eval::LazyDecls`).
                if state[dep] == 0 {
                    state[dep] = 1;
                    stack.push((dep, 0));
                }
            } else {
                state[node] = 2;
                order.push(node);
                stack.pop();
            }
        }
    }
    // Dependencies come first in `order`, so one pass settles every declaration outside a cycle;
    // a second settles short cycles. A constant of a longer cycle may stay unmarked: its error
    // is then reported when the file loads, which is still a located error.
    let mut reads_attrs = vec![false; file.decls.len()];
    for _ in 0..2 {
        for &i in &order {
            reads_attrs[i] = deps[i].iter().any(|&d| !file.decls[d].is_const || reads_attrs[d]);
        }
    }
    (order, reads_attrs)
}

fn is_int(x: f64) -> bool {
    x.fract() == 0.0 && x.abs() < 1e15
}

/// The sampled kind of an attribute's `@Range`, and a warning when its default lies outside.
/// A numeric range on an attribute that is no number is CityEngine's inspector hint only (its
/// compiler accepts it): the attribute keeps its default and is not sampled, with a warning.
fn range_spec(name: &str, range: &RangeSpec, default: &Value, span: &Span) -> (Option<ParamKind>, Option<Diag>) {
    match range {
        RangeSpec::Numeric(min, max) => {
            let Value::Num(d) = default else {
                let message = format!(
                    "numeric `@Range` on `{name}`, whose default is a {}: it keeps its default and is not sampled",
                    default.type_name()
                );
                return (None, Some(Diag::new(message, span.clone())));
            };
            // As in CityEngine, the range is the inspector's hint: a default outside it stays the
            // default model's value (with a warning), and samples are drawn from the range.
            let warning = (d < min || d > max).then(|| {
                Diag::new(
                    format!("default {d} of `{name}` lies outside @Range({min}, {max}): the default model keeps it, samples come from the range"),
                    span.clone(),
                )
            });
            let kind = ParamKind::Numeric { min: *min, max: *max, integer: is_int(*min) && is_int(*max) && is_int(*d) };
            (Some(kind), warning)
        }
        RangeSpec::Values(lits) => {
            let mut values: Vec<Value> = lits.iter().map(eval::lit_value).collect();
            let warning = (!values.contains(default)).then(|| {
                values.push(default.clone());
                Diag::new(
                    format!("default `{default}` of `{name}` is not one of the @Range values: it is sampled as one more value"),
                    span.clone(),
                )
            });
            (Some(ParamKind::Enum { values }), warning)
        }
    }
}

/// Resolves `with` locals, each seeing `params` and the locals before it; returns the names the
/// body sees (the parameters, then the locals, which are read as further parameters) and
/// whether every local resolved.
fn resolve_locals(
    locals: &mut [(String, Expr)],
    params: &[String],
    names: &Unit,
    diags: &mut Vec<Diag>,
) -> (Vec<String>, bool) {
    let mut seen = params.to_vec();
    let mut ok = true;
    for (name, value) in locals.iter_mut() {
        ok &= resolve_expr(value, &Scope { params: &seen, names, selector: false }, diags);
        seen.push(name.clone());
    }
    (seen, ok)
}

#[derive(Clone, Copy)]
struct Scope<'a> {
    params: &'a [String],
    names: &'a Unit,
    /// In a component selector: the selector words (`top`, `inside`, ...) are names too.
    selector: bool,
}

/// The expressions of an array literal's or index's item.
fn item_exprs(item: &ArrayItem) -> Vec<&Expr> {
    match item {
        ArrayItem::Value(x) => vec![x],
        ArrayItem::Range(a, s, b) => [Some(a), s.as_ref(), Some(b)].into_iter().flatten().collect(),
    }
}

fn item_exprs_mut(item: &mut ArrayItem) -> Vec<&mut Expr> {
    match item {
        ArrayItem::Value(x) => vec![x],
        ArrayItem::Range(a, s, b) => [Some(a), s.as_mut(), Some(b)].into_iter().flatten().collect(),
    }
}

/// Resolves names and functions in `e`; returns false (with diagnostics) if any is unknown.
fn resolve_expr(e: &mut Expr, scope: &Scope, diags: &mut Vec<Diag>) -> bool {
    match &mut e.kind {
        // Every item is resolved (not stopping at the first unknown name), so all are reported.
        ExprKind::Array(rows) => {
            let mut ok = true;
            for x in rows.iter_mut().flatten().flat_map(item_exprs_mut) {
                ok &= resolve_expr(x, scope, diags);
            }
            ok
        }
        ExprKind::Index(array, index) => {
            let mut ok = resolve_expr(array, scope, diags);
            for x in index.iter_mut().flat_map(item_exprs_mut) {
                ok &= resolve_expr(x, scope, diags);
            }
            ok
        }
        ExprKind::CompFn(_, parts) => {
            let mut ok = true;
            for p in parts.iter_mut() {
                if let CompSel::Expr(x) = &mut p.sel {
                    ok &= resolve_expr(x, &Scope { selector: true, ..*scope }, diags);
                }
                ok &= resolve_expr(&mut p.value, scope, diags);
            }
            ok
        }
        ExprKind::Lit(_) | ExprKind::Unsupported(_) => true,
        ExprKind::With(locals, body) => {
            let (names, ok) = resolve_locals(locals, scope.params, scope.names, diags);
            resolve_expr(body, &Scope { params: &names, ..*scope }, diags) && ok
        }
        ExprKind::Name(name, var) => {
            // The last of a name wins: a local shadows a parameter of that name.
            if let Some(i) = scope.params.iter().rposition(|p| p == name) {
                *var = Var::Param(i);
            } else if let Some(&(i, is_const)) = scope.names.decls.get(name.as_str()) {
                *var = if is_const { Var::Const(i) } else { Var::Attr(i) };
            } else if let Some(&(_, f)) =
                scope.names.funcs.get(name.as_str()).and_then(|o| o.iter().find(|(arity, _)| *arity == 0))
            {
                *var = Var::Func(f);
            } else if let Some(sel) = Selector::from_name(name).filter(|_| scope.selector) {
                *var = Var::Builtin(Builtin::Selects(sel));
            } else if let Some(b) = Builtin::from_name(name) {
                *var = Var::Builtin(b);
            } else if let Some(f) = Func::from_name(name).filter(|f| {
                (name.starts_with("geometry.") || matches!(name.as_str(), "rand" | "inside" | "overlaps" | "touches"))
                    && f.arity().0 == 0
            }) {
                // `geometry.tags` or `rand` without parentheses is the call without arguments.
                e.kind = ExprKind::Call(name.clone(), Callee::Builtin(f), Vec::new());
            } else {
                diags.push(
                    Diag::new(format!("unknown attribute or name `{name}`"), e.span.clone()).expected(
                        "a declared attribute, constant, function, rule parameter or built-in such as scope.sx",
                    ),
                );
                return false;
            }
            true
        }
        ExprKind::Unary(_, inner) => resolve_expr(inner, scope, diags),
        ExprKind::Binary(_, a, b) => {
            let ok_a = resolve_expr(a, scope, diags);
            resolve_expr(b, scope, diags) && ok_a
        }
        ExprKind::Cases(branches, otherwise) | ExprKind::Stochastic(branches, otherwise) => {
            let mut ok = true;
            for (c, v) in branches.iter_mut() {
                ok &= resolve_expr(c, scope, diags);
                ok &= resolve_expr(v, scope, diags);
            }
            resolve_expr(otherwise, scope, diags) && ok
        }
        ExprKind::Call(name, callee, args) => {
            if let Some(&(_, f)) =
                scope.names.funcs.get(name.as_str()).and_then(|o| o.iter().find(|(arity, _)| *arity == args.len()))
            {
                let mut ok = true;
                for a in args.iter_mut() {
                    ok &= resolve_expr(a, scope, diags);
                }
                *callee = Callee::User(f);
                return ok;
            }
            if let (None, true, Some(b)) = (Func::from_name(name), args.is_empty(), Builtin::from_name(name)) {
                // `geometry.isConcave()`: CGA's shape attributes read the same with parentheses.
                e.kind = ExprKind::Name(std::mem::take(name), Var::Builtin(b));
                return true;
            }
            let Some(f) = Func::from_name(name) else {
                let message = match scope.names.funcs.get(name.as_str()) {
                    Some(o) => format!(
                        "wrong argument count: function `{name}` takes {} argument(s), found {}",
                        o.iter().map(|(a, _)| a.to_string()).collect::<Vec<_>>().join(" or "),
                        args.len()
                    ),
                    None => format!("unknown function `{name}`"),
                };
                diags.push(Diag::new(message, e.span.clone()).expected("a defined or built-in function"));
                return false;
            };
            let mut ok = true;
            let n = args.len();
            for (i, a) in args.iter_mut().enumerate() {
                if f.word_arg(i, n) {
                    if let ExprKind::Name(word, _) = &a.kind {
                        a.kind = ExprKind::Lit(Lit::Str(std::sync::Arc::from(word.as_str())));
                        continue;
                    }
                }
                ok &= resolve_expr(a, scope, diags);
            }
            let (lo, hi) = f.arity();
            if args.len() < lo || args.len() > hi {
                let want = if lo == hi { format!("{lo}") } else { format!("{lo} to {hi}") };
                diags.push(
                    Diag::new(
                        format!("wrong argument count: `{name}` takes {want} argument(s), found {}", args.len()),
                        e.span.clone(),
                    )
                    .expected(format!("{want} argument(s)")),
                );
                return false;
            }
            *callee = Callee::Builtin(f);
            ok
        }
    }
}

struct RuleCtx<'a, 'd> {
    scope: Scope<'a>,
    rules: &'a HashMap<String, Vec<(usize, usize)>>,
    diags: &'d mut Vec<Diag>,
    notes: &'d mut Vec<Diag>,
}

impl RuleCtx<'_, '_> {
    fn expr(&mut self, e: &mut Expr) {
        resolve_expr(e, &self.scope, self.diags);
    }

    fn body(&mut self, body: &mut Body) {
        match body {
            Body::Seq(seq) => self.seq(seq),
            Body::Stochastic { branches, otherwise } | Body::Cases { branches, otherwise } => {
                for (e, b) in branches {
                    self.expr(e);
                    self.body(b);
                }
                self.body(otherwise);
            }
        }
    }

    fn arg(&mut self, a: &mut Arg) {
        self.expr(&mut a.expr);
    }

    fn seq(&mut self, seq: &mut Seq) {
        for item in seq.iter_mut() {
            match &mut item.kind {
                ItemKind::Nil => {}
                ItemKind::Push(inner) => self.seq(inner),
                ItemKind::Choice(body) => self.body(body),
                ItemKind::Successor { name, args, target } => {
                    for a in args.iter_mut() {
                        self.expr(a);
                    }
                    if *target == Target::Terminal {
                        continue;
                    }
                    *target = match self.rules.get(name.as_str()) {
                        // As in CityEngine, an undefined rule (with or without arguments) is a leaf.
                        None => {
                            let message = if args.is_empty() {
                                format!("undefined rule `{name}`: a leaf shape (`{name}.` says so)")
                            } else {
                                format!("undefined rule `{name}` with {} argument(s): a leaf shape", args.len())
                            };
                            if !self.notes.iter().any(|n| n.message == message) {
                                self.notes.push(Diag::new(message, item.span.clone()));
                            }
                            Target::Terminal
                        }
                        Some(overloads) => match overloads.iter().find(|(arity, _)| *arity == args.len()) {
                            Some(&(_, i)) => Target::Rule(i),
                            None => {
                                let counts: Vec<String> = overloads.iter().map(|(a, _)| a.to_string()).collect();
                                self.diags.push(
                                    Diag::new(
                                        format!(
                                            "wrong argument count: rule `{name}` takes {} argument(s), found {}",
                                            counts.join(" or "),
                                            args.len()
                                        ),
                                        item.span.clone(),
                                    )
                                    .expected(format!("{} argument(s)", counts.join(" or "))),
                                );
                                Target::Unresolved
                            }
                        },
                    };
                }
                ItemKind::Op(op) => self.op(op, &item.span),
            }
        }
    }

    /// The selectors and bodies of `comp` or `setback` parts.
    fn comp_parts(&mut self, parts: &mut [CompPart]) {
        for part in parts {
            if let CompSel::Expr(e) = &mut part.sel {
                resolve_expr(e, &Scope { selector: true, ..self.scope }, self.diags);
            }
            self.seq(&mut part.body);
        }
    }

    fn split_items(&mut self, items: &mut [SplitItem]) {
        for it in items {
            match it {
                SplitItem::Part { size, depth, body } => {
                    self.arg(size);
                    if let Some(d) = depth {
                        self.expr(d);
                    }
                    self.seq(body);
                }
                SplitItem::Repeat(inner, _) => self.split_items(inner),
            }
        }
    }

    fn op(&mut self, op: &mut Op, span: &Span) {
        match op {
            Op::Extrude(_, e) | Op::Insert(e) | Op::ColorHex(e) => self.expr(e),
            Op::Roof { slope: e, rest, .. } => {
                self.expr(e);
                rest.iter_mut().for_each(|e| self.expr(e));
            }
            Op::Split { items, .. } => self.split_items(items),
            Op::SplitPerimeter { offset, edges, items, remainder } => {
                self.arg(offset);
                if let Some((first, mask)) = edges {
                    self.expr(first);
                    self.expr(mask);
                }
                self.split_items(items);
                self.seq(remainder);
            }
            Op::Scatter { count, gaussian, body, .. } => {
                self.expr(count);
                if let Some((_, Some(deviation))) = gaussian {
                    self.arg(deviation);
                }
                self.seq(body);
            }
            Op::Setback { distance, parts } => {
                self.expr(distance);
                self.comp_parts(parts);
            }
            Op::SetbackToArea { area, bounds, parts } => {
                self.expr(area);
                bounds.iter_mut().for_each(|e| self.expr(e));
                self.comp_parts(parts);
            }
            Op::Comp { parts, .. } | Op::Modify { parts, .. } => self.comp_parts(parts),
            Op::Tag { name: e, .. } | Op::DeleteTags { query: Some(e), .. } | Op::SetMaterial(e) => self.expr(e),
            Op::Offset { distance, parts, .. } => {
                self.expr(distance);
                for (_, seq) in parts.iter_mut().flatten() {
                    self.seq(seq);
                }
            }
            Op::Translate { args, .. } | Op::Scale(args) => args.iter_mut().for_each(|a| self.arg(a)),
            Op::Rotate { args, .. }
            | Op::ColorRgb(args)
            | Op::RotateScope(args)
            | Op::Mirror(args)
            | Op::MirrorScope(args) => args.iter_mut().for_each(|e| self.expr(e)),
            Op::Primitive(_, args) => args.iter_mut().for_each(|e| self.expr(e)),
            Op::Print(e) | Op::Taper(e) | Op::Rectify(e) | Op::ReduceGeometry(e) | Op::SetPivot { corner: e, .. } => {
                self.expr(e)
            }
            Op::Envelope { max_height, sides } => {
                self.expr(max_height);
                for (base, angle) in sides {
                    self.expr(base);
                    self.expr(angle);
                }
            }
            Op::Report(key, value) => {
                self.expr(key);
                self.expr(value);
            }
            Op::AlignScopeToGeometry { face, edge, .. } => {
                if let Some(f) = face {
                    self.expr(f);
                }
                if let EdgeChoice::Index(e) = edge {
                    self.expr(e);
                }
            }
            Op::Set(target, value) => {
                self.expr(value);
                if let SetTarget::Selected(text) = target {
                    self.expr(text);
                }
                if let SetTarget::Attr(name, var) = target {
                    match self.scope.names.decls.get(name.as_str()) {
                        Some(&(i, false)) => *var = Var::Attr(i),
                        Some(&(_, true)) => self.diags.push(
                            Diag::new(format!("`set` cannot change constant `{name}`"), span.clone())
                                .expected("an attribute"),
                        ),
                        None => self.diags.push(
                            Diag::new(format!("`set` of unknown attribute `{name}`"), span.clone())
                                .expected("a declared attribute"),
                        ),
                    }
                }
            }
            Op::Unsupported { parts, .. } => parts.iter_mut().for_each(|seq| self.seq(seq)),
            Op::Inline { body, .. } => self.seq(body),
            Op::InsertAlongUv { path, height } => {
                self.expr(path);
                self.expr(height);
            }
            Op::Boolean { a, b, .. } => {
                self.seq(a);
                self.seq(b);
            }
            Op::InnerRect { parts, .. } => parts.iter_mut().flatten().for_each(|p| self.seq(&mut p.body)),
            Op::Center(_)
            | Op::AlignScopeToAxes
            | Op::Ignored(_)
            | Op::ResetGeometry
            | Op::Trim
            | Op::AlignScopeToBBox(..)
            | Op::Footprint
            | Op::DeleteTags { query: None, .. }
            | Op::ResetMaterial(_)
            | Op::Convexify => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use crate::grammar::{RuleSet, StartShape};
    use std::path::Path;

    fn faces(src: &str) -> Result<usize, String> {
        let rules = RuleSet::parse(src, "t.cga", Path::new(".")).map_err(|e| e.to_string())?;
        let model = rules
            .derive(&rules.default_values(), StartShape::RectM, 1, &Default::default())
            .map_err(|e| e.to_string())?;
        Ok(model.faces.len())
    }

    #[test]
    fn the_start_rule_is_the_annotated_one_else_the_first() {
        // As in CityEngine: `@StartRule` wins wherever it stands.
        assert_eq!(faces("Lib --> NIL\n@StartRule\nLot --> extrude(3) Mass."), Ok(6));
        // Without it, the first rule starts; a library whose first rule is NIL makes nothing.
        assert_eq!(faces("Lib --> NIL\nLot --> extrude(3) Mass."), Ok(0));
        // A first rule with parameters is a library's: no start rule.
        let e = faces("Wall(h) --> extrude(h) X.\nLot --> Wall(3)").expect_err("no start rule");
        assert!(e.contains("start rule `Wall` takes parameters"), "{e}");
        let e = faces("Lot --> X.\n@StartRule\nWall(h) --> extrude(h) X.").expect_err("no start rule");
        assert!(e.contains("start rule `Wall` takes parameters"), "{e}");
    }
}
