//! Session recordings: one new folder per session under the recordings folder, never
//! overwriting an old one, holding
//!
//! - `eeg.edf` — the three derivations (µV, 125 Hz) as EDF+ with every marker as an annotation
//!   (opens unchanged in MNE and EDFbrowser);
//! - `events.jsonl` — one JSON object per line: markers, labels, actuation commands, EEG chunk
//!   timing, state snapshots (decimated), operator commands, rejections;
//! - `manifest.json` — kind, times, status, configuration, versions, seeds, decoder;
//! - `model.json` — the decoder in use when the session started, if any.
//!
//! Writes are incremental and flushed at least every [`FLUSH_SECS`], so a crash (even `kill -9`)
//! loses at most that much; the EDF+ file is valid after every flush. The manifest says
//! `"status": "recording"` until the session is closed; a folder still saying so when no server
//! writes it is reported (and, at the next start, rewritten) as `"incomplete"`.
//!
//! The recorder runs on its own named thread behind a bounded queue; the control loop never
//! waits for the disk (a full queue drops the message and counts it in the manifest).

use std::collections::BTreeMap;
use std::fs::{self, File};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::mpsc::{Receiver, RecvTimeoutError, SyncSender, TrySendError, sync_channel};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use serde::{Deserialize, Serialize};
use softbci_core::dsp::Frame;

use crate::journal::Entry;
use crate::wire::SessionKind;
use softbci_hardware::edf::{EdfDateTime, EdfWriter, SignalSpec, WriterConfig};

mod recorder;

pub use recorder::*;

/// Longest time between flushes, s.
pub const FLUSH_SECS: f64 = 1.0;
/// Step between the EEG values the EDF+ file stores, µV.
pub const EEG_RESOLUTION_UV: f64 = 0.1;
/// Physical range of the EEG signals in the EDF+ file, µV: −3276.8 to 3276.7 in steps of exactly
/// [`EEG_RESOLUTION_UV`], so 0 µV (a gap, the padding of the last record) is stored exactly.
pub const EEG_RANGE_UV: f64 = 32768.0 * EEG_RESOLUTION_UV;

/// The EEG signals' physical limits (minimum, maximum), µV, as the EDF+ header stores them.
pub fn eeg_physical_uv() -> (f64, f64) {
    softbci_hardware::edf::writer::zero_exact_limits(EEG_RESOLUTION_UV)
}
/// Names of the three derivations as written.
pub const DERIVATIONS: [&str; 3] = ["FC3-CP3", "FCz-CPz", "FC4-CP4"];
/// Queue between the control loop and the recorder, messages.
const QUEUE: usize = 16_384;

/// Why a recording could not be opened or written.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// A file operation failed.
    #[error("{path}: {source}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// The EDF writer refused.
    #[error("EDF: {0}")]
    Edf(#[from] softbci_hardware::edf::EdfError),
    /// A manifest could not be read.
    #[error("{path}: not a session manifest ({message})")]
    Manifest {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> RecordError + '_ {
    move |source| RecordError::Io {
        path: path.to_owned(),
        source,
    }
}

/// Calendar time in UTC.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct UtcTime {
    /// Year.
    pub year: i64,
    /// Month 1–12.
    pub month: u32,
    /// Day 1–31.
    pub day: u32,
    /// Hour.
    pub hour: u32,
    /// Minute.
    pub minute: u32,
    /// Second.
    pub second: u32,
}

impl UtcTime {
    /// Converts seconds since the Unix epoch (days-from-civil inverse, proleptic Gregorian).
    pub fn from_unix(secs: i64) -> Self {
        let days = secs.div_euclid(86_400);
        let rem = secs.rem_euclid(86_400);
        let z = days + 719_468;
        let era = z.div_euclid(146_097);
        let doe = z.rem_euclid(146_097);
        let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
        let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
        let mp = (5 * doy + 2) / 153;
        let day = (doy - (153 * mp + 2) / 5 + 1) as u32;
        let month = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
        let year = yoe + era * 400 + i64::from(month <= 2);
        Self {
            year,
            month,
            day,
            hour: (rem / 3600) as u32,
            minute: (rem % 3600 / 60) as u32,
            second: (rem % 60) as u32,
        }
    }

