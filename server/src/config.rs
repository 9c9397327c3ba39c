//! Configuration: `config/default.toml` (compiled in) layered with an optional user file, parsed
//! once with unknown keys rejected, then validated into typed [`Settings`]. Command-line flags
//! override the result in `main`.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use softbci_core::bmi::{JawSwitchConfig, PlannerConfig};
use softbci_core::control::{ControllerConfig, ImpedanceGains, LawVariant, LmSettings, LmVariant};
use softbci_core::engine::{EngineConfig, IntegralConfig, PoseLossPolicy};
use softbci_core::offline::world::{ParticipantLevel, WorldConfig};
use softbci_core::sim::participant::{ConfusionModel, LabelParticipantConfig, SignalConfig};
use softbci_core::sim::plant::{Integrator, PlantConfig};

use crate::wire::ViewSettings;

#[cfg(test)]
mod tests;
mod validate;

/// The defaults, exactly as shipped in `config/default.toml`.
pub const DEFAULT_TOML: &str = include_str!("../../config/default.toml");

/// Why a configuration could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read config file {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// The TOML is malformed or has unknown or mistyped keys.
    #[error("invalid configuration in {origin}: {message}")]
    Parse {
        /// Where the text came from.
        origin: String,
        /// What the parser said.
        message: String,
    },
    /// A value is out of its documented range.
    #[error("invalid configuration value `{key}`: {message}")]
    Invalid {
        /// Dotted key.
        key: &'static str,
        /// What is wrong.
        message: String,
    },
}

/// Raw configuration as it appears in TOML.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// `[server]`.
    pub server: ServerConfig,
    /// `[sources]`.
    pub sources: SourcesConfig,
    /// `[control]`.
    pub control: ControlConfig,
    /// `[planner]`.
    pub planner: PlannerToml,
    /// `[sim]`.
    pub sim: SimConfig,
    /// `[participant]`.
    pub participant: ParticipantToml,
    /// `[session]`.
    pub session: SessionConfig,
    /// `[calibration]`: the Graz timings.
    pub calibration: softbci_core::experiment::graz::GrazConfig,
    /// `[view]`.
    pub view: ViewSettings,
    /// `[presets]`: impedance presets, the sustained clench, contact estimation.
    pub presets: PresetsToml,
    /// `[robot.*]` device settings (validated into the hardware crate's types).
    pub robot: toml::Value,
    /// `[pose.*]`.
    pub pose: toml::Value,
    /// `[eeg.*]`.
    pub eeg: toml::Value,
    /// `[outlets]`.
    pub outlets: OutletsToml,
    /// `[study]`: the default study protocol.
    pub study: crate::study::StudyProtocol,
}

/// `[outlets]`: what the console publishes on LSL.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutletsToml {
    /// Publish labels, markers and robot state as LSL streams.
    pub lsl: bool,
    /// Robot-state samples per second.
    pub robot_state_hz: f64,
    /// `[outlets.lsl_streams]`: names and source ids (the hardware crate's `LslOutletConfig`).
    pub lsl_streams: toml::Value,
}

/// `[server]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServerConfig {
    /// Listen address.
    pub bind: String,
    /// Recordings folder.
    pub recordings: PathBuf,
    /// Operator token (empty: environment or generated).
    pub token: String,
    /// Snapshot rate, Hz.
    pub snapshot_hz: f64,
    /// Engine clock speed.
    pub clock_speed: f64,
    /// SCHED_FIFO + locked memory for the control loop thread, when the process may.
    pub realtime: bool,
    /// Its SCHED_FIFO priority, 1–99.
    pub realtime_priority: u8,
    /// CPUs the control loop thread is pinned to (empty: any).
    pub cpu_affinity: Vec<usize>,
    /// Browser origins besides the console's own that may use it (`http(s)://host[:port]`).
    pub allowed_origins: Vec<String>,
}

