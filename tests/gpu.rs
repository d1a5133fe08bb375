//! GPU reductions against the CPU reference and against analytic values, on lavapipe with the
//! Khronos validation layer on: every test fails if the layer reports anything.

use std::sync::Arc;

use glam::{Quat, Vec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use thumbgal::analysis::abi::{LayerCounters, ThumbnailPush, PACKED_TALLY_MAX_RESOLUTION};
use thumbgal::analysis::attributes::{finalize, pixel_weights, reference_counters, AttributeVector, Variant};
use thumbgal::analysis::camera::Viewpoint;
use thumbgal::analysis::descriptors::{
    finalize_descriptors, reference_descriptor_counters, zernike_basis, Family, ShapeDescriptors,
};
use thumbgal::analysis::sampling::{analyze_samples, ReducePath, SampleAnalysis, SampleSource};
use thumbgal::gpu::{
    AttributeEngine, BatchOutput, EngineConfig, GpuContext, GpuOptions, Job, MemoryModel, PreparedMesh, Readback,
    ReductionStrategy, LAYER_IMAGE_SAMPLES,
};
use thumbgal::grammar::RuleSet;
use thumbgal::model::{Model, Sphere, DEFAULT_COLOR};

/// Validation on, and the memory model `THUMBGAL_MEMORY` asks for (scripts/test runs this file
/// in both).
fn gpu_options() -> GpuOptions {
    let memory = MemoryModel::from_env().expect("THUMBGAL_MEMORY is native or discrete");
    GpuOptions { validation: true, memory, ..Default::default() }
}

/// An engine on the CPU device with validation; `check` asserts the layer stayed silent.
struct TestGpu {
    engine: AttributeEngine,
    ctx: Arc<GpuContext>,
}

impl TestGpu {
    /// An engine with the device's preferred strategy.
    fn new() -> Self {
        Self::with_descriptors(None, ShapeDescriptors::None)
    }

    fn with_strategy(strategy: ReductionStrategy) -> Self {
        Self::with_descriptors(Some(strategy), ShapeDescriptors::None)
    }

    fn with_descriptors(strategy: Option<ReductionStrategy>, descriptors: ShapeDescriptors) -> Self {
        let ctx = Arc::new(
            GpuContext::new(&gpu_options()).expect("a Vulkan device with the validation layer (run ./scripts/setup)"),
        );
        let config = EngineConfig { strategy, descriptors, ..EngineConfig::default() };
        let engine = AttributeEngine::new(ctx.clone(), config).expect("engine");
        TestGpu { engine, ctx }
    }

    fn check(self) {
        let TestGpu { engine, ctx } = self;
        drop(engine);
        let messages = ctx.validation_messages();
        assert!(messages.is_empty(), "validation layer reported:\n{}", messages.join("\n"));
    }
}

fn random_boxes(rng: &mut ChaCha8Rng, count: usize) -> Model {
    let terminals = ["wall", "glass", "roof", "metal"];
    let mut model = Model::new();
    for _ in 0..count {
        let size = Vec3::new(rng.gen_range(0.2..3.0), rng.gen_range(0.2..3.0), rng.gen_range(0.2..3.0));
        let color = [rng.gen(), rng.gen(), rng.gen()];
        let mut b = Model::new().with_box(-size / 2.0, size / 2.0, terminals[rng.gen_range(0..terminals.len())], color);
        let rotation = Quat::from_euler(
            glam::EulerRot::XYZ,
            rng.gen_range(0.0..6.3),
            rng.gen_range(0.0..6.3),
            rng.gen_range(0.0..6.3),
        );
        let offset = Vec3::new(rng.gen_range(-5.0..5.0), rng.gen_range(-5.0..5.0), rng.gen_range(-5.0..5.0));
        for f in &mut b.faces {
            f.normal = rotation * f.normal;
            for p in &mut f.polygon {
                *p = rotation * *p + offset;
            }
        }
        model.append(&b);
    }
    model
}

/// The CPU reference's counters of layer `j` of a batch run at `resolution`.
fn reference_of(out: &BatchOutput, j: usize, resolution: u32) -> LayerCounters {
    let record = &out.jobs[j];
    reference_counters(&out.visibility[j], resolution, record, &out.faces, &pixel_weights(resolution, record.focal_px))
}

/// `count` meshes of 1 to `max_boxes` − 1 random boxes each.
fn random_meshes(rng: &mut ChaCha8Rng, count: usize, max_boxes: usize) -> Vec<PreparedMesh> {
    (0..count)
        .map(|_| {
            let boxes = rng.gen_range(1..max_boxes);
            PreparedMesh::new(&random_boxes(rng, boxes)).expect("mesh")
        })
        .collect()
}

fn random_viewpoint(rng: &mut ChaCha8Rng) -> Viewpoint {
    Viewpoint { azimuth: rng.gen_range(0.0..360.0), elevation: rng.gen_range(-60.0..60.0) }
}

/// Float-derived counters (normal classes, luminance bins) may differ where a pixel's value sits
/// on a rounding boundary; everything that comes from face ids alone must match exactly.
fn assert_counters_match(gpu: &LayerCounters, cpu: &LayerCounters, what: &str) {
    assert_eq!(gpu.object_pixels, cpu.object_pixels, "{what}: object pixels");
    assert_eq!(gpu.silhouette_edges, cpu.silhouette_edges, "{what}: silhouette");
    assert_eq!(
        (gpu.r_minus_min_x, gpu.r_minus_min_y, gpu.max_x_plus1, gpu.max_y_plus1),
        (cpu.r_minus_min_x, cpu.r_minus_min_y, cpu.max_x_plus1, cpu.max_y_plus1),
        "{what}: AABB"
    );
    assert_eq!(gpu.visible_faces, cpu.visible_faces, "{what}: visible faces");
    assert_eq!(gpu.visible_area_fixed, cpu.visible_area_fixed, "{what}: visible area");
    assert_eq!(gpu.terminal_pixels, cpu.terminal_pixels, "{what}: terminal pixels");
    assert_eq!(gpu.terminal_weight, cpu.terminal_weight, "{what}: terminal weights");
    let n = cpu.object_pixels.max(1) as i64;
    let class_diff = (gpu.normal_left as i64 - cpu.normal_left as i64).abs()
        + (gpu.normal_right as i64 - cpu.normal_right as i64).abs()
        + (gpu.normal_up as i64 - cpu.normal_up as i64).abs();
    assert!(class_diff * 10_000 <= 2 * n, "{what}: normal classes differ in {class_diff} of {n} pixels");
    let bin_diff: i64 =
        gpu.luminance_hist.iter().zip(&cpu.luminance_hist).map(|(a, b)| (*a as i64 - *b as i64).abs()).sum();
    assert!(bin_diff * 10_000 <= 2 * n, "{what}: luminance bins differ in {bin_diff} of {n} pixels");
}

fn assert_vectors_close(gpu: &AttributeVector, cpu: &AttributeVector, tol: f32, what: &str) {
    for i in 0..8 {
        assert!(gpu.0[i].is_finite(), "{what}: a{} is not finite", i + 1);
        assert!((gpu.0[i] - cpu.0[i]).abs() <= tol, "{what}: a{} GPU {} vs CPU {}", i + 1, gpu.0[i], cpu.0[i]);
    }
}

#[test]
fn gpu_matches_cpu_reference_on_random_scenes() {
    for strategy in ReductionStrategy::ALL {
        random_scenes_match(strategy);
    }
}

fn random_scenes_match(strategy: ReductionStrategy) {
    let mut gpu = TestGpu::with_strategy(strategy);
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    for (round, resolution) in [64u32, 100, 256, 37, 300].into_iter().enumerate() {
        let meshes = random_meshes(&mut rng, 4, 40);
        let refs: Vec<&PreparedMesh> = meshes.iter().collect();
        let jobs: Vec<Job> = (0..24)
            .map(|i| {
                let mesh = i % meshes.len();
                Job::framing(mesh, meshes[mesh].sphere, random_viewpoint(&mut rng))
            })
            .collect();
        for variant in [Variant::BestView, Variant::Cluster] {
            let out = gpu.engine.run_batch(&refs, &jobs, resolution, variant, Readback::Everything).expect("batch");
            assert_eq!(out.vectors.len(), jobs.len());
            // lavapipe's linear images allow it at every size here, so a fallback to the copy
            // is a bug; the discrete-GPU model runs the copy.
            let in_place = strategy.reads_texels()
                && gpu.ctx.info.kind == thumbgal::gpu::DeviceKind::Cpu
                && gpu_options().memory == MemoryModel::Native;
            assert_eq!(gpu.engine.reads_ids_in_place(), in_place, "{}: ids in place at {resolution}²", strategy.name());
            for j in 0..out.jobs.len() {
                let what = format!("{}: round {round}, {resolution}², job {j}, {variant:?}", strategy.name());
                let cpu = reference_of(&out, j, resolution);
                assert!(cpu.object_pixels > 0, "{what}: the camera must see the model");
                assert_counters_match(&out.counters[j], &cpu, &what);
                // The finalize pass against the same formulas on the CPU, from the GPU counters…
                assert_vectors_close(&out.vectors[j], &finalize(&out.counters[j], resolution, variant), 1e-4, &what);
                // …and the whole GPU path against the whole CPU path.
                assert_vectors_close(&out.vectors[j], &finalize(&cpu, resolution, variant), 1e-4, &what);
            }
        }
    }
    gpu.check();
}

/// The layer strategies walk only a job's pixel box, so no object pixel may lie outside it:
/// checked on the rendered layers for cameras that frame the model, that cut it off at the
/// image's edges and that sit inside its bounding box (a corner behind the eye: the whole
/// layer), and the counters of the strategy that walks the boxes still match the reference.
#[test]
fn pixel_boxes_hold_every_object_pixel() {
    let mut gpu = TestGpu::with_strategy(ReductionStrategy::LayerTexels);
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let (mut partial, mut whole) = (0, 0);
    for resolution in [64u32, 37, 256] {
        let meshes = random_meshes(&mut rng, 3, 30);
        let refs: Vec<&PreparedMesh> = meshes.iter().collect();
        let jobs: Vec<Job> = (0..24)
            .map(|i| {
                let mesh = i % meshes.len();
                let s = meshes[mesh].sphere;
                // Framed, then a sphere shifted and shrunk (the model overflows the image),
                // then one at the centre small enough to put the eye inside the model's box.
                let sphere = match i % 3 {
                    0 => s,
                    1 => Sphere {
                        center: s.center + Vec3::new(rng.gen(), rng.gen(), rng.gen()) * s.radius * 0.5,
                        radius: s.radius * rng.gen_range(0.3..0.9),
                    },
                    _ => Sphere { center: s.center, radius: s.radius * 0.05 },
                };
                Job::framing(mesh, sphere, random_viewpoint(&mut rng))
            })
            .collect();
        let out =
            gpu.engine.run_batch(&refs, &jobs, resolution, Variant::Cluster, Readback::Everything).expect("batch");
        for (j, record) in out.jobs.iter().enumerate() {
            let what = format!("{resolution}², job {j}");
            let [x0, y0, x1, y1] = record.pixel_rect();
            assert!(x0 <= x1 && x1 <= resolution && y0 <= y1 && y1 <= resolution, "{what}: box {x0},{y0}..{x1},{y1}");
            if (x0, y0, x1, y1) == (0, 0, resolution, resolution) {
                whole += 1;
            } else {
                partial += 1;
            }
            for (i, &id) in out.visibility[j].iter().enumerate() {
                let (x, y) = (i as u32 % resolution, i as u32 / resolution);
                assert!(
                    id == 0 || (x0..x1).contains(&x) && (y0..y1).contains(&y),
                    "{what}: pixel {x},{y} outside the box {x0},{y0}..{x1},{y1}"
                );
            }
            assert_counters_match(&out.counters[j], &reference_of(&out, j, resolution), &what);
        }
    }
    assert!(partial > 0 && whole > 0, "boxes smaller than the layer ({partial}) and whole layers ({whole})");
    gpu.check();
}

/// Face tallies are packed into one 64-bit counter up to `PACKED_TALLY_MAX_RESOLUTION` and kept
/// as two counters beyond it: both sides of the boundary give the reference counters, for every
/// strategy that keeps tallies.
#[test]
fn tallies_match_the_reference_on_both_sides_of_the_packing_limit() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let model = random_boxes(&mut rng, 30);
    let mesh = PreparedMesh::new(&model).expect("mesh");
    let jobs: Vec<Job> = (0..2).map(|_| Job::framing(0, mesh.sphere, random_viewpoint(&mut rng))).collect();
    for strategy in ReductionStrategy::ALL.into_iter().filter(|s| s.uses_face_tallies()) {
        let mut gpu = TestGpu::with_strategy(strategy);
        for resolution in [PACKED_TALLY_MAX_RESOLUTION, PACKED_TALLY_MAX_RESOLUTION + 9] {
            // One job a batch: a layer and its readback copy are 17 MB at this size.
            for (j, job) in jobs.iter().enumerate() {
                let out = gpu
                    .engine
                    .run_batch(&[&mesh], std::slice::from_ref(job), resolution, Variant::Cluster, Readback::Everything)
                    .expect("batch");
                let what = format!("{}: {resolution}², job {j}", strategy.name());
                let cpu = reference_of(&out, 0, resolution);
                assert!(cpu.object_pixels > 0, "{what}: the camera must see the model");
                assert_counters_match(&out.counters[0], &cpu, &what);
            }
        }
        gpu.check();
    }
}

