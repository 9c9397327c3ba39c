//! `softbci report` as a process on sessions written by the real recorder: a control session
//! whose metrics are known by construction, a session still recording, and bad input refused
//! with a message and nothing overwritten.

use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::json;
use softbci_server::journal::{Entry, StateEntry};
use softbci_server::record::{RecMsg, Recorder, SessionSpec};
use softbci_server::wire::ModeMsg;

use crate::common;

const T0: f64 = 10.0;

fn marker(t: f64, kind: &str, detail: serde_json::Value) -> RecMsg {
    RecMsg::Line(Entry::Marker {
        t_secs: t,
        kind: kind.into(),
        text: kind.into(),
        detail,
    })
}

/// A 20 s setpoint session: step 0 at (0, 150) mm approached at 1 mm/s from 5.05 mm away (inside
/// 2 mm from t = 3.05 s, so first seen at the 3.1 s sample), step 1 at (10, 150) mm never
/// approached (the end effector stays 10 mm away). State at 10 Hz, a command every 20 ms, a
/// label on every fifth command whose window ended 30 ms before it.
fn record(root: &Path, close: bool) -> (PathBuf, Option<Recorder>) {
    let spec = SessionSpec {
        kind: softbci_server::wire::SessionKind::SetpointRegulation,
        note: None,
        settings: json!({ "request": { "kind": "setpoint_regulation", "step_secs": 10.0 } }),
        eeg_rate_hz: 125.0,
        model_json: None,
        participant: None,
        study: None,
    };
    let mut rec = Recorder::start(root, spec, T0).unwrap();
    rec.send(marker(
        T0,
        "protocol_started",
        json!({ "name": "setpoint" }),
    ));
    let setpoints = [[0.0, 0.15], [0.01, 0.15]];
    for (i, p) in setpoints.iter().enumerate() {
        rec.send(marker(
            T0 + 10.0 * i as f64,
            "step_started",
            json!({ "index": i, "setpoint_m": p }),
        ));
        for k in 0..100 {
            let t = k as f64 * 0.1;
            let ee = if i == 0 {
                [0.0, 0.15 + (0.00505 - 0.001 * t).max(0.0)]
            } else {
                [0.0, 0.15]
            };
            rec.send(RecMsg::Line(Entry::State(Box::new(StateEntry {
                t_secs: T0 + 10.0 * i as f64 + t,
                mode: ModeMsg::Running,
                q: Some([0.0, 0.0, 0.0]),
                q_dot: None,
                ee_m: Some([ee[0], ee[1], 0.0]),
                attractor_m: *p,
                goal_m: Some(*p),
                axis: softbci_core::bmi::Axis::X,
                phi_cmd_rad: [1.0, 1.0],
                phi_unsat_rad: [1.0, 1.0],
                adl: None,
            }))));
        }
    }
    for k in 0..1000 {
        let t = T0 + k as f64 * 0.02;
        if k % 5 == 0 {
            rec.send(RecMsg::Line(Entry::Labels {
                t_secs: t,
                t_window_end_secs: Some(t - 0.03),
                imagery: k % 10 == 0,
                imagery_probability: None,
                clench: false,
                jaw_probability: None,
                source: softbci_core::engine::LabelSource::External,
            }));
        }
        rec.send(RecMsg::Line(Entry::Actuation {
            t_secs: t,
            phi_rad: [1.0, 1.0],
        }));
    }
    let folder = rec.folder().to_owned();
    if close {
        rec.send(marker(
            T0 + 20.0,
            "protocol_ended",
            json!({ "name": "setpoint", "completed": true }),
        ));
        rec.send(RecMsg::Line(Entry::SessionEnd {
            t_secs: T0 + 20.0,
            complete: true,
        }));
        rec.close(true).expect("manifest");
        (folder, None)
    } else {
        // Let the recorder thread write what it has (it flushes at least every second).
        std::thread::sleep(std::time::Duration::from_millis(1500));
        (folder, Some(rec))
    }
}

