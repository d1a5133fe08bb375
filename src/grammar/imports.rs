//! `import`: a rule file and the files it imports become one [`File`]. Each file is a [`Unit`]
//! holding the names it sees, so rules, functions and attributes resolve in their own file, as in
//! CityEngine:
//!
//! - `import p : "f.cga"` makes f's rules, functions and attributes visible as `p.name`; their
//!   attributes are parameters named `p.name`.
//! - An attribute of f that the importing file also declares takes the importing file's value
//!   (propagation), unless the import protects it (`(name)`, or `()` for all) or sets it
//!   (`(name = expr)`, evaluated in the importing file).
//! - A rule `p.Name --> ...` of the importing file replaces f's `Name`, also where f calls it.
//! - `import "f.cga"` merges f's names without a prefix; the importing file's own definitions win
//!   and replace f's rules of the same name, also where f calls them.

use super::ast::*;
use super::diag::{Diag, Sources};
use super::workspace::{PathError, Workspace};
use super::{lexer, parser};
use std::path::{Path, PathBuf};

/// Most files a rule file may import, directly and through its imports.
pub const MAX_IMPORTS: usize = 256;

/// Builds the units of `main` (the rule file at `path` in folder `dir`, whose spans start at 0 in
/// `sources`) and of every file it imports, found in `workspace` and added to `sources`. Problems
/// go to `diags`.
pub fn resolve(
    main: File,
    path: &Path,
    dir: &Path,
    workspace: &Workspace,
    sources: &mut Sources,
    diags: &mut Vec<Diag>,
) -> File {
    let out = File {
        start_shapes: main.start_shapes.clone(),
        start_rule: main.start_rule,
        styles: main.styles.clone(),
        ..File::default()
    };
    let stack = vec![path.canonicalize().unwrap_or_else(|_| path.to_owned())];
    let mut m = Merger { out, alias: Vec::new(), sources, diags, stack, files: 0, workspace };
    m.unit(main, dir);
    m.finish()
}

struct Merger<'a> {
    out: File,
    /// For each entry of `out.decls`: the declaration that replaces it (propagation), if any.
    alias: Vec<Option<usize>>,
    sources: &'a mut Sources,
    diags: &'a mut Vec<Diag>,
    /// The files being imported, outermost first (an import cycle is an error).
    stack: Vec<PathBuf>,
    files: usize,
    /// Where imports resolve; they may not leave it.
    workspace: &'a Workspace,
}

/// Adds overload `(arity, index)` unless that arity is there; returns whether it was added.
fn add_overload(overloads: &mut Vec<(usize, usize)>, arity: usize, index: usize) -> bool {
    let fresh = !overloads.iter().any(|&(a, _)| a == arity);
    if fresh {
        overloads.push((arity, index));
    }
    fresh
}

