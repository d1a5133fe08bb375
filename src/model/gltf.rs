//! glTF import (`.gltf` and `.glb`) and `.glb` export of a [`Model`] (SPEC §4).
//!
//! Import takes every mesh reachable from the default scene (scene 0 when none is marked default),
//! applies the node transforms, and turns each triangle into a face. The terminal type of a face
//! is its material's name, else its mesh's name, else `"default"`.
//!
//! Colours: glTF colours (base colour factor, `COLOR_0`) are linear, a [`Model`]'s colours are
//! sRGB, so import converts linear → sRGB and export converts back. A face's colour is the base
//! colour factor times the mean `COLOR_0` of its triangle's vertices (when the primitive has one).
//!
//! Export writes one mesh with one primitive per terminal type, each with a material named after
//! the terminal type (white, so the per-vertex `COLOR_0` alone gives every face its own colour).
//! The scene's `extras` carry the caller's extras plus `"terminals"`, the terminal names.

use std::io::Write;
use std::path::{Path, PathBuf};

use glam::{DMat4, DVec3, Vec3};
use gltf::accessor::{DataType, Dimensions};
use gltf::mesh::Mode;
use serde_json::{json, Value};

use super::Model;

/// Material and mesh names that are missing fall back to this terminal type.
const DEFAULT_TERMINAL: &str = "default";

#[derive(Debug, thiserror::Error)]
pub enum GltfError {
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{}: not a valid glTF file: {message}", path.display())]
    Parse { path: PathBuf, message: String },
    #[error("{}: invalid glTF content: {message}", path.display())]
    Invalid { path: PathBuf, message: String },
    #[error("{}: the scene contains no triangles", path.display())]
    NoTriangles { path: PathBuf },
    #[error("{}: a vertex position is not finite (NaN or infinite)", path.display())]
    NonFinite { path: PathBuf },
    #[error("{}: extras to write must be a JSON object or null, got {kind}", path.display())]
    ExtrasNotObject { path: PathBuf, kind: &'static str },
    #[error("{}: the model is too large for a .glb file (its binary chunk exceeds 4 GiB)", path.display())]
    TooLarge { path: PathBuf },
}

/// Loads a `.gltf` or `.glb` file into a model.
pub fn load(path: &Path) -> Result<Model, GltfError> {
    load_with_extras(path).map(|(model, _)| model)
}

/// Loads a model and the extras that describe it: those of the loaded scene, else of the asset,
/// else of the scene's first root node; `Value::Null` when none has any.
pub fn load_with_extras(path: &Path) -> Result<(Model, Value), GltfError> {
    let bytes = std::fs::read(path).map_err(|source| GltfError::Io { path: path.to_owned(), source })?;
    let parse_error = |e: gltf::Error| GltfError::Parse { path: path.to_owned(), message: e.to_string() };
    let gltf::Gltf { document, blob } = gltf::Gltf::from_slice(&bytes).map_err(parse_error)?;
    let buffers = gltf::import_buffers(&document, path.parent(), blob).map_err(parse_error)?;

    let roots = scene_roots(&document);
    let mut loader = Loader { path, buffers: &buffers, node_count: document.nodes().count(), model: Model::new() };
    for node in &roots {
        loader.visit(node, DMat4::IDENTITY, 0)?;
    }
    if loader.model.faces.is_empty() {
        return Err(GltfError::NoTriangles { path: path.to_owned() });
    }
    let extras = scene_extras(&document, &roots, path)?;
    Ok((loader.model, extras))
}

/// The root nodes to load: the default scene's, else scene 0's, else (a file without scenes)
/// every node that is no other node's child.
fn scene_roots(document: &gltf::Document) -> Vec<gltf::Node<'_>> {
    if let Some(scene) = document.default_scene().or_else(|| document.scenes().next()) {
        return scene.nodes().collect();
    }
    let mut is_child = vec![false; document.nodes().count()];
    for node in document.nodes() {
        for child in node.children() {
            is_child[child.index()] = true;
        }
    }
    document.nodes().filter(|n| !is_child[n.index()]).collect()
}

