//! Pseudo-online and across-run evaluation: what the robot would see from a decoder trained on
//! earlier runs.
//!
//! - [`pseudo_online`] streams a held-out recording through the [`StreamingDecoder`] exactly as
//!   online (a label every hop, 56 ms at 125 Hz) and scores the imagery label stream against the
//!   cue periods: a cue's period runs from its onset to the next cue (PhysioNet's T0/T2 blocks
//!   follow each other), and a label belongs to the period holding the centre of its window.
//!   Each label moves the attractor by [`LABEL_STEP_M`] (+ for imagery, − for rest); the drift
//!   toward the intended direction (+ during imagery, − during rest) is reported in mm/s.
//! - [`across_runs`] scores the trial windows of the held-out recording (the training epoch)
//!   with the trained classifier, and with unsupervised adaptation to the new run: the
//!   Riemannian pipeline re-centres (the tangent-space reference becomes the Riemannian mean of
//!   the new run's unlabeled windows), the log-power pipelines shift the LDA bias so the new
//!   run's mean decision equals the training run's.
//!
//! **Invariant:** pure functions of the model and the recordings.

use super::lda::{Class, Lda};
use super::metrics::{BinaryMetrics, binary_metrics};
use super::model::{ClassifierModel, TrainedDecoder};
use super::riemann::TangentSpace;
use super::stream::StreamingDecoder;
use super::train::{DecoderConfig, TrainError, TrainingRecording, trial_features};
use crate::experiment::graz::CueClass;

/// Attractor step per label, m (the paper: 0.2 mm).
pub const LABEL_STEP_M: f64 = 0.2e-3;

/// What the label stream of one held-out recording looks like.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct OnlineReport {
    /// Labels scored (window centre inside a cue period).
    pub n_labels: usize,
    /// Seconds between labels.
    pub label_period_secs: f64,
    /// Share of labels during imagery periods that say imagery.
    pub imagery_period_accuracy: f64,
    /// Share of labels during rest periods that say rest.
    pub rest_period_accuracy: f64,
    /// Label changes per second (all scored labels).
    pub flips_per_sec: f64,
    /// Mean attractor velocity toward the intended direction during imagery periods, mm/s.
    pub imagery_drift_mm_per_s: f64,
    /// Mean attractor velocity toward the intended direction during rest periods, mm/s.
    pub rest_drift_mm_per_s: f64,
}

fn cue_class(label: CueClass) -> Option<bool> {
    match label {
        CueClass::Imagery => Some(true),
        CueClass::Rest => Some(false),
        _ => None,
    }
}

/// Streams `recording` through `model`'s imagery classifier (see the module docs).
///
/// # Errors
/// [`TrainError::Recording`] when the model has no imagery classifier or cannot run.
pub fn pseudo_online(
    model: &TrainedDecoder,
    recording: &TrainingRecording,
) -> Result<OnlineReport, TrainError> {
    let err = |problem: String| TrainError::Recording {
        name: recording.name.clone(),
        problem,
    };
    let clf = model
        .imagery
        .as_ref()
        .ok_or_else(|| err("the model has no imagery classifier".into()))?;
    let mut dec = StreamingDecoder::new(model).map_err(|e| err(e.to_string()))?;
    let fs = dec.fs_hz();
    let half_window_secs = 0.5 * clf.front_end.window_samples() as f64 / fs;
    let mut cues: Vec<(f64, bool)> = recording
        .cues
        .iter()
        .filter_map(|c| cue_class(c.label).map(|p| (c.t_secs, p)))
        .collect();
    cues.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut labels: Vec<(f64, bool)> = Vec::new();
    dec.push_with(recording.t0_secs, &recording.samples, |w| {
        if let Some(o) = w.imagery {
            labels.push((w.t_last_sample_secs, o.label == Class::Positive));
        }
    })
    .map_err(|e| err(e.to_string()))?;
    let period = clf.front_end.hop_samples() as f64 / fs;
    let end_secs = recording.t0_secs + recording.samples.len() as f64 / fs;
    let truth_at = |t: f64| -> Option<bool> {
        let i = cues.iter().rposition(|(onset, _)| *onset <= t)?;
        let next = cues.get(i + 1).map_or(end_secs, |c| c.0);
        (t < next).then_some(cues[i].1)
    };
    let (mut n_img, mut ok_img, mut n_rest, mut ok_rest) = (0usize, 0usize, 0usize, 0usize);
    let mut flips = 0usize;
    let mut prev: Option<bool> = None;
    for &(t, said) in &labels {
        let Some(truth) = truth_at(t - half_window_secs) else {
            continue;
        };
        if truth {
            n_img += 1;
            ok_img += usize::from(said);
        } else {
            n_rest += 1;
            ok_rest += usize::from(!said);
        }
        if prev.is_some_and(|p| p != said) {
            flips += 1;
        }
        prev = Some(said);
    }
    let share = |ok: usize, n: usize| if n > 0 { ok as f64 / n as f64 } else { 0.0 };
    let n = n_img + n_rest;
    // Each label moves ±step; toward the intended direction on average (2·share − 1)·step.
    let drift = |acc: f64| (2.0 * acc - 1.0) * LABEL_STEP_M * 1e3 / period;
    let (a_img, a_rest) = (share(ok_img, n_img), share(ok_rest, n_rest));
    Ok(OnlineReport {
        n_labels: n,
        label_period_secs: period,
        imagery_period_accuracy: a_img,
        rest_period_accuracy: a_rest,
        flips_per_sec: if n > 1 {
            flips as f64 / ((n - 1) as f64 * period)
        } else {
            0.0
        },
        imagery_drift_mm_per_s: drift(a_img),
        rest_drift_mm_per_s: drift(a_rest),
    })
}

