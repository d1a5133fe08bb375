//! `thumbgal explore`: the Design-Galleries loop the paper leaves as future work. A local web
//! app over one warm engine: the gallery of a rule set, a panel per sample, "more like this"
//! (a new gallery sampled around a sample), a live render per parameter setting and parallel
//! coordinates of every sample.
//!
//! It sits at the end of the data flow: galleries come from [`crate::gallery::pipeline`] on
//! sources from [`crate::analysis::sampling`], images from the engine's thumbnail renderer, models from
//! the glTF writer. [`worker`] owns the engine; [`routes`] is the HTTP surface and [`server`]
//! the connections under it.
//!
//! Everything the session keeps is bounded in bytes: the galleries (their records and sample
//! records, never their images or models), the PNGs and the `.glb` downloads, which are derived
//! one at a time.

mod cache;
pub mod routes;
pub mod server;
pub mod worker;

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::{mpsc, Arc, Mutex};

use image::RgbaImage;
use serde_json::{json, Map, Value as Json};
use tokio::sync::{broadcast, oneshot, watch, Semaphore};

use crate::analysis::camera::Viewpoint;
use crate::analysis::sampling::{CancelToken, SampleError, SampleSource, SampleSpec};
use crate::gallery::pipeline::{default_model, row_thumbnail_size, GalleryConfig, GalleryError};
use crate::gallery::report::{gallery_json, ReportError};
use crate::gallery::{GalleryData, SampleRecord};
use crate::gpu::AttributeEngine;
use crate::grammar::{parameter_space, range_decimals};
use crate::grammar::{ParamKind, RuleSet, StartShape};
use crate::model::gltf::{encode_glb, GltfError};
use crate::stats::influence::Influence;
use cache::BytesCache;
use worker::{EngineTask, GalleryTask, Lane, ThumbnailTask};

/// Most samples a requested gallery may have (besides its sample 0).
pub const MAX_SAMPLES: usize = 2000;
/// Galleries kept; the oldest (except the first) are forgotten beyond this and answer 404.
pub const MAX_GALLERIES: usize = 64;
/// Bytes the kept galleries may hold together ([`Gallery::bytes`]); the oldest (except the
/// first) are forgotten beyond this. A gallery of the most samples holds about 1.5 MB.
pub const MAX_GALLERY_BYTES: usize = 64 << 20;
/// Thumbnail sides a request may ask for.
pub const THUMBNAIL_SIZES: std::ops::RangeInclusive<u32> = 16..=1024;
/// Bytes and entries of the PNG cache shared by every gallery (a 256 px thumbnail is 20–60 KB).
pub const PNG_CACHE_BYTES: usize = 64 << 20;
const PNG_CACHE_ENTRIES: usize = 4096;
/// Bytes and entries of the cache of encoded `.glb` downloads; a larger model is derived again
/// for every download.
pub const GLB_CACHE_BYTES: usize = 128 << 20;
const GLB_CACHE_ENTRIES: usize = 64;
/// `.glb` downloads derived at once: a model of millions of faces takes hundreds of MB while it
/// is derived and encoded.
pub const GLB_DERIVATIONS: usize = 1;
/// Downloads that may wait for a derivation; more are answered 503.
pub const GLB_QUEUE: usize = 16;
/// Thumbnail side when a request names none.
pub const DEFAULT_THUMBNAIL: u32 = 256;

