// The JSON protocol between the console and the browser. Mirrors server/src/wire.rs (and, for
// the training report, softbci_core::decode::TrainingReport): change both together.
//
// Units are in the field names (_m, _rad, _secs, _ms, _n_per_m, _uv). Coordinates are metres in
// the robot base frame: x lateral, y from the base down the hanging robot. Messages pushed on
// /ws are tagged by `type`; the typedefs below are the documentation, the constants the values
// the pages compare against (so a renamed kind is one edit here, not a hunt through the pages).

// ---------------------------------------------------------------------------------------------
// WebSocket messages
// ---------------------------------------------------------------------------------------------

/**
 * A message pushed on `/ws`: the scene once (first), then snapshots at the snapshot rate and
 * markers as they happen. `lagged` tells a client that fell behind how many markers it missed.
 * @typedef {({type: "scene"} & Scene) | ({type: "snapshot"} & StateFrame) |
 *           ({type: "marker"} & MarkerMsg) | {type: "lagged", skipped_markers: number}} ServerMsg
 */

/**
 * Static scene: workspace, robot geometry, view settings.
 * @typedef {Object} Scene
 * @property {"m"} units
 * @property {Array<[number, number]>} workspace_m Operational workspace polygon (sweeps), m.
 * @property {Array<[number, number]>} workspace_polynomial_m The original display's polynomial workspace, m.
 * @property {RobotGeometry} robot
 * @property {ViewSettings} view
 * @property {number} control_rate_hz
 * @property {number} snapshot_rate_hz
 * @property {string} version
 */

/**
 * @typedef {Object} RobotGeometry
 * @property {number} lpc_m Proximal cap length.
 * @property {number} l_m Deformable length.
 * @property {number} ldc_m Distal cap length.
 * @property {number} rod_radius_m
 * @property {[number, number]} platform_size_m Width × height.
 * @property {number} phi_max_rad
 */

/**
 * How the projection is drawn.
 * @typedef {Object} ViewSettings
 * @property {boolean} mirror_x Mirror x (the original: base x grows to the left on screen).
 * @property {boolean} base_at_top The robot hangs from the top of the screen.
 * @property {number} half_extent_m Half-width of the drawn area, m (the original: 0.098).
 * @property {boolean} polynomial_workspace Draw the polynomial workspace instead of the sweep.
 */

/**
 * @typedef {Object} RobotFrame
 * @property {[Array<[number, number]>, Array<[number, number]>]} rods_m Both rod centrelines incl. caps.
 * @property {[number, number]} platform_center_m
 * @property {number} platform_theta_rad
 * @property {[number, number]} ee_m
 * @property {number} ee_theta_rad
 */

/**
 * Robot-side mode, tagged by `kind`.
 * @typedef {{kind: "waiting_for_robot"} | {kind: "running"} | {kind: "pose_lost", safe: boolean} |
 *           {kind: "e_stopped"} | {kind: "faulted", source: "servos"|"mocap"|"eeg"|"labels", message: string}} ModeMsg
 */

/**
 * @typedef {Object} LabelMsg
 * @property {number} t_secs Engine clock.
 * @property {boolean} positive Positive class (imagery / clench).
 * @property {number|null} probability Of the positive class.
 */

/**
 * @typedef {Object} LatencyMsg
 * @property {number} count
 * @property {number} p50_ms
 * @property {number} p99_ms
 * @property {number} max_ms
 * @property {number} mean_ms
 */

/**
 * @typedef {Object} LatencyStages
 * @property {LatencyMsg} end_to_end Last EEG sample of a window → first command reflecting it written to the robot.
 * @property {LatencyMsg} acquisition Last EEG sample → its chunk (or label) handed to the Engine.
 * @property {LatencyMsg} to_tick Label in the Engine → start of the control step acting on it.
 * @property {LatencyMsg} to_servo Start of that control step → its command written (controller, LM, bus write).
 */

/**
 * @typedef {Object} ImpedanceMsg
 * @property {[[number, number], [number, number]]} kp_n_per_m Row-major.
 * @property {[[number, number], [number, number]]} kd_ns_per_m Row-major.
 */

