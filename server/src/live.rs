//! The real-time driver: runs the Engine at the control rate on its own named thread, feeding it
//! the simulated world (or, with hardware, the device threads' events) on the wall clock.
//!
//! Why a thread and not a tokio task: the control tick must not share a scheduler with HTTP and
//! WebSocket work, or twenty browser tabs would show up as tick jitter. The thread sleeps to
//! absolute deadlines; a tick that is late by more than a period skips the missed ticks (counted
//! and shown, never bursted). Everything it publishes is latest-value (`watch`) or lossy
//! (`broadcast`), and everything it receives is drained without waiting, so no consumer can slow
//! it down.

use std::sync::Arc;
use std::time::{Duration, Instant};

use softbci_core::engine::{
    Command, Engine, EngineConfig, EngineError, Event, LatencyHistogram, Output, Protocol,
};
use softbci_core::sim::world::{SimWorld, WorldConfig};
use tokio::sync::{broadcast, mpsc, oneshot, watch};
use tokio_util::sync::CancellationToken;

use crate::wire::{self, LoopMsg, ServerMsg, StateFrame};

/// Work run on the control thread between ticks, with the Engine, the current engine time and
/// the output buffer (outputs are published like the tick's).
pub type Job = Box<dyn FnOnce(&mut Engine, f64, &mut Vec<Output>) + Send>;

/// A request to the control loop.
pub enum Request {
    /// Run a job on the loop (read-modify-write of settings, queries).
    Job(Job),
    /// An operator command for the Engine; the reply says whether it was accepted.
    Engine {
        /// The command.
        command: Command,
        /// Where the result goes.
        reply: oneshot::Sender<Result<(), EngineError>>,
    },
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
    /// Protocol started when the loop starts.
    pub autostart: Option<Protocol>,
    /// View settings sent with the scene.
    pub view: wire::ViewSettings,
    /// A decoder to load at start.
    pub decoder: Option<softbci_core::decode::TrainedDecoder>,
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
    /// Engine clock origin: engine time t = (instant − origin) in seconds.
    pub origin: Instant,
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
    /// An autostart protocol was rejected.
    #[error("autostart: {0}")]
    Autostart(EngineError),
    /// A setting is out of range.
    #[error("{0}")]
    Invalid(String),
    /// The thread could not be spawned.
    #[error("spawning the control thread: {0}")]
    Spawn(#[from] std::io::Error),
}

impl std::fmt::Debug for Request {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Request::Job(_) => f.write_str("Request::Job"),
            Request::Engine { command, .. } => write!(f, "Request::Engine({command:?})"),
        }
    }
}

/// Capacity of the request queue (operator commands are rare; 64 is generous).
const REQUEST_QUEUE: usize = 64;
/// Capacity of the marker broadcast (a slow WebSocket client skips markers beyond this).
const MARKER_QUEUE: usize = 1024;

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
    let mut engine = Engine::new(config.engine.clone())?;
    let world = SimWorld::new(config.world.clone())?;
    let origin = Instant::now();
    let mut boot = Vec::new();
    if let Some(d) = config.decoder.clone() {
        engine
            .handle(
                0.0,
                Event::Command(Command::LoadDecoder(Box::new(d))),
                &mut boot,
            )
            .map_err(LiveError::Autostart)?;
    }
    if let Some(p) = config.autostart.clone() {
        engine
            .handle(0.0, Event::Command(Command::Start(p)), &mut boot)
            .map_err(LiveError::Autostart)?;
    }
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
    };
    let rate_hz = config.engine.control_rate_hz;
    let mut lp = ControlLoop {
        engine,
        world,
        requests: req_rx,
        state_tx,
        frames_tx,
        markers_tx,
        origin,
        period: Duration::try_from_secs_f64(1.0 / rate_hz)
            .map_err(|e| LiveError::Invalid(format!("control rate {rate_hz} Hz: {e}")))?,
        snapshot_period_secs: 1.0 / config.snapshot_hz,
        stats: LoopStats::new(rate_hz),
        out: Vec::with_capacity(256),
    };
    lp.publish_outputs(&boot);
    let join = std::thread::Builder::new()
        .name("engine-loop".into())
        .spawn(move || lp.run(&shutdown))?;
    Ok((handle, join))
}

