//! Studies: a protocol's steps in order, refusals that change nothing, and restarts.

use std::time::Duration;

use axum::http::StatusCode;

use super::{SPED_UP_LABEL, call, post, rig, start_session, wait_until_done};
use crate::support::Rig;

/// A short study: one imagery calibration of 2 trials per class, nine 1 s setpoints, a 2 s ADL.
const SHORT_STUDY: &str = r#"{"participant":"P07","protocol":"short","steps":[
    {"id":"calibrate_imagery","kind":"imagery_calibration","trials_per_class":2,"seed":5},
    {"id":"setpoints","kind":"setpoint_regulation","step_secs":1},
    {"id":"adl","kind":"adl_task","duration_secs":2}]}"#;

const CONFLICT: StatusCode = StatusCode::CONFLICT;
const UNPROCESSABLE: StatusCode = StatusCode::UNPROCESSABLE_ENTITY;
const NEXT_CAL: &str = r#"{"step":"calibrate_imagery"}"#;

async fn study(rig: &Rig) -> serde_json::Value {
    let (s, v) = call(rig, "GET", "/api/study", None).await;
    assert_eq!(s, StatusCode::OK, "{v}");
    v
}

async fn next(rig: &Rig, step: &str) -> (StatusCode, serde_json::Value) {
    let body = serde_json::json!({ "step": step }).to_string();
    post(rig, "/api/study/next", &body).await
}

/// Starts `step`, the protocol's `index`th; returns the study and the step's session folder.
async fn start_step(rig: &Rig, step: &str, index: usize) -> (serde_json::Value, String) {
    let (s, running) = next(rig, step).await;
    assert_eq!(s, StatusCode::OK, "{running}");
    let folder = running["steps"][index]["sessions"][0]
        .as_str()
        .unwrap()
        .to_owned();
    (running, folder)
}

