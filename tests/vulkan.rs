//! The engine as a GPU other than lavapipe would run it: default sizes (128-layer batches, both
//! slots, the largest thumbnails), the discrete-GPU memory model, lifetimes and failures, large
//! models. Every test runs under the Khronos validation layer (scripts/test adds
//! synchronization validation) and fails on any message.

use std::sync::Arc;
use std::time::Duration;

use glam::Vec3;
use thumbgal::analysis::attributes::{finalize, pixel_weights, reference_counters, Variant};
use thumbgal::analysis::camera::viewpoint_grid;
use thumbgal::analysis::descriptors::ShapeDescriptors;
use thumbgal::gpu::{
    AttributeEngine, EngineConfig, GpuContext, GpuError, GpuOptions, Job, MemoryModel, PreparedMesh, Readback,
};
use thumbgal::grammar::{Limits, RuleSet};
use thumbgal::model::{Model, DEFAULT_COLOR};

fn context(memory: MemoryModel) -> Arc<GpuContext> {
    Arc::new(
        GpuContext::new(&GpuOptions { validation: true, memory, ..Default::default() })
            .expect("a Vulkan device with the validation layer (run ./scripts/setup)"),
    )
}

/// The memory model `THUMBGAL_MEMORY` asks for (scripts/test runs the GPU tests in both).
fn env_context() -> Arc<GpuContext> {
    context(MemoryModel::from_env().expect("THUMBGAL_MEMORY is native or discrete"))
}

fn engine(ctx: &Arc<GpuContext>) -> AttributeEngine {
    AttributeEngine::new(ctx.clone(), EngineConfig::default()).expect("engine")
}

fn assert_silent(ctx: &GpuContext) {
    let messages = ctx.validation_messages();
    assert!(messages.is_empty(), "validation layer reported {}:\n{}", messages.len(), messages.join("\n"));
}

fn petronas() -> PreparedMesh {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("rules/petronas.cga");
    let rules = RuleSet::load(&path).expect("petronas rules");
    let start = rules.start_shapes()[0];
    let model = rules.derive(&rules.default_values(), start, 0, &Limits::default()).expect("derive");
    PreparedMesh::new(&model).expect("mesh")
}

/// The default best view: 32×4 viewpoints, one batch of 128 layers at 256².
fn default_views(mesh: &PreparedMesh) -> Vec<Job> {
    viewpoint_grid(32, 4).into_iter().map(|vp| Job::framing(0, mesh.sphere, vp)).collect()
}

#[test]
fn a_default_best_view_batch_matches_the_cpu_reference_in_every_layer() {
    let ctx = env_context();
    let mut engine = engine(&ctx);
    let mesh = petronas();
    let jobs = default_views(&mesh);
    assert_eq!(jobs.len(), 128);
    assert_eq!(engine.plan_batches(&[&mesh], &jobs, 256, Readback::Vectors).expect("plan").len(), 1);
    let out = engine.run_batch(&[&mesh], &jobs, 256, Variant::BestView, Readback::Everything).expect("batch");
    for (j, record) in out.jobs.iter().enumerate() {
        let cpu = reference_counters(&out.visibility[j], 256, record, &out.faces, &pixel_weights(256, record.focal_px));
        assert_eq!(out.counters[j], cpu, "layer {j}: GPU counters differ from the CPU reference");
        let expected = finalize(&cpu, 256, Variant::BestView);
        for (g, c) in out.vectors[j].0.iter().zip(expected.0) {
            assert!((g - c).abs() <= 1e-4, "layer {j}: {:?} vs {:?}", out.vectors[j], expected);
        }
    }
    drop(engine);
    assert_silent(&ctx);
}

