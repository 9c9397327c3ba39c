//! The running devices: one bounded queue from their threads, drained into Engine events;
//! the Engine's outputs to the servos.

use super::eeg::{LslFrontEnd, Replay, read_replay};
use super::*;

enum HwEvent {
    Motor(MotorEvent),
    Mocap(MocapEvent),
    Eeg(softbci_hardware::lsl::EegEvent),
    OpenVibe(OpenVibeEvent),
}

/// Queue from the device threads to the loop (a 200 Hz mocap, a 50 Hz servo bus and EEG chunks
/// fit many times over; a full queue drops the newest report, counted).
const HW_QUEUE: usize = 4096;

fn sink<T: Send + 'static>(
    tx: &SyncSender<HwEvent>,
    wrap: fn(T) -> HwEvent,
) -> FnSink<impl FnMut(T) -> softbci_hardware::sink::Delivery + Send + 'static> {
    let tx = tx.clone();
    FnSink(move |e| match tx.try_send(wrap(e)) {
        Ok(()) => softbci_hardware::sink::Delivery::Delivered,
        Err(std::sync::mpsc::TrySendError::Full(_)) => softbci_hardware::sink::Delivery::Dropped,
        Err(std::sync::mpsc::TrySendError::Disconnected(_)) => {
            softbci_hardware::sink::Delivery::Closed
        }
    })
}

/// Starts the servo driver on `config.port`, or on `port` when given (the test hook).
fn spawn_motors(
    config: &softbci_hardware::dynamixel::DynamixelConfig,
    port: Option<serial2::SerialPort>,
    tx: &SyncSender<HwEvent>,
) -> Result<(MotorDriver, softbci_hardware::dynamixel::StartInfo), SourceError> {
    let sink = sink(tx, HwEvent::Motor);
    match port {
        None => spawn_dynamixel(config, sink),
        Some(port) => softbci_hardware::dynamixel::spawn_dynamixel_on_port(port, config, sink),
    }
    .map_err(|e| SourceError::Motors(e.to_string()))
}

/// What a servo driver restart needs.
struct MotorRestart {
    config: softbci_hardware::dynamixel::DynamixelConfig,
    port: Option<serial2::SerialPort>,
}

/// The running devices.
pub struct Devices {
    rx: Receiver<HwEvent>,
    _tx: SyncSender<HwEvent>,
    motors: Option<MotorDriver>,
    /// How to start the servo driver again after a fault (its config with the zero of the
    /// first start, and a second handle on the port for the test hook).
    motor_restart: Option<MotorRestart>,
    _mocap: Option<NatNetReceiver>,
    _lsl: Option<softbci_hardware::lsl::LslEegInlet>,
    lsl_front: Option<LslFrontEnd>,
    _openvibe: Option<OpenVibeClient>,
    replay: Option<Replay>,
    /// Unpaired or undecodable OpenViBE frames, device reports dropped.
    pub dropped: u64,
    /// Latest servo state (for the dashboard).
    pub servo: Option<softbci_hardware::motor::MotorState>,
    motors_stopped: bool,
    /// The Engine clock's origin.
    origin: Instant,
    /// A report taken off the queue by [`Devices::wait_until`], handled first by the next poll.
    stash: Option<HwEvent>,
    /// Whether any device thread reports into the queue.
    threads: bool,
    /// SCHED_FIFO priority for the servo thread (also after a restart), if real-time.
    servo_priority: Option<u8>,
}

impl std::fmt::Debug for Devices {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Devices")
            .field("motors", &self.motors.is_some())
            .field("replay", &self.replay.is_some())
            .finish_non_exhaustive()
    }
}

