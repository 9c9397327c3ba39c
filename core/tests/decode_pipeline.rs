//! The decoding pipeline end to end on synthetic EEG with a known effect: training, both CV
//! reports, ERD/ERS, the streaming decoder (chunking independence, consistency with training,
//! gaps, bad input) and the versioned model JSON.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use proptest::prelude::*;
use softbci_core::decode::{
    ClassPrior, Cue, CueLabel, DecodeError, DecodedWindow, DecoderConfig, IcaConfig, IcaRemoval,
    ModelError, PipelineChoice, PipelineKind, StreamingDecoder, TrainError, TrainedDecoder,
    TrainingRecording, pseudo_online, train, trial_features,
};
use softbci_core::dsp::FeatureExtractor;
use softbci_core::rng::Rng;

const FS: f64 = 125.0;

/// Synthetic 3-derivation EEG: pink-ish noise plus an 11 Hz rhythm that imagery trials suppress
/// (ERD, ×0.4 on derivation 0, ×0.7 on 2) from 0.3 s to 2.8 s after the cue, and 25–40 Hz EMG
/// bursts during jaw clenches. Cues every 4 s.
fn synthetic(seed: u64, labels: &[CueLabel]) -> TrainingRecording {
    let mut rng = Rng::seed_from_u64(seed);
    let cue_every = (4.0 * FS) as usize;
    let lead = (3.0 * FS) as usize;
    let n = lead + cue_every * labels.len() + (3.0 * FS) as usize;
    let mut brown = [0.0f64; 3];
    let mut samples = Vec::with_capacity(n);
    let cue_at = |k: usize| lead + k * cue_every;
    for i in 0..n {
        let t = i as f64 / FS;
        // Which cue (if any) is active and how long ago it started.
        let k = if i >= lead {
            (i - lead) / cue_every
        } else {
            usize::MAX
        };
        let since = if k < labels.len() {
            (i - cue_at(k)) as f64 / FS
        } else {
            -1.0
        };
        let label = labels.get(k).copied();
        let erd = label == Some(CueLabel::Imagery) && (0.3..2.8).contains(&since);
        let emg = label == Some(CueLabel::Clench) && (0.2..2.8).contains(&since);
        let mu = (2.0 * std::f64::consts::PI * 11.0 * t).sin() * 8.0;
        let gain = if erd {
            [0.4, 1.0, 0.7]
        } else {
            [1.0, 1.0, 1.0]
        };
        let mut frame = [0.0; 3];
        for c in 0..3 {
            brown[c] = 0.98 * brown[c] + rng.normal() * 2.0;
            let mut v = brown[c] + rng.normal() * 2.0 + gain[c] * mu * (1.0 - 0.2 * c as f64);
            if emg {
                v += (2.0 * std::f64::consts::PI * (27.0 + 3.0 * c as f64) * t).sin() * 6.0
                    + rng.normal() * 4.0;
            }
            frame[c] = v + 50.0; // DC offset, as real amplifiers have
        }
        samples.push(frame);
    }
    TrainingRecording {
        name: format!("synthetic-{seed}"),
        t0_secs: 100.0,
        cues: labels
            .iter()
            .enumerate()
            .map(|(k, &label)| Cue {
                t_secs: 100.0 + cue_at(k) as f64 / FS,
                label,
            })
            .collect(),
        samples,
    }
}

fn alternating(n: usize, a: CueLabel, b: CueLabel) -> Vec<CueLabel> {
    (0..n).map(|k| if k % 2 == 0 { a } else { b }).collect()
}

/// The paper pipeline (these tests check its features bit for bit; the Riemannian and
/// automatic pipelines have their own tests at the end).
fn imagery_config() -> DecoderConfig {
    DecoderConfig {
        pipeline: PipelineChoice::Paper,
        ..DecoderConfig::paper()
    }
}

#[test]
fn trains_both_classifiers_with_reports() {
    let mut labels = alternating(24, CueLabel::Rest, CueLabel::Imagery);
    labels.extend(alternating(20, CueLabel::NoClench, CueLabel::Clench));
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
        erd(CueLabel::Imagery, 0) < -50.0,
        "{}",
        erd(CueLabel::Imagery, 0)
    );
    assert!(
        erd(CueLabel::Rest, 0).abs() < 25.0,
        "{}",
        erd(CueLabel::Rest, 0)
    );
    assert!(erd(CueLabel::Imagery, 1).abs() < 25.0);
    // Both classifiers were trained with one configuration: they share one front end.
    let dec = StreamingDecoder::new(&model).unwrap();
    assert_eq!(dec.n_front_ends(), 1);
}

