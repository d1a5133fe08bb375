//! A page of headless Chromium driven over the DevTools protocol (JSON over a WebSocket), for
//! tests that click, type and wait. Needs `browser.rs` beside it as the test's `browser` module.

use std::io::{BufRead, BufReader};
use std::net::TcpStream;
use std::path::Path;
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};

use base64::Engine as _;
use serde_json::{json, Value};
use tungstenite::stream::MaybeTlsStream;
use tungstenite::{Message, WebSocket};

use crate::browser::{headless, CHROMIUM};

/// One page of a headless Chromium driven over the DevTools protocol.
pub struct Devtools {
    child: Child,
    socket: WebSocket<MaybeTlsStream<TcpStream>>,
    next_id: u64,
}

impl Devtools {
    /// Starts Chromium with a `width`×`height` window on `about:blank` and attaches to its page.
    pub fn start(profile: &Path, width: u32, height: u32) -> Devtools {
        let mut child = headless(profile)
            .args(["--remote-debugging-port=0", &format!("--window-size={width},{height}"), "about:blank"])
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {CHROMIUM}: {e}"));
        let stderr = child.stderr.take().expect("piped stderr");
        let mut lines = BufReader::new(stderr).lines();
        let browser_url = loop {
            match lines.next() {
                Some(Ok(line)) if line.starts_with("DevTools listening on ") => {
                    break line["DevTools listening on ".len()..].trim().to_owned()
                }
                Some(Ok(_)) => continue,
                other => {
                    let _ = child.kill();
                    panic!("chromium ended before it announced its DevTools port: {other:?}")
                }
            }
        };
        // The rest of the log is not needed, but the pipe must not fill up.
        std::thread::spawn(move || lines.for_each(drop));
        let port = browser_url
            .trim_start_matches("ws://")
            .split('/')
            .next()
            .and_then(|hostport| hostport.rsplit(':').next())
            .expect("DevTools port")
            .to_owned();
        let targets: Value = ureq::get(&format!("http://127.0.0.1:{port}/json/list"))
            .call()
            .expect("DevTools target list")
            .into_json()
            .expect("target list JSON");
        let page = targets
            .as_array()
            .and_then(|t| t.iter().find(|t| t["type"] == "page"))
            .and_then(|t| t["webSocketDebuggerUrl"].as_str())
            .expect("a page target")
            .to_owned();
        let (socket, _) = tungstenite::connect(page.as_str()).expect("DevTools WebSocket");
        let mut page = Devtools { child, socket, next_id: 0 };
        // The window size includes the browser's frame: fix the page's own size.
        page.call(
            "Emulation.setDeviceMetricsOverride",
            json!({"width": width, "height": height, "deviceScaleFactor": 1, "mobile": false}),
        );
        page
    }

    /// Sends one command and returns its result (events in between are skipped).
    pub fn call(&mut self, method: &str, params: Value) -> Value {
        self.next_id += 1;
        let id = self.next_id;
        let message = json!({"id": id, "method": method, "params": params}).to_string();
        self.socket.send(Message::text(message)).expect("send DevTools command");
        loop {
            let text = match self.socket.read().expect("DevTools answer") {
                Message::Text(t) => t.to_string(),
                _ => continue,
            };
            let answer: Value = serde_json::from_str(&text).expect("DevTools JSON");
            if answer["id"] == id {
                assert!(answer.get("error").is_none(), "{method} failed: {answer}");
                return answer["result"].clone();
            }
        }
    }

    pub fn navigate(&mut self, url: &str) {
        self.call("Page.navigate", json!({"url": url}));
    }

    /// Evaluates `expression` in the page (promises awaited) and returns its value.
    pub fn eval(&mut self, expression: &str) -> Value {
        let result = self
            .call("Runtime.evaluate", json!({"expression": expression, "awaitPromise": true, "returnByValue": true}));
        assert!(result.get("exceptionDetails").is_none(), "`{expression}` threw: {result}");
        result["result"]["value"].clone()
    }

    /// Polls `expression` until it is true; fails with `what` after `limit`.
    pub fn wait_for(&mut self, expression: &str, what: &str, limit: Duration) {
        let start = Instant::now();
        while self.eval(expression) != json!(true) {
            assert!(start.elapsed() < limit, "{what}: not within {limit:?} (`{expression}`)");
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    /// A PNG screenshot of the page.
    pub fn screenshot(&mut self) -> Vec<u8> {
        let result = self.call("Page.captureScreenshot", json!({"format": "png"}));
        let data = result["data"].as_str().expect("screenshot data");
        base64::engine::general_purpose::STANDARD.decode(data).expect("screenshot base64")
    }
}

impl Drop for Devtools {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}
