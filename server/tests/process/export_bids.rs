//! `softbci export bids` on sessions written by the real recorder: the dataset passes the BIDS
//! validator's rules that apply offline (checked here) and MNE-BIDS reads it back with the
//! recorded EEG and events; bad input is refused with a message and nothing is written.

use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::json;
use softbci_server::journal::Entry;
use softbci_server::record::{RecMsg, Recorder, SessionSpec};
use softbci_server::wire::SessionKind;

use crate::common;

const FS: f64 = 125.0;

/// Records a session of `kind` with `seconds` of EEG (a ramp per channel, µV) and a cue every
/// second from t = 0.5 s; returns its folder. `close` false leaves it recording.
fn record(
    root: &Path,
    kind: SessionKind,
    seconds: usize,
    close: bool,
) -> (PathBuf, Option<Recorder>) {
    record_for(root, kind, seconds, close, None)
}

/// [`record`], the manifest naming `participant` (a session of a study).
fn record_for(
    root: &Path,
    kind: SessionKind,
    seconds: usize,
    close: bool,
    participant: Option<&str>,
) -> (PathBuf, Option<Recorder>) {
    let study = participant.map(|_| softbci_server::record::StudyRef {
        id: "20261218-100000-P02".into(),
        protocol: "paper".into(),
        step: kind.to_string(),
        index: 0,
    });
    let spec = SessionSpec {
        kind,
        note: Some("export test".into()),
        settings: json!({}),
        eeg_rate_hz: FS,
        model_json: None,
        participant: participant.map(str::to_owned),
        study,
    };
    let t0 = 10.0;
    let mut rec = Recorder::start(root, spec, t0).unwrap();
    let n = seconds * FS as usize;
    if n > 0 {
        let frames: Vec<[f64; 3]> = (0..n)
            .map(|i| [i as f64 * 0.1, -(i as f64) * 0.2, 5.0])
            .collect();
        for (k, chunk) in frames.chunks(25).enumerate() {
            let t_first = t0 + (k * 25) as f64 / FS;
            rec.send(RecMsg::Eeg {
                t_secs: t_first + 0.2,
                t_first_secs: t_first,
                frames: chunk.to_vec(),
            });
        }
    }
    for s in 0..seconds {
        let class = if s % 2 == 0 { "imagery" } else { "rest" };
        rec.send(RecMsg::Line(Entry::Marker {
            t_secs: t0 + 0.5 + s as f64,
            kind: "cue".into(),
            text: format!("cue/{class}"),
            detail: json!({ "class": class }),
        }));
    }
    let folder = rec.folder().to_owned();
    if close {
        rec.close(true).expect("manifest");
        (folder, None)
    } else {
        // Let the recorder thread write the manifest and the first EEG.
        std::thread::sleep(std::time::Duration::from_millis(300));
        (folder, Some(rec))
    }
}

fn export(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_softbci"))
        .args(["export", "bids"])
        .args(args)
        .env_remove("RUST_LOG")
        .output()
        .unwrap()
}

fn tsv(path: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header: Vec<String> = lines
        .next()
        .unwrap()
        .split('\t')
        .map(str::to_owned)
        .collect();
    let rows: Vec<Vec<String>> = lines
        .map(|l| l.split('\t').map(str::to_owned).collect())
        .collect();
    for r in &rows {
        assert_eq!(
            r.len(),
            header.len(),
            "{}: row {r:?} vs {header:?}",
            path.display()
        );
    }
    (header, rows)
}