/// Trial-window figures of a model on later runs, without and with unsupervised adaptation.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct AcrossRunsReport {
    /// Trial metrics of the model as trained.
    pub fixed: BinaryMetrics,
    /// Trial metrics after unsupervised adaptation to the test runs (re-centring or bias).
    pub adapted: BinaryMetrics,
    /// What the adaptation did.
    pub adaptation: String,
}

/// Per trial, its feature windows.
type TrialWindows = Vec<Vec<Vec<f64>>>;

/// Feature windows (per trial) and trial labels of recordings under a classifier's front end.
fn windows_of(
    clf: &ClassifierModel,
    config: &DecoderConfig,
    recordings: &[TrainingRecording],
) -> Result<(TrialWindows, Vec<bool>), TrainError> {
    let mut cfg = config.clone();
    cfg.front_end = clf.front_end.clone();
    let cleaning = clf
        .ica
        .as_ref()
        .map(super::model::IcaModel::cleaning_matrix);
    let mut windows = Vec::new();
    let mut labels = Vec::new();
    for r in recordings {
        for t in trial_features(r, &cfg, cleaning)? {
            if let Some(p) = cue_class(t.label) {
                windows.push(t.windows);
                labels.push(p);
            }
        }
    }
    Ok((windows, labels))
}

fn metrics_of(
    windows: &[Vec<Vec<f64>>],
    labels: &[bool],
    prob: impl Fn(&[f64]) -> f64,
) -> BinaryMetrics {
    let p: Vec<f64> = windows
        .iter()
        .map(|w| w.iter().map(|x| prob(x)).sum::<f64>() / w.len().max(1) as f64)
        .collect();
    let pred: Vec<bool> = p.iter().map(|v| *v > 0.5).collect();
    binary_metrics(labels, &pred, &p)
}

/// Scores `model`'s imagery classifier on the trials of `test` (trained on `train`; `config`
/// gives the epoch), without and with unsupervised adaptation (module docs).
///
/// # Errors
/// [`TrainError`] when the model has no imagery classifier, or a recording is unusable.
pub fn across_runs(
    model: &TrainedDecoder,
    config: &DecoderConfig,
    train: &[TrainingRecording],
    test: &[TrainingRecording],
) -> Result<AcrossRunsReport, TrainError> {
    let clf = model
        .imagery
        .as_ref()
        .ok_or_else(|| TrainError::Recording {
            name: "model".into(),
            problem: "no imagery classifier".into(),
        })?;
    let (test_w, test_y) = windows_of(clf, config, test)?;
    let map = |ts: &TangentSpace, x: &[f64]| {
        let mut v = vec![0.0; x.len()];
        ts.transform(x, &mut v);
        v
    };
    let lda: &Lda = &clf.lda;
    let fixed = metrics_of(&test_w, &test_y, |x| match &clf.tangent {
        Some(ts) => lda.probability(&map(ts, x)),
        None => lda.probability(x),
    });
    let all_test: Vec<&Vec<f64>> = test_w.iter().flatten().collect();
    let (adapted, adaptation) = match &clf.tangent {
        Some(ts) => match TangentSpace::fit(&all_test, ts.n_bands()) {
            Ok(re) => (
                metrics_of(&test_w, &test_y, |x| lda.probability(&map(&re, x))),
                format!(
                    "re-centred: tangent reference = Riemannian mean of the {} unlabeled test windows",
                    all_test.len()
                ),
            ),
            Err(e) => (fixed.clone(), format!("not adapted: {e}")),
        },
        None => {
            let (train_w, _) = windows_of(clf, config, train)?;
            let mean_decision = |w: &[Vec<Vec<f64>>]| {
                let all: Vec<f64> = w.iter().flatten().map(|x| lda.decision(x)).collect();
                all.iter().sum::<f64>() / all.len().max(1) as f64
            };
            let shift = mean_decision(&test_w) - mean_decision(&train_w);
            let mut shifted = lda.clone();
            shifted.bias -= shift;
            (
                metrics_of(&test_w, &test_y, |x| shifted.probability(x)),
                format!(
                    "LDA bias shifted by {:+.3} so the test runs' mean decision equals the training runs'",
                    -shift
                ),
            )
        }
    };
    Ok(AcrossRunsReport {
        fixed,
        adapted,
        adaptation,
    })
}
