//! Who may call and what they may send: reads without a token, the operator token, the allowed
//! origins and hosts, and request bodies.

use std::time::Duration;

use axum::http::StatusCode;

use super::{call, put, rig, rig_with, state_where};
use crate::support::{TOKEN, call_with};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn state_and_scene_are_readable_without_a_token() {
    let rig = rig();
    tokio::time::sleep(Duration::from_millis(200)).await;
    let (s, state) = call(&rig, "GET", "/api/state", None, None).await;
    assert_eq!(s, StatusCode::OK);
    assert_eq!(state["mode"]["kind"], "running");
    assert_eq!(state["protocol"]["name"], "free_control");
    assert!(state["robot"]["rods_m"][0].as_array().unwrap().len() >= 25);
    let (s, scene) = call(&rig, "GET", "/api/scene", None, None).await;
    assert_eq!(s, StatusCode::OK);
    assert!(scene["workspace_m"].as_array().unwrap().len() > 100);
    assert_eq!(scene["units"], "m");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_operator_endpoint_rejects_a_missing_or_wrong_token() {
    let rig = rig();
    let cases = [
        (
            "PUT",
            "/api/impedance",
            r#"{"mode":"isotropic","kp_n_per_m":100,"kd_ns_per_m":1}"#,
        ),
        ("PUT", "/api/planner", r#"{"step_mm":0.3}"#),
        ("PUT", "/api/setpoint", r#"{"goal_m":[0.0,0.15]}"#),
        ("PUT", "/api/attractor", r#"{"attractor_m":[0.0,0.15]}"#),
        ("PUT", "/api/keyboard", r#"{"enabled":true}"#),
        ("POST", "/api/key", r#"{"key":"positive"}"#),
        ("POST", "/api/resume", ""),
    ];
    for (method, path, body) in cases {
        let body = (!body.is_empty()).then_some(body);
        for token in [None, Some("wrong-token-0123456789")] {
            let (s, json) = call(&rig, method, path, token, body).await;
            assert_eq!(
                s,
                StatusCode::UNAUTHORIZED,
                "{method} {path} with {token:?}"
            );
            assert!(json["error"].as_str().unwrap().contains("token"));
        }
    }
    // Nothing changed: gains, planner and mode are the defaults.
    let (_, state) = call(&rig, "GET", "/api/state", None, None).await;
    assert_eq!(state["impedance"]["kp_n_per_m"][0][0], 300.0);
    assert_eq!(state["planner"]["step_mm"], 0.2);
    assert_ne!(state["mode"]["kind"], "e_stopped");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn foreign_origins_and_hosts_are_refused_on_every_request_and_change_nothing() {
    let rig = rig();
    let host = ("host", "127.0.0.1:8080");
    let evil = ("origin", "http://evil.example");
    for (method, path, body) in [
        ("POST", "/api/estop", None),
        ("GET", "/api/state", None),
        ("GET", "/", None),
        ("GET", "/ws", None),
        ("PUT", "/api/keyboard", Some(r#"{"enabled":true}"#)),
    ] {
        let auth = format!("Bearer {TOKEN}");
        let (s, json) = call_with(
            &rig,
            method,
            path,
            &[host, evil, ("authorization", &auth)],
            body,
        )
        .await;
        assert_eq!(s, StatusCode::FORBIDDEN, "{method} {path}: {json}");
        assert!(
            json["error"].as_str().unwrap().contains("evil.example"),
            "{json}"
        );
        let (s, json) = call_with(&rig, method, path, &[("host", "evil.example:8080")], body).await;
        assert_eq!(
            s,
            StatusCode::MISDIRECTED_REQUEST,
            "{method} {path}: {json}"
        );
        assert!(
            json["error"].as_str().unwrap().contains("evil.example"),
            "{json}"
        );
    }
    tokio::time::sleep(Duration::from_millis(100)).await;
    let (_, st) = call(&rig, "GET", "/api/state", None, None).await;
    assert_eq!(
        st["mode"]["kind"], "running",
        "a refused e-stop stopped the robot"
    );
    assert_eq!(
        st["keyboard"], false,
        "a refused request changed the keyboard mode"
    );
    // The console's own page (same origin) and a non-browser client (no Origin) are served.
    let own = [host, ("origin", "http://127.0.0.1:8080")];
    assert_eq!(
        call_with(&rig, "GET", "/api/state", &own, None).await.0,
        StatusCode::OK
    );
    assert_eq!(
        call_with(
            &rig,
            "GET",
            "/api/state",
            &[("host", "localhost:8080")],
            None
        )
        .await
        .0,
        StatusCode::OK
    );
    let (s, _) = call_with(&rig, "POST", "/api/estop", &own, None).await;
    assert_eq!(s, StatusCode::OK);
    state_where(&rig, "e-stopped", |s| s["mode"]["kind"] == "e_stopped").await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_configured_origin_and_its_host_are_served() {
    let rig = rig_with("[server]\nallowed_origins = [\"http://lab-pc.example:8080\"]\n");
    let lab = [
        ("host", "lab-pc.example:8080"),
        ("origin", "http://lab-pc.example:8080"),
    ];
    assert_eq!(
        call_with(&rig, "GET", "/api/state", &lab, None).await.0,
        StatusCode::OK
    );
    let other = [("host", "other.example:8080")];
    assert_eq!(
        call_with(&rig, "GET", "/api/state", &other, None).await.0,
        StatusCode::MISDIRECTED_REQUEST
    );
    let foreign = [
        ("host", "127.0.0.1:8080"),
        ("origin", "http://other.example"),
    ];
    assert_eq!(
        call_with(&rig, "GET", "/api/state", &foreign, None).await.0,
        StatusCode::FORBIDDEN
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bodies_other_than_the_documented_json_object_are_refused_and_change_nothing() {
    let rig = rig();
    let t = Some(TOKEN);
    let before = state_where(&rig, "the session started", |s| {
        s["session"]["folder"].is_string()
    })
    .await;
    // serde would read these arrays as the structs they list: only the object form is valid.
    for (method, path, body) in [
        ("PUT", "/api/setpoint", "[[0.01,0.12]]"),
        ("PUT", "/api/keyboard", "[true]"),
        ("PUT", "/api/attractor", "[[0.01,0.12]]"),
        ("PUT", "/api/impedance", r#"["isotropic",100,1]"#),
        ("PUT", "/api/planner", "[0.3]"),
        ("POST", "/api/key", r#"["switch_axis"]"#),
        ("POST", "/api/sessions", r#"["imagery_calibration"]"#),
        ("POST", "/api/train", r#"[["a"],["b"]]"#),
        ("POST", "/api/model/accept", r#"["training-1"]"#),
        ("PUT", "/api/keyboard", "null"),
        ("PUT", "/api/keyboard", "true"),
        ("PUT", "/api/keyboard", "\"enabled\""),
        ("PUT", "/api/keyboard", "1"),
        ("PUT", "/api/setpoint", "[]"),
    ] {
        let (s, json) = call(&rig, method, path, t, Some(body)).await;
        assert_eq!(
            s,
            StatusCode::UNPROCESSABLE_ENTITY,
            "{method} {path} {body}: {json}"
        );
        assert!(
            json["error"].as_str().unwrap().contains("JSON object"),
            "{json}"
        );
    }
    // Not JSON at all stays 400.
    for body in ["nul", "[1,", "", "{\"enabled\":true} x"] {
        let (s, json) = put(&rig, "/api/keyboard", body).await;
        assert_eq!(s, StatusCode::BAD_REQUEST, "{body:?}: {json}");
    }
    // The object form works.
    let (s, _) = put(&rig, "/api/setpoint", r#"{"goal_m":[0.01,0.12]}"#).await;
    assert_eq!(s, StatusCode::OK);
    let after = state_where(&rig, "the goal set", |s| {
        s["goal_m"] == serde_json::json!([0.01, 0.12])
    })
    .await;
    assert_eq!(
        after["keyboard"], before["keyboard"],
        "a refused body changed the keyboard"
    );
    assert_eq!(after["impedance"], before["impedance"]);
    assert_eq!(after["planner"], before["planner"]);
    assert_eq!(after["session"]["folder"], before["session"]["folder"]);
}
