//! Static checks after parsing: names resolve (attributes, constants, rule parameters, built-ins,
//! functions), successors find their rules with the right argument count, attribute defaults
//! evaluate and fit their `@Range`, start shapes and the start rule exist.

use super::ast::*;
use super::diag::Diag;
use super::eval::{self, Env};
use super::rng::Rng;
use super::{ParamKind, ParamSpec, StartShape, Value};
use std::collections::HashMap;

pub struct Checked {
    pub params: Vec<ParamSpec>,
    pub start_shapes: Vec<StartShape>,
    pub defaults: Vec<Value>,
    pub start_rule: usize,
}

pub fn check(file: &mut File, diags: &mut Vec<Diag>) -> Option<Checked> {
    let mut decl_index: HashMap<String, (usize, bool)> = HashMap::new();
    let mut defaults = Vec::new();
    let mut params = Vec::new();
    // Attribute defaults are evaluated with a fixed stream so `rand` in a default is reproducible.
    let mut rng = Rng::new(0);
    for (i, d) in file.decls.iter_mut().enumerate() {
        if decl_index.contains_key(&d.name) {
            diags.push(Diag::new(format!("`{}` is declared twice", d.name), d.span.clone()).expected("a new name"));
        }
        let scope = Scope { params: &[], decls: &decl_index, in_rule: false };
        let ok = resolve_expr(&mut d.value, &scope, diags);
        let value = if ok {
            match eval::eval(&d.value, &Env { decls: &defaults, params: &[], shape: None }, &mut rng) {
                Ok(v) => Some(v),
                Err(e) => {
                    diags.push(e);
                    None
                }
            }
        } else {
            None
        };
        decl_index.insert(d.name.clone(), (i, d.is_const));
        let Some(value) = value else {
            // Keep indices aligned for later declarations.
            defaults.push(Value::Num(0.0));
            continue;
        };
        if let Some((range, span)) = &d.range {
            match range_spec(&d.name, range, &value, span) {
                Ok(kind) => params.push(ParamSpec { name: d.name.clone(), kind, default: value.clone() }),
                Err(e) => diags.push(e),
            }
        }
        defaults.push(value);
    }

    let mut rules_by_name: HashMap<String, Vec<(usize, usize)>> = HashMap::new();
    for (i, r) in file.rules.iter().enumerate() {
        let overloads = rules_by_name.entry(r.name.clone()).or_default();
        if overloads.iter().any(|&(arity, _)| arity == r.params.len()) {
            diags.push(
                Diag::new(
                    format!("rule `{}` with {} parameter(s) is defined twice", r.name, r.params.len()),
                    r.span.clone(),
                )
                .expected("overloads that differ in their number of parameters"),
            );
        }
        overloads.push((r.params.len(), i));
    }
    for r in file.rules.iter_mut() {
        let scope = Scope { params: &r.params, decls: &decl_index, in_rule: true };
        let mut ctx = RuleCtx { scope, rules: &rules_by_name, diags: &mut *diags };
        ctx.body(&mut r.body);
    }

    let mut start_shapes = Vec::new();
    for (name, span) in &file.start_shapes {
        match name.parse::<StartShape>() {
            Ok(s) => start_shapes.push(s),
            Err(e) => diags.push(Diag::new(e.to_string(), span.clone()).expected("a start shape name")),
        }
    }
    if start_shapes.is_empty() {
        start_shapes.push(StartShape::RectM);
    }

    let start_rule = match file.start_rule.or(if file.rules.is_empty() { None } else { Some(0) }) {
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
        Some(Checked { params, start_shapes, defaults, start_rule })
    } else {
        None
    }
}

fn is_int(x: f64) -> bool {
    x.fract() == 0.0 && x.abs() < 1e15
}

fn range_spec(name: &str, range: &RangeSpec, default: &Value, span: &Span) -> Result<ParamKind, Diag> {
    match range {
        RangeSpec::Numeric(min, max) => {
            let Value::Num(d) = default else {
                return Err(Diag::new(
                    format!("numeric `@Range` on `{name}`, whose default is a {}", default.type_name()),
                    span.clone(),
                )
                .expected("a numeric default"));
            };
            if d < min || d > max {
                return Err(Diag::new(
                    format!("default {d} of `{name}` lies outside @Range({min}, {max})"),
                    span.clone(),
                )
                .expected("a default inside the range"));
            }
            Ok(ParamKind::Numeric { min: *min, max: *max, integer: is_int(*min) && is_int(*max) && is_int(*d) })
        }
        RangeSpec::Values(lits) => {
            let values: Vec<Value> = lits.iter().map(eval::lit_value).collect();
            if !values.contains(default) {
                return Err(Diag::new(
                    format!("default `{default}` of `{name}` is not one of the @Range values"),
                    span.clone(),
                )
                .expected("a default among the values"));
            }
            Ok(ParamKind::Enum { values })
        }
    }
}

