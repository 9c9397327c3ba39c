//! `softbci evaluate`: offline training and cross-validation of the decoder over EDF/EDF+ recordings.
//!
//! One subject per folder: the selected runs (`--runs R04,R08,R12` matches `S001R04.edf`, …) are
//! read, the derivations taken from the named channels, resampled to `--rate`, the annotations
//! mapped to classes (`--classes T0=rest,T2=imagery`), and the decoder trained exactly as the
//! console trains it. The table shows the honest trial-wise stratified k-fold figures (and the
//! optimistic OpenViBE-compatible 10-fold figure for comparison); `--json` writes every number
//! with the full training reports, a `subjects` list and `mean_balanced_accuracy` at the top.

mod args;
mod figure;
mod subject;
mod table;

use std::io::Write;
use std::path::PathBuf;

use anyhow::Context;
use serde::Serialize;
use softbci_core::decode::Classifier;
use softbci_core::decode::{
    AcrossRunsReport, CueClass, DecoderConfig, OnlineReport, PipelineChoice, PipelineKind,
    PipelineReport, TrainingReport,
};

pub use self::args::{EvaluateArgs, config_from_args};
pub use self::subject::{evaluate, subject_mains};
pub use self::table::table;

pub use crate::eeg_input::{load_recording, parse_classes, select_files};

/// One subject's result (JSON).
#[derive(Debug, Serialize)]
pub struct SubjectResult {
    /// Folder name.
    pub subject: String,
    /// Folder.
    pub dir: PathBuf,
    /// Files used.
    pub files: Vec<PathBuf>,
    /// `imagery` or `jaw`.
    pub classifier: Classifier,
    /// Trials of the negative class.
    pub n_negative: usize,
    /// Trials of the positive class.
    pub n_positive: usize,
    /// Trial-wise CV accuracy.
    pub accuracy: f64,
    /// Trial-wise CV balanced accuracy.
    pub balanced_accuracy: f64,
    /// Trial-wise CV Cohen's kappa.
    pub kappa: Option<f64>,
    /// Trial-wise CV ROC-AUC.
    pub roc_auc: Option<f64>,
    /// Upper 95 % bound of chance balanced accuracy for this many trials.
    pub chance_balanced_upper_95: f64,
    /// Upper 95 % bound of chance accuracy (majority class) for this many trials.
    pub chance_accuracy_upper_95: f64,
    /// OpenViBE-compatible CV: mean fold accuracy over windows (optimistic).
    pub openvibe_cv_accuracy: f64,
    /// ICA components removed.
    pub ica_removed: Vec<usize>,
    /// The pipeline the headline figure is for (`auto`: the nested CV of the choice).
    pub pipeline: PipelineChoice,
    /// The pipeline the automatic choice picks on all of this subject's trials.
    pub chosen_pipeline: PipelineKind,
    /// Every pipeline's honest CV (ICA decision inside the folds), side by side.
    pub pipelines: Vec<PipelineReport>,
    /// Balanced accuracy of the automatic choice (nested CV).
    pub auto_balanced_accuracy: f64,
    /// The headline balanced accuracy is not above the 95 % chance bound.
    pub at_chance: bool,
    /// The mains line the notch used, as detected or given.
    pub mains: String,
    /// Trained on the earlier runs, tested on the last (`--across-runs`).
    pub across_runs: Option<AcrossRuns>,
    /// The full training report (trained with the automatic choice, which reports every
    /// pipeline; a fixed `--pipeline` takes its row of `pipelines`).
    pub report: TrainingReport,
}

/// Train on earlier runs, test on the last one.
#[derive(Debug, Clone, Serialize)]
pub struct AcrossRuns {
    /// Training files.
    pub train: Vec<PathBuf>,
    /// Test file.
    pub test: PathBuf,
    /// Pipeline the training chose.
    pub pipeline: PipelineKind,
    /// Trial windows of the test run, as trained and adapted.
    pub trials: AcrossRunsReport,
    /// The test run streamed through the decoder.
    pub online: OnlineReport,
}