/**
 * @typedef {Object} PlannerMsg
 * @property {number} step_mm
 * @property {[number, number]} start_m
 * @property {boolean} clamp_to_workspace
 * @property {number} dead_band
 * @property {number} jaw_window_labels
 * @property {number} jaw_ratio
 * @property {number} jaw_refractory_labels
 */

/**
 * @typedef {Object} QualityMsg
 * @property {number} rms_uv RMS above 1 Hz.
 * @property {number} line_ratio Mains power / broadband power.
 * @property {number} emg_uv 25–45 Hz RMS.
 * @property {boolean} flat
 * @property {boolean} railing
 * @property {"unknown"|"good"|"warn"|"bad"} status
 */

/**
 * @typedef {Object} ProtocolMsg
 * @property {string} name One of SESSION_KINDS (or `free_control` when autostarted).
 * @property {number} started_secs
 * @property {number} index Trial or step index.
 * @property {number} total Trials or steps in all.
 * @property {number} in_step_secs
 * @property {number} duration_secs 0 for open-ended.
 * @property {"fixation"|"beep"|"cue"|"imagery"|"rest"|null} cue_phase What the cue page shows now.
 * @property {"rest"|"imagery"|"relax"|"clench"|null} cue_class
 */

/**
 * @typedef {Object} ControlMsg
 * @property {[number, number, number]} tau
 * @property {[number, number]} f_n
 * @property {[number, number]} e_m Attractor − end effector.
 * @property {number} lm_iterations
 * @property {number} lm_residual
 * @property {"gradient_tolerance"|"max_iterations"|"stationary"} lm_stop
 */

/**
 * Real-time loop figures. (The JSON key is `loop`.)
 * @typedef {Object} LoopMsg
 * @property {number} rate_hz
 * @property {number} ticks
 * @property {number} missed_ticks
 * @property {number} jitter_p99_ms
 * @property {number} jitter_max_ms
 * @property {number} compute_p99_ms
 * @property {number} recorder_dropped
 * @property {number} label_steps Control steps run at once on a label, between ticks.
 * @property {RealtimeMsg} realtime Real-time scheduling of the loop thread.
 */

/**
 * @typedef {Object} RealtimeMsg
 * @property {boolean} requested Asked for (server.realtime).
 * @property {boolean} fifo SCHED_FIFO in force.
 * @property {number} priority Its priority (0: not in force).
 * @property {boolean} memory_locked Process memory locked.
 * @property {number[]} cpus CPUs the loop thread is pinned to (empty: any).
 * @property {string} note What was refused and why.
 */

/**
 * @typedef {Object} SessionMsg
 * @property {string} folder
 * @property {string} kind
 * @property {number} started_secs
 * @property {number} eeg_samples
 */

/**
 * @typedef {Object} SetpointMsg
 * @property {number} success_rate
 * @property {number|null} mean_response_time_secs
 * @property {Array<[boolean, number|null]>} steps
 */

/**
 * Everything the projection and the dashboard draw (`snapshot` on /ws, `GET /api/state`).
 * @typedef {Object} StateFrame
 * @property {number} t_secs Engine time.
 * @property {ModeMsg} mode
 * @property {Array<"no_eeg"|"no_labels"|"no_pose">} holds Attractor holds.
 * @property {ProtocolMsg|null} protocol
 * @property {RobotFrame|null} robot
 * @property {[number, number]} attractor_m
 * @property {[number, number]|null} goal_m
 * @property {"x"|"y"} axis
 * @property {[number, number, number]|null} q
 * @property {[number, number, number]|null} q_dot
 * @property {[number, number]} phi_cmd_rad
 * @property {[number, number]} phi_unsat_rad
 * @property {[number, number]|null} phi_present_rad
 * @property {LabelMsg|null} imagery
 * @property {LabelMsg|null} jaw
 * @property {number} clench_fraction
 * @property {"clenching"|"dead_band"|"at_workspace_boundary"|null} no_motion
 * @property {boolean} keyboard Keyboard control on.
 * @property {boolean} decoding A decoder is loaded.
 * @property {ControlMsg|null} control
 * @property {ImpedanceMsg} impedance
 * @property {PlannerMsg} planner
 * @property {LatencyStages} latency
 * @property {Array<QualityMsg>} quality One per derivation.
 * @property {number} labels
 * @property {number} rejected
 * @property {[number, string]|null} last_rejection
 * @property {[number, string]|null} last_control_error
 * @property {LoopMsg} loop
 * @property {SessionMsg|null} session
 * @property {SetpointMsg|null} setpoint
 * @property {AdlMsg|null} adl The simulated push button of an ADL session (simulated robot).
 * @property {PresetStateMsg} presets Impedance presets.
 * @property {ContactMsg|null} contact Contact estimate (contact estimation on).
 */