fn report(args: &[&Path], extra: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_softbci"))
        .arg("report")
        .args(args)
        .args(extra)
        .env_remove("RUST_LOG")
        .output()
        .unwrap()
}

fn listing(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut v: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| {
            let p = e.unwrap().path();
            (
                p.file_name().unwrap().to_string_lossy().into_owned(),
                std::fs::read(&p).unwrap(),
            )
        })
        .collect();
    v.sort();
    v
}

#[test]
fn report_writes_the_page_figures_and_metrics_and_refuses_bad_input() {
    let dir = common::temp_dir("report-cli");
    let rec_root = dir.join("recordings");
    let (session, _) = record(&rec_root, true);
    let out = dir.join("out");
    let o = report(&[&session, Path::new("--out"), &out], &[]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    for f in [
        "report.html",
        "report.json",
        "fig_xy.svg",
        "fig_xy.png",
        "fig_q.svg",
        "fig_phi.png",
        "fig_labels.svg",
        "fig_timing.png",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let png = std::fs::read(out.join("fig_xy.png")).unwrap();
    assert_eq!(&png[..4], b"\x89PNG");
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(r["status"], "complete");
    assert_eq!(r["complete"], true, "{}", r["notes"]);
    let m = &r["control"]["metrics"];
    assert_eq!(m["steps"], 2);
    assert_eq!(m["steps_reached"], 1);
    assert_eq!(m["success_rate"], 0.5);
    let near = |v: &serde_json::Value, want: f64, tol: f64| {
        let got = v.as_f64().unwrap();
        assert!((got - want).abs() < tol, "{got} vs {want}");
    };
    near(&m["mean_response_time_secs"], 3.1, 1e-9);
    // Step 0 within from 3.1 s to its end at 10 s; step 1 never: mean 3.45 s.
    near(&m["setpoint"]["steps"][0]["time_within_secs"], 6.9, 1e-9);
    near(&m["mean_time_within_secs"], 3.45, 1e-9);
    near(&m["setpoint"]["steps"][1]["min_distance_m"], 0.01, 1e-12);
    near(&r["control"]["latency_ms"]["median"], 30.0, 1e-6);
    near(&r["control"]["command_interval_ms"]["max"], 20.0, 1e-6);
    assert_eq!(r["control"]["labels"], 200);
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(html.contains("data-metric=\"steps_reached\">1 of 2"));
    assert!(html.contains("<figure id=\"fig_xy\"><svg"));

    // Again into the same folder: refused, nothing changed.
    let before = listing(&out);
    let o = report(&[&session, Path::new("--out"), &out], &[]);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("is not empty") && e.contains("--overwrite"),
        "{e}"
    );
    assert_eq!(listing(&out), before);
    // --overwrite replaces the report's files and leaves others alone.
    std::fs::write(out.join("notes.txt"), "mine").unwrap();
    let o = report(&[&session, Path::new("--out"), &out], &["--overwrite"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(
        std::fs::read_to_string(out.join("notes.txt")).unwrap(),
        "mine"
    );

    // Not a session; an --out inside the session folder: refused, the recording untouched.
    let o = report(&[&dir, Path::new("--out"), &dir.join("x")], &[]);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("is not a session folder"), "{e}");
    assert!(!dir.join("x").exists());
    let recorded = listing(&session);
    let o = report(
        &[&session, Path::new("--out"), &session.join("report")],
        &[],
    );
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("inside the session folder"), "{e}");
    assert_eq!(listing(&session), recorded);

    // A session still recording: said so, and what was written is reported.
    let (open, rec) = record(&rec_root, false);
    let out2 = dir.join("out-open");
    let o = report(&[&open, Path::new("--out"), &out2], &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stdout).contains("still says recording"));
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out2.join("report.json")).unwrap()).unwrap();
    assert_eq!(r["status"], "recording");
    assert_eq!(r["complete"], false);
    assert_eq!(r["control"]["samples"], 200, "{r}");
    drop(rec);
    let _ = std::fs::remove_dir_all(&dir);
}
