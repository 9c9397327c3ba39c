//! `softbci experiment` end to end through the binary: a short setpoint run (two 6 s steps, one
//! seed, as fast as the CPU allows) and a short ADL run write a `report.json` whose fields parse
//! and lie in their physical ranges, a Markdown summary, a trace, and the figures as valid SVG
//! (an `<svg>` root element) and PNG (the PNG signature and an IHDR of the drawn size).

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::json;

/// A fresh output folder under the system temp dir for this test and process.
fn out_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!(
        "softbci-experiment-cli-{name}-{}",
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn experiment(args: &[&str], out: &Path) -> serde_json::Value {
    let status = Command::new(env!("CARGO_BIN_EXE_softbci"))
        .arg("experiment")
        .args(args)
        .arg("--out")
        .arg(out)
        .output()
        .expect("the softbci binary runs");
    assert!(
        status.status.success(),
        "softbci experiment {args:?} failed: {}\n{}",
        String::from_utf8_lossy(&status.stdout),
        String::from_utf8_lossy(&status.stderr)
    );
    let text = std::fs::read_to_string(out.join("report.json")).unwrap();
    serde_json::from_str(&text).expect("report.json is JSON")
}

/// Each figure exists as an SVG document with an `<svg>` root and a PNG with the PNG signature
/// and a 1000 × 640 IHDR.
fn assert_figures(out: &Path) {
    for stem in ["fig_xy", "fig_q", "fig_phi"] {
        let svg = std::fs::read_to_string(out.join(format!("{stem}.svg"))).unwrap();
        let body = svg.trim_start();
        let body = body
            .strip_prefix("<?xml")
            .map_or(body, |rest| rest.split_once("?>").map_or("", |(_, r)| r))
            .trim_start();
        assert!(body.starts_with("<svg"), "{stem}.svg root: {:.60}", body);
        assert!(
            svg.trim_end().ends_with("</svg>"),
            "{stem}.svg is not closed"
        );
        assert!(svg.contains("t [s]"), "{stem}.svg has no time axis label");
        let png = std::fs::read(out.join(format!("{stem}.png"))).unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "{stem}.png signature");
        assert_eq!(&png[12..16], b"IHDR", "{stem}.png first chunk");
        let w = u32::from_be_bytes(png[16..20].try_into().unwrap());
        let h = u32::from_be_bytes(png[20..24].try_into().unwrap());
        assert_eq!((w, h), (1000, 640), "{stem}.png size");
        assert!(png.len() > 5_000, "{stem}.png is nearly empty");
    }
}

fn num(v: &serde_json::Value, what: &str) -> f64 {
    v.as_f64()
        .unwrap_or_else(|| panic!("{what} is not a number: {v}"))
}

