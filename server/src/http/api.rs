//! REST handlers. Mutating handlers take [`Operator`] (the token) and go through the control
//! loop, which validates against the running state and either applies the change whole or
//! rejects it and changes nothing.

use axum::{Json, extract::State};
use softbci_core::bmi::PlannerPatch;
use softbci_core::control::ImpedanceGains;
use softbci_core::engine::{Command, EngineError, KeyInput};
use softbci_core::model::Mat2;
use tokio::sync::oneshot;

use super::AppState;
use super::error::{ApiError, ErrorBody};
use super::extract::{ApiJson, ApiPath, Operator};
use crate::live::Request;
use crate::wire::{
    self, Accepted, AttractorRequest, Health, ImpedanceMsg, ImpedanceRequest, KeyName, KeyRequest,
    KeyboardRequest, PlannerMsg, PlannerRequest, SetpointRequest, StateFrame,
};

impl From<EngineError> for ApiError {
    fn from(e: EngineError) -> Self {
        match e {
            EngineError::Conflict(m) => ApiError::Conflict(m),
            EngineError::NotFound(m) => ApiError::NotFound(m),
            other => ApiError::Invalid(other.to_string()),
        }
    }
}

/// Sends a command to the loop and waits for its verdict.
pub(super) async fn command(state: &AppState, command: Command) -> Result<(), ApiError> {
    let (reply, rx) = oneshot::channel();
    state
        .live
        .requests
        .send(Request::Engine { command, reply })
        .await
        .map_err(|_| ApiError::Unavailable)?;
    rx.await
        .map_err(|_| ApiError::Unavailable)?
        .map_err(ApiError::from)
}

/// The operator-set parameters in force, after every command sent before.
pub(super) async fn parameters(
    state: &AppState,
) -> Result<Box<softbci_core::engine::Parameters>, ApiError> {
    let (reply, rx) = oneshot::channel();
    state
        .live
        .requests
        .send(Request::Parameters { reply })
        .await
        .map_err(|_| ApiError::Unavailable)?;
    rx.await.map_err(|_| ApiError::Unavailable)
}

/// Server health.
#[utoipa::path(get, path = "/api/health", tag = "state",
    responses((status = 200, body = Health)))]
pub(super) async fn health() -> Json<Health> {
    Json(Health {
        status: "ok".into(),
        version: env!("CARGO_PKG_VERSION").into(),
    })
}

/// The latest state (what the projection and dashboard draw).
#[utoipa::path(get, path = "/api/state", tag = "state",
    responses((status = 200, body = StateFrame)))]
pub(super) async fn state(State(state): State<AppState>) -> Json<StateFrame> {
    let frame = state.live.state.borrow().clone();
    Json((*frame).clone())
}

/// The static scene (workspace, robot geometry, view settings).
#[utoipa::path(get, path = "/api/scene", tag = "state",
    responses((status = 200, body = wire::Scene)))]
pub(super) async fn scene(State(state): State<AppState>) -> Json<wire::Scene> {
    Json((*state.live.scene).clone())
}

/// The Cartesian impedance in force.
#[utoipa::path(get, path = "/api/impedance", tag = "control",
    responses((status = 200, body = ImpedanceMsg)))]
pub(super) async fn get_impedance(
    State(state): State<AppState>,
) -> Result<Json<ImpedanceMsg>, ApiError> {
    Ok(Json(ImpedanceMsg::from(&parameters(&state).await?.gains)))
}

fn spd_range(field: &str, m: &Mat2, max: f64) -> Result<(), ApiError> {
    let eig = m.symmetric_eigen().eigenvalues;
    let hi = eig.max();
    if hi > max {
        return Err(ApiError::Invalid(format!(
            "{field}: largest eigenvalue {hi} exceeds the documented maximum {max}"
        )));
    }
    Ok(())
}

