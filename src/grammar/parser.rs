//! Recursive-descent parser for CityEngine's CGA (the dialect in rules/README.md). Errors inside
//! one declaration or rule are reported and the parser skips to the next top-level item, so one
//! run reports several errors.

use super::ast::*;
use super::diag::Diag;
use super::lexer::{Tok, Token};

/// Stop collecting (and reporting) after this many errors: later ones are usually follow-ups.
pub const MAX_ERRORS: usize = 30;

/// Deepest nesting of expressions, brackets and blocks; deeper input is rejected rather than
/// risking the parser's (and the evaluator's) stack. Each binary operator of a chain counts as a
/// level too: `1+1+…` builds a tree one level deeper per operator, and evaluating, checking or
/// dropping that tree recurses once per level.
const MAX_NESTING: usize = 500;

type PResult<T> = Result<T, Diag>;

/// Parses a rule file; with `style`, the declarations, functions and rules of that style (and of
/// the styles it extends) replace the Default style's of the same name (see [`Parser::apply_style`]).
pub fn parse(tokens: &[Token], diags: &mut Vec<Diag>, style: Option<&str>) -> File {
    let mut p = Parser {
        toks: tokens,
        pos: 0,
        depth: 0,
        file: File::default(),
        pending_range: None,
        pending_start: None,
        pending_ui: UiInfo::default(),
        styles: Vec::new(),
        section: None,
        group: None,
        import_rules: Vec::new(),
    };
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
    let redefined = std::mem::take(&mut p.import_rules);
    p.file.rules.extend(redefined);
    if let Some(span) = p.pending_start.take() {
        diags
            .push(Diag::new("`@StartRule` is not followed by a rule", span).expected("a rule `NAME --> ...` after it"));
    }
    p.file.styles = p.styles.iter().map(|s| s.name.clone()).collect();
    if let Some(chosen) = style.and_then(|name| p.styles.iter().position(|s| s.name == name)) {
        p.apply_style(chosen);
    }
    p.file
}

/// What a `style Name [extends Base]` section defines: everything from it to the next `style`.
struct StyleSection {
    name: String,
    /// The style it extends; `None` for Default.
    base: Option<usize>,
    decls: Vec<AttrDecl>,
    funcs: Vec<FuncDecl>,
    rules: Vec<Rule>,
}

struct Parser<'a> {
    toks: &'a [Token],
    pos: usize,
    /// Current nesting depth (see `MAX_NESTING`).
    depth: usize,
    file: File,
    pending_range: Option<(RangeSpec, Span)>,
    pending_start: Option<Span>,
    pending_ui: UiInfo,
    /// The file's styles other than Default, in declaration order.
    styles: Vec<StyleSection>,
    /// Set after `style Name`: the index in `styles` of the section the items that follow join.
    section: Option<usize>,
    /// The last `@Group`: the group of the attributes that follow.
    group: Option<String>,
    /// Rules redefined inside imports' parentheses; they follow the file's own rules, so the
    /// first of those stays the start rule.
    import_rules: Vec<Rule>,
}

/// A positional or `key=value` argument of an annotation.
struct AnnotationArg {
    key: Option<String>,
    value: Lit,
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
            return Err(Diag::new("nested too deeply", self.span()).expected(format!(
                "at most {MAX_NESTING} levels of nesting (each bracket, block and operator of an expression is one)"
            )));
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

