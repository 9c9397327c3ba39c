//! The report of one recorded session: `softbci report SESSION --out DIR` and
//! `GET /api/sessions/{folder}/report`, one self-contained HTML page (figures inline as SVG, no
//! external fetches) built from the session folder alone.
//!
//! - **Control sessions** (`free_control`, `setpoint_regulation`, `privileged_baseline`,
//!   `adl_task`): the journal's 10 Hz `state` entries become the experiment CLI's trace, drawn
//!   by the same figure code (end-effector x and y with the attractor, the setpoint and the
//!   2 mm band; q; φ) plus the decoded labels and the axis, and the latency and loop figures;
//!   the metrics are [`RunMetrics`], the function `softbci experiment` uses, with the setpoint
//!   steps evaluated on the recorded samples ([`crate::metrics::setpoint_of_trace`]) and the ADL
//!   numbers from the journal's `adl_report` entry.
//! - **Calibration sessions**: the decoder is trained on this session alone with the console's
//!   settings ([`crate::training::train`]) and the training report's figures drawn: ERD/ERS, the
//!   cross-validations against the paper's thresholds, the ICA components.
//!
//! A session that is still recording or was cut by a crash says so at the top and reports what
//! is there (a crash-cut last journal line is skipped and named). Latency here is on the Engine
//! clock: from the end of a label's EEG window to the tick time of the next actuation command in
//! the journal (the live loop's own write-time figure is in `docs/performance.md`).

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, anyhow, bail};
use plotters::coord::Shift;
use plotters::coord::ranged1d::SegmentedCoord;
use plotters::coord::types::{RangedCoordf64, RangedCoordusize};
use plotters::prelude::*;
use serde::Serialize;
use softbci_core::bmi::Axis;
use softbci_core::decode::TrainingReport;
use softbci_core::experiment::adl::AdlReport;
use softbci_core::experiment::setpoint::{SUCCESS_RADIUS_M, SetpointStep};
use softbci_core::offline::runner::{Trace, TraceSample};

use crate::experiment::figures::{
    self, ATTRACTOR, AdlFigure, EE, FAMILY, Figure, FigureContext, GOAL, PHI2, Plot, TracePlot,
};
use crate::journal::{self, Entry, Journal};
use crate::metrics::{self, RunMetrics};
use crate::record::{Manifest, SessionStatus};
use crate::wire::SessionKind;

mod html;
mod plots;
mod sections;

use plots::FigRef;
use sections::{calibration, control};

/// `softbci report`.
#[derive(Debug, Clone, clap::Args)]
pub struct ReportArgs {
    /// The session folder (with `manifest.json` and `events.jsonl`).
    #[arg(value_name = "SESSION")]
    pub session: PathBuf,
    /// Where to write `report.html`, `report.json` and the figures (SVG and PNG). Created if
    /// missing; an existing non-empty folder is refused unless `--overwrite` is given.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Write into a non-empty `--out`, replacing only the report's own files there.
    #[arg(long)]
    pub overwrite: bool,
}

/// Step length when the manifest does not say, s (the live default).
const DEFAULT_STEP_SECS: f64 = 60.0;

/// `report.json`: everything the page states, as numbers.
#[derive(Debug, Clone, Serialize)]
pub struct SessionReport {
    /// Format tag.
    pub schema: &'static str,
    /// Folder name.
    pub folder: String,
    /// Session kind.
    pub kind: SessionKind,
    /// `complete`, `recording` or `incomplete`.
    pub status: SessionStatus,
    /// Whether the session ran to its end and its files were closed.
    pub complete: bool,
    /// What is missing or odd (still recording, crash-cut journal, …).
    pub notes: Vec<String>,
    /// Wall-clock start, RFC 3339 UTC.
    pub started_utc: String,
    /// Length, s.
    pub duration_secs: f64,
    /// EEG samples written.
    pub eeg_samples: u64,
    /// Cues per class.
    pub cues: BTreeMap<String, usize>,
    /// Operator note.
    pub note: Option<String>,
    /// Journal lines read.
    pub journal_entries: usize,
    /// Control sessions.
    pub control: Option<ControlSection>,
    /// Calibration sessions.
    pub calibration: Option<CalibrationSection>,
}

