//! Recursive-descent parser for SPEC §3.1. Errors inside one declaration or rule are reported and
//! the parser skips to the next top-level item, so one run reports several errors.

use super::ast::*;
use super::diag::Diag;
use super::lexer::{Tok, Token};

/// Stop collecting after this many errors: later ones are usually follow-ups.
const MAX_ERRORS: usize = 30;

/// Deepest nesting of expressions, brackets and blocks; deeper input is rejected rather than
/// risking the parser's (and the evaluator's) stack.
const MAX_NESTING: usize = 200;

type PResult<T> = Result<T, Diag>;

pub fn parse(tokens: &[Token], diags: &mut Vec<Diag>) -> File {
    let mut p =
        Parser { toks: tokens, pos: 0, depth: 0, file: File::default(), pending_range: None, pending_start: None };
    while !p.at(&Tok::Eof) && diags.len() < MAX_ERRORS {
        if let Err(d) = p.item() {
            diags.push(d);
            p.sync();
        }
    }
    if let Some((_, span)) = p.pending_range.take() {
        diags
            .push(Diag::new("`@Range` is not followed by an attribute", span).expected("`attr NAME = VALUE` after it"));
    }
    if let Some(span) = p.pending_start.take() {
        diags
            .push(Diag::new("`@StartRule` is not followed by a rule", span).expected("a rule `NAME --> ...` after it"));
    }
    p.file
}

struct Parser<'a> {
    toks: &'a [Token],
    pos: usize,
    /// Current nesting depth (see `MAX_NESTING`).
    depth: usize,
    file: File,
    pending_range: Option<(RangeSpec, Span)>,
    pending_start: Option<Span>,
}

impl<'a> Parser<'a> {
    fn peek(&self) -> &Tok {
        &self.toks[self.pos].tok
    }

    fn peek_at(&self, k: usize) -> &Tok {
        &self.toks[(self.pos + k).min(self.toks.len() - 1)].tok
    }

    fn span(&self) -> Span {
        self.toks[self.pos].span.clone()
    }

    fn enter(&mut self) -> PResult<()> {
        self.depth += 1;
        if self.depth > MAX_NESTING {
            return Err(Diag::new("nested too deeply", self.span())
                .expected(format!("at most {MAX_NESTING} levels of nesting")));
        }
        Ok(())
    }

    fn at(&self, t: &Tok) -> bool {
        self.peek() == t
    }

    fn at_ident(&self, name: &str) -> bool {
        matches!(self.peek(), Tok::Ident(s) if s == name)
    }

    fn bump(&mut self) -> Token {
        let t = self.toks[self.pos].clone();
        if self.pos + 1 < self.toks.len() {
            self.pos += 1;
        }
        t
    }

    fn eat(&mut self, t: &Tok) -> bool {
        if self.at(t) {
            self.bump();
            true
        } else {
            false
        }
    }

    fn error_here(&self, message: &str, expected: &str) -> Diag {
        let found = self.peek().describe();
        Diag::new(format!("{message}, found {found}"), self.span()).expected(expected)
    }

    fn expect(&mut self, t: &Tok, context: &str) -> PResult<Span> {
        if self.at(t) {
            Ok(self.bump().span)
        } else {
            Err(self.error_here(&format!("expected {} {context}", t.describe()), &t.describe()))
        }
    }

    fn ident(&mut self, what: &str) -> PResult<(String, Span)> {
        match self.peek().clone() {
            Tok::Ident(s) => {
                let span = self.bump().span;
                Ok((s, span))
            }
            _ => Err(self.error_here(&format!("expected {what}"), what)),
        }
    }

    /// Skips to the next token that can start a top-level item.
    fn sync(&mut self) {
        self.depth = 0;
        self.bump();
        while !self.at(&Tok::Eof) {
            if self.at(&Tok::At) || self.at_ident("attr") || self.at_ident("const") || self.is_rule_start() {
                return;
            }
            self.bump();
        }
    }

