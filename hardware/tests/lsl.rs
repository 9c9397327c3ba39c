//! LSL interop with pylsl (liblsl 1.18), both directions.
//!
//! LSL discovery multicasts and broadcasts, which must never leave this machine. Each test
//! therefore re-executes itself inside a fresh network namespace that has only `lo` up (with a
//! multicast route on it), waits for the child, and deletes the namespace. Creating a namespace
//! needs root and iproute2 (CI runs as root); if it is impossible the test FAILS with a message —
//! it never silently skips and never runs LSL on the real interfaces.
#![cfg(feature = "lsl")]
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::process::{Command, Stdio};
use std::sync::mpsc::sync_channel;
use std::time::{Duration, Instant};

use softbci_hardware::lsl::{
    EegEvent, LslEegInlet, LslInletConfig, LslOutletConfig, LslOutlets, ROBOT_STATE_CHANNELS,
    RobotStateSample, lsl_clock,
};

mod support;

/// Runs `body` inside a private network namespace with only loopback (see the module docs).
fn in_private_netns(test_name: &str, body: impl FnOnce()) {
    if support::netns::in_private_netns(test_name) {
        body();
    }
}

fn python() -> String {
    std::env::var("SOFTBCI_PYTHON").unwrap_or_else(|_| "python3".into())
}

fn peer() -> &'static str {
    concat!(env!("CARGO_MANIFEST_DIR"), "/tests/lsl_peer.py")
}

#[test]
fn rust_inlet_reads_a_pylsl_eeg_outlet_with_clock_correction() {
    in_private_netns(
        "rust_inlet_reads_a_pylsl_eeg_outlet_with_clock_correction",
        || {
            const N: usize = 375; // 3 s at 125 Hz
            let mut child = Command::new(python())
                .args([peer(), "outlet", "pylsl-eeg", "pylsl-eeg-1", &N.to_string()])
                .stdout(Stdio::inherit())
                .spawn()
                .expect("python with pylsl");
            let cfg = LslInletConfig {
                name: "pylsl-eeg".into(),
                resolve_timeout_ms: 15_000,
                channels: 3,
                ..LslInletConfig::default()
            };
            let (tx, rx) = sync_channel(1024);
            let (inlet, desc) = LslEegInlet::spawn(&cfg, tx).unwrap();
            assert_eq!(
                (desc.channels, desc.rate_hz, desc.source_id.as_str()),
                (3, 125.0, "pylsl-eeg-1")
            );
            assert_eq!(desc.labels, ["C3", "Cz", "C4"]);
            assert_eq!(desc.units, ["microvolts"; 3]);
            let mut t = Vec::new();
            let mut v = Vec::new();
            let mut correction = None;
            let mut dropped = 0;
            let deadline = Instant::now() + Duration::from_secs(20);
            while t.len() < N && Instant::now() < deadline {
                if let Ok(EegEvent::Chunk(c)) = rx.recv_timeout(Duration::from_millis(100)) {
                    t.extend_from_slice(&c.timestamps_secs);
                    v.extend_from_slice(&c.samples);
                    correction = c.time_correction_secs.or(correction);
                    dropped = c.dropped_total;
                }
            }
            let now = lsl_clock();
            inlet.stop();
            assert!(child.wait().unwrap().success(), "python outlet failed");
            assert_eq!(t.len(), N, "every sample arrived");
            assert_eq!(dropped, 0);
            for k in 0..N {
                let want = [k as f32, k as f32 + 0.5, -(k as f32)];
                assert_eq!(&v[3 * k..3 * k + 3], &want, "sample {k}");
            }
            // Clock-corrected, dejittered timestamps on our clock: increasing at 1/125 s, recent.
            assert!(t.windows(2).all(|w| w[1] > w[0]));
            let mut steps: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
            steps.sort_by(f64::total_cmp);
            let median = steps[steps.len() / 2];
            assert!((median - 0.008).abs() < 2e-4, "median step {median}");
            assert!(
                now - t[N - 1] < 3.0 && now - t[N - 1] > -0.1,
                "last sample {} s ago",
                now - t[N - 1]
            );
            // Same host: the measured offset is tiny.
            let tc = correction.expect("a clock-offset measurement");
            assert!(tc.abs() < 0.01, "time correction {tc}");
        },
    );
}

