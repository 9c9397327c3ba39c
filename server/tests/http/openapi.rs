//! The OpenAPI document against the router's routes and methods.

use axum::http::StatusCode;

use super::{call, rig};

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
