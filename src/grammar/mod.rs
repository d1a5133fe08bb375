//! The rule language: CityEngine's CGA as rules/README.md documents it, turned into [`Model`]s.
//!
//! [`RuleSet::load`] lexes, parses and checks a `.cga` file (all names resolved, argument counts
//! checked, attribute defaults evaluated); [`RuleSet::derive`] runs it on a start shape. A
//! derivation is a pure function of (rules, parameter values, start shape, seed).

mod ast;
mod budget;
mod check;
mod csg;
mod derive;
mod diag;
mod eval;
mod faces;
mod footprint;
mod geom;
mod imports;
mod inner_rect;
mod lexer;
mod library;
mod material;
mod ops;
mod parser;
mod perimeter;
mod primitives;
mod reduce;
mod rng;
mod skeleton;
mod start;
mod trim;
mod workspace;

pub use diag::Location;
pub use footprint::{Footprint, FootprintError};
pub use workspace::Workspace;

use crate::model::Model;
use std::collections::{BTreeMap, HashMap};
use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::sync::{Arc, Mutex};

/// A value of an attribute, constant, rule parameter or expression.
#[derive(Clone, Debug, PartialEq)]
pub enum Value {
    Num(f64),
    Str(Arc<str>),
    Bool(bool),
    /// A CGA array (`float[]`, `string[]` or `bool[]`).
    Array(Arc<Array>),
}

/// The element type of an array.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ElemType {
    Num,
    Str,
    Bool,
}

/// A CGA array: scalars of one type, row-major. A 1-D array (`[a, b, c]`) has no column count
/// and counts as one column of `items.len()` rows for `nRows`/`nColumns`; a 2-D one
/// (`[a, b ; c, d]`) has `cols` columns.
#[derive(Clone, Debug, PartialEq)]
pub struct Array {
    pub elem: ElemType,
    pub items: Vec<Value>,
    pub cols: Option<usize>,
}

impl Array {
    pub fn rows(&self) -> usize {
        match self.cols {
            Some(0) => 0,
            Some(c) => self.items.len() / c,
            None => self.items.len(),
        }
    }

    pub fn columns(&self) -> usize {
        self.cols.unwrap_or(1)
    }
}

impl Value {
    pub fn type_name(&self) -> &'static str {
        match self {
            Value::Num(_) => "number",
            Value::Str(_) => "string",
            Value::Bool(_) => "boolean",
            Value::Array(a) => match a.elem {
                ElemType::Num => "float array",
                ElemType::Str => "string array",
                ElemType::Bool => "boolean array",
            },
        }
    }

    fn same_type(&self, other: &Value) -> bool {
        match (self, other) {
            (Value::Array(a), Value::Array(b)) => a.elem == b.elem,
            _ => std::mem::discriminant(self) == std::mem::discriminant(other),
        }
    }
}

impl fmt::Display for Value {
    /// As CGA prints values: an array as `(3)[a,b,c]`, a 2-D one as `(RxC)` and one line per
    /// row, its columns right-aligned.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            // CGA writes not-a-number as `nan`.
            Value::Num(n) if n.is_nan() => f.write_str("nan"),
            Value::Num(n) => write!(f, "{n}"),
            Value::Str(s) => f.write_str(s),
            Value::Bool(b) => write!(f, "{b}"),
            Value::Array(a) => match a.cols {
                None => {
                    let items: Vec<String> = a.items.iter().map(Value::to_string).collect();
                    write!(f, "({})[{}]", items.len(), items.join(","))
                }
                Some(cols) => {
                    write!(f, "({}x{cols})", a.rows())?;
                    let cells: Vec<String> = a.items.iter().map(Value::to_string).collect();
                    let width = |c: usize| {
                        cells.iter().skip(c).step_by(cols.max(1)).map(|s| s.chars().count()).max().unwrap_or(0)
                    };
                    let widths: Vec<usize> = (0..cols).map(width).collect();
                    for row in cells.chunks(cols.max(1)) {
                        f.write_str("\n")?;
                        let line: Vec<String> =
                            row.iter().zip(&widths).map(|(cell, w)| format!("{cell:>w$}", w = *w)).collect();
                        f.write_str(&line.join("  "))?;
                    }
                    Ok(())
                }
            },
        }
    }
}

