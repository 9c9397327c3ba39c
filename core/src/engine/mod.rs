//! The Engine: the whole brain-to-servo pipeline as one deterministic state machine.
//!
//! Timestamped [`Event`]s go in — an EEG chunk, external classifier labels, a configuration or
//! pose measurement, the present actuation, a control tick, an operator [`Command`], a device
//! fault — and [`Output`]s come out: the actuation command, "make safe" requests, decoded
//! labels and [`Marker`]s. [`Engine::snapshot`] returns everything the projection view and the
//! dashboard draw. The Engine performs no I/O and reads no clock: time comes with the events, so
//! the live server, replay and the offline simulator drive the same code and get the same
//! numbers.
//!
//! Inside one call a label moves the attractor; the next [`Event::Tick`] turns the attractor
//! into an actuation command ([`Engine::control_step_due`] tells a driver that may run that tick
//! at once rather than at the next period). Latency is measured per label from the last EEG
//! sample of its window to the moment the first actuation command that reflects it was written
//! to the robot, which the driver reports with [`Event::ActuationWritten`] (the servo bus write
//! has left, or the simulated plant took the command over).
//!
//! **Invariants:**
//! - An event the Engine rejects (out-of-order or duplicate timestamps, NaN samples, a pose that
//!   fails IK, an unknown label code, an invalid setting) returns an [`EngineError`], is counted
//!   and kept as the last rejection in the snapshot, and changes nothing else: in particular the
//!   attractor never moves on rejected data.
//! - The control tick allocates nothing; a controller failure holds the previous command.
//! - While e-stopped or faulted no actuation command is emitted; [`Output::MakeSafe`] is emitted
//!   once on entering that mode.
//! - An impedance preset switch ([`Command::SelectPreset`], a sustained jaw clench) is refused
//!   while stopped or locked; accepted, it moves the gains from the next tick at
//!   [`EngineConfig::stiffness_rate_n_per_m_per_s`] through SPD matrices.
//!
//! **Files:** the vocabulary — `config` (set-up), `event` (what goes in), `output` (what comes
//! out), `snapshot` (what the pages draw), `protocol` (the protocols and their life cycle) — and
//! the machine: this file (state, construction, dispatch), `input` (measurements, EEG, labels,
//! holds), `control` (the tick, gains, actuation, safe modes), `command` (operator commands).

mod command;
mod config;
mod control;
mod event;
mod input;
pub mod latency;
mod output;
mod protocol;
mod snapshot;

use nalgebra::Vector2;

use crate::bmi::{
    AttractorPlanner, Axis, ImageryClass, LabelPair, NoMotion, PlannerConfig, PlannerPatch,
    SustainedClench, SustainedClenchConfig,
};
use crate::control::presets::DEFAULT_STIFFNESS_RATE_N_PER_M_PER_S;
use crate::control::{
    ContactConfig, ContactEstimate, ContactEstimator, ControlError, ControlInput, ControlOutput,
    ControllerConfig, GainTransition, ImpedanceController, ImpedanceGains, LmStop, PresetBank,
};
use crate::decode::Classifier;
use crate::decode::{Class, DecodedWindow, StreamingDecoder, TrainedDecoder};
use crate::dsp::Frame;
use crate::experiment::graz::{GrazConfig, GrazEvent, GrazRun, GrazSchedule};
use crate::experiment::setpoint::{SetpointReport, SetpointRun, SetpointStep};
use crate::model::{HsaModel, HsaParams, ModelNumerics, Pose, Vec2, Vec3};
use crate::quality::{ChannelQuality, QualityConfig, SignalQuality};
use crate::sim::workspace::Workspace;

pub use config::*;
pub use event::*;
pub use latency::{LatencyHistogram, LatencySummary};
pub use output::*;
pub use protocol::Protocol;
pub use snapshot::*;

#[derive(Debug, Clone, Copy)]
struct Measurement {
    q: Vec3,
    q_dot: Vec3,
    pose: Pose,
    pose_dot: Vec3,
}

#[derive(Debug, Clone)]
enum Running {
    Free,
    Calibration(GrazRun),
    Setpoint {
        run: SetpointRun,
        privileged: bool,
    },
    Adl {
        restore: ImpedanceGains,
        until_secs: f64,
    },
}

#[derive(Debug, Clone)]
struct ActiveProtocol {
    spec_name: &'static str,
    started_secs: f64,
    running: Running,
    last_graz: Option<GrazEvent>,
    last_step: Option<usize>,
}

/// Labels waiting for the tick that reflects them: (window end if known, arrival).
const PENDING: usize = 256;