/// Validates an impedance request into gains.
pub(crate) fn gains_from_request(req: &ImpedanceRequest) -> Result<ImpedanceGains, ApiError> {
    let invalid = |e: softbci_core::control::ControlError| ApiError::Invalid(e.to_string());
    let g = match *req {
        ImpedanceRequest::Isotropic {
            kp_n_per_m,
            kd_ns_per_m,
        } => ImpedanceGains::isotropic(kp_n_per_m, kd_ns_per_m).map_err(invalid)?,
        ImpedanceRequest::Oriented {
            k_perp_n_per_m,
            k_par_n_per_m,
            theta_perp_rad,
            kd_ns_per_m,
        } => {
            // Checked before rotating: R·diag(k⊥, 0)·Rᵀ can come out with a round-off
            // eigenvalue just above zero and pass the SPD check.
            for (field, k) in [
                ("k_perp_n_per_m", k_perp_n_per_m),
                ("k_par_n_per_m", k_par_n_per_m),
            ] {
                if k.is_nan() || k <= 0.0 {
                    return Err(ApiError::Invalid(format!(
                        "{field}: must be a positive stiffness, got {k}"
                    )));
                }
            }
            ImpedanceGains::oriented(k_perp_n_per_m, k_par_n_per_m, theta_perp_rad, kd_ns_per_m)
                .map_err(invalid)?
        }
        ImpedanceRequest::Matrix {
            kp_n_per_m,
            kd_ns_per_m,
        } => {
            let m = |a: [[f64; 2]; 2]| Mat2::new(a[0][0], a[0][1], a[1][0], a[1][1]);
            ImpedanceGains::new(m(kp_n_per_m), m(kd_ns_per_m)).map_err(invalid)?
        }
    };
    spd_range("kp_n_per_m", g.kp(), wire::MAX_STIFFNESS_N_PER_M)?;
    spd_range("kd_ns_per_m", g.kd(), wire::MAX_DAMPING_NS_PER_M)?;
    Ok(g)
}

/// Sets the Cartesian impedance: isotropic, oriented (k⊥, k∥, θ⊥) or full SPD matrices.
#[utoipa::path(put, path = "/api/impedance", tag = "control", request_body = ImpedanceRequest,
    security(("operator" = [])),
    responses((status = 200, body = ImpedanceMsg), (status = 401, body = ErrorBody),
        (status = 422, body = ErrorBody)))]
pub(super) async fn put_impedance(
    _: Operator,
    State(state): State<AppState>,
    ApiJson(req): ApiJson<ImpedanceRequest>,
) -> Result<Json<ImpedanceMsg>, ApiError> {
    let g = gains_from_request(&req)?;
    command(&state, Command::SetGains(g)).await?;
    Ok(Json(ImpedanceMsg::from(&g)))
}

/// The attractor planner's settings.
#[utoipa::path(get, path = "/api/planner", tag = "control",
    responses((status = 200, body = PlannerMsg)))]
pub(super) async fn get_planner(
    State(state): State<AppState>,
) -> Result<Json<PlannerMsg>, ApiError> {
    Ok(Json(PlannerMsg::from(&parameters(&state).await?.planner)))
}

/// A planner request as the Engine's patch: the documented units and bounds checked here, the
/// merged settings validated by the Engine.
pub(crate) fn planner_patch(req: &PlannerRequest) -> Result<PlannerPatch, ApiError> {
    if let Some(step_mm) = req.step_mm {
        // Checked in mm, as documented: a subnormal step would round to 0 m.
        if !(0.001..=10.0).contains(&step_mm) {
            return Err(ApiError::Invalid(format!(
                "step_mm must be in [0.001, 10] mm, got {step_mm}"
            )));
        }
    }
    if let Some(v) = req.jaw_refractory_labels
        && v > 10_000
    {
        return Err(ApiError::Invalid(format!(
            "jaw_refractory_labels must be at most 10000, got {v}"
        )));
    }
    Ok(PlannerPatch {
        step_m: req.step_mm.map(|mm| mm * 1e-3),
        clamp_to_workspace: req.clamp_to_workspace,
        dead_band: req.dead_band,
        jaw_window_labels: req.jaw_window_labels,
        jaw_ratio: req.jaw_ratio,
        jaw_refractory_labels: req.jaw_refractory_labels,
    })
}

