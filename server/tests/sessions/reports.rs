//! Session reports: a control session's metrics against its journal, a calibration's training
//! figures.

use std::time::Duration;

use axum::http::StatusCode;

use super::{
    SPED_UP_LABEL, SPED_UP_SIGNAL, call, record_session, rig, start_session, wait_until_done,
};
use crate::support::get_page;

/// The raw journal lines as JSON values (for checks that do not go through the report's code).
fn journal_values(folder: &std::path::Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(folder.join("events.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_control_session_report_states_the_metrics_of_its_journal() {
    use softbci_server::metrics::{RunMetrics, setpoint_of_trace};
    let rig = rig("report", SPED_UP_LABEL);
    let step_secs = 8.0;
    let folder = start_session(&rig, r#"{"kind":"setpoint_regulation","step_secs":8}"#).await;
    // While it records, the report says so (and shows what is there).
    let (s, _, page) = get_page(&rig, &format!("/api/sessions/{folder}/report")).await;
    assert_eq!(s, StatusCode::OK);
    assert!(page.contains("data-status=\"recording\""), "{page:.400}");
    assert!(page.contains("still recording"));
    wait_until_done(&rig, &folder, Duration::from_secs(60)).await;

    let (s, ctype, page) = get_page(&rig, &format!("/api/sessions/{folder}/report")).await;
    assert_eq!(s, StatusCode::OK);
    assert!(ctype.starts_with("text/html"), "{ctype}");
    assert!(page.contains("data-status=\"complete\""), "{page:.600}");
    for id in ["fig_xy", "fig_q", "fig_phi", "fig_labels", "fig_timing"] {
        assert!(page.contains(&format!("<figure id=\"{id}\"><svg")), "{id}");
    }
    // Self-contained: nothing to fetch.
    assert!(!page.contains("src=") && !page.contains("href="));

    // The numbers, checked by hand against the raw journal: a step is reached when a state
    // sample within its time lies within 2 mm of its setpoint; the response time is that
    // sample's time from the step start.
    let dir = rig.dir.join(&folder);
    let lines = journal_values(&dir);
    let starts: Vec<(f64, [f64; 2])> = lines
        .iter()
        .filter(|v| v["type"] == "marker" && v["kind"] == "step_started")
        .map(|v| {
            let p = &v["detail"]["setpoint_m"];
            (
                v["t_secs"].as_f64().unwrap(),
                [p[0].as_f64().unwrap(), p[1].as_f64().unwrap()],
            )
        })
        .collect();
    assert_eq!(starts.len(), 9);
    let mut reached = Vec::new();
    for (i, (t0, p)) in starts.iter().enumerate() {
        let t1 = starts.get(i + 1).map_or(t0 + step_secs, |n| n.0);
        let first = lines
            .iter()
            .filter(|v| v["type"] == "state" && v["ee_m"].is_array())
            .map(|v| (v["t_secs"].as_f64().unwrap(), &v["ee_m"]))
            .filter(|(t, _)| *t >= *t0 && *t < t1)
            .find(|(_, e)| {
                let d = (e[0].as_f64().unwrap() - p[0]).hypot(e[1].as_f64().unwrap() - p[1]);
                d <= 0.002
            })
            .map(|(t, _)| t - t0);
        reached.push(first);
    }
    let built = softbci_server::report::build(&dir, None).unwrap();
    let r = &built.report;
    assert!(r.complete, "{:?}", r.notes);
    let c = r.control.as_ref().unwrap();
    let m = &c.metrics;
    assert_eq!(m.steps, Some(9));
    assert_eq!(
        m.steps_reached,
        Some(reached.iter().flatten().count()),
        "{reached:?}"
    );
    let sp = m.setpoint.as_ref().unwrap();
    for (step, hand) in sp.steps.iter().zip(&reached) {
        match (step.response_time_secs, hand) {
            (Some(a), Some(b)) => assert!((a - b).abs() < 1e-6, "step {}: {a} vs {b}", step.index),
            (a, b) => assert_eq!(a.is_some(), b.is_some(), "step {}", step.index),
        }
    }
    // Each step lasts 8 s as recorded.
    assert!(
        c.steps
            .iter()
            .all(|s| (s.duration_secs - step_secs).abs() < 1e-6)
    );
    // The page states the count the journal gives.
    assert!(page.contains(&format!(
        "data-metric=\"steps_reached\">{} of 9",
        m.steps_reached.unwrap()
    )));
    // The experiment CLI's function on the same trace gives the same metrics.
    let trace = built.trace();
    let again = RunMetrics::new(
        Some(&setpoint_of_trace(&c.steps, 0.002, trace)),
        None,
        trace,
    );
    assert_eq!(&again, m);
    // 10 Hz samples over 72 s; a command every period of the 200 Hz loop (Engine clock), and
    // a label's window end to its command within a few periods.
    assert!(c.samples > 700, "{}", c.samples);
    let loop_ms = c.command_interval_ms.unwrap();
    assert!((loop_ms.median - 5.0).abs() < 0.01, "{loop_ms:?}");
    assert!(loop_ms.n as f64 > 0.95 * 72.0 * 200.0, "{loop_ms:?}");
    let lat = c.latency_ms.unwrap();
    assert!(lat.n > 100 && lat.median < 60.0, "{lat:?}");

    // Unknown folders and paths: 404 JSON, like every other session route.
    for bad in ["nope", "..", "%2E%2E%2Fetc", "..%2F..%2Fetc%2Fpasswd"] {
        let (s, e) = call(&rig, "GET", &format!("/api/sessions/{bad}/report"), None).await;
        assert_eq!(s, StatusCode::NOT_FOUND, "{bad}: {e}");
        assert!(e["error"].as_str().unwrap().contains("no session"), "{e}");
    }

    // A crash-cut copy: the session_end line gone, the last line cut in half, the manifest left
    // at `recording` and then marked stale as the next start does.
    let crash_root = rig.dir.join("crash");
    let cut = crash_root.join(&folder);
    std::fs::create_dir_all(&cut).unwrap();
    for f in ["manifest.json", "eeg.edf"] {
        std::fs::copy(dir.join(f), cut.join(f)).unwrap();
    }
    let text = std::fs::read_to_string(dir.join("events.jsonl")).unwrap();
    let kept: Vec<&str> = text.lines().collect();
    let keep = kept.len() * 2 / 3;
    let mut journal = kept[..keep].join("\n");
    journal.push('\n');
    journal.push_str(&kept[keep][..kept[keep].len() / 2]);
    std::fs::write(cut.join("events.jsonl"), journal).unwrap();
    let mut manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(cut.join("manifest.json")).unwrap()).unwrap();
    manifest["status"] = "recording".into();
    std::fs::write(cut.join("manifest.json"), manifest.to_string()).unwrap();
    assert_eq!(softbci_server::record::mark_stale_sessions(&crash_root), 1);
    let cut_report = softbci_server::report::build(&cut, None).unwrap();
    let cr = &cut_report.report;
    assert_eq!(cr.status, softbci_server::record::SessionStatus::Incomplete);
    assert!(!cr.complete);
    let notes = cr.notes.join(" | ");
    assert!(notes.contains("incomplete"), "{notes}");
    assert!(
        notes.contains(&format!("line {} was cut short", keep + 1)),
        "{notes}"
    );
    assert!(notes.contains("no session_end"), "{notes}");
    let cc = cr.control.as_ref().unwrap();
    assert!(cc.samples > 100 && cc.samples < c.samples, "{}", cc.samples);
    let html = cut_report.html().unwrap();
    assert!(html.contains("data-status=\"incomplete\"") && html.contains("fig_xy"));

    // An ADL session on the simulated robot: the spray figures are the journal's adl_report.
    let adl = record_session(&rig, r#"{"kind":"adl_task","duration_secs":20}"#).await;
    let adl_dir = rig.dir.join(&adl);
    let recorded = journal_values(&adl_dir)
        .into_iter()
        .find(|v| v["type"] == "adl_report")
        .expect("adl_report entry");
    let built = softbci_server::report::build(&adl_dir, None).unwrap();
    assert!(built.report.complete, "{:?}", built.report.notes);
    let m = &built.report.control.as_ref().unwrap().metrics;
    assert_eq!(
        m.time_to_first_spray_secs,
        recorded["report"]["time_to_first_spray_secs"].as_f64()
    );
    assert_eq!(
        m.spray_duration_secs,
        recorded["report"]["spray_duration_secs"].as_f64()
    );
    assert!(m.setpoint.is_none());
    let (s, _, page) = get_page(&rig, &format!("/api/sessions/{adl}/report")).await;
    assert_eq!(s, StatusCode::OK);
    assert!(page.contains("data-metric=\"time_to_first_spray_secs\""));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_calibration_session_report_shows_the_training_figures() {
    let rig = rig("report-cal", SPED_UP_SIGNAL);
    let folder = record_session(
        &rig,
        r#"{"kind":"imagery_calibration","trials_per_class":20,"seed":3}"#,
    )
    .await;
    let (s, _, page) = get_page(&rig, &format!("/api/sessions/{folder}/report")).await;
    assert_eq!(s, StatusCode::OK);
    for id in ["fig_erds", "fig_cv", "fig_ica"] {
        assert!(page.contains(&format!("<figure id=\"{id}\"><svg")), "{id}");
    }
    let built = softbci_server::report::build(&rig.dir.join(&folder), None).unwrap();
    let cal = built.report.calibration.as_ref().unwrap();
    let t = cal.training.as_ref().unwrap();
    let imagery = t.imagery.as_ref().unwrap();
    assert!(t.jaw.is_none());
    assert_eq!(
        (imagery.n_negative_trials, imagery.n_positive_trials),
        (20, 20)
    );
    // The simulated participant is trained to the paper's criterion (as in the flow test).
    assert!(
        imagery.openvibe_cv.mean_accuracy > 0.7,
        "{}",
        imagery.openvibe_cv.mean_accuracy
    );
    assert!(page.contains(&format!(
        "data-metric=\"imagery_openvibe_cv\">{:.1} %",
        imagery.openvibe_cv.mean_accuracy * 100.0
    )));
    // One curve per class, derivation and band.
    assert_eq!(t.erds.len(), 2 * 3 * 2);
}
