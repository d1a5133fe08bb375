//! Tokens of the rule language, each with its byte span.

use super::ast::Span;
use super::diag::Diag;

#[derive(Clone, Debug, PartialEq)]
pub enum Tok {
    Ident(String),
    Num(f64),
    Str(String),
    Arrow,
    LParen,
    RParen,
    LBrace,
    RBrace,
    LBracket,
    RBracket,
    Comma,
    /// `;`: separates the rows of an array literal.
    Semicolon,
    Colon,
    Pipe,
    Star,
    Plus,
    Minus,
    Slash,
    Percent,
    Quote,
    Tilde,
    Assign,
    EqEq,
    NotEq,
    Lt,
    Le,
    Gt,
    Ge,
    AndAnd,
    OrOr,
    Bang,
    At,
    /// A lone `.`: the end of a leaf successor `Name.`.
    Dot,
    /// `^`: only inside annotations CityEngine's inspector reads (`@Handle(shape=A^4)`).
    Caret,
    /// An element-wise comparison of arrays: `.==`, `.!=`, `.<`, `.<=`, `.>` or `.>=`.
    Each(&'static str),
    Question,
    Eof,
}

impl Tok {
    /// How the token is named in "expected ..., found ..." messages.
    pub fn describe(&self) -> String {
        match self {
            Tok::Ident(s) => format!("`{s}`"),
            Tok::Num(n) => format!("number `{n}`"),
            Tok::Str(s) => format!("string \"{s}\""),
            Tok::Eof => "end of file".to_owned(),
            other => format!("`{}`", other.symbol()),
        }
    }

    fn symbol(&self) -> &'static str {
        match self {
            Tok::Arrow => "-->",
            Tok::LParen => "(",
            Tok::RParen => ")",
            Tok::LBrace => "{",
            Tok::RBrace => "}",
            Tok::LBracket => "[",
            Tok::RBracket => "]",
            Tok::Comma => ",",
            Tok::Semicolon => ";",
            Tok::Colon => ":",
            Tok::Pipe => "|",
            Tok::Star => "*",
            Tok::Plus => "+",
            Tok::Minus => "-",
            Tok::Slash => "/",
            Tok::Percent => "%",
            Tok::Quote => "'",
            Tok::Tilde => "~",
            Tok::Assign => "=",
            Tok::EqEq => "==",
            Tok::NotEq => "!=",
            Tok::Lt => "<",
            Tok::Le => "<=",
            Tok::Gt => ">",
            Tok::Ge => ">=",
            Tok::AndAnd => "&&",
            Tok::OrOr => "||",
            Tok::Bang => "!",
            Tok::At => "@",
            Tok::Dot => ".",
            Tok::Question => "?",
            Tok::Each(symbol) => symbol,
            Tok::Caret => "^",
            Tok::Ident(_) | Tok::Num(_) | Tok::Str(_) | Tok::Eof => "",
        }
    }
}

#[derive(Clone, Debug)]
pub struct Token {
    pub tok: Tok,
    pub span: Span,
}

/// The text of a string literal between its quotes: `\"`, `\\`, `\n`, `\t`, `\r` and `\'`
/// are the characters they name; any other backslash stays as written (Windows paths).
fn unescape(raw: &str) -> String {
    if !raw.contains('\\') {
        return raw.to_owned();
    }
    let mut out = String::with_capacity(raw.len());
    let mut chars = raw.chars();
    while let Some(c) = chars.next() {
        if c != '\\' {
            out.push(c);
            continue;
        }
        match chars.next() {
            Some('"') => out.push('"'),
            Some('\\') => out.push('\\'),
            Some('\'') => out.push('\''),
            Some('n') => out.push('\n'),
            Some('t') => out.push('\t'),
            Some('r') => out.push('\r'),
            Some(other) => {
                out.push('\\');
                out.push(other);
            }
            None => out.push('\\'),
        }
    }
    out
}

