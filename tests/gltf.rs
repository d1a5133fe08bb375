//! glTF import and `.glb` export. Test files are built here as JSON with base64 data
//! URIs, so no binaries are shipped.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::path::{Path, PathBuf};

use glam::Vec3;
use serde_json::{json, Value};
use thumbgal::model::gltf::{load, load_with_extras, load_within, write_glb, GltfError, MAX_TRIANGLES};
use thumbgal::model::{Model, DEFAULT_COLOR};

/// The system allocator, counting the bytes each thread asks for, so that "refused before the
/// work" is checked as a bound on the work done rather than on the time it took.
struct Counting;

thread_local! {
    // Const-initialised and without a destructor: reachable from the allocator at any time,
    // thread teardown included, without allocating itself.
    static ALLOCATED: Cell<u64> = const { Cell::new(0) };
}

// SAFETY: every call is forwarded unchanged to `System`; the counter only observes sizes.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = ALLOCATED.try_with(|a| a.set(a.get().saturating_add(layout.size() as u64)));
        // SAFETY: the caller's contract for `alloc` is passed on as is.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `System.alloc` with this layout (see `alloc`).
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let _ = ALLOCATED.try_with(|a| a.set(a.get().saturating_add(new_size as u64)));
        // SAFETY: as in `dealloc`; the caller's contract for `realloc` is passed on as is.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static COUNTING: Counting = Counting;

/// `f`'s result and the bytes this thread allocated while it ran (reallocations counted at their
/// new size, so growing a buffer counts every step).
fn allocated_by<T>(f: impl FnOnce() -> T) -> (T, u64) {
    let before = ALLOCATED.with(Cell::get);
    let result = f();
    (result, ALLOCATED.with(Cell::get) - before)
}

/// Far below what the refused work would allocate (36 bytes per triangle or vertex), far above
/// what reading and refusing a small document takes.
const REFUSAL_BYTES: u64 = 1 << 20;

fn base64(bytes: &[u8]) -> String {
    const ALPHABET: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::new();
    for chunk in bytes.chunks(3) {
        let b = [chunk[0], *chunk.get(1).unwrap_or(&0), *chunk.get(2).unwrap_or(&0)];
        let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        for k in 0..4 {
            if k <= chunk.len() {
                out.push(ALPHABET[(n >> (18 - 6 * k) & 63) as usize] as char);
            } else {
                out.push('=');
            }
        }
    }
    out
}

/// One buffer holding `positions` (VEC3 f32) and optionally u32 `indices` after them.
struct Geometry {
    positions: Vec<[f32; 3]>,
    indices: Option<Vec<u32>>,
}

/// A .gltf document with one mesh per geometry (one primitive each) and the given nodes and
/// materials; `primitive_extra` is merged into every primitive (mode, material).
fn gltf_document(geometries: &[Geometry], nodes: Value, materials: Value, primitive_extra: Value) -> Value {
    let mut bin = Vec::new();
    let mut views = Vec::new();
    let mut accessors = Vec::new();
    let mut meshes = Vec::new();
    for (g, geometry) in geometries.iter().enumerate() {
        let offset = bin.len();
        for p in &geometry.positions {
            for c in p {
                bin.extend_from_slice(&c.to_le_bytes());
            }
        }
        views.push(json!({"buffer": 0, "byteOffset": offset, "byteLength": bin.len() - offset}));
        // glTF requires POSITION bounds; f32::min/max skip NaN, so a NaN vertex still gets
        // representable bounds and reaches the loader.
        let (min, max) = geometry.positions.iter().fold(([f32::MAX; 3], [f32::MIN; 3]), |(lo, hi), p| {
            ([0, 1, 2].map(|k| lo[k].min(p[k])), [0, 1, 2].map(|k| hi[k].max(p[k])))
        });
        accessors.push(json!({
            "bufferView": views.len() - 1, "componentType": 5126, "count": geometry.positions.len(), "type": "VEC3",
            "min": min, "max": max,
        }));
        let mut primitive = json!({"attributes": {"POSITION": accessors.len() - 1}});
        if let Some(indices) = &geometry.indices {
            let offset = bin.len();
            for i in indices {
                bin.extend_from_slice(&i.to_le_bytes());
            }
            views.push(json!({"buffer": 0, "byteOffset": offset, "byteLength": bin.len() - offset}));
            accessors.push(
                json!({"bufferView": views.len() - 1, "componentType": 5125, "count": indices.len(), "type": "SCALAR"}),
            );
            primitive["indices"] = json!(accessors.len() - 1);
        }
        if let (Value::Object(p), Value::Object(extra)) = (&mut primitive, &primitive_extra) {
            p.extend(extra.clone());
        }
        meshes.push(json!({"name": format!("mesh{g}"), "primitives": [primitive]}));
    }
    let node_count = nodes.as_array().map_or(0, Vec::len);
    let mut document = json!({
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": (0..node_count).filter(|i| !is_child(&nodes, *i)).collect::<Vec<_>>()}],
        "nodes": nodes,
        "meshes": meshes,
        "buffers": [{"byteLength": bin.len(), "uri": format!("data:application/octet-stream;base64,{}", base64(&bin))}],
        "bufferViews": views,
        "accessors": accessors,
    });
    if materials.as_array().is_some_and(|m| !m.is_empty()) {
        document["materials"] = materials;
    }
    document
}

