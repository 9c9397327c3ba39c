//! Training settings and errors.

use super::*;

/// How the components to remove are chosen.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum IcaRemoval {
    /// Remove what the flag rule flags (default).
    #[default]
    Flagged,
    /// Remove exactly these components (the operator's choice; may be empty).
    Components(Vec<usize>),
}

/// ICA settings.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct IcaConfig {
    /// Fit and apply ICA (the paper: on).
    pub enabled: bool,
    /// Which components to remove.
    pub removal: IcaRemoval,
    /// Seed of the initial unmixing guess.
    pub seed: u64,
    /// Iteration cap.
    pub max_iter: usize,
    /// Convergence tolerance.
    pub tol: f64,
    /// Band the fit data are filtered to (drift and line noise out), Hz.
    pub fit_band: Band,
}

impl Default for IcaConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            removal: IcaRemoval::Flagged,
            seed: 0,
            max_iter: 1000,
            tol: 1e-6,
            fit_band: Band::new(1.0, 40.0),
        }
    }
}

/// Epoch around each cue, s.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct EpochConfig {
    /// Epoch start relative to the cue, s (OpenViBE: −0.2).
    pub start_secs: f64,
    /// Epoch end relative to the cue, s (OpenViBE: +2.3).
    pub end_secs: f64,
}

impl Default for EpochConfig {
    fn default() -> Self {
        Self {
            start_secs: -0.2,
            end_secs: 2.3,
        }
    }
}

/// Cross-validation settings.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct CvConfig {
    /// Folds of the honest trial-wise CV (also the minimum trials per class).
    pub folds: usize,
    /// Folds of the OpenViBE-compatible CV.
    pub openvibe_folds: usize,
}

impl Default for CvConfig {
    fn default() -> Self {
        Self {
            folds: 5,
            openvibe_folds: 10,
        }
    }
}

/// Everything the decoder is trained with. Defaults follow the spec's first table.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields, default))]
pub struct DecoderConfig {
    /// Derivation names, e.g. `["FC3-CP3", "FCz-CPz", "FC4-CP4"]` (stored with the model).
    pub derivations: Vec<String>,
    /// Notch, bands, order, window, hop, feature kind, alignment.
    pub front_end: FrontEndConfig,
    /// ICA on/off and the components removed.
    pub ica: IcaConfig,
    /// LDA estimator of the paper pipeline.
    pub lda: LdaKind,
    /// Class priors of every pipeline's LDA (default balanced; `empirical` = scikit-learn's and
    /// OpenViBE's class shares).
    pub prior: ClassPrior,
    /// Pipeline, or the automatic per-participant choice (see [`crate::decode::pipeline`]).
    pub pipeline: PipelineChoice,
    /// Filter bank of the shrinkage pipeline.
    pub wide_bands: Vec<Band>,
    /// Bands of the Riemannian pipeline (one covariance per band).
    pub riemann_bands: Vec<Band>,
    /// Epoch around each cue.
    pub epoch: EpochConfig,
    /// Cross-validation.
    pub cv: CvConfig,
    /// ERD/ERS intervals.
    pub erds: ErdsConfig,
}

impl Default for DecoderConfig {
    fn default() -> Self {
        Self {
            derivations: Vec::new(),
            front_end: FrontEndConfig::default(),
            ica: IcaConfig::default(),
            lda: LdaKind::default(),
            prior: ClassPrior::Balanced,
            pipeline: PipelineChoice::default(),
            wide_bands: pipeline::bands(&pipeline::DEFAULT_WIDE_BANDS),
            riemann_bands: pipeline::bands(&pipeline::DEFAULT_RIEMANN_BANDS),
            epoch: EpochConfig::default(),
            cv: CvConfig::default(),
            erds: ErdsConfig::default(),
        }
    }
}

impl DecoderConfig {
    /// The paper's defaults with the project's three derivations.
    pub fn paper() -> Self {
        Self {
            derivations: ["FC3-CP3", "FCz-CPz", "FC4-CP4"].map(String::from).to_vec(),
            ..Self::default()
        }
    }