impl serde::Serialize for Value {
    /// An array as a JSON list, a 2-D one as a list of rows.
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeSeq;
        match self {
            Value::Num(n) => s.serialize_f64(*n),
            Value::Str(v) => s.serialize_str(v),
            Value::Bool(b) => s.serialize_bool(*b),
            Value::Array(a) => match a.cols {
                None => s.collect_seq(&a.items),
                Some(cols) => {
                    let mut seq = s.serialize_seq(Some(a.rows()))?;
                    for row in a.items.chunks(cols.max(1)) {
                        seq.serialize_element(row)?;
                    }
                    seq.end()
                }
            },
        }
    }
}

/// How CityEngine's inspector shows an attribute, from its annotations.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct AttrUi {
    pub name: String,
    pub hidden: bool,
    pub group: Option<String>,
    pub order: Option<f64>,
    pub description: Option<String>,
}

/// Attribute name → value, for every attribute of a rule set.
pub type ParamValues = BTreeMap<String, Value>;

#[derive(Clone, Debug, PartialEq)]
pub enum ParamKind {
    /// Sampled uniformly in [min, max]; as integers when `integer`.
    Numeric { min: f64, max: f64, integer: bool },
    /// Sampled uniformly among the values.
    Enum { values: Vec<Value> },
}

/// One `@Range` attribute: the sampled parameter space.
#[derive(Clone, Debug, PartialEq)]
pub struct ParamSpec {
    pub name: String,
    pub kind: ParamKind,
    pub default: Value,
}

/// The start shapes (rules/README.md, "Start shapes").
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum StartShape {
    Point,
    LineS,
    LineM,
    LineL,
    RectS,
    RectM,
    RectL,
    CubeS,
    CubeM,
    CubeL,
    /// The shape of a file (`--start FILE.obj|FILE.geojson`), given when the rule file loads.
    Footprint,
}

impl StartShape {
    pub const ALL: [StartShape; 10] = [
        StartShape::Point,
        StartShape::LineS,
        StartShape::LineM,
        StartShape::LineL,
        StartShape::RectS,
        StartShape::RectM,
        StartShape::RectL,
        StartShape::CubeS,
        StartShape::CubeM,
        StartShape::CubeL,
    ];

    pub fn name(self) -> &'static str {
        match self {
            StartShape::Point => "Point",
            StartShape::LineS => "LineS",
            StartShape::LineM => "LineM",
            StartShape::LineL => "LineL",
            StartShape::RectS => "RectS",
            StartShape::RectM => "RectM",
            StartShape::RectL => "RectL",
            StartShape::CubeS => "CubeS",
            StartShape::CubeM => "CubeM",
            StartShape::CubeL => "CubeL",
            StartShape::Footprint => "Footprint",
        }
    }

    /// Side or length in metres (0 for `Point` and a footprint).
    pub fn size(self) -> f64 {
        match self {
            StartShape::Point | StartShape::Footprint => 0.0,
            StartShape::LineS | StartShape::RectS | StartShape::CubeS => 10.0,
            StartShape::LineM | StartShape::RectM | StartShape::CubeM => 30.0,
            StartShape::LineL | StartShape::RectL | StartShape::CubeL => 100.0,
        }
    }
}

impl fmt::Display for StartShape {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

#[derive(Debug, thiserror::Error)]
#[error("unknown start shape `{0}` (expected Point, LineS, LineM, LineL, RectS, RectM, RectL, CubeS, CubeM or CubeL)")]
pub struct UnknownStartShape(pub String);

impl FromStr for StartShape {
    type Err = UnknownStartShape;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        StartShape::ALL.into_iter().find(|k| k.name() == s).ok_or_else(|| UnknownStartShape(s.to_owned()))
    }
}

