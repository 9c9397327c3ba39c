//! EDF/EDF+ files: a strict reader (header, physical samples, EDF+ annotations) and an
//! incremental EDF+ writer with annotations that leaves a valid file at every flush.
//!
//! - [`read_edf`] / [`read_edf_with`] / [`parse_edf`]: the whole file into memory. Every
//!   malformed header field, a length that disagrees with the header, and every bad TAL is an
//!   [`EdfError`] naming the file and the problem; no input makes the reader panic
//!   (property-tested on mutated headers in `hardware/tests/edf_reader.rs`).
//! - [`EdfWriter`]: frames or whole records in, EDF+C out; see [`writer`] for the crash-safety
//!   guarantee. MNE-Python's `read_raw_edf` opens its files (tested in `hardware/tests/edf_mne.rs`).
//!
//! Only 16-bit EDF is handled (BDF is recognised and refused with a clear message).

pub mod header;
pub mod reader;
pub mod tal;
pub mod writer;

use std::path::PathBuf;

pub use header::{EdfHeader, SignalHeader};
pub use reader::{EdfFile, EdfSignal, ReadOptions, parse_edf, read_edf, read_edf_with};
pub use tal::Annotation;
pub use writer::{EdfDateTime, EdfWriter, SignalSpec, WriterConfig, WriterStats};

/// Errors of EDF reading and writing; every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum EdfError {
    /// The file cannot be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// File.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// A header field is malformed.
    #[error("{}: bad EDF header field `{field}`: {problem}", path.display())]
    Header {
        /// File.
        path: PathBuf,
        /// Field.
        field: String,
        /// Problem.
        problem: String,
    },
    /// The data part does not match the header.
    #[error("{}: {problem}", path.display())]
    Truncated {
        /// File.
        path: PathBuf,
        /// Problem.
        problem: String,
    },
    /// An EDF+ annotation (TAL) is malformed.
    #[error("{}: bad EDF+ annotation in data record {record}: {problem}", path.display())]
    Annotation {
        /// File.
        path: PathBuf,
        /// Record index.
        record: usize,
        /// Problem.
        problem: String,
    },
    /// Writer settings or calls are invalid.
    #[error("{}: {problem}", path.display())]
    Config {
        /// File.
        path: PathBuf,
        /// Problem.
        problem: String,
    },
}
