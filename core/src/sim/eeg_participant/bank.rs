//! The per-class epochs of one person's play recordings: cutting, checks, mean removal.

use super::*;

/// One annotated epoch of a recording.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlayEpoch {
    /// The class the person was doing.
    pub class: Intent,
    /// Onset, s from the recording's first sample.
    pub onset_secs: f64,
    /// Length, s.
    pub duration_secs: f64,
}

/// One recording to play from: the derivations at the decoder's rate and the annotated epochs.
#[derive(Debug, Clone, PartialEq)]
pub struct PlayRecording {
    /// Name used in errors (the file path).
    pub name: String,
    /// Samples of the three derivations, µV.
    pub samples: Vec<Frame>,
    /// The epochs.
    pub epochs: Vec<PlayEpoch>,
}

/// Splicing settings.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(default, deny_unknown_fields))]
pub struct SpliceConfig {
    /// Sampling rate of the samples, Hz (the decoder's).
    pub fs_hz: f64,
    /// Start of each epoch dropped (the recorded person's reaction to the cue), s.
    pub skip_secs: f64,
    /// Length of the equal-power cross-fade at every join, s.
    pub crossfade_secs: f64,
    /// Synthetic EMG of a clench on recordings without clench epochs, µV RMS per derivation.
    pub emg_uv: [f64; 3],
    /// Time constant of the synthetic EMG's onset and release, s.
    pub emg_tau_secs: f64,
}

impl Default for SpliceConfig {
    fn default() -> Self {
        Self {
            fs_hz: 125.0,
            skip_secs: 0.5,
            crossfade_secs: 0.1,
            emg_uv: [25.0, 15.0, 25.0],
            emg_tau_secs: 0.075,
        }
    }
}

/// Why a bank cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EegBankError {
    /// A setting is out of range.
    #[error("invalid splice setting `{0}`")]
    BadConfig(&'static str),
    /// A recording contains no usable epoch of any needed class.
    #[error("{name}: no epoch of rest or imagery (at least {min_secs:.2} s long) to play")]
    NoEpochs {
        /// The recording.
        name: String,
        /// The shortest usable epoch, s.
        min_secs: f64,
    },
    /// No recording has an epoch of a needed class.
    #[error("{names}: no epoch of class {class} to play")]
    MissingClass {
        /// The recordings, comma-separated.
        names: String,
        /// The class.
        class: &'static str,
    },
    /// An epoch lies outside its recording or a sample is not finite.
    #[error("{name}: {problem}")]
    Recording {
        /// The recording.
        name: String,
        /// What is wrong.
        problem: String,
    },
}

/// Seconds of one class in a bank.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct ClassSupply {
    /// Epochs.
    pub epochs: usize,
    /// Samples after the skip, s.
    pub available_secs: f64,
}

/// The per-class epochs of one person's play recordings, ready to splice.
#[derive(Debug, Clone, PartialEq)]
pub struct EegBank {
    pub(super) config: SpliceConfig,
    pub(super) names: String,
    /// Epochs of rest, imagery and clench (index [`class_index`]), mean removed.
    pub(super) classes: [Vec<Vec<Frame>>; 3],
}

pub(super) fn class_index(class: Intent) -> usize {
    match class {
        Intent::Rest => 0,
        Intent::Imagery => 1,
        Intent::Clench => 2,
    }
}

pub(super) const CLASS_NAMES: [&str; 3] = ["rest", "imagery", "clench"];

