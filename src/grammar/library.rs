//! CGA's library functions that are pure functions of their argument values: Esri's string,
//! string-list, file-name, colour and array utilities. Positions count characters, not bytes.
//! A string list is items each followed by `;` (`"a;b;c;"`); `*` leading or trailing a search
//! string is a wildcard.

use super::{Array, ElemType, Value};
use std::sync::Arc;

/// The most elements an array made here may hold (as array literals and ranges).
const MAX_ITEMS: usize = 1 << 20;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Util {
    GetPrefix,
    GetSuffix,
    GetRange,
    Replace,
    FindLast,
    ListAdd,
    ListClean,
    ListCount,
    ListIndex,
    ListFirst,
    ListLast,
    ListRemove,
    ListRemoveAll,
    ListRetainAll,
    ListTerminate,
    ListFromArray,
    ListToArray,
    FileName,
    FileBasename,
    FileDirectory,
    FileExtension,
    Clamp,
    SplitString,
    Sum,
    Transpose,
    SortIndices,
    SortRowIndices,
    SetElems,
    /// `floatArray`, `boolArray`, `stringArray`: typed arrays, empty without an argument.
    TypedArray(ElemType),
    IsNull,
    /// `colorHexToR|G|B|O`: one component of `#rrggbb` or `#rrggbbaa`, in [0, 1].
    HexComponent(usize),
    /// `colorRGBOToHex(r, g, b, o)`: `#rrggbbaa`.
    RgboToHex,
}

impl Util {
    pub fn from_name(name: &str) -> Option<Util> {
        Some(match name {
            "getPrefix" => Util::GetPrefix,
            "getSuffix" => Util::GetSuffix,
            "getRange" => Util::GetRange,
            "replace" => Util::Replace,
            "findLast" => Util::FindLast,
            "listAdd" => Util::ListAdd,
            "listClean" => Util::ListClean,
            "listCount" => Util::ListCount,
            "listIndex" => Util::ListIndex,
            "listFirst" => Util::ListFirst,
            "listLast" => Util::ListLast,
            "listRemove" => Util::ListRemove,
            "listRemoveAll" => Util::ListRemoveAll,
            "listRetainAll" => Util::ListRetainAll,
            "listTerminate" => Util::ListTerminate,
            "listFromArray" => Util::ListFromArray,
            "listToArray" => Util::ListToArray,
            "fileName" => Util::FileName,
            "fileBasename" => Util::FileBasename,
            "fileDirectory" => Util::FileDirectory,
            "fileExtension" => Util::FileExtension,
            "clamp" => Util::Clamp,
            "splitString" => Util::SplitString,
            "sum" => Util::Sum,
            "transpose" => Util::Transpose,
            "sortIndices" => Util::SortIndices,
            "sortRowIndices" => Util::SortRowIndices,
            "setElems" => Util::SetElems,
            "floatArray" => Util::TypedArray(ElemType::Num),
            "boolArray" => Util::TypedArray(ElemType::Bool),
            "stringArray" => Util::TypedArray(ElemType::Str),
            "isNull" => Util::IsNull,
            "colorHexToR" => Util::HexComponent(0),
            "colorHexToG" => Util::HexComponent(1),
            "colorHexToB" => Util::HexComponent(2),
            "colorHexToO" => Util::HexComponent(3),
            "colorRGBOToHex" => Util::RgboToHex,
            _ => return None,
        })
    }

    /// Accepted argument counts (inclusive).
    pub fn arity(self) -> (usize, usize) {
        match self {
            Util::GetRange | Util::Replace | Util::Clamp => (3, 3),
            Util::SetElems => (3, 4),
            Util::RgboToHex => (4, 4),
            Util::TypedArray(_) => (0, 1),
            Util::GetPrefix
            | Util::GetSuffix
            | Util::FindLast
            | Util::ListAdd
            | Util::ListCount
            | Util::ListIndex
            | Util::ListRemove
            | Util::ListRemoveAll
            | Util::ListRetainAll
            | Util::SplitString => (2, 2),
            _ => (1, 1),
        }
    }

