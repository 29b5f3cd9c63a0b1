//! A headless Chromium driven over the Chrome DevTools Protocol (a WebSocket): opens a page,
//! gathers its console errors and uncaught exceptions, evaluates an expression in it and takes
//! a screenshot. Chromium is a Debian package (`chromium`); `.ci/run` installs it when missing.

use crate::ChildGuard;
use serde_json::{json, Value};
use std::io::{BufRead, BufReader};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::mpsc;
use std::time::{Duration, Instant};
use tungstenite::stream::MaybeTlsStream;
use tungstenite::{Message, WebSocket};

/// Where Chromium is: `$SHOAL_CHROMIUM`, else the first of `chromium`, `chromium-browser`,
/// `google-chrome` on the PATH; a test that needs it fails naming what to install.
pub fn chromium() -> PathBuf {
    if let Some(p) = std::env::var_os("SHOAL_CHROMIUM") {
        return PathBuf::from(p);
    }
    let path = std::env::var_os("PATH").unwrap_or_default();
    for name in ["chromium", "chromium-browser", "google-chrome"] {
        for dir in std::env::split_paths(&path) {
            let p = dir.join(name);
            if p.is_file() {
                return p;
            }
        }
    }
    panic!(
        "this test opens the report in headless Chromium, which is not installed: \
         apt-get install chromium (.ci/run installs it), or set SHOAL_CHROMIUM"
    );
}

/// What a page did while it loaded.
#[derive(Debug)]
pub struct PageVisit {
    /// Console messages of level error, uncaught exceptions, failed loads (as text).
    pub errors: Vec<String>,
    /// The value of the expression evaluated after the load.
    pub value: Value,
    /// A PNG of the whole page.
    pub screenshot_png: Vec<u8>,
}

/// A running headless Chromium (killed with its whole process group on drop).
pub struct Browser {
    _child: ChildGuard,
    _profile: tempfile::TempDir,
    ws: WebSocket<MaybeTlsStream<TcpStream>>,
    next_id: u64,
    /// Events received while waiting for replies, with their session.
    events: Vec<Value>,
}

const DEADLINE: Duration = Duration::from_secs(60);

