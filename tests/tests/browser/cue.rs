//! The cue page shows fixation, cues and rest as the server schedules them, never before.

use std::time::Duration;

use serde_json::{Value, json};
use softbci_core::decode::Classifier;
use softbci_core::experiment::graz::{CueClass, GrazConfig, GrazEvent, GrazSchedule};
use softbci_e2e::Console;
use softbci_e2e::browser::{Browser, rest};

use super::{WAIT, f};

/// Installed in the cue page before a run: records, at every change of display, what is
/// actually on screen: the symbols whose computed style is visible, and which symbol the page
/// hit-tests at a point inside each one (the topmost element there, in screen pixels).
const CUE_RECORDER: &str = r#"
const cue = window.softbciCue, svg = document.querySelector('svg');
const ids = ['cross', 'arrow-left', 'arrow-right', 'jaw-clench', 'jaw-relax'];
// Stage points (1000×1000 viewBox) inside one symbol each and clear of the others.
const probes = { cross: [500, 440], 'arrow-left': [350, 500], 'arrow-right': [650, 500],
                 'jaw-clench': [450, 475], 'jaw-relax': [450, 415] };
const hit = (id) => {
  const m = svg.getScreenCTM(), [x, y] = probes[id];
  const e = document.elementFromPoint(m.a * x + m.e, m.d * y + m.f);
  return Boolean(e && e.closest('#' + id));
};
window.cueSeen = [];
cue.history.push = function (entry) {
  Array.prototype.push.call(this, entry);
  window.cueSeen.push({ ...entry,
    visible: ids.filter((id) => getComputedStyle(document.getElementById(id)).display !== 'none'),
    hits: ids.filter(hit) });
  return this.length;
};
return true;
"#;

/// A change of the cue display: phase, cued class, server time from the run start (s), and the
/// symbols on screen.
type Shown = (
    Option<&'static str>,
    Option<&'static str>,
    f64,
    Vec<&'static str>,
);

/// What the cue page must show in each phase of a trial cueing `class`.
fn expected_symbols(phase: &str, class: &str) -> Vec<&'static str> {
    let cue = match class {
        "rest" => "arrow-left",
        "imagery" => "arrow-right",
        "clench" => "jaw-clench",
        "relax" => "jaw-relax",
        other => panic!("unknown class {other}"),
    };
    match phase {
        "fixation" | "beep" | "imagery" => vec!["cross"],
        "cue" => vec!["cross", cue],
        _ => vec![],
    }
}