/**
 * @typedef {Object} PresetStateMsg
 * @property {string|null} active The active preset.
 * @property {boolean} locked Locked by the experimenter.
 * @property {number|null} transition Progress of the stiffness toward the preset (0…1) while moving.
 * @property {number} sustained_clench_fraction Clench labels in the sustained-clench window.
 */

/**
 * @typedef {Object} ContactMsg
 * @property {boolean} in_contact
 * @property {[number, number]} force_n Filtered force the end effector exerts, base frame, N.
 * @property {number} force_magnitude_n
 * @property {number|null} normal_rad Estimated pressing direction, rad (in contact).
 */

/**
 * One impedance preset, R(θ⊥) diag(k⊥, k∥) R(θ⊥)ᵀ N/m (`PUT /api/presets` items).
 * @typedef {Object} PresetMsg
 * @property {string} name
 * @property {number} k_perp_n_per_m In [5, 1500].
 * @property {number} k_par_n_per_m In [5, 1500].
 * @property {number} theta_perp_rad
 * @property {number} kd_ns_per_m In (0, 20].
 */

/**
 * `GET /api/presets` (and the reply of every preset request).
 * @typedef {Object} PresetsMsg
 * @property {PresetMsg[]} presets
 * @property {string[]} cycle What a sustained clench cycles through.
 * @property {string|null} active
 * @property {boolean} locked
 * @property {number} rate_n_per_m_per_s
 * @property {{enabled: boolean, orient_stiffness: boolean, min_force_n: number}} contact
 */

/**
 * @typedef {Object} AdlMsg
 * @property {[number, number]} centre_m Nozzle cap centre at rest, base frame.
 * @property {number} push_dir_rad Pressing direction (inward cap normal) from base x.
 * @property {number} cap_half_width_m
 * @property {number} travel_m Nozzle travel to the hard stop.
 * @property {number} depth_m Present depression (0 when not touching).
 * @property {number} normal_force_n Present normal force.
 * @property {boolean} spraying The valve is open now.
 * @property {number|null} time_to_first_spray_secs From the task start.
 * @property {number} spray_duration_secs
 * @property {number} sprays Valve openings.
 * @property {number} peak_force_n
 * @property {number} max_attractor_offset_spraying_m Misalignment tolerated while spraying.
 */

/**
 * A timeline marker.
 * @typedef {Object} MarkerMsg
 * @property {number} t_secs Engine time.
 * @property {string} kind One of MARKER.
 * @property {string} text Annotation text as written to the EDF+ recording.
 * @property {Object} detail Class, trial, index, setpoint, axis, … by kind.
 */

// ---------------------------------------------------------------------------------------------
// REST
// ---------------------------------------------------------------------------------------------

/** @typedef {{status: "ok", version: string}} Health */
/** @typedef {{error: string}} ErrorBody Every 4xx/5xx body. */
/** @typedef {{ok: true}} Accepted */

