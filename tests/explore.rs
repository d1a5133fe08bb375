//! `thumbgal explore` over HTTP: every route's success and each of its errors, progress events,
//! the first gallery computed after the server listens, a new gallery cancelling the running
//! one and a newer live render replacing a queued one, a variant folder, and the app in headless
//! Chromium (the influence plot, click a representative, more like this, a slider's live
//! render, brushing).

#[path = "common/browser.rs"]
mod browser;
#[path = "common/devtools.rs"]
mod devtools;

use std::collections::BTreeMap;
use std::fs;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use serde_json::{json, Value};
use thumbgal::grammar::range_decimals;

/// A running `thumbgal explore`; killed (and its log checked for validation messages) on stop.
struct Server {
    child: Child,
    base: String,
    port: u16,
    log: PathBuf,
    _dir: tempfile::TempDir,
}

/// Small, fast settings: 8×1 best views at 64², 240 px centre thumbnails.
const FAST: [&str; 10] = ["--views", "8x1", "--res", "64", "--thumb-res", "240", "--clusters", "5", "--port", "0"];

impl Server {
    fn start(source: &str, extra: &[&str]) -> Server {
        Server::start_with(source, extra, &[])
    }

    /// [`Server::start`] with extra environment variables (the explorer's test knobs).
    fn start_with(source: &str, extra: &[&str], env: &[(&str, &str)]) -> Server {
        let dir = tempfile::tempdir().expect("tempdir");
        let log = dir.path().join("explore.log");
        let mut child = Command::new(env!("CARGO_BIN_EXE_thumbgal"))
            .arg("explore")
            .arg(source)
            .args(FAST)
            .args(extra)
            .envs(env.iter().copied())
            .env("THUMBGAL_VALIDATION", "1")
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(fs::File::create(&log).expect("log"))
            .spawn()
            .expect("start thumbgal explore");
        let mut line = String::new();
        BufReader::new(child.stdout.take().expect("stdout")).read_line(&mut line).expect("first line");
        let base = line
            .trim()
            .strip_prefix("listening on ")
            .unwrap_or_else(|| {
                let _ = child.kill();
                panic!("first stdout line {line:?}; log: {}", fs::read_to_string(&log).unwrap_or_default())
            })
            .trim_end_matches('/')
            .to_owned();
        let port = base.rsplit(':').next().and_then(|p| p.parse().ok()).expect("port in the URL");
        assert!(base.starts_with("http://127.0.0.1:"), "{base}");
        Server { child, base, port, log, _dir: dir }
    }

    fn url(&self, path: &str) -> String {
        format!("{}{path}", self.base)
    }

    fn get(&self, path: &str) -> Answer {
        send(ureq::get(&self.url(path)), None)
    }

    fn post(&self, body: &str) -> Answer {
        send(ureq::post(&self.url("/api/galleries")).set("Content-Type", "application/json"), Some(body))
    }

    fn record(&self, id: usize) -> Value {
        let answer = self.get(&format!("/api/galleries/{id}"));
        assert_eq!(answer.status, 200, "{}", answer.text());
        answer.json()
    }