/// The Engine. See the module docs.
#[derive(Debug, Clone)]
pub struct Engine {
    config: EngineConfig,
    kinematics: HsaModel,
    controller: ImpedanceController,
    base_gains: ImpedanceGains,
    planner: AttractorPlanner,
    workspace: Workspace,
    decoder: Option<StreamingDecoder>,
    decoder_model: Option<Box<TrainedDecoder>>,
    windows: Vec<DecodedWindow>,
    quality: SignalQuality,
    protocol: Option<ActiveProtocol>,
    mode: Mode,
    holds: Holds,
    goal_m: Option<[f64; 2]>,
    keyboard: bool,
    measurement: Option<Measurement>,
    phi_present: Option<[f64; 2]>,
    phi_cmd: Vec2,
    phi_unsat: Vec2,
    /// Integral action's shift of the attractor, m ([`IntegralConfig`]).
    integral_m: Vec2,
    control: Option<ControlSummary>,
    last_t: f64,
    last_tick_t: Option<f64>,
    last_eeg_arrival_t: Option<f64>,
    last_sample_t: Option<f64>,
    last_label_t: Option<f64>,
    last_pose_t: Option<f64>,
    eeg_period_secs: f64,
    /// Labels that moved the attractor, waiting for a control tick: (window end, arrival).
    pending: [(f64, f64); PENDING],
    pending_len: usize,
    /// Labels whose command was emitted, waiting for its write: (window end, tick time).
    in_flight: [(f64, f64); PENDING],
    in_flight_len: usize,
    lat_e2e: LatencyHistogram,
    lat_acq: LatencyHistogram,
    lat_tick: LatencyHistogram,
    lat_servo: LatencyHistogram,
    imagery: Option<LastLabel>,
    jaw: Option<LastLabel>,
    last_no_motion: Option<NoMotion>,
    counters: Counters,
    last_rejection: Option<(f64, String)>,
    last_control_error: Option<(f64, ControlError)>,
    finished_setpoint: Option<SetpointReport>,
    safe_emitted: bool,
    presets: PresetBank,
    transition: Option<GainTransition>,
    sustained: SustainedClench,
    contact: ContactEstimator,
}