/// Changes planner settings (any subset): step, workspace clamp, dead band, jaw rule.
#[utoipa::path(put, path = "/api/planner", tag = "control", request_body = PlannerRequest,
    security(("operator" = [])),
    responses((status = 200, body = PlannerMsg), (status = 401, body = ErrorBody),
        (status = 422, body = ErrorBody)))]
pub(super) async fn put_planner(
    _: Operator,
    State(state): State<AppState>,
    ApiJson(req): ApiJson<PlannerRequest>,
) -> Result<Json<PlannerMsg>, ApiError> {
    command(&state, Command::UpdatePlanner(planner_patch(&req)?)).await?;
    let p = parameters(&state).await?.planner;
    Ok(Json(PlannerMsg::from(&p)))
}

/// Shows a goal to the participant in free control (null clears it).
#[utoipa::path(put, path = "/api/setpoint", tag = "control", request_body = SetpointRequest,
    security(("operator" = [])),
    responses((status = 200, body = Accepted), (status = 401, body = ErrorBody),
        (status = 409, body = ErrorBody), (status = 422, body = ErrorBody)))]
pub(super) async fn put_setpoint(
    _: Operator,
    State(state): State<AppState>,
    ApiJson(req): ApiJson<SetpointRequest>,
) -> Result<Json<Accepted>, ApiError> {
    command(&state, Command::SetGoal(req.goal_m)).await?;
    Ok(Json(Accepted { ok: true }))
}

/// Places the attractor.
#[utoipa::path(put, path = "/api/attractor", tag = "control", request_body = AttractorRequest,
    security(("operator" = [])),
    responses((status = 200, body = Accepted), (status = 401, body = ErrorBody),
        (status = 422, body = ErrorBody)))]
pub(super) async fn put_attractor(
    _: Operator,
    State(state): State<AppState>,
    ApiJson(req): ApiJson<AttractorRequest>,
) -> Result<Json<Accepted>, ApiError> {
    command(&state, Command::SetAttractor(req.attractor_m)).await?;
    Ok(Json(Accepted { ok: true }))
}

/// Enables or disables keyboard control (the paper's keyboard baseline).
#[utoipa::path(put, path = "/api/keyboard", tag = "control", request_body = KeyboardRequest,
    security(("operator" = [])),
    responses((status = 200, body = Accepted), (status = 401, body = ErrorBody)))]
pub(super) async fn put_keyboard(
    _: Operator,
    State(state): State<AppState>,
    ApiJson(req): ApiJson<KeyboardRequest>,
) -> Result<Json<Accepted>, ApiError> {
    command(&state, Command::SetKeyboard(req.enabled)).await?;
    Ok(Json(Accepted { ok: true }))
}

/// One key press of keyboard control.
#[utoipa::path(post, path = "/api/key", tag = "control", request_body = KeyRequest,
    security(("operator" = [])),
    responses((status = 200, body = Accepted), (status = 401, body = ErrorBody),
        (status = 409, body = ErrorBody)))]
pub(super) async fn post_key(
    _: Operator,
    State(state): State<AppState>,
    ApiJson(req): ApiJson<KeyRequest>,
) -> Result<Json<Accepted>, ApiError> {
    let key = match req.key {
        KeyName::Positive => KeyInput::Positive,
        KeyName::Negative => KeyInput::Negative,
        KeyName::SwitchAxis => KeyInput::SwitchAxis,
    };
    command(&state, Command::Key(key)).await?;
    Ok(Json(Accepted { ok: true }))
}

/// Emergency stop: no more actuation, motors made safe. Needs no token — stopping must always
/// be possible, from every page of the console and from any non-browser client; pages of other
/// origins are refused (403) like every request (resume needs the token).
#[utoipa::path(post, path = "/api/estop", tag = "safety",
    responses((status = 200, body = Accepted)))]