    /// Stops the server; fails if the validation layer reported anything.
    fn stop(mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        let log = fs::read_to_string(&self.log).unwrap_or_default();
        assert!(!log.contains("vulkan:"), "validation messages:\n{log}");
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

struct Answer {
    status: u16,
    content_type: String,
    body: Vec<u8>,
}

impl Answer {
    fn text(&self) -> String {
        String::from_utf8_lossy(&self.body).into_owned()
    }

    fn json(&self) -> Value {
        serde_json::from_slice(&self.body).unwrap_or_else(|e| panic!("not JSON ({e}): {}", self.text()))
    }

    fn image(&self) -> image::RgbaImage {
        assert_eq!((self.status, self.content_type.as_str()), (200, "image/png"), "{}", self.text());
        image::load_from_memory(&self.body).expect("PNG").to_rgba8()
    }
}

fn send(request: ureq::Request, body: Option<&str>) -> Answer {
    let (method, url) = (request.method().to_owned(), request.url().to_owned());
    let sent = match body {
        Some(b) => request.send_string(b),
        None => request.call(),
    };
    let response = match sent {
        Ok(r) | Err(ureq::Error::Status(_, r)) => r,
        Err(e) => panic!("{method} {url}: {e}"),
    };
    let status = response.status();
    let content_type = response.content_type().to_owned();
    let mut body = Vec::new();
    std::io::Read::read_to_end(&mut response.into_reader(), &mut body).expect("body");
    Answer { status, content_type, body }
}

/// The error answer of a failed request: `status`, JSON with a non-empty `error`.
fn assert_error(answer: &Answer, status: u16, what: &str) {
    assert_eq!(answer.status, status, "{what}: {}", answer.text());
    let error = answer.json()["error"].as_str().map(str::to_owned).unwrap_or_default();
    assert!(!error.is_empty(), "{what}: no error message in {}", answer.text());
}

fn petronas() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("rules/petronas.cga").display().to_string()
}

#[test]
fn every_route_answers() {
    let server = Server::start(&petronas(), &["--samples", "30"]);

    let page = server.get("/");
    assert_eq!(page.status, 200);
    assert!(page.content_type.starts_with("text/html"), "{}", page.content_type);
    let html = page.text();
    assert!(html.contains("src=\"/app.js\"") && html.contains("href=\"/app.css\""), "{html}");
    assert!(!html.contains("src=\"http") && !html.contains("href=\"http"), "the app loads nothing from elsewhere");
    for (path, kind) in [("/app.js", "text/javascript"), ("/app.css", "text/css")] {
        let file = server.get(path);
        assert_eq!(file.status, 200);
        assert!(file.content_type.starts_with(kind), "{path}: {}", file.content_type);
        assert!(!file.text().contains("https://"), "{path} fetches from the internet");
    }

    let first = server.record(0);
    for field in ["source", "best_view", "clusters", "order", "layout", "pca_points", "param_names", "samples"] {
        assert!(first.get(field).is_some(), "gallery.json field {field} missing");
    }
    assert_eq!(
        (first["id"].clone(), first["parent"].clone(), first["around"].clone()),
        (json!(0), Value::Null, Value::Null)
    );
    assert_eq!(first["spread"], Value::Null);
    assert_eq!(first["samples"], json!(31));
    let entries = first["sample_params"].as_array().expect("sample_params");
    assert_eq!(entries.len(), 31);
    for (i, e) in entries.iter().enumerate() {
        assert_eq!(e["index"], json!(i));
        assert!(e["start_shape"].is_string());
        assert_eq!(e["params"].as_object().map(|p| p.len()), Some(12), "{e}");
        let cluster = e["cluster"].as_u64().expect("cluster") as usize;
        assert!(first["clusters"][cluster]["members"].as_array().expect("members").contains(&json!(i)));
    }
    assert_eq!(entries[0]["params"]["floors"], json!(44.0));
    assert_eq!(entries[0]["params"]["footprint"], json!("star"));

    let glb = server.get("/api/galleries/0/samples/3.glb");
    assert_eq!((glb.status, glb.content_type.as_str()), (200, "model/gltf-binary"));
    let dir = tempfile::tempdir().expect("tempdir");
    fs::write(dir.path().join("3.glb"), &glb.body).expect("write glb");
    let (model, extras) = thumbgal::model::gltf::load_with_extras(&dir.path().join("3.glb")).expect("a valid .glb");
    assert!(!model.faces.is_empty());
    assert_eq!(
        extras["params"]["floors"].as_str().and_then(|f| f.parse::<f64>().ok()),
        entries[3]["params"]["floors"].as_f64()
    );

    // The influence plot, as the static report draws it: a row per sampled parameter.
    let plot = server.get("/api/galleries/0/influence.svg");
    assert_eq!((plot.status, plot.content_type.as_str()), (200, "image/svg+xml"), "{}", plot.text());
    let svg = plot.text();
    assert!(svg.starts_with("<svg") && svg.contains("start_shape") && svg.contains("floors"), "{svg}");
    assert_error(&server.get("/api/galleries/9/influence.svg"), 404, "the influence of an unknown gallery");

    let best = server.get("/api/galleries/0/samples/3.png").image();
    assert_eq!(best.dimensions(), (256, 256));
    let side = server.get("/api/galleries/0/samples/3.png?size=64&azimuth=90&elevation=10").image();
    let front = server.get("/api/galleries/0/samples/3.png?size=64&azimuth=0&elevation=10").image();
    assert_eq!(side.dimensions(), (64, 64));
    assert!(side != front, "another azimuth is another picture");
    let centre = first["layout"]["center"]["width"].as_u64().expect("centre width");
    assert_eq!(server.get(&format!("/api/galleries/0/samples/0.png?size={centre}")).image().width() as u64, centre);

    // The defaults render as gallery 0's sample 0; a parameter changes the picture.
    let defaults = server.get("/api/render.png").image();
    assert_eq!(defaults, server.get("/api/galleries/0/samples/0.png").image());
    let round = server.get("/api/render.png?footprint=round&start=RectM&size=128&azimuth=30&elevation=20").image();
    assert_eq!(round.dimensions(), (128, 128));
    let square = server.get("/api/render.png?footprint=square&start=RectM&size=128&azimuth=30&elevation=20").image();
    assert!(round != square, "another footprint is another picture");
    assert!(defaults != server.get("/api/render.png?tiers=2&spire_h=0").image(), "parameters change the model");

    // More like sample 5 with floors pinned; same request, same gallery.
    let body = r#"{"parent": 0, "around": 5, "spread": 0.1, "samples": 12, "pins": {"floors": 33}}"#;
    let created = server.post(body);
    assert_eq!(created.status, 201, "{}", created.text());
    let near = created.json();
    assert_eq!((near["id"].clone(), near["parent"].clone(), near["around"].clone()), (json!(1), json!(0), json!(5)));
    assert_eq!(near["spread"], json!(0.1));
    assert_eq!(near["samples"], json!(13));
    let base = &entries[5];
    let samples = near["sample_params"].as_array().expect("sample_params");
    let mut asked = base["params"].clone();
    asked["floors"] = json!(33.0);
    assert_eq!(samples[0]["params"], asked, "sample 0 is the sample asked about, with the pins");
    assert_eq!(samples[0]["start_shape"], base["start_shape"]);
    let widths = BTreeMap::from([("setback", 0.25), ("spire_h", 40.0), ("mullion", 3.5), ("tiers", 5.0)]);
    for s in &samples[1..] {
        assert_eq!(s["params"]["floors"], json!(33.0), "pinned");
        for (name, width) in &widths {
            let (v, b) = (s["params"][name].as_f64().expect("number"), base["params"][name].as_f64().expect("number"));
            assert!((v - b).abs() <= 0.1 * width + 0.5 * (*name == "tiers") as u8 as f64 + 1e-9, "{name}: {v} vs {b}");
        }
    }
    assert_eq!(server.record(1), near, "GET returns what POST answered");
    let again = server.post(body).json();
    assert_eq!(again["id"], json!(2));
    assert_eq!(again["sample_params"], near["sample_params"], "deterministic");
    assert_eq!(again["order"], near["order"]);
    server.stop();
}

#[test]
fn bad_input_is_a_400_unknown_ids_a_404_foreign_hosts_a_403() {
    let server = Server::start(&petronas(), &["--samples", "10"]);
    for (path, status) in [
        ("/api/galleries/7", 404),
        ("/api/galleries/abc", 404),
        ("/api/galleries/-1", 404),
        ("/api/galleries/7/samples/0.png", 404),
        ("/api/galleries/0/samples/11.png", 404),
        ("/api/galleries/0/samples/11.glb", 404),
        ("/api/galleries/0/samples/x.png", 404),
        ("/api/galleries/0/samples/1.jpg", 404),
        ("/api/galleries/0/samples/1", 404),
        ("/no/such/route", 404),
        ("/api/galleries/0/samples/1.png?size=0", 400),
        ("/api/galleries/0/samples/1.png?size=abc", 400),
        ("/api/galleries/0/samples/1.png?size=5000", 400),
        ("/api/galleries/0/samples/1.png?size=-3", 400),
        ("/api/galleries/0/samples/1.png?elevation=95", 400),
        ("/api/galleries/0/samples/1.png?azimuth=nan", 400),
        ("/api/galleries/0/samples/1.png?azimuth=1e30", 400),
        ("/api/galleries/0/samples/1.png?colour=red", 400),
        ("/api/galleries/0/samples/1.glb?size=3", 400),
        ("/api/render.png?nosuch=1", 400),
        ("/api/render.png?floors=abc", 400),
        ("/api/render.png?floors=21.5", 400),
        ("/api/render.png?footprint=hexagon", 400),
        ("/api/render.png?skybridge=maybe", 400),
        ("/api/render.png?start=Blob", 400),
        ("/api/render.png?start=CubeL", 400),
        ("/api/render.png?size=99999", 400),
        ("/api/render.png?%FF%FE=1", 400),
    ] {
        assert_error(&server.get(path), status, path);
    }
    let long = format!("/api/render.png?floors={}", "1".repeat(10_000));
    assert_error(&server.get(&long), 400, "a long query");

    for (body, status) in [
        ("", 400),
        ("not json", 400),
        ("[1, 2]", 400),
        (r#"{"around": 1}"#, 400),
        (r#"{"parent": 0}"#, 400),
        (r#"{"parent": -1, "around": 0}"#, 400),
        (r#"{"parent": 0, "around": 1, "colour": 3}"#, 400),
        (r#"{"parent": 0, "around": 1, "spread": 2}"#, 400),
        (r#"{"parent": 0, "around": 1, "spread": -0.1}"#, 400),
        (r#"{"parent": 0, "around": 1, "spread": "wide"}"#, 400),
        (r#"{"parent": 0, "around": 1, "samples": 0}"#, 400),
        (r#"{"parent": 0, "around": 1, "samples": 100000000}"#, 400),
        (r#"{"parent": 0, "around": 1, "pins": {"nosuch": 1}}"#, 400),
        (r#"{"parent": 0, "around": 1, "pins": {"floors": "tall"}}"#, 400),
        (r#"{"parent": 0, "around": 1, "pins": {"floors": [1]}}"#, 400),
        (r#"{"parent": 0, "around": 1, "pins": {"footprint": "hexagon"}}"#, 400),
        (r#"{"parent": 9, "around": 1}"#, 404),
        (r#"{"parent": 0, "around": 11}"#, 404),
    ] {
        assert_error(&server.post(body), status, body);
    }
    let huge = format!(r#"{{"parent": 0, "around": 1, "pins": {{"floors": "{}"}}}}"#, "4".repeat(100_000));
    // The server answers 413 as soon as the body passes its limit and closes the connection
    // with the rest unread; the client may then see that 413 or, when the kernel's reset
    // overtakes it, a broken connection. Either way the body was refused.
    let request = ureq::post(&server.url("/api/galleries")).set("Content-Type", "application/json");
    match request.send_string(&huge) {
        Err(ureq::Error::Status(code, response)) => {
            assert_eq!(code, 413, "a huge body");
            let text = response.into_string().unwrap_or_default();
            assert!(text.contains("error"), "413 without an error message: {text}");
        }
        Err(ureq::Error::Transport(t)) => {
            let message = t.to_string();
            assert!(message.contains("Broken pipe") || message.contains("reset"), "a huge body: {message}");
        }
        Ok(r) => panic!("a huge body was accepted: {}", r.status()),
    }

    // DNS rebinding: only the bound address and localhost name this server.
    let with_host = |host: &str| send(ureq::get(&server.url("/api/galleries/0")).set("Host", host), None);
    for host in ["evil.example", "evil.example:80", &format!("127.0.0.2:{}", server.port), "127.0.0.1:1"] {
        assert_error(&with_host(host), 403, host);
    }
    assert_error(&send(ureq::get(&server.url("/")).set("Host", "evil.example"), None), 403, "the page too");
    for host in [format!("localhost:{}", server.port), format!("127.0.0.1:{}", server.port)] {
        assert_eq!(with_host(&host).status, 200, "{host}");
    }
    // After all that the server still works.
    assert_eq!(server.get("/api/galleries/0/samples/1.png?size=32").image().width(), 32);
    server.stop();
}

/// Reads server-sent events until one whose data satisfies `until`; returns all data lines.
fn read_events(reader: &mut impl BufRead, until: impl Fn(&Value) -> bool) -> Vec<Value> {
    let mut seen = Vec::new();
    let mut line = String::new();
    loop {
        line.clear();
        assert!(reader.read_line(&mut line).expect("event stream") > 0, "stream ended; seen {seen:?}");
        if let Some(data) = line.trim_end().strip_prefix("data:") {
            let value: Value = serde_json::from_str(data.trim()).expect("event JSON");
            let done = until(&value);
            seen.push(value);
            if done {
                return seen;
            }
        }
    }
}

#[test]
fn the_server_listens_before_the_first_gallery_and_streams_its_progress() {
    // A gallery that takes a few seconds, so the requests below reach it while it runs.
    let server = Server::start(&petronas(), &["--samples", "400"]);
    let first = {
        let url = server.url("/api/galleries/0");
        std::thread::spawn(move || send(ureq::get(&url), None))
    };
    assert_eq!(server.get("/").status, 200, "the page is served while the first gallery is computed");
    let stream = ureq::get(&server.url("/api/events")).call().expect("events");
    let mut reader = BufReader::new(stream.into_reader());
    let seen = read_events(&mut reader, |e| e["ready"] == 0);
    assert_eq!(seen[0]["task"], "connected");
    // Next comes the step the first gallery is at (or, had it not begun, its first step), with
    // its count: a page that connects late still shows where it is.
    let step = &seen[1];
    assert_eq!(step["request"], 0, "{seen:?}");
    assert!(step["stage"].is_string() && step["total"].as_u64().is_some_and(|t| t > 0), "{seen:?}");
    assert!(seen.iter().any(|e| e["request"] == 0 && e["stage"] == "thumbnails"), "{seen:?}");
    // The request made before the gallery was ready waited for it.
    let answer = first.join().expect("gallery 0");
    assert_eq!(answer.status, 200, "{}", answer.text());
    assert_eq!(answer.json()["samples"], 401);
    server.stop();
}

#[test]
fn descriptors_reach_every_gallery_of_the_session() {
    let crowns = Path::new(env!("CARGO_MANIFEST_DIR")).join("rules/crowns.cga").display().to_string();
    let server = Server::start(&crowns, &["--samples", "12", "--descriptors", "default"]);
    let first = server.record(0);
    let k = first["descriptors"]["names"].as_array().expect("descriptor names").len();
    assert_eq!(first["descriptors"]["set"], "default");
    assert!(k > 0);
    let near = server.post(r#"{"parent": 0, "around": 2, "spread": 0.2, "samples": 6, "pins": {}}"#);
    assert_eq!(near.status, 201, "{}", near.text());
    let near = near.json();
    assert_eq!(
        near["descriptors"], first["descriptors"],
        "the new gallery clusters with the same descriptors and weights"
    );
    server.stop();
}

#[test]
fn a_new_gallery_cancels_the_running_one_and_a_newer_render_replaces_a_queued_one() {
    let server = Server::start(&petronas(), &["--samples", "10"]);
    let stream = ureq::get(&server.url("/api/events")).call().expect("events");
    assert_eq!(stream.content_type(), "text/event-stream");
    let mut reader = BufReader::new(stream.into_reader());
    read_events(&mut reader, |e| e["task"] == "connected");
    let post = |body: &'static str| {
        let url = server.url("/api/galleries");
        std::thread::spawn(move || send(ureq::post(&url).set("Content-Type", "application/json"), Some(body)))
    };
    let get = |path: &str| {
        let url = server.url(path);
        std::thread::spawn(move || send(ureq::get(&url), None))
    };

    // The largest gallery allowed keeps the engine busy far longer than the requests below
    // take; every step waits for the server to say it happened, so nothing depends on timing.
    let replaced = post(r#"{"parent": 0, "around": 0, "samples": 2000}"#);
    read_events(&mut reader, |e| e["request"] == 1 && e["stage"] == "derive + attributes");
    // Two live renders queue behind it; the newer replaces the older.
    let older = get("/api/render.png?floors=30");
    read_events(&mut reader, |e| e["task"] == "render" && e["queued"] == true);
    let newer = get("/api/render.png?floors=31");
    read_events(&mut reader, |e| e["task"] == "render" && e["queued"] == true);
    // A new gallery request cancels the running one at its next batch.
    let replacing = post(r#"{"parent": 0, "around": 0, "samples": 12}"#);

    let seen = read_events(&mut reader, |e| e["ready"] == 1);
    let cancelled = seen.iter().position(|e| e["request"] == 1 && e["cancelled"] == true);
    let started = seen.iter().position(|e| e["request"] == 2 && e["stage"] == "best view");
    assert!(cancelled.is_some() && cancelled < started, "request 1 ends cancelled before 2 starts: {seen:?}");
    assert!(seen.iter().any(|e| e["request"] == 2 && e["stage"] == "thumbnails"), "{seen:?}");
    assert!(seen.iter().any(|e| e["request"] == 2 && e["done"].as_u64().is_some_and(|d| d > 0)), "{seen:?}");
    assert_error(&replaced.join().expect("replaced gallery"), 409, "the replaced gallery");
    assert_error(&older.join().expect("older render"), 409, "the replaced render");
    assert_eq!(newer.join().expect("newer render").image().width(), 256);
    let created = replacing.join().expect("replacing gallery");
    assert_eq!(created.status, 201, "{}", created.text());
    assert_eq!((created.json()["id"].clone(), created.json()["samples"].clone()), (json!(1), json!(13)));
    // The engine works on after the cancellation (and the validation layer saw nothing).
    assert_eq!(server.get("/api/galleries/1/samples/5.png?size=32").image().width(), 32);
    server.stop();
}

#[test]
fn a_variant_folder_is_explored_but_not_resampled() {
    let dir = tempfile::tempdir().expect("tempdir");
    let rules = thumbgal::grammar::RuleSet::load(Path::new(&petronas())).expect("rules");
    for (i, floors) in [20.0, 50.0, 80.0].into_iter().enumerate() {
        let mut values = rules.default_values();
        values.insert("floors".into(), thumbgal::grammar::Value::Num(floors));
        let model = rules
            .derive(&values, thumbgal::grammar::StartShape::RectL, 0, &thumbgal::grammar::Limits::default())
            .expect("derive");
        let extras = json!({"params": {"floors": floors}});
        thumbgal::model::gltf::write_glb(&model, &extras, &dir.path().join(format!("v{i}.glb"))).expect("glb");
    }
    let server = Server::start(&dir.path().display().to_string(), &[]);
    let record = server.record(0);
    assert_eq!(record["samples"], json!(3));
    assert_eq!(record["sample_params"][2]["params"]["floors"], json!("80.0"));
    assert_eq!(server.get("/api/galleries/0/samples/2.glb").status, 200);
    assert_eq!(server.get("/api/galleries/0/samples/2.png?size=32").image().width(), 32);
    assert_error(&server.post(r#"{"parent": 0, "around": 1}"#), 400, "resampling variants");
    assert_error(&server.get("/api/render.png?floors=30"), 400, "rendering parameters of variants");
    server.stop();
}

#[test]
fn the_app_in_headless_chromium() {
    let server = Server::start(&petronas(), &["--samples", "40"]);
    let dir = tempfile::tempdir().expect("tempdir");
    let limit = Duration::from_secs(60);

    // Opened as soon as the server listens, maybe before the first gallery is ready: the page
    // shows it when it is.
    let mut page = devtools::Devtools::start(&dir.path().join("profile"), 1400, 1000);
    page.navigate(&server.url("/"));
    let all_loaded = "(() => { const t = [...document.querySelectorAll('img.thumb')]; \
                      return t.length > 0 && t.every(i => i.complete && i.naturalWidth > 0); })()";
    page.wait_for(all_loaded, "gallery 0's thumbnails load", limit);
    let first = server.record(0);
    let ring = first["layout"]["ring"].as_array().expect("ring").len();
    let shown = page.eval("document.querySelectorAll('img.thumb').length").as_u64().expect("count") as usize;
    page.wait_for(
        "(() => { const p = document.getElementById('influence-plot'); \
          return !document.getElementById('influence').hidden && p.complete && p.naturalWidth > 300; })()",
        "the parameter influence plot loads",
        limit,
    );
    assert!(shown > ring + 1, "the ring ({ring} + the centre) and the cluster rows are shown: {shown} thumbnails");

    // Click the first ring representative: the panel shows its parameters at their precision.
    let representative = first["layout"]["ring"][0]["sample"].as_u64().expect("ring sample") as usize;
    page.eval(&format!("document.querySelector('#ring img[data-sample=\"{representative}\"]').click()"));
    page.wait_for(
        &format!("document.getElementById('sel-title').textContent.startsWith('Sample {representative} ')"),
        "the panel shows the clicked sample",
        limit,
    );
    let shown = page.eval(
        "Object.fromEntries([...document.querySelectorAll('#sel-params tr')].map(r => [r.dataset.name, r.cells[1].textContent]))",
    );
    let params = &first["sample_params"][representative]["params"];
    let space: Value = serde_json::from_str(
        &String::from_utf8(
            Command::new(env!("CARGO_BIN_EXE_thumbgal"))
                .args(["derive", &petronas(), "--list-params", "--json"])
                .output()
                .expect("list params")
                .stdout,
        )
        .expect("utf-8"),
    )
    .expect("parameter space");
    for p in space["params"].as_array().expect("params") {
        let name = p["name"].as_str().expect("name");
        let expected = match (p["kind"].as_str(), p["min"].as_f64(), p["max"].as_f64()) {
            (Some(kind @ ("number" | "integer")), Some(min), Some(max)) => {
                let value = params[name].as_f64().expect("numeric value");
                format!("{value:.*}", range_decimals(min, max, kind == "integer"))
            }
            _ => params[name].as_str().map_or_else(|| params[name].to_string(), str::to_owned),
        };
        assert_eq!(shown[name], json!(expected), "{name} in the panel");
    }
    assert_eq!(
        page.eval("document.getElementById('glb').getAttribute('href')"),
        json!(format!("/api/galleries/0/samples/{representative}.glb"))
    );
    page.wait_for(
        "document.getElementById('turntable').complete && document.getElementById('turntable').naturalWidth === 256",
        "the selected sample's view loads",
        limit,
    );

    // Brushing an axis of the parallel coordinates dims the thumbnails outside it.
    page.eval(
        "(() => { const hit = document.querySelector('#parcoords .axis rect.hit'); const b = hit.getBoundingClientRect(); \
          const at = (type, y) => (type === 'mousedown' ? hit : window).dispatchEvent(new MouseEvent(type, {bubbles: true, clientX: b.x + 5, clientY: y})); \
          at('mousedown', b.y + 2); at('mousemove', b.y + b.height * 0.4); at('mouseup', b.y + b.height * 0.4); })()",
    );
    let kept = page.eval("Number(document.getElementById('filter-count').dataset.kept)").as_u64().expect("kept");
    assert!(kept < 41, "the brush keeps fewer than all samples ({kept})");
    assert!(page.eval("document.querySelectorAll('img.thumb.dim').length > 0") == json!(true), "dimmed thumbnails");
    page.eval("document.querySelector('#parcoords .axis rect.hit').dispatchEvent(new MouseEvent('dblclick', {bubbles: true}))");
    assert_eq!(page.eval("document.querySelectorAll('img.thumb.dim').length"), json!(0));

    // More like this: a new gallery around the representative, its thumbnails load, and the
    // URL and the breadcrumbs name it.
    page.eval("document.getElementById('spread').value = '0.15'; document.getElementById('more-samples').value = '20'");
    page.eval("document.getElementById('more').click()");
    page.wait_for("location.search.startsWith('?g=1')", "the URL names the new gallery", limit);
    page.wait_for(all_loaded, "the new gallery's thumbnails load", limit);
    assert_eq!(page.eval("document.querySelectorAll('#crumbs a').length"), json!(2));
    let near = server.record(1);
    assert_eq!((near["parent"].clone(), near["around"].clone()), (json!(0), json!(representative)));
    assert_eq!(near["spread"], json!(0.15));
    assert_eq!(near["samples"], json!(21));

    // Move a slider: the live render shows the new setting.
    page.wait_for("document.getElementById('live').dataset.state === 'ready'", "the live render", limit);
    let before = page.eval("document.getElementById('live').src");
    page.eval(
        "(() => { const s = document.querySelector('#sliders input[data-param=\"floors\"]'); \
          s.value = String(Number(s.value) >= 50 ? 21 : 79); s.dispatchEvent(new Event('input')); })()",
    );
    page.wait_for(
        &format!("document.getElementById('live').src !== {before} && document.getElementById('live').dataset.state === 'ready'"),
        "a new live render after moving a slider",
        limit,
    );
    assert!(page.eval("document.getElementById('live').src").as_str().is_some_and(|s| s.contains("floors=")));

    // The breadcrumb back to gallery 0 reopens it.
    page.eval("document.querySelector('#crumbs a[data-gallery=\"0\"]').click()");
    page.wait_for("location.search.startsWith('?g=0')", "back to gallery 0", limit);
    page.wait_for(all_loaded, "gallery 0's thumbnails again", limit);
    page.eval(&format!("document.querySelector('#ring img[data-sample=\"{representative}\"]').click()"));

    // Kept under the target folder so that a person can look at what the browser showed.
    let shot = page.screenshot();
    let image = image::load_from_memory(&shot).expect("screenshot PNG").to_rgba8();
    assert_eq!(image.dimensions(), (1400, 1000));
    let white = image.pixels().filter(|p| p.0[..3] == [255, 255, 255] || p.0[..3] == [250, 250, 250]).count();
    assert!(white < image.pixels().count() * 97 / 100, "the screenshot is blank");
    fs::write(Path::new(env!("CARGO_TARGET_TMPDIR")).join("explorer-screenshot.png"), shot).expect("screenshot");
    drop(page);
    server.stop();
}

/// What a browser sends with a request that another site's page made.
fn from_another_site(request: ureq::Request) -> ureq::Request {
    request.set("Origin", "https://evil.example").set("Sec-Fetch-Site", "cross-site")
}

#[test]
fn requests_from_other_sites_are_refused_and_bodies_must_be_json() {
    let server = Server::start(&petronas(), &["--samples", "6"]);
    let body = r#"{"parent": 0, "around": 1, "samples": 4}"#;
    let post = || ureq::post(&server.url("/api/galleries"));
    // The "simple" request any page can send without asking: text/plain, another Origin.
    let simple = send(from_another_site(post().set("Content-Type", "text/plain")), Some(body));
    assert_error(&simple, 403, "a cross-site text/plain POST");
    assert_error(
        &send(from_another_site(post().set("Content-Type", "application/json")), Some(body)),
        403,
        "cross-site JSON",
    );
    let origin_only = post().set("Content-Type", "application/json").set("Origin", "http://localhost:9999");
    assert_error(&send(origin_only, Some(body)), 403, "another origin on this machine");
    assert_error(
        &send(post().set("Content-Type", "application/json").set("Origin", "null"), Some(body)),
        403,
        "Origin null",
    );
    let same_site = post().set("Content-Type", "application/json").set("Sec-Fetch-Site", "same-site");
    assert_error(&send(same_site, Some(body)), 403, "a same-site page (another port)");
    for content_type in ["text/plain", "application/x-www-form-urlencoded", "multipart/form-data; boundary=x"] {
        assert_error(&send(post().set("Content-Type", content_type), Some(body)), 415, content_type);
    }
    assert_error(&send(post(), Some(body)), 415, "no Content-Type");
    assert_error(
        &send(from_another_site(ureq::get(&server.url("/api/render.png?floors=30"))), None),
        403,
        "a cross-site render",
    );
    assert_error(&server.get("/api/galleries/1"), 404, "no refused request made a gallery");

    // The page may be opened from a link anywhere; its own requests and curl's pass.
    let page = send(ureq::get(&server.url("/")).set("Sec-Fetch-Site", "cross-site"), None);
    assert_eq!(page.status, 200, "{}", page.text());
    let own = post()
        .set("Content-Type", "application/json; charset=utf-8")
        .set("Origin", &server.base)
        .set("Sec-Fetch-Site", "same-origin");
    let created = send(own, Some(body));
    assert_eq!(created.status, 201, "the app's own POST: {}", created.text());
    let localhost = format!("http://localhost:{}", server.port);
    let by_name = post()
        .set("Host", &format!("localhost:{}", server.port))
        .set("Origin", &localhost)
        .set("Content-Type", "application/json");
    assert_eq!(send(by_name, Some(body)).status, 201, "the page opened as localhost");
    assert_eq!(server.post(body).status, 201, "no Origin (curl)");
    server.stop();
}

/// Waits (up to a minute, far beyond the shortened timeouts) for the server to close `stream`;
/// returns what it sent before closing.
fn read_until_closed(mut stream: std::net::TcpStream, what: &str) -> String {
    stream.set_read_timeout(Some(Duration::from_secs(60))).expect("read timeout");
    let mut received = Vec::new();
    match std::io::Read::read_to_end(&mut stream, &mut received) {
        Ok(_) => {}
        Err(e) if e.kind() == std::io::ErrorKind::ConnectionReset => {}
        Err(e) => panic!("{what}: the server kept the connection open ({e}); received {received:?}"),
    }
    String::from_utf8_lossy(&received).into_owned()
}

#[test]
fn half_sent_requests_are_closed_and_do_not_block_others() {
    let knobs = [("THUMBGAL_EXPLORE_HEADER_TIMEOUT_MS", "300"), ("THUMBGAL_EXPLORE_BODY_TIMEOUT_MS", "300")];
    let server = Server::start_with(&petronas(), &["--samples", "4"], &knobs);
    let address = format!("127.0.0.1:{}", server.port);
    let connect = || std::net::TcpStream::connect(&address).expect("connect");

    let mut header = connect();
    std::io::Write::write_all(&mut header, format!("GET / HTTP/1.1\r\nHost: {address}\r\n").as_bytes()).expect("send");
    read_until_closed(header, "a header that never ends");

    let mut body = connect();
    let head = format!(
        "POST /api/galleries HTTP/1.1\r\nHost: {address}\r\nContent-Type: application/json\r\nContent-Length: 100\r\n\r\n{{\"parent\""
    );
    std::io::Write::write_all(&mut body, head.as_bytes()).expect("send");
    let answer = read_until_closed(body, "a body that never ends");
    assert!(answer.starts_with("HTTP/1.1 408"), "{answer}");
    assert!(answer.contains("\"error\""), "{answer}");

    // More half-sent requests than the connection cap: each is closed in turn and a whole
    // request after them is answered.
    let idle: Vec<_> = (0..300)
        .map(|_| {
            let mut stream = connect();
            std::io::Write::write_all(&mut stream, b"GET / HTTP/1.1\r\n").expect("send");
            stream
        })
        .collect();
    assert_eq!(server.get("/api/galleries/0").status, 200);
    drop(idle);
    server.stop();
}

#[test]
fn a_gpu_timeout_fails_its_request_and_the_engine_serves_the_next() {
    let server = Server::start_with(&petronas(), &["--samples", "6"], &[("THUMBGAL_EXPLORE_FORCED_TIMEOUTS", "1")]);
    // A large render (1024 px, 3072² samples) cannot be done in no time: its wait times out and
    // leaves the batch in flight.
    let failed = server.get("/api/render.png?size=1024&floors=30");
    assert_error(&failed, 500, "the render whose wait timed out");
    assert!(failed.text().contains("did not finish"), "{}", failed.text());
    assert_eq!(server.get("/api/render.png?size=64&floors=31").image().width(), 64, "the next render");
    assert_eq!(server.get("/api/galleries/0/samples/2.png?size=48").image().width(), 48, "a thumbnail");
    assert_eq!(server.post(r#"{"parent": 0, "around": 1, "samples": 4}"#).status, 201, "a gallery");
    server.stop();
}

#[test]
fn rule_strings_cannot_break_out_of_the_page_config() {
    let dir = tempfile::tempdir().expect("tempdir");
    let hostile = "<!--<script> </script> & \u{2028}\u{2029} >";
    let rules = fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("rules/roofs.cga")).expect("roofs.cga");
    let rules = rules.replace(
        "const pitch = 30",
        &format!("@Range(\"plain\", \"{hostile}\")\nattr label = \"{hostile}\"\n\nconst pitch = 30"),
    );
    let path = dir.path().join("hostile.cga");
    fs::write(&path, rules).expect("write rules");
    let server = Server::start(&path.display().to_string(), &["--samples", "4"]);
    let html = server.get("/").text();
    let open = "<script id=\"config\" type=\"application/json\">";
    let start = html.find(open).expect("the config script") + open.len();
    // An HTML parser ends a script element at its first `</script`, and `<!--` before a
    // `<script` inside it would make it skip that end: the config must hold no `<` at all.
    let end = start + html[start..].find("</script").expect("the end of the config script");
    let embedded = &html[start..end];
    assert!(!embedded.contains('<') && !embedded.contains('>') && !embedded.contains('&'), "{embedded}");
    assert!(!embedded.contains('\u{2028}') && !embedded.contains('\u{2029}'), "{embedded:?}");
    let config: Value = serde_json::from_str(embedded).expect("the embedded config is JSON");
    let label = config["space"]["params"]
        .as_array()
        .expect("params")
        .iter()
        .find(|p| p["name"] == "label")
        .expect("the label parameter")
        .clone();
    assert_eq!(label["values"], json!(["plain", hostile]));
    assert_eq!(label["default"], json!(hostile));
    assert!(html[end..].contains("src=\"/app.js\""), "the rest of the page follows the config");
    server.stop();
}

#[test]
fn downloads_are_derived_one_at_a_time_and_cached_and_galleries_hold_no_images() {
    let server = Server::start(&petronas(), &["--samples", "8"]);
    let agent = ureq::AgentBuilder::new().timeout_read(Duration::from_secs(120)).build();
    let stream = agent.get(&server.url("/api/events")).call().expect("events");
    let mut reader = BufReader::new(stream.into_reader());
    read_events(&mut reader, |e| e["task"] == "connected");
    let download = |sample: usize| {
        let url = server.url(&format!("/api/galleries/0/samples/{sample}.glb"));
        std::thread::spawn(move || send(ureq::get(&url), None))
    };

    // Six downloads of one sample at once: one derivation, six identical answers.
    let same: Vec<_> = (0..6).map(|_| download(3)).collect();
    let answers: Vec<Answer> = same.into_iter().map(|t| t.join().expect("download")).collect();
    assert!(answers.iter().all(|a| a.status == 200 && a.body == answers[0].body), "six identical models");
    // Six different samples at once: each derived, never two at the same time.
    let different: Vec<_> = (1..7).filter(|&s| s != 3).chain([7]).map(download).collect();
    for answer in different {
        assert_eq!(answer.join().expect("download").status, 200);
    }
    let seen = read_events(&mut reader, |e| e["task"] == "model" && e["sample"] == 7);
    let models: Vec<&Value> = seen.iter().filter(|e| e["task"] == "model").collect();
    assert_eq!(models.iter().filter(|e| e["sample"] == 3).count(), 1, "sample 3 derived once: {models:?}");
    assert!(models.iter().all(|e| e["deriving"] == 1), "one derivation at a time: {models:?}");

    // A kept gallery holds its records, not its run's images and models: a gallery of 9
    // samples holds tens of kilobytes (its run's images and models are megabytes).
    assert_eq!(server.post(r#"{"parent": 0, "around": 1, "samples": 8}"#).status, 201);
    let ready = read_events(&mut reader, |e| e["ready"] == 1).pop().expect("ready");
    let held = &ready["held_bytes"];
    let galleries = held["galleries"].as_u64().expect("gallery bytes");
    assert!(galleries > 0 && galleries < 256 * 1024, "two galleries hold {galleries} bytes");
    assert!(held["pngs"].as_u64().is_some_and(|b| b > 0) && held["models"].as_u64().is_some_and(|b| b > 0), "{held}");
    server.stop();
}

/// A rule set whose default model derives nothing: the explorer does not start (exit 2, as
/// `thumbgal gallery` fails), rather than serving galleries whose models cannot be shown.
#[test]
fn a_rule_set_without_faces_is_refused_at_start() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("empty.cga");
    fs::write(&path, "@Range(1, 5)\nattr h = 2\n\n@StartShape(RectM)\n@StartRule\nLot --> NIL\n").expect("rules");
    let output = Command::new(env!("CARGO_BIN_EXE_thumbgal"))
        .arg("explore")
        .arg(&path)
        .args(FAST)
        .args(["--samples", "4"])
        .stdin(Stdio::null())
        .output()
        .expect("run thumbgal explore");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("no faces") && stderr.contains("empty.cga"), "{stderr}");
    assert!(output.stdout.is_empty(), "it never listened: {}", String::from_utf8_lossy(&output.stdout));
}
