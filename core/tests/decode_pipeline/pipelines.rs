//! The pipeline choice: the paper's is the default, the Riemannian one streams what it trained on,
//! `auto` reports every pipeline honestly, bad choices are refused, chance is flagged, class priors.

use softbci_core::decode::{
    ClassPrior, CueClass, DecoderConfig, IcaConfig, IcaRemoval, PipelineChoice, PipelineKind,
    StreamingDecoder, TrainError, TrainedDecoder, pseudo_online, train, trial_features,
};

use super::{alternating, bits, imagery_config, on_stream_grid, synthetic};

fn riemann_config() -> DecoderConfig {
    DecoderConfig {
        ica: IcaConfig {
            enabled: false,
            ..Default::default()
        },
        pipeline: PipelineChoice::Riemann,
        ..DecoderConfig::paper()
    }
}

#[test]
fn paper_is_the_default_and_riemann_streams_exactly_what_it_trained_on() {
    assert_eq!(DecoderConfig::paper().pipeline, PipelineChoice::Paper);
    let rec = synthetic(3, &alternating(12, CueClass::Rest, CueClass::Imagery));
    let config = riemann_config();
    let (model, report) = train(std::slice::from_ref(&rec), &config).unwrap();
    let clf = model.imagery.as_ref().unwrap();
    assert_eq!(clf.pipeline, PipelineKind::Riemann);
    let ts = clf.tangent.as_ref().unwrap();
    assert_eq!(ts.n_bands(), 4);
    let im = report.imagery.as_ref().unwrap();
    assert_eq!(im.selection.chosen, PipelineKind::Riemann);
    assert_eq!(im.selection.pipelines.len(), 1);
    assert!(!im.at_chance);
    // The ERD is strong: the Riemannian pipeline separates the classes.
    assert!(
        im.trialwise_cv.trial_metrics.balanced_accuracy >= 0.9,
        "{:?}",
        im.trialwise_cv.trial_metrics
    );
    // Online = training, to the bit: covariance features → tangent map → LDA.
    let mut cfg = config.clone();
    cfg.front_end = clf.front_end.clone();
    let trials = trial_features(&rec, &cfg, None).unwrap();
    let pairs = on_stream_grid(&model, &rec, &trials, &clf.front_end);
    for (end, w, feats) in &pairs {
        let mut v = vec![0.0; feats.len()];
        ts.transform(feats, &mut v);
        let p = w.imagery.unwrap().probability;
        assert_eq!(
            p.to_bits(),
            clf.lda.probability(&v).to_bits(),
            "window ending {end}"
        );
    }
    assert!(
        pairs.len() >= 9,
        "only {} windows on the stream's grid",
        pairs.len()
    );
    let mut out = Vec::new();
    StreamingDecoder::new(&model)
        .unwrap()
        .push(rec.t0_secs, &rec.samples, &mut out)
        .unwrap();
    // The model with its tangent map survives JSON bit for bit.
    let json = serde_json::to_string(&model).unwrap();
    let back: TrainedDecoder = serde_json::from_str(&json).unwrap();
    let mut again = Vec::new();
    StreamingDecoder::new(&back)
        .unwrap()
        .push(rec.t0_secs, &rec.samples, &mut again)
        .unwrap();
    assert_eq!(bits(&out), bits(&again));
    // Pseudo-online on the training recording itself: the label stream follows the cues.
    let online = pseudo_online(&model, &rec).unwrap();
    assert!((online.label_period_secs - 0.056).abs() < 1e-12);
    assert!(
        online.imagery_period_accuracy > 0.6 && online.rest_period_accuracy > 0.6,
        "{online:?}"
    );
    assert!(online.imagery_drift_mm_per_s > 0.0 && online.rest_drift_mm_per_s > 0.0);
}

#[test]
fn auto_reports_every_pipeline_with_an_honest_nested_cv() {
    let rec = synthetic(5, &alternating(20, CueClass::Rest, CueClass::Imagery));
    let config = DecoderConfig {
        pipeline: PipelineChoice::Auto,
        ..DecoderConfig::paper()
    };
    let (model, report) = train(std::slice::from_ref(&rec), &config).unwrap();
    let im = report.imagery.as_ref().unwrap();
    let s = &im.selection;
    let names: Vec<PipelineKind> = s.pipelines.iter().map(|p| p.pipeline).collect();
    assert_eq!(
        names,
        [
            PipelineKind::Riemann,
            PipelineKind::Shrinkage,
            PipelineKind::Paper
        ]
    );
    assert_eq!(s.fold_choices.len(), 5);
    assert_eq!(s.candidates.iter().filter(|c| c.chosen).count(), 1);
    let chosen = s.candidates.iter().find(|c| c.chosen).unwrap();
    assert_eq!(chosen.pipeline, s.chosen);
    assert_eq!(model.imagery.as_ref().unwrap().pipeline, s.chosen);
    // The rule's pick has the best (balanced accuracy, AUC) among the baselines it compared.
    let best = s
        .candidates
        .iter()
        .map(|c| c.cv_balanced_accuracy)
        .fold(f64::MIN, f64::max);
    assert!(chosen.cv_balanced_accuracy >= best - 1e-12 || !chosen.ica_removed.is_empty());
    assert!(s.reason.contains("chose"), "{}", s.reason);
    assert!(im.trialwise_cv.trial_metrics.balanced_accuracy >= 0.85);
}