    /// Now (the server's wall clock).
    pub fn now() -> Self {
        let secs = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| d.as_secs() as i64);
        Self::from_unix(secs)
    }

    /// RFC 3339, e.g. `2026-12-13T17:59:30Z`.
    pub fn rfc3339(&self) -> String {
        format!(
            "{:04}-{:02}-{:02}T{:02}:{:02}:{:02}Z",
            self.year, self.month, self.day, self.hour, self.minute, self.second
        )
    }

    /// Folder-name stamp, e.g. `20261213-175930`.
    pub fn stamp(&self) -> String {
        format!(
            "{:04}{:02}{:02}-{:02}{:02}{:02}",
            self.year, self.month, self.day, self.hour, self.minute, self.second
        )
    }
}

/// Where a session's recording stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SessionStatus {
    /// Being written.
    Recording,
    /// Closed by the server at the session's end.
    Complete,
    /// Cut short: the server stopped (or crashed) without closing it.
    Incomplete,
    /// Never written: the session ran with recording off (only in the API's answers).
    NotRecorded,
}

/// The manifest of a session.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// Always `softbci-session`.
    pub format: String,
    /// Manifest version.
    pub version: u32,
    /// Folder name (the session id).
    pub folder: String,
    /// Session kind.
    #[serde(deserialize_with = "crate::wire::names::one")]
    pub kind: SessionKind,
    /// Recording, complete or incomplete.
    pub status: SessionStatus,
    /// Wall-clock start.
    pub started_utc: String,
    /// Wall-clock end, once closed.
    pub ended_utc: Option<String>,
    /// Engine time of the first EEG sample / session start, s.
    pub t0_engine_secs: f64,
    /// Length, s.
    pub duration_secs: f64,
    /// Operator note.
    pub note: Option<String>,
    /// softbci version.
    pub softbci_version: String,
    /// Everything needed to reproduce the session: effective configuration (no token), seeds,
    /// protocol parameters.
    pub settings: serde_json::Value,
    /// EEG: file, rate, derivations, samples, resolution.
    pub eeg: EegInfo,
    /// Cues per class.
    pub cues: BTreeMap<String, usize>,
    /// Queue overflows (messages the recorder never saw; 0 in a healthy session).
    pub dropped_messages: u64,
    /// Gaps in the EEG padded with zeros, samples.
    pub padded_samples: u64,
    /// The decoder file in the folder, if one was in use.
    pub model_file: Option<String>,
    /// The participant's code (a session of a study; absent in older manifests and in sessions
    /// started outside a study). `softbci export bids` names the BIDS subject after it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub participant: Option<String>,
    /// The study and step the session recorded (absent outside a study).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub study: Option<StudyRef>,
}

/// Which study step a session recorded.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct StudyRef {
    /// The study's id (`studies/<id>.json` under the recordings folder).
    pub id: String,
    /// The protocol's name.
    pub protocol: String,
    /// The step's id.
    pub step: String,
    /// The step's index in the protocol, from 0.
    pub index: usize,
}

/// EEG part of the manifest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EegInfo {
    /// File name.
    pub file: String,
    /// Sampling rate, Hz.
    pub rate_hz: f64,
    /// Derivation labels.
    pub derivations: Vec<String>,
    /// Samples written (the EEG the session had, gaps padded with zeros included).
    pub samples: u64,
    /// Physical range, µV: the file stores −`range_uv` to `range_uv` − `resolution_uv`.
    pub range_uv: f64,
    /// Step between stored values, µV (0 µV is one of them).
    #[serde(default)]
    pub resolution_uv: f64,
    /// Zero samples per derivation appended after the last one to fill the last one-second data
    /// record: the file holds `samples` + `tail_padding_samples`, and an `edf/padding`
    /// annotation marks them. Set when the session closes.
    #[serde(default)]
    pub tail_padding_samples: u64,
}

