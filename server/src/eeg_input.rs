//! Reading subject folders of EDF/EDF+ recordings (`softbci evaluate`, the real-EEG participant
//! of `softbci experiment --participant eeg` and of the console): run selection by file name,
//! the annotation → class map, one file read as a [`TrainingRecording`] (derivations from the
//! named channels, resampled to the decoder rate, cues at the mapped annotations) or as a
//! [`PlayRecording`] (the same samples, an epoch per mapped annotation), and [`EegSourceArgs`]:
//! one person's folder turned into a trained decoder and the EEG to play.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{Context, bail};
use softbci_core::decode::{
    ClassPrior, Cue, CueClass, DecoderConfig, PipelineChoice, PipelineKind, TrainingRecording,
    train,
};
use softbci_core::dsp::Derivation;
use softbci_core::offline::runner::PretrainedDecoder;
use softbci_core::sim::eeg_participant::{
    EegBank, PlayEpoch, PlayRecording, SpliceConfig, synthetic_jaw_calibration,
};
use softbci_core::sim::participant::Intent;
use softbci_hardware::edf::{EdfFile, read_edf};

/// Parses `T0=rest,T2=imagery`.
///
/// # Errors
/// A message naming the bad entry.
pub fn parse_classes(text: &str) -> anyhow::Result<Vec<(String, CueClass)>> {
    let map: Vec<(String, CueClass)> = text
        .split(',')
        .filter(|e| !e.trim().is_empty())
        .map(|e| {
            let (code, class) = e
                .split_once('=')
                .with_context(|| format!("--classes: {e:?} is not CODE=CLASS"))?;
            let label = CueClass::parse(class).with_context(|| {
                format!("--classes: unknown class {class:?} (rest, imagery, none, clench)")
            })?;
            Ok((code.trim().to_string(), label))
        })
        .collect::<anyhow::Result<_>>()?;
    if map.is_empty() {
        bail!("--classes is empty");
    }
    Ok(map)
}

/// The EDF files of `dir` selected by `runs` (all when `None`), sorted.
///
/// # Errors
/// When the folder cannot be read or nothing matches.
pub fn select_files(dir: &Path, runs: Option<&str>) -> anyhow::Result<Vec<PathBuf>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("reading folder {}", dir.display()))?
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e.eq_ignore_ascii_case("edf")))
        .collect();
    files.sort();
    if let Some(runs) = runs {
        let wanted: Vec<String> = runs
            .split(',')
            .map(|r| r.trim().to_uppercase())
            .filter(|r| !r.is_empty())
            .collect();
        let stem = |p: &PathBuf| {
            p.file_stem()
                .map(|s| s.to_string_lossy().to_uppercase())
                .unwrap_or_default()
        };
        for w in &wanted {
            if !files.iter().any(|p| stem(p).ends_with(w.as_str())) {
                bail!("{}: no EDF file for run {w}", dir.display());
            }
        }
        files.retain(|p| wanted.iter().any(|w| stem(p).ends_with(w.as_str())));
    }
    if files.is_empty() {
        bail!("{}: no EDF files", dir.display());
    }
    Ok(files)
}

/// Reads one EDF file as a training recording.
///
/// # Errors
/// Naming the file: unreadable or malformed EDF, missing channels, NaN samples, mixed rates.
pub fn load_recording(
    path: &Path,
    cfg: &DecoderConfig,
    classes: &[(String, CueClass)],
) -> anyhow::Result<TrainingRecording> {
    Ok(read_recording(path, cfg, classes)?.0)
}

/// Label of the all-zero channel that stands in as the minus side of a derivation the file
/// already holds.
const ZERO_CHANNEL: &str = "softbci-zero-reference";