fn is_child(nodes: &Value, index: usize) -> bool {
    nodes
        .as_array()
        .into_iter()
        .flatten()
        .any(|n| n["children"].as_array().is_some_and(|c| c.iter().any(|v| v.as_u64() == Some(index as u64))))
}

fn write_json(dir: &Path, name: &str, document: &Value) -> PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, serde_json::to_vec_pretty(document).expect("serialise test document"))
        .expect("write test file");
    path
}

/// A unit right triangle in the xy-plane, counter-clockwise seen from +z (normal +z, area 0.5).
fn unit_triangle() -> Geometry {
    Geometry { positions: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], indices: None }
}

fn sample_model() -> Model {
    let l_shape = [
        Vec3::new(0.0, 0.0, 0.0),
        Vec3::new(0.0, 0.0, -4.0),
        Vec3::new(3.0, 0.0, -4.0),
        Vec3::new(3.0, 0.0, -2.0),
        Vec3::new(1.0, 0.0, -2.0),
        Vec3::new(1.0, 0.0, 0.0),
    ];
    Model::new()
        .with_box(Vec3::ZERO, Vec3::new(2.0, 3.0, 1.0), "Wall", [0.8, 0.2, 0.1])
        .with_prism(&l_shape, 2.5, "Glass", [0.1, 0.4, 0.9])
        .with_box(Vec3::new(5.0, 0.0, 0.0), Vec3::new(6.0, 1.0, 1.0), "Wall", DEFAULT_COLOR)
}

#[test]
fn glb_round_trip_keeps_area_terminals_triangles_colours_and_extras() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("model.glb");
    let model = sample_model();
    let extras = json!({"params": {"floors": 8, "roof": "hip"}});
    write_glb(&model, &extras, &path).expect("write glb");
    assert!(!dir.path().join("model.glb.tmp").exists(), "temporary file left behind");

    let (loaded, loaded_extras) = load_with_extras(&path).expect("load written glb");
    assert_eq!(loaded.terminals, model.terminals);
    assert_eq!(loaded.triangle_count(), model.triangle_count());
    assert!(
        (loaded.total_area() - model.total_area()).abs() < 1e-4,
        "{} vs {}",
        loaded.total_area(),
        model.total_area()
    );
    assert_eq!(loaded_extras["params"], extras["params"]);
    assert_eq!(loaded_extras["terminals"], json!(["Wall", "Glass"]));

    // Per-vertex colours keep each face's own colour, also two colours within one terminal type.
    let colours_of = |m: &Model, terminal: &str| {
        let t = m.terminals.iter().position(|n| n == terminal).expect("terminal present") as u32;
        let mut colours: Vec<[f32; 3]> = m.faces.iter().filter(|f| f.terminal == t).map(|f| f.color).collect();
        colours.sort_by(|a, b| a.partial_cmp(b).expect("finite colours"));
        colours.dedup_by(|a, b| (0..3).all(|k| (a[k] - b[k]).abs() < 1e-4));
        colours
    };
    for terminal in ["Wall", "Glass"] {
        let (a, b) = (colours_of(&model, terminal), colours_of(&loaded, terminal));
        assert_eq!(a.len(), b.len(), "{terminal}: {a:?} vs {b:?}");
        for (x, y) in a.iter().zip(&b) {
            assert!((0..3).all(|k| (x[k] - y[k]).abs() < 1e-4), "{terminal}: {x:?} vs {y:?}");
        }
    }
    // Orientation survives: the area facing each direction is the same before and after.
    assert_eq!(area_by_direction(&loaded), area_by_direction(&model));
}