struct LoopStats {
    rate_hz: f64,
    ticks: u64,
    missed: u64,
    jitter: LatencyHistogram,
    compute: LatencyHistogram,
}

impl LoopStats {
    fn new(rate_hz: f64) -> Self {
        Self {
            rate_hz,
            ticks: 0,
            missed: 0,
            jitter: LatencyHistogram::new(),
            compute: LatencyHistogram::new(),
        }
    }

    fn msg(&self) -> LoopMsg {
        let j = self.jitter.summary();
        LoopMsg {
            rate_hz: self.rate_hz,
            ticks: self.ticks,
            missed_ticks: self.missed,
            jitter_p99_ms: j.p99_secs * 1e3,
            jitter_max_ms: j.max_secs * 1e3,
            compute_p99_ms: self.compute.summary().p99_secs * 1e3,
            recorder_dropped: 0,
        }
    }
}

struct ControlLoop {
    engine: Engine,
    world: SimWorld,
    requests: mpsc::Receiver<Request>,
    state_tx: watch::Sender<Arc<StateFrame>>,
    frames_tx: watch::Sender<Arc<str>>,
    markers_tx: broadcast::Sender<Arc<str>>,
    origin: Instant,
    period: Duration,
    snapshot_period_secs: f64,
    stats: LoopStats,
    out: Vec<Output>,
}

impl ControlLoop {
    fn now_secs(&self) -> f64 {
        self.origin.elapsed().as_secs_f64()
    }

    fn run(&mut self, shutdown: &CancellationToken) {
        let mut deadline = Instant::now();
        let mut last_snapshot = f64::NEG_INFINITY;
        tracing::info!(rate_hz = self.stats.rate_hz, "control loop started");
        while !shutdown.is_cancelled() {
            let now = Instant::now();
            if now < deadline {
                std::thread::sleep(deadline - now);
            }
            let woke = Instant::now();
            let late = woke.saturating_duration_since(deadline);
            self.stats.jitter.record(late.as_secs_f64());
            // Skip (never burst) the ticks we slept through.
            let periods_late = (late.as_nanos() / self.period.as_nanos().max(1)) as u64;
            if periods_late > 0 {
                self.stats.missed += periods_late;
                deadline += self.period * periods_late as u32;
            }
            deadline += self.period;

            let t = self.now_secs();
            self.out.clear();
            self.drain_requests(t);
            if let Err(e) = self.world.step(&mut self.engine, t, &mut self.out, None) {
                tracing::error!(error = %e, "simulated robot failed; e-stopping");
                let _ = self
                    .engine
                    .handle(t, Event::Command(Command::EStop), &mut self.out);
            }
            self.stats.ticks += 1;
            self.stats.compute.record(woke.elapsed().as_secs_f64());
            let out = std::mem::take(&mut self.out);
            self.publish_outputs(&out);
            self.out = out;
            if t - last_snapshot >= self.snapshot_period_secs - 1e-4 {
                last_snapshot = t;
                self.publish_snapshot();
            }
        }
        tracing::info!(
            ticks = self.stats.ticks,
            missed = self.stats.missed,
            "control loop stopped"
        );
    }

    fn drain_requests(&mut self, t: f64) {
        while let Ok(req) = self.requests.try_recv() {
            match req {
                Request::Engine { command, reply } => {
                    let result = self
                        .engine
                        .handle(t, Event::Command(command), &mut self.out);
                    // The requester may have given up (client disconnected); nothing to do.
                    let _ = reply.send(result);
                }
                Request::Job(job) => job(&mut self.engine, t, &mut self.out),
            }
        }
    }

    fn publish_outputs(&self, outputs: &[Output]) {
        for o in outputs {
            if let Output::Marker(m) = o {
                let json = to_json(&ServerMsg::Marker(wire::MarkerMsg::from(m)));
                // No receivers is fine (no browser open).
                let _ = self.markers_tx.send(json);
            }
        }
    }

    fn publish_snapshot(&self) {
        let frame = StateFrame::from_snapshot(
            &self.engine.snapshot(),
            self.engine.model(),
            self.stats.msg(),
            None,
        );
        let json = to_json(&ServerMsg::Snapshot(Box::new(frame.clone())));
        self.state_tx.send_replace(Arc::new(frame));
        self.frames_tx.send_replace(json);
    }
}