/// Reads one EDF file: the training recording and the file (for its annotations). A
/// derivation whose two channels are not in the file but which is itself a channel (softbci's
/// own sessions store `EEG FC3-CP3`, …) is taken as it is.
fn read_recording(
    path: &Path,
    cfg: &DecoderConfig,
    classes: &[(String, CueClass)],
) -> anyhow::Result<(TrainingRecording, EdfFile)> {
    let edf = read_edf(path)?;
    let mut derivations: Vec<Derivation> = cfg
        .derivations
        .iter()
        .map(|d| Derivation::parse(d))
        .collect::<Result<_, _>>()?;
    let mut labels: Vec<&str> = edf.labels();
    let mut channels: Vec<&[f64]> = edf.signals.iter().map(|s| s.samples.as_slice()).collect();
    let n_max = channels.iter().map(|c| c.len()).max().unwrap_or(0);
    let zeros = vec![0.0; n_max];
    let mut zero_added = false;
    for d in &mut derivations {
        let whole = d.to_string();
        if (edf.signal(&d.plus).is_none() || edf.signal(&d.minus).is_none())
            && let Some(s) = edf.signal(&whole)
        {
            d.plus = s.label.clone();
            d.minus = ZERO_CHANNEL.to_string();
            if !zero_added {
                labels.push(ZERO_CHANNEL);
                channels.push(&zeros[..s.samples.len().min(n_max)]);
                zero_added = true;
            }
        }
    }
    // Every channel a derivation uses must share one rate.
    let fs = edf.signals.first().map_or(0.0, |s| s.fs_hz);
    for d in &derivations {
        for name in [&d.plus, &d.minus] {
            if let Some(s) = edf.signal(name)
                && s.fs_hz != fs
            {
                bail!(
                    "{}: channel {:?} runs at {} Hz, others at {fs} Hz",
                    path.display(),
                    s.label,
                    s.fs_hz
                );
            }
        }
    }
    let cues: Vec<Cue> = edf
        .annotations
        .iter()
        .filter_map(|a| {
            classes
                .iter()
                .find(|(code, _)| code == a.text.trim())
                .map(|(_, label)| Cue {
                    t_secs: a.onset_secs,
                    label: *label,
                })
        })
        .collect();
    let name = path.display().to_string();
    let rec = TrainingRecording::from_channels(
        &name,
        &labels,
        &channels,
        fs,
        &derivations,
        cfg.front_end.fs_hz,
        cues,
    )?;
    drop(channels);
    Ok((rec, edf))
}

/// The class a mapped annotation plays as (the jaw calibration's "relax" is not played: the
/// participant's rest is the imagery calibration's rest).
fn play_class(label: CueClass) -> Option<Intent> {
    match label {
        CueClass::Rest => Some(Intent::Rest),
        CueClass::Imagery => Some(Intent::Imagery),
        CueClass::Clench => Some(Intent::Clench),
        CueClass::Relax => None,
    }
}

/// Reads one EDF file as a recording to play from: the same derivations and resampling as
/// [`load_recording`], and an epoch per mapped annotation lasting its EDF+ duration, or, for
/// annotations without one (softbci's own sessions), until the next annotation of any kind.
///
/// # Errors
/// As [`load_recording`].
pub fn load_play_recording(
    path: &Path,
    cfg: &DecoderConfig,
    classes: &[(String, CueClass)],
) -> anyhow::Result<PlayRecording> {
    let (rec, edf) = read_recording(path, cfg, classes)?;
    let len_secs = rec.samples.len() as f64 / cfg.front_end.fs_hz;
    let mut onsets: Vec<f64> = edf.annotations.iter().map(|a| a.onset_secs).collect();
    onsets.sort_by(f64::total_cmp);
    let epochs = edf
        .annotations
        .iter()
        .filter_map(|a| {
            let label = classes
                .iter()
                .find(|(code, _)| code == a.text.trim())
                .map(|(_, l)| *l)?;
            let class = play_class(label)?;
            let end = match a.duration_secs {
                Some(d) if d > 0.0 => a.onset_secs + d,
                _ => onsets
                    .iter()
                    .copied()
                    .find(|t| *t > a.onset_secs)
                    .unwrap_or(len_secs),
            };
            Some(PlayEpoch {
                class,
                onset_secs: a.onset_secs,
                duration_secs: (end.min(len_secs) - a.onset_secs).max(0.0),
            })
        })
        .collect();
    Ok(PlayRecording {
        name: rec.name,
        samples: rec.samples,
        epochs,
    })
}