    /// Whether the tokens at the cursor are `Name -->` or `Name(params) -->`.
    fn is_rule_start(&self) -> bool {
        if !matches!(self.peek(), Tok::Ident(_)) {
            return false;
        }
        match self.peek_at(1) {
            Tok::Arrow => true,
            Tok::LParen => {
                let mut depth = 0usize;
                let mut k = 1;
                loop {
                    match self.peek_at(k) {
                        Tok::LParen => depth += 1,
                        Tok::RParen => {
                            depth -= 1;
                            if depth == 0 {
                                return matches!(self.peek_at(k + 1), Tok::Arrow);
                            }
                        }
                        Tok::Eof | Tok::LBrace | Tok::RBrace | Tok::Colon => return false,
                        _ => {}
                    }
                    k += 1;
                }
            }
            _ => false,
        }
    }

    fn item(&mut self) -> PResult<()> {
        if self.at(&Tok::At) {
            return self.annotation();
        }
        if self.at_ident("attr") || self.at_ident("const") {
            return self.decl();
        }
        if self.is_rule_start() {
            return self.rule();
        }
        Err(self
            .error_here("expected an attribute, constant, annotation or rule", "`attr`, `const`, `@...` or `Name -->`"))
    }

    fn annotation(&mut self) -> PResult<()> {
        let at = self.bump().span;
        let (name, name_span) = self.ident("an annotation name")?;
        let span = at.start..name_span.end;
        match name.as_str() {
            "Range" => {
                self.expect(&Tok::LParen, "after `@Range`")?;
                let mut lits = Vec::new();
                loop {
                    lits.push(self.literal()?);
                    if !self.eat(&Tok::Comma) {
                        break;
                    }
                }
                let close = self.expect(&Tok::RParen, "to close `@Range(`")?;
                let span = span.start..close.end;
                let spec = match lits.as_slice() {
                    [Lit::Num(a), Lit::Num(b)] => {
                        if a > b {
                            return Err(Diag::new(
                                format!("`@Range({a}, {b})` has its minimum above its maximum"),
                                span,
                            )
                            .expected("`@Range(min, max)` with min <= max"));
                        }
                        RangeSpec::Numeric(*a, *b)
                    }
                    [only] => RangeSpec::Values(vec![only.clone()]),
                    many => {
                        let first = std::mem::discriminant(&many[0]);
                        if many.iter().any(|l| std::mem::discriminant(l) != first) {
                            return Err(Diag::new("`@Range` mixes values of different types", span)
                                .expected("two numbers (a numeric range) or values of one type (an enumeration)"));
                        }
                        RangeSpec::Values(many.to_vec())
                    }
                };
                self.pending_range = Some((spec, span));
            }
            "StartShape" => {
                self.expect(&Tok::LParen, "after `@StartShape`")?;
                loop {
                    let (shape, s) = self.ident("a start shape name")?;
                    self.file.start_shapes.push((shape, s));
                    if !self.eat(&Tok::Comma) {
                        break;
                    }
                }
                self.expect(&Tok::RParen, "to close `@StartShape(`")?;
            }
            "StartRule" => self.pending_start = Some(span),
            _ => {
                return Err(Diag::new(format!("unknown annotation `@{name}`"), span)
                    .expected("`@Range`, `@StartShape` or `@StartRule`"))
            }
        }
        Ok(())
    }

    fn literal(&mut self) -> PResult<Lit> {
        let negative = self.eat(&Tok::Minus);
        let lit = match self.peek().clone() {
            Tok::Num(n) => Lit::Num(if negative { -n } else { n }),
            Tok::Str(s) if !negative => Lit::Str(s),
            Tok::Ident(s) if !negative && s == "true" => Lit::Bool(true),
            Tok::Ident(s) if !negative && s == "false" => Lit::Bool(false),
            _ => return Err(self.error_here("expected a literal value", "a number, string, `true` or `false`")),
        };
        self.bump();
        Ok(lit)
    }

