//! glTF import (`.gltf` and `.glb`) and `.glb` export of a [`Model`].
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
//!
//! Hostile files: the file and every buffer are read only from regular files, never past
//! [`MAX_FILE_BYTES`] or a buffer's `byteLength`; buffer URIs are `data:` URIs or relative paths
//! that stay inside the folder given as the root (the file's own folder, or the rule folder for
//! `i()` assets); image URIs are never read. Accessor sizes, the node hierarchy's depth and the
//! number of triangles after instancing are checked against their limits before anything is
//! allocated for them.

use std::path::{Component, Path, PathBuf};

use base64::Engine as _;
use glam::{DMat4, DVec3, Vec3};
use gltf::accessor::{DataType, Dimensions};
use gltf::mesh::Mode;
use serde_json::{json, Value};

use super::{coordinate_in_range, Model, MAX_COORDINATE};
use crate::files::{folder_of, read_regular, read_regular_prefix, InputError};

/// Largest `.gltf`/`.glb` file, and largest buffer, that an import reads.
pub const MAX_FILE_BYTES: u64 = 1 << 30;
/// Most elements an accessor may have.
pub const MAX_ACCESSOR_ELEMENTS: usize = 1 << 24;
/// Most elements of an accessor without a buffer view: it is all zeros but for its sparse
/// substitutions, so its size is not backed by any data and a few bytes of JSON could otherwise
/// ask for gigabytes.
pub const MAX_UNBACKED_ACCESSOR_ELEMENTS: usize = 1 << 16;
/// Most triangles a scene may have, counted with every instance of a mesh (a node graph that
/// reuses nodes multiplies them); the grammar's face limit.
pub const MAX_TRIANGLES: u64 = 4_000_000;
/// Deepest node hierarchy an import follows.
pub const MAX_NODE_DEPTH: usize = 256;

/// Material and mesh names that are missing fall back to this terminal type.
const DEFAULT_TERMINAL: &str = "default";

