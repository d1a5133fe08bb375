//! Expression evaluation. Every numeric result is checked: division by zero, NaN and infinities
//! are errors at the expression that produced them.

use super::ast::{BinOp, Builtin, Callee, Expr, ExprKind, Func, FuncDecl, Lit, UnOp, Var};
use super::diag::Diag;
use super::geom::{newell, Geometry, Scope};
use super::rng::Rng;
use super::Value;
use std::cell::Cell;
use std::sync::Arc;

/// Deepest chain of user-function calls (a recursive function without an end stops here).
const MAX_CALL_DEPTH: usize = 64;

/// The shape a rule (or an attribute default, on the start shape) reads its built-ins from.
#[derive(Clone, Copy, Debug)]
pub struct ShapeVars<'a> {
    pub scope: &'a Scope,
    pub geom: &'a Geometry,
    pub split_index: f64,
    pub split_total: f64,
    pub comp_index: f64,
    pub comp_total: f64,
    pub comp_sel: &'a str,
    pub color: [f32; 3],
    pub initial_origin: [f64; 3],
    pub initial_name: &'a str,
}

pub struct Env<'a> {
    /// Values of all declarations (attributes and constants).
    pub decls: &'a [Value],
    pub funcs: &'a [FuncDecl],
    pub params: &'a [Value],
    pub shape: &'a ShapeVars<'a>,
    /// Current depth of user-function calls.
    pub calls: &'a Cell<usize>,
}

pub fn lit_value(l: &Lit) -> Value {
    match l {
        Lit::Num(n) => Value::Num(*n),
        Lit::Str(s) => Value::Str(Arc::from(s.as_str())),
        Lit::Bool(b) => Value::Bool(*b),
    }
}

fn finite(x: f64, e: &Expr) -> Result<f64, Diag> {
    if x.is_finite() {
        Ok(x)
    } else {
        Err(Diag::new(format!("expression evaluates to {x}, not a finite number"), e.span.clone())
            .expected("a finite number"))
    }
}