    fn decl(&mut self) -> PResult<()> {
        let kw = self.bump();
        let is_const = matches!(&kw.tok, Tok::Ident(s) if s == "const");
        let (name, name_span) = self.ident("a name")?;
        self.expect(&Tok::Assign, &format!("after `{name}`"))?;
        let value = self.expr()?;
        let range = self.pending_range.take();
        if let (true, Some((_, span))) = (is_const, &range) {
            return Err(Diag::new("`@Range` cannot annotate a `const`", span.clone()).expected("`attr` after `@Range`"));
        }
        self.file.decls.push(AttrDecl { name, value, range, is_const, span: name_span });
        Ok(())
    }

    fn rule(&mut self) -> PResult<()> {
        let (name, span) = self.ident("a rule name")?;
        let mut params = Vec::new();
        if self.eat(&Tok::LParen) {
            if !self.at(&Tok::RParen) {
                loop {
                    params.push(self.ident("a parameter name")?.0);
                    if !self.eat(&Tok::Comma) {
                        break;
                    }
                }
            }
            self.expect(&Tok::RParen, "to close the parameter list")?;
        }
        self.expect(&Tok::Arrow, &format!("after rule `{name}`"))?;
        let body = self.body()?;
        if self.pending_range.is_some() {
            let (_, s) = self.pending_range.take().expect("checked above");
            return Err(Diag::new("`@Range` is followed by a rule, not an attribute", s)
                .expected("`attr NAME = VALUE` after it"));
        }
        if let Some(s) = self.pending_start.take() {
            if self.file.start_rule.is_some() {
                return Err(Diag::new("a second `@StartRule`", s).expected("one `@StartRule` per file"));
            }
            self.file.start_rule = Some(self.file.rules.len());
        }
        self.file.rules.push(Rule { name, params, body, span });
        Ok(())
    }

    fn at_percent_branch(&self) -> bool {
        matches!(self.peek(), Tok::Num(_) | Tok::Ident(_))
            && matches!(self.peek_at(1), Tok::Percent)
            && matches!(self.peek_at(2), Tok::Colon)
    }

    fn body(&mut self) -> PResult<Body> {
        let body = self.branch_body()?;
        if let Body::Seq(seq) = &body {
            if seq.is_empty() {
                return Err(self.error_here("expected a rule body", "operations, successors or `NIL`"));
            }
        }
        match self.peek() {
            Tok::Eof | Tok::At => Ok(body),
            Tok::Ident(s) if s == "attr" || s == "const" => Ok(body),
            _ if self.is_rule_start() => Ok(body),
            _ => Err(self
                .error_here("unexpected token in rule body", "an operation, a successor, `[`, `NIL` or the next rule")),
        }
    }

    /// A sequence, or a stochastic or conditional choice whose branches are bodies themselves
    /// (a nested choice takes the first `else` that follows it).
    fn branch_body(&mut self) -> PResult<Body> {
        self.enter()?;
        let body = self.branch_body_inner();
        self.depth -= 1;
        body
    }

    fn branch_body_inner(&mut self) -> PResult<Body> {
        if self.at_percent_branch() {
            let mut branches = Vec::new();
            while self.at_percent_branch() {
                let prob = self.primary()?;
                self.bump();
                self.bump();
                branches.push((prob, self.branch_body()?));
            }
            self.expect_else("after the stochastic branches")?;
            return Ok(Body::Stochastic { branches, otherwise: Box::new(self.branch_body()?) });
        }
        if self.at_ident("case") {
            let mut branches = Vec::new();
            while self.at_ident("case") {
                self.bump();
                let cond = self.expr()?;
                self.expect(&Tok::Colon, "after the `case` condition")?;
                branches.push((cond, self.branch_body()?));
            }
            self.expect_else("after the `case` branches")?;
            return Ok(Body::Cases { branches, otherwise: Box::new(self.branch_body()?) });
        }
        Ok(Body::Seq(self.seq()?))
    }

