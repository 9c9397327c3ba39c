//! Security of the console's HTTP surface: every operator operation in the OpenAPI document
//! rejects a missing or wrong operator token with 401 and changes nothing, and is not refused
//! for authorization with the right one; the e-stop needs no token; pages, `GET` endpoints and
//! the WebSocket are read-only; the static file server does not leave `web/`; no cross-origin
//! access is granted, and requests from foreign origins or for foreign hosts (DNS rebinding)
//! are refused, the WebSocket upgrade included.

use futures_util::{SinkExt, StreamExt};
use softbci_e2e::reliability::{Auth, raw_request, request, state_json};
use softbci_e2e::{Console, TOKEN};
use tokio_tungstenite::tungstenite::Message;

/// A console whose state only changes on command: no participant (no labels), simulated robot
/// at rest, free control running.
async fn still_console() -> Console {
    Console::start("[sources]\nparticipant = \"none\"\n").await
}

/// [`still_console`] once its simulated robot is up.
async fn still_console_with_robot() -> Console {
    let rig = still_console().await;
    rig.wait_for(std::time::Duration::from_secs(10), "the robot", |f| {
        f.robot.is_some()
    })
    .await;
    rig
}

/// The fields a command could change.
fn observable(s: &serde_json::Value) -> serde_json::Value {
    serde_json::json!({
        "mode": s["mode"], "attractor_m": s["attractor_m"], "goal_m": s["goal_m"],
        "axis": s["axis"], "keyboard": s["keyboard"], "decoding": s["decoding"],
        "impedance": s["impedance"], "planner": s["planner"],
        "session": s["session"]["folder"], "protocol": s["protocol"]["name"],
    })
}

/// A body that would be accepted with the token, so that the token is the only reason for a
/// refusal.
fn valid_body(method: &str, path: &str) -> Option<&'static str> {
    Some(match (method, path) {
        ("put", "/api/impedance") => r#"{"mode":"isotropic","kp_n_per_m":100,"kd_ns_per_m":2}"#,
        ("put", "/api/planner") => r#"{"step_mm":1.0}"#,
        ("put", "/api/setpoint") => r#"{"goal_m":[0.0,0.13]}"#,
        ("put", "/api/attractor") => r#"{"attractor_m":[0.001,0.13]}"#,
        ("put", "/api/keyboard") => r#"{"enabled":true}"#,
        ("post", "/api/key") => r#"{"key":"switch_axis"}"#,
        ("post", "/api/estop" | "/api/resume" | "/api/sessions/stop") => "",
        ("post", "/api/sessions") => r#"{"kind":"free_control"}"#,
        ("post", "/api/train") => r#"{"imagery":["a"],"jaw":["b"]}"#,
        ("post", "/api/model/accept") => r#"{"training_id":"training-1"}"#,
        ("put", "/api/presets") => {
            r#"{"presets":[{"name":"free","k_perp_n_per_m":300,"k_par_n_per_m":300,"theta_perp_rad":0,"kd_ns_per_m":1.5}],"cycle":["free"]}"#
        }
        ("post", "/api/presets/select") => r#"{"name":"free"}"#,
        ("post", "/api/study") => r#"{"participant":"P01"}"#,
        ("post", "/api/study/next") => r#"{"step":"calibrate_imagery"}"#,
        ("post", "/api/study/skip") => r#"{"step":"calibrate_imagery","reason":"test"}"#,
        ("put", "/api/presets/lock") => r#"{"locked":false}"#,
        ("put", "/api/contact") => {
            r#"{"enabled":false,"orient_stiffness":false,"min_force_n":0.4}"#
        }
        _ => return None,
    })
}