pub fn num(e: &Expr, env: &Env, rng: &mut Rng) -> Result<f64, Diag> {
    match eval(e, env, rng)? {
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
    Diag::new(format!("expected a {want}, found a {} (`{got}`)", got.type_name()), e.span.clone())
        .expected(format!("a {want}"))
}

pub fn eval(e: &Expr, env: &Env, rng: &mut Rng) -> Result<Value, Diag> {
    match &e.kind {
        ExprKind::Lit(l) => Ok(lit_value(l)),
        ExprKind::Unsupported(message) => Err(Diag::new(message.clone(), e.span.clone())),
        ExprKind::Name(name, var) => match var {
            Var::Attr(i) | Var::Const(i) => env.decls.get(*i).cloned().ok_or_else(|| {
                Diag::new(format!("`{name}` is used before it is declared"), e.span.clone())
                    .expected("a declared attribute")
            }),
            Var::Param(i) => env
                .params
                .get(*i)
                .cloned()
                .ok_or_else(|| Diag::new(format!("rule parameter `{name}` has no value"), e.span.clone())),
            Var::Builtin(b) => Ok(builtin(*b, env.shape)),
            Var::Func(f) => call_user(*f, &[], e, env, rng),
            Var::Unresolved => Err(Diag::new(format!("unknown name `{name}`"), e.span.clone())),
        },
        ExprKind::Unary(UnOp::Neg, inner) => Ok(Value::Num(-num(inner, env, rng)?)),
        ExprKind::Unary(UnOp::Not, inner) => Ok(Value::Bool(!boolean(inner, env, rng)?)),
        ExprKind::Binary(BinOp::And, a, b) => Ok(Value::Bool(boolean(a, env, rng)? && boolean(b, env, rng)?)),
        ExprKind::Binary(BinOp::Or, a, b) => Ok(Value::Bool(boolean(a, env, rng)? || boolean(b, env, rng)?)),
        ExprKind::Binary(op, a, b) => {
            let x = eval(a, env, rng)?;
            let y = eval(b, env, rng)?;
            binary(*op, x, y, e, b)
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
    let inner = Env { decls: env.decls, funcs: env.funcs, params: args, shape: env.shape, calls: env.calls };
    let v = eval(&decl.body, &inner, rng);
    env.calls.set(depth - 1);
    v
}

fn builtin(b: Builtin, s: &ShapeVars) -> Value {
    let sc = s.scope;
    let euler = || {
        // Scope rotation as CityEngine reports it: x, then y, then z (degrees).
        let m = glam::DMat3::from_cols(sc.axes[0], sc.axes[1], sc.axes[2]);
        let (x, y, z) = glam::DQuat::from_mat3(&m).to_euler(glam::EulerRot::XYZ);
        [x.to_degrees(), y.to_degrees(), z.to_degrees()]
    };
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
        Builtin::GeometryVertices => s.geom.polys.iter().map(Vec::len).sum::<usize>() as f64,
        Builtin::GeometryEdges => s.geom.polys.iter().map(Vec::len).sum::<usize>() as f64,
        Builtin::GeometryFaces => s.geom.polys.len() as f64,
        Builtin::GeometryConcave => return Value::Bool(s.geom.world(sc).iter().any(|p| concave(p))),
        Builtin::GeometryHoles => 0.0,
        Builtin::GeometryVolume => volume(s),
        Builtin::CompSel => return Value::Str(Arc::from(s.comp_sel)),
        Builtin::InitialOriginX => s.initial_origin[0],
        Builtin::InitialOriginY => s.initial_origin[1],
        Builtin::InitialOriginZ => s.initial_origin[2],
        Builtin::InitialName => return Value::Str(Arc::from(s.initial_name)),
        Builtin::ColorR => s.color[0] as f64,
        Builtin::ColorG => s.color[1] as f64,
        Builtin::ColorB => s.color[2] as f64,
        Builtin::ColorHex => {
            let c = |v: f32| (v.clamp(0.0, 1.0) * 255.0).round() as u8;
            return Value::Str(Arc::from(format!("#{:02x}{:02x}{:02x}", c(s.color[0]), c(s.color[1]), c(s.color[2]))));
        }
        Builtin::Opacity => 1.0,
        Builtin::Seedian => 0.0,
    })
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
pub fn parse_hex(s: &str) -> Option<[f32; 3]> {
    let h = s.strip_prefix('#')?;
    if h.len() != 6 || !h.is_ascii() {
        return None;
    }
    let c = |i: usize| u8::from_str_radix(&h[i..i + 2], 16).ok().map(|v| v as f32 / 255.0);
    Some([c(0)?, c(2)?, c(4)?])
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

/// Items of a CGA string list: `"a;b;c;"`.
fn list_items(s: &str) -> Vec<&str> {
    s.split(';').filter(|x| !x.is_empty()).collect()
}

fn call_builtin(func: Func, args: &[Expr], e: &Expr, env: &Env, rng: &mut Rng) -> Result<Value, Diag> {
    let word = |i: usize| -> Option<&str> {
        match args.get(i).map(|a| &a.kind) {
            Some(ExprKind::Lit(Lit::Str(w))) => Some(w.as_str()),
            _ => None,
        }
    };
    let text = |i: usize, rng: &mut Rng| string(&args[i], env, rng);
    let number = |i: usize, rng: &mut Rng| num(&args[i], env, rng);
    let str_value = |s: String| Ok(Value::Str(Arc::from(s)));
    match func {
        Func::AreaOf => return Ok(Value::Num(area(env.shape, word(0)))),
        Func::Volume => return Ok(Value::Num(volume(env.shape))),
        Func::Angle => {
            return match word(0) {
                Some("maxSlope") => Ok(Value::Num(max_slope(env.shape))),
                _ => Err(Diag::new("`geometry.angle` is implemented for `maxSlope` only", e.span.clone())
                    .expected("`geometry.angle(maxSlope)`")),
            }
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
        // CGA answers infinity; values here stay finite, so the largest number stands for it.
        Func::MinimumDistance => return Ok(Value::Num(f64::MAX)),
        Func::PrintValue => return eval(&args[0], env, rng),
        Func::HsvToHex | Func::RgbToHex => {
            let (a, b, c) = (number(0, rng)?, number(1, rng)?, number(2, rng)?);
            let rgb = if func == Func::HsvToHex {
                hsv_to_rgb(a.rem_euclid(360.0), b.clamp(0.0, 1.0), c.clamp(0.0, 1.0))
            } else {
                [a, b, c].map(|v| v.clamp(0.0, 1.0))
            };
            let byte = |v: f64| (v * 255.0).round() as u8;
            return str_value(format!("#{:02x}{:02x}{:02x}", byte(rgb[0]), byte(rgb[1]), byte(rgb[2])));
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
        Func::Float => {
            return Ok(Value::Num(match eval(&args[0], env, rng)? {
                Value::Num(n) => n,
                Value::Bool(b) => b as u8 as f64,
                Value::Str(s) => s.trim().parse::<f64>().ok().filter(|x| x.is_finite()).unwrap_or(f64::NAN),
            }))
            .and_then(|v| match v {
                Value::Num(n) if n.is_nan() => Err(Diag::new("`float` of a string that is no number", e.span.clone())),
                v => Ok(v),
            });
        }
        Func::Bool => {
            return Ok(Value::Bool(match eval(&args[0], env, rng)? {
                Value::Num(n) => n != 0.0,
                Value::Bool(b) => b,
                Value::Str(s) => !s.is_empty() && &*s != "false",
            }))
        }
        Func::Len => return Ok(Value::Num(text(0, rng)?.chars().count() as f64)),
        Func::Find => {
            let (hay, needle) = (text(0, rng)?, text(1, rng)?);
            let from = if args.len() == 3 { number(2, rng)?.max(0.0) as usize } else { 0 };
            let pos = hay.get(from..).and_then(|h| h.find(&*needle)).map_or(-1.0, |p| (p + from) as f64);
            return Ok(Value::Num(pos));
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
            return match items.get(i as usize).filter(|_| i >= 0.0) {
                Some(item) => str_value((*item).to_owned()),
                None => Err(Diag::new(format!("list index {i} outside a list of {}", items.len()), e.span.clone())),
            };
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
        // No asset library is searched: a file pattern matches nothing, so `i` of it inserts nothing.
        Func::FileRandom => {
            text(0, rng)?;
            return str_value(String::new());
        }
        Func::FileSearch => {
            text(0, rng)?;
            return str_value(String::new());
        }
        Func::FileExists => {
            text(0, rng)?;
            return Ok(Value::Bool(false));
        }
        Func::IsNan | Func::IsInf => {
            number(0, rng)?;
            return Ok(Value::Bool(false));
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
    Ok(Value::Num(finite(r, e)?))
}

fn binary(op: BinOp, x: Value, y: Value, e: &Expr, rhs: &Expr) -> Result<Value, Diag> {
    use Value::*;
    Ok(match (op, x, y) {
        (BinOp::Add, Str(a), b) => Str(Arc::from(format!("{a}{b}"))),
        (BinOp::Add, a, Str(b)) => Str(Arc::from(format!("{a}{b}"))),
        (BinOp::Div | BinOp::Rem, Num(_), Num(0.0)) => {
            return Err(Diag::new("division by zero", rhs.span.clone()).expected("a non-zero divisor"))
        }
        (BinOp::Add, Num(a), Num(b)) => Num(finite(a + b, e)?),
        (BinOp::Sub, Num(a), Num(b)) => Num(finite(a - b, e)?),
        (BinOp::Mul, Num(a), Num(b)) => Num(finite(a * b, e)?),
        (BinOp::Div, Num(a), Num(b)) => Num(finite(a / b, e)?),
        (BinOp::Rem, Num(a), Num(b)) => Num(finite(a % b, e)?),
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
