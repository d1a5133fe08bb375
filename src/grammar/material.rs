//! CGA's material attributes (attr_material): their names, types and defaults, as `set`,
//! `setMaterial`, `getMaterial` and `readMaterial` see them. Only the colour changes a model
//! here; the other attributes are kept as values, so that a material read or captured and set
//! again is the one the reference describes.

use super::{Array, ElemType, Value};
use std::sync::Arc;

/// What a material attribute holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    Float,
    Text,
    Flag,
}

/// The texture layers (attr_material_map), each with a path and a transform.
const MAPS: [&str; 10] = [
    "colormap",
    "bumpmap",
    "dirtmap",
    "specularmap",
    "opacitymap",
    "normalmap",
    "emissivemap",
    "occlusionmap",
    "roughnessmap",
    "metallicmap",
];

/// Every material attribute (without the `material.` prefix) with its kind and default, sorted
/// by name. The colour's default is this engine's (`crate::model::DEFAULT_COLOR`), not
/// CityEngine's white.
pub fn attributes() -> &'static [(String, Kind, String)] {
    static TABLE: std::sync::OnceLock<Vec<(String, Kind, String)>> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| {
        let color = crate::model::DEFAULT_COLOR;
        let mut t: Vec<(String, Kind, String)> = vec![
            ("name".into(), Kind::Text, String::new()),
            ("shader".into(), Kind::Text, "CityEngineShader".into()),
            ("color.r".into(), Kind::Float, color[0].to_string()),
            ("color.g".into(), Kind::Float, color[1].to_string()),
            ("color.b".into(), Kind::Float, color[2].to_string()),
            ("opacity".into(), Kind::Float, "1".into()),
            ("reflectivity".into(), Kind::Float, "0".into()),
            ("shininess".into(), Kind::Float, "1".into()),
            ("bumpValue".into(), Kind::Float, "1".into()),
            ("metallic".into(), Kind::Float, "0".into()),
            ("roughness".into(), Kind::Float, "1".into()),
            ("doubleSided".into(), Kind::Flag, "true".into()),
            ("opacitymap.mode".into(), Kind::Text, "blend".into()),
            ("opacitymap.cutoff".into(), Kind::Float, "0.5".into()),
        ];
        for c in ["ambient", "specular", "emissive"] {
            for k in ["r", "g", "b"] {
                t.push((format!("{c}.{k}"), Kind::Float, "0".into()));
            }
        }
        for m in MAPS {
            t.push((m.into(), Kind::Text, String::new()));
            for (k, d) in [("su", "1"), ("sv", "1"), ("tu", "0"), ("tv", "0"), ("rw", "0")] {
                t.push((format!("{m}.{k}"), Kind::Float, d.into()));
            }
        }
        t.sort_by(|a, b| a.0.cmp(&b.0));
        t
    })
}

/// The index in [`attributes`] of material attribute `name` (without `material.`), if there is one.
pub fn index(name: &str) -> Option<usize> {
    attributes().binary_search_by(|(n, _, _)| n.as_str().cmp(name)).ok()
}

/// The kind of material attribute `name` (without `material.`), if there is one.
pub fn kind(name: &str) -> Option<Kind> {
    index(name).map(|i| attributes()[i].1)
}

/// A material attribute's text (checked by [`text_of`] when it was set) as the value reading
/// `material.<name>` gives.
pub fn value_of(kind: Kind, text: &str) -> Value {
    match kind {
        Kind::Float => Value::Num(text.parse().unwrap_or(0.0)),
        Kind::Flag => Value::Bool(text == "true"),
        Kind::Text => Value::Str(Arc::from(text)),
    }
}

/// The colour channel `name` sets, if it is one (`color.r` → 0).
pub fn color_channel(name: &str) -> Option<usize> {
    ["color.r", "color.g", "color.b"].iter().position(|c| *c == name)
}