#[test]
fn pylsl_reads_the_label_cue_and_robot_state_outlets() {
    in_private_netns("pylsl_reads_the_label_cue_and_robot_state_outlets", || {
        let cfg = LslOutletConfig {
            labels_name: "t-labels".into(),
            cues_name: "t-cues".into(),
            robot_name: "t-robot".into(),
            source_id_prefix: "softbci-test".into(),
        };
        let outlets = LslOutlets::open(&cfg).unwrap();
        let child = Command::new(python())
            .args([peer(), "inlet", "t-labels", "t-cues", "t-robot", "2.5"])
            .stdout(Stdio::piped())
            .spawn()
            .expect("python with pylsl");
        assert!(
            outlets.wait_for_consumers(Duration::from_secs(20)),
            "pylsl connected"
        );
        assert_eq!(outlets.consumers(), [1, 1, 1]);
        std::thread::sleep(Duration::from_millis(200));
        for k in 0..20 {
            outlets
                .push_label(&format!("jaw=clench mi={}", k % 2), None)
                .unwrap();
            if k % 2 == 0 {
                outlets.push_cue(&format!("cue-{k}"), None).unwrap();
            }
            let s = RobotStateSample {
                ee_pose: [0.001 * f64::from(k), 0.135, -0.01],
                attractor_m: [0.0, 0.135 + 2e-4 * f64::from(k)],
                phi_rad: [1.0, 2.0 + f64::from(k)],
            };
            outlets.push_robot_state(&s, None).unwrap();
            std::thread::sleep(Duration::from_millis(10));
        }
        let out = child.wait_with_output().unwrap();
        assert!(out.status.success(), "python inlet failed");
        let json: serde_json::Value = serde_json::from_slice(&out.stdout).expect("peer JSON");
        let streams = &json["streams"];
        // The string each sample of a marker stream carried.
        let strings = |name: &str| -> Vec<&str> {
            streams[name]
                .as_array()
                .unwrap()
                .iter()
                .map(|s| s["value"][0].as_str().unwrap())
                .collect()
        };
        let labels = strings("t-labels");
        assert_eq!(labels.len(), 20);
        assert_eq!(labels[3], "jaw=clench mi=1");
        let cues = strings("t-cues");
        assert_eq!(
            cues,
            (0..20)
                .step_by(2)
                .map(|k| format!("cue-{k}"))
                .collect::<Vec<_>>()
        );
        let robot = streams["t-robot"].as_array().unwrap();
        assert_eq!(robot.len(), 20);
        let last: Vec<f64> = robot[19]["value"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        assert_eq!(
            last,
            [0.019, 0.135, -0.01, 0.0, 0.135 + 2e-4 * 19.0, 1.0, 21.0],
            "double64 values exact"
        );
        let ch = &json["channels"]["t-robot"];
        assert_eq!(ch["type"], "RobotState");
        let labels: Vec<(String, String)> = ch["labels"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| {
                (
                    p[0].as_str().unwrap().to_owned(),
                    p[1].as_str().unwrap().to_owned(),
                )
            })
            .collect();
        let want: Vec<(String, String)> = ROBOT_STATE_CHANNELS
            .iter()
            .map(|(l, u)| ((*l).to_owned(), (*u).to_owned()))
            .collect();
        assert_eq!(labels, want);
        // Timestamps came across on the same clock (same host): recent and increasing.
        let ts: Vec<f64> = robot.iter().map(|s| s["t"].as_f64().unwrap()).collect();
        assert!(ts.windows(2).all(|w| w[1] > w[0]));
        let clock = json["clock"].as_f64().unwrap();
        assert!(clock - ts[19] < 5.0 && clock >= ts[19]);
    });
}
