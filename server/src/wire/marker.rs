//! Timeline markers on `/ws` and their EDF+ annotation text.

use super::*;

/// A timeline marker as pushed on `/ws`.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct MarkerMsg {
    /// Engine time, s.
    pub t_secs: f64,
    /// Marker kind (`cue`, `fixation`, `beep`, `cue_off`, `trial_end`, `run_start`, `run_end`,
    /// `protocol_started`, `protocol_ended`, `step_started`, `axis_changed`, `estop`, `resumed`,
    /// `fault`, `gains_changed`, `planner_changed`, `decoder`, `hold`, `preset_changed`,
    /// `preset_lock`, `presets_edited`, `contact`).
    #[schema(value_type = String)]
    pub kind: MarkerName,
    /// Annotation text as written to the EDF+ recording.
    pub text: String,
    /// Details (class, index, setpoint, axis, …).
    pub detail: serde_json::Value,
}

/// What a timeline marker marks (its `kind` on `/ws`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MarkerName {
    /// A Graz cue.
    Cue,
    /// A Graz fixation cross.
    Fixation,
    /// A Graz beep.
    Beep,
    /// A Graz cue ends.
    CueOff,
    /// A Graz trial ends.
    TrialEnd,
    /// A Graz run starts.
    RunStart,
    /// A Graz run ends.
    RunEnd,
    /// A protocol starts.
    ProtocolStarted,
    /// A protocol ends.
    ProtocolEnded,
    /// A setpoint step starts.
    StepStarted,
    /// The active axis changed.
    AxisChanged,
    /// Emergency stop.
    Estop,
    /// Resumed after a stop.
    Resumed,
    /// A device fault.
    Fault,
    /// The impedance gains changed.
    GainsChanged,
    /// The planner settings changed.
    PlannerChanged,
    /// A decoder was loaded or unloaded.
    Decoder,
    /// An attractor hold began or ended.
    Hold,
    /// The active stiffness preset changed.
    PresetChanged,
    /// The presets were locked or unlocked.
    PresetLock,
    /// The presets were edited.
    PresetsEdited,
    /// Contact began or ended.
    Contact,
}

impl From<&Marker> for MarkerMsg {
    fn from(m: &Marker) -> Self {
        use serde_json::json;
        let (kind, detail) = match &m.kind {
            MarkerKind::Graz { event } => match event {
                GrazEvent::RunStart => (MarkerName::RunStart, json!({})),
                GrazEvent::Fixation { trial } => (MarkerName::Fixation, json!({ "trial": trial })),
                GrazEvent::Beep { trial } => (MarkerName::Beep, json!({ "trial": trial })),
                GrazEvent::Cue { trial, class } => {
                    (MarkerName::Cue, json!({ "trial": trial, "class": class }))
                }
                GrazEvent::CueOff { trial } => (MarkerName::CueOff, json!({ "trial": trial })),
                GrazEvent::TrialEnd { trial } => (MarkerName::TrialEnd, json!({ "trial": trial })),
                GrazEvent::RunEnd => (MarkerName::RunEnd, json!({})),
            },
            MarkerKind::ProtocolStarted { name } => {
                (MarkerName::ProtocolStarted, json!({ "name": name }))
            }
            MarkerKind::ProtocolEnded { name, completed } => (
                MarkerName::ProtocolEnded,
                json!({ "name": name, "completed": completed }),
            ),
            MarkerKind::StepStarted { index, setpoint_m } => (
                MarkerName::StepStarted,
                json!({ "index": index, "setpoint_m": setpoint_m }),
            ),
            MarkerKind::AxisChanged { axis, by_jaw } => (
                MarkerName::AxisChanged,
                json!({ "axis": axis, "by_jaw": by_jaw }),
            ),
            MarkerKind::EStop => (MarkerName::Estop, json!({})),
            MarkerKind::Resumed => (MarkerName::Resumed, json!({})),
            MarkerKind::Fault { source, message } => (
                MarkerName::Fault,
                json!({ "source": source, "message": message }),
            ),
            MarkerKind::GainsChanged => (MarkerName::GainsChanged, json!({})),
            MarkerKind::PlannerChanged => (MarkerName::PlannerChanged, json!({})),
            MarkerKind::Decoder { loaded } => (MarkerName::Decoder, json!({ "loaded": loaded })),
            MarkerKind::Hold { what, active } => (
                MarkerName::Hold,
                json!({ "what": what.as_str(), "active": active }),
            ),
            MarkerKind::PresetChanged { name, by_jaw } => (
                MarkerName::PresetChanged,
                json!({ "name": &**name, "by_jaw": by_jaw }),
            ),
            MarkerKind::PresetLock { locked } => {
                (MarkerName::PresetLock, json!({ "locked": locked }))
            }
            MarkerKind::PresetsEdited => (MarkerName::PresetsEdited, json!({})),
            MarkerKind::Contact {
                in_contact,
                normal_rad,
            } => (
                MarkerName::Contact,
                json!({ "in_contact": in_contact, "normal_rad": normal_rad }),
            ),
        };
        Self {
            t_secs: m.t_secs,
            kind,
            text: annotation_text(&m.kind),
            detail,
        }
    }
}

/// The annotation text of a marker in EDF+ recordings (what MNE shows as the description).
pub fn annotation_text(kind: &MarkerKind) -> String {
    match kind {
        MarkerKind::Graz { event } => event.annotation().into(),
        MarkerKind::ProtocolStarted { name } => format!("protocol/start/{name}"),
        MarkerKind::ProtocolEnded { name, completed } => {
            format!(
                "protocol/{}/{name}",
                if *completed { "end" } else { "stop" }
            )
        }
        MarkerKind::StepStarted { index, .. } => format!("setpoint/step/{index}"),
        MarkerKind::AxisChanged { axis, .. } => format!("axis/{}", axis.name()),
        MarkerKind::EStop => "estop".into(),
        MarkerKind::Resumed => "resume".into(),
        MarkerKind::Fault { source, .. } => {
            format!("fault/{}", source.name())
        }
        MarkerKind::GainsChanged => "impedance".into(),
        MarkerKind::PlannerChanged => "planner".into(),
        MarkerKind::Decoder { loaded } => if *loaded {
            "decoder/load"
        } else {
            "decoder/unload"
        }
        .into(),
        MarkerKind::Hold { what, active } => format!(
            "hold/{}/{}",
            what.as_str(),
            if *active { "on" } else { "off" }
        ),
        MarkerKind::PresetChanged { name, by_jaw } => {
            format!("preset/{name}/{}", if *by_jaw { "jaw" } else { "operator" })
        }
        MarkerKind::PresetLock { locked } => if *locked {
            "preset/lock"
        } else {
            "preset/unlock"
        }
        .into(),
        MarkerKind::PresetsEdited => "preset/edit".into(),
        MarkerKind::Contact { in_contact, .. } => if *in_contact {
            "contact/on"
        } else {
            "contact/off"
        }
        .into(),
    }
}
