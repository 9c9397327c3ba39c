//! The per-subject evaluation: the mains line, training and cross-validation, the result rows.

use std::path::{Path, PathBuf};

use anyhow::Context;
use softbci_core::decode::Classifier;
use softbci_core::decode::{
    ClassifierReport, DecoderConfig, PipelineChoice, PipelineKind, TrainingReport, across_runs,
    pseudo_online, train,
};
use softbci_core::dsp::{Derivation, MainsEstimate, detect_mains};
use softbci_hardware::edf::read_edf;

use super::args::{EvaluateArgs, Notch, config_from_args, notch_arg};
use super::{AcrossRuns, EvaluationOutput, SubjectResult};
use crate::eeg_input::{load_recording, parse_classes, select_files};

/// The mains line of a subject's recordings, from the raw channels the derivations use.
///
/// # Errors
/// Naming the file when it cannot be read.
pub fn subject_mains(files: &[PathBuf], cfg: &DecoderConfig) -> anyhow::Result<MainsEstimate> {
    let derivations: Vec<Derivation> = cfg
        .derivations
        .iter()
        .map(|d| Derivation::parse(d))
        .collect::<Result<_, _>>()?;
    let mut samples: Vec<Vec<f64>> = Vec::new();
    let mut fs = 0.0;
    for f in files {
        let edf = read_edf(f)?;
        let mut k = 0;
        for d in &derivations {
            for name in [&d.plus, &d.minus] {
                if let Some(s) = edf.signal(name) {
                    fs = s.fs_hz;
                    if samples.len() <= k {
                        samples.push(Vec::new());
                    }
                    samples[k].extend_from_slice(&s.samples);
                    k += 1;
                }
            }
        }
    }
    let refs: Vec<&[f64]> = samples.iter().map(Vec::as_slice).collect();
    Ok(detect_mains(&refs, fs))
}

fn subject_rows(
    dir: &Path,
    files: Vec<PathBuf>,
    report: TrainingReport,
    requested: PipelineChoice,
    mains: &str,
) -> Vec<SubjectResult> {
    let subject = dir
        .file_name()
        .map(|s| s.to_string_lossy().to_string())
        .unwrap_or_else(|| dir.display().to_string());
    let removed = report
        .ica
        .as_ref()
        .map(|i| i.removed.clone())
        .unwrap_or_default();
    let rows: Vec<(Classifier, &ClassifierReport)> = [
        (Classifier::Imagery, &report.imagery),
        (Classifier::Jaw, &report.jaw),
    ]
    .into_iter()
    .filter_map(|(n, r)| r.as_ref().map(|r| (n, r)))
    .collect();
    let made: Vec<(
        Classifier,
        usize,
        usize,
        softbci_core::decode::BinaryMetrics,
        f64,
        softbci_core::decode::SelectionReport,
        f64,
    )> = rows
        .iter()
        .map(|(n, r)| {
            let headline = match requested {
                PipelineChoice::Auto => Some(r.trialwise_cv.trial_metrics.clone()),
                fixed => r
                    .selection
                    .pipelines
                    .iter()
                    .find(|p| Some(p.pipeline) == fixed.pipelines().first().copied())
                    .map(|p| p.cv.clone()),
            };
            (
                *n,
                r.n_negative_trials,
                r.n_positive_trials,
                headline.unwrap_or_else(|| r.trialwise_cv.trial_metrics.clone()),
                r.openvibe_cv.mean_accuracy,
                r.selection.clone(),
                r.trialwise_cv.trial_metrics.balanced_accuracy,
            )
        })
        .collect();
    made.into_iter()
        .map(
            |(classifier, n_negative, n_positive, m, ov, sel, auto)| SubjectResult {
                subject: subject.clone(),
                dir: dir.to_path_buf(),
                files: files.clone(),
                classifier,
                n_negative,
                n_positive,
                accuracy: m.accuracy,
                balanced_accuracy: m.balanced_accuracy,
                kappa: m.kappa,
                roc_auc: m.roc_auc,
                chance_balanced_upper_95: m.chance.balanced_accuracy_upper_95,
                chance_accuracy_upper_95: m.chance.accuracy_upper_95,
                openvibe_cv_accuracy: ov,
                ica_removed: removed.clone(),
                pipeline: requested,
                chosen_pipeline: sel.chosen,
                auto_balanced_accuracy: auto,
                pipelines: sel.pipelines,
                at_chance: softbci_core::decode::pipeline::at_chance(&m),
                mains: mains.to_string(),
                across_runs: None,
                report: report.clone(),
            },
        )
        .collect()
}

