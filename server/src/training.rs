//! Training the decoder from recorded calibration sessions: read each session's EDF+ file (the
//! three derivations and the `cue/...` annotations), train with the paper's settings, keep the
//! result until the operator accepts it (or trains again).

use std::collections::HashMap;
use std::path::Path;
use std::sync::{Arc, Mutex};

use softbci_core::decode::{
    self, Cue, CueClass, DecoderConfig, IcaRemoval, TrainedDecoder, TrainingRecording,
    TrainingReport,
};
use softbci_core::dsp::detect_mains;
use softbci_hardware::edf;

use crate::record::{DERIVATIONS, Manifest};
use crate::wire::{Mains, SessionKind, TrainRequest};

/// The paper's acceptance threshold for the imagery classifier (OpenViBE-compatible CV).
pub const PAPER_IMAGERY_THRESHOLD: f64 = 0.75;
/// The paper's acceptance threshold for the jaw classifier.
pub const PAPER_JAW_THRESHOLD: f64 = 0.85;

/// Why training failed.
#[derive(Debug, thiserror::Error)]
pub enum TrainingError {
    /// The request names no session, an unknown session or a session of the wrong kind.
    #[error("{0}")]
    Request(String),
    /// A recording could not be read.
    #[error("session {folder}: {message}")]
    Recording {
        /// The session.
        folder: String,
        /// What is wrong.
        message: String,
    },
    /// The trainer refused (too few trials, a class missing, …).
    #[error("{0}")]
    Train(#[from] decode::TrainError),
}

/// A finished training.
#[derive(Debug, Clone)]
pub struct Trained {
    /// The model.
    pub model: TrainedDecoder,
    /// The report.
    pub report: TrainingReport,
    /// Whether the paper's thresholds are met.
    pub meets_paper_thresholds: bool,
}

/// Trainings waiting for the operator, by id.
#[derive(Debug, Clone, Default)]
pub struct TrainingStore {
    inner: Arc<Mutex<(u64, HashMap<String, Trained>)>>,
}

impl TrainingStore {
    /// Keeps `t` and returns its id.
    pub fn insert(&self, t: Trained) -> String {
        let mut g = self
            .inner
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        g.0 += 1;
        let id = format!("training-{}", g.0);
        g.1.insert(id.clone(), t);
        id
    }

