//! REST through `router().oneshot()` and the WebSocket through a real socket on 127.0.0.1:0,
//! against a running control loop with the simulated robot and a label-level participant.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod support;

use std::time::Duration;

use axum::http::StatusCode;
use futures_util::StreamExt;
use softbci_server::config::Config;
use support::{Rig, TOKEN, call_with};
use tokio_util::sync::CancellationToken;

static RIGS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);

fn rig() -> Rig {
    rig_with("")
}

fn rig_with(overlay: &str) -> Rig {
    let text = format!("[sources]\nparticipant = \"label\"\n{overlay}");
    // Sessions record into a fresh temporary folder, never into the source tree.
    let dir = std::env::temp_dir().join(format!(
        "softbci-http-{}-{}",
        std::process::id(),
        RIGS.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
    ));
    Rig::start(dir, &text)
}

async fn call(
    rig: &Rig,
    method: &str,
    path: &str,
    token: Option<&str>,
    body: Option<&str>,
) -> (StatusCode, serde_json::Value) {
    let auth = token.map(|t| format!("Bearer {t}"));
    let headers: Vec<(&str, &str)> = auth.iter().map(|a| ("authorization", a.as_str())).collect();
    call_with(rig, method, path, &headers, body).await
}

/// Waits (5 s at most) until the published state satisfies `f`; returns it.
async fn state_where(
    rig: &Rig,
    what: &str,
    f: impl Fn(&serde_json::Value) -> bool,
) -> serde_json::Value {
    let deadline = std::time::Instant::now() + Duration::from_secs(5);
    loop {
        let (_, st) = call(rig, "GET", "/api/state", None, None).await;
        if f(&st) {
            return st;
        }
        assert!(std::time::Instant::now() < deadline, "never {what}: {st}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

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
async fn impedance_accepts_the_three_forms_and_rejects_invalid_values_unchanged() {
    let rig = rig();
    let t = Some(TOKEN);
    let (s, g) = call(
        &rig,
        "PUT",
        "/api/impedance",
        t,
        Some(r#"{"mode":"oriented","k_perp_n_per_m":500,"k_par_n_per_m":50,"theta_perp_rad":1.31,"kd_ns_per_m":1.5}"#),
    )
    .await;
    assert_eq!(s, StatusCode::OK, "{g}");
    // The paper's ADL stiffness: [[79.9, 112.1], [112.1, 470.1]] N/m.
    let kp = &g["kp_n_per_m"];
    for (got, want) in [(&kp[0][0], 79.9), (&kp[0][1], 112.1), (&kp[1][1], 470.1)] {
        assert!((got.as_f64().unwrap() - want).abs() < 0.05, "{kp}");
    }
    let (s, _) = call(
        &rig,
        "PUT",
        "/api/impedance",
        t,
        Some(
            r#"{"mode":"matrix","kp_n_per_m":[[200,10],[10,300]],"kd_ns_per_m":[[1.5,0],[0,1.5]]}"#,
        ),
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
        let (s, json) = call(&rig, "PUT", "/api/impedance", t, Some(bad)).await;
        assert!(
            s == StatusCode::UNPROCESSABLE_ENTITY || s == StatusCode::BAD_REQUEST,
            "{bad}: {s}"
        );
        assert!(json["error"].is_string(), "{bad}: {json}");
    }
    let (s, _) = call(&rig, "PUT", "/api/impedance", t, Some("{not json")).await;
    assert_eq!(s, StatusCode::BAD_REQUEST);
    let (_, after) = call(&rig, "GET", "/api/impedance", None, None).await;
    assert_eq!(after, cur, "a rejected request changed the gains");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn planner_updates_merge_and_out_of_range_values_are_422() {
    let rig = rig();
    let t = Some(TOKEN);
    let (s, p) = call(
        &rig,
        "PUT",
        "/api/planner",
        t,
        Some(r#"{"dead_band":0.1,"step_mm":0.3}"#),
    )
    .await;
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
        let (s, json) = call(&rig, "PUT", "/api/planner", t, Some(bad)).await;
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
        let (s, json) = call(&rig, "PUT", "/api/keyboard", t, Some(body)).await;
        assert_eq!(s, StatusCode::BAD_REQUEST, "{body:?}: {json}");
    }
    // The object form works.
    let (s, _) = call(
        &rig,
        "PUT",
        "/api/setpoint",
        t,
        Some(r#"{"goal_m":[0.01,0.12]}"#),
    )
    .await;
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

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn keyboard_mode_moves_the_attractor_only_when_enabled() {
    let rig = rig();
    let t = Some(TOKEN);
    let (s, _) = call(&rig, "POST", "/api/key", t, Some(r#"{"key":"positive"}"#)).await;
    assert_eq!(s, StatusCode::CONFLICT);
    let (s, _) = call(&rig, "PUT", "/api/keyboard", t, Some(r#"{"enabled":true}"#)).await;
    assert_eq!(s, StatusCode::OK);
    let (s, _) = call(
        &rig,
        "PUT",
        "/api/attractor",
        t,
        Some(r#"{"attractor_m":[0.0,0.15]}"#),
    )
    .await;
    assert_eq!(s, StatusCode::OK);
    tokio::time::sleep(Duration::from_millis(60)).await;
    let (_, before) = call(&rig, "GET", "/api/state", None, None).await;
    for _ in 0..5 {
        let (s, _) = call(&rig, "POST", "/api/key", t, Some(r#"{"key":"positive"}"#)).await;
        assert_eq!(s, StatusCode::OK);
    }
    tokio::time::sleep(Duration::from_millis(60)).await;
    let (_, after) = call(&rig, "GET", "/api/state", None, None).await;
    let dx = after["attractor_m"][0].as_f64().unwrap() - before["attractor_m"][0].as_f64().unwrap();
    // Five steps right on the screen: −1 mm in base x.
    assert!((dx + 1e-3).abs() < 1e-9, "dx {dx}");
}

/// Every route of `router()` but the WebSocket, with its methods (docs/api.md).
const ROUTES: [(&str, &[&str]); 28] = [
    ("/api/health", &["get"]),
    ("/api/state", &["get"]),
    ("/api/scene", &["get"]),
    ("/api/impedance", &["get", "put"]),
    ("/api/planner", &["get", "put"]),
    ("/api/setpoint", &["put"]),
    ("/api/attractor", &["put"]),
    ("/api/keyboard", &["put"]),
    ("/api/key", &["post"]),
    ("/api/estop", &["post"]),
    ("/api/resume", &["post"]),
    ("/api/sessions", &["get", "post"]),
    ("/api/sessions/stop", &["post"]),
    ("/api/sessions/{folder}", &["get"]),
    ("/api/sessions/{folder}/report", &["get"]),
    ("/api/train", &["post"]),
    ("/api/train/{id}", &["get"]),
    ("/api/model", &["get"]),
    ("/api/model/accept", &["post"]),
    ("/api/openapi.json", &["get"]),
    ("/api/presets", &["get", "put"]),
    ("/api/presets/select", &["post"]),
    ("/api/presets/lock", &["put"]),
    ("/api/contact", &["put"]),
    ("/api/study", &["get", "post"]),
    ("/api/study/protocol", &["get"]),
    ("/api/study/next", &["post"]),
    ("/api/study/skip", &["post"]),
];

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_openapi_document_lists_every_route_with_exactly_its_methods() {
    let rig = rig();
    let (s, doc) = call(&rig, "GET", "/api/openapi.json", None, None).await;
    assert_eq!(s, StatusCode::OK);
    let paths = doc["paths"].as_object().unwrap();
    let documented: std::collections::BTreeSet<(String, String)> = paths
        .iter()
        .flat_map(|(p, item)| {
            item.as_object()
                .unwrap()
                .keys()
                .map(move |m| (p.clone(), m.clone()))
        })
        .collect();
    let expected: std::collections::BTreeSet<(String, String)> = ROUTES
        .iter()
        .flat_map(|(p, ms)| ms.iter().map(move |m| ((*p).to_owned(), (*m).to_owned())))
        .collect();
    assert_eq!(documented, expected, "the document's operations");
    // The server agrees: each documented method is routed (not 405), every other method of
    // the same path is 405 (so the path is a route, with no undocumented method).
    for (path, methods) in ROUTES {
        let url = path.replace("{folder}", "x").replace("{id}", "x");
        for m in ["GET", "PUT", "POST", "DELETE", "PATCH"] {
            let (s, json) = call(&rig, m, &url, None, None).await;
            let documented = methods.contains(&m.to_lowercase().as_str());
            if documented {
                assert_ne!(s, StatusCode::METHOD_NOT_ALLOWED, "{m} {url}: {json}");
            } else {
                assert_eq!(s, StatusCode::METHOD_NOT_ALLOWED, "{m} {url}: {json}");
            }
        }
    }
    // Operator operations declare the token, and only they: every non-GET but the e-stop.
    for (path, item) in paths {
        for (method, op) in item.as_object().unwrap() {
            let operator = method != "get" && path != "/api/estop";
            assert_eq!(op.get("security").is_some(), operator, "{method} {path}");
            let codes = op["responses"].as_object().unwrap();
            assert_eq!(codes.contains_key("401"), operator, "{method} {path} 401");
            for code in ["403", "421"] {
                assert!(codes.contains_key(code), "{method} {path} lacks {code}");
            }
            if op.get("requestBody").is_some() {
                for code in ["400", "422"] {
                    assert!(codes.contains_key(code), "{method} {path} lacks {code}");
                }
            }
        }
    }
    assert_eq!(
        doc["components"]["securitySchemes"]["operator"]["scheme"],
        "bearer"
    );
    // The constraints the server enforces are in the schemas.
    let schemas = &doc["components"]["schemas"];
    for (schema, field) in [
        ("SetpointRequest", "goal_m"),
        ("AttractorRequest", "attractor_m"),
    ] {
        let f = &schemas[schema]["properties"][field];
        assert_eq!(
            (f["minItems"].as_u64(), f["maxItems"].as_u64()),
            (Some(2), Some(2)),
            "{schema}.{field}: {f}"
        );
    }
    let iso = &schemas["ImpedanceRequest"]["oneOf"][0]["properties"]["kp_n_per_m"];
    assert_eq!(
        (iso["exclusiveMinimum"].as_f64(), iso["maximum"].as_f64()),
        (Some(0.0), Some(5000.0)),
        "{iso}"
    );
    let dead_band = &schemas["PlannerRequest"]["properties"]["dead_band"];
    assert_eq!(
        dead_band["exclusiveMaximum"].as_f64(),
        Some(0.5),
        "{dead_band}"
    );
    let train = &schemas["TrainRequest"]["anyOf"];
    assert_eq!(train[0]["required"][0], "imagery", "{train}");
    assert_eq!(train[1]["required"][0], "jaw", "{train}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_websocket_sends_the_scene_then_snapshots_to_many_clients() {
    let rig = rig();
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let server_shutdown = CancellationToken::new();
    let server = tokio::spawn(softbci_server::http::serve(
        listener,
        rig.state.clone(),
        server_shutdown.clone(),
    ));
    let mut clients = Vec::new();
    for _ in 0..5 {
        let (ws, _) = tokio_tungstenite::connect_async(format!("ws://{addr}/ws"))
            .await
            .unwrap();
        clients.push(ws);
    }
    for ws in &mut clients {
        let first = ws.next().await.unwrap().unwrap().into_text().unwrap();
        let scene: serde_json::Value = serde_json::from_str(&first).unwrap();
        assert_eq!(scene["type"], "scene");
        let mut times = Vec::new();
        while times.len() < 10 {
            let msg = tokio::time::timeout(Duration::from_secs(5), ws.next())
                .await
                .unwrap()
                .unwrap()
                .unwrap()
                .into_text()
                .unwrap();
            let v: serde_json::Value = serde_json::from_str(&msg).unwrap();
            if v["type"] == "snapshot" {
                times.push(v["t_secs"].as_f64().unwrap());
            }
        }
        assert!(times.windows(2).all(|w| w[1] >= w[0]));
    }
    // One client sends garbage: it is ignored (read-only socket), the stream goes on.
    use futures_util::SinkExt;
    clients[0]
        .send(tokio_tungstenite::tungstenite::Message::Text(
            r#"{"type":"estop"}"#.into(),
        ))
        .await
        .unwrap();
    let msg = clients[0].next().await.unwrap().unwrap();
    assert!(msg.is_text());
    let (_, state) = call(&rig, "GET", "/api/state", None, None).await;
    assert_ne!(state["mode"]["kind"], "e_stopped");
    server_shutdown.cancel();
    drop(clients);
    server.await.unwrap().unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_calibration_follows_the_configured_graz_timings() {
    // Short, distinctive timings, ×10 clock: 4 trials of 1.0 s + 0.25 s rest ≈ 5.6 s engine time.
    let rig = rig_with(
        "[server]\nclock_speed = 10.0\n[session]\nautostart = \"none\"\n[calibration]\n\
         trials_per_class = 7\nlead_in_secs = 0.5\nbeep_secs = 0.3\ncue_secs = 0.5\n\
         cue_duration_secs = 0.4\ntrial_secs = 1.0\nrest_min_secs = 0.25\nrest_max_secs = 0.25\n\
         lead_out_secs = 0.1\n",
    );
    let mut markers = rig.state.live.markers.subscribe();
    // The request's trials_per_class overrides the configured 7.
    let (s, info) = call(
        &rig,
        "POST",
        "/api/sessions",
        Some(TOKEN),
        Some(r#"{"kind":"imagery_calibration","trials_per_class":2,"seed":5}"#),
    )
    .await;
    assert_eq!(s, StatusCode::CREATED, "{info}");
    let mut seen: Vec<(String, f64)> = Vec::new();
    let collect = async {
        loop {
            let text = markers.recv().await.unwrap();
            let m: serde_json::Value = serde_json::from_str(&text).unwrap();
            let kind = m["kind"].as_str().unwrap().to_owned();
            seen.push((kind.clone(), m["t_secs"].as_f64().unwrap()));
            if kind == "protocol_ended" {
                break;
            }
        }
    };
    tokio::time::timeout(Duration::from_secs(30), collect)
        .await
        .expect("the calibration ends");
    let times = |k: &str| -> Vec<f64> {
        seen.iter()
            .filter(|(kind, _)| kind == k)
            .map(|(_, t)| *t)
            .collect()
    };
    let (fix, beep, cue, off) = (
        times("fixation"),
        times("beep"),
        times("cue"),
        times("cue_off"),
    );
    assert_eq!(fix.len(), 4, "2 trials per class: {seen:?}");
    assert!(
        beep.len() == 4 && cue.len() == 4 && off.len() == 4,
        "{seen:?}"
    );
    // Marker times are schedule times on the EEG clock; allow one control period of rounding.
    let tol = 0.02 + 1e-9;
    for i in 0..4 {
        assert!((beep[i] - fix[i] - 0.3).abs() <= tol, "beep {i}: {seen:?}");
        assert!((cue[i] - fix[i] - 0.5).abs() <= tol, "cue {i}: {seen:?}");
        assert!(
            (off[i] - cue[i] - 0.4).abs() <= tol,
            "cue off {i}: {seen:?}"
        );
        if i > 0 {
            // Trial 1.0 s + rest 0.25 s between fixations.
            assert!(
                (fix[i] - fix[i - 1] - 1.25).abs() <= tol,
                "trial {i}: {seen:?}"
            );
        }
    }
    // An invalid timing in the file is refused naming the section.
    let bad = Config::from_layers(Some(("[calibration]\nbeep_secs = 4.0\n", "bad.toml")))
        .unwrap()
        .validate()
        .unwrap_err()
        .to_string();
    assert!(bad.contains("calibration") && bad.contains("beep"), "{bad}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_live_adl_session_simulates_the_button_and_measures_the_spray() {
    let rig = rig_with("[server]\nclock_speed = 20.0\n[session]\nautostart = \"none\"\n");
    let (s, info) = call(
        &rig,
        "POST",
        "/api/sessions",
        Some(TOKEN),
        Some(r#"{"kind":"adl_task","duration_secs":90}"#),
    )
    .await;
    assert_eq!(s, StatusCode::CREATED, "{info}");
    let folder = info["folder"].as_str().unwrap().to_owned();
    // The label-level participant steers to the goal behind the nozzle and presses it.
    let mut state = rig.state.live.state.clone();
    // The frame published before the start counts as seen: the next one is from the session.
    state.borrow_and_update();
    let first = tokio::time::timeout(Duration::from_secs(60), async {
        loop {
            state.changed().await.unwrap();
            let f = state.borrow().clone();
            let adl = f.adl.clone().expect("an ADL session shows its button");
            if let Some(t) = adl.time_to_first_spray_s {
                return (t, adl);
            }
        }
    })
    .await
    .expect("the button sprays within 90 s of task time");
    let (t_first, adl) = first;
    assert!((1.0..90.0).contains(&t_first), "first spray at {t_first} s");
    // Spraying takes at least the valve force (0.8 N for the default button).
    assert!(adl.peak_force_n >= 0.8, "{adl:?}");
    assert!(adl.sprays >= 1);
    let (s, _) = call(&rig, "POST", "/api/sessions/stop", Some(TOKEN), None).await;
    assert_eq!(s, StatusCode::OK);
    // Outside the session the button is gone.
    tokio::time::sleep(Duration::from_millis(100)).await;
    assert!(rig.state.live.state.borrow().adl.is_none());
    // The recording ends with the task's metrics.
    let events =
        std::fs::read_to_string(rig.state.live.recordings.join(&folder).join("events.jsonl"))
            .unwrap();
    let report: serde_json::Value = events
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .find(|v| v["type"] == "adl_report")
        .expect("an adl_report line");
    let recorded = report["report"]["time_to_first_spray_s"].as_f64().unwrap();
    assert!((recorded - t_first).abs() < 1e-9, "{report}");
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
    let (s, p) = call(
        &rig,
        "PUT",
        "/api/presets/lock",
        t,
        Some(r#"{"locked":true}"#),
    )
    .await;
    assert_eq!(
        (s, &p["locked"]),
        (StatusCode::OK, &serde_json::json!(true))
    );
    let (s, body) = call(
        &rig,
        "POST",
        "/api/presets/select",
        t,
        Some(r#"{"name":"press"}"#),
    )
    .await;
    assert_eq!(s, StatusCode::CONFLICT, "{body}");
    call(
        &rig,
        "PUT",
        "/api/presets/lock",
        t,
        Some(r#"{"locked":false}"#),
    )
    .await;
    let (s, p) = call(
        &rig,
        "POST",
        "/api/presets/select",
        t,
        Some(r#"{"name":"press"}"#),
    )
    .await;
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
    let (s, body) = call(
        &rig,
        "POST",
        "/api/presets/select",
        t,
        Some(r#"{"name":"free"}"#),
    )
    .await;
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