#[derive(Debug, thiserror::Error)]
pub enum ExploreError {
    #[error("{0}")]
    BadRequest(String),
    #[error("{0}")]
    NotFound(String),
    #[error("Host header `{0}` is not this server's address")]
    ForeignHost(String),
    #[error("request body larger than {0} bytes")]
    TooLarge(usize),
    #[error("cancelled: a newer request replaced this one")]
    Cancelled,
    #[error("the engine thread has stopped")]
    EngineStopped,
    #[error("{0}")]
    Busy(String),
    #[error("request body not received within {} s", .0.as_secs_f64())]
    BodyTimeout(std::time::Duration),
    #[error("{0}")]
    CrossSite(String),
    #[error("{0}")]
    UnsupportedMediaType(String),
    /// Boxed: a sample error is large and rare, the others travel on every request.
    #[error("{0}")]
    Sample(Box<SampleError>),
    #[error("{0}")]
    Engine(String),
    #[error("{0}")]
    Report(#[from] ReportError),
    #[error("{0}")]
    Gltf(#[from] GltfError),
    #[error("PNG encoding: {0}")]
    Png(#[from] image::ImageError),
    /// Boxed as `Sample` is; a bug in the gallery pipeline.
    #[error(transparent)]
    Internal(Box<GalleryError>),
    /// Gallery 0, which every request starts from, could not be computed.
    #[error("the first gallery failed: {message}")]
    FirstGallery { message: String, bad_input: bool },
}

impl From<SampleError> for ExploreError {
    fn from(e: SampleError) -> Self {
        match e {
            SampleError::Cancelled => ExploreError::Cancelled,
            e => ExploreError::Sample(Box::new(e)),
        }
    }
}

impl From<GalleryError> for ExploreError {
    fn from(e: GalleryError) -> Self {
        match e {
            GalleryError::Sample(e) => e.into(),
            GalleryError::Report(e) => e.into(),
            e @ GalleryError::NoFaces(_) => ExploreError::BadRequest(e.to_string()),
            e @ (GalleryError::NotPrepared { .. } | GalleryError::ImageCount { .. }) => {
                ExploreError::Internal(Box::new(e))
            }
        }
    }
}

impl ExploreError {
    /// Whether the requester's input caused it (a rule that fails for these parameters, a model
    /// too large for the device) rather than the engine or the server.
    pub fn is_bad_input(&self) -> bool {
        match self {
            ExploreError::BadRequest(_) => true,
            ExploreError::FirstGallery { bad_input, .. } => *bad_input,
            ExploreError::Sample(e) => match e.as_ref() {
                SampleError::Gpu(g) => g.is_bad_input(),
                SampleError::WorkerPanicked { .. } | SampleError::Io { .. } => false,
                _ => true,
            },
            _ => false,
        }
    }
}

/// One gallery of the session: where it came from, the samples it was computed from, their
/// records and its JSON record. The run's images and models are not kept: its thumbnails go
/// into the PNG cache and every model is derived again when asked for.
pub struct Gallery {
    pub id: usize,
    pub parent: Option<usize>,
    pub around: Option<usize>,
    pub spread: Option<f64>,
    pub source: Arc<SampleSource>,
    pub samples: Vec<SampleRecord>,
    pub param_names: Vec<String>,
    pub influence: Vec<Influence>,
    best_view: Viewpoint,
    /// The `gallery.json` schema plus `id`, `parent`, `around`, `spread`, `sample_params` and
    /// `sample_attributes` (every sample's a1..a8, for the chart and parallel coordinates).
    pub record: Vec<u8>,
}

/// An encoded PNG, shared by the cache and the answers that send it.
type Png = Arc<Vec<u8>>;

/// A thumbnail by gallery, sample, side and view (angles by their bits: requests repeat them
/// exactly).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
struct PngKey {
    gallery: usize,
    sample: usize,
    size: u32,
    azimuth: u32,
    elevation: u32,
}

impl PngKey {
    fn new(gallery: usize, sample: usize, size: u32, view: Viewpoint) -> Self {
        PngKey { gallery, sample, size, azimuth: view.azimuth.to_bits(), elevation: view.elevation.to_bits() }
    }
}

impl Gallery {
    /// The gallery and its pipeline thumbnails as PNGs (the app's first requests); `data` and
    /// its images are dropped here.
    fn new(
        id: usize,
        origin: (Option<usize>, Option<usize>, Option<f64>),
        source: Arc<SampleSource>,
        data: GalleryData,
    ) -> Result<(Self, Vec<(PngKey, Png)>), ExploreError> {
        let (parent, around, spread) = origin;
        let record = gallery_record(id, origin, &source, &data)?;
        let best_view = data.best_view.best().viewpoint;
        let t = &data.thumbnails;
        let pngs = std::iter::once(&t.center)
            .chain(&t.ring)
            .chain(t.cluster_rows.iter().flatten())
            .map(|thumb| Ok((PngKey::new(id, thumb.sample, thumb.image.width(), best_view), encode_png(&thumb.image)?)))
            .collect::<Result<_, ExploreError>>()?;
        let GalleryData { samples, param_names, influence, .. } = data;
        Ok((Gallery { id, parent, around, spread, source, samples, param_names, influence, best_view, record }, pngs))
    }

    pub fn best_view(&self) -> Viewpoint {
        self.best_view
    }

    /// Bytes this gallery holds: its record and its sample records. The source's specs hold
    /// the same parameter values as the record's `sample_params`, so they count once more as
    /// the record's size.
    pub fn bytes(&self) -> usize {
        let sample = |s: &SampleRecord| {
            std::mem::size_of::<SampleRecord>()
                + s.start_shape.len()
                + s.params.iter().map(|p| p.len() + std::mem::size_of::<String>()).sum::<usize>()
                + s.descriptors.len() * std::mem::size_of::<f32>()
        };
        2 * self.record.len() + self.samples.iter().map(sample).sum::<usize>()
    }
}

fn encode_png(image: &RgbaImage) -> Result<Png, ExploreError> {
    let mut bytes = Vec::new();
    image.write_to(&mut std::io::Cursor::new(&mut bytes), image::ImageFormat::Png)?;
    Ok(Arc::new(bytes))
}

/// `gallery.json` of `data` extended by the explorer's fields.
fn gallery_record(
    id: usize,
    (parent, around, spread): (Option<usize>, Option<usize>, Option<f64>),
    source: &SampleSource,
    data: &GalleryData,
) -> Result<Vec<u8>, ExploreError> {
    let json_error = |e: serde_json::Error| ExploreError::Engine(format!("gallery record: {e}"));
    let mut record: Map<String, Json> =
        serde_json::from_slice(&gallery_json(data, Path::new("gallery.json"))?).map_err(json_error)?;
    let sample_params: Vec<Json> = data
        .samples
        .iter()
        .map(|s| {
            let params: Map<String, Json> = match source {
                SampleSource::Rules { specs, .. } => data
                    .param_names
                    .iter()
                    .filter_map(|n| specs[s.index].values.get(n).map(|v| (n.clone(), json!(v))))
                    .collect(),
                SampleSource::Variants { .. } => {
                    data.param_names.iter().cloned().zip(s.params.iter().map(|v| json!(v))).collect()
                }
            };
            json!({
                "index": s.index,
                "start_shape": s.start_shape,
                "params": params,
                "cluster": data.clustering.assignment.get(s.index),
            })
        })
        .collect();
    record.insert("id".into(), json!(id));
    record.insert("parent".into(), json!(parent));
    record.insert("around".into(), json!(around));
    record.insert("spread".into(), json!(spread));
    record.insert("sample_params".into(), json!(sample_params));
    let attributes: Vec<[f32; 8]> = data.samples.iter().map(|s| s.vector.0).collect();
    record.insert("sample_attributes".into(), json!(attributes));
    serde_json::to_vec(&record).map_err(json_error)
}

/// Derives sample `index` of `gallery` and encodes it as `.glb`.
fn encode_sample_glb(gallery: &Gallery, index: usize) -> Result<Arc<Vec<u8>>, ExploreError> {
    let record = gallery
        .samples
        .get(index)
        .ok_or_else(|| ExploreError::NotFound(format!("gallery {} has no sample {index}", gallery.id)))?;
    let model = gallery.source.model(index)?;
    if model.faces.is_empty() {
        // A rule set may derive nothing for some parameters; glTF has no empty scene.
        return Err(ExploreError::NotFound(format!(
            "sample {index} of gallery {} has no faces: there is no model to download",
            gallery.id
        )));
    }
    let params: Map<String, Json> =
        gallery.param_names.iter().cloned().zip(record.params.iter().map(|v| json!(v))).collect();
    let extras = json!({"params": params, "start_shape": record.start_shape, "gallery": gallery.id, "sample": index});
    Ok(Arc::new(encode_glb(&model, &extras, Path::new(&format!("sample-{index}.glb")))?))
}

/// `POST /api/galleries`: a gallery sampled around sample `around` of gallery `parent`.
#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GalleryRequest {
    pub parent: usize,
    pub around: usize,
    #[serde(default = "default_spread")]
    pub spread: f64,
    pub samples: Option<usize>,
    #[serde(default)]
    pub pins: BTreeMap<String, Json>,
}

fn default_spread() -> f64 {
    0.25
}

/// What a thumbnail request asks for: side and view (the gallery's best view where unnamed).
#[derive(Clone, Copy, Debug)]
pub struct View {
    pub size: u32,
    pub viewpoint: Viewpoint,
}

/// Where gallery 0 is: it is computed once the server listens, and requests that need it wait
/// for it.
#[derive(Clone, Debug)]
enum FirstGallery {
    Computing,
    Ready,
    Failed { message: String, bad_input: bool },
}

/// The session: the fixed source, its galleries and the engine thread's queue.
pub struct Explorer {
    /// Gallery 0's samples; its rule set (if any) is what every later gallery samples.
    origin: Arc<SampleSource>,
    config: GalleryConfig,
    default_samples: usize,
    galleries: Mutex<BTreeMap<usize, Arc<Gallery>>>,
    first: watch::Sender<FirstGallery>,
    pngs: Mutex<BytesCache<PngKey>>,
    /// Encoded `.glb` downloads by gallery and sample.
    glbs: Mutex<BytesCache<(usize, usize)>>,
    /// Permits of the downloads waiting or deriving ([`GLB_DERIVATIONS`] + [`GLB_QUEUE`]).
    downloads: Semaphore,
    /// Permits to derive a `.glb` ([`GLB_DERIVATIONS`]); the derivation holds its permit, so a
    /// download whose client went away still counts until its derivation ends.
    derivations: Arc<Semaphore>,
    next_id: Mutex<usize>,
    /// Number of the next gallery request and the cancel token of the latest one, which the
    /// next one cancels (running or queued).
    latest_gallery: Mutex<(usize, Option<CancelToken>)>,
    tasks: Mutex<mpsc::Sender<EngineTask>>,
    pub events: broadcast::Sender<String>,
    /// The running gallery's latest progress step, for watchers that connect while it runs.
    running: Arc<Mutex<Option<Json>>>,
}

impl Explorer {
    /// Checks that the source's default model derives faces (a source without them has no
    /// gallery, and the explorer does not start), starts the engine thread and begins gallery 0
    /// (as `thumbgal gallery` computes it) without waiting for it: requests that need it wait,
    /// and its progress goes to [`Self::events`] like every later gallery's.
    /// `forced_timeouts` is a test knob: that many thumbnail renders after the start wait no time
    /// for the GPU, so that they fail with a GPU timeout (see [`worker::serve`]). Called inside
    /// the server's (multi-threaded) tokio runtime, which computes gallery 0.
    pub fn start(
        engine: AttributeEngine,
        source: SampleSource,
        config: GalleryConfig,
        default_samples: usize,
        forced_timeouts: usize,
    ) -> Result<Arc<Explorer>, ExploreError> {
        default_model(&source)?;
        let (tx, rx) = mpsc::channel();
        let (events, _) = broadcast::channel(256);
        let running = Arc::new(Mutex::new(None));
        let worker_events = events.clone();
        let worker_running = running.clone();
        let worker_config = config.clone();
        std::thread::Builder::new()
            .name("thumbgal-engine".into())
            .spawn(move || worker::serve(engine, worker_config, rx, worker_events, worker_running, forced_timeouts))
            .map_err(|e| ExploreError::Engine(format!("cannot start the engine thread: {e}")))?;
        let explorer = Arc::new(Explorer {
            origin: Arc::new(source),
            config,
            default_samples: default_samples.min(MAX_SAMPLES),
            galleries: Mutex::default(),
            first: watch::Sender::new(FirstGallery::Computing),
            pngs: Mutex::new(BytesCache::new(PNG_CACHE_BYTES, PNG_CACHE_ENTRIES)),
            glbs: Mutex::new(BytesCache::new(GLB_CACHE_BYTES, GLB_CACHE_ENTRIES)),
            downloads: Semaphore::new(GLB_DERIVATIONS + GLB_QUEUE),
            derivations: Arc::new(Semaphore::new(GLB_DERIVATIONS)),
            next_id: Mutex::new(0),
            latest_gallery: Mutex::new((0, None)),
            tasks: Mutex::new(tx),
            events,
            running,
        });
        let first = explorer.clone();
        tokio::spawn(async move {
            let state = match first.compute(first.origin.clone(), (None, None, None)).await {
                Ok(_) => FirstGallery::Ready,
                Err(e) => {
                    // The server stays up, so the page (and this terminal) can say what failed.
                    let message = e.to_string();
                    eprintln!("thumbgal explore: the first gallery failed: {message}");
                    let event = json!({"task": "gallery", "request": 0, "error": message});
                    let _ = first.events.send(event.to_string());
                    FirstGallery::Failed { message, bad_input: e.is_bad_input() }
                }
            };
            first.first.send_replace(state);
        });
        Ok(explorer)
    }

    /// The running gallery's latest progress step as an event line, if a gallery is running.
    pub fn running_gallery(&self) -> Option<String> {
        self.running.lock().ok().and_then(|r| r.as_ref().map(Json::to_string))
    }

    fn submit(&self, task: EngineTask) -> Result<(), ExploreError> {
        let tasks = self.tasks.lock().map_err(|_| ExploreError::EngineStopped)?;
        tasks.send(task).map_err(|_| ExploreError::EngineStopped)
    }

    async fn compute(
        &self,
        source: Arc<SampleSource>,
        origin: (Option<usize>, Option<usize>, Option<f64>),
    ) -> Result<Arc<Gallery>, ExploreError> {
        let (reply, answer) = oneshot::channel();
        let cancel = CancelToken::default();
        {
            // Under the lock, so that of two concurrent requests the later one is the survivor.
            let mut latest = self.latest_gallery.lock().map_err(|_| ExploreError::EngineStopped)?;
            if let Some(previous) = latest.1.replace(cancel.clone()) {
                previous.cancel();
            }
            let request = latest.0;
            latest.0 += 1;
            self.submit(EngineTask::Gallery(GalleryTask { request, source: source.clone(), cancel, reply }))?;
        }
        let data = answer.await.map_err(|_| ExploreError::EngineStopped)??;
        let id = {
            let mut next = self.next_id.lock().map_err(|_| ExploreError::EngineStopped)?;
            *next += 1;
            *next - 1
        };
        let (gallery, pngs) = tokio::task::block_in_place(|| Gallery::new(id, origin, source, data))?;
        let gallery = Arc::new(gallery);
        let mut forgotten = Vec::new();
        {
            let mut galleries = self.galleries.lock().map_err(|_| ExploreError::EngineStopped)?;
            galleries.insert(id, gallery.clone());
            let mut bytes: usize = galleries.values().map(|g| g.bytes()).sum();
            while galleries.len() > MAX_GALLERIES || bytes > MAX_GALLERY_BYTES {
                // The newest stays whatever its size: it is the answer to this request.
                let Some(oldest) = galleries.keys().copied().find(|&k| k != 0 && k != id) else { break };
                if let Some(old) = galleries.remove(&oldest) {
                    bytes -= old.bytes();
                }
                forgotten.push(oldest);
            }
        }
        if let Ok(mut cache) = self.pngs.lock() {
            cache.retain(|k| !forgotten.contains(&k.gallery));
            for (key, png) in pngs {
                cache.insert(key, png);
            }
        }
        if let Ok(mut cache) = self.glbs.lock() {
            cache.retain(|(g, _)| !forgotten.contains(g));
        }
        let (galleries, pngs, glbs) = self.held_bytes();
        let held = json!({"galleries": galleries, "pngs": pngs, "models": glbs});
        let _ = self.events.send(json!({"task": "gallery", "ready": id, "held_bytes": held}).to_string());
        Ok(gallery)
    }

    /// Gallery `id`; gallery 0 once it is computed (waiting for it while it is).
    pub async fn gallery(&self, id: usize) -> Result<Arc<Gallery>, ExploreError> {
        if id == 0 {
            let mut first = self.first.subscribe();
            let state = first
                .wait_for(|s| !matches!(s, FirstGallery::Computing))
                .await
                .map_err(|_| ExploreError::EngineStopped)?
                .clone();
            if let FirstGallery::Failed { message, bad_input } = state {
                return Err(ExploreError::FirstGallery { message, bad_input });
            }
        }
        self.galleries
            .lock()
            .ok()
            .and_then(|g| g.get(&id).cloned())
            .ok_or_else(|| ExploreError::NotFound(format!("no gallery {id}")))
    }

    fn rules(&self) -> Result<&Arc<RuleSet>, ExploreError> {
        match &*self.origin {
            SampleSource::Rules { rules, .. } => Ok(rules),
            SampleSource::Variants { .. } => Err(ExploreError::BadRequest(
                "this explorer shows a folder of variants: new models need a rule file".into(),
            )),
        }
    }

    /// A new gallery around a sample of an earlier one.
    pub async fn more_like(&self, request: GalleryRequest) -> Result<Arc<Gallery>, ExploreError> {
        let rules = self.rules()?.clone();
        let parent = self.gallery(request.parent).await?;
        let base: SampleSpec = match &*parent.source {
            SampleSource::Rules { specs, .. } => specs.get(request.around).cloned().ok_or_else(|| {
                ExploreError::NotFound(format!("gallery {} has no sample {}", request.parent, request.around))
            })?,
            SampleSource::Variants { .. } => {
                return Err(ExploreError::BadRequest(format!(
                    "gallery {} is not sampled from a rule file",
                    request.parent
                )))
            }
        };
        if !(request.spread.is_finite() && (0.0..=1.0).contains(&request.spread)) {
            return Err(ExploreError::BadRequest(format!("spread must be within 0..1, got {}", request.spread)));
        }
        let samples = request.samples.unwrap_or(self.default_samples);
        if !(1..=MAX_SAMPLES).contains(&samples) {
            return Err(ExploreError::BadRequest(format!("samples must be within 1..{MAX_SAMPLES}, got {samples}")));
        }
        let pins: Vec<(String, String)> = request
            .pins
            .iter()
            .map(|(name, value)| match value {
                Json::String(s) => Ok((name.clone(), s.clone())),
                Json::Number(_) | Json::Bool(_) => Ok((name.clone(), value.to_string())),
                other => Err(ExploreError::BadRequest(format!(
                    "pin `{name}`: expected a number, string or boolean, got {other}"
                ))),
            })
            .collect::<Result<_, _>>()?;
        let source = SampleSource::around(rules, &base, request.spread, samples, self.config.seed, &pins)
            .map_err(|e| ExploreError::BadRequest(e.to_string()))?;
        self.compute(Arc::new(source), (Some(request.parent), Some(request.around), Some(request.spread))).await
    }

    /// A sample's thumbnail as PNG.
    pub async fn sample_png(&self, gallery: &Gallery, index: usize, view: View) -> Result<Png, ExploreError> {
        let key = PngKey::new(gallery.id, index, view.size, view.viewpoint);
        if let Some(png) = self.pngs.lock().ok().and_then(|mut c| c.get(&key)) {
            return Ok(png);
        }
        let image = self.render(gallery.source.clone(), index, view, Lane::Sample).await?;
        let png = encode_png(&image)?;
        if let Ok(mut cache) = self.pngs.lock() {
            cache.insert(key, png.clone());
        }
        Ok(png)
    }

    /// Bytes held by the kept galleries and by the PNG and `.glb` caches (in every "ready"
    /// event).
    pub fn held_bytes(&self) -> (usize, usize, usize) {
        let galleries = self.galleries.lock().map_or(0, |g| g.values().map(|g| g.bytes()).sum());
        let pngs = self.pngs.lock().map_or(0, |c| c.bytes());
        let glbs = self.glbs.lock().map_or(0, |c| c.bytes());
        (galleries, pngs, glbs)
    }

    async fn render(
        &self,
        source: Arc<SampleSource>,
        index: usize,
        view: View,
        lane: Lane,
    ) -> Result<RgbaImage, ExploreError> {
        let (reply, answer) = oneshot::channel();
        let task = ThumbnailTask { source, index, viewpoint: view.viewpoint, size: view.size, lane, reply };
        self.submit(EngineTask::Thumbnail(task))?;
        if lane == Lane::LiveRender {
            // Watchers (and tests) learn that it is queued, so a newer one surely replaces it.
            let _ = self.events.send(json!({"task": "render", "queued": true}).to_string());
        }
        answer.await.map_err(|_| ExploreError::EngineStopped)?
    }

    /// A sample's model as `.glb`, with its parameters and start shape in the scene's extras:
    /// from the cache, or derived when one of the [`GLB_DERIVATIONS`] permits is free; at most
    /// [`GLB_QUEUE`] downloads wait for one.
    pub async fn sample_glb(&self, gallery: Arc<Gallery>, index: usize) -> Result<Arc<Vec<u8>>, ExploreError> {
        let key = (gallery.id, index);
        let cached = || self.glbs.lock().ok().and_then(|mut c| c.get(&key));
        if let Some(glb) = cached() {
            return Ok(glb);
        }
        let _queued = self.downloads.try_acquire().map_err(|_| {
            ExploreError::Busy(format!("{GLB_QUEUE} model downloads are waiting already; try again when they are done"))
        })?;
        let permit = self.derivations.clone().acquire_owned().await.map_err(|_| ExploreError::EngineStopped)?;
        // The download that held the permit may have derived this very model.
        if let Some(glb) = cached() {
            return Ok(glb);
        }
        let deriving = GLB_DERIVATIONS - self.derivations.available_permits();
        let event = json!({"task": "model", "gallery": gallery.id, "sample": index, "deriving": deriving});
        let _ = self.events.send(event.to_string());
        // The permit comes back with the model and is given up once the model is in the cache,
        // so the next download of it finds it there; if the client went away, it goes when
        // the derivation ends.
        let (glb, permit) = tokio::task::spawn_blocking(move || (encode_sample_glb(&gallery, index), permit))
            .await
            .map_err(|e| ExploreError::Engine(format!("the model derivation failed: {e}")))?;
        let glb = glb?;
        if let Ok(mut cache) = self.glbs.lock() {
            cache.insert(key, glb.clone());
        }
        drop(permit);
        Ok(glb)
    }

    /// `GET /api/render.png`: the model with `params` (others at their defaults) from `start`.
    pub async fn render_params(
        &self,
        params: &[(String, String)],
        start: Option<&str>,
        view: Option<View>,
    ) -> Result<Vec<u8>, ExploreError> {
        let rules = self.rules()?.clone();
        let first = self.gallery(0).await?;
        let mut values = rules.default_values();
        for (name, text) in params {
            rules.set_param(&mut values, name, text).map_err(|e| ExploreError::BadRequest(e.to_string()))?;
        }
        let start = match start {
            // One of the rule set's start shapes by name (a footprint from a file is `Footprint`).
            Some(text) => match rules.start_shapes().iter().find(|s| s.name() == text) {
                Some(shape) => *shape,
                None => {
                    text.parse::<StartShape>().map_err(|e| ExploreError::BadRequest(e.to_string()))?;
                    return Err(ExploreError::BadRequest(format!("{} has no start shape {text}", rules.file_name())));
                }
            },
            None => rules.start_shapes().first().copied().unwrap_or(StartShape::RectM),
        };
        // Gallery 0's sample 0 seed: the defaults render as the first gallery's centre model.
        let seed = match &*first.source {
            SampleSource::Rules { specs, .. } => specs.first().map_or(0, |s| s.seed),
            SampleSource::Variants { .. } => 0,
        };
        let source = SampleSource::Rules {
            rules,
            specs: vec![SampleSpec { values, start, seed }],
            limits: crate::grammar::Limits::default(),
            pinned: Vec::new(),
        };
        let view = view.unwrap_or(View { size: DEFAULT_THUMBNAIL, viewpoint: first.best_view() });
        let image = self.render(Arc::new(source), 0, view, Lane::LiveRender).await?;
        Ok(encode_png(&image)?.to_vec())
    }

    /// What the app needs besides the records: the parameter space with display precision.
    pub fn app_config(&self) -> Json {
        let (mut space, name) = match &*self.origin {
            SampleSource::Rules { rules, .. } => (parameter_space(rules), rules.file_name().to_owned()),
            SampleSource::Variants { .. } => (json!({"params": [], "start_shapes": []}), self.origin.name()),
        };
        if let (SampleSource::Rules { rules, .. }, Some(params)) =
            (&*self.origin, space.get_mut("params").and_then(Json::as_array_mut))
        {
            for (p, entry) in rules.params().iter().zip(params.iter_mut()) {
                if let (ParamKind::Numeric { min, max, integer }, Some(obj)) = (&p.kind, entry.as_object_mut()) {
                    obj.insert("decimals".into(), json!(range_decimals(*min, *max, *integer)));
                }
            }
        }
        json!({
            "source": name,
            "space": space,
            "editable": matches!(&*self.origin, SampleSource::Rules { .. }),
            "row_thumbnail": row_thumbnail_size(&self.config),
            "max_samples": MAX_SAMPLES,
            "default_samples": self.default_samples,
        })
    }
}
