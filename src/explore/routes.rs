//! The explorer's HTTP surface: the app's files, the gallery records, images and models of
//! samples, the influence plot, the live render and the progress stream. Every answer to bad input is a 4xx with
//! `{"error": "..."}`; nothing a request carries can make a handler panic.
//!
//! Another site's page can make the user's browser send requests here: the `Host` check stops
//! DNS rebinding, and the API answers only requests that no other site made (`Origin`,
//! `Sec-Fetch-Site`) and JSON bodies, which a page elsewhere cannot send without asking first.

use std::convert::Infallible;
use std::sync::Arc;
use std::time::Duration;

use axum::body::{to_bytes, Body};
use axum::extract::{Path, RawQuery, Request, State};
use axum::http::{header, HeaderMap, HeaderValue, Method, StatusCode};
use axum::middleware::{self, Next};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{Html, IntoResponse, Response};
use axum::routing::get;
use axum::Router;
use futures_util::stream::{self, Stream, StreamExt};
use tokio::sync::broadcast::error::RecvError;

use super::{ExploreError, Explorer, GalleryRequest, View, DEFAULT_THUMBNAIL, THUMBNAIL_SIZES};
use crate::analysis::camera::Viewpoint;
use crate::gallery::report::influence_svg;

/// Largest request body accepted (a `POST /api/galleries` with pins is a few hundred bytes).
pub const MAX_BODY: usize = 16 * 1024;
/// Longest query string accepted.
pub const MAX_QUERY: usize = 4 * 1024;
/// Elevations a view may ask for: the camera's up vector is world y.
const ELEVATIONS: std::ops::RangeInclusive<f32> = -89.0..=89.0;

const INDEX_HTML: &str = include_str!("app/index.html");
const APP_JS: &str = include_str!("app/app.js");
const APP_CSS: &str = include_str!("app/app.css");

impl IntoResponse for ExploreError {
    fn into_response(self) -> Response {
        let status = match &self {
            ExploreError::NotFound(_) => StatusCode::NOT_FOUND,
            ExploreError::ForeignHost(_) | ExploreError::CrossSite(_) => StatusCode::FORBIDDEN,
            ExploreError::UnsupportedMediaType(_) => StatusCode::UNSUPPORTED_MEDIA_TYPE,
            ExploreError::BodyTimeout(_) => StatusCode::REQUEST_TIMEOUT,
            ExploreError::Busy(_) => StatusCode::SERVICE_UNAVAILABLE,
            ExploreError::TooLarge(_) => StatusCode::PAYLOAD_TOO_LARGE,
            ExploreError::Cancelled => StatusCode::CONFLICT,
            ExploreError::EngineStopped => StatusCode::SERVICE_UNAVAILABLE,
            e if e.is_bad_input() => StatusCode::BAD_REQUEST,
            _ => StatusCode::INTERNAL_SERVER_ERROR,
        };
        (status, axum::Json(serde_json::json!({"error": self.to_string()}))).into_response()
    }
}

#[derive(Clone)]
struct AppState {
    explorer: Arc<Explorer>,
    /// `Host` header values that name this server.
    hosts: Arc<Vec<String>>,
    page: Arc<String>,
    /// How long a request body may take to arrive.
    body_timeout: Duration,
}

/// The `Host` values a browser sends for `host:port`: the bound address or `localhost`, with or
/// without the port.
pub fn allowed_hosts(host: &str, port: u16) -> Vec<String> {
    let host = if host.contains(':') && !host.starts_with('[') { format!("[{host}]") } else { host.to_owned() };
    let mut hosts = vec![format!("{host}:{port}"), host, format!("localhost:{port}"), "localhost".to_owned()];
    hosts.dedup();
    hosts
}

/// JSON text that an HTML `<script>` element holds as it is: `<`, `>` and `&` (which could
/// close the element or open a comment inside it) and the line separators U+2028/U+2029 become
/// escapes. JSON has these characters only inside strings, where the escapes mean the same.
pub fn script_safe_json(json: &str) -> String {
    let mut out = String::with_capacity(json.len());
    for c in json.chars() {
        match c {
            '<' => out.push_str("\\u003c"),
            '>' => out.push_str("\\u003e"),
            '&' => out.push_str("\\u0026"),
            '\u{2028}' => out.push_str("\\u2028"),
            '\u{2029}' => out.push_str("\\u2029"),
            c => out.push(c),
        }
    }
    out
}