    /// The function's value for these arguments (as many as [`Util::arity`] allows); an error
    /// message for arguments of the wrong type.
    pub fn apply(self, args: &[Value]) -> Result<Value, String> {
        let text = |i: usize| -> Result<&str, String> {
            match &args[i] {
                Value::Str(s) => Ok(s),
                other => Err(format!("argument {} must be a string, found a {}", i + 1, other.type_name())),
            }
        };
        let string = |s: String| Ok(Value::Str(Arc::from(s)));
        match self {
            Util::GetPrefix => string(get_prefix(text(0)?, text(1)?)),
            Util::GetSuffix => string(get_suffix(text(0)?, text(1)?)),
            Util::GetRange => string(get_range(text(0)?, text(1)?, text(2)?)),
            Util::Replace => {
                let (s, old) = (text(0)?, text(1)?);
                string(if old.is_empty() { s.to_owned() } else { s.replace(old, &args[2].to_string()) })
            }
            Util::FindLast => {
                let (s, m) = (text(0)?, text(1)?);
                Ok(Value::Num(s.rfind(m).map_or(-1.0, |p| s[..p].chars().count() as f64)))
            }
            Util::ListAdd => string(format!("{}{}", terminate(text(0)?), terminate(text(1)?))),
            Util::ListClean => string(items(text(0)?).map(|i| format!("{i};")).collect()),
            Util::ListCount => {
                let q = text(1)?;
                Ok(Value::Num(items(text(0)?).filter(|i| matches(i, q)).count() as f64))
            }
            Util::ListIndex => {
                let q = text(1)?;
                Ok(Value::Num(items(text(0)?).position(|i| matches(i, q)).map_or(-1.0, |p| p as f64)))
            }
            Util::ListFirst => string(items(text(0)?).next().unwrap_or("").to_owned()),
            Util::ListLast => string(items(text(0)?).last().unwrap_or("").to_owned()),
            Util::ListRemove => {
                let q = text(1)?;
                let mut removed = false;
                let kept = items(text(0)?).filter(|i| {
                    let drop = !removed && matches(i, q);
                    removed |= drop;
                    !drop
                });
                string(kept.map(|i| format!("{i};")).collect())
            }
            Util::ListRemoveAll | Util::ListRetainAll => {
                let (q, keep) = (text(1)?, self == Util::ListRetainAll);
                string(items(text(0)?).filter(|i| matches(i, q) == keep).map(|i| format!("{i};")).collect())
            }
            Util::ListTerminate => string(terminate(text(0)?)),
            Util::ListFromArray => match &args[0] {
                Value::Array(a) => string(a.items.iter().map(|v| format!("{v};")).collect()),
                other => Err(format!("`listFromArray` needs an array, found a {}", other.type_name())),
            },
            Util::ListToArray => {
                let list: Vec<Value> = items(text(0)?).map(|i| Value::Str(Arc::from(i))).collect();
                array(ElemType::Str, list, None)
            }
            Util::FileName => string(file_name(text(0)?).to_owned()),
            Util::FileBasename => {
                let name = file_name(text(0)?);
                string(name.rfind('.').map_or(name, |p| &name[..p]).to_owned())
            }
            Util::FileDirectory => {
                let path = text(0)?;
                string(path[..path.len() - file_name(path).len()].to_owned())
            }
            Util::FileExtension => {
                let name = file_name(text(0)?);
                string(name.rfind('.').map_or("", |p| &name[p + 1..]).to_owned())
            }
            Util::Clamp => clamp(&args[0], &args[1], &args[2]),
            Util::SplitString => {
                let (s, d) = (text(0)?, text(1)?);
                let parts: Vec<Value> = if d.is_empty() {
                    vec![Value::Str(Arc::from(s))]
                } else {
                    s.split(d).map(|p| Value::Str(Arc::from(p))).collect()
                };
                array(ElemType::Str, parts, None)
            }
            Util::Sum => sum(&args[0]),
            Util::Transpose => match &args[0] {
                Value::Array(a) => {
                    let (rows, cols) = (a.rows(), a.columns());
                    let items = (0..cols).flat_map(|c| (0..rows).map(move |r| r * cols + c));
                    array(a.elem, items.map(|i| a.items[i].clone()).collect(), Some(rows))
                }
                other => Err(format!("`transpose` needs an array, found a {}", other.type_name())),
            },
            Util::SortIndices => sort_indices(&args[0]),
            Util::SortRowIndices => sort_row_indices(&args[0]),
            Util::SetElems => set_elems(args),
            Util::TypedArray(elem) => match args.first() {
                None => array(elem, Vec::new(), None),
                Some(Value::Array(a)) => {
                    let items = a.items.iter().map(|v| convert(v, elem)).collect::<Result<Vec<_>, _>>()?;
                    array(elem, items, a.cols)
                }
                Some(other) => Err(format!("needs an array, found a {}", other.type_name())),
            },
            Util::IsNull => match &args[0] {
                Value::Array(a) => {
                    array(ElemType::Bool, a.items.iter().map(|v| Value::Bool(is_null(v))).collect(), a.cols)
                }
                v => Ok(Value::Bool(is_null(v))),
            },
            Util::HexComponent(k) => {
                let hex = text(0)?;
                let c = hex_components(hex).ok_or_else(|| format!("bad colour \"{hex}\", expected \"#rrggbb\""))?;
                Ok(Value::Num(c[k]))
            }
            Util::RgboToHex => {
                let mut c = [0u8; 4];
                for (slot, v) in c.iter_mut().zip(args) {
                    let Value::Num(x) = v else { return Err(format!("colour components are numbers, found {v}")) };
                    *slot = (x.clamp(0.0, 1.0) * 255.0).round() as u8;
                }
                string(format!("#{:02x}{:02x}{:02x}{:02x}", c[0], c[1], c[2], c[3]))
            }
        }
    }
}