impl Manifest {
    /// Reads `folder/manifest.json`.
    ///
    /// # Errors
    /// [`RecordError`] if it is missing or malformed.
    pub fn read(folder: &Path) -> Result<Self, RecordError> {
        let path = folder.join("manifest.json");
        let text = fs::read_to_string(&path).map_err(io(&path))?;
        serde_json::from_str(&text).map_err(|e| RecordError::Manifest {
            path: path.clone(),
            message: e.to_string(),
        })
    }

    fn write(&self, folder: &Path) -> Result<(), RecordError> {
        // Write a temporary file and rename it over the old one: the manifest on disk is always
        // a complete JSON document.
        let tmp = folder.join("manifest.json.tmp");
        let path = folder.join("manifest.json");
        let text = serde_json::to_string_pretty(self).map_err(|e| RecordError::Manifest {
            path: path.clone(),
            message: e.to_string(),
        })?;
        fs::write(&tmp, text).map_err(io(&tmp))?;
        fs::rename(&tmp, &path).map_err(io(&path))
    }
}

/// Creates a new session folder `<stamp>-<kind>[-n]` under `root`; never reuses one.
///
/// # Errors
/// [`RecordError::Io`] if the folder cannot be created.
pub fn new_session_folder(root: &Path, kind: &str, now: &UtcTime) -> Result<PathBuf, RecordError> {
    fs::create_dir_all(root).map_err(io(root))?;
    let base = format!("{}-{kind}", now.stamp());
    for n in 1..10_000 {
        let name = if n == 1 {
            base.clone()
        } else {
            format!("{base}-{n}")
        };
        let path = root.join(&name);
        match fs::create_dir(&path) {
            Ok(()) => return Ok(path),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
            Err(e) => return Err(io(&path)(e)),
        }
    }
    Err(RecordError::Io {
        path: root.join(base),
        source: std::io::Error::other("too many sessions with this name"),
    })
}

/// Lists the sessions under `root`, newest first. Sessions whose manifest says `recording` but
/// are not `active` are reported as `incomplete`.
pub fn list_sessions(root: &Path, active: Option<&str>) -> Vec<Manifest> {
    let Ok(dir) = fs::read_dir(root) else {
        return Vec::new();
    };
    let mut out: Vec<Manifest> = dir
        .filter_map(Result::ok)
        .filter(|e| e.path().is_dir())
        .filter_map(|e| Manifest::read(&e.path()).ok())
        .map(|mut m| {
            if m.status == SessionStatus::Recording && Some(m.folder.as_str()) != active {
                m.status = SessionStatus::Incomplete;
            }
            m
        })
        .collect();
    out.sort_by(|a, b| b.folder.cmp(&a.folder));
    out
}

/// Rewrites manifests left at `recording` by a previous run (crash) as `incomplete`.
pub fn mark_stale_sessions(root: &Path) -> usize {
    let mut n = 0;
    if let Ok(dir) = fs::read_dir(root) {
        for e in dir.filter_map(Result::ok) {
            let path = e.path();
            if let Ok(mut m) = Manifest::read(&path)
                && m.status == SessionStatus::Recording
            {
                m.status = SessionStatus::Incomplete;
                if m.write(&path).is_ok() {
                    n += 1;
                }
            }
        }
    }
    n
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unix_times_convert_to_the_right_calendar_dates() {
        assert_eq!(UtcTime::from_unix(0).rfc3339(), "1970-01-01T00:00:00Z");
        assert_eq!(
            UtcTime::from_unix(951_782_400).rfc3339(),
            "2000-02-29T00:00:00Z"
        );
        assert_eq!(
            UtcTime::from_unix(1_797_197_970).rfc3339(),
            "2026-12-13T21:39:30Z"
        );
        assert_eq!(UtcTime::from_unix(1_797_197_970).stamp(), "20261213-213930");
    }

    #[test]
    fn session_folders_are_never_reused() {
        let root = std::env::temp_dir().join(format!("softbci-rec-{}", std::process::id()));
        let now = UtcTime::from_unix(1_797_197_970);
        let a = new_session_folder(&root, "free_control", &now).unwrap();
        let b = new_session_folder(&root, "free_control", &now).unwrap();
        assert_ne!(a, b);
        assert!(b.to_string_lossy().ends_with("-free_control-2"));
        fs::remove_dir_all(&root).unwrap();
    }
}