fn scene_extras(document: &gltf::Document, roots: &[gltf::Node<'_>], path: &Path) -> Result<Value, GltfError> {
    let scene = document.default_scene().or_else(|| document.scenes().next());
    let raw = scene
        .and_then(|s| s.extras().as_ref())
        .or(document.as_json().asset.extras.as_ref())
        .or_else(|| roots.first().and_then(|n| n.extras().as_ref()));
    match raw {
        None => Ok(Value::Null),
        Some(raw) => serde_json::from_str(raw.get())
            .map_err(|e| GltfError::Parse { path: path.to_owned(), message: format!("extras: {e}") }),
    }
}

struct Loader<'a> {
    path: &'a Path,
    buffers: &'a [gltf::buffer::Data],
    node_count: usize,
    model: Model,
}

impl Loader<'_> {
    fn invalid(&self, message: String) -> GltfError {
        GltfError::Invalid { path: self.path.to_owned(), message }
    }

    fn visit(&mut self, node: &gltf::Node<'_>, parent: DMat4, depth: usize) -> Result<(), GltfError> {
        // A path from a root longer than the number of nodes must revisit one: the file's node
        // graph has a cycle, which would otherwise recurse forever.
        if depth > self.node_count {
            return Err(self.invalid(format!("node {} is part of a cycle in the node hierarchy", node.index())));
        }
        let local = node.transform().matrix().map(|col| col.map(f64::from));
        let world = parent * DMat4::from_cols_array_2d(&local);
        if let Some(mesh) = node.mesh() {
            for primitive in mesh.primitives() {
                self.add_primitive(&mesh, &primitive, &world)?;
            }
        }
        for child in node.children() {
            self.visit(&child, world, depth + 1)?;
        }
        Ok(())
    }

    fn add_primitive(
        &mut self,
        mesh: &gltf::Mesh<'_>,
        primitive: &gltf::Primitive<'_>,
        world: &DMat4,
    ) -> Result<(), GltfError> {
        let mode = primitive.mode();
        if !matches!(mode, Mode::Triangles | Mode::TriangleStrip | Mode::TriangleFan) {
            return Ok(());
        }
        let what = |attribute: &str| format!("mesh {} primitive {}: {attribute}", mesh.index(), primitive.index());
        let buffers = self.buffers;
        let reader = primitive.reader(|buffer| buffers.get(buffer.index()).map(|data| data.0.as_slice()));

        let Some(position_accessor) = primitive.get(&gltf::Semantic::Positions) else {
            return Ok(());
        };
        check_accessor(&position_accessor, &[Dimensions::Vec3], &[DataType::F32])
            .map_err(|m| self.invalid(format!("{}: {m}", what("POSITION"))))?;
        let positions: Vec<Vec3> = reader
            .read_positions()
            .ok_or_else(|| self.invalid(format!("{}: accessor lies outside its buffer", what("POSITION"))))?
            .map(|p| world.transform_point3(DVec3::from(p.map(f64::from))).as_vec3())
            .collect();
        if positions.iter().any(|p| !p.is_finite()) {
            return Err(GltfError::NonFinite { path: self.path.to_owned() });
        }

        let indices: Vec<u32> = match primitive.indices() {
            None => (0..positions.len() as u32).collect(),
            Some(accessor) => {
                check_accessor(&accessor, &[Dimensions::Scalar], &[DataType::U8, DataType::U16, DataType::U32])
                    .map_err(|m| self.invalid(format!("{}: {m}", what("indices"))))?;
                reader
                    .read_indices()
                    .ok_or_else(|| self.invalid(format!("{}: accessor lies outside its buffer", what("indices"))))?
                    .into_u32()
                    .collect()
            }
        };
        if let Some(&bad) = indices.iter().find(|&&i| i as usize >= positions.len()) {
            return Err(self.invalid(format!("{}: index {bad} ≥ vertex count {}", what("indices"), positions.len())));
        }

        let vertex_colors: Option<Vec<[f32; 3]>> = match primitive.get(&gltf::Semantic::Colors(0)) {
            None => None,
            Some(accessor) => {
                check_accessor(
                    &accessor,
                    &[Dimensions::Vec3, Dimensions::Vec4],
                    &[DataType::U8, DataType::U16, DataType::F32],
                )
                .map_err(|m| self.invalid(format!("{}: {m}", what("COLOR_0"))))?;
                let colors: Vec<[f32; 3]> = reader
                    .read_colors(0)
                    .ok_or_else(|| self.invalid(format!("{}: accessor lies outside its buffer", what("COLOR_0"))))?
                    .into_rgb_f32()
                    .collect();
                if colors.len() != positions.len() {
                    return Err(self.invalid(format!(
                        "{}: {} colours for {} vertices",
                        what("COLOR_0"),
                        colors.len(),
                        positions.len()
                    )));
                }
                Some(colors)
            }
        };

        let material = primitive.material();
        let terminal_name = material.name().or(mesh.name()).unwrap_or(DEFAULT_TERMINAL);
        let terminal = self.model.terminal_id(terminal_name);
        let base = material.pbr_metallic_roughness().base_color_factor();
        // A mirroring transform turns counter-clockwise triangles clockwise; swapping two
        // vertices restores the outward normal.
        let mirrored = world.determinant() < 0.0;

        for [a, b, c] in triangles(mode, &indices) {
            let (b, c) = if mirrored { (c, b) } else { (b, c) };
            let tint = match &vertex_colors {
                None => [1.0; 3],
                Some(colors) => {
                    let [ca, cb, cc] = [a, b, c].map(|i| colors[i as usize]);
                    [0, 1, 2].map(|k| (ca[k] + cb[k] + cc[k]) / 3.0)
                }
            };
            let color = [0, 1, 2].map(|k| linear_to_srgb(base[k] * tint[k]));
            let polygon = vec![positions[a as usize], positions[b as usize], positions[c as usize]];
            // Degenerate triangles carry no surface; push_polygon drops them.
            self.model.push_polygon(polygon, terminal, color);
        }
        Ok(())
    }
}