struct Scope<'a> {
    params: &'a [String],
    decls: &'a HashMap<String, (usize, bool)>,
    in_rule: bool,
}

/// Resolves names and functions in `e`; returns false (with diagnostics) if any is unknown.
fn resolve_expr(e: &mut Expr, scope: &Scope, diags: &mut Vec<Diag>) -> bool {
    match &mut e.kind {
        ExprKind::Lit(_) => true,
        ExprKind::Name(name, var) => {
            if let Some(i) = scope.params.iter().position(|p| p == name) {
                *var = Var::Param(i);
            } else if let Some(&(i, is_const)) = scope.decls.get(name.as_str()) {
                *var = if is_const { Var::Const(i) } else { Var::Attr(i) };
            } else if let Some(b) = Builtin::from_name(name) {
                if !scope.in_rule {
                    diags.push(Diag::new(format!("`{name}` is only available inside rules"), e.span.clone()));
                    return false;
                }
                *var = Var::Builtin(b);
            } else {
                diags.push(
                    Diag::new(format!("unknown attribute or name `{name}`"), e.span.clone())
                        .expected("a declared attribute, constant, rule parameter or built-in such as scope.sx"),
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
        ExprKind::Call(name, func, args) => {
            let mut ok = true;
            for a in args.iter_mut() {
                ok &= resolve_expr(a, scope, diags);
            }
            match Func::from_name(name) {
                None => {
                    diags.push(
                        Diag::new(format!("unknown function `{name}`"), e.span.clone())
                            .expected("rand, floor, ceil, round, min, max, abs, sqrt, pow, sin, cos or tan"),
                    );
                    false
                }
                Some(f) => {
                    let (lo, hi) = f.arity();
                    if args.len() < lo || args.len() > hi {
                        let want = if lo == hi { format!("{lo}") } else { format!("{lo} to {hi}") };
                        diags.push(
                            Diag::new(
                                format!(
                                    "wrong argument count: `{name}` takes {want} argument(s), found {}",
                                    args.len()
                                ),
                                e.span.clone(),
                            )
                            .expected(format!("{want} argument(s)")),
                        );
                        return false;
                    }
                    *func = Some(f);
                    ok
                }
            }
        }
    }
}

struct RuleCtx<'a, 'd> {
    scope: Scope<'a>,
    rules: &'a HashMap<String, Vec<(usize, usize)>>,
    diags: &'d mut Vec<Diag>,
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
                ItemKind::Successor { name, args, target } => {
                    for a in args.iter_mut() {
                        self.expr(a);
                    }
                    *target = match self.rules.get(name.as_str()) {
                        None if args.is_empty() => Target::Terminal,
                        None => {
                            self.diags.push(
                                Diag::new(format!("unknown rule `{name}`"), item.span.clone())
                                    .expected("a defined rule (a terminal takes no arguments)"),
                            );
                            Target::Unresolved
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
                ItemKind::Op(op) => self.op(op),
            }
        }
    }

    fn split_items(&mut self, items: &mut [SplitItem]) {
        for it in items {
            match it {
                SplitItem::Part { size, body } => {
                    self.arg(size);
                    self.seq(body);
                }
                SplitItem::Repeat(inner, _) => self.split_items(inner),
            }
        }
    }

    fn op(&mut self, op: &mut Op) {
        match op {
            Op::Extrude(e) | Op::Roof(_, e) | Op::Insert(e) | Op::ColorHex(e) => self.expr(e),
            Op::Split { items, .. } => self.split_items(items),
            Op::Comp { parts } => {
                for (_, seq) in parts {
                    self.seq(seq);
                }
            }
            Op::Offset { distance, parts } => {
                self.expr(distance);
                for (_, seq) in parts.iter_mut().flatten() {
                    self.seq(seq);
                }
            }
            Op::Translate(args) | Op::Scale(args) => args.iter_mut().for_each(|a| self.arg(a)),
            Op::Rotate(es) | Op::ColorRgb(es) => es.iter_mut().for_each(|e| self.expr(e)),
            Op::Center(_) | Op::AlignScopeToAxes => {}
        }
    }
}