#[test]
fn a_session_may_train_imagery_only() {
    let rec = synthetic(2, &alternating(16, CueLabel::Rest, CueLabel::Imagery));
    let (model, report) = train(std::slice::from_ref(&rec), &imagery_config()).unwrap();
    assert!(model.jaw.is_none() && report.jaw.is_none());
    let mut dec = StreamingDecoder::new(&model).unwrap();
    let mut out = Vec::new();
    dec.push(rec.t0_secs, &rec.samples, &mut out).unwrap();
    assert!(!out.is_empty());
    assert!(out.iter().all(|w| w.imagery.is_some() && w.jaw.is_none()));
}

#[test]
fn streaming_matches_the_training_windows() {
    // With cues every 500 samples, the windows of one trial in seven end exactly where the
    // stream emits (trial 6 here); those must agree to the bit.
    let rec = synthetic(3, &alternating(12, CueLabel::Rest, CueLabel::Imagery));
    let config = DecoderConfig {
        ica: softbci_core::decode::IcaConfig {
            removal: IcaRemoval::Components(vec![1]),
            ..Default::default()
        },
        ..imagery_config()
    };
    let (model, _) = train(std::slice::from_ref(&rec), &config).unwrap();
    let clf = model.imagery.as_ref().unwrap();
    let cleaning = clf.ica.as_ref().map(|i| i.cleaning_matrix());
    let trials = trial_features(&rec, &config, cleaning).unwrap();
    let pairs = on_stream_grid(&model, &rec, &trials, &config.front_end);
    for (end, w, feats) in &pairs {
        let want_t = rec.t0_secs + (*end - 1) as f64 / FS;
        assert!((w.t_last_sample_secs - want_t).abs() < 1e-9);
        let p = w.imagery.unwrap().probability;
        assert_eq!(
            p.to_bits(),
            clf.lda.probability(feats).to_bits(),
            "window ending {end}"
        );
    }
    assert!(
        pairs.len() >= 9,
        "only {} windows fell on the stream's grid",
        pairs.len()
    );
}

/// Streams `rec` through `model` and pairs every training window that ends on the stream's
/// label grid with the label emitted there: `(window end, label, training features)`.
fn on_stream_grid<'a>(
    model: &TrainedDecoder,
    rec: &TrainingRecording,
    trials: &'a [softbci_core::decode::TrialFeatures],
    front_end: &softbci_core::dsp::FrontEndConfig,
) -> Vec<(usize, DecodedWindow, &'a [f64])> {
    let mut dec = StreamingDecoder::new(model).unwrap();
    let mut out = Vec::new();
    dec.push(rec.t0_secs, &rec.samples, &mut out).unwrap();
    let fx = FeatureExtractor::new(front_end, None).unwrap();
    let (warm, hop) = (fx.warmup_samples(), fx.hop_samples());
    let mut pairs = Vec::new();
    for t in trials {
        for (end, feats) in t.window_ends.iter().zip(&t.windows) {
            if *end >= warm && (end - warm) % hop == 0 {
                pairs.push((*end, out[(end - warm) / hop], feats.as_slice()));
            }
        }
    }
    pairs
}

fn decode_chunked(
    model: &TrainedDecoder,
    rec: &TrainingRecording,
    cuts: &[usize],
) -> Vec<DecodedWindow> {
    let mut dec = StreamingDecoder::new(model).unwrap();
    let mut out = Vec::new();
    let mut start = 0;
    let mut bounds: Vec<usize> = cuts.iter().map(|c| c % rec.samples.len()).collect();
    bounds.push(rec.samples.len());
    bounds.sort_unstable();
    for end in bounds {
        if end <= start {
            continue;
        }
        let t = rec.t0_secs + start as f64 / FS;
        dec.push(t, &rec.samples[start..end], &mut out).unwrap();
        start = end;
    }
    out
}

fn bits(w: &[DecodedWindow]) -> Vec<(u64, u64, bool)> {
    w.iter()
        .map(|w| {
            let o = w.imagery.unwrap();
            (
                w.t_last_sample_secs.to_bits(),
                o.probability.to_bits(),
                o.label.is_positive(),
            )
        })
        .collect()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    #[test]
    fn any_chunking_gives_bit_identical_labels(cuts in proptest::collection::vec(0usize..8000, 0..40)) {
        let (model, rec) = &*FIXTURE;
        let whole = decode_chunked(model, rec, &[]);
        let chunked = decode_chunked(model, rec, &cuts);
        prop_assert_eq!(bits(&whole), bits(&chunked));
    }
}