/// Rejects accessors whose layout the gltf crate's readers would misread or panic on.
fn check_accessor(accessor: &gltf::Accessor<'_>, dimensions: &[Dimensions], types: &[DataType]) -> Result<(), String> {
    if !dimensions.contains(&accessor.dimensions()) || !types.contains(&accessor.data_type()) {
        return Err(format!("unsupported layout {:?} of {:?}", accessor.dimensions(), accessor.data_type()));
    }
    if accessor.count() == 0 {
        return Err("accessor has no elements".to_owned());
    }
    if let Some(stride) = accessor.view().and_then(|v| v.stride()) {
        if stride < accessor.size() {
            return Err(format!("byte stride {stride} is smaller than the element size {}", accessor.size()));
        }
    }
    if let Some(sparse) = accessor.sparse() {
        if sparse.count() == 0 {
            return Err("sparse accessor has no elements".to_owned());
        }
    }
    Ok(())
}

/// The triangles of a primitive as vertex-index triples, in the winding glTF defines per mode.
fn triangles(mode: Mode, indices: &[u32]) -> Vec<[u32; 3]> {
    match mode {
        Mode::TriangleStrip => (0..indices.len().saturating_sub(2))
            .map(|i| {
                let odd = i % 2;
                [indices[i], indices[i + 1 + odd], indices[i + 2 - odd]]
            })
            .collect(),
        Mode::TriangleFan => {
            (1..indices.len().saturating_sub(1)).map(|i| [indices[i], indices[i + 1], indices[0]]).collect()
        }
        _ => indices.chunks_exact(3).map(|t| [t[0], t[1], t[2]]).collect(),
    }
}

// Both conversions run in f64 and clamp their result, so 0 and 1 map exactly onto 0 and 1.
fn linear_to_srgb(c: f32) -> f32 {
    let c = f64::from(c.clamp(0.0, 1.0));
    let srgb = if c <= 0.003_130_8 { 12.92 * c } else { 1.055 * c.powf(1.0 / 2.4) - 0.055 };
    (srgb as f32).clamp(0.0, 1.0)
}

fn srgb_to_linear(c: f32) -> f32 {
    let c = f64::from(c.clamp(0.0, 1.0));
    let linear = if c <= 0.040_45 { c / 12.92 } else { ((c + 0.055) / 1.055).powf(2.4) };
    (linear as f32).clamp(0.0, 1.0)
}