/// Sends a request that must be refused with `status`, its message containing `says`.
async fn refused(rig: &Rig, path: &str, body: &str, status: StatusCode, says: &str) {
    let (s, e) = post(rig, path, body).await;
    assert_eq!(s, status, "POST {path} {body}: {e}");
    let msg = e["error"].as_str().unwrap_or_default();
    assert!(msg.contains(says), "{says:?} in {e}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_study_refuses_bad_codes_and_steps_out_of_order_and_changes_nothing() {
    let rig = rig("study-order", SPED_UP_LABEL);
    assert_eq!(study(&rig).await, serde_json::Value::Null, "no study yet");
    // Not a plain code: refused with the rule, nothing created.
    for bad in ["P-01", "", "ABCDEFGHIJKLMNOPQ", "P01 ", "Jöns", "../P01"] {
        let body = serde_json::json!({ "participant": bad }).to_string();
        refused(
            &rig,
            "/api/study",
            &body,
            UNPROCESSABLE,
            "letters and digits",
        )
        .await;
    }
    // A protocol out of order is refused before anything is created.
    refused(
        &rig,
        "/api/study",
        r#"{"participant":"P07","steps":[{"id":"accept","kind":"accept"}]}"#,
        UNPROCESSABLE,
        "train step before it",
    )
    .await;
    assert_eq!(study(&rig).await, serde_json::Value::Null);
    assert!(!rig.dir.join("studies").exists(), "no study file written");
    refused(&rig, "/api/study/next", NEXT_CAL, CONFLICT, "no study").await;

    // The default protocol: the paper's seven steps.
    let (s, started) = post(&rig, "/api/study", r#"{"participant":"P07"}"#).await;
    assert_eq!(s, StatusCode::CREATED, "{started}");
    let ids: Vec<&str> = started["steps"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["spec"]["id"].as_str().unwrap())
        .collect();
    assert_eq!(
        ids,
        [
            "calibrate_imagery",
            "calibrate_jaw",
            "train",
            "accept",
            "setpoint_regulation",
            "privileged_baseline",
            "adl"
        ]
    );
    assert_eq!(started["next"], 0);
    // Out of order: a later step, an unknown one. 409, the study and the console untouched.
    for (step, says) in [
        (
            "accept",
            "step \"accept\" is not next: the next step is \"calibrate_imagery\"",
        ),
        ("adl", "is not next"),
        ("dance", "has no step \"dance\""),
    ] {
        let (s, e) = next(&rig, step).await;
        assert_eq!(s, StatusCode::CONFLICT, "{step}: {e}");
        assert!(e["error"].as_str().unwrap().contains(says), "{e}");
        assert_eq!(study(&rig).await, started, "{step}: study untouched");
        let (_, state) = call(&rig, "GET", "/api/state", None).await;
        assert!(state["session"].is_null(), "no session started: {state}");
    }
    let skip = r#"{"step":"train","reason":"later"}"#;
    refused(&rig, "/api/study/skip", skip, CONFLICT, "is not next").await;
    // A second study while this one has steps left: refused.
    let p08 = r#"{"participant":"P08"}"#;
    refused(&rig, "/api/study", p08, CONFLICT, "not finished").await;
    // A session outside the study is running: the step cannot start, nothing changes.
    let running = start_session(&rig, r#"{"kind":"free_control"}"#).await;
    refused(&rig, "/api/study/next", NEXT_CAL, CONFLICT, &running).await;
    assert_eq!(study(&rig).await, started);
    let (_, state) = call(&rig, "GET", "/api/state", None).await;
    assert_eq!(
        state["session"]["folder"], running,
        "the running session kept"
    );
    // Skipping needs a reason; with one it is recorded.
    let no_reason = r#"{"step":"calibrate_imagery","reason":""}"#;
    refused(&rig, "/api/study/skip", no_reason, UNPROCESSABLE, "reason").await;
    let (s, skipped) = post(
        &rig,
        "/api/study/skip",
        r#"{"step":"calibrate_imagery","reason":"cap not fitted"}"#,
    )
    .await;
    assert_eq!(s, StatusCode::OK, "{skipped}");
    assert_eq!(skipped["steps"][0]["status"], "skipped");
    assert_eq!(skipped["steps"][0]["skip_reason"], "cap not fitted");
    assert_eq!(skipped["next"], 1);
    rig.shutdown.cancel();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_study_and_its_sessions_survive_a_restart_and_manifests_name_the_step() {
    let rig = rig("study-restart", SPED_UP_LABEL);
    let (s, started) = post(&rig, "/api/study", SHORT_STUDY).await;
    assert_eq!(s, StatusCode::CREATED, "{started}");
    let id = started["id"].as_str().unwrap().to_owned();
    let (running, cal) = start_step(&rig, "calibrate_imagery", 0).await;
    assert_eq!(running["steps"][0]["status"], "running");
    // Running: the step cannot be started again, nor skipped.
    refused(&rig, "/api/study/next", NEXT_CAL, CONFLICT, "is running").await;
    wait_until_done(&rig, &cal, Duration::from_secs(60)).await;
    let done = study(&rig).await;
    assert_eq!(done["steps"][0]["status"], "done", "{done}");
    assert_eq!(done["next"], 1);
    let (_, setpoints) = start_step(&rig, "setpoints", 1).await;
    wait_until_done(&rig, &setpoints, Duration::from_secs(60)).await;

    // The manifests carry the participant and the step; the list shows them.
    for (i, (folder, step)) in [(&cal, "calibrate_imagery"), (&setpoints, "setpoints")]
        .into_iter()
        .enumerate()
    {
        let m = softbci_server::record::Manifest::read(&rig.dir.join(folder)).unwrap();
        assert_eq!(m.participant.as_deref(), Some("P07"));
        let tag = m.study.unwrap();
        assert_eq!(
            (tag.id.as_str(), tag.step.as_str(), tag.index),
            (id.as_str(), step, i)
        );
        assert_eq!(tag.protocol, "short");
        let (_, info) = call(&rig, "GET", &format!("/api/sessions/{folder}"), None).await;
        assert_eq!(info["participant"], "P07", "{info}");
        assert_eq!(info["study"], id.as_str());
        assert_eq!(info["study_step"], step);
    }
    let before = study(&rig).await;
    assert_eq!(before["steps"][1]["status"], "done", "{before}");

    // A restart: the same study, its steps and sessions as they were.
    let rig = rig.restart(SPED_UP_LABEL);
    let after = study(&rig).await;
    assert_eq!(after, before, "the study as it was before the restart");
    let (_, list) = call(&rig, "GET", "/api/sessions", None).await;
    let folders: Vec<&str> = list
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["folder"].as_str().unwrap())
        .collect();
    assert_eq!(folders.len(), 2, "{list}");
    assert!(folders.contains(&cal.as_str()) && folders.contains(&setpoints.as_str()));
    // It goes on where it stopped.
    let done_step = r#"{"step":"setpoints"}"#;
    refused(&rig, "/api/study/next", done_step, CONFLICT, "is not next").await;
    let (_, adl) = start_step(&rig, "adl", 2).await;
    wait_until_done(&rig, &adl, Duration::from_secs(60)).await;
    let end = study(&rig).await;
    assert_eq!(end["complete"], true, "{end}");
    assert_eq!(end["next"], serde_json::Value::Null);
    // Once complete, a new study may start; the old file stays.
    let (s, second) = post(&rig, "/api/study", r#"{"participant":"P08"}"#).await;
    assert_eq!(s, StatusCode::CREATED, "{second}");
    let files = std::fs::read_dir(rig.dir.join("studies")).unwrap().count();
    assert_eq!(files, 2, "both studies kept");
}

#[test]
fn a_manifest_written_before_studies_still_reads() {
    let dir = std::env::temp_dir().join(format!("softbci-old-manifest-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    // A manifest as softbci wrote it before participant and study existed.
    let old = r#"{"format":"softbci-session","version":1,"folder":"20261201-100000-free_control",
        "kind":"free_control","status":"complete","started_utc":"2026-12-01T10:00:00Z",
        "ended_utc":"2026-12-01T10:01:00Z","t0_engine_secs":0.0,"duration_secs":60.0,"note":null,
        "softbci_version":"0.1.0","settings":{},"eeg":{"file":"eeg.edf","rate_hz":125.0,
        "derivations":["FC3-CP3","FCz-CPz","FC4-CP4"],"samples":7500,"range_uv":3276.8},
        "cues":{},"dropped_messages":0,"padded_samples":0,"model_file":null}"#;
    std::fs::write(dir.join("manifest.json"), old).unwrap();
    let m = softbci_server::record::Manifest::read(&dir).unwrap();
    assert_eq!((m.participant, m.study), (None, None));
    assert_eq!(m.eeg.samples, 7500);
    let _ = std::fs::remove_dir_all(&dir);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_step_cut_short_by_a_restart_runs_again_and_both_sessions_stay() {
    let rig = rig("study-cut", SPED_UP_LABEL);
    // 100 trials per class: ≈ 35 min of protocol, still recording at the restart.
    let body = SHORT_STUDY.replace("\"trials_per_class\":2", "\"trials_per_class\":100");
    let (s, started) = post(&rig, "/api/study", &body).await;
    assert_eq!(s, StatusCode::CREATED, "{started}");
    let (_, first) = start_step(&rig, "calibrate_imagery", 0).await;

    let rig = rig.restart(SPED_UP_LABEL);
    let after = study(&rig).await;
    let step = &after["steps"][0];
    assert_eq!(step["status"], "pending", "{after}");
    assert_eq!(after["next"], 0);
    let note = step["note"].as_str().unwrap();
    assert!(
        note.contains(&first) && note.contains("ended incomplete"),
        "{note}"
    );
    assert_eq!(step["sessions"], serde_json::json!([first]));
    // Run again: a new session; the cut one stays, listed with the step and on disk.
    let (s, again) = next(&rig, "calibrate_imagery").await;
    assert_eq!(s, StatusCode::OK, "{again}");
    let sessions = again["steps"][0]["sessions"].as_array().unwrap();
    assert_eq!(sessions.len(), 2, "{again}");
    assert_eq!(sessions[0], first.as_str());
    assert_ne!(sessions[1], first.as_str());
    let m = softbci_server::record::Manifest::read(&rig.dir.join(&first)).unwrap();
    assert_eq!(m.status, softbci_server::record::SessionStatus::Incomplete);
    assert_eq!(m.participant.as_deref(), Some("P07"));
    let (_, list) = call(&rig, "GET", "/api/sessions", None).await;
    assert_eq!(list.as_array().unwrap().len(), 2, "{list}");
}