/// Splits `src` into tokens; the list always ends with `Eof`. Bad characters are reported and
/// skipped so that the parser still sees the rest of the file.
pub fn lex(src: &str, diags: &mut Vec<Diag>) -> Vec<Token> {
    let bytes = src.as_bytes();
    let mut out = Vec::new();
    // Files saved by Windows editors may start with a byte-order mark.
    let mut i = if src.starts_with('\u{feff}') { 3 } else { 0 };
    while i < bytes.len() {
        let c = bytes[i];
        let start = i;
        match c {
            b' ' | b'\t' | b'\r' | b'\n' => i += 1,
            b'#' => i = skip_line(bytes, i),
            b'/' if bytes.get(i + 1) == Some(&b'/') => i = skip_line(bytes, i),
            b'/' if bytes.get(i + 1) == Some(&b'*') => match src[i + 2..].find("*/") {
                Some(end) => i = i + 2 + end + 2,
                None => {
                    diags.push(
                        Diag::new("unterminated block comment", start..start + 2)
                            .expected("`*/` before the end of the file"),
                    );
                    i = bytes.len();
                }
            },
            b'"' => {
                let mut j = i + 1;
                while j < bytes.len() && bytes[j] != b'"' && bytes[j] != b'\n' {
                    // A backslash escapes the next character, a quote included (`"say \"hi\""`).
                    j += if bytes[j] == b'\\' && j + 1 < bytes.len() && bytes[j + 1] != b'\n' { 2 } else { 1 };
                }
                if j < bytes.len() && bytes[j] == b'"' {
                    out.push(Token { tok: Tok::Str(unescape(&src[i + 1..j])), span: start..j + 1 });
                    i = j + 1;
                } else {
                    diags.push(Diag::new("unterminated string", start..j).expected("a closing `\"` on the same line"));
                    i = j;
                }
            }
            b'0'..=b'9' | b'.' if c != b'.' || bytes.get(i + 1).is_some_and(u8::is_ascii_digit) => {
                let mut j = i;
                while j < bytes.len() && bytes[j].is_ascii_digit() {
                    j += 1;
                }
                if j < bytes.len() && bytes[j] == b'.' && bytes.get(j + 1).is_some_and(u8::is_ascii_digit) {
                    j += 1;
                    while j < bytes.len() && bytes[j].is_ascii_digit() {
                        j += 1;
                    }
                } else if j > i
                    && bytes.get(j) == Some(&b'.')
                    && !bytes.get(j + 1).is_some_and(|b| b.is_ascii_alphanumeric() || *b == b'_' || *b == b'.')
                {
                    // `1.`: a float with nothing after its point, as older files write them.
                    j += 1;
                }
                if j < bytes.len() && (bytes[j] == b'e' || bytes[j] == b'E') {
                    let mut k = j + 1;
                    if k < bytes.len() && (bytes[k] == b'+' || bytes[k] == b'-') {
                        k += 1;
                    }
                    if k < bytes.len() && bytes[k].is_ascii_digit() {
                        while k < bytes.len() && bytes[k].is_ascii_digit() {
                            k += 1;
                        }
                        j = k;
                    }
                }
                // The slice is ASCII digits with an optional fraction and exponent, so it parses.
                let value = src[i..j].parse::<f64>().unwrap_or(f64::NAN);
                out.push(Token { tok: Tok::Num(value), span: start..j });
                i = j;
            }
            c if c.is_ascii_alphabetic() || c == b'_' => {
                let mut j = i;
                // Dotted names (`scope.sx`) are one identifier.
                while j < bytes.len()
                    && (bytes[j].is_ascii_alphanumeric()
                        || bytes[j] == b'_'
                        || (bytes[j] == b'.'
                            && bytes.get(j + 1).is_some_and(|b| b.is_ascii_alphabetic() || *b == b'_')))
                {
                    j += 1;
                }
                out.push(Token { tok: Tok::Ident(src[i..j].to_owned()), span: start..j });
                i = j;
            }
            _ => {
                let two = bytes.get(i + 1).copied();
                let three = bytes.get(i + 2).copied();
                let (tok, len) = match (c, two, three) {
                    (b'-', Some(b'-'), Some(b'>')) => (Some(Tok::Arrow), 3),
                    (b'.', Some(b'='), Some(b'=')) => (Some(Tok::Each(".==")), 3),
                    (b'.', Some(b'!'), Some(b'=')) => (Some(Tok::Each(".!=")), 3),
                    (b'.', Some(b'<'), Some(b'=')) => (Some(Tok::Each(".<=")), 3),
                    (b'.', Some(b'>'), Some(b'=')) => (Some(Tok::Each(".>=")), 3),
                    (b'.', Some(b'<'), _) => (Some(Tok::Each(".<")), 2),
                    (b'.', Some(b'>'), _) => (Some(Tok::Each(".>")), 2),
                    (b'=', Some(b'='), _) => (Some(Tok::EqEq), 2),
                    (b'!', Some(b'='), _) => (Some(Tok::NotEq), 2),
                    (b'<', Some(b'='), _) => (Some(Tok::Le), 2),
                    (b'>', Some(b'='), _) => (Some(Tok::Ge), 2),
                    (b'&', Some(b'&'), _) => (Some(Tok::AndAnd), 2),
                    (b'|', Some(b'|'), _) => (Some(Tok::OrOr), 2),
                    (b'(', ..) => (Some(Tok::LParen), 1),
                    (b')', ..) => (Some(Tok::RParen), 1),
                    (b'{', ..) => (Some(Tok::LBrace), 1),
                    (b'}', ..) => (Some(Tok::RBrace), 1),
                    (b'[', ..) => (Some(Tok::LBracket), 1),
                    (b']', ..) => (Some(Tok::RBracket), 1),
                    (b',', ..) => (Some(Tok::Comma), 1),
                    (b';', ..) => (Some(Tok::Semicolon), 1),
                    (b':', ..) => (Some(Tok::Colon), 1),
                    (b'|', ..) => (Some(Tok::Pipe), 1),
                    (b'*', ..) => (Some(Tok::Star), 1),
                    (b'+', ..) => (Some(Tok::Plus), 1),
                    (b'-', ..) => (Some(Tok::Minus), 1),
                    (b'/', ..) => (Some(Tok::Slash), 1),
                    (b'%', ..) => (Some(Tok::Percent), 1),
                    (b'\'', ..) => (Some(Tok::Quote), 1),
                    (b'~', ..) => (Some(Tok::Tilde), 1),
                    (b'=', ..) => (Some(Tok::Assign), 1),
                    (b'<', ..) => (Some(Tok::Lt), 1),
                    (b'>', ..) => (Some(Tok::Gt), 1),
                    (b'!', ..) => (Some(Tok::Bang), 1),
                    (b'@', ..) => (Some(Tok::At), 1),
                    (b'.', ..) => (Some(Tok::Dot), 1),
                    (b'?', ..) => (Some(Tok::Question), 1),
                    (b'^', ..) => (Some(Tok::Caret), 1),
                    _ => (None, 1),
                };
                match tok {
                    Some(tok) => {
                        out.push(Token { tok, span: start..start + len });
                        i += len;
                    }
                    None => {
                        // Skip the whole UTF-8 character so spans stay on char boundaries.
                        let ch = src[i..].chars().next().map_or(1, char::len_utf8);
                        diags.push(Diag::new(format!("unexpected character `{}`", &src[i..i + ch]), start..start + ch));
                        i += ch;
                    }
                }
            }
        }
    }
    out.push(Token { tok: Tok::Eof, span: src.len()..src.len() });
    out
}

