//! `/api/study`: start a study for a participant, run its steps in order, skip one with a
//! reason. The bookkeeping is [`crate::study`]; a session step starts an ordinary session
//! through the control loop, a train step trains like `POST /api/train`, an accept step loads
//! the training like `POST /api/model/accept`. Every refusal leaves the study and the console
//! as they were.

use axum::{Json, extract::State};
use tokio::sync::oneshot;

use super::AppState;
use super::api::{active_folder, train_sessions, use_training};
use super::error::{ApiError, ErrorBody};
use super::extract::{ApiJson, Operator};
use crate::live::Request;
use crate::record::StudyRef;
use crate::study::{self, StudyProtocol};
use crate::wire::{
    self, Closed, Go, SessionKind, StartStudyRequest, StepStatus, StudyMsg, StudyNextRequest,
    StudySkipRequest, StudyStepKind, StudyStepMsg,
};

fn save(state: &AppState, s: &StudyMsg) -> Result<(), ApiError> {
    study::save(&state.studies.recordings, s).map_err(|e| {
        tracing::error!(error = %e, "cannot write the study file");
        ApiError::Conflict("the study file cannot be written (see the console log)".into())
    })
}

/// The current study brought up to date with its sessions (and saved if that changed it; a
/// file that cannot be written is logged, and written with the next change).
fn reconciled<'a>(state: &AppState, current: &'a mut Option<StudyMsg>) -> Option<&'a mut StudyMsg> {
    let s = current.as_mut()?;
    let active = active_folder(state);
    if study::reconcile(s, &state.studies.recordings, active.as_deref()) {
        let _ = save(state, s);
    }
    Some(s)
}

/// The current study, up to date, or 409 when there is none.
fn current_study<'a>(
    state: &AppState,
    current: &'a mut Option<StudyMsg>,
) -> Result<&'a mut StudyMsg, ApiError> {
    reconciled(state, current)
        .ok_or_else(|| ApiError::Conflict("no study: start one with POST /api/study".into()))
}

/// Makes `updated` the study (kept even if its file cannot be written: the step did change)
/// and saves it.
fn commit(state: &AppState, s: &mut StudyMsg, mut updated: StudyMsg) -> Result<StudyMsg, ApiError> {
    study::update_next(&mut updated);
    *s = updated.clone();
    save(state, &updated)?;
    Ok(updated)
}

/// The current study (null before the first): its steps, what is done, what is next.
#[utoipa::path(get, path = "/api/study", tag = "studies",
    responses((status = 200, body = Option<StudyMsg>)))]
pub(super) async fn get_study(State(state): State<AppState>) -> Json<Option<StudyMsg>> {
    let mut current = state.studies.current.lock().await;
    Json(reconciled(&state, &mut current).map(|s| s.clone()))
}

/// The protocol a study gets when its request names no steps (`[study]`; by default the
/// paper's seven steps).
#[utoipa::path(get, path = "/api/study/protocol", tag = "studies",
    responses((status = 200, body = wire::StudyProtocolMsg)))]
pub(super) async fn get_protocol(State(state): State<AppState>) -> Json<wire::StudyProtocolMsg> {
    let p = &state.studies.default_protocol;
    Json(wire::StudyProtocolMsg {
        name: p.name.clone(),
        steps: p.steps.clone(),
    })
}

/// Starts a study: a participant code and the protocol (default: the configuration's, the
/// paper's seven steps). Refused while the current study has steps left (finish or skip them).
#[utoipa::path(post, path = "/api/study", tag = "studies", request_body = StartStudyRequest,
    security(("operator" = [])),
    responses((status = 201, body = StudyMsg), (status = 401, body = ErrorBody),
        (status = 409, body = ErrorBody), (status = 422, body = ErrorBody)))]
pub(super) async fn start_study(
    _: Operator,
    State(state): State<AppState>,
    ApiJson(req): ApiJson<StartStudyRequest>,
) -> Result<(axum::http::StatusCode, Json<StudyMsg>), ApiError> {
    if !study::is_participant_code(&req.participant) {
        return Err(ApiError::Invalid(study::participant_error(
            &req.participant,
        )));
    }
    let default = &state.studies.default_protocol;
    let protocol = StudyProtocol {
        name: req.protocol.unwrap_or_else(|| default.name.clone()),
        steps: req.steps.unwrap_or_else(|| default.steps.clone()),
    };
    study::validate_protocol(&protocol).map_err(ApiError::Invalid)?;
    let mut current = state.studies.current.lock().await;
    if let Some(s) = reconciled(&state, &mut current)
        && !s.complete
    {
        let next = s.next.map_or("", |i| s.steps[i].spec.id.as_str());
        return Err(ApiError::Conflict(format!(
            "study {} of participant {} is not finished (next: {next}); run or skip its \
             remaining steps first",
            s.id, s.participant
        )));
    }
    let id = study::new_id(&state.studies.recordings, &req.participant);
    let s = study::new_study(id, req.participant, protocol);
    save(&state, &s)?;
    tracing::info!(study = %s.id, "study started");
    *current = Some(s.clone());
    Ok((axum::http::StatusCode::CREATED, Json(s)))
}

