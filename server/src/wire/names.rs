//! Closed sets of names in requests: each an enum whose serde name is its one spelling. The
//! OpenAPI `enum` lists, the parsing and the refusal messages are all made from [`Closed::ALL`].

use softbci_core::control::LmStop;
use softbci_core::decode::LdaKind;
use softbci_core::engine::FaultSource;

pub use crate::record::SessionStatus;

use super::*;

/// A closed set of names.
pub trait Closed: Sized + Copy + PartialEq + Serialize + 'static {
    /// What the names are of, as a refusal says it (`session kind`, `prior`).
    const WHAT: &'static str;
    /// Every value, in the order the OpenAPI document lists them.
    const ALL: &'static [Self];

    /// The value's name: its serde spelling.
    fn name(self) -> String {
        name_of(&self)
    }

    /// Every name, in [`Closed::ALL`]'s order.
    fn names() -> Vec<String> {
        Self::ALL.iter().map(|v| v.name()).collect()
    }

    /// The value named exactly `text`.
    ///
    /// # Errors
    /// `unknown {WHAT} "{text}": use …` listing every name.
    fn parse(text: &str) -> Result<Self, String> {
        Self::ALL
            .iter()
            .copied()
            .find(|v| v.name() == text)
            .ok_or_else(|| {
                format!(
                    "unknown {} {text:?}: use {}",
                    Self::WHAT,
                    Self::names().join(", ")
                )
            })
    }
}

/// The serde spelling of a value that serializes as a string (empty for any other).
pub fn name_of<T: Serialize>(value: &T) -> String {
    serde_json::to_value(value)
        .ok()
        .and_then(|v| v.as_str().map(str::to_owned))
        .unwrap_or_default()
}

/// `deserialize_with` for a required closed-set field.
pub(crate) fn one<'de, D: serde::Deserializer<'de>, T: Closed>(d: D) -> Result<T, D::Error> {
    T::parse(&String::deserialize(d)?).map_err(serde::de::Error::custom)
}

/// `deserialize_with` for an optional closed-set field (`null` or absent: none).
pub(crate) fn option<'de, D: serde::Deserializer<'de>, T: Closed>(
    d: D,
) -> Result<Option<T>, D::Error> {
    Option::<String>::deserialize(d)?
        .map(|s| T::parse(&s).map_err(serde::de::Error::custom))
        .transpose()
}

/// What a session runs (`POST /api/sessions`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SessionKind {
    /// Graz motor-imagery calibration.
    ImageryCalibration,
    /// Graz jaw-clench calibration.
    JawCalibration,
    /// Free control (the default).
    #[default]
    FreeControl,
    /// Setpoint regulation.
    SetpointRegulation,
    /// Setpoint regulation driven by the privileged controller.
    PrivilegedBaseline,
    /// The ADL button task.
    AdlTask,
}

impl Closed for SessionKind {
    const WHAT: &'static str = "session kind";
    const ALL: &'static [Self] = &[
        Self::ImageryCalibration,
        Self::JawCalibration,
        Self::FreeControl,
        Self::SetpointRegulation,
        Self::PrivilegedBaseline,
        Self::AdlTask,
    ];
}

impl SessionKind {
    /// A calibration session.
    pub fn is_calibration(self) -> bool {
        matches!(self, Self::ImageryCalibration | Self::JawCalibration)
    }

    /// A setpoint run.
    pub fn is_setpoint(self) -> bool {
        matches!(self, Self::SetpointRegulation | Self::PrivilegedBaseline)
    }
}

/// What a study step does: records a session, trains the decoder or accepts that training.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StudyStepKind {
    /// Records one session of this kind.
    Session(SessionKind),
    /// Trains the decoder from the study's calibration steps.
    Train,
    /// Uses that training online, after its go/no-go.
    Accept,
}

impl Serialize for StudyStepKind {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Self::Session(k) => k.serialize(s),
            Self::Train => s.serialize_str("train"),
            Self::Accept => s.serialize_str("accept"),
        }
    }
}

impl Closed for StudyStepKind {
    const WHAT: &'static str = "kind";
    const ALL: &'static [Self] = &[
        Self::Session(SessionKind::ImageryCalibration),
        Self::Session(SessionKind::JawCalibration),
        Self::Session(SessionKind::FreeControl),
        Self::Session(SessionKind::SetpointRegulation),
        Self::Session(SessionKind::PrivilegedBaseline),
        Self::Session(SessionKind::AdlTask),
        Self::Train,
        Self::Accept,
    ];
}

impl StudyStepKind {
    /// The session kind, for a step that records a session.
    pub fn session(self) -> Option<SessionKind> {
        match self {
            Self::Session(k) => Some(k),
            Self::Train | Self::Accept => None,
        }
    }
}

/// Which setpoints a setpoint run steps through.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Setpoints {
    /// The original nine (the default).
    #[default]
    Paper,
    /// A random sequence (the request's seed).
    Random,
}

impl Closed for Setpoints {
    const WHAT: &'static str = "setpoints";
    const ALL: &'static [Self] = &[Self::Paper, Self::Random];
}

/// The paper pipeline's LDA as a training request names it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Lda {
    /// OpenViBE-like LDA ([`LdaKind::Plain`], the default).
    #[default]
    Plain,
    /// Ledoit–Wolf ([`LdaKind::LedoitWolf`]).
    Shrinkage,
}

