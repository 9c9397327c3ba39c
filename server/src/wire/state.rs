//! The state snapshot pushed on `/ws` and its parts.

use super::*;

/// Robot-side mode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum ModeMsg {
    /// No measurement yet.
    WaitingForRobot,
    /// Controlling.
    Running,
    /// The pose measurement is lost.
    PoseLost {
        /// The robot was made safe (else the last command is held).
        safe: bool,
    },
    /// E-stopped by the operator.
    EStopped,
    /// A device fault made the robot safe.
    Faulted {
        /// Device.
        #[schema(schema_with = fault_source_schema)]
        source: FaultSource,
        /// What it said.
        message: String,
    },
}

impl From<&Mode> for ModeMsg {
    fn from(m: &Mode) -> Self {
        match m {
            Mode::WaitingForRobot => Self::WaitingForRobot,
            Mode::Running => Self::Running,
            Mode::PoseLost { safe } => Self::PoseLost { safe: *safe },
            Mode::EStopped => Self::EStopped,
            Mode::Faulted { source, message } => Self::Faulted {
                source: *source,
                message: message.clone(),
            },
        }
    }
}

/// A classifier's latest output.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, ToSchema)]
pub struct LabelMsg {
    /// When it arrived, s (engine clock).
    pub t_secs: f64,
    /// Positive class (imagery / clench).
    pub positive: bool,
    /// Probability of the positive class.
    pub probability: Option<f64>,
}

impl From<&engine::LastLabel> for LabelMsg {
    fn from(l: &engine::LastLabel) -> Self {
        Self {
            t_secs: l.t_secs,
            positive: l.positive,
            probability: l.probability,
        }
    }
}

/// Latency of one stage, ms.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, ToSchema)]
pub struct LatencyMsg {
    /// Samples.
    pub count: u64,
    /// Median, ms.
    pub p50_ms: f64,
    /// 99th percentile, ms.
    pub p99_ms: f64,
    /// Maximum, ms.
    pub max_ms: f64,
    /// Mean, ms.
    pub mean_ms: f64,
}

impl From<&LatencySummary> for LatencyMsg {
    fn from(s: &LatencySummary) -> Self {
        Self {
            count: s.count,
            p50_ms: s.p50_secs * 1e3,
            p99_ms: s.p99_secs * 1e3,
            max_ms: s.max_secs * 1e3,
            mean_ms: s.mean_secs * 1e3,
        }
    }
}

/// Latency per stage (labels that moved the attractor; `end_to_end` = `acquisition` +
/// `to_tick` + `to_servo`).
#[derive(Debug, Clone, Copy, Serialize, Deserialize, ToSchema)]
pub struct LatencyStages {
    /// Last EEG sample of a window (OpenViBE: the stimulation's arrival) → the first command
    /// reflecting its label written to the robot (servo bus write left; simulation: plant
    /// hand-off).
    pub end_to_end: LatencyMsg,
    /// Last EEG sample → its chunk (or label) handed to the Engine.
    pub acquisition: LatencyMsg,
    /// Label in the Engine → start of the control step acting on it.
    pub to_tick: LatencyMsg,
    /// Start of that control step → its command written (controller, LM, bus write).
    pub to_servo: LatencyMsg,
}

/// Cartesian impedance in force (full matrices, row-major).
#[derive(Debug, Clone, Copy, Serialize, Deserialize, ToSchema)]
pub struct ImpedanceMsg {
    /// Stiffness, N/m.
    pub kp_n_per_m: [[f64; 2]; 2],
    /// Damping, N·s/m.
    pub kd_ns_per_m: [[f64; 2]; 2],
}

impl From<&ImpedanceGains> for ImpedanceMsg {
    fn from(g: &ImpedanceGains) -> Self {
        let a = |m: &softbci_core::model::Mat2| [[m[(0, 0)], m[(0, 1)]], [m[(1, 0)], m[(1, 1)]]];
        Self {
            kp_n_per_m: a(g.kp()),
            kd_ns_per_m: a(g.kd()),
        }
    }
}

/// Planner settings in force.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, ToSchema)]
pub struct PlannerMsg {
    /// Attractor step per label, mm.
    pub step_mm: f64,
    /// Start position, m.
    pub start_m: [f64; 2],
    /// Clamp to the workspace.
    pub clamp_to_workspace: bool,
    /// Probability dead band around 0.5.
    pub dead_band: f64,
    /// Jaw history length, labels.
    pub jaw_window_labels: usize,
    /// Fraction of clench labels that toggles the axis.
    pub jaw_ratio: f64,
    /// Labels after a toggle before the next.
    pub jaw_refractory_labels: usize,
}