/// The next step, checked to be the one the request names and not running.
fn next_step<'a>(s: &'a mut StudyMsg, named: &str) -> Result<(usize, &'a mut StudyMsg), ApiError> {
    let Some(i) = s.next else {
        return Err(ApiError::Conflict(format!(
            "study {} is complete: every step is done or skipped",
            s.id
        )));
    };
    let next = &s.steps[i];
    if next.spec.id != named {
        let done: Vec<&str> = s
            .steps
            .iter()
            .filter(|st| st.status.is_finished())
            .map(|st| st.spec.id.as_str())
            .collect();
        let what = if s.steps.iter().any(|st| st.spec.id == named) {
            format!("step {named:?} is not next")
        } else {
            format!("study {} has no step {named:?}", s.id)
        };
        return Err(ApiError::Conflict(format!(
            "{what}: the next step is {:?} (done or skipped: {})",
            next.spec.id,
            if done.is_empty() {
                "none".to_owned()
            } else {
                done.join(", ")
            }
        )));
    }
    if next.status == StepStatus::Running {
        return Err(ApiError::Conflict(format!(
            "step {named:?} is running (session {}); it is done when its session ends",
            next.sessions.last().map_or("?", String::as_str)
        )));
    }
    Ok((i, s))
}

/// Runs the next step: starts its session, trains, or accepts the training (a no-go training
/// only with `accept_anyway`). The step must be the next one; a refused step changes nothing.
#[utoipa::path(post, path = "/api/study/next", tag = "studies", request_body = StudyNextRequest,
    security(("operator" = [])),
    responses((status = 200, body = StudyMsg), (status = 401, body = ErrorBody),
        (status = 404, body = ErrorBody), (status = 409, body = ErrorBody),
        (status = 422, body = ErrorBody)))]
pub(super) async fn next(
    _: Operator,
    State(state): State<AppState>,
    ApiJson(req): ApiJson<StudyNextRequest>,
) -> Result<Json<StudyMsg>, ApiError> {
    let mut current = state.studies.current.lock().await;
    let (i, s) = next_step(current_study(&state, &mut current)?, &req.step)?;
    // Worked on a copy: the study changes only once the step has started.
    let mut updated = s.clone();
    match updated.steps[i].spec.kind {
        StudyStepKind::Train => train_step(&state, &mut updated, i).await?,
        StudyStepKind::Accept => accept_step(&state, &mut updated, i, req.accept_anyway).await?,
        StudyStepKind::Session(kind) => session_step(&state, &mut updated, i, kind).await?,
    }
    Ok(Json(commit(&state, s, updated)?))
}

async fn session_step(
    state: &AppState,
    s: &mut StudyMsg,
    i: usize,
    kind: SessionKind,
) -> Result<(), ApiError> {
    if !state.studies.record {
        return Err(ApiError::Conflict(
            "sessions are not recorded ([session] record = false): a study needs its sessions \
             recorded"
                .into(),
        ));
    }
    let spec = &s.steps[i].spec;
    let request = wire::StartSessionRequest {
        kind,
        note: Some(format!("study {} step {}", s.id, spec.id)),
        trials_per_class: spec.trials_per_class,
        seed: spec.seed,
        setpoints: spec.setpoints,
        step_secs: spec.step_secs,
        duration_secs: spec.duration_secs,
    };
    let tag = StudyRef {
        id: s.id.clone(),
        protocol: s.protocol.clone(),
        step: spec.id.clone(),
        index: i,
    };
    let (reply, rx) = oneshot::channel();
    state
        .live
        .requests
        .send(Request::StartSession {
            request,
            study: Some((s.participant.clone(), tag)),
            reply,
        })
        .await
        .map_err(|_| ApiError::Unavailable)?;
    let manifest = rx.await.map_err(|_| ApiError::Unavailable)??;
    let st = &mut s.steps[i];
    st.status = StepStatus::Running;
    st.sessions.push(manifest.folder);
    st.note = None;
    Ok(())
}