/// A control session's numbers.
#[derive(Debug, Clone, Serialize)]
pub struct ControlSection {
    /// The protocol's name (from its start marker).
    pub protocol: Option<String>,
    /// `state` samples with a pose.
    pub samples: usize,
    /// Decoded label pairs.
    pub labels: usize,
    /// Actuation commands.
    pub commands: usize,
    /// The task metrics (the experiment CLI's).
    pub metrics: RunMetrics,
    /// Setpoint steps as recorded (their setpoints and lengths).
    pub steps: Vec<SetpointStep>,
    /// Label window end → next actuation command, ms.
    pub latency_ms: Option<Summary>,
    /// Interval between actuation commands, ms.
    pub command_interval_ms: Option<Summary>,
    /// Times the robot was made safe.
    pub make_safe: usize,
}

/// A calibration session's numbers.
#[derive(Debug, Clone, Serialize)]
pub struct CalibrationSection {
    /// The training report of this session alone.
    pub training: Option<TrainingReport>,
    /// Whether the paper's thresholds are met.
    pub meets_paper_thresholds: Option<bool>,
    /// Why training failed, if it did.
    pub training_error: Option<String>,
}

/// Order statistics of a set of values.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Summary {
    /// Values.
    pub n: usize,
    /// Median.
    pub median: f64,
    /// 95th percentile.
    pub p95: f64,
    /// 99th percentile.
    pub p99: f64,
    /// Largest.
    pub max: f64,
}

impl Summary {
    /// The statistics of the finite values (None if there are none).
    pub fn of(values: impl IntoIterator<Item = f64>) -> Option<Self> {
        let mut v: Vec<f64> = values.into_iter().filter(|x| x.is_finite()).collect();
        if v.is_empty() {
            return None;
        }
        v.sort_by(f64::total_cmp);
        let q = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize];
        Some(Self {
            n: v.len(),
            median: q(0.5),
            p95: q(0.95),
            p99: q(0.99),
            max: v[v.len() - 1],
        })
    }
}

/// Everything drawn, besides the numbers.
#[derive(Debug, Clone, Default)]
struct Series {
    trace: Trace,
    /// (task time s, mean per 0.5 s of the imagery value — probability or 0/1 — and of the
    /// clench 0/1).
    labels: Vec<(f64, f64, f64)>,
    /// (task time s, latency ms).
    latency_ms: Vec<(f64, f64)>,
    /// (task time s, interval ms).
    interval_ms: Vec<(f64, f64)>,
    ctx: Option<FigureContext>,
}

/// A built report: the numbers and the figures' data.
#[derive(Debug, Clone)]
pub struct Built {
    /// The numbers.
    pub report: SessionReport,
    series: Series,
}

/// Why no report could be made.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// The folder is not a session (no readable manifest).
    #[error("{0}")]
    NotASession(String),
    /// Drawing failed.
    #[error("{0}")]
    Figure(#[from] anyhow::Error),
}

