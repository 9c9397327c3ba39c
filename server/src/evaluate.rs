//! `softbci evaluate`: offline training and cross-validation of the decoder over EDF/EDF+ recordings.
//!
//! One subject per folder: the selected runs (`--runs R04,R08,R12` matches `S001R04.edf`, …) are
//! read, the derivations taken from the named channels, resampled to `--rate`, the annotations
//! mapped to classes (`--classes T0=rest,T2=imagery`), and the decoder trained exactly as the
//! console trains it. The table shows the honest trial-wise stratified k-fold figures (and the
//! optimistic OpenViBE-compatible 10-fold figure for comparison); `--json` writes every number
//! with the full training reports, a `subjects` list and `mean_balanced_accuracy` at the top.

mod figure;

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use serde::Serialize;
use softbci_core::decode::{
    AcrossRunsReport, ClassPrior, ClassifierReport, CueLabel, DecoderConfig, EpochConfig,
    IcaConfig, LdaKind, OnlineReport, PipelineChoice, PipelineKind, PipelineReport, TrainingReport,
    across_runs, pseudo_online, train,
};
use softbci_core::dsp::{Band, Derivation, FeatureKind, MainsEstimate, detect_mains};
use softbci_hardware::edf::read_edf;

pub use crate::eeg_input::{load_recording, parse_classes, select_files};

/// Arguments of `softbci evaluate`.
#[derive(Debug, Clone, clap::Args)]
pub struct EvaluateArgs {
    /// Bipolar derivations from named channels, comma-separated (labels match without case or dots).
    #[arg(long, value_name = "LIST", default_value = "FC3-CP3,FCz-CPz,FC4-CP4")]
    pub derivation: String,
    /// Decoder sampling rate, Hz (recordings are resampled to it).
    #[arg(long, value_name = "HZ", default_value_t = 125.0)]
    pub rate: f64,
    /// Annotation → class mapping, e.g. `T0=rest,T2=imagery` (classes: rest, imagery, none, clench).
    #[arg(long, value_name = "MAP", default_value = "T0=rest,T2=imagery")]
    pub classes: String,
    /// Runs to use, matched against the end of each file name (e.g. `R04,R08,R12`); default all.
    #[arg(long, value_name = "LIST")]
    pub runs: Option<String>,
    /// Epoch relative to each event onset, `START,END` seconds: 2 s windows every hop inside it
    /// (0.5,2.5 = one window per trial; -0.2,2.3 = OpenViBE's 9 windows).
    #[arg(
        long,
        value_name = "START,END",
        default_value = "0.5,2.5",
        allow_hyphen_values = true
    )]
    pub window: String,
    /// Write every number (and the full training reports) to this JSON file.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
    /// Folds of the trial-wise stratified cross-validation.
    #[arg(long, value_name = "K", default_value_t = 5)]
    pub folds: usize,
    /// Mains notch: `auto` (the line found in each subject's recordings, none if neither 50 nor
    /// 60 Hz stands out), 50, 60 or off.
    #[arg(long, value_name = "auto|HZ|off", default_value = "auto")]
    pub notch: String,
    /// Decoding pipeline of the headline figures: paper (the console's default), riemann,
    /// shrinkage, or auto (per subject by nested CV). Every pipeline's figure is shown side by
    /// side either way.
    #[arg(long, value_name = "NAME", default_value = "paper")]
    pub pipeline: String,
    /// Filter bank of the shrinkage pipeline (default `8-10,10-12,12-15,15-20,20-25,25-30,30-42`).
    #[arg(long, value_name = "LIST")]
    pub wide_bands: Option<String>,
    /// Bands of the Riemannian pipeline (default `4-8,8-15,15-30,30-42`).
    #[arg(long, value_name = "LIST")]
    pub riemann_bands: Option<String>,
    /// Also train on all selected runs but the last and test on the last: trial windows with
    /// and without unsupervised adaptation, and the pseudo-online label stream.
    #[arg(long)]
    pub across_runs: bool,
    /// Per-subject comparison figure: writes FILE (SVG) and FILE with a `.png` extension.
    #[arg(long, value_name = "FILE")]
    pub figure: Option<PathBuf>,
    /// Filter bank, e.g. `8-15,15-42`.
    #[arg(long, value_name = "LIST", default_value = "8-15,15-42")]
    pub bands: String,
    /// Butterworth prototype order.
    #[arg(long, value_name = "N", default_value_t = 4)]
    pub order: usize,
    /// Feature: `log` = ln(mean power), `log1p` = ln(1 + mean power) (OpenViBE).
    #[arg(long, value_name = "KIND", default_value = "log")]
    pub feature: String,
    /// LDA: `plain`, `shrinkage` (Ledoit–Wolf) or `openvibe`.
    #[arg(long, value_name = "KIND", default_value = "plain")]
    pub lda: String,
    /// Class priors of every pipeline's LDA: `balanced` (½ each, the console's default) or
    /// `empirical` (the calibration's class shares, as scikit-learn and OpenViBE).
    #[arg(long, value_name = "balanced|empirical", default_value = "balanced")]
    pub prior: String,
    /// ICA with the blink/ocular rule: `on` or `off`.
    #[arg(long, value_name = "on|off", default_value = "on")]
    pub ica: String,
    /// Do not align the bands' group delays (OpenViBE behaviour).
    #[arg(long)]
    pub no_align: bool,
    /// Subject folders holding EDF/EDF+ recordings.
    #[arg(value_name = "DIR", required = true)]
    pub dirs: Vec<PathBuf>,
}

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
    pub classifier: String,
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
    pub pipeline: String,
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
    pub classes: Vec<(String, CueLabel)>,
    /// Per subject (and classifier).
    pub subjects: Vec<SubjectResult>,
    /// Mean trial-wise balanced accuracy over `subjects`.
    pub mean_balanced_accuracy: f64,
    /// Mean trial-wise accuracy over `subjects`.
    pub mean_accuracy: f64,
    /// The pipeline of the headline figures.
    pub pipeline: String,
    /// Mean balanced accuracy per pipeline (and `auto`), over `subjects`.
    pub mean_balanced_accuracy_by_pipeline: Vec<(String, f64)>,
}