/// The explorer's routes; requests whose `Host` is not in `hosts` get a 403 (DNS rebinding),
/// request bodies that take longer than `body_timeout` a 408.
pub fn router(explorer: Arc<Explorer>, hosts: Vec<String>, body_timeout: Duration) -> Router {
    let config = script_safe_json(&explorer.app_config().to_string());
    let page = INDEX_HTML.replace("{{CONFIG}}", &config);
    let state = AppState { explorer, hosts: Arc::new(hosts), page: Arc::new(page), body_timeout };
    Router::new()
        .route("/", get(index))
        .route("/app.js", get(|| async { ([(header::CONTENT_TYPE, "text/javascript; charset=utf-8")], APP_JS) }))
        .route("/app.css", get(|| async { ([(header::CONTENT_TYPE, "text/css; charset=utf-8")], APP_CSS) }))
        .route("/api/galleries", axum::routing::post(create_gallery))
        .route("/api/galleries/{id}", get(gallery_record))
        .route("/api/galleries/{id}/samples/{file}", get(sample_file))
        .route("/api/galleries/{id}/influence.svg", get(influence_plot))
        .route("/api/render.png", get(render_png))
        .route("/api/events", get(events))
        .fallback(|| async { ExploreError::NotFound("no such route".into()) })
        .layer(middleware::from_fn_with_state(state.clone(), check_request))
        .with_state(state)
}

/// Rejects foreign `Host` headers, oversized queries, API requests from other sites and
/// bodies that are not JSON before any handler runs.
async fn check_request(State(state): State<AppState>, request: Request, next: Next) -> Response {
    let host = request.headers().get(header::HOST).map(|h| String::from_utf8_lossy(h.as_bytes()).into_owned());
    let host = match host {
        Some(h) if state.hosts.iter().any(|a| a.eq_ignore_ascii_case(&h)) => h,
        other => return ExploreError::ForeignHost(other.unwrap_or_default()).into_response(),
    };
    if request.uri().query().is_some_and(|q| q.len() > MAX_QUERY) {
        return ExploreError::BadRequest(format!("query longer than {MAX_QUERY} bytes")).into_response();
    }
    // The page and its files may be opened from a link anywhere; the API is for the page.
    if request.uri().path().starts_with("/api/") {
        if let Err(e) = check_same_origin(request.headers(), &host) {
            return e.into_response();
        }
    }
    if request.method() == Method::POST {
        if let Err(e) = check_json_body(request.headers()) {
            return e.into_response();
        }
    }
    next.run(request).await
}

/// A request that another site's page made: an `Origin` other than this server's (`null`
/// included), or a browser's `Sec-Fetch-Site` saying so. Requests without either (curl, scripts)
/// and the app's own pass.
fn check_same_origin(headers: &HeaderMap, host: &str) -> Result<(), ExploreError> {
    let text = |name: &str| headers.get(name).map(|v| String::from_utf8_lossy(v.as_bytes()).into_owned());
    if let Some(origin) = text("origin") {
        if !origin.eq_ignore_ascii_case(&format!("http://{host}")) {
            return Err(ExploreError::CrossSite(format!(
                "refused: a request from the page of another site (Origin `{origin}`); only this server's own page may use its API"
            )));
        }
    }
    if let Some(site) = text("sec-fetch-site") {
        if site.eq_ignore_ascii_case("cross-site") || site.eq_ignore_ascii_case("same-site") {
            return Err(ExploreError::CrossSite(format!(
                "refused: a request from the page of another site (Sec-Fetch-Site `{site}`); only this server's own page may use its API"
            )));
        }
    }
    Ok(())
}