/// `[sources]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SourcesConfig {
    /// `sim` or `dynamixel`.
    pub robot: RobotSource,
    /// `sim` or `natnet`.
    pub pose: PoseSource,
    /// `simulated`, `replay`, `lsl`, `openvibe` or `none`.
    pub eeg: EegSource,
    /// `label`, `signal`, `eeg` or `none`.
    pub participant: ParticipantLevel,
    /// Bipolar derivations for LSL and replayed recordings.
    pub derivations: Vec<String>,
}

/// `sources.robot`: which robot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RobotSource {
    /// The simulated robot.
    Sim,
    /// The Dynamixel robot (`[robot.dynamixel]`).
    Dynamixel,
}

/// `sources.pose`: where the end-effector pose comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum PoseSource {
    /// The simulated robot's own pose.
    #[serde(rename = "sim")]
    Sim,
    /// OptiTrack over NatNet (`[pose.natnet]`).
    #[serde(rename = "natnet")]
    NatNet,
}

/// `sources.eeg`: where EEG or labels come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum EegSource {
    /// The simulated participant.
    #[serde(rename = "simulated")]
    Simulated,
    /// A recording replayed (`[eeg.replay]`).
    #[serde(rename = "replay")]
    Replay,
    /// An LSL stream (`[eeg.lsl]`).
    #[serde(rename = "lsl")]
    Lsl,
    /// OpenViBE's labels (`[eeg.openvibe]`).
    #[serde(rename = "openvibe")]
    OpenVibe,
    /// None (keyboard).
    #[serde(rename = "none")]
    None,
}

/// `control.law`: the impedance law (core's [`LawVariant`], spelled as the configuration does).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum ControlLaw {
    /// [`LawVariant::Reference3x3`].
    #[serde(rename = "reference_3x3")]
    Reference3x3,
    /// [`LawVariant::Paper2x3`].
    #[serde(rename = "paper_2x3")]
    Paper2x3,
}

impl From<ControlLaw> for LawVariant {
    fn from(law: ControlLaw) -> Self {
        match law {
            ControlLaw::Reference3x3 => Self::Reference3x3,
            ControlLaw::Paper2x3 => Self::Paper2x3,
        }
    }
}

/// `session.autostart`: the session started with the console.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Autostart {
    /// None.
    None,
    /// Free control.
    FreeControl,
}

/// `[control]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControlConfig {
    /// Hz.
    pub rate_hz: f64,
    /// N/m.
    pub kp_n_per_m: f64,
    /// N·s/m.
    pub kd_ns_per_m: f64,
    /// `reference_3x3` or `paper_2x3`.
    pub law: ControlLaw,
    /// `reference` or `bounded`.
    pub lm: LmVariant,
    /// `hold` or `make_safe`.
    pub on_pose_loss: PoseLossPolicy,
    /// s.
    pub pose_timeout_secs: f64,
    /// Run a control step as soon as a label moves the attractor.
    pub step_on_label: bool,
    /// Never two such steps' commands closer than this, ms.
    pub min_step_interval_ms: f64,
    /// Integral action's gain, 1/s (0: off).
    pub integral_gain_per_s: f64,
    /// Integral action's largest shift of the attractor per axis, mm.
    pub integral_max_mm: f64,
}

/// `[presets]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PresetsToml {
    /// Names a sustained clench cycles through, in order.
    pub cycle: Vec<String>,
    /// N/m per s (Frobenius norm of the stiffness change).
    pub rate_n_per_m_per_s: f64,
    /// Labels of the sustained-clench window.
    pub clench_window_labels: usize,
    /// Fraction of clench labels that fires.
    pub clench_ratio: f64,
    /// Labels before the next preset request.
    pub clench_refractory_labels: usize,
    /// A sustained clench switches presets at all.
    pub clench_enabled: bool,
    /// Presets locked at start.
    pub locked: bool,
    /// Contact estimation on.
    pub contact: bool,
    /// Turn θ⊥ of the active anisotropic preset along the estimated normal.
    pub contact_orient: bool,
    /// N.
    pub contact_min_force_n: f64,
    /// The presets.
    pub preset: Vec<softbci_core::control::StiffnessPreset>,
}