/// Largest rule file that is read. Parsing holds the tokens and the syntax tree of the whole
/// file, a few dozen bytes per input byte, so the limit keeps a rule file's memory bounded.
pub const MAX_RULE_FILE_BYTES: u64 = 8 << 20;

/// Limits that stop runaway derivations: depth, shapes, faces, work and bytes of values alive
/// (rules/README.md, "Determinism and limits"; docs/limits.md).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Limits {
    pub max_depth: usize,
    pub max_shapes: usize,
    pub max_faces: usize,
    /// Work units of one derivation (see `budget`): expressions evaluated, elements and bytes of
    /// large values made, vertices operations work on.
    pub max_work: u64,
    /// Bytes of strings, arrays, attribute tables and geometry one derivation holds alive at once.
    pub max_value_bytes: usize,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_depth: 256,
            max_shapes: 1_000_000,
            max_faces: 4_000_000,
            max_work: 1 << 28,
            max_value_bytes: 1 << 30,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum GrammarError {
    #[error("cannot read rule file {}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    #[error("cannot read rule file {0}")]
    Read(crate::files::InputError),
    /// Lexical, syntax and check errors of a rule file; `rendered` holds all of them.
    #[error("{rendered}")]
    Syntax { locations: Vec<Location>, rendered: String },
    /// An error while deriving a model, at the rule item that caused it.
    #[error("{rendered}")]
    Runtime { location: Location, rule: String, rendered: String },
    /// A bad parameter name or value (from the command line or a sampler).
    #[error("{0}")]
    Param(String),
}

impl GrammarError {
    /// Where the error points, one entry per reported diagnostic.
    pub fn locations(&self) -> Vec<Location> {
        match self {
            GrammarError::Syntax { locations, .. } => locations.clone(),
            GrammarError::Runtime { location, .. } => vec![location.clone()],
            GrammarError::Io { .. } | GrammarError::Read(_) | GrammarError::Param(_) => Vec::new(),
        }
    }
}

const LEGACY_ENCODING_NOTE: &str =
    "the file is not UTF-8: read as Windows-1252 (Latin-1), as older CityEngine versions wrote it";

/// The text of a rule file: UTF-8, or else (files older CityEngine versions saved in the system's
/// 8-bit code page) Windows-1252, which maps every byte to a character, so this never fails.
/// Returns whether the legacy encoding was used.
fn decode_rule_text(bytes: Vec<u8>) -> (String, bool) {
    match String::from_utf8(bytes) {
        Ok(text) => (text, false),
        Err(e) => (e.into_bytes().iter().map(|&b| windows_1252(b)).collect(), true),
    }
}

/// One byte of Windows-1252; the five bytes it leaves undefined map to the C1 controls as in Latin-1.
fn windows_1252(b: u8) -> char {
    const HIGH: [char; 32] = [
        '\u{20ac}', '\u{81}', '\u{201a}', '\u{192}', '\u{201e}', '\u{2026}', '\u{2020}', '\u{2021}', '\u{2c6}',
        '\u{2030}', '\u{160}', '\u{2039}', '\u{152}', '\u{8d}', '\u{17d}', '\u{8f}', '\u{90}', '\u{2018}', '\u{2019}',
        '\u{201c}', '\u{201d}', '\u{2022}', '\u{2013}', '\u{2014}', '\u{2dc}', '\u{2122}', '\u{161}', '\u{203a}',
        '\u{153}', '\u{9d}', '\u{17e}', '\u{178}',
    ];
    match b {
        0x80..=0x9f => HIGH[usize::from(b - 0x80)],
        _ => char::from(b),
    }
}

/// What a derivation's `print` and `report` operations gave, in derivation order, and the
/// values of its attributes (`RuleSet::derive_traced`).
#[derive(Clone, Debug, Default)]
pub struct Trace {
    pub prints: Vec<String>,
    pub reports: Vec<(String, Value)>,
    pub attributes: Vec<(String, Value)>,
    /// Work units the derivation spent, of its budget `Limits::max_work`.
    pub work: u64,
}

