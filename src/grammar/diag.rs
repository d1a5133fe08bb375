//! Diagnostics: a message at a source span, rendered with codespan-reporting as
//! `file:line:column: error: message`, followed by the source line, a caret and what was expected.

use codespan_reporting::diagnostic::{Diagnostic, Label};
use codespan_reporting::files::SimpleFile;
use codespan_reporting::term::{self, termcolor::NoColor, Chars, Config};

/// Byte range in the source file.
pub type Span = std::ops::Range<usize>;

#[derive(Clone, Debug, PartialEq)]
pub struct Diag {
    pub message: String,
    pub span: Span,
    /// Shown under the caret, e.g. "expected `-->`".
    pub expected: Option<String>,
    pub notes: Vec<String>,
}

impl Diag {
    pub fn new(message: impl Into<String>, span: Span) -> Self {
        Diag { message: message.into(), span, expected: None, notes: Vec::new() }
    }

    pub fn expected(mut self, what: impl Into<String>) -> Self {
        self.expected = Some(format!("expected {}", what.into()));
        self
    }

    pub fn note(mut self, note: impl Into<String>) -> Self {
        self.notes.push(note.into());
        self
    }
}

/// A diagnostic resolved to a position, for programs that inspect errors.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Location {
    pub file: String,
    /// 1-based.
    pub line: usize,
    /// 1-based, in characters.
    pub column: usize,
    pub message: String,
}

/// 1-based line and column of byte offset `at`.
pub fn line_col(src: &str, at: usize) -> (usize, usize) {
    let at = floor_char_boundary(src, at.min(src.len()));
    let before = &src[..at];
    let line = before.matches('\n').count() + 1;
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    (line, src[line_start..at].chars().count() + 1)
}

/// Longest source line an excerpt shows whole.
const EXCERPT_LINE: usize = 160;
/// Bytes of a longer line shown on each side of the span (and of the span itself).
const EXCERPT_CONTEXT: usize = 60;

/// The text the excerpt of span `start..end` of `src` is rendered from, and the span in it: `src`
/// itself, or, when the span's line is longer than `EXCERPT_LINE`, that line cut to a window
/// around the span (`...` where it was cut) behind as many empty lines as precede it, so the
/// excerpt keeps its line number and a 1 MB one-line file does not print a 1 MB message.
fn excerpt_text(src: &str, start: usize, end: usize) -> (std::borrow::Cow<'_, str>, usize, usize) {
    let line_start = src[..start].rfind('\n').map_or(0, |i| i + 1);
    let line_end = src[start..].find('\n').map_or(src.len(), |i| start + i);
    if line_end - line_start <= EXCERPT_LINE {
        return (std::borrow::Cow::Borrowed(src), start, end);
    }
    let from = floor_char_boundary(src, start.saturating_sub(EXCERPT_CONTEXT).max(line_start));
    let span_end = floor_char_boundary(src, end.min(start + EXCERPT_CONTEXT).min(line_end)).max(start);
    let to = floor_char_boundary(src, (span_end + EXCERPT_CONTEXT).min(line_end));
    let mut text = "\n".repeat(src[..line_start].matches('\n').count());
    if from > line_start {
        text.push_str("...");
    }
    let offset = text.len();
    text.push_str(&src[from..to]);
    if to < line_end {
        text.push_str("...");
    }
    (std::borrow::Cow::Owned(text), offset + (start - from), offset + (span_end - from))
}

/// The visible stand-in for a control character that would act on a terminal (an escape
/// sequence, a bell, a carriage return that overwrites the line), or `None` for text that may
/// be printed as it is. C0 controls and DEL show as their Unicode control pictures (ESC as
/// `␛`), C1 controls as `�`.
fn stand_in(c: char) -> Option<char> {
    match c {
        '\n' | '\t' => None,
        '\u{0}'..='\u{1f}' => char::from_u32(0x2400 + c as u32),
        '\u{7f}' => Some('\u{2421}'),
        '\u{80}'..='\u{9f}' => Some('\u{fffd}'),
        _ => None,
    }
}

/// `text` with every control character that would act on a terminal replaced by its visible
/// stand-in: rule files, names and messages are the user's input, and a diagnostic must not
/// clear the screen or set the window title when it is printed.
pub fn printable(text: &str) -> std::borrow::Cow<'_, str> {
    if !text.chars().any(|c| stand_in(c).is_some()) {
        return std::borrow::Cow::Borrowed(text);
    }
    std::borrow::Cow::Owned(text.chars().map(|c| stand_in(c).unwrap_or(c)).collect())
}