    fn expect_else(&mut self, context: &str) -> PResult<()> {
        if !self.at_ident("else") {
            return Err(self.error_here(&format!("expected `else` {context}"), "`else : ...`"));
        }
        self.bump();
        self.expect(&Tok::Colon, "after `else`")?;
        Ok(())
    }

    /// A sequence of operations and successors; stops at anything that cannot continue it.
    fn seq(&mut self) -> PResult<Seq> {
        self.enter()?;
        let items = self.seq_items();
        self.depth -= 1;
        items
    }

    fn seq_items(&mut self) -> PResult<Seq> {
        let mut items = Vec::new();
        loop {
            let start = self.span().start;
            match self.peek().clone() {
                Tok::LBracket => {
                    self.bump();
                    let inner = self.seq()?;
                    let close = self.expect(&Tok::RBracket, "to close `[`")?;
                    items.push(Item { kind: ItemKind::Push(inner), span: start..close.end });
                }
                Tok::Ident(name) => {
                    if self.is_rule_start() || self.at_percent_branch() {
                        break;
                    }
                    match name.as_str() {
                        "case" | "else" | "attr" | "const" => break,
                        "NIL" => {
                            let span = self.bump().span;
                            items.push(Item { kind: ItemKind::Nil, span });
                        }
                        _ => items.push(self.call_item()?),
                    }
                }
                _ => break,
            }
        }
        Ok(items)
    }

    fn args(&mut self) -> PResult<(Vec<Arg>, Span)> {
        let open = self.expect(&Tok::LParen, "")?;
        let mut args = Vec::new();
        if !self.at(&Tok::RParen) {
            loop {
                let kind = if self.eat(&Tok::Quote) {
                    SizeKind::Rel
                } else if self.eat(&Tok::Tilde) {
                    SizeKind::Float
                } else {
                    SizeKind::Abs
                };
                args.push(Arg { kind, expr: self.expr()? });
                if !self.eat(&Tok::Comma) {
                    break;
                }
            }
        }
        let close = self.expect(&Tok::RParen, "to close the argument list")?;
        Ok((args, open.start..close.end))
    }