/**
 * `PUT /api/impedance`, tagged by `mode`.
 * @typedef {{mode: "isotropic", kp_n_per_m: number, kd_ns_per_m: number} |
 *   {mode: "oriented", k_perp_n_per_m: number, k_par_n_per_m: number, theta_perp_rad: number, kd_ns_per_m: number} |
 *   {mode: "matrix", kp_n_per_m: [[number, number], [number, number]], kd_ns_per_m: [[number, number], [number, number]]}} ImpedanceRequest
 */

/**
 * `PUT /api/planner`: any subset.
 * @typedef {Object} PlannerRequest
 * @property {number} [step_mm] (0, 10]
 * @property {boolean} [clamp_to_workspace]
 * @property {number} [dead_band] [0, 0.5)
 * @property {number} [jaw_window_labels] 1..512
 * @property {number} [jaw_ratio] (0, 1]
 * @property {number} [jaw_refractory_labels] 0..10000
 */

/** @typedef {{goal_m: [number, number]|null}} SetpointRequest `PUT /api/setpoint`. */
/** @typedef {{attractor_m: [number, number]}} AttractorRequest `PUT /api/attractor`. */
/** @typedef {{enabled: boolean}} KeyboardRequest `PUT /api/keyboard`. */
/** @typedef {{key: "positive"|"negative"|"switch_axis"}} KeyRequest `POST /api/key`. */

/**
 * `POST /api/sessions`.
 * @typedef {Object} StartSessionRequest
 * @property {string} kind One of SESSION_KINDS.
 * @property {string} [note]
 * @property {number} [trials_per_class] Calibration (default 50).
 * @property {number} [seed]
 * @property {"paper"|"random"} [setpoints] Setpoint runs.
 * @property {number} [step_secs] Setpoint runs (default 60).
 * @property {number} [duration_secs] ADL (default 120).
 */

/**
 * A session as listed (`GET /api/sessions`) and reported.
 * @typedef {Object} SessionInfo
 * @property {string} folder The session's id.
 * @property {string} kind
 * @property {"recording"|"complete"|"incomplete"} status
 * @property {string} started_utc RFC 3339.
 * @property {number} duration_secs
 * @property {number} eeg_samples
 * @property {Object<string, number>} cues Cues per class.
 * @property {string|null} note
 * @property {string|null} participant The participant's code (a session of a study).
 * @property {string|null} study The study's id.
 * @property {string|null} study_step The step the session recorded.
 */

/**
 * One step of a study protocol (`[[study.steps]]`, `POST /api/study`).
 * @typedef {Object} StudyStepSpec
 * @property {string} id Unique in the protocol, `[a-z0-9_]{1,32}`.
 * @property {string} kind One of SESSION_KINDS, `train` or `accept`.
 * @property {number|null} [trials_per_class] Calibration steps.
 * @property {number|null} [seed] Calibration and setpoint steps.
 * @property {"paper"|"random"|null} [setpoints] Setpoint steps.
 * @property {number|null} [step_secs] Setpoint steps.
 * @property {number|null} [duration_secs] ADL steps.
 * @property {string|null} [pipeline] Train steps.
 * @property {string|null} [lda] Train steps.
 * @property {string|null} [mains] Train steps.
 * @property {string|null} [prior] Train steps.
 */

/**
 * `POST /api/study`.
 * @typedef {{participant: string, protocol?: string, steps?: Array<StudyStepSpec>}} StartStudyRequest
 */
/** @typedef {{name: string, steps: Array<StudyStepSpec>}} StudyProtocolMsg `GET /api/study/protocol`. */
/** @typedef {{step: string, accept_anyway?: boolean}} StudyNextRequest `POST /api/study/next`. */
/** @typedef {{step: string, reason: string}} StudySkipRequest `POST /api/study/skip`. */

/**
 * A study step as it stands.
 * @typedef {Object} StudyStepMsg
 * @property {StudyStepSpec} spec
 * @property {"pending"|"running"|"done"|"skipped"} status
 * @property {Array<string>} sessions Session folders recorded for it, oldest first.
 * @property {string|null} training_id Train steps (and the accept step: what it accepted).
 * @property {boolean|null} meets_paper_thresholds Train steps.
 * @property {"go"|"no-go"|null} go Train steps: no-go when a classifier is at chance.
 * @property {boolean|null} accepted_anyway Accept steps.
 * @property {string|null} skip_reason
 * @property {string|null} note
 * @property {string|null} finished_utc
 */