impl EegBank {
    /// Cuts the epochs of `recordings` (see the module docs). Rest and imagery are needed;
    /// clench is optional.
    ///
    /// # Errors
    /// [`EegBankError`] naming the recording(s): bad settings, an epoch outside its recording, a
    /// non-finite sample, a recording without a usable rest or imagery epoch, or a needed class
    /// missing from all of them.
    pub fn new(recordings: &[PlayRecording], config: SpliceConfig) -> Result<Self, EegBankError> {
        let ok = |v: f64, lo: f64| v.is_finite() && v >= lo;
        if !(ok(config.fs_hz, 0.0) && config.fs_hz > 0.0) {
            return Err(EegBankError::BadConfig("fs_hz"));
        }
        if !ok(config.skip_secs, 0.0) {
            return Err(EegBankError::BadConfig("skip_secs"));
        }
        if !(ok(config.crossfade_secs, 0.0) && config.crossfade_secs * config.fs_hz >= 1.0) {
            return Err(EegBankError::BadConfig("crossfade_secs"));
        }
        if !(config.emg_uv.iter().all(|v| ok(*v, 0.0)) && ok(config.emg_tau_secs, 0.0)) {
            return Err(EegBankError::BadConfig("emg"));
        }
        let fade = fade_len(&config);
        // An epoch must hold two joins and something between them.
        let min_len = 3 * fade;
        let mut classes: [Vec<Vec<Frame>>; 3] = Default::default();
        for rec in recordings {
            let mut useful = 0usize;
            if let Some(k) = rec
                .samples
                .iter()
                .position(|f| f.iter().any(|v| !v.is_finite()))
            {
                return Err(EegBankError::Recording {
                    name: rec.name.clone(),
                    problem: format!("sample {k} is not finite"),
                });
            }
            for e in &rec.epochs {
                if !(e.onset_secs.is_finite() && e.duration_secs.is_finite())
                    || e.onset_secs < 0.0
                    || e.duration_secs < 0.0
                {
                    return Err(EegBankError::Recording {
                        name: rec.name.clone(),
                        problem: format!(
                            "epoch at {} s lasting {} s is not a valid span",
                            e.onset_secs, e.duration_secs
                        ),
                    });
                }
                let start = ((e.onset_secs + config.skip_secs) * config.fs_hz).round() as usize;
                let end = (((e.onset_secs + e.duration_secs) * config.fs_hz).round() as usize)
                    .min(rec.samples.len());
                if end < start + min_len {
                    continue;
                }
                let mut epoch = rec.samples[start..end].to_vec();
                remove_mean(&mut epoch);
                if e.class != Intent::Clench {
                    useful += 1;
                }
                classes[class_index(e.class)].push(epoch);
            }
            if useful == 0 {
                return Err(EegBankError::NoEpochs {
                    name: rec.name.clone(),
                    min_secs: min_len as f64 / config.fs_hz + config.skip_secs,
                });
            }
        }
        let names = recordings
            .iter()
            .map(|r| r.name.as_str())
            .collect::<Vec<_>>()
            .join(", ");
        for class in [Intent::Rest, Intent::Imagery] {
            if classes[class_index(class)].is_empty() {
                return Err(EegBankError::MissingClass {
                    names,
                    class: CLASS_NAMES[class_index(class)],
                });
            }
        }
        Ok(Self {
            config,
            names,
            classes,
        })
    }

    /// The settings.
    pub fn config(&self) -> &SpliceConfig {
        &self.config
    }

    /// The recordings' names, comma-separated.
    pub fn names(&self) -> &str {
        &self.names
    }

    /// Whether the recordings had clench epochs (else clenches are synthetic EMG on rest).
    pub fn has_clench(&self) -> bool {
        !self.classes[2].is_empty()
    }

    /// The epochs of `class` as played (skip dropped, mean removed).
    pub fn epochs(&self, class: Intent) -> &[Vec<Frame>] {
        &self.classes[class_index(class)]
    }

    /// Epochs and seconds of `class`.
    pub fn supply(&self, class: Intent) -> ClassSupply {
        let e = &self.classes[class_index(class)];
        ClassSupply {
            epochs: e.len(),
            available_secs: e.iter().map(Vec::len).sum::<usize>() as f64 / self.config.fs_hz,
        }
    }
}

pub(super) fn fade_len(config: &SpliceConfig) -> usize {
    ((config.crossfade_secs * config.fs_hz).round() as usize).max(1)
}

pub(super) fn remove_mean(epoch: &mut [Frame]) {
    let n = epoch.len().max(1) as f64;
    for c in 0..N_CHANNELS {
        let mean = epoch.iter().map(|f| f[c]).sum::<f64>() / n;
        for f in epoch.iter_mut() {
            f[c] -= mean;
        }
    }
}
