//! The command line of `softbci experiment`.

use super::*;

/// What to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Kind {
    /// Setpoint regulation with the simulated participant (paper §V-B, Figs. 4/5).
    Setpoint,
    /// The privileged baseline: the controller tracks the setpoint directly, no BMI.
    Privileged,
    /// The ADL push-button task (paper §V-C, Fig. 7).
    Adl,
    /// Fit the label-level participant to the paper's success rate and response time.
    Fit,
    /// Follow a real run's attractor (`--attractor`) or replay its twist commands open loop
    /// (`--actuation`) on a chosen plant (`--plant`), compared with the measured end effector.
    Track,
    /// Fit plant effects to open-loop replays of the iser-2023 runs (one held out).
    FitPlant,
}

/// Which simulated participant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ParticipantArg {
    /// Classifier labels with a confusion model (as OpenViBE would send them).
    Label,
    /// Synthetic EEG through the decoder trained on a simulated calibration.
    Signal,
    /// Real recorded EEG of the intended class (`--eeg-dir`, `--eeg-train-runs`,
    /// `--eeg-play-runs`) through the decoder trained on the person's training runs.
    Eeg,
}

/// How fast the virtual clock runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Speed {
    /// As fast as the CPU allows.
    Max,
    /// Paced to the wall clock (a 540 s run takes 540 s).
    Realtime,
}

/// Participant parameter preset.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ParticipantPreset {
    /// The paper's training criteria: 75 % imagery, 85 % jaw, independent errors.
    Training,
    /// Fitted to the paper's success rate and mean response time (`docs/results.md`).
    Fitted,
}

/// Impedance gains for the ADL task.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum GainsArg {
    /// The paper: R(1.31) diag(500, 50) R(1.31)ᵀ N/m.
    Paper,
    /// The committed launch file at the time of the ADL run: R(75°) diag(500, 200) R(75°)ᵀ N/m.
    Run,
    /// The BCI experiments' 300·I N/m.
    Isotropic,
}

impl GainsArg {
    pub(super) fn gains(self) -> anyhow::Result<ImpedanceGains> {
        Ok(match self {
            GainsArg::Paper => ImpedanceGains::paper_adl(),
            GainsArg::Run => ImpedanceGains::oriented(500.0, 200.0, 75f64.to_radians(), 1.5)?,
            GainsArg::Isotropic => ImpedanceGains::paper_bci(),
        })
    }
}

/// Who sets the ADL stiffness.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StiffnessArg {
    /// The participant, with sustained jaw clenches among the presets: `free` at the start,
    /// `press` once the button sprays, `free` again 10 s later.
    Participant,
    /// Fixed, as `--gains` says (default the paper's anisotropic stiffness).
    Paper,
    /// Fixed isotropic 300 N/m (the BCI runs' gains).
    Isotropic,
}