pub(super) async fn estop(State(state): State<AppState>) -> Result<Json<Accepted>, ApiError> {
    command(&state, Command::EStop).await?;
    Ok(Json(Accepted { ok: true }))
}

/// Leaves the e-stopped or faulted state (the attractor restarts at the end effector).
#[utoipa::path(post, path = "/api/resume", tag = "safety", security(("operator" = [])),
    responses((status = 200, body = Accepted), (status = 401, body = ErrorBody),
        (status = 409, body = ErrorBody)))]
pub(super) async fn resume(
    _: Operator,
    State(state): State<AppState>,
) -> Result<Json<Accepted>, ApiError> {
    command(&state, Command::Resume).await?;
    Ok(Json(Accepted { ok: true }))
}

pub(super) fn session_info(m: &crate::record::Manifest) -> wire::SessionInfo {
    wire::SessionInfo {
        folder: m.folder.clone(),
        kind: m.kind,
        status: m.status,
        started_utc: m.started_utc.clone(),
        duration_secs: m.duration_secs,
        eeg_samples: m.eeg.samples,
        cues: m.cues.clone(),
        note: m.note.clone(),
        participant: m.participant.clone(),
        study: m.study.as_ref().map(|s| s.id.clone()),
        study_step: m.study.as_ref().map(|s| s.step.clone()),
    }
}

impl From<crate::live::SessionError> for ApiError {
    fn from(e: crate::live::SessionError) -> Self {
        use crate::live::SessionError as S;
        match e {
            S::Busy(_) | S::NoneRunning => ApiError::Conflict(e.to_string()),
            S::Invalid(m) => ApiError::Invalid(m),
            S::Record(m) => ApiError::Invalid(m),
        }
    }
}

/// Starts a session: its protocol and its recording.
#[utoipa::path(post, path = "/api/sessions", tag = "sessions", request_body = wire::StartSessionRequest,
    security(("operator" = [])),
    responses((status = 201, body = wire::SessionInfo), (status = 401, body = ErrorBody),
        (status = 409, body = ErrorBody), (status = 422, body = ErrorBody)))]
pub(super) async fn start_session(
    _: Operator,
    State(state): State<AppState>,
    ApiJson(req): ApiJson<wire::StartSessionRequest>,
) -> Result<(axum::http::StatusCode, Json<wire::SessionInfo>), ApiError> {
    let (reply, rx) = oneshot::channel();
    state
        .live
        .requests
        .send(Request::StartSession {
            request: req,
            study: None,
            reply,
        })
        .await
        .map_err(|_| ApiError::Unavailable)?;
    let m = rx.await.map_err(|_| ApiError::Unavailable)??;
    Ok((axum::http::StatusCode::CREATED, Json(session_info(&m))))
}

/// Stops the running session.
#[utoipa::path(post, path = "/api/sessions/stop", tag = "sessions", security(("operator" = [])),
    responses((status = 200, body = wire::SessionInfo), (status = 401, body = ErrorBody),
        (status = 409, body = ErrorBody)))]
pub(super) async fn stop_session(
    _: Operator,
    State(state): State<AppState>,
) -> Result<Json<wire::SessionInfo>, ApiError> {
    let (reply, rx) = oneshot::channel();
    state
        .live
        .requests
        .send(Request::StopSession { reply })
        .await
        .map_err(|_| ApiError::Unavailable)?;
    let m = rx.await.map_err(|_| ApiError::Unavailable)??;
    Ok(Json(session_info(&m)))
}

pub(super) fn active_folder(state: &AppState) -> Option<String> {
    state
        .live
        .state
        .borrow()
        .session
        .as_ref()
        .map(|s| s.folder.clone())
}

/// Every recorded session, newest first.
#[utoipa::path(get, path = "/api/sessions", tag = "sessions",
    responses((status = 200, body = Vec<wire::SessionInfo>)))]
