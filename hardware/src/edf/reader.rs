//! Reading EDF/EDF+ files into memory: physical samples per signal plus EDF+ annotations.

use std::path::{Path, PathBuf};

use super::EdfError;
use super::header::{EdfHeader, parse_header};
use super::tal::{Annotation, parse_record};

/// How strictly the file length is checked.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ReadOptions {
    /// Accept a file whose length disagrees with the header's record count: read every complete
    /// record and ignore a trailing partial one (what MNE does, and what recovers a recording
    /// whose writer stopped between two flushes). Off: such a file is an error.
    pub recover: bool,
}

/// One ordinary (non-annotation) signal.
#[derive(Debug, Clone, PartialEq)]
pub struct EdfSignal {
    /// Label, trimmed (e.g. `Fc3.`).
    pub label: String,
    /// Index in the header's signal list.
    pub header_index: usize,
    /// Sampling rate, Hz.
    pub fs_hz: f64,
    /// Physical dimension (e.g. `uV`).
    pub physical_dimension: String,
    /// Physical samples.
    pub samples: Vec<f64>,
}

/// A file read into memory.
#[derive(Debug, Clone, PartialEq)]
pub struct EdfFile {
    /// Where it came from (used in error messages).
    pub path: PathBuf,
    /// The header (with `n_records` set to the records actually read).
    pub header: EdfHeader,
    /// Ordinary signals, in header order.
    pub signals: Vec<EdfSignal>,
    /// EDF+ annotations, in file order.
    pub annotations: Vec<Annotation>,
    /// Start time of each record from the time-keeping TALs (EDF+), s.
    pub record_starts_secs: Vec<f64>,
}

impl EdfFile {
    /// Labels of the ordinary signals.
    pub fn labels(&self) -> Vec<&str> {
        self.signals.iter().map(|s| s.label.as_str()).collect()
    }

    /// The signal whose label matches `name` after normalisation (case, dots, `EEG` prefix).
    pub fn signal(&self, name: &str) -> Option<&EdfSignal> {
        let want = softbci_core::dsp::normalize_label(name);
        self.signals
            .iter()
            .find(|s| softbci_core::dsp::normalize_label(&s.label) == want)
    }

    /// Duration, s.
    pub fn duration_secs(&self) -> f64 {
        self.header.n_records.unwrap_or(0) as f64 * self.header.record_duration_secs
    }
}

/// Reads a file strictly (the length must match the header).
///
/// # Errors
/// [`EdfError`] naming the file and the problem.
pub fn read_edf(path: impl AsRef<Path>) -> Result<EdfFile, EdfError> {
    read_edf_with(path, ReadOptions::default())
}

/// Reads a file with options.
///
/// # Errors
/// [`EdfError`] naming the file and the problem.
pub fn read_edf_with(path: impl AsRef<Path>, opts: ReadOptions) -> Result<EdfFile, EdfError> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|source| EdfError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse_edf(path, &bytes, opts)
}

/// Parses a whole file held in memory; `path` is only used in errors and in the result.
///
/// # Errors
/// [`EdfError`] naming the file and the problem. Never panics, whatever the bytes.
pub fn parse_edf(path: &Path, bytes: &[u8], opts: ReadOptions) -> Result<EdfFile, EdfError> {
    let header_err = |e: super::header::HeaderError| EdfError::Header {
        path: path.to_path_buf(),
        field: e.field,
        problem: e.problem,
    };
    let mut header = parse_header(bytes).map_err(header_err)?;
    let record_bytes = header.record_bytes();
    let data = &bytes[header.header_bytes.min(bytes.len())..];
    let complete = (data.len() / record_bytes) as u64;
    let n_records = match header.n_records {
        Some(n) if n == complete && data.len() as u64 == n * record_bytes as u64 => n,
        Some(n) if !opts.recover => {
            let want = n.saturating_mul(record_bytes as u64);
            return Err(if (data.len() as u64) < want {
                EdfError::Truncated {
                    path: path.to_path_buf(),
                    problem: format!(
                        "the header announces {n} data records ({want} bytes) but only {} bytes \
                         follow the header ({complete} complete records)",
                        data.len()
                    ),
                }
            } else {
                EdfError::Truncated {
                    path: path.to_path_buf(),
                    problem: format!(
                        "{} bytes follow the {n} data records the header announces: the record \
                         count is stale (recording interrupted?) or the file was altered \
                         (e.g. by line-ending conversion)",
                        data.len() as u64 - want
                    ),
                }
            });
        }
        None if !opts.recover && !data.len().is_multiple_of(record_bytes) => {
            return Err(EdfError::Truncated {
                path: path.to_path_buf(),
                problem: format!(
                    "the record count is unknown (−1) and the {} data bytes are not a whole \
                     number of {record_bytes}-byte records",
                    data.len()
                ),
            });
        }
        _ => complete,
    };
    header.n_records = Some(n_records);
    let n = usize::try_from(n_records).unwrap_or(usize::MAX);
    let mut signals: Vec<EdfSignal> = Vec::new();
    let mut offsets = Vec::with_capacity(header.signals.len());
    let mut off = 0usize;
    for s in &header.signals {
        offsets.push(off);
        off += s.samples_per_record * 2;
    }
    for (i, s) in header.signals.iter().enumerate() {
        if s.is_annotation() {
            continue;
        }
        let mut samples = Vec::with_capacity(s.samples_per_record.saturating_mul(n));
        for r in 0..n {
            let start = r * record_bytes + offsets[i];
            let chunk = data
                .get(start..start + s.samples_per_record * 2)
                .ok_or_else(|| EdfError::Truncated {
                    path: path.to_path_buf(),
                    problem: format!("record {r} of signal {i} lies beyond the end of the file"),
                })?;
            samples.extend(
                chunk
                    .chunks_exact(2)
                    .map(|b| s.physical(i16::from_le_bytes([b[0], b[1]]))),
            );
        }
        signals.push(EdfSignal {
            label: s.label.clone(),
            header_index: i,
            fs_hz: header.sample_rate_hz(i),
            physical_dimension: s.physical_dimension.clone(),
            samples,
        });
    }
    let mut annotations = Vec::new();
    let mut record_starts_secs = Vec::new();
    let annotation_signals: Vec<usize> = header
        .signals
        .iter()
        .enumerate()
        .filter(|(_, s)| s.is_annotation())
        .map(|(i, _)| i)
        .collect();
    for r in 0..n {
        for (k, &i) in annotation_signals.iter().enumerate() {
            let start = r * record_bytes + offsets[i];
            let len = header.signals[i].samples_per_record * 2;
            let chunk = data
                .get(start..start + len)
                .ok_or_else(|| EdfError::Truncated {
                    path: path.to_path_buf(),
                    problem: format!("annotations of record {r} lie beyond the end of the file"),
                })?;
            let tals = parse_record(chunk).map_err(|problem| EdfError::Annotation {
                path: path.to_path_buf(),
                record: r,
                problem,
            })?;
            if k == 0
                && let Some(t) = tals.record_start_secs
            {
                record_starts_secs.push(t);
            }
            annotations.extend(tals.annotations);
        }
    }
    if header.is_edf_plus() && annotation_signals.is_empty() {
        return Err(EdfError::Header {
            path: path.to_path_buf(),
            field: "signals".into(),
            problem: "an EDF+ file must have an `EDF Annotations` signal".into(),
        });
    }
    Ok(EdfFile {
        path: path.to_path_buf(),
        header,
        signals,
        annotations,
        record_starts_secs,
    })
}
