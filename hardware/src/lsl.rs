//! Lab Streaming Layer with the pure-Rust `labstream` crate: an EEG inlet with clock correction,
//! and outlets for classifier labels, cues and robot state.
//!
//! **Inlet.** [`LslEegInlet::spawn`] resolves one stream (by type, and optionally name and
//! source id), opens a recovering inlet with clock synchronisation (LSL's measured offset added to
//! every timestamp, so timestamps are on this host's LSL clock, [`lsl_clock`]) and, by default,
//! dejittering and monotonic timestamps, then pulls chunks on the named thread `lsl-eeg` and
//! delivers them as [`EegEvent::Chunk`]. More than `stall_ms` without samples gives one
//! [`EegEvent::Stalled`]; samples coming back give [`EegEvent::Resumed`]. The inlet buffer's drop
//! count is reported with every chunk (a gap nobody reports looks like data).
//!
//! **Outlets.** [`LslOutlets`] publishes three streams: labels and cues as irregular string
//! marker streams, robot state as an irregular `double64` stream with the channels of
//! [`ROBOT_STATE_CHANNELS`]. Pushing never blocks.
//!
//! LSL discovery multicasts; the tests run inside a private network namespace with only `lo`.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use labstream::{Buffer, Channel, Chunk, Format, Inlet, Outlet, Post, Query, StreamInfo};
use serde::Deserialize;

use crate::sink::{Delivery, Sink};
use crate::worker::Workers;

/// Why an LSL stream could not be used.
#[derive(Debug, thiserror::Error)]
pub enum LslError {
    /// No stream matched within the timeout.
    #[error("no LSL stream matching {query} within {timeout_ms} ms")]
    NotFound {
        /// The query.
        query: String,
        /// How long we looked.
        timeout_ms: u64,
    },
    /// The stream does not have the expected shape.
    #[error("LSL stream `{name}`: {message}")]
    Shape {
        /// Stream name.
        name: String,
        /// What is wrong.
        message: String,
    },
    /// The library reported a failure.
    #[error("LSL {context}: {message}")]
    Lsl {
        /// What was being done.
        context: &'static str,
        /// The library's message.
        message: String,
    },
    /// The thread could not be spawned.
    #[error("cannot spawn the LSL thread: {0}")]
    Spawn(#[source] std::io::Error),
}

fn lsl(context: &'static str) -> impl Fn(labstream::Error) -> LslError {
    move |e| LslError::Lsl {
        context,
        message: e.to_string(),
    }
}

/// This host's LSL clock, seconds (the time base of every corrected timestamp).
pub fn lsl_clock() -> f64 {
    labstream::clock()
}

/// `[eeg.lsl]`: which EEG stream to read.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LslInletConfig {
    /// Stream type to resolve (default `"EEG"`).
    pub stream_type: String,
    /// Stream name; empty matches any (default empty).
    pub name: String,
    /// Source id; empty matches any (default empty).
    pub source_id: String,
    /// How long to look for the stream, milliseconds (default 5000).
    pub resolve_timeout_ms: u64,
    /// How long to wait for the inlet to open, milliseconds (default 5000).
    pub open_timeout_ms: u64,
    /// Inlet buffer, seconds (default 30).
    pub buffer_secs: f64,
    /// Largest chunk delivered, samples (default 64).
    pub max_chunk_samples: usize,
    /// Dejitter and monotonise timestamps on top of clock sync (default true).
    pub dejitter: bool,
    /// Required channel count; 0 accepts any (default 0).
    pub channels: usize,
    /// No samples for this long → [`EegEvent::Stalled`], milliseconds (default 500).
    pub stall_ms: u64,
}

impl Default for LslInletConfig {
    fn default() -> Self {
        Self {
            stream_type: "EEG".into(),
            name: String::new(),
            source_id: String::new(),
            resolve_timeout_ms: 5000,
            open_timeout_ms: 5000,
            buffer_secs: 30.0,
            max_chunk_samples: 64,
            dejitter: true,
            channels: 0,
            stall_ms: 500,
        }
    }
}

