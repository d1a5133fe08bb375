//! The one thread that owns the engine. Every GPU task of the explorer is queued here, so the
//! engine is used from one place at a time; a task that a newer one of its lane replaces, or
//! whose requester went away, is answered without running. A running gallery stops at its next
//! batch boundary once its cancel token is set (by the request that replaces it), waits for the
//! GPU work in flight and is answered `Cancelled`.
//!
//! A task that fails (a GPU timeout, a lost device, a model too large) may leave a batch in
//! flight. The engine is drained before every render and every gallery, so the failed request
//! has its error and the next one a free engine; while the GPU has not finished a failed batch
//! (within the engine's timeout), requests are answered with an error instead of running.

use std::sync::{mpsc, Arc, Mutex};
use std::time::Duration;

use image::RgbaImage;
use serde_json::{json, Value as Json};
use tokio::sync::{broadcast, oneshot};

use super::ExploreError;
use crate::analysis::camera::Viewpoint;
use crate::analysis::sampling::{CancelToken, SampleSource};
use crate::gallery::pipeline::{run_gallery, GalleryConfig, ProgressEvent, Samples};
use crate::gallery::GalleryData;
use crate::gpu::{AttributeEngine, Job, PreparedMesh};

/// Which requests replace each other: a queued gallery or live render is cancelled by a newer
/// one of its lane; thumbnails of gallery samples are independent of each other.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Lane {
    Gallery,
    LiveRender,
    Sample,
}

pub struct ThumbnailTask {
    pub source: Arc<SampleSource>,
    pub index: usize,
    pub viewpoint: Viewpoint,
    pub size: u32,
    pub lane: Lane,
    pub reply: oneshot::Sender<Result<RgbaImage, ExploreError>>,
}

pub struct GalleryTask {
    /// Number of the gallery request (0 is the first gallery), named in its progress events.
    pub request: usize,
    pub source: Arc<SampleSource>,
    /// Set when a newer gallery request replaces this one.
    pub cancel: CancelToken,
    pub reply: oneshot::Sender<Result<GalleryData, ExploreError>>,
}

pub enum EngineTask {
    Gallery(GalleryTask),
    Thumbnail(ThumbnailTask),
}

impl EngineTask {
    fn lane(&self) -> Lane {
        match self {
            EngineTask::Gallery(_) => Lane::Gallery,
            EngineTask::Thumbnail(t) => t.lane,
        }
    }

    fn abandoned(&self) -> bool {
        match self {
            EngineTask::Gallery(t) => t.reply.is_closed(),
            EngineTask::Thumbnail(t) => t.reply.is_closed(),
        }
    }

    fn cancel(self, events: &broadcast::Sender<String>) {
        // The requester may be gone already; then nobody waits for the answer.
        let _ = match self {
            EngineTask::Gallery(t) => {
                announce_cancelled(events, t.request);
                t.reply.send(Err(ExploreError::Cancelled)).is_ok()
            }
            EngineTask::Thumbnail(t) => t.reply.send(Err(ExploreError::Cancelled)).is_ok(),
        };
    }
}

/// The progress event that says gallery request `request` ended cancelled.
fn announce_cancelled(events: &broadcast::Sender<String>, request: usize) {
    let _ = events.send(json!({"task": "gallery", "request": request, "cancelled": true}).to_string());
}

impl EngineTask {
    /// Answers the task with `error` without running it.
    fn refuse(self, error: &str) {
        // The requester may be gone already; then nobody waits for the answer.
        let _ = match self {
            EngineTask::Gallery(t) => t.reply.send(Err(ExploreError::Engine(error.to_owned()))).is_ok(),
            EngineTask::Thumbnail(t) => t.reply.send(Err(ExploreError::Engine(error.to_owned()))).is_ok(),
        };
    }
}

/// Waits for whatever a failed task left in flight. `Err` (the GPU has not finished within the
/// engine's timeout) leaves the engine to be drained again before the next task.
fn drain(engine: &mut AttributeEngine) -> Result<(), String> {
    engine.drain().map_err(|e| format!("the GPU has not finished the work of an earlier, failed request: {e}"))
}

