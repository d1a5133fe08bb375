//! Cancelling an analysis: a token set while the samples are analysed stops the run at the next
//! batch with `SampleError::Cancelled`, nothing left in flight (the engine analyses the same
//! samples again to the same vectors, and the validation layer reports nothing); a token set
//! before the run stops it before any work.

use std::sync::Arc;

use thumbgal::analysis::camera::Viewpoint;
use thumbgal::analysis::sampling::{
    analyze_range, analyze_samples, CancelToken, ReducePath, SampleError, SampleSource, MAX_SAMPLE_BATCH,
};
use thumbgal::gpu::{AttributeEngine, EngineConfig, GpuContext, GpuOptions, MemoryModel};
use thumbgal::grammar::RuleSet;

#[test]
fn a_cancelled_analysis_stops_between_batches_and_leaves_the_engine_usable() {
    let memory = MemoryModel::from_env().expect("THUMBGAL_MEMORY is native or discrete");
    let ctx = Arc::new(
        GpuContext::new(&GpuOptions { validation: true, memory, ..Default::default() })
            .expect("a Vulkan device with the validation layer (run ./scripts/setup)"),
    );
    let mut engine = AttributeEngine::new(ctx.clone(), EngineConfig::default()).expect("engine");
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("rules/paris.cga");
    // Three batches at most MAX_SAMPLE_BATCH samples each.
    let samples = 2 * MAX_SAMPLE_BATCH + 10;
    let source = SampleSource::from_rules(RuleSet::load(&path).expect("rules"), samples, 3, &[]).expect("samples");
    let view = Viewpoint { azimuth: 30.0, elevation: 20.0 };
    let (resolution, gpu) = (32, ReducePath::Gpu);

    // Cancelled as soon as the first batch is done: the second batch is never collected.
    let cancel = CancelToken::default();
    let done = std::sync::Mutex::new(Vec::new());
    let progress = |d: usize| {
        done.lock().expect("progress").push(d);
        cancel.cancel();
    };
    let all = 0..source.len();
    let result = analyze_range(&mut engine, &source, all.clone(), view, resolution, gpu, &progress, &cancel, None);
    assert!(matches!(result, Err(SampleError::Cancelled)), "{:?}", result.map(|a| a.vectors.len()));
    let reported = done.lock().expect("progress").clone();
    assert_eq!(reported.len(), 1, "one batch was reported before the run stopped: {reported:?}");
    assert!(reported[0] < source.len(), "{reported:?}");

    let again = analyze_samples(&mut engine, &source, view, resolution, gpu, &|_| {}).expect("analysis after");
    let mut fresh_engine = AttributeEngine::new(ctx.clone(), EngineConfig::default()).expect("engine");
    let fresh = analyze_samples(&mut fresh_engine, &source, view, resolution, gpu, &|_| {}).expect("fresh");
    assert_eq!(again.vectors.len(), source.len());
    assert_eq!(again.vectors, fresh.vectors, "the cancelled run left nothing behind");

    // A token cancelled beforehand stops the run before anything is derived or submitted.
    let calls = std::sync::atomic::AtomicUsize::new(0);
    let count = |_| {
        calls.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    };
    let result = analyze_range(&mut engine, &source, all, view, resolution, gpu, &count, &cancel, None);
    assert!(matches!(result, Err(SampleError::Cancelled)));
    assert_eq!(calls.load(std::sync::atomic::Ordering::Relaxed), 0);
    drop((engine, fresh_engine));
    let messages = ctx.validation_messages();
    assert!(messages.is_empty(), "validation layer reported {}:\n{}", messages.len(), messages.join("\n"));
}
