//! Step 4: one classifier, its pipeline and ICA variant chosen among the candidates by
//! cross-validation, both CV reports, and the final fit on all windows.

use super::*;

/// What every classifier is chosen from.
pub(super) struct Candidates<'a> {
    pub(super) recordings: &'a [TrainingRecording],
    pub(super) config: &'a DecoderConfig,
    pub(super) variants: &'a [Variant],
    /// Per variant, per recording: the extracted windows.
    pub(super) per_variant: &'a [Vec<Extracted>],
    pub(super) ica: Option<&'a (IcaModel, IcaReport)>,
}

impl Candidates<'_> {
    /// Trains the `which` classifier; `None` when the recordings hold no cue of its classes.
    pub(super) fn train(
        &self,
        which: Classifier,
    ) -> Result<Option<(ClassifierModel, ClassifierReport)>, TrainError> {
        let (neg, pos) = match which {
            Classifier::Imagery => (CueClass::Rest, CueClass::Imagery),
            Classifier::Jaw => (CueClass::Relax, CueClass::Clench),
        };
        let any_cue = self
            .recordings
            .iter()
            .flat_map(|r| &r.cues)
            .any(|c| c.label.classifier() == which);
        if !any_cue {
            return Ok(None);
        }
        let sets: Vec<WindowSet> = self
            .per_variant
            .iter()
            .map(|ex| window_set(ex, which))
            .collect();
        let labels = sets
            .first()
            .map(WindowSet::trial_labels)
            .unwrap_or_default();
        let n_pos = labels.iter().filter(|p| **p).count();
        let n_neg = labels.len() - n_pos;
        let classifier = which.name();
        let needed = self.config.cv.folds.max(2);
        for (class, got) in [(neg, n_neg), (pos, n_pos)] {
            if got < needed {
                return Err(TrainError::TooFewTrials {
                    classifier: classifier.into(),
                    class: class.name().into(),
                    got,
                    needed,
                    recordings: names(self.recordings),
                });
            }
        }
        let fit_err = |source| TrainError::Fit {
            classifier: classifier.into(),
            source,
        };
        let candidates: Vec<Candidate<'_>> = self
            .variants
            .iter()
            .zip(&sets)
            .map(|(v, set)| Candidate {
                pipeline: v.pipeline,
                removed: v.removed.clone(),
                proposed_removal: v.proposed,
                lda: v.lda,
                n_bands: v.front_end.bands.len(),
                set,
            })
            .collect();
        let (selection, trialwise, pick) =
            select(&candidates, self.config, self.ica.map(|(_, r)| r)).map_err(fit_err)?;
        let c = &candidates[pick];
        let v = &self.variants[pick];
        let openvibe = openvibe_cv_pipeline(
            c.set,
            self.config.cv.openvibe_folds,
            c.pipeline,
            c.n_bands,
            c.lda,
        )
        .map_err(fit_err)?;
        let fitted = Fitted::fit(c.pipeline, c.n_bands, &c.set.rows, &c.set.positive, c.lda)
            .map_err(fit_err)?;
        let correct = c
            .set
            .rows
            .iter()
            .zip(&c.set.positive)
            .filter(|(r, p)| (fitted.probability(r) > 0.5) == **p)
            .count();
        let (lda, tangent) = fitted.into_parts();
        let model = ClassifierModel {
            derivations: self.config.derivations.clone(),
            front_end: v.front_end.clone(),
            ica: self.ica.map(|(fit, _)| fit.with_removed(v.removed.clone())),
            lda,
            pipeline: v.pipeline,
            tangent,
        };
        let at_chance = pipeline::at_chance(&trialwise.trial_metrics);
        let report = ClassifierReport {
            negative: neg,
            positive: pos,
            n_negative_trials: n_neg,
            n_positive_trials: n_pos,
            n_windows: c.set.len(),
            windows_per_trial: self.config.windows_per_trial(),
            openvibe_cv: openvibe,
            trialwise_cv: trialwise,
            training_accuracy: correct as f64 / c.set.len().max(1) as f64,
            at_chance,
            selection,
        };
        Ok(Some((model, report)))
    }
}
