//! Studies: one participant's sessions along an ordered protocol (the paper's seven steps by
//! default: calibrate imagery, calibrate jaw, train, accept, setpoint regulation, privileged
//! baseline, ADL).
//!
//! A study is bookkeeping about sessions, not Engine state: each session step starts an ordinary
//! session (through the control loop's `StartSession` request, so everything the Engine does is
//! journalled as usual) whose manifest carries the participant and the step; a train step trains
//! from the study's calibration sessions; an accept step loads that training (after its
//! go/no-go). The study itself is a JSON file `studies/<id>.json` under the recordings folder,
//! rewritten (temporary file + rename) after every change, so it survives a console restart;
//! the sessions it lists are never touched.
//!
//! Nothing about the person is stored beyond the code the experimenter types.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::record::{Manifest, SessionStatus, UtcTime};
use crate::wire::{
    Closed, SessionKind, StepStatus, StudyMsg, StudyStepKind, StudyStepMsg, StudyStepSpec,
};

/// A protocol: its name and ordered steps.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StudyProtocol {
    /// Name (`[A-Za-z0-9_-]`, 1–32).
    pub name: String,
    /// The steps.
    pub steps: Vec<StudyStepSpec>,
}

/// The longest participant code.
pub const MAX_PARTICIPANT_LEN: usize = 16;
/// The most steps a protocol may have.
pub const MAX_STEPS: usize = 32;

/// Whether `code` is a participant code: ASCII letters and digits, 1–16 (a BIDS label, so
/// `softbci export bids` can name the subject `sub-<code>`).
pub fn is_participant_code(code: &str) -> bool {
    (1..=MAX_PARTICIPANT_LEN).contains(&code.len())
        && code.chars().all(|c| c.is_ascii_alphanumeric())
}

/// The message for a code that is not one.
pub fn participant_error(code: &str) -> String {
    format!(
        "participant {code:?} is not a participant code: 1–{MAX_PARTICIPANT_LEN} letters and \
         digits (e.g. P01), nothing else about the person"
    )
}

fn is_calibration(kind: StudyStepKind) -> bool {
    kind.session().is_some_and(SessionKind::is_calibration)
}

fn is_setpoint(kind: StudyStepKind) -> bool {
    kind.session().is_some_and(SessionKind::is_setpoint)
}

/// Checks a protocol: names, kinds, settings in range and used by their kind, and the order
/// (a train step after a calibration step, an accept step after a train step).
///
/// # Errors
/// What is wrong, naming the step.
pub fn validate_protocol(p: &StudyProtocol) -> Result<(), String> {
    let n = &p.name;
    if !(1..=32).contains(&n.len())
        || !n
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
    {
        return Err(format!(
            "protocol name {n:?}: 1–32 letters, digits, `_` or `-`"
        ));
    }
    if p.steps.is_empty() || p.steps.len() > MAX_STEPS {
        return Err(format!(
            "a protocol has 1–{MAX_STEPS} steps, got {}",
            p.steps.len()
        ));
    }
    let mut seen_calibration = false;
    let mut seen_train = false;
    for (i, s) in p.steps.iter().enumerate() {
        let id = &s.id;
        let at = |m: String| format!("step {} ({id:?}): {m}", i + 1);
        if !(1..=32).contains(&id.len())
            || !id
                .chars()
                .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_')
        {
            return Err(at("an id is 1–32 of `a-z`, `0-9`, `_`".into()));
        }
        if p.steps[..i].iter().any(|o| o.id == *id) {
            return Err(at("the id is used by an earlier step".into()));
        }
        let kind = s.kind;
        let unused = |name: &str, set: bool, used: bool| {
            if set && !used {
                Err(at(format!(
                    "{name} does not apply to a {} step",
                    kind.name()
                )))
            } else {
                Ok(())
            }
        };
        unused(
            "trials_per_class",
            s.trials_per_class.is_some(),
            is_calibration(kind),
        )?;
        unused(
            "seed",
            s.seed.is_some(),
            is_calibration(kind) || is_setpoint(kind),
        )?;
        unused("setpoints", s.setpoints.is_some(), is_setpoint(kind))?;
        unused("step_secs", s.step_secs.is_some(), is_setpoint(kind))?;
        unused(
            "duration_secs",
            s.duration_secs.is_some(),
            kind == StudyStepKind::Session(SessionKind::AdlTask),
        )?;
        let train = kind == StudyStepKind::Train;
        unused("pipeline", s.pipeline.is_some(), train)?;
        unused("lda", s.lda.is_some(), train)?;
        unused("mains", s.mains.is_some(), train)?;
        unused("prior", s.prior.is_some(), train)?;
        if let Some(t) = s.trials_per_class
            && !(2..=500).contains(&t)
        {
            return Err(at(format!("trials_per_class must be in 2..=500, got {t}")));
        }
        if let Some(v) = s.step_secs
            && !(v.is_finite() && (1.0..=3600.0).contains(&v))
        {
            return Err(at(format!("step_secs must be in [1, 3600], got {v}")));
        }
        if let Some(v) = s.duration_secs
            && !(v.is_finite() && v > 0.0)
        {
            return Err(at(format!("duration_secs must be positive, got {v}")));
        }
        match kind {
            StudyStepKind::Train if !seen_calibration => {
                return Err(at("a train step needs a calibration step before it".into()));
            }
            StudyStepKind::Accept if !seen_train => {
                return Err(at("an accept step needs a train step before it".into()));
            }
            _ => {}
        }
        seen_calibration |= is_calibration(kind);
        seen_train |= train;
    }
    Ok(())
}