#[derive(Debug, thiserror::Error)]
pub enum GltfError {
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    #[error(transparent)]
    Input(#[from] InputError),
    #[error("{}: not a valid glTF file: {message}", path.display())]
    Parse { path: PathBuf, message: String },
    #[error("{}: invalid glTF content: {message}", path.display())]
    Invalid { path: PathBuf, message: String },
    #[error("{}: the scene contains no triangles", path.display())]
    NoTriangles { path: PathBuf },
    #[error("{}: {node}: a vertex lies at {}, outside the ±{MAX_COORDINATE} m a model may span", path.display(), super::format_point(glam::DVec3::from_array(*at)))]
    OutOfRange { path: PathBuf, node: String, at: [f64; 3] },
    #[error("{}: extras to write must be a JSON object or null, got {kind}", path.display())]
    ExtrasNotObject { path: PathBuf, kind: &'static str },
    #[error("{}: the model is too large for a .glb file (its binary chunk exceeds 4 GiB)", path.display())]
    TooLarge { path: PathBuf },
}

/// Loads a `.gltf` or `.glb` file into a model; its buffers may not leave its folder.
pub fn load(path: &Path) -> Result<Model, GltfError> {
    load_with_extras(path).map(|(model, _)| model)
}

/// Loads a model whose buffer files must lie inside `root` (an `i()` asset inside its rule
/// file's folder).
pub fn load_within(path: &Path, root: &Path) -> Result<Model, GltfError> {
    load_from(path, root).map(|(model, _)| model)
}

/// Loads a model and the extras that describe it: those of the loaded scene, else of the asset,
/// else of the scene's first root node; `Value::Null` when none has any.
pub fn load_with_extras(path: &Path) -> Result<(Model, Value), GltfError> {
    load_from(path, folder_of(path))
}

fn load_from(path: &Path, root: &Path) -> Result<(Model, Value), GltfError> {
    let bytes = read_regular(path, MAX_FILE_BYTES)?;
    load_bytes(&bytes, path, root)
}

/// Imports the bytes of a `.gltf`/`.glb` file that was read from `path`.
pub fn load_bytes(bytes: &[u8], path: &Path, root: &Path) -> Result<(Model, Value), GltfError> {
    let parse_error = |e: gltf::Error| GltfError::Parse { path: path.to_owned(), message: e.to_string() };
    let gltf::Gltf { document, blob } = gltf::Gltf::from_slice_without_validation(bytes).map_err(parse_error)?;
    let json = document.into_json();
    // gltf-json's validation indexes the accessors that primitives name before checking the
    // indices (it panics on a POSITION beyond the accessor list): those are checked first.
    let accessor_count = json.accessors.len();
    for (m, mesh) in json.meshes.iter().enumerate() {
        for (p, primitive) in mesh.primitives.iter().enumerate() {
            let named = primitive.attributes.values().chain(primitive.indices.as_ref());
            if let Some(bad) = named.map(|a| a.value()).find(|&a| a >= accessor_count) {
                return Err(GltfError::Parse {
                    path: path.to_owned(),
                    message: format!("mesh {m} primitive {p} names accessor {bad}, but there are {accessor_count}"),
                });
            }
        }
    }
    let document = gltf::Document::from_json(json).map_err(parse_error)?;
    let roots = scene_roots(&document);
    let invalid = |message: String| GltfError::Invalid { path: path.to_owned(), message };
    let triangles = count_triangles(&document, &roots).map_err(invalid)?;
    if triangles > MAX_TRIANGLES {
        return Err(invalid(format!(
            "the scene has {triangles} triangles with every instance counted, more than the limit of {MAX_TRIANGLES}"
        )));
    }
    let buffers = load_buffers(&document, blob, path, root)?;

    let mut loader = Loader { path, buffers: &buffers, model: Model::new() };
    for node in &roots {
        loader.visit(node, DMat4::IDENTITY)?;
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

/// The triangles of the scene, every instance counted, before anything is read: a node graph
/// that lists a child twice per level doubles them per level. Fails on cycles and on
/// hierarchies deeper than [`MAX_NODE_DEPTH`].
fn count_triangles(document: &gltf::Document, roots: &[gltf::Node<'_>]) -> Result<u64, String> {
    let mesh_triangles: Vec<u64> = document
        .meshes()
        .map(|mesh| {
            mesh.primitives()
                .map(|p| {
                    let Some(positions) = p.get(&gltf::Semantic::Positions) else { return 0 };
                    let n = p.indices().map_or(positions.count(), |i| i.count()) as u64;
                    match p.mode() {
                        Mode::Triangles => n / 3,
                        Mode::TriangleStrip | Mode::TriangleFan => n.saturating_sub(2),
                        _ => 0,
                    }
                })
                .sum()
        })
        .collect();
    // None: not counted yet; Some(None): on the current path (a second visit is a cycle).
    let mut totals: Vec<Option<Option<u64>>> = vec![None; document.nodes().count()];
    fn node_total(
        node: &gltf::Node<'_>,
        depth: usize,
        mesh_triangles: &[u64],
        totals: &mut [Option<Option<u64>>],
    ) -> Result<u64, String> {
        match totals[node.index()] {
            Some(Some(total)) => return Ok(total),
            Some(None) => return Err(format!("node {} is part of a cycle in the node hierarchy", node.index())),
            None => {}
        }
        if depth >= MAX_NODE_DEPTH {
            return Err(format!(
                "the node hierarchy is deeper than {MAX_NODE_DEPTH} levels (at node {})",
                node.index()
            ));
        }
        totals[node.index()] = Some(None);
        let mut total = node.mesh().map_or(0, |m| mesh_triangles[m.index()]);
        for child in node.children() {
            total = total.saturating_add(node_total(&child, depth + 1, mesh_triangles, totals)?);
        }
        totals[node.index()] = Some(Some(total));
        Ok(total)
    }
    let mut total = 0u64;
    for root in roots {
        total = total.saturating_add(node_total(root, 0, &mesh_triangles, &mut totals)?);
    }
    Ok(total)
}

/// Every buffer's bytes, exactly `byteLength` of them: the GLB's binary chunk, a `data:` URI, or
/// a file named by a relative URI that stays inside `root`.
fn load_buffers(
    document: &gltf::Document,
    mut blob: Option<Vec<u8>>,
    path: &Path,
    root: &Path,
) -> Result<Vec<Vec<u8>>, GltfError> {
    let invalid = |message: String| GltfError::Invalid { path: path.to_owned(), message };
    let dir = folder_of(path);
    document
        .buffers()
        .map(|buffer| {
            let index = buffer.index();
            let length = buffer.length();
            if length as u64 > MAX_FILE_BYTES {
                return Err(invalid(format!(
                    "buffer {index}: byteLength {length} is over the limit of {MAX_FILE_BYTES}"
                )));
            }
            let mut data = match buffer.source() {
                gltf::buffer::Source::Bin => {
                    blob.take().ok_or_else(|| invalid(format!("buffer {index}: the file has no binary chunk")))?
                }
                gltf::buffer::Source::Uri(uri) => match uri.strip_prefix("data:") {
                    Some(data) => decode_data_uri(data).map_err(|m| invalid(format!("buffer {index}: {m}")))?,
                    None => {
                        let file = confine_uri(uri, dir, root).map_err(|m| invalid(format!("buffer {index}: {m}")))?;
                        read_regular_prefix(&file, length as u64)?
                    }
                },
            };
            if data.len() < length {
                return Err(invalid(format!(
                    "buffer {index}: {} bytes of data for a byteLength of {length}",
                    data.len()
                )));
            }
            data.truncate(length);
            Ok(data)
        })
        .collect()
}

/// The bytes of a base64 `data:` URI (the part after `data:`).
fn decode_data_uri(data: &str) -> Result<Vec<u8>, String> {
    let (header, payload) = data.split_once(',').ok_or("a data: URI without a `,`")?;
    if !header.ends_with(";base64") {
        return Err("only base64 data: URIs are read".to_owned());
    }
    base64::engine::general_purpose::STANDARD.decode(payload).map_err(|e| format!("data: URI: {e}"))
}

/// The file a relative buffer URI names, resolved in `dir` (the glTF file's folder), which must
/// lie inside `root`, through links too. URIs with a scheme, absolute paths and paths that climb
/// out of `root` are refused.
fn confine_uri(uri: &str, dir: &Path, root: &Path) -> Result<PathBuf, String> {
    let scheme_end = uri.find(':');
    if scheme_end.is_some_and(|colon| uri.find('/').is_none_or(|slash| colon < slash)) {
        return Err(format!("URI `{uri}` has a scheme; only relative paths and data: URIs are read"));
    }
    let decoded = percent_decode(uri).ok_or_else(|| format!("URI `{uri}` is not valid percent-encoded UTF-8"))?;
    let relative = Path::new(&decoded);
    if relative.components().any(|c| matches!(c, Component::RootDir | Component::Prefix(_))) || decoded.contains('\\') {
        return Err(format!("URI `{uri}` is absolute; buffer URIs are relative to the glTF file"));
    }
    let root = root.canonicalize().map_err(|e| format!("cannot resolve the folder `{}`: {e}", root.display()))?;
    let dir = dir.canonicalize().map_err(|e| format!("cannot resolve the folder `{}`: {e}", dir.display()))?;
    let outside = || format!("URI `{uri}` leads outside the folder {}", root.display());
    // First by its text (nothing outside is touched), then with links followed.
    let mut lexical = dir.clone();
    for component in relative.components() {
        match component {
            Component::ParentDir => {
                lexical.pop();
            }
            Component::Normal(part) => lexical.push(part),
            _ => {}
        }
    }
    if !lexical.starts_with(&root) {
        return Err(outside());
    }
    let canonical = lexical.canonicalize().map_err(|e| format!("cannot open `{}`: {e}", lexical.display()))?;
    if !canonical.starts_with(&root) {
        return Err(outside());
    }
    Ok(canonical)
}

/// Decodes `%XX` escapes (RFC 3986); `None` for a bad escape or bytes that are not UTF-8.
fn percent_decode(text: &str) -> Option<String> {
    let bytes = text.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        if bytes[i] == b'%' {
            let hex = std::str::from_utf8(bytes.get(i + 1..i + 3)?).ok()?;
            out.push(u8::from_str_radix(hex, 16).ok()?);
            i += 3;
        } else {
            out.push(bytes[i]);
            i += 1;
        }
    }
    String::from_utf8(out).ok()
}

struct Loader<'a> {
    path: &'a Path,
    buffers: &'a [Vec<u8>],
    model: Model,
}

impl Loader<'_> {
    fn invalid(&self, message: String) -> GltfError {
        GltfError::Invalid { path: self.path.to_owned(), message }
    }

    /// Adds a node's meshes and its children's; `count_triangles` has ruled out cycles and
    /// bounded the depth.
    fn visit(&mut self, node: &gltf::Node<'_>, parent: DMat4) -> Result<(), GltfError> {
        let local = node.transform().matrix().map(|col| col.map(f64::from));
        let world = parent * DMat4::from_cols_array_2d(&local);
        if let Some(mesh) = node.mesh() {
            for primitive in mesh.primitives() {
                self.add_primitive(node, &mesh, &primitive, &world)?;
            }
        }
        for child in node.children() {
            self.visit(&child, world)?;
        }
        Ok(())
    }

    fn add_primitive(
        &mut self,
        node: &gltf::Node<'_>,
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
        let reader = primitive.reader(|buffer| buffers.get(buffer.index()).map(|data| data.as_slice()));

        let Some(position_accessor) = primitive.get(&gltf::Semantic::Positions) else {
            return Ok(());
        };
        check_accessor(&position_accessor, &[Dimensions::Vec3], &[DataType::F32])
            .map_err(|m| self.invalid(format!("{}: {m}", what("POSITION"))))?;
        let world_positions: Vec<DVec3> = reader
            .read_positions()
            .ok_or_else(|| self.invalid(format!("{}: accessor lies outside its buffer", what("POSITION"))))?
            .map(|p| world.transform_point3(DVec3::from(p.map(f64::from))))
            .collect();
        if let Some(p) = world_positions.iter().find(|p| !coordinate_in_range(**p)) {
            let node = match node.name() {
                Some(name) => format!("node {} ({name:?})", node.index()),
                None => format!("node {}", node.index()),
            };
            return Err(GltfError::OutOfRange { path: self.path.to_owned(), node, at: p.to_array() });
        }
        let positions: Vec<Vec3> = world_positions.iter().map(|p| p.as_vec3()).collect();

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
    if accessor.count() > MAX_ACCESSOR_ELEMENTS {
        return Err(format!("{} elements, more than the limit of {MAX_ACCESSOR_ELEMENTS}", accessor.count()));
    }
    if accessor.view().is_none() && accessor.count() > MAX_UNBACKED_ACCESSOR_ELEMENTS {
        return Err(format!(
            "{} elements without a buffer view, more than the limit of {MAX_UNBACKED_ACCESSOR_ELEMENTS}",
            accessor.count()
        ));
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

/// Writes `model` as a `.glb` file, atomically ([`crate::files::write_atomic`]; only a regular
/// file is replaced). `extras` (an object, or null) gets a `"terminals"` entry
/// listing the terminal names and becomes the scene's extras.
pub fn write_glb(model: &Model, extras: &Value, path: &Path) -> Result<(), GltfError> {
    crate::files::check_replaceable_file(path).map_err(|source| GltfError::Io { path: path.to_owned(), source })?;
    let bytes = encode_glb(model, extras, path)?;
    crate::files::write_atomic(path, &bytes).map_err(|source| GltfError::Io { path: path.to_owned(), source })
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

/// The `.glb` bytes of `model` with `extras` as the scene's extras (see [`write_glb`]); `path` names
/// the file in errors.
pub fn encode_glb(model: &Model, extras: &Value, path: &Path) -> Result<Vec<u8>, GltfError> {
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