/**
 * `GET /api/study` (or null).
 * @typedef {Object} StudyMsg
 * @property {string} id
 * @property {string} participant
 * @property {string} protocol
 * @property {string} started_utc
 * @property {Array<StudyStepMsg>} steps
 * @property {number|null} next Index of the step to run next (or running).
 * @property {boolean} complete
 */

/**
 * `POST /api/train`.
 * @typedef {Object} TrainRequest
 * @property {Array<string>} imagery Session folders.
 * @property {Array<string>} jaw Session folders.
 * @property {Array<number>} [ica_remove] Default: the flagged ones.
 * @property {"plain"|"shrinkage"} [lda] The paper pipeline's LDA.
 * @property {"auto"|"paper"|"shrinkage"|"riemann"} [pipeline] Default paper.
 * @property {"auto"|"50"|"60"|"off"} [mains] Mains notch; default auto (detected from the EEG).
 * @property {"balanced"|"empirical"} [prior] Class priors of the LDAs; default balanced.
 */

/**
 * @typedef {Object} TrainingResult
 * @property {string} training_id
 * @property {boolean} meets_paper_thresholds Advisory: imagery ≥ 75 %, jaw ≥ 85 % (OpenViBE CV).
 * @property {TrainingReport} report
 */

/** @typedef {{training_id: string}} AcceptModelRequest `POST /api/model/accept`. */

/**
 * `GET /api/model` (or null).
 * @typedef {Object} ModelInfo
 * @property {string} source `demo` or a training id.
 * @property {boolean} imagery
 * @property {boolean} jaw
 * @property {number|null} imagery_cv_accuracy
 * @property {number|null} jaw_cv_accuracy
 */

// ---------------------------------------------------------------------------------------------
// Training report (softbci_core::decode::TrainingReport as JSON)
// ---------------------------------------------------------------------------------------------

/**
 * @typedef {Object} TrainingReport
 * @property {Object} config DecoderConfig (derivations, front_end, ica, lda, epoch, cv, erds).
 * @property {Array<RecordingSummary>} recordings
 * @property {IcaReport|null} ica
 * @property {ClassifierReport|null} imagery
 * @property {ClassifierReport|null} jaw
 * @property {Array<ErdsCurve>} erds
 * @property {Array<string>} warnings
 */

/**
 * @typedef {Object} RecordingSummary
 * @property {string} name
 * @property {number} n_samples
 * @property {number} duration_secs
 * @property {number} n_cues
 * @property {number} n_used
 * @property {Array<string>} skipped
 */

/**
 * @typedef {Object} IcaReport
 * @property {Array<ComponentReport>} components
 * @property {Array<number>} removed
 * @property {number|null} proposed The one component the artifact rule proposes (removed only if CV agrees).
 * @property {string} evidence
 * @property {number} fit_samples
 * @property {number} n_iter
 * @property {boolean} converged
 */

/**
 * @typedef {Object} ComponentReport
 * @property {number} index
 * @property {number} excess_kurtosis
 * @property {number} low_freq_fraction Share of power below 4 Hz.
 * @property {[number, number, number]} pattern Mixing column (one value per derivation).
 * @property {"blink"|"ocular"|null} flag
 * @property {boolean} removed
 */

/**
 * @typedef {Object} ClassifierReport
 * @property {CueClass} negative
 * @property {CueClass} positive
 * @property {number} n_negative_trials
 * @property {number} n_positive_trials
 * @property {number} n_windows
 * @property {number} windows_per_trial
 * @property {OpenVibeCv} openvibe_cv Contiguous folds of windows (optimistic; the paper's figure).
 * @property {TrialwiseCv} trialwise_cv Stratified folds of trials (honest).
 * @property {number} training_accuracy
 * @property {boolean} at_chance Honest CV not above the 95 % chance bound.
 * @property {SelectionReport} selection Pipeline and ICA choice with every candidate's figures.
 */