impl From<&PlannerConfig> for PlannerMsg {
    fn from(p: &PlannerConfig) -> Self {
        Self {
            step_mm: p.step_m * 1e3,
            start_m: p.start_m,
            clamp_to_workspace: p.clamp_to_workspace,
            dead_band: p.dead_band,
            jaw_window_labels: p.jaw.window_labels,
            jaw_ratio: p.jaw.ratio,
            jaw_refractory_labels: p.jaw.refractory_labels,
        }
    }
}

/// Signal quality of one derivation.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct QualityMsg {
    /// RMS above 1 Hz, µV.
    pub rms_uv: f64,
    /// Mains power / broadband power.
    pub line_ratio: f64,
    /// 25–45 Hz RMS, µV.
    pub emg_uv: f64,
    /// Flat line.
    pub flat: bool,
    /// Railing.
    pub railing: bool,
    /// `unknown`, `good`, `warn`, `bad`.
    #[schema(value_type = String)]
    pub status: QualityStatus,
}

impl From<&ChannelQuality> for QualityMsg {
    fn from(q: &ChannelQuality) -> Self {
        Self {
            rms_uv: q.rms_uv,
            line_ratio: q.line_ratio,
            emg_uv: q.emg_uv,
            flat: q.flat,
            railing: q.railing,
            status: q.status,
        }
    }
}

/// The running protocol.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct ProtocolMsg {
    /// Name (`free_control`, `imagery_calibration`, `jaw_calibration`, `setpoint_regulation`,
    /// `privileged_baseline`, `adl_task`).
    pub name: String,
    /// Start, s.
    pub started_secs: f64,
    /// Trial or step index.
    pub index: usize,
    /// Trials or steps in all.
    pub total: usize,
    /// Time in the current step or trial, s.
    pub in_step_secs: f64,
    /// Whole length, s (0 for open-ended).
    pub duration_secs: f64,
    /// What the cue page shows now: `fixation`, `beep`, `cue`, `imagery`, `rest`.
    #[schema(value_type = Option<String>)]
    pub cue_phase: Option<CuePhase>,
    /// Cued class: `rest`, `imagery`, `relax`, `clench`.
    #[schema(value_type = Option<String>)]
    pub cue_class: Option<CueClass>,
}

/// What the cue page shows during a Graz trial.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CuePhase {
    /// The fixation cross.
    Fixation,
    /// The beep.
    Beep,
    /// The cue.
    Cue,
    /// Imagery after the cue.
    Imagery,
    /// The pause between trials.
    Rest,
}

/// Controller internals of the last tick.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct ControlMsg {
    /// Generalized torque.
    pub tau: [f64; 3],
    /// Cartesian force, N.
    pub f_n: [f64; 2],
    /// Attractor − end effector, m.
    pub e_m: [f64; 2],
    /// LM iterations.
    pub lm_iterations: u32,
    /// ‖α − τ‖ at the solution.
    pub lm_residual: f64,
    /// LM stop reason.
    #[schema(schema_with = lm_stop_schema)]
    pub lm_stop: LmStop,
}

/// Real-time scheduling of the control loop thread (`[server] realtime`).
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
pub struct RealtimeMsg {
    /// Asked for (`server.realtime`).
    pub requested: bool,
    /// SCHED_FIFO in force.
    pub fifo: bool,
    /// Its priority (0: not in force).
    pub priority: u8,
    /// Process memory locked.
    pub memory_locked: bool,
    /// CPUs the loop thread is pinned to (empty: any).
    pub cpus: Vec<usize>,
    /// What was refused and why (empty: everything asked for was granted).
    pub note: String,
}

/// Real-time loop figures.
#[derive(Debug, Clone, Default, Serialize, Deserialize, ToSchema)]
pub struct LoopMsg {
    /// Control rate, Hz.
    pub rate_hz: f64,
    /// Ticks run.
    pub ticks: u64,
    /// At real time: ticks skipped because the loop was late (never bursted). Sped up (virtual
    /// clock, simulation only): ticks whose computation took longer than a real-time period.
    pub missed_ticks: u64,
    /// Tick wake-up lateness p99, ms.
    pub jitter_p99_ms: f64,
    /// Tick wake-up lateness max, ms.
    pub jitter_max_ms: f64,
    /// Engine compute per tick p99, ms.
    pub compute_p99_ms: f64,
    /// Recorder messages dropped (a full queue; should stay 0).
    pub recorder_dropped: u64,
    /// Control steps run at once on a label, between the periodic ticks
    /// (`control.step_on_label`).
    pub label_steps: u64,
    /// Real-time scheduling of the loop thread.
    pub realtime: RealtimeMsg,
}