fn unit_cube() -> Model {
    Model::new().with_box(Vec3::splat(-0.5), Vec3::splat(0.5), "wall", DEFAULT_COLOR)
}

fn evaluate_one(
    gpu: &mut TestGpu,
    model: &Model,
    viewpoint: Viewpoint,
    resolution: u32,
    variant: Variant,
) -> (AttributeVector, LayerCounters) {
    let mesh = PreparedMesh::new(model).expect("mesh");
    let job = [Job::framing(0, mesh.sphere, viewpoint)];
    let out = gpu.engine.run_batch(&[&mesh], &job, resolution, variant, Readback::Everything).expect("batch");
    (out.vectors[0], out.counters[0])
}

#[test]
fn cube_face_on_is_one_unit_square() {
    let mut gpu = TestGpu::new();
    let cube = unit_cube();
    let front = Viewpoint { azimuth: 0.0, elevation: 0.0 };
    let (best, c) = evaluate_one(&mut gpu, &cube, front, 256, Variant::BestView);
    let (cluster, _) = evaluate_one(&mut gpu, &cube, front, 256, Variant::Cluster);
    assert_eq!(c.visible_faces, 1, "only the front face is visible");
    let (w, h) = c.aabb_size(256);
    assert_eq!(w, h, "a square");
    assert_eq!(c.object_pixels, w * h, "a filled square");
    assert_eq!(c.silhouette_edges, 2 * (w + h));
    assert!((best.0[5] - 1.0).abs() < 1e-6, "a6 = {}", best.0[5]);
    assert!((cluster.0[5] - 0.5).abs() < 1e-6, "a6' = {}", cluster.0[5]);
    let a2 = 2f32.ln() / 1e6f32.ln();
    assert!((best.0[1] - a2).abs() < 1e-4, "a2 = {} vs {a2}", best.0[1]);
    assert!((best.0[6]).abs() < 1e-6, "one terminal type: a7 = log100(1) = 0");
    gpu.check();
}