/// POST bodies are JSON and say so: a page elsewhere can send `text/plain` or a form without
/// asking, but not `application/json`.
fn check_json_body(headers: &HeaderMap) -> Result<(), ExploreError> {
    let content_type = headers.get(header::CONTENT_TYPE).map(|v| String::from_utf8_lossy(v.as_bytes()).into_owned());
    let essence = content_type.as_deref().map(|t| t.split(';').next().unwrap_or_default().trim().to_ascii_lowercase());
    if essence.as_deref() == Some("application/json") {
        return Ok(());
    }
    Err(ExploreError::UnsupportedMediaType(format!(
        "a request body must be JSON with Content-Type: application/json, got {}",
        content_type.map_or_else(|| "no Content-Type".to_owned(), |t| format!("`{t}`"))
    )))
}

async fn index(State(state): State<AppState>) -> Html<String> {
    Html(state.page.as_str().to_owned())
}

fn json_response(status: StatusCode, body: Vec<u8>) -> Response {
    (status, [(header::CONTENT_TYPE, HeaderValue::from_static("application/json"))], body).into_response()
}

fn parse_id(text: &str, what: &str) -> Result<usize, ExploreError> {
    text.parse::<usize>().map_err(|_| ExploreError::NotFound(format!("no {what} `{text}`")))
}

async fn gallery_record(State(state): State<AppState>, Path(id): Path<String>) -> Result<Response, ExploreError> {
    let gallery = state.explorer.gallery(parse_id(&id, "gallery")?).await?;
    Ok(json_response(StatusCode::OK, gallery.record.clone()))
}

async fn create_gallery(State(state): State<AppState>, request: Request) -> Result<Response, ExploreError> {
    let body = tokio::time::timeout(state.body_timeout, to_bytes(request.into_body(), MAX_BODY))
        .await
        .map_err(|_| ExploreError::BodyTimeout(state.body_timeout))?
        .map_err(|_| ExploreError::TooLarge(MAX_BODY))?;
    let request: GalleryRequest =
        serde_json::from_slice(&body).map_err(|e| ExploreError::BadRequest(format!("request body: {e}")))?;
    let gallery = state.explorer.more_like(request).await?;
    Ok(json_response(StatusCode::CREATED, gallery.record.clone()))
}

fn query_pairs(raw: Option<&str>) -> Vec<(String, String)> {
    form_urlencoded::parse(raw.unwrap_or_default().as_bytes()).into_owned().collect()
}

/// Takes `size`, `azimuth` and `elevation` out of `pairs`; `None` when none of them is there.
fn take_view(pairs: &mut Vec<(String, String)>, default: Viewpoint) -> Result<Option<View>, ExploreError> {
    let mut take = |key: &str| pairs.iter().position(|(k, _)| k == key).map(|i| pairs.remove(i).1);
    let (size, azimuth, elevation) = (take("size"), take("azimuth"), take("elevation"));
    if size.is_none() && azimuth.is_none() && elevation.is_none() {
        return Ok(None);
    }
    let size = match size {
        None => DEFAULT_THUMBNAIL,
        Some(text) => text.trim().parse::<u32>().ok().filter(|s| THUMBNAIL_SIZES.contains(s)).ok_or_else(|| {
            ExploreError::BadRequest(format!(
                "size must be an integer within {}..={}, got `{text}`",
                THUMBNAIL_SIZES.start(),
                THUMBNAIL_SIZES.end()
            ))
        })?,
    };
    let angle = |text: Option<String>, name: &str, default: f32, range: std::ops::RangeInclusive<f32>| match text {
        None => Ok(default),
        Some(text) => text.trim().parse::<f32>().ok().filter(|a| range.contains(a)).ok_or_else(|| {
            ExploreError::BadRequest(format!(
                "{name} must be a number of degrees within {}..={}, got `{text}`",
                range.start(),
                range.end()
            ))
        }),
    };
    let azimuth = angle(azimuth, "azimuth", default.azimuth, -3600.0..=3600.0)?;
    let elevation = angle(elevation, "elevation", default.elevation, ELEVATIONS)?;
    Ok(Some(View { size, viewpoint: Viewpoint { azimuth, elevation } }))
}

