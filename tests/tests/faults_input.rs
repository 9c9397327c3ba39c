//! Bad input over a real socket: generated invalid REST bodies for every mutating endpoint
//! (unknown, missing, mistyped and out-of-range fields, bad enum values, broken and non-object
//! JSON, deep nesting), fuzzed query strings and path parameters, wrong content types, oversized
//! bodies and unknown methods. Every answer must be a 4xx with a JSON `error` message, the
//! console must not panic, and the state must not change.
//!
//! The cases come from proptest strategies sampled with a fixed seed (no shrinking: a failure
//! prints the exact request).

mod bodies;
mod endpoints;

use proptest::prelude::*;
use proptest::strategy::{Union, ValueTree};
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};
use serde_json::{Value, json};
use softbci_e2e::Console;
use softbci_e2e::TOKEN;
use softbci_e2e::reliability::{Auth, Reply, raw_request, request, state_json};

use bodies::broken_body;
use endpoints::endpoints;

/// Generated bodies per run.
const BODY_CASES: usize = 600;
/// Generated query strings and path parameters per run.
const URL_CASES: usize = 200;
/// The fields a request could change.
fn observable(s: &Value) -> Value {
    json!({
        "mode": s["mode"], "attractor_m": s["attractor_m"], "goal_m": s["goal_m"],
        "axis": s["axis"], "keyboard": s["keyboard"], "decoding": s["decoding"],
        "impedance": s["impedance"], "planner": s["planner"], "session": s["session"],
        "protocol": s["protocol"],
    })
}

fn check_error(what: &str, r: &Reply) {
    assert!(
        (400..500).contains(&r.status),
        "{what}: expected a 4xx, got {} {:.300}",
        r.status,
        r.body
    );
    assert!(
        r.error_message().is_some(),
        "{what}: {} without a JSON error message: {:.300}",
        r.status,
        r.body
    );
}

fn runner() -> TestRunner {
    TestRunner::new_with_rng(
        Config {
            failure_persistence: None,
            ..Config::default()
        },
        TestRng::from_seed(RngAlgorithm::ChaCha, &[7; 32]),
    )
}

/// A console whose state changes only on command, with no session running (so session
/// requests reach validation instead of "busy").
async fn still_console() -> Console {
    Console::start("[sources]\nparticipant = \"none\"\n[session]\nautostart = \"none\"\n").await
}

