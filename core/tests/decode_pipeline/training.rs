//! Training: both classifiers and their reports, imagery alone, the versioned model JSON, the
//! dashboard's report, bad input named by recording, and raw channels derived and resampled.

use softbci_core::decode::{
    CueClass, DecoderConfig, ModelError, StreamingDecoder, TrainError, TrainedDecoder,
    TrainingRecording, train,
};

use super::{FIXTURE, alternating, bits, decode_chunked, imagery_config, synthetic};

#[test]
fn trains_both_classifiers_with_reports() {
    let mut labels = alternating(24, CueClass::Rest, CueClass::Imagery);
    labels.extend(alternating(20, CueClass::Relax, CueClass::Clench));
    let rec = synthetic(1, &labels);
    let (model, report) = train(&[rec], &imagery_config()).unwrap();
    assert!(model.imagery.is_some() && model.jaw.is_some());
    let im = report.imagery.as_ref().unwrap();
    assert_eq!((im.n_negative_trials, im.n_positive_trials), (12, 12));
    assert_eq!(im.windows_per_trial, 9);
    assert_eq!(im.n_windows, 24 * 9);
    assert_eq!(im.openvibe_cv.fold_accuracy.len(), 10);
    assert_eq!(im.trialwise_cv.folds, 5);
    assert!(
        im.trialwise_cv.trial_metrics.balanced_accuracy >= 0.9,
        "{:?}",
        im.trialwise_cv
    );
    assert!(im.openvibe_cv.mean_accuracy >= 0.85);
    let jaw = report.jaw.as_ref().unwrap();
    assert!(jaw.trialwise_cv.trial_metrics.balanced_accuracy >= 0.9);
    // The ICA report names every component with its numbers.
    let ica = report.ica.as_ref().unwrap();
    assert_eq!(ica.components.len(), 3);
    // ERD: imagery suppresses the 8–15 Hz band on derivation 0 by ~84 % in power (gain 0.4²);
    // rest stays near 0.
    let erd = |class, ch| {
        report
            .erds
            .iter()
            .find(|c| c.class == class && c.channel == ch && c.band.lo_hz == 8.0)
            .unwrap()
            .series
            .task_percent
    };
    assert!(
        erd(CueClass::Imagery, 0) < -50.0,
        "{}",
        erd(CueClass::Imagery, 0)
    );
    assert!(
        erd(CueClass::Rest, 0).abs() < 25.0,
        "{}",
        erd(CueClass::Rest, 0)
    );
    assert!(erd(CueClass::Imagery, 1).abs() < 25.0);
    // Both classifiers were trained with one configuration: they share one front end.
    let dec = StreamingDecoder::new(&model).unwrap();
    assert_eq!(dec.n_front_ends(), 1);
}

#[test]
fn a_session_may_train_imagery_only() {
    let rec = synthetic(2, &alternating(16, CueClass::Rest, CueClass::Imagery));
    let (model, report) = train(std::slice::from_ref(&rec), &imagery_config()).unwrap();
    assert!(model.jaw.is_none() && report.jaw.is_none());
    let mut dec = StreamingDecoder::new(&model).unwrap();
    let mut out = Vec::new();
    dec.push(rec.t0_secs, &rec.samples, &mut out).unwrap();
    assert!(!out.is_empty());
    assert!(out.iter().all(|w| w.imagery.is_some() && w.jaw.is_none()));
}

#[test]
fn model_json_round_trip_is_identical() {
    let (model, rec) = &*FIXTURE;
    let json = serde_json::to_string_pretty(model).unwrap();
    assert!(json.contains("\"format\": \"softbci-decoder\"") && json.contains("\"version\": 1"));
    let back: TrainedDecoder = serde_json::from_str(&json).unwrap();
    assert_eq!(&back, model);
    assert_eq!(
        bits(&decode_chunked(&back, rec, &[])),
        bits(&decode_chunked(model, rec, &[]))
    );

    let future = json.replace("\"version\": 1", "\"version\": 2");
    let err = serde_json::from_str::<TrainedDecoder>(&future)
        .unwrap_err()
        .to_string();
    assert!(err.contains("version 2 is not supported"), "{err}");
    let wrong = json.replace("softbci-decoder", "something-else");
    assert!(serde_json::from_str::<TrainedDecoder>(&wrong).is_err());
    // A model whose LDA does not fit its front end does not load.
    let mut broken = model.clone();
    broken.imagery.as_mut().unwrap().lda.weights.pop();
    assert!(matches!(broken.validate(), Err(ModelError::Invalid(_))));
    let text = serde_json::to_string(&broken).unwrap();
    assert!(serde_json::from_str::<TrainedDecoder>(&text).is_err());
}

