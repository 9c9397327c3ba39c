//! Trials: epochs at the cues, and their feature windows and ERD/ERS traces through the
//! streaming front end.

use super::*;

/// A trial found in a recording.
pub(super) struct Trial {
    /// Index of the cue in the recording.
    pub(super) cue: usize,
    pub(super) label: CueClass,
    pub(super) t_cue_secs: f64,
    /// Exclusive end sample (front-end output index) of each window.
    pub(super) window_ends: Vec<usize>,
    /// First sample of the ERD/ERS trace (output index), if the trace fits.
    pub(super) erds_start: Option<usize>,
}

/// Windows and traces of one recording.
pub(super) struct Extracted {
    pub(super) features: Vec<Vec<Vec<f64>>>,
    pub(super) labels: Vec<CueClass>,
    /// Per trial, per band, per channel: the ERD/ERS power trace.
    pub(super) traces: Vec<Option<Vec<[Vec<f64>; N_CHANNELS]>>>,
}

/// The feature windows of one classifier's trials from one variant's extractions.
pub(super) fn window_set(extracted: &[Extracted], which: Classifier) -> WindowSet {
    let mut set = WindowSet::default();
    let mut trial = 0;
    for ex in extracted {
        for (feats, label) in ex.features.iter().zip(&ex.labels) {
            if label.classifier() != which {
                continue;
            }
            for f in feats {
                set.rows.push(f.clone());
                set.positive.push(label.is_positive());
                set.trial.push(trial);
            }
            trial += 1;
        }
    }
    set
}

/// Feature windows of one trial, as the trainer sees them.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct TrialFeatures {
    /// Cue class.
    pub label: CueClass,
    /// Cue time, s (recording clock).
    pub t_cue_secs: f64,
    /// Exclusive end sample of each window in the recording (front-end output index).
    pub window_ends: Vec<usize>,
    /// One feature vector per window.
    pub windows: Vec<Vec<f64>>,
}

/// The feature windows of every usable cue of `recording` with the front end of `config` and an
/// optional ICA cleaning matrix — what [`train`] fits on (for plots and checks).
///
/// # Errors
/// [`TrainError`] for an invalid configuration.
pub fn trial_features(
    recording: &TrainingRecording,
    config: &DecoderConfig,
    cleaning: Option<nalgebra::Matrix3<f64>>,
) -> Result<Vec<TrialFeatures>, TrainError> {
    config.validate()?;
    let (trials, _) = plan_trials(recording, config, &config.front_end)?;
    let ex = extract(recording, &trials, &config.front_end, cleaning, 0)?;
    Ok(trials
        .iter()
        .zip(ex.features)
        .map(|(t, windows)| TrialFeatures {
            label: t.label,
            t_cue_secs: t.t_cue_secs,
            window_ends: t.window_ends.clone(),
            windows,
        })
        .collect())
}

/// Epoch windows (and ERD/ERS trace starts) of every usable cue, plus the skipped cues.
pub(super) fn plan_trials(
    r: &TrainingRecording,
    config: &DecoderConfig,
    fe_cfg: &FrontEndConfig,
) -> Result<(Vec<Trial>, Vec<String>), TrainError> {
    let fs = fe_cfg.fs_hz;
    let probe = FeatureExtractor::new(fe_cfg, None).map_err(TrainError::FrontEnd)?;
    let shift = probe.epoch_shift_samples();
    let win = probe.window_samples();
    let hop = probe.hop_samples();
    let n_win = config.windows_per_trial();
    let erds_len = span_samples(&config.erds, fs);
    let mut trials = Vec::new();
    let mut skipped = Vec::new();
    for (cue_index, cue) in r.cues.iter().enumerate() {
        let c = (cue.t_secs - r.t0_secs) * fs;
        let first = (c + config.epoch.start_secs * fs - 1e-9).ceil();
        let last_end = first + (win + (n_win - 1) * hop + shift) as f64;
        if first < 0.0 {
            skipped.push(format!(
                "{} cue at {:.3} s: epoch starts before the recording",
                cue.label.name(),
                cue.t_secs
            ));
            continue;
        }
        if last_end > r.samples.len() as f64 {
            skipped.push(format!(
                "{} cue at {:.3} s: epoch ends after the recording",
                cue.label.name(),
                cue.t_secs
            ));
            continue;
        }
        let first = first as usize;
        let window_ends = (0..n_win).map(|j| first + win + j * hop + shift).collect();
        let es = (c + config.erds.span_start_secs * fs).round() + shift as f64;
        let erds_start = if es >= 0.0 && es + erds_len as f64 <= r.samples.len() as f64 {
            Some(es as usize)
        } else {
            None
        };
        trials.push(Trial {
            cue: cue_index,
            label: cue.label,
            t_cue_secs: cue.t_secs,
            window_ends,
            erds_start,
        });
    }
    Ok((trials, skipped))
}