/// A [`still_console`] once its robot is up, and what a request could change in its state then.
async fn robot_up() -> (Console, Value) {
    let rig = still_console().await;
    rig.wait_for(std::time::Duration::from_secs(10), "the robot", |f| {
        f.robot.is_some()
    })
    .await;
    let before = observable(&state_json(rig.addr).await);
    (rig, before)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn generated_invalid_bodies_get_a_4xx_message_and_change_nothing() {
    let (rig, before) = robot_up().await;
    let eps = endpoints();
    let strategy = Union::new(
        eps.iter()
            .enumerate()
            .map(|(i, ep)| broken_body(ep).prop_map(move |(d, b)| (i, d, b)).boxed()),
    );
    let mut runner = runner();
    let mut by_status = std::collections::BTreeMap::<u16, usize>::new();
    for case in 0..BODY_CASES {
        let (i, what, body) = strategy.new_tree(&mut runner).unwrap().current();
        let ep = &eps[i];
        let r = request(
            rig.addr,
            ep.method,
            ep.path,
            Auth::Bearer(TOKEN),
            Some(&body),
        )
        .await;
        let label = format!(
            "case {case}: {} {} ({what}) body {:?}",
            ep.method,
            ep.path,
            String::from_utf8_lossy(&body[..body.len().min(300)])
        );
        check_error(&label, &r);
        *by_status.entry(r.status).or_default() += 1;
        if case % 50 == 49 {
            assert_eq!(
                observable(&state_json(rig.addr).await),
                before,
                "state changed by one of cases {}..={case}",
                case - 49
            );
        }
    }
    assert_eq!(observable(&state_json(rig.addr).await), before);
    eprintln!("{BODY_CASES} invalid bodies: statuses {by_status:?}");
    rig.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn fuzzed_urls_wrong_content_types_and_huge_bodies_are_refused_cleanly() {
    let (rig, before) = robot_up().await;
    let mut runner = runner();
    // Query strings on the read-only endpoints are ignored; path parameters that name nothing
    // are a JSON 404.
    let query = proptest::collection::vec(
        prop_oneof![
            "[a-zA-Z0-9_=&.-]{0,12}",
            "%[0-9A-Fa-f]{2}",
            Just("%".to_owned()),
            Just("%zz".to_owned()),
            Just("%00".to_owned()),
            Just("%2e%2e%2f".to_owned()),
            "[a-z]{1,4}=\\PC{0,4}".prop_map(|s| s.replace(' ', "+")),
        ],
        0..8,
    )
    .prop_map(|parts| parts.concat());
    for case in 0..URL_CASES {
        let q = query.new_tree(&mut runner).unwrap().current();
        // Only characters a request target may carry; everything else percent-encoded.
        let q: String = q
            .chars()
            .map(|c| {
                if c.is_ascii_alphanumeric() || "-._~!$&'()*+,;=:@/?%".contains(c) {
                    c.to_string()
                } else {
                    format!("%{:02X}", c as u32 & 0xff)
                }
            })
            .collect();
        for path in [
            "/api/state",
            "/api/health",
            "/api/impedance",
            "/api/planner",
            "/api/sessions",
            "/api/model",
            "/api/scene",
        ] {
            let r = request(rig.addr, "GET", &format!("{path}?{q}"), Auth::None, None).await;
            assert!(
                r.status == 200 || ((400..500).contains(&r.status) && r.error_message().is_some()),
                "case {case}: GET {path}?{q}: {} {:.200}",
                r.status,
                r.body
            );
        }
        let param: String = q.chars().filter(|c| !"?/".contains(*c)).take(40).collect();
        let param = if param.is_empty() {
            "x".to_owned()
        } else {
            param
        };
        for path in ["/api/sessions/", "/api/train/"] {
            let r = request(rig.addr, "GET", &format!("{path}{param}"), Auth::None, None).await;
            check_error(&format!("case {case}: GET {path}{param}"), &r);
        }
        let r = request(
            rig.addr,
            "GET",
            &format!("/api/zz-{param}"),
            Auth::None,
            None,
        )
        .await;
        check_error(&format!("case {case}: GET /api/zz-{param}"), &r);
    }
    // A JSON body with the wrong or no content type.
    for ct in [
        "text/plain",
        "application/x-www-form-urlencoded",
        "multipart/form-data",
        "",
    ] {
        let body = r#"{"enabled":true}"#;
        let header = if ct.is_empty() {
            String::new()
        } else {
            format!("Content-Type: {ct}\r\n")
        };
        let r = raw_request(
            rig.addr,
            format!(
                "PUT /api/keyboard HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\n\
                 Authorization: Bearer {TOKEN}\r\n{header}Content-Length: {}\r\n\r\n{body}",
                body.len()
            )
            .as_bytes(),
        )
        .await;
        check_error(&format!("content type {ct:?}"), &r);
    }
    // A body far over any sensible size.
    let mut big = br#"{"note":""#.to_vec();
    big.extend(std::iter::repeat_n(b'a', 3 << 20));
    big.extend(br#"","kind":"free_control"}"#);
    let r = request(
        rig.addr,
        "POST",
        "/api/sessions",
        Auth::Bearer(TOKEN),
        Some(&big),
    )
    .await;
    check_error("a 3 MiB body", &r);
    assert_eq!(observable(&state_json(rig.addr).await), before);
    rig.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn unknown_methods_get_a_json_error() {
    let rig = still_console().await;
    for (method, path) in [
        ("DELETE", "/api/state"),
        ("PATCH", "/api/impedance"),
        ("POST", "/api/state"),
        ("PUT", "/api/estop"),
        ("DELETE", "/api/sessions"),
        ("GET", "/api/estop"),
    ] {
        let r = request(rig.addr, method, path, Auth::Bearer(TOKEN), Some(b"{}")).await;
        check_error(&format!("{method} {path}"), &r);
    }
    rig.stop().await;
}