/// The whole output (JSON).
#[derive(Debug, Serialize)]
pub struct EvaluationOutput {
    /// Settings.
    pub config: DecoderConfig,
    /// Annotation → class mapping.
    pub classes: Vec<(String, CueClass)>,
    /// Per subject (and classifier).
    pub subjects: Vec<SubjectResult>,
    /// Mean trial-wise balanced accuracy over `subjects`.
    pub mean_balanced_accuracy: f64,
    /// Mean trial-wise accuracy over `subjects`.
    pub mean_accuracy: f64,
    /// The pipeline of the headline figures.
    pub pipeline: PipelineChoice,
    /// Mean balanced accuracy per pipeline (and `auto`), over `subjects`.
    pub mean_balanced_accuracy_by_pipeline: Vec<(PipelineChoice, f64)>,
}

/// Runs the evaluation: progress bar on stderr, table on stdout, optional JSON.
///
/// # Errors
/// Any failure, naming the folder, file and problem.
pub fn run(args: EvaluateArgs) -> anyhow::Result<()> {
    let steps: u64 = args
        .dirs
        .iter()
        .map(|d| {
            select_files(d, args.runs.as_deref())
                .map(|f| f.len() as u64 + 1)
                .unwrap_or(1)
        })
        .sum();
    let bar = indicatif::ProgressBar::new(steps);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:30} {pos}/{len} {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let result = evaluate(&args, |msg| {
        bar.set_message(msg.to_string());
        bar.inc(1);
    });
    bar.finish_and_clear();
    let out = result?;
    print!("{}", table(&out));
    if let Some(path) = &args.json {
        let mut f =
            std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
        serde_json::to_writer_pretty(&mut f, &out)
            .with_context(|| format!("writing {}", path.display()))?;
        writeln!(f).with_context(|| format!("writing {}", path.display()))?;
        eprintln!("wrote {}", path.display());
    }
    if let Some(path) = &args.figure {
        for f in figure::write(path, &out)? {
            eprintln!("wrote {}", f.display());
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_kit::{parse_args, shared_dir};

    fn args(extra: &[&str]) -> EvaluateArgs {
        parse_args(std::iter::once(&"evaluate").chain(extra))
    }

    fn s001() -> PathBuf {
        shared_dir().join("data/eeg/physionet-eegmmidb/S001")
    }

    #[test]
    fn issue_interface_on_physionet_s001() {
        let dir = s001();
        let json = std::env::temp_dir().join(format!("softbci-eval-{}.json", std::process::id()));
        let a = args(&[
            "--derivation",
            "FC3-CP3,FCz-CPz,FC4-CP4",
            "--rate",
            "125",
            "--classes",
            "T0=rest,T2=imagery",
            "--runs",
            "R04,R08,R12",
            "--window",
            "0.5,2.5",
            "--json",
            json.to_str().unwrap(),
            dir.to_str().unwrap(),
        ]);
        let mut steps = Vec::new();
        let out = evaluate(&a, |m| steps.push(m.to_string())).unwrap();
        assert_eq!(steps.len(), 4, "3 files + training: {steps:?}");
        assert_eq!(out.subjects.len(), 1);
        let s = &out.subjects[0];
        assert_eq!(s.subject, "S001");
        assert_eq!((s.n_negative, s.n_positive), (45, 22));
        assert!(
            out.mean_balanced_accuracy >= 0.70,
            "{}",
            out.mean_balanced_accuracy
        );
        let t = table(&out);
        assert!(
            t.contains("S001") && t.contains("mean") && t.contains("45/22"),
            "{t}"
        );
        run(a).unwrap();
        let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
        assert!(v["subjects"].as_array().unwrap().len() == 1);
        let mean = v["mean_balanced_accuracy"].as_f64().unwrap();
        assert!((mean - out.mean_balanced_accuracy).abs() < 1e-15);
        assert!(v["subjects"][0]["report"]["imagery"]["trialwise_cv"].is_object());
        let _ = std::fs::remove_file(json);
    }

    #[test]
    fn pipelines_side_by_side_mains_across_runs_and_figure_on_s007() {
        let dir = s001().with_file_name("S007");
        let fig = std::env::temp_dir().join(format!("softbci-eval-fig-{}.svg", std::process::id()));
        let a = args(&[
            "--runs",
            "R04,R08,R12",
            "--across-runs",
            "--figure",
            fig.to_str().unwrap(),
            dir.to_str().unwrap(),
        ]);
        let out = evaluate(&a, |_| {}).unwrap();
        let s = &out.subjects[0];
        // S007's recordings carry a 60 Hz line: the notch follows the recording.
        assert_eq!(
            s.report.config.front_end.notch_hz,
            Some(60.0),
            "{}",
            s.mains
        );
        assert!(s.mains.starts_with("detected 60 Hz"), "{}", s.mains);
        // Every pipeline side by side, the headline is the requested (default: paper) row.
        let names: Vec<PipelineKind> = s.pipelines.iter().map(|p| p.pipeline).collect();
        assert_eq!(names, PipelineKind::ALL);
        let paper = &s
            .pipelines
            .iter()
            .find(|p| p.pipeline == PipelineKind::Paper)
            .unwrap()
            .cv;
        assert_eq!(out.pipeline.name(), "paper");
        assert!((s.balanced_accuracy - paper.balanced_accuracy).abs() < 1e-15);
        assert!(s.balanced_accuracy > s.chance_balanced_upper_95 && !s.at_chance);
        // Across runs: R04+R08 → R12, labels every 56 ms, shares in [0, 1].
        let ar = s.across_runs.as_ref().unwrap();
        assert!(ar.test.ends_with("S007R12.edf"), "{:?}", ar.test);
        assert_eq!(ar.train.len(), 2);
        assert!((ar.online.label_period_secs - 0.056).abs() < 1e-12);
        for v in [
            ar.online.imagery_period_accuracy,
            ar.online.rest_period_accuracy,
            ar.trials.fixed.balanced_accuracy,
            ar.trials.adapted.balanced_accuracy,
        ] {
            assert!((0.0..=1.0).contains(&v), "{v}");
        }
        assert!(ar.online.n_labels > 1000, "{}", ar.online.n_labels);
        let t = table(&out);
        assert!(t.contains("across runs") && t.contains("riemann"), "{t}");
        run(a).unwrap();
        let svg = std::fs::read_to_string(&fig).unwrap();
        assert!(
            svg.contains("<svg") && svg.contains("S007"),
            "{}",
            &svg[..200.min(svg.len())]
        );
        let png = std::fs::read(fig.with_extension("png")).unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
        let _ = std::fs::remove_file(&fig);
        let _ = std::fs::remove_file(fig.with_extension("png"));
    }

    #[test]
    fn bad_arguments_and_inputs_are_named() {
        let dir = s001();
        let d = dir.to_str().unwrap();
        let err = evaluate(&args(&["--runs", "R04,R99", d]), |_| {}).unwrap_err();
        assert!(
            format!("{err:#}").contains("no EDF file for run R99"),
            "{err:#}"
        );
        let err = evaluate(&args(&["--classes", "T0=sleep", d]), |_| {}).unwrap_err();
        assert!(
            format!("{err:#}").contains("unknown class \"sleep\""),
            "{err:#}"
        );
        let err = evaluate(
            &args(&["--derivation", "FC3-CP3,FCz-CPz,XX-CP4", "--runs", "R04", d]),
            |_| {},
        )
        .unwrap_err();
        let msg = format!("{err:#}");
        assert!(
            msg.contains("S001R04.edf") && msg.contains("\"XX\""),
            "{msg}"
        );
        let err = evaluate(&args(&["--window", "2.5", d]), |_| {}).unwrap_err();
        assert!(format!("{err:#}").contains("--window"), "{err:#}");
        let err = evaluate(&args(&["--notch", "fifty", d]), |_| {}).unwrap_err();
        assert!(format!("{err:#}").contains("--notch"), "{err:#}");
        let err = evaluate(&args(&["--pipeline", "csp", d]), |_| {}).unwrap_err();
        let msg = format!("{err:#}");
        assert!(
            msg.contains("--pipeline \"csp\"") && msg.contains("riemann"),
            "{msg}"
        );
        let err = evaluate(&args(&["/nonexistent/subject"]), |_| {}).unwrap_err();
        assert!(
            format!("{err:#}").contains("/nonexistent/subject"),
            "{err:#}"
        );

        // A damaged copy: the error names the file and says what is wrong.
        let tmp = std::env::temp_dir().join(format!("softbci-eval-bad-{}", std::process::id()));
        std::fs::create_dir_all(&tmp).unwrap();
        let bytes = std::fs::read(dir.join("S001R04.edf")).unwrap();
        std::fs::write(tmp.join("S009R04.edf"), &bytes[..bytes.len() / 2]).unwrap();
        let err = evaluate(&args(&[tmp.to_str().unwrap()]), |_| {}).unwrap_err();
        let msg = format!("{err:#}");
        assert!(
            msg.contains("S009R04.edf") && msg.contains("data records"),
            "{msg}"
        );
        let _ = std::fs::remove_dir_all(&tmp);
    }
}