/// `[planner]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlannerToml {
    /// mm.
    pub step_mm: f64,
    /// m.
    pub start_m: [f64; 2],
    /// Clamp.
    pub clamp_to_workspace: bool,
    /// Dead band.
    pub dead_band: f64,
    /// Labels.
    pub jaw_window_labels: usize,
    /// Fraction.
    pub jaw_ratio: f64,
    /// Labels.
    pub jaw_refractory_labels: usize,
    /// s.
    pub label_timeout_secs: f64,
    /// s.
    pub eeg_timeout_secs: f64,
    /// s.
    pub label_max_age_secs: f64,
}

/// `[sim]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimConfig {
    /// Factor on the nominal damping.
    pub damping_multiplier: f64,
    /// `rosenbrock`, `dopri5`, `tsit5` or `euler`.
    pub integrator: Integrator,
    /// s.
    pub internal_dt_secs: f64,
    /// `nominal`, `fitted` or a plant-effects TOML file.
    pub plant: String,
}

/// `[participant]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ParticipantToml {
    /// Seed.
    pub seed: u64,
    /// Fraction.
    pub imagery_accuracy: f64,
    /// Fraction.
    pub jaw_accuracy: f64,
    /// Lag-1 correlation of imagery errors.
    pub imagery_error_correlation: f64,
    /// Lag-1 correlation of jaw errors.
    pub jaw_error_correlation: f64,
    /// s.
    pub reaction_secs: f64,
    /// `[participant.eeg]`: the real-EEG participant's recording (`sources.participant = "eeg"`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub eeg: Option<crate::eeg_input::EegSourceArgs>,
}

/// `[session]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SessionConfig {
    /// `none` or `free_control`.
    pub autostart: Autostart,
    /// Record sessions.
    pub record: bool,
    /// Train a demo decoder at start (signal-level participant only).
    pub demo_decoder: bool,
    /// Random goals for the simulated participant in free control, s (0: off).
    pub demo_goal_secs: f64,
}

/// Validated settings the rest of the server sees.
#[derive(Debug, Clone)]
pub struct Settings {
    /// Listen address.
    pub bind: SocketAddr,
    /// Recordings folder.
    pub recordings: PathBuf,
    /// Operator token from the file, if set.
    pub token: Option<String>,
    /// Snapshot rate, Hz.
    pub snapshot_hz: f64,
    /// The Engine.
    pub engine: EngineConfig,
    /// The simulated world.
    pub world: WorldConfig,
    /// Session at start.
    pub autostart: Option<crate::wire::StartSessionRequest>,
    /// Engine clock speed.
    pub clock_speed: f64,
    /// Record sessions.
    pub record: bool,
    /// Train a demo decoder at start.
    pub demo_decoder: bool,
    /// Demo goal period, s (0: off).
    pub demo_goal_secs: f64,
    /// The effective configuration as JSON, token removed (stored in session manifests).
    pub effective_json: serde_json::Value,
    /// Projection view.
    pub view: ViewSettings,
    /// Devices.
    pub sources: crate::sources::Sources,
    /// Graz calibration timings and default trials per class.
    pub calibration: softbci_core::experiment::graz::GrazConfig,
    /// Real-time scheduling of the control loop thread.
    pub realtime: crate::realtime::RealtimeConfig,
    /// A control step as soon as a label moves the attractor, at most one per this many
    /// seconds (None: only on the control period).
    pub step_on_label_secs: Option<f64>,
    /// Origins and hosts besides the console's own (`server.allowed_origins`).
    pub origins: crate::http::origin::OriginPolicy,
    /// The real-EEG participant's recording (participant level `eeg`).
    pub eeg_participant: Option<crate::eeg_input::EegSourceArgs>,
    /// The default study protocol (`[study]`).
    pub study: crate::study::StudyProtocol,
}