#[test]
fn cube_from_the_diagonal_sees_three_equal_faces() {
    let mut gpu = TestGpu::new();
    let diagonal = Viewpoint { azimuth: 45.0, elevation: 35.26439 };
    let (cluster, c) = evaluate_one(&mut gpu, &unit_cube(), diagonal, 256, Variant::Cluster);
    assert_eq!(c.visible_faces, 3);
    let a2 = 4f32.ln() / 1e6f32.ln();
    assert!((cluster.0[1] - a2).abs() < 1e-4, "a2 = {} vs {a2}", cluster.0[1]);
    assert!((cluster.0[4] - 0.5).abs() < 0.01, "a5' = {}", cluster.0[4]);
    let up = c.normal_up as f32 / c.object_pixels as f32;
    assert!((up - 1.0 / 3.0).abs() < 0.05, "the top face covers about a third: {up}");
    gpu.check();
}

#[test]
fn empty_view_gives_zeros() {
    let mut gpu = TestGpu::new();
    let mesh = PreparedMesh::new(&unit_cube()).expect("mesh");
    // A camera framing a sphere far away from the model sees nothing.
    let away = Sphere { center: Vec3::new(1000.0, 0.0, 0.0), radius: 1.0 };
    let job = [Job::framing(0, away, Viewpoint { azimuth: 90.0, elevation: 0.0 })];
    for variant in [Variant::BestView, Variant::Cluster] {
        let out = gpu.engine.run_batch(&[&mesh], &job, 128, variant, Readback::Everything).expect("batch");
        assert_eq!(out.counters[0].object_pixels, 0);
        assert_eq!(out.vectors[0].0, [0.0; 8]);
    }
    gpu.check();
}