/// The current recording session.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct SessionMsg {
    /// Folder name under the recordings folder.
    pub folder: String,
    /// Session kind.
    #[schema(value_type = String)]
    #[serde(deserialize_with = "names::one")]
    pub kind: SessionKind,
    /// Start, s (engine clock).
    pub started_secs: f64,
    /// EEG samples written.
    pub eeg_samples: u64,
}

/// Setpoint metrics so far.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct SetpointMsg {
    /// Fraction of steps reached within the radius.
    pub success_rate: f64,
    /// Mean response time of the successful steps, s.
    pub mean_response_time_secs: Option<f64>,
    /// Per step: reached, response time (s).
    pub steps: Vec<(bool, Option<f64>)>,
}

/// Everything the projection and the dashboard draw.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct StateFrame {
    /// Engine time, s.
    pub t_secs: f64,
    /// Robot-side mode.
    pub mode: ModeMsg,
    /// Attractor holds: `no_eeg`, `no_labels`, `no_pose`.
    #[schema(value_type = Vec<String>)]
    pub holds: Vec<HoldKind>,
    /// Running protocol.
    pub protocol: Option<ProtocolMsg>,
    /// Robot shape (when measured).
    pub robot: Option<RobotFrame>,
    /// Attractor, m.
    pub attractor_m: [f64; 2],
    /// Goal shown to the participant, m.
    pub goal_m: Option<[f64; 2]>,
    /// Active axis, `x` or `y`.
    #[schema(value_type = String)]
    pub axis: Axis,
    /// q.
    pub q: Option<[f64; 3]>,
    /// q̇.
    pub q_dot: Option<[f64; 3]>,
    /// Commanded φ, rad.
    pub phi_cmd_rad: [f64; 2],
    /// Unsaturated LM φ, rad.
    pub phi_unsat_rad: [f64; 2],
    /// Present φ from the servos, rad.
    pub phi_present_rad: Option<[f64; 2]>,
    /// Imagery classifier.
    pub imagery: Option<LabelMsg>,
    /// Jaw classifier.
    pub jaw: Option<LabelMsg>,
    /// Clench fraction of the jaw history.
    pub clench_fraction: f64,
    /// Why the last label did not move the attractor.
    #[schema(value_type = Option<String>)]
    pub no_motion: Option<NoMotion>,
    /// Keyboard control on.
    pub keyboard: bool,
    /// A decoder is loaded.
    pub decoding: bool,
    /// Controller internals.
    pub control: Option<ControlMsg>,
    /// Impedance in force.
    pub impedance: ImpedanceMsg,
    /// Planner in force.
    pub planner: PlannerMsg,
    /// Latency.
    pub latency: LatencyStages,
    /// Signal quality per derivation.
    pub quality: Vec<QualityMsg>,
    /// Labels accepted.
    pub labels: u64,
    /// Events rejected.
    pub rejected: u64,
    /// Last rejection: time and reason.
    pub last_rejection: Option<(f64, String)>,
    /// Last controller failure.
    pub last_control_error: Option<(f64, String)>,
    /// Real-time loop.
    #[serde(rename = "loop")]
    pub loop_stats: LoopMsg,
    /// Recording.
    pub session: Option<SessionMsg>,
    /// Setpoint metrics.
    pub setpoint: Option<SetpointMsg>,
    /// The simulated push button of an ADL session (simulated robot only).
    pub adl: Option<AdlMsg>,
    /// Impedance presets.
    #[serde(default)]
    pub presets: PresetStateMsg,
    /// Contact estimate (contact estimation on).
    #[serde(default)]
    pub contact: Option<ContactMsg>,
}

/// The simulated push button (hairspray nozzle) of an ADL session and its metrics so far.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct AdlMsg {
    /// Centre of the nozzle cap at rest, base frame, m.
    pub centre_m: [f64; 2],
    /// Pressing direction (inward normal of the cap) from the base x axis, rad.
    pub push_dir_rad: f64,
    /// Half-width of the cap, m.
    pub cap_half_width_m: f64,
    /// Nozzle travel to the hard stop, m.
    pub travel_m: f64,
    /// Present nozzle depression, m (0 when not touching).
    pub depth_m: f64,
    /// Present normal force, N.
    pub normal_force_n: f64,
    /// The valve is open now.
    pub spraying: bool,
    /// Time from the task start to the first spray, s.
    pub time_to_first_spray_secs: Option<f64>,
    /// Total spraying time, s.
    pub spray_duration_secs: f64,
    /// Valve openings.
    pub sprays: u32,
    /// Largest normal force, N.
    pub peak_force_n: f64,
    /// Largest attractor offset from the nozzle axis while spraying, m (misalignment tolerated).
    pub max_attractor_offset_spraying_m: f64,
}