impl LslInletConfig {
    fn query(&self) -> Query {
        let mut q = Query::stream_type(&self.stream_type);
        if !self.name.is_empty() {
            q = q.and(Query::name(&self.name));
        }
        if !self.source_id.is_empty() {
            q = q.and(Query::source_id(&self.source_id));
        }
        q
    }
}

/// What the resolved stream says about itself.
#[derive(Debug, Clone, PartialEq)]
pub struct StreamDescription {
    /// Stream name.
    pub name: String,
    /// Stream type.
    pub stream_type: String,
    /// Source id.
    pub source_id: String,
    /// Host that publishes it.
    pub hostname: String,
    /// Nominal rate, Hz (0 = irregular).
    pub rate_hz: f64,
    /// Channel count.
    pub channels: usize,
    /// Channel labels (empty strings when the stream has no description).
    pub labels: Vec<String>,
    /// Channel units.
    pub units: Vec<String>,
}

/// A block of EEG samples.
#[derive(Debug, Clone, PartialEq)]
pub struct EegChunk {
    /// Channels per sample.
    pub channels: usize,
    /// Sample timestamps on this host's LSL clock (clock-corrected), seconds.
    pub timestamps_secs: Vec<f64>,
    /// Values, sample after sample (`channels` values each), in the stream's unit.
    pub samples: Vec<f32>,
    /// Latest measured clock offset of the source, seconds (`None` before the first one).
    pub time_correction_secs: Option<f64>,
    /// Samples the inlet buffer dropped so far because they were not read in time.
    pub dropped_total: u64,
}

/// Everything the EEG inlet reports.
#[derive(Debug, Clone, PartialEq)]
pub enum EegEvent {
    /// Samples.
    Chunk(EegChunk),
    /// No samples for longer than `stall_ms`.
    Stalled {
        /// Time since the last sample, milliseconds.
        since_ms: u64,
    },
    /// Samples are back after a stall.
    Resumed,
    /// The inlet failed; the thread ends.
    Lost {
        /// Why.
        reason: String,
    },
}

/// The running EEG inlet thread. Dropping it stops the thread.
#[derive(Debug)]
pub struct LslEegInlet {
    workers: Workers,
}

impl LslEegInlet {
    /// Resolves and opens the stream (blocks up to the two timeouts), then starts `lsl-eeg`.
    ///
    /// # Errors
    /// [`LslError`] if no stream is found, it has the wrong channel count, or the inlet fails.
    pub fn spawn<S: Sink<EegEvent>>(
        config: &LslInletConfig,
        sink: S,
    ) -> Result<(Self, StreamDescription), LslError> {
        let query = config.query();
        let info =
            labstream::resolve_first(&query, Duration::from_millis(config.resolve_timeout_ms))
                .map_err(lsl("resolve"))?
                .ok_or_else(|| LslError::NotFound {
                    query: query.as_str().to_owned(),
                    timeout_ms: config.resolve_timeout_ms,
                })?;
        if config.channels != 0 && info.channel_count() != config.channels {
            return Err(LslError::Shape {
                name: info.name().to_owned(),
                message: format!(
                    "has {} channels, configured {}",
                    info.channel_count(),
                    config.channels
                ),
            });
        }
        let post = if config.dejitter {
            Post::ALL
        } else {
            Post::CLOCK_SYNC
        };
        let inlet = Inlet::builder(&info)
            .buffer(Buffer::Seconds(config.buffer_secs.max(1.0)))
            .postprocess(post)
            .open(Duration::from_millis(config.open_timeout_ms))
            .map_err(lsl("open inlet"))?;
        // Resolution carries only the header; the channel labels and units come with the full
        // description.
        let full = info
            .fetch(Duration::from_millis(config.open_timeout_ms))
            .map_err(lsl("fetch description"))?;
        let channels = full.channels();
        let description = StreamDescription {
            name: full.name().to_owned(),
            stream_type: full.stream_type().to_owned(),
            source_id: full.source_id().to_owned(),
            hostname: full.hostname().to_owned(),
            rate_hz: full.rate(),
            channels: full.channel_count(),
            labels: channels.iter().map(|c| c.label.clone()).collect(),
            units: channels.iter().map(|c| c.unit.clone()).collect(),
        };
        let max_chunk = config.max_chunk_samples.max(1);
        let stall = Duration::from_millis(config.stall_ms.max(1));
        let mut workers = Workers::default();
        let stop = workers.flag();
        let n = description.channels;
        workers
            .spawn("lsl-eeg", move || {
                pull_loop(inlet, n, max_chunk, stall, sink, &stop)
            })
            .map_err(LslError::Spawn)?;
        Ok((Self { workers }, description))
    }

