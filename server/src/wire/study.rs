//! Studies: step specs, requests and state.

use super::*;

fn study_step_kind_schema() -> utoipa::openapi::Object {
    string_enum::<StudyStepKind>(
        false,
        "A session kind (the step records one session), `train` (trains the decoder from the \
         study's calibration steps) or `accept` (uses that training online, after its go/no-go).",
    )
}

/// One step of a study protocol: what it runs and with which settings. The same table in the
/// configuration (`[[study.steps]]`) and in `POST /api/study`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct StudyStepSpec {
    /// Name of the step, unique in the protocol (`[a-z0-9_]`, 1–32 characters).
    #[schema(pattern = "^[a-z0-9_]{1,32}$")]
    pub id: String,
    /// What the step does.
    #[schema(schema_with = study_step_kind_schema)]
    #[serde(deserialize_with = "names::one")]
    pub kind: StudyStepKind,
    /// Calibration steps: trials per class, 2..=500 (default: `[calibration] trials_per_class`).
    #[schema(minimum = 2, maximum = 500)]
    #[serde(default, deserialize_with = "integral::option")]
    pub trials_per_class: Option<usize>,
    /// Session steps: seed (calibration trial order, random setpoints).
    #[serde(default, deserialize_with = "integral::option")]
    pub seed: Option<u64>,
    /// Setpoint steps: `paper` (default) or `random`.
    #[schema(schema_with = setpoints_schema)]
    #[serde(default, deserialize_with = "names::option")]
    pub setpoints: Option<Setpoints>,
    /// Setpoint steps: seconds per setpoint, in [1, 3600] (default 60).
    #[schema(minimum = 1.0, maximum = 3600.0)]
    #[serde(default)]
    pub step_secs: Option<f64>,
    /// ADL steps: time limit, s, positive (default 120).
    #[schema(exclusive_minimum = 0.0)]
    #[serde(default)]
    pub duration_secs: Option<f64>,
    /// Train steps: the pipeline (as `POST /api/train`).
    #[schema(schema_with = pipeline_schema)]
    #[serde(default, deserialize_with = "names::option")]
    pub pipeline: Option<PipelineChoice>,
    /// Train steps: the paper pipeline's LDA.
    #[schema(schema_with = lda_schema)]
    #[serde(default, deserialize_with = "names::option")]
    pub lda: Option<Lda>,
    /// Train steps: the mains notch.
    #[schema(schema_with = mains_schema)]
    #[serde(default, deserialize_with = "names::option")]
    pub mains: Option<Mains>,
    /// Train steps: the LDAs' class priors.
    #[schema(schema_with = prior_schema)]
    #[serde(default, deserialize_with = "names::option")]
    pub prior: Option<ClassPrior>,
}

/// `POST /api/study`: start a study for a participant.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct StartStudyRequest {
    /// The participant's code: letters and digits, 1–16 (BIDS `sub-<code>`). Nothing else about
    /// the person is stored.
    #[schema(pattern = "^[A-Za-z0-9]{1,16}$")]
    pub participant: String,
    /// The protocol's name (default: `[study] name`).
    #[schema(pattern = "^[A-Za-z0-9_-]{1,32}$")]
    #[serde(default)]
    pub protocol: Option<String>,
    /// The ordered steps (default: `[study] steps`, the paper's seven). A `train` step needs a
    /// calibration step before it, an `accept` step a `train` step before it.
    #[schema(min_items = 1, max_items = 32)]
    #[serde(default)]
    pub steps: Option<Vec<StudyStepSpec>>,
}

/// A study protocol: `GET /api/study/protocol` (the configured default, `[study]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct StudyProtocolMsg {
    /// The protocol's name.
    pub name: String,
    /// The ordered steps.
    pub steps: Vec<StudyStepSpec>,
}

/// `POST /api/study/next`: run the next step, named (a page showing an old state cannot run
/// another step than the one it shows).
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct StudyNextRequest {
    /// The step's id; it must be the next one.
    pub step: String,
    /// Accept steps: accept a training whose go/no-go says no-go (a classifier at chance).
    #[serde(default)]
    pub accept_anyway: bool,
}

/// `POST /api/study/skip`: skip the next step, saying why.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct StudySkipRequest {
    /// The step's id; it must be the next one and not running.
    pub step: String,
    /// Why (recorded with the study), 1–500 characters.
    #[schema(min_length = 1, max_length = 500)]
    pub reason: String,
}

/// One step of a study as it stands.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct StudyStepMsg {
    /// What the step runs.
    pub spec: StudyStepSpec,
    /// `pending`, `running` (its session records), `done` or `skipped`.
    #[schema(value_type = String)]
    pub status: StepStatus,
    /// Session folders recorded for this step, oldest first (an attempt cut short stays
    /// listed; the last one is the step's session once done).
    pub sessions: Vec<String>,
    /// Train steps: the training (`GET /api/train/{id}`).
    pub training_id: Option<String>,
    /// Train steps: the paper's thresholds met.
    pub meets_paper_thresholds: Option<bool>,
    /// Train steps: the go/no-go: `go`, or `no-go` when a classifier is at chance.
    #[schema(value_type = Option<String>)]
    pub go: Option<Go>,
    /// Accept steps: accepted although the go/no-go said no-go.
    pub accepted_anyway: Option<bool>,
    /// Skipped steps: the experimenter's reason.
    pub skip_reason: Option<String>,
    /// What happened last (an attempt cut short, a training lost with a restart).
    pub note: Option<String>,
    /// When it was done or skipped, RFC 3339 UTC.
    pub finished_utc: Option<String>,
}

/// Where a study step stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StepStatus {
    /// Not run yet (or its session was cut short).
    #[default]
    Pending,
    /// Its session is recording.
    Running,
    /// Done.
    Done,
    /// Skipped, with a reason.
    Skipped,
}

impl Closed for StepStatus {
    const WHAT: &'static str = "status";
    const ALL: &'static [Self] = &[Self::Pending, Self::Running, Self::Done, Self::Skipped];
}

impl StepStatus {
    /// Done or skipped: the study has moved past it.
    pub fn is_finished(self) -> bool {
        matches!(self, Self::Done | Self::Skipped)
    }
}

/// A train step's go/no-go.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Go {
    /// Every classifier above chance.
    #[serde(rename = "go")]
    Go,
    /// A classifier at chance.
    #[serde(rename = "no-go")]
    NoGo,
}

/// A study: one participant's sessions along a protocol.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct StudyMsg {
    /// The study's id (its file `studies/<id>.json` under the recordings folder).
    pub id: String,
    /// The participant's code.
    pub participant: String,
    /// The protocol's name.
    pub protocol: String,
    /// Wall-clock start, RFC 3339 UTC.
    pub started_utc: String,
    /// The steps, in order.
    pub steps: Vec<StudyStepMsg>,
    /// Index of the step to run next (or running), null once every step is done or skipped.
    pub next: Option<usize>,
    /// Every step done or skipped.
    pub complete: bool,
}
