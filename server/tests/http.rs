//! REST through `router().oneshot()` and the WebSocket through a real socket on 127.0.0.1:0,
//! against a running control loop with the simulated robot and a label-level participant.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod support;

#[path = "http/access.rs"]
mod access;
#[path = "http/control.rs"]
mod control;
#[path = "http/live.rs"]
mod live;
#[path = "http/openapi.rs"]
mod openapi;

use std::time::Duration;

use axum::http::StatusCode;
use support::{Rig, TOKEN, call_with};

static RIGS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);

fn rig() -> Rig {
    rig_with("")
}

fn rig_with(overlay: &str) -> Rig {
    let text = format!("[sources]\nparticipant = \"label\"\n{overlay}");
    // Sessions record into a fresh temporary folder, never into the source tree.
    let dir = std::env::temp_dir().join(format!(
        "softbci-http-{}-{}",
        std::process::id(),
        RIGS.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
    ));
    Rig::start(dir, &text)
}

async fn call(
    rig: &Rig,
    method: &str,
    path: &str,
    token: Option<&str>,
    body: Option<&str>,
) -> (StatusCode, serde_json::Value) {
    let auth = token.map(|t| format!("Bearer {t}"));
    let headers: Vec<(&str, &str)> = auth.iter().map(|a| ("authorization", a.as_str())).collect();
    call_with(rig, method, path, &headers, body).await
}

/// A POST with the operator token and a JSON body.
async fn post(rig: &Rig, path: &str, body: &str) -> (StatusCode, serde_json::Value) {
    call(rig, "POST", path, Some(TOKEN), Some(body)).await
}

/// A PUT with the operator token and a JSON body.
async fn put(rig: &Rig, path: &str, body: &str) -> (StatusCode, serde_json::Value) {
    call(rig, "PUT", path, Some(TOKEN), Some(body)).await
}

/// Waits (5 s at most) until the published state satisfies `f`; returns it.
async fn state_where(
    rig: &Rig,
    what: &str,
    f: impl Fn(&serde_json::Value) -> bool,
) -> serde_json::Value {
    let deadline = std::time::Instant::now() + Duration::from_secs(5);
    loop {
        let (_, st) = call(rig, "GET", "/api/state", None, None).await;
        if f(&st) {
            return st;
        }
        assert!(std::time::Instant::now() < deadline, "never {what}: {st}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}