/// Errors building an [`Engine`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EngineBuildError {
    /// The robot model or controller rejected its settings.
    #[error("controller: {0}")]
    Control(#[from] ControlError),
    /// The model rejected its parameters.
    #[error("model: {0}")]
    Model(#[from] crate::model::ModelError),
    /// The workspace could not be computed.
    #[error("workspace: {0}")]
    Workspace(#[from] crate::sim::SimError),
    /// The planner settings are out of range.
    #[error("planner: {0}")]
    Planner(#[from] crate::bmi::PlannerError),
    /// The signal-quality monitor could not be built.
    #[error("signal quality: {0}")]
    Quality(#[from] crate::quality::QualityError),
    /// Another setting is out of range.
    #[error("{0}")]
    Invalid(String),
}

/// The contact-aware orientation re-aims the stiff axis when the estimated normal is this far
/// from it, rad (3°).
const ORIENT_DEADBAND_RAD: f64 = 0.05;

/// Samples of each workspace boundary sweep (the original used 101).
pub const WORKSPACE_SWEEP_SAMPLES: usize = 101;

impl Engine {
    /// Builds an Engine.
    ///
    /// # Errors
    /// [`EngineBuildError`] naming the part whose settings are invalid.
    pub fn new(config: EngineConfig) -> Result<Self, EngineBuildError> {
        let finite_pos = |v: f64| v.is_finite() && v > 0.0;
        for (name, v) in [
            ("control_rate_hz", config.control_rate_hz),
            ("label_timeout_secs", config.label_timeout_secs),
            ("eeg_timeout_secs", config.eeg_timeout_secs),
            ("pose_timeout_secs", config.pose_timeout_secs),
            ("label_max_age_secs", config.label_max_age_secs),
            ("success_radius_m", config.success_radius_m),
        ] {
            if !finite_pos(v) {
                return Err(EngineBuildError::Invalid(format!(
                    "{name} must be positive and finite, got {v}"
                )));
            }
        }
        let kinematics = HsaModel::new(config.params.clone(), ModelNumerics::EXACT)?;
        let controller =
            ImpedanceController::new(config.params.clone(), config.gains, config.controller)?;
        let workspace = match config.workspace {
            WorkspaceSource::ActuationSweeps => {
                Workspace::from_actuation_sweeps(&config.params, WORKSPACE_SWEEP_SAMPLES)?
            }
            WorkspaceSource::Polynomial => Workspace::polynomial_fpu_with_end_effector(100),
        };
        let mut planner = AttractorPlanner::new(config.planner)?;
        let start = Vector2::from(config.planner.start_m);
        planner.set_attractor(start, |p| workspace.clamp(&p));
        let quality = SignalQuality::new(config.quality)?;
        let i = config.integral;
        if !(i.gain_per_s.is_finite() && i.gain_per_s >= 0.0 && finite_pos(i.max_offset_m)) {
            return Err(EngineBuildError::Invalid(format!(
                "integral: gain_per_s must be finite and ≥ 0 and max_offset_m positive, got {} and {}",
                i.gain_per_s, i.max_offset_m
            )));
        }
        if !finite_pos(config.stiffness_rate_n_per_m_per_s) {
            return Err(EngineBuildError::Invalid(format!(
                "stiffness_rate_n_per_m_per_s must be positive and finite, got {}",
                config.stiffness_rate_n_per_m_per_s
            )));
        }
        config
            .sustained_clench
            .validate()
            .map_err(EngineBuildError::Invalid)?;
        config
            .contact
            .validate()
            .map_err(EngineBuildError::Invalid)?;
        let mut presets = config.presets.clone();
        presets.set_active(presets.matching(&config.gains));
        Ok(Self {
            kinematics,
            controller,
            base_gains: config.gains,
            planner,
            workspace,
            decoder: None,
            decoder_model: None,
            windows: Vec::with_capacity(64),
            quality,
            protocol: None,
            mode: Mode::WaitingForRobot,
            holds: Holds::default(),
            goal_m: None,
            keyboard: false,
            measurement: None,
            phi_present: None,
            phi_cmd: Vec2::zeros(),
            phi_unsat: Vec2::zeros(),
            integral_m: Vec2::zeros(),
            control: None,
            last_t: f64::NEG_INFINITY,
            last_tick_t: None,
            last_eeg_arrival_t: None,
            last_sample_t: None,
            last_label_t: None,
            last_pose_t: None,
            eeg_period_secs: 1.0 / config.quality.fs_hz,
            pending: [(0.0, 0.0); PENDING],
            pending_len: 0,
            in_flight: [(0.0, 0.0); PENDING],
            in_flight_len: 0,
            lat_e2e: LatencyHistogram::new(),
            lat_acq: LatencyHistogram::new(),
            lat_tick: LatencyHistogram::new(),
            lat_servo: LatencyHistogram::new(),
            imagery: None,
            jaw: None,
            last_no_motion: None,
            counters: Counters::default(),
            last_rejection: None,
            last_control_error: None,
            finished_setpoint: None,
            safe_emitted: false,
            presets,
            transition: None,
            sustained: SustainedClench::new(config.sustained_clench),
            contact: ContactEstimator::new(config.contact),
            config,
        })
    }

    /// The impedance presets (with the active one and the lock).
    pub fn presets(&self) -> &PresetBank {
        &self.presets
    }

    /// The active preset's name, if the gains in force are (moving to) a preset's.
    pub fn active_preset(&self) -> Option<&str> {
        self.presets.active_name()
    }

    /// The settings the Engine was built with.
    pub fn config(&self) -> &EngineConfig {
        &self.config
    }

    /// The exact kinematic model (for drawing the robot).
    pub fn model(&self) -> &HsaModel {
        &self.kinematics
    }

    /// The workspace polygon in use.
    pub fn workspace(&self) -> &Workspace {
        &self.workspace
    }

    /// Planner settings in force.
    pub fn planner_config(&self) -> PlannerConfig {
        *self.planner.config()
    }

    /// Impedance gains in force.
    pub fn gains(&self) -> ImpedanceGains {
        *self.controller.gains()
    }

    /// Whether the robot must be safe now (e-stopped, faulted, or safe after pose loss).
    pub fn robot_safe(&self) -> bool {
        matches!(
            self.mode,
            Mode::EStopped | Mode::Faulted { .. } | Mode::PoseLost { safe: true }
        )
    }

    /// The decoder model in use, if any.
    pub fn decoder_model(&self) -> Option<&TrainedDecoder> {
        self.decoder_model.as_deref()
    }

    /// Whether a protocol is running.
    pub fn protocol_running(&self) -> bool {
        self.protocol.is_some()
    }

    /// Handles one event at `t_secs`, appending outputs to `out`.
    ///
    /// # Errors
    /// [`EngineError`] if the event is rejected; it is counted and recorded in the snapshot, and
    /// nothing else changes.
    pub fn handle(
        &mut self,
        t_secs: f64,
        event: Event<'_>,
        out: &mut Vec<Output>,
    ) -> Result<(), EngineError> {
        let result = self.dispatch(t_secs, event, out);
        if let Err(e) = &result {
            self.counters.rejected += 1;
            self.last_rejection = Some((t_secs, e.to_string()));
        }
        result
    }

    fn dispatch(
        &mut self,
        t: f64,
        event: Event<'_>,
        out: &mut Vec<Output>,
    ) -> Result<(), EngineError> {
        if !t.is_finite() || t < self.last_t {
            return Err(EngineError::OutOfOrder {
                what: event.kind(),
                t_secs: t,
                last_secs: self.last_t,
            });
        }
        match event {
            Event::Eeg {
                t_first_sample_secs,
                samples,
            } => self.on_eeg(t, t_first_sample_secs, samples, out)?,
            Event::Labels {
                pair,
                t_window_end_secs,
            } => {
                check_pair(&pair)?;
                if t_window_end_secs.is_some_and(|w| !w.is_finite()) {
                    return Err(EngineError::NonFinite {
                        what: "label window end",
                    });
                }
                self.last_t = t;
                self.on_labels(t, pair, t_window_end_secs, LabelSource::External, out);
            }
            Event::Configuration { q, q_dot } => {
                let q = Vec3::from(q);
                let q_dot = Vec3::from(q_dot);
                if !q.iter().chain(q_dot.iter()).all(|v| v.is_finite()) {
                    return Err(EngineError::NonFinite {
                        what: "configuration",
                    });
                }
                self.check_stream(t, self.last_pose_t, "configuration")?;
                let pose = self.kinematics.fk_ee(&q);
                let pose_dot = self.kinematics.ee_velocity(&q, &q_dot);
                self.accept_measurement(t, q, q_dot, pose, pose_dot, out);
            }
            Event::Pose { pose, velocity } => {
                self.check_stream(t, self.last_pose_t, "pose")?;
                let q = self
                    .kinematics
                    .ik_ee(&pose)
                    .map_err(|e| EngineError::Ik(e.to_string()))?;
                let pose_dot = match velocity {
                    Some(v) if v.iter().all(|x| x.is_finite()) => Vec3::from(v),
                    Some(_) => {
                        return Err(EngineError::NonFinite {
                            what: "pose velocity",
                        });
                    }
                    None => Vec3::zeros(),
                };
                let j = self.kinematics.jacobian(&q);
                let q_dot = j
                    .try_inverse()
                    .map(|ji| ji * pose_dot)
                    .ok_or_else(|| EngineError::Ik("singular Jacobian at this pose".into()))?;
                if !q.iter().chain(q_dot.iter()).all(|v| v.is_finite()) {
                    return Err(EngineError::Ik("configuration not finite".into()));
                }
                self.accept_measurement(t, q, q_dot, pose, pose_dot, out);
            }
            Event::PresentActuation { phi_rad } => {
                if !phi_rad.iter().all(|v| v.is_finite()) {
                    return Err(EngineError::NonFinite {
                        what: "present actuation",
                    });
                }
                self.last_t = t;
                self.phi_present = Some(phi_rad);
            }
            Event::Tick => {
                if self.last_tick_t.is_some_and(|last| t <= last) {
                    return Err(EngineError::OutOfOrder {
                        what: "tick",
                        t_secs: t,
                        last_secs: self.last_tick_t.unwrap_or(t),
                    });
                }
                self.last_t = t;
                self.tick(t, out);
            }
            Event::ActuationWritten {
                t_command_secs,
                t_written_secs,
            } => {
                if !(t_command_secs.is_finite() && t_written_secs.is_finite()) {
                    return Err(EngineError::NonFinite {
                        what: "actuation write time",
                    });
                }
                if t_written_secs < t_command_secs || t_written_secs > t {
                    return Err(EngineError::Invalid(format!(
                        "actuation written at {t_written_secs} s: not within its command's \
                         time {t_command_secs} s and the event's {t} s"
                    )));
                }
                self.last_t = t;
                self.on_written(t_command_secs, t_written_secs);
            }
            Event::Command(cmd) => {
                self.command(t, cmd, out)?;
                self.last_t = t;
            }
            Event::Fault { source, message } => {
                self.last_t = t;
                self.enter_safe(
                    t,
                    Mode::Faulted {
                        source,
                        message: message.clone(),
                    },
                    SafeReason::Fault {
                        source,
                        message: message.clone(),
                    },
                    out,
                );
                out.push(Output::Marker(Marker {
                    t_secs: t,
                    kind: MarkerKind::Fault { source, message },
                }));
            }
        }
        Ok(())
    }
}

fn marker(t: f64, kind: MarkerKind) -> Output {
    Output::Marker(Marker { t_secs: t, kind })
}

fn check_pair(pair: &LabelPair) -> Result<(), EngineError> {
    for p in [pair.imagery_probability, pair.jaw_probability]
        .into_iter()
        .flatten()
    {
        if !(p.is_finite() && (0.0..=1.0).contains(&p)) {
            return Err(EngineError::Invalid(format!(
                "label probability {p} is not in [0, 1]"
            )));
        }
    }
    Ok(())
}