async fn sample_file(
    State(state): State<AppState>,
    Path((id, file)): Path<(String, String)>,
    RawQuery(query): RawQuery,
) -> Result<Response, ExploreError> {
    let gallery = state.explorer.gallery(parse_id(&id, "gallery")?).await?;
    let (index, extension) =
        file.rsplit_once('.').ok_or_else(|| ExploreError::NotFound(format!("no file `{file}`")))?;
    let index = parse_id(index, "sample")?;
    if index >= gallery.samples.len() {
        return Err(ExploreError::NotFound(format!("gallery {} has no sample {index}", gallery.id)));
    }
    match extension {
        "glb" => {
            if query.is_some() {
                return Err(ExploreError::BadRequest(".glb takes no query parameters".into()));
            }
            let name = format!("attachment; filename=\"gallery{}-sample{index}.glb\"", gallery.id);
            let bytes = state.explorer.sample_glb(gallery, index).await?;
            let disposition = HeaderValue::from_str(&name).unwrap_or(HeaderValue::from_static("attachment"));
            Ok((
                [
                    (header::CONTENT_TYPE, HeaderValue::from_static("model/gltf-binary")),
                    (header::CONTENT_DISPOSITION, disposition),
                ],
                Body::from(bytes.to_vec()),
            )
                .into_response())
        }
        "png" => {
            let mut pairs = query_pairs(query.as_deref());
            let view = take_view(&mut pairs, gallery.best_view())?
                .unwrap_or(View { size: DEFAULT_THUMBNAIL, viewpoint: gallery.best_view() });
            if let Some((key, _)) = pairs.first() {
                return Err(ExploreError::BadRequest(format!(
                    "unknown query parameter `{key}` (a thumbnail takes size, azimuth, elevation)"
                )));
            }
            let png = state.explorer.sample_png(&gallery, index, view).await?;
            Ok(png_response(png.to_vec()))
        }
        _ => Err(ExploreError::NotFound(format!("no file `{file}` (samples have .glb and .png)"))),
    }
}

/// The gallery's parameter influence as the report plots it; 404 where nothing was sampled
/// from parameters (a variant folder without them).
async fn influence_plot(State(state): State<AppState>, Path(id): Path<String>) -> Result<Response, ExploreError> {
    let gallery = state.explorer.gallery(parse_id(&id, "gallery")?).await?;
    if gallery.influence.is_empty() {
        return Err(ExploreError::NotFound(format!("gallery {} has no parameter influence", gallery.id)));
    }
    let svg = influence_svg(&gallery.influence);
    Ok(([(header::CONTENT_TYPE, HeaderValue::from_static("image/svg+xml"))], svg).into_response())
}

fn png_response(bytes: Vec<u8>) -> Response {
    ([(header::CONTENT_TYPE, HeaderValue::from_static("image/png"))], Body::from(bytes)).into_response()
}

async fn render_png(State(state): State<AppState>, RawQuery(query): RawQuery) -> Result<Response, ExploreError> {
    let mut pairs = query_pairs(query.as_deref());
    let first = state.explorer.gallery(0).await?;
    let view = take_view(&mut pairs, first.best_view())?;
    let start = pairs.iter().position(|(k, _)| k == "start").map(|i| pairs.remove(i).1);
    let png = state.explorer.render_params(&pairs, start.as_deref(), view).await?;
    Ok(png_response(png))
}

async fn events(State(state): State<AppState>) -> Sse<impl Stream<Item = Result<Event, Infallible>>> {
    let receiver = state.explorer.events.subscribe();
    // Subscribed first, so no step falls between the running gallery's state and the stream.
    let running = state.explorer.running_gallery();
    let hello = stream::iter(std::iter::once(r#"{"task":"connected"}"#.to_owned()).chain(running))
        .map(|line| Ok(Event::default().event("progress").data(line)));
    let updates = stream::unfold(receiver, |mut receiver| async move {
        loop {
            match receiver.recv().await {
                Ok(line) => return Some((Ok(Event::default().event("progress").data(line)), receiver)),
                // A slow reader misses steps, not the stream.
                Err(RecvError::Lagged(_)) => continue,
                Err(RecvError::Closed) => return None,
            }
        }
    });
    Sse::new(hello.chain(updates)).keep_alive(KeepAlive::default())
}