    fn eat_ident(&mut self, name: &str) -> bool {
        let here = self.at_ident(name);
        if here {
            self.bump();
        }
        here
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

    /// Records a note once per distinct message (the first place it applies).
    fn note(&mut self, message: String, span: Span) {
        if !self.file.notes.iter().any(|n| n.message == message) {
            self.file.notes.push(Diag::new(message, span));
        }
    }

    /// Skips to the next token that can start a top-level item.
    fn sync(&mut self) {
        self.depth = 0;
        self.bump();
        while !self.at(&Tok::Eof) {
            if self.at(&Tok::At) || self.at_top_keyword() || self.is_rule_start() || self.is_func_start() {
                return;
            }
            self.bump();
        }
    }

    fn at_top_keyword(&self) -> bool {
        ["attr", "const", "import", "style"].iter().any(|k| self.at_ident(k))
            || (self.at_ident("version") && matches!(self.peek_at(1), Tok::Str(_)))
    }

    /// The token after `Name` or `Name(...)` at the cursor, if the cursor is at a name.
    fn after_head(&self) -> Option<&Tok> {
        self.after_head_at(0)
    }

    /// The position of the `)` that closes the `(` at `open`, or `None` if a token of `stops` or
    /// the end comes first.
    fn closing_paren(&self, open: usize, stops: &[Tok]) -> Option<usize> {
        let mut depth = 0usize;
        for k in open.. {
            match self.peek_at(k) {
                Tok::LParen => depth += 1,
                Tok::RParen => {
                    depth -= 1;
                    if depth == 0 {
                        return Some(k);
                    }
                }
                Tok::Eof => return None,
                t if stops.contains(t) => return None,
                _ => {}
            }
        }
        None
    }

    /// The token at `k`, or after a `with ( ... )` block that starts there.
    fn after_with(&self, k: usize) -> &Tok {
        if !(matches!(self.peek_at(k), Tok::Ident(w) if w == "with") && matches!(self.peek_at(k + 1), Tok::LParen)) {
            return self.peek_at(k);
        }
        match self.closing_paren(k + 1, &[Tok::Arrow]) {
            Some(close) => self.peek_at(close + 1),
            None => self.peek_at(k),
        }
    }

    /// As `after_head`, for the name `offset` tokens after the cursor (a `with ( ... )` block
    /// after the head is skipped).
    fn after_head_at(&self, offset: usize) -> Option<&Tok> {
        if !matches!(self.peek_at(offset), Tok::Ident(_)) {
            return None;
        }
        match self.peek_at(offset + 1) {
            Tok::LParen => {
                let stops = [Tok::LBrace, Tok::RBrace, Tok::Colon, Tok::Arrow];
                self.closing_paren(offset + 1, &stops).map(|close| self.after_with(close + 1))
            }
            _ => Some(self.after_with(offset + 1)),
        }
    }

    /// Whether the tokens at the cursor are `Name -->` or `Name(params) -->`, or either after
    /// the `start` keyword.
    fn is_rule_start(&self) -> bool {
        matches!(self.after_head(), Some(Tok::Arrow)) || self.at_start_keyword() || self.at_extension_keyword()
    }

    /// Whether the cursor is at CGA's `start` keyword, which marks the rule after it as the
    /// start rule (`start Lot --> ...`) as `@StartRule` does.
    fn at_start_keyword(&self) -> bool {
        self.at_ident("start") && matches!(self.after_head_at(1), Some(Tok::Arrow))
    }

    /// Whether the cursor is at CGA's `extension` keyword: the rule after it is one an import
    /// may redefine (`import p : "f.cga" (Rule --> ...)`), as any rule may be here.
    fn at_extension_keyword(&self) -> bool {
        self.at_ident("extension") && matches!(self.after_head_at(1), Some(Tok::Arrow))
    }

    /// Whether the tokens at the cursor are `name =` or `name(params) =` (a user function).
    fn is_func_start(&self) -> bool {
        !matches!(self.peek(), Tok::Ident(s) if s == "attr" || s == "const")
            && matches!(self.after_head(), Some(Tok::Assign))
    }

    fn item(&mut self) -> PResult<()> {
        if self.at(&Tok::At) {
            return self.annotation();
        }
        if self.at_ident("version") && matches!(self.peek_at(1), Tok::Str(_)) {
            self.bump();
            self.bump();
            return Ok(());
        }
        if self.at_ident("import") {
            return self.import();
        }
        if self.at_ident("style") {
            return self.style_header();
        }
        if self.at_ident("attr") || self.at_ident("const") {
            return self.decl();
        }
        if self.is_rule_start() {
            return self.rule();
        }
        if self.is_func_start() {
            let (name, span) = self.ident("a function name")?;
            return self.func(name, span);
        }
        Err(self.error_here(
            "expected an attribute, constant, function, annotation, import or rule",
            "`attr`, `const`, `name = ...`, `@...`, `import` or `Name -->`",
        ))
    }

    /// `style Name` or `style Name extends Base`: the items that follow belong to style `Name`.
    /// CityEngine requires the base to be Default or a style declared before.
    fn style_header(&mut self) -> PResult<()> {
        self.bump();
        let (name, span) = self.ident("a style name")?;
        if name == "Default" || self.styles.iter().any(|s| s.name == name) {
            return Err(Diag::new(format!("style `{name}` is defined twice"), span).expected("a new style name"));
        }
        let base = if self.at_ident("extends") {
            self.bump();
            let (base, base_span) = self.ident("the name of the style it extends")?;
            match self.styles.iter().position(|s| s.name == base) {
                Some(i) => Some(i),
                None if base == "Default" => None,
                None => {
                    return Err(Diag::new(
                        format!("style `{name}` extends `{base}`, which is not defined before it"),
                        base_span,
                    )
                    .expected("`Default` or a style defined earlier in the file"))
                }
            }
        } else {
            None
        };
        self.section = Some(self.styles.len());
        self.styles.push(StyleSection { name, base, decls: Vec::new(), funcs: Vec::new(), rules: Vec::new() });
        Ok(())
    }

    /// Applies style `chosen`: from the Default style outwards along its `extends` chain, each
    /// style's attribute or constant replaces the one of the same name, its function or rule the
    /// one of the same name and parameter count (in place, so the start rule and declaration
    /// order stay); what the base does not define is added. A redefined attribute keeps the
    /// base's `@Range` and inspector annotations when it has none of its own.
    fn apply_style(&mut self, chosen: usize) {
        let mut chain = vec![chosen];
        let mut next = self.styles[chosen].base;
        while let Some(base) = next {
            chain.push(base);
            next = self.styles[base].base;
        }
        for i in chain.into_iter().rev() {
            let section = &mut self.styles[i];
            for mut decl in std::mem::take(&mut section.decls) {
                match self.file.decls.iter_mut().find(|d| d.name == decl.name) {
                    Some(old) => {
                        if decl.range.is_none() {
                            decl.range = old.range.take();
                        }
                        if decl.ui == UiInfo::default() {
                            decl.ui = std::mem::take(&mut old.ui);
                        }
                        *old = decl;
                    }
                    None => self.file.decls.push(decl),
                }
            }
            for func in std::mem::take(&mut section.funcs) {
                match self.file.funcs.iter_mut().find(|f| f.name == func.name && f.params.len() == func.params.len()) {
                    Some(old) => *old = func,
                    None => self.file.funcs.push(func),
                }
            }
            for rule in std::mem::take(&mut section.rules) {
                match self.file.rules.iter_mut().find(|r| r.name == rule.name && r.params.len() == rule.params.len()) {
                    Some(old) => *old = rule,
                    None => self.file.rules.push(rule),
                }
            }
        }
    }

    fn import(&mut self) -> PResult<()> {
        let kw = self.bump().span;
        let prefix = if matches!(self.peek(), Tok::Ident(_)) {
            let (name, _) = self.ident("an import prefix")?;
            if self.at(&Tok::LParen) {
                // `import P (style, ...) : "f.cga"`: the styles to import; models use Default.
                self.params()?;
            }
            self.expect(&Tok::Colon, "after the import prefix")?;
            Some(name)
        } else {
            None
        };
        let Tok::Str(path) = self.peek().clone() else {
            return Err(self.error_here("expected the imported file as a string", "\"path/file.cga\""));
        };
        let end = self.bump().span.end;
        let mut attrs = None;
        if self.eat(&Tok::LParen) {
            // `(a, b = expr)`: `a` keeps its own value, `b` takes `expr`; `()` protects all.
            let mut list = Vec::new();
            while !self.at(&Tok::RParen) {
                if self.is_rule_start() {
                    // `(Rule(params) --> ...)`: the importing file redefines the imported file's
                    // (extension) rule, as `prefix.Rule --> ...` does.
                    self.import_rule(prefix.as_deref())?;
                    if !self.eat(&Tok::Comma) {
                        break;
                    }
                    continue;
                }
                let (name, _) = self.ident("an attribute of the imported file")?;
                let value = if self.eat(&Tok::Assign) { Some(self.expr()?) } else { None };
                list.push((name, value));
                if !self.eat(&Tok::Comma) {
                    break;
                }
            }
            self.expect(&Tok::RParen, "to close the import's attribute list")?;
            attrs = Some(list);
        }
        self.pending_ui = UiInfo::default();
        if self.section.is_some() {
            self.note(
                "an `import` inside a style section is skipped: imports belong to the Default style".into(),
                kw.start..end,
            );
        } else {
            self.file.imports.push(Import { prefix, path, attrs, span: kw.start..end });
        }
        Ok(())
    }

    /// A rule redefined inside an import's parentheses: it joins the importing file's rules as
    /// `prefix.Name`.
    fn import_rule(&mut self, prefix: Option<&str>) -> PResult<()> {
        self.eat_ident("extension");
        let (name, span) = self.ident("a rule name")?;
        let params = self.params()?;
        let locals = self.locals()?;
        self.expect(&Tok::Arrow, &format!("after rule `{name}`"))?;
        let body = self.branch_body()?;
        let name = match prefix {
            Some(p) => format!("{p}.{name}"),
            None => name,
        };
        if self.section.is_none() {
            self.import_rules.push(Rule { name, params, locals, body, span, unit: 0 });
        }
        Ok(())
    }

    fn annotation_args(&mut self) -> PResult<(Vec<AnnotationArg>, Span)> {
        let open = self.span();
        let mut args = Vec::new();
        if !self.eat(&Tok::LParen) {
            return Ok((args, open.start..open.start));
        }
        if !self.at(&Tok::RParen) {
            loop {
                let key = if matches!(self.peek(), Tok::Ident(_)) && matches!(self.peek_at(1), Tok::Assign) {
                    let (k, _) = self.ident("a key")?;
                    self.bump();
                    Some(k)
                } else {
                    None
                };
                let value = match self.peek().clone() {
                    Tok::Ident(s) if s != "true" && s != "false" => {
                        self.bump();
                        Lit::Str(std::sync::Arc::from(s))
                    }
                    _ => self.literal()?,
                };
                args.push(AnnotationArg { key, value });
                if !self.eat(&Tok::Comma) {
                    break;
                }
            }
        }
        let close = self.expect(&Tok::RParen, "to close the annotation's arguments")?;
        Ok((args, open.start..close.end))
    }

    fn annotation(&mut self) -> PResult<()> {
        let at = self.bump().span;
        let (name, name_span) = self.ident("an annotation name")?;
        if INSPECTOR_HINTS.contains(&name.as_str()) {
            // How the inspector edits or shows a value: nothing of a model; its arguments may be
            // anything the inspector reads (`@Handle(shape=Curb^4, axis=x)`).
            if self.at(&Tok::LParen) {
                self.skip_parens()?;
            }
            return Ok(());
        }
        let (args, args_span) = self.annotation_args()?;
        let span = at.start..args_span.end.max(name_span.end);
        let positional: Vec<Lit> = args.iter().filter(|a| a.key.is_none()).map(|a| a.value.clone()).collect();
        let keyed = |key: &str| args.iter().find(|a| a.key.as_deref() == Some(key)).map(|a| a.value.clone());
        match name.as_str() {
            "Range" | "Enum" => {
                let spec = match (keyed("min"), keyed("max")) {
                    (Some(Lit::Num(a)), Some(Lit::Num(b))) => Some([Lit::Num(a), Lit::Num(b)].to_vec()),
                    (None, None) => None,
                    _ => {
                        return Err(Diag::new(format!("`@{name}` needs both `min` and `max` as numbers"), span)
                            .expected("`@Range(min=1, max=10)`"))
                    }
                };
                let is_enum = name == "Enum";
                // Older files name their values (`@Range(LOD0=0, LOD1=1)`): the values count.
                let options = ["min", "max", "stepsize", "restricted", "valuesAttr", "displayNames"];
                let named: Vec<Lit> = args
                    .iter()
                    .filter(|a| a.key.as_deref().is_some_and(|k| !options.contains(&k)))
                    .map(|a| a.value.clone())
                    .collect();
                let by_name = positional.is_empty() && !named.is_empty();
                let is_enum = is_enum || by_name;
                let lits = spec.unwrap_or(if by_name { named } else { positional });
                if lits.is_empty() {
                    if keyed("valuesAttr").is_some() {
                        self.note(
                            format!("`@{name}(valuesAttr=...)` is not sampled: its values come from an attribute"),
                            span,
                        );
                        return Ok(());
                    }
                    // An inspector hint without values: CityEngine's compiler accepts it.
                    self.note(format!("`@{name}` lists no values: the attribute is not sampled"), span);
                    return Ok(());
                }
                let spec = match lits.as_slice() {
                    [Lit::Num(a), Lit::Num(b)] if !is_enum => {
                        if a > b {
                            return Err(Diag::new(
                                format!("`@Range({a}, {b})` has its minimum above its maximum"),
                                span,
                            )
                            .expected("`@Range(min, max)` with min <= max"));
                        }
                        RangeSpec::Numeric(*a, *b)
                    }
                    many => {
                        let first = std::mem::discriminant(&many[0]);
                        if many.iter().any(|l| std::mem::discriminant(l) != first) {
                            return Err(Diag::new(format!("`@{name}` mixes values of different types"), span)
                                .expected("two numbers (a numeric range) or values of one type (an enumeration)"));
                        }
                        RangeSpec::Values(many.to_vec())
                    }
                };
                self.pending_range = Some((spec, span));
            }
            "StartShape" => {
                for a in &args {
                    match &a.value {
                        Lit::Str(shape) => self.file.start_shapes.push((shape.to_string(), args_span.clone())),
                        _ => {
                            return Err(Diag::new("expected a start shape name", args_span)
                                .expected("`@StartShape(RectM, ...)`"))
                        }
                    }
                }
            }
            "StartRule" => self.pending_start = Some(span),
            "Hidden" => self.pending_ui.hidden = true,
            "Group" => {
                if let Some(Lit::Str(g)) = positional.first() {
                    self.pending_ui.group = Some(g.to_string());
                    self.group = Some(g.to_string());
                }
            }
            "Order" => {
                if let Some(Lit::Num(n)) = positional.first() {
                    self.pending_ui.order = Some(*n);
                }
            }
            "Description" => {
                if let Some(Lit::Str(d)) = positional.first() {
                    self.pending_ui.description = Some(d.to_string());
                }
            }
            _ => self.note(format!("unknown annotation `@{name}` is ignored"), span),
        }
        Ok(())
    }

    fn literal(&mut self) -> PResult<Lit> {
        let negative = self.eat(&Tok::Minus);
        let lit = match self.peek().clone() {
            Tok::Num(n) => Lit::Num(if negative { -n } else { n }),
            Tok::Str(s) if !negative => Lit::Str(std::sync::Arc::from(s)),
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
        if self.at(&Tok::LParen) {
            // `const f(x) = ...`: a function whose results CityEngine caches; the value is the same.
            // `attr f(x) = ...`: an attribute with a parameter, which CGA compilers before 1.13
            // accepted (later ones reject it); evaluated as the function it reads as.
            if !is_const {
                self.note(
                    format!(
                        "attribute `{name}` takes parameters (CGA before 2019): evaluated as a function, not sampled"
                    ),
                    name_span.clone(),
                );
            }
            return self.func(name, name_span);
        }
        let locals = self.locals()?;
        self.expect(&Tok::Assign, &format!("after `{name}`"))?;
        let value = with_locals(locals, self.expr()?);
        let mut range = self.pending_range.take();
        if let (true, Some((_, span))) = (is_const, &range) {
            // CityEngine's compiler accepts it: the inspector shows no constants.
            self.note("`@Range` on a `const` is ignored: constants are not sampled".to_owned(), span.clone());
            range = None;
        }
        let mut ui = std::mem::take(&mut self.pending_ui);
        if !is_const && ui.group.is_none() {
            // As in CityEngine's inspector, a `@Group` holds for the attributes after it.
            ui.group = self.group.clone();
        }
        let (decls, funcs) = match self.section {
            Some(i) => {
                let section = &mut self.styles[i];
                (&mut section.decls, &mut section.funcs)
            }
            None => (&mut self.file.decls, &mut self.file.funcs),
        };
        if let ExprKind::Unsupported(_) = value.kind {
            // Evaluated only where read, as a function: a file that never reads it derives.
            let span = name_span.start..value.span.end;
            funcs.push(FuncDecl { name, params: Vec::new(), body: value, span, unit: 0 });
        } else {
            decls.push(AttrDecl { name, value, range, is_const, ui, span: name_span, unit: 0 });
        }
        Ok(())
    }

    /// `with ( x := expr  y := expr ... )` (separated by nothing, `;` or `,`), if the cursor is
    /// at one.
    fn locals(&mut self) -> PResult<Vec<(String, Expr)>> {
        let mut locals = Vec::new();
        if !(self.at_ident("with") && matches!(self.peek_at(1), Tok::LParen)) {
            return Ok(locals);
        }
        self.bump();
        self.bump();
        while !self.at(&Tok::RParen) {
            let (name, _) = self.ident("a local variable name")?;
            self.expect(&Tok::Colon, "in `name := value`")?;
            self.expect(&Tok::Assign, "in `name := value`")?;
            locals.push((name, self.expr()?));
            while self.eat(&Tok::Semicolon) || self.eat(&Tok::Comma) {}
        }
        self.expect(&Tok::RParen, "to close `with (`")?;
        Ok(locals)
    }

    fn params(&mut self) -> PResult<Vec<String>> {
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
        Ok(params)
    }

    fn func(&mut self, name: String, span: Span) -> PResult<()> {
        let params = self.params()?;
        let locals = self.locals()?;
        self.expect(&Tok::Assign, &format!("after function `{name}`"))?;
        let body = with_locals(locals, self.expr()?);
        if let Some((_, s)) = self.pending_range.take() {
            // Esri's complete street lanes annotate functions so: CityEngine's compiler ignores it.
            self.note(format!("`@Range` before function `{name}` is ignored: only attributes are sampled"), s);
        }
        self.pending_ui = UiInfo::default();
        let func = FuncDecl { name, params, body, span, unit: 0 };
        match self.section {
            Some(i) => self.styles[i].funcs.push(func),
            None => self.file.funcs.push(func),
        }
        Ok(())
    }

    fn rule(&mut self) -> PResult<()> {
        if self.at_start_keyword() {
            let kw = self.bump().span;
            self.pending_start.get_or_insert(kw);
        } else if self.at_extension_keyword() {
            self.bump();
        }
        let (name, span) = self.ident("a rule name")?;
        let params = self.params()?;
        let locals = self.locals()?;
        self.expect(&Tok::Arrow, &format!("after rule `{name}`"))?;
        let body = self.body()?;
        if self.pending_range.is_some() {
            let (_, s) = self.pending_range.take().expect("checked above");
            return Err(Diag::new("`@Range` is followed by a rule, not an attribute", s)
                .expected("`attr NAME = VALUE` after it"));
        }
        self.pending_ui = UiInfo::default();
        if let Some(i) = self.section {
            // A style redefines rules in place; the Default style's start rule stays the start.
            self.pending_start = None;
            self.styles[i].rules.push(Rule { name, params, locals, body, span, unit: 0 });
            return Ok(());
        }
        if let Some(s) = self.pending_start.take() {
            // CityEngine offers every `@StartRule` rule as a start rule; the first is the default
            // here (`--start-rule` picks another).
            match self.file.start_rule {
                Some(_) => self
                    .note(format!("`@StartRule` on `{name}` as well: the first start rule is the default model's"), s),
                None => self.file.start_rule = Some(self.file.rules.len()),
            }
        }
        self.file.rules.push(Rule { name, params, locals, body, span, unit: 0 });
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
            _ if self.at_top_keyword() || self.is_rule_start() || self.is_func_start() => Ok(body),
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
                    let inner = if self.at_ident("case") || self.at_percent_branch() {
                        let choice_start = self.span().start;
                        let body = self.branch_body()?;
                        vec![Item { kind: ItemKind::Choice(Box::new(body)), span: choice_start..self.span().start }]
                    } else {
                        self.seq()?
                    };
                    let close = self.expect(&Tok::RBracket, "to close `[`")?;
                    items.push(Item { kind: ItemKind::Push(inner), span: start..close.end });
                }
                Tok::Ident(name) => {
                    if self.is_rule_start() || self.at_percent_branch() || self.is_func_start() || self.at_top_keyword()
                    {
                        break;
                    }
                    match name.as_str() {
                        "case" | "else" => break,
                        "NIL" => {
                            let mut span = self.bump().span;
                            // `NIL.`, as a leaf is written: CityEngine's compiler takes it as NIL.
                            if self.at(&Tok::Dot) {
                                span.end = self.bump().span.end;
                            }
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
        // `r.` or `split.` without arguments is a leaf named like an operation, not the operation.
        let leaf_named_like_op = args_span == name_span && self.at(&Tok::Dot);
        let (lo, hi) = match operation(&name).filter(|_| !leaf_named_like_op) {
            Some((_, Treatment::Parsed(lo, hi))) => (lo, hi),
            Some((label, Treatment::Ignored(kind))) => {
                self.note(kind.note(&name), call_span.clone());
                return Ok(Item { kind: ItemKind::Op(Box::new(Op::Ignored(label))), span: call_span });
            }
            Some((_, Treatment::Unsupported)) => {
                let message = format!("`{name}` is a CGA operation this engine does not implement");
                return self.unsupported(message, call_span);
            }
            None => {
                let mut exprs = Vec::new();
                for a in args {
                    if a.kind != SizeKind::Abs {
                        return Err(Diag::new(
                            "relative and floating values are only allowed in operations",
                            a.expr.span,
                        )
                        .expected("a plain expression"));
                    }
                    exprs.push(a.expr);
                }
                // `Name.` marks a leaf: the shape is emitted as terminal `Name`, whatever rules exist.
                let (target, span) = if self.at(&Tok::Dot) {
                    let dot = self.bump().span;
                    (Target::Terminal, call_span.start..dot.end)
                } else {
                    (Target::Unresolved, call_span)
                };
                return Ok(Item { kind: ItemKind::Successor { name, args: exprs, target }, span });
            }
        };
        if !(lo..=hi).contains(&args.len()) {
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
        let abs_all = |args: &[Arg], what: &str| -> PResult<Vec<Expr>> { args.iter().map(|a| abs(a, what)).collect() };
        let three = |v: Vec<Expr>| -> [Expr; 3] {
            let mut it = v.into_iter();
            [it.next().expect("3 args"), it.next().expect("3 args"), it.next().expect("3 args")]
        };
        let op = match name.as_str() {
            "extrude" => match args.len() {
                1 => Op::Extrude(ExtrudeAxis::Normal, abs(&args[0], "height")?),
                _ => {
                    let axis = match word_arg(&args[0]).as_deref() {
                        Some("world.x") => ExtrudeAxis::World(Axis::X),
                        Some("world.y" | "world.up") => ExtrudeAxis::World(Axis::Y),
                        Some("world.up.flatTop") => {
                            self.note(
                                "`extrude(world.up.flatTop, h)` extrudes along world y without flattening the top"
                                    .to_owned(),
                                call_span.clone(),
                            );
                            ExtrudeAxis::World(Axis::Y)
                        }
                        Some("world.z") => ExtrudeAxis::World(Axis::Z),
                        // Older CityEngine versions name the world axes without `world.`.
                        Some("x") => ExtrudeAxis::World(Axis::X),
                        Some("y") => ExtrudeAxis::World(Axis::Y),
                        Some("z") => ExtrudeAxis::World(Axis::Z),
                        Some("face.normal" | "vertex.normal" | "vertex.normal.withoutComponent") => ExtrudeAxis::Normal,
                        _ => {
                            return Err(Diag::new("bad extrusion axis", args[0].expr.span.clone())
                                .expected("world.x, world.y, world.z, world.up or face.normal"))
                        }
                    };
                    Op::Extrude(axis, abs(&args[1], "height")?)
                }
            },
            "split" | "splitArea" => {
                let area = name == "splitArea";
                let word = word_arg(&args[0]);
                let uv = matches!(word.as_deref(), Some("u" | "v")) && !area;
                let axis = match word.as_deref() {
                    Some("x") => SplitAxis::Scope(Axis::X),
                    Some("y") => SplitAxis::Scope(Axis::Y),
                    Some("z") => SplitAxis::Scope(Axis::Z),
                    Some(d @ ("u" | "v")) if uv => {
                        let normalized = match args.get(1).and_then(word_arg).as_deref() {
                            Some("uvSpace") | None => true,
                            Some("unitSpace") => false,
                            _ => {
                                return Err(Diag::new("bad texture-space split mode", args[1].expr.span.clone())
                                    .expected("`uvSpace` or `unitSpace`"))
                            }
                        };
                        self.note(
                            "`split(u|v)` cuts along the shape's in-plane scope axes, its UVs taken as its scope \
                             extent mapped to [0, 1] (`setupProjection` and UV sets are not followed)"
                                .to_owned(),
                            call_span.clone(),
                        );
                        SplitAxis::Uv { v: d == "v", normalized }
                    }
                    _ => {
                        let expected = if area { "`x`, `y` or `z`" } else { "`x`, `y`, `z`, `u` or `v`" };
                        return Err(Diag::new("bad split axis", args[0].expr.span.clone()).expected(expected));
                    }
                };
                // A texture-space split's mode and UV set were read above.
                for a in args.iter().skip(if uv { 3 } else { 1 }) {
                    match word_arg(a).as_deref() {
                        Some("unitSpace" | "adjust") => {}
                        Some("noAdjust") => self.note(
                            "`split(..., noAdjust)` is read as `adjust`: every part's scope fits its geometry"
                                .to_owned(),
                            a.expr.span.clone(),
                        ),
                        _ => {
                            return Err(Diag::new("bad split option", a.expr.span.clone())
                                .expected("`unitSpace`, `adjust` or `noAdjust`"))
                        }
                    }
                }
                Op::Split { axis, area, items: self.split_pattern(&name, false)? }
            }
            "splitAndSetbackPerimeter" => {
                if args[0].kind == SizeKind::Float {
                    return Err(Diag::new("the split offset is absolute or `'` relative", args[0].expr.span.clone())
                        .expected("an absolute or `'` relative offset"));
                }
                let edges =
                    match &args[1..] {
                        [] => None,
                        [first, mask] => Some((abs(first, "edge index")?, abs(mask, "edge mask")?)),
                        _ => return Err(Diag::new(
                            "`splitAndSetbackPerimeter` takes an offset, or an offset, a first edge and an edge mask",
                            call_span,
                        )
                        .expected("1 or 3 arguments")),
                    };
                let items = self.split_pattern(&name, true)?;
                self.expect(&Tok::LBrace, "before the remainder's part")?;
                let (word, word_span) = self.ident("`remainder`")?;
                if word != "remainder" {
                    return Err(
                        Diag::new(format!("unknown `{name}` selector `{word}`"), word_span).expected("`remainder`")
                    );
                }
                self.part_separator()?;
                let remainder = self.seq()?;
                self.expect(&Tok::RBrace, "to close the remainder's part")?;
                Op::SplitPerimeter { offset: args[0].clone(), edges, items, remainder }
            }
            "insertAlongUV" => {
                // The uv set selects texture coordinates, which are the scope extent here; the
                // height direction and alignment are checked for their words.
                abs(&args[0], "uv set")?;
                for (i, words) in [(3, ["scope.y", "vertex.normal"]), (4, ["alignPosition", "keepPosition"])] {
                    if let Some(a) = args.get(i) {
                        if !word_arg(a).is_some_and(|w| words.contains(&w.as_str())) {
                            return Err(Diag::new("bad argument for `insertAlongUV`", a.expr.span.clone())
                                .expected(format!("`{}` or `{}`", words[0], words[1])));
                        }
                    }
                }
                Op::InsertAlongUv { path: abs(&args[1], "file path")?, height: abs(&args[2], "height")? }
            }
            "modify" => {
                let kind = match word_arg(&args[0]).as_deref() {
                    Some("f") => CompFnKind::Faces,
                    Some("e") => CompFnKind::Edges,
                    Some("fe") => CompFnKind::FaceEdges,
                    Some("v") => CompFnKind::Vertices,
                    _ => {
                        return Err(Diag::new("bad component type for `modify`", args[0].expr.span.clone())
                            .expected("`f` (faces), `e` (edges), `fe` (face edges) or `v` (vertices)"))
                    }
                };
                Op::Modify { kind, parts: self.comp_parts(false)? }
            }
            "comp" => {
                let kind = word_arg(&args[0]);
                match kind.as_deref() {
                    Some("f") => Op::Comp { kind: CompFnKind::Faces, parts: self.comp_parts(false)? },
                    Some("e") => Op::Comp { kind: CompFnKind::Edges, parts: self.comp_parts(false)? },
                    Some("fe") => Op::Comp { kind: CompFnKind::FaceEdges, parts: self.comp_parts(false)? },
                    Some("v") => Op::Comp { kind: CompFnKind::Vertices, parts: self.comp_parts(false)? },
                    Some(k @ ("fv" | "g" | "m" | "h")) => {
                        let what = match k {
                            "fv" => "face vertices",
                            "g" => "groups",
                            "m" => "materials",
                            _ => "holes",
                        };
                        let message = format!(
                            "`comp({k})` ({what}) is a CGA operation this engine does not support: it splits into faces, edges, face edges and vertices only"
                        );
                        return self.unsupported(message, call_span);
                    }
                    _ => {
                        return Err(Diag::new("unsupported component type", args[0].expr.span.clone())
                            .expected("`f` (faces), `e` (edges) or `v` (vertices)"))
                    }
                }
            }
            "innerRect" => Op::InnerRect { edge: false, parts: None },
            // The second argument, a uv set, only matters to uv selectors, which need textures.
            "setback" => Op::Setback { distance: abs(&args[0], "distance")?, parts: self.comp_parts(true)? },
            "setbackToArea" => Op::SetbackToArea {
                area: abs(&args[0], "area")?,
                bounds: abs_all(&args[1..], "argument")?,
                parts: self.comp_parts(true)?,
            },
            // Esri's shortcut for `setback(comp(fe) { all : distance })`: the distance is
            // evaluated on each face edge.
            "setbackPerEdge" => {
                let d = abs(&args[0], "distance")?;
                let span = d.span.clone();
                let per_edge =
                    vec![CompFnPart { sel: CompSel::Sel(Selector::All), name: "all".into(), value: d, combine: false }];
                let distance = Expr { kind: ExprKind::CompFn(CompFnKind::FaceEdges, per_edge), span };
                Op::Setback { distance, parts: self.comp_parts(true)? }
            }
            "shapeL" | "shapeU" | "shapeO" => self.shape_lu_o(&name, abs_all(&args, "width")?, call_span.clone())?,
            "innerRectangle" => {
                let edge = match word_arg(&args[0]).as_deref() {
                    Some("scope") => false,
                    Some("edge") => true,
                    _ => {
                        return Err(Diag::new("bad alignment for `innerRectangle`", args[0].expr.span.clone())
                            .expected("`scope` or `edge`"))
                    }
                };
                self.expect(&Tok::LBrace, "after `innerRectangle(...)`")?;
                let mut parts = Vec::new();
                loop {
                    let (sel, sel_span) = self.ident("`shape` or `remainder`")?;
                    let remainder = match sel.as_str() {
                        "shape" => false,
                        "remainder" => true,
                        _ => {
                            return Err(Diag::new(format!("unknown innerRectangle selector `{sel}`"), sel_span)
                                .expected("`shape` or `remainder`"))
                        }
                    };
                    let combine = self.eat(&Tok::Assign);
                    if !combine {
                        self.expect(&Tok::Colon, "after the selector")?;
                    }
                    parts.push(InnerPart { remainder, combine, body: self.seq()? });
                    if !self.eat(&Tok::Pipe) {
                        break;
                    }
                }
                self.expect(&Tok::RBrace, "to close `innerRectangle`")?;
                Op::InnerRect { edge, parts: Some(parts) }
            }
            "offset" => {
                let distance = abs(&args[0], "distance")?;
                let keep = match args.get(1).map(word_arg) {
                    None => None,
                    Some(w) => match w.as_deref() {
                        Some("inside") => Some(OffsetPart::Inside),
                        Some("border") => Some(OffsetPart::Border),
                        Some("all") => None,
                        _ => {
                            return Err(Diag::new("bad offset selector", args[1].expr.span.clone())
                                .expected("`inside`, `border` or `all`"))
                        }
                    },
                };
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
                        self.part_separator()?;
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
                Op::Offset { distance, keep, parts }
            }
            "roofGable" | "roofHip" | "roofShed" | "roofPyramid" | "roofRidge" => {
                let kind = match name.as_str() {
                    "roofGable" => RoofKind::Gable,
                    "roofHip" => RoofKind::Hip,
                    "roofShed" => RoofKind::Shed,
                    "roofRidge" => RoofKind::Ridge,
                    _ => RoofKind::Pyramid,
                };
                let mode = word_arg(&args[0]).filter(|w| w == "byAngle" || w == "byHeight");
                if kind == RoofKind::Ridge && mode.is_none() {
                    return Err(Diag::new("`roofRidge` needs its kind of slope first", args[0].expr.span.clone())
                        .expected("`byAngle` or `byHeight`"));
                }
                let rest = if mode.is_some() { &args[1..] } else { &args[..] };
                let by_height = mode.as_deref() == Some("byHeight");
                let Some(first) = rest.first() else {
                    let what = if by_height { "a height" } else { "an angle" };
                    return Err(Diag::new(format!("`{name}` needs {what}"), call_span).expected(what));
                };
                Op::Roof {
                    kind,
                    by_height,
                    slope: abs(first, if by_height { "height" } else { "angle" })?,
                    rest: abs_all(&rest[1..], "argument")?,
                }
            }
            "t" => {
                let [x, y, z] = [args[0].clone(), args[1].clone(), args[2].clone()];
                Op::Translate { abs: false, frame: Frame::Scope, args: [x, y, z] }
            }
            "translate" | "rotate" => {
                let abs_mode = match word_arg(&args[0]).as_deref() {
                    Some("rel") => false,
                    Some("abs") => true,
                    _ => return Err(Diag::new("bad mode", args[0].expr.span.clone()).expected("`rel` or `abs`")),
                };
                let frame = match word_arg(&args[1]).as_deref() {
                    Some("scope") => Frame::Scope,
                    Some("pivot") => Frame::Pivot,
                    // The initial shape's frame is the world's (see the differences below).
                    Some("world" | "object") => Frame::World,
                    _ => {
                        return Err(Diag::new("bad coordinate system", args[1].expr.span.clone())
                            .expected("`scope`, `pivot`, `object` or `world`"))
                    }
                };
                if name == "translate" {
                    Op::Translate { abs: abs_mode, frame, args: [args[2].clone(), args[3].clone(), args[4].clone()] }
                } else {
                    let angles = three(abs_all(&args[2..], "angle")?);
                    Op::Rotate { abs: abs_mode, frame, pivot: Pivot::ScopeOrigin, args: angles }
                }
            }
            "s" => {
                if let Some(a) = args.iter().find(|a| a.kind == SizeKind::Float) {
                    return Err(Diag::new("`s` takes no floating size", a.expr.span.clone())
                        .expected("an absolute or `'` relative size"));
                }
                Op::Scale([args[0].clone(), args[1].clone(), args[2].clone()])
            }
            "r" => {
                let (pivot, angles) = if args.len() == 4 {
                    let pivot = match word_arg(&args[0]).as_deref() {
                        Some("scopeOrigin") => Pivot::ScopeOrigin,
                        Some("scopeCenter") => Pivot::ScopeCenter,
                        _ => {
                            return Err(Diag::new("bad rotation centre", args[0].expr.span.clone())
                                .expected("`scopeOrigin` or `scopeCenter`"))
                        }
                    };
                    (pivot, &args[1..])
                } else {
                    (Pivot::ScopeOrigin, &args[..])
                };
                Op::Rotate { abs: false, frame: Frame::Scope, pivot, args: three(abs_all(angles, "angle")?) }
            }
            "rotateScope" => Op::RotateScope(three(abs_all(&args, "angle")?)),
            "mirror" => Op::Mirror(three(abs_all(&args, "flag")?)),
            "mirrorScope" => Op::MirrorScope(three(abs_all(&args, "flag")?)),
            "setPivot" => {
                let map = match word_arg(&args[0]).as_deref() {
                    Some("xyz") => [0, 1, 2],
                    Some("yzx") => [2, 0, 1],
                    Some("zxy") => [1, 2, 0],
                    _ => {
                        return Err(Diag::new("bad axis map for `setPivot`", args[0].expr.span.clone())
                            .expected("`xyz`, `yzx` or `zxy`"))
                    }
                };
                Op::SetPivot { map, corner: abs(&args[1], "corner index")? }
            }
            "taper" => Op::Taper(abs(&args[0], "height")?),
            "rectify" => Op::Rectify(abs(&args[0], "angle")?),
            "reduceGeometry" => Op::ReduceGeometry(abs(&args[0], "tolerance")?),
            "alignScopeToGeometryBBox" => {
                let axis = |c: char| match c {
                    'x' => Some(Axis::X),
                    'y' => Some(Axis::Y),
                    'z' => Some(Axis::Z),
                    _ => None,
                };
                let word = word_arg(&args[0]).unwrap_or_default();
                let pair: Vec<Option<Axis>> = word.chars().map(axis).collect();
                match pair.as_slice() {
                    [Some(a), Some(b)] if a != b => Op::AlignScopeToBBox(*a, *b),
                    _ => {
                        return Err(Diag::new("bad axes for `alignScopeToGeometryBBox`", args[0].expr.span.clone())
                            .expected("`xz`, `zx`, `xy`, `yx`, `yz` or `zy`"))
                    }
                }
            }
            "envelope" => {
                // Files before CityEngine 2013 give no direction: `envelope(maxHeight, base,
                // angle, ...)` builds along the world's up axis.
                let directed = matches!(word_arg(&args[0]).as_deref(), Some("world.up" | "normal"));
                if !directed && args.len() % 2 == 0 {
                    return Err(Diag::new("bad envelope direction", args[0].expr.span.clone())
                        .expected("`world.up` or `normal`"));
                }
                if directed && args.len() % 2 != 0 {
                    return Err(Diag::new("`envelope` takes its base heights and angles in pairs", call_span)
                        .expected("envelope(direction, maxHeight, base, angle, ...)"));
                }
                let rest = abs_all(&args[usize::from(directed)..], "value")?;
                let sides = rest[1..].chunks(2).map(|c| (c[0].clone(), c[1].clone())).collect();
                Op::Envelope { max_height: rest[0].clone(), sides }
            }
            "resetGeometry" => Op::ResetGeometry,
            "trim" => Op::Trim,
            "footprint" => Op::Footprint,
            "convexify" => {
                if !args.is_empty() {
                    self.note(
                        "`convexify(maxLength)` splits every concave face into convex ones (the length limit is not applied)".to_owned(),
                        call_span.clone(),
                    );
                }
                Op::Convexify
            }
            "resetMaterial" => Op::ResetMaterial(match args.first().map(word_arg) {
                None => MaterialTarget::Shape,
                Some(w) => match w.as_deref() {
                    Some("shape") => MaterialTarget::Shape,
                    Some("geometry") => MaterialTarget::Geometry,
                    Some("all") => MaterialTarget::All,
                    _ => {
                        return Err(Diag::new("bad target for `resetMaterial`", args[0].expr.span.clone())
                            .expected("`shape`, `geometry` or `all`"))
                    }
                },
            }),
            "union" | "subtract" | "intersect" => {
                let op = match name.as_str() {
                    "union" => BoolOp::Union,
                    "subtract" => BoolOp::Subtract,
                    _ => BoolOp::Intersect,
                };
                self.expect(&Tok::LBrace, "after the Boolean operation")?;
                let a = self.seq()?;
                self.expect(&Tok::Pipe, "between the operands `{ operationsA | operationsB }`")?;
                let b = self.seq()?;
                self.expect(&Tok::RBrace, "to close the operands")?;
                Op::Boolean { op, a, b }
            }
            "inline" => {
                let merge = match args.first().map(word_arg) {
                    None => InlineMerge::Append,
                    Some(w) => match w.as_deref() {
                        Some("append") => InlineMerge::Append,
                        Some("recompose") => InlineMerge::Recompose,
                        Some("unify") => InlineMerge::Unify,
                        _ => {
                            return Err(Diag::new("bad merge strategy for `inline`", args[0].expr.span.clone())
                                .expected("`append`, `recompose` or `unify`"))
                        }
                    },
                };
                // `inline { operations }`, or one rule call or subdivision: `inline Rule`,
                // `inline comp(f) { ... }`.
                let body = if self.at(&Tok::LBrace) {
                    self.bump();
                    let body = self.seq()?;
                    self.expect(&Tok::RBrace, "to close `inline { operations }`")?;
                    body
                } else {
                    vec![self.call_item()?]
                };
                Op::Inline { merge, body }
            }
            "setMaterial" => Op::SetMaterial(abs(&args[0], "material")?),
            "scatter" => {
                let on_surface = match word_arg(&args[0]).as_deref() {
                    Some("surface") => true,
                    Some("volume" | "scope") => false,
                    _ => {
                        return Err(Diag::new("bad scatter domain", args[0].expr.span.clone())
                            .expected("`surface`, `volume` or `scope`"))
                    }
                };
                let count = abs(&args[1], "count")?;
                let gaussian = match word_arg(&args[2]).as_deref() {
                    Some("uniform") => None,
                    Some("gaussian") => {
                        let mean = match args.get(3) {
                            None => ScatterMean::Center,
                            Some(a) => match word_arg(a).as_deref() {
                                Some("center") => ScatterMean::Center,
                                Some("front") => ScatterMean::Side(Axis::Z, true),
                                Some("back") => ScatterMean::Side(Axis::Z, false),
                                Some("right") => ScatterMean::Side(Axis::X, true),
                                Some("left") => ScatterMean::Side(Axis::X, false),
                                Some("top") => ScatterMean::Side(Axis::Y, true),
                                Some("bottom") => ScatterMean::Side(Axis::Y, false),
                                _ => {
                                    return Err(Diag::new("bad scatter mean", a.expr.span.clone())
                                        .expected("`center`, `front`, `back`, `left`, `right`, `top` or `bottom`"))
                                }
                            },
                        };
                        Some((mean, args.get(4).cloned()))
                    }
                    _ => {
                        return Err(Diag::new("bad scatter distribution", args[2].expr.span.clone())
                            .expected("`uniform` or `gaussian`"))
                    }
                };
                self.expect(&Tok::LBrace, "after `scatter(...)`")?;
                let body = self.seq()?;
                self.expect(&Tok::RBrace, "to close the scatter's operations")?;
                Op::Scatter { on_surface, count, gaussian, body }
            }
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
                    let word = word_or_text(a);
                    let axes = word.as_deref().map(|w| w.strip_prefix("world.").unwrap_or(w));
                    if !matches!(axes, Some("x" | "y" | "z" | "xyz")) {
                        return Err(Diag::new("unsupported axis for `alignScopeToAxes`", a.expr.span.clone())
                            .expected("`x`, `y` or `z`"));
                    }
                }
                Op::AlignScopeToAxes
            }
            "alignScopeToGeometry" => {
                // Files before CityEngine 2012 quote the selectors (`"zUp"`, `"auto"`).
                let z_up = match word_or_text(&args[0]).as_deref() {
                    Some("yUp") => false,
                    Some("zUp") => true,
                    _ => return Err(Diag::new("bad up axis", args[0].expr.span.clone()).expected("`yUp` or `zUp`")),
                };
                // `auto` is the deprecated two-argument form (CGA before 2012), read as `any`.
                let face = match word_or_text(&args[1]).as_deref() {
                    Some("any" | "largest" | "world.lowest" | "auto") => None,
                    _ => Some(abs(&args[1], "face")?),
                };
                let edge = match args.get(2).map(word_arg) {
                    None => EdgeChoice::Index(Expr { kind: ExprKind::Lit(Lit::Num(0.0)), span: call_span.clone() }),
                    Some(w) => match w.as_deref() {
                        Some("longest") => EdgeChoice::Longest,
                        Some("shortest") => EdgeChoice::Shortest,
                        Some("world.lowest") => {
                            EdgeChoice::Index(Expr { kind: ExprKind::Lit(Lit::Num(0.0)), span: call_span.clone() })
                        }
                        _ => EdgeChoice::Index(abs(&args[2], "edge")?),
                    },
                };
                Op::AlignScopeToGeometry { z_up, face, edge }
            }
            "i" | "insert" => {
                if args.len() > 1 {
                    self.note(
                        "`i(asset, upAxis, mode)` fits the asset into the scope; the other arguments are ignored"
                            .to_owned(),
                        call_span.clone(),
                    );
                }
                Op::Insert(abs(&args[0], "argument")?)
            }
            "primitiveCube" | "primitiveQuad" | "primitiveDisk" | "primitiveCylinder" | "primitiveCone"
            | "primitiveSphere" => {
                let kind = match name.as_str() {
                    "primitiveCube" => Primitive::Cube,
                    "primitiveQuad" => Primitive::Quad,
                    "primitiveDisk" => Primitive::Disk,
                    "primitiveCylinder" => Primitive::Cylinder,
                    "primitiveCone" => Primitive::Cone,
                    _ => Primitive::Sphere,
                };
                Op::Primitive(kind, abs_all(&args, "argument")?)
            }
            "color" => match args.len() {
                1 => Op::ColorHex(abs(&args[0], "argument")?),
                3 | 4 => {
                    if args.len() == 4 {
                        self.note("the opacity of `color(r, g, b, a)` is ignored".to_owned(), call_span.clone());
                    }
                    Op::ColorRgb(three(abs_all(&args[..3], "component")?))
                }
                n => {
                    return Err(Diag::new(
                        format!("wrong argument count: `color` takes 1, 3 or 4 arguments, found {n}"),
                        call_span,
                    )
                    .expected("`color(\"#rrggbb\")` or `color(r, g, b)`"))
                }
            },
            "set" => {
                let value = abs(&args[1], "value")?;
                if let ExprKind::Call(f, _, inner) = &args[0].expr.kind {
                    if let ("sel", [text]) = (f.as_str(), inner.as_slice()) {
                        return Ok(Item {
                            kind: ItemKind::Op(Box::new(Op::Set(SetTarget::Selected(text.clone()), value))),
                            span: call_span,
                        });
                    }
                }
                let Some(target) = word_arg(&args[0]) else {
                    return Err(Diag::new("`set` needs an attribute name", args[0].expr.span.clone())
                        .expected("`set(attr, value)` or `set(sel(text), value)`"));
                };
                let Some(target) = SetTarget::named(&target) else {
                    let kind = if target.starts_with("material.") { "material" } else { "set" };
                    self.note(
                        format!("`set({target}, ...)` and other {kind} settings only change appearance: skipped"),
                        call_span.clone(),
                    );
                    return Ok(Item { kind: ItemKind::Op(Box::new(Op::Ignored("set(material.*)"))), span: call_span });
                };
                Op::Set(target, value)
            }
            "tag" | "deleteTags" => {
                let target = match args.get(1).map(word_arg) {
                    None if name == "tag" => TagTarget::Auto,
                    None => TagTarget::All,
                    Some(w) => match w.as_deref() {
                        Some("auto") if name == "tag" => TagTarget::Auto,
                        Some("all") if name == "deleteTags" => TagTarget::All,
                        Some("faces") => TagTarget::Faces,
                        Some("edges") => TagTarget::Edges,
                        Some("vertices") => TagTarget::Vertices,
                        _ => {
                            let first = if name == "tag" { "auto" } else { "all" };
                            return Err(Diag::new(format!("bad components for `{name}`"), args[1].expr.span.clone())
                                .expected(format!("`{first}`, `faces`, `edges` or `vertices`")));
                        }
                    },
                };
                match args.first() {
                    Some(a) if name == "tag" => Op::Tag { name: abs(a, "name")?, target },
                    Some(a) => Op::DeleteTags { query: Some(abs(a, "query")?), target },
                    None => Op::DeleteTags { query: None, target },
                }
            }
            "print" => Op::Print(abs(&args[0], "value")?),
            "report" => Op::Report(abs(&args[0], "key")?, abs(&args[1], "value")?),
            _ => return Err(Diag::new(format!("unknown operation `{name}`"), call_span)),
        };
        Ok(Item { kind: ItemKind::Op(Box::new(op)), span: call_span })
    }

    /// An operation this engine does not implement, with its `{ key : ... | ... }` parts if any:
    /// loaded, so that a file using it only where a derivation never goes still derives.
    fn unsupported(&mut self, message: String, span: Span) -> PResult<Item> {
        let mut parts = Vec::new();
        if self.at(&Tok::LBrace) {
            self.unsupported_parts(&mut parts)?;
            self.eat(&Tok::Star);
        }
        Ok(Item { kind: ItemKind::Op(Box::new(Op::Unsupported { message, parts })), span })
    }

    /// `{ key : ... | key = ... | { ... }* | ... }`, where a key is a selector word, a number or a
    /// split size (`'0.5`, `~2`), or a bare `{ ... }` body (as `scatter` takes).
    fn unsupported_parts(&mut self, parts: &mut Vec<Seq>) -> PResult<()> {
        self.enter()?;
        self.expect(&Tok::LBrace, "")?;
        if !self.keyed_part_ahead() {
            parts.push(self.seq()?);
        } else {
            loop {
                if self.at(&Tok::LBrace) {
                    self.unsupported_parts(parts)?;
                    self.eat(&Tok::Star);
                } else {
                    if !self.eat(&Tok::Quote) {
                        self.eat(&Tok::Tilde);
                    }
                    self.expr()?;
                    self.part_separator()?;
                    parts.push(self.seq()?);
                }
                if !self.eat(&Tok::Pipe) {
                    break;
                }
            }
        }
        self.expect(&Tok::RBrace, "to close the operation's parts")?;
        self.depth -= 1;
        Ok(())
    }

    /// Whether the tokens ahead start with a part's key (`key :`), not with operations.
    fn keyed_part_ahead(&mut self) -> bool {
        if matches!(self.peek(), Tok::LBrace | Tok::Quote | Tok::Tilde) {
            return true;
        }
        let (pos, depth, notes) = (self.pos, self.depth, self.file.notes.len());
        let keyed = self.expr().is_ok() && matches!(self.peek(), Tok::Colon | Tok::Assign);
        self.pos = pos;
        self.depth = depth;
        self.file.notes.truncate(notes);
        keyed
    }

    /// Skips a balanced `{ ... }`; returns where it ends.
    fn skip_braces(&mut self) -> PResult<usize> {
        self.skip_group(&Tok::LBrace, &Tok::RBrace, "`}`")
    }

    fn skip_parens(&mut self) -> PResult<usize> {
        self.skip_group(&Tok::LParen, &Tok::RParen, "`)`")
    }

    /// Skips a balanced group from `open` at the cursor to its `close`; returns where it ends.
    fn skip_group(&mut self, open_tok: &Tok, close_tok: &Tok, close_name: &str) -> PResult<usize> {
        let open = self.expect(open_tok, "")?;
        let mut depth = 1usize;
        loop {
            let t = self.peek().clone();
            if t == Tok::Eof {
                return Err(Diag::new(format!("unclosed `{}`", open_tok.describe().trim_matches('`')), open)
                    .expected(close_name));
            }
            if &t == open_tok {
                depth += 1;
            } else if &t == close_tok {
                depth -= 1;
            }
            let end = self.bump().span.end;
            if depth == 0 {
                return Ok(end);
            }
        }
    }

    /// `:` between a selector and its body; `=` (one shape for all selected parts) reads the same.
    fn part_separator(&mut self) -> PResult<()> {
        if self.eat(&Tok::Assign) {
            return Ok(());
        }
        self.expect(&Tok::Colon, "after the selector").map(|_| ())
    }

    /// The parts of `comp` or, with `remainder`, of `setback` (which adds that selector).
    fn comp_parts(&mut self, remainder: bool) -> PResult<Vec<CompPart>> {
        self.expect(&Tok::LBrace, if remainder { "after `setback(...)`" } else { "after `comp(...)`" })?;
        let mut parts = Vec::new();
        loop {
            let (sel, name) = self.comp_selector(remainder)?;
            let combine = self.eat(&Tok::Assign);
            if !combine {
                self.expect(&Tok::Colon, "after the selector")?;
            }
            parts.push(CompPart { sel, name: name.into(), combine, body: self.seq()? });
            if !self.eat(&Tok::Pipe) {
                break;
            }
        }
        self.expect(&Tok::RBrace, "to close the component split")?;
        Ok(parts)
    }

    /// `shapeL(front, left)`, `shapeU(front, right, left)`, `shapeO(front, right, back, left)`
    /// `{ shape : A | remainder : B }`: as in CGA, the L, U or O of strips of those widths along
    /// the named edges is one shape, the rest another. Read as the `setback` that gives each
    /// named edge its width (the comp function over the face edges) and combines the strips.
    fn shape_lu_o(&mut self, name: &str, widths: Vec<Expr>, span: Span) -> PResult<Op> {
        let sides: &[Selector] = match name {
            "shapeL" => &[Selector::Front, Selector::Left],
            "shapeU" => &[Selector::Front, Selector::Right, Selector::Left],
            _ => &[Selector::Front, Selector::Right, Selector::Back, Selector::Left],
        };
        let words = ["front", "right", "back", "left"];
        let word = |sel: Selector| words.into_iter().find(|w| Selector::from_name(w) == Some(sel)).unwrap_or_default();
        let widths = sides.iter().zip(widths).map(|(&sel, value)| CompFnPart {
            sel: CompSel::Sel(sel),
            name: word(sel).into(),
            value,
            combine: false,
        });
        let distance = Expr { kind: ExprKind::CompFn(CompFnKind::FaceEdges, widths.collect()), span };
        self.expect(&Tok::LBrace, &format!("after `{name}(...)`"))?;
        let mut parts = Vec::new();
        loop {
            let (word, word_span) = self.ident("`shape` or `remainder`")?;
            let sel = match word.as_str() {
                "shape" => Selector::All,
                "remainder" => Selector::Remainder,
                _ => {
                    return Err(Diag::new(format!("unknown `{name}` selector `{word}`"), word_span)
                        .expected("`shape` or `remainder`"))
                }
            };
            self.part_separator()?;
            parts.push(CompPart { sel: CompSel::Sel(sel), name: word.into(), combine: true, body: self.seq()? });
            if !self.eat(&Tok::Pipe) {
                break;
            }
        }
        self.expect(&Tok::RBrace, &format!("to close `{name}`"))?;
        Ok(Op::Setback { distance, parts })
    }

    /// A selector of `comp` (or, with `remainder`, of `setback`) and its text.
    fn comp_selector(&mut self, remainder: bool) -> PResult<(CompSel, String)> {
        let keyed = matches!(self.peek_at(1), Tok::Colon | Tok::Assign);
        let named = match self.peek().clone() {
            // CGA takes a float index; the component is its integer part.
            Tok::Num(n) if n >= 0.0 && keyed => Some((Selector::Index(n as usize), n.to_string())),
            Tok::Ident(word) if keyed && remainder && word == "remainder" => Some((Selector::Remainder, word)),
            Tok::Ident(word) if keyed => Selector::from_name(&word).map(|s| (s, word)),
            _ => None,
        };
        Ok(match named {
            Some((s, name)) => {
                self.bump();
                (CompSel::Sel(s), name)
            }
            // An expression selects the component of the index it gives (`i + 1`, an attribute)
            // or those where it is true (`isTagged("A") && !top`), evaluated on each component.
            None => (CompSel::Expr(self.expr()?), String::new()),
        })
    }

    /// The parts of the comp function after `comp(kind)`: `{ sel : value | ... }`.
    fn comp_fn_parts(&mut self) -> PResult<(Vec<CompFnPart>, usize)> {
        self.expect(&Tok::LBrace, "after `comp(...)`")?;
        let mut parts = Vec::new();
        loop {
            let (sel, name) = self.comp_selector(false)?;
            let combine = self.eat(&Tok::Assign);
            if !combine {
                self.expect(&Tok::Colon, "after the selector")?;
            }
            parts.push(CompFnPart { sel, name: name.into(), value: self.expr()?, combine });
            if !self.eat(&Tok::Pipe) {
                break;
            }
        }
        let close = self.expect(&Tok::RBrace, "to close the comp function")?;
        Ok((parts, close.end))
    }

    /// Items of an array literal row or an index, up to one of `ends`: values and ranges
    /// `from:to`, `from:step:to`.
    fn array_items(&mut self, ends: &[Tok]) -> PResult<Vec<ArrayItem>> {
        let mut items = Vec::new();
        loop {
            let first = self.expr()?;
            let item = if self.eat(&Tok::Colon) {
                let second = self.expr()?;
                if self.eat(&Tok::Colon) {
                    ArrayItem::Range(first, Some(second), self.expr()?)
                } else {
                    ArrayItem::Range(first, None, second)
                }
            } else {
                ArrayItem::Value(first)
            };
            items.push(item);
            if ends.iter().any(|t| self.at(t)) || !self.eat(&Tok::Comma) {
                break;
            }
        }
        Ok(items)
    }

    /// `[a, b ; c, d]` after its `[`.
    fn array_literal(&mut self, start: usize) -> PResult<Expr> {
        let mut rows = Vec::new();
        loop {
            rows.push(self.array_items(&[Tok::Semicolon, Tok::RBracket])?);
            if !self.eat(&Tok::Semicolon) {
                break;
            }
        }
        let close = self.expect(&Tok::RBracket, "to close the array")?;
        Ok(Expr { kind: ExprKind::Array(rows), span: start..close.end })
    }

    /// Indexing after a value: `a[i]`, `a[i, j]`, `a[from:to, j]`, repeated.
    fn postfix(&mut self, mut e: Expr) -> PResult<Expr> {
        while self.at(&Tok::LBracket) {
            self.enter()?;
            self.bump();
            let items = self.array_items(&[Tok::RBracket]);
            self.depth -= 1;
            let items = items?;
            if items.len() > 2 {
                return Err(Diag::new("an array index takes one or two positions", e.span.start..self.span().end)
                    .expected("`a[i]` or `a[row, column]`"));
            }
            let close = self.expect(&Tok::RBracket, "to close the index")?;
            let span = e.span.start..close.end;
            e = Expr { kind: ExprKind::Index(Box::new(e), items), span };
        }
        Ok(e)
    }

    /// `{ size : ... | ... }` or `{ ... }*` after `name(...)`; `with_depth` for the
    /// `size : depth : ...` parts of `splitAndSetbackPerimeter`.
    fn split_pattern(&mut self, name: &str, with_depth: bool) -> PResult<Vec<SplitItem>> {
        let open = self.expect(&Tok::LBrace, &format!("after `{name}(...)`"))?;
        let mut items = self.split_items(with_depth)?;
        self.expect(&Tok::RBrace, "to close the split")?;
        if self.at(&Tok::Star) {
            // `split(x){ ... }*`: the whole list repeats.
            let star = self.bump().span;
            if items.iter().any(|i| matches!(i, SplitItem::Repeat(..))) {
                return Err(Diag::new("nested repeat groups", open.start..star.end).expected("one level of `{ ... }*`"));
            }
            items = vec![SplitItem::Repeat(items, open.start..star.end)];
        }
        Ok(items)
    }

    fn split_items(&mut self, with_depth: bool) -> PResult<Vec<SplitItem>> {
        self.enter()?;
        let items = self.split_items_inner(with_depth);
        self.depth -= 1;
        items
    }

    fn split_items_inner(&mut self, with_depth: bool) -> PResult<Vec<SplitItem>> {
        let mut items = Vec::new();
        loop {
            if self.at(&Tok::LBrace) {
                let open = self.bump().span;
                let inner = self.split_items(with_depth)?;
                self.expect(&Tok::RBrace, "to close the repeat group")?;
                // A group without `*` only groups: its parts take their places once.
                if !self.at(&Tok::Star) {
                    items.extend(inner);
                    if !self.eat(&Tok::Pipe) {
                        break;
                    }
                    continue;
                }
                let star = self.bump().span;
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
                let depth = if with_depth {
                    let d = self.expr()?;
                    self.expect(&Tok::Colon, "after the setback depth")?;
                    Some(d)
                } else {
                    None
                };
                let body = self.seq()?;
                items.push(SplitItem::Part { size: Arg { kind, expr }, depth, body });
            }
            if !self.eat(&Tok::Pipe) {
                break;
            }
        }
        Ok(items)
    }

    pub fn expr(&mut self) -> PResult<Expr> {
        self.enter()?;
        let e = self.choice_expr();
        self.depth -= 1;
        e
    }

    /// `case c : a ... else : b`, `p% : a ... else : b`, `c ? a : b`, or a plain expression.
    fn choice_expr(&mut self) -> PResult<Expr> {
        let start = self.span().start;
        if self.at_ident("case") || self.at_percent_branch() {
            let stochastic = !self.at_ident("case");
            let mut branches = Vec::new();
            loop {
                let cond = if stochastic {
                    let p = self.primary()?;
                    self.bump();
                    self.bump();
                    p
                } else if self.at_ident("case") {
                    self.bump();
                    let c = self.expr()?;
                    self.expect(&Tok::Colon, "after the `case` condition")?;
                    c
                } else {
                    break;
                };
                branches.push((cond, self.expr()?));
                if stochastic && !self.at_percent_branch() {
                    break;
                }
            }
            self.expect_else(if stochastic { "after the stochastic branches" } else { "after the `case` branches" })?;
            let otherwise = Box::new(self.expr()?);
            let span = start..otherwise.span.end;
            let kind = if stochastic {
                ExprKind::Stochastic(branches, otherwise)
            } else {
                ExprKind::Cases(branches, otherwise)
            };
            return Ok(Expr { kind, span });
        }
        let cond = self.binary(0)?;
        if !self.eat(&Tok::Question) {
            return Ok(cond);
        }
        let then = self.expr()?;
        self.expect(&Tok::Colon, "in `cond ? a : b`")?;
        let otherwise = Box::new(self.expr()?);
        let span = start..otherwise.span.end;
        Ok(Expr { kind: ExprKind::Cases(vec![(cond, then)], otherwise), span })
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
            Tok::Each(symbol) => {
                let cmp = match *symbol {
                    ".==" => Cmp::Eq,
                    ".!=" => Cmp::Ne,
                    ".<" => Cmp::Lt,
                    ".<=" => Cmp::Le,
                    ".>" => Cmp::Gt,
                    _ => Cmp::Ge,
                };
                (BinOp::Each(cmp), 3)
            }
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
        let depth = self.depth;
        let e = self.enter().and_then(|()| self.binary_inner(min_prec));
        self.depth = depth;
        e
    }

    fn binary_inner(&mut self, min_prec: u8) -> PResult<Expr> {
        let mut lhs = self.unary()?;
        while let Some((op, prec)) = self.binop() {
            if prec <= min_prec {
                break;
            }
            self.enter()?;
            self.bump();
            let rhs = self.binary(prec)?;
            let span = lhs.span.start..rhs.span.end;
            lhs = Expr { kind: ExprKind::Binary(op, Box::new(lhs), Box::new(rhs)), span };
        }
        Ok(lhs)
    }

    fn unary(&mut self) -> PResult<Expr> {
        let start = self.span().start;
        // Unary plus (`a + +0.3048`) is the value itself.
        if self.at(&Tok::Plus) {
            self.bump();
            self.enter()?;
            let inner = self.unary();
            self.depth -= 1;
            let inner = inner?;
            return Ok(Expr { kind: inner.kind, span: start..inner.span.end });
        }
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
        let e = self.atom()?;
        self.postfix(e)
    }

    fn atom(&mut self) -> PResult<Expr> {
        let span = self.span();
        let kind = match self.peek().clone() {
            Tok::Num(n) => {
                self.bump();
                ExprKind::Lit(Lit::Num(n))
            }
            Tok::Str(s) => {
                self.bump();
                ExprKind::Lit(Lit::Str(std::sync::Arc::from(s)))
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
                if matches!(name.as_str(), "isTagged" | "geometry.tags" | "geometry.hasTags") {
                    self.file.reads_tags = true;
                }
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
                        if name == "comp" && self.at(&Tok::LBrace) {
                            // The comp function (`comp(fe) { street.front : a | ... }`): an array.
                            let kind = match args.as_slice() {
                                [Expr { kind: ExprKind::Name(k, _), .. }] => match k.as_str() {
                                    "f" => Some(CompFnKind::Faces),
                                    "fe" => Some(CompFnKind::FaceEdges),
                                    "e" => Some(CompFnKind::Edges),
                                    "v" => Some(CompFnKind::Vertices),
                                    _ => None,
                                },
                                _ => None,
                            };
                            let Some(kind) = kind else {
                                let end = self.skip_braces()?;
                                let message =
                                    "the `comp` function is implemented for `f`, `fe`, `e` and `v` components";
                                return Ok(Expr {
                                    kind: ExprKind::Unsupported(message.to_owned()),
                                    span: span.start..end,
                                });
                            };
                            let (parts, end) = self.comp_fn_parts()?;
                            return Ok(Expr { kind: ExprKind::CompFn(kind, parts), span: span.start..end });
                        }
                        return Ok(Expr {
                            kind: ExprKind::Call(name, Callee::Unresolved, args),
                            span: span.start..close.end,
                        });
                    }
                    _ => ExprKind::Name(name, Var::Unresolved),
                }
            }
            Tok::LBracket => {
                self.bump();
                self.enter()?;
                let array = self.array_literal(span.start);
                self.depth -= 1;
                return array;
            }
            _ => {
                return Err(
                    self.error_here("expected an expression", "a number, string, name, function call, array or `(`")
                )
            }
        };
        Ok(Expr { kind, span })
    }
}

/// `body` with the locals of a `with ( ... )` block, if it has any.
fn with_locals(locals: Vec<(String, Expr)>, body: Expr) -> Expr {
    if locals.is_empty() {
        return body;
    }
    let span = body.span.clone();
    Expr { kind: ExprKind::With(locals, Box::new(body)), span }
}

/// What the parser does with a CGA operation.
#[derive(Clone, Copy)]
enum Treatment {
    /// Parsed into an [`Op`] by `Parser::call_item`, with at least `.0` and at most `.1` arguments.
    Parsed(usize, usize),
    /// Parsed and skipped, with a note.
    Ignored(IgnoredKind),
    /// A located error where a derivation reaches it.
    Unsupported,
}

/// Every CGA operation the parser knows, each once: a name that is not here is a successor.
const OPERATIONS: &[(&str, Treatment)] = &[
    ("split", Treatment::Parsed(1, 3)),
    ("splitArea", Treatment::Parsed(1, 3)),
    ("comp", Treatment::Parsed(1, 3)),
    ("splitAndSetbackPerimeter", Treatment::Parsed(1, 3)),
    ("modify", Treatment::Parsed(1, 2)),
    ("insertAlongUV", Treatment::Parsed(3, 5)),
    ("center", Treatment::Parsed(1, 1)),
    ("innerRectangle", Treatment::Parsed(1, 1)),
    ("innerRect", Treatment::Parsed(0, 0)),
    ("resetGeometry", Treatment::Parsed(0, 0)),
    ("footprint", Treatment::Parsed(0, 0)),
    ("trim", Treatment::Parsed(0, 0)),
    ("union", Treatment::Parsed(0, 0)),
    ("subtract", Treatment::Parsed(0, 0)),
    ("intersect", Treatment::Parsed(0, 0)),
    ("convexify", Treatment::Parsed(0, 1)),
    ("taper", Treatment::Parsed(1, 1)),
    ("alignScopeToGeometryBBox", Treatment::Parsed(1, 1)),
    ("rectify", Treatment::Parsed(1, 1)),
    ("reduceGeometry", Treatment::Parsed(1, 1)),
    ("envelope", Treatment::Parsed(3, 10)),
    ("inline", Treatment::Parsed(0, 1)),
    ("resetMaterial", Treatment::Parsed(0, 1)),
    ("setMaterial", Treatment::Parsed(1, 1)),
    ("extrude", Treatment::Parsed(1, 2)),
    ("offset", Treatment::Parsed(1, 2)),
    ("setback", Treatment::Parsed(1, 2)),
    ("setbackPerEdge", Treatment::Parsed(1, 2)),
    ("setbackToArea", Treatment::Parsed(1, 4)),
    ("roofGable", Treatment::Parsed(1, 6)),
    ("roofHip", Treatment::Parsed(1, 4)),
    ("roofShed", Treatment::Parsed(1, 3)),
    ("roofPyramid", Treatment::Parsed(1, 2)),
    ("t", Treatment::Parsed(3, 3)),
    ("s", Treatment::Parsed(3, 3)),
    ("rotateScope", Treatment::Parsed(3, 3)),
    ("mirror", Treatment::Parsed(3, 3)),
    ("mirrorScope", Treatment::Parsed(3, 3)),
    ("setPivot", Treatment::Parsed(2, 2)),
    ("roofRidge", Treatment::Parsed(2, 2)),
    ("scatter", Treatment::Parsed(3, 5)),
    ("r", Treatment::Parsed(3, 4)),
    ("translate", Treatment::Parsed(5, 5)),
    ("rotate", Treatment::Parsed(5, 5)),
    ("alignScopeToAxes", Treatment::Parsed(0, 1)),
    ("alignScopeToGeometry", Treatment::Parsed(2, 3)),
    ("i", Treatment::Parsed(1, 3)),
    ("insert", Treatment::Parsed(1, 3)),
    ("primitiveCube", Treatment::Parsed(0, 3)),
    ("primitiveQuad", Treatment::Parsed(0, 2)),
    ("primitiveDisk", Treatment::Parsed(0, 2)),
    ("primitiveCylinder", Treatment::Parsed(0, 3)),
    ("primitiveCone", Treatment::Parsed(0, 3)),
    ("primitiveSphere", Treatment::Parsed(0, 3)),
    ("color", Treatment::Parsed(1, 4)),
    ("set", Treatment::Parsed(2, 2)),
    ("print", Treatment::Parsed(1, 1)),
    ("report", Treatment::Parsed(2, 2)),
    ("tag", Treatment::Parsed(1, 2)),
    ("deleteTags", Treatment::Parsed(0, 2)),
    ("shapeL", Treatment::Parsed(2, 2)),
    ("shapeU", Treatment::Parsed(3, 3)),
    ("shapeO", Treatment::Parsed(4, 4)),
    // Appearance only: textures, UVs, normals.
    ("texture", Treatment::Ignored(IgnoredKind::Appearance)),
    ("setupProjection", Treatment::Ignored(IgnoredKind::Appearance)),
    ("projectUV", Treatment::Ignored(IgnoredKind::Appearance)),
    ("tileUV", Treatment::Ignored(IgnoredKind::Appearance)),
    ("scaleUV", Treatment::Ignored(IgnoredKind::Appearance)),
    ("translateUV", Treatment::Ignored(IgnoredKind::Appearance)),
    ("rotateUV", Treatment::Ignored(IgnoredKind::Appearance)),
    ("deleteUV", Treatment::Ignored(IgnoredKind::Appearance)),
    ("normalizeUV", Treatment::Ignored(IgnoredKind::Appearance)),
    ("setNormals", Treatment::Ignored(IgnoredKind::Appearance)),
    ("softenNormals", Treatment::Ignored(IgnoredKind::Appearance)),
    ("copyUV", Treatment::Ignored(IgnoredKind::Appearance)),
    ("offsetUV", Treatment::Ignored(IgnoredKind::Appearance)),
    // These change the mesh's topology or fine detail, which the gallery's attributes barely
    // see (edge attributes, `setTagsFromEdgeAttrs`'s source, come from scene data there is none of).
    ("cleanupGeometry", Treatment::Ignored(IgnoredKind::Neutral)),
    ("deleteHoles", Treatment::Ignored(IgnoredKind::Neutral)),
    ("label", Treatment::Ignored(IgnoredKind::Neutral)),
    ("reverseNormals", Treatment::Ignored(IgnoredKind::Neutral)),
    ("setTagsFromEdgeAttrs", Treatment::Ignored(IgnoredKind::Neutral)),
    // CityEngine's, not implemented here: using one is an error, never a leaf shape.
    ("setbackPerimeter", Treatment::Unsupported),
    ("scale", Treatment::Unsupported),
    ("primitiveTorus", Treatment::Unsupported),
];

/// The operation `name`, if it is one: its name as the table spells it, and its treatment.
fn operation(name: &str) -> Option<(&'static str, Treatment)> {
    OPERATIONS.iter().find(|(n, _)| *n == name).copied()
}

/// Why an operation is parsed and skipped.
#[derive(Clone, Copy)]
enum IgnoredKind {
    /// Textures, UVs, normals and materials: appearance only.
    Appearance,
    /// Operations that change topology or bookkeeping but not the surfaces a gallery shows.
    Neutral,
}

impl IgnoredKind {
    fn note(self, name: &str) -> String {
        match self {
            IgnoredKind::Appearance => format!("`{name}` only changes appearance (textures, UVs, normals): skipped"),
            IgnoredKind::Neutral => format!("`{name}` leaves the surfaces unchanged here: skipped"),
        }
    }
}

/// Annotations that tell CityEngine's inspector how to edit or show a value: they change nothing
/// in a model, and their arguments are not read.
const INSPECTOR_HINTS: &[&str] = &[
    "Distance",
    "Angle",
    "Color",
    "File",
    "Directory",
    "Percent",
    "Handle",
    "InPoint",
    "OutPoint",
    "InLine",
    "InMesh",
    "InPolygon",
    "InPointCloud",
    "Out",
    "Location",
    "Area",
    "Volume",
    "ValueLabel",
    "Label",
    "DisplayName",
    "MaterialFile",
    "RuleFileDescription",
    "Night",
];

/// A selector given as a bare word or, as files before CityEngine 2012 write some, as a string.
fn word_or_text(a: &Arg) -> Option<String> {
    match (&a.kind, &a.expr.kind) {
        (SizeKind::Abs, ExprKind::Lit(Lit::Str(s))) => Some(s.to_string()),
        _ => word_arg(a),
    }
}

/// The bare word of an argument such as the `x` of `split(x)`.
fn word_arg(a: &Arg) -> Option<String> {
    match (&a.kind, &a.expr.kind) {
        (SizeKind::Abs, ExprKind::Name(n, _)) => Some(n.clone()),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The diagnostics of parsing `src`.
    fn diagnostics(src: &str) -> Vec<String> {
        let mut diags = Vec::new();
        let tokens = super::super::lexer::lex(src, &mut diags);
        parse(&tokens, &mut diags, None);
        diags.iter().map(|d| d.message.clone()).collect()
    }

    #[test]
    fn every_operation_in_the_table_is_parsed_as_the_table_says() {
        for (i, (name, treatment)) in OPERATIONS.iter().enumerate() {
            assert!(OPERATIONS[..i].iter().all(|(n, _)| n != name), "`{name}` is in the table twice");
            match *treatment {
                Treatment::Parsed(lo, hi) => {
                    assert!(lo <= hi, "{name}");
                    // With its fewest arguments, an operation may still want other values or a
                    // body, but `call_item` must know it; with one argument too many, the count
                    // is refused.
                    let args = |n: usize| vec!["0"; n].join(", ");
                    let found = diagnostics(&format!("Lot --> {name}({})\n", args(lo)));
                    assert!(!found.iter().any(|m| m.contains("unknown operation")), "{name}: {found:?}");
                    let found = diagnostics(&format!("Lot --> {name}({})\n", args(hi + 1)));
                    assert!(found.iter().any(|m| m.contains("wrong argument count")), "{name}: {found:?}");
                }
                Treatment::Ignored(_) | Treatment::Unsupported => {
                    let found = diagnostics(&format!("Lot --> {name}(0)\n"));
                    assert!(!found.iter().any(|m| m.contains("unknown operation")), "{name}: {found:?}");
                }
            }
        }
    }
}