const GLB_MAGIC: &[u8; 4] = b"glTF";
const GLB_VERSION: u32 = 2;
const CHUNK_JSON: u32 = 0x4E4F_534A;
const CHUNK_BIN: u32 = 0x004E_4942;
const TARGET_ARRAY_BUFFER: u32 = 34962;
const TARGET_ELEMENT_ARRAY_BUFFER: u32 = 34963;
const COMPONENT_FLOAT: u32 = 5126;
const COMPONENT_UNSIGNED_INT: u32 = 5125;

/// Writes `model` as a `.glb` file, atomically: the bytes go to `<path>.tmp` in the same folder,
/// which is then renamed over `path`. `extras` (an object, or null) gets a `"terminals"` entry
/// listing the terminal names and becomes the scene's extras.
pub fn write_glb(model: &Model, extras: &Value, path: &Path) -> Result<(), GltfError> {
    let bytes = encode_glb(model, extras, path)?;
    let mut tmp_name = path.file_name().unwrap_or_default().to_owned();
    tmp_name.push(".tmp");
    let tmp = path.with_file_name(tmp_name);
    let io_error = |source| GltfError::Io { path: path.to_owned(), source };
    let written = std::fs::File::create(&tmp).and_then(|mut file| {
        file.write_all(&bytes)?;
        file.sync_all()
    });
    if let Err(source) = written.and_then(|()| std::fs::rename(&tmp, path)) {
        // The temporary file is all that a failed write leaves behind; removing it is best effort.
        let _ = std::fs::remove_file(&tmp);
        return Err(io_error(source));
    }
    Ok(())
}

/// Grows the BIN chunk, each accessor's data starting at a 4-byte boundary.
struct BinBuilder {
    bin: Vec<u8>,
    views: Vec<Value>,
    accessors: Vec<Value>,
}

impl BinBuilder {
    fn push_vec3(&mut self, data: &[[f32; 3]], with_bounds: bool) -> usize {
        let offset = self.bin.len();
        for v in data {
            for c in v {
                self.bin.extend_from_slice(&c.to_le_bytes());
            }
        }
        let mut accessor = json!({
            "bufferView": self.views.len(), "componentType": COMPONENT_FLOAT,
            "count": data.len(), "type": "VEC3",
        });
        if with_bounds {
            let (min, max) = data.iter().fold(([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]), |(lo, hi), v| {
                ([0, 1, 2].map(|k| lo[k].min(v[k])), [0, 1, 2].map(|k| hi[k].max(v[k])))
            });
            accessor["min"] = json!(min);
            accessor["max"] = json!(max);
        }
        self.finish(offset, TARGET_ARRAY_BUFFER, accessor)
    }

    fn push_indices(&mut self, data: &[u32]) -> usize {
        let offset = self.bin.len();
        for i in data {
            self.bin.extend_from_slice(&i.to_le_bytes());
        }
        let accessor = json!({
            "bufferView": self.views.len(), "componentType": COMPONENT_UNSIGNED_INT,
            "count": data.len(), "type": "SCALAR",
        });
        self.finish(offset, TARGET_ELEMENT_ARRAY_BUFFER, accessor)
    }

    fn finish(&mut self, offset: usize, target: u32, accessor: Value) -> usize {
        self.views.push(json!({
            "buffer": 0, "byteOffset": offset, "byteLength": self.bin.len() - offset, "target": target,
        }));
        self.accessors.push(accessor);
        self.accessors.len() - 1
    }
}