/// Total area (rounded to 1e-3 m²) of the faces per normal direction (rounded to 1e-3).
fn area_by_direction(model: &Model) -> std::collections::BTreeMap<[i32; 3], i64> {
    let mut areas = std::collections::BTreeMap::<[i32; 3], f64>::new();
    for f in &model.faces {
        *areas.entry(f.normal.to_array().map(|c| (c * 1000.0).round() as i32)).or_default() += f64::from(f.area);
    }
    areas.into_iter().map(|(k, a)| (k, (a * 1000.0).round() as i64)).collect()
}

#[test]
fn writing_replaces_an_existing_file_and_rejects_non_object_extras() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("out.glb");
    std::fs::write(&path, b"old contents").expect("seed file");
    let small = Model::new().with_box(Vec3::ZERO, Vec3::ONE, "A", DEFAULT_COLOR);
    write_glb(&small, &Value::Null, &path).expect("overwrite");
    assert_eq!(load(&path).expect("load").triangle_count(), 12);

    let err = write_glb(&small, &json!([1, 2]), &path).expect_err("array extras");
    assert!(matches!(err, GltfError::ExtrasNotObject { .. }), "{err}");
    assert_eq!(load(&path).expect("old file intact").triangle_count(), 12);

    let err = write_glb(&Model::new(), &Value::Null, &dir.path().join("empty.glb")).expect_err("empty model");
    assert!(matches!(err, GltfError::NoTriangles { .. }), "{err}");
    assert!(!dir.path().join("empty.glb").exists());
}

#[test]
fn node_transforms_are_applied_recursively() {
    let dir = tempfile::tempdir().expect("tempdir");
    // Parent translates by (10, 0, 0); the child scales by 2 and holds the triangle.
    let nodes = json!([
        {"translation": [10.0, 0.0, 0.0], "children": [1]},
        {"scale": [2.0, 2.0, 2.0], "mesh": 0},
    ]);
    let path = write_json(dir.path(), "t.gltf", &gltf_document(&[unit_triangle()], nodes, json!([]), json!({})));
    let model = load(&path).expect("load");
    assert_eq!(model.faces.len(), 1);
    let face = &model.faces[0];
    assert_eq!(face.polygon, vec![Vec3::new(10.0, 0.0, 0.0), Vec3::new(12.0, 0.0, 0.0), Vec3::new(10.0, 2.0, 0.0)]);
    assert!((face.area - 2.0).abs() < 1e-6);
    assert!((face.normal - Vec3::Z).length() < 1e-6);

    // A matrix node rotating 90° about y maps the +z normal to +x.
    let nodes = json!([{"matrix": [0.0, 0.0, -1.0, 0.0,  0.0, 1.0, 0.0, 0.0,  1.0, 0.0, 0.0, 0.0,  0.0, 0.0, 0.0, 1.0], "mesh": 0}]);
    let path = write_json(dir.path(), "m.gltf", &gltf_document(&[unit_triangle()], nodes, json!([]), json!({})));
    let model = load(&path).expect("load");
    let face = &model.faces[0];
    assert!((face.normal - Vec3::X).length() < 1e-6, "{:?}", face.normal);
}

#[test]
fn mirroring_transform_keeps_normals_outward() {
    let dir = tempfile::tempdir().expect("tempdir");
    let nodes = json!([{"scale": [-1.0, 1.0, 1.0], "mesh": 0}]);
    let path = write_json(dir.path(), "mirror.gltf", &gltf_document(&[unit_triangle()], nodes, json!([]), json!({})));
    let model = load(&path).expect("load");
    // Mirroring x keeps a surface facing +z facing +z.
    assert!((model.faces[0].normal - Vec3::Z).length() < 1e-6, "{:?}", model.faces[0].normal);
}