pub(super) async fn list_sessions(State(state): State<AppState>) -> Json<Vec<wire::SessionInfo>> {
    let root = state.live.recordings.clone();
    let active = active_folder(&state);
    let list =
        tokio::task::spawn_blocking(move || crate::record::list_sessions(&root, active.as_deref()))
            .await
            .unwrap_or_default();
    Json(list.iter().map(session_info).collect())
}

/// One session.
#[utoipa::path(get, path = "/api/sessions/{folder}", tag = "sessions",
    params(("folder" = String, Path, description = "session folder name")),
    responses((status = 200, body = wire::SessionInfo), (status = 404, body = ErrorBody)))]
pub(super) async fn get_session(
    State(state): State<AppState>,
    ApiPath(folder): ApiPath<String>,
) -> Result<Json<wire::SessionInfo>, ApiError> {
    let active = active_folder(&state);
    let root = state.live.recordings.clone();
    let list =
        tokio::task::spawn_blocking(move || crate::record::list_sessions(&root, active.as_deref()))
            .await
            .unwrap_or_default();
    list.iter()
        .find(|m| m.folder == folder)
        .map(|m| Json(session_info(m)))
        .ok_or_else(|| ApiError::NotFound(format!("no session {folder:?}")))
}

/// One session's report: a self-contained HTML page (figures inline as SVG) with the metrics
/// and figures of a control session or the training report of a calibration session. A session
/// still recording, or cut by a crash, says so and shows what was written.
#[utoipa::path(get, path = "/api/sessions/{folder}/report", tag = "sessions",
    params(("folder" = String, Path, description = "session folder name")),
    responses((status = 200, description = "the report page", content_type = "text/html",
        body = String), (status = 404, body = ErrorBody),
        (status = 422, description = "the report could not be drawn", body = ErrorBody)))]
pub(super) async fn session_report(
    State(state): State<AppState>,
    ApiPath(folder): ApiPath<String>,
) -> Result<axum::response::Html<String>, ApiError> {
    let active = active_folder(&state);
    let root = state.live.recordings.clone();
    tokio::task::spawn_blocking(move || {
        // Only a folder the sessions list names: a path or `..` is not found.
        let known = crate::record::list_sessions(&root, active.as_deref())
            .iter()
            .any(|m| m.folder == folder);
        if !known {
            return Err(ApiError::NotFound(format!("no session {folder:?}")));
        }
        let built = crate::report::build(&root.join(&folder), active.as_deref())
            .map_err(|e| ApiError::NotFound(e.to_string()))?;
        built.html().map_err(|e| {
            tracing::error!(error = %e, folder = %folder, "session report failed");
            ApiError::Invalid(format!("the report of {folder} could not be drawn"))
        })
    })
    .await
    .map_err(|_| ApiError::Unavailable)?
    .map(axum::response::Html)
}

fn training_result(
    id: String,
    t: &crate::training::Trained,
) -> Result<wire::TrainingResult, ApiError> {
    Ok(wire::TrainingResult {
        training_id: id,
        meets_paper_thresholds: t.meets_paper_thresholds,
        report: serde_json::to_value(&t.report)
            .map_err(|e| ApiError::Invalid(format!("report: {e}")))?,
    })
}

/// Trains the decoder from calibration sessions; the result waits for acceptance.
#[utoipa::path(post, path = "/api/train", tag = "training", request_body = wire::TrainRequest,
    security(("operator" = [])),
    responses((status = 200, body = wire::TrainingResult), (status = 401, body = ErrorBody),
        (status = 404, body = ErrorBody), (status = 422, body = ErrorBody)))]
pub(super) async fn train(
    _: Operator,
    State(state): State<AppState>,
    ApiJson(req): ApiJson<wire::TrainRequest>,
) -> Result<Json<wire::TrainingResult>, ApiError> {
    let (id, trained) = train_sessions(&state, req).await?;
    Ok(Json(training_result(id, &trained)?))
}