/// A new study (every step pending).
pub fn new_study(id: String, participant: String, protocol: StudyProtocol) -> StudyMsg {
    let mut s = StudyMsg {
        id,
        participant,
        protocol: protocol.name,
        started_utc: UtcTime::now().rfc3339(),
        steps: protocol
            .steps
            .into_iter()
            .map(|spec| StudyStepMsg {
                spec,
                status: StepStatus::Pending,
                sessions: Vec::new(),
                training_id: None,
                meets_paper_thresholds: None,
                go: None,
                accepted_anyway: None,
                skip_reason: None,
                note: None,
                finished_utc: None,
            })
            .collect(),
        next: None,
        complete: false,
    };
    update_next(&mut s);
    s
}

/// Recomputes `next` and `complete` from the steps.
pub fn update_next(s: &mut StudyMsg) {
    s.next = s.steps.iter().position(|st| !st.status.is_finished());
    s.complete = s.next.is_none();
}

/// Brings running steps up to date with their sessions: a session that closed complete makes
/// its step done; one that ended otherwise (cut by a crash, failed to open) puts the step back
/// to pending, its folder kept in the list. `active` is the session recording now. Returns
/// whether anything changed.
pub fn reconcile(s: &mut StudyMsg, recordings: &Path, active: Option<&str>) -> bool {
    let mut changed = false;
    for st in &mut s.steps {
        if st.status != StepStatus::Running {
            continue;
        }
        let Some(folder) = st.sessions.last().cloned() else {
            st.status = StepStatus::Pending;
            changed = true;
            continue;
        };
        if Some(folder.as_str()) == active {
            continue;
        }
        match Manifest::read(&recordings.join(&folder)) {
            // Still being closed (or just opened, before the state names it): still running.
            Ok(m) if m.status == SessionStatus::Recording => {}
            Ok(m) if m.status == SessionStatus::Complete => {
                st.status = StepStatus::Done;
                st.finished_utc = Some(m.ended_utc.unwrap_or_else(|| UtcTime::now().rfc3339()));
                st.note = None;
                changed = true;
            }
            other => {
                let why = match other {
                    Ok(m) => format!("ended {}", m.status),
                    Err(_) => "has no readable manifest".into(),
                };
                st.status = StepStatus::Pending;
                st.note = Some(format!("session {folder} {why}: run the step again"));
                changed = true;
            }
        }
    }
    if changed {
        update_next(s);
    }
    changed
}

/// After a console restart the trainings kept in memory are gone (and training ids start
/// again): a train step whose accept step has not run is put back to pending, to be trained
/// again from the same recorded sessions. Returns whether anything changed.
pub fn forget_trainings(s: &mut StudyMsg) -> bool {
    let mut changed = false;
    for i in 0..s.steps.len() {
        if s.steps[i].spec.kind != StudyStepKind::Train || s.steps[i].status != StepStatus::Done {
            continue;
        }
        let accept_pending = s.steps[i + 1..]
            .iter()
            .take_while(|st| st.spec.kind != StudyStepKind::Train)
            .any(|st| st.spec.kind == StudyStepKind::Accept && !st.status.is_finished());
        if accept_pending {
            let st = &mut s.steps[i];
            st.status = StepStatus::Pending;
            st.note = Some(format!(
                "the console restarted before {} was accepted: train again (the calibration \
                 sessions are kept)",
                st.training_id.take().unwrap_or_default()
            ));
            st.go = None;
            st.meets_paper_thresholds = None;
            st.finished_utc = None;
            changed = true;
        }
    }
    if changed {
        update_next(s);
    }
    changed
}

/// Why a study file could not be written or read.
#[derive(Debug, thiserror::Error)]
#[error("{}: {message}", path.display())]
pub struct StudyFileError {
    /// The file.
    pub path: PathBuf,
    /// What went wrong.
    pub message: String,
}