/// A CSV table as a 2-D array: strings, or with `floats` numbers (NaN for a cell that is no
/// number, as CityEngine reads it). The delimiter is the first of `,`, `;`, tab and space that
/// the first line holds; short rows are padded with empty cells.
pub fn table(content: &str, floats: bool) -> Result<Value, String> {
    let lines: Vec<&str> = content.lines().map(|l| l.trim_end_matches('\r')).filter(|l| !l.trim().is_empty()).collect();
    let first = lines.first().copied().unwrap_or("");
    let delimiter = [',', ';', '\t', ' '].into_iter().find(|d| first.contains(*d)).unwrap_or(',');
    let rows: Vec<Vec<&str>> = lines.iter().map(|l| l.split(delimiter).map(str::trim).collect()).collect();
    let cols = rows.iter().map(Vec::len).max().unwrap_or(0);
    if rows.len().saturating_mul(cols) > MAX_ITEMS {
        return Err(format!("a table of {} x {cols} cells, above the limit of {MAX_ITEMS}", rows.len()));
    }
    let cell = |c: &str| -> Value {
        if floats {
            Value::Num(c.parse::<f64>().ok().filter(|x| x.is_finite()).unwrap_or(f64::NAN))
        } else {
            Value::Str(Arc::from(c.trim_matches('"')))
        }
    };
    let items = rows.iter().flat_map(|r| (0..cols).map(move |k| r.get(k).copied().unwrap_or(""))).map(cell).collect();
    array(if floats { ElemType::Num } else { ElemType::Str }, items, Some(cols))
}

/// The items of a string list (empty items, as in `a;;b`, are skipped).
pub fn items(list: &str) -> impl Iterator<Item = &str> {
    list.split(';').filter(|i| !i.is_empty())
}

fn terminate(list: &str) -> String {
    if list.is_empty() || list.ends_with(';') {
        list.to_owned()
    } else {
        format!("{list};")
    }
}

/// Whether a list item matches a search string with optional leading and trailing `*`.
fn matches(item: &str, query: &str) -> bool {
    let (lead, trail) = (query.starts_with('*'), query.len() > 1 && query.ends_with('*'));
    let core = query.trim_start_matches('*').trim_end_matches('*');
    match (lead, trail) {
        (true, true) => item.contains(core),
        (true, false) => item.ends_with(core),
        (false, true) => item.starts_with(core),
        (false, false) => item == query,
    }
}

/// The text before the first `m`; empty if `m` does not occur.
fn get_prefix(s: &str, m: &str) -> String {
    s.find(m).map_or(String::new(), |p| s[..p].to_owned())
}

/// The text after the last `m`; empty if `m` does not occur.
fn get_suffix(s: &str, m: &str) -> String {
    s.rfind(m).map_or(String::new(), |p| s[p + m.len()..].to_owned())
}