#[test]
fn both_slots_in_flight_at_default_sizes_give_the_vectors_of_one_at_a_time() {
    let ctx = env_context();
    let mut engine = engine(&ctx);
    let mesh = petronas();
    let jobs = default_views(&mesh);
    let (first, second) = (&jobs[..], &jobs[..64]);
    let alone = engine.run_batch(&[&mesh], first, 256, Variant::Cluster, Readback::Vectors).expect("alone").vectors;
    let a = engine.submit_batch(&[&mesh], first, 256, Variant::Cluster, Readback::Vectors).expect("submit a");
    let b = engine.submit_batch(&[&mesh], second, 256, Variant::BestView, Readback::Vectors).expect("submit b");
    // Collected in the other order: each slot keeps its own resources.
    let from_b = engine.collect_batch(b).expect("collect b").vectors;
    let from_a = engine.collect_batch(a).expect("collect a").vectors;
    assert_eq!(from_a, alone);
    assert_eq!(from_b.len(), 64);
    drop(engine);
    assert_silent(&ctx);
}

#[test]
fn thumbnails_at_the_largest_size_render_under_validation() {
    let ctx = env_context();
    let mut engine = engine(&ctx);
    let mesh = petronas();
    let job = [default_views(&mesh)[97]];
    let images = engine.render_thumbnails(&[&mesh], &job, 2048).expect("2048² thumbnail");
    assert_eq!(images.len(), 1);
    assert_eq!((images[0].width(), images[0].height()), (2048, 2048));
    assert_eq!(images[0].get_pixel(0, 0).0, [255, 255, 255, 255]);
    assert!(images[0].pixels().any(|p| p.0[0] < 80), "an outlined model is visible");
    drop(engine);
    assert_silent(&ctx);
}

#[test]
fn the_discrete_memory_model_gives_bit_identical_results() {
    let mesh = petronas();
    let jobs = default_views(&mesh);
    let run = |memory| {
        let ctx = context(memory);
        let mut engine = engine(&ctx);
        let (vectors, _) = engine.evaluate(&[&mesh], &jobs, 256, Variant::BestView).expect("evaluate");
        let layers =
            engine.run_batch(&[&mesh], &jobs[..8], 96, Variant::Cluster, Readback::Everything).expect("layers");
        let thumbs = engine.render_thumbnails(&[&mesh], &jobs[..2], 160).expect("thumbnails");
        drop(engine);
        assert_silent(&ctx);
        (vectors, layers.visibility, layers.counters, thumbs)
    };
    let native = run(MemoryModel::Native);
    let discrete = run(MemoryModel::Discrete);
    assert!(native.0.iter().zip(&discrete.0).all(|(a, b)| a.0.map(f32::to_bits) == b.0.map(f32::to_bits)));
    assert_eq!(native.1, discrete.1, "visibility layers");
    assert_eq!(native.2, discrete.2, "counters");
    assert_eq!(native.3, discrete.3, "thumbnails");
}

#[test]
fn dropping_an_engine_with_batches_in_flight_waits_for_them() {
    let ctx = env_context();
    let mut engine = engine(&ctx);
    let mesh = petronas();
    let jobs = default_views(&mesh);
    let _a = engine.submit_batch(&[&mesh], &jobs, 256, Variant::Cluster, Readback::Vectors).expect("a");
    let _b = engine.submit_batch(&[&mesh], &jobs, 256, Variant::Cluster, Readback::Everything).expect("b");
    // Destroying a buffer or image the GPU still uses is a validation error.
    drop(engine);
    assert_silent(&ctx);
}

#[test]
fn dropping_an_engine_whose_batch_is_hung_leaks_what_the_batch_uses() {
    let ctx = env_context();
    // No grace: the drop gives up at once, as it would after a real timeout on a hung GPU.
    let config = EngineConfig { drop_grace: Duration::ZERO, descriptors: ShapeDescriptors::All, ..Default::default() };
    let mut engine = AttributeEngine::new(ctx.clone(), config).expect("engine");
    let mesh = petronas();
    let jobs = default_views(&mesh);
    // A first batch uploads the engine's basis table; the large one then binds it too.
    engine.run_batch(&[&mesh], &jobs[..1], 256, Variant::Cluster, Readback::Vectors).expect("first batch");
    engine.set_gpu_timeout(Duration::ZERO);
    let _ticket = engine.submit_batch(&[&mesh], &jobs, 256, Variant::Cluster, Readback::Vectors).expect("submit");
    // The slot, the pipelines, the layouts and the descriptor pool its command buffer binds
    // must outlive it: destroying any of them while the batch may still run is a validation
    // error, and waiting for the device in Drop would defeat the timeout.
    drop(engine);
    assert_silent(&ctx);
    // The device still works: a later batch runs (its fence also covers the leaked work, which
    // the queue ran first), so nothing is still running when the test process exits.
    let vectors = AttributeEngine::new(ctx.clone(), EngineConfig::default())
        .expect("engine")
        .evaluate(&[&mesh], &jobs[..4], 64, Variant::Cluster)
        .expect("a batch after the leak")
        .0;
    assert_eq!(vectors.len(), 4);
    assert_silent(&ctx);
}