/// Where the real-EEG participant's recording is and how to read it (`softbci experiment
/// --participant eeg` and the console's `[simulation] participant = "eeg"`).
#[derive(Debug, Clone, PartialEq, Eq, clap::Args, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EegSourceArgs {
    /// Real-EEG participant: the folder of one person's EDF/EDF+ recordings.
    #[arg(long, value_name = "DIR")]
    pub eeg_dir: Option<PathBuf>,
    /// Real-EEG participant: bipolar derivations from named channels (or channels already
    /// holding them, as in softbci's own sessions).
    #[arg(long, value_name = "LIST", default_value = "FC3-CP3,FCz-CPz,FC4-CP4")]
    #[serde(default = "default_derivation")]
    pub eeg_derivation: String,
    /// Real-EEG participant: annotation → class mapping (rest, imagery, clench).
    #[arg(long, value_name = "MAP", default_value = "T0=rest,T2=imagery")]
    #[serde(default = "default_classes")]
    pub eeg_classes: String,
    /// Real-EEG participant: runs the decoder is trained on, e.g. `R04,R08`.
    #[arg(long, value_name = "LIST")]
    #[serde(default)]
    pub eeg_train_runs: Option<String>,
    /// Real-EEG participant: runs the EEG is played from during the task, e.g. `R12`
    /// (disjoint from the training runs).
    #[arg(long, value_name = "LIST")]
    #[serde(default)]
    pub eeg_play_runs: Option<String>,
    /// Real-EEG participant: the decoder's pipeline (paper, shrinkage, riemann or auto), as
    /// the console's training would use it.
    #[arg(long, value_name = "NAME", default_value = "paper")]
    #[serde(default = "default_pipeline")]
    pub eeg_pipeline: String,
    /// Real-EEG participant: the decoder's class priors (balanced or empirical).
    #[arg(long, value_name = "balanced|empirical", default_value = "balanced")]
    #[serde(default = "default_prior")]
    pub eeg_prior: String,
}

fn default_pipeline() -> String {
    "paper".into()
}

fn default_prior() -> String {
    "balanced".into()
}

fn default_derivation() -> String {
    "FC3-CP3,FCz-CPz,FC4-CP4".into()
}

fn default_classes() -> String {
    "T0=rest,T2=imagery".into()
}

impl Default for EegSourceArgs {
    fn default() -> Self {
        Self {
            eeg_dir: None,
            eeg_derivation: default_derivation(),
            eeg_classes: default_classes(),
            eeg_train_runs: None,
            eeg_play_runs: None,
            eeg_pipeline: default_pipeline(),
            eeg_prior: default_prior(),
        }
    }
}

/// What the real-EEG participant was built from (for reports).
#[derive(Debug, Clone, serde::Serialize)]
pub struct EegSourceSummary {
    /// The folder.
    pub dir: PathBuf,
    /// The derivations.
    pub derivations: Vec<String>,
    /// The imagery classifier's pipeline (what `--eeg-pipeline` chose).
    pub imagery_pipeline: Option<PipelineKind>,
    /// Class priors of the decoder's LDAs.
    pub prior: ClassPrior,
    /// Annotation → class mapping.
    pub classes: Vec<(String, CueClass)>,
    /// Files the decoder was trained on.
    pub train_files: Vec<PathBuf>,
    /// Files the EEG is played from.
    pub play_files: Vec<PathBuf>,
    /// Imagery classifier: trial-wise stratified CV balanced accuracy over trials (the figure
    /// `softbci evaluate` shows) on the training runs.
    pub imagery_cv_balanced_accuracy_trials: Option<f64>,
    /// The same over windows (what the decoder does online: one label per window).
    pub imagery_cv_balanced_accuracy_windows: Option<f64>,
    /// Imagery training trials (rest, imagery).
    pub imagery_trials: Option<(usize, usize)>,
    /// Jaw classifier: trial-wise CV balanced accuracy over windows.
    pub jaw_cv_balanced_accuracy_windows: Option<f64>,
    /// The recording has no clenches: the jaw classifier was trained on the training runs' EEG
    /// with the synthetic EMG burst added in clench trials (8 s trials, 4 s bursts).
    pub jaw_trained_on_synthetic_emg: bool,
    /// Seconds of rest EEG available to play.
    pub rest_available_secs: f64,
    /// Seconds of imagery EEG available to play.
    pub imagery_available_secs: f64,
    /// Seconds of clench EEG available to play (0: clenches are synthetic EMG on rest EEG).
    pub clench_available_secs: f64,
    /// Clenches are the signal-level participant's synthetic EMG burst on top of rest EEG.
    pub synthetic_emg: bool,
    /// Splicing settings.
    pub splice: SpliceConfig,
}