    /// Checks every value.
    ///
    /// # Errors
    /// [`TrainError::Config`] naming the field.
    pub fn validate(&self) -> Result<(), TrainError> {
        let bad = |field: &str, problem: String| {
            Err(TrainError::Config {
                field: field.to_string(),
                problem,
            })
        };
        self.front_end.validate().map_err(TrainError::FrontEnd)?;
        if !(self.epoch.start_secs.is_finite()
            && self.epoch.end_secs.is_finite()
            && self.epoch.end_secs > self.epoch.start_secs)
        {
            return bad(
                "epoch",
                format!(
                    "[{}, {}] s is not an interval",
                    self.epoch.start_secs, self.epoch.end_secs
                ),
            );
        }
        if self.epoch_samples() < self.front_end.window_samples() {
            return bad(
                "epoch",
                format!(
                    "{} s is shorter than the {} s window",
                    self.epoch.end_secs - self.epoch.start_secs,
                    self.front_end.window_secs
                ),
            );
        }
        if self.cv.folds < 2 {
            return bad(
                "cv.folds",
                format!("needs at least 2, got {}", self.cv.folds),
            );
        }
        if self.cv.openvibe_folds < 2 {
            return bad(
                "cv.openvibe_folds",
                format!("needs at least 2, got {}", self.cv.openvibe_folds),
            );
        }
        if let IcaRemoval::Components(c) = &self.ica.removal {
            if let Some(bad_c) = c.iter().find(|&&i| i >= N_CHANNELS) {
                return bad(
                    "ica.removal",
                    format!("component {bad_c} does not exist (0..{N_CHANNELS})"),
                );
            }
            let mut distinct = c.clone();
            distinct.sort_unstable();
            distinct.dedup();
            if distinct.len() >= N_CHANNELS {
                return bad(
                    "ica.removal",
                    format!(
                        "removing components {c:?} removes every component: nothing of the EEG would remain"
                    ),
                );
            }
        }
        for p in self.pipeline.pipelines() {
            let (fe, _) = pipeline_front_end(p, self);
            fe.validate().map_err(|e| TrainError::Config {
                field: match p {
                    PipelineKind::Paper => "front_end",
                    PipelineKind::Shrinkage => "wide_bands",
                    PipelineKind::Riemann => "riemann_bands",
                }
                .to_string(),
                problem: e.to_string(),
            })?;
        }
        if !self.derivations.is_empty() && self.derivations.len() != N_CHANNELS {
            return bad(
                "derivations",
                format!(
                    "{} given, exactly {N_CHANNELS} needed",
                    self.derivations.len()
                ),
            );
        }
        Ok(())
    }

    /// Samples per epoch (trunc of the duration, as OpenViBE: 2.5 s → 312 at 125 Hz).
    pub fn epoch_samples(&self) -> usize {
        ((self.epoch.end_secs - self.epoch.start_secs) * self.front_end.fs_hz + 1e-9)
            .floor()
            .max(0.0) as usize
    }

    /// Feature windows per trial.
    pub fn windows_per_trial(&self) -> usize {
        let (e, w, h) = (
            self.epoch_samples(),
            self.front_end.window_samples(),
            self.front_end.hop_samples().max(1),
        );
        if e < w { 0 } else { (e - w) / h + 1 }
    }
}

/// Why training failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrainError {
    /// A configuration value is invalid.
    #[error("invalid decoder setting `{field}`: {problem}")]
    Config {
        /// Field.
        field: String,
        /// Problem.
        problem: String,
    },
    /// The front end settings are invalid.
    #[error(transparent)]
    FrontEnd(DspError),
    /// A recording is unusable.
    #[error("{name}: {problem}")]
    Recording {
        /// Recording name (file).
        name: String,
        /// Problem.
        problem: String,
    },
    /// A sample is NaN or infinite.
    #[error("{recording}: sample {sample} of {channel} is not a finite number")]
    NonFinite {
        /// Recording name (file).
        recording: String,
        /// Sample index.
        sample: usize,
        /// Channel or derivation.
        channel: String,
    },
    /// No cue of any trainable class was usable.
    #[error(
        "no usable cues in {recordings}: need rest/imagery or relax/clench cues whose epochs fit in the recording"
    )]
    NoCues {
        /// Recording names.
        recordings: String,
    },
    /// A class has fewer trials than the cross-validation needs.
    #[error(
        "too few trials for the {classifier} classifier: class {class} has {got} usable trials in {recordings}, at least {needed} are needed"
    )]
    TooFewTrials {
        /// `imagery` or `jaw`.
        classifier: String,
        /// Class name.
        class: String,
        /// Usable trials.
        got: usize,
        /// Minimum (the number of CV folds).
        needed: usize,
        /// Recording names.
        recordings: String,
    },
    /// The ICA fit failed.
    #[error("ICA on {recordings}: {source}")]
    Ica {
        /// Recording names.
        recordings: String,
        /// Cause.
        source: IcaError,
    },
    /// An LDA fit failed.
    #[error("{classifier} classifier: {source}")]
    Fit {
        /// `imagery` or `jaw`.
        classifier: String,
        /// Cause.
        source: FitError,
    },
}