#[test]
fn zernike_descriptors_beyond_the_budget_are_refused_before_any_batch() {
    let ctx = env_context();
    let with = |memory_budget| {
        let config = EngineConfig { descriptors: ShapeDescriptors::All, memory_budget, ..Default::default() };
        AttributeEngine::new(ctx.clone(), config).expect("engine")
    };
    let engine = with(EngineConfig::default().memory_budget);
    let mesh = petronas();
    let jobs = default_views(&mesh);
    // 4096² · 112 bytes of basis table (1.88 GB) fit neither 384 MiB nor, on lavapipe, one
    // 128 MiB binding: refused by planning, before anything is uploaded, as bad input (exit 2).
    let err = engine.plan_batches(&[&mesh], &jobs, 4096, Readback::Vectors).expect_err("4096² with Zernike");
    assert!(matches!(err, GpuError::ZernikeBasisTooLarge { .. } | GpuError::ZernikeBasisExceedsBudget { .. }), "{err}");
    assert!(err.is_bad_input());
    // Thumbnails bind no basis table.
    assert!(engine.check_resolution(4096, Readback::RasterOnly).is_ok());
    // 1024²: a 117 MB table fits the binding, not a 64 MiB budget.
    let err = with(64 << 20).check_resolution(1024, Readback::Vectors).expect_err("over the budget");
    assert!(matches!(err, GpuError::ZernikeBasisExceedsBudget { resolution: 1024, .. }), "{err}");
    // At 256² the table takes its share of the budget beside the batches.
    let plain = AttributeEngine::new(ctx.clone(), EngineConfig::default()).expect("engine");
    assert!(engine.batch_capacity(256, Readback::Vectors) <= plain.batch_capacity(256, Readback::Vectors));
    drop((engine, plain));
    assert_silent(&ctx);
}

#[test]
fn a_batch_that_times_out_keeps_its_slot_until_it_is_waited_for() {
    let ctx = env_context();
    let mut engine =
        AttributeEngine::new(ctx.clone(), EngineConfig { gpu_timeout: Duration::ZERO, ..Default::default() })
            .expect("engine");
    let mesh = petronas();
    let jobs = default_views(&mesh);
    let ticket = engine.submit_batch(&[&mesh], &jobs, 256, Variant::Cluster, Readback::Vectors).expect("submit");
    // A zero-timeout wait usually finds 128 layers unfinished, but a fast GPU may be done
    // already: both outcomes are correct, and each is checked for what it implies.
    let finished = match engine.collect_batch(ticket) {
        Err(err) => {
            assert!(matches!(err, GpuError::Timeout { .. }), "{err}");
            assert!(err.to_string().contains("THUMBGAL_GPU_TIMEOUT"), "{err}");
            // Slot 0 is still in flight: the next batch takes slot 1, and a third finds none free.
            let other =
                engine.submit_batch(&[&mesh], &jobs[..4], 64, Variant::Cluster, Readback::Vectors).expect("slot 1");
            let busy = engine.submit_batch(&[&mesh], &jobs[..4], 64, Variant::Cluster, Readback::Vectors);
            assert!(matches!(busy, Err(GpuError::BatchSlotBusy)), "a timed-out slot must not be reused");
            let _ = other;
            None
        }
        Ok(output) => Some(output.vectors),
    };
    engine.set_gpu_timeout(Duration::from_secs(120));
    engine.drain().expect("drain");
    let fresh = AttributeEngine::new(ctx.clone(), EngineConfig::default())
        .expect("engine")
        .run_batch(&[&mesh], &jobs, 256, Variant::Cluster, Readback::Vectors)
        .expect("reference")
        .vectors;
    let again = engine.run_batch(&[&mesh], &jobs, 256, Variant::Cluster, Readback::Vectors).expect("after drain");
    assert_eq!(again.vectors, fresh);
    if let Some(vectors) = finished {
        assert_eq!(vectors, fresh, "a batch the zero-timeout wait found finished is the whole, right result");
    }
    drop(engine);
    assert_silent(&ctx);
}

