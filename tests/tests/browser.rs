//! The pages in real headless chromium: the projection view draws the scene as the original did
//! and the keyboard baseline moves the attractor on screen; the dashboard shows the server's
//! refusals next to the control that caused them. Screenshots go to the artifacts folder.
//!
//! One module per page or workflow: `projection` (the scene, the keyboard baseline, the ADL
//! nozzle), `dashboard` (refusals next to their control), `cue` (the Graz cues as the server
//! schedules them), `session` (calibrate, train, accept and drive from the dashboard), `study`
//! (the paper's seven steps), `e_stop` (every page's e-stop); the waits they share are here.

mod cue;
mod dashboard;
mod e_stop;
mod projection;
mod session;
mod study;

use std::time::Duration;

use fantoccini::key::Key;
use serde_json::Value;
use softbci_e2e::Console;
use softbci_e2e::browser::{Browser, rest};

const WAIT: Duration = Duration::from_secs(15);

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

async fn hold(b: &Browser, key: Key, ms: u64) {
    b.press(key, Duration::from_millis(ms)).await;
}

/// Clicks `button` and waits until the message line `id` says something starting with `prefix`
/// (the line is blanked first, so a message left by an earlier click cannot pass for this one);
/// returns `class|text`.
async fn clicked(b: &Browser, button: &str, id: &str, prefix: &str) -> String {
    b.eval(&format!(
        "document.getElementById({id:?}).textContent = ''; return true;"
    ))
    .await;
    b.click(button).await;
    message(b, id, prefix).await
}

/// Waits until the message line `id` starts with `prefix` and returns `class|text`.
async fn message(b: &Browser, id: &str, prefix: &str) -> String {
    let script = format!(
        "const m = document.getElementById({id:?}); \
         return m.textContent.startsWith({prefix:?}) ? m.className + '|' + m.textContent : null;"
    );
    let v = b
        .wait_for(&format!("#{id} to say {prefix:?}"), WAIT, &script)
        .await;
    v.as_str().unwrap().to_owned()
}

/// The dashboard's newest snapshot: attractor and end effector, m.
async fn live(b: &Browser) -> ([f64; 2], [f64; 2]) {
    let v = b
        .eval("const f = window.softbciDashboard.last; return [f.attractor_m, f.robot.ee_m];")
        .await;
    let p = |v: &Value| [f(&v[0]), f(&v[1])];
    (p(&v[0]), p(&v[1]))
}

/// The signal-level participant at ×50 with nothing started and no demo decoder.
const SPED_UP_SIGNAL: &str = "[server]\nclock_speed = 50.0\n[sources]\nparticipant = \"signal\"\n\
[session]\nautostart = \"none\"\ndemo_decoder = false\n";

/// A 1400 × 1000 browser on `rig`'s dashboard, logged in as the operator.
async fn dashboard(rig: &Console) -> Browser {
    let b = Browser::start(1400, 1000).await;
    b.goto(&format!("http://{}/dashboard", rig.addr)).await;
    b.dashboard_login().await;
    b
}

/// Waits (5 s at most) until the published state's mode is `kind` (it is published at the
/// snapshot rate, after the reply that changed it).
async fn mode_becomes(rig: &Console, kind: &str) {
    let deadline = std::time::Instant::now() + Duration::from_secs(5);
    loop {
        let (_, st) = rest(rig.addr, "GET", "/api/state", None).await;
        if st["mode"]["kind"] == kind {
            return;
        }
        assert!(
            std::time::Instant::now() < deadline,
            "mode {} instead of {kind}",
            st["mode"]
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}