    fn call_item(&mut self) -> PResult<Item> {
        let (name, name_span) = self.ident("an operation or successor")?;
        let (args, args_span) = if self.at(&Tok::LParen) { self.args()? } else { (Vec::new(), name_span.clone()) };
        let call_span = name_span.start..args_span.end.max(name_span.end);
        let Some(arity) = op_arity(&name) else {
            let mut exprs = Vec::new();
            for a in args {
                if a.kind != SizeKind::Abs {
                    return Err(Diag::new("relative and floating values are only allowed in operations", a.expr.span)
                        .expected("a plain expression"));
                }
                exprs.push(a.expr);
            }
            return Ok(Item {
                kind: ItemKind::Successor { name, args: exprs, target: Target::Unresolved },
                span: call_span,
            });
        };
        if !arity.contains(&args.len()) {
            let (lo, hi) = (arity.start(), arity.end());
            let want = if lo == hi { format!("{lo}") } else { format!("{lo} to {hi}") };
            return Err(Diag::new(
                format!("wrong argument count: `{name}` takes {want} argument(s), found {}", args.len()),
                call_span,
            )
            .expected(format!("{want} argument(s)")));
        }
        let abs = |a: &Arg, what: &str| -> PResult<Expr> {
            if a.kind == SizeKind::Abs {
                Ok(a.expr.clone())
            } else {
                Err(Diag::new(format!("`{name}` takes no relative or floating {what}"), a.expr.span.clone())
                    .expected("a plain expression"))
            }
        };
        let op = match name.as_str() {
            "extrude" => Op::Extrude(abs(&args[0], "height")?),
            "split" => {
                let axis = match word_arg(&args[0]).as_deref() {
                    Some("x") => Axis::X,
                    Some("y") => Axis::Y,
                    Some("z") => Axis::Z,
                    _ => return Err(Diag::new("bad split axis", args[0].expr.span.clone()).expected("`x`, `y` or `z`")),
                };
                self.expect(&Tok::LBrace, "after `split(...)`")?;
                let items = self.split_items()?;
                self.expect(&Tok::RBrace, "to close the split")?;
                Op::Split { axis, items }
            }
            "comp" => {
                if word_arg(&args[0]).as_deref() != Some("f") {
                    return Err(
                        Diag::new("unsupported component type", args[0].expr.span.clone()).expected("`f` (faces)")
                    );
                }
                self.expect(&Tok::LBrace, "after `comp(f)`")?;
                let mut parts = Vec::new();
                loop {
                    let (sel, sel_span) = self.ident("a component selector")?;
                    let Some(sel) = Selector::from_name(&sel) else {
                        return Err(Diag::new(format!("unknown selector `{sel}`"), sel_span)
                            .expected("front, back, left, right, top, bottom, side, vertical, horizontal or all"));
                    };
                    self.expect(&Tok::Colon, "after the selector")?;
                    parts.push((sel, self.seq()?));
                    if !self.eat(&Tok::Pipe) {
                        break;
                    }
                }
                self.expect(&Tok::RBrace, "to close the component split")?;
                Op::Comp { parts }
            }
            "offset" => {
                let distance = abs(&args[0], "distance")?;
                let parts = if self.eat(&Tok::LBrace) {
                    let mut parts = Vec::new();
                    loop {
                        let (sel, sel_span) = self.ident("`inside` or `border`")?;
                        let part = match sel.as_str() {
                            "inside" => OffsetPart::Inside,
                            "border" => OffsetPart::Border,
                            _ => {
                                return Err(Diag::new(format!("unknown offset selector `{sel}`"), sel_span)
                                    .expected("`inside` or `border`"))
                            }
                        };
                        self.expect(&Tok::Colon, "after the selector")?;
                        parts.push((part, self.seq()?));
                        if !self.eat(&Tok::Pipe) {
                            break;
                        }
                    }
                    self.expect(&Tok::RBrace, "to close the offset")?;
                    Some(parts)
                } else {
                    None
                };
                Op::Offset { distance, parts }
            }
            "roofGable" | "roofHip" | "roofShed" | "roofPyramid" => {
                let kind = match name.as_str() {
                    "roofGable" => RoofKind::Gable,
                    "roofHip" => RoofKind::Hip,
                    "roofShed" => RoofKind::Shed,
                    _ => RoofKind::Pyramid,
                };
                Op::Roof(kind, abs(&args[0], "angle")?)
            }
            "t" => Op::Translate([args[0].clone(), args[1].clone(), args[2].clone()]),
            "s" => {
                if let Some(a) = args.iter().find(|a| a.kind == SizeKind::Float) {
                    return Err(Diag::new("`s` takes no floating size", a.expr.span.clone())
                        .expected("an absolute or `'` relative size"));
                }
                Op::Scale([args[0].clone(), args[1].clone(), args[2].clone()])
            }
            "r" => Op::Rotate([abs(&args[0], "angle")?, abs(&args[1], "angle")?, abs(&args[2], "angle")?]),
            "center" => {
                let word = word_arg(&args[0]).unwrap_or_default();
                let mut axes = [false; 3];
                let valid = !word.is_empty()
                    && word.chars().all(|c| match c {
                        'x' => !std::mem::replace(&mut axes[0], true),
                        'y' => !std::mem::replace(&mut axes[1], true),
                        'z' => !std::mem::replace(&mut axes[2], true),
                        _ => false,
                    });
                if !valid {
                    return Err(Diag::new("bad axes for `center`", args[0].expr.span.clone())
                        .expected("a combination of x, y and z such as `xz`"));
                }
                Op::Center(axes)
            }
            "alignScopeToAxes" => {
                if let Some(a) = args.first() {
                    if word_arg(a).as_deref() != Some("y") {
                        return Err(
                            Diag::new("unsupported axis for `alignScopeToAxes`", a.expr.span.clone()).expected("`y`")
                        );
                    }
                }
                Op::AlignScopeToAxes
            }
            "i" => Op::Insert(abs(&args[0], "argument")?),
            "color" => {
                if args.len() == 1 {
                    Op::ColorHex(abs(&args[0], "argument")?)
                } else if args.len() == 3 {
                    Op::ColorRgb([
                        abs(&args[0], "component")?,
                        abs(&args[1], "component")?,
                        abs(&args[2], "component")?,
                    ])
                } else {
                    return Err(Diag::new(
                        format!("wrong argument count: `color` takes 1 or 3 arguments, found {}", args.len()),
                        call_span,
                    )
                    .expected("`color(\"#rrggbb\")` or `color(r, g, b)`"));
                }
            }
            _ => return Err(Diag::new(format!("unknown operation `{name}`"), call_span)),
        };
        Ok(Item { kind: ItemKind::Op(op), span: call_span })
    }

