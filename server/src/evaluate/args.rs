//! The arguments of `softbci evaluate` and the decoder configuration they describe.

use std::path::PathBuf;

use anyhow::{Context, bail};
use softbci_core::decode::{
    ClassPrior, DecoderConfig, EpochConfig, IcaConfig, LdaKind, PipelineChoice,
};
use softbci_core::dsp::{Band, Derivation, FeatureKind};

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
pub(super) enum Notch {
    Auto,
    Fixed(Option<f64>),
}

pub(super) fn notch_arg(text: &str) -> anyhow::Result<Notch> {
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