/// Arguments of `softbci experiment`.
#[derive(Debug, Clone, clap::Args)]
pub struct ExperimentArgs {
    /// What to run.
    #[arg(value_enum)]
    pub kind: Kind,
    /// Simulated participant.
    #[arg(long, value_enum, default_value = "label")]
    pub participant: ParticipantArg,
    /// Participant seed (one run).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Several seeds, e.g. `0..20` (end exclusive), `0..=19` or `1,5,9`: aggregate mean ± sd.
    #[arg(long, value_name = "RANGE")]
    pub seeds: Option<String>,
    /// Virtual clock speed.
    #[arg(long, value_enum, default_value = "max")]
    pub speed: Speed,
    /// Output folder.
    #[arg(long, value_name = "DIR", default_value = "experiment-out")]
    pub out: PathBuf,
    /// Participant parameter preset (overridden field by field by the options below).
    #[arg(long, value_enum, default_value = "training")]
    pub model: ParticipantPreset,
    /// Online imagery-vs-rest accuracy (label level).
    #[arg(long, value_name = "P")]
    pub imagery_accuracy: Option<f64>,
    /// Lag-1 correlation of imagery label errors (burstiness, label level).
    #[arg(long, value_name = "RHO")]
    pub imagery_correlation: Option<f64>,
    /// Online jaw-clench accuracy (label level).
    #[arg(long, value_name = "P")]
    pub jaw_accuracy: Option<f64>,
    /// Lag-1 correlation of jaw label errors (label level).
    #[arg(long, value_name = "RHO")]
    pub jaw_correlation: Option<f64>,
    /// Perceptual tolerance: the on-axis error that looks like "there" and the off-axis error that
    /// makes the participant switch axes, mm.
    #[arg(long, value_name = "MM")]
    pub tolerance_mm: Option<f64>,
    /// Reaction time, s.
    #[arg(long, value_name = "S")]
    pub reaction_secs: Option<f64>,
    /// Attention lapses per minute.
    #[arg(long, value_name = "N")]
    pub lapses_per_min: Option<f64>,
    /// Mean lapse length, s.
    #[arg(long, value_name = "S")]
    pub lapse_secs: Option<f64>,
    /// What the simulated participant steers by: the projected attractor (the fitted
    /// participant) or the robot's end effector, which a plant unlike the controller's model
    /// (`--plant fitted`) holds off the attractor.
    #[arg(long, value_enum, default_value = "attractor")]
    pub watch: WatchArg,
    /// Let the attractor leave the workspace (the original; the clamp is on by default).
    #[arg(long)]
    pub no_clamp: bool,
    /// Probability dead band δ: no motion when |P(imagery) − 0.5| < δ (0 = off).
    #[arg(long, value_name = "D", default_value_t = 0.0)]
    pub dead_band: f64,
    /// Integral action on the end-effector error, gain in 1/s (0 = off, as the paper; bounded
    /// by `--integral-max-mm`, cleared in contact when contact estimation is on).
    #[arg(long, value_name = "K", default_value_t = 0.0)]
    pub integral_gain: f64,
    /// Integral action's largest shift of the attractor per axis, mm.
    #[arg(long, value_name = "MM", default_value_t = 10.0)]
    pub integral_max_mm: f64,
    /// Length of each setpoint step, s.
    #[arg(long, value_name = "S", default_value_t = 60.0)]
    pub step_secs: f64,
    /// Number of setpoint steps (the first N of the sequence).
    #[arg(long, value_name = "N", default_value_t = 9)]
    pub steps: usize,
    /// Setpoint sequence: `paper` (the original's seed-0 sequence) or `random:SEED`.
    #[arg(long, value_name = "SEQ", default_value = "paper")]
    pub sequence: String,
    /// The controller's gains: for `adl`, its stiffness (default `paper`); for `track
    /// --attractor`, the gains the run is followed with (default: the run's own, see
    /// `RunConditions`: `run`, the launch file's, for an ADL run (a file named `adl…` or
    /// `…hairspray…`), else `isotropic`, the 300·I N/m of the BCI study's setpoint runs).
    #[arg(long, value_enum)]
    pub gains: Option<GainsArg>,
    /// ADL: who sets the stiffness (`participant`: BMI-chosen presets; `paper`: fixed `--gains`).
    #[arg(long, value_enum, default_value = "paper")]
    pub stiffness: StiffnessArg,
    /// ADL time limit, s.
    #[arg(long, value_name = "S", default_value_t = 120.0)]
    pub adl_secs: f64,
    /// Skip the ADL misalignment sweep.
    #[arg(long)]
    pub no_sweep: bool,
    /// Worker threads for several seeds (default: the machine's cores).
    #[arg(long, value_name = "N")]
    pub jobs: Option<usize>,
    /// Do not draw figures.
    #[arg(long)]
    pub no_figures: bool,
    /// Fit: imagery accuracies of the coarse grid, `START:END:STEP`.
    #[arg(long, value_name = "GRID", default_value = "0.70:0.80:0.02")]
    pub fit_accuracy: String,
    /// Fit: perceptual tolerances of the coarse grid, mm, `START:END:STEP`.
    #[arg(long, value_name = "GRID", default_value = "2.5:4.5:0.5")]
    pub fit_tolerance_mm: String,
    /// Fit: Nelder–Mead evaluations after the grid.
    #[arg(long, value_name = "N", default_value_t = 30)]
    pub fit_evaluations: usize,
    /// Fit: seeds to check the fitted point on (not used for fitting), e.g. `100..120`.
    #[arg(long, value_name = "RANGE")]
    pub validate_seeds: Option<String>,
    /// The real-EEG participant's recording (`--participant eeg`).
    #[command(flatten)]
    pub eeg: EegSourceArgs,
    /// `track` and `fit-plant`: the trajectory file, the plant and the fit.
    #[command(flatten)]
    pub track: track::TrackArgs,
}

/// `--watch`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum WatchArg {
    /// The attractor on the goal means done.
    Attractor,
    /// The robot's end effector on the goal means done.
    EndEffector,
}

/// Parses `A..B`, `A..=B` or a comma list.
///
/// # Errors
/// If the text is none of these or the range is empty.
pub fn parse_seeds(text: &str) -> anyhow::Result<Vec<u64>> {
    let t = text.trim();
    let seeds: Vec<u64> = if let Some((a, b)) = t.split_once("..=") {
        let (a, b): (u64, u64) = (a.trim().parse()?, b.trim().parse()?);
        (a..=b).collect()
    } else if let Some((a, b)) = t.split_once("..") {
        let (a, b): (u64, u64) = (a.trim().parse()?, b.trim().parse()?);
        (a..b).collect()
    } else {
        t.split(',')
            .map(|s| s.trim().parse::<u64>())
            .collect::<Result<_, _>>()
            .with_context(|| format!("seeds {text:?}: use A..B, A..=B or a comma list"))?
    };
    if seeds.is_empty() {
        bail!("seeds {text:?} is empty");
    }
    Ok(seeds)
}
