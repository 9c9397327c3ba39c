//! Recordings: calibrate, train, accept and drive, then replay identically; a recording opens in
//! MNE and serves the real-EEG participant.

use std::time::Duration;

use axum::http::StatusCode;

use super::{SPED_UP_SIGNAL, call, post, record_session, rig, start_session, wait_until_done};
use crate::support::experiment_report;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn calibrate_train_accept_and_drive_then_replay_identically() {
    let rig = rig("flow", SPED_UP_SIGNAL);
    // Imagery calibration, 20 trials per class (≈ 4 min of session, ≈ 5 s at ×50).
    let imagery = start_session(
        &rig,
        r#"{"kind":"imagery_calibration","trials_per_class":20,"seed":3,"note":"P01"}"#,
    )
    .await;
    // A second session while one runs: 409 with a message, nothing lost.
    let (s, err) = post(&rig, "/api/sessions", r#"{"kind":"free_control"}"#).await;
    assert_eq!(s, StatusCode::CONFLICT);
    assert!(err["error"].as_str().unwrap().contains(&imagery), "{err}");
    wait_until_done(&rig, &imagery, Duration::from_secs(60)).await;
    let jaw = record_session(
        &rig,
        r#"{"kind":"jaw_calibration","trials_per_class":10,"seed":4}"#,
    )
    .await;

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
    let (s, e) = post(&rig, "/api/train", &format!(r#"{{"imagery":["{jaw}"]}}"#)).await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY);
    assert!(
        e["error"].as_str().unwrap().contains("jaw_calibration"),
        "{e}"
    );
    // A folder that is not a session is not found.
    let (s, e) = post(&rig, "/api/train", r#"{"imagery":["nope"]}"#).await;
    assert_eq!(s, StatusCode::NOT_FOUND, "{e}");
    let (s, e) = post(&rig, "/api/train", "{}").await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{e}");

    // Class priors: a name that does not exist is refused and names the field; `empirical` is
    // honoured and stored with the model; the default is balanced.
    let with_prior = |prior: &str| format!(r#"{{"imagery":["{imagery}"],"prior":"{prior}"}}"#);
    let (s, e) = post(&rig, "/api/train", &with_prior("uniform")).await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{e}");
    assert!(e["error"].as_str().unwrap().contains("prior"), "{e}");
    let (s, emp) = post(&rig, "/api/train", &with_prior("empirical")).await;
    assert_eq!(s, StatusCode::OK, "{emp}");
    assert_eq!(emp["report"]["config"]["prior"], "empirical");

    let body = format!(r#"{{"imagery":["{imagery}"],"jaw":["{jaw}"]}}"#);
    let (s, trained) = post(&rig, "/api/train", &body).await;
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
    let (s, model) = post(
        &rig,
        "/api/model/accept",
        &format!(r#"{{"training_id":"{id}"}}"#),
    )
    .await;
    assert_eq!(s, StatusCode::OK, "{model}");
    assert_eq!(model["source"], id.as_str());
    assert_eq!(model["imagery"], true);

    // Free control with a goal: the accepted decoder moves the attractor.
    let free = start_session(&rig, r#"{"kind":"free_control"}"#).await;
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
        let folder = record_session(
            &rig,
            &format!(
                r#"{{"kind":"imagery_calibration","trials_per_class":{trials},"seed":{seed}}}"#
            ),
        )
        .await;
        std::fs::copy(
            rig.dir.join(&folder).join("eeg.edf"),
            subject.join(format!("P01{run}.edf")),
        )
        .unwrap();
    }
    let out = rig.dir.join("out");
    let v = experiment_report(
        &[
            "experiment",
            "setpoint",
            "--participant",
            "eeg",
            "--eeg-dir",
            subject.to_str().unwrap(),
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
        ],
        &out,
    );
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