impl Merger<'_> {
    /// Appends a parsed file's definitions as a new unit, then its imports; returns the unit.
    fn unit(&mut self, file: File, dir: &Path) -> usize {
        let id = self.out.units.len();
        let File { decls, funcs, imports, rules, notes, reads_tags, .. } = file;
        self.out.notes.extend(notes);
        self.out.reads_tags |= reads_tags;
        let mut unit = Unit { dir: dir.to_owned(), ..Unit::default() };
        for mut d in decls {
            d.unit = id;
            if unit.decls.insert(d.name.clone(), (self.out.decls.len(), d.is_const)).is_some() {
                self.diags
                    .push(Diag::new(format!("`{}` is declared twice", d.name), d.span.clone()).expected("a new name"));
            }
            self.out.decls.push(d);
            self.alias.push(None);
        }
        for mut f in funcs {
            f.unit = id;
            if !add_overload(unit.funcs.entry(f.name.clone()).or_default(), f.params.len(), self.out.funcs.len()) {
                self.diags.push(
                    Diag::new(
                        format!("function `{}` with {} parameter(s) is defined twice", f.name, f.params.len()),
                        f.span.clone(),
                    )
                    .expected("overloads that differ in their number of parameters"),
                );
            }
            self.out.funcs.push(f);
        }
        for mut r in rules {
            r.unit = id;
            if !add_overload(unit.rules.entry(r.name.clone()).or_default(), r.params.len(), self.out.rules.len()) {
                self.diags.push(
                    Diag::new(
                        format!("rule `{}` with {} parameter(s) is defined twice", r.name, r.params.len()),
                        r.span.clone(),
                    )
                    .expected("overloads that differ in their number of parameters"),
                );
            }
            self.out.rules.push(r);
        }
        self.out.units.push(unit);
        for import in imports {
            self.import(id, import, dir);
        }
        id
    }

    /// Reads, parses and links one `import` of unit `parent`.
    fn import(&mut self, parent: usize, import: Import, dir: &Path) {
        let error = |message: String| Diag::new(message, import.span.clone());
        let path = match self.workspace.resolve(dir, &import.path) {
            Ok(p) => p,
            Err(PathError::Missing) => {
                let message = format!(
                    "cannot import \"{}\": no such file in this rule file's folder, its project ({}) or its workspace ({})",
                    import.path,
                    self.workspace.project().display(),
                    self.workspace.root().display()
                );
                self.diags.push(error(message).expected("the path of a rule file (`--workspace` sets the workspace)"));
                return;
            }
            Err(PathError::Outside) => {
                let message = format!("cannot import \"{}\": it leaves the workspace and the project", import.path);
                self.diags.push(error(message).expected("a rule file inside the workspace or the project"));
                return;
            }
        };
        let canonical = path.canonicalize().unwrap_or_else(|_| path.clone());
        if self.stack.contains(&canonical) {
            self.diags.push(error(format!("import cycle: \"{}\" is already being imported", import.path)));
            return;
        }
        self.files += 1;
        if self.files > MAX_IMPORTS {
            self.diags.push(error(format!("more than {MAX_IMPORTS} imported files")));
            return;
        }
        // As the importing file: a regular file within the size limit (not a FIFO or /dev/zero).
        let (text, legacy) = match crate::files::read_regular(&path, super::MAX_RULE_FILE_BYTES) {
            Ok(bytes) => super::decode_rule_text(bytes),
            Err(e) => {
                self.diags.push(error(format!("cannot read imported file {e}")));
                return;
            }
        };
        let base = self.sources.add(&path.display().to_string(), &text);
        if legacy && !self.out.notes.iter().any(|n| n.message == super::LEGACY_ENCODING_NOTE) {
            self.out.notes.push(Diag::new(super::LEGACY_ENCODING_NOTE, base..base));
        }
        // The limit holds for all files together: 256 imports of 8 MiB would parse 2 GiB.
        if base + text.len() > super::MAX_RULE_FILE_BYTES as usize {
            let limit = super::MAX_RULE_FILE_BYTES;
            self.diags.push(error(format!("the rule file and its imports exceed {limit} bytes together")));
            return;
        }
        let mut file_diags = Vec::new();
        let mut tokens = lexer::lex(&text, &mut file_diags);
        for d in &mut file_diags {
            d.span = d.span.start + base..d.span.end + base;
        }
        for t in &mut tokens {
            t.span = t.span.start + base..t.span.end + base;
        }
        let file = parser::parse(&tokens, &mut file_diags, None);
        if !file_diags.is_empty() {
            self.diags.extend(file_diags);
            return;
        }
        let first_decl = self.out.decls.len();
        let (first_func, first_rule) = (self.out.funcs.len(), self.out.rules.len());
        self.stack.push(canonical);
        let child = self.unit(file, path.parent().unwrap_or(dir));
        self.stack.pop();
        if let Some(p) = &import.prefix {
            let qualify = |name: &mut String| *name = format!("{p}.{name}");
            self.out.decls[first_decl..].iter_mut().for_each(|d| qualify(&mut d.name));
            self.out.funcs[first_func..].iter_mut().for_each(|f| qualify(&mut f.name));
            self.out.rules[first_rule..].iter_mut().for_each(|r| qualify(&mut r.name));
        }
        self.link(parent, child, &import);
    }

    /// Propagates attributes into `child`, lets `parent`'s rules replace the child's, and makes
    /// the child's names visible in `parent`.
    fn link(&mut self, parent: usize, child: usize, import: &Import) {
        let key = |name: &str| match &import.prefix {
            Some(p) => format!("{p}.{name}"),
            None => name.to_owned(),
        };
        let own_attrs: Vec<(String, usize)> = self.out.units[child]
            .decls
            .iter()
            .filter(|(_, &(i, is_const))| !is_const && self.out.decls[i].unit == child)
            .map(|(n, &(i, _))| (n.clone(), i))
            .collect();
        for (name, index) in own_attrs {
            let spec = import.attrs.as_ref().map(|list| list.iter().find(|(n, _)| *n == name));
            let target = match spec {
                Some(Some((_, Some(expr)))) => {
                    let span = expr.span.clone();
                    let decl = AttrDecl {
                        name: key(&name),
                        value: expr.clone(),
                        range: None,
                        is_const: true,
                        ui: UiInfo::default(),
                        span,
                        unit: parent,
                    };
                    let i = self.out.decls.len();
                    self.out.units[parent].decls.entry(decl.name.clone()).or_insert((i, true));
                    self.out.decls.push(decl);
                    self.alias.push(None);
                    Some(i)
                }
                // Protected by name, or all of them by `()`.
                Some(Some((_, None))) => None,
                Some(None) if import.attrs.as_ref().is_some_and(Vec::is_empty) => None,
                _ => match self.out.units[parent].decls.get(&name) {
                    Some(&(i, is_const)) if !is_const || import.prefix.is_none() => Some(i),
                    _ => None,
                },
            };
            self.alias[index] = target;
        }

        let parent_rules: Vec<(String, usize, usize)> = self.out.units[parent]
            .rules
            .iter()
            .flat_map(|(n, o)| o.iter().map(move |&(arity, i)| (n.clone(), arity, i)))
            .filter(|&(_, _, i)| self.out.rules[i].unit == parent)
            .collect();
        for (name, arity, i) in parent_rules {
            let inner = match &import.prefix {
                Some(p) => name.strip_prefix(p.as_str()).and_then(|r| r.strip_prefix('.')),
                None => Some(name.as_str()),
            };
            if let Some(inner) = inner {
                self.replace_rule(child, inner, arity, i);
            }
        }

        let names = self.out.units[child].clone();
        let unit = &mut self.out.units[parent];
        for (n, e) in names.decls {
            unit.decls.entry(key(&n)).or_insert(e);
        }
        for (n, overloads) in names.funcs {
            let into = unit.funcs.entry(key(&n)).or_default();
            for (a, i) in overloads {
                add_overload(into, a, i);
            }
        }
        for (n, overloads) in names.rules {
            let into = unit.rules.entry(key(&n)).or_default();
            for (a, i) in overloads {
                add_overload(into, a, i);
            }
        }
        if let Some(p) = &import.prefix {
            unit.prefixes.push((p.clone(), child));
        }
    }

    /// Makes `name` (with `arity` parameters) in `unit` mean rule `index`, and likewise in the
    /// file that `name`'s prefix names.
    fn replace_rule(&mut self, unit: usize, name: &str, arity: usize, index: usize) {
        let overloads = self.out.units[unit].rules.entry(name.to_owned()).or_default();
        overloads.retain(|&(a, _)| a != arity);
        overloads.push((arity, index));
        if let Some((prefix, rest)) = name.split_once('.') {
            let inner = self.out.units[unit].prefixes.iter().find(|(p, _)| p == prefix).map(|&(_, u)| u);
            if let Some(inner) = inner {
                self.replace_rule(inner, rest, arity, index);
            }
        }
    }

    /// Drops the replaced declarations and renumbers the rest in every unit.
    fn finish(mut self) -> File {
        let alias = &self.alias;
        let last = |mut i: usize| {
            while let Some(j) = alias[i] {
                i = j;
            }
            i
        };
        let mut renumber = vec![usize::MAX; alias.len()];
        let mut kept = 0;
        for (i, a) in alias.iter().enumerate() {
            if a.is_none() {
                renumber[i] = kept;
                kept += 1;
            }
        }
        let decls = std::mem::take(&mut self.out.decls);
        self.out.decls = decls.into_iter().zip(alias).filter(|(_, a)| a.is_none()).map(|(d, _)| d).collect();
        for unit in &mut self.out.units {
            for entry in unit.decls.values_mut() {
                let i = renumber[last(entry.0)];
                *entry = (i, self.out.decls[i].is_const);
            }
        }
        self.out
    }
}