#[test]
fn a_short_setpoint_run_writes_a_physical_report_and_valid_figures() {
    let out = out_dir("setpoint");
    let step_secs = 6.0;
    let v = experiment(
        &[
            "setpoint",
            "--seed",
            "2",
            "--steps",
            "2",
            "--step-secs",
            "6",
            "--speed",
            "max",
        ],
        &out,
    );
    assert_eq!(v["schema"], "softbci.experiment.v2");
    assert_eq!(v["seed"], 2);
    let sr = num(&v["success_rate"], "success_rate");
    assert!((0.0..=1.0).contains(&sr), "success rate {sr}");
    let steps = v["setpoint"]["steps"].as_array().unwrap();
    assert_eq!(steps.len(), 2);
    let radius = num(&v["setpoint"]["radius_m"], "radius_m");
    assert!((radius - 0.002).abs() < 1e-12, "radius {radius}");
    let mut reached = 0;
    let mut response_sum = 0.0;
    for s in steps {
        let min_d = num(&s["min_distance_m"], "min_distance_m");
        let rmse = num(&s["rmse_m"], "rmse_m");
        let within = num(&s["time_within_secs"], "time_within_secs");
        // The robot's workspace spans a few cm: distances above 0.1 m are not physical.
        assert!(
            (0.0..0.1).contains(&min_d) && (min_d..0.1).contains(&rmse),
            "{s}"
        );
        assert!((0.0..=step_secs + 1e-9).contains(&within), "{s}");
        let success = s["success"].as_bool().unwrap();
        assert_eq!(success, min_d <= radius, "{s}");
        if success {
            let rt = num(&s["response_time_secs"], "response_time_secs");
            assert!((0.0..=step_secs).contains(&rt), "{s}");
            reached += 1;
            response_sum += rt;
        } else {
            assert!(s["response_time_secs"].is_null(), "{s}");
        }
    }
    assert!((sr - f64::from(reached) / 2.0).abs() < 1e-12);
    if reached > 0 {
        let mrt = num(&v["mean_response_time_secs"], "mean_response_time_secs");
        assert!(
            (mrt - response_sum / f64::from(reached)).abs() < 1e-9,
            "{mrt}"
        );
    } else {
        assert!(v["mean_response_time_secs"].is_null());
    }
    let summary = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(summary.starts_with("# softbci experiment: setpoint (seed 2)"));
    assert!(
        summary.contains("| steps reached within 2 mm |"),
        "{summary}"
    );
    // trace.csv: the header and one row per 5 control ticks (50 Hz) over 12 s.
    let trace = std::fs::read_to_string(out.join("trace.csv")).unwrap();
    let rows = trace.lines().count() - 1;
    assert!((rows as f64 - 12.0 * 10.0).abs() <= 2.0, "{rows} rows");
    assert_figures(&out);
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn a_short_adl_run_reports_contact_metrics_in_physical_ranges() {
    let out = out_dir("adl");
    let adl_secs = 40.0;
    let v = experiment(
        &["adl", "--seed", "1", "--adl-secs", "40", "--no-sweep"],
        &out,
    );
    assert!(v["success_rate"].is_null() && v["setpoint"].is_null());
    let a = &v["adl"];
    let peak = num(&a["peak_force_n"], "peak_force_n");
    // Spring 300 N/m over 3 mm plus a hard stop: pressing with Kp = 500 N/m along the normal and
    // a goal 6 mm past the stop cannot exceed a few newtons.
    assert!((0.0..10.0).contains(&peak), "peak force {peak}");
    let spray = num(&a["spray_duration_secs"], "spray_duration_secs");
    let contact = num(&a["contact_duration_secs"], "contact_duration_secs");
    let duration = num(&a["duration_secs"], "duration_secs");
    assert!((duration - adl_secs).abs() < 0.1, "duration {duration}");
    assert!(spray >= 0.0 && spray <= contact + 1e-9 && contact <= duration + 1e-9);
    let depth = num(&a["max_depth_m"], "max_depth_m");
    assert!((0.0..0.01).contains(&depth), "depth {depth}");
    let misalignment = num(
        &a["max_attractor_offset_spraying_m"],
        "max_attractor_offset_spraying_m",
    );
    assert!((0.0..0.05).contains(&misalignment), "{misalignment}");
    match a["time_to_first_spray_secs"].as_f64() {
        Some(t) => {
            assert!((0.0..=adl_secs).contains(&t) && spray > 0.0, "{a}");
            let contact_t = num(&a["time_to_contact_secs"], "time_to_contact_secs");
            assert!(contact_t <= t, "{a}");
            assert!(peak >= 0.8, "sprayed below the 0.8 N threshold: {a}");
        }
        None => assert!(spray == 0.0 && peak < 0.8, "{a}"),
    }
    assert!(v["misalignment"].as_array().unwrap().is_empty());
    assert_figures(&out);
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn participant_stiffness_switches_presets_by_clenching_and_the_report_says_when() {
    let out = out_dir("adl-participant");
    let v = experiment(
        &[
            "adl",
            "--stiffness",
            "participant",
            "--seed",
            "2",
            "--adl-secs",
            "60",
            "--no-sweep",
            "--no-figures",
        ],
        &out,
    );
    assert_eq!(v["settings"]["adl_stiffness"], "participant");
    let changes = v["preset_changes"].as_array().unwrap();
    let first_spray = num(
        &v["adl"]["time_to_first_spray_secs"],
        "time_to_first_spray_secs",
    );
    // [task time, name, by jaw]: press once it sprays, free again 10 s later.
    assert_eq!(changes.len(), 2, "{changes:?}");
    assert_eq!(
        (&changes[0][1], &changes[0][2]),
        (&json!("press"), &json!(true))
    );
    assert!(num(&changes[0][0], "t") > first_spray);
    assert_eq!(changes[1][1], "free");
    let summary = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(summary.contains("## Stiffness presets used"), "{summary}");
    assert!(
        summary.contains("| press | sustained clench |"),
        "{summary}"
    );
    let _ = std::fs::remove_dir_all(&out);

    // Contradicting flags are refused.
    let status = Command::new(env!("CARGO_BIN_EXE_softbci"))
        .args([
            "experiment",
            "adl",
            "--stiffness",
            "isotropic",
            "--gains",
            "run",
        ])
        .output()
        .unwrap();
    assert!(!status.status.success());
    assert!(String::from_utf8_lossy(&status.stderr).contains("contradict"));
}

/// On a mismatched plant (the stop-23 fit: rods 19 % softer, 0.9 % longer, 0.17 rad backlash,
/// a slow servo; integral action on, as the task needs there) the participant presses with
/// `press` and releases to `free` while still pressed: the release must not drag the end effector
/// off the cap (seed 1 slid off at the release, 20.7 s of spraying, while the integral shift grown
/// at 50 N/m along the cap was kept instead of its force).
#[test]
fn on_a_mismatched_plant_releasing_to_free_keeps_the_end_effector_on_the_cap() {
    let out = out_dir("adl-participant-fitted");
    std::fs::create_dir_all(&out).unwrap();
    let plant = out.join("plant.toml");
    std::fs::write(
        &plant,
        "[mismatch]\nstiffness_scale = [0.8106431181261041, 0.8106431181261041]\n\
         sigma_a_eq_offset = [0.009148550549911677, 0.009148550549911677]\n\
         [backlash]\nplay_rad = [0.1665631459994953, 0.1665631459994953]\n\
         [servo]\ntime_constant_secs = 0.02\ndead_time_secs = 0.21246117974981074\n\
         max_speed_rad_per_s = 8.353002260095897\nticks_per_rev = 4096\nstep_secs = 0.002\n",
    )
    .unwrap();
    let v = experiment(
        &[
            "adl",
            "--stiffness",
            "participant",
            "--plant",
            plant.to_str().unwrap(),
            "--integral-gain",
            "1",
            "--integral-max-mm",
            "40",
            "--seed",
            "1",
            "--adl-secs",
            "60",
            "--no-sweep",
            "--no-figures",
        ],
        &out,
    );
    let changes = v["preset_changes"].as_array().unwrap();
    assert_eq!(changes.len(), 2, "{changes:?}");
    assert_eq!(changes[1][1], "free");
    let first_spray = num(
        &v["adl"]["time_to_first_spray_secs"],
        "time_to_first_spray_secs",
    );
    let sprayed = num(&v["adl"]["spray_duration_secs"], "spray_duration_secs");
    assert_eq!(v["adl"]["slips"], 0, "{}", v["adl"]);
    // Sprayed from the first spray to the run's end but for at most a second.
    assert!(
        sprayed > 60.0 - first_spray - 1.0,
        "{sprayed} s of spraying"
    );
    let _ = std::fs::remove_dir_all(&out);
}