#[test]
fn thumbnails_between_batches_do_not_leave_stale_face_tallies() {
    let ctx = env_context();
    let mesh = petronas();
    let small = PreparedMesh::new(&Model::new().with_box(Vec3::ZERO, Vec3::ONE, "wall", DEFAULT_COLOR)).expect("box");
    let jobs = default_views(&mesh);
    let expected = engine(&ctx).evaluate(&[&mesh], &jobs, 128, Variant::Cluster).expect("fresh").0;
    let mut engine = engine(&ctx);
    // A small analysis allocates small tallies; large thumbnails in the same slot must not
    // leave the next (larger) analysis with unzeroed tallies.
    let small_jobs =
        [Job::framing(0, small.sphere, thumbgal::analysis::camera::Viewpoint { azimuth: 30.0, elevation: 20.0 })];
    engine.evaluate(&[&small], &small_jobs, 128, Variant::Cluster).expect("small");
    engine.render_thumbnails(&[&mesh], &jobs[..3], 160).expect("thumbnails");
    assert_eq!(engine.evaluate(&[&mesh], &jobs, 128, Variant::Cluster).expect("after").0, expected);
    engine.render_thumbnails(&[&mesh], &jobs[..3], 160).expect("thumbnails");
    assert_eq!(engine.evaluate(&[&mesh], &jobs, 128, Variant::Cluster).expect("again").0, expected);
    drop(engine);
    assert_silent(&ctx);
}