impl Trace {
    /// The reports as PRT aggregates them: per key, the count `n` and, of number and boolean
    /// values (true is 1), `sum`, `avg`, `min` and `max`; string values are listed.
    pub fn report_summary(&self) -> serde_json::Value {
        let mut by_key: BTreeMap<&str, Vec<&Value>> = BTreeMap::new();
        for (k, v) in &self.reports {
            by_key.entry(k).or_default().push(v);
        }
        let summary = by_key
            .into_iter()
            .map(|(k, vs)| {
                let numbers: Vec<f64> = vs
                    .iter()
                    .filter_map(|v| match v {
                        Value::Num(n) => Some(*n),
                        Value::Bool(b) => Some(f64::from(u8::from(*b))),
                        _ => None,
                    })
                    .collect();
                let entry = if numbers.len() == vs.len() {
                    let sum: f64 = numbers.iter().sum();
                    serde_json::json!({
                        "n": vs.len(), "sum": sum, "avg": sum / vs.len() as f64,
                        "min": numbers.iter().copied().fold(f64::INFINITY, f64::min),
                        "max": numbers.iter().copied().fold(f64::NEG_INFINITY, f64::max),
                    })
                } else {
                    serde_json::json!({"n": vs.len(), "values": vs.iter().map(|v| v.to_string()).collect::<Vec<_>>()})
                };
                (k.to_owned(), entry)
            })
            .collect::<serde_json::Map<_, _>>();
        serde_json::Value::Object(summary)
    }
}

/// How [`RuleSet::load_with`] loads a rule file.
#[derive(Clone, Debug, Default)]
pub struct LoadOptions {
    /// The workspace root (`--workspace`); default: found from the rule file's folders.
    pub workspace: Option<PathBuf>,
    /// The start shape of every derivation (`--start FILE`), instead of the `@StartShape` list.
    pub footprint: Option<Footprint>,
    /// A built-in start shape for every derivation (`--start NAME`), instead of the list.
    pub start_shape: Option<StartShape>,
    /// The start rule (`--start-rule NAME`, or PRT's `STYLE$NAME`), instead of the `@StartRule`.
    pub start_rule: Option<String>,
    /// The style (`--style NAME`, or the `STYLE$` of the start rule): its attributes and rules
    /// replace the Default style's of the same names.
    pub style: Option<String>,
}

impl LoadOptions {
    /// The style asked for: `style`, or the prefix of a PRT start rule `STYLE$Rule`; both given,
    /// they must agree.
    fn chosen_style(&self) -> Result<Option<&str>, GrammarError> {
        let from_rule = self.start_rule.as_deref().and_then(|r| r.split_once('$')).map(|(s, _)| s);
        match (self.style.as_deref(), from_rule) {
            (Some(a), Some(b)) if a != b => {
                Err(GrammarError::Param(format!("--style {a} and the start rule's style `{b}$` disagree")))
            }
            (a, b) => Ok(a.or(b)),
        }
    }
}

/// Loaded assets (normalized geometry and natural size) by canonical path; failures are kept as
/// their message so a missing asset is reported the same way every time.
type AssetCache = Mutex<HashMap<PathBuf, Result<Arc<(geom::Geometry, glam::DVec3)>, String>>>;