    fn split_items(&mut self) -> PResult<Vec<SplitItem>> {
        self.enter()?;
        let items = self.split_items_inner();
        self.depth -= 1;
        items
    }

    fn split_items_inner(&mut self) -> PResult<Vec<SplitItem>> {
        let mut items = Vec::new();
        loop {
            if self.at(&Tok::LBrace) {
                let open = self.bump().span;
                let inner = self.split_items()?;
                self.expect(&Tok::RBrace, "to close the repeat group")?;
                let star = self.expect(&Tok::Star, "after a repeat group `{ ... }`")?;
                if inner.iter().any(|i| matches!(i, SplitItem::Repeat(..))) {
                    return Err(
                        Diag::new("nested repeat groups", open.start..star.end).expected("one level of `{ ... }*`")
                    );
                }
                items.push(SplitItem::Repeat(inner, open.start..star.end));
            } else {
                let kind = if self.eat(&Tok::Quote) {
                    SizeKind::Rel
                } else if self.eat(&Tok::Tilde) {
                    SizeKind::Float
                } else {
                    SizeKind::Abs
                };
                let expr = self.expr()?;
                self.expect(&Tok::Colon, "after the split size")?;
                let body = self.seq()?;
                items.push(SplitItem::Part { size: Arg { kind, expr }, body });
            }
            if !self.eat(&Tok::Pipe) {
                break;
            }
        }
        Ok(items)
    }

    pub fn expr(&mut self) -> PResult<Expr> {
        self.binary(0)
    }

    fn binop(&self) -> Option<(BinOp, u8)> {
        Some(match self.peek() {
            Tok::OrOr => (BinOp::Or, 1),
            Tok::Ident(s) if s == "or" => (BinOp::Or, 1),
            Tok::AndAnd => (BinOp::And, 2),
            Tok::Ident(s) if s == "and" => (BinOp::And, 2),
            Tok::EqEq => (BinOp::Eq, 3),
            Tok::NotEq => (BinOp::Ne, 3),
            Tok::Lt => (BinOp::Lt, 3),
            Tok::Le => (BinOp::Le, 3),
            Tok::Gt => (BinOp::Gt, 3),
            Tok::Ge => (BinOp::Ge, 3),
            Tok::Plus => (BinOp::Add, 4),
            Tok::Minus => (BinOp::Sub, 4),
            Tok::Star => (BinOp::Mul, 5),
            Tok::Slash => (BinOp::Div, 5),
            Tok::Percent => (BinOp::Rem, 5),
            _ => return None,
        })
    }

