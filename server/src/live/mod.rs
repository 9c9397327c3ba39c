//! The real-time driver: runs the Engine at the control rate on its own named thread, feeding it
//! the simulated world on the wall clock (optionally sped up), starting and stopping sessions and
//! sending everything to the session recorder.
//!
//! Why a thread and not a tokio task: the control tick must not share a scheduler with HTTP and
//! WebSocket work, or twenty browser tabs would show up as tick jitter. With `[server] realtime`
//! the thread runs SCHED_FIFO with locked memory when the process may ([`crate::realtime`]; the
//! HTTP, WebSocket, recorder and device threads keep normal priority). It sleeps to absolute
//! deadlines (`clock_nanosleep(TIMER_ABSTIME)`); a tick that is late by more than a period skips
//! the missed ticks (counted and shown, never bursted).
//!
//! Between ticks (real time, `control.step_on_label`) the thread also wakes for inputs — a
//! device report (it waits on the device queue), the simulated participant's next EEG sample or
//! label, the replayed recording's next sample — and hands them to the Engine at once. When a
//! label moves the attractor ([`Engine::control_step_due`]) a control step runs right then,
//! never two such commands closer than `control.min_step_interval_ms` (the servo bus's cycle),
//! so a label does not wait up to a whole period for its command. Latency runs to the command
//! written: the plant hand-off in simulation, the bus write's report from the servo thread. Sped up (`clock_speed` ≠ 1, simulated sources only) the clock is
//! virtual instead: one control period per tick, so an overloaded machine slows the simulation
//! down rather than stepping the plant over skipped ticks, and a tick counts as missed when its
//! computation took longer than a real-time period. Everything it publishes is latest-value
//! (`watch`) or lossy (`broadcast`), everything it receives is drained without waiting, and the
//! recorder sits behind a bounded queue, so no consumer can slow it down.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use softbci_core::decode::Classifier;
use softbci_core::decode::TrainedDecoder;
use softbci_core::dsp::Frame;
use softbci_core::engine::{
    Command, Engine, EngineConfig, EngineError, Event, LatencyHistogram, MarkerKind, Output,
    Protocol,
};
use softbci_core::experiment::adl::{ButtonConfig, ButtonTask};
use softbci_core::experiment::graz::GrazConfig;
use softbci_core::experiment::setpoint::{paper_sequence, random_sequence};
use softbci_core::model::Vec2;
use softbci_core::offline::runner::AdlTask;
use softbci_core::offline::world::{SimWorld, WorldConfig};
use tokio::sync::{broadcast, mpsc, oneshot, watch};
use tokio_util::sync::CancellationToken;

use crate::journal::Entry;
use crate::record::{self, Manifest, RecMsg, Recorder, SessionSpec};
use crate::wire::{
    self, LoopMsg, ServerMsg, SessionKind, SessionMsg, Setpoints, StartSessionRequest, StateFrame,
};

/// Why a session request was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SessionError {
    /// A session already runs.
    #[error("session {0} is running; stop it first")]
    Busy(String),
    /// No session runs.
    #[error("no session is running")]
    NoneRunning,
    /// A request value is invalid.
    #[error("{0}")]
    Invalid(String),
    /// The recording could not be opened.
    #[error("cannot open the recording: {0}")]
    Record(String),
}

/// A request to the control loop.
pub enum Request {
    /// The operator-set parameters in force (read after every command queued before it).
    Parameters {
        /// Where the answer goes.
        reply: oneshot::Sender<Box<softbci_core::engine::Parameters>>,
    },
    /// An operator command for the Engine; the reply says whether it was accepted.
    Engine {
        /// The command.
        command: Command,
        /// Where the result goes.
        reply: oneshot::Sender<Result<(), EngineError>>,
    },
    /// Start a session: its protocol and its recording.
    StartSession {
        /// What to start.
        request: StartSessionRequest,
        /// The participant and study step it records (a step of a study), for the manifest.
        study: Option<(String, record::StudyRef)>,
        /// The session's manifest as started.
        reply: oneshot::Sender<Result<Manifest, SessionError>>,
    },
    /// Stop the running session.
    StopSession {
        /// The final manifest.
        reply: oneshot::Sender<Result<Manifest, SessionError>>,
    },
    /// Use a decoder from now on (records where it came from).
    LoadDecoder {
        /// The model.
        model: Box<TrainedDecoder>,
        /// Where it came from (`demo`, a training id).
        source: String,
        /// OpenViBE-compatible CV accuracies (imagery, jaw), for display.
        cv: (Option<f64>, Option<f64>),
        /// Accepted or refused.
        reply: oneshot::Sender<Result<(), EngineError>>,
    },
    /// The decoder in use.
    Model {
        /// Its description, if any.
        reply: oneshot::Sender<Option<wire::ModelInfo>>,
    },
}