/// A checked rule file, ready to derive models. It is `Sync`: derive many models in parallel.
#[derive(Debug)]
pub struct RuleSet {
    file_name: String,
    /// The rule file and the files it imports, for diagnostics.
    sources: diag::Sources,
    /// Where the file's imports and assets resolve.
    workspace: Workspace,
    /// The start shape read from a file, if one was given.
    footprint: Option<Footprint>,
    file: ast::File,
    params: Vec<ParamSpec>,
    start_shapes: Vec<StartShape>,
    /// Default value of every declaration (attributes and constants), in declaration order.
    defaults: Vec<Value>,
    /// Declarations in dependency order (constants are evaluated in it).
    order: Vec<usize>,
    /// Declaration index of each attribute (not constant) by name: parameter values are
    /// checked per derivation, and a file may have tens of thousands of attributes.
    attr_index: HashMap<String, usize>,
    start_rule: usize,
    assets: AssetCache,
    /// Warnings raised while deriving (a missing asset), each once.
    warnings: Mutex<std::collections::BTreeSet<String>>,
    /// The places derivations have warned about ([`RuleSet::warn_from`]).
    warned_at: Mutex<std::collections::HashSet<(usize, usize)>>,
}

impl RuleSet {
    /// Reads, parses and checks a rule file (a regular file of at most [`MAX_RULE_FILE_BYTES`]);
    /// its imports and assets resolve in the CityEngine workspace it sits in ([`Workspace::find`]).
    pub fn load(path: &Path) -> Result<RuleSet, GrammarError> {
        RuleSet::load_with(path, &LoadOptions::default())
    }

    /// As [`RuleSet::load`], with a workspace, start shape or start rule of the caller's.
    pub fn load_with(path: &Path, options: &LoadOptions) -> Result<RuleSet, GrammarError> {
        let bytes = crate::files::read_regular(path, MAX_RULE_FILE_BYTES).map_err(GrammarError::Read)?;
        let (source, legacy) = decode_rule_text(bytes);
        let found = match &options.workspace {
            Some(root) => Workspace::at(root, path)
                .map_err(|_| GrammarError::Param(format!("--workspace {}: not a folder", root.display())))?,
            None => Workspace::find(path)
                .map_err(|_| GrammarError::Param(format!("{}: cannot find the rule file's folder", path.display())))?,
        };
        let dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
        let mut rules = RuleSet::parse_in(&source, &path.display().to_string(), &dir, found, options)?;
        if legacy {
            rules.file.notes.retain(|n| n.message != LEGACY_ENCODING_NOTE);
            rules.file.notes.insert(0, diag::Diag::new(LEGACY_ENCODING_NOTE, 0..0));
        }
        Ok(rules)
    }

    /// Parses and checks rule text named `file_name` in folder `base_dir`, which is its workspace
    /// and project: imports and assets resolve inside it.
    pub fn parse(source: &str, file_name: &str, base_dir: &Path) -> Result<RuleSet, GrammarError> {
        RuleSet::parse_with(source, file_name, base_dir, &LoadOptions::default())
    }

    /// As [`RuleSet::parse`], with a start shape or start rule of the caller's (`options`'s
    /// workspace is ignored: `base_dir` is the workspace).
    pub fn parse_with(
        source: &str,
        file_name: &str,
        base_dir: &Path,
        options: &LoadOptions,
    ) -> Result<RuleSet, GrammarError> {
        RuleSet::parse_in(source, file_name, base_dir, Workspace::folder_or_nothing(base_dir), options)
    }

