//! `kill -9` during a recording: what was flushed is readable (our reader with `recover`, and
//! MNE), it is exactly the EEG that was streamed (no gap, no duplicate, no padding), the events
//! and the EDF+ annotations agree, and the next start marks the session incomplete.
//!
//! The EEG comes from `[sources] eeg = "replay"` of a crafted EDF file whose channel 0 encodes
//! the sample index, so every recorded sample can be traced back to the sample that was sent.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant, SystemTime};

use softbci_hardware::edf::{self, EdfDateTime, EdfWriter, ReadOptions, SignalSpec, WriterConfig};

use crate::common::{self, Launch, TOKEN, http, state, toml_path, wait_state};

const RATE_HZ: usize = 125;
/// Length of the crafted replay file, s (longer than the test runs: the index never wraps).
const REPLAY_SECS: usize = 200;
/// Resolution of the recorder's EEG signals, µV (softbci_server::record::EEG_RESOLUTION_UV).
const RESOLUTION_UV: f64 = 0.1;

/// The crafted signal: channel 0 counts samples in 0.1 µV steps, the others are deterministic
/// patterns.
fn pattern(k: usize) -> [f64; 3] {
    [
        -1200.0 + 0.1 * k as f64,
        ((k * 37) % 2000) as f64 * 0.5 - 500.0,
        ((k * 11) % 701) as f64 - 350.0,
    ]
}

fn write_replay(path: &Path) {
    let mut w = EdfWriter::create(
        path,
        &WriterConfig {
            patient: "X X X X".into(),
            recording: "crafted X X".into(),
            start: EdfDateTime {
                year: 2026,
                month: 1,
                day: 2,
                hour: 3,
                minute: 4,
                second: 5,
            },
            record_duration_secs: 1.0,
            signals: ["EEG FC3-CP3", "EEG FCz-CPz", "EEG FC4-CP4"]
                .iter()
                .map(|l| SignalSpec::eeg_uv_levels(l, RESOLUTION_UV, RATE_HZ))
                .collect(),
            annotation_bytes_per_record: 64,
        },
    )
    .unwrap();
    let frames: Vec<f64> = (0..REPLAY_SECS * RATE_HZ).flat_map(pattern).collect();
    w.write_frames(&frames).unwrap();
    w.finish().unwrap();
}

const MNE_SCRIPT: &str = r#"
import json, sys
import mne
raw = mne.io.read_raw_edf(sys.argv[1], preload=True, verbose="error")
data = raw.get_data() * 1e6
print(json.dumps({
    "n_times": int(raw.n_times),
    "sfreq": float(raw.info["sfreq"]),
    "ch_names": raw.ch_names,
    "data": [[float(v) for v in row] for row in data],
    "annotations": [[float(a["onset"]), a["description"]] for a in raw.annotations],
}))
"#;