/// Builds the report of the session in `dir`. `active` is the folder a running server is
/// writing, if known (`None`: a manifest still saying `recording` may be either).
///
/// # Errors
/// [`ReportError::NotASession`] if `dir` has no readable manifest.
pub fn build(dir: &Path, active: Option<&str>) -> Result<Built, ReportError> {
    let manifest = Manifest::read(dir).map_err(|e| {
        ReportError::NotASession(format!(
            "{} is not a session folder: {e}",
            dir.file_name()
                .map_or_else(|| dir.display().to_string(), |n| n.to_string_lossy().into()),
        ))
    })?;
    let mut notes = Vec::new();
    let mut status = manifest.status;
    match status {
        SessionStatus::Complete => {}
        SessionStatus::Recording if active == Some(manifest.folder.as_str()) => notes
            .push("still recording: this report shows the session so far (reload for more)".into()),
        // A server that writes another folder (or none) is not writing this one: a crash.
        SessionStatus::Recording => {
            notes.push(
                "the manifest still says recording: the session is being recorded, or the \
                 server stopped without closing it (a crash); this report shows what was written"
                    .into(),
            );
            if active.is_some() {
                status = SessionStatus::Incomplete;
            }
        }
        _ => notes.push(
            "incomplete: the session was not closed normally (stopped by a crash or a shutdown); \
             this report shows what was written"
                .into(),
        ),
    }
    let journal = match journal::read(&dir.join("events.jsonl")) {
        Ok(j) => j,
        Err(e) => {
            notes.push(format!(
                "the journal could not be read ({e}): no control figures"
            ));
            Journal::default()
        }
    };
    if let Some(line) = journal.skipped_truncated_line {
        notes.push(format!(
            "events.jsonl line {line} was cut short (a crash while writing) and is skipped"
        ));
    }
    let ended = journal.entries.iter().find_map(|e| match e {
        Entry::SessionEnd { complete, .. } => Some(*complete),
        _ => None,
    });
    match ended {
        None if journal.entries.is_empty() => notes.push("the journal is empty".into()),
        None => notes
            .push("the journal has no session_end entry: it stops where writing stopped".into()),
        Some(false) => notes.push(
            "the session_end entry says the session did not end normally (a shutdown)".into(),
        ),
        Some(true) => {}
    }
    let complete = status == SessionStatus::Complete && notes.is_empty();
    let mut report = SessionReport {
        schema: "softbci.session-report.v2",
        folder: manifest.folder.clone(),
        kind: manifest.kind,
        status,
        complete,
        notes,
        started_utc: manifest.started_utc.clone(),
        duration_secs: manifest.duration_secs,
        eeg_samples: manifest.eeg.samples,
        cues: manifest.cues.clone(),
        note: manifest.note.clone(),
        journal_entries: journal.entries.len(),
        control: None,
        calibration: None,
    };
    let mut series = Series::default();
    if !manifest.kind.is_calibration() {
        let (section, s) = control(&manifest, &journal);
        if manifest.kind == SessionKind::AdlTask && section.metrics.adl.is_none() {
            report.notes.push(
                "no adl_report entry (written when the session closes): the ADL task metrics \
                 are missing; the figures show the button force and spraying as sampled"
                    .into(),
            );
            report.complete = false;
        }
        report.control = Some(section);
        series = s;
    } else {
        report.calibration = Some(calibration(dir, &manifest));
    }
    Ok(Built { report, series })
}

/// `path` made absolute through its nearest existing ancestor (the rest need not exist yet).
fn resolved(path: &Path) -> Option<PathBuf> {
    let mut rest = Vec::new();
    let mut p = path;
    loop {
        if let Ok(c) = p.canonicalize() {
            return Some(
                rest.iter()
                    .rev()
                    .fold(c, |acc: PathBuf, part| acc.join(part)),
            );
        }
        rest.push(p.file_name()?.to_owned());
        p = match p.parent() {
            Some(parent) if !parent.as_os_str().is_empty() => parent,
            _ => Path::new("."),
        };
    }
}

/// Runs `softbci report`.
///
/// # Errors
/// If `SESSION` is not a session folder, `--out` is refused, or writing fails.
pub fn run(args: &ReportArgs) -> anyhow::Result<()> {
    let session = &args.session;
    if !session.join("manifest.json").is_file() {
        bail!(
            "{} is not a session folder (it has no manifest.json); give a folder under the \
             recordings folder",
            session.display()
        );
    }
    if args.out.exists() && !args.out.is_dir() {
        bail!("--out {} exists and is not a folder", args.out.display());
    }
    // The recording stays as it was recorded: no report files inside a session folder.
    if let (Ok(s), Some(o)) = (session.canonicalize(), resolved(&args.out))
        && o.starts_with(&s)
    {
        bail!(
            "--out {} is inside the session folder; write the report elsewhere (the recording \
             is kept as recorded)",
            args.out.display()
        );
    }
    let non_empty = std::fs::read_dir(&args.out)
        .map(|mut d| d.next().is_some())
        .unwrap_or(false);
    if non_empty && !args.overwrite {
        bail!(
            "--out {} is not empty; choose a new folder, or pass --overwrite to replace the \
             report's own files there (report.html, report.json, fig_*.svg/png; nothing else \
             is touched)",
            args.out.display()
        );
    }
    let built = build(session, None).map_err(|e| anyhow!("{e}"))?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let files = built.write(&args.out)?;
    let r = &built.report;
    println!(
        "{} ({}, {}): wrote {} files to {}",
        r.folder,
        r.kind,
        r.status,
        files.len(),
        args.out.display()
    );
    for n in &r.notes {
        println!("note: {n}");
    }
    Ok(())
}