impl std::fmt::Debug for Request {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Request::Parameters { .. } => f.write_str("Request::Parameters"),
            Request::Engine { command, .. } => write!(f, "Request::Engine({command:?})"),
            Request::StartSession { request, .. } => {
                write!(f, "Request::StartSession({request:?})")
            }
            Request::StopSession { .. } => f.write_str("Request::StopSession"),
            Request::LoadDecoder { source, .. } => write!(f, "Request::LoadDecoder({source})"),
            Request::Model { .. } => f.write_str("Request::Model"),
        }
    }
}

/// Settings of the live driver.
#[derive(Debug, Clone)]
pub struct LiveConfig {
    /// The Engine.
    pub engine: EngineConfig,
    /// The simulated robot and participant.
    pub world: WorldConfig,
    /// Snapshot rate to the browsers, Hz.
    pub snapshot_hz: f64,
    /// Session started when the loop starts.
    pub autostart: Option<StartSessionRequest>,
    /// View settings sent with the scene.
    pub view: wire::ViewSettings,
    /// A decoder to load at start, and where it came from.
    pub decoder: Option<(TrainedDecoder, String)>,
    /// Engine clock speed relative to the wall clock (1 = real time).
    pub clock_speed: f64,
    /// Recordings folder.
    pub recordings: PathBuf,
    /// Record sessions.
    pub record: bool,
    /// Effective configuration stored in each session manifest (no token).
    pub settings_json: serde_json::Value,
    /// Devices (servos, mocap, EEG and label streams).
    pub sources: crate::sources::Sources,
    /// Graz calibration timings and default trials per class (`[calibration]`).
    pub calibration: GrazConfig,
    /// In free control with the simulated participant and no goal from the operator, show a new
    /// random goal every this many seconds (0 = never) so a demo console has something to do.
    pub demo_goal_secs: f64,
    /// Real-time scheduling of the loop thread (`[server] realtime`, …).
    pub realtime: crate::realtime::RealtimeConfig,
    /// Run a control step as soon as a label moves the attractor, at most one per this many
    /// seconds (None: only every control period). Real time only.
    pub step_on_label_secs: Option<f64>,
}

/// Handles to a running control loop.
#[derive(Debug, Clone)]
pub struct LiveHandle {
    /// Requests into the loop (bounded).
    pub requests: mpsc::Sender<Request>,
    /// The latest state.
    pub state: watch::Receiver<Arc<StateFrame>>,
    /// The latest state as a serialized `snapshot` message (serialized once for every client).
    pub frames: watch::Receiver<Arc<str>>,
    /// Markers as serialized `marker` messages.
    pub markers: broadcast::Sender<Arc<str>>,
    /// The serialized `scene` message.
    pub scene_json: Arc<str>,
    /// The scene.
    pub scene: Arc<wire::Scene>,
    /// Engine clock origin: engine time t = instant − origin, in seconds, at `clock_speed` 1
    /// (otherwise the clock is virtual: one control period per tick, paced at `clock_speed`).
    pub origin: Instant,
    /// Engine clock speed.
    pub clock_speed: f64,
    /// Recordings folder.
    pub recordings: PathBuf,
}