/// The studies folder under the recordings folder.
pub fn studies_dir(recordings: &Path) -> PathBuf {
    recordings.join("studies")
}

/// A new study id `<stamp>-<participant>[-n]` whose file does not exist yet.
pub fn new_id(recordings: &Path, participant: &str) -> String {
    let base = format!("{}-{participant}", UtcTime::now().stamp());
    let dir = studies_dir(recordings);
    (1..)
        .map(|n| {
            if n == 1 {
                base.clone()
            } else {
                format!("{base}-{n}")
            }
        })
        .find(|id| !dir.join(format!("{id}.json")).exists())
        .unwrap_or(base)
}

/// Writes `studies/<id>.json` (temporary file + rename: always a whole document on disk).
///
/// # Errors
/// [`StudyFileError`].
pub fn save(recordings: &Path, s: &StudyMsg) -> Result<(), StudyFileError> {
    let dir = studies_dir(recordings);
    let path = dir.join(format!("{}.json", s.id));
    let err = |m: String| StudyFileError {
        path: path.clone(),
        message: m,
    };
    std::fs::create_dir_all(&dir).map_err(|e| err(e.to_string()))?;
    let text = serde_json::to_string_pretty(s).map_err(|e| err(e.to_string()))?;
    let tmp = dir.join(format!(".{}.json.tmp", s.id));
    std::fs::write(&tmp, text).map_err(|e| err(e.to_string()))?;
    std::fs::rename(&tmp, &path).map_err(|e| err(e.to_string()))
}

/// The newest study under `recordings` (by id, which starts with its start time), if any.
/// Unreadable files are skipped with a warning, never removed.
pub fn load_latest(recordings: &Path) -> Option<StudyMsg> {
    let dir = studies_dir(recordings);
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .ok()?
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| {
            p.extension().is_some_and(|x| x == "json")
                && !p
                    .file_name()
                    .is_some_and(|n| n.to_string_lossy().starts_with('.'))
        })
        .collect();
    files.sort();
    files.iter().rev().find_map(|p| {
        let read = std::fs::read_to_string(p)
            .map_err(|e| e.to_string())
            .and_then(|t| serde_json::from_str::<StudyMsg>(&t).map_err(|e| e.to_string()));
        match read {
            Ok(s) => Some(s),
            Err(e) => {
                tracing::warn!(file = %p.display(), error = %e, "not a study file; skipped");
                None
            }
        }
    })
}

/// The console's studies: the current one (the newest), the default protocol, the recordings
/// folder. Every change holds the lock, so two requests never interleave.
#[derive(Debug, Clone)]
pub struct StudyStore {
    /// The current study.
    pub current: Arc<tokio::sync::Mutex<Option<StudyMsg>>>,
    /// The protocol a study gets when its request names none (`[study]`).
    pub default_protocol: Arc<StudyProtocol>,
    /// The recordings folder.
    pub recordings: PathBuf,
    /// Sessions are recorded (a study needs its sessions recorded).
    pub record: bool,
}

impl StudyStore {
    /// [`StudyStore::open`] on the settings' recordings folder, `[study]` protocol and recording
    /// switch.
    pub fn for_settings(settings: &crate::config::Settings) -> Self {
        Self::open(
            settings.recordings.clone(),
            settings.study.clone(),
            settings.record,
        )
    }

    /// Opens the store: the newest study under `recordings` becomes the current one (its
    /// trainings, gone with the previous run, to be trained again).
    pub fn open(recordings: PathBuf, default_protocol: StudyProtocol, record: bool) -> Self {
        let mut current = load_latest(&recordings);
        if let Some(s) = current.as_mut()
            && forget_trainings(s)
            && let Err(e) = save(&recordings, s)
        {
            tracing::warn!(error = %e, "cannot update the study file");
        }
        Self {
            current: Arc::new(tokio::sync::Mutex::new(current)),
            default_protocol: Arc::new(default_protocol),
            recordings,
            record,
        }
    }
}

#[cfg(test)]
mod tests {
    use softbci_core::decode::ClassPrior;

    use super::*;

    fn step(id: &str, kind: &str) -> StudyStepSpec {
        StudyStepSpec {
            id: id.into(),
            kind: StudyStepKind::parse(kind).unwrap(),
            trials_per_class: None,
            seed: None,
            setpoints: None,
            step_secs: None,
            duration_secs: None,
            pipeline: None,
            lda: None,
            mains: None,
            prior: None,
        }
    }

    #[test]
    fn participant_codes_are_letters_and_digits_only() {
        for ok in ["P01", "a", "ABCDEFGHIJKLMNOP", "007"] {
            assert!(is_participant_code(ok), "{ok}");
        }
        for bad in [
            "",
            "P 01",
            "P-01",
            "P_01",
            "ABCDEFGHIJKLMNOPQ",
            "Jöns",
            "P01\n",
            "../x",
        ] {
            assert!(!is_participant_code(bad), "{bad:?}");
        }
        // The BIDS exporter takes every code as a label.
        assert!(crate::export::bids::is_bids_label("P01"));
    }