/// Trains from recorded calibration sessions and keeps the result for acceptance: its id and
/// the training (`POST /api/train`, a study's train step).
pub(super) async fn train_sessions(
    state: &AppState,
    req: wire::TrainRequest,
) -> Result<(String, crate::training::Trained), ApiError> {
    let root = state.live.recordings.clone();
    let active = active_folder(state);
    let trained = tokio::task::spawn_blocking(move || {
        // A session that is not in the recordings folder (or names a path) is not found.
        let sessions = crate::record::list_sessions(&root, active.as_deref());
        if let Some(f) = req
            .imagery
            .iter()
            .chain(&req.jaw)
            .find(|f| !sessions.iter().any(|m| &m.folder == *f))
        {
            return Err(ApiError::NotFound(format!("no session {f:?}")));
        }
        crate::training::train(&root, &req).map_err(|e| ApiError::Invalid(e.to_string()))
    })
    .await
    .map_err(|_| ApiError::Unavailable)??;
    let id = state.trainings.insert(trained.clone());
    Ok((id, trained))
}

/// A training result.
#[utoipa::path(get, path = "/api/train/{id}", tag = "training",
    params(("id" = String, Path, description = "training id")),
    responses((status = 200, body = wire::TrainingResult), (status = 404, body = ErrorBody)))]
pub(super) async fn get_training(
    State(state): State<AppState>,
    ApiPath(id): ApiPath<String>,
) -> Result<Json<wire::TrainingResult>, ApiError> {
    let t = state
        .trainings
        .get(&id)
        .ok_or_else(|| ApiError::NotFound(format!("no training {id:?}")))?;
    Ok(Json(training_result(id, &t)?))
}

/// Uses a trained decoder online from now on.
#[utoipa::path(post, path = "/api/model/accept", tag = "training", request_body = wire::AcceptModelRequest,
    security(("operator" = [])),
    responses((status = 200, body = wire::ModelInfo), (status = 401, body = ErrorBody),
        (status = 404, body = ErrorBody), (status = 409, body = ErrorBody)))]
pub(super) async fn accept_model(
    _: Operator,
    State(state): State<AppState>,
    ApiJson(req): ApiJson<wire::AcceptModelRequest>,
) -> Result<Json<wire::ModelInfo>, ApiError> {
    let t = state
        .trainings
        .get(&req.training_id)
        .ok_or_else(|| ApiError::NotFound(format!("no training {:?}", req.training_id)))?;
    Ok(Json(use_training(&state, &req.training_id, &t).await?))
}

/// Loads a kept training's decoder into the Engine (`POST /api/model/accept`, a study's accept
/// step): the decoder in use afterwards.
pub(super) async fn use_training(
    state: &AppState,
    id: &str,
    t: &crate::training::Trained,
) -> Result<wire::ModelInfo, ApiError> {
    let cv = (
        t.report
            .imagery
            .as_ref()
            .map(|c| c.openvibe_cv.mean_accuracy),
        t.report.jaw.as_ref().map(|c| c.openvibe_cv.mean_accuracy),
    );
    let (reply, rx) = oneshot::channel();
    state
        .live
        .requests
        .send(Request::LoadDecoder {
            model: Box::new(t.model.clone()),
            source: id.to_owned(),
            cv,
            reply,
        })
        .await
        .map_err(|_| ApiError::Unavailable)?;
    rx.await.map_err(|_| ApiError::Unavailable)??;
    model_info(state).await?.ok_or(ApiError::Unavailable)
}

async fn model_info(state: &AppState) -> Result<Option<wire::ModelInfo>, ApiError> {
    let (reply, rx) = oneshot::channel();
    state
        .live
        .requests
        .send(Request::Model { reply })
        .await
        .map_err(|_| ApiError::Unavailable)?;
    rx.await.map_err(|_| ApiError::Unavailable)
}

/// The decoder in use (null when none).
#[utoipa::path(get, path = "/api/model", tag = "training",
    responses((status = 200, body = Option<wire::ModelInfo>)))]
pub(super) async fn get_model(
    State(state): State<AppState>,
) -> Result<Json<Option<wire::ModelInfo>>, ApiError> {
    Ok(Json(model_info(&state).await?))
}
