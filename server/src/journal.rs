//! `events.jsonl`, the session journal: one typed [`Entry`] per line, tagged by `type`.
//!
//! The live loop writes it (through the recorder), `softbci replay` and the tools read it with
//! [`read`]: one type for both sides, so a field cannot be renamed on one side only. Every entry
//! carries `t_secs`, the Engine clock.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use softbci_core::bmi::{Axis, ImageryClass};
use softbci_core::engine::{LabelSource, Output, SafeReason, Snapshot};
use softbci_core::experiment::adl::{AdlReport, ButtonConfig};

use crate::wire::{AdlMsg, MarkerMsg, ModeMsg};

/// One line of `events.jsonl`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum Entry {
    /// An EEG chunk arrived: its first sample's time and its length.
    Eeg {
        /// Arrival, s.
        t_secs: f64,
        /// Time of the chunk's first sample, s.
        t_first_sample_secs: f64,
        /// Samples in the chunk.
        samples: usize,
    },
    /// Both classifiers' decisions.
    Labels {
        /// Arrival, s.
        t_secs: f64,
        /// End of the EEG window they decode, s (unknown for some external sources).
        t_window_end_secs: Option<f64>,
        /// Motor imagery decided.
        imagery: bool,
        /// Its probability, when the source gives one.
        imagery_probability: Option<f64>,
        /// Jaw clench decided.
        clench: bool,
        /// Its probability, when the source gives one.
        jaw_probability: Option<f64>,
        /// Who decoded them.
        source: LabelSource,
    },
    /// An actuation command left the Engine.
    Actuation {
        /// Tick time, s.
        t_secs: f64,
        /// Commanded twist angles, rad.
        phi_rad: [f64; 2],
    },
    /// A timeline marker (also an EDF+ annotation with the same `text`).
    Marker {
        /// Time, s.
        t_secs: f64,
        /// Marker kind, as on the WebSocket.
        kind: String,
        /// The EDF+ annotation text.
        text: String,
        /// Details (class, index, setpoint, …).
        detail: serde_json::Value,
    },
    /// The robot was made safe.
    MakeSafe {
        /// Time, s.
        t_secs: f64,
        /// Why.
        reason: SafeReason,
    },
    /// The loop's state, sampled at 10 Hz.
    State(Box<StateEntry>),
    /// An ADL session's button settings and task metrics, at its end.
    AdlReport {
        /// Time, s.
        t_secs: f64,
        /// The simulated button.
        button: ButtonConfig,
        /// The task metrics.
        report: AdlReport,
    },
    /// The session ended.
    SessionEnd {
        /// Time, s.
        t_secs: f64,
        /// Whether it ran to its end (or was stopped normally).
        complete: bool,
    },
    /// A line of a type this version does not know (written by a newer softbci): kept out of
    /// the way rather than refused.
    #[serde(other)]
    Unknown,
}

/// The `state` entry.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StateEntry {
    /// Time, s.
    pub t_secs: f64,
    /// Robot-side mode.
    pub mode: ModeMsg,
    /// Configuration (κ_b, σ_sh, σ_a).
    pub q: Option<[f64; 3]>,
    /// Its rate.
    pub q_dot: Option<[f64; 3]>,
    /// End-effector pose (x, y, θ), m and rad.
    pub ee_m: Option<[f64; 3]>,
    /// Attractor, m.
    pub attractor_m: [f64; 2],
    /// Goal, m.
    pub goal_m: Option<[f64; 2]>,
    /// Active axis.
    pub axis: Axis,
    /// Commanded twist, rad.
    pub phi_cmd_rad: [f64; 2],
    /// Unsaturated twist, rad.
    pub phi_unsat_rad: [f64; 2],
    /// The simulated button of an ADL session.
    pub adl: Option<AdlMsg>,
}

impl Entry {
    /// The entry's Engine time, s (`None` for [`Entry::Unknown`]).
    pub fn t_secs(&self) -> Option<f64> {
        match self {
            Self::Eeg { t_secs, .. }
            | Self::Labels { t_secs, .. }
            | Self::Actuation { t_secs, .. }
            | Self::Marker { t_secs, .. }
            | Self::MakeSafe { t_secs, .. }
            | Self::AdlReport { t_secs, .. }
            | Self::SessionEnd { t_secs, .. } => Some(*t_secs),
            Self::State(s) => Some(s.t_secs),
            Self::Unknown => None,
        }
    }

    /// The journal entry of an Engine output.
    pub fn from_output(o: &Output) -> Self {
        match o {
            Output::Marker(m) => {
                let msg = MarkerMsg::from(m);
                Self::Marker {
                    t_secs: m.t_secs,
                    kind: crate::wire::name_of(&msg.kind),
                    text: msg.text,
                    detail: msg.detail,
                }
            }
            Output::Labels {
                t_secs,
                t_window_end_secs,
                pair,
                source,
            } => Self::Labels {
                t_secs: *t_secs,
                t_window_end_secs: *t_window_end_secs,
                imagery: matches!(pair.imagery, ImageryClass::Imagery),
                imagery_probability: pair.imagery_probability,
                clench: pair.clench,
                jaw_probability: pair.jaw_probability,
                source: *source,
            },
            Output::Actuation { t_secs, phi_rad } => Self::Actuation {
                t_secs: *t_secs,
                phi_rad: *phi_rad,
            },
            Output::MakeSafe { t_secs, reason } => Self::MakeSafe {
                t_secs: *t_secs,
                reason: reason.clone(),
            },
        }
    }

