//! What a run reports: progress, the trace, the result and its errors.

use super::*;

/// What a run is doing (for progress bars).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// Simulated Graz calibration (signal level).
    Calibration,
    /// Settling at the start attractor.
    Settling,
    /// The task.
    Task,
}

/// Progress of a run, reported every control tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Progress {
    /// Phase.
    pub phase: Phase,
    /// Virtual time since the run began, s.
    pub t_secs: f64,
    /// Time into the task, s (negative before it starts).
    pub task_t_secs: f64,
    /// Length of the task, s.
    pub task_secs: f64,
}

/// One trace sample (task-relative time).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct TraceSample {
    /// Time since the task started, s.
    pub t_secs: f64,
    /// End-effector position, base frame, m.
    pub ee_m: [f64; 2],
    /// Attractor, m.
    pub attractor_m: [f64; 2],
    /// Goal shown to the participant (setpoint or button goal), m.
    pub goal_m: Option<[f64; 2]>,
    /// Configuration q = (κ_b, σ_sh, σ_a).
    pub q: [f64; 3],
    /// Actuation command, rad.
    pub phi_rad: [f64; 2],
    /// Active axis.
    pub axis: Axis,
    /// Button normal force, N (ADL; 0 otherwise).
    pub force_n: f64,
    /// The button sprays (ADL).
    pub spraying: bool,
}

/// The decimated trace of a run and its events.
#[derive(Debug, Clone, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Trace {
    /// Samples.
    pub samples: Vec<TraceSample>,
    /// Step start times (task-relative), s.
    pub step_starts_secs: Vec<f64>,
    /// Axis switches by jaw clench (task-relative), s.
    pub axis_switches_secs: Vec<f64>,
    /// Impedance preset switches (task-relative time, s; preset name; by jaw clench).
    #[cfg_attr(feature = "serde", serde(default))]
    pub preset_changes: Vec<(f64, String, bool)>,
}

/// Cross-validated accuracies of the decoder trained on the simulated calibration.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct CalibrationSummary {
    /// Imagery-vs-rest trial-wise CV balanced accuracy over windows.
    pub imagery_cv_balanced_accuracy: f64,
    /// Jaw trial-wise CV balanced accuracy over windows.
    pub jaw_cv_balanced_accuracy: f64,
    /// Virtual time the calibration took, s.
    pub duration_secs: f64,
}

impl CalibrationSummary {
    /// The trial-wise CV balanced accuracies over windows of `report` (NaN for a classifier
    /// that was not trained).
    pub fn of(report: &crate::decode::TrainingReport, duration_secs: f64) -> Self {
        let cv = |r: &Option<crate::decode::ClassifierReport>| {
            r.as_ref().map_or(f64::NAN, |r| {
                r.trialwise_cv.window_metrics.balanced_accuracy
            })
        };
        Self {
            imagery_cv_balanced_accuracy: cv(&report.imagery),
            jaw_cv_balanced_accuracy: cv(&report.jaw),
            duration_secs,
        }
    }
}

/// The result of a run.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct RunResult {
    /// `setpoint`, `privileged` or `adl`.
    pub task: String,
    /// Participant seed.
    pub seed: u64,
    /// Participant level.
    pub participant: ParticipantLevel,
    /// Task length, s.
    pub task_secs: f64,
    /// Setpoint metrics.
    pub setpoint: Option<SetpointReport>,
    /// ADL metrics.
    pub adl: Option<AdlReport>,
    /// Decoder calibration (signal level; real-EEG level: the training runs' CV).
    pub calibration: Option<CalibrationSummary>,
    /// Real-EEG level: the decoded labels during the task scored against the EEG played.
    pub online: Option<OnlineAccuracy>,
    /// Real-EEG level: how much EEG of each class was available and played.
    pub eeg_play: Option<PlayStats>,
    /// Axis switches by jaw clench during the task.
    pub axis_switches: usize,
    /// Engine counters at the end.
    pub counters: Counters,
    /// Trace.
    pub trace: Trace,
}

/// Why a run failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RunError {
    /// The Engine could not be built.
    #[error("engine: {0}")]
    Engine(#[from] EngineBuildError),
    /// The simulator failed.
    #[error("simulator: {0}")]
    Sim(#[from] SimError),
    /// The button settings are invalid.
    #[error("button: {0}")]
    Button(#[from] AdlError),
    /// The decoder could not be trained on the simulated calibration.
    #[error("decoder training: {0}")]
    Training(String),
    /// The Engine refused a command of the driver.
    #[error("engine refused {what}: {message}")]
    Refused {
        /// Which command.
        what: &'static str,
        /// Why.
        message: String,
    },
    /// A setting is out of range.
    #[error("{0}")]
    Invalid(String),
}