/// A material attribute's value as its text, checked against its kind; an error message if it
/// does not fit (a float attribute given a word, a colour channel outside [0, 1]).
pub fn text_of(name: &str, kind: Kind, v: &Value) -> Result<String, String> {
    let bad = |want: &str| format!("material attribute `{name}` takes {want}, found `{v}`");
    match (kind, v) {
        (Kind::Float, Value::Num(x)) => float_text(name, *x).ok_or_else(|| bad("a colour component in [0, 1]")),
        (Kind::Float, Value::Str(s)) => match s.trim().parse::<f64>() {
            Ok(x) if x.is_finite() => float_text(name, x).ok_or_else(|| bad("a colour component in [0, 1]")),
            _ => Err(bad("a number")),
        },
        (Kind::Flag, Value::Bool(b)) => Ok(b.to_string()),
        (Kind::Flag, Value::Str(s)) => match s.trim() {
            "true" | "1" => Ok("true".into()),
            "false" | "0" => Ok("false".into()),
            _ => Err(bad("true or false")),
        },
        (Kind::Text, Value::Str(s)) => Ok(s.to_string()),
        (Kind::Float, _) => Err(bad("a number")),
        (Kind::Flag, _) => Err(bad("a boolean")),
        (Kind::Text, _) => Err(bad("a string")),
    }
}

fn float_text(name: &str, x: f64) -> Option<String> {
    let channel = color_channel(name).is_some();
    (!channel || (0.0..=1.0).contains(&x)).then(|| Value::Num(x).to_string())
}

/// The attribute/value pairs of a `setMaterial` argument: a string array of pairs
/// `[name0, value0, name1, value1, ...]`, or a table of two columns (as `getMaterial`,
/// `readMaterial` and `readStringTable` give). Names may carry the `material.` prefix.
pub fn pairs(a: &Array) -> Result<Vec<(String, Value)>, String> {
    let two_columns = a.cols == Some(2);
    if !(two_columns || (a.cols.is_none() && a.items.len().is_multiple_of(2))) {
        return Err(format!(
            "`setMaterial` takes pairs of attribute names and values (an even-length array or a table of 2 columns), found {} items{}",
            a.items.len(),
            a.cols.map_or(String::new(), |c| format!(" in {c} columns"))
        ));
    }
    a.items
        .chunks(2)
        .map(|pair| {
            let name = match &pair[0] {
                Value::Str(s) => s.trim().strip_prefix("material.").unwrap_or(s.trim()).to_owned(),
                other => return Err(format!("a material attribute name is a string, found `{other}`")),
            };
            Ok((name, pair[1].clone()))
        })
        .collect()
}

/// A material as CGA's 2-D string array of (name, value) rows.
pub fn table(rows: Vec<(String, String)>) -> Value {
    let items = rows.into_iter().flat_map(|(n, v)| [Value::Str(Arc::from(n)), Value::Str(Arc::from(v))]).collect();
    Value::Array(Arc::new(Array { elem: ElemType::Str, items, cols: Some(2) }))
}