/// As [`printable`], with the byte offsets `start..end` of `text` moved to the same characters
/// of the result (a stand-in may be longer than what it replaces).
fn printable_span(text: &str, start: usize, end: usize) -> (std::borrow::Cow<'_, str>, usize, usize) {
    if !text.chars().any(|c| stand_in(c).is_some()) {
        return (std::borrow::Cow::Borrowed(text), start, end);
    }
    let mut out = String::with_capacity(text.len() + 16);
    let (mut new_start, mut new_end) = (None, None);
    for (i, c) in text.char_indices() {
        if i >= start && new_start.is_none() {
            new_start = Some(out.len());
        }
        if i >= end && new_end.is_none() {
            new_end = Some(out.len());
        }
        out.push(stand_in(c).unwrap_or(c));
    }
    let new_start = new_start.unwrap_or(out.len());
    let new_end = new_end.unwrap_or(out.len());
    (std::borrow::Cow::Owned(out), new_start, new_end)
}

fn floor_char_boundary(s: &str, mut i: usize) -> usize {
    while !s.is_char_boundary(i) {
        i -= 1;
    }
    i
}

/// The rule file and the files it imports, as one space of byte offsets: each file's spans start
/// at its `base`, so a span says which file it belongs to.
#[derive(Clone, Debug)]
pub struct Sources {
    files: Vec<SourceFile>,
}

#[derive(Clone, Debug)]
struct SourceFile {
    name: String,
    base: usize,
    text: String,
}

impl Sources {
    pub fn new(name: &str, text: &str) -> Sources {
        Sources { files: vec![SourceFile { name: name.to_owned(), base: 0, text: text.to_owned() }] }
    }

    /// Adds an imported file; returns the offset its spans start at.
    pub fn add(&mut self, name: &str, text: &str) -> usize {
        let last = self.files.last().expect("Sources holds the rule file");
        let base = last.base + last.text.len() + 1;
        self.files.push(SourceFile { name: name.to_owned(), base, text: text.to_owned() });
        base
    }

    /// The file holding offset `at`, and `at` within it.
    fn file_at(&self, at: usize) -> (&SourceFile, usize) {
        let i = self.files.partition_point(|f| f.base <= at).saturating_sub(1);
        let f = &self.files[i];
        (f, at - f.base.min(at))
    }
}

pub fn locate(sources: &Sources, d: &Diag) -> Location {
    let (f, at) = sources.file_at(d.span.start);
    let (line, column) = line_col(&f.text, at);
    Location { file: f.name.clone(), line, column, message: d.message.clone() }
}

/// Renders every diagnostic, without colours, each headed by `file:line:column: error: message`.
pub fn render(sources: &Sources, diags: &[Diag]) -> String {
    let config = Config { chars: Chars::ascii(), ..Config::default() };
    let mut out = String::new();
    for d in diags {
        let loc = locate(sources, d);
        let message = printable(&d.message);
        out.push_str(&format!("{}:{}:{}: error: {message}\n", printable(&loc.file), loc.line, loc.column));
        let (f, at) = sources.file_at(d.span.start);
        let src = &f.text;
        let start = floor_char_boundary(src, at.min(src.len()));
        let end = floor_char_boundary(src, (d.span.end - f.base.min(d.span.end)).clamp(start, src.len()));
        let (text, start, end) = excerpt_text(src, start, end);
        let (text, start, end) = printable_span(&text, start, end);
        let files = SimpleFile::new(&f.name, text.as_ref());
        let mut label = Label::primary((), start..end);
        if let Some(e) = &d.expected {
            label = label.with_message(printable(e));
        }
        let notes = d.notes.iter().map(|n| printable(n).into_owned()).collect();
        let diagnostic = Diagnostic::error().with_message(message).with_labels(vec![label]).with_notes(notes);
        let mut buf = NoColor::new(Vec::new());
        if term::emit(&mut buf, &config, &files, &diagnostic).is_ok() {
            // codespan repeats the header as `error: message` and ` --> file:line:column`; the
            // line above already says both, so only the source excerpt is kept.
            let rendered = String::from_utf8_lossy(&buf.into_inner()).into_owned();
            let excerpt = rendered.split_once("-->").and_then(|(_, rest)| rest.split_once('\n')).map_or("", |(_, e)| e);
            out.push_str(excerpt);
        } else if let Some(e) = &d.expected {
            out.push_str(&format!("  {}\n", printable(e)));
        }
    }
    while out.ends_with('\n') {
        out.pop();
    }
    out
}
