//! The server tests' kit (`mod support;`): the in-process console the REST and session tests
//! drive (a control loop with the router's state on a recordings folder of its own, requests
//! through `router().oneshot()`), and the report of a `softbci experiment` run.

// Each test binary uses part of the kit.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

use axum::body::Body;
use axum::http::{Request, StatusCode};
use http_body_util::BodyExt;
use softbci_server::config::Config;
use softbci_server::http::{AppState, router};
use tokio_util::sync::CancellationToken;
use tower::ServiceExt;

/// The operator token every rig accepts.
pub const TOKEN: &str = "test-token-0123456789";

/// A running console: the loop thread and the state the router serves.
pub struct Rig {
    pub state: AppState,
    pub shutdown: CancellationToken,
    thread: Option<std::thread::JoinHandle<()>>,
    /// The recordings folder, removed on drop.
    pub dir: PathBuf,
    /// Leave the recordings folder when dropped (a restart on the same folder follows).
    keep: bool,
}

impl Drop for Rig {
    fn drop(&mut self) {
        self.shutdown.cancel();
        if let Some(t) = self.thread.take() {
            t.join().unwrap();
        }
        if !self.keep {
            let _ = std::fs::remove_dir_all(&self.dir);
        }
    }
}

impl Rig {
    /// Starts a console with the defaults and `overlay` (TOML), recording into `dir`.
    pub fn start(dir: PathBuf, overlay: &str) -> Rig {
        let cfg = Config::from_layers(Some((overlay, "test.toml"))).unwrap();
        let mut settings = cfg.validate().unwrap();
        settings.recordings = dir.clone();
        let shutdown = CancellationToken::new();
        let (live, thread) = softbci_server::startup::start(&settings, shutdown.clone()).unwrap();
        Rig {
            state: AppState {
                token: TOKEN.into(),
                live,
                trainings: Default::default(),
                origins: std::sync::Arc::new(settings.origins.clone()),
                studies: softbci_server::study::StudyStore::for_settings(&settings),
            },
            shutdown,
            thread: Some(thread),
            dir,
            keep: false,
        }
    }

    /// Stops this console and starts a new one on the same recordings folder.
    pub fn restart(mut self, overlay: &str) -> Rig {
        self.keep = true;
        let dir = self.dir.clone();
        drop(self);
        Rig::start(dir, overlay)
    }
}

/// One request with arbitrary headers (`Host`, `Origin`, `Authorization`, …): status and the
/// body as JSON (`Null` if it is not JSON).
pub async fn call_with(
    rig: &Rig,
    method: &str,
    path: &str,
    headers: &[(&str, &str)],
    body: Option<&str>,
) -> (StatusCode, serde_json::Value) {
    let mut req = Request::builder().method(method).uri(path);
    for (k, v) in headers {
        req = req.header(*k, *v);
    }
    if body.is_some() {
        req = req.header("content-type", "application/json");
    }
    let req = req
        .body(body.map_or_else(Body::empty, |b| Body::from(b.to_owned())))
        .unwrap();
    let resp = router(rig.state.clone()).oneshot(req).await.unwrap();
    let status = resp.status();
    let bytes = resp.into_body().collect().await.unwrap().to_bytes();
    let json = serde_json::from_slice(&bytes).unwrap_or(serde_json::Value::Null);
    (status, json)
}

/// GET of a page: status, content type, body.
pub async fn get_page(rig: &Rig, path: &str) -> (StatusCode, String, String) {
    let req = Request::builder().uri(path).body(Body::empty()).unwrap();
    let resp = router(rig.state.clone()).oneshot(req).await.unwrap();
    let status = resp.status();
    let ctype = resp
        .headers()
        .get("content-type")
        .map(|v| v.to_str().unwrap().to_owned())
        .unwrap_or_default();
    let bytes = resp.into_body().collect().await.unwrap().to_bytes();
    (status, ctype, String::from_utf8(bytes.to_vec()).unwrap())
}

/// `report.json` of `softbci <args> --out <out>` (a `softbci experiment` run); panics with the
/// run's stderr if it failed.
pub fn experiment_report(args: &[&str], out: &Path) -> serde_json::Value {
    let run = std::process::Command::new(env!("CARGO_BIN_EXE_softbci"))
        .args(args)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    serde_json::from_slice(&std::fs::read(out.join("report.json")).unwrap()).unwrap()
}