#[test]
fn terminal_names_come_from_material_then_mesh_then_default() {
    let dir = tempfile::tempdir().expect("tempdir");
    let nodes = json!([{"mesh": 0}]);
    let materials =
        json!([{"name": "Glass", "pbrMetallicRoughness": {"baseColorFactor": [1.0, 0.0, 0.214_041_14, 1.0]}}]);
    let path = write_json(
        dir.path(),
        "a.gltf",
        &gltf_document(&[unit_triangle()], nodes.clone(), materials, json!({"material": 0})),
    );
    let model = load(&path).expect("load");
    assert_eq!(model.terminals, vec!["Glass"]);
    // Base colour factors are linear; the model stores sRGB (linear 0.214 is sRGB 0.5).
    let c = model.faces[0].color;
    assert!((c[0] - 1.0).abs() < 1e-4 && c[1].abs() < 1e-4 && (c[2] - 0.5).abs() < 1e-3, "{c:?}");

    let path =
        write_json(dir.path(), "b.gltf", &gltf_document(&[unit_triangle()], nodes.clone(), json!([]), json!({})));
    assert_eq!(load(&path).expect("load").terminals, vec!["mesh0"]);

    let mut document = gltf_document(&[unit_triangle()], nodes, json!([]), json!({}));
    document["meshes"][0].as_object_mut().expect("mesh object").remove("name");
    let path = write_json(dir.path(), "c.gltf", &document);
    let model = load(&path).expect("load");
    assert_eq!(model.terminals, vec!["default"]);
    assert_eq!(model.faces[0].color, [1.0, 1.0, 1.0]);
}

#[test]
fn degenerate_triangles_are_skipped_and_strips_are_read() {
    let dir = tempfile::tempdir().expect("tempdir");
    let quad_strip = Geometry {
        positions: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 1.0, 0.0]],
        indices: Some(vec![0, 1, 2, 3]),
    };
    let path = write_json(
        dir.path(),
        "strip.gltf",
        &gltf_document(&[quad_strip], json!([{"mesh": 0}]), json!([]), json!({"mode": 5})),
    );
    let model = load(&path).expect("load");
    assert_eq!(model.faces.len(), 2);
    assert!((model.total_area() - 1.0).abs() < 1e-6);
    assert!(model.faces.iter().all(|f| (f.normal - Vec3::Z).length() < 1e-6), "strip winding flips normals");

    let with_degenerate = Geometry {
        positions: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [2.0, 0.0, 0.0]],
        indices: Some(vec![0, 1, 2, 0, 1, 3]),
    };
    let path = write_json(
        dir.path(),
        "deg.gltf",
        &gltf_document(&[with_degenerate], json!([{"mesh": 0}]), json!([]), json!({})),
    );
    assert_eq!(load(&path).expect("load").faces.len(), 1);
}

#[test]
fn extras_fall_back_from_scene_to_asset_to_first_node() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut document =
        gltf_document(&[unit_triangle()], json!([{"mesh": 0, "extras": {"from": "node"}}]), json!([]), json!({}));
    let path = write_json(dir.path(), "n.gltf", &document);
    assert_eq!(load_with_extras(&path).expect("load").1, json!({"from": "node"}));
    document["asset"]["extras"] = json!({"from": "asset"});
    let path = write_json(dir.path(), "a.gltf", &document);
    assert_eq!(load_with_extras(&path).expect("load").1, json!({"from": "asset"}));
    document["scenes"][0]["extras"] = json!({"from": "scene"});
    let path = write_json(dir.path(), "s.gltf", &document);
    assert_eq!(load_with_extras(&path).expect("load").1, json!({"from": "scene"}));

    let plain = gltf_document(&[unit_triangle()], json!([{"mesh": 0}]), json!([]), json!({}));
    let path = write_json(dir.path(), "p.gltf", &plain);
    assert_eq!(load_with_extras(&path).expect("load").1, Value::Null);
}

#[test]
fn missing_and_corrupt_files_are_errors_naming_the_file() {
    let dir = tempfile::tempdir().expect("tempdir");
    let missing = dir.path().join("missing.glb");
    let err = load(&missing).expect_err("missing file");
    assert!(matches!(err, GltfError::Input(_)), "{err}");
    assert!(err.to_string().contains("missing.glb"), "{err}");

    let garbage = dir.path().join("garbage.gltf");
    std::fs::write(&garbage, b"{ this is not json").expect("write");
    let err = load(&garbage).expect_err("corrupt json");
    assert!(matches!(err, GltfError::Parse { .. }), "{err}");
    assert!(err.to_string().contains("garbage.gltf"), "{err}");

    // A valid .glb cut short at several points never panics.
    let good = dir.path().join("good.glb");
    write_glb(&sample_model(), &Value::Null, &good).expect("write");
    let bytes = std::fs::read(&good).expect("read");
    for cut in [0, 3, 12, 20, bytes.len() / 2, bytes.len() - 1] {
        let truncated = dir.path().join(format!("cut{cut}.glb"));
        std::fs::write(&truncated, &bytes[..cut]).expect("write");
        assert!(load(&truncated).is_err(), "truncated at {cut} loaded");
    }
    // Flipped bytes anywhere give a model or an error, never a panic.
    for at in (0..bytes.len()).step_by(37) {
        let mut corrupt = bytes.clone();
        corrupt[at] ^= 0xA5;
        let path = dir.path().join("flip.glb");
        std::fs::write(&path, &corrupt).expect("write");
        let _ = load(&path);
    }
}

