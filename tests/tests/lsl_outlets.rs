//! The live console's LSL outlets (`[outlets] lsl = true`): an LSL client (as LabRecorder)
//! receives the classifier labels, the timeline markers and the robot state, stamped on the LSL
//! clock. Runs in a private loopback-only network namespace (LSL discovery multicasts).

use std::time::{Duration, Instant};

use labstream::{Inlet, Query};
use softbci_core::engine::MarkerKind;
use softbci_e2e::Console;
use softbci_e2e::reliability::{in_private_netns, operator};
use softbci_hardware::lsl::ROBOT_STATE_CHANNELS;
use softbci_server::wire::annotation_text;

const T: Duration = Duration::from_secs(10);

fn open(name: &str) -> Inlet {
    let info = labstream::resolve_first(&Query::name(name), T)
        .unwrap()
        .unwrap_or_else(|| panic!("stream {name} not found within {T:?}"));
    Inlet::builder(&info).open(T).unwrap()
}

/// Pulls text samples until `done` says so (or panics after `T`).
fn pull_text_until(inlet: &mut Inlet, what: &str, mut done: impl FnMut(f64, &str) -> bool) {
    let end = Instant::now() + T;
    loop {
        assert!(Instant::now() < end, "no {what} within {T:?}");
        if let Some((ts, v)) = inlet.pull_text(Duration::from_millis(100)).unwrap()
            && done(ts, &v[0])
        {
            return;
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_console_publishes_labels_markers_and_robot_state_on_lsl() {
    if !in_private_netns("lsl_outlets::the_console_publishes_labels_markers_and_robot_state_on_lsl")
    {
        return;
    }
    let rig = Console::start(
        "[sources]\nparticipant = \"label\"\n[outlets]\nlsl = true\nrobot_state_hz = 50.0\n\
         [outlets.lsl_streams]\nsource_id_prefix = \"e2e\"\n",
    )
    .await;
    let phi_max = rig.state.live.scene.robot.phi_max_rad;
    let (mut labels, mut cues, mut robot) = tokio::task::spawn_blocking(|| {
        (
            open("softbci-labels"),
            open("softbci-cues"),
            open("softbci-robot"),
        )
    })
    .await
    .unwrap();
    assert_eq!(robot.info().channel_count(), ROBOT_STATE_CHANNELS.len());

    // Markers: an e-stop and a resume by the operator arrive with their EDF+ texts, in order.
    let (estop, resumed) = (
        annotation_text(&MarkerKind::EStop),
        annotation_text(&MarkerKind::Resumed),
    );
    let cues_task = tokio::task::spawn_blocking(move || {
        let mut seen = Vec::new();
        pull_text_until(&mut cues, "e-stop and resume markers", |ts, text| {
            seen.push((ts, text.to_owned()));
            seen.iter().any(|(_, t)| *t == resumed)
        });
        seen
    });
    // Give the marker inlet time to connect before the markers are pushed.
    tokio::time::sleep(Duration::from_millis(500)).await;
    assert_eq!(
        operator(rig.addr, "POST", "/api/estop", "").await.status,
        200
    );
    assert_eq!(
        operator(rig.addr, "POST", "/api/resume", "").await.status,
        200
    );
    let seen = cues_task.await.unwrap();
    let i_stop = seen.iter().position(|(_, t)| *t == estop);
    let i_resume = seen
        .iter()
        .position(|(_, t)| *t == annotation_text(&MarkerKind::Resumed));
    assert!(
        matches!((i_stop, i_resume), (Some(a), Some(b)) if a < b),
        "markers in order: {seen:?}"
    );

    let (labels_seen, robot_seen) = tokio::task::spawn_blocking(move || {
        // Labels: JSON text with both decisions, from the simulated classifiers (external).
        let mut labels_seen = Vec::new();
        pull_text_until(&mut labels, "10 labels", |ts, text| {
            labels_seen.push((ts, text.to_owned()));
            labels_seen.len() >= 10
        });
        // Robot state: 50 samples (≈ 1 s at 50 Hz).
        let end = Instant::now() + T;
        let mut robot_seen: Vec<(f64, Vec<f64>)> = Vec::new();
        while robot_seen.len() < 50 {
            assert!(
                Instant::now() < end,
                "robot state: {} samples",
                robot_seen.len()
            );
            if let Some(s) = robot.pull::<f64>(Duration::from_millis(100)).unwrap() {
                robot_seen.push(s);
            }
        }
        (labels_seen, robot_seen)
    })
    .await
    .unwrap();
    let now = labstream::clock();
    for (ts, text) in &labels_seen {
        let v: serde_json::Value = serde_json::from_str(text).unwrap();
        assert!(
            v["imagery"].is_boolean() && v["clench"].is_boolean(),
            "{text}"
        );
        assert_eq!(v["source"], "external", "{text}");
        // Stamped on the LSL clock (engine time mapped at real time), within the last seconds.
        assert!(
            (now - ts) > 0.0 && (now - ts) < 15.0,
            "label at {ts}, now {now}"
        );
    }
    let mut last_ts = f64::NEG_INFINITY;
    for (ts, v) in &robot_seen {
        assert_eq!(v.len(), 7);
        assert!(v.iter().all(|x| x.is_finite()), "{v:?}");
        // The end effector and the attractor hang 0.1–0.2 m below the base, |x| < 5 cm.
        for (x, y) in [(v[0], v[1]), (v[3], v[4])] {
            assert!(x.abs() < 0.05 && (0.1..0.2).contains(&y), "{v:?}");
        }
        assert!(
            v[5..7].iter().all(|p| (0.0..=phi_max + 1e-12).contains(p)),
            "{v:?}"
        );
        assert!(*ts > last_ts, "timestamps increase");
        last_ts = *ts;
    }
    // 50 samples at 50 Hz span about a second of the LSL clock.
    let span = robot_seen[49].0 - robot_seen[0].0;
    assert!((0.9..1.3).contains(&span), "49 periods took {span} s");
    rig.stop().await;
}
