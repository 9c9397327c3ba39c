//! The training report's types.

use super::*;

/// What happened to one recording.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct RecordingSummary {
    /// Recording name.
    pub name: String,
    /// Samples.
    pub n_samples: usize,
    /// Duration, s.
    pub duration_secs: f64,
    /// Cues given.
    pub n_cues: usize,
    /// Cues whose epoch was used.
    pub n_used: usize,
    /// Cues skipped, with the reason.
    pub skipped: Vec<String>,
}

/// The ICA part of the report.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct IcaReport {
    /// Per-component numbers, flags and whether it is removed.
    pub components: Vec<ComponentReport>,
    /// Removed components (by the imagery classifier, or the jaw classifier when alone).
    pub removed: Vec<usize>,
    /// The one component the artifact rule proposes to remove (kept unless CV agrees).
    pub proposed: Option<usize>,
    /// The evidence for the proposal, or why nothing is proposed.
    pub evidence: String,
    /// Samples the ICA was fitted on.
    pub fit_samples: usize,
    /// Iterations used.
    pub n_iter: usize,
    /// Whether FastICA converged.
    pub converged: bool,
}

/// One ERD/ERS curve of the report.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct ErdsCurve {
    /// Cue class.
    pub class: CueClass,
    /// Derivation index.
    pub channel: usize,
    /// Derivation name (when the config names them).
    pub channel_name: String,
    /// Band.
    pub band: Band,
    /// The curve.
    pub series: ErdsSeries,
}

/// Report of one trained classifier.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct ClassifierReport {
    /// Negative class name.
    pub negative: CueClass,
    /// Positive class name.
    pub positive: CueClass,
    /// Usable trials of the negative class.
    pub n_negative_trials: usize,
    /// Usable trials of the positive class.
    pub n_positive_trials: usize,
    /// Feature windows.
    pub n_windows: usize,
    /// Windows per trial.
    pub windows_per_trial: usize,
    /// OpenViBE-compatible CV (contiguous folds of windows; optimistic).
    pub openvibe_cv: OpenVibeCv,
    /// Honest CV (stratified folds of trials) of the whole procedure: the pipeline and ICA
    /// choice is made inside each training fold (nested).
    pub trialwise_cv: TrialwiseCv,
    /// Accuracy of the final model on its own training windows (optimistic, as OpenViBE prints).
    pub training_accuracy: f64,
    /// The honest CV's balanced accuracy is not above the 95 % chance bound: the operator is
    /// warned before accepting the decoder.
    pub at_chance: bool,
    /// Pipeline and ICA choice: every candidate's figures, the decision and why.
    pub selection: SelectionReport,
}

/// Everything the dashboard shows after training.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct TrainingReport {
    /// Settings used.
    pub config: DecoderConfig,
    /// Per recording.
    pub recordings: Vec<RecordingSummary>,
    /// ICA components and flags.
    pub ica: Option<IcaReport>,
    /// Imagery classifier.
    pub imagery: Option<ClassifierReport>,
    /// Jaw classifier.
    pub jaw: Option<ClassifierReport>,
    /// ERD/ERS per class, derivation and band.
    pub erds: Vec<ErdsCurve>,
    /// Non-fatal remarks (e.g. ICA not converged).
    pub warnings: Vec<String>,
}
