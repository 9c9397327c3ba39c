//! `softbci export bids`: recorded sessions as an EEG-BIDS dataset.
//!
//! ```text
//! DIR/dataset_description.json  participants.tsv  participants.json  README
//! DIR/sub-<code>/ses-<n>/eeg/sub-<code>_ses-<n>_task-<kind>_eeg.edf       the session's EDF+ file, unchanged
//!                                                          _eeg.json      sidecar (TaskName, SamplingFrequency, …)
//!                                                          _channels.tsv  name, type, units, …
//!                                                          _events.tsv    every EDF+ annotation (cues and markers)
//! ```
//!
//! Sessions are numbered 1, 2, … in the order they started. Everything is checked before
//! anything is written: a session still recording, one without EEG, a damaged EDF file or an
//! output folder that is not empty refuses the whole export with a message. The dataset is
//! written into a hidden sibling folder and renamed into place, so `DIR` is either complete or
//! untouched.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde_json::json;
use softbci_hardware::edf::header::parse_header;
use softbci_hardware::edf::{EdfFile, ReadOptions, parse_edf};

use crate::record::{Manifest, SessionStatus};

/// The BIDS version the dataset follows.
pub const BIDS_VERSION: &str = "1.10.0";

/// What to export.
#[derive(Debug, Clone)]
pub struct BidsRequest {
    /// Session folders.
    pub sessions: Vec<PathBuf>,
    /// The dataset folder to create.
    pub out: PathBuf,
    /// Participant label (alphanumeric); None: the one the sessions' manifests name (sessions
    /// of a study).
    pub participant: Option<String>,
    /// Mains frequency, Hz.
    pub line_freq_hz: f64,
}

/// What was written.
#[derive(Debug, Clone)]
pub struct BidsReport {
    /// The dataset folder.
    pub root: PathBuf,
    /// One entry per session, in BIDS session order.
    pub sessions: Vec<ExportedSession>,
}

/// One exported session.
#[derive(Debug, Clone)]
pub struct ExportedSession {
    /// The recorded session folder.
    pub source: PathBuf,
    /// The EDF file in the dataset.
    pub edf: PathBuf,
    /// Rows of its events.tsv.
    pub events: usize,
}

/// Why an export was refused; nothing was written.
#[derive(Debug, thiserror::Error)]
pub enum BidsError {
    /// The participant label is not a BIDS label.
    #[error("--participant `{0}`: a BIDS label has letters and digits only (e.g. P01)")]
    Participant(String),
    /// A request value is out of range.
    #[error("{0}")]
    Request(String),
    /// A session cannot be exported.
    #[error("{}: {message}", folder.display())]
    Session {
        /// The session folder.
        folder: PathBuf,
        /// Why.
        message: String,
    },
    /// The output folder exists and is not empty.
    #[error(
        "{}: exists and is not empty; nothing was written (choose a new folder)",
        .0.display()
    )]
    OutputExists(PathBuf),
    /// Writing failed (the partial dataset was removed).
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> BidsError + '_ {
    move |source| BidsError::Io {
        path: path.to_owned(),
        source,
    }
}

/// A session read and checked, ready to write.
struct Loaded {
    folder: PathBuf,
    manifest: Manifest,
    edf_bytes: Vec<u8>,
    edf: EdfFile,
}

/// Whether `label` is a BIDS label (letters and digits, at least one).
pub fn is_bids_label(label: &str) -> bool {
    !label.is_empty() && label.chars().all(|c| c.is_ascii_alphanumeric())
}

/// The BIDS task label of a session kind (its letters and digits).
pub fn task_label(kind: &str) -> String {
    let label: String = kind.chars().filter(char::is_ascii_alphanumeric).collect();
    if label.is_empty() {
        "softbci".into()
    } else {
        label
    }
}

