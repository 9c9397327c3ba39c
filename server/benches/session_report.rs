//! The report of a 10-minute session (issue 19): a setpoint regulation of nine steps of 66.7 s
//! recorded once by the live loop at ×100 with the label-level participant (the real journal:
//! 200 Hz commands, 10 Hz state, every label), then `report::build` + the HTML page with every
//! figure inline, timed.
//!
//! Target: under 2 s. Run: `cargo bench -p softbci-server --bench session_report` (about 30 s
//! on 2 cores, of which the recording is 6 s).

use std::time::{Duration, Instant};

use criterion::{Criterion, criterion_group, criterion_main};
use softbci_server::config::Config;
use softbci_server::live::Request;
use softbci_server::wire::StartSessionRequest;
use tokio_util::sync::CancellationToken;

const OVERLAY: &str = "[server]\nclock_speed = 100.0\n[sources]\nparticipant = \"label\"\n\
[session]\nautostart = \"none\"\ndemo_decoder = false\n";

/// Records the session; returns its folder (under `root`).
fn record(root: &std::path::Path) -> std::path::PathBuf {
    let cfg = Config::from_layers(Some((OVERLAY, "bench.toml"))).expect("config");
    let mut settings = cfg.validate().expect("settings");
    settings.recordings = root.to_owned();
    let shutdown = CancellationToken::new();
    let (live, thread) = softbci_server::startup::start(&settings, shutdown.clone()).expect("live");
    let request: StartSessionRequest = serde_json::from_value(serde_json::json!({
        "kind": "setpoint_regulation", "step_secs": 600.0 / 9.0
    }))
    .expect("request");
    let (reply, rx) = tokio::sync::oneshot::channel();
    live.requests
        .blocking_send(Request::StartSession {
            request,
            study: None,
            reply,
        })
        .expect("loop");
    let manifest = rx.blocking_recv().expect("reply").expect("session");
    // The snapshot names the session from its next publication on: wait to see it, then
    // for it to end.
    let start = Instant::now();
    let mut seen = false;
    loop {
        let running = live.state.borrow().session.is_some();
        seen |= running;
        if seen && !running {
            break;
        }
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "session did not end"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    shutdown.cancel();
    thread.join().expect("live loop");
    root.join(manifest.folder)
}

fn bench(c: &mut Criterion) {
    let root = std::env::temp_dir().join(format!("softbci-bench-report-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let folder = record(&root);
    let built = softbci_server::report::build(&folder, None).expect("report");
    let r = &built.report;
    let control = r.control.as_ref().expect("control");
    let journal_mb =
        std::fs::metadata(folder.join("events.jsonl")).map_or(0, |m| m.len()) as f64 / 1e6;
    assert!(
        r.duration_secs > 590.0,
        "a {} s session is not the 10 minutes benched",
        r.duration_secs
    );
    let html = built.html().expect("html");
    eprintln!(
        "session: {:.0} s, {} journal entries ({journal_mb:.1} MB), {} state samples, {} labels, \
         {} commands; {}/{} steps reached; page {:.1} MB",
        r.duration_secs,
        r.journal_entries,
        control.samples,
        control.labels,
        control.commands,
        control.metrics.steps_reached.unwrap_or(0),
        control.metrics.steps.unwrap_or(0),
        html.len() as f64 / 1e6
    );
    let mut group = c.benchmark_group("session_report");
    group
        .sample_size(10)
        .measurement_time(Duration::from_secs(20));
    group.bench_function("10-minute setpoint session: build + HTML", |b| {
        b.iter(|| {
            let built = softbci_server::report::build(&folder, None).expect("report");
            built.html().expect("html").len()
        });
    });
    group.finish();
    let _ = std::fs::remove_dir_all(&root);
}

criterion_group!(benches, bench);
criterion_main!(benches);