/// Runs tasks until every sender is dropped. `events` receives one JSON line per progress step;
/// `running` holds the running gallery's stage and count so far (`None` between galleries).
/// The first `forced_timeouts` thumbnail renders wait no time for the GPU (a test knob: their
/// requests fail with a GPU timeout and leave a batch in flight, which the next task must
/// survive).
pub fn serve(
    mut engine: AttributeEngine,
    config: GalleryConfig,
    tasks: mpsc::Receiver<EngineTask>,
    events: broadcast::Sender<String>,
    running: Arc<Mutex<Option<Json>>>,
    mut forced_timeouts: usize,
) {
    let gpu_timeout = engine.gpu_timeout();
    let progress = |request: usize, event: ProgressEvent| {
        let line = match event {
            ProgressEvent::Start { stage, total } => {
                json!({"task": "gallery", "request": request, "stage": stage, "done": 0, "total": total})
            }
            ProgressEvent::Advance { done } => json!({"task": "gallery", "request": request, "done": done}),
            ProgressEvent::Finish => json!({"task": "gallery", "request": request, "stage_done": true}),
        };
        if let Ok(mut state) = running.lock() {
            match (event, state.as_mut()) {
                (ProgressEvent::Start { .. }, _) => *state = Some(line.clone()),
                (ProgressEvent::Advance { done }, Some(step)) => step["done"] = json!(done),
                _ => {}
            }
        }
        // Progress is for whoever watches: no subscriber is not an error.
        let _ = events.send(line.to_string());
    };
    while let Ok(first) = tasks.recv() {
        let mut queue: Vec<EngineTask> = std::iter::once(first).chain(tasks.try_iter()).collect();
        for lane in [Lane::Gallery, Lane::LiveRender] {
            let Some(last) = queue.iter().rposition(|t| t.lane() == lane) else { continue };
            let mut kept = Vec::with_capacity(queue.len());
            for (i, task) in queue.into_iter().enumerate() {
                if task.lane() == lane && i != last {
                    task.cancel(&events);
                } else {
                    kept.push(task);
                }
            }
            queue = kept;
        }
        let (mut galleries, mut thumbnails) = (Vec::new(), Vec::new());
        for task in queue.into_iter().filter(|t| !t.abandoned()) {
            match task {
                EngineTask::Gallery(t) => galleries.push(t),
                EngineTask::Thumbnail(t) => thumbnails.push(t),
            }
        }
        if forced_timeouts > 0 && !thumbnails.is_empty() {
            forced_timeouts -= 1;
            engine.set_gpu_timeout(Duration::ZERO);
            render_all(&mut engine, thumbnails);
            engine.set_gpu_timeout(gpu_timeout);
        } else {
            render_all(&mut engine, thumbnails);
        }
        for task in galleries {
            // A failed render or gallery before this one may have left the GPU busy.
            if let Err(error) = drain(&mut engine) {
                EngineTask::Gallery(task).refuse(&error);
                continue;
            }
            let request = task.request;
            let result = run_gallery(
                &mut engine,
                Samples::Drawn(&task.source),
                &config,
                &|e| progress(request, e),
                &task.cancel,
                None,
            )
            .map_err(ExploreError::from);
            if let Ok(mut state) = running.lock() {
                *state = None;
            }
            if matches!(result, Err(ExploreError::Cancelled)) {
                announce_cancelled(&events, request);
            }
            let _ = task.reply.send(result);
        }
    }
}

/// Renders the thumbnail tasks, one engine call per thumbnail size.
fn render_all(engine: &mut AttributeEngine, mut tasks: Vec<ThumbnailTask>) {
    tasks.sort_by_key(|t| t.size);
    while !tasks.is_empty() {
        // A failed render or gallery before these may have left the GPU busy.
        if let Err(error) = drain(engine) {
            for task in tasks {
                EngineTask::Thumbnail(task).refuse(&error);
            }
            return;
        }
        let size = tasks[0].size;
        let split = tasks.iter().position(|t| t.size != size).unwrap_or(tasks.len());
        let rest = tasks.split_off(split);
        let mut ready: Vec<(ThumbnailTask, PreparedMesh)> = Vec::with_capacity(tasks.len());
        for task in tasks {
            match task.source.prepare(&[task.index]).map(|mut m| m.pop()) {
                Ok(Some(mesh)) => ready.push((task, mesh)),
                Ok(None) => {
                    let _ = task.reply.send(Err(ExploreError::NotFound(format!("no sample {}", task.index))));
                }
                Err(e) => {
                    let _ = task.reply.send(Err(e.into()));
                }
            }
        }
        let refs: Vec<&PreparedMesh> = ready.iter().map(|(_, m)| m).collect();
        let jobs: Vec<Job> =
            ready.iter().enumerate().map(|(i, (t, m))| Job::framing(i, m.sphere, t.viewpoint)).collect();
        let rendered = engine.render_thumbnails(&refs, &jobs, size);
        drop(refs);
        match rendered {
            Ok(images) => {
                for ((task, _), image) in ready.into_iter().zip(images) {
                    let _ = task.reply.send(Ok(image));
                }
            }
            Err(e) => {
                let message = e.to_string();
                let bad_input = e.is_bad_input();
                for (task, _) in ready {
                    let error = if bad_input {
                        ExploreError::BadRequest(message.clone())
                    } else {
                        ExploreError::Engine(message.clone())
                    };
                    let _ = task.reply.send(Err(error));
                }
            }
        }
        tasks = rest;
    }
}