    /// The `state` entry of a snapshot.
    pub fn state(t_secs: f64, s: &Snapshot, adl: Option<AdlMsg>) -> Self {
        Self::State(Box::new(StateEntry {
            t_secs,
            mode: ModeMsg::from(&s.mode),
            q: s.q,
            q_dot: s.q_dot,
            ee_m: s.ee.map(|p| [p.x_m, p.y_m, p.theta_rad]),
            attractor_m: s.attractor_m,
            goal_m: s.goal_m,
            axis: s.axis,
            phi_cmd_rad: s.phi_cmd_rad,
            phi_unsat_rad: s.phi_unsat_rad,
            adl,
        }))
    }
}

/// A journal read back.
#[derive(Debug, Clone, Default)]
pub struct Journal {
    /// The entries in file order.
    pub entries: Vec<Entry>,
    /// The last line, skipped because a crash cut it short, if any (1-based).
    pub skipped_truncated_line: Option<usize>,
}

/// Why a journal could not be read.
#[derive(Debug, thiserror::Error)]
pub enum JournalError {
    /// The file cannot be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
    /// A line other than a crash-cut last line is not a valid entry.
    #[error("{path}: line {line}: {message}")]
    Line {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        message: String,
    },
}

/// Reads `events.jsonl` at `path`.
///
/// A crash (`kill -9`) can cut the last line short: that line is skipped and reported in
/// [`Journal::skipped_truncated_line`]; a broken line anywhere else is damage and refused.
///
/// # Errors
/// [`JournalError`] naming the file and line.
pub fn read(path: &Path) -> Result<Journal, JournalError> {
    let text = std::fs::read_to_string(path).map_err(|source| JournalError::Io {
        path: path.to_owned(),
        source,
    })?;
    parse(&text).map_err(|(line, message)| JournalError::Line {
        path: path.to_owned(),
        line,
        message,
    })
}

/// Parses a journal's text; an error is (1-based line, message).
fn parse(text: &str) -> Result<Journal, (usize, String)> {
    let mut journal = Journal::default();
    let n_lines = text.lines().count();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        match serde_json::from_str::<Entry>(line) {
            Ok(e) => journal.entries.push(e),
            // Cut short: the last line of a file that does not end in a newline. A complete
            // line that fails to parse is refused even at the end.
            Err(e) if i + 1 == n_lines && !text.ends_with('\n') && e.is_eof() => {
                tracing::warn!(
                    line = i + 1,
                    "skipping the truncated last line of events.jsonl"
                );
                journal.skipped_truncated_line = Some(i + 1);
            }
            Err(e) => return Err((i + 1, e.to_string())),
        }
    }
    Ok(journal)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn labels() -> Entry {
        Entry::Labels {
            t_secs: 1.5,
            t_window_end_secs: Some(1.49),
            imagery: true,
            imagery_probability: Some(0.8),
            clench: false,
            jaw_probability: None,
            source: LabelSource::Decoder,
        }
    }

    #[test]
    fn every_entry_is_tagged_by_type_and_reads_back_equal() {
        let entries = vec![
            Entry::Eeg {
                t_secs: 1.0,
                t_first_sample_secs: 0.9,
                samples: 13,
            },
            labels(),
            Entry::Actuation {
                t_secs: 1.5,
                phi_rad: [0.1, -0.2],
            },
            Entry::MakeSafe {
                t_secs: 2.0,
                reason: SafeReason::EStop,
            },
            Entry::SessionEnd {
                t_secs: 3.0,
                complete: true,
            },
        ];
        let text: String = entries
            .iter()
            .map(|e| serde_json::to_string(e).unwrap() + "\n")
            .collect();
        let types: Vec<String> = text
            .lines()
            .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap()["type"].to_string())
            .collect();
        assert_eq!(
            types,
            [
                "\"eeg\"",
                "\"labels\"",
                "\"actuation\"",
                "\"make_safe\"",
                "\"session_end\""
            ]
        );
        let j = parse(&text).unwrap();
        assert_eq!(j.entries, entries);
        assert_eq!(j.skipped_truncated_line, None);
        assert_eq!(j.entries[1].t_secs(), Some(1.5));
    }

    #[test]
    fn a_crash_cut_last_line_is_skipped_and_a_broken_middle_line_is_refused() {
        let whole = serde_json::to_string(&labels()).unwrap();
        let cut = format!("{whole}\n{}", &whole[..whole.len() / 2]);
        let j = parse(&cut).unwrap();
        assert_eq!(j.entries.len(), 1);
        assert_eq!(j.skipped_truncated_line, Some(2));

        let broken = format!("{}\n{whole}\n", &whole[..whole.len() / 2]);
        assert_eq!(parse(&broken).unwrap_err().0, 1);
        // A complete last line with a wrong field is damage, not a crash.
        let wrong = format!(
            "{whole}\n{}",
            whole.replace("\"imagery\":true", "\"imagery\":3")
        );
        assert_eq!(parse(&wrong).unwrap_err().0, 2);
    }

    #[test]
    fn a_type_from_a_newer_version_is_kept_out_of_the_way() {
        let j = parse("{\"type\":\"hologram\",\"t_secs\":1.0}\n").unwrap();
        assert_eq!(j.entries, vec![Entry::Unknown]);
    }
}
