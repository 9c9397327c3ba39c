//! REST requests and answers: impedance, planner, setpoint, keyboard, sessions, training.

use super::*;

/// Largest accepted stiffness eigenvalue, N/m (the paper's ADL uses 500).
pub const MAX_STIFFNESS_N_PER_M: f64 = 5000.0;
/// Largest accepted damping eigenvalue, N·s/m (the paper uses 1.5).
pub const MAX_DAMPING_NS_PER_M: f64 = 100.0;

/// `PUT /api/impedance`: isotropic gains, an oriented stiffness, or full matrices.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
#[serde(tag = "mode", rename_all = "snake_case", deny_unknown_fields)]
pub enum ImpedanceRequest {
    /// `Kp = kp·I`, `Kd = kd·I`.
    Isotropic {
        /// Stiffness, N/m, in (0, 5000].
        #[schema(exclusive_minimum = 0.0, maximum = 5000.0)]
        kp_n_per_m: f64,
        /// Damping, N·s/m, in (0, 100].
        #[schema(exclusive_minimum = 0.0, maximum = 100.0)]
        kd_ns_per_m: f64,
    },
    /// `Kp = R(θ⊥) diag(k⊥, k∥) R(θ⊥)ᵀ`, `Kd = kd·I` (the paper's ADL: 500, 50, 1.31).
    Oriented {
        /// Stiffness along the normal θ⊥, N/m, in (0, 5000].
        #[schema(exclusive_minimum = 0.0, maximum = 5000.0)]
        k_perp_n_per_m: f64,
        /// Stiffness along the tangent, N/m, in (0, 5000].
        #[schema(exclusive_minimum = 0.0, maximum = 5000.0)]
        k_par_n_per_m: f64,
        /// Direction of the stiff axis, rad.
        theta_perp_rad: f64,
        /// Damping, N·s/m, in (0, 100].
        #[schema(exclusive_minimum = 0.0, maximum = 100.0)]
        kd_ns_per_m: f64,
    },
    /// Full symmetric positive definite matrices (row-major).
    Matrix {
        /// Stiffness, N/m: symmetric positive definite, largest eigenvalue at most 5000.
        #[schema(schema_with = stiffness_matrix_schema)]
        kp_n_per_m: [[f64; 2]; 2],
        /// Damping, N·s/m: symmetric positive definite, largest eigenvalue at most 100.
        #[schema(schema_with = damping_matrix_schema)]
        kd_ns_per_m: [[f64; 2]; 2],
    },
}

/// `PUT /api/planner`: any subset of the planner settings; the others stay.
#[derive(Debug, Clone, Default, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct PlannerRequest {
    /// Attractor step per label, mm, in [0.001, 10].
    #[schema(minimum = 0.001, maximum = 10.0)]
    pub step_mm: Option<f64>,
    /// Clamp the attractor to the workspace.
    pub clamp_to_workspace: Option<bool>,
    /// Probability dead band around 0.5, in [0, 0.5).
    #[schema(minimum = 0.0, exclusive_maximum = 0.5)]
    pub dead_band: Option<f64>,
    /// Jaw history length, labels, 1..=512.
    #[schema(minimum = 1, maximum = 512)]
    #[serde(default, deserialize_with = "integral::option")]
    pub jaw_window_labels: Option<usize>,
    /// Clench fraction that toggles the axis, in (0, 1].
    #[schema(exclusive_minimum = 0.0, maximum = 1.0)]
    pub jaw_ratio: Option<f64>,
    /// Labels after a toggle before the next, 0..=10000.
    #[schema(minimum = 0, maximum = 10000)]
    #[serde(default, deserialize_with = "integral::option")]
    pub jaw_refractory_labels: Option<usize>,
}

/// `PUT /api/setpoint`: the goal shown to the participant in free control (null clears it).
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SetpointRequest {
    /// Goal, base frame, m (x, y).
    #[schema(min_items = 2, max_items = 2)]
    pub goal_m: Option<[f64; 2]>,
}

/// `PUT /api/attractor`: place the attractor (clamped to the workspace when the clamp is on).
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct AttractorRequest {
    /// Attractor, base frame, m (x, y).
    #[schema(min_items = 2, max_items = 2)]
    pub attractor_m: [f64; 2],
}

/// `PUT /api/keyboard`: enable or disable keyboard control.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct KeyboardRequest {
    /// On or off.
    pub enabled: bool,
}

/// `POST /api/key`: one key press.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct KeyRequest {
    /// `positive` (right/up arrow), `negative` (left/down arrow), `switch_axis` (space).
    pub key: KeyName,
}

/// A key of the keyboard baseline.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum KeyName {
    /// Right or up arrow.
    Positive,
    /// Left or down arrow.
    Negative,
    /// Space.
    SwitchAxis,
}

/// Reply of a mutating endpoint that has nothing else to say.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct Accepted {
    /// Always true.
    pub ok: bool,
}