#[test]
fn two_terminals_of_equal_solid_angle_have_entropy_log100_2() {
    let mut gpu = TestGpu::new();
    // A square facing +z, left half one terminal type and right half another: mirror images
    // about the view axis, so their solid angles are equal.
    let mut model = Model::new();
    let (left, right) = (model.terminal_id("left"), model.terminal_id("right"));
    let quad = |x0: f32, x1: f32| {
        vec![Vec3::new(x0, -1.0, 0.0), Vec3::new(x1, -1.0, 0.0), Vec3::new(x1, 1.0, 0.0), Vec3::new(x0, 1.0, 0.0)]
    };
    model.push_polygon(quad(-1.0, 0.0), left, DEFAULT_COLOR);
    model.push_polygon(quad(0.0, 1.0), right, [0.2, 0.4, 0.9]);
    let (v, c) = evaluate_one(&mut gpu, &model, Viewpoint { azimuth: 0.0, elevation: 0.0 }, 128, Variant::Cluster);
    assert_eq!(c.terminal_pixels[0], c.terminal_pixels[1]);
    assert_eq!(c.terminal_weight[0], c.terminal_weight[1]);
    let expected = 2f32.ln() / 100f32.ln();
    assert!((v.0[7] - expected).abs() < 1e-6, "a8 = {} vs {expected}", v.0[7]);
    assert!((v.0[6] - expected).abs() < 1e-6, "a7 = {} vs {expected}", v.0[6]);
    gpu.check();
}

#[test]
fn a_job_gives_the_same_vector_alone_first_or_last_in_a_batch_of_200() {
    let mut gpu = TestGpu::new();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let models: Vec<Model> = (0..5).map(|_| random_boxes(&mut rng, 12)).collect();
    let meshes: Vec<PreparedMesh> = models.iter().map(|m| PreparedMesh::new(m).expect("mesh")).collect();
    let refs: Vec<&PreparedMesh> = meshes.iter().collect();
    let probe = Job::framing(2, meshes[2].sphere, Viewpoint { azimuth: 33.0, elevation: 21.0 });
    let others: Vec<Job> =
        (0..199).map(|i| Job::framing(i % 5, meshes[i % 5].sphere, random_viewpoint(&mut rng))).collect();
    let alone =
        gpu.engine.run_batch(&refs, &[probe], 96, Variant::Cluster, Readback::Vectors).expect("alone").vectors[0];
    let first: Vec<Job> = std::iter::once(probe).chain(others.iter().copied()).collect();
    let last: Vec<Job> = others.iter().copied().chain(std::iter::once(probe)).collect();
    let v_first =
        gpu.engine.run_batch(&refs, &first, 96, Variant::Cluster, Readback::Vectors).expect("first").vectors[0];
    let v_last =
        gpu.engine.run_batch(&refs, &last, 96, Variant::Cluster, Readback::Vectors).expect("last").vectors[199];
    assert_eq!(alone, v_first);
    assert_eq!(alone, v_last);
    gpu.check();
}