#[test]
fn bad_choices_are_refused_or_stated_never_silent() {
    let rec = synthetic(6, &alternating(12, CueClass::Rest, CueClass::Imagery));
    // Removing every component.
    let all = DecoderConfig {
        ica: IcaConfig {
            removal: IcaRemoval::Components(vec![0, 2, 1]),
            ..Default::default()
        },
        ..imagery_config()
    };
    let err = train(std::slice::from_ref(&rec), &all).unwrap_err();
    assert!(
        matches!(&err, TrainError::Config { field, .. } if field == "ica.removal")
            && err.to_string().contains("every component"),
        "{err}"
    );
    // The Riemannian pipeline with a removed component (its covariances would be singular).
    let singular = DecoderConfig {
        ica: IcaConfig {
            removal: IcaRemoval::Components(vec![1]),
            ..Default::default()
        },
        pipeline: PipelineChoice::Riemann,
        ..DecoderConfig::paper()
    };
    let err = train(std::slice::from_ref(&rec), &singular).unwrap_err();
    assert!(err.to_string().contains("riemann"), "{err}");
    // Too few trials for nested CV: the preferred pipeline without removal, and it says so.
    let few = synthetic(7, &alternating(6, CueClass::Rest, CueClass::Imagery));
    let mut cfg = DecoderConfig {
        pipeline: PipelineChoice::Auto,
        ..DecoderConfig::paper()
    };
    cfg.cv.folds = 2;
    let (_, report) = train(std::slice::from_ref(&few), &cfg).unwrap();
    let s = &report.imagery.as_ref().unwrap().selection;
    assert!(
        s.reason.contains("too few trials for nested"),
        "{}",
        s.reason
    );
    assert_eq!(s.chosen, PipelineKind::Riemann);
    assert!(s.ica_removed.is_empty());
}

#[test]
fn a_decoder_at_chance_is_flagged() {
    // Cues that mean nothing: rest-only EEG, labels alternating.
    let mut rec = synthetic(8, &[CueClass::Rest; 24]);
    for (k, c) in rec.cues.iter_mut().enumerate() {
        if k % 2 == 1 {
            c.label = CueClass::Imagery;
        }
    }
    let (_, report) = train(std::slice::from_ref(&rec), &riemann_config()).unwrap();
    let im = report.imagery.as_ref().unwrap();
    assert!(im.at_chance, "{:?}", im.trialwise_cv.trial_metrics);
    assert!(
        report
            .warnings
            .iter()
            .any(|w| w.contains("not above chance")),
        "{:?}",
        report.warnings
    );
}

#[test]
fn class_priors_are_balanced_by_default_stored_with_the_model_and_old_models_read_as_empirical() {
    // Twice as many rest trials as imagery trials, as in PhysioNet's runs.
    let labels: Vec<CueClass> = (0..36)
        .map(|k| {
            if k % 3 == 2 {
                CueClass::Imagery
            } else {
                CueClass::Rest
            }
        })
        .collect();
    let rec = synthetic(11, &labels);
    assert_eq!(DecoderConfig::paper().prior, ClassPrior::Balanced);
    let (balanced, _) = train(std::slice::from_ref(&rec), &imagery_config()).unwrap();
    let empirical_config = DecoderConfig {
        prior: ClassPrior::Empirical,
        ..imagery_config()
    };
    let (empirical, _) = train(&[rec], &empirical_config).unwrap();
    let (b, e) = (
        &balanced.imagery.as_ref().unwrap().lda,
        &empirical.imagery.as_ref().unwrap().lda,
    );
    assert_eq!(
        (b.prior, e.prior),
        (ClassPrior::Balanced, ClassPrior::Empirical)
    );
    // The π terms change the fit on imbalanced trials (what they do to the recalls is
    // `lda::tests::balanced_priors_give_both_classes_the_same_recall_…`).
    assert_ne!(b.bias, e.bias);
    // The prior is stored; a model written before it was stored has none and was fitted with
    // the empirical priors.
    let json = serde_json::to_string(&balanced).unwrap();
    assert!(json.contains("\"prior\":\"balanced\""), "{json}");
    let old = serde_json::to_string(&empirical)
        .unwrap()
        .replace("\"prior\":\"empirical\",", "");
    assert!(!old.contains("\"prior\""));
    let back: TrainedDecoder = serde_json::from_str(&old).unwrap();
    assert_eq!(back.imagery.unwrap().lda.prior, ClassPrior::Empirical);
}