/// A prepared real-EEG participant: the EEG to play, the trained decoder and the summary.
#[derive(Debug, Clone)]
pub struct EegSource {
    /// The epochs to play.
    pub bank: Arc<EegBank>,
    /// The decoder trained on the training runs.
    pub trained: Arc<PretrainedDecoder>,
    /// For reports.
    pub summary: EegSourceSummary,
}

/// Trial length of the synthetic jaw calibration, s (the Graz trial's 8 s).
const JAW_TRIAL_SECS: f64 = 8.0;
/// Clench length in a synthetic jaw trial, s.
const JAW_CLENCH_SECS: f64 = 4.0;

fn stems(files: &[PathBuf]) -> Vec<String> {
    files
        .iter()
        .map(|p| {
            p.file_name()
                .map(|s| s.to_string_lossy().to_string())
                .unwrap_or_default()
        })
        .collect()
}

impl EegSourceArgs {
    /// The decoder settings: the console's ([`DecoderConfig::paper`]) with these derivations,
    /// pipeline and priors.
    ///
    /// # Errors
    /// A bad derivation list.
    pub fn decoder_config(&self) -> anyhow::Result<DecoderConfig> {
        let derivations =
            Derivation::parse_list(&self.eeg_derivation).context("--eeg-derivation")?;
        let mut cfg = DecoderConfig::paper();
        cfg.derivations = derivations.iter().map(ToString::to_string).collect();
        cfg.pipeline = PipelineChoice::parse(&self.eeg_pipeline).with_context(|| {
            format!(
                "--eeg-pipeline {:?}: expected {}",
                self.eeg_pipeline,
                PipelineChoice::NAMES
            )
        })?;
        cfg.prior = ClassPrior::parse(&self.eeg_prior).with_context(|| {
            format!(
                "--eeg-prior {:?}: expected {}",
                self.eeg_prior,
                ClassPrior::NAMES
            )
        })?;
        cfg.validate().context("decoder settings")?;
        Ok(cfg)
    }