fn encode_glb(model: &Model, extras: &Value, path: &Path) -> Result<Vec<u8>, GltfError> {
    let mut scene_extras = match extras {
        Value::Null => serde_json::Map::new(),
        Value::Object(map) => map.clone(),
        other => return Err(GltfError::ExtrasNotObject { path: path.to_owned(), kind: json_kind(other) }),
    };
    scene_extras.insert("terminals".to_owned(), json!(model.terminals));

    let triangulation = model.triangulate();
    let mut builder = BinBuilder { bin: Vec::new(), views: Vec::new(), accessors: Vec::new() };
    let mut primitives = Vec::new();
    let mut materials = Vec::new();
    for (terminal, name) in model.terminals.iter().enumerate() {
        // Vertices belong to exactly one face, so a terminal's vertices are a subset that only
        // needs renumbering.
        let mut remap = vec![u32::MAX; triangulation.positions.len()];
        let (mut positions, mut normals, mut colors, mut indices) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for triangle in triangulation.indices.chunks_exact(3) {
            let face = &model.faces[triangulation.vertex_face[triangle[0] as usize] as usize];
            if face.terminal as usize != terminal {
                continue;
            }
            for &v in triangle {
                if remap[v as usize] == u32::MAX {
                    remap[v as usize] = positions.len() as u32;
                    positions.push(triangulation.positions[v as usize].to_array());
                    normals.push(face.normal.to_array());
                    colors.push(face.color.map(srgb_to_linear));
                }
                indices.push(remap[v as usize]);
            }
        }
        if indices.is_empty() {
            continue;
        }
        let position = builder.push_vec3(&positions, true);
        let normal = builder.push_vec3(&normals, false);
        let color = builder.push_vec3(&colors, false);
        let index = builder.push_indices(&indices);
        primitives.push(json!({
            "attributes": {"POSITION": position, "NORMAL": normal, "COLOR_0": color},
            "indices": index, "material": materials.len(), "mode": 4,
        }));
        materials.push(json!({
            "name": name, "doubleSided": true,
            "pbrMetallicRoughness": {"baseColorFactor": [1.0, 1.0, 1.0, 1.0], "metallicFactor": 0.0, "roughnessFactor": 1.0},
        }));
    }
    if primitives.is_empty() {
        return Err(GltfError::NoTriangles { path: path.to_owned() });
    }
    let bin_length = builder.bin.len();
    let document = json!({
        "asset": {"version": "2.0", "generator": concat!("thumbgal ", env!("CARGO_PKG_VERSION"))},
        "scene": 0,
        "scenes": [{"nodes": [0], "extras": scene_extras}],
        "nodes": [{"mesh": 0, "name": "model"}],
        "meshes": [{"name": "model", "primitives": primitives}],
        "materials": materials,
        "buffers": [{"byteLength": bin_length}],
        "bufferViews": builder.views,
        "accessors": builder.accessors,
    });
    let mut json_chunk = serde_json::to_vec(&document)
        .map_err(|e| GltfError::Invalid { path: path.to_owned(), message: format!("extras: {e}") })?;
    pad_to_4(&mut json_chunk, b' ');
    let mut bin_chunk = builder.bin;
    pad_to_4(&mut bin_chunk, 0);

    let total = 12 + 8 + json_chunk.len() + 8 + bin_chunk.len();
    let too_large = || GltfError::TooLarge { path: path.to_owned() };
    let total_u32 = u32::try_from(total).map_err(|_| too_large())?;
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(GLB_MAGIC);
    out.extend_from_slice(&GLB_VERSION.to_le_bytes());
    out.extend_from_slice(&total_u32.to_le_bytes());
    for (kind, chunk) in [(CHUNK_JSON, &json_chunk), (CHUNK_BIN, &bin_chunk)] {
        let length = u32::try_from(chunk.len()).map_err(|_| too_large())?;
        out.extend_from_slice(&length.to_le_bytes());
        out.extend_from_slice(&kind.to_le_bytes());
        out.extend_from_slice(chunk);
    }
    Ok(out)
}

fn pad_to_4(bytes: &mut Vec<u8>, fill: u8) {
    bytes.resize(bytes.len().next_multiple_of(4), fill);
}

fn json_kind(value: &Value) -> &'static str {
    match value {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "an array",
        Value::Object(_) => "an object",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn srgb_conversion_round_trips() {
        for i in 0..=255 {
            let c = i as f32 / 255.0;
            assert!((linear_to_srgb(srgb_to_linear(c)) - c).abs() < 1e-5, "{c}");
        }
    }

    #[test]
    fn strip_and_fan_follow_gltf_winding() {
        assert_eq!(triangles(Mode::TriangleStrip, &[0, 1, 2, 3]), vec![[0, 1, 2], [1, 3, 2]]);
        assert_eq!(triangles(Mode::TriangleFan, &[0, 1, 2, 3]), vec![[1, 2, 0], [2, 3, 0]]);
        assert!(triangles(Mode::Triangles, &[0, 1]).is_empty());
    }
}
