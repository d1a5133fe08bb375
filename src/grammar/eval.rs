//! Expression evaluation. Every numeric result is checked: division by zero, NaN and infinities
//! are errors at the expression that produced them.

use super::ast::{BinOp, Builtin, Expr, ExprKind, Func, Lit, UnOp, Var};
use super::diag::Diag;
use super::rng::Rng;
use super::Value;
use std::sync::Arc;

/// The built-in values of the shape a rule runs on.
#[derive(Clone, Copy, Debug, Default)]
pub struct ShapeVars {
    pub size: [f64; 3],
    pub split_index: f64,
    pub split_total: f64,
    pub comp_index: f64,
    pub comp_total: f64,
}

pub struct Env<'a> {
    /// Values of all declarations (attributes and constants) evaluated so far.
    pub decls: &'a [Value],
    pub params: &'a [Value],
    /// `None` outside rules (attribute defaults, constants).
    pub shape: Option<&'a ShapeVars>,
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
            Var::Builtin(b) => {
                let Some(s) = env.shape else {
                    return Err(Diag::new(format!("`{name}` is only available inside rules"), e.span.clone()));
                };
                Ok(Value::Num(match b {
                    Builtin::ScopeSx => s.size[0],
                    Builtin::ScopeSy => s.size[1],
                    Builtin::ScopeSz => s.size[2],
                    Builtin::SplitIndex => s.split_index,
                    Builtin::SplitTotal => s.split_total,
                    Builtin::CompIndex => s.comp_index,
                    Builtin::CompTotal => s.comp_total,
                }))
            }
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
        ExprKind::Call(name, func, args) => {
            let Some(func) = func else {
                return Err(Diag::new(format!("unknown function `{name}`"), e.span.clone()));
            };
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
                Func::Min => x.min(v[1]),
                Func::Max => x.max(v[1]),
                Func::Abs => x.abs(),
                Func::Sqrt => x.sqrt(),
                Func::Pow => x.powf(v[1]),
                Func::Sin => x.to_radians().sin(),
                Func::Cos => x.to_radians().cos(),
                Func::Tan => x.to_radians().tan(),
            };
            Ok(Value::Num(finite(r, e)?))
        }
    }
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