/// The validator's rules that need no network: required files, filename entities matching
/// their folders, sidecar required fields and types, the TSV columns.
fn validate_offline(root: &Path, sub: &str) -> Vec<(String, String)> {
    let desc: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(root.join("dataset_description.json")).unwrap(),
    )
    .unwrap();
    assert!(
        desc["Name"].is_string() && desc["BIDSVersion"].is_string(),
        "{desc}"
    );
    let (h, rows) = tsv(&root.join("participants.tsv"));
    assert_eq!(h[0], "participant_id");
    assert_eq!(rows, [vec![format!("sub-{sub}")]]);
    let label = |s: &str| !s.is_empty() && s.chars().all(|c| c.is_ascii_alphanumeric());
    let mut sessions = Vec::new();
    let sub_dir = root.join(format!("sub-{sub}"));
    let mut ses_dirs: Vec<_> = std::fs::read_dir(&sub_dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    ses_dirs.sort();
    for ses_dir in ses_dirs {
        let ses_name = ses_dir.file_name().unwrap().to_string_lossy().into_owned();
        let ses = ses_name.strip_prefix("ses-").expect("ses-<label> folder");
        assert!(label(ses), "{ses_name}");
        let eeg = ses_dir.join("eeg");
        let mut names: Vec<String> = std::fs::read_dir(&eeg)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        assert_eq!(names.len(), 4, "{names:?}");
        let mut stem = None;
        for n in &names {
            // sub-<label>_ses-<label>_task-<label>_<suffix>.<ext>, entities in this order.
            let parts: Vec<&str> = n.split('_').collect();
            assert_eq!(parts.len(), 4, "{n}");
            assert_eq!(parts[0], format!("sub-{sub}"), "{n}");
            assert_eq!(parts[1], ses_name, "{n}");
            let task = parts[2].strip_prefix("task-").expect("task entity");
            assert!(label(task), "{n}");
            assert!(
                ["eeg.edf", "eeg.json", "channels.tsv", "events.tsv"].contains(&parts[3]),
                "{n}"
            );
            let s = parts[..3].join("_");
            assert!(
                stem.get_or_insert(s.clone()) == &s,
                "one recording per folder: {names:?}"
            );
        }
        let stem = stem.unwrap();
        let sidecar: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(eeg.join(format!("{stem}_eeg.json"))).unwrap(),
        )
        .unwrap();
        for key in [
            "TaskName",
            "SamplingFrequency",
            "PowerLineFrequency",
            "EEGReference",
            "SoftwareFilters",
        ] {
            assert!(!sidecar[key].is_null(), "{key} missing: {sidecar}");
        }
        assert!(sidecar["TaskName"].is_string() && sidecar["EEGReference"].is_string());
        assert!(sidecar["SamplingFrequency"].as_f64().unwrap() > 0.0);
        assert!(
            sidecar["PowerLineFrequency"].is_number() || sidecar["PowerLineFrequency"] == "n/a"
        );
        assert!(sidecar["SoftwareFilters"].is_object() || sidecar["SoftwareFilters"] == "n/a");
        let (h, rows) = tsv(&eeg.join(format!("{stem}_channels.tsv")));
        assert_eq!(h[..3], ["name", "type", "units"], "channels.tsv columns");
        assert!(
            rows.iter().all(|r| r[1] == "EEG" && r[2] == "µV"),
            "{rows:?}"
        );
        let (h, rows) = tsv(&eeg.join(format!("{stem}_events.tsv")));
        assert_eq!(h[..2], ["onset", "duration"], "events.tsv columns");
        assert!(h.contains(&"trial_type".to_owned()), "{h:?}");
        let onsets: Vec<f64> = rows.iter().map(|r| r[0].parse().unwrap()).collect();
        assert!(onsets.windows(2).all(|w| w[0] <= w[1]) && onsets.iter().all(|&o| o >= 0.0));
        assert!(
            rows.iter()
                .all(|r| r[1] == "n/a" || r[1].parse::<f64>().unwrap() >= 0.0)
        );
        sessions.push((
            ses.to_owned(),
            stem.rsplit("task-").next().unwrap().to_owned(),
        ));
    }
    sessions
}

