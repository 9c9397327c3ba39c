//! What the running loop publishes: the WebSocket's scene and snapshots, a calibration's markers,
//! a live ADL session's measurements.

use std::time::Duration;

use axum::http::StatusCode;
use futures_util::StreamExt;
use softbci_server::config::Config;
use tokio_util::sync::CancellationToken;

use super::{call, post, rig, rig_with};
use crate::support::TOKEN;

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
    let (s, info) = post(
        &rig,
        "/api/sessions",
        r#"{"kind":"imagery_calibration","trials_per_class":2,"seed":5}"#,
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
    let (s, info) = post(
        &rig,
        "/api/sessions",
        r#"{"kind":"adl_task","duration_secs":90}"#,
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
            if let Some(t) = adl.time_to_first_spray_secs {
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
    let recorded = report["report"]["time_to_first_spray_secs"]
        .as_f64()
        .unwrap();
    assert!((recorded - t_first).abs() < 1e-9, "{report}");
}