#[test]
fn bad_content_is_rejected() {
    let dir = tempfile::tempdir().expect("tempdir");
    let nodes = json!([{"mesh": 0}]);

    let points = gltf_document(&[unit_triangle()], nodes.clone(), json!([]), json!({"mode": 0}));
    let err = load(&write_json(dir.path(), "points.gltf", &points)).expect_err("points only");
    assert!(matches!(err, GltfError::NoTriangles { .. }), "{err}");

    let mut no_nodes = gltf_document(&[unit_triangle()], nodes.clone(), json!([]), json!({}));
    no_nodes["scenes"][0]["nodes"] = json!([]);
    let err = load(&write_json(dir.path(), "empty_scene.gltf", &no_nodes)).expect_err("empty scene");
    assert!(matches!(err, GltfError::NoTriangles { .. }), "{err}");

    let flat = Geometry { positions: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]], indices: None };
    let err = load(&write_json(dir.path(), "flat.gltf", &gltf_document(&[flat], nodes.clone(), json!([]), json!({}))))
        .expect_err("only degenerate triangles");
    assert!(matches!(err, GltfError::NoTriangles { .. }), "{err}");

    let nan = Geometry { positions: vec![[0.0, 0.0, 0.0], [f32::NAN, 0.0, 0.0], [0.0, 1.0, 0.0]], indices: None };
    let err = load(&write_json(dir.path(), "nan.gltf", &gltf_document(&[nan], nodes.clone(), json!([]), json!({}))))
        .expect_err("NaN vertex");
    assert!(matches!(err, GltfError::OutOfRange { .. }), "{err}");
    assert!(err.to_string().contains("nan.gltf"), "{err}");

    let out_of_range = Geometry { positions: unit_triangle().positions, indices: Some(vec![0, 1, 7]) };
    let err = load(&write_json(
        dir.path(),
        "range.gltf",
        &gltf_document(&[out_of_range], nodes.clone(), json!([]), json!({})),
    ))
    .expect_err("index out of range");
    assert!(matches!(err, GltfError::Invalid { .. }), "{err}");

    let mut vec2 = gltf_document(&[unit_triangle()], nodes.clone(), json!([]), json!({}));
    vec2["accessors"][0]["type"] = json!("VEC2");
    assert!(load(&write_json(dir.path(), "vec2.gltf", &vec2)).is_err());

    let mut cyclic = gltf_document(
        &[unit_triangle()],
        json!([{"mesh": 0, "children": [1]}, {"children": [0]}]),
        json!([]),
        json!({}),
    );
    cyclic["scenes"][0]["nodes"] = json!([0]);
    let err = load(&write_json(dir.path(), "cycle.gltf", &cyclic)).expect_err("node cycle");
    assert!(matches!(err, GltfError::Invalid { .. } | GltfError::Parse { .. }), "{err}");
}

// ------------------------------------------------------------------------------------------
// Hostile files: each ends in an error naming what is wrong, fast and without large allocations.

/// A document whose buffer 0 is the external file `uri` instead of a data URI.
fn with_buffer_uri(uri: &str, byte_length: usize) -> Value {
    let mut document = gltf_document(&[unit_triangle()], json!([{"mesh": 0}]), json!([]), json!({}));
    document["buffers"][0] = json!({"byteLength": byte_length, "uri": uri});
    document
}

fn triangle_bytes() -> Vec<u8> {
    unit_triangle().positions.iter().flatten().flat_map(|c| c.to_le_bytes()).collect()
}