fn skip_line(bytes: &[u8], mut i: usize) -> usize {
    while i < bytes.len() && bytes[i] != b'\n' {
        i += 1;
    }
    i
}

#[cfg(test)]
mod tests {
    use super::*;

    fn toks(src: &str) -> Vec<Tok> {
        let mut d = Vec::new();
        let t = lex(src, &mut d);
        assert!(d.is_empty(), "{d:?}");
        t.into_iter().map(|t| t.tok).collect()
    }

    #[test]
    fn lexes_rules_comments_and_dotted_names() {
        assert_eq!(
            toks("A --> s('1, 2.5e1, scope.sx) # c\n// c\n/* c */ \"x\""),
            vec![
                Tok::Ident("A".into()),
                Tok::Arrow,
                Tok::Ident("s".into()),
                Tok::LParen,
                Tok::Quote,
                Tok::Num(1.0),
                Tok::Comma,
                Tok::Num(25.0),
                Tok::Comma,
                Tok::Ident("scope.sx".into()),
                Tok::RParen,
                Tok::Str("x".into()),
                Tok::Eof
            ]
        );
    }

    #[test]
    fn reports_bad_characters_and_keeps_going() {
        let mut d = Vec::new();
        let t = lex("a $ b é", &mut d);
        assert_eq!(d.len(), 2);
        assert_eq!(t.len(), 3);
    }

    #[test]
    fn string_escapes_name_their_characters_and_other_backslashes_stay() {
        assert_eq!(
            toks(r#""say \"hi\"" "a\\b" "C:\tmp\x" "n\n""#),
            vec![
                Tok::Str("say \"hi\"".into()),
                Tok::Str("a\\b".into()),
                Tok::Str("C:\tmp\\x".into()),
                Tok::Str("n\n".into()),
                Tok::Eof
            ]
        );
    }
}