/// Runs one calibration of `kind` with 2 trials per class and checks that the cue page showed,
/// phase by phase, what the server's schedule says, never before the server said it.
async fn cue_run(b: &Browser, rig: &Console, kind: Classifier, seed: u64) -> usize {
    let name = match kind {
        Classifier::Imagery => "imagery_calibration",
        Classifier::Jaw => "jaw_calibration",
    };
    let config = GrazConfig {
        trials_per_class: 2,
        ..GrazConfig::default()
    };
    let schedule = GrazSchedule::new(kind, config, seed).unwrap();
    assert_eq!(b.eval(CUE_RECORDER).await, Value::Bool(true));
    let beeps0 = f(&b.eval("return window.softbciCue.beeps;").await);
    let (s, info) = rest(
        rig.addr,
        "POST",
        "/api/sessions",
        Some(json!({"kind": name, "trials_per_class": 2, "seed": seed})),
    )
    .await;
    assert_eq!(s, 201, "{info}");
    let shot = |phase: &'static str| format!("cue-{name}-{phase}");
    // Screenshots for people, of a phase still on screen after the shot was taken (a check,
    // not a sleep: the first trial whose phase lasts long enough gives it).
    let mut pending: Vec<&str> = vec!["fixation", "cue", "rest"];
    let deadline = std::time::Instant::now() + Duration::from_secs(60);
    loop {
        let now = b
            .eval("const h = window.softbciCue.history; return { n: h.length, phase: window.softbciCue.phase, run: window.softbciCue.run };")
            .await;
        let phase = now["phase"].as_str().map(str::to_owned);
        if let Some(p) = phase.as_deref()
            && let Some(i) = pending.iter().position(|x| *x == p)
        {
            let path = b.screenshot(&shot(pending[i])).await;
            let after = b.eval("return window.softbciCue.history.length;").await;
            if after == now["n"] {
                pending.remove(i);
            } else {
                let _ = std::fs::remove_file(path);
            }
        }
        let seen = f(&b.eval("return window.cueSeen.length;").await) as usize;
        // run_start, five changes per trial, run_end.
        if seen >= 2 + 5 * schedule.trials.len() {
            break;
        }
        assert!(
            std::time::Instant::now() < deadline,
            "the {name} run did not end on the cue page within 60 s ({seen} changes seen)"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    if !pending.is_empty() {
        eprintln!("no steady screenshot of {pending:?} in the {name} run");
    }
    let seen = b.eval("return window.cueSeen;").await;
    let seen = seen.as_array().unwrap();
    let run = b.eval("return window.softbciCue.run;").await;
    assert_eq!(run["name"], name, "{run}");
    assert_eq!(run["total"], 4, "{run}");
    let t0 = f(&run["started_secs"]);

    // The expected display, change by change, with the server's time of each change.
    let mut expected: Vec<Shown> = vec![(Some("rest"), None, 0.0, vec![])];
    for (i, trial) in schedule.trials.iter().enumerate() {
        let class = trial.class.annotation().trim_start_matches("cue/");
        let m = |p| {
            schedule
                .markers
                .iter()
                .find(|m| m.event == p)
                .unwrap()
                .t_secs
        };
        for (phase, event) in [
            ("fixation", GrazEvent::Fixation { trial: i }),
            ("beep", GrazEvent::Beep { trial: i }),
            (
                "cue",
                GrazEvent::Cue {
                    trial: i,
                    class: trial.class,
                },
            ),
            ("imagery", GrazEvent::CueOff { trial: i }),
            ("rest", GrazEvent::TrialEnd { trial: i }),
        ] {
            let cls = (phase == "cue").then_some(class);
            expected.push((Some(phase), cls, m(event), expected_symbols(phase, class)));
        }
    }
    expected.push((None, None, schedule.duration_secs, vec![]));
    assert_eq!(seen.len(), expected.len(), "{seen:#?}");
    for (got, (phase, cls, at, symbols)) in seen.iter().zip(&expected) {
        assert_eq!(got["phase"].as_str(), *phase, "{got}");
        assert_eq!(got["cls"].as_str(), *cls, "{got}");
        let visible: Vec<&str> = got["visible"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_str().unwrap())
            .collect();
        assert_eq!(&visible, symbols, "visible symbols: {got}");
        assert_eq!(got["hits"], got["visible"], "on screen: {got}");
        // A marker carries the scheduled time exactly; a snapshot can only be later (about one
        // snapshot period, 0.2 s of engine time at ×10; bounded here by the shortest phase,
        // 1 s, so a loaded machine cannot fail it), never show a phase early.
        let late = f(&got["t_secs"]) - (t0 + at);
        match got["via"].as_str().unwrap() {
            "marker" => assert!(late.abs() < 1e-6, "{late} s off schedule: {got}"),
            _ => assert!((-1e-6..0.9).contains(&late), "{late} s off schedule: {got}"),
        }
    }
    // One beep per trial (counted even when the audio device is silent).
    let beeps = f(&b.eval("return window.softbciCue.beeps;").await) - beeps0;
    assert_eq!(beeps as usize, schedule.trials.len());
    // The recording saw the same cues.
    let folder = info["folder"].as_str().unwrap();
    let sessions = b
        .wait_for(
            "the recording closed",
            WAIT,
            &format!(
                "return fetch('/api/sessions/{folder}').then((r) => r.json()).then((s) => s.status === 'complete' ? s : null);"
            ),
        )
        .await;
    let [c1, c2] = CueClass::classes_of(kind);
    for c in [c1, c2] {
        let key = c.annotation().trim_start_matches("cue/");
        assert_eq!(sessions["cues"][key], 2, "{sessions}");
    }
    schedule.trials.len()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_cue_page_shows_fixation_cues_and_rest_as_the_server_schedules_them() {
    // ×10: a 2+2-trial run (≈ 50 s of protocol) takes ≈ 5 s.
    let rig = Console::start(
        "[server]\nclock_speed = 10.0\n[sources]\nparticipant = \"label\"\n\
         [session]\nautostart = \"none\"\n",
    )
    .await;
    let b = Browser::start(1000, 700).await;
    b.goto(&format!("http://{}/cue", rig.addr)).await;
    b.wait_for(
        "the cue page connected and idle",
        WAIT,
        "return Boolean(window.softbciCue) && getComputedStyle(document.getElementById('offline')).display === 'none' && document.getElementById('status').textContent === 'waiting for a calibration run';",
    )
    .await;
    assert_eq!(b.eval("return window.softbciCue.phase;").await, Value::Null);
    // The sound overlay: one click (a user gesture) starts the audio and removes it.
    b.screenshot("cue-sound-overlay").await;
    b.click("sound").await;
    b.wait_for(
        "the sound overlay gone",
        WAIT,
        "return window.softbciCue.soundEnabled && getComputedStyle(document.getElementById('sound')).display === 'none';",
    )
    .await;

    cue_run(&b, &rig, Classifier::Imagery, 5).await;
    cue_run(&b, &rig, Classifier::Jaw, 6).await;
    b.assert_no_js_errors("/cue").await;
    // The check sees errors: an uncaught exception and a console.error are reported.
    b.eval("setTimeout(() => { throw new Error('probe-uncaught'); }, 0); console.error('probe-console'); return true;")
        .await;
    let mut errors = Vec::new();
    let deadline = std::time::Instant::now() + WAIT;
    while !(errors.iter().any(|e: &String| e.contains("probe-uncaught"))
        && errors.iter().any(|e| e.contains("probe-console")))
    {
        assert!(
            std::time::Instant::now() < deadline,
            "probe errors not reported: {errors:?}"
        );
        errors.extend(b.js_errors().await);
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    b.close().await;
    rig.stop().await;
}