/// The last session of each done calibration step before step `i`, by classifier.
fn calibration_sessions(s: &StudyMsg, i: usize) -> (Vec<String>, Vec<String>) {
    let mut imagery = Vec::new();
    let mut jaw = Vec::new();
    for st in &s.steps[..i] {
        let Some(f) = st.sessions.last().filter(|_| st.status == StepStatus::Done) else {
            continue;
        };
        match st.spec.kind {
            StudyStepKind::Session(SessionKind::ImageryCalibration) => imagery.push(f.clone()),
            StudyStepKind::Session(SessionKind::JawCalibration) => jaw.push(f.clone()),
            _ => {}
        }
    }
    (imagery, jaw)
}

async fn train_step(state: &AppState, s: &mut StudyMsg, i: usize) -> Result<(), ApiError> {
    let (imagery, jaw) = calibration_sessions(s, i);
    if imagery.is_empty() && jaw.is_empty() {
        return Err(ApiError::Conflict(format!(
            "step {:?}: no calibration session of this study to train on (every calibration \
             step before it was skipped)",
            s.steps[i].spec.id
        )));
    }
    let spec = &s.steps[i].spec;
    let req = wire::TrainRequest {
        imagery,
        jaw,
        ica_remove: None,
        lda: spec.lda,
        pipeline: spec.pipeline,
        mains: spec.mains,
        prior: spec.prior,
    };
    let (id, trained) = train_sessions(state, req).await?;
    let at_chance = [&trained.report.imagery, &trained.report.jaw]
        .into_iter()
        .flatten()
        .any(|c| c.at_chance);
    let st = &mut s.steps[i];
    st.status = StepStatus::Done;
    st.training_id = Some(id);
    st.meets_paper_thresholds = Some(trained.meets_paper_thresholds);
    st.go = Some(if at_chance { Go::NoGo } else { Go::Go });
    st.note = None;
    st.finished_utc = Some(crate::record::UtcTime::now().rfc3339());
    Ok(())
}

/// The train step an accept step accepts: the nearest one before it.
fn train_before(s: &StudyMsg, i: usize) -> Option<&StudyStepMsg> {
    s.steps[..i]
        .iter()
        .rev()
        .find(|st| st.spec.kind == StudyStepKind::Train)
}

async fn accept_step(
    state: &AppState,
    s: &mut StudyMsg,
    i: usize,
    anyway: bool,
) -> Result<(), ApiError> {
    let step_id = s.steps[i].spec.id.clone();
    let train = train_before(s, i)
        .ok_or_else(|| ApiError::Conflict(format!("step {step_id:?}: no train step before it")))?;
    let Some(id) = train
        .training_id
        .clone()
        .filter(|_| train.status == StepStatus::Done)
    else {
        return Err(ApiError::Conflict(format!(
            "step {step_id:?}: nothing to accept (step {:?} is {})",
            train.spec.id,
            train.status.name()
        )));
    };
    let no_go = train.go == Some(Go::NoGo);
    if no_go && !anyway {
        return Err(ApiError::Conflict(format!(
            "step {step_id:?}: the training {id} is a no-go (a classifier is at chance); \
             retrain, or accept anyway (accept_anyway: true)"
        )));
    }
    let trained = state.trainings.get(&id).ok_or_else(|| {
        ApiError::Conflict(format!(
            "step {step_id:?}: the training {id} is no longer kept; train again"
        ))
    })?;
    use_training(state, &id, &trained).await?;
    let st = &mut s.steps[i];
    st.status = StepStatus::Done;
    st.training_id = Some(id);
    st.accepted_anyway = Some(no_go);
    st.note = None;
    st.finished_utc = Some(crate::record::UtcTime::now().rfc3339());
    Ok(())
}

/// Skips the next step, recording why (a step that is running cannot be skipped: stop its
/// session first).
#[utoipa::path(post, path = "/api/study/skip", tag = "studies", request_body = StudySkipRequest,
    security(("operator" = [])),
    responses((status = 200, body = StudyMsg), (status = 401, body = ErrorBody),
        (status = 409, body = ErrorBody), (status = 422, body = ErrorBody)))]
pub(super) async fn skip(
    _: Operator,
    State(state): State<AppState>,
    ApiJson(req): ApiJson<StudySkipRequest>,
) -> Result<Json<StudyMsg>, ApiError> {
    let n = req.reason.chars().count();
    if !(1..=500).contains(&n) {
        return Err(ApiError::Invalid(format!(
            "reason: 1–500 characters, got {n}"
        )));
    }
    let mut current = state.studies.current.lock().await;
    let (i, s) = next_step(current_study(&state, &mut current)?, &req.step)?;
    let mut updated = s.clone();
    let st = &mut updated.steps[i];
    st.status = StepStatus::Skipped;
    st.skip_reason = Some(req.reason);
    st.finished_utc = Some(crate::record::UtcTime::now().rfc3339());
    Ok(Json(commit(&state, s, updated)?))
}