    /// Stops the thread and waits for it (dropping the handle does the same).
    pub fn stop(mut self) {
        self.workers.stop();
    }
}

fn pull_loop<S: Sink<EegEvent>>(
    mut inlet: Inlet,
    channels: usize,
    max_chunk: usize,
    stall: Duration,
    mut sink: S,
    stop: &AtomicBool,
) {
    let mut chunk = Chunk::<f32>::new(channels, max_chunk);
    let mut last_sample = Instant::now();
    let mut stalled = false;
    while !stop.load(Ordering::SeqCst) {
        chunk.clear();
        let event = match inlet.pull_chunk(&mut chunk, Duration::from_millis(20)) {
            Ok(0) | Err(labstream::Error::Timeout) => {
                let since = last_sample.elapsed();
                if !stalled && since > stall {
                    stalled = true;
                    Some(EegEvent::Stalled {
                        since_ms: since.as_millis() as u64,
                    })
                } else {
                    None
                }
            }
            Ok(n) => {
                last_sample = Instant::now();
                if stalled {
                    stalled = false;
                    if sink.deliver(EegEvent::Resumed) == Delivery::Closed {
                        return;
                    }
                }
                let mut samples = Vec::with_capacity(n * channels);
                for i in 0..chunk.len() {
                    samples.extend_from_slice(chunk.sample(i));
                }
                Some(EegEvent::Chunk(EegChunk {
                    channels,
                    timestamps_secs: chunk.timestamps().to_vec(),
                    samples,
                    time_correction_secs: inlet.time_correction(),
                    dropped_total: inlet.dropped(),
                }))
            }
            Err(e) => {
                let _ = sink.deliver(EegEvent::Lost {
                    reason: e.to_string(),
                });
                return;
            }
        };
        if let Some(e) = event
            && sink.deliver(e) == Delivery::Closed
        {
            return;
        }
    }
}

/// Robot-state channels `(label, unit)` of the robot outlet, in order.
pub const ROBOT_STATE_CHANNELS: [(&str, &str); 7] = [
    ("ee_x", "metres"),
    ("ee_y", "metres"),
    ("ee_theta", "radians"),
    ("attractor_x", "metres"),
    ("attractor_y", "metres"),
    ("phi1", "radians"),
    ("phi2", "radians"),
];

/// One robot-state sample, in [`ROBOT_STATE_CHANNELS`] order.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotStateSample {
    /// End-effector pose `[x_m, y_m, theta_rad]`.
    pub ee_pose: [f64; 3],
    /// Attractor `[x_m, y_m]`.
    pub attractor_m: [f64; 2],
    /// Actuation `[φ₁, φ₂]`, radians.
    pub phi_rad: [f64; 2],
}

/// `[lsl.outlets]`: names of the published streams.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LslOutletConfig {
    /// Label stream name (default `softbci-labels`, type `Markers`).
    pub labels_name: String,
    /// Cue stream name (default `softbci-cues`, type `Markers`).
    pub cues_name: String,
    /// Robot-state stream name (default `softbci-robot`, type `RobotState`).
    pub robot_name: String,
    /// Prefix of the source ids (default `softbci`); make it unique per rig.
    pub source_id_prefix: String,
}

impl Default for LslOutletConfig {
    fn default() -> Self {
        Self {
            labels_name: "softbci-labels".into(),
            cues_name: "softbci-cues".into(),
            robot_name: "softbci-robot".into(),
            source_id_prefix: "softbci".into(),
        }
    }
}