    #[test]
    fn a_protocol_is_refused_out_of_order_or_with_settings_its_kinds_do_not_use() {
        let p = |steps: Vec<StudyStepSpec>| StudyProtocol {
            name: "t".into(),
            steps,
        };
        let cal = step("cal", "imagery_calibration");
        assert!(validate_protocol(&p(vec![cal.clone(), step("train", "train")])).is_ok());
        let e = validate_protocol(&p(vec![step("train", "train")])).unwrap_err();
        assert!(e.contains("needs a calibration step before it"), "{e}");
        let e = validate_protocol(&p(vec![cal.clone(), step("accept", "accept")])).unwrap_err();
        assert!(e.contains("needs a train step before it"), "{e}");
        let e = validate_protocol(&p(vec![cal.clone(), cal.clone()])).unwrap_err();
        assert!(e.contains("used by an earlier step"), "{e}");
        let mut adl = step("adl", "adl_task");
        adl.trials_per_class = Some(5);
        let e = validate_protocol(&p(vec![adl])).unwrap_err();
        assert!(
            e.contains("trials_per_class does not apply to a adl_task step"),
            "{e}"
        );
        // Unknown names are refused as the step is read (a request body, the configuration).
        let read = |v: serde_json::Value| {
            serde_json::from_value::<StudyStepSpec>(v)
                .unwrap_err()
                .to_string()
        };
        let e = read(serde_json::json!({"id": "x", "kind": "dance"}));
        assert!(e.contains("unknown kind"), "{e}");
        // Class priors: on train steps only, and only the two names.
        let mut train = step("train", "train");
        train.prior = Some(ClassPrior::Empirical);
        assert!(validate_protocol(&p(vec![cal.clone(), train])).is_ok());
        let e = read(serde_json::json!({"id": "train", "kind": "train", "prior": "uniform"}));
        assert!(
            e.contains("prior \"uniform\": use balanced, empirical"),
            "{e}"
        );
        let mut cal_prior = cal.clone();
        cal_prior.prior = Some(ClassPrior::Balanced);
        let e = validate_protocol(&p(vec![cal_prior])).unwrap_err();
        assert!(e.contains("prior does not apply"), "{e}");
    }

    #[test]
    fn the_default_protocol_is_the_papers_seven_steps() {
        let settings = crate::config::Config::from_layers(None)
            .unwrap()
            .validate()
            .unwrap();
        let kinds: Vec<String> = settings.study.steps.iter().map(|s| s.kind.name()).collect();
        assert_eq!(
            kinds,
            [
                "imagery_calibration",
                "jaw_calibration",
                "train",
                "accept",
                "setpoint_regulation",
                "privileged_baseline",
                "adl_task"
            ]
        );
    }

    #[test]
    fn a_configured_protocol_is_checked_like_a_requested_one() {
        let bad = "[study]\nname = \"x\"\n[[study.steps]]\nid = \"train\"\nkind = \"train\"\n";
        let e = crate::config::Config::from_layers(Some((bad, "lab.toml")))
            .unwrap()
            .validate()
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("`study`") && e.contains("needs a calibration step before it"),
            "{e}"
        );
        let unknown = "[[study.steps]]\nid = \"a\"\nkind = \"adl_task\"\nminutes = 3\n";
        let e = crate::config::Config::from_layers(Some((unknown, "lab.toml")))
            .map(|_| ())
            .unwrap_err()
            .to_string();
        assert!(e.contains("lab.toml") && e.contains("minutes"), "{e}");
    }

    #[test]
    fn a_restart_puts_an_unaccepted_training_back_to_pending() {
        let protocol = StudyProtocol {
            name: "t".into(),
            steps: vec![
                step("cal", "imagery_calibration"),
                step("train", "train"),
                step("accept", "accept"),
            ],
        };
        let mut s = new_study("x".into(), "P01".into(), protocol);
        s.steps[0].status = StepStatus::Done;
        s.steps[1].status = StepStatus::Done;
        s.steps[1].training_id = Some("training-1".into());
        update_next(&mut s);
        assert_eq!(s.next, Some(2));
        assert!(forget_trainings(&mut s));
        assert_eq!(s.next, Some(1));
        assert_eq!(s.steps[1].training_id, None);
        // Once accepted, the training stays done.
        s.steps[1].status = StepStatus::Done;
        s.steps[2].status = StepStatus::Done;
        update_next(&mut s);
        assert!(!forget_trainings(&mut s));
        assert!(s.complete);
    }
}