/**
 * @typedef {Object} SelectionReport
 * @property {"auto"|"paper"|"shrinkage"|"riemann"} requested
 * @property {"paper"|"shrinkage"|"riemann"} chosen
 * @property {Array<number>} ica_removed
 * @property {Array<{pipeline: string, ica_removed: Array<number>, cv_balanced_accuracy: number, cv_roc_auc: number, chosen: boolean}>} candidates
 * @property {Array<{pipeline: string, cv: Object, at_chance: boolean}>} pipelines Honest CV per pipeline.
 * @property {Array<string>} fold_choices
 * @property {string} reason
 */

/** @typedef {"rest"|"imagery"|"relax"|"clench"} CueClass A cued class: its classifier's negative or positive class. */

/**
 * @typedef {Object} OpenVibeCv
 * @property {number} folds
 * @property {Array<number>} fold_accuracy
 * @property {number} mean_accuracy
 * @property {number} sd_accuracy
 * @property {BinaryMetrics} window_metrics
 */

/**
 * @typedef {Object} TrialwiseCv
 * @property {number} folds
 * @property {BinaryMetrics} trial_metrics
 * @property {BinaryMetrics} window_metrics
 * @property {Array<number>} trial_probability
 */

/**
 * @typedef {Object} BinaryMetrics
 * @property {number} n
 * @property {number} n_negative
 * @property {number} n_positive
 * @property {number} accuracy
 * @property {number} balanced_accuracy
 * @property {number|null} kappa
 * @property {number|null} roc_auc
 * @property {[[number, number], [number, number]]} confusion confusion[truth][predicted], 0 = negative.
 * @property {ChanceLevel} chance
 */

/**
 * @typedef {Object} ChanceLevel
 * @property {number} n_trials
 * @property {number} accuracy
 * @property {number} accuracy_upper_95
 * @property {number} balanced_accuracy
 * @property {number} balanced_accuracy_upper_95
 */

/**
 * @typedef {Object} ErdsCurve
 * @property {CueClass} class
 * @property {number} channel
 * @property {string} channel_name
 * @property {{lo_hz: number, hi_hz: number}} band
 * @property {{n_trials: number, t_secs: Array<number>, percent: Array<number>, task_percent: number, baseline_power: number}} series
 */

// ---------------------------------------------------------------------------------------------
// Values
// ---------------------------------------------------------------------------------------------

/** Session kinds `POST /api/sessions` accepts, with the dashboard's names for them. */
export const SESSION_KINDS = Object.freeze({
  imagery_calibration: "Imagery calibration (rest vs right hand)",
  jaw_calibration: "Jaw calibration (relax vs clench)",
  free_control: "Free control",
  setpoint_regulation: "Setpoint regulation",
  privileged_baseline: "Privileged baseline",
  adl_task: "ADL task",
});

/** Marker kinds the pages react to. */
export const MARKER = Object.freeze({
  RUN_START: "run_start",
  FIXATION: "fixation",
  BEEP: "beep",
  CUE: "cue",
  CUE_OFF: "cue_off",
  TRIAL_END: "trial_end",
  RUN_END: "run_end",
  PROTOCOL_STARTED: "protocol_started",
  PROTOCOL_ENDED: "protocol_ended",
  STEP_STARTED: "step_started",
  AXIS_CHANGED: "axis_changed",
  ESTOP: "estop",
  RESUMED: "resumed",
  FAULT: "fault",
  DECODER: "decoder",
  PRESET_CHANGED: "preset_changed",
  PRESET_LOCK: "preset_lock",
  PRESETS_EDITED: "presets_edited",
  CONTACT: "contact",
});

/** The paper's acceptance thresholds (OpenViBE-compatible CV accuracy). */
export const PAPER_THRESHOLD = Object.freeze({ imagery: 0.75, jaw: 0.85 });

/** localStorage key of the operator token (set by the dashboard login, read by the projection). */
export const TOKEN_KEY = "softbci.token";