/// A closed-set name as the configuration spells it (for command-line flags that override a
/// key): the error lists the names serde accepts.
///
/// # Errors
/// serde's "unknown variant" message.
pub fn parse_name<T: serde::de::DeserializeOwned>(text: &str) -> Result<T, String> {
    T::deserialize(serde::de::value::StrDeserializer::<serde::de::value::Error>::new(text))
        .map_err(|e| e.to_string())
}

fn merge(base: &mut toml::Value, overlay: toml::Value) {
    match (base, overlay) {
        (toml::Value::Table(base), toml::Value::Table(overlay)) => {
            for (key, value) in overlay {
                match base.get_mut(&key) {
                    Some(existing) => merge(existing, value),
                    None => {
                        base.insert(key, value);
                    }
                }
            }
        }
        (base, overlay) => *base = overlay,
    }
}

fn parse_value(text: &str, origin: &str) -> Result<toml::Value, ConfigError> {
    text.parse::<toml::Table>()
        .map(toml::Value::Table)
        .map_err(|e| ConfigError::Parse {
            origin: origin.to_owned(),
            message: e.to_string(),
        })
}
fn invalid(key: &'static str, message: impl Into<String>) -> ConfigError {
    ConfigError::Invalid {
        key,
        message: message.into(),
    }
}

impl Config {
    /// Parses the defaults layered with `overlay_toml` (text and name of a user file).
    ///
    /// # Errors
    /// [`ConfigError::Parse`] for malformed TOML or unknown keys.
    pub fn from_layers(overlay_toml: Option<(&str, &str)>) -> Result<Self, ConfigError> {
        let mut value = parse_value(DEFAULT_TOML, "config/default.toml")?;
        let mut origin = "config/default.toml".to_owned();
        if let Some((text, name)) = overlay_toml {
            merge(&mut value, parse_value(text, name)?);
            origin = name.to_owned();
        }
        // toml names the key of a refused value (`in `control.law``), and serde lists the names
        // a closed-set key accepts.
        value
            .try_into()
            .map_err(|e: toml::de::Error| ConfigError::Parse {
                origin,
                message: e.to_string(),
            })
    }

    /// Loads the defaults, layered with the file at `path` if given.
    ///
    /// # Errors
    /// [`ConfigError`] if the file cannot be read or parsed.
    pub fn load(path: Option<&Path>) -> Result<Self, ConfigError> {
        match path {
            None => Self::from_layers(None),
            Some(path) => {
                let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
                    path: path.to_owned(),
                    source,
                })?;
                Self::from_layers(Some((&text, &path.display().to_string())))
            }
        }
    }

    fn section<T: serde::de::DeserializeOwned>(
        table: &toml::Value,
        name: &str,
        key: &'static str,
    ) -> Result<T, ConfigError> {
        let v = table
            .get(name)
            .cloned()
            .unwrap_or_else(|| toml::Value::Table(Default::default()));
        v.try_into()
            .map_err(|e: toml::de::Error| invalid(key, e.to_string()))
    }

    /// Names every sub-table of `[{group}.*]` that is not a known device section.
    fn only_sections(
        table: &toml::Value,
        group: &'static str,
        known: &[&str],
    ) -> Result<(), ConfigError> {
        let toml::Value::Table(t) = table else {
            return Err(invalid(
                group,
                format!("`{group}` must be a table of device sections"),
            ));
        };
        match t.keys().find(|k| !known.contains(&k.as_str())) {
            None => Ok(()),
            Some(k) => Err(invalid(
                group,
                format!(
                    "unknown section `[{group}.{k}]` (known: {})",
                    known
                        .iter()
                        .map(|n| format!("[{group}.{n}]"))
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            )),
        }
    }

    /// The configuration as JSON with the token removed.
    pub fn effective_json(&self) -> serde_json::Value {
        let mut copy = self.clone();
        copy.server.token = if copy.server.token.is_empty() {
            String::new()
        } else {
            "<redacted>".into()
        };
        serde_json::to_value(copy).unwrap_or(serde_json::Value::Null)
    }
}