impl Devices {
    /// Starts the devices `sources` names. `origin` is the Engine clock's origin.
    ///
    /// # Errors
    /// [`SourceError`] naming the device that failed.
    pub fn start(sources: &Sources, origin: Instant) -> Result<Self, SourceError> {
        let (tx, rx) = sync_channel(HW_QUEUE);
        let mut d = Devices {
            rx,
            _tx: tx.clone(),
            motors: None,
            motor_restart: None,
            _mocap: None,
            _lsl: None,
            lsl_front: None,
            _openvibe: None,
            replay: None,
            dropped: 0,
            servo: None,
            motors_stopped: false,
            origin,
            stash: None,
            threads: false,
            servo_priority: None,
        };
        let motors = match &sources.robot {
            RobotChoice::Sim => None,
            RobotChoice::Dynamixel(cfg) => Some(((**cfg).clone(), None)),
            RobotChoice::DynamixelOnPort(cfg, port) => {
                let port = port
                    .lock()
                    .unwrap_or_else(std::sync::PoisonError::into_inner)
                    .take()
                    .ok_or_else(|| {
                        SourceError::Motors("the serial port was already used".into())
                    })?;
                Some(((**cfg).clone(), Some(port)))
            }
        };
        if let Some((mut config, port)) = motors {
            // A second handle on a given port, for a restart after a fault.
            let spare = port.as_ref().and_then(|p| p.try_clone().ok());
            let (driver, info) = spawn_motors(&config, port, &tx)?;
            tracing::info!(models = ?info.models, zero_ticks = ?info.zero_ticks, "servos ready");
            d.motors = Some(driver);
            config.zero = softbci_hardware::dynamixel::ZeroSource::Known(info.zero_ticks);
            d.motor_restart = Some(MotorRestart {
                config,
                port: spare,
            });
        }
        if let PoseChoice::NatNet(cfg) = &sources.pose {
            d._mocap = Some(
                NatNetReceiver::spawn(cfg, sink(&tx, HwEvent::Mocap))
                    .map_err(|e| SourceError::Mocap(e.to_string()))?,
            );
        }
        d.threads = d.motors.is_some()
            || d._mocap.is_some()
            || matches!(sources.eeg, EegChoice::Lsl(..) | EegChoice::OpenVibe(_));
        match &sources.eeg {
            EegChoice::Lsl(cfg, derivation_names) => {
                let (inlet, desc) =
                    softbci_hardware::lsl::LslEegInlet::spawn(cfg, sink(&tx, HwEvent::Eeg))
                        .map_err(|e| SourceError::Lsl(e.to_string()))?;
                let labels: Vec<&str> = desc.labels.iter().map(String::as_str).collect();
                let montage = if desc.channels == 3 && labels.iter().all(|l| l.is_empty()) {
                    None // an already-derived 3-channel stream
                } else {
                    let ds = derivation_names
                        .iter()
                        .map(|s| Derivation::parse(s))
                        .collect::<Result<Vec<_>, _>>()
                        .map_err(|e| SourceError::Lsl(e.to_string()))?;
                    Some(
                        Montage::resolve(&ds, &labels)
                            .map_err(|e| SourceError::Lsl(e.to_string()))?,
                    )
                };
                let resampler = if (desc.rate_hz - DECODER_RATE_HZ).abs() > 1e-9 {
                    Some(
                        StreamingResampler::new(3, desc.rate_hz, DECODER_RATE_HZ)
                            .map_err(|e| SourceError::Lsl(e.to_string()))?,
                    )
                } else {
                    None
                };
                let delay_secs = resampler
                    .as_ref()
                    .map_or(0.0, |r| r.delay_out_samples() as f64 / DECODER_RATE_HZ);
                let scale_to_uv = match desc.units.first().map(String::as_str) {
                    Some("V" | "volts") => 1e6,
                    Some("mV") => 1e3,
                    _ => 1.0,
                };
                d.lsl_front = Some(LslFrontEnd {
                    montage,
                    resampler,
                    delay_secs,
                    clock_offset_secs: softbci_hardware::lsl::lsl_clock()
                        - origin.elapsed().as_secs_f64(),
                    anchor: None,
                    emitted: 0,
                    scale_to_uv,
                });
                d._lsl = Some(inlet);
            }
            EegChoice::OpenVibe(cfg) => {
                d._openvibe = Some(
                    OpenVibeClient::spawn(cfg, sink(&tx, HwEvent::OpenVibe))
                        .map_err(|e| SourceError::OpenVibe(e.to_string()))?,
                );
            }
            EegChoice::Replay(cfg) => {
                let frames = read_replay(cfg)?;
                if frames.is_empty() {
                    return Err(SourceError::Replay(format!(
                        "{}: no samples",
                        cfg.file.display()
                    )));
                }
                d.replay = Some(Replay {
                    frames,
                    next: 0,
                    t0: None,
                    loop_playback: cfg.loop_playback,
                    lap: 0,
                });
            }
            EegChoice::Simulated | EegChoice::None => {}
        }
        Ok(d)
    }

