//! Sessions end to end on a sped-up live loop: record calibrations with the signal-level
//! simulated participant, train from the recordings, accept the model, run free control, and
//! replay the recording with identical labels.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod support;

#[path = "sessions/recordings.rs"]
mod recordings;
#[path = "sessions/reports.rs"]
mod reports;
#[path = "sessions/studies.rs"]
mod studies;

use std::time::{Duration, Instant};

use axum::http::StatusCode;
use support::{Rig, TOKEN, call_with};

fn rig(name: &str, overlay: &str) -> Rig {
    let dir = std::env::temp_dir().join(format!("softbci-sessions-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    Rig::start(dir, overlay)
}

/// A request with the operator token.
async fn call(
    rig: &Rig,
    method: &str,
    path: &str,
    body: Option<&str>,
) -> (StatusCode, serde_json::Value) {
    let auth = format!("Bearer {TOKEN}");
    call_with(rig, method, path, &[("authorization", auth.as_str())], body).await
}

/// A POST with the operator token and a JSON body.
async fn post(rig: &Rig, path: &str, body: &str) -> (StatusCode, serde_json::Value) {
    call(rig, "POST", path, Some(body)).await
}

/// Waits until the session `folder` has been seen running and then ended.
async fn wait_until_done(rig: &Rig, folder: &str, limit: Duration) {
    let start = Instant::now();
    let mut seen = false;
    loop {
        let (_, state) = call(rig, "GET", "/api/state", None).await;
        let running = state["session"]["folder"] == folder;
        seen |= running;
        if seen && !running {
            return;
        }
        assert!(
            start.elapsed() < limit,
            "session did not end: {}",
            state["protocol"]
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// Starts the session `body` describes; returns its folder.
async fn start_session(rig: &Rig, body: &str) -> String {
    let (s, info) = post(rig, "/api/sessions", body).await;
    assert_eq!(s, StatusCode::CREATED, "{info}");
    info["folder"].as_str().unwrap().to_owned()
}

/// Starts the session `body` describes and waits until it ends; returns its folder.
async fn record_session(rig: &Rig, body: &str) -> String {
    let folder = start_session(rig, body).await;
    wait_until_done(rig, &folder, Duration::from_secs(60)).await;
    folder
}

const SPED_UP_SIGNAL: &str = "[server]\nclock_speed = 50.0\n[sources]\nparticipant = \"signal\"\n\
[session]\nautostart = \"none\"\ndemo_decoder = false\n";

const SPED_UP_LABEL: &str = "[server]\nclock_speed = 50.0\n[sources]\nparticipant = \"label\"\n\
[session]\nautostart = \"none\"\ndemo_decoder = false\n";