/// Exports `req.sessions` as a new BIDS dataset at `req.out`.
///
/// # Errors
/// [`BidsError`]; nothing is written unless the whole dataset is.
pub fn export(req: &BidsRequest) -> Result<BidsReport, BidsError> {
    if let Some(p) = &req.participant
        && !is_bids_label(p)
    {
        return Err(BidsError::Participant(p.clone()));
    }
    if !(req.line_freq_hz.is_finite() && req.line_freq_hz > 0.0) {
        return Err(BidsError::Request(format!(
            "--line-freq {}: the mains frequency in Hz (50 or 60)",
            req.line_freq_hz
        )));
    }
    check_output(&req.out)?;
    let mut sessions = req
        .sessions
        .iter()
        .map(|f| load(f))
        .collect::<Result<Vec<_>, _>>()?;
    for (i, a) in sessions.iter().enumerate() {
        if let Some(b) = sessions[..i]
            .iter()
            .find(|b| b.manifest.folder == a.manifest.folder)
        {
            return Err(BidsError::Session {
                folder: a.folder.clone(),
                message: format!("the same session as {}", b.folder.display()),
            });
        }
    }
    let participant = participant_of(req.participant.as_deref(), &sessions)?;
    sessions.sort_by(|a, b| a.manifest.started_utc.cmp(&b.manifest.started_utc));

    let name = req
        .out
        .file_name()
        .ok_or_else(|| BidsError::Request(format!("--out {}: name a folder", req.out.display())))?
        .to_string_lossy()
        .into_owned();
    let parent = match req.out.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_owned(),
        _ => PathBuf::from("."),
    };
    std::fs::create_dir_all(&parent).map_err(io(&parent))?;
    let staging = parent.join(format!(".{name}.partial-{}", std::process::id()));
    std::fs::create_dir(&staging).map_err(io(&staging))?;
    let written = write_dataset(&staging, req, &participant, &sessions).and_then(|report| {
        // An empty `out` is replaced (rename onto an empty folder); anything else was refused
        // above, and is refused again here if it appeared meanwhile.
        check_output(&req.out)?;
        std::fs::rename(&staging, &req.out).map_err(io(&req.out))?;
        Ok(report)
    });
    match written {
        Ok(sessions) => Ok(BidsReport {
            root: req.out.clone(),
            sessions: sessions
                .into_iter()
                .map(|mut s| {
                    s.edf = req.out.join(s.edf);
                    s
                })
                .collect(),
        }),
        Err(e) => {
            let _ = std::fs::remove_dir_all(&staging);
            Err(e)
        }
    }
}

/// The BIDS subject: the sessions' participant (their manifests', from a study), which
/// `--participant` may state but not contradict; `--participant` alone for sessions recorded
/// outside a study.
fn participant_of(given: Option<&str>, sessions: &[Loaded]) -> Result<String, BidsError> {
    let mut found: Option<(&str, &Path)> = None;
    for s in sessions {
        let Some(p) = s.manifest.participant.as_deref() else {
            continue;
        };
        if let Some(g) = given
            && g != p
        {
            return Err(BidsError::Session {
                folder: s.folder.clone(),
                message: format!("recorded for participant {p}, not {g}"),
            });
        }
        match found {
            Some((q, other)) if q != p => {
                return Err(BidsError::Session {
                    folder: s.folder.clone(),
                    message: format!(
                        "recorded for participant {p}, {} for {q}: export one participant at a time",
                        other.display()
                    ),
                });
            }
            _ => found = Some((p, &s.folder)),
        }
    }
    let code = given
        .or(found.map(|(p, _)| p))
        .ok_or_else(|| {
            BidsError::Request(
                "--participant CODE: the sessions' manifests name no participant (recorded                  outside a study)"
                    .into(),
            )
        })?
        .to_owned();
    if !is_bids_label(&code) {
        return Err(BidsError::Participant(code));
    }
    Ok(code)
}