    /// Whether the real robot is attached.
    pub fn has_motors(&self) -> bool {
        self.motors.is_some()
    }

    /// Engine time of an instant (real time: the devices exist only at clock speed 1).
    fn engine_secs(&self, at: Instant) -> f64 {
        at.saturating_duration_since(self.origin).as_secs_f64()
    }

    /// When the replayed recording's next sample is due, s on the Engine clock (infinite
    /// without a replay or before its first poll).
    pub fn next_due_secs(&self) -> f64 {
        match &self.replay {
            Some(r) => match r.t0 {
                Some(t0) => {
                    let k = r.lap * r.frames.len() as u64 + r.next as u64;
                    t0 + k as f64 / DECODER_RATE_HZ
                }
                None => f64::INFINITY,
            },
            None => f64::INFINITY,
        }
    }

    /// Waits until a device reports or `deadline` passes, whichever is first; true if a report
    /// is waiting (for [`Devices::poll`]). Without device threads this returns false at once:
    /// the caller sleeps itself.
    pub fn wait_until(&mut self, deadline: Instant) -> bool {
        if self.stash.is_some() {
            return true;
        }
        if !self.threads {
            return false;
        }
        let timeout = deadline.saturating_duration_since(Instant::now());
        match self.rx.recv_timeout(timeout) {
            Ok(ev) => {
                self.stash = Some(ev);
                true
            }
            Err(RecvTimeoutError::Timeout | RecvTimeoutError::Disconnected) => false,
        }
    }

    /// Runs the servo thread SCHED_FIFO at `priority` (now and after every restart). Returns
    /// the outcome for the log (`None`: no servos).
    pub fn set_servo_realtime(&mut self, priority: u8) -> Option<Result<(), String>> {
        self.servo_priority = Some(priority);
        self.apply_servo_realtime()
    }

    fn apply_servo_realtime(&self) -> Option<Result<(), String>> {
        let (Some(p), Some(m)) = (self.servo_priority, self.motors.as_ref()) else {
            return None;
        };
        let thread = m.native_thread()?;
        Some(crate::realtime::apply_fifo_to(thread, p))
    }

    /// Runs the input device threads (OpenViBE readers and pairer, NatNet) SCHED_FIFO at
    /// `priority` (below the loop's, so they never hold it up; above every normal thread, so a
    /// busy machine cannot hold a label or a pose back). Each blocks on its socket or queue
    /// with a timeout, never spins. The LSL inlet stays at normal priority: its pull is inside
    /// the `labstream` crate, whose waiting we have not checked. Returns how many threads and
    /// the first error, if any (`(0, None)`: no such device).
    pub fn set_input_realtime(&self, priority: u8) -> (usize, Option<String>) {
        let mut threads = Vec::new();
        if let Some(c) = &self._openvibe {
            threads.extend(c.native_threads());
        }
        if let Some(m) = &self._mocap {
            threads.extend(m.native_threads());
        }
        let mut first_error = None;
        for th in &threads {
            if let Err(e) = crate::realtime::apply_fifo_to(*th, priority) {
                first_error.get_or_insert(e);
            }
        }
        (threads.len(), first_error)
    }