fn parse_pair(text: &str, what: &str) -> anyhow::Result<(f64, f64)> {
    let (a, b) = text
        .split_once(',')
        .or_else(|| text.split_once('-').filter(|(a, _)| !a.is_empty()))
        .with_context(|| format!("{what} {text:?} must be two numbers, e.g. 0.5,2.5"))?;
    let a: f64 = a
        .trim()
        .parse()
        .with_context(|| format!("{what}: {a:?} is not a number"))?;
    let b: f64 = b
        .trim()
        .parse()
        .with_context(|| format!("{what}: {b:?} is not a number"))?;
    Ok((a, b))
}

/// `--notch`: a fixed line (or none), or detect per subject.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Notch {
    Auto,
    Fixed(Option<f64>),
}

fn notch_arg(text: &str) -> anyhow::Result<Notch> {
    Ok(match text.trim().to_lowercase().as_str() {
        "auto" => Notch::Auto,
        "off" | "none" | "0" => Notch::Fixed(None),
        f => Notch::Fixed(Some(f.parse().with_context(|| {
            format!("--notch {f:?}: expected auto, 50, 60 or off")
        })?)),
    })
}

fn parse_bands(text: &str, what: &str) -> anyhow::Result<Vec<Band>> {
    text.split(',')
        .map(|b| {
            let (lo, hi) = b
                .split_once('-')
                .with_context(|| format!("{what}: {b:?} is not LO-HI"))?;
            Ok(Band::new(
                lo.trim()
                    .parse()
                    .with_context(|| format!("{what}: {lo:?}"))?,
                hi.trim()
                    .parse()
                    .with_context(|| format!("{what}: {hi:?}"))?,
            ))
        })
        .collect()
}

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