impl StateFrame {
    /// Builds the frame from the Engine's snapshot (and the robot shape from its model).
    pub fn from_snapshot(
        s: &Snapshot,
        model: &HsaModel,
        loop_stats: LoopMsg,
        session: Option<SessionMsg>,
    ) -> Self {
        let robot = s.q.map(|q| {
            let shape = model.shape(&softbci_core::model::Vec3::from(q), 25);
            RobotFrame::from(&shape)
        });
        let holds = HoldKind::ALL
            .into_iter()
            .filter(|&k| s.holds.get(k))
            .collect();
        let protocol = s.protocol.as_ref().map(|p| {
            let (phase, class) = match p.graz_event {
                Some(GrazEvent::Fixation { .. }) => (Some(CuePhase::Fixation), None),
                Some(GrazEvent::Beep { .. }) => (Some(CuePhase::Beep), None),
                Some(GrazEvent::Cue { class, .. }) => (Some(CuePhase::Cue), Some(class)),
                Some(GrazEvent::CueOff { .. }) => (Some(CuePhase::Imagery), p.cue.or(None)),
                Some(GrazEvent::TrialEnd { .. }) | Some(GrazEvent::RunStart) => {
                    (Some(CuePhase::Rest), None)
                }
                Some(GrazEvent::RunEnd) | None => (None, None),
            };
            ProtocolMsg {
                name: p.name.clone(),
                started_secs: p.started_secs,
                index: p.index,
                total: p.total,
                in_step_secs: p.in_step_secs,
                duration_secs: p.duration_secs,
                cue_phase: phase,
                cue_class: class,
            }
        });
        Self {
            t_secs: s.t_secs,
            mode: ModeMsg::from(&s.mode),
            holds,
            protocol,
            robot,
            attractor_m: s.attractor_m,
            goal_m: s.goal_m,
            axis: s.axis,
            q: s.q,
            q_dot: s.q_dot,
            phi_cmd_rad: s.phi_cmd_rad,
            phi_unsat_rad: s.phi_unsat_rad,
            phi_present_rad: s.phi_present_rad,
            imagery: s.imagery.as_ref().map(LabelMsg::from),
            jaw: s.jaw.as_ref().map(LabelMsg::from),
            clench_fraction: s.clench_fraction,
            no_motion: s.last_no_motion,
            keyboard: s.keyboard,
            decoding: s.decoding,
            control: s.control.as_ref().map(|c| ControlMsg {
                tau: c.tau,
                f_n: c.f_n,
                e_m: c.e_m,
                lm_iterations: c.lm_iterations,
                lm_residual: c.lm_residual,
                lm_stop: c.lm_stop,
            }),
            impedance: ImpedanceMsg::from(&s.gains),
            planner: PlannerMsg::from(&s.planner),
            latency: LatencyStages {
                end_to_end: LatencyMsg::from(&s.latency.end_to_end),
                acquisition: LatencyMsg::from(&s.latency.acquisition),
                to_tick: LatencyMsg::from(&s.latency.to_tick),
                to_servo: LatencyMsg::from(&s.latency.to_servo),
            },
            quality: s.quality.iter().map(QualityMsg::from).collect(),
            labels: s.counters.labels,
            rejected: s.counters.rejected,
            last_rejection: s.last_rejection.clone(),
            last_control_error: s.last_control_error.clone(),
            loop_stats,
            session,
            adl: None,
            presets: PresetStateMsg {
                active: s.presets.active.clone(),
                locked: s.presets.locked,
                transition: s.presets.transition,
                sustained_clench_fraction: s.presets.sustained_clench_fraction,
            },
            contact: s.contact.map(|c| ContactMsg {
                in_contact: c.in_contact,
                force_n: c.force_n,
                force_magnitude_n: c.force_magnitude_n,
                normal_rad: c.normal_rad,
            }),
            setpoint: s.setpoint_report.as_ref().map(|r| SetpointMsg {
                success_rate: r.success_rate,
                mean_response_time_secs: r.mean_response_time_secs,
                steps: r
                    .steps
                    .iter()
                    .map(|st| (st.success, st.response_time_secs))
                    .collect(),
            }),
        }
    }
}