    fn parse_in(
        source: &str,
        file_name: &str,
        dir: &Path,
        workspace: Workspace,
        options: &LoadOptions,
    ) -> Result<RuleSet, GrammarError> {
        let mut diags = Vec::new();
        let mut sources = diag::Sources::new(file_name, source);
        let tokens = lexer::lex(source, &mut diags);
        let style = options.chosen_style()?;
        let mut file = parser::parse(&tokens, &mut diags, style);
        if let Some(name) = style.filter(|s| *s != "Default" && diags.is_empty()) {
            if !file.styles.iter().any(|s| s == name) {
                let known = std::iter::once("Default").chain(file.styles.iter().map(String::as_str));
                return Err(GrammarError::Param(format!(
                    "{file_name} has no style `{name}` (its styles: {})",
                    known.collect::<Vec<_>>().join(", ")
                )));
            }
        }
        if diags.is_empty() {
            let path = dir.join(Path::new(file_name).file_name().unwrap_or_default());
            file = imports::resolve(file, &path, dir, &workspace, &mut sources, &mut diags);
        }
        let start = check::StartChoice {
            workspace: &workspace,
            footprint: options.footprint.as_ref(),
            shape: options.start_shape,
            rule: options.start_rule.as_deref(),
        };
        let checked = if diags.is_empty() { check::check(&mut file, &mut diags, start) } else { None };
        match checked {
            Some(c) if diags.is_empty() => {
                let located = c.warnings.iter().map(|d| {
                    let loc = diag::locate(&sources, d);
                    let message = diag::printable(&d.message);
                    format!("{}:{}:{}: warning: {message}", diag::printable(&loc.file), loc.line, loc.column)
                });
                let plain = c.file_warnings.iter().map(|m| format!("{file_name}: warning: {}", diag::printable(m)));
                let warnings = located.chain(plain).collect();
                let attrs = file.decls.iter().enumerate().filter(|(_, d)| !d.is_const);
                let attr_index = attrs.map(|(i, d)| (d.name.clone(), i)).collect();
                Ok(RuleSet {
                    file_name: file_name.to_owned(),
                    sources,
                    workspace,
                    footprint: options.footprint.clone(),
                    file,
                    params: c.params,
                    start_shapes: c.start_shapes,
                    defaults: c.defaults,
                    order: c.order,
                    attr_index,
                    start_rule: c.start_rule,
                    assets: Mutex::new(HashMap::new()),
                    warnings: Mutex::new(warnings),
                    warned_at: Mutex::new(Default::default()),
                })
            }
            _ => {
                // The checks may find many more (a rule defined a million times); locating each
                // costs a pass over the source, so only the first ones are reported.
                diags.truncate(parser::MAX_ERRORS);
                Err(GrammarError::Syntax {
                    locations: diags.iter().map(|d| diag::locate(&sources, d)).collect(),
                    rendered: diag::render(&sources, &diags),
                })
            }
        }
    }

    pub fn file_name(&self) -> &str {
        &self.file_name
    }

    /// What the file uses that this engine skips or approximates, and undefined rules read as leaf
    /// shapes: one `file:line:column: note: ...` line per kind.
    pub fn notes(&self) -> Vec<String> {
        self.file
            .notes
            .iter()
            .map(|d| {
                let loc = diag::locate(&self.sources, d);
                format!("{}:{}:{}: note: {}", loc.file, loc.line, loc.column, d.message)
            })
            .collect()
    }

    /// Warnings from loading (a default outside its `@Range`) and from derivations so far (missing
    /// assets), each once, sorted: `file[:line:column]: warning: ...` lines.
    pub fn warnings(&self) -> Vec<String> {
        self.warnings.lock().unwrap_or_else(|p| p.into_inner()).iter().cloned().collect()
    }

    /// A warning of a derivation, at a place in the rule files where there is one
    /// (`file:line:column: warning: ...`). A place is located once: a warning inside a loop of
    /// shapes costs a set lookup after the first.
    fn warn_from(&self, span: Option<&ast::Span>, message: String) {
        let Some(span) = span else {
            let line = format!("{}: warning: {}", self.file_name, diag::printable(&message));
            self.warnings.lock().unwrap_or_else(|p| p.into_inner()).insert(line);
            return;
        };
        if !self.warned_at.lock().unwrap_or_else(|p| p.into_inner()).insert((span.start, span.end)) {
            return;
        }
        let loc = diag::locate(&self.sources, &diag::Diag::new(message, span.clone()));
        let line = format!(
            "{}:{}:{}: warning: {}",
            diag::printable(&loc.file),
            loc.line,
            loc.column,
            diag::printable(&loc.message)
        );
        self.warnings.lock().unwrap_or_else(|p| p.into_inner()).insert(line);
    }