/// The text between the end of the first `left` and the start of the last `right`; empty if
/// either is missing or they overlap.
fn get_range(s: &str, left: &str, right: &str) -> String {
    match (s.find(left), s.rfind(right)) {
        (Some(l), Some(r)) if l + left.len() <= r => s[l + left.len()..r].to_owned(),
        _ => String::new(),
    }
}

/// The last part of a path, after its last `/` or `\`.
fn file_name(path: &str) -> &str {
    path.rfind(['/', '\\']).map_or(path, |p| &path[p + 1..])
}

fn array(elem: ElemType, items: Vec<Value>, cols: Option<usize>) -> Result<Value, String> {
    if items.len() > MAX_ITEMS {
        return Err(format!("an array of {} elements, above the limit of {MAX_ITEMS}", items.len()));
    }
    Ok(Value::Array(Arc::new(Array { elem, items, cols })))
}

/// CGA's null: NaN for numbers (never held here, as NaN is an error), U+E000 for strings.
fn is_null(v: &Value) -> bool {
    match v {
        Value::Num(n) => n.is_nan(),
        Value::Str(s) => &**s == "\u{e000}",
        _ => false,
    }
}

fn convert(v: &Value, to: ElemType) -> Result<Value, String> {
    Ok(match (to, v) {
        (ElemType::Num, Value::Num(n)) => Value::Num(*n),
        (ElemType::Num, Value::Bool(b)) => Value::Num(f64::from(u8::from(*b))),
        (ElemType::Num, Value::Str(s)) => match leading_number(s) {
            Some(n) => Value::Num(n),
            None => return Err(format!("`floatArray` of \"{s}\", which is no number (CGA's NaN is an error here)")),
        },
        (ElemType::Bool, Value::Num(n)) => Value::Bool(*n != 0.0),
        (ElemType::Bool, Value::Bool(b)) => Value::Bool(*b),
        (ElemType::Bool, Value::Str(s)) => Value::Bool(!s.is_empty() && &**s != "false"),
        (ElemType::Str, v) => Value::Str(Arc::from(v.to_string())),
        (_, Value::Array(_)) => return Err("an array inside an array".into()),
    })
}

/// The number a string starts with (`"5+6"` is 5, as CGA reads it).
fn leading_number(s: &str) -> Option<f64> {
    let s = s.trim();
    (1..=s.len())
        .rev()
        .filter(|&k| s.is_char_boundary(k))
        .find_map(|k| s[..k].parse::<f64>().ok())
        .filter(|n| n.is_finite())
}

fn clamp(x: &Value, lo: &Value, hi: &Value) -> Result<Value, String> {
    let one = |x: &Value| -> Result<Value, String> {
        match (x, lo, hi) {
            (Value::Num(x), Value::Num(a), Value::Num(b)) => Ok(Value::Num(x.max(*a).min(*b))),
            (Value::Str(x), Value::Str(a), Value::Str(b)) => Ok(Value::Str(if x < a {
                a.clone()
            } else if x > b {
                b.clone()
            } else {
                x.clone()
            })),
            _ => Err(format!("`clamp` needs x, min and max of one type, found {x}, {lo} and {hi}")),
        }
    };
    match x {
        Value::Array(a) => array(a.elem, a.items.iter().map(one).collect::<Result<Vec<_>, _>>()?, a.cols),
        v => one(v),
    }
}

fn sum(v: &Value) -> Result<Value, String> {
    let Value::Array(a) = v else { return Err(format!("`sum` needs an array, found a {}", v.type_name())) };
    Ok(match a.elem {
        ElemType::Num => Value::Num(a.items.iter().map(|v| if let Value::Num(n) = v { *n } else { 0.0 }).sum()),
        ElemType::Bool => Value::Num(a.items.iter().filter(|v| matches!(v, Value::Bool(true))).count() as f64),
        ElemType::Str => Value::Str(Arc::from(a.items.iter().map(Value::to_string).collect::<String>())),
    })
}