static FIXTURE: std::sync::LazyLock<(TrainedDecoder, TrainingRecording)> =
    std::sync::LazyLock::new(|| {
        let rec = synthetic(4, &alternating(10, CueLabel::Rest, CueLabel::Imagery));
        let (model, _) = train(std::slice::from_ref(&rec), &imagery_config()).unwrap();
        (model, rec)
    });

#[test]
fn one_label_per_hop_after_warmup() {
    let (model, rec) = &*FIXTURE;
    let out = decode_chunked(model, rec, &[]);
    let dec = StreamingDecoder::new(model).unwrap();
    let warm = dec.warmup_samples();
    assert_eq!(out.len(), (rec.samples.len() - warm) / 7 + 1);
    for pair in out.windows(2) {
        let dt = pair[1].t_last_sample_secs - pair[0].t_last_sample_secs;
        assert!((dt - 7.0 / FS).abs() < 1e-9, "{dt}");
    }
    assert!((out[0].t_last_sample_secs - (rec.t0_secs + (warm - 1) as f64 / FS)).abs() < 1e-9);
}

#[test]
fn a_gap_restarts_the_windows() {
    let (model, rec) = &*FIXTURE;
    let mut dec = StreamingDecoder::new(model).unwrap();
    let warm = dec.warmup_samples();
    let mut out = Vec::new();
    dec.push(rec.t0_secs, &rec.samples[..1000], &mut out)
        .unwrap();
    let before = out.len();
    // The next chunk claims to start 2 s later than the sample clock says.
    let t_gap = rec.t0_secs + 1000.0 / FS + 2.0;
    dec.push(t_gap, &rec.samples[1000..1000 + warm - 1], &mut out)
        .unwrap();
    assert_eq!(
        out.len(),
        before,
        "no label until a full window after the gap"
    );
    dec.push(
        t_gap + (warm - 1) as f64 / FS,
        &rec.samples[1000 + warm - 1..1000 + warm],
        &mut out,
    )
    .unwrap();
    assert_eq!(out.len(), before + 1);
    assert!((out[before].t_last_sample_secs - (t_gap + (warm - 1) as f64 / FS)).abs() < 1e-9);
}

#[test]
fn a_nan_chunk_is_rejected_and_changes_nothing() {
    let (model, rec) = &*FIXTURE;
    let clean = decode_chunked(model, rec, &[500]);
    let mut dec = StreamingDecoder::new(model).unwrap();
    let mut out = Vec::new();
    dec.push(rec.t0_secs, &rec.samples[..500], &mut out)
        .unwrap();
    let mut bad = rec.samples[500..600].to_vec();
    bad[17][2] = f64::NAN;
    let err = dec.push(rec.t0_secs + 4.0, &bad, &mut out).unwrap_err();
    assert!(
        matches!(
            err,
            DecodeError::NonFinite {
                sample: 17,
                channel: 2,
                ..
            }
        ),
        "{err}"
    );
    assert!(err.to_string().contains("sample 17"));
    assert!(
        dec.push(f64::NAN, &rec.samples[500..501], &mut out)
            .is_err()
    );
    dec.push(rec.t0_secs + 4.0, &rec.samples[500..], &mut out)
        .unwrap();
    assert_eq!(bits(&out), bits(&clean));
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
    let rec = synthetic(5, &alternating(10, CueLabel::Rest, CueLabel::Imagery));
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
    let mut rec = synthetic(6, &alternating(10, CueLabel::Rest, CueLabel::Imagery));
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
            CueLabel::Rest,
            CueLabel::Imagery,
            CueLabel::Rest,
            CueLabel::Imagery,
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
            &alternating(10, CueLabel::Rest, CueLabel::Imagery),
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
    let rec = synthetic(3, &alternating(12, CueLabel::Rest, CueLabel::Imagery));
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
    let rec = synthetic(5, &alternating(20, CueLabel::Rest, CueLabel::Imagery));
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
    let rec = synthetic(6, &alternating(12, CueLabel::Rest, CueLabel::Imagery));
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
    let few = synthetic(7, &alternating(6, CueLabel::Rest, CueLabel::Imagery));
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
    let mut rec = synthetic(8, &[CueLabel::Rest; 24]);
    for (k, c) in rec.cues.iter_mut().enumerate() {
        if k % 2 == 1 {
            c.label = CueLabel::Imagery;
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
    let labels: Vec<CueLabel> = (0..36)
        .map(|k| {
            if k % 3 == 2 {
                CueLabel::Imagery
            } else {
                CueLabel::Rest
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
