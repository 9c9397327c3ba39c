//! Sessions end to end on a sped-up live loop: record calibrations with the signal-level
//! simulated participant, train from the recordings, accept the model, run free control, and
//! replay the recording with identical labels.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod support;

use std::time::{Duration, Instant};

use axum::http::StatusCode;
use support::{Rig, TOKEN, call_with, experiment_report, get_page};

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

/// Starts the session `body` describes and waits until it ends; returns its folder.
async fn record_session(rig: &Rig, body: &str) -> String {
    let (s, info) = call(rig, "POST", "/api/sessions", Some(body)).await;
    assert_eq!(s, StatusCode::CREATED, "{info}");
    let folder = info["folder"].as_str().unwrap().to_owned();
    wait_until_done(rig, &folder, Duration::from_secs(60)).await;
    folder
}

const SPED_UP_SIGNAL: &str = "[server]\nclock_speed = 50.0\n[sources]\nparticipant = \"signal\"\n\
[session]\nautostart = \"none\"\ndemo_decoder = false\n";

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn calibrate_train_accept_and_drive_then_replay_identically() {
    let rig = rig("flow", SPED_UP_SIGNAL);
    // Imagery calibration, 20 trials per class (≈ 4 min of session, ≈ 5 s at ×50).
    let (s, info) = call(
        &rig,
        "POST",
        "/api/sessions",
        Some(r#"{"kind":"imagery_calibration","trials_per_class":20,"seed":3,"note":"P01"}"#),
    )
    .await;
    assert_eq!(s, StatusCode::CREATED, "{info}");
    let imagery = info["folder"].as_str().unwrap().to_owned();
    // A second session while one runs: 409 with a message, nothing lost.
    let (s, err) = call(
        &rig,
        "POST",
        "/api/sessions",
        Some(r#"{"kind":"free_control"}"#),
    )
    .await;
    assert_eq!(s, StatusCode::CONFLICT);
    assert!(err["error"].as_str().unwrap().contains(&imagery), "{err}");
    wait_until_done(&rig, &imagery, Duration::from_secs(60)).await;
    let (s, jaw) = call(
        &rig,
        "POST",
        "/api/sessions",
        Some(r#"{"kind":"jaw_calibration","trials_per_class":10,"seed":4}"#),
    )
    .await;
    assert_eq!(s, StatusCode::CREATED);
    let jaw = jaw["folder"].as_str().unwrap().to_owned();
    wait_until_done(&rig, &jaw, Duration::from_secs(60)).await;

    let (_, list) = call(&rig, "GET", "/api/sessions", None).await;
    let list = list.as_array().unwrap();
    assert_eq!(list.len(), 2);
    for s in list {
        assert_eq!(s["status"], "complete", "{s}");
        assert!(s["eeg_samples"].as_u64().unwrap() > 125 * 60, "{s}");
    }
    let cal = list
        .iter()
        .find(|s| s["folder"] == imagery.as_str())
        .unwrap();
    assert_eq!(cal["cues"]["rest"], 20);
    assert_eq!(cal["cues"]["imagery"], 20);
    assert_eq!(cal["note"], "P01");

    // Too few trials / wrong kind / unknown session: 422 with the reason.
    let (s, e) = call(
        &rig,
        "POST",
        "/api/train",
        Some(&format!(r#"{{"imagery":["{jaw}"]}}"#)),
    )
    .await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY);
    assert!(
        e["error"].as_str().unwrap().contains("jaw_calibration"),
        "{e}"
    );
    // A folder that is not a session is not found.
    let (s, e) = call(&rig, "POST", "/api/train", Some(r#"{"imagery":["nope"]}"#)).await;
    assert_eq!(s, StatusCode::NOT_FOUND, "{e}");
    let (s, e) = call(&rig, "POST", "/api/train", Some("{}")).await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{e}");

    // Class priors: a name that does not exist is refused and names the field; `empirical` is
    // honoured and stored with the model; the default is balanced.
    let (s, e) = call(
        &rig,
        "POST",
        "/api/train",
        Some(&format!(r#"{{"imagery":["{imagery}"],"prior":"uniform"}}"#)),
    )
    .await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{e}");
    assert!(e["error"].as_str().unwrap().contains("prior"), "{e}");
    let (s, emp) = call(
        &rig,
        "POST",
        "/api/train",
        Some(&format!(
            r#"{{"imagery":["{imagery}"],"prior":"empirical"}}"#
        )),
    )
    .await;
    assert_eq!(s, StatusCode::OK, "{emp}");
    assert_eq!(emp["report"]["config"]["prior"], "empirical");

    let body = format!(r#"{{"imagery":["{imagery}"],"jaw":["{jaw}"]}}"#);
    let (s, trained) = call(&rig, "POST", "/api/train", Some(&body)).await;
    assert_eq!(s, StatusCode::OK, "{trained}");
    let report = &trained["report"];
    assert_eq!(report["config"]["prior"], "balanced");
    let ov = report["imagery"]["openvibe_cv"]["mean_accuracy"]
        .as_f64()
        .unwrap();
    let honest = report["imagery"]["trialwise_cv"]["window_metrics"]["balanced_accuracy"]
        .as_f64()
        .unwrap();
    // 20 trials per class of a simulated participant trained to the paper's criterion.
    assert!(ov > 0.7 && honest > 0.7, "imagery CV {ov} / {honest}");
    assert!(
        report["jaw"]["openvibe_cv"]["mean_accuracy"]
            .as_f64()
            .unwrap()
            > 0.8
    );
    let id = trained["training_id"].as_str().unwrap().to_owned();
    let (s, model) = call(
        &rig,
        "POST",
        "/api/model/accept",
        Some(&format!(r#"{{"training_id":"{id}"}}"#)),
    )
    .await;
    assert_eq!(s, StatusCode::OK, "{model}");
    assert_eq!(model["source"], id.as_str());
    assert_eq!(model["imagery"], true);

    // Free control with a goal: the accepted decoder moves the attractor.
    let (s, free) = call(
        &rig,
        "POST",
        "/api/sessions",
        Some(r#"{"kind":"free_control"}"#),
    )
    .await;
    assert_eq!(s, StatusCode::CREATED);
    let free = free["folder"].as_str().unwrap().to_owned();
    call(
        &rig,
        "PUT",
        "/api/setpoint",
        Some(r#"{"goal_m":[-0.015,0.15]}"#),
    )
    .await;
    tokio::time::sleep(Duration::from_secs(2)).await;
    let (_, st) = call(&rig, "GET", "/api/state", None).await;
    assert_eq!(st["decoding"], true);
    assert!(st["labels"].as_u64().unwrap() > 200, "{}", st["labels"]);
    assert_ne!(st["attractor_m"][0].as_f64().unwrap(), 0.0);
    let (s, stopped) = call(&rig, "POST", "/api/sessions/stop", None).await;
    assert_eq!(s, StatusCode::OK);
    assert_eq!(stopped["status"], "complete");
    let (s, _) = call(&rig, "POST", "/api/sessions/stop", None).await;
    assert_eq!(s, StatusCode::CONFLICT);

    // The recording replays through the Engine with exactly the live labels.
    let report =
        softbci_server::replay::replay(&rig.dir.join(&free), softbci_server::replay::Speed::Max)
            .unwrap();
    assert!(report.recorded_labels > 200, "{report:?}");
    assert_eq!(report.replayed_labels, report.recorded_labels, "{report:?}");
    assert_eq!(report.mismatches, 0, "{report:?}");
    assert_eq!(report.skipped_truncated_line, None);

    // As `kill -9` leaves it: the last line cut short. The replay skips it and says so.
    let events = rig.dir.join(&free).join("events.jsonl");
    let text = std::fs::read_to_string(&events).unwrap();
    let n_lines = text.lines().count();
    std::fs::write(&events, format!("{text}{{\"type\":\"labels\",\"t_se")).unwrap();
    let cut =
        softbci_server::replay::replay(&rig.dir.join(&free), softbci_server::replay::Speed::Max)
            .unwrap();
    assert_eq!(cut.skipped_truncated_line, Some(n_lines + 1), "{cut:?}");
    assert_eq!(
        (cut.replayed_labels, cut.recorded_labels, cut.mismatches),
        (report.replayed_labels, report.recorded_labels, 0)
    );
    // A broken line that is not the last is damage, not a crash: the replay refuses it.
    let mut lines: Vec<&str> = text.lines().collect();
    lines[3] = "{\"type\":";
    std::fs::write(&events, lines.join("\n") + "\n").unwrap();
    let err =
        softbci_server::replay::replay(&rig.dir.join(&free), softbci_server::replay::Speed::Max)
            .unwrap_err();
    assert!(err.to_string().contains("line 4"), "{err}");
}

fn python() -> String {
    std::env::var("SOFTBCI_PYTHON").unwrap_or_else(|_| "python3".into())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_session_recording_opens_unchanged_in_mne() {
    let rig = rig("mne", SPED_UP_SIGNAL);
    let folder = record_session(
        &rig,
        r#"{"kind":"imagery_calibration","trials_per_class":3,"seed":9}"#,
    )
    .await;
    let dir = rig.dir.join(&folder);
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(manifest["status"], "complete");
    let samples = manifest["eeg"]["samples"].as_u64().unwrap();
    let padding = manifest["eeg"]["tail_padding_samples"].as_u64().unwrap();
    assert_eq!(manifest["eeg"]["resolution_uv"], 0.1);
    // Our own reader: the three derivations and the cues; the file holds the session's samples
    // and the padding of the last record, which the manifest and an annotation state.
    let edf = softbci_hardware::edf::read_edf(dir.join("eeg.edf")).unwrap();
    let fc3 = edf.signal("EEG FC3-CP3").unwrap();
    assert_eq!(fc3.fs_hz, 125.0);
    assert_eq!(fc3.samples.len() as u64, samples + padding);
    assert!(padding < 125, "{padding}");
    assert!(fc3.samples[samples as usize..].iter().all(|v| *v == 0.0));
    let pad: Vec<_> = edf
        .annotations
        .iter()
        .filter(|a| a.text == "edf/padding")
        .collect();
    if padding > 0 {
        assert_eq!(pad.len(), 1, "{pad:?}");
        assert!(
            (pad[0].onset_secs - samples as f64 / 125.0).abs() < 1e-6,
            "{pad:?}"
        );
    } else {
        assert!(pad.is_empty(), "{pad:?}");
    }
    let cues = edf
        .annotations
        .iter()
        .filter(|a| a.text.starts_with("cue/"))
        .count();
    assert_eq!(cues, 6);
    // MNE, unchanged.
    let script = format!(
        r#"
import json, mne
raw = mne.io.read_raw_edf(r"{}", preload=True, verbose="error")
d = raw.get_data(picks=[0]) * 1e6
print(json.dumps({{
  "ch_names": raw.ch_names, "sfreq": float(raw.info["sfreq"]), "n_times": int(raw.n_times),
  "first": [float(x) for x in d[0][:5]],
  "cues": sorted(str(a) for a in raw.annotations.description if str(a).startswith("cue/")),
}}))
"#,
        dir.join("eeg.edf").display()
    );
    let out = std::process::Command::new(python())
        .args(["-c", &script])
        .output()
        .expect("python runs (scripts/test installs MNE; set SOFTBCI_PYTHON)");
    assert!(
        out.status.success(),
        "MNE could not read the recording: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(
        v["ch_names"],
        serde_json::json!(["EEG FC3-CP3", "EEG FCz-CPz", "EEG FC4-CP4"])
    );
    assert_eq!(v["sfreq"], 125.0);
    assert_eq!(v["n_times"].as_u64().unwrap(), samples + padding);
    let cues: Vec<String> = serde_json::from_value(v["cues"].clone()).unwrap();
    assert_eq!(cues.iter().filter(|c| *c == "cue/rest").count(), 3);
    assert_eq!(cues.iter().filter(|c| *c == "cue/imagery").count(), 3);
    // The same microvolts as our reader (MNE scales to volts; 1e-9 µV slack for the round trip).
    for (a, b) in v["first"].as_array().unwrap().iter().zip(&fc3.samples) {
        assert!((a.as_f64().unwrap() - b).abs() < 1e-9, "{a} vs {b}");
    }
}

/// softbci's own calibration sessions are recordings the real-EEG participant can train on and
/// play from (`softbci experiment --participant eeg`), like PhysioNet runs: the derivations are
/// channels of the file (`EEG FC3-CP3`, …) and the cues are `cue/rest` / `cue/imagery`
/// annotations without a duration (an epoch lasts until the next annotation).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn softbci_calibration_sessions_serve_as_the_real_eeg_participants_recording() {
    let rig = rig("eegsrc", SPED_UP_SIGNAL);
    let subject = rig.dir.join("subject");
    std::fs::create_dir_all(&subject).unwrap();
    for (run, trials, seed) in [("R01", 20, 11), ("R02", 10, 12)] {
        let (s, info) = call(
            &rig,
            "POST",
            "/api/sessions",
            Some(&format!(
                r#"{{"kind":"imagery_calibration","trials_per_class":{trials},"seed":{seed}}}"#
            )),
        )
        .await;
        assert_eq!(s, StatusCode::CREATED, "{info}");
        let folder = info["folder"].as_str().unwrap().to_owned();
        wait_until_done(&rig, &folder, Duration::from_secs(60)).await;
        std::fs::copy(
            rig.dir.join(&folder).join("eeg.edf"),
            subject.join(format!("P01{run}.edf")),
        )
        .unwrap();
    }
    let out = rig.dir.join("out");
    let run = std::process::Command::new(env!("CARGO_BIN_EXE_softbci"))
        .args([
            "experiment",
            "setpoint",
            "--participant",
            "eeg",
            "--eeg-dir",
        ])
        .arg(&subject)
        .args([
            "--eeg-classes",
            "cue/rest=rest,cue/imagery=imagery",
            "--eeg-train-runs",
            "R01",
            "--eeg-play-runs",
            "R02",
            "--steps",
            "2",
            "--step-secs",
            "20",
            "--no-figures",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    let v = experiment_report(&run, &out);
    let num = |p: &str| v.pointer(p).and_then(serde_json::Value::as_f64);
    // The simulated participant's synthetic EEG decodes well (CV ≈ 0.87 in docs/results.md).
    let cv = num("/calibration_cv_balanced_accuracy").unwrap();
    assert!(cv > 0.7, "calibration CV {cv}");
    // 10 trials per class of the play session: each class's epochs were found (each lasts
    // until the cue page's next annotation, ≈ 0.75 s after the 0.5 s trim) and played, reused
    // cyclically over the 40 s task.
    let rest = num("/settings/eeg/rest_available_secs").unwrap();
    let imagery = num("/settings/eeg/imagery_available_secs").unwrap();
    assert!(rest > 5.0 && imagery > 5.0, "{rest} {imagery}");
    let played =
        num("/eeg_play/rest/played_secs").unwrap() + num("/eeg_play/imagery/played_secs").unwrap();
    assert!(played > 40.0 && played < 44.5, "{played}");
    assert!(num("/online/imagery_labels").unwrap() > 100.0);
    let sr = num("/success_rate").unwrap();
    assert!((0.0..=1.0).contains(&sr), "{sr}");
}

/// A short study: one imagery calibration of 2 trials per class, nine 1 s setpoints, a 2 s ADL.
const SHORT_STUDY: &str = r#"{"participant":"P07","protocol":"short","steps":[
    {"id":"calibrate_imagery","kind":"imagery_calibration","trials_per_class":2,"seed":5},
    {"id":"setpoints","kind":"setpoint_regulation","step_secs":1},
    {"id":"adl","kind":"adl_task","duration_secs":2}]}"#;

const CONFLICT: StatusCode = StatusCode::CONFLICT;
const UNPROCESSABLE: StatusCode = StatusCode::UNPROCESSABLE_ENTITY;
const NEXT_CAL: &str = r#"{"step":"calibrate_imagery"}"#;

const SPED_UP_LABEL: &str = "[server]\nclock_speed = 50.0\n[sources]\nparticipant = \"label\"\n\
[session]\nautostart = \"none\"\ndemo_decoder = false\n";

async fn study(rig: &Rig) -> serde_json::Value {
    let (s, v) = call(rig, "GET", "/api/study", None).await;
    assert_eq!(s, StatusCode::OK, "{v}");
    v
}

async fn next(rig: &Rig, step: &str) -> (StatusCode, serde_json::Value) {
    let body = serde_json::json!({ "step": step }).to_string();
    call(rig, "POST", "/api/study/next", Some(&body)).await
}

/// Sends a request that must be refused with `status`, its message containing `says`.
async fn refused(rig: &Rig, path: &str, body: &str, status: StatusCode, says: &str) {
    let (s, e) = call(rig, "POST", path, Some(body)).await;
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
    let (s, started) = call(&rig, "POST", "/api/study", Some(r#"{"participant":"P07"}"#)).await;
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
    let (s, free) = call(
        &rig,
        "POST",
        "/api/sessions",
        Some(r#"{"kind":"free_control"}"#),
    )
    .await;
    assert_eq!(s, StatusCode::CREATED, "{free}");
    let running = free["folder"].as_str().unwrap();
    refused(&rig, "/api/study/next", NEXT_CAL, CONFLICT, running).await;
    assert_eq!(study(&rig).await, started);
    let (_, state) = call(&rig, "GET", "/api/state", None).await;
    assert_eq!(
        state["session"]["folder"], free["folder"],
        "the running session kept"
    );
    // Skipping needs a reason; with one it is recorded.
    let no_reason = r#"{"step":"calibrate_imagery","reason":""}"#;
    refused(&rig, "/api/study/skip", no_reason, UNPROCESSABLE, "reason").await;
    let (s, skipped) = call(
        &rig,
        "POST",
        "/api/study/skip",
        Some(r#"{"step":"calibrate_imagery","reason":"cap not fitted"}"#),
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
    let (s, started) = call(&rig, "POST", "/api/study", Some(SHORT_STUDY)).await;
    assert_eq!(s, StatusCode::CREATED, "{started}");
    let id = started["id"].as_str().unwrap().to_owned();
    let (s, running) = next(&rig, "calibrate_imagery").await;
    assert_eq!(s, StatusCode::OK, "{running}");
    assert_eq!(running["steps"][0]["status"], "running");
    let cal = running["steps"][0]["sessions"][0]
        .as_str()
        .unwrap()
        .to_owned();
    // Running: the step cannot be started again, nor skipped.
    refused(&rig, "/api/study/next", NEXT_CAL, CONFLICT, "is running").await;
    wait_until_done(&rig, &cal, Duration::from_secs(60)).await;
    let done = study(&rig).await;
    assert_eq!(done["steps"][0]["status"], "done", "{done}");
    assert_eq!(done["next"], 1);
    let (s, running) = next(&rig, "setpoints").await;
    assert_eq!(s, StatusCode::OK, "{running}");
    let setpoints = running["steps"][1]["sessions"][0]
        .as_str()
        .unwrap()
        .to_owned();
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
    let (s, running) = next(&rig, "adl").await;
    assert_eq!(s, StatusCode::OK, "{running}");
    let adl = running["steps"][2]["sessions"][0]
        .as_str()
        .unwrap()
        .to_owned();
    wait_until_done(&rig, &adl, Duration::from_secs(60)).await;
    let end = study(&rig).await;
    assert_eq!(end["complete"], true, "{end}");
    assert_eq!(end["next"], serde_json::Value::Null);
    // Once complete, a new study may start; the old file stays.
    let (s, second) = call(&rig, "POST", "/api/study", Some(r#"{"participant":"P08"}"#)).await;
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
    let (s, started) = call(&rig, "POST", "/api/study", Some(&body)).await;
    assert_eq!(s, StatusCode::CREATED, "{started}");
    let (s, running) = next(&rig, "calibrate_imagery").await;
    assert_eq!(s, StatusCode::OK, "{running}");
    let first = running["steps"][0]["sessions"][0]
        .as_str()
        .unwrap()
        .to_owned();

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
    assert_eq!(m.status, "incomplete");
    assert_eq!(m.participant.as_deref(), Some("P07"));
    let (_, list) = call(&rig, "GET", "/api/sessions", None).await;
    assert_eq!(list.as_array().unwrap().len(), 2, "{list}");
}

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
    let (s, info) = call(
        &rig,
        "POST",
        "/api/sessions",
        Some(r#"{"kind":"setpoint_regulation","step_secs":8}"#),
    )
    .await;
    assert_eq!(s, StatusCode::CREATED, "{info}");
    let folder = info["folder"].as_str().unwrap().to_owned();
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
        match (step.response_time_s, hand) {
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
    assert_eq!(cr.status, "incomplete");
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
        m.time_to_first_spray_s,
        recorded["report"]["time_to_first_spray_s"].as_f64()
    );
    assert_eq!(
        m.spray_duration_s,
        recorded["report"]["spray_duration_s"].as_f64()
    );
    assert!(m.setpoint.is_none());
    let (s, _, page) = get_page(&rig, &format!("/api/sessions/{adl}/report")).await;
    assert_eq!(s, StatusCode::OK);
    assert!(page.contains("data-metric=\"time_to_first_spray_s\""));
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