const MNE_BIDS: &str = r#"
import json, sys
import mne, mne_bids
mne.set_log_level("ERROR")
root, sub, sessions = sys.argv[1], sys.argv[2], json.loads(sys.argv[3])
out = []
for ses, task in sessions:
    bp = mne_bids.BIDSPath(subject=sub, session=ses, task=task, datatype="eeg",
                           suffix="eeg", extension=".edf", root=root)
    raw = mne_bids.read_raw_bids(bp, verbose=False)
    data = raw.get_data()
    out.append({
        "sfreq": float(raw.info["sfreq"]),
        "line_freq": raw.info["line_freq"],
        "ch_names": raw.ch_names,
        "ch_types": raw.get_channel_types(),
        "n_times": int(raw.n_times),
        "uv_at_100": (data[:, 100] * 1e6).tolist(),
        "annotations": [[float(a["onset"]), a["description"]] for a in raw.annotations],
    })
print(json.dumps(out))
"#;

#[test]
fn export_bids_writes_a_dataset_that_passes_offline_rules_and_mne_bids_reads_back() {
    let dir = common::temp_dir("bids");
    let recordings = dir.join("recordings");
    let (imagery, _) = record(&recordings, SessionKind::ImageryCalibration, 4, true);
    let (jaw, _) = record(&recordings, SessionKind::JawCalibration, 3, true);
    let out = dir.join("dataset");
    let o = export(&[
        imagery.to_str().unwrap(),
        jaw.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--participant",
        "P01",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let sessions = validate_offline(&out, "P01");
    assert_eq!(
        sessions,
        [
            ("1".to_owned(), "imagerycalibration".to_owned()),
            ("2".to_owned(), "jawcalibration".to_owned())
        ]
    );
    let r = Command::new(common::python())
        .args([
            "-c",
            MNE_BIDS,
            out.to_str().unwrap(),
            "P01",
            &json!(sessions).to_string(),
        ])
        .output()
        .expect("run python3 (needs mne-bids: scripts/requirements-test.txt)");
    assert!(
        r.status.success(),
        "MNE-BIDS could not read the dataset:\n{}",
        String::from_utf8_lossy(&r.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    for (i, (seconds, folder)) in [(4usize, &imagery), (3, &jaw)].into_iter().enumerate() {
        let s = &v[i];
        // The file holds the samples plus the stated zero padding of its last record (here a
        // whole record: the last cue came after the last sample and needs one).
        let padding = softbci_server::record::Manifest::read(folder)
            .unwrap()
            .eeg
            .tail_padding_samples as usize;
        assert_eq!(s["sfreq"], FS, "{s}");
        assert_eq!(s["line_freq"], 50.0, "{s}");
        assert_eq!(
            s["ch_names"],
            json!(["EEG FC3-CP3", "EEG FCz-CPz", "EEG FC4-CP4"]),
            "{s}"
        );
        assert_eq!(s["ch_types"], json!(["eeg", "eeg", "eeg"]), "{s}");
        assert_eq!(s["n_times"], seconds * FS as usize + padding, "{s}");
        // Sample 100 as recorded: 10.0, −20.0, 5.0 µV, stored in steps of 0.1 µV.
        let uv: Vec<f64> = serde_json::from_value(s["uv_at_100"].clone()).unwrap();
        for (got, want) in uv.iter().zip([10.0, -20.0, 5.0]) {
            assert!((got - want).abs() <= 0.05 + 1e-9, "{uv:?}");
        }
        // Every cue, at its onset (0.5 s + k) within one sample.
        let cues: Vec<(f64, String)> = s["annotations"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|a| a[1].as_str().unwrap().starts_with("cue/"))
            .map(|a| (a[0].as_f64().unwrap(), a[1].as_str().unwrap().to_owned()))
            .collect();
        assert_eq!(cues.len(), seconds, "{s}");
        for (k, (onset, text)) in cues.iter().enumerate() {
            assert!((onset - (0.5 + k as f64)).abs() <= 1.0 / FS, "{cues:?}");
            assert_eq!(
                text,
                if k % 2 == 0 {
                    "cue/imagery"
                } else {
                    "cue/rest"
                }
            );
        }
    }
}

#[test]
fn export_bids_refuses_bad_input_with_a_message_and_writes_nothing() {
    let dir = common::temp_dir("bids-bad");
    let recordings = dir.join("recordings");
    let (good, _) = record(&recordings, SessionKind::ImageryCalibration, 2, true);
    let (no_eeg, _) = record(&recordings, SessionKind::FreeControl, 0, true);
    let (live, recorder) = record(&recordings, SessionKind::SetpointRegulation, 2, false);
    let out = dir.join("dataset");
    let cases: [(Vec<&str>, &str); 3] = [
        (vec![no_eeg.to_str().unwrap()], "has no EEG"),
        (
            vec![good.to_str().unwrap(), live.to_str().unwrap()],
            "still recording",
        ),
        (vec![good.to_str().unwrap()], "--participant"),
    ];
    for (i, (sessions, message)) in cases.iter().enumerate() {
        let mut args = sessions.clone();
        args.extend(["--out", out.to_str().unwrap(), "--participant"]);
        args.push(if i == 2 { "P-01" } else { "P01" });
        let o = export(&args);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "refused: {args:?}");
        assert!(stderr.contains(message), "{message:?} in {stderr}");
        assert!(!out.exists(), "nothing written for {args:?}");
    }
    drop(recorder);
    // An existing non-empty output is never written over.
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("keep.txt"), "mine").unwrap();
    let o = export(&[
        good.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--participant",
        "P01",
    ]);
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("not empty"),
        "{o:?}"
    );
    let left: Vec<_> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(left, ["keep.txt"]);
    assert_eq!(
        std::fs::read_to_string(out.join("keep.txt")).unwrap(),
        "mine"
    );
    // No staging folder is left beside it.
    let siblings: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert!(
        siblings
            .iter()
            .all(|n| !n.to_string_lossy().contains("partial")),
        "{siblings:?}"
    );
}

#[test]
fn export_bids_names_the_subject_after_the_manifests_participant() {
    let dir = common::temp_dir("bids-participant");
    let recordings = dir.join("recordings");
    let (a, _) = record_for(
        &recordings,
        SessionKind::ImageryCalibration,
        2,
        true,
        Some("P02"),
    );
    let (b, _) = record_for(
        &recordings,
        SessionKind::JawCalibration,
        2,
        true,
        Some("P02"),
    );
    let (other, _) = record_for(
        &recordings,
        SessionKind::SetpointRegulation,
        2,
        true,
        Some("P03"),
    );
    let (plain, _) = record(&recordings, SessionKind::FreeControl, 2, true);
    let out = dir.join("dataset");
    let path = |p: &PathBuf| p.to_str().unwrap().to_owned();
    // Refused, nothing written: another code than the manifests', two participants at once,
    // sessions outside a study without --participant.
    for (args, message) in [
        (
            vec![path(&a), "--participant".into(), "P09".into()],
            "recorded for participant P02, not P09",
        ),
        (
            vec![path(&a), path(&other)],
            "export one participant at a time",
        ),
        (vec![path(&plain)], "--participant CODE"),
    ] {
        let mut args = args;
        args.extend(["--out".into(), path(&out)]);
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let o = export(&args);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "refused: {args:?}");
        assert!(stderr.contains(message), "{message:?} in {stderr}");
        assert!(!out.exists(), "nothing written for {args:?}");
    }
    // The study's sessions: sub-P02, with no --participant (and with the same one).
    let o = export(&[&path(&a), &path(&b), "--out", &path(&out)]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let sessions = validate_offline(&out, "P02");
    assert_eq!(sessions.len(), 2);
    let again = dir.join("again");
    let o = export(&[&path(&a), "--out", &path(&again), "--participant", "P02"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(again.join("sub-P02").is_dir());
    // The EDF+ header names the code as the patient (sex, birthdate, name not given).
    let header = std::fs::read(a.join("eeg.edf")).unwrap();
    assert_eq!(
        String::from_utf8_lossy(&header[8..88]).trim_end(),
        "P02 X X X"
    );
}