#[test]
fn evaluate_splits_work_beyond_one_batch() {
    let ctx = Arc::new(GpuContext::new(&gpu_options()).expect("device"));
    // A budget of a few layers forces several batches.
    let mut engine =
        AttributeEngine::new(ctx.clone(), EngineConfig { memory_budget: 5 * 64 * 64 * 8, ..EngineConfig::default() })
            .expect("engine");
    assert!(engine.batch_capacity(64, Readback::Vectors) <= 5);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let models: Vec<Model> = (0..3).map(|_| random_boxes(&mut rng, 6)).collect();
    let meshes: Vec<PreparedMesh> = models.iter().map(|m| PreparedMesh::new(m).expect("mesh")).collect();
    let refs: Vec<&PreparedMesh> = meshes.iter().collect();
    let jobs: Vec<Job> =
        (0..17).map(|i| Job::framing(i % 3, meshes[i % 3].sphere, random_viewpoint(&mut rng))).collect();
    let (split, _) = engine.evaluate(&refs, &jobs, 64, Variant::Cluster).expect("split");
    let mut big = AttributeEngine::new(ctx.clone(), EngineConfig::default()).expect("engine");
    let whole = big.run_batch(&refs, &jobs, 64, Variant::Cluster, Readback::Vectors).expect("whole").vectors;
    assert_eq!(split, whole);
    drop((engine, big));
    assert!(ctx.validation_messages().is_empty(), "{:?}", ctx.validation_messages());
}