/// The attributes of a material file (`readMaterial`): a `.cgamat` (CityEngine's material CSV,
/// `name,value` per line) or a Wavefront `.mtl` (its first material), read from `text`; texture
/// paths are resolved against `dir`, the file's folder as the rule file names it. Sorted by name.
pub fn read_file(text: &str, ext: &str, dir: &str) -> Result<Vec<(String, String)>, String> {
    let resolve = |path: &str| {
        if path.is_empty() || path.starts_with('/') || path.contains(':') || dir.is_empty() {
            path.to_owned()
        } else {
            format!("{dir}/{path}")
        }
    };
    let is_map = |name: &str| MAPS.contains(&name);
    let mut rows: Vec<(String, String)> = Vec::new();
    match ext {
        "cgamat" => {
            for line in text.lines().map(str::trim).filter(|l| !l.is_empty()) {
                let (name, value) = line.split_once(',').unwrap_or((line, ""));
                let (name, value) = (name.trim(), value.trim());
                if kind(name).is_none() {
                    return Err(format!("unknown material attribute `{name}`"));
                }
                rows.push((name.to_owned(), if is_map(name) { resolve(value) } else { value.to_owned() }));
            }
        }
        "mtl" => {
            let mut seen_material = false;
            for line in text.lines().map(str::trim) {
                let (key, rest) = line.split_once(char::is_whitespace).unwrap_or((line, ""));
                let rest = rest.trim();
                let nums: Vec<&str> = rest.split_whitespace().collect();
                let mut rgb = |prefix: &str| {
                    for (k, c) in ["r", "g", "b"].iter().zip(&nums) {
                        rows.push((format!("{prefix}.{k}"), (*c).to_owned()));
                    }
                };
                match key {
                    "newmtl" if seen_material => break,
                    "newmtl" => {
                        seen_material = true;
                        rows.push(("name".into(), rest.to_owned()));
                    }
                    "Kd" => rgb("color"),
                    "Ka" => rgb("ambient"),
                    "Ks" => rgb("specular"),
                    "Ke" => rgb("emissive"),
                    "Ns" => rows.push(("shininess".into(), rest.to_owned())),
                    "d" => rows.push(("opacity".into(), rest.to_owned())),
                    "Tr" => {
                        let t: f64 = rest.parse().map_err(|_| format!("bad `Tr` value `{rest}`"))?;
                        rows.push(("opacity".into(), Value::Num(1.0 - t).to_string()));
                    }
                    "map_Kd" => rows.push(("colormap".into(), resolve(rest))),
                    "map_Ks" => rows.push(("specularmap".into(), resolve(rest))),
                    "map_d" => rows.push(("opacitymap".into(), resolve(rest))),
                    "map_bump" | "map_Bump" | "bump" => rows.push(("bumpmap".into(), resolve(rest))),
                    "norm" => rows.push(("normalmap".into(), resolve(rest))),
                    _ => {}
                }
            }
        }
        _ => return Err("`readMaterial` reads `.cgamat` and `.mtl` files".to_owned()),
    }
    for (name, value) in &rows {
        if let Some(k) = kind(name) {
            text_of(name, k, &Value::Str(Arc::from(value.as_str())))?;
        }
    }
    rows.sort_by(|a, b| a.0.cmp(&b.0));
    rows.dedup_by(|later, earlier| later.0 == earlier.0);
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_table_knows_every_attribute_once() {
        let t = attributes();
        assert_eq!(t.len(), 14 + 9 + 10 * 6);
        assert!(t.windows(2).all(|w| w[0].0 < w[1].0));
        assert_eq!(kind("opacitymap.cutoff"), Some(Kind::Float));
        assert_eq!(kind("doubleSided"), Some(Kind::Flag));
        assert_eq!(kind("color.rgb"), None);
    }

    #[test]
    fn material_files_read_as_sorted_attribute_rows() {
        let cgamat = "metallic,0\nroughness,1\ncolormap,Textures/Grass.jpg\ncolormap.su,0.1\n";
        let rows = read_file(cgamat, "cgamat", "materials/Grass").unwrap();
        assert_eq!(
            rows,
            [
                ("colormap".into(), "materials/Grass/Textures/Grass.jpg".into()),
                ("colormap.su".into(), "0.1".into()),
                ("metallic".into(), "0".into()),
                ("roughness".into(), "1".into())
            ]
        );
        let mtl = "# a comment\nnewmtl brick\nKd 0.8 0.2 0.1\nd 0.5\nmap_Kd brick.png\nnewmtl other\nKd 0 0 0\n";
        let rows = read_file(mtl, "mtl", "").unwrap();
        let names: Vec<&str> = rows.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(names, ["color.b", "color.g", "color.r", "colormap", "name", "opacity"]);
        assert_eq!(rows[2].1, "0.8");
        assert!(read_file("nonsense,1", "cgamat", "").unwrap_err().contains("unknown material attribute"));
        assert!(read_file("Kd 2 0 0", "mtl", "").unwrap_err().contains("[0, 1]"));
        assert!(read_file("", "png", "").is_err());
    }
}