fn check_output(out: &Path) -> Result<(), BidsError> {
    match std::fs::read_dir(out) {
        Ok(mut entries) => {
            if entries.next().is_some() {
                return Err(BidsError::OutputExists(out.to_owned()));
            }
            Ok(())
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        // A file, or a folder we cannot list: never written over.
        Err(_) => Err(BidsError::OutputExists(out.to_owned())),
    }
}

fn load(folder: &Path) -> Result<Loaded, BidsError> {
    let err = |message: String| BidsError::Session {
        folder: folder.to_owned(),
        message,
    };
    let manifest = Manifest::read(folder).map_err(|e| err(e.to_string()))?;
    if manifest.status == SessionStatus::Recording {
        return Err(err(
            "still recording (manifest status `recording`): stop the session first; if no \
             console is running, start one once and it marks the session incomplete"
                .into(),
        ));
    }
    if manifest.eeg.file.is_empty() || manifest.eeg.samples == 0 {
        return Err(err("has no EEG (the session recorded no samples)".into()));
    }
    let path = folder.join(&manifest.eeg.file);
    let (edf_bytes, edf) = read_edf_bytes(&path).map_err(err)?;
    if edf.signals.is_empty() || edf.header.n_records.unwrap_or(0) == 0 {
        return Err(err(format!("{}: has no EEG samples", path.display())));
    }
    let fs = edf.signals[0].fs_hz;
    if edf.signals.iter().any(|s| s.fs_hz != fs) {
        return Err(err(format!(
            "{}: signals at different rates (BIDS EEG needs one SamplingFrequency)",
            path.display()
        )));
    }
    Ok(Loaded {
        folder: folder.to_owned(),
        manifest,
        edf_bytes,
        edf,
    })
}

/// The EDF file's bytes as stored in the dataset, and the file read from them. A session cut
/// short (`kill -9`) may end in a partial data record after the records its header counts:
/// those bytes are left out, so the copy is a strictly valid file of the counted records.
fn read_edf_bytes(path: &Path) -> Result<(Vec<u8>, EdfFile), String> {
    let mut bytes = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let strict = match parse_edf(path, &bytes, ReadOptions::default()) {
        Ok(file) => return Ok((bytes, file)),
        Err(e) => e.to_string(),
    };
    let file = parse_edf(path, &bytes, ReadOptions { recover: true }).map_err(|e| e.to_string())?;
    let announced = parse_header(&bytes).ok().and_then(|h| h.n_records);
    let n = file.header.n_records.unwrap_or(0);
    if announced != Some(n) {
        return Err(strict);
    }
    let len = u64::try_from(file.header.header_bytes)
        .ok()
        .and_then(|h| h.checked_add(n.checked_mul(file.header.record_bytes() as u64)?))
        .and_then(|l| usize::try_from(l).ok())
        .ok_or_else(|| strict.clone())?;
    bytes.truncate(len);
    Ok((bytes, file))
}

/// Writes the dataset into `root`; returns the sessions with their EDF paths relative to it.
fn write_dataset(
    root: &Path,
    req: &BidsRequest,
    participant: &str,
    sessions: &[Loaded],
) -> Result<Vec<ExportedSession>, BidsError> {
    let sub = format!("sub-{participant}");
    let version = sessions.first().map_or(env!("CARGO_PKG_VERSION"), |s| {
        s.manifest.softbci_version.as_str()
    });
    write_json(
        &root.join("dataset_description.json"),
        &json!({
            "Name": "softbci recordings",
            "BIDSVersion": BIDS_VERSION,
            "DatasetType": "raw",
            "GeneratedBy": [{
                "Name": "softbci",
                "Version": env!("CARGO_PKG_VERSION"),
                "Description": format!("softbci export bids (recorded with softbci {version})"),
            }],
        }),
    )?;
    write_text(
        &root.join("participants.tsv"),
        &format!("participant_id\n{sub}\n"),
    )?;
    write_json(
        &root.join("participants.json"),
        &json!({"participant_id": {"Description": "Participant code: the sessions' (a study's) or given at export"}}),
    )?;
    write_text(
        &root.join("README"),
        "EEG recorded by softbci (motor-imagery control of a soft robot): three bipolar \
         derivations. Events are the recording's EDF+ annotations (cues and markers; see \
         softbci's docs/recording.md).\n",
    )?;
    let mut out = Vec::with_capacity(sessions.len());
    for (i, s) in sessions.iter().enumerate() {
        let ses = format!("ses-{}", i + 1);
        let dir = PathBuf::from(&sub).join(&ses).join("eeg");
        std::fs::create_dir_all(root.join(&dir)).map_err(io(&root.join(&dir)))?;
        let stem = format!(
            "{sub}_{ses}_task-{}",
            task_label(&s.manifest.kind.to_string())
        );
        let edf = dir.join(format!("{stem}_eeg.edf"));
        std::fs::write(root.join(&edf), &s.edf_bytes).map_err(io(&root.join(&edf)))?;
        write_json(
            &root.join(dir.join(format!("{stem}_eeg.json"))),
            &sidecar(s, req.line_freq_hz),
        )?;
        write_text(
            &root.join(dir.join(format!("{stem}_channels.tsv"))),
            &channels_tsv(&s.edf),
        )?;
        let (events, rows) = events_tsv(&s.edf);
        write_text(&root.join(dir.join(format!("{stem}_events.tsv"))), &events)?;
        out.push(ExportedSession {
            source: s.folder.clone(),
            edf,
            events: rows,
        });
    }
    Ok(out)
}

fn sidecar(s: &Loaded, line_freq_hz: f64) -> serde_json::Value {
    let fs = s.edf.signals[0].fs_hz;
    let samples = s.edf.signals[0].samples.len();
    let names: Vec<&str> = s.edf.labels();
    json!({
        "TaskName": s.manifest.kind,
        "TaskDescription": format!("softbci {} session", s.manifest.kind),
        "SamplingFrequency": fs,
        "PowerLineFrequency": line_freq_hz,
        "EEGReference": format!(
            "bipolar: each channel is the first electrode of its name minus the second ({})",
            names.join(", ")
        ),
        "SoftwareFilters": "n/a",
        "EEGChannelCount": s.edf.signals.len(),
        "RecordingDuration": samples as f64 / fs,
        "RecordingType": "continuous",
        "EEGPlacementScheme": "10-20",
        "SoftwareVersions": format!("softbci {}", s.manifest.softbci_version),
    })
}

fn channels_tsv(edf: &EdfFile) -> String {
    let mut t = String::from("name\ttype\tunits\tsampling_frequency\tstatus\n");
    for s in &edf.signals {
        let units = match s.physical_dimension.trim() {
            "uV" | "µV" => "µV",
            "" => "n/a",
            other => other,
        };
        let _ = writeln!(t, "{}\tEEG\t{units}\t{}\tgood", s.label, s.fs_hz);
    }
    t
}

/// events.tsv from the EDF+ annotations, by onset; returns the text and the row count.
fn events_tsv(edf: &EdfFile) -> (String, usize) {
    let fs = edf.signals[0].fs_hz;
    let mut annotations: Vec<_> = edf.annotations.iter().collect();
    annotations.sort_by(|a, b| a.onset_secs.total_cmp(&b.onset_secs));
    let mut t = String::from("onset\tduration\ttrial_type\tsample\n");
    for a in &annotations {
        // Tabs and line breaks would break the table; annotation texts have none, but a
        // hand-edited file might.
        let text: String = a
            .text
            .chars()
            .map(|c| if c.is_control() { ' ' } else { c })
            .collect();
        let _ = writeln!(
            t,
            "{:.6}\t{:.6}\t{text}\t{}",
            a.onset_secs,
            a.duration_secs.unwrap_or(0.0),
            (a.onset_secs * fs).round() as i64
        );
    }
    (t, annotations.len())
}

fn write_text(path: &Path, text: &str) -> Result<(), BidsError> {
    std::fs::write(path, text).map_err(io(path))
}

fn write_json(path: &Path, value: &serde_json::Value) -> Result<(), BidsError> {
    let text = serde_json::to_string_pretty(value).unwrap_or_default() + "\n";
    write_text(path, &text)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bids_labels_are_letters_and_digits_only() {
        assert!(is_bids_label("P01"));
        for bad in ["", "P-01", "P_01", "sub P", "é1"] {
            assert!(!is_bids_label(bad), "{bad:?}");
        }
        assert_eq!(task_label("imagery-calibration"), "imagerycalibration");
        assert_eq!(task_label("--"), "softbci");
    }
}
