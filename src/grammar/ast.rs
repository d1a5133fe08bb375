//! The syntax tree of a rule file, after name resolution (see `check.rs`).

use std::ops::Range;

/// Byte range in the source file.
pub type Span = Range<usize>;

#[derive(Clone, Debug, PartialEq)]
pub enum Lit {
    Num(f64),
    Str(String),
    Bool(bool),
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BinOp {
    Add,
    Sub,
    Mul,
    Div,
    Rem,
    Eq,
    Ne,
    Lt,
    Le,
    Gt,
    Ge,
    And,
    Or,
}

impl BinOp {
    pub fn symbol(self) -> &'static str {
        match self {
            BinOp::Add => "+",
            BinOp::Sub => "-",
            BinOp::Mul => "*",
            BinOp::Div => "/",
            BinOp::Rem => "%",
            BinOp::Eq => "==",
            BinOp::Ne => "!=",
            BinOp::Lt => "<",
            BinOp::Le => "<=",
            BinOp::Gt => ">",
            BinOp::Ge => ">=",
            BinOp::And => "&&",
            BinOp::Or => "||",
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum UnOp {
    Neg,
    Not,
}

/// Values a rule can read from the shape it runs on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Builtin {
    ScopeSx,
    ScopeSy,
    ScopeSz,
    SplitIndex,
    SplitTotal,
    CompIndex,
    CompTotal,
}

impl Builtin {
    pub fn from_name(name: &str) -> Option<Builtin> {
        Some(match name {
            "scope.sx" => Builtin::ScopeSx,
            "scope.sy" => Builtin::ScopeSy,
            "scope.sz" => Builtin::ScopeSz,
            "split.index" => Builtin::SplitIndex,
            "split.total" => Builtin::SplitTotal,
            "comp.index" => Builtin::CompIndex,
            "comp.total" => Builtin::CompTotal,
            _ => return None,
        })
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Func {
    Rand,
    Floor,
    Ceil,
    Round,
    Min,
    Max,
    Abs,
    Sqrt,
    Pow,
    Sin,
    Cos,
    Tan,
}

impl Func {
    pub fn from_name(name: &str) -> Option<Func> {
        Some(match name {
            "rand" => Func::Rand,
            "floor" => Func::Floor,
            "ceil" => Func::Ceil,
            "round" => Func::Round,
            "min" => Func::Min,
            "max" => Func::Max,
            "abs" => Func::Abs,
            "sqrt" => Func::Sqrt,
            "pow" => Func::Pow,
            "sin" => Func::Sin,
            "cos" => Func::Cos,
            "tan" => Func::Tan,
            _ => return None,
        })
    }

    /// Accepted argument counts (inclusive range).
    pub fn arity(self) -> (usize, usize) {
        match self {
            Func::Rand => (0, 2),
            Func::Min | Func::Max | Func::Pow => (2, 2),
            _ => (1, 1),
        }
    }
}

/// What a name in an expression refers to; filled in by the checker.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Var {
    Unresolved,
    Attr(usize),
    Const(usize),
    Param(usize),
    Builtin(Builtin),
}

#[derive(Clone, Debug, PartialEq)]
pub enum ExprKind {
    Lit(Lit),
    Name(String, Var),
    Unary(UnOp, Box<Expr>),
    Binary(BinOp, Box<Expr>, Box<Expr>),
    Call(String, Option<Func>, Vec<Expr>),
}

#[derive(Clone, Debug, PartialEq)]
pub struct Expr {
    pub kind: ExprKind,
    pub span: Span,
}

/// How a size or transform argument relates to the scope: `s` absolute, `'s` relative, `~s` floating.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SizeKind {
    Abs,
    Rel,
    Float,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Arg {
    pub kind: SizeKind,
    pub expr: Expr,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Axis {
    X,
    Y,
    Z,
}

impl Axis {
    pub fn index(self) -> usize {
        self as usize
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Selector {
    Front,
    Back,
    Left,
    Right,
    Top,
    Bottom,
    Side,
    Vertical,
    Horizontal,
    All,
}

impl Selector {
    pub fn from_name(name: &str) -> Option<Selector> {
        Some(match name {
            "front" => Selector::Front,
            "back" => Selector::Back,
            "left" => Selector::Left,
            "right" => Selector::Right,
            "top" => Selector::Top,
            "bottom" => Selector::Bottom,
            "side" => Selector::Side,
            "vertical" => Selector::Vertical,
            "horizontal" => Selector::Horizontal,
            "all" => Selector::All,
            _ => return None,
        })
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RoofKind {
    Gable,
    Hip,
    Shed,
    Pyramid,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OffsetPart {
    Inside,
    Border,
}

#[derive(Clone, Debug, PartialEq)]
pub enum SplitItem {
    Part { size: Arg, body: Seq },
    Repeat(Vec<SplitItem>, Span),
}

#[derive(Clone, Debug, PartialEq)]
pub enum Op {
    Extrude(Expr),
    Split {
        axis: Axis,
        items: Vec<SplitItem>,
    },
    Comp {
        parts: Vec<(Selector, Seq)>,
    },
    /// `parts` is `None` for a bare `offset(d)`, which keeps inside and border together.
    Offset {
        distance: Expr,
        parts: Option<Vec<(OffsetPart, Seq)>>,
    },
    Roof(RoofKind, Expr),
    Translate([Arg; 3]),
    Rotate([Expr; 3]),
    Scale([Arg; 3]),
    Center([bool; 3]),
    AlignScopeToAxes,
    Insert(Expr),
    ColorHex(Expr),
    ColorRgb([Expr; 3]),
}

/// Reference from a successor to the rule it invokes; filled in by the checker.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Target {
    Unresolved,
    /// No rule of that name: the successor is a terminal.
    Terminal,
    Rule(usize),
}

#[derive(Clone, Debug, PartialEq)]
pub enum ItemKind {
    Op(Op),
    Successor { name: String, args: Vec<Expr>, target: Target },
    Push(Seq),
    Nil,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Item {
    pub kind: ItemKind,
    pub span: Span,
}

pub type Seq = Vec<Item>;

#[derive(Clone, Debug, PartialEq)]
pub enum Body {
    Seq(Seq),
    /// `p% : A  q% : B  else : C`; probabilities are percentages. Branches may nest choices.
    Stochastic {
        branches: Vec<(Expr, Body)>,
        otherwise: Box<Body>,
    },
    /// `case c : A  case d : B  else : C`.
    Cases {
        branches: Vec<(Expr, Body)>,
        otherwise: Box<Body>,
    },
}

#[derive(Clone, Debug, PartialEq)]
pub struct Rule {
    pub name: String,
    pub params: Vec<String>,
    pub body: Body,
    /// The rule's name in the source (diagnostics point here).
    pub span: Span,
}

#[derive(Clone, Debug, PartialEq)]
pub enum RangeSpec {
    Numeric(f64, f64),
    Values(Vec<Lit>),
}

#[derive(Clone, Debug, PartialEq)]
pub struct AttrDecl {
    pub name: String,
    pub value: Expr,
    pub range: Option<(RangeSpec, Span)>,
    pub is_const: bool,
    pub span: Span,
}

#[derive(Clone, Debug, Default, PartialEq)]
pub struct File {
    /// Attributes and constants in declaration order.
    pub decls: Vec<AttrDecl>,
    pub rules: Vec<Rule>,
    pub start_shapes: Vec<(String, Span)>,
    /// Index into `rules` of the rule marked `@StartRule`.
    pub start_rule: Option<usize>,
}