/// Models of 400 boxes whatever their parameters and start shape (the splits are relative):
/// meshes of one size, so a byte budget holds a known number of them.
const GRID_RULES: &str = "
@Range(5, 30)
attr height = 10
@Range(0.2, 0.9)
attr fill = 0.6
Lot --> extrude(height) split(x) { { '1 / 20 : Column }* }
Column --> split(z) { { '1 / 20 : Cell }* }
Cell --> s('fill, '1, 'fill) center(xz) Box
";

#[test]
fn a_host_byte_budget_splits_batches_of_big_models_and_changes_no_vector() {
    let rules = RuleSet::parse(GRID_RULES, "grid.cga", std::path::Path::new(".")).expect("rules");
    let source = SampleSource::from_rules(rules, 8, 5, &[]).expect("samples");
    let meshes = source.prepare(&(0..source.len()).collect::<Vec<_>>()).expect("meshes");
    let mesh_bytes = meshes[0].gpu_bytes();
    assert!(meshes.iter().all(|m| m.gpu_bytes() == mesh_bytes), "the grid's meshes are of one size");
    let ctx = Arc::new(GpuContext::new(&gpu_options()).expect("device"));
    let viewpoint = Viewpoint { azimuth: 30.0, elevation: 20.0 };
    let analyse = |host_batch_bytes| {
        let config = EngineConfig { host_batch_bytes, ..EngineConfig::default() };
        let mut engine = AttributeEngine::new(ctx.clone(), config).expect("engine");
        analyze_samples(&mut engine, &source, viewpoint, 64, ReducePath::Gpu, &|_| {}).expect("analysis")
    };
    let whole = analyse(EngineConfig::default().host_batch_bytes);
    assert_eq!(whole.timings.batches, 1);
    assert_eq!(whole.timings.peak_held_bytes, 9 * mesh_bytes, "unbounded, the batch holds every model");
    // Three and a half models' worth: batches of three.
    let budget = mesh_bytes * 7 / 2;
    let split = analyse(budget);
    assert_eq!(split.timings.batches, 3);
    assert!(split.timings.peak_held_bytes <= budget, "{} held, budget {budget}", split.timings.peak_held_bytes);
    let bits = |a: &SampleAnalysis| -> Vec<[u32; 8]> { a.vectors.iter().map(|v| v.0.map(f32::to_bits)).collect() };
    assert_eq!(bits(&split), bits(&whole));
    assert_eq!(split.face_counts, whole.face_counts);
    // A budget below one model: every model a batch of its own.
    let alone = analyse(mesh_bytes / 2);
    assert_eq!(alone.timings.batches, 9);
    assert_eq!(alone.timings.peak_held_bytes, mesh_bytes);
    assert_eq!(bits(&alone), bits(&whole));
    assert!(ctx.validation_messages().is_empty(), "{:?}", ctx.validation_messages());
}

#[test]
fn thumbnails_match_the_cpu_reference() {
    let mut gpu = TestGpu::new();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let models = [unit_cube(), random_boxes(&mut rng, 15)];
    let meshes: Vec<PreparedMesh> = models.iter().map(|m| PreparedMesh::new(m).expect("mesh")).collect();
    let refs: Vec<&PreparedMesh> = meshes.iter().collect();
    let jobs: Vec<Job> = (0..4)
        .map(|i| {
            Job::framing(i % 2, meshes[i % 2].sphere, Viewpoint { azimuth: 40.0 * i as f32 + 20.0, elevation: 25.0 })
        })
        .collect();
    let size = 80;
    let images = gpu.engine.render_thumbnails(&refs, &jobs, size).expect("thumbnails");
    assert_eq!(images.len(), jobs.len());
    let ss = thumbgal::gpu::THUMBNAIL_SUPERSAMPLE;
    let layers = gpu.engine.run_batch(&refs, &jobs, size * ss, Variant::Cluster, Readback::LayersOnly).expect("layers");
    let planes: Vec<f32> = meshes.iter().flat_map(|m| m.planes.iter().copied()).collect();
    let out = std::env::temp_dir().join("thumbgal-thumbnail-test");
    std::fs::create_dir_all(&out).expect("temp dir");
    let push = ThumbnailPush::new(size, size * ss, ss, jobs.len() as u32);
    for (j, image) in images.iter().enumerate() {
        image.save(out.join(format!("thumb{j}.png"))).expect("save");
        let cpu = thumbgal::analysis::thumbnail::reference_thumbnail(
            &layers.visibility[j],
            &push,
            &layers.jobs[j],
            &layers.faces,
            &planes,
        );
        let off = pixels_off(image, &cpu);
        assert!(off * 1000 <= size * size, "thumbnail {j}: {off} pixels differ from the CPU reference");
        // White corners, dark outline pixels, shaded interior.
        assert_eq!(image.get_pixel(0, 0).0, [255, 255, 255, 255]);
        let dark = image.pixels().filter(|p| p.0[0] < 80).count();
        assert!(dark > 0, "thumbnail {j} has no outline");
        let distinct: std::collections::HashSet<[u8; 4]> = image.pixels().map(|p| p.0).collect();
        assert!(distinct.len() > 10, "thumbnail {j} is nearly uniform");
    }
    gpu.check();
}

/// Pixels of `a` whose channels differ from `b`'s by more than 2.
fn pixels_off(a: &image::RgbaImage, b: &image::RgbaImage) -> u32 {
    a.pixels().zip(b.pixels()).filter(|(x, y)| x.0.iter().zip(y.0).any(|(p, q)| p.abs_diff(q) > 2)).count() as u32
}

#[test]
fn analysis_batches_shade_images_from_their_layers_like_the_cpu_reference() {
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    // At most 25 boxes: llvmpipe at 4 subgroup lanes (scripts/test) crashes in its own raster
    // path on the face-runs strategy's batches of a 40-box scene, images or not.
    let models = [unit_cube(), random_boxes(&mut rng, 15), random_boxes(&mut rng, 25)];
    let meshes: Vec<PreparedMesh> = models.iter().map(|m| PreparedMesh::new(m).expect("mesh")).collect();
    let refs: Vec<&PreparedMesh> = meshes.iter().collect();
    let jobs: Vec<Job> = (0..6)
        .map(|i| {
            Job::framing(i % 3, meshes[i % 3].sphere, Viewpoint { azimuth: 50.0 * i as f32 + 10.0, elevation: 30.0 })
        })
        .collect();
    let planes: Vec<f32> = meshes.iter().flat_map(|m| m.planes.iter().copied()).collect();
    // The preferred strategy (on lavapipe it reads the ids in place, or from their linear copy
    // under the discrete model) and face runs (reading the image, as on a GPU).
    for strategy in [None, Some(ReductionStrategy::FaceRuns)] {
        let mut gpu = TestGpu::with_descriptors(strategy, ShapeDescriptors::None);
        // 96² from 256², the gallery's Design Explorer images (8/3 layer pixels a pixel), with
        // the layers read back in the same batch; 80² from 160², a whole multiple, with vectors
        // only (so under the discrete model the ids are still a transfer source, after their
        // linear copy, when the images need them) and the layers from a batch of their own.
        for (resolution, size, readback) in [(256, 96, Readback::Everything), (160, 80, Readback::Vectors)] {
            let out = gpu
                .engine
                .submit_batch_with_images(&refs, &jobs, resolution, Variant::Cluster, readback, Some(size))
                .and_then(|t| gpu.engine.collect_batch(t))
                .expect("batch");
            assert_eq!(out.images.len(), jobs.len());
            let plain = gpu.engine.run_batch(&refs, &jobs, resolution, Variant::Cluster, Readback::Everything);
            let plain = plain.expect("plain");
            assert_eq!(out.vectors, plain.vectors, "{strategy:?}: the images change no vector");
            let push = ThumbnailPush::new(size, resolution, LAYER_IMAGE_SAMPLES, jobs.len() as u32);
            for (j, image) in out.images.iter().enumerate() {
                assert_eq!(image.dimensions(), (size, size));
                let cpu = thumbgal::analysis::thumbnail::reference_thumbnail(
                    &plain.visibility[j],
                    &push,
                    &plain.jobs[j],
                    &plain.faces,
                    &planes,
                );
                let off = pixels_off(image, &cpu);
                assert!(
                    off * 1000 <= size * size,
                    "{strategy:?}, {size}² image {j}: {off} pixels differ from the CPU reference"
                );
                assert_eq!(image.get_pixel(0, 0).0, [255, 255, 255, 255]);
                assert!(image.pixels().any(|p| p.0[0] < 80), "image {j} has no outline");
            }
            if readback == Readback::Everything {
                assert_eq!(out.visibility, plain.visibility, "the images change no layer");
            }
        }
        let err = gpu
            .engine
            .submit_batch_with_images(&refs, &jobs, 64, Variant::Cluster, Readback::Vectors, Some(65))
            .expect_err("an image larger than the layer");
        assert!(err.is_bad_input() && err.to_string().contains("65²"), "{err}");
        gpu.check();
    }
}

#[test]
fn two_batches_in_flight_give_the_same_vectors_as_one_at_a_time() {
    let mut gpu = TestGpu::new();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let models: Vec<Model> = (0..4).map(|_| random_boxes(&mut rng, 10)).collect();
    let meshes: Vec<PreparedMesh> = models.iter().map(|m| PreparedMesh::new(m).expect("mesh")).collect();
    let refs: Vec<&PreparedMesh> = meshes.iter().collect();
    let jobs = |rng: &mut ChaCha8Rng| -> Vec<Job> {
        (0..12).map(|i| Job::framing(i % 4, meshes[i % 4].sphere, random_viewpoint(rng))).collect()
    };
    let (a, b) = (jobs(&mut rng), jobs(&mut rng));
    let alone_a = gpu.engine.run_batch(&refs, &a, 80, Variant::Cluster, Readback::Vectors).expect("a").vectors;
    let alone_b = gpu.engine.run_batch(&refs, &b, 80, Variant::Cluster, Readback::Vectors).expect("b").vectors;
    let ta = gpu.engine.submit_batch(&refs, &a, 80, Variant::Cluster, Readback::Vectors).expect("submit a");
    let tb = gpu.engine.submit_batch(&refs, &b, 80, Variant::Cluster, Readback::Vectors).expect("submit b");
    let third = gpu.engine.submit_batch(&refs, &a, 80, Variant::Cluster, Readback::Vectors);
    assert!(matches!(third, Err(thumbgal::gpu::GpuError::BatchSlotBusy)), "only two batches fit in flight");
    assert_eq!(gpu.engine.collect_batch(ta).expect("collect a").vectors, alone_a);
    assert_eq!(gpu.engine.collect_batch(tb).expect("collect b").vectors, alone_b);
    gpu.check();
}

/// The reduction shaders combine lanes with subgroup operations; their results must not
/// depend on the subgroup size (scripts/test runs this file at 8 and at 4 lanes).
#[test]
fn every_strategy_gives_the_reference_counters_at_this_subgroup_size() {
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let models: Vec<Model> = (0..3).map(|i| random_boxes(&mut rng, 4 + 6 * i)).collect();
    let meshes: Vec<PreparedMesh> = models.iter().map(|m| PreparedMesh::new(m).expect("mesh")).collect();
    let refs: Vec<&PreparedMesh> = meshes.iter().collect();
    let jobs: Vec<Job> =
        (0..6).map(|i| Job::framing(i % 3, meshes[i % 3].sphere, random_viewpoint(&mut rng))).collect();
    for strategy in ReductionStrategy::ALL {
        let mut gpu = TestGpu::with_strategy(strategy);
        let subgroup = gpu.ctx.info.subgroup_size;
        // scripts/test names the lane count it asked the driver for, so a driver that ignores
        // the request cannot make the 4-lane run silently repeat the 8-lane one.
        if let Ok(expected) = std::env::var("THUMBGAL_EXPECT_SUBGROUP") {
            assert_eq!(subgroup.to_string(), expected, "subgroup size");
        }
        for resolution in [48u32, 71] {
            let out =
                gpu.engine.run_batch(&refs, &jobs, resolution, Variant::Cluster, Readback::Everything).expect("batch");
            for j in 0..out.jobs.len() {
                let cpu = reference_of(&out, j, resolution);
                let what = format!("{} at {subgroup} lanes, {resolution}², job {j}", strategy.name());
                assert_counters_match(&out.counters[j], &cpu, &what);
            }
        }
        gpu.check();
    }
}

/// Small random scenes (ones the 4-lane llvmpipe survives) seen from random viewpoints.
fn descriptor_scenes(seed: u64) -> (Vec<PreparedMesh>, Vec<Job>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let models: Vec<Model> = (0..3).map(|i| random_boxes(&mut rng, 3 + 5 * i)).collect();
    let meshes: Vec<PreparedMesh> = models.iter().map(|m| PreparedMesh::new(m).expect("mesh")).collect();
    let jobs = (0..6).map(|i| Job::framing(i % 3, meshes[i % 3].sphere, random_viewpoint(&mut rng))).collect();
    (meshes, jobs)
}

/// The descriptor pass against its CPU reference: the integer counters exactly, the floats
/// from the GPU's own counters and from the CPU's, for every set, with both ways of reading
/// the ids, at odd and even resolutions (and, run by scripts/test, at 4 subgroup lanes).
#[test]
fn descriptor_pass_matches_the_cpu_reference() {
    let (meshes, jobs) = descriptor_scenes(12);
    let refs: Vec<&PreparedMesh> = meshes.iter().collect();
    let cases = [
        (ReductionStrategy::FaceRuns, ShapeDescriptors::All),
        (ReductionStrategy::FaceRunsBuffer, ShapeDescriptors::All),
        (ReductionStrategy::Subgroup, ShapeDescriptors::Default),
        (ReductionStrategy::FaceRuns, ShapeDescriptors::Zernike),
        (ReductionStrategy::FaceRuns, ShapeDescriptors::Contour),
        (ReductionStrategy::FaceRuns, ShapeDescriptors::Colour),
        (ReductionStrategy::LayerLanes, ShapeDescriptors::Default),
        (ReductionStrategy::LayerTexels, ShapeDescriptors::All),
    ];
    for (strategy, set) in cases {
        let mut gpu = TestGpu::with_descriptors(Some(strategy), set);
        let lanes = gpu.ctx.info.subgroup_size;
        if let Ok(expected) = std::env::var("THUMBGAL_EXPECT_SUBGROUP") {
            assert_eq!(lanes.to_string(), expected, "subgroup size");
        }
        for resolution in [97u32, 256] {
            let basis = zernike_basis(resolution);
            let out =
                gpu.engine.run_batch(&refs, &jobs, resolution, Variant::Cluster, Readback::Everything).expect("batch");
            assert_eq!(out.descriptors.len(), jobs.len());
            assert_eq!(out.descriptor_counters.len(), jobs.len());
            for j in 0..out.jobs.len() {
                let what = format!("{} with {}, {resolution}², {lanes} lanes, job {j}", set.name(), strategy.name());
                let counters = reference_of(&out, j, resolution);
                let cpu =
                    reference_descriptor_counters(&out.visibility[j], resolution, &counters, &out.faces, &basis, set);
                assert!(counters.object_pixels > 0, "{what}: the camera must see the model");
                assert_eq!(out.descriptor_counters[j], cpu, "{what}: counters");
                let gpu_floats = &out.descriptors[j];
                assert_eq!(gpu_floats.len(), set.floats(), "{what}");
                let from_gpu_counters =
                    finalize_descriptors(&out.descriptor_counters[j], &out.counters[j], resolution, set);
                let from_cpu = finalize_descriptors(&cpu, &counters, resolution, set);
                for (i, ((g, a), b)) in gpu_floats.iter().zip(&from_gpu_counters).zip(&from_cpu).enumerate() {
                    assert!(g.is_finite() && (0.0..=1.0).contains(g), "{what}: d{} = {g}", i + 1);
                    assert!(
                        (g - a).abs() <= 1e-5 && (g - b).abs() <= 1e-5,
                        "{what}: d{} GPU {g}, CPU {a} / {b}",
                        i + 1
                    );
                }
            }
            if set.has(Family::Zernike) {
                let nonzero = out.descriptor_counters.iter().filter(|c| c.zernike[1..].iter().any(|&z| z != 0)).count();
                assert_eq!(nonzero, jobs.len(), "every silhouette has some moment beyond A_00");
            }
        }
        gpu.check();
    }
}

/// `--descriptors none` is the paper's method bit for bit: an engine with descriptors gives
/// the same attribute vectors, bit for bit, as one without, and no descriptor floats without.
#[test]
fn descriptors_leave_the_attribute_vectors_untouched() {
    let (meshes, jobs) = descriptor_scenes(5);
    let refs: Vec<&PreparedMesh> = meshes.iter().collect();
    let mut plain = TestGpu::new();
    let none = plain.engine.evaluate_with_descriptors(&refs, &jobs, 128, Variant::Cluster).expect("evaluate");
    assert!(none.descriptors.iter().all(Vec::is_empty));
    plain.check();
    let mut with = TestGpu::with_descriptors(None, ShapeDescriptors::All);
    let with_all = with.engine.evaluate_with_descriptors(&refs, &jobs, 128, Variant::Cluster).expect("evaluate");
    let bits = |v: &[AttributeVector]| v.iter().flat_map(|a| a.0.map(f32::to_bits)).collect::<Vec<u32>>();
    assert_eq!(bits(&with_all.vectors), bits(&none.vectors));
    assert!(with_all.descriptors.iter().all(|d| d.len() == ShapeDescriptors::All.floats()));
    assert!(with_all.timings.descriptors_ms > 0.0, "the descriptor pass has its own timestamps");
    with.check();
}