fn mne_read(path: &Path) -> serde_json::Value {
    let py = common::python();
    let out = std::process::Command::new(&py)
        .arg("-c")
        .arg(MNE_SCRIPT)
        .arg(path)
        .output()
        .unwrap_or_else(|e| {
            panic!("cannot run `{py}` ({e}): set SOFTBCI_PYTHON or run ./scripts/test")
        });
    assert!(
        out.status.success(),
        "MNE could not read {} (needs mne: `{py} -m pip install -r scripts/requirements-test.txt`): {}",
        path.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

fn only_session(root: &Path) -> PathBuf {
    let dirs: Vec<PathBuf> = std::fs::read_dir(root)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_dir())
        .collect();
    assert_eq!(dirs.len(), 1, "{dirs:?}");
    dirs[0].clone()
}

#[test]
fn kill_9_during_a_recording_loses_at_most_the_unflushed_tail() {
    let dir = common::temp_dir("kill9");
    let replay = dir.join("replay.edf");
    write_replay(&replay);
    let recordings = dir.join("recordings");
    let config = dir.join("softbci.toml");
    std::fs::write(
        &config,
        format!(
            "[sources]\neeg = \"replay\"\n[eeg.replay]\nfile = {}\nloop_playback = false\n\
             [session]\nautostart = \"none\"\n",
            toml_path(&replay)
        ),
    )
    .unwrap();
    let args = vec![
        "--config".to_owned(),
        config.display().to_string(),
        "--bind".to_owned(),
        "127.0.0.1:0".to_owned(),
        "--recordings".to_owned(),
        recordings.display().to_string(),
    ];
    let mut server = common::spawn(
        Launch {
            args: args.clone(),
            ..Launch::default()
        },
        Duration::from_secs(60),
    );
    let started = http(
        server.addr,
        "POST",
        "/api/sessions",
        Some(TOKEN),
        Some(r#"{"kind":"imagery_calibration","trials_per_class":5,"seed":3}"#),
    );
    assert_eq!(started.status, 201, "{}", started.body);
    let folder = started.json()["folder"].as_str().unwrap().to_owned();
    // Long enough for several flushes and the first trial's cue on disk: the run starts with
    // 5 s of rest, then fixation, beep (+2 s) and cue (+3 s, at 8 s); up to 2 s are unflushed.
    let s = wait_state(server.addr, Duration::from_secs(40), "12 s of EEG", |s| {
        s["session"]["eeg_samples"].as_u64().unwrap_or(0) >= 12 * RATE_HZ as u64
    });
    assert_eq!(s["session"]["folder"], folder.as_str());
    let before_kill = state(server.addr);
    let sent_samples = before_kill["session"]["eeg_samples"].as_u64().unwrap();
    server.kill9();
    let killed_at = SystemTime::now();
    let sent_samples_max = sent_samples + 3; // the snapshot is ≤ 1 tick old (2.5 samples)

    let session = only_session(&recordings);
    assert!(session.ends_with(&folder));
    let manifest_path = session.join("manifest.json");
    let since_flush = killed_at
        .duration_since(
            std::fs::metadata(&manifest_path)
                .unwrap()
                .modified()
                .unwrap(),
        )
        .unwrap_or_default();
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&manifest_path).unwrap()).unwrap();
    assert_eq!(manifest["status"], "recording", "nobody closed it");
    let flushed_samples = manifest["eeg"]["samples"].as_u64().unwrap();
    let t0 = manifest["t0_engine_secs"].as_f64().unwrap();
    let flushed_until = t0 + manifest["duration_secs"].as_f64().unwrap();

    // --- EEG: our reader, tolerant of a header count that lags the data --------------------
    let file = edf::read_edf_with(session.join("eeg.edf"), ReadOptions { recover: true }).unwrap();
    let chans: Vec<&[f64]> = ["EEG FC3-CP3", "EEG FCz-CPz", "EEG FC4-CP4"]
        .iter()
        .map(|l| file.signal(l).unwrap().samples.as_slice())
        .collect();
    let n = chans[0].len();
    assert!(chans.iter().all(|c| c.len() == n));
    // Complete 1 s records reach the file at each flush: everything the writer had at its last
    // flush is there except the record it was still filling.
    let whole_records = flushed_samples / RATE_HZ as u64 * RATE_HZ as u64;
    assert!(
        n as u64 >= whole_records,
        "EDF has {n} samples, the last flush had {flushed_samples} ({whole_records} in whole records)"
    );
    assert!(n as u64 <= sent_samples_max);
    // Every sample on disk is the one streamed, in order, without gaps or padding.
    let k0 = ((chans[0][0] + 1200.0) / 0.1).round() as usize;
    for i in 0..n {
        let want = pattern(k0 + i);
        for (c, (chan, want)) in chans.iter().zip(want).enumerate() {
            assert!(
                (chan[i] - want).abs() < 0.06,
                "sample {i} channel {c}: {} on disk, {want} streamed",
                chan[i]
            );
        }
    }
    let lost = sent_samples_max.saturating_sub(n as u64);
    eprintln!(
        "kill -9: {sent_samples} samples sent, {flushed_samples} at the last flush \
         ({:.2} s before the kill), {n} readable; lost {lost} samples ({:.2} s)",
        since_flush.as_secs_f64(),
        lost as f64 / RATE_HZ as f64
    );
    assert!(
        since_flush < Duration::from_millis(1500),
        "the last flush was {since_flush:?} before the kill (flushes are ≤ 1 s apart)"
    );
    // At most the flush interval (1 s) plus the record being filled (1 s), with scheduling slack.
    assert!(lost <= (2.5 * RATE_HZ as f64) as u64, "lost {lost} samples");

    // --- events: every complete line parses; they reach the last flush ---------------------
    let text = std::fs::read_to_string(session.join("events.jsonl")).unwrap();
    let mut lines: Vec<&str> = text.split('\n').collect();
    let tail = lines.pop().unwrap_or(""); // after the last newline: empty or a torn line
    let events: Vec<serde_json::Value> = lines
        .iter()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}")))
        .collect();
    assert!(tail.len() < 4096, "at most one torn line");
    let last_t = events
        .iter()
        .filter_map(|e| e["t_secs"].as_f64())
        .fold(f64::NEG_INFINITY, f64::max);
    assert!(
        last_t >= flushed_until - 1e-9,
        "events end at {last_t}, the last flush had {flushed_until}"
    );
    let eeg_lines: u64 = events
        .iter()
        .filter(|e| e["type"] == "eeg")
        .map(|e| e["samples"].as_u64().unwrap())
        .sum();
    assert!(
        eeg_lines >= flushed_samples,
        "{eeg_lines} < {flushed_samples}"
    );
    // Markers older than the file's last whole second are annotations of the EDF+ file too
    // (an annotation rides in the next record encoded).
    let edf_secs = n as f64 / RATE_HZ as f64;
    let markers: Vec<(f64, String)> = events
        .iter()
        .filter(|e| e["type"] == "marker")
        .map(|e| {
            (
                e["t_secs"].as_f64().unwrap() - t0,
                e["text"].as_str().unwrap().to_owned(),
            )
        })
        .collect();
    let cues = markers
        .iter()
        .filter(|(_, t)| t.starts_with("cue/"))
        .count();
    assert!(
        markers.iter().any(|(t, _)| *t < edf_secs - 1.0) && cues >= 1,
        "the test needs markers on disk: {markers:?}"
    );
    for (onset, text) in markers.iter().filter(|(t, _)| *t < edf_secs - 1.0) {
        assert!(
            file.annotations
                .iter()
                .any(|a| a.text == *text && (a.onset_secs - onset.max(0.0)).abs() < 1e-3),
            "marker {text:?} at {onset} s is not in the EDF+ annotations {:?}",
            file.annotations
        );
    }
    for a in &file.annotations {
        assert!(
            markers
                .iter()
                .any(|(t, m)| *m == a.text && (t.max(0.0) - a.onset_secs).abs() < 1e-3),
            "EDF+ annotation {a:?} is not in events.jsonl"
        );
    }

    // --- MNE reads the same file ------------------------------------------------------------
    let mne = mne_read(&session.join("eeg.edf"));
    assert_eq!(mne["n_times"].as_u64().unwrap(), n as u64);
    assert_eq!(mne["sfreq"].as_f64().unwrap(), RATE_HZ as f64);
    for (c, ch) in chans.iter().enumerate() {
        let row = mne["data"][c].as_array().unwrap();
        assert_eq!(row.len(), n);
        for (i, v) in row.iter().enumerate() {
            assert!(
                (v.as_f64().unwrap() - ch[i]).abs() < 1e-3,
                "MNE channel {c} sample {i}"
            );
        }
    }
    let mne_ann: Vec<String> = mne["annotations"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a[1].as_str().unwrap().to_owned())
        .collect();
    let ours: Vec<String> = file.annotations.iter().map(|a| a.text.clone()).collect();
    assert_eq!(mne_ann, ours);

    // --- the next start marks it incomplete ---------------------------------------------------
    let started_again = Instant::now();
    let mut server = common::spawn(
        Launch {
            args,
            ..Launch::default()
        },
        Duration::from_secs(60),
    );
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&manifest_path).unwrap()).unwrap();
    assert_eq!(m["status"], "incomplete");
    let list = http(server.addr, "GET", "/api/sessions", None, None).json();
    let listed = list
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["folder"] == folder.as_str())
        .unwrap();
    assert_eq!(listed["status"], "incomplete");
    assert_eq!(listed["eeg_samples"].as_u64().unwrap(), flushed_samples);
    let one = http(
        server.addr,
        "GET",
        &format!("/api/sessions/{folder}"),
        None,
        None,
    );
    assert_eq!(one.json()["status"], "incomplete");
    assert!(server.terminate(Duration::from_secs(20)), "graceful stop");
    let out = server.all_output().join("\n");
    assert!(
        out.contains("marked incomplete"),
        "the restart says so: {out}"
    );
    eprintln!("restart and check: {:?}", started_again.elapsed());
    let _ = std::fs::remove_dir_all(&dir);
}
