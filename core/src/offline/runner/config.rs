//! What a run is: the task, the calibration, the configuration.

use super::*;

/// The ADL push-button task.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct AdlTask {
    /// The button.
    pub button: ButtonConfig,
    /// Impedance gains during the task.
    pub gains: ImpedanceGains,
    /// How far past the nozzle's hard stop the goal shown to the participant lies, m.
    pub press_depth_m: f64,
    /// Time limit, s.
    pub duration_secs: f64,
    /// The participant chooses the stiffness among the Engine's presets with sustained jaw
    /// clenches (then `gains` is only the misalignment sweep's, and the task starts with the
    /// policy's `start` preset); `None`: `gains` throughout.
    #[cfg_attr(feature = "serde", serde(default))]
    pub presets: Option<Box<PresetPolicy>>,
}

impl Default for AdlTask {
    fn default() -> Self {
        Self {
            button: ButtonConfig::default(),
            gains: ImpedanceGains::paper_adl(),
            press_depth_m: crate::experiment::adl::DEFAULT_PRESS_DEPTH_M,
            duration_secs: 120.0,
            presets: None,
        }
    }
}

impl AdlTask {
    /// The Engine protocol of this task: the goal `press_depth_m` past the button's hard stop,
    /// the task's gains and time limit.
    pub fn protocol(&self) -> Protocol {
        Protocol::Adl {
            target_m: self.button.goal_m(self.press_depth_m),
            gains: self.gains,
            duration_secs: self.duration_secs,
        }
    }
}

/// What to run.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(tag = "kind", rename_all = "snake_case"))]
pub enum Task {
    /// Setpoint regulation (`privileged`: the controller tracks the setpoint, no BMI).
    Setpoint {
        /// The sequence.
        steps: Vec<SetpointStep>,
        /// Privileged baseline.
        privileged: bool,
    },
    /// The ADL push-button task.
    Adl(AdlTask),
}

impl Task {
    /// Short name for reports.
    pub fn name(&self) -> &'static str {
        match self {
            Task::Setpoint {
                privileged: false, ..
            } => "setpoint",
            Task::Setpoint {
                privileged: true, ..
            } => "privileged",
            Task::Adl(_) => "adl",
        }
    }

    /// Length of the task, s.
    pub fn duration_secs(&self) -> f64 {
        match self {
            Task::Setpoint { steps, .. } => steps.iter().map(|s| s.duration_secs).sum(),
            Task::Adl(a) => a.duration_secs,
        }
    }
}

/// The calibration a signal-level participant goes through before the task.
#[derive(Debug, Clone, PartialEq)]
pub struct CalibrationPlan {
    /// Imagery-vs-rest Graz trials per class.
    pub imagery_trials_per_class: usize,
    /// Jaw-clench-vs-relax trials per class.
    pub jaw_trials_per_class: usize,
    /// Decoder settings.
    pub decoder: DecoderConfig,
    /// Seed of the trial orders.
    pub seed: u64,
}

impl Default for CalibrationPlan {
    /// 20 imagery and 10 jaw trials per class (the paper recorded 50; fewer keep runs short).
    fn default() -> Self {
        Self {
            imagery_trials_per_class: 20,
            jaw_trials_per_class: 10,
            // The paper's pipeline: the simulated participant's EEG is the paper's model.
            decoder: DecoderConfig {
                pipeline: crate::decode::PipelineChoice::Paper,
                ..DecoderConfig::paper()
            },
            seed: 1,
        }
    }
}

/// Everything a run needs.
#[derive(Debug, Clone, PartialEq)]
pub struct RunConfig {
    /// The Engine (planner options, gains, success radius, …).
    pub engine: EngineConfig,
    /// The plant and the participant, with the seed.
    pub world: WorldConfig,
    /// The task.
    pub task: Task,
    /// Calibration before the task (signal level only).
    pub calibration: CalibrationPlan,
    /// Time at the start attractor before the task starts, s.
    pub settle_secs: f64,
    /// Keep every n-th control tick in the trace (0 = no trace).
    pub trace_every_ticks: usize,
    /// A decoder trained before the run (the real-EEG participant: on the person's training
    /// runs), loaded instead of a simulated calibration.
    pub trained: Option<std::sync::Arc<PretrainedDecoder>>,
}

/// A decoder trained outside the run and its calibration figures.
#[derive(Debug, Clone, PartialEq)]
pub struct PretrainedDecoder {
    /// The decoder.
    pub decoder: TrainedDecoder,
    /// Its cross-validated accuracies (`duration_secs` = 0: no time passes in the run).
    pub summary: CalibrationSummary,
}

impl PretrainedDecoder {
    /// The decoder and the summary of its training report.
    pub fn new(decoder: TrainedDecoder, report: &crate::decode::TrainingReport) -> Self {
        Self {
            decoder,
            summary: CalibrationSummary::of(report, 0.0),
        }
    }
}

impl RunConfig {
    /// A run of `task` with default Engine and world settings, seed `seed`, participant `level`
    /// (the privileged baseline always runs without one).
    pub fn new(task: Task, level: ParticipantLevel, seed: u64) -> Self {
        let level = match task {
            Task::Setpoint {
                privileged: true, ..
            } => ParticipantLevel::None,
            _ => level,
        };
        Self {
            engine: EngineConfig::default(),
            world: WorldConfig {
                level,
                seed,
                ..WorldConfig::default()
            },
            task,
            calibration: CalibrationPlan::default(),
            settle_secs: 2.0,
            trace_every_ticks: 5,
            trained: None,
        }
    }
}