    /// Precedence climbing; all binary operators are left-associative.
    fn binary(&mut self, min_prec: u8) -> PResult<Expr> {
        self.enter()?;
        let e = self.binary_inner(min_prec);
        self.depth -= 1;
        e
    }

    fn binary_inner(&mut self, min_prec: u8) -> PResult<Expr> {
        let mut lhs = self.unary()?;
        while let Some((op, prec)) = self.binop() {
            if prec <= min_prec {
                break;
            }
            self.bump();
            let rhs = self.binary(prec)?;
            let span = lhs.span.start..rhs.span.end;
            lhs = Expr { kind: ExprKind::Binary(op, Box::new(lhs), Box::new(rhs)), span };
        }
        Ok(lhs)
    }

    fn unary(&mut self) -> PResult<Expr> {
        let start = self.span().start;
        let op = match self.peek() {
            Tok::Minus => Some(UnOp::Neg),
            Tok::Bang => Some(UnOp::Not),
            Tok::Ident(s) if s == "not" => Some(UnOp::Not),
            _ => None,
        };
        match op {
            Some(op) => {
                self.bump();
                self.enter()?;
                let inner = self.unary();
                self.depth -= 1;
                let inner = inner?;
                let span = start..inner.span.end;
                Ok(Expr { kind: ExprKind::Unary(op, Box::new(inner)), span })
            }
            None => self.primary(),
        }
    }

    fn primary(&mut self) -> PResult<Expr> {
        let span = self.span();
        let kind = match self.peek().clone() {
            Tok::Num(n) => {
                self.bump();
                ExprKind::Lit(Lit::Num(n))
            }
            Tok::Str(s) => {
                self.bump();
                ExprKind::Lit(Lit::Str(s))
            }
            Tok::LParen => {
                self.bump();
                let inner = self.expr()?;
                let close = self.expect(&Tok::RParen, "to close `(`")?;
                return Ok(Expr { kind: inner.kind, span: span.start..close.end });
            }
            Tok::Ident(name)
                if !matches!(name.as_str(), "case" | "else" | "attr" | "const" | "NIL" | "and" | "or" | "not") =>
            {
                self.bump();
                match name.as_str() {
                    "true" => ExprKind::Lit(Lit::Bool(true)),
                    "false" => ExprKind::Lit(Lit::Bool(false)),
                    _ if self.at(&Tok::LParen) => {
                        self.bump();
                        let mut args = Vec::new();
                        if !self.at(&Tok::RParen) {
                            loop {
                                args.push(self.expr()?);
                                if !self.eat(&Tok::Comma) {
                                    break;
                                }
                            }
                        }
                        let close = self.expect(&Tok::RParen, "to close the function call")?;
                        return Ok(Expr { kind: ExprKind::Call(name, None, args), span: span.start..close.end });
                    }
                    _ => ExprKind::Name(name, Var::Unresolved),
                }
            }
            _ => return Err(self.error_here("expected an expression", "a number, string, name, function call or `(`")),
        };
        Ok(Expr { kind, span })
    }
}

/// Argument counts of the built-in operations; `None` for anything else (a successor).
pub fn op_arity(name: &str) -> Option<std::ops::RangeInclusive<usize>> {
    Some(match name {
        "extrude" | "split" | "comp" | "offset" | "roofGable" | "roofHip" | "roofShed" | "roofPyramid" | "center"
        | "i" => 1..=1,
        "t" | "r" | "s" => 3..=3,
        "alignScopeToAxes" => 0..=1,
        "color" => 1..=3,
        _ => return None,
    })
}

/// The bare word of an argument such as the `x` of `split(x)`.
fn word_arg(a: &Arg) -> Option<String> {
    match (&a.kind, &a.expr.kind) {
        (SizeKind::Abs, ExprKind::Name(n, _)) => Some(n.clone()),
        _ => None,
    }
}