#[test]
fn a_sparse_accessor_without_a_buffer_view_and_a_huge_count_is_refused_before_allocating() {
    let dir = tempfile::tempdir().expect("tempdir");
    // Counts under the triangle limit too: 3·10⁵ zeros would be 3.6 MB from a 500-byte file.
    for count in [2_000_000_000u64, 300_000_000, 300_000] {
        let mut document = gltf_document(&[unit_triangle()], json!([{"mesh": 0}]), json!([]), json!({}));
        document["accessors"][0] = json!({
            "componentType": 5126, "count": count, "type": "VEC3", "min": [0, 0, 0], "max": [1, 1, 0],
            "sparse": {"count": 1, "indices": {"bufferView": 0, "componentType": 5125},
                       "values": {"bufferView": 0}},
        });
        let path = write_json(dir.path(), "sparse.gltf", &document);
        let (result, bytes) = allocated_by(|| load(&path));
        let err = result.expect_err("huge sparse accessor");
        assert!(err.to_string().contains("limit"), "{err}");
        assert!(bytes < REFUSAL_BYTES, "{count} positions: {bytes} bytes allocated before the refusal");
    }
}

#[test]
fn a_node_graph_that_reuses_children_is_counted_before_it_is_expanded() {
    let dir = tempfile::tempdir().expect("tempdir");
    // Node i lists node i+1 twice: 2^24 instances of one triangle from 25 nodes.
    let mut nodes: Vec<Value> = (0..24).map(|i| json!({"children": [i + 1, i + 1]})).collect();
    nodes.push(json!({"mesh": 0}));
    let mut document = gltf_document(&[unit_triangle()], Value::Array(nodes), json!([]), json!({}));
    document["scenes"][0]["nodes"] = json!([0]);
    let path = write_json(dir.path(), "dag.gltf", &document);
    let (result, bytes) = allocated_by(|| load(&path));
    let err = result.expect_err("2^24 instances");
    assert!(err.to_string().contains("16777216 triangles"), "{err}");
    assert!(err.to_string().contains(&MAX_TRIANGLES.to_string()), "{err}");
    assert!(bytes < REFUSAL_BYTES, "{bytes} bytes allocated before the refusal");

    // A small DAG is a correct result: every instance is there.
    let mut small: Vec<Value> = (0..3).map(|i| json!({"children": [i + 1, i + 1]})).collect();
    small.push(json!({"mesh": 0}));
    let mut document = gltf_document(&[unit_triangle()], Value::Array(small), json!([]), json!({}));
    document["scenes"][0]["nodes"] = json!([0]);
    assert_eq!(load(&write_json(dir.path(), "dag8.gltf", &document)).expect("8 instances").faces.len(), 8);

    let deep: Vec<Value> =
        (0..400).map(|i| if i < 399 { json!({"children": [i + 1]}) } else { json!({"mesh": 0}) }).collect();
    let mut document = gltf_document(&[unit_triangle()], Value::Array(deep), json!([]), json!({}));
    document["scenes"][0]["nodes"] = json!([0]);
    let err = load(&write_json(dir.path(), "deep.gltf", &document)).expect_err("400 levels");
    assert!(err.to_string().contains("deeper than 256"), "{err}");
}

