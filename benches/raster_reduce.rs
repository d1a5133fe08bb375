//! Raster + reduce of one batch of 32 layers (32 views of one mesh) for meshes of about 1k,
//! 10k and 100k triangles at 128², 256² and 512², on the default Vulkan device with the default
//! reduction strategy. Criterion's time is per batch; divide by 32 for per-layer time.

use std::sync::Arc;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use glam::Vec3;
use thumbgal::analysis::attributes::Variant;
use thumbgal::analysis::camera::viewpoint_grid;
use thumbgal::gpu::{AttributeEngine, EngineConfig, GpuContext, GpuOptions, Job, PreparedMesh, Readback};
use thumbgal::model::{Model, DEFAULT_COLOR};

const LAYERS: usize = 32;

/// A grid of small boxes: 12 triangles each, so `triangles / 12` boxes.
fn box_field(triangles: usize) -> Model {
    let boxes = triangles / 12;
    let side = (boxes as f32).sqrt().ceil() as usize;
    let mut m = Model::new();
    for i in 0..boxes {
        let (x, z) = ((i % side) as f32 * 1.5, (i / side) as f32 * 1.5);
        let h = 1.0 + ((i * 7919) % 13) as f32 * 0.3;
        m = m.with_box(
            Vec3::new(x, 0.0, z),
            Vec3::new(x + 1.0, h, z + 1.0),
            if i % 3 == 0 { "glass" } else { "wall" },
            DEFAULT_COLOR,
        );
    }
    m
}

fn bench_raster_reduce(c: &mut Criterion) {
    let ctx = match GpuContext::new(&GpuOptions::default()) {
        Ok(ctx) => Arc::new(ctx),
        Err(e) => panic!("no Vulkan device for the benchmark ({e}); run ./scripts/setup"),
    };
    let mut engine = AttributeEngine::new(ctx.clone(), EngineConfig::default()).expect("engine");
    let mut group = c.benchmark_group(format!("raster_reduce_32_layers/{}", ctx.info.name));
    group.sample_size(10);
    for triangles in [1_000usize, 10_000, 100_000] {
        let mesh = PreparedMesh::new(&box_field(triangles)).expect("mesh");
        let jobs: Vec<Job> = viewpoint_grid(16, 2).into_iter().map(|vp| Job::framing(0, mesh.sphere, vp)).collect();
        assert_eq!(jobs.len(), LAYERS);
        for resolution in [128u32, 256, 512] {
            group.throughput(Throughput::Elements((LAYERS as u64) * resolution as u64 * resolution as u64));
            group.bench_with_input(
                BenchmarkId::new(format!("{}k_triangles", triangles / 1000), format!("{resolution}px")),
                &resolution,
                |b, &r| {
                    b.iter(|| engine.run_batch(&[&mesh], &jobs, r, Variant::Cluster, Readback::Vectors).expect("batch"))
                },
            );
        }
    }
    group.finish();
}

criterion_group!(benches, bench_raster_reduce);
criterion_main!(benches);