/// The three published streams. `Send + Sync`: push from any thread.
pub struct LslOutlets {
    labels: Outlet,
    cues: Outlet,
    robot: Outlet,
}

const _: () = {
    const fn send_sync<T: Send + Sync>() {}
    send_sync::<LslOutlets>();
};

impl std::fmt::Debug for LslOutlets {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LslOutlets")
            .field("labels", &self.labels.info().name())
            .field("cues", &self.cues.info().name())
            .field("robot", &self.robot.info().name())
            .finish()
    }
}

fn marker_outlet(name: &str, source_id: &str) -> Result<Outlet, LslError> {
    let info = StreamInfo::builder(name, "Markers", Format::String)
        .irregular()
        .source_id(source_id)
        .channels([Channel::new("marker")])
        .build()
        .map_err(lsl("describe marker stream"))?;
    Outlet::new(info).map_err(lsl("open marker outlet"))
}

impl LslOutlets {
    /// Publishes the three streams.
    ///
    /// # Errors
    /// [`LslError::Lsl`] if an outlet cannot be created.
    pub fn open(config: &LslOutletConfig) -> Result<Self, LslError> {
        let p = &config.source_id_prefix;
        let robot_info = StreamInfo::builder(&config.robot_name, "RobotState", Format::Double64)
            .irregular()
            .source_id(&format!("{p}-robot"))
            .channels(
                ROBOT_STATE_CHANNELS
                    .iter()
                    .map(|(label, unit)| Channel::new(label).unit(unit)),
            )
            .build()
            .map_err(lsl("describe robot stream"))?;
        Ok(Self {
            labels: marker_outlet(&config.labels_name, &format!("{p}-labels"))?,
            cues: marker_outlet(&config.cues_name, &format!("{p}-cues"))?,
            robot: Outlet::new(robot_info).map_err(lsl("open robot outlet"))?,
        })
    }

    /// Publishes a classifier label; `t_secs` on the LSL clock, `None` = now.
    ///
    /// # Errors
    /// [`LslError::Lsl`] from the library.
    pub fn push_label(&self, label: &str, t_secs: Option<f64>) -> Result<(), LslError> {
        self.labels
            .push_text_at(label, t_secs.unwrap_or_else(lsl_clock))
            .map_err(lsl("push label"))
    }

    /// Publishes a cue marker; `t_secs` on the LSL clock, `None` = now.
    ///
    /// # Errors
    /// [`LslError::Lsl`] from the library.
    pub fn push_cue(&self, cue: &str, t_secs: Option<f64>) -> Result<(), LslError> {
        self.cues
            .push_text_at(cue, t_secs.unwrap_or_else(lsl_clock))
            .map_err(lsl("push cue"))
    }

    /// Publishes one robot-state sample; `t_secs` on the LSL clock, `None` = now. Non-finite
    /// values are published as they are (LSL carries IEEE doubles).
    ///
    /// # Errors
    /// [`LslError::Lsl`] from the library.
    pub fn push_robot_state(
        &self,
        s: &RobotStateSample,
        t_secs: Option<f64>,
    ) -> Result<(), LslError> {
        let v = [
            s.ee_pose[0],
            s.ee_pose[1],
            s.ee_pose[2],
            s.attractor_m[0],
            s.attractor_m[1],
            s.phi_rad[0],
            s.phi_rad[1],
        ];
        self.robot
            .push_at(&v, t_secs.unwrap_or_else(lsl_clock))
            .map_err(lsl("push robot state"))
    }

    /// Inlets reading each stream `[labels, cues, robot]`.
    pub fn consumers(&self) -> [usize; 3] {
        [
            self.labels.consumer_count(),
            self.cues.consumer_count(),
            self.robot.consumer_count(),
        ]
    }

    /// Waits until every stream has a reader or the timeout passes; true if all have one.
    pub fn wait_for_consumers(&self, timeout: Duration) -> bool {
        let end = Instant::now() + timeout;
        [&self.labels, &self.cues, &self.robot]
            .iter()
            .all(|o| o.wait_for_consumers(end.saturating_duration_since(Instant::now())))
    }
}