    /// The inspector annotations (`@Hidden`, `@Group`, `@Order`, `@Description`) of every attribute.
    pub fn attr_ui(&self) -> Vec<AttrUi> {
        self.file
            .decls
            .iter()
            .filter(|d| !d.is_const)
            .map(|d| AttrUi {
                name: d.name.clone(),
                hidden: d.ui.hidden,
                group: d.ui.group.clone(),
                order: d.ui.order,
                description: d.ui.description.clone(),
            })
            .collect()
    }

    /// The `@Range` attributes in declaration order.
    pub fn params(&self) -> &[ParamSpec] {
        &self.params
    }

    /// The `@StartShape` list (or `[RectM]`); the first is the default model's.
    pub fn start_shapes(&self) -> &[StartShape] {
        &self.start_shapes
    }

    /// Every attribute (ranged or not) with its default.
    pub fn default_values(&self) -> ParamValues {
        self.file
            .decls
            .iter()
            .zip(&self.defaults)
            .filter(|(d, _)| !d.is_const)
            .map(|(d, v)| (d.name.clone(), v.clone()))
            .collect()
    }

    /// Sets attribute `name` from its text form, typed by the attribute's default value.
    pub fn set_param(&self, values: &mut ParamValues, name: &str, text: &str) -> Result<(), GrammarError> {
        let Some(&index) = self.attr_index.get(name) else {
            let known: Vec<&str> = self.file.decls.iter().filter(|d| !d.is_const).map(|d| d.name.as_str()).collect();
            return Err(GrammarError::Param(format!(
                "unknown parameter `{name}` in {} (attributes: {})",
                self.file_name,
                if known.is_empty() { "none".to_owned() } else { known.join(", ") }
            )));
        };
        let text = text.trim();
        let value = match &self.defaults[index] {
            Value::Num(_) => match text.parse::<f64>() {
                Ok(n) if n.is_finite() => Value::Num(n),
                _ => return Err(GrammarError::Param(format!("parameter `{name}` is a number, got `{text}`"))),
            },
            Value::Bool(_) => match text {
                "true" => Value::Bool(true),
                "false" => Value::Bool(false),
                _ => {
                    return Err(GrammarError::Param(format!(
                        "parameter `{name}` is a boolean (true or false), got `{text}`"
                    )))
                }
            },
            Value::Str(_) => Value::Str(Arc::from(text.trim_matches('"'))),
            Value::Array(_) => {
                return Err(GrammarError::Param(format!(
                    "parameter `{name}` is an array, which keeps its default (array attributes are not set)"
                )))
            }
        };
        if let Some(spec) = self.params.iter().find(|p| p.name == name) {
            match &spec.kind {
                ParamKind::Numeric { integer: true, .. } => {
                    if let Value::Num(n) = value {
                        if n.fract() != 0.0 {
                            return Err(GrammarError::Param(format!("parameter `{name}` is an integer, got `{text}`")));
                        }
                    }
                }
                ParamKind::Enum { values: allowed } => {
                    if !allowed.contains(&value) {
                        let list: Vec<String> = allowed.iter().map(|v| v.to_string()).collect();
                        return Err(GrammarError::Param(format!(
                            "parameter `{name}` must be one of {}, got `{text}`",
                            list.join(", ")
                        )));
                    }
                }
                ParamKind::Numeric { .. } => {}
            }
        }
        values.insert(name.to_owned(), value);
        Ok(())
    }

    /// Draws every `@Range` attribute uniformly; the others keep their defaults.
    pub fn sample_values(&self, rng: &mut impl rand::Rng) -> ParamValues {
        let mut values = self.default_values();
        for p in &self.params {
            let v = match &p.kind {
                ParamKind::Numeric { min, max, integer: true } => {
                    Value::Num(rng.gen_range(*min as i64..=*max as i64) as f64)
                }
                ParamKind::Numeric { min, max, .. } => Value::Num(uniform_between(rng, *min, *max)),
                ParamKind::Enum { values } => values[rng.gen_range(0..values.len())].clone(),
            };
            values.insert(p.name.clone(), v);
        }
        values
    }