impl Browser {
    /// Starts Chromium and connects to it.
    pub fn start() -> Self {
        let profile = tempfile::tempdir().expect("a profile directory");
        let mut cmd = Command::new(chromium());
        cmd.args([
            "--headless=new",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-dev-shm-usage",
            "--no-first-run",
            "--no-default-browser-check",
            "--remote-debugging-address=127.0.0.1",
            "--remote-debugging-port=0",
        ])
        .arg(format!("--user-data-dir={}", profile.path().display()))
        .arg("about:blank");
        let mut child = ChildGuard::spawn(&mut cmd);
        let stderr = child.take_stderr();
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                if let Some(at) = line.find("ws://") {
                    let _ = tx.send(line[at..].trim().to_owned());
                }
            }
        });
        let url = rx
            .recv_timeout(DEADLINE)
            .expect("Chromium did not print its DevTools address within 60 s");
        let (ws, _) = tungstenite::connect(url.as_str()).expect("connecting to Chromium");
        if let MaybeTlsStream::Plain(s) = ws.get_ref() {
            s.set_read_timeout(Some(Duration::from_millis(200)))
                .expect("a read timeout");
        }
        Self {
            _child: child,
            _profile: profile,
            ws,
            next_id: 0,
            events: Vec::new(),
        }
    }

    /// Sends `method` (to `session`, or the browser) and waits for its result.
    fn call(&mut self, session: Option<&str>, method: &str, params: Value) -> Value {
        self.next_id += 1;
        let id = self.next_id;
        let mut msg = json!({"id": id, "method": method, "params": params});
        if let Some(s) = session {
            msg["sessionId"] = json!(s);
        }
        self.ws
            .send(Message::text(msg.to_string()))
            .unwrap_or_else(|e| panic!("sending {method}: {e}"));
        let start = Instant::now();
        loop {
            assert!(
                start.elapsed() < DEADLINE,
                "{method}: no answer within 60 s"
            );
            let Some(v) = self.read() else { continue };
            if v.get("id").and_then(Value::as_u64) == Some(id) {
                if let Some(e) = v.get("error") {
                    panic!("{method}: {e}");
                }
                return v["result"].clone();
            }
            self.events.push(v);
        }
    }

    /// The next message, or None after a read timeout.
    fn read(&mut self) -> Option<Value> {
        match self.ws.read() {
            Ok(Message::Text(t)) => Some(serde_json::from_str(t.as_str()).expect("CDP JSON")),
            Ok(_) => None,
            Err(tungstenite::Error::Io(e))
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                None
            }
            Err(e) => panic!("reading from Chromium: {e}"),
        }
    }

    /// Waits for the event `method` of `session`.
    fn wait_event(&mut self, session: &str, method: &str) {
        let start = Instant::now();
        let is = |v: &Value| {
            v["method"] == method && v.get("sessionId").and_then(Value::as_str) == Some(session)
        };
        if self.events.iter().any(is) {
            return;
        }
        loop {
            assert!(start.elapsed() < DEADLINE, "no {method} within 60 s");
            if let Some(v) = self.read() {
                let done = is(&v);
                self.events.push(v);
                if done {
                    return;
                }
            }
        }
    }

    /// Opens `file` in a new tab at `width` pixels, waits for its load, evaluates `expression`
    /// (its value returned as JSON) and screenshots the whole page.
    pub fn visit(&mut self, file: &Path, width: u32, expression: &str) -> PageVisit {
        let url = format!(
            "file://{}",
            file.canonicalize().expect("the page exists").display()
        );
        let target = self.call(None, "Target.createTarget", json!({"url": "about:blank"}));
        let target_id = target["targetId"].as_str().expect("a target id").to_owned();
        let attached = self.call(
            None,
            "Target.attachToTarget",
            json!({"targetId": target_id, "flatten": true}),
        );
        let session = attached["sessionId"]
            .as_str()
            .expect("a session id")
            .to_owned();
        let s = Some(session.as_str());
        for domain in ["Page.enable", "Runtime.enable", "Log.enable"] {
            self.call(s, domain, json!({}));
        }
        self.call(
            s,
            "Emulation.setDeviceMetricsOverride",
            json!({"width": width, "height": 900, "deviceScaleFactor": 1, "mobile": false}),
        );
        self.events.clear();
        self.call(s, "Page.navigate", json!({"url": url}));
        self.wait_event(&session, "Page.loadEventFired");
        let value = self.call(
            s,
            "Runtime.evaluate",
            json!({"expression": expression, "returnByValue": true}),
        );
        if let Some(e) = value.get("exceptionDetails") {
            panic!("evaluating the check: {e}");
        }
        let shot = self.call(
            s,
            "Page.captureScreenshot",
            json!({"format": "png", "captureBeyondViewport": true}),
        );
        let screenshot_png = base64::Engine::decode(
            &base64::engine::general_purpose::STANDARD,
            shot["data"].as_str().expect("screenshot data"),
        )
        .expect("base64 PNG");
        let errors = self
            .events
            .iter()
            .filter(|v| v.get("sessionId").and_then(Value::as_str) == Some(session.as_str()))
            .filter_map(|v| {
                let p = &v["params"];
                match v["method"].as_str()? {
                    "Runtime.exceptionThrown" => {
                        Some(format!("exception: {}", p["exceptionDetails"]))
                    }
                    "Runtime.consoleAPICalled" if p["type"] == "error" => {
                        Some(format!("console.error: {}", p["args"]))
                    }
                    "Log.entryAdded" if p["entry"]["level"] == "error" => {
                        Some(format!("log: {}", p["entry"]["text"]))
                    }
                    _ => None,
                }
            })
            .collect();
        PageVisit {
            errors,
            value: value["result"]["value"].clone(),
            screenshot_png,
        }
    }
}