#[test]
fn engines_on_two_threads_share_one_queue() {
    let ctx = env_context();
    let mesh = petronas();
    let jobs = default_views(&mesh);
    let expected = engine(&ctx).evaluate(&[&mesh], &jobs[..32], 128, Variant::Cluster).expect("reference").0;
    std::thread::scope(|s| {
        let workers: Vec<_> = (0..2)
            .map(|_| {
                s.spawn(|| {
                    let mut engine = engine(&ctx);
                    (0..4)
                        .map(|_| engine.evaluate(&[&mesh], &jobs[..32], 128, Variant::Cluster).expect("evaluate").0)
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        for w in workers {
            for vectors in w.join().expect("worker") {
                assert_eq!(vectors, expected);
            }
        }
    });
    // The layer's thread-safety checks report unsynchronised use of the queue.
    assert_silent(&ctx);
}

/// A flat grid of `n`×`n` unit quads (2 n² triangles, n² faces).
fn quad_grid(n: usize) -> Model {
    let mut model = Model::new();
    let floor = model.terminal_id("floor");
    for i in 0..n {
        for j in 0..n {
            let (x, z) = (i as f32, j as f32);
            let quad = vec![
                Vec3::new(x, 0.0, z),
                Vec3::new(x, 0.0, z + 1.0),
                Vec3::new(x + 1.0, 0.0, z + 1.0),
                Vec3::new(x + 1.0, 0.0, z),
            ];
            assert!(model.push_polygon(quad, floor, DEFAULT_COLOR));
        }
    }
    model
}

#[test]
fn a_two_million_face_model_is_analysed_in_batches_the_budget_allows() {
    let ctx = env_context();
    let mut engine = engine(&ctx);
    let mesh = PreparedMesh::new(&quad_grid(1415)).expect("mesh");
    assert!(mesh.faces.len() >= 2_000_000);
    let jobs: Vec<Job> = viewpoint_grid(3, 1).into_iter().map(|vp| Job::framing(0, mesh.sphere, vp)).collect();
    let plan = engine.plan_batches(&[&mesh], &jobs, 256, Readback::Vectors).expect("plan");
    assert_eq!(plan.len(), 3, "face tallies of 2M faces take 32 MiB a job: one job a batch");
    let (vectors, _) = engine.evaluate(&[&mesh], &jobs, 256, Variant::Cluster).expect("evaluate");
    assert_eq!(vectors.len(), 3);
    assert!(vectors.iter().all(|v| v.0[0] > 0.1), "the grid is seen: {vectors:?}");
    // Every face counted, though the face pass splits this job's 2M faces over 16 workgroups
    // (FACE_PASS_WORDS words each).
    let out = engine.run_batch(&[&mesh], &jobs[..1], 256, Variant::Cluster, Readback::Everything).expect("batch");
    let record = &out.jobs[0];
    let cpu = reference_counters(&out.visibility[0], 256, record, &out.faces, &pixel_weights(256, record.focal_px));
    assert_eq!(out.counters[0], cpu, "2M-face job against the CPU reference");
    drop(engine);
    assert_silent(&ctx);
}

#[test]
fn a_gpu_timeout_is_a_clear_error_with_nothing_written() {
    let out = tempfile::tempdir().expect("tempdir");
    let dir = out.path().join("gallery");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_thumbgal"))
        .args(["gallery", "--samples", "20", "-q", "--out"])
        .arg(&dir)
        .env("THUMBGAL_VALIDATION", "1")
        .env("THUMBGAL_GPU_TIMEOUT", "0.000001")
        .output()
        .expect("run thumbgal");
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "a hung GPU is a device failure, not bad input: {stderr}");
    assert!(stderr.contains("did not finish a batch") && stderr.contains("THUMBGAL_GPU_TIMEOUT"), "{stderr}");
    let written: Vec<_> =
        std::fs::read_dir(&dir).map(|d| d.flatten().map(|e| e.file_name()).collect()).unwrap_or_default();
    assert!(written.is_empty(), "nothing may be written after a GPU failure: {written:?}");
}

#[test]
fn sampling_splits_batches_that_outgrow_the_budget_and_gives_the_same_vectors() {
    let ctx = env_context();
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("rules/petronas.cga");
    let source =
        thumbgal::analysis::sampling::SampleSource::from_rules(RuleSet::load(&path).expect("rules"), 24, 7, &[])
            .expect("samples");
    let view = thumbgal::analysis::camera::Viewpoint { azimuth: 11.25, elevation: 39.375 };
    let analyse = |budget: u64| {
        let mut engine =
            AttributeEngine::new(ctx.clone(), EngineConfig { memory_budget: budget, ..Default::default() })
                .expect("engine");
        let path = thumbgal::analysis::sampling::ReducePath::Gpu;
        let out = thumbgal::analysis::sampling::analyze_samples(&mut engine, &source, view, 64, path, &|_| {})
            .expect("analysis");
        (out.vectors, out.timings.batches)
    };
    let (whole, whole_batches) = analyse(EngineConfig::default().memory_budget);
    // Petronas samples carry ~1 MB of geometry and tables each: 8 MiB (4 a slot) holds a few.
    let (split, split_batches) = analyse(8 << 20);
    assert_eq!(whole_batches, 1);
    assert!(split_batches > 2, "the small budget must split the batch: {split_batches} batches");
    assert_eq!(split, whole);
    assert_silent(&ctx);
}

#[test]
fn small_buffers_share_memory_blocks_that_go_with_their_last_buffer() {
    let ctx = env_context();
    let mut engine = engine(&ctx);
    let mesh = petronas();
    let jobs = default_views(&mesh);
    engine.run_batch(&[&mesh], &jobs[..16], 128, Variant::Cluster, Readback::Everything).expect("batch");
    // About twenty small buffers (tables, counters, vectors, staging twins) in a few blocks.
    let blocks = ctx.shared_blocks();
    assert!((1..=4).contains(&blocks), "{blocks} shared blocks");
    drop(engine);
    assert_eq!(ctx.shared_blocks(), 0, "a block is freed with its last buffer");
    assert_silent(&ctx);
}
