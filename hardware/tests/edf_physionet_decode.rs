//! The decoder on real EEG: PhysioNet S001 runs R04, R08, R12 read with our EDF reader,
//! FC3−CP3 / FCz−CPz / FC4−CP4 resampled to 125 Hz, right-fist imagery (T2) vs rest (T0), one
//! 2 s window 0.5–2.5 s after each onset, trial-wise stratified 5-fold CV.
//!
//! Target (issue 4): balanced accuracy ≥ 0.70. `scripts/golden/reference_recipe.py` computes the
//! same pipeline with MNE + scipy + scikit-learn and gets 0.746 accuracy / 0.718 balanced
//! accuracy; the confusion matrix below is that recipe's, so this also checks agreement.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;

use softbci_core::decode::{
    ClassPrior, Cue, CueClass, DecoderConfig, EpochConfig, PipelineChoice, TrainingRecording, train,
};
use softbci_core::dsp::Derivation;
use softbci_hardware::edf::read_edf;

fn s001() -> PathBuf {
    std::env::var_os("SOFTBCI_SHARED_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared"))
        .join("data/eeg/physionet-eegmmidb/S001")
}

fn recording(run: &str, cfg: &DecoderConfig) -> TrainingRecording {
    let path = s001().join(format!("S001{run}.edf"));
    let edf = read_edf(&path).unwrap();
    let ders: Vec<Derivation> = cfg
        .derivations
        .iter()
        .map(|d| Derivation::parse(d).unwrap())
        .collect();
    let cues = edf
        .annotations
        .iter()
        .filter_map(|a| {
            match a.text.as_str() {
                "T0" => Some(CueClass::Rest),
                "T2" => Some(CueClass::Imagery),
                _ => None,
            }
            .map(|label| Cue {
                t_secs: a.onset_secs,
                label,
            })
        })
        .collect();
    let channels: Vec<&[f64]> = edf.signals.iter().map(|s| s.samples.as_slice()).collect();
    TrainingRecording::from_channels(
        &path.display().to_string(),
        &edf.labels(),
        &channels,
        160.0,
        &ders,
        125.0,
        cues,
    )
    .unwrap()
}

/// The runs the tests train on: S001's imagery of the right fist and rest (R04, R08, R12).
fn training_runs(cfg: &DecoderConfig) -> Vec<TrainingRecording> {
    ["R04", "R08", "R12"]
        .iter()
        .map(|r| recording(r, cfg))
        .collect()
}

#[test]
fn s001_right_fist_imagery_vs_rest_reaches_the_target() {
    let cfg = DecoderConfig {
        epoch: EpochConfig {
            start_secs: 0.5,
            end_secs: 2.5,
        },
        // The paper pipeline with the recipe's (scikit-learn's default) empirical class priors:
        // the one the Python recipe reproduces.
        pipeline: PipelineChoice::Paper,
        prior: ClassPrior::Empirical,
        ..DecoderConfig::paper()
    };
    let (model, report) = train(&training_runs(&cfg), &cfg).unwrap();
    let im = report.imagery.as_ref().unwrap();
    assert_eq!((im.n_negative_trials, im.n_positive_trials), (45, 22));
    let m = &im.trialwise_cv.trial_metrics;
    assert!(
        m.balanced_accuracy >= 0.70,
        "balanced accuracy {:.3} < 0.70",
        m.balanced_accuracy
    );
    // The Python recipe's confusion matrix (rows truth rest/imagery, columns predicted).
    assert_eq!(
        m.confusion,
        [[36, 9], [8, 14]],
        "differs from scripts/golden/reference_recipe.py"
    );
    assert!(m.balanced_accuracy > m.chance.balanced_accuracy_upper_95);
    // Right-hand imagery desynchronises the mu/alpha band over the left hemisphere (FC3−CP3).
    let erd = report
        .erds
        .iter()
        .find(|c| {
            c.class == CueClass::Imagery && c.channel_name == "FC3-CP3" && c.band.lo_hz == 8.0
        })
        .unwrap();
    assert!(
        erd.series.task_percent < -20.0,
        "ERD {:.1} %",
        erd.series.task_percent
    );
    assert!(model.imagery.is_some() && model.jaw.is_none());
}

#[test]
fn s001_with_the_default_balanced_priors_recalls_imagery_more_often_and_stays_above_the_target() {
    // 45 rest / 22 imagery trials: the empirical priors lean the decoder to rest.
    let window = EpochConfig {
        start_secs: 0.5,
        end_secs: 2.5,
    };
    let metrics = |prior: ClassPrior| {
        let cfg = DecoderConfig {
            epoch: window,
            pipeline: PipelineChoice::Paper,
            prior,
            ..DecoderConfig::paper()
        };
        let (_, report) = train(&training_runs(&cfg), &cfg).unwrap();
        report.imagery.unwrap().trialwise_cv.trial_metrics
    };
    assert_eq!(DecoderConfig::paper().prior, ClassPrior::Balanced);
    let (bal, emp) = (
        metrics(ClassPrior::Balanced),
        metrics(ClassPrior::Empirical),
    );
    let recall = |m: &softbci_core::decode::BinaryMetrics| {
        m.confusion[1][1] as f64 / (m.confusion[1][0] + m.confusion[1][1]) as f64
    };
    assert!(
        recall(&bal) > recall(&emp),
        "imagery recall {:.3} balanced vs {:.3} empirical ({:?} vs {:?})",
        recall(&bal),
        recall(&emp),
        bal.confusion,
        emp.confusion
    );
    assert!(
        bal.balanced_accuracy >= 0.70,
        "balanced accuracy {:.3} < 0.70",
        bal.balanced_accuracy
    );
}

#[test]
fn too_few_trials_and_wrong_channels_are_clear_errors() {
    let cfg = DecoderConfig::paper();
    let path = s001().join("S001R04.edf");
    let edf = read_edf(&path).unwrap();
    let channels: Vec<&[f64]> = edf.signals.iter().map(|s| s.samples.as_slice()).collect();
    let wrong = Derivation::parse_list("FC3-CP3,FCz-CPz,FC9-CP4").unwrap();
    let err = TrainingRecording::from_channels(
        "S001R04.edf",
        &edf.labels(),
        &channels,
        160.0,
        &wrong,
        125.0,
        vec![],
    )
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("S001R04.edf") && err.contains("FC9") && err.contains("Fc3."),
        "{err}"
    );
    // One run holds 7 or 8 right-fist trials; ask for 10 folds.
    let mut few = cfg.clone();
    few.cv.folds = 10;
    let err = train(&[recording("R04", &cfg)], &few)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("too few trials") && err.contains("S001R04.edf"),
        "{err}"
    );
}