/// The positions that sort each row (a 1-D array is one row), ties in order of appearance.
fn sort_indices(v: &Value) -> Result<Value, String> {
    let Value::Array(a) = v else { return Err(format!("`sortIndices` needs an array, found a {}", v.type_name())) };
    let width = a.cols.unwrap_or(a.items.len()).max(1);
    let key = |i: usize| &a.items[i];
    let mut out = Vec::with_capacity(a.items.len());
    for start in (0..a.items.len()).step_by(width) {
        let mut row: Vec<usize> = (start..(start + width).min(a.items.len())).collect();
        row.sort_by(|&i, &j| match (key(i), key(j)) {
            (Value::Num(x), Value::Num(y)) => x.total_cmp(y),
            (Value::Str(x), Value::Str(y)) => x.cmp(y),
            (Value::Bool(x), Value::Bool(y)) => x.cmp(y),
            _ => std::cmp::Ordering::Equal,
        });
        out.extend(row.into_iter().map(|i| Value::Num(i as f64)));
    }
    array(ElemType::Num, out, a.cols)
}

/// The order that sorts the rows of an array (compared element by element, ties in order of
/// appearance); a 1-D array is a column, so its rows are its elements.
fn sort_row_indices(v: &Value) -> Result<Value, String> {
    let Value::Array(a) = v else { return Err(format!("`sortRowIndices` needs an array, found a {}", v.type_name())) };
    let cols = a.columns().max(1);
    let row = |r: usize| &a.items[r * cols..(r + 1) * cols];
    let cmp = |x: &Value, y: &Value| match (x, y) {
        (Value::Num(x), Value::Num(y)) => x.total_cmp(y),
        (Value::Str(x), Value::Str(y)) => x.cmp(y),
        (Value::Bool(x), Value::Bool(y)) => x.cmp(y),
        _ => std::cmp::Ordering::Equal,
    };
    let mut order: Vec<usize> = (0..a.rows()).collect();
    order.sort_by(|&i, &j| {
        row(i).iter().zip(row(j)).map(|(x, y)| cmp(x, y)).find(|o| o.is_ne()).unwrap_or(std::cmp::Ordering::Equal)
    });
    array(ElemType::Num, order.into_iter().map(|i| Value::Num(i as f64)).collect(), None)
}

/// The positions an index selects among `len`: a number, an index array, or a boolean array
/// (logical indexing); positions outside are left out.
fn selected(index: &Value, len: usize) -> Result<Vec<usize>, String> {
    let inside = |x: f64| (x >= 0.0 && x.trunc() < len as f64).then(|| x.trunc() as usize);
    Ok(match index {
        Value::Num(x) => inside(*x).into_iter().collect(),
        Value::Array(a) if a.elem == ElemType::Bool => {
            a.items.iter().take(len).enumerate().filter(|(_, v)| **v == Value::Bool(true)).map(|(k, _)| k).collect()
        }
        Value::Array(a) if a.elem == ElemType::Num => {
            a.items.iter().filter_map(|v| if let Value::Num(x) = v { inside(*x) } else { None }).collect()
        }
        other => return Err(format!("an index must be a number, an index array or a boolean array, found {other}")),
    })
}

/// `setElems(array, indices, values)` or `setElems(array, rows, columns, values)`: a copy with
/// the selected elements set to `values` (one value for all, or one per selected element, in
/// order); indices outside the array change nothing.
fn set_elems(args: &[Value]) -> Result<Value, String> {
    let Value::Array(a) = &args[0] else { return Err(format!("`setElems` needs an array, found {}", args[0])) };
    let positions: Vec<usize> = if args.len() == 4 {
        let cols = a.columns();
        let rows = selected(&args[1], a.rows())?;
        let columns = selected(&args[2], cols)?;
        rows.iter().flat_map(|r| columns.iter().map(move |c| r * cols + c)).collect()
    } else {
        selected(&args[1], a.items.len())?
    };
    let values = &args[args.len() - 1];
    let mut items = a.items.clone();
    for (n, k) in positions.into_iter().enumerate() {
        let v = match values {
            Value::Array(vs) => vs.items.get(n).cloned().ok_or("fewer values than selected elements")?,
            v => v.clone(),
        };
        if std::mem::discriminant(&v) != std::mem::discriminant(&items[k]) {
            return Err(format!("`setElems` puts a {} into an array of {}s", v.type_name(), items[k].type_name()));
        }
        items[k] = v;
    }
    array(a.elem, items, a.cols)
}