/// The decoder configuration the arguments describe.
///
/// # Errors
/// A message naming the bad option.
pub fn config_from_args(args: &EvaluateArgs) -> anyhow::Result<DecoderConfig> {
    let derivations = Derivation::parse_list(&args.derivation).context("--derivation")?;
    let (start_secs, end_secs) = parse_pair(&args.window, "--window")?;
    let mut cfg = DecoderConfig::paper();
    cfg.derivations = derivations.iter().map(ToString::to_string).collect();
    cfg.front_end.fs_hz = args.rate;
    cfg.front_end.notch_hz = match notch_arg(&args.notch)? {
        Notch::Fixed(f) => f,
        Notch::Auto => None,
    };
    cfg.front_end.bands = parse_bands(&args.bands, "--bands")?;
    if let Some(b) = &args.wide_bands {
        cfg.wide_bands = parse_bands(b, "--wide-bands")?;
    }
    if let Some(b) = &args.riemann_bands {
        cfg.riemann_bands = parse_bands(b, "--riemann-bands")?;
    }
    cfg.pipeline = PipelineChoice::parse(&args.pipeline).with_context(|| {
        format!(
            "--pipeline {:?}: expected {}",
            args.pipeline,
            PipelineChoice::NAMES
        )
    })?;
    cfg.front_end.order = args.order;
    cfg.front_end.feature = match args.feature.as_str() {
        "log" => FeatureKind::LogMean,
        "log1p" => FeatureKind::Log1pMean,
        other => bail!("--feature {other:?}: expected log or log1p"),
    };
    cfg.front_end.align_bands = !args.no_align;
    cfg.lda = match args.lda.as_str() {
        "plain" => LdaKind::Plain,
        "shrinkage" | "ledoit-wolf" => LdaKind::LedoitWolf,
        "openvibe" => LdaKind::OpenVibe,
        other => bail!("--lda {other:?}: expected plain, shrinkage or openvibe"),
    };
    cfg.prior = ClassPrior::parse(&args.prior)
        .with_context(|| format!("--prior {:?}: expected {}", args.prior, ClassPrior::NAMES))?;
    cfg.ica = IcaConfig {
        enabled: match args.ica.as_str() {
            "on" => true,
            "off" => false,
            other => bail!("--ica {other:?}: expected on or off"),
        },
        ..IcaConfig::default()
    };
    cfg.epoch = EpochConfig {
        start_secs,
        end_secs,
    };
    cfg.cv.folds = args.folds;
    cfg.validate().context("decoder settings")?;
    Ok(cfg)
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
    let rows: Vec<(&str, &ClassifierReport)> = [("imagery", &report.imagery), ("jaw", &report.jaw)]
        .into_iter()
        .filter_map(|(n, r)| r.as_ref().map(|r| (n, r)))
        .collect();
    let made: Vec<(
        String,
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
                n.to_string(),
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
                pipeline: requested.name().to_string(),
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

/// Evaluates every folder (the work of [`run`] without printing).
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
            for r in rows.iter_mut().filter(|r| r.classifier == "imagery") {
                r.across_runs = Some(ar.clone());
            }
        }
        subjects.extend(rows);
    }
    let n = subjects.len().max(1) as f64;
    let mut by_pipeline: Vec<(String, f64)> = PipelineKind::ALL
        .iter()
        .map(|p| {
            let sum: f64 = subjects
                .iter()
                .filter_map(|s| s.pipelines.iter().find(|r| r.pipeline == *p))
                .map(|r| r.cv.balanced_accuracy)
                .sum();
            (p.name().to_string(), sum / n)
        })
        .collect();
    by_pipeline.push((
        "auto".into(),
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
        pipeline: requested.name().to_string(),
        mean_balanced_accuracy_by_pipeline: by_pipeline,
    })
}