/// `POST /api/sessions`: start a session (a protocol with its recording).
#[derive(Debug, Clone, Default, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct StartSessionRequest {
    /// `imagery_calibration`, `jaw_calibration`, `free_control`, `setpoint_regulation`,
    /// `privileged_baseline` or `adl_task`.
    #[schema(schema_with = session_kind_schema)]
    #[serde(deserialize_with = "names::one")]
    pub kind: SessionKind,
    /// Free text stored in the manifest (participant code, remarks).
    pub note: Option<String>,
    /// Calibration: trials per class, 2..=500 (default: `[calibration] trials_per_class`).
    #[schema(minimum = 2, maximum = 500)]
    #[serde(default, deserialize_with = "integral::option")]
    pub trials_per_class: Option<usize>,
    /// Calibration: seed of the trial order; setpoints: seed of a random sequence.
    #[serde(default, deserialize_with = "integral::option")]
    pub seed: Option<u64>,
    /// Setpoint runs: `paper` (the original nine, default) or `random`.
    #[schema(schema_with = setpoints_schema)]
    #[serde(default, deserialize_with = "names::option")]
    pub setpoints: Option<Setpoints>,
    /// Setpoint runs: seconds per step, in [1, 3600] (default 60).
    #[schema(minimum = 1.0, maximum = 3600.0)]
    pub step_secs: Option<f64>,
    /// ADL: time limit, s, positive (default 120).
    #[schema(exclusive_minimum = 0.0)]
    pub duration_secs: Option<f64>,
}

/// A session as listed and reported.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct SessionInfo {
    /// Folder name under the recordings folder (the session's id).
    pub folder: String,
    /// Session kind.
    #[schema(schema_with = session_kind_schema)]
    #[serde(deserialize_with = "names::one")]
    pub kind: SessionKind,
    /// `recording`, `complete`, `incomplete` (the server stopped without closing it) or
    /// `not_recorded`.
    #[schema(schema_with = session_status_schema)]
    pub status: SessionStatus,
    /// Wall-clock start, RFC 3339 UTC.
    pub started_utc: String,
    /// Length, s (so far, while recording).
    pub duration_secs: f64,
    /// EEG samples written.
    pub eeg_samples: u64,
    /// Cues per class (calibration sessions).
    pub cues: std::collections::BTreeMap<String, usize>,
    /// Operator note.
    pub note: Option<String>,
    /// The participant's code, for a session of a study.
    pub participant: Option<String>,
    /// The study's id, for a session of a study.
    pub study: Option<String>,
    /// The study step the session recorded.
    pub study_step: Option<String>,
}

/// `POST /api/train`: train the decoder from calibration sessions.
#[derive(Debug, Clone, Default, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct TrainRequest {
    /// Folders of imagery calibration sessions (any number; at least one of the two lists).
    #[serde(default)]
    pub imagery: Vec<String>,
    /// Folders of jaw calibration sessions.
    #[serde(default)]
    pub jaw: Vec<String>,
    /// ICA components to remove, each 0, 1 or 2 (default: those the blink rule flags).
    #[schema(schema_with = ica_remove_schema)]
    #[serde(default, deserialize_with = "integral::option_vec")]
    pub ica_remove: Option<Vec<usize>>,
    /// `plain` (OpenViBE-like LDA, default) or `shrinkage` (Ledoit–Wolf): the paper
    /// pipeline's LDA.
    #[schema(schema_with = lda_schema)]
    #[serde(default, deserialize_with = "names::option")]
    pub lda: Option<Lda>,
    /// `paper` (default), `riemann`, `auto` (chosen per participant by nested CV) or
    /// `shrinkage`. Removing ICA components (`ica_remove`) needs `paper` or `shrinkage`.
    #[schema(schema_with = pipeline_schema)]
    #[serde(default, deserialize_with = "names::option")]
    pub pipeline: Option<PipelineChoice>,
    /// Mains notch: `auto` (default: the line found in the calibration EEG, none if neither
    /// 50 nor 60 Hz stands out), `50`, `60` or `off`.
    #[schema(schema_with = mains_schema)]
    #[serde(default, deserialize_with = "names::option")]
    pub mains: Option<Mains>,
    /// Class priors of every LDA: `balanced` (½ each, default) or `empirical` (the
    /// calibration's class shares).
    #[schema(schema_with = prior_schema)]
    #[serde(default, deserialize_with = "names::option")]
    pub prior: Option<ClassPrior>,
}

/// A training result waiting for the operator's decision.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct TrainingResult {
    /// Id to accept it with.
    pub training_id: String,
    /// Whether the paper's acceptance thresholds are met (imagery ≥ 75 %, jaw ≥ 85 %, by the
    /// OpenViBE-compatible CV the paper used) — advisory; the operator decides.
    pub meets_paper_thresholds: bool,
    /// The full report (both CV reports, metrics, ERD/ERS, ICA components), as
    /// `softbci_core::decode::TrainingReport`.
    #[schema(value_type = Object)]
    pub report: serde_json::Value,
}

/// `POST /api/model/accept`.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct AcceptModelRequest {
    /// The training to use online.
    pub training_id: String,
}

/// The decoder in use.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct ModelInfo {
    /// Where it came from: `demo` (trained on a simulated calibration at start), a training id.
    pub source: String,
    /// Imagery classifier present.
    pub imagery: bool,
    /// Jaw classifier present.
    pub jaw: bool,
    /// OpenViBE-compatible CV accuracy of the imagery classifier, if known.
    pub imagery_cv_accuracy: Option<f64>,
    /// Same, jaw.
    pub jaw_cv_accuracy: Option<f64>,
}