/// Runs the front end over a recording and collects the requested windows and traces.
pub(super) fn extract(
    r: &TrainingRecording,
    trials: &[Trial],
    cfg: &FrontEndConfig,
    cleaning: Option<nalgebra::Matrix3<f64>>,
    erds_len: usize,
) -> Result<Extracted, TrainError> {
    let mut fx = FeatureExtractor::new(cfg, cleaning).map_err(TrainError::FrontEnd)?;
    let n_feat = fx.n_features();
    let n_bands = fx.n_bands();
    // Requests sorted by window end: (end, trial, window).
    let mut requests: Vec<(usize, usize, usize)> = trials
        .iter()
        .enumerate()
        .flat_map(|(t, tr)| {
            tr.window_ends
                .iter()
                .enumerate()
                .map(move |(w, &e)| (e, t, w))
        })
        .collect();
    requests.sort_unstable();
    let mut features: Vec<Vec<Vec<f64>>> = trials
        .iter()
        .map(|t| vec![vec![0.0; n_feat]; t.window_ends.len()])
        .collect();
    let mut traces: Vec<Option<Vec<[Vec<f64>; N_CHANNELS]>>> = trials
        .iter()
        .map(|t| {
            t.erds_start.map(|_| {
                (0..n_bands)
                    .map(|_| std::array::from_fn(|_| Vec::with_capacity(erds_len)))
                    .collect()
            })
        })
        .collect();
    let mut next = 0;
    for (i, frame) in r.samples.iter().enumerate() {
        fx.push(frame);
        let done = i + 1; // samples processed = exclusive end index
        while next < requests.len() && requests[next].0 == done {
            let (_, t, w) = requests[next];
            fx.features(&mut features[t][w]);
            next += 1;
        }
        for (t, tr) in trials.iter().enumerate() {
            if let (Some(start), Some(tr_traces)) = (tr.erds_start, traces[t].as_mut())
                && i >= start
                && i < start + erds_len
            {
                for (b, per_band) in tr_traces.iter_mut().enumerate() {
                    let y = fx.band_output(b);
                    for c in 0..N_CHANNELS {
                        per_band[c].push(y[c] * y[c]);
                    }
                }
            }
        }
    }
    if next < requests.len() {
        return Err(TrainError::Recording {
            name: r.name.clone(),
            problem: "internal: a feature window ended after the recording".into(),
        });
    }
    Ok(Extracted {
        features,
        labels: trials.iter().map(|t| t.label).collect(),
        traces,
    })
}

/// Step 3: the trials every variant can use (a cue one variant's epoch cannot hold is dropped
/// for all, so candidates compare on the same trials), and their feature windows per variant.
pub(super) fn extract_variants(
    recordings: &[TrainingRecording],
    config: &DecoderConfig,
    variants: &[Variant],
    ica: Option<&IcaModel>,
) -> Result<(Vec<RecordingSummary>, Vec<Vec<Extracted>>), TrainError> {
    let fs = config.front_end.fs_hz;
    let cleaning_of =
        |v: &Variant| ica.map(|fit| fit.with_removed(v.removed.clone()).cleaning_matrix());
    let mut summaries = Vec::new();
    let mut per_variant: Vec<Vec<Extracted>> = variants.iter().map(|_| Vec::new()).collect();
    for r in recordings {
        let plans = variants
            .iter()
            .map(|v| plan_trials(r, config, &v.front_end))
            .collect::<Result<Vec<_>, _>>()?;
        let common: Vec<usize> = plans
            .first()
            .map(|(t, _)| t.iter().map(|t| t.cue).collect::<Vec<usize>>())
            .unwrap_or_default()
            .into_iter()
            .filter(|c| plans.iter().all(|(t, _)| t.iter().any(|t| t.cue == *c)))
            .collect();
        let mut skipped: Vec<String> = Vec::new();
        for (_, s) in &plans {
            for reason in s {
                if !skipped.contains(reason) {
                    skipped.push(reason.clone());
                }
            }
        }
        summaries.push(RecordingSummary {
            name: r.name.clone(),
            n_samples: r.samples.len(),
            duration_secs: r.samples.len() as f64 / fs,
            n_cues: r.cues.len(),
            n_used: common.len(),
            skipped,
        });
        for ((v, (trials, _)), out) in variants.iter().zip(plans).zip(&mut per_variant) {
            let trials: Vec<Trial> = trials
                .into_iter()
                .filter(|t| common.contains(&t.cue))
                .collect();
            out.push(extract(r, &trials, &v.front_end, cleaning_of(v), 0)?);
        }
    }
    Ok((summaries, per_variant))
}

/// Step 6: ERD/ERS per class present, derivation and band, on the configured (paper) front end
/// with `cleaning` (the imagery classifier's ICA cleaning).
pub(super) fn erds_curves(
    recordings: &[TrainingRecording],
    config: &DecoderConfig,
    cleaning: Option<nalgebra::Matrix3<f64>>,
) -> Result<Vec<ErdsCurve>, TrainError> {
    let fe_cfg = &config.front_end;
    let fs = fe_cfg.fs_hz;
    let erds_len = span_samples(&config.erds, fs);
    let mut erds_extracted = Vec::new();
    for r in recordings {
        let (trials, _) = plan_trials(r, config, fe_cfg)?;
        erds_extracted.push(extract(r, &trials, fe_cfg, cleaning, erds_len)?);
    }
    let mut curves = Vec::new();
    for class in [
        CueClass::Rest,
        CueClass::Imagery,
        CueClass::Relax,
        CueClass::Clench,
    ] {
        for (b, band) in fe_cfg.bands.iter().enumerate() {
            for ch in 0..N_CHANNELS {
                let traces: Vec<&[f64]> = erds_extracted
                    .iter()
                    .flat_map(|ex| ex.labels.iter().zip(&ex.traces))
                    .filter(|(l, _)| **l == class)
                    .filter_map(|(_, t)| t.as_ref().map(|t| t[b][ch].as_slice()))
                    .collect();
                if let Some(series) = erds(&traces, fs, &config.erds) {
                    curves.push(ErdsCurve {
                        class,
                        channel: ch,
                        channel_name: config.derivations.get(ch).cloned().unwrap_or_default(),
                        band: *band,
                        series,
                    });
                }
            }
        }
    }
    Ok(curves)
}