    /// Whether any device thread reports into the queue ([`Devices::wait_until`] waits on it).
    pub fn has_threads(&self) -> bool {
        self.threads
    }

    /// Drains the device reports into the Engine. EEG handed to the Engine is appended to `eeg`
    /// (for the recorder).
    pub fn poll(
        &mut self,
        t: f64,
        engine: &mut Engine,
        out: &mut Vec<Output>,
        eeg: &mut Vec<(f64, Frame)>,
    ) {
        // Every report is handled at `t`, the instant the loop took it (it waits on the queue,
        // so that is its arrival): the Engine's clock only moves forward. Device times that
        // matter for latency (a stimulation's arrival, a bus write) travel in the events.
        let mut frames: Vec<(f64, Frame)> = Vec::new();
        let mut latest_pose = None;
        while let Some(ev) = self.stash.take().or_else(|| self.rx.try_recv().ok()) {
            match ev {
                HwEvent::Motor(MotorEvent::State(st)) => {
                    if let (Some(at), true) = (st.written_at, st.command_tag_secs.is_finite()) {
                        let t_cmd = st.command_tag_secs.min(t);
                        let ev = Event::ActuationWritten {
                            t_command_secs: t_cmd,
                            t_written_secs: self.engine_secs(at).clamp(t_cmd, t),
                        };
                        let _ = engine.handle(t, ev, out);
                    }
                    if let Some(phi) = st.phi_present_rad {
                        let _ = engine.handle(t, Event::PresentActuation { phi_rad: phi }, out);
                    }
                    self.servo = Some(st);
                }
                HwEvent::Motor(MotorEvent::Stopped(reason)) => {
                    self.motors_stopped = true;
                    let message = match reason {
                        StopReason::Shutdown => "servo driver stopped".to_owned(),
                        StopReason::EStop => "servo torque off (e-stop)".to_owned(),
                        StopReason::Fault(f) => format!(
                            "{:?}: {}{}",
                            f.kind,
                            f.message,
                            if f.made_safe {
                                " (torque off)"
                            } else {
                                " (could not confirm torque off)"
                            }
                        ),
                    };
                    let _ = engine.handle(
                        t,
                        Event::Fault {
                            source: FaultSource::Servos,
                            message,
                        },
                        out,
                    );
                }
                // Latest value only: the controller uses the newest pose at each tick.
                HwEvent::Mocap(MocapEvent::Sample(s)) => latest_pose = Some(s),
                HwEvent::Mocap(MocapEvent::Hold { reason, since_ms }) => {
                    tracing::warn!(?reason, since_ms, "motion capture holding");
                }
                HwEvent::Mocap(MocapEvent::Resumed) => tracing::info!("motion capture resumed"),
                HwEvent::Eeg(softbci_hardware::lsl::EegEvent::Chunk(c)) => {
                    if let Some(fe) = self.lsl_front.as_mut() {
                        fe.convert(&c, &mut frames);
                    }
                }
                HwEvent::Eeg(other) => tracing::warn!(event = ?other, "LSL EEG"),
                HwEvent::OpenVibe(OpenVibeEvent::Pair(p)) => {
                    let (Some(sign), Some(clench)) =
                        (imagery_sign(p.imagery.code), jaw_clench(p.jaw.code))
                    else {
                        self.dropped += 1;
                        tracing::warn!(
                            imagery = p.imagery.code,
                            jaw = p.jaw.code,
                            "unknown OpenViBE stimulation codes"
                        );
                        continue;
                    };
                    // The raw TCP Writer stream has no timestamps: the first stimulation's
                    // arrival is the earliest instant the window's labels are known here.
                    let first = p.jaw.received_at.min(p.imagery.received_at);
                    let t_window_end = self.engine_secs(first).min(t);
                    let _ = engine.handle(
                        t,
                        Event::Labels {
                            pair: LabelPair {
                                imagery: if sign > 0 {
                                    ImageryClass::Imagery
                                } else {
                                    ImageryClass::Rest
                                },
                                imagery_probability: None,
                                clench,
                                jaw_probability: None,
                            },
                            t_window_end_secs: Some(t_window_end),
                        },
                        out,
                    );
                }
                HwEvent::OpenVibe(OpenVibeEvent::Unpaired(u)) => {
                    self.dropped += 1;
                    tracing::debug!(?u, "OpenViBE frame without partner");
                }
                HwEvent::OpenVibe(other) => tracing::info!(event = ?other, "OpenViBE"),
            }
        }
        if let Some(s) = latest_pose {
            let p = s.pose_in_base;
            let _ = engine.handle(
                t,
                Event::Pose {
                    pose: Pose {
                        x_m: p[0],
                        y_m: p[1],
                        theta_rad: p[2],
                    },
                    velocity: s.velocity_in_base.map(|v| [v[0], v[1], v[2]]),
                },
                out,
            );
        }
        if let Some(r) = self.replay.as_mut() {
            let t0 = *r.t0.get_or_insert(t);
            let period = 1.0 / DECODER_RATE_HZ;
            loop {
                let k = r.lap * r.frames.len() as u64 + r.next as u64;
                let ts = t0 + k as f64 * period;
                if ts > t + 1e-12 {
                    break;
                }
                frames.push((ts, r.frames[r.next]));
                r.next += 1;
                if r.next == r.frames.len() {
                    if !r.loop_playback {
                        self.replay = None;
                        break;
                    }
                    r.next = 0;
                    r.lap += 1;
                }
            }
        }
        if let Some((t_first, _)) = frames.first().copied() {
            let samples: Vec<Frame> = frames.iter().map(|(_, f)| *f).collect();
            let ev = Event::Eeg {
                t_first_sample_secs: t_first,
                samples: &samples,
            };
            if engine.handle(t, ev, out).is_ok() {
                eeg.extend(frames);
            }
        }
    }