#[test]
fn buffer_uris_stay_inside_the_folder_and_read_only_regular_files() {
    let dir = tempfile::tempdir().expect("tempdir");
    let outside = dir.path().join("secret.bin");
    std::fs::write(&outside, triangle_bytes()).expect("write");
    let assets = dir.path().join("rules/assets");
    std::fs::create_dir_all(&assets).expect("mkdir");
    let n = triangle_bytes().len();
    let refused = [
        ("../../secret.bin", "outside"),
        ("../../rules/../../secret.bin", "outside"),
        ("../../no-such-file.bin", "outside"),
        (outside.to_str().expect("utf-8"), "absolute"),
        ("file:///etc/passwd", "scheme"),
        ("http://example.com/x.bin", "scheme"),
        ("/proc/self/environ", "absolute"),
        ("/dev/zero", "absolute"),
        ("%2e%2e/%2e%2e/secret.bin", "outside"),
    ];
    for (uri, why) in refused {
        let path = write_json(&assets, "a.gltf", &with_buffer_uri(uri, n));
        let err = load(&path).expect_err(uri);
        assert!(err.to_string().contains(why), "{uri}: {err}");
    }
    // A link inside the folder that leads out of it is refused too.
    std::os::unix::fs::symlink(&outside, assets.join("link.bin")).expect("symlink");
    let err = load(&write_json(&assets, "a.gltf", &with_buffer_uri("link.bin", n))).expect_err("link out");
    assert!(err.to_string().contains("outside"), "{err}");
    // A device reached through a link inside the folder: the root check stops it first.
    std::os::unix::fs::symlink("/dev/zero", assets.join("zero.bin")).expect("symlink");
    assert!(load(&write_json(&assets, "a.gltf", &with_buffer_uri("zero.bin", n))).is_err());

    // A relative file inside the folder works, also percent-encoded, read up to byteLength only.
    let mut long = triangle_bytes();
    long.extend_from_slice(&[0xAB; 1000]);
    std::fs::write(assets.join("tri angle.bin"), &long).expect("write");
    let model = load(&write_json(&assets, "a.gltf", &with_buffer_uri("tri%20angle.bin", n))).expect("relative URI");
    assert_eq!(model.faces.len(), 1);
    // Shorter than its byteLength is an error.
    let err =
        load(&write_json(&assets, "a.gltf", &with_buffer_uri("tri%20angle.bin", long.len() + 1))).expect_err("short");
    assert!(err.to_string().contains("byteLength"), "{err}");

    // An i() asset's buffers must stay inside the rule folder: `../` out of assets/ is fine
    // there, out of rules/ is not.
    std::fs::write(dir.path().join("rules/tri.bin"), triangle_bytes()).expect("write");
    let path = write_json(&assets, "a.gltf", &with_buffer_uri("../tri.bin", n));
    assert!(load(&path).is_err(), "outside the asset's own folder");
    assert_eq!(load_within(&path, &dir.path().join("rules")).expect("inside the rule folder").faces.len(), 1);
    let path = write_json(&assets, "a.gltf", &with_buffer_uri("../../secret.bin", n));
    assert!(load_within(&path, &dir.path().join("rules")).is_err());
}

#[test]
fn fifos_and_devices_are_refused_without_blocking() {
    let dir = tempfile::tempdir().expect("tempdir");
    let fifo = dir.path().join("x.glb");
    assert!(std::process::Command::new("mkfifo").arg(&fifo).status().expect("mkfifo").success());
    let err = load(&fifo).expect_err("a FIFO");
    assert!(err.to_string().contains("FIFO"), "{err}");
    let err = load(Path::new("/dev/zero")).expect_err("a device");
    assert!(err.to_string().contains("character device"), "{err}");
    // A buffer file that is a FIFO inside the folder.
    let buffer_fifo = dir.path().join("b.bin");
    assert!(std::process::Command::new("mkfifo").arg(&buffer_fifo).status().expect("mkfifo").success());
    let err = load(&write_json(dir.path(), "a.gltf", &with_buffer_uri("b.bin", 36))).expect_err("FIFO buffer");
    assert!(err.to_string().contains("FIFO"), "{err}");
}

#[test]
fn transforms_that_overflow_name_the_node() {
    let dir = tempfile::tempdir().expect("tempdir");
    for (node, what) in [
        (json!({"mesh": 0, "name": "huge", "scale": [1e19, 1e19, 1e19]}), "huge"),
        (json!({"mesh": 0, "name": "far", "translation": [1e10, 0, 0]}), "far"),
        (json!({"mesh": 0, "matrix": [1e30, 0, 0, 0, 0, 1e30, 0, 0, 0, 0, 1e30, 0, 0, 0, 0, 1]}), "node 0"),
    ] {
        let document = gltf_document(&[unit_triangle()], json!([node]), json!([]), json!({}));
        let err = load(&write_json(dir.path(), "t.gltf", &document)).expect_err(what);
        assert!(matches!(err, GltfError::OutOfRange { .. }) && err.to_string().contains(what), "{err}");
    }
}

/// Inputs the fuzz target `gltf` found (tests/regressions/gltf/): each is an error, not a panic.
#[test]
fn fuzz_regressions_are_errors() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/regressions/gltf");
    let mut count = 0;
    for entry in std::fs::read_dir(&dir).expect("regressions folder") {
        let path = entry.expect("entry").path();
        let bytes = std::fs::read(&path).expect("read");
        let result = thumbgal::model::gltf::load_bytes(&bytes, &path, &dir);
        assert!(result.is_err(), "{} loaded", path.display());
        count += 1;
    }
    assert!(count > 0, "no regression inputs in {}", dir.display());
}