    /// The training `id`.
    pub fn get(&self, id: &str) -> Option<Trained> {
        let g = self
            .inner
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        g.1.get(id).cloned()
    }
}

/// Reads a recorded session as a training recording (EEG from the EDF+ file, cues from its
/// annotations, both on the file's clock).
///
/// # Errors
/// [`TrainingError::Recording`] naming the session and the problem.
pub fn read_session(root: &Path, folder: &str) -> Result<TrainingRecording, TrainingError> {
    let err = |message: String| TrainingError::Recording {
        folder: folder.to_owned(),
        message,
    };
    if folder.contains('/') || folder.contains('\\') || folder.starts_with('.') {
        return Err(err("not a session name".into()));
    }
    let dir = root.join(folder);
    let manifest = Manifest::read(&dir).map_err(|e| err(e.to_string()))?;
    let path = dir.join(&manifest.eeg.file);
    let file = edf::read_edf_with(&path, edf::ReadOptions { recover: true })
        .map_err(|e| err(e.to_string()))?;
    let mut channels = Vec::with_capacity(3);
    for d in DERIVATIONS {
        let sig = file
            .signal(&format!("EEG {d}"))
            .ok_or_else(|| err(format!("no signal `EEG {d}` in {}", path.display())))?;
        channels.push(sig);
    }
    let n = channels.iter().map(|c| c.samples.len()).min().unwrap_or(0);
    let samples = (0..n)
        .map(|i| {
            [
                channels[0].samples[i],
                channels[1].samples[i],
                channels[2].samples[i],
            ]
        })
        .collect();
    let cues = file
        .annotations
        .iter()
        .filter_map(|a| {
            CueClass::from_annotation(&a.text).map(|label| Cue {
                t_secs: a.onset_secs,
                label,
            })
        })
        .collect();
    Ok(TrainingRecording {
        name: folder.to_owned(),
        t0_secs: 0.0,
        samples,
        cues,
    })
}

/// Trains from the sessions a request names.
///
/// # Errors
/// [`TrainingError`] naming what is missing or wrong.
pub fn train(root: &Path, req: &TrainRequest) -> Result<Trained, TrainingError> {
    if req.imagery.is_empty() && req.jaw.is_empty() {
        return Err(TrainingError::Request(
            "name at least one imagery or jaw calibration session".into(),
        ));
    }
    let mut recordings = Vec::new();
    for (folders, kind) in [
        (&req.imagery, SessionKind::ImageryCalibration),
        (&req.jaw, SessionKind::JawCalibration),
    ] {
        for f in folders {
            let rec = read_session(root, f)?;
            let manifest = Manifest::read(&root.join(f)).map_err(|e| TrainingError::Recording {
                folder: f.clone(),
                message: e.to_string(),
            })?;
            if manifest.kind != kind {
                return Err(TrainingError::Request(format!(
                    "session {f} is a {} session, not {kind}",
                    manifest.kind
                )));
            }
            recordings.push(rec);
        }
    }
    let mut config = DecoderConfig::paper();
    // Graz timing: fixation 3 s before the cue, imagery until 5 s after it. ERD/ERS is shown
    // over the whole trial against the fixation period (the paper's Fig. 3).
    config.erds.span_start_secs = -3.0;
    config.erds.span_end_secs = 5.0;
    config.erds.baseline_start_secs = -3.0;
    config.erds.baseline_end_secs = 0.0;
    config.lda = req.lda.unwrap_or_default().into();
    if let Some(p) = req.prior {
        config.prior = p;
    }
    if let Some(p) = req.pipeline {
        config.pipeline = p;
    }
    let mains_note = match req.mains.unwrap_or_default() {
        Mains::Auto => {
            let channels: Vec<Vec<f64>> = (0..3)
                .map(|c| {
                    recordings
                        .iter()
                        .flat_map(|r| r.samples.iter().map(move |f| f[c]))
                        .collect()
                })
                .collect();
            let refs: Vec<&[f64]> = channels.iter().map(Vec::as_slice).collect();
            let est = detect_mains(&refs, config.front_end.fs_hz);
            config.front_end.notch_hz = est.line_hz;
            format!("mains notch: detected {}", est.describe())
        }
        Mains::Off => {
            config.front_end.notch_hz = None;
            "mains notch: off (operator)".into()
        }
        fixed @ (Mains::Hz50 | Mains::Hz60) => {
            let hz = if fixed == Mains::Hz50 { 50.0 } else { 60.0 };
            config.front_end.notch_hz = Some(hz);
            format!("mains notch: {hz} Hz (operator)")
        }
    };
    if let Some(remove) = &req.ica_remove {
        if remove.iter().any(|i| *i >= 3) {
            return Err(TrainingError::Request(
                "ica_remove: components are numbered 0, 1, 2".into(),
            ));
        }
        config.ica.removal = IcaRemoval::Components(remove.clone());
    }
    let (model, mut report) = decode::train(&recordings, &config)?;
    report.warnings.insert(0, mains_note);
    let imagery_ok = report
        .imagery
        .as_ref()
        .is_none_or(|c| c.openvibe_cv.mean_accuracy >= PAPER_IMAGERY_THRESHOLD);
    let jaw_ok = report
        .jaw
        .as_ref()
        .is_none_or(|c| c.openvibe_cv.mean_accuracy >= PAPER_JAW_THRESHOLD);
    Ok(Trained {
        model,
        meets_paper_thresholds: imagery_ok && jaw_ok,
        report,
    })
}