async fn openapi(rig: &Console) -> serde_json::Value {
    let r = request(rig.addr, "GET", "/api/openapi.json", Auth::None, None).await;
    assert_eq!(r.status, 200);
    r.json()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_operator_endpoint_rejects_a_wrong_token_and_none_refuses_the_right_one() {
    let rig = still_console_with_robot().await;
    let doc = openapi(&rig).await;
    let before = observable(&state_json(rig.addr).await);
    // `Authorization` header values that must not pass (None: no header).
    let wrong_auth: Vec<Option<String>> = vec![
        None,
        Some("Bearer wrong-token-0123456789abcdef".into()),
        Some("Bearer ".into()),
        Some(format!("Bearer {}", &TOKEN[..TOKEN.len() - 1])),
        Some(format!("Bearer {TOKEN}x")),
        Some(TOKEN.into()),
        Some(format!("Basic {TOKEN}")),
        Some(format!("bearer{TOKEN}")),
        Some(format!("Token {TOKEN}")),
    ];
    let mut checked = Vec::new();
    for (path, item) in doc["paths"].as_object().unwrap() {
        for (method, op) in item.as_object().unwrap() {
            let secured = op.get("security").is_some();
            if method == "get" {
                assert!(!secured, "GET {path} should be open (read-only)");
                continue;
            }
            if path == "/api/estop" {
                assert!(!secured, "the e-stop must need no token");
                continue;
            }
            assert!(secured, "{method} {path} must declare the operator token");
            let url = path.replace("{folder}", "x").replace("{id}", "x");
            let body = valid_body(method, path)
                .unwrap_or_else(|| panic!("add a valid body for {method} {path}"));
            for header in &wrong_auth {
                let auth = header.as_deref().map_or(Auth::None, Auth::Raw);
                let r = request(
                    rig.addr,
                    &method.to_uppercase(),
                    &url,
                    auth,
                    Some(body.as_bytes()),
                )
                .await;
                assert_eq!(r.status, 401, "{method} {path} with {auth:?}: {}", r.body);
                let msg = r.error_message().unwrap_or_else(|| panic!("{}", r.body));
                assert!(msg.contains("token"), "{msg}");
                assert!(!r.body.contains(TOKEN));
                assert!(
                    r.header("www-authenticate")
                        .is_some_and(|v| v.starts_with("Bearer")),
                    "{:?}",
                    r.headers
                );
            }
            checked.push(format!("{} {path}", method.to_uppercase()));
        }
    }
    // Every mutating operation of the REST contract (docs/api.md) is in the document: a
    // missing one would escape this check.
    checked.sort();
    let mut expected = [
        "POST /api/key",
        "POST /api/model/accept",
        "POST /api/resume",
        "POST /api/sessions",
        "POST /api/sessions/stop",
        "POST /api/train",
        "POST /api/presets/select",
        "POST /api/study",
        "POST /api/study/next",
        "POST /api/study/skip",
        "PUT /api/attractor",
        "PUT /api/contact",
        "PUT /api/impedance",
        "PUT /api/presets",
        "PUT /api/presets/lock",
        "PUT /api/keyboard",
        "PUT /api/planner",
        "PUT /api/setpoint",
    ];
    expected.sort_unstable();
    assert_eq!(checked, expected);
    assert_eq!(observable(&state_json(rig.addr).await), before);
    // With the token, none of the same requests is refused for authorization (so the refusals
    // above were the token's): each is applied, or refused for what it asks in this state.
    let mut with_token = Vec::new();
    for op in &checked {
        let (method, path) = op.split_once(' ').unwrap();
        let url = path.replace("{folder}", "x").replace("{id}", "x");
        let body = valid_body(&method.to_lowercase(), path).unwrap();
        let r = request(
            rig.addr,
            method,
            &url,
            Auth::Bearer(TOKEN),
            Some(body.as_bytes()),
        )
        .await;
        assert!(
            matches!(r.status, 200 | 201 | 404 | 409 | 422),
            "{op} with the token: {} {}",
            r.status,
            r.body
        );
        if r.status >= 400 {
            let msg = r.error_message().unwrap_or_else(|| panic!("{}", r.body));
            assert!(!msg.contains("token"), "{op}: refused for the token: {msg}");
        }
        with_token.push(format!("{op} → {}", r.status));
    }
    // The ones this state lets through did change the console.
    rig.wait_for(std::time::Duration::from_secs(5), "keyboard on", |f| {
        f.keyboard
    })
    .await;
    assert_eq!(state_json(rig.addr).await["keyboard"], true);
    eprintln!("with the token: {with_token:?}");
    eprintln!("401 checked on {} operations: {checked:?}", checked.len());
    rig.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn pages_and_get_endpoints_are_open_and_change_nothing() {
    let rig = still_console_with_robot().await;
    let doc = openapi(&rig).await;
    let before = observable(&state_json(rig.addr).await);
    for page in ["/", "/projection", "/dashboard", "/cue"] {
        let r = request(rig.addr, "GET", page, Auth::None, None).await;
        assert_eq!(r.status, 200, "{page}");
        assert!(r.header("content-type").is_some_and(|c| c.contains("html")));
    }
    for path in doc["paths"].as_object().unwrap().keys() {
        if doc["paths"][path].get("get").is_none() {
            continue;
        }
        let url = path.replace("{folder}", "x").replace("{id}", "x");
        for _ in 0..3 {
            let r = request(rig.addr, "GET", &url, Auth::None, None).await;
            assert!(
                r.status == 200 || r.status == 404,
                "GET {url}: {} {}",
                r.status,
                r.body
            );
        }
    }
    assert_eq!(observable(&state_json(rig.addr).await), before);
    // No cross-origin grant: a page on another origin cannot read the state or preflight a
    // command.
    let r = raw_request(
        rig.addr,
        b"GET /api/state HTTP/1.1\r\nHost: localhost\r\nOrigin: http://evil.example\r\n\
          Connection: close\r\n\r\n",
    )
    .await;
    assert!(
        r.header("access-control-allow-origin").is_none(),
        "{:?}",
        r.headers
    );
    let r = raw_request(
        rig.addr,
        b"OPTIONS /api/estop HTTP/1.1\r\nHost: localhost\r\nOrigin: http://evil.example\r\n\
          Access-Control-Request-Method: POST\r\n\
          Access-Control-Request-Headers: authorization\r\nConnection: close\r\n\r\n",
    )
    .await;
    assert!(
        r.header("access-control-allow-origin").is_none(),
        "{:?}",
        r.headers
    );
    assert!(r.header("access-control-allow-headers").is_none());
    rig.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_static_file_server_never_leaves_the_web_folder() {
    let rig = still_console().await;
    for path in [
        "/../Cargo.toml",
        "/../../Cargo.toml",
        "/%2e%2e/Cargo.toml",
        "/%2e%2e%2fCargo.toml",
        "/..%2f..%2fCargo.toml",
        "/js/../../server/Cargo.toml",
        "/js/%2e%2e/%2e%2e/server/Cargo.toml",
        "/..\\..\\Cargo.toml",
        "/%5c..%5c..%5cCargo.toml",
        "//etc/passwd",
        "/%2fetc%2fpasswd",
        "/....//....//etc/passwd",
        "/index.html%00.js",
    ] {
        let r = raw_request(
            rig.addr,
            format!("GET {path} HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\n\r\n")
                .as_bytes(),
        )
        .await;
        assert!(
            !r.body.contains("[package]") && !r.body.contains("root:"),
            "{path} leaked a file: {} {:.200}",
            r.status,
            r.body
        );
        assert!(
            (400..500).contains(&r.status),
            "{path}: {} {:.200}",
            r.status,
            r.body
        );
    }
    rig.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn messages_sent_on_the_websocket_change_nothing() {
    let rig = still_console_with_robot().await;
    let before = observable(&state_json(rig.addr).await);
    let (mut ws, _) = tokio_tungstenite::connect_async(format!("ws://{}/ws", rig.addr))
        .await
        .unwrap();
    let first = ws.next().await.unwrap().unwrap();
    assert!(first.to_text().unwrap().contains("\"scene\""));
    let attempts: Vec<Message> = [
        "estop".to_owned(),
        r#"{"type":"estop"}"#.to_owned(),
        r#"{"type":"command","command":"EStop"}"#.to_owned(),
        r#"{"type":"key","key":"positive"}"#.to_owned(),
        r#"{"type":"keyboard","enabled":true}"#.to_owned(),
        r#"{"attractor_m":[0.02,0.12]}"#.to_owned(),
        format!(r#"{{"token":"{TOKEN}","type":"estop"}}"#),
        r#"{"mode":"isotropic","kp_n_per_m":4000,"kd_ns_per_m":50}"#.to_owned(),
        "x".repeat(200_000),
    ]
    .into_iter()
    .map(|t| Message::Text(t.into()))
    .chain([
        Message::Binary(vec![0xff, 0x00, 0x13, 0x37].into()),
        Message::Binary(vec![b'{'; 70_000].into()),
        Message::Ping(b"ping".to_vec().into()),
    ])
    .collect();
    for m in attempts {
        if ws.send(m).await.is_err() {
            break;
        }
    }
    // The stream goes on (or the server closed it); either way nothing changed.
    let mut snapshots = 0;
    while snapshots < 5 {
        match tokio::time::timeout(std::time::Duration::from_secs(5), ws.next()).await {
            Ok(Some(Ok(Message::Text(t)))) if t.contains("\"snapshot\"") => snapshots += 1,
            Ok(Some(Ok(_))) => {}
            _ => break,
        }
    }
    assert!(snapshots >= 1, "the stream kept going");
    // A fresh client still connects.
    let (mut ws2, _) = tokio_tungstenite::connect_async(format!("ws://{}/ws", rig.addr))
        .await
        .unwrap();
    assert!(ws2.next().await.unwrap().is_ok());
    assert_eq!(observable(&state_json(rig.addr).await), before);
    rig.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn foreign_origins_and_hosts_are_refused_the_websocket_included() {
    let rig = still_console_with_robot().await;
    let before = observable(&state_json(rig.addr).await);
    let addr = rig.addr;
    // A page on another site opening the WebSocket: refused before the upgrade.
    let upgrade = |origin: String| {
        let mut req =
            tokio_tungstenite::tungstenite::client::IntoClientRequest::into_client_request(
                format!("ws://{addr}/ws"),
            )
            .unwrap();
        req.headers_mut().insert("origin", origin.parse().unwrap());
        tokio_tungstenite::connect_async(req)
    };
    for origin in [
        "http://evil.example",
        "null",
        &format!("http://{addr}.evil.example"),
    ] {
        match upgrade(origin.to_owned()).await {
            Err(tokio_tungstenite::tungstenite::Error::Http(resp)) => {
                assert_eq!(resp.status(), 403, "{origin}");
            }
            other => panic!(
                "{origin}: the upgrade was not refused: {:?}",
                other.map(|_| ())
            ),
        }
    }
    // The console's own page may.
    let (mut ws, resp) = upgrade(format!("http://{addr}")).await.unwrap();
    assert_eq!(resp.status(), 101);
    assert!(
        ws.next()
            .await
            .unwrap()
            .unwrap()
            .to_text()
            .unwrap()
            .contains("\"scene\"")
    );
    // DNS rebinding: a foreign name for this address, on a page, the API and the upgrade.
    for path in ["/", "/api/state", "/api/openapi.json", "/ws"] {
        let r = raw_request(
            addr,
            format!(
                "GET {path} HTTP/1.1\r\nHost: evil.example:{}\r\nConnection: close, Upgrade\r\n\
                 Upgrade: websocket\r\nSec-WebSocket-Version: 13\r\n\
                 Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n\r\n",
                addr.port()
            )
            .as_bytes(),
        )
        .await;
        assert_eq!(r.status, 421, "{path}: {}", r.body);
        assert!(
            r.error_message()
                .is_some_and(|m| m.contains("evil.example")),
            "{}",
            r.body
        );
    }
    // A foreign page's e-stop (a cross-site form POST carries its Origin) changes nothing.
    let r = raw_request(
        addr,
        format!(
            "POST /api/estop HTTP/1.1\r\nHost: {addr}\r\nOrigin: http://evil.example\r\n\
             Content-Length: 0\r\nConnection: close\r\n\r\n"
        )
        .as_bytes(),
    )
    .await;
    assert_eq!(r.status, 403, "{}", r.body);
    tokio::time::sleep(std::time::Duration::from_millis(200)).await;
    assert_eq!(observable(&state_json(addr).await), before);
    rig.stop().await;
}