/// The per-subject table with the mean row: every pipeline's honest balanced accuracy side by
/// side, the automatic choice, and the headline figure of `--pipeline`.
pub fn table(out: &EvaluationOutput) -> String {
    let folds = out.config.cv.folds;
    let mut s = format!(
        "trial-wise stratified {folds}-fold CV, balanced accuracy per pipeline (ICA decision inside the folds); \
         auto = nested CV of the per-subject choice, chosen = its pick on all trials; * = not above the 95 % chance bound\n\
         {:<12} {:<8} {:>7} {:>6} {:>7} {:>9} {:>8} {:>7} {:>9} {:>8} {:>8} {:>8} {:>9} {:>5}\n",
        "subject",
        "clf",
        "trials",
        "mains",
        "paper",
        "shrinkage",
        "riemann",
        "auto",
        "chosen",
        "chance95",
        "acc",
        "bal.acc",
        "OpenViBE",
        "ICA-"
    );
    let ba = |r: &SubjectResult, p: PipelineKind| {
        r.pipelines.iter().find(|x| x.pipeline == p).map_or_else(
            || "–".into(),
            |x| {
                format!(
                    "{:.3}{}",
                    x.cv.balanced_accuracy,
                    if x.at_chance { "*" } else { " " }
                )
            },
        )
    };
    for r in &out.subjects {
        let ica = if r.ica_removed.is_empty() {
            "none".to_string()
        } else {
            r.ica_removed
                .iter()
                .map(ToString::to_string)
                .collect::<Vec<_>>()
                .join("+")
        };
        let mains = r
            .report
            .config
            .front_end
            .notch_hz
            .map_or_else(|| "off".into(), |f| format!("{f}"));
        s += &format!(
            "{:<12} {:<8} {:>7} {:>6} {:>7} {:>9} {:>8} {:>7.3} {:>9} {:>8.3} {:>8.3} {:>7.3}{} {:>9.3} {:>5}\n",
            r.subject,
            r.classifier,
            format!("{}/{}", r.n_negative, r.n_positive),
            mains,
            ba(r, PipelineKind::Paper),
            ba(r, PipelineKind::Shrinkage),
            ba(r, PipelineKind::Riemann),
            r.auto_balanced_accuracy,
            r.chosen_pipeline.name(),
            r.chance_balanced_upper_95,
            r.accuracy,
            r.balanced_accuracy,
            if r.at_chance { "*" } else { " " },
            r.openvibe_cv_accuracy,
            ica
        );
    }
    let mean = |name: &str| {
        out.mean_balanced_accuracy_by_pipeline
            .iter()
            .find(|(n, _)| n == name)
            .map_or_else(|| "–".into(), |(_, v)| format!("{v:.3} "))
    };
    s += &format!(
        "{:<12} {:<8} {:>7} {:>6} {:>7} {:>9} {:>8} {:>7} {:>9} {:>8} {:>8.3} {:>7.3}\n",
        "mean",
        "",
        "",
        "",
        mean("paper"),
        mean("shrinkage"),
        mean("riemann"),
        mean("auto"),
        "",
        "",
        out.mean_accuracy,
        out.mean_balanced_accuracy
    );
    s += &format!(
        "headline (acc, bal.acc): --pipeline {}, class priors {}\n",
        out.pipeline,
        out.config.prior.name()
    );
    let ar: Vec<(&SubjectResult, &AcrossRuns)> = out
        .subjects
        .iter()
        .filter_map(|r| r.across_runs.as_ref().map(|a| (r, a)))
        .collect();
    if !ar.is_empty() {
        s += &format!(
            "\nacross runs: trained on the earlier runs, tested on the last (balanced accuracy of its trials); \
             pseudo-online: its labels every {:.0} ms, share correct in imagery / rest periods, flips/s, \
             attractor drift toward the intended direction (0.2 mm per label)\n\
             {:<12} {:>9} {:>7} {:>8} {:>8} {:>8} {:>8} {:>12} {:>12}\n",
            ar[0].1.online.label_period_secs * 1e3,
            "subject",
            "pipeline",
            "fixed",
            "adapted",
            "img.ok",
            "rest.ok",
            "flips/s",
            "img mm/s",
            "rest mm/s"
        );
        let n = ar.len() as f64;
        let mut sums = [0.0; 7];
        for (r, a) in &ar {
            let v = [
                a.trials.fixed.balanced_accuracy,
                a.trials.adapted.balanced_accuracy,
                a.online.imagery_period_accuracy,
                a.online.rest_period_accuracy,
                a.online.flips_per_sec,
                a.online.imagery_drift_mm_per_s,
                a.online.rest_drift_mm_per_s,
            ];
            for (s, x) in sums.iter_mut().zip(v) {
                *s += x / n;
            }
            s += &format!(
                "{:<12} {:>9} {:>7.3} {:>8.3} {:>8.3} {:>8.3} {:>8.2} {:>12.2} {:>12.2}\n",
                r.subject,
                a.pipeline.name(),
                v[0],
                v[1],
                v[2],
                v[3],
                v[4],
                v[5],
                v[6]
            );
        }
        s += &format!(
            "{:<12} {:>9} {:>7.3} {:>8.3} {:>8.3} {:>8.3} {:>8.2} {:>12.2} {:>12.2}\n",
            "mean", "", sums[0], sums[1], sums[2], sums[3], sums[4], sums[5], sums[6]
        );
    }
    s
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
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        args: EvaluateArgs,
    }

    fn args(extra: &[&str]) -> EvaluateArgs {
        let mut v = vec!["evaluate"];
        v.extend_from_slice(extra);
        Cli::try_parse_from(v).unwrap().args
    }

    fn s001() -> PathBuf {
        std::env::var_os("SOFTBCI_SHARED_DIR")
            .map(PathBuf::from)
            .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared"))
            .join("data/eeg/physionet-eegmmidb/S001")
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
        assert_eq!(out.pipeline, "paper");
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