/// The components of `#rrggbb`, `#rrggbbaa` or the short `#rgb` (opacity 1 unless given), each
/// in [0, 1]: the one colour parser (`color`, `set(material.color...)` and the hex functions).
pub fn hex_components(hex: &str) -> Option<[f64; 4]> {
    let h = hex.strip_prefix('#')?;
    if !h.is_ascii() {
        return None;
    }
    let digits = |k: usize, n: usize| u8::from_str_radix(&h[k..k + n], 16).ok();
    let byte = |k: usize| digits(2 * k, 2).map(|b| f64::from(b) / 255.0);
    match h.len() {
        3 => {
            let short = |k: usize| digits(k, 1).map(|v| f64::from(v * 17) / 255.0);
            Some([short(0)?, short(1)?, short(2)?, 1.0])
        }
        6 => Some([byte(0)?, byte(1)?, byte(2)?, 1.0]),
        8 => Some([byte(0)?, byte(1)?, byte(2)?, byte(3)?]),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(x: &str) -> Value {
        Value::Str(Arc::from(x))
    }

    fn call(name: &str, args: &[Value]) -> String {
        Util::from_name(name).expect(name).apply(args).unwrap_or_else(|e| panic!("{name}: {e}")).to_string()
    }

    /// The examples of Esri's reference pages, verbatim.
    #[test]
    fn esris_examples() {
        let city = s("rule your city with cityengine");
        assert_eq!(call("getPrefix", &[city.clone(), s("city")]), "rule your ");
        assert_eq!(call("getPrefix", &[s("myTexture.has.prefix.jpg"), s(".")]), "myTexture");
        assert_eq!(call("getSuffix", &[city.clone(), s("city")]), "engine");
        assert_eq!(call("getRange", &[city.clone(), s("y"), s("city")]), "our city with ");
        assert_eq!(call("getRange", &[s("myTexture.hasName.001.jpg"), s("hasName."), s(".jpg")]), "001");
        assert_eq!(call("getRange", &[s("myTexture.hasName.001.jpg"), s("."), s(".")]), "hasName.001");
        assert_eq!(call("getRange", &[s("CityEngine"), s("CityEn"), s("tyEngine")]), "");
        assert_eq!(call("replace", &[city.clone(), s("your city"), s("designs")]), "rule designs with cityengine");
        assert_eq!(call("replace", &[s("myTexture.#.jpg"), s("#"), Value::Num(1.0)]), "myTexture.1.jpg");
        assert_eq!(call("findLast", &[city, s("city")]), "20");
        assert_eq!(call("listAdd", &[s("rule;your;"), s("city")]), "rule;your;city;");
        assert_eq!(call("listAdd", &[s("rule;your;"), s("city;")]), "rule;your;city;");
        assert_eq!(call("listClean", &[s("a;;b")]), "a;b;");
        assert_eq!(call("listCount", &[s("a1;b;a2;"), s("a*")]), "2");
        assert_eq!(call("listIndex", &[s("rule;your;city;"), s("*ty")]), "2");
        assert_eq!(call("listIndex", &[s("rule;your;city;"), s("town")]), "-1");
        assert_eq!(call("listLast", &[s("rule;your;city;")]), "city");
        assert_eq!(call("listRemove", &[s("a;b;a;"), s("a")]), "b;a;");
        assert_eq!(call("listRemoveAll", &[s("a;b;a;"), s("a")]), "b;");
        assert_eq!(call("listRetainAll", &[s("a;b;a;"), s("a")]), "a;a;");
        assert_eq!(call("listTerminate", &[s("a;b")]), "a;b;");
        let path = s("assets/obj/mygeometry.01.obj");
        assert_eq!(call("fileName", std::slice::from_ref(&path)), "mygeometry.01.obj");
        assert_eq!(call("fileBasename", std::slice::from_ref(&path)), "mygeometry.01");
        assert_eq!(call("fileDirectory", std::slice::from_ref(&path)), "assets/obj/");
        assert_eq!(call("fileExtension", &[path]), "obj");
        assert_eq!(call("clamp", &[Value::Num(1.5), Value::Num(0.0), Value::Num(1.0)]), "1");
        assert_eq!(call("clamp", &[Value::Num(-11.0), Value::Num(-10.0), Value::Num(10.0)]), "-10");
        assert_eq!(call("splitString", &[s("a.b.c"), s(".")]), "(3)[a,b,c]");
        assert_eq!(call("listToArray", &[s("rule;your;city;")]), "(3)[rule,your,city]");
        let nums = |v: &[f64]| {
            Value::Array(Arc::new(Array {
                elem: ElemType::Num,
                items: v.iter().map(|x| Value::Num(*x)).collect(),
                cols: None,
            }))
        };
        assert_eq!(call("listFromArray", &[nums(&[1.0, 2.0, 3.0])]), "1;2;3;");
        assert_eq!(call("sum", &[nums(&[1.0, 2.0, 3.0])]), "6");
        assert_eq!(call("sortIndices", &[nums(&[2.0, 1.0, 3.0, 3.0, 1.0])]), "(5)[1,4,0,2,3]");
        let rows = Value::Array(Arc::new(Array {
            elem: ElemType::Num,
            items: [4.0, 0.0, 1.0, 2.0, 1.0, 9.0, 1.0, 3.0, 0.0, 2.0, 1.0, 0.0].map(Value::Num).to_vec(),
            cols: Some(3),
        }));
        assert_eq!(call("sortRowIndices", std::slice::from_ref(&rows)), "(4)[2,3,1,0]");
        let ten = nums(&[1.0, 2.0, 3.0]);
        let mask = Value::Array(Arc::new(Array {
            elem: ElemType::Bool,
            items: [true, false, true].map(Value::Bool).to_vec(),
            cols: None,
        }));
        assert_eq!(call("setElems", &[ten.clone(), Value::Num(1.0), Value::Num(9.0)]), "(3)[1,9,3]");
        assert_eq!(call("setElems", &[ten.clone(), mask, nums(&[7.0, 8.0])]), "(3)[7,2,8]");
        assert_eq!(call("setElems", &[ten, Value::Num(5.0), Value::Num(9.0)]), "(3)[1,2,3]");
        assert_eq!(
            call("setElems", &[rows, Value::Num(0.0), nums(&[0.0, 2.0]), Value::Num(5.0)])
                .lines()
                .nth(1)
                .unwrap()
                .trim(),
            "5  0  5"
        );
        let strs = Value::Array(Arc::new(Array {
            elem: ElemType::Str,
            items: ["1.5", "-2", "0", "5+6"].map(s).to_vec(),
            cols: None,
        }));
        assert_eq!(call("floatArray", &[strs]), "(4)[1.5,-2,0,5]");
        assert_eq!(call("floatArray", &[]), "(0)[]");
        let grid = Value::Array(Arc::new(Array {
            elem: ElemType::Str,
            items: ["a", "b", "c", "d", "e", "f"].map(s).to_vec(),
            cols: Some(2),
        }));
        assert_eq!(call("transpose", &[grid]).replace('\n', "|"), "(2x3)|a  c  e|b  d  f");
        assert_eq!(call("isNull", &[s("\u{e000}")]), "true");
        assert_eq!(call("colorHexToR", &[s("#ff8000")]), "1");
        assert_eq!(call("colorHexToO", &[s("#ff800080")]), format!("{}", 128.0 / 255.0));
        assert_eq!(
            call("colorRGBOToHex", &[Value::Num(1.0), Value::Num(0.0), Value::Num(0.0), Value::Num(1.0)]),
            "#ff0000ff"
        );
    }

    #[test]
    fn csv_tables_become_2d_arrays() {
        let t = table("Floor;Height\n0;10\n1;7;x\n", false).unwrap();
        assert_eq!(t.to_string().replace('\n', "|"), "(3x3)|Floor  Height   |    0      10   |    1       7  x");
        let Value::Array(f) = table("a,b\n1,2\n", true).unwrap() else { panic!() };
        assert!(matches!(f.items[0], Value::Num(n) if n.is_nan()) && f.items[2] == Value::Num(1.0));
    }

    #[test]
    fn wrong_types_are_messages_not_panics() {
        for name in ["getPrefix", "listAdd", "sum", "transpose", "clamp", "listFromArray", "colorHexToR"] {
            let u = Util::from_name(name).expect(name);
            let args = vec![Value::Bool(true); u.arity().1];
            assert!(u.apply(&args).is_err(), "{name}");
        }
    }
}