impl Closed for Lda {
    const WHAT: &'static str = "lda";
    const ALL: &'static [Self] = &[Self::Plain, Self::Shrinkage];
}

impl From<Lda> for LdaKind {
    fn from(lda: Lda) -> Self {
        match lda {
            Lda::Plain => Self::Plain,
            Lda::Shrinkage => Self::LedoitWolf,
        }
    }
}

/// The mains notch of a training.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub enum Mains {
    /// The line found in the calibration EEG (none if neither 50 nor 60 Hz stands out).
    #[default]
    #[serde(rename = "auto")]
    Auto,
    /// 50 Hz.
    #[serde(rename = "50")]
    Hz50,
    /// 60 Hz.
    #[serde(rename = "60")]
    Hz60,
    /// No notch.
    #[serde(rename = "off")]
    Off,
}

impl Closed for Mains {
    const WHAT: &'static str = "mains";
    const ALL: &'static [Self] = &[Self::Auto, Self::Hz50, Self::Hz60, Self::Off];
}

impl Closed for Axis {
    const WHAT: &'static str = "axis";
    const ALL: &'static [Self] = &[Self::X, Self::Y];
}

impl Closed for ClassPrior {
    const WHAT: &'static str = "prior";
    const ALL: &'static [Self] = &[Self::Balanced, Self::Empirical];
}

impl Closed for PipelineChoice {
    const WHAT: &'static str = "pipeline";
    const ALL: &'static [Self] = &[Self::Paper, Self::Riemann, Self::Auto, Self::Shrinkage];
}

impl std::fmt::Display for SessionKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.pad(&self.name())
    }
}

impl std::fmt::Display for SessionStatus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.pad(&self.name())
    }
}

impl Closed for SessionStatus {
    const WHAT: &'static str = "session status";
    const ALL: &'static [Self] = &[
        Self::Recording,
        Self::Complete,
        Self::Incomplete,
        Self::NotRecorded,
    ];
}

impl Closed for FaultSource {
    const WHAT: &'static str = "fault source";
    const ALL: &'static [Self] = &[Self::Servos, Self::Mocap, Self::Eeg, Self::Labels];
}

impl Closed for LmStop {
    const WHAT: &'static str = "LM stop";
    const ALL: &'static [Self] = &[
        Self::GradientTolerance,
        Self::MaxIterations,
        Self::Stationary,
    ];
}

#[cfg(test)]
mod tests {
    use softbci_core::bmi::NoMotion;
    use softbci_core::engine::HoldKind;
    use softbci_core::experiment::graz::CueClass;
    use softbci_core::quality::QualityStatus;

    use super::*;

    fn names<T: Serialize>(all: &[T]) -> Vec<String> {
        all.iter().map(name_of).collect()
    }

    /// The core enums the wire uses as themselves: a rename in core fails here, not in a browser.
    #[test]
    fn core_enums_on_the_wire_keep_the_protocols_names() {
        assert_eq!(Axis::names(), ["x", "y"]);
        assert_eq!(ClassPrior::names(), ["balanced", "empirical"]);
        assert_eq!(
            PipelineChoice::names(),
            ["paper", "riemann", "auto", "shrinkage"]
        );
        assert_eq!(FaultSource::names(), ["servos", "mocap", "eeg", "labels"]);
        assert_eq!(
            LmStop::names(),
            ["gradient_tolerance", "max_iterations", "stationary"]
        );
        assert_eq!(names(&HoldKind::ALL), ["no_eeg", "no_labels", "no_pose"]);
        for k in HoldKind::ALL {
            assert_eq!(names(&[k]), [k.as_str()]);
        }
        assert_eq!(
            names(&[
                CueClass::Rest,
                CueClass::Imagery,
                CueClass::Relax,
                CueClass::Clench
            ]),
            ["rest", "imagery", "relax", "clench"]
        );
        // The trainer's classes are the cue classes; a report written before the two were one
        // enum says `no_clench` and still reads.
        assert_eq!(
            serde_json::from_str::<CueClass>("\"no_clench\"").unwrap(),
            CueClass::Relax
        );
        assert_eq!(
            names(&[
                QualityStatus::Unknown,
                QualityStatus::Good,
                QualityStatus::Warn,
                QualityStatus::Bad
            ]),
            ["unknown", "good", "warn", "bad"]
        );
        assert_eq!(
            names(&[
                NoMotion::Clenching,
                NoMotion::DeadBand,
                NoMotion::AtWorkspaceBoundary
            ]),
            ["clenching", "dead_band", "at_workspace_boundary"]
        );
    }

    #[test]
    fn a_name_parses_exactly_and_a_refusal_lists_every_name() {
        for k in StudyStepKind::ALL {
            assert_eq!(StudyStepKind::parse(&k.name()), Ok(*k));
        }
        assert_eq!(Mains::parse("50"), Ok(Mains::Hz50));
        assert_eq!(
            SessionKind::parse("FREE_CONTROL").unwrap_err(),
            "unknown session kind \"FREE_CONTROL\": use imagery_calibration, jaw_calibration, \
             free_control, setpoint_regulation, privileged_baseline, adl_task"
        );
        assert!(<PipelineChoice as Closed>::parse("riemannian").is_err());
    }
}