    /// Reads the training and play runs, trains the decoder on the training runs exactly as the
    /// console trains it, and cuts the play runs' epochs.
    ///
    /// # Errors
    /// Naming the folder or file: no folder, runs missing or overlapping, channels or classes
    /// missing, a play run without a usable epoch, training failure.
    pub fn prepare(&self, mut progress: impl FnMut(&str)) -> anyhow::Result<EegSource> {
        let dir = self
            .eeg_dir
            .as_ref()
            .context("--participant eeg needs --eeg-dir DIR")?;
        let train_runs = self
            .eeg_train_runs
            .as_deref()
            .context("--participant eeg needs --eeg-train-runs, e.g. R04,R08")?;
        let play_runs = self
            .eeg_play_runs
            .as_deref()
            .context("--participant eeg needs --eeg-play-runs, e.g. R12")?;
        let cfg = self.decoder_config()?;
        let classes = parse_classes(&self.eeg_classes).context("--eeg-classes")?;
        let train_files = select_files(dir, Some(train_runs)).context("--eeg-train-runs")?;
        let play_files = select_files(dir, Some(play_runs)).context("--eeg-play-runs")?;
        let overlap: Vec<String> = stems(
            &play_files
                .iter()
                .filter(|p| train_files.contains(p))
                .cloned()
                .collect::<Vec<_>>(),
        );
        if !overlap.is_empty() {
            bail!(
                "{}: {} both a training and a play run (the EEG played must not be what the \
                 decoder was trained on)",
                dir.display(),
                overlap.join(", ") + if overlap.len() == 1 { " is" } else { " are" }
            );
        }
        let mut train_recs = Vec::with_capacity(train_files.len());
        for f in &train_files {
            progress(&format!("reading {}", f.display()));
            let rec = load_recording(f, &cfg, &classes)?;
            train_recs.push(rec);
        }
        for (needed, name) in [(CueClass::Rest, "rest"), (CueClass::Imagery, "imagery")] {
            if !train_recs
                .iter()
                .any(|r| r.cues.iter().any(|c| c.label == needed))
            {
                bail!(
                    "{}: no annotation mapped to {name} by --eeg-classes {:?} in the training runs",
                    stems(&train_files).join(", "),
                    self.eeg_classes
                );
            }
        }
        let splice = SpliceConfig {
            fs_hz: cfg.front_end.fs_hz,
            ..SpliceConfig::default()
        };
        // Without recorded clenches the jaw classifier learns the synthetic EMG the participant
        // will produce, on the training runs' own EEG.
        let synthetic_jaw = !train_recs
            .iter()
            .any(|r| r.cues.iter().any(|c| c.label == CueClass::Clench));
        if synthetic_jaw {
            let jaw: Vec<TrainingRecording> = train_recs
                .iter()
                .enumerate()
                .map(|(k, r)| {
                    synthetic_jaw_calibration(r, &splice, JAW_TRIAL_SECS, JAW_CLENCH_SECS, k as u64)
                })
                .collect();
            train_recs.extend(jaw);
        }
        progress(&format!("training on {}", stems(&train_files).join(", ")));
        let (decoder, report) = train(&train_recs, &cfg)
            .with_context(|| format!("training on {}", stems(&train_files).join(", ")))?;
        let mut play = Vec::with_capacity(play_files.len());
        for f in &play_files {
            progress(&format!("reading {}", f.display()));
            play.push(load_play_recording(f, &cfg, &classes)?);
        }
        let bank = EegBank::new(&play, splice)?;
        let imagery = report.imagery.as_ref();
        let summary = EegSourceSummary {
            dir: dir.clone(),
            derivations: cfg.derivations.clone(),
            imagery_pipeline: decoder.imagery.as_ref().map(|c| c.pipeline),
            prior: cfg.prior,
            classes,
            train_files,
            play_files,
            imagery_cv_balanced_accuracy_trials: imagery
                .map(|r| r.trialwise_cv.trial_metrics.balanced_accuracy),
            imagery_cv_balanced_accuracy_windows: imagery
                .map(|r| r.trialwise_cv.window_metrics.balanced_accuracy),
            imagery_trials: imagery.map(|r| (r.n_negative_trials, r.n_positive_trials)),
            jaw_cv_balanced_accuracy_windows: report
                .jaw
                .as_ref()
                .map(|r| r.trialwise_cv.window_metrics.balanced_accuracy),
            jaw_trained_on_synthetic_emg: synthetic_jaw,
            rest_available_secs: bank.supply(Intent::Rest).available_secs,
            imagery_available_secs: bank.supply(Intent::Imagery).available_secs,
            clench_available_secs: bank.supply(Intent::Clench).available_secs,
            synthetic_emg: !bank.has_clench(),
            splice,
        };
        Ok(EegSource {
            bank: Arc::new(bank),
            trained: Arc::new(PretrainedDecoder::new(decoder, &report)),
            summary,
        })
    }
}