    /// Starts the servo driver again if a fault stopped it (the operator's resume), keeping the
    /// zero positions of the first start. `Ok(false)`: nothing to restart.
    ///
    /// # Errors
    /// [`SourceError::Motors`] if the servos still do not answer or report an error; the
    /// driver then stays stopped.
    pub fn restart_motors(&mut self) -> Result<bool, SourceError> {
        if !self.motors_stopped {
            return Ok(false);
        }
        let Some(r) = self.motor_restart.as_ref() else {
            return Ok(false);
        };
        // The old driver's thread has ended; drop it before the bus is opened again.
        self.motors = None;
        let port = r
            .port
            .as_ref()
            .map(serial2::SerialPort::try_clone)
            .transpose()
            .map_err(|e| SourceError::Motors(format!("cannot reuse the serial port: {e}")))?;
        let (driver, info) = spawn_motors(&r.config, port, &self._tx)?;
        tracing::info!(zero_ticks = ?info.zero_ticks, "servos restarted");
        self.motors = Some(driver);
        if let Some(Err(e)) = self.apply_servo_realtime() {
            tracing::warn!("servo thread at normal priority: {e}");
        }
        self.motors_stopped = false;
        Ok(true)
    }

    /// Sends the Engine's actuation and make-safe outputs to the servos.
    pub fn apply(&mut self, outputs: &[Output]) {
        let Some(m) = self.motors.as_ref() else {
            return;
        };
        for o in outputs {
            match o {
                Output::Actuation { phi_rad, t_secs }
                    if !self.motors_stopped && m.try_goal_tagged(*phi_rad, *t_secs).is_err() =>
                {
                    self.dropped += 1;
                }
                Output::MakeSafe { .. } => m.estop(),
                _ => {}
            }
        }
    }
}
