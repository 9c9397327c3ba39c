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
    pub kind: String,
    /// Annotation text as written to the EDF+ recording.
    pub text: String,
    /// Details (class, index, setpoint, axis, …).
    pub detail: serde_json::Value,
}

impl From<&Marker> for MarkerMsg {
    fn from(m: &Marker) -> Self {
        use serde_json::json;
        let (kind, detail) = match &m.kind {
            MarkerKind::Graz { event } => match event {
                GrazEvent::RunStart => ("run_start", json!({})),
                GrazEvent::Fixation { trial } => ("fixation", json!({ "trial": trial })),
                GrazEvent::Beep { trial } => ("beep", json!({ "trial": trial })),
                GrazEvent::Cue { trial, class } => {
                    ("cue", json!({ "trial": trial, "class": class }))
                }
                GrazEvent::CueOff { trial } => ("cue_off", json!({ "trial": trial })),
                GrazEvent::TrialEnd { trial } => ("trial_end", json!({ "trial": trial })),
                GrazEvent::RunEnd => ("run_end", json!({})),
            },
            MarkerKind::ProtocolStarted { name } => ("protocol_started", json!({ "name": name })),
            MarkerKind::ProtocolEnded { name, completed } => (
                "protocol_ended",
                json!({ "name": name, "completed": completed }),
            ),
            MarkerKind::StepStarted { index, setpoint_m } => (
                "step_started",
                json!({ "index": index, "setpoint_m": setpoint_m }),
            ),
            MarkerKind::AxisChanged { axis, by_jaw } => {
                ("axis_changed", json!({ "axis": axis, "by_jaw": by_jaw }))
            }
            MarkerKind::EStop => ("estop", json!({})),
            MarkerKind::Resumed => ("resumed", json!({})),
            MarkerKind::Fault { source, message } => (
                "fault",
                json!({ "source": format!("{source:?}").to_lowercase(), "message": message }),
            ),
            MarkerKind::GainsChanged => ("gains_changed", json!({})),
            MarkerKind::PlannerChanged => ("planner_changed", json!({})),
            MarkerKind::Decoder { loaded } => ("decoder", json!({ "loaded": loaded })),
            MarkerKind::Hold { what, active } => {
                ("hold", json!({ "what": what.as_str(), "active": active }))
            }
            MarkerKind::PresetChanged { name, by_jaw } => (
                "preset_changed",
                json!({ "name": &**name, "by_jaw": by_jaw }),
            ),
            MarkerKind::PresetLock { locked } => ("preset_lock", json!({ "locked": locked })),
            MarkerKind::PresetsEdited => ("presets_edited", json!({})),
            MarkerKind::Contact {
                in_contact,
                normal_rad,
            } => (
                "contact",
                json!({ "in_contact": in_contact, "normal_rad": normal_rad }),
            ),
        };
        Self {
            t_secs: m.t_secs,
            kind: kind.into(),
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
            format!("fault/{}", format!("{source:?}").to_lowercase())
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
