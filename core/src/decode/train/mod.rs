//! Training: continuous 3-derivation EEG plus cue events → [`TrainedDecoder`] + [`TrainingReport`].
//!
//! Per recording the trainer runs exactly the streaming front end the decoder runs online
//! (same filters, same state from the first sample), and takes feature windows inside each
//! cue's epoch: the epoch is `[cue + start, cue + end)` (default −0.2 … +2.3 s, OpenViBE's
//! stimulation-based epoching), windows of 2 s every hop inside it (9 per trial at 125 Hz),
//! shifted by the front end's band delay when band alignment is on. An epoch that would start
//! before the recording or end after it is skipped and reported, as OpenViBE ignores them.
//!
//! Both classifiers come out of one call when the cues hold both pairs of classes
//! (rest/imagery, no-clench/clench); a pair with no cues at all is simply not trained, a pair
//! with too few trials is an error. Each trained classifier gets both cross-validation reports
//! (OpenViBE's contiguous folds, honest trial-wise folds), then a final fit on all windows.
//!
//! ICA (on by default, as the paper) is fitted once on all calibration data after the notch,
//! band-passed 1–40 Hz. The artifact rule ([`propose`]) proposes at most one component, and only
//! on strong evidence; the proposal is a candidate, removed only if that does not lower the
//! cross-validated accuracy, decided inside the training folds with the pipeline choice of
//! [`crate::decode::pipeline`] (the Riemannian pipeline never removes one: its covariances would be
//! singular). The operator may name components instead ([`IcaRemoval::Components`]; removing
//! all three is refused). The fit is seeded, so retraining with explicit components refers to
//! the same components.
//!
//! Each classifier's report carries the pipeline choice ([`SelectionReport`]: every candidate's
//! CV, every pipeline's honest CV, the decision and why), and `trialwise_cv` is the nested CV of
//! the whole procedure; a classifier whose CV is not above the 95 % chance bound is flagged
//! (`at_chance`) and warned about.
//!
//! **Invariants:** training is a deterministic function of its inputs; every error names the
//! recording (the file, for recordings read from disk) and the problem.

use super::crossval::{OpenVibeCv, TrialwiseCv, WindowSet, openvibe_cv_pipeline, stratified_folds};
use super::erds::{ErdsConfig, ErdsSeries, erds, span_samples};
use super::ica::{
    ArtifactFlag, ComponentReport, FastIca, FastIcaOptions, IcaError, component_reports,
};
use super::lda::{ClassPrior, FitError, LdaKind, LdaSpec};
use super::model::{ClassifierModel, IcaModel, TrainedDecoder};
use super::pipeline::{
    self, Candidate, CandidateReport, Fitted, PipelineChoice, PipelineKind, PipelineReport,
    SelectionReport, candidate_score, choose, inner_folds, nested_cv,
};
use crate::decode::Classifier;
use crate::dsp::{
    Band, BandKind, Derivation, DspError, FeatureExtractor, FeatureKind, Frame, FrontEndConfig,
    Montage, N_CHANNELS, SosFilter, butter, iirnotch, resample_poly,
};
use crate::experiment::graz::CueClass;

mod artifacts;
mod classifier;
mod config;
mod input;
mod report;
mod select;
mod trials;

use artifacts::fit_ica;
pub use artifacts::propose;
use classifier::Candidates;
pub use config::{CvConfig, DecoderConfig, EpochConfig, IcaConfig, IcaRemoval, TrainError};
pub use input::{Cue, TrainingRecording};
pub use report::{ClassifierReport, ErdsCurve, IcaReport, RecordingSummary, TrainingReport};
pub use select::pipeline_front_end;
use select::{Variant, plan_variants, select};
use trials::{Extracted, window_set};
pub use trials::{TrialFeatures, trial_features};

fn names(recordings: &[TrainingRecording]) -> String {
    recordings
        .iter()
        .map(|r| r.name.as_str())
        .collect::<Vec<_>>()
        .join(", ")
}

/// Trains the decoder (see the module docs), in six steps.
///
/// # Errors
/// [`TrainError`] naming the recording and the problem.
pub fn train(
    recordings: &[TrainingRecording],
    config: &DecoderConfig,
) -> Result<(TrainedDecoder, TrainingReport), TrainError> {
    config.validate()?;
    input::check(recordings, config)?;
    let mut warnings = Vec::new();

    // 1. ICA on all calibration data: the fit and the artifact rule's proposal.
    let ica = if config.ica.enabled {
        let (fit, report, warn) = fit_ica(recordings, config)?;
        warnings.extend(warn);
        Some((fit, report))
    } else {
        None
    };
    let fit = ica.as_ref().map(|(fit, _)| fit);

    // 2. Candidates: pipelines × ICA variants.
    let variants = plan_variants(config, ica.as_ref().map(|(_, r)| r), &mut warnings)?;

    // 3. The trials every variant can use, and their feature windows per variant.
    let (summaries, per_variant) = trials::extract_variants(recordings, config, &variants, fit)?;

    // 4. Classifiers.
    let candidates = Candidates {
        recordings,
        config,
        variants: &variants,
        per_variant: &per_variant,
        ica: ica.as_ref(),
    };
    let imagery = candidates.train(Classifier::Imagery)?;
    let jaw = candidates.train(Classifier::Jaw)?;
    if imagery.is_none() && jaw.is_none() {
        return Err(TrainError::NoCues {
            recordings: names(recordings),
        });
    }
    for (name, r) in [("imagery", &imagery), ("jaw", &jaw)] {
        if let Some((_, r)) = r
            && r.at_chance
        {
            warnings.push(format!(
                "the {name} classifier's cross-validated balanced accuracy {:.3} is not above chance (95 % bound {:.3} for {}/{} trials): it would steer at random",
                r.trialwise_cv.trial_metrics.balanced_accuracy,
                r.trialwise_cv.trial_metrics.chance.balanced_accuracy_upper_95,
                r.n_negative_trials,
                r.n_positive_trials
            ));
        }
    }

    // 5. The ICA report shows what the models remove (the imagery classifier's choice first).
    let removed = imagery
        .as_ref()
        .or(jaw.as_ref())
        .and_then(|(m, _)| m.ica.as_ref().map(|i| i.removed.clone()))
        .unwrap_or_default();
    let ica_report = ica.as_ref().map(|(_, report)| {
        let mut report = report.clone();
        for c in &mut report.components {
            c.removed = removed.contains(&c.index);
        }
        report.removed = removed.clone();
        report
    });

    // 6. ERD/ERS on the paper's front end with the imagery classifier's cleaning.
    let cleaning = fit.map(|f| f.with_removed(removed).cleaning_matrix());
    let erds = trials::erds_curves(recordings, config, cleaning)?;

    let (imagery_model, imagery_report) = imagery.map_or((None, None), |(m, r)| (Some(m), Some(r)));
    let (jaw_model, jaw_report) = jaw.map_or((None, None), |(m, r)| (Some(m), Some(r)));
    let model = TrainedDecoder::new(imagery_model, jaw_model);
    let report = TrainingReport {
        config: config.clone(),
        recordings: summaries,
        ica: ica_report,
        imagery: imagery_report,
        jaw: jaw_report,
        erds,
        warnings,
    };
    Ok((model, report))
}