/// Evaluates every folder (the work of [`run`](super::run) without printing).
///
/// # Errors
/// The first failure, naming the folder or file.
pub fn evaluate(
    args: &EvaluateArgs,
    mut progress: impl FnMut(&str),
) -> anyhow::Result<EvaluationOutput> {
    let base = config_from_args(args)?;
    let requested = base.pipeline;
    let notch = notch_arg(&args.notch)?;
    let classes = parse_classes(&args.classes)?;
    let mut subjects = Vec::new();
    for dir in &args.dirs {
        let files = select_files(dir, args.runs.as_deref())?;
        // Every pipeline is trained so the table can show them side by side; a fixed
        // `--pipeline` takes its own honest row.
        let mut cfg = base.clone();
        cfg.pipeline = PipelineChoice::Auto;
        let mains = match notch {
            Notch::Auto => {
                let est = subject_mains(&files, &cfg)?;
                cfg.front_end.notch_hz = est.line_hz;
                format!("detected {}", est.describe())
            }
            Notch::Fixed(Some(f)) => format!("{f} Hz (--notch)"),
            Notch::Fixed(None) => "off (--notch)".into(),
        };
        let mut recordings = Vec::with_capacity(files.len());
        for f in &files {
            progress(&format!("reading {}", f.display()));
            recordings.push(load_recording(f, &cfg, &classes)?);
        }
        progress(&format!("training {}", dir.display()));
        let (_, report) =
            train(&recordings, &cfg).with_context(|| format!("subject {}", dir.display()))?;
        let mut rows = subject_rows(dir, files.clone(), report, requested, &mains);
        if args.across_runs && recordings.len() >= 2 {
            progress(&format!("across runs {}", dir.display()));
            let (train_recs, test_recs) = recordings.split_at(recordings.len() - 1);
            let mut c = cfg.clone();
            c.pipeline = requested;
            let (model, rep) = train(train_recs, &c).with_context(|| {
                format!("subject {}: training on the earlier runs", dir.display())
            })?;
            let trials = across_runs(&model, &c, train_recs, test_recs)?;
            let online = pseudo_online(&model, &test_recs[0])?;
            let ar = AcrossRuns {
                train: files[..files.len() - 1].to_vec(),
                test: files[files.len() - 1].clone(),
                pipeline: rep
                    .imagery
                    .as_ref()
                    .map_or(PipelineKind::Paper, |r| r.selection.chosen),
                trials,
                online,
            };
            for r in rows
                .iter_mut()
                .filter(|r| r.classifier == Classifier::Imagery)
            {
                r.across_runs = Some(ar.clone());
            }
        }
        subjects.extend(rows);
    }
    let n = subjects.len().max(1) as f64;
    let mut by_pipeline: Vec<(PipelineChoice, f64)> = PipelineKind::ALL
        .iter()
        .map(|p| {
            let sum: f64 = subjects
                .iter()
                .filter_map(|s| s.pipelines.iter().find(|r| r.pipeline == *p))
                .map(|r| r.cv.balanced_accuracy)
                .sum();
            (PipelineChoice::from(*p), sum / n)
        })
        .collect();
    by_pipeline.push((
        PipelineChoice::Auto,
        subjects
            .iter()
            .map(|s| s.auto_balanced_accuracy)
            .sum::<f64>()
            / n,
    ));
    Ok(EvaluationOutput {
        mean_balanced_accuracy: subjects.iter().map(|s| s.balanced_accuracy).sum::<f64>() / n,
        mean_accuracy: subjects.iter().map(|s| s.accuracy).sum::<f64>() / n,
        config: base,
        classes,
        subjects,
        pipeline: requested,
        mean_balanced_accuracy_by_pipeline: by_pipeline,
    })
}