/// Why the loop could not start.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    /// The Engine rejected its settings.
    #[error("engine: {0}")]
    Engine(#[from] softbci_core::engine::EngineBuildError),
    /// The simulated world rejected its settings.
    #[error("simulator: {0}")]
    Sim(#[from] softbci_core::sim::SimError),
    /// A start-up command was rejected.
    #[error("start-up: {0}")]
    Autostart(EngineError),
    /// The autostart session could not start.
    #[error("autostart session: {0}")]
    Session(#[from] SessionError),
    /// A setting is out of range.
    #[error("{0}")]
    Invalid(String),
    /// A device could not start.
    #[error("{0}")]
    Device(#[from] crate::sources::SourceError),
    /// The thread could not be spawned.
    #[error("spawning the control thread: {0}")]
    Spawn(#[from] std::io::Error),
}

/// Capacity of the request queue (operator commands are rare; 64 is generous).
const REQUEST_QUEUE: usize = 64;
/// Capacity of the marker broadcast (a slow WebSocket client skips markers beyond this).
const MARKER_QUEUE: usize = 1024;
/// State snapshots written to `events.jsonl`, Hz.
const RECORD_SNAPSHOT_HZ: f64 = 10.0;

/// Builds the scene message for an Engine.
pub fn scene(engine: &Engine, snapshot_hz: f64, view: &wire::ViewSettings) -> wire::Scene {
    let p = engine.config().params.clone();
    wire::Scene {
        units: "m".into(),
        workspace_m: engine.workspace().polygon().to_vec(),
        workspace_polynomial_m:
            softbci_core::sim::workspace::Workspace::polynomial_fpu_with_end_effector(100)
                .polygon()
                .to_vec(),
        robot: wire::RobotGeometry {
            lpc_m: p.lpc_m,
            l_m: p.l_m,
            ldc_m: p.ldc_m,
            rod_radius_m: p.rout_m[0],
            platform_size_m: [p.pcudim_m[0], p.pcudim_m[1]],
            phi_max_rad: p.phi_max_rad[0],
        },
        view: view.clone(),
        control_rate_hz: engine.config().control_rate_hz,
        snapshot_rate_hz: snapshot_hz,
        version: env!("CARGO_PKG_VERSION").into(),
    }
}

fn to_json(msg: &ServerMsg) -> Arc<str> {
    match serde_json::to_string(msg) {
        Ok(s) => Arc::from(s),
        Err(e) => {
            // The wire types contain only plain data; this cannot fail short of a bug.
            tracing::error!(error = %e, "cannot serialize a server message");
            Arc::from("{}")
        }
    }
}

/// Starts the control loop on a named thread. It stops when `shutdown` is cancelled.
///
/// # Errors
/// [`LiveError`] if a setting is invalid or the thread cannot start.
pub fn spawn(
    config: LiveConfig,
    shutdown: CancellationToken,
) -> Result<(LiveHandle, std::thread::JoinHandle<()>), LiveError> {
    if !(config.snapshot_hz.is_finite() && config.snapshot_hz > 0.0) {
        return Err(LiveError::Invalid(format!(
            "snapshot rate must be positive, got {} Hz",
            config.snapshot_hz
        )));
    }
    if !(config.clock_speed.is_finite() && (0.01..=100.0).contains(&config.clock_speed)) {
        return Err(LiveError::Invalid(format!(
            "clock speed must be in [0.01, 100], got {}",
            config.clock_speed
        )));
    }
    if config.record {
        let n = record::mark_stale_sessions(&config.recordings);
        if n > 0 {
            tracing::warn!(
                sessions = n,
                "sessions left open by a previous run are marked incomplete"
            );
        }
    }
    let engine = Engine::new(config.engine.clone())?;
    let world = match config.sources.robot {
        crate::sources::RobotChoice::Sim => Some(SimWorld::new(config.world.clone())?),
        crate::sources::RobotChoice::Dynamixel(_)
        | crate::sources::RobotChoice::DynamixelOnPort(..) => None,
    };
    let origin = Instant::now();
    let mut devices = crate::sources::Devices::start(&config.sources, origin)?;
    if config.realtime.enabled {
        match devices.set_servo_realtime(config.realtime.priority) {
            Some(Ok(())) => tracing::info!(
                priority = config.realtime.priority,
                "servo thread: SCHED_FIFO"
            ),
            Some(Err(e)) => tracing::warn!("servo thread at normal priority: {e}"),
            None => {}
        }
        let input_priority = config.realtime.priority.saturating_sub(1).max(1);
        match devices.set_input_realtime(input_priority) {
            (0, _) => {}
            (n, None) => tracing::info!(
                priority = input_priority,
                threads = n,
                "input device threads: SCHED_FIFO"
            ),
            (n, Some(e)) => {
                tracing::warn!(threads = n, "input device threads at normal priority: {e}")
            }
        }
    }
    let outlets = match &config.sources.outlets {
        Some(o) => Some(crate::outlets::Publisher::open(
            o,
            origin,
            config.clock_speed,
        )?),
        None => None,
    };
    let scene = Arc::new(scene(&engine, config.snapshot_hz, &config.view));
    let scene_json = to_json(&ServerMsg::Scene((*scene).clone()));
    let first = Arc::new(StateFrame::from_snapshot(
        &engine.snapshot(),
        engine.model(),
        LoopMsg::default(),
        None,
    ));
    let (state_tx, state_rx) = watch::channel(first.clone());
    let (frames_tx, frames_rx) =
        watch::channel(to_json(&ServerMsg::Snapshot(Box::new((*first).clone()))));
    let (markers_tx, _) = broadcast::channel(MARKER_QUEUE);
    let (req_tx, req_rx) = mpsc::channel(REQUEST_QUEUE);
    let handle = LiveHandle {
        requests: req_tx,
        state: state_rx,
        frames: frames_rx,
        markers: markers_tx.clone(),
        scene_json,
        scene,
        origin,
        clock_speed: config.clock_speed,
        recordings: config.recordings.clone(),
    };
    let rate_hz = config.engine.control_rate_hz;
    let wall_period = Duration::try_from_secs_f64(1.0 / (rate_hz * config.clock_speed))
        .map_err(|e| LiveError::Invalid(format!("control rate {rate_hz} Hz: {e}")))?;
    let mut lp = ControlLoop {
        last_command_t: f64::NEG_INFINITY,
        engine,
        world,
        devices,
        outlets,
        requests: req_rx,
        state_tx,
        frames_tx,
        markers_tx,
        origin,
        clock_speed: config.clock_speed,
        period: wall_period,
        snapshot_period_secs: config.clock_speed / config.snapshot_hz,
        stats: LoopStats::new(rate_hz),
        out: Vec::with_capacity(256),
        eeg: Vec::with_capacity(64),
        session: None,
        model: None,
        config,
        last_record_snapshot: f64::NEG_INFINITY,
        pending_stop: None,
        demo_goal_next: 0.0,
        operator_goal: false,
        demo_rng: softbci_core::rng::Rng::seed_from_u64(0x5eed_0fd3),
    };
    let mut boot = Vec::new();
    if let Some((d, source)) = lp.config.decoder.clone() {
        lp.load_decoder(0.0, Box::new(d), source, (None, None), &mut boot)
            .map_err(LiveError::Autostart)?;
    }
    lp.publish_outputs(&boot);
    if let Some(req) = lp.config.autostart.clone() {
        lp.start_session(0.0, req, None)?;
    }
    let join = std::thread::Builder::new()
        .name("engine-loop".into())
        .spawn(move || lp.run(&shutdown))?;
    Ok((handle, join))
}

struct ControlLoop {
    engine: Engine,
    /// The simulated robot and participant (None with the real robot).
    world: Option<SimWorld>,
    devices: crate::sources::Devices,
    /// LSL outlets, if published.
    outlets: Option<crate::outlets::Publisher>,
    requests: mpsc::Receiver<Request>,
    state_tx: watch::Sender<Arc<StateFrame>>,
    frames_tx: watch::Sender<Arc<str>>,
    markers_tx: broadcast::Sender<Arc<str>>,
    origin: Instant,
    clock_speed: f64,
    period: Duration,
    snapshot_period_secs: f64,
    stats: LoopStats,
    out: Vec<Output>,
    eeg: Vec<(f64, Frame)>,
    session: Option<ActiveSession>,
    model: Option<wire::ModelInfo>,
    config: LiveConfig,
    last_record_snapshot: f64,
    /// A stop request waiting for this tick's outputs to be recorded.
    pending_stop: Option<oneshot::Sender<Result<Manifest, SessionError>>>,
    /// Demo goals: next change time, and whether the operator has taken over the goal.
    demo_goal_next: f64,
    operator_goal: bool,
    demo_rng: softbci_core::rng::Rng,
    /// Engine time of the last actuation command.
    last_command_t: f64,
}

mod pacer;
mod publish;
mod requests;
mod session;

use pacer::{LiveButton, LoopStats};
use session::ActiveSession;