#[test]
fn report_serializes_for_the_dashboard() {
    let rec = synthetic(5, &alternating(10, CueClass::Rest, CueClass::Imagery));
    let (_, report) = train(&[rec], &imagery_config()).unwrap();
    let v = serde_json::to_value(&report).unwrap();
    assert!(v["imagery"]["trialwise_cv"]["trial_metrics"]["balanced_accuracy"].is_f64());
    assert!(
        v["imagery"]["openvibe_cv"]["fold_accuracy"]
            .as_array()
            .unwrap()
            .len()
            == 10
    );
    assert!(v["ica"]["components"].as_array().unwrap().len() == 3);
    assert!(v["erds"].as_array().unwrap().len() >= 12);
    let back: softbci_core::decode::TrainingReport = serde_json::from_value(v).unwrap();
    assert_eq!(back, report);
}

#[test]
fn bad_training_input_names_the_recording() {
    let mut rec = synthetic(6, &alternating(10, CueClass::Rest, CueClass::Imagery));
    rec.name = "S9R04.edf".into();
    rec.samples[1234][1] = f64::NAN;
    let err = train(&[rec], &imagery_config()).unwrap_err();
    assert!(
        matches!(err, TrainError::NonFinite { sample: 1234, .. }),
        "{err}"
    );
    assert!(
        err.to_string().contains("S9R04.edf") && err.to_string().contains("FCz-CPz"),
        "{err}"
    );

    let few = synthetic(
        7,
        &[
            CueClass::Rest,
            CueClass::Imagery,
            CueClass::Rest,
            CueClass::Imagery,
        ],
    );
    let err = train(&[few], &imagery_config()).unwrap_err();
    assert!(
        matches!(
            err,
            TrainError::TooFewTrials {
                got: 2,
                needed: 5,
                ..
            }
        ),
        "{err}"
    );
    assert!(err.to_string().contains("synthetic-7"), "{err}");

    let short = TrainingRecording {
        name: "tiny.edf".into(),
        t0_secs: 0.0,
        samples: vec![[0.0; 3]; 100],
        cues: vec![],
    };
    let err = train(&[short], &imagery_config()).unwrap_err();
    assert!(err.to_string().contains("tiny.edf"), "{err}");

    let no_cues = TrainingRecording {
        cues: vec![],
        ..synthetic(8, &[])
    };
    assert!(matches!(
        train(&[no_cues], &imagery_config()),
        Err(TrainError::NoCues { .. })
    ));

    let bad_cfg = DecoderConfig {
        epoch: softbci_core::decode::EpochConfig {
            start_secs: 0.0,
            end_secs: 1.0,
        },
        ..imagery_config()
    };
    let err = train(
        &[synthetic(
            9,
            &alternating(10, CueClass::Rest, CueClass::Imagery),
        )],
        &bad_cfg,
    )
    .unwrap_err();
    assert!(err.to_string().contains("epoch"), "{err}");
}

#[test]
fn raw_channels_are_derived_and_resampled() {
    // 160 Hz raw channels: plus = signal + common, minus = common, so the derivation is the signal.
    let n = 160 * 60;
    let sig: Vec<f64> = (0..n).map(|i| (i as f64 * 0.3).sin()).collect();
    let common: Vec<f64> = (0..n)
        .map(|i| 100.0 + (i as f64 * 0.01).cos() * 30.0)
        .collect();
    let plus: Vec<f64> = sig.iter().zip(&common).map(|(a, b)| a + b).collect();
    let labels = ["Fc3.", "Cp3.", "Fcz.", "Cpz.", "Fc4.", "Cp4."];
    let chans: Vec<&[f64]> = vec![&plus, &common, &plus, &common, &plus, &common];
    let ders = softbci_core::dsp::Derivation::parse_list("FC3-CP3,FCz-CPz,FC4-CP4").unwrap();
    let rec =
        TrainingRecording::from_channels("raw.edf", &labels, &chans, 160.0, &ders, 125.0, vec![])
            .unwrap();
    assert_eq!(rec.samples.len(), n * 125 / 160);
    let want = softbci_core::dsp::resample_poly(&sig, 25, 32);
    for (f, w) in rec.samples.iter().zip(&want) {
        assert!((f[0] - w).abs() < 1e-9 && (f[2] - w).abs() < 1e-9);
    }
    let wrong = softbci_core::dsp::Derivation::parse_list("FC3-CP3,FCz-CPz,C4-CP4").unwrap();
    let err =
        TrainingRecording::from_channels("raw.edf", &labels, &chans, 160.0, &wrong, 125.0, vec![])
            .unwrap_err();
    assert!(
        err.to_string().contains("raw.edf") && err.to_string().contains("\"C4\""),
        "{err}"
    );
    let mut with_nan = plus.clone();
    with_nan[77] = f64::NAN;
    let chans: Vec<&[f64]> = vec![&with_nan, &common, &plus, &common, &plus, &common];
    let err =
        TrainingRecording::from_channels("raw.edf", &labels, &chans, 160.0, &ders, 125.0, vec![])
            .unwrap_err();
    assert!(err.to_string().contains("sample 77 of Fc3."), "{err}");
}
