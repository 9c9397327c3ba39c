//! The operator's controls: impedance gains, planner settings, the e-stop and resume, keyboard
//! mode and stiffness presets.

use std::time::Duration;

use axum::http::StatusCode;

use super::{call, post, put, rig, state_where};
use crate::support::TOKEN;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn impedance_accepts_the_three_forms_and_rejects_invalid_values_unchanged() {
    let rig = rig();
    let oriented = r#"{"mode":"oriented","k_perp_n_per_m":500,"k_par_n_per_m":50,"theta_perp_rad":1.31,"kd_ns_per_m":1.5}"#;
    let (s, g) = put(&rig, "/api/impedance", oriented).await;
    assert_eq!(s, StatusCode::OK, "{g}");
    // The paper's ADL stiffness: [[79.9, 112.1], [112.1, 470.1]] N/m.
    let kp = &g["kp_n_per_m"];
    for (got, want) in [(&kp[0][0], 79.9), (&kp[0][1], 112.1), (&kp[1][1], 470.1)] {
        assert!((got.as_f64().unwrap() - want).abs() < 0.05, "{kp}");
    }
    let (s, _) = put(
        &rig,
        "/api/impedance",
        r#"{"mode":"matrix","kp_n_per_m":[[200,10],[10,300]],"kd_ns_per_m":[[1.5,0],[0,1.5]]}"#,
    )
    .await;
    assert_eq!(s, StatusCode::OK);
    let (_, cur) = call(&rig, "GET", "/api/impedance", None, None).await;
    assert_eq!(cur["kp_n_per_m"][0][1], 10.0);
    for bad in [
        r#"{"mode":"isotropic","kp_n_per_m":-300,"kd_ns_per_m":1.5}"#,
        r#"{"mode":"isotropic","kp_n_per_m":1e999,"kd_ns_per_m":1.5}"#,
        r#"{"mode":"isotropic","kp_n_per_m":9000,"kd_ns_per_m":1.5}"#,
        r#"{"mode":"matrix","kp_n_per_m":[[200,50],[10,300]],"kd_ns_per_m":[[1.5,0],[0,1.5]]}"#,
        r#"{"mode":"matrix","kp_n_per_m":[[1,5],[5,1]],"kd_ns_per_m":[[1.5,0],[0,1.5]]}"#,
        r#"{"mode":"isotropic","kp_n_per_m":300,"kd_ns_per_m":1.5,"ki":2}"#,
        r#"{"mode":"pid","kp_n_per_m":300}"#,
    ] {
        let (s, json) = put(&rig, "/api/impedance", bad).await;
        assert!(
            s == StatusCode::UNPROCESSABLE_ENTITY || s == StatusCode::BAD_REQUEST,
            "{bad}: {s}"
        );
        assert!(json["error"].is_string(), "{bad}: {json}");
    }
    let (s, _) = put(&rig, "/api/impedance", "{not json").await;
    assert_eq!(s, StatusCode::BAD_REQUEST);
    let (_, after) = call(&rig, "GET", "/api/impedance", None, None).await;
    assert_eq!(after, cur, "a rejected request changed the gains");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn planner_updates_merge_and_out_of_range_values_are_422() {
    let rig = rig();
    let (s, p) = put(&rig, "/api/planner", r#"{"dead_band":0.1,"step_mm":0.3}"#).await;
    assert_eq!(s, StatusCode::OK, "{p}");
    assert_eq!(p["dead_band"], 0.1);
    assert!((p["step_mm"].as_f64().unwrap() - 0.3).abs() < 1e-12);
    assert_eq!(p["clamp_to_workspace"], true);
    for bad in [
        r#"{"dead_band":0.5}"#,
        r#"{"step_mm":0}"#,
        r#"{"step_mm":50}"#,
        r#"{"jaw_ratio":1.5}"#,
        r#"{"jaw_window_labels":0}"#,
        r#"{"speed":3}"#,
    ] {
        let (s, json) = put(&rig, "/api/planner", bad).await;
        assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{bad}: {json}");
    }
    let (_, now) = call(&rig, "GET", "/api/planner", None, None).await;
    assert_eq!(now, p);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn estop_without_a_token_stops_actuation_makes_safe_once_and_resume_restarts() {
    let rig = rig();
    let folder = state_where(&rig, "a recorded session", |s| {
        s["session"]["folder"].is_string()
    })
    .await["session"]["folder"]
        .as_str()
        .unwrap()
        .to_owned();
    tokio::time::sleep(Duration::from_millis(300)).await;
    // No token: stopping is always possible. Twice: the second changes nothing.
    for _ in 0..2 {
        let (s, json) = call(&rig, "POST", "/api/estop", None, None).await;
        assert_eq!(s, StatusCode::OK, "{json}");
    }
    state_where(&rig, "e-stopped", |s| s["mode"]["kind"] == "e_stopped").await;
    tokio::time::sleep(Duration::from_millis(300)).await;
    // Resuming needs the token.
    let (s, _) = call(&rig, "POST", "/api/resume", None, None).await;
    assert_eq!(s, StatusCode::UNAUTHORIZED);
    assert_eq!(
        call(&rig, "GET", "/api/state", None, None).await.1["mode"]["kind"],
        "e_stopped"
    );
    let (s, _) = call(&rig, "POST", "/api/resume", Some(TOKEN), None).await;
    assert_eq!(s, StatusCode::OK);
    let (s, json) = call(&rig, "POST", "/api/resume", Some(TOKEN), None).await;
    assert_eq!(s, StatusCode::CONFLICT, "{json}");
    state_where(&rig, "running again", |s| s["mode"]["kind"] == "running").await;
    tokio::time::sleep(Duration::from_millis(300)).await;
    let (s, _) = call(&rig, "POST", "/api/sessions/stop", Some(TOKEN), None).await;
    assert_eq!(s, StatusCode::OK);

    // The recording shows what the robot got: actuation before the stop, none from the stop
    // to the resume, exactly one make-safe, and actuation again after the resume.
    let events =
        std::fs::read_to_string(rig.state.live.recordings.join(&folder).join("events.jsonl"))
            .unwrap();
    let lines: Vec<serde_json::Value> = events
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let marker_t = |kind: &str| -> Vec<f64> {
        lines
            .iter()
            .filter(|v| v["type"] == "marker" && v["kind"] == kind)
            .map(|v| v["t_secs"].as_f64().unwrap())
            .collect()
    };
    let (stops, resumes) = (marker_t("estop"), marker_t("resumed"));
    // Both presses are on the timeline; the robot is made safe once.
    assert_eq!(
        (stops.len(), resumes.len()),
        (2, 1),
        "estop {stops:?}, resumed {resumes:?}"
    );
    let (t_stop, t_resume) = (stops[0], resumes[0]);
    assert!(stops[1] < t_resume, "{stops:?} {t_resume}");
    assert!(t_resume > t_stop + 0.2, "{t_stop} .. {t_resume}");
    let times = |ty: &str| -> Vec<f64> {
        lines
            .iter()
            .filter(|v| v["type"] == ty)
            .map(|v| v["t_secs"].as_f64().unwrap())
            .collect()
    };
    let (actuations, safes) = (times("actuation"), times("make_safe"));
    let count = |ts: &[f64], lo: f64, hi: f64| ts.iter().filter(|t| (lo..hi).contains(*t)).count();
    assert!(
        count(&actuations, 0.0, t_stop) >= 5,
        "actuation before the stop"
    );
    assert_eq!(
        count(&actuations, t_stop, t_resume),
        0,
        "actuation while e-stopped: {:?}",
        actuations
            .iter()
            .filter(|t| (t_stop..t_resume).contains(*t))
            .collect::<Vec<_>>()
    );
    assert_eq!(safes.len(), 1, "make-safe requests: {safes:?}");
    assert!((t_stop..t_resume).contains(&safes[0]), "{safes:?}");
    assert!(
        count(&actuations, t_resume, f64::INFINITY) >= 5,
        "actuation after the resume"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn keyboard_mode_moves_the_attractor_only_when_enabled() {
    let rig = rig();
    let (s, _) = post(&rig, "/api/key", r#"{"key":"positive"}"#).await;
    assert_eq!(s, StatusCode::CONFLICT);
    let (s, _) = put(&rig, "/api/keyboard", r#"{"enabled":true}"#).await;
    assert_eq!(s, StatusCode::OK);
    let (s, _) = put(&rig, "/api/attractor", r#"{"attractor_m":[0.0,0.15]}"#).await;
    assert_eq!(s, StatusCode::OK);
    tokio::time::sleep(Duration::from_millis(60)).await;
    let (_, before) = call(&rig, "GET", "/api/state", None, None).await;
    for _ in 0..5 {
        let (s, _) = post(&rig, "/api/key", r#"{"key":"positive"}"#).await;
        assert_eq!(s, StatusCode::OK);
    }
    tokio::time::sleep(Duration::from_millis(60)).await;
    let (_, after) = call(&rig, "GET", "/api/state", None, None).await;
    let dx = after["attractor_m"][0].as_f64().unwrap() - before["attractor_m"][0].as_f64().unwrap();
    // Five steps right on the screen: −1 mm in base x.
    assert!((dx + 1e-3).abs() < 1e-9, "dx {dx}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn presets_switch_lock_and_refuse_bad_input_with_nothing_changed() {
    let rig = rig();
    tokio::time::sleep(Duration::from_millis(200)).await;
    let t = Some(TOKEN);
    let (s, p) = call(&rig, "GET", "/api/presets", None, None).await;
    assert_eq!(s, StatusCode::OK);
    let names: Vec<&str> = p["presets"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["free", "press", "soft"]);
    assert_eq!(p["cycle"], serde_json::json!(["free", "press"]));
    assert_eq!(p["active"], "free");
    assert_eq!(p["locked"], false);
    assert_eq!(p["contact"]["enabled"], false);

    // Every refusal is a 4xx JSON message and leaves presets and gains as they were.
    let before_presets = call(&rig, "GET", "/api/presets", None, None).await.1;
    let before_gains = call(&rig, "GET", "/api/impedance", None, None).await.1;
    let bad_bank = |k_par: f64, name: &str| {
        format!(
            r#"{{"presets":[{{"name":"{name}","k_perp_n_per_m":500,"k_par_n_per_m":{k_par},
               "theta_perp_rad":1.31,"kd_ns_per_m":1.5}}],"cycle":["{name}"]}}"#
        )
    };
    for (method, path, body, status, says) in [
        (
            "POST",
            "/api/presets/select",
            r#"{"name":"stiff"}"#.to_string(),
            StatusCode::NOT_FOUND,
            "no preset named `stiff`",
        ),
        (
            "PUT",
            "/api/presets",
            bad_bank(0.0, "flat"),
            StatusCode::UNPROCESSABLE_ENTITY,
            "k_par_n_per_m",
        ),
        (
            "PUT",
            "/api/presets",
            bad_bank(50_000.0, "hard"),
            StatusCode::UNPROCESSABLE_ENTITY,
            "k_par_n_per_m",
        ),
        (
            "PUT",
            "/api/presets",
            bad_bank(50.0, "Bad Name"),
            StatusCode::UNPROCESSABLE_ENTITY,
            "preset name",
        ),
        (
            "PUT",
            "/api/presets",
            r#"{"presets":[],"cycle":[]}"#.to_string(),
            StatusCode::UNPROCESSABLE_ENTITY,
            "1 to 16 presets",
        ),
        (
            "PUT",
            "/api/contact",
            r#"{"enabled":true,"orient_stiffness":false,"min_force_n":-1}"#.to_string(),
            StatusCode::UNPROCESSABLE_ENTITY,
            "min_force_n",
        ),
    ] {
        let (s, body) = call(&rig, method, path, t, Some(&body)).await;
        assert_eq!(s, status, "{method} {path}: {body}");
        let msg = body["error"].as_str().unwrap_or_default().to_string()
            + body["message"].as_str().unwrap_or_default();
        assert!(msg.contains(says), "{method} {path}: {body}");
    }
    assert_eq!(
        call(&rig, "GET", "/api/presets", None, None).await.1,
        before_presets
    );
    assert_eq!(
        call(&rig, "GET", "/api/impedance", None, None).await.1,
        before_gains
    );

    // Locked: a switch is 409; unlocked it goes through and the stiffness arrives at `press`.
    let (s, p) = put(&rig, "/api/presets/lock", r#"{"locked":true}"#).await;
    assert_eq!(
        (s, &p["locked"]),
        (StatusCode::OK, &serde_json::json!(true))
    );
    let (s, body) = post(&rig, "/api/presets/select", r#"{"name":"press"}"#).await;
    assert_eq!(s, StatusCode::CONFLICT, "{body}");
    put(&rig, "/api/presets/lock", r#"{"locked":false}"#).await;
    let (s, p) = post(&rig, "/api/presets/select", r#"{"name":"press"}"#).await;
    assert_eq!(s, StatusCode::OK);
    assert_eq!(p["active"], "press");
    tokio::time::sleep(Duration::from_millis(800)).await;
    let (_, g) = call(&rig, "GET", "/api/impedance", None, None).await;
    // R(1.31) diag(500, 50) R(1.31)ᵀ: [[79.9, 112.1], [112.1, 470.1]] N/m.
    let kp = &g["kp_n_per_m"];
    assert!((kp[0][0].as_f64().unwrap() - 79.9).abs() < 0.1, "{g}");
    assert!((kp[1][1].as_f64().unwrap() - 470.1).abs() < 0.1, "{g}");
    let (_, st) = call(&rig, "GET", "/api/state", None, None).await;
    assert_eq!(st["presets"]["active"], "press");

    // E-stopped: a switch is 409 and the gains stay at `press`.
    call(&rig, "POST", "/api/estop", t, None).await;
    let (s, body) = post(&rig, "/api/presets/select", r#"{"name":"free"}"#).await;
    assert_eq!(s, StatusCode::CONFLICT, "{body}");
    assert!(body.to_string().contains("resume"), "{body}");
    assert_eq!(call(&rig, "GET", "/api/impedance", None, None).await.1, g);
    let (_, p) = call(&rig, "GET", "/api/presets", None, None).await;
    assert_eq!(p["active"], "press");

    let (_, doc) = call(&rig, "GET", "/api/openapi.json", None, None).await;
    for path in [
        "/api/presets",
        "/api/presets/select",
        "/api/presets/lock",
        "/api/contact",
    ] {
        assert!(
            doc["paths"][path].is_object(),
            "{path} missing from the OpenAPI document"
        );
    }
}