    /// Derives one model. `values` may omit attributes (they take their defaults).
    pub fn derive(
        &self,
        values: &ParamValues,
        start: StartShape,
        seed: u64,
        limits: &Limits,
    ) -> Result<Model, GrammarError> {
        self.check_values(values)?;
        derive::run(self, values, start, seed, limits, false).map(|(m, _)| m).map_err(|e| self.runtime_error(e))
    }

    /// Every value names an attribute of the file and has its type.
    fn check_values(&self, values: &ParamValues) -> Result<(), GrammarError> {
        for (name, v) in values {
            match self.attr_index.get(name).copied() {
                None => return Err(GrammarError::Param(format!("unknown parameter `{name}` in {}", self.file_name))),
                Some(i) if !self.defaults[i].same_type(v) => {
                    return Err(GrammarError::Param(format!(
                        "parameter `{name}` is a {}, got a {}",
                        self.defaults[i].type_name(),
                        v.type_name()
                    )))
                }
                Some(_) => {}
            }
        }
        Ok(())
    }

    /// As [`RuleSet::derive`], also keeping what the derivation's `print`s and `report`s gave
    /// and its attributes' values.
    pub fn derive_traced(
        &self,
        values: &ParamValues,
        start: StartShape,
        seed: u64,
        limits: &Limits,
    ) -> Result<(Model, Trace), GrammarError> {
        self.check_values(values)?;
        let (model, trace) = derive::run(self, values, start, seed, limits, true).map_err(|e| self.runtime_error(e))?;
        Ok((model, trace.unwrap_or_default()))
    }

    fn runtime_error(&self, e: derive::RuntimeError) -> GrammarError {
        let d = e.diag.note(format!("while deriving rule `{}`", e.rule));
        GrammarError::Runtime {
            location: diag::locate(&self.sources, &d),
            rule: e.rule,
            rendered: diag::render(&self.sources, &[d]),
        }
    }
}

/// A uniform draw from `lo..=hi` (`lo` if the range is empty). A range wider than the largest
/// float (`@Range(-1e308, 1e308)`) is drawn as a blend of its ends, which cannot overflow.
pub fn uniform_between(rng: &mut impl rand::Rng, lo: f64, hi: f64) -> f64 {
    // `hi <= lo`, or either is NaN: an empty range.
    if hi.partial_cmp(&lo) != Some(std::cmp::Ordering::Greater) {
        return lo;
    }
    if (hi - lo).is_finite() {
        return rng.gen_range(lo..=hi);
    }
    let t: f64 = rng.gen();
    (lo + t * hi - t * lo).clamp(lo, hi)
}

/// The sampled parameter space of `rules` as JSON: `params` (name, kind, range or values,
/// default) and `start_shapes`.
pub fn parameter_space(rules: &RuleSet) -> serde_json::Value {
    let params: Vec<serde_json::Value> = rules
        .params()
        .iter()
        .map(|p| match &p.kind {
            ParamKind::Numeric { min, max, integer } => serde_json::json!({
                "name": p.name, "kind": if *integer { "integer" } else { "number" },
                "min": min, "max": max, "default": p.default,
            }),
            ParamKind::Enum { values } => {
                serde_json::json!({"name": p.name, "kind": "enum", "values": values, "default": p.default})
            }
        })
        .collect();
    let starts: Vec<&str> = rules.start_shapes().iter().map(|s| s.name()).collect();
    serde_json::json!({"params": params, "start_shapes": starts})
}

/// Decimals that show a value of a numeric range to about a hundredth of its width: a range
/// 20..80 gets 1 (`42.3`), 0.7..0.95 gets 3 (`0.844`); integer ranges get 0.
pub fn range_decimals(min: f64, max: f64, integer: bool) -> usize {
    let width = max - min;
    if integer || !width.is_finite() || width <= 0.0 {
        return 0;
    }
    (2.0 - width.log10().floor()).clamp(0.0, 12.0) as usize
}
